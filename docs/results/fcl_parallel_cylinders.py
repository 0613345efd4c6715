"""python-fcl and coal distances between two parallel, side-by-side cylinders of the arm (r 4 cm, length
25 cm, axial extents overlapping) against the closed form d = axis separation - 2 r. The arm's links are
parallel whenever the joints between them line up; this is where python-fcl's GJK (libccd) is worst."""

import coal
import fcl
import numpy as np
from scipy.spatial.transform import Rotation

from cfsr_gym.collision.scene import _coal_request

rng = np.random.default_rng(2)
r, length = 0.04, 0.25


def fcl_and_coal(ra, ta, rb, tb):
    """python-fcl's and coal's distance between the two cylinders at (ra, ta) and (rb, tb)."""
    d_f = fcl.distance(
        fcl.CollisionObject(fcl.Cylinder(r, length), fcl.Transform(ra, ta)),
        fcl.CollisionObject(fcl.Cylinder(r, length), fcl.Transform(rb, tb)),
        fcl.DistanceRequest(),
        fcl.DistanceResult(),
    )
    cyl = coal.Cylinder(r, length)
    d_c = coal.distance(
        cyl, coal.Transform3s(ra, ta), cyl, coal.Transform3s(rb, tb), _coal_request(), coal.DistanceResult()
    )
    return d_f, d_c


err_f, err_c = [], []
for _ in range(2000):
    rot = Rotation.random(random_state=rng.integers(1 << 31)).as_matrix()
    sep = rng.uniform(2 * r + 1e-3, 0.3)
    ta = rng.normal(size=3) * 0.2
    tb = ta + rot @ np.array([sep, 0.0, rng.uniform(-0.4, 0.4) * length])
    want = sep - 2 * r
    d_f, d_c = fcl_and_coal(rot, ta, rot, tb)
    err_f.append(d_f - want)
    err_c.append(d_c - want)
err_f, err_c = np.abs(err_f), np.abs(err_c)
print("2000 parallel side-by-side pairs, |distance - (separation - 2 r)|:")
print(f"  python-fcl: max {err_f.max():.2e} m, median {np.median(err_f):.2e} m")
print(f"  coal (GJK tolerance 1e-12): max {err_c.max():.2e} m, median {np.median(err_c):.2e} m")

# Nearly parallel (1e-5 rad), any axial offset (end to end included): the worst against a minimisation.
from scipy.optimize import minimize  # noqa: E402


def inside(t_rot, t_pos, x):
    p = t_rot.T @ (x - t_pos)
    return np.array([r * r - p[0] ** 2 - p[1] ** 2, length / 2 - p[2], length / 2 + p[2]])


def reference(ra, ta, rb, tb):
    best = np.inf
    for z0 in (np.concatenate([ta, tb]), np.concatenate([tb, ta])):
        res = minimize(
            lambda z: np.sum((z[:3] - z[3:]) ** 2),
            z0,
            constraints=[
                {"type": "ineq", "fun": lambda z: inside(ra, ta, z[:3])},
                {"type": "ineq", "fun": lambda z: inside(rb, tb, z[3:])},
            ],
            method="SLSQP",
            options={"ftol": 1e-18, "maxiter": 1000},
        )
        if res.success:
            best = min(best, float(np.sqrt(res.fun)))
    return best


cases = []
for _ in range(2000):
    ra = Rotation.random(random_state=rng.integers(1 << 31)).as_matrix()
    rb = ra @ Rotation.from_rotvec(rng.normal(size=3) * 1e-5).as_matrix()
    ta = rng.normal(size=3) * 0.2
    tb = ta + ra @ np.array([rng.uniform(0.0, 0.2), 0.0, rng.uniform(-0.5, 0.5)])
    d_f, d_c = fcl_and_coal(ra, ta, rb, tb)
    if d_f > 1e-3 and d_c > 1e-3:
        cases.append((abs(d_f - d_c), d_f, d_c, ra, ta, rb, tb))
cases.sort(key=lambda c: -c[0])
print(f"{len(cases)} separated nearly parallel pairs; of the 8 where python-fcl and coal differ most:")
for _gap, d_f, d_c, ra, ta, rb, tb in cases[:8]:
    ref = reference(ra, ta, rb, tb)
    if np.isfinite(ref):  # SLSQP converged
        print(f"  d {ref:.5f} m: python-fcl {d_f - ref:+.2e}, coal {d_c - ref:+.2e}")
