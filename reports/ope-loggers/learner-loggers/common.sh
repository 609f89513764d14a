# The learner-loggers mixture (13 loggers and their shares, 6 recorded targets), the pools'
# folders and the truths of the 19 candidates, shared by learner-loggers/run.sh,
# learner-loggers-20/run.sh and model-probe/run.sh (sourced).
export PYTHONDONTWRITEBYTECODE=1 OMP_NUM_THREADS=1
M=/tmp/ope-loggers/models; M2=/tmp/ope-loggers/m2; M3=/tmp/ope-loggers/m3; M4=/tmp/ope-loggers/m4
M6=/tmp/ope-loggers/m6
MIXTURE=(--logger expert:fast@0.05=0.15 --logger expert:fast@0.3=0.15 --logger expert:fast+eps=0.3=0.1
    --logger $M/bc50.pt=0.1 --logger $M/dagger4x4.pt=0.08 --logger random=0.07
    --logger $M2/apprenticeship.pt=0.05 --logger $M2/maxent.pt=0.05
    --logger $M3/gail.pt=0.05 --logger $M3/airl.pt=0.05 --logger $M3/brex.pt=0.05 --logger $M3/trex.pt=0.05 --logger $M3/cql.pt=0.05
    --record expert:fast --record expert:fast@0.2 --record expert:fast@0.5 --record expert:fast@1
    --record expert:fast+eps=0.1 --record expert:fast+eps=0.6)
R=reports/ope-softmax0.3-learners
TRUTHS=(--truth $R/driving_truth.csv --truth-model $M/bc50.pt=/tmp/ope-loggers/data/truth_bc50.csv
    --truth-model $M/dagger4x4.pt=/tmp/ope-loggers/data/truth_dagger4x4.csv
    --single $R/driving_estimates.csv --single-all $R/driving_estimates_all_logs.csv)
for m in apprenticeship maxent; do TRUTHS+=(--truth-model $M2/$m.pt=$M2/truth_$m.csv); done
for m in gail airl brex trex cql; do TRUTHS+=(--truth-model $M3/$m.pt=$M3/truth_$m.csv); done
