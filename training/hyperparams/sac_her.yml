# SAC + HER on the goal-conditioned variant (Dict observation, `compute_reward` relabels the approach
# distance and the success bonus), rl-baselines3-zoo format:
#   python -m rl_zoo3.train --algo sac --env CFSR/RandomReach-v0 --gym-packages cfsr_gym \
#       -conf training/hyperparams/sac_her.yml
# No VecNormalize: HER relabels raw goals. γ <= max_safe_discount() as everywhere.
CFSR/RandomReach-v0: &reach
  n_timesteps: !!float 2e5
  policy: 'MultiInputPolicy'
  env_kwargs:
    goal_conditioned: True
  replay_buffer_class: HerReplayBuffer
  replay_buffer_kwargs: "dict(goal_selection_strategy='future', n_sampled_goal=4)"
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

CFSR/ReachObstacle-v0:
  <<: *reach

CFSR/ReachClient-v0:
  <<: *reach

CFSR/ReachBlocked-v0:
  <<: *reach

CFSR/RandomReachClient-v0:
  <<: *reach

# 110-float observation (8 obstacle slots with a shape code): policies of the other ids do not load here
CFSR/ReachClutter-v0:
  <<: *reach
