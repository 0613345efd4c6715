"""Figures of the paper (Seddaoui & Saaj, Figs. 6–20) from an episode log of :mod:`planners.run`.

Every function takes the log dict (JSON-loaded or in memory; per-step lists under ``log["steps"]``-style
keys, see :func:`planners.run.run_episode`) and an output path, draws with matplotlib's Agg backend and
returns the saved PNG path, or ``None`` after a logged note when a key it needs is missing (e.g. an env
that does not report torques). :func:`make_all` draws every figure it can.

=============================  =========  ===================================================
function                       paper      log keys
=============================  =========  ===================================================
``distance``                   Fig. 6     t, d
``joints``                     Fig. 7     t, q
``joint_torques``              Fig. 8     t, tau
``base_pose``                  Fig. 9     t, q
``base_wrench``                Fig. 10    t, tau
``joint_velocities``           Fig. 11    t, qdot
``base_velocities``            Fig. 12    t, qdot
``ee_path``                    Fig. 13    ee_pos, goal
``coupling_wrench``            Fig. 14    t, coupling_wrench
``coupling_pose``              Fig. 15    t, coupling_velocity (integrated)
``tracking_errors``            Fig. 16    t, tracking_error
``dt_vs_dct``                  Fig. 17    two logs: t, tau
``obstacle_distances``         Figs 18/19 t, clearance
``manipulability``             Fig. 20    t, manipulability (optionally a log without f2)
=============================  =========  ===================================================
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

log = logging.getLogger(__name__)

_BASE_POS = ("x", "y", "z")
_BASE_ATT = ("phi_z", "phi_y", "phi_x")
#: Labels of the joint columns; :func:`_lines` numbers them theta1 .. theta<n> for an arm of n joints.
_JOINTS = tuple(f"theta{i}" for i in range(1, 7))


def _get(data: dict, figure: str, *keys: str) -> list[np.ndarray] | None:
    out = []
    for k in keys:
        v = data.get(k)
        if v is None or (hasattr(v, "__len__") and len(v) == 0):
            log.info("figure %s skipped: the log has no %r", figure, k)
            return None
        out.append(np.asarray(v, dtype=float))
    return out


def _save(fig, path: str | Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _lines(ax, t, y, labels, ylabel):
    if labels is _JOINTS:
        labels = tuple(f"theta{i}" for i in range(1, y.shape[1] + 1))
    for i, lab in enumerate(labels):
        ax.plot(t, y[:, i], label=lab)
    ax.set_xlabel("time (s)")
    ax.set_ylabel(ylabel)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7, ncol=3)


def distance(data: dict, path) -> Path | None:
    """Fig. 6: distance d between the EE and the grasp point."""
    got = _get(data, "distance", "t", "d")
    if got is None:
        return None
    t, d = got
    fig, ax = plt.subplots(figsize=(6, 3.5))
    ax.plot(t, d)
    ax.set_yscale("log")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("d (m)")
    ax.grid(True, which="both", alpha=0.3)
    ax.set_title("EE to grasp point distance (Fig. 6)")
    return _save(fig, path)


def joints(data: dict, path) -> Path | None:
    """Fig. 7: arm joint angles."""
    got = _get(data, "joints", "t", "q")
    if got is None:
        return None
    t, q = got
    fig, ax = plt.subplots(figsize=(6, 3.5))
    _lines(ax, t, np.degrees(q[:, 6:]), _JOINTS, "joint angle (deg)")
    ax.set_title("Arm joints (Fig. 7)")
    return _save(fig, path)


def joint_torques(data: dict, path) -> Path | None:
    """Fig. 8: joint torques tau_m."""
    got = _get(data, "joint_torques", "t", "tau")
    if got is None:
        return None
    t, tau = got
    fig, ax = plt.subplots(figsize=(6, 3.5))
    _lines(ax, t, tau[:, 6:], _JOINTS, "torque (N m)")
    ax.set_title("Joint torques (Fig. 8)")
    return _save(fig, path)


def base_pose(data: dict, path) -> Path | None:
    """Fig. 9: base position r_T and attitude phi."""
    got = _get(data, "base_pose", "t", "q")
    if got is None:
        return None
    t, q = got
    fig, axes = plt.subplots(2, 1, figsize=(6, 5), sharex=True)
    _lines(axes[0], t, q[:, :3], _BASE_POS, "r_T (m)")
    _lines(axes[1], t, np.degrees(q[:, 3:6]), _BASE_ATT, "phi (deg)")
    axes[0].set_title("Spacecraft base pose (Fig. 9)")
    return _save(fig, path)


def base_wrench(data: dict, path) -> Path | None:
    """Fig. 10: base forces F_sc and (Euler-rate) torques tau_phi."""
    got = _get(data, "base_wrench", "t", "tau")
    if got is None:
        return None
    t, tau = got
    fig, axes = plt.subplots(2, 1, figsize=(6, 5), sharex=True)
    _lines(axes[0], t, tau[:, :3], ("Fx", "Fy", "Fz"), "F_sc (N)")
    _lines(axes[1], t, tau[:, 3:6], _BASE_ATT, "tau_phi (N m)")
    axes[0].set_title("Spacecraft base forces and torques (Fig. 10)")
    return _save(fig, path)


def joint_velocities(data: dict, path) -> Path | None:
    """Fig. 11: joint velocities."""
    got = _get(data, "joint_velocities", "t", "qdot")
    if got is None:
        return None
    t, v = got
    fig, ax = plt.subplots(figsize=(6, 3.5))
    _lines(ax, t, v[:, 6:], _JOINTS, "theta_dot (rad/s)")
    ax.set_title("Joint velocities (Fig. 11)")
    return _save(fig, path)


def base_velocities(data: dict, path) -> Path | None:
    """Fig. 12: base linear velocity and Euler-angle rates."""
    got = _get(data, "base_velocities", "t", "qdot")
    if got is None:
        return None
    t, v = got
    fig, axes = plt.subplots(2, 1, figsize=(6, 5), sharex=True)
    _lines(axes[0], t, v[:, :3], _BASE_POS, "r_T_dot (m/s)")
    _lines(axes[1], t, v[:, 3:6], _BASE_ATT, "phi_dot (rad/s)")
    axes[0].set_title("Spacecraft base velocities (Fig. 12)")
    return _save(fig, path)


def ee_path(data: dict, path) -> Path | None:
    """Fig. 13: the EE Cartesian path in 3-D with the grasp point."""
    got = _get(data, "ee_path", "ee_pos")
    if got is None:
        return None
    (p,) = got
    fig = plt.figure(figsize=(5.5, 5))
    ax = fig.add_subplot(projection="3d")
    ax.plot(p[:, 0], p[:, 1], p[:, 2], label="EE path")
    ax.scatter(*p[0], color="g", label="start")
    if data.get("goal") is not None:
        g = np.asarray(data["goal"], float)
        ax.scatter(*g, color="r", marker="x", s=60, label="grasp point")
    for c, r in zip(data.get("obstacle_centers", []), data.get("obstacle_radii", []), strict=False):
        ax.scatter(*c, color="k", s=max(20.0, 4000 * r), alpha=0.4, label="obstacle")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")
    ax.legend(fontsize=7)
    ax.set_title("End-effector path (Fig. 13)")
    return _save(fig, path)


def coupling_wrench(data: dict, path) -> Path | None:
    """Fig. 14: base forces and torques generated by the dynamic coupling."""
    got = _get(data, "coupling_wrench", "t", "coupling_wrench")
    if got is None:
        return None
    t, w = got
    fig, axes = plt.subplots(2, 1, figsize=(6, 5), sharex=True)
    _lines(axes[0], t, w[:, :3], ("Fx", "Fy", "Fz"), "f_coup force (N)")
    _lines(axes[1], t, w[:, 3:6], _BASE_ATT, "f_coup torque (N m)")
    axes[0].set_title("Coupling wrench on the base (Fig. 14)")
    return _save(fig, path)


def coupling_pose(data: dict, path) -> Path | None:
    """Fig. 15: base position and attitude generated by the coupling (integral of X_dot_coup)."""
    got = _get(data, "coupling_pose", "t", "coupling_velocity")
    if got is None:
        return None
    t, v = got
    dt = np.diff(t, prepend=t[0] - (t[1] - t[0] if len(t) > 1 else 0.1))
    x = np.cumsum(v * dt[:, None], axis=0)
    fig, axes = plt.subplots(2, 1, figsize=(6, 5), sharex=True)
    _lines(axes[0], t, x[:, :3], _BASE_POS, "position (m)")
    _lines(axes[1], t, np.degrees(x[:, 3:6]), _BASE_ATT, "attitude (deg)")
    axes[0].set_title("Coupling-induced base pose (Fig. 15)")
    return _save(fig, path)


def tracking_errors(data: dict, path) -> Path | None:
    """Fig. 16: tracking errors q - q_d of the controller (base position and joints)."""
    got = _get(data, "tracking_errors", "t", "tracking_error")
    if got is None:
        return None
    t, e = got
    fig, axes = plt.subplots(2, 1, figsize=(6, 5), sharex=True)
    _lines(axes[0], t, e[:, :3], _BASE_POS, "base error (m)")
    _lines(axes[1], t, e[:, 6:], _JOINTS, "joint error (rad)")
    axes[0].set_title(f"Tracking errors, {data.get('tracking', '')} (Fig. 16)")
    return _save(fig, path)


def dt_vs_dct(data_dt: dict, data_dct: dict, path) -> Path | None:
    """Fig. 17: base forces and torques under direct (a) and dynamic-coupling (b) tracking."""
    a = _get(data_dt, "dt_vs_dct", "t", "tau")
    b = _get(data_dct, "dt_vs_dct", "t", "tau")
    if a is None or b is None:
        return None
    fig, axes = plt.subplots(2, 2, figsize=(10, 5), sharex="col")
    for col, ((t, tau), name, data) in enumerate(((a, "DT", data_dt), (b, "DCT", data_dct))):
        _lines(axes[0, col], t, tau[:, :3], ("Fx", "Fy", "Fz"), "F_sc (N)")
        _lines(axes[1, col], t, tau[:, 3:6], _BASE_ATT, "tau_phi (N m)")
        fuel = data.get("summary", {}).get("fuel_used")
        axes[0, col].set_title(
            f"({'ab'[col]}) {name}" + (f", fuel {fuel:.3g} kg" if fuel is not None else "")
        )
    return _save(fig, path)


def _clearance_axes(ax, data: dict, title: str) -> bool:
    key = "obstacle_clearance" if len(data.get("obstacle_clearance", ())) else "clearance"
    got = _get(data, "obstacle_distances", "t", key)
    if got is None:
        return False
    t, c = got
    names = data.get("body_names") or ("base", *(f"link{i}" for i in range(1, c.shape[1])))
    _lines(ax, t, c, tuple(names)[: c.shape[1]], "clearance (m)")
    th = data.get("thresholds", {})
    for name, style in (("d_sphere", "--"), ("d_critical", ":")):
        if name in th:
            ax.axhline(th[name], color="k", ls=style, lw=0.8, label=name)
    ax.set_ylim(0, min(1.0, float(np.nanmax(c[np.isfinite(c)])) * 1.05 + 1e-3))
    ax.legend(fontsize=7, ncol=3)
    ax.set_title(title + ("" if key == "obstacle_clearance" else " (to obstacles and target)"), fontsize=9)
    return True


def obstacle_distances(data: dict, path, data_without_avoidance: dict | None = None) -> Path | None:
    """Figs. 18/19: clearance of every body to the obstacles, with the warning and keep-out radii; with
    ``data_without_avoidance`` a second panel shows the same task with the obstacle constraint disabled."""
    n = 1 if data_without_avoidance is None else 2
    fig, axes = plt.subplots(1, n, figsize=(6 * n, 3.5), squeeze=False, sharey=True)
    if not _clearance_axes(axes[0, 0], data, "(Fig. 18) with collision avoidance"):
        plt.close(fig)
        return None
    if data_without_avoidance is not None:
        _clearance_axes(axes[0, 1], data_without_avoidance, "(Fig. 19) obstacle constraint disabled")
    return _save(fig, path)


def manipulability(data: dict, path, data_without_f2: dict | None = None) -> Path | None:
    """Fig. 20: manipulability M with (and optionally without) the f2 objective."""
    got = _get(data, "manipulability", "t", "manipulability")
    if got is None:
        return None
    t, m = got
    fig, ax = plt.subplots(figsize=(6, 3.5))
    ax.plot(t, m, label="with f2")
    if data_without_f2 is not None:
        other = _get(data_without_f2, "manipulability", "t", "manipulability")
        if other is not None:
            ax.plot(other[0], other[1], label="without f2")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("M")
    ax.grid(True, alpha=0.3)
    ax.legend()
    ax.set_title("Manipulability (Fig. 20)")
    return _save(fig, path)


SINGLE = {
    "fig06_distance": distance,
    "fig07_joints": joints,
    "fig08_joint_torques": joint_torques,
    "fig09_base_pose": base_pose,
    "fig10_base_wrench": base_wrench,
    "fig11_joint_velocities": joint_velocities,
    "fig12_base_velocities": base_velocities,
    "fig13_ee_path": ee_path,
    "fig14_coupling_wrench": coupling_wrench,
    "fig15_coupling_pose": coupling_pose,
    "fig16_tracking_errors": tracking_errors,
    "fig18_obstacle_distances": obstacle_distances,
}


def make_all(
    data: dict[str, Any],
    out_dir: str | Path,
    other_tracking: dict | None = None,
    without_f2: dict | None = None,
    skip: Sequence[str] = (),
    without_avoidance: dict | None = None,
) -> list[Path]:
    """Every figure the log allows, as ``out_dir/figNN_name.png``; returns the written paths.

    Args:
        data: the episode log.
        out_dir: output folder.
        other_tracking: a log of the same task with the other tracking mode (for Fig. 17).
        without_f2: a log of the same task with w2 = 0 (for Fig. 20).
        skip: figure names to leave out.
        without_avoidance: a log of the same task with the obstacle constraint disabled (Fig. 19 panel).
    """
    out = Path(out_dir)
    paths = []
    for name, fn in SINGLE.items():
        if name in skip:
            continue
        if name == "fig18_obstacle_distances" and len(data.get("obstacle_centers", ())) == 0:
            log.info("figure %s skipped: the episode has no obstacles", name)
            continue
        if name == "fig18_obstacle_distances":
            p = fn(data, out / f"{name}.png", without_avoidance)
        else:
            p = fn(data, out / f"{name}.png")
        if p is not None:
            paths.append(p)
    p = manipulability(data, out / "fig20_manipulability.png", without_f2)
    if p is not None:
        paths.append(p)
    if other_tracking is not None:
        pair = (data, other_tracking) if data.get("tracking") == "DT" else (other_tracking, data)
        p = dt_vs_dct(*pair, out / "fig17_dt_vs_dct.png")
        if p is not None:
            paths.append(p)
    return paths


__all__ = ["SINGLE", "make_all", "dt_vs_dct", "manipulability"]
