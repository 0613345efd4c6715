"""Plots of training and evaluation (matplotlib, headless ``Agg`` backend).

* :func:`plot_reach_curves`: ``reach_curve.csv`` of training runs (one per seed) → success at 5 mm / 1 cm /
  5 cm against env steps and wall-clock time, mean and min–max over seeds, per algorithm.
* :func:`evaluation_plots`: what ``cfsr-evaluate`` writes to ``plots/``: d vs time per task (all agents),
  success-rate and fuel bars per agent × env, the EE paths in 3-D per task, and one multi-panel episode
  figure per agent for the first task (:func:`plot_episode`: the panels of the paper figures of
  :mod:`cfsr_gym.figures`, the ones ``cfsr-plan`` draws one by one).
"""

from __future__ import annotations

import csv
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from cfsr_gym.figures import overview  # noqa: E402
from training.agents import _zoo_yaml  # noqa: E402
from training.cli import slug  # noqa: E402


def run_label(curve: Path, k: int) -> str:
    """``seed<S>_<run folder>`` for a run's curve, S its zoo seed (``args.yml`` beside it), else its index."""
    seeds = [_zoo_yaml(p).get("seed") for p in sorted(curve.parent.glob("*/args.yml"))]
    seed = seeds[0] if seeds and seeds[0] is not None else k
    return f"seed{seed}_{curve.parent.name}"


def read_curve(csv_path: str | Path) -> dict[str, np.ndarray]:
    """Columns of a ``reach_curve.csv`` (:class:`training.callbacks.ReachCurveCallback`) as float arrays."""
    with open(csv_path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    if not rows:
        raise ValueError(f"{csv_path} has no rows")
    try:
        return {k: np.array([float(r[k]) for r in rows]) for k in rows[0]}
    except ValueError as exc:
        raise ValueError(f"{csv_path}: not a numeric learning curve ({exc})") from None


CURVE_THRESHOLDS = (("success_5mm", "5 mm"), ("success_1cm", "1 cm"), ("success_5cm", "5 cm"))


def aggregate_curves(paths: list[str | Path]) -> dict[str, np.ndarray]:
    """Mean, min and max over seeds (one ``reach_curve.csv`` each), linearly interpolated onto the union of
    their evaluation steps up to the shortest run's last one; ``wall_s`` is the mean over seeds."""
    curves = [read_curve(p) for p in paths]
    end = min(c["timesteps"][-1] for c in curves)
    grid = np.unique(np.concatenate([c["timesteps"] for c in curves]))
    grid = grid[grid <= end]

    def on_grid(c, key):
        return np.interp(grid, c["timesteps"], c[key])

    out = {"timesteps": grid, "wall_s": np.mean([on_grid(c, "wall_s") for c in curves], 0)}
    for key in ("success_5mm", "success_1cm", "success_5cm", "collision", "final_d_mean_m"):
        stack = np.array([on_grid(c, key) for c in curves])
        out[key], out[key + "_min"], out[key + "_max"] = stack.mean(0), stack.min(0), stack.max(0)
    out["n_seeds"] = np.array(len(curves))
    return out


def steps_in_thousands(axes) -> None:
    """Env-step axes ticked in thousands (``150k``), so six-digit ticks do not run into each other."""
    import matplotlib.ticker

    for ax in np.atleast_1d(axes):
        ax.xaxis.set_major_formatter(matplotlib.ticker.FuncFormatter(lambda v, _: f"{v / 1000:g}k"))


def plot_reach_curves(runs: dict[str, list[str | Path]], png_path: str | Path, title: str = "") -> Path:
    """Success rate at 5 mm / 1 cm / 5 cm (mean over seeds, min–max band) against env steps (top row)
    and wall-clock hours (bottom row), one colour per label (algorithm); ``runs``: label → CSV paths."""
    fig, axes = plt.subplots(2, 3, figsize=(14, 7), sharey=True)
    for label, paths in runs.items():
        c = aggregate_curves(paths)
        name = f"{label} ({int(c['n_seeds'])} seed{'s' if int(c['n_seeds']) > 1 else ''})"
        for col, (key, thr) in enumerate(CURVE_THRESHOLDS):
            for row, x in enumerate((c["timesteps"], c["wall_s"] / 3600.0)):
                ax = axes[row, col]
                (line,) = ax.plot(x, c[key], "o-", ms=3, label=name)
                ax.fill_between(x, c[key + "_min"], c[key + "_max"], color=line.get_color(), alpha=0.2)
                ax.set_title(f"success at {thr}" if row == 0 else "")
                ax.set_xlabel("env steps" if row == 0 else "wall-clock (h, 2-core CPU)")
                ax.grid(alpha=0.3)
    steps_in_thousands(axes[0])
    for ax in axes[:, 0]:
        ax.set_ylabel("success rate (validation tasks)")
        ax.set_ylim(-0.05, 1.05)
    axes[0, 0].legend(loc="upper left", fontsize=8)
    return _save(fig, png_path, title or "learning curves")


def _save(fig, png_path: str | Path, title: str) -> Path:
    """Title, lay out, write (creating the folder) and close a figure; its path."""
    fig.suptitle(title)
    fig.tight_layout()
    png_path = Path(png_path)
    png_path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(png_path, dpi=100)
    plt.close(fig)
    return png_path


def monitor_returns(run_dir: str | Path, bins: int = 40) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """Training-episode returns of a zoo run (its ``*.monitor.csv``, one per env): (env steps at each bin's
    end, wall-clock s, mean return in the bin), the episodes of all envs merged in time order; None
    without monitor files."""
    files = sorted(Path(run_dir).glob("*.monitor.csv"))
    if not files:
        return None
    r, n, t = [], [], []
    for f in files:
        data = np.genfromtxt(f, delimiter=",", skip_header=2, ndmin=2)
        if data.size:
            r.append(data[:, 0]), n.append(data[:, 1]), t.append(data[:, 2])
    if not r:
        return None
    order = np.argsort(np.concatenate(t))
    ret, length, wall = (np.concatenate(x)[order] for x in (r, n, t))
    steps = np.cumsum(length)
    edges = np.linspace(0, len(ret), min(bins, len(ret)) + 1).astype(int)
    means = np.array([ret[a:b].mean() for a, b in zip(edges[:-1], edges[1:], strict=True)])
    ends = edges[1:] - 1
    return steps[ends], wall[ends], means


#: Panels of :func:`plot_safety_curves`: (curve column or "return", title, y label).
SAFETY_PANELS = (
    ("safe_success", "safe success (validation)", "rate"),
    ("cost_mean", "episode cost (validation)", "cost steps per episode"),
    ("return", "training return (zoo monitor)", "mean return"),
)


def plot_safety_curves(
    runs: dict[str, list[str | Path]], png_path: str | Path, title: str = "", cost_limit: float | None = None
) -> Path:
    """Safe success and mean episode cost on the validation tasks (``reach_curve.csv``) and the training
    return (zoo's monitor files beside it) against env steps (top row) and wall-clock hours (bottom row);
    one line per run, named ``label seed<S>`` (S from the run's ``args.yml``), ``runs``: label -> CSVs."""

    fig, axes = plt.subplots(2, 3, figsize=(15, 7))
    for label, paths in runs.items():
        for k, path in enumerate(paths):
            c = read_curve(path)
            name = f"{label} {run_label(Path(path), k).split('_')[0]}"
            mon = monitor_returns(Path(path).parent)
            color = None
            for col, (key, head, ylab) in enumerate(SAFETY_PANELS):
                if key == "return":
                    if mon is None:
                        continue
                    xs, y = (mon[0], mon[1]), mon[2]
                elif key in c:
                    xs, y = (c["timesteps"], c["wall_s"]), c[key]
                else:
                    continue
                for row, x in enumerate(xs):
                    ax = axes[row, col]
                    x = x if row == 0 else x / 3600.0  # both clocks start with the run
                    (line,) = ax.plot(x, y, "o-" if key != "return" else "-", ms=3, color=color, label=name)
                    color = line.get_color()
                    ax.set_title(head if row == 0 else "")
                    ax.set_xlabel("env steps" if row == 0 else "wall-clock (h, 2-core CPU)")
                    ax.set_ylabel(ylab)
                    ax.grid(alpha=0.3)
    steps_in_thousands(axes[0])
    for row in range(2):
        axes[row, 0].set_ylim(-0.05, 1.05)
        if cost_limit is not None:
            axes[row, 1].axhline(cost_limit, color="k", ls="--", lw=1, label="cost limit")
    axes[0, 0].legend(loc="lower left", fontsize=8)  # safe success sits near the top
    axes[0, 1].legend(loc="upper right", fontsize=8)
    return _save(fig, png_path, title or "safety learning curves")


def _task_key(log) -> tuple:
    return (log.env_id, log.tracking, log.seed)


def plot_distance(logs: list, path: Path, title: str) -> None:
    fig, ax = plt.subplots(figsize=(6.5, 4))
    for log in logs:
        ax.semilogy(log.t, np.maximum(log.array("d"), 1e-5), label=log.agent)
    for thr in (0.0025, 0.005, 0.01, 0.05):
        ax.axhline(thr, color="gray", ls=":", lw=0.7)
    ax.set(xlabel="t (s)", ylabel="d (m)", title=title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def plot_ee_paths(logs: list, path: Path, title: str) -> None:
    fig = plt.figure(figsize=(6, 5))
    ax = fig.add_subplot(projection="3d")
    for log in logs:
        ee = log.array("ee")
        ax.plot(ee[:, 0], ee[:, 1], ee[:, 2], label=log.agent)
        ax.scatter(*ee[0], marker="o", s=15)
    goal = np.asarray(logs[0].goal)
    ax.scatter(*goal, marker="*", s=120, color="k", label="grasp point")
    u, w = np.meshgrid(np.linspace(0, 2 * np.pi, 16), np.linspace(0, np.pi, 9))

    def sphere(c, r, **kw):
        ax.plot_wireframe(
            c[0] + r * np.cos(u) * np.sin(w),
            c[1] + r * np.sin(u) * np.sin(w),
            c[2] + r * np.cos(w),
            lw=0.5,
            **kw,
        )

    for o in logs[0].obstacles:
        name = o.get("name", "obstacle")
        if "center" in o and "radius" in o:  # spheres at their true size
            sphere(np.asarray(o["center"]), float(o["radius"]), color="r", alpha=0.6, label=name)
        elif "center" in o and "extents" in o:  # boxes: their 12 edges
            c, half = np.asarray(o["center"]), 0.5 * np.asarray(o["extents"])
            rot = np.asarray(o.get("rotation", np.eye(3)))
            corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * half
            pts = c + corners @ rot.T
            for a in range(8):
                for b in range(a + 1, 8):
                    if np.count_nonzero(corners[a] != corners[b]) == 1:
                        ax.plot(*pts[[a, b]].T, color="r", lw=0.8, alpha=0.8, label=name if a == 0 else None)
                        name = None
        elif "bounding_center" in o:  # meshes: their bounding sphere
            sphere(
                np.asarray(o["bounding_center"]),
                float(o["bounding_radius"]),
                color="0.5",
                alpha=0.4,
                label=name,
            )
    _draw_client(ax, logs[0])
    ax.set_aspect("equal", adjustable="datalim")
    ax.set(xlabel="x (m)", ylabel="y (m)", zlabel="z (m)", title=title)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def _draw_client(ax, log) -> None:
    """The shipped client (bus, array wing, docking ring) as translucent faces, when the episode's env had
    it as its target (``target_mesh="cfsr_gym:client"``), at the scenario's target centre."""
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    from cfsr_gym.client import client_mesh
    from cfsr_gym.params import ScenarioParams

    if (getattr(log, "env_kwargs", None) or {}).get("target_mesh") != "cfsr_gym:client":
        return
    mesh = client_mesh()
    mesh.apply_translation(np.asarray(ScenarioParams().target_center, dtype=float))
    ax.add_collection3d(Poly3DCollection(mesh.triangles, alpha=0.15, facecolor="0.55", edgecolor="none"))
    ax.plot([], [], color="0.55", lw=6, alpha=0.4, label="client")


def plot_bars(summary: list[dict[str, Any]], key: str, path: Path, ylabel: str) -> None:
    envs = list(dict.fromkeys(f"{r['env']} {r['tracking']}" for r in summary))
    agents = list(dict.fromkeys(r["agent"] for r in summary))
    width = 0.8 / max(len(agents), 1)
    fig, ax = plt.subplots(figsize=(max(6, 1.6 * len(envs)), 4))
    x = np.arange(len(envs))
    for i, agent in enumerate(agents):
        vals = []
        for env in envs:
            match = [r for r in summary if r["agent"] == agent and f"{r['env']} {r['tracking']}" == env]
            vals.append(match[0][key] if match else np.nan)
        ax.bar(x + i * width - 0.4 + width / 2, vals, width, label=agent)
    ax.set_xticks(x, [e.replace("CFSR/", "") for e in envs], rotation=20, fontsize=8)
    ax.set(ylabel=ylabel)
    ax.grid(alpha=0.3, axis="y")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def figure_data(log) -> dict[str, Any]:
    """An :class:`~training.evaluate.EpisodeLog` as the series of :mod:`cfsr_gym.figures` (reset state and
    T steps, per-step series one row shorter; the base torque is the physical ``effort``)."""
    q = log.array("q")
    nq = q.shape[1]  # 6 + n joints
    spheres = [o for o in log.obstacles if "center" in o and "radius" in o]
    data: dict[str, Any] = {
        "t": log.array("t"),
        "d": np.maximum(log.array("d"), 1e-5),
        "q": q,
        "qdot": log.array("v"),
        "ee_pos": log.array("ee"),
        "effort": log.array("effort").reshape(-1, nq),
        "coupling_wrench": log.array("coupling_wrench").reshape(-1, 6),
        "coupling_velocity": log.array("coupling_velocity").reshape(-1, 6),
        "tracking_error": log.array("tracking_error").reshape(-1, nq),
        "clearance": np.minimum(log.array("clearance"), 2.0),
        "manipulability": log.array("manipulability"),
        "fuel_used": log.array("fuel_used"),
        "goal": np.asarray(log.goal, dtype=float),
        "obstacle_centers": [o["center"] for o in spheres],
        "obstacle_radii": [o["radius"] for o in spheres],
        "tracking": log.tracking,
    }
    return data


def plot_episode(log, path: Path) -> Path:
    """One figure of an episode: every panel of the paper's Figs. 6–20 (:func:`cfsr_gym.figures.overview`)."""
    title = f"{log.agent} on {log.env_id} ({log.tracking}, seed {log.seed})"
    return overview(figure_data(log), path, title)


def evaluation_plots(logs: list, summary: list[dict[str, Any]], out_dir: Path) -> Path:
    """Write every evaluation plot into ``out_dir``; returns it."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    tasks: dict[tuple, list] = {}
    for log in logs:
        tasks.setdefault(_task_key(log), []).append(log)
    for (env_id, tracking, seed), group in tasks.items():
        name = f"{slug(env_id)}__{tracking}__seed{seed}"
        title = f"{env_id} {tracking} seed {seed}"
        plot_distance(group, out_dir / f"d_vs_time__{name}.png", title)
        plot_ee_paths(group, out_dir / f"ee_path__{name}.png", title)
    plot_bars(summary, "succ 5mm", out_dir / "success_5mm.png", "success rate (final d < 5 mm)")
    plot_bars(summary, "fuel (kg)", out_dir / "fuel.png", "fuel used (kg)")
    first = next(iter(tasks.values()))
    for log in first:
        plot_episode(log, out_dir / f"episode__{slug(log.agent)}__{slug(log.env_id)}__seed{log.seed}.png")
    return out_dir


def main(argv: list[str] | None = None) -> int:
    """``python -m training.plots OUT_PNG LABEL=CSV [LABEL=CSV ...] [--title T]``: draw learning curves;
    CSVs sharing a label are seeds of one algorithm (mean and min-max band)."""
    import argparse

    p = argparse.ArgumentParser(
        prog="python -m training.plots", description="Plot reach_curve.csv learning curves over seeds."
    )
    p.add_argument("png", help="output PNG")
    p.add_argument("curves", nargs="+", metavar="LABEL=CSV", help="a reach_curve.csv and its label")
    p.add_argument("--title", default="")
    p.add_argument(
        "--safety",
        action="store_true",
        help="safe success, episode cost and training return per run instead of the success rates",
    )
    p.add_argument("--cost-limit", type=float, default=None, help="--safety: draw this cost limit")
    args = p.parse_args(argv)
    runs: dict[str, list[str]] = {}
    for item in args.curves:
        label, sep, path = item.partition("=")
        if not sep:
            p.error(f"expected LABEL=CSV, got {item!r}")
        if not Path(path).is_file():
            p.error(f"no such file {path}")
        runs.setdefault(label, []).append(path)
    try:
        if args.safety:
            print(plot_safety_curves(runs, args.png, args.title, args.cost_limit))
        else:
            print(plot_reach_curves(runs, args.png, args.title))
    except ValueError as exc:
        p.error(str(exc))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
