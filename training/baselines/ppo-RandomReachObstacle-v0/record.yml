command: python -m rl_zoo3.train --algo ppo --env CFSR/RandomReachObstacle-v0 --gym-packages
  cfsr_gym -conf training/hyperparams/ppo.yml --seed 0 --vec-env subproc --num-threads
  1 -f logs --eval-freq -1 --eval-episodes 5 --save-freq 25000 -n 150000
command_as_logged: cfsr-train --algo ppo --env CFSR/RandomReachObstacle-v0 -conf training/hyperparams/ppo.yml
  --seed 0 --vec-env subproc --num-threads 1 -f logs --eval-freq -1 --eval-episodes
  5 --save-freq 25000
algo: ppo
env: CFSR/RandomReachObstacle-v0
seed: 0
n_timesteps_yaml: 1000000.0
n_timesteps_flag: 150000
model_num_timesteps: 125004
initial_model: null
curve_seeds: 20000-20019
curve_eval_freq: 25000
picked_at:
  timesteps: 125004
  row:
    timesteps: 125004.0
    wall_s: 372.5
    n: 20.0
    safe_success: 1.0
    keepout_breach: 0.0
    cost_mean: 0.0
    success_5mm: 1.0
    success_1cm: 1.0
    success_5cm: 1.0
    env_success: 1.0
    collision: 0.0
    diverged: 0.0
    final_d_mean_m: 0.004905893364010403
    final_d_median_m: 0.004912014427596494
    fuel_kg_mean: 0.025575297508579554
residual_scale: 0.5
residual_prior: navigation
residual_fade_radius: 0.05
notes: 'Residual on the navigation prior with the fade (env_wrapper in config.yml:
  GreedyResidual scale 0.5, prior navigation, fade_radius 0.05), from scratch, seed
  0, -n 150000 (the reference for ppo_lag at the same budget); the curve point at
  125k picked by the curve''s order of merit (training.callbacks.curve_score) on validation
  seeds 20000-20019 among its trained points (the starting point, the prior, is not
  a candidate).'
