command: cfsr-train --algo ppo_lag --env CFSR/RandomReachObstacle-v0 -conf training/hyperparams/ppo_lag.yml
  --seed 0 --vec-env subproc --num-threads 1 -f logs --eval-freq -1 --eval-episodes
  5 --save-freq 25000
command_as_logged: cfsr-train --algo ppo_lag --env CFSR/RandomReachObstacle-v0 -conf
  training/hyperparams/ppo_lag.yml --seed 0 --vec-env subproc --num-threads 1 -f logs
  --eval-freq -1 --eval-episodes 5 --save-freq 25000
algo: ppo_lag
env: CFSR/RandomReachObstacle-v0
seed: 0
n_timesteps_yaml: 1000000.0
n_timesteps_flag: -1
model_num_timesteps: 125004
initial_model: null
curve_seeds: 20000-20019
curve_eval_freq: 25000
picked_at:
  timesteps: 125004
  row:
    timesteps: 125004.0
    wall_s: 692.0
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
    final_d_mean_m: 0.0035708447997779983
    final_d_median_m: 0.004391092594597414
    fuel_kg_mean: 0.03595943063569264
residual_scale: 0.5
residual_prior: navigation
notes: 'Residual on the navigation prior (env_wrapper in config.yml: GreedyResidual
  scale 0.5, prior navigation), from scratch, seed 0, stopped at 325k steps of the
  YAML''s 1M (its linear learning-rate schedule; the session''s budget); picked by
  the curve''s validation safe success (seeds 20000-20019) at 125k. The curve''s first
  point, the prior with a near-zero residual, was already 1.0: the residual fell to
  0.65 (25k), reached 1.0 at 125k and stayed at 0.8-0.95 after, its fuel rising from
  0.017 to 0.036-0.041 kg. Replaces the previous round''s bundle (residual on the
  greedy prior, 0.75 on validation; git history). What it adds over the prior alone:
  RESULTS.md.'
