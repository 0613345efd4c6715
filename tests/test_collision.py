"""Tests of cfsr_gym.collision: known poses against analytic distances, the grasp exemption, self-collision,
batched = per-configuration distances, pickling, and mesh-file errors."""

from __future__ import annotations

import copy
import math
import pickle

import fcl
import numpy as np
import pytest
import trimesh

from cfsr_gym.collision import (
    BoxObstacle,
    CollisionScene,
    MeshObstacle,
    SphereObstacle,
    adjacent_body_pairs,
    default_target,
    load_mesh,
    sphere_mesh,
)
from cfsr_gym.collision.shapes import BodyShape
from cfsr_gym.dynamics import RobotModel
from cfsr_gym.params import ScenarioParams

Q0 = np.array([1.4, 0, 0.5, 0, 0, 0, 0, 0, 0, 0, 0, 0], dtype=float)
#: Base position that puts the EE tip (0.658, 0, 0.75 at q0) exactly on the grasp point (0.5, 0, 0.5).
GRASP_BASE = np.array([1.4 - 0.158, 0.0, 0.5 - 0.25])


def placement(t=(0.0, 0.0, 0.0), rot=None) -> np.ndarray:
    T = np.eye(4)
    if rot is not None:
        T[:3, :3] = rot
    T[:3, 3] = t
    return T


def rot_z(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def single(shape: BodyShape, obstacle, margin: float = 10.0) -> CollisionScene:
    return CollisionScene({shape.name: shape}, obstacles=[obstacle], margin=margin)


@pytest.fixture(scope="module")
def robot() -> RobotModel:
    return RobotModel()


@pytest.fixture(scope="module")
def scene(robot) -> CollisionScene:
    return CollisionScene.from_robot(robot)


def at(scene: CollisionScene, robot: RobotModel, q) -> CollisionScene:
    scene.update(robot.body_placements(np.asarray(q, dtype=float)))
    return scene


# ------------------------------------------------------------------------------ known poses
BOX = BodyShape("b", "box", (0.5, 0.5, 0.5))


@pytest.mark.parametrize("gap", [0.1, 0.0, -0.05])
def test_box_box_separated_touching_overlapping(gap):
    s = single(BOX, BoxObstacle(center=(1.0, 0.2, 0.0), extents=(0.5, 0.5, 0.5), name="o"))
    # Obstacle face at x = 0.75; body's +x face at x0 + 0.25.
    s.update({"b": placement((0.5 - gap, 0.0, 0.0))})
    rep = s.check()
    d = s.distances()
    assert rep.is_collision == (gap <= 0)
    assert rep.pairs == ([("b", "o")] if gap <= 0 else [])
    assert d.distance[0, 0] == pytest.approx(max(gap, 0.0), abs=1e-6)
    if gap > 0:
        pa, pb = d.nearest_points_body[0, 0], d.nearest_points_object[0, 0]
        assert pa[0] == pytest.approx(0.75 - gap, abs=1e-9)  # on the body's +x face
        assert pb[0] == pytest.approx(0.75, abs=1e-9)  # on the obstacle's -x face
        assert -0.05 - 1e-9 <= pa[1] <= 0.25 + 1e-9  # in the overlap of the two faces
        assert np.linalg.norm(pa - pb) == pytest.approx(gap, abs=1e-9)


def test_rotated_box_corner_distance():
    """A 30 deg rotated slab: nearest body point is one specific corner, R applied (not R^T)."""
    shape = BodyShape("b", "box", (0.2, 0.6, 0.4))
    s = single(shape, BoxObstacle(center=(2.0, 0.0, 0.0), extents=(1.0, 4.0, 4.0), name="o"))
    R = rot_z(math.radians(30))
    s.update({"b": placement((0.0, 0.0, 0.0), R)})
    corners = np.array([[x, y, z] for x in (-0.1, 0.1) for y in (-0.3, 0.3) for z in (-0.2, 0.2)]) @ R.T
    x_max = corners[:, 0].max()  # 0.1 cos30 + 0.3 sin30
    d = s.distances()
    assert d.distance[0, 0] == pytest.approx(1.5 - x_max, abs=1e-6)
    p = d.nearest_points_body[0, 0]
    assert p[0] == pytest.approx(x_max, abs=1e-9)
    # The x-extreme corners are (0.1, -0.3, ±0.2) rotated: y = 0.1 sin30 - 0.3 cos30 (R^T would flip it).
    assert p[1] == pytest.approx(0.1 * 0.5 - 0.3 * math.cos(math.radians(30)), abs=1e-9)


def test_sphere_box_distance():
    r, c = 0.1, np.array([1.0, 0.05, -0.02])
    s = single(BOX, SphereObstacle(center=c, radius=r, name="ball"))
    s.update({"b": placement((0.0, 0.0, 0.0))})
    d = s.distances()
    assert d.distance[0, 0] == pytest.approx(c[0] - r - 0.25, abs=1e-6)
    np.testing.assert_allclose(d.nearest_points_body[0, 0], [0.25, c[1], c[2]], atol=1e-6)  # on the face
    np.testing.assert_allclose(d.nearest_points_object[0, 0], c - [r, 0, 0], atol=1e-6)  # on the sphere
    # Diagonal: nearest to the box's (+x, +y) edge, distance |c - edge| - r.
    s = single(BOX, SphereObstacle(center=(0.6, 0.5, 0.1), radius=r, name="ball"))
    s.update({"b": placement()})
    assert s.distances().distance[0, 0] == pytest.approx(math.hypot(0.35, 0.25) - r, abs=1e-6)
    # Touching/overlapping the sphere is a collision with distance 0.
    s.update({"b": placement((0.6 - 0.25 - r + 1e-4, 0.25, 0.0))})
    assert s.check().pairs == [("b", "ball")]
    assert s.distances().distance[0, 0] == 0.0


def test_cylinder_sphere_and_cylinder_box():
    cyl = BodyShape("c", "cylinder", (0.04, 0.2))
    r, zc = 0.1, 0.5
    s = single(cyl, SphereObstacle(center=(0.0, 0.0, zc), radius=r, name="ball"))
    s.update({"c": placement((0.0, 0.0, 0.0))})
    d = s.distances()
    assert d.distance[0, 0] == pytest.approx(zc - r - 0.1, abs=1e-6)  # flat cap to the sphere
    assert d.nearest_points_body[0, 0][2] == pytest.approx(0.1, abs=1e-6)  # on the cap
    # Tilted 90 deg about y: the round side faces the sphere, distance zc - r - 0.04.
    s.update({"c": placement((0.0, 0.0, 0.0), np.array([[0.0, 0, 1], [0, 1, 0], [-1, 0, 0]]))})
    assert s.distances().distance[0, 0] == pytest.approx(zc - r - 0.04, abs=1e-6)
    # Side of the cylinder vs a box face at x = 0.3: exactly round, whatever the roll about the axis.
    s = single(cyl, BoxObstacle(center=(0.8, 0.0, 0.0), extents=(1.0, 1.0, 1.0), name="o"))
    for roll in (0.0, -math.pi / 32, 0.3):
        s.update({"c": placement((0.0, 0.0, 0.0), rot_z(roll))})
        assert s.distances().distance[0, 0] == pytest.approx(0.3 - 0.04, abs=1e-6)


def test_mesh_path_agrees_with_primitives_within_the_sag():
    """Cross-check: the BVH path (MeshObstacle) vs the exact primitive path on random poses."""
    cyl = BodyShape("c", "cylinder", (0.04, 0.2))
    r, c = 0.1, np.array([0.2, 0.1, 0.0])
    sm = sphere_mesh(r).apply_translation(c)
    sag = np.linalg.norm(sm.vertices - c, axis=1).max() - r + 0.04 * (1 / math.cos(math.pi / 32) - 1)
    prim = single(cyl, SphereObstacle(center=c, radius=r, name="o"))
    mesh = single(cyl, MeshObstacle(sm, name="o"))
    rng = np.random.default_rng(3)
    for _ in range(20):
        R = trimesh.transformations.random_rotation_matrix(rng.random(3))[:3, :3]
        T = placement(rng.uniform(-0.4, 0.4, 3), R)
        prim.update({"c": T})
        mesh.update({"c": T})
        dp, dm = prim.distances().distance[0, 0], mesh.distances().distance[0, 0]
        assert dm <= dp + 1e-9  # circumscribed meshes are conservative
        assert dp - dm <= sag + 1e-9
        if dm > 1e-3:
            assert not mesh.check().is_collision
        if dp == 0.0:
            assert mesh.check().is_collision and prim.check().is_collision
    assert 0 < sag < 1e-3


def test_nested_body_is_collision_with_zero_distance():
    """fcl's surface BVHs miss a body wholly inside another; the scene must not."""
    ball = sphere_mesh(0.05).apply_translation((0.05, 0.0, 0.0))
    s = single(BOX, MeshObstacle(ball, name="ball"))
    s.update({"b": placement((0.0, 0.0, 0.0))})
    res = fcl.CollisionResult()
    assert fcl.collide(s._mesh(0), s._obj_objs[0], fcl.CollisionRequest(), res) == 0  # the pitfall
    assert s.check().pairs == [("b", "ball")]
    assert s.distances().distance[0, 0] == 0.0
    # And the other way round: a small box inside a big box obstacle.
    small = BodyShape("b", "box", (0.1, 0.1, 0.1))
    s = single(small, MeshObstacle(trimesh.creation.box(extents=(1, 1, 1)), name="o"))
    s.update({"b": placement((0.1, 0.2, 0.0))})
    assert s.check().pairs == [("b", "o")]
    assert s.distances().distance[0, 0] == 0.0
    # Primitive obstacles are volumetric anyway.
    s = single(small, BoxObstacle(center=(0, 0, 0), extents=(1, 1, 1), name="o"))
    s.update({"b": placement((0.1, 0.2, 0.0))})
    assert s.check().pairs == [("b", "o")]
    assert s.distances().distance[0, 0] == 0.0


# ------------------------------------------------------------------------------ the robot scene
def test_adjacency_from_the_kinematic_tree(robot):
    assert adjacent_body_pairs(robot) == {
        ("base", "link1"),
        ("link1", "link2"),
        ("link2", "link3"),
        ("link3", "link4"),
        ("link4", "link5"),  # through the massless wrist
    }


def test_q0_is_collision_free_and_adjacent_links_are_excluded(robot, scene):
    at(scene, robot, Q0)
    rep = scene.check()
    assert not rep.is_collision and rep.pairs == [] and not rep.grasp_contact
    # The exclusion matters: link2 and link3 overlap at the elbow at q0.
    i, j = scene.body_names.index("link2"), scene.body_names.index("link3")
    assert fcl.collide(
        scene._body_objs[i], scene._body_objs[j], fcl.CollisionRequest(), fcl.CollisionResult()
    )
    adjacent = {frozenset(p) for p in adjacent_body_pairs(robot)}
    rng = np.random.default_rng(0)
    n_self = 0
    for _ in range(60):
        q = Q0.copy()
        q[6:] = rng.uniform(-math.radians(170), math.radians(170), 6)
        for p in at(scene, robot, q).check().pairs:
            assert frozenset(p) not in adjacent
            n_self += p[1].startswith("link") and p[0] in scene.body_names
    assert n_self > 0  # random configurations do fold the arm into itself sometimes


def test_q0_distances(robot, scene):
    d = at(scene, robot, Q0).distances()
    assert d.object_names == ("target",)
    col = d.object_names.index("target")
    ee = d.body_names.index("link5")
    # EE tip at x = 0.658, target's +x face at x = 0.5 (the tip cap is flat, hence exact).
    assert d.exact[ee, col]
    assert d.distance[ee, col] == pytest.approx(0.158, abs=1e-6)
    pb = d.nearest_points_object[ee, col]
    assert np.max(np.abs(pb - np.array([0.2, 0.0, 0.5]))) == pytest.approx(0.3, abs=1e-9)  # on the cube
    assert pb[0] == pytest.approx(0.5, abs=1e-9)
    # The base (its -x face at x = 1.15) is 0.65 m away: beyond the 0.2 m margin, a lower bound.
    base = d.body_names.index("base")
    assert not d.exact[base, col]
    assert np.isnan(d.nearest_points_body[base, col]).all()
    assert 0.2 <= d.distance[base, col] <= 0.65 + 1e-9
    assert d.distance.min(axis=1)[ee] == d.distance[ee, col]
    assert d.clearance_to_target[ee] == d.distance[ee, col]
    assert np.isinf(d.clearance_to_obstacles).all()
    assert d.overall_clearance() == pytest.approx(0.158, abs=1e-6)
    assert d.overall_clearance(exclude_ee_target=True) > 0.158 + 0.05


def test_lower_bounds_never_exceed_exact_distances(robot):
    ball = SphereObstacle(center=(0.9, 0.25, 0.8), radius=0.08, name="ball")
    near = CollisionScene.from_robot(robot, obstacles=[ball])
    full = CollisionScene.from_robot(robot, obstacles=[ball], margin=np.inf)
    rng = np.random.default_rng(1)
    n_bound = 0
    for _ in range(20):
        q = Q0.copy()
        q[6:] = rng.uniform(-1.5, 1.5, 6)
        a, b = at(near, robot, q).distances(), at(full, robot, q).distances()
        assert b.exact.all()
        assert np.all(a.distance <= b.distance + 1e-9)
        np.testing.assert_allclose(a.distance[a.exact], b.distance[a.exact], atol=1e-12)
        assert np.all(b.distance[~a.exact] >= near.margin)  # skipped pairs really are beyond the margin
        n_bound += (~a.exact).sum()
    assert n_bound > 0


def test_grasp_contact_is_the_goal_not_a_collision(robot, scene):
    q = Q0.copy()
    q[:3] = GRASP_BASE
    assert np.allclose(robot.ee_position(q), ScenarioParams().grasp_point, atol=1e-12)
    for push in (0.0, 0.002):  # touching, and pressed 2 mm into the face
        q[0] = GRASP_BASE[0] - push
        rep = at(scene, robot, q).check()
        assert rep.grasp_contact and not rep.is_collision and rep.pairs == []
    # The same touch 0.2 m from the grasp point (still on the face) is a collision.
    q[:3] = GRASP_BASE + [-0.001, 0.2, 0.0]
    rep = at(scene, robot, q).check()
    assert rep.is_collision and not rep.grasp_contact and rep.pairs == [("link5", "target")]
    # A smaller grasp radius than the 0.04 m EE face turns the centred touch into a collision.
    tight = CollisionScene.from_robot(robot, grasp_radius=0.02)
    q[:3] = GRASP_BASE + [-0.001, 0.0, 0.0]
    assert at(tight, robot, q).check().pairs == [("link5", "target")]


def test_grasp_ignores_fcl_contact_positions_off_the_ee(robot):
    """A tilted grasp (16 deg, rim 5 mm into the face, every true contact within 4 cm of r_ef) at which
    fcl's triangle-triangle contacts also report the cube's corner (0.5, 0.3, 0.2), 25 cm away: that
    position is not on the EE and must not turn the grasp into a collision (RandomReachObstacle seed 3003,
    the planner with seed 3003, after 274 steps)."""
    goal = (0.5, 0.09781436622706041, 0.3502786074444302)
    q = np.array(
        [1.196827398010824, 0.2766997916156909, 0.13193080464653584, 0.09630012968963637,
         0.025602920099036326, 0.1309841396873472, -0.3839415819579212, 0.106449991776633,
         -0.09888022919580579, 0.001313230550550573, -0.3496282500151402, 0.012088949891344222]
    )  # fmt: skip
    s = at(CollisionScene.from_robot(robot, grasp_point=goal), robot, q)
    i, k = s.body_names.index("link5"), 0
    req = fcl.CollisionRequest(num_max_contacts=1000, enable_contact=True)
    res = fcl.CollisionResult()
    assert fcl.collide(s._mesh(i), s._obj_objs[k], req, res) > 0
    pos = np.array([c.pos for c in res.contacts])
    far = np.linalg.norm(pos - np.array(goal), axis=1) > s.grasp_radius
    assert np.allclose(pos[far], [0.5, 0.3, 0.2])  # the spurious position, and only it
    rep = s.check()
    assert rep.grasp_contact and not rep.is_collision
    # Moved 0.2 m along the face the same touch stays a collision.
    q2 = q.copy()
    q2[1] += 0.2
    assert at(s, robot, q2).check().pairs == [("link5", "target")]


def test_link_pushed_into_target_is_named(robot, scene):
    q = Q0.copy()
    # 0.15 m further: link5 (0.072 m) is wholly inside the target and link4 crosses its face.
    q[:3] = GRASP_BASE + [-0.15, 0.0, 0.0]
    rep = at(scene, robot, q).check()
    assert rep.is_collision and not rep.grasp_contact
    assert sorted(rep.pairs) == [("link4", "target"), ("link5", "target")]
    # Shoulder at -90 deg: link2 horizontal (x in [0.44, 0.69] at z = 0.5) crosses the +x face x = 0.5,
    # links 3-5 hang inside the target, link1 (x >= 0.69) and the base stay 0.19 m / 0.35 m clear.
    q = Q0.copy()
    q[0], q[7] = 1.1, -math.pi / 2
    s = at(scene, robot, q)
    assert sorted(s.check().pairs) == [
        ("link2", "target"),
        ("link3", "target"),
        ("link4", "target"),
        ("link5", "target"),
    ]
    d = s.distances()
    assert d.distance[d.body_names.index("link1"), 0] == pytest.approx(0.19, abs=1e-6)
    assert np.all(d.distance[2:, 0] == 0.0)


def test_self_collision_arm_folded_into_base(robot, scene):
    q = Q0.copy()
    q[7] = 1.5  # shoulder pitch: link2 swings from +z towards +x, into the base
    rep = at(scene, robot, q).check()
    assert rep.is_collision and ("base", "link2") in rep.pairs
    assert all(p[0] == "base" for p in rep.pairs)  # only base-vs-arm contacts, no object involved


def test_obstacle_is_always_a_collision_even_for_the_ee(robot):
    q = Q0.copy()
    ee = robot.ee_position(q)
    ball = SphereObstacle(center=ee + [0.03, 0.0, 0.05], radius=0.03, name="ball")  # on link5's top
    s = at(CollisionScene.from_robot(robot, obstacles=[ball]), robot, q)
    assert s.check().pairs == [("link5", "ball")]


# ------------------------------------------------------------------------------ batch, CoM, pickle
def test_batched_distances_equal_per_configuration(robot):
    obstacles = [
        SphereObstacle(center=(0.9, 0.25, 0.8), radius=0.08, name="ball"),
        BoxObstacle(center=(0.8, -0.3, 0.6), extents=(0.1, 0.1, 0.2), rotation=rot_z(0.3), name="crate"),
    ]
    s = CollisionScene.from_robot(robot, obstacles=obstacles)
    rng = np.random.default_rng(2)
    qs = np.tile(Q0, (25, 1))
    qs[:, 6:] = rng.uniform(-1.2, 1.2, (25, 6))
    per = [robot.body_placements(q) for q in qs]
    batch = {n: np.stack([p[n] for p in per]) for n in s.body_names}
    at(s, robot, Q0)
    before = s.distances().distance
    dist, exact = s.obstacle_distances_batch(batch, return_exact=True)
    with_target = s.obstacle_distances_batch(batch, include_target=True)
    assert dist.shape == (25, 6, 2) and with_target.shape == (25, 6, 3)
    assert exact.any() and (~exact).any()
    for n, p in enumerate(per):
        s.update(p)
        d = s.distances().distance
        np.testing.assert_allclose(dist[n], d[:, 1:], atol=1e-12)
        np.testing.assert_allclose(with_target[n], d, atol=1e-12)
    s.update(robot.body_placements(Q0))
    np.testing.assert_allclose(s.distances().distance, before)
    # The batch leaves the scene where it was.
    s.obstacle_distances_batch(batch)
    np.testing.assert_allclose(s.distances().distance, before)


def test_com_center_distances():
    s = CollisionScene(
        {"b": BOX},
        target=default_target(),
        obstacles=[SphereObstacle(center=(1.0, 2.0, 2.0), radius=0.1, name="ball")],
    )
    pts = np.zeros((2, 1, 3))
    pts[1, 0] = [1.0, 0.0, 2.0]
    out = s.com_center_distances(pts)
    assert out.shape == (2, 1, 1)
    np.testing.assert_allclose(out[:, 0, 0], [3.0, 2.0])
    both = s.com_center_distances(pts, include_target=True)
    np.testing.assert_allclose(both[0, 0], [math.hypot(0.2, 0.5), 3.0])


def test_pickle_and_deepcopy_round_trip(robot):
    ball = SphereObstacle(center=(0.9, 0.25, 0.8), radius=0.08, name="ball")
    s = CollisionScene.from_robot(robot, obstacles=[ball])
    q = Q0.copy()
    q[:3] = GRASP_BASE + [-0.001, 0.0, 0.0]
    at(s, robot, q)
    ref_check, ref_dist = s.check(), s.distances()
    for c in (pickle.loads(pickle.dumps(s)), copy.deepcopy(s)):
        assert c.check() == ref_check and ref_check.grasp_contact
        np.testing.assert_array_equal(c.distances().distance, ref_dist.distance)
        np.testing.assert_array_equal(c.distances().nearest_points_body, ref_dist.nearest_points_body)
        c.update(robot.body_placements(Q0))
        assert not c.check().grasp_contact
        assert s.check().grasp_contact  # the original did not move
        np.testing.assert_array_equal(s.distances().distance, ref_dist.distance)


def test_deepcopy_shares_the_bvhs_and_moves_on_its_own(robot):
    """A deep copy stands on its source's BVHs (not rebuilt) with fcl objects of its own: moved elsewhere,
    with meshes for every query, it answers as a freshly built scene there, the source stays where it was,
    and the copy keeps answering once its source is gone."""
    import gc

    crate = BoxObstacle(center=(0.8, -0.3, 0.6), extents=(0.1, 0.1, 0.2), rotation=rot_z(0.3), name="crate")
    s = CollisionScene.from_robot(robot, obstacles=[crate], primitive_objects=False)
    at(s, robot, Q0)
    before = s.distances()
    c = copy.deepcopy(s)
    assert all(a is b for a, b in zip(c._body_bvh + c._obj_bvh, s._body_bvh + s._obj_bvh, strict=True))
    assert not any(a is b for a, b in zip(c._body_objs, s._body_objs, strict=True))
    q1 = Q0.copy()
    q1[6:] = [0.4, -0.6, 0.9, 0.2, -0.3, 0.5]
    fresh = CollisionScene.from_robot(robot, obstacles=[crate], primitive_objects=False)
    at(fresh, robot, q1)
    at(c, robot, q1)
    np.testing.assert_array_equal(s.distances().distance, before.distance)  # the source did not move
    del s
    gc.collect()
    got, ref = c.distances(), fresh.distances()
    np.testing.assert_array_equal(got.distance, ref.distance)
    np.testing.assert_array_equal(got.nearest_points_body, ref.nearest_points_body)
    assert c.check() == fresh.check()
    assert not np.array_equal(got.distance, before.distance)  # q1 is another configuration


# ------------------------------------------------------------------------------ meshes and validation
def test_mesh_obstacle_from_file_matches_box(tmp_path):
    path = tmp_path / "crate.stl"
    trimesh.creation.box(extents=(0.4, 0.4, 0.4)).export(path)
    T = placement((1.0, 0.0, 0.0), rot_z(math.pi / 4))
    s = single(BOX, MeshObstacle(path, transform=T, name="crate"))
    s.update({"b": placement()})
    # Rotated 45 deg: its corner points at the body, at x = 1 - 0.2 sqrt(2).
    assert s.distances().distance[0, 0] == pytest.approx(1.0 - 0.2 * math.sqrt(2) - 0.25, abs=1e-6)
    assert load_mesh(path).volume == pytest.approx(0.064)


def test_missing_unreadable_and_open_meshes_raise_naming_the_file(tmp_path):
    missing = tmp_path / "nope.stl"
    with pytest.raises(FileNotFoundError, match="nope.stl"):
        load_mesh(missing)
    with pytest.raises(FileNotFoundError, match="nope.stl"):
        MeshObstacle(missing, name="x")
    garbage = tmp_path / "garbage.obj"
    garbage.write_bytes(b"\x00\x01 definitely not a mesh")
    with pytest.raises(ValueError, match="garbage.obj"):
        load_mesh(garbage)
    open_box = trimesh.creation.box(extents=(1, 1, 1))
    open_box.update_faces(np.arange(len(open_box.faces)) != 0)  # drop one triangle: a hole
    path = tmp_path / "open_box.stl"
    open_box.export(path)
    with pytest.raises(ValueError, match=r"open_box\.stl.*not a closed volume.*fill_holes"):
        load_mesh(path)
    with pytest.raises(ValueError, match="not a closed volume"):
        MeshObstacle(open_box, name="open")


@pytest.mark.parametrize(
    "make, match",
    [
        (lambda: SphereObstacle(center=(0, 0, np.nan), radius=0.1), "NaN"),
        (lambda: SphereObstacle(center=(0, 0, 0), radius=-0.1), "radius"),
        (lambda: SphereObstacle(center=(0, 0), radius=0.1), "3 entries"),
        (lambda: BoxObstacle(center=(0, 0, 0), extents=(1, 0, 1)), "extents"),
        (lambda: BoxObstacle(center=(0, 0, 0), extents=(1, 1, 1), rotation=2 * np.eye(3)), "rotation"),
        (
            lambda: CollisionScene({"b": BOX}, obstacles=[BoxObstacle((0, 0, 0), (1, 1, 1), name="b")]),
            "unique",
        ),
        (lambda: CollisionScene({"b": BOX}, excluded_pairs=[("b", "zz")]), "unknown"),
    ],
)
def test_invalid_specs_raise(make, match):
    with pytest.raises(ValueError, match=match):
        make()


def test_update_names_missing_body(scene):
    with pytest.raises(KeyError, match="link5"):
        scene.update({"base": np.eye(4)})


def test_default_target_is_the_paper_cube():
    t = default_target()
    assert t.name == "target" and t.center == (0.2, 0.0, 0.5) and t.extents == (0.6, 0.6, 0.6)


def test_bounding_sphere_contains_asymmetric_meshes():
    """A cone's volume centroid sits at a quarter of its height: a radius measured about the bounding-box
    centre, paired with the centroid (the observation's old slot), leaves the apex outside. The obstacle's
    own bounding sphere contains every vertex, and is the smallest that does (the cone's apex and rim)."""
    import trimesh

    from cfsr_gym.collision import BoxObstacle, MeshObstacle, SphereObstacle

    cone = trimesh.creation.cone(radius=0.1, height=0.5, sections=64)
    ob = MeshObstacle(mesh=cone, transform=np.diag([1.0, 1.0, 1.0, 1.0]), name="cone")
    verts = ob.world_mesh().vertices
    c, r = ob.bounding_sphere()
    assert np.linalg.norm(verts - c, axis=1).max() <= r + 1e-9
    # smallest: the apex (0, 0, 0.5) and the rim circle at z = 0 lie on it
    assert r == pytest.approx(0.26, abs=1e-6) and c[2] == pytest.approx(0.24, abs=1e-6)
    old_c = ob.center_point
    old_r = np.linalg.norm(verts - 0.5 * (verts.min(0) + verts.max(0)), axis=1).max()
    assert np.linalg.norm(verts - old_c, axis=1).max() > old_r + 0.05  # the old pairing missed the apex
    box = BoxObstacle(center=(1.0, 2.0, 3.0), extents=(0.2, 0.4, 0.4))
    assert box.bounding_sphere()[1] == pytest.approx(0.3)
    assert SphereObstacle((0.0, 0.0, 1.0), 0.05).bounding_sphere()[1] == 0.05


@pytest.mark.parametrize("with_mesh", [True, False])
def test_clearance_between_states_equals_the_batch_minimum(with_mesh):
    """The motion-bounded controller-rate check returns the same minimum as exact batch distances at every
    state (a second algorithm), for a sphere, a rotated box and a mesh cone, on a path that comes close;
    without the cone (coal's pairs only, the fcl objects moved lazily) the scene answers its own queries
    afterwards as before the check."""
    import gymnasium as gym

    import cfsr_gym  # noqa: F401
    from cfsr_gym.collision import BoxObstacle, MeshObstacle, SphereObstacle
    from cfsr_gym.kinematics import BatchKinematics

    cone = trimesh.creation.cone(radius=0.05, height=0.15, sections=32)
    tf = np.eye(4)
    tf[:3, 3] = (0.75, -0.2, 0.55)
    obstacles = [
        {"type": "sphere", "center": [0.72, 0.12, 0.62], "radius": 0.03},
        BoxObstacle(center=(0.8, 0.0, 0.85), extents=(0.05, 0.08, 0.04), rotation=np.eye(3), name="box"),
        MeshObstacle(mesh=cone, transform=tf, name="cone"),
    ]
    env = gym.make("CFSR/Reach-v0", obstacles=obstacles if with_mesh else obstacles[:2]).unwrapped
    assert isinstance(env.obstacles[0], SphereObstacle)
    kin = BatchKinematics(env.plant)
    rng = np.random.default_rng(3)
    q_end = env.sim.q.copy()
    q_end[6:] += rng.uniform(-0.3, 0.3, 6)
    for trial in range(6):
        qs = q_end + np.linspace(1.0, 0.0, 10)[:-1, None] * rng.uniform(-0.05, 0.05, (1, 12)) * (trial + 1)
        env.plant.forward(q_end)
        env.scene.update(env.plant.body_placements())
        end = env.scene.distances().clearance_to_obstacles
        fk = kin.forward(qs).body_placements
        T = np.stack([fk[n] for n in env.scene.body_names], axis=1)
        before = (env.scene.check().pairs, env.scene.distances().distance.copy())
        got = env.scene.obstacle_clearance_between(T, end)
        after = (env.scene.check().pairs, env.scene.distances().distance)
        assert before[0] == after[0] and np.array_equal(before[1], after[1])
        want = min(float(env.scene.obstacle_distances_batch(fk).min()), float(end.min()))
        if want < env.scene.margin:  # exact there (the batch is exact within the scene margin)
            assert got == pytest.approx(want, abs=1e-9), trial
        assert got >= want - 1e-9
