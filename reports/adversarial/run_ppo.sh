#!/usr/bin/env bash
# The PPO-generator curves of reports/adversarial/README.md ("PPO generators: score against
# environment steps"): ours and imitation's GAIL and AIRL, training seeds 0-2, 51,200 generator
# environment steps each, the actor kept every 10 rounds (10,240 steps), every kept actor
# evaluated on 100 episodes (seeds 4,300,000 ..). About 15-20 minutes of one core per model on an
# idle machine; two at a time on two cores.
set -euo pipefail
cd "$(dirname "$0")/../.."
export PYTHONPATH=$PWD
OUT=${OUT:-/tmp/ppo}
BUDGET=${BUDGET:-51200}
mkdir -p "$OUT"
for s in 0 1 2; do
  [ -e "$OUT/demos_s$s" ] || python -m drive_il collect --expert fast --episodes 20 \
    --seed $((s * 10000)) --out "$OUT/demos_s$s" --workers 1 --quiet
done
for variant in gail airl; do
  for s in 0 1 2; do
    [ -e "$OUT/${variant}_s$s.pt" ] || python -m drive_il train "$variant" --generator ppo \
      --env-step-budget "$BUDGET" --ppo-snapshot-every 10 --demos "$OUT/demos_s$s" --seed "$s" \
      --out "$OUT/${variant}_s$s.pt" --json --quiet > "$OUT/${variant}_s$s.json"
    [ -e "$OUT/imitation-${variant}_s$s.pt" ] || python -m drive_il train "imitation-$variant" \
      --total-timesteps "$BUDGET" --ppo-snapshot-every 10 --demos "$OUT/demos_s$s" --seed "$s" \
      --out "$OUT/imitation-${variant}_s$s.pt" --json --quiet > "$OUT/imitation-${variant}_s$s.json"
  done
  models=()
  for label in "$variant" "imitation-$variant"; do
    for s in 0 1 2; do models+=(--model "$label:$OUT/${label}_s$s.pt"); done
  done
  python scripts/ppo_curve.py "${models[@]}" --episodes 100 --seed 4300000 \
    --out "reports/adversarial/ppo-$variant"
done
