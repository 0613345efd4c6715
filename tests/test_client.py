"""The shipped non-convex client spacecraft and the task that uses it (CFSR/ReachClient-v0)."""

from __future__ import annotations

import fcl
import gymnasium as gym
import numpy as np
import pytest
import trimesh

import cfsr_gym  # noqa: F401
from cfsr_gym.client import OVERHANG, WING_HEIGHT, client_mesh, client_path
from cfsr_gym.params import ScenarioParams

SC = ScenarioParams()


def test_shipped_mesh_is_the_generator_output():
    shipped = trimesh.load(client_path(), force="mesh")
    fresh = client_mesh()
    assert len(shipped.faces) == len(fresh.faces) <= 3000
    # STL stores float32 vertices
    np.testing.assert_allclose(np.sort(shipped.vertices, axis=0), np.sort(fresh.vertices, axis=0), atol=1e-6)


def test_client_geometry_is_non_convex_and_centred_on_the_bus():
    m = client_mesh()
    np.testing.assert_allclose(0.5 * (m.bounds[0] + m.bounds[1]), 0.0, atol=1e-12)
    np.testing.assert_allclose(m.bounds[1], [SC.target_size / 2 + OVERHANG, 0.3, 0.3])
    hull = m.convex_hull
    # the wing sticks out on both sides: its convex hull holds ~40 % more than the solid parts
    assert hull.volume > 1.3 * m.volume > 1.3 * SC.target_size**3


def test_a_straight_approach_clips_the_array_wing():
    """The straight line from the paper's start r_e(0) = [0.658, 0, 0.75] to r_ef crosses the wing."""
    start, goal = np.array([0.658, 0.0, 0.75]), np.asarray(SC.grasp_point, float)
    m = client_mesh()
    m.apply_translation(SC.target_center)
    bvh = fcl.BVHModel()
    bvh.beginModel(len(m.vertices), len(m.faces))
    bvh.addSubModel(m.vertices, m.faces)
    bvh.endModel()
    target = fcl.CollisionObject(bvh, fcl.Transform())

    def segment_hits(a, b) -> bool:  # a 1 mm capsule from a to b
        axis = b - a
        length = float(np.linalg.norm(axis))
        z = axis / length
        x = np.cross(z, [0.0, 1.0, 0.0])
        rot = np.column_stack([x / np.linalg.norm(x), np.cross(z, x / np.linalg.norm(x)), z])
        seg = fcl.CollisionObject(fcl.Capsule(1e-3, length), fcl.Transform(rot, 0.5 * (a + b)))
        return fcl.collide(seg, target, fcl.CollisionRequest(), fcl.CollisionResult()) > 0

    # the line stops 2 cm short of the face: what it hits there is the wing (16 cm above r_ef)
    s_wing = WING_HEIGHT / (start[2] - goal[2])
    end = start + (1 - 0.02 / np.linalg.norm(goal - start)) * (goal - start)
    assert segment_hits(start, end)
    assert not segment_hits(start, start + (1 - s_wing - 0.05) * (goal - start))  # above the wing: free


def test_reach_client_env_starts_free_and_a_straight_approach_collides_with_the_wing():
    env = gym.make("CFSR/ReachClient-v0")
    obs, info = env.reset(seed=0)
    u = env.unwrapped
    assert not u.collision.is_collision and obs.shape == env.observation_space.shape
    layout = u.layout
    for _ in range(100):
        a = np.zeros(12, np.float32)
        a[:3] = np.clip(layout.decode(obs)["goal_vec"] / 0.05, -1, 1)  # base straight at the goal
        obs, _, terminated, _, info = env.step(a)
        if terminated:
            break
    assert info["is_collision"] and not info["is_success"]
    assert {b for pair in u.collision.pairs for b in pair} >= {"target"}
    assert info["d"] > 0.15  # clipped the wing, far from the grasp face
    env.close()


@pytest.mark.parametrize("kw", [{"target_mesh": "cfsr_gym:client"}])
def test_target_mesh_keyword_names_the_shipped_client(kw):
    env = gym.make("CFSR/Reach-v0", **kw)
    env.reset(seed=0)
    scene = env.unwrapped.scene
    target = scene.object_meshes[scene.object_names.index("target")]
    shipped = trimesh.load(client_path(), force="mesh")
    assert len(target.faces) == len(shipped.faces)
    # the shipped mesh, moved so that its bounding-box centre is the target centre
    np.testing.assert_allclose(target.extents, shipped.extents, atol=1e-9)
    np.testing.assert_allclose(0.5 * (target.bounds[0] + target.bounds[1]), SC.target_center, atol=1e-9)
    env.close()
