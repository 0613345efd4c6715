"""The compiled inner loop (cfsr_gym/_ext/fastloop.cpp) equals the Python reference path of ClosedLoop.step.

Both paths run the same operations on the same Pinocchio library; they differ only in the order of a few
floating-point sums (OpenBLAS matrix-vector products and LAPACK's Cholesky in numpy/scipy, Eigen in C++),
i.e. in the last bits. In DT that stays at 1e-13. In DCT the coupling reference differentiates CRBA by a
forward difference with a 1e-7 s step, which turns any last-bit change of the state into a ~1e-10 change of
the base reference acceleration: the Python path itself moves by as much when its start state moves by one
bit (``test_dct_noise_floor_of_the_python_path``), and that floor sets the DCT tolerance below.
"""

from __future__ import annotations

import copy
import pickle

import gymnasium as gym
import numpy as np
import pytest

import cfsr_gym  # noqa: F401
from cfsr_gym.conventions import NQ
from cfsr_gym.disturbance import (
    ConstantDisturbance,
    Disturbance,
    ModelMismatch,
    RandomDisturbance,
    SinusoidalDisturbance,
)
from cfsr_gym.params import RobotParams
from cfsr_gym.simulation import ClosedLoop, fast_path_available

#: m, rad, kg and their rates (the golden-trajectory tolerance).
TOL = 1e-9
#: N, N m: efforts are ~1e2-1e3 times the states (base mass 200 kg, D a with |a| ~ 1).
TOL_EFFORT = 1e-7
LIMITS = RobotParams().velocity_limits
STATE_FIELDS = ("q", "v", "q_d", "qdot_d", "tracking_error", "fuel_used", "fuel_used_step", "fuel_remaining")
EFFORT_FIELDS = ("tau", "effort", "effort_max", "coupling_wrench")

pytestmark = pytest.mark.skipif(
    not fast_path_available(), reason="cfsr_gym._fastloop is not built (pip install -e .)"
)


def test_the_extension_is_built():
    """The CI build must produce the compiled loop (the skip above is for a machine without a compiler)."""
    assert fast_path_available()


def _disturbance():
    return (
        ConstantDisturbance([0.3, -0.2, 0.1, 0.02, 0.0, -0.01, 0.05, 0, 0, 0, 0, 0])
        + SinusoidalDisturbance([0.2, 0.2, 0, 0, 0, 0.01, 0, 0.02, 0, 0, 0, 0], 0.3)
        + RandomDisturbance(0.05, seed=None)
    )


def _pair(tracking: str, **kw) -> tuple[ClosedLoop, ClosedLoop]:
    py = ClosedLoop(tracking, fast=False, seed=7, **copy.deepcopy(kw))
    fast = ClosedLoop(tracking, fast=True, seed=7, **copy.deepcopy(kw))
    assert py._fast is None and fast.uses_fast_path
    return py, fast


def _commands(n: int, seed: int, scale: float = 1.0) -> np.ndarray:
    return np.random.default_rng(seed).uniform(-1, 1, (n, NQ)) * LIMITS * scale


def _compare(py: ClosedLoop, fast: ClosedLoop, cmds: np.ndarray, tol: float, tol_effort: float) -> dict:
    """Step both with ``cmds``; assert every StepResult field and the loop state agree; return the worst."""
    worst: dict[str, float] = {}

    def check(name, a, b, t):
        err = float(np.max(np.abs(np.asarray(a, float) - np.asarray(b, float))))
        worst[name] = max(worst.get(name, 0.0), err)
        assert err <= t, f"{name}: |python - compiled| = {err:.3g} > {t:g}"

    for c in cmds:
        a, b = py.step(c), fast.step(c)
        for f in STATE_FIELDS + ("coupling_velocity", "base_mass", "t"):
            check(f, getattr(a, f), getattr(b, f), tol)
        for f in EFFORT_FIELDS:
            check(f, getattr(a, f), getattr(b, f), tol_effort)
        assert a.saturated == b.saturated
        worst["saturated steps"] = worst.get("saturated steps", 0) + a.saturated
        check("base_mass_estimate", a.base_mass_estimate, b.base_mass_estimate, 1e3 * tol)
        ca, cb = py.controller, fast.controller
        check("integral", ca.integral, cb.integral, tol)
        check("s", ca.s, cb.s, tol)
        assert np.array_equal(ca.saturated, cb.saturated)
        check("reference offset", py.reference._offset, fast.reference._offset, tol)
        check("plant base mass", py.plant.base_mass, fast.plant.base_mass, tol)
        assert py._n_step == fast._n_step and py.reference.step_index == fast.reference.step_index
    return worst


@pytest.mark.parametrize("tracking", ["DT", "DCT"])
def test_random_commands_with_mismatch_and_disturbance(tracking):
    py, fast = _pair(
        tracking,
        mismatch=ModelMismatch(base_mass=0.1, link_masses=0.05, payload_mass=0.5),
        disturbance=_disturbance(),
    )
    worst = _compare(py, fast, _commands(20, 1), TOL, TOL_EFFORT)  # saturates the base
    worst2 = _compare(py, fast, _commands(40, 2, 0.2), TOL, TOL_EFFORT)  # adapts
    worst = {k: max(v, worst2[k]) for k, v in worst.items()}
    assert worst["saturated steps"] > 0 and py.controller.base_mass_estimate != py.controller.m0
    print(tracking, {k: f"{v:.1e}" for k, v in worst.items()})


@pytest.mark.parametrize("tracking", ["DT", "DCT"])
def test_tank_running_dry_and_empty(tracking):
    """A nearly empty tank: the wrench is scaled down in the step it runs out, then the base is free."""
    py, fast = _pair(tracking, mismatch=ModelMismatch(base_mass=-0.05, link_masses=0.1))
    for cl in (py, fast):
        cl.reset(fuel=3e-4)
    worst = _compare(py, fast, _commands(30, 2), TOL, TOL_EFFORT)
    assert py.tank.empty and fast.tank.empty
    print(tracking, {k: f"{v:.1e}" for k, v in worst.items()})


@pytest.mark.parametrize("tracking", ["DT", "DCT"])
def test_switching_paths_mid_episode(tracking):
    """log=True steps run in Python, the others compiled: the state the two share stays consistent."""
    ref = ClosedLoop(tracking, fast=False, disturbance=_disturbance(), seed=3)
    mixed = ClosedLoop(tracking, disturbance=_disturbance(), seed=3)
    assert mixed.uses_fast_path
    for k, c in enumerate(_commands(20, 4)):
        a, b = ref.step(c), mixed.step(c, log=(k % 3 == 1))
        np.testing.assert_allclose(b.q, a.q, rtol=0, atol=TOL)
        np.testing.assert_allclose(b.v, a.v, rtol=0, atol=TOL)
        assert b.fuel_used == pytest.approx(a.fuel_used, abs=TOL)


def test_copies_and_pickles_keep_the_compiled_loop():
    cl = ClosedLoop("DCT", mismatch=ModelMismatch(payload_mass=0.3), disturbance=_disturbance(), seed=5)
    cmds = _commands(12, 5)
    for c in cmds[:6]:
        cl.step(c)
    twins = [copy.deepcopy(cl), pickle.loads(pickle.dumps(cl))]
    for t in twins:
        assert t.uses_fast_path and t._fast is not cl._fast
    for c in cmds[6:]:
        want = cl.step(c)
        for t in twins:
            got = t.step(c)
            np.testing.assert_array_equal(got.q, want.q)
            np.testing.assert_array_equal(got.v, want.v)


class _StateDependent(Disturbance):
    """A disturbance that reads q: only the Python path can evaluate it at every inner step."""

    def __call__(self, t, q):
        return np.r_[np.zeros(6), 0.1 * q[6:]]


def test_unsupported_disturbance_and_switches_fall_back_to_python(monkeypatch):
    cl = ClosedLoop("DT", disturbance=_StateDependent())
    assert cl._fast is not None and not cl.uses_fast_path
    ref = ClosedLoop("DT", disturbance=_StateDependent(), fast=False)
    for c in _commands(5, 6):
        np.testing.assert_array_equal(cl.step(c).q, ref.step(c).q)
    monkeypatch.setenv("CFSR_FAST", "0")
    assert ClosedLoop("DT")._fast is None
    assert ClosedLoop("DT", fast=True)._fast is not None


def test_dct_noise_floor_of_the_python_path():
    """The tolerance above is the Python path's own sensitivity: one bit in q0 moves DCT's state as much."""
    cmds = _commands(40, 1)
    a = ClosedLoop("DCT", fast=False, disturbance=_disturbance(), seed=7)
    b = ClosedLoop("DCT", fast=False, disturbance=_disturbance(), seed=7)
    q0 = a.q.copy()
    q0[6:] = 0.1
    a.reset(q0.copy(), seed=7)
    q0[6] = np.nextafter(q0[6], 1.0)
    b.reset(q0, seed=7)
    err = max(float(np.max(np.abs(a.step(c).v - b.step(c).v))) for c in cmds)
    assert 1e-13 < err < TOL


@pytest.mark.parametrize("env_id", ["CFSR/Reach-v0", "CFSR/ReachObstacle-v0"])
@pytest.mark.parametrize("tracking", ["DT", "DCT"])
def test_envs_run_compiled_and_match_python(env_id, tracking, monkeypatch):
    """The env (golden-test configuration) runs the compiled loop by default and matches CFSR_FAST=0."""
    from golden import DISTURBANCE, MISMATCH, actions

    fast = gym.make(env_id, tracking=tracking, disturbance=DISTURBANCE, mismatch=MISMATCH)
    assert fast.unwrapped.sim.uses_fast_path
    monkeypatch.setenv("CFSR_FAST", "0")
    py = gym.make(env_id, tracking=tracking, disturbance=DISTURBANCE, mismatch=MISMATCH)
    assert py.unwrapped.sim._fast is None
    fast.reset(seed=0)
    py.reset(seed=0)
    for a in actions(30):
        o1, r1, t1, _, i1 = fast.step(a)
        o2, r2, t2, _, i2 = py.step(a)
        # float32 observation; the clearance rows are fcl's GJK distances, which converge to ~1e-6 m only
        # and can jump by a few of those between two states 1e-16 apart (a witness feature switch)
        lay = fast.unwrapped.layout
        geo = np.zeros(o1.shape, dtype=bool)
        for name in ("clearance", "self_clearance", "ee_clearance"):
            geo[lay.slices[name]] = True
        np.testing.assert_allclose(o1[~geo], o2[~geo], rtol=0, atol=1e-6)
        np.testing.assert_allclose(o1[geo], o2[geo], rtol=0, atol=2e-5)
        assert r1 == pytest.approx(r2, abs=TOL) and t1 == t2 and i1.keys() == i2.keys()
        assert i1["d"] == pytest.approx(i2["d"], abs=TOL)
        if t1:
            break


def test_compiled_broad_phase_equals_numpy():
    """CollisionScene's compiled bounds (AABBs, overlaps, distance bounds) give the numpy path's answers."""
    from cfsr_gym.collision import BoxObstacle, CollisionScene, SphereObstacle
    from cfsr_gym.dynamics import RobotModel
    from cfsr_gym.params import ScenarioParams

    robot = RobotModel()
    obstacles = [
        SphereObstacle((0.56, 0.13, 0.6), 0.05, "ball"),
        BoxObstacle((0.9, -0.1, 0.4), (0.1, 0.2, 0.1)),
    ]
    fast = CollisionScene.from_robot(robot, obstacles=obstacles)
    ref = CollisionScene.from_robot(robot, obstacles=obstacles)
    ref._bounds = None
    assert fast._bounds is not None
    rng = np.random.default_rng(0)
    q0 = ScenarioParams().q0
    n_hits = n_self = 0
    for _ in range(200):
        q = q0 + np.r_[rng.normal(0, 0.1, 6), rng.uniform(-2.5, 2.5, 6)]
        robot.forward(q)
        t = robot.body_placement_array()
        fast.update_array(t)
        ref.update(robot.body_placements())
        np.testing.assert_allclose(fast._lo, ref._lo, rtol=0, atol=1e-12)
        np.testing.assert_allclose(fast._hi, ref._hi, rtol=0, atol=1e-12)
        c1, c2 = fast.check(), ref.check()
        assert c1 == c2
        d1, d2 = fast.distances(), ref.distances()
        np.testing.assert_allclose(d1.distance, d2.distance, rtol=0, atol=1e-12)
        assert np.array_equal(d1.exact, d2.exact)
        np.testing.assert_allclose(fast.self_distances(), ref.self_distances(), rtol=0, atol=1e-12)
        n_hits += c1.is_collision
        n_self += any(p[1] in robot.body_names for p in c1.pairs)
    assert n_hits > 10 and n_self > 5  # the sample reaches contacts, self-contacts included
    with pytest.raises(ValueError, match="NaN"):
        fast.update_array(np.full_like(t, np.nan))


@pytest.mark.parametrize("env_id", ["CFSR/ReachObstacle-v0", "CFSR/RandomReachObstacle-v0"])
def test_measure_compiled_equals_python_at_the_same_states(env_id):
    """measure() at one state gives the same derived state through the compiled kinematics (the env's
    default) and through Pinocchio from Python, and the planner's view measures the nominal model alike
    (no mismatch: the same robot) — every field, along an episode that comes near the obstacles."""
    from cfsr_gym.envs.measure import measure

    env = gym.make(env_id)
    u = env.unwrapped
    env.reset(seed=3)
    rng = np.random.default_rng(0)
    near = False
    for _ in range(40):
        env.step(rng.uniform(-1, 1, u.nq))
        q, v = u.sim.q.copy(), u.sim.v.copy()
        args = (u.plant, copy.deepcopy(u.scene), q, v, u.goal, u.scenario, u.reward_weights.d_cap)
        compiled, python = measure(*args, fast=u.sim._fast), measure(*args, fast=None)
        viewed = u.planning_view().measure(q, v, u.goal)
        for m in (python, viewed):
            for name in ("ee", "ee_vel", "approach_vec"):
                np.testing.assert_allclose(getattr(compiled, name), getattr(m, name), rtol=0, atol=TOL)
            for name in ("manipulability", "d", "ee_clearance"):
                assert getattr(compiled, name) == pytest.approx(getattr(m, name), abs=TOL)
            # fcl's GJK distances converge to ~1e-6 m (see test_envs_run_compiled_and_match_python)
            for name in ("clearance_obstacles", "clearance", "self_clearance"):
                np.testing.assert_allclose(getattr(compiled, name), getattr(m, name), rtol=0, atol=2e-5)
            assert compiled.segment == m.segment and compiled.collision == m.collision
        assert compiled.d_approach == pytest.approx(
            min(np.linalg.norm(compiled.approach_vec), u.reward_weights.d_cap), abs=TOL
        )
        np.testing.assert_allclose(compiled.ee, u.ee, rtol=0, atol=0)  # what the env measured itself
        near |= compiled.min_obstacle_clearance < u.scenario.d_sphere
    assert u.sim.uses_fast_path and near


@pytest.mark.parametrize("arm", ["paper", "arm7"])
def test_compiled_batch_kinematics_equals_numpy(arm, tmp_path, monkeypatch):
    """The planner's batched chain and EE Jacobian (cfsr_gym._fastloop.BatchChain) against the numpy
    reference, for the shipped arm and a 7-joint mesh arm with unaligned axes: joint frames, EE points,
    body placements and Jacobians within 1e-12 on 200 random configurations; CFSR_FAST=0 gives numpy."""
    from narm import write_arm_urdf

    from cfsr_gym.dynamics import RobotModel
    from cfsr_gym.kinematics import BatchKinematics

    robot = RobotModel() if arm == "paper" else RobotModel(urdf_path=write_arm_urdf(tmp_path))
    fast = BatchKinematics(robot)
    assert fast.compiled
    monkeypatch.setenv("CFSR_FAST", "0")
    ref = BatchKinematics(robot)
    assert not ref.compiled
    q = np.random.default_rng(3).uniform(-2.0, 2.0, (200, robot.nq))
    a, b = fast.forward(q), ref.forward(q)
    for name in ("ee_pos", "joint_rot", "joint_pos", "joint_axis", "base_rot", "com_pos"):
        np.testing.assert_allclose(getattr(a, name), getattr(b, name), rtol=0, atol=1e-12, err_msg=name)
    for name in robot.body_names:
        np.testing.assert_allclose(a.body_placements[name], b.body_placements[name], rtol=0, atol=1e-12)
    np.testing.assert_allclose(fast.ee_jacobian(q), ref.ee_jacobian(q), rtol=0, atol=1e-12)
    np.testing.assert_allclose(fast.manipulability(q), ref.manipulability(q), rtol=0, atol=1e-12)
    # and the numpy path is Pinocchio's (the reference of the reference), at one configuration
    robot.forward(q[0])
    np.testing.assert_allclose(a.ee_pos[0], robot.data.oMf[robot.ee_frame].translation, atol=1e-12)
    np.testing.assert_allclose(fast.ee_jacobian(q[:1])[0], robot.ee_jacobian(q[0]), atol=1e-12)
    with pytest.raises(ValueError, match=r"q must have shape \(N, "):
        fast.forward(np.zeros((3, robot.nq + 1)))


def test_env_kinematics_batch_is_the_single_call_row_by_row():
    """FastLoop.kinematics_batch (the controller-rate keep-out check's placements of a step's inner states)
    is kinematics(q_k, v) for every row, bit for bit; a wrong shape is refused with a message."""
    env = gym.make("CFSR/RandomReachObstacle-v0").unwrapped
    fast = env.sim._fast
    q = env.sim.q + np.random.default_rng(4).uniform(-0.3, 0.3, (9, env.nq))
    v = np.random.default_rng(5).uniform(-0.1, 0.1, env.nq)
    want = np.stack([fast.kinematics(qk, v) for qk in q])
    np.testing.assert_array_equal(fast.kinematics_batch(q, v), want)
    with pytest.raises(ValueError, match=r"kinematics_batch: Q must be \(K, nq\)"):
        fast.kinematics_batch(q[:, :-1], v)
