command: python -m rl_zoo3.train --algo ppo --env CFSR/RandomReach-v0 --gym-packages
  cfsr_gym -conf training/hyperparams/ppo.yml --seed 2 --vec-env subproc --num-threads
  1 -f logs --eval-freq 100000 --eval-episodes 5 --save-freq 50000
command_as_logged: python -m rl_zoo3.train --algo ppo --env CFSR/RandomReach-v0 --gym-packages
  cfsr_gym -conf training/hyperparams/ppo.yml --seed 2 --vec-env subproc --num-threads
  1 -f logs --eval-freq 100000 --eval-episodes 5 --save-freq 50000
algo: ppo
env: CFSR/RandomReach-v0
seed: 2
n_timesteps_yaml: 600000.0
n_timesteps_flag: -1
model_num_timesteps: 600004
initial_model: null
curve_seeds: 20000-20009
curve_eval_freq: 50000
picked_at:
  timesteps: 600004
  row:
    timesteps: 600004.0
    wall_s: 2578.5
    n: 10.0
    success_5mm: 1.0
    success_1cm: 1.0
    success_5cm: 1.0
    env_success: 1.0
    collision: 0.0
    diverged: 0.0
    final_d_mean_m: 0.0030003344507571273
    final_d_median_m: 0.002978663829526436
    fuel_kg_mean: 0.09858418401987382
residual_scale: null
residual_prior: null
notes: 'Trained before the reward and adaptation changes of later rounds (config.yml
  is the YAML of that time: normalize without clip_reward). Seeds 0, 1, 2 were run
  with this command (--seed 0/1/2); seed 2 was picked (curves/).'
