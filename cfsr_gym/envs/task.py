"""The reach task: goal and obstacle sampling, segments, reward terms and success (panda-gym's Task role).

Reward (our choice; every term is reported as ``info["reward_<term>"]`` and they sum to the reward):

==============  =========================================================================
term            formula (per agent step)
==============  =========================================================================
distance        ``-w_distance * d``                      (d in m, after the step)
progress        ``w_progress * (d_prev - d)``
fuel            ``-w_fuel * fuel_step``                  (kg burnt in this step)
collision       ``-w_collision`` on a collision step, else 0
limits          ``-w_limits * n_violations``              (joints beyond ±170°, base attitude
                                                          beyond ±30°)
success         ``+w_success`` on the success step, else 0
==============  =========================================================================
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from cfsr_gym.collision import Obstacle, SphereObstacle
from cfsr_gym.envs.observation import SEGMENT_AVOID, SEGMENT_FREE, SEGMENT_SAFETY
from cfsr_gym.params import RobotParams, ScenarioParams, check_positive

#: The paper-scenario obstacle of ``CFSR/ReachObstacle-v0``: a 2 cm-radius sphere beside the straight
#: end-effector path from r_e(0) = [0.658, 0, 0.75] to r_ef = [0.5, 0, 0.5]. The straight path brings
#: link 5's surface to ~0.08 m of it (inside the 0.1 m keep-out zone), while the start (~0.155 m) and a
#: straight-in goal pose (~0.13 m) are outside it.
PAPER_OBSTACLE = SphereObstacle(center=(0.56, 0.14, 0.62), radius=0.02, name="obstacle0")


@dataclass(frozen=True)
class RewardWeights:
    """Weights of the reward terms (module docstring). Our choice."""

    distance: float = 1.0
    progress: float = 10.0
    fuel: float = 100.0
    collision: float = 50.0
    limits: float = 1.0
    success: float = 50.0

    def __post_init__(self) -> None:
        check_positive(self, *(f.name for f in fields(self)), allow_zero=True)


@dataclass(frozen=True)
class TaskConfig:
    """How episodes are drawn. ``randomize`` samples the grasp point on the target's +X face and the
    initial pose; ``n_obstacles`` spheres are sampled near the straight approach (``random_obstacles``)
    or the paper obstacle is used (``paper_obstacle``)."""

    randomize: bool = False
    paper_obstacle: bool = False
    random_obstacles: int = 0
    grasp_face_halfwidth: float = 0.15
    """Grasp points are sampled within ±this (m) of the face centre in Y and Z."""
    base_position_noise: float = 0.05
    """Initial base position perturbation, uniform per axis (m)."""
    base_attitude_noise: float = math.radians(3.0)
    """Initial base attitude perturbation, uniform per angle (rad)."""
    joint_noise: float = math.radians(5.0)
    """Initial joint perturbation, uniform per joint (rad)."""
    obstacle_radius: tuple[float, float] = (0.02, 0.05)
    """Range of sampled obstacle radii (m)."""

    def __post_init__(self) -> None:
        if self.random_obstacles < 0 or self.random_obstacles > 3:
            raise ValueError("TaskConfig.random_obstacles must be in 0..3 (the observation has 3 slots)")
        if self.paper_obstacle and self.random_obstacles:
            raise ValueError("choose either paper_obstacle or random_obstacles, not both")


@dataclass
class Episode:
    """One drawn task: initial configuration, grasp point, obstacles."""

    q0: np.ndarray
    grasp_point: np.ndarray
    obstacles: list[Obstacle]


def sample_episode(
    config: TaskConfig, scenario: ScenarioParams, robot: RobotParams, rng: np.random.Generator
) -> Episode:
    """Draw the grasp point and initial pose (before the collision-free check the env does)."""
    q0 = scenario.q0.copy()
    goal = np.array(scenario.grasp_point, dtype=float)
    if config.randomize:
        goal[1:] += rng.uniform(-config.grasp_face_halfwidth, config.grasp_face_halfwidth, 2)
        q0[:3] += goal - np.array(scenario.grasp_point)  # keep the same relative start
        q0[:3] += rng.uniform(-config.base_position_noise, config.base_position_noise, 3)
        q0[3:6] += rng.uniform(-config.base_attitude_noise, config.base_attitude_noise, 3)
        q0[6:] += rng.uniform(-config.joint_noise, config.joint_noise, 6)
    obstacles: list[Obstacle] = []
    if config.paper_obstacle:
        obstacles.append(PAPER_OBSTACLE)
    return Episode(q0=q0, grasp_point=goal, obstacles=obstacles)


def sample_obstacle(
    config: TaskConfig,
    start_ee: np.ndarray,
    goal: np.ndarray,
    rng: np.random.Generator,
    index: int,
    scenario: ScenarioParams | None = None,
) -> SphereObstacle:
    """A sphere beside the straight start-goal segment (between 30 % and 70 % of the way, 6–15 cm off).

    Redrawn (up to 100 times) until it lies wholly in front of the target's grasp face and its surface
    is at least ``d_critical + 5 cm`` from the grasp point, so the goal pose itself is outside the
    keep-out zone (the end-effector link has a 4 cm radius).
    """
    sc = scenario or ScenarioParams()
    e_p = np.asarray(sc.approach_direction, dtype=float)
    face = float(np.dot(goal, -e_p))  # the grasp face's coordinate along -e_p
    axis = goal - start_ee
    axis /= np.linalg.norm(axis)
    for _ in range(100):
        s = rng.uniform(0.3, 0.7)
        p = start_ee + s * (goal - start_ee)
        perp = rng.normal(size=3)
        perp -= perp.dot(axis) * axis
        perp /= np.linalg.norm(perp)
        radius = rng.uniform(*config.obstacle_radius)
        center = p + perp * (radius + rng.uniform(0.06, 0.15))
        in_front = float(np.dot(center, -e_p)) - radius > face + 0.02
        goal_clear = np.linalg.norm(center - goal) - radius >= sc.d_critical + 0.05
        if in_front and goal_clear:
            break
    return SphereObstacle(center=tuple(center), radius=float(radius), name=f"obstacle{index}")


def segment_of(d: float, obstacle_clearance: float, scenario: ScenarioParams) -> int:
    """Paper Table 1 segment: safety if d < d_safe, else collision avoidance if any body is within
    d_sphere of an obstacle, else obstacle-free.

    Safety first (our choice, shared by the env and the planner): the safety rows are what make the
    robot arrive slowly, and the planner keeps the keep-out rows active there while an obstacle is near.
    """
    if d < scenario.d_safe:
        return SEGMENT_SAFETY
    if obstacle_clearance < scenario.d_sphere:
        return SEGMENT_AVOID
    return SEGMENT_FREE


def limit_violations(q: np.ndarray, robot: RobotParams) -> int:
    """Number of joints beyond ±joint_limit plus base Euler angles beyond ±base_attitude_limit."""
    return int(np.sum(np.abs(q[6:]) > robot.joint_limit) + np.sum(np.abs(q[3:6]) > robot.base_attitude_limit))


def reward_terms(
    weights: RewardWeights,
    d_prev: float,
    d: float,
    fuel_step: float,
    collided: bool,
    n_limits: int,
    success: bool,
) -> dict[str, float]:
    """The reward terms of the module docstring (their sum is the reward)."""
    return {
        "distance": -weights.distance * d,
        "progress": weights.progress * (d_prev - d),
        "fuel": -weights.fuel * fuel_step,
        "collision": -weights.collision if collided else 0.0,
        "limits": -weights.limits * n_limits,
        "success": weights.success if success else 0.0,
    }


def success_mask(d, ee_speed, threshold: float, speed_threshold: float):
    """Vectorised success test (used by the env and by HER's ``compute_reward``)."""
    return (np.asarray(d) < threshold) & (np.asarray(ee_speed) < speed_threshold)
