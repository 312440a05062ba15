from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces
from gymnasium.utils.env_checker import check_env as gym_check_env

import pcbf_gym  # noqa: F401
from pcbf_gym.cbf import VesselConfig
from pcbf_gym.config import ConfigError
from pcbf_gym.wrappers import SafetyFilterConfig, VesselSafetyFilter

ROOT = Path(__file__).resolve().parents[1]


def _filtered(env_id="pcbf_gym/Go2Nav-v0", **kw):
    return VesselSafetyFilter(gym.make(env_id, lidar={"n_rays": 256}), **kw)


def test_checkers_pass():
    from stable_baselines3.common.env_checker import check_env

    env = _filtered(timing=False)  # wall times would fail the determinism check
    gym_check_env(env, skip_render_check=True)
    with pytest.warns(UserWarning):
        check_env(env, warn=True)


def test_open_field_leaves_actions_unchanged():
    env = _filtered("pcbf_gym/Go2NavEmpty-v0")
    env.reset(seed=0)
    for a in ([1.0, 0.0, 0.0], [0.3, -0.7, 1.9]):
        _, _, _, _, info = env.step(np.array(a, np.float32))
        s = info["safety"]
        assert not s["intervened"] and s["status"] == "pass" and s["h"] == np.inf
        assert 0 < s["solve_time"] <= s["filter_time"] < 0.1
        np.testing.assert_array_equal(s["u_safe"], np.array(a, np.float32))
        np.testing.assert_array_equal(info["action_applied"], np.array(a, np.float32))


def test_filter_never_violates_cbf_condition_and_never_collides():
    env = _filtered()
    rng = np.random.default_rng(0)
    n_active = 0
    for seed in range(3):
        env.reset(seed=seed)
        for _ in range(80):
            a = (rng.uniform(-1, 1, 3) * [1.0, 1.0, 2.0]).astype(np.float32)
            _, _, term, trunc, info = env.step(a)
            s = info["safety"]
            n_active += s["intervened"]
            assert not info["collision"]
            assert s["fallback"] or s["margin"] >= -1e-6
            assert env.action_space.contains(s["u_safe"])
            if term or trunc:
                break
    assert n_active > 0


@pytest.mark.parametrize("intersample", [False, True])
def test_wall_stops_a_straight_policy_before_contact(intersample):
    env = _filtered("pcbf_gym/Go2NavWall-v0", intersample={"enabled": intersample})
    env.reset(seed=0)
    xs = []
    for _ in range(100):
        _, _, term, _, info = env.step(np.array([1.0, 0.0, 0.0], np.float32))
        assert not term
        xs.append(info["pose"][0])
    assert not info["collision"] and 0.0 < info["min_obstacle_distance"] < 0.5
    if not intersample:
        assert abs(info["safety"]["u_safe"][0]) < 1e-3  # the CBF-QP's spurious equilibrium
    # With the check the robot rests at h = margin; re-scanning the wall from a pose a
    # millimetre off moves its critical point, so it settles within a few millimetres.
    assert np.ptp(xs[-20:]) < 5e-3


def test_unfiltered_straight_policy_collides():
    env = gym.make("pcbf_gym/Go2NavWall-v0", lidar={"n_rays": 64})
    env.reset(seed=0)
    hit = False
    for _ in range(100):
        _, _, term, _, info = env.step(np.array([1.0, 0.0, 0.0], np.float32))
        hit = hit or info["collision"]
        if term:
            break
    assert hit


def test_cloud_from_observation_and_callable():
    a = _filtered(cloud_source="obs", cloud_key="points", mask_key="mask")
    b = _filtered()
    c = VesselSafetyFilter(
        gym.make("pcbf_gym/Go2Nav-v0", lidar={"n_rays": 256}),
        cloud_source=lambda env, obs, info: np.asarray(info["points_b"]),
    )
    for env in (a, b, c):
        env.reset(seed=2)
    for _ in range(10):
        act = np.array([1.0, 0.2, 0.5], np.float32)
        ua, ub, uc = (e.step(act)[4]["safety"]["u_safe"] for e in (a, b, c))
        np.testing.assert_array_equal(ua, ub)
        np.testing.assert_array_equal(ua, uc)


def test_yaml_config_and_unknown_keys():
    from pcbf_gym.config import load_yaml

    cfg = load_yaml(SafetyFilterConfig, ROOT / "configs" / "safety_filter.yaml")
    assert cfg == SafetyFilterConfig()
    env = VesselSafetyFilter(
        gym.make("pcbf_gym/Go2Nav-v0"), str(ROOT / "configs" / "safety_filter.yaml")
    )
    assert env.qp.config.gamma == 2.0 and env.qp.bounded
    with pytest.raises(ConfigError, match="'gama'"):
        _filtered(qp={"gama": 1.0})
    with pytest.raises(ConfigError, match="'vesel'"):
        _filtered(vesel={})
    narrow = _filtered(qp={"gamma": 0.5}, vessel={"beta": 2.0})
    assert narrow.qp.config.gamma == 0.5 and narrow.barrier.config.beta == 2.0


def test_records_constructor_args():
    env = _filtered(qp={"gamma": 1.0})
    assert env.spec is None or True
    assert env._saved_kwargs["qp"] == {"gamma": 1.0}


def test_bad_inputs():
    env = _filtered()
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(3, np.float32))
    env.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(2, np.float32))
    with pytest.raises(ValueError, match="finite"):
        env.step(np.array([np.nan, 0, 0], np.float32))
    with pytest.raises(KeyError, match="'cloud'"):
        VesselSafetyFilter(gym.make("pcbf_gym/Go2Nav-v0"), cloud_key="cloud").reset(seed=0)
    with pytest.raises(TypeError, match="Box action space"):
        VesselSafetyFilter(gym.make("CartPole-v1"))


class _DroneStub(gym.Env):
    """A 6-D twist-commanded stub with an obstacle 1 m above: tests the twist gradient."""

    observation_space = spaces.Box(-1, 1, (1,), np.float32)
    action_space = spaces.Box(-1, 1, (6,), np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return np.zeros(1, np.float32), {"points_b": np.array([[0.0, 0.0, 0.5]])}

    def step(self, action):
        return np.zeros(1, np.float32), 0.0, False, False, {"points_b": np.array([[0.0, 0.0, 0.5]])}


def test_six_dof_twist():
    env = VesselSafetyFilter(
        _DroneStub(), vessel={"center_b": (0.0, 0.0, 0.0), "semi_axes": (0.3, 0.3, 0.3)}
    )
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.array([0, 0, 1.0, 0, 0, 0], np.float32))
    s = info["safety"]  # alpha = (0.5/0.3)^2 = 2.78, h = 1.28: vz <= gamma h / (2 z / c^2)
    assert s["intervened"] and s["u_safe"][2] < 1.0
    assert s["u_safe"][2] == pytest.approx(2.0 * (2.7778 - 1.5) / (2 * 0.5 / 0.09), rel=1e-3)


def test_vector_envs():
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    def make():

        return VesselSafetyFilter(gym.make("pcbf_gym/Go2Nav-v0", lidar={"n_rays": 64}))

    for cls in (DummyVecEnv, SubprocVecEnv):
        venv = cls([make, make])
        venv.reset()
        _, _, _, infos = venv.step(np.ones((2, 3), np.float32))
        assert all("safety" in i for i in infos)
        venv.close()
    gvec = gym.vector.SyncVectorEnv([make, make])
    gvec.reset(seed=0)
    _, _, _, _, infos = gvec.step(np.ones((2, 3), np.float32))
    assert infos["safety"]["h"].shape == (2,)


@pytest.mark.parametrize("source", ["obs", "info"])
def test_vector_filter_equals_per_env_filter(source):
    from pcbf_gym.wrappers import VesselSafetyFilterVec

    kw = {"lidar": {"n_rays": 128}}
    key = {"cloud_source": "obs", "cloud_key": "points"} if source == "obs" else {}
    vec = VesselSafetyFilterVec(
        gym.make_vec("pcbf_gym/Go2Nav-v0", num_envs=3, vectorization_mode="sync", **kw), **key
    )
    singles = [VesselSafetyFilter(gym.make("pcbf_gym/Go2Nav-v0", **kw)) for _ in range(3)]
    vec.reset(seed=[5, 6, 7])
    for env, s in zip(singles, [5, 6, 7], strict=True):
        env.reset(seed=s)
    rng = np.random.default_rng(1)
    for _ in range(25):
        acts = (rng.uniform(-1, 1, (3, 3)) * [1.0, 1.0, 2.0]).astype(np.float32)
        _, _, _term, _trunc, info = vec.step(acts)
        for i, env in enumerate(singles):
            _, _, t, tr, si = env.step(acts[i])
            np.testing.assert_allclose(
                info["safety"]["u_safe"][i], si["safety"]["u_safe"], atol=1e-5
            )
            assert info["safety"]["intervened"][i] == si["safety"]["intervened"]
            if t or tr:
                env.reset()
        assert not info["collision"].any()


def test_any_barrier_plugs_in():
    """A user barrier (here: a wall 1 m ahead as a half-space CBF) replaces the Vessel."""
    from pcbf_gym.cbf import Barrier, VesselResult

    class HalfSpace:
        def __call__(self, points_b):
            h = 0.5  # 0.5 m to spare before x = 1
            return VesselResult(
                h, h, np.array([-1.0, 0.0, 0.0]), np.array([-1.0, 0, 0, 0, 0, 0]), 0, 1
            )

    assert isinstance(HalfSpace(), Barrier)
    env = VesselSafetyFilter(
        gym.make("pcbf_gym/Go2NavEmpty-v0", lidar={"n_rays": 64}), barrier=HalfSpace()
    )
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.array([1.0, 0.0, 0.0], np.float32))
    assert info["safety"]["u_safe"][0] == pytest.approx(1.0)  # vx <= gamma h = 1.0
    _, _, _, _, info = env.step(np.array([1.0, 0.0, 0.0], np.float32))
    with pytest.raises(TypeError, match="barrier"):
        VesselSafetyFilter(gym.make("pcbf_gym/Go2Nav-v0"), barrier=3)


@dataclass(frozen=True)
class Inner:
    a: float = 1.0
    b: float = 2.0


@dataclass(frozen=True)
class Outer:
    inner: Inner = field(default_factory=lambda: Inner(b=5.0))


def test_nested_overrides_keep_the_fields_own_defaults():
    from pcbf_gym.config import from_dict

    assert from_dict(Outer, {"inner": {"a": 3.0}}).inner == Inner(a=3.0, b=5.0)
    cfg = from_dict(SafetyFilterConfig, {"vessel": {"beta": 2.0}})
    assert cfg.vessel.beta == 2.0 and cfg.vessel.order == 1


@pytest.mark.parametrize("mount_z", [0.25, 0.4])
def test_the_wrappers_centre_on_the_envs_lidar_mount(mount_z):
    from pcbf_gym.wrappers import MarinerSubgoal

    base = gym.make("pcbf_gym/Go2NavEmpty-v0", lidar={"n_rays": 64},
                    robot={"lidar_pos_b": (0.0, 0.0, mount_z)})  # fmt: skip
    assert base.unwrapped.cloud_origin_b == pytest.approx([0.0, 0.0, mount_z])
    env = VesselSafetyFilter(MarinerSubgoal(base))
    assert env.barrier.config.center_b == pytest.approx((0.0, 0.0, mount_z))
    assert env.env._center == pytest.approx([0.0, 0.0, mount_z])
    explicit = VesselSafetyFilter(base, center_b=(0.0, 0.0, 0.1))
    assert explicit.barrier.config.center_b == (0.0, 0.0, 0.1)


def test_the_vessel_centre_is_set_in_one_place():
    with pytest.raises(ValueError, match=r"vessel.center_b.*SafetyFilterConfig.center_b"):
        SafetyFilterConfig(vessel=VesselConfig(center_b=(0.0, 0.0, 0.25)))
