"""Physics invariants and cross-checks of the Pinocchio model (design §4)."""

from __future__ import annotations

import numpy as np
import pytest

from cfsr_gym.conventions import euler_zyx_rate_matrix, rot_zyx
from cfsr_gym.dynamics import RobotModel
from cfsr_gym.kinematics import BatchKinematics
from cfsr_gym.params import RobotParams, ScenarioParams

Q0 = ScenarioParams().q0


@pytest.fixture(scope="module")
def robot() -> RobotModel:
    return RobotModel()


def random_q(rng: np.random.Generator, n: int | None = None) -> np.ndarray:
    shape = (n,) if n else ()
    return np.concatenate(
        [
            rng.uniform(-1, 1, shape + (3,)) + Q0[:3],
            rng.uniform(-0.5, 0.5, shape + (3,)),
            rng.uniform(-2.5, 2.5, shape + (6,)),
        ],
        axis=-1,
    )


def test_fk_zero_pose_and_mass(robot: RobotModel) -> None:
    np.testing.assert_allclose(robot.ee_position(Q0), [0.658, 0.0, 0.75], atol=1e-12)
    assert robot.total_mass == pytest.approx(219.0)
    assert np.linalg.norm(robot.ee_position(Q0) - np.array(ScenarioParams().grasp_point)) == pytest.approx(
        np.hypot(0.158, 0.25)
    )


def test_fuel_changes_base_mass_and_inertia() -> None:
    r = RobotModel()
    r.set_fuel(30.0)
    assert r.base_mass == pytest.approx(150.0)
    assert r.total_mass == pytest.approx(169.0)
    # Uniform cube of side 0.5 m: I = m a^2 / 6 = 150 * 0.25 / 6 = 6.25 kg m^2.
    np.testing.assert_allclose(r.model.inertias[1].inertia, 6.25 * np.eye(3), atol=1e-12)
    r.set_fuel(0.0)
    assert r.base_mass == pytest.approx(120.0)
    with pytest.raises(ValueError, match="fuel must lie"):
        r.set_fuel(81.0)
    with pytest.raises(ValueError, match="fuel must lie"):
        r.set_fuel(float("nan"))


def test_root_joint_is_paper_coordinates(robot: RobotModel) -> None:
    """Translation + SphericalZYX: R_WB = Rz Ry Rx of q[3:6]; Euler rates are plain derivatives."""
    rng = np.random.default_rng(3)
    q = random_q(rng)
    robot.forward(q)
    np.testing.assert_allclose(robot.data.oMi[1].rotation, rot_zyx(q[3:6]), atol=1e-12)
    np.testing.assert_allclose(robot.data.oMi[1].translation, q[:3], atol=1e-12)
    # Base angular velocity in W from the EE Jacobian's base columns equals E(phi) phi_dot.
    jac = robot.ee_jacobian(q)
    np.testing.assert_allclose(jac[3:, 3:6], euler_zyx_rate_matrix(q[3:6]), atol=1e-12)


def test_jacobians_match_finite_differences(robot: RobotModel) -> None:
    rng = np.random.default_rng(0)
    h = 1e-6
    for _ in range(5):
        q = random_q(rng)
        v = rng.normal(size=12)
        fd = (robot.ee_position(q + h * v) - robot.ee_position(q - h * v)) / (2 * h)
        np.testing.assert_allclose(robot.ee_jacobian(q)[:3] @ v, fd, atol=1e-7)
        jc = robot.com_jacobians(q)
        fdc = (robot.link_coms(q + h * v) - robot.link_coms(q - h * v)) / (2 * h)
        np.testing.assert_allclose(np.einsum("bij,j->bi", jc, v), fdc, atol=1e-7)


def test_mass_matrix_spd_and_aba_inverts_rnea(robot: RobotModel) -> None:
    rng = np.random.default_rng(1)
    for _ in range(5):
        q, v, a = random_q(rng), rng.normal(size=12), rng.normal(size=12)
        d = robot.mass_matrix(q)
        np.testing.assert_allclose(d, d.T, atol=1e-12)
        assert np.linalg.eigvalsh(d).min() > 0
        tau = robot.inverse_dynamics(q, v, a)
        np.testing.assert_allclose(robot.forward_dynamics(q, v, tau), a, atol=1e-9)
        np.testing.assert_allclose(tau, d @ a + robot.nonlinear_effects(q, v), atol=1e-9)


def test_ddot_minus_2c_is_skew(robot: RobotModel) -> None:
    rng = np.random.default_rng(2)
    q, v = random_q(rng), rng.normal(size=12)
    h = 1e-5
    d_dot = (robot.mass_matrix(q + h * v) - robot.mass_matrix(q - h * v)) / (2 * h)
    c = robot.coriolis_matrix(q, v)
    n = d_dot - 2 * c
    np.testing.assert_allclose(n, -n.T, atol=1e-6)
    np.testing.assert_allclose(c @ v, robot.nonlinear_effects(q, v), atol=1e-6)
    np.testing.assert_allclose(robot.coriolis_product(q, v, v), robot.nonlinear_effects(q, v), atol=1e-9)


def _simulate(robot: RobotModel, q, v, tau_fn, t_end, dt=0.005):
    steps = int(round(t_end / dt))
    for k in range(steps):
        q, v = robot.rk4_step(q, v, tau_fn(k * dt), dt)
    return q, v


def test_free_floating_momentum_conserved_with_joint_torques() -> None:
    robot = RobotModel()
    rng = np.random.default_rng(4)
    # Torques sized by each joint's own inertia (the wrist roll carries only ~1e-3 kg m^2): 0.2-0.5 rad/s^2.
    d_arm = np.diag(robot.mass_matrix(Q0))[6:]
    amp, freq, phase = d_arm * rng.uniform(0.2, 0.5, 6), rng.uniform(0.1, 0.3, 6), rng.uniform(0, 6, 6)

    def tau(t):
        out = np.zeros(12)
        out[6:] = amp * np.sin(2 * np.pi * freq * t + phase)
        return out

    q, v = Q0.copy(), np.zeros(12)
    v[6:] = rng.uniform(-0.1, 0.1, 6)
    v[:6] = rng.uniform(-0.01, 0.01, 6)
    p0, l0 = robot.momentum(q, v)
    q1, v1 = _simulate(robot, q, v, tau, 10.0)
    p1, l1 = robot.momentum(q1, v1)
    scale_p = max(np.linalg.norm(p0), 1.0)
    scale_l = max(np.linalg.norm(l0), 1.0)
    assert np.linalg.norm(p1 - p0) / scale_p < 1e-6
    assert np.linalg.norm(l1 - l0) / scale_l < 1e-6
    assert np.abs(q1[6:] - q[6:]).max() > 0.1  # the arm really moved


def test_energy_conserved_without_actuation() -> None:
    robot = RobotModel()
    rng = np.random.default_rng(5)
    q, v = Q0.copy(), rng.uniform(-0.1, 0.1, 12)
    e0 = robot.kinetic_energy(q, v)
    q1, v1 = _simulate(robot, q, v, lambda t: np.zeros(12), 10.0)
    assert abs(robot.kinetic_energy(q1, v1) - e0) / e0 < 1e-7


def test_momentum_change_equals_base_impulse() -> None:
    robot = RobotModel()
    force = np.array([2.0, -1.0, 0.5])
    q, v = Q0.copy(), np.zeros(12)

    def tau(t):
        out = np.zeros(12)
        out[:3] = force
        out[6:] = 0.02 * np.sin(t)
        return out

    q1, v1 = _simulate(robot, q, v, tau, 4.0)
    p1, _ = robot.momentum(q1, v1)
    np.testing.assert_allclose(p1, force * 4.0, rtol=1e-6)


def test_coupling_velocity_zeroes_total_momentum(robot: RobotModel) -> None:
    """X_dot_coup = -D_sc^-1 D_scm theta_dot leaves zero linear and angular momentum (free base at rest)."""
    rng = np.random.default_rng(6)
    q = random_q(rng)
    v = np.zeros(12)
    v[6:] = rng.normal(size=6) * 0.1
    v[:6] = robot.coupling_velocity(q, v[6:])
    p, ang = robot.momentum(q, v)
    np.testing.assert_allclose(p, 0.0, atol=1e-12)
    np.testing.assert_allclose(ang, 0.0, atol=1e-12)
    # Cross-check with the centroidal momentum map: A_b X_dot + A_m theta_dot = 0.
    a_g = robot.centroidal_map(q)
    np.testing.assert_allclose(a_g @ v, 0.0, atol=1e-12)


def test_coupling_wrench_is_base_reaction(robot: RobotModel) -> None:
    rng = np.random.default_rng(7)
    q, v, thdd = random_q(rng), rng.normal(size=12) * 0.1, rng.normal(size=6)
    v[:6] = 0.0
    f = robot.coupling_wrench(q, v, thdd)
    d = robot.mass_matrix(q)
    np.testing.assert_allclose(f, -(d[:6, 6:] @ thdd + robot.nonlinear_effects(q, v)[:6]), atol=1e-10)


def _fd_ee_jacobian(robot: RobotModel, q: np.ndarray, h: float = 1e-6) -> np.ndarray:
    """6×nq EE Jacobian ``[r_e_dot; omega_e]`` by central differences of the forward kinematics alone
    (nq = nv and qdot = dq/dt, conventions): omega from ``dR R^T``."""

    def pose(qq):
        robot.forward(qq)
        tf = robot.data.oMf[robot.ee_frame]
        return tf.translation.copy(), tf.rotation.copy()

    jac = np.zeros((6, robot.nq))
    for k in range(robot.nq):
        dq = np.zeros(robot.nq)
        dq[k] = h
        (p1, r1), (p0, r0) = pose(q + dq), pose(q - dq)
        s = (r1 - r0) / (2 * h) @ pose(q)[1].T
        jac[:3, k] = (p1 - p0) / (2 * h)
        jac[3:, k] = [s[2, 1], s[0, 2], s[1, 0]]
    return jac


def test_manipulability_from_forward_kinematics(robot: RobotModel) -> None:
    """Paper eq. (3) on a Jacobian differentiated from the FK, not on the model's analytic one."""
    rng = np.random.default_rng(11)
    for q in (Q0, random_q(rng), random_q(rng)):
        j_rot = _fd_ee_jacobian(robot, q)[:, 3:]
        expected = np.sqrt(np.linalg.det(j_rot @ j_rot.T))
        assert 0.0 < expected < 10.0
        assert robot.manipulability(q) == pytest.approx(expected, rel=1e-6)
        # M depends on the arm and the base attitude, not on where the base is nor on its yaw (R_z first).
        moved = q.copy()
        moved[:3] += [0.7, -1.3, 0.4]
        moved[3] += 0.9
        assert robot.manipulability(moved) == pytest.approx(robot.manipulability(q), rel=1e-9)


def test_manipulability_vanishes_at_the_wrist_singularity(robot: RobotModel) -> None:
    """theta2 = theta4 = pi/2 (theta5 = 0) puts the axes of joints 4 and 6 on one line through the EE:
    their Jacobian columns coincide, J_rot drops to rank 5 and M to 0; leaving the pose restores M."""
    q = Q0.copy()
    q[6:] = [0.0, np.pi / 2, 0.0, np.pi / 2, 0.0, 0.0]
    jac = _fd_ee_jacobian(robot, q)
    np.testing.assert_allclose(jac[:, 9], jac[:, 11], atol=1e-8)
    assert np.linalg.matrix_rank(jac[:, 3:], tol=1e-6) == 5
    assert robot.manipulability(q) < 1e-7
    for k, delta in ((7, 0.1), (9, 0.1), (10, 0.3)):  # theta2, theta4 off pi/2, theta5 off 0
        off = q.copy()
        off[k] += delta
        assert robot.manipulability(off) > 1e-3


def test_batched_kinematics_equal_single(robot: RobotModel) -> None:
    rng = np.random.default_rng(8)
    qs = random_q(rng, 40)
    bk = BatchKinematics(robot)
    fk = bk.forward(qs)
    jac = bk.ee_jacobian(qs, fk)
    man = bk.manipulability(qs, fk)
    for i, q in enumerate(qs):
        np.testing.assert_allclose(fk.ee_pos[i], robot.ee_position(q), atol=1e-12)
        np.testing.assert_allclose(jac[i], robot.ee_jacobian(q), atol=1e-12)
        np.testing.assert_allclose(fk.com_pos[i], robot.link_coms(q), atol=1e-12)
        assert man[i] == pytest.approx(robot.manipulability(q), abs=1e-12)
        for name, t in robot.body_placements(q).items():
            np.testing.assert_allclose(fk.body_placements[name][i], t, atol=1e-12)
    with pytest.raises(ValueError, match="shape"):
        bk.forward(np.zeros((3, 11)))


def test_model_copies_are_independent() -> None:
    import copy
    import pickle

    r = RobotModel()
    r2 = pickle.loads(pickle.dumps(r))
    r3 = copy.deepcopy(r)
    r3.set_fuel(10.0)
    assert r.base_mass == pytest.approx(200.0) and r2.base_mass == pytest.approx(200.0)
    assert r3.base_mass == pytest.approx(130.0)
    np.testing.assert_allclose(r2.ee_position(Q0), r.ee_position(Q0))
    # Edited inertias (model mismatch, payload) survive pickling.
    import pinocchio as pin

    r3.model.inertias[7] = pin.Inertia(3.0, np.array([-0.05, 0, 0]), np.eye(3) * 1e-3)
    r4 = pickle.loads(pickle.dumps(r3))
    assert r4.total_mass == pytest.approx(r3.total_mass) == pytest.approx(130.0 + 19.0 + 2.0)
    np.testing.assert_allclose(r4.mass_matrix(Q0), r3.mass_matrix(Q0), atol=1e-12)


def test_bad_urdf_is_clear_error(tmp_path) -> None:
    with pytest.raises(FileNotFoundError, match="nope.urdf"):
        RobotModel(urdf_path=tmp_path / "nope.urdf")
    bad = tmp_path / "bad.urdf"
    bad.write_text("<robot name='x'><link name='base'/></robot>")
    with pytest.raises(ValueError, match="bad.urdf"):
        RobotModel(urdf_path=bad)


def test_params_validation() -> None:
    with pytest.raises(ValueError, match="link_masses"):
        RobotParams(link_masses=(1.0, 2.0))
    with pytest.raises(ValueError, match="base_dry_mass"):
        RobotParams(base_dry_mass=-1.0)
    with pytest.raises(ValueError, match="d_critical < d_sphere"):
        ScenarioParams(d_critical=0.3)
