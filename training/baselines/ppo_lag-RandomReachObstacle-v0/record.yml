command: cfsr-train --algo ppo_lag --env CFSR/RandomReachObstacle-v0 -conf training/hyperparams/ppo_lag.yml
  --seed 1 --vec-env subproc --num-threads 1 -f logs --eval-freq -1 --eval-episodes
  5 --save-freq 25000
command_as_logged: cfsr-train --algo ppo_lag --env CFSR/RandomReachObstacle-v0 -conf
  training/hyperparams/ppo_lag.yml --seed 1 --vec-env subproc --num-threads 1 -f logs
  --eval-freq -1 --eval-episodes 5 --save-freq 25000
algo: ppo_lag
env: CFSR/RandomReachObstacle-v0
seed: 1
n_timesteps_yaml: 1000000.0
n_timesteps_flag: -1
model_num_timesteps: 300004
initial_model: null
curve_seeds: 20000-20019
curve_eval_freq: 25000
picked_at:
  timesteps: 300004
  row:
    timesteps: 300004.0
    wall_s: 1499.2
    n: 20.0
    safe_success: 0.75
    keepout_breach: 0.2
    cost_mean: 13.45
    success_5mm: 0.95
    success_1cm: 0.95
    success_5cm: 0.95
    env_success: 0.95
    collision: 0.05
    diverged: 0.0
    final_d_mean_m: 0.0050401713066806604
    final_d_median_m: 0.0046585590372442455
    fuel_kg_mean: 0.010436423199494902
residual_scale: 0.5
residual_prior: greedy
notes: 'Residual on the greedy reach (env_wrapper in config.yml), from scratch, the
  same YAML and command for seeds 0, 1 and 2 (curves/). Picked across the three seeds
  by the curve callback''s validation safe success (seeds 20000-20019): seed 1 at
  300k steps, 0.75 (seed 0''s best 0.55 at 75k, the previous bundle; seed 2''s best
  0.60 at 200k). Seeds 1 and 2 were stopped at 325k and 350k steps (the session''s
  budget), seed 0 at 425k. The YAML block of that time had no `prior` (the greedy
  reach); ppo_lag.yml''s avoidance blocks are on the navigation prior since, so rerunning
  this command trains that; this bundle''s config.yml is the block it ran with.'
