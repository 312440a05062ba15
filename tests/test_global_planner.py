from __future__ import annotations

import itertools
import math
import sys

import numpy as np
import pytest

from pcbf_gym.config import ConfigError, from_dict
from pcbf_gym.planning.global_planner import (
    DEFAULT_INFLATE,
    GlobalPath,
    GlobalPlanner,
    GlobalPlannerConfig,
    path_is_free,
)
from pcbf_gym.robots.go2_model import FOOTPRINT_HALF_EXTENTS, FOOTPRINT_OFFSET_B
from pcbf_gym.worlds import Box, World, paper_world, wall_world

pytest.importorskip("ompl")

FAST = GlobalPlannerConfig(planning_time=0.1)


def _blocked_world() -> World:
    """One box across the straight line from (0, 0) to (5, 0)."""
    return World(
        obstacles=(Box((2.5, 0.0), (0.3, 2.0)),),
        start=(0.0, 0.0, 0.0),
        goal=(5.0, 0.0),
        bounds=(-2.0, 7.0, -4.0, 4.0),
        name="blocked",
    )


def _dense(points: np.ndarray, step: float) -> np.ndarray:
    out = [points[:1]]
    for a, b in itertools.pairwise(points):
        n = max(1, math.ceil(np.linalg.norm(b - a) / step))
        out.append(a + (np.arange(1, n + 1) / n)[:, None] * (b - a))
    return np.concatenate(out)


def _check_path(planner: GlobalPlanner, world: World, path: GlobalPath, exclude=()) -> None:
    cfg = planner.config
    start, goal = np.array(world.start[:2]), np.array(world.goal)
    assert path.solved and path.exact
    wp = path.waypoints_w
    assert wp.dtype == np.float64 and wp.ndim == 2 and wp.shape[1] == 2 and len(wp) >= 2
    np.testing.assert_array_equal(wp[0], start)
    np.testing.assert_array_equal(wp[-1], goal)
    grid = planner.occupancy_grid(world, exclude)
    assert path_is_free(grid, wp, step=cfg.resolution / 4)
    # Exact geometry: every point keeps the inflation radius up to one cell.
    kept = world.without_obstacles(exclude)
    if kept.obstacles:
        assert kept.distance(_dense(wp, 0.01)).min() > cfg.inflate - cfg.resolution
    seg = np.linalg.norm(np.diff(wp, axis=0), axis=1)
    assert path.length == pytest.approx(seg.sum())
    assert path.length >= np.linalg.norm(goal - start) - 1e-9
    assert seg.max() <= cfg.waypoint_spacing + 1e-9
    assert path.plan_time > 0.0


@pytest.mark.parametrize("seed", [0, 3, 7])
def test_paper_worlds_solved_and_free(seed: int) -> None:
    world = paper_world(seed)
    planner = GlobalPlanner(FAST)
    path = planner.plan(world, world.start[:2], world.goal)
    _check_path(planner, world, path)
    assert path.iterations > 0
    # Detour, but not absurdly long (12.73 m straight line).
    assert path.length < 1.5 * np.linalg.norm(np.subtract(world.goal, world.start[:2]))


def test_wall_world_goes_around_the_wall() -> None:
    world = wall_world()
    planner = GlobalPlanner(FAST)
    path = planner.plan(world)  # start/goal default to the world's
    _check_path(planner, world, path)
    # The wall spans y in [-1.2, 1.2]: the path must pass beyond one of its ends.
    dense = _dense(path.waypoints_w, 0.02)
    crossing = dense[np.abs(dense[:, 0] - 3.0) < 0.05]
    assert len(crossing) > 0 and np.all(np.abs(crossing[:, 1]) > 1.2 + DEFAULT_INFLATE - 0.05)


def test_exclude_lets_the_path_through_the_obstacle() -> None:
    world = _blocked_world()
    planner = GlobalPlanner(FAST)
    blocked = planner.plan(world)
    _check_path(planner, world, blocked)
    assert blocked.length > 5.5
    assert blocked.iterations > 0

    free = planner.plan(world, exclude=(0,))
    _check_path(planner, world, free, exclude=(0,))
    assert free.length == pytest.approx(5.0)
    assert free.status == "straight line"
    assert np.any(world.distance(_dense(free.waypoints_w, 0.02)) < 0.0)  # through the box

    rrt = GlobalPlanner(GlobalPlannerConfig(planning_time=0.1, shortcut_straight_line=False))
    near_straight = rrt.plan(world, exclude=(0,))
    _check_path(rrt, world, near_straight, exclude=(0,))
    assert near_straight.iterations > 0
    assert near_straight.length < 5.1


def test_seeded_iteration_limited_plans_are_reproducible() -> None:
    world = paper_world(1)
    cfg = GlobalPlannerConfig(planning_time=None, max_iterations=600, seed=11)
    a = GlobalPlanner(cfg).plan(world)
    b = GlobalPlanner(cfg).plan(world)
    assert a.iterations == b.iterations == 600
    np.testing.assert_array_equal(a.waypoints_w, b.waypoints_w)
    other = GlobalPlanner(GlobalPlannerConfig(planning_time=None, max_iterations=600, seed=12))
    c = other.plan(world)
    assert c.solved
    assert c.waypoints_w.shape != a.waypoints_w.shape or not np.array_equal(
        c.waypoints_w, a.waypoints_w
    )


def test_no_interpolation_and_no_simplification() -> None:
    world = paper_world(2)
    sparse = GlobalPlanner(GlobalPlannerConfig(planning_time=0.1, waypoint_spacing=None))
    path = sparse.plan(world)
    assert path.solved
    assert path_is_free(sparse.occupancy_grid(world), path.waypoints_w)
    raw = GlobalPlanner(
        GlobalPlannerConfig(planning_time=0.1, simplify=False, waypoint_spacing=None)
    ).plan(world)
    assert raw.solved
    assert path_is_free(sparse.occupancy_grid(world), raw.waypoints_w)


def test_start_or_goal_in_collision_raises() -> None:
    world = _blocked_world()
    planner = GlobalPlanner(FAST)
    with pytest.raises(ValueError, match=r"start .* collision"):
        planner.plan(world, (2.5, 0.0), (5.0, 0.0))
    with pytest.raises(ValueError, match=r"goal .* collision"):
        planner.plan(world, (0.0, 0.0), (2.5 + 0.3 + 0.4, 1.0))  # inside the inflation
    with pytest.raises(ValueError, match="outside the map"):
        planner.plan(world, (0.0, 0.0), (50.0, 0.0))
    with pytest.raises(ValueError, match="start_xy"):
        planner.plan(world, (np.nan, 0.0), (5.0, 0.0))
    # Excluding the obstacle frees the start.
    assert planner.plan(world, (2.5, 0.0), (5.0, 0.0), exclude=(0,)).solved
    with pytest.raises(ValueError):
        planner.plan(world, exclude=(3,))


def test_enclosed_goal_is_unsolved_without_raising() -> None:
    ring = tuple(
        Box((5.0 + dx, dy), (hx, hy))
        for dx, dy, hx, hy in [
            (0.0, 1.5, 1.7, 0.2),
            (0.0, -1.5, 1.7, 0.2),
            (1.5, 0.0, 0.2, 1.7),
            (-1.5, 0.0, 0.2, 1.7),
        ]
    )
    world = World(obstacles=ring, start=(0, 0, 0), goal=(5.0, 0.0), bounds=(-2, 8, -4, 4))
    cfg = GlobalPlannerConfig(planning_time=0.05)
    path = GlobalPlanner(cfg).plan(world)
    assert not path.solved and not path.exact
    np.testing.assert_array_equal(path.waypoints_w[0], world.start[:2])
    approx = GlobalPlanner(GlobalPlannerConfig(planning_time=0.05, allow_approximate=True)).plan(
        world
    )
    assert approx.solved and not approx.exact
    assert np.linalg.norm(approx.waypoints_w[-1] - world.goal) > 1.0
    assert path_is_free(GlobalPlanner(cfg).occupancy_grid(world), approx.waypoints_w)


def test_plan_on_grid_matches_plan() -> None:
    world = _blocked_world()
    planner = GlobalPlanner(FAST)
    grid = planner.occupancy_grid(world)
    path = planner.plan_on_grid(grid, (0.0, 0.0), (5.0, 0.0))
    assert path.solved and path_is_free(grid, path.waypoints_w)
    with pytest.raises(ValueError, match="OccupancyGrid"):
        planner.plan_on_grid(world, (0.0, 0.0), (5.0, 0.0))


def test_config_validation() -> None:
    cfg = GlobalPlannerConfig()
    assert cfg.resolution == 0.05 and cfg.planning_time == 0.5 and cfg.waypoint_spacing == 1.0
    with pytest.raises(ConfigError, match="bogus"):
        from_dict(GlobalPlannerConfig, {"bogus": 1})
    assert from_dict(GlobalPlannerConfig, {"inflate": 1}).inflate == 1.0
    bad = [
        {"resolution": 0.0},
        {"inflate": -0.1},
        {"planning_time": -1.0},
        {"planning_time": None, "max_iterations": None},
        {"max_iterations": 0},
        {"seed": -1},
        {"waypoint_spacing": 0.0},
        {"range": float("nan")},
        {"goal_bias": 1.5},
        {"simplify": "yes"},
    ]
    for kwargs in bad:
        with pytest.raises(ValueError, match=next(iter(kwargs))):
            GlobalPlannerConfig(**kwargs)
    with pytest.raises(ValueError, match="GlobalPlannerConfig"):
        GlobalPlanner({"inflate": 0.5})  # type: ignore[arg-type]


def test_default_inflate_covers_the_footprint() -> None:
    hx, hy = FOOTPRINT_HALF_EXTENTS
    ox, oy = FOOTPRINT_OFFSET_B
    circumradius = math.hypot(abs(ox) + hx, abs(oy) + hy)
    assert GlobalPlannerConfig().inflate == DEFAULT_INFLATE >= circumradius


def test_path_is_free_and_global_path() -> None:
    world = _blocked_world()
    grid = world.occupancy_grid(0.05)
    assert path_is_free(grid, [[0.0, 0.0], [0.0, 3.0]])
    assert path_is_free(grid, [[0.0, 0.0]])
    assert not path_is_free(grid, [[0.0, 0.0], [5.0, 0.0]])
    assert not path_is_free(grid, [[0.0, 0.0], [100.0, 0.0]])  # leaves the map
    with pytest.raises(ValueError, match="waypoints"):
        path_is_free(grid, np.zeros((3, 3)))
    with pytest.raises(ValueError, match="step"):
        path_is_free(grid, [[0.0, 0.0]], step=0.0)
    path = GlobalPath(np.zeros((2, 2)), 0.0, True, True, 0.1)
    with pytest.raises(ValueError):
        path.waypoints_w[0, 0] = 1.0
    with pytest.raises(ValueError, match="waypoints_w"):
        GlobalPath(np.zeros((0, 2)), 0.0, False, False, 0.0)


def test_missing_ompl_raises_import_error(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "ompl", None)
    with pytest.raises(ImportError, match=r"pip install .pcbf-gym\[planning\]."):
        GlobalPlanner(FAST).plan(_blocked_world())
