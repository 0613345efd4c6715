algo: sac
env: CFSR/RandomReach-v0
env_kwargs: {}
hyperparams:
  policy: MlpPolicy
  n_timesteps: 150000
  learning_rate: 0.001
  buffer_size: 300000
  batch_size: 256
  gamma: 0.98
  tau: 0.02
  train_freq: 1
  gradient_steps: 1
  learning_starts: 1000
  ent_coef: auto
  policy_kwargs: dict(net_arch=[256, 256])
  n_envs: 1
