"""The planner's settings as one frozen value: :class:`PlannerConfig` (``NSGA2Planner(env, config=...)``).

``PlannerConfig()`` is the default planner (the paper's formulation with our additions, planners/nsga2.py
module docstring); :meth:`PlannerConfig.paper` the paper's formulation alone (:data:`PAPER_PRESET`). Every
value is checked when the config is made, so a bad setting fails before any episode runs.
"""

from __future__ import annotations

import dataclasses
import warnings
from dataclasses import dataclass
from typing import Any

import numpy as np

from cfsr_gym.simulation import TRACKING_MODES
from planners.ga import PYMOO_VERSIONS
from planners.problem import DISTANCE_MODES

SELECTIONS = ("weighted_sum", "asf")
#: What ``preset="paper"`` switches off: every addition of ours to the paper's formulation (module
#: docstring), leaving f1-f6 with the paper's weights, Table 1's constraint rows (design §8's readings)
#: and plain exponential smoothing. Solver details (warm start, early stop) stay: they change how
#: well each step's problem is solved, not which problem.
PAPER_PRESET: dict[str, Any] = {
    "fuel_weight": 0.0,
    "align_funnel": None,
    "safety_rate": None,
    "prefer_progress": False,
    "limit_rows": False,
    "tool_clearance": False,
    "safety_keepout": False,
    "smoothing_fallback": False,
    "dct_base_cap": None,
    "dct_ceiling_floor": 0.0,
    "keepout_margin": 0.0,
    "detour": False,
    "keepout_brake": None,
    "target_rows": False,
    "target_route": False,
}
PRESETS = ("default", "paper")

#: NSGA-II implementations the planner runs (``engine``).
ENGINES = ("array", "pymoo")


def _checked_engine(engine: str) -> str:
    """``engine``, or ``"pymoo"`` (with one warning) where the array loop was not checked on this pymoo."""
    import pymoo

    if engine == "array" and pymoo.__version__ not in PYMOO_VERSIONS:
        if not _ENGINE_WARNED:
            warnings.warn(
                f"planners.ga.ArrayNSGA2 was checked against pymoo {', '.join(PYMOO_VERSIONS)}, not "
                f"{pymoo.__version__}: the planner runs pymoo's own NSGA2 loop (slower, same algorithm)",
                stacklevel=4,
            )
            _ENGINE_WARNED.append(True)
        return "pymoo"
    return engine


_ENGINE_WARNED: list[bool] = []


#: The type every numeric, boolean and tuple setting is held as (None stays None where allowed).
_TYPES: dict[str, Any] = {
    **dict.fromkeys(("pop_size", "n_gen", "seed", "min_gen", "patience"), int),
    **dict.fromkeys(
        (
            "smoothing",
            "f1_tol",
            "random_fraction",
            "ceiling_floor",
            "dct_base_cap",
            "dct_ceiling_floor",
            "keepout_margin",
            "keepout_brake",
            "fuel_weight",
            "avoid_progress",
            "detour_pad",
            "target_margin",
        ),
        float,
    ),  # fmt: skip
    **dict.fromkeys(
        (
            "warm_start",
            "avoid_obstacles",
            "prefer_progress",
            "limit_rows",
            "tool_clearance",
            "safety_keepout",
            "smoothing_fallback",
            "detour",
            "target_rows",
            "target_route",
        ),
        bool,
    ),  # fmt: skip
    "fuel_modes": tuple,
}


@dataclass(frozen=True)
class PlannerConfig:
    """Every setting of :class:`planners.nsga2.NSGA2Planner`.

    Args:
        pop_size: NSGA-II population.
        n_gen: most generations per agent step.
        weights: objective weights f1..f6; default the scenario's (paper: 0.3, 0.2, 0.1, 0.1, 0.1, 0.2).
        seed: base seed (same seed + same observations -> same actions).
        distance_mode: ``"mesh"`` (FCL scene, default), ``"com"`` (paper's CoM-to-centre) or ``"capsule"``.
        tracking: ``"DT"`` / ``"DCT"``; default the view's.
        smoothing: exponential-smoothing factor alpha in (0, 1].
        selection: ``"weighted_sum"`` or ``"asf"``.
        warm_start: seed each step from the previous Pareto set.
        min_gen, patience, f1_tol: early stop (see module docstring); ``patience=0`` disables it.
        random_fraction: share of uniform samples in a warm-started population.
        ceiling_floor: safety-ceiling floor as a fraction of the velocity limits (0 = design §8's ceiling).
        dct_base_cap: DCT only: the thrust-driven base command stays within this fraction of the base
            velocity limits (the base moves by the coupling, module docstring); None = no cap.
        dct_ceiling_floor: DCT only: the arm's safety ceiling never falls below this fraction of the joint
            velocity limits (plus eps2), so the arm can finish the approach the base no longer makes.
        keepout_brake: deceleration (m/s^2) assumed towards an obstacle: the keep-out rows also keep the
            closing speed's stopping distance free (module docstring); None = off.
        keepout_margin: the keep-out rows (10) hold ``d_ob >= d_critical + keepout_margin`` (m) at the
            first-order prediction, so that the tracked motion, which lands a few mm off it, stays out.
        safety_rate: per-step rate bound kept in the safety segment: ``"auto"`` (eps1 for r_T_dot, eps2
            for the rest), None (none, as Table 1), a number or nq = 6 + n numbers (m/s, rad/s per step).
        fuel_weight: weight of f7 (fuel of the base-command change) in the choice; 0 disables f7.
        fuel_modes: tracking modes in which f7 is used.
        avoid_obstacles: False ignores obstacles (no f6, no keep-out rows, never collision-avoidance):
            the ablation of paper Figs. 18-19.
        align_funnel: ``(d_funnel, tilt_near, tilt_far, cone_near)`` (m, rad) of the approach funnel, or
            None.
        prefer_progress: in collision avoidance, choose among the candidates that decrease d (addition).
        avoid_progress: ... and, with two or more obstacles within d_sphere, among those that make at least
            this fraction of the largest feasible decrease of f1 (0 keeps every one that decreases it).
        limit_rows, tool_clearance, safety_keepout: constraint rows of ours
            (:class:`~planners.problem.StepEvaluator`).
        smoothing_fallback: blend towards the selection where the smoothed command breaks a row
            (addition; False sends the smoothed command as it is).
        detour: f1 is the path length round the inflated keep-out spheres (addition, module docstring).
        detour_pad: extra inflation (m) of those spheres beyond d_critical + keepout_margin + EE radius.
        preset: ``"default"`` (with our additions) or ``"paper"`` (:data:`PAPER_PRESET`: exactly f1-f6
            and Table 1). With ``"paper"`` an addition's argument must be left at its default or
            given its paper value; anything else raises ``ValueError``.
        engine: ``"array"`` (default): pymoo's NSGA-II generation run on arrays
            (:class:`planners.ga.ArrayNSGA2`, the same populations bit for bit, without pymoo's
            per-individual objects); ``"pymoo"``: ``pymoo.algorithms.moo.nsga2.NSGA2`` itself, the
            reference. With a pymoo release the array loop was not checked against, ``"array"`` warns
            once and runs pymoo's.
    """

    pop_size: int = 40
    n_gen: int = 10
    weights: tuple[float, ...] | None = None
    seed: int = 0
    distance_mode: str = "mesh"
    tracking: str | None = None
    smoothing: float = 0.3
    selection: str = "weighted_sum"
    warm_start: bool = True
    min_gen: int = 2
    patience: int = 2
    f1_tol: float = 1e-6
    random_fraction: float = 0.25
    ceiling_floor: float = 0.0
    dct_base_cap: float | None = 0.001
    dct_ceiling_floor: float = 0.3
    keepout_margin: float = 0.003
    keepout_brake: float | None = 0.01
    safety_rate: str | float | np.ndarray | None = "auto"
    fuel_weight: float = 0.1
    fuel_modes: tuple[str, ...] = ("DT", "DCT")
    avoid_obstacles: bool = True
    align_funnel: tuple[float, float, float, float] | None = (
        0.3,
        np.radians(15.0),
        np.radians(15.0),
        np.radians(30.0),
    )
    prefer_progress: bool = True
    avoid_progress: float = 0.75
    limit_rows: bool = True
    tool_clearance: bool = True
    safety_keepout: bool = True
    smoothing_fallback: bool = True
    detour: bool = True
    detour_pad: float = 0.0
    target_rows: bool = True
    target_route: bool = True
    target_margin: float = 0.01
    preset: str = "default"
    engine: str = "array"

    def __post_init__(self) -> None:
        # one type per setting (numbers given as strings by a CLI, numpy scalars, lists), before the checks
        for name, kind in _TYPES.items():
            value = getattr(self, name)
            if value is not None:
                object.__setattr__(self, name, kind(value))
        if self.preset not in PRESETS:
            raise ValueError(f"preset must be one of {PRESETS}, got {self.preset!r}")
        if self.engine not in ENGINES:
            raise ValueError(f"engine must be one of {ENGINES}, got {self.engine!r}")
        if self.distance_mode not in DISTANCE_MODES:
            raise ValueError(f"distance_mode must be one of {DISTANCE_MODES}, got {self.distance_mode!r}")
        if self.tracking is not None and self.tracking not in TRACKING_MODES:
            raise ValueError(f"tracking must be one of {TRACKING_MODES}, got {self.tracking!r}")
        if self.selection not in SELECTIONS:
            raise ValueError(f"selection must be one of {SELECTIONS}, got {self.selection!r}")
        if not 0 < self.smoothing <= 1:
            raise ValueError(f"smoothing (alpha) must lie in (0, 1], got {self.smoothing}")
        if self.pop_size < 4 or self.n_gen < 1:
            raise ValueError(f"need pop_size >= 4 and n_gen >= 1, got {self.pop_size}, {self.n_gen}")
        if self.weights is not None and len(self.weights) != 6:
            raise ValueError(f"weights must have 6 entries (f1..f6), got {len(self.weights)}")
        if not 0.0 <= float(self.avoid_progress) <= 1.0:
            raise ValueError(f"avoid_progress must lie in [0, 1], got {self.avoid_progress}")
        if self.preset == "paper":
            self._apply_paper_preset()

    def _apply_paper_preset(self) -> None:
        """Switch every addition of :data:`PAPER_PRESET` off; one given a non-default, non-paper value
        contradicts the preset (ValueError)."""
        defaults = {f.name: f.default for f in dataclasses.fields(self)}
        for name, paper_value in PAPER_PRESET.items():
            value, default = getattr(self, name), defaults[name]
            is_default = value is default or (
                value is not None and default is not None and np.array_equal(value, default)
            )
            if not (is_default or value is paper_value or value == paper_value):
                raise ValueError(
                    f"preset='paper' has no {name} (the paper's value is {paper_value!r}, got {value!r});"
                    " drop the argument or use preset='default'"
                )
            object.__setattr__(self, name, paper_value)

    @classmethod
    def paper(cls, **settings: Any) -> PlannerConfig:
        """The paper's formulation alone (f1-f6 with its weights, Table 1's rows, plain smoothing), with
        solver settings (``pop_size``, ``n_gen``, ``seed``, ...) as given."""
        return cls(preset="paper", **settings)

    def replace(self, **settings: Any) -> PlannerConfig:
        """A copy with ``settings`` changed (checked as a new config)."""
        return dataclasses.replace(self, **settings)


__all__ = ["ENGINES", "PAPER_PRESET", "PRESETS", "SELECTIONS", "PlannerConfig"]
