#!/usr/bin/env bash
# issue 24: training seeds 3 and 4 beside the README's 0-2 (five training seeds, disjoint
# demonstration blocks s * 10000), for the posterior-mean policies of birl and brex (100
# evaluation episodes on seeds 3,240,000 .., as for seeds 0-2), the chain diagnostics with
# 12,000 steps, and the five styles' posteriors. Defaults everywhere else. About an hour of one core.
set -euo pipefail
cd "$(dirname "$0")/../.."
export PYTHONPATH=${PYTHONPATH:-$PWD} OMP_NUM_THREADS=1
O=${OUT:-/tmp/bayes-seeds34}
mkdir -p "$O"
run() { local out=$1; shift; [ -e "$out" ] || python -m drive_il "$@" --out "$out" --json --quiet > "$out.json"; }
ev() { [ -e "$2" ] || python -m drive_il eval "$1" --preset fast --episodes 100 --seed 3240000 --workers 1 \
  --csv "$2" --json --quiet > "$2.json"; }
for s in 3 4; do
  [ -e "$O/fast-s$s" ] || python -m drive_il collect --expert fast --episodes 20 --seed $((s * 10000)) \
    --preset fast --workers 1 --out "$O/fast-s$s" --quiet
  run "$O/birl-fast-s$s.pt" train birl --demos "$O/fast-s$s" --seed $s
  ev "$O/birl-fast-s$s.pt" "$O/eval-birl-fast-s$s.csv"
  run "$O/brex-hand-s$s.pt" train brex --demos "$O/fast-s$s" --expert fast --noise-episodes 5 --seed $s
  ev "$O/brex-hand-s$s.pt" "$O/eval-brex-hand-s$s.csv"
  run "$O/birl-fast-12k-s$s.pt" train birl --demos "$O/fast-s$s" --seed $s --mcmc-samples 12000
done
for s in 3 4; do
  for style in cautious nasty middle_lane right_lane; do
    run "$O/birl-$style-s$s.pt" train birl --expert $style --episodes 20 --seed $s
  done
done
echo done > "$O/done"
