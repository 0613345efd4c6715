"""The paper's NSGA-II trajectory generator (Seddaoui & Saaj, §2, Table 1) and its SB3-style agent.

* :mod:`planners.problem` — one agent step as a vectorised pymoo ``Problem`` (objectives, constraints,
  every interpretation of the paper).
* :mod:`planners.nsga2` — :class:`~planners.nsga2.NSGA2Planner` (``predict`` like an SB3 policy).
* :mod:`planners.config` — :class:`~planners.config.PlannerConfig`, its settings as one frozen value.
* :mod:`planners.ga` — NSGA-II's generation on arrays (pymoo's, bit for bit, without its objects).
* :mod:`planners.rollout` — a stand-in planning view and an ideal-tracking rollout (no env).
* :mod:`planners.run` — the ``cfsr-plan`` CLI (its figures: :mod:`cfsr_gym.figures`, the paper's Figs. 6–20).
"""

from planners.config import PlannerConfig
from planners.nsga2 import NSGA2Planner, PlannerState, StepDiagnostics

__all__ = ["NSGA2Planner", "PlannerConfig", "PlannerState", "StepDiagnostics"]
