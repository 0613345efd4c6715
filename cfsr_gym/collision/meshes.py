"""Meshes of the collision package: mesh files (load and check), the circumscribed tessellations of the
primitives (box, cylinder, sphere) and of robot bodies, and the generalised winding number that tells a
point inside a closed mesh (fcl's BVHs test surfaces only). Units: metres."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import trimesh

#: Facets around a cylinder; sag of the circumscribed polygon r (1/cos(pi/32) - 1) = 0.5 % of r.
DEFAULT_CYLINDER_SECTIONS = 32
#: Icosphere subdivisions for sphere obstacles (1280 facets).
DEFAULT_SPHERE_SUBDIVISIONS = 3
_MESH_SUFFIXES = (".stl", ".obj", ".glb", ".gltf", ".ply", ".off")


def load_mesh(path: str | Path) -> trimesh.Trimesh:
    """Load a closed triangle mesh (STL, OBJ, GLB/GLTF, PLY, OFF) as one ``trimesh.Trimesh``.

    Raises:
        FileNotFoundError: the file does not exist.
        ValueError: the file cannot be read as a mesh, or the mesh is not a closed volume (not watertight,
            inconsistent winding or non-positive volume).
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"mesh file not found: {path}")
    try:
        mesh = trimesh.load(str(path), force="mesh", process=True)
    except Exception as exc:  # trimesh raises many exception types for bad files
        raise ValueError(
            f"could not read mesh file {path} ({exc}); supported: {', '.join(_MESH_SUFFIXES)}"
        ) from exc
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise ValueError(f"mesh file {path} contains no triangles; supported: {', '.join(_MESH_SUFFIXES)}")
    check_volume(mesh, str(path))
    return mesh


def check_volume(mesh: trimesh.Trimesh, what: str) -> None:
    """Raise ``ValueError`` naming ``what`` unless ``mesh`` is a closed, consistently wound volume."""
    if not mesh.is_volume:
        raise ValueError(
            f"mesh {what} is not a closed volume (watertight={mesh.is_watertight}, "
            f"winding_consistent={mesh.is_winding_consistent}); collision needs a solid: close the holes "
            "(e.g. trimesh's mesh.fill_holes() or a repair tool such as MeshLab/Blender 3D-print toolbox), "
            "fix the normals (mesh.fix_normals()) and export again."
        )
    if not np.all(np.isfinite(mesh.vertices)):
        raise ValueError(f"mesh {what} has NaN or inf vertices")


def box_mesh(extents: Sequence[float]) -> trimesh.Trimesh:
    """Box centred at the origin with full edge lengths ``extents`` (m)."""
    return trimesh.creation.box(extents=np.asarray(extents, dtype=float))


def cylinder_mesh(radius: float, length: float, sections: int = DEFAULT_CYLINDER_SECTIONS) -> trimesh.Trimesh:
    """Circumscribed prism around the cylinder (axis z, centred): every side facet is tangent to it."""
    r_out = radius / math.cos(math.pi / sections)
    return trimesh.creation.cylinder(radius=r_out, height=length, sections=sections)


def sphere_mesh(radius: float, subdivisions: int = DEFAULT_SPHERE_SUBDIVISIONS) -> trimesh.Trimesh:
    """Circumscribed icosphere around the sphere (centred): the closest facet plane is at ``radius``."""
    unit = trimesh.creation.icosphere(subdivisions=subdivisions, radius=1.0)
    inscribed = float(np.min(np.einsum("ij,ij->i", unit.face_normals, unit.triangles[:, 0])))
    return trimesh.creation.icosphere(subdivisions=subdivisions, radius=radius / inscribed)


def tessellation_bound(
    radius: float,
    cylinder_sections: int = DEFAULT_CYLINDER_SECTIONS,
    sphere_subdivisions: int | None = None,
) -> float:
    """Largest gap (m) between a circumscribed tessellation and the true surface of a cylinder (its
    ``cylinder_sections``-gon, ``r (1/cos(pi/n) - 1)``) or, with ``sphere_subdivisions``, of a sphere (the
    icosphere's vertices stand ``r (1/inscribed - 1)`` out). Mesh-path distances of that body are smaller
    than the primitive ones by at most this, and never larger."""
    if sphere_subdivisions is None:
        return radius * (1.0 / math.cos(math.pi / cylinder_sections) - 1.0)
    unit = trimesh.creation.icosphere(subdivisions=sphere_subdivisions, radius=1.0)
    inscribed = float(np.min(np.einsum("ij,ij->i", unit.face_normals, unit.triangles[:, 0])))
    return radius * (1.0 / inscribed - 1.0)


def winding_inside(triangles: np.ndarray, p: np.ndarray) -> bool:
    """Generalised winding number of a closed mesh (F, 3, 3) around point p: inside iff ~1."""
    a, b, c = (triangles[:, i] - p for i in range(3))
    la, lb, lc = (np.linalg.norm(v, axis=1) for v in (a, b, c))
    det = np.einsum("ij,ij->i", a, np.cross(b, c))
    den = la * lb * lc + np.einsum("ij,ij->i", a, b) * lc + np.einsum("ij,ij->i", b, c) * la
    den += np.einsum("ij,ij->i", c, a) * lb
    w = np.sum(np.arctan2(det, den)) / (2.0 * np.pi)
    return bool(w > 0.5)
