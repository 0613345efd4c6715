"""A 7-joint arm URDF whose links are STL meshes, for the tests of arms of any length (tests/test_narm.py).

The paper robot's arm (links 1-3 as shipped, the same 0.232 m from J4 to the end-effector) with a wrist of
three joints instead of two: J5 pitch (Y), J6 yaw (Z), J7 tool roll (-X), each carrying a link with mass, so
the start pose puts the end-effector where the paper robot's is, r_e(0) = [0.658, 0, 0.75] m. The base is
the shipped 0.5 m box primitive of 200 kg; every link's collision geometry is a cylinder STL written with
trimesh beside the URDF and referenced by a relative ``<mesh filename="linkK.stl"/>``.

``python tests/narm.py DIR`` writes the files into DIR (for scripts and the CLI).
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np

#: (joint axis, link direction at theta = 0, length m, mass kg, radius m) of links 1..7.
ARM7 = (
    ((-1, 0, 0), (-1, 0, 0), 0.16, 7.0, 0.04),
    ((0, 1, 0), (0, 0, 1), 0.25, 5.0, 0.04),
    ((0, 1, 0), (-1, 0, 0), 0.10, 4.0, 0.04),
    ((-1, 0, 0), (-1, 0, 0), 0.08, 2.0, 0.04),
    ((0, 1, 0), (-1, 0, 0), 0.05, 0.6, 0.03),
    ((0, 0, 1), (-1, 0, 0), 0.05, 0.4, 0.03),
    ((-1, 0, 0), (-1, 0, 0), 0.052, 1.0, 0.04),
)
#: rpy (URDF fixed X-Y-Z) turning a cylinder's +Z onto each link direction used above.
_RPY = {(-1, 0, 0): (0.0, -math.pi / 2, 0.0), (0, 0, 1): (0.0, 0.0, 0.0)}


def _f(v) -> str:
    return " ".join(f"{float(x):.9g}" for x in np.atleast_1d(v))


def _inertial(mass: float, com, inertia: np.ndarray) -> str:
    i = inertia
    return (
        f'    <inertial><origin xyz="{_f(com)}" rpy="0 0 0"/><mass value="{mass:.9g}"/>'
        f'<inertia ixx="{i[0, 0]:.9g}" ixy="{i[0, 1]:.9g}" ixz="{i[0, 2]:.9g}" iyy="{i[1, 1]:.9g}" '
        f'iyz="{i[1, 2]:.9g}" izz="{i[2, 2]:.9g}"/></inertial>'
    )


def write_arm_urdf(folder: str | Path, links=ARM7, sections: int = 24) -> Path:
    """Write ``arm<n>.urdf`` and ``link1.stl`` .. ``link<n>.stl`` into ``folder``; return the URDF path."""
    import trimesh

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    a, m_base = 0.5, 200.0
    out = ['<?xml version="1.0"?>', f'<robot name="arm{len(links)}">', '  <link name="base">']
    out.append(_inertial(m_base, (0, 0, 0), np.eye(3) * m_base * a * a / 6.0))
    out.append(f'    <collision><geometry><box size="{a} {a} {a}"/></geometry></collision>')
    out.append("  </link>")
    offset = np.array([-0.25, 0.0, 0.0])  # J1 at the centre of the base's -X face
    parent = "base"
    for k, (axis, direction, length, mass, radius) in enumerate(links, 1):
        u = np.asarray(direction, dtype=float)
        com = 0.5 * length * u
        axial, perp = 0.5 * mass * radius**2, mass * (3 * radius**2 + length**2) / 12.0
        inertia = perp * np.eye(3) + (axial - perp) * np.outer(u, u)
        mesh = trimesh.creation.cylinder(radius=radius, height=length, sections=sections)
        mesh.export(folder / f"link{k}.stl")
        out.append(f'  <link name="link{k}">')
        out.append(_inertial(mass, com, inertia))
        out.append(
            f'    <collision><origin xyz="{_f(com)}" rpy="{_f(_RPY[tuple(direction)])}"/>'
            f'<geometry><mesh filename="link{k}.stl"/></geometry></collision>'
        )
        out.append("  </link>")
        out.append(
            f'  <joint name="joint{k}" type="revolute"><parent link="{parent}"/><child link="link{k}"/>'
            f'<origin xyz="{_f(offset)}" rpy="0 0 0"/><axis xyz="{_f(axis)}"/>'
            f'<limit lower="{-math.radians(170):.9g}" upper="{math.radians(170):.9g}" effort="20" '
            'velocity="0.15"/></joint>'
        )
        offset, parent = length * u, f"link{k}"
    out.append('  <link name="ee"/>')
    out.append(
        f'  <joint name="ee_fixed" type="fixed"><parent link="{parent}"/><child link="ee"/>'
        f'<origin xyz="{_f(offset)}" rpy="0 0 0"/></joint>'
    )
    out.append("</robot>")
    path = folder / f"arm{len(links)}.urdf"
    path.write_text("\n".join(out) + "\n")
    return path


if __name__ == "__main__":  # pragma: no cover - for scripts
    print(write_arm_urdf(sys.argv[1] if len(sys.argv) > 1 else "arm7"))
