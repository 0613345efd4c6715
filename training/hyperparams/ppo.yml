# PPO hyperparameters in rl-baselines3-zoo's own format (one block per env id, no `default:`), used as
#   python -m rl_zoo3.train --algo ppo --env CFSR/RandomReach-v0 --gym-packages cfsr_gym \
#       -conf training/hyperparams/ppo.yml --vec-env subproc
# γ must stay <= cfsr_gym.envs.task.max_safe_discount() (0.9906 for the default reward), so that a
# collision is never worth more than staying alive, and VecNormalize must not clip the reward (clip_reward
# inf: it only scales it then), so that this holds for the reward PPO trains on (tests/test_rl_task.py
# checks every file).
CFSR/RandomReach-v0: &reach
  n_envs: 4
  n_timesteps: !!float 6e5
  policy: 'MlpPolicy'
  normalize: "{'norm_obs': True, 'norm_reward': True, 'clip_reward': float('inf')}"
  n_steps: 512
  batch_size: 256
  gamma: 0.99
  gae_lambda: 0.95
  n_epochs: 10
  # Linear decay to 0: at a constant 3e-4 the validation success peaked at 300k steps (10/10 within 5 cm)
  # and collapsed to 0/10 by 550k (docs/results/ppo_constant_lr_curve.csv).
  learning_rate: lin_3e-4
  ent_coef: 0.0
  clip_range: 0.2
  max_grad_norm: 0.5
  policy_kwargs: "dict(log_std_init=-1.0, net_arch=dict(pi=[256, 256], vf=[256, 256]))"
  # Success at 5 mm / 1 cm / 5 cm on 10 fixed validation tasks every 50k steps -> reach_curve.csv
  callback:
    - training.callbacks.ReachCurveCallback:
        eval_freq: 50000
        n_episodes: 10

# The avoidance tasks: the same residual on the navigation prior as ppo_lag.yml's (training/residual.py), the
# same budget and curve, so that the constrained learner is compared with plain PPO on equal terms; plain
# PPO does not see info["cost"], only the reward's keep-out and collision terms. The previous round's bundle
# ppo-RandomReachObstacle-v0 was trained on the greedy prior (this block without `prior`; its config.yml).
CFSR/RandomReachObstacle-v0: &avoid
  <<: *reach
  n_timesteps: !!float 1e6
  # fade_radius as ppo_lag.yml's: the residual's weight falls to 0 over the last 5 cm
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
  callback:
    - training.callbacks.ReachCurveCallback:
        eval_freq: 25000
        n_episodes: 20

CFSR/ReachBlocked-v0:
  <<: *avoid

CFSR/Reach-v0:
  <<: *reach
  n_timesteps: !!float 2e5

CFSR/ReachObstacle-v0:
  <<: *reach
  n_timesteps: !!float 2e5

CFSR/ReachClient-v0:
  <<: *reach
  n_timesteps: !!float 2e5

CFSR/RandomReachClient-v0:
  <<: *reach

# 110-float observation (8 obstacle slots with a shape code): policies of the other ids do not load here
CFSR/ReachClutter-v0:
  <<: *reach
