# SAC hyperparameters in rl-baselines3-zoo's own format (one block per env id, no `default:`), used as
#   python -m rl_zoo3.train --algo sac --env CFSR/RandomReach-v0 --gym-packages cfsr_gym \
#       -conf training/hyperparams/sac.yml
# Settings after zoo's SAC for the PyBullet robots (gSDE with a small initial std, 8 gradient steps per
# 8 env steps), with obs normalisation since the observation mixes metres, radians and kilograms.
# γ must stay <= cfsr_gym.envs.task.max_safe_discount() (0.9907; tests/test_rl_task.py checks it).
CFSR/RandomReach-v0: &reach
  n_timesteps: !!float 2e5
  policy: 'MlpPolicy'
  normalize: "{'norm_obs': True, 'norm_reward': False}"
  learning_rate: !!float 7.3e-4
  buffer_size: 300000
  batch_size: 256
  gamma: 0.98
  tau: 0.02
  train_freq: 8
  gradient_steps: 8
  learning_starts: 5000
  ent_coef: 'auto'
  use_sde: True
  policy_kwargs: "dict(log_std_init=-3, net_arch=[256, 256])"
  callback:
    - training.callbacks.ReachCurveCallback:
        eval_freq: 10000
        n_episodes: 10

CFSR/RandomReachObstacle-v0:
  <<: *reach

CFSR/Reach-v0:
  <<: *reach
  n_timesteps: !!float 5e4

CFSR/ReachObstacle-v0:
  <<: *reach
  n_timesteps: !!float 5e4

CFSR/ReachClient-v0:
  <<: *reach
  n_timesteps: !!float 5e4

CFSR/ReachBlocked-v0:
  <<: *reach

CFSR/RandomReachClient-v0:
  <<: *reach

# 110-float observation (8 obstacle slots with a shape code): policies of the other ids do not load here
CFSR/ReachClutter-v0:
  <<: *reach
