algo: ppo
env_wrapper:
  training.residual.PriorHandover:
    radius: 0.2
    prior: greedy
