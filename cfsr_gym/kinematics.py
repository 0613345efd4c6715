"""Batched forward kinematics and Jacobians for many configurations at once (numpy, no Python per sample).

The planner evaluates ~10^4 candidate configurations per agent step; calling Pinocchio once per candidate
costs microseconds of Python overhead each, so this module re-implements the *kinematic* chain only, as
vectorised numpy over a leading batch axis. It reads every constant (joint placements, axes, frame and
geometry offsets, link CoMs) from a :class:`~cfsr_gym.dynamics.RobotModel`, and the tests check it against
Pinocchio configuration by configuration. Conventions: :mod:`cfsr_gym.conventions`.

The joint chain and the EE Jacobian also run compiled (``cfsr_gym._fastloop.BatchChain``, the same
arithmetic in C++, one configuration after another) when the extension is built; this numpy code stays the
reference (``CFSR_FAST=0`` selects it) and the compiled one is checked against it at construction and in
tests/test_fastpath.py.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from functools import cached_property

import numpy as np
import pinocchio as pin

from cfsr_gym.conventions import euler_zyx_rate_matrix, rot_zyx
from cfsr_gym.dynamics import RobotModel, manipulability_of, tool_axis
from cfsr_gym.util import row_norm


def _skew(axis: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(K, K²) of a unit ``axis`` (3,): Rodrigues' rotation by θ about it is I + sin θ K + (1 − cos θ) K²."""
    x, y, z = axis
    k = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
    return k, k @ k


def _axis_angle_batch(axis: np.ndarray, angle: np.ndarray, skew: tuple | None = None) -> np.ndarray:
    """Rodrigues rotation about a fixed unit ``axis`` (3,) by ``angle`` (N,), shape (N, 3, 3); ``skew`` its
    precomputed :func:`_skew`."""
    k, k2 = _skew(axis) if skew is None else skew
    s = np.sin(angle)[:, None, None]
    c = (1.0 - np.cos(angle))[:, None, None]
    return np.eye(3) + s * k + c * k2


def cross3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``np.cross`` over the last axis (length 3) with broadcasting: the same products and differences in
    the same order (so the same bits), without its axis bookkeeping."""
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    out[..., 0] = a1 * b2 - a2 * b1
    out[..., 1] = a2 * b0 - a0 * b2
    out[..., 2] = a0 * b1 - a1 * b0
    return out


class _LazyPlacements(Mapping):
    """Collision-body placements, name -> (N, 4, 4), each computed on first access (a planner reads one
    or two of them per batch; computing all made up a third of a forward pass)."""

    def __init__(self, geoms: dict, rots: list, poss: list, n: int) -> None:
        self._geoms, self._rots, self._poss, self._n, self._done = geoms, rots, poss, n, {}

    def __getitem__(self, name: str) -> np.ndarray:
        t = self._done.get(name)
        if t is None:
            j, r_loc, p_loc = self._geoms[name]
            t = np.zeros((self._n, 4, 4))
            t[:, :3, :3] = self._rots[j] @ r_loc
            t[:, :3, 3] = self._poss[j] + self._rots[j] @ p_loc
            t[:, 3, 3] = 1.0
            self._done[name] = t
        return t

    def __iter__(self):
        return iter(self._geoms)

    def __len__(self) -> int:
        return len(self._geoms)


class KinematicsBatch:
    """Result of :meth:`BatchKinematics.forward` for N configurations: the joint chain, and what is derived
    from it computed on first access (the same operations whenever they run, so the same bits).

    Attributes:
        q: the configurations, (N, nq) (nq = 6 + n; 12 for the paper robot).
        joint_rot: world rotation of each arm joint frame, (N, n, 3, 3).
        joint_pos: world origin of each arm joint, (N, n, 3).
        joint_axis: world unit axis of each arm joint, (N, n, 3).
        base_rot: base rotation R_WB, (N, 3, 3).
        ee_pos: end-effector point, (N, 3).
        com_pos: CoM of the base and of each link with mass, (N, n_massive, 3).
        body_placements: world placement of each collision body's geometry frame, name -> (N, 4, 4).
    """

    def __init__(
        self, kin: BatchKinematics, q: np.ndarray, rots: list, poss: list, ee_pos: np.ndarray | None = None
    ) -> None:
        self._kin, self.q, self._rots, self._poss = kin, q, rots, poss
        self.base_rot = rots[1]
        self.ee_pos = poss[kin.ee_joint] + rots[kin.ee_joint] @ kin.ee_offset if ee_pos is None else ee_pos
        self.body_placements: Mapping[str, np.ndarray] = _LazyPlacements(kin.geoms, rots, poss, q.shape[0])

    @cached_property
    def joint_rot(self) -> np.ndarray:
        return np.stack([self._rots[j] for j in range(2, self._kin.njoints)], axis=1)

    @cached_property
    def joint_pos(self) -> np.ndarray:
        return np.stack([self._poss[j] for j in range(2, self._kin.njoints)], axis=1)

    @cached_property
    def joint_axis(self) -> np.ndarray:
        kin = self._kin
        return np.stack([self._rots[j] @ kin.axes[j] for j in range(2, kin.njoints)], axis=1)

    @cached_property
    def com_pos(self) -> np.ndarray:
        kin, rots, poss = self._kin, self._rots, self._poss
        return np.stack([poss[j] + rots[j] @ c for j, c in zip(kin.massive, kin.com_local)], axis=1)


class BatchKinematics:
    """Vectorised FK / Jacobians of the robot described by ``robot`` (a :class:`RobotModel`)."""

    def __init__(self, robot: RobotModel) -> None:
        m = robot.model
        self.robot = robot
        self.nq = robot.nq
        self.n_joints = robot.n_joints
        self.njoints = m.njoints
        # q index of each arm joint (4 + j in a serial chain read in URDF order)
        self.idx_q = {j: int(m.joints[j].idx_q) for j in range(2, m.njoints)}
        self.parents = list(m.parents)
        self.placement_rot = [np.array(m.jointPlacements[j].rotation) for j in range(m.njoints)]
        self.placement_pos = [np.array(m.jointPlacements[j].translation) for j in range(m.njoints)]
        # Local axis of each revolute joint = angular part of its motion subspace, read off the local
        # joint Jacobian at the neutral configuration (works for RX/RY/RZ and RevoluteUnaligned alike).
        data = m.createData()
        q0 = pin.neutral(m)
        pin.computeJointJacobians(m, data, q0)
        self.axes: dict[int, np.ndarray] = {}
        for j in range(2, m.njoints):
            jac = pin.getJointJacobian(m, data, j, pin.LOCAL)
            self.axes[j] = jac[3:, m.joints[j].idx_v].copy()
        self._skews = {j: _skew(a) for j, a in self.axes.items()}
        ee = m.frames[robot.ee_frame]
        self.ee_joint = ee.parentJoint
        self.ee_offset = np.array(ee.placement.translation)
        self.massive = robot._massive_joints()
        self.com_local = [np.array(m.inertias[j].lever) for j in self.massive]
        self.geoms = {
            name: (
                robot.body_joint[name],
                np.array(robot.geom_model.geometryObjects[i].placement.rotation),
                np.array(robot.geom_model.geometryObjects[i].placement.translation),
            )
            for name, i in robot._geom_index.items()
        }
        self._fast = self._build_fast()

    def _build_fast(self):
        """The compiled chain (module docstring), or None: no extension, ``CFSR_FAST=0``, or a result that
        differs from this numpy code on random configurations by more than 1e-12."""
        from cfsr_gym.simulation import FAST_ENV, _fast_module

        mod = _fast_module()
        if mod is None or not hasattr(mod, "BatchChain") or os.environ.get(FAST_ENV, "1") == "0":
            return None
        nj = self.njoints
        zero = np.zeros(3)
        try:
            fast = mod.BatchChain(
                self.parents,
                self.placement_rot,
                self.placement_pos,
                [self.axes.get(j, zero) for j in range(nj)],
                [self.idx_q.get(j, -1) for j in range(nj)],
                self.ee_joint,
                self.ee_offset,
                self.nq,
            )
        except (ValueError, RuntimeError):
            return None
        q = np.random.default_rng(0).uniform(-1.0, 1.0, (8, self.nq))
        rots, poss = self._chain(q)
        r, p, ee = fast.forward(q)
        want_ee = poss[self.ee_joint] + rots[self.ee_joint] @ self.ee_offset
        checks = [(r[j], rots[j]) for j in range(nj)] + [(p[j], poss[j]) for j in range(nj)]
        checks += [
            (ee, want_ee),
            (fast.ee_jacobian(q), self._point_jacobian(KinematicsBatch(self, q, rots, poss))),
        ]
        if not all(np.allclose(a, b, rtol=1e-12, atol=1e-12) for a, b in checks):
            return None
        return fast

    @property
    def compiled(self) -> bool:
        """Whether the chain and the EE Jacobian run compiled (module docstring)."""
        return self._fast is not None

    def _check(self, q: np.ndarray) -> np.ndarray:
        q = np.asarray(q, dtype=float)
        if q.ndim == 1:
            q = q[None]
        if q.ndim != 2 or q.shape[1] != self.nq:
            raise ValueError(f"q must have shape (N, {self.nq}), got {q.shape}")
        return q

    def _chain(self, q: np.ndarray) -> tuple[list[np.ndarray], list[np.ndarray]]:
        n = q.shape[0]
        rots: list[np.ndarray] = [np.broadcast_to(np.eye(3), (n, 3, 3))] * self.njoints
        poss: list[np.ndarray] = [np.zeros((n, 3))] * self.njoints
        rots[1] = rot_zyx(q[:, 3:6])
        poss[1] = q[:, 0:3].copy()
        for j in range(2, self.njoints):
            p = self.parents[j]
            r_parent = rots[p] @ self.placement_rot[j]
            poss[j] = poss[p] + rots[p] @ self.placement_pos[j]
            rots[j] = r_parent @ _axis_angle_batch(self.axes[j], q[:, self.idx_q[j]], self._skews[j])
        return rots, poss

    def forward(self, q: np.ndarray) -> KinematicsBatch:
        """FK of every joint, the EE point, link CoMs and collision-body placements for q (N, nq) (the
        last three on first access)."""
        q = self._check(q)
        if self._fast is not None:
            r, p, ee = self._fast.forward(q)
            return KinematicsBatch(self, q, list(r), list(p), ee)
        rots, poss = self._chain(q)
        return KinematicsBatch(self, q, rots, poss)

    def ee_position(self, q: np.ndarray) -> np.ndarray:
        """End-effector points for q (N, nq), shape (N, 3)."""
        return self.forward(q).ee_pos

    def point_jacobian(self, fk: KinematicsBatch, point: np.ndarray, upto: int | None = None) -> np.ndarray:
        """LOCAL_WORLD_ALIGNED Jacobian (N, 6, nq) of world points ``point`` (N, 3) rigidly attached to
        arm joint index ``upto`` (0..n-1; default n - 1 = the last joint, i.e. the end-effector chain of a
        serial arm)."""
        n = fk.q.shape[0]
        upto = self.n_joints - 1 if upto is None else upto
        jac = np.zeros((n, 6, self.nq))
        jac[:, 0:3, 0:3] = np.eye(3)
        e = euler_zyx_rate_matrix(fk.q[:, 3:6])  # (N, 3, 3) columns = world axes of the Euler rates
        rel = point - fk.q[:, 0:3]
        jac[:, 0:3, 3:6] = cross3(np.swapaxes(e, 1, 2), rel[:, None, :]).transpose(0, 2, 1)
        jac[:, 3:6, 3:6] = e
        z = fk.joint_axis[:, : upto + 1]
        r = point[:, None, :] - fk.joint_pos[:, : upto + 1]
        jac[:, 0:3, 6 : 7 + upto] = cross3(z, r).transpose(0, 2, 1)
        jac[:, 3:6, 6 : 7 + upto] = z.transpose(0, 2, 1)
        return jac

    def ee_jacobian(self, q: np.ndarray, fk: KinematicsBatch | None = None) -> np.ndarray:
        """End-effector Jacobians (N, 6, nq), same convention as :meth:`RobotModel.ee_jacobian`."""
        if self._fast is not None:
            return self._fast.ee_jacobian(self._check(q) if fk is None else fk.q)
        return self._point_jacobian(fk if fk is not None else self.forward(q))

    def _point_jacobian(self, fk: KinematicsBatch) -> np.ndarray:
        """The numpy EE Jacobian of ``fk`` (the reference of the compiled one)."""
        return self.point_jacobian(fk, fk.ee_pos, upto=self.ee_joint - 2)

    def manipulability(self, q: np.ndarray, fk: KinematicsBatch | None = None) -> np.ndarray:
        """Paper eq. (3) for each configuration: sqrt(det(J_rot J_rot^T)), J_rot = J[:, :, 3:] (6×(3 + n))."""
        return manipulability_of(self.ee_jacobian(q, fk))

    def grasp_posture(
        self,
        q0: np.ndarray,
        point: np.ndarray,
        axis: np.ndarray,
        weights: np.ndarray | None = None,
        tilt: float = np.radians(1.0),
    ) -> np.ndarray | None:
        """The configuration nearest ``q0`` that puts the end effector at ``point`` with its tool along
        ``axis`` (within ``tilt`` rad): ``min sum w (q - q0)^2`` s.t. ``r_e(q) = point``,
        ``z_ee(q) . axis >= cos(tilt)``, z_ee the tool axis (:func:`cfsr_gym.dynamics.tool_axis`)
        (scipy SLSQP from q0; the position rows use the analytic
        Jacobian). ``weights`` default: 1 on the base's 6 coordinates, 0.3 on the joints.

        Returns:
            q (nq,), or None where SLSQP does not converge to the point within 0.1 mm.
        """
        from scipy.optimize import minimize  # only the env's goal-pose check needs it

        q0 = np.asarray(q0, dtype=float).reshape(self.nq)
        point = np.asarray(point, dtype=float).reshape(3)
        axis = np.asarray(axis, dtype=float).reshape(3)
        w = np.r_[np.ones(6), np.full(self.n_joints, 0.3)] if weights is None else np.asarray(weights, float)
        ee_body = self.robot.ee_body

        def position(q):
            return self.ee_position(q[None])[0] - point

        def position_jac(q):
            return self.ee_jacobian(q[None])[0, :3]

        def alignment(q):
            z = tool_axis(self.forward(q[None]).body_placements[ee_body][0], self.robot.ee_axis)
            return np.array([z @ axis - np.cos(tilt)])

        def alignment_jac(q):
            # d(z . a)/dq_i = (w_i x z) . a = w_i . (z x a), w_i the angular columns of the EE Jacobian
            fk = self.forward(q[None])
            z = tool_axis(fk.body_placements[ee_body][0], self.robot.ee_axis)
            return (self.ee_jacobian(q[None], fk)[0, 3:].T @ np.cross(z, axis))[None]

        res = minimize(
            lambda q: float(np.sum(w * (q - q0) ** 2)),
            q0,
            jac=lambda q: 2.0 * w * (q - q0),
            method="SLSQP",
            constraints=[
                {"type": "eq", "fun": position, "jac": position_jac},
                {"type": "ineq", "fun": alignment, "jac": alignment_jac},
            ],
            options={"maxiter": 200, "ftol": 1e-10},
        )
        q = np.asarray(res.x, dtype=float)
        return q if np.linalg.norm(position(q)) < 1e-4 and alignment(q)[0] >= -1e-6 else None


def primitive_distances(
    fk: KinematicsBatch, shapes: dict, centers: np.ndarray, radii: np.ndarray, body_names: Sequence[str]
) -> np.ndarray:
    """Analytic surface distances: base box / link capsules to obstacle bounding spheres, (N, B, K) (m).

    A cylinder link is treated as the capsule around it (segment along its geometry z, the cylinder's
    radius), which is exact on its side and conservative at its flat ends.
    """
    c = np.asarray(centers, dtype=float).reshape(-1, 3)
    r = np.asarray(radii, dtype=float).reshape(-1)
    n = fk.q.shape[0]
    out = np.empty((n, len(body_names), len(c)))
    for b, name in enumerate(body_names):
        t = fk.body_placements[name]
        rot, pos = t[:, :3, :3], t[:, :3, 3]
        rel = c[None, :, :] - pos[:, None, :]  # (N, K, 3)
        shape = shapes[name]
        if shape.kind in ("sphere", "mesh"):  # a bounding sphere about the geometry frame (conservative)
            out[:, b] = row_norm(rel) - shape.bounding_radius - r[None, :]
            continue
        if shape.kind == "box":
            local = np.einsum("nji,nkj->nki", rot, rel)  # R^T rel
            half = np.asarray(shape.size, dtype=float) / 2.0
            excess = np.maximum(np.abs(local) - half, 0.0)
            inside = np.minimum(np.max(np.abs(local) - half, axis=-1), 0.0)
            out[:, b] = row_norm(excess) + inside - r[None, :]
        else:
            radius, length = shape.size
            axis = rot[:, :, 2]  # (N, 3)
            along = np.clip(np.einsum("nkj,nj->nk", rel, axis), -length / 2, length / 2)
            closest = pos[:, None, :] + along[..., None] * axis[:, None, :]
            out[:, b] = row_norm(c[None] - closest) - radius - r[None, :]
    return out
