"""Callbacks that rl-baselines3-zoo loads from a hyperparameter file (``callback:`` key).

:class:`ReachCurveCallback` is the learning curve of the RL results: every ``eval_freq`` training steps it
runs the current policy (deterministic, the training run's current VecNormalize statistics) through the
evaluation's own episode loop (:func:`training.evaluate.log_episode`) on ``n_episodes`` fixed validation
tasks of the training env id, and appends success at 5 mm / 1 cm / 5 cm, collisions, final d and fuel,
against env steps *and* wall-clock seconds since training started, to ``reach_curve.csv`` in the run folder.
It also keeps the policy that is best on that curve as ``best_reach_model.zip`` (+ its
``best_reach_vecnormalize.pkl``): the bundled baselines are chosen by reaching, not by reward. The first
point measures the policy the run starts from (for a residual learner: its prior, nearly) and is not a
candidate: a bundle is a trained policy. Every trained point is kept in ``reach_points/`` (``model_<t>.zip``
+ ``vecnormalize_<t>.pkl``), so that a point chosen across seeds can be bundled (``training.bundle --at``).

In a zoo YAML::

    callback:
      - training.callbacks.ReachCurveCallback:
          eval_freq: 50000
          n_episodes: 10
"""

from __future__ import annotations

import csv
import os
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback, CheckpointCallback, EvalCallback

from training.cli import env_name

#: Validation reset seeds of the curve: disjoint from zoo's training seeds (0..n_envs-1 + the run seed)
#: in practice and from the evaluation's default and reported seeds (0, 1000-1019).
CURVE_SEED_BASE = 20_000
CURVE_FIELDS = (
    "timesteps",
    "wall_s",
    "n",
    "safe_success",
    "keepout_breach",
    "cost_mean",
    "success_5mm",
    "success_1cm",
    "success_5cm",
    "env_success",
    "collision",
    "diverged",
    "final_d_mean_m",
    "final_d_median_m",
    "fuel_kg_mean",
)


class _NormalizedPolicy:
    """The model behind ``predict`` with the training VecNormalize's observation statistics applied."""

    def __init__(self, model: Any) -> None:
        self.model = model
        self.vec_norm = model.get_vec_normalize_env()

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        obs = observation
        if self.vec_norm is not None:
            obs = self.vec_norm.normalize_obs(np.asarray(observation)[None])[0]
        return self.model.predict(obs, state=state, episode_start=episode_start, deterministic=deterministic)


#: Subfolder of the run folder holding every trained curve point's model and statistics.
POINTS_DIR = "reach_points"


def curve_row(
    model: Any,
    env: Any,
    seeds: list[int],
    timesteps: int,
    wall_s: float,
    residual: Any = None,
) -> dict[str, Any]:
    """Evaluate ``model`` on ``env`` reset with each seed; one row of :data:`CURVE_FIELDS`. ``residual``: the
    :class:`~training.residual.ResidualConfig` of a model trained as a residual on a prior, else None."""
    from training.episode_log import episode_metrics, log_episode
    from training.residual import ResidualAgent

    agent: Any = _NormalizedPolicy(model)
    if residual is not None:
        agent = ResidualAgent(agent, env, *residual)
    rows = [episode_metrics(log_episode(env, agent, seed)) for seed in seeds]
    d = np.array([r["final_d_m"] for r in rows])

    def mean(key: str) -> float:
        return float(np.mean([r[key] for r in rows]))

    return {
        "timesteps": int(timesteps),
        "wall_s": round(float(wall_s), 1),
        "n": len(rows),
        "safe_success": mean("safe_success"),
        "keepout_breach": mean("keepout_breach"),
        "cost_mean": mean("cost"),
        "success_5mm": mean("success_5mm"),
        "success_1cm": mean("success_1cm"),
        "success_5cm": mean("success_5cm"),
        "env_success": mean("env_success"),
        "collision": mean("collision"),
        "diverged": mean("diverged"),
        "final_d_mean_m": float(d.mean()),
        "final_d_median_m": float(np.median(d)),
        "fuel_kg_mean": mean("fuel_kg"),
    }


def curve_score(row: dict[str, Any]) -> tuple[float, float, float, float]:
    """Order of merit on the curve: safe success, then success at 5 cm net of collisions, then at 5 mm,
    then small final d (safety is part of success; early in training, when nothing is safe, it orders as
    before)."""
    return (
        row.get("safe_success", 0.0),
        row["success_5cm"] - row["collision"],
        row["success_5mm"],
        -row["final_d_mean_m"],
    )


def zoo_run_folder(env_name: str, argv: list[str] | None = None) -> Path | None:
    """The folder rl-baselines3-zoo is writing this run to, found the way zoo names it:
    ``<-f log folder, default logs>/<algo>/<env_name>_<id>``, the newest one whose ``<env_name>/config.yml``
    zoo has written (it does so before training starts). None when the command line is not zoo's
    (``--algo`` missing) or no such folder exists."""
    argv = list(sys.argv if argv is None else argv)
    log, algo = "logs", None
    for flag, value in zip(argv[:-1], argv[1:], strict=True):
        if flag in ("-f", "--log-folder"):
            log = value
        elif flag == "--algo":
            algo = value
    if algo is None:
        return None
    runs = [p for p in (Path(log) / algo).glob(f"{env_name}_*") if (p / env_name / "config.yml").is_file()]
    if not runs:
        return None
    return max(runs, key=lambda p: (p / env_name / "config.yml").stat().st_mtime)


def _fallback_folder(env_name: str) -> Path:
    """The first ``reach_curves/<env_name>_<k>`` (k = 1, 2, ...) in the working directory not yet there."""
    k = 1
    while (Path.cwd() / "reach_curves" / f"{env_name}_{k}").exists():
        k += 1
    return Path.cwd() / "reach_curves" / f"{env_name}_{k}"


class ReachCurveCallback(BaseCallback):
    """Success-rate learning curve on fixed validation tasks (module docstring).

    Args:
        eval_freq: evaluate every this many env steps (summed over the parallel envs).
        n_episodes: validation tasks per evaluation (reset seeds ``CURVE_SEED_BASE + k``).
        log_path: folder of ``reach_curve.csv``; default: the run folder zoo gives its EvalCallback
            or CheckpointCallback (one of them must be on).
        env_id, env_kwargs: the env evaluated; default: the training env's id and kwargs.
    """

    def __init__(
        self,
        eval_freq: int = 50_000,
        n_episodes: int = 10,
        log_path: str | None = None,
        env_id: str | None = None,
        env_kwargs: dict | None = None,
        verbose: int = 1,
    ) -> None:
        super().__init__(verbose)
        if int(eval_freq) <= 0 or int(n_episodes) <= 0:
            raise ValueError(f"eval_freq and n_episodes must be > 0, got {eval_freq}, {n_episodes}")
        self.eval_freq, self.n_episodes = int(eval_freq), int(n_episodes)
        self.log_path = log_path
        self.env_id, self.env_kwargs = env_id, env_kwargs
        self._env = None
        self._residual: Any = None  # training.residual.ResidualConfig of a residual learner
        self._env_name = "env"
        self._starting = True  # the next point measures the policy the run starts from
        self._next = 0
        self._t0 = 0.0
        self.best: tuple | None = None

    def _on_training_start(self) -> None:
        import gymnasium as gym

        import cfsr_gym  # noqa: F401  (registers the ids)

        self._t0 = time.perf_counter()
        spec = self.training_env.get_attr("spec", [0])[0]
        env_id = self.env_id or spec.id
        kwargs = dict(spec.kwargs or {}) if self.env_kwargs is None and self.env_id is None else {}
        kwargs.update(self.env_kwargs or {})
        for key in ("randomize", "paper_obstacle", "random_obstacles"):  # set by the id itself
            kwargs.pop(key, None)
        self._env = gym.make(env_id, **kwargs)
        from training.residual import GreedyResidual, ResidualConfig

        self._residual = None  # a residual learner is evaluated with its prior, as it trains
        if self.training_env.env_is_wrapped(GreedyResidual)[0]:
            scale, prior, fade = (
                self.training_env.get_attr(k, [0])[0] for k in ("scale", "prior_name", "fade_radius")
            )
            self._residual = ResidualConfig(float(scale), str(prior), fade)
        self._env_name = env_name(env_id)  # zoo's run-folder name of the id
        self._next = self.num_timesteps  # evaluate the starting policy too (a resumed run continues)
        self._starting = True

    def _resolve_path(self) -> Path:
        """The run folder: ``log_path``, else zoo's (from its EvalCallback or CheckpointCallback, else from
        its command line, :func:`zoo_run_folder`), else a new ``reach_curves/<env>_<k>`` in the working
        directory, with a warning."""
        if self.log_path is None:
            # zoo gives its run folder to its EvalCallback and CheckpointCallback, our siblings
            callbacks = getattr(self.locals.get("callback"), "callbacks", [])
            folders = [
                os.path.dirname(c.log_path) for c in callbacks if isinstance(c, EvalCallback) and c.log_path
            ]
            folders += [c.save_path for c in callbacks if isinstance(c, CheckpointCallback)]
            run = zoo_run_folder(self._env_name)
            if folders:
                self.log_path = folders[0]
            elif run is not None:
                # --eval-freq -1 and --save-freq -1 leave no sibling that knows the folder: zoo's own naming
                self.log_path = str(run)
            else:
                # not run by zoo's CLI: write beside the working directory instead of failing after training
                # has started
                self.log_path = str(_fallback_folder(self._env_name))
                print(
                    "ReachCurveCallback: no run folder from zoo (no evaluation or checkpoint callback and no "
                    "zoo command line); writing "
                    f"the learning curve to {self.log_path} (give the callback log_path to choose)",
                    file=sys.stderr,
                )
        path = Path(self.log_path)
        path.mkdir(parents=True, exist_ok=True)
        return path

    def _on_step(self) -> bool:
        if self.num_timesteps < self._next:
            return True
        self._next = self.num_timesteps + self.eval_freq
        path = self._resolve_path()
        seeds = [CURVE_SEED_BASE + k for k in range(self.n_episodes)]
        row = curve_row(
            self.model, self._env, seeds, self.num_timesteps, time.perf_counter() - self._t0, self._residual
        )
        csv_path = path / "reach_curve.csv"
        new = not csv_path.exists()
        with open(csv_path, "a", newline="") as fh:
            writer = csv.DictWriter(fh, fieldnames=CURVE_FIELDS)
            if new:
                writer.writeheader()
            writer.writerow(row)
        score = curve_score(row)
        vec_norm = self.model.get_vec_normalize_env()
        trained, self._starting = not self._starting, False  # the first point: the policy the run starts from
        if trained:  # every trained point is kept, so that any of them can be bundled (training.bundle --at)
            points = path / POINTS_DIR
            points.mkdir(exist_ok=True)
            self.model.save(points / f"model_{self.num_timesteps}.zip")
            if vec_norm is not None:
                vec_norm.save(str(points / f"vecnormalize_{self.num_timesteps}.pkl"))
        if trained and (self.best is None or score > self.best):
            self.best = score
            self.model.save(path / "best_reach_model.zip")
            if vec_norm is not None:
                vec_norm.save(str(path / "best_reach_vecnormalize.pkl"))
        if self.verbose:
            print(
                f"reach curve @ {row['timesteps']} steps, {row['wall_s']} s: success 5mm/1cm/5cm "
                f"{row['success_5mm']:.2f}/{row['success_1cm']:.2f}/{row['success_5cm']:.2f}, "
                f"collisions {row['collision']:.2f}, final d {row['final_d_mean_m'] * 1e3:.1f} mm"
            )
        return True

    def _on_training_end(self) -> None:
        if self._env is not None:
            self._env.close()
