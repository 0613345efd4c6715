"""cfsr-gym: controlled-floating space robot simulator, Gymnasium benchmark and NSGA-II planner.

``import cfsr_gym`` registers the environment ids (``CFSR/Reach-v0``, ``CFSR/ReachObstacle-v0``,
``CFSR/RandomReach-v0``, ``CFSR/RandomReachObstacle-v0``). It does not import torch or SB3.
Conventions: :mod:`cfsr_gym.conventions`.
"""

from cfsr_gym.envs import ENV_IDS, register_envs

__version__ = "0.1.0"

register_envs()

__all__ = ["ENV_IDS", "register_envs", "__version__"]
