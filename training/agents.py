"""Agents the evaluation can run, all behind SB3's ``predict`` API (``PolicyPredictor``).

An *agent spec* is a string (the ``--agents`` of ``cfsr-evaluate``):

=============================  ===================================================================
``planner``                    :class:`planners.nsga2.NSGA2Planner` (the paper's reference agent)
``greedy``                     :class:`~training.greedy.GreedyReachAgent`: damped-least-squares EE
                               reaching (cheap, obstacle-blind)
``navigation``                 :class:`~training.greedy.NavigationReachAgent`: the greedy reach round the
                               keep-out zones (navigation function, body repulsion; cheap, reactive)
``bundled:<name>``             a model shipped in ``training/baselines/<name>/`` (e.g.
                               ``bundled:ppo-RandomReach-v0``), see :func:`load_bundled`
``bundled:<algo>``             per task, the bundle of that algorithm trained on it (``bundled:ppo``:
                               ``ppo-RandomReachObstacle-v0`` on the obstacle tasks, ``ppo-RandomReach-v0``
                               on the others), see :func:`resolve_bundled`
``path/to/model.zip``          any SB3 model saved by ``cfsr-train`` (algo from ``args.yml``/``config.yml``
                               next to it, else tried as PPO, SAC, TQC, TD3 of zoo's table,
                               :func:`training.train.zoo_algos`; ``vecnormalize.pkl`` applied if present)
=============================  ===================================================================

Every agent is built *from an env instance* (:func:`make_agent`), so each evaluation worker builds its own.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from training.greedy import GreedyReachAgent, NavigationReachAgent

BUILTIN_AGENTS = ("planner", "greedy", "navigation")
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


def vecnormalize_obs(
    obs: np.ndarray, mean: np.ndarray, var: np.ndarray, clip: float = 10.0, epsilon: float = 1e-8
) -> np.ndarray:
    """SB3 ``VecNormalize``'s observation transform, ``clip((obs - mean) / sqrt(var + epsilon), ±clip)`` as
    float32 (the one copy: the evaluation's SB3 agents and the distillation's student use it)."""
    return np.clip((obs - mean) / np.sqrt(var + epsilon), -clip, clip).astype(np.float32)


def deterministic_actor(model: Any) -> Any:
    """The deterministic action of an on-policy SB3 model as one torch function of a normalised observation
    batch, the same numbers SB3's ``predict(..., deterministic=True)`` gives before its clip (the Gaussian's
    mean: features, actor MLP, action layer), without its per-call checks, reshapes and distribution
    object (about 0.2 ms of a 0.25-0.3 ms call); None where SB3's own ``predict`` must run: a policy that
    computes its action another way (one overriding ``get_distribution``/``_predict``, a recurrent one, a
    custom ``mlp_extractor``), not a diagonal Gaussian over a Box, a squashed output, dict observations, or
    a model off the CPU."""
    from gymnasium import spaces
    from stable_baselines3.common.distributions import DiagGaussianDistribution
    from stable_baselines3.common.policies import ActorCriticPolicy, BasePolicy
    from stable_baselines3.common.torch_layers import FlattenExtractor, MlpExtractor

    policy = getattr(model, "policy", None)
    if not isinstance(policy, ActorCriticPolicy) or not isinstance(policy.action_space, spaces.Box):
        return None
    cls = type(policy)
    if (
        cls.get_distribution is not ActorCriticPolicy.get_distribution
        or cls._predict is not ActorCriticPolicy._predict
    ):
        return None  # e.g. sb3_contrib's recurrent policies: their action is not features -> MLP -> mean
    if type(policy.mlp_extractor) is not MlpExtractor or policy.device.type != "cpu":
        return None
    if not isinstance(policy.action_dist, DiagGaussianDistribution) or policy.squash_output:
        return None
    if not isinstance(policy.observation_space, spaces.Box):
        return None
    policy.set_training_mode(False)
    if (
        isinstance(policy.pi_features_extractor, FlattenExtractor)
        and len(policy.observation_space.shape) == 1
        and np.dtype(policy.observation_space.dtype) == np.float32
    ):
        # a float32 (B, D) batch is its own features (preprocess_obs's float() and Flatten are identities)
        layers = [*policy.mlp_extractor.policy_net, policy.action_net]
        if len(layers) == 1:
            return policy.action_net
        import torch

        return torch.nn.Sequential(*layers)

    def actor(x):  # what ActorCriticPolicy.get_distribution computes before the distribution
        features = BasePolicy.extract_features(policy, x, policy.pi_features_extractor)
        return policy.action_net(policy.mlp_extractor.forward_actor(features))

    return actor


class SB3Agent:
    """A saved SB3 model (+ optional VecNormalize statistics) behind ``predict``; deterministic actions of
    on-policy models take :func:`deterministic_actor`'s short path (equal to SB3's ``predict``, tested),
    everything else SB3's ``predict``."""

    def __init__(
        self, model: Any, obs_rms: Any = None, clip_obs: float = 10.0, epsilon: float = 1e-8
    ) -> None:
        self.model = model
        self.obs_rms = obs_rms
        self.clip_obs, self.epsilon = clip_obs, epsilon
        self._actor = deterministic_actor(model)
        if self._actor is not None:
            space = model.policy.action_space
            self._low, self._high = space.low, space.high
            self._obs_shape = tuple(model.policy.observation_space.shape)

    def _normalize(self, obs):
        if self.obs_rms is None or isinstance(obs, dict):
            return obs
        return vecnormalize_obs(obs, self.obs_rms.mean, self.obs_rms.var, self.clip_obs, self.epsilon)

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = True):
        obs = self._normalize(observation)
        if (
            deterministic
            and self._actor is not None
            and isinstance(obs, np.ndarray)
            and obs.shape[-len(self._obs_shape) :] == self._obs_shape
        ):
            import torch

            batch = obs.reshape((-1, *self._obs_shape))
            with torch.no_grad():
                act = self._actor(torch.as_tensor(batch, dtype=torch.float32)).numpy()
            act = np.minimum(np.maximum(act, self._low), self._high)  # np.clip without its wrapper
            return (act if obs.ndim > len(self._obs_shape) else act[0]), state
        return self.model.predict(
            obs,
            state=state,
            episode_start=episode_start,
            deterministic=deterministic,
        )


def _zoo_yaml(path: Path) -> dict:
    """A zoo ``args.yml``/``config.yml`` (OrderedDict-tagged YAML) or a plain one, as a dict."""
    if not path.is_file():
        return {}
    data = yaml.load(path.read_text(), Loader=yaml.UnsafeLoader) or {}
    return dict(data) if isinstance(data, dict) else {}


def _run_meta(path: Path) -> list[Path]:
    """Folders that may hold a model's ``args.yml``/``config.yml``: its own and zoo's ``<EnvName>/``."""
    folder = path.parent
    return [folder] + sorted(p for p in folder.iterdir() if p.is_dir() and (p / "args.yml").is_file())


def model_env_wrapper(path: str | Path) -> Any:
    """The ``env_wrapper`` a model was trained with (from its ``config.yml``), or None."""
    for d in _run_meta(Path(path)):
        cfg = _zoo_yaml(d / "config.yml")
        if cfg:
            return cfg.get("env_wrapper")
    return None


def model_files(path: str | Path) -> tuple[Path, str | None, Path | None]:
    """(model .zip, algo name or None, VecNormalize .pkl or None) for a model file in any of the layouts
    we write: a bundle (``model.zip`` + ``vecnormalize.pkl`` + ``args.yml``), a zoo run folder
    (``<EnvName>.zip`` + ``<EnvName>/vecnormalize.pkl`` + ``<EnvName>/args.yml``; ``best_model.zip``
    uses the same statistics) or a :class:`~training.callbacks.ReachCurveCallback` pick
    (``best_reach_model.zip`` + ``best_reach_vecnormalize.pkl``)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no model file {path}")
    folder = path.parent
    meta = _run_meta(path)
    algo = None
    for d in meta:
        algo = _zoo_yaml(d / "args.yml").get("algo") or _zoo_yaml(d / "config.yml").get("algo")
        if algo:
            break
    stem = path.stem.removesuffix("_model")
    candidates = [folder / f"{stem}_vecnormalize.pkl", folder / "vecnormalize.pkl"]
    candidates += [d / "vecnormalize.pkl" for d in meta[1:]]
    vec = next((c for c in candidates if c.is_file()), None)
    return path, algo, vec


def load_model(path: str | Path, device: str = "cpu", env: Any = None) -> Any:
    """Load an SB3 model trained by ``cfsr-train`` / rl-baselines3-zoo (``.zip``) as an :class:`SB3Agent`,
    with its VecNormalize observation statistics (:func:`model_files`). A model trained as a residual on a
    prior (``env_wrapper: training.residual.GreedyResidual`` in its ``config.yml``, its ``prior`` the greedy
    reach by default) comes back as a :class:`~training.residual.ResidualAgent` on ``env``, which it then
    needs; one that hands the final approach to a prior (``training.residual.PriorHandover``) as a
    :class:`~training.residual.HandoverAgent` on ``env``."""
    from training.residual import HandoverAgent, ResidualAgent, handover_config, residual_config

    agent = _load_sb3(path, device)
    wrapper = model_env_wrapper(path)
    config, handover = residual_config(wrapper), handover_config(wrapper)
    if config is None and handover is None:
        return agent
    if env is None:
        how = (
            f"as a residual on the {config.prior} prior (training.residual.GreedyResidual)"
            if config is not None
            else f"to hand over to the {handover.prior} prior (training.residual.PriorHandover)"
        )
        raise ValueError(
            f"{path} was trained {how}: load it with load_model(path, env=env), the env it acts in"
        )
    if config is not None:
        return ResidualAgent(agent, env, *config)
    return HandoverAgent(agent, env, *handover)


def _load_sb3(path: str | Path, device: str) -> SB3Agent:
    from training.train import zoo_algos

    path, algo, vec = model_files(path)
    classes = zoo_algos()
    order = [algo] if algo in classes else ["ppo", "sac", "tqc", "td3"]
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
    if vec is not None:
        import pickle

        with open(vec, "rb") as fh:
            vn = pickle.load(fh)
        obs_rms = vn.obs_rms if vn.norm_obs else None
        return SB3Agent(model, obs_rms, clip_obs=vn.clip_obs, epsilon=vn.epsilon)
    return SB3Agent(model, obs_rms)


def resolve_bundled(name: str, env_id: str | None = None) -> str:
    """The bundle a ``bundled:<name>`` spec means: ``name`` itself when a bundle has that name, else, for an
    algorithm family such as ``ppo``, the bundle trained on the env's task (``ppo-RandomReach-v0`` for
    ``CFSR/RandomReach-v0``; a paper scenario ``CFSR/Reach-v0`` takes its random family's bundle)."""
    names = bundled_names()
    if name in names:
        return name
    family = [n for n in names if n.startswith(name + "-")]
    if not family:
        raise ValueError(f"unknown bundled model {name!r}; available: {', '.join(names) or '(none)'}")
    if env_id is None:
        return family[0]
    task = env_id.split("/")[-1]
    for cand in (task, task if task.startswith("Random") else "Random" + task):
        if f"{name}-{cand}" in names:
            return f"{name}-{cand}"
    raise ValueError(f"no bundled {name!r} model for {env_id}; {name} bundles: {', '.join(family)}")


def load_bundled(name: str, device: str = "cpu", env_id: str | None = None, env: Any = None) -> Any:
    """Load a bundled baseline, e.g. ``load_bundled("ppo-RandomReach-v0")`` or, per task,
    ``load_bundled("ppo", env_id="CFSR/RandomReachObstacle-v0")`` (:func:`resolve_bundled`); ``env`` for a
    residual policy (:func:`load_model`)."""
    return load_model(baselines_dir() / resolve_bundled(name, env_id) / "model.zip", device=device, env=env)


def bundled_specs() -> list[str]:
    """Every ``bundled:`` agent spec: each bundle and each algorithm family (chosen per task)."""
    names = bundled_names()
    families = sorted({n.split("-", 1)[0] for n in names if "-" in n})
    return [BUNDLED_PREFIX + n for n in families + names]


def check_agent_spec(spec: str) -> None:
    """Raise ``ValueError`` with the valid choices when ``spec`` names no agent."""
    if spec in BUILTIN_AGENTS:
        return
    if spec.startswith(BUNDLED_PREFIX):
        if spec not in bundled_specs():
            name = spec[len(BUNDLED_PREFIX) :]
            raise ValueError(
                f"unknown bundled model {name!r}; available: {', '.join(bundled_specs()) or '(none)'}"
            )
        return
    if spec.endswith(".zip"):
        if not Path(spec).is_file():
            raise ValueError(f"agent {spec!r}: no such model file")
        return
    valid = [*BUILTIN_AGENTS, *bundled_specs(), "path/to/model.zip"]
    raise ValueError(f"unknown agent {spec!r}; valid: {', '.join(valid)}")


def make_agent(spec: str, env: Any, seed: int = 0, planner_kwargs: dict | None = None) -> Any:
    """Build the agent named by ``spec`` (see the module docstring) for ``env``."""
    check_agent_spec(spec)
    if spec == "planner":
        from planners.nsga2 import NSGA2Planner

        return NSGA2Planner(env, seed=seed, **(planner_kwargs or {}))
    if spec == "greedy":
        return GreedyReachAgent(env)
    if spec == "navigation":
        return NavigationReachAgent(env)
    if spec.startswith(BUNDLED_PREFIX):
        spec_env = getattr(env, "spec", None)
        agent = load_bundled(
            spec[len(BUNDLED_PREFIX) :], env_id=spec_env.id if spec_env is not None else None, env=env
        )
    else:
        agent = load_model(spec, env=env)
    _check_spaces(spec, agent, env)
    return agent


def _check_spaces(spec: str, agent: SB3Agent, env: Any) -> None:
    """A clear error when a saved policy does not fit the env's spaces (e.g. a policy of the 6-joint paper
    robot, 82-float observation and 12 actions, on an arm with another number of joints)."""
    for what in ("observation_space", "action_space"):
        want = getattr(agent.model, what, None)
        have = getattr(env, what, None)
        shape_w, shape_h = getattr(want, "shape", None), getattr(have, "shape", None)
        if shape_w is not None and shape_h is not None and tuple(shape_w) != tuple(shape_h):
            raise ValueError(
                f"agent {spec!r} was trained with {what.split('_')[0]}s of shape {tuple(shape_w)}, this "
                f"env's are {tuple(shape_h)} (a different robot: the bundled policies are for the 6-joint "
                "paper robot's 82-float observation and 12 actions)"
            )
