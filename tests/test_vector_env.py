"""The native vector env (cfsr_gym.envs.vector) and its SB3 adapter (training.native_vec)."""

from __future__ import annotations

import copy

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

import cfsr_gym  # noqa: F401  (registers the ids)
from cfsr_gym.envs.vector import CFSRVectorEnv, _fold_infos, batch_infos, make_cfsr_vector_env

ENV = "CFSR/RandomReach-v0"


def _actions(n_steps: int, n_envs: int, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).uniform(-1, 1, (n_steps, n_envs, 12)).astype(np.float32)


def _assert_infos_equal(a: dict, b: dict, where) -> None:
    assert list(a) == list(b), (where, set(a) ^ set(b))
    for k in a:
        x, y = a[k], b[k]
        if isinstance(x, dict):
            _assert_infos_equal(x, y, (where, k))
        elif isinstance(x, np.ndarray) and x.dtype == object:
            for xi, yi in zip(x, y, strict=True):
                if isinstance(xi, dict):
                    _assert_infos_equal(xi, yi, (where, k))
                else:
                    np.testing.assert_array_equal(np.asarray(xi), np.asarray(yi), err_msg=str((where, k)))
        else:
            np.testing.assert_array_equal(x, y, err_msg=str((where, k)))
            assert np.asarray(x).dtype == np.asarray(y).dtype, (where, k)


@pytest.mark.parametrize("mode", [AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP])
def test_same_seeds_same_trajectories_as_single_envs(mode):
    """Threads (2, over 4 envs: two sub-envs per thread) against Gymnasium's SyncVectorEnv of gym.make
    envs: bit-equal observations, rewards, terminations, truncations and infos, in the same key order,
    through episode ends and autoresets (20-step episodes)."""
    n, steps = 4, 45
    kw = {"autoreset_mode": mode, "max_episode_steps": 20, "num_threads": 2}
    native = gym.make_vec(ENV, n, vectorization_mode="vector_entry_point", **kw)
    sync = gym.make_vec(
        ENV, n, vectorization_mode="sync", vector_kwargs={"autoreset_mode": mode}, max_episode_steps=20
    )
    assert isinstance(native.unwrapped, CFSRVectorEnv) and native.metadata["autoreset_mode"] == mode
    assert native.unwrapped.num_threads == 2
    o1, i1 = native.reset(seed=7)
    o2, i2 = sync.reset(seed=7)
    np.testing.assert_array_equal(o1, o2)
    _assert_infos_equal(i1, i2, "reset")
    ends = 0
    for t, a in enumerate(_actions(steps, n)):
        r1, r2 = native.step(a), sync.step(a)
        for x, y in zip(r1[:4], r2[:4], strict=True):
            np.testing.assert_array_equal(x, y, err_msg=f"step {t}")
        _assert_infos_equal(r1[4], r2[4], t)
        ends += int(r1[3].sum())
        if mode == AutoresetMode.SAME_STEP and r1[3].any():  # reset in the same call, last obs aside
            np.testing.assert_array_equal(r1[4]["_final_obs"], r1[3])
            assert not np.array_equal(r1[4]["final_obs"][0], r1[0][0])
    assert ends == 2 * n  # every env truncated at 20 and 40, so autoreset ran
    native.close()
    sync.close()


def test_batched_infos_equal_gymnasiums_fold():
    """batch_infos against VectorEnv._add_info folded one sub-env at a time: the transposed common case,
    sub-envs that report fewer keys, final_obs/final_info, lists, ints and numpy scalars, and what it hands
    to Gymnasium (arrays of different shapes)."""
    a = {"x": 1.5, "n": 2, "ok": True, "v": np.arange(3.0), "pairs": [("a", "b")], "s": np.float32(0.5)}
    b = {"x": 2.5, "n": 3, "ok": False, "v": np.ones(3), "pairs": [], "s": np.float32(1.5)}
    final = {"final_obs": np.zeros(2, np.float32), "final_info": {"x": 0.5, "v": np.ones(3)}}
    cases = [
        [(0, a), (1, b), (2, dict(a))],
        [(0, a), (2, b)],
        [(0, {"x": 1.0}), (1, a), (2, {"n": 5, "x": 2.0})],
        [(0, a), (1, final), (1, b), (2, final), (2, a)],
        [(0, {"v": np.ones(3)}), (1, {"v": np.ones(1)}), (2, {"v": np.zeros(3)})],  # broadcast by the fold
        [(0, {"k": 1.0}), (1, {"k": {}}), (2, {"k": 2.0})],  # a scalar, then an empty dict: the fold
        [(0, {"x": 1.0, "_x": 5}), (1, {"x": 2.0, "_x": 6}), (2, {"x": 3.0, "_x": 7})],  # a mask's name
    ]
    for k, sources in enumerate(cases):
        _assert_infos_equal(batch_infos(3, sources), _fold_infos(3, sources), k)


def test_next_step_autoreset_ignores_the_action_and_returns_the_reset():
    env = make_cfsr_vector_env(2, max_episode_steps=3, randomize=True)
    env.reset(seed=1)
    a = np.zeros((2, 12), np.float32)
    for _ in range(3):
        _, _, term, trunc, _ = env.step(a)
    assert trunc.all() and not term.any()
    obs, rew, term, trunc, info = env.step(np.full((2, 12), 1.0, np.float32))
    assert (rew == 0.0).all() and not term.any() and not trunc.any()
    # the reset observation: at rest, the last action zero
    layout = env.envs[0].unwrapped.layout
    np.testing.assert_array_equal(obs[:, layout.slices["last_action"]], 0.0)
    env.close()


def test_disabled_mode_and_reset_mask():
    """DISABLED: stepping an ended sub-env is refused before any sub-env steps; reset_mask resets only the
    masked ones, and a masked reset in next-step mode clears that env's pending autoreset."""
    env = make_cfsr_vector_env(2, max_episode_steps=2, autoreset_mode="Disabled", randomize=True)
    env.reset(seed=3)
    a = np.zeros((2, 12), np.float32)
    env.step(a)
    _, _, _, trunc, _ = env.step(a)
    assert trunc.all()
    steps = [e.unwrapped.steps for e in env.envs]
    with pytest.raises(RuntimeError, match=r"sub-env\(s\) \[0, 1\] ended"):
        env.step(a)
    assert [e.unwrapped.steps for e in env.envs] == steps  # nothing stepped
    obs, info = env.reset(options={"reset_mask": np.array([True, False])})
    assert info["_is_success"].tolist() == [True, False]
    with pytest.raises(RuntimeError, match=r"\[1\] ended"):
        env.step(a)
    env.reset(options={"reset_mask": np.array([False, True])})
    _, rew, *_ = env.step(a)
    assert [e.unwrapped.steps for e in env.envs] == [1, 1]
    env.close()


def test_a_sub_env_error_surfaces_after_every_thread_finished():
    env = make_cfsr_vector_env(4, num_threads=2, randomize=True)
    env.reset(seed=0)
    done = []
    for i, sub in enumerate(env.envs):
        step = sub.step

        def patched(action, i=i, step=step):
            if i == 0:
                raise FloatingPointError("boom in sub-env 0")
            out = step(action)
            done.append(i)
            return out

        sub.step = patched
    with pytest.raises(FloatingPointError, match="boom"):
        env.step(np.zeros((4, 12), np.float32))
    assert sorted(done) == [1, 3]  # thread 0 (envs 0, 2) stops at env 0; thread 1 (envs 1, 3) ran both
    env.close()


def test_stateful_kwargs_are_copied_per_sub_env():
    """A Disturbance instance passed in (its generator moves every step) is each sub-env's own copy: the
    threaded envs give the same steps as the same envs stepped one by one."""
    from cfsr_gym.disturbance import RandomDisturbance

    def run(threads):
        env = make_cfsr_vector_env(
            3, num_threads=threads, randomize=True, disturbance=RandomDisturbance(bound=1.0, seed=5)
        )
        env.reset(seed=11)
        obs = [env.step(a)[0] for a in _actions(12, 3, seed=2)]
        dist = [e.unwrapped.sim.disturbance for e in env.envs]
        env.close()
        return np.array(obs), dist

    threaded, dist = run(2)
    serial, _ = run(1)
    np.testing.assert_array_equal(threaded, serial)
    assert len({id(d) for d in dist}) == 3


def test_bad_input_is_named():
    with pytest.raises(ValueError, match="num_envs"):
        make_cfsr_vector_env(0)
    with pytest.raises(ValueError, match="num_threads"):
        make_cfsr_vector_env(2, num_threads=0)
    with pytest.raises(ValueError, match="autoreset_mode"):
        make_cfsr_vector_env(1, autoreset_mode="sometimes")
    with pytest.raises(ValueError, match="num_threads=1"):
        make_cfsr_vector_env(2, num_threads=2, render_mode="human")
    env = make_cfsr_vector_env(2)
    with pytest.raises(RuntimeError, match="before reset"):
        env.step(np.zeros((2, 12)))
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"shape \(2, 12\)"):
        env.step(np.zeros((3, 12)))
    bad = np.zeros((2, 12))
    bad[1, 4] = np.nan
    with pytest.raises(ValueError, match=r"sub-env\(s\) \[1\]"):
        env.step(bad)
    env.close()


def test_sb3_adapter_matches_dummy_vec_env():
    """NativeVecEnv against SB3's DummyVecEnv on the same env_fns and seeds: equal observations, rewards,
    dones and infos (terminal_observation and TimeLimit.truncated included) across same-step resets."""
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import DummyVecEnv

    from training.native_vec import NativeVecEnv

    def make(cls):
        return make_vec_env(ENV, n_envs=2, seed=3, vec_env_cls=cls, env_kwargs={"max_episode_steps": 15})

    native, dummy = make(NativeVecEnv), make(DummyVecEnv)
    np.testing.assert_array_equal(native.reset(), dummy.reset())
    dones, kept = 0, []
    for t, a in enumerate(_actions(32, 2, seed=1)):
        o1, r1, d1, inf1 = native.step(a)
        o2, r2, d2, inf2 = dummy.step(a)
        np.testing.assert_array_equal(o1, o2, err_msg=f"step {t}")
        np.testing.assert_array_equal(r1, r2)
        np.testing.assert_array_equal(d1, d2)
        for x, y in zip(inf1, inf2, strict=True):
            for info in (x, y):
                info.get("episode", {}).pop("t", None)  # Monitor's wall-clock time
            _assert_infos_equal(x, y, t)
        if t in (3, 14):  # (14: an episode's end) the adapter copies each info dict, not its values
            kept.append((inf1, copy.deepcopy(inf1)))
        dones += int(d1.sum())
    assert dones == 4
    for got, want in kept:  # ...so later steps change none of them: each step's info is new
        for x, y in zip(got, want, strict=True):
            _assert_infos_equal(x, y, "kept")
    for x, y in zip(native.reset_infos, dummy.reset_infos, strict=True):
        _assert_infos_equal(x, y, "reset_infos")
    assert native.env_is_wrapped(gym.wrappers.TimeLimit) == [True, True]
    native.close()
    dummy.close()


def test_cfsr_train_native_flag():
    from training.train import zoo_argv

    argv = zoo_argv(["--algo", "ppo", "--vec-env", "native"])
    assert argv[argv.index("--vec-env") + 1] == "dummy"  # zoo builds dummy; cfsr-train swaps the class
    argv = zoo_argv(["--algo", "ppo", "--vec-env", "subproc"])
    assert argv[argv.index("--vec-env") + 1] == "subproc"


def test_bench_vec_and_ppo_sections_run():
    """cfsr-bench's vector and PPO sections produce their tables (numbers not asserted: speed is measured,
    never tested)."""
    from cfsr_gym.bench import bench_vec
    from training.bench import ppo_fps

    lines: list[str] = []
    bench_vec(lines, 5, sizes=(1, 2))
    rows = [ln for ln in lines if ln.startswith("| 1 |") or ln.startswith("| 2 |")]
    assert len(rows) == 2 and all(len(r.split("|")) == 7 for r in rows)
    assert 10 < ppo_fps("native", n_envs=2, n_timesteps=1024) < 1e6  # SB3's fps line was found and read
