"""Obstacle objects of the collision scene (sphere, box, closed mesh; frozen, validated on construction) and
the paper's target cube. Positions in the world frame W, metres."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import trimesh

from cfsr_gym.collision.meshes import (
    DEFAULT_SPHERE_SUBDIVISIONS,
    box_mesh,
    check_volume,
    load_mesh,
    sphere_mesh,
)
from cfsr_gym.params import ScenarioParams


def _vec(owner: str, name: str, x, n: int = 3) -> tuple[float, ...]:
    a = np.asarray(x, dtype=float)
    if a.shape != (n,):
        raise ValueError(f"{owner}.{name} must have {n} entries, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{owner}.{name} contains NaN or inf: {a}; pass finite numbers (m)")
    return tuple(float(v) for v in a)


def _rotation(owner: str, r) -> tuple[tuple[float, ...], ...]:
    a = np.asarray(r, dtype=float)
    if a.shape != (3, 3) or not np.all(np.isfinite(a)):
        raise ValueError(f"{owner}.rotation must be a finite 3x3 matrix, got shape {a.shape}")
    if not np.allclose(a.T @ a, np.eye(3), atol=1e-6) or np.linalg.det(a) < 0:
        raise ValueError(f"{owner}.rotation must be a proper rotation matrix (R^T R = I, det R = +1)")
    return tuple(tuple(float(v) for v in row) for row in a)


@dataclass(frozen=True)
class SphereObstacle:
    """A sphere of ``radius`` (m) centred at ``center`` (W, m)."""

    center: tuple[float, float, float]
    """Centre in W (m)."""
    radius: float
    """Radius (m), > 0."""
    name: str = "sphere"
    """Unique name used in reports."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "center", _vec("SphereObstacle", "center", self.center))
        if not (np.isfinite(self.radius) and self.radius > 0):
            raise ValueError(f"SphereObstacle.radius must be finite and > 0 (m), got {self.radius!r}")
        object.__setattr__(self, "radius", float(self.radius))

    @property
    def center_point(self) -> np.ndarray:
        """Obstacle centre in W (m), used for the paper's CoM-to-centre distances."""
        return np.array(self.center)

    def bounding_sphere(self) -> tuple[np.ndarray, float]:
        """``(centre (W, m), radius (m))`` of a sphere that contains the obstacle: itself."""
        return np.array(self.center), self.radius

    def world_mesh(self, subdivisions: int = DEFAULT_SPHERE_SUBDIVISIONS) -> trimesh.Trimesh:
        """Closed mesh in W."""
        return sphere_mesh(self.radius, subdivisions).apply_translation(self.center)


@dataclass(frozen=True)
class BoxObstacle:
    """A box of full edge lengths ``extents`` (m), centred at ``center``, rotated by ``rotation`` (W)."""

    center: tuple[float, float, float]
    """Centre in W (m)."""
    extents: tuple[float, float, float]
    """Full edge lengths along the box axes (m), each > 0."""
    rotation: tuple[tuple[float, ...], ...] | None = None
    """3×3 rotation box frame -> W; ``None`` = axis-aligned."""
    name: str = "box"
    """Unique name used in reports."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "center", _vec("BoxObstacle", "center", self.center))
        ext = _vec("BoxObstacle", "extents", self.extents)
        if min(ext) <= 0:
            raise ValueError(f"BoxObstacle.extents must all be > 0 (m), got {ext}")
        object.__setattr__(self, "extents", ext)
        if self.rotation is not None:
            object.__setattr__(self, "rotation", _rotation("BoxObstacle", self.rotation))

    @property
    def center_point(self) -> np.ndarray:
        """Obstacle centre in W (m)."""
        return np.array(self.center)

    def bounding_sphere(self) -> tuple[np.ndarray, float]:
        """``(centre (W, m), radius (m))`` of the smallest sphere that contains the box: its centre and half
        its diagonal."""
        return np.array(self.center), 0.5 * float(np.linalg.norm(self.extents))

    def world_mesh(self) -> trimesh.Trimesh:
        """Closed mesh in W."""
        t = np.eye(4)
        if self.rotation is not None:
            t[:3, :3] = self.rotation
        t[:3, 3] = self.center
        return box_mesh(self.extents).apply_transform(t)


@dataclass(frozen=True)
class MeshObstacle:
    """A closed mesh (a file path or a ``trimesh.Trimesh``) placed in W by the 4×4 ``transform``."""

    mesh: str | Path | trimesh.Trimesh = field(compare=False)
    """Mesh file (STL/OBJ/GLB/PLY) or mesh, in its own frame (m)."""
    transform: tuple[tuple[float, ...], ...] | None = None
    """4×4 placement mesh frame -> W; ``None`` = identity."""
    name: str = "mesh"
    """Unique name used in reports."""
    _loaded: trimesh.Trimesh = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if isinstance(self.mesh, trimesh.Trimesh):
            check_volume(self.mesh, f"of MeshObstacle '{self.name}'")
            loaded = self.mesh.copy()
        else:
            loaded = load_mesh(self.mesh)
        object.__setattr__(self, "_loaded", loaded)
        if self.transform is not None:
            t = np.asarray(self.transform, dtype=float)
            if t.shape != (4, 4) or not np.all(np.isfinite(t)):
                raise ValueError(f"MeshObstacle.transform must be a finite 4x4 matrix, got shape {t.shape}")
            _rotation("MeshObstacle", t[:3, :3])
            if not np.allclose(t[3], [0, 0, 0, 1]):
                raise ValueError("MeshObstacle.transform's last row must be [0, 0, 0, 1]")
            object.__setattr__(self, "transform", tuple(tuple(float(v) for v in row) for row in t))

    @property
    def center_point(self) -> np.ndarray:
        """Volume centroid in W (m)."""
        return np.asarray(self.world_mesh().center_mass, dtype=float)

    def bounding_sphere(self) -> tuple[np.ndarray, float]:
        """``(centre (W, m), radius (m))`` of the smallest sphere that contains every vertex, hence the mesh
        (``trimesh.nsphere.minimum_nsphere``). Not about the volume centroid: for an asymmetric mesh (a
        cone, a bent panel) the centroid is far from the middle, and a radius measured elsewhere would
        leave part of it outside."""
        cached = self.__dict__.get("_sphere")
        if cached is None:
            center, radius = trimesh.nsphere.minimum_nsphere(self.world_mesh().vertices)
            cached = (tuple(float(x) for x in center), float(radius))
            object.__setattr__(self, "_sphere", cached)  # computed once (the observation reads it)
        return np.array(cached[0]), cached[1]

    def world_mesh(self) -> trimesh.Trimesh:
        """Closed mesh in W."""
        m = self._loaded.copy()
        if self.transform is not None:
            m.apply_transform(np.asarray(self.transform))
        return m


Obstacle = SphereObstacle | BoxObstacle | MeshObstacle


def default_target(scenario: ScenarioParams | None = None) -> BoxObstacle:
    """The paper's target: a cube of edge ``target_size`` at ``target_center``, named ``"target"``."""
    sc = scenario or ScenarioParams()
    s = float(sc.target_size)
    return BoxObstacle(center=tuple(sc.target_center), extents=(s, s, s), name="target")


def mesh_target(mesh: trimesh.Trimesh, center) -> MeshObstacle:
    """A target of any closed mesh, placed with its bounding-box centre at ``center`` (W, m)."""
    tf = np.eye(4)
    tf[:3, 3] = np.asarray(center) - 0.5 * (mesh.bounds[0] + mesh.bounds[1])
    return MeshObstacle(mesh=mesh.copy(), transform=tf, name="target")


_OBSTACLE_TYPES = {"sphere": SphereObstacle, "box": BoxObstacle, "mesh": MeshObstacle}


def parse_obstacle(spec: Any, index: int) -> Obstacle:
    """Obstacle ``index`` of a user list: an obstacle object as is, or a dict ``{"type": "sphere" | "box" |
    "mesh", **fields}`` (default name ``obstacle<index>``). Raises ``ValueError`` naming the obstacle."""
    if isinstance(spec, (SphereObstacle, BoxObstacle, MeshObstacle)):
        return spec
    if not isinstance(spec, dict) or "type" not in spec:
        raise ValueError(
            f"obstacle {index}: expected an obstacle object or a dict with a 'type' key "
            f"('sphere', 'box' or 'mesh'), got {spec!r}"
        )
    spec = dict(spec)
    kind = spec.pop("type")
    spec.setdefault("name", f"obstacle{index}")
    if kind not in _OBSTACLE_TYPES:
        raise ValueError(f"obstacle {index}: unknown type {kind!r}; use 'sphere', 'box' or 'mesh'")
    try:
        return _OBSTACLE_TYPES[kind](**spec)
    except TypeError as exc:
        raise ValueError(f"obstacle {index} ({kind}): {exc}") from exc


def parse_obstacles(specs) -> list[Obstacle]:
    """:func:`parse_obstacle` of every entry of ``specs`` (None: no obstacles)."""
    return [parse_obstacle(s, i) for i, s in enumerate(specs or [])]
