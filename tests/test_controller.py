"""Tests of the adaptive H-infinity controller, the reference generator and the fuel model."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cfsr_gym.controller import HInfController, hinf_gains
from cfsr_gym.conventions import G0, NQ, euler_zyx_rate_matrix
from cfsr_gym.disturbance import Disturbance
from cfsr_gym.dynamics import RobotModel
from cfsr_gym.fuel import FuelTank, fuel_rate
from cfsr_gym.params import RobotParams
from cfsr_gym.reference import ReferenceGenerator
from cfsr_gym.simulation import ClosedLoop

Q0 = np.array([1.4, 0, 0.5, 0, 0, 0, 0, 0, 0, 0, 0, 0], dtype=float)


@pytest.fixture(scope="module")
def model() -> RobotModel:
    return RobotModel()


def test_default_gains_match_docstring_and_solve_are():
    p, k = hinf_gains((1.0, 25.0, 25.0), 0.1, 1.0)
    np.testing.assert_allclose(k, [7.928, 23.282, 16.667], atol=2e-3)
    a = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], float)
    b = np.array([[1.0], [0], [0]])
    res = a.T @ p + p @ a + np.diag([1.0, 25, 25]) - p @ b * (1 / 0.1 - 1 / 1.0**2) @ b.T @ p
    assert np.abs(res).max() < 1e-8
    ctrl = HInfController(RobotModel())
    # (l + k)(l^2 + L1 l + L2) reproduces the Riccati closed-loop polynomial
    np.testing.assert_allclose(ctrl.lam1 + ctrl.k_s, ctrl.gains[:, 0], rtol=1e-9)
    np.testing.assert_allclose(ctrl.lam2 + ctrl.k_s * ctrl.lam1, ctrl.gains[:, 1], rtol=1e-9)
    np.testing.assert_allclose(ctrl.k_s * ctrl.lam2, ctrl.gains[:, 2], rtol=1e-9)
    np.testing.assert_allclose([ctrl.k_s[0], ctrl.lam1[0], ctrl.lam2[0]], [1.03, 6.90, 16.17], atol=0.01)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(gamma=0.3), "gamma must exceed sqrt"),  # R = 0.1 needs gamma > 0.316
        (dict(q_weights=(1.0, 1.0, 0.0)), "q3 > 0"),
        (dict(q_weights=(1.0, np.nan, 1.0)), "q_weights"),
        (dict(r_weight=-1.0), "r_weight"),
        (dict(q_weights=np.ones((5, 3))), "broadcast"),
    ],
)
def test_inadmissible_design_raises(model, kwargs, match):
    with pytest.raises(ValueError, match=match):
        HInfController(model, **kwargs)


def test_bad_controller_input_raises(model):
    ctrl = HInfController(model)
    z = np.zeros(NQ)
    bad = z.copy()
    bad[4] = np.nan
    with pytest.raises(ValueError, match="NaN or inf"):
        ctrl.compute(Q0, z, bad, z, z, 0.01)
    with pytest.raises(ValueError, match="NaN or inf"):
        ctrl.compute(Q0, z, Q0, z, np.full(NQ, np.inf), 0.01)
    with pytest.raises(ValueError, match="shape"):
        ctrl.compute(Q0, z, Q0, np.zeros(6), z, 0.01)
    with pytest.raises(ValueError, match="dt"):
        ctrl.compute(Q0, z, Q0, z, z, 0.0)


def test_base_mass_regressor_matches_pinocchio(model):
    """D, C are affine in the base mass: the analytic regressor equals the change of Pinocchio's D a + C y."""
    rng = np.random.default_rng(3)
    heavy = model.copy()
    dm = 17.0
    heavy.set_base_mass(model.base_mass + dm)
    ctrl = HInfController(model)
    for _ in range(3):
        q = Q0 + rng.uniform(-0.4, 0.4, NQ)
        v, a, y = rng.normal(size=(3, NQ))
        ctrl.prepare(q, v)
        want = (heavy.mass_matrix(q) - model.mass_matrix(q)) @ a + (
            heavy.coriolis_matrix(q, v) - model.coriolis_matrix(q, v)
        ) @ y
        got = np.array(ctrl._base_term(a, y)) * dm
        np.testing.assert_allclose(got[:6], want[:6], atol=1e-6)  # C by finite differences of CRBA
        assert np.abs(want[6:]).max() < 1e-6  # the base mass does not reach the joints
        # the controller's C(q, v) b (two RNEA calls) is the Christoffel product
        np.testing.assert_allclose(ctrl._coriolis_product(y), model.coriolis_matrix(q, v) @ y, atol=1e-6)


def test_dct_coupling_reference_is_derivative_of_k_thetadot(model):
    """coupling_reference: vel = K(q) theta_dot, acc = d/dt(K theta_dot) (checked by finite differences)."""
    ctrl = HInfController(model)
    ctrl.base_mass_estimate = 190.0  # exercises the estimate correction
    rng = np.random.default_rng(5)
    q = Q0 + rng.uniform(-0.3, 0.3, NQ)
    v = rng.normal(scale=0.1, size=NQ)
    thd, thdd = v[6:], rng.normal(scale=0.1, size=6)
    ctrl.prepare(q, v)
    vel, acc = ctrl.coupling_reference(thd, thdd)
    est = model.copy()
    est.set_base_mass(190.0)
    np.testing.assert_allclose(vel, est.coupling_matrix(q) @ thd, atol=1e-12)
    h = 1e-6
    vd = np.concatenate([v[:6], thd])
    ctrl.prepare(q + h * vd, vd)
    vel2, _ = ctrl.coupling_reference(thd + h * thdd, thdd)
    np.testing.assert_allclose(acc, (vel2 - vel) / h, atol=1e-6)


def test_saturation_limits_physical_efforts(model):
    ctrl = HInfController(model)
    q = Q0.copy()
    q[3:6] = [0.4, -0.45, 0.3]  # tilted base: tau_phi and n_sc differ
    z = np.zeros(NQ)
    q_d = q - np.r_[np.full(3, 0.3), np.full(3, 0.5), np.full(6, 2.0)]
    tau = ctrl.compute(q, z, q_d, z, z, 0.01)
    e = euler_zyx_rate_matrix(q[3:6])
    n = np.linalg.solve(e.T, tau[3:6])
    assert np.abs(tau[:3]).max() <= 10.0 + 1e-12 and np.isclose(np.abs(tau[:3]).max(), 10.0)
    assert np.abs(n).max() <= 2.0 + 1e-12 and np.isclose(np.abs(n).max(), 2.0)
    assert np.abs(tau[6:]).max() <= 20.0 + 1e-12
    np.testing.assert_allclose(ctrl.torque, n, atol=1e-12)
    assert ctrl.saturated[:6].all()
    # anti-windup: saturated channels do not integrate
    assert np.all(ctrl.integral[ctrl.saturated] == 0.0)


def test_reference_blend_is_consistent():
    ref = ReferenceGenerator(0.1, 0.01)
    q0 = np.arange(NQ, dtype=float)
    ref.reset(q0)
    v1 = np.linspace(-0.1, 0.1, NQ)
    v2 = -0.5 * v1
    samples = []
    for cmd in (v1, v2):
        ref.set_command(cmd)
        for _ in range(ref.n_inner):
            samples.append(ref.sample())
            ref.advance()
    q_end, qd_end, qdd_end = ref.sample()
    np.testing.assert_allclose(q_end, q0 + 0.1 * (0 + v1) / 2 + 0.1 * (v1 + v2) / 2, atol=1e-15)
    np.testing.assert_allclose(qd_end, v2, atol=1e-15)
    np.testing.assert_allclose(qdd_end, 0.0, atol=1e-14)  # cosine blend: no acceleration jump
    # peak acceleration of the cosine blend is (pi/2) |dv| / T (at mid-step)
    acc = np.abs(np.array([s[2] for s in samples[:10]])).max(0)
    np.testing.assert_allclose(acc.max(), math.pi / 2 * np.abs(v1).max() / 0.1, rtol=0.02)
    # central differences: q_d' = qdot_d and qdot_d' = qddot_d (fine inner step; O(h^2 q''') errors)
    fine = ReferenceGenerator(0.1, 0.001)
    fine.reset(q0)
    fine.set_command(v1)
    s3 = []
    for _ in range(fine.n_inner):
        s3.append(fine.sample())
        fine.advance()
    qs, vs, acs = (np.array([s[i] for s in s3]) for i in range(3))
    np.testing.assert_allclose((qs[2:] - qs[:-2]) / 0.002, vs[1:-1], atol=2e-5)
    np.testing.assert_allclose((vs[2:] - vs[:-2]) / 0.002, acs[1:-1], atol=5e-4)
    with pytest.raises(ValueError, match="NaN"):
        ref.set_command(np.full(NQ, np.nan))
    with pytest.raises(ValueError, match="integer"):
        ReferenceGenerator(0.1, 0.03)


def test_fuel_rate_and_tank():
    rate = fuel_rate(np.array([1.0, -2.0, 0.0]), np.array([0.5, 0.0, -0.25]), 220.0, 0.25)
    assert math.isclose(rate, (3.0 + 0.75 / 0.25) / (220.0 * G0), rel_tol=1e-14)
    tank = FuelTank(capacity=1.0, remaining=1e-4)
    f, n = [10.0, 0.0, 0.0], [0.0, 0.0, 0.0]
    assert tank.burn(f, n, 0.01) == 1.0  # 10 N for 10 ms: 4.6e-5 kg
    scale = tank.burn(f, n, 0.02)  # asks 9.3e-5, only 5.4e-5 left
    assert 0 < scale < 1 and tank.remaining == 0.0 and math.isclose(tank.used, 1e-4)
    assert tank.burn(f, n, 0.01) == 0.0 and tank.empty


class AccelerationChannel(Disturbance):
    """w = D(q) w_a(t): a sinusoidal acceleration disturbance in coordinate ``i`` (the design's channel)."""

    generalized = True

    def __init__(self, plant: RobotModel, i: int, amp: float, omega: float) -> None:
        self.plant, self.i, self.amp, self.omega = plant, i, amp, omega

    def accel(self, t: float) -> np.ndarray:
        w = np.zeros(NQ)
        w[self.i] = self.amp * math.sin(self.omega * t)
        return w

    def __call__(self, t, q):
        return self.plant.mass_matrix(q) @ self.accel(t)


@pytest.mark.parametrize("coord", [0, 4, 7])
def test_empirical_l2_gain_below_gamma(coord):
    """Measured L2 gain from w_a (acceleration channel) to z = [Q^1/2 x; R^1/2 u] is <= gamma.

    Drive coordinate ``coord`` at the peak frequency of the linear design's |T_zw(jw)| from zero error,
    adaptation off (the H-infinity bound is the non-adaptive law's); the gain is
    sqrt(int |z|^2 / int |w_a|^2) over 15 s, which must also be close to the analytic peak (0.48 here).
    """
    cl = ClosedLoop(controller_kwargs=dict(adaptation_gain=0.0))
    ctrl = cl.controller
    a_cl, b, c_z = ctrl.closed_loop_matrices(coord)
    omegas = np.linspace(0.5, 8.0, 600)
    mags = [np.linalg.norm(c_z @ np.linalg.solve(1j * w * np.eye(3) - a_cl, b)) for w in omegas]
    peak, w_peak = max(mags), omegas[int(np.argmax(mags))]
    dist = AccelerationChannel(cl.plant, coord, 0.02, w_peak)
    cl.disturbance = dist
    cl.reset()
    n_steps = 150
    z2 = wa2 = 0.0
    integral = np.zeros(NQ)
    dt = cl.inner_dt
    for _ in range(n_steps):
        res = cl.step(np.zeros(NQ), log=True)
        lg = res.log
        for k in range(cl.n_inner):
            e = lg["q"][k] - lg["q_d"][k]
            ed = lg["v"][k] - lg["qdot_d"][k]
            x = np.stack([ed, e, integral])  # (3, 12)
            u = -(ctrl.gains * x.T).sum(1)
            z2 += dt * (np.sum(ctrl.q_weights.T * x**2) + np.sum(ctrl.r_weight * u**2))
            wa2 += dt * np.sum(dist.accel(lg["t"][k]) ** 2)
            integral = integral + e * dt
    gain = math.sqrt(z2 / wa2)
    assert gain <= ctrl.gamma
    assert 0.8 * peak <= gain <= 1.02 * peak, (gain, peak)


# --------------------------------------------------------------------------- adaptation under saturation
def _saturating_steps(seconds: float = 60.0, hold: int = 50, seed: int = 0) -> np.ndarray:
    """Velocity steps at the base limits (new ones every ``hold`` agent steps) with half-limit joint
    commands: the 10 N thrusters cannot follow, so the base channels saturate for seconds at a time."""
    vmax = RobotParams().velocity_limits
    n = int(round(seconds / 0.1))
    rng = np.random.default_rng(seed)
    cmd = np.zeros((n, NQ))
    for k0 in range(0, n, hold):
        cmd[k0 : k0 + hold, :6] = rng.choice([-1.0, 0.0, 1.0], size=6) * vmax[:6]
        cmd[k0 : k0 + hold, 6:] = rng.uniform(-0.5, 0.5, size=6) * vmax[6:]
    return cmd


def _run_estimate(cmds, law="modified_error", mismatch=None, fast=None):
    cl = ClosedLoop(mismatch=mismatch, controller_kwargs=dict(adaptation_law=law), fast=fast)
    m_hat, m_true, saturated = [], [], 0
    for c in cmds:
        res = cl.step(c)
        m_hat.append(cl.controller.base_mass_estimate)
        m_true.append(cl.plant.base_mass)
        saturated += bool(res.saturated)
    return np.array(m_hat), np.array(m_true), saturated, cl


@pytest.mark.parametrize("hold", [50, 1])
def test_mass_estimate_does_not_drift_under_saturation(hold):
    """Exact model, 60 s of commands the thrusters cannot follow (steps held 5 s, or a new random command
    every agent step as an RL policy sends): the estimate stays within 2 % of the true, burning, mass.
    The plain gradient law falls to its bound 0.5 m_0 on the 5 s steps (on the other it is frozen
    throughout: every step saturates)."""
    cmds = _saturating_steps(hold=hold)
    if hold == 1:
        vmax = RobotParams().velocity_limits
        cmds = np.random.default_rng(1).uniform(-1, 1, cmds.shape) * vmax
    m_hat, m_true, saturated, _ = _run_estimate(cmds)
    assert saturated >= 0.5 * len(cmds)
    assert np.abs(m_hat / m_true - 1.0).max() <= 0.02
    if hold == 50:
        plain, m_true_p, _, _ = _run_estimate(cmds, law="gradient")
        assert np.abs(plain / m_true_p - 1.0).max() >= 0.1


def test_mass_estimate_learns_a_heavier_base_under_saturation():
    """Base 10 % heavier (220 kg), saturating steps: the estimate moves toward the truth and ends at least
    halfway there; on the smooth sinusoids (never saturated) it reaches >= 206 kg within 60 s."""
    from cfsr_gym.disturbance import ModelMismatch
    from cfsr_gym.simulation import simulate

    mm = ModelMismatch(base_mass=0.1)
    m_hat, m_true, saturated, _ = _run_estimate(_saturating_steps(), mismatch=mm)
    assert saturated > 100
    assert abs(m_hat[-1] - m_true[-1]) <= 0.5 * abs(200.0 - m_true[-1])
    cl = ClosedLoop(mismatch=mm)
    t = np.arange(600) * 0.1
    cmd = np.zeros((600, 12))
    cmd[:, 0] = 0.02 * np.sin(2 * np.pi * t / 10)
    cmd[:, 1] = 0.015 * (1 - np.cos(2 * np.pi * t / 10))
    cmd[:, 3] = 0.02 * np.sin(2 * np.pi * t / 10)
    for j in range(6):
        cmd[:, 6 + j] = 0.1 * np.sin(2 * np.pi * t / 10 + j) * np.sin(np.pi * t / 20)
    out = simulate(cl, cmd)
    assert not out["saturated"].any()
    assert out["base_mass_estimate"][-1] >= 206.0


def test_deficit_filter_matches_the_saturated_error():
    """With an exact model and adaptation off, the deficit's sliding variable is the error: what is left,
    s~, is below 1 % of the largest |s| on the base (the discretisation of the plant within a step)."""
    cl = ClosedLoop(controller_kwargs=dict(adaptation_gain=0.0))
    worst_s, worst_tilde = 0.0, 0.0
    for c in _saturating_steps(20.0):
        cl.step(c)
        worst_s = max(worst_s, np.abs(cl.controller.s[:6]).max())
        worst_tilde = max(worst_tilde, np.abs(cl.controller.s_tilde[:6]).max())
    assert worst_s > 0.1  # the base really fell behind its reference
    assert worst_tilde <= 0.01 * worst_s


def test_compiled_adaptation_equals_python():
    from cfsr_gym.disturbance import ModelMismatch
    from cfsr_gym.simulation import fast_path_available

    if not fast_path_available():
        pytest.skip("compiled loop not built")
    cmds = _saturating_steps(10.0, hold=20)
    mm = ModelMismatch(base_mass=0.1)
    a, _, _, ca = _run_estimate(cmds, mismatch=mm, fast=True)
    b, _, _, cb = _run_estimate(cmds, mismatch=mm, fast=False)
    np.testing.assert_allclose(a, b, rtol=0, atol=1e-8)
    np.testing.assert_allclose(ca.controller.deficit, cb.controller.deficit, rtol=0, atol=1e-10)
    np.testing.assert_allclose(ca.q, cb.q, rtol=0, atol=1e-9)


def test_unknown_adaptation_law_raises(model):
    with pytest.raises(ValueError, match="adaptation_law must be one of"):
        HInfController(model, adaptation_law="sigma")


# --------------------------------------------------------------------------- robustness presets
def test_robustness_presets_build_the_named_plants():
    import gymnasium as gym

    import cfsr_gym  # noqa: F401
    from cfsr_gym.disturbance import ROBUSTNESS_PRESETS, robustness_preset

    nominal = gym.make("CFSR/Reach-v0").unwrapped.sim.plant
    links0 = np.array([nominal.model.inertias[j].mass for j in range(2, nominal.model.njoints)])
    heavy = gym.make("CFSR/Reach-v0", robustness="mismatch").unwrapped.sim
    assert heavy.plant.base_mass == pytest.approx(220.0)
    links = np.array([heavy.plant.model.inertias[j].mass for j in range(2, heavy.plant.model.njoints)])
    np.testing.assert_allclose(links[links0 > 0], 1.2 * links0[links0 > 0], rtol=1e-12)
    assert heavy.controller.model.base_mass == pytest.approx(200.0)  # the controller's model is nominal
    pay = gym.make("CFSR/Reach-v0", robustness="payload").unwrapped.sim.plant
    assert pay.total_mass == pytest.approx(nominal.total_mass + 2.0)
    # presets add to the user's own mismatch and disturbance
    both = gym.make("CFSR/Reach-v0", robustness="mismatch", mismatch={"base_mass": 0.05}).unwrapped.sim
    assert both.plant.base_mass == pytest.approx(230.0)
    dist = gym.make("CFSR/Reach-v0", robustness="disturbed").unwrapped.sim.disturbance
    q = np.zeros(12)
    spec = robustness_preset("disturbed", 12)[0]
    want = np.array(spec[0]["value"]) + np.array(spec[1]["amplitude"]) * np.sin(2 * np.pi * 0.3 * 1.0)
    assert np.abs(dist(1.0, q) - want).max() < 1e-12 and np.abs(want).max() > 0.1
    assert robustness_preset("disturbed", 9)[0][0]["value"][6:] == [0.05, 0.0, 0.0]
    assert robustness_preset("nominal") == (None, None)
    with pytest.raises(ValueError, match=r"robustness must be one of \['nominal', 'disturbed'"):
        gym.make("CFSR/Reach-v0", robustness="windy")
    assert ROBUSTNESS_PRESETS == ("nominal", "disturbed", "mismatch", "payload")
