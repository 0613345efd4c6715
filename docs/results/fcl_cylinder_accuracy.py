"""python-fcl (libccd GJK) and coal distances between two of the arm's cylinders (r 4 cm, lengths 25 and
16 cm) against a brute-force reference (multi-start Nelder-Mead over points of both solids)."""

import coal
import fcl
import numpy as np
from scipy.optimize import minimize
from scipy.spatial.transform import Rotation

rng = np.random.default_rng(1)


def point(r, h, rot, t, z, a, f):
    return rot @ np.array([f * r * np.cos(a), f * r * np.sin(a), z]) + t


def reference(c1, c2, starts=40):
    (r1, h1, rot1, t1), (r2, h2, rot2, t2) = c1, c2

    def gap(x):
        p1 = point(r1, h1, rot1, t1, np.clip(x[0], -h1 / 2, h1 / 2), x[1], np.clip(x[2], 0, 1))
        p2 = point(r2, h2, rot2, t2, np.clip(x[3], -h2 / 2, h2 / 2), x[4], np.clip(x[5], 0, 1))
        return np.linalg.norm(p1 - p2)

    opts = {"xatol": 1e-13, "fatol": 1e-15, "maxiter": 40000}
    best = np.inf
    for _ in range(starts):
        x0 = [
            rng.uniform(-h1 / 2, h1 / 2),
            rng.uniform(0, 6.3),
            1.0,
            rng.uniform(-h2 / 2, h2 / 2),
            rng.uniform(0, 6.3),
            1.0,
        ]
        best = min(best, minimize(gap, x0, method="Nelder-Mead", options=opts).fun)
    return best


cases = []
for _ in range(3000):
    rot1, rot2 = (Rotation.random(random_state=rng.integers(1e9)).as_matrix() for _ in range(2))
    t1 = rng.uniform(-0.1, 0.1, 3)
    t2 = rng.uniform(-0.1, 0.1, 3) + np.array([0.15, 0, 0])
    c1, c2 = (0.04, 0.25, rot1, t1), (0.04, 0.16, rot2, t2)
    o1 = fcl.CollisionObject(fcl.Cylinder(0.04, 0.25), fcl.Transform(rot1, t1))
    o2 = fcl.CollisionObject(fcl.Cylinder(0.04, 0.16), fcl.Transform(rot2, t2))
    d_f = fcl.distance(o1, o2, fcl.DistanceRequest(), fcl.DistanceResult())
    d_c = coal.distance(
        coal.Cylinder(0.04, 0.25), coal.Transform3s(rot1, t1), coal.Cylinder(0.04, 0.16),
        coal.Transform3s(rot2, t2), coal.DistanceRequest(), coal.DistanceResult(),
    )  # fmt: skip
    if d_f > 1e-3 and d_c > 1e-3:
        cases.append((abs(d_f - d_c), d_f, d_c, c1, c2))
cases.sort(key=lambda c: -c[0])
med = np.median([c[0] for c in cases])
print(f"{len(cases)} separated pairs; |fcl - coal|: max {cases[0][0]:.2e}, median {med:.2e}")
for _gap, d_f, d_c, c1, c2 in cases[:12]:
    r = reference(c1, c2)
    print(f"fcl-ref {d_f - r:+.2e}  coal-ref {d_c - r:+.2e}  (d {r:.4f})")
