#!/bin/bash
# issue 26, the mixed-log target's fourth attempt: the realizable demonstrator (`cautious`) in
# place of `fast` as the good half of the mixed log. Five logs of 1000 episodes (logging seeds
# 5,470,000 + 1000 k, k = 0..4; 7-15 minutes each on 2 cores), then on each log k (training
# seed k) BC (both forms), filtered BC, CQL and BCQ, 100 evaluation episodes on seeds
# 4,150,000-4,150,099, normalized by `cautious` and random on those seeds; and on the cautious
# halves of logs 0-2 BC (both forms) and CQL. Run from the repository root; about 80 minutes.
set -e
export OMP_NUM_THREADS=1 PYTHONDONTWRITEBYTECODE=1
LOGS=/tmp/orl/logs; OUT=reports/offline-rl/cautious
for k in 0 1 2 3 4; do
    out=$LOGS/cautious-mixed1000-$k
    [ -e $out/done ] || { drive-il log --logger expert:cautious=0.5 --logger expert:nasty=0.5 \
        --episodes 1000 --seed $((5470000 + 1000 * k)) --preset fast --workers 2 --out $out \
        --overwrite --json --quiet > $out.json && touch $out/done; }
done
for k in 0 1 2 3 4; do
    python scripts/offline_rl.py --log "cmixed#$k=$LOGS/cautious-mixed1000-$k" --split-loggers "cmixed#$k" \
        --plan "cmixed#$k:$k" --learners bc,bc-greedy,filtered-bc,cql,bcq --eval-episodes 100 \
        --eval-seed 4150000 --expert cautious --out $OUT/results-$k.json
done
L=(); S=(); P=""
for k in 0 1 2; do
    L+=(--log "cmixed#$k=$LOGS/cautious-mixed1000-$k"); S+=(--split-loggers "cmixed#$k"); P="$P,cautious#$k:$k"
done
python scripts/offline_rl.py "${L[@]}" "${S[@]}" --plan "${P#,}" --learners bc,bc-greedy,cql \
    --eval-episodes 100 --eval-seed 4150000 --expert cautious --out $OUT/clean.json
# The references (cautious and random on the evaluation seeds) are the same rollouts in every
# file; the committed results-2..4 and clean.json started from results-0's, to save their 3 minutes.
python scripts/offline_rl_figures.py $OUT/results-{0,1,2,3,4}.json $OUT/clean.json
