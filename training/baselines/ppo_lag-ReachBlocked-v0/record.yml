command: cfsr-train --algo ppo_lag --env CFSR/ReachBlocked-v0 -conf training/hyperparams/ppo_lag.yml
  --seed 0 --vec-env subproc --num-threads 1 -f logs --eval-freq -1 --eval-episodes
  5 --save-freq 25000
command_as_logged: cfsr-train --algo ppo_lag --env CFSR/ReachBlocked-v0 -conf training/hyperparams/ppo_lag.yml
  --seed 0 --vec-env subproc --num-threads 1 -f logs --eval-freq -1 --eval-episodes
  5 --save-freq 25000
algo: ppo_lag
env: CFSR/ReachBlocked-v0
seed: 0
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
    wall_s: 1780.3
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
    final_d_mean_m: 0.0031145445148704773
    final_d_median_m: 0.002951325601754348
    fuel_kg_mean: 0.062158426209529716
residual_scale: 0.5
residual_prior: navigation
notes: 'Residual on the navigation prior (env_wrapper in config.yml: GreedyResidual
  scale 0.5, prior navigation), from scratch, seed 0, stopped at 325k steps of the
  YAML''s 1M (its linear learning-rate schedule; the session''s budget); picked by
  the curve''s validation safe success (seeds 20000-20019) at 300k. The curve''s first
  point, the prior with a near-zero residual, was already 0.95: the residual first
  fell to 0.25 (25k) and came back (1.0 at 250k and 300k) while its fuel rose from
  0.019 to 0.062 kg. What it adds over the prior alone: RESULTS.md.'
