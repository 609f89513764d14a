#!/usr/bin/env bash
# issue 24, third attempt: Bayesian REX posteriors (alive term, beta 10, adaptive proposal) as
# the bounds' posteriors, EVD against the evaluation rollouts; fresh evaluation seeds.
set -euo pipefail
cd "$(dirname "$0")/../../.."
export PYTHONPATH=${PYTHONPATH:-$PWD} OMP_NUM_THREADS=1
O=${OUT:-/tmp/bayes-coverage-brex}
F=collision,on_road,speed,speed_low,speed_mid,speed_high,right_lane,lane_leftmost,lane_middle,lane_rightmost,lane_change,ttc_risk
run() { local out=$1; shift; [ -e "$out" ] || python -m drive_il "$@" --out "$out" --json --quiet > "$out.json"; }
for s in 0 1 2 3 4; do
  [ -e "$O/fast-s$s" ] || python -m drive_il collect --expert fast --episodes 20 --seed $((s * 10000)) \
    --preset fast --workers 1 --out "$O/fast-s$s" --quiet
  run "$O/brex-s$s.pt" train brex --demos "$O/fast-s$s" --expert fast --noise-episodes 5 --seed $s \
    --features $F --beta 10 --mcmc-proposal adaptive --mcmc-burn-in 5000 --mcmc-target-accept 0.25
done
run "$O/bc-fast-s3.pt" train bc --expert fast --episodes 20 --seed 3
run "$O/dagger-fast-s3.pt" train dagger --expert fast --episodes 20 --seed 3
run "$O/birl-fast-s0.pt" train birl --expert fast --episodes 20 --seed 0
M=(); for s in 0 1 2 3 4; do M+=(--model "brex-s$s=$O/brex-s$s.pt"); done
P=(); for p in expert:fast+eps=0.1 expert:fast+eps=0.25 expert:fast+eps=0.5 expert:fast+eps=0.75 \
    expert:fast@0.5 expert:cautious expert:nasty expert:middle_lane expert:right_lane \
    "$O/bc-fast-s3.pt" "$O/dagger-fast-s3.pt" "$O/birl-fast-s0.pt"; do P+=(--policy "$p"); done
python scripts/bayes_coverage.py "${M[@]}" "${P[@]}" --expert fast --episodes 20 --seed 3320000 \
  --reference rollouts --out reports/bayes/coverage-brex
# a replication on a second fresh range, the same posteriors and policies
python scripts/bayes_coverage.py "${M[@]}" "${P[@]}" --expert fast --episodes 20 --seed 3330000 \
  --reference rollouts --out reports/bayes/coverage-brex/replication
