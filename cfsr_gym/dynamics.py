"""Rigid-body kinematics and dynamics of the CFSR with Pinocchio (zero gravity).

Conventions (q, qdot, frames, units) are those of :mod:`cfsr_gym.conventions`. The robot is read from a
URDF (default: the shipped ``cfsr.urdf``) and given the composite ``Translation + SphericalZYX`` root
joint, so ``q, qdot`` are exactly the paper's vectors: 6 + n entries for an arm of n revolute joints
(:attr:`RobotModel.n_joints`; 12 for the paper robot).

:class:`RobotModel` keeps one Pinocchio ``Model`` and its ``Data``; the methods are thin wrappers over
Pinocchio algorithms (``crba``, ``computeCoriolisMatrix``, ``nonLinearEffects``, ``aba``, ``rnea``,
frame Jacobians, ``computeCentroidalMomentum``). The only mutation of the model is the base inertia,
which follows the remaining fuel (:meth:`RobotModel.set_fuel`).

Coupling (paper §2.2.1, design §4): with ``X = [r_T, phi]`` and the block split
``D = [[D_sc, D_scm], [D_scm^T, D_m]]`` of the mass matrix,

* ``f_coup`` is the generalized base wrench the arm's motion exerts on the base:
  ``f_coup = -(D_scm theta_ddot + (C qdot)_base)``, i.e. the base rows of the dynamics with the base held
  (``X_ddot = 0``) and no base actuation;
* ``X_dot_coup = -D_sc^{-1} D_scm theta_dot`` is the base velocity the arm's motion would induce on a
  free base that starts at rest (zero total momentum).
"""

from __future__ import annotations

import copy
from pathlib import Path

import numpy as np
import pinocchio as pin

from cfsr_gym.collision.shapes import (
    COLLISION_GEOMETRIES,
    body_shapes,
    urdf_mesh_files,
)
from cfsr_gym.conventions import ARM, BASE, N_BASE
from cfsr_gym.params import RobotParams
from cfsr_gym.urdf import BODY_NAMES, EE_FRAME, default_urdf_path


def _root_joint() -> pin.JointModelComposite:
    root = pin.JointModelComposite(2)
    root.addJoint(pin.JointModelTranslation())
    root.addJoint(pin.JointModelSphericalZYX())
    return root


def manipulability_of(jac: np.ndarray) -> np.ndarray:
    """Paper eq. (3) of EE Jacobians (..., 6, nq): ``sqrt(det(J_rot J_rot^T))``, J_rot = the 6×(3 + n)
    columns over [phi, theta] (the one definition: the env, the batched kinematics and the model use it;
    the compiled loop's copy is checked against it, cfsr_gym.simulation._build_fast)."""
    j_rot = jac[..., 3:]
    return np.sqrt(np.maximum(np.linalg.det(j_rot @ np.swapaxes(j_rot, -1, -2)), 0.0))


def tool_axis(placements: np.ndarray, ee_axis: tuple[int, float] | np.ndarray) -> np.ndarray:
    """World tool axes (..., 3) of EE-body placements (..., 4, 4) (:attr:`RobotModel.ee_axis`)."""
    if isinstance(ee_axis, tuple):
        k, sign = ee_axis
        return sign * placements[..., :3, k]
    return placements[..., :3, :3] @ np.asarray(ee_axis, dtype=float)


def check_vector(name: str, x, n: int) -> np.ndarray:
    """Return ``x`` as a float array of shape ``(n,)``; raise a clear ``ValueError`` otherwise."""
    a = np.asarray(x, dtype=float)
    if a.shape != (n,):
        raise ValueError(f"{name} must have shape ({n},), got {a.shape}")
    if not np.isfinite(a).all():
        raise ValueError(f"{name} contains NaN or inf: {a}")
    return a


class RobotModel:
    """Pinocchio model + data of the CFSR, with fuel-dependent base inertia.

    Args:
        params: robot parameters (for the fuel model and limits). Defaults to the paper robot.
        urdf_path: URDF to load instead of the shipped one (a user's own arm). It must have a root link
            named ``base``, n >= 1 revolute arm joints in one chain (``revolute``; not ``continuous``
            or ``prismatic``) and an ``ee`` frame; every size of the stack follows n
            (:attr:`n_joints`, :attr:`nq` = 6 + n). Collision bodies are taken from its
            ``<collision>`` elements: ``<box>``, ``<cylinder>`` and ``<sphere>`` stay exact fcl primitives,
            ``<mesh>`` (STL/OBJ/DAE/GLB/PLY through trimesh, with ``scale``; relative to the URDF's folder)
            becomes an fcl BVH; a link with several elements becomes one BVH of their union (primitives
            tessellated, circumscribed) in the first element's frame.
        fuel: initial fuel (kg); defaults to a full tank.
        collision_geometry: ``"urdf"`` (as declared, above) or ``"mesh"`` (every primitive tessellated
            too: meshes everywhere, to check the two paths against each other; distances then err low by
            at most the tessellation sag, :func:`cfsr_gym.collision.tessellation_bound`).
    """

    def __init__(
        self,
        params: RobotParams | None = None,
        urdf_path: str | Path | None = None,
        fuel: float | None = None,
        collision_geometry: str = "urdf",
    ) -> None:
        self.params = params or RobotParams()
        if collision_geometry not in COLLISION_GEOMETRIES:
            raise ValueError(
                f"collision_geometry must be one of {COLLISION_GEOMETRIES}, got {collision_geometry!r}"
            )
        self.collision_geometry = collision_geometry
        path = Path(urdf_path) if urdf_path is not None else default_urdf_path()
        if not path.is_file():
            raise FileNotFoundError(f"URDF file not found: {path}")
        self.urdf_path = path
        _, xml = urdf_mesh_files(path)
        try:
            self.model = pin.buildModelFromXML(xml, _root_joint())
            self.geom_model = pin.buildGeomFromUrdfString(self.model, xml, pin.GeometryType.COLLISION)
        except Exception as exc:  # pinocchio raises a bare RuntimeError/ValueError
            raise ValueError(f"could not read URDF {path}: {exc}") from exc
        self._check_structure(path)
        #: Arm joints n and generalized coordinates nq = nv = 6 + n (conventions).
        self.n_joints: int = int(self.model.nq - N_BASE)
        self.nq: int = int(self.model.nq)
        self.model.gravity.linear[:] = 0.0
        self.ee_frame = self.model.getFrameId(EE_FRAME)
        # One body per link with collision geometry, named after the link (collision/shapes.py).
        self.body_shapes, self._geom_index = body_shapes(self.geom_model, collision_geometry)
        self.body_names: tuple[str, ...] = tuple(self.body_shapes)
        missing = [b for b in BODY_NAMES if b not in self.body_shapes] if path == default_urdf_path() else []
        if missing:
            raise ValueError(f"URDF {path} lacks collision bodies {missing}")
        # Joint index carrying each body and the body's CoM in that joint frame.
        self.body_joint = {
            n: self.geom_model.geometryObjects[i].parentJoint for n, i in self._geom_index.items()
        }
        self.ee_body: str | None = self._find_ee_body()
        #: The tool: every collision body on the EE body's joint (the EE body first), e.g. a UR5's wrist 3 and
        #: its ``ee_link`` box, a Panda's link 7, hand and fingers; the shipped arm's is link 5 alone. Their
        #: contact with the target near the grasp point is the grasp (the scene, the planner's target rows).
        self.tool_bodies: tuple[str, ...] = (
            ()
            if self.ee_body is None
            else (self.ee_body,)
            + tuple(
                n
                for n in self.body_names
                if n != self.ee_body and self.body_joint[n] == self.body_joint[self.ee_body]
            )
        )
        self.data = self.model.createData()
        self.geom_data = self.geom_model.createData()
        #: The tool axis in the EE body's geometry frame (:func:`tool_axis`): ``(k, sign)`` where it is that
        #: frame's ``sign * e_k`` (the shipped arm's link z, the Panda's), else the unit vector.
        self.ee_axis: tuple[int, float] | np.ndarray = self._find_ee_axis()
        self._base_joint = 1
        self._base_com = self.model.inertias[self._base_joint].lever.copy()
        self._unit_cube_inertia = np.eye(3) * self.params.base_unit_inertia
        self.fuel = float(self.params.fuel_mass if fuel is None else fuel)
        self.set_fuel(self.fuel)

    def _check_structure(self, path: Path) -> None:
        """Raise a ``ValueError`` naming what is wrong unless the model is a floating base called ``base``
        carrying n >= 1 one-DoF revolute joints and an ``ee`` frame."""
        m = self.model
        if m.njoints < 3 or m.nq <= N_BASE:
            raise ValueError(
                f"URDF {path} has no arm joint; cfsr-gym needs a root link 'base' carrying n >= 1 revolute "
                "joints (fixed joints are merged into their parent link)."
            )
        bad = []
        for j in range(2, m.njoints):
            jm = m.joints[j]
            kind = jm.shortname()
            if jm.nq != 1 or jm.nv != 1 or not (kind.startswith("JointModelR") and "Prismatic" not in kind):
                bad.append(f"'{m.names[j]}' ({kind.removeprefix('JointModel')})")
        if bad:
            raise ValueError(
                f'URDF {path}: arm joints must be revolute with limits (type="revolute"); unsupported: '
                f"{', '.join(bad)}"
            )
        branched = [m.names[j] for j in range(2, m.njoints) if m.parents[j] != j - 1]
        if branched:
            raise ValueError(
                f"URDF {path}: the arm joints must form one serial chain from the base; joint(s) "
                f"{branched} branch off it"
            )
        if m.nq != m.nv:  # pragma: no cover - every joint above is 1-DoF
            raise ValueError(f"URDF {path}: nq = {m.nq} != nv = {m.nv}")
        base = [f for f in m.frames if f.type == pin.FrameType.BODY and f.parentJoint == 1]
        if not any(f.name == "base" for f in base):
            names = sorted({f.name for f in base})
            raise ValueError(f"URDF {path}: the root link must be named 'base' (found {names}).")
        if not m.existFrame(EE_FRAME):
            raise ValueError(f"URDF {path} has no frame named '{EE_FRAME}' (the end-effector point).")

    def _find_ee_body(self) -> str | None:
        """The collision body carrying the ``ee`` frame: the body on the ee frame's joint or, failing
        that, on its nearest ancestor joint with geometry (a massless tool flange); None without bodies."""
        by_joint: dict[int, str] = {}
        for name, j in self.body_joint.items():
            if name != "base" or j != 1:
                by_joint.setdefault(j, name)  # the first body of a joint (URDF order)
        j = self.model.frames[self.ee_frame].parentJoint
        while j > 1:
            if j in by_joint:
                return by_joint[j]
            j = self.model.parents[j]
        return self.body_names[-1] if self.body_names else None

    def _find_ee_axis(self) -> tuple[int, float] | np.ndarray:
        """The direction the tool points, in the EE body's geometry frame: from the EE frame's parent joint
        to the EE point (the last link's direction: the shipped arm's link 5, a UR5's flange axis, a
        Panda's hand axis), or that joint's rotation axis where the EE point lies on it. Snapped to a
        coordinate axis of the geometry frame within 1e-9, so the shipped arm's is exactly its link z."""
        if self.ee_body is None:
            return (2, 1.0)
        q = pin.neutral(self.model)
        pin.computeJointJacobians(self.model, self.data, q)
        pin.updateFramePlacements(self.model, self.data)
        pin.updateGeometryPlacements(self.model, self.data, self.geom_model, self.geom_data)
        j = self.model.frames[self.ee_frame].parentJoint
        u = self.data.oMf[self.ee_frame].translation - self.data.oMi[j].translation
        if np.linalg.norm(u) < 1e-6:
            jac = pin.getJointJacobian(self.model, self.data, j, pin.LOCAL_WORLD_ALIGNED)
            u = jac[3:, self.model.joints[j].idx_v]
        u = u / np.linalg.norm(u)
        local = self.geom_data.oMg[self._geom_index[self.ee_body]].rotation.T @ u
        k = int(np.argmax(np.abs(local)))
        if abs(abs(local[k]) - 1.0) < 1e-9:
            return (k, float(np.sign(local[k])))
        return local

    @property
    def velocity_limits(self) -> np.ndarray:
        """|qdot| limits of this robot, shape (nq,) (:meth:`RobotParams.velocity_limits_for`)."""
        return self.params.velocity_limits_for(self.n_joints)

    @property
    def effort_limits(self) -> np.ndarray:
        """|tau| limits of this robot, shape (nq,) (:meth:`RobotParams.effort_limits_for`)."""
        return self.params.effort_limits_for(self.n_joints)

    # ------------------------------------------------------------------------------------ mass model
    def set_fuel(self, fuel: float) -> None:
        """Set the remaining fuel (kg) and rescale the base mass and inertia accordingly."""
        if not np.isfinite(fuel) or fuel < -1e-12 or fuel > self.params.fuel_mass + 1e-9:
            raise ValueError(f"fuel must lie in [0, {self.params.fuel_mass}] kg, got {fuel}")
        self.fuel = max(float(fuel), 0.0)
        self._set_base_inertia(self.params.base_dry_mass + self.fuel)

    def set_base_mass(self, mass: float) -> None:
        """Set the total base mass (kg) directly (e.g. a controller's estimate); inertia scales with it."""
        if not np.isfinite(mass) or mass <= 0:
            raise ValueError(f"base mass must be finite and > 0, got {mass}")
        self._set_base_inertia(float(mass))

    def _set_base_inertia(self, mass: float) -> None:
        # Uniform cube about the CoM: I = m a^2 / 6 I3 (params.base_inertia), without validation since
        # the closed loop calls it at the inner rate.
        self.model.inertias[self._base_joint] = pin.Inertia(
            mass, self._base_com, self._unit_cube_inertia * mass
        )

    @property
    def base_mass(self) -> float:
        """Current base mass including fuel (kg)."""
        return float(self.model.inertias[self._base_joint].mass)

    @property
    def total_mass(self) -> float:
        """Current total mass of the robot (kg)."""
        return float(sum(self.model.inertias[i].mass for i in range(1, self.model.njoints)))

    def copy(self) -> RobotModel:
        """Independent copy (own model and data)."""
        return copy.deepcopy(self)

    def __deepcopy__(self, memo):
        new = RobotModel.__new__(RobotModel)
        memo[id(self)] = new
        for k, v in self.__dict__.items():
            if k in ("data", "geom_data"):
                continue
            new.__dict__[k] = copy.deepcopy(v, memo) if k not in ("model", "geom_model") else v.copy()
        new.data = new.model.createData()
        new.geom_data = new.geom_model.createData()
        return new

    def __getstate__(self):
        # Every body's inertia is saved, so edited models (mismatch, payload, fuel) survive pickling.
        inertias = [(float(y.mass), np.array(y.lever), np.array(y.inertia)) for y in self.model.inertias]
        return {
            "params": self.params,
            "urdf_path": str(self.urdf_path),
            "fuel": self.fuel,
            "inertias": inertias,
            "collision_geometry": self.collision_geometry,
        }

    def __setstate__(self, state):
        self.__init__(
            state["params"], state["urdf_path"], state["fuel"], state.get("collision_geometry", "urdf")
        )
        for j, (m, c, inertia) in enumerate(state["inertias"]):
            self.model.inertias[j] = pin.Inertia(m, c, inertia)

    # ------------------------------------------------------------------------------------ kinematics
    def forward(self, q: np.ndarray) -> None:
        """Update joint, frame and geometry placements for configuration ``q``."""
        pin.framesForwardKinematics(self.model, self.data, q)
        pin.updateGeometryPlacements(self.model, self.data, self.geom_model, self.geom_data)

    def ee_position(self, q: np.ndarray) -> np.ndarray:
        """End-effector point r_e in W (m)."""
        pin.framesForwardKinematics(self.model, self.data, q)
        return self.data.oMf[self.ee_frame].translation.copy()

    def ee_jacobian(self, q: np.ndarray) -> np.ndarray:
        """6×nq EE Jacobian, LOCAL_WORLD_ALIGNED: ``[r_e_dot; omega_e] = J qdot``."""
        return pin.computeFrameJacobian(
            self.model, self.data, q, self.ee_frame, pin.LOCAL_WORLD_ALIGNED
        ).copy()

    def body_placements(self, q: np.ndarray | None = None) -> dict[str, np.ndarray]:
        """4×4 world placement of each collision body's geometry frame (after :meth:`forward` if q None)."""
        if q is not None:
            self.forward(q)
        return {n: self.geom_data.oMg[i].homogeneous.copy() for n, i in self._geom_index.items()}

    def body_placement_array(self) -> np.ndarray:
        """(n_bodies, 4, 4) world placements of the collision bodies in :attr:`body_names` order, after
        :meth:`forward` (the array form of :meth:`body_placements`)."""
        oMg = self.geom_data.oMg
        return np.array([oMg[i].homogeneous for i in self._geom_index.values()])

    def link_coms(self, q: np.ndarray) -> np.ndarray:
        """World positions of the CoM of the base and of every body with mass, shape (n_bodies, 3)."""
        pin.forwardKinematics(self.model, self.data, q)
        return np.array([self.data.oMi[j].act(self.model.inertias[j].lever) for j in self._massive_joints()])

    def com_jacobians(self, q: np.ndarray) -> np.ndarray:
        """Linear Jacobians of the base and link CoMs, shape (n_bodies, 3, nq)."""
        pin.computeJointJacobians(self.model, self.data, q)
        out = []
        for j in self._massive_joints():
            jac = pin.getJointJacobian(self.model, self.data, j, pin.LOCAL_WORLD_ALIGNED)
            c = self.data.oMi[j].rotation @ self.model.inertias[j].lever
            # Shift the linear part from the joint origin to the CoM: v_c = v_o + omega x c.
            out.append(jac[:3] - np.cross(c, jac[3:].T).T)
        return np.array(out)

    def _massive_joints(self) -> list[int]:
        return [j for j in range(1, self.model.njoints) if self.model.inertias[j].mass > 0]

    def manipulability(self, q: np.ndarray) -> float:
        """Paper eq. (3): ``M = sqrt(det(J_rot J_rot^T))``, J_rot = 6×(3 + n) EE Jacobian over
        [phi, theta]."""
        return float(manipulability_of(self.ee_jacobian(q)))

    # ------------------------------------------------------------------------------------ dynamics
    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """Symmetric mass matrix D(q), nq×nq (CRBA, both triangles filled)."""
        m = pin.crba(self.model, self.data, q)
        return np.triu(m) + np.triu(m, 1).T

    def mass_matrix_derivatives(self, q: np.ndarray, h: float = 1e-6) -> np.ndarray:
        """``dD/dq_k`` for every k, shape (nq, nq, nq) (central differences of CRBA; D does not depend on
        r_T, so those three slices are exactly zero)."""
        nq = self.nq
        out = np.zeros((nq, nq, nq))
        for k in range(3, nq):
            dq = np.zeros(nq)
            dq[k] = h
            out[k] = (self.mass_matrix(q + dq) - self.mass_matrix(q - dq)) / (2 * h)
        return out

    def coriolis_matrix(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Christoffel Coriolis matrix C(q, qdot): ``C qdot`` = :meth:`nonlinear_effects` and
        ``D_dot - 2C`` is skew-symmetric.

        Built from the Christoffel symbols of ``dD/dq`` (:meth:`mass_matrix_derivatives`), not from
        ``pin.computeCoriolisMatrix``: Pinocchio 4.1's ``computeCoriolisMatrix`` (and
        ``computeRNEADerivatives``) disagree with its own RNEA in the Euler-rate rows (``C v != nle`` by
        O(100) N m at random poses; found by ``tests/test_dynamics.py``). The defect is the
        SphericalZYX joint's: its motion subspace depends on q, and the Coriolis algorithm misses the
        ``S_dot(q) v`` term (upstream stack-of-tasks/pinocchio#2053, open); the Translation part and the
        composite wrapper are not at fault. CRBA, RNEA and ABA agree with each other and with the
        conservation laws. Costs 2 (nq - 3) CRBA calls (18 for the paper robot): use
        :meth:`coriolis_product` on hot paths.
        """
        dd = self.mass_matrix_derivatives(q)  # dd[k, i, j] = dD_ij / dq_k
        # C_ij = 1/2 sum_k (dD_ij/dq_k + dD_ik/dq_j - dD_jk/dq_i) v_k
        return 0.5 * (
            np.einsum("kij,k->ij", dd, v) + np.einsum("jik,k->ij", dd, v) - np.einsum("ijk,k->ij", dd, v)
        )

    def coriolis_product(self, q: np.ndarray, v: np.ndarray, b: np.ndarray) -> np.ndarray:
        """Symmetric Coriolis form ``B(v, b) = (nle(q, v + b) - nle(q, v - b)) / 4`` (two RNEA calls).

        ``B(v, v) = C(q, v) v`` exactly; for ``b != v`` it is the symmetric part of the Christoffel
        product, the usual cheap stand-in for ``C(q, v) b`` in tracking controllers.
        """
        return (self.nonlinear_effects(q, v + b) - self.nonlinear_effects(q, v - b)) / 4.0

    def nonlinear_effects(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """``C(q, qdot) qdot`` (zero gravity)."""
        return pin.nonLinearEffects(self.model, self.data, q, v).copy()

    def forward_dynamics(self, q: np.ndarray, v: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """Joint accelerations from ABA: ``qddot = D^{-1}(tau - C qdot)``."""
        return pin.aba(self.model, self.data, q, v, tau).copy()

    def inverse_dynamics(self, q: np.ndarray, v: np.ndarray, a: np.ndarray) -> np.ndarray:
        """Generalized forces from RNEA: ``tau = D a + C qdot``."""
        return pin.rnea(self.model, self.data, q, v, a).copy()

    def rk4_step(
        self, q: np.ndarray, v: np.ndarray, tau: np.ndarray, dt: float
    ) -> tuple[np.ndarray, np.ndarray]:
        """One fixed-step classical RK4 step of the dynamics with tau held constant.

        ``integrate`` is plain addition for this root joint (conventions), so the state update is
        vector arithmetic.
        """
        model, data, aba = self.model, self.data, pin.aba

        def f(qq, vv, tt):
            return aba(model, data, qq, vv, tt).copy()

        k1v = f(q, v, tau)
        k1q = v
        k2q = v + 0.5 * dt * k1v
        k2v = f(q + 0.5 * dt * k1q, k2q, tau)
        k3q = v + 0.5 * dt * k2v
        k3v = f(q + 0.5 * dt * k2q, k3q, tau)
        k4q = v + dt * k3v
        k4v = f(q + dt * k3q, k4q, tau)
        q_new = q + dt / 6.0 * (k1q + 2 * k2q + 2 * k3q + k4q)
        v_new = v + dt / 6.0 * (k1v + 2 * k2v + 2 * k3v + k4v)
        return q_new, v_new

    def kinetic_energy(self, q: np.ndarray, v: np.ndarray) -> float:
        """Kinetic energy ``0.5 qdot^T D qdot`` (J)."""
        return float(pin.computeKineticEnergy(self.model, self.data, q, v))

    def momentum(self, q: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Total linear momentum (kg m/s) and angular momentum about the world origin (kg m^2/s), in W."""
        h = pin.computeCentroidalMomentum(self.model, self.data, q, v)
        com = self.data.com[0]
        lin = np.array(h.linear)
        ang = np.array(h.angular) + np.cross(com, lin)
        return lin, ang

    def centroidal_map(self, q: np.ndarray) -> np.ndarray:
        """6×nq centroidal momentum matrix A_g with ``h_G = A_g qdot`` (about the CoM, in W)."""
        return pin.computeCentroidalMap(self.model, self.data, q).copy()

    # ------------------------------------------------------------------------------------ coupling
    def coupling_blocks(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(D_sc, D_scm)``: the 6×6 base block and the 6×n base-arm block of D(q)."""
        d = self.mass_matrix(q)
        return d[BASE, BASE], d[BASE, ARM]

    def coupling_velocity(self, q: np.ndarray, theta_dot: np.ndarray) -> np.ndarray:
        """``X_dot_coup = -D_sc^{-1} D_scm theta_dot``: arm-induced base velocity (free base at rest)."""
        d_sc, d_scm = self.coupling_blocks(q)
        return -np.linalg.solve(d_sc, d_scm @ theta_dot)

    def coupling_matrix(self, q: np.ndarray) -> np.ndarray:
        """``K = -D_sc^{-1} D_scm`` so that ``X_dot_coup = K theta_dot`` (6×n)."""
        d_sc, d_scm = self.coupling_blocks(q)
        return -np.linalg.solve(d_sc, d_scm)

    def coupling_wrench(self, q: np.ndarray, v: np.ndarray, theta_ddot: np.ndarray) -> np.ndarray:
        """``f_coup``: generalized wrench on the base from the arm's motion, base held (6,)."""
        a = np.zeros(self.nq)
        a[ARM] = theta_ddot
        return -self.inverse_dynamics(q, v, a)[BASE]
