env_id: CFSR/ReachBlocked-v0
n_labels: 80000
iterations: 1
out: dlin/blocked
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
command: cfsr-distill --env CFSR/ReachBlocked-v0 --student linear -n 80000 --iterations
  1 --n-val 20 --workers 1 -o dlin/blocked
best_round: 0
train_seeds: 100000-100186
validation_seeds: 20000-20019
