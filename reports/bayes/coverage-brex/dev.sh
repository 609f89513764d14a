#!/usr/bin/env bash
# issue 24, third attempt, development: Bayesian REX posteriors (training seeds 0-2) scored on the
# earlier attempts' rollouts (reports/bayes/coverage/policies.csv, seeds 3,300,000-3,300,019, no
# new episodes); writes dev/*.md. The chosen setting was then run once on fresh seeds (run.sh).
set -euo pipefail
cd "$(dirname "$0")/../../.."
export PYTHONPATH=${PYTHONPATH:-$PWD} OMP_NUM_THREADS=1
O=${OUT:-/tmp/bayes-coverage-brex}
R=reports/bayes/coverage-brex/dev
A=collision,on_road,speed,speed_low,speed_mid,speed_high,right_lane,lane_leftmost,lane_middle,lane_rightmost,lane_change,ttc_risk
ADAPT=(--mcmc-proposal adaptive --mcmc-burn-in 5000 --mcmc-target-accept 0.25)
declare -A SETTING=(
  [hand-b1]=""                                   # the brex defaults (sphere walk, beta 1)
  [alive-b1-sphere]="--features $A"
  [ad-b3]="--features $A --beta 3 ${ADAPT[*]}"
  [ad-b10]="--features $A --beta 10 ${ADAPT[*]}"
  [ad-b30]="--features $A --beta 30 ${ADAPT[*]}"
  [noalive-b10]="--beta 10 ${ADAPT[*]}"
)
for name in "${!SETTING[@]}"; do
  M=()
  for s in 0 1 2; do
    [ -e "$O/fast-s$s" ] || python -m drive_il collect --expert fast --episodes 20 --seed $((s * 10000)) \
      --preset fast --workers 1 --out "$O/fast-s$s" --quiet
    m="$O/dev-$name-s$s.pt"
    # shellcheck disable=SC2086
    [ -e "$m" ] || python -m drive_il train brex --demos "$O/fast-s$s" --expert fast --noise-episodes 5 \
      --seed $s ${SETTING[$name]} --out "$m" --quiet
    M+=(--model "s$s=$m")
  done
  for ref in rollouts demos; do
    [ "$ref" = demos ] && [ "$name" != ad-b10 ] && continue
    python scripts/bayes_coverage.py "${M[@]}" --policies reports/bayes/coverage/policies.csv \
      --expert fast --reference $ref --out "$O/dev-$name-$ref"
    cp "$O/dev-$name-$ref/coverage.md" "$R/$name-$ref.md"
  done
done
