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
      parallel to B. Joint axes of the paper robot (SPEC §2.2): J1 about -X, J2 Y, J3 Y, J4 -X, J5 Y, J6 -X.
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

Dynamics
    ``D(q) qddot + C(q, qdot) qdot = tau + tau_dist`` with zero gravity, ``tau = [F_sc (3), tau_phi (3),
    tau_m (n)]``. ``F_sc`` is the base force in W; ``tau_phi`` is the *generalized* torque conjugate to the
    Euler rates; the physical base torque (in W) ``n_sc`` relates by ``tau_phi = E(phi)^T n_sc``.

Time
    Agent step 0.1 s (10 Hz); controller and dynamics run at the inner rate (default 100 Hz, step 0.01 s).
"""

from __future__ import annotations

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


def rot_zyx(phi: np.ndarray) -> np.ndarray:
    """Rotation matrix ``Rz(phi[..., 0]) Ry(phi[..., 1]) Rx(phi[..., 2])``; batched over leading axes."""
    phi = np.asarray(phi, dtype=float)
    cz, sz = np.cos(phi[..., 0]), np.sin(phi[..., 0])
    cy, sy = np.cos(phi[..., 1]), np.sin(phi[..., 1])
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
    phi = np.asarray(phi, dtype=float)
    cz, sz = np.cos(phi[..., 0]), np.sin(phi[..., 0])
    cy, sy = np.cos(phi[..., 1]), np.sin(phi[..., 1])
    e = np.zeros(phi.shape[:-1] + (3, 3))
    e[..., 2, 0] = 1.0
    e[..., 0, 1] = -sz
    e[..., 1, 1] = cz
    e[..., 0, 2] = cz * cy
    e[..., 1, 2] = sz * cy
    e[..., 2, 2] = -sy
    return e
