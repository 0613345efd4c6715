"""What a planner may know of the env: :class:`PlanningView`
(:meth:`cfsr_gym.envs.cfsr_env.CFSREnv.planning_view` fills it each episode;
:func:`planners.rollout.make_view` builds one without an env)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from cfsr_gym.collision import CollisionScene
from cfsr_gym.dynamics import RobotModel
from cfsr_gym.envs.measure import Measurement, measure
from cfsr_gym.envs.observation import ObservationLayout
from cfsr_gym.params import RobotParams, ScenarioParams

#: The agent step (s): one action per 0.1 s, the paper's planning step.
AGENT_DT = 0.1


@dataclass
class PlanningView:
    """What a planner may know (design §8): the nominal model and the scene, never the hidden truth.

    :meth:`CFSREnv.planning_view` fills every field; the defaults serve views built without an env
    (:func:`planners.rollout.make_view`): no scene, no obstacles, the paper layout, the agent step, DT and
    the robot's joint velocity limits."""

    robot_params: RobotParams
    scenario: ScenarioParams
    nominal: RobotModel
    scene: CollisionScene | None = None
    obstacles: list = field(default_factory=list)
    layout: ObservationLayout = field(default_factory=ObservationLayout)
    agent_dt: float = AGENT_DT
    tracking: str = "DT"
    velocity_limits: np.ndarray | None = None

    def __post_init__(self) -> None:
        if self.velocity_limits is None:
            self.velocity_limits = self.robot_params.velocity_limits_for(self.nominal.n_joints)

    def measure(self, q: np.ndarray, v: np.ndarray, goal: np.ndarray | None = None) -> Measurement:
        """The derived state of the nominal model at ``(q, v)`` in the view's scene (the env's
        :func:`~cfsr_gym.envs.measure.measure` on the model a planner knows), towards ``goal`` (the
        scenario's grasp point by default). The approach distance is uncapped (the view knows no reward).
        It moves the scene's bodies to the new placements: measure a copy where they matter."""
        goal = np.asarray(self.scenario.grasp_point if goal is None else goal, dtype=float)
        return measure(self.nominal, self.scene, q, v, goal, self.scenario, d_cap=np.inf)


__all__ = ["AGENT_DT", "PlanningView"]
