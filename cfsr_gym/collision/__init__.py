"""Collision and clearance queries between the robot, the target and obstacles (trimesh + python-fcl).

Semantics (design §5). Every robot body (every URDF link with ``<collision>``: the paper robot's base cube and
links 1..5) and every object (the target, obstacles) is an
``fcl.CollisionObject`` built once (see *Geometry* below). The robot's objects are moved *in place* by
:meth:`CollisionScene.update` (world placements of the body geometry frames, e.g. from
:meth:`cfsr_gym.dynamics.RobotModel.body_placements`); the objects are static. Every query makes fresh fcl
request/result objects (reused ones give stale answers).

* **Collision** (:meth:`CollisionScene.check`): a robot body touching or penetrating an object, or two robot
  bodies that are not adjacent in the kinematic chain touching each other, is a collision. Adjacent bodies
  (and any extra excluded pairs) are never tested. One exception is the goal: the end-effector body
  (``ee_body``: the body carrying the ``ee`` frame, :attr:`cfsr_gym.dynamics.RobotModel.ee_body`; the
  paper robot's ``"link5"``) touching the **target** with every contact point within
  ``grasp_radius`` (default :data:`DEFAULT_GRASP_RADIUS` = 0.05 m) of the grasp point ``r_ef`` is reported as
  ``grasp_contact`` and is not a collision; the EE buried in the target (no surface crossing) is a collision.
* **Distance** (:meth:`CollisionScene.distances`): for every robot body and object the minimum surface
  distance (m) and the nearest points (world frame, m). The exact fcl distance is computed only for pairs
  whose cheap lower bound (the larger of the bounding-sphere and the AABB distances) is below ``margin``
  (default the scenario's ``d_sphere``); the others report that lower bound, with ``exact = False`` and NaN
  nearest points. Overlapping or nested pairs report distance 0 (penetration depth is not computed;
  that is collision's job).
* **Geometry.** Robot bodies and sphere/box objects are queried as exact fcl primitives (``fcl.Box``,
  ``fcl.Cylinder``, ``fcl.Sphere``; GJK/EPA, volumetric), which is exact and ~30x faster than mesh-mesh
  distance (2 µs vs 50-300 µs per pair, measured). Every body and object also has a trimesh mesh wrapped as
  an ``fcl.BVHModel``; it is used for mesh obstacles (:class:`MeshObstacle`) and for the EE-target contact
  points of the grasp test, and its transform is synced lazily, only when such a query needs it. Cylinder
  (``cylinder_sections`` facets, default 32) and sphere (icosphere, 3 subdivisions) meshes are
  *circumscribed*: each facet is tangent to the true surface, so the mesh contains the true solid and
  mesh-path distances are never larger than the true ones, smaller by at most the sag
  ``r (1/cos(pi/sections) - 1)`` = 0.19 mm for the 0.04 m links. BVHs test surfaces only, so a body wholly
  inside a mesh object (or the reverse) is caught by a separate winding-number test.

Conventions (frames, units) are those of :mod:`cfsr_gym.conventions`: world frame W, metres, 4×4
homogeneous placements ``[[R, t], [0, 1]]`` mapping geometry-frame coordinates to W.

Modules: :mod:`~cfsr_gym.collision.meshes` (mesh files, primitive tessellations, the winding-number test),
:mod:`~cfsr_gym.collision.obstacles` (the obstacle objects and their specs),
:mod:`~cfsr_gym.collision.report` (what the queries return), :mod:`~cfsr_gym.collision.shapes` (a robot
body's collision geometry, read from the URDF's ``<collision>`` elements) and
:mod:`~cfsr_gym.collision.scene` (the fcl scene and its queries). Every public name is importable from
``cfsr_gym.collision``.
"""

from cfsr_gym.collision.meshes import (
    DEFAULT_CYLINDER_SECTIONS,
    DEFAULT_SPHERE_SUBDIVISIONS,
    box_mesh,
    check_volume,
    cylinder_mesh,
    load_mesh,
    sphere_mesh,
    tessellation_bound,
)
from cfsr_gym.collision.obstacles import (
    BoxObstacle,
    MeshObstacle,
    Obstacle,
    SphereObstacle,
    default_target,
    mesh_target,
    parse_obstacle,
    parse_obstacles,
)
from cfsr_gym.collision.report import CollisionReport, DistanceReport
from cfsr_gym.collision.scene import (
    DEFAULT_EE_BODY,
    DEFAULT_GRASP_RADIUS,
    CollisionScene,
    adjacent_body_pairs,
)
from cfsr_gym.collision.shapes import BodyShape, body_mesh, body_shapes

__all__ = [
    "BodyShape",
    "DEFAULT_CYLINDER_SECTIONS",
    "DEFAULT_EE_BODY",
    "DEFAULT_GRASP_RADIUS",
    "DEFAULT_SPHERE_SUBDIVISIONS",
    "BoxObstacle",
    "CollisionReport",
    "CollisionScene",
    "DistanceReport",
    "MeshObstacle",
    "Obstacle",
    "SphereObstacle",
    "adjacent_body_pairs",
    "body_mesh",
    "body_shapes",
    "box_mesh",
    "check_volume",
    "cylinder_mesh",
    "default_target",
    "load_mesh",
    "mesh_target",
    "parse_obstacle",
    "parse_obstacles",
    "sphere_mesh",
    "tessellation_bound",
]
