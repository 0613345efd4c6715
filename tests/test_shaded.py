"""Shaded rgb_array frames (cfsr_gym/envs/shaded.py): the picture, not its shape.

Where MuJoCo cannot make a GL context the env falls back to the matplotlib wireframe with one warning; the
tests of the picture then skip, unless ``CFSR_REQUIRE_GL=1`` (set by ``.ci/run`` once it has installed the
GL libraries), where a fallback is a failure.
"""

from __future__ import annotations

import os
import warnings

import gymnasium as gym
import numpy as np
import pytest

import cfsr_gym  # noqa: F401
from cfsr_gym.envs import shaded
from cfsr_gym.envs.render import SceneRenderer

SIZE = (320, 240)


def _shaded_env(env_id: str = "CFSR/ReachObstacle-v0"):
    env = gym.make(env_id, render_mode="rgb_array", render_size=SIZE)
    env.reset(seed=0)
    frame = env.render()
    renderer = env.unwrapped._renderer
    if not isinstance(renderer, shaded.ShadedRenderer):
        if os.environ.get("CFSR_REQUIRE_GL"):
            pytest.fail(f"CFSR_REQUIRE_GL is set but rendering fell back: {shaded._STATE['error']}")
        pytest.skip(f"no GL context here ({shaded._STATE['error']}): the wireframe fallback is drawn")
    return env, frame, renderer


def _saturation(frame: np.ndarray) -> np.ndarray:
    f = frame.astype(float) / 255.0
    mx, mn = f.max(axis=-1), f.min(axis=-1)
    return np.where(mx > 0, (mx - mn) / np.maximum(mx, 1e-9), 0.0)


def _interior(mask: np.ndarray, r: int = 2) -> np.ndarray:
    """Pixels of ``mask`` whose whole (2r+1)² neighbourhood is in the mask (a filled area, not a line)."""
    out = mask.copy()
    for dy in range(-r, r + 1):
        for dx in range(-r, r + 1):
            out &= np.roll(np.roll(mask, dy, axis=0), dx, axis=1)
    out[:r], out[-r:], out[:, :r], out[:, -r:] = False, False, False, False
    return out


def _project(renderer, point: np.ndarray) -> np.ndarray:
    """Pixel (column, row) of a world point through the GL camera MuJoCo used for the last frame."""
    cam = renderer.renderer.scene.camera[0]
    pos, fwd, up = np.array(cam.pos), np.array(cam.forward), np.array(cam.up)
    right = np.cross(fwd, up)
    rel = np.asarray(point, float) - pos
    x, y, z = rel @ right, rel @ up, rel @ fwd
    half_h = 0.5 * (cam.frustum_top - cam.frustum_bottom)
    centre_h = 0.5 * (cam.frustum_top + cam.frustum_bottom)
    w, h = SIZE
    # the frustum's vertical half-extent at the near plane fills half the image height
    v = (y / z * cam.frustum_near - centre_h) / half_h
    u = (x / z * cam.frustum_near) / half_h * (h / w)
    return np.array([0.5 * w * (1 + u), 0.5 * h * (1 - v)])


def test_frame_is_filled_lit_surfaces():
    """At least 3 % of the frame is the interior of coloured (non-grey) surfaces, with >= 20 shading levels
    there: lit solids, not lines on a canvas."""
    env, frame, _ = _shaded_env()
    assert frame.dtype == np.uint8 and frame.shape == (SIZE[1], SIZE[0], 3)
    inside = _interior(_saturation(frame) > 0.35)
    assert inside.mean() >= 0.03, f"only {inside.mean():.3%} of the frame is filled colour"
    luma = (0.299 * frame[..., 0] + 0.587 * frame[..., 1] + 0.114 * frame[..., 2]).astype(int)
    levels = np.unique(luma[inside])
    assert len(levels) >= 20, f"{len(levels)} shading levels on the coloured surfaces"
    env.close()


def test_robot_is_where_its_bodies_project():
    """The base's gold pixels surround the projection of the base's centre, and the arm's blue pixels lie
    around the projection of the links' centres."""
    env, frame, renderer = _shaded_env()
    u = env.unwrapped
    place = u.plant.body_placements()
    f = frame.astype(int)
    gold = (f[..., 0] > 120) & (f[..., 1] > 80) & (f[..., 2] < 60) & (f[..., 0] > f[..., 2] + 60)
    rows, cols = np.nonzero(gold)
    assert len(rows) > 200
    px = _project(renderer, place["base"][:3, 3])
    centroid = np.array([cols.mean(), rows.mean()])
    assert np.linalg.norm(centroid - px) < 0.12 * SIZE[0], (centroid, px)
    blue = (f[..., 2] > 90) & (f[..., 2] > f[..., 0] + 50) & (f[..., 2] > f[..., 1] + 30)
    rows, cols = np.nonzero(blue)
    assert len(rows) > 30
    links = np.mean([_project(renderer, tf[:3, 3]) for n, tf in place.items() if n != "base"], axis=0)
    assert np.linalg.norm(np.array([cols.mean(), rows.mean()]) - links) < 0.15 * SIZE[0]
    env.close()


def test_moving_the_arm_moves_its_pixels():
    env, first, _ = _shaded_env()
    for _ in range(15):
        env.step(np.r_[np.zeros(6), np.ones(6)].astype(np.float32))
    later = env.render()
    f0, f1 = first.astype(int), later.astype(int)

    def blue(f):
        return (f[..., 2] > 90) & (f[..., 2] > f[..., 0] + 50) & (f[..., 2] > f[..., 1] + 30)

    changed = blue(f0) ^ blue(f1)
    assert changed.sum() > 50, "the arm moved 1.5 s at full joint speed but its pixels did not"
    env.close()


def test_client_and_clutter_draw_their_meshes():
    """The shipped client and the clutter's debris are drawn as their meshes (grey and red areas)."""
    for env_id in ("CFSR/ReachClient-v0", "CFSR/ReachClutter-v0"):
        env, frame, renderer = _shaded_env(env_id)
        n_objects = len(env.unwrapped.scene.object_names)
        assert renderer.model.nmesh >= n_objects
        f = frame.astype(int)
        grey = (np.abs(f[..., 0] - f[..., 2]) < 12) & (f[..., 0] > 60)
        assert grey.mean() > 0.02
        if env_id.endswith("Clutter-v0"):
            red = (f[..., 0] > 110) & (f[..., 0] > f[..., 1] + 60) & (f[..., 0] > f[..., 2] + 60)
            assert red.sum() > 20
        env.close()


def test_no_gl_falls_back_with_one_warning(monkeypatch):
    """Where no GL context can be made, render() draws the wireframe, with one warning, and never raises."""

    def no_gl(*args, **kwargs):
        raise RuntimeError("no EGL here")

    monkeypatch.setattr(shaded, "_STATE", {"error": None, "warned": False})
    monkeypatch.setattr(shaded.ShadedRenderer, "__init__", no_gl)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        frames = []
        for _ in range(2):
            env = gym.make("CFSR/ReachObstacle-v0", render_mode="rgb_array", render_size=SIZE)
            env.reset(seed=0)
            frames.append(env.render())
            assert isinstance(env.unwrapped._renderer, SceneRenderer)
            env.close()
    msgs = [str(w.message) for w in caught if issubclass(w.category, RuntimeWarning)]
    assert len([m for m in msgs if "shaded rendering unavailable" in m]) == 1
    assert "no EGL here" in msgs[0] and "apt-get install" in msgs[0]
    assert frames[0].shape == (SIZE[1], SIZE[0], 3)


def test_a_scene_mujoco_cannot_compile_is_drawn_as_wireframe(monkeypatch):
    """A mesh MuJoCo rejects (degenerate) costs that scene its shading, with a warning, not the episode."""
    env, _, renderer = _shaded_env()

    def bad_mesh(self, env):
        raise ValueError("Error: at least 4 vertices required")

    monkeypatch.setattr(shaded.ShadedRenderer, "_build", bad_mesh)
    env.reset(seed=1)
    with pytest.warns(UserWarning, match="cannot draw this scene"):
        frame = env.render()
    assert frame.shape == (SIZE[1], SIZE[0], 3) and renderer._wire is not None
    env.step(np.zeros(12, dtype=np.float32))
    assert env.render().shape == frame.shape
    env.close()
