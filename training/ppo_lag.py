"""PPO-Lagrangian (``ppo_lag``): SB3's PPO with a cost critic and a Lagrange multiplier on the episode cost.

The constrained problem of Safety-Gymnasium's convention (Altman, *Constrained MDPs*, 1999; Ray, Achiam &
Amodei, *Benchmarking safe exploration in deep RL*, 2019)::

    max_π  E[Σ_t γ^t r_t]     subject to     J_c(π) = E[Σ_t c_t] <= cost_limit      (c_t = info["cost"])

solved on its Lagrangian ``L(π, λ) = J_r(π) − λ (J_c(π) − cost_limit)``:

* **Multiplier** (projected gradient ascent on λ, once per rollout, before the policy update)::

      λ_{k+1} = max(0, λ_k + lagrangian_lr · (Ĵ_c − cost_limit))

  ``Ĵ_c``: the mean undiscounted cost of the episodes that ended in the rollout (λ is kept when none ended).
  :func:`multiplier_update` is the formula; :attr:`PPOLag.lagrange_multiplier` is saved with the model.
* **Cost critic.** A second value network ``V_c`` (its own MLP on the policy's features, the width of the
  reward critic, trained by MSE on the cost's TD(λ) returns with the policy's optimizer) estimates the
  discounted cost; the cost advantage ``A_c`` is GAE of ``c_t`` with the same γ and λ_GAE, bootstrapped on
  time-limit truncation as SB3 does for the reward.
* **Policy.** PPO's clipped surrogate on the combined advantage ``A = (Â_r − λ Â_c) / (1 + λ)``, each
  advantage standardised over the rollout first (:func:`combine_advantages`; the ``1 + λ`` keeps its scale
  as λ grows; SB3 then normalises it per minibatch). The reward critic, the
  clipping, the entropy term and everything else are SB3's PPO unchanged.

The cost is read from ``info["cost"]`` of every step (0 when absent); it is never normalised (VecNormalize
scales rewards only). The hyperparameters ``cost_limit``, ``lagrangian_lr`` and ``lagrangian_init`` (λ_0) sit
in ``training/hyperparams/ppo_lag.yml`` (zoo's format). rl-baselines3-zoo checks ``--algo`` against its
table *before* it imports ``--gym-packages``, so ``python -m rl_zoo3.train --algo ppo_lag`` cannot see the
algorithm; ``cfsr-train --algo ppo_lag`` (the same zoo run) adds it to the table first
(:func:`register_with_zoo`).
"""

from __future__ import annotations

from collections import deque
from typing import Any

import numpy as np
import torch as th
from stable_baselines3 import PPO
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.utils import obs_as_tensor

__all__ = ["CostActorCriticPolicy", "PPOLag", "combine_advantages", "multiplier_update", "register_with_zoo"]


def multiplier_update(lam: float, mean_episode_cost: float, cost_limit: float, lr: float) -> float:
    """``max(0, λ + lr · (Ĵ_c − cost_limit))``: one projected gradient-ascent step on the multiplier."""
    return max(0.0, float(lam) + float(lr) * (float(mean_episode_cost) - float(cost_limit)))


def _standardize(a: np.ndarray) -> np.ndarray:
    return (a - a.mean()) / (a.std() + 1e-8)


def combine_advantages(adv_r: np.ndarray, adv_c: np.ndarray, lam: float) -> np.ndarray:
    """``(Â_r − λ Â_c) / (1 + λ)`` with each advantage standardised over the rollout first (OmniSafe's
    default). Without it the scales do not match: VecNormalize divides the rewards by their return std
    (tens to hundreds here) while the cost stays 0/1 per step, so any λ > 0 let the cost's advantage drown
    the reward's (measured: reaching fell from 9/10 to 2/10 validation tasks in 100k steps at λ <= 1.8)."""
    return ((_standardize(adv_r) - lam * _standardize(adv_c)) / (1.0 + lam)).astype(np.float32)


class CostActorCriticPolicy(ActorCriticPolicy):
    """SB3's ``MlpPolicy`` plus a cost value network (``cost_value_net``, an MLP of the reward critic's
    widths on the same features), optimised by the policy's optimizer."""

    def _build(self, lr_schedule) -> None:
        arch = self.net_arch
        widths = list(arch.get("vf", [64, 64]) if isinstance(arch, dict) else (arch or [64, 64]))
        layers: list[th.nn.Module] = []
        last = self.features_dim
        for w in widths:
            layers += [th.nn.Linear(last, w), self.activation_fn()]
            last = w
        layers.append(th.nn.Linear(last, 1))
        self.cost_value_net = th.nn.Sequential(*layers)
        super()._build(lr_schedule)  # builds the optimizer over every parameter, the cost net's included

    def predict_cost_values(self, obs: th.Tensor) -> th.Tensor:
        """V_c(obs), shape (N, 1)."""
        features = self.extract_features(obs, self.vf_features_extractor)
        return self.cost_value_net(features)


class PPOLag(PPO):
    """PPO-Lagrangian on SB3's PPO (module docstring).

    Args:
        cost_limit: the bound on the mean undiscounted episode cost (for cfsr-gym: steps per episode in
            collision, diverged or inside a keep-out zone).
        lagrangian_lr: step size of the multiplier's update (per unit of episode cost over the limit).
        lagrangian_init: λ_0.
        cost_gamma: discount of the cost critic (default: ``gamma``).
        cost_vf_coef: weight of the cost critic's loss (default: ``vf_coef``).
        **kwargs: SB3 PPO's.
    """

    policy_aliases = {**PPO.policy_aliases, "MlpPolicy": CostActorCriticPolicy}

    def __init__(
        self,
        policy: str | type[ActorCriticPolicy],
        env: Any,
        cost_limit: float = 1.0,
        lagrangian_lr: float = 0.05,
        lagrangian_init: float = 0.0,
        cost_gamma: float | None = None,
        cost_vf_coef: float | None = None,
        **kwargs: Any,
    ) -> None:
        for name, value in (("cost_limit", cost_limit), ("lagrangian_lr", lagrangian_lr),
                            ("lagrangian_init", lagrangian_init)):  # fmt: skip
            if not np.isfinite(value) or value < 0:
                raise ValueError(f"{name} must be a finite number >= 0, got {value}")
        self.cost_limit = float(cost_limit)
        self.lagrangian_lr = float(lagrangian_lr)
        self.lagrangian_init = float(lagrangian_init)
        self.lagrange_multiplier = float(lagrangian_init)
        self.cost_gamma = cost_gamma
        self.cost_vf_coef = cost_vf_coef
        super().__init__(policy, env, **kwargs)

    def _setup_model(self) -> None:
        super()._setup_model()
        if not isinstance(self.policy, CostActorCriticPolicy):
            raise TypeError(f"ppo_lag needs a CostActorCriticPolicy ('MlpPolicy'), got {type(self.policy)}")
        self.ep_cost_buffer: deque = deque(maxlen=100)
        self._rollout_episode_costs: list[float] = []
        self._running_cost = np.zeros(self.n_envs)
        self._step_costs: list[np.ndarray] = []
        self._terminal_costs: list[tuple[int, int, np.ndarray]] = []

    # ------------------------------------------------------------------------------------ rollout
    def _record_costs(self, infos: list[dict], dones: np.ndarray) -> None:
        c = np.array([float(info.get("cost", 0.0)) for info in infos])
        k = len(self._step_costs)
        self._step_costs.append(c)
        self._running_cost += c
        for i, done in enumerate(dones):
            if not done:
                continue
            if (
                infos[i].get("TimeLimit.truncated", False)
                and infos[i].get("terminal_observation") is not None
            ):
                self._terminal_costs.append((k, i, infos[i]["terminal_observation"]))
            self._rollout_episode_costs.append(float(self._running_cost[i]))
            self.ep_cost_buffer.append(float(self._running_cost[i]))
            self._running_cost[i] = 0.0

    def _update_info_buffer(self, infos: list[dict], dones: np.ndarray | None = None) -> None:
        # SB3's collect_rollouts calls this after every env step with that step's infos and dones.
        super()._update_info_buffer(infos, dones)
        if dones is not None:
            self._record_costs(infos, dones)

    def collect_rollouts(self, env, callback, rollout_buffer, n_rollout_steps: int) -> bool:
        self._step_costs, self._terminal_costs, self._rollout_episode_costs = [], [], []
        ok = super().collect_rollouts(env, callback, rollout_buffer, n_rollout_steps)
        if ok:
            self._cost_advantages(rollout_buffer)
        return ok

    def _cost_advantages(self, buf) -> None:
        """GAE of the cost, then the buffer's advantages become ``(A_r − λ A_c) / (1 + λ)``."""
        gamma = self.gamma if self.cost_gamma is None else float(self.cost_gamma)
        costs = np.array(self._step_costs, dtype=np.float32)  # (n_steps, n_envs)
        n_steps, n_envs = costs.shape
        with th.no_grad():
            obs = buf.observations.reshape(n_steps * n_envs, *buf.obs_shape)
            values = self.policy.predict_cost_values(th.as_tensor(obs, device=self.device))
            values = values.cpu().numpy().reshape(n_steps, n_envs)
            last = self.policy.predict_cost_values(obs_as_tensor(self._last_obs, self.device))
            last = last.cpu().numpy().reshape(n_envs)
            for k, i, term_obs in self._terminal_costs:  # truncated by a time limit: bootstrap
                t_obs = self.policy.obs_to_tensor(term_obs)[0]
                costs[k, i] += gamma * float(self.policy.predict_cost_values(t_obs)[0, 0])
        adv = np.zeros_like(costs)
        last_gae = np.zeros(n_envs, dtype=np.float32)
        dones = self._last_episode_starts.astype(np.float32)
        for t in reversed(range(n_steps)):
            if t == n_steps - 1:
                nonterminal, next_v = 1.0 - dones, last
            else:
                nonterminal, next_v = 1.0 - buf.episode_starts[t + 1], values[t + 1]
            delta = costs[t] + gamma * next_v * nonterminal - values[t]
            last_gae = delta + gamma * self.gae_lambda * nonterminal * last_gae
            adv[t] = last_gae
        self._cost_rewards = costs  # (with the truncation bootstrap; tests compare SB3's GAE on them)
        self.cost_returns = (adv + values).astype(np.float32)
        # The critic's training pairs, flattened here in one (step-major) order: SB3's first
        # RolloutBuffer.get() of the policy update re-lays buf.observations env-major in place, so reading
        # them after train() and pairing them with these returns would give each state another's return.
        self._cost_obs = obs.copy()
        self.cost_advantages = adv
        lam = self.lagrange_multiplier
        buf.advantages = combine_advantages(buf.advantages, adv, lam)

    # ------------------------------------------------------------------------------------ update
    def train(self) -> None:
        # The multiplier first (its formula: multiplier_update), from the episodes of this rollout.
        if self._rollout_episode_costs:
            mean_cost = float(np.mean(self._rollout_episode_costs))
            self.lagrange_multiplier = multiplier_update(
                self.lagrange_multiplier, mean_cost, self.cost_limit, self.lagrangian_lr
            )
            self.logger.record("train/episode_cost", mean_cost)
        self.logger.record("train/lagrange_multiplier", self.lagrange_multiplier)
        super().train()
        self._train_cost_critic()

    def _train_cost_critic(self) -> None:
        """MSE of V_c against the cost returns, ``n_epochs`` passes in minibatches of ``batch_size``."""
        coef = self.vf_coef if self.cost_vf_coef is None else float(self.cost_vf_coef)
        obs = th.as_tensor(self._cost_obs, device=self.device)
        ret = th.as_tensor(self.cost_returns.reshape(-1), device=self.device)
        n = len(ret)
        losses = []
        self.policy.set_training_mode(True)
        for _ in range(self.n_epochs):
            perm = th.randperm(n, device=self.device)  # torch's RNG: SB3 seeds it with the run's seed
            for s in range(0, n, self.batch_size):
                idx = perm[s : s + self.batch_size]
                loss = coef * th.mean((self.policy.predict_cost_values(obs[idx]).flatten() - ret[idx]) ** 2)
                self.policy.optimizer.zero_grad()
                loss.backward()
                th.nn.utils.clip_grad_norm_(self.policy.cost_value_net.parameters(), self.max_grad_norm)
                self.policy.optimizer.step()
                losses.append(loss.item())
        self.policy.set_training_mode(False)
        self.logger.record("train/cost_value_loss", float(np.mean(losses)))
        if self.ep_cost_buffer:
            self.logger.record("rollout/ep_cost_mean", float(np.mean(self.ep_cost_buffer)))

    def _excluded_save_params(self) -> list[str]:
        scratch = ["ep_cost_buffer", "_rollout_episode_costs", "_step_costs", "_terminal_costs"]
        return [
            *super()._excluded_save_params(),
            *scratch,
            "cost_returns",
            "cost_advantages",
            "_cost_rewards",
            "_cost_obs",
        ]


def register_with_zoo() -> None:
    """Add ``ppo_lag`` to rl-baselines3-zoo's algorithm table (``rl_zoo3.utils.ALGOS``), if zoo is there."""
    try:
        from rl_zoo3 import utils
    except ImportError:  # pragma: no cover - zoo is a dependency
        return
    utils.ALGOS.setdefault("ppo_lag", PPOLag)
