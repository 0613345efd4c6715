"""The greedy reaching agent (``greedy`` in ``cfsr-evaluate``): obstacle-blind damped-least-squares EE
reaching, the cheap reference and the prior of the residual learners (:mod:`training.residual`)."""

from __future__ import annotations

from typing import Any

import numpy as np

from cfsr_gym.envs.observation import ObservationLayout
from cfsr_gym.envs.task import APPROACH_STANDOFF, APPROACH_STANDOFF_GAIN, approach_vector
from cfsr_gym.kinematics import BatchKinematics
from planners.detour import detour_length
from planners.problem import ee_link_radius


class GreedyReachAgent:
    """Weighted damped-least-squares reaching: move the EE to the grasp point along e_p.

    ``a = W J_aᵀ (J_a W J_aᵀ + λ² I)⁻¹ v_des`` with ``J_a = J_ee[:3] · diag(velocity_limits)`` (Jacobian of
    the nominal model, in normalised-action units), ``v_des = min(gain · d', v_max) · r_d' / d'`` towards an
    aim point ``r_ef − e_p · min(standoff, standoff_gain · lateral error)`` (``d'`` its distance), so the EE
    lines up with the approach direction before closing in, and ``W`` favouring the arm over the base
    (``base_weight``) to save fuel; clipped to ``[-1, 1]``. It reads only the nominal model
    (``env.unwrapped.planning_view()``) and ignores obstacles: a cheap reference, not an avoidance planner.

    Args:
        env: the env (or wrapper) it acts in.
        gain: proportional gain on d (1/s).
        v_max: EE speed ceiling (m/s).
        damping: λ of the damped least squares (in m/s of EE speed per unit action).
        base_weight: weight of the 6 base coordinates relative to the n joints (1).
        standoff: largest offset (m) of the aim point before the goal along the approach direction e_p.
        standoff_gain: aim-point offset per metre of lateral error (1); the offset is
            ``min(standoff, standoff_gain * lateral)``, so the EE lines up with e_p, then closes in.
    """

    def __init__(
        self,
        env: Any,
        gain: float = 0.5,
        v_max: float = 0.03,
        damping: float = 0.01,
        base_weight: float = 0.3,
        standoff: float = APPROACH_STANDOFF,
        standoff_gain: float = APPROACH_STANDOFF_GAIN,
    ) -> None:
        self.env = env
        self.gain, self.v_max, self.damping = float(gain), float(v_max), float(damping)
        self.base_weight = float(base_weight)
        self.standoff, self.standoff_gain = float(standoff), float(standoff_gain)
        self._view = None

    def _reset(self) -> None:
        view = self.env.unwrapped.planning_view()
        self._view = view
        self.model = view.nominal
        self.layout: ObservationLayout = view.layout
        self.vlim = np.asarray(view.velocity_limits, dtype=float)
        self.w = np.r_[np.full(6, self.base_weight), np.ones(self.model.n_joints)]
        e_p = np.asarray(view.scenario.approach_direction, dtype=float)
        self.e_p = e_p / np.linalg.norm(e_p)

    def predict(
        self,
        observation: np.ndarray | dict,
        state: Any = None,
        episode_start: Any = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, Any]:
        """SB3 ``predict`` for one observation (or a batch of one)."""
        if self._view is None or (episode_start is not None and bool(np.any(episode_start))):
            self._reset()
        if isinstance(observation, dict):
            observation = observation["observation"]
        obs = np.asarray(observation, dtype=np.float64)
        if obs.shape[-1] != self.layout.size:
            raise ValueError(
                f"observation must have last dimension {self.layout.size}, got shape {obs.shape}"
            )
        flat, sl = obs.reshape(-1, obs.shape[-1])[0], self.layout.slices  # the two fields it reads
        a = self._action(flat[sl["q"]], flat[sl["goal_vec"]])
        return (a[None] if obs.ndim == 2 else a), state

    def _aim(self, r_d: np.ndarray) -> np.ndarray:
        """The vector to the aim point: a pre-grasp point on the approach line that slides into the goal as
        the lateral error shrinks, so the EE arrives along e_p instead of brushing the target face."""
        return approach_vector(r_d, self.e_p, self.standoff, self.standoff_gain)

    def _ee_velocity(self, r_aim: np.ndarray) -> np.ndarray:
        """``v_des = min(gain · d', v_max) · r_d' / d'`` (m/s) along ``r_aim`` (its length d')."""
        d = float(np.linalg.norm(r_aim))
        return np.zeros(3) if d < 1e-9 else min(self.gain * d, self.v_max) * r_aim / d

    def _solve(self, rows: np.ndarray, targets: np.ndarray) -> np.ndarray:
        """Weighted damped least squares ``a = W Aᵀ (A W Aᵀ + λ² I)⁻¹ b`` of the task rows ``A a = b`` (A in
        normalised-action units), clipped to [-1, 1]."""
        aw = rows * self.w
        a = aw.T @ np.linalg.solve(aw @ rows.T + self.damping**2 * np.eye(len(targets)), targets)
        return np.clip(a, -1.0, 1.0).astype(np.float32)

    def _action(self, q: np.ndarray, r_d: np.ndarray) -> np.ndarray:
        j_a = self.model.ee_jacobian(q)[:3] * self.vlim
        return self._solve(j_a, self._ee_velocity(self._aim(r_d)))


class NavigationReachAgent(GreedyReachAgent):
    """The greedy reach with obstacle avoidance: a navigation function for the EE and repulsion for every
    body (``navigation`` in ``cfsr-evaluate``), the cheap reactive reference of the avoidance tasks.

    Two changes to :class:`GreedyReachAgent`'s damped least squares, both reading only the planning view
    (nominal model, the obstacles, the collision scene; no search, no lookahead):

    * **EE direction.** The EE moves down the gradient of the shortest path length from it to the aim point
      round each obstacle's bounding sphere inflated by ``d_critical`` + the EE link's radius + ``pad``
      (:func:`planners.detour.detour_length`, the planner's f1 detour; a navigation function in the sense of
      Rimon & Koditschek 1992: no local minimum but the goal for one sphere), at the greedy speed law on
      that path length. Where the straight line is clear, this is the greedy reach.
    * **Body repulsion** (Khatib 1986's control points, as a task row instead of a force): every body
      whose surface comes within ``influence`` of an obstacle (fcl's nearest points in the view's scene)
      adds the row ``n · J_p a = gain_repulse · (influence − d)`` (``n`` the unit vector from the obstacle's
      nearest point to the body's, ``J_p`` the body point's Jacobian), weighted by ``weight_repulse``
      against the EE's rows, so a forearm or the base backs away from a keep-out zone the EE's path clears.

    With no obstacle it is exactly :class:`GreedyReachAgent`. Like any reactive controller it can stall
    where repulsion and attraction balance (an obstacle at the grasp point) and it sees nothing of the target
    but the approach line. Parameters as chosen on development seeds (docs/choices.md).

    Args:
        env: the env (or wrapper) it acts in.
        pad: extra inflation (m) of the EE's detour spheres.
        influence: surface distance (m) below which a body is pushed away from an obstacle (> d_critical).
        gain_repulse: push-back speed per metre inside ``influence`` (1/s).
        weight_repulse: weight of a repulsion row against the EE's rows (1).
        **kwargs: :class:`GreedyReachAgent`'s gains.
    """

    #: Step (m) of the detour gradient's central differences.
    _DETOUR_STEP = 1e-4

    def __init__(
        self,
        env: Any,
        pad: float = 0.04,
        influence: float = 0.13,
        gain_repulse: float = 0.5,
        weight_repulse: float = 3.0,
        **kwargs: Any,
    ) -> None:
        super().__init__(env, **kwargs)
        self.pad, self.influence = float(pad), float(influence)
        self.gain_repulse, self.weight_repulse = float(gain_repulse), float(weight_repulse)
        for name in ("pad", "influence", "gain_repulse", "weight_repulse"):
            value = getattr(self, name)
            if not np.isfinite(value) or value < 0.0:
                raise ValueError(f"NavigationReachAgent {name} must be a finite number >= 0, got {value}")

    def _reset(self) -> None:
        super()._reset()
        view = self._view
        sc = view.scenario
        if self.influence <= sc.d_critical:
            raise ValueError(
                f"NavigationReachAgent influence ({self.influence} m) must exceed the keep-out distance "
                f"d_critical ({sc.d_critical} m), or no body is pushed out before it breaches"
            )
        self.kin = BatchKinematics(self.model)
        self.scene = view.scene  # the view's own copy (planning_view deep-copies it)
        obstacles = list(view.obstacles or [])
        spheres = [o.bounding_sphere() for o in obstacles]
        inflate = sc.d_critical + ee_link_radius(self.model) + self.pad
        self.centers = np.array([c for c, _ in spheres], dtype=float).reshape(-1, 3)
        self.radii = np.array([r for _, r in spheres], dtype=float).reshape(-1) + inflate
        names = self.scene.body_names if self.scene is not None else ()
        # arm-joint index carrying each scene body (-1: the base), as point_jacobian's ``upto`` takes it
        self.body_upto = [self.model.body_joint[n] - 2 for n in names]
        # the detour's central-difference points about p: p, p ± h e_i (the same sums as p + h e_i, p - h e_i)
        h = self._DETOUR_STEP
        self._detour_offsets = np.vstack([np.zeros((1, 3)), h * np.eye(3), -(h * np.eye(3))])

    def _path_direction(self, p: np.ndarray, r_aim: np.ndarray) -> np.ndarray:
        """``r_aim`` turned down the detour's gradient at ``p``, with the detour's length (central
        differences of the analytic, C1 path length); ``r_aim`` itself where the straight line is clear."""
        goal = p + r_aim
        h = self._DETOUR_STEP
        length = detour_length(p + self._detour_offsets, goal, self.centers, self.radii)
        if length[0] <= np.linalg.norm(r_aim) + 1e-9:
            return r_aim
        grad = (length[1:4] - length[4:7]) / (2.0 * h)
        return -grad / max(float(np.linalg.norm(grad)), 1e-12) * length[0]

    def _repulsion_rows(self, fk: Any) -> tuple[list[np.ndarray], list[float]]:
        rows: list[np.ndarray] = []
        targets: list[float] = []
        if self.scene is None:
            return rows, targets
        self.scene.update_array(np.stack([fk.body_placements[n][0] for n in self.scene.body_names]))
        rep = self.scene.distances()
        near = rep.exact & (rep.distance < self.influence)
        if rep.target_column is not None:
            near[:, rep.target_column] = False
        for i, k in zip(*np.nonzero(near), strict=True):
            p_body, p_obj = rep.nearest_points_body[i, k], rep.nearest_points_object[i, k]
            n = p_body - p_obj
            if not np.all(np.isfinite(n)) or np.linalg.norm(n) < 1e-9:  # overlapping: no direction
                continue
            n = n / np.linalg.norm(n)
            j_p = self.kin.point_jacobian(fk, p_body[None], upto=self.body_upto[i])[0, :3] * self.vlim
            rows.append(self.weight_repulse * (n @ j_p))
            targets.append(self.weight_repulse * self.gain_repulse * (self.influence - rep.distance[i, k]))
        return rows, targets

    def _action(self, q: np.ndarray, r_d: np.ndarray) -> np.ndarray:
        if not len(self.centers):
            return super()._action(q, r_d)
        fk = self.kin.forward(q[None])
        r_aim = self._path_direction(fk.ee_pos[0], self._aim(r_d))
        rows, targets = self._repulsion_rows(fk)
        j_a = self.model.ee_jacobian(q)[:3] * self.vlim
        return self._solve(np.vstack([j_a, *rows]), np.concatenate([self._ee_velocity(r_aim), targets]))


__all__ = ["GreedyReachAgent", "NavigationReachAgent"]
