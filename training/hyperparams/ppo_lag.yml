# PPO-Lagrangian (training/ppo_lag.py) in rl-baselines3-zoo's format, one block per env id:
#   cfsr-train --algo ppo_lag --env CFSR/ReachBlocked-v0 --seed 0 --vec-env subproc
# (zoo checks --algo against its table before it imports --gym-packages, so `python -m rl_zoo3.train
# --algo ppo_lag` cannot find it; cfsr-train adds it to the table first and then runs the same zoo run).
# PPO's settings of ppo.yml plus the constraint: the mean episode cost (steps in collision, diverged or
# inside a keep-out zone, info["cost"]) must stay <= cost_limit; the multiplier starts at lagrangian_init and
# moves by lagrangian_lr per unit of episode cost over the limit, once per rollout (n_steps x n_envs steps).
CFSR/RandomReach-v0: &lag
  n_envs: 4
  n_timesteps: !!float 6e5
  policy: 'MlpPolicy'
  normalize: "{'norm_obs': True, 'norm_reward': True, 'clip_reward': float('inf')}"
  n_steps: 512
  batch_size: 256
  gamma: 0.99
  gae_lambda: 0.95
  n_epochs: 10
  learning_rate: lin_3e-4
  ent_coef: 0.0
  clip_range: 0.2
  max_grad_norm: 0.5
  policy_kwargs: "dict(log_std_init=-1.0, net_arch=dict(pi=[256, 256], vf=[256, 256]))"
  cost_limit: 1.0
  # 0.05 (first run, from the obstacle PPO bundle) took λ to 80 in 125k steps at ~25 cost per episode, and
  # the policy forgot how to reach (validation safe success 0.6 -> 0.0; docs/results/ppo_lag_run1_curve.csv):
  # ~0.05 of λ per rollout at that excess, as OmniSafe's Adam-stepped multiplier moves
  lagrangian_lr: 0.002
  lagrangian_init: 0.5
  callback:
    - training.callbacks.ReachCurveCallback:
        eval_freq: 50000
        n_episodes: 10

# The avoidance tasks: a residual on the navigation prior (training/residual.py, training.greedy.
# NavigationReachAgent: the greedy reach round the keep-out zones; the evaluation adds the same prior when it
# loads the model), so what is learnt is a correction of a reactive avoider; curve on 20 validation tasks
# every 25k steps (safe success decides the best point). Both shipped ppo_lag bundles were trained on these
# blocks; an earlier round's ppo_lag-RandomReachObstacle-v0 sat on the obstacle-blind greedy prior (the blocks
# without `prior`), which drives straight into the blocking obstacle of ReachBlocked-v0, where its residual
# learners stayed at 0-5 % safe success (RESULTS.md).
CFSR/RandomReachObstacle-v0: &avoid
  <<: *lag
  n_timesteps: !!float 1e6
  # fade_radius: the residual's weight falls linearly to 0 over the last 5 cm, where the prior alone ends
  # within 5 mm; chosen on development tasks 100-119, where the previous round's ReachBlocked bundle went
  # from 18/20 safe (one tool-target contact, one 5-mm miss) to 20/20 with the fade added at evaluation
  env_wrapper:
    - training.residual.GreedyResidual:
        scale: 0.5
        prior: navigation
        fade_radius: 0.05
  # smaller steps than the from-scratch blocks: at lin_3e-4 and no KL stop the first residual run moved the
  # policy by KL 0.06 per update (46 % of samples clipped) and drifted off the prior's reaching
  learning_rate: lin_1e-4
  target_kl: 0.02
  policy_kwargs: "dict(log_std_init=-1.5, net_arch=dict(pi=[256, 256], vf=[256, 256]))"
  # A limit that binds: an episode that collides costs >= 1, so cost_limit 1.0 allowed a collision in every
  # episode and λ only decayed (0.5 -> ~0.2 over the first round's 300k steps, ppo_lag = ppo with a smaller
  # reward weight). 0.02 per episode is below the 5 %-collision bar; lagrangian_lr 0.5 moves λ by ~0.02 per
  # rollout at one collision in 15 episodes and lets it decay to 0 in ~100k steps of zero cost.
  cost_limit: 0.02
  lagrangian_lr: 0.5
  callback:
    - training.callbacks.ReachCurveCallback:
        eval_freq: 25000
        n_episodes: 20

# The blocked task: a residual on the navigation prior (training.greedy.NavigationReachAgent), which goes
# round the keep-out zones itself; the greedy prior drives straight into the blocking obstacle, and its
# residual learners stayed at 0-5 % safe success there (RESULTS.md).
CFSR/ReachBlocked-v0:
  <<: *avoid
  env_wrapper:
    - training.residual.GreedyResidual:
        scale: 0.5
        prior: navigation
        fade_radius: 0.05

# The other ids have no obstacle (cost = collisions and divergence only) or one fixed scene; blocks for
# completeness, so that every registered id trains with the same command.

CFSR/Reach-v0:
  <<: *lag
  n_timesteps: !!float 2e5

CFSR/ReachObstacle-v0:
  <<: *lag
  n_timesteps: !!float 2e5

CFSR/ReachClient-v0:
  <<: *lag
  n_timesteps: !!float 2e5

CFSR/RandomReachClient-v0:
  <<: *lag

# 110-float observation (8 obstacle slots with a shape code): policies of the other ids do not load here
CFSR/ReachClutter-v0:
  <<: *lag
