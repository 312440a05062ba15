"""VesselSafetyFilterSB3: the single filter's behaviour on SB3's DummyVecEnv/SubprocVecEnv."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

import pcbf_gym  # noqa: F401
from pcbf_gym.cbf import Vessel
from pcbf_gym.rl import VesselSafetyFilterSB3
from pcbf_gym.wrappers import VesselSafetyFilter

KW = {"lidar": {"n_rays": 64}}
FORWARD = np.array([1.0, 0.0, 0.0], np.float32)


def _make(env_id: str = "pcbf_gym/Go2NavWall-v0"):
    # "module:id" imports pcbf_gym (its registration) in subprocess workers too
    return lambda: gym.make(f"pcbf_gym:{env_id}", **KW)


def test_keeps_every_sub_env_off_the_wall_with_the_single_filters_info():
    venv = VesselSafetyFilterSB3(DummyVecEnv([_make(), _make()]))
    venv.seed(0)
    venv.reset()
    single = VesselSafetyFilter(gym.make("pcbf_gym/Go2NavWall-v0", **KW))
    single.reset(seed=0)
    _, _, _, _, ref = single.step(FORWARD)
    for _ in range(60):
        _, _, _, infos = venv.step(np.stack([FORWARD, FORWARD]))
        assert not any(info["collision"] for info in infos)
    assert set(infos[0]["safety"]) == set(ref["safety"])
    assert infos[0]["safety"]["intervened"]  # at the wall the filter slows the robot


def test_safe_actions_equal_the_single_filters_env_by_env():
    rng = np.random.default_rng(0)
    actions = rng.uniform([-1, -1, -2], [1, 1, 2], size=(40, 2, 3)).astype(np.float32)
    venv = VesselSafetyFilterSB3(DummyVecEnv([_make("pcbf_gym/Go2Nav-v0")] * 2), timing=False)
    venv.seed(3)
    venv.reset()
    singles = [VesselSafetyFilter(_make("pcbf_gym/Go2Nav-v0")(), timing=False) for _ in range(2)]
    for i, s in enumerate(singles):
        s.reset(seed=3 + i)
    for a in actions:
        _, _, dones, infos = venv.step(a)
        for i, s in enumerate(singles):
            _, _, term, trunc, info = s.step(a[i])
            np.testing.assert_array_equal(infos[i]["safety"]["u_safe"], info["safety"]["u_safe"])
            assert bool(dones[i]) == (term or trunc)
            if term or trunc:
                s.reset()


def test_works_on_subprocess_envs_with_a_barrier_and_a_cloud_callable():
    calls = []

    def cloud(env, obs, info):
        calls.append(env.max_cloud_points)  # attribute reads cross the process boundary
        return np.asarray(info["points_b"])

    venv = VesselSafetyFilterSB3(
        SubprocVecEnv([_make(), _make()]), barrier=Vessel(), cloud_source=cloud
    )
    venv.reset()
    for _ in range(5):
        _, _, _, infos = venv.step(np.stack([FORWARD, FORWARD]))
    assert "h" in infos[1]["safety"] and calls and set(calls) == {64}
    venv.close()


def test_rejects_what_it_cannot_filter():
    with pytest.raises(TypeError, match="SB3 VecEnv"):
        VesselSafetyFilterSB3(gym.make("pcbf_gym/Go2Nav-v0"))
    with pytest.raises(TypeError, match="Box action space"):
        VesselSafetyFilterSB3(DummyVecEnv([lambda: gym.make("CartPole-v1")]))
    venv = VesselSafetyFilterSB3(DummyVecEnv([_make()]))
    venv.reset()
    with pytest.raises(ValueError, match="actions must have shape"):
        venv.step(np.zeros((2, 3)))
