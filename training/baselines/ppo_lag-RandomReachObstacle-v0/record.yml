command: cfsr-train --algo ppo_lag --env CFSR/RandomReachObstacle-v0 -conf training/hyperparams/ppo_lag.yml
  --seed 0 --vec-env subproc --num-threads 1 -f logs --eval-freq -1 --eval-episodes
  5 --save-freq 25000
command_as_logged: cfsr-train --algo ppo_lag --env CFSR/RandomReachObstacle-v0 --seed
  0 --vec-env subproc --num-threads 1 -f logs --save-freq 25000 --eval-freq -1
algo: ppo_lag
env: CFSR/RandomReachObstacle-v0
seed: 0
n_timesteps_yaml: 1000000.0
n_timesteps_flag: -1
model_num_timesteps: 75004
initial_model: null
curve_seeds: 20000-20019
curve_eval_freq: 25000
picked_at:
  timesteps: 75004
  row:
    timesteps: 75004.0
    wall_s: 355.4
    n: 20.0
    safe_success: 0.55
    keepout_breach: 0.45
    cost_mean: 12.15
    success_5mm: 1.0
    success_1cm: 1.0
    success_5cm: 1.0
    env_success: 1.0
    collision: 0.0
    diverged: 0.0
    final_d_mean_m: 0.004399051113944644
    final_d_median_m: 0.00467374042006754
    fuel_kg_mean: 0.0069445570106167875
residual_scale: 0.5
notes: 'Residual on the greedy reach (env_wrapper in config.yml), from scratch, seed
  0 only (budget: one seed per task fitted this round). Stopped at 425k of the YAML''s
  1M steps (model files up to rl_model_425000_steps); the curve was flat at safe success
  0.45-0.55 from 50k on. Picked by the curve callback (safe success first) on validation
  seeds 20000-20019. A first residual run at learning_rate lin_3e-4 without target_kl
  drifted (docs/results/ppo_lag_residual_run1_curve.csv) and was stopped at 160k.'
