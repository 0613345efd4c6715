"""Sampled obstacle tasks are finishable: the grasp posture keeps out of every keep-out zone."""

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
    plain = gym.make("CFSR/RandomReach-v0", **kw).unwrapped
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
