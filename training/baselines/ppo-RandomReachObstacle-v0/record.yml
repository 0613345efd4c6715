command: python -m rl_zoo3.train --algo ppo --env CFSR/RandomReachObstacle-v0 --gym-packages
  cfsr_gym -conf training/hyperparams/ppo.yml --seed 0 --vec-env subproc --num-threads
  1 -f logs --eval-freq -1 --eval-episodes 5 --save-freq 25000
command_as_logged: cfsr-train --algo ppo --env CFSR/RandomReachObstacle-v0 -conf training/hyperparams/ppo.yml
  --seed 0 --vec-env subproc --num-threads 1 -f logs --eval-freq -1 --eval-episodes
  5 --save-freq 25000
algo: ppo
env: CFSR/RandomReachObstacle-v0
seed: 0
n_timesteps_yaml: 1000000.0
n_timesteps_flag: -1
model_num_timesteps: 250004
initial_model: null
curve_seeds: 20000-20019
curve_eval_freq: 25000
picked_at:
  timesteps: 250004
  row:
    timesteps: 250004.0
    wall_s: 1512.2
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
    final_d_mean_m: 0.002170509550923544
    final_d_median_m: 0.0020260042701597328
    fuel_kg_mean: 0.03135627407331371
residual_scale: 0.5
residual_prior: navigation
notes: 'Plain PPO, the reference of ppo_lag-RandomReachObstacle-v0: the same residual
  on the navigation prior, seed, budget and curve (stopped at 300k+ steps of the YAML''s
  1M, as that run was); picked by the curve''s validation safe success (seeds 20000-20019)
  at 250k. Its curve''s first point, the prior with a near-zero residual, was 0.90;
  it stayed at 0.95-1.0, its fuel rising from 0.017 to 0.031 kg at the picked point.
  Replaces the previous round''s bundle (residual on the greedy prior; git history).'
