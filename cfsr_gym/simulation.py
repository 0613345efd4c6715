r"""Closed loop of reference generator, H-infinity controller, saturation, fuel and plant (SPEC §4, §6).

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
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from cfsr_gym.controller import HInfController
from cfsr_gym.conventions import ARM, NQ
from cfsr_gym.disturbance import Disturbance, ModelMismatch, make_plant
from cfsr_gym.dynamics import RobotModel, check_vector
from cfsr_gym.fuel import FuelTank
from cfsr_gym.params import RobotParams, ScenarioParams
from cfsr_gym.reference import ReferenceGenerator

TRACKING_MODES = ("DT", "DCT")
_ZERO = np.zeros(NQ)
_ZERO.flags.writeable = False


@dataclass
class StepResult:
    """Summary of one agent step (all arrays are copies).

    Attributes:
        q, v: plant state at the end of the step (12,).
        q_d, qdot_d: reference at the end of the step (12,) (DCT: including the absorbed coupling).
        tracking_error: ``q - q_d`` at the end of the step (12,).
        fuel_used_step: fuel burnt in this step (kg).
        fuel_used: fuel burnt since reset (kg).
        fuel_remaining: fuel left (kg).
        tau: last applied generalized torque ``[F_sc, tau_phi, tau_m]`` (12,).
        effort: last applied physical effort ``[F_sc (N), n_sc (N m), tau_m (N m)]`` (12,).
        effort_max: max |physical effort| per coordinate over the step's inner steps (12,).
        saturated: True if any channel saturated during the step.
        coupling_wrench: ``f_coup`` (6,) on the true plant at the end of the step (dynamics.py).
        coupling_velocity: ``X_dot_coup = K theta_dot`` (6,) on the true plant at the end of the step.
        base_mass_estimate: controller's ``m_hat`` (kg).
        base_mass: true base mass (kg).
        t: simulated time at the end of the step (s).
        log: inner-rate arrays (keys ``t, q, v, q_d, qdot_d, qddot_d, tau, effort, disturbance,
            fuel_used, base_mass_estimate``; shape (n_inner, ...)) when ``step(..., log=True)``, else None.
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
    ) -> None:
        if tracking not in TRACKING_MODES:
            raise ValueError(f"tracking must be one of {TRACKING_MODES}, got {tracking!r}")
        self.tracking = tracking
        self.nominal = nominal if nominal is not None else RobotModel(params)
        self.params = self.nominal.params
        self.plant = plant if plant is not None else make_plant(self.nominal, mismatch)
        if self.plant is self.nominal:
            raise ValueError("plant and nominal must be separate RobotModel instances (use model.copy())")
        self.controller = HInfController(self.nominal, **(controller_kwargs or {}))
        self.reference = ReferenceGenerator(agent_dt, inner_dt, blend)
        self.disturbance = disturbance if disturbance is not None else Disturbance()
        self.agent_dt, self.inner_dt = self.reference.agent_dt, self.reference.inner_dt
        self.n_inner = self.reference.n_inner
        self.tank = FuelTank(
            self.params.fuel_mass, self.params.fuel_mass, self.params.isp, self.params.thruster_lever_arm
        )
        self.fuel_update_tol = float(fuel_update_tol)
        self.seed = seed
        self.reset()

    # ------------------------------------------------------------------------------------ state
    def reset(
        self,
        q0: np.ndarray | None = None,
        v0: np.ndarray | None = None,
        fuel: float | None = None,
        seed: int | None = None,
    ) -> None:
        """Restart at ``q0`` (default: the paper's initial state) with velocity ``v0`` (default 0).

        ``fuel`` (kg, default full) sets the tank, the plant and the nominal model (the fuel gauge is
        known; the controller's estimate restarts at the nominal base mass). ``seed`` reseeds the random
        disturbances (default: the constructor's seed).
        """
        if q0 is None:
            sc = ScenarioParams()
            q0 = np.concatenate([sc.base_position, sc.base_attitude, sc.joint_angles])
        self.q = check_vector("q0", q0, NQ).copy()
        self.v = np.zeros(NQ) if v0 is None else check_vector("v0", v0, NQ).copy()
        self.tank.reset(fuel)
        self.plant.set_fuel(self.tank.remaining)
        self.nominal.set_fuel(self.tank.remaining)
        self._plant_fuel = self.tank.remaining
        self.controller.reset()
        self.reference.reset(self.q, self.v)
        if seed is not None:
            self.seed = seed
        self.disturbance.reset(np.random.default_rng(self.seed))
        self.t = 0.0
        self._n_step = 0
        self.tau = np.zeros(NQ)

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
        """Advance one agent step towards the velocity command ``qdot_cmd`` (12,) (module docstring)."""
        self.reference.set_command(qdot_cmd)
        ctrl, plant, ref, tank = self.controller, self.plant, self.reference, self.tank
        dt, n = self.inner_dt, self.n_inner
        dct = self.tracking == "DCT"
        dist = self.disturbance
        no_dist = type(dist) is Disturbance
        q, v = self.q, self.v
        fuel0 = tank.used
        effort_max = np.zeros(NQ)
        saturated = False
        if log:
            rec = {
                k: np.zeros((n, NQ))
                for k in ("q", "v", "q_d", "qdot_d", "qddot_d", "tau", "effort", "disturbance")
            }
            rec["t"] = np.zeros(n)
            rec["fuel_used"] = np.zeros(n)
            rec["base_mass_estimate"] = np.zeros(n)
        for k in range(n):
            t = self.t
            q_d, qd_d, qdd_d = ref.sample()
            ctrl.prepare(q, v)
            off = None
            if dct:
                off, acc = ctrl.coupling_reference(qd_d[ARM], qdd_d[ARM])
                qd_d[:6] += off
                qdd_d[:6] += acc
            tau = ctrl.compute(
                q, v, q_d, qd_d, qdd_d, dt, prepared=True, validate=False, base_actuated=not tank.empty
            )
            force, torque = ctrl.force, ctrl.torque
            scale = tank.burn(force, torque, dt)
            if scale < 1.0:
                tau[:6] *= scale
                force = [x * scale for x in force]
                torque = [x * scale for x in torque]
            if self._plant_fuel - tank.remaining >= self.fuel_update_tol:
                plant.set_fuel(tank.remaining)
                self._plant_fuel = tank.remaining
            if no_dist:
                w = _ZERO
            else:
                w = dist(t, q)
                if not dist.generalized:
                    w = _phys_to_generalized(w, q)
            effort = np.concatenate([force, torque, tau[6:]])
            np.maximum(effort_max, np.abs(effort), out=effort_max)
            saturated = saturated or bool(ctrl.saturated.any())
            if log:
                rec["t"][k] = t
                rec["q"][k], rec["v"][k] = q, v
                rec["q_d"][k], rec["qdot_d"][k], rec["qddot_d"][k] = q_d, qd_d, qdd_d
                rec["tau"][k], rec["effort"][k], rec["disturbance"][k] = tau, effort, w
                rec["fuel_used"][k] = tank.used
                rec["base_mass_estimate"][k] = ctrl.base_mass_estimate
            q, v = plant.rk4_step(q, v, tau if no_dist else tau + w, dt)
            ref.advance(off)
            self._n_step += 1
            self.t = self._n_step * dt
        if self._plant_fuel != tank.remaining:
            plant.set_fuel(tank.remaining)
            self._plant_fuel = tank.remaining
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(v))):
            raise FloatingPointError(f"closed loop diverged: q={q}, v={v}")
        self.q, self.v, self.tau = q, v, tau
        q_d, qd_d, _ = ref.sample()
        if dct:
            ctrl.prepare(q, v)
            qd_d[:6] += ctrl.coupling_reference(qd_d[ARM], qd_d[ARM])[0]
        acc = plant.forward_dynamics(q, v, tau)
        return StepResult(
            q=q.copy(),
            v=v.copy(),
            q_d=q_d,
            qdot_d=qd_d,
            tracking_error=q - q_d,
            fuel_used_step=tank.used - fuel0,
            fuel_used=tank.used,
            fuel_remaining=tank.remaining,
            tau=tau.copy(),
            effort=effort,
            effort_max=effort_max,
            saturated=saturated,
            coupling_wrench=plant.coupling_wrench(q, v, acc[ARM]),
            coupling_velocity=plant.coupling_velocity(q, v[ARM]),
            base_mass_estimate=ctrl.base_mass_estimate,
            base_mass=plant.base_mass,
            t=self.t,
            log=rec if log else None,
        )

    # ------------------------------------------------------------------------------------ pickling
    def __getstate__(self):
        state = self.__dict__.copy()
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


def _phys_to_generalized(w: np.ndarray, q: np.ndarray) -> np.ndarray:
    """``[F, n, tau_m] -> [F, E(phi)^T n, tau_m]``."""
    sz, cz = math.sin(q[3]), math.cos(q[3])
    sy, cy = math.sin(q[4]), math.cos(q[4])
    nx, ny, nz = w[3], w[4], w[5]
    out = w.copy()
    out[3] = nz
    out[4] = -sz * nx + cz * ny
    out[5] = cz * cy * nx + sz * cy * ny - sy * nz
    return out


def simulate(closed_loop: ClosedLoop, commands: np.ndarray, log: bool = False) -> dict[str, np.ndarray]:
    """Run ``commands`` (T, 12) from the closed loop's current state; return per-step arrays.

    Keys: ``t (T,)``, ``q, v, q_d, qdot_d, tracking_error, tau, effort, effort_max, coupling_wrench (T, 6),
    coupling_velocity (T, 6)``, ``fuel_used, fuel_used_step, base_mass_estimate, base_mass (T,)``,
    ``saturated (T,)``, and with ``log=True`` the concatenated inner-rate log under ``"inner"``.
    """
    cmds = np.asarray(commands, dtype=float)
    if cmds.ndim != 2 or cmds.shape[1] != NQ:
        raise ValueError(f"commands must have shape (T, {NQ}), got {cmds.shape}")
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
