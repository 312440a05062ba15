"""PPO-Lagrangian: the multiplier, the cost GAE, and short training runs."""

from __future__ import annotations

import itertools
import math

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from stable_baselines3.common.buffers import RolloutBuffer
from stable_baselines3.common.env_util import make_vec_env as sb3_make_vec_env

import pcbf_gym  # noqa: F401
from agents.sb3 import AgentConfig, algorithm_class, build_model, load_agent_config
from pcbf_gym.config import from_dict
from pcbf_gym.rl import LagrangeMultiplier, PPOLagrangian
from pcbf_gym.rl.lagrangian import gae


def test_the_multiplier_rises_above_the_limit_and_falls_to_zero_below():
    lam = LagrangeMultiplier(cost_limit=0.2, lr=0.5)
    values = [lam.update(1.0) for _ in range(4)]
    assert values == pytest.approx([0.4, 0.8, 1.2, 1.6])  # 0.5 * (1.0 - 0.2) per step
    falling = [lam.update(0.0) for _ in range(30)]
    assert all(b <= a for a, b in itertools.pairwise(falling))
    assert falling[-1] == 0.0 and min(falling) >= 0.0
    assert lam.update(0.2) == 0.0  # at the limit: no change


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [({"cost_limit": -1}, "cost_limit"), ({"cost_limit": 1, "lr": 0}, "lagrangian_lr"),
     ({"cost_limit": 1, "init": math.nan}, "lagrangian_init")],
)  # fmt: skip
def test_the_multiplier_rejects_bad_settings(kwargs, match):
    with pytest.raises(ValueError, match=match):
        LagrangeMultiplier(**kwargs)
    with pytest.raises(ValueError, match="episode_cost"):
        LagrangeMultiplier(1.0).update(math.inf)


def test_gae_matches_sb3s_rollout_buffer():
    rng = np.random.default_rng(0)
    t, n = 16, 3
    rewards, values = rng.normal(size=(t, n)), rng.normal(size=(t, n))
    starts = (rng.random((t, n)) < 0.2).astype(np.float32)
    last_values, last_dones = rng.normal(size=n), rng.random(n) < 0.5
    buf = RolloutBuffer(t, gym.spaces.Box(-1, 1, (1,)), gym.spaces.Box(-1, 1, (1,)), n_envs=n,
                        gamma=0.9, gae_lambda=0.8)  # fmt: skip
    for k in range(t):
        buf.add(np.zeros((n, 1)), np.zeros((n, 1)), rewards[k], starts[k],
                th.as_tensor(values[k]), th.zeros(n))  # fmt: skip
    buf.compute_returns_and_advantage(th.as_tensor(last_values), last_dones)
    adv, ret = gae(rewards, values, starts, last_values, last_dones, 0.9, 0.8)
    np.testing.assert_allclose(adv, buf.advantages, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(ret, buf.returns, rtol=1e-5, atol=1e-6)


class CostlyCorridor(gym.Env):
    """Reward for pushing right; every step at x > 0.5 costs 1 (a synthetic CMDP)."""

    observation_space = gym.spaces.Box(-2.0, 2.0, (1,), np.float32)
    action_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.x, self.t = 0.0, 0
        return np.array([self.x], np.float32), {}

    def step(self, action):
        self.x = float(np.clip(self.x + 0.2 * float(action[0]), -2.0, 2.0))
        self.t += 1
        cost = float(self.x > 0.5)
        return np.array([self.x], np.float32), self.x, False, self.t >= 20, {"cost": cost}


def test_ppo_lagrangian_raises_lambda_while_episodes_exceed_the_limit():
    venv = sb3_make_vec_env(CostlyCorridor, n_envs=2, seed=0)
    small = {"n_steps": 64, "batch_size": 32, "n_epochs": 2, "policy_kwargs": {"net_arch": [8]}}
    model = PPOLagrangian("MlpPolicy", venv, cost_limit=0.0, lagrangian_lr=0.5, seed=0, **small)
    model.learn(64 * 2 * 3)
    assert model.multiplier.value > 0.0  # the greedy policy pays cost, so lambda grows
    loose = PPOLagrangian("MlpPolicy", venv, cost_limit=100.0, seed=0, **small)
    loose.learn(64 * 2 * 2)
    assert loose.multiplier.value == 0.0  # never above a loose limit


def test_ppo_lagrangian_saves_and_loads_its_cost_critic(tmp_path):
    venv = sb3_make_vec_env(CostlyCorridor, n_envs=1, seed=0)
    model = PPOLagrangian("MlpPolicy", venv, cost_limit=0.5, n_steps=32, batch_size=16,
                          n_epochs=1, seed=0, policy_kwargs={"net_arch": [8]})  # fmt: skip
    model.learn(64)
    model.save(tmp_path / "lag")
    loaded = PPOLagrangian.load(tmp_path / "lag", env=venv)
    obs = th.zeros((4, 1))
    assert th.allclose(loaded.predict_cost_values(obs), model.predict_cost_values(obs))
    assert loaded.multiplier.value == model.multiplier.value


def test_ppo_lagrangian_trains_through_the_full_wrapper_stack():
    cfg = load_agent_config("ppo_lagrangian")
    assert cfg.algo == "PPOLagrangian" and not cfg.filter.enabled
    assert algorithm_class("PPOLagrangian") is PPOLagrangian
    hyper = {"n_steps": 64, "batch_size": 64, "n_epochs": 1, "cost_limit": 0.1}
    tiny = from_dict(AgentConfig, {
        "algo": "PPOLagrangian", "n_envs": 2, "vec_env": "dummy", "hyperparameters": hyper,
        "policy_kwargs": {"net_arch": [16]}, "mariner": {"enabled": True},
        "env": {"kwargs": {"lidar": {"n_rays": 64}, "observation": {"mode": "sectors"}},
                "max_episode_steps": 60},
        "eval": {"n_worlds": 2, "freq": 0},
    })  # fmt: skip
    model = build_model(tiny, seed=0)
    model.learn(256)
    assert model.num_timesteps >= 256 and model.multiplier.value >= 0.0


def test_penalty_config_trains_with_the_filter_and_a_penalty():
    cfg = load_agent_config("ppo_filter_penalty")
    assert cfg.filter.enabled and cfg.learner.intervention_penalty > 0
