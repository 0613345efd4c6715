r"""Reference generator: agent-rate velocity commands -> smooth inner-rate ``(q_d, qdot_d, qddot_d)``.

Conventions are those of :mod:`cfsr_gym.conventions`. Over one agent step of length ``T`` (default
0.1 s) the desired velocity blends from the previous command ``v_0`` to the new one ``v_1``:

``qdot_d(t0 + tau T) = v_0 + (v_1 - v_0) sigma(tau)``,
``qddot_d = (v_1 - v_0) sigma'(tau) / T``,
``q_d = q_d(t0) + T (v_0 tau + (v_1 - v_0) Sigma(tau))``,  ``Sigma(tau) = int_0^tau sigma``,

so the three are exactly consistent (``q_d`` is the integral of ``qdot_d``, ``qddot_d`` its derivative) and
a step in the command never becomes a step in ``qddot_d`` (hence in torque). Blends:

========== ============================= ====================== ====================
blend      sigma(tau)                    peak sigma'            accel. at ends
========== ============================= ====================== ====================
cosine     (1 - cos(pi tau)) / 2         pi/2 = 1.571           0 (default)
quintic    10 tau^3 - 15 tau^4 + 6 tau^5 1.875                  0 (and 0 jerk)
linear     tau                           1                      jumps
========== ============================= ====================== ====================

At the end of a step ``q_d`` has moved by exactly ``T (v_0 + v_1) / 2``.

DCT (design §6): the caller may add a base-velocity term per inner step (``advance(base_velocity_offset)``);
it is added to ``qdot_d[:6]`` by the caller and integrated here (held over the inner step) into ``q_d[:6]``.
"""

from __future__ import annotations

import math

import numpy as np

from cfsr_gym.dynamics import check_vector

BLENDS = ("cosine", "quintic", "linear")


def _blend(name: str, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(sigma, sigma', Sigma)`` of the blend at ``tau`` in [0, 1]."""
    if name == "cosine":
        return (
            0.5 * (1.0 - np.cos(np.pi * tau)),
            0.5 * np.pi * np.sin(np.pi * tau),
            0.5 * tau - np.sin(np.pi * tau) / (2.0 * np.pi),
        )
    if name == "quintic":
        return (
            10 * tau**3 - 15 * tau**4 + 6 * tau**5,
            30 * tau**2 - 60 * tau**3 + 30 * tau**4,
            2.5 * tau**4 - 3 * tau**5 + tau**6,
        )
    if name == "linear":
        return tau.copy(), np.ones_like(tau), 0.5 * tau**2
    raise ValueError(f"blend must be one of {BLENDS}, got {name!r}")


class ReferenceGenerator:
    """Smooth inner-rate reference from agent-rate velocity commands (module docstring).

    Usage per agent step: :meth:`set_command`, then ``n_inner`` times :meth:`sample` / :meth:`advance`.

    Args:
        agent_dt: agent step (s); default 0.1.
        inner_dt: inner (controller + dynamics) step (s); default 0.01. ``agent_dt / inner_dt`` must be
            an integer.
        blend: ``"cosine"`` (default), ``"quintic"`` or ``"linear"``.
        nq: size of q (6 + n arm joints); default 12, the paper robot.
    """

    def __init__(
        self, agent_dt: float = 0.1, inner_dt: float = 0.01, blend: str = "cosine", nq: int = 12
    ) -> None:
        if not (math.isfinite(agent_dt) and agent_dt > 0 and math.isfinite(inner_dt) and inner_dt > 0):
            raise ValueError(f"agent_dt and inner_dt must be finite and > 0, got {agent_dt}, {inner_dt}")
        n = round(agent_dt / inner_dt)
        if n < 1 or abs(n * inner_dt - agent_dt) > 1e-9 * agent_dt:
            raise ValueError(
                f"agent_dt / inner_dt must be a positive integer, got {agent_dt} / {inner_dt} = "
                f"{agent_dt / inner_dt}"
            )
        if isinstance(nq, bool) or not isinstance(nq, (int, np.integer)) or nq < 7:
            raise ValueError(f"nq must be an integer >= 7 (6 base coordinates + n >= 1 joints), got {nq!r}")
        self.nq = int(nq)
        self.agent_dt = float(agent_dt)
        self.inner_dt = float(inner_dt)
        self.n_inner = int(n)
        self.blend = blend
        tau = np.arange(n + 1) / n
        sig, dsig, isig = _blend(blend, tau)
        self._sig, self._dsig_T, self._isig_T = sig, dsig / agent_dt, isig * agent_dt
        self._t_k = tau * agent_dt
        self._t_k_col, self._sig_col = self._t_k[:, None], self._sig[:, None]
        self._isig_T_col, self._dsig_T_col = self._isig_T[:, None], self._dsig_T[:, None]
        self._blend_rows = np.vstack([self._t_k, self._sig, self._dsig_T, self._isig_T])
        # what a sampled loop holding qddot_d(t_k) over the inner step misses of the reference's own
        # motion over it, per unit velocity step (rows k = 0 .. n-1; sampling_residual)
        h = self.inner_dt
        self._res_v = sig[1:] - sig[:-1] - h * self._dsig_T[:-1]
        self._res_q = self._isig_T[1:] - self._isig_T[:-1] - h * sig[:-1] - 0.5 * h * h * self._dsig_T[:-1]
        self.reset(np.zeros(self.nq))

    def reset(self, q0: np.ndarray, qdot0: np.ndarray | None = None) -> None:
        """Start at ``q_d = q0`` with previous command ``qdot0`` (default zero); no step in progress."""
        nq = self.nq
        self._q0 = check_vector("q0", q0, nq).copy()
        self._v1 = np.zeros(nq) if qdot0 is None else check_vector("qdot0", qdot0, nq).copy()
        self._v0 = self._v1.copy()
        self._dv = np.zeros(nq)
        self._offset = np.zeros(6)
        self._k = self.n_inner
        n1 = self.n_inner + 1
        self._Q, self._V, self._A = np.tile(self._q0, (n1, 1)), np.tile(self._v1, (n1, 1)), np.zeros((n1, nq))

    def _check_command(self, qdot_cmd: np.ndarray) -> np.ndarray:
        cmd = check_vector("qdot_cmd", qdot_cmd, self.nq)
        if self._k != self.n_inner:
            raise RuntimeError(
                f"set_command called after {self._k} of {self.n_inner} inner steps; "
                "finish the agent step first"
            )
        return cmd

    def set_command(self, qdot_cmd: np.ndarray) -> None:
        """Begin a new agent step towards the velocity command ``qdot_cmd`` (nq,)."""
        cmd = self._check_command(qdot_cmd)
        # (cfsr_gym/_ext/fastloop.cpp FastLoop::step repeats these operations for the compiled path.)
        # Fold the finished step into the start point.
        self._q0 = self._q0 + self.agent_dt * 0.5 * (self._v0 + self._v1)
        self._q0[:6] += self._offset
        self._offset = np.zeros(6)
        self._v0 = self._v1
        self._v1 = cmd.copy()
        self._dv = self._v1 - self._v0
        # All inner-step samples of this agent step at once (rows k = 0 .. n_inner); the column tables
        # times the row vectors are np.outer's products without its call overhead.
        self._Q = self._q0 + self._t_k_col * self._v0 + self._isig_T_col * self._dv
        self._V = self._v0 + self._sig_col * self._dv
        self._A = self._dsig_T_col * self._dv
        self._k = 0

    @property
    def step_index(self) -> int:
        """Inner step within the current agent step (0 .. n_inner)."""
        return self._k

    def sample(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(q_d, qdot_d, qddot_d)`` (new arrays) at the current inner time; the DCT offset integral is in
        ``q_d`` only (the caller adds the current offset velocity to ``qdot_d``)."""
        k = self._k
        q_d = self._Q[k].copy()
        q_d[:6] += self._offset
        return q_d, self._V[k].copy(), self._A[k].copy()

    def sampling_residual(self) -> tuple[np.ndarray, np.ndarray]:
        """``(rho_q, rho_v)`` of the current inner step: ``q_d(t+h) - q_d - h qdot_d - h^2/2 qddot_d`` and
        ``qdot_d(t+h) - qdot_d - h qddot_d`` of the blend (the DCT offset, held over the step, adds none).
        The controller's saturation-aware adaptation counts them as explained error."""
        k, dv = self._k, self._dv
        return self._res_q[k] * dv, self._res_v[k] * dv

    def advance(self, base_velocity_offset: np.ndarray | None = None) -> None:
        """Move to the next inner step, integrating the (held) base-velocity offset (6,) over it."""
        if self._k >= self.n_inner:
            raise RuntimeError("advance called past the end of the agent step; call set_command first")
        if base_velocity_offset is not None:
            self._offset += self.inner_dt * base_velocity_offset
        self._k += 1
