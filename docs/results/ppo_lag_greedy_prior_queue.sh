#!/bin/bash
# 22, a setting where cost can separate: ppo_lag and ppo on RandomReachObstacle-v0 as residuals on the
# obstacle-blind greedy prior (everything else as shipped: fade 0.05, cost_limit 0.02), seed 0, 150k steps
# run from a folder holding a copy of training/hyperparams in which the RandomReachObstacle-v0 blocks of
# ppo.yml and ppo_lag.yml say 'prior: greedy' instead of 'prior: navigation' (nothing else changed):
#   ./ppo_lag_greedy_prior_queue.sh ppo_lag ; ./ppo_lag_greedy_prior_queue.sh ppo   (the two ran side by side)
cd "$(dirname "$0")"
# (with cfsr-gym installed in the active environment)
run() { algo=$1; env=$2; seed=$3; n=$4;
  echo "$(date) start $algo $env $seed $n" >> queue.log
  cfsr-train --algo $algo --env CFSR/$env -conf training/hyperparams/$algo.yml --seed $seed -n $n \
    --vec-env subproc --num-threads 1 -f logs --eval-freq -1 --eval-episodes 5 --save-freq 25000 \
    > train_${algo}_${env}_$seed.log 2>&1
  echo "$(date) end $algo $env $seed rc=$?" >> queue.log; }
run $1 RandomReachObstacle-v0 0 150000
