"""Primitive-primitive distances (coal; cfsr_gym/_ext/geometry.cpp and its Python twin in the scene).

Checked against answers that share no code with coal: the closed form of parallel cylinders and of
spheres, and a constrained minimisation (scipy's SLSQP over one point in each convex shape) for every pair
of the shipped kinds; then the compiled scene against the Python path on env trajectories.
"""

from __future__ import annotations

import copy
import pickle

import coal
import gymnasium as gym
import numpy as np
import pytest
from scipy.optimize import minimize
from scipy.spatial.transform import Rotation

import cfsr_gym  # noqa: F401
from cfsr_gym.collision import scene as scene_mod

compiled = pytest.mark.skipif(scene_mod._PrimitiveDistances is None, reason="cfsr_gym._geometry not built")

#: m: the agreement the speed issue asks of the compiled distances.
TOL = 1e-9
SHAPES = {"box": (0.3, 0.2, 0.4), "cylinder": (0.04, 0.25), "sphere": (0.07,)}


def _placement(rot: np.ndarray, pos: np.ndarray) -> np.ndarray:
    t = np.eye(4)
    t[:3, :3], t[:3, 3] = rot, pos
    return t


def _inside(kind: str, size, t: np.ndarray):
    """Constraint g(x) >= 0 of a point x (W) in the shape at placement t."""

    def g(x):
        p = t[:3, :3].T @ (x - t[:3, 3])
        if kind == "box":
            h = np.asarray(size) / 2
            return np.concatenate([h - p, h + p])
        if kind == "cylinder":
            r, h = size[0], size[1] / 2
            return np.array([r * r - p[0] ** 2 - p[1] ** 2, h - p[2], h + p[2]])
        return np.array([size[0] ** 2 - p @ p])

    return g


def _slsqp_distance(ka, ta, kb, tb) -> float:
    """min |x - y| over x in shape a, y in shape b (a convex problem: SLSQP from several starts)."""
    ga, gb = _inside(ka, SHAPES[ka], ta), _inside(kb, SHAPES[kb], tb)
    cons = [{"type": "ineq", "fun": lambda z: ga(z[:3])}, {"type": "ineq", "fun": lambda z: gb(z[3:])}]
    best = np.inf
    for z0 in (np.concatenate([ta[:3, 3], tb[:3, 3]]), np.concatenate([tb[:3, 3], ta[:3, 3]])):
        r = minimize(
            lambda z: np.sum((z[:3] - z[3:]) ** 2),
            z0,
            jac=lambda z: np.concatenate([2 * (z[:3] - z[3:]), -2 * (z[:3] - z[3:])]),
            constraints=cons,
            method="SLSQP",
            options={"ftol": 1e-18, "maxiter": 1000},
        )
        if r.success and min(ga(r.x[:3]).min(), gb(r.x[3:]).min()) > -1e-12:
            best = min(best, float(np.sqrt(r.fun)))
    return best


def _scene_of(kinds, placements, obj_kind="sphere", obj_t=None):
    """A bare scene: bodies of the given kinds (no excluded pairs), one primitive object."""
    from cfsr_gym.collision import BoxObstacle, SphereObstacle
    from cfsr_gym.collision.shapes import BodyShape

    shapes = {f"b{i}": BodyShape(f"b{i}", k, SHAPES[k]) for i, k in enumerate(kinds)}
    t = np.eye(4) if obj_t is None else obj_t
    c = tuple(t[:3, 3])
    obj = (
        SphereObstacle(c, SHAPES["sphere"][0], name="o")
        if obj_kind == "sphere"
        else BoxObstacle(c, SHAPES["box"], rotation=tuple(map(tuple, t[:3, :3])), name="o")
    )
    sc = scene_mod.CollisionScene(shapes, None, [obj], ee_body=None, margin=np.inf)
    sc.update_array(np.stack(placements))
    return sc


def test_parallel_cylinders_match_the_closed_form():
    """Side by side and parallel, with overlapping axial extents: d = axis separation - 2 r.

    python-fcl 0.7 is off by up to 2 cm on such pairs (the arm's parallel links); coal is not."""
    rng = np.random.default_rng(0)
    r, length = SHAPES["cylinder"]
    for _ in range(50):
        rot = Rotation.random(random_state=rng.integers(1 << 31)).as_matrix()
        sep = rng.uniform(2 * r + 1e-3, 0.3)
        shift = rng.uniform(-0.4, 0.4) * length
        ta = _placement(rot, rng.normal(size=3) * 0.2)
        tb = _placement(rot, ta[:3, 3] + rot @ np.array([sep, 0.0, shift]))
        cyl = coal.Cylinder(r, length)
        tfa, tfb = scene_mod._coal_tf(ta), scene_mod._coal_tf(tb)
        d = coal.distance(cyl, tfa, cyl, tfb, scene_mod._coal_request(), coal.DistanceResult())
        assert abs(d - (sep - 2 * r)) < TOL
        if scene_mod._PrimitiveDistances is not None:
            sc = _scene_of(["cylinder", "cylinder"], [ta, tb], obj_t=_placement(np.eye(3), np.full(3, 9.0)))
            assert abs(sc.self_distances()[0] - (sep - 2 * r)) < TOL
        sc_py = _scene_of(["cylinder", "cylinder"], [ta, tb], obj_t=_placement(np.eye(3), np.full(3, 9.0)))
        sc_py._compiled = None
        assert abs(sc_py.self_distances()[0] - (sep - 2 * r)) < TOL


def _separated(ka: str, kb: str, seed: int, n: int = 12):
    """``n`` random placements of shapes ``ka`` and ``kb`` 1 cm to 1 m apart, with SLSQP's distance."""
    rng = np.random.default_rng(seed)
    found = 0
    while found < n:
        ta, tb = (
            _placement(
                Rotation.random(random_state=rng.integers(1 << 31)).as_matrix(), rng.normal(size=3) * 0.3
            )
            for _ in range(2)
        )
        want = _slsqp_distance(ka, ta, kb, tb)
        if 0.01 < want < 1.0:
            found += 1
            yield ta, tb, want


def _both_paths(make_scene):
    """The scene built by ``make_scene()`` on the compiled path (where built) and on the Python path."""
    for use_compiled in (True, False):
        sc = make_scene()
        if not use_compiled:
            sc._compiled = None
        elif sc._compiled is None:
            continue
        yield use_compiled, sc


@pytest.mark.parametrize(
    ("body", "obj", "seed"),
    [
        ("box", "sphere", 1),
        ("cylinder", "sphere", 2),
        ("box", "box", 3),
        ("cylinder", "box", 4),
        ("sphere", "box", 5),
    ],
)
def test_body_object_distances_match_a_constrained_minimisation(body, obj, seed):
    """Both paths of ``distances()`` against SLSQP within 1e-9 m, nearest points on the surfaces."""
    for ta, tb, want in _separated(body, obj, seed):
        for use_compiled, sc in _both_paths(
            lambda ta=ta, tb=tb: _scene_of([body], [ta], obj_kind=obj, obj_t=tb)
        ):
            rep = sc.distances()
            got = rep.distance[0, 0]
            assert abs(got - want) < TOL, (use_compiled, got, want)
            pa, pb = rep.nearest_points_body[0, 0], rep.nearest_points_object[0, 0]
            assert abs(np.linalg.norm(pa - pb) - want) < 1e-8
            assert _inside(body, SHAPES[body], ta)(pa).min() > -1e-8
            assert _inside(obj, SHAPES[obj], tb)(pb).min() > -1e-8


@pytest.mark.parametrize(
    ("a", "b", "seed"), [("box", "cylinder", 6), ("cylinder", "cylinder", 7), ("sphere", "cylinder", 8)]
)
def test_self_distances_match_a_constrained_minimisation(a, b, seed):
    far = _placement(np.eye(3), np.full(3, 9.0))
    for ta, tb, want in _separated(a, b, seed):
        for _, sc in _both_paths(lambda ta=ta, tb=tb: _scene_of([a, b], [ta, tb], obj_t=far)):
            np.testing.assert_allclose(sc.self_distances(), [want, want], rtol=0, atol=TOL)


def test_overlap_reads_zero_on_both_paths():
    t = _placement(np.eye(3), np.zeros(3))
    for use_compiled in (True, False):
        sc = _scene_of(["box", "cylinder"], [t, t], obj_kind="box", obj_t=t)
        if not use_compiled:
            sc._compiled = None
        rep = sc.distances()
        assert np.all(rep.distance == 0.0) and np.isnan(rep.nearest_points_body).all()
        assert np.all(sc.self_distances() == 0.0)


def _trajectory_scenes(env_id: str, n: int, seed: int):
    env = gym.make(env_id).unwrapped
    env.reset(seed=seed)
    env.action_space.seed(seed)
    for t in range(n):
        _, _, term, trunc, _ = env.step(0.6 * env.action_space.sample())
        if term or trunc:
            env.reset(seed=seed + t + 1)
        yield env.scene


@compiled
@pytest.mark.parametrize(
    "env_id", ["CFSR/RandomReachObstacle-v0", "CFSR/ReachBlocked-v0", "CFSR/ReachClient-v0"]
)
def test_compiled_scene_matches_the_python_path_on_trajectories(env_id):
    """Distances, nearest points, the exact mask and self-distances within 1e-9 m, every step (the client
    is a mesh: its column stays on python-fcl in both paths)."""
    n_exact = 0
    for sc in _trajectory_scenes(env_id, 150, 7):
        comp = sc._compiled
        assert comp is not None
        a, sa = sc.distances(), sc.self_distances()
        sc._compiled = None
        try:
            b, sb = sc.distances(), sc.self_distances()
        finally:
            sc._compiled = comp
        np.testing.assert_array_equal(a.exact, b.exact)
        np.testing.assert_allclose(a.distance, b.distance, rtol=0, atol=TOL)
        np.testing.assert_allclose(a.nearest_points_body, b.nearest_points_body, rtol=0, atol=1e-8)
        np.testing.assert_allclose(a.nearest_points_object, b.nearest_points_object, rtol=0, atol=1e-8)
        np.testing.assert_allclose(sa, sb, rtol=0, atol=TOL)
        n_exact += int(a.exact.sum()) + int(np.sum(sc._pre[3] < sc.margin))
    assert n_exact > 150  # the trajectories come near enough for exact queries (body-object and self)


@compiled
def test_compiled_distances_survive_copy_and_pickle():
    env = gym.make("CFSR/RandomReachObstacle-v0").unwrapped
    env.reset(seed=3)
    sc = env.scene
    want = sc.distances().distance, sc.self_distances()
    for other in (copy.deepcopy(sc), pickle.loads(pickle.dumps(sc))):
        assert other._compiled is not None and other._compiled is not sc._compiled
        np.testing.assert_array_equal(other.distances().distance, want[0])
        np.testing.assert_array_equal(other.self_distances(), want[1])


@compiled
def test_compiled_distances_refuse_bad_shapes():
    comp = gym.make("CFSR/RandomReachObstacle-v0").unwrapped.scene._compiled
    nb = 6
    with pytest.raises(ValueError, match=r"placements must have shape \(n_bodies, 16\)"):
        comp.distances(np.zeros((nb, 12)), np.zeros((nb, 2)))
    with pytest.raises(ValueError, match="lower bounds must have shape"):
        comp.distances(np.zeros((nb, 16)), np.zeros((nb, 3)))
    with pytest.raises(ValueError, match="one entry per self pair"):
        comp.self_distances(np.zeros((nb, 16)), np.zeros(1))
    with pytest.raises(ValueError, match="indices in range"):
        comp.pair_points(nb, 0, np.zeros(16))
