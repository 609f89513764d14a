#!/bin/bash
# issue 25: balance against own weighting on 20 independent logs: the learner-loggers pool
# (1000 episodes, seeds 5,010,000..) and 3000 more episodes of the same 13 loggers (seeds
# 5,011,000-5,013,999), 20 disjoint logs of 200; the balance and own weightings only.
set -e
# run from the repository root
export PYTHONDONTWRITEBYTECODE=1 OMP_NUM_THREADS=1
M=/tmp/ope-loggers/models; M2=/tmp/ope-loggers/m2; M3=/tmp/ope-loggers/m3; M4=/tmp/ope-loggers/m4
M6=/tmp/ope-loggers/m6
[ -e $M4/pool1000/done ] || { echo "first run reports/ope-loggers/learner-loggers/run.sh"; exit 2; }
[ -e $M6/pool3000/done ] || { python -m drive_il log --preset fast --episodes 3000 --seed 5011000 --workers 2 --out $M6/pool3000 --overwrite \
    --logger expert:fast@0.05=0.15 --logger expert:fast@0.3=0.15 --logger expert:fast+eps=0.3=0.1 \
    --logger $M/bc50.pt=0.1 --logger $M/dagger4x4.pt=0.08 --logger random=0.07 \
    --logger $M2/apprenticeship.pt=0.05 --logger $M2/maxent.pt=0.05 \
    --logger $M3/gail.pt=0.05 --logger $M3/airl.pt=0.05 --logger $M3/brex.pt=0.05 --logger $M3/trex.pt=0.05 --logger $M3/cql.pt=0.05 \
    --record expert:fast --record expert:fast@0.2 --record expert:fast@0.5 --record expert:fast@1 \
    --record expert:fast+eps=0.1 --record expert:fast+eps=0.6 --json --quiet > $M6/log.json 2> $M6/log.err; touch $M6/pool3000/done; }
R=reports/ope-softmax0.3-learners
args=()
for m in apprenticeship maxent; do args+=(--truth-model $M2/$m.pt=$M2/truth_$m.csv); done
for m in gail airl brex trex cql; do args+=(--truth-model $M3/$m.pt=$M3/truth_$m.csv); done
python scripts/bench_ope_loggers.py --pool $M4/pool1000 --pool $M6/pool3000 --logs 20 --weightings balance,own \
    --workers 2 --truth $R/driving_truth.csv --truth-model $M/bc50.pt=/tmp/ope-loggers/data/truth_bc50.csv \
    --truth-model $M/dagger4x4.pt=/tmp/ope-loggers/data/truth_dagger4x4.csv "${args[@]}" \
    --single $R/driving_estimates.csv --single-all $R/driving_estimates_all_logs.csv \
    --out $M6/out > $M6/bench.log 2>&1
# committed: $M6/out, with driving_estimates.csv gzipped (1.2 MB)
