#!/bin/bash
# round 3 of the avoidance residuals: cost_limit 0.02, lagrangian_lr 0.5 (ppo_lag) and fade_radius 0.05 (both)
cd /work/runs/lag3
source /work/main/.venv/bin/activate
run() { algo=$1; env=$2; seed=$3; n=$4;
  echo "$(date) start $algo $env $seed $n" >> queue.log
  cfsr-train --algo $algo --env CFSR/$env -conf training/hyperparams/$algo.yml --seed $seed -n $n \
    --vec-env subproc --num-threads 1 -f logs --eval-freq -1 --eval-episodes 5 --save-freq 25000 \
    > train_${algo}_${env}_$seed.log 2>&1
  echo "$(date) end $algo $env $seed rc=$?" >> queue.log; }
run ppo_lag ReachBlocked-v0 0 200000
run ppo_lag RandomReachObstacle-v0 0 150000
run ppo ReachBlocked-v0 0 200000
run ppo RandomReachObstacle-v0 0 150000
run ppo_lag ReachBlocked-v0 1 200000
run ppo_lag RandomReachObstacle-v0 1 150000
run ppo_lag ReachBlocked-v0 2 200000
run ppo_lag RandomReachObstacle-v0 2 150000
