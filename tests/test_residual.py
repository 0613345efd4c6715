"""The residual learner on the greedy prior (training/residual.py): the wrapper and the evaluation's agent
compose actions by the same rule, a zero residual is the greedy agent, and a saved residual model loads
back with its prior."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import cfsr_gym  # noqa: F401
from cfsr_gym.episode import run_episode
from training.agents import GreedyReachAgent, load_model, make_agent
from training.residual import GreedyResidual, ResidualAgent, residual_action, residual_config

ENV = "CFSR/RandomReachObstacle-v0"


class _Const:
    """A policy that always answers the same action."""

    def __init__(self, a):
        self.a = np.asarray(a, dtype=np.float32)
        self.model = None

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        return self.a.copy(), state


def test_residual_action_is_clipped_sum():
    prior = np.array([0.9, -0.2, 0.0, -1.0])
    res = np.array([1.0, 3.0, -0.4, -1.0])  # 3.0 acts as 1.0, the env's own rule for out-of-range actions
    a = residual_action(prior, res, 0.5)
    assert a.dtype == np.float32
    assert np.allclose(a, [1.0, 0.3, -0.2, -1.0])
    assert np.isnan(residual_action(prior, np.array([np.nan, 0, 0, 0]), 0.5)[0])  # the env will raise


def test_zero_residual_is_the_greedy_agent():
    """Through the wrapper, a zero residual reproduces the greedy agent's episode state for state."""
    env = gym.make(ENV)
    ref = run_episode(env, GreedyReachAgent(env), 20_001)
    wrapped = GreedyResidual(gym.make(ENV), scale=0.5)
    wrapped.reset(seed=20_001)
    n = 0
    while True:
        obs, _, term, trunc, info = wrapped.step(np.zeros(12, dtype=np.float32))
        n += 1
        if term or trunc:
            break
    assert n == ref.n_steps and np.array_equal(obs, ref.obs)
    assert info["is_success"] == ref.info["is_success"]


def test_agent_and_wrapper_compose_alike():
    """ResidualAgent on the plain env and the wrapper with the same residual take the same steps."""
    res = np.linspace(-0.6, 0.6, 12).astype(np.float32)
    env = gym.make(ENV)
    log = run_episode(env, ResidualAgent(_Const(res), env, 0.3), 20_002, max_steps=40)
    wrapped = GreedyResidual(gym.make(ENV), scale=0.3)
    wrapped.reset(seed=20_002)
    for _ in range(log.n_steps):
        obs, *_ = wrapped.step(res)
    assert log.n_steps == 40 and np.array_equal(obs, log.obs)
    # and the residual changed something: not the greedy episode
    greedy = run_episode(env, GreedyReachAgent(env), 20_002, max_steps=40)
    assert not np.allclose(greedy.obs, log.obs)


def test_fade_hands_the_last_centimetres_to_the_prior():
    """With fade_radius r the residual's weight is min(1, d / r), d the observed EE-to-goal distance: the
    composed action is prior + scale·(d/r)·residual inside r and the plain residual action outside."""
    from training.residual import fade_weight

    assert fade_weight(0.2, None) == 1.0 and fade_weight(0.2, 0.05) == 1.0
    assert fade_weight(0.01, 0.05) == pytest.approx(0.2) and fade_weight(0.0, 0.05) == 0.0
    res = np.linspace(-0.6, 0.6, 12).astype(np.float32)
    env = gym.make(ENV)
    agent = ResidualAgent(_Const(res), env, 0.4, fade_radius=0.05)
    obs, _ = env.reset(seed=20_003)
    layout = env.unwrapped.layout
    prior = GreedyReachAgent(env)
    prior.predict(obs, episode_start=np.array([True]))
    for d in (0.3, 0.02, 0.0):  # the distance the observation reports
        o = obs.copy()
        o[layout.slices["distance"]] = d
        a, _ = agent.predict(o)
        p, _ = prior.predict(o)
        d32 = float(o[layout.slices["distance"]][0])  # as observed (float32)
        np.testing.assert_array_equal(a, residual_action(p, res, 0.4 * min(1.0, d32 / 0.05)))
    assert np.array_equal(agent.predict(o)[0], prior.predict(o)[0])  # at the goal: the prior's own action
    # the wrapper composes the same way
    wrapped = GreedyResidual(gym.make(ENV), scale=0.4, fade_radius=0.05)
    wrapped.reset(seed=20_003)
    log = run_episode(env, ResidualAgent(_Const(res), env, 0.4, fade_radius=0.05), 20_003, max_steps=30)
    for _ in range(log.n_steps):
        o2, *_ = wrapped.step(res)
    assert np.array_equal(o2, log.obs)


def test_bad_input_is_a_clear_error():
    with pytest.raises(ValueError, match="scale must be a finite number > 0"):
        GreedyResidual(gym.make(ENV), scale=0.0)
    with pytest.raises(ValueError, match="fade_radius must be a finite distance > 0"):
        GreedyResidual(gym.make(ENV), fade_radius=-0.01)


@pytest.mark.parametrize("wrapper", ["GreedyResidual", "PriorHandover"])
def test_wrappers_check_their_actions(wrapper):
    import training.residual as tr

    w = getattr(tr, wrapper)(gym.make(ENV))
    with pytest.raises(RuntimeError, match=f"{wrapper}.step before reset"):
        w.step(np.zeros(12))
    w.reset(seed=0)
    with pytest.raises(ValueError, match=r"shape \(12,\)"):
        w.step(np.zeros(11))
    with pytest.raises(ValueError):  # NaN reaches the env, which names it
        w.step(np.full(12, np.nan))


def test_residual_config_reads_zoo_env_wrapper():
    assert residual_config(None) is None
    assert residual_config("training.residual.GreedyResidual") == (0.5, "greedy", None)
    assert residual_config([{"training.residual.GreedyResidual": {"scale": 0.25}}]) == (0.25, "greedy", None)
    entry = {"training.residual.GreedyResidual": {"scale": 0.5, "prior": "navigation", "fade_radius": 0.05}}
    assert residual_config(entry) == (0.5, "navigation", 0.05)
    assert residual_config([{"rl_zoo3.wrappers.TimeFeatureWrapper": {}}]) is None


def test_saved_residual_model_loads_with_its_prior(tmp_path):
    """A model whose config.yml names the wrapper comes back as a ResidualAgent; without an env, a clear
    error says why it needs one."""
    from stable_baselines3 import PPO

    env = GreedyResidual(gym.make(ENV), scale=0.25)
    model = PPO("MlpPolicy", env, n_steps=8, batch_size=8, policy_kwargs={"net_arch": [8]}, device="cpu")
    model.save(tmp_path / "model.zip")
    (tmp_path / "config.yml").write_text(
        "algo: ppo\nenv_wrapper:\n- training.residual.GreedyResidual:\n    scale: 0.25\n"
    )
    with pytest.raises(ValueError, match="residual on the greedy prior"):
        load_model(tmp_path / "model.zip")
    plain = gym.make(ENV)
    agent = make_agent(str(tmp_path / "model.zip"), plain)
    assert isinstance(agent, ResidualAgent) and agent.scale == 0.25
    obs, _ = plain.reset(seed=3)
    a, _ = agent.predict(obs, episode_start=np.array([True]))
    r, _ = model.predict(obs, deterministic=True)
    g, _ = GreedyReachAgent(plain).predict(obs, episode_start=np.array([True]))
    assert np.allclose(a, residual_action(g, r, 0.25))


# ------------------------------------------------------------------------------------------ handover
class _CountingConst(_Const):
    """A constant policy that counts its calls."""

    def __init__(self, a):
        super().__init__(a)
        self.calls = 0

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        self.calls += 1
        return super().predict(observation, state, episode_start, deterministic)


class _Counting(GreedyReachAgent):
    """The greedy prior, counting its calls and the episode starts it was told of."""

    def __init__(self, env):
        super().__init__(env)
        self.calls, self.starts = 0, 0

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        self.calls += 1
        self.starts += int(episode_start is not None and bool(np.any(episode_start)))
        return super().predict(observation, state, episode_start, deterministic)


def _assert_blend(a, policy_action, w, ref, o, counting) -> None:
    """``a`` is the policy's own action (and the counted prior was not asked) at weight 1, else the blend
    with ``ref``'s action on ``o``."""
    from training.residual import handover_action

    if w == 1.0:
        assert np.array_equal(a, policy_action) and counting.calls == 0
    else:
        p, _ = ref.predict(o)
        np.testing.assert_allclose(a, handover_action(p, policy_action, w), atol=1e-6)


def test_handover_weight_and_action():
    from training.residual import handover_action, handover_weight

    assert handover_weight(0.5, 0.2) == 1.0 and handover_weight(0.2, 0.2) == 1.0
    assert handover_weight(0.15, 0.2) == pytest.approx(0.5) and handover_weight(0.1, 0.2) == 0.0
    assert handover_weight(0.0, 0.2) == 0.0
    prior = np.array([0.4, -0.4, 0.0])
    act = np.array([3.0, 0.2, -0.6])  # 3.0 acts as 1.0
    a = handover_action(prior, act, 0.25)
    assert a.dtype == np.float32 and np.allclose(a, [0.55, -0.25, -0.15])
    assert np.array_equal(handover_action(None, act, 1.0), np.float32([1.0, 0.2, -0.6]))
    assert np.isnan(handover_action(prior, np.array([np.nan, 0, 0]), 0.5)[0])  # the env will raise


def test_handover_policy_flies_far_and_prior_finishes():
    """Beyond the radius the policy's action is sent and the prior is not evaluated; inside radius/2 the
    action is the prior's own; between, the blend. The prior is told of a new episode at its first call
    after one, however late in the episode that comes."""
    from training.residual import HandoverAgent

    res = np.linspace(-0.6, 0.6, 12).astype(np.float32)
    env = gym.make(ENV)
    agent = HandoverAgent(_Const(res), env, 0.2)
    agent.prior = counting = _Counting(env)
    obs, _ = env.reset(seed=20_004)
    sl = env.unwrapped.layout.slices["distance"]
    ref = GreedyReachAgent(env)
    ref.predict(obs, episode_start=np.array([True]))
    for k, (d, w) in enumerate(((0.5, 1.0), (0.25, 1.0), (0.15, 0.5), (0.05, 0.0))):
        o = obs.copy()
        o[sl] = d
        a, _ = agent.predict(o, episode_start=np.array([k == 0]))
        _assert_blend(a, res, w, ref, o, counting)
    assert counting.calls == 2 and counting.starts == 1
    o[sl] = 0.05
    agent.predict(o, episode_start=np.array([True]))  # a new episode, straight inside the radius
    assert counting.starts == 2


def test_handover_agent_and_wrapper_compose_alike():
    from training.residual import HandoverAgent, PriorHandover

    res = np.linspace(-0.3, 0.3, 12).astype(np.float32)
    env = gym.make(ENV)
    # the navigation prior reads each task's obstacles at its reset, so a stale one would steer differently
    wrapped = PriorHandover(gym.make(ENV), radius=0.6, prior="navigation")
    sl = env.unwrapped.layout.slices["distance"]
    agent = HandoverAgent(_Const(res), env, 0.6, "navigation")  # one agent over both episodes
    for seed in (20_005, 20_007):  # a second task: both must make the prior re-read it
        log = run_episode(env, agent, seed, max_steps=60)
        fresh = run_episode(env, HandoverAgent(_Const(res), env, 0.6, "navigation"), seed, max_steps=60)
        assert np.array_equal(log.obs, fresh.obs)
        obs, _ = wrapped.reset(seed=seed)
        d = [float(obs[sl][0])]
        for _ in range(log.n_steps):
            obs, *_ = wrapped.step(res)
            d.append(float(obs[sl][0]))
        assert np.array_equal(obs, log.obs)
        assert min(d) < 0.3 < max(d)  # the blend and the prior alone were both flown


def test_handover_bad_input_and_config():
    from training.residual import HandoverConfig, PriorHandover, handover_config

    with pytest.raises(ValueError, match="handover radius must be a finite distance > 0"):
        PriorHandover(gym.make(ENV), radius=0.0)
    assert handover_config(None) is None and handover_config("training.residual.GreedyResidual") is None
    entry = {"training.residual.PriorHandover": {"radius": 0.3, "prior": "navigation"}}
    assert handover_config([entry]) == HandoverConfig(0.3, "navigation")
    # the wrapper's own defaults where the YAML gives none, so whatever trains through it also loads
    w = PriorHandover(gym.make(ENV))
    assert handover_config("training.residual.PriorHandover") == HandoverConfig(w.radius, w.prior_name)
    assert handover_config({"training.residual.PriorHandover": {"prior": "navigation"}}).radius == w.radius
    with pytest.raises(ValueError, match="handover radius must be a finite distance > 0"):
        handover_config({"training.residual.PriorHandover": {"radius": -1}})


# -------------------------------------------------------------------------------------------- shield
def test_shield_weight_and_band_checks():
    from training.residual import HandoverConfig, handover_config, shield_weight

    assert shield_weight(0.20, (0.11, 0.14)) == 1.0 and shield_weight(0.14, (0.11, 0.14)) == 1.0
    assert shield_weight(0.125, (0.11, 0.14)) == pytest.approx(0.5)
    assert shield_weight(0.11, (0.11, 0.14)) == 0.0 and shield_weight(0.0, (0.11, 0.14)) == 0.0
    entry = {
        "training.residual.PriorHandover": {"radius": 0.2, "shield": "navigation", "shield_band": [0.1, 0.2]}
    }
    assert handover_config(entry) == HandoverConfig(0.2, "greedy", "navigation", (0.1, 0.2))
    assert handover_config({"training.residual.PriorHandover": {}}).shield is None  # off unless named
    for band, msg in (([0.2, 0.1], "0 <= lo < hi"), ([0.1], "two clearances"), ([0.1, np.inf], "finite")):
        with pytest.raises(ValueError, match=msg):
            handover_config(
                {"training.residual.PriorHandover": {"shield": "navigation", "shield_band": band}}
            )


def test_shield_takes_over_near_an_obstacle_only():
    """Clear of every obstacle (smallest body clearance >= hi) the policy's action is sent and the shield is
    not evaluated; inside ``lo`` the action is the shield's own; between, the blend. Inside radius/2 of the
    grasp point the finishing prior alone flies, so the shield is not asked there either."""
    from training.residual import HandoverAgent, shield_weight

    res = np.linspace(-0.6, 0.6, 12).astype(np.float32)
    env = gym.make(ENV)
    band = (0.11, 0.14)
    agent = HandoverAgent(_Const(res), env, 0.2, "greedy", "navigation", band)
    agent.shield = counting = _Counting(env)
    obs, _ = env.reset(seed=20_004)
    lay = env.unwrapped.layout.slices
    ref = GreedyReachAgent(env)
    ref.predict(obs, episode_start=np.array([True]))
    for k, c in enumerate((0.5, 0.14, 0.125, 0.05)):
        o = obs.copy()
        o[lay["distance"]] = 0.5
        o[lay["clearance"]] = np.maximum(o[lay["clearance"]], 0.5)
        o[lay["clearance"].start + 3] = c  # one body near an obstacle
        a, _ = agent.predict(o, episode_start=np.array([k == 0]))
        _assert_blend(a, res, shield_weight(c, band), ref, o, counting)
    assert counting.calls == 2 and counting.starts == 1
    o[lay["distance"]] = 0.05  # the finishing prior's zone
    agent.predict(o)
    assert counting.calls == 2


def test_shielded_handover_loads_from_config(tmp_path):
    """A student whose config.yml names a shield loads as a HandoverAgent with it; the wrapper flies the
    same actions as the agent."""
    import yaml

    from training.residual import HandoverAgent, PriorHandover

    env = gym.make(ENV)
    # a band wide enough that the shield flies some of these 40 steps
    kw = {"radius": 0.3, "prior": "greedy", "shield": "navigation", "shield_band": [0.4, 0.8]}
    res = np.linspace(-0.3, 0.3, 12).astype(np.float32)
    agent = HandoverAgent(_Const(res), env, 0.3, "greedy", "navigation", (0.4, 0.8))
    log = run_episode(env, agent, 20_005, max_steps=40)
    bare = run_episode(env, HandoverAgent(_Const(res), env, 0.3, "greedy"), 20_005, max_steps=40)
    assert not np.array_equal(bare.obs, log.obs)
    wrapped = PriorHandover(gym.make(ENV), **kw)
    obs, _ = wrapped.reset(seed=20_005)
    for _ in range(log.n_steps):
        obs, *_ = wrapped.step(res)
    assert np.array_equal(obs, log.obs)
    from stable_baselines3 import PPO

    model = PPO("MlpPolicy", env, n_steps=64, batch_size=64, device="cpu", seed=0)
    model.save(tmp_path / "model.zip")
    (tmp_path / "config.yml").write_text(
        yaml.safe_dump({"env_wrapper": {"training.residual.PriorHandover": kw}})
    )
    loaded = load_model(tmp_path / "model.zip", env=env)
    assert isinstance(loaded, HandoverAgent)
    assert loaded.shield_name == "navigation" and loaded.shield_band == (0.4, 0.8)


# ------------------------------------------------------------------------------------------ fallback
def test_fallback_takes_a_stalled_policy_over_for_the_rest_of_the_episode():
    """The stall test on its formula: with the observed distance falling 3 mm a step (15 mm a 5-step window)
    the policy flies on; held at a plateau from step 20, the best distance 5 steps back is 9 mm above the
    best now at step 21 (12 mm at step 20), so the fallback takes over at step 21 exactly, and from then on
    every action is the fallback's own, also where the distance falls again and inside the radius; a new
    episode gives the policy back and tells the fallback of it."""
    from training.residual import HandoverAgent

    res = np.linspace(-0.6, 0.6, 12).astype(np.float32)
    env = gym.make(ENV)
    policy = _CountingConst(res)
    agent = HandoverAgent(policy, env, 0.2, fallback="greedy", fallback_window=5, fallback_progress=0.01)
    agent.fallback = counting = _Counting(env)
    obs, _ = env.reset(seed=20_004)
    sl = env.unwrapped.layout.slices["distance"]
    ref = GreedyReachAgent(env)
    ref.predict(obs, episode_start=np.array([True]))
    path = [0.6 - 0.003 * k for k in range(20)] + [0.543] * 5 + [0.4, 0.05]
    for k, d in enumerate(path):
        o = obs.copy()
        o[sl] = d
        a, _ = agent.predict(o, episode_start=np.array([k == 0]))
        assert agent.fallen_back == (k >= 21), k
        if k < 21:
            assert np.array_equal(a, res) and counting.calls == 0
        else:
            assert np.array_equal(a, ref.predict(o)[0])
    assert counting.calls == len(path) - 21 and counting.starts == 1
    assert policy.calls == 22  # asked up to the step that found the stall, not once the fallback flies
    o[sl] = 0.6
    a, _ = agent.predict(o, episode_start=np.array([True]))
    assert not agent.fallen_back and np.array_equal(a, res)
    o[sl] = 0.05  # a stall inside the radius is the finishing prior's, never the fallback's
    for _ in range(10):
        agent.predict(o)
    assert not agent.fallen_back and counting.calls == len(path) - 21
    o[sl] = 0.6  # a third episode that stalls from its start: the fallback is told it is a new one
    for k in range(7):
        agent.predict(o, episode_start=np.array([k == 0]))
    assert agent.fallen_back and counting.calls == len(path) - 21 + 2 and counting.starts == 2


def test_fallback_config_loads_and_bad_values_are_clear_errors(tmp_path):
    """A config.yml naming a fallback loads as a HandoverAgent with it (sharing the shield's instance when it
    is the same law); the wrapper flies the same actions; bad windows and progress are clear errors."""
    import yaml
    from stable_baselines3 import PPO

    from training.residual import (
        DEFAULT_FALLBACK_PROGRESS,
        DEFAULT_FALLBACK_WINDOW,
        HandoverAgent,
        HandoverConfig,
        PriorHandover,
        handover_config,
    )

    kw = {"radius": 0.2, "shield": "navigation", "fallback": "navigation", "fallback_window": 3}
    entry = {"training.residual.PriorHandover": kw}
    ho = handover_config(entry)
    assert ho == HandoverConfig(0.2, "greedy", "navigation", (0.11, 0.14), "navigation", 3, 0.01)
    off = handover_config({"training.residual.PriorHandover": {}})
    assert off.fallback is None and (off.fallback_window, off.fallback_progress) == (
        DEFAULT_FALLBACK_WINDOW,
        DEFAULT_FALLBACK_PROGRESS,
    )
    for bad, msg in (
        ({"fallback_window": 0}, ">= 1"),
        ({"fallback_window": 2.5}, "whole number"),
        ({"fallback_window": float("inf")}, ">= 1"),
        ({"fallback_window": True}, "whole number"),
        ({"fallback_window": "100"}, "whole number"),
        ({"fallback_progress": -0.01}, "> 0"),
        ({"fallback_progress": "far"}, "distance"),
    ):
        with pytest.raises(ValueError, match=msg):
            handover_config({"training.residual.PriorHandover": {"fallback": "navigation", **bad}})
    with pytest.raises(ValueError, match="need a fallback"):
        handover_config({"training.residual.PriorHandover": {"fallback_window": 50}})
    env = gym.make(ENV)
    model = PPO("MlpPolicy", env, n_steps=64, batch_size=64, device="cpu", seed=0)
    model.save(tmp_path / "model.zip")
    (tmp_path / "config.yml").write_text(yaml.safe_dump({"env_wrapper": entry}))
    loaded = load_model(tmp_path / "model.zip", env=env)
    assert isinstance(loaded, HandoverAgent) and loaded.fallback is loaded.shield
    assert (loaded.fallback_name, loaded.fallback_window) == ("navigation", 3)
    # a constant policy stalls at once: after 3 steps the navigation law flies, in the wrapper as in the agent
    res = np.zeros(12, dtype=np.float32)
    log = run_episode(env, HandoverAgent(_Const(res), env, **kw), 20_005, max_steps=30)
    wrapped = PriorHandover(gym.make(ENV), **kw)
    obs, _ = wrapped.reset(seed=20_005)
    for _ in range(log.n_steps):
        obs, *_ = wrapped.step(res)
    assert wrapped.fallen_back and np.array_equal(obs, log.obs)
    wrapped.reset(seed=20_007)  # a new episode gives the policy back
    assert not wrapped.fallen_back


def test_a_shared_shield_and_fallback_hear_of_the_episode_once():
    """Where the shield and the fallback are one navigation instance, it is told of a new episode at its
    first call only, whichever role makes it."""
    from training.residual import HandoverAgent

    env = gym.make(ENV)
    agent = HandoverAgent(_Const(np.zeros(12)), env, 0.2, "greedy", "navigation", (0.11, 0.14),
                          "navigation", fallback_window=2)  # fmt: skip
    agent.shield = agent.fallback = counting = _Counting(env)
    obs, _ = env.reset(seed=20_004)
    lay = env.unwrapped.layout.slices
    o = obs.copy()
    o[lay["distance"]] = 0.5
    o[lay["clearance"]] = 0.05  # inside the band: the shield flies, then the stall hands it on
    for k in range(5):
        agent.predict(o, episode_start=np.array([k == 0]))
    assert agent.fallen_back and counting.calls == 5 and counting.starts == 1
