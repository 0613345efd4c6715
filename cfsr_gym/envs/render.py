"""Headless rendering (matplotlib Agg, no display or GPU), GIF animation and a self-contained 3-D replay.

* :class:`SceneRenderer` (:mod:`cfsr_gym.envs.wireframe`) draws the base, the arm, the target, obstacles
  and the grasp point as a matplotlib wireframe: the fallback of ``render_mode="rgb_array"`` /
  ``"human"`` where no GL exists (the shaded frames are :mod:`cfsr_gym.envs.shaded`'s).
* :func:`save_gif` writes frames as an animated GIF (Pillow).
* :func:`record_episode` saves a first frame (PNG), a GIF and a 3-D HTML replay of an episode (run by
  :func:`cfsr_gym.episode.run_episode`); the replay itself (:func:`record_frame`,
  :func:`export_replay_html`, plotly) lives in :mod:`cfsr_gym.envs.replay`.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from cfsr_gym.envs.replay import export_replay_html, record_frame
from cfsr_gym.envs.shaded import make_renderer
from cfsr_gym.envs.wireframe import SceneRenderer
from cfsr_gym.episode import FunctionPolicy, RandomPolicy, Recorder, Step, run_episode

__all__ = [
    "SceneRenderer",
    "export_replay_html",
    "make_renderer",
    "record_episode",
    "record_frame",
    "save_gif",
]


def save_gif(frames: Sequence[np.ndarray], path: str | Path, fps: int = 10) -> Path:
    """Write RGB frames (H×W×3 uint8) as an animated GIF."""
    from PIL import Image

    if not frames:
        raise ValueError("save_gif needs at least one frame")
    path = Path(path)
    images = [Image.fromarray(np.asarray(f, dtype=np.uint8)) for f in frames]
    images[0].save(path, save_all=True, append_images=images[1:], duration=int(1000 / fps), loop=0)
    return path


class _Media(Recorder):
    """Frames for the GIF (the reset's and every ``stride``-th step's) and the replay (every state)."""

    def __init__(self, stride: int) -> None:
        self.stride, self.frames, self.replay = stride, [], []

    def on_reset(self, env, obs, info) -> None:
        self.frames.append(env.render())
        self.replay.append(record_frame(env.unwrapped))

    def on_step(self, env, step: Step) -> None:
        self.replay.append(record_frame(env.unwrapped))
        if step.k % self.stride == 0:
            self.frames.append(env.render())


def record_episode(
    env_id: str, out_dir: str | Path, seed: int = 0, steps: int = 60, policy=None, stride: int = 2, **kwargs
) -> dict[str, Path]:
    """Run an episode (random actions unless ``policy(obs) -> action`` is given) through
    :func:`cfsr_gym.episode.run_episode` and save a first frame (PNG), an animation (GIF) and a 3-D replay
    (HTML) under ``out_dir``."""
    import gymnasium as gym
    from PIL import Image

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    env = gym.make(env_id, render_mode="rgb_array", **kwargs)
    agent = FunctionPolicy(policy) if policy is not None else RandomPolicy(env.action_space, seed)
    media = _Media(stride)
    run_episode(env, agent, seed, max_steps=steps, recorders=[media])
    stem = env_id.split("/")[-1]
    paths = {
        "frame": out / f"{stem}-frame.png",
        "gif": out / f"{stem}-random.gif",
        "html": out / f"{stem}-replay.html",
    }
    Image.fromarray(media.frames[0]).save(paths["frame"])
    save_gif(media.frames, paths["gif"], fps=10 // stride)
    export_replay_html(env.unwrapped, media.replay, paths["html"], title=f"{env_id}, seed {seed}")
    env.close()
    return paths


if __name__ == "__main__":  # pragma: no cover - docs media: python -m cfsr_gym.envs.render
    import argparse

    ap = argparse.ArgumentParser(description="Save a frame, a GIF and an HTML replay of a random episode")
    ap.add_argument("--env", default="CFSR/ReachObstacle-v0")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--steps", type=int, default=80)
    ap.add_argument("--out", default="docs")
    ap.add_argument("--urdf", default=None, help="a robot URDF of your own (gym.make's urdf_path)")
    a = ap.parse_args()
    extra = {"urdf_path": a.urdf} if a.urdf else {}
    for kind, p in record_episode(a.env, a.out, a.seed, a.steps, **extra).items():
        print(f"{kind}: {p}")
