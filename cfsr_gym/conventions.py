"""Conventions used everywhere in cfsr-gym (stated once; every other module refers here).

Units
    SI throughout: metres, kilograms, seconds, newtons, newton-metres, radians. Degrees appear only in
    user-facing documentation and are converted at the boundary.

Frames
    * **World / inertial frame W**: right-handed, fixed. The client (target) spacecraft's centre sits at
      ``[0.2, 0, 0.5]`` m and its +X face carries the grasp point ``r_ef = [0.5, 0, 0.5]`` m. The chaser
      (our robot) starts at ``r_T = [1.4, 0, 0.5]`` m, so the approach direction is ``e_p = -X``.
    * **Base frame B**: origin at the base cube's centre (= its centre of mass), axes aligned with the cube
      faces. At ``phi = 0`` it is aligned with W.
    * **Link frames**: each link frame sits on its joint axis; at ``theta = 0`` every link frame is
      parallel to B. Joint axes of the paper robot (design §2.2): J1 about -X, J2 Y, J3 Y, J4 -X, J5 Y, J6 -X.
    * Jacobians are expressed ``LOCAL_WORLD_ALIGNED``: rows ``[v (3), omega (3)]`` of the point/frame
      origin, both in W.

Generalized coordinates
    ``q = [r_T (3), phi (3), theta (n)]`` in R^(6 + n), n >= 1 the arm's revolute joints (the robot
    model's ``n_joints``; the paper robot, the shipped URDF, has n = 6, so q in R^12):

    * ``r_T``: base position in W.
    * ``phi = [phi_z, phi_y, phi_x]``: base attitude as *intrinsic Z-Y-X* Euler angles, stored in that
      order, i.e. ``R_WB = Rz(phi_z) @ Ry(phi_y) @ Rx(phi_x)`` (Pinocchio's ``SphericalZYX`` joint).
    * ``theta``: the n arm joint angles, in the URDF's chain order.

    Velocities are the plain time derivatives ``qdot = [r_T_dot, phi_dot, theta_dot]`` (this is the
    paper's optimisation variable and the env's action); in Pinocchio the root joint is the composite
    ``Translation + SphericalZYX``, so ``nq = nv = 6 + n`` and ``pin.integrate(q, v*dt) == q + v*dt``.
    The base angular velocity in W is ``omega = E(phi) @ phi_dot`` (see :func:`euler_zyx_rate_matrix`).
    This module is the one place of that attitude math: ``R(phi)`` (:func:`rot_zyx`), ``E``, ``E_dot``,
    ``E^T x`` and ``E^-T x``, batched over leading axes, with ``trig_*`` float versions for the
    controller's per-step path (the compiled loop, cfsr_gym/_ext/fastloop.cpp, has its own C++ copy).

Dynamics
    ``D(q) qddot + C(q, qdot) qdot = tau + tau_dist`` with zero gravity, ``tau = [F_sc (3), tau_phi (3),
    tau_m (n)]``. ``F_sc`` is the base force in W; ``tau_phi`` is the *generalized* torque conjugate to the
    Euler rates; the physical base torque (in W) ``n_sc`` relates by ``tau_phi = E(phi)^T n_sc``.

Time
    Agent step 0.1 s (10 Hz); controller and dynamics run at the inner rate (default 100 Hz, step 0.01 s).
"""

from __future__ import annotations

import math

import numpy as np

#: Coordinates of the floating base (r_T, phi); the arm's n joints follow them.
N_BASE = 6
#: Number of generalized coordinates (and velocities) of the *paper robot* (n = 6 joints). Code that
#: handles any arm reads ``RobotModel.nq`` instead.
NQ = 12
#: Slices into q / qdot (``ARM``: every arm joint, whatever n).
BASE_POS = slice(0, 3)
BASE_ATT = slice(3, 6)
BASE = slice(0, 6)
ARM = slice(6, None)

#: Standard gravity used for the specific impulse (m/s^2).
G0 = 9.80665


# ------------------------------------------------------------------------------------------ rotations
# The one place of the attitude math (R, E, E^T, E^-T, E_dot). Every formula is written once, in a kernel
# on the four numbers E depends on, ``trig = (sin phi_z, cos phi_z, sin phi_y, cos phi_y)``, that works
# on Python floats (the controller's per-step path: :func:`zyx_trig` and the ``trig_*`` functions, no
# numpy overhead) and on arrays (the batched functions below, over leading axes). The compiled inner loop
# (cfsr_gym/_ext/fastloop.cpp) has its own C++ transcription. E(phi) is singular at cos(phi_y) = 0
# (pitch +-90 deg): E^-T then divides by zero (ZeroDivisionError on the scalar path, inf/nan in arrays);
# the env ends an episode beyond 80 deg of pitch long before.


def zyx_trig(phi_z: float, phi_y: float) -> tuple[float, float, float, float]:
    """``(sin phi_z, cos phi_z, sin phi_y, cos phi_y)`` of one attitude (``phi_x`` does not enter E)."""
    return math.sin(phi_z), math.cos(phi_z), math.sin(phi_y), math.cos(phi_y)


def _trig(phi) -> tuple[np.ndarray, ...]:
    """:func:`zyx_trig` over leading axes of ``phi`` (..., 3)."""
    phi = np.asarray(phi, dtype=float)
    return np.sin(phi[..., 0]), np.cos(phi[..., 0]), np.sin(phi[..., 1]), np.cos(phi[..., 1])


def _shape(x) -> tuple[int, ...]:
    return () if isinstance(x, float) else np.shape(x)  # np.shape of a float costs a microsecond


def _matrix(rows, shape: tuple[int, ...]) -> np.ndarray:
    """A (shape + (3, 3)) array from 3x3 entries that are floats (shape ``()``) or arrays of ``shape``."""
    if not shape:
        return np.array(rows)  # the scalar path: one literal, no per-entry assignment
    out = np.empty(shape + (3, 3))
    for i, row in enumerate(rows):
        for j, x in enumerate(row):
            out[..., i, j] = x
    return out


def trig_rate_matrix(trig) -> np.ndarray:
    """``E(phi)`` (..., 3, 3) from :func:`zyx_trig` values (floats or arrays)."""
    sz, cz, sy, cy = trig
    return _matrix(((0.0, -sz, cz * cy), (0.0, cz, sz * cy), (1.0, 0.0, -sy)), _shape(sz))


def trig_rate_matrix_dot(trig, w_z, w_y) -> np.ndarray:
    """``E_dot`` (..., 3, 3), the time derivative of E along the Euler rates ``(w_z, w_y, .)``."""
    sz, cz, sy, cy = trig
    return _matrix(
        (
            (0.0, -cz * w_z, -sz * w_z * cy - cz * sy * w_y),
            (0.0, -sz * w_z, cz * w_z * cy - sz * sy * w_y),
            (0.0, 0.0, -cy * w_y),
        ),
        _shape(sz * w_z),
    )


def trig_e_mul(trig, x_z, x_y, x_x):
    """``E(phi) x`` for Euler rates ``x = (x_z, x_y, x_x)``: the angular velocity ``(w_x, w_y, w_z)`` in W."""
    sz, cz, sy, cy = trig
    return -sz * x_y + cz * cy * x_x, cz * x_y + sz * cy * x_x, x_z - sy * x_x


def trig_edot_mul(trig, w_z, w_y, x_y, x_x):
    """``E_dot(w) x``: E's time derivative along the rates ``w`` times the rates ``x`` (only the z and y
    entries of ``w`` and the y and x entries of ``x`` enter)."""
    sz, cz, sy, cy = trig
    return (
        -cz * w_z * x_y + (-sz * w_z * cy - cz * sy * w_y) * x_x,
        -sz * w_z * x_y + (cz * w_z * cy - sz * sy * w_y) * x_x,
        -cy * w_y * x_x,
    )


def trig_et_mul(trig, n_x, n_y, n_z):
    """``E(phi)^T n``: a torque ``n`` in W as the generalized torque ``(tau_z, tau_y, tau_x)``."""
    sz, cz, sy, cy = trig
    return n_z, -sz * n_x + cz * n_y, cz * cy * n_x + sz * cy * n_y - sy * n_z


def trig_einvt_mul(trig, t_z, t_y, t_x):
    """``E(phi)^-T tau_phi`` (closed form): the torque ``(n_x, n_y, n_z)`` in W of a generalized torque."""
    sz, cz, sy, cy = trig
    return (sy * cz * t_z + cz * t_x) / cy - sz * t_y, (sy * sz * t_z + sz * t_x) / cy + cz * t_y, t_z


def rot_zyx(phi: np.ndarray) -> np.ndarray:
    """Rotation ``R_WB = Rz(phi[..., 0]) Ry(phi[..., 1]) Rx(phi[..., 2])``; batched over leading axes."""
    phi = np.asarray(phi, dtype=float)
    sz, cz, sy, cy = _trig(phi)
    cx, sx = np.cos(phi[..., 2]), np.sin(phi[..., 2])
    r = np.empty(phi.shape[:-1] + (3, 3))
    r[..., 0, 0] = cz * cy
    r[..., 0, 1] = cz * sy * sx - sz * cx
    r[..., 0, 2] = cz * sy * cx + sz * sx
    r[..., 1, 0] = sz * cy
    r[..., 1, 1] = sz * sy * sx + cz * cx
    r[..., 1, 2] = sz * sy * cx - cz * sx
    r[..., 2, 0] = -sy
    r[..., 2, 1] = cy * sx
    r[..., 2, 2] = cy * cx
    return r


def euler_zyx_rate_matrix(phi: np.ndarray) -> np.ndarray:
    """``E(phi)`` with ``omega_W = E(phi) @ phi_dot`` for intrinsic Z-Y-X angles; batched.

    Columns are ``e_z``, ``Rz e_y`` and ``Rz Ry e_x`` expressed in W.
    """
    return trig_rate_matrix(_trig(phi))


def euler_zyx_rate_matrix_dot(phi: np.ndarray, phi_dot: np.ndarray) -> np.ndarray:
    """``E_dot = dE(phi(t))/dt`` at rates ``phi_dot`` (..., 3); batched."""
    phi_dot = np.asarray(phi_dot, dtype=float)
    return trig_rate_matrix_dot(_trig(phi), phi_dot[..., 0], phi_dot[..., 1])


def euler_zyx_transpose_mul(phi: np.ndarray, n: np.ndarray) -> np.ndarray:
    """``E(phi)^T n`` (..., 3): a torque in W as the generalized torque conjugate to the Euler rates."""
    n = np.asarray(n, dtype=float)
    return np.stack(trig_et_mul(_trig(phi), n[..., 0], n[..., 1], n[..., 2]), axis=-1)


def euler_zyx_inv_transpose_mul(phi: np.ndarray, tau_phi: np.ndarray) -> np.ndarray:
    """``E(phi)^-T tau_phi`` (..., 3): the torque in W of a generalized Euler-rate torque (closed form;
    singular at cos(phi_y) = 0)."""
    t = np.asarray(tau_phi, dtype=float)
    return np.stack(trig_einvt_mul(_trig(phi), t[..., 0], t[..., 1], t[..., 2]), axis=-1)
