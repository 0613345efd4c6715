"""Golden trajectories: fixed action sequences through the full env (controller, plant, fuel, collision).

``python tests/golden.py`` re-records ``tests/data/golden.npz``; do that only for an intended physics change,
and say so in the commit. :func:`record` is what the regression test compares against the file.
"""

from __future__ import annotations

import sys
from pathlib import Path

import gymnasium as gym
import numpy as np

import cfsr_gym  # noqa: F401
from cfsr_gym.disturbance import robustness_preset

PATH = Path(__file__).parent / "data" / "golden.npz"
N_STEPS = 60
#: the ``disturbed`` robustness preset of the paper robot
DISTURBANCE = robustness_preset("disturbed", 12)[0]
MISMATCH = {"base_mass": 0.1, "link_masses": 0.05, "payload_mass": 0.5}
CASES = [
    (env_id, tracking) for env_id in ("CFSR/Reach-v0", "CFSR/ReachObstacle-v0") for tracking in ("DT", "DCT")
]


def actions(n: int = N_STEPS) -> np.ndarray:
    """A smooth, seeded command sweep that moves the base and every joint (normalised units)."""
    rng = np.random.default_rng(1234)
    t = np.arange(n)[:, None] * 0.1
    freq = rng.uniform(0.1, 0.5, 12)
    phase = rng.uniform(0, 2 * np.pi, 12)
    return 0.8 * np.sin(2 * np.pi * freq * t + phase)


def record(env_id: str, tracking: str) -> dict[str, np.ndarray]:
    env = gym.make(env_id, tracking=tracking, disturbance=DISTURBANCE, mismatch=MISMATCH)
    env.reset(seed=0)
    u = env.unwrapped
    fields = ("q", "v", "fuel", "m_hat", "d", "collision", "min_clearance", "reward")
    out: dict[str, list] = {k: [] for k in fields}
    for a in actions():
        _, r, term, trunc, info = env.step(a)
        out["q"].append(u.sim.q.copy())
        out["v"].append(u.sim.v.copy())
        out["fuel"].append(info["fuel_used"])
        out["m_hat"].append(u.sim.controller.base_mass_estimate)
        out["d"].append(info["d"])
        out["collision"].append(info["is_collision"])
        out["min_clearance"].append(min(info["min_clearance"], 1e6))
        out["reward"].append(r)
        if term or trunc:
            break
    return {k: np.asarray(v) for k, v in out.items()}


def key(env_id: str, tracking: str, field: str) -> str:
    return f"{env_id.split('/')[-1]}__{tracking}__{field}"


def main() -> int:
    data = {}
    for env_id, tracking in CASES:
        for field, arr in record(env_id, tracking).items():
            data[key(env_id, tracking, field)] = arr
    PATH.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(PATH, **data)
    print(f"wrote {PATH} ({len(data)} arrays)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
