"""Gymnasium environments of cfsr-gym; ids are registered by ``import cfsr_gym``."""

from __future__ import annotations

from gymnasium.envs.registration import register, registry

from cfsr_gym.envs.task import MAX_TASK_STEPS

#: Episode limit (agent steps of 0.1 s): 60 s of simulated time.
MAX_EPISODE_STEPS = 600

#: The paper's accuracy nu (m): its scenarios ask it (the random tasks ask the env's 5 mm).
PAPER_NU = 0.001

ENV_IDS: dict[str, dict] = {
    "CFSR/Reach-v0": {"success_threshold": PAPER_NU},
    "CFSR/ReachObstacle-v0": {"paper_obstacle": True, "success_threshold": PAPER_NU},
    "CFSR/RandomReach-v0": {"randomize": True},
    "CFSR/RandomReachObstacle-v0": {"randomize": True, "random_obstacles": 1},
    # the paper's start, the client of cfsr_gym.client: a straight approach clips its array wing
    "CFSR/ReachClient-v0": {"target_mesh": "cfsr_gym:client", "success_threshold": PAPER_NU},
    # one or two spheres/boxes across the straight approach, starts up to ~1 m away and +-20 deg off
    "CFSR/ReachBlocked-v0": {
        "randomize": True,
        "blocked_obstacles": 2,
        "start_offset": (0.2, 0.6),
        "base_attitude_noise": 0.3490658503988659,  # 20 degrees
    },
    # the client with the grasp point drawn under its array wing, clear of the docking ring, and starts
    # as wide as the blocked family's, from above the wing's plane: the arm has to come round the wing
    "CFSR/RandomReachClient-v0": {
        "target_mesh": "cfsr_gym:client",
        "randomize": True,
        "grasp_region": (-0.15, 0.15, -0.15, 0.05),
        "grasp_avoid": (0.01, 0.13),
        "start_offset": (0.2, 0.6),
        "start_azimuth": (-2.6179938779914944, -0.5235987755982988),  # -150 to -30 degrees: above
        "base_attitude_noise": 0.3490658503988659,  # 20 degrees
    },
    # 4-8 spheres, boxes and a non-convex piece of debris scattered round the straight approach (clear of
    # the EE point's straight path by d_critical; the arm behind it has to thread them), wide starts
    "CFSR/ReachClutter-v0": {
        "randomize": True,
        "clutter_obstacles": (4, 8),
        "start_offset": (0.2, 0.6),
        "base_attitude_noise": 0.3490658503988659,  # 20 degrees
    },
}
#: Ids whose episodes the env truncates itself by the task's start distance (task.episode_limit); their
#: TimeLimit is only the hard cap.
SCALED_LIMIT_IDS = ("CFSR/ReachBlocked-v0", "CFSR/RandomReachClient-v0", "CFSR/ReachClutter-v0")


def register_envs() -> None:
    """Register every id of :data:`ENV_IDS` (idempotent)."""
    for env_id, kwargs in ENV_IDS.items():
        if env_id not in registry:
            register(
                id=env_id,
                entry_point="cfsr_gym.envs.cfsr_env:make_cfsr_env",
                # gym.make_vec(id, N, vectorization_mode="vector_entry_point"): cfsr_gym.envs.vector
                vector_entry_point="cfsr_gym.envs.vector:make_cfsr_vector_env",
                max_episode_steps=MAX_TASK_STEPS if env_id in SCALED_LIMIT_IDS else MAX_EPISODE_STEPS,
                kwargs=kwargs,
            )
