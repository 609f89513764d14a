#!/bin/bash
# issue 25: the seven learner candidates as loggers too (staged rollout), a new 1000-episode pool
set -e
# run from the repository root
source reports/ope-loggers/learner-loggers/common.sh
[ -e $M4/pool1000/done ] || { python -m drive_il log --preset fast --episodes 1000 --seed 5010000 --workers 2 \
    --out $M4/pool1000 --overwrite "${MIXTURE[@]}" --json --quiet > $M4/log.json 2> $M4/log.err; touch $M4/pool1000/done; }
python scripts/bench_ope_loggers.py --pool $M4/pool1000 "${TRUTHS[@]}" --out $M4/out > $M4/bench.log 2>&1
echo done > $M4/chain.done
