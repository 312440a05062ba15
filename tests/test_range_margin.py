"""The safety filter's range margin: rays shortened toward the sensor before the barrier."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from cloud_stub import CloudEnv

import pcbf_gym  # noqa: F401
from pcbf_gym.config import ConfigError, from_dict
from pcbf_gym.sensors.point_cloud import shorten_rays
from pcbf_gym.wrappers import SafetyFilterConfig, VesselSafetyFilter, VesselSafetyFilterVec

ORIGIN = np.array([0.1, -0.2, 0.25])
NOISY = {"lidar": {"n_rays": 128, "range_noise_std": 0.02, "dropout_prob": 0.3}}


def test_points_move_along_their_rays_by_exactly_the_margin():
    rng = np.random.default_rng(0)
    pts = rng.uniform(-3.0, 3.0, (200, 3))
    out = shorten_rays(pts, ORIGIN, 0.15)
    r0 = np.linalg.norm(pts - ORIGIN, axis=1)
    r1 = np.linalg.norm(out - ORIGIN, axis=1)
    far = r0 > 0.15
    assert far.sum() > 190
    np.testing.assert_allclose(r1[far], r0[far] - 0.15, atol=1e-12)
    unit0 = (pts - ORIGIN)[far] / r0[far, None]
    unit1 = (out - ORIGIN)[far] / r1[far, None]
    np.testing.assert_allclose(unit1, unit0, atol=1e-12)  # same ray, same side
    np.testing.assert_array_equal(out[~far], np.broadcast_to(ORIGIN, out[~far].shape))


def test_points_within_the_margin_stop_at_the_origin():
    pts = np.array([[0.1, -0.2, 0.25], [0.15, -0.2, 0.25], [0.3, -0.2, 0.25]], np.float32)
    out = shorten_rays(pts, ORIGIN, 0.2)
    np.testing.assert_allclose(out, np.array([ORIGIN, ORIGIN, ORIGIN], np.float32))
    assert out.dtype == np.float32


def test_batches_shorten_like_single_clouds_and_zero_is_the_identity():
    rng = np.random.default_rng(1)
    batch = rng.uniform(-2.0, 2.0, (4, 30, 3)).astype(np.float32)
    out = shorten_rays(batch, ORIGIN, 0.05)
    for b in range(4):
        np.testing.assert_array_equal(out[b], shorten_rays(batch[b], ORIGIN, 0.05))
    assert shorten_rays(batch, ORIGIN, 0.0) is batch
    nan = shorten_rays(np.array([[np.nan, 0.0, 0.0]]), ORIGIN, 0.1)
    assert np.isnan(nan).all()  # left for the barrier to reject, never made finite


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"margin": -0.1}, "margin"),
        ({"margin": np.inf}, "margin"),
        ({"margin": np.nan}, "margin"),
        ({"origin_b": (0.0, 0.0)}, "origin_b"),
        ({"origin_b": (0.0, np.nan, 0.0)}, "origin_b"),
        ({"points_b": np.zeros((4, 2))}, "points_b"),
    ],
)
def test_shorten_rays_rejects_bad_input(kwargs, match):
    args = {"points_b": np.ones((4, 3)), "origin_b": ORIGIN, "margin": 0.1} | kwargs
    with pytest.raises(ValueError, match=match):
        shorten_rays(**args)


@pytest.mark.parametrize("bad", [-0.01, np.nan, np.inf, "big", True, None])
def test_a_bad_range_margin_is_a_config_error_naming_the_field(bad):
    with pytest.raises(ConfigError, match=r"SafetyFilterConfig\.range_margin"):
        SafetyFilterConfig(range_margin=bad)
    with pytest.raises(ConfigError, match="range_margin_k"):
        SafetyFilterConfig(range_margin_k=0.0)


def test_the_margin_is_read_from_yaml_values():
    assert from_dict(SafetyFilterConfig, {"range_margin": 0}).range_margin == 0.0
    assert isinstance(from_dict(SafetyFilterConfig, {"range_margin": 0}).range_margin, float)
    assert SafetyFilterConfig().range_margin == "auto"


def test_auto_uses_k_times_the_envs_declared_noise():
    env = gym.make("pcbf_gym/Go2Nav-v0", **NOISY)
    assert env.unwrapped.range_noise_std == 0.02
    assert VesselSafetyFilter(env).core.range_margin == pytest.approx(0.06)
    assert VesselSafetyFilter(env, range_margin_k=2.0).core.range_margin == pytest.approx(0.04)
    assert VesselSafetyFilter(env, range_margin=0.1).core.range_margin == 0.1
    exact = gym.make("pcbf_gym/Go2Nav-v0", lidar={"n_rays": 64})
    assert VesselSafetyFilter(exact).core.range_margin == 0.0
    with pytest.warns(UserWarning, match="control period"):
        assert VesselSafetyFilter(CloudEnv()).core.range_margin == 0.0  # declares no noise
    vec = gym.make_vec("pcbf_gym/Go2Nav-v0", num_envs=2, vectorization_mode="sync", **NOISY)
    assert VesselSafetyFilterVec(vec).range_margin == pytest.approx(0.06)


def test_the_barrier_and_the_hold_check_see_the_shortened_cloud():
    """A margin equals feeding the margin-free filter the shortened cloud, bit for bit."""
    env = gym.make("pcbf_gym/Go2Nav-v0", **NOISY)
    shifted = VesselSafetyFilter(env, timing=False)
    origin = env.unwrapped.cloud_origin_b

    def by_hand(_env, _obs, info):
        return shorten_rays(info["points_b"], origin, 0.06)

    ref = VesselSafetyFilter(
        gym.make("pcbf_gym/Go2Nav-v0", **NOISY), cloud_source=by_hand, range_margin=0.0,
        timing=False,
    )  # fmt: skip
    _, info = shifted.reset(seed=4, options={"world_id": 2})
    ref.reset(seed=4, options={"world_id": 2})
    np.testing.assert_array_equal(shifted.core.cloud, shorten_rays(info["points_b"], origin, 0.06))
    rng = np.random.default_rng(2)
    for _ in range(30):
        a = (rng.uniform(-1, 1, 3) * [1.0, 1.0, 2.0]).astype(np.float32)
        _, _, t, tr, si = shifted.step(a)
        _, _, _, _, ri = ref.step(a)
        for key in ("h", "u_safe", "h_hold_min", "hold_status"):
            np.testing.assert_array_equal(si["safety"][key], ri["safety"][key])
        if t or tr:
            break


def test_zero_margin_leaves_the_filter_bit_identical():
    """No noise declared: ``"auto"`` is 0, and the filter's cloud is the env's own array."""
    envs = [gym.make("pcbf_gym/Go2Nav-v0", lidar={"n_rays": 128}) for _ in range(2)]
    auto = VesselSafetyFilter(envs[0], timing=False)
    zero = VesselSafetyFilter(envs[1], range_margin=0.0, timing=False)
    _, info = auto.reset(seed=1)
    zero.reset(seed=1)
    assert auto.core.cloud is np.asarray(info["points_b"])  # untouched, not a copy
    for a in np.random.default_rng(3).uniform(-1, 1, (20, 3)).astype(np.float32):
        _, _, _, _, ia = auto.step(a)
        _, _, _, _, iz = zero.step(a)
        assert ia["safety"].keys() == iz["safety"].keys()
        for key in ia["safety"]:
            np.testing.assert_array_equal(ia["safety"][key], iz["safety"][key])


def test_single_vec_and_sb3_filters_agree_with_a_margin():
    from stable_baselines3.common.vec_env import DummyVecEnv

    from pcbf_gym.rl import VesselSafetyFilterSB3

    seeds = [5, 6]
    vec = VesselSafetyFilterVec(
        gym.make_vec("pcbf_gym/Go2Nav-v0", num_envs=2, vectorization_mode="sync", **NOISY)
    )
    make = [lambda: gym.make("pcbf_gym/Go2Nav-v0", **NOISY)] * 2
    sb3 = VesselSafetyFilterSB3(DummyVecEnv(make), timing=False)
    singles = [VesselSafetyFilter(gym.make("pcbf_gym/Go2Nav-v0", **NOISY), timing=False)
               for _ in seeds]  # fmt: skip
    assert sb3.cores[0].range_margin == pytest.approx(0.06)
    vec.reset(seed=seeds)
    sb3.seed(seeds[0])
    sb3.reset()
    for env, s in zip(singles, seeds, strict=True):
        env.reset(seed=s)
    rng = np.random.default_rng(1)
    for _ in range(25):
        acts = (rng.uniform(-1, 1, (2, 3)) * [1.0, 1.0, 2.0]).astype(np.float32)
        _, _, _, _, vi = vec.step(acts)
        _, _, dones, bi = sb3.step(acts)
        for i, env in enumerate(singles):
            _, _, t, tr, si = env.step(acts[i])
            u = si["safety"]["u_safe"]
            np.testing.assert_allclose(vi["safety"]["u_safe"][i], u, atol=1e-5)
            np.testing.assert_array_equal(bi[i]["safety"]["u_safe"], u)
            assert not (t or tr or dones[i])


def test_the_batched_env_declares_its_noise_for_the_vec_filter():
    from pcbf_gym.vector import Go2NavVecEnv

    vec = Go2NavVecEnv(2, lidar={"n_rays": 64, "range_noise_std": 0.01})
    assert vec.range_noise_std == 0.01
    assert VesselSafetyFilterVec(vec).range_margin == pytest.approx(0.03)
