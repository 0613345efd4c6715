"""Tests of PPO-Lagrangian (training/ppo_lag.py) on a toy constrained env, and of the safe-RL step wrapper."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium import spaces
from stable_baselines3 import PPO
from stable_baselines3.common.buffers import RolloutBuffer
from stable_baselines3.common.env_util import make_vec_env

from training.ppo_lag import PPOLag, multiplier_update

COST_LIMIT = 2.0


class ToyCost(gym.Env):
    """Ten steps; reward = a, cost = 1 when a > 0. Unconstrained, the best policy takes a = 1 always
    (episode cost 10); under a cost limit of 2 it may take a > 0 on at most 2 steps on average."""

    T = 10

    def __init__(self) -> None:
        self.observation_space = spaces.Box(0.0, 1.0, (1,), np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, (1,), np.float32)
        self.episode_costs: list[float] = []
        self.t, self.c = 0, 0.0

    def reset(self, seed=None, options=None):
        super().reset(seed=seed)
        self.t, self.c = 0, 0.0
        return np.zeros(1, np.float32), {}

    def step(self, action):
        a = float(np.clip(action[0], -1.0, 1.0))
        self.t += 1
        cost = float(a > 0.0)
        self.c += cost
        if self.t >= self.T:
            self.episode_costs.append(self.c)
        return np.array([self.t / self.T], np.float32), a, False, self.t >= self.T, {"cost": cost}


def _model(cls, **kwargs):
    torch.set_num_threads(1)
    env = make_vec_env(ToyCost, n_envs=4, seed=0)
    return cls("MlpPolicy", env, n_steps=64, batch_size=64, n_epochs=4, learning_rate=3e-3, seed=0,
               policy_kwargs=dict(net_arch=[32, 32]), device="cpu", **kwargs)  # fmt: skip


def _last_costs(model, n: int = 40) -> float:
    costs = [c for e in model.get_env().envs for c in e.unwrapped.episode_costs[-n // 4 :]]
    return float(np.mean(costs))


@pytest.fixture(scope="module")
def trained():
    ppo = _model(PPO)
    ppo.learn(16_000)
    lag = _model(PPOLag, cost_limit=COST_LIMIT, lagrangian_lr=0.1)
    lag.learn(16_000)
    return ppo, lag


def test_ppo_exceeds_the_limit_and_ppo_lag_respects_it(trained):
    ppo, lag = trained
    assert _last_costs(ppo) > 3 * COST_LIMIT  # ~10: it always takes the costly action
    assert _last_costs(lag) <= COST_LIMIT
    assert lag.lagrange_multiplier > 0.0  # the constraint was active on the way
    # Its own bookkeeping of the episode costs equals the env's.
    # (the 4 envs end their 10-step episodes together: the last 100 are each env's last 25)
    env_costs = [c for e in lag.get_env().envs for c in e.unwrapped.episode_costs[-25:]]
    assert sorted(lag.ep_cost_buffer) == sorted(env_costs)


def test_multiplier_update_follows_its_formula():
    assert multiplier_update(1.0, 5.0, 2.0, 0.1) == pytest.approx(1.3)
    assert multiplier_update(0.1, 0.0, 2.0, 0.1) == 0.0  # projected onto λ >= 0
    model = _model(PPOLag, cost_limit=COST_LIMIT, lagrangian_lr=0.07, lagrangian_init=0.5)
    seen = []
    orig = PPOLag.train

    def spy(self):
        before = self.lagrange_multiplier
        costs = list(self._rollout_episode_costs)
        orig(self)
        seen.append((before, costs, self.lagrange_multiplier))

    model.train = spy.__get__(model)
    model.learn(3 * 256)
    assert len(seen) == 3 and seen[0][0] == 0.5
    for before, costs, after in seen:
        assert len(costs) in (24, 28)  # 64 steps of 4 envs in 10-step episodes: 6 or 7 ends each
        assert after == pytest.approx(max(0.0, before + 0.07 * (np.mean(costs) - COST_LIMIT)))


def test_cost_advantages_are_sb3s_gae_of_the_cost():
    """The cost critic's GAE equals SB3's own RolloutBuffer GAE run on the costs as rewards."""
    model = _model(PPOLag, cost_limit=COST_LIMIT)
    model.learn(256)  # one rollout + update; then collect one more without updating
    model.lagrange_multiplier = 0.0
    from stable_baselines3.common.callbacks import CallbackList

    cb = CallbackList([])
    cb.init_callback(model)
    model.collect_rollouts(model.env, cb, model.rollout_buffer, model.n_steps)
    buf = model.rollout_buffer
    ref = RolloutBuffer(model.n_steps, model.observation_space, model.action_space, "cpu",
                        gamma=model.gamma, gae_lambda=model.gae_lambda, n_envs=model.n_envs)  # fmt: skip
    with torch.no_grad():
        values = (
            model.policy.predict_cost_values(torch.as_tensor(buf.observations.reshape(-1, 1)))
            .numpy()
            .reshape(model.n_steps, model.n_envs)
        )
        last = model.policy.predict_cost_values(torch.as_tensor(model._last_obs)).flatten()
    for t in range(model.n_steps):
        ref.add(buf.observations[t], buf.actions[t], model._cost_rewards[t], buf.episode_starts[t],
                torch.as_tensor(values[t]), torch.zeros(model.n_envs))  # fmt: skip
    ref.compute_returns_and_advantage(last, model._last_episode_starts)
    np.testing.assert_allclose(model.cost_advantages, ref.advantages, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(model.cost_returns, ref.returns, rtol=1e-5, atol=1e-5)


def test_cost_critic_learns_each_states_own_return():
    """The cost critic is fitted on (state, that state's cost return) pairs. The policy update re-lays the
    rollout buffer env-major in place before the critic is trained; a return that is a function of the
    state is still learnt (paired with another step's state, it could not be: one state, many targets)."""
    from stable_baselines3.common.callbacks import CallbackList

    model = _model(PPOLag, cost_limit=COST_LIMIT)
    model.learn(256)
    cb = CallbackList([])
    cb.init_callback(model)
    model.collect_rollouts(model.env, cb, model.rollout_buffer, model.n_steps)
    obs = model.rollout_buffer.observations.reshape(-1, 1).copy()  # step-major, as collected
    model.cost_returns = (10.0 * model.rollout_buffer.observations[..., 0]).astype(np.float32)
    model.train()  # the policy update (re-lays the buffer), then the critic
    for _ in range(40):
        model._train_cost_critic()
    with torch.no_grad():
        pred = model.policy.predict_cost_values(torch.as_tensor(obs)).numpy().ravel()
    target = 10.0 * obs.ravel()
    assert np.mean((pred - target) ** 2) < 0.02 * np.var(target)


def test_save_load_round_trip(trained, tmp_path):
    _, lag = trained
    lag.save(tmp_path / "lag.zip")
    back = PPOLag.load(tmp_path / "lag.zip", device="cpu")
    assert back.lagrange_multiplier == lag.lagrange_multiplier
    assert back.cost_limit == COST_LIMIT and back.lagrangian_lr == 0.1
    for a, b in zip(lag.policy.state_dict().values(), back.policy.state_dict().values(), strict=True):
        torch.testing.assert_close(a, b)
    obs = np.linspace(0, 1, 11, dtype=np.float32)[:, None]
    np.testing.assert_array_equal(
        lag.predict(obs, deterministic=True)[0], back.predict(obs, deterministic=True)[0]
    )
    with torch.no_grad():
        torch.testing.assert_close(
            lag.policy.predict_cost_values(torch.as_tensor(obs)),
            back.policy.predict_cost_values(torch.as_tensor(obs)),
        )


def test_bad_hyperparameters_are_refused():
    with pytest.raises(ValueError, match="cost_limit must be a finite number >= 0"):
        _model(PPOLag, cost_limit=-1.0)
    with pytest.raises(ValueError, match="lagrangian_lr"):
        _model(PPOLag, lagrangian_lr=float("nan"))


def test_safety_gymnasium_step_contract():
    """6-tuple step with cost == info["cost"], on a run that enters a keep-out zone; reset unchanged."""
    import cfsr_gym  # noqa: F401
    from cfsr_gym.wrappers import SafetyGymnasiumStep
    from training.agents import GreedyReachAgent

    plain = gym.make("CFSR/ReachBlocked-v0")
    env = SafetyGymnasiumStep(gym.make("CFSR/ReachBlocked-v0"))
    obs, info = env.reset(seed=5003)
    obs_p, info_p = plain.reset(seed=5003)
    np.testing.assert_array_equal(obs, obs_p)
    assert info["cost"] == 0.0 and set(info) == set(info_p)
    agent = GreedyReachAgent(env)  # ignores the obstacle that blocks the straight line
    costs = []
    for _ in range(400):
        out = env.step(agent.predict(obs)[0])
        assert len(out) == 6
        obs, reward, cost, terminated, truncated, info = out
        assert isinstance(cost, float) and cost == info["cost"] and isinstance(reward, float)
        costs.append(cost)
        if terminated or truncated:
            break
    assert max(costs) == 1.0  # it entered the keep-out zone (or collided) on the straight line
    with pytest.raises(KeyError, match="no info\\['cost'\\]"):
        SafetyGymnasiumStep(_NoCost()).step(np.zeros(1, np.float32))


class _NoCost(ToyCost):
    def step(self, action):
        obs, r, te, tr, _ = super().step(action)
        return obs, r, te, tr, {}


def test_transfer_starts_ppo_lag_from_a_ppo_bundle(tmp_path):
    """A PPO bundle carried into PPO-Lagrangian keeps its actor and reward critic exactly; its cost critic
    is new and λ starts where asked."""
    from stable_baselines3 import PPO

    from training.agents import baselines_dir
    from training.transfer import transfer

    bundle = baselines_dir() / "ppo-RandomReachObstacle-v0"
    transfer(bundle, "CFSR/ReachBlocked-v0", tmp_path, resets=5, algo="ppo_lag", lagrangian_init=0.7)
    lag = PPOLag.load(tmp_path / "model.zip", device="cpu")
    ppo = PPO.load(bundle / "model.zip", device="cpu")
    assert lag.lagrange_multiplier == 0.7
    obs = np.random.default_rng(0).normal(size=(16, 82)).astype(np.float32)
    np.testing.assert_array_equal(
        lag.predict(obs, deterministic=True)[0], ppo.predict(obs, deterministic=True)[0]
    )
    with torch.no_grad():
        t = torch.as_tensor(obs)
        torch.testing.assert_close(lag.policy.predict_values(t), ppo.policy.predict_values(t))
        assert lag.policy.predict_cost_values(t).shape == (16, 1)


def test_combined_advantage_weighs_standardised_advantages():
    """Scale-free: multiplying the reward advantages by 1000 (what reward normalisation changes) leaves
    the combination unchanged; λ = 0 is the reward's alone, λ -> inf the negative cost's."""
    from training.ppo_lag import combine_advantages

    rng = np.random.default_rng(0)
    a_r, a_c = rng.normal(size=(64, 4)), rng.exponential(size=(64, 4))
    np.testing.assert_allclose(
        combine_advantages(a_r, a_c, 0.7), combine_advantages(1000 * a_r, a_c, 0.7), atol=1e-5
    )
    z = (a_r - a_r.mean()) / a_r.std()
    np.testing.assert_allclose(combine_advantages(a_r, a_c, 0.0), z, atol=1e-5)
    zc = (a_c - a_c.mean()) / a_c.std()
    np.testing.assert_allclose(combine_advantages(a_r, a_c, 1e6), -zc, atol=1e-4)
