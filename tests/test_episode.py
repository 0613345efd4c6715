"""The one episode loop (:func:`cfsr_gym.episode.run_episode`) and its users."""

from __future__ import annotations

import gymnasium as gym
import numpy as np

import cfsr_gym  # noqa: F401
from cfsr_gym.episode import FunctionPolicy, RandomPolicy, Recorder, run_episode


class _Trace(Recorder):
    def __init__(self) -> None:
        self.calls: list = []

    def on_reset(self, env, obs, info) -> None:
        self.calls.append(("reset", env.unwrapped.steps))

    def on_step(self, env, step) -> None:
        self.calls.append((step.k, env.unwrapped.steps, step.terminated, step.truncated))


def test_recorders_see_the_reset_and_every_step_and_max_steps_truncates():
    env = gym.make("CFSR/Reach-v0")
    trace = _Trace()
    ep = run_episode(env, RandomPolicy(env.action_space, seed=0), seed=0, max_steps=3, recorders=[trace])
    assert trace.calls == [("reset", 0), (1, 1, False, False), (2, 2, False, False), (3, 3, False, True)]
    assert ep.n_steps == 3 and ep.truncated and not ep.terminated and len(ep.compute_s) == 3
    assert ep.info["d"] == env.unwrapped.d and ep.wall_s > 0
    # the same seeds give the same episode; the action reaches the env as float32 of the action space
    seen = []
    again = run_episode(env, FunctionPolicy(lambda obs: seen.append(obs) or np.full(12, 0.1)), 0, max_steps=2)
    assert (
        again.n_steps == 2
        and len(seen) == 2
        and np.array_equal(env.unwrapped.last_action, np.full(12, 0.1, "f4"))
    )
    assert run_episode(env, RandomPolicy(env.action_space, seed=0), seed=0, max_steps=0).n_steps == 0


def test_planner_cli_and_evaluation_run_the_same_episode():
    """``cfsr-plan``'s episode (planners.run) and ``cfsr-evaluate``'s (training.evaluate) are the same loop:
    the same planner on the same task gives the same actions, distances, fuel and final plant state."""
    from planners.nsga2 import NSGA2Planner
    from planners.run import plan_episode
    from training.evaluate import log_episode as evaluate_episode

    env_a, env_b = gym.make("CFSR/ReachObstacle-v0"), gym.make("CFSR/ReachObstacle-v0")
    a = plan_episode(env_a, NSGA2Planner(env_a, seed=3, n_gen=3), seed=3, max_steps=12)
    b = evaluate_episode(
        env_b, NSGA2Planner(env_b, seed=3, n_gen=3), seed=3, agent_name="planner", max_steps=12
    )
    assert a["summary"]["steps"] == b.n_steps == 12 and b.truncated
    assert np.array_equal(np.asarray(a["action"], float), np.asarray(b.action))
    assert a["d"] == b.d[1:] and a["fuel_used"] == b.fuel_used[1:]
    assert a["summary"]["final_d"] == b.d[-1] and a["summary"]["fuel_used"] == b.fuel_used[-1]
    ua, ub = env_a.unwrapped, env_b.unwrapped
    assert np.array_equal(ua.sim.q, ub.sim.q) and np.array_equal(ua.sim.v, ub.sim.v)
    assert np.array_equal(ub.sim.q, b.q[-1]) and b.d[-1] < b.d[0]


def test_kinematic_rollout_runs_through_the_loop():
    """The ideal-tracking rollout is an episode of the one loop on a kinematic plant: q advances by the
    commanded velocity times dt exactly, and it ends at d < success_d (terminated) or n_steps."""
    from planners.nsga2 import NSGA2Planner
    from planners.rollout import IdealTrackingPlant, kinematic_rollout, make_view

    view = make_view(with_scene=False)
    out = kinematic_rollout(NSGA2Planner(view, seed=0, n_gen=3, distance_mode="com"), view, n_steps=8)
    assert out["steps"] == 8 and not out["success"] and out["final_d"] == out["d"][-1] < out["d"][0]
    q0 = view.scenario.q0_for(view.nominal.n_joints)
    step = out["action"][0].astype(float) * np.asarray(view.velocity_limits) * view.agent_dt
    assert np.array_equal(out["q"][0], q0 + step)
    plant = IdealTrackingPlant(view, success_d=1.0)  # already within 1 m: the first step ends it
    done = run_episode(plant, FunctionPolicy(lambda obs: np.zeros(12)), seed=None)
    assert done.n_steps == 1 and done.terminated


def test_record_episode_writes_frame_gif_and_replay(tmp_path):
    from PIL import Image

    from cfsr_gym.envs.render import record_episode

    paths = record_episode("CFSR/Reach-v0", tmp_path, seed=0, steps=4, stride=2)
    assert {p.name for p in paths.values()} == {
        "Reach-v0-frame.png",
        "Reach-v0-random.gif",
        "Reach-v0-replay.html",
    }
    with Image.open(paths["gif"]) as gif:
        assert gif.n_frames == 3  # the reset's, after steps 2 and 4
    assert paths["html"].stat().st_size > 1000


def test_figures_serve_the_planner_log_and_the_evaluation_log(tmp_path):
    """One set of figures: the planner CLI's PNGs and the evaluation's overview draw the same panels."""
    from cfsr_gym.figures import FIGURES, make_all
    from planners.nsga2 import NSGA2Planner
    from planners.run import plan_episode
    from training.evaluate import log_episode as evaluate_episode
    from training.plots import figure_data, plot_episode

    env = gym.make("CFSR/Reach-v0")
    log = evaluate_episode(env, NSGA2Planner(env, seed=0, n_gen=2), seed=0, max_steps=5)
    data = figure_data(log)
    for fig in FIGURES.values():  # every panel's series is in the evaluation's figure data
        assert all(any(k in data for k in getattr(p, "keys", ("ee_pos",))) for p in fig.panels), fig.name
    assert plot_episode(log, tmp_path / "overview.png").stat().st_size > 10_000
    paths = make_all(plan_episode(env, NSGA2Planner(env, seed=0, n_gen=2), 0, 5), tmp_path / "figs")
    assert len(paths) == 12  # Figs. 6-16 and 20; no obstacle, no second log
