"""The matplotlib wireframe of a scene (:class:`SceneRenderer`): base, arm, target, obstacles and the grasp
point, headless (Agg). The fallback of the shaded frames (:mod:`cfsr_gym.envs.shaded`) where no GL exists.
"""

from __future__ import annotations

import numpy as np

_BOX_EDGES = [(0, 1), (1, 3), (3, 2), (2, 0), (4, 5), (5, 7), (7, 6), (6, 4), (0, 4), (1, 5), (2, 6), (3, 7)]


def _box_corners(extents: np.ndarray, tf: np.ndarray) -> np.ndarray:
    h = 0.5 * np.asarray(extents)
    c = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * h
    return c @ tf[:3, :3].T + tf[:3, 3]


def _cylinder_ends(length: float, tf: np.ndarray) -> np.ndarray:
    axis = tf[:3, 2] * 0.5 * length
    return np.array([tf[:3, 3] - axis, tf[:3, 3] + axis])


def scene_segments(env) -> dict:
    """Line-segment geometry of the current state (world, m): robot bodies, target, obstacles."""
    shapes = env.plant.body_shapes
    placements = env.plant.body_placements()
    robot = []
    for name, tf in placements.items():
        shape = shapes[name]
        kind = "base" if name == "base" else "link"
        if shape.kind == "cylinder":
            ends = _cylinder_ends(shape.size[1], tf)
            robot.append((ends[0], ends[1], kind))
        elif shape.kind == "box":
            corners = _box_corners(shape.size, tf)
            robot += [(corners[i], corners[j], kind) for i, j in _BOX_EDGES]
        else:  # sphere or mesh: the edges of its bounding box, in the body frame
            lo, hi = (
                (-np.full(3, shape.size[0]), np.full(3, shape.size[0]))
                if shape.kind == "sphere"
                else (shape.mesh.bounds)
            )
            if kind == "link" and shape.kind == "mesh":
                # a mesh link as a stick, like a cylinder link: along its geometry z if it is round about z
                # (a cylinder or capsule exported along z, as URDF cylinders are), else its longest side
                ext = hi - lo
                k = 2 if abs(ext[0] - ext[1]) <= 0.05 * max(ext[0], ext[1]) else int(np.argmax(ext))
                a, b = 0.5 * (lo + hi), 0.5 * (lo + hi)
                a[k], b[k] = lo[k], hi[k]
                ends = np.array([a, b]) @ tf[:3, :3].T + tf[:3, 3]
                robot.append((ends[0], ends[1], kind))
                continue
            off = np.eye(4)
            off[:3, 3] = 0.5 * (lo + hi)
            corners = _box_corners(hi - lo, tf @ off)
            robot += [(corners[i], corners[j], kind) for i, j in _BOX_EDGES]
    return {"robot": robot}


def static_segments(env) -> list:
    """Wireframe of the target and obstacles (their meshes' outline edges, decimated)."""
    out = []
    scene = env.scene
    for name, mesh in zip(scene.object_names, scene.object_meshes):
        kind = "target" if name == "target" else "obstacle"
        try:
            edges = mesh.face_adjacency_edges[mesh.face_adjacency_angles > np.radians(20)]
        except Exception:  # pragma: no cover - degenerate meshes
            edges = mesh.edges_unique
        if len(edges) == 0 or len(edges) > 400:  # smooth meshes (spheres): draw 3 great circles
            c = 0.5 * (mesh.bounds[0] + mesh.bounds[1])
            r = 0.5 * float(np.max(mesh.bounds[1] - mesh.bounds[0]))
            t = np.linspace(0, 2 * np.pi, 25)
            for a, b in ((0, 1), (1, 2), (0, 2)):
                pts = np.tile(c, (25, 1))
                pts[:, a] += r * np.cos(t)
                pts[:, b] += r * np.sin(t)
                out += [(pts[i], pts[i + 1], kind) for i in range(24)]
        else:
            v = mesh.vertices
            out += [(v[i], v[j], kind) for i, j in edges]
    return out


_COLORS = {"base": "#d4a017", "link": "#1f4e9c", "target": "#777777", "obstacle": "#c0392b"}


class SceneRenderer:
    """Persistent matplotlib 3-D figure redrawn each call (about 20–40 ms per frame)."""

    def __init__(self, size: tuple[int, int] = (480, 480), human: bool = False) -> None:
        import matplotlib

        if not human:
            matplotlib.use("Agg", force=False)
        import matplotlib.pyplot as plt

        self.plt = plt
        self.human = human
        dpi = 80
        self.fig = plt.figure(figsize=(size[0] / dpi, size[1] / dpi), dpi=dpi)
        self.ax = self.fig.add_subplot(111, projection="3d")
        self.trail: list[np.ndarray] = []
        if human:
            plt.ion()
            self.fig.show()

    def draw(self, env) -> np.ndarray:
        ax = self.ax
        ax.cla()
        if env.steps == 0:
            self.trail = []
        self.trail.append(env.ee.copy())
        static = static_segments(env)
        for p0, p1, kind in static + scene_segments(env)["robot"]:
            lw = 4 if kind == "link" else 1.2
            ax.plot(*np.array([p0, p1]).T, color=_COLORS[kind], lw=lw)
        ax.scatter(*env.goal, color="#27ae60", s=40, marker="*", label="grasp point")
        tr = np.array(self.trail)
        ax.plot(*tr.T, color="#8e44ad", lw=1, label="EE path")
        centre = 0.5 * (np.asarray(env.scenario.target_center) + env.sim.q[:3])
        r = 0.85
        ax.set_xlim(centre[0] - r, centre[0] + r)
        ax.set_ylim(centre[1] - r, centre[1] + r)
        ax.set_zlim(centre[2] - r, centre[2] + r)
        ax.set_box_aspect((1, 1, 1))
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.set_zlabel("z [m]")
        ax.view_init(elev=20, azim=-60)
        ax.set_title(f"t = {env.sim.t:5.1f} s   d = {env.d * 1000:6.1f} mm", fontsize=9)
        self.fig.canvas.draw()
        if self.human:
            self.fig.canvas.flush_events()
        buf = np.asarray(self.fig.canvas.buffer_rgba())
        return buf[..., :3].copy()

    def close(self) -> None:
        self.plt.close(self.fig)


__all__ = ["SceneRenderer", "scene_segments", "static_segments"]
