"""Agents the evaluation can run, all behind SB3's ``predict`` API (``PolicyPredictor``).

An *agent spec* is a string (the ``--agents`` of ``cfsr-evaluate``):

=============================  ===================================================================
``planner``                    :class:`planners.nsga2.NSGA2Planner` (the paper's reference agent)
``greedy``                     :class:`GreedyReachAgent`: damped-least-squares EE reaching (cheap)
``bundled:<name>``             a model shipped in ``training/baselines/<name>/`` (e.g.
                               ``bundled:sac-RandomReach-v0``), see :func:`load_bundled`
``path/to/model.zip``          any SB3 model saved by ``cfsr-train`` (algo from ``config.yml`` next to
                               it, else tried as SAC, TD3, PPO; ``vecnormalize.pkl`` applied if present)
=============================  ===================================================================

Every agent is built *from an env instance* (:func:`make_agent`), so each evaluation worker builds its own.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from cfsr_gym.envs.observation import ObservationLayout

BUILTIN_AGENTS = ("planner", "greedy")
BUNDLED_PREFIX = "bundled:"


def baselines_dir() -> Path:
    """Folder of the bundled models (package data)."""
    return Path(str(resources.files("training").joinpath("baselines")))


def bundled_names() -> list[str]:
    """Names of the bundled models (sub-folders of ``training/baselines`` holding a ``model.zip``)."""
    root = baselines_dir()
    if not root.is_dir():
        return []
    return sorted(p.name for p in root.iterdir() if (p / "model.zip").is_file())


class GreedyReachAgent:
    """Weighted damped-least-squares reaching: move the EE to the grasp point along e_p.

    ``a = W J_aᵀ (J_a W J_aᵀ + λ² I)⁻¹ v_des`` with ``J_a = J_ee[:3] · diag(velocity_limits)`` (Jacobian of
    the nominal model, in normalised-action units), ``v_des = min(gain · d', v_max) · r_d' / d'`` towards an
    aim point ``r_ef − e_p · min(standoff, standoff_gain · lateral error)`` (``d'`` its distance), so the EE
    lines up with the approach direction before closing in, and ``W`` favouring the arm over the base
    (``base_weight``) to save fuel; clipped to ``[-1, 1]``. It reads only the nominal model
    (``env.unwrapped.planning_view()``) and ignores obstacles: a cheap reference, not an avoidance planner.

    Args:
        env: the env (or wrapper) it acts in.
        gain: proportional gain on d (1/s).
        v_max: EE speed ceiling (m/s).
        damping: λ of the damped least squares (in m/s of EE speed per unit action).
        base_weight: weight of the 6 base coordinates relative to the joints (1).
        standoff: largest offset (m) of the aim point before the goal along the approach direction e_p.
        standoff_gain: aim-point offset per metre of lateral error (1); the offset is
            ``min(standoff, standoff_gain * lateral)``, so the EE lines up with e_p, then closes in.
    """

    def __init__(
        self,
        env: Any,
        gain: float = 0.5,
        v_max: float = 0.03,
        damping: float = 0.01,
        base_weight: float = 0.3,
        standoff: float = 0.08,
        standoff_gain: float = 3.0,
    ) -> None:
        self.env = env
        self.gain, self.v_max, self.damping = float(gain), float(v_max), float(damping)
        self.base_weight = float(base_weight)
        self.standoff, self.standoff_gain = float(standoff), float(standoff_gain)
        self._view = None

    def _reset(self) -> None:
        view = self.env.unwrapped.planning_view()
        self._view = view
        self.model = view.nominal
        self.layout: ObservationLayout = view.layout
        self.vlim = np.asarray(view.velocity_limits, dtype=float)
        self.w = np.r_[np.full(6, self.base_weight), np.ones(6)]
        e_p = np.asarray(view.scenario.approach_direction, dtype=float)
        self.e_p = e_p / np.linalg.norm(e_p)

    def predict(
        self,
        observation: np.ndarray | dict,
        state: Any = None,
        episode_start: Any = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, Any]:
        """SB3 ``predict`` for one observation (or a batch of one)."""
        if self._view is None or (episode_start is not None and bool(np.any(episode_start))):
            self._reset()
        if isinstance(observation, dict):
            observation = observation["observation"]
        obs = np.asarray(observation, dtype=np.float64)
        batched = obs.ndim == 2
        f = self.layout.decode(obs.reshape(-1, obs.shape[-1])[0])
        q, r_d = f["q"], f["goal_vec"]
        # Aim at a pre-grasp point on the approach line that slides into the goal as the lateral error
        # shrinks, so the EE arrives along e_p instead of brushing the target face.
        e_p = self.e_p
        axial = float(r_d @ e_p)
        lateral = float(np.linalg.norm(r_d - axial * e_p))
        r_d = r_d - e_p * min(self.standoff, self.standoff_gain * lateral)
        d = float(np.linalg.norm(r_d))
        v_des = np.zeros(3) if d < 1e-9 else min(self.gain * d, self.v_max) * r_d / d
        j_a = self.model.ee_jacobian(q)[:3] * self.vlim
        jw = j_a * self.w
        a = jw.T @ np.linalg.solve(jw @ j_a.T + self.damping**2 * np.eye(3), v_des)
        a = np.clip(a, -1.0, 1.0).astype(np.float32)
        return (a[None] if batched else a), state


class SB3Agent:
    """A saved SB3 model (+ optional VecNormalize statistics) behind ``predict``."""

    def __init__(
        self, model: Any, obs_rms: Any = None, clip_obs: float = 10.0, epsilon: float = 1e-8
    ) -> None:
        self.model = model
        self.obs_rms = obs_rms
        self.clip_obs, self.epsilon = clip_obs, epsilon

    def _normalize(self, obs):
        if self.obs_rms is None or isinstance(obs, dict):
            return obs
        return np.clip(
            (obs - self.obs_rms.mean) / np.sqrt(self.obs_rms.var + self.epsilon),
            -self.clip_obs,
            self.clip_obs,
        ).astype(np.float32)

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = True):
        return self.model.predict(
            self._normalize(observation),
            state=state,
            episode_start=episode_start,
            deterministic=deterministic,
        )


def load_model(path: str | Path, device: str = "cpu") -> SB3Agent:
    """Load an SB3 model saved by ``cfsr-train`` (``.zip``) as an :class:`SB3Agent`."""
    from stable_baselines3 import PPO, SAC, TD3

    classes = {"sac": SAC, "td3": TD3, "ppo": PPO}
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no model file {path}")
    algo = None
    cfg = path.parent / "config.yml"
    if cfg.is_file():
        algo = (yaml.safe_load(cfg.read_text()) or {}).get("algo")
    order = [algo] if algo in classes else list(classes)
    model, errors = None, []
    for name in order:
        try:
            model = classes[name].load(path, device=device)
            break
        except Exception as exc:  # noqa: BLE001 - try the next algorithm class
            errors.append(f"{name}: {exc}")
    if model is None:
        raise ValueError(f"cannot load {path} as an SB3 model ({'; '.join(errors)})")
    obs_rms = None
    vn = path.parent / "vecnormalize.pkl"
    if vn.is_file():
        import pickle

        with open(vn, "rb") as fh:
            obs_rms = pickle.load(fh).obs_rms
    return SB3Agent(model, obs_rms)


def load_bundled(name: str, device: str = "cpu") -> SB3Agent:
    """Load a bundled baseline by name, e.g. ``load_bundled("sac-RandomReach-v0")``."""
    names = bundled_names()
    if name not in names:
        raise ValueError(f"unknown bundled model {name!r}; available: {', '.join(names) or '(none)'}")
    return load_model(baselines_dir() / name / "model.zip", device=device)


def check_agent_spec(spec: str) -> None:
    """Raise ``ValueError`` with the valid choices when ``spec`` names no agent."""
    if spec in BUILTIN_AGENTS:
        return
    if spec.startswith(BUNDLED_PREFIX):
        name = spec[len(BUNDLED_PREFIX) :]
        if name not in bundled_names():
            raise ValueError(
                f"unknown bundled model {name!r}; available: "
                f"{', '.join(BUNDLED_PREFIX + n for n in bundled_names()) or '(none)'}"
            )
        return
    if spec.endswith(".zip"):
        if not Path(spec).is_file():
            raise ValueError(f"agent {spec!r}: no such model file")
        return
    valid = [*BUILTIN_AGENTS, *(BUNDLED_PREFIX + n for n in bundled_names()), "path/to/model.zip"]
    raise ValueError(f"unknown agent {spec!r}; valid: {', '.join(valid)}")


def make_agent(spec: str, env: Any, seed: int = 0, planner_kwargs: dict | None = None) -> Any:
    """Build the agent named by ``spec`` (see the module docstring) for ``env``."""
    check_agent_spec(spec)
    if spec == "planner":
        from planners.nsga2 import NSGA2Planner

        return NSGA2Planner(env, seed=seed, **(planner_kwargs or {}))
    if spec == "greedy":
        return GreedyReachAgent(env)
    if spec.startswith(BUNDLED_PREFIX):
        return load_bundled(spec[len(BUNDLED_PREFIX) :])
    return load_model(spec)
