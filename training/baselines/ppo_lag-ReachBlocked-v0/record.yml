command: cfsr-train --algo ppo_lag --env CFSR/ReachBlocked-v0 -conf training/hyperparams/ppo_lag.yml
  --seed 1 --vec-env subproc --num-threads 1 -f logs --eval-freq -1 --eval-episodes
  5 --save-freq 25000 -n 200000
command_as_logged: cfsr-train --algo ppo_lag --env CFSR/ReachBlocked-v0 -conf training/hyperparams/ppo_lag.yml
  --seed 0 --vec-env subproc --num-threads 1 -f logs --eval-freq -1 --eval-episodes
  5 --save-freq 25000
algo: ppo_lag
env: CFSR/ReachBlocked-v0
seed: 1
n_timesteps_yaml: 1000000.0
n_timesteps_flag: 200000
model_num_timesteps: 25004
initial_model: null
curve_seeds: 20000-20019
curve_eval_freq: 25000
picked_at:
  timesteps: 25004
  row:
    timesteps: 25004.0
    wall_s: 83.7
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
    final_d_mean_m: 0.004925259817433403
    final_d_median_m: 0.004926862723749076
    fuel_kg_mean: 0.0311876446161433
residual_scale: 0.5
residual_prior: navigation
residual_fade_radius: 0.05
notes: 'Residual on the navigation prior with the fade (env_wrapper in config.yml:
  GreedyResidual scale 0.5, prior navigation, fade_radius 0.05; cost_limit 0.02, lagrangian_lr
  0.5), from scratch, seeds 0, 1, 2 (-n 200000 each); picked across the three seeds''
  trained curve points by training.callbacks.curve_score on validation seeds 20000-20019:
  seed 1 at 25k (seed 1 was 1.0 at every point from 25k to 200k; seed 0''s best 0.95
  at 175k, seed 2''s 0.95 at 25k, 150k-200k). The starting point (the prior, 1.0 on
  all three) is not a candidate.'
