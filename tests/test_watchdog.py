"""The scan watchdog: the safety filter stops (or slows) on a blind or stale LiDAR."""

from __future__ import annotations

import math
from collections import deque

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces

import pcbf_gym  # noqa: F401
from pcbf_gym.config import ConfigError, from_dict
from pcbf_gym.sensors.point_cloud import PointCloud
from pcbf_gym.wrappers import (
    FrozenScan,
    SafetyFilterConfig,
    VesselSafetyFilter,
    VesselSafetyFilterVec,
)
from pcbf_gym.wrappers.cloud_source import control_period, scan_health
from pcbf_gym.wrappers.scan_watchdog import FaultConfig, apply_fault_policy

FAST = np.array([1.0, 1.0, 2.0], np.float32)
DT = 0.1
_SCAN_KEYS = ("points_b", "scan_time", "scan_invalid_fraction")


def _env(env_id="pcbf_gym/Go2NavEmpty-v0", **lidar):
    return gym.make(env_id, lidar={"n_rays": 128, **lidar})


class _Lag(gym.Wrapper):
    """Delivers the scan of ``lag`` steps ago (stamps advance, but lag behind)."""

    def __init__(self, env, lag):
        super().__init__(env)
        self._queue = deque(maxlen=lag + 1)

    def reset(self, **kw):
        obs, info = self.env.reset(**kw)
        self._queue.clear()
        self._queue.append({k: info[k] for k in _SCAN_KEYS})
        return obs, info

    def step(self, action):
        obs, rew, term, trunc, info = self.env.step(action)
        self._queue.append({k: info[k] for k in _SCAN_KEYS})
        info.update(self._queue[0])
        return obs, rew, term, trunc, info


def _faults_and_commands(env, steps, action=FAST):
    faults, applied = [], []
    for _ in range(steps):
        _, _, _, _, info = env.step(action)
        faults.append(info["safety"]["fault"])
        applied.append(info["action_applied"])
    return faults, np.array(applied)


# ------------------------------------------------------------------- blind
def test_blind_lidar_stops_in_the_first_step():
    env = VesselSafetyFilter(_env(dropout_prob=1.0))
    _, info = env.reset(seed=0)
    assert len(info["points_b"]) == 0 and info["points_b"].invalid_fraction == 1.0
    _, _, _, _, info = env.step(FAST)
    assert info["safety"]["fault"] == "degraded"
    assert np.linalg.norm(info["action_applied"]) <= 0.05
    np.testing.assert_array_equal(info["safety"]["u_safe"], 0.0)
    np.testing.assert_array_equal(info["safety"]["u_ref"], FAST)


def test_blind_lidar_among_obstacles_never_moves():
    env = VesselSafetyFilter(_env("pcbf_gym/Go2NavWall-v0", dropout_prob=1.0))
    _, info = env.reset(seed=0)
    start = info["pose"].copy()
    faults, applied = _faults_and_commands(env, 20, np.array([1.0, 0.0, 0.0], np.float32))
    assert set(faults) == {"degraded"} and not applied.any()
    np.testing.assert_allclose(env.unwrapped.robot.pose, start, atol=1e-9)


@pytest.mark.parametrize("dropout, fault", [(0.4, ""), (0.6, "degraded")])
def test_degraded_threshold(dropout, fault):
    env = VesselSafetyFilter(_env(dropout_prob=dropout, n_rays=1024))
    env.reset(seed=0)
    faults, _ = _faults_and_commands(env, 5)
    assert set(faults) == {fault}


# ------------------------------------------------------------------- stale
@pytest.mark.parametrize("k", [1, 3])
def test_frozen_scan_stops_one_period_after_the_stale_limit(k):
    after = 4
    env = VesselSafetyFilter(FrozenScan(_env(), after), fault={"stale_periods": k})
    env.reset(seed=0)
    faults, applied = _faults_and_commands(env, after + k + 5)
    # the cloud of step `after` is older than k periods once step after + k + 1 ends: the
    # command of the very next step is a stop
    first = after + k + 1
    assert faults[:first] == [""] * first and set(faults[first:]) == {"stale"}
    np.testing.assert_array_equal(applied[:first], np.tile(FAST, (first, 1)))
    assert not applied[first:].any()


def test_lagging_scan_is_stale_by_its_age():
    env = VesselSafetyFilter(_Lag(_env(), lag=3), fault={"stale_periods": 2})
    env.reset(seed=0)
    faults, applied = _faults_and_commands(env, 6)
    # the lag grows 0, 1, 2, 3 periods and stays at 3 > 2 while every stamp advances
    assert faults == ["", "", "", "stale", "stale", "stale"]
    assert not applied[3:].any()


def test_the_stale_test_survives_resets():
    env = VesselSafetyFilter(FrozenScan(_env(), 2), fault={"stale_periods": 1})
    for seed in (0, 1):
        env.reset(seed=seed)
        faults, _ = _faults_and_commands(env, 6)
        assert faults == ["", "", "", "", "stale", "stale"]


# ---------------------------------------------------------------- policies
def test_slow_caps_the_speed_and_scales_the_yaw_rate_alike():
    env = VesselSafetyFilter(_env(dropout_prob=1.0), fault={"policy": "slow", "slow_speed": 0.3})
    env.reset(seed=0)
    _, _, _, _, info = env.step(FAST)
    u = info["action_applied"]
    assert info["safety"]["fault"] == "degraded"
    assert np.hypot(u[0], u[1]) == pytest.approx(0.3, rel=1e-6)
    np.testing.assert_allclose(u, FAST * 0.3 / math.sqrt(2.0), rtol=1e-6)
    _, _, _, _, info = env.step(np.array([0.1, 0.0, 1.0], np.float32))  # already slow
    np.testing.assert_allclose(info["action_applied"], [0.1, 0.0, 1.0], rtol=1e-6)


def test_pass_applies_the_filtered_command_and_reports_the_fault():
    env = VesselSafetyFilter(_env(dropout_prob=1.0), fault={"policy": "pass"})
    env.reset(seed=0)
    _, _, _, _, info = env.step(FAST)
    assert info["safety"]["fault"] == "degraded"
    np.testing.assert_array_equal(info["action_applied"], FAST)  # blind: an open field


def test_apply_fault_policy_rows_twist_and_errors():
    u = np.array([[3.0, 4.0, 1.0], [3.0, 4.0, 1.0]])
    codes = np.array([0, 2])
    out = apply_fault_policy(u, codes, FaultConfig(policy="slow", slow_speed=1.0))
    np.testing.assert_allclose(out, [[3.0, 4.0, 1.0], [0.6, 0.8, 0.2]])
    assert u[1, 0] == 3.0  # a new array
    twist = np.array([[0.0, 0.0, 2.0, 1.0, 0.0, 0.0]])
    out = apply_fault_policy(twist, np.array([1]), FaultConfig(policy="slow", slow_speed=0.5))
    np.testing.assert_allclose(out, twist / 4.0)  # vz counts in the 6-D linear speed
    np.testing.assert_array_equal(apply_fault_policy(twist, np.array([1]), FaultConfig()), 0.0)
    with pytest.raises(ValueError, match="B, 3"):
        apply_fault_policy(np.zeros((1, 4)), np.array([1]), FaultConfig())
    with pytest.raises(ValueError, match="codes"):
        apply_fault_policy(np.zeros((2, 3)), np.array([1]), FaultConfig())


# ------------------------------------------------------------------ nominal
@pytest.mark.parametrize("lidar", [{}, {"dropout_prob": 0.2, "range_noise_std": 0.02}])
def test_nominal_lidar_never_reports_a_fault(lidar):
    env = VesselSafetyFilter(_env("pcbf_gym/Go2Nav-v0", **lidar))
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    faults = []
    for _ in range(200):
        a = (rng.uniform(-1, 1, 3) * [1.0, 1.0, 2.0]).astype(np.float32)
        _, _, term, trunc, info = env.step(a)
        faults.append(info["safety"]["fault"])
        np.testing.assert_array_equal(info["action_applied"], info["safety"]["u_safe"])
        if term or trunc:
            env.reset()
    assert not any(faults)


# ------------------------------------------------------------------ vector
def test_vector_filter_reports_and_acts_per_env():
    fns = [
        lambda: _env(),
        lambda: _env(dropout_prob=1.0),
        lambda: FrozenScan(_env(), 1),
    ]
    vec = VesselSafetyFilterVec(gym.vector.SyncVectorEnv(fns), fault={"stale_periods": 1})
    vec.reset(seed=0)
    acts = np.tile(FAST, (3, 1))
    rows = []
    for _ in range(4):
        _, _, _, _, info = vec.step(acts)
        fault = info["safety"]["fault"]
        assert fault.shape == (3,)
        rows.append(fault.tolist())
        for i in range(3):
            expect = 0.0 if fault[i] else FAST
            np.testing.assert_array_equal(info["safety"]["u_safe"][i], expect)
    assert rows == [
        ["", "degraded", ""],
        ["", "degraded", ""],
        ["", "degraded", ""],
        ["", "degraded", "stale"],
    ]


def test_vector_filter_matches_the_single_filter_on_a_frozen_scan():
    vec = VesselSafetyFilterVec(gym.vector.SyncVectorEnv([lambda: FrozenScan(_env(), 2)] * 2))
    single = VesselSafetyFilter(FrozenScan(_env(), 2))
    vec.reset(seed=[0, 0])
    single.reset(seed=0)
    for _ in range(7):
        _, _, _, _, vi = vec.step(np.tile(FAST, (2, 1)))
        _, _, _, _, si = single.step(FAST)
        assert vi["safety"]["fault"].tolist() == [si["safety"]["fault"]] * 2
        np.testing.assert_array_equal(vi["safety"]["u_safe"][0], si["safety"]["u_safe"])


# ------------------------------------------------------- what can be checked
class _PlainStub(gym.Env):
    """A velocity env that gives a plain array cloud: no stamp, no invalid fraction."""

    observation_space = spaces.Box(-1, 1, (1,), np.float32)
    action_space = spaces.Box(-1, 1, (3,), np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return np.zeros(1, np.float32), {"points_b": np.zeros((0, 3))}

    def step(self, action):
        return np.zeros(1, np.float32), 0.0, False, False, {"points_b": np.zeros((0, 3))}


def _faults_and_commands_of_stub(env, steps):
    faults, applied = [], []
    for _ in range(steps):
        _, _, _, _, info = env.step(np.array([1.0, 0.0, 0.0], np.float32))
        faults.append(info["safety"]["fault"])
        applied.append(info["safety"]["u_safe"])
    return faults, np.array(applied)


def test_a_plain_array_cloud_is_not_checked_and_the_filter_says_so():
    env = VesselSafetyFilter(_PlainStub())
    with pytest.warns(UserWarning, match="cannot detect a stale or blind sensor"):
        env.reset(seed=0)
    faults, applied = _faults_and_commands_of_stub(env, 5)
    assert not any(faults) and env.core._watchdog.dt is None
    np.testing.assert_array_equal(applied, np.tile([1.0, 0.0, 0.0], (5, 1)))


def test_control_period_sources():
    assert control_period(_env()) == pytest.approx(DT)
    assert control_period(_PlainStub()) is None
    vec = gym.make_vec("pcbf_gym/Go2NavEmpty-v0", num_envs=2, lidar={"n_rays": 16})
    assert control_period(vec) == pytest.approx(DT)
    env = VesselSafetyFilter(_PlainStub(), fault={"control_dt": 0.05})
    assert env.core._watchdog.dt == 0.05


def test_scan_health_reads_clouds_then_info_keys():
    cloud = PointCloud(np.zeros((2, 3)), stamp=1.5, invalid_fraction=0.25)
    stamp, invalid, now = scan_health({"points_b": cloud, "sim_time": 1.7})
    assert (stamp, invalid, now) == (1.5, 0.25, 1.7)
    stamp, invalid, now = scan_health({"points": np.zeros((2, 3)), "scan_time": 0.3}, "points")
    assert stamp == 0.3 and np.isnan(invalid) and np.isnan(now)
    batch = np.array([cloud, PointCloud(np.zeros((0, 3)))], dtype=object)
    info = {"points_b": batch, "scan_time": np.array([9.0, 2.0]), "_scan_time": [True, False]}
    stamp, invalid, _ = scan_health(info)
    np.testing.assert_array_equal(stamp, [1.5, np.nan])
    np.testing.assert_array_equal(invalid, [0.25, np.nan])


# -------------------------------------------------------------- validation
@pytest.mark.parametrize(
    "fault, key",
    [
        ({"policy": "halt"}, "policy"),
        ({"stale_periods": 0}, "stale_periods"),
        ({"stale_periods": 1.5}, "stale_periods"),
        ({"max_invalid_fraction": 1.5}, "max_invalid_fraction"),
        ({"slow_speed": -0.1}, "slow_speed"),
        ({"control_dt": 0.0}, "control_dt"),
        ({"polcy": "stop"}, "polcy"),
    ],
)
def test_bad_fault_config(fault, key):
    with pytest.raises(ConfigError, match=key):
        from_dict(SafetyFilterConfig, {"fault": fault})
    with pytest.raises(ConfigError, match=key):
        VesselSafetyFilter(_env(), fault=fault)


def test_fault_config_defaults_and_yaml_override(tmp_path):
    from pcbf_gym.config import load_yaml

    assert SafetyFilterConfig().fault == FaultConfig(policy="stop")
    path = tmp_path / "f.yaml"
    path.write_text("fault:\n  policy: slow\n  slow_speed: 0.4\n")
    cfg = load_yaml(SafetyFilterConfig, path)
    assert cfg.fault.policy == "slow" and cfg.fault.slow_speed == 0.4
    assert cfg.fault.stale_periods == FaultConfig().stale_periods


def test_point_cloud_carries_stamp_and_fraction():
    c = PointCloud(np.ones((4, 3)), stamp=0.2, invalid_fraction=0.5)
    assert c.stamp == 0.2 and c.invalid_fraction == 0.5
    assert len(c) == 4 and np.asarray(c).shape == (4, 3) and np.asarray(c[1:]).shape == (3, 3)
    assert c != PointCloud(np.ones((4, 3)), stamp=0.3, invalid_fraction=0.5)
    assert PointCloud(np.ones((4, 3))).stamp is None
    with pytest.raises(ValueError, match="stamp"):
        PointCloud(np.ones((1, 3)), stamp=math.nan)
    with pytest.raises(ValueError, match="invalid_fraction"):
        PointCloud(np.ones((1, 3)), invalid_fraction=1.5)
