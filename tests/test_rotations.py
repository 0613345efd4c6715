"""The attitude math of cfsr_gym.conventions (R, E, E_dot, E^T x, E^-T x) against independent computations:
Pinocchio's roll-pitch-yaw functions (angle order reversed: our phi = [z, y, x], Pinocchio's rpy = [x, y, z])
and finite differences of R(phi(t)); the scalar (controller) path against the batched one."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from cfsr_gym import conventions as cv

RNG = np.random.default_rng(7)
# attitudes up to +-1.4 rad of pitch (the env stops at 80 deg), rates and torques
PHI = RNG.uniform([-np.pi, -1.4, -np.pi], [np.pi, 1.4, np.pi], (50, 3))
RATES = RNG.normal(size=(50, 3))
VEC = RNG.normal(size=(50, 3))


def test_rotation_and_rate_matrix_match_pinocchio_rpy():
    for phi in PHI:
        rpy = phi[::-1]
        np.testing.assert_allclose(cv.rot_zyx(phi), pin.rpy.rpyToMatrix(rpy), atol=1e-14)
        # Pinocchio's columns are the rates (r, p, y) = (x, y, z): ours reversed
        jac = pin.rpy.computeRpyJacobian(rpy, pin.WORLD)
        np.testing.assert_allclose(cv.euler_zyx_rate_matrix(phi), jac[:, ::-1], atol=1e-14)
    np.testing.assert_allclose(cv.rot_zyx(PHI), [pin.rpy.rpyToMatrix(p[::-1]) for p in PHI], atol=1e-14)


def test_rate_matrix_derivative_matches_pinocchio_and_finite_differences():
    h = 1e-6
    for phi, w in zip(PHI, RATES, strict=True):
        got = cv.euler_zyx_rate_matrix_dot(phi, w)
        want = pin.rpy.computeRpyJacobianTimeDerivative(phi[::-1], w[::-1], pin.WORLD)[:, ::-1]
        np.testing.assert_allclose(got, want, atol=1e-13)
        fd = (cv.euler_zyx_rate_matrix(phi + h * w) - cv.euler_zyx_rate_matrix(phi - h * w)) / (2 * h)
        np.testing.assert_allclose(got, fd, atol=1e-8)


def test_angular_velocity_from_finite_differences_of_the_rotation():
    """omega = E(phi) phi_dot is the angular velocity of R(phi(t)) in W: [omega]x = R_dot R^T."""
    h = 1e-6
    for phi, w in zip(PHI, RATES, strict=True):
        r_dot = (cv.rot_zyx(phi + h * w) - cv.rot_zyx(phi - h * w)) / (2 * h)
        skew = r_dot @ cv.rot_zyx(phi).T
        omega = np.array([skew[2, 1], skew[0, 2], skew[1, 0]])
        np.testing.assert_allclose(cv.euler_zyx_rate_matrix(phi) @ w, omega, atol=1e-8)


def test_transpose_products_batched():
    e = cv.euler_zyx_rate_matrix(PHI)
    np.testing.assert_allclose(
        cv.euler_zyx_transpose_mul(PHI, VEC), np.einsum("nji,nj->ni", e, VEC), atol=1e-14
    )
    want = np.linalg.solve(np.swapaxes(e, 1, 2), VEC[..., None])[..., 0]
    np.testing.assert_allclose(cv.euler_zyx_inv_transpose_mul(PHI, VEC), want, rtol=1e-12, atol=1e-12)
    # inverse of each other; (2, 25, 3) leading axes work too
    back = cv.euler_zyx_transpose_mul(
        PHI.reshape(2, 25, 3), cv.euler_zyx_inv_transpose_mul(PHI, VEC).reshape(2, 25, 3)
    )
    np.testing.assert_allclose(back.reshape(50, 3), VEC, atol=1e-12)


def test_scalar_path_equals_batched_path():
    """The controller's float kernels are the batched functions' formulas (same trig, same numbers)."""
    for phi, w, x in zip(PHI, RATES, VEC, strict=True):
        trig = cv.zyx_trig(phi[0], phi[1])
        e = cv.euler_zyx_rate_matrix(phi)
        np.testing.assert_allclose(cv.trig_rate_matrix(trig), e, rtol=0, atol=1e-15)
        np.testing.assert_allclose(cv.trig_e_mul(trig, *x), e @ x, atol=1e-14)
        np.testing.assert_allclose(cv.trig_et_mul(trig, *x), e.T @ x, atol=1e-14)
        np.testing.assert_allclose(
            cv.trig_einvt_mul(trig, *x), np.linalg.solve(e.T, x), rtol=1e-12, atol=1e-12
        )
        edot = cv.euler_zyx_rate_matrix_dot(phi, w)
        np.testing.assert_allclose(cv.trig_rate_matrix_dot(trig, w[0], w[1]), edot, atol=1e-15)
        np.testing.assert_allclose(cv.trig_edot_mul(trig, w[0], w[1], x[1], x[2]), edot @ x, atol=1e-14)


def test_inverse_transpose_is_singular_at_90_degrees_pitch():
    with pytest.raises(ZeroDivisionError):
        cv.trig_einvt_mul((0.0, 1.0, 1.0, 0.0), 1.0, 1.0, 1.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        n = cv.euler_zyx_inv_transpose_mul(np.array([0.0, np.pi / 2, 0.0]), np.ones(3))
    assert np.abs(n).max() > 1e12 or not np.all(np.isfinite(n))
