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
import os
import sys
import time
from contextlib import ExitStack
from dataclasses import asdict, dataclass
from pathlib import Path

from cfsr_gym.disturbance import ROBUSTNESS_PRESETS
from training.cli import CLIError, check_env_id, parse_key_values, slug
from training.episode_log import (  # noqa: F401  (the evaluation's public names, re-exported)
    STEP_RESULT_KEYS,
    SUCCESS_THRESHOLDS,
    EpisodeLog,
    EpisodeLogRecorder,
    episode_metrics,
    log_episode,
    summarize,
    summary_markdown,
)
from training.runner import (  # noqa: F401
    BACKENDS,
    RAY_INSTALL,
    RAY_MAX_RETRIES,
    TaskFailure,
    check_ray_address,
    import_ray,
    ray_session,
    run_tasks,
)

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


def episode_filename(log: EpisodeLog) -> str:
    rob = "" if log.robustness == "nominal" else f"__{log.robustness}"
    return f"{slug(log.agent)}__{slug(log.env_id)}__{log.tracking}{rob}__seed{log.seed}.json"


def _arm_kwargs(args, kwargs: dict) -> dict:
    """gym.make's arm_urdf, ee_frame, package_dirs, arm_q0, mount from ``--arm-urdf`` and its companions."""
    if args.arm_urdf is None:
        companions = (args.ee_frame, args.arm_q0, args.package_dirs or None, args.mount)
        if any(c is not None for c in companions):
            raise CLIError("--ee-frame, --package-dirs, --arm-q0 and --mount go with --arm-urdf")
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
    if args.mount is not None:
        out["mount"] = (tuple(args.mount[:3]), tuple(args.mount[3:]))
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
    p.add_argument(
        "--mount",
        nargs=6,
        type=float,
        default=None,
        metavar=("X", "Y", "Z", "ROLL", "PITCH", "YAW"),
        help="with --arm-urdf: the arm root's pose on the base, m and rad (gym.make's mount)",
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
