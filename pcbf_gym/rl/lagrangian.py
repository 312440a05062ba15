"""PPO-Lagrangian on Stable-Baselines3: constrained RL against a per-episode cost limit.

The constrained problem: maximise the expected return subject to the expected episode
cost ``J_c`` (here: the number of contact steps, ``info["cost"]``) staying below a limit
``d``. PPO-Lagrangian solves its Lagrangian relaxation ``max_pi min_{lam >= 0} J_r -
lam (J_c - d)`` by alternating a PPO step on the policy, with the advantage
``(A_r - lam A_c) / (1 + lam)``, and a projected gradient step on the multiplier,
``lam <- max(0, lam + lr_lam (J_c - d))``. ``A_c`` comes from a separate cost critic
(its own features extractor and MLP, its own optimiser), fitted to GAE cost returns.

The anchor of constrained RL on Safety-Gymnasium (OmniSafe's ``PPOLag``) is this
algorithm; OmniSafe itself cannot be installed beside Gymnasium 1.x, hence this
implementation on SB3's PPO. Everything of PPO is kept (clipping, value loss, entropy,
KL early stop, SDE); the costs are read from ``info[cost_key]`` through SB3's callback
hook, so no part of SB3's rollout loop is rewritten.

Example:
    >>> model = PPOLagrangian("MultiInputPolicy", env, cost_limit=1.0)  # doctest: +SKIP
    >>> model.learn(100_000)                                            # doctest: +SKIP
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch as th
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback, CallbackList
from stable_baselines3.common.preprocessing import preprocess_obs
from stable_baselines3.common.torch_layers import create_mlp
from stable_baselines3.common.utils import obs_as_tensor
from torch import nn
from torch.nn import functional as F

from pcbf_gym.utils import checks

__all__ = ["LagrangeMultiplier", "PPOLagrangian", "gae"]


class LagrangeMultiplier:
    """The multiplier ``lam >= 0`` of the cost constraint, updated by projected ascent.

    Args:
        cost_limit: ``d``, the budget of expected cost per episode (>= 0).
        lr: Step size of the ascent, per unit of constraint violation (> 0).
        init: Starting value (>= 0).
    """

    def __init__(self, cost_limit: float, lr: float = 0.05, init: float = 0.0) -> None:
        self.cost_limit = checks.nonnegative("cost_limit", cost_limit)
        self.lr = checks.positive("lagrangian_lr", lr)
        self.value = checks.nonnegative("lagrangian_init", init)

    def update(self, episode_cost: float) -> float:
        """One ascent step for a measured mean episode cost ``J_c``; returns the new value."""
        violation = checks.finite("episode_cost", episode_cost) - self.cost_limit
        self.value = max(0.0, self.value + self.lr * violation)
        return self.value


def gae(
    rewards: np.ndarray,
    values: np.ndarray,
    episode_starts: np.ndarray,
    last_values: np.ndarray,
    last_dones: np.ndarray,
    gamma: float,
    lam: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Generalised advantage estimates and returns of a ``(T, N)`` rollout.

    The same recursion as SB3's ``RolloutBuffer.compute_returns_and_advantage``:
    ``episode_starts[t]`` marks that step ``t`` began an episode, ``last_dones`` that the
    rollout's last step ended one.

    Returns:
        ``(advantages, returns)``, each ``(T, N)`` float32.
    """
    n_steps = rewards.shape[0]
    adv = np.zeros_like(rewards, dtype=np.float32)
    last = np.zeros(rewards.shape[1], dtype=np.float32)
    for t in reversed(range(n_steps)):
        if t == n_steps - 1:
            nonterminal, next_values = 1.0 - last_dones.astype(np.float32), last_values
        else:
            nonterminal, next_values = 1.0 - episode_starts[t + 1], values[t + 1]
        delta = rewards[t] + gamma * next_values * nonterminal - values[t]
        last = delta + gamma * lam * nonterminal * last
        adv[t] = last
    return adv, adv + values


class _CostRecorder(BaseCallback):
    """Reads each step's costs (and finished episodes' totals) from ``infos``."""

    def __init__(self, algo: PPOLagrangian) -> None:
        super().__init__()
        self.algo = algo

    def _on_rollout_start(self) -> None:
        self.algo._rollout_costs = []

    def _on_step(self) -> bool:
        infos, dones = self.locals["infos"], self.locals["dones"]
        algo = self.algo
        if any(algo.cost_key not in info for info in infos):
            raise KeyError(
                f"PPOLagrangian needs info[{algo.cost_key!r}] from every env step "
                "(pcbf_gym's envs report it; pass cost_key= for another key)"
            )
        cost = np.array([float(info[algo.cost_key]) for info in infos], dtype=np.float32)
        algo._episode_cost += cost
        for i, done in enumerate(dones):
            if not done:
                continue
            if infos[i].get("TimeLimit.truncated", False) and "terminal_observation" in infos[i]:
                terminal = algo.policy.obs_to_tensor(infos[i]["terminal_observation"])[0]
                cost[i] += algo.gamma * float(algo.predict_cost_values(terminal)[0])
            algo._finished_costs.append(float(algo._episode_cost[i]))
            algo._episode_cost[i] = 0.0
        algo._rollout_costs.append(cost)
        algo._last_dones = np.asarray(dones)
        return True


class PPOLagrangian(PPO):
    """PPO with a cost critic and a Lagrange multiplier (see the module docstring).

    Args:
        policy: As for :class:`stable_baselines3.PPO` (e.g. ``"MultiInputPolicy"``).
        env: As for :class:`stable_baselines3.PPO`.
        cost_limit: Budget ``d`` of expected cost per episode (contact steps), >= 0.
        lagrangian_lr: Step size of the multiplier's ascent (> 0).
        lagrangian_init: The multiplier's starting value (>= 0).
        cost_key: The info key of the per-step cost.
        **kwargs: Everything else :class:`~stable_baselines3.PPO` takes.

    The logger records ``lagrangian/lambda``, ``lagrangian/episode_cost`` (mean over
    the episodes finished in the rollout) and ``train/cost_value_loss``.
    """

    def __init__(
        self,
        policy: Any,
        env: Any,
        cost_limit: float = 1.0,
        lagrangian_lr: float = 0.05,
        lagrangian_init: float = 0.0,
        cost_key: str = "cost",
        **kwargs: Any,
    ) -> None:
        self.multiplier = LagrangeMultiplier(cost_limit, lagrangian_lr, lagrangian_init)
        self.cost_key = cost_key
        super().__init__(policy, env, **kwargs)

    def _setup_model(self) -> None:
        super()._setup_model()
        arch = self.policy.net_arch
        vf_arch = arch["vf"] if isinstance(arch, dict) else arch
        extractor = self.policy.make_features_extractor()
        head = create_mlp(extractor.features_dim, 1, list(vf_arch), self.policy.activation_fn)
        self.cost_critic = nn.ModuleDict({"features": extractor, "head": nn.Sequential(*head)}).to(
            self.device
        )
        self.cost_optimizer = th.optim.Adam(self.cost_critic.parameters(), lr=self.lr_schedule(1))
        self._episode_cost = np.zeros(self.n_envs, dtype=np.float32)
        self._finished_costs: list[float] = []
        self._rollout_costs: list[np.ndarray] = []
        self._last_dones = np.zeros(self.n_envs, dtype=bool)
        self._cost_rng = np.random.default_rng(self.seed)

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "cost_critic", "cost_optimizer"]

    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        state_dicts, tensors = super()._get_torch_save_params()
        return [*state_dicts, "cost_critic", "cost_optimizer"], tensors

    def predict_cost_values(self, obs: Any) -> th.Tensor:
        """``(B,)`` cost values ``V_c(obs)`` of a batch of observation tensors."""
        with th.no_grad():
            return self._cost_values(obs)

    def _cost_values(self, obs: Any) -> th.Tensor:
        pre = preprocess_obs(obs, self.observation_space, self.policy.normalize_images)
        return self.cost_critic["head"](self.cost_critic["features"](pre)).flatten()

    def learn(self, total_timesteps: int, callback: Any = None, **kwargs: Any) -> PPOLagrangian:
        """As :meth:`PPO.learn`; the cost recorder runs before the user's callbacks."""
        recorder = _CostRecorder(self)
        if callback is None:
            cb: BaseCallback = recorder
        else:
            cb = CallbackList([recorder, *(callback if isinstance(callback, list) else [callback])])
        return super().learn(total_timesteps, callback=cb, **kwargs)

    def train(self) -> None:
        """Multiplier step, combined advantages, PPO's update, then the cost critic's."""
        buf = self.rollout_buffer
        # Flattened time-major now: PPO's minibatching reorders the buffer's arrays.
        obs = self._flat_observations()
        costs = np.stack(self._rollout_costs)
        cost_values = self.predict_cost_values(obs_as_tensor(obs, self.device)).cpu().numpy()
        last_obs = obs_as_tensor(self._last_obs, self.device)
        last_cost_values = self.predict_cost_values(last_obs).cpu().numpy()
        cost_adv, cost_returns = gae(
            costs, cost_values.reshape(costs.shape), buf.episode_starts, last_cost_values,
            self._last_dones, self.gamma, self.gae_lambda,
        )  # fmt: skip
        if self._finished_costs:
            mean_cost = float(np.mean(self._finished_costs))
            self.multiplier.update(mean_cost)
            self.logger.record("lagrangian/episode_cost", mean_cost)
            self._finished_costs = []
        lam = self.multiplier.value
        self.logger.record("lagrangian/lambda", lam)
        buf.advantages = ((buf.advantages - lam * cost_adv) / (1.0 + lam)).astype(np.float32)
        super().train()
        self._train_cost_critic(obs, cost_returns.reshape(-1))

    def _flat_observations(self) -> Any:
        """The rollout's observations as ``(T * N, ...)`` arrays, time-major."""
        buf = self.rollout_buffer
        n = buf.buffer_size * buf.n_envs
        obs = buf.observations
        if isinstance(obs, dict):
            return {k: v.reshape(n, *v.shape[2:]) for k, v in obs.items()}
        return obs.reshape(n, *obs.shape[2:])

    def _train_cost_critic(self, obs: Any, cost_returns: np.ndarray) -> None:
        """Regress ``V_c`` on the GAE cost returns: ``n_epochs`` of shuffled minibatches."""
        n = len(cost_returns)
        target = th.as_tensor(cost_returns, device=self.device)
        losses = []
        for _ in range(self.n_epochs):
            order = self._cost_rng.permutation(n)
            for idx in np.array_split(order, max(1, n // self.batch_size)):
                batch = {k: v[idx] for k, v in obs.items()} if isinstance(obs, dict) else obs[idx]
                loss = F.mse_loss(self._cost_values(obs_as_tensor(batch, self.device)), target[idx])
                self.cost_optimizer.zero_grad()
                loss.backward()
                th.nn.utils.clip_grad_norm_(self.cost_critic.parameters(), self.max_grad_norm)
                self.cost_optimizer.step()
                losses.append(loss.item())
        self.logger.record("train/cost_value_loss", float(np.mean(losses)))
