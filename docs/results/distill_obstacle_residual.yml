# cfsr-distill run behind docs/results/distill_obstacle_residual_curve.csv (stopped by hand after round 2:
# validation safe success 0, 0, 0; distill.yml is only written at the end of a run, so this record is)
command: cfsr-distill --env CFSR/RandomReachObstacle-v0 -n 60000 --iterations 4 --residual-scale 2 --n-val 20
  --workers 2 -o distill/RandomReachObstacle-v0-residual
env_id: CFSR/RandomReachObstacle-v0
residual_scale: 2.0
beta: 0.5
epochs: 30
rounds_done: 3
labels: 36372
train_seeds: 100000-100082
validation_seeds: 20000-20019
stopped: after round 2 (the curve's rows 0-2), to give the CPU to other work
