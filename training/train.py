"""``cfsr-train``: train an SB3 agent (SAC, TD3, PPO; SAC+HER) on a cfsr-gym env (SPEC §9).

Flags follow rl-baselines3-zoo (``rl_zoo3/train.py``)::

    cfsr-train --algo sac --env CFSR/RandomReach-v0 -n 100000 --seed 0 --eval-freq 5000 \\
        --env-kwargs tracking:'"DCT"' -params learning_rate:0.0003 -f logs --progress

Hyperparameters come from ``training/hyperparams/<algo>.yml``: the ``default:`` block, then the block of
the env id, then ``-params key:value`` overrides (values parsed with :func:`ast.literal_eval`, a bare word
stays a string). Special keys besides the algorithm's constructor arguments: ``policy``, ``n_timesteps``,
``n_envs``, ``normalize`` (VecNormalize; ``True`` or a dict of its kwargs), ``her`` (goal-conditioned
Dict observation + ``HerReplayBuffer``), ``noise_type``/``noise_std`` (TD3/SAC action noise) and
``policy_kwargs``/``replay_buffer_kwargs`` as literal strings (``"dict(net_arch=[256, 256])"``;
``activation_fn`` by name: ``"relu"``, ``"tanh"``, ``"elu"``, ``"leaky_relu"``, ``"silu"``).

A run writes to ``<log-folder>/<algo>/<env-name>_<k>/`` (``<env-name>`` is the id with ``/`` → ``-``):

================================  ================================================================
``model.zip``                     final model (``replay_buffer.pkl`` with ``--save-replay-buffer``)
``best_model.zip``                best mean eval reward (EvalCallback)
``vecnormalize.pkl``              VecNormalize statistics (when ``normalize``)
``evaluations.csv``               learning curve: timesteps, mean/std reward, success rate, final d
``evaluations.npz``               SB3's EvalCallback arrays
``checkpoints/``                  CheckpointCallback (``--save-freq``)
``tb/``                           TensorBoard logs
``config.yml``                    resolved hyperparameters (as used)
``args.yml``                      parsed command-line arguments
``command.txt``                   the exact command line(s); ``--resume`` appends
================================  ================================================================

``--resume RUN_DIR_OR_ZIP`` continues a run in its folder: it loads the model (and ``replay_buffer.pkl`` /
``vecnormalize.pkl`` when present), trains ``-n`` more steps without resetting the step counter and appends
to the learning curve.
"""

from __future__ import annotations

import argparse
import ast
import csv
import os
import shlex
import signal
import sys
import time
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import yaml

ALGOS = ("sac", "td3", "ppo")
OFF_POLICY = ("sac", "td3")
#: Keys of the YAML handled here rather than passed to the algorithm's constructor.
SPECIAL_KEYS = ("policy", "n_timesteps", "n_envs", "normalize", "her", "noise_type", "noise_std")
ACTIVATIONS = ("relu", "tanh", "elu", "leaky_relu", "silu", "gelu")
EVAL_SEED_OFFSET = 10_000


class CLIError(Exception):
    """A user error reported as ``cfsr-train: error: ...`` with exit status 2 (argparse style)."""


# --------------------------------------------------------------------------------------------------
# Parsing helpers (shared with evaluate.py)
# --------------------------------------------------------------------------------------------------
def parse_value(text: str) -> Any:
    """A literal (number, bool, None, list, dict, string in quotes) or, failing that, the bare string."""
    try:
        return ast.literal_eval(text)
    except (ValueError, SyntaxError):
        return text


def parse_key_values(items: list[str] | None, what: str) -> dict[str, Any]:
    """``["a:1", "b:'x'"]`` → ``{"a": 1, "b": "x"}``; a missing ``:`` is a :class:`CLIError`."""
    out: dict[str, Any] = {}
    for item in items or []:
        key, sep, value = item.partition(":")
        if not sep or not key:
            raise CLIError(f"{what}: expected key:value, got {item!r}")
        out[key] = parse_value(value)
    return out


def parse_literal_kwargs(text: Any, what: str) -> dict[str, Any]:
    """Parse ``"dict(a=1, b=[2])"`` or ``"{'a': 1}"`` (or an actual dict) without ``eval``."""
    if text is None:
        return {}
    if isinstance(text, dict):
        return dict(text)
    if not isinstance(text, str):
        raise CLIError(f"{what}: expected a dict literal, got {text!r}")
    try:
        node = ast.parse(text.strip(), mode="eval").body
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id == "dict":
            if node.args:
                raise ValueError("dict(...) with positional arguments")
            return {kw.arg: _literal_node(kw.value) for kw in node.keywords}
        value = _literal_node(node)
    except (ValueError, SyntaxError) as exc:
        raise CLIError(f"{what}: cannot parse {text!r} as a literal dict ({exc})") from None
    if not isinstance(value, dict):
        raise CLIError(f"{what}: expected a dict literal, got {text!r}")
    return value


def _literal_node(node: ast.AST) -> Any:
    if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id == "dict":
        if node.args:
            raise ValueError("dict(...) with positional arguments")
        return {kw.arg: _literal_node(kw.value) for kw in node.keywords}
    if isinstance(node, ast.List):
        return [_literal_node(e) for e in node.elts]
    if isinstance(node, ast.Tuple):
        return tuple(_literal_node(e) for e in node.elts)
    if isinstance(node, ast.Dict):
        return {_literal_node(k): _literal_node(v) for k, v in zip(node.keys, node.values)}
    return ast.literal_eval(node)


def env_name(env_id: str) -> str:
    """File-system name of an env id (``CFSR/RandomReach-v0`` → ``CFSR-RandomReach-v0``)."""
    return env_id.replace("/", "-")


def valid_env_ids() -> list[str]:
    import gymnasium as gym

    import cfsr_gym  # noqa: F401  (registers the ids)

    return sorted(k for k in gym.registry if k.startswith("CFSR/"))


def check_env_id(env_id: str) -> None:
    ids = valid_env_ids()
    if env_id not in ids:
        raise CLIError(f"unknown env id {env_id!r}; valid: {', '.join(ids)}")


# --------------------------------------------------------------------------------------------------
# Hyperparameters
# --------------------------------------------------------------------------------------------------
def load_hyperparams(algo: str, env_id: str, conf_file: str | None = None) -> dict[str, Any]:
    """Merge ``default:`` and the env block of the algorithm's YAML (or ``conf_file``)."""
    if conf_file is not None:
        text = Path(conf_file).read_text()
    else:
        text = resources.files("training").joinpath("hyperparams", f"{algo}.yml").read_text()
    table = yaml.safe_load(text) or {}
    params = dict(table.get("default", {}) or {})
    params.update(table.get(env_id, {}) or {})
    return params


def algo_class(algo: str):
    from stable_baselines3 import PPO, SAC, TD3

    return {"sac": SAC, "td3": TD3, "ppo": PPO}[algo]


def valid_hyperparams(algo: str) -> list[str]:
    import inspect

    sig = inspect.signature(algo_class(algo).__init__)
    skip = {"self", "env", "policy", "tensorboard_log", "verbose", "seed", "device", "_init_setup_model"}
    return sorted(set(sig.parameters) - skip | set(SPECIAL_KEYS))


def check_hyperparams(algo: str, params: dict[str, Any]) -> None:
    valid = valid_hyperparams(algo)
    unknown = sorted(set(params) - set(valid))
    if unknown:
        raise CLIError(f"unknown hyperparameter(s) {unknown} for {algo}; valid: {', '.join(valid)}")
    if params.get("her") and algo not in OFF_POLICY:
        raise CLIError(f"her: true needs an off-policy algorithm ({', '.join(OFF_POLICY)}), not {algo}")
    if params.get("noise_type") not in (None, "normal", "ornstein-uhlenbeck"):
        raise CLIError(f"noise_type must be 'normal' or 'ornstein-uhlenbeck', got {params['noise_type']!r}")


def _activation(name: Any):
    import torch.nn as nn

    table = {
        "relu": nn.ReLU,
        "tanh": nn.Tanh,
        "elu": nn.ELU,
        "leaky_relu": nn.LeakyReLU,
        "silu": nn.SiLU,
        "gelu": nn.GELU,
    }
    key = str(name).lower().removeprefix("nn.")
    if key not in table:
        raise CLIError(f"policy_kwargs.activation_fn: unknown {name!r}; valid: {', '.join(ACTIVATIONS)}")
    return table[key]


def _schedule(value: Any, what: str):
    """Zoo-style ``"lin_1e-3"`` → linear schedule; numbers pass through."""
    if isinstance(value, str) and value.startswith("lin_"):
        try:
            start = float(value[4:])
        except ValueError:
            raise CLIError(f"{what}: cannot parse {value!r} (expected lin_<float>)") from None
        return lambda progress_remaining: progress_remaining * start
    if isinstance(value, str):
        try:
            return float(value)
        except ValueError:
            raise CLIError(f"{what}: expected a number or lin_<float>, got {value!r}") from None
    return value


def build_algo_kwargs(algo: str, params: dict[str, Any], n_actions: int) -> dict[str, Any]:
    """Turn the resolved (YAML-level) hyperparameters into constructor kwargs."""
    from stable_baselines3.common.noise import NormalActionNoise, OrnsteinUhlenbeckActionNoise

    kwargs = {k: v for k, v in params.items() if k not in SPECIAL_KEYS}
    if "policy_kwargs" in kwargs:
        pk = parse_literal_kwargs(kwargs["policy_kwargs"], "policy_kwargs")
        if "activation_fn" in pk:
            pk["activation_fn"] = _activation(pk["activation_fn"])
        kwargs["policy_kwargs"] = pk
    for key in ("learning_rate", "clip_range"):
        if key in kwargs:
            kwargs[key] = _schedule(kwargs[key], key)
    if "train_freq" in kwargs and isinstance(kwargs["train_freq"], list):
        kwargs["train_freq"] = tuple(kwargs["train_freq"])
    if params.get("her"):
        from stable_baselines3 import HerReplayBuffer

        kwargs["replay_buffer_class"] = HerReplayBuffer
    if "replay_buffer_kwargs" in kwargs:
        kwargs["replay_buffer_kwargs"] = parse_literal_kwargs(
            kwargs["replay_buffer_kwargs"], "replay_buffer_kwargs"
        )
    noise_type = params.get("noise_type")
    if noise_type is not None:
        std = float(params.get("noise_std", 0.1)) * np.ones(n_actions)
        cls = NormalActionNoise if noise_type == "normal" else OrnsteinUhlenbeckActionNoise
        kwargs["action_noise"] = cls(mean=np.zeros(n_actions), sigma=std)
    return kwargs


# --------------------------------------------------------------------------------------------------
# Envs
# --------------------------------------------------------------------------------------------------
def make_vec_env(
    env_id: str,
    n_envs: int,
    seed: int,
    env_kwargs: dict[str, Any],
    max_episode_steps: int | None = None,
    vec_env: str = "dummy",
    monitor_dir: str | None = None,
):
    """Seeded vectorised env with ``Monitor(info_keywords=("is_success",))`` around every copy."""
    import gymnasium as gym
    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    import cfsr_gym  # noqa: F401

    def make(rank: int):
        def _init():
            kw = dict(env_kwargs)
            if max_episode_steps is not None:
                kw["max_episode_steps"] = max_episode_steps
            env = gym.make(env_id, **kw)
            path = None if monitor_dir is None else os.path.join(monitor_dir, str(rank))
            env = Monitor(env, filename=path, info_keywords=("is_success",))
            env.action_space.seed(seed + rank)
            return env

        return _init

    cls = SubprocVecEnv if vec_env == "subproc" and n_envs > 1 else DummyVecEnv
    venv = cls([make(i) for i in range(n_envs)])
    venv.seed(seed)
    return venv


def _make_eval_callback_class():
    from stable_baselines3.common.callbacks import EvalCallback

    class CurveEvalCallback(EvalCallback):
        """EvalCallback that also records the final distance and writes ``evaluations.csv`` each eval."""

        def __init__(self, *args, csv_path: str, **kwargs):
            super().__init__(*args, **kwargs)
            self.csv_path = csv_path
            self._final_d: list[float] = []

        def _log_success_callback(self, locals_, globals_):
            super()._log_success_callback(locals_, globals_)
            if locals_["done"]:
                self._final_d.append(float(locals_["info"].get("d", np.nan)))

        def _on_step(self) -> bool:
            will_eval = self.eval_freq > 0 and self.n_calls % self.eval_freq == 0
            if will_eval:
                self._final_d = []
            cont = super()._on_step()
            if will_eval:
                rewards = self.evaluations_results[-1]
                succ = self.evaluations_successes[-1] if self.evaluations_successes else []
                row = {
                    "timesteps": self.num_timesteps,
                    "wall_s": round(time.time() - self.t0, 2),
                    "mean_reward": float(np.mean(rewards)),
                    "std_reward": float(np.std(rewards)),
                    "success_rate": float(np.mean(succ)) if len(succ) else float("nan"),
                    "mean_final_d": float(np.mean(self._final_d)) if self._final_d else float("nan"),
                    "n_episodes": len(rewards),
                }
                new = not os.path.exists(self.csv_path)
                with open(self.csv_path, "a", newline="") as fh:
                    writer = csv.DictWriter(fh, fieldnames=list(row))
                    if new:
                        writer.writeheader()
                    writer.writerow(row)
                if self.verbose:
                    print(
                        f"[eval] t={row['timesteps']} reward={row['mean_reward']:.1f} "
                        f"success={row['success_rate']:.2f} final_d={row['mean_final_d']:.4f} m",
                        flush=True,
                    )
            return cont

        def _init_callback(self) -> None:
            super()._init_callback()
            self.t0 = time.time()

    return CurveEvalCallback


# --------------------------------------------------------------------------------------------------
# CLI
# --------------------------------------------------------------------------------------------------
def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="cfsr-train",
        description="Train an SB3 agent on a cfsr-gym env (rl-baselines3-zoo conventions).",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument("--algo", default="sac", choices=ALGOS, help="RL algorithm")
    p.add_argument("--env", default="CFSR/RandomReach-v0", help="environment id")
    p.add_argument("-n", "--n-timesteps", type=int, default=-1, help="timesteps (-1: from the YAML)")
    p.add_argument("--seed", type=int, default=0, help="random seed (training env; eval env = seed+10000)")
    p.add_argument("--n-envs", type=int, default=-1, help="parallel envs (-1: from the YAML, else 1)")
    p.add_argument("--vec-env", default="dummy", choices=("dummy", "subproc"), help="VecEnv class")
    p.add_argument("--eval-freq", type=int, default=10_000, help="evaluate every N env steps (-1: never)")
    p.add_argument("--eval-episodes", type=int, default=10, help="episodes per evaluation")
    p.add_argument("--save-freq", type=int, default=-1, help="checkpoint every N env steps (-1: never)")
    p.add_argument("--env-kwargs", nargs="*", metavar="KEY:VALUE", help="gym.make kwargs")
    p.add_argument("-params", "--hyperparams", nargs="*", metavar="KEY:VALUE", help="hyperparam overrides")
    p.add_argument("-conf", "--conf-file", default=None, help="YAML file instead of hyperparams/<algo>.yml")
    p.add_argument("--max-episode-steps", type=int, default=None, help="override the TimeLimit")
    p.add_argument("-f", "--log-folder", default="logs", help="log folder")
    p.add_argument("--resume", default=None, metavar="PATH", help="run folder or model .zip to continue")
    p.add_argument("--save-replay-buffer", action="store_true", help="save replay_buffer.pkl (off-policy)")
    p.add_argument("--progress", action="store_true", help="show a progress bar (tqdm + rich)")
    p.add_argument("--device", default="cpu", help="torch device (cpu, cuda, auto)")
    p.add_argument("--num-threads", type=int, default=-1, help="torch threads (-1: torch's default)")
    p.add_argument("--verbose", type=int, default=1, help="SB3 verbosity")
    return p


def _validate(args: argparse.Namespace) -> None:
    check_env_id(args.env)
    if args.seed < 0:
        raise CLIError(f"--seed must be >= 0, got {args.seed}")
    if args.eval_episodes < 1:
        raise CLIError(f"--eval-episodes must be >= 1, got {args.eval_episodes}")
    if args.max_episode_steps is not None and args.max_episode_steps < 1:
        raise CLIError(f"--max-episode-steps must be >= 1, got {args.max_episode_steps}")


def _next_run_dir(root: Path, name: str) -> Path:
    root.mkdir(parents=True, exist_ok=True)
    ids = [
        int(p.name.rsplit("_", 1)[1]) for p in root.glob(f"{name}_*") if p.name.rsplit("_", 1)[1].isdigit()
    ]
    run = root / f"{name}_{max(ids, default=0) + 1}"
    run.mkdir()
    return run


def _resolve_resume(path: str) -> tuple[Path, Path]:
    p = Path(path)
    if p.is_dir():
        model = p / "model.zip"
    else:
        model = p if p.suffix == ".zip" else p.with_suffix(".zip")
    if not model.is_file():
        raise CLIError(f"--resume: no model at {model} (give a run folder with model.zip or a .zip file)")
    return model.parent, model


def train(args: argparse.Namespace, argv: list[str]) -> Path:
    """Run the training described by ``args``; returns the run folder."""
    import torch
    from stable_baselines3.common.callbacks import CheckpointCallback
    from stable_baselines3.common.utils import set_random_seed
    from stable_baselines3.common.vec_env import VecNormalize

    if args.num_threads > 0:
        torch.set_num_threads(args.num_threads)
    env_kwargs = parse_key_values(args.env_kwargs, "--env-kwargs")
    overrides = parse_key_values(args.hyperparams, "-params")

    if args.resume is not None:
        run_dir, model_path = _resolve_resume(args.resume)
        saved = (
            yaml.safe_load((run_dir / "config.yml").read_text()) if (run_dir / "config.yml").exists() else {}
        )
        params = dict(saved.get("hyperparams", {}))
        params.update(overrides)
        env_kwargs = {**saved.get("env_kwargs", {}), **env_kwargs}
        args.env = saved.get("env", args.env)
        args.algo = saved.get("algo", args.algo)
        check_env_id(args.env)
    else:
        params = load_hyperparams(args.algo, args.env, args.conf_file)
        params.update(overrides)
    check_hyperparams(args.algo, params)
    if params.get("her"):
        env_kwargs["goal_conditioned"] = True
        if params.get("policy", "MlpPolicy") == "MlpPolicy":
            params["policy"] = "MultiInputPolicy"  # the goal-conditioned observation is a Dict
    n_envs = args.n_envs if args.n_envs > 0 else int(params.get("n_envs", 1))
    params["n_envs"] = n_envs
    n_timesteps = args.n_timesteps if args.n_timesteps > 0 else int(float(params.get("n_timesteps", 1e5)))
    params["n_timesteps"] = n_timesteps

    set_random_seed(args.seed)
    if args.resume is None:
        run_dir = _next_run_dir(Path(args.log_folder) / args.algo, env_name(args.env))
    command = shlex.join(["cfsr-train", *argv])
    with open(run_dir / "command.txt", "a") as fh:
        fh.write(command + "\n")
    if args.resume is None:
        config = {"algo": args.algo, "env": args.env, "env_kwargs": env_kwargs, "hyperparams": params}
        (run_dir / "config.yml").write_text(yaml.safe_dump(config, sort_keys=False))
    (run_dir / ("args.yml" if args.resume is None else "args_resume.yml")).write_text(
        yaml.safe_dump({k: v for k, v in vars(args).items()}, sort_keys=False)
    )
    print(f"run folder: {run_dir}", flush=True)

    venv = make_vec_env(args.env, n_envs, args.seed, env_kwargs, args.max_episode_steps, args.vec_env)
    eval_env = make_vec_env(
        args.env, 1, args.seed + EVAL_SEED_OFFSET, env_kwargs, args.max_episode_steps, "dummy"
    )
    normalize = params.get("normalize", False)
    vecnorm_path = run_dir / "vecnormalize.pkl"
    if normalize:
        if args.resume is not None and vecnorm_path.exists():
            venv = VecNormalize.load(str(vecnorm_path), venv)
            eval_env = VecNormalize.load(str(vecnorm_path), eval_env)
        else:
            nk = parse_literal_kwargs(normalize, "normalize") if not isinstance(normalize, bool) else {}
            venv = VecNormalize(venv, gamma=params.get("gamma", 0.99), **nk)
            eval_env = VecNormalize(eval_env, gamma=params.get("gamma", 0.99), **nk)
        eval_env.training = False
        eval_env.norm_reward = False

    cls = algo_class(args.algo)
    tb = str(run_dir / "tb")
    if args.resume is not None:
        model = cls.load(model_path, env=venv, device=args.device, tensorboard_log=tb)
        rb = run_dir / "replay_buffer.pkl"
        if args.algo in OFF_POLICY and rb.exists():
            model.load_replay_buffer(rb)
            print(f"loaded replay buffer ({model.replay_buffer.size()} transitions)", flush=True)
    else:
        kwargs = build_algo_kwargs(args.algo, params, int(np.prod(venv.action_space.shape)))
        model = cls(
            params.get("policy", "MlpPolicy"),
            venv,
            seed=args.seed,
            device=args.device,
            tensorboard_log=tb,
            verbose=args.verbose,
            **kwargs,
        )

    callbacks = []
    if args.save_freq > 0:
        callbacks.append(
            CheckpointCallback(
                save_freq=max(args.save_freq // n_envs, 1),
                save_path=str(run_dir / "checkpoints"),
                name_prefix="rl_model",
                save_vecnormalize=bool(normalize),
            )
        )
    if args.eval_freq > 0:
        eval_cls = _make_eval_callback_class()
        callbacks.append(
            eval_cls(
                eval_env,
                n_eval_episodes=args.eval_episodes,
                eval_freq=max(args.eval_freq // n_envs, 1),
                best_model_save_path=str(run_dir),
                log_path=str(run_dir),
                deterministic=True,
                verbose=args.verbose,
                csv_path=str(run_dir / "evaluations.csv"),
            )
        )

    def _interrupt(signum, frame):  # SIGTERM (and SIGINT of a background job) → save and exit
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, _interrupt)
    signal.signal(signal.SIGINT, _interrupt)
    t0 = time.time()
    try:
        model.learn(
            total_timesteps=n_timesteps,
            callback=callbacks,
            progress_bar=args.progress,
            reset_num_timesteps=args.resume is None,
            tb_log_name=args.algo.upper(),
        )
    except KeyboardInterrupt:
        print(f"interrupted at {model.num_timesteps} steps: saving the model", flush=True)
    wall = time.time() - t0
    model.save(run_dir / "model.zip")
    if args.save_replay_buffer and args.algo in OFF_POLICY:
        model.save_replay_buffer(run_dir / "replay_buffer.pkl")
    if normalize:
        model.get_vec_normalize_env().save(str(vecnorm_path))
    with open(run_dir / "timing.txt", "a") as fh:
        fh.write(
            f"num_timesteps={model.num_timesteps} wall_s={wall:.1f} steps_per_s={n_timesteps / wall:.1f}\n"
        )
    print(f"saved {run_dir / 'model.zip'} (num_timesteps={model.num_timesteps}, {wall:.0f} s)", flush=True)
    venv.close()
    eval_env.close()
    return run_dir


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        _validate(args)
        if args.resume is None:
            params = load_hyperparams(args.algo, args.env, args.conf_file)
            params.update(parse_key_values(args.hyperparams, "-params"))
            check_hyperparams(args.algo, params)
            build_algo_kwargs(args.algo, params, 12)  # parse errors before building envs
        train(args, argv)
    except CLIError as exc:
        parser.error(str(exc))
    except FileNotFoundError as exc:
        parser.error(str(exc))
    return 0


if __name__ == "__main__":
    sys.exit(main())
