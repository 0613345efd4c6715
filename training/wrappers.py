"""Wrappers used by training and evaluation.

:class:`DivergenceGuard` is a workaround: the closed loop raises ``FloatingPointError`` ("closed loop
diverged") from ``ClosedLoop.step`` and ``CFSREnv.step`` lets it escape instead of terminating the episode on
a non-finite state as the env's contract says (SPEC §7). The guard turns the exception into that
termination (reward ``penalty``, ``info["is_nonfinite"] = True``) so one diverging episode neither kills a
training run nor an evaluation. Remove it once the env catches the error itself.
"""

from __future__ import annotations

import warnings
from typing import Any

import gymnasium as gym
import numpy as np

#: Per-step info arrays and their sizes, filled with zeros when the very first step diverges.
_ARRAY_KEYS = {
    "effort": 12,
    "effort_max": 12,
    "coupling_wrench": 6,
    "coupling_velocity": 6,
    "tracking_error": 12,
    "tau": 12,
}


class DivergenceGuard(gym.Wrapper):
    """Terminate the episode (reward ``penalty``) when the simulation raises ``FloatingPointError``.

    Args:
        env: the env to guard.
        penalty: reward of the diverged step (default: the collision penalty, -50).
    """

    def __init__(self, env: gym.Env, penalty: float = -50.0) -> None:
        super().__init__(env)
        self.penalty = float(penalty)
        self.n_diverged = 0
        self._last_obs: Any = None
        self._last_info: dict = {}

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self._last_obs, self._last_info = obs, dict(info)
        return obs, info

    def step(self, action):
        try:
            obs, reward, terminated, truncated, info = self.env.step(action)
        except FloatingPointError as exc:
            self.n_diverged += 1
            warnings.warn(
                f"DivergenceGuard: episode terminated after the simulation diverged ({str(exc)[:80]}...); "
                f"{self.n_diverged} so far in this env",
                RuntimeWarning,
                stacklevel=2,
            )
            info = dict(self._last_info)
            for key, n in _ARRAY_KEYS.items():
                info.setdefault(key, np.zeros(n))
            info.update(is_success=False, is_collision=False, is_nonfinite=True, diverged=True)
            return self._last_obs, self.penalty, True, False, info
        self._last_obs, self._last_info = obs, info
        return obs, reward, terminated, truncated, info
