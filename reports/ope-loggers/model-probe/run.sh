#!/bin/bash
# issue 25, the model-based estimate's third attempt: the nearest-neighbour model beside the same
# model with a learned termination model and a parametric (MLP) model, on the first 5 of the 20
# independent logs of learner-loggers-20 (run that first; about 5 minutes of one core).
set -e
# run from the repository root
source reports/ope-loggers/learner-loggers/common.sh
C=(); for s in expert:fast@0.05 expert:fast@0.2 expert:fast@0.3 expert:fast+eps=0.3 $M/bc50.pt \
    $M/dagger4x4.pt random expert:fast+eps=0.6 $M3/cql.pt expert:fast; do C+=(--candidate $s); done
R=(); for s in random $M/bc50.pt $M/dagger4x4.pt $M3/cql.pt; do R+=(--rollout $s); done
python scripts/ope_model_probe.py --pool $M4/pool1000 --pool $M6/pool3000 \
    --truth reports/ope-loggers/learner-loggers-20/driving_truth.csv "${C[@]}" "${R[@]}" \
    --out reports/ope-loggers/model-probe
# the termination model alone, fitted on 2000 episodes and scored on the next 2000 (1 minute)
python scripts/ope_model_probe.py --pool $M4/pool1000 --pool $M6/pool3000 \
    --truth reports/ope-loggers/learner-loggers-20/driving_truth.csv --candidate random \
    --hazard-only --logs 1 --log-episodes 2000 --out reports/ope-loggers/model-probe/hazard-2000
