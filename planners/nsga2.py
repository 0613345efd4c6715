r"""The paper's NSGA-II trajectory generator as an SB3-style agent (:class:`NSGA2Planner`).

Per agent step (paper Table 1, design §8) the planner reads the observation (q, goal; layout
:class:`~cfsr_gym.envs.observation.ObservationLayout`), builds a :class:`~planners.problem.StepProblem` for
the current segment and runs pymoo's NSGA-II on ``qdot(t+1)``. The problem, its objectives, constraints,
segment rules and every interpretation of the paper are documented in :mod:`planners.problem`. This
module adds the mechanisms below; the measurements that chose their defaults and the variants tried and
rejected are in ``docs/planner_design.md``.

Choice (paper §3 "weighted objectives")
    One solution from the final non-dominated feasible set: objectives are normalised to [0, 1] over that
    set (ideal and nadir of the set; a constant objective counts 0) and the paper's weights (0.3, 0.2,
    0.1, 0.1, 0.1, 0.2) pick the smallest weighted sum (``selection="weighted_sum"``, default) or the
    smallest ASF value (``selection="asf"``, pymoo's ``ASF`` with ``1/w``). The weights of the active
    objectives (f6 only in collision avoidance; f7 with ``fuel_weight``) are renormalised to sum to 1.
    With no feasible candidate pymoo's optimum is the least-infeasible one (smallest summed,
    tolerance-scaled violation); it is used and ``feasible=False`` / ``cv`` are recorded. In the
    collision-avoidance segment, where Table 1 drops the d-decrease constraint, the choice is made among
    the feasible candidates of the final population that do decrease d, when there are any
    (``prefer_progress``, default on; our choice: without it the f1/f6 compromise drifts away from a grasp
    point that lies in the warning zone), and, where two or more obstacles are within d_sphere of the robot,
    among those only the ones that make at least ``avoid_progress`` (default 0.75) of the largest feasible
    decrease of f1 (our choice: in clutter the weighted choice kept picking the candidates of most f6 and
    least progress; with one obstacle the detour's f1 is exact and the choice needs no floor, so the paper
    scenarios plan as before; every candidate kept is feasible, so the keep-out rows still hold).

Fuel-aware choice (our addition, ``fuel_weight``, default 0.1)
    A seventh objective ``f7 = (m_b ||dv_cmd||_1 + I_b ||dw_cmd||_1 / l) / (I_sp g0)``: the fuel (kg) the
    thrusters spend on the change ``qdot_cmd(t+1) - qdot_cmd(t)`` of the base command (:mod:`cfsr_gym.fuel`;
    m_b = dry + full tank, uniform-cube I_b), weighted with ``fuel_weight`` in the choice (the other weights
    keep their ratios). It is the *commanded* part in both tracking modes (``fuel_modes``): in DCT that is
    all the thrusters supply; in DT they also cancel the reaction, which the planner does not model. Why:
    the Pareto choice otherwise jumps anywhere in the ±eps1 box from step to step, and every jump costs
    thrust. ``fuel_weight=0`` restores the paper's six objectives.

DCT that moves the base by the coupling (our reading of eq. 8b/12b, ``dct_base_cap``, ``dct_ceiling_floor``)
    In DCT the closed loop adds ``X_dot_coup = K theta_dot`` to the base reference, so the base drifts with
    the arm's reaction at no thrust; what the thrusters pay for is the *commanded* base motion. The search
    box of the base command is therefore clipped to ``dct_base_cap`` (default 1e-3) of its limits, so the
    arm does the reach and the base follows the coupling, and the arm's safety ceiling (12) is floored at
    ``dct_ceiling_floor`` (default 0.3) of the joint limits, since its entry speeds were sized for a
    base-and-arm approach and would stall the arm alone.

Detour round the keep-out zones (our addition, ``detour``, default on)
    f1 (and the d-decrease row, and prefer-progress) use the length of the shortest path from the EE point
    to the goal outside each obstacle's bounding sphere inflated by what the EE link's surface must keep,
    d_critical + keepout_margin + the link's radius (+ ``detour_pad``, default 0) (:mod:`planners.detour`:
    tangent, great-circle arc, tangent), instead of the straight d. The straight d has a local minimum at
    the keep-out boundary when an obstacle stands beside the approach; this path length has none, so the EE
    is led round the zone on its shorter side before the keep-out rows have to stop it. The segments, the
    safety ceiling and the progress row keep the straight d (the env's). No pad by default (a 1 cm pad
    stalled ReachObstacle-v0 DCT: the arm alone, the base capped, cannot make the wider way round).

Braking room in the keep-out rows (our addition, ``keepout_brake``, default 0.01 m/s^2)
    The rows (10) hold at the one-step prediction only, while the rate box lets a body slow by about eps1
    per step: a link closing on an obstacle at 4 cm/s cannot stop when it reaches the boundary (measured:
    breaches to 0.086-0.070 m and, after the infeasible steps that follow, a wander into a self-collision).
    Each row therefore also keeps the stopping distance ``v^2 / (2 a)`` of its pair's closing speed
    ``v = (d_ob(t) - d_ob(t+1)) / dt`` free (:meth:`planners.problem.StepEvaluator.stopping_distance`), with
    ``a = keepout_brake`` half the base's ``eps1 / dt``, so the allowed closing speed falls as
    ``sqrt(2 a (d_ob - d_critical))`` towards the zone (a look-ahead over the braking horizon).

Keep-out margin (our addition, ``keepout_margin``, default 3 mm)
    The keep-out rows (10) are planned this much beyond d_critical: they hold at the one-step first-order
    prediction, and the tracked motion lands a few mm closer.

Approach funnel (our addition, ``align_funnel``, default on)
    Two constraint rows in every segment (:meth:`planners.problem.StepEvaluator.funnel_excess`): the
    tilt of the EE link from e_p stays below 15°, and the angle of r_d from e_p below a bound that shrinks
    linearly with d from sigma = 60° at ``d >= 0.3 m`` to 30° at the grasp point. Once more than 0.02 rad
    (1.1°) outside a bound, the excess may not grow. Why: without it a start outside the cone arrives along
    the cone's edge with the EE link tilted, and the link hits the grasp face. ``align_funnel=None``
    disables it; ``(d_funnel, tilt_near, tilt_far, cone_near)`` sets the bounds.

Smoothing (paper §2.4, exponential smoothing)
    ``qdot_cmd(t+1) = alpha qdot_sel + (1 - alpha) qdot_cmd(t)``, ``alpha = smoothing`` (default 0.3; 1
    disables it), then clipped to the step's search box; 0.3 damps the step-to-step jitter of the Pareto
    choice, which costs thrust, at a few more steps. The convex combination keeps the rate constraints; if
    it is *more* infeasible than the selected solution (e.g. it loses the d-decrease), the first of the
    blends ``x_smooth + lam (x_sel - x_smooth)``, ``lam = 0.1, 0.2, ..., 1``, that is not is sent
    (``smoothing_fallback``, default on; ``smoothed=False`` in the diagnostics), rather than a full jump
    back to the selection.

Safety-segment rate bound (our addition, ``safety_rate="auto"``)
    Table 1 drops the rate rows (8) in the safety segment; the planner keeps
    ``|r_T_dot(t+1) - r_T_dot(t)| <= eps1`` and ``<= eps2`` for the attitude and joint rates there (eps2
    lets the ceiling fall fast enough). Why: without them the base velocity jumps by up to ~0.009 m/s per
    step, which asks about three times the 10 N thrust limit of the reference; ~0.0029 m/s is what the
    thrusters can follow. ``safety_rate=None`` restores Table 1.

Warm start (our improvement, ``warm_start``, default on)
    The initial population of step t+1 is the previous step's final non-dominated set, mapped to the same
    relative place in the new search box (the box moves with the command every step), the previous
    command, Gaussian jitter around it (sigma = a quarter of the box width) and at least
    ``random_fraction`` (default 0.25) uniform samples; it reaches a given f1 in far fewer generations than
    a uniform start. ``warm_start=False`` gives a uniform initialisation. The run stops after ``n_gen``
    (default 10) generations or earlier, once at least ``min_gen`` (2) have run, a feasible candidate
    exists and the best feasible f1 improved by less than ``f1_tol`` (1e-6) over the last ``patience`` (2)
    generations.

The target's own geometry (our addition, ``target_rows``, ``target_route``, ``target_margin`` 1 cm)
    The paper's rows see the target only as the impact sphere round its centre; a client with an array
    wing overhanging the grasp face (``CFSR/ReachClient-v0``) is hit by the arm on the way in. Two
    mechanisms use the scene's own fcl geometry of the target (mesh or primitive):

    * **Target rows.** Once per step, at q(t), every body whose lower bound lies within TARGET_HORIZON
      (25 cm) of the target gets its exact distance and nearest points
      (:meth:`cfsr_gym.collision.CollisionScene.target_witness`); a candidate's distance is predicted to
      first order, ``d0 + n . (p(t+1) - p(t))`` with ``p`` the nearest body point carried by its body and
      ``n`` the unit normal from the target (exact for a translation off a face; one fcl call per body
      per step, not per candidate), and the row keeps ``target_margin`` plus the braking room of the
      keep-out rows. The end effector has no row within TARGET_EXEMPT (10 cm) of the grasp point: there
      the grasp touches the target, and the tool-clearance row and the funnel govern the contact.
    * **Route.** At the episode's first step, when the end effector's straight line to the goal is not
      clear of the target's non-grasp parts (an EE sphere of link radius + margin + 2 cm; points whose
      nearest target point lies on the grasp face's plane, and those within TARGET_EXEMPT of the goal,
      count as clear), f1 follows the shortest clear route of :func:`planners.detour.witness_route`
      (a pre-grasp point on the approach axis, optionally after a via point) instead; each waypoint is
      dropped once reached (3 cm) or once the next one is in clear sight. On the cube target the straight
      line is always clear, so the paper scenarios plan exactly as before (same steps, accuracy and fuel).


Presets
    ``preset="paper"`` (``PlannerConfig.paper()``, :data:`planners.config.PAPER_PRESET`) is the paper's
    formulation alone: f1-f6 with its weights,
    Table 1's rows with design §8's readings (rates (8), impact, d-decrease, approach angle (9), keep-out
    (10) in collision avoidance, ceiling (12) and progress (13)-(14) in safety) and plain exponential
    smoothing; every addition above (f7, the funnel, the safety-rate rows, prefer-progress, the
    smoothing fallback, the detour, the braking room, the target rows and route)
    and the limit, tool-clearance and safety-segment keep-out rows of
    :mod:`planners.problem` are off. ``preset="default"`` keeps them.

Determinism
    Each step's pymoo seed and initial-population draws come from ``SeedSequence((seed, episode, step))``,
    so the same seed on the same observations gives identical actions, independent of wall time.

The planner only uses the env's planning view (``env.unwrapped.planning_view()``: nominal model, scene,
parameters), never the plant truth.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from pymoo.algorithms.moo.nsga2 import NSGA2
from pymoo.core.termination import NoTermination
from pymoo.decomposition.asf import ASF
from pymoo.util.nds.non_dominated_sorting import NonDominatedSorting

from cfsr_gym.envs.observation import ObservationLayout
from cfsr_gym.envs.task import SEGMENT_AVOID, SEGMENT_SAFETY, segment_of
from cfsr_gym.kinematics import BatchKinematics
from cfsr_gym.util import row_norm
from planners.config import PlannerConfig, _checked_engine
from planners.detour import witness_route
from planners.ga import ArrayNSGA2
from planners.problem import (
    StepContext,
    StepEvaluator,
    StepProblem,
    com_distances,
    primitive_distances,
)

#: Blend factors from the smoothed command (0) to the selected one (1) tried when smoothing breaks a row.
BLEND_GRID = np.linspace(0.0, 1.0, 11)
#: Bodies nearer the target than this (m, lower bound) at t get a linearised target row.
TARGET_HORIZON = 0.25
#: Within this distance (m) of the grasp point the end effector has no target row (the grasp touches the
#: target; the tool-clearance row and the approach funnel govern the contact) and the route's points
#: are not checked.
TARGET_EXEMPT = 0.1
#: Extra clearance (m) of the route's end-effector spheres beyond the EE link's radius and the margin.
ROUTE_PAD = 0.02
#: The route's next waypoint is passed once the end effector is this close (m) to it.
ROUTE_REACHED = 0.03


@dataclass
class PlannerState:
    """Mutable per-episode state of the planner (returned by :meth:`NSGA2Planner.predict`)."""

    qdot_cmd: np.ndarray
    """Last command qdot (nq,) (= action times velocity limits; nq = 6 + n, 12 for the paper robot)."""
    base_total: np.ndarray
    """Last total base velocity (6,): the command, plus the coupling velocity in DCT."""
    qdot_entry: np.ndarray | None = None
    """|command| on entering the safety segment; None outside it."""
    pareto_x: np.ndarray | None = None
    """Previous step's final non-dominated set (M, nq) in box coordinates ([-1, 1] over its search box),
    for the warm start."""
    step: int = 0
    episode: int = 0


@dataclass
class StepDiagnostics:
    """What one planning step did (also appended to :attr:`NSGA2Planner.history`)."""

    step: int
    segment: int
    d: float
    d_pred: float
    feasible: bool
    cv: float
    objectives: np.ndarray
    """Chosen f1..f7 (7,), NaN for an inactive f6 or f7."""
    n_gen: int
    n_evals: int
    time_s: float
    qdot_cmd: np.ndarray
    action: np.ndarray
    smoothed: bool
    violated: list[str] = field(default_factory=list)

    def as_dict(self) -> dict[str, Any]:
        out = {}
        for k, v in self.__dict__.items():
            out[k] = v.tolist() if isinstance(v, np.ndarray) else v
        return out


def _read_only(a: np.ndarray) -> np.ndarray:
    view = a.view()
    view.flags.writeable = False
    return view


def _planning_view(source: Any) -> Any:
    """The planning view of an env, a wrapped env, an SB3 VecEnv or a view itself."""
    if hasattr(source, "robot_params") and hasattr(source, "nominal"):
        return source
    for env in (source, getattr(source, "unwrapped", None)):
        if env is not None and hasattr(env, "planning_view"):
            return env.planning_view()
    if hasattr(source, "envs"):  # SB3 DummyVecEnv
        return source.envs[0].unwrapped.planning_view()
    if hasattr(source, "env_method"):  # SB3 SubprocVecEnv
        return source.env_method("planning_view", indices=[0])[0]
    raise TypeError(f"cannot get a planning view from {type(source).__name__}: it has no planning_view()")


class NSGA2Planner:
    """NSGA-II trajectory generator of Seddaoui & Saaj as an SB3-compatible policy.

    Args:
        env: the env (or wrapper, SB3 VecEnv, or a planning view) whose ``planning_view()`` it reads on
            every episode start.
        config: the settings (:class:`planners.config.PlannerConfig`; :meth:`PlannerConfig.paper` for the
            paper's formulation alone). Default ``PlannerConfig()``.
        **settings: any :class:`~planners.config.PlannerConfig` field, as keyword arguments: they make the
            config (``NSGA2Planner(env, seed=1, preset="paper")``) or replace those fields of ``config``.
    """

    def __init__(self, env: Any, config: PlannerConfig | None = None, **settings: Any) -> None:
        unknown = sorted(set(settings) - {f.name for f in dataclasses.fields(PlannerConfig)})
        if unknown:
            raise TypeError(
                f"NSGA2Planner got unknown settings {unknown}; the settings are PlannerConfig's fields: "
                f"{', '.join(f.name for f in dataclasses.fields(PlannerConfig))}"
            )
        c = (
            PlannerConfig(**settings)
            if config is None
            else config.replace(**settings)
            if settings
            else config
        )
        self.config = c
        self.preset = c.preset
        self.engine = _checked_engine(c.engine)
        self.env = env
        # every setting as an attribute of the same name (typed by the config), except the two the episode
        # resolves (weights -> the scenario's when None, tracking -> the view's when None) and the engine
        for f in dataclasses.fields(c):
            if f.name not in ("weights", "tracking", "engine", "preset"):
                setattr(self, f.name, getattr(c, f.name))
        self.weights_arg = None if c.weights is None else np.asarray(c.weights, dtype=float)
        self.tracking_arg = c.tracking
        self.history: list[StepDiagnostics] = []
        self.last_info: StepDiagnostics | None = None
        self._state: PlannerState | None = None
        self._last_ctx: StepContext | None = None
        self._episode = -1
        self.view = None

    # ------------------------------------------------------------------------------ setup per episode
    def reset(
        self,
        view: Any | None = None,
        qdot0: np.ndarray | None = None,
        obstacle_slots: np.ndarray | None = None,
    ) -> PlannerState:
        """Start an episode: re-read the planning view and clear the state.

        Args:
            view: a planning view; default ``env``'s.
            qdot0: the velocity the robot has now (the first step's "previous command").
            obstacle_slots: the observation's obstacle field (K×4: centre, bounding radius) used by the
                ``"com"`` and ``"capsule"`` distances; default the view's obstacle objects.
        """
        self.view = view if view is not None else _planning_view(self.env)
        v = self.view
        self.scenario = v.scenario
        self.robot_params = v.robot_params
        vlim = getattr(v, "velocity_limits", None)
        if vlim is None:
            vlim = v.robot_params.velocity_limits_for(v.nominal.n_joints)
        self.vmax = np.asarray(vlim, dtype=float)
        self.dt = float(v.agent_dt)
        self.tracking = self.tracking_arg or getattr(v, "tracking", "DT")
        self.layout: ObservationLayout = getattr(v, "layout", None) or ObservationLayout()
        self.nominal = v.nominal
        self.kin = BatchKinematics(self.nominal)
        #: Decision variables per step: 6 base + n joint velocities.
        self.nq = self.nominal.nq
        self.weights = (
            self.weights_arg if self.weights_arg is not None else np.asarray(self.scenario.weights, float)
        )
        if obstacle_slots is not None:
            slots = np.asarray(obstacle_slots, dtype=float).reshape(-1, 4)
            slots = slots[np.any(slots != 0.0, axis=1)]
            self._centers, self._radii = slots[:, :3].copy(), slots[:, 3].copy()
        else:
            spheres = [_bounding_sphere(o) for o in (getattr(v, "obstacles", None) or [])]
            self._centers = np.array([c for c, _ in spheres]).reshape(-1, 3)
            self._radii = np.array([r for _, r in spheres])
        self._distance_fn, self._n_obstacles = self._make_distance_fn(getattr(v, "scene", None))
        if not self.avoid_obstacles:  # ablation (paper Figs. 18-19): the planner ignores obstacles
            self._distance_fn, self._n_obstacles = None, 0
        scene = getattr(v, "scene", None)
        self.evaluator = StepEvaluator.from_config(
            self.config,
            self.kin,
            self.robot_params,
            self.scenario,
            self.dt,
            self._distance_fn,
            grasp_radius=float(getattr(scene, "grasp_radius", 0.05)),
            safety_rate=self._safety_rate(),
            velocity_limits=self.vmax,
            tracking=self.tracking,
            detour_spheres=self._detour_spheres(v),
        )
        has_target = scene is not None and getattr(scene, "_target_index", None) is not None
        self._scene = scene if has_target else None
        self._route: np.ndarray | None = None  # computed at the episode's first plan
        self._episode += 1
        q0 = np.zeros(self.nq) if qdot0 is None else np.asarray(qdot0, dtype=float)
        self._state = PlannerState(qdot_cmd=q0.copy(), base_total=q0[:6].copy(), episode=self._episode)
        return self._state

    @property
    def obstacle_centers(self) -> np.ndarray:
        """(K, 3) centres of the obstacles the planner avoids, as :meth:`reset` read them (read-only)."""
        return _read_only(self._centers)

    @property
    def obstacle_radii(self) -> np.ndarray:
        """(K,) radii of those obstacles (0 for non-spheres; read-only)."""
        return _read_only(self._radii)

    def _safety_rate(self) -> np.ndarray | None:
        if isinstance(self.safety_rate, str):
            if self.safety_rate != "auto":
                raise ValueError(
                    f"safety_rate must be 'auto', None, a number or {self.nq} numbers, "
                    f"got {self.safety_rate!r}"
                )
            sc = self.scenario
            return np.array([sc.eps1] * 3 + [sc.eps2] * (self.nq - 3))
        if self.safety_rate is None:
            return None
        rate = np.asarray(self.safety_rate, float)
        if rate.ndim and rate.shape != (self.nq,):
            raise ValueError(
                f"safety_rate must be a number or {self.nq} numbers (6 + n), got shape {rate.shape}"
            )
        return np.broadcast_to(rate, (self.nq,))

    def _detour_spheres(self, view: Any) -> tuple[np.ndarray, np.ndarray] | None:
        """Bounding spheres (centres, radii) of the obstacles f1 goes round; None without a detour."""
        if not (self.detour and self.avoid_obstacles and self._n_obstacles > 0):
            return None
        obstacles = list(getattr(view, "obstacles", None) or [])
        if not obstacles:  # only the observation's slots: centre and bounding radius
            return self._centers.copy(), self._radii.copy()
        spheres = [_bounding_sphere(o) for o in obstacles]
        return np.array([c for c, _ in spheres]).reshape(-1, 3), np.array([r for _, r in spheres])

    def _make_distance_fn(self, scene):
        mode = self.distance_mode
        if mode == "mesh":
            if scene is None:
                raise ValueError(
                    "distance_mode='mesh' needs the view's collision scene; use 'capsule' or 'com'"
                )
            n_obs = len(scene.obstacle_names)
            return (lambda fk: scene.obstacle_distances_batch(fk.body_placements)), n_obs
        n_obs = len(self._centers)
        if n_obs == 0:
            return None, 0
        if mode == "com":
            return (lambda fk: com_distances(fk, self._centers, self._radii)), n_obs
        shapes, names = self.nominal.body_shapes, self.nominal.body_names
        return (lambda fk: primitive_distances(fk, shapes, self._centers, self._radii, names)), n_obs

    # ------------------------------------------------------------------------------ one step
    def context(self, q: np.ndarray, goal: np.ndarray, state: PlannerState) -> StepContext:
        """The step context at configuration ``q`` (segment from d and obstacle distances at t)."""
        sc = self.scenario
        fk = self.kin.forward(q[None])
        d = float(np.linalg.norm(goal - fk.ee_pos[0]))
        near, dist = False, None
        if self._distance_fn is not None and self._n_obstacles > 0:
            dist = self._distance_fn(fk).reshape(-1)
            near = bool(np.min(dist) < sc.d_sphere)
        # One rule for env and planner (cfsr_gym.envs.task.segment_of): safety first.
        segment = segment_of(d, 0.0 if near else np.inf, sc)
        if segment == SEGMENT_SAFETY:
            if state.qdot_entry is None:
                state.qdot_entry = np.abs(np.concatenate([state.base_total, state.qdot_cmd[6:]]))
        else:
            state.qdot_entry = None
        if self.target_route and self._scene is not None:
            self._update_route(fk.ee_pos[0], goal)
        target_rows = self._target_rows(fk, d) if self.target_rows and self._scene is not None else None
        d_path = float(self.evaluator.path_length(fk.ee_pos, goal)[0]) if self.evaluator.detour else None
        coupling = self.nominal.coupling_matrix(q) if self.tracking == "DCT" else None
        excess = tuple(self.evaluator.funnel_excess(fk, goal)[0]) if self.align_funnel else (0.0, 0.0)
        return StepContext.make(
            q=q,
            qdot_prev=state.qdot_cmd,
            base_total_prev=state.base_total,
            goal=goal,
            d=d,
            segment=segment,
            obstacles_near=near,
            n_obstacles=self._n_obstacles,
            coupling=coupling,
            qdot_entry=state.qdot_entry,
            tracking=self.tracking,
            funnel_excess=excess,
            d_path=d_path,
            obstacle_distances=dist,
            target_rows=target_rows,
        )

    # ------------------------------------------------------------------------------ the target's geometry
    def _target_rows(self, fk, d: float) -> tuple | None:
        """Rows of the bodies within TARGET_HORIZON of the target at t (StepContext.target_rows)."""
        names = self._scene.body_names
        placements = {n: fk.body_placements[n][0] for n in names}
        dist, p_body, p_obj = self._scene.target_witness(placements, TARGET_HORIZON)
        keep = np.isfinite(dist)
        if d < TARGET_EXEMPT:  # the tool (every body on the EE's joint) may touch at the grasp point
            for body in self.nominal.tool_bodies:
                keep[names.index(body)] = False
        idx = np.flatnonzero(keep)
        if not len(idx):
            return None
        kin_names = list(self.kin.robot.body_names)
        bodies = np.array([kin_names.index(names[i]) for i in idx])
        p_local, normal = np.empty((len(idx), 3)), np.empty((len(idx), 3))
        for j, i in enumerate(idx):
            T = placements[names[i]]
            p_local[j] = T[:3, :3].T @ (p_body[i] - T[:3, 3])
            n = p_body[i] - p_obj[i]
            normal[j] = n / max(float(np.linalg.norm(n)), 1e-12)
        return bodies, p_local, normal, dist[idx].copy(), p_body[idx].copy()

    def _route_clear(self, points: np.ndarray) -> np.ndarray:
        """True where an end-effector sphere (link radius + target margin + ROUTE_PAD) clears the target's
        non-grasp parts: the point's distance to the target exceeds the radius, or equals its height in
        front of the grasp face's plane (its nearest target point is on that plane: the approach to the
        face itself is the funnel's and the tool-clearance row's). Obstacles are f1's sphere detour's."""
        radius = self.evaluator.ee_radius + self.target_margin + ROUTE_PAD
        dist = self._scene.sphere_target_distances(points, 0.0)
        height = (points - self._route_goal[None]) @ -np.asarray(self.scenario.approach_direction, float)
        return (dist > radius) | ((height > 0.0) & (np.abs(dist - height) < 1e-3))

    def _update_route(self, ee: np.ndarray, goal: np.ndarray) -> None:
        """At the episode's first step: the route past the target (or none, if the straight line is clear);
        then drop each waypoint once reached or once the next one is in clear sight (string pulling)."""
        if self._route is None:
            self._route_goal = np.asarray(goal, float).copy()
            e_p = self.scenario.approach_direction
            route = witness_route(ee, goal, e_p, self._route_clear, TARGET_EXEMPT)
            self._route = np.asarray(goal, float)[None] if route is None else route[1:]
        while len(self._route) > 1:
            nxt = self._route[1]
            seg = ee[None] + np.linspace(0.0, 1.0, 12)[:, None] * (nxt - ee)[None]
            seg = seg[row_norm(seg - goal[None]) > TARGET_EXEMPT]
            if np.linalg.norm(self._route[0] - ee) < ROUTE_REACHED or (
                len(seg) == 0 or bool(np.all(self._route_clear(seg)))
            ):
                self._route = self._route[1:]
            else:
                break
        self.evaluator.set_route(self._route)

    def initial_population(self, problem: StepProblem, state: PlannerState, rng: np.random.Generator):
        xl, xu = problem.xl, problem.xu
        n = self.pop_size
        if not self.warm_start:
            return xl + rng.random((n, self.nq)) * (xu - xl)
        seeds = [np.clip(state.qdot_cmd, xl, xu)[None]]
        if state.pareto_x is not None and len(state.pareto_x):
            k = min(len(state.pareto_x), n // 2)
            # Same place relative to the box: the box moves with the command every step, and clipping
            # the old points into it would pile them up on its faces.
            seeds.append(0.5 * (xl + xu) + state.pareto_x[:k] * 0.5 * (xu - xl))
        x = np.concatenate(seeds)
        n_rand = max(int(round(self.random_fraction * n)), n - len(x) - (n // 4))
        n_jit = max(n - len(x) - n_rand, 0)
        jit = np.clip(state.qdot_cmd + rng.normal(size=(n_jit, self.nq)) * 0.25 * (xu - xl), xl, xu)
        rand = xl + rng.random((n - len(x) - n_jit, self.nq)) * (xu - xl)
        return np.concatenate([x, jit, rand])[:n]

    def _choose(self, F: np.ndarray) -> int:
        w = self.weights[: F.shape[1]]
        if self.evaluator.thrust_objective:
            w = np.r_[self.weights[: F.shape[1] - 1], self.fuel_weight]
        w = w / w.sum()
        lo, hi = F.min(axis=0), F.max(axis=0)
        span = hi - lo
        nf = np.where(span > 1e-15, (F - lo) / np.where(span > 1e-15, span, 1.0), 0.0)
        if self.selection == "asf":
            return int(ASF().do(nf, 1.0 / w).argmin())
        return int(np.argmin(nf @ w))

    def _zones_in_play(self, ctx: StepContext) -> int:
        """How many obstacles some body is within d_sphere of at t."""
        if ctx.obstacle_distances is None or ctx.n_obstacles == 0:
            return 0
        per_obstacle = np.asarray(ctx.obstacle_distances).reshape(-1, ctx.n_obstacles).min(axis=0)
        return int(np.sum(per_obstacle < self.scenario.d_sphere))

    def _prefer_progress(self, pop, ctx: StepContext, X: np.ndarray, F: np.ndarray):
        """Collision-avoidance segment: choose among the feasible candidates that decrease d (f1's length:
        the detour path length with ``detour``), if any.

        Table 1 drops the d-decrease constraint here so that the arm can step back to get round an
        obstacle; we keep it as a preference (our choice), so d still falls whenever that is possible
        without breaking the keep-out rows. Returns the non-dominated subset used for the choice.
        """
        feas = pop.get("CV")[:, 0] <= 0
        Xp, Fp = pop.get("X")[feas], pop.get("F")[feas]
        closer = Fp[:, 0] < ctx.progress_reference
        if not closer.any():
            return X, F
        Xc, Fc = Xp[closer], Fp[closer]
        if self._zones_in_play(ctx) >= 2:  # a progress floor; the best candidate always stays
            gain = ctx.progress_reference - Fc[:, 0]
            keep = gain >= self.avoid_progress * gain.max()
            Xc, Fc = Xc[keep], Fc[keep]
        front = NonDominatedSorting().do(Fc, only_non_dominated_front=True)
        return Xc[front], Fc[front]

    def plan(
        self, q: np.ndarray, goal: np.ndarray, state: PlannerState
    ) -> tuple[np.ndarray, StepDiagnostics]:
        """One NSGA-II step from configuration ``q`` towards ``goal``; updates ``state`` in place.

        Returns:
            The normalised action (nq,) float32 and the step's diagnostics.
        """
        t0 = time.perf_counter()
        ctx = self.context(np.asarray(q, float), np.asarray(goal, float), state)
        self._last_ctx = ctx
        problem = StepProblem(self.evaluator, ctx)
        ss = np.random.SeedSequence((self.seed, state.episode, state.step))
        pymoo_seed, pop_seed = (int(s) for s in ss.generate_state(2))
        x0 = self.initial_population(problem, state, np.random.default_rng(pop_seed))
        if self.engine == "array":
            algo = ArrayNSGA2(problem.evaluate_batch, problem.xl, problem.xu, x0, pymoo_seed)
        else:
            algo = NSGA2(pop_size=self.pop_size, sampling=x0, eliminate_duplicates=False, output=None)
            algo.setup(problem, termination=NoTermination(), seed=pymoo_seed, verbose=False)
        best_hist: list[float] = []
        n_gen = 0
        while n_gen < self.n_gen:
            algo.next()
            n_gen += 1
            opt = algo.opt
            feas = opt.get("CV")[:, 0] <= 0
            best_hist.append(float(np.min(opt.get("F")[feas, 0])) if feas.any() else np.inf)
            if (
                self.patience > 0
                and n_gen >= max(self.min_gen, self.patience + 1)
                and np.isfinite(best_hist[-1])
                and best_hist[-1 - self.patience] - best_hist[-1] < self.f1_tol
            ):
                break
        opt = algo.opt
        X, F, CV = opt.get("X"), opt.get("F"), opt.get("CV")[:, 0]
        feasible = bool((CV <= 0).any())
        state.pareto_x = np.clip(
            (X - 0.5 * (problem.xl + problem.xu)) / (0.5 * (problem.xu - problem.xl)), -1, 1
        )
        if feasible and ctx.segment == SEGMENT_AVOID and self.prefer_progress:
            X, F = self._prefer_progress(algo.pop, ctx, X, F)
        i = self._choose(F) if feasible else int(np.argmin(CV))
        x_sel = X[i]

        # Exponential smoothing; where the smoothed command is more infeasible than the selection, the
        # nearest point towards the selection that is not (a full jump back to x_sel costs thrust).
        alpha = self.smoothing
        x_smooth = np.clip(alpha * x_sel + (1 - alpha) * state.qdot_cmd, problem.xl, problem.xu)
        lam = BLEND_GRID[:, None]
        blend = np.clip(x_smooth[None] + lam * (x_sel - x_smooth)[None], problem.xl, problem.xu)
        blend[-1] = x_sel
        # each blend row and the command it becomes once sent (float32 action, rescaled), in one batch
        actions = np.clip(blend / self.vmax, -1.0, 1.0).astype(np.float32)
        sent = actions.astype(np.float64) * self.vmax
        nb = len(blend)
        ev_all = self.evaluator.evaluate(ctx, np.concatenate([blend, sent]))
        cv = np.maximum(ev_all.G[:nb], 0.0).sum(axis=1)
        k = int(np.flatnonzero(cv <= cv[-1] + 1e-12)[0]) if self.smoothing_fallback else 0
        smoothed = k == 0
        action, x_cmd = actions[k], sent[k]
        ev_cmd = ev_all.take(nb + k)

        state.qdot_cmd = x_cmd
        state.base_total = self.evaluator.base_total(ctx, x_cmd[None])[0]
        state.step += 1
        f = np.full(7, np.nan)
        f[:5] = ev_cmd.F[0, :5]
        if self.evaluator.f6_active(ctx):
            f[5] = ev_cmd.F[0, 5]
        if self.evaluator.thrust_objective:
            f[6] = ev_cmd.F[0, -1]
        g = ev_cmd.G[0]
        diag = StepDiagnostics(
            step=state.step - 1,
            segment=ctx.segment,
            d=ctx.d,
            d_pred=float(ev_cmd.d_next[0]),
            feasible=bool(np.all(g <= 0)),
            cv=float(np.maximum(g, 0).sum()),
            objectives=f,
            n_gen=n_gen,
            n_evals=problem.n_evals,
            time_s=time.perf_counter() - t0,
            qdot_cmd=x_cmd.copy(),
            action=action.copy(),
            smoothed=smoothed,
            violated=[n for n, v in zip(ev_cmd.g_names, g, strict=True) if v > 0],
        )
        self.last_info = diag
        self.history.append(diag)
        return action, diag

    def follow(self, action: np.ndarray, state: PlannerState | None = None) -> None:
        """Make ``action`` (normalised, nq) the command the planner sent at its last :meth:`plan`.

        DAgger's labelling rule (:mod:`training.distill`): the planner plans at every state the learner
        visits, its action is the label, and the command the env actually received becomes the planner's
        "previous command", so that its smoothing, its rate box and its safety-segment entry speed follow the
        trajectory flown, not the one it would have flown. Following its own action changes nothing.
        """
        state = state if state is not None else self._state
        if state is None or getattr(self, "_last_ctx", None) is None:
            raise RuntimeError("follow() needs a plan() first (call predict on the episode's observation)")
        a = np.asarray(action, dtype=np.float64).reshape(-1)
        if a.shape != (self.nq,) or not np.all(np.isfinite(a)):
            raise ValueError(f"action must be {self.nq} finite numbers, got shape {a.shape}")
        x = np.clip(a, -1.0, 1.0).astype(np.float32).astype(np.float64) * self.vmax
        state.qdot_cmd = x
        state.base_total = self.evaluator.base_total(self._last_ctx, x[None])[0]

    # ------------------------------------------------------------------------------ SB3 policy API
    def predict(
        self,
        observation: np.ndarray | dict,
        state: PlannerState | None = None,
        episode_start: np.ndarray | bool | None = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, PlannerState]:
        """SB3 ``PolicyPredictor`` interface: one observation (or a batch of one) -> (action, state).

        ``deterministic`` is accepted for compatibility; the planner is deterministic given its seed.
        """
        if isinstance(observation, dict):
            observation = observation["observation"]
        obs = np.asarray(observation, dtype=np.float64)
        batched = obs.ndim == 2
        if batched and obs.shape[0] != 1:
            raise ValueError(f"NSGA2Planner plans one env at a time; got a batch of {obs.shape[0]}")
        flat = obs[0] if batched else obs
        if flat.ndim != 1 or not np.all(np.isfinite(flat)):
            raise ValueError(
                f"observation must be a finite 1-D vector (or batch of 1), got shape {obs.shape}"
            )
        start = episode_start is not None and bool(np.any(episode_start))
        if start or (state is None and self._state is None) or self.view is None:
            view = _planning_view(self.env)
            fields = (getattr(view, "layout", None) or ObservationLayout()).decode(flat)
            layout = getattr(view, "layout", None) or ObservationLayout()
            state = self.reset(view=view, obstacle_slots=layout.obstacle_spheres(fields))
            qdot = np.clip(fields["qdot"], -self.vmax, self.vmax)
            state.qdot_cmd, state.base_total = qdot.copy(), qdot[:6].copy()
        elif state is None:
            state = self._state
        fields = self.layout.decode(flat)
        goal = fields["goal"] if np.any(fields["goal"]) else np.asarray(self.scenario.grasp_point, float)
        action, _ = self.plan(fields["q"], goal, state)
        self._state = state
        return (action[None] if batched else action), state


def _bounding_sphere(o: Any) -> tuple[np.ndarray, float]:
    """Centre and radius (m) of a sphere holding obstacle ``o`` (``Obstacle.bounding_sphere``)."""
    center, radius = o.bounding_sphere()
    return np.asarray(center, dtype=float), float(radius)


__all__ = ["NSGA2Planner", "PlannerState", "StepDiagnostics"]
