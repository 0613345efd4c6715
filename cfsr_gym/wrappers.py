"""Wrappers for users of other RL conventions.

:class:`SafetyGymnasiumStep` gives Safety-Gymnasium's step signature (Ji et al., *Safety-Gymnasium*, NeurIPS
2023 Datasets & Benchmarks): ``step`` returns ``(obs, reward, cost, terminated, truncated, info)`` with the
cost as a separate float, so code written for safe-RL libraries (OmniSafe, FSRL, ...) runs on cfsr-gym.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym

__all__ = ["SafetyGymnasiumStep"]


class SafetyGymnasiumStep(gym.Wrapper):
    """``step(action) -> (obs, reward, cost, terminated, truncated, info)``; ``cost = float(info["cost"])``
    (1.0 on a step that collided, entered a keep-out zone or diverged: :mod:`cfsr_gym.envs.cfsr_env`).
    ``reset`` is the wrapped env's. ``info`` still holds ``"cost"``.

    Example::

        env = SafetyGymnasiumStep(gym.make("CFSR/ReachBlocked-v0"))
        obs, info = env.reset(seed=0)
        obs, reward, cost, terminated, truncated, info = env.step(env.action_space.sample())
    """

    def step(self, action: Any) -> tuple[Any, float, float, bool, bool, dict]:  # type: ignore[override]
        obs, reward, terminated, truncated, info = self.env.step(action)
        if "cost" not in info:
            raise KeyError(
                f"{type(self.env.unwrapped).__name__} gave no info['cost']; SafetyGymnasiumStep needs an env "
                "that reports its cost per step (every CFSR/ env does)"
            )
        return obs, reward, float(info["cost"]), terminated, truncated, info
