command: cfsr-train --algo ppo_lag --env CFSR/ReachBlocked-v0 -conf training/hyperparams/ppo_lag.yml
  --seed 1 --vec-env subproc --num-threads 1 -f logs --eval-freq -1 --eval-episodes
  5 --save-freq 25000 -n 200000
command_as_logged: cfsr-train --algo ppo_lag --env CFSR/ReachBlocked-v0 -conf training/hyperparams/ppo_lag.yml
  --seed 1 -n 200000 --vec-env subproc --num-threads 1 -f logs --eval-freq -1 --eval-episodes
  5 --save-freq 25000
algo: ppo_lag
env: CFSR/ReachBlocked-v0
seed: 1
n_timesteps_yaml: 1000000.0
n_timesteps_flag: 200000
model_num_timesteps: 150004
initial_model: null
curve_seeds: 20000-20019
curve_eval_freq: 25000
picked_at:
  timesteps: 150004
  row:
    timesteps: 150004.0
    wall_s: 734.0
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
    final_d_mean_m: 0.004911223998887427
    final_d_median_m: 0.004933656992165594
    fuel_kg_mean: 0.03450137482122358
residual_scale: 0.5
residual_prior: navigation
residual_fade_radius: 0.05
notes: 'Retrained with the fixed cost critic (the critic''s training pairs kept from
  before SB3''s buffer re-layout; CHANGELOG). Residual on the navigation prior with
  the fade (env_wrapper in config.yml: GreedyResidual scale 0.5, prior navigation,
  fade_radius 0.05; cost_limit 0.02, lagrangian_lr 0.5), from scratch, seeds 0, 1,
  2 (-n 200000 each); picked across the three seeds'' trained curve points by training.callbacks.curve_score
  on validation seeds 20000-20019: seed 1 at 150k (safe success 1.0 at 25k, 50k, 125k,
  150k and 200k of seed 1 and 175k-200k of seed 2; the tie broken by the smallest
  mean final distance). The starting point (the prior, 1.0 on all three) is not a
  candidate.'
