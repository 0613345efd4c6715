"""``cfsr-distill``: the NSGA-II planner distilled into a fast SB3 policy (behaviour cloning + DAgger).

Usage::

    cfsr-distill --env CFSR/RandomReachObstacle-v0 -n 60000 --iterations 3 --workers 2 -o distill/obstacle
    cfsr-distill --env CFSR/ReachBlocked-v0 -n 60000 --iterations 3 --backend ray -o distill/blocked

The loop (Ross, Gordon & Bagnell, *A reduction of imitation learning ... to no-regret online learning*,
AISTATS 2011), written here because the ``imitation`` package pins SB3 ~2.2 / gymnasium ~0.29:

* **Round 0 (behaviour cloning).** The planner flies episodes on training tasks; every state it visits is
  stored with the action it sent.
* **Round r ≥ 1 (DAgger).** The policy of round r − 1 flies; at each step it is overridden by the planner with
  probability ``β_r = beta ** r`` (the mixing schedule, per step; ``beta = 0`` is pure DAgger after round 0).
  Every visited state is stored with the planner's label.
* **Labelling rule.** The planner runs *alongside* the pilot on the same trajectory: it plans at every
  visited state (its warm start is its own Pareto set of the previous visited state), its action is the
  label, and the command the env actually received becomes the planner's "previous command"
  (:meth:`planners.nsga2.NSGA2Planner.follow`), so that its smoothing, its per-step rate box and its
  safety-segment entry speed follow the trajectory flown. On the planner's own trajectory the labels are
  exactly the actions it sent (tests/test_distill.py).
* **Cloning.** After each round the student, SB3's PPO ``MlpPolicy`` (the architecture of
  ``training/hyperparams/ppo.yml``), is fitted to the whole aggregated dataset by mean-squared error of its
  deterministic action (the Gaussian mean) against the label, warm-started from the previous round. Its
  observations are normalised by the dataset's mean and variance, saved as a ``vecnormalize.pkl`` that
  SB3's ``VecNormalize`` loads, so the result is a plain SB3 model: ``cfsr-evaluate --agents
  out/best/model.zip`` and a bundle ``training/baselines/distilled-<Task>/`` run it like any other.
  ``--student linear`` gives the policy no hidden layer and fits its action layer in closed form by ridge
  regression (:func:`fit_linear`): on ~100 training tasks the MLP memorises the tasks (its held-out-task
  error was worse than copying the previous action) where the linear map generalises.
* **Handover** (``--handover R``): the student flies until the end effector is R from the grasp point and
  hands the final approach to ``--prior`` (:class:`training.residual.PriorHandover`: fully inside R/2, a
  linear blend between); the pilot flies that composite, so DAgger visits the states the deployed policy
  does, and the student is fitted only on the samples where it acts (d > R/2; the prior's share needs no
  labels). The student's ``config.yml`` records the handover, so it loads with its prior. ``--shield
  navigation`` (with ``--handover``) adds :mod:`training.residual`'s obstacle shield to that composite: the
  pilot flies it and the ``config.yml`` records it (the shipped bundles got theirs at bundling instead,
  ``python -m training.bundle --shield``).
* **Generalisation check.** Each round also fits a fresh student on all training tasks but every fifth and
  reports its MSE on those (``heldout_mse``) beside the MSE of copying the previous action there
  (``copy_mse``): a student that does not beat copying on held-out tasks has not learnt the task.
* **Choice.** Every round's policy is evaluated on the validation seeds (20 000 + k, never in the dataset);
  ``best/`` is the round with the highest safe success, then fewest collisions, then least fuel.

Training tasks are seeds :data:`DISTILL_SEED_BASE` + k (k = 0, 1, ...), a part of the development range set
aside for training data: disjoint from the validation (20 000-20 039), test (1000-1019) and acceptance
seeds. Each episode takes the next unused seed; ``dataset.npz`` keeps the seed of every sample.

Outputs in ``-o``: ``dataset.npz`` (obs, label, seed, round, step, from_expert; checkpointed after every
batch of episodes, so a stopped run resumes with the same command), ``round_<r>/`` (model.zip,
vecnormalize.pkl, args.yml), ``curve.csv`` (per round: labels, episodes, validation safe success, success,
collisions, breaches, cost, fuel, compute, the fit's loss, the held-out and copying MSEs, wall time; plus
the planner's own row on the same seeds),
``curve.png``, ``best/`` and ``distill.yml`` (the command, seeds and settings as run).
"""

from __future__ import annotations

import argparse
import csv
import math
import pickle
import shutil
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from training.cli import CLIError, check_env_id, parse_key_values
from training.residual import DEFAULT_PRIOR, PRIORS, add_shield_arguments

#: First training seed (a development sub-range, see the module docstring).
DISTILL_SEED_BASE = 100_000
#: Validation seeds of the curve (the evaluation's validation range).
VALIDATION_SEED_BASE = 20_000
#: Smallest observation standard deviation used to normalise (a dimension constant over the dataset, e.g.
#: an empty obstacle slot, must not turn a 1e-6 change into a ±10 input).
MIN_OBS_STD = 1e-3
CURVE_FIELDS = (
    "round",
    "agent",
    "beta",
    "labels",
    "episodes",
    "n_val",
    "safe_success",
    "success",
    "collision",
    "keepout_breach",
    "cost_mean",
    "fuel_kg_mean",
    "final_d_median_m",
    "compute_ms_mean",
    "bc_loss",
    "heldout_mse",
    "copy_mse",
    "wall_s",
)
#: Students: SB3's MlpPolicy fitted by Adam, or its action layer alone (no hidden layer) in closed form.
STUDENTS = ("mlp", "linear")
#: Every k-th training task is held out of the held-out fit (the curve's generalisation check).
HOLDOUT_EVERY = 5


# --------------------------------------------------------------------------------------------------
# The pilot: learner and expert on one trajectory
# --------------------------------------------------------------------------------------------------
class DAggerPilot:
    """SB3-style ``predict`` that flies the learner (or, with probability ``beta`` per step, the planner) and
    records every visited observation with the planner's label (the labelling rule, module docstring).

    Args:
        expert: a :class:`planners.nsga2.NSGA2Planner` on the same env.
        learner: anything with SB3's ``predict`` (None: the expert flies, round 0).
        beta: probability per step that the expert's action is sent.
        rng: the draw of the mixing (seeded per episode by the caller).
        prior: the residual's prior (:data:`training.residual.PRIORS`) whose action at every visited
            state is recorded beside the label, so that a residual student can be fitted to the difference
            (None: no prior column; zeros are stored).
    """

    def __init__(
        self, expert: Any, learner: Any = None, beta: float = 1.0, rng=None, prior: Any = None
    ) -> None:
        if not 0.0 <= beta <= 1.0:
            raise ValueError(f"beta must lie in [0, 1], got {beta}")
        self.expert, self.learner, self.beta = expert, learner, float(beta)
        self.rng = rng if rng is not None else np.random.default_rng(0)
        self.prior = prior
        self.obs: list[np.ndarray] = []
        self.labels: list[np.ndarray] = []
        self.priors: list[np.ndarray] = []
        self.from_expert: list[bool] = []

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = True):
        label, _ = self.expert.predict(observation, None, episode_start)
        label = np.asarray(label, dtype=np.float32).reshape(-1)
        self.obs.append(np.asarray(observation, dtype=np.float32).reshape(-1).copy())
        self.labels.append(label.copy())
        if self.prior is not None:
            prior, _ = self.prior.predict(observation, episode_start=episode_start)
            self.priors.append(np.asarray(prior, dtype=np.float32).reshape(-1).copy())
        else:
            self.priors.append(np.zeros_like(label))
        if self.learner is None or self.rng.random() < self.beta:
            self.from_expert.append(True)
            return label, None
        action = np.asarray(self.learner.predict(observation, deterministic=True)[0], np.float32).reshape(-1)
        self.expert.follow(action)
        self.from_expert.append(False)
        return action, None


@dataclass(frozen=True)
class LabelJob:
    """One labelled episode (picklable: it runs in a worker process or a Ray task)."""

    env_id: str
    seed: int
    round: int
    beta: float = 1.0
    learner: str | None = None
    tracking: str = "DT"
    env_kwargs: tuple = ()
    planner_kwargs: tuple = ()
    max_steps: int | None = None
    prior: str = DEFAULT_PRIOR


def label_episode(job: LabelJob) -> dict[str, Any]:
    """Fly one episode of ``job`` (its own env, planner and learner): its samples and how it ended."""
    import gymnasium as gym

    import cfsr_gym  # noqa: F401
    from planners.nsga2 import NSGA2Planner
    from training.agents import load_model
    from training.episode_log import episode_metrics, log_episode
    from training.residual import make_prior

    env = gym.make(job.env_id, tracking=job.tracking, **dict(job.env_kwargs))
    try:
        expert = NSGA2Planner(env, seed=job.seed, **dict(job.planner_kwargs))
        learner = load_model(job.learner, env=env) if job.learner else None
        rng = np.random.default_rng((job.seed, job.round))
        beta = job.beta if learner is not None else 1.0
        pilot = DAggerPilot(expert, learner, beta, rng, prior=make_prior(job.prior, env))
        log = log_episode(env, pilot, job.seed, agent_name=f"dagger-{job.round}", max_steps=job.max_steps)
    finally:
        env.close()
    m = episode_metrics(log)
    return {
        "obs": np.asarray(pilot.obs, dtype=np.float32),
        "label": np.asarray(pilot.labels, dtype=np.float32),
        "prior": np.asarray(pilot.priors, dtype=np.float32),
        "from_expert": np.asarray(pilot.from_expert, dtype=bool),
        "seed": job.seed,
        "round": job.round,
        "safe_success": bool(m["safe_success"]),
        "collision": bool(m["collision"]),
    }


# --------------------------------------------------------------------------------------------------
# The dataset
# --------------------------------------------------------------------------------------------------
@dataclass
class Dataset:
    """Aggregated samples: observations (N, D) raw, labels (N, nq) normalised actions, the residual prior's
    action at the same state (N, nq; which prior: ``prior_name``), and per sample the training seed, DAgger
    round, step in its episode and whether the expert's action was sent."""

    obs: np.ndarray
    label: np.ndarray
    prior: np.ndarray
    seed: np.ndarray
    round: np.ndarray
    step: np.ndarray
    from_expert: np.ndarray
    #: which prior filled ``prior`` (:data:`training.residual.PRIORS`); datasets before it are the greedy's
    prior_name: str = DEFAULT_PRIOR

    @classmethod
    def empty(cls, obs_dim: int, act_dim: int, prior_name: str = DEFAULT_PRIOR) -> Dataset:
        return cls(
            np.zeros((0, obs_dim), np.float32),
            np.zeros((0, act_dim), np.float32),
            np.zeros((0, act_dim), np.float32),
            np.zeros(0, np.int64),
            np.zeros(0, np.int64),
            np.zeros(0, np.int64),
            np.zeros(0, bool),
            prior_name,
        )

    def __len__(self) -> int:
        return int(self.obs.shape[0])

    def add(self, sample: dict[str, Any]) -> None:
        n = len(sample["obs"])
        self.obs = np.concatenate([self.obs, sample["obs"]])
        self.label = np.concatenate([self.label, sample["label"]])
        self.prior = np.concatenate([self.prior, sample.get("prior", np.zeros_like(sample["label"]))])
        self.seed = np.concatenate([self.seed, np.full(n, sample["seed"], np.int64)])
        self.round = np.concatenate([self.round, np.full(n, sample["round"], np.int64)])
        self.step = np.concatenate([self.step, np.arange(n, dtype=np.int64)])
        self.from_expert = np.concatenate([self.from_expert, sample["from_expert"]])

    def save(self, path: Path) -> None:
        tmp = path.with_name(path.stem + ".tmp.npz")
        np.savez_compressed(tmp, **asdict(self))
        tmp.replace(path)

    @classmethod
    def load(cls, path: Path) -> Dataset:
        try:
            with np.load(path) as z:
                data = cls(
                    **{k: z[k] for k in ("obs", "label", "prior", "seed", "round", "step", "from_expert")},
                    prior_name=str(z["prior_name"]) if "prior_name" in z.files else DEFAULT_PRIOR,
                )
        except (OSError, KeyError, ValueError) as exc:
            raise CLIError(
                f"{path}: not a cfsr-distill dataset ({exc}); remove it or pick another -o"
            ) from None
        if not data.obs.shape[0] == data.label.shape[0] == data.prior.shape[0] or not np.all(
            np.isfinite(data.obs)
        ):
            raise CLIError(f"{path}: obs and labels disagree or hold non-finite values; remove it")
        return data

    def seeds(self) -> list[int]:
        return sorted({int(s) for s in self.seed})

    def subset(self, mask: np.ndarray) -> Dataset:
        """The samples where ``mask`` (N booleans) holds, as a new dataset."""
        m = np.asarray(mask, dtype=bool)
        if m.shape != (len(self),):
            raise ValueError(f"mask must hold {len(self)} booleans, got shape {m.shape}")
        fields = (self.obs, self.label, self.prior, self.seed, self.round, self.step, self.from_expert)
        return Dataset(*(f[m] for f in fields), prior_name=self.prior_name)


# --------------------------------------------------------------------------------------------------
# Behaviour cloning
# --------------------------------------------------------------------------------------------------
def obs_statistics(obs: np.ndarray, min_std: float = MIN_OBS_STD) -> tuple[np.ndarray, np.ndarray]:
    """(mean, var) of the dataset's observations, the variance floored at ``min_std**2``."""
    obs = np.asarray(obs, dtype=np.float64)
    return obs.mean(axis=0), np.maximum(obs.var(axis=0), min_std**2)


def make_student(env: Any, seed: int = 0, hyperparams: dict | None = None, student: str = "mlp") -> Any:
    """A fresh SB3 PPO model on ``env`` with the policy of ``training/hyperparams/ppo.yml`` (its
    ``policy_kwargs``), so that a distilled policy can also be fine-tuned by PPO; ``student="linear"``
    gives the policy no hidden layer (``net_arch.pi = []``: the action is affine in the normalised
    observation), the value net as before."""
    from stable_baselines3 import PPO

    if student not in STUDENTS:
        raise CLIError(f"student must be one of {STUDENTS}, got {student!r}")
    hp = dict(hyperparams or {})
    kwargs = hp.get("policy_kwargs", "dict(log_std_init=-2.0, net_arch=dict(pi=[256, 256], vf=[256, 256]))")
    if isinstance(kwargs, str):
        kwargs = eval(kwargs, {"dict": dict})  # zoo's own convention for policy_kwargs strings
    if student == "linear":
        kwargs = {**kwargs, "net_arch": {**kwargs.get("net_arch", {}), "pi": []}}
    return PPO("MlpPolicy", env, seed=seed, policy_kwargs=kwargs, device="cpu", verbose=0)


def fit_linear(model: Any, obs_norm: np.ndarray, targets: np.ndarray, ridge: float = 1e-2) -> float:
    """Fit a linear student's action layer (``make_student(..., student="linear")``) to ``targets`` by ridge
    regression on the normalised observations, in closed form: ``W = (X_cᵀX_c + ridge·N·I)⁻¹ X_cᵀ Y_c`` on
    the centred data, the bias ``ȳ − x̄ W`` unpenalised; returns the training MSE. The penalty is per sample
    (``ridge`` × N), so its strength does not change as DAgger rounds grow the dataset; it must be > 0,
    since the observation has constant columns (empty obstacle slots) that make X_cᵀX_c singular."""
    import torch

    layer = model.policy.action_net
    x = np.asarray(obs_norm, dtype=np.float64)
    y = np.asarray(targets, dtype=np.float64)
    if len(x) != len(y) or len(y) == 0:
        raise ValueError(f"need as many observations as targets (> 0), got {len(x)}, {len(y)}")
    if not (math.isfinite(ridge) and ridge > 0):
        raise ValueError(f"ridge must be a finite number > 0, got {ridge}")
    if layer.in_features != x.shape[1]:
        raise ValueError(f"a linear student takes the observation itself; this policy's action layer takes "
                         f"{layer.in_features} features (make it with student='linear')")  # fmt: skip
    x_mean, y_mean = x.mean(axis=0), y.mean(axis=0)
    xc, yc = x - x_mean, y - y_mean  # centring leaves the bias out of the penalty
    a = xc.T @ xc + ridge * len(x) * np.eye(x.shape[1])
    w = np.linalg.solve(a, xc.T @ yc)  # (D, nq)
    b = y_mean - x_mean @ w
    with torch.no_grad():
        layer.weight.copy_(torch.as_tensor(w.T, dtype=torch.float32))
        layer.bias.copy_(torch.as_tensor(b, dtype=torch.float32))
    return float(np.mean((x @ w + b - y) ** 2))


def student_actions(model: Any, obs_norm: Any) -> Any:
    """The policy's deterministic action before clipping (the Gaussian mean) for normalised obs (torch)."""
    return model.policy.get_distribution(obs_norm).distribution.mean


def normalize(obs: np.ndarray, mean: np.ndarray, var: np.ndarray, clip: float = 10.0) -> np.ndarray:
    """VecNormalize's observation transform (epsilon 1e-8; :func:`training.agents.vecnormalize_obs`)."""
    from training.agents import vecnormalize_obs

    return vecnormalize_obs(obs, mean, var, clip)


def fit_bc(
    model: Any,
    obs_norm: np.ndarray,
    labels: np.ndarray,
    epochs: int = 30,
    batch_size: int = 256,
    lr: float = 1e-3,
    seed: int = 0,
) -> float:
    """Fit the policy's mean action to ``labels`` (MSE, Adam, learning rate decayed linearly to lr/10 over
    the epochs); returns the last epoch's mean loss."""
    import torch

    if len(obs_norm) != len(labels) or len(labels) == 0:
        raise ValueError(f"need as many observations as labels (> 0), got {len(obs_norm)}, {len(labels)}")
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    policy = model.policy
    params = [
        p for n, p in policy.named_parameters() if not n.startswith(("value_net", "mlp_extractor.value"))
    ]
    opt = torch.optim.Adam(params, lr=lr)
    x_all = torch.as_tensor(obs_norm, dtype=torch.float32)
    y_all = torch.as_tensor(labels, dtype=torch.float32)
    n = len(labels)
    policy.set_training_mode(True)
    loss_epoch = math.nan
    for epoch in range(epochs):
        for g in opt.param_groups:
            g["lr"] = lr * (1.0 - 0.9 * epoch / max(epochs - 1, 1))
        perm = rng.permutation(n)
        total = 0.0
        for i in range(0, n, batch_size):
            idx = torch.as_tensor(perm[i : i + batch_size])
            loss = torch.mean((student_actions(model, x_all[idx]) - y_all[idx]) ** 2)
            opt.zero_grad()
            loss.backward()
            opt.step()
            total += loss.item() * len(idx)
        loss_epoch = total / n
    policy.set_training_mode(False)
    return loss_epoch


def save_student(
    model: Any,
    env: Any,
    mean: np.ndarray,
    var: np.ndarray,
    folder: Path,
    record: dict,
    residual_scale: float | None = None,
    prior: str = DEFAULT_PRIOR,
    handover: float | None = None,
    shield: str | None = None,
    shield_band: list[float] | None = None,
) -> Path:
    """``folder/model.zip`` + ``vecnormalize.pkl`` (SB3's VecNormalize, observation statistics only) +
    ``args.yml`` (algo ppo and the record), loadable by :func:`training.agents.load_model`; a residual
    student also gets a ``config.yml`` naming the :class:`~training.residual.GreedyResidual` wrapper and its
    scale, as a zoo run trained through the wrapper has, so it loads with its prior; one with a
    ``handover`` radius names :class:`~training.residual.PriorHandover` the same way, with its ``shield``
    (and ``shield_band``) if given."""
    from stable_baselines3.common.running_mean_std import RunningMeanStd
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    from training.residual import HANDOVER_PATH, WRAPPER_PATH

    folder.mkdir(parents=True, exist_ok=True)
    model.save(folder / "model.zip")
    vn = VecNormalize(DummyVecEnv([lambda: env]), norm_obs=True, norm_reward=False, clip_obs=10.0)
    vn.obs_rms = RunningMeanStd(shape=mean.shape)
    vn.obs_rms.mean, vn.obs_rms.var, vn.obs_rms.count = mean.copy(), var.copy(), float(record["labels"])
    with open(folder / "vecnormalize.pkl", "wb") as fh:
        pickle.dump(vn, fh)
    (folder / "args.yml").write_text(yaml.safe_dump({"algo": "ppo", **record}, sort_keys=False))
    config = folder / "config.yml"
    if residual_scale is not None and handover is not None:
        raise ValueError("a student is either a residual on its prior or hands over to it, not both")
    if shield is not None and handover is None:
        raise ValueError("the shield guards a student that hands over: give a handover radius")
    if residual_scale is not None or handover is not None:
        wrapper = (
            {WRAPPER_PATH: {"scale": float(residual_scale), "prior": prior}}
            if residual_scale is not None
            else {HANDOVER_PATH: {"radius": float(handover), "prior": prior}}
        )
        if shield is not None:
            band = {"shield_band": [float(b) for b in shield_band]} if shield_band is not None else {}
            wrapper[HANDOVER_PATH].update(shield=shield, **band)
        config.write_text(yaml.safe_dump({"algo": "ppo", "env_wrapper": wrapper}, sort_keys=False))
    elif config.is_file():
        config.unlink()
    return folder / "model.zip"


# --------------------------------------------------------------------------------------------------
# The loop
# --------------------------------------------------------------------------------------------------
def bc_targets(data: Dataset, residual_scale: float | None) -> np.ndarray:
    """What the student is fitted to: the planner's label, or with a residual student the correction
    ``(label − prior) / scale`` clipped to [-1, 1], so that :func:`training.residual.residual_action` of the
    prior and the target gives back the label wherever the correction fits (always for ``scale`` ≥ 2)."""
    if residual_scale is None:
        return data.label
    return np.clip((data.label - data.prior) / float(residual_scale), -1.0, 1.0).astype(np.float32)


def acting_mask(data: Dataset, env: Any, handover: float | None) -> np.ndarray:
    """The samples the student is fitted on: all of them, or with a handover radius R those where it acts
    (the observed EE-to-grasp-point distance d > R/2; inside, the prior flies alone)."""
    if handover is None:
        return np.ones(len(data), dtype=bool)
    d = data.obs[:, env.unwrapped.layout.slices["distance"]][:, 0]
    return d > 0.5 * float(handover)


def fit_student(
    cfg: DistillConfig, model: Any, obs_norm: np.ndarray, targets: np.ndarray, seed: int
) -> float:
    """Fit ``model`` to ``targets`` the way ``cfg.student`` says (Adam on the MSE, or closed-form ridge);
    returns the training MSE."""
    if cfg.student == "linear":
        return fit_linear(model, obs_norm, targets, cfg.ridge)
    return fit_bc(model, obs_norm, targets, cfg.epochs, cfg.batch_size, cfg.lr, seed)


def heldout_check(cfg: DistillConfig, env: Any, data: Dataset, targets: np.ndarray, seed: int) -> dict:
    """How the student generalises across tasks: a fresh (cold-started) student fitted on all training tasks
    but every :data:`HOLDOUT_EVERY`-th, its MSE on those held out (``heldout_mse``), and beside it the MSE
    there of copying the previous action (``copy_mse``, the label ≈ last_action baseline; NaN for a residual
    student). A student that does not beat copying on held-out tasks has not learnt the task, whatever its
    training loss (the previous distillation runs: 9.5e-4 against 5.5e-4)."""
    tasks = np.asarray(data.seeds())
    held = np.isin(data.seed, tasks[::HOLDOUT_EVERY])
    if held.all() or not held.any():
        return {"heldout_mse": math.nan, "copy_mse": math.nan}
    mean, var = obs_statistics(data.obs[~held])
    probe = make_student(env, seed=seed, student=cfg.student)
    fit_student(cfg, probe, normalize(data.obs[~held], mean, var), targets[~held], seed)
    import torch

    with torch.no_grad():
        x = torch.as_tensor(normalize(data.obs[held], mean, var), dtype=torch.float32)
        pred = student_actions(probe, x).numpy()
    out = {"heldout_mse": float(np.mean((pred - targets[held]) ** 2)), "copy_mse": math.nan}
    if cfg.residual_scale is None:
        last = data.obs[held][:, env.unwrapped.layout.slices["last_action"]]
        out["copy_mse"] = float(np.mean((last - targets[held]) ** 2))
    return out


def beta_schedule(round_: int, beta: float) -> float:
    """β_r: 1 in round 0 (the expert flies), ``beta ** r`` after."""
    return 1.0 if round_ == 0 else float(beta) ** round_


@dataclass
class DistillConfig:
    env_id: str
    n_labels: int
    iterations: int
    out: Path
    seed: int = 0
    beta: float = 0.5
    epochs: int = 30
    batch_size: int = 256
    lr: float = 1e-3
    n_val: int = 10
    tracking: str = "DT"
    env_kwargs: dict = field(default_factory=dict)
    planner_kwargs: dict = field(default_factory=dict)
    backend: str = "local"
    workers: int | None = 2
    max_steps: int | None = None
    planner_reference: bool = True
    residual_scale: float | None = None
    prior: str = DEFAULT_PRIOR
    student: str = "mlp"
    handover: float | None = None
    shield: str | None = None
    shield_band: list[float] | None = None
    ridge: float = 1e-2
    command: str = ""


def _band(cfg: DistillConfig) -> tuple[float, float]:
    """The shield band the run's students carry (the default when --shield-band is not given)."""
    from training.residual import DEFAULT_SHIELD_BAND

    return tuple(cfg.shield_band) if cfg.shield_band is not None else DEFAULT_SHIELD_BAND


def _evaluate(cfg: DistillConfig, agent: str) -> dict[str, Any]:
    """Validation metrics of ``agent`` (a model path or ``planner``) on the curve's seeds."""
    from training.evaluate import Job, episode_metrics, run_jobs

    seeds = [VALIDATION_SEED_BASE + k for k in range(cfg.n_val)]
    jobs = [
        Job(agent, cfg.env_id, cfg.tracking, s, tuple(sorted(cfg.env_kwargs.items())),
            tuple(sorted(cfg.planner_kwargs.items())), cfg.max_steps)
        for s in seeds
    ]  # fmt: skip
    logs, failures = run_jobs(jobs, workers=cfg.workers, progress=False, backend=cfg.backend)
    if failures:
        raise RuntimeError(f"validation of {agent} failed: {failures[0].error}")
    rows = [episode_metrics(log) for log in logs]

    def mean(key: str) -> float:
        vals = [float(r[key]) for r in rows if r[key] == r[key]]
        return float(np.mean(vals)) if vals else math.nan

    return {
        "n_val": len(rows),
        "safe_success": mean("safe_success"),
        "success": mean("success_5mm"),
        "collision": mean("collision"),
        "keepout_breach": mean("keepout_breach"),
        "cost_mean": mean("cost"),
        "fuel_kg_mean": mean("fuel_kg"),
        "final_d_median_m": float(np.median([r["final_d_m"] for r in rows])),
        "compute_ms_mean": mean("compute_ms_mean"),
    }


def _read_curve(path: Path) -> list[dict[str, Any]]:
    if not path.is_file():
        return []
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def _write_curve(path: Path, rows: list[dict[str, Any]]) -> None:
    with open(path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=CURVE_FIELDS)
        w.writeheader()
        for r in rows:
            w.writerow({k: r.get(k, "") for k in CURVE_FIELDS})


def _score(row: dict[str, Any]) -> tuple[float, float, float]:
    return (float(row["safe_success"]), -float(row["collision"]), -float(row["fuel_kg_mean"]))


def plot_curve(rows: list[dict[str, Any]], path: Path, title: str) -> Path:
    """Validation safe success (and success, collisions) against planner labels, one point per round."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from training.plots import steps_in_thousands

    own = [r for r in rows if r["agent"] == "distilled"]
    ref = [r for r in rows if r["agent"] == "planner"]
    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(10, 4))
    x = [int(r["labels"]) for r in own]
    for key, style in (("safe_success", "o-"), ("success", "s--"), ("collision", "x:")):
        ax.plot(x, [float(r[key]) for r in own], style, label=key.replace("_", " "))
    for r in own:
        ax.annotate(f"r{r['round']}", (int(r["labels"]), float(r["safe_success"])), fontsize=8,
                    textcoords="offset points", xytext=(3, 4))  # fmt: skip
    if ref:
        ax.axhline(float(ref[0]["safe_success"]), color="k", lw=0.8, label="planner safe success")
    ax.set_xlabel("planner labels")
    ax.set_ylabel(f"validation rate (n = {own[0]['n_val'] if own else '?'})")
    ax.set_ylim(-0.05, 1.05)
    ax.legend(fontsize=8)
    ax.set_title(title)
    ax2.plot(x, [float(r["fuel_kg_mean"]) for r in own], "o-", label="distilled")
    if ref:
        ax2.axhline(float(ref[0]["fuel_kg_mean"]), color="k", lw=0.8, label="planner")
    ax2.set_xlabel("planner labels")
    ax2.set_ylabel("fuel per episode (kg)")
    ax2.legend(fontsize=8)
    steps_in_thousands((ax, ax2))  # thousands of labels
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def distill(cfg: DistillConfig, progress: bool = True) -> dict[str, Any]:
    """Run (or resume) the BC + DAgger loop of the module docstring; returns the best round's curve row."""
    import gymnasium as gym

    import cfsr_gym  # noqa: F401
    from training.evaluate import _init_worker
    from training.runner import run_tasks

    out = cfg.out
    out.mkdir(parents=True, exist_ok=True)
    env = gym.make(cfg.env_id, tracking=cfg.tracking, **cfg.env_kwargs)
    obs_dim, act_dim = env.observation_space.shape[0], env.action_space.shape[0]
    ds_path = out / "dataset.npz"
    data = Dataset.load(ds_path) if ds_path.is_file() else Dataset.empty(obs_dim, act_dim, cfg.prior)
    if data.prior_name != cfg.prior and (len(data) or cfg.residual_scale is not None):
        raise CLIError(
            f"{ds_path} records the {data.prior_name} prior's actions; resume it with --prior "
            f"{data.prior_name} or pick another -o"
        )
    if data.obs.shape[1] != obs_dim or data.label.shape[1] != act_dim:
        raise CLIError(f"{ds_path} holds {data.obs.shape[1]}-float observations; {cfg.env_id} has {obs_dim}")
    curve_path = out / "curve.csv"
    curve = _read_curve(curve_path)
    t_start = time.time() - (float(curve[-1]["wall_s"]) if curve else 0.0)
    if cfg.planner_reference and not any(r["agent"] == "planner" for r in curve):
        curve.append({"round": "", "agent": "planner", "beta": "", "labels": "", "episodes": "",
                      **_evaluate(cfg, "planner"), "wall_s": round(time.time() - t_start, 1)})  # fmt: skip
        _write_curve(curve_path, curve)
    per_round = cfg.n_labels / (cfg.iterations + 1)
    model = make_student(env, seed=cfg.seed, student=cfg.student)
    done_rounds = [int(r["round"]) for r in curve if r["agent"] == "distilled"]
    if done_rounds:
        last = out / f"round_{max(done_rounds)}"
        ran = yaml.safe_load((last / "args.yml").read_text()).get("student", "mlp")
        if ran != cfg.student:
            raise CLIError(
                f"{out} holds a run of --student {ran}; resume it with --student {ran} or pick another -o"
            )
        from training.agents import model_env_wrapper
        from training.residual import handover_config

        try:
            ho = handover_config(model_env_wrapper(last / "model.zip"))
        except ValueError as exc:
            raise CLIError(f"{last / 'config.yml'}: {exc}") from None
        if (ho.radius if ho else None) != cfg.handover:
            flag = f"--handover {ho.radius}" if ho else "no --handover (a plain or residual student)"
            raise CLIError(f"{out} holds a run with {flag}; resume it so or pick another -o")
        if ho is not None and (ho.shield, ho.shield_band) != (cfg.shield, _band(cfg)):
            lo, hi = ho.shield_band
            flag = f"--shield {ho.shield} --shield-band {lo} {hi}" if ho.shield else "no --shield"
            raise CLIError(f"{out} holds a run with {flag}; resume it so or pick another -o")
        model = model.load(last / "model.zip", env=None, device="cpu")
    next_seed = DISTILL_SEED_BASE + (max(data.seeds()) - DISTILL_SEED_BASE + 1 if len(data) else 0)
    for rnd in range(cfg.iterations + 1):
        if rnd in done_rounds:
            continue
        beta = beta_schedule(rnd, cfg.beta)
        learner = None if rnd == 0 else str(out / f"round_{rnd - 1}" / "model.zip")
        quota = round(per_round * (rnd + 1))  # labels the dataset must hold after this round
        while len(data) < quota:
            mean_len = len(data) / max(len(data.seeds()), 1) if len(data) else 350.0
            n_eps = max(1, math.ceil((quota - len(data)) / mean_len))
            jobs = [
                LabelJob(cfg.env_id, next_seed + k, rnd, beta, learner, cfg.tracking,
                         tuple(sorted(cfg.env_kwargs.items())), tuple(sorted(cfg.planner_kwargs.items())),
                         cfg.max_steps, cfg.prior)
                for k in range(n_eps)
            ]  # fmt: skip
            next_seed += n_eps
            results, failures = run_tasks(
                label_episode, jobs, cfg.workers, cfg.backend, progress=progress,
                desc=f"round {rnd} episodes", unit="ep", initializer=_init_worker,
            )  # fmt: skip
            if failures:
                raise RuntimeError(f"labelling failed: {failures[0].error}\n{failures[0].detail}")
            for r in results:
                data.add(r)
            data.save(ds_path)
        acting = acting_mask(data, env, cfg.handover)
        if not acting.any():
            raise CLIError(
                f"no sample of {ds_path} lies farther than --handover/2 = {0.5 * cfg.handover} m from the "
                "grasp point, where the student acts: use a smaller --handover or label more episodes"
            )
        fit_data = data if acting.all() else data.subset(acting)
        mean, var = obs_statistics(fit_data.obs)
        targets = bc_targets(fit_data, cfg.residual_scale)
        check = heldout_check(cfg, env, fit_data, targets, cfg.seed + rnd)
        loss = fit_student(cfg, model, normalize(fit_data.obs, mean, var), targets, cfg.seed + rnd)
        record = {"env": cfg.env_id, "round": rnd, "labels": len(data), "episodes": len(data.seeds()),
                  "train_seeds": f"{min(data.seeds())}-{max(data.seeds())}", "bc_loss": loss,
                  "student": cfg.student, "prior": cfg.prior, "command": cfg.command}  # fmt: skip
        path = save_student(
            model, env, mean, var, out / f"round_{rnd}", record, cfg.residual_scale, cfg.prior, cfg.handover,
            cfg.shield, cfg.shield_band,
        )  # fmt: skip
        row = {"round": rnd, "agent": "distilled", "beta": beta, "labels": len(data),
               "episodes": len(data.seeds()), **_evaluate(cfg, str(path)), "bc_loss": f"{loss:.3g}",
               "heldout_mse": f"{check['heldout_mse']:.3g}", "copy_mse": f"{check['copy_mse']:.3g}",
               "wall_s": round(time.time() - t_start, 1)}  # fmt: skip
        curve.append(row)
        _write_curve(curve_path, curve)
        print(
            f"cfsr-distill: round {rnd} ({len(data)} labels, β={beta:.3g}, loss {loss:.3g}, held-out "
            f"{check['heldout_mse']:.3g} vs copying {check['copy_mse']:.3g}): validation safe "
            f"success {row['safe_success']:.2f}, collisions {row['collision']:.2f}, "
            f"fuel {row['fuel_kg_mean']:.4f} kg",
            flush=True,
        )
    own = [r for r in curve if r["agent"] == "distilled"]
    best = max(own, key=_score)
    best_dir = out / "best"
    shutil.rmtree(best_dir, ignore_errors=True)
    shutil.copytree(out / f"round_{best['round']}", best_dir)
    plot_curve(curve, out / "curve.png", f"{cfg.env_id}: distilled planner (DAgger)")
    record = {k: (str(v) if isinstance(v, Path) else v) for k, v in asdict(cfg).items()}
    record["best_round"] = int(best["round"])
    record["train_seeds"] = f"{min(data.seeds())}-{max(data.seeds())}"
    record["validation_seeds"] = f"{VALIDATION_SEED_BASE}-{VALIDATION_SEED_BASE + cfg.n_val - 1}"
    (out / "distill.yml").write_text(yaml.safe_dump(record, sort_keys=False))
    env.close()
    return best


# --------------------------------------------------------------------------------------------------
# CLI
# --------------------------------------------------------------------------------------------------
def build_parser() -> argparse.ArgumentParser:
    from training.runner import BACKENDS

    p = argparse.ArgumentParser(
        prog="cfsr-distill",
        description="Distil the NSGA-II planner into an SB3 policy (behaviour cloning + DAgger).",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument("--env", required=True, help="env id, e.g. CFSR/RandomReachObstacle-v0")
    p.add_argument("--seed", type=int, default=0, help="seed of the student's initialisation and training")
    p.add_argument("-n", "--n-labels", type=int, default=60000, help="total planner labels over all rounds")
    p.add_argument("--iterations", type=int, default=3, help="DAgger rounds after the cloning round 0")
    p.add_argument(
        "--beta", type=float, default=0.5, help="mixing: β_r = beta**r (probability the expert flies)"
    )
    p.add_argument("--epochs", type=int, default=30, help="cloning epochs over the dataset per round")
    p.add_argument("--batch-size", type=int, default=256)
    p.add_argument("--lr", type=float, default=1e-3, help="Adam learning rate (decayed to lr/10 per round)")
    p.add_argument("--n-val", type=int, default=10, help="validation tasks per round (seeds 20000+k)")
    p.add_argument("--tracking", default="DT", choices=("DT", "DCT"))
    p.add_argument("--env-kwargs", nargs="*", metavar="KEY:VALUE", help="extra gym.make kwargs")
    p.add_argument("--planner-kwargs", nargs="*", metavar="KEY:VALUE", help="NSGA2Planner kwargs")
    p.add_argument("--max-steps", type=int, default=None, help="cap labelled and validation episodes")
    p.add_argument("--no-planner-reference", action="store_true", help="skip the planner's validation row")
    p.add_argument(
        "--residual-scale",
        type=float,
        default=None,
        metavar="S",
        help="fit a residual on the prior, (label - prior)/S (2 represents every label); "
        "default: clone the label itself",
    )
    p.add_argument(
        "--prior",
        default=DEFAULT_PRIOR,
        choices=sorted(PRIORS),
        help="the residual's or the handover's prior (recorded beside every label): the obstacle-blind "
        "greedy reach or the navigation agent that goes round the keep-out zones",
    )
    p.add_argument(
        "--handover",
        type=float,
        default=None,
        metavar="R",
        help="the student hands the final approach to --prior inside R m of the grasp point (fully inside "
        "R/2; training.residual.PriorHandover) and is fitted where it acts (d > R/2); default: no handover",
    )
    add_shield_arguments(
        p,
        "with --handover: the prior that takes the student's share over near an obstacle (navigation; "
        "training.residual's shield), flown by DAgger's pilot and recorded in the student's config.yml",
    )
    p.add_argument(
        "--student",
        default="mlp",
        choices=STUDENTS,
        help="mlp: ppo.yml's policy fitted by Adam; linear: no hidden layer, closed-form ridge regression",
    )
    p.add_argument(
        "--ridge", type=float, default=1e-2, help="with --student linear: the penalty per sample (x N)"
    )
    p.add_argument("--backend", default="local", choices=BACKENDS)
    p.add_argument("--workers", type=int, default=2, help="episodes at a time")
    p.add_argument("-o", "--output-dir", required=True, help="run folder (resumed when it holds a dataset)")
    return p


def config_from_args(args: argparse.Namespace, argv: list[str]) -> DistillConfig:
    check_env_id(args.env)
    if args.n_labels < 1 or args.iterations < 0 or args.epochs < 1 or args.n_val < 1:
        raise CLIError("need -n >= 1, --iterations >= 0, --epochs >= 1 and --n-val >= 1")
    if not 0.0 <= args.beta <= 1.0:
        raise CLIError(f"--beta must lie in [0, 1], got {args.beta}")
    if args.residual_scale is not None and not (
        math.isfinite(args.residual_scale) and args.residual_scale > 0
    ):
        raise CLIError(f"--residual-scale must be a finite number > 0, got {args.residual_scale}")
    if args.handover is not None:
        if not (math.isfinite(args.handover) and args.handover > 0):
            raise CLIError(f"--handover must be a finite distance > 0 (m), got {args.handover}")
        if args.residual_scale is not None:
            raise CLIError("--handover and --residual-scale are two ways to use the prior: give one")
    if args.shield is not None and args.handover is None:
        raise CLIError("--shield guards a student that hands over: give --handover R too")
    if args.shield_band is not None:
        if args.shield is None:
            raise CLIError("--shield-band needs --shield (the prior that takes over)")
        from training.residual import _check_band

        try:
            _check_band(args.shield_band)
        except ValueError as exc:
            raise CLIError(f"--shield-band: {exc}") from None
    if args.workers is not None and args.workers < 1:
        raise CLIError(f"--workers must be >= 1, got {args.workers}")
    if not (math.isfinite(args.ridge) and args.ridge > 0):
        raise CLIError(f"--ridge must be a finite number > 0, got {args.ridge}")
    if args.student != "linear" and "--ridge" in argv:
        raise CLIError("--ridge goes with --student linear (the mlp student is fitted by Adam)")
    return DistillConfig(
        env_id=args.env,
        n_labels=args.n_labels,
        iterations=args.iterations,
        out=Path(args.output_dir),
        seed=args.seed,
        beta=args.beta,
        epochs=args.epochs,
        batch_size=args.batch_size,
        lr=args.lr,
        n_val=args.n_val,
        tracking=args.tracking,
        env_kwargs=parse_key_values(args.env_kwargs, "--env-kwargs"),
        planner_kwargs=parse_key_values(args.planner_kwargs, "--planner-kwargs"),
        backend=args.backend,
        workers=args.workers,
        max_steps=args.max_steps,
        planner_reference=not args.no_planner_reference,
        residual_scale=args.residual_scale,
        prior=args.prior,
        student=args.student,
        ridge=args.ridge,
        handover=args.handover,
        shield=args.shield,
        shield_band=None if args.shield_band is None else [float(b) for b in args.shield_band],
        command="cfsr-distill " + " ".join(argv),
    )


def main(argv: list[str] | None = None) -> int:
    from contextlib import ExitStack

    from training.runner import ray_session

    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        cfg = config_from_args(args, argv)
        with ExitStack() as stack:
            if cfg.backend == "ray":
                stack.enter_context(ray_session(None, num_cpus=cfg.workers))
            best = distill(cfg)
    except CLIError as exc:
        parser.error(str(exc))
    print(f"cfsr-distill: best round {best['round']} -> {cfg.out / 'best' / 'model.zip'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
