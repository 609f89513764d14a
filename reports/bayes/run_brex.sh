#!/usr/bin/env bash
# Bayesian REX on fast (reports/bayes/README.md, "Bayesian REX"): on the hand-crafted features
# and on the last hidden layer of a T-REX trained on the ladder, beside that T-REX; training
# seeds 0-2 (20 `fast` demonstrations each, seed blocks s * 10000), 100 evaluation episodes on
# seeds 3,240,000 .. (the expert and random on the same seeds). About 25 minutes of one core.
set -euo pipefail
cd "$(dirname "$0")/../.."
export PYTHONPATH=$PWD OMP_NUM_THREADS=1
O=${OUT:-/tmp/bayes-trex}
mkdir -p "$O"
run() { local out=$1; shift; [ -e "$out" ] || python -m drive_il "$@" --out "$out" --json --quiet > "$out.json"; }
for s in 0 1 2; do
  [ -e "$O/fast-s$s" ] || python -m drive_il collect --expert fast --episodes 20 --seed $((s * 10000)) \
    --preset fast --workers 1 --out "$O/fast-s$s" --quiet
  run "$O/brex-hand-s$s.pt" train brex --demos "$O/fast-s$s" --expert fast --noise-episodes 5 --seed $s
  run "$O/trex-h16-s$s.pt" train trex --expert ladder-fast --episodes 18 --hidden-sizes 16 --seed $s
  run "$O/brex-trex-s$s.pt" train brex --demos "$O/fast-s$s" --expert fast --noise-episodes 5 \
    --feature-source trex --trex-model "$O/trex-h16-s$s.pt" --seed $s
done
for p in expert:fast random; do
  n=${p%%:*}
  [ -e "$O/eval-$n.csv" ] || python -m drive_il eval $p --preset fast --episodes 100 --seed 3240000 \
    --workers 1 --csv "$O/eval-$n.csv" --quiet
done
for s in 0 1 2; do
  for m in brex-hand brex-trex trex-h16; do
    [ -e "$O/eval-$m-s$s.csv" ] || python -m drive_il eval "$O/$m-s$s.pt" --preset fast --episodes 100 \
      --seed 3240000 --workers 1 --csv "$O/eval-$m-s$s.csv" --quiet
  done
done
