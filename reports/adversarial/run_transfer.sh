#!/usr/bin/env bash
# The fast -> full transfer of reports/adversarial/README.md: GAIL's discriminator reward, AIRL's
# recovered reward g (without the shaping term), MaxEnt IRL's deep reward and BC, each trained on
# 20 `fast` demonstrations (the same per-seed blocks as run.sh), evaluated on EPISODES episodes of `full` from seed
# 4,300,000 (the evaluation seeds of run.sh), beside the expert and random on `full`. The `fast`
# scores of GAIL and AIRL are run.sh's (same seeds, same models); MaxEnt's and BC's are measured
# here. A `full` episode costs about 14 s of planner time; eval runs on WORKERS processes.
set -euo pipefail
cd "$(dirname "$0")/../.."
export PYTHONPATH=$PWD
OUT=${OUT:-/tmp/adv}
EVAL_SEED=4300000
EPISODES=${EPISODES:-100}
SEEDS=${SEEDS:-0 1 2}
WORKERS=${WORKERS:-2}
mkdir -p "$OUT"
cli() { python -m drive_il "$@"; }
evaluate() {  # policy preset out.json (kept if already there)
  [ -e "$3" ] && return 0
  cli eval "$1" --preset "$2" --episodes "$EPISODES" --seed $EVAL_SEED --workers "$WORKERS" \
    --json --quiet > "$3.part"
  mv "$3.part" "$3"
}
for s in $SEEDS; do
  [ -e "$OUT/demos_s$s" ] || cli collect --expert fast --episodes 20 --seed $((s * 10000)) \
    --out "$OUT/demos_s$s" --workers "$WORKERS" --quiet
  for algo in gail airl bc maxent; do
    [ -e "$OUT/${algo}_s$s.pt" ] || cli train "$algo" --demos "$OUT/demos_s$s" --seed "$s" \
      --out "$OUT/${algo}_s$s.pt" --json --quiet > "$OUT/train_${algo}_s$s.json"
  done
done
evaluate expert:fast full "$OUT/full_expert.json"
evaluate random full "$OUT/full_random.json"
for s in $SEEDS; do
  for algo in bc maxent; do evaluate "$OUT/${algo}_s$s.pt" fast "$OUT/eval_${algo}_s$s.json"; done
  for algo in bc gail airl maxent; do
    evaluate "$OUT/${algo}_s$s.pt" full "$OUT/full_${algo}_s$s.json"
  done
done
