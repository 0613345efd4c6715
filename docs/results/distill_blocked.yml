env_id: CFSR/ReachBlocked-v0
n_labels: 40000
iterations: 0
out: dblocked/run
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
command: cfsr-distill --env CFSR/ReachBlocked-v0 -n 40000 --iterations 0 --workers
  1 --n-val 20 -o dblocked/run
best_round: 0
train_seeds: 100000-100114
validation_seeds: 20000-20019
