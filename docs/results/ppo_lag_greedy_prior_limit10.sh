#!/bin/bash
# 22, a limit ppo_lag can meet where cost is substantial: RandomReachObstacle-v0 as a residual on the
# obstacle-blind greedy prior, cost_limit 10 steps per episode (start ~34, plain PPO 15.7 at 150k),
# lagrangian_lr 0.035 (OmniSafe's default multiplier step), everything else as shipped; seed 0, 150k steps.
# Run from a folder holding a copy of training/hyperparams as hyperparams/, in which the RandomReachObstacle-v0
# block of ppo_lag.yml says 'prior: greedy', 'cost_limit: 10.0' and 'lagrangian_lr: 0.035' (nothing else
# changed), with cfsr-gym installed in the active environment.
cd "$(dirname "$0")"
cfsr-train --algo ppo_lag --env CFSR/RandomReachObstacle-v0 -conf hyperparams/ppo_lag.yml --seed 0 -n 150000 \
  --vec-env subproc --num-threads 1 -f logs --eval-freq -1 --eval-episodes 5 --save-freq 25000 > train.log 2>&1
echo "rc=$?" >> train.log
