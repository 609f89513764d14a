#!/usr/bin/env bash
# The figures of reports/adversarial/README.md, in the order they were measured (one process at
# a time). OUT holds the demonstrations, models and JSON results; results.json is built from them
# by reports/adversarial/table.py.
set -euo pipefail
cd "$(dirname "$0")/../.."
export PYTHONPATH=$PWD
OUT=${OUT:-/tmp/adv}
EVAL_SEED=4300000   # evaluation seeds 4300000 .. 4300099, measured once
EPISODES=${EPISODES:-50}
SEEDS=${SEEDS:-0 1 2}   # training seeds (the final table: 0 1 2 3 4)
mkdir -p "$OUT"
run() { nice python -m drive_il "$@" --workers 1; }

# demonstrations: 20 episodes of the fast expert per training seed (its own block)
for s in $SEEDS; do
  [ -e "$OUT/demos_s$s" ] || run collect --expert fast --episodes 20 --seed $((s * 10000)) \
    --out "$OUT/demos_s$s" --quiet
done
# references on the evaluation seeds
run eval expert:fast --episodes "$EPISODES" --seed $EVAL_SEED --json --quiet > "$OUT/eval_expert.json"
run eval random --episodes "$EPISODES" --seed $EVAL_SEED --json --quiet > "$OUT/eval_random.json"
# the learners: train (default config) then evaluate. GCL: seeds 0-2, EPISODES each; GAIL and
# AIRL interleaved by seed, ADV_EPISODES each (the first of the same evaluation seeds).
train_eval() {  # algo seed episodes
  run train "$1" --demos "$OUT/demos_s$2" --seed "$2" --out "$OUT/${1}_s$2.pt" \
    --overwrite --json --quiet > "$OUT/train_${1}_s$2.json"
  run eval "$OUT/${1}_s$2.pt" --episodes "$3" --seed $EVAL_SEED --json --quiet \
    > "$OUT/eval_${1}_s$2.json"
}
for s in $SEEDS; do train_eval gcl $s "$EPISODES"; done
for s in ${ADV_SEEDS:-$SEEDS}; do
  for algo in gail airl; do train_eval $algo $s "${ADV_EPISODES:-30}"; done
done
