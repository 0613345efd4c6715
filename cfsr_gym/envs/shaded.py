"""Shaded, lit frames of the real geometry through MuJoCo's renderer (headless: EGL or OSMesa on a CPU).

What is drawn is what the env collides with: every robot body as its URDF declares it (boxes, cylinders,
spheres as such; ``<mesh>`` bodies as their meshes), the target or client mesh, the obstacles, the grasp
point (a green marker) and the end effector's trail (a purple polyline). MuJoCo is only the drawing
engine here: its model holds one *mocap* body per robot body, placed each frame from the env's own
kinematics (``plant.body_placements()``), and static world geoms for the target and obstacles, rebuilt when
a reset changes the scene. No MuJoCo dynamics runs.

Backend: ``MUJOCO_GL`` as the user set it, else ``egl`` where no display is (Mesa's software EGL serves on
a CPU-only machine), tried once per process. Where no GL context can be made at all (no libEGL/OSMesa),
:func:`make_renderer` warns once and falls back to the matplotlib wireframe of
:class:`cfsr_gym.envs.wireframe.SceneRenderer`; it never raises for that. A 480×480 frame takes ~50-250 ms on
the 2-core CPU machine (software rasterisation).
"""

from __future__ import annotations

import os
import warnings
from typing import Any

import numpy as np

__all__ = ["ShadedRenderer", "gl_backend", "make_renderer"]

_COLORS = {
    "base": (0.85, 0.65, 0.13, 1.0),
    "link": (0.20, 0.35, 0.75, 1.0),
    "target": (0.62, 0.62, 0.66, 1.0),
    "obstacle": (0.80, 0.22, 0.17, 1.0),
    "goal": (0.15, 0.75, 0.35, 1.0),
    "trail": (0.56, 0.27, 0.68, 1.0),
}
#: Radius (m) of the goal marker and of the trail's segments.
GOAL_RADIUS, TRAIL_RADIUS = 0.02, 0.005
#: At most this many trail segments are drawn (the latest).
TRAIL_MAX = 400

_STATE: dict[str, Any] = {"error": None, "warned": False}


def _mujoco():
    """Import MuJoCo with a headless GL backend chosen first (``MUJOCO_GL`` is read at import)."""
    if "MUJOCO_GL" not in os.environ and not os.environ.get("DISPLAY"):
        os.environ["MUJOCO_GL"] = "egl"
    import mujoco

    return mujoco


def gl_backend() -> str:
    """The MuJoCo GL backend in use (``MUJOCO_GL``), after :func:`_mujoco` chose it."""
    return os.environ.get("MUJOCO_GL", "glfw")


def _quat_wxyz(rot: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z) of a rotation matrix (MuJoCo's own conversion)."""
    mujoco = _mujoco()
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(rot, dtype=float).ravel())
    return q


class ShadedRenderer:
    """MuJoCo-drawn frames of an env's state (module docstring); ``draw(env)`` -> (H, W, 3) uint8.

    Args:
        size: (width, height) in pixels.
        human: also show each frame in a matplotlib window (``render_mode="human"``).
        trail: draw the end effector's path since the episode's start.
    """

    def __init__(self, size: tuple[int, int] = (480, 480), human: bool = False, trail: bool = True) -> None:
        self.width, self.height = int(size[0]), int(size[1])
        self.human, self.with_trail = bool(human), bool(trail)
        self.mj = _mujoco()
        self._key: tuple | None = None
        self.model = self.data = self.renderer = None
        self.trail: list[np.ndarray] = []
        self._window = None
        self._wire = None  # the wireframe, for a scene MuJoCo cannot compile
        self._build_check()

    # ------------------------------------------------------------------------------------------ model
    def _build_check(self) -> None:
        """Make a GL context now (a one-box model), so that a machine without GL fails at construction,
        where :func:`make_renderer` can fall back, not at the first frame."""
        mj = self.mj
        spec = mj.MjSpec()
        spec.worldbody.add_geom(type=mj.mjtGeom.mjGEOM_BOX, size=[0.1, 0.1, 0.1])
        model = spec.compile()
        r = mj.Renderer(model, 8, 8)
        r.update_scene(mj.MjData(model))
        r.render()
        r.close()

    def _build(self, env) -> None:
        mj = self.mj
        spec = mj.MjSpec()
        spec.visual.global_.offwidth = max(self.width, 64)
        spec.visual.global_.offheight = max(self.height, 64)
        spec.compiler.inertiafromgeom = mj.mjtInertiaFromGeom.mjINERTIAFROMGEOM_FALSE  # drawing only:
        spec.option.disableflags = int(mj.mjtDisableBit.mjDSBL_CONTACT)  # no inertia, no contacts
        spec.visual.headlight.ambient = [0.25, 0.25, 0.25]
        spec.visual.headlight.diffuse = [0.5, 0.5, 0.5]
        spec.worldbody.add_light(
            pos=[0.5, -1.0, 3.0], dir=[-0.2, 0.3, -1.0], type=mj.mjtLightType.mjLIGHT_DIRECTIONAL
        )
        scene = env.scene
        for i, (name, mesh) in enumerate(zip(scene.object_names, scene.object_meshes, strict=True)):
            _add_mesh(spec, f"object{i}", mesh)
            kind = "target" if name == "target" else "obstacle"
            spec.worldbody.add_geom(
                type=mj.mjtGeom.mjGEOM_MESH, meshname=f"object{i}", rgba=list(_COLORS[kind])
            )
        for name, shape in env.plant.body_shapes.items():
            body = spec.worldbody.add_body(name=f"body_{name}", mocap=True)
            rgba = list(_COLORS["base" if name == "base" else "link"])
            if shape.kind == "box":
                body.add_geom(type=mj.mjtGeom.mjGEOM_BOX, size=list(0.5 * np.asarray(shape.size)), rgba=rgba)
            elif shape.kind == "cylinder":
                size = [shape.size[0], 0.5 * shape.size[1], 0.0]
                body.add_geom(type=mj.mjtGeom.mjGEOM_CYLINDER, size=size, rgba=rgba)
            elif shape.kind == "sphere":
                body.add_geom(type=mj.mjtGeom.mjGEOM_SPHERE, size=[shape.size[0], 0.0, 0.0], rgba=rgba)
            else:
                _add_mesh(spec, f"mesh_{name}", shape.mesh)
                body.add_geom(type=mj.mjtGeom.mjGEOM_MESH, meshname=f"mesh_{name}", rgba=rgba)
        goal = spec.worldbody.add_body(name="goal", mocap=True)
        goal.add_geom(type=mj.mjtGeom.mjGEOM_SPHERE, size=[GOAL_RADIUS, 0, 0], rgba=list(_COLORS["goal"]))
        if self.renderer is not None:
            self.renderer.close()
        self.model = spec.compile()
        self.data = mj.MjData(self.model)
        self.renderer = mj.Renderer(self.model, self.height, self.width)
        self._mocap = {
            name: int(self.model.body(f"body_{name}").mocapid[0]) for name in env.plant.body_shapes
        }
        self._goal = int(self.model.body("goal").mocapid[0])

    def _scene_key(self, env) -> tuple:
        scene = env.scene
        return (id(scene), len(scene.object_meshes), id(env.plant))

    # ------------------------------------------------------------------------------------------ frame
    def camera(self, env):
        """A fixed-angle camera on the midpoint of base and target, far enough to hold both."""
        cam = self.mj.MjvCamera()
        base = np.asarray(env.sim.q[:3], dtype=float)
        target = np.asarray(env.scenario.target_center, dtype=float)
        cam.lookat[:] = 0.5 * (base + target)
        cam.distance = 1.3 + 1.1 * float(np.linalg.norm(base - target))
        cam.azimuth, cam.elevation = -125.0, -22.0
        return cam

    def draw(self, env) -> np.ndarray:
        key = self._scene_key(env)
        if key != self._key or env.steps == 0:  # a reset may move the target and obstacles
            self._key = key
            try:
                self._build(env)
                self._wire = None
            except ValueError as exc:  # a mesh MuJoCo will not compile (degenerate): this scene as wireframe
                warnings.warn(
                    f"shaded rendering cannot draw this scene ({exc}); wireframe instead", stacklevel=2
                )
                from cfsr_gym.envs.wireframe import SceneRenderer

                self._wire = SceneRenderer((self.width, self.height), human=self.human)
        if self._wire is not None:
            return self._wire.draw(env)
        if env.steps == 0:
            self.trail = []
        self.trail.append(np.asarray(env.ee, dtype=float).copy())
        for name, tf in env.plant.body_placements().items():
            k = self._mocap[name]
            self.data.mocap_pos[k] = tf[:3, 3]
            self.data.mocap_quat[k] = _quat_wxyz(tf[:3, :3])
        self.data.mocap_pos[self._goal] = np.asarray(env.goal, dtype=float)
        self.mj.mj_forward(self.model, self.data)
        self.renderer.update_scene(self.data, self.camera(env))
        if self.with_trail:
            self._add_trail(self.renderer.scene)
        frame = self.renderer.render().copy()
        frame = _caption(frame, f"t = {env.sim.t:5.1f} s   d = {env.d * 1000:6.1f} mm")
        if self.human:
            self._show(frame)
        return frame

    def _add_trail(self, scn) -> None:
        mj = self.mj
        pts = self.trail[-(TRAIL_MAX + 1) :]
        for a, b in zip(pts[:-1], pts[1:], strict=True):
            if scn.ngeom >= scn.maxgeom or np.linalg.norm(b - a) < 1e-6:
                continue
            g = scn.geoms[scn.ngeom]
            mj.mjv_initGeom(
                g,
                mj.mjtGeom.mjGEOM_CAPSULE,
                np.zeros(3),
                np.zeros(3),
                np.eye(3).ravel(),
                np.asarray(_COLORS["trail"], dtype=np.float32),
            )
            mj.mjv_connector(g, mj.mjtGeom.mjGEOM_CAPSULE, TRAIL_RADIUS, a, b)
            scn.ngeom += 1

    def _show(self, frame: np.ndarray) -> None:
        import matplotlib.pyplot as plt

        if self._window is None:
            plt.ion()
            fig, ax = plt.subplots(figsize=(self.width / 80, self.height / 80), dpi=80)
            ax.set_axis_off()
            self._window = (fig, ax.imshow(frame))
            fig.show()
        fig, im = self._window
        im.set_data(frame)
        fig.canvas.draw_idle()
        fig.canvas.flush_events()

    def close(self) -> None:
        if self._wire is not None:
            self._wire.close()
            self._wire = None
        if self.renderer is not None:
            self.renderer.close()
            self.renderer = None
        if self._window is not None:
            import matplotlib.pyplot as plt

            plt.close(self._window[0])
            self._window = None


def _add_mesh(spec, name: str, mesh) -> None:
    """A trimesh's vertices and faces as a MuJoCo mesh asset."""
    spec.add_mesh(
        name=name,
        uservert=np.asarray(mesh.vertices, dtype=float).ravel().tolist(),
        userface=np.asarray(mesh.faces, dtype=int).ravel().tolist(),
    )


def _caption(frame: np.ndarray, text: str) -> np.ndarray:
    """``text`` in white at the frame's top left (Pillow's default font)."""
    from PIL import Image, ImageDraw

    img = Image.fromarray(frame)
    ImageDraw.Draw(img).text((8, 6), text, fill=(235, 235, 235))
    return np.asarray(img)


def make_renderer(size: tuple[int, int] = (480, 480), human: bool = False):
    """A :class:`ShadedRenderer`, or, where MuJoCo or GL is missing, the matplotlib wireframe
    (:class:`cfsr_gym.envs.wireframe.SceneRenderer`) with one warning saying why and how to get shaded
    frames."""
    if _STATE["error"] is None:
        try:
            return ShadedRenderer(size, human=human)
        except Exception as exc:  # noqa: BLE001 - any GL/import failure means: fall back
            _STATE["error"] = f"{type(exc).__name__}: {exc}"
    if not _STATE["warned"]:
        _STATE["warned"] = True
        warnings.warn(
            f"shaded rendering unavailable ({_STATE['error']}; MUJOCO_GL={gl_backend()}); drawing the "
            "matplotlib wireframe instead. Install MuJoCo (pip install mujoco) and a GL (Debian: apt-get "
            "install libegl1 libgl1-mesa-dri, or libosmesa6 with MUJOCO_GL=osmesa) for shaded frames.",
            RuntimeWarning,
            stacklevel=2,
        )
    from cfsr_gym.envs.wireframe import SceneRenderer

    return SceneRenderer(size, human=human)
