algo: ppo
env_wrapper:
  training.residual.PriorHandover:
    radius: 0.2
    prior: greedy
    shield: navigation
    shield_band:
    - 0.11
    - 0.14
    fallback: navigation
    fallback_window: 100
    fallback_progress: 0.01
