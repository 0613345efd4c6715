env_id: CFSR/RandomReachObstacle-v0
n_labels: 120000
iterations: 3
out: dlin/obstacle
seed: 0
beta: 0.5
epochs: 30
batch_size: 256
lr: 0.001
n_val: 20
tracking: DT
env_kwargs: {}
planner_kwargs: {}
backend: local
workers: 1
max_steps: null
planner_reference: true
residual_scale: null
student: linear
ridge: 0.01
command: cfsr-distill --env CFSR/RandomReachObstacle-v0 --student linear -n 120000
  --iterations 3 --n-val 20 --workers 1 -o dlin/obstacle
best_round: 3
train_seeds: 100000-100289
validation_seeds: 20000-20019
