"""``cfsr-plan``: run the NSGA-II planner on a cfsr-gym env, write the episode log (JSON) and the figures.

Example::

    cfsr-plan --env CFSR/Reach-v0 --tracking DT --seed 0 -o out/

writes ``out/<env>_<tracking>_seed<seed>.json`` and ``out/figures/figNN_*.png`` (paper Figs. 6–20;
``--compare-tracking`` adds the other tracking mode for Fig. 17, ``--compare-f2`` a run with w2 = 0 for
Fig. 20, ``--compare-avoidance`` a run with the obstacle constraint disabled for Fig. 19;
``--no-obstacle-constraint`` disables it in the main run). The log holds per step ``t, q, qdot, ee_pos,
d, manipulability, fuel_used, segment`` (the env's), ``planner_segment, clearance, min_clearance,
obstacle_clearance, action, tau, effort, coupling_wrench, coupling_velocity, tracking_error`` (when the
env's info has them), the planner's ``plan_time_s, n_gen, n_evals, feasible, objectives``, plus
``summary`` and the run's ``config``.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import time
from pathlib import Path
from typing import Any

import numpy as np

from cfsr_gym.episode import Recorder, Step
from cfsr_gym.episode import run_episode as run_loop
from cfsr_gym.util import jsonable
from planners.nsga2 import NSGA2Planner
from training.cli import CLIError, env_name, parse_key_values

log = logging.getLogger("cfsr-plan")

#: The accuracy the paper asks for (nu = 1 mm; it reports 2.5 mm reached).
PAPER_NU = 0.001
PAPER_REACHED_D = 0.0025

#: info keys copied into the log when present (per step).
INFO_KEYS = (
    "d",
    "manipulability",
    "fuel_used",
    "segment",
    "clearance",
    "min_clearance",
    "ee_speed",
    "tau",
    "effort",
    "coupling_wrench",
    "coupling_velocity",
    "tracking_error",
)
#: the planner's diagnostics kept per step: log key -> attribute of its ``last_info``.
PLANNER_KEYS = {
    "planner_segment": "segment",
    "plan_time_s": "time_s",
    "n_gen": "n_gen",
    "n_evals": "n_evals",
    "feasible": "feasible",
    "objectives": "objectives",
}


class PlannerLogRecorder(Recorder):
    """The per-step series of the episode log (see the module docstring): the env's state decoded from the
    observation, its info keys, the obstacle clearances and the planner's diagnostics of the step."""

    def __init__(self, planner: NSGA2Planner) -> None:
        self.planner = planner
        self.steps: dict[str, list] = {k: [] for k in ("t", "q", "qdot", "ee_pos", "action")}
        self.steps.update({k: [] for k in INFO_KEYS})
        self.steps.update({k: [] for k in PLANNER_KEYS})
        self.steps["obstacle_clearance"] = []

    def on_reset(self, env, obs, info) -> None:
        base = env.unwrapped
        self.layout, self.dt = base.planning_view().layout, float(base.dt)

    def on_step(self, env, step: Step) -> None:
        steps, info = self.steps, step.info
        flat = step.obs["observation"] if isinstance(step.obs, dict) else step.obs
        f = self.layout.decode(flat)
        steps["t"].append(step.k * self.dt)
        steps["q"].append(f["q"])
        steps["qdot"].append(f["qdot"])
        steps["ee_pos"].append(f["ee_pos"])
        steps["action"].append(step.action)
        for key in INFO_KEYS:
            if key in info:
                steps[key].append(info[key])
        base = env.unwrapped
        if getattr(base, "clearance_obstacles", None) is not None:
            steps["obstacle_clearance"].append(np.array(base.clearance_obstacles, dtype=float))
        diag = self.planner.last_info
        for key, attr in PLANNER_KEYS.items():
            steps[key].append(getattr(diag, attr))


def plan_episode(env, planner: NSGA2Planner, seed: int = 0, max_steps: int | None = None) -> dict[str, Any]:
    """Run one episode of ``planner`` on ``env`` (reset with ``seed``) through the project's one loop
    (:func:`cfsr_gym.episode.run_episode`) and return its log (see the module doc)."""
    planner.history.clear()
    rec = PlannerLogRecorder(planner)
    ep = run_loop(env, planner, seed, max_steps=max_steps, recorders=[rec])
    steps, info, k = rec.steps, ep.info, ep.n_steps
    times = np.asarray(steps["plan_time_s"])
    view = planner.view
    scenario = view.scenario
    data: dict[str, Any] = {k: v for k, v in steps.items() if len(v) == len(steps["t"])}
    data.update(
        tracking=planner.tracking,
        goal=np.asarray(scenario.grasp_point, float),
        thresholds={
            "d_sphere": scenario.d_sphere,
            "d_critical": scenario.d_critical,
            "d_safe": scenario.d_safe,
        },
        obstacle_centers=planner.obstacle_centers,
        obstacle_radii=planner.obstacle_radii,
        body_names=list(view.nominal.body_names),
        summary={
            "success": bool(info.get("is_success", False)),
            "collision": bool(info.get("is_collision", False)),
            "steps": k,
            "final_d": float(info.get("d", np.nan)),
            "fuel_used": float(info.get("fuel_used", np.nan)),
            "plan_time_mean_ms": float(1e3 * times.mean()) if len(times) else None,
            "plan_time_p95_ms": float(1e3 * np.percentile(times, 95)) if len(times) else None,
            "evals_per_s": float(np.sum(steps["n_evals"]) / times.sum()) if len(times) else None,
            "infeasible_steps": int(len(times) - np.sum(steps["feasible"])),
            "min_obstacle_clearance": (
                float(np.min(steps["obstacle_clearance"])) if len(steps["obstacle_clearance"]) else None
            ),
        },
    )
    return data


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="cfsr-plan", description=__doc__.split("\n\n")[0])
    p.add_argument("--env", default="CFSR/Reach-v0", help="environment id (default: %(default)s)")
    p.add_argument("--tracking", choices=("DT", "DCT"), default="DT", help="tracking mode (default: DT)")
    p.add_argument("--seed", type=int, default=0, help="env reset seed and planner seed")
    p.add_argument("-o", "--output-dir", default="out", help="output folder (default: %(default)s)")
    p.add_argument(
        "--env-kwargs",
        nargs="*",
        metavar="KEY:VALUE",
        help="extra gym.make kwargs, as cfsr-evaluate and cfsr-train take them (inner_dt:0.005)",
    )
    p.add_argument(
        "--success-threshold",
        type=float,
        default=PAPER_NU,
        help="the env's success_threshold: the paper's accuracy nu (default: %(default)s m = 1 mm)",
    )
    p.add_argument(
        "--preset",
        choices=("default", "paper"),
        default="default",
        help="planner formulation: 'paper' is f1-f6 and Table 1 only, 'default' adds ours",
    )
    p.add_argument("--pop-size", type=int, default=40)
    p.add_argument("--n-gen", type=int, default=10, help="most generations per step")
    p.add_argument("--distance-mode", choices=("mesh", "com", "capsule"), default="mesh")
    p.add_argument(
        "--smoothing", type=float, default=0.3, help="exponential smoothing alpha (default: %(default)s)"
    )
    p.add_argument("--selection", choices=("weighted_sum", "asf"), default="weighted_sum")
    p.add_argument("--cold-start", action="store_true", help="disable the warm start")
    p.add_argument(
        "--no-obstacle-constraint",
        action="store_true",
        help="the planner ignores obstacles (ablation of paper Figs. 18-19)",
    )
    p.add_argument("--max-steps", type=int, default=None, help="stop after this many steps")
    p.add_argument("--no-figures", action="store_true")
    p.add_argument("--compare-tracking", action="store_true", help="also run the other tracking (Fig. 17)")
    p.add_argument("--compare-f2", action="store_true", help="also run with w2 = 0 (Fig. 20)")
    p.add_argument(
        "--compare-avoidance",
        action="store_true",
        help="also run with the obstacle constraint disabled (Fig. 19)",
    )
    p.add_argument("-v", "--verbose", action="store_true")
    return p


def _run(args, tracking: str, weights=None, avoid: bool | None = None) -> dict[str, Any]:
    import gymnasium as gym

    import cfsr_gym  # noqa: F401  (registers the ids)

    try:
        env_kwargs = parse_key_values(args.env_kwargs, "--env-kwargs")
    except CLIError as exc:
        raise SystemExit(f"cfsr-plan: {exc}") from None
    if not (math.isfinite(args.success_threshold) and args.success_threshold > 0):
        raise SystemExit(f"--success-threshold must be a positive length (m), got {args.success_threshold}")
    env_kwargs.setdefault("success_threshold", args.success_threshold)
    env = gym.make(args.env, tracking=tracking, **env_kwargs)
    config = dict(
        pop_size=args.pop_size,
        n_gen=args.n_gen,
        seed=args.seed,
        distance_mode=args.distance_mode,
        smoothing=args.smoothing,
        selection=args.selection,
        warm_start=not args.cold_start,
        weights=weights,
        avoid_obstacles=(not args.no_obstacle_constraint) if avoid is None else avoid,
        preset=args.preset,
    )
    planner = NSGA2Planner(env, **config)
    t0 = time.perf_counter()
    data = plan_episode(env, planner, seed=args.seed, max_steps=args.max_steps)
    env.close()
    data["config"] = {"env": args.env, "tracking": tracking, "env_kwargs": env_kwargs, **config}
    data["summary"]["wall_s"] = time.perf_counter() - t0
    return data


def _summary_line(tracking: str, seed: int, s: dict, path: Path) -> str:
    return (
        f"  {tracking} seed {seed}: success={s['success']} collision={s['collision']} steps={s['steps']} "
        f"final_d={1e3 * s['final_d']:.3g} mm fuel={s['fuel_used']:.4g} kg "
        f"plan {s['plan_time_mean_ms']:.1f} ms mean / {s['plan_time_p95_ms']:.1f} ms p95 -> {path}"
    )


def _write_log(path: Path, data: dict) -> Path:
    """Write an episode log as JSON (numpy arrays as lists) and return its path."""
    path.write_text(json.dumps(jsonable(data)))
    return path


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``cfsr-plan``."""
    args = _parser().parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING, format="%(message)s")
    out = Path(args.output_dir)
    out.mkdir(parents=True, exist_ok=True)
    name = env_name(args.env)  # the file-name rule of every CLI (training.cli.slug)
    data = _run(args, args.tracking)
    path = _write_log(out / f"{name}_{args.tracking}_seed{args.seed}.json", data)
    print(
        f"{args.env}, preset {args.preset}, asked for nu = {1e3 * args.success_threshold:.3g} mm "
        f"(the paper asks 1 mm and reports {1e3 * PAPER_REACHED_D:.3g} mm reached):"
    )
    print(_summary_line(args.tracking, args.seed, data["summary"], path))
    other = no_f2 = no_avoid = None
    if args.compare_tracking:
        other_mode = "DCT" if args.tracking == "DT" else "DT"
        other = _run(args, other_mode)
        other_path = _write_log(out / f"{name}_{other_mode}_seed{args.seed}.json", other)
        print(_summary_line(other_mode, args.seed, other["summary"], other_path))
        by_mode = {args.tracking: data["summary"], other_mode: other["summary"]}
        ratio = by_mode["DCT"]["fuel_used"] / by_mode["DT"]["fuel_used"]
        print(f"  DCT / DT fuel = {100 * ratio:.1f} % (paper Table 2: ~1 %)")
    if args.compare_f2:
        from cfsr_gym.params import ScenarioParams

        w = list(ScenarioParams().weights)
        w[1] = 0.0
        no_f2 = _run(args, args.tracking, weights=tuple(w))
        _write_log(out / f"{name}_{args.tracking}_seed{args.seed}_no_f2.json", no_f2)
    if args.compare_avoidance:
        no_avoid = _run(args, args.tracking, avoid=False)
        _write_log(out / f"{name}_{args.tracking}_seed{args.seed}_no_avoidance.json", no_avoid)
        s = no_avoid["summary"]
        print(
            f"  without the obstacle constraint: success={s['success']} collision={s['collision']} "
            f"min obstacle clearance={s['min_obstacle_clearance']} m"
        )
    if not args.no_figures:
        from cfsr_gym.figures import make_all

        paths = make_all(
            data, out / "figures", other_tracking=other, without_f2=no_f2, without_avoidance=no_avoid
        )
        print(f"{len(paths)} figures in {out / 'figures'}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
