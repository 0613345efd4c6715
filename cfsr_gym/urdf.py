"""URDF description of the robot, generated from :class:`~cfsr_gym.params.RobotParams`.

The shipped file ``cfsr_gym/assets/cfsr.urdf`` is the output of :func:`generate_urdf` for the default
parameters (regenerate with ``python -m cfsr_gym.urdf``); a test fails if the two disagree.

Link names: ``base``, ``link1`` .. ``link5`` (with a massless ``wrist`` body between J5 and J6) and a
massless ``ee`` frame at the tip of link 5. The file loads unmodified in MuJoCo too
(:data:`MUJOCO_EXTENSION`: the wrist's mass is bounded at 1e-9 kg there; Pinocchio keeps it massless).
Joint names: ``joint1`` .. ``joint6``, ``ee_fixed``. These names are the shipped robot's: a URDF of your own
needs only a root link ``base``, n >= 1 revolute joints and an ``ee`` frame
(:class:`~cfsr_gym.dynamics.RobotModel`).
The floating root joint is *not* in the URDF: :mod:`cfsr_gym.dynamics` adds the composite
Translation + SphericalZYX root (see :mod:`cfsr_gym.conventions`).
"""

from __future__ import annotations

import math
from importlib import resources
from pathlib import Path

import numpy as np

from cfsr_gym.params import RobotParams

#: Names of the bodies that carry geometry, in chain order.
BODY_NAMES: tuple[str, ...] = ("base", "link1", "link2", "link3", "link4", "link5")
JOINT_NAMES: tuple[str, ...] = tuple(f"joint{i}" for i in range(1, 7))
EE_FRAME = "ee"


#: MuJoCo's own URDF extension element (ignored by urdfdom/Pinocchio, which skip unknown elements).
#: The wrist is the massless cross between J5 and J6 (the paper's arm has five masses for six joints);
#: MuJoCo refuses a massless moving body, so its compiler bounds every body mass at 1e-9 kg and every
#: principal inertia at 1e-12 kg m^2 -- in MuJoCo only, nine orders below the lightest link. Static
#: bodies are kept (``fusestatic="false"``) so that the ``ee`` frame exists as a body there too.
MUJOCO_EXTENSION = (
    '  <mujoco><compiler boundmass="1e-9" boundinertia="1e-12" fusestatic="false" '
    'discardvisual="false"/></mujoco>'
)


def default_urdf_path() -> Path:
    """Path of the shipped URDF (``cfsr_gym/assets/cfsr.urdf``)."""
    return Path(str(resources.files("cfsr_gym") / "assets" / "cfsr.urdf"))


def _fmt(v) -> str:
    return " ".join(f"{float(x):.9g}" for x in np.atleast_1d(v))


def _rpy_aligning_z_to(u: np.ndarray) -> np.ndarray:
    """URDF rpy (X-Y-Z fixed axes) of a rotation taking +Z onto unit vector ``u``.

    Only the directions ±X, ±Y, ±Z are needed for this robot.
    """
    u = np.round(np.asarray(u, dtype=float), 12)
    table = {
        (0, 0, 1): (0.0, 0.0, 0.0),
        (0, 0, -1): (math.pi, 0.0, 0.0),
        (1, 0, 0): (0.0, math.pi / 2, 0.0),
        (-1, 0, 0): (0.0, -math.pi / 2, 0.0),
        (0, 1, 0): (-math.pi / 2, 0.0, 0.0),
        (0, -1, 0): (math.pi / 2, 0.0, 0.0),
    }
    key = tuple(int(x) for x in u)
    if key not in table or np.linalg.norm(u - np.array(key)) > 1e-9:
        raise ValueError(f"link directions must be coordinate axes (±X/±Y/±Z), got {u.tolist()}")
    return np.array(table[key])


def _inertial(mass: float, com, inertia: np.ndarray) -> str:
    i = inertia
    return (
        "    <inertial>\n"
        f'      <origin xyz="{_fmt(com)}" rpy="0 0 0"/>\n'
        f'      <mass value="{mass:.9g}"/>\n'
        f'      <inertia ixx="{i[0, 0]:.9g}" ixy="{i[0, 1]:.9g}" ixz="{i[0, 2]:.9g}" '
        f'iyy="{i[1, 1]:.9g}" iyz="{i[1, 2]:.9g}" izz="{i[2, 2]:.9g}"/>\n'
        "    </inertial>\n"
    )


def generate_urdf(params: RobotParams | None = None) -> str:
    """Return the URDF text of the robot described by ``params`` (defaults: the paper robot).

    The base inertial is the full-tank base (dry + fuel); :mod:`cfsr_gym.dynamics` rescales it as fuel
    burns. Link frames sit at their joints and are parallel to the base frame at theta = 0.
    """
    p = params or RobotParams()
    a = p.base_side
    out = ['<?xml version="1.0"?>', '<robot name="cfsr">', MUJOCO_EXTENSION]
    m_base = p.base_mass_full
    out.append('  <link name="base">')
    out.append(_inertial(m_base, (0, 0, 0), p.base_inertia(p.fuel_mass)).rstrip("\n"))
    geo = f'      <geometry><box size="{_fmt([a, a, a])}"/></geometry>'
    for tag in ("visual", "collision"):
        out.append(f'    <{tag}>\n      <origin xyz="0 0 0" rpy="0 0 0"/>\n{geo}\n    </{tag}>')
    out.append("  </link>")

    # Chain: joint1..joint4 carry link1..link4; joint5 carries the massless wrist; joint6 carries link5.
    parents = ["base", "link1", "link2", "link3", "link4", "wrist"]
    children = ["link1", "link2", "link3", "link4", "wrist", "link5"]
    offsets = [np.asarray(p.mount, dtype=float)]
    for k in range(4):
        offsets.append(p.link_lengths[k] * np.asarray(p.link_directions[k], dtype=float))
    offsets.append(np.zeros(3))  # joint6 is co-located with joint5 (spherical-like wrist)
    link_index = {"link1": 0, "link2": 1, "link3": 2, "link4": 3, "link5": 4}
    for name in children:
        out.append(f'  <link name="{name}">')
        if name in link_index:
            i = link_index[name]
            u = np.asarray(p.link_directions[i], dtype=float)
            length = p.link_lengths[i]
            com = 0.5 * length * u
            out.append(_inertial(p.link_masses[i], com, p.link_inertia(i)).rstrip("\n"))
            rpy = _rpy_aligning_z_to(u)
            geo = f'      <geometry><cylinder radius="{p.link_radius:.9g}" length="{length:.9g}"/></geometry>'
            for tag in ("visual", "collision"):
                out.append(
                    f'    <{tag}>\n      <origin xyz="{_fmt(com)}" rpy="{_fmt(rpy)}"/>\n{geo}\n    </{tag}>'
                )
        out.append("  </link>")
    lim = p.joint_limit
    for j, (parent, child, off, axis) in enumerate(zip(parents, children, offsets, p.joint_axes), 1):
        out.append(
            f'  <joint name="joint{j}" type="revolute">\n'
            f'    <parent link="{parent}"/>\n    <child link="{child}"/>\n'
            f'    <origin xyz="{_fmt(off)}" rpy="0 0 0"/>\n    <axis xyz="{_fmt(axis)}"/>\n'
            f'    <limit lower="{-lim:.9g}" upper="{lim:.9g}" effort="{p.max_joint_torque:.9g}" '
            f'velocity="{p.joint_vel_limit:.9g}"/>\n'
            "  </joint>"
        )
    tip = p.link_lengths[4] * np.asarray(p.link_directions[4], dtype=float)
    out.append(f'  <link name="{EE_FRAME}"/>')
    out.append(
        '  <joint name="ee_fixed" type="fixed">\n    <parent link="link5"/>\n'
        f'    <child link="{EE_FRAME}"/>\n    <origin xyz="{_fmt(tip)}" rpy="0 0 0"/>\n  </joint>'
    )
    out.append("</robot>")
    return "\n".join(out) + "\n"


def write_default_urdf(path: Path | None = None) -> Path:
    """Write the URDF of the default parameters (to the shipped location unless ``path`` is given)."""
    path = Path(path) if path is not None else default_urdf_path()
    path.write_text(generate_urdf())
    return path


if __name__ == "__main__":  # pragma: no cover - maintenance entry point
    print(f"wrote {write_default_urdf()}")
