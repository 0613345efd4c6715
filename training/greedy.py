"""The greedy reaching agent (``greedy`` in ``cfsr-evaluate``): obstacle-blind damped-least-squares EE
reaching, the cheap reference and the prior of the residual learners (:mod:`training.residual`)."""

from __future__ import annotations

from typing import Any

import numpy as np

from cfsr_gym.envs.observation import ObservationLayout
from cfsr_gym.envs.task import APPROACH_STANDOFF, APPROACH_STANDOFF_GAIN, approach_vector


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
        batched = obs.ndim == 2
        f = self.layout.decode(obs.reshape(-1, obs.shape[-1])[0])
        q, r_d = f["q"], f["goal_vec"]
        # Aim at a pre-grasp point on the approach line that slides into the goal as the lateral error
        # shrinks, so the EE arrives along e_p instead of brushing the target face.
        r_d = approach_vector(r_d, self.e_p, self.standoff, self.standoff_gain)
        d = float(np.linalg.norm(r_d))
        v_des = np.zeros(3) if d < 1e-9 else min(self.gain * d, self.v_max) * r_d / d
        j_a = self.model.ee_jacobian(q)[:3] * self.vlim
        jw = j_a * self.w
        a = jw.T @ np.linalg.solve(jw @ j_a.T + self.damping**2 * np.eye(3), v_des)
        a = np.clip(a, -1.0, 1.0).astype(np.float32)
        return (a[None] if batched else a), state


__all__ = ["GreedyReachAgent"]
