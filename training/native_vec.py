"""SB3's ``VecEnv`` over the native vector env (:class:`cfsr_gym.envs.vector.CFSRVectorEnv`).

``NativeVecEnv(env_fns)`` takes what SB3's ``DummyVecEnv`` / ``SubprocVecEnv`` take (so SB3's
``make_vec_env(..., vec_env_cls=NativeVecEnv)`` and rl-baselines3-zoo build it with their ``Monitor`` and
``env_wrapper`` inside each sub-env) and steps the sub-envs on the native env's thread pool, in this
process. Gymnasium's autoreset is mapped to SB3's same-step reset: the native env runs in
``AutoresetMode.SAME_STEP``; where a sub-env's episode ended, the returned observation is the reset one, its
info is the *step's* info with ``info["terminal_observation"]`` (the episode's last observation) and
``info["TimeLimit.truncated"]``, and the reset's info goes to ``reset_infos`` — exactly what ``DummyVecEnv``
returns (tests/test_vector_env.py compares the two step by step).

Training with it: ``cfsr-train --vec-env native`` (zoo's own ``--vec-env`` knows only ``dummy`` and
``subproc``; cfsr-train sets zoo's hook for special VecEnvs, ``ExperimentManager.default_vec_env_cls``, to
this class and hands zoo ``--vec-env dummy``). From your own zoo script, set
``rl_zoo3.exp_manager.ExperimentManager.default_vec_env_cls = NativeVecEnv`` before ``rl_zoo3.train.train()``.
"""

from __future__ import annotations

from collections.abc import Callable

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode
from stable_baselines3.common.vec_env import DummyVecEnv

from cfsr_gym.envs.vector import CFSRVectorEnv

__all__ = ["NativeVecEnv"]


class NativeVecEnv(DummyVecEnv):
    """SB3 ``VecEnv`` stepping its sub-envs through :class:`CFSRVectorEnv` (threads over the envs).

    ``DummyVecEnv`` gives the buffers, ``reset`` (seeds and options as SB3 sets them), ``get_attr``,
    ``set_attr``, ``env_method``, ``env_is_wrapped`` and rendering; only the step differs.

    Args:
        env_fns: callables that each build one sub-env.
        num_threads: the native env's pool (default ``min(N, os.cpu_count())``).
    """

    def __init__(self, env_fns: list[Callable[[], gym.Env]], num_threads: int | None = None) -> None:
        self.venv = CFSRVectorEnv(env_fns, num_threads=num_threads, autoreset_mode=AutoresetMode.SAME_STEP)
        super().__init__([(lambda e=e: e) for e in self.venv.envs])

    def step_wait(self):
        results = self.venv.step_each(self.actions)
        for i, (obs, reward, terminated, truncated, info, final) in enumerate(results):
            if final is not None:  # SB3: the step's info and last observation; the reset's info aside
                self.reset_infos[i] = info
                info = final["final_info"]
            info["TimeLimit.truncated"] = bool(truncated and not terminated)
            if final is not None:
                info["terminal_observation"] = final["final_obs"]
            self.buf_rews[i] = reward
            self.buf_dones[i] = terminated or truncated
            self.buf_infos[i] = info
            self._save_obs(i, obs)
        # DummyVecEnv deep-copies its infos, for envs that hand back one dict and mutate it step after step; a
        # cfsr-gym step builds a new info of new values every time (tests/test_vector_env.py checks that a
        # returned info keeps its values), so copying each dict is enough: a caller that edits one in place
        # (VecNormalize normalises terminal_observation) edits its own copy. The deep copy cost 33 us of
        # GIL-held time per sub-env step.
        infos = [dict(info) for info in self.buf_infos]
        return self._obs_from_buf(), np.copy(self.buf_rews), np.copy(self.buf_dones), infos

    def close(self) -> None:
        self.venv.close()
