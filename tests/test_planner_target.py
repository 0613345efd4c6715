"""The planner against the target's own geometry: linearised fcl rows, the route past it, the client task."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import cfsr_gym  # noqa: F401
from cfsr_gym.kinematics import BatchKinematics
from planners.detour import witness_route
from planners.nsga2 import TARGET_EXEMPT, NSGA2Planner
from training.evaluate import episode_metrics, log_episode


@pytest.fixture(scope="module")
def client_start():
    env = gym.make("CFSR/ReachClient-v0")
    obs, _ = env.reset(seed=0)
    planner = NSGA2Planner(env, seed=0)
    planner.predict(obs, episode_start=np.array([True]))
    return env, planner


def test_target_rows_are_fcls_distance_to_first_order(client_start):
    """At the client's start the EE link and link4 hover 4.5 cm over the wing: they get rows, and for a
    base translation (no rotation) the predicted distances equal fcl's (exactly off a face, to second order
    near an edge)."""
    env, planner = client_start
    u = env.unwrapped
    state = planner._state
    ctx = planner.context(u.sim.q.copy(), u.goal.copy(), state)
    names = [planner.kin.robot.body_names[b] for b in ctx.target_rows[0]]
    assert {"link4", "link5"} <= set(names)
    assert all(0.03 < d < 0.5 for d in ctx.target_rows[3])
    x = np.zeros((3, planner.nq))
    x[0, 2] = -0.01  # down towards the wing at 1 cm/s
    x[1, 0] = 0.02  # towards +X
    x[2, 1] = -0.015
    q1 = ctx.q[None] + x * planner.dt
    fk = planner.kin.forward(q1)
    pred = planner.evaluator.target_distances(ctx, fk)
    for n in range(3):
        placements = {b: fk.body_placements[b][n] for b in planner._scene.body_names}
        exact = planner._scene.target_witness(placements, 1.0)[0]
        for j in range(len(names)):
            want = exact[planner._scene.body_names.index(names[j])]
            assert pred[n, j] == pytest.approx(want, abs=1e-5)  # edges: second order in a 2 mm move
    # the rows: the downward candidate is closer than the others, every one keeps the 1 cm margin
    names_g = planner.evaluator.constraint_names(ctx)
    G = planner.evaluator.evaluate(ctx, x).G
    rows = [i for i, nm in enumerate(names_g) if nm.startswith("target[")]
    assert len(rows) == len(names) and np.all(G[:, rows] <= 0)
    assert pred[0].min() < pred[1].min()


def test_the_route_goes_round_the_wing_and_is_straight_on_the_cube(client_start):
    env, planner = client_start
    u = env.unwrapped
    route = witness_route(u.ee, u.goal, u.scenario.approach_direction, planner._route_clear, TARGET_EXEMPT)
    assert route is not None and len(route) >= 3  # not the straight line: a pre-grasp point at least
    pre = route[-2]
    e_p = np.asarray(u.scenario.approach_direction, float)
    assert np.allclose(np.cross(u.goal - pre, e_p), 0.0, atol=1e-9) and (u.goal - pre) @ e_p > 0.25
    pts = np.concatenate(
        [a + np.linspace(0, 1, 50)[:, None] * (b - a) for a, b in zip(route[:-1], route[1:])]
    )
    pts = pts[np.linalg.norm(pts - u.goal, axis=1) > TARGET_EXEMPT]
    assert planner._route_clear(pts).all()
    assert not planner._route_clear(u.ee + np.linspace(0, 1, 50)[:, None] * (u.goal - u.ee)).all()
    cube = gym.make("CFSR/Reach-v0")
    obs, _ = cube.reset(seed=0)
    p = NSGA2Planner(cube, seed=0)
    p.predict(obs, episode_start=np.array([True]))
    assert len(p._route) == 1 and p.evaluator.route is None  # the paper's scenario keeps f1 = d


def test_the_planner_solves_reach_client():
    """The acceptance of the avoidance issue: ReachClient-v0 at the paper's nu = 1 mm, no collision."""
    env = gym.make("CFSR/ReachClient-v0")
    m = episode_metrics(log_episode(env, NSGA2Planner(env, seed=0), 0, agent_name="planner"))
    assert m["safe_success"] and not m["collision"] and m["final_d_m"] < 1e-3


def test_rows_and_route_can_be_switched_off_and_are_off_in_the_paper_preset():
    env = gym.make("CFSR/ReachClient-v0")
    obs, _ = env.reset(seed=0)
    for kw in ({"target_rows": False, "target_route": False}, {"preset": "paper"}):
        p = NSGA2Planner(env, seed=0, **kw)
        p.predict(obs, episode_start=np.array([True]))
        ctx = p.context(env.unwrapped.sim.q.copy(), env.unwrapped.goal.copy(), p._state)
        assert ctx.target_rows is None and p.evaluator.route is None


@pytest.mark.parametrize("env_id", ["CFSR/Reach-v0", "CFSR/ReachClient-v0"])
def test_target_witness_points_are_in_the_world_frame(env_id):
    """The witness (primitive pairs on the cube, BVH pairs on the client) gives each body's target distance
    as the scene reports it, and nearest points in W that are that far apart, the target's on its surface."""
    env = gym.make(env_id)
    env.reset(seed=0)
    u = env.unwrapped
    scene = u.planning_view().scene
    kin = BatchKinematics(u.plant)
    placements = {n: kin.forward(u.sim.q[None]).body_placements[n][0] for n in scene.body_names}
    dist, pa, pb = scene.target_witness(placements, 10.0)
    ref = scene.obstacle_distances_batch({n: p[None] for n, p in placements.items()}, include_target=True)
    checked = 0
    for i in np.flatnonzero(np.isfinite(dist)):
        if dist[i] < scene.margin:  # the batch is exact within the scene's margin, a lower bound beyond
            assert dist[i] == pytest.approx(ref[0, i, 0], abs=1e-6)
            checked += 1
        assert np.linalg.norm(pa[i] - pb[i]) == pytest.approx(dist[i], abs=1e-6)
        # the target's point is on its surface: a tiny sphere there touches it
        assert scene.sphere_target_distances(pb[i][None], 1e-4)[0] == pytest.approx(0.0, abs=1e-6)
    assert checked >= 1


def test_ee_path_plot_draws_the_client(tmp_path):
    """An episode on the client draws the client's faces (grey) into the EE-path figure; on the cube it
    does not, so the two figures differ by the grey of the client."""
    import matplotlib.image

    from training.agents import GreedyReachAgent
    from training.plots import plot_ee_paths

    grey = {}
    for env_id in ("CFSR/ReachClient-v0", "CFSR/Reach-v0"):
        env = gym.make(env_id)
        log = log_episode(env, GreedyReachAgent(env), 0, agent_name="greedy", max_steps=5)
        png = tmp_path / f"{env_id.split('/')[1]}.png"
        plot_ee_paths([log], png, env_id)
        rgb = np.asarray(matplotlib.image.imread(png))[..., :3]
        spread = rgb.max(axis=-1) - rgb.min(axis=-1)
        grey[env_id] = int(((spread < 0.02) & (rgb.mean(axis=-1) > 0.6) & (rgb.mean(axis=-1) < 0.93)).sum())
    assert grey["CFSR/ReachClient-v0"] > grey["CFSR/Reach-v0"] + 5000, grey
