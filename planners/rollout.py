"""A planning view and an ideal-tracking rollout without the env (for tests, benchmarks and quick studies).

:func:`make_view` builds the env's :class:`~cfsr_gym.envs.cfsr_env.PlanningView` (robot parameters, scenario,
nominal model, collision scene, obstacles, layout, agent dt, tracking, velocity limits).
:func:`kinematic_rollout` runs a planner on *perfect* tracking: the configuration advances by the total
commanded velocity times dt (plus the coupling velocity in DCT), so planner behaviour can be studied
apart from the controller and the dynamics.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from cfsr_gym.dynamics import RobotModel
from cfsr_gym.envs.cfsr_env import PlanningView
from cfsr_gym.envs.observation import ObservationLayout
from cfsr_gym.envs.task import approach_direction, approach_vector
from cfsr_gym.kinematics import BatchKinematics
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


def observation(
    view: PlanningView, kin: BatchKinematics, q: np.ndarray, qdot: np.ndarray, **extra
) -> np.ndarray:
    """Flat observation for (q, qdot) on the view's nominal model (clearance and fuel are placeholders)."""
    layout = view.layout
    goal = np.asarray(view.scenario.grasp_point, float)
    fk = kin.forward(q[None])
    ee = fk.ee_pos[0]
    jac = kin.ee_jacobian(q[None], fk)[0]
    obs_slots = np.zeros(4 * layout.max_obstacles)
    for i, o in enumerate(view.obstacles[: layout.max_obstacles]):
        c = getattr(o, "center", None)
        obs_slots[4 * i : 4 * i + 3] = c
        obs_slots[4 * i + 3] = getattr(o, "radius", 0.0)
    values = dict(
        q=q,
        qdot=qdot,
        ee_pos=ee,
        ee_vel=jac[:3] @ qdot,
        goal=goal,
        goal_vec=goal - ee,
        distance=np.linalg.norm(goal - ee),
        manipulability=kin.manipulability(q[None], fk)[0],
        clearance=np.ones(layout.n_bodies),
        self_clearance=np.ones(layout.n_arm_bodies),
        ee_clearance=1.0,
        approach_vec=(av := approach_vector(goal - ee, np.asarray(view.scenario.approach_direction, float))),
        approach_dir=approach_direction(av),
        obstacles=obs_slots,
        fuel=view.robot_params.fuel_mass,
        segment=0,
        last_action=np.zeros(layout.nq),
    )
    values.update(extra)
    return layout.encode(**values)


def kinematic_rollout(
    planner, view: PlanningView, n_steps: int = 600, success_d: float = 0.005
) -> dict[str, Any]:
    """Run ``planner`` on ideal tracking from the scenario's q0; stop at ``d < success_d``.

    Returns:
        dict with per-step arrays ``q``, ``d``, ``action``, ``segment``, ``time_s`` and ``success``,
        ``steps``, ``final_d``.
    """
    kin = BatchKinematics(view.nominal)
    q = view.scenario.q0_for(view.nominal.n_joints)
    qdot = np.zeros(kin.nq)
    vmax = np.asarray(view.velocity_limits)
    goal = np.asarray(view.scenario.grasp_point, float)
    log: dict[str, list] = {"q": [], "d": [], "action": [], "segment": [], "time_s": [], "n_gen": []}
    state = None
    success = False
    for t in range(n_steps):
        obs = observation(view, kin, q, qdot)
        t0 = time.perf_counter()
        a, state = planner.predict(obs, state=state, episode_start=(t == 0))
        log["time_s"].append(time.perf_counter() - t0)
        qdot = a.astype(float) * vmax
        v_tot = qdot.copy()
        if view.tracking == "DCT":
            v_tot[:6] += view.nominal.coupling_matrix(q) @ qdot[6:]
        q = q + v_tot * view.agent_dt
        d = float(np.linalg.norm(goal - kin.forward(q[None]).ee_pos[0]))
        log["q"].append(q.copy())
        log["d"].append(d)
        log["action"].append(a.copy())
        log["segment"].append(planner.last_info.segment)
        log["n_gen"].append(planner.last_info.n_gen)
        if d < success_d:
            success = True
            break
    out: dict[str, Any] = {k: np.asarray(v) for k, v in log.items()}
    out.update(success=success, steps=len(log["d"]), final_d=log["d"][-1])
    return out


__all__ = ["kinematic_rollout", "make_view", "observation"]
