"""The locomotion policy that ships in the package (issue 7, part 2)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import pcbf_gym  # noqa: F401
from pcbf_gym.locomotion.evaluation import TrackingResult, track_command, tracking_env
from pcbf_gym.robots.legged_policy import OBS_SIZE, LocomotionPolicy, packaged_policy_path


@pytest.fixture(scope="module")
def policy() -> LocomotionPolicy:
    return LocomotionPolicy(packaged_policy_path())


def test_loads_from_the_package_and_is_deterministic(policy):
    assert packaged_policy_path().is_file() and policy.n_obs == OBS_SIZE
    assert "iteration" in policy.metadata
    obs = np.random.default_rng(0).normal(size=OBS_SIZE).astype(np.float32)
    a = policy.act(obs)
    assert a.shape == (12,) and np.array_equal(a, policy.act(obs))
    assert np.array_equal(a, LocomotionPolicy(packaged_policy_path()).act(obs))


def test_tracks_a_forward_command_within_the_target(policy):
    r = track_command(policy, (0.5, 0.0, 0.0), seconds=4.0)
    assert r.meets_target, r
    standing = track_command(policy, (0.0, 0.0, 0.0), seconds=2.0)
    assert standing.meets_target and standing.rms_v < 0.05, standing


def test_tracking_measures_a_miss(standing_policy):
    """A policy that only stands misses a 0.5 m/s command by 0.5 m/s."""
    r = track_command(LocomotionPolicy(standing_policy), (0.5, 0.0, 0.0), seconds=2.0)
    assert isinstance(r, TrackingResult) and not r.fell and not r.meets_target
    assert r.rms_v == pytest.approx(0.5, abs=0.05) and r.rms_v_step <= r.rms_v + 1e-9


def test_bad_tracking_inputs(policy):
    with pytest.raises(ValueError, match="command"):
        track_command(policy, (0.5, np.nan, 0.0), seconds=2.0)
    with pytest.raises(ValueError, match="seconds"):
        track_command(policy, (0.5, 0.0, 0.0), seconds=0.5)
    with pytest.raises(ValueError, match="multiple"):
        track_command(policy, (0.5, 0.0, 0.0), seconds=2.0, nav_dt=0.03)
    with pytest.raises(ValueError, match="shorter"):
        track_command(policy, (0.5, 0.0, 0.0), seconds=4.0, env=tracking_env(2.0))


def test_legged_id_walks_on_the_packaged_policy():
    env = gym.make("pcbf_gym/Go2NavLegged-v0", lidar={"n_rays": 256})
    _, info = env.reset(seed=0)
    start = info["pose"].copy()
    for _ in range(10):  # 1 s at 0.5 m/s
        _, _, term, _, info = env.step(np.array([0.5, 0.0, 0.0], np.float32))
        assert not info["fall"]
        if term:
            break
    heading = np.array([np.cos(start[2]), np.sin(start[2])])
    assert float((info["pose"][:2] - start[:2]) @ heading) > 0.3
    env.close()


def test_benchmark_script_switches_to_the_legged_body(tmp_path, run_script):
    import json

    args = ["--legged", "--worlds", "1", "--methods", "ours", "--max-steps", "5"]
    args += ["--workers", "1", "--no-plots"]
    args += ["--cache", str(tmp_path / "cache"), "--out", str(tmp_path / "out")]
    res = run_script("benchmark.py", *args)
    assert res.returncode == 0, res.stderr[-2000:]
    (folder,) = (tmp_path / "cache").iterdir()
    assert "_legged-go2_locomotion_policy-" in folder.name
    assert json.loads((tmp_path / "out" / "summary.json").read_text())
    bad = run_script("benchmark.py", "--legged-policy", tmp_path / "no.npz")
    assert bad.returncode == 2 and "is not a file" in bad.stderr
