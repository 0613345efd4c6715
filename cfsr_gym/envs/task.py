"""The reach task: goal and obstacle sampling, segments, reward terms and success (panda-gym's Task role).

Reward (our choice; every term is reported as ``info["reward_<term>"]`` and they sum to the reward).
The shaping distance is the *approach distance* ``d_a = min(||r_a - r_e||, d_cap)`` to the aim point
``r_a = r_ef - e_p min(standoff, standoff_gain * lateral)`` (:func:`approach_vector`): while the
end-effector is off the approach axis the aim point stands in front of the grasp face, so the shaping
prefers lining up with e_p and then coming in (a straight line to r_ef brushes the face; see
``shared/notes/rl-probe.md``); once lined up ``d_a = d``. Success is judged on the true d.

==============  =========================================================================
term            formula (per agent step)
==============  =========================================================================
distance        ``-w_distance * d_a``                    (m, after the step; in [-w_d d_cap, 0])
precision       ``-w_precision * (1 - exp(-d_a / precision_scale))`` (in [-w_p, 0]: a steep
                pull within a few cm, where -d_a is nearly flat, so the policy settles on the goal)
progress        ``w_progress * (d_a_prev - d_a)``        (potential difference; sums to
                                                          ``w_progress (d_a(0) - d_a(T))``)
fuel            ``-w_fuel * fuel_step``                  (kg burnt in this step)
collision       ``-w_collision`` on a collision, divergence or singular-attitude step, else 0
limits          ``-w_limits * n_violations``              (joints beyond ±170°, base attitude
                                                          beyond ±30°)
proximity       ``-w_proximity * p_self``, ``p_self = max_bodies relu(1 - c_self / self_margin)`` in
                [0, 1] (c_self: the body's self-clearance): a dense warning before a self-contact
keepout         ``-w_keepout * p_keep``, ``p_keep = max_bodies relu(1 - c_obs / d_critical)`` in [0, 1]
                (c_obs: the body's clearance to the obstacles): inside a keep-out zone; a term of its
                own, so that being close to itself never hides an obstacle breach
joints          ``-w_joints * mean(a_joints^2)``          (normalised joint commands; keeps the
                                                          arm from drifting into itself)
action_rate     ``-w_action_rate * mean((a - a_prev)^2)`` (all 6 + n normalised commands, a_prev = 0 at
                                                          reset; in [-4 w, 0]: a chattering command
                                                          saturates the thrusters and never holds station)
success         ``+w_success`` on the success step, else 0
==============  =========================================================================

**Collision is never an escape.** Every step that does not end the episode earns at least
``-R_lo`` with ``R_lo = w_distance d_cap + w_precision + w_fuel m_max + w_limits n_max + w_proximity
+ w_keepout + w_joints + 4 w_action_rate``
(``m_max`` the fuel of one agent step at full thrust on every axis, ``n_max`` = joints + 3 base angles;
the progress term aside, which telescopes), so staying alive
forever without progress is worth at least ``-R_lo / (1 - γ)``. A step that ends in a collision earns
at most ``w_progress d_cap - w_collision`` (every other term is <= 0, progress is at most
``w_progress d_cap`` because ``d_a`` is capped) and nothing after it. Hence ending by a collision is
never worth more than staying alive without progress when

    w_collision >= w_progress d_cap + R_lo / (1 - γ),
    i.e.  γ <= γ_max = 1 - R_lo / (w_collision - w_progress d_cap).

:func:`max_safe_discount` returns γ_max (0.9906 for the default weights and robot); the shipped
hyperparameters use γ <= 0.99 (a test checks every file and the inequality on the real env).

**...also for the reward PPO trains on.** VecNormalize divides rewards by a running return std, which
scales both sides of the inequality alike, but it also *clips* them (``clip_reward``, 10 by default), which
can cut the collision penalty below the bound. The shipped PPO files therefore set ``clip_reward`` to
infinity (tests/test_rl_task.py runs the inequality through VecNormalize). Success
ends the episode too, and since every alive step is worth <= 0 and the bonus is >= 0, arriving is never
worse than hovering.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, fields
from typing import Any

import numpy as np
import trimesh

from cfsr_gym.collision import BoxObstacle, MeshObstacle, Obstacle, SphereObstacle
from cfsr_gym.params import RobotParams, ScenarioParams, check_positive

#: The paper-scenario obstacle of ``CFSR/ReachObstacle-v0``: a 2 cm-radius sphere beside the straight
#: end-effector path from r_e(0) = [0.658, 0, 0.75] to r_ef = [0.5, 0, 0.5]. The straight path brings
#: link 5's surface to ~0.08 m of it (inside the 0.1 m keep-out zone), while the start (~0.155 m) and a
#: straight-in goal pose (~0.13 m) are outside it.
PAPER_OBSTACLE = SphereObstacle(center=(0.56, 0.14, 0.62), radius=0.02, name="obstacle0")


#: Approach aim point (shared by the reward, the observation and the greedy agent): at most this far (m)
#: in front of the grasp point along -e_p ...
APPROACH_STANDOFF = 0.08
#: ... and this many metres of standoff per metre of lateral error (1).
APPROACH_STANDOFF_GAIN = 3.0


@dataclass(frozen=True)
class RewardWeights:
    """Weights of the reward terms and the shaping cap (module docstring). Our choice."""

    distance: float = 1.0
    precision: float = 1.0
    """The steep pull within a few cm that lets PPO settle on the goal (docs/choices.md); 0 = off."""
    progress: float = 10.0
    fuel: float = 10.0
    collision: float = 400.0
    limits: float = 0.05
    proximity: float = 0.5
    """Weight of the self-proximity term (bodies of the robot closer than ``self_margin`` to each other)."""
    keepout: float = 0.5
    """Weight of the keep-out term (a body inside an obstacle's keep-out zone, d_critical); its own term, so
    that a close self-clearance never hides an obstacle breach (nor the reverse)."""
    joints: float = 0.2
    action_rate: float = 0.0
    success: float = 50.0
    d_cap: float = 1.0
    """Cap of the shaping distance d_a (m): bounds every alive step's reward from below."""
    self_margin: float = 0.05
    """Self-clearance (m) below which the proximity term starts (the start pose has ~0.06 m)."""
    precision_scale: float = 0.02
    """Length (m) of the precision term's exponential."""
    precision_target: str = "approach"
    """Distance the precision term uses: ``"approach"`` (d_a, to the aim point) or ``"goal"`` (d, to r_ef)."""

    def __post_init__(self) -> None:
        check_positive(self, *(f.name for f in fields(self) if f.name not in SHAPE_FIELDS), allow_zero=True)
        check_positive(self, *SHAPE_FIELDS[:-1])
        if self.precision_target not in ("approach", "goal"):
            raise ValueError(
                f"RewardWeights.precision_target must be 'approach' or 'goal', got {self.precision_target!r}"
            )

    @property
    def terms(self) -> tuple[str, ...]:
        """Names of the reward terms (``info["reward_<term>"]``)."""
        return tuple(f.name for f in fields(self) if f.name not in SHAPE_FIELDS)


#: Terms that do not depend on the goal: HER's relabelled reward takes them from ``info``.
GOAL_FREE_TERMS = ("fuel", "collision", "limits", "proximity", "keepout", "joints", "action_rate")
#: RewardWeights fields that shape a term rather than weigh one.
SHAPE_FIELDS = ("d_cap", "self_margin", "precision_scale", "precision_target")


def alive_reward_floor(
    weights: RewardWeights, robot: RobotParams, agent_dt: float, n_joints: int | None = None
) -> float:
    """``R_lo``: no step that leaves the episode running earns less than ``-R_lo`` (module docstring);
    ``n_joints`` the arm's joints (default: the paper robot's six)."""
    from cfsr_gym.fuel import fuel_rate

    n_joints = len(robot.joint_axes) if n_joints is None else int(n_joints)
    m_max = agent_dt * fuel_rate(
        np.full(3, robot.max_base_force),
        np.full(3, robot.max_base_torque),
        robot.isp,
        robot.thruster_lever_arm,
    )
    return (
        weights.distance * weights.d_cap
        + weights.precision
        + weights.fuel * m_max
        + weights.limits * (n_joints + 3)
        + weights.proximity
        + weights.keepout
        + weights.joints
        + 4.0 * weights.action_rate
    )


def self_proximity(self_clearance: np.ndarray, self_margin: float) -> float:
    """``p_self`` of the self-proximity term: 0 while every body keeps ``self_margin`` from the others,
    rising linearly to 1 at contact (module docstring)."""
    return _linear_proximity(self_clearance, self_margin)


def keepout_proximity(obstacle_clearance: np.ndarray, d_critical: float) -> float:
    """``p_keep`` of the keep-out term: 0 while every body keeps ``d_critical`` from every obstacle, rising
    linearly to 1 at contact (module docstring)."""
    return _linear_proximity(obstacle_clearance, d_critical)


def _linear_proximity(clearance: np.ndarray, scale: float) -> float:
    """max over the clearances c of max(0, 1 - c / scale) (0 without any; NaN if one is NaN): for a positive
    finite scale, the term at the smallest clearance, since 1 - c / scale falls with c (also in floating
    point); any other scale (an array of them included) element by element."""
    c = np.asarray(clearance, dtype=float)
    if not (isinstance(scale, (float, int)) and 0.0 < scale < math.inf):  # else the term element by element
        return float(np.maximum(0.0, 1.0 - c / scale).max(initial=0.0))
    if not c.size:
        return 0.0
    m = float(c.min())
    if m != m:
        return math.nan
    p = 1.0 - m / scale
    return p if p > 0.0 else 0.0


def max_safe_discount(
    weights: RewardWeights, robot: RobotParams, agent_dt: float = 0.1, n_joints: int | None = None
) -> float:
    """γ_max: for every discount γ <= γ_max, ending an episode by a collision is worth no more than
    staying alive without progress (module docstring). 0 if no discount qualifies. ``n_joints``: the
    arm's joints (default: the paper robot's six; each joint is one more possible limit violation)."""
    margin = weights.collision - weights.progress * weights.d_cap
    r_lo = alive_reward_floor(weights, robot, agent_dt, n_joints)
    if margin <= r_lo:
        return 0.0
    return 1.0 - r_lo / margin


def approach_vector(
    goal_vec: np.ndarray,
    e_p: np.ndarray,
    standoff: float = APPROACH_STANDOFF,
    standoff_gain: float = APPROACH_STANDOFF_GAIN,
) -> np.ndarray:
    """``r_a - r_e`` for ``goal_vec = r_d = r_ef - r_e`` (vectorised over leading axes), where
    ``r_a = r_ef - e_p min(standoff, standoff_gain * lateral)`` and ``lateral = |r_d - (r_d·e_p) e_p|``.

    The aim point stands in front of the grasp face while the EE is off the approach axis, and
    slides onto r_ef as the EE lines up, so the path it traces arrives along e_p.
    """
    r_d = np.asarray(goal_vec, dtype=float)
    e = np.asarray(e_p, dtype=float)
    if r_d.ndim == 1:  # one vector (the env's step): the same arithmetic without the broadcasting
        off = r_d - float(r_d @ e) * e
        return r_d - min(standoff, standoff_gain * math.sqrt(float(off @ off))) * e
    axial = r_d @ e
    lateral = np.linalg.norm(r_d - axial[..., None] * e, axis=-1)
    return r_d - np.minimum(standoff, standoff_gain * lateral)[..., None] * e


#: Softening length (m) of :func:`approach_direction`.
APPROACH_DIR_SOFTENING = 0.005


def approach_direction(approach_vec: np.ndarray, softening: float = APPROACH_DIR_SOFTENING) -> np.ndarray:
    """``v / (|v| + softening)`` for ``v = r_a - r_e`` (vectorised): a unit-like direction to the aim point
    that stays smooth at the aim point (norm ``|v| / (|v| + softening)`` < 1). A policy reading metres
    through observation normalisation sees a 1 cm error as a tiny number; this field shows it as ~0.7."""
    v = np.asarray(approach_vec, dtype=float)
    if v.shape == (3,):  # one vector (the env's step): norm's own sequential sum of squares, in Python
        x, y, z = v.tolist()
        return v / (math.sqrt(x * x + y * y + z * z) + softening)
    return v / (np.linalg.norm(v, axis=-1, keepdims=True) + softening)


def approach_distance(goal_vec: np.ndarray, e_p: np.ndarray, d_cap: float) -> np.ndarray:
    """The capped shaping distance ``d_a = min(|approach_vector|, d_cap)`` (m), vectorised."""
    return np.minimum(np.linalg.norm(approach_vector(goal_vec, e_p), axis=-1), d_cap)


#: Obstacle slots of the observation: the default ids' 3 (4 floats each: 82 in all for the paper robot)
#: and the clutter family's 8 (5 floats each, with a shape code).
DEFAULT_SLOTS = 3
CLUTTER_SLOTS = 8
#: Shape codes of the clutter observation's slots (0: empty).
SHAPE_CODES = {"SphereObstacle": 1.0, "BoxObstacle": 2.0, "MeshObstacle": 3.0}


def shape_code(obstacle: Obstacle) -> float:
    """The observation's shape code of an obstacle: 1 sphere, 2 box, 3 mesh."""
    return SHAPE_CODES[type(obstacle).__name__]


def encode_obstacle_slots(obstacles, max_obstacles: int, slot_width: int) -> np.ndarray:
    """The observation's obstacle slots (max_obstacles, slot_width): each obstacle's bounding-sphere centre
    and radius (and, with 5 columns, its :func:`shape_code`), zeros for empty slots (the one encoding: the
    env's observation and the planner's rollout use it)."""
    slots = np.zeros((max_obstacles, slot_width))
    for k, ob in enumerate(list(obstacles)[:max_obstacles]):
        slots[k, :3], slots[k, 3] = ob.bounding_sphere()
        if slot_width > 4:
            slots[k, 4] = shape_code(ob)
    return slots


@dataclass(frozen=True)
class TaskConfig:
    """How episodes are drawn. ``randomize`` samples the grasp point on the target's +X face and the
    initial pose; ``n_obstacles`` spheres are sampled near the straight approach (``random_obstacles``)
    or the paper obstacle is used (``paper_obstacle``)."""

    randomize: bool = False
    paper_obstacle: bool = False
    random_obstacles: int = 0
    grasp_face_halfwidth: float = 0.15
    """Grasp points are sampled within ±this (m) of the face centre in Y and Z."""
    base_position_noise: float = 0.05
    """Initial base position perturbation, uniform per axis (m)."""
    base_attitude_noise: float = math.radians(3.0)
    """Initial base attitude perturbation, uniform per angle (rad)."""
    joint_noise: float = math.radians(5.0)
    """Initial joint perturbation, uniform per joint (rad)."""
    obstacle_radius: tuple[float, float] = (0.02, 0.05)
    """Range of sampled obstacle radii (m)."""
    blocked_obstacles: int = 0
    """Up to this many obstacles (1 to it, uniformly) placed *across* the straight start-goal line, so the
    straight EE path enters their keep-out zones (:func:`sample_blocking_obstacles`)."""
    blocking_size: tuple[float, float] = (0.03, 0.06)
    """Range of a blocking sphere's radius and of half a blocking box's edges (m)."""
    start_offset: tuple[float, float] = (0.0, 0.0)
    """Extra start distance: the base is moved by a uniform draw in this range (m), back from the face
    and to a side (30-60 degrees off -e_p, any azimuth)."""
    start_azimuth: tuple[float, float] = (-math.pi, math.pi)
    """Range (rad) of the side offset's azimuth round the approach axis: 0 along ``e_p x Z``, -90° up
    (for the default e_p = -X: 0 is +Y, -90° is +Z, +90° is -Z)."""
    grasp_region: tuple[float, float, float, float] | None = None
    """``(y_lo, y_hi, z_lo, z_hi)``: offsets (m) of the grasp point from the face centre, instead of
    ±``grasp_face_halfwidth`` in both (the client family draws under its array wing)."""
    clutter_obstacles: tuple[int, int] = (0, 0)
    """``(lo, hi)``: a uniform number of clutter obstacles in this range is scattered round the straight
    approach (:func:`sample_clutter`): spheres, boxes and, first, one non-convex piece of debris."""
    clutter_size: tuple[float, float] = (0.03, 0.06)
    """Range of a clutter obstacle's size (m): a sphere's radius, half a box's edges, the debris arm."""
    grasp_avoid: tuple[float, float] = (0.0, 0.0)
    """``(r_in, r_out)``: grasp points whose offset from the face centre falls in this annulus (m) are
    redrawn (the client's docking ring plus the end effector's radius; (0, 0) = none)."""

    def __post_init__(self) -> None:
        for name in ("random_obstacles", "blocked_obstacles"):
            n = getattr(self, name)
            if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or not 0 <= n <= 3:
                raise ValueError(f"TaskConfig.{name} must be an integer in 0..3 (3 slots), got {n!r}")
        if self.paper_obstacle and (self.random_obstacles or self.blocked_obstacles):
            raise ValueError("choose either paper_obstacle or sampled obstacles, not both")
        lo, hi = self.clutter_obstacles
        if not all(isinstance(v, (int, np.integer)) and not isinstance(v, bool) for v in (lo, hi)) or not (
            0 <= lo <= hi <= CLUTTER_SLOTS
        ):
            raise ValueError(
                f"TaskConfig.clutter_obstacles must be integers 0 <= lo <= hi <= {CLUTTER_SLOTS} (the "
                f"clutter observation has {CLUTTER_SLOTS} slots), got {(lo, hi)!r}"
            )
        if hi and (self.random_obstacles or self.blocked_obstacles or self.paper_obstacle):
            raise ValueError("clutter_obstacles cannot be combined with other sampled or paper obstacles")
        for name in ("obstacle_radius", "blocking_size", "start_offset", "grasp_avoid", "clutter_size"):
            lo, hi = getattr(self, name)
            if not (math.isfinite(lo) and math.isfinite(hi) and 0 <= lo <= hi):
                raise ValueError(f"TaskConfig.{name} must be a range (lo, hi), 0 <= lo <= hi, got {(lo, hi)}")
        lo, hi = self.start_azimuth
        if not (math.isfinite(lo) and math.isfinite(hi) and -math.pi <= lo <= hi <= math.pi):
            raise ValueError(f"TaskConfig.start_azimuth must be (lo, hi) in [-pi, pi] rad, got {(lo, hi)}")
        if self.grasp_region is not None:
            r = tuple(self.grasp_region)
            if len(r) != 4 or not all(math.isfinite(v) for v in r) or r[0] > r[1] or r[2] > r[3]:
                raise ValueError(
                    f"TaskConfig.grasp_region must be (y_lo, y_hi, z_lo, z_hi) with lo <= hi, got {r!r}"
                )
        for name in ("grasp_face_halfwidth", "base_position_noise", "base_attitude_noise", "joint_noise"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"TaskConfig.{name} must be finite and >= 0, got {v!r}")
        if self.base_attitude_noise > math.radians(30):
            raise ValueError(
                f"TaskConfig.base_attitude_noise must be <= 30 degrees (the base attitude limit), got "
                f"{math.degrees(self.base_attitude_noise):.1f} degrees"
            )


def obstacle_slots(config: TaskConfig) -> int:
    """Obstacle slots of the observation for a task config: CLUTTER_SLOTS for the clutter family, else 3."""
    return CLUTTER_SLOTS if config.clutter_obstacles[1] > 0 else DEFAULT_SLOTS


def debris_mesh(size: float, rng: np.random.Generator) -> trimesh.Trimesh:
    """A non-convex piece of debris about ``size`` (m) across: a bent bracket, two plates at right angles
    (an L in section, ``size`` by ``2 size`` each, 0.3 ``size`` thick), randomly oriented, centred on its
    bounding box."""
    a, t = float(size), 0.3 * float(size)
    plate = trimesh.creation.box(extents=(2 * a, 2 * a, t))
    plate.apply_translation((0.0, 0.0, -a + t / 2))
    wall = trimesh.creation.box(extents=(t, 2 * a, 2 * a))
    wall.apply_translation((-a + t / 2, 0.0, 0.0))
    mesh = trimesh.util.concatenate([plate, wall])
    mesh.apply_transform(trimesh.transformations.random_rotation_matrix(rng.random(3)))
    mesh.apply_translation(-0.5 * (mesh.bounds[0] + mesh.bounds[1]))
    return mesh


def parse_task_config(**fields: Any) -> TaskConfig:
    """A :class:`TaskConfig` from gym.make kwargs (its field names); unknown names are a ValueError listing
    the env's task options."""
    valid = {f.name for f in dataclasses.fields(TaskConfig)}
    unknown = sorted(set(fields) - valid)
    if unknown:
        raise ValueError(
            f"unknown env argument(s) {unknown}: not a CFSREnv argument nor a task option "
            f"(TaskConfig fields: {sorted(valid)})"
        )
    if fields.get("grasp_region") is not None:
        val = fields["grasp_region"]
        if not (isinstance(val, (list, tuple)) and len(val) == 4):
            raise ValueError(f"grasp_region must be (y_lo, y_hi, z_lo, z_hi) in m, got {val!r}")
        fields["grasp_region"] = tuple(float(v) for v in val)
    if "clutter_obstacles" in fields:
        val = fields["clutter_obstacles"]
        if not (isinstance(val, (list, tuple)) and len(val) == 2):
            raise ValueError(f"clutter_obstacles must be a pair (lo, hi) of counts, got {val!r}")
        fields["clutter_obstacles"] = (val[0], val[1])
    pairs = (
        "obstacle_radius",
        "blocking_size",
        "start_offset",
        "grasp_avoid",
        "start_azimuth",
        "clutter_size",
    )
    for name in pairs:
        if name in fields:
            val = fields[name]
            if not (isinstance(val, (list, tuple)) and len(val) == 2):
                raise ValueError(f"{name} must be a pair (lo, hi) in m, got {val!r}")
            fields[name] = (float(val[0]), float(val[1]))
    return TaskConfig(**fields)


#: Episode limit of the task families with wider starts: 600 steps (60 s) for a start within
#: EPISODE_BASE_DISTANCE of the goal, proportionally more for farther ones, at most MAX_TASK_STEPS.
EPISODE_BASE_DISTANCE = 0.45
MAX_TASK_STEPS = 1500


def episode_limit(d0: float, base_steps: int = 600) -> int:
    """Agent steps an episode starting ``d0`` (m) from the goal gets (scaled start distance; see above)."""
    return int(min(max(base_steps, math.ceil(base_steps * d0 / EPISODE_BASE_DISTANCE)), MAX_TASK_STEPS))


@dataclass
class Episode:
    """One drawn task: initial configuration, grasp point, obstacles."""

    q0: np.ndarray
    grasp_point: np.ndarray
    obstacles: list[Obstacle]


#: Draws of a grasp offset outside ``grasp_avoid`` before giving up.
GRASP_DRAWS = 100


def _grasp_offset(config: TaskConfig, rng: np.random.Generator) -> np.ndarray:
    """(y, z) offset of the grasp point from the face centre (``grasp_region``, outside ``grasp_avoid``)."""
    h = config.grasp_face_halfwidth
    y_lo, y_hi, z_lo, z_hi = config.grasp_region if config.grasp_region is not None else (-h, h, -h, h)
    r_in, r_out = config.grasp_avoid
    for _ in range(GRASP_DRAWS):
        off = np.array([rng.uniform(y_lo, y_hi), rng.uniform(z_lo, z_hi)])
        if not r_in < float(np.linalg.norm(off)) < r_out:
            return off
    raise ValueError(
        f"no grasp point in {GRASP_DRAWS} draws: grasp_region {(y_lo, y_hi, z_lo, z_hi)} lies inside "
        f"grasp_avoid {config.grasp_avoid}; widen the region or narrow the annulus"
    )


def sample_episode(
    config: TaskConfig,
    scenario: ScenarioParams,
    rng: np.random.Generator,
    n_joints: int = 6,
) -> Episode:
    """Draw the grasp point and initial pose (before the collision-free check the env does) for an arm
    of ``n_joints`` joints (the paper robot's six by default)."""
    q0 = scenario.q0_for(n_joints)
    goal = np.array(scenario.grasp_point, dtype=float)
    if config.randomize:
        goal[1:] += _grasp_offset(config, rng)
        q0[:3] += goal - np.array(scenario.grasp_point)  # keep the same relative start
        q0[:3] += rng.uniform(-config.base_position_noise, config.base_position_noise, 3)
        q0[3:6] += rng.uniform(-config.base_attitude_noise, config.base_attitude_noise, 3)
        q0[6:] += rng.uniform(-config.joint_noise, config.joint_noise, n_joints)
        if config.start_offset[1] > 0:
            # back from the face and to a side: 30-60 degrees off the approach axis, any azimuth, so the
            # straight line to the goal crosses space the arm does not fill at the grasp
            e_p = np.asarray(scenario.approach_direction, dtype=float)
            u, v = perpendicular_frame(e_p)
            polar, azim = np.radians(rng.uniform(30.0, 60.0)), rng.uniform(*config.start_azimuth)
            side = np.cos(azim) * u + np.sin(azim) * v
            q0[:3] += rng.uniform(*config.start_offset) * (-np.cos(polar) * e_p + np.sin(polar) * side)
    obstacles: list[Obstacle] = []
    if config.paper_obstacle:
        obstacles.append(PAPER_OBSTACLE)
    return Episode(q0=q0, grasp_point=goal, obstacles=obstacles)


def sample_obstacle(
    config: TaskConfig,
    start_ee: np.ndarray,
    goal: np.ndarray,
    rng: np.random.Generator,
    index: int,
    scenario: ScenarioParams | None = None,
) -> SphereObstacle | None:
    """A sphere beside the straight start-goal segment (between 30 % and 70 % of the way, 6–15 cm off).

    Redrawn (up to 100 times) until it lies wholly in front of the target's grasp face and its surface
    is at least ``d_critical + 5 cm`` from the grasp point; None if no draw does (the caller draws
    another task; an unchecked draw is never returned). That keeps the EE point's goal out of the
    keep-out zone but not the arm, which trails behind it: the env also redraws a sphere whose keep-out
    zone (plus 3 cm) reaches the robot in its grasp posture (:meth:`cfsr_gym.envs.reach_task.Task.draw`).
    """
    sc = scenario or ScenarioParams()
    e_p = np.asarray(sc.approach_direction, dtype=float)
    face = float(np.dot(goal, -e_p))  # the grasp face's coordinate along -e_p
    axis = goal - start_ee
    axis /= np.linalg.norm(axis)
    for _ in range(100):
        s = rng.uniform(0.3, 0.7)
        p = start_ee + s * (goal - start_ee)
        perp = rng.normal(size=3)
        perp -= perp.dot(axis) * axis
        perp /= np.linalg.norm(perp)
        radius = rng.uniform(*config.obstacle_radius)
        center = p + perp * (radius + rng.uniform(0.06, 0.15))
        in_front = float(np.dot(center, -e_p)) - radius > face + 0.02
        goal_clear = np.linalg.norm(center - goal) - radius >= sc.d_critical + 0.05
        if in_front and goal_clear:
            return SphereObstacle(center=tuple(center), radius=float(radius), name=f"obstacle{index}")
    return None


def perpendicular_frame(axis: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit vectors ``u, v`` with ``(axis, u, v)`` right-handed and orthogonal: ``u = axis x Z`` (``axis x Y``
    when the axis is vertical), ``v = axis x u``; ``axis`` must be a unit vector."""
    u = np.cross(axis, [0.0, 0.0, 1.0])
    if np.linalg.norm(u) < 1e-6:
        u = np.cross(axis, [0.0, 1.0, 0.0])
    u /= np.linalg.norm(u)
    return u, np.cross(axis, u)


def _segment_distance(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> float:
    """Distance (m) from point ``c`` to the segment ``a``-``b``."""
    ab = b - a
    t = float(np.clip(np.dot(c - a, ab) / max(float(np.dot(ab, ab)), 1e-12), 0.0, 1.0))
    return float(np.linalg.norm(a + t * ab - c))


def sample_blocking_obstacles(
    config: TaskConfig,
    start_ee: np.ndarray,
    goal: np.ndarray,
    rng: np.random.Generator,
    first_index: int,
    scenario: ScenarioParams | None = None,
    ee_radius: float = 0.04,
) -> list[Obstacle] | None:
    """1 to ``config.blocked_obstacles`` spheres or boxes across the straight start-goal line: each centre
    on the line between 30 % and 70 % of the way, off it by at most half the obstacle's size, so the
    straight EE path runs through the obstacle (and so through its keep-out zone).

    Each is redrawn (up to 100 times) until it lies in front of the grasp face, its bounding sphere keeps
    ``d_critical + 5 cm`` from the grasp point and from the other obstacles' (so there is room between
    them), and the task has a **witness** (:func:`detour_witness`). None if no draw succeeds (the caller
    draws another task); the env then checks the exact geometry at the start and in the grasp posture.
    """
    sc = scenario or ScenarioParams()
    e_p = np.asarray(sc.approach_direction, dtype=float)
    face = float(np.dot(goal, -e_p))
    axis = goal - start_ee
    length = float(np.linalg.norm(axis))
    axis = axis / length
    n = int(rng.integers(1, config.blocked_obstacles + 1))
    out: list[Obstacle] = []
    for k in range(n):
        for _ in range(100):
            size = rng.uniform(*config.blocking_size)
            # room for the witness's detour before and after it: (bound + clearance + 3 cm) each way
            room = (2.0 * size + sc.d_critical + ee_radius + 0.03) / length
            lo, hi = max(0.3, room), min(0.7, 1.0 - room)
            if lo > hi:
                continue
            t = rng.uniform(lo, hi)
            perp = rng.normal(size=3)
            perp -= perp.dot(axis) * axis
            perp /= np.linalg.norm(perp)
            center = start_ee + t * (goal - start_ee) + perp * rng.uniform(0.0, 0.5 * size)
            name = f"obstacle{first_index + k}"
            if rng.uniform() < 0.5:
                ob: Obstacle = SphereObstacle(center=tuple(center), radius=float(size), name=name)
            else:
                ext = rng.uniform(size, 2.0 * size, 3)
                yaw = rng.uniform(-np.pi, np.pi)
                cy, sy = np.cos(yaw), np.sin(yaw)
                rot = np.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]])
                ob = BoxObstacle(center=tuple(center), extents=tuple(ext), rotation=rot, name=name)
            if not _placement_ok(ob, goal, e_p, face, out, sc.d_critical + 0.05, sc):
                continue
            if detour_witness(start_ee, goal, [*out, ob], sc.d_critical + ee_radius) is None:
                continue
            out.append(ob)
            break
        else:
            return None
    return out


def _placement_ok(
    ob: Obstacle,
    goal: np.ndarray,
    e_p: np.ndarray,
    face: float,
    placed: list[Obstacle],
    min_gap: float,
    sc: ScenarioParams,
) -> bool:
    """A sampled obstacle's bounding sphere stands in front of the target face (2 cm), keeps d_critical +
    5 cm from the grasp point and ``min_gap`` (m) from every obstacle already placed."""
    c, r = ob.bounding_sphere()
    if float(np.dot(c, -e_p)) - r <= face + 0.02:
        return False
    if np.linalg.norm(c - goal) - r < sc.d_critical + 0.05:
        return False
    gaps = [np.linalg.norm(c - oc) - r - orad for oc, orad in (o.bounding_sphere() for o in placed)]
    return not (gaps and min(gaps) < min_gap)


def sample_clutter(
    config: TaskConfig,
    start_ee: np.ndarray,
    goal: np.ndarray,
    rng: np.random.Generator,
    first_index: int,
    scenario: ScenarioParams,
    ee_radius: float = 0.04,
) -> list[Obstacle] | None:
    """Scatter ``clutter_obstacles`` obstacles round the straight start-goal line, or None if a draw fails.

    Each obstacle's centre lies 20-80 % of the way along the line, off it in a random direction by its
    bounding radius + d_critical + the EE link's radius + 1-15 cm: so the end-effector point's straight
    path keeps the keep-out distance from every one of them (the family's witness: that path, checked at
    1 cm steps), while the arm behind it, which does not follow that line, has to thread between them. The
    first is a non-convex piece of debris (:func:`debris_mesh`), the others spheres or boxes (rotated) at
    random. Every pair keeps 2 cm between bounding spheres; none comes within d_critical + 5 cm of the
    grasp point or lies behind the target face.
    """
    lo, hi = config.clutter_obstacles
    n = int(rng.integers(lo, hi + 1))
    sc = scenario
    start_ee, goal = np.asarray(start_ee, dtype=float), np.asarray(goal, dtype=float)
    line = goal - start_ee
    axis = line / max(float(np.linalg.norm(line)), 1e-12)
    u, v = perpendicular_frame(axis)
    e_p = np.asarray(sc.approach_direction, dtype=float)
    face = float(np.dot(goal, -e_p))
    out: list[Obstacle] = []
    for k in range(n):
        for _ in range(100):
            size = rng.uniform(*config.clutter_size)
            kind = "mesh" if k == 0 else ("sphere" if rng.random() < 0.5 else "box")
            name = f"obstacle{first_index + k}"
            if kind == "sphere":
                radius = size
            elif kind == "box":
                half = rng.uniform(0.5, 1.0, 3) * size
                radius = float(np.linalg.norm(half))
            else:
                mesh = debris_mesh(size, rng)
                radius = float(trimesh.nsphere.minimum_nsphere(mesh.vertices)[1])
            phi = rng.uniform(0.0, 2 * np.pi)
            off = radius + sc.d_critical + ee_radius + rng.uniform(0.01, 0.15)
            c = start_ee + rng.uniform(0.2, 0.8) * line + off * (np.cos(phi) * u + np.sin(phi) * v)
            if kind == "sphere":
                ob: Obstacle = SphereObstacle(center=tuple(c), radius=radius, name=name)
            elif kind == "box":
                rot = trimesh.transformations.random_rotation_matrix(rng.random(3))[:3, :3]
                ob = BoxObstacle(center=tuple(c), extents=tuple(2 * half), rotation=rot, name=name)
            else:
                tf = np.eye(4)
                tf[:3, 3] = c
                ob = MeshObstacle(mesh=mesh, transform=tf, name=name)
            bc, br = ob.bounding_sphere()
            if _segment_distance(start_ee, goal, bc) - br < sc.d_critical + ee_radius:
                continue
            if not _placement_ok(ob, goal, e_p, face, out, 0.02, sc):
                continue
            out.append(ob)
            break
        else:
            return None
    return out


def detour_witness(
    start: np.ndarray, goal: np.ndarray, obstacles: list[Obstacle], clearance: float, step: float = 0.01
) -> np.ndarray | None:
    """Waypoints ``[start, w_1, ..., goal]`` of an end-effector path that keeps ``clearance`` (m) from
    every obstacle's bounding sphere, checked at ``step`` (1 cm) along it; None if none is found.

    The cheap feasibility check of the blocked tasks: for every obstacle in the way (in order along the
    line), two waypoints beside it, ``h`` = its bounding radius + ``clearance`` + 3 cm before and after its
    centre along the line and ``h`` off it in one of eight directions round the line; the first combination
    whose whole path is clear is returned. It checks the end-effector point only (the env checks the whole
    robot at the start and in the grasp posture).
    """
    start, goal = np.asarray(start, dtype=float), np.asarray(goal, dtype=float)
    spheres = [o.bounding_sphere() for o in obstacles]
    centers = np.array([c for c, _ in spheres]).reshape(-1, 3)
    radii = np.array([r for _, r in spheres])

    def clear(points: np.ndarray) -> bool:
        if not len(centers):
            return True
        gap = np.linalg.norm(points[:, None, :] - centers[None], axis=-1) - radii[None]
        return bool(gap.min() >= clearance)

    def path_clear(way: list[np.ndarray]) -> bool:
        for a, b in zip(way[:-1], way[1:], strict=True):
            m = max(int(np.ceil(np.linalg.norm(b - a) / step)), 1)
            if not clear(a + np.linspace(0.0, 1.0, m + 1)[:, None] * (b - a)):
                return False
        return True

    if path_clear([start, goal]):
        return np.array([start, goal])
    axis = (goal - start) / max(float(np.linalg.norm(goal - start)), 1e-12)
    u, v = perpendicular_frame(axis)
    dirs = [np.cos(a) * u + np.sin(a) * v for a in np.arange(8) * (np.pi / 4)]
    blocking = sorted(
        (i for i in range(len(centers)) if _segment_distance(start, goal, centers[i]) < radii[i] + clearance),
        key=lambda i: float(np.dot(centers[i] - start, axis)),
    )
    for combo in np.ndindex(*(len(dirs),) * len(blocking)):
        way = [start]
        for i, j in zip(blocking, combo, strict=True):
            h = radii[i] + clearance + 0.03
            way += [centers[i] + dirs[j] * h - axis * h, centers[i] + dirs[j] * h + axis * h]
        way.append(goal)
        if path_clear(way):
            return np.array(way)
    return None


#: The paper's Table 1 segments (the observation's ``segment`` field, the planner's constraint sets).
SEGMENT_FREE, SEGMENT_AVOID, SEGMENT_SAFETY = 0, 1, 2


def segment_of(d: float, obstacle_clearance: float, scenario: ScenarioParams) -> int:
    """Paper Table 1 segment: safety if d < d_safe, else collision avoidance if any body is within
    d_sphere of an obstacle, else obstacle-free.

    Safety first (our choice, shared by the env and the planner): the safety rows are what make the
    robot arrive slowly, and the planner keeps the keep-out rows active there while an obstacle is near.
    """
    if d < scenario.d_safe:
        return SEGMENT_SAFETY
    if obstacle_clearance < scenario.d_sphere:
        return SEGMENT_AVOID
    return SEGMENT_FREE


def limit_violations(q: np.ndarray, robot: RobotParams) -> int:
    """Number of joints beyond ±joint_limit plus base Euler angles beyond ±base_attitude_limit."""
    a = np.abs(q[3:])
    return int(
        np.count_nonzero(a[3:] > robot.joint_limit) + np.count_nonzero(a[:3] > robot.base_attitude_limit)
    )


def precision_term(weights: RewardWeights, d_a, d):
    """``-w_precision (1 - exp(-x / precision_scale))``, x = d_a or d by ``precision_target`` (vectorised)."""
    x = np.asarray(d if weights.precision_target == "goal" else d_a, dtype=float)
    return -weights.precision * (1.0 - np.exp(-x / weights.precision_scale))


def goal_terms(weights: RewardWeights, goal_vec: np.ndarray, e_p: np.ndarray, threshold: float) -> dict:
    """The goal-dependent terms (distance, precision, success on d only) for ``r_d`` vectors, vectorised:
    what HER's ``compute_reward`` recomputes for relabelled goals."""
    d_a = approach_distance(goal_vec, e_p, weights.d_cap)
    d = np.linalg.norm(np.asarray(goal_vec, dtype=float), axis=-1)
    return {
        "distance": -weights.distance * d_a,
        "precision": precision_term(weights, d_a, d),
        "success": weights.success * (d < threshold),
    }


def _mean_square(x: np.ndarray) -> float:
    """mean(x²) of a command vector."""
    x = np.asarray(x, dtype=float).ravel()
    return float(x @ x) / x.size if x.size else math.nan


def reward_terms(
    weights: RewardWeights,
    d_prev: float,
    d: float,
    fuel_step: float,
    collided: bool,
    n_limits: int,
    success: bool,
    proximity: float = 0.0,
    joint_action: np.ndarray | None = None,
    d_goal: float | None = None,
    action_change: np.ndarray | None = None,
    keepout: float = 0.0,
) -> dict[str, float]:
    """The reward terms of the module docstring (their sum is the reward); ``d_prev`` and ``d`` are the
    capped approach distances d_a before and after the step, ``proximity`` / ``keepout`` the p of
    :func:`self_proximity` / :func:`keepout_proximity`, ``d_goal`` the true d (for the precision term
    with ``precision_target="goal"``), ``action_change`` the normalised command minus the previous one."""
    return {
        "distance": -weights.distance * d,
        "precision": float(precision_term(weights, d, d if d_goal is None else d_goal)),
        "progress": weights.progress * (d_prev - d),
        "fuel": -weights.fuel * fuel_step,
        "collision": -weights.collision if collided else 0.0,
        "limits": -weights.limits * n_limits,
        "proximity": -weights.proximity * proximity,
        "keepout": -weights.keepout * keepout,
        "joints": -weights.joints * (0.0 if joint_action is None else _mean_square(joint_action)),
        "action_rate": -weights.action_rate * (0.0 if action_change is None else _mean_square(action_change)),
        "success": weights.success if success else 0.0,
    }


def success_mask(d, ee_speed, threshold: float, speed_threshold: float):
    """Vectorised success test (used by the env and by HER's ``compute_reward``)."""
    return (np.asarray(d) < threshold) & (np.asarray(ee_speed) < speed_threshold)
