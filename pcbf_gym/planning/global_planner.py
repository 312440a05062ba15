"""Global planner: RRT* on a 2D occupancy map through OMPL's Python bindings.

This is the first stage of the paper's pipeline (global planner, Mariner, performance
controller, safety filter): an asymptotically optimal RRT* path from the start to the goal on a 2D
occupancy map of the obstacles known when the map was made. Obstacles added later are
left out of the map (``exclude``); only the point-cloud filter sees them.

Pipeline of ``GlobalPlanner.plan``:

1. Rasterise the world's obstacles (minus ``exclude``) into an ``OccupancyGrid``
   inflated by ``GlobalPlannerConfig.inflate`` (the robot's size plus a margin), so the
   robot is planned as a point.
2. Plan with OMPL: ``RealVectorStateSpace(2)`` bounded by the grid, a state validity
   checker on the grid, motion validation at the grid resolution, ``RRTstar`` with a
   path-length objective, stopped by a time and/or iteration limit.
3. Simplify the path (``SimpleSetup.simplifySolution``: shortcutting, vertex reduction,
   B-spline smoothing; every change is collision checked) and optionally interpolate it
   so consecutive waypoints are at most ``waypoint_spacing`` apart.

Collision guarantee: OMPL checks a state against the *planning grid*, which is the
inflated grid grown by one cell (3 x 3 dilation), and checks motions at spacing at most
one cell. Every point of a checked segment then lies within half a cell (per axis) of a
checked state, hence in a cell adjacent to a free planning-grid cell, which is free on
the inflated grid. So every point of the returned path, not only the samples, lies in a
free cell of ``world.occupancy_grid(resolution, exclude, inflate)`` (see
``path_is_free``). The price is up to one extra cell of clearance.

All positions are (x, y) in the world frame W, in metres; times in seconds.

OMPL (``pip install ompl``, >= 2.0 with the nanobind bindings: ``ompl.base``,
``ompl.geometric``, ``ompl.util``) is imported lazily, at the first ``plan`` call.

Example:
    >>> from pcbf_gym.planning.global_planner import GlobalPlanner, GlobalPlannerConfig
    >>> from pcbf_gym.worlds import wall_world
    >>> world = wall_world()
    >>> path = GlobalPlanner(GlobalPlannerConfig(planning_time=0.2)).plan(
    ...     world, world.start[:2], world.goal
    ... )
    >>> path.solved and path.length > 6.0
    True
"""

from __future__ import annotations

import itertools
import math
import time
from collections.abc import Iterable
from dataclasses import dataclass
from types import ModuleType
from typing import Any

import numpy as np
from numpy.typing import NDArray

from pcbf_gym.config import Config
from pcbf_gym.utils import checks
from pcbf_gym.utils.frames import path_length
from pcbf_gym.utils.optional import require_extra
from pcbf_gym.worlds import OccupancyGrid, World

__all__ = [
    "DEFAULT_INFLATE",
    "GlobalPath",
    "GlobalPlanner",
    "GlobalPlannerConfig",
    "path_is_free",
]

FloatArray = NDArray[np.float64]

DEFAULT_INFLATE: float = 0.5
"""Default map inflation radius, m.

The Go2 footprint rectangle (``go2_model.FOOTPRINT_HALF_EXTENTS`` = (0.3555, 0.164) m,
centred at ``FOOTPRINT_OFFSET_B`` = (-0.015, 0) m) fits in a disc of radius
``hypot(0.3555 + 0.0154, 0.164)`` = 0.406 m about the base origin, so a point path on a
map inflated by 0.406 m is collision free for every heading (the robot turns in place
and the performance controller steers it freely). Adding a ~0.1 m margin for tracking
error gives 0.5 m, which is also the Vessel's major semi-axis ``a`` (the paper's value), so the
filter's (0.5, 0.3) m ellipse fits along the path at any yaw and the filter is not
engaged by obstacles in the map. The paper worlds keep obstacles >= 1.25 m apart and
>= 1 m from start and goal, so 0.5 m closes no gap.
"""


@dataclass(frozen=True)
class GlobalPlannerConfig(Config):
    """Parameters of ``GlobalPlanner`` (lengths in m, times in s, frame W).

    Attributes:
        resolution: Occupancy grid cell size, m, > 0. Motions are collision checked at
            states at most one cell apart.
        inflate: Obstacle growth radius of the map, m, >= 0: the robot's size plus a
            margin (``DEFAULT_INFLATE``, 0.5 m: footprint circumradius 0.41 m + margin).
        planning_time: RRT* wall-clock limit, s, > 0, or None for no time limit (then
            ``max_iterations`` must be set). RRT* keeps improving its path until a limit
            is hit (it does not stop at the first solution).
        max_iterations: RRT* iteration limit, >= 1, or None for none. With ``seed`` and
            no binding time limit, planning is reproducible; a time limit alone is not
            (the iteration count depends on the machine's speed).
        seed: Seed, >= 0, for OMPL's process-wide random number generator, set before
            every ``plan`` call (OMPL is given ``seed + 1``: it rejects 0). None leaves
            OMPL's random seed alone.
        simplify: Simplify the RRT* path (shortcuts, vertex reduction, smoothing).
        waypoint_spacing: Maximum distance between consecutive returned waypoints, m,
            > 0 (segments are split evenly; vertices are kept), or None to return the
            path's vertices only.
        range: RRT* maximum extension length, m, > 0, or None for OMPL's default (20 %
            of the map's diagonal).
        goal_bias: Probability, in [0, 1], that RRT* samples the goal.
        allow_approximate: Whether an approximate solution (a path to the reachable state
            closest to the goal, when the goal is unreachable within the limits) counts
            as ``solved``. False: ``solved`` implies the path reaches the goal.
        shortcut_straight_line: Return the straight segment without running RRT* when
            it is collision free (it is then the optimal path).
    """

    resolution: float = 0.05
    inflate: float = DEFAULT_INFLATE
    planning_time: float | None = 0.5
    max_iterations: int | None = None
    seed: int | None = None
    simplify: bool = True
    waypoint_spacing: float | None = 1.0
    range: float | None = None
    goal_bias: float = 0.05
    allow_approximate: bool = False
    shortcut_straight_line: bool = True

    def __post_init__(self) -> None:
        super().__post_init__()
        checks.positive("resolution", self.resolution)
        checks.nonnegative("inflate", self.inflate)
        for name in ("planning_time", "waypoint_spacing", "range"):
            if getattr(self, name) is not None:
                checks.positive(name, getattr(self, name))
        if self.max_iterations is not None:
            checks.integer("max_iterations", self.max_iterations, minimum=1)
        if self.planning_time is None and self.max_iterations is None:
            raise ValueError("planning_time and max_iterations cannot both be None (no limit)")
        if self.seed is not None:
            checks.integer("seed", self.seed, minimum=0)
        checks.probability("goal_bias", self.goal_bias)


@dataclass(frozen=True)
class GlobalPath:
    """Result of ``GlobalPlanner.plan``.

    Attributes:
        waypoints_w: (K, 2) float64 (x, y) waypoints, m, frame W, read-only; row 0 is the
            start and, when ``exact``, row K-1 is the goal. An unsolved plan without any
            OMPL path holds the start only (K = 1).
        length: Polyline length of ``waypoints_w``, m.
        solved: Whether the path is usable: an exact solution, or an approximate one when
            ``GlobalPlannerConfig.allow_approximate``.
        exact: Whether the path reaches the goal.
        plan_time: Wall-clock time of the whole ``plan`` call, s (map, RRT*,
            simplification, interpolation).
        iterations: RRT* iterations run (0 for the straight-line shortcut).
        status: OMPL's planner status (e.g. ``"Exact solution"``), or ``"straight line"``.
    """

    waypoints_w: FloatArray
    length: float
    solved: bool
    exact: bool
    plan_time: float
    iterations: int = 0
    status: str = ""

    def __post_init__(self) -> None:
        wp = np.array(self.waypoints_w, dtype=np.float64)
        if wp.ndim != 2 or wp.shape[1] != 2 or wp.shape[0] < 1:
            raise ValueError(f"waypoints_w must have shape (K >= 1, 2), got {wp.shape}")
        wp.setflags(write=False)
        object.__setattr__(self, "waypoints_w", wp)


def _import_ompl() -> tuple[ModuleType, ModuleType, ModuleType]:
    return tuple(
        require_extra(f"ompl.{sub}", extra="planning", user="GlobalPlanner")
        for sub in ("base", "geometric", "util")
    )


def _as_xy(value: Any, name: str) -> tuple[float, float]:
    try:
        arr = np.asarray(value, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError) as err:
        raise ValueError(f"{name} must be (x, y) in m, got {value!r}") from err
    if arr.shape not in ((2,), (3,)):
        raise ValueError(f"{name} must be (x, y) (or (x, y, yaw)) in m, got {value!r}")
    if not np.all(np.isfinite(arr[:2])):
        raise ValueError(f"{name} must be finite, got {value!r}")
    return float(arr[0]), float(arr[1])


def _dilate(occupied: NDArray[np.bool_]) -> NDArray[np.bool_]:
    """3 x 3 binary dilation (cells outside the grid count as free)."""
    h, w = occupied.shape
    padded = np.zeros((h + 2, w + 2), dtype=bool)
    padded[1:-1, 1:-1] = occupied
    out = np.zeros_like(occupied)
    for dr in range(3):
        for dc in range(3):
            out |= padded[dr : dr + h, dc : dc + w]
    return out


def _densify(points: FloatArray, spacing: float) -> FloatArray:
    """Split each segment evenly into pieces of length <= ``spacing`` (vertices kept)."""
    if len(points) < 2:
        return points.copy()
    out = [points[:1]]
    for a, b in itertools.pairwise(points):
        n = max(1, math.ceil(float(np.linalg.norm(b - a)) / spacing - 1e-9))
        t = (np.arange(1, n + 1, dtype=np.float64) / n)[:, None]
        out.append(a + t * (b - a))
    return np.concatenate(out, axis=0)


def _drop_duplicates(points: FloatArray, tol: float = 1e-9) -> FloatArray:
    if len(points) < 2:
        return points
    keep = np.ones(len(points), dtype=bool)
    keep[1:] = np.linalg.norm(np.diff(points, axis=0), axis=1) > tol
    keep[-1] = True
    out = points[keep]
    if len(out) >= 2 and np.linalg.norm(out[-1] - out[-2]) <= tol:
        out = np.delete(out, -2, axis=0)
    return out


def path_is_free(grid: OccupancyGrid, waypoints: Any, step: float | None = None) -> bool:
    """Whether a polyline lies in free cells of ``grid``, sampled densely.

    Every segment is sampled at its endpoints and at even spacing of at most ``step``.

    Args:
        grid: The occupancy grid (e.g. ``world.occupancy_grid(res, exclude, inflate)``).
        waypoints: (K, 2) float (x, y) polyline vertices, m, frame W, K >= 1.
        step: Maximum sample spacing along each segment, m, > 0; default a quarter cell.

    Returns:
        True when every sample is inside the grid in an unoccupied cell.

    Raises:
        ValueError: If ``waypoints`` is not (K >= 1, 2) and finite, or ``step <= 0``.
    """
    pts = np.asarray(waypoints, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 2 or pts.shape[0] < 1:
        raise ValueError(f"waypoints must have shape (K >= 1, 2), got {pts.shape}")
    if not np.all(np.isfinite(pts)):
        raise ValueError("waypoints must be finite (no NaN/inf)")
    step = 0.25 * grid.resolution if step is None else checks.positive("step", step)
    samples = _densify(pts, step)
    return bool(np.all(grid.is_free(samples)))


class GlobalPlanner:
    """RRT* (OMPL) on a 2D occupancy map of a world (see the module docstring).

    Args:
        config: Planner parameters; ``GlobalPlannerConfig()`` if None.

    Raises:
        ValueError: If ``config`` is not a ``GlobalPlannerConfig``.
    """

    def __init__(self, config: GlobalPlannerConfig | None = None) -> None:
        cfg = GlobalPlannerConfig() if config is None else config
        if not isinstance(cfg, GlobalPlannerConfig):
            raise ValueError(f"config must be a GlobalPlannerConfig, got {type(cfg).__name__}")
        self.config = cfg

    def occupancy_grid(self, world: World, exclude: Iterable[int] = ()) -> OccupancyGrid:
        """The inflated map the planner's paths are free on.

        Args:
            world: The world.
            exclude: Obstacle indices left out of the map.

        Returns:
            ``world.occupancy_grid(config.resolution, exclude, config.inflate)``.
        """
        cfg = self.config
        return world.occupancy_grid(cfg.resolution, exclude=exclude, inflate=cfg.inflate)

    def plan(
        self,
        world: World,
        start_xy: Any = None,
        goal_xy: Any = None,
        exclude: Iterable[int] = (),
    ) -> GlobalPath:
        """Plan a collision-free path on the world's inflated occupancy map.

        Args:
            world: The world (its ``bounds`` bound the map).
            start_xy: (2,) start (x, y), m, frame W (a (3,) pose's yaw is ignored);
                default ``world.start``.
            goal_xy: (2,) goal (x, y), m, frame W; default ``world.goal``.
            exclude: Obstacle indices left out of the map (e.g. obstacles "added after
                mapping", which only the point-cloud filter sees).

        Returns:
            The ``GlobalPath``; ``solved=False`` (no exception) when RRT* finds no usable
            path within its limits.

        Raises:
            ValueError: On a bad point or index, or when the start or goal is outside
                the map or not free on the planning map (within ``inflate`` plus one
                cell of an obstacle).
            ImportError: If OMPL's Python bindings are not installed.
        """
        t0 = time.perf_counter()
        if not isinstance(world, World):
            raise ValueError(f"world must be a World, got {type(world).__name__}")
        start = _as_xy(world.start if start_xy is None else start_xy, "start_xy")
        goal = _as_xy(world.goal if goal_xy is None else goal_xy, "goal_xy")
        grid = self.occupancy_grid(world, exclude)
        return self.plan_on_grid(grid, start, goal, _t0=t0)

    def plan_on_grid(
        self,
        grid: OccupancyGrid,
        start_xy: Any,
        goal_xy: Any,
        *,
        _t0: float | None = None,
    ) -> GlobalPath:
        """Plan on a given (already inflated) occupancy grid.

        The grid's cell size is used as is (``config.resolution`` and ``config.inflate``
        only matter for ``plan``). The returned path is free on ``grid``.

        Args:
            grid: Occupancy map, with obstacles already grown by the robot's size.
            start_xy: (2,) start (x, y), m, frame W.
            goal_xy: (2,) goal (x, y), m, frame W.

        Returns:
            The ``GlobalPath`` (see ``plan``).

        Raises:
            ValueError: On a bad point, or a start/goal outside the grid or not free on
                the planning grid (``grid`` dilated by one cell).
            ImportError: If OMPL's Python bindings are not installed.
        """
        t0 = time.perf_counter() if _t0 is None else _t0
        if not isinstance(grid, OccupancyGrid):
            raise ValueError(f"grid must be an OccupancyGrid, got {type(grid).__name__}")
        start = _as_xy(start_xy, "start_xy")
        goal = _as_xy(goal_xy, "goal_xy")
        ob, og, ou = _import_ompl()
        cfg = self.config

        res = grid.resolution
        ox, oy = grid.origin
        h, w = grid.shape
        planning_occ = _dilate(grid.occupied)
        occ_bytes = planning_occ.tobytes()  # row-major, 1 byte per cell
        inv_res = 1.0 / res

        def is_valid_xy(x: float, y: float) -> bool:
            col = math.floor((x - ox) * inv_res)
            row = math.floor((y - oy) * inv_res)
            return 0 <= row < h and 0 <= col < w and not occ_bytes[row * w + col]

        for name, (x, y) in (("start", start), ("goal", goal)):
            if not is_valid_xy(x, y):
                xmin, xmax, ymin, ymax = grid.bounds
                if not (xmin <= x < xmax and ymin <= y < ymax):
                    raise ValueError(
                        f"{name} ({x:.3f}, {y:.3f}) is outside the map "
                        f"[{xmin}, {xmax}) x [{ymin}, {ymax}) m"
                    )
                raise ValueError(
                    f"{name} ({x:.3f}, {y:.3f}) is in collision on the inflated map (within "
                    f"the inflation radius plus one {res} m cell of an obstacle)"
                )

        prev_level = ou.getLogLevel()
        ou.setLogLevel(ou.LOG_WARN)
        try:
            if cfg.seed is not None:
                # OMPL logs an error when reseeding after its first seed; reseeding still
                # makes every RNG created afterwards (samplers, planner) deterministic.
                ou.setLogLevel(ou.LOG_NONE)
                ou.RNG.setSeed(cfg.seed + 1)
                ou.setLogLevel(ou.LOG_WARN)
            path, exact, approx, iterations, status = self._solve(
                ob, og, grid, start, goal, is_valid_xy
            )
        finally:
            ou.setLogLevel(prev_level)

        if path is None:
            waypoints = np.array([start], dtype=np.float64)
        else:
            waypoints = path
            waypoints[0] = start
            if exact:
                waypoints[-1] = goal
            waypoints = _drop_duplicates(waypoints)
            if cfg.waypoint_spacing is not None:
                waypoints = _densify(waypoints, cfg.waypoint_spacing)
        solved = exact or (approx and cfg.allow_approximate)
        return GlobalPath(
            waypoints_w=waypoints,
            length=path_length(waypoints),
            solved=bool(solved),
            exact=bool(exact),
            plan_time=time.perf_counter() - t0,
            iterations=iterations,
            status=status,
        )

    def _solve(
        self,
        ob: ModuleType,
        og: ModuleType,
        grid: OccupancyGrid,
        start: tuple[float, float],
        goal: tuple[float, float],
        is_valid_xy: Any,
    ) -> tuple[FloatArray | None, bool, bool, int, str]:
        """Run OMPL; returns (vertices or None, exact, approximate, iterations, status)."""
        cfg = self.config
        xmin, xmax, ymin, ymax = grid.bounds
        space = ob.RealVectorStateSpace(2)
        bounds = ob.RealVectorBounds(2)
        bounds.setLow(0, xmin)
        bounds.setHigh(0, xmax)
        bounds.setLow(1, ymin)
        bounds.setHigh(1, ymax)
        space.setBounds(bounds)

        si = ob.SpaceInformation(space)
        si.setStateValidityChecker(lambda s: is_valid_xy(s[0], s[1]))
        # Longest segment checked without intermediate states = one cell.
        si.setStateValidityCheckingResolution(grid.resolution / space.getMaximumExtent())
        si.setup()

        s_state = si.allocState()
        s_state[0], s_state[1] = start
        g_state = si.allocState()
        g_state[0], g_state[1] = goal

        if cfg.shortcut_straight_line and si.checkMotion(s_state, g_state):
            return np.array([start, goal], dtype=np.float64), True, False, 0, "straight line"

        ss = og.SimpleSetup(si)
        ss.setStartAndGoalStates(s_state, g_state)
        ss.setOptimizationObjective(ob.PathLengthOptimizationObjective(si))
        planner = og.RRTstar(si)
        planner.setGoalBias(cfg.goal_bias)
        if cfg.range is not None:
            planner.setRange(cfg.range)
        ss.setPlanner(planner)

        deadline = (
            math.inf if cfg.planning_time is None else time.perf_counter() + (cfg.planning_time)
        )
        max_it = cfg.max_iterations

        def should_stop() -> bool:
            if max_it is not None and planner.numIterations() >= max_it:
                return True
            return time.perf_counter() >= deadline

        result = ss.solve(ob.PlannerTerminationCondition(should_stop))
        status_type = result.getStatus()
        exact = status_type == ob.PlannerStatus.EXACT_SOLUTION
        approx = status_type == ob.PlannerStatus.APPROXIMATE_SOLUTION
        iterations = int(planner.numIterations())
        if not (exact or approx) or not ss.haveSolutionPath():
            return None, False, False, iterations, result.asString()
        if cfg.simplify:
            ss.simplifySolution()  # duration 0: OMPL's deterministic simplifyMax
        states = ss.getSolutionPath().getStates()
        path = np.array([(s[0], s[1]) for s in states], dtype=np.float64)
        return path, bool(exact), bool(approx), iterations, result.asString()
