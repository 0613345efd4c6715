"""The derived state of the robot at ``(q, v)``: :func:`measure` and its :class:`Measurement`.

Everything the observation, the reward, the success test and the info read besides ``q``, ``v``, the fuel
and the last action is derived from the state by one function, :func:`measure`: the end-effector position
and velocity, the manipulability, the collision report, the clearances to the obstacles, the target and
the robot itself, the distance and approach vector to the goal, and the segment of paper Table 1. The env
measures its plant in its collision scene after every step (:class:`~cfsr_gym.envs.cfsr_env.CFSREnv`),
the planner's view measures the nominal model in the view's scene
(:meth:`~cfsr_gym.envs.view.PlanningView.measure`, which the kinematic rollout of
:mod:`planners.rollout` observes through), and :func:`observation` turns a measurement into the flat
observation of :mod:`cfsr_gym.envs.observation` for both.

Two paths compute the kinematic part: the compiled step's ``kinematics(q, v)`` (EE frame, EE velocity,
manipulability and every body placement in one call, ``cfsr_gym/_ext/fastloop.cpp``) where the env has it,
Pinocchio from Python elsewhere; ``tests/test_fastpath.py`` checks that both measure the same state alike.
Units: m, m/s, world frame (design §2).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from cfsr_gym.collision import CollisionReport, CollisionScene
from cfsr_gym.dynamics import RobotModel, manipulability_of
from cfsr_gym.envs import task as task_mod
from cfsr_gym.envs.observation import ObservationLayout
from cfsr_gym.params import ScenarioParams

#: Clearances in the observation are capped here (m): beyond it, nothing is near.
CLEARANCE_CAP = 2.0


@dataclass(frozen=True, eq=False)
class Measurement:
    """The derived state at one ``(q, v)`` (see the module docstring); arrays are per collision body in
    the scene's body order unless stated.

    Without a collision scene (a planning view built with ``with_scene=False``) ``collision`` is None and
    every clearance is :data:`CLEARANCE_CAP`."""

    #: End-effector point r_e (m) and its velocity (m/s), world frame.
    ee: np.ndarray
    ee_vel: np.ndarray
    #: Manipulability M of paper eq. (3) (:func:`cfsr_gym.dynamics.manipulability_of`).
    manipulability: float
    #: The scene's collision report (None without a scene).
    collision: CollisionReport | None
    #: Surface distance of each body to the nearest obstacle (m; inf without obstacles).
    clearance_obstacles: np.ndarray
    #: Each body's clearance to the obstacles and the target, the EE body's target row exempt (m).
    clearance: np.ndarray
    #: Each body's distance to the other bodies it may collide with (m; inf where it has none).
    self_clearance: np.ndarray
    #: Surface distance of the EE body to the target (m; 0 at the grasp contact).
    ee_clearance: float
    #: Distance d = |r_ef - r_e| to the goal (m).
    d: float
    #: r_a - r_e to the approach aim point (:func:`cfsr_gym.envs.task.approach_vector`, m).
    approach_vec: np.ndarray
    #: |approach_vec| capped at the reward's d_cap (m): what the progress reward differences.
    d_approach: float
    #: Segment of paper Table 1 (:func:`cfsr_gym.envs.task.segment_of`).
    segment: int

    @property
    def min_clearance(self) -> float:
        """The smallest body clearance to obstacles and target (m)."""
        return float(self.clearance.min())

    @property
    def min_obstacle_clearance(self) -> float:
        """The smallest body clearance to the obstacles (m; inf without obstacles)."""
        return float(self.clearance_obstacles.min())

    @property
    def ee_speed(self) -> float:
        """|r_e_dot| (m/s)."""
        return math.sqrt(float(self.ee_vel @ self.ee_vel))  # np.linalg.norm's sqrt(dot) of one vector


def measure(
    model: RobotModel,
    scene: CollisionScene | None,
    q: np.ndarray,
    v: np.ndarray,
    goal: np.ndarray,
    scenario: ScenarioParams,
    d_cap: float,
    fast=None,
) -> Measurement:
    """Measure ``model`` at ``(q, v)`` in ``scene`` (updated to the new placements) towards ``goal``.

    Args:
        model: the robot whose kinematics are measured (its Pinocchio data is left at ``q``).
        scene: its collision scene (bodies, target, obstacles), or None for the kinematics alone.
        q, v: generalized coordinates and velocities (nq,).
        goal: the grasp point r_ef (m).
        scenario: gives the approach direction e_p and the segment distances.
        d_cap: the reward's cap on the approach distance (m).
        fast: the compiled loop (``ClosedLoop._fast``) whose ``kinematics(q, v)`` replaces the Python
            kinematics when its bodies are the scene's; None for the Python path.
    """
    model.forward(q)  # also keeps model.data current for body_placements() (render, snapshot)
    if fast is not None and scene is not None and scene.body_names == model.body_names:
        # the same EE frame, Jacobian and body placements in one compiled call (simulation.py)
        k = fast.kinematics(q, v)
        ee, ee_vel, manip = k[0:3], k[3:6], float(k[6])
        scene.update_array(k[7:].reshape(-1, 4, 4))
    else:
        ee = model.data.oMf[model.ee_frame].translation.copy()
        jac = model.ee_jacobian(q)
        ee_vel, manip = jac[:3] @ v, float(manipulability_of(jac))
        if scene is not None:
            scene.update(model.body_placements())
    if scene is None:
        n_bodies = len(model.body_names)
        collision, ee_clearance = None, CLEARANCE_CAP
        clearance_obstacles, clearance, self_clearance = (np.full(n_bodies, CLEARANCE_CAP) for _ in range(3))
    else:
        collision = scene.check()
        dist = scene.distances()
        clearance_obstacles = dist.clearance_to_obstacles
        target = dist.clearance_to_target  # (a copy)
        ee_clearance = CLEARANCE_CAP
        if dist.ee_row is not None:
            ee_clearance = float(target[dist.ee_row])
            target[dist.ee_row] = np.inf  # the EE approaches the target on purpose
        clearance = np.minimum(clearance_obstacles, target)
        self_clearance = scene.self_distances()
    goal_vec = goal - ee
    approach_vec = task_mod.approach_vector(goal_vec, np.asarray(scenario.approach_direction, float))
    d = math.sqrt(float(goal_vec @ goal_vec))  # np.linalg.norm's own sqrt(dot) for one vector
    has_obstacles = scene is not None and bool(scene.obstacle_names)
    obstacle_clear = float(clearance_obstacles.min()) if has_obstacles else np.inf
    return Measurement(
        ee=ee,
        ee_vel=ee_vel,
        manipulability=manip,
        collision=collision,
        clearance_obstacles=clearance_obstacles,
        clearance=clearance,
        self_clearance=self_clearance,
        ee_clearance=ee_clearance,
        d=d,
        approach_vec=approach_vec,
        d_approach=min(math.sqrt(float(approach_vec @ approach_vec)), d_cap),
        segment=task_mod.segment_of(d, obstacle_clear, scenario),
    )


def arm_rows(model: RobotModel) -> np.ndarray:
    """Rows of the arm bodies (every body but the base) in the scene's per-body arrays: the bodies whose
    self-clearance the observation holds."""
    return np.array([i for i, b in enumerate(model.body_names) if b != "base"], dtype=int)


def observation(
    layout: ObservationLayout,
    m: Measurement,
    q: np.ndarray,
    v: np.ndarray,
    goal: np.ndarray,
    obstacles: list,
    fuel: float,
    last_action: np.ndarray,
    rows: np.ndarray,
) -> np.ndarray:
    """The flat observation (float32, not yet clipped to the observation space) of state ``(q, v)`` with
    measurement ``m``: ``rows`` are :func:`arm_rows` of the robot, ``obstacles`` the task's obstacles
    (encoded into the slots), ``fuel`` the fuel remaining (kg)."""
    return layout.encode(
        q=q,
        qdot=v,
        ee_pos=m.ee,
        ee_vel=m.ee_vel,
        goal=goal,
        goal_vec=goal - m.ee,
        distance=m.d,
        manipulability=m.manipulability,
        clearance=np.minimum(m.clearance, CLEARANCE_CAP),
        self_clearance=np.minimum(m.self_clearance[rows], CLEARANCE_CAP),
        ee_clearance=min(m.ee_clearance, CLEARANCE_CAP),
        approach_vec=m.approach_vec,
        approach_dir=task_mod.approach_direction(m.approach_vec),
        obstacles=task_mod.encode_obstacle_slots(obstacles, layout.max_obstacles, layout.slot_width),
        fuel=fuel,
        segment=m.segment,
        last_action=last_action,
    )


__all__ = ["CLEARANCE_CAP", "Measurement", "arm_rows", "measure", "observation"]
