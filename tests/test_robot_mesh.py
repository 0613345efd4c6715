"""Collision geometry as the URDF declares it: ``<mesh>`` links as fcl BVHs, primitives exact, several
elements per link, ``collision_geometry="mesh"`` (meshes everywhere) against the primitive path."""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET

import gymnasium as gym
import numpy as np
import pytest
import trimesh
from gymnasium.utils.env_checker import check_env

import cfsr_gym  # noqa: F401
from cfsr_gym.collision import CollisionScene, SphereObstacle, tessellation_bound
from cfsr_gym.dynamics import RobotModel
from cfsr_gym.urdf import default_urdf_path

SECTIONS = 48  # facets of the fixture's STL link meshes


def mesh_urdf(tmp_path, sections: int = SECTIONS, scale: float = 1.0) -> tuple:
    """The shipped URDF with every link cylinder replaced by an STL mesh file (inscribed prism, written
    at 1/scale size and scaled back by the URDF's ``scale``)."""
    root = ET.parse(default_urdf_path()).getroot()
    radii = {}
    for link in root.iter("link"):
        for geom in link.findall("collision/geometry"):
            cyl = geom.find("cylinder")
            if cyl is None:
                continue
            r, length = float(cyl.get("radius")), float(cyl.get("length"))
            name = link.get("name")
            mesh = trimesh.creation.cylinder(radius=r / scale, height=length / scale, sections=sections)
            mesh.export(tmp_path / f"{name}.stl")
            geom.remove(cyl)
            ET.SubElement(geom, "mesh", filename=f"{name}.stl", scale=f"{scale} {scale} {scale}")
            radii[name] = r
    path = tmp_path / "mesh_robot.urdf"
    path.write_text(ET.tostring(root, encoding="unicode"))
    return path, radii


def random_configs(n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    q = np.zeros((n, 12))
    q[:, :3] = [1.4, 0.0, 0.5]
    q[:, 3:6] = rng.uniform(-0.2, 0.2, (n, 3))
    q[:, 6:] = rng.uniform(-1.6, 1.6, (n, 6))
    return q


def scenes(a: RobotModel, b: RobotModel, obstacles=()):
    return (
        CollisionScene.from_robot(a, obstacles=obstacles, margin=math.inf),
        CollisionScene.from_robot(b, obstacles=obstacles, margin=math.inf),
    )


OBSTACLE = SphereObstacle(center=(0.75, 0.12, 0.78), radius=0.03, name="obstacle0")


def test_urdf_meshes_become_bvhs_and_agree_with_the_primitives(tmp_path):
    path, radii = mesh_urdf(tmp_path, scale=2.0)
    prim, mesh = RobotModel(), RobotModel(urdf_path=path)
    assert {n: s.kind for n, s in mesh.body_shapes.items()} == {
        "base": "box",
        **{n: "mesh" for n in radii},
    }
    # the STL was written at half size; the URDF's scale brings it back
    assert mesh.body_shapes["link1"].size[2] == pytest.approx(
        prim.body_shapes["link1"].size[1], abs=1e-6
    )  # STL is float32
    s_prim, s_mesh = scenes(prim, mesh, [OBSTACLE])
    # The STL prism is inscribed in the true cylinder: distances grow by at most r (1 - cos(pi/n)).
    bound = max(radii.values()) * (1.0 - math.cos(math.pi / SECTIONS)) + 1e-6  # + float32 STL
    worst = 0.0
    for q in random_configs(25):
        s_prim.update(prim.body_placements(q))
        s_mesh.update(mesh.body_placements(q))
        dp, dm = s_prim.distances().distance, s_mesh.distances().distance
        sp, sm = s_prim.self_distances(), s_mesh.self_distances()
        assert np.all(np.abs(dm - dp) <= bound), np.abs(dm - dp).max()
        assert np.all(np.abs(sm - sp) <= 2 * bound)
        assert s_prim.check().pairs == s_mesh.check().pairs or np.min(np.abs(sp)) < 2 * bound
        worst = max(worst, float(np.abs(dm - dp).max()))
    assert worst > 1e-6  # the two paths really differ (the mesh is not the primitive in disguise)


def test_mesh_everywhere_agrees_within_the_tessellation_bound():
    urdf, mesh = RobotModel(), RobotModel(collision_geometry="mesh")
    assert {s.kind for s in mesh.body_shapes.values()} == {"mesh"}
    s_urdf, s_mesh = scenes(urdf, mesh, [OBSTACLE])
    assert s_mesh._obj_prim_specs == [None, None]  # the target and the sphere are meshes too
    r_link = max(s.size[0] for s in urdf.body_shapes.values() if s.kind == "cylinder")
    link_sag = tessellation_bound(r_link)
    body_obj = link_sag + tessellation_bound(OBSTACLE.radius, sphere_subdivisions=3) + 1e-9
    hits = 0
    for q in random_configs(25, seed=1):
        s_urdf.update(urdf.body_placements(q))
        s_mesh.update(mesh.body_placements(q))
        du, dm = s_urdf.distances().distance, s_mesh.distances().distance
        # circumscribed tessellations: never farther than the true surfaces, closer by at most the sags
        assert np.all(dm <= du + 1e-9)
        assert np.all(du - dm <= body_obj), (du - dm).max()
        su, sm = s_urdf.self_distances(), s_mesh.self_distances()
        assert np.all(sm <= su + 1e-9) and np.all(su - sm <= 2 * link_sag + 1e-6)  # fcl distance tolerance
        hits += s_urdf.check().is_collision
    assert hits > 0  # some of the random configurations collide: the check compared real contacts


def test_several_elements_per_link_are_one_body(tmp_path):
    root = ET.parse(default_urdf_path()).getroot()
    link = next(lk for lk in root.iter("link") if lk.get("name") == "link2")
    extra = ET.SubElement(link, "collision")
    ET.SubElement(extra, "origin", xyz="0 0 0.3", rpy="0 0 0")
    ET.SubElement(ET.SubElement(extra, "geometry"), "sphere", radius="0.07")
    path = tmp_path / "two.urdf"
    path.write_text(ET.tostring(root, encoding="unicode"))
    robot = RobotModel(urdf_path=path)
    assert robot.body_names == RobotModel().body_names
    shape = robot.body_shapes["link2"]
    assert shape.kind == "mesh"
    # the union holds the sphere: its centre, in the first element's (the body's) frame, +- its radius
    objs = [o for o in robot.geom_model.geometryObjects if o.name.startswith("link2_")]
    c = (objs[0].placement.inverse() * objs[1].placement).translation
    lo, hi = shape.mesh.bounds
    assert np.all(lo <= c - 0.07 + 1e-9) and np.all(hi >= c + 0.07 - 1e-9)
    # and the body's distance to a sphere obstacle beside that sphere is the sphere-sphere distance
    world_c = robot.body_placements(np.r_[1.4, 0, 0.5, np.zeros(9)])["link2"] @ np.r_[c, 1.0]
    obstacle = SphereObstacle(center=tuple(world_c[:3] + [0.0, 0.0, 0.2]), radius=0.02, name="obstacle0")
    scene = CollisionScene.from_robot(robot, obstacles=[obstacle], margin=math.inf)
    scene.update(robot.body_placements(np.r_[1.4, 0, 0.5, np.zeros(9)]))
    d = scene.distances().distance[robot.body_names.index("link2"), 1]
    assert d == pytest.approx(0.2 - 0.07 - 0.02, abs=tessellation_bound(0.07, sphere_subdivisions=3) + 1e-6)


def _write_urdf_with_mesh(tmp_path, mesh_file: str) -> object:
    root = ET.parse(default_urdf_path()).getroot()
    link = next(lk for lk in root.iter("link") if lk.get("name") == "link3")
    geom = link.find("collision/geometry")
    geom.remove(geom[0])
    ET.SubElement(geom, "mesh", filename=mesh_file)
    path = tmp_path / "bad.urdf"
    path.write_text(ET.tostring(root, encoding="unicode"))
    return path


def test_missing_mesh_names_the_file_and_the_link(tmp_path):
    path = _write_urdf_with_mesh(tmp_path, "nowhere/link3.stl")
    with pytest.raises(FileNotFoundError, match=r"link3\.stl.*link 'link3'"):
        RobotModel(urdf_path=path)


def test_open_mesh_names_the_file_and_the_link(tmp_path):
    box = trimesh.creation.box(extents=(0.08, 0.08, 0.3))
    open_box = trimesh.Trimesh(box.vertices, box.faces[:-2])  # two triangles missing: not watertight
    open_box.export(tmp_path / "open.stl")
    path = _write_urdf_with_mesh(tmp_path, "open.stl")
    with pytest.raises(ValueError, match=r"link 'link3'.*open\.stl.*not a closed volume"):
        RobotModel(urdf_path=path)


def test_malformed_urdf_names_the_file(tmp_path):
    path = tmp_path / "broken.urdf"
    path.write_text("<robot name='x'><link name='base'>")
    with pytest.raises(ValueError, match="broken.urdf"):
        RobotModel(urdf_path=path)


def test_env_on_a_mesh_robot_passes_the_checkers(tmp_path):
    path, _ = mesh_urdf(tmp_path)
    obs_of = {}
    cases = {
        "mesh urdf": {"urdf_path": str(path)},
        "tessellated": {"collision_geometry": "mesh"},
        "primitives": {},
    }
    for name, kwargs in cases.items():
        env = gym.make("CFSR/Reach-v0", **kwargs)
        if name != "primitives":
            check_env(env.unwrapped, skip_render_check=True)
        obs, _ = env.reset(seed=0)
        for a in np.random.default_rng(0).uniform(-1, 1, (3, 12)).astype(np.float32):
            obs, *_ = env.step(a)
        assert np.all(np.isfinite(obs))
        obs_of[name] = (env.unwrapped.layout.decode(obs), env.unwrapped.sim.q.copy())
    # collision geometry changes no physics, and the tessellated scene's clearances stay within the
    # tessellation bound of the exact primitives' (32-gon cylinders, 3-subdivision spheres: < 1 mm here)
    tess, prim = obs_of["tessellated"], obs_of["primitives"]
    np.testing.assert_array_equal(tess[1], prim[1])
    np.testing.assert_allclose(tess[0]["clearance"], prim[0]["clearance"], atol=1e-3)
    assert np.all(tess[0]["clearance"] <= prim[0]["clearance"] + 1e-6)  # circumscribed: never farther
    with pytest.raises(ValueError, match="collision_geometry"):
        gym.make("CFSR/Reach-v0", collision_geometry="meshes")
