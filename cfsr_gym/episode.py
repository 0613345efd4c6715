"""The one episode loop of the project: :func:`run_episode`.

Every user runs its episodes through it: the planner CLI (:mod:`planners.run`), the evaluation and its
learning curves (:mod:`training.evaluate`), the planner benchmark (:mod:`planners.bench`), the ideal-tracking
rollout (:func:`planners.rollout.kinematic_rollout`, on a kinematic plant with the env's ``reset``/``step``)
and the renderer (:func:`cfsr_gym.envs.render.record_episode`). The loop itself records nothing but what
every user needs (steps, the end of the episode, the policy's compute time, the loop's wall time); what a
user keeps of each step it keeps in a :class:`Recorder` of its own, called after the reset and after every
step.

The policy is anything with SB3's ``predict(observation, state, episode_start, deterministic)`` (SB3
models, :class:`~planners.nsga2.NSGA2Planner`, the evaluation's agents); :class:`FunctionPolicy` makes one
of a plain ``obs -> action`` function and :class:`RandomPolicy` of an action space.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = ["Episode", "FunctionPolicy", "RandomPolicy", "Recorder", "Step", "run_episode"]


@dataclass
class Step:
    """One step of an episode, as a :class:`Recorder` sees it after ``env.step``.

    ``k`` counts the steps taken, this one included (1 for the first); ``state`` is the policy's state
    after its ``predict`` of this step; ``compute_s`` the wall time of that ``predict``.
    """

    k: int
    action: np.ndarray
    state: Any
    obs: Any
    reward: float
    terminated: bool
    truncated: bool
    info: dict
    compute_s: float


class Recorder:
    """What a user of :func:`run_episode` keeps of an episode; the default hooks keep nothing."""

    def on_reset(self, env: Any, obs: Any, info: dict) -> None:
        """Called once, after ``env.reset(seed=seed)``."""

    def on_step(self, env: Any, step: Step) -> None:
        """Called after every ``env.step`` (the last one included)."""


@dataclass
class Episode:
    """The result of :func:`run_episode`: how the episode ended and what every user needs of it.

    ``truncated`` is also set when ``max_steps`` cut the episode; ``obs``/``info`` are the last ones (those
    of the reset when no step was taken); ``compute_s`` holds the policy's ``predict`` time per step and
    ``wall_s`` the loop's wall time (predict and env step, the reset excluded).
    """

    n_steps: int = 0
    terminated: bool = False
    truncated: bool = False
    obs: Any = None
    info: dict = field(default_factory=dict)
    reset_info: dict = field(default_factory=dict)
    compute_s: list[float] = field(default_factory=list)
    wall_s: float = 0.0


class FunctionPolicy:
    """SB3's ``predict`` around a function ``obs -> action`` (stateless)."""

    def __init__(self, fn: Callable[[Any], Any]) -> None:
        self.fn = fn

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = True):
        return self.fn(observation), state


class RandomPolicy:
    """Uniform actions of ``action_space`` (seeded with ``seed`` when given)."""

    def __init__(self, action_space: Any, seed: int | None = None) -> None:
        self.action_space = action_space
        if seed is not None:
            action_space.seed(seed)

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = True):
        return self.action_space.sample(), state


def run_episode(
    env: Any,
    policy: Any,
    seed: int | None,
    max_steps: int | None = None,
    recorders: Sequence[Recorder] = (),
    deterministic: bool = True,
) -> Episode:
    """Run one episode of ``policy`` on ``env`` reset with ``seed``.

    Each step: ``policy.predict(obs, state, episode_start, deterministic)`` (``episode_start`` as SB3's
    recurrent policies take it, ``[True]`` on the first step), the action as a flat float32 array (the
    env's action dtype), ``env.step``, then every recorder's ``on_step``. The episode ends when the env
    terminates or truncates it, or after ``max_steps`` steps (then ``truncated``, as a TimeLimit would).

    Args:
        env: a Gymnasium env (or anything with its ``reset(seed=...)`` and ``step``).
        policy: anything with SB3's ``predict`` (see the module docstring).
        seed: the reset seed (the task); None resets without one.
        max_steps: optional cap on the steps.
        recorders: what to keep of the episode (see :class:`Recorder`).
        deterministic: passed to ``predict``.
    """
    obs, info = env.reset(seed=seed)
    for r in recorders:
        r.on_reset(env, obs, info)
    ep = Episode(obs=obs, info=info, reset_info=info)
    limit = np.inf if max_steps is None else max_steps
    state, episode_start = None, np.array([True])
    t_start = time.perf_counter()
    while ep.n_steps < limit:
        t0 = time.perf_counter()
        action, state = policy.predict(
            obs, state=state, episode_start=episode_start, deterministic=deterministic
        )
        compute = time.perf_counter() - t0
        episode_start = np.array([False])
        action = np.asarray(action, dtype=np.float32).reshape(-1)
        obs, reward, terminated, truncated, info = env.step(action)
        ep.n_steps += 1
        truncated = bool(truncated) or ep.n_steps >= limit
        ep.compute_s.append(compute)
        step = Step(ep.n_steps, action, state, obs, float(reward), bool(terminated), truncated, info, compute)
        for r in recorders:
            r.on_step(env, step)
        ep.obs, ep.info, ep.terminated, ep.truncated = obs, info, step.terminated, truncated
        if terminated or truncated:
            break
    ep.wall_s = time.perf_counter() - t_start
    return ep
