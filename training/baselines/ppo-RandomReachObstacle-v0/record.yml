command: 'python -m rl_zoo3.train --algo ppo --env CFSR/RandomReachObstacle-v0 --gym-packages
  cfsr_gym -conf training/hyperparams/ppo.yml --seed 0 --vec-env subproc --num-threads
  1 -f logs --eval-freq 100000 --eval-episodes 5 --save-freq 50000 -n 250000 -i init_obs2/model.zip
  -params ''callback:[{''"''"''training.callbacks.ReachCurveCallback''"''"'': {''"''"''eval_freq''"''"'':
  25000, ''"''"''n_episodes''"''"'': 10}}]'''
command_as_logged: 'python -m rl_zoo3.train --algo ppo --env CFSR/RandomReachObstacle-v0
  --gym-packages cfsr_gym -conf training/hyperparams/ppo.yml --vec-env subproc --num-threads
  1 --seed 0 -n 250000 -f logs --eval-freq 100000 --eval-episodes 5 --save-freq 50000
  -i init_obs2/model.zip -params callback:[{''training.callbacks.ReachCurveCallback'':
  {''eval_freq'': 25000, ''n_episodes'': 10}}]'
algo: ppo
env: CFSR/RandomReachObstacle-v0
seed: 0
n_timesteps_yaml: 600000.0
n_timesteps_flag: 250000
model_num_timesteps: 25004
initial_model: init_obs2/model.zip
curve_seeds: 20000-20009
curve_eval_freq: 25000
picked_at:
  timesteps: 25004
  row:
    timesteps: 25004.0
    wall_s: 43.6
    n: 10.0
    success_5mm: 0.8
    success_1cm: 0.8
    success_5cm: 0.8
    env_success: 0.8
    collision: 0.2
    diverged: 0.0
    final_d_mean_m: 0.005554165511525492
    final_d_median_m: 0.003042418779842607
    fuel_kg_mean: 0.04634370104401387
residual_scale: null
notes: ''
