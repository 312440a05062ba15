"""The legged body in the navigation env (issue 7, part 3), driven by an exported policy.

These tests export a policy by hand: all weights zero, it always returns the standing
pose. That is enough to check the plumbing (the env's spaces and checks, the policy
rate, falls, the LiDAR on the trunk) independently of the trained policy that ships
with the package, which ``test_packaged_policy.py`` checks.
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import pcbf_gym  # noqa: F401
from pcbf_gym.config import ConfigError
from pcbf_gym.envs import Go2NavEnv
from pcbf_gym.worlds import Box, World


def _env(policy: str, **kw) -> Go2NavEnv:
    return Go2NavEnv(body="legged", legged={"policy": policy}, lidar={"n_rays": 256}, **kw)


def test_legged_env_passes_check_env_and_stands(standing_policy):
    env = _env(standing_policy, world={"source": "empty"})
    check_env(env, skip_render_check=True)
    _, info = env.reset(seed=0)
    start = info["pose"].copy()
    for _ in range(20):  # 2 s of a forward command: the standing policy ignores it
        _, _, term, _, info = env.step(np.array([1.0, 0.0, 0.0], np.float32))
        assert not term and not info["fall"] and not info["collision"]
    assert np.hypot(*(info["pose"][:2] - start[:2])) < 0.1
    assert env.model.opt.timestep == pytest.approx(0.005)
    env.close()


def test_reset_places_the_trunk_at_the_start_pose(standing_policy):
    env = _env(standing_policy)
    world = World(start=(1.0, -2.0, math.pi / 2), goal=(5.0, 5.0))
    _, info = env.reset(seed=0, options={"world": world})
    np.testing.assert_allclose(info["pose"], (1.0, -2.0, math.pi / 2), atol=1e-9)
    env.close()


def test_fall_ends_the_episode(standing_policy):
    env = _env(standing_policy, world={"source": "empty"})
    env.reset(seed=0)
    env.data.qpos[3:7] = (math.cos(0.8), math.sin(0.8), 0.0, 0.0)  # rolled 92 degrees
    _, _, term, _, info = env.step(np.zeros(3, np.float32))
    assert term and info["fall"]
    env.close()


def test_lidar_tilts_with_the_trunk(standing_policy):
    """A wall ahead, scanned with the trunk level and pitched nose down by 0.15 rad.

    The hits, mapped to the world with the trunk's pose, lie on the wall's face both
    times, and pitching lowers them: the ring turns with the trunk it is mounted on.
    """
    import mujoco

    box = Box(center=(3.0, 0.0), half_size=(0.5, 2.0), height=2.0)
    env = _env(standing_policy, world={"source": "empty"})
    env.reset(seed=0, options={"world": World(obstacles=(box,), start=(0, 0, 0), goal=(-5, 0))})
    env.step(np.zeros(3, np.float32))
    trunk = env.model.body("go2").id

    def wall_hits_world() -> np.ndarray:
        p = env.lidar.scan(env.np_random).hits_b().astype(np.float64)
        rot = env.data.xmat[trunk].reshape(3, 3)
        w = env.data.xpos[trunk] + p @ rot.T
        return w[np.abs(w[:, 1]) < 0.3]

    level = wall_hits_world()
    pitch = 0.15
    env.data.qpos[3:7] = (math.cos(pitch / 2), 0.0, math.sin(pitch / 2), 0.0)  # nose down
    mujoco.mj_forward(env.model, env.data)
    tilted = wall_hits_world()
    assert len(level) and len(tilted)
    np.testing.assert_allclose(level[:, 0], 2.5, atol=1e-3)
    np.testing.assert_allclose(tilted[:, 0], 2.5, atol=1e-3)
    drop = level[:, 2].mean() - tilted[:, 2].mean()
    assert drop > 0.25  # ~2.5 m x tan(0.15) lower, less the mount's own lean
    env.close()


def test_legged_body_rejects_a_missing_policy(tmp_path):
    with pytest.raises(ConfigError, match="not a file"):
        Go2NavEnv(body="legged", legged={"policy": str(tmp_path / "missing.npz")})
    with pytest.raises(ConfigError, match="body"):
        Go2NavEnv(body="wheeled")


def test_commands_must_fill_whole_policy_steps(standing_policy):
    env = _env(standing_policy, control_dt=0.05, substeps=2, world={"source": "empty"})
    env.reset(seed=0)
    with pytest.raises(ValueError, match="whole number of policy steps"):
        env.step(np.zeros(3, np.float32))
    env.close()


def test_make_by_id_with_the_legged_body(standing_policy):
    env = gym.make("pcbf_gym/Go2NavEmpty-v0", body="legged", legged={"policy": standing_policy})
    obs, _ = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    env.close()


def test_bench_locomotion_measures_tracking_error(standing_policy, tmp_path):
    """The standing policy tracks "stand" and misses a 0.5 m/s command by 0.5 m/s."""
    import json
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    out = tmp_path / "bench.json"
    cmd = [
        sys.executable,
        str(root / "scripts" / "bench_locomotion.py"),
        "--policy",
        standing_policy,
    ]
    res = subprocess.run(
        [*cmd, "--quick", "--no-pin", "--fall-seeds", "2", "--json", str(out)],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert res.returncode == 0, res.stderr
    data = json.loads(out.read_text())
    rows = {r["profile"]: r for r in data["tracking"]}
    assert rows["stand"]["meets_target"] and rows["stand"]["rms_v"] < 0.05
    assert rows["forward_0.5"]["rms_v"] == pytest.approx(0.5, abs=0.05)
    # Averaging over the nav env's 0.1 s step cannot make a constant miss smaller.
    assert rows["forward_0.5"]["rms_v_step"] == pytest.approx(0.5, abs=0.05)
    assert rows["forward_0.5"]["rms_v_step"] <= rows["forward_0.5"]["rms_v"] + 1e-9
    assert rows["yaw_1.0"]["rms_w"] == pytest.approx(1.0, abs=0.1)
    assert data["falls"]["falls"] == 0 and data["speed"]["env_steps_per_s"] > 0
    assert data["falls"]["falls_per_seed"] == [0, 0]
    assert data["falls"]["command_ramp"] is True
    bad = subprocess.run([*cmd, "--fall-seeds", "0"], capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "--fall-seeds" in bad.stderr


def test_benchmark_runs_the_legged_body(standing_policy):
    from pcbf_gym.benchmark.runner import RunConfig, run_episode

    rec = run_episode("ours", 0, RunConfig(max_steps=10, legged_policy=standing_policy))
    m = rec.metrics
    assert m.steps == 10 and m.timeout and not m.collision and not m.success
    assert m.mean_t_cbf > 0  # the Vessel filter ran on the legged body's scans


def test_the_policy_sees_the_command_ramp_in(standing_policy):
    """A step of the env's command reaches the policy within the task's acceleration limits."""
    env = _env(standing_policy, world={"source": "empty"})
    env.reset(seed=0)
    seen, act = [], env.robot.policy.act
    env.robot.policy.act = lambda obs: seen.append(obs[6:9].copy()) or act(obs)
    env.step(np.array([1.0, -1.0, 2.0], np.float32))  # 5 policy steps of 0.02 s
    np.testing.assert_allclose(seen, [[0.06 * k, -0.06 * k, 0.12 * k] for k in range(1, 6)])
    env.step(np.array([1.0, -1.0, 2.0], np.float32))
    env.reset(seed=1)
    env.step(np.zeros(3, np.float32))  # a reset starts again from rest
    np.testing.assert_allclose(seen[-1], 0.0)
    env.close()
