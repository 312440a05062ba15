"""Benchmark metrics among moving obstacles: the moving distance against brute force,
the collision split, the safety trace, and the runner's motion settings."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from pcbf_gym.benchmark.metrics import (
    EpisodeMetrics,
    MetricsConfig,
    SafetyTrace,
    episode_metrics,
    min_distance,
)
from pcbf_gym.benchmark.runner import RunConfig, run_episode
from pcbf_gym.config import ConfigError
from pcbf_gym.robots.go2_model import FOOTPRINT_HALF_EXTENTS, FOOTPRINT_OFFSET_B
from pcbf_gym.worlds.corridor import corridor_world
from pcbf_gym.worlds.motion import MotionConfig
from pcbf_gym.worlds.obstacles import Box, Cylinder
from pcbf_gym.worlds.world import World

WORLD = World(
    obstacles=(Box((3.0, 1.0), (0.4, 0.3), yaw=0.5), Cylinder((2.0, -1.5), 0.3)),
    goal=(5.0, 0.0),
)


def test_moving_min_distance_is_the_moved_worlds_distance():
    rng = np.random.default_rng(0)
    t = 40
    poses = np.column_stack(
        [np.linspace(0, 4, t), rng.uniform(-0.5, 0.5, t), rng.uniform(-3, 3, t)]
    )
    start = np.array([o.center for o in WORLD.obstacles])
    xy = start[None] + np.cumsum(rng.uniform(-0.2, 0.2, (t, 2, 2)), axis=0)
    brute = math.inf
    for k in range(t):
        moved = [
            dataclasses.replace(o, center=tuple(xy[k, j])) for j, o in enumerate(WORLD.obstacles)
        ]
        w = World(obstacles=tuple(moved))
        d = w.footprint_distances(poses[k : k + 1], FOOTPRINT_HALF_EXTENTS, FOOTPRINT_OFFSET_B)
        brute = min(brute, float(d[0]))
    assert min_distance(WORLD, poses, obstacle_xy=xy) == pytest.approx(brute, abs=1e-12)
    still = np.broadcast_to(start, (t, 2, 2))
    assert min_distance(WORLD, poses, obstacle_xy=still) == pytest.approx(
        min_distance(WORLD, poses), abs=1e-12
    )
    with pytest.raises(ValueError, match="obstacle_xy"):
        min_distance(WORLD, poses, obstacle_xy=xy[:, :1])


def _metrics(collision: bool, end_speed: float | None, **kw) -> EpisodeMetrics:
    poses = np.array([[0.0, 0.0, 0.0], [0.5, 0.0, 0.0]])
    return episode_metrics(WORLD, poses, False, collision, not collision, [], None, 0.1,
                           end_speed=end_speed, **kw)  # fmt: skip


def test_a_collision_is_split_by_the_robot_speed():
    moving = _metrics(True, 0.4)
    assert moving.collision_moving and not moving.collision_stopped
    hit = _metrics(True, 0.01)
    assert hit.collision_stopped and not hit.collision_moving
    assert _metrics(True, 0.01, config=MetricsConfig(stopped_speed=0.005)).collision_moving
    calm = _metrics(False, 0.0)
    assert not (calm.collision_moving or calm.collision_stopped)
    assert _metrics(True, None).collision_moving  # unknown speed: it moved
    with pytest.raises(ValueError, match="collision_moving"):
        dataclasses.replace(moving, collision_stopped=True)
    with pytest.raises(ValueError, match="end_speed"):
        _metrics(True, -1.0)


def test_the_safety_trace_summary():
    trace = SafetyTrace()
    trace.add({"h": 0.2, "h_hold_min": -0.1, "status": "box", "intervention": 0.5})
    trace.add({"h": -0.1, "h_hold_min": -0.2, "status": "infeasible", "intervention": 0.1})
    trace.add({"h": math.inf, "status": "pass", "escape": True, "intervention": 0.0})
    trace.add(None)  # a step that reported nothing
    trace.add({"infeasible": False, "intervention": None})  # an agent's own report
    s = trace.summary()
    assert s["h_negative_share"] == pytest.approx(1 / 3)
    assert s["h_hold_negative_share"] == pytest.approx(1.0)
    assert s["infeasible_share"] == pytest.approx(2 / 4)
    assert s["mean_intervention"] == pytest.approx(0.2)
    assert SafetyTrace().summary() == dict.fromkeys(s)
    m = _metrics(False, 0.0, safety=trace)
    assert m.infeasible_share == pytest.approx(0.5)
    assert EpisodeMetrics.from_dict(m.to_dict()) == m


def test_old_records_without_the_new_fields_still_load():
    m = _metrics(False, 0.0)
    old = {k: v for k, v in m.to_dict().items() if k not in {"moving", "infeasible_share"}}
    assert EpisodeMetrics.from_dict(old) == m


def test_run_config_motion_cache_and_corridor():
    motion = MotionConfig(moving_share=(0.5, 0.5), speed=(0.5, 0.5), crowd=(0, 0))
    assert RunConfig().cache_tag() == ""
    tag = RunConfig(motion=motion).cache_tag()
    assert tag.startswith("_paper-motion-")
    assert tag != RunConfig(motion=dataclasses.replace(motion, speed=(1.0, 1.0))).cache_tag()
    assert RunConfig(motion=motion).env_kwargs()["motion"]["speed"] == (0.5, 0.5)
    opts = RunConfig(motion=motion, scenario="corridor").reset_options(3)
    assert opts["world"] == corridor_world(3)
    with pytest.raises(ValueError, match="scenario"):
        RunConfig(scenario="corridor")
    with pytest.raises((ValueError, ConfigError)):
        corridor_world(-1)


def test_static_runner_episode_reports_the_new_metrics():
    import agents.benchmark_methods  # noqa: F401  (registers the methods)

    rec = run_episode("ours_robust", 0, RunConfig(max_steps=15))
    m = rec.metrics
    assert not m.moving and not m.collision_stopped
    assert m.h_negative_share == 0.0 and m.infeasible_share is not None


def test_moving_runner_episode_follows_the_obstacles():
    import agents.benchmark_methods  # noqa: F401

    motion = MotionConfig(moving_share=(1.0, 1.0), speed=(1.0, 1.0), crowd=(1, 1))
    rec = run_episode("vo_shield", 2, RunConfig(max_steps=15, motion=motion))
    assert rec.metrics.moving and rec.metrics.infeasible_share is not None
    assert rec.metrics.h_negative_share is None  # the shield reports no barrier


def test_the_robust_methods_bound_is_the_motions_top_speed():
    from agents.benchmark_methods import speed_bound

    assert speed_bound({}) == 0.0
    m = MotionConfig(moving_share=(0.3, 0.3), speed=(0.2, 0.5), crowd=(0, 0))
    assert speed_bound(RunConfig(motion=m).env_kwargs()) == 0.5
    crowd = dataclasses.replace(m, crowd=(2, 2))
    assert speed_bound({"motion": crowd}) == pytest.approx(0.5 * crowd.social.max_speed_factor)
    still = MotionConfig(moving_share=(0.0, 0.0), crowd=(0, 0))
    assert speed_bound({"motion": still}) == 0.0


def test_the_estimate_method_filters_with_velocity_estimates_among_moving_obstacles():
    from agents.benchmark_methods import ESTIMATE_ERROR
    from pcbf_gym.benchmark.registry import get_method

    motion = MotionConfig(moving_share=(1.0, 1.0), speed=(0.5, 0.5), crowd=(0, 0))
    env, _ = get_method("ours_estimate").build(RunConfig(motion=motion).env_kwargs())
    cfg = env.core.config
    assert cfg.obstacle_velocity == "estimate" and cfg.obstacle_speed == 0.5
    assert cfg.velocity_error == ESTIMATE_ERROR
    env.close()
    static, _ = get_method("ours_estimate").build(RunConfig().env_kwargs())
    assert static.core.config.obstacle_speed == 0.0  # static worlds: ours
    static.close()
    rec = run_episode("ours_estimate", 2, RunConfig(max_steps=15, motion=motion))
    assert rec.metrics.moving and rec.metrics.h_negative_share is not None


def test_the_half_bound_method_tells_the_filter_half_the_top_speed():
    from pcbf_gym.benchmark.registry import get_method

    motion = MotionConfig(moving_share=(1.0, 1.0), speed=(0.6, 0.6), crowd=(0, 0))
    env, _ = get_method("ours_robust_half").build(RunConfig(motion=motion).env_kwargs())
    assert env.core.config.obstacle_speed == pytest.approx(0.3)
    assert env.core.config.obstacle_velocity != "estimate"
    env.close()
