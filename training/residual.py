"""Residual policy learning on a reaching prior (Silver et al. 2018, *Residual Policy Learning*;
Johannink et al. 2019, *Residual Reinforcement Learning for Robot Control*).

The learner does not command the robot from scratch: it adds a correction to a damped-least-squares reach,
the obstacle-blind :class:`~training.greedy.GreedyReachAgent` (``prior: greedy``, the default) or its
obstacle-aware :class:`~training.greedy.NavigationReachAgent` (``prior: navigation``)::

    a = clip(a_prior(obs) + scale · a_residual, -1, 1)

so the learner starts from a policy that already reaches (the greedy prior reaches every RandomReachObstacle
task within 5 mm but enters a keep-out zone on about a third; the navigation prior avoids). Two places use
it, one
rule (:func:`residual_action`):

* training: the env wrapper :class:`GreedyResidual`, set in a zoo YAML block by ``env_wrapper`` (the
  learner's action space stays ``Box(-1, 1, (6 + n,))``, the residual in the same normalised units);
* evaluation: :class:`ResidualAgent`, which :func:`training.agents.load_model` builds when the run's
  ``config.yml`` names the wrapper, so a bundle trained this way runs like any other (``bundled:ppo_lag``).

With ``scale`` 0 the policy is the prior; the action head of SB3's policies starts near 0 (orthogonal
init, gain 0.01), so training starts from the prior's behaviour, not from a random arm.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from training.greedy import GreedyReachAgent, NavigationReachAgent

__all__ = [
    "PRIORS",
    "GreedyResidual",
    "ResidualAgent",
    "make_prior",
    "residual_action",
    "residual_config",
]

#: The wrapper's import path, as a zoo YAML names it (``env_wrapper``).
WRAPPER_PATH = "training.residual.GreedyResidual"
#: Residual weight when the YAML gives none.
DEFAULT_SCALE = 0.5
#: The priors a residual can sit on (the wrapper's ``prior``): the obstacle-blind greedy reach (the default,
#: what every earlier residual bundle was trained on) and its navigation-function variant, which goes round
#: the keep-out zones itself (:class:`~training.greedy.NavigationReachAgent`).
PRIORS = {"greedy": GreedyReachAgent, "navigation": NavigationReachAgent}
DEFAULT_PRIOR = "greedy"


def make_prior(name: str, env: gym.Env) -> GreedyReachAgent:
    """The prior agent ``name`` (a key of :data:`PRIORS`) on ``env``."""
    if name not in PRIORS:
        raise ValueError(f"unknown residual prior {name!r}: choose one of {sorted(PRIORS)}")
    return PRIORS[name](env)


def residual_action(prior: np.ndarray, residual: np.ndarray, scale: float) -> np.ndarray:
    """``clip(prior + scale · residual, -1, 1)`` in the env's normalised action units (float32). A residual
    outside [-1, 1] acts as its bound (the env's own rule for actions); NaN/inf stay, so the env raises."""
    r = np.asarray(residual, dtype=np.float64)
    r = np.where(np.isfinite(r), np.clip(r, -1.0, 1.0), r)
    return np.clip(np.asarray(prior, dtype=np.float64) + float(scale) * r, -1.0, 1.0).astype(np.float32)


def _check_scale(scale: float) -> float:
    scale = float(scale)
    if not np.isfinite(scale) or scale <= 0.0:
        raise ValueError(f"GreedyResidual scale must be a finite number > 0, got {scale}")
    return scale


class GreedyResidual(gym.Wrapper):
    """The env with the learner's action read as a residual on a prior (module docstring).

    Args:
        env: a CFSR env (or a wrapper of one).
        scale: weight of the residual (the largest change it can make, in normalised action units).
        prior: which prior the residual corrects (a key of :data:`PRIORS`).
    """

    def __init__(self, env: gym.Env, scale: float = DEFAULT_SCALE, prior: str = DEFAULT_PRIOR) -> None:
        super().__init__(env)
        self.scale = _check_scale(scale)
        self.prior_name = prior
        self.prior = make_prior(prior, env)
        self._obs: Any = None

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self._obs = obs
        self.prior.predict(obs, episode_start=np.array([True]))  # the prior reads the new task's model
        return obs, info

    def step(self, action):
        if self._obs is None:
            raise RuntimeError("GreedyResidual.step before reset: call env.reset() first")
        a = np.asarray(action)
        if a.shape != self.action_space.shape:
            raise ValueError(f"action must have shape {self.action_space.shape}, got {a.shape}")
        prior, _ = self.prior.predict(self._obs)
        obs, reward, terminated, truncated, info = self.env.step(residual_action(prior, a, self.scale))
        self._obs = obs
        return obs, reward, terminated, truncated, info


class ResidualAgent:
    """A learned residual policy and its prior behind one SB3 ``predict`` (the evaluation's side of
    :class:`GreedyResidual`).

    Args:
        policy: the learner (an :class:`~training.agents.SB3Agent`, normalising its observations itself).
        env: the env the episode runs in (the prior reads its nominal model).
        scale: the residual's weight it was trained with.
        prior: the prior it was trained on (a key of :data:`PRIORS`).
    """

    def __init__(self, policy: Any, env: Any, scale: float, prior: str = DEFAULT_PRIOR) -> None:
        self.policy = policy
        self.model = getattr(policy, "model", None)  # spaces, for the agent checks
        self.prior = make_prior(prior, env)
        self.scale = _check_scale(scale)

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = True):
        res, state = self.policy.predict(
            observation, state=state, episode_start=episode_start, deterministic=deterministic
        )
        prior, _ = self.prior.predict(observation, episode_start=episode_start)
        return residual_action(prior, res, self.scale), state


def residual_config(env_wrapper: Any) -> tuple[float, str] | None:
    """``(scale, prior)`` that a zoo ``env_wrapper`` entry (a name, a ``{name: kwargs}`` dict or a list of
    them) gives :class:`GreedyResidual`, or None when it does not name it."""
    entries = env_wrapper if isinstance(env_wrapper, list) else [env_wrapper]
    for entry in entries:
        if entry == WRAPPER_PATH:
            return DEFAULT_SCALE, DEFAULT_PRIOR
        if isinstance(entry, dict) and WRAPPER_PATH in entry:
            kwargs = entry[WRAPPER_PATH] or {}
            return float(kwargs.get("scale", DEFAULT_SCALE)), str(kwargs.get("prior", DEFAULT_PRIOR))
    return None
