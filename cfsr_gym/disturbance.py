r"""External disturbances and plant-vs-controller model mismatch (SPEC §6).

Disturbances
    A :class:`Disturbance` maps time ``t`` (s) and configuration ``q`` to a 12-vector added to the applied
    torque over one inner step (held constant by the integrator). By default the vector is *physical*:
    ``[F (3, N, in W), n (3, N m, in W), tau_m (6, N m)]``; :class:`~cfsr_gym.simulation.ClosedLoop` maps
    the base torque to the Euler-rate coordinates, ``tau_phi = E(phi)^T n`` (conventions). A subclass
    with ``generalized = True`` returns ``[F, tau_phi, tau_m]`` directly.

    * :class:`ConstantDisturbance`: ``w = c``.
    * :class:`SinusoidalDisturbance`: ``w = a * sin(2 pi f t + p)`` per coordinate.
    * :class:`RandomDisturbance`: bounded, low-pass-filtered noise: ``x_{k+1} = x_k + (dt/T_c)(u_k - x_k)``,
      ``u_k ~ U(-b, b)`` from a seeded ``numpy.random.Generator``, ``|w| <= b`` per coordinate. A new
      value is drawn whenever ``t`` advances (so it is held over an inner step).
    * ``d1 + d2`` (:class:`CompositeDisturbance`) sums them.

Mismatch
    :class:`ModelMismatch` (relative errors of the base and link masses, an unknown payload at the
    end-effector) and :func:`make_plant`, which builds the true plant from the controller's nominal
    :class:`~cfsr_gym.dynamics.RobotModel` by editing the Pinocchio inertias on a copy.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from cfsr_gym.conventions import NQ
from cfsr_gym.dynamics import RobotModel


def _vec(name: str, x, n: int = NQ) -> np.ndarray:
    a = np.broadcast_to(np.asarray(x, dtype=float), (n,)).copy() if np.ndim(x) == 0 else np.asarray(x, float)
    if a.shape != (n,):
        raise ValueError(f"{name} must be a scalar or have shape ({n},), got {np.shape(x)}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} contains NaN or inf: {a}")
    return a.copy()


class Disturbance:
    """Base class: zero disturbance. Override :meth:`__call__` (and :meth:`reset` if stateful)."""

    #: True if :meth:`__call__` returns generalized ``[F, tau_phi, tau_m]`` instead of physical efforts.
    generalized: bool = False

    def __call__(self, t: float, q: np.ndarray) -> np.ndarray:
        """The disturbance (12,) at time ``t`` and configuration ``q``."""
        return np.zeros(NQ)

    def reset(self, rng: np.random.Generator | None = None) -> None:
        """Restart; random parts reseed from ``rng``."""

    def __add__(self, other: Disturbance) -> CompositeDisturbance:
        return CompositeDisturbance([self, other])


class ConstantDisturbance(Disturbance):
    """Constant ``w = value`` (12,) (physical efforts, module docstring)."""

    def __init__(self, value) -> None:
        self.value = _vec("value", value)

    def __call__(self, t: float, q: np.ndarray) -> np.ndarray:
        return self.value.copy()


class SinusoidalDisturbance(Disturbance):
    """``w = amplitude * sin(2 pi frequency t + phase)`` per coordinate (frequency in Hz)."""

    def __init__(self, amplitude, frequency, phase=0.0) -> None:
        self.amplitude = _vec("amplitude", amplitude)
        self.frequency = _vec("frequency", frequency)
        self.phase = _vec("phase", phase)

    def __call__(self, t: float, q: np.ndarray) -> np.ndarray:
        return self.amplitude * np.sin(2.0 * np.pi * self.frequency * t + self.phase)


class RandomDisturbance(Disturbance):
    """Bounded low-pass-filtered uniform noise, ``|w_i| <= bound_i`` (module docstring).

    Args:
        bound: per-coordinate bound (12,) or scalar (physical units).
        correlation_time: filter time constant T_c (s); default 0.5.
        dt: update interval (s), normally the inner step; default 0.01.
        seed: seed of the own Generator (replaced by :meth:`reset` with a Generator).
    """

    def __init__(self, bound, correlation_time: float = 0.5, dt: float = 0.01, seed: int | None = 0) -> None:
        self.bound = np.abs(_vec("bound", bound))
        if not (correlation_time > 0 and dt > 0):
            raise ValueError("correlation_time and dt must be > 0")
        self.alpha = min(1.0, dt / correlation_time)
        self.seed = seed
        self.reset(np.random.default_rng(seed))

    def reset(self, rng: np.random.Generator | None = None) -> None:
        self.rng = rng if rng is not None else np.random.default_rng(self.seed)
        self.x = np.zeros(NQ)
        self._t = -math.inf

    def __call__(self, t: float, q: np.ndarray) -> np.ndarray:
        if t > self._t:
            self._t = t
            u = self.rng.uniform(-1.0, 1.0, NQ) * self.bound
            self.x += self.alpha * (u - self.x)
        return self.x.copy()


class CompositeDisturbance(Disturbance):
    """Sum of several disturbances (all physical, or all generalized)."""

    def __init__(self, parts) -> None:
        flat: list[Disturbance] = []
        for p in parts:
            flat.extend(p.parts if isinstance(p, CompositeDisturbance) else [p])
        if len({p.generalized for p in flat}) > 1:
            raise ValueError("cannot sum physical and generalized disturbances")
        self.parts = flat
        self.generalized = bool(flat and flat[0].generalized)

    def __call__(self, t: float, q: np.ndarray) -> np.ndarray:
        out = np.zeros(NQ)
        for p in self.parts:
            out += p(t, q)
        return out

    def reset(self, rng: np.random.Generator | None = None) -> None:
        children = rng.spawn(len(self.parts)) if rng is not None else [None] * len(self.parts)
        for p, r in zip(self.parts, children, strict=True):
            p.reset(r)


@dataclass(frozen=True)
class ModelMismatch:
    """True plant vs the controller's nominal model.

    Attributes:
        base_mass: relative error of the true base mass (``0.1`` = the true base, at full tank, is 10 %
            heavier); applied to the dry mass so that fuel burn stays the same; inertia scales with mass.
        link_masses: relative error per link (scalar or 5 values); inertias scale with the mass.
        payload_mass: unknown point mass (kg) at the end-effector (tip of link 5).
    """

    base_mass: float = 0.0
    link_masses: float | tuple[float, ...] = 0.0
    payload_mass: float = 0.0

    def __post_init__(self) -> None:
        lm = np.broadcast_to(np.asarray(self.link_masses, dtype=float), (5,))
        if not (math.isfinite(self.base_mass) and self.base_mass > -1):
            raise ValueError(f"ModelMismatch.base_mass must be finite and > -1, got {self.base_mass!r}")
        if not np.all(np.isfinite(lm)) or np.any(lm <= -1):
            raise ValueError(f"ModelMismatch.link_masses must be finite and > -1, got {self.link_masses!r}")
        if not (math.isfinite(self.payload_mass) and self.payload_mass >= 0):
            raise ValueError(f"ModelMismatch.payload_mass must be finite and >= 0, got {self.payload_mass!r}")


def make_plant(nominal: RobotModel, mismatch: ModelMismatch | None = None) -> RobotModel:
    """The true plant: a copy of ``nominal`` with the masses of ``mismatch`` (Pinocchio inertias edited)."""
    plant = nominal.copy()
    if mismatch is None:
        return plant
    p = plant.params
    if mismatch.base_mass != 0.0:
        dry = p.base_dry_mass + mismatch.base_mass * (p.base_dry_mass + p.fuel_mass)
        if dry <= 0:
            raise ValueError(f"ModelMismatch.base_mass={mismatch.base_mass} leaves a dry base mass <= 0")
        plant.params = dataclasses.replace(p, base_dry_mass=dry)
        plant.set_fuel(plant.fuel)
    lm = np.broadcast_to(np.asarray(mismatch.link_masses, dtype=float), (5,))
    mdl = plant.model
    for i, rel in enumerate(lm):
        if rel == 0.0:
            continue
        j = plant.body_joint[f"link{i + 1}"]
        y = mdl.inertias[j]
        mdl.inertias[j] = pin.Inertia(y.mass * (1 + rel), y.lever.copy(), y.inertia * (1 + rel))
    if mismatch.payload_mass > 0:
        frame = mdl.frames[plant.ee_frame]
        j = frame.parentJoint
        tip = frame.placement.translation.copy()
        mdl.inertias[j] = mdl.inertias[j] + pin.Inertia(mismatch.payload_mass, tip, np.zeros((3, 3)))
    return plant
