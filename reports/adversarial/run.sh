#!/usr/bin/env bash
# The figures of reports/adversarial/README.md, in the order they were measured (one process at
# a time). OUT holds the demonstrations, models and JSON results; results.json is built from them
# by reports/adversarial/table.py.
set -euo pipefail
cd "$(dirname "$0")/../.."
export PYTHONPATH=$PWD
OUT=${OUT:-/tmp/adv}
EVAL_SEED=4300000   # evaluation seeds 4300000 .. 4300099, measured once
EPISODES=${EPISODES:-100}
mkdir -p "$OUT"
run() { nice python -m drive_il "$@" --workers 1; }

# demonstrations: 20 episodes of the fast expert per training seed (its own block)
for s in 0 1 2; do
  [ -e "$OUT/demos_s$s" ] || run collect --expert fast --episodes 20 --seed $((s * 10000)) \
    --out "$OUT/demos_s$s" --quiet
done
# references on the evaluation seeds
run eval expert:fast --episodes "$EPISODES" --seed $EVAL_SEED --json --quiet > "$OUT/eval_expert.json"
run eval random --episodes "$EPISODES" --seed $EVAL_SEED --json --quiet > "$OUT/eval_random.json"
# the learners: train (default config) then evaluate, seed by seed
for algo in ${ALGOS:-gcl gail airl}; do
  for s in 0 1 2; do
    run train "$algo" --demos "$OUT/demos_s$s" --seed "$s" --out "$OUT/${algo}_s$s.pt" \
      --overwrite --json --quiet > "$OUT/train_${algo}_s$s.json"
    run eval "$OUT/${algo}_s$s.pt" --episodes "$EPISODES" --seed $EVAL_SEED --json --quiet \
      > "$OUT/eval_${algo}_s$s.json"
  done
done
