env_id: CFSR/ReachBlocked-v0
n_labels: 227000
iterations: 2
out: blocked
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
workers: 2
max_steps: null
planner_reference: true
residual_scale: null
prior: greedy
student: linear
handover: 0.2
ridge: 0.01
command: cfsr-distill --env CFSR/ReachBlocked-v0 --student linear --handover 0.2 -n
  227000 --iterations 2 --n-val 20 --workers 2 -o blocked
best_round: 1
train_seeds: 100000-100499
validation_seeds: 20000-20019
