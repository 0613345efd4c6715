"""Sampled obstacle tasks are finishable: the grasp posture keeps out of every keep-out zone."""

import math

import gymnasium as gym
import numpy as np
import pytest

import cfsr_gym  # noqa: F401
from cfsr_gym.envs.cfsr_env import START_MARGIN
from cfsr_gym.kinematics import BatchKinematics, primitive_distances


@pytest.fixture(scope="module")
def env():
    return gym.make("CFSR/RandomReachObstacle-v0").unwrapped


def test_grasp_posture_reaches_the_point_along_the_axis(env):
    env.reset(seed=11)
    kin = BatchKinematics(env.plant)
    e_p = np.asarray(env.scenario.approach_direction, float)
    q = kin.grasp_posture(env.sim.q, env.goal, e_p)
    assert q is not None
    fk = kin.forward(q[None])
    np.testing.assert_allclose(fk.ee_pos[0], env.goal, atol=1e-4)
    assert fk.body_placements[env.plant.ee_body][0, :3, 2] @ e_p >= np.cos(np.radians(1.0)) - 1e-6
    # Already there: the nearest such posture is the start itself.
    q2 = kin.grasp_posture(q, env.goal, e_p)
    np.testing.assert_allclose(q2, q, atol=1e-5)
    # Nearest: no other grasp posture found from a perturbed start is closer to the start.
    w = np.r_[np.ones(6), np.full(env.n_joints, 0.3)]
    rng = np.random.default_rng(0)
    for _ in range(3):
        start = env.sim.q + np.r_[np.zeros(6), rng.normal(size=env.n_joints) * 0.05]
        q3 = kin.grasp_posture(start, env.goal, e_p)
        if q3 is not None:
            assert np.sum(w * (q3 - start) ** 2) >= np.sum(w * (q - start) ** 2) - 0.05


@pytest.mark.parametrize("seed", [5, 6, 7, 8])
def test_sampled_obstacles_keep_clear_of_the_grasp_posture(env, seed):
    env.reset(seed=seed)
    kin = BatchKinematics(env.plant)
    q_goal = kin.grasp_posture(env.sim.q, env.goal, np.asarray(env.scenario.approach_direction, float))
    fk = kin.forward(q_goal[None])
    limit = env.scenario.d_critical + START_MARGIN
    exact = env.scene.obstacle_distances_batch(fk.body_placements)
    assert exact.min() >= limit
    o = env.obstacles[0]
    capsule = primitive_distances(fk, env.plant.body_shapes, [o.center], [o.radius], env.plant.body_names)
    assert capsule.min() >= limit


def test_inner_clearance_is_the_minimum_over_inner_states():
    kw = dict(random_obstacles=1, randomize=True)
    plain = gym.make("CFSR/RandomReach-v0", inner_clearance=False, **kw).unwrapped
    inner = gym.make("CFSR/RandomReach-v0", inner_clearance=True, **kw).unwrapped
    plain.reset(seed=4)
    inner.reset(seed=4)
    o = inner.obstacles[0]
    # Drive the EE towards the obstacle, so the clearance falls within every step.
    action = np.zeros(inner.nq, dtype=np.float32)
    action[:3] = np.sign(np.asarray(o.center) - inner.ee) * 0.6
    for _ in range(5):
        _, _, _, _, info_p = plain.step(action)
        _, _, _, _, info_i = inner.step(action)
        end = float(inner.clearance_obstacles.min())
        assert info_i["d"] == pytest.approx(info_p["d"], abs=1e-6)  # same motion on either path
        assert info_p["min_obstacle_clearance"] == pytest.approx(end, abs=1e-6)
        # Falling clearance: the inner minimum is the end state's (the last inner state is the end).
        assert info_i["min_obstacle_clearance"] == pytest.approx(end, abs=1e-6)
    # Driving away, the minimum lies at the first inner state, below the end state's clearance.
    action[:3] *= -1
    _, _, _, _, info_i = inner.step(action)
    _, _, _, _, info_p = plain.step(action)
    assert info_i["min_obstacle_clearance"] < info_p["min_obstacle_clearance"] - 1e-4


def test_inner_clearance_must_be_a_bool():
    with pytest.raises(ValueError, match="inner_clearance must be True or False"):
        gym.make("CFSR/RandomReachObstacle-v0", inner_clearance="false")


def test_inner_clearance_equals_exact_distances_at_every_controller_state():
    """The env's controller-rate minimum (compiled inner states, batch FK, broad phase) equals an independent
    per-state computation: the plant's own FK and the scene's exact distances at each inner state."""
    import copy

    env = gym.make("CFSR/RandomReach-v0", random_obstacles=1, randomize=True).unwrapped
    env.reset(seed=4)
    o = env.obstacles[0]
    action = np.zeros(env.nq, dtype=np.float32)
    action[:3] = np.sign(np.asarray(o.center) - env.ee) * 0.6
    for _ in range(4):
        q0 = env.sim.q.copy()
        sim = copy.deepcopy(env.sim)
        _, _, _, _, info = env.step(action)
        res = sim.step(action * env.velocity_limits, log=True)  # the Python path, with its own log
        states = np.vstack([res.log["q"][1:], res.q[None]])  # every controller state after q0
        assert np.abs(res.log["q"][0] - q0).max() == 0.0
        scene = copy.deepcopy(env.scene)
        want = math.inf
        for q in states:
            env.plant.forward(q)
            scene.update(env.plant.body_placements())
            want = min(want, float(scene.distances().clearance_to_obstacles.min()))
        assert info["min_obstacle_clearance"] == pytest.approx(want, abs=1e-6)


def test_cost_is_one_exactly_on_breach_or_collision():
    """Drive the EE into the obstacle: cost 0 while clear, 1 from the first step inside d_critical (which
    does not end the episode), and 1 on the collision that does."""
    env = gym.make("CFSR/RandomReach-v0", random_obstacles=1, randomize=True).unwrapped
    _, info = env.reset(seed=4)
    assert info["cost"] == 0.0 and info["keepout_breach"] is False
    o = env.obstacles[0]
    d_crit = env.scenario.d_critical
    seen = {0.0: 0, 1.0: 0}
    for _ in range(400):
        action = np.zeros(env.nq, dtype=np.float32)
        action[:3] = np.clip(10 * (np.asarray(o.center) - env.ee), -1, 1)
        _, _, term, _, info = env.step(action)
        breach = info["min_obstacle_clearance"] < d_crit
        assert info["keepout_breach"] == breach
        assert info["cost"] == (1.0 if (breach or info["is_collision"]) else 0.0)
        seen[info["cost"]] += 1
        if term:
            break
    assert seen[0.0] > 0 and seen[1.0] > 1  # clear at first, then inside the zone for several steps
    assert term and info["is_collision"] and info["cost"] == 1.0


def test_infeasible_task_config_is_a_clear_error():
    """Obstacles too large to keep clear of the approach: reset says which seed and which limit to change,
    instead of returning an unchecked draw."""
    import dataclasses

    env = gym.make("CFSR/RandomReachObstacle-v0").unwrapped
    env.task.config = dataclasses.replace(env.task.config, obstacle_radius=(0.9, 1.0))
    with pytest.raises(ValueError, match=r"reset\(seed=3\): no feasible task in 200 draws.*obstacle_radius"):
        env.reset(seed=3)


def test_the_obstacle_sampler_never_returns_an_unchecked_draw():
    from cfsr_gym.envs import task as task_mod

    cfg = task_mod.TaskConfig(randomize=True, random_obstacles=1, obstacle_radius=(0.9, 1.0))
    rng = np.random.default_rng(0)
    got = task_mod.sample_obstacle(cfg, np.array([0.9, 0.0, 0.5]), np.array([0.5, 0.0, 0.5]), rng, 0)
    assert got is None
