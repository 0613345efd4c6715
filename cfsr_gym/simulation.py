r"""Closed loop of reference generator, H-infinity controller, saturation, fuel and plant (design §4, §6).

:class:`ClosedLoop` is what the env and the planner step. One agent step (``agent_dt``, default 0.1 s)
runs ``n = agent_dt / inner_dt`` inner steps (default 10 at 100 Hz) of

1. reference ``(q_d, qdot_d, qddot_d)`` (:class:`~cfsr_gym.reference.ReferenceGenerator`);
2. DCT only: the base reference absorbs the coupling-induced motion (paper eq. 8b/12b):
   ``X_dot_d = X_dot_cmd + K(q) theta_dot_d`` and ``X_ddot_d += K theta_ddot_d + K_dot theta_dot_d``
   (``K = -D_sc^-1 D_scm`` from the controller's nominal model at the measured ``q``;
   :meth:`~cfsr_gym.controller.HInfController.coupling_reference`). In DT the base reference is the
   integral of the commanded base velocity and the controller cancels the coupling;
3. controller torque, saturated (:class:`~cfsr_gym.controller.HInfController`);
4. fuel burnt by the applied base wrench; base wrench scaled to zero when the tank is empty
   (:mod:`cfsr_gym.fuel`), and then the controller drops the base rows (``base_actuated=False``) so
   the arm keeps tracking on a free-floating base. The plant's base mass and inertia follow the fuel
   (``plant.set_fuel``, applied whenever at least ``fuel_update_tol`` kg has been burnt since the last
   update — 1e-4 kg by default, i.e. base-mass changes below 5e-7 relative are batched, because each
   update costs about a quarter of an RK4 step — and at the end of every agent step);
5. plant RK4 step (``plant.rk4_step``) with ``tau + tau_dist`` held over the inner step.

The plant (truth, possibly mismatched: :func:`~cfsr_gym.disturbance.make_plant`) and the nominal model
(the controller's) are separate :class:`~cfsr_gym.dynamics.RobotModel` instances. Everything is
deterministic given the seed, and the object deep-copies and pickles (the plant's edited inertias are
saved with it).

Compiled inner loop
-------------------
By default one agent step runs in ``cfsr_gym._fastloop`` (``cfsr_gym/_ext/fastloop.cpp``, built by pip):
the same operations as :meth:`ClosedLoop.step`'s Python loop (reference fold and tables, controller,
saturation, adaptation, fuel, plant inertia, disturbance mapping, RK4 and the end-of-step coupling
outputs) on copies of the plant and nominal Pinocchio models, calling the same Pinocchio library. The
Python loop is the reference implementation: ``ClosedLoop(..., fast=False)``, the environment variable
``CFSR_FAST=0`` and ``step(..., log=True)`` run it, and so does a step whose disturbance is not one of the
shipped time-only ones (constant, sinusoidal, random and their sums; another subclass may read ``q``).
Both paths read and write the same Python state, so they may alternate. The compiled loop takes the
floating base and any n >= 1 revolute arm joints (the paper robot's nq = 12 with fixed-size blocks, other
arms, e.g. a mounted 7-joint Panda, with dynamic ones); a joint it does not know runs the Python path
(:func:`_build_fast` declines it, and ``fast=True`` raises). ``tests/test_fastpath.py`` proves them
equal: 1e-15 in DT, ~1e-11 in DCT (the floor the Python path has itself, docs/choices.md "Speed"), and
``tests/test_arms.py`` on the mounted UR5 and Panda.
"""

from __future__ import annotations

import functools
import os
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from cfsr_gym.controller import HInfController
from cfsr_gym.conventions import ARM, G0, trig_et_mul, zyx_trig
from cfsr_gym.disturbance import (
    CompositeDisturbance,
    ConstantDisturbance,
    Disturbance,
    ModelMismatch,
    RandomDisturbance,
    SinusoidalDisturbance,
    make_plant,
)
from cfsr_gym.dynamics import RobotModel, check_vector, manipulability_of
from cfsr_gym.fuel import FuelTank
from cfsr_gym.params import RobotParams, ScenarioParams
from cfsr_gym.reference import ReferenceGenerator

TRACKING_MODES = ("DT", "DCT")


@functools.cache
def _flat_slices(nq: int) -> tuple[tuple[int, int], ...]:
    """(start, stop) of each output in the compiled step's flat array (fastloop.cpp FastLoop::step) for
    nq = 6 + n coordinates: q, v, reference offset (6), integral, scalars (12), tau, effort, effort_max,
    e, s, tau_unsat, q_d, qdot_d, coupling wrench and velocity (6 each), the reference's folded start
    point and velocity step, the controller's deficit rows (e_dot, e, int e) and s~ (nq each unless
    said); then the reference's (3, n_inner + 1, nq) tables and the (n_inner, nq) inner configurations."""
    sizes = (nq, nq, 6, nq, 12, nq, nq, nq, nq, nq, nq, nq, nq, 6, 6, nq, nq, nq, nq, nq, nq)
    return tuple((sum(sizes[:i]), sum(sizes[: i + 1])) for i in range(len(sizes)))


#: Disturbances the compiled path takes (their values depend on t only, so they are sampled up front).
_FAST_DISTURBANCES = (Disturbance, ConstantDisturbance, SinusoidalDisturbance, RandomDisturbance)
#: Environment variable: ``CFSR_FAST=0`` makes every ClosedLoop use the Python reference path.
FAST_ENV = "CFSR_FAST"
_JOINT_KINDS = {"JointModelRX": 1, "JointModelRY": 2, "JointModelRZ": 3, "JointModelRevoluteUnaligned": 4}


def fast_path_available() -> bool:
    """True if the compiled inner loop (``cfsr_gym._fastloop``) imports and matches this Pinocchio."""
    return _fast_module() is not None


_FAST_MODULE: list = []


def _fast_module():
    if not _FAST_MODULE:
        try:
            from cfsr_gym import _fastloop  # built by pip from cfsr_gym/_ext/fastloop.cpp
        except ImportError:
            _fastloop = None
        if _fastloop is not None and _fastloop.PINOCCHIO_VERSION != pin.__version__:
            _fastloop = None  # built against other Pinocchio headers: its ABI is not this library's
        _FAST_MODULE.append(_fastloop)
    return _FAST_MODULE[0]


def _dist_mode(dist: Disturbance) -> int | None:
    """0: no disturbance, 1: physical, 2: generalized, None: not supported by the compiled path."""
    t = type(dist)
    if t is Disturbance:
        return 0
    if t is CompositeDisturbance:
        if all(type(p) in _FAST_DISTURBANCES for p in dist.parts):
            return 2 if dist.generalized else 1
        return None
    if t in _FAST_DISTURBANCES:
        return 2 if dist.generalized else 1
    return None


@dataclass
class StepResult:
    """Summary of one agent step (all arrays are copies).

    Attributes:
        q, v: plant state at the end of the step (nq,) (nq = 6 + n; 12 for the paper robot).
        q_d, qdot_d: reference at the end of the step (nq,) (DCT: including the absorbed coupling).
        tracking_error: ``q - q_d`` at the end of the step (nq,).
        fuel_used_step: fuel burnt in this step (kg).
        fuel_used: fuel burnt since reset (kg).
        fuel_remaining: fuel left (kg).
        tau: last applied generalized torque ``[F_sc, tau_phi, tau_m]`` (nq,).
        effort: last applied physical effort ``[F_sc (N), n_sc (N m), tau_m (N m)]`` (nq,).
        effort_max: max |physical effort| per coordinate over the step's inner steps (nq,).
        saturated: True if any channel saturated during the step.
        coupling_wrench: ``f_coup`` (6,) on the true plant at the end of the step (dynamics.py).
        coupling_velocity: ``X_dot_coup = K theta_dot`` (6,) on the true plant at the end of the step.
        base_mass_estimate: controller's ``m_hat`` (kg).
        base_mass: true base mass (kg).
        t: simulated time at the end of the step (s).
        log: inner-rate arrays (keys ``t, q, v, q_d, qdot_d, qddot_d, tau, effort, disturbance,
            fuel_used, base_mass_estimate``; shape (n_inner, ...)) when ``step(..., log=True)``, else None.
        inner_q: (n_inner, nq) plant configuration after each inner (controller) step, the last one ``q``
            (both paths; NaN rows after a divergence); the env's controller-rate keep-out check reads it.
    """

    q: np.ndarray
    v: np.ndarray
    q_d: np.ndarray
    qdot_d: np.ndarray
    tracking_error: np.ndarray
    fuel_used_step: float
    fuel_used: float
    fuel_remaining: float
    tau: np.ndarray
    effort: np.ndarray
    effort_max: np.ndarray
    saturated: bool
    coupling_wrench: np.ndarray
    coupling_velocity: np.ndarray
    base_mass_estimate: float
    base_mass: float
    t: float
    log: dict[str, np.ndarray] | None = None
    inner_q: np.ndarray | None = None


class ClosedLoop:
    """Plant + nominal model + controller + reference + disturbance + fuel tank (module docstring).

    Args:
        tracking: ``"DT"`` (direct tracking) or ``"DCT"`` (dynamic-coupling tracking).
        params: robot parameters; default the paper robot.
        nominal: the controller's model; default ``RobotModel(params)``.
        plant: the true plant; default :func:`make_plant` ``(nominal, mismatch)``.
        mismatch: plant-vs-nominal mass errors (ignored if ``plant`` is given).
        disturbance: external disturbance; default none.
        agent_dt, inner_dt: agent and inner steps (s); defaults 0.1 and 0.01.
        blend: reference blend (:mod:`cfsr_gym.reference`).
        controller_kwargs: passed to :class:`~cfsr_gym.controller.HInfController`.
        fuel_update_tol: fuel (kg) burnt before the plant's base inertia is updated (see module docstring).
        seed: seed for the random disturbances.
        fast: run the inner loop compiled (``cfsr_gym._fastloop``, the same operations as the Python
            path, see "Compiled inner loop" in the module docstring). ``None`` (default): compiled when
            it is built and the environment variable ``CFSR_FAST`` is not ``0``; ``False``: the Python
            reference path; ``True``: compiled, ``RuntimeError`` if it cannot be (logged steps and
            unsupported disturbances still run in Python).
    """

    def __init__(
        self,
        tracking: str = "DT",
        params: RobotParams | None = None,
        nominal: RobotModel | None = None,
        plant: RobotModel | None = None,
        mismatch: ModelMismatch | None = None,
        disturbance: Disturbance | None = None,
        agent_dt: float = 0.1,
        inner_dt: float = 0.01,
        blend: str = "cosine",
        controller_kwargs: dict | None = None,
        fuel_update_tol: float = 1e-4,
        seed: int | None = None,
        fast: bool | None = None,
    ) -> None:
        if tracking not in TRACKING_MODES:
            raise ValueError(f"tracking must be one of {TRACKING_MODES}, got {tracking!r}")
        self.tracking = tracking
        self.nominal = nominal if nominal is not None else RobotModel(params)
        self.params = self.nominal.params
        self.plant = plant if plant is not None else make_plant(self.nominal, mismatch)
        if self.plant is self.nominal:
            raise ValueError("plant and nominal must be separate RobotModel instances (use model.copy())")
        if self.plant.nq != self.nominal.nq:
            raise ValueError(
                f"plant and nominal model differ in size (nq {self.plant.nq} vs {self.nominal.nq})"
            )
        #: Generalized coordinates of the robot (6 + n).
        self.nq = self.nominal.nq
        self._zero = np.zeros(self.nq)
        self._zero.flags.writeable = False
        self.controller = HInfController(self.nominal, **(controller_kwargs or {}))
        self.reference = ReferenceGenerator(agent_dt, inner_dt, blend, nq=self.nq)
        self.disturbance = disturbance if disturbance is not None else Disturbance()
        self.disturbance.check_size(self.nq)
        self.agent_dt, self.inner_dt = self.reference.agent_dt, self.reference.inner_dt
        self.n_inner = self.reference.n_inner
        self.tank = FuelTank(
            self.params.fuel_mass, self.params.fuel_mass, self.params.isp, self.params.thruster_lever_arm
        )
        self.fuel_update_tol = float(fuel_update_tol)
        self.seed = seed
        self.fast = fast
        self._fast = self._make_fast()
        self.reset()

    # ------------------------------------------------------------------------------------ compiled path
    def _make_fast(self):
        """The compiled loop on copies of the plant and nominal models, or None (Python path)."""
        want = self.fast
        if want is None:
            want = os.environ.get(FAST_ENV, "1") != "0"
        if not want:
            return None
        mod = _fast_module()
        why = None
        if mod is None:
            why = "cfsr_gym._fastloop is not built for this Pinocchio (reinstall: pip install -e .)"
        elif type(self.controller) is not HInfController or type(self.reference) is not ReferenceGenerator:
            why = "a custom controller or reference generator"
        else:
            fast = _build_fast(mod, self.nominal, self.plant)
            if fast is None:
                why = "the robot model has joints the compiled loop does not know"
            else:
                return fast
        if self.fast:
            raise RuntimeError(f"fast=True but the compiled inner loop cannot run: {why}")
        return None

    def _sync_fast(self) -> None:
        """Copy every body inertia of the plant and the nominal model into the compiled loop."""
        for flag, mdl in ((True, self.plant.model), (False, self.nominal.model)):
            ys = list(mdl.inertias)
            self._fast.set_inertias(
                flag, [float(y.mass) for y in ys], [np.array(y.lever) for y in ys], [y.inertia for y in ys]
            )

    @property
    def uses_fast_path(self) -> bool:
        """True if :meth:`step` runs compiled (``log=False`` and a supported disturbance)."""
        return self._fast is not None and _dist_mode(self.disturbance) is not None

    # ------------------------------------------------------------------------------------ state
    def reset(
        self,
        q0: np.ndarray | None = None,
        v0: np.ndarray | None = None,
        fuel: float | None = None,
        seed: int | None = None,
    ) -> None:
        """Restart at ``q0`` (default: the paper's initial state, theta = 0 for any arm) with velocity ``v0``
        (default 0).

        ``fuel`` (kg, default full) sets the tank, the plant and the nominal model (the fuel gauge is
        known; the controller's estimate restarts at the nominal base mass). ``seed`` reseeds the random
        disturbances (default: the constructor's seed).
        """
        nq = self.nq
        if q0 is None:
            q0 = ScenarioParams().q0_for(nq - 6)
        self.q = check_vector("q0", q0, nq).copy()
        self.v = np.zeros(nq) if v0 is None else check_vector("v0", v0, nq).copy()
        self.tank.reset(fuel)
        self.plant.set_fuel(self.tank.remaining)
        self.nominal.set_fuel(self.tank.remaining)
        self._plant_fuel = self.tank.remaining
        self.controller.reset()
        if self._fast is not None:
            self._sync_fast()
        self.reference.reset(self.q, self.v)
        if seed is not None:
            self.seed = seed
        self.disturbance.reset(np.random.default_rng(self.seed))
        self.t = 0.0
        self._n_step = 0
        self.tau = np.zeros(nq)

    @property
    def fuel_used(self) -> float:
        """Fuel burnt since reset (kg)."""
        return self.tank.used

    @property
    def fuel_remaining(self) -> float:
        """Fuel left (kg)."""
        return self.tank.remaining

    # ------------------------------------------------------------------------------------ stepping
    def step(self, qdot_cmd: np.ndarray, log: bool = False) -> StepResult:
        """Advance one agent step towards the velocity command ``qdot_cmd`` (nq,) (module docstring)."""
        if self._fast is not None and not log:
            mode = _dist_mode(self.disturbance)
            if mode is not None:
                return self._step_fast(qdot_cmd, mode)
        self.reference.set_command(qdot_cmd)
        ctrl = self.controller
        fuel0 = self.tank.used
        rec = self._new_log() if log else None
        effort_max = np.zeros(self.nq)
        saturated = False
        q, v = self.q, self.v
        inner_q = np.full((self.n_inner, self.nq), np.nan)
        for k in range(self.n_inner):
            q, v, tau, effort = self._inner_step(q, v, k, rec)
            inner_q[k] = q
            np.maximum(effort_max, np.abs(effort), out=effort_max)
            saturated = saturated or bool(ctrl.saturated.any())
        if self._plant_fuel != self.tank.remaining:
            self._set_plant_fuel()
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(v))):
            raise FloatingPointError(f"closed loop diverged: q={q}, v={v}")
        self.q, self.v, self.tau = q, v, tau
        q_d, qd_d = self._end_reference(q, v)
        plant = self.plant
        acc = plant.forward_dynamics(q, v, tau)
        cw, cv = plant.coupling_wrench(q, v, acc[ARM]), plant.coupling_velocity(q, v[ARM])
        return self._result(q_d, qd_d, fuel0, effort, effort_max, saturated, cw, cv, log=rec, inner_q=inner_q)

    def _inner_step(
        self, q: np.ndarray, v: np.ndarray, k: int, rec: dict | None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Inner step ``k`` of the Python path (module docstring 1.-5.); returns the new ``q, v``, the
        applied ``tau`` and the physical effort."""
        ctrl, ref, tank, dt = self.controller, self.reference, self.tank, self.inner_dt
        t = self.t
        q_d, qd_d, qdd_d = ref.sample()
        ctrl.prepare(q, v)
        off = None
        if self.tracking == "DCT":
            off, acc = ctrl.coupling_reference(qd_d[ARM], qdd_d[ARM])
            qd_d[:6] += off
            qdd_d[:6] += acc
        tau = ctrl.compute(
            q,
            v,
            q_d,
            qd_d,
            qdd_d,
            dt,
            prepared=True,
            validate=False,
            base_actuated=not tank.empty,
            ref_residual=ref.sampling_residual(),
        )
        force, torque = ctrl.force, ctrl.torque
        scale = tank.burn(force, torque, dt)
        if scale < 1.0:  # the tank ran dry during this step: the thrusters gave what was left
            tau[:6] *= scale
            force = [x * scale for x in force]
            torque = [x * scale for x in torque]
        if self._plant_fuel - tank.remaining >= self.fuel_update_tol:
            self._set_plant_fuel()
        w = self._disturbance_torque(t, q)
        effort = np.concatenate([force, torque, tau[6:]])
        if rec is not None:
            rec["t"][k] = t
            rec["q"][k], rec["v"][k] = q, v
            rec["q_d"][k], rec["qdot_d"][k], rec["qddot_d"][k] = q_d, qd_d, qdd_d
            rec["tau"][k], rec["effort"][k], rec["disturbance"][k] = tau, effort, w
            rec["fuel_used"][k] = tank.used
            rec["base_mass_estimate"][k] = ctrl.base_mass_estimate
        q, v = self.plant.rk4_step(q, v, tau if w is self._zero else tau + w, dt)
        ref.advance(off)
        self._n_step += 1
        self.t = self._n_step * dt
        return q, v, tau, effort

    def _disturbance_torque(self, t: float, q: np.ndarray) -> np.ndarray:
        """The disturbance as a generalized torque (``self._zero`` without one)."""
        dist = self.disturbance
        if type(dist) is Disturbance:
            return self._zero
        w = dist(t, q)
        return w if dist.generalized else _phys_to_generalized(w, q)

    def _set_plant_fuel(self) -> None:
        """Give the plant the tank's fuel (its base mass and inertia)."""
        self.plant.set_fuel(self.tank.remaining)
        self._plant_fuel = self.tank.remaining

    def _new_log(self) -> dict[str, np.ndarray]:
        """Empty inner-rate log arrays of one agent step (:class:`StepResult` ``log``)."""
        n, nq = self.n_inner, self.nq
        rec = {
            k: np.zeros((n, nq))
            for k in ("q", "v", "q_d", "qdot_d", "qddot_d", "tau", "effort", "disturbance")
        }
        for k in ("t", "fuel_used", "base_mass_estimate"):
            rec[k] = np.zeros(n)
        return rec

    def _end_reference(self, q: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Reference ``(q_d, qdot_d)`` at the end of the step (DCT: with the coupling at ``q, v``)."""
        q_d, qd_d, _ = self.reference.sample()
        if self.tracking == "DCT":
            ctrl = self.controller
            ctrl.prepare(q, v)
            qd_d[:6] += ctrl.coupling_reference(qd_d[ARM], qd_d[ARM])[0]
        return q_d, qd_d

    def _result(
        self,
        q_d,
        qd_d,
        fuel0,
        effort,
        effort_max,
        saturated,
        coupling_wrench,
        coupling_velocity,
        log=None,
        inner_q=None,
    ) -> StepResult:
        """The :class:`StepResult` of the step just taken (state, tank and estimate read from ``self``)."""
        q, tank = self.q, self.tank
        return StepResult(
            q=q.copy(),
            v=self.v.copy(),
            q_d=q_d,
            qdot_d=qd_d,
            tracking_error=q - q_d,
            fuel_used_step=tank.used - fuel0,
            fuel_used=tank.used,
            fuel_remaining=tank.remaining,
            tau=self.tau.copy(),
            effort=effort,
            effort_max=effort_max,
            saturated=saturated,
            coupling_wrench=coupling_wrench,
            coupling_velocity=coupling_velocity,
            base_mass_estimate=self.controller.base_mass_estimate,
            base_mass=self.plant.base_mass,
            t=self.t,
            log=log,
            inner_q=inner_q,
        )

    def _step_fast(self, qdot_cmd: np.ndarray, mode: int) -> StepResult:
        """:meth:`step` through the compiled loop (same state updates, same result)."""
        ref, ctrl, tank, plant = self.reference, self.controller, self.tank, self.plant
        cmd = ref._check_command(qdot_cmd)  # set_command's checks; the compiled step does the rest
        ref_in = np.concatenate((ref._q0, ref._v0, ref._v1, ref._offset, cmd))
        n, dt = self.n_inner, self.inner_dt
        if mode:
            dist, q0, k0 = self.disturbance, self.q, self._n_step
            w = np.array([dist(self.t if k == 0 else (k0 + k) * dt, q0) for k in range(n)], dtype=float)
        else:
            w = np.zeros((0, self.nq))  # the compiled step's "no disturbance" table
        lo, hi = ctrl.base_mass_bounds
        com = plant._base_com
        prm = np.array(
            [
                ctrl.base_mass_estimate,
                ctrl.m0,
                lo,
                hi,
                ctrl.adaptation_gain,
                1.0 if ctrl.anti_windup else 0.0,
                ctrl._c,
                ctrl._fmax,
                ctrl._nmax,
                ctrl._tmax,
                tank.remaining,
                tank.used,
                self._plant_fuel,
                self.fuel_update_tol,
                tank.isp,
                tank.lever_arm,
                G0,
                plant.params.base_dry_mass,
                plant._unit_cube_inertia[0, 0],
                com[0],
                com[1],
                com[2],
                dt,
                n,
                1.0 if self.tracking == "DCT" else 0.0,
                self.agent_dt,
                1.0 if ctrl.adaptation_law == "modified_error" else 0.0,
                *ctrl.k_s,
            ]
        )
        fuel0 = tank.used
        deficit = ctrl.deficit.ravel()
        status, saturated, sat, flat = self._fast.step(
            self.q, self.v, ref_in, ref._blend_rows, ctrl.integral, deficit, ctrl._W, prm, w, mode
        )
        nq, flat_at = self.nq, _flat_slices(self.nq)
        out = [flat[a:b] for a, b in flat_at[:17]]
        q, v, offset, integral, scal, tau, effort, effort_max, e, s, tau_unsat = out[:11]
        q_d, qd_d, cw, cv, q0, dv = out[11:]
        ctrl.deficit = flat[flat_at[17][0] : flat_at[19][1]].reshape(3, nq)  # the three rows, in order
        ctrl.s_tilde = flat[flat_at[20][0] : flat_at[20][1]]
        # the reference state set_command leaves (its inner-step tables come from the compiled step)
        t0 = flat_at[-1][1]
        tab = flat[t0 : t0 + 3 * (n + 1) * nq].reshape(3, n + 1, nq)
        inner_q = flat[t0 + 3 * (n + 1) * nq :].reshape(n, nq)
        ref._q0, ref._v0, ref._v1, ref._dv = q0, ref._v1, cmd.copy(), dv
        ref._Q, ref._V, ref._A = tab[0], tab[1], tab[2]
        (m_hat, remaining, used, plant_fuel, _, k_done, f0, f1, f2, n0, n1, n2) = scal.tolist()
        ctrl.base_mass_estimate = m_hat
        ctrl.integral, ctrl.e, ctrl.s, ctrl.tau_unsat = integral, e, s, tau_unsat
        ctrl.saturated = sat if sat.any() else ctrl._NO_SAT
        ctrl.force, ctrl.torque = [f0, f1, f2], [n0, n1, n2]
        ctrl._q = None
        tank.remaining, tank.used = remaining, used
        if plant_fuel != self._plant_fuel:
            # plant.set_fuel without its range check: the value comes from the tank
            plant.fuel = max(plant_fuel, 0.0)
            plant._set_base_inertia(plant.params.base_dry_mass + plant.fuel)
            self._plant_fuel = plant_fuel
        k_done = int(k_done)
        ref._offset = offset
        ref._k = k_done
        self._n_step += k_done
        self.t = self._n_step * dt
        if status == 1:
            raise np.linalg.LinAlgError("nominal base inertia D_sc is not positive definite")
        if status == 2:
            raise FloatingPointError(f"closed loop diverged: q={q}, v={v}")
        if status == 3:
            raise np.linalg.LinAlgError("nominal mass matrix D_hat is not positive definite")
        self.q, self.v, self.tau = q, v, tau
        return self._result(q_d, qd_d, fuel0, effort, effort_max, bool(saturated), cw, cv, inner_q=inner_q)

    # ------------------------------------------------------------------------------------ pickling
    def __getstate__(self):
        state = self.__dict__.copy()
        state["_fast"] = None
        mdl = self.plant.model
        state["_plant_inertias"] = [(float(y.mass), y.lever.copy(), y.inertia.copy()) for y in mdl.inertias]
        return state

    def __setstate__(self, state):
        inertias = state.pop("_plant_inertias", None)
        self.__dict__.update(state)
        if inertias is not None:
            mdl = self.plant.model
            for j, (m, c, i) in enumerate(inertias):
                mdl.inertias[j] = pin.Inertia(m, c, i)
        self.__dict__.setdefault("fast", None)
        if "nq" not in self.__dict__:  # pickled before arms of any length
            self.nq = self.nominal.nq
            self._zero = np.zeros(self.nq)
            self._zero.flags.writeable = False
        self._fast = self._make_fast()
        if self._fast is not None:
            self._sync_fast()


def _build_fast(mod, nominal: RobotModel, plant: RobotModel):
    """A ``_fastloop.FastLoop`` with the joints of ``nominal``, or None for an unsupported structure.

    The compiled models are checked against Pinocchio's Python bindings at a random state (CRBA, RNEA and
    ABA of both models, once the inertias are copied), so a model the transcription gets wrong is never
    used.
    """
    mdl = nominal.model
    pm = plant.model
    if mdl.nq != mdl.nv or mdl.nq < 7:
        return None  # fastloop.cpp takes the floating base and n >= 1 one-dof arm joints
    if pm.njoints != mdl.njoints or list(pm.parents) != list(mdl.parents):
        return None
    kinds, parents, placements, axes = [], [], [], []
    for i in range(1, mdl.njoints):
        j = mdl.joints[i]
        name = j.shortname()
        if i == 1:
            if name != "JointModelComposite" or j.nq != 6:
                return None
            kind, axis = 0, np.zeros(3)
        elif name in _JOINT_KINDS:
            kind = _JOINT_KINDS[name]
            axis = np.array(j.extract().axis, dtype=float) if kind == 4 else np.zeros(3)
        else:
            return None
        if not np.array_equal(mdl.jointPlacements[i].homogeneous, pm.jointPlacements[i].homogeneous):
            return None
        kinds.append(kind)
        parents.append(int(mdl.parents[i]))
        placements.append(np.array(mdl.jointPlacements[i].homogeneous))
        axes.append(axis)
    try:
        fast = mod.FastLoop(kinds, parents, placements, axes)
    except (ValueError, RuntimeError):
        return None
    rng = np.random.default_rng(0)
    q, v, tau = rng.uniform(-0.5, 0.5, (3, mdl.nq))
    for flag, m in ((True, plant), (False, nominal)):
        ys = list(m.model.inertias)
        fast.set_inertias(
            flag, [float(y.mass) for y in ys], [np.array(y.lever) for y in ys], [y.inertia for y in ys]
        )
        checks = (
            (fast.aba(flag, q, v, tau), pin.aba(m.model, m.data, q, v, tau)),
            (fast.crba(flag, q), pin.crba(m.model, m.data, q)),
            (fast.nle(flag, q, v), pin.nonLinearEffects(m.model, m.data, q, v)),
        )
        for got, want in checks:
            if not np.allclose(got, want, rtol=1e-12, atol=1e-12):
                return None
    # the env's kinematics (EE frame, collision bodies) on the plant
    frame = pm.frames[plant.ee_frame]
    geoms = [plant.geom_model.geometryObjects[i] for i in plant._geom_index.values()]
    fast.set_kinematics(
        int(frame.parentJoint),
        np.array(frame.placement.homogeneous),
        [int(g.parentJoint) for g in geoms],
        [np.array(g.placement.homogeneous) for g in geoms],
    )
    k = fast.kinematics(q, v)
    plant.forward(q)
    jac = plant.ee_jacobian(q)
    want = np.concatenate(
        [
            plant.data.oMf[plant.ee_frame].translation,
            jac[:3] @ v,
            [manipulability_of(jac)],
            plant.body_placement_array().ravel(),
        ]
    )
    if not np.allclose(k, want, rtol=1e-12, atol=1e-12):
        return None
    return fast


def _phys_to_generalized(w: np.ndarray, q: np.ndarray) -> np.ndarray:
    """``[F, n, tau_m] -> [F, E(phi)^T n, tau_m]``."""
    out = w.copy()
    out[3], out[4], out[5] = trig_et_mul(zyx_trig(q[3], q[4]), w[3], w[4], w[5])
    return out


def simulate(closed_loop: ClosedLoop, commands: np.ndarray, log: bool = False) -> dict[str, np.ndarray]:
    """Run ``commands`` (T, nq) from the closed loop's current state; return per-step arrays.

    Keys: ``t (T,)``, ``q, v, q_d, qdot_d, tracking_error, tau, effort, effort_max, coupling_wrench (T, 6),
    coupling_velocity (T, 6)``, ``fuel_used, fuel_used_step, base_mass_estimate, base_mass (T,)``,
    ``saturated (T,)``, and with ``log=True`` the concatenated inner-rate log under ``"inner"``.
    """
    cmds = np.asarray(commands, dtype=float)
    nq = closed_loop.nq
    if cmds.ndim != 2 or cmds.shape[1] != nq:
        raise ValueError(f"commands must have shape (T, {nq}), got {cmds.shape}")
    if not np.all(np.isfinite(cmds)):
        raise ValueError("commands contain NaN or inf")
    results = [closed_loop.step(c, log=log) for c in cmds]
    keys = (
        "q",
        "v",
        "q_d",
        "qdot_d",
        "tracking_error",
        "tau",
        "effort",
        "effort_max",
        "coupling_wrench",
        "coupling_velocity",
        "fuel_used",
        "fuel_used_step",
        "base_mass_estimate",
        "base_mass",
        "saturated",
        "t",
    )
    out = {k: np.array([getattr(r, k) for r in results]) for k in keys}
    if log:
        out["inner"] = {k: np.concatenate([r.log[k] for r in results]) for k in results[0].log}
    return out
