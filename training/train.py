"""``cfsr-train``: a thin entry over rl-baselines3-zoo's trainer (``python -m rl_zoo3.train``) for cfsr-gym.

It checks the command (algorithm, env id, hyperparameter file and keys) and reports mistakes with the valid
choices, then hands zoo the same run with ``--gym-packages cfsr_gym``, the packaged hyperparameter file
``training/hyperparams/<algo>.yml`` (zoo's own format) unless ``-conf`` names another, and ``--device cpu``.
So ``cfsr-train --algo ppo --env CFSR/RandomReach-v0 -n 1000000 --seed 0 --vec-env subproc`` is exactly::

    python -m rl_zoo3.train --algo ppo --env CFSR/RandomReach-v0 --gym-packages cfsr_gym \\
        -conf training/hyperparams/ppo.yml --seed 0 --device cpu --vec-env subproc -n 1000000

and zoo's seeds, ``-optimize`` (optuna), ``--eval-freq``, ``--save-freq``, ``rl_zoo3.plots`` and its folder
layout (``<log-folder>/<algo>/<EnvName>_<k>/``) come with it. Every zoo flag passes through unchanged.
Flags of our own, translated for zoo:

==========================  ==========================================================================
``--n-envs N``              ``-params n_envs:N``
``--max-episode-steps N``   ``--env-kwargs max_episode_steps:N`` (gym.make's TimeLimit, inside the Monitor)
``--resume RUN_OR_ZIP``     zoo's ``-i`` (continue a run: a ``.zip``, or a run folder holding
                            ``<EnvName>.zip``) into a new run folder; zoo reloads the weights and its
                            ``vecnormalize.pkl``, the step counter starts again from 0
``--vec-env native``        zoo's ``--vec-env dummy`` with ``ExperimentManager.default_vec_env_cls`` (zoo's
                            hook for special VecEnvs) set to :class:`training.native_vec.NativeVecEnv`
                            (zoo's ``args.yml`` then says ``dummy``; ``dummy`` and ``subproc`` pass through)
==========================  ==========================================================================

The earlier hand-written trainer's ``evaluations.csv`` is replaced by zoo's ``evaluations.npz`` and, for
success at 5 mm / 1 cm / 5 cm against steps and wall-clock time, by
:class:`training.callbacks.ReachCurveCallback` (``reach_curve.csv``), which the shipped files enable.
"""

from __future__ import annotations

import argparse
import inspect
import shlex
import sys
from importlib import resources
from pathlib import Path
from typing import Any

import yaml

from training.cli import CLIError, check_env_id, env_name, parse_key_values

#: Keys of a zoo hyperparameter block that zoo consumes itself (not constructor arguments).
ZOO_KEYS = (
    "policy",
    "n_timesteps",
    "n_envs",
    "normalize",
    "normalize_kwargs",
    "env_wrapper",
    "vec_env_wrapper",
    "frame_stack",
    "callback",
    "monitor_kwargs",
    "env_kwargs",
    "noise_type",
    "noise_std",
)
#: ``--vec-env`` choices: zoo's two and the native vector env (zoo's hook for special VecEnvs).
VEC_ENVS = ("dummy", "subproc", "native")
#: Zoo algorithms that act in a continuous (Box) action space like ours.
DISCRETE_ONLY = ("dqn", "qrdqn")


def zoo_algos() -> dict[str, Any]:
    """rl-baselines3-zoo's algorithm table (with our ``ppo_lag``), minus the discrete-action ones."""
    from rl_zoo3.utils import ALGOS

    from training.ppo_lag import register_with_zoo

    register_with_zoo()

    return {k: v for k, v in ALGOS.items() if k not in DISCRETE_ONLY}


def packaged_hyperparams() -> dict[str, Path]:
    """algo → shipped hyperparameter file."""
    root = Path(str(resources.files("training").joinpath("hyperparams")))
    return {p.stem: p for p in sorted(root.glob("*.yml"))}


def hyperparams_file(algo: str, conf_file: str | None) -> Path:
    if conf_file is not None:
        path = Path(conf_file)
        if not path.is_file():
            raise CLIError(f"-conf: no such file {conf_file!r}")
        return path
    files = packaged_hyperparams()
    if algo not in files:
        raise CLIError(
            f"no shipped hyperparameters for {algo!r} (shipped: {', '.join(files)}); pass -conf FILE.yml"
        )
    return files[algo]


def load_hyperparams(algo: str, env_id: str, conf_file: str | None = None) -> dict[str, Any]:
    """The env id's block of the zoo hyperparameter file (zoo merges nothing else)."""
    path = hyperparams_file(algo, conf_file)
    try:
        table = yaml.safe_load(path.read_text()) or {}  # zoo's own loader (ExperimentManager), no python tags
    except yaml.YAMLError as exc:
        raise CLIError(f"{path}: not valid YAML ({exc})") from None
    if not isinstance(table, dict) or env_id not in table:
        blocks = ", ".join(k for k in (table if isinstance(table, dict) else {}) if isinstance(k, str))
        raise CLIError(f"{path} has no block for {env_id!r}; it has: {blocks or '(none)'}")
    block = table[env_id]
    if not isinstance(block, dict):
        raise CLIError(f"{path}: the {env_id!r} block must be a mapping of hyperparameters")
    return dict(block)


def valid_hyperparams(algo: str) -> list[str]:
    """Constructor arguments of the algorithm plus the keys zoo handles."""
    names: set[str] = set()
    for klass in zoo_algos()[algo].__mro__:  # a subclass passing **kwargs on (ppo_lag) takes its base's
        if "__init__" not in vars(klass):
            continue
        params = inspect.signature(klass.__init__).parameters
        names |= {n for n, p in params.items() if p.kind not in (p.VAR_KEYWORD, p.VAR_POSITIONAL)}
        if not any(p.kind == p.VAR_KEYWORD for p in params.values()):
            break
    skip = {"self", "env", "tensorboard_log", "verbose", "seed", "device", "_init_setup_model"}
    return sorted(names - skip | set(ZOO_KEYS))


def check_hyperparams(algo: str, params: dict[str, Any], where: str) -> None:
    valid = valid_hyperparams(algo)
    unknown = sorted(set(params) - set(valid))
    if unknown:
        raise CLIError(f"{where}: unknown hyperparameter(s) {unknown} for {algo}; valid: {', '.join(valid)}")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="cfsr-train",
        description="Train an SB3 agent on a cfsr-gym env with rl-baselines3-zoo (any other zoo flag passes "
        "through, e.g. -optimize --n-trials 20).",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument("--algo", default="ppo", help="RL algorithm (zoo's name: ppo, sac, tqc, td3, ...)")
    p.add_argument("--env", default="CFSR/RandomReach-v0", help="environment id")
    p.add_argument("-conf", "--conf-file", default=None, help="zoo YAML instead of hyperparams/<algo>.yml")
    p.add_argument("-params", "--hyperparams", nargs="+", metavar="KEY:VALUE", help="hyperparam overrides")
    p.add_argument("--env-kwargs", nargs="+", metavar="KEY:VALUE", help="gym.make kwargs (zoo's flag)")
    p.add_argument("--n-envs", type=int, default=None, help="parallel envs (default: from the YAML)")
    p.add_argument("--max-episode-steps", type=int, default=None, help="shorter episodes than the TimeLimit")
    p.add_argument("--resume", default=None, metavar="PATH", help="run folder or model .zip to continue")
    p.add_argument(
        "--vec-env",
        default="dummy",
        choices=VEC_ENVS,
        help="dummy, subproc (zoo's) or native (training.native_vec.NativeVecEnv: the sub-envs on threads)",
    )
    p.add_argument("--seed", type=int, default=0, help="random seed")
    p.add_argument("--device", default="cpu", help="torch device (cpu, cuda, auto)")
    return p


def _resume_zip(path: str, env_id: str) -> str:
    p = Path(path)
    if p.is_dir():
        p = p / f"{env_name(env_id)}.zip"
    if p.suffix != ".zip" or not p.is_file():
        raise CLIError(f"--resume: no model at {p} (give a zoo run folder or a .zip file)")
    return str(p)


def zoo_argv(argv: list[str]) -> list[str]:
    """Check a ``cfsr-train`` command line and translate it into ``rl_zoo3.train``'s."""
    args, rest = build_parser().parse_known_args(argv)
    check_env_id(args.env)
    algos = zoo_algos()
    if args.algo not in algos:
        raise CLIError(f"unknown algorithm {args.algo!r}; valid: {', '.join(sorted(algos))}")
    if args.seed < 0:
        raise CLIError(f"--seed must be >= 0, got {args.seed}")
    conf = hyperparams_file(args.algo, args.conf_file)
    params = load_hyperparams(args.algo, args.env, str(conf))
    check_hyperparams(args.algo, params, str(conf))
    overrides = list(args.hyperparams or [])
    check_hyperparams(args.algo, parse_key_values(overrides, "-params"), "-params")
    if args.n_envs is not None:
        if args.n_envs < 1:
            raise CLIError(f"--n-envs must be >= 1, got {args.n_envs}")
        overrides.append(f"n_envs:{args.n_envs}")
    # zoo lets --env-kwargs replace the YAML block's env_kwargs wholesale: merge them, the flag winning.
    yaml_env_kwargs = params.get("env_kwargs") or {}
    if not isinstance(yaml_env_kwargs, dict):
        raise CLIError(f"{conf}: env_kwargs of {args.env!r} must be a mapping, got {yaml_env_kwargs!r}")
    env_kwargs = list(args.env_kwargs or [])
    given = parse_key_values(env_kwargs, "--env-kwargs")
    if env_kwargs:
        env_kwargs = [f"{k}:{v!r}" for k, v in yaml_env_kwargs.items() if k not in given] + env_kwargs
    if args.max_episode_steps is not None:
        if args.max_episode_steps < 1:
            raise CLIError(f"--max-episode-steps must be >= 1, got {args.max_episode_steps}")
        if not env_kwargs:
            env_kwargs = [f"{k}:{v!r}" for k, v in yaml_env_kwargs.items()]
        env_kwargs.append(f"max_episode_steps:{args.max_episode_steps}")  # gym.make's own TimeLimit
    out = ["--algo", args.algo, "--env", args.env, "--gym-packages", "cfsr_gym", "-conf", str(conf)]
    out += ["--seed", str(args.seed), "--device", args.device]
    # native: zoo builds "dummy" and ExperimentManager.default_vec_env_cls replaces it (main)
    out += ["--vec-env", "dummy" if args.vec_env == "native" else args.vec_env]
    if env_kwargs:
        out += ["--env-kwargs", *env_kwargs]
    if args.resume is not None:
        out += ["-i", _resume_zip(args.resume, args.env)]
    if overrides:
        out += ["-params", *overrides]
    return out + rest


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    try:
        zargv = zoo_argv(argv)
    except CLIError as exc:
        build_parser().error(str(exc))
    from rl_zoo3.exp_manager import ExperimentManager
    from rl_zoo3.train import train as zoo_train

    native = build_parser().parse_known_args(argv)[0].vec_env == "native"
    print("rl_zoo3.train " + shlex.join(zargv) + ("  (VecEnv: NativeVecEnv)" if native else ""), flush=True)
    old, old_cls = sys.argv, ExperimentManager.default_vec_env_cls
    sys.argv = ["rl_zoo3.train", *zargv]
    zoo_algos()  # puts ppo_lag in zoo's table before zoo checks --algo against it
    if native:
        from training.native_vec import NativeVecEnv

        ExperimentManager.default_vec_env_cls = NativeVecEnv
    try:
        zoo_train()
    finally:
        sys.argv, ExperimentManager.default_vec_env_cls = old, old_cls
    return 0


if __name__ == "__main__":
    sys.exit(main())
