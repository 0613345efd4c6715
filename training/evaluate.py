"""``cfsr-evaluate``: run the planner and RL agents on identical seeded tasks and compare them (design §10).

Usage::

    cfsr-evaluate                                   # default task set (see DEFAULT_TASKS)
    cfsr-evaluate --agents planner bundled:ppo greedy logs/ppo/CFSR-RandomReach-v0_1/best_model.zip \\
        --envs CFSR/Reach-v0 CFSR/RandomReach-v0 --seeds 0 1 2 --tracking DT DCT --workers 2 -o eval_out
    cfsr-evaluate --agents greedy planner --envs CFSR/Reach-v0 --urdf my_arm.urdf   # a robot of your own

Every agent runs through :func:`log_episode`, over the project's one episode loop
(:func:`cfsr_gym.episode.run_episode`: ``agent.predict(obs, state, episode_start, deterministic=True)``) with
the recorder of an :class:`EpisodeLog`, on ``gym.make(env_id, tracking=..., **env_kwargs)`` reset with the
same seed. Episodes run in a process pool (``--workers``) or, with ``--backend ray [--address ADDR]``, as one
Ray task each on a local Ray instance or a cluster (:func:`run_tasks`); either way each worker builds its own
env and agent in :func:`run_job`, so the outputs are the same for the same arguments. A job that fails (after
Ray's ``--max-retries`` when its worker died) is reported on stderr and in ``failures.json``, the others are
still written and the exit status is 1.

Outputs in ``--output-dir``:

=======================  ===========================================================================
``episodes/*.json``      one :class:`EpisodeLog` per episode (full time series)
``episodes.csv``         one row of :func:`episode_metrics` per episode
``summary.md``           Markdown table per agent × env × tracking (:func:`summarize`); ``summary.csv``
``plots/``               d vs time per task, success and fuel bars, EE paths in 3-D, and per-agent
                         episode figures (paper Figs. 6–20 style) for the first task
``failures.json``        only when jobs failed: each failed job and why
=======================  ===========================================================================

Metric definitions (per episode; the table averages them over episodes unless stated):

* ``success_<thr>``: final d below the threshold (2.5 mm, 5 mm, 1 cm, 5 cm), no collision and no
  divergence (``diverged``: the closed loop blew up or the base reached the Euler singularity, the env's
  ``is_nonfinite`` / ``is_singular``); NaN (the table: —) for a threshold below the episode's own
  ``success_threshold``, where the env ended the episode on arrival, so the column would measure the
  arrival speed rather than accuracy;
  ``env_success`` is the env's own ``is_success`` (d < 5 mm *and* EE speed < 1 cm/s).
* ``time_to_5mm_s``: first time d < 5 mm (NaN if never; the table averages over episodes that got there).
* ``min_clearance_m``: smallest ``info["min_clearance"]`` over the episode (the table: minimum).
* ``min_obstacle_clearance_m``: smallest ``info["min_obstacle_clearance"]`` (every body's surface distance
  to the obstacles only, not the target, which the arm must approach; at agent steps) over the episode; the
  keep-out zone is breached where it falls below d_critical (0.1 m). 1e6 without obstacles (the table: —).
* ``safe_success``: final d below the episode's own ``success_threshold``, no collision, no divergence and
  ``min_obstacle_clearance_m`` never below d_critical; ``keepout_breach``: it fell below d_critical.
* ``cost``: Σ_t ``info["cost"]`` (steps that collided, diverged or were inside a keep-out zone).
* ``rms_base_pos_mm``: sqrt(mean_t ‖e_r(t)‖²) of the base position tracking error e = q − q_d (the
  closed loop's reference, not the goal) at agent steps; ``rms_joint_deg``: sqrt(mean_t mean_j e_j(t)²).
* ``m_hat_min_kg`` / ``m_hat_final_kg``: smallest and last base-mass estimate of the controller (reset state
  and agent steps); ``base_mass_final_kg``: the plant's true base mass at the end (it burns fuel).
* ``fuel_kg``: fuel used at the end. ``joint_disp_rad``: Σ_t Σ_j |Δθ_j| (over the arm's n joints).
  ``base_disp_m`` / ``base_rot_rad``:
  path length of r_T and of the Euler angles (Σ_t ‖Δr_T‖, Σ_t ‖Δφ‖). ``ee_path_m``: Σ_t ‖Δr_e‖.
* ``peak_force_n`` / ``peak_base_torque_nm`` / ``peak_joint_torque_nm``: largest per-axis magnitude over
  all inner steps (``info["effort_max"]``).
* ``compute_ms_mean`` / ``compute_ms_p95``: wall time of ``predict`` per step (the table pools all steps);
  ``rtf``: simulated seconds / wall seconds of the whole loop (predict + env step; the table: totals).
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import re
import socket
import sys
import time
import traceback
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from contextlib import ExitStack, contextmanager
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from cfsr_gym.disturbance import ROBUSTNESS_PRESETS
from cfsr_gym.episode import Recorder, Step
from cfsr_gym.episode import run_episode as run_loop
from cfsr_gym.util import jsonable
from training.cli import CLIError, check_env_id, parse_key_values, slug

#: Per-step info keys of the closed loop's step result (and their sizes, ``"nq"``: the robot's 6 + n, 12 for
#: the paper robot), logged by :func:`log_episode`.
STEP_RESULT_KEYS = (
    ("effort", "nq"),
    ("effort_max", "nq"),
    ("coupling_wrench", 6),
    ("coupling_velocity", 6),
    ("tracking_error", "nq"),
)
SUCCESS_THRESHOLDS = {"2.5mm": 0.0025, "5mm": 0.005, "1cm": 0.01, "5cm": 0.05}
PAPER_ENVS = ("CFSR/Reach-v0", "CFSR/ReachObstacle-v0")
RANDOM_ENVS = ("CFSR/RandomReach-v0", "CFSR/RandomReachObstacle-v0")
#: Reset seeds of the random tasks in the default set: never used in training (zoo seeds its training envs
#: with --seed + rank and draws episodes from those streams; the learning curves use 20000 + k).
DEFAULT_RANDOM_SEEDS = (1000, 1001, 1002)
DEFAULT_AGENTS = ("planner", "bundled:ppo", "greedy")
#: The default task set: (env id, reset seed); the paper scenarios are deterministic, so one seed each.
DEFAULT_TASKS = tuple((e, 0) for e in PAPER_ENVS) + tuple(
    (e, s) for e in RANDOM_ENVS for s in DEFAULT_RANDOM_SEEDS
)


# --------------------------------------------------------------------------------------------------
# One episode
# --------------------------------------------------------------------------------------------------
@dataclass
class EpisodeLog:
    """Everything measured in one episode. Series indexed by step; ``*_0`` entries include the reset state.

    Arrays of the reset state and T steps: ``t``, ``d``, ``ee``, ``q``, ``v``, ``fuel_used``,
    ``min_clearance``, ``clearance``, ``segment``, ``manipulability``, ``ee_speed`` (length T+1);
    per step: ``action``, ``reward``, ``effort``, ``effort_max``, ``coupling_wrench``,
    ``coupling_velocity``, ``tracking_error``, ``compute_s`` (length T).
    """

    agent: str
    env_id: str
    tracking: str
    seed: int
    env_kwargs: dict = field(default_factory=dict)
    dt: float = 0.1
    goal: list = field(default_factory=list)
    obstacles: list = field(default_factory=list)
    t: list = field(default_factory=list)
    d: list = field(default_factory=list)
    ee: list = field(default_factory=list)
    q: list = field(default_factory=list)
    v: list = field(default_factory=list)
    fuel_used: list = field(default_factory=list)
    min_clearance: list = field(default_factory=list)
    min_obstacle_clearance: list = field(default_factory=list)
    clearance: list = field(default_factory=list)
    segment: list = field(default_factory=list)
    manipulability: list = field(default_factory=list)
    ee_speed: list = field(default_factory=list)
    action: list = field(default_factory=list)
    reward: list = field(default_factory=list)
    effort: list = field(default_factory=list)
    effort_max: list = field(default_factory=list)
    coupling_wrench: list = field(default_factory=list)
    coupling_velocity: list = field(default_factory=list)
    tracking_error: list = field(default_factory=list)
    base_mass_estimate: list = field(default_factory=list)
    base_mass: list = field(default_factory=list)
    cost: list = field(default_factory=list)
    compute_s: list = field(default_factory=list)
    robustness: str = "nominal"
    success_threshold: float = 0.005
    d_critical: float = 0.1
    is_success: bool = False
    is_collision: bool = False
    terminated: bool = False
    truncated: bool = False
    diverged: bool = False
    n_steps: int = 0
    wall_s: float = 0.0

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> EpisodeLog:
        return cls(**data)

    def array(self, name: str) -> np.ndarray:
        return np.asarray(getattr(self, name), dtype=float)


def _obstacle_summary(obstacles: list) -> list[dict]:
    out = []
    for o in obstacles:
        entry: dict[str, Any] = {"type": type(o).__name__, "name": getattr(o, "name", "")}
        for key in ("center", "radius", "extents", "rotation"):
            if getattr(o, key, None) is not None:
                entry[key] = jsonable(np.asarray(getattr(o, key), dtype=float), math.nan)
        if hasattr(o, "bounding_sphere"):
            c, r = o.bounding_sphere()
            entry["bounding_center"], entry["bounding_radius"] = jsonable(np.asarray(c, float), math.nan), r
        out.append(entry)
    return out


class EpisodeLogRecorder(Recorder):
    """Fills an :class:`EpisodeLog` from the reset state and every step of the episode loop."""

    def __init__(self, log: EpisodeLog) -> None:
        self.log = log

    def _record_state(self, env: Any, info: dict, t: float) -> None:
        log, u = self.log, env.unwrapped
        log.t.append(t)
        log.d.append(float(info["d"]))
        log.ee.append(jsonable(np.asarray(u.ee, dtype=float), math.nan))
        log.q.append(jsonable(np.asarray(u.sim.q, dtype=float), math.nan))
        log.v.append(jsonable(np.asarray(u.sim.v, dtype=float), math.nan))
        log.fuel_used.append(float(info["fuel_used"]))
        log.min_clearance.append(float(min(info["min_clearance"], 1e6)))
        log.min_obstacle_clearance.append(float(min(info.get("min_obstacle_clearance", math.inf), 1e6)))
        log.clearance.append(jsonable(np.minimum(np.asarray(info["clearance"], dtype=float), 1e6), math.nan))
        log.segment.append(int(info["segment"]))
        log.manipulability.append(float(info["manipulability"]))
        log.ee_speed.append(float(info["ee_speed"]))
        log.base_mass_estimate.append(float(u.sim.controller.base_mass_estimate))
        log.base_mass.append(float(u.sim.plant.base_mass))

    def on_reset(self, env: Any, obs: Any, info: dict) -> None:
        u = env.unwrapped  # the task (goal, obstacles) is the reset's
        self.log.d_critical = float(u.scenario.d_critical)
        self.log.goal = jsonable(np.asarray(u.goal, dtype=float), math.nan)
        self.log.obstacles = _obstacle_summary(getattr(u, "obstacles", []))
        self._record_state(env, info, 0.0)

    def on_step(self, env: Any, step: Step) -> None:
        log, info = self.log, step.info
        nq = len(log.q[0])
        log.compute_s.append(step.compute_s)
        log.cost.append(float(info.get("cost", 0.0)))
        log.action.append(jsonable(step.action.astype(float), math.nan))
        log.reward.append(step.reward)
        for key, size in STEP_RESULT_KEYS:
            size = nq if size == "nq" else size
            # absent on the step where the closed loop diverged (the env has no step result): NaN
            value = info.get(key)
            row = [math.nan] * size if value is None else jsonable(np.asarray(value, float), math.nan)
            getattr(log, key).append(row)
        self._record_state(env, info, step.k * log.dt)


def log_episode(
    env: Any,
    agent: Any,
    seed: int,
    agent_name: str = "",
    max_steps: int | None = None,
    deterministic: bool = True,
) -> EpisodeLog:
    """Run one episode of ``agent`` on ``env`` reset with ``seed`` (the project's one loop,
    :func:`cfsr_gym.episode.run_episode`) and return its :class:`EpisodeLog`.

    Args:
        env: a Gymnasium env (from ``gym.make``, so with its TimeLimit).
        agent: anything with SB3's ``predict(observation, state, episode_start, deterministic)``.
        seed: the reset seed (the task).
        agent_name: label stored in the log.
        max_steps: optional cap on the steps (truncates like a TimeLimit).
        deterministic: passed to ``predict``.
    """
    u = env.unwrapped
    spec = getattr(env, "spec", None)
    log = EpisodeLog(
        agent=agent_name,
        env_id=spec.id if spec is not None else type(u).__name__,
        tracking=str(getattr(u, "tracking", "")),
        seed=int(seed),
        env_kwargs={
            k: jsonable(v, math.nan) for k, v in ((spec.kwargs if spec is not None else {}) or {}).items()
        },
        dt=float(u.dt),
        robustness=str(getattr(u, "robustness", "nominal")),
        success_threshold=float(getattr(u, "success_threshold", SUCCESS_THRESHOLDS["5mm"])),
    )
    recorder = EpisodeLogRecorder(log)
    ep = run_loop(env, agent, seed, max_steps=max_steps, recorders=[recorder], deterministic=deterministic)
    info = ep.info
    log.wall_s = ep.wall_s
    log.n_steps = ep.n_steps
    log.is_success = bool(info["is_success"])
    log.is_collision = bool(info["is_collision"])
    log.diverged = bool(info.get("is_nonfinite", False) or info.get("is_singular", False))
    log.terminated, log.truncated = ep.terminated, ep.truncated
    return log


# --------------------------------------------------------------------------------------------------
# Metrics
# --------------------------------------------------------------------------------------------------
def episode_metrics(log: EpisodeLog) -> dict[str, Any]:
    """One CSV row of metrics from an episode log (definitions in the module docstring)."""
    d = log.array("d")
    q = log.array("q")
    ee = log.array("ee")
    nq = q.shape[1]  # 6 + n joints (12 for the paper robot)
    em = log.array("effort_max").reshape(-1, nq)
    em = em[np.isfinite(em).all(axis=1)]  # a diverged last step has no efforts
    comp = log.array("compute_s") * 1e3
    final_d = float(d[-1])
    row: dict[str, Any] = {
        "agent": log.agent,
        "env_id": log.env_id,
        "tracking": log.tracking,
        "robustness": log.robustness,
        "seed": log.seed,
        "n_steps": log.n_steps,
        "sim_s": log.n_steps * log.dt,
        "final_d_m": final_d,
        "min_d_m": float(d.min()),
    }
    for name, thr in SUCCESS_THRESHOLDS.items():
        # below the threshold the episode asks, the env ended it on arrival: no rate to report there
        asked = thr >= log.success_threshold - 1e-12
        row[f"success_{name}"] = (
            int(final_d < thr and not (log.is_collision or log.diverged)) if asked else math.nan
        )
    reached = np.flatnonzero(d < SUCCESS_THRESHOLDS["5mm"])
    min_obst = float(np.min(log.min_obstacle_clearance or [1e6]))
    breach = bool(min_obst < log.d_critical)
    failed = log.is_collision or log.diverged
    te = log.array("tracking_error").reshape(-1, nq)
    te = te[np.isfinite(te).all(axis=1)]
    m_hat = log.array("base_mass_estimate")
    row.update(
        safe_success=int(final_d < log.success_threshold and not failed and not breach),
        keepout_breach=int(breach),
        cost=float(np.sum(log.cost)) if log.cost else 0.0,
        env_success=int(log.is_success),
        collision=int(log.is_collision),
        diverged=int(log.diverged),
        time_to_5mm_s=float(log.t[reached[0]]) if reached.size else math.nan,
        min_clearance_m=float(np.min(log.min_clearance)),
        min_obstacle_clearance_m=min_obst,
        fuel_kg=float(log.fuel_used[-1]),
        rms_base_pos_mm=1e3 * float(np.sqrt(np.mean(np.sum(te[:, 0:3] ** 2, axis=1))))
        if te.size
        else math.nan,
        rms_joint_deg=float(np.degrees(np.sqrt(np.mean(te[:, 6:] ** 2)))) if te.size else math.nan,
        m_hat_min_kg=float(m_hat.min()) if m_hat.size else math.nan,
        m_hat_final_kg=float(m_hat[-1]) if m_hat.size else math.nan,
        base_mass_final_kg=float(log.base_mass[-1]) if log.base_mass else math.nan,
        joint_disp_rad=float(np.abs(np.diff(q[:, 6:], axis=0)).sum()),
        base_disp_m=float(np.linalg.norm(np.diff(q[:, 0:3], axis=0), axis=1).sum()),
        base_rot_rad=float(np.linalg.norm(np.diff(q[:, 3:6], axis=0), axis=1).sum()),
        ee_path_m=float(np.linalg.norm(np.diff(ee, axis=0), axis=1).sum()),
        peak_force_n=float(em[:, 0:3].max()) if em.size else 0.0,
        peak_base_torque_nm=float(em[:, 3:6].max()) if em.size else 0.0,
        peak_joint_torque_nm=float(em[:, 6:].max()) if em.size else 0.0,
        compute_ms_mean=float(comp.mean()) if comp.size else 0.0,
        compute_ms_p95=float(np.percentile(comp, 95)) if comp.size else 0.0,
        wall_s=float(log.wall_s),
        rtf=float(log.n_steps * log.dt / log.wall_s) if log.wall_s > 0 else math.nan,
    )
    return row


#: (column header, formatter) of the summary table, in order.
SUMMARY_COLUMNS: tuple[tuple[str, str], ...] = (
    ("agent", "{}"),
    ("env", "{}"),
    ("tracking", "{}"),
    ("robustness", "{}"),
    ("n", "{}"),
    ("safe succ", "{:.2f}"),
    ("breaches", "{}"),
    ("cost", "{:.1f}"),
    ("succ 2.5mm", "{:.2f}"),
    ("succ 5mm", "{:.2f}"),
    ("succ 1cm", "{:.2f}"),
    ("succ 5cm", "{:.2f}"),
    ("env succ", "{:.2f}"),
    ("final d (mm)", "{:.1f}"),
    ("t→5mm (s)", "{:.1f}"),
    ("collisions", "{}"),
    ("diverged", "{}"),
    ("min clear (m)", "{:.3f}"),
    ("min obst clear (m)", "{:.3f}"),
    ("fuel (kg)", "{:.4f}"),
    ("RMS base (mm)", "{:.2f}"),
    ("RMS joints (°)", "{:.3f}"),
    ("min m̂ (kg)", "{:.1f}"),
    ("final m̂ (kg)", "{:.1f}"),
    ("true m (kg)", "{:.1f}"),
    ("joint disp (rad)", "{:.2f}"),
    ("base (m)", "{:.3f}"),
    ("base (rad)", "{:.3f}"),
    ("EE path (m)", "{:.3f}"),
    ("peak F (N)", "{:.2f}"),
    ("peak base τ (N·m)", "{:.2f}"),
    ("peak joint τ (N·m)", "{:.2f}"),
    ("ms/step mean", "{:.2f}"),
    ("ms/step p95", "{:.2f}"),
    ("RTF", "{:.1f}"),
)


def summarize(logs: list[EpisodeLog]) -> list[dict[str, Any]]:
    """Aggregate per (agent, env, tracking) in first-seen order; keys are the table headers."""
    groups: dict[tuple, list[EpisodeLog]] = {}
    for log in logs:
        groups.setdefault((log.agent, log.env_id, log.tracking, log.robustness), []).append(log)
    out = []
    for (agent, env_id, tracking, robustness), group in groups.items():
        rows = [episode_metrics(g) for g in group]

        def mean(key: str, rows=rows) -> float:
            vals = [r[key] for r in rows if not (isinstance(r[key], float) and math.isnan(r[key]))]
            return float(np.mean(vals)) if vals else math.nan

        comp = np.concatenate([g.array("compute_s") for g in group]) * 1e3
        sim = sum(r["sim_s"] for r in rows)
        wall = sum(r["wall_s"] for r in rows)
        out.append(
            {
                "agent": agent,
                "env": env_id,
                "tracking": tracking,
                "robustness": robustness,
                "n": len(rows),
                "safe succ": mean("safe_success"),
                "breaches": int(sum(r["keepout_breach"] for r in rows)),
                "cost": mean("cost"),
                "succ 2.5mm": mean("success_2.5mm"),
                "succ 5mm": mean("success_5mm"),
                "succ 1cm": mean("success_1cm"),
                "succ 5cm": mean("success_5cm"),
                "env succ": mean("env_success"),
                "final d (mm)": 1e3 * mean("final_d_m"),
                "t→5mm (s)": mean("time_to_5mm_s"),
                "collisions": int(sum(r["collision"] for r in rows)),
                "diverged": int(sum(r["diverged"] for r in rows)),
                "min clear (m)": float(min(r["min_clearance_m"] for r in rows)),
                "min obst clear (m)": _no_obstacle_dash(min(r["min_obstacle_clearance_m"] for r in rows)),
                "fuel (kg)": mean("fuel_kg"),
                "RMS base (mm)": mean("rms_base_pos_mm"),
                "RMS joints (°)": mean("rms_joint_deg"),
                "min m̂ (kg)": _nan_min(r["m_hat_min_kg"] for r in rows),
                "final m̂ (kg)": mean("m_hat_final_kg"),
                "true m (kg)": mean("base_mass_final_kg"),
                "joint disp (rad)": mean("joint_disp_rad"),
                "base (m)": mean("base_disp_m"),
                "base (rad)": mean("base_rot_rad"),
                "EE path (m)": mean("ee_path_m"),
                "peak F (N)": mean("peak_force_n"),
                "peak base τ (N·m)": mean("peak_base_torque_nm"),
                "peak joint τ (N·m)": mean("peak_joint_torque_nm"),
                "ms/step mean": float(comp.mean()) if comp.size else 0.0,
                "ms/step p95": float(np.percentile(comp, 95)) if comp.size else 0.0,
                "RTF": sim / wall if wall > 0 else math.nan,
            }
        )
    return out


def _nan_min(values) -> float:
    """Smallest of the non-NaN values (NaN if there are none)."""
    vals = [v for v in values if not math.isnan(v)]
    return float(min(vals)) if vals else math.nan


def _fmt(value: Any, spec: str) -> str:
    if isinstance(value, float) and math.isnan(value):
        return "—"
    return spec.format(value)


def summary_markdown(summary: list[dict[str, Any]], title: str = "cfsr-gym evaluation") -> str:
    """The comparison table (GitHub Markdown) with the metric definitions pointer."""
    headers = [h for h, _ in SUMMARY_COLUMNS]
    lines = [
        f"# {title}",
        "",
        "| " + " | ".join(headers) + " |",
        "|" + "|".join("---" for _ in headers) + "|",
    ]
    for row in summary:
        lines.append("| " + " | ".join(_fmt(row[h], f) for h, f in SUMMARY_COLUMNS) + " |")
    lines += [
        "",
        "Safe succ: final d below the episode's own threshold, no collision, no divergence and never "
        "inside an obstacle's keep-out zone (d_critical); breaches: episodes that entered one; cost: "
        "steps per episode with info cost 1 (collided, diverged or inside a keep-out zone). "
        "Success: final d below the threshold, no collision, no divergence; env succ: the env's own "
        "criterion (d < 5 mm and EE speed < 1 cm/s). RMS base / joints: RMS tracking error of the base "
        "position (norm) and of the joints at agent steps; m̂: the controller's base-mass estimate (min: "
        "over every episode and step; final: mean at the end), true m: the plant's base mass at the end. "
        "Means over episodes, except collisions and breaches (counts), "
        "min clear and min obst clear (minimum; obstacles only, — without any), ms/step (pooled over "
        "steps) and RTF (simulated s / wall s, totals). "
        "Definitions: `training/evaluate.py`.",
        "",
    ]
    return "\n".join(lines)


# --------------------------------------------------------------------------------------------------
# Backends: this process, a local process pool, or Ray tasks (training.sweep uses them too)
# --------------------------------------------------------------------------------------------------
BACKENDS = ("local", "ray")
#: Ray re-runs a task this many times when its worker process or node dies. A task that raises is not
#: re-run: with its fixed seeds it would raise again.
RAY_MAX_RETRIES = 3
RAY_INSTALL = 'pip install -e ".[ray]"'


@dataclass(frozen=True)
class TaskFailure:
    """A task that returned nothing: its index in the task list, the reason in one line, the full text."""

    index: int
    error: str
    detail: str = ""


def import_ray() -> Any:
    """``ray``, imported only when the Ray backend is asked for; else a :class:`CLIError` saying how to get
    it."""
    try:
        import ray
    except ImportError:
        raise CLIError(f"--backend ray needs Ray, which is not installed here: {RAY_INSTALL}") from None
    return ray


def _host_port(address: str) -> tuple[str, int] | None:
    """(host, port) of a Ray address (``ray://`` client addresses too), or None when it names no port."""
    host, sep, port = address.removeprefix("ray://").rpartition(":")
    if not sep or not port.isdigit():
        return None
    return host.strip("[]") or "127.0.0.1", int(port)


def check_ray_address(address: str, timeout: float = 5.0) -> None:
    """A :class:`CLIError` unless something listens at ``address`` (``ray.init`` retries a dead address for
    minutes before it gives up)."""
    host_port = _host_port(address)
    if host_port is None:
        return
    try:
        with socket.create_connection(host_port, timeout=timeout):
            pass
    except OSError as exc:
        raise CLIError(
            f"--address {address}: no Ray cluster reachable there ({exc.strerror or exc}); start one with "
            "`ray start --head` and pass its address (or --address auto on one of its nodes), or leave "
            "--address out to start a local Ray instance"
        ) from None


#: On Linux Ray swaps a 127.0.0.1 node address for the machine's network address, and its servers listen
#: on every interface; in its single-machine mode (its default on macOS and Windows) they listen on 127.0.0.1.
RAY_SINGLE_MACHINE_ENV = "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"


@contextmanager
def _loopback_only() -> Iterator[None]:
    """Ray's single-machine mode while a local instance starts and runs (its processes inherit it), so no
    other machine can reach it; restored afterwards. A Ray without that switch runs in its default mode."""
    try:
        from ray._private import ray_constants
    except ImportError:  # pragma: no cover - a Ray that moved its constants
        yield
        return
    old_env, old_flag = os.environ.get(RAY_SINGLE_MACHINE_ENV), ray_constants.ENABLE_RAY_CLUSTER
    os.environ[RAY_SINGLE_MACHINE_ENV] = "0"
    ray_constants.ENABLE_RAY_CLUSTER = False
    try:
        yield
    finally:
        ray_constants.ENABLE_RAY_CLUSTER = old_flag
        if old_env is None:
            os.environ.pop(RAY_SINGLE_MACHINE_ENV, None)
        else:
            os.environ[RAY_SINGLE_MACHINE_ENV] = old_env


@contextmanager
def ray_session(address: str | None = None, num_cpus: int | None = None) -> Iterator[Any]:
    """Ray, connected for the ``with`` block: to the cluster at ``address`` (``auto``: the cluster this node
    joined with ``ray start``, or ``RAY_ADDRESS``) or, with no address, to a new local instance of
    ``num_cpus`` CPUs (default: all) on 127.0.0.1 only, without the dashboard, shut down afterwards. A
    process already connected (a test fixture, a notebook) keeps its connection, open."""
    ray = import_ray()
    if ray.is_initialized():
        yield ray
        return
    with ExitStack() as stack:
        if address in (None, "local"):
            stack.enter_context(_loopback_only())
            kwargs: dict[str, Any] = dict(
                address="local", num_cpus=num_cpus, include_dashboard=False, _node_ip_address="127.0.0.1"
            )
        else:
            check_ray_address(address)
            kwargs = dict(address=address)
        try:
            ray.init(**kwargs)
        except (ConnectionError, RuntimeError, ValueError) as exc:
            where = f"--address {address}: cannot connect to Ray" if address else "cannot start Ray locally"
            raise CLIError(f"{where} ({exc})") from None
        try:
            yield ray
        finally:
            ray.shutdown()


def _describe(exc: BaseException) -> tuple[str, str]:
    """(one line, full text) of a task's exception; Ray's RayTaskError carries the worker's as ``cause``."""
    cause = getattr(exc, "cause", None)
    head = cause if isinstance(cause, BaseException) else exc
    first = (str(head).strip().splitlines() or [""])[0]
    if type(exc).__module__.startswith("ray."):  # Ray's text holds the worker's traceback (in colour)
        detail = re.sub(r"\x1b\[[0-9;]*m", "", str(exc))
    else:
        detail = "".join(traceback.format_exception(type(exc), exc, exc.__traceback__))
    return f"{type(head).__name__}: {first}", detail


def _call(initializer: Callable[[], None] | None, fn: Callable[[Any], Any], item: Any) -> Any:
    if initializer is not None:
        initializer()
    return fn(item)


def run_tasks(
    fn: Callable[[Any], Any],
    items: Sequence[Any],
    workers: int | None = 1,
    backend: str = "local",
    order: Sequence[int] | None = None,
    progress: bool = True,
    desc: str = "tasks",
    unit: str = "task",
    initializer: Callable[[], None] | None = None,
    max_retries: int = RAY_MAX_RETRIES,
    num_cpus: float = 1,
) -> tuple[list[Any], list[TaskFailure]]:
    """``fn(item)`` for every item, started in ``order`` (default: as given); returns the results in item
    order (None where it failed) and the failures, each with its reason: a failure never stops the others.

    ``local``: in this process when ``workers == 1`` or there is one item, else in a pool of ``workers``
    spawned processes (each runs ``initializer`` first). ``ray``: one Ray task of ``num_cpus`` CPUs per item
    (``initializer`` first), re-run up to ``max_retries`` times when its worker dies, at most ``workers`` in
    flight (None: as many as the cluster's CPUs take); needs a connection (:func:`ray_session`).
    ``fn`` and the items must be importable / picklable; a tqdm bar counts the finished ones.
    """
    from tqdm import tqdm

    if backend not in BACKENDS:
        raise ValueError(f"unknown backend {backend!r}; valid: {', '.join(BACKENDS)}")
    order = list(range(len(items))) if order is None else list(order)
    results: list[Any] = [None] * len(items)
    failures: list[TaskFailure] = []
    bar = tqdm(total=len(items), desc=desc, unit=unit, disable=not progress)

    def finish(i: int, get: Callable[[], Any]) -> None:
        try:
            results[i] = get()
        except Exception as exc:  # noqa: BLE001 - reported with the task, the others go on
            failures.append(TaskFailure(i, *_describe(exc)))
        bar.update()

    try:
        if backend == "ray":
            ray = import_ray()
            remote = ray.remote(num_cpus=num_cpus, max_retries=max_retries)(_call)
            remote = remote.options(name=getattr(fn, "__name__", "task"))
            queue, pending = list(order), {}
            while queue or pending:
                while queue and (workers is None or len(pending) < workers):
                    i = queue.pop(0)
                    pending[remote.remote(initializer, fn, items[i])] = i
                done, _ = ray.wait(list(pending), num_returns=1)
                for ref in done:
                    finish(pending.pop(ref), lambda ref=ref: ray.get(ref))
        elif workers == 1 or len(items) <= 1:
            if initializer is not None:
                initializer()
            for i in order:
                finish(i, lambda i=i: fn(items[i]))
        else:
            import multiprocessing as mp

            ctx = mp.get_context("spawn")  # a fresh interpreter: no forked torch/OpenMP state
            with ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=initializer) as pool:
                futures = {pool.submit(fn, items[i]): i for i in order}
                for fut in as_completed(futures):
                    finish(futures[fut], fut.result)
    finally:
        bar.close()
    return results, sorted(failures, key=lambda f: f.index)


# --------------------------------------------------------------------------------------------------
# Jobs and the CLI
# --------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Job:
    agent: str
    env_id: str
    tracking: str
    seed: int
    env_kwargs: tuple = ()
    planner_kwargs: tuple = ()
    max_steps: int | None = None
    robustness: str = "nominal"


def _init_worker() -> None:
    try:
        import torch

        torch.set_num_threads(1)
    except ImportError:  # pragma: no cover - torch is a dependency
        pass


def run_job(job: Job) -> dict:
    """Build the env and agent of ``job`` (in this process) and run the episode; returns the log dict."""
    import gymnasium as gym

    import cfsr_gym  # noqa: F401
    from training.agents import make_agent

    kwargs = dict(job.env_kwargs)
    if job.robustness != "nominal":
        kwargs["robustness"] = job.robustness
    env = gym.make(job.env_id, tracking=job.tracking, **kwargs)
    try:
        agent = make_agent(job.agent, env, seed=job.seed, planner_kwargs=dict(job.planner_kwargs))
        log = log_episode(env, agent, job.seed, agent_name=job.agent, max_steps=job.max_steps)
    finally:
        env.close()
    return log.to_dict()


def _no_obstacle_dash(value: float) -> float:
    """NaN (printed as —) where no episode had an obstacle (the clearance is the 1e6 cap)."""
    return math.nan if value >= 1e6 else float(value)


def episode_filename(log: EpisodeLog) -> str:
    rob = "" if log.robustness == "nominal" else f"__{log.robustness}"
    return f"{slug(log.agent)}__{slug(log.env_id)}__{log.tracking}{rob}__seed{log.seed}.json"


def _arm_kwargs(args, kwargs: dict) -> dict:
    """gym.make's arm_urdf, ee_frame, package_dirs, arm_q0 from ``--arm-urdf`` and its companions."""
    if args.arm_urdf is None:
        if args.ee_frame is not None or args.arm_q0 is not None or args.package_dirs:
            raise CLIError("--ee-frame, --package-dirs and --arm-q0 go with --arm-urdf")
        return {}
    if args.urdf is not None or "urdf_path" in kwargs or "arm_urdf" in kwargs:
        raise CLIError("give one robot: --urdf (a whole robot) or --arm-urdf (an arm to mount), once")
    arm = Path(args.arm_urdf).expanduser().resolve()
    if not arm.is_file():
        raise CLIError(f"--arm-urdf: no such file {args.arm_urdf!r}")
    if not args.ee_frame:
        raise CLIError("--arm-urdf needs --ee-frame, the end-effector link of that URDF")
    out = {"arm_urdf": str(arm), "ee_frame": args.ee_frame}
    if args.package_dirs:
        out["package_dirs"] = tuple(str(Path(d).expanduser().resolve()) for d in args.package_dirs)
    if args.arm_q0 is not None:
        out["arm_q0"] = tuple(args.arm_q0)
    return out


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="cfsr-evaluate",
        description="Compare agents (NSGA-II planner, SB3 models, greedy) on identical seeded tasks.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument(
        "--agents",
        nargs="+",
        default=list(DEFAULT_AGENTS),
        help="planner, greedy, bundled:<name> or path/to/model.zip",
    )
    p.add_argument("--envs", nargs="+", default=None, help="env ids (none: the default task set)")
    p.add_argument(
        "--seeds", nargs="+", type=int, default=None, help="reset seeds (none: the default task set, or 0)"
    )
    p.add_argument("--n-episodes", type=int, default=None, help="seeds 0..N-1 (instead of --seeds)")
    p.add_argument("--tracking", nargs="+", default=["DT"], choices=("DT", "DCT"), help="tracking modes")
    p.add_argument("--env-kwargs", nargs="*", metavar="KEY:VALUE", help="extra gym.make kwargs")
    p.add_argument(
        "--robustness",
        nargs="+",
        default=["nominal"],
        choices=ROBUSTNESS_PRESETS,
        help="run every agent under each named condition (gym.make's robustness)",
    )
    p.add_argument(
        "--urdf",
        default=None,
        metavar="PATH",
        help="a robot URDF of your own (any number of revolute arm joints): gym.make's urdf_path",
    )
    p.add_argument(
        "--arm-urdf",
        default=None,
        metavar="PATH",
        help="a standard arm's own URDF mounted on the spacecraft base (gym.make's arm_urdf; --ee-frame)",
    )
    p.add_argument("--ee-frame", default=None, metavar="LINK", help="with --arm-urdf: the end-effector link")
    p.add_argument(
        "--package-dirs", nargs="*", default=[], metavar="DIR", help="with --arm-urdf: folders of package://"
    )
    p.add_argument(
        "--arm-q0", nargs="*", type=float, default=None, metavar="RAD", help="with --arm-urdf: start"
    )
    p.add_argument("--planner-kwargs", nargs="*", metavar="KEY:VALUE", help="NSGA2Planner kwargs")
    p.add_argument("--max-steps", type=int, default=None, help="cap episodes at N steps")
    p.add_argument(
        "--workers",
        type=int,
        default=None,
        help="episodes at a time (local: processes, default min(2, CPUs); ray: tasks in flight, default "
        "as many as the cluster's CPUs)",
    )
    p.add_argument(
        "--backend",
        default="local",
        choices=BACKENDS,
        help="local: this machine's processes; ray: one Ray task per episode (pip install -e '.[ray]')",
    )
    p.add_argument(
        "--address",
        default=None,
        help="with --backend ray: the cluster (auto: the one this node joined; HOST:PORT: its head); "
        "none: a local Ray instance on 127.0.0.1",
    )
    p.add_argument(
        "--max-retries", type=int, default=RAY_MAX_RETRIES, help="Ray re-runs of an episode whose worker died"
    )
    p.add_argument("-o", "--output-dir", default="eval_out", help="output folder")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    return p


def build_jobs(args: argparse.Namespace) -> list[Job]:
    """The job list (agent × task × tracking), validated; raises :class:`CLIError` on bad input."""
    from training.agents import check_agent_spec

    for spec in args.agents:
        try:
            check_agent_spec(spec)
        except ValueError as exc:
            raise CLIError(str(exc)) from None
    if args.seeds is not None and args.n_episodes is not None:
        raise CLIError("give --seeds or --n-episodes, not both")
    if args.n_episodes is not None and args.n_episodes < 1:
        raise CLIError(f"--n-episodes must be >= 1, got {args.n_episodes}")
    seeds = (
        args.seeds
        if args.seeds is not None
        else (list(range(args.n_episodes)) if args.n_episodes is not None else None)
    )
    if seeds is not None and any(s < 0 for s in seeds):
        raise CLIError(f"seeds must be >= 0, got {seeds}")
    if args.max_steps is not None and args.max_steps < 1:
        raise CLIError(f"--max-steps must be >= 1, got {args.max_steps}")
    if args.workers is not None and args.workers < 1:
        raise CLIError(f"--workers must be >= 1, got {args.workers}")
    if args.address is not None and args.backend != "ray":
        raise CLIError("--address needs --backend ray")
    if args.max_retries < 0:
        raise CLIError(f"--max-retries must be >= 0, got {args.max_retries}")
    if args.envs is None and seeds is None:
        tasks = list(DEFAULT_TASKS)
    else:
        envs = args.envs if args.envs is not None else list(PAPER_ENVS + RANDOM_ENVS)
        tasks = [(e, s) for e in envs for s in (seeds if seeds is not None else [0])]
    for env_id in dict.fromkeys(e for e, _ in tasks):
        check_env_id(env_id)
    kwargs = parse_key_values(args.env_kwargs, "--env-kwargs")
    if args.urdf is not None:
        if "urdf_path" in kwargs:
            raise CLIError("give the robot by --urdf or by --env-kwargs urdf_path:..., not both")
        urdf = Path(args.urdf).expanduser().resolve()
        if not urdf.is_file():
            raise CLIError(f"--urdf: no such file {args.urdf!r}")
        kwargs["urdf_path"] = str(urdf)
    kwargs.update(_arm_kwargs(args, kwargs))
    if "robustness" in kwargs and args.robustness != ["nominal"]:
        raise CLIError("give the condition by --robustness or by --env-kwargs robustness:..., not both")
    env_kwargs = tuple(sorted(kwargs.items()))
    planner_kwargs = tuple(sorted(parse_key_values(args.planner_kwargs, "--planner-kwargs").items()))
    return [
        Job(agent, env_id, tracking, seed, env_kwargs, planner_kwargs, args.max_steps, rob)
        for rob in dict.fromkeys(args.robustness)
        for agent in args.agents
        for env_id, seed in tasks
        for tracking in args.tracking
    ]


@dataclass(frozen=True)
class JobFailure:
    """A job that produced no episode, and why (one line; ``detail``: the traceback)."""

    job: Job
    error: str
    detail: str = ""


def job_label(job: Job) -> str:
    return f"{job.agent} on {job.env_id} {job.tracking} seed {job.seed}"


def run_jobs(
    jobs: list[Job],
    workers: int | None = 1,
    progress: bool = True,
    backend: str = "local",
    max_retries: int = RAY_MAX_RETRIES,
) -> tuple[list[EpisodeLog], list[JobFailure]]:
    """Run the jobs (:func:`run_tasks`: in this process, a process pool of ``workers`` or Ray tasks); the logs
    of the finished ones in job order, and the failed ones."""
    # Long jobs (the planner) first, so the pool does not end waiting for one straggler.
    order = sorted(range(len(jobs)), key=lambda i: jobs[i].agent != "planner")
    results, failures = run_tasks(
        run_job,
        jobs,
        workers,
        backend,
        order,
        progress=progress,
        desc="episodes",
        unit="ep",
        initializer=_init_worker,
        max_retries=max_retries,
    )
    logs = [EpisodeLog.from_dict(r) for r in results if r is not None]
    return logs, [JobFailure(jobs[f.index], f.error, f.detail) for f in failures]


def write_failures(failures: list[JobFailure], out_dir: Path) -> Path:
    """``failures.json``: each failed job's fields, the reason and the traceback."""
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / "failures.json"
    data = [{"job": asdict(f.job), "error": f.error, "detail": f.detail} for f in failures]
    path.write_text(json.dumps(data, indent=1, default=str))
    return path


def write_outputs(logs: list[EpisodeLog], out_dir: Path, plots: bool = True) -> dict[str, Path]:
    """Write episode JSON, ``episodes.csv``, ``summary.md``/``summary.csv`` and the plots."""
    out_dir.mkdir(parents=True, exist_ok=True)
    ep_dir = out_dir / "episodes"
    ep_dir.mkdir(exist_ok=True)
    for log in logs:
        (ep_dir / episode_filename(log)).write_text(json.dumps(log.to_dict()))
    rows = [episode_metrics(log) for log in logs]
    paths = {"episodes": ep_dir, "csv": out_dir / "episodes.csv", "summary": out_dir / "summary.md"}
    with open(paths["csv"], "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    summary = summarize(logs)
    paths["summary"].write_text(summary_markdown(summary))
    with open(out_dir / "summary.csv", "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(summary[0]))
        writer.writeheader()
        writer.writerows(summary)
    if plots:
        from training import plots as plots_mod

        paths["plots"] = plots_mod.evaluation_plots(logs, summary, out_dir / "plots")
    return paths


def default_workers() -> int:
    """Processes of the local backend when ``--workers`` is not given."""
    return min(2, os.cpu_count() or 1)


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    session = ExitStack()
    try:
        jobs = build_jobs(args)
        if args.backend == "ray":
            ray = session.enter_context(ray_session(args.address, num_cpus=args.workers))
    except CLIError as exc:
        parser.error(str(exc))
    out_dir = Path(args.output_dir)
    with session:
        t0 = time.time()
        if args.backend == "ray":
            workers = args.workers
            cpus = ray.cluster_resources().get("CPU", 0)
            where = f"as Ray tasks ({cpus:.0f} CPUs in the cluster"
            where += f", at most {workers} at a time)" if workers is not None else ")"
        else:
            workers = args.workers if args.workers is not None else default_workers()
            where = f"with {workers} worker(s)"
        print(f"cfsr-evaluate: {len(jobs)} episodes ({len(args.agents)} agents) {where}", flush=True)
        logs, failures = run_jobs(
            jobs, workers=workers, progress=not args.no_progress, backend=args.backend,
            max_retries=args.max_retries,
        )  # fmt: skip
    (out_dir / "failures.json").unlink(missing_ok=True)
    if logs:
        paths = write_outputs(logs, out_dir, plots=not args.no_plots)
        print(paths["summary"].read_text())
    if failures:
        for f in failures:
            print(f"cfsr-evaluate: FAILED {job_label(f.job)}: {f.error}", file=sys.stderr)
        path = write_failures(failures, out_dir)
        print(
            f"cfsr-evaluate: {len(failures)} of {len(jobs)} episodes failed (details in {path}); "
            f"{len(logs)} written to {out_dir}",
            file=sys.stderr,
            flush=True,
        )
        return 1
    print(f"wrote {out_dir} in {time.time() - t0:.0f} s", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
