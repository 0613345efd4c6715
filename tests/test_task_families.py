"""The avoidance task families: why each exists, and that every drawn task is feasible by construction."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import cfsr_gym  # noqa: F401
from cfsr_gym.envs import task as task_mod
from cfsr_gym.envs.cfsr_env import START_MARGIN
from training.agents import make_agent


def _segment_points(a: np.ndarray, b: np.ndarray, step: float = 0.01) -> np.ndarray:
    n = max(int(np.ceil(np.linalg.norm(b - a) / step)), 1)
    return a + np.linspace(0.0, 1.0, n + 1)[:, None] * (b - a)


@pytest.fixture(scope="module")
def blocked():
    return gym.make("CFSR/ReachBlocked-v0")


def test_blocked_tasks_stand_in_the_straight_way_and_have_a_witness(blocked):
    """Every draw: an obstacle centre within d_critical of the straight start-goal line (so that line runs
    through its keep-out zone), start 0.5-1.1 m away, the start and the grasp posture clear of every
    keep-out zone by 3 cm (exact distances), and a detour of waypoints clear at 1 cm steps."""
    u = blocked.unwrapped
    d_crit = u.scenario.d_critical
    dists = []
    for seed in range(5000, 5012):
        blocked.reset(seed=seed)
        start, goal = u.ee.copy(), u.goal.copy()
        dists.append(u.d)
        line = _segment_points(start, goal)
        near = [np.linalg.norm(line - o.bounding_sphere()[0], axis=1).min() for o in u.obstacles]
        assert 1 <= len(u.obstacles) <= 2 and min(near) < d_crit, seed
        assert float(u.clearance_obstacles.min()) >= d_crit + START_MARGIN
        assert u.task.goal_pose_clearance(u.sim.q, u.goal, u.scene) >= d_crit + START_MARGIN
        way = task_mod.detour_witness(start, goal, u.obstacles, d_crit + 0.04)
        assert way is not None and len(way) >= 4  # the straight line is not a witness
        pts = np.vstack([_segment_points(a, b) for a, b in zip(way[:-1], way[1:], strict=True)])
        for o in u.obstacles:
            c, r = o.bounding_sphere()
            assert np.linalg.norm(pts - c, axis=1).min() - r >= d_crit + 0.04 - 1e-9
    assert min(dists) > 0.45 and max(dists) > 0.9


def _greedy_last_infos(env_id: str, seeds, stop_at_cost: bool) -> list[dict]:
    """The last info of a greedy episode per seed (stopped at its first cost with ``stop_at_cost``)."""
    env = gym.make(env_id)
    agent = make_agent("greedy", env)
    out = []
    for seed in seeds:
        obs, _ = env.reset(seed=seed)
        for _ in range(2000):
            obs, _, term, trunc, info = env.step(agent.predict(obs, deterministic=True)[0])
            if term or trunc or (stop_at_cost and info["cost"] > 0):
                break
        out.append(info)
    return out


def test_obstacle_blind_greedy_breaches_blocked_tasks():
    """The family's reason to exist: the greedy agent, which ignores obstacles, enters a keep-out zone or
    collides on at least 70 % of 100 tasks (each episode stops at its first cost)."""
    infos = _greedy_last_infos("CFSR/ReachBlocked-v0", range(6000, 6100), stop_at_cost=True)
    assert sum(info["cost"] > 0 for info in infos) >= 70


def test_episode_limit_scales_with_the_start_distance(blocked):
    assert task_mod.episode_limit(0.3) == 600 and task_mod.episode_limit(0.9) == 1200
    assert task_mod.episode_limit(5.0) == task_mod.MAX_TASK_STEPS
    u = blocked.unwrapped
    blocked.reset(seed=5000)
    assert u.episode_limit == task_mod.episode_limit(u.d) > 600
    u.episode_limit = 3
    zero = np.zeros(u.nq, dtype=np.float32)
    outs = [blocked.step(zero)[3] for _ in range(3)]
    assert outs == [False, False, True]
    assert gym.make("CFSR/RandomReach-v0").unwrapped.episode_limit is None  # old ids keep the TimeLimit


def test_task_options_are_checked():
    with pytest.raises(ValueError, match=r"unknown env argument\(s\) \['blocked'\].*blocked_obstacles"):
        gym.make("CFSR/RandomReach-v0", blocked=2)
    with pytest.raises(ValueError, match="start_offset must be a pair"):
        gym.make("CFSR/RandomReach-v0", start_offset=0.3)
    with pytest.raises(ValueError, match="blocked_obstacles must be an integer in 0..3"):
        gym.make("CFSR/RandomReach-v0", blocked_obstacles=4)
    with pytest.raises(ValueError, match="base_attitude_noise must be <= 30 degrees"):
        gym.make("CFSR/RandomReach-v0", base_attitude_noise=1.0)
    with pytest.raises(ValueError, match="at most 3 obstacles"):
        gym.make("CFSR/ReachBlocked-v0", random_obstacles=2)


def test_client_tasks_draw_under_the_wing_clear_of_the_ring():
    """RandomReachClient-v0: grasp points on the +X face under the array wing, outside the docking ring's
    annulus, wide starts, and a grasp posture whose arm keeps 3 cm off the client (the end effector aside)."""
    from cfsr_gym.client import WING_HEIGHT

    env = gym.make("CFSR/RandomReachClient-v0")
    u = env.unwrapped
    centre = np.asarray(u.scenario0.grasp_point, dtype=float)
    d0 = []
    for seed in range(5000, 5010):
        env.reset(seed=seed)
        off = u.goal - centre
        assert off[0] == 0.0 and -0.15 <= off[1] <= 0.15 and -0.15 <= off[2] <= 0.05
        assert u.goal[2] < centre[2] + WING_HEIGHT - 0.1  # the wing is overhead
        assert not 0.01 < np.linalg.norm(off[1:]) < 0.13
        assert u.task.goal_pose_target_clearance(u.sim.q, u.goal, u.scene) >= START_MARGIN
        assert not u.collision.is_collision
        d0.append(u.d)
    assert max(d0) > 0.8 and u.episode_limit == task_mod.episode_limit(u.d)


def test_obstacle_blind_greedy_hits_the_client():
    """The client family's reason to exist: the greedy agent, which steers the EE straight at the grasp
    point and knows nothing of the wing, collides with the client on most tasks."""
    infos = _greedy_last_infos("CFSR/RandomReachClient-v0", range(6000, 6020), stop_at_cost=False)
    hits = sum(bool(info["is_collision"]) for info in infos)
    assert hits >= 6  # 9 of these 20 (45 %) on main; none of them is a breach of an obstacle


def test_grasp_options_are_checked():
    with pytest.raises(ValueError, match="grasp_region must be"):
        gym.make("CFSR/RandomReach-v0", grasp_region=(0.1, -0.1, 0.0, 0.1))
    env = gym.make("CFSR/RandomReach-v0", grasp_region=(-0.05, 0.05, -0.05, 0.05), grasp_avoid=(0.0, 0.2))
    with pytest.raises(ValueError, match="lies inside grasp_avoid"):
        env.reset(seed=0)


def test_clutter_tasks_hold_mixed_obstacles_a_witness_and_every_slot():
    """ReachClutter-v0: 4-8 obstacles round the approach, the first a non-convex piece of debris, the others
    spheres and boxes; the EE point's straight path keeps d_critical + the EE link's radius from every
    bounding sphere (the family's witness), the start and the grasp posture keep d_critical + 3 cm (exact
    distances), and the observation (110 floats) holds every obstacle: centre, a bounding radius that
    contains it, and its shape code. The existing ids keep their 82 floats."""
    from cfsr_gym.collision import MeshObstacle

    env = gym.make("CFSR/ReachClutter-v0")
    u = env.unwrapped
    assert env.observation_space.shape == (110,)
    assert gym.make("CFSR/RandomReachObstacle-v0").observation_space.shape == (82,)
    d_crit = u.scenario.d_critical
    for seed in range(5000, 5004):
        obs, _ = env.reset(seed=seed)
        obstacles = u.obstacles
        assert 4 <= len(obstacles) <= 8 and isinstance(obstacles[0], MeshObstacle)
        mesh = obstacles[0].world_mesh()
        assert mesh.volume < 0.8 * mesh.convex_hull.volume  # non-convex (an L bracket: ~0.6)
        kinds = {task_mod.shape_code(o) for o in obstacles[1:]}
        assert kinds <= {1.0, 2.0}
        line = _segment_points(u.ee.copy(), u.goal.copy())
        for o in obstacles:
            c, r = o.bounding_sphere()
            assert np.linalg.norm(line - c, axis=1).min() - r >= d_crit + 0.04 - 1e-9
            if task_mod.shape_code(o) != 1.0:  # (a sphere is its own; its mesh is drawn circumscribed)
                assert np.linalg.norm(o.world_mesh().vertices - c, axis=1).max() <= r * (1 + 1e-9) + 1e-12
        assert float(u.clearance_obstacles.min()) >= d_crit + START_MARGIN
        assert u.task.goal_pose_clearance(u.sim.q, u.goal, u.scene) >= d_crit + START_MARGIN
        slots = u.layout.decode(obs)["obstacles"].reshape(8, 5)
        for k, o in enumerate(obstacles):
            c, r = o.bounding_sphere()
            np.testing.assert_allclose(slots[k, :4], [*c, r], atol=1e-6)
            assert slots[k, 4] == task_mod.shape_code(o)
        assert not slots[len(obstacles) :].any()
        spheres = u.layout.obstacle_spheres(u.layout.decode(obs))
        assert spheres.shape == (8, 4)


def test_clutter_options_are_checked():
    with pytest.raises(ValueError, match="clutter_obstacles must be integers 0 <= lo <= hi <= 8"):
        gym.make("CFSR/RandomReach-v0", clutter_obstacles=(4, 9))
    with pytest.raises(ValueError, match="cannot be combined"):
        gym.make("CFSR/ReachClutter-v0", random_obstacles=1)
    with pytest.raises(ValueError, match="clutter_obstacles must be a pair"):
        gym.make("CFSR/RandomReach-v0", clutter_obstacles=4)
