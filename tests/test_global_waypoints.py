from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env

import pcbf_gym  # noqa: F401
from agents.performance import PerformanceController
from pcbf_gym.wrappers import GlobalWaypoints, VesselSafetyFilter
from pcbf_gym.wrappers.global_waypoints import to_body

# No time limit: with a seed and an iteration limit alone RRT* is reproducible, which
# the checker's same-seed reset comparison needs (a wall-clock limit binds under load).
PLANNER = {"planning_time": None, "seed": 1, "max_iterations": 1500}


def test_goal_is_current_waypoint_in_body_frame():
    env = GlobalWaypoints(gym.make("pcbf_gym/Go2NavWall-v0", lidar={"n_rays": 64}), planner=PLANNER)
    obs, info = env.reset(seed=0)
    wps = env.waypoints_w
    k = info["waypoints"]["index"]
    assert info["waypoints"]["planned"] and k >= 1
    # the current waypoint is the first one beyond the advance radius
    dist = np.linalg.norm(wps - info["pose"][:2], axis=1)
    assert (dist[1:k] < 1.0).all() and dist[k] >= 1.0
    np.testing.assert_allclose(wps[0], env.unwrapped.world.start[:2])
    np.testing.assert_allclose(wps[-1], env.unwrapped.world.goal)
    np.testing.assert_allclose(obs["goal"], to_body(wps[k], info["pose"]), atol=1e-6)


def test_waypoints_advance_and_pipeline_reaches_goal():
    env = VesselSafetyFilter(GlobalWaypoints(gym.make("pcbf_gym/Go2NavWall-v0"), planner=PLANNER))
    ctrl = PerformanceController()
    obs, info = env.reset(seed=0)
    seen = []
    for _ in range(400):
        obs, _, term, trunc, info = env.step(ctrl.act(obs))
        seen.append(info["waypoints"]["index"])
        assert not info["collision"]
        if term or trunc:
            break
    assert info["success"]
    assert seen == sorted(seen) and seen[-1] == info["waypoints"]["count"] - 1


def test_map_exclude_plans_through_unmapped_obstacles():
    env = GlobalWaypoints(gym.make("pcbf_gym/Go2NavWall-v0", lidar={"n_rays": 64}), planner=PLANNER)
    env.reset(seed=0, options={"map_exclude": [0, 1, 2]})  # the whole wall unmapped
    wps = env.waypoints_w
    assert len(wps) >= 2
    path = np.diff(wps, axis=0)
    assert np.linalg.norm(path, axis=1).sum() == pytest.approx(6.0, abs=1e-6)  # straight line


def test_checker_and_errors():
    env = GlobalWaypoints(gym.make("pcbf_gym/Go2Nav-v0", lidar={"n_rays": 64}), planner=PLANNER)
    gym_check_env(env, skip_render_check=True)
    with pytest.raises(TypeError, match="Dict observation"):
        GlobalWaypoints(gym.make("CartPole-v1"))
    with pytest.raises(ValueError, match="advance_radius"):
        GlobalWaypoints(gym.make("pcbf_gym/Go2Nav-v0"), advance_radius=math.nan)
