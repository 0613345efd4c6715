"""Tests of the NSGA-II planner: objectives and constraints by hand, batch = per candidate, determinism,
the SB3-style API, a run on ``CFSR/Reach-v0`` and the ``cfsr-plan`` CLI."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest

import cfsr_gym  # noqa: F401  (registers the env ids)
from cfsr_gym.collision import SphereObstacle
from cfsr_gym.dynamics import RobotModel
from cfsr_gym.envs.task import SEGMENT_AVOID, SEGMENT_FREE, SEGMENT_SAFETY
from cfsr_gym.kinematics import BatchKinematics
from cfsr_gym.params import RobotParams, ScenarioParams
from planners.nsga2 import NSGA2Planner
from planners.problem import StepContext, StepEvaluator, StepProblem, com_distances, primitive_distances
from planners.rollout import kinematic_rollout, make_view

SC = ScenarioParams()
RP = RobotParams()
GOAL = np.asarray(SC.grasp_point)
D0 = math.hypot(0.658 - 0.5, 0.75 - 0.5)  # design §2.2: r_e(0) = [0.658, 0, 0.75]


@pytest.fixture(scope="module")
def robot():
    return RobotModel(RP)


@pytest.fixture(scope="module")
def kin(robot):
    return BatchKinematics(robot)


def _ctx(segment=SEGMENT_FREE, q=None, prev=None, coupling=None, tracking="DT", entry=None, n_obs=0, d=None):
    q = SC.q0 if q is None else q
    prev = np.zeros(12) if prev is None else np.asarray(prev, float)
    base_total = prev[:6] + (coupling @ prev[6:] if coupling is not None else 0.0)
    if d is None:
        d = float(np.linalg.norm(GOAL - RobotModel(RP).ee_position(q)))
    return StepContext.make(
        q=q,
        qdot_prev=prev,
        base_total_prev=base_total,
        goal=GOAL,
        d=d,
        segment=segment,
        obstacles_near=n_obs > 0,
        n_obstacles=n_obs,
        coupling=coupling,
        qdot_entry=entry,
        tracking=tracking,
    )


def _row(ev, name):
    return ev.G[:, ev.g_names.index(name)]


# ------------------------------------------------------------------------------------------ objectives
def test_objectives_at_q0_with_zero_velocity(kin, robot):
    ev = StepEvaluator(kin, RP, SC, 0.1).evaluate(_ctx(), np.zeros((1, 12)))
    f = ev.F[0]
    assert f[0] == pytest.approx(D0, abs=1e-9)
    assert f[0] == pytest.approx(0.29574, abs=1e-5)
    assert f[1] == pytest.approx(1.0 / (1.0 + robot.manipulability(SC.q0)), rel=1e-12)
    assert f[1] == pytest.approx(1.0 / 1.0858232, rel=1e-6)
    assert f[2] == pytest.approx(0.25)  # all 9 normalised limit margins are 1: 1 / (1 + 3)
    assert f[3] == 0.0 and f[4] == 0.0
    assert ev.F.shape == (1, 5)  # f6 is inactive without obstacles


def test_objectives_of_a_moving_candidate(kin, robot):
    x = np.zeros(12)
    x[0], x[3], x[8] = -0.04, 0.03, 0.1  # r_T_dot_x, phi_dot_z, theta_dot_3
    ev = StepEvaluator(kin, RP, SC, 0.1).evaluate(_ctx(), x[None])
    q1 = SC.q0 + 0.1 * x
    assert ev.F[0, 0] == pytest.approx(np.linalg.norm(GOAL - robot.ee_position(q1)), abs=1e-12)
    assert ev.F[0, 1] == pytest.approx(1 / (1 + robot.manipulability(q1)), rel=1e-10)
    margin = np.clip(1 - np.abs(q1[3:]) / np.r_[[RP.base_attitude_limit] * 3, [RP.joint_limit] * 6], 0, 1)
    assert ev.F[0, 2] == pytest.approx(1 / (1 + np.linalg.norm(margin)))
    assert ev.F[0, 3] == pytest.approx(math.hypot(0.03, 0.1))
    assert ev.F[0, 4] == pytest.approx(0.04)


def test_batch_equals_per_candidate_and_pinocchio(kin, robot):
    rng = np.random.default_rng(3)
    x = rng.uniform(-1, 1, (25, 12)) * RP.velocity_limits
    obstacle = SphereObstacle(center=(0.9, 0.1, 0.8), radius=0.05)
    dist = lambda fk: com_distances(fk, np.array([obstacle.center]), np.array([obstacle.radius]))  # noqa: E731
    evaluator = StepEvaluator(kin, RP, SC, 0.1, dist)
    for segment in (SEGMENT_FREE, SEGMENT_AVOID, SEGMENT_SAFETY):
        ctx = _ctx(segment, entry=np.full(12, 0.01), n_obs=1)
        batch = evaluator.evaluate(ctx, x)
        for i in range(len(x)):
            one = evaluator.evaluate(ctx, x[i : i + 1])
            np.testing.assert_allclose(one.F[0], batch.F[i], rtol=1e-12, atol=1e-14)
            np.testing.assert_allclose(one.G[0], batch.G[i], rtol=1e-12, atol=1e-12)
        assert batch.F.shape[1] == (6 if segment == SEGMENT_AVOID else 5)
    # Independent check of f1, f2, f6 against Pinocchio, candidate by candidate.
    ctx = _ctx(SEGMENT_AVOID, n_obs=1)
    batch = evaluator.evaluate(ctx, x)
    for i in range(len(x)):
        q1 = SC.q0 + 0.1 * x[i]
        assert batch.F[i, 0] == pytest.approx(np.linalg.norm(GOAL - robot.ee_position(q1)), abs=1e-12)
        assert batch.F[i, 1] == pytest.approx(1 / (1 + robot.manipulability(q1)), rel=1e-9)
        d_ob = np.linalg.norm(robot.link_coms(q1) - obstacle.center, axis=1) - obstacle.radius
        assert batch.F[i, 5] == pytest.approx(1 / np.linalg.norm(d_ob), rel=1e-9)


def test_capsule_distance_matches_the_mesh_scene(robot, kin):
    view = make_view(obstacles=[SphereObstacle(center=(0.75, 0.12, 0.78), radius=0.03, name="ob")])
    view.scene.margin = np.inf  # exact everywhere
    rng = np.random.default_rng(0)
    q = SC.q0 + rng.uniform(-0.2, 0.2, (8, 12))
    fk = kin.forward(q)
    mesh = view.scene.obstacle_distances_batch(fk.body_placements)
    cap = primitive_distances(
        fk, robot.body_shapes, np.array([[0.75, 0.12, 0.78]]), np.array([0.03]), robot.body_names
    )
    # The base box is exact; a capsule reaches at most one link radius (0.04 m) past a cylinder's flat end,
    # so it is conservative by less than that; the meshes are circumscribed polygons (sag < 0.2 mm).
    np.testing.assert_allclose(cap[:, 0], mesh[:, 0], atol=1e-9)
    assert np.all(cap <= mesh + 1e-3)
    assert np.all(mesh - cap < 0.04)
    assert np.mean(mesh - cap < 5e-3) > 0.5


# ------------------------------------------------------------------------------------------ constraints
def test_constraints_obstacle_free_segment(kin):
    evaluator = StepEvaluator(kin, RP, SC, 0.1)
    ctx = _ctx(SEGMENT_FREE)
    x = np.zeros((4, 12))
    x[1, 0] = -0.002  # base towards the target by eps1: EE gets closer
    x[2, 0] = +0.002  # away: d grows
    x[3, 0] = -0.003  # beyond eps1
    ev = evaluator.evaluate(ctx, x)
    assert "d_decrease" in ev.g_names and ev.G.shape[1] == len(ev.g_names) == 12 + 1 + 1 + 1 + 9 + 0
    np.testing.assert_allclose(_row(ev, "rate_base[0]"), [-1.0, 0.0, 0.0, 0.5], atol=1e-12)
    assert _row(ev, "d_decrease")[0] > 0  # standing still does not decrease d (strict)
    assert _row(ev, "d_decrease")[1] < 0 and _row(ev, "d_decrease")[2] > 0
    # Approach angle at q0: cos(60°) d0 - r_d . e_p = 0.5 * 0.29574 - 0.158, minus the 1 mm slack, in mm.
    assert _row(ev, "approach_angle")[0] == pytest.approx((0.5 * D0 - 0.158 - 1e-3) / 1e-3, abs=1e-6)
    # Impact: |r_T - target| = 1.2 > 0.9, by 300 mm.
    assert _row(ev, "impact")[0] == pytest.approx(-300.0, abs=1e-9)
    assert ev.G[1].max() <= 0 and ev.G[2].max() > 0 and ev.G[3].max() > 0
    # The search box is the rate box around the previous command.
    prob = StepProblem(evaluator, _ctx(SEGMENT_FREE, prev=np.full(12, 0.049)))
    np.testing.assert_allclose(prob.xl, np.r_[[0.047] * 6, [0.047] * 6])
    np.testing.assert_allclose(prob.xu, np.r_[[0.05] * 6, [0.051] * 6])


def test_constraints_impact_limits_and_dct(kin, robot):
    evaluator = StepEvaluator(kin, RP, SC, 0.1)
    q = SC.q0.copy()
    q[0] = SC.target_center[0] + 0.85  # base 0.85 m from the target centre: inside d_impact
    q[7] = RP.joint_limit + 0.05  # joint 2 beyond its limit by 0.05 rad
    ev = evaluator.evaluate(_ctx(SEGMENT_FREE, q=q), np.zeros((1, 12)))
    assert _row(ev, "impact")[0] == pytest.approx(50.0, abs=1e-9)  # 0.05 m in mm
    assert _row(ev, "limit[7]")[0] == pytest.approx(5.0, abs=1e-9)  # 0.05 rad in 0.01 rad
    # DCT: the base rate row uses the total base velocity, command + K theta_dot.
    k = robot.coupling_matrix(SC.q0)
    i = int(np.argmax(np.abs(k[:, 0])))  # the base coordinate joint 1 drives most (K ~ 0.09)
    assert abs(k[i, 0]) > 0.05
    x = np.zeros((2, 12))
    x[:, 6] = SC.eps1  # theta_dot_1 at its rate bound
    x[0, i] = SC.eps1 * np.sign(k[i, 0])  # base command also at the bound: the coupling pushes it over
    x[1, :6] = -k @ x[1, 6:]  # command that cancels the induced base velocity
    ev_dt = evaluator.evaluate(_ctx(SEGMENT_FREE), x)
    ev = evaluator.evaluate(_ctx(SEGMENT_FREE, coupling=k, tracking="DCT"), x)
    assert _row(ev_dt, f"rate_base[{i}]")[0] == pytest.approx(0.0, abs=1e-12)
    assert _row(ev, f"rate_base[{i}]")[0] == pytest.approx(
        abs(k[i, 0]), rel=1e-9
    )  # (eps1 + K eps1 - eps1)/eps1
    np.testing.assert_allclose(ev.G[1, :6], -1.0, atol=1e-12)
    # ... and the DCT prediction moves the base by the coupling velocity too.
    np.testing.assert_allclose(ev.q_next[1, :6], SC.q0[:6], atol=1e-15)


def test_constraints_collision_avoidance_segment(kin):
    base = SC.q0[:3]
    # Obstacle 0.1 m (CoM to centre) beyond its 0.02 m radius from the base CoM: 0.08 from its sphere.
    centers = np.array([base + [0.0, 0.1, 0.0]])
    dist = lambda fk: com_distances(fk, centers, np.array([0.02]))  # noqa: E731
    evaluator = StepEvaluator(kin, RP, SC, 0.1, dist)
    ev = evaluator.evaluate(_ctx(SEGMENT_AVOID, n_obs=1), np.zeros((1, 12)))
    assert "d_decrease" not in ev.g_names
    assert _row(ev, "keepout[0,0]")[0] == pytest.approx((0.1 - 0.08) / 1e-3, abs=1e-9)  # violated by 2 cm
    assert ev.F.shape[1] == 6
    assert ev.F[0, 5] == pytest.approx(1 / np.linalg.norm(ev.obstacle_distances[0]))
    far = lambda fk: com_distances(fk, centers + [0, 0.5, 0], np.array([0.02]))  # noqa: E731
    ev = StepEvaluator(kin, RP, SC, 0.1, far).evaluate(_ctx(SEGMENT_AVOID, n_obs=1), np.zeros((1, 12)))
    assert ev.G[0].max() <= 0  # standing still is feasible here (no d-decrease row)


def test_constraints_safety_segment(kin):
    sc = SC
    evaluator = StepEvaluator(kin, RP, sc, 0.1)
    # d < d_safe inside the approach cone: base moved so that r_e = [0.6, 0, 0.55], r_d = [-0.1, 0, -0.05].
    q = SC.q0.copy()
    q[0] -= 0.058
    q[2] -= 0.2
    d = float(np.linalg.norm(GOAL - kin.forward(q[None]).ee_pos[0]))
    assert d == pytest.approx(math.hypot(0.1, 0.05), abs=1e-9)
    entry = np.full(12, 0.01)
    ctx = _ctx(SEGMENT_SAFETY, q=q, entry=entry)
    x = np.zeros((3, 12))
    x[1, 0] = 0.05  # away from the goal, above the ceiling
    x[2, 2] = -0.003  # small step towards the goal
    ev = evaluator.evaluate(ctx, x)
    assert not any(n.startswith("rate_") for n in ev.g_names) and "d_decrease" not in ev.g_names
    s = (sc.d_safe - ev.d_next) / sc.d_safe
    ceiling = 0.01 / (1 + sc.nu * s**2) + sc.eps2
    np.testing.assert_allclose(_row(ev, "ceiling[0]"), (np.abs(x[:, 0]) - ceiling) / sc.eps2, rtol=1e-12)
    assert _row(ev, "ceiling[0]")[1] > 0 and _row(ev, "ceiling[2]")[2] < 0
    # Progress row |Δd - eps2| - eps2 <= 0: zero progress sits on the boundary, stepping back violates it.
    assert _row(ev, "progress")[0] == pytest.approx(0.0, abs=1e-12)
    assert _row(ev, "progress")[1] > 0 and _row(ev, "progress")[2] < 0
    assert ev.G[2].max() <= 0
    # With the optional rate bound, the search box is the rate box ∩ ceiling box, the ceiling taken at
    # the nearest d(t+1) the progress row allows (d - 2 eps2).
    ev_rate = StepEvaluator(kin, RP, sc, 0.1, safety_rate=0.002)
    prob = StepProblem(ev_rate, _ctx(SEGMENT_SAFETY, q=q, entry=entry, prev=np.full(12, 0.01)))
    s0 = (sc.d_safe - (d - 2 * sc.eps2)) / sc.d_safe
    c0 = 0.01 / (1 + sc.nu * s0**2) + sc.eps2
    # (here c0 < 0.008: the two boxes miss, and the box collapses onto the ceiling point nearest prev)
    np.testing.assert_allclose(prob.xl, min(0.008, c0))
    np.testing.assert_allclose(prob.xu, min(0.012, c0))


# ------------------------------------------------------------------------------------------ planner
def test_same_seed_same_actions_and_api():
    def actions(seed):
        env = gym.make("CFSR/Reach-v0")
        obs, _ = env.reset(seed=0)
        planner = NSGA2Planner(env, seed=seed, n_gen=6)
        out, state = [], None
        for t in range(20):
            a, state = planner.predict(obs, state=state, episode_start=(t == 0))
            out.append(a)
            obs, *_ = env.step(a)
        return np.array(out), planner

    a1, p1 = actions(7)
    a2, _ = actions(7)
    a3, _ = actions(8)
    np.testing.assert_array_equal(a1, a2)
    assert not np.array_equal(a1, a3)
    assert a1.dtype == np.float32 and np.all(np.abs(a1) <= 1.0)
    diag = p1.last_info
    assert diag.feasible or set(diag.violated) <= {"funnel_tilt", "funnel_cone"}  # see the Reach-v0 test
    assert 1 <= diag.n_gen <= 6 and diag.n_evals >= 40 and diag.time_s > 0
    # Batch of one in, batch of one out; a batch of two is refused.
    env = gym.make("CFSR/Reach-v0")
    obs, _ = env.reset(seed=0)
    a, _ = p1.predict(obs[None], episode_start=np.array([True]))
    assert a.shape == (1, 12) and a.dtype == np.float32
    with pytest.raises(ValueError, match="one env at a time"):
        p1.predict(np.stack([obs, obs]))


def test_warm_start_finds_better_steps_for_the_same_generations():
    """On the same per-step problems, warm-started NSGA-II after 3 generations is much closer to the best
    f1 than a uniform start."""
    import copy

    from pymoo.algorithms.moo.nsga2 import NSGA2
    from pymoo.core.termination import NoTermination

    view = make_view(with_scene=False)
    # The paper's problem (no funnel rows, no f7): the warm start is compared on f1 alone.
    planner = NSGA2Planner(view, seed=0, distance_mode="capsule", align_funnel=None, fuel_weight=0.0)
    plan = planner.plan
    excess = {True: [], False: []}

    def shadow(q, goal, state):
        st = copy.deepcopy(state)
        ctx = planner.context(np.asarray(q, float), np.asarray(goal, float), copy.deepcopy(st))
        prob = StepProblem(planner.evaluator, ctx)
        best = {}
        for warm in (True, False):
            planner.warm_start = warm
            algo = NSGA2(
                pop_size=40,
                sampling=planner.initial_population(prob, st, np.random.default_rng(st.step)),
                eliminate_duplicates=False,
                output=None,
            )
            algo.setup(prob, termination=NoTermination(), seed=st.step)
            curve = []
            for _ in range(8):
                algo.next()
                cv, f = algo.opt.get("CV")[:, 0], algo.opt.get("F")[:, 0]
                curve.append(f[cv <= 0].min() if (cv <= 0).any() else np.inf)
            best[warm] = np.array(curve)
        planner.warm_start = True
        ref = min(best[True].min(), best[False].min())
        for warm in (True, False):
            excess[warm].append(best[warm][2] - ref)  # after 3 generations
        return plan(q, goal, state)

    planner.plan = shadow
    kinematic_rollout(planner, view, n_steps=40)
    warm, cold = np.array(excess[True]), np.array(excess[False])
    assert np.all(np.isfinite(warm)) and np.all(np.isfinite(cold))
    print(f"f1 excess after 3 generations: warm {warm.mean():.3g} m, cold {cold.mean():.3g} m")
    assert warm.mean() < 0.5 * cold.mean()


def test_reach_v0_decreases_d_in_the_obstacle_free_segment_and_succeeds():
    env = gym.make("CFSR/Reach-v0", tracking="DT")
    obs, info = env.reset(seed=0)
    planner = NSGA2Planner(env, seed=0)
    ds, segs, state = [info["d"]], [], None
    for t in range(400):
        a, state = planner.predict(obs, state=state, episode_start=(t == 0))
        obs, _, terminated, truncated, info = env.step(a)
        ds.append(info["d"])
        segs.append(planner.last_info.segment)
        if terminated or truncated:
            break
    ds, segs = np.array(ds), np.array(segs)
    free = np.flatnonzero(segs == SEGMENT_FREE)
    assert len(free) >= 20  # d(0) = 0.296 m, d_safe = 0.2 m
    assert np.all(np.diff(ds[: free[-1] + 2]) < 0)  # strictly decreasing on the plant, not only planned
    assert ds[0] == pytest.approx(D0, abs=1e-4)
    assert info["is_success"] and not info["is_collision"]
    assert info["d"] < 0.005 and len(segs) < 300
    # Table 1's rows hold in the obstacle-free segment; only our approach funnel may be exceeded (the
    # paper start lies on its cone bound and the rate rows ramp the velocity up slowly).
    for h in planner.history[: len(free)]:
        assert set(h.violated) <= {"funnel_tilt", "funnel_cone"}, h.violated
    # The cost of a step, in evaluations rather than wall time (that is BENCHMARKS.md's): one population
    # per generation, min_gen..n_gen generations, and the early stop ends most steps well before n_gen.
    gens = np.array([h.n_gen for h in planner.history])
    assert all(h.n_evals == planner.pop_size * h.n_gen for h in planner.history)
    assert gens.min() >= planner.min_gen and gens.max() <= planner.n_gen
    assert gens.mean() < 0.5 * planner.n_gen


def test_cli_writes_log_and_figures(tmp_path):
    cmd = [sys.executable, "-m", "planners.run", "--env", "CFSR/Reach-v0", "--seed", "0"]
    cmd += ["-o", str(tmp_path), "--max-steps", "15", "--n-gen", "3"]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    data = json.loads((tmp_path / "CFSR-Reach-v0_DT_seed0.json").read_text())
    assert len(data["t"]) == len(data["d"]) == len(data["tau"]) == 15
    assert data["t"][0] == pytest.approx(0.1) and np.array(data["q"]).shape == (15, 12)
    assert data["d"][-1] < data["d"][0] < D0
    assert data["summary"]["steps"] == 15 and data["config"]["n_gen"] == 3
    figs = sorted(p.name for p in (tmp_path / "figures").glob("*.png"))
    assert "fig06_distance.png" in figs and "fig13_ee_path.png" in figs and "fig08_joint_torques.png" in figs
    assert "fig18_obstacle_distances.png" not in figs  # no obstacles: skipped, not drawn empty


# ------------------------------------------------------------------------------------------ our additions
def test_fuel_objective_is_the_thrust_of_the_base_command_change(kin):
    ev = StepEvaluator(kin, RP, SC, 0.1, thrust_objective=True)
    prev = np.zeros(12)
    prev[0] = 0.01
    x = prev.copy()
    x[0], x[4] = 0.012, -0.003  # dv_x = 2 mm/s, dw_y = 3 mrad/s
    F = ev.evaluate(_ctx(prev=prev), np.stack([prev, x])).F
    assert F.shape == (2, 6)  # f1..f5 + f7 (no obstacles)
    m_b = RP.base_dry_mass + RP.fuel_mass
    i_b = m_b * RP.base_side**2 / 6
    expected = (m_b * 0.002 + i_b * 0.003 / RP.thruster_lever_arm) / (RP.isp * 9.80665)
    assert F[0, 5] == 0.0  # holding the command costs nothing
    assert F[1, 5] == pytest.approx(expected, rel=1e-12)


def test_approach_funnel_rows(kin):
    funnel = (0.3, np.radians(10.0), np.radians(30.0), np.radians(20.0))
    ev = StepEvaluator(kin, RP, SC, 0.1, align_funnel=funnel)
    fk = kin.forward(SC.q0[None])
    e = ev.funnel_excess(fk, GOAL)[0]
    # q0: EE link along e_p (tilt 0); r_d at acos(0.158 / 0.296) = 57.7 deg from e_p.
    s = D0 / 0.3
    assert e[0] == pytest.approx(-np.radians(10 + 20 * s), abs=1e-6)
    cone = np.degrees(np.arccos(0.158 / D0))
    assert e[1] == pytest.approx(np.radians(cone - (20 + 40 * s)), abs=1e-4)
    ctx = _ctx()
    res = ev.evaluate(ctx, np.zeros((1, 12)))
    assert _row(res, "funnel_tilt")[0] < 0 and _row(res, "funnel_cone")[0] < 0
    # Tilting the last joint by 40 deg breaks the tilt bound.
    q = SC.q0.copy()
    q[10] = np.radians(40.0)
    res = ev.evaluate(_ctx(q=q), np.zeros((1, 12)))
    assert _row(res, "funnel_tilt")[0] > 0


def test_planner_can_ignore_obstacles():
    env = gym.make("CFSR/ReachObstacle-v0")
    obs, _ = env.reset(seed=0)
    on, off = NSGA2Planner(env, seed=0), NSGA2Planner(env, seed=0, avoid_obstacles=False)
    on.predict(obs, episode_start=True)
    off.predict(obs, episode_start=True)
    assert on._n_obstacles == 1 and off._n_obstacles == 0


def test_planner_benchmark_lines():
    from planners.bench import planner_benchmark_lines

    lines = planner_benchmark_lines(2)
    assert lines[0] == "## Planner"
    rows = [line for line in lines if line.startswith("| `CFSR/")]
    assert len(rows) == 10 and {"warm", "cold"} == {r.split("|")[3].strip() for r in rows}
    for name in ("ReachBlocked-v0", "ReachClient-v0", "RandomReachClient-v0", "ReachClutter-v0"):
        assert any(f"/{name}`" in r for r in rows), name
    assert {"DT", "DCT"} == {r.split("|")[2].strip() for r in rows}
    with pytest.raises(ValueError, match="n_steps"):
        planner_benchmark_lines(0)


def test_paper_preset_is_the_paper_formulation_only(kin):
    """preset='paper': f1-f6 and Table 1's rows, none of ours (no f7, funnel, limits, tool clearance,
    safety-segment rate or keep-out rows, no prefer-progress or smoothing fallback)."""
    env = gym.make("CFSR/ReachObstacle-v0")
    planner = NSGA2Planner(env, preset="paper")
    planner.reset()
    ev = planner.evaluator
    assert not ev.thrust_objective and ev.align_funnel is None and ev.safety_rate is None
    assert not (planner.prefer_progress or planner.smoothing_fallback)
    q = SC.q0.copy()
    q[0] -= 0.058
    q[2] -= 0.2
    safety = _ctx(SEGMENT_SAFETY, q=q, entry=np.full(12, 0.01), n_obs=1)
    names = ev.constraint_names(safety)
    assert names == [f"ceiling[{i}]" for i in range(12)] + ["impact", "progress", "approach_angle"]
    free = ev.constraint_names(_ctx(SEGMENT_FREE))
    assert free == [f"rate_base[{i}]" for i in range(6)] + [f"rate_arm[{i}]" for i in range(6)] + [
        "impact",
        "d_decrease",
        "approach_angle",
    ]
    assert ev.evaluate(_ctx(SEGMENT_FREE), np.zeros((2, 12))).F.shape == (2, 5)
    # the default preset keeps every addition
    default = NSGA2Planner(env)
    default.reset()
    assert "tool_clearance" in default.evaluator.constraint_names(safety)
    assert "funnel_tilt" in default.evaluator.constraint_names(safety)
    assert any(n.startswith("keepout") for n in default.evaluator.constraint_names(safety))
    # an addition asked for explicitly contradicts the paper preset
    with pytest.raises(ValueError, match="preset='paper' has no fuel_weight"):
        NSGA2Planner(env, preset="paper", fuel_weight=0.3)
    with pytest.raises(ValueError, match="preset must be one of"):
        NSGA2Planner(env, preset="ours")
    env.close()


def test_cli_asks_for_nu_and_compares_tracking(tmp_path):
    cmd = [sys.executable, "-m", "planners.run", "--env", "CFSR/Reach-v0", "--preset", "paper"]
    cmd += ["-o", str(tmp_path), "--max-steps", "4", "--n-gen", "2", "--compare-tracking", "--no-figures"]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=180)
    assert res.returncode == 0, res.stderr
    assert "preset paper, asked for nu = 1 mm" in res.stdout and "DCT / DT fuel" in res.stdout
    for mode in ("DT", "DCT"):
        data = json.loads((tmp_path / f"CFSR-Reach-v0_{mode}_seed0.json").read_text())
        assert data["config"]["env_kwargs"]["success_threshold"] == 0.001
        assert data["config"]["preset"] == "paper"


def test_keepout_rows_keep_the_stopping_distance_free(kin):
    """keepout_brake: the keep-out row at closing speed v is d_critical + margin + v^2 / (2 a) - d_ob(t+1)."""
    centre = np.array([[0.9, 0.0, 0.5]])
    radius = np.array([0.0])

    def dist_fn(fk):  # point obstacle, CoM distances: (N, B, 1)
        return com_distances(fk, centre, radius)

    a = 0.01
    ev_brake = StepEvaluator(kin, RP, SC, 0.1, dist_fn, keepout_margin=0.003, keepout_brake=a)
    ev_plain = StepEvaluator(kin, RP, SC, 0.1, dist_fn, keepout_margin=0.003)
    x = np.zeros((3, 12))
    x[1, 0], x[2, 0] = -0.04, 0.04  # base (at x = 1.4) moving towards the obstacle / away, 4 cm/s
    d_t = dist_fn(kin.forward(SC.q0[None])).reshape(-1)
    ctx = StepContext.make(**{**_ctx(SEGMENT_AVOID, n_obs=1).__dict__, "obstacle_distances": d_t})
    e_b, e_p = ev_brake.evaluate(ctx, x), ev_plain.evaluate(ctx, x)
    rows = [i for i, n in enumerate(e_b.g_names) if n.startswith("keepout")]
    dist = e_b.obstacle_distances
    closing = np.maximum(d_t[None] - dist, 0.0) / 0.1
    np.testing.assert_allclose(e_b.G[:, rows] - e_p.G[:, rows], closing**2 / (2 * a) / 1e-3, rtol=1e-9)
    # The base's own row: closing at 4 cm/s asks 8 cm of room; standing still or opening pairs none.
    assert closing[1, 0] == pytest.approx(0.04, rel=1e-6)
    assert (e_b.G[1, rows[0]] - e_p.G[1, rows[0]]) * 1e-3 == pytest.approx(0.08, rel=1e-6)
    np.testing.assert_array_equal(e_b.G[0, rows], e_p.G[0, rows])  # standing still
    opening = closing == 0.0
    assert opening[2, 0] and opening.sum() >= 7
    np.testing.assert_array_equal(e_b.G[:, rows][opening], e_p.G[:, rows][opening])


def test_f1_is_the_detour_length_with_obstacles_and_the_straight_d_in_the_paper_preset():
    from planners.detour import detour_length

    env = gym.make("CFSR/ReachObstacle-v0")
    env.reset(seed=0)
    planner = NSGA2Planner(env)
    planner.reset()
    ev = planner.evaluator
    o = env.unwrapped.obstacles[0]
    # inflated by d_critical + keepout_margin + EE radius (4 cm), no pad by default
    np.testing.assert_allclose(ev.detour_radii, [o.radius + SC.d_critical + 0.003 + 0.04])
    rng = np.random.default_rng(0)
    x = rng.uniform(-0.01, 0.01, (8, 12))
    ctx = _ctx(SEGMENT_AVOID, n_obs=1)
    e = ev.evaluate(ctx, x)
    np.testing.assert_allclose(e.F[:, 0], detour_length(e.ee_next, GOAL, ev.detour_centers, ev.detour_radii))
    assert np.all(e.F[:, 0] >= e.d_next - 1e-12)
    paper = NSGA2Planner(env, preset="paper")
    paper.reset()
    assert not paper.evaluator.detour and paper.evaluator.keepout_brake is None
    np.testing.assert_allclose(
        paper.evaluator.evaluate(ctx, x).F[:, 0], paper.evaluator.evaluate(ctx, x).d_next
    )


def test_avoidance_choice_keeps_a_progress_floor():
    """In collision avoidance the choice is among feasible candidates that decrease f1 by at least
    ``avoid_progress`` of the best feasible decrease; infeasible and backwards candidates never count."""
    from types import SimpleNamespace

    from pymoo.core.population import Population

    env = gym.make("CFSR/ReachObstacle-v0")
    planner = NSGA2Planner(env, avoid_progress=0.5)
    ref = 1.0
    # f1 (length to go), f6-like second objective; the 0.80 candidate is infeasible
    F = np.array([[0.99, 0.0], [0.97, 0.1], [0.95, 0.5], [0.90, 0.9], [0.80, 1.0], [1.02, 0.0]])
    CV = np.array([0, 0, 0, 0, 1.0, 0])[:, None]
    X = np.arange(len(F), dtype=float)[:, None]
    pop = Population.new("X", X, "F", F, "CV", CV)
    planner.reset()
    near = planner.scenario.d_sphere - 0.01
    # (body, obstacle) distances of 2 bodies x 2 obstacles: both obstacles within d_sphere of some body
    two = SimpleNamespace(
        progress_reference=ref, n_obstacles=2, obstacle_distances=np.array([near, 1, 1, near])
    )
    Xk, Fk = planner._prefer_progress(pop, two, X, F)
    # best feasible gain 0.10 -> floor 0.05: candidates 2 (0.05) and 3 (0.10) stay, both non-dominated
    assert sorted(Xk[:, 0].astype(int)) == [2, 3]
    # one zone in play (the paper scenarios): every feasible candidate that decreases f1 (non-dominated)
    one = SimpleNamespace(
        progress_reference=ref, n_obstacles=2, obstacle_distances=np.array([near, 1, near, 1])
    )
    assert sorted(planner._prefer_progress(pop, one, X, F)[0][:, 0].astype(int)) == [0, 1, 2, 3]
    planner0 = NSGA2Planner(env, avoid_progress=0.0)
    planner0.reset()
    Xk, _ = planner0._prefer_progress(pop, two, X, F)
    assert sorted(Xk[:, 0].astype(int)) == [0, 1, 2, 3]
    with pytest.raises(ValueError, match="avoid_progress"):
        NSGA2Planner(env, avoid_progress=1.5)
