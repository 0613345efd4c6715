"""The collision scene: robot bodies, the target and obstacles as fcl objects, with the collision and
distance queries of :mod:`cfsr_gym.collision` (its docstring states the semantics)."""

from __future__ import annotations

import copy
import math
import os
from collections.abc import Iterable, Mapping, Sequence

import coal
import fcl
import numpy as np
import trimesh

from cfsr_gym.collision.meshes import DEFAULT_CYLINDER_SECTIONS, winding_inside
from cfsr_gym.collision.obstacles import (
    BoxObstacle,
    MeshObstacle,
    Obstacle,
    SphereObstacle,
    _vec,
    default_target,
)
from cfsr_gym.collision.report import CollisionReport, DistanceReport
from cfsr_gym.collision.shapes import BodyShape, body_mesh
from cfsr_gym.params import ScenarioParams
from cfsr_gym.util import row_norm

try:  # the compiled broad phase (cfsr_gym/_ext/fastloop.cpp); the numpy code below is the reference
    import pinocchio as _pin  # noqa: F401  (loads libpinocchio_default.so, which _fastloop links)

    from cfsr_gym._fastloop import SceneBounds as _SceneBounds
except ImportError:  # pragma: no cover - extension not built
    _SceneBounds = None
try:  # the compiled exact distances of primitive scenes (cfsr_gym/_ext/geometry.cpp, on coal; the
    # ``import coal`` above loads libcoal.so, which _geometry links)
    from cfsr_gym._geometry import PrimitiveDistances as _PrimitiveDistances
except ImportError:  # pragma: no cover - extension not built
    _PrimitiveDistances = None

#: Shape codes of the compiled distances (geometry.cpp ``Kind``).
_COMPILED_KINDS = {"box": 0, "cylinder": 1, "sphere": 2}
#: coal's GJK tolerance of every primitive-primitive distance (both paths): the 1e-9 m agreement with an
#: independent minimisation (tests/test_geometry.py) needs it well below coal's default 1e-6.
GJK_TOLERANCE = 1e-12


def _coal_shape(kind: str, size: Sequence[float]):
    """coal's primitive (box: full extents; cylinder: (radius, length) along z; sphere: (radius,))."""
    if kind == "box":
        return coal.Box(*(float(v) for v in size))
    if kind == "cylinder":
        return coal.Cylinder(float(size[0]), float(size[1]))
    if kind == "sphere":
        return coal.Sphere(float(size[0]))
    return None


def _coal_tf(t: np.ndarray):
    return coal.Transform3s(np.ascontiguousarray(t[:3, :3]), np.ascontiguousarray(t[:3, 3]))


def _coal_request() -> coal.DistanceRequest:
    req = coal.DistanceRequest()  # coal always computes the nearest points
    req.gjk_tolerance = GJK_TOLERANCE
    req.abs_err = 0.0
    req.rel_err = 0.0
    return req


#: Why primitive pairs are measured with coal and not python-fcl (docs/design.md §5): python-fcl 0.7's
#: cylinder distances are off by up to 1e-4 m against boxes and, for nearly parallel cylinders (an arm's
#: links), by up to 2 cm (measured against a constrained minimisation; coal agrees with it within 1e-10).
#: python-fcl stays for the meshes (BVHs) and for the boolean collision tests.
_COAL_REQUEST = _coal_request()

#: Default radius (m) around the grasp point r_ef inside which the EE may touch the target (our choice:
#: slightly more than the 0.04 m link radius, so a flat EE face centred on r_ef counts as a grasp).
DEFAULT_GRASP_RADIUS = 0.05
#: Name of the paper robot's end-effector body (its tip is the EE point); :meth:`CollisionScene.from_robot`
#: and the env take the robot model's own (``RobotModel.ee_body``).
DEFAULT_EE_BODY = "link5"
#: Most contacts fcl reports for the EE-target pair when testing the grasp exemption.
_GRASP_MAX_CONTACTS = 1000


def adjacent_body_pairs(robot) -> set[tuple[str, str]]:
    """Pairs of bodies that are neighbours in the kinematic chain of a ``RobotModel``.

    Two bodies are adjacent when one's joint is the first geometry-carrying ancestor of the other's
    (joints without geometry, e.g. the massless wrist between link4 and link5, are skipped), and any two
    bodies on the same joint are (rigidly attached through fixed joints: a mounted arm's root link on the
    base, a hand and its locked fingers on the last link), since their contact is the structure itself.
    """
    joint_body = {j: name for name, j in robot.body_joint.items()}
    pairs = set()
    names = list(robot.body_joint)
    for i, a in enumerate(names):
        for b in names[i + 1 :]:
            if robot.body_joint[a] == robot.body_joint[b]:
                pairs.add((a, b))
    for name, j in robot.body_joint.items():
        p = robot.model.parents[j]
        while p > 0 and p not in joint_body:
            p = robot.model.parents[p]
        if p in joint_body:
            pairs.add((joint_body[p], name))
    return pairs


def _bvh(mesh: trimesh.Trimesh) -> fcl.BVHModel:
    geom = fcl.BVHModel()
    geom.beginModel(len(mesh.vertices), len(mesh.faces))
    geom.addSubModel(np.asarray(mesh.vertices, dtype=float), np.asarray(mesh.faces, dtype=np.int64))
    geom.endModel()
    return geom


#: What a deep copy of a scene shares with its source besides the fcl BVHs (which ``__deepcopy__`` hands to
#: ``_build_fcl``): the meshes, which like the BVHs nothing changes once built. python-fcl 0.7's
#: ``CollisionObject`` holds a Python reference to its geometry and its dealloc frees only the object, never
#: the geometry (the geometry's own dealloc does, at its last reference), so several objects may stand on one
#: geometry, each with its own placement; a python-fcl that ran the C++ object's destructor instead would
#: free a shared BVH early (the pin is <0.8).
_SHARED = ("body_meshes", "object_meshes", "_body_tris", "_obj_tris")


def _fcl_primitive(kind: str, size: Sequence[float], placement: np.ndarray) -> fcl.CollisionObject:
    """Exact fcl primitive (box: full extents; cylinder: (radius, length) along z; sphere: (radius,))."""
    if kind == "box":
        geom = fcl.Box(*(float(v) for v in size))
    elif kind == "cylinder":
        geom = fcl.Cylinder(float(size[0]), float(size[1]))
    elif kind == "sphere":
        geom = fcl.Sphere(float(size[0]))
    else:
        raise ValueError(f"unknown primitive kind '{kind}' (use 'box', 'cylinder' or 'sphere')")
    obj = fcl.CollisionObject(geom, fcl.Transform())
    obj.setRotation(placement[:3, :3])
    obj.setTranslation(placement[:3, 3])
    return obj


def _primitive_spec(o) -> tuple[str, tuple[float, ...], np.ndarray] | None:
    t = np.eye(4)
    t[:3, 3] = o.center_point if not isinstance(o, MeshObstacle) else 0.0
    if isinstance(o, SphereObstacle):
        return "sphere", (o.radius,), t
    if isinstance(o, BoxObstacle):
        if o.rotation is not None:
            t[:3, :3] = o.rotation
        return "box", o.extents, t
    return None


#: AABB overlap slack of the broad phase (m).
_EPS = 1e-9
#: ``CFSR_FAST=0`` (cfsr_gym.simulation.FAST_ENV) also keeps new scenes on the numpy broad phase.
_FAST_ENV = "CFSR_FAST"


def _aabb_distance(lo1, hi1, lo2, hi2) -> np.ndarray:
    gap = np.maximum(np.maximum(lo1 - hi2, lo2 - hi1), 0.0)
    return np.sqrt(np.sum(gap * gap, axis=-1))


class CollisionScene:
    """Robot bodies, the target and obstacles as fcl objects, with collision and distance queries.

    Args:
        robot_shapes: body name -> :class:`~cfsr_gym.collision.shapes.BodyShape` (``RobotModel.body_shapes``).
        target: the target object (its contact with ``ee_body`` near ``grasp_point`` is the goal), or None.
        obstacles: further objects; every contact with them is a collision.
        excluded_pairs: robot-body pairs never tested for self-collision (the adjacent links).
        grasp_point: r_ef in W (m); None = no exemption (every target contact is a collision).
        grasp_radius: radius (m) around ``grasp_point`` within which all EE-target contacts must lie.
        ee_body: name of the end-effector body (default: the paper robot's ``"link5"``; pass
            ``RobotModel.ee_body`` for another arm, as :meth:`from_robot` does). A name that is not a
            robot body is a ``ValueError``.
        tool_bodies: the bodies whose target contact within ``grasp_radius`` of the grasp point is the grasp
            (default: ``ee_body`` alone; :meth:`from_robot` passes ``RobotModel.tool_bodies``, every body
            on the EE's joint).
        margin: exact distances are computed only for pairs whose lower bound is below this (m).
        cylinder_sections: facets of the cylinder meshes.
        primitive_objects: query sphere/box objects as exact fcl primitives (default); False uses their
            meshes (``collision_geometry="mesh"``: meshes everywhere).
    """

    def __init__(
        self,
        robot_shapes: Mapping[str, BodyShape],
        target: Obstacle | None = None,
        obstacles: Sequence[Obstacle] = (),
        *,
        excluded_pairs: Iterable[tuple[str, str]] = (),
        grasp_point: Sequence[float] | None = None,
        grasp_radius: float = DEFAULT_GRASP_RADIUS,
        ee_body: str = DEFAULT_EE_BODY,
        tool_bodies: Sequence[str] | None = None,
        margin: float = 0.2,
        cylinder_sections: int = DEFAULT_CYLINDER_SECTIONS,
        primitive_objects: bool = True,
    ) -> None:
        self.robot_shapes = dict(robot_shapes)
        self.body_names: tuple[str, ...] = tuple(self.robot_shapes)
        if not self.body_names:
            raise ValueError("CollisionScene needs at least one robot body")
        self.target = target
        self.obstacles: tuple[Obstacle, ...] = tuple(obstacles)
        objs = ([target] if target is not None else []) + list(self.obstacles)
        self.object_names: tuple[str, ...] = tuple(o.name for o in objs)
        self.obstacle_names: tuple[str, ...] = tuple(o.name for o in self.obstacles)
        names = list(self.body_names) + list(self.object_names)
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ValueError(f"names must be unique across robot bodies and objects; repeated: {dup}")
        self.excluded_pairs = {frozenset(p) for p in excluded_pairs}
        for p in self.excluded_pairs:
            if not p <= set(self.body_names):
                raise ValueError(f"excluded pair {sorted(p)} names unknown bodies; bodies: {self.body_names}")
        self.grasp_point = (
            None if grasp_point is None else np.array(_vec("CollisionScene", "grasp_point", grasp_point))
        )
        if not (np.isfinite(grasp_radius) and grasp_radius > 0):
            raise ValueError(f"grasp_radius must be finite and > 0 (m), got {grasp_radius!r}")
        self.grasp_radius = float(grasp_radius)
        if not margin >= 0:  # inf allowed: every distance exact
            raise ValueError(f"margin must be >= 0 (m), got {margin!r}")
        self.margin = float(margin)
        self.ee_body = ee_body
        self.cylinder_sections = int(cylinder_sections)
        if self.cylinder_sections < 3:
            raise ValueError(f"cylinder_sections must be >= 3, got {cylinder_sections}")
        if ee_body is not None and ee_body not in self.body_names and ee_body != DEFAULT_EE_BODY:
            raise ValueError(f"ee_body {ee_body!r} is not a robot body; bodies: {self.body_names}")
        self._ee_index = self.body_names.index(ee_body) if ee_body in self.body_names else None
        tools = (ee_body,) if tool_bodies is None else tuple(tool_bodies)
        unknown = [b for b in tools if b is not None and b not in self.body_names and b != DEFAULT_EE_BODY]
        if unknown:
            raise ValueError(f"tool_bodies {unknown} are not robot bodies; bodies: {self.body_names}")
        #: Rows of the bodies whose contact with the target near the grasp point is the grasp (the tool).
        self._tool_indices = frozenset(self.body_names.index(b) for b in tools if b in self.body_names)
        self._target_index = 0 if target is not None else None
        # Meshes (picklable) and derived constants.
        self.body_meshes = [body_mesh(self.robot_shapes[n], self.cylinder_sections) for n in self.body_names]
        self.object_meshes = [o.world_mesh() for o in objs]
        self._body_tris = [np.asarray(m.triangles) for m in self.body_meshes]
        self._body_v0 = np.array([m.vertices[0] for m in self.body_meshes])
        self._body_radius = np.array([np.max(np.linalg.norm(m.vertices, axis=1)) for m in self.body_meshes])
        kinds = [self.robot_shapes[n].kind for n in self.body_names]
        self._is_cyl = np.array([k == "cylinder" for k in kinds])
        self._is_mesh = [k == "mesh" for k in kinds]
        self._half = np.array(
            [np.abs(m.vertices).max(axis=0) for m in self.body_meshes]
        )  # box half extents; for cylinders (r_out, r_out, L/2)
        self._obj_tris = [np.asarray(m.triangles) for m in self.object_meshes]
        self._obj_lo = np.array([m.bounds[0] for m in self.object_meshes]).reshape(-1, 3)
        self._obj_hi = np.array([m.bounds[1] for m in self.object_meshes]).reshape(-1, 3)
        self._obj_center = 0.5 * (self._obj_lo + self._obj_hi)
        self._obj_radius = np.array(
            [
                np.max(np.linalg.norm(m.vertices - c, axis=1))
                for m, c in zip(self.object_meshes, self._obj_center, strict=True)
            ]
        )
        self._obj_v0 = np.array([m.vertices[0] for m in self.object_meshes]).reshape(-1, 3)
        self._obj_prim_specs = [_primitive_spec(o) if primitive_objects else None for o in objs]
        self._obj_centers = np.array([o.center_point for o in objs]).reshape(-1, 3)
        nb = len(self.body_names)
        self._self_pairs = np.array(
            [
                (i, j)
                for i in range(nb)
                for j in range(i + 1, nb)
                if frozenset((self.body_names[i], self.body_names[j])) not in self.excluded_pairs
            ],
            dtype=int,
        ).reshape(-1, 2)
        self._pairs_list = [tuple(p) for p in self._self_pairs.tolist()]
        self._T = np.tile(np.eye(4), (nb, 1, 1))
        self._build_fcl()
        self._update_bounds()

    @classmethod
    def from_robot(
        cls,
        robot,
        scenario: ScenarioParams | None = None,
        obstacles: Sequence[Obstacle] = (),
        **kwargs,
    ) -> CollisionScene:
        """Scene for a ``RobotModel``: adjacent links excluded, its EE body, the scenario's target, r_ef and
        d_sphere."""
        sc = scenario or ScenarioParams()
        kwargs.setdefault("ee_body", getattr(robot, "ee_body", DEFAULT_EE_BODY))
        kwargs.setdefault("tool_bodies", getattr(robot, "tool_bodies", None))
        kwargs.setdefault("grasp_point", tuple(sc.grasp_point))
        kwargs.setdefault("margin", float(sc.d_sphere))
        kwargs.setdefault("primitive_objects", getattr(robot, "collision_geometry", "urdf") != "mesh")
        return cls(
            robot.body_shapes,
            default_target(sc),
            obstacles,
            excluded_pairs=adjacent_body_pairs(robot),
            **kwargs,
        )

    # -------------------------------------------------------------------------------- state
    def _build_fcl(self, body_bvh: list | None = None, obj_bvh: list | None = None) -> None:
        """The fcl objects, on the given BVHs of the body and object meshes (built here when None)."""
        self._body_bvh = [_bvh(m) for m in self.body_meshes] if body_bvh is None else body_bvh
        self._obj_bvh = [_bvh(m) for m in self.object_meshes] if obj_bvh is None else obj_bvh
        self._body_objs = [fcl.CollisionObject(g, fcl.Transform()) for g in self._body_bvh]
        # A mesh body's "primitive" is its BVH (self-collision and primitive-object queries use it).
        self._body_prims = [
            self._body_objs[i] if sh.kind == "mesh" else _fcl_primitive(sh.kind, sh.size, t)
            for i, (sh, t) in enumerate(zip(self.robot_shapes.values(), self._T, strict=True))
        ]
        self._mesh_dirty = np.ones(len(self.body_names), dtype=bool)
        self._prim_dirty = [False] * len(self.body_names)
        self._bounds = None
        if _SceneBounds is not None and os.environ.get(_FAST_ENV, "1") != "0":
            self._bounds = _SceneBounds(
                self._half,
                self._is_cyl.astype(float),
                self._body_radius,
                self._obj_lo,
                self._obj_hi,
                self._obj_center,
                self._obj_radius.astype(float),
                self._self_pairs.astype(np.int64).reshape(-1, 2),
                _EPS,
            )
        self._obj_prims = [None if spec is None else _fcl_primitive(*spec) for spec in self._obj_prim_specs]
        self._obj_objs = [fcl.CollisionObject(g, fcl.Transform()) for g in self._obj_bvh]
        self._coal_bodies = [_coal_shape(sh.kind, sh.size) for sh in self.robot_shapes.values()]
        self._coal_objs = [None if spec is None else _coal_shape(*spec[:2]) for spec in self._obj_prim_specs]
        self._coal_obj_tf = [None if spec is None else _coal_tf(spec[2]) for spec in self._obj_prim_specs]
        self._compiled = self._compiled_distances() if self._bounds is not None else None
        self._mesh_cols = np.array([k for k, o in enumerate(self._obj_prims) if o is None], dtype=int)

    def _compiled_distances(self):
        """The compiled exact distances (coal) when every robot body is a box, cylinder or sphere; mesh
        objects are flagged and stay on the Python path. None without the extension or with mesh bodies."""
        kinds = [self.robot_shapes[n].kind for n in self.body_names]
        if _PrimitiveDistances is None or any(k not in _COMPILED_KINDS for k in kinds):
            return None
        size = np.zeros((len(kinds), 3))
        for i, n in enumerate(self.body_names):
            sz = self.robot_shapes[n].size
            size[i, : len(sz)] = sz
        no = len(self.object_names)
        obj_kind, obj_size, obj_T = [3] * no, np.zeros((no, 3)), np.tile(np.eye(4).ravel(), (no, 1))
        for k, spec in enumerate(self._obj_prim_specs):
            if spec is not None:
                obj_kind[k] = _COMPILED_KINDS[spec[0]]
                obj_size[k, : len(spec[1])] = spec[1]
                obj_T[k] = np.asarray(spec[2], dtype=float).ravel()
        return _PrimitiveDistances(
            [_COMPILED_KINDS[k] for k in kinds],
            size,
            obj_kind,
            obj_size,
            obj_T,
            self._self_pairs.astype(np.int64).reshape(-1, 2),
            self.margin,
            GJK_TOLERANCE,
        )

    def _mesh(self, i: int) -> fcl.CollisionObject:
        """BVH object of body i, moved to the current placement only when a mesh query needs it."""
        obj = self._body_objs[i]
        if self._mesh_dirty[i]:
            obj.setRotation(self._T[i, :3, :3])
            obj.setTranslation(self._T[i, :3, 3])
            self._mesh_dirty[i] = False
        return obj

    def _prim(self, i: int) -> fcl.CollisionObject:
        """Primitive object of body i, moved to the current placement only when a query needs it."""
        if self._prim_dirty[i]:
            self._move(i)
        return self._body_prims[i]

    def _move(self, i: int) -> None:
        obj = self._body_prims[i]
        obj.setRotation(self._T[i, :3, :3])
        obj.setTranslation(self._T[i, :3, 3])
        self._mesh_dirty[i] = True
        self._prim_dirty[i] = False

    def __getstate__(self) -> dict:
        # fcl objects do not pickle; everything else (meshes, specs, placements) does.
        drop = (
            "_body_bvh",
            "_obj_bvh",
            "_body_prims",
            "_body_objs",
            "_obj_prims",
            "_obj_objs",
            "_mesh_dirty",
            "_prim_dirty",
            "_bounds",
            "_compiled",
            "_coal_bodies",
            "_coal_objs",
            "_coal_obj_tf",
            "_mesh_cols",
        )
        return {k: v for k, v in self.__dict__.items() if k not in drop}

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._T = np.array(self._T)
        self._build_fcl()

    def __deepcopy__(self, memo: dict) -> CollisionScene:
        """A scene that moves on its own (placements, bounds and fcl objects its own) on the source's meshes
        and BVHs (:data:`_SHARED`): a planning view's copy without rebuilding the BVHs, which were 7 of the
        9 ms a copy took (the queries are the same; tested)."""
        new = type(self).__new__(type(self))
        memo[id(self)] = new
        for k, v in self.__getstate__().items():
            new.__dict__[k] = v if k in _SHARED else copy.deepcopy(v, memo)
        new._build_fcl(self._body_bvh, self._obj_bvh)
        return new

    @property
    def object_radius(self) -> np.ndarray:
        """(n_objects,) radius of each object's bounding sphere about its AABB centre (m), in
        :attr:`object_names` order (read-only)."""
        view = self._obj_radius.view()
        view.flags.writeable = False
        return view

    def update(self, placements: Mapping[str, np.ndarray]) -> None:
        """Move the robot bodies to the given 4×4 world placements of their geometry frames (in place)."""
        for i, name in enumerate(self.body_names):
            try:
                t = placements[name]
            except KeyError:
                raise KeyError(f"placements lack body '{name}'; expected all of {self.body_names}") from None
            self._T[i] = t
            self._move(i)
        if not np.all(np.isfinite(self._T)):
            raise ValueError("placements contain NaN or inf")
        self._update_bounds()

    def update_array(self, placements: np.ndarray) -> None:
        """:meth:`update` from an (n_bodies, 4, 4) array in :attr:`body_names` order (the env's hot path).

        The fcl objects are moved lazily, when a query needs them.
        """
        t = np.asarray(placements, dtype=float)
        if t.shape != self._T.shape:
            raise ValueError(f"placements must have shape {self._T.shape}, got {t.shape}")
        if self._bounds is not None:
            out = self._bounds.bounds(t.reshape(len(t), 16))
            if out is None:
                raise ValueError("placements contain NaN or inf")
        elif not np.isfinite(t).all():
            raise ValueError("placements contain NaN or inf")
        self._T[:] = t
        self._prim_dirty = [True] * len(self.body_names)
        self._mesh_dirty[:] = True
        if self._bounds is not None:
            self._lo, self._hi, *pre = out
            self._pre = tuple(pre)
        else:
            self._update_bounds()

    def _update_bounds(self) -> None:
        """Body AABBs, and (compiled) the broad-phase masks and distance bounds of check/distances."""
        if self._bounds is not None:
            self._lo, self._hi, *pre = self._bounds.bounds(self._T.reshape(len(self._T), 16))
            self._pre = tuple(pre)
        else:
            self._lo, self._hi = self._body_aabbs(self._T)
            self._pre = None

    def _body_aabbs(self, T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World AABBs of the body meshes for placements T (..., n_bodies, 4, 4)."""
        rot = T[..., :3, :3]
        half = np.einsum("...ij,...j->...i", np.abs(rot), self._half)
        if self._is_cyl.any():
            # Exact AABB of a disc-swept cylinder: r sqrt(1 - a_i^2) + L/2 |a_i| (a = axis in W).
            axis = rot[..., :, 2]
            r = self._half[:, 0][:, None]
            h = self._half[:, 2][:, None]
            cyl = r * np.sqrt(np.clip(1.0 - axis * axis, 0.0, None)) + h * np.abs(axis)
            half = np.where(self._is_cyl[:, None], np.minimum(half, cyl), half)
        c = T[..., :3, 3]
        return c - half, c + half

    # -------------------------------------------------------------------------------- collision
    def _nested_in_mesh(self, i: int, k: int) -> bool:
        """Body i wholly inside mesh object k, or k wholly inside body i (BVHs test surfaces only)."""
        lo, hi, olo, ohi = self._lo[i], self._hi[i], self._obj_lo[k], self._obj_hi[k]
        t = self._T[i]
        if np.all(lo >= olo) and np.all(hi <= ohi):
            p = t[:3, :3] @ self._body_v0[i] + t[:3, 3]
            if winding_inside(self._obj_tris[k], p):
                return True
        if np.all(olo >= lo) and np.all(ohi <= hi):
            p = t[:3, :3].T @ (self._obj_v0[k] - t[:3, 3])
            if winding_inside(self._body_tris[i], p):
                return True
        return False

    def _object_in_body(self, i: int, k: int) -> bool:
        """Primitive object k's centre inside mesh body i (a BVH-primitive test sees surfaces only)."""
        t = self._T[i]
        return winding_inside(self._body_tris[i], t[:3, :3].T @ (self._obj_centers[k] - t[:3, 3]))

    def _touches(self, i: int, k: int) -> bool:
        """Body i touches or overlaps object k (exact primitives, or meshes plus the nesting test)."""
        prim = self._obj_prims[k]
        if prim is not None:
            hit = fcl.collide(self._prim(i), prim, fcl.CollisionRequest(), fcl.CollisionResult()) > 0
            return hit or (self._is_mesh[i] and self._object_in_body(i, k))
        hit = fcl.collide(self._mesh(i), self._obj_objs[k], fcl.CollisionRequest(), fcl.CollisionResult()) > 0
        return hit or self._nested_in_mesh(i, k)

    def _grasp_only(self, i: int, k: int) -> bool:
        """All contacts of body i with object k within ``grasp_radius`` of the grasp point (given contact)."""
        req = fcl.CollisionRequest(num_max_contacts=_GRASP_MAX_CONTACTS, enable_contact=True)
        res = fcl.CollisionResult()
        if fcl.collide(self._mesh(i), self._obj_objs[k], req, res) == 0:
            return False  # contact without surface crossing: the EE is buried in the target
        if len(res.contacts) >= _GRASP_MAX_CONTACTS:
            return False  # unseen contacts may lie outside the ball: be conservative
        pos = np.array([c.pos for c in res.contacts])
        depth = np.array([c.penetration_depth for c in res.contacts])
        # fcl's triangle-triangle contacts now and then report a vertex of a large target triangle (e.g. the
        # cube's corner, 25 cm away) as the position: a point off body i's bounding sphere is no contact of
        # it and is dropped; with no contact left the test stays conservative.
        on_body = np.linalg.norm(pos - self._T[i, :3, 3], axis=1) <= self._body_radius[i] + depth + 1e-3
        if not on_body.any():
            return False
        return bool(np.all(np.linalg.norm(pos[on_body] - self.grasp_point, axis=1) <= self.grasp_radius))

    def check(self) -> CollisionReport:
        """Boolean collision of the current placements (see the module docstring for the semantics)."""
        pairs: list[tuple[str, str]] = []
        grasp = False
        eps = _EPS
        # Broad phase: AABB overlap, vectorised over all body-object and self pairs.
        if self._pre is not None:
            overlap = self._pre[0]
            if not overlap.any() and not (len(self._self_pairs) and self._pre[2].any()):
                return CollisionReport(is_collision=False, pairs=[], grasp_contact=False)  # nothing near
        else:
            overlap = np.all(
                (self._lo[:, None] <= self._obj_hi[None] + eps)
                & (self._obj_lo[None] <= self._hi[:, None] + eps),
                axis=2,
            )
        for i, k in zip(*np.nonzero(overlap), strict=True) if overlap.any() else ():
            if not self._touches(i, k):
                continue
            if i in self._tool_indices and k == self._target_index and self.grasp_point is not None:
                if self._grasp_only(i, k):
                    grasp = True
                    continue
            pairs.append((self.body_names[i], self.object_names[k]))
        if len(self._self_pairs):
            if self._pre is not None:
                ov = self._pre[2]
            else:
                a, b = self._self_pairs[:, 0], self._self_pairs[:, 1]
                ov = np.all((self._lo[a] <= self._hi[b] + eps) & (self._lo[b] <= self._hi[a] + eps), axis=1)
            for n in np.flatnonzero(ov).tolist():
                i, j = self._pairs_list[n]
                # Convex primitives: fcl's GJK/EPA test is volumetric, nesting included.
                if fcl.collide(self._prim(i), self._prim(j), fcl.CollisionRequest(), fcl.CollisionResult()):
                    pairs.append((self.body_names[i], self.body_names[j]))
        return CollisionReport(is_collision=bool(pairs), pairs=pairs, grasp_contact=grasp)

    # -------------------------------------------------------------------------------- distance
    def _lower_bounds(self, T: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        """Lower bound (..., n_bodies, n_objects) of the surface distances: max(sphere, AABB) distance."""
        c = T[..., :3, 3]
        d_center = row_norm(c[..., :, None, :] - self._obj_center)
        sphere = d_center - self._body_radius[:, None] - self._obj_radius[None, :]
        box = _aabb_distance(lo[..., :, None, :], hi[..., :, None, :], self._obj_lo, self._obj_hi)
        return np.maximum(np.maximum(sphere, box), 0.0)

    def _coal_pair(self, i: int, k: int) -> tuple[float, np.ndarray | None, np.ndarray | None]:
        """Primitive body i against primitive object k (coal: compiled where built, else its bindings)."""
        if self._compiled is not None:
            d, pa, pb = self._compiled.pair_points(i, k, self._T[i].reshape(16))
            return float(d), pa, pb
        res = coal.DistanceResult()
        d = coal.distance(
            self._coal_bodies[i],
            _coal_tf(self._T[i]),
            self._coal_objs[k],
            self._coal_obj_tf[k],
            _COAL_REQUEST,
            res,
        )
        if d <= 0:
            return 0.0, None, None
        return float(d), res.getNearestPoint1().copy(), res.getNearestPoint2().copy()

    def _exact(self, i: int, k: int) -> tuple[float, np.ndarray | None, np.ndarray | None]:
        if self._coal_bodies[i] is not None and self._coal_objs[k] is not None:
            return self._coal_pair(i, k)
        res = fcl.DistanceResult()
        req = fcl.DistanceRequest(enable_nearest_points=True)
        prim = self._obj_prims[k]
        if prim is not None:
            d = fcl.distance(self._prim(i), prim, req, res)
            if d > 0 and self._is_mesh[i] and self._object_in_body(i, k):
                d = 0.0
        else:
            d = fcl.distance(self._mesh(i), self._obj_objs[k], req, res)
            if d > 0 and self._nested_in_mesh(i, k):
                d = 0.0
        if d <= 0:
            return 0.0, None, None
        return float(d), res.nearest_points[0], res.nearest_points[1]

    def distances(self) -> DistanceReport:
        """Body-object surface distances of the current placements (exact within ``margin``)."""
        nb, no = len(self.body_names), len(self.object_names)
        if self._compiled is not None and self._pre is not None:
            dist, p_body, p_obj, exact = self._compiled.distances(self._T.reshape(nb, 16), self._pre[1])
            mesh_cols = self._mesh_cols
            # the mesh objects' exact pairs (the compiled call left them at their bound): python-fcl
            for i, c in zip(*np.nonzero(exact[:, mesh_cols]), strict=True) if len(mesh_cols) else ():
                k = int(mesh_cols[c])
                d, pa, pb = self._exact(i, k)
                dist[i, k] = d
                if pa is not None:
                    p_body[i, k], p_obj[i, k] = pa, pb
            return self._report(dist, p_body, p_obj, exact)
        if self._pre is not None:
            dist = self._pre[1].copy()
        else:
            dist = self._lower_bounds(self._T, self._lo, self._hi)
        exact = dist < self.margin
        p_body = np.full((nb, no, 3), np.nan)
        p_obj = np.full((nb, no, 3), np.nan)
        for i, k in zip(*np.nonzero(exact), strict=True):
            d, pa, pb = self._exact(i, k)
            dist[i, k] = d
            if pa is not None:
                p_body[i, k], p_obj[i, k] = pa, pb
        return self._report(dist, p_body, p_obj, exact)

    def _report(self, dist, p_body, p_obj, exact) -> DistanceReport:
        return DistanceReport(
            body_names=self.body_names,
            object_names=self.object_names,
            distance=dist,
            nearest_points_body=p_body,
            nearest_points_object=p_obj,
            exact=exact,
            target_column=self._target_index,
            ee_row=self._ee_index,
        )

    def self_distances(self) -> np.ndarray:
        """(n_bodies,) minimum surface distance of each robot body to every other body it may collide
        with (all but the excluded, adjacent ones), in m; 0 on overlap; exact (fcl, convex primitives)
        where the bounding-sphere bound is below ``margin``, that bound elsewhere; inf for a body
        without such a partner."""
        nb = len(self.body_names)
        if not len(self._self_pairs):
            return np.full(nb, np.inf)
        if self._compiled is not None and self._pre is not None:
            return self._compiled.self_distances(self._T.reshape(nb, 16), self._pre[3])
        if self._pre is not None:
            d = self._pre[3].tolist()
        else:
            a, b = self._self_pairs[:, 0], self._self_pairs[:, 1]
            c = self._T[:, :3, 3]
            dd = np.linalg.norm(c[a] - c[b], axis=1) - self._body_radius[a] - self._body_radius[b]
            dd = np.maximum(
                dd, np.max(np.maximum(self._lo[a] - self._hi[b], self._lo[b] - self._hi[a]), axis=1)
            )
            d = np.maximum(dd, 0.0).tolist()
        req = fcl.DistanceRequest()
        margin = self.margin
        best = [math.inf] * nb
        shapes, tfs = self._coal_bodies, {}
        for x, (i, j) in zip(d, self._pairs_list, strict=True):
            if x < margin:
                if shapes[i] is not None and shapes[j] is not None:  # two primitives: coal
                    for b in (i, j):  # each body's transform once per call
                        if b not in tfs:
                            tfs[b] = _coal_tf(self._T[b])
                    x = coal.distance(
                        shapes[i], tfs[i], shapes[j], tfs[j], _COAL_REQUEST, coal.DistanceResult()
                    )
                else:
                    # fcl.distance returns the pair's own distance; the -inf result object only stops it
                    # from converting nearest points and geometries into Python objects nobody reads here.
                    x = fcl.distance(self._prim(i), self._prim(j), req, fcl.DistanceResult(-math.inf))
                x = max(float(x), 0.0)
            if x < best[i]:  # the minimum over each body's pairs (np.minimum.at)
                best[i] = x
            if x < best[j]:
                best[j] = x
        return np.array(best)

    def _columns(self, include_target: bool) -> np.ndarray:
        return np.array(
            [k for k in range(len(self.object_names)) if include_target or k != self._target_index], dtype=int
        )

    def obstacle_distances_batch(
        self,
        placements_batch: Mapping[str, np.ndarray],
        include_target: bool = False,
        return_exact: bool = False,
    ) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
        """Body-obstacle distances for N configurations at once (the planner's path).

        Args:
            placements_batch: body name -> (N, 4, 4) world placements.
            include_target: also return the target column (first), else obstacles only.
            return_exact: also return the (N, n_bodies, n_cols) mask of exactly computed entries.

        Returns:
            (N, n_bodies, n_cols) distances (m) with the same semantics as :meth:`distances`. The scene's own
            placements are left unchanged.
        """
        T = np.stack([np.asarray(placements_batch[n], dtype=float) for n in self.body_names], axis=1)
        if T.ndim != 4 or T.shape[2:] != (4, 4):
            raise ValueError(
                f"placements_batch values must have shape (N, 4, 4), got {T.shape[:1] + T.shape[2:]}"
            )
        cols = self._columns(include_target)
        lo, hi = self._body_aabbs(T)
        dist = self._lower_bounds(T, lo, hi)[..., cols]
        exact = dist < self.margin
        idx = np.argwhere(exact)
        if len(idx):
            saved = (self._T.copy(), self._lo, self._hi)
            try:
                for n, i, kc in idx:
                    k = cols[kc]
                    self._T[i] = T[n, i]
                    self._lo = lo[n]
                    self._hi = hi[n]
                    self._move(i)
                    dist[n, i, kc] = self._exact(i, k)[0]
            finally:
                self._T[:], self._lo, self._hi = saved
                for i in range(len(self.body_names)):
                    self._move(i)
        return (dist, exact) if return_exact else dist

    def target_witness(
        self, placements: Mapping[str, np.ndarray], horizon: float
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Each body's surface distance to the target and the two nearest points, at ``placements``.

        The planner's linearised target rows (:mod:`planners.problem`) start from these. Exact (fcl) for the
        bodies whose lower bound lies below ``horizon`` (m); ``inf`` (and NaN points) for the others, for
        every body without a target, and for a body touching it (distance 0: no direction to keep).
        The scene's placements are left unchanged.

        Returns:
            (n_bodies,) distances (m), (n_bodies, 3) nearest points on the bodies and (n_bodies, 3) on the
            target, in W.
        """
        nb = len(self.body_names)
        dist = np.full(nb, np.inf)
        p_body, p_obj = np.full((nb, 3), np.nan), np.full((nb, 3), np.nan)
        k = self._target_index
        if k is None:
            return dist, p_body, p_obj
        T = np.stack([np.asarray(placements[n], dtype=float) for n in self.body_names])[None]
        lo, hi = self._body_aabbs(T)
        lower = self._lower_bounds(T, lo, hi)[0, :, k]
        saved = (self._T.copy(), self._lo, self._hi)
        try:
            self._T[:] = T[0]
            self._lo, self._hi = lo[0], hi[0]
            req = fcl.DistanceRequest(enable_nearest_points=True)
            prim = self._obj_prims[k]
            for i in np.flatnonzero(lower < horizon):
                self._move(i)
                # Both primitives (the cube target): coal's GJK, points in W; else BVH against BVH (fcl,
                # ~110 µs; fcl gives a shape-BVH pair's points swapped).
                if prim is not None and not self._is_mesh[i]:
                    d, pa, pb = self._coal_pair(i, k)
                else:
                    res = fcl.DistanceResult()
                    d = float(fcl.distance(self._mesh(i), self._obj_objs[k], req, res))
                    pa, pb = res.nearest_points
                if d > 0:
                    dist[i], p_body[i], p_obj[i] = d, pa, pb
        finally:
            self._T[:], self._lo, self._hi = saved
            for i in range(nb):
                self._move(i)
        return dist, p_body, p_obj

    def sphere_target_distances(self, points: np.ndarray, radius: float) -> np.ndarray:
        """(M,) surface distance (m) from spheres of ``radius`` at ``points`` (M, 3) to the target (fcl; 0 on
        overlap; inf without a target): the planner's check of an end-effector route past the target."""
        pts = np.asarray(points, dtype=float).reshape(-1, 3)
        out = np.full(len(pts), np.inf)
        k = self._target_index
        if k is None:
            return out
        obj = fcl.CollisionObject(fcl.Sphere(float(radius)), fcl.Transform())
        target = self._obj_objs[k]
        req = fcl.DistanceRequest()
        for m, p in enumerate(pts):
            obj.setTranslation(p)
            out[m] = max(float(fcl.distance(obj, target, req, fcl.DistanceResult(-math.inf))), 0.0)
        return out

    def obstacle_clearance_between(
        self, placements: np.ndarray, end_clearance: np.ndarray, exact_below: float = math.inf
    ) -> float:
        """Smallest body-obstacle distance over intermediate configurations and the current (end) one.

        Exact where it matters, and cheap: the distance from a body to an obstacle is 1-Lipschitz in the
        positions of the body's points, and a point within ``r`` of the body frame's origin moves by at
        most ``|dp| + r theta`` between two placements (``theta``: the angle of the relative rotation). So
        state ``k`` cannot bring body ``b`` below ``end_clearance[b] - (|dp| + r_b theta)``; only the
        (state, body) pairs whose bound lies under the running minimum are computed exactly (fcl, in
        order of their bound), and the rest are skipped. The scene's placements are left unchanged.
        With ``exact_below`` the exact work stops at that distance: the result is exact whenever the true
        minimum lies below it, and otherwise it is a value >= ``exact_below`` (the end state's, or a
        closer intermediate state's).

        Args:
            placements: (K, n_bodies, 4, 4) world placements of the intermediate configurations.
            end_clearance: (n_bodies,) each body's distance to the nearest obstacle at the current
                placements (``distances().clearance_to_obstacles``).

        Returns:
            min over the K states and the end of every body's obstacle distance (m); ``inf`` without
            obstacles.
        """
        T = np.asarray(placements, dtype=float)
        end = np.asarray(end_clearance, dtype=float)
        nb = len(self.body_names)
        if T.ndim != 4 or T.shape[1:] != (nb, 4, 4) or end.shape != (nb,):
            raise ValueError(
                f"placements must be (K, {nb}, 4, 4) and end_clearance ({nb},), got {T.shape}, {end.shape}"
            )
        cols = self._columns(False)
        best = float(end.min()) if len(cols) else math.inf
        if not len(cols) or not len(T):
            return best
        stop = min(best, exact_below)
        diff = T[:, :, :3, 3] - self._T[None, :, :3, 3]
        dp = np.sqrt(np.einsum("kbi,kbi->kb", diff, diff))
        # trace(R_k^T R_end) = sum of the elementwise product
        tr = np.einsum("kbij,bij->kb", T[:, :, :3, :3], self._T[:, :3, :3])
        theta = np.arccos(np.minimum(np.maximum(0.5 * (tr - 1.0), -1.0), 1.0))
        flat = (end[None, :] - (dp + self._body_radius[None, :] * theta)).ravel()
        if flat.min() >= stop:
            return best
        order = np.argsort(flat)
        # coal's primitive pairs read the placement alone; python-fcl's (a mesh on either side) read the fcl
        # objects, and the nesting test of mesh obstacles the AABBs: those are moved only where needed
        coal_only = all(
            self._coal_bodies[i] is not None and self._coal_objs[int(c)] is not None
            for i in range(nb)
            for c in cols
        )
        lo_all, hi_all = (None, None) if coal_only else self._body_aabbs(T)
        saved = (self._T.copy(), self._lo, self._hi)
        touched: set[int] = set()
        try:
            for idx in order.tolist():
                if flat[idx] >= min(best, exact_below):
                    break
                k, i = divmod(idx, nb)
                self._T[i] = T[k, i]
                touched.add(i)
                if coal_only:
                    self._prim_dirty[i] = self._mesh_dirty[i] = True  # the fcl objects follow lazily
                else:
                    self._lo, self._hi = lo_all[k], hi_all[k]
                    self._move(i)
                for c in cols:
                    best = min(best, self._exact(i, int(c))[0])
        finally:
            self._T[:], self._lo, self._hi = saved
            if not coal_only:  # (coal's pairs left the fcl objects marked to follow the placements lazily)
                for i in touched:
                    self._move(i)
        return best

    def com_center_distances(self, points: np.ndarray, include_target: bool = False) -> np.ndarray:
        """Paper's CoM-to-obstacle-centre distances: points (N, n_bodies, 3) -> (N, n_bodies, n_cols) (m)."""
        p = np.asarray(points, dtype=float)
        if p.ndim < 2 or p.shape[-1] != 3:
            raise ValueError(f"points must have shape (N, n_bodies, 3), got {p.shape}")
        centers = self._obj_centers[self._columns(include_target)]
        return row_norm(p[..., :, None, :] - centers)
