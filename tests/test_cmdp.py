"""CMDPStep: Safety-Gymnasium's six-value step, single and vector."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import pcbf_gym  # noqa: F401
from pcbf_gym.wrappers import CMDPStep, CMDPStepVec


class CostEcho(gym.Env):
    """Reports the action's first entry as the cost (and the step count as the reward)."""

    observation_space = gym.spaces.Box(-1.0, 1.0, (1,))
    action_space = gym.spaces.Box(-10.0, 10.0, (1,))

    def __init__(self, key: str = "cost", horizon: int = 3):
        self.key, self.horizon, self.t = key, horizon, 0

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return np.zeros(1, np.float32), {}

    def step(self, action):
        self.t += 1
        info = {self.key: float(action[0])} if self.key else {}
        return np.zeros(1, np.float32), float(self.t), False, self.t >= self.horizon, info


def test_six_values_with_the_envs_cost():
    env = CMDPStep(gym.make("pcbf_gym/Go2NavWall-v0", lidar={"n_rays": 64}))
    env.reset(seed=0)
    costs = []
    for _ in range(60):  # full speed into the wall: a contact ends the episode
        out = env.step(np.array([1.0, 0.0, 0.0], np.float32))
        assert len(out) == 6
        _, _, cost, terminated, truncated, info = out
        assert cost == info["cost"] and isinstance(cost, float)
        costs.append(cost)
        if terminated or truncated:
            break
    assert costs[-1] == 1.0 and info["collision"] and sum(costs[:-1]) == 0.0


def test_vector_version_batches_the_costs():
    venv = CMDPStepVec(gym.vector.SyncVectorEnv([CostEcho for _ in range(3)]))
    venv.reset(seed=0)
    _, reward, cost, *_ = venv.step(np.array([[0.0], [1.0], [2.5]]))
    assert cost.shape == (3,) and cost.dtype == np.float64
    np.testing.assert_array_equal(cost, [0.0, 1.0, 2.5])
    np.testing.assert_array_equal(reward, [1.0, 1.0, 1.0])


def test_vector_cost_is_zero_where_no_env_reported_one():
    venv = CMDPStepVec(gym.vector.SyncVectorEnv([CostEcho, lambda: CostEcho(key="")]))
    venv.reset(seed=0)
    _, _, cost, *_ = venv.step(np.array([[3.0], [4.0]]))
    np.testing.assert_array_equal(cost, [3.0, 0.0])


def test_missing_or_bad_costs_are_errors():
    with pytest.raises(KeyError, match="cost_key"):
        CMDPStep(CostEcho(key="")).step(np.zeros(1))
    env = CMDPStep(CostEcho())
    env.reset()
    with pytest.raises(ValueError, match="finite"):
        env.step(np.array([math.nan]))
    with pytest.raises(ValueError, match="cost_key"):
        CMDPStep(CostEcho(), cost_key="")
    venv = CMDPStepVec(gym.vector.SyncVectorEnv([lambda: CostEcho(key="")]))
    venv.reset(seed=0)
    with pytest.raises(KeyError, match="cost"):
        venv.step(np.zeros((1, 1)))


def test_custom_cost_key():
    env = CMDPStep(CostEcho(key="penalty"), cost_key="penalty")
    env.reset()
    assert env.step(np.array([0.5]))[2] == 0.5
