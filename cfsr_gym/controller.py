r"""Adaptive nonlinear H-infinity tracking controller (Chen, Lee & Feng 1994 form), design §6.

Conventions (q, qdot, tau, the Euler-rate torque ``tau_phi``) are those of :mod:`cfsr_gym.conventions`.

Design
------
Plant: ``D(q) qddot + C(q, qdot) qdot = tau + w`` (zero gravity). Tracking error ``e = q - q_d`` and the
error state ``x = [e_dot, e, int e]`` per coordinate.

1. **Riccati gains.** For every coordinate ``i`` the error system with the disturbance in the acceleration
   channel is ``x_dot = A x + B (u + w_a)`` with ``A = [[0,0,0],[1,0,0],[0,1,0]]``, ``B = [1,0,0]^T``,
   ``u = e_ddot - w_a``. With weights ``Q_i = diag(q1, q2, q3)`` (on ``e_dot, e, int e``), ``R_i`` and the
   attenuation level ``gamma`` the H-infinity ARE

   ``A^T P + P A + Q - P B (R^{-1} - gamma^{-2}) B^T P = 0``

   is solved by ``scipy.linalg.solve_continuous_are`` with ``R_eff = (R^{-1} - gamma^{-2})^{-1}``; it needs
   ``R < gamma^2``. The central H-infinity state feedback is ``u = -R^{-1} B^T P x = -(k_v e_dot + k_p e +
   k_i int e)``; it guarantees, for zero initial error,
   ``int (x^T Q x + u^T R u) dt <= gamma^2 int |w_a|^2 dt`` (``tests/test_controller.py`` measures it).

2. **Passivity (sliding) form.** The closed-loop polynomial ``l^3 + k_v l^2 + k_p l + k_i`` is factored
   as ``(l + k)(l^2 + L1 l + L2)`` (``k`` = its fastest real root). With
   ``s = e_dot + L1 e + L2 int e`` (Chen-Lee-Feng ``s = T11 e_dot + T12 e + T13 int e`` with ``T11 = 1``),
   ``qdot_r = qdot_d - L1 e - L2 int e`` (so ``s = qdot - qdot_r``), ``qddot_r = qddot_d - L1 e_dot - L2 e``:

   ``tau = D_hat(q) qddot_r + C_hat(q, qdot) qdot_r - K_s s``,  ``K_s = k D(q; m_0)``

   (the feedback gain on the nominal mass, so that the adapted part of tau, ``(m_hat - m_0) (D_u qddot_r
   + C_u qdot_r)``, is the regressor of 3.; the plain law below keeps its original ``K_s = k D_hat``).

   With an exact model ``D (s_dot + k s) + C s = w``, i.e. ``e_ddot = u + D^{-1} w - D^{-1} C s`` — the
   linear design above up to the (passive, velocity-quadratic) Coriolis term, which is negligible at the
   robot's speed limits. ``D_hat, C_hat`` come from the controller's OWN nominal
   :class:`~cfsr_gym.dynamics.RobotModel` (a separate instance from the plant): ``D_hat`` from ``crba``,
   ``C_hat qdot_r`` the Christoffel product (``D_dot - 2C`` skew-symmetric) from two RNEA calls,
   ``C(v) b = (h(v + b) - h(v - b)) / 4`` with ``h(w) = nonLinearEffects(q, w)`` (exact, since the
   Christoffel form satisfies ``C(x) y = C(y) x``).

3. **Adaptation of the base mass.** The base and the fuel are uniform cubes at the base CoM, so the base
   body's inertia is ``m_b c I3`` with ``c = a^2/6`` (isotropic) and D, C are affine in ``m_b``:
   ``D = D(m_0) + (m_b - m_0) D_u``, ``D_u = blkdiag(I3, c E^T E, 0)``,
   ``C_u(qdot) y = blkdiag(0, c E^T (E_dot(qdot) y + E_dot(y) qdot) / 2, 0)`` (``E = E(phi)`` of
   :func:`~cfsr_gym.conventions.euler_zyx_rate_matrix`, ``E_dot(w)`` its derivative along the rates ``w``;
   the Christoffel factorization, checked in the tests against
   :meth:`~cfsr_gym.dynamics.RobotModel.coriolis_matrix`). The regressor is therefore
   ``Y_b = D_u qddot_r + C_u qdot_r`` — no acceleration measurement. Update (Slotine-Li, with the
   Lyapunov function ``V = 1/2 s^T D s + (m_hat - m_b)^2 / (2 Gamma)``):

   ``m_hat_dot = -Gamma Y_b^T s``,  projected onto ``[m_min, m_max]``,

   and ``D_hat = D(m_0) + (m_hat - m_0) D_u`` (same for ``C_hat``). The estimate is
   :attr:`HInfController.base_mass_estimate`. That plain law is ``adaptation_law="gradient"``; it is kept
   for comparison only, because it drifts whenever the error has a part the mass does not explain.

   **Saturation-aware adaptation (the default, ``adaptation_law="modified_error"``).** This is the
   modified-tracking-error construction of anti-windup adaptive control (Karason & Annaswamy, *Adaptive
   control in the presence of input constraints*, IEEE TAC 39(11), 1994; Ioannou & Sun, *Robust Adaptive
   Control*, 1996, ch. 8), written here for the sampled loop the plant really sees. With
   ``dtau = tau_applied - tau_unsat`` the exact error dynamics are

   ``D s_dot + C s + k D_0 s = (m_hat - m_b) Y_b + dtau + w``,  ``D_0 = D(m_0)``.

   The controller runs, beside the plant, the error the nominal closed loop would show if the deficit
   alone drove it: :attr:`HInfController.deficit` ``= [e_dot, e, int e]_delta`` per coordinate, with
   ``s_delta = e_dot + L1 e + L2 int e`` and

   ``D_hat s_delta_dot + C_hat s_delta + k D_0 s_delta = dtau``,

   advanced once per control step exactly as the sampled loop advances (``e_ddot = s_delta_dot - L1 e_dot
   - L2 e`` held over ``dt``, the integral row held where the controller holds its own), and minus the
   reference's own motion that sampling ``qddot_d`` at the start of the step misses
   (:meth:`~cfsr_gym.reference.ReferenceGenerator.sampling_residual`; a command step every agent step makes
   this the largest unexplained term). The modified error ``s~ = s - s_delta`` then obeys the
   *unsaturated* error dynamics

   ``D s~_dot + C s~ + k D_0 s~ = (m_hat - m_b) Y' + w``,
   ``Y' = D_u (qddot_r + s_delta_dot) + C_u (qdot_r + s_delta)``

   (the ``(D_hat - D)`` part of the filter is one more term linear in the mass error, hence in ``Y'``),
   and the law is

   ``m_hat_dot = -Gamma Y'^T s~``, projected onto ``[m_min, m_max]``.

   Lyapunov argument: ``V = 1/2 s~^T D s~ + (m_hat - m_b)^2 / (2 Gamma)`` gives, with ``D_dot - 2 C``
   skew, ``V_dot = -k s~^T D_0 s~ + s~^T w`` (one ``k`` for all coordinates, as the defaults give; ``D_0``
   is positive definite), and the projection only lowers ``V``. So ``s~`` and the mass error stay bounded
   whatever the thrusters could not deliver, ``s~ -> 0`` for ``w = 0``, and with an exact model ``s~``
   starts and stays at zero: the estimate does not move under saturation at all. The gain on ``D_0``
   rather than ``D_hat`` keeps ``-k s`` out of the regressor: with it there, a constant disturbance's
   steady ``s`` made ``Y'^T s~ ~ -k |s|^2`` one-signed, and the estimate climbed 20 % in a 25 s reach.
   The deficit filter is stable by itself (it is the nominal closed loop), so ``s_delta`` fades once the
   commands are feasible again; below 1e-12 it is dropped. Adaptation is frozen only with an empty tank
   (the base cannot act).
   What it cannot tell from a mass error is an unmodelled force correlated with the commanded
   accelerations; the projection bounds the estimate then, and the H-infinity term carries the tracking
   (the measurements: docs/choices.md, "Controller and closed loop"; the checks: tests/test_controller.py).

   **Only the base mass is adapted**; link masses and a payload (what
   :class:`~cfsr_gym.disturbance.ModelMismatch` also perturbs) are left to the H-infinity feedback. A
   payload at the end effector is the post-capture case; it enters D nonlinearly through the arm's
   configuration (a 10-parameter inertia of the last link, only its mass and CoM observable from slow
   motions), so it is not a one-parameter extension of the law above; docs/choices.md says why we left it
   to the robust term.

4. **Saturation (design §2.2).** The base force ``F_sc`` is clipped per axis at ``max_base_force`` (10 N);
   the *physical* base torque ``n_sc = E(phi)^{-T} tau_phi`` is clipped per axis at ``max_base_torque``
   (2 N m) and mapped back, ``tau_phi = E^T n_sc``; joint torques at ``max_joint_torque`` (20 N m).
   Anti-windup (our choice): a coordinate whose command saturated does not integrate its error. The
   adaptation needs no freeze: the modified error of 3. accounts for the deficit (the plain
   ``"gradient"`` law freezes it while a base channel saturates, which does not stop its drift).

Defaults: ``q_weights = (1, 25, 25)``, ``r_weight = 0.1``, ``gamma = 1`` give ``k_v = 7.93``,
``k_p = 23.28``, ``k_i = 16.67`` (closed-loop poles ``-3.45 ± 2.07 j, -1.03``), ``k = 1.03``,
``L1 = 6.90``, ``L2 = 16.17``; ``adaptation_gain = 2e5``; base-mass bounds ``[0.5, 1.5] m_0``.
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import scipy.linalg
from scipy.linalg.lapack import dpotrf as _dpotrf
from scipy.linalg.lapack import dpotrs as _dpotrs

from cfsr_gym.conventions import (
    trig_e_mul,
    trig_edot_mul,
    trig_einvt_mul,
    trig_et_mul,
    trig_rate_matrix,
    trig_rate_matrix_dot,
    zyx_trig,
)
from cfsr_gym.dynamics import RobotModel

#: ``"modified_error"`` (saturation-aware, the default) or ``"gradient"`` (the plain law, for comparison).
ADAPTATION_LAWS = ("modified_error", "gradient")
_A = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
_B = np.array([[1.0], [0.0], [0.0]])
#: The "nothing saturated" mask of the paper robot (12 coordinates); each controller has its own of size nq.
_NO_SAT = np.zeros(12, dtype=bool)
_NO_SAT.flags.writeable = False


def _no_sat(nq: int) -> np.ndarray:
    if nq == _NO_SAT.size:
        return _NO_SAT
    out = np.zeros(nq, dtype=bool)
    out.flags.writeable = False
    return out


def hinf_gains(q_weights, r_weight: float, gamma: float) -> tuple[np.ndarray, np.ndarray]:
    """Solve the per-coordinate H-infinity ARE; return ``(P, K)``, ``u = -K x``, ``x = [e_dot, e, int e]``.

    Args:
        q_weights: ``(q1, q2, q3)`` >= 0 on ``(e_dot, e, int e)`` (``q3 > 0`` for a stabilising solution).
        r_weight: control weight R > 0.
        gamma: attenuation level; must satisfy ``gamma > sqrt(R)``.

    Raises:
        ValueError: inadmissible weights or ``gamma <= sqrt(R)``.
    """
    qw = np.asarray(q_weights, dtype=float)
    if qw.shape != (3,) or not np.all(np.isfinite(qw)) or np.any(qw < 0) or qw[2] <= 0:
        raise ValueError(f"q_weights must be 3 finite weights >= 0 with q3 > 0, got {q_weights!r}")
    if not (math.isfinite(r_weight) and r_weight > 0):
        raise ValueError(f"r_weight must be finite and > 0, got {r_weight!r}")
    if not (math.isfinite(gamma) and gamma > 0):
        raise ValueError(f"gamma must be finite and > 0, got {gamma!r}")
    if gamma**2 <= r_weight:
        raise ValueError(
            f"gamma must exceed sqrt(R) = {math.sqrt(r_weight):.6g} (got gamma={gamma}); the weights are "
            "inadmissible: raise gamma or lower r_weight."
        )
    r_eff = 1.0 / (1.0 / r_weight - 1.0 / gamma**2)
    try:
        p = scipy.linalg.solve_continuous_are(_A, _B, np.diag(qw), np.array([[r_eff]]))
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise ValueError(f"H-infinity Riccati equation has no stabilising solution: {exc}") from exc
    k = (_B.T @ p / r_weight).ravel()
    if not np.all(np.isfinite(p)) or np.any(np.linalg.eigvals(_A - _B @ k[None, :]).real >= 0):
        raise ValueError("H-infinity Riccati solution is not stabilising; check the weights and gamma.")
    return p, k


def _factor(k: np.ndarray) -> tuple[float, float, float]:
    """Factor ``l^3 + kv l^2 + kp l + ki = (l + ks)(l^2 + L1 l + L2)``; return ``(ks, L1, L2)``."""
    roots = np.roots([1.0, k[0], k[1], k[2]])
    real = roots[np.abs(roots.imag) < 1e-9 * max(1.0, np.abs(roots).max())].real
    ks = float(-real.min())  # fastest real root
    return ks, float(k[0] - ks), float(k[2] / ks)


def _per_coordinate(x, shape: tuple[int, ...], name: str) -> np.ndarray:
    a = np.asarray(x, dtype=float)
    try:
        return np.broadcast_to(a, shape).copy()
    except ValueError:
        raise ValueError(f"{name} must broadcast to shape {shape}, got shape {a.shape}") from None


class HInfController:
    """Adaptive nonlinear H-infinity tracking controller for base and arm together (module docstring).

    Args:
        model: the controller's nominal model (its own instance; never the plant). Its base mass at
            :meth:`reset` is ``m_0`` and the initial estimate.
        q_weights: Riccati state weights ``(q1, q2, q3)`` on ``(e_dot, e, int e)``; one triple or an
            (nq, 3) array (per coordinate; nq = 6 + n, 12 for the paper robot). Default ``(1, 25, 25)``.
        r_weight: control weight R, scalar or (nq,). Default 0.1.
        gamma: attenuation level (> sqrt(R)). Default 1.0.
        adaptation_gain: Gamma of the base-mass update (kg s^3/m^2). Default 2e5; 0 disables adaptation.
        base_mass_bounds: projection interval ``(m_min, m_max)`` (kg); default ``(0.5 m_0, 1.5 m_0)``.
        anti_windup: freeze the integration of saturated channels (and, for the plain law, adaptation
            while a base channel saturates). Default True.
        adaptation_law: ``"modified_error"`` (saturation-aware, default) or ``"gradient"`` (the plain
            Slotine-Li law, for comparison); module docstring 3.

    Attributes:
        base_mass_estimate: current ``m_hat`` (kg).
        e, s, integral: last error, sliding variable and error integral (nq,).
        deficit: (3, nq) error state of the saturation deficit (module docstring 3.); ``s_delta`` its
            sliding variable, ``s_tilde`` the last modified error ``s - s_delta`` the law ran on.
        tau_unsat: last unsaturated generalized torque; ``saturated``: per-coordinate bool mask.
        force, torque: last applied physical base force (N, W) and torque ``n_sc`` (N m, W), lists of 3.
    """

    def __init__(
        self,
        model: RobotModel,
        q_weights=(1.0, 25.0, 25.0),
        r_weight=0.1,
        gamma: float = 1.0,
        adaptation_gain: float = 2e5,
        base_mass_bounds: tuple[float, float] | None = None,
        anti_windup: bool = True,
        adaptation_law: str = "modified_error",
    ) -> None:
        if not isinstance(model, RobotModel):
            raise ValueError(f"model must be a cfsr_gym.dynamics.RobotModel, got {type(model).__name__}")
        nq = self.nq = model.nq
        self._NO_SAT = _no_sat(nq)
        qw = _per_coordinate(q_weights, (nq, 3), "q_weights")
        rw = _per_coordinate(r_weight, (nq,), "r_weight")
        gamma = float(gamma)
        self.gamma = gamma
        self.q_weights, self.r_weight = qw, rw
        self.gains = np.zeros((nq, 3))  # k_v, k_p, k_i
        self.riccati = np.zeros((nq, 3, 3))
        cache: dict[tuple, tuple] = {}
        for i in range(nq):
            key = (*qw[i], rw[i])
            if key not in cache:
                cache[key] = hinf_gains(qw[i], rw[i], gamma)
            self.riccati[i], self.gains[i] = cache[key]
        fac = np.array([_factor(g) for g in self.gains])
        self.k_s, self.lam1, self.lam2 = fac[:, 0].copy(), fac[:, 1].copy(), fac[:, 2].copy()
        kv, kp, ki = self.gains.T
        z = np.zeros((nq, nq))
        dg = np.diag
        self._W = np.block(
            [
                [dg(kv), dg(kp), dg(ki)],
                [z, dg(self.lam1), dg(self.lam2)],
                [dg(self.lam1), dg(self.lam2), z],
            ]
        )
        if not (math.isfinite(adaptation_gain) and adaptation_gain >= 0):
            raise ValueError(f"adaptation_gain must be finite and >= 0, got {adaptation_gain!r}")
        self.adaptation_gain = float(adaptation_gain)
        self._bounds_arg = base_mass_bounds
        self.anti_windup = bool(anti_windup)
        if adaptation_law not in ADAPTATION_LAWS:
            raise ValueError(f"adaptation_law must be one of {ADAPTATION_LAWS}, got {adaptation_law!r}")
        self.adaptation_law = adaptation_law
        self.model = model
        p = model.params
        self._c = p.base_unit_inertia
        self._fmax, self._nmax, self._tmax = p.max_base_force, p.max_base_torque, p.max_joint_torque
        self.reset()

    # ------------------------------------------------------------------------------------ state
    def reset(self, base_mass_estimate: float | None = None) -> None:
        """Clear the integral and restart the estimate at ``base_mass_estimate`` (default: the nominal)."""
        self.m0 = self.model.base_mass
        lo, hi = self._bounds_arg if self._bounds_arg is not None else (0.5 * self.m0, 1.5 * self.m0)
        if not (0 < lo <= hi and math.isfinite(hi)):
            raise ValueError(f"base_mass_bounds must satisfy 0 < m_min <= m_max, got {(lo, hi)}")
        self.base_mass_bounds = (float(lo), float(hi))
        m = self.m0 if base_mass_estimate is None else float(base_mass_estimate)
        if not math.isfinite(m):
            raise ValueError(f"base_mass_estimate must be finite, got {base_mass_estimate!r}")
        self.base_mass_estimate = min(max(m, lo), hi)
        nq = self.nq
        self.integral = np.zeros(nq)
        self.e = np.zeros(nq)
        self.s = np.zeros(nq)
        self.tau_unsat = np.zeros(nq)
        self.deficit = np.zeros((3, nq))
        self.s_tilde = np.zeros(nq)
        self.saturated = np.zeros(nq, dtype=bool)
        self.force = [0.0, 0.0, 0.0]
        self.torque = [0.0, 0.0, 0.0]
        self._q = None

    # ------------------------------------------------------------------------------------ model
    def prepare(self, q: np.ndarray, v: np.ndarray) -> None:
        """Evaluate the nominal model at the measured state: ``D(m_0)``, ``C(m_0)`` and ``E(phi)`` terms."""
        mdl, dat = self.model.model, self.model.data
        self._D0 = pin.crba(mdl, dat, q).copy()
        self._trig = zyx_trig(q[3], q[4])
        self._rates = (float(v[3]), float(v[4]), float(v[5]))
        self._q, self._v = q, v

    def _coriolis_product(self, b: np.ndarray) -> np.ndarray:
        """Christoffel ``C(q, qdot) b`` of the nominal model (m_0) at the prepared state, from two RNEA calls.

        For the Christoffel factorization ``C(x) y = C(y) x``, so ``C(v) b = (h(v + b) - h(v - b)) / 4``
        with ``h(w) = C(w) w`` (``nonLinearEffects``). ``pin.computeCoriolisMatrix`` is not used: it is
        wrong for our root joint in Pinocchio 4.1: its SphericalZYX part lacks the ``S_dot(q) v`` term
        there (upstream stack-of-tasks/pinocchio#2053; see :meth:`RobotModel.coriolis_matrix`).
        """
        mdl, dat, q, v = self.model.model, self.model.data, self._q, self._v
        hp = pin.nonLinearEffects(mdl, dat, q, v + b).copy()
        return (hp - pin.nonLinearEffects(mdl, dat, q, v - b)) * 0.25

    def _base_term(self, x, y) -> list[float]:
        """``D_u x + C_u y`` (6 base entries, in the unit-base-mass model; module docstring)."""
        trig = self._trig
        wz, wy, wx = self._rates
        c = self._c
        # c E^T (E x_phi + (E_dot(v) y_phi + E_dot(y) v_phi) / 2) with phi = [z, y, x]
        # (cfsr_gym.conventions); E_dot(w) is E's time derivative along the rates w.
        xz, xy, xx = x[3], x[4], x[5]
        yz, yy, yx = y[3], y[4], y[5]
        w0, w1, w2 = trig_e_mul(trig, xz, xy, xx)
        a0, a1, a2 = trig_edot_mul(trig, wz, wy, yy, yx)
        w0 += 0.5 * a0
        w1 += 0.5 * a1
        w2 += 0.5 * a2
        a0, a1, a2 = trig_edot_mul(trig, yz, yy, wy, wx)
        w0 += 0.5 * a0
        w1 += 0.5 * a1
        w2 += 0.5 * a2
        tz, ty, tx = trig_et_mul(trig, w0, w1, w2)
        return [x[0], x[1], x[2], c * tz, c * ty, c * tx]

    @property
    def s_delta(self) -> np.ndarray:
        """The part of ``s`` the saturation deficit explains (``e_dot + L1 e + L2 int e`` of the deficit)."""
        ed, ee, ei = self.deficit
        return ed + self.lam1 * ee + self.lam2 * ei

    @property
    def mass_matrix(self) -> np.ndarray:
        """``D_hat`` (nq x nq) at the prepared state, with the current base-mass estimate."""
        d = self._D0.copy()
        dm = self.base_mass_estimate - self.m0
        if dm != 0.0:
            e = trig_rate_matrix(self._trig)
            d[0:3, 0:3] += dm * np.eye(3)
            d[3:6, 3:6] += (dm * self._c) * (e.T @ e)
        return d

    def coupling_matrix(self) -> np.ndarray:
        """``K = -D_sc^-1 D_scm`` of the nominal model (with the current mass estimate) at the prepared q."""
        d = self.mass_matrix
        return -np.linalg.solve(d[:6, :6], d[:6, 6:])

    def coupling_reference(
        self, theta_dot: np.ndarray, theta_ddot: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """DCT base-reference terms ``(K theta_dot, d/dt(K theta_dot))`` at the prepared state.

        ``d/dt(K theta_dot) = K theta_ddot + K_dot theta_dot`` with
        ``K_dot = -D_sc^-1 (D_sc_dot K + D_scm_dot)``; ``D_dot`` is a forward difference of CRBA along
        ``qdot`` (step ``1e-7`` s) for the nominal part plus the analytic base-mass part, all with the
        current base-mass estimate.
        """
        d0 = self._D0
        d_sc = d0[:6, :6]
        d_scm = d0[:6, 6:]
        h = 1e-7
        ddot = (pin.crba(self.model.model, self.model.data, self._q + h * self._v)[:6] - d0[:6]) * (1.0 / h)
        dm = self.base_mass_estimate - self.m0
        if dm != 0.0:
            e = trig_rate_matrix(self._trig)
            edot = trig_rate_matrix_dot(self._trig, *self._rates[:2])
            d_sc = d_sc.copy()
            d_sc[0, 0] += dm
            d_sc[1, 1] += dm
            d_sc[2, 2] += dm
            d_sc[3:6, 3:6] += (dm * self._c) * (e.T @ e)
            ete = (dm * self._c) * (e.T @ edot)
            ddot[3:6, 3:6] += ete + ete.T
        # D_sc is SPD: one Cholesky factorisation, two triangular solves (LAPACK, no numpy overhead)
        chol, info = _dpotrf(d_sc, lower=1)
        if info != 0:
            raise np.linalg.LinAlgError("nominal base inertia D_sc is not positive definite")
        vel = -_dpotrs(chol, d_scm @ theta_dot, lower=1)[0]
        acc = -_dpotrs(chol, d_scm @ theta_ddot + ddot[:, :6] @ vel + ddot[:, 6:] @ theta_dot, lower=1)[0]
        return vel, acc

    # ------------------------------------------------------------------------------------ control
    def compute(
        self,
        q: np.ndarray,
        v: np.ndarray,
        q_d: np.ndarray,
        qd_d: np.ndarray,
        qdd_d: np.ndarray,
        dt: float,
        prepared: bool = False,
        validate: bool = True,
        base_actuated: bool = True,
        ref_residual: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> np.ndarray:
        """Saturated generalized torque ``tau = [F_sc, tau_phi, tau_m]`` for the reference; advance by ``dt``.

        Args:
            q, v: measured state (nq,) each.
            q_d, qd_d, qdd_d: reference position, velocity, acceleration (nq,) each.
            dt: time until the next call (s): the integral and the estimate are advanced by it.
            prepared: True if :meth:`prepare` was already called with this ``q, v``.
            validate: check shapes and finiteness (the closed loop validates its command once instead).
            base_actuated: False when the thrusters cannot act (empty tank): the base rows of tau are
                zeroed by choosing the base acceleration a free base will have,
                ``tau_m -= D_scm^T D_sc^-1 tau_base``, so the arm still tracks; base integral and
                adaptation are frozen.
            ref_residual: ``(rho_q, rho_v)`` of this control step, the reference motion a sample-and-hold
                of ``qddot_d`` misses (:meth:`~cfsr_gym.reference.ReferenceGenerator.sampling_residual`);
                the saturation-aware law counts it as explained error. None: zero.

        Raises:
            ValueError: wrong shape or non-finite input.
        """
        if validate:
            self._validate(q, v, q_d, qd_d, qdd_d, dt)
        if not prepared or self._q is not q:
            self.prepare(q, v)
        nq = self.nq
        e = q - q_d
        edot = v - qd_d
        # One matvec for the three feedback combinations (module docstring):
        # r = [kv edot + kp e + ki int e ; L1 e + L2 int e ; L1 edot + L2 e]
        r = self._W @ np.concatenate((edot, e, self.integral))
        pe = r[nq : 2 * nq]
        qd_r = qd_d - pe
        s = edot + pe
        qdd_r = qdd_d - r[2 * nq :]
        plain = self.adaptation_law == "gradient"
        # K_s = k D(m_0): the mass-dependent part of tau acts on qddot_r alone (the plain law keeps k D_hat)
        tau = self._computed_torque(qdd_d - r[:nq], qd_r, base_actuated, qdd_d - r[:nq] if plain else qdd_r)
        self.tau_unsat = tau
        out, sat_base, sat_joint = self._saturate(tau, base_actuated)
        frozen = self.anti_windup and (sat_base or sat_joint)
        if plain:
            if self.adaptation_gain > 0 and not (self.anti_windup and sat_base):
                self._adapt(qdd_r, qd_r, s, dt)
        else:
            dtau = out - tau
            self._adapt_modified(qdd_r, qd_r, s, e, dtau, frozen, base_actuated, dt, ref_residual)
        self._integrate(e, dt, sat_base or sat_joint)
        self.e, self.s = e, s
        self._q = None
        return out

    def _validate(self, q, v, q_d, qd_d, qdd_d, dt) -> None:
        """:meth:`compute`'s input checks (shapes, finiteness, dt > 0)."""
        nq = self.nq
        for name, x in (("q", q), ("v", v), ("q_d", q_d), ("qdot_d", qd_d), ("qddot_d", qdd_d)):
            if getattr(x, "shape", None) != (nq,):
                raise ValueError(f"{name} must be a numpy array of shape ({nq},), got {np.shape(x)}")
        if not math.isfinite(q_d.sum() + qd_d.sum() + qdd_d.sum() + q.sum() + v.sum()):
            raise ValueError(
                "controller input contains NaN or inf: "
                f"q={q}, v={v}, q_d={q_d}, qdot_d={qd_d}, qddot_d={qdd_d}"
            )
        if not (dt > 0 and math.isfinite(dt)):
            raise ValueError(f"dt must be finite and > 0, got {dt!r}")

    def _computed_torque(
        self, a: np.ndarray, qd_r: np.ndarray, base_actuated: bool, a_mass: np.ndarray
    ) -> np.ndarray:
        """Unsaturated ``tau = D(m_0) a + C(m_0) qdot_r + (m_hat - m_0) (D_u a_mass + C_u qdot_r)``,
        ``a = qddot_r - k s`` (module docstring 2.): ``a_mass = qddot_r`` gives ``K_s = k D(m_0)``,
        ``a_mass = a`` the plain law's ``K_s = k D_hat``; without thrust the base rows are zeroed and the
        arm's torque takes the free base's reaction."""
        tau = self._D0 @ a + self._coriolis_product(qd_r)
        dm = self.base_mass_estimate - self.m0
        if dm != 0.0:
            tau[:6] += dm * np.array(self._base_term(a_mass, qd_r))
        if not base_actuated:
            d = self.mass_matrix
            tau[6:] -= d[:6, 6:].T @ np.linalg.solve(d[:6, :6], tau[:6])
            tau[:6] = 0.0
        return tau

    def _saturate(self, tau: np.ndarray, base_actuated: bool) -> tuple[np.ndarray, bool, bool]:
        """Clip ``tau`` at the physical limits (module docstring 4.); set :attr:`force`, :attr:`torque`
        and :attr:`saturated`. Returns ``(applied tau, base saturated, a joint saturated)``."""
        out = tau.copy()
        tl = tau.tolist()
        sat_base = False
        fmax = self._fmax
        f0, f1, f2 = tl[0], tl[1], tl[2]
        if abs(f0) > fmax or abs(f1) > fmax or abs(f2) > fmax:
            sat_base = True
            f0, f1, f2 = (min(max(x, -fmax), fmax) for x in (f0, f1, f2))
            out[0], out[1], out[2] = f0, f1, f2
        # the physical base torque n = E^-T tau_phi is what the thrusters limit
        nx, ny, nz = trig_einvt_mul(self._trig, tl[3], tl[4], tl[5])
        nmax = self._nmax
        if abs(nx) > nmax or abs(ny) > nmax or abs(nz) > nmax:
            sat_base = True
            nx = min(max(nx, -nmax), nmax)
            ny = min(max(ny, -nmax), nmax)
            nz = min(max(nz, -nmax), nmax)
            out[3], out[4], out[5] = trig_et_mul(self._trig, nx, ny, nz)
        tmax = self._tmax
        tj = tl[6:]
        sat_joint = max(tj) > tmax or min(tj) < -tmax
        if sat_joint:
            out[6:] = np.clip(out[6:], -tmax, tmax)
        self.force = [f0, f1, f2]
        self.torque = [nx, ny, nz]
        if not base_actuated:
            sat_base = True
            self.force = [0.0, 0.0, 0.0]
            self.torque = [0.0, 0.0, 0.0]
        if sat_base or sat_joint:
            sat = np.zeros(self.nq, dtype=bool)
            if sat_base:
                sat[0:3] = (np.abs(tau[0:3]) > fmax) if base_actuated else True
                sat[3:6] = True
            if sat_joint:
                sat[6:] = np.abs(tau[6:]) > tmax
            self.saturated = sat
        else:
            self.saturated = self._NO_SAT
        return out, sat_base, sat_joint

    def _adapt(self, qdd_r: np.ndarray, qd_r: np.ndarray, s: np.ndarray, dt: float) -> None:
        """Projected gradient step of the base-mass estimate, ``m_hat_dot = -Gamma Y_b^T s``."""
        y = self._base_term(qdd_r, qd_r)
        sl = s[:6].tolist()
        ys = y[0] * sl[0] + y[1] * sl[1] + y[2] * sl[2] + y[3] * sl[3] + y[4] * sl[4] + y[5] * sl[5]
        m = self.base_mass_estimate - self.adaptation_gain * ys * dt
        lo, hi = self.base_mass_bounds
        self.base_mass_estimate = min(max(m, lo), hi)

    def _adapt_modified(
        self,
        qdd_r: np.ndarray,
        qd_r: np.ndarray,
        s: np.ndarray,
        e: np.ndarray,
        dtau: np.ndarray,
        frozen: bool,
        base_actuated: bool,
        dt: float,
        ref_residual: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> None:
        """Saturation-aware step (module docstring 3.).

        ``self.deficit = [e_dot, e, int e]_delta`` (3, nq) is the error the nominal *sampled* closed loop
        would show if driven by the saturation deficit alone: ``s_delta_dot = D_hat^-1 (dtau - C_hat s_delta
        - k D(m_0) s_delta)``, so ``e_ddot = s_delta_dot - L1 e_dot - L2 e`` held over ``dt`` (the
        zero-order hold the plant sees), the integral row held where the controller held its own, less the
        reference motion the sample-and-hold misses (``ref_residual``). ``s~ = s - s_delta`` is then the
        error of the unsaturated loop, and the gradient law runs on it with the regressor
        ``Y' = D_u (qddot_r + s_delta_dot) + C_u (qdot_r + s_delta)``.
        """
        xd = self.deficit
        active = frozen and bool(self.saturated.any())
        res = ref_residual is not None and bool(ref_residual[1].any())
        moving = active or res or dtau.any() or xd.any()
        if moving:
            ed, ee, ei = xd
            sd = ed + self.lam1 * ee + self.lam2 * ei
            # s_delta_dot = D_hat^-1 (dtau - C_hat s_delta - k D(m_0) s_delta)
            rhs = dtau - self._coriolis_product(sd) - self._D0 @ (self.k_s * sd) if sd.any() else dtau
            chol, info = _dpotrf(self.mass_matrix, lower=1)
            if info != 0:
                raise np.linalg.LinAlgError("nominal mass matrix D_hat is not positive definite")
            sd_dot = _dpotrs(chol, rhs, lower=1)[0]
        else:
            sd = xd[0]
        st = self.s_tilde = s - sd
        if self.adaptation_gain > 0 and base_actuated:
            x = qdd_r + sd_dot if moving else qdd_r
            y = self._base_term(x, qd_r + sd)
            sl = st[:6].tolist()
            ys = y[0] * sl[0] + y[1] * sl[1] + y[2] * sl[2] + y[3] * sl[3] + y[4] * sl[4] + y[5] * sl[5]
            m = self.base_mass_estimate - self.adaptation_gain * ys * dt
            lo, hi = self.base_mass_bounds
            self.base_mass_estimate = min(max(m, lo), hi)
        if moving:
            c = sd_dot - (self.lam1 * ed + self.lam2 * ee)  # e_ddot of the deficit, held over dt
            nxt = np.empty_like(xd)
            nxt[0] = ed + c * dt
            nxt[1] = ee + ed * dt + c * (0.5 * dt * dt)
            if res:
                nxt[0] -= ref_residual[1]
                nxt[1] -= ref_residual[0]
            # the controller's integral is a rectangle sum; where it held its own, the deficit takes the
            # unsaturated error's share so that s~ keeps integrating
            nxt[2] = ei + (np.where(self.saturated, ee - e, ee) if active else ee) * dt
            # below 1e-12 it moves m_hat by < 1e-9 kg per second: drop it
            self.deficit = nxt if np.abs(nxt).max() > 1e-12 else np.zeros_like(xd)

    def _integrate(self, e: np.ndarray, dt: float, any_saturated: bool) -> None:
        """Advance the error integral; with anti-windup the saturated coordinates hold theirs."""
        if self.anti_windup and any_saturated:
            self.integral = self.integral + np.where(self.saturated, 0.0, e) * dt
        else:
            self.integral = self.integral + e * dt

    def effort(self, tau: np.ndarray, q: np.ndarray) -> np.ndarray:
        """Physical efforts ``[F_sc, n_sc, tau_m]`` (nq,) of a generalized torque at configuration ``q``."""
        out = np.array(tau, dtype=float)
        out[3], out[4], out[5] = trig_einvt_mul(zyx_trig(q[3], q[4]), tau[3], tau[4], tau[5])
        return out

    def closed_loop_matrices(self, i: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(A_cl, B, C_z)`` of the linear design of coordinate ``i``: ``z = [Q^1/2 x; R^1/2 u]``."""
        k = self.gains[i][None, :]
        a_cl = _A - _B @ k
        cz = np.vstack([np.diag(np.sqrt(self.q_weights[i])), -math.sqrt(self.r_weight[i]) * k])
        return a_cl, _B.copy(), cz
