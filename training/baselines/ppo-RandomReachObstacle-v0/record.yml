command: python -m rl_zoo3.train --algo ppo --env CFSR/RandomReachObstacle-v0 --gym-packages
  cfsr_gym -conf training/hyperparams/ppo.yml --seed 0 --vec-env subproc --num-threads
  1 -f logs --eval-freq -1 --eval-episodes 5 --save-freq 25000
command_as_logged: cfsr-train --algo ppo --env CFSR/RandomReachObstacle-v0 --seed
  0 --vec-env subproc --num-threads 1 -f logs --save-freq 25000 --eval-freq -1
algo: ppo
env: CFSR/RandomReachObstacle-v0
seed: 0
n_timesteps_yaml: 1000000.0
n_timesteps_flag: -1
model_num_timesteps: 425004
initial_model: null
curve_seeds: 20000-20019
curve_eval_freq: 25000
picked_at:
  timesteps: 425004
  row:
    timesteps: 425004.0
    wall_s: 3414.2
    n: 20.0
    safe_success: 0.5
    keepout_breach: 0.5
    cost_mean: 7.6
    success_5mm: 1.0
    success_1cm: 1.0
    success_5cm: 1.0
    env_success: 1.0
    collision: 0.0
    diverged: 0.0
    final_d_mean_m: 0.0016752961823034988
    final_d_median_m: 0.001537469335859601
    fuel_kg_mean: 0.019715984272542626
residual_scale: 0.5
residual_prior: greedy
notes: 'Plain PPO, the reference of ppo_lag-RandomReachObstacle-v0: the same residual
  on the greedy reach, YAML block, seed and budget (stopped at 425k steps, as that
  run was). Replaces the previous obstacle bundle (the RandomReach policy fine-tuned
  25k steps), which reached but did not avoid. Picked by the curve callback (safe
  success first) on validation seeds 20000-20019.'
