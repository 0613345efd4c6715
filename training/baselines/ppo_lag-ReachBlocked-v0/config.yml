!!python/object/apply:collections.OrderedDict
- - - batch_size
    - 256
  - - callback
    - - training.callbacks.ReachCurveCallback:
          eval_freq: 25000
          n_episodes: 20
  - - clip_range
    - 0.2
  - - cost_limit
    - 0.02
  - - ent_coef
    - 0.0
  - - env_wrapper
    - - training.residual.GreedyResidual:
          fade_radius: 0.05
          prior: navigation
          scale: 0.5
  - - gae_lambda
    - 0.95
  - - gamma
    - 0.99
  - - lagrangian_init
    - 0.5
  - - lagrangian_lr
    - 0.5
  - - learning_rate
    - lin_1e-4
  - - max_grad_norm
    - 0.5
  - - n_envs
    - 4
  - - n_epochs
    - 10
  - - n_steps
    - 512
  - - n_timesteps
    - 1000000.0
  - - normalize
    - '{''norm_obs'': True, ''norm_reward'': True, ''clip_reward'': float(''inf'')}'
  - - policy
    - MlpPolicy
  - - policy_kwargs
    - dict(log_std_init=-1.5, net_arch=dict(pi=[256, 256], vf=[256, 256]))
  - - target_kl
    - 0.02
