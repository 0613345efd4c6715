"""The Gymnasium environment: API checks, determinism, copies, reward bookkeeping, bad input, rendering."""

from __future__ import annotations

import copy
import dataclasses
import inspect
import pickle
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import cfsr_gym
from cfsr_gym.envs import task
from cfsr_gym.envs.cfsr_env import CFSREnv
from cfsr_gym.envs.task import RewardWeights, TaskConfig
from cfsr_gym.params import RobotParams

IDS = list(cfsr_gym.ENV_IDS)


@pytest.mark.parametrize("env_id", IDS)
def test_gymnasium_check_env_no_warnings(env_id: str) -> None:
    env = gym.make(env_id)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env.unwrapped, skip_render_check=True)


@pytest.mark.parametrize("env_id", ["CFSR/Reach-v0", "CFSR/RandomReachObstacle-v0"])
def test_sb3_check_env_no_warnings(env_id: str) -> None:
    from stable_baselines3.common.env_checker import check_env as sb3_check

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        sb3_check(gym.make(env_id).unwrapped, warn=True)


def test_goal_conditioned_variant_and_compute_reward() -> None:
    from stable_baselines3.common.env_checker import check_env as sb3_check

    env = gym.make("CFSR/RandomReach-v0", goal_conditioned=True)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env.unwrapped, skip_render_check=True)
        sb3_check(env.unwrapped, warn=True)
    obs, _ = env.reset(seed=1)
    for _ in range(3):
        obs, reward, *_, info = env.step(env.action_space.sample())
    r = env.unwrapped.compute_reward(obs["achieved_goal"], obs["desired_goal"], info)
    assert r == pytest.approx(reward, abs=1e-5)
    batch = env.unwrapped.compute_reward(
        np.tile(obs["achieved_goal"], (4, 1)), np.tile(obs["desired_goal"], (4, 1)), [info] * 4
    )
    np.testing.assert_allclose(batch, reward, atol=1e-5)
    # Relabelling with the achieved goal as desired goal gives the success bonus and no distance cost.
    hit = env.unwrapped.compute_reward(obs["achieved_goal"], obs["achieved_goal"], None)
    assert hit == pytest.approx(RewardWeights().success)


def _rollout(env, seed: int, n: int = 100) -> tuple[np.ndarray, list[float]]:
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    observations, rewards = [obs], []
    for _ in range(n):
        obs, reward, terminated, truncated, _ = env.step(rng.uniform(-1, 1, 12).astype(np.float32))
        observations.append(obs)
        rewards.append(reward)
        if terminated or truncated:
            break
    return np.array(observations), rewards


def test_same_seed_identical_rollouts() -> None:
    o1, r1 = _rollout(gym.make("CFSR/RandomReachObstacle-v0"), 7)
    o2, r2 = _rollout(gym.make("CFSR/RandomReachObstacle-v0"), 7)
    np.testing.assert_array_equal(o1, o2)
    assert r1 == r2
    o3, _ = _rollout(gym.make("CFSR/RandomReachObstacle-v0"), 8, n=1)
    assert not np.array_equal(o1[0], o3[0])


def test_reset_restores_full_state() -> None:
    env = gym.make("CFSR/RandomReach-v0")
    first, _ = env.reset(seed=3)
    for _ in range(20):
        env.step(np.ones(12, dtype=np.float32))
    again, info = env.reset(seed=3)
    np.testing.assert_array_equal(first, again)
    assert info["fuel_used"] == 0.0
    assert env.unwrapped.sim.t == 0.0


def test_pickle_and_deepcopy_step_identically() -> None:
    env = gym.make("CFSR/ReachObstacle-v0").unwrapped
    env.reset(seed=0)
    for _ in range(5):
        env.step(np.full(12, 0.3, dtype=np.float32))
    clones = [pickle.loads(pickle.dumps(env)), copy.deepcopy(env)]
    action = np.linspace(-1, 1, 12).astype(np.float32)
    ref = env.step(action)
    for clone in clones:
        out = clone.step(action)
        np.testing.assert_array_equal(out[0], ref[0])
        assert out[1] == ref[1]


def test_reward_is_sum_of_terms() -> None:
    env = gym.make("CFSR/RandomReachObstacle-v0")
    env.reset(seed=2)
    for _ in range(10):
        _, reward, terminated, _, info = env.step(env.action_space.sample())
        terms = {k: v for k, v in info.items() if k.startswith("reward_")}
        assert set(terms) == {f"reward_{t}" for t in RewardWeights().terms}
        assert reward == pytest.approx(sum(terms.values()), abs=1e-12)
        if terminated:
            break


def test_documented_defaults_match_code() -> None:
    sig = inspect.signature(CFSREnv.__init__)
    doc = CFSREnv.__module__ and inspect.getmodule(CFSREnv).__doc__
    # Every constructor argument appears in the docstring's Arguments section with its default.
    flat = " ".join(doc.replace('"', "'").split())
    for name, param in sig.parameters.items():
        if name == "self":
            continue
        if param.kind is inspect.Parameter.VAR_KEYWORD:  # the task options: every TaskConfig field named
            for f in dataclasses.fields(TaskConfig):
                assert f"``{f.name}``" in doc, f.name
            continue
        assert f"{name}={param.default!r}" in flat, name
    w = RewardWeights()
    for text in (
        f"-{w.distance} d_a",
        f"{w.progress:g} (d_a_prev - d_a)",
        f"-{w.fuel:g}",
        f"-{w.collision:g}",
    ):
        assert text in doc, text
    assert gym.spec("CFSR/Reach-v0").max_episode_steps == 600
    env = gym.make("CFSR/Reach-v0")
    assert env.unwrapped.dt == pytest.approx(0.1)
    assert env.observation_space.shape == (82,)
    assert "size 82" in doc
    assert f"{task.max_safe_discount(w, RobotParams()):.4f}" in doc


def test_bad_actions_raise_clear_errors() -> None:
    env = gym.make("CFSR/Reach-v0")
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"shape \(12,\)"):
        env.step(np.zeros(11))
    bad = np.zeros(12)
    bad[3] = np.nan
    with pytest.raises(ValueError, match="NaN or inf"):
        env.step(bad)
    bad[3] = np.inf
    with pytest.raises(ValueError, match="NaN or inf"):
        env.step(bad)
    # The failed calls lost nothing: the env still steps from where it was.
    assert env.unwrapped.steps == 0
    env.step(np.zeros(12))


def test_out_of_range_action_acts_as_bound() -> None:
    a, b = gym.make("CFSR/Reach-v0"), gym.make("CFSR/Reach-v0")
    a.reset(seed=0)
    b.reset(seed=0)
    big = np.array([5.0, -3.0] + [2.0] * 10)
    for _ in range(3):
        oa = a.step(big)[0]
        ob = b.step(np.clip(big, -1, 1))[0]
    np.testing.assert_array_equal(oa, ob)


def test_bad_kwargs_raise_clear_errors() -> None:
    with pytest.raises(ValueError, match="tracking"):
        gym.make("CFSR/Reach-v0", tracking="XX")
    with pytest.raises(ValueError, match="unknown ScenarioParams field"):
        gym.make("CFSR/Reach-v0", scenario={"d_saef": 0.1})
    with pytest.raises(ValueError, match="obstacle 0"):
        gym.make("CFSR/Reach-v0", obstacles=[{"type": "cone"}])
    with pytest.raises(ValueError, match="start configuration is in collision"):
        gym.make("CFSR/Reach-v0", obstacles=[{"type": "sphere", "center": [1.4, 0, 0.5], "radius": 0.1}])
    with pytest.raises(ValueError, match="NaN|finite"):
        gym.make("CFSR/Reach-v0", obstacles=[{"type": "sphere", "center": [1, 0, np.nan], "radius": 0.1}])
    with pytest.raises(FileNotFoundError, match="missing.stl"):
        gym.make("CFSR/Reach-v0", target_mesh="missing.stl")


def test_spec_parsers_accept_objects_and_dicts_and_name_bad_input() -> None:
    """The env's obstacle, disturbance, mismatch and parameter specs, parsed next to their classes."""
    from cfsr_gym.collision import SphereObstacle, parse_obstacles
    from cfsr_gym.disturbance import (
        CompositeDisturbance,
        ConstantDisturbance,
        ModelMismatch,
        parse_disturbance,
        parse_mismatch,
    )
    from cfsr_gym.envs.task import RewardWeights
    from cfsr_gym.params import RobotParams, parse_params

    sphere = SphereObstacle(center=(1, 0, 0), radius=0.1)
    got = parse_obstacles([sphere, {"type": "box", "center": [1, 1, 1], "extents": [0.1, 0.1, 0.1]}])
    assert got[0] is sphere and got[1].name == "obstacle1"
    assert parse_obstacles(None) == []
    with pytest.raises(ValueError, match="obstacle 1: unknown type 'cone'"):
        parse_obstacles([sphere, {"type": "cone"}])
    with pytest.raises(ValueError, match=r"obstacle 0 \(sphere\):"):
        parse_obstacles([{"type": "sphere", "centre": [1, 0, 0], "radius": 0.1}])
    with pytest.raises(ValueError, match="obstacle 0: expected an obstacle object"):
        parse_obstacles([[1, 0, 0]])
    const = ConstantDisturbance(0.1)
    assert parse_disturbance(None) is None and parse_disturbance(const) is const
    both = parse_disturbance([const, {"type": "random", "bound": 0.1}])
    assert isinstance(both, CompositeDisturbance) and len(both.parts) == 2
    with pytest.raises(ValueError, match="disturbance must be a Disturbance"):
        parse_disturbance({"type": "gust"})
    with pytest.raises(ValueError, match="disturbance ConstantDisturbance:"):
        parse_disturbance({"type": "constant", "amplitude": 1.0})
    assert parse_mismatch({"base_mass": 0.1}) == ModelMismatch(base_mass=0.1)
    with pytest.raises(ValueError, match=r"unknown mismatch field\(s\) \['base'\]"):
        parse_mismatch({"base": 0.1})
    with pytest.raises(ValueError, match="mismatch must be a ModelMismatch"):
        parse_mismatch(0.1)
    assert parse_params(RobotParams, None) == RobotParams()
    assert parse_params(RewardWeights, {"precision": 0.5}).precision == 0.5
    with pytest.raises(ValueError, match="unknown RewardWeights field"):
        parse_params(RewardWeights, {"precison": 0.5})


def test_zero_action_holds_still() -> None:
    env = gym.make("CFSR/Reach-v0")
    env.reset(seed=0)
    q0 = env.unwrapped.sim.q.copy()
    for _ in range(50):
        _, _, terminated, _, info = env.step(np.zeros(12))
    assert not terminated
    np.testing.assert_allclose(env.unwrapped.sim.q, q0, atol=1e-9)
    assert info["fuel_used"] < 1e-9


def test_pushing_into_target_collides_and_terminates() -> None:
    env = gym.make("CFSR/Reach-v0")
    env.reset(seed=0)
    push = np.zeros(12, dtype=np.float32)
    push[0] = -1.0  # base towards the target at 5 cm/s: the tip hits the +X face 25 cm above r_ef
    for _ in range(600):
        _, reward, terminated, truncated, info = env.step(push)
        if terminated or truncated:
            break
    assert terminated and info["is_collision"] and not info["is_success"]
    assert info["reward_collision"] == -RewardWeights().collision
    assert ("link5", "target") in [tuple(p) for p in info["colliding_pairs"]]
    assert 30 <= env.unwrapped.steps <= 45  # 0.158 m at 5 cm/s (plus the ramp-up) = about 3.5 s


def test_random_resets_are_collision_free() -> None:
    env = gym.make("CFSR/RandomReachObstacle-v0").unwrapped
    sc = env.scenario0
    goals = []
    for seed in range(200):
        env.reset(seed=seed)
        assert not env.collision.is_collision
        assert env.clearance_obstacles.min() >= sc.d_critical + 0.03
        ob = env.obstacles[0]
        assert ob.center[0] - ob.radius > sc.grasp_point[0]  # in front of the grasp face, not in the target
        assert np.linalg.norm(np.array(ob.center) - env.goal) - ob.radius >= sc.d_critical + 0.05
        goals.append(env.goal)
    goals = np.array(goals)
    assert np.all(np.abs(goals[:, 0] - sc.grasp_point[0]) < 1e-12)  # always on the +X face
    assert goals[:, 1].std() > 0.05 and goals[:, 2].std() > 0.05


def test_rgb_array_render_not_blank() -> None:
    env = gym.make("CFSR/ReachObstacle-v0", render_mode="rgb_array", render_size=(240, 200))
    env.reset(seed=0)
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.shape == (200, 240, 3)
    colours = np.unique(frame.reshape(-1, 3), axis=0)
    assert len(colours) > 20  # drawn geometry, not a blank canvas
    # Robot blue is present.
    assert np.any((frame[..., 2] > 120) & (frame[..., 0] < 80))
    env.close()


def test_divergence_and_singular_pitch_end_the_episode(monkeypatch) -> None:
    env = gym.make("CFSR/Reach-v0").unwrapped
    env.reset(seed=0)

    def boom(cmd):
        raise FloatingPointError("closed loop diverged")

    monkeypatch.setattr(env.sim, "step", boom)
    _, reward, terminated, _, info = env.step(np.zeros(12))
    assert terminated and info["is_nonfinite"] and not info["is_success"]
    assert info["reward_collision"] == -RewardWeights().collision
    monkeypatch.undo()
    env.reset(seed=0)
    env.sim.q[4] = np.radians(85.0)  # base pitched past the guard
    env.sim.reference.reset(env.sim.q)
    _, _, terminated, _, info = env.step(np.zeros(12))
    assert terminated and info["is_singular"]


def test_import_does_not_pull_torch_or_sb3() -> None:
    import subprocess
    import sys

    code = (
        "import sys, cfsr_gym, gymnasium as gym; gym.make('CFSR/Reach-v0'); "
        "bad = [m for m in ('torch', 'stable_baselines3') if m in sys.modules]; "
        "assert not bad, bad"
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr[-2000:]


@pytest.mark.parametrize("mode", ["sync", "async"])
def test_vectorised_envs(mode: str) -> None:
    """gym.make_vec works in both modes and steps the same tasks as single envs with the same seeds."""
    venv = gym.make_vec("CFSR/RandomReach-v0", num_envs=2, vectorization_mode=mode)
    obs, _ = venv.reset(seed=[5, 6])
    single = [gym.make("CFSR/RandomReach-v0").reset(seed=s)[0] for s in (5, 6)]
    np.testing.assert_array_equal(obs, np.stack(single))
    a = np.zeros((2, 12), dtype=np.float32)
    obs, r, term, trunc, info = venv.step(a)
    assert obs.shape == (2, 82) and r.shape == (2,) and not term.any()
    venv.close()


def test_sb3_subproc_vec_env() -> None:
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import SubprocVecEnv

    # "module:id" makes each subprocess import cfsr_gym (and so register the ids) before gym.make
    venv = make_vec_env("cfsr_gym:CFSR/RandomReach-v0", n_envs=2, vec_env_cls=SubprocVecEnv, seed=0)
    obs = venv.reset()
    obs, r, done, info = venv.step(np.zeros((2, 12), dtype=np.float32))
    assert obs.shape == (2, 82) and len(info) == 2 and "d" in info[0]
    venv.close()


def test_observation_encoding_writes_each_field_and_says_what_is_wrong():
    """The layout's direct write equals field-by-field float32 conversion, and bad fields raise the checked
    path's errors (missing, unknown, mis-sized)."""
    from cfsr_gym.envs.observation import ObservationLayout

    layout = ObservationLayout(max_obstacles=3)
    rng = np.random.default_rng(0)
    values = {}
    for name, n in layout.fields():
        values[name] = float(rng.normal()) if n == 1 else rng.normal(size=n) * 10.0 ** rng.uniform(-8, 3, n)
    values["segment"] = 2
    values["obstacles"] = values["obstacles"].reshape(3, 4)  # 2-D input is flattened
    flat = layout.encode(**values)
    want = np.concatenate([np.asarray(values[name], dtype=np.float32).ravel() for name, _ in layout.fields()])
    np.testing.assert_array_equal(flat, want)
    assert flat.dtype == np.float32 and flat.shape == (layout.size,)
    # other dtypes (integers beyond 2**53, float32, numpy scalars) convert as field-by-field float32 does
    odd = {**values, "last_action": np.full(12, 2**60 + 2**36 + 1, dtype=np.int64)}
    odd["q"], odd["distance"] = values["q"].astype(np.float32), np.float64(values["distance"])
    want = np.concatenate([np.asarray(odd[name], dtype=np.float32).ravel() for name, _ in layout.fields()])
    np.testing.assert_array_equal(layout.encode(**odd), want)
    with pytest.raises(ValueError, match=r"observation fields missing: \['fuel'\]"):
        layout.encode(**{k: v for k, v in values.items() if k != "fuel"})
    with pytest.raises(ValueError, match="unknown observation field 'fuels'"):
        layout.encode(**values, fuels=1.0)
    with pytest.raises(ValueError, match="observation field 'goal' needs 3 values, got 2"):
        layout.encode(**{**values, "goal": np.zeros(2)})
