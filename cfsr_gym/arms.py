"""Standard arms as they come: mount an arm's own URDF on the spacecraft base.

:func:`mount_arm` reads an arm description as a user has it (a UR5 or a Panda of ``example-robot-data``, say)
and writes the URDF the env loads: the shipped spacecraft base (``base``, its inertia and fuel model as in
:mod:`cfsr_gym.urdf`), a fixed ``arm_mount`` joint at ``mount`` to the arm's root link, the arm, and an ``ee``
frame on ``ee_frame``. On the way:

* ``package://<pkg>/<path>`` mesh names resolve as Pinocchio and ROS resolve them: ``<dir>/<pkg>/<path>`` for
  each of ``package_dirs``, then each entry of ``ROS_PACKAGE_PATH``; then relative to the URDF's folder. An
  unresolvable one is a ``FileNotFoundError`` naming every place looked in.
* The joints on the chain from the root to ``ee_frame`` are the arm's (revolute; ``continuous`` ones become
  revolute within ±2π, since the env's joints carry one angle each). Every other movable joint (grippers,
  fingers) is locked at 0, Pinocchio's neutral configuration, by making it fixed: the same model as
  ``pin.buildReducedModel`` at the neutral configuration (tests/test_arms.py checks the mass matrix).
* Links or joints of the arm named like ours (``base``, ``ee``, ``arm_mount``, ``ee_fixed``) get an ``arm_``
  prefix; ``<gazebo>``/``<transmission>`` elements are dropped.

Limits (:func:`arm_robot_params`): joint velocities are the env's ``robot_params.joint_vel_limit``
(0.15 rad/s) unless ``joint_limits="urdf"`` (then the smallest URDF velocity limit of the chain); joint
efforts the smaller of ``robot_params.max_joint_torque`` and the chain's smallest URDF effort. Both are one
number for every joint, as the controller's saturation is (a per-joint limit is not modelled yet); the
joint position limit stays ``robot_params.joint_limit``.
"""

from __future__ import annotations

import hashlib
import math
import os
import tempfile
import xml.etree.ElementTree as ET
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from cfsr_gym.params import RobotParams
from cfsr_gym.urdf import EE_FRAME, generate_urdf

__all__ = ["MountedArm", "arm_robot_params", "default_mount", "mount_arm", "resolve_package"]

#: Names the combined URDF owns.
RESERVED = ("base", EE_FRAME, "arm_mount", "ee_fixed")
MOVABLE = ("revolute", "continuous", "prismatic", "floating", "planar")


@dataclass(frozen=True)
class MountedArm:
    """The combined URDF and what the mounting decided."""

    path: Path
    n_joints: int
    joints: tuple[str, ...]
    locked: tuple[str, ...]
    effort_min: float
    velocity_min: float
    ee_frame: str


def default_mount(params: RobotParams | None = None) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """The shipped arm's mount point (the centre of the base's −X face) with the arm's z axis (the first
    joint axis of UR and Franka arms) along the face's outward normal −X: ``(xyz, rpy)``."""
    p = params or RobotParams()
    return tuple(float(x) for x in p.mount), (0.0, -math.pi / 2, 0.0)


def resolve_package(filename: str, urdf: Path, package_dirs: tuple[str, ...] = ()) -> Path:
    """The file a URDF ``filename`` (``package://``, ``file://``, absolute or relative) names."""
    tried: list[Path] = []
    if filename.startswith("package://"):
        rest = filename[len("package://") :]
        pkg, _, sub = rest.partition("/")
        roots = [*package_dirs, *[d for d in os.environ.get("ROS_PACKAGE_PATH", "").split(os.pathsep) if d]]
        for root in roots:
            tried += [Path(root) / pkg / sub]
            if Path(root).name == pkg:
                tried.append(Path(root) / sub)
        tried.append(urdf.parent / sub)
    else:
        rel = filename.removeprefix("file://")
        tried.append(Path(rel) if Path(rel).is_absolute() else urdf.parent / rel)
    for cand in tried:
        if cand.is_file():
            return cand.resolve()
    where = ", ".join(str(c) for c in tried) or "(nowhere: no package_dirs and no ROS_PACKAGE_PATH)"
    raise FileNotFoundError(
        f"{urdf}: mesh {filename!r} not found; looked in {where}. Give the folder that holds the package "
        "as package_dirs=[...] (or set ROS_PACKAGE_PATH)"
    )


def _chain(joints: list[ET.Element], root: str, tip: str) -> list[ET.Element]:
    by_child = {j.find("child").get("link"): j for j in joints}
    chain, link = [], tip
    while link != root:
        j = by_child[link]
        chain.append(j)
        link = j.find("parent").get("link")
    return chain[::-1]


def mount_arm(
    arm_urdf: str | Path,
    ee_frame: str,
    package_dirs: list[str] | tuple[str, ...] = (),
    mount: tuple | None = None,
    params: RobotParams | None = None,
    out_dir: str | Path | None = None,
) -> MountedArm:
    """Write the spacecraft-plus-arm URDF (module docstring) and return where it is and what was mounted.

    Args:
        arm_urdf: the arm's URDF file, as it comes.
        ee_frame: the link whose origin is the end-effector point (e.g. ``ee_link``, ``panda_hand_tcp``).
        package_dirs: folders that hold the packages ``package://`` names refer to.
        mount: ``(xyz, rpy)`` of the arm's root link in the base frame (m, rad); None:
            :func:`default_mount`.
        params: the spacecraft's parameters (base size, mass, fuel).
        out_dir: where to write (default: ``<tmp>/cfsr_gym_arms``); the name is a hash of the content.
    """
    path = Path(arm_urdf)
    if not path.is_file():
        raise FileNotFoundError(f"arm_urdf: no such file {path}")
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as exc:
        raise ValueError(f"could not read arm URDF {path}: {exc}") from exc
    package_dirs = tuple(str(d) for d in package_dirs)
    links = [e for e in root if e.tag == "link"]
    joints = [e for e in root if e.tag == "joint"]
    for e in [e for e in root if e.tag not in ("link", "joint", "material")]:
        root.remove(e)
    names = [lk.get("name") for lk in links]
    if ee_frame not in names:
        raise ValueError(f"ee_frame {ee_frame!r} is not a link of {path}; its links: {', '.join(names)}")
    children = {j.find("child").get("link") for j in joints}
    roots = [n for n in names if n not in children]
    if len(roots) != 1:
        raise ValueError(f"{path}: expected one root link, found {roots}")
    chain = _chain(joints, roots[0], ee_frame)
    moving = [j for j in chain if j.get("type") in MOVABLE]
    bad = [
        f"{j.get('name')} ({j.get('type')})"
        for j in moving
        if j.get("type") not in ("revolute", "continuous")
    ]
    if bad or not moving:
        raise ValueError(
            f"{path}: no revolute chain from {roots[0]!r} to {ee_frame!r}"
            + (f": {', '.join(bad)} on it; cfsr-gym arms have revolute joints only" if bad else "")
        )
    on_chain = {id(j) for j in chain}
    locked = []
    for j in joints:
        if id(j) not in on_chain and j.get("type") in MOVABLE:
            j.set("type", "fixed")
            locked.append(j.get("name"))
            for tag in ("limit", "axis", "mimic", "dynamics", "safety_controller"):
                for e in j.findall(tag):
                    j.remove(e)
    efforts, velocities = [], []
    for j in moving:
        lim = j.find("limit")
        if j.get("type") == "continuous":
            j.set("type", "revolute")
            if lim is None:
                lim = ET.SubElement(j, "limit", effort="1e9", velocity="1e9")
            lim.set("lower", f"{-2 * math.pi:.12g}")
            lim.set("upper", f"{2 * math.pi:.12g}")
        if lim is not None:
            efforts.append(float(lim.get("effort", "inf")))
            velocities.append(float(lim.get("velocity", "inf")))
    # names of ours the arm also uses get a prefix
    rename = {n: f"arm_{n}" for n in [*names, *(j.get("name") for j in joints)] if n in RESERVED}
    for lk in links:
        lk.set("name", rename.get(lk.get("name"), lk.get("name")))
    for j in joints:
        j.set("name", rename.get(j.get("name"), j.get("name")))
        for tag in ("parent", "child"):
            e = j.find(tag)
            e.set("link", rename.get(e.get("link"), e.get("link")))
    for mesh in root.iter("mesh"):
        mesh.set("filename", str(resolve_package(mesh.get("filename", ""), path, package_dirs)))
    xyz, rpy = default_mount(params) if mount is None else (tuple(mount[0]), tuple(mount[1]))
    if len(xyz) != 3 or len(rpy) != 3 or not np.all(np.isfinite([*xyz, *rpy])):
        raise ValueError(f"mount must be ((x, y, z), (roll, pitch, yaw)) of finite numbers, got {mount!r}")
    ours = ET.fromstring(generate_urdf(params))
    base = next(e for e in ours if e.tag == "link" and e.get("name") == "base")
    out = ET.Element("robot", name=f"cfsr_{root.get('name', 'arm')}")
    out.append(base)
    mj = ET.SubElement(out, "joint", name="arm_mount", type="fixed")
    ET.SubElement(mj, "parent", link="base")
    ET.SubElement(mj, "child", link=rename.get(roots[0], roots[0]))
    ET.SubElement(
        mj, "origin", xyz=" ".join(repr(float(v)) for v in xyz), rpy=" ".join(repr(float(v)) for v in rpy)
    )
    for e in root:
        out.append(e)
    ET.SubElement(out, "link", name=EE_FRAME)
    ej = ET.SubElement(out, "joint", name="ee_fixed", type="fixed")
    ET.SubElement(ej, "parent", link=rename.get(ee_frame, ee_frame))
    ET.SubElement(ej, "child", link=EE_FRAME)
    ET.SubElement(ej, "origin", xyz="0 0 0", rpy="0 0 0")
    text = ET.tostring(out, encoding="unicode")
    folder = Path(out_dir) if out_dir is not None else Path(tempfile.gettempdir()) / "cfsr_gym_arms"
    folder.mkdir(parents=True, exist_ok=True)
    target = folder / f"{path.stem}-{hashlib.sha1(text.encode()).hexdigest()[:12]}.urdf"
    if not target.is_file():
        tmp = target.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_text('<?xml version="1.0"?>\n' + text + "\n")
        tmp.replace(target)  # atomic: parallel workers may write the same file
    return MountedArm(
        path=target,
        n_joints=len(moving),
        joints=tuple(j.get("name") for j in moving),
        locked=tuple(locked),
        effort_min=min(efforts) if efforts else math.inf,
        velocity_min=min(velocities) if velocities else math.inf,
        ee_frame=ee_frame,
    )


def arm_robot_params(params: RobotParams, arm: MountedArm, joint_limits: str = "params") -> RobotParams:
    """``params`` with the mounted arm's limits (module docstring): effort the smaller of the two, velocity
    the env's unless ``joint_limits="urdf"``."""
    if joint_limits not in ("params", "urdf"):
        raise ValueError(f'joint_limits must be "params" or "urdf", got {joint_limits!r}')
    out = replace(params, max_joint_torque=float(min(params.max_joint_torque, arm.effort_min)))
    if joint_limits == "urdf" and math.isfinite(arm.velocity_min):
        out = replace(out, joint_vel_limit=float(arm.velocity_min))
    return out
