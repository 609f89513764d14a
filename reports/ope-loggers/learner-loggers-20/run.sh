#!/bin/bash
# issue 25: balance against own weighting on 20 independent logs: the learner-loggers pool
# (1000 episodes, seeds 5,010,000..) and 3000 more episodes of the same 13 loggers (seeds
# 5,011,000-5,013,999), 20 disjoint logs of 200; the balance and own weightings only.
set -e
# run from the repository root
source reports/ope-loggers/learner-loggers/common.sh
[ -e $M4/pool1000/done ] || { echo "first run reports/ope-loggers/learner-loggers/run.sh"; exit 2; }
[ -e $M6/pool3000/done ] || { python -m drive_il log --preset fast --episodes 3000 --seed 5011000 --workers 2 \
    --out $M6/pool3000 --overwrite "${MIXTURE[@]}" --json --quiet > $M6/log.json 2> $M6/log.err; touch $M6/pool3000/done; }
python scripts/bench_ope_loggers.py --pool $M4/pool1000 --pool $M6/pool3000 --logs 20 --weightings balance,own \
    --workers 2 "${TRUTHS[@]}" --out $M6/out > $M6/bench.log 2>&1
# committed: $M6/out, with driving_estimates.csv gzipped (1.2 MB)
# the bounds on the 20 independent logs (the estimates come out the same as above):
python scripts/bench_ope_loggers.py --pool $M4/pool1000 --pool $M6/pool3000 --logs 20 --weightings balance,own \
    --workers 2 "${TRUTHS[@]}" --independent-bounds --out $M6/out-ind > $M6/bench-ind.log 2>&1
# committed: $M6/out-ind/driving_bounds.csv, manifest.json, plots/driving_bounds.png under independent-bounds/
