"""Self-contained 3-D replay of an episode: one static HTML file on plotly (WebGL, depth-buffered).

* :func:`record_frame` snapshots a state (time, distance, EE position, each body's 4×4 placement).
* :func:`replay_figure` builds the plotly figure: a ``Mesh3d`` per robot body (its real collision mesh,
  :func:`cfsr_gym.collision.body_mesh`, moved by its placement), the target and the obstacles
  (semi-transparent), the EE path and the goal, with animation frames, a time slider and a play button.
* :func:`export_replay_html` writes it with plotly.js embedded (opens offline; about 5 MB).
* :func:`screenshot_html` renders such a file in headless Chromium (software WebGL) to a PNG.

``python -m cfsr_gym.envs.replay replay.html --screenshot shot.png`` takes a screenshot of a replay.
"""

from __future__ import annotations

import shutil
import subprocess
from collections.abc import Sequence
from pathlib import Path

import numpy as np

COLORS = {
    "base": "#d4a017",
    "link": "#1f4e9c",
    "target": "#8c8c8c",
    "obstacle": "#c0392b",
    "path": "#8e44ad",
    "goal": "#27ae60",
}
MAX_FRAMES = 150
MAX_BODY_FACES = 3000  # finer user meshes are decimated (their vertices are written once per frame)
CHROMIUM_NAMES = ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable", "chrome")
CHROMIUM_FLAGS = (
    "--headless",
    "--disable-gpu",
    "--no-sandbox",
    "--use-gl=angle",
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
    "--hide-scrollbars",
    "--no-first-run",
    "--no-default-browser-check",
)


def _r(a, nd: int = 4) -> list:
    return np.round(np.asarray(a, dtype=float), nd).tolist()


def _xyz(v: np.ndarray) -> dict:
    """Coordinates as float32 arrays: plotly writes them base64-packed (about 5 characters a number)."""
    v = np.asarray(v, dtype=np.float32)
    return {"x": v[:, 0].copy(), "y": v[:, 1].copy(), "z": v[:, 2].copy()}


def _ijk(f: np.ndarray) -> dict:
    f = np.asarray(f, dtype=np.uint16 if np.max(f) < 2**16 else np.uint32)
    return {"i": f[:, 0].copy(), "j": f[:, 1].copy(), "k": f[:, 2].copy()}


def record_frame(env) -> dict:
    """Snapshot of ``env``'s state for :func:`export_replay_html`: time, EE distance, EE position and
    each collision body's 4×4 world placement (the meshes themselves are taken once, at export)."""
    env = getattr(env, "unwrapped", env)
    return {
        "t": round(float(env.sim.t), 3),
        "d": float(env.d),
        "ee": _r(env.ee, 5),
        "placements": {
            n: np.asarray(tf, dtype=float).copy() for n, tf in env.plant.body_placements().items()
        },
    }


def _viewer_mesh(shape, max_faces: int = MAX_BODY_FACES):
    from cfsr_gym.collision import body_mesh

    mesh = body_mesh(shape)
    if len(mesh.faces) <= max_faces:
        return mesh
    try:
        small = mesh.simplify_quadric_decimation(face_count=max_faces)
        if 0 < len(small.faces) <= max_faces:
            return small
    except Exception:  # no decimation backend (fast_simplification) installed
        pass
    hull = mesh.convex_hull
    return hull if len(hull.faces) < len(mesh.faces) else mesh


def _subsample(n: int, max_frames: int) -> list[int]:
    if n <= max_frames:
        return list(range(n))
    return sorted({int(round(x)) for x in np.linspace(0, n - 1, max_frames)})


def _label(frame: dict) -> str:
    return f"t = {frame['t']:.1f} s"


def replay_figure(env, frames: Sequence[dict], title: str = "", max_frames: int = MAX_FRAMES):
    """The plotly figure of recorded frames (:func:`record_frame`) of ``env``'s episode."""
    import plotly.graph_objects as go

    env = getattr(env, "unwrapped", env)
    if not frames:
        raise ValueError("export_replay_html needs at least one recorded frame")
    picked = [frames[k] for k in _subsample(len(frames), max_frames)]
    shapes = env.plant.body_shapes
    names = list(picked[0]["placements"])
    meshes = {n: _viewer_mesh(shapes[n]) for n in names}
    lighting = {"ambient": 0.55, "diffuse": 0.7, "specular": 0.15, "roughness": 0.6, "fresnel": 0.1}

    def body_xyz(name: str, frame: dict) -> dict:
        tf = np.asarray(frame["placements"][name])
        v = meshes[name].vertices @ tf[:3, :3].T + tf[:3, 3]
        return _xyz(v)

    ee = np.array([f["ee"] for f in picked])

    def path_xyz(k: int) -> dict:
        p = ee[: k + 1]
        return _xyz(p)

    traces = []
    for name in names:
        kind = "base" if name == "base" else "link"
        f = meshes[name].faces
        traces.append(
            go.Mesh3d(
                **body_xyz(name, picked[0]),
                **_ijk(f),
                color=COLORS[kind],
                flatshading=True,
                lighting=lighting,
                name=name,
                hoverinfo="name",
                showlegend=False,
            )
        )
    for name, mesh in zip(env.scene.object_names, env.scene.object_meshes):
        kind = "target" if name == "target" else "obstacle"
        v, f = np.asarray(mesh.vertices), np.asarray(mesh.faces)
        traces.append(
            go.Mesh3d(
                **_xyz(v),
                **_ijk(f),
                color=COLORS[kind],
                opacity=0.6 if kind == "obstacle" else 0.5,
                flatshading=True,
                lighting=lighting,
                name=name,
                hoverinfo="name",
                showlegend=False,
            )
        )
    traces.append(
        go.Scatter3d(
            **_xyz(ee),
            mode="lines",
            line={"color": COLORS["path"], "width": 2, "dash": "dot"},
            opacity=0.5,
            name="EE path, whole episode",
            hoverinfo="skip",
        )
    )
    path_index = len(traces)
    traces.append(
        go.Scatter3d(
            **path_xyz(0),
            mode="lines+markers",
            line={"color": COLORS["path"], "width": 4},
            marker={"size": 2, "color": COLORS["path"]},
            name="EE path",
        )
    )
    goal = np.asarray(env.goal, dtype=float)
    traces.append(
        go.Scatter3d(
            x=[goal[0]],
            y=[goal[1]],
            z=[goal[2]],
            mode="markers",
            marker={"size": 6, "color": COLORS["goal"], "symbol": "diamond"},
            name="grasp point",
        )
    )

    def heading(frame: dict) -> str:
        return f"{title}<br><sub>{_label(frame)}, d = {frame['d'] * 1000:.1f} mm</sub>"

    animated = list(range(len(names))) + [path_index]
    anim_frames = [
        go.Frame(
            name=str(k),
            data=[go.Mesh3d(**body_xyz(n, fr)) for n in names] + [go.Scatter3d(**path_xyz(k))],
            traces=animated,
            layout={"title": {"text": heading(fr)}},
        )
        for k, fr in enumerate(picked)
    ]
    step_args = {"mode": "immediate", "frame": {"duration": 0, "redraw": True}, "transition": {"duration": 0}}
    play_args = {
        "mode": "immediate",
        "fromcurrent": True,
        "frame": {"duration": 80, "redraw": True},
        "transition": {"duration": 0},
    }
    slider = {
        "active": 0,
        "currentvalue": {"prefix": ""},
        "pad": {"t": 30, "l": 70},
        "len": 0.9,
        "x": 0.05,
        "steps": [
            {"method": "animate", "label": _label(fr), "args": [[str(k)], step_args]}
            for k, fr in enumerate(picked)
        ],
    }
    buttons = {
        "type": "buttons",
        "direction": "left",
        "x": 0.05,
        "y": 0,
        "xanchor": "right",
        "yanchor": "top",
        "pad": {"t": 40, "r": 10},
        "showactive": False,
        "buttons": [
            {"label": "▶", "method": "animate", "args": [None, play_args]},
            {"label": "❚❚", "method": "animate", "args": [[None], step_args]},
        ],
    }
    axis = {"backgroundcolor": "#f4f4f4", "gridcolor": "#d0d0d0", "showbackground": True}
    fig = go.Figure(data=traces, frames=anim_frames)
    fig.update_layout(
        title={"text": heading(picked[0]), "x": 0.02},
        paper_bgcolor="white",
        margin={"l": 0, "r": 0, "t": 60, "b": 0},
        legend={"orientation": "h", "x": 0.35, "y": 1.0, "yanchor": "bottom"},
        scene={
            "aspectmode": "data",
            "xaxis": {"title": {"text": "x [m]"}, **axis},
            "yaxis": {"title": {"text": "y [m]"}, **axis},
            "zaxis": {"title": {"text": "z [m]"}, **axis},
            "camera": {"eye": {"x": 0.4, "y": -1.75, "z": 0.6}},
        },
        sliders=[slider],
        updatemenus=[buttons],
    )
    return fig


def export_replay_html(
    env,
    frames: Sequence[dict],
    path: str | Path,
    title: str = "",
    max_frames: int = MAX_FRAMES,
    plotlyjs: bool | str = True,
) -> Path:
    """Write an HTML replay of recorded frames (:func:`record_frame`) of ``env``'s episode, at most
    ``max_frames`` of them (evenly subsampled). ``plotlyjs=True`` embeds plotly.js (offline, +4.8 MB);
    ``"cdn"`` links it instead."""
    fig = replay_figure(env, frames, title=title, max_frames=max_frames)
    path = Path(path)
    fig.write_html(
        path,
        include_plotlyjs=plotlyjs,
        full_html=True,
        auto_play=False,
        config={"displaylogo": False, "responsive": True},
    )
    return path


def find_chromium() -> str | None:
    """Path of a Chromium / Chrome binary on PATH, or None."""
    for name in CHROMIUM_NAMES:
        found = shutil.which(name)
        if found:
            return found
    return None


def screenshot_html(
    html: str | Path,
    png: str | Path,
    size: tuple[int, int] = (900, 700),
    budget_ms: int = 15000,
    timeout: float = 180.0,
    chromium: str | None = None,
) -> Path:
    """Render ``html`` in headless Chromium (WebGL on SwiftShader, no GPU or display) into ``png``."""
    chromium = chromium or find_chromium()
    if chromium is None:
        raise FileNotFoundError(f"no Chromium binary found (looked for {', '.join(CHROMIUM_NAMES)})")
    html, png = Path(html).resolve(), Path(png).resolve()
    png.unlink(missing_ok=True)
    cmd = [
        chromium,
        *CHROMIUM_FLAGS,
        f"--window-size={size[0]},{size[1]}",
        f"--virtual-time-budget={budget_ms}",
        f"--screenshot={png}",
        html.as_uri(),
    ]
    run = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
    if not png.exists():
        raise RuntimeError(f"chromium wrote no screenshot (rc {run.returncode}):\n{run.stderr[-2000:]}")
    return png


if __name__ == "__main__":  # pragma: no cover - python -m cfsr_gym.envs.replay
    import argparse

    ap = argparse.ArgumentParser(description="Screenshot an HTML replay in headless Chromium")
    ap.add_argument("html")
    ap.add_argument("--screenshot", required=True, help="PNG to write")
    ap.add_argument("--size", type=int, nargs=2, default=(900, 700))
    a = ap.parse_args()
    print(screenshot_html(a.html, a.screenshot, tuple(a.size)))
