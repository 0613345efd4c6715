# TD3 hyperparameters (rl-baselines3-zoo format); see sac.yml for the conventions.
default:
  policy: MlpPolicy
  n_timesteps: !!float 1e5
  learning_rate: !!float 1e-3
  buffer_size: 300000
  batch_size: 256
  gamma: 0.98
  tau: 0.005
  train_freq: 1
  gradient_steps: 1
  learning_starts: 1000
  noise_type: normal
  noise_std: 0.1
  policy_kwargs: "dict(net_arch=[256, 256])"

CFSR/RandomReach-v0:
  n_timesteps: !!float 1e5

CFSR/RandomReachObstacle-v0:
  n_timesteps: !!float 2e5
