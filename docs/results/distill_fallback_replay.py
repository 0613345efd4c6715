"""Replay recorded distances (distill_fallback_trace.py) through the stall test of
``training.residual``'s fallback, ``b[t-K] - b[t] < m`` with ``b`` the best distance so far, while
``d > radius``: for each (K, m), on how many safe episodes it fires (false alarms) and where it fires on the
given failures against their collision step.

    python docs/results/distill_fallback_replay.py TRACES.npz [...] --failures SEED:COLLISION_STEP ...
"""

import argparse

import numpy as np


def first_stall(dist: np.ndarray, window: int, progress: float, radius: float = 0.2) -> int | None:
    best = np.minimum.accumulate(dist)
    for t in range(window, len(dist)):
        if dist[t] > radius and best[t - window] - best[t] < progress:
            return t
    return None


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("traces", nargs="+")
    p.add_argument("--failures", nargs="*", default=[], help="SEED:COLLISION_STEP")
    args = p.parse_args()
    z = {}
    for path in args.traces:
        data = np.load(path)
        z.update({k: data[k] for k in data.files})
    seeds = sorted(int(k) for k in z if "_" not in k)
    failures = dict(tuple(int(v) for v in f.split(":")) for f in args.failures)
    safe = [s for s in seeds if z[f"{s}_meta"][0] == 1]
    print(f"{len(seeds)} episodes, {len(safe)} safe")
    for window in (40, 60, 80, 100, 150):
        for progress in (0.005, 0.01, 0.02):
            alarms = sum(first_stall(z[str(s)], window, progress) is not None for s in safe)
            caught = {s: (first_stall(z[str(s)], window, progress), c) for s, c in failures.items()}
            head = f"K {window:3d}  m {progress:.3f}  false alarms {alarms:3d}"
            print(f"{head}  fires (step, collision): {caught}")


if __name__ == "__main__":
    main()
