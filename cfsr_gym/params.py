"""Frozen parameter sets: the robot (paper §3 + design §2.2) and the paper scenario.

Every attribute states its unit and source. Conventions (frames, angle order) are in
:mod:`cfsr_gym.conventions`. Instances validate themselves on construction and raise ``ValueError`` with a
message that says which field is wrong and how to fix it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np


def check_positive(obj: object, *names: str, allow_zero: bool = False) -> None:
    """Raise ``ValueError`` naming the field unless every named attribute (or tuple entry) of ``obj`` is a
    finite number > 0 (``>= 0`` with ``allow_zero``)."""
    bound, word = (">= 0", "non-negative") if allow_zero else ("> 0", "positive")
    for name in names:
        value = getattr(obj, name)
        for v in value if isinstance(value, tuple) else (value,):
            if not (isinstance(v, (int, float)) and math.isfinite(v) and (v > 0 or (allow_zero and v == 0))):
                raise ValueError(
                    f"{type(obj).__name__}.{name} must be finite and {bound}, got {value!r}; "
                    f"pass a {word} number (SI units)."
                )


def _check_n_joints(n_joints) -> int:
    if isinstance(n_joints, bool) or not isinstance(n_joints, (int, np.integer)) or n_joints < 1:
        raise ValueError(f"n_joints must be an integer >= 1 (the arm's revolute joints), got {n_joints!r}")
    return int(n_joints)


def _check_len(obj: object, name: str, n: int) -> None:
    value = getattr(obj, name)
    if len(value) != n:
        raise ValueError(f"{type(obj).__name__}.{name} must have {n} entries, got {len(value)} ({value!r}).")
    for v in value:
        if not (isinstance(v, (int, float)) and math.isfinite(v)):
            raise ValueError(f"{type(obj).__name__}.{name} has a non-finite entry: {value!r}.")


#: Joint axes in the (zero-pose) link frame, design §2.2: J1 roll about the face normal (-X), J2 shoulder
#: pitch (Y), J3 elbow pitch (Y), J4 wrist roll (-X), J5 wrist pitch (Y), J6 tool roll (-X).
DEFAULT_JOINT_AXES: tuple[tuple[float, float, float], ...] = (
    (-1.0, 0.0, 0.0),
    (0.0, 1.0, 0.0),
    (0.0, 1.0, 0.0),
    (-1.0, 0.0, 0.0),
    (0.0, 1.0, 0.0),
    (-1.0, 0.0, 0.0),
)
#: Direction of each of the five links at theta = 0 (design §2.2: -X, +Z, -X, -X, -X).
DEFAULT_LINK_DIRECTIONS: tuple[tuple[float, float, float], ...] = (
    (-1.0, 0.0, 0.0),
    (0.0, 0.0, 1.0),
    (-1.0, 0.0, 0.0),
    (-1.0, 0.0, 0.0),
    (-1.0, 0.0, 0.0),
)


@dataclass(frozen=True)
class RobotParams:
    """The controlled-floating space robot: a cube base carrying a 6-joint, 5-link arm.

    Joint-to-link map (our choice, design §2.2): J1..J4 each carry links 1..4; J5 (wrist pitch) and J6
    (tool roll) sit together at the tip of link 4 (a massless wrist body between them), and J6 carries
    link 5 whose tip is the end-effector point.

    With a URDF of your own (``RobotModel(params, urdf_path)``) only the base, fuel and limit fields
    matter: the scalar joint limits (``joint_limit``, ``joint_vel_limit``, ``max_joint_torque``) apply to
    each of its n joints (:meth:`velocity_limits_for`, :meth:`effort_limits_for`), and the arm fields
    (``link_lengths``, ``link_masses``, ``link_radius``, ``joint_axes``, ``link_directions``) only
    generate the shipped URDF (:func:`cfsr_gym.urdf.generate_urdf`); they need not match yours.
    """

    base_side: float = 0.5
    """Edge of the cubic base (m). Paper §3."""
    base_dry_mass: float = 120.0
    """Base mass without fuel (kg): 200 kg of which 40 % is fuel. Paper §3."""
    fuel_mass: float = 80.0
    """Full-tank fuel mass (kg), modelled as a uniform cube at the base CoM (design §2.2)."""
    link_lengths: tuple[float, ...] = (0.16, 0.25, 0.10, 0.16, 0.072)
    """Lengths of links 1..5 (m). Paper §3."""
    link_masses: tuple[float, ...] = (7.0, 5.0, 4.0, 2.0, 1.0)
    """Masses of links 1..5 (kg). Paper §3."""
    link_radius: float = 0.04
    """Radius of the solid-cylinder links, for inertia and collision (m). Our choice, design §2.2."""
    mount: tuple[float, float, float] = (-0.25, 0.0, 0.0)
    """Arm base joint in the base frame (m): centre of the -X face (design §2.2)."""
    joint_axes: tuple[tuple[float, float, float], ...] = DEFAULT_JOINT_AXES
    """Unit joint axes in the zero-pose frame. design §2.2."""
    link_directions: tuple[tuple[float, float, float], ...] = DEFAULT_LINK_DIRECTIONS
    """Unit direction of each link at theta = 0. design §2.2."""
    joint_limit: float = math.radians(170.0)
    """Symmetric joint position limit (rad), ±170°. design §2.2."""
    base_attitude_limit: float = math.radians(30.0)
    """Symmetric limit on each base Euler angle (rad), ±30°. design §2.2."""
    base_lin_vel_limit: float = 0.05
    """|r_T_dot| per axis (m/s). design §2.2."""
    base_ang_vel_limit: float = 0.05
    """|phi_dot| per axis (rad/s). design §2.2."""
    joint_vel_limit: float = 0.15
    """|theta_dot| per joint (rad/s). design §2.2."""
    max_base_force: float = 10.0
    """Thrust limit per axis (N). design §2.2."""
    max_base_torque: float = 2.0
    """Base torque limit per axis (N m). design §2.2."""
    max_joint_torque: float = 20.0
    """Joint torque limit (N m). design §2.2."""
    isp: float = 220.0
    """Thruster specific impulse (s). design §2.2."""
    thruster_lever_arm: float = 0.25
    """Lever arm converting base torque to thrust for the fuel model (m). design §2.2."""

    def __post_init__(self) -> None:
        check_positive(
            self,
            "base_side",
            "base_dry_mass",
            "link_radius",
            "joint_limit",
            "base_attitude_limit",
            "base_lin_vel_limit",
            "base_ang_vel_limit",
            "joint_vel_limit",
            "max_base_force",
            "max_base_torque",
            "max_joint_torque",
            "isp",
            "thruster_lever_arm",
        )
        if not (math.isfinite(self.fuel_mass) and self.fuel_mass >= 0):
            raise ValueError(f"RobotParams.fuel_mass must be finite and >= 0 kg, got {self.fuel_mass!r}.")
        _check_len(self, "link_lengths", 5)
        _check_len(self, "link_masses", 5)
        check_positive(self, "link_lengths", "link_masses")
        _check_len(self, "mount", 3)
        if len(self.joint_axes) != 6 or len(self.link_directions) != 5:
            raise ValueError(
                "RobotParams needs 6 joint_axes and 5 link_directions (they describe the shipped 6-joint "
                "arm and only generate its URDF; a URDF of your own is passed to RobotModel as is)."
            )
        for name in ("joint_axes", "link_directions"):
            for i, axis in enumerate(getattr(self, name)):
                a = np.asarray(axis, dtype=float)
                if a.shape != (3,) or not np.all(np.isfinite(a)) or abs(np.linalg.norm(a) - 1) > 1e-9:
                    raise ValueError(f"RobotParams.{name}[{i}] must be a unit 3-vector, got {axis!r}.")
        if self.joint_limit > math.pi:
            raise ValueError("RobotParams.joint_limit must be <= pi rad.")
        if self.base_attitude_limit >= math.pi / 2:
            raise ValueError(
                "RobotParams.base_attitude_limit must be < pi/2 rad (Z-Y-X Euler angles are singular at "
                "a pitch of ±90°)."
            )

    # Derived quantities ----------------------------------------------------------------------------
    @property
    def base_mass_full(self) -> float:
        """Base mass with a full tank (kg)."""
        return self.base_dry_mass + self.fuel_mass

    @property
    def total_mass_full(self) -> float:
        """Robot mass with a full tank (kg); 219 kg for the paper robot."""
        return self.base_mass_full + sum(self.link_masses)

    def base_inertia(self, fuel: float) -> np.ndarray:
        """Rotational inertia of base + fuel about the base CoM (kg m^2) for ``fuel`` kg left.

        Both the dry base and the fuel are uniform cubes of side ``base_side`` centred at the base CoM,
        so ``I = m a^2 / 6 * I3`` with ``m = base_dry_mass + fuel``.
        """
        return np.eye(3) * (self.base_dry_mass + fuel) * self.base_unit_inertia

    @property
    def base_unit_inertia(self) -> float:
        """``a^2 / 6`` (m^2): a uniform cube's principal inertia per kg of mass (side ``base_side``)."""
        return self.base_side**2 / 6.0

    @property
    def velocity_limits(self) -> np.ndarray:
        """Per-coordinate |qdot| limits of the paper robot, shape (12,) (m/s, rad/s); any arm:
        :meth:`velocity_limits_for`."""
        return self.velocity_limits_for(6)

    @property
    def effort_limits(self) -> np.ndarray:
        """Per-coordinate |tau| limits of the paper robot, shape (12,): base force (N), base torque (N m),
        joints (N m); any arm: :meth:`effort_limits_for`.

        The base torque limit applies to the physical torque ``n_sc``; see :mod:`cfsr_gym.conventions`.
        """
        return self.effort_limits_for(6)

    def velocity_limits_for(self, n_joints: int) -> np.ndarray:
        """|qdot| limits for an arm of ``n_joints`` joints, shape (6 + n,): the base limits, then
        ``joint_vel_limit`` for every joint."""
        n = _check_n_joints(n_joints)
        return np.concatenate(
            [
                np.full(3, self.base_lin_vel_limit),
                np.full(3, self.base_ang_vel_limit),
                np.full(n, self.joint_vel_limit),
            ]
        )

    def effort_limits_for(self, n_joints: int) -> np.ndarray:
        """|tau| limits for an arm of ``n_joints`` joints, shape (6 + n,): base force, base torque, then
        ``max_joint_torque`` for every joint."""
        n = _check_n_joints(n_joints)
        return np.concatenate(
            [
                np.full(3, self.max_base_force),
                np.full(3, self.max_base_torque),
                np.full(n, self.max_joint_torque),
            ]
        )

    def link_inertia(self, i: int) -> np.ndarray:
        """Rotational inertia (kg m^2) of link ``i`` about its CoM, in the link frame (solid cylinder)."""
        m, length, r = self.link_masses[i], self.link_lengths[i], self.link_radius
        axial = 0.5 * m * r**2
        perp = m * (3 * r**2 + length**2) / 12.0
        u = np.asarray(self.link_directions[i], dtype=float)
        return perp * np.eye(3) + (axial - perp) * np.outer(u, u)


@dataclass(frozen=True)
class ScenarioParams:
    """The paper's task (§3) and its thresholds; the target geometry is our choice (design §2.2)."""

    base_position: tuple[float, float, float] = (1.4, 0.0, 0.5)
    """Initial r_T (m). Paper §3."""
    base_attitude: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """Initial phi (rad). Paper §3."""
    joint_angles: tuple[float, ...] = (0.0,) * 6
    """Initial theta (rad). Paper §3. One angle per arm joint; the default (six zeros) means theta = 0 for
    an arm of any length (:meth:`q0_for`)."""
    grasp_point: tuple[float, float, float] = (0.5, 0.0, 0.5)
    """r_ef (m): the centre of the target's +X face. Paper §3."""
    target_center: tuple[float, float, float] = (0.2, 0.0, 0.5)
    """Centre of the client spacecraft (m). design §2.2."""
    target_size: float = 0.6
    """Edge of the cubic client spacecraft (m). design §2.2."""
    approach_direction: tuple[float, float, float] = (-1.0, 0.0, 0.0)
    """Unit approach direction e_p. design §2.2."""
    d_impact: float = 0.9
    """Minimum target-CoM to base-CoM distance (m). design §2.2."""
    d_safe: float = 0.2
    """Safety-segment radius (m). Paper §3."""
    d_sphere: float = 0.2
    """Warning-zone radius around obstacles (m). Paper §3."""
    d_critical: float = 0.1
    """Keep-out radius around obstacles (m). Paper §3."""
    nu: float = 20.0
    """Shape of the decreasing-velocity function f(s) = 1/(1 + nu s^2), eq. (11). Paper §3."""
    eps1: float = 0.002
    """Per-step velocity-change bound epsilon_1 (m/s or rad/s per agent step), eq. (8). Paper §3."""
    eps2: float = 0.006
    """Equality-constraint tolerance epsilon_2, eq. (14); also d_step (our choice). Paper §3."""
    approach_angle: float = math.radians(60.0)
    """sigma in eq. (9) (rad). Our choice, design §8."""
    weights: tuple[float, ...] = (0.3, 0.2, 0.1, 0.1, 0.1, 0.2)
    """Objective weights f1..f6. Paper §3."""

    def __post_init__(self) -> None:
        for name in ("base_position", "base_attitude", "grasp_point", "target_center", "approach_direction"):
            _check_len(self, name, 3)
        if len(self.joint_angles) < 1:
            raise ValueError("ScenarioParams.joint_angles needs one angle per arm joint, got none.")
        _check_len(self, "joint_angles", len(self.joint_angles))
        _check_len(self, "weights", 6)
        check_positive(
            self, "target_size", "d_impact", "d_safe", "d_sphere", "d_critical", "nu", "eps1", "eps2"
        )
        if not self.d_critical < self.d_sphere:
            raise ValueError(
                f"ScenarioParams needs d_critical < d_sphere (paper §2.2.2), got "
                f"{self.d_critical} >= {self.d_sphere}."
            )
        if abs(np.linalg.norm(self.approach_direction) - 1.0) > 1e-9:
            raise ValueError("ScenarioParams.approach_direction must be a unit vector.")
        if not 0 < self.approach_angle < math.pi / 2:
            raise ValueError("ScenarioParams.approach_angle must lie in (0, pi/2) rad.")

    @property
    def q0(self) -> np.ndarray:
        """Initial generalized coordinates, shape (6 + len(joint_angles),): (12,) for the paper robot."""
        return np.array([*self.base_position, *self.base_attitude, *self.joint_angles], dtype=float)

    def q0_for(self, n_joints: int) -> np.ndarray:
        """Initial generalized coordinates for an arm of ``n_joints`` joints, shape (6 + n,).

        ``joint_angles`` must have n entries, except that the default (six zeros, the paper's theta = 0)
        starts any arm at theta = 0. Raises ``ValueError`` naming the expected length otherwise.
        """
        n = _check_n_joints(n_joints)
        theta = self.joint_angles
        if len(theta) != n:
            if len(theta) == 6 and not any(theta):
                theta = (0.0,) * n
            else:
                raise ValueError(
                    f"ScenarioParams.joint_angles has {len(theta)} entries but the robot has {n} arm "
                    f"joints: give {n} angles (rad), or leave the default for theta = 0."
                )
        return np.array([*self.base_position, *self.base_attitude, *theta], dtype=float)


def replace_checked(obj, **changes):
    """``dataclasses.replace`` that names unknown fields in its error (typo-friendly)."""
    import dataclasses

    names = {f.name for f in fields(obj)}
    unknown = sorted(set(changes) - names)
    if unknown:
        raise ValueError(f"unknown {type(obj).__name__} field(s) {unknown}; valid fields: {sorted(names)}")
    return dataclasses.replace(obj, **changes)


def parse_params(cls, spec):
    """``spec`` as a ``cls`` dataclass (e.g. RobotParams, ScenarioParams): an instance as is, a dict of
    field changes to the defaults (:func:`replace_checked`: unknown names are a ``ValueError``), None the
    defaults."""
    return spec if isinstance(spec, cls) else replace_checked(cls(), **(spec or {}))


__all__ = ["RobotParams", "ScenarioParams", "parse_params", "replace_checked"]
