r"""One agent step of the paper's trajectory generator as a vectorised pymoo ``Problem`` (paper §2, Table 1).

Conventions (q, qdot, frames, units) are those of :mod:`cfsr_gym.conventions`. The decision variable is
the commanded ``qdot(t+1)`` in R^(6 + n) for an arm of n joints (R^12 for the paper robot; = the env's
action times the velocity limits). Everything that is
fixed during one agent step (current configuration, previous command, segment, coupling matrix, obstacle
geometry) lives in a frozen :class:`StepContext`; :class:`StepProblem` evaluates a whole population at once
with :class:`~cfsr_gym.kinematics.BatchKinematics` (no Python loop over candidates).

Prediction
    ``q(t+1) = q(t) + qdot_base_total dt`` with ``dt`` the agent step, as in the paper's step (a) of §2.1.1
    (FK then gives ``r_e(t+1)`` exactly instead of the Jacobian step (c)-(d), which is its first-order
    approximation). In DCT the base also moves by the coupling velocity the env adds to the base reference,
    so ``qdot_base_total = qdot_base + X_dot_coup`` with ``X_dot_coup = K theta_dot`` and
    ``K = -D_sc^-1 D_scm`` computed once per step at ``q(t)`` on the *nominal* model (our choice: K changes
    little over one step and this keeps the batch cheap).

Objectives (all minimised)
    ========  ====================================================================================
    f1        ``||r_ef - r_e(t+1)||`` (m), eq. (2); with ``detour_spheres`` (**our addition**) the length
              of the shortest path from r_e(t+1) to r_ef round the inflated keep-out spheres
              (:mod:`planners.detour`), which has no local minimum beside an obstacle.
    f2        ``1 / (1 + M(t+1))``, ``M = sqrt(det(J_rot J_rot^T))``, J_rot the 6×9 EE Jacobian over
              ``[phi, theta]``, eq. (3).
    f3        ``1 / (1 + ||m||)``, eq. (4) reinterpreted (**our choice**): the paper's literal
              ``q_m = |q(t+1)| - q_max`` is negative inside the limits, so ``||q_m||`` is largest far from
              them but *grows again* past a limit, and r_T has no limit at all. We use the normalised,
              clipped margin ``m_i = clip(1 - |q_i(t+1)| / q_max_i, 0, 1)`` over the 9 coordinates that have
              limits (phi: ±30°, theta: ±170°), so f3 falls monotonically as every coordinate moves away
              from its limit (0.25 at the zero pose, 1 with all at their limits).
    f4        ``||[phi_dot, theta_dot]||`` of the command, eq. (5).
    f5        ``||r_T_dot||`` of the command, eq. (6).
    f6        ``1 / ||[d_ob]||`` over every (body, obstacle) distance at t+1, eq. (7); only in the
              collision-avoidance segment (distances floored at 1e-6 m).
    f7        **our addition** (``thrust_objective``): fuel (kg) of the base-command change,
              ``sum_i c_i |qdot_cmd,i(t+1) - qdot_cmd,i(t)|`` over the 6 base channels with
              ``c = [m_b, m_b, m_b, I_b/l, I_b/l, I_b/l] / (I_sp g0)`` (see :mod:`planners.nsga2`).
    ========  ====================================================================================

Constraints (``G <= 0`` is feasible; each row is divided by its tolerance so that the constraint
violation that pymoo sums and that picks the least-infeasible solution compares like with like):

* **obstacle-free** (segment 0): rate (8a)/(8b), 6 rows ``(|X_dot_tot(t+1) - X_dot_tot(t)| - eps1)/eps1``
  with ``X_dot_tot = X_dot`` (DT) or ``X_dot + X_dot_coup`` (DCT); (8c), n rows for theta_dot;
  ``||r_T(t+1) - target_center|| > d_impact`` (design §2.2: the paper's frame is at the target CoM);
  ``d(t+1) - d(t) < 0`` (design §8: Table 1's sign contradicts its own text; f1's path length with a
  detour); the approach angle (9) as
  ``cos(sigma) ||r_d|| - r_d . e_p <= tol`` (angle between r_d = r_ef - r_e(t+1) and e_p at most sigma,
  design §8; smooth and free of the cross-product's sign ambiguity; ``tol = angle_tolerance`` = 1 mm because
  the angle is undefined as r_d -> 0); joint and attitude limits ``|q_i(t+1)| <= q_max_i``, 3 + n rows
  (**our addition**: the paper relies on f3 alone).
* **collision avoidance** (segment 1, any body within ``d_sphere`` of an obstacle at t): as segment 0
  without the d-decrease row, plus (10) ``d_ob - d_critical > 0`` for every (body, obstacle) pair.
* **safety** (segment 2, ``d(t) < d_safe``; it takes precedence over collision avoidance, as in
  :func:`cfsr_gym.envs.task.segment_of`, which env and planner share): design §8's reading of (12) relaxed by
  (14): a velocity ceiling ``|qdot_i(t+1)| <= |qdot_i,entry| f(s) + eps2`` (6 + n rows, base part total in
  DCT) with ``f(s) = 1/(1 + nu s^2)``, ``s = (d_safe - d(t+1))/d_safe`` and ``qdot_entry`` the command on
  entering the segment; (13) relaxed by (14) with ``d_step = eps2``: ``|(d(t) - d(t+1)) - eps2| <= eps2``,
  i.e. per-step progress in ``[0, 2 eps2]``; the rate rows (8) are dropped, as in Table 1 (the ceiling
  must be able to fall faster than eps1 per step), unless ``safety_rate`` is given; impact, approach angle
  and limits as above; and, **our addition**, the keep-out rows (10) whenever an obstacle is within
  ``d_sphere`` (the paper's safety segment ignores obstacles), the optional ``safety_rate`` rows
  ``|qdot(t+1) - qdot(t)| <= safety_rate``
  (the planner's default keeps them, see :mod:`planners.nsga2`), and a *tool-clearance* row: the lowest
  rim point of the EE link's tip disc stays above the target face plane (no contact),
  ``(r_e - r_ef) . n - r_link sin(beta) >= -tool_tolerance`` (1 mm; ``n = -e_p``, beta the tilt of the
  EE link from n), **or** every point where the tilted EE cylinder would meet the face lies within the
  env's grasp radius (less 2 mm) of r_ef, so the contact is a grasp: ``lateral + r cos(beta) + s sin(beta)
  <= grasp_radius - 2 mm`` with ``s = max(r sin(beta) - d_n, 0) / cos(beta)`` the length of the side line
  below the plane (G = the smaller of the two). Without it the 4 cm-radius EE cylinder, arriving tilted
  and off the normal, touches the face with its rim or side more than the grasp radius from r_ef (a
  collision) while its tip, the EE point, is still 1–2 cm away (seen on ReachObstacle-v0 and
  RandomReach-v0 seed 0).

Target rows (**our addition**, every segment, when the planner passes them in the context): for each body
near the target at t, ``(target_margin + braking room - d_pred) / 1 mm <= 0`` with ``d_pred`` the
first-order body-target distance of :meth:`StepEvaluator.target_distances` (:mod:`planners.nsga2`).

Approach funnel (**our addition**, ``align_funnel``, every segment): two rows
``(e_j(t+1) - max(e_j(t), 0.02 rad)) / 0.01 rad <= 0`` with ``e = funnel_excess`` (the EE link's tilt
from e_p and the angle of r_d from e_p, each minus a bound linear in d); see
:meth:`StepEvaluator.funnel_excess`.

Bounds (**our choice**): the rate rows (8a)/(8c) and the safety ceiling are box constraints on the
decision variable, so the problem's ``xl, xu`` are the velocity limits intersected with that box (the
safety box uses the ceiling at ``d(t) - 2 eps2``, the nearest d(t+1) the progress row allows, so that
every point of the box meets the ceiling rows, which are evaluated at the candidate's own d(t+1)); for DCT
the base box is widened by ``|K| eps1`` to cover every theta_dot in its box (the exact DCT rows remain in G).
No evaluation is spent outside the box, and the G rows stay for reporting and tests.

Distances (``distance_mode``): ``"mesh"`` (default) uses the env's FCL scene
(:meth:`cfsr_gym.collision.CollisionScene.obstacle_distances_batch`: exact surface distances within the
scene's margin, a lower bound beyond it); ``"com"`` is the paper's point model, body CoM (base + 5 links)
to obstacle centre, *minus the obstacle's bounding radius* (our choice: the paper's obstacle is a point;
ours have size; radius 0 gives the paper's formula); ``"capsule"`` is an analytic, FCL-free surface
distance (base as its box, links as capsules around their cylinders, obstacles as bounding spheres).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from pymoo.core.problem import Problem

from cfsr_gym.dynamics import tool_axis
from cfsr_gym.envs.task import SEGMENT_AVOID, SEGMENT_FREE, SEGMENT_SAFETY
from cfsr_gym.fuel import fuel_per_velocity_change
from cfsr_gym.kinematics import BatchKinematics, KinematicsBatch, cross3, primitive_distances
from cfsr_gym.params import RobotParams, ScenarioParams
from cfsr_gym.util import row_norm
from planners.detour import detour_length

SEGMENT_NAMES = {
    SEGMENT_FREE: "obstacle-free",
    SEGMENT_AVOID: "collision-avoidance",
    SEGMENT_SAFETY: "safety",
}
DISTANCE_MODES = ("mesh", "com", "capsule")

#: Scale of length-type constraint rows (m): a violation of 1 mm counts 1.
LENGTH_SCALE = 1e-3
#: Scale of angle-type constraint rows (rad).
ANGLE_SCALE = 1e-2
#: Tolerance (rad) of the approach-funnel bounds: an excess below it may grow, one above it may not (the
#: start of Reach-v0 lies on the cone's bound while the rate rows ramp the velocity up).
FUNNEL_SLACK = 2e-2
#: Smallest distance used in f6 (m), avoiding 1/0 on contact.
MIN_DISTANCE = 1e-6
#: Strict-inequality margin of the d-decrease row (m).
STRICT_MARGIN = 1e-9

#: Batch distance function: FK of N candidates -> (N, n_bodies, n_obstacles) distances (m).
DistanceFn = Callable[[KinematicsBatch], np.ndarray]


# ------------------------------------------------------------------------------------------ distances
def com_distances(fk: KinematicsBatch, centers: np.ndarray, radii: np.ndarray) -> np.ndarray:
    """Paper's point model: CoM of base and links to each obstacle centre, minus its bounding radius.

    Returns (N, B, K) distances (m), B = 1 + the arm bodies with mass (6 for the paper robot); K = 0 gives an
    empty last axis.
    """
    c = np.asarray(centers, dtype=float).reshape(-1, 3)
    d = row_norm(fk.com_pos[:, :, None, :] - c[None, None])
    return d - np.asarray(radii, dtype=float).reshape(-1)[None, None, :]


# ------------------------------------------------------------------------------------------ context
@dataclass(frozen=True)
class StepContext:
    """Everything fixed during one agent step (arrays are copied in :meth:`make`)."""

    q: np.ndarray
    """Current configuration q(t), (nq,) (nq = 6 + n; 12 for the paper robot)."""
    qdot_prev: np.ndarray
    """Previous command qdot(t) (the planner's own reference, not the measurement), (nq,)."""
    base_total_prev: np.ndarray
    """Previous total base velocity X_dot(t): the command in DT, command + coupling in DCT, (6,)."""
    goal: np.ndarray
    """Grasp point r_ef (m), (3,)."""
    d: float
    """d(t) = ||r_ef - r_e(t)|| on the nominal model (m)."""
    segment: int
    """0 obstacle-free, 1 collision avoidance, 2 safety."""
    obstacles_near: bool
    """Some body is within d_sphere of an obstacle at t (activates the keep-out rows in every segment)."""
    n_obstacles: int
    """Number of obstacles K (columns of the distance function)."""
    coupling: np.ndarray | None
    """K = -D_sc^-1 D_scm at q(t) (6×n), DCT only."""
    qdot_entry: np.ndarray | None
    """|command| on entering the safety segment, (nq,); safety only."""
    tracking: str = "DT"
    """"DT" or "DCT" (paper eq. 8a/8b, 12a/12b)."""
    funnel_excess: tuple[float, float] = (0.0, 0.0)
    """Approach-funnel excesses at q(t) (rad; :meth:`StepEvaluator.funnel_excess`)."""
    obstacle_distances: np.ndarray | None = None
    """(body, obstacle) surface distances at q(t), flattened (B*K,) (m); None without obstacles."""
    d_path: float | None = None
    """The path length to the goal round the keep-out spheres at t (m; :meth:`StepEvaluator.path_length`);
    None = d (no detour)."""
    target_rows: tuple | None = None
    """Linearised target rows at q(t): ``(bodies, p_local, normal, d0, p_world)`` (body indices (m,), each
    body's nearest point in its own frame (m, 3), the unit normal from the target (m, 3), the distance
    (m,), the nearest point in W (m, 3)); None = no row (:meth:`StepEvaluator.target_distances`)."""

    @property
    def progress_reference(self) -> float:
        """What f1 and the d-decrease row compare with: ``d_path`` with a detour, else d(t)."""
        return self.d if self.d_path is None else self.d_path

    @staticmethod
    def make(**kw) -> StepContext:
        for k in (
            "q",
            "qdot_prev",
            "base_total_prev",
            "goal",
            "coupling",
            "qdot_entry",
            "obstacle_distances",
        ):
            if kw.get(k) is not None:
                kw[k] = np.array(kw[k], dtype=float)
        return StepContext(**kw)


@dataclass
class Evaluation:
    """Objectives, constraints and intermediate quantities of N candidates."""

    F: np.ndarray
    G: np.ndarray
    q_next: np.ndarray
    ee_next: np.ndarray
    d_next: np.ndarray
    manipulability: np.ndarray
    obstacle_distances: np.ndarray
    g_names: list[str] = field(default_factory=list)

    def take(self, i: int) -> Evaluation:
        """Candidate ``i`` alone (every array of leading size 1; the names shared)."""
        sl = slice(i, i + 1)
        return Evaluation(
            F=self.F[sl],
            G=self.G[sl],
            q_next=self.q_next[sl],
            ee_next=self.ee_next[sl],
            d_next=self.d_next[sl],
            manipulability=self.manipulability[sl],
            obstacle_distances=self.obstacle_distances[sl],
            g_names=self.g_names,
        )


class StepEvaluator:
    """Objectives f1..f6 and the segment's constraints for a population of commands (vectorised).

    Args:
        kin: batch kinematics of the nominal model.
        robot_params: limits (velocity, joint, attitude).
        scenario: thresholds (eps1, eps2, d_safe, nu, d_impact, sigma, d_critical, target centre, e_p).
        dt: agent step (s).
        distance_fn: batch obstacle distances; ``None`` = no obstacles.
        angle_tolerance: slack (m) of the approach-angle row.
        tool_tolerance: slack (m) of the safety segment's tool-clearance row.
        grasp_radius: radius (m) around r_ef in which the env accepts EE-target contact (the scene's).
        ceiling_floor: the safety ceiling is ``max(|qdot_entry| f(s), ceiling_floor * v_max) + eps2`` (0 =
            design §8).
        safety_rate: per-step rate bound (m/s or rad/s) kept in the safety segment (None = none, Table 1).
        velocity_limits: per-coordinate |qdot| limits (nq,); default from ``robot_params`` for the
            robot's n joints.
        thrust_objective: add f7 (fuel of the base-command change).
        align_funnel: ``(d_funnel, tilt_near, tilt_far, cone_near)`` (m, rad) or None (no funnel rows).
        limit_rows: the joint/attitude-limit rows (our addition; the paper relies on f3 alone).
        tool_clearance: the safety segment's tool-clearance row (our addition).
        safety_keepout: keep-out rows (10) in the safety segment when an obstacle is near (our
            addition; the paper's safety segment ignores obstacles).
        detour_spheres: ``(centers (K, 3), bounding radii (K,))`` of the obstacles f1 goes round (our
            addition), each inflated by d_critical + keepout_margin + the EE link's radius + ``detour_pad``;
            None = the straight d.
        detour_pad: extra inflation (m) of the detour spheres.
        target_margin: what the linearised target rows keep (m) between a body and the target's
            non-grasp geometry (:meth:`target_distances`; the rows come with the context).
        keepout_brake: deceleration (m/s^2) a body is assumed to manage towards an obstacle: the keep-out
            rows keep the stopping distance of its closing speed free (:meth:`stopping_distance`, our
            addition); None = the rows at t+1 alone, as (10).
    """

    def __init__(
        self,
        kin: BatchKinematics,
        robot_params: RobotParams,
        scenario: ScenarioParams,
        dt: float,
        distance_fn: DistanceFn | None = None,
        angle_tolerance: float = 1e-3,
        tool_tolerance: float = 1e-3,
        grasp_radius: float = 0.05,
        ceiling_floor: float = 0.0,
        dct_base_cap: float | None = None,
        dct_ceiling_floor: float = 0.0,
        keepout_margin: float = 0.0,
        keepout_brake: float | None = None,
        safety_rate: float | np.ndarray | None = None,
        velocity_limits: np.ndarray | None = None,
        thrust_objective: bool = False,
        align_funnel: tuple[float, float, float, float] | None = None,
        limit_rows: bool = True,
        tool_clearance: bool = True,
        safety_keepout: bool = True,
        detour_spheres: tuple[np.ndarray, np.ndarray] | None = None,
        detour_pad: float = 0.0,
        target_margin: float = 0.01,
    ) -> None:
        self.kin = kin
        #: Decision variables: the command qdot(t+1), 6 base + n joint velocities.
        self.nq = nq = kin.nq
        self.limit_rows = bool(limit_rows)
        self.tool_clearance_row = bool(tool_clearance)
        self.safety_keepout = bool(safety_keepout)
        self.thrust_objective = bool(thrust_objective)
        self.align_funnel = align_funnel
        m_b = robot_params.base_dry_mass + robot_params.fuel_mass
        # Fuel (kg) per unit change of the commanded base velocity (cfsr_gym.fuel's model), full tank,
        # uniform-cube inertia I_b = m_b a^2 / 6.
        i_b = m_b * robot_params.base_unit_inertia
        lever = robot_params.thruster_lever_arm
        self.thrust_per_dv = fuel_per_velocity_change(m_b, i_b, robot_params.isp, lever)
        self.robot_params = robot_params
        self.scenario = scenario
        self.dt = float(dt)
        self.distance_fn = distance_fn
        self.angle_tolerance = float(angle_tolerance)
        self.vmax = (
            robot_params.velocity_limits_for(kin.n_joints)
            if velocity_limits is None
            else np.asarray(velocity_limits, float)
        )
        if self.vmax.shape != (nq,):
            raise ValueError(f"velocity_limits must have shape ({nq},) for this robot, got {self.vmax.shape}")
        self.qmax = np.concatenate(
            [np.full(3, robot_params.base_attitude_limit), np.full(kin.n_joints, robot_params.joint_limit)]
        )
        self.target_center = np.asarray(scenario.target_center, dtype=float)
        self.e_p = np.asarray(scenario.approach_direction, dtype=float)
        self.ee_body = kin.robot.ee_body
        self.ee_axis = kin.robot.ee_axis  # the tool axis in the EE body's frame (cfsr_gym.dynamics.tool_axis)
        self._names_cache: tuple[StepContext, list[str]] | None = None  # (ctx, its constraint names)
        self.ee_radius = ee_link_radius(kin.robot)
        self.tool_tolerance = float(tool_tolerance)
        self.ceiling_floor = float(ceiling_floor)
        self.dct_base_cap = None if dct_base_cap is None else float(dct_base_cap)
        self.dct_ceiling_floor = float(dct_ceiling_floor)
        self.keepout_margin = float(keepout_margin)
        self.keepout_brake = None if keepout_brake is None else float(keepout_brake)
        self.safety_rate = (
            None if safety_rate is None else np.broadcast_to(np.asarray(safety_rate, float), (nq,)).copy()
        )
        self.grasp_radius = float(grasp_radius)
        self.grasp_margin = 2e-3
        self.detour_centers = self.detour_radii = None
        self.route: np.ndarray | None = None
        self.target_margin = float(target_margin)
        if detour_spheres is not None and len(detour_spheres[0]):
            centers, radii = (np.asarray(a, dtype=float) for a in detour_spheres)
            # What the EE point must keep from a centre for the EE link to stay out of the keep-out zone.
            inflate = scenario.d_critical + self.keepout_margin + self.ee_radius + float(detour_pad)
            self.detour_centers = centers.reshape(-1, 3).copy()
            self.detour_radii = radii.reshape(-1) + inflate

    @classmethod
    def from_config(
        cls,
        config: Any,
        kin: BatchKinematics,
        robot_params: RobotParams,
        scenario: ScenarioParams,
        dt: float,
        distance_fn: DistanceFn | None = None,
        *,
        grasp_radius: float = 0.05,
        safety_rate: float | np.ndarray | None = None,
        velocity_limits: np.ndarray | None = None,
        tracking: str = "DT",
        detour_spheres: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> StepEvaluator:
        """The evaluator of a :class:`planners.config.PlannerConfig` (its rows, margins and objectives,
        taken whole); the rest is what the episode gives: the scene's grasp radius, the safety rate and
        the velocity limits resolved for this robot, the tracking mode (f7 is on where ``fuel_weight > 0``
        and the mode is one of ``fuel_modes``) and the detour spheres of the obstacles."""
        c = config
        return cls(
            kin,
            robot_params,
            scenario,
            dt,
            distance_fn,
            grasp_radius=grasp_radius,
            ceiling_floor=c.ceiling_floor,
            dct_base_cap=c.dct_base_cap,
            dct_ceiling_floor=c.dct_ceiling_floor,
            keepout_margin=c.keepout_margin,
            keepout_brake=c.keepout_brake,
            safety_rate=safety_rate,
            velocity_limits=velocity_limits,
            thrust_objective=c.fuel_weight > 0 and tracking in c.fuel_modes,
            align_funnel=c.align_funnel,
            limit_rows=c.limit_rows,
            tool_clearance=c.tool_clearance,
            safety_keepout=c.safety_keepout,
            detour_spheres=detour_spheres,
            detour_pad=c.detour_pad,
            target_margin=c.target_margin,
        )

    @property
    def detour(self) -> bool:
        """f1 is a path length (round the keep-out spheres, :mod:`planners.detour`, and/or along the route
        past the target), not the straight d."""
        return self.detour_centers is not None or self.route is not None

    def set_route(self, waypoints: np.ndarray | None) -> None:
        """The rest of the end-effector route (K, 3), its last point the goal; None or one point = none."""
        w = None if waypoints is None else np.asarray(waypoints, dtype=float).reshape(-1, 3)
        self.route = w if w is not None and len(w) > 1 else None

    def path_length(self, ee_pos: np.ndarray, goal: np.ndarray) -> np.ndarray:
        """f1's length (m), (N,): to the route's next waypoint and along the rest of it, when there is a
        route; round the inflated keep-out spheres with a detour; else straight."""
        p = np.atleast_2d(ee_pos)
        target, rest = np.asarray(goal, dtype=float), 0.0
        if self.route is not None:
            target = self.route[0]
            rest = float(np.linalg.norm(np.diff(self.route, axis=0), axis=1).sum())
        if self.detour_centers is None:
            return row_norm(p - target[None]) + rest
        return detour_length(p, target, self.detour_centers, self.detour_radii) + rest

    def target_distances(self, ctx: StepContext, fk: KinematicsBatch) -> np.ndarray:
        """(N, m) first-order body-target distances at the candidates: ``d0 + n . (p(t+1) - p(t))`` with
        ``p`` each row's nearest body point carried by its body (exact for a translation, second order in
        the rotation over one step)."""
        bodies, p_local, normal, d0, p_world = ctx.target_rows
        names = self.kin.robot.body_names
        out = np.empty((fk.ee_pos.shape[0], len(bodies)))
        for j, b in enumerate(bodies):
            T = fk.body_placements[names[b]]  # (N, 4, 4)
            p1 = T[:, :3, :3] @ p_local[j] + T[:, :3, 3]
            out[:, j] = d0[j] + (p1 - p_world[j]) @ normal[j]
        return out

    # ------------------------------------------------------------------------------ pieces
    def base_total(self, ctx: StepContext, x: np.ndarray) -> np.ndarray:
        """Total base velocity (N, 6): the command, plus K theta_dot in DCT."""
        if ctx.tracking == "DCT" and ctx.coupling is not None:
            return x[:, :6] + x[:, 6:] @ ctx.coupling.T
        return x[:, :6]

    def bounds(self, ctx: StepContext) -> tuple[np.ndarray, np.ndarray]:
        """Search box ``(xl, xu)``: velocity limits ∩ the rate box (segments 0/1) or ceiling (segment 2)."""
        sc, v = self.scenario, self.vmax
        k_abs = np.abs(ctx.coupling) if (ctx.tracking == "DCT" and ctx.coupling is not None) else None
        if ctx.segment == SEGMENT_SAFETY:
            # The ceiling at the nearest d(t+1) the progress row allows (it shrinks as d falls), so that
            # every point of the box, and every blend of two of them, meets the ceiling rows.
            ceil = self.ceiling(ctx, max(ctx.d - 2.0 * self.scenario.eps2, 0.0))
            prev = np.concatenate([ctx.base_total_prev, ctx.qdot_prev[6:]])
            if self.safety_rate is not None:
                # Rate box ∩ ceiling box; where they miss each other, the ceiling point nearest prev.
                lo = np.maximum(prev - self.safety_rate, -ceil)
                hi = np.minimum(prev + self.safety_rate, ceil)
                miss = lo > hi
                lo[miss] = hi[miss] = np.clip(prev, -ceil, ceil)[miss]
            else:
                lo, hi = -ceil.copy(), ceil.copy()
            if k_abs is not None:
                # Bounds are on the command = total - K theta_dot, theta_dot anywhere in its box.
                k = ctx.coupling
                centre = 0.5 * (lo[6:] + hi[6:])
                half = 0.5 * (hi[6:] - lo[6:])
                lo[:6] = lo[:6] - k @ centre - k_abs @ half
                hi[:6] = hi[:6] - k @ centre + k_abs @ half
        else:
            lo = ctx.qdot_prev - sc.eps1
            hi = ctx.qdot_prev + sc.eps1
            if k_abs is not None:
                centre = ctx.base_total_prev - ctx.coupling @ ctx.qdot_prev[6:]
                half = sc.eps1 * (1.0 + k_abs.sum(axis=1))
                lo[:6], hi[:6] = centre - half, centre + half
        xl, xu = np.clip(lo, -v, v), np.clip(hi, -v, v)
        if k_abs is not None and self.dct_base_cap is not None:
            # DCT: the base moves by the coupling; the thrust-driven command stays within the cap.
            cap = self.dct_base_cap * v[:6]
            xl[:6], xu[:6] = np.clip(xl[:6], -cap, cap), np.clip(xu[:6], -cap, cap)
        # A box that left the velocity limits collapses onto the nearest limit; keep it non-degenerate.
        xu = np.maximum(xu, xl + 1e-12)
        over = xu > v
        xl[over], xu[over] = v[over] - 1e-12, v[over]
        return xl, xu

    def ceiling(self, ctx: StepContext, d_next: np.ndarray | float) -> np.ndarray:
        """Safety-segment velocity ceiling ``|qdot_entry| f(s) + eps2`` for d(t+1), (..., nq)."""
        sc = self.scenario
        s = (sc.d_safe - np.asarray(d_next, dtype=float)) / sc.d_safe
        f = 1.0 / (1.0 + sc.nu * s**2)
        entry = np.zeros(self.nq) if ctx.qdot_entry is None else np.abs(ctx.qdot_entry)
        floor = self.ceiling_floor * self.vmax
        if ctx.tracking == "DCT" and self.dct_ceiling_floor > 0:  # the arm makes the approach in DCT
            floor[6:] = np.maximum(floor[6:], self.dct_ceiling_floor * self.vmax[6:])
        return np.maximum(np.asarray(f)[..., None] * entry, floor) + sc.eps2

    def funnel_excess(self, fk: KinematicsBatch, goal: np.ndarray) -> np.ndarray:
        """Approach-funnel excesses (rad), (N, 2): ``[beta - bound(d), gamma - bound_gamma(d)]``.

        ``beta`` is the angle between the EE link's axis and e_p (tilt), ``gamma`` the angle between
        ``r_d = r_ef - r_e`` and e_p (where the EE is in the approach cone). Each bound is linear in d,
        from its near value at d = 0 to its far value at ``d >= d_funnel``; gamma's far value is the
        paper's sigma.
        """
        d_funnel, beta_near, beta_far, gamma_near = self.align_funnel
        axis = tool_axis(fk.body_placements[self.ee_body], self.ee_axis)
        beta = np.arccos(np.clip(axis @ self.e_p, -1.0, 1.0))
        r_d = goal[None, :] - fk.ee_pos
        d = row_norm(r_d)
        gamma = np.arccos(np.clip((r_d @ self.e_p) / np.maximum(d, 1e-9), -1.0, 1.0))
        s = np.clip(d / d_funnel, 0.0, 1.0)
        sigma = self.scenario.approach_angle
        return np.stack(
            [
                beta - (beta_near + (beta_far - beta_near) * s),
                gamma - (gamma_near + (sigma - gamma_near) * s),
            ],
            axis=1,
        )

    def tool_clearance(self, fk: KinematicsBatch, goal: np.ndarray) -> np.ndarray:
        """Height (m) of the lowest rim point of the EE link's tip disc above the target face plane, (N,).

        The face plane passes through r_ef with outward normal ``-e_p``; the tip disc (radius of the EE
        link) tilted by beta from that normal reaches ``r sin(beta)`` lower than its centre, the EE point.
        """
        normal = -self.e_p
        axis = tool_axis(fk.body_placements[self.ee_body], self.ee_axis)
        sin_beta = row_norm(cross3(axis, normal[None, :]))
        return (fk.ee_pos - goal[None, :]) @ normal - self.ee_radius * sin_beta

    def stopping_distance(self, ctx: StepContext, dist: np.ndarray) -> np.ndarray | float:
        """Braking room (m) the keep-out rows add to d_critical, (N, B*K): ``v^2 / (2 a)`` for each pair's
        closing speed ``v = (d_ob(t) - d_ob(t+1)) / dt`` (0 when opening), ``a = keepout_brake``; 0 without.

        Why: the rows hold at t+1 only, and the rate box lets a body slow by only ~eps1 per step, so a body
        closing at 4 cm/s is 2 cm/s too fast to stop when it reaches the boundary (measured: 9 cm breaches).
        With the room, the closing speed the rows allow falls as ``sqrt(2 a (d_ob - d_critical))``.
        """
        if self.keepout_brake is None or ctx.obstacle_distances is None:
            return 0.0
        closing = np.maximum(ctx.obstacle_distances[None, :] - dist, 0.0) / self.dt
        return closing**2 / (2.0 * self.keepout_brake)

    def constraint_names(self, ctx: StepContext) -> list[str]:
        """Row names of G for this context, in order."""
        names: list[str] = []
        nq = self.nq
        if ctx.segment == SEGMENT_SAFETY:
            names += [f"ceiling[{i}]" for i in range(nq)]
            if self.safety_rate is not None:
                names += [f"safety_rate[{i}]" for i in range(nq)]
        else:
            names += [f"rate_base[{i}]" for i in range(6)] + [f"rate_arm[{i}]" for i in range(nq - 6)]
        names.append("impact")
        if ctx.segment == SEGMENT_FREE:
            names.append("d_decrease")
        if ctx.segment == SEGMENT_SAFETY:
            names.append("progress")
        names.append("approach_angle")
        if self.limit_rows:
            names += [f"limit[{i}]" for i in range(3, nq)]
        if self.align_funnel is not None:
            names += ["funnel_tilt", "funnel_cone"]
        if self._keepout_active(ctx):
            names += [f"keepout[{b},{k}]" for b in range(self._n_bodies()) for k in range(ctx.n_obstacles)]
        if ctx.segment == SEGMENT_SAFETY and self.tool_clearance_row:
            names.append("tool_clearance")
        if ctx.target_rows is not None:
            body = self.kin.robot.body_names
            names += [f"target[{body[b]}]" for b in ctx.target_rows[0]]
        return names

    def _n_bodies(self) -> int:
        return len(self.kin.robot.body_names)

    def _keepout_active(self, ctx: StepContext) -> bool:
        return (
            self.distance_fn is not None
            and ctx.n_obstacles > 0
            and (ctx.segment == SEGMENT_AVOID or (self.safety_keepout and ctx.obstacles_near))
        )

    def f6_active(self, ctx: StepContext) -> bool:
        """f6 is an objective only in the collision-avoidance segment (Table 1)."""
        return ctx.segment == SEGMENT_AVOID and self.distance_fn is not None and ctx.n_obstacles > 0

    # ------------------------------------------------------------------------------ evaluation
    def evaluate(self, ctx: StepContext, x: np.ndarray) -> Evaluation:
        """Objectives ``F`` (N, 5 or 6) and constraints ``G`` (N, n_g) of commands ``x`` (N, nq)."""
        sc = self.scenario
        x = np.atleast_2d(np.asarray(x, dtype=float))
        n = x.shape[0]
        base_tot = self.base_total(ctx, x)
        v_tot = np.concatenate([base_tot, x[:, 6:]], axis=1)
        q1 = ctx.q[None, :] + v_tot * self.dt
        fk = self.kin.forward(q1)
        r_d = ctx.goal[None, :] - fk.ee_pos
        d1 = row_norm(r_d)
        manip = self.kin.manipulability(q1, fk)
        margin = np.clip(1.0 - np.abs(q1[:, 3:]) / self.qmax, 0.0, 1.0)
        f = [
            self.path_length(fk.ee_pos, ctx.goal) if self.detour else d1,
            1.0 / (1.0 + manip),
            1.0 / (1.0 + row_norm(margin)),
            row_norm(x[:, 3:]),
            row_norm(x[:, :3]),
        ]
        need_dist = (
            self.distance_fn is not None
            and ctx.n_obstacles > 0
            and (self.f6_active(ctx) or self._keepout_active(ctx))
        )
        dist = self.distance_fn(fk) if need_dist else np.zeros((n, self._n_bodies(), 0))
        dist = dist.reshape(n, -1)
        if self.f6_active(ctx):
            f.append(1.0 / row_norm(np.maximum(dist, MIN_DISTANCE)))
        if self.thrust_objective:
            f.append(np.abs(x[:, :6] - ctx.qdot_prev[None, :6]) @ self.thrust_per_dv)

        g = []
        if ctx.segment == SEGMENT_SAFETY:
            ceil = self.ceiling(ctx, d1)  # (N, nq)
            g.append((np.abs(v_tot) - ceil) / sc.eps2)
            if self.safety_rate is not None:
                prev = np.concatenate([ctx.base_total_prev, ctx.qdot_prev[6:]])
                g.append((np.abs(v_tot - prev[None, :]) - self.safety_rate) / self.safety_rate)
        else:
            g.append((np.abs(base_tot - ctx.base_total_prev[None, :]) - sc.eps1) / sc.eps1)
            g.append((np.abs(x[:, 6:] - ctx.qdot_prev[None, 6:]) - sc.eps1) / sc.eps1)
        r_tc = row_norm(q1[:, :3] - self.target_center[None, :])
        g.append(((sc.d_impact - r_tc) / LENGTH_SCALE)[:, None])
        if ctx.segment == SEGMENT_FREE:
            g.append(((f[0] - ctx.progress_reference + STRICT_MARGIN) / LENGTH_SCALE)[:, None])
        if ctx.segment == SEGMENT_SAFETY:
            progress = ctx.d - d1
            g.append(((np.abs(progress - sc.eps2) - sc.eps2) / LENGTH_SCALE)[:, None])
        cos_term = np.cos(sc.approach_angle) * d1 - r_d @ self.e_p
        g.append(((cos_term - self.angle_tolerance) / LENGTH_SCALE)[:, None])
        if self.limit_rows:
            g.append((np.abs(q1[:, 3:]) - self.qmax[None, :]) / ANGLE_SCALE)
        if self.align_funnel is not None:
            phi = self.funnel_excess(fk, ctx.goal)
            g.append(
                (phi - np.maximum(np.asarray(ctx.funnel_excess, float), FUNNEL_SLACK)[None, :]) / ANGLE_SCALE
            )
        if self._keepout_active(ctx):
            g.append(
                (sc.d_critical + self.keepout_margin + self.stopping_distance(ctx, dist) - dist)
                / LENGTH_SCALE
            )
        if ctx.segment == SEGMENT_SAFETY and self.tool_clearance_row:
            tc = self.tool_clearance(fk, ctx.goal)
            normal = -self.e_p
            axis = tool_axis(fk.body_placements[self.ee_body], self.ee_axis)
            cos_b = np.clip(np.abs(axis @ normal), 1e-3, 1.0)
            sin_b = np.sqrt(1.0 - cos_b**2)
            d_n = (fk.ee_pos - ctx.goal[None, :]) @ normal
            lateral = row_norm(r_d - np.outer(r_d @ normal, normal))
            # Farthest contact from r_ef if the tilted EE cylinder dips into the face plane: the rim
            # (r cos(beta) from the tip centre) plus where its lowest side line meets the plane.
            dip = np.maximum(self.ee_radius * sin_b - d_n, 0.0) / cos_b
            spread = lateral + self.ee_radius * cos_b + dip * sin_b
            grasp = spread - (self.grasp_radius - self.grasp_margin)
            no_contact = -tc - self.tool_tolerance
            g.append((np.minimum(no_contact, grasp) / LENGTH_SCALE)[:, None])
        if ctx.target_rows is not None:
            d_t = self.target_distances(ctx, fk)
            room = 0.0
            if self.keepout_brake is not None:  # braking room, as the keep-out rows keep
                closing = np.maximum(ctx.target_rows[3][None, :] - d_t, 0.0) / self.dt
                room = closing**2 / (2.0 * self.keepout_brake)
            g.append((self.target_margin + room - d_t) / LENGTH_SCALE)
        G = np.concatenate(g, axis=1)
        return Evaluation(
            F=np.stack(f, axis=1),
            G=G,
            q_next=q1,
            ee_next=fk.ee_pos,
            d_next=d1,
            manipulability=manip,
            obstacle_distances=dist,
            g_names=self._names_of(ctx),
        )

    def _names_of(self, ctx: StepContext) -> list[str]:
        """:meth:`constraint_names` of ``ctx``, built once per context (a step evaluates it ~6 times)."""
        cached = self._names_cache
        if cached is None or cached[0] is not ctx:
            cached = self._names_cache = (ctx, self.constraint_names(ctx))
        return cached[1]


def ee_link_radius(robot: Any) -> float:
    """Radius (m) of the EE link about its tool axis: a cylinder's or sphere's radius, a mesh's largest
    vertex distance from the axis, half a box's largest side (the tool rows' and the detour's r_link)."""
    shape = robot.body_shapes[robot.ee_body]
    if shape.kind in ("cylinder", "sphere"):
        return float(shape.size[0])
    if shape.kind == "mesh":
        return _radius_about(shape.mesh.vertices, robot.ee_axis)
    return 0.5 * float(max(shape.size))


def _radius_about(vertices: np.ndarray, ee_axis: tuple[int, float] | np.ndarray) -> float:
    """Largest distance (m) of a mesh's vertices from the tool axis through its frame's origin (the EE
    link's radius for the tool rows)."""
    v = np.asarray(vertices, dtype=float)
    if isinstance(ee_axis, tuple):
        return float(np.max(np.linalg.norm(np.delete(v, ee_axis[0], axis=1), axis=1)))
    a = np.asarray(ee_axis, dtype=float)
    return float(np.max(np.linalg.norm(v - np.outer(v @ a, a), axis=1)))


class StepProblem(Problem):
    """pymoo ``Problem`` of one agent step: ``_evaluate`` fills ``out["F"]``, ``out["G"]`` for the population.

    Args:
        evaluator: the vectorised objective/constraint evaluator.
        ctx: this step's context.
    """

    def __init__(self, evaluator: StepEvaluator, ctx: StepContext) -> None:
        self.evaluator = evaluator
        self.ctx = ctx
        xl, xu = evaluator.bounds(ctx)
        n_obj = (6 if evaluator.f6_active(ctx) else 5) + int(evaluator.thrust_objective)
        n_g = len(evaluator.constraint_names(ctx))
        self.n_evals = 0
        super().__init__(n_var=evaluator.nq, n_obj=n_obj, n_ieq_constr=n_g, xl=xl, xu=xu, elementwise=False)

    def evaluate_batch(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(F, G) of the candidates ``X`` (n, nq), counted in :attr:`n_evals` (the array loop's call)."""
        ev = self.evaluator.evaluate(self.ctx, X)
        self.n_evals += X.shape[0]
        return ev.F, ev.G

    def _evaluate(self, X, out, *args, **kwargs):
        out["F"], out["G"] = self.evaluate_batch(X)


__all__ = [
    "ee_link_radius",
    "DISTANCE_MODES",
    "SEGMENT_NAMES",
    "Evaluation",
    "StepContext",
    "StepEvaluator",
    "StepProblem",
    "com_distances",
    "primitive_distances",
]
