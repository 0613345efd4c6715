#!/bin/bash
# 22, the exploration-noise hypothesis: as ppo_lag_greedy_prior_limit10.sh (RandomReachObstacle-v0, a residual
# on the obstacle-blind greedy prior, ppo_lag with cost_limit 10 and lagrangian_lr 0.035) with the policy's
# initial log-std -3.0 instead of -1.5 (std 0.05 instead of 0.22), and plain PPO with the same change as its
# reference; seed 0, 150k steps each, one after the other. Run from a folder holding hyperparams/ (a copy of
# training/hyperparams with those RandomReachObstacle-v0 blocks changed, nothing else), cfsr-gym installed.
cd "$(dirname "$0")"
for algo in ppo_lag ppo; do
  cfsr-train --algo $algo --env CFSR/RandomReachObstacle-v0 -conf hyperparams/$algo.yml --seed 0 -n 150000 \
    --vec-env subproc --num-threads 1 -f logs --eval-freq -1 --eval-episodes 5 --save-freq 25000 \
    > train_$algo.log 2>&1
  echo "$algo rc=$?" >> queue.log
done
