"""A client spacecraft that is not a cube: bus, an overhanging solar-array wing, a docking ring.

The shipped mesh ``cfsr_gym/assets/client.stl`` is :func:`client_mesh` for the defaults (regenerate with
``python -m cfsr_gym.client``; a test checks the two agree). Frame: the target's own, centred on the bus,
so that the env, which places a target mesh with its bounding-box centre at ``ScenarioParams.target_center``,
puts the bus exactly where the default 0.6 m cube is and the grasp point r_ef = [0.5, 0, 0.5] stays on the
centre of its +X face.

Parts (metres, target frame, X towards the robot):

* **bus**: the 0.6 m cube of the paper's target;
* **solar-array wing**: a 1 cm thick panel, 0.6 m wide, through the bus along X, ``wing_height``
  (0.16 m) above the grasp point, overhanging the grasp face (and, symmetrically, the back face) by
  ``OVERHANG`` (0.25 m); the symmetry keeps the bounding-box centre on the bus centre. From the
  paper's start (end-effector at [0.658, 0, 0.75], above the panel's plane) the straight line to r_ef
  crosses the panel: a straight approach clips the array, and the arm has to come in under it;
* **docking ring**: an annulus (radii 6-8 cm, 1 cm high) on the +X face around r_ef, outside the env's
  5 cm grasp radius, so an end-effector landing off-centre touches it (a collision) before the face.

The parts are separate closed meshes, concatenated (together non-convex, ~600 triangles); FCL takes the
soup as one BVH and the env's winding-number inside test treats every closed part as solid.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

import numpy as np
import trimesh

from cfsr_gym.params import ScenarioParams

#: Height (m) of the array panel's mid-plane above the grasp point.
WING_HEIGHT = 0.16
#: How far (m) the array wing overhangs the grasp face (and the back face).
OVERHANG = 0.25


def client_path() -> Path:
    """Path of the shipped client mesh (``cfsr_gym/assets/client.stl``)."""
    return Path(str(resources.files("cfsr_gym") / "assets" / "client.stl"))


def client_mesh(scenario: ScenarioParams | None = None, wing_height: float = WING_HEIGHT) -> trimesh.Trimesh:
    """The client spacecraft in the target frame (module docstring), for ``scenario``'s bus size."""
    sc = scenario or ScenarioParams()
    a = float(sc.target_size)
    half = 0.5 * a
    grasp_local = np.asarray(sc.grasp_point, float) - np.asarray(sc.target_center, float)
    z_wing = grasp_local[2] + wing_height
    if not 0 < z_wing < half:
        raise ValueError(f"wing_height {wing_height} m puts the array outside the bus's height")
    parts = [trimesh.creation.box(extents=(a, a, a))]
    # array wing: symmetric about the bus centre in x (bounding-box centre stays the bus centre)
    panel = trimesh.creation.box(extents=(2 * (half + OVERHANG), a, 0.01))
    panel.apply_translation((0.0, 0.0, z_wing))
    parts.append(panel)
    # the ring on the grasp face, around r_ef, in the face plane x = +half
    ring = trimesh.creation.annulus(r_min=0.06, r_max=0.08, height=0.01, sections=48)
    ring.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, (0, 1, 0)))
    ring.apply_translation((half + 0.005, grasp_local[1], grasp_local[2]))
    parts.append(ring)
    mesh = trimesh.util.concatenate(parts)
    centre = 0.5 * (mesh.bounds[0] + mesh.bounds[1])
    if not np.allclose(centre, 0.0, atol=1e-9):
        raise AssertionError(f"client bounding box is not centred on the bus: {centre}")
    return mesh


def write_client_mesh(path: Path | None = None) -> Path:
    """Write the default client mesh (to the shipped location unless ``path`` is given) as binary STL."""
    path = Path(path) if path is not None else client_path()
    client_mesh().export(path)
    return path


if __name__ == "__main__":  # pragma: no cover - maintenance entry point
    print(f"wrote {write_client_mesh()}")
