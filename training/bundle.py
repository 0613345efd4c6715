"""``python -m training.bundle RUN_DIR NAME [--curves CSV ...]``: ship a zoo run (or a ``cfsr-distill`` run,
:func:`bundle_distilled`) as a bundled baseline.

The bundle is ``training/baselines/NAME``.

Copies the policy :class:`~training.callbacks.ReachCurveCallback` kept as best on its success-rate curve
(``best_reach_model.zip`` + ``best_reach_vecnormalize.pkl``; ``--final`` takes zoo's final model instead,
``--at T`` the curve point at T steps that the callback kept in ``reach_points/``),
zoo's resolved ``config.yml``, ``args.yml`` and ``command.txt``, the run's ``reach_curve.csv`` and the
learning curves of every seed given with ``--curves`` (and their plot), so the bundle says exactly how it was
trained and how to train it again. :func:`training.agents.load_model` reads the result.

``--handover R``, ``--shield navigation [--shield-band LO HI]`` and ``--fallback navigation
[--fallback-window K] [--fallback-progress M]`` give a distilled student the greedy finish, the obstacle
shield and the stall fallback (:func:`add_guards`), from its ``cfsr-distill`` run or in place on its bundle
(RUN_DIR = the bundle).
"""

from __future__ import annotations

import argparse
import copy
import csv
import shlex
import shutil
import sys
from pathlib import Path
from typing import Any

import yaml

from training.agents import _zoo_yaml, baselines_dir

#: The repository root (paths inside it are recorded relative to it).
REPO = Path(__file__).resolve().parents[1]
#: Flags whose value is a folder or file of the run's machine, and what a record calls it instead.
_PATH_FLAGS = {"-f": "logs", "--log-folder": "logs", "-i": None, "--trained-agent": None}


def portable_path(path: str, flag: str | None = None) -> str:
    """``path`` as a record holds it: relative to the repository when inside it, ``logs`` for zoo's log
    folder, else ``<its folder's name>/<its name>`` (no machine paths)."""
    p = Path(path)
    if not p.is_absolute():
        return path
    try:
        return str(p.resolve().relative_to(REPO))
    except ValueError:
        pass
    if flag is not None and _PATH_FLAGS.get(flag):
        return _PATH_FLAGS[flag]
    return str(Path(p.parent.name) / p.name) if p.parent.name else p.name


def portable_command(command: str) -> str:
    """Zoo's logged command line (argv joined by spaces) without machine paths: the interpreter as
    ``python`` (``python .../bin/cfsr-train`` as ``cfsr-train``), every absolute path :func:`portable_path`'s
    way."""
    tokens = command.split()  # zoo joined argv with spaces, unquoted: no shlex here
    if len(tokens) > 1 and Path(tokens[0]).name.startswith("python") and Path(tokens[1]).parent.name == "bin":
        tokens = [Path(tokens[1]).name, *tokens[2:]]  # `python .../bin/cfsr-train ...` is `cfsr-train ...`
    out = []
    for k, tok in enumerate(tokens):
        if k == 0 and Path(tok).name.startswith("python"):
            out.append("python")
        elif tok.startswith("/"):
            out.append(portable_path(tok, tokens[k - 1] if k else None))
        else:
            out.append(tok)
    return " ".join(out)


def command_from_args(args: dict[str, Any]) -> str:
    """A runnable command equivalent to the run zoo's ``args.yml`` describes (zoo's own ``command.txt`` joins
    the argv without quoting, so a ``-params`` value with spaces does not survive it), without machine
    paths; ``cfsr-train`` for the algorithms zoo's own CLI cannot find (``ppo_lag``)."""
    algo = args["algo"]
    zoo = algo != "ppo_lag"
    cmd = ["python", "-m", "rl_zoo3.train"] if zoo else ["cfsr-train"]
    cmd += ["--algo", algo, "--env", args["env"]]
    if zoo:
        cmd += ["--gym-packages", *(args.get("gym_packages") or ["cfsr_gym"])]
    if args.get("conf_file"):
        cmd += ["-conf", portable_path(str(args["conf_file"]))]
    cmd += ["--seed", str(args["seed"]), "--vec-env", str(args.get("vec_env", "dummy"))]
    cmd += [
        "--num-threads",
        str(args.get("num_threads", -1)),
        "-f",
        portable_path(str(args["log_folder"]), "-f"),
    ]
    for key, flag in (
        ("eval_freq", "--eval-freq"),
        ("eval_episodes", "--eval-episodes"),
        ("save_freq", "--save-freq"),
    ):
        if args.get(key) is not None:
            cmd += [flag, str(args[key])]
    if int(args.get("n_timesteps") or -1) > 0:
        cmd += ["-n", str(int(args["n_timesteps"]))]
    if args.get("trained_agent"):
        cmd += ["-i", portable_path(str(args["trained_agent"]), "-i")]
    if args.get("env_kwargs"):
        cmd += ["--env-kwargs", *(f"{k}:{v!r}" for k, v in args["env_kwargs"].items())]
    if args.get("hyperparams"):
        cmd += ["-params", *(f"{k}:{v!r}" for k, v in args["hyperparams"].items())]
    return " ".join(_quote(t) for t in cmd)


def _quote(token: str) -> str:
    """Shell quoting that keeps a Python literal readable (double quotes round single-quoted strings)."""
    if token == shlex.quote(token):
        return token
    if '"' not in token and not any(c in token for c in "$`\\!"):
        return f'"{token}"'
    return shlex.quote(token)


def write_record(out: Path, notes: str = "") -> dict[str, Any]:
    """``record.yml`` of a bundle folder, from what it holds (zoo's ``command.txt``, ``args.yml``,
    ``config.yml``, the model and its curve), and ``command.txt`` / ``args.yml`` rewritten without machine
    paths. Fields: the command as it ran, algo, env, seed, the YAML's ``n_timesteps`` and ``-n`` (which
    wins), the model's own step count, the initial model (``-i``), the curve's validation seeds and the
    row the bundle was picked at, the residual prior if any."""
    from stable_baselines3.common.save_util import load_from_zip_file

    from training.callbacks import CURVE_SEED_BASE
    from training.residual import residual_config

    out = Path(out)
    previous = yaml.safe_load((out / "record.yml").read_text()) if (out / "record.yml").is_file() else None
    # command.txt is zoo's line until the first record rewrites it; a re-record keeps the logged one
    logged = (
        previous["command_as_logged"] if previous else portable_command((out / "command.txt").read_text())
    )
    args = _zoo_yaml(out / "args.yml")
    command = command_from_args(args)
    (out / "command.txt").write_text(command + "\n")
    for key in ("log_folder", "trained_agent", "conf_file"):
        if args.get(key):
            args[key] = portable_path(str(args[key]), {"log_folder": "-f", "trained_agent": "-i"}.get(key))
    (out / "args.yml").write_text(yaml.safe_dump(dict(args), sort_keys=True))
    config = _zoo_yaml(out / "config.yml")
    data, _, _ = load_from_zip_file(out / "model.zip", device="cpu", load_data=True)
    curve_kwargs: dict = {}
    for entry in config.get("callback") or []:
        if isinstance(entry, dict) and "training.callbacks.ReachCurveCallback" in entry:
            curve_kwargs = entry["training.callbacks.ReachCurveCallback"] or {}
    picked = None
    if (out / "reach_curve.csv").is_file():
        with open(out / "reach_curve.csv") as fh:
            rows = [{k: float(v) for k, v in r.items()} for r in csv.DictReader(fh)]
        steps = int(data["num_timesteps"])
        at = [r for r in rows if int(r["timesteps"]) == steps]
        picked = {"timesteps": steps, "row": at[0] if at else None}
    n_curve = int(curve_kwargs.get("n_episodes", 10))
    residual = residual_config(config.get("env_wrapper"))
    record = {
        "command": command,
        "command_as_logged": logged,
        "algo": args.get("algo"),
        "env": args.get("env"),
        "seed": args.get("seed"),
        "n_timesteps_yaml": config.get("n_timesteps"),
        "n_timesteps_flag": int(args.get("n_timesteps") or -1),
        "model_num_timesteps": int(data["num_timesteps"]),
        "initial_model": args.get("trained_agent") or None,
        "curve_seeds": f"{CURVE_SEED_BASE}-{CURVE_SEED_BASE + n_curve - 1}" if curve_kwargs else None,
        "curve_eval_freq": curve_kwargs.get("eval_freq"),
        "picked_at": picked,
        "residual_scale": None if residual is None else residual.scale,
        "residual_prior": None if residual is None else residual.prior,
        "notes": notes,
    }
    if residual is not None and residual.fade_radius is not None:  # (older records have no such key)
        record.pop("notes")
        record.update(residual_fade_radius=residual.fade_radius, notes=notes)
    (out / "record.yml").write_text(yaml.safe_dump(record, sort_keys=False))
    return record


def bundle(
    run_dir: Path,
    name: str,
    curves: list[Path],
    final: bool = False,
    root: Path | None = None,
    notes: str = "",
    at: int | None = None,
) -> Path:
    run_dir = Path(run_dir)
    meta = [p for p in run_dir.iterdir() if p.is_dir() and (p / "config.yml").is_file()]
    if len(meta) != 1:
        raise ValueError(f"{run_dir} is not a zoo run folder (no single <EnvName>/config.yml inside)")
    meta_dir = meta[0]
    if final and at is not None:
        raise ValueError("--final and --at name two different models: give one")
    if final:
        model, vec = run_dir / f"{meta_dir.name}.zip", meta_dir / "vecnormalize.pkl"
    elif at is not None:
        from training.callbacks import POINTS_DIR

        model, vec = run_dir / POINTS_DIR / f"model_{at}.zip", run_dir / POINTS_DIR / f"vecnormalize_{at}.pkl"
        if not model.is_file():
            kept = sorted(int(p.stem.split("_")[1]) for p in (run_dir / POINTS_DIR).glob("model_*.zip"))
            raise ValueError(f"no curve point at {at} steps in {run_dir / POINTS_DIR}; kept: {kept}")
    else:
        model, vec = run_dir / "best_reach_model.zip", run_dir / "best_reach_vecnormalize.pkl"
    if not model.is_file():
        raise ValueError(f"no model {model}")
    out = (root or baselines_dir()) / name
    out.mkdir(parents=True, exist_ok=True)
    # An earlier bundle of this name was another run: its record (whose logged command write_record would
    # keep, as on a re-record) and its seeds' curves must not stay behind.
    (out / "record.yml").unlink(missing_ok=True)
    shutil.rmtree(out / "curves", ignore_errors=True)
    shutil.copy(model, out / "model.zip")
    if vec.is_file():
        shutil.copy(vec, out / "vecnormalize.pkl")
    for f in ("config.yml", "args.yml", "command.txt"):
        if (meta_dir / f).is_file():
            shutil.copy(meta_dir / f, out / f)
    if (run_dir / "reach_curve.csv").is_file():
        shutil.copy(run_dir / "reach_curve.csv", out / "reach_curve.csv")
    if curves:
        from training.plots import plot_reach_curves, run_label

        cdir = out / "curves"
        cdir.mkdir(exist_ok=True)
        for k, c in enumerate(curves):
            shutil.copy(c, cdir / f"{run_label(Path(c), k)}.csv")
        algo = name.split("-", 1)[0]
        plot_reach_curves({algo: sorted(cdir.glob("*.csv"))}, out / "learning_curve.png", title=name)
    if (out / "command.txt").is_file():
        write_record(out, notes)
    return out


def _guard_record(config_path: Path) -> dict:
    """``{"shield": {"prior", "band_m"}}`` and ``{"fallback": {"prior", "window_steps", "progress_m"}}`` for
    the guards the student's config.yml names (neither: ``{}``)."""
    from training.residual import handover_config

    if not config_path.is_file():
        return {}
    ho = handover_config((yaml.safe_load(config_path.read_text()) or {}).get("env_wrapper"))
    out = {}
    if ho is not None and ho.shield is not None:
        out["shield"] = {"prior": ho.shield, "band_m": list(ho.shield_band)}
    if ho is not None and ho.fallback is not None:
        out["fallback"] = {
            "prior": ho.fallback,
            "window_steps": ho.fallback_window,
            "progress_m": ho.fallback_progress,
        }
    return out


def bundle_distilled(run_dir: Path, name: str, notes: str = "", root: Path | None = None) -> Path:
    """Ship a ``cfsr-distill`` run folder as the bundle ``name`` (``distilled-<Task>``): its ``best/`` student
    (``model.zip``, ``vecnormalize.pkl``, ``args.yml``), the run's ``curve.csv`` and plot as
    ``distill_curve.csv`` / ``learning_curve.png``, ``distill.yml``, and a ``record.yml`` / ``command.txt``
    without machine paths: the command, env, seed, student, labels and rounds, the training and validation
    seeds and the curve row it was picked at."""
    run_dir = Path(run_dir)
    info_path, best = run_dir / "distill.yml", run_dir / "best"
    if not info_path.is_file() or not (best / "model.zip").is_file():
        raise ValueError(f"{run_dir} is not a finished cfsr-distill run (no distill.yml and best/model.zip)")
    info = yaml.safe_load(info_path.read_text())
    if not name.startswith("distilled-") or name.split("-", 1)[1] != info["env_id"].split("/")[1]:
        raise ValueError(
            f"a distilled bundle is named distilled-<Task>: distilled-{info['env_id'].split('/')[1]}"
        )
    out = (root or baselines_dir()) / name
    out.mkdir(parents=True, exist_ok=True)
    for f in ("model.zip", "vecnormalize.pkl"):
        shutil.copy(best / f, out / f)
    if (best / "config.yml").is_file():  # a residual or handover student loads with its prior
        shutil.copy(best / "config.yml", out / "config.yml")
    else:  # a plain student: no earlier bundle's wrapper may stay behind
        (out / "config.yml").unlink(missing_ok=True)
    command = portable_command(info["command"])
    student = yaml.safe_load((best / "args.yml").read_text())
    student["command"] = command
    (out / "args.yml").write_text(yaml.safe_dump(student, sort_keys=False))
    shutil.copy(run_dir / "curve.csv", out / "distill_curve.csv")
    if (run_dir / "curve.png").is_file():
        shutil.copy(run_dir / "curve.png", out / "learning_curve.png")
    info["out"], info["command"] = portable_path(str(info["out"]), "-o"), command
    (out / "distill.yml").write_text(yaml.safe_dump(info, sort_keys=False))
    with open(run_dir / "curve.csv") as fh:
        rows = list(csv.DictReader(fh))
    picked = [r for r in rows if r["agent"] == "distilled" and int(r["round"]) == int(info["best_round"])]
    record = {
        "command": command,
        "algo": "distilled",
        "env": info["env_id"],
        "seed": info["seed"],
        "student": info.get("student", "mlp"),
        **(
            {"handover_radius": info["handover"], "handover_prior": info["prior"]}
            if info.get("handover")
            else {}
        ),
        **_guard_record(out / "config.yml"),
        "labels": int(student["labels"]),
        "rounds": int(info["best_round"]) + 1,
        "train_seeds": student.get("train_seeds", info["train_seeds"]),  # the picked round's, not the run's
        "validation_seeds": info["validation_seeds"],
        "picked_at": {"round": int(info["best_round"]), "row": picked[0] if picked else None},
        "notes": notes,
    }
    (out / "record.yml").write_text(yaml.safe_dump(record, sort_keys=False))
    (out / "command.txt").write_text(command + "\n")
    return out


def add_guards(
    bundle_dir: Path,
    shield: str | None = None,
    band: tuple[float, float] | None = None,
    handover: float | None = None,
    command: str = "",
    fallback: str | None = None,
    fallback_window: int | None = None,
    fallback_progress: float | None = None,
) -> Path:
    """Give a distilled bundle, at bundling, what ``training.residual`` composes around a student (its
    module docstring): a ``handover`` to the greedy reach at that radius (m; for a student without one),
    the ``shield`` over the clearance ``band`` and the ``fallback`` on its stall test (``fallback_window``
    steps, ``fallback_progress`` m; the defaults where None), these two for a student that hands over or is
    given a handover here. Its ``config.yml`` names the ``training.residual.PriorHandover`` entry, its
    ``record.yml`` lists what each call added (``added_at_bundling``, with its command) and that the
    student's weights are unchanged; the student loads with them from then on
    (:func:`training.agents.load_model`)."""
    from training.residual import (
        DEFAULT_PRIOR,
        DEFAULT_SHIELD_BAND,
        HANDOVER_PATH,
        PRIORS,
        _check_band,
        _check_radius,
        fallback_settings,
        handover_config,
        residual_config,
    )

    bundle_dir = Path(bundle_dir)
    cfg_path, rec_path = bundle_dir / "config.yml", bundle_dir / "record.yml"
    cfg = (yaml.safe_load(cfg_path.read_text()) if cfg_path.is_file() else None) or {}
    wrapper = cfg.get("env_wrapper")
    record = yaml.safe_load(rec_path.read_text()) if rec_path.is_file() else {}
    added = {}
    if handover is not None:
        radius = _check_radius(handover)
        if handover_config(wrapper) is not None or residual_config(wrapper) is not None:
            raise ValueError(f"{bundle_dir} already composes its student with a prior (its config.yml)")
        wrapper = {HANDOVER_PATH: {"radius": radius, "prior": DEFAULT_PRIOR}}
        cfg = {"algo": cfg.get("algo", "ppo"), "env_wrapper": wrapper}
        record.update(handover_radius=radius, handover_prior=DEFAULT_PRIOR)
        added["handover"] = {"radius_m": radius, "prior": DEFAULT_PRIOR}
    window, progress = fallback_settings(fallback, fallback_window, fallback_progress)
    guards = {}
    if shield is not None:
        lo, hi = _check_band(DEFAULT_SHIELD_BAND if band is None else band)
        guards.update(shield=shield, shield_band=[lo, hi])
    if fallback is not None:
        guards.update(fallback=fallback, fallback_window=window, fallback_progress=progress)
    if guards:
        if handover_config(wrapper) is None:
            raise ValueError(
                f"{bundle_dir} is not a handover bundle (its config.yml names no {HANDOVER_PATH}): the "
                "shield and the fallback guard a student that hands over (cfsr-distill --handover R, or "
                "--handover R here)"
            )
        for name in (shield, fallback):
            if name is not None and name not in PRIORS:
                raise ValueError(f"unknown prior {name!r}: choose one of {sorted(PRIORS)}")
        entries = wrapper if isinstance(wrapper, list) else [wrapper]
        for k, entry in enumerate(entries):
            if entry == HANDOVER_PATH:
                entries[k] = entry = {HANDOVER_PATH: {}}
            if isinstance(entry, dict) and HANDOVER_PATH in entry:
                kwargs = entry[HANDOVER_PATH] = dict(entry[HANDOVER_PATH] or {})
                kwargs.update(guards)
        cfg["env_wrapper"] = entries if isinstance(wrapper, list) else entries[0]
    if not added and not guards:
        raise ValueError("nothing to add: give a handover radius, a shield, a fallback or several")
    cfg_path.write_text(yaml.safe_dump(cfg, sort_keys=False))
    recorded = _guard_record(cfg_path)  # recorded as bundle_distilled records a student's own guards
    for key, name in (("shield", shield), ("fallback", fallback)):
        if name is not None:
            record[key] = recorded[key]
            added[key] = copy.deepcopy(recorded[key])  # (a shared list would dump as a YAML anchor)
    earlier = record.get("added_at_bundling") or []
    record["added_at_bundling"] = [  # every addition, in order (an earlier single one was a mapping)
        *([earlier] if isinstance(earlier, dict) else earlier),
        {
            **added,
            "note": "the student's weights are as distilled",
            **({"command": command} if command else {}),
        },
    ]
    rec_path.write_text(yaml.safe_dump(record, sort_keys=False))
    return bundle_dir


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m training.bundle", description=__doc__.splitlines()[0])
    p.add_argument(
        "run_dir",
        type=Path,
        help="zoo run folder (e.g. logs/ppo/CFSR-RandomReach-v0_1) or cfsr-distill -o folder",
    )
    p.add_argument("name", help="bundle name, e.g. ppo-RandomReach-v0")
    p.add_argument("--curves", nargs="*", type=Path, default=[], help="reach_curve.csv of every seed")
    p.add_argument("--final", action="store_true", help="zoo's final model instead of the curve's best")
    p.add_argument("--at", type=int, default=None, help="the curve point at this many steps (reach_points/)")
    p.add_argument("--notes", default="", help="what the record should say besides the command (free text)")
    p.add_argument(
        "--handover",
        type=float,
        default=None,
        metavar="R",
        help="for a distilled student without one: hand the final approach to the greedy reach at R m "
        "(training.residual.PriorHandover); RUN_DIR may then be the bundle itself, to add it in place",
    )
    from training.residual import (
        DEFAULT_FALLBACK_PROGRESS,
        DEFAULT_FALLBACK_WINDOW,
        PRIORS,
        add_shield_arguments,
        fallback_settings,
    )

    add_shield_arguments(
        p,
        "for a handover student (cfsr-distill --handover, or --handover here): the prior that takes over "
        "near an obstacle (navigation); RUN_DIR may then be the bundle itself, to add it in place",
    )
    p.add_argument(
        "--fallback",
        default=None,
        choices=sorted(PRIORS),
        help="for a handover student: the prior that flies the rest of an episode once the student stalls "
        "(training.residual's fallback), alone, unshielded: an avoider (navigation) where there are "
        "obstacles; RUN_DIR may then be the bundle itself",
    )
    p.add_argument(
        "--fallback-window",
        type=int,
        default=None,
        metavar="K",
        help=f"with --fallback: the stall test's window in agent steps (unset: {DEFAULT_FALLBACK_WINDOW})",
    )
    p.add_argument(
        "--fallback-progress",
        type=float,
        default=None,
        metavar="M",
        help="with --fallback: the progress (m) towards the grasp point the student must make in that "
        f"window (unset: {DEFAULT_FALLBACK_PROGRESS})",
    )
    args = p.parse_args(argv)
    if args.shield_band is not None and args.shield is None:
        p.error("--shield-band needs --shield (the prior that takes over)")
    try:  # before anything is written
        fallback_settings(args.fallback, args.fallback_window, args.fallback_progress)
    except ValueError as exc:
        p.error(str(exc))
    guards = args.shield is not None or args.handover is not None or args.fallback is not None
    try:
        target = (baselines_dir() / args.name).resolve()
        if guards and args.run_dir.resolve() == target:
            out = target  # added to a shipped bundle in place
        elif (args.run_dir / "distill.yml").is_file():
            out = bundle_distilled(args.run_dir, args.name, notes=args.notes)
        elif guards:
            raise ValueError(
                "--handover, --shield and --fallback are for a cfsr-distill run or its bundle, not a zoo run"
            )
        else:
            out = bundle(args.run_dir, args.name, args.curves, args.final, notes=args.notes, at=args.at)
        if guards:
            argv_ = sys.argv[1:] if argv is None else list(argv)
            command = "python -m training.bundle " + " ".join(
                shlex.quote(portable_path(a) if Path(a).is_absolute() else a) for a in argv_
            )
            band = tuple(args.shield_band) if args.shield_band is not None else None
            add_guards(
                out,
                args.shield,
                band,
                args.handover,
                command,
                args.fallback,
                args.fallback_window,
                args.fallback_progress,
            )
        print(out)
    except (ValueError, FileNotFoundError) as exc:
        p.error(str(exc))
    return 0


if __name__ == "__main__":
    sys.exit(main())
