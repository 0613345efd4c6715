r"""External disturbances and plant-vs-controller model mismatch (design §6).

Disturbances
    A :class:`Disturbance` maps time ``t`` (s) and configuration ``q`` to a vector of q's size (6 + n,
    12 for the paper robot) added to the applied torque over one inner step (held constant by the
    integrator). By default the vector is *physical*: ``[F (3, N, in W), n (3, N m, in W), tau_m (n, N m)]``;
    :class:`~cfsr_gym.simulation.ClosedLoop` maps
    the base torque to the Euler-rate coordinates, ``tau_phi = E(phi)^T n`` (conventions). A subclass
    with ``generalized = True`` returns ``[F, tau_phi, tau_m]`` directly. A scalar parameter applies to
    every coordinate of whatever robot the disturbance acts on; a vector must have the robot's nq entries
    (checked on the first call, with a ``ValueError`` naming both sizes).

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
from dataclasses import dataclass, fields
from typing import Any

import numpy as np
import pinocchio as pin

from cfsr_gym.dynamics import RobotModel


def _vec(name: str, x) -> np.ndarray:
    """A scalar (kept 0-d: it applies to every coordinate) or a 1-D vector of finite floats."""
    a = np.array(x, dtype=float)
    if a.ndim > 1 or a.size == 0:
        raise ValueError(f"{name} must be a scalar or a vector of nq = 6 + n values, got shape {np.shape(x)}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} contains NaN or inf: {a}")
    return a


def _sized(owner: str, name: str, a: np.ndarray, n: int) -> np.ndarray:
    """``a`` (from :func:`_vec`) as an (n,) vector for a robot with nq = n (a scalar fills it)."""
    if a.ndim == 0:
        return np.full(n, float(a))
    if a.shape != (n,):
        raise ValueError(
            f"{owner}.{name} has {a.size} entries but the robot has nq = {n} coordinates (6 base + "
            f"{n - 6} joints); give {n} values or a scalar"
        )
    return a


class Disturbance:
    """Base class: zero disturbance. Override :meth:`__call__` (and :meth:`reset` if stateful)."""

    #: True if :meth:`__call__` returns generalized ``[F, tau_phi, tau_m]`` instead of physical efforts.
    generalized: bool = False

    def __call__(self, t: float, q: np.ndarray) -> np.ndarray:
        """The disturbance (nq,) at time ``t`` and configuration ``q`` (nq,)."""
        return np.zeros(len(q))

    def reset(self, rng: np.random.Generator | None = None) -> None:
        """Restart; random parts reseed from ``rng``."""

    #: Vector parameters (attribute names) that must have the robot's nq entries unless scalar.
    _sized_fields: tuple[str, ...] = ()

    def check_size(self, nq: int) -> None:
        """Raise ``ValueError`` naming the parameter unless this disturbance fits a robot with ``nq``
        coordinates (the closed loop calls it on construction)."""
        for name in self._sized_fields:
            _sized(type(self).__name__, name, getattr(self, name), nq)

    def __add__(self, other: Disturbance) -> CompositeDisturbance:
        return CompositeDisturbance([self, other])


class ConstantDisturbance(Disturbance):
    """Constant ``w = value`` (nq,) or scalar (physical efforts, module docstring)."""

    _sized_fields = ("value",)

    def __init__(self, value) -> None:
        self.value = _vec("value", value)

    def __call__(self, t: float, q: np.ndarray) -> np.ndarray:
        return _sized("ConstantDisturbance", "value", self.value, len(q)).copy()


class SinusoidalDisturbance(Disturbance):
    """``w = amplitude * sin(2 pi frequency t + phase)`` per coordinate (frequency in Hz)."""

    _sized_fields = ("amplitude", "frequency", "phase")

    def __init__(self, amplitude, frequency, phase=0.0) -> None:
        self.amplitude = _vec("amplitude", amplitude)
        self.frequency = _vec("frequency", frequency)
        self.phase = _vec("phase", phase)
        self._fitted: tuple | None = None

    def _fit(self, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        if self._fitted is None or self._fitted[0] != n:
            own = "SinusoidalDisturbance"
            self._fitted = (
                n,
                *(_sized(own, k, getattr(self, k), n) for k in ("amplitude", "frequency", "phase")),
            )
        return self._fitted[1:]

    def __call__(self, t: float, q: np.ndarray) -> np.ndarray:
        amplitude, frequency, phase = self._fit(len(q))
        return amplitude * np.sin(2.0 * np.pi * frequency * t + phase)


class RandomDisturbance(Disturbance):
    """Bounded low-pass-filtered uniform noise, ``|w_i| <= bound_i`` (module docstring).

    Args:
        bound: per-coordinate bound (nq,) or scalar (physical units).
        correlation_time: filter time constant T_c (s); default 0.5.
        dt: update interval (s), normally the inner step; default 0.01.
        seed: seed of the own Generator (replaced by :meth:`reset` with a Generator).
    """

    _sized_fields = ("bound",)

    def __init__(self, bound, correlation_time: float = 0.5, dt: float = 0.01, seed: int | None = 0) -> None:
        self.bound = np.abs(_vec("bound", bound))
        if not (correlation_time > 0 and dt > 0):
            raise ValueError("correlation_time and dt must be > 0")
        self.alpha = min(1.0, dt / correlation_time)
        self.seed = seed
        self.reset(np.random.default_rng(seed))

    def reset(self, rng: np.random.Generator | None = None) -> None:
        self.rng = rng if rng is not None else np.random.default_rng(self.seed)
        self.x: np.ndarray | None = None  # sized by the first call (the robot's nq)
        self._t = -math.inf

    def __call__(self, t: float, q: np.ndarray) -> np.ndarray:
        n = len(q)
        if self.x is None or self.x.shape != (n,):
            self._bound_n = _sized("RandomDisturbance", "bound", self.bound, n)
            self.x = np.zeros(n)
        if t > self._t:
            self._t = t
            u = self.rng.uniform(-1.0, 1.0, n) * self._bound_n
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

    def check_size(self, nq: int) -> None:
        for p in self.parts:
            p.check_size(nq)

    def __call__(self, t: float, q: np.ndarray) -> np.ndarray:
        out = np.zeros(len(q))
        for p in self.parts:
            out += p(t, q)
        return out

    def reset(self, rng: np.random.Generator | None = None) -> None:
        children = rng.spawn(len(self.parts)) if rng is not None else [None] * len(self.parts)
        for p, r in zip(self.parts, children, strict=True):
            p.reset(r)


_DISTURBANCES = {
    "constant": ConstantDisturbance,
    "sinusoidal": SinusoidalDisturbance,
    "random": RandomDisturbance,
}


def parse_disturbance(spec: Any) -> Disturbance | None:
    """A disturbance from a user spec: a :class:`Disturbance` (or None) as is, a list of specs summed, or a
    dict ``{"type": "constant" | "sinusoidal" | "random", **arguments}``. Raises ``ValueError``."""
    if spec is None or isinstance(spec, Disturbance):
        return spec
    if isinstance(spec, (list, tuple)):
        return CompositeDisturbance([parse_disturbance(s) for s in spec])
    if not isinstance(spec, dict) or spec.get("type") not in _DISTURBANCES:
        raise ValueError(
            f"disturbance must be a Disturbance, a list of them, or a dict with 'type' in "
            f"{sorted(_DISTURBANCES)}; got {spec!r}"
        )
    spec = dict(spec)
    cls = _DISTURBANCES[spec.pop("type")]
    try:
        return cls(**spec)
    except TypeError as exc:
        raise ValueError(f"disturbance {cls.__name__}: {exc}") from exc


@dataclass(frozen=True)
class ModelMismatch:
    """True plant vs the controller's nominal model.

    Attributes:
        base_mass: relative error of the true base mass (``0.1`` = the true base, at full tank, is 10 %
            heavier); applied to the dry mass so that fuel burn stays the same; inertia scales with mass.
        link_masses: relative error per arm body with mass (scalar, or one value per such body in chain
            order: 5 for the paper robot, links 1..5); inertias scale with the mass.
        payload_mass: unknown point mass (kg) at the end-effector frame (tip of link 5 on the paper robot).
    """

    base_mass: float = 0.0
    link_masses: float | tuple[float, ...] = 0.0
    payload_mass: float = 0.0

    def __post_init__(self) -> None:
        lm = np.asarray(self.link_masses, dtype=float)
        if lm.ndim > 1 or lm.size == 0:
            raise ValueError(
                "ModelMismatch.link_masses must be a scalar or one value per arm link, got "
                f"{self.link_masses!r}"
            )
        if not (math.isfinite(self.base_mass) and self.base_mass > -1):
            raise ValueError(f"ModelMismatch.base_mass must be finite and > -1, got {self.base_mass!r}")
        if not np.all(np.isfinite(lm)) or np.any(lm <= -1):
            raise ValueError(f"ModelMismatch.link_masses must be finite and > -1, got {self.link_masses!r}")
        if not (math.isfinite(self.payload_mass) and self.payload_mass >= 0):
            raise ValueError(f"ModelMismatch.payload_mass must be finite and >= 0, got {self.payload_mass!r}")


def parse_mismatch(spec: Any) -> ModelMismatch | None:
    """A :class:`ModelMismatch` (or None) as is, or one from a dict of its fields (unknown names are a
    ``ValueError`` naming the valid ones)."""
    if spec is None or isinstance(spec, ModelMismatch):
        return spec
    if not isinstance(spec, dict):
        raise ValueError(f"mismatch must be a ModelMismatch or a dict of its fields, got {spec!r}")
    valid = {f.name for f in fields(ModelMismatch)}
    unknown = set(spec) - valid
    if unknown:
        raise ValueError(f"unknown mismatch field(s) {sorted(unknown)}; valid: {sorted(valid)}")
    return ModelMismatch(**spec)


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
    # The arm's bodies with mass, in chain order (paper robot: links 1..5; the massless wrist is skipped).
    arm = [j for j in plant._massive_joints() if j != plant._base_joint]
    raw = np.asarray(mismatch.link_masses, dtype=float)
    if raw.ndim == 1 and raw.size != len(arm):
        raise ValueError(
            f"ModelMismatch.link_masses has {raw.size} values but the robot has {len(arm)} arm links with "
            f"mass; give {len(arm)} values or a scalar"
        )
    lm = np.broadcast_to(raw, (len(arm),))
    mdl = plant.model
    for j, rel in zip(arm, lm, strict=True):
        if rel == 0.0:
            continue
        y = mdl.inertias[j]
        mdl.inertias[j] = pin.Inertia(y.mass * (1 + rel), y.lever.copy(), y.inertia * (1 + rel))
    if mismatch.payload_mass > 0:
        frame = mdl.frames[plant.ee_frame]
        j = frame.parentJoint
        tip = frame.placement.translation.copy()
        mdl.inertias[j] = mdl.inertias[j] + pin.Inertia(mismatch.payload_mass, tip, np.zeros((3, 3)))
    return plant


# --------------------------------------------------------------------------------------------------
# Robustness presets (the env's ``robustness`` argument; cfsr-evaluate --robustness)
# --------------------------------------------------------------------------------------------------
#: The named conditions an agent is evaluated under. ``disturbed``: a constant plus a 0.3 Hz sinusoidal
#: physical wrench on the base (N, N m) and torques on joints 1-2 (N m), the golden test's; ``mismatch``:
#: the true base 10 % and every arm link 20 % heavier than the controller's model; ``payload``: an unknown
#: 2 kg point mass at the end effector (a captured part).
ROBUSTNESS_PRESETS = ("nominal", "disturbed", "mismatch", "payload")
_DISTURBED_BASE = {
    "constant": ([0.3, -0.2, 0.1, 0.02, 0.0, -0.01], [0.05]),
    "sinusoidal": ([0.2, 0.2, 0.0, 0.0, 0.0, 0.01], [0.0, 0.02]),
}
_PRESET_MISMATCH = {"mismatch": {"base_mass": 0.1, "link_masses": 0.2}, "payload": {"payload_mass": 2.0}}


def robustness_preset(name: str, nq: int = 12) -> tuple[list[dict] | None, dict | None]:
    """``(disturbance spec, mismatch spec)`` of a preset for a robot of ``nq = 6 + n`` coordinates (the joint
    entries of ``disturbed`` are padded with zeros for longer arms and cut for shorter ones).

    Raises:
        ValueError: an unknown name (the message lists the presets).
    """
    if name not in ROBUSTNESS_PRESETS:
        raise ValueError(f"robustness must be one of {list(ROBUSTNESS_PRESETS)}, got {name!r}")
    if name == "disturbed":
        specs = []
        for kind, (base, joints) in _DISTURBED_BASE.items():
            vec = np.zeros(nq)
            vec[:6] = base
            j = np.asarray(joints)[: nq - 6]
            vec[6 : 6 + j.size] = j
            key = "value" if kind == "constant" else "amplitude"
            spec = {"type": kind, key: vec.tolist()}
            if kind == "sinusoidal":
                spec["frequency"] = 0.3
            specs.append(spec)
        return specs, None
    return None, _PRESET_MISMATCH.get(name)


def combine_mismatch(a: ModelMismatch | None, b: ModelMismatch | None) -> ModelMismatch | None:
    """Both mismatches at once: relative mass errors and payloads add."""
    if a is None or b is None:
        return a if b is None else b
    lm = np.asarray(a.link_masses, dtype=float) + np.asarray(b.link_masses, dtype=float)
    return ModelMismatch(
        base_mass=a.base_mass + b.base_mass,
        link_masses=float(lm) if lm.ndim == 0 else tuple(lm.tolist()),
        payload_mass=a.payload_mass + b.payload_mass,
    )


def apply_robustness(
    name: str, disturbance: Disturbance | None, mismatch: ModelMismatch | None, nq: int
) -> tuple[Disturbance | None, ModelMismatch | None]:
    """The user's disturbance and mismatch with preset ``name`` added (disturbances sum, mismatches add)."""
    dist_spec, mm_spec = robustness_preset(name, nq)
    dist = parse_disturbance(dist_spec)
    if dist is not None and disturbance is not None:
        dist = CompositeDisturbance([disturbance, dist])
    elif dist is None:
        dist = disturbance
    return dist, combine_mismatch(mismatch, parse_mismatch(mm_spec))
