"""The native vector env: N robots stepped in one call, in threads (Gymnasium's ``vector_entry_point``).

``gym.make_vec("CFSR/RandomReach-v0", num_envs=8, vectorization_mode="vector_entry_point")`` builds a
:class:`CFSRVectorEnv`: N sub-envs in this process (no pipes, no pickling), each step running the N
sub-env steps on a pool of ``num_threads`` threads (default: ``min(N, os.cpu_count())``). The compiled
closed loop (``cfsr_gym._fastloop.FastLoop.step``) releases the GIL, so the robots' inner loops overlap
each other and the other sub-envs' Python; the rest of a step (geometry through python-fcl, observation,
reward) holds the GIL and runs one sub-env at a time. How much that buys on a given machine is measured by
``cfsr-bench --only vec`` (BENCHMARKS.md), against ``SubprocVecEnv`` and Gymnasium's async vector env.

Everything else is Gymnasium's :class:`~gymnasium.vector.SyncVectorEnv`, which this class extends: spaces,
``reset`` (an int seed gives sub-env i the seed ``seed + i``; ``options["reset_mask"]``), ``call``,
``get_attr``, ``set_attr``, ``render``, ``close`` and the info batching (``info[key]`` an array over the
envs, ``info["_" + key]`` the mask of the envs that reported it).

Autoreset (``autoreset_mode``; Gymnasium 1.x's default is ``AutoresetMode.NEXT_STEP``):

* ``NEXT_STEP`` (default): a sub-env whose step ended the episode (terminated or truncated) is reset by the
  *next* ``step`` call, which ignores its action and returns the reset observation with reward 0,
  ``terminated = truncated = False`` and the reset's info.
* ``SAME_STEP``: it is reset in the same call; the returned observation is the reset one, the episode's
  last observation and info are in ``info["final_obs"]`` and ``info["final_info"]`` (masked by
  ``info["_final_obs"]``). SB3's same-step convention is built on this (:class:`training.native_vec.
  NativeVecEnv`).
* ``DISABLED``: no reset; call ``reset(options={"reset_mask": mask})`` yourself.

The threads change the order in which sub-envs run, never what they compute: each sub-env has its own
plant, controller, scene and random generator, so the same seeds give the same trajectories as N single
envs (tests/test_vector_env.py checks this against ``SyncVectorEnv`` of ``gym.make`` envs, bit for bit).
Sub-envs are the registered env wrapped in ``TimeLimit(max_episode_steps)`` only (no env checker, no
order enforcing: this is the fast path), each built from its own deep copy of the kwargs. With
``render_mode="human"`` the env steps in the caller's thread (``num_threads=1``).
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor, wait
from copy import deepcopy
from functools import partial
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode, SyncVectorEnv
from gymnasium.vector.utils import concatenate

__all__ = ["CFSRVectorEnv", "batch_infos", "make_cfsr_vector_env"]

_MODES = {m.value: m for m in AutoresetMode}


def _autoreset_mode(mode: AutoresetMode | str) -> AutoresetMode:
    if isinstance(mode, AutoresetMode):
        return mode
    if isinstance(mode, str) and mode in _MODES:
        return _MODES[mode]
    raise ValueError(f"autoreset_mode must be an AutoresetMode or one of {sorted(_MODES)}, got {mode!r}")


def _positive_int(name: str, value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise ValueError(f"{name} must be an integer >= 1, got {value!r}")
    return int(value)


class CFSRVectorEnv(SyncVectorEnv):
    """N sub-envs in one process, stepped on a thread pool (see the module docstring).

    Args:
        env_fns: callables that each build one sub-env (as for ``SyncVectorEnv``).
        num_threads: threads of the pool (default ``min(N, os.cpu_count())``; 1 steps in the caller's thread).
        autoreset_mode: ``AutoresetMode`` or its value (``"NextStep"``, ``"SameStep"``, ``"Disabled"``).
        copy: return copies of the batched observations (as ``SyncVectorEnv``).
    """

    def __init__(
        self,
        env_fns: Sequence[Callable[[], gym.Env]],
        *,
        num_threads: int | None = None,
        autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
        copy: bool = True,
    ) -> None:
        if not len(env_fns):
            raise ValueError("CFSRVectorEnv needs at least one env (num_envs >= 1)")
        mode = _autoreset_mode(autoreset_mode)
        super().__init__(env_fns, copy=copy, autoreset_mode=mode)
        n = self.num_envs
        if num_threads is None:
            num_threads = 1 if self.render_mode == "human" else min(n, os.cpu_count() or 1)
        self.num_threads = min(_positive_int("num_threads", num_threads), n)
        if self.render_mode == "human" and self.num_threads > 1:
            raise ValueError(
                "render_mode='human' draws from the thread that steps (a GL context is bound to its thread): "
                "pass num_threads=1"
            )
        # thread k steps sub-envs k, k + T, k + 2T, ...: one task per thread and call
        self._chunks = [range(k, n, self.num_threads) for k in range(self.num_threads)]
        self._pool = ThreadPoolExecutor(self.num_threads, "cfsr-vec") if self.num_threads > 1 else None
        self._action_shape = (n, *self.single_action_space.shape)
        self._was_reset = False  # (the sub-envs have no OrderEnforcing wrapper: this is its check)

    def reset(self, *, seed=None, options=None):
        out = super().reset(seed=seed, options=options)
        self._was_reset = True
        return out

    # ------------------------------------------------------------------------------------ step
    def _check_actions(self, actions) -> np.ndarray:
        a = np.asarray(actions)
        if a.shape != self._action_shape:
            raise ValueError(
                f"actions must have shape {self._action_shape} (num_envs, action dim), got {a.shape}"
            )
        if not np.issubdtype(a.dtype, np.number):
            raise ValueError(f"actions must be numbers, got dtype {a.dtype}")
        bad = ~np.isfinite(a).all(axis=tuple(range(1, a.ndim)))
        if bad.any():
            raise ValueError(f"actions of sub-env(s) {np.flatnonzero(bad).tolist()} contain NaN or inf")
        return a

    def _one(self, i: int, action: np.ndarray) -> tuple:
        """Sub-env i's part of a step: (obs, reward, terminated, truncated, info, final or None)."""
        env, mode = self.envs[i], self.autoreset_mode
        if mode == AutoresetMode.NEXT_STEP and self._autoreset_envs[i]:
            obs, info = env.reset()
            return obs, 0.0, False, False, info, None
        obs, reward, terminated, truncated, info = env.step(action)
        final = None
        if mode == AutoresetMode.SAME_STEP and (terminated or truncated):
            final = {"final_obs": obs, "final_info": info}
            obs, info = env.reset()
        return obs, reward, terminated, truncated, info, final

    def _run(self, fn: Callable[[int], tuple]) -> list[tuple]:
        """fn(i) for every sub-env, on the pool; results in env order. A sub-env's exception is raised once
        every thread has finished (so no sub-env is still stepping when the caller sees it); the sub-envs
        that raised, and the rest of their thread's chunk, are left mid-step: reset before stepping again."""
        if self._pool is None:
            return [fn(i) for i in range(self.num_envs)]
        out: list[tuple | None] = [None] * self.num_envs

        def chunk(idx: range) -> None:
            for i in idx:
                out[i] = fn(i)

        futures = [self._pool.submit(chunk, c) for c in self._chunks]
        wait(futures)
        for fut in futures:
            fut.result()  # the first exception, now that every thread is idle
        return out  # type: ignore[return-value]

    def step_each(self, actions) -> list[tuple]:
        """The step of every sub-env, unbatched: in env order, ``(obs, reward, terminated, truncated, info,
        final)`` with ``final`` = ``{"final_obs", "final_info"}`` where ``SAME_STEP`` reset the sub-env in
        this call (``info`` is then the reset's), else None. :meth:`step` batches it; SB3's adapter
        (:class:`training.native_vec.NativeVecEnv`) maps it to SB3's infos. It keeps the autoreset flags, so
        either may be called."""
        a = self._check_actions(actions)
        if self.autoreset_mode == AutoresetMode.DISABLED and self._autoreset_envs.any():
            raise RuntimeError(
                f"sub-env(s) {np.flatnonzero(self._autoreset_envs).tolist()} ended their episode and "
                "autoreset_mode is DISABLED: reset them first with reset(options={'reset_mask': mask})"
            )
        results = self._run(lambda i: self._one(i, a[i]))
        self._autoreset_envs = np.array([r[2] or r[3] for r in results], dtype=np.bool_)
        return results

    def step(self, actions):
        if not self._was_reset:
            raise RuntimeError("CFSRVectorEnv.step before reset: call reset() first")
        results = self.step_each(actions)
        sources: list[tuple[int, dict]] = []
        for i, (obs, reward, terminated, truncated, info, final) in enumerate(results):
            self._env_obs[i] = obs
            self._rewards[i] = reward
            self._terminations[i] = terminated
            self._truncations[i] = truncated
            if final is not None:
                sources.append((i, final))
            sources.append((i, info))
        infos = batch_infos(self.num_envs, sources)
        self._observations = concatenate(self.single_observation_space, self._env_obs, self._observations)
        return (
            deepcopy(self._observations) if self.copy else self._observations,
            np.copy(self._rewards),
            np.copy(self._terminations),
            np.copy(self._truncations),
            infos,
        )

    def close_extras(self, **kwargs) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True)
            self._pool = None
        super().close_extras(**kwargs)


def batch_infos(num_envs: int, sources: list[tuple[int, dict]]) -> dict[str, Any]:
    """The vector info of ``sources`` (``(env index, info dict)`` in the order Gymnasium would add them):
    what ``VectorEnv._add_info`` builds by folding them in one at a time (the same keys in the same order,
    the same dtypes, values and ``"_" + key`` masks; ``final_obs`` an object array), built a key at a time
    instead of a dozen Python operations per key and sub-env.

    The common step (one info per sub-env, in order, all with the same keys in the same order) is
    transposed in one go; what the batching does not handle (a key holding a dict in one sub-env and a value
    in another, arrays of different shapes, a key named like another's mask) is folded by Gymnasium itself."""
    keys = list(sources[0][1]) if sources else []
    if [i for i, _ in sources] == list(range(num_envs)) and all(list(info) == keys for _, info in sources):
        columns = zip(*(info.values() for _, info in sources), strict=True)
        every = range(num_envs)  # every row: assigned as a slice, not a fancy index
        per_key = [(key, every, list(col)) for key, col in zip(keys, columns, strict=True)]
    else:
        grouped: dict[str, tuple[list[int], list]] = {}  # key -> (rows, values)
        for i, info in sources:
            for key, value in info.items():
                idx, vals = grouped.setdefault(key, ([], []))
                idx.append(i)
                vals.append(value)
        per_key = [(key, idx, vals) for key, (idx, vals) in grouped.items()]
    names = {key for key, _, _ in per_key}
    if any(key[:1] == "_" and key[1:] in names for key in names):
        return _fold_infos(num_envs, sources)  # a key named like another's mask
    out: dict[str, Any] = {}
    for key, idx, values in per_key:
        array = _batch_key(num_envs, key, idx, values)
        if array is None:
            return _fold_infos(num_envs, sources)
        mask = np.zeros(num_envs, dtype=np.bool_)
        mask[_rows(idx)] = True
        out[key], out[f"_{key}"] = array, mask
    return out


def _rows(idx: range | list[int]) -> slice | list[int]:
    """``idx`` as an index: every row (a range) as a slice, else the list."""
    return slice(None) if isinstance(idx, range) else idx


def _batch_key(num_envs: int, key: str, idx: range | list[int], values: list) -> Any:
    """One key's batch in :func:`batch_infos` (rows ``idx``), or None where Gymnasium's fold must do it."""
    first = values[0]
    if key == "final_obs" or not (isinstance(first, dict) or _numeric(first)):
        if key != "final_obs" and any(isinstance(v, dict) for v in values):
            return None
        array = np.empty(num_envs, dtype=object)  # None-filled
        for i, value in zip(idx, values, strict=True):
            array[i] = value  # one element each: a list value stays one element
        return array
    if isinstance(first, dict):
        if not all(isinstance(v, dict) for v in values):
            return None
        return batch_infos(num_envs, list(zip(idx, values, strict=True)))
    return _typed(num_envs, first, values, idx)


def _typed(num_envs: int, first: Any, values: list, idx: range | list[int]) -> np.ndarray | None:
    """The typed array ``VectorEnv._add_info`` builds from ``first``'s type (an array: its shape and dtype)
    holding ``values`` at rows ``idx``; None where the arrays' shapes differ (Gymnasium broadcasts each into
    the first's shape) or a scalar key holds a dict elsewhere: its fold handles those."""
    if dict in map(type, values):
        return None  # Gymnasium recurses into the array with it
    if isinstance(first, np.ndarray):
        array = np.zeros((num_envs, *first.shape), dtype=first.dtype)
    else:
        array = np.zeros(num_envs, dtype=type(first))
    try:
        array[_rows(idx)] = values
    except (TypeError, ValueError):  # shapes Gymnasium broadcasts one by one, values it recurses into
        return None
    return array


def _numeric(value: Any) -> bool:
    """Whether ``VectorEnv._add_info`` batches ``value`` in a typed array (else an object array)."""
    t = type(value)
    return t in (int, float, bool) or issubclass(t, np.number) or isinstance(value, np.ndarray)


def _fold_infos(num_envs: int, sources: list[tuple[int, dict]]) -> dict[str, Any]:
    """Gymnasium's own fold (``VectorEnv._add_info``), for infos :func:`batch_infos` does not batch."""
    fold = gym.vector.VectorEnv()
    fold.num_envs = num_envs
    infos: dict[str, Any] = {}
    for i, info in sources:
        infos = fold._add_info(infos, info, i)
    return infos


def _make_sub_env(max_episode_steps: int | None, kwargs: dict) -> gym.Env:
    from cfsr_gym.envs.cfsr_env import make_cfsr_env

    # each sub-env its own copy: a Disturbance or ModelMismatch instance passed in keeps state (a random
    # disturbance's generator and filter), which sub-envs stepping in threads must not share
    env = make_cfsr_env(**deepcopy(kwargs))
    if max_episode_steps is not None:
        env = gym.wrappers.TimeLimit(env, max_episode_steps=int(max_episode_steps))
    return env


def make_cfsr_vector_env(
    num_envs: int = 1,
    *,
    max_episode_steps: int | None = None,
    num_threads: int | None = None,
    autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
    copy: bool = True,
    **env_kwargs,
) -> CFSRVectorEnv:
    """The ``vector_entry_point`` of every cfsr-gym id: :class:`CFSRVectorEnv` of ``num_envs`` sub-envs built
    with the id's (and the caller's) env kwargs, each in ``TimeLimit(max_episode_steps)``."""
    n = _positive_int("num_envs", num_envs)
    if max_episode_steps is not None:
        max_episode_steps = _positive_int("max_episode_steps", max_episode_steps)
    fns = [partial(_make_sub_env, max_episode_steps, dict(env_kwargs)) for _ in range(n)]
    return CFSRVectorEnv(fns, num_threads=num_threads, autoreset_mode=autoreset_mode, copy=copy)
