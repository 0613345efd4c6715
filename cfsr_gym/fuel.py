r"""Thruster fuel model (design §2.2): mass flow from the applied base wrench, and the tank.

``m_dot = (||F_sc||_1 + ||n_sc||_1 / l) / (I_sp g0)`` with the base force ``F_sc`` (N) and the *physical*
base torque ``n_sc`` (N m) (see :mod:`cfsr_gym.conventions`), lever arm ``l`` = 0.25 m, ``I_sp`` = 220 s,
``g0`` = 9.80665 m/s^2. The wrench is held over each inner step, so the fuel burnt in a step of length
``dt`` is exactly ``m_dot dt``. When the tank cannot supply a step's demand the base wrench is scaled down
to what is left (zero once empty); the arm's joint motors are electric and unaffected.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from cfsr_gym.conventions import G0


def fuel_rate(force: np.ndarray, torque: np.ndarray, isp: float = 220.0, lever_arm: float = 0.25) -> float:
    """Fuel mass flow (kg/s) for a base force (N) and physical base torque (N m)."""
    f = abs(force[0]) + abs(force[1]) + abs(force[2])
    n = abs(torque[0]) + abs(torque[1]) + abs(torque[2])
    return (f + n / lever_arm) / (isp * G0)


def fuel_per_velocity_change(
    mass: float, inertia: float, isp: float = 220.0, lever_arm: float = 0.25
) -> np.ndarray:
    """Fuel (kg) per unit change of each base velocity coordinate, (6,): the impulse of :func:`fuel_rate`'s
    model, ``m |dv|`` and ``I |dw| / lever_arm``, over ``isp g0`` (the planner's f7; ``inertia`` the
    base's about each axis, kg m²)."""
    return np.r_[np.full(3, mass), np.full(3, inertia / lever_arm)] / (isp * G0)


@dataclass
class FuelTank:
    """Mutable fuel state.

    Attributes:
        capacity: full tank (kg).
        remaining: fuel left (kg).
        used: fuel burnt since the last :meth:`reset` (kg); never decreases.
        isp: specific impulse (s).
        lever_arm: thruster lever arm for torques (m).
    """

    capacity: float
    remaining: float
    isp: float = 220.0
    lever_arm: float = 0.25
    used: float = 0.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.capacity) and self.capacity >= 0):
            raise ValueError(f"FuelTank.capacity must be finite and >= 0 kg, got {self.capacity!r}")
        self.reset(self.remaining)

    def reset(self, remaining: float | None = None) -> None:
        """Refill to ``remaining`` kg (default: full) and zero the ``used`` counter."""
        r = self.capacity if remaining is None else float(remaining)
        if not (math.isfinite(r) and 0 <= r <= self.capacity + 1e-9):
            raise ValueError(f"fuel must lie in [0, {self.capacity}] kg, got {remaining!r}")
        self.remaining = min(r, self.capacity)
        self.used = 0.0

    @property
    def empty(self) -> bool:
        """True when no fuel is left."""
        return self.remaining <= 0.0

    def burn(self, force: np.ndarray, torque: np.ndarray, dt: float) -> float:
        """Burn the fuel for holding the wrench over ``dt``; return the scale (in [0, 1]) actually supplied.

        The caller multiplies the base wrench by the returned scale (1 normally, < 1 when the tank runs
        dry within the step, 0 when empty).
        """
        demand = fuel_rate(force, torque, self.isp, self.lever_arm) * dt
        if demand <= 0.0:
            return 1.0
        if demand <= self.remaining:
            self.remaining -= demand
            self.used += demand
            return 1.0
        scale = self.remaining / demand
        self.used += self.remaining
        self.remaining = 0.0
        return scale
