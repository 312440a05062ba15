from __future__ import annotations

import math

import numpy as np
import pytest

from agents import Agent, PerformanceController, PerformanceControllerConfig, performance_command
from pcbf_gym.config import ConfigError, from_dict


def test_defaults_match_method() -> None:
    cfg = PerformanceControllerConfig()
    assert (cfg.k_v, cfg.k_w, cfg.v_max, cfg.w_max) == (1.0, 1.5, 1.0, 2.0)
    assert cfg.kd_v == cfg.kd_w == 0.0


def test_proportional_inside_limits() -> None:
    cmd = performance_command([0.3, 0.4])
    np.testing.assert_allclose(cmd, [0.3, 0.4, 1.5 * math.atan2(0.4, 0.3)])
    assert cmd.dtype == np.float64 and cmd.shape == (3,)


def test_linear_norm_clip_keeps_direction() -> None:
    np.testing.assert_allclose(performance_command([10.0, 0.0]), [1.0, 0.0, 0.0])
    cmd = performance_command([3.0, 4.0])
    np.testing.assert_allclose(cmd[:2], [0.6, 0.8])
    assert np.hypot(*cmd[:2]) == pytest.approx(1.0)
    np.testing.assert_allclose(cmd[2], 1.5 * math.atan2(4.0, 3.0))


def test_heading_sign_and_yaw_clip() -> None:
    left = performance_command([0.0, 1.0])
    right = performance_command([0.0, -1.0])
    assert left[2] == pytest.approx(2.0)  # 1.5 * pi/2 = 2.36, clipped
    assert right[2] == pytest.approx(-2.0)
    assert performance_command([1.0, 0.1])[2] > 0.0
    assert performance_command([1.0, -0.1])[2] < 0.0
    behind = performance_command([-2.0, 0.01])
    assert behind[0] == pytest.approx(-1.0, abs=1e-4) and behind[2] == pytest.approx(2.0)
    assert performance_command([-2.0, -0.01])[2] == pytest.approx(-2.0)


def test_target_at_origin_gives_zero() -> None:
    np.testing.assert_array_equal(performance_command([0.0, 0.0]), np.zeros(3))


def test_custom_gains_and_limits() -> None:
    cfg = PerformanceControllerConfig(k_v=0.5, k_w=0.2, v_max=2.0, w_max=0.1)
    cmd = performance_command([1.0, 1.0], cfg)
    np.testing.assert_allclose(cmd, [0.5, 0.5, 0.1])  # 0.2 * pi/4 = 0.157 -> 0.1
    np.testing.assert_allclose(
        performance_command([1.0, 0.2], PerformanceControllerConfig(k_w=0.2))[2],
        0.2 * math.atan2(0.2, 1.0),
    )


def test_third_component_is_ignored() -> None:
    np.testing.assert_array_equal(
        performance_command([0.3, -0.2, 5.0]), performance_command([0.3, -0.2])
    )


def test_invalid_targets() -> None:
    for bad in ([np.nan, 0.0], [0.0, np.inf], [1.0], [[1.0, 2.0]], "ab"):
        with pytest.raises(ValueError, match="target_b"):
            performance_command(bad)
    with pytest.raises(ValueError, match="config"):
        performance_command([1.0, 0.0], {"k_v": 1.0})  # type: ignore[arg-type]


def test_agent_reads_subgoal_then_goal() -> None:
    agent = PerformanceController()
    assert isinstance(agent, Agent)
    goal = np.array([5.0, 0.0], dtype=np.float32)
    sub = np.array([0.2, 0.3], dtype=np.float32)
    cmd = agent.act({"goal": goal, "subgoal": sub, "ranges": np.zeros(8)})
    assert cmd.dtype == np.float32 and cmd.shape == (3,)
    np.testing.assert_allclose(cmd, performance_command(sub), rtol=1e-6)
    np.testing.assert_allclose(agent({"goal": goal}), [1.0, 0.0, 0.0])
    np.testing.assert_allclose(agent.act({"goal": [0.5, 0.5, 0.0]})[2], 1.5 * math.pi / 4, 1e-6)


def test_agent_rejects_bad_observations() -> None:
    agent = PerformanceController()
    with pytest.raises(ValueError, match="subgoal"):
        agent.act({"ranges": np.zeros(3)})
    with pytest.raises(ValueError, match=r'obs\["goal"\]'):
        agent.act({"goal": np.array([np.nan, 1.0])})
    with pytest.raises(ValueError, match=r'obs\["subgoal"\]'):
        agent.act({"subgoal": np.zeros(4), "goal": np.zeros(2)})
    with pytest.raises(ValueError, match="dict"):
        agent.act(np.zeros(2))  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="PerformanceControllerConfig"):
        PerformanceController(config={"k_v": 1.0})  # type: ignore[arg-type]


def test_derivative_term_and_reset() -> None:
    cfg = PerformanceControllerConfig(kd_v=0.05, kd_w=0.02, dt=0.1, v_max=10.0, w_max=10.0)
    agent = PerformanceController(cfg)
    first = agent.act({"goal": [1.0, 0.0]})
    np.testing.assert_allclose(first, performance_command([1.0, 0.0], cfg))  # no previous
    second = agent.act({"goal": [0.9, 0.1]})
    heading = math.atan2(0.1, 0.9)
    expected = [
        0.9 + 0.05 * (0.9 - 1.0) / 0.1,
        0.1 + 0.05 * 0.1 / 0.1,
        1.5 * heading + 0.02 * heading / 0.1,
    ]
    np.testing.assert_allclose(second, expected, rtol=1e-6)
    np.testing.assert_allclose(
        second, performance_command([0.9, 0.1], cfg, previous_target_b=[1.0, 0.0]), rtol=1e-6
    )
    agent.reset()
    np.testing.assert_allclose(
        agent.act({"goal": [0.9, 0.1]}), performance_command([0.9, 0.1], cfg), rtol=1e-6
    )
    # Heading difference is wrapped: crossing behind the robot is a small change.
    a = performance_command([-1.0, -0.01], cfg, previous_target_b=[-1.0, 0.01])
    assert abs(a[2] - cfg.k_w * math.atan2(-0.01, -1.0)) < 0.02 * 0.03 / 0.1
    # With kd = 0 the previous target has no effect.
    np.testing.assert_array_equal(
        performance_command([1.0, 2.0], previous_target_b=[5.0, -3.0]),
        performance_command([1.0, 2.0]),
    )


def test_config_validation() -> None:
    with pytest.raises(ConfigError, match="kp"):
        from_dict(PerformanceControllerConfig, {"kp": 1.0})
    assert from_dict(PerformanceControllerConfig, {"v_max": 2}).v_max == 2.0
    for kwargs in ({"k_v": -1.0}, {"k_w": np.nan}, {"v_max": 0.0}, {"w_max": -2.0}, {"dt": 0.0}):
        with pytest.raises(ValueError, match=next(iter(kwargs))):
            PerformanceControllerConfig(**kwargs)
    with pytest.raises(ValueError, match="kd_v"):
        PerformanceControllerConfig(kd_v=True)


def test_agent_is_abstract() -> None:
    with pytest.raises(TypeError):
        Agent()  # type: ignore[abstract]
