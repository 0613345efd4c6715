"""Robot collision geometry: :class:`BodyShape` and the reading of a URDF's ``<collision>`` elements.

Owned by the collision package so that it never imports the dynamics: :class:`cfsr_gym.dynamics.RobotModel`
reads its bodies through :func:`body_shapes`, and the scene (:mod:`cfsr_gym.collision.scene`) takes them.
"""

from __future__ import annotations

import functools
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import trimesh

from cfsr_gym.collision.meshes import (
    DEFAULT_CYLINDER_SECTIONS,
    box_mesh,
    check_volume,
    cylinder_mesh,
    load_mesh,
    sphere_mesh,
)

#: Collision kinds of a robot body (:class:`BodyShape`).
BODY_KINDS = ("box", "cylinder", "sphere", "mesh")
#: ``RobotModel(collision_geometry=...)``: as the URDF declares it, or every primitive tessellated.
COLLISION_GEOMETRIES = ("urdf", "mesh")


@dataclass(frozen=True)
class BodyShape:
    """Collision geometry of one body, in the body's geometry frame (its first URDF ``<collision>`` origin).

    ``kind`` is ``"box"`` (``size`` = full edge lengths, 3), ``"cylinder"`` (``size`` = (radius,
    length), the axis is the geometry frame's z), ``"sphere"`` (``size`` = (radius,)) or ``"mesh"``
    (``mesh``: a closed ``trimesh.Trimesh`` in the geometry frame, scale applied; ``size`` = its
    bounding-box extents; ``source`` the file it came from, or what was tessellated).
    """

    name: str
    kind: str
    size: tuple[float, ...]
    mesh: object = field(default=None, compare=False, repr=False)
    source: str = ""

    @functools.cached_property
    def bounding_radius(self) -> float:
        """Radius (m) of a sphere about the geometry-frame origin that holds the body (computed once)."""
        if self.kind == "sphere":
            return float(self.size[0])
        if self.kind == "cylinder":
            return float(np.hypot(self.size[0], 0.5 * self.size[1]))
        if self.kind == "box":
            return float(0.5 * np.linalg.norm(self.size))
        return float(np.max(np.linalg.norm(self.mesh.vertices, axis=1)))

    def __post_init__(self) -> None:
        if self.kind not in BODY_KINDS:
            raise ValueError(
                f"body '{self.name}': unknown shape kind '{self.kind}' (use one of {BODY_KINDS})"
            )
        if self.kind == "mesh" and self.mesh is None:
            raise ValueError(f"body '{self.name}': a 'mesh' shape needs its mesh")


def urdf_mesh_files(path: Path) -> tuple[dict[str, list[Path]], str]:
    """(link name -> the collision mesh files its URDF declares, the URDF text with those paths made
    absolute); paths resolved (relative to the URDF's folder,
    ``package://`` and ``file://`` prefixes stripped). Raises naming the file and the link."""
    try:
        root = ET.parse(path).getroot()
    except (ET.ParseError, OSError) as exc:
        raise ValueError(f"could not read URDF {path}: {exc}") from exc
    out: dict[str, list[Path]] = {}
    for link in root.iter("link"):
        for mesh in link.findall("collision/geometry/mesh"):
            name = link.get("name", "?")
            fn = mesh.get("filename")
            if not fn:
                raise ValueError(f"URDF {path}: link '{name}' has a <mesh> without a filename")
            rel = fn.split("://", 1)[-1]
            cands = [Path(rel)] if Path(rel).is_absolute() else [path.parent / rel]
            if fn.startswith("package://"):  # package://<pkg>/<path>: look beside and above the URDF
                tail = Path(*Path(rel).parts[1:]) if len(Path(rel).parts) > 1 else Path(rel)
                cands += [d / tail for d in (path.parent, *path.parent.parents[:2])]
            found = next((c for c in cands if c.is_file()), None)
            if found is None:
                raise FileNotFoundError(
                    f"URDF {path}: collision mesh '{fn}' of link '{name}' not found (looked for "
                    f"{', '.join(str(c) for c in cands)}); give a path relative to the URDF's folder"
                )
            mesh.set("filename", str(found.resolve()))
            out.setdefault(name, []).append(found.resolve())
    return out, ET.tostring(root, encoding="unicode")


def _element_mesh(obj, link: str):
    """Mesh (trimesh, in the geometry object's own frame) of one pinocchio collision object."""
    g = obj.geometry
    kind = type(g).__name__
    if kind == "Box":
        return box_mesh(2 * np.asarray(g.halfSide))
    if kind == "Cylinder":
        return cylinder_mesh(float(g.radius), float(2 * g.halfLength))
    if kind == "Sphere":
        return sphere_mesh(float(g.radius))
    if obj.meshPath and obj.meshPath not in ("BOX", "CYLINDER", "SPHERE"):
        try:
            mesh = load_mesh(obj.meshPath)
        except ValueError as exc:
            raise ValueError(f"link '{link}': {exc}") from exc
        mesh = mesh.copy()
        mesh.apply_scale(np.asarray(obj.meshScale, dtype=float))
        check_volume(mesh, f"{obj.meshPath} (link '{link}', scaled)")
        return mesh
    raise ValueError(
        f"link '{link}': unsupported collision geometry {kind} (use box, cylinder, sphere or mesh)"
    )


def _primitive_shape(obj, link: str) -> BodyShape | None:
    g = obj.geometry
    kind = type(g).__name__
    if kind == "Box":
        return BodyShape(link, "box", tuple(float(x) for x in 2 * g.halfSide))
    if kind == "Cylinder":
        return BodyShape(link, "cylinder", (float(g.radius), float(2 * g.halfLength)))
    if kind == "Sphere":
        return BodyShape(link, "sphere", (float(g.radius),))
    return None


def _mesh_shape(link: str, mesh, source: str) -> BodyShape:
    ext = tuple(float(x) for x in mesh.bounds[1] - mesh.bounds[0])
    return BodyShape(link, "mesh", ext, mesh=mesh, source=source)


def body_shapes(geom_model, collision_geometry: str = "urdf") -> tuple[dict[str, BodyShape], dict[str, int]]:
    """(link name -> :class:`BodyShape`, link name -> index of its first geometry object) from a Pinocchio
    collision ``GeometryModel`` (pinocchio names a link's elements ``"<link>_<k>"``): one body per link
    with collision geometry, in the geometry frame of its first element; a single primitive stays one
    (unless ``collision_geometry="mesh"``), anything else becomes one mesh of the union of the elements."""
    shapes: dict[str, BodyShape] = {}
    index: dict[str, int] = {}
    elements: dict[str, list[int]] = {}
    for gi, obj in enumerate(geom_model.geometryObjects):
        elements.setdefault(obj.name.rsplit("_", 1)[0], []).append(gi)
    for name, idx in elements.items():
        objs = [geom_model.geometryObjects[i] for i in idx]
        shape = _primitive_shape(objs[0], name) if len(objs) == 1 else None
        if shape is None or collision_geometry == "mesh":
            first = objs[0].placement
            parts = []
            for o in objs:
                m = _element_mesh(o, name).copy()
                m.apply_transform((first.inverse() * o.placement).homogeneous)
                parts.append(m)
            mesh = parts[0] if len(parts) == 1 else trimesh.util.concatenate(parts)
            sources = [o.meshPath if o.meshPath not in ("BOX", "CYLINDER", "SPHERE") else "" for o in objs]
            shape = _mesh_shape(name, mesh, ", ".join(s for s in sources if s) or "tessellated primitive")
        shapes[name] = shape
        index[name] = idx[0]
    return shapes, index


def body_mesh(shape: BodyShape, cylinder_sections: int = DEFAULT_CYLINDER_SECTIONS) -> trimesh.Trimesh:
    """Mesh of one robot body in its geometry frame (circumscribed for cylinders and spheres)."""
    if shape.kind == "box":
        return box_mesh(shape.size)
    if shape.kind == "cylinder":
        return cylinder_mesh(shape.size[0], shape.size[1], cylinder_sections)
    if shape.kind == "sphere":
        return sphere_mesh(shape.size[0])
    if shape.kind == "mesh":
        return shape.mesh
    raise ValueError(
        f"body '{shape.name}': unknown shape kind '{shape.kind}' (use box, cylinder, sphere, mesh)"
    )


__all__ = ["BODY_KINDS", "COLLISION_GEOMETRIES", "BodyShape", "body_mesh", "body_shapes", "urdf_mesh_files"]
