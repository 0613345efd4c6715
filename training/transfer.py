"""``python -m training.transfer BUNDLE ENV_ID OUT``: start a zoo run on ``ENV_ID`` from a bundled policy.

rl-baselines3-zoo's ``-i OUT/model.zip`` continues training from a model and loads VecNormalize statistics
from ``OUT/<EnvName>/vecnormalize.pkl``. A policy trained without obstacles has never seen the obstacle
slots of the observation move (their running variance is ~1e-10), so its statistics would blow an obstacle
up to the clip value, and fresh statistics throw away what the policy knows. This writes the bundle's model
and its statistics with every observation dimension that was constant in training but varies on ``ENV_ID``
(measured over ``--resets`` seeded resets) replaced by that dimension's mean and variance on ``ENV_ID``.

``--algo ppo_lag`` starts a PPO-Lagrangian run from a PPO bundle: the model is rebuilt as
:class:`training.ppo_lag.PPOLag` with the bundle's actor and reward critic and a fresh cost critic (λ = the
``--lagrangian-init`` given), so that ``cfsr-train --algo ppo_lag ... --resume OUT/model.zip`` loads it.
"""

from __future__ import annotations

import argparse
import pickle
import shutil
import sys
from pathlib import Path

import numpy as np

#: Running variance below which a dimension counts as never seen moving.
CONSTANT_VAR = 1e-6


def transfer(
    bundle: Path,
    env_id: str,
    out: Path,
    resets: int = 300,
    seed: int = 50_000,
    algo: str = "ppo",
    lagrangian_init: float = 0.0,
) -> list[int]:
    """Write ``out/model.zip`` and ``out/<EnvName>/vecnormalize.pkl``; return the replaced dimensions."""
    if algo not in ("ppo", "ppo_lag"):
        raise ValueError(f"algo must be 'ppo' or 'ppo_lag', got {algo!r}")
    import gymnasium as gym

    import cfsr_gym  # noqa: F401
    from training.cli import env_name

    bundle = Path(bundle)
    model, stats = bundle / "model.zip", bundle / "vecnormalize.pkl"
    for f in (model, stats):
        if not f.is_file():
            raise FileNotFoundError(
                f"{f} not found: BUNDLE must be a folder with model.zip and vecnormalize.pkl"
            )
    with open(stats, "rb") as fh:
        vn = pickle.load(fh)
    env = gym.make(env_id)
    obs = np.array([env.reset(seed=seed + k)[0] for k in range(resets)])
    if obs.shape[1:] != vn.obs_rms.mean.shape:
        raise ValueError(
            f"{env_id} observations have shape {obs.shape[1:]}, the bundle's {vn.obs_rms.mean.shape}"
        )
    var, mean = obs.var(axis=0), obs.mean(axis=0)
    dims = np.nonzero((vn.obs_rms.var < CONSTANT_VAR) & (var > 1e-8))[0]
    vn.obs_rms.mean[dims], vn.obs_rms.var[dims] = mean[dims], var[dims]
    # VecNormalize pickles without its env; give the loaded object the fields its __getstate__ drops.
    vn.venv, vn.class_attributes, vn.returns = None, {}, np.zeros(1)
    target = Path(out) / env_name(env_id)
    target.mkdir(parents=True, exist_ok=True)
    if algo == "ppo":
        shutil.copy(model, Path(out) / "model.zip")
    else:
        _as_ppo_lag(model, env, Path(out) / "model.zip", lagrangian_init)
    with open(target / "vecnormalize.pkl", "wb") as fh:
        pickle.dump(vn, fh)
    return dims.tolist()


def _as_ppo_lag(model_zip: Path, env, out_zip: Path, lagrangian_init: float) -> None:
    """The PPO model's actor and reward critic in a fresh PPOLag (its cost critic newly initialised)."""
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv

    from training.ppo_lag import PPOLag

    src = PPO.load(model_zip, device="cpu")
    dst = PPOLag("MlpPolicy", DummyVecEnv([lambda: env]), policy_kwargs=src.policy_kwargs, device="cpu",
                 lagrangian_init=lagrangian_init)  # fmt: skip
    missing, unexpected = dst.policy.load_state_dict(src.policy.state_dict(), strict=False)
    if unexpected or any(not k.startswith("cost_value_net") for k in missing):
        raise ValueError(
            f"{model_zip}: not a PPO MlpPolicy like ours (missing {missing}, extra {unexpected})"
        )
    dst.save(out_zip)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m training.transfer", description=__doc__.splitlines()[0])
    p.add_argument("bundle", type=Path, help="e.g. training/baselines/ppo-RandomReach-v0")
    p.add_argument("env_id", help="e.g. CFSR/RandomReachObstacle-v0")
    p.add_argument("out", type=Path, help="folder to write; then train with zoo's -i OUT/model.zip")
    p.add_argument("--resets", type=int, default=300)
    p.add_argument("--algo", default="ppo", choices=("ppo", "ppo_lag"), help="the algorithm of the new run")
    p.add_argument("--lagrangian-init", type=float, default=0.0, help="ppo_lag: the multiplier's start")
    args = p.parse_args(argv)
    dims = transfer(args.bundle, args.env_id, args.out, args.resets, algo=args.algo,
                    lagrangian_init=args.lagrangian_init)  # fmt: skip
    print(f"wrote {args.out}/model.zip and its statistics; replaced observation dims {dims}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
