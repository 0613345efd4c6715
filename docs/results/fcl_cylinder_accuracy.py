"""python-fcl (libccd GJK) and coal distances between the arm's cylinders against a brute-force reference
(multi-start Nelder-Mead over points of both solids)."""
import numpy as np, fcl, coal
from scipy.spatial.transform import Rotation as R
from scipy.optimize import minimize
rng = np.random.default_rng(1)
def pts(r, h, Rm, t, z, a, f):
    return Rm @ np.array([f * r * np.cos(a), f * r * np.sin(a), z]) + t
def ref(c1, c2):
    (r1, h1, R1, t1), (r2, h2, R2, t2) = c1, c2
    def fun(x):
        return np.linalg.norm(pts(r1, h1, R1, t1, np.clip(x[0], -h1/2, h1/2), x[1], np.clip(x[2], 0, 1))
                              - pts(r2, h2, R2, t2, np.clip(x[3], -h2/2, h2/2), x[4], np.clip(x[5], 0, 1)))
    best = np.inf
    for _ in range(40):
        x0 = [rng.uniform(-h1/2, h1/2), rng.uniform(0, 6.3), 1.0, rng.uniform(-h2/2, h2/2), rng.uniform(0, 6.3), 1.0]
        best = min(best, minimize(fun, x0, method="Nelder-Mead", options=dict(xatol=1e-13, fatol=1e-15, maxiter=40000)).fun)
    return best
cases = []
for k in range(3000):
    R1 = R.random(random_state=rng.integers(1e9)).as_matrix(); R2 = R.random(random_state=rng.integers(1e9)).as_matrix()
    t1 = rng.uniform(-0.1, 0.1, 3); t2 = rng.uniform(-0.1, 0.1, 3) + np.array([0.15, 0, 0])
    c1, c2 = (0.04, 0.25, R1, t1), (0.04, 0.16, R2, t2)
    d_f = fcl.distance(fcl.CollisionObject(fcl.Cylinder(0.04, 0.25), fcl.Transform(R1, t1)),
                       fcl.CollisionObject(fcl.Cylinder(0.04, 0.16), fcl.Transform(R2, t2)), fcl.DistanceRequest(), fcl.DistanceResult())
    d_c = coal.distance(coal.Cylinder(0.04, 0.25), coal.Transform3s(R1, t1), coal.Cylinder(0.04, 0.16), coal.Transform3s(R2, t2),
                        coal.DistanceRequest(), coal.DistanceResult())
    if d_f > 1e-3 and d_c > 1e-3:
        cases.append((abs(d_f - d_c), d_f, d_c, c1, c2))
cases.sort(key=lambda c: -c[0])
print(f"{len(cases)} separated pairs; |fcl - coal|: max {cases[0][0]:.2e}, median {np.median([c[0] for c in cases]):.2e}")
for gap, d_f, d_c, c1, c2 in cases[:12]:
    r = ref(c1, c2)
    print(f"fcl-ref {d_f - r:+.2e}  coal-ref {d_c - r:+.2e}  (d {r:.4f})")
