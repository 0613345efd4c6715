"""The navigation agent (training/greedy.py ``NavigationReachAgent``) and residuals on it: without obstacles
it is the greedy agent, its EE heads along the analytic tangent of the inflated keep-out sphere, it
clears a blocked task the greedy agent breaches, and a residual learner (wrapper, saved model, distillation
dataset) carries which prior it sits on."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import cfsr_gym  # noqa: F401
from cfsr_gym.episode import run_episode
from training.agents import GreedyReachAgent, make_agent
from training.greedy import NavigationReachAgent
from training.residual import GreedyResidual, ResidualAgent, make_prior, residual_config


def _safe(env, agent, seed):
    """(reached, entered a keep-out zone or collided) of one episode, every step's info read."""
    obs, info = env.reset(seed=seed)
    start, hit = np.array([True]), False
    while True:
        a, _ = agent.predict(obs, episode_start=start)
        start = np.array([False])
        obs, _, term, trunc, info = env.step(a)
        hit |= bool(info["keepout_breach"] or info["is_collision"])
        if term or trunc:
            return bool(info["is_success"]), hit


def test_without_obstacles_it_is_the_greedy_agent():
    env = gym.make("CFSR/RandomReach-v0")
    greedy = run_episode(env, GreedyReachAgent(env), 7, max_steps=60)
    nav = run_episode(env, NavigationReachAgent(env), 7, max_steps=60)
    assert nav.n_steps == greedy.n_steps == 60 and np.array_equal(nav.obs, greedy.obs)


def test_ee_heads_along_the_tangent_of_the_inflated_sphere():
    """Sphere between EE and aim point: the shortest way round leaves along the tangent, at
    ``arcsin(R / a)`` from the line to the centre (``a`` = EE-centre distance), and the length handed to
    the speed law is the analytic tangent-arc-tangent length; a clear line is left as it is."""
    env = gym.make("CFSR/ReachBlocked-v0")
    agent = NavigationReachAgent(env)
    obs, _ = env.reset(seed=3)
    agent.predict(obs, episode_start=np.array([True]))
    c, R = np.array([0.0, 0.0, 0.0]), 0.3
    agent.centers, agent.radii = c[None], np.array([R])
    p, goal = np.array([-0.5, 0.0, 0.0]), np.array([0.6, 0.0, 0.05])
    r = agent._path_direction(p, goal - p)
    a, b = np.linalg.norm(p - c), np.linalg.norm(goal - c)
    cos_to_centre = r @ (c - p) / (np.linalg.norm(r) * a)
    assert np.isclose(np.arccos(cos_to_centre), np.arcsin(R / a), atol=1e-6)
    theta = np.arccos((p - c) @ (goal - c) / (a * b))
    length = np.sqrt(a**2 - R**2) + np.sqrt(b**2 - R**2) + R * (theta - np.arccos(R / a) - np.arccos(R / b))
    assert np.isclose(np.linalg.norm(r), length, rtol=1e-9)
    clear_goal = np.array([-0.5, 0.5, 0.0])  # the segment stays out of the sphere
    assert np.array_equal(agent._path_direction(p, clear_goal - p), clear_goal - p)


def test_it_goes_round_where_greedy_breaches():
    """A development task of CFSR/ReachBlocked-v0: greedy enters the keep-out zone, navigation reaches the
    grasp point within 5 mm without a breach or a contact, at any controller step."""
    env = gym.make("CFSR/ReachBlocked-v0")
    assert _safe(env, GreedyReachAgent(env), 103)[1]
    assert _safe(env, NavigationReachAgent(env), 103) == (True, False)


def test_bad_parameters_are_clear_errors():
    env = gym.make("CFSR/ReachBlocked-v0")
    with pytest.raises(ValueError, match="pad must be a finite number >= 0"):
        NavigationReachAgent(env, pad=-0.1)
    with pytest.raises(ValueError, match="gain_repulse must be a finite number >= 0"):
        NavigationReachAgent(env, gain_repulse=np.nan)
    obs, _ = env.reset(seed=0)
    with pytest.raises(ValueError, match=r"influence \(0.05 m\) must exceed the keep-out distance"):
        NavigationReachAgent(env, influence=0.05).predict(obs, episode_start=np.array([True]))
    with pytest.raises(ValueError, match="unknown residual prior 'potential'"):
        make_prior("potential", env)
    with pytest.raises(ValueError, match=r"observation must have last dimension 82, got shape \(81,\)"):
        NavigationReachAgent(env).predict(obs[:-1], episode_start=np.array([True]))
    assert isinstance(make_agent("navigation", env), NavigationReachAgent)


def test_residual_on_the_navigation_prior():
    """A zero residual through the wrapper is the navigation agent; the zoo entry names the prior, and a
    saved model loads back on it."""
    env_id = "CFSR/ReachBlocked-v0"
    env = gym.make(env_id)
    ref = run_episode(env, NavigationReachAgent(env), 11, max_steps=30)
    wrapped = GreedyResidual(gym.make(env_id), scale=0.5, prior="navigation")
    wrapped.reset(seed=11)
    for _ in range(30):
        obs, *_ = wrapped.step(np.zeros(12, dtype=np.float32))
    assert np.array_equal(obs, ref.obs)
    entry = [{"training.residual.GreedyResidual": {"scale": 0.25, "prior": "navigation"}}]
    assert residual_config(entry) == (0.25, "navigation", None)
    assert residual_config("training.residual.GreedyResidual") == (0.5, "greedy", None)
    agent = ResidualAgent(_Zero(), env, 0.25, "navigation")
    assert isinstance(agent.prior, NavigationReachAgent)


class _Zero:
    model = None

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        return np.zeros(12, dtype=np.float32), state


def test_the_learning_curve_evaluates_a_residual_on_its_own_prior(tmp_path):
    """The curve callback reads scale and prior off the training env's wrapper (a residual on the
    navigation prior evaluated on the greedy one would score the greedy reach)."""
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv

    from training.callbacks import ReachCurveCallback

    venv = DummyVecEnv([lambda: GreedyResidual(gym.make("CFSR/ReachBlocked-v0"), 0.25, "navigation")])
    model = PPO("MlpPolicy", venv, n_steps=8, batch_size=8, policy_kwargs={"net_arch": [8]}, device="cpu")
    cb = ReachCurveCallback(eval_freq=10**9, n_episodes=1, log_path=str(tmp_path))
    cb.init_callback(model)
    cb.on_training_start(locals(), globals())
    assert cb._residual == (0.25, "navigation", None)
