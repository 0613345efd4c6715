"""The evaluation's episode log and its metrics: :class:`EpisodeLog` (the full time series of one episode,
recorded by :class:`EpisodeLogRecorder` around the one loop, :func:`log_episode`), :func:`episode_metrics`
(one row per episode; definitions in :mod:`training.evaluate`) and :func:`summarize` /
:func:`summary_markdown` (the table per agent × env × tracking)."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from cfsr_gym.episode import Recorder, Step
from cfsr_gym.episode import run_episode as run_loop
from cfsr_gym.util import jsonable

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


def _no_obstacle_dash(value: float) -> float:
    """NaN (printed as —) where no episode had an obstacle (the clearance is the 1e6 cap)."""
    return math.nan if value >= 1e6 else float(value)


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
