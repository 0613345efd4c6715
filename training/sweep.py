"""``cfsr-sweep``: a training sweep, seeds × algorithms × hyperparameter values, each trial the run
``cfsr-train`` makes, dispatched as Ray tasks (a local Ray instance or a cluster) or run on this machine, and
collected into one learning-curve plot and one table.

Usage::

    cfsr-sweep --algos ppo sac --seeds 0 1 2 --env CFSR/RandomReach-v0 -n 200000 -o sweep_out
    cfsr-sweep --algos ppo --seeds 0 1 --grid "learning_rate:[1e-4, 3e-4]" --params ppo.n_epochs:5 \\
        --backend ray --address auto --cpus-per-trial 4 -o sweep_out --vec-env subproc

Every trial is ``cfsr-train --algo A --env E --seed S [-n N] -f OUT/<trial> -params ... <other flags>`` in its
own process (``python -m training.train``, output in ``OUT/<trial>/train.log``), so zoo's folder layout, the
shipped hyperparameter files and the :class:`training.callbacks.ReachCurveCallback` learning curve come with
it. Flags this command does not know pass through to every trial (zoo's and ``cfsr-train``'s: ``--vec-env``,
``--max-episode-steps``, ``--eval-freq``, ``-conf`` ...). Hyperparameters:

==============================  ========================================================================
``--params KEY:VALUE ...``      overrides of every trial (``-params`` of ``cfsr-train``); ``ALGO.KEY:VALUE``
                                for one algorithm only (``ppo.n_steps:256``)
``--grid KEY:[V1, V2] ...``     one set of trials per value (the product over the keys); ``ALGO.KEY`` too
==============================  ========================================================================

Outputs in ``--output-dir``:

==========================  ============================================================================
``<trial>/``                the trial's zoo log folder (``<algo>/<EnvName>_<k>/``: model, VecNormalize,
                            ``reach_curve.csv``) and ``train.log``
``learning_curves.png``     :func:`training.plots.plot_reach_curves` of every ``reach_curve.csv``, the seeds
                            of one algorithm + grid point averaged (mean, min–max band)
``sweep.md``, ``sweep.csv``  per trial: steps trained, wall-clock, best and last point of the curve (success
                            at 5 mm / 1 cm / 5 cm, collisions, mean final d), as RESULTS.md's RL table;
                            failed trials with the reason; the commands
==========================  ============================================================================

On Ray each trial is one task of ``--cpus-per-trial`` CPUs (``--workers``: at most that many at a time),
re-run up to ``--max-retries`` times when its worker dies. ``-o`` should be on a file system every node
shares; a trial that ran on another node without it sends its folder back to this one.
"""

from __future__ import annotations

import argparse
import csv
import io
import itertools
import json
import math
import os
import shlex
import subprocess
import sys
import tarfile
import time
import zipfile
from contextlib import ExitStack
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from training.cli import CLIError, env_name, parse_key_values, slug
from training.runner import BACKENDS, RAY_MAX_RETRIES, ray_session, run_tasks


@dataclass(frozen=True)
class Trial:
    """One training run: its name, what varies, the ``cfsr-train`` command line and where it writes."""

    name: str
    algo: str
    seed: int
    env_id: str
    params: tuple  # (key, value) of this trial's grid point, for the table
    label: str  # algorithm + grid point: the seeds of one label are averaged in the plot
    argv: tuple  # cfsr-train's command line
    log_folder: str  # absolute: -f of the run, and train.log
    cwd: str = ""  # the sweep's working directory (relative paths in the flags), where it exists
    driver_node: str | None = None  # Ray node of the sweep: a trial elsewhere sends its folder back


def _split_key(key: str, algos: list[str], what: str) -> tuple[str | None, str]:
    """``ppo.n_steps`` → ("ppo", "n_steps"); ``n_steps`` → (None, "n_steps")."""
    algo, sep, name = key.partition(".")
    if not sep:
        return None, key
    if algo not in algos:
        raise CLIError(f"{what}: {key!r} names algorithm {algo!r}, which is not in --algos {' '.join(algos)}")
    return algo, name


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="cfsr-sweep",
        description="Train seeds × algorithms × hyperparameter values, each trial a cfsr-train run, on Ray "
        "or locally; other flags pass through to every trial.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
        allow_abbrev=False,  # a zoo flag passing through must not match one of ours by its prefix
    )
    p.add_argument("--algos", nargs="+", default=["ppo"], help="zoo algorithms (ppo, sac, tqc, ...)")
    p.add_argument("--seeds", nargs="+", type=int, default=[0], help="training seeds")
    p.add_argument("--env", default="CFSR/RandomReach-v0", help="environment id")
    p.add_argument(
        "-n", "--n-timesteps", type=int, default=None, help="steps per trial (default: the YAML's)"
    )
    p.add_argument(
        "--params", "-params", nargs="+", metavar="KEY:VALUE", help="overrides of every trial (ALGO.KEY: one)"
    )
    p.add_argument("--grid", nargs="+", metavar="KEY:[V1,V2]", help="one set of trials per value")
    p.add_argument("-o", "--output-dir", default="sweep_out", help="output folder")
    p.add_argument("--backend", default="local", choices=BACKENDS, help="ray: one Ray task per trial")
    p.add_argument(
        "--address", default=None, help="with --backend ray: auto, HOST:PORT, or none (a local instance)"
    )
    p.add_argument(
        "--workers",
        type=int,
        default=None,
        help="trials at a time (local: default 1; ray: default as many as the cluster's CPUs take)",
    )
    p.add_argument("--cpus-per-trial", type=float, default=1.0, help="CPUs Ray reserves per trial")
    p.add_argument("--max-retries", type=int, default=RAY_MAX_RETRIES, help="Ray re-runs of a dead trial")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    return p


def build_trials(args: argparse.Namespace, rest: list[str]) -> list[Trial]:
    """The trials, each checked as ``cfsr-train`` checks its command; raises :class:`CLIError`."""
    from training.train import zoo_argv

    algos = list(dict.fromkeys(args.algos))
    seeds = list(dict.fromkeys(args.seeds))
    if any(s < 0 for s in seeds):
        raise CLIError(f"seeds must be >= 0, got {seeds}")
    if args.n_timesteps is not None and args.n_timesteps < 1:
        raise CLIError(f"-n must be >= 1, got {args.n_timesteps}")
    if args.workers is not None and args.workers < 1:
        raise CLIError(f"--workers must be >= 1, got {args.workers}")
    if args.cpus_per_trial <= 0:
        raise CLIError(f"--cpus-per-trial must be > 0, got {args.cpus_per_trial}")
    if args.max_retries < 0:
        raise CLIError(f"--max-retries must be >= 0, got {args.max_retries}")
    if args.address is not None and args.backend != "ray":
        raise CLIError("--address needs --backend ray")
    for flag in ("--algo", "--seed", "-f", "--log-folder"):
        if flag in rest:
            raise CLIError(f"{flag} is set per trial by cfsr-sweep; use --algos, --seeds, -o, -n")
    if "--hyperparams" in rest:  # a second -params would replace the sweep's in the trial's command
        raise CLIError("give hyperparameters with --params (every trial) or --grid, not --hyperparams")
    parse_key_values(args.params, "--params")  # key:value shape
    params: list[tuple[str | None, str, str]] = []  # (algo or None, key, "key:value")
    for item in args.params or []:
        key, _, value = item.partition(":")
        algo, name = _split_key(key, algos, "--params")
        params.append((algo, name, f"{name}:{value}"))
    grid: list[tuple[str | None, str, list]] = []
    for key, values in parse_key_values(args.grid, "--grid").items():
        if not isinstance(values, (list, tuple)) or not values:
            raise CLIError(f"--grid {key}: expected a non-empty list of values, e.g. {key}:[1, 2]")
        grid.append((*_split_key(key, algos, "--grid"), list(values)))
    out = Path(args.output_dir).resolve()
    cwd = os.getcwd()
    trials = []
    for algo in algos:
        axes = [(k, vs) for a, k, vs in grid if a in (None, algo)]
        for point in itertools.product(*(vs for _, vs in axes)):
            varied = [(k, v) for (k, _), v in zip(axes, point)]
            overrides = [kv for a, _, kv in params if a in (None, algo)] + [f"{k}:{v!r}" for k, v in varied]
            label = " ".join([algo] + [f"{k}={v}" for k, v in varied])
            for seed in seeds:
                name = slug("_".join([algo] + [f"{k}-{v}" for k, v in varied] + [f"seed{seed}"]))
                argv = ["--algo", algo, "--env", args.env, "--seed", str(seed)]
                if args.n_timesteps is not None:
                    argv += ["-n", str(args.n_timesteps)]
                argv += ["-f", str(out / name)]
                if overrides:
                    argv += ["-params", *overrides]
                argv += rest
                try:
                    zoo_argv(argv)
                except CLIError as exc:
                    raise CLIError(f"trial {name}: {exc}") from None
                point_kv = tuple((k, repr(v)) for k, v in varied)
                trials.append(
                    Trial(name, algo, seed, args.env, point_kv, label, tuple(argv), str(out / name), cwd)
                )
    names = [t.name for t in trials]
    if len(set(names)) != len(names):
        raise CLIError(f"two trials would share a folder name: {names}; give distinct grid values")
    return trials


# --------------------------------------------------------------------------------------------------
# One trial (in a worker: this process, a pool process or a Ray task)
# --------------------------------------------------------------------------------------------------
def _tail(path: Path, n: int = 15) -> str:
    try:
        return "\n".join(path.read_text(errors="replace").splitlines()[-n:])
    except OSError:
        return ""


def run_trial(trial: Trial) -> dict[str, Any]:
    """``cfsr-train`` of the trial in a child process; its wall-clock time, and its folder packed as a tar.gz
    when it ran on another Ray node than the sweep. Raises when the run fails, with the log's last lines."""
    folder = Path(trial.log_folder)
    folder.mkdir(parents=True, exist_ok=True)
    log_path = folder / "train.log"
    cmd = [sys.executable, "-m", "training.train", *trial.argv]
    cwd = trial.cwd if trial.cwd and Path(trial.cwd).is_dir() else str(folder)
    t0 = time.perf_counter()
    with open(log_path, "w") as log:
        log.write("cfsr-train " + shlex.join(trial.argv) + "\n")
        log.flush()
        rc = subprocess.run(cmd, stdout=log, stderr=subprocess.STDOUT, cwd=cwd).returncode
    wall = time.perf_counter() - t0
    if rc != 0:
        raise RuntimeError(
            f"cfsr-train exited with status {rc} (log: {log_path}); its last lines:\n{_tail(log_path)}"
        )
    result: dict[str, Any] = {"name": trial.name, "wall_s": wall}
    if trial.driver_node is not None:
        import ray

        if ray.get_runtime_context().get_node_id() != trial.driver_node:
            buf = io.BytesIO()
            with tarfile.open(fileobj=buf, mode="w:gz") as tar:
                tar.add(folder, arcname=".")
            result["archive"] = buf.getvalue()
    return result


# --------------------------------------------------------------------------------------------------
# Collecting the results
# --------------------------------------------------------------------------------------------------
def run_folder(trial: Trial) -> Path | None:
    """The trial's zoo run folder ``<algo>/<EnvName>_<k>`` (the newest: a re-run trial adds a ``k``)."""
    root = Path(trial.log_folder) / trial.algo
    stem = env_name(trial.env_id)
    runs = [p for p in root.glob(f"{stem}_*") if p.name.rpartition("_")[2].isdigit()]
    return max(runs, key=lambda p: int(p.name.rpartition("_")[2])) if runs else None


def trained_steps(model_zip: Path) -> int | None:
    """``num_timesteps`` of an SB3 model file (its ``data`` JSON), without loading the model."""
    try:
        with zipfile.ZipFile(model_zip) as zf:
            return int(json.loads(zf.read("data"))["num_timesteps"])
    except (OSError, KeyError, ValueError, zipfile.BadZipFile):
        return None


def trial_row(trial: Trial, result: dict[str, Any] | None, error: str | None) -> dict[str, Any]:
    """One row of the sweep table (``sweep.csv``'s columns)."""
    from training.callbacks import curve_score
    from training.plots import read_curve

    row: dict[str, Any] = {
        "trial": trial.name,
        "algo": trial.algo,
        "seed": trial.seed,
        "params": " ".join(f"{k}:{v}" for k, v in trial.params),
        "status": "ok" if error is None else "failed",
        "error": error or "",
        "wall_s": round(result["wall_s"], 1) if result else math.nan,
        "run_dir": "",
        "model": "",
        "reach_curve": "",
        "steps": math.nan,
        "curve_points": 0,
    }
    for which in ("best", "last"):
        for key in ("timesteps", "success_5mm", "success_1cm", "success_5cm", "collision", "final_d_mean_m"):
            row[f"{which}_{key}"] = math.nan
    folder = run_folder(trial)
    if folder is None:
        return row
    row["run_dir"] = str(folder)
    model = folder / f"{env_name(trial.env_id)}.zip"
    if model.is_file():
        row["model"] = str(model)
        steps = trained_steps(model)
        row["steps"] = steps if steps is not None else math.nan
    curve_path = folder / "reach_curve.csv"
    if curve_path.is_file():
        try:
            curve = read_curve(curve_path)
        except ValueError:
            return row
        row["reach_curve"] = str(curve_path)
        points = [{k: float(v[i]) for k, v in curve.items()} for i in range(len(curve["timesteps"]))]
        row["curve_points"] = len(points)
        best = max(points, key=curve_score)
        for which, point in (("best", best), ("last", points[-1])):
            for key in (
                "timesteps",
                "success_5mm",
                "success_1cm",
                "success_5cm",
                "collision",
                "final_d_mean_m",
            ):
                row[f"{which}_{key}"] = point[key]
    return row


def _num(value: Any, spec: str) -> str:
    if isinstance(value, float) and math.isnan(value):
        return "—"
    return spec.format(value)


def _success(row: dict[str, Any], which: str) -> str:
    keys = (f"{which}_success_5mm", f"{which}_success_1cm", f"{which}_success_5cm")
    if any(isinstance(row[k], float) and math.isnan(row[k]) for k in keys):
        return "—"
    return " / ".join(f"{row[k]:.1f}" for k in keys)


def sweep_markdown(rows: list[dict[str, Any]], trials: list[Trial], title: str, plot: str | None) -> str:
    """``sweep.md``: the per-trial table (RESULTS.md's RL table), the failures and the commands."""
    headers = [
        "trial", "algo", "seed", "grid point", "steps trained", "wall-clock (s)", "best point: steps",
        "succ 5 mm / 1 cm / 5 cm", "collisions", "mean final d (mm)", "last point: steps",
        "succ 5 mm / 1 cm / 5 cm", "collisions", "mean final d (mm)",
    ]  # fmt: skip
    lines = [f"# {title}", ""]
    if plot:
        lines += [f"![learning curves]({plot})", ""]
    lines += ["| " + " | ".join(headers) + " |", "|" + "|".join("---" for _ in headers) + "|"]
    for r in rows:
        cells = [r["trial"], r["algo"], str(r["seed"]), r["params"] or "—", _num(r["steps"], "{:,}")]
        cells.append(_num(r["wall_s"], "{:.0f}"))
        for which in ("best", "last"):
            cells += [
                _num(r[f"{which}_timesteps"], "{:,.0f}"),
                _success(r, which),
                _num(r[f"{which}_collision"], "{:.1f}"),
                _num(r[f"{which}_final_d_mean_m"] * 1e3, "{:.0f}"),
            ]
        lines.append("| " + " | ".join(cells) + " |")
    lines += [
        "",
        "Learning-curve points (`reach_curve.csv`, training.callbacks.ReachCurveCallback): success on fixed "
        "validation tasks (deterministic policy); best point: success at 5 cm net of collisions, then at "
        "5 mm; wall-clock: the whole cfsr-train run. Each trial's full command is under Commands.",
        "",
    ]
    failed = [r for r in rows if r["status"] != "ok"]
    if failed:
        lines += ["## Failed trials", ""]
        lines += [f"- `{r['trial']}`: {r['error']}" for r in failed]
        lines.append("")
    lines += ["## Commands", "", "```bash"]
    lines += ["cfsr-train " + shlex.join(t.argv) for t in trials]
    lines += ["```", ""]
    return "\n".join(lines)


def collect(
    trials: list[Trial], results: list[dict | None], errors: dict[int, str], out_dir: Path, title: str
) -> dict[str, Path]:
    """Unpack the trials sent back from other nodes; write ``learning_curves.png``, ``sweep.md`` and
    ``sweep.csv``."""
    out_dir.mkdir(parents=True, exist_ok=True)
    for trial, result in zip(trials, results):
        if result and result.get("archive"):
            with tarfile.open(fileobj=io.BytesIO(result["archive"]), mode="r:gz") as tar:
                kwargs = {"filter": "data"} if hasattr(tarfile, "data_filter") else {}
                tar.extractall(trial.log_folder, **kwargs)  # noqa: S202 - our own trial's folder
    rows = [trial_row(t, r, errors.get(i)) for i, (t, r) in enumerate(zip(trials, results))]
    paths: dict[str, Path] = {}
    runs: dict[str, list[str]] = {}
    for trial, row in zip(trials, rows):
        if row["reach_curve"]:
            runs.setdefault(trial.label, []).append(row["reach_curve"])
    if runs:
        from training.plots import plot_reach_curves

        paths["plot"] = plot_reach_curves(runs, out_dir / "learning_curves.png", title=title)
    paths["md"] = out_dir / "sweep.md"
    paths["md"].write_text(sweep_markdown(rows, trials, title, "learning_curves.png" if runs else None))
    paths["csv"] = out_dir / "sweep.csv"
    with open(paths["csv"], "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    return paths


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args, rest = parser.parse_known_args(argv)
    session = ExitStack()
    try:
        trials = build_trials(args, rest)
        if args.backend == "ray":
            ray = session.enter_context(ray_session(args.address))
            node = ray.get_runtime_context().get_node_id()
            trials = [replace(t, driver_node=node) for t in trials]
    except CLIError as exc:
        parser.error(str(exc))
    out_dir = Path(args.output_dir)
    workers = args.workers if args.workers is not None or args.backend == "ray" else 1
    t0 = time.time()
    with session:
        where = "as Ray tasks" if args.backend == "ray" else f"{workers} at a time on this machine"
        print(f"cfsr-sweep: {len(trials)} trials on {args.env} {where}", flush=True)
        for t in trials:
            print(f"  {t.name}: cfsr-train {shlex.join(t.argv)}", flush=True)
        results, failures = run_tasks(
            run_trial,
            trials,
            workers,
            args.backend,
            progress=not args.no_progress,
            desc="trials",
            unit="trial",
            max_retries=args.max_retries,
            num_cpus=args.cpus_per_trial,
        )
    errors = {f.index: f.error for f in failures}
    title = f"cfsr-sweep: {args.env}, {len(trials)} trials"
    paths = collect(trials, results, errors, out_dir, title)
    print(paths["md"].read_text())
    for f in failures:
        print(f"cfsr-sweep: FAILED trial {trials[f.index].name}: {f.error}", file=sys.stderr)
    if failures:
        print(
            f"cfsr-sweep: {len(failures)} of {len(trials)} trials failed; see {paths['md']}", file=sys.stderr
        )
        return 1
    print(f"wrote {out_dir} in {time.time() - t0:.0f} s", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
