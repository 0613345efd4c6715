# PPO hyperparameters (rl-baselines3-zoo format); see sac.yml for the conventions.
default:
  policy: MlpPolicy
  n_envs: 4
  n_timesteps: !!float 1e6
  normalize: true
  learning_rate: !!float 3e-4
  n_steps: 1024
  batch_size: 256
  n_epochs: 10
  gamma: 0.98
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  policy_kwargs: "dict(net_arch=dict(pi=[256, 256], vf=[256, 256]), log_std_init=-1.0)"

CFSR/RandomReach-v0:
  n_timesteps: !!float 1e6

CFSR/RandomReachObstacle-v0:
  n_timesteps: !!float 2e6
