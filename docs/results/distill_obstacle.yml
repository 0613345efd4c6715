env_id: CFSR/RandomReachObstacle-v0
n_labels: 60000
iterations: 4
out: distill/RandomReachObstacle-v0
seed: 0
beta: 0.5
epochs: 30
batch_size: 256
lr: 0.001
n_val: 10
tracking: DT
env_kwargs: {}
planner_kwargs: {}
backend: local
workers: 2
max_steps: null
planner_reference: true
command: cfsr-distill --env CFSR/RandomReachObstacle-v0 -n 60000 --iterations 4 --workers
  2 -o distill/RandomReachObstacle-v0
best_round: 3
train_seeds: 100000-100125
validation_seeds: 20000-20009
