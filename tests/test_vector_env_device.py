"""``Go2NavVecEnv(rng="device")``: worlds from a device pool, no host round trip per step.

Env ``i``'s episode ``e`` plays the pool world ``device_world_ids(config, s + i, [e])``
and equals the single env reset with that ``world_id``; steps (autoresets included) run
under :func:`~pcbf_gym.utils.host_sync.forbid_host_sync`.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch

import pcbf_gym  # noqa: F401  (registers the ids)
from pcbf_gym.utils.counter_rng import counter_index, hash32, seed32
from pcbf_gym.utils.host_sync import HostSyncError, forbid_host_sync
from pcbf_gym.vector import Go2NavVecEnv
from pcbf_gym.vector.draws import device_world_ids

ID = "pcbf_gym/Go2Nav-v0"
WORLD = {"id_range": (40, 56)}


def test_counter_draws_agree_numpy_torch_and_spread():
    seeds = np.arange(5000, dtype=np.int64) * 7919 % (2**32)
    counters = np.arange(5000, dtype=np.int64) % 13
    a = counter_index(seeds, counters, 97, "world")
    b = counter_index(torch.from_numpy(seeds), torch.from_numpy(counters), 97, "world")
    np.testing.assert_array_equal(a, b.numpy())
    assert a.min() >= 0 and a.max() < 97
    counts = np.bincount(a, minlength=97)
    assert counts.min() > 20 and counts.max() < 90  # ~52 each: no value dominates
    x = np.array([0, 1, 2**32 - 1], np.int64)
    np.testing.assert_array_equal(hash32(x), hash32(torch.from_numpy(x)).numpy())
    assert hash32(x).max() < 2**32 and seed32(2**64 + 3) == seed32(3) ^ 1
    for bad in (-1, 1.5, True):
        with pytest.raises(ValueError, match="seed"):
            seed32(bad)
    with pytest.raises(ValueError, match="n must"):
        counter_index(seeds, counters, 0, "world")
    with pytest.raises(ValueError, match="stream"):
        counter_index(seeds, counters, 4, "noise")


def test_worlds_follow_the_counter_draw_and_match_the_single_env():
    """Each episode's world, start and first scan are the single env's for that world id."""
    n, seed = 4, 11
    vec = Go2NavVecEnv(n, rng="device", world=WORLD, max_episode_steps=5)
    assert vec.rng == "device" and len(vec.world_pool) == 16
    single = gym.make(ID, world=WORLD)
    obs_v, info_v = vec.reset(seed=seed)
    for episode in range(3):
        for i in range(n):
            want = device_world_ids(vec.config, seed + i, [episode])[0]
            assert int(info_v["world_id"][i]) == want and 40 <= want < 56
            obs, info = single.reset(seed=0, options={"world_id": want})
            np.testing.assert_allclose(info_v["pose"][i].numpy(), info["pose"], atol=1e-9)
            mask = info_v["points_b_mask"][i].numpy()
            np.testing.assert_allclose(info_v["points_b"][i].numpy()[mask], info["points_b"],
                                       atol=1e-4)  # fmt: skip
            np.testing.assert_allclose(obs_v["goal"][i].numpy(), obs["goal"], atol=1e-5)
        for _ in range(6):  # 5 steps end the episode, the 6th resets (NEXT_STEP)
            obs_v, _, _, _, info_v = vec.step(torch.zeros((n, 3)))


def test_steps_match_the_single_env_across_autoresets():
    """Same actions: the same observations, rewards and terminations, episode after episode."""
    n, seed = 3, 5
    vec = Go2NavVecEnv(n, rng="device", world=WORLD, max_episode_steps=12)
    singles = [gym.make(ID, world=WORLD, max_episode_steps=12) for _ in range(n)]
    obs_v, info_v = vec.reset(seed=seed)
    for i, env in enumerate(singles):
        env.reset(seed=0, options={"world_id": int(info_v["world_id"][i])})
    rng = np.random.default_rng(0)
    done, resets = np.zeros(n, bool), 0
    for _ in range(40):
        acts = rng.uniform(-1.0, 1.0, (n, 3)).astype(np.float32)
        obs_v, rew_v, term_v, trunc_v, info_v = vec.step(acts)
        for i, env in enumerate(singles):
            if done[i]:
                obs, _ = env.reset(options={"world_id": int(info_v["world_id"][i])})
                rew, term, trunc, resets = 0.0, False, False, resets + 1
            else:
                obs, rew, term, trunc, _ = env.step(acts[i])
            for k, v in obs.items():
                np.testing.assert_allclose(obs_v[k][i].numpy(), v, atol=1e-4, err_msg=k)
            assert rew_v[i].item() == pytest.approx(rew, abs=1e-4)
            assert bool(term_v[i]) == term and bool(trunc_v[i]) == trunc
            done[i] = term or trunc
    assert resets >= n


@pytest.mark.parametrize("mode", ["NextStep", "SameStep"])
@pytest.mark.parametrize("body", ["kinematic", "legged"])
def test_step_makes_no_host_round_trip(mode, body):
    """Autoresets, non-finite actions, noise and every info entry stay on the device."""
    kw = {"physics": "warp"} if body == "legged" else {
        "robot": {"noise_std": (0.05, 0.05, 0.1), "tau": 0.05},
        "lidar": {"n_rays": 128, "range_noise_std": 0.01, "dropout_prob": 0.1},
    }  # fmt: skip
    n = 4
    vec = Go2NavVecEnv(n, rng="device", world=WORLD, max_episode_steps=3, autoreset_mode=mode,
                       body=body, **kw)  # fmt: skip
    vec.reset(seed=0)
    a = torch.zeros((n, 3), dtype=torch.float64)
    a[:, 0] = 2.0  # beyond the box: clipped
    a[1, 2] = float("nan")
    episodes = vec._draws.episode.clone()
    with forbid_host_sync():
        for _ in range(7):
            obs, _, term, trunc, info = vec.step(a)
    assert all(isinstance(v, torch.Tensor) for v in obs.values())
    tensors = {k: v for k, v in info.items() if k not in ("final_obs", "final_info")}
    assert all(isinstance(v, torch.Tensor) for v in tensors.values()), [
        k for k, v in tensors.items() if not isinstance(v, torch.Tensor)]  # fmt: skip
    assert bool((vec._draws.episode > episodes).all())  # every env autoreset
    assert bool(info["action_nonfinite"][1]) or bool(term[1] | trunc[1])
    assert not bool(info["action_nonfinite"][[0, 2, 3]].any())


def test_nonfinite_action_stops_the_env_and_raise_mode_raises():
    vec = Go2NavVecEnv(2, rng="device", world=WORLD)
    vec.reset(seed=1)
    a = torch.tensor([[0.5, 0.0, 0.0], [float("inf"), 0.0, 1.0]])
    _, _, _, _, info = vec.step(a)
    assert info["action_nonfinite"].tolist() == [False, True]
    np.testing.assert_array_equal(info["action_applied"][1].numpy(), 0.0)
    np.testing.assert_allclose(info["action_applied"][0].numpy(), [0.5, 0.0, 0.0])
    strict = Go2NavVecEnv(2, rng="device", world=WORLD, action_mode="raise")
    strict.reset(seed=1)
    with pytest.raises(ValueError, match=r"envs \[1\] are not"):
        strict.step(a)
    host = Go2NavVecEnv(2, world=WORLD)
    host.reset(seed=1)
    with pytest.raises(ValueError, match="finite"):
        host.step(a)


def test_device_rng_needs_a_finite_world_set():
    with pytest.raises(ValueError, match="id_range"):
        Go2NavVecEnv(2, rng="device")
    with pytest.raises(ValueError, match="id_range"):
        Go2NavVecEnv(2, rng="device", world={"id_range": (0, 10**6)})
    with pytest.raises(ValueError, match="rng"):
        Go2NavVecEnv(2, rng="gpu")
    wall = Go2NavVecEnv(2, rng="device", world={"source": "wall"})
    _, info = wall.reset(seed=0)
    assert info["world_id"].tolist() == [0, 0]


def test_reset_options_and_reseeding():
    """world_id options load on the host (outside the pool too); seeds restart episode 0."""
    vec = Go2NavVecEnv(2, rng="device", world=WORLD)
    _, info = vec.reset(seed=3, options={"world_id": [100, None]})
    assert int(info["world_id"][0]) == 100
    assert int(info["world_id"][1]) == device_world_ids(vec.config, 4, [0])[0]
    _, again = vec.reset(seed=3)
    assert again["world_id"].tolist() == [device_world_ids(vec.config, s, [0])[0] for s in (3, 4)]
    _, nxt = vec.reset()
    assert nxt["world_id"].tolist() == [device_world_ids(vec.config, s, [1])[0] for s in (3, 4)]
    first = Go2NavVecEnv(2, rng="device", world=WORLD)
    _, unseeded = first.reset()
    assert all(40 <= w < 56 for w in unseeded["world_id"].tolist())


def test_forbid_host_sync_catches_the_host_mode_step():
    """The guard sees the host mode's per-step reads (what rng='device' removes)."""
    vec = Go2NavVecEnv(2, world=WORLD)
    vec.reset(seed=0)
    with pytest.raises(HostSyncError), forbid_host_sync():
        vec.step(torch.zeros((2, 3)))
