algo: ppo
env: CFSR/RandomReachObstacle-v0
round: 3
labels: 120287
episodes: 290
train_seeds: 100000-100289
bc_loss: 0.0003297233191050735
student: linear
command: cfsr-distill --env CFSR/RandomReachObstacle-v0 --student linear -n 120000
  --iterations 3 --n-val 20 --workers 1 -o dlin/obstacle
