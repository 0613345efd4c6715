command: cfsr-train --algo ppo_lag --env CFSR/RandomReachObstacle-v0 -conf training/hyperparams/ppo_lag.yml
  --seed 0 --vec-env subproc --num-threads 1 -f logs --eval-freq -1 --eval-episodes
  5 --save-freq 25000 -n 150000
command_as_logged: cfsr-train --algo ppo_lag --env CFSR/RandomReachObstacle-v0 -conf
  training/hyperparams/ppo_lag.yml --seed 0 -n 150000 --vec-env subproc --num-threads
  1 -f logs --eval-freq -1 --eval-episodes 5 --save-freq 25000
algo: ppo_lag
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
    wall_s: 632.3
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
    final_d_mean_m: 0.004905839488396186
    final_d_median_m: 0.004923264400551687
    fuel_kg_mean: 0.021965594520865973
residual_scale: 0.5
residual_prior: navigation
residual_fade_radius: 0.05
notes: 'Retrained with the fixed cost critic (the critic''s training pairs kept from
  before SB3''s buffer re-layout; CHANGELOG). Residual on the navigation prior with
  the fade (env_wrapper in config.yml: GreedyResidual scale 0.5, prior navigation,
  fade_radius 0.05; cost_limit 0.02, lagrangian_lr 0.5), from scratch, seeds 0, 1,
  2 (-n 150000 each); picked across the three seeds'' trained curve points by training.callbacks.curve_score
  on validation seeds 20000-20019: seed 0 at 125k (safe success 1.0 at all of seed
  0''s points and at most of the others''; the tie broken by the smallest mean final
  distance). The starting point (the prior, 1.0) is not a candidate.'
