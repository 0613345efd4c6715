"""The 3-D HTML replay (plotly): its structure, and its pixels as headless Chromium renders them."""

from __future__ import annotations

import json
import os

import gymnasium as gym
import numpy as np
import pytest

import cfsr_gym  # noqa: F401  (registers the environments)
from cfsr_gym.envs.replay import (
    MAX_FRAMES,
    export_replay_html,
    find_chromium,
    record_frame,
    replay_figure,
    screenshot_html,
)

STEPS = 20


@pytest.fixture(scope="module")
def episode():
    env = gym.make("CFSR/ReachObstacle-v0")
    env.reset(seed=0)
    env.action_space.seed(0)
    frames = [record_frame(env)]  # a wrapped env works too
    for _ in range(STEPS):
        env.step(env.action_space.sample())
        frames.append(record_frame(env.unwrapped))
    yield env.unwrapped, frames
    env.close()


def _hsv(png) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Hue (degrees), saturation and value (0–1) of a PNG's pixels."""
    from PIL import Image

    hsv = np.asarray(Image.open(png).convert("RGB").convert("HSV")).astype(float)
    return hsv[..., 0] * 360 / 255, hsv[..., 1] / 255, hsv[..., 2] / 255


def _hue_pixels(hsv, lo: float, hi: float) -> int:
    """Saturated, not black pixels of hue in [lo, hi] degrees (wrapping through 0 when lo > hi)."""
    h, s, v = hsv
    in_hue = (h >= lo) & (h <= hi) if lo <= hi else (h >= lo) | (h <= hi)
    return int((in_hue & (s >= 0.35) & (v >= 0.15)).sum())


def _decode_after(html: str, call: str, n: int) -> list:
    """The first ``n`` JSON arguments of the last ``call`` in the page (plotly.js itself names it too)."""
    dec = json.JSONDecoder()
    pos, out = html.rindex(call), []
    while len(out) < n:
        pos = min(i for i in (html.find("[", pos), html.find("{", pos)) if i >= 0)
        value, pos = dec.raw_decode(html, pos)
        out.append(value)
    return out


def test_figure_structure(episode) -> None:
    env, frames = episode
    bodies = list(env.plant.body_shapes)
    objects = list(env.scene.object_names)
    assert "target" in objects and "obstacle0" in objects
    fig = replay_figure(env, frames, title="test")
    meshes = [t for t in fig.data if t.type == "mesh3d"]
    assert [t.name for t in meshes] == bodies + objects
    for t in meshes[: len(bodies)]:  # the real collision mesh, moved to the first frame's placement
        assert len(t.x) == len(t.y) == len(t.z) > 0 and len(t.i) == len(t.j) == len(t.k) > 0
    base = meshes[0]
    centre = np.array([np.mean(base.x), np.mean(base.y), np.mean(base.z)])
    np.testing.assert_allclose(centre, frames[0]["placements"]["base"][:3, 3], atol=1e-4)
    assert all(t.opacity < 1 for t in meshes[len(bodies) :])
    names = [t.name for t in fig.data]
    assert "EE path" in names and "grasp point" in names
    assert len(fig.frames) == STEPS + 1
    # each frame moves every body and the EE path
    assert all(len(f.data) == len(bodies) + 1 for f in fig.frames)
    last = fig.frames[-1].data[len(bodies)]
    np.testing.assert_allclose([last.x[-1], last.y[-1], last.z[-1]], frames[-1]["ee"], atol=1e-5)
    (slider,) = fig.layout.sliders
    assert len(slider.steps) == STEPS + 1
    assert slider.steps[0].label == "t = 0.0 s" and slider.steps[-1].label == f"t = {frames[-1]['t']:.1f} s"
    assert fig.layout.scene.aspectmode == "data"
    assert {b.label for b in fig.layout.updatemenus[0].buttons} == {"▶", "❚❚"}


def test_subsampled_to_max_frames(episode) -> None:
    env, frames = episode
    many = frames * 20  # 420 frames
    fig = replay_figure(env, many)
    assert len(fig.frames) == MAX_FRAMES == len(fig.layout.sliders[0].steps)
    ee = fig.frames[-1].data[-1]
    np.testing.assert_allclose([ee.x[-1], ee.y[-1], ee.z[-1]], many[-1]["ee"], atol=1e-5)


def test_html_is_self_contained(episode, tmp_path) -> None:
    env, frames = episode
    path = export_replay_html(env, frames, tmp_path / "replay.html", title="CFSR/ReachObstacle-v0")
    html = path.read_text()
    assert "<script src=" not in html  # plotly.js embedded: opens offline
    data, layout = _decode_after(html, "Plotly.newPlot(", 2)
    (anim,) = _decode_after(html, "Plotly.addFrames(", 1)
    n_bodies, n_objects = len(env.plant.body_shapes), len(env.scene.object_names)
    assert [t["type"] for t in data[: n_bodies + n_objects]] == ["mesh3d"] * (n_bodies + n_objects)
    assert [t["name"] for t in data[n_bodies : n_bodies + n_objects]] == list(env.scene.object_names)
    assert len(anim) == len(frames) and all(len(f["data"]) == n_bodies + 1 for f in anim)
    assert [s["label"] for s in layout["sliders"][0]["steps"]][-1] == "t = 2.0 s"
    assert path.stat().st_size < 6_000_000
    with pytest.raises(ValueError, match="at least one"):
        export_replay_html(env, [], tmp_path / "empty.html")


def test_screenshot_shows_the_scene(episode, tmp_path) -> None:
    if find_chromium() is None:
        if os.environ.get("CFSR_REQUIRE_CHROMIUM"):
            pytest.fail(
                "CFSR_REQUIRE_CHROMIUM is set (.ci/run installed Chromium) but no Chromium is on PATH"
            )
        pytest.skip(
            "the replay screenshot test needs a Chromium binary on PATH (chromium, chromium-browser or "
            "google-chrome; e.g. `apt-get install chromium`): it renders the plotly WebGL scene headless"
        )
    env, frames = episode
    html = export_replay_html(env, frames, tmp_path / "replay.html", title="CFSR/ReachObstacle-v0")
    png = screenshot_html(html, tmp_path / "replay.png", size=(900, 700))
    hsv = _hsv(png)
    _, s, v = hsv
    counts = {
        "base (gold)": _hue_pixels(hsv, 35, 55),
        "links (blue)": _hue_pixels(hsv, 205, 235),
        "obstacle (red)": _hue_pixels(hsv, 345, 15),
        "grasp point (green)": _hue_pixels(hsv, 130, 160),
        "target (grey)": int(((s < 0.08) & (v >= 0.4) & (v < 0.75)).sum()),  # the background is ~0.96
    }
    # at 900x700 px: the base ~40k px, the links ~7k, the target ~50k, the 4 cm obstacle sphere ~90
    minimum = {"obstacle (red)": 40, "grasp point (green)": 40}
    low = {k: n for k, n in counts.items() if n < minimum.get(k, 1000)}
    assert not low, f"scene pixels missing in the screenshot: {counts}"
