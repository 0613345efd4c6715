"""The reach task as one object: :class:`Task` owns sampling, reward and success.

The env (:class:`~cfsr_gym.envs.cfsr_env.CFSREnv`) is the robot: its closed loop, its measurement and its
spaces. What it is asked to do is its :class:`Task`, after panda-gym's robot/task split:

* **sampling** (:meth:`Task.draw`): a start and a grasp point (:func:`~cfsr_gym.envs.task.sample_episode`),
  then the task family's obstacles (clutter, blocking, random spheres), redrawn until the start and the
  grasp posture keep out of every keep-out zone (rejection sampling; the grasp posture is the
  configuration nearest the start with the EE on the grasp point along e_p, by damped IK,
  :meth:`~cfsr_gym.kinematics.BatchKinematics.grasp_posture`), with the collision scene of the drawn task;
* **reward** (:meth:`Task.reward_terms`, the terms of :mod:`cfsr_gym.envs.task`), and the goal terms and
  vectorised reward of the goal-conditioned env and HER (:meth:`Task.goal_terms`, :meth:`Task.goal_reward`);
* **success** (:meth:`Task.success`): within ``success_threshold`` of the goal and slower than
  ``success_speed``; and the episode's step limit (:meth:`Task.episode_limit`).

The pure building blocks (reward terms, obstacle samplers, the task configuration) stay in
:mod:`cfsr_gym.envs.task`; this module puts them together on one robot.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from cfsr_gym.collision import CollisionScene, Obstacle, adjacent_body_pairs, default_target, mesh_target
from cfsr_gym.dynamics import RobotModel
from cfsr_gym.envs import task as task_mod
from cfsr_gym.envs.measure import Measurement, measure
from cfsr_gym.kinematics import BatchKinematics, primitive_distances
from cfsr_gym.params import ScenarioParams, replace_checked

#: Random starts keep every body at least d_critical + this from every obstacle (m).
START_MARGIN = 0.03
#: Obstacle draws per sampled start before a new start is drawn (:meth:`Task.draw`).
OBSTACLE_REDRAWS = 20
#: Tasks drawn per reset before it gives up with a ValueError (each with its obstacle redraws).
TASK_DRAWS = 200


@dataclass
class Draw:
    """One drawn task, checked: start ``q0``, grasp point, every obstacle (the user's first), the collision
    scene of target and obstacles, and the scenario with this grasp point."""

    q0: np.ndarray
    goal: np.ndarray
    obstacles: list[Obstacle]
    scene: CollisionScene
    scenario: ScenarioParams


class Task:
    """The reach task on one robot (see the module docstring).

    Args:
        plant: the robot (its kinematics, bodies and collision shapes).
        scenario: the scenario (start, grasp point, approach direction e_p, segment distances).
        config: the task generator's knobs (:class:`~cfsr_gym.envs.task.TaskConfig`).
        weights: the reward weights (:class:`~cfsr_gym.envs.task.RewardWeights`).
        success_threshold: success distance (m).
        success_speed: success EE speed ceiling (m/s).
        user_obstacles: obstacles of every episode (before the sampled ones).
        target_mesh: the target's mesh (None: the scenario's cube).
        primitive_objects: keep primitive target and obstacles exact in the scene (False: tessellate).
    """

    def __init__(
        self,
        plant: RobotModel,
        scenario: ScenarioParams,
        config: task_mod.TaskConfig,
        weights: task_mod.RewardWeights,
        success_threshold: float,
        success_speed: float,
        user_obstacles: list[Obstacle] | tuple[Obstacle, ...] = (),
        target_mesh=None,
        primitive_objects: bool = True,
    ) -> None:
        self.plant, self.scenario, self.config, self.weights = plant, scenario, config, weights
        self.success_threshold, self.success_speed = float(success_threshold), float(success_speed)
        self.user_obstacles = list(user_obstacles)
        self.target_mesh, self.primitive_objects = target_mesh, bool(primitive_objects)
        self.e_p = np.asarray(scenario.approach_direction, dtype=float)
        self._adjacent = adjacent_body_pairs(plant)
        self._kin: BatchKinematics | None = None
        self._posture: tuple[bytes, np.ndarray] | None = None

    # ------------------------------------------------------------------------------------ scene
    def scene_for(self, goal: np.ndarray, obstacles: list[Obstacle]) -> CollisionScene:
        """The collision scene of the robot, the target (grasp point ``goal``) and ``obstacles``."""
        sc = self.scenario
        target = mesh_target(self.target_mesh, sc.target_center) if self.target_mesh is not None else None
        return CollisionScene(
            self.plant.body_shapes,
            target if target is not None else default_target(sc),
            obstacles,
            excluded_pairs=self._adjacent,
            ee_body=self.plant.ee_body,
            tool_bodies=self.plant.tool_bodies,
            grasp_point=tuple(goal),
            margin=float(sc.d_sphere),
            primitive_objects=self.primitive_objects,
        )

    def kinematics(self) -> BatchKinematics:
        """Batched kinematics of the robot (built on first use)."""
        if self._kin is None:
            self._kin = BatchKinematics(self.plant)
        return self._kin

    # ------------------------------------------------------------------------------------ sampling
    @property
    def samples_obstacles(self) -> bool:
        """Whether the family draws obstacles of its own (clutter, blocking or random spheres)."""
        cfg = self.config
        return bool(cfg.random_obstacles or cfg.blocked_obstacles or cfg.clutter_obstacles[1])

    def draw(self, rng: np.random.Generator, fast=None, seed: int | None = None) -> Draw:
        """Draw a feasible task with ``rng``: up to :data:`TASK_DRAWS` starts, each with up to
        :data:`OBSTACLE_REDRAWS` obstacle draws (see the module docstring). ``fast`` is the compiled loop
        the start is measured with (as the env measures it); ``seed`` names the reset in the error raised
        when no draw is feasible."""
        cfg = self.config
        for _attempt in range(TASK_DRAWS):
            ep = task_mod.sample_episode(cfg, self.scenario, rng, n_joints=self.plant.n_joints)
            got = self._with_obstacles(ep, rng, fast)
            if got is not None:
                return got
        raise ValueError(
            f"reset(seed={seed}): no feasible task in {TASK_DRAWS} draws (each with {OBSTACLE_REDRAWS} "
            f"obstacle redraws) under {cfg}: every start or grasp posture came within d_critical + "
            f"{START_MARGIN} m of an obstacle or collided. Make the obstacles fewer or smaller "
            "(random_obstacles, obstacle_radius), or the start ranges narrower (base_position_noise, "
            "base_attitude_noise, joint_noise)."
        )

    def _with_obstacles(self, ep: task_mod.Episode, rng: np.random.Generator, fast) -> Draw | None:
        """``ep`` with the user's obstacles and freshly sampled ones, the sampled ones redrawn up to
        OBSTACLE_REDRAWS times until the start and the grasp posture keep out of their keep-out zones;
        None if no draw does (the caller draws a new episode)."""
        cfg, sc0 = self.config, self.scenario
        start_ee = self.plant.ee_position(ep.q0)
        for _redraw in range(OBSTACLE_REDRAWS if self.samples_obstacles else 1):
            obstacles = list(self.user_obstacles) + ep.obstacles
            if cfg.clutter_obstacles[1]:
                clutter = task_mod.sample_clutter(cfg, start_ee, ep.grasp_point, rng, len(obstacles), sc0)
                if clutter is None:
                    return None  # no clutter set for this start: draw another task
                if not self._spheres_clear(ep, clutter):
                    continue  # cheap bound first: most crowded draws fail here, before a scene is built
                obstacles += clutter
            if cfg.blocked_obstacles:
                blocking = task_mod.sample_blocking_obstacles(
                    cfg, start_ee, ep.grasp_point, rng, len(obstacles), sc0
                )
                if blocking is None:
                    return None  # no blocking set with a witness for this start: draw another task
                obstacles += blocking
            if cfg.random_obstacles:
                sampled = [
                    task_mod.sample_obstacle(cfg, start_ee, ep.grasp_point, rng, len(obstacles) + k, sc0)
                    for k in range(cfg.random_obstacles)
                ]
                if any(o is None for o in sampled):
                    return None  # 100 draws found no sphere beside this approach: draw another task
                if not self._spheres_clear(ep, sampled):
                    continue
                obstacles += sampled
            draw = self._checked(ep, obstacles, fast)
            if draw is not None:
                return draw
        return None

    def _checked(self, ep: task_mod.Episode, obstacles: list[Obstacle], fast) -> Draw | None:
        """The draw of ``ep`` with ``obstacles`` if its start passes the checks (a fixed task's colliding
        start is a ValueError), else None."""
        cfg = self.config
        goal = np.asarray(ep.grasp_point, dtype=float)
        scene = self.scene_for(goal, obstacles)
        scenario = replace_checked(self.scenario, grasp_point=tuple(float(x) for x in goal))
        m = measure(
            self.plant, scene, ep.q0, np.zeros(self.plant.nq), goal, scenario, self.weights.d_cap, fast
        )
        draw = Draw(ep.q0, goal, obstacles, scene, scenario)
        if not (cfg.randomize or cfg.random_obstacles):
            if m.collision.is_collision:
                raise ValueError(
                    f"the start configuration is in collision ({m.collision.pairs}); move the "
                    "obstacles or the target away from the robot"
                )
            return draw
        return draw if self._start_ok(draw, m) else None

    def _spheres_clear(self, ep: task_mod.Episode, spheres: list) -> bool:
        """Cheap pre-check of sampled obstacles (before a collision scene is built for them): every body's
        capsule (a bound on its cylinder) keeps ``d_critical + START_MARGIN`` from their bounding spheres
        (the spheres themselves for sphere obstacles) at the start and in the grasp posture
        (:meth:`goal_pose_clearance` then checks the exact geometry)."""
        q_goal = self.grasp_posture(ep.q0, ep.grasp_point)
        if not np.all(np.isfinite(q_goal)):
            return False
        bounds = [o.bounding_sphere() for o in spheres]
        centers = np.array([c for c, _ in bounds], dtype=float)
        radii = np.array([r for _, r in bounds], dtype=float)
        fk = self.kinematics().forward(np.stack([ep.q0, q_goal]))
        dist = primitive_distances(fk, self.plant.body_shapes, centers, radii, self.plant.body_names)
        return bool(dist.min() >= self.scenario.d_critical + START_MARGIN)

    def _start_ok(self, draw: Draw, m: Measurement) -> bool:
        if m.collision.is_collision:
            return False
        # Every body starts outside the keep-out zone with a 3 cm margin (the warning zone is allowed).
        limit = draw.scenario.d_critical + START_MARGIN
        if draw.obstacles and m.min_obstacle_clearance < limit:
            return False
        if self.samples_obstacles and self.goal_pose_clearance(draw.q0, draw.goal, draw.scene) < limit:
            return False
        # A randomised task on a target mesh (the client): the grasp posture must keep the arm off the
        # target's other parts (its array wing), START_MARGIN away, the end effector aside.
        on_mesh = self.config.randomize and self.target_mesh is not None
        return not (
            on_mesh and self.goal_pose_target_clearance(draw.q0, draw.goal, draw.scene) < START_MARGIN
        )

    def grasp_posture(self, q0: np.ndarray, goal: np.ndarray) -> np.ndarray:
        """The grasp posture for start ``q0`` and grasp point ``goal``: the configuration nearest the start
        that puts the EE on the grasp point with its link along e_p
        (:meth:`~cfsr_gym.kinematics.BatchKinematics.grasp_posture`); NaN where there is none. The last
        one is kept, so the checks of one draw solve it once."""
        key = np.concatenate([q0, goal]).tobytes()
        if self._posture is None or self._posture[0] != key:
            q_goal = self.kinematics().grasp_posture(q0, goal, self.e_p)
            self._posture = (key, np.full(self.plant.nq, np.nan) if q_goal is None else q_goal)
        return self._posture[1]

    def goal_pose_clearance(self, q0: np.ndarray, goal: np.ndarray, scene: CollisionScene) -> float:
        """Obstacle clearance (m) of the robot in the grasp posture of start ``q0`` in ``scene``; -inf where
        there is none. A sampled obstacle closer than the keep-out zone to that posture makes a task no
        planner can finish without breaching it (the arm trails 0.5 m behind the EE)."""
        q_goal = self.grasp_posture(q0, goal)
        if not np.all(np.isfinite(q_goal)):
            return -math.inf
        placements = self.kinematics().forward(q_goal[None]).body_placements
        return float(np.min(scene.obstacle_distances_batch(placements)))

    def goal_pose_target_clearance(self, q0: np.ndarray, goal: np.ndarray, scene: CollisionScene) -> float:
        """Smallest distance (m) from a body other than the end effector to the target in the grasp posture
        of start ``q0``; -inf where there is none."""
        q_goal = self.grasp_posture(q0, goal)
        if not np.all(np.isfinite(q_goal)):
            return -math.inf
        placements = self.kinematics().forward(q_goal[None]).body_placements
        dist = scene.obstacle_distances_batch(placements, include_target=True)[0, :, 0]
        others = [i for i, n in enumerate(scene.body_names) if n != self.plant.ee_body]
        return float(dist[others].min())

    def episode_limit(self, d0: float) -> int | None:
        """Agent steps of an episode starting ``d0`` (m) from the goal: the families with wider starts get
        time in proportion (:func:`~cfsr_gym.envs.task.episode_limit`); None (the registration's limit)
        for the others."""
        return task_mod.episode_limit(d0) if self.config.start_offset[1] > 0 else None

    # ------------------------------------------------------------------------------------ success, reward
    def success(self, m: Measurement) -> bool:
        """Within ``success_threshold`` of the goal, slower than ``success_speed`` (collisions aside)."""
        return bool(task_mod.success_mask(m.d, m.ee_speed, self.success_threshold, self.success_speed))

    def reward_terms(
        self,
        m: Measurement | None,
        d_prev: float,
        fuel_step: float,
        failed: bool,
        success: bool,
        n_limits: int,
        action: np.ndarray,
        action_change: np.ndarray,
    ) -> dict[str, float]:
        """One step's reward terms (:func:`~cfsr_gym.envs.task.reward_terms`) at measurement ``m`` (None for
        a diverged state, which scores like a collision at the capped distance); ``d_prev`` is the
        previous approach distance, ``failed`` a collision, divergence or singularity."""
        w = self.weights
        finite = m is not None
        keepout = (
            task_mod.keepout_proximity(m.clearance_obstacles, self.scenario.d_critical) if finite else 1.0
        )
        return task_mod.reward_terms(
            w,
            d_prev,
            m.d_approach if finite else w.d_cap,
            fuel_step,
            failed,
            n_limits,
            success,
            task_mod.self_proximity(m.self_clearance, w.self_margin) if finite else 1.0,
            action[6:],
            d_goal=m.d if finite else w.d_cap,
            action_change=action_change,
            keepout=keepout,
        )

    def goal_terms(self, goal_vec: np.ndarray) -> dict:
        """The goal-dependent reward terms for ``goal_vec`` = desired - achieved (vectorised)."""
        return task_mod.goal_terms(self.weights, goal_vec, self.e_p, self.success_threshold)

    def goal_reward(self, achieved_goal, desired_goal, info) -> np.ndarray:
        """Vectorised reward for (relabelled) goals: the goal-dependent terms recomputed, the others
        (:data:`~cfsr_gym.envs.task.GOAL_FREE_TERMS`) taken from ``info`` (a dict or a sequence of dicts)."""
        goal_vec = np.asarray(desired_goal, float) - np.asarray(achieved_goal, float)
        d = np.linalg.norm(goal_vec, axis=-1)
        goal = self.goal_terms(goal_vec)
        reward = goal["distance"] + goal["precision"] + goal["success"]
        if info is not None:
            infos = [info] if isinstance(info, dict) else list(info)
            other = np.array(
                [sum(i.get(f"reward_{k}", 0.0) for k in task_mod.GOAL_FREE_TERMS) for i in infos]
            )
            reward = reward + (other[0] if isinstance(info, dict) else other.reshape(np.shape(d)))
        return reward


__all__ = ["OBSTACLE_REDRAWS", "START_MARGIN", "TASK_DRAWS", "Draw", "Task"]
