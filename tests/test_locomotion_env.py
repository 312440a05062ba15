"""The locomotion task (issue 7, part 2): spaces, terms, randomisation, falls."""

from __future__ import annotations

import math
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import pcbf_gym  # noqa: F401  (registers the ids)
from pcbf_gym.config import ConfigError, load_yaml
from pcbf_gym.locomotion import LocomotionConfig, RewardScales
from pcbf_gym.locomotion.config import RandomizationConfig
from pcbf_gym.locomotion.env import Go2LocomotionEnv
from pcbf_gym.locomotion.terms import reward_terms, total_reward
from pcbf_gym.robots.legged_policy import OBS_LAYOUT, OBS_SIZE, observation

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture
def env():
    e = Go2LocomotionEnv()
    yield e
    e.close()


def test_check_env_and_registered_id(env):
    check_env(env, skip_render_check=True)
    made = gym.make("pcbf_gym/Go2Locomotion-v0")
    assert made.observation_space.shape == (OBS_SIZE,) == (45,)
    assert made.action_space.shape == (12,)
    made.close()


def test_yaml_holds_the_defaults():
    assert load_yaml(LocomotionConfig, ROOT / "configs" / "locomotion.yaml") == LocomotionConfig()


def test_standing_with_zero_action_tracks_a_zero_command(env):
    env.reset(seed=1, options={"command": (0.0, 0.0, 0.0)})
    for _ in range(250):  # 5 s
        _, _, term, _, info = env.step(np.zeros(12, np.float32))
        assert not term and not info["fall"]
    assert np.abs(info["lin_vel_b"][:2]).max() < 0.05
    # tracking terms near their maximum: weight * dt
    w, dt = env.config.reward, env.config.control_dt
    assert info["reward_terms"]["tracking_lin_vel"] == pytest.approx(
        w.tracking_lin_vel * dt, rel=0.02
    )


def test_observation_layout(env):
    obs, info = env.reset(seed=0, options={"command": (0.5, -0.2, 1.0)})
    np.testing.assert_allclose(obs[6:9], info["command"])  # the command, unscaled
    np.testing.assert_allclose(info["command_target"], (0.5, -0.2, 1.0))
    assert obs[5] == pytest.approx(-1.0, abs=0.06)  # gravity points down in B
    assert not obs[33:].any()  # no action yet


def test_reward_terms_hand_values():
    w = RewardScales()
    s = {
        "command": np.array([1.0, 0.0, 0.5]),
        "lin_vel_b": np.array([0.5, 0.0, 0.1]),
        "ang_vel_b": np.array([0.2, 0.0, 0.5]),
        "gravity_b": np.array([0.1, 0.0, -0.99]),
        "height": 0.25,
        "base_height_target": 0.28,
        "torques": np.full(12, 2.0),
        "joint_vel": np.ones(12),
        "joint_vel_prev": np.zeros(12),
        "action": np.ones(12),
        "action_prev": np.zeros(12),
        "air_time": np.array([0.7, 0.0, 0.0, 0.3]),
        "touchdown": np.array([1.0, 0.0, 0.0, 1.0]),
        "fell": 0.0,
    }
    t = reward_terms(s, w, dt=0.02)
    assert t["tracking_lin_vel"] == pytest.approx(1.5 * 0.02 * math.exp(-0.25 / 0.1))  # 0.5 m/s off
    assert t["tracking_ang_vel"] == pytest.approx(0.75 * 0.02)
    assert t["lin_vel_z"] == pytest.approx(-2.0 * 0.02 * 0.01)
    assert t["torques"] == pytest.approx(-2e-4 * 0.02 * 48.0)
    assert t["joint_acc"] == pytest.approx(-2.5e-7 * 0.02 * 12 * 50.0**2)
    assert t["feet_air_time"] == pytest.approx(1.0 * 0.02 * (0.5 + 0.1))  # 0.2 s target
    assert t["base_height"] == pytest.approx(-1.0 * 0.02 * 0.03**2)


def test_total_reward_clips_all_but_the_fall_penalty():
    terms = {"tracking_lin_vel": np.array([0.01, 0.01]), "torques": np.array([-0.03, -0.001])}
    terms["termination"] = np.array([0.0, -0.4])
    np.testing.assert_allclose(total_reward(terms, RewardScales()), [0.0, 0.009 - 0.4])
    raw = RewardScales(only_positive_rewards=False)
    np.testing.assert_allclose(total_reward(terms, raw), [-0.02, 0.009 - 0.4])
    torch = pytest.importorskip("torch")
    t_terms = {k: torch.as_tensor(v) for k, v in terms.items()}
    np.testing.assert_allclose(
        total_reward(t_terms, RewardScales(), xp=torch).numpy(), [0.0, 0.009 - 0.4]
    )
    with pytest.raises(ConfigError, match="only_positive_rewards"):
        RewardScales(only_positive_rewards=1)


def test_terms_run_batched_on_torch():
    torch = pytest.importorskip("torch")
    gen = torch.Generator().manual_seed(0)
    parts = {k: torch.randn(5, n, generator=gen) for k, n in OBS_LAYOUT}
    assert observation(parts, xp=torch).shape == (5, 45)
    np_parts = {k: v.numpy() for k, v in parts.items()}
    np.testing.assert_array_equal(observation(np_parts), observation(parts, xp=torch).numpy())


def test_randomisation_is_drawn_per_episode(env):
    frictions, masses, gains = set(), set(), set()
    for seed in range(4):
        env.reset(seed=seed)
        frictions.add(float(env.model.geom_friction[env._floor, 0]))
        masses.add(float(env.model.body_mass[env._trunk]))
        gains.add(float(env.model.actuator_gainprm[0, 0]))
    assert len(frictions) == len(masses) == len(gains) == 4
    lo, hi = env.config.randomization.friction
    assert all(lo <= f <= hi for f in frictions)


def test_fall_is_detected_and_terminates():
    env = Go2LocomotionEnv(randomization={"push_interval": 0.0})
    env.reset(seed=0)
    env.data.qpos[3:7] = (math.cos(0.8), math.sin(0.8), 0.0, 0.0)  # rolled 92 degrees
    env.data.qpos[2] = 0.2
    _, _, term, _, info = env.step(np.zeros(12, np.float32))
    assert term and info["fall"] and info["reward_terms"]["termination"] < 0


def test_bad_actions_commands_and_config(env):
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action"):
        env.step(np.zeros(11))
    with pytest.raises(ValueError, match="action"):
        env.step(np.full(12, np.nan))
    with pytest.raises(ValueError, match="command"):
        env.set_command((1.0, math.inf, 0.0))
    with pytest.raises(ConfigError, match="sim_dt"):
        LocomotionConfig(control_dt=0.02, sim_dt=0.003)
    with pytest.raises(ConfigError, match="friction"):
        Go2LocomotionEnv(randomization={"friction": (1.0, 0.5)})
    with pytest.raises(ConfigError):
        Go2LocomotionEnv(randomization={"wind": 1.0})
    with pytest.raises(ConfigError, match="curriculum_start"):
        LocomotionConfig(command={"curriculum_start": 0.0})
    with pytest.raises(ConfigError, match="slow_prob"):
        LocomotionConfig(command={"slow_prob": 1.5})
    with pytest.raises(ConfigError, match="slow_scale"):
        LocomotionConfig(command={"slow_scale": 0.0})


def test_command_ramps_to_its_target_within_the_acceleration_limits():
    env = Go2LocomotionEnv(randomization=RandomizationConfig.nominal())
    _, info = env.reset(seed=0, options={"command": (1.0, -0.5, 2.0)})
    dt = env.config.control_dt
    np.testing.assert_allclose(info["command"], (3.0 * dt, -3.0 * dt, 6.0 * dt))  # 3, 6 /s^2
    seen = [info["command"]]
    for _ in range(20):
        seen.append(env.step(np.zeros(12))[4]["command"])
    steps = np.abs(np.diff(seen, axis=0))
    assert (steps <= np.array([3.0, 3.0, 6.0]) * dt + 1e-12).all()
    np.testing.assert_allclose(seen[-1], (1.0, -0.5, 2.0))  # reached within 0.4 s
    env.set_command((-1.0, 0.5, -2.0))  # a reversal ramps too
    cmd = env.step(np.zeros(12))[4]["command"]
    np.testing.assert_allclose(cmd, (1.0 - 3.0 * dt, -0.5 + 3.0 * dt, 2.0 - 6.0 * dt))
    env.close()
    jump = Go2LocomotionEnv(max_lin_accel=0.0, max_yaw_accel=0.0)
    _, info = jump.reset(seed=0, options={"command": (1.0, -0.5, 2.0)})
    np.testing.assert_array_equal(info["command"], (1.0, -0.5, 2.0))  # 0: no limit
    jump.close()
    with pytest.raises(ConfigError, match="max_lin_accel"):
        LocomotionConfig(max_lin_accel=-1.0)


def _commands(command: dict, n: int = 200) -> np.ndarray:
    env = Go2LocomotionEnv(command={"standing_prob": 0.0, **command})
    cmds = [env.reset(seed=seed)[1]["command_target"] for seed in range(n)]
    env.close()
    return np.array(cmds)


def test_slow_commands():
    slow = _commands({"slow_prob": 1.0, "slow_scale": 0.25})
    peak = np.abs(slow).max(0)
    assert (peak <= [0.25, 0.25, 0.5]).all() and (peak > 0.2).all()


def test_without_slow_commands_the_random_stream_is_the_uniform_sampler():
    """slow_prob = 0 draws nothing extra, so figures measured before the option stay valid."""
    env = Go2LocomotionEnv(command={"slow_scale": 0.5})
    env.reset(seed=0)
    rng = np.random.Generator(np.random.PCG64())
    rng.bit_generator.state = env.np_random.bit_generator.state
    got = [env._sample_command() for _ in range(100)]
    c = env.config.command
    for cmd in got:
        if rng.random() < c.standing_prob:
            np.testing.assert_array_equal(cmd, 0.0)
        else:
            want = [rng.uniform(*c.vx), rng.uniform(*c.vy), rng.uniform(*c.wz)]
            np.testing.assert_array_equal(cmd, want)
    env.close()


def test_renders(env):
    e = Go2LocomotionEnv(render_mode="rgb_array")
    e.reset(seed=0)
    img = e.render()
    assert img.shape == (480, 640, 3) and img.std() > 5
    e.close()
