"""Residual policy learning on a reaching prior (Silver et al. 2018, *Residual Policy Learning*;
Johannink et al. 2019, *Residual Reinforcement Learning for Robot Control*).

The learner does not command the robot from scratch: it adds a correction to a damped-least-squares reach,
the obstacle-blind :class:`~training.greedy.GreedyReachAgent` (``prior: greedy``, the default) or its
obstacle-aware :class:`~training.greedy.NavigationReachAgent` (``prior: navigation``)::

    a = clip(a_prior(obs) + scale · a_residual, -1, 1)

so the learner starts from a policy that already reaches (the greedy prior reaches every RandomReachObstacle
task within 5 mm but enters a keep-out zone on about a third; the navigation prior avoids).

``fade_radius`` (m, optional) hands the last centimetres back to the prior: the residual's weight becomes
``scale · min(1, d / fade_radius)``, d the end effector's distance to the grasp point read from the
observation (its ``distance`` field), so at the grasp point the action is the prior's own. The priors end
within 5 mm on their own (0.95-1.0 of the validation tasks), and the residual learners' validation curves
lost exactly that: at 5 cm they reached every task while their 5-mm success fell to 0.15-0.85 after the
first updates (RESULTS.md), the learnt correction spoiling the final approach it was not needed for.

Two places use it, one rule (:func:`residual_action`):

* training: the env wrapper :class:`GreedyResidual`, set in a zoo YAML block by ``env_wrapper`` (the
  learner's action space stays ``Box(-1, 1, (6 + n,))``, the residual in the same normalised units);
* evaluation: :class:`ResidualAgent`, which :func:`training.agents.load_model` builds when the run's
  ``config.yml`` names the wrapper, so a bundle trained this way runs like any other (``bundled:ppo_lag``).

With ``scale`` 0 the policy is the prior; the action head of SB3's policies starts near 0 (orthogonal
init, gain 0.01), so training starts from the prior's behaviour, not from a random arm.

**Handover** (the other composition, for a policy that commands the robot itself, such as a distilled
student): the policy flies until the end effector is ``radius`` from the grasp point, then hands the final
approach to the prior over a band::

    a = (1 − w) a_prior(obs) + w clip(a_policy, -1, 1),   w = clip(2 d / radius − 1, 0, 1)

so w = 1 (the policy alone, and the prior is not even evaluated) beyond ``radius`` and w = 0 (the prior
alone) inside ``radius / 2``. Why: the planner distilled into a linear policy on ``CFSR/ReachBlocked-v0``
flies round the blocking obstacles but does not finish (0 of 10 validation tasks at 5 mm; it stalls 2-10 cm
short, or its arm touches the target face), while the greedy reach ends from there within 5 mm without
touching it; docs/choices.md has the numbers. :class:`PriorHandover` (training, a zoo ``env_wrapper``) and
:class:`HandoverAgent` (evaluation) share :func:`handover_action`; a student saved with a handover records it
in its ``config.yml``, so :func:`training.agents.load_model` rebuilds it.

**Shield** (optional, on the handover: ``shield: navigation``, ``shield_band: [lo, hi]``): where the policy
flies (``w > 0``), a second prior takes its share over near an obstacle, on the smallest body clearance ``c``
read from the observation (its ``clearance`` field)::

    a_policy' = (1 − w_s) a_shield(obs) + w_s clip(a_policy, -1, 1),   w_s = clip((c − lo) / (hi − lo), 0, 1)

then the handover above on ``a_policy'``; the shield is evaluated only where ``w_s < 1``. It is shielding in
the sense of Alshiekh et al. 2018 (*Safe RL via shielding*), with a reactive avoider for the backup. Why: the
distilled ReachBlocked-v0 student rides the planner's keep-out boundary (observed clearance 0.100 m) and dips
inside it between observations (to 52-96 mm on 5 of 40 validation tasks); the navigation prior takes it out
at the default band (0.11, 0.14) m, 40 of 40 safe there (docs/choices.md).

**Fallback** (optional, on the handover: ``fallback: navigation``, ``fallback_window: K``,
``fallback_progress: m``): a progress monitor in the sense of the Simplex architecture (Sha 2001; runtime
assurance: a trusted backup controller takes over when the fast one leaves its envelope). While the policy
flies (``d > radius``), ``b_t`` the smallest observed distance so far::

    stalled at t  ⇔  b_{t−K} − b_t < m

and from the first stalled step the fallback prior alone flies the rest of the episode (the policy gets it
back at the next reset). Why: on 200 validation tasks the guarded ReachBlocked-v0 student's failures
included two base-link2 self-collisions after 100-200 steps stalled or wandering 0.2-0.4 m short, which
neither the shield (it reads obstacle clearance) nor the finish (it starts at ``radius``) can reach; the
default test (no 1 cm in 100 steps) fired on both, 108 and 190 steps before the collision, and on 2 of the 196
safe episodes (docs/choices.md).
"""

from __future__ import annotations

from collections import deque
from typing import Any, NamedTuple

import gymnasium as gym
import numpy as np

from training.greedy import GreedyReachAgent, NavigationReachAgent

__all__ = [
    "PRIORS",
    "add_shield_arguments",
    "GreedyResidual",
    "HandoverAgent",
    "HandoverConfig",
    "PriorHandover",
    "ResidualAgent",
    "ResidualConfig",
    "fade_weight",
    "handover_action",
    "fallback_settings",
    "handover_config",
    "handover_weight",
    "make_prior",
    "residual_action",
    "residual_config",
    "shield_weight",
]

#: The wrapper's import path, as a zoo YAML names it (``env_wrapper``).
WRAPPER_PATH = "training.residual.GreedyResidual"
#: Residual weight when the YAML gives none.
DEFAULT_SCALE = 0.5
#: The priors a residual can sit on (the wrapper's ``prior``): the obstacle-blind greedy reach (the default,
#: what every earlier residual bundle was trained on) and its navigation-function variant, which goes round
#: the keep-out zones itself (:class:`~training.greedy.NavigationReachAgent`).
PRIORS = {"greedy": GreedyReachAgent, "navigation": NavigationReachAgent}
DEFAULT_PRIOR = "greedy"


def make_prior(name: str, env: gym.Env) -> GreedyReachAgent:
    """The prior agent ``name`` (a key of :data:`PRIORS`) on ``env``."""
    if name not in PRIORS:
        raise ValueError(f"unknown residual prior {name!r}: choose one of {sorted(PRIORS)}")
    return PRIORS[name](env)


def residual_action(prior: np.ndarray, residual: np.ndarray, scale: float) -> np.ndarray:
    """``clip(prior + scale · residual, -1, 1)`` in the env's normalised action units (float32). A residual
    outside [-1, 1] acts as its bound (the env's own rule for actions); NaN/inf stay, so the env raises."""
    r = np.asarray(residual, dtype=np.float64)
    r = np.where(np.isfinite(r), np.clip(r, -1.0, 1.0), r)
    return np.clip(np.asarray(prior, dtype=np.float64) + float(scale) * r, -1.0, 1.0).astype(np.float32)


def fade_weight(distance: float, fade_radius: float | None) -> float:
    """The residual's weight ``min(1, distance / fade_radius)`` (1 without a fade radius)."""
    if fade_radius is None:
        return 1.0
    return float(min(1.0, max(float(distance), 0.0) / fade_radius))


def _check_scale(scale: float) -> float:
    scale = float(scale)
    if not np.isfinite(scale) or scale <= 0.0:
        raise ValueError(f"GreedyResidual scale must be a finite number > 0, got {scale}")
    return scale


def _check_fade(fade_radius: float | None) -> float | None:
    if fade_radius is None:
        return None
    r = float(fade_radius)
    if not np.isfinite(r) or r <= 0.0:
        raise ValueError(f"GreedyResidual fade_radius must be a finite distance > 0 (m) or None, got {r}")
    return r


class _PriorWrapper(gym.Wrapper):
    """A training wrapper that turns the learner's action into the env's by ``self._act(obs, action)`` on the
    last observation (the residual and the handover); ``self._new_episode(obs)`` runs after every reset."""

    _obs: Any = None

    def _new_episode(self, obs) -> None:
        """What a subclass resets for a new episode (nothing here)."""

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self._obs = obs
        self._new_episode(obs)
        return obs, info

    def step(self, action):
        if self._obs is None:
            raise RuntimeError(f"{type(self).__name__}.step before reset: call env.reset() first")
        a = np.asarray(action)
        if a.shape != self.action_space.shape:
            raise ValueError(f"action must have shape {self.action_space.shape}, got {a.shape}")
        obs, reward, terminated, truncated, info = self.env.step(self._act(self._obs, a))
        self._obs = obs
        return obs, reward, terminated, truncated, info


class _Residual:
    """What the wrapper and the agent share: the prior, the scale and the fade on the observed distance."""

    def _setup(self, env: gym.Env, scale: float, prior: str, fade_radius: float | None) -> None:
        self.scale = _check_scale(scale)
        self.prior_name = prior
        self.prior = make_prior(prior, env)
        self.fade_radius = _check_fade(fade_radius)
        self._d_slice = env.unwrapped.layout.slices["distance"]  # the observed EE-to-goal distance

    def _act(self, obs, residual, episode_start=None) -> np.ndarray:
        prior, _ = self.prior.predict(obs, episode_start=episode_start)
        weight = 1.0
        if self.fade_radius is not None:
            flat = obs["observation"] if isinstance(obs, dict) else obs
            weight = fade_weight(float(np.asarray(flat).reshape(-1)[self._d_slice][0]), self.fade_radius)
        return residual_action(prior, residual, self.scale * weight)


class GreedyResidual(_PriorWrapper, _Residual):
    """The env with the learner's action read as a residual on a prior (module docstring).

    Args:
        env: a CFSR env (or a wrapper of one).
        scale: weight of the residual (the largest change it can make, in normalised action units).
        prior: which prior the residual corrects (a key of :data:`PRIORS`).
        fade_radius: the EE-to-grasp-point distance (m) under which the residual's weight falls linearly to
            0 at the grasp point; None (the default): no fade.
    """

    def __init__(
        self,
        env: gym.Env,
        scale: float = DEFAULT_SCALE,
        prior: str = DEFAULT_PRIOR,
        fade_radius: float | None = None,
    ) -> None:
        super().__init__(env)
        self._setup(env, scale, prior, fade_radius)
        self._obs: Any = None

    def _new_episode(self, obs) -> None:
        self.prior.predict(obs, episode_start=np.array([True]))  # the prior reads the new task's model


class ResidualAgent(_Residual):
    """A learned residual policy and its prior behind one SB3 ``predict`` (the evaluation's side of
    :class:`GreedyResidual`).

    Args:
        policy: the learner (an :class:`~training.agents.SB3Agent`, normalising its observations itself).
        env: the env the episode runs in (the prior reads its nominal model).
        scale: the residual's weight it was trained with.
        prior: the prior it was trained on (a key of :data:`PRIORS`).
        fade_radius: the fade it was trained with (m, or None).
    """

    def __init__(
        self,
        policy: Any,
        env: Any,
        scale: float,
        prior: str = DEFAULT_PRIOR,
        fade_radius: float | None = None,
    ) -> None:
        self.policy = policy
        self.model = getattr(policy, "model", None)  # spaces, for the agent checks
        self._setup(env, scale, prior, fade_radius)

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = True):
        res, state = self.policy.predict(
            observation, state=state, episode_start=episode_start, deterministic=deterministic
        )
        return self._act(observation, res, episode_start), state


class ResidualConfig(NamedTuple):
    """What a zoo ``env_wrapper`` entry gives :class:`GreedyResidual` (its keyword arguments)."""

    scale: float
    prior: str
    fade_radius: float | None = None


def residual_config(env_wrapper: Any) -> ResidualConfig | None:
    """The :class:`ResidualConfig` that a zoo ``env_wrapper`` entry (a name, a ``{name: kwargs}`` dict or a
    list of them) gives :class:`GreedyResidual`, or None when it does not name it."""
    entries = env_wrapper if isinstance(env_wrapper, list) else [env_wrapper]
    for entry in entries:
        if entry == WRAPPER_PATH:
            return ResidualConfig(DEFAULT_SCALE, DEFAULT_PRIOR)
        if isinstance(entry, dict) and WRAPPER_PATH in entry:
            kwargs = entry[WRAPPER_PATH] or {}
            fade = kwargs.get("fade_radius")
            return ResidualConfig(
                float(kwargs.get("scale", DEFAULT_SCALE)),
                str(kwargs.get("prior", DEFAULT_PRIOR)),
                None if fade is None else float(fade),
            )
    return None


# --------------------------------------------------------------------------------------------------
# Handover: the policy flies, the prior finishes (module docstring)
# --------------------------------------------------------------------------------------------------
#: The handover wrapper's import path, as a zoo YAML (or a distilled student's config.yml) names it.
HANDOVER_PATH = "training.residual.PriorHandover"
#: Handover radius (m) when the YAML gives none (the distilled ReachBlocked-v0 bundle's, docs/choices.md).
DEFAULT_HANDOVER_RADIUS = 0.2
#: The shield's clearance band (m) when the config gives none (docs/choices.md).
DEFAULT_SHIELD_BAND = (0.11, 0.14)
#: The fallback's stall test when the config gives none: no 1 cm of progress in 100 agent steps (10 s on
#: the shipped tasks; docs/choices.md).
DEFAULT_FALLBACK_WINDOW = 100
DEFAULT_FALLBACK_PROGRESS = 0.01


def handover_weight(distance: float, radius: float) -> float:
    """The policy's weight ``clip(2 d / radius − 1, 0, 1)``: 1 from ``radius`` out, 0 inside ``radius/2``."""
    return float(min(1.0, max(0.0, 2.0 * float(distance) / radius - 1.0)))


def handover_action(prior: np.ndarray | None, action: np.ndarray, weight: float) -> np.ndarray:
    """``(1 − w) prior + w clip(action, -1, 1)`` (float32; ``prior`` may be None when ``w`` is 1). NaN/inf
    in ``action`` stay, so the env raises on them."""
    a = np.asarray(action, dtype=np.float64)
    a = np.where(np.isfinite(a), np.clip(a, -1.0, 1.0), a)
    if weight >= 1.0:
        return a.astype(np.float32)
    return ((1.0 - weight) * np.asarray(prior, dtype=np.float64) + weight * a).astype(np.float32)


def shield_weight(clearance: float, band: tuple[float, float]) -> float:
    """The policy's weight under the shield, ``clip((c − lo) / (hi − lo), 0, 1)``: 1 while every body keeps
    ``hi`` from every obstacle (``c`` the smallest observed clearance), 0 inside ``lo``."""
    lo, hi = band
    return float(min(1.0, max(0.0, (float(clearance) - lo) / (hi - lo))))


def _check_band(band: Any) -> tuple[float, float]:
    try:
        lo, hi = (float(b) for b in band)
    except (TypeError, ValueError):
        raise ValueError(f"shield_band must be two clearances [lo, hi] (m), got {band!r}") from None
    if not (np.isfinite(lo) and np.isfinite(hi) and 0.0 <= lo < hi):
        raise ValueError(f"shield_band must be finite clearances 0 <= lo < hi (m), got [{lo}, {hi}]")
    return lo, hi


def _check_fallback(window: Any, progress: Any) -> tuple[int, float]:
    def number(x: Any) -> bool:
        return isinstance(x, (int, float, np.integer, np.floating)) and not isinstance(x, (bool, np.bool_))

    if not (number(window) and number(progress)):
        raise ValueError(
            f"fallback_window must be a whole number of steps and fallback_progress a distance (m), got "
            f"{window!r} and {progress!r}"
        )
    if not (np.isfinite(window) and float(window).is_integer() and window >= 1) or not (
        np.isfinite(progress) and progress > 0.0
    ):
        raise ValueError(
            f"fallback_window must be a whole number of steps >= 1 and fallback_progress a finite distance "
            f"> 0 (m), got {window!r} and {progress!r}"
        )
    return int(window), float(progress)


def fallback_settings(fallback: str | None, window: Any = None, progress: Any = None) -> tuple[int, float]:
    """The fallback's stall test ``(window, progress)``, checked, its defaults where None: the one check of
    a ``PriorHandover`` entry, ``training.bundle.add_guards`` and its CLI. A window or progress without a
    fallback is an error (it would be ignored)."""
    if fallback is None and (window is not None or progress is not None):
        raise ValueError(
            "fallback_window and fallback_progress (--fallback-window, --fallback-progress) need a fallback, "
            "the prior that takes over (fallback: navigation, --fallback navigation)"
        )
    return _check_fallback(
        DEFAULT_FALLBACK_WINDOW if window is None else window,
        DEFAULT_FALLBACK_PROGRESS if progress is None else progress,
    )


def add_shield_arguments(parser: Any, shield_help: str) -> None:
    """``--shield PRIOR`` and ``--shield-band LO HI``, as ``cfsr-distill`` and ``python -m training.bundle``
    take them (``shield_help``: what ``--shield`` does in that command)."""
    parser.add_argument("--shield", default=None, choices=sorted(PRIORS), help=shield_help)
    parser.add_argument(
        "--shield-band",
        nargs=2,
        type=float,
        default=None,
        metavar=("LO", "HI"),
        help="with --shield: the clearance band (m); it starts to take over below HI and has taken over "
        f"below LO (unset: {DEFAULT_SHIELD_BAND[0]} {DEFAULT_SHIELD_BAND[1]})",
    )


def _check_radius(radius: float) -> float:
    r = float(radius)
    if not np.isfinite(r) or r <= 0.0:
        raise ValueError(f"handover radius must be a finite distance > 0 (m), got {radius}")
    return r


class _Handover:
    """What the wrapper and the agent share: the priors (each told of a new episode at its first call after
    one; the finishing prior called only inside ``radius``, the shield only in its band, the fallback only
    once it has taken over) and the weights read from the observation."""

    def _setup(
        self,
        env: gym.Env,
        radius: float,
        prior: str,
        shield: str | None = None,
        shield_band: tuple[float, float] = DEFAULT_SHIELD_BAND,
        fallback: str | None = None,
        fallback_window: int = DEFAULT_FALLBACK_WINDOW,
        fallback_progress: float = DEFAULT_FALLBACK_PROGRESS,
    ) -> None:
        self.radius = _check_radius(radius)
        self.prior_name = prior
        self.prior = make_prior(prior, env)
        layout = env.unwrapped.layout
        self._d_slice = layout.slices["distance"]
        self._c_slice = layout.slices["clearance"]
        self.shield_name = shield
        self.shield = None if shield is None else make_prior(shield, env)
        self.shield_band = _check_band(shield_band)
        self.fallback_name = fallback
        self.fallback_window, self.fallback_progress = _check_fallback(fallback_window, fallback_progress)
        self.fallback = None
        if fallback is not None:  # one instance where the shield is the same law (one reset an episode)
            self.fallback = self.shield if fallback == shield else make_prior(fallback, env)
        self._start()

    def _start(self) -> None:
        self._seen: set[int] = set()  # the priors called in this episode
        # the smallest observed distance so far, at each of the last fallback_window + 1 steps
        self._best: deque[float] = deque(maxlen=self.fallback_window + 1)
        self.fallen_back = False

    def _call(self, prior: Any, obs) -> np.ndarray:
        action, _ = prior.predict(obs, episode_start=np.array([id(prior) not in self._seen]))
        self._seen.add(id(prior))
        return action

    def _stalled(self, d: float) -> bool:
        """Whether the policy has brought the end effector no ``fallback_progress`` closer than its best
        ``fallback_window`` steps ago, while it flies (beyond ``radius``)."""
        best = self._best
        best.append(min(d, best[-1]) if best else d)
        return d > self.radius and len(best) == best.maxlen and best[0] - best[-1] < self.fallback_progress

    def _act(self, obs, action) -> np.ndarray:
        flat = np.asarray(obs["observation"] if isinstance(obs, dict) else obs).reshape(-1)
        d = float(flat[self._d_slice][0])
        if self.fallback is not None and not self.fallen_back:
            self.fallen_back = self._stalled(d)
        if self.fallen_back:
            return np.asarray(self._call(self.fallback, obs), dtype=np.float32)
        w = handover_weight(d, self.radius)
        if w > 0.0 and self.shield is not None:
            w_s = shield_weight(float(np.min(flat[self._c_slice])), self.shield_band)
            if w_s < 1.0:
                action = handover_action(self._call(self.shield, obs), action, w_s)
        return handover_action(self._call(self.prior, obs) if w < 1.0 else None, action, w)


class PriorHandover(_PriorWrapper, _Handover):
    """The env with the learner's action handed over to a prior near the grasp point (module docstring).

    Args:
        env: a CFSR env (or a wrapper of one).
        radius: the EE-to-grasp-point distance (m) inside which the prior takes over (fully inside
            ``radius / 2``).
        prior: the prior that finishes (a key of :data:`PRIORS`).
        shield: the prior that takes over near an obstacle (a key of :data:`PRIORS`; module docstring), or
            None (no shield).
        shield_band: the smallest body clearance (m) below which the shield starts to take over (``hi``) and
            has taken over (``lo``).
        fallback: the prior that flies the rest of the episode once the learner stalls (a key of
            :data:`PRIORS`; module docstring), or None (no fallback). It flies alone, without the shield
            or the finish, so it should avoid obstacles itself (``navigation``). For RL training through
            this wrapper note that the learner's actions after a takeover are not the ones executed.
        fallback_window: the stall test's window (agent steps).
        fallback_progress: the progress (m) the learner must make in that window.
    """

    def __init__(
        self,
        env: gym.Env,
        radius: float = DEFAULT_HANDOVER_RADIUS,
        prior: str = DEFAULT_PRIOR,
        shield: str | None = None,
        shield_band: tuple[float, float] = DEFAULT_SHIELD_BAND,
        fallback: str | None = None,
        fallback_window: int = DEFAULT_FALLBACK_WINDOW,
        fallback_progress: float = DEFAULT_FALLBACK_PROGRESS,
    ) -> None:
        super().__init__(env)
        self._setup(env, radius, prior, shield, shield_band, fallback, fallback_window, fallback_progress)

    def _new_episode(self, obs) -> None:
        self._start()


class HandoverAgent(_Handover):
    """A policy and the prior that finishes for it, behind one SB3 ``predict`` (the evaluation's side of
    :class:`PriorHandover`).

    Args:
        policy: the policy (an :class:`~training.agents.SB3Agent`).
        env: the env the episode runs in (the prior reads its nominal model).
        radius: the handover radius it was trained or distilled with (m).
        prior: the prior that finishes (a key of :data:`PRIORS`).
        shield: the prior that takes over near an obstacle (a key of :data:`PRIORS`), or None.
        shield_band: its clearance band [lo, hi] (m).
        fallback: the prior that flies the rest of the episode once the policy stalls, or None.
        fallback_window: the stall test's window (agent steps).
        fallback_progress: the progress (m) the policy must make in that window.
    """

    def __init__(
        self,
        policy: Any,
        env: Any,
        radius: float,
        prior: str = DEFAULT_PRIOR,
        shield: str | None = None,
        shield_band: tuple[float, float] = DEFAULT_SHIELD_BAND,
        fallback: str | None = None,
        fallback_window: int = DEFAULT_FALLBACK_WINDOW,
        fallback_progress: float = DEFAULT_FALLBACK_PROGRESS,
    ) -> None:
        self.policy = policy
        self.model = getattr(policy, "model", None)  # spaces, for the agent checks
        self._setup(env, radius, prior, shield, shield_band, fallback, fallback_window, fallback_progress)

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = True):
        if episode_start is not None and bool(np.any(episode_start)):
            self._start()
        if self.fallen_back:  # the fallback flies the rest of the episode: the policy is not asked
            return self._act(observation, None), state
        action, state = self.policy.predict(
            observation, state=state, episode_start=episode_start, deterministic=deterministic
        )
        return self._act(observation, action), state


class HandoverConfig(NamedTuple):
    """What a ``PriorHandover`` entry of a zoo ``env_wrapper`` gives (its keyword arguments)."""

    radius: float
    prior: str
    shield: str | None = None
    shield_band: tuple[float, float] = DEFAULT_SHIELD_BAND
    fallback: str | None = None
    fallback_window: int = DEFAULT_FALLBACK_WINDOW
    fallback_progress: float = DEFAULT_FALLBACK_PROGRESS


def handover_config(env_wrapper: Any) -> HandoverConfig | None:
    """The :class:`HandoverConfig` that a zoo ``env_wrapper`` entry (a name, a ``{name: kwargs}`` dict or a
    list of them) gives :class:`PriorHandover` (its defaults where a key is missing, as the wrapper takes
    them), or None when it does not name it."""
    entries = env_wrapper if isinstance(env_wrapper, list) else [env_wrapper]
    for entry in entries:
        if entry == HANDOVER_PATH:
            return HandoverConfig(DEFAULT_HANDOVER_RADIUS, DEFAULT_PRIOR)
        if isinstance(entry, dict) and HANDOVER_PATH in entry:
            kwargs = entry[HANDOVER_PATH] or {}
            radius = _check_radius(kwargs.get("radius", DEFAULT_HANDOVER_RADIUS))
            shield, fallback = kwargs.get("shield"), kwargs.get("fallback")
            return HandoverConfig(
                radius,
                str(kwargs.get("prior", DEFAULT_PRIOR)),
                None if shield is None else str(shield),
                _check_band(kwargs.get("shield_band", DEFAULT_SHIELD_BAND)),
                None if fallback is None else str(fallback),
                *fallback_settings(fallback, kwargs.get("fallback_window"), kwargs.get("fallback_progress")),
            )
    return None
