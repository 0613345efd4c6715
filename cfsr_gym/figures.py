"""Figures of the paper (Seddaoui & Saaj, Figs. 6–20) from an episode's time series: the one set of them.

The planner CLI draws them one PNG a figure from its episode log (:func:`make_all`, the log of
:func:`planners.run.plan_episode`); the evaluation draws the same panels into one overview a run
(:func:`overview`, from :func:`training.plots.figure_data` of an :class:`~training.evaluate.EpisodeLog`).
Both give a mapping of the keys below to series: rows indexed by time ``t``; a series with one row fewer
than ``t`` is per step (the reset state has none) and is drawn against ``t[1:]``. Each figure is a stack of
:class:`Panel`\\ s (a time series of some columns of one key, or a distance, clearance, manipulability or
EE-path panel); a figure whose key is missing (e.g. an env that does not report torques) is skipped with a
logged note. The figures from ``distance`` to ``tracking_errors`` are the :class:`PaperFigure`\\ s of
:data:`FIGURES`. Drawing is matplotlib's object API (no pyplot state, no display).

=============================  =========  ===================================================
figure                         paper      log keys
=============================  =========  ===================================================
``distance``                   Fig. 6     t, d
``joints``                     Fig. 7     t, q
``joint_torques``              Fig. 8     t, tau (or effort)
``base_pose``                  Fig. 9     t, q
``base_wrench``                Fig. 10    t, tau (or effort: the physical torque n_sc)
``joint_velocities``           Fig. 11    t, qdot
``base_velocities``            Fig. 12    t, qdot
``ee_path``                    Fig. 13    ee_pos, goal (obstacle_centers, obstacle_radii)
``coupling_wrench``            Fig. 14    t, coupling_wrench
``coupling_pose``              Fig. 15    t, coupling_velocity (integrated)
``tracking_errors``            Fig. 16    t, tracking_error
:func:`dt_vs_dct`              Fig. 17    two logs: t, tau
:func:`obstacle_distances`     Figs 18/19 t, obstacle_clearance or clearance (thresholds, body_names)
:func:`manipulability`         Fig. 20    t, manipulability (optionally a log without f2)
=============================  =========  ===================================================
"""

from __future__ import annotations

import logging
from abc import ABC, abstractmethod
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure

log = logging.getLogger(__name__)

_BASE_POS = ("x", "y", "z")
_BASE_ATT = ("phi_z", "phi_y", "phi_x")
_FORCES = ("Fx", "Fy", "Fz")
#: Labels of the joint columns: theta1 .. theta<n> for an arm of n joints.
JOINTS = None


def _get(data: Mapping, figure: str, *keys: str) -> list[np.ndarray] | None:
    out = []
    for k in keys:
        v = data.get(k)
        if v is None or (hasattr(v, "__len__") and len(v) == 0):
            log.info("figure %s skipped: the log has no %r", figure, k)
            return None
        out.append(np.asarray(v, dtype=float))
    return out


def _first_key(data: Mapping, keys: Sequence[str]) -> str:
    """The first of ``keys`` the log has (else the first, to name what is missing)."""
    return next((k for k in keys if data.get(k) is not None and len(data[k])), keys[0])


def _time(t: np.ndarray, y: np.ndarray) -> np.ndarray:
    """The times of a series: ``t``, or ``t[1:]`` for a per-step series (one row fewer than ``t``)."""
    return t[1:] if len(y) == len(t) - 1 else t


def _lines(ax, t, y, labels, ylabel) -> None:
    if y.ndim == 1:
        ax.plot(t, y)
    else:
        if labels is JOINTS:
            labels = tuple(f"theta{i}" for i in range(1, y.shape[1] + 1))
        for i, lab in enumerate(labels):
            ax.plot(t, y[:, i], label=lab)
        ax.legend(fontsize=7, ncol=3)
    ax.set_xlabel("time (s)")
    ax.set_ylabel(ylabel)
    ax.grid(True, alpha=0.3)


def _save(fig: Figure, path: str | Path, dpi: int = 110) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    return path


# ---------------------------------------------------------------------------------------------- panels
class Panel(ABC):
    """One axes of a figure; :meth:`draw` returns False (and draws nothing) when the log lacks its data."""

    projection: str | None = None

    @abstractmethod
    def draw(self, ax, data: Mapping, figure: str) -> bool:
        """Draw the panel on ``ax`` from the figure data; False where the data is missing."""


@dataclass(frozen=True)
class Series(Panel):
    """Columns ``cols`` (None: all) of the first present of ``keys`` against time (a 1-D series: one line).

    ``ylabel``: the axis label, per key where it is a mapping; ``labels``: the columns' (default
    :data:`JOINTS`: theta1..n), per key where a mapping; ``degrees``: drawn in degrees; ``integrate``: the
    running integral over time (a pose from a velocity); ``logy``: a log scale.
    """

    keys: tuple[str, ...]
    ylabel: str | Mapping[str, str]
    cols: slice | None = None
    labels: Any = JOINTS
    degrees: bool = False
    integrate: bool = False
    logy: bool = False

    def draw(self, ax, data: Mapping, figure: str) -> bool:
        key = _first_key(data, self.keys)
        got = _get(data, figure, "t", key)
        if got is None:
            return False
        t, y = got
        t = _time(t, y)
        if self.integrate:
            dt = np.diff(t, prepend=t[0] - (t[1] - t[0] if len(t) > 1 else 0.1))
            y = np.cumsum(y * dt[:, None], axis=0)
        y = y[:, self.cols] if y.ndim == 2 and self.cols is not None else y
        if self.degrees:
            y = np.degrees(y)
        ylabel = self.ylabel[key] if isinstance(self.ylabel, Mapping) else self.ylabel
        labels = self.labels[key] if isinstance(self.labels, Mapping) else self.labels
        _lines(ax, t, y, labels, ylabel)
        if self.logy:
            ax.set_yscale("log")
            ax.grid(True, which="both", alpha=0.3)
        return True


@dataclass(frozen=True)
class Clearance(Panel):
    """Figs. 18/19: every body's clearance to the obstacles (to obstacles and target where the log has
    only that), with the warning and keep-out radii."""

    title: str = ""

    def draw(self, ax, data: Mapping, figure: str) -> bool:
        key = "obstacle_clearance" if len(data.get("obstacle_clearance", ())) else "clearance"
        got = _get(data, figure, "t", key)
        if got is None:
            return False
        t, c = got
        names = data.get("body_names") or ("base", *(f"link{i}" for i in range(1, c.shape[1])))
        _lines(ax, _time(t, c), c, tuple(names)[: c.shape[1]], "clearance (m)")
        th = data.get("thresholds", {})
        for name, style in (("d_sphere", "--"), ("d_critical", ":")):
            if name in th:
                ax.axhline(th[name], color="k", ls=style, lw=0.8, label=name)
        ax.set_ylim(0, min(1.0, float(np.nanmax(c[np.isfinite(c)])) * 1.05 + 1e-3))
        ax.legend(fontsize=7, ncol=3)
        if self.title:
            suffix = "" if key == "obstacle_clearance" else " (to obstacles and target)"
            ax.set_title(self.title + suffix, fontsize=9)
        return True


@dataclass(frozen=True)
class EEPath(Panel):
    """Fig. 13: the EE path in 3-D with its start, the grasp point and the obstacles."""

    projection = "3d"

    def draw(self, ax, data: Mapping, figure: str) -> bool:
        got = _get(data, figure, "ee_pos")
        if got is None:
            return False
        (p,) = got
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
        return True


# --------------------------------------------------------------------------------------------- figures
_TORQUE = ("tau", "effort")
_BASE_TORQUE_LABEL = {"tau": "tau_phi (N m)", "effort": "n_sc (N m)"}
_BASE_TORQUE_COLS = {"tau": _BASE_ATT, "effort": ("n_x", "n_y", "n_z")}


@dataclass(frozen=True)
class PaperFigure:
    """A paper figure: its title (``{tracking}`` filled from the log) and its panels, stacked."""

    name: str
    title: str
    panels: tuple[Panel, ...]

    def draw(self, data: Mapping, path) -> Path | None:
        """The figure of ``data`` as the PNG ``path``; None when the log lacks a key it needs."""
        n = len(self.panels)
        if any(p.projection for p in self.panels):
            fig = Figure(figsize=(5.5, 5 * n))
            axes = [fig.add_subplot(n, 1, i + 1, projection=p.projection) for i, p in enumerate(self.panels)]
        else:
            fig = Figure(figsize=(6, 3.5) if n == 1 else (6, 5))
            axes = list(fig.subplots(n, 1, sharex=True, squeeze=False)[:, 0])
        for ax, panel in zip(axes, self.panels):
            if not panel.draw(ax, data, self.name):
                return None
        axes[0].set_title(self.title.format(tracking=data.get("tracking", "")))
        return _save(fig, path)


def _base(
    keys, top: str, bottom, top_labels=_BASE_POS, bottom_labels=_BASE_ATT, **kw
) -> tuple[Series, Series]:
    """The two panels of a base quantity: translation (columns 0-2) over rotation (3-5, ``degrees`` there)."""
    deg = kw.pop("degrees", False)
    return (
        Series(keys, top, slice(0, 3), top_labels, **kw),
        Series(keys, bottom, slice(3, 6), bottom_labels, degrees=deg, **kw),
    )


FIGURES: dict[str, PaperFigure] = {
    f.name: f
    for f in (
        PaperFigure("distance", "EE to grasp point distance (Fig. 6)", (Series(("d",), "d (m)", logy=True),)),
        PaperFigure(
            "joints",
            "Arm joints (Fig. 7)",
            (Series(("q",), "joint angle (deg)", slice(6, None), degrees=True),),
        ),
        PaperFigure(
            "joint_torques", "Joint torques (Fig. 8)", (Series(_TORQUE, "torque (N m)", slice(6, None)),)
        ),
        PaperFigure(
            "base_pose", "Spacecraft base pose (Fig. 9)", _base(("q",), "r_T (m)", "phi (deg)", degrees=True)
        ),
        PaperFigure(
            "base_wrench",
            "Spacecraft base forces and torques (Fig. 10)",
            _base(_TORQUE, "F_sc (N)", _BASE_TORQUE_LABEL, _FORCES, _BASE_TORQUE_COLS),
        ),
        PaperFigure(
            "joint_velocities",
            "Joint velocities (Fig. 11)",
            (Series(("qdot",), "theta_dot (rad/s)", slice(6, None)),),
        ),
        PaperFigure(
            "base_velocities",
            "Spacecraft base velocities (Fig. 12)",
            _base(("qdot",), "r_T_dot (m/s)", "phi_dot (rad/s)"),
        ),
        PaperFigure("ee_path", "End-effector path (Fig. 13)", (EEPath(),)),
        PaperFigure(
            "coupling_wrench",
            "Coupling wrench on the base (Fig. 14)",
            _base(("coupling_wrench",), "f_coup force (N)", "f_coup torque (N m)", _FORCES),
        ),
        PaperFigure(
            "coupling_pose",
            "Coupling-induced base pose (Fig. 15)",
            _base(("coupling_velocity",), "position (m)", "attitude (deg)", degrees=True, integrate=True),
        ),
        PaperFigure(
            "tracking_errors",
            "Tracking errors, {tracking} (Fig. 16)",
            (
                Series(("tracking_error",), "base error (m)", slice(0, 3), _BASE_POS),
                Series(("tracking_error",), "joint error (rad)", slice(6, None)),
            ),
        ),
    )
}
_MANIPULABILITY = Series(("manipulability",), "M")
_FUEL = Series(("fuel_used",), "fuel used (kg)")


def dt_vs_dct(data_dt: Mapping, data_dct: Mapping, path) -> Path | None:
    """Fig. 17: base forces and torques under direct (a) and dynamic-coupling (b) tracking."""
    fig = Figure(figsize=(10, 5))
    axes = fig.subplots(2, 2, sharex="col")
    for col, (name, data) in enumerate((("DT", data_dt), ("DCT", data_dct))):
        for row, panel in enumerate(FIGURES["base_wrench"].panels):
            if not panel.draw(axes[row, col], data, "dt_vs_dct"):
                return None
        fuel = data.get("summary", {}).get("fuel_used")
        axes[0, col].set_title(
            f"({'ab'[col]}) {name}" + (f", fuel {fuel:.3g} kg" if fuel is not None else "")
        )
    return _save(fig, path)


def obstacle_distances(data: Mapping, path, data_without_avoidance: Mapping | None = None) -> Path | None:
    """Figs. 18/19: clearance of every body to the obstacles, with the warning and keep-out radii; with
    ``data_without_avoidance`` a second panel shows the same task with the obstacle constraint disabled."""
    n = 1 if data_without_avoidance is None else 2
    fig = Figure(figsize=(6 * n, 3.5))
    axes = fig.subplots(1, n, squeeze=False, sharey=True)
    if not Clearance("(Fig. 18) with collision avoidance").draw(axes[0, 0], data, "obstacle_distances"):
        return None
    if data_without_avoidance is not None:
        Clearance("(Fig. 19) obstacle constraint disabled").draw(
            axes[0, 1], data_without_avoidance, "obstacle_distances"
        )
    return _save(fig, path)


def manipulability(data: Mapping, path, data_without_f2: Mapping | None = None) -> Path | None:
    """Fig. 20: manipulability M with (and optionally without) the f2 objective."""
    fig = Figure(figsize=(6, 3.5))
    ax = fig.add_subplot()
    if not _MANIPULABILITY.draw(ax, data, "manipulability"):
        return None
    ax.lines[0].set_label("with f2")
    if data_without_f2 is not None:
        _MANIPULABILITY.draw(ax, data_without_f2, "manipulability")
        ax.lines[-1].set_label("without f2")
    ax.legend()
    ax.set_title("Manipulability (Fig. 20)")
    return _save(fig, path)


#: The one-figure PNGs of :func:`make_all` (Fig. 17 and 20, which take a second log, are drawn apart).
SINGLE = {
    **{
        f"fig{n:02d}_{name}": FIGURES[name].draw
        for n, name in enumerate(
            (
                "distance",
                "joints",
                "joint_torques",
                "base_pose",
                "base_wrench",
                "joint_velocities",
                "base_velocities",
                "ee_path",
                "coupling_wrench",
                "coupling_pose",
                "tracking_errors",
            ),
            start=6,
        )
    },
    "fig18_obstacle_distances": obstacle_distances,
}


def make_all(
    data: Mapping[str, Any],
    out_dir: str | Path,
    other_tracking: Mapping | None = None,
    without_f2: Mapping | None = None,
    skip: Sequence[str] = (),
    without_avoidance: Mapping | None = None,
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


def overview(data: Mapping[str, Any], path, title: str = "", n_cols: int = 4) -> Path:
    """Every panel of the paper figures (Figs. 6–16, 18, 20, the fuel used) in one grid: one run at a
    glance. A panel the log has no data for stays empty under its title."""
    panels = [(f.title, p) for f in FIGURES.values() if f.name != "ee_path" for p in f.panels]
    panels += [
        ("Clearance per body (Figs. 18/19)", Clearance()),
        ("Manipulability (Fig. 20)", _MANIPULABILITY),
    ]
    panels += [("Fuel used", _FUEL), (FIGURES["ee_path"].title, EEPath())]
    n_rows = -(-len(panels) // n_cols)
    fig = Figure(figsize=(4.5 * n_cols, 3 * n_rows))
    for i, (name, panel) in enumerate(panels):
        ax = fig.add_subplot(n_rows, n_cols, i + 1, projection=panel.projection)
        panel.draw(ax, data, name)
        ax.set_title(name.format(tracking=data.get("tracking", "")), fontsize=9)
        ax.tick_params(labelsize=7)
    if title:
        fig.suptitle(title)
    return _save(fig, path, dpi=80)


__all__ = [
    "FIGURES",
    "JOINTS",
    "SINGLE",
    "Clearance",
    "EEPath",
    "Panel",
    "PaperFigure",
    "Series",
    "dt_vs_dct",
    "make_all",
    "manipulability",
    "obstacle_distances",
    "overview",
]
