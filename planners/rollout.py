"""A planning view and an ideal-tracking rollout without the env (for tests, benchmarks and quick studies).

:func:`make_view` builds the env's :class:`~cfsr_gym.envs.view.PlanningView` (robot parameters, scenario,
nominal model, collision scene, obstacles, layout, agent dt, tracking, velocity limits).
:func:`kinematic_rollout` runs a planner on *perfect* tracking (:class:`IdealTrackingPlant`): the
configuration advances by the total commanded velocity times dt (plus the coupling velocity in DCT), so
planner behaviour can be studied apart from the controller and the dynamics; the episode runs through
:func:`cfsr_gym.episode.run_episode` like every other.
"""

from __future__ import annotations

import copy
import dataclasses
from typing import Any

import numpy as np

from cfsr_gym.dynamics import RobotModel
from cfsr_gym.envs.measure import arm_rows, observation
from cfsr_gym.envs.observation import ObservationLayout
from cfsr_gym.envs.view import PlanningView
from cfsr_gym.episode import Recorder, Step, run_episode
from cfsr_gym.params import RobotParams, ScenarioParams


def make_view(
    scenario: ScenarioParams | None = None,
    obstacles: list | tuple = (),
    tracking: str = "DT",
    with_scene: bool = True,
    urdf_path: str | None = None,
) -> PlanningView:
    """A planning view of the paper robot (or of the robot in ``urdf_path``) for ``scenario`` with optional
    obstacles (collision objects)."""
    params = RobotParams()
    sc = scenario or ScenarioParams()
    robot = RobotModel(params, urdf_path)
    scene = None
    if with_scene:
        from cfsr_gym.collision import CollisionScene

        scene = CollisionScene.from_robot(robot, sc, list(obstacles))
    layout = ObservationLayout.for_robot(robot)
    return PlanningView(params, sc, robot, scene, list(obstacles), layout=layout, tracking=tracking)


class IdealTrackingPlant:
    """A plant that tracks the commanded velocity perfectly, behind the env's ``reset``/``step``.

    A step advances the configuration by the total commanded velocity (``action * velocity_limits``, plus
    the coupling velocity ``J_coup(q) qdot_m`` of the base in DCT) times the agent dt; the observation is the
    env's (:func:`cfsr_gym.envs.measure.observation`) of the view's measurement of the nominal model
    (:meth:`PlanningView.measure`, in a copy of the view's scene), with the fuel left at the tank's; the
    episode terminates when ``d < success_d``.
    """

    def __init__(self, view: PlanningView, success_d: float = 0.005) -> None:
        # the plant's own model and scene: measuring moves them, the planner's view keeps its own
        self.view = dataclasses.replace(view, nominal=view.nominal.copy(), scene=copy.deepcopy(view.scene))
        self.success_d = success_d
        self.vmax = np.asarray(view.velocity_limits)
        self.goal = np.asarray(view.scenario.grasp_point, float)
        self.rows = arm_rows(view.nominal)

    def _observe(self) -> np.ndarray:
        self.measurement = m = self.view.measure(self.q, self.qdot, self.goal)
        view = self.view
        fuel = view.robot_params.fuel_mass
        return observation(
            view.layout, m, self.q, self.qdot, self.goal, view.obstacles, fuel, self.a, self.rows
        )

    def reset(self, seed: int | None = None) -> tuple[np.ndarray, dict]:
        self.q = self.view.scenario.q0_for(self.view.nominal.n_joints)
        self.qdot = np.zeros(self.view.nominal.nq)
        self.a = np.zeros(self.view.nominal.nq)
        return self._observe(), {}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        self.a = np.asarray(action, dtype=float)
        self.qdot = self.a * self.vmax
        v_tot = self.qdot.copy()
        if self.view.tracking == "DCT":
            v_tot[:6] += self.view.nominal.coupling_matrix(self.q) @ self.qdot[6:]
        self.q = self.q + v_tot * self.view.agent_dt
        obs = self._observe()
        d = self.measurement.d
        return obs, 0.0, d < self.success_d, False, {"d": d}


class _RolloutRecorder(Recorder):
    def __init__(self, planner) -> None:
        self.planner = planner
        self.log: dict[str, list] = {"q": [], "d": [], "action": [], "segment": [], "time_s": [], "n_gen": []}

    def on_step(self, plant: IdealTrackingPlant, step: Step) -> None:
        log = self.log
        log["time_s"].append(step.compute_s)
        log["q"].append(plant.q.copy())
        log["d"].append(step.info["d"])
        log["action"].append(step.action.copy())
        log["segment"].append(self.planner.last_info.segment)
        log["n_gen"].append(self.planner.last_info.n_gen)


def kinematic_rollout(
    planner, view: PlanningView, n_steps: int = 600, success_d: float = 0.005
) -> dict[str, Any]:
    """Run ``planner`` on ideal tracking (:class:`IdealTrackingPlant`) from the scenario's q0; stop at
    ``d < success_d`` or after ``n_steps``.

    Not a second episode loop: the episode runs through the project's one loop
    (:func:`cfsr_gym.episode.run_episode`), on a plant without controller and dynamics instead of the env,
    so planner behaviour can be studied apart from them.

    Returns:
        dict with per-step arrays ``q``, ``d``, ``action``, ``segment``, ``time_s`` (``predict`` wall time),
        ``n_gen`` and ``success``, ``steps``, ``final_d``.
    """
    rec = _RolloutRecorder(planner)
    ep = run_episode(
        IdealTrackingPlant(view, success_d), planner, seed=None, max_steps=n_steps, recorders=[rec]
    )
    log = rec.log
    out: dict[str, Any] = {k: np.asarray(v) for k, v in log.items()}
    out.update(success=ep.terminated, steps=len(log["d"]), final_d=log["d"][-1])
    return out


__all__ = ["IdealTrackingPlant", "kinematic_rollout", "make_view"]
