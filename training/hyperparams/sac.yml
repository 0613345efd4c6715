# SAC hyperparameters (rl-baselines3-zoo format): one block per env id, merged over `default:`.
# `policy_kwargs` / `replay_buffer_kwargs` are Python literals (parsed with ast.literal_eval, `dict(...)`
# allowed); `her: true` switches to the goal-conditioned Dict observation and SB3's HerReplayBuffer.
default:
  policy: MlpPolicy
  n_timesteps: !!float 1e5
  learning_rate: !!float 1e-3
  buffer_size: 300000
  batch_size: 256
  gamma: 0.98
  tau: 0.02
  train_freq: 1
  gradient_steps: 1
  learning_starts: 1000
  ent_coef: auto
  policy_kwargs: "dict(net_arch=[256, 256])"

# The bundled baseline (training/baselines/sac-RandomReach-v0) was trained with these settings and
# `-n 150000` (stopped at 90k steps, 33 min on 2 shared CPU cores; the EvalCallback best model, at 50k
# steps, is bundled). A second run with normalize "{'norm_obs': True, 'norm_reward': False}" and a
# collision penalty of 250 (env kwarg reward_weights) was worse on the validation seeds.
CFSR/RandomReach-v0:
  n_timesteps: !!float 1.5e5

CFSR/RandomReachObstacle-v0:
  n_timesteps: !!float 2e5

CFSR/Reach-v0:
  n_timesteps: !!float 5e4

CFSR/ReachObstacle-v0:
  n_timesteps: !!float 5e4

# Goal-conditioned variant (SAC + HER on the Dict observation): add `-params her:True` on the command line,
# e.g. `cfsr-train --algo sac --env CFSR/RandomReach-v0 -params her:True policy:MultiInputPolicy`.
