"""Gymnasium environment of the controlled-floating space robot (CFSR) reaching a grasp point.

## Description
A 6-DoF actively controlled spacecraft base (0.5 m cube, 200 kg of which 80 kg fuel) carries an arm of n
revolute joints (the paper's 6-joint arm by default; ``urdf_path`` loads another) and must bring its
end-effector to a grasp point on a client spacecraft (Seddaoui & Saaj). The agent commands the 6 + n
generalized velocities; an adaptive nonlinear H∞ controller tracks them, moving base and
arm together through the full base–arm dynamic coupling (Pinocchio), burning fuel for every base
force and torque. Collisions are checked on meshes (trimesh + python-fcl). Conventions:
:mod:`cfsr_gym.conventions`.

## Action space
``Box(-1, 1, (6 + n,), float32)``, n the arm's joints (``(12,)`` for the paper robot): the normalised
velocity command; ``qdot_cmd = a * velocity_limits``.

| index | meaning | unit (after scaling) | limit |
|---|---|---|---|
| 0–2 | base linear velocity r_T_dot (W) | m/s | 0.05 |
| 3–5 | base Euler-angle rates phi_dot (Z-Y-X) | rad/s | 0.05 |
| 6–(5 + n) | joint velocities theta_dot (paper robot: 6–11) | rad/s | 0.15 |

Out-of-range actions act as the bound; a wrong shape, NaN or inf raises ``ValueError``.

## Observation space
``Box(float32)`` with finite bounds, laid out by
:class:`~cfsr_gym.envs.observation.ObservationLayout` (q, qdot, r_e, r_e_dot, r_ef, r_d, d,
manipulability, clearance per body, self-clearance per arm body, end-effector-to-target clearance,
approach vector and direction, 3 obstacle slots (centre + radius), fuel, segment, last action): of
size 82 for the paper robot; in general ``3 (6 + n) + B + B_a + 35`` for n arm joints, B collision
bodies and B_a of them on the arm (all but the base), i.e. n = 6, B = 6, B_a = 5 for the paper robot, and
89 for a 7-joint arm with a collision body per link. Values are clipped to the bounds. With
``goal_conditioned=True`` it is a ``Dict`` with ``observation`` (the same vector), ``achieved_goal`` (r_e)
and ``desired_goal`` (r_ef), for HER.

## Rewards
See :mod:`cfsr_gym.envs.task`: with the capped approach distance ``d_a`` (to an aim point that
stands in front of the grasp face until the EE is lined up with e_p, capped at 1 m),
``distance = -1.0 d_a``, ``precision = -1.0 (1 - exp(-d_a / 2 cm))``,
``progress = 10 (d_a_prev - d_a)``, ``fuel = -10 Δm_fuel``,
``collision = -400`` (also on divergence / singular attitude), ``limits = -0.05 × violations``,
``proximity = -0.5 p_self`` (p_self in [0, 1]: self-clearance under 5 cm), ``keepout = -0.5 p_keep``
(p_keep in [0, 1]: obstacle clearance under d_critical; a separate term, so neither hides the other),
``joints = -0.2 mean(a_joints²)``, ``success = +50``; each term in ``info["reward_<term>"]``.
Ending by a collision is never worth more than staying alive without progress for every discount
γ <= γ_max = 0.99058 (0.9906 to four digits; :func:`~cfsr_gym.envs.task.max_safe_discount`). With
``goal_conditioned`` the progress term is 0 and the
success term depends on d only, so that ``compute_reward(achieved_goal, desired_goal, info)`` reproduces
the reward for relabelled goals.

## Starting state
The paper's: r_T = [1.4, 0, 0.5] m, phi = 0, theta = 0 (n zeros for any arm, unless ``scenario`` gives n
``joint_angles``), at rest, full tank; r_ef = [0.5, 0, 0.5] m.
Random variants move the grasp point on the target's +X face (±0.15 m), shift the base with it and
perturb the base (±5 cm, ±3°) and joints (±5°); obstacles are resampled until the start is
collision-free and every body is at least ``d_critical + 3 cm`` from them, at the start and in the
grasp posture (the configuration nearest the start with the EE on the grasp point and its link along
e_p, :meth:`~cfsr_gym.kinematics.BatchKinematics.grasp_posture`), so that the task can be finished
without entering a keep-out zone; sampled obstacles lie in front of the grasp face with their surface
at least ``d_critical + 5 cm`` from the grasp point.

``CFSR/ReachBlocked-v0`` (the task family that needs avoidance): the base starts 0.2-0.6 m farther away,
back from the face and to a side (30-60° off the approach axis; ``start_offset``), its attitude within
±20° (``base_attitude_noise``), so the start lies 0.5-1.1 m from the goal and the base must move; one or
two spheres or boxes (``blocked_obstacles``, sizes ``blocking_size``) stand *across* the straight line
from the start EE to the goal (centres on it between 30 and 70 % of the way, at most half their size off
it), so a straight approach enters a keep-out zone. Every task is feasible by construction: besides the
start and grasp-posture checks above it has a witness, a detour of waypoints whose end-effector path
keeps ``d_critical`` + the EE link's radius from every obstacle's bounding sphere at 1 cm steps
(:func:`~cfsr_gym.envs.task.detour_witness`). Its episodes get time in proportion to the start distance
(:func:`~cfsr_gym.envs.task.episode_limit`: 600 steps up to 0.45 m, ``600 d0 / 0.45`` beyond, at most
1500; ``env.episode_limit``), the env truncating them itself. A reset that finds no such task in 200
draws raises a ValueError naming the seed and the limits to change.

``CFSR/ReachClutter-v0``: ``clutter_obstacles`` (4-8; draws that cannot place them all are redrawn, so
the smaller counts come up more often) obstacles of ``clutter_size`` (3-6 cm) round the straight approach
(:func:`~cfsr_gym.envs.task.sample_clutter`): the first a non-convex piece of debris (a bent bracket,
:func:`~cfsr_gym.envs.task.debris_mesh`), the others spheres and rotated boxes, each centred 20-80 % of the
way and off the straight EE line by its bounding radius + d_critical + the EE link's radius + 1-15 cm (the
EE point's straight path is the witness; the arm trailing behind it is not on it), with the wide starts of
the blocked family. Its observation has 8 obstacle slots of 5 floats (centre, bounding radius, shape code:
1 sphere, 2 box, 3 mesh): 110 floats for the paper robot; every other id keeps 3 slots of 4 (82).

``CFSR/RandomReachClient-v0``: the client (:mod:`cfsr_gym.client`) with the grasp point drawn on its +X face
under the array wing (``grasp_region``: ±15 cm across, 15 cm below to 5 cm above the face centre) and
outside the docking ring's annulus widened by the end effector (``grasp_avoid``: offsets 1-13 cm from the
face centre are redrawn), starts as wide as the blocked family's but from above the wing's plane
(``start_azimuth`` -150° to -30°), episodes scaled the same way; a draw whose grasp posture brings any body
but the end effector within 3 cm of the client is redrawn, so every task can be finished without touching it.

## Episode end
Terminates on success (``d < success_threshold`` (5 mm) and ``|r_e_dot| < success_speed`` (1 cm/s)),
on a collision (any contact except the end-effector on the grasp point), on a non-finite (diverged)
state or a base pitch beyond 80° (the Z-Y-X singularity is at 90°); the last two are penalised like a
collision and flagged ``info["is_nonfinite"]`` / ``info["is_singular"]``.

## Safety: the keep-out zone and the cost signal
Every info has ``info["keepout_breach"]`` (True if a body came within ``d_critical`` (0.1 m) of an obstacle at
any controller-rate state of the step; see ``inner_clearance``) and, after Safety-Gymnasium's convention,
``info["cost"]``: 1.0 if the step collided, entered a keep-out zone or diverged, else 0.0 (0.0 at reset). A
breach does not end the episode; the evaluation counts an episode with any breach as not a safe success.
Truncated by ``TimeLimit`` (600 steps = 60 s).

## Arguments
``gym.make(id, tracking="DT", goal_conditioned=False, randomize=False, paper_obstacle=False,
random_obstacles=0, obstacles=None, target_mesh=None, disturbance=None, mismatch=None, robustness="nominal",
success_threshold=0.005, success_speed=0.01, reward_weights=None, scenario=None, robot_params=None,
urdf_path=None, arm_urdf=None, ee_frame=None, package_dirs=(), mount=None, arm_q0=None, joint_limits="params",
collision_geometry="urdf", inner_dt=0.01, inner_clearance=True, controller_kwargs=None,
render_mode=None, render_size=(480, 480), **task_options)``; the ids set ``randomize``, ``paper_obstacle``,
``random_obstacles`` and task options (``cfsr_gym.envs.ENV_IDS``). ``task_options`` are the fields of
:class:`~cfsr_gym.envs.task.TaskConfig`, the knobs of the task generator: ``grasp_face_halfwidth``,
``base_position_noise``, ``base_attitude_noise`` (rad, at most 30°), ``joint_noise``, ``obstacle_radius``,
``blocked_obstacles``, ``blocking_size``, ``start_offset`` (ranges as pairs in m), ``start_azimuth`` (rad),
``grasp_region`` (y_lo, y_hi, z_lo, z_hi offsets on the face, m), ``grasp_avoid`` (an annulus of offsets
redrawn, m), ``clutter_obstacles`` (a count range) and ``clutter_size`` (m); an unknown name is a ValueError
listing them. ``obstacles`` is a list of obstacle specs
(:mod:`cfsr_gym.collision`) or dicts ``{"type": "sphere", "center": [...], "radius": r}`` / ``{"type": "box",
"center", "extents"}`` / ``{"type": "mesh", "path": file}``; ``target_mesh`` a mesh file (STL/OBJ/GLB)
replacing the 0.6 m cube (placed with its bounding-box centre at ``target_center``), or ``"cfsr_gym:client"``
for the shipped non-convex client (:mod:`cfsr_gym.client`, the id ``CFSR/ReachClient-v0``); ``disturbance`` a
:class:`~cfsr_gym.disturbance.Disturbance` or dict(s) ``{"type": "constant"|"sinusoidal"|"random", ...}``;
``mismatch`` a :class:`~cfsr_gym.disturbance.ModelMismatch` or a dict of its fields; ``robustness`` one of
the named conditions ``"nominal"`` (default, nothing added), ``"disturbed"`` (a constant plus a 0.3 Hz
sinusoidal wrench on the base and joints 1-2), ``"mismatch"`` (true base 10 % and every link 20 % heavier than
the controller's model), ``"payload"`` (an unknown 2 kg mass at the end effector)
(:data:`~cfsr_gym.disturbance.ROBUSTNESS_PRESETS`), added to ``disturbance`` and ``mismatch`` (disturbances
sum, relative mass errors and payloads add). ``urdf_path`` a robot of
your own (:class:`~cfsr_gym.dynamics.RobotModel`: a root link ``base``, n >= 1 revolute joints in one chain,
an ``ee`` frame; ``<mesh>`` collision elements become fcl BVHs, primitives stay exact): every size above
follows its n, the scalar joint limits of ``robot_params`` apply to each joint, and the compiled inner loop is
used for n = 6 only (other arms run the Python path, ~5x slower); ``arm_urdf`` (with ``ee_frame``) mounts a
standard arm from its own URDF on the base instead (:mod:`cfsr_gym.arms`: ``package_dirs`` for
``package://`` meshes, ``mount`` = ``(xyz, rpy)``, ``arm_q0`` the start angles, ``joint_limits="urdf"`` for
the URDF's velocity limits; not with ``urdf_path``); ``collision_geometry="mesh"`` tessellates every
primitive too (robot bodies, target, obstacles), for meshes everywhere. ``inner_clearance=True``
(the default) makes ``info["min_obstacle_clearance"]`` the minimum over the step's inner (controller-rate)
states as well as its end, so a keep-out zone entered between agent steps counts (the compiled loop
returns the inner configurations; a motion bound per body skips the states that cannot come closer, and
fcl is called only for the others; the value is exact wherever it lies below ``d_critical + 5 cm``,
``INNER_EXACT_BAND``); ``False`` measures at agent steps only.

## Version history
The changes to the spaces, reward and tasks of the ``-v0`` ids are in CHANGELOG.md.
* v0: initial release.
"""

from __future__ import annotations

import copy
import math
from typing import Any, NamedTuple

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from cfsr_gym.collision import (
    CollisionScene,
    Obstacle,
    load_mesh,
    parse_obstacles,
)
from cfsr_gym.disturbance import apply_robustness, parse_disturbance, parse_mismatch
from cfsr_gym.dynamics import RobotModel
from cfsr_gym.envs import task as task_mod
from cfsr_gym.envs.measure import CLEARANCE_CAP, Measurement, arm_rows, measure, observation
from cfsr_gym.envs.observation import ObservationLayout
from cfsr_gym.envs.reach_task import OBSTACLE_REDRAWS, START_MARGIN, TASK_DRAWS, Task  # noqa: F401
from cfsr_gym.envs.view import AGENT_DT, PlanningView
from cfsr_gym.params import RobotParams, ScenarioParams, parse_params, replace_checked
from cfsr_gym.simulation import TRACKING_MODES, ClosedLoop

#: Episodes end (as failures) beyond this base pitch (rad); Z-Y-X angles are singular at 90°.
SINGULAR_PITCH = np.radians(80.0)
#: ``target_mesh`` value naming the shipped client spacecraft (:mod:`cfsr_gym.client`).
SHIPPED_CLIENT = "cfsr_gym:client"


def _load_target_mesh(target_mesh: str | None):
    """The ``target_mesh`` argument's mesh (``SHIPPED_CLIENT``: the shipped client), or None (the cube)."""
    if target_mesh is None:
        return None
    if target_mesh == SHIPPED_CLIENT:
        from cfsr_gym.client import client_path

        target_mesh = str(client_path())
    return load_mesh(target_mesh)


#: The controller-rate obstacle clearance is computed exactly wherever it lies below d_critical + this (m);
#: above, the inner states are only bounded (they cannot breach), which keeps the check cheap far from them.
INNER_EXACT_BAND = 0.05


def _task_field(name: str, doc: str) -> property:
    """An env attribute that reads and sets field ``name`` of the env's task (the env's settings of old)."""
    return property(
        lambda self: getattr(self.task, name), lambda self, v: setattr(self.task, name, v), doc=doc
    )


def _measured(name: str, doc: str) -> property:
    """A read-only env attribute that reads field ``name`` of the env's current measurement."""
    return property(lambda self: getattr(self.measurement, name), doc=doc)


class _StepStatus(NamedTuple):
    """How one step ended (:meth:`CFSREnv._status`)."""

    finite: bool
    singular: bool
    failed: bool
    collided: bool
    success: bool
    d_a: float


class CFSREnv(gym.Env):
    """Controlled-floating space robot reach task (see the module docstring for the full reference)."""

    metadata = {"render_modes": ["rgb_array", "human"], "render_fps": 10}

    def __init__(
        self,
        tracking: str = "DT",
        goal_conditioned: bool = False,
        randomize: bool = False,
        paper_obstacle: bool = False,
        random_obstacles: int = 0,
        obstacles: list | None = None,
        target_mesh: str | None = None,
        disturbance: Any = None,
        mismatch: Any = None,
        robustness: str = "nominal",
        success_threshold: float = 0.005,
        success_speed: float = 0.01,
        reward_weights: dict | task_mod.RewardWeights | None = None,
        scenario: dict | ScenarioParams | None = None,
        robot_params: dict | RobotParams | None = None,
        urdf_path: str | None = None,
        arm_urdf: str | None = None,
        ee_frame: str | None = None,
        package_dirs: list[str] | tuple[str, ...] = (),
        mount: tuple | None = None,
        arm_q0: list[float] | tuple[float, ...] | None = None,
        joint_limits: str = "params",
        collision_geometry: str = "urdf",
        inner_dt: float = 0.01,
        inner_clearance: bool = True,
        controller_kwargs: dict | None = None,
        render_mode: str | None = None,
        render_size: tuple[int, int] = (480, 480),
        **task_options: Any,
    ) -> None:
        super().__init__()
        self._check_arguments(tracking, render_mode, success_threshold, success_speed)
        self.tracking = tracking
        self.goal_conditioned = bool(goal_conditioned)
        self.render_mode = render_mode
        self.render_size = tuple(int(x) for x in render_size)
        self.robot_params = parse_params(RobotParams, robot_params)
        self.scenario0 = self.scenario = parse_params(ScenarioParams, scenario)
        self.arm = None
        if arm_urdf is not None:
            urdf_path = self._mount_arm(
                urdf_path, arm_urdf, ee_frame, package_dirs, mount, arm_q0, joint_limits
            )
        elif ee_frame is not None or arm_q0 is not None:
            raise ValueError(
                "ee_frame and arm_q0 go with arm_urdf (a standard arm's own URDF); none was given"
            )
        weights = parse_params(task_mod.RewardWeights, reward_weights)
        cfg = task_mod.parse_task_config(
            randomize=randomize,
            paper_obstacle=paper_obstacle,
            random_obstacles=int(random_obstacles),
            **task_options,
        )
        user_obstacles = parse_obstacles(obstacles)
        self._slots = task_mod.obstacle_slots(cfg)
        n_obs = len(user_obstacles) + cfg.random_obstacles + cfg.blocked_obstacles + int(paper_obstacle)
        n_obs += cfg.clutter_obstacles[1]
        if n_obs > self._slots:
            raise ValueError(
                f"at most {self._slots} obstacles in total (the observation has {self._slots} obstacle slots)"
            )
        self.episode_limit: int | None = None
        target = _load_target_mesh(target_mesh)
        self.urdf_path = urdf_path
        self.collision_geometry = collision_geometry
        self.inner_dt = float(inner_dt)
        if not isinstance(inner_clearance, (bool, np.bool_)):
            raise ValueError(f"inner_clearance must be True or False, got {inner_clearance!r}")
        self.inner_clearance = bool(inner_clearance)
        self._inner_min = math.inf
        nominal = RobotModel(self.robot_params, urdf_path, collision_geometry=collision_geometry)
        self.robustness = robustness
        dist, mm = apply_robustness(
            robustness, parse_disturbance(disturbance), parse_mismatch(mismatch), nominal.nq
        )
        self.sim = ClosedLoop(
            tracking=tracking,
            nominal=nominal,
            mismatch=mm,
            disturbance=dist,
            agent_dt=AGENT_DT,
            inner_dt=self.inner_dt,
            controller_kwargs=controller_kwargs,
        )
        self._setup_robot()
        #: What the robot is asked to do: sampling, reward, success (:class:`~cfsr_gym.envs.reach_task.Task`).
        self.task = Task(
            self.plant, self.scenario0, cfg, weights, success_threshold, success_speed, user_obstacles,
            target_mesh=target, primitive_objects=collision_geometry != "mesh",
        )  # fmt: skip
        self.action_space = spaces.Box(-1.0, 1.0, (self.nq,), dtype=np.float32)
        self.observation_space = self._make_observation_space()
        self._renderer = None
        self.scene: CollisionScene | None = None
        self.obstacles: list[Obstacle] = []
        self._reset_state(
            self.scenario0.q0_for(self.n_joints),
            np.array(self.scenario0.grasp_point),
            list(user_obstacles),
        )
        if self.collision.is_collision and not randomize:
            hint = " or give the arm another start, arm_q0=[...] (rad)" if self.arm is not None else ""
            raise ValueError(
                f"the start configuration is in collision ({self.collision.pairs}); move the obstacles or "
                f"the target away from the robot{hint}"
            )

    def _mount_arm(self, urdf_path, arm_urdf, ee_frame, package_dirs, mount, arm_q0, joint_limits) -> str:
        """A standard arm's own URDF on the spacecraft base (:mod:`cfsr_gym.arms`): the combined URDF's path;
        sets the limits it brings and its start angles."""
        from cfsr_gym.arms import arm_robot_params, mount_arm

        if urdf_path is not None:
            raise ValueError(
                "give urdf_path (a whole robot: base and arm) or arm_urdf (an arm to mount on the base), "
                "not both"
            )
        if not ee_frame:
            raise ValueError("arm_urdf needs ee_frame, the link whose origin is the end-effector point")
        self.arm = mount_arm(arm_urdf, ee_frame, package_dirs, mount, self.robot_params)
        self.robot_params = arm_robot_params(self.robot_params, self.arm, joint_limits)
        if arm_q0 is not None:
            q0 = np.asarray(arm_q0, dtype=float).reshape(-1)
            if len(q0) != self.arm.n_joints or not np.all(np.isfinite(q0)):
                raise ValueError(
                    f"arm_q0 must hold {self.arm.n_joints} finite angles (rad), one per joint of "
                    f"{', '.join(self.arm.joints)}; got {arm_q0!r}"
                )
            self.scenario0 = self.scenario = replace_checked(self.scenario0, joint_angles=tuple(q0))
        return str(self.arm.path)

    def _check_arguments(self, tracking, render_mode, success_threshold, success_speed) -> None:
        if tracking not in TRACKING_MODES:
            raise ValueError(f"tracking must be one of {TRACKING_MODES}, got {tracking!r}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']} or None")
        for name, val in (("success_threshold", success_threshold), ("success_speed", success_speed)):
            if not (isinstance(val, (int, float)) and math.isfinite(val) and val > 0):
                raise ValueError(f"{name} must be a finite number > 0, got {val!r}")

    def _setup_robot(self) -> None:
        """The robot's sizes and fixed geometry, read from the closed loop's plant."""
        self.plant = self.sim.plant
        #: Arm joints n and generalized coordinates nq = 6 + n of the robot (12 for the paper robot).
        self.n_joints, self.nq = self.plant.n_joints, self.plant.nq
        self.scenario0.q0_for(self.n_joints)  # a wrong number of joint_angles is a ValueError here
        self.layout = ObservationLayout.for_robot(
            self.plant, max_obstacles=self._slots, shape_codes=self._slots > task_mod.DEFAULT_SLOTS
        )
        # rows of the arm bodies in the scene's self-clearance (all but the base)
        self._arm_rows = arm_rows(self.plant)
        self.velocity_limits = self.robot_params.velocity_limits_for(self.n_joints)

    # ------------------------------------------------------------------------------------ the task's settings
    reward_weights = _task_field("weights", "The task's reward weights.")
    task_config = _task_field("config", "The task generator's configuration.")
    success_threshold = _task_field("success_threshold", "Success distance (m).")
    success_speed = _task_field("success_speed", "Success EE speed ceiling (m/s).")
    user_obstacles = _task_field("user_obstacles", "The user's obstacles (of every episode).")

    # ------------------------------------------------------------------------------------ measured state
    #: The derived state at the plant's current state (:class:`~cfsr_gym.envs.measure.Measurement`),
    #: updated after every reset and step; the attributes below read it.
    measurement: Measurement
    ee = _measured("ee", "End-effector point r_e (m).")
    ee_vel = _measured("ee_vel", "End-effector velocity (m/s).")
    manipulability = _measured("manipulability", "Manipulability M (paper eq. 3).")
    collision = _measured("collision", "The scene's collision report.")
    clearance_obstacles = _measured("clearance_obstacles", "Per-body clearance to the obstacles (m).")
    clearance = _measured("clearance", "Per-body clearance to obstacles and target (m).")
    min_clearance = _measured("min_clearance", "Smallest body clearance to obstacles and target (m).")
    self_clearance = _measured("self_clearance", "Per-body clearance to the robot's other bodies (m).")
    ee_clearance = _measured("ee_clearance", "EE body to target distance (m).")
    d = _measured("d", "Distance to the goal (m).")
    approach_vec = _measured("approach_vec", "r_a - r_e to the approach aim point (m).")
    d_approach = _measured("d_approach", "Capped distance to the approach aim point (m).")
    segment = _measured("segment", "Segment of paper Table 1.")

    # ------------------------------------------------------------------------------------ spaces
    @property
    def dt(self) -> float:
        """Agent step (s)."""
        return self.sim.agent_dt

    def _make_observation_space(self) -> spaces.Space:
        low, high = self._observation_bounds()
        flat = spaces.Box(low, high, dtype=np.float32)
        if not self.goal_conditioned:
            return flat
        gb = np.full(3, 10.0, dtype=np.float32)
        return spaces.Dict(
            {
                "observation": flat,
                "achieved_goal": spaces.Box(-gb, gb, dtype=np.float32),
                "desired_goal": spaces.Box(-gb, gb, dtype=np.float32),
            }
        )

    def _observation_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        sl = self.layout.slices
        lo = np.full(self.layout.size, -10.0, dtype=np.float32)
        hi = np.full(self.layout.size, 10.0, dtype=np.float32)
        lo[sl["q"]][3:] = -2 * np.pi
        hi[sl["q"]][3:] = 2 * np.pi
        for name, a, b in (
            ("qdot", -1.0, 1.0),
            ("ee_vel", -1.0, 1.0),
            ("distance", 0.0, 20.0),
            ("manipulability", 0.0, 10.0),
            ("clearance", 0.0, CLEARANCE_CAP),
            ("self_clearance", 0.0, CLEARANCE_CAP),
            ("ee_clearance", 0.0, CLEARANCE_CAP),
            ("approach_dir", -1.0, 1.0),
            ("fuel", 0.0, self.robot_params.fuel_mass),
            ("segment", 0.0, 2.0),
            ("last_action", -1.0, 1.0),
        ):
            lo[sl[name]], hi[sl[name]] = a, b
        obs_lo = lo[sl["obstacles"]].reshape(-1, self.layout.slot_width)
        obs_hi = hi[sl["obstacles"]].reshape(-1, self.layout.slot_width)
        obs_lo[:, 3], obs_hi[:, 3] = 0.0, 1.0
        if self.layout.shape_codes:
            obs_lo[:, 4], obs_hi[:, 4] = 0.0, 3.0
        lo[sl["obstacles"]], hi[sl["obstacles"]] = obs_lo.ravel(), obs_hi.ravel()
        return lo, hi

    # ------------------------------------------------------------------------------------ episode setup
    def _reset_state(
        self, q0: np.ndarray, goal: np.ndarray, obstacles: list[Obstacle], scene=None, seed: int | None = None
    ) -> None:
        """Start an episode at ``q0`` towards ``goal`` among ``obstacles`` (``scene``: their collision
        scene, built here when None; ``seed``: the closed loop's disturbance seed)."""
        self.scenario = replace_checked(self.scenario0, grasp_point=tuple(float(x) for x in goal))
        self.goal = np.asarray(goal, dtype=float)
        self.obstacles = obstacles
        self.scene = scene if scene is not None else self.task.scene_for(self.goal, obstacles)
        self.sim.reset(q0, seed=seed)
        self.last_action = np.zeros(self.nq)
        self.steps = 0
        self._inner_min = math.inf
        self._update_geometry()
        self.d_prev = self.d_approach

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        rng = self.np_random
        draw = self.task.draw(rng, fast=self.sim._fast, seed=seed)
        self._reset_state(draw.q0, draw.goal, draw.obstacles, draw.scene, seed=int(rng.integers(2**31)))
        self.episode_limit = self.task.episode_limit(self.d)
        obs = self._get_obs()
        info = self._get_info(collided=False, success=False)
        info["keepout_breach"], info["cost"] = False, 0.0  # the sampler starts clear of every keep-out zone
        if self.render_mode == "human":
            self.render()
        return obs, info

    # ------------------------------------------------------------------------------------ geometry
    def _update_geometry(self) -> None:
        """Measure the plant at its current state in the episode's scene (:func:`measure`)."""
        self.measurement = measure(
            self.plant, self.scene, self.sim.q, self.sim.v, self.goal, self.scenario,
            self.reward_weights.d_cap, fast=self.sim._fast,
        )  # fmt: skip

    def _get_obs(self):
        flat = observation(
            self.layout, self.measurement, self.sim.q, self.sim.v, self.goal, self.obstacles,
            self.sim.fuel_remaining, self.last_action, self._arm_rows,
        )  # fmt: skip
        space = self.observation_space["observation"] if self.goal_conditioned else self.observation_space
        flat = np.minimum(np.maximum(flat, space.low, out=flat), space.high, out=flat)  # np.clip, unwrapped
        if self.goal_conditioned:
            return {
                "observation": flat,
                "achieved_goal": self.ee.astype(np.float32),
                "desired_goal": self.goal.astype(np.float32),
            }
        return flat

    def _get_info(self, collided: bool, success: bool, result=None, terms=None) -> dict:
        info = {
            "is_success": bool(success),
            "is_collision": bool(collided),
            "d": self.d,
            "fuel_used": self.sim.fuel_used,
            "min_clearance": self.min_clearance,
            "min_obstacle_clearance": (
                min(self.measurement.min_obstacle_clearance, self._inner_min) if self.obstacles else math.inf
            ),
            "clearance": self.clearance.copy(),
            "self_clearance": self.self_clearance.copy(),
            "d_approach": self.d_approach,
            "segment": int(self.segment),
            "manipulability": self.manipulability,
            "ee_speed": self.measurement.ee_speed,
            "colliding_pairs": list(self.collision.pairs),
        }
        if result is not None:
            info.update(
                fuel_step=result.fuel_used_step,
                tau=result.tau,
                effort=result.effort,
                effort_max=result.effort_max,
                coupling_wrench=result.coupling_wrench,
                coupling_velocity=result.coupling_velocity,
                base_mass_estimate=result.base_mass_estimate,
                tracking_error=result.tracking_error,
                n_limit_violations=self._n_lim,
            )
        for name, value in (terms or {}).items():
            info[f"reward_{name}"] = value
        return info

    # ------------------------------------------------------------------------------------ step
    def _check_action(self, action) -> np.ndarray:
        a = np.asarray(action, dtype=np.float64)
        nq = self.nq
        if a.shape != (nq,):
            if a.size == nq and a.ndim == 2 and a.shape[0] == 1:
                a = a[0]
            else:
                raise ValueError(
                    f"action must have shape ({nq},) (6 base + {self.n_joints} joint velocities), "
                    f"got {a.shape}"
                )
        if not np.isfinite(a).all():
            raise ValueError(f"action contains NaN or inf: {a}")
        return np.minimum(np.maximum(a, -1.0), 1.0)  # np.clip for finite values, without its wrapper

    def _inner_clearance(self, result) -> float:
        """Smallest body-obstacle distance over the step's inner (controller-rate) states before its end
        (``inf`` without obstacles, with ``inner_clearance=False`` or after a divergence); exact wherever
        it is below ``d_critical + INNER_EXACT_BAND`` (CollisionScene.obstacle_clearance_between)."""
        if not (self.inner_clearance and self.obstacles) or result is None or result.inner_q is None:
            return math.inf
        q = result.inner_q[:-1]  # the last one is the end state, which _update_geometry measures
        if not len(q) or not np.isfinite(q).all():
            return math.inf
        fast = self.sim._fast
        if fast is not None and self.scene.body_names == self.plant.body_names:
            # kinematics(q_k, 0) of every inner state in one compiled call (the same placements)
            T = fast.kinematics_batch(q, np.zeros(self.nq))[:, 7:].reshape(len(q), -1, 4, 4)
        else:
            fk = self.task.kinematics().forward(q).body_placements
            T = np.stack([fk[n] for n in self.scene.body_names], axis=1)
        band = self.scenario.d_critical + INNER_EXACT_BAND
        return self.scene.obstacle_clearance_between(T, self.clearance_obstacles, exact_below=band)

    def step(self, action):
        a = self._check_action(action)
        result, a_change = self._advance(a)
        st = self._status(result)
        terms = self._reward_terms(a, a_change, result, st)
        obs = self._get_obs()
        if self.goal_conditioned:
            terms.update(self._goal_terms(obs), progress=0.0)
        self.d_prev = st.d_a
        terminated = bool(st.success or st.collided or st.failed)
        limit = self.episode_limit
        truncated = bool(limit is not None and self.steps >= limit and not terminated)
        info = self._step_info(st, result, terms)
        if self.goal_conditioned:
            reward = float(self.goal_reward(obs["achieved_goal"], obs["desired_goal"], info))
        else:
            reward = float(sum(terms.values()))
        if self.render_mode == "human":
            self.render()
        return obs, reward, terminated, truncated, info

    def _advance(self, a: np.ndarray):
        """The closed loop's agent step for the normalised action ``a`` (None where it diverged) and the
        action's change from the previous one."""
        try:
            result = self.sim.step(a * self.velocity_limits)
        except FloatingPointError:  # the closed loop diverged: a non-finite state ends the episode
            result = None
        a_change = a - self.last_action
        self.last_action = a
        self.steps += 1
        return result, a_change

    def _status(self, result) -> _StepStatus:
        """How the step ended: the geometry updated at the new state, then divergence, the Euler
        singularity, collision and success."""
        finite = result is not None and bool(np.isfinite(self.sim.q).all() and np.isfinite(self.sim.v).all())
        # Z-Y-X Euler angles are singular at a pitch of ±90°: stop well before (the limit is ±30°).
        singular = finite and abs(self.sim.q[4]) > SINGULAR_PITCH
        if finite:
            self._update_geometry()
        self._inner_min = self._inner_clearance(result) if finite else math.inf
        collided = finite and self.collision.is_collision
        success = finite and not collided and self.task.success(self.measurement)
        # A diverged or singular state is penalised like a collision (so it is no escape route).
        d_a = self.d_approach if finite else self.task.weights.d_cap
        return _StepStatus(finite, bool(singular), not finite or singular, collided, success, d_a)

    def _reward_terms(self, a: np.ndarray, a_change: np.ndarray, result, st: _StepStatus) -> dict:
        """The step's reward terms (:meth:`Task.reward_terms`)."""
        # counted once per step, for the reward and for info (a non-finite q violates no limit either)
        n_lim = self._n_lim = task_mod.limit_violations(self.sim.q, self.robot_params) if st.finite else 0
        fuel_step = result.fuel_used_step if result is not None else 0.0
        m = self.measurement if st.finite else None
        failed = st.collided or st.failed
        return self.task.reward_terms(m, self.d_prev, fuel_step, failed, st.success, n_lim, a, a_change)

    def _goal_terms(self, obs: dict) -> dict:
        """The goal terms exactly as compute_reward sees them (float32 goals), so that
        reward == compute_reward(achieved_goal, desired_goal, info) bit for bit."""
        goal_vec = obs["desired_goal"].astype(float) - obs["achieved_goal"]
        return {k: float(v) for k, v in self.task.goal_terms(goal_vec).items()}

    def _step_info(self, st: _StepStatus, result, terms: dict) -> dict:
        info = self._get_info(st.collided, st.success, result, terms)
        info["is_nonfinite"] = not st.finite
        info["is_singular"] = st.singular
        info["keepout_breach"] = bool(info["min_obstacle_clearance"] < self.scenario.d_critical)
        info["cost"] = 1.0 if (st.collided or st.failed or info["keepout_breach"]) else 0.0
        return info

    def goal_reward(self, achieved_goal, desired_goal, info) -> np.ndarray:
        """Vectorised reward for (relabelled) goals (:meth:`Task.goal_reward`)."""
        return self.task.goal_reward(achieved_goal, desired_goal, info)

    # ------------------------------------------------------------------------------------ planning / render
    def planning_view(self) -> PlanningView:
        """A copy of what a planner may use: nominal model, scene, scenario (design §8)."""
        return PlanningView(
            robot_params=self.robot_params,
            scenario=self.scenario,
            nominal=self.sim.nominal.copy(),
            scene=copy.deepcopy(self.scene),
            obstacles=list(self.obstacles),
            layout=self.layout,
            agent_dt=self.dt,
            tracking=self.tracking,
            velocity_limits=self.velocity_limits.copy(),
        )

    def render(self):
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode='rgb_array'.")
            return None
        from cfsr_gym.envs.shaded import make_renderer

        if self._renderer is None:
            self._renderer = make_renderer(self.render_size, human=self.render_mode == "human")
        frame = self._renderer.draw(self)
        return frame if self.render_mode == "rgb_array" else None

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def __getstate__(self):
        state = self.__dict__.copy()
        state["_renderer"] = None
        return state


class CFSRGoalEnv(CFSREnv):
    """Goal-conditioned variant (``Dict`` observation) with HER's vectorised ``compute_reward``.

    A separate class because SB3 treats any env that defines ``compute_reward`` as a goal env.
    """

    def compute_reward(self, achieved_goal, desired_goal, info) -> np.ndarray:
        return self.goal_reward(achieved_goal, desired_goal, info)


def make_cfsr_env(goal_conditioned: bool = False, **kwargs) -> CFSREnv:
    """Registry entry point: the flat env, or :class:`CFSRGoalEnv` with ``goal_conditioned=True``."""
    cls = CFSRGoalEnv if goal_conditioned else CFSREnv
    return cls(goal_conditioned=goal_conditioned, **kwargs)
