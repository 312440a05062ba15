"""The paper's pipeline end to end: ablation on the wall, random worlds, the demo."""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env

import pcbf_gym  # noqa: F401
from agents.performance import PerformanceController
from pcbf_gym.wrappers import GlobalWaypoints, MarinerSubgoal, VesselSafetyFilter

ROOT = Path(__file__).resolve().parents[1]
PLANNER = {"planning_time": 0.3, "seed": 3}


def _episode(env: gym.Env, options: dict | None = None, steps: int = 600) -> tuple[dict, bool]:
    ctrl = PerformanceController()
    obs, info = env.reset(seed=0, options=options)
    contact = bool(info["collision"])
    for _ in range(steps):
        obs, _, term, trunc, info = env.step(ctrl.act(obs))
        contact |= info["collision"]
        if term or trunc:
            break
    return info, contact


def test_ablation_on_the_wall():
    wall = lambda: gym.make("pcbf_gym/Go2NavWall-v0")  # noqa: E731
    info, contact = _episode(VesselSafetyFilter(wall()))
    assert not contact and not info["success"]  # Vessel alone: standstill before the wall
    assert abs(info["safety"]["u_safe"][0]) < 1e-2 and info["pose"][0] < 2.8
    info, contact = _episode(MarinerSubgoal(wall()))
    assert contact  # Mariner without the filter collides
    info, contact = _episode(VesselSafetyFilter(MarinerSubgoal(wall())))
    assert info["success"] and not contact  # both together reach the goal


@pytest.mark.parametrize("world_id", range(10))
def test_complete_pipeline_on_random_worlds(world_id):
    env = VesselSafetyFilter(MarinerSubgoal(gym.make("pcbf_gym/Go2Nav-v0")))
    info, contact = _episode(env, {"world_id": world_id})
    assert info["success"] and not contact


@pytest.mark.parametrize("world_id", range(10))
def test_pipeline_with_global_planner_on_partial_map(world_id):
    env = VesselSafetyFilter(
        MarinerSubgoal(GlobalWaypoints(gym.make("pcbf_gym/Go2Nav-v0"), planner=PLANNER))
    )
    info, contact = _episode(env, {"world_id": world_id, "map_exclude": [0, 1]})
    assert not contact and info["success"]


@pytest.mark.parametrize("selection", ["segment", "tip"])
def test_fused_warp_update_drives_like_the_numpy_one(selection):
    """The one-launch Warp update (backend="warp") picks the numpy path's subgoals."""
    runs = []
    for backend in ("numpy", "warp"):
        env = MarinerSubgoal(
            gym.make("pcbf_gym/Go2Nav-v0"), mode="replace", backend=backend, selection=selection
        )
        assert (env._fused is not None) == (backend == "warp")
        ctrl = PerformanceController()
        obs, info = env.reset(seed=0, options={"world_id": 4})
        trace = []
        for _ in range(60):
            obs, _, term, trunc, info = env.step(ctrl.act(obs))
            m = info["mariner"]
            if m["updated"]:
                trace.append((m["index"], m["scales"], m["tips_b"], m["valid"], info["pose"]))
            if term or trunc:
                break
        runs.append(trace)
    assert len(runs[0]) == len(runs[1]) >= 10
    for (i0, s0, t0, v0, p0), (i1, s1, t1, v1, p1) in zip(*runs, strict=True):
        assert i0 == i1 and (v0 == v1).all()
        assert s1.dtype == np.float64 and t1.shape == (100, 3)
        np.testing.assert_allclose(s1, s0, atol=1e-5)
        np.testing.assert_allclose(t1, t0, atol=1e-5)
        np.testing.assert_allclose(p1, p0, atol=1e-4)


def test_mariner_wrapper_spaces_rate_and_checker():
    env = MarinerSubgoal(gym.make("pcbf_gym/Go2Nav-v0", lidar={"n_rays": 256}))
    assert "subgoal" in env.observation_space.spaces
    obs, info = env.reset(seed=0)
    assert info["mariner"]["updated"] and env.observation_space.contains(obs)
    updates = []
    for _ in range(10):
        obs, _, _, _, info = env.step(np.zeros(3, np.float32))
        updates.append(info["mariner"]["updated"])
    assert updates == [False, False, False, False, True] * 2  # every 5 steps = 2 Hz
    assert info["mariner"]["scales"].shape == (100,)
    checked = MarinerSubgoal(gym.make("pcbf_gym/Go2Nav-v0", lidar={"n_rays": 128}), timing=False)
    gym_check_env(checked, skip_render_check=True)
    replaced = MarinerSubgoal(gym.make("pcbf_gym/Go2Nav-v0"), mode="replace")
    assert replaced.observation_space == replaced.env.observation_space


def test_subgoal_is_held_in_world_frame_between_updates():
    env = MarinerSubgoal(gym.make("pcbf_gym/Go2NavEmpty-v0", lidar={"n_rays": 64}))
    obs, info = env.reset(seed=0)
    target_w = env.subgoal_w
    for _ in range(3):
        obs, _, _, _, info = env.step(np.array([0.5, 0.0, 0.5], np.float32))
        x, y, yaw = info["pose"]
        c, s = np.cos(yaw), np.sin(yaw)
        back = np.array(
            [
                x + c * obs["subgoal"][0] - s * obs["subgoal"][1],
                y + s * obs["subgoal"][0] + c * obs["subgoal"][1],
            ]
        )
        np.testing.assert_allclose(back, target_w, atol=1e-5)


def test_wrappers_pass_sb3_checker():
    from stable_baselines3.common.env_checker import check_env

    stack = VesselSafetyFilter(
        MarinerSubgoal(
            GlobalWaypoints(gym.make("pcbf_gym/Go2Nav-v0", lidar={"n_rays": 128}), planner=PLANNER)
        )
    )
    with pytest.warns(UserWarning):
        check_env(stack, warn=True)
    gym_check_env(
        VesselSafetyFilter(
            MarinerSubgoal(gym.make("pcbf_gym/Go2Nav-v0", lidar={"n_rays": 128}), timing=False),
            timing=False,
        ),
        skip_render_check=True,
    )


def test_mariner_wrapper_errors():
    with pytest.raises(TypeError, match="Dict observation"):
        MarinerSubgoal(gym.make("CartPole-v1"))
    with pytest.raises(ValueError, match="every"):
        MarinerSubgoal(gym.make("pcbf_gym/Go2Nav-v0"), every=0)
    with pytest.raises(ValueError, match="mode"):
        MarinerSubgoal(gym.make("pcbf_gym/Go2Nav-v0"), mode="merge")
    with pytest.raises(TypeError, match="already has"):
        MarinerSubgoal(MarinerSubgoal(gym.make("pcbf_gym/Go2Nav-v0")))
    for backend in ("numpy", "warp"):
        env = MarinerSubgoal(gym.make("pcbf_gym/Go2Nav-v0"), backend=backend)
        obs, info = env.reset(seed=0)
        with pytest.raises(ValueError, match="must be finite"):
            env._plan({**obs, "goal": np.array([np.nan, 0.0])}, info, info["pose"])
        info = {**info, "points_b": np.array([[1.0, 0.0, 0.25], [np.inf, 0.0, 0.0]])}
        with pytest.raises(ValueError, match=r"NaN or inf coordinates in rows \[1\]"):
            env._plan(obs, info, info["pose"])


def test_demo_runs_and_writes_png(tmp_path, run_script):
    res = run_script(
        "demo.py",
        *("--world", "wall", "--max-steps", 60, "--plan-time", 0.1),
        *("--video", "none", "--out", tmp_path),
        timeout=300,
    )
    assert res.returncode == 0, res.stdout + res.stderr
    assert "success" in res.stdout and (tmp_path / "demo.png").stat().st_size > 10_000
