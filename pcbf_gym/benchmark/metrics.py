"""Metrics of one driven trajectory: path length, smoothness, clearance, timings.

The metrics follow the paper's simulated comparison: per episode, the path
length, the smoothness (mean curvature along the path), the minimal distance of the
robot to the obstacles along the path, the mean CBF time and the mean local-planner
time. Among moving obstacles (:func:`min_distance` with ``obstacle_xy``) the distance is
to the obstacles where they were at each pose, a collision is split into the robot
moving into an obstacle and the robot, stopped (speed below
``MetricsConfig.stopped_speed``), being hit, and the safety layer's per-step record
(:class:`SafetyTrace`: ``h`` at and between samples, infeasible steps, intervention
size) is summarised into shares and means. Their per-method aggregates relative to the
reference method are :mod:`pcbf_gym.benchmark.aggregate`; the paper's table is
:mod:`pcbf_gym.benchmark.table`.

All positions are in the world frame W, in metres; angles in radians; times in seconds
unless a name ends in ``_ms``.

Curvature estimator (``smoothness``):
    1. Take the base positions (x, y) of the trajectory and drop every point closer
       than ``min_step`` (default 1e-9 m) to the last kept point, so standing still
       (or turning on the spot) adds neither length nor curvature.
    2. Resample the remaining polyline at ``n + 1`` points equally spaced in arc
       length, ``n = max(2, round(L / ds))`` with ``L`` its length and ``ds`` the
       nominal spacing (default 0.05 m); the actual spacing is ``ds' = L / n``. Points
       between two original samples are interpolated linearly (the path between
       samples is taken as a straight chord).
    3. At each of the ``n - 1`` interior resampled points, the turning angle is
       ``|wrap(theta_{j+1} - theta_j)|`` with ``theta_j`` the heading of resampled
       segment ``j`` and ``wrap`` mapping to (-pi, pi]; the discrete curvature there is
       that angle divided by the spacing ``ds'``.
    4. Smoothness is the arc-length-weighted mean of these curvatures: the total
       absolute turning divided by the arc length between the midpoints of the first
       and the last segment, ``L - (l_first + l_last) / 2``. For a path sampled at least
       as densely as ``ds``, ``l_first = l_last = ds'`` and this is the plain mean over
       the interior points (equal spacing); for coarser sampling the end segments are
       the original chords (``l = max(ds', chord)``), which keeps the estimate
       independent of the sampling density. For a circular arc of radius R the result
       is 1/R up to O((max(chord, ds) / R)^2).
    A path with fewer than three distinct points has smoothness 0.0 (1/m). Resampling
    makes the value independent of the time sampling (speed changes, pauses) and
    averages out wiggles shorter than ``ds``.

Example:
    >>> import numpy as np
    >>> s = np.linspace(0.0, np.pi / 2, 200)
    >>> arc = 2.0 * np.stack([np.cos(s), np.sin(s)], axis=1)  # radius 2 m
    >>> round(smoothness(arc), 3)
    0.5
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import MISSING, asdict, dataclass, field, fields
from typing import Any

import numpy as np
from numpy.typing import NDArray

from pcbf_gym.config import Config
from pcbf_gym.robots.go2_model import FOOTPRINT_HALF_EXTENTS, FOOTPRINT_OFFSET_B
from pcbf_gym.utils import frames
from pcbf_gym.utils.checks import (
    boolean,
    finite_vector,
    integer,
    is_real,
    nonnegative,
    positive,
    require,
)
from pcbf_gym.worlds.world import World

__all__ = [
    "EpisodeMetrics",
    "MetricsConfig",
    "SafetyTrace",
    "episode_metrics",
    "min_distance",
    "path_length",
    "smoothness",
]

FloatArray = NDArray[np.float64]

_MAX_RESAMPLED = 10_000_000
"""Upper bound on resampled points in ``smoothness`` (guards against a tiny ``ds``)."""


# --------------------------------------------------------------------------- validation


def _as_rows(value: Any, name: str, columns: str) -> FloatArray:
    """Validate a finite ``(T, len(columns))`` array with T >= 1 (e.g. ``"x, y"``)."""
    n = len(columns.split(", "))
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise ValueError(f"{name} must be a (T, {n}) array of numbers") from err
    shape_ok = arr.ndim == 2 and arr.shape[1] == n
    require(shape_ok, name, arr.shape, f"of shape (T, {n}) = ({columns})")
    require(arr.shape[0] >= 1, name, arr.shape, "non-empty (T >= 1)")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} contains NaN or inf")
    return arr


def _mean_time(times: Any, name: str) -> float | None:
    """Mean of a list of non-negative finite durations (s); None for an empty list."""
    try:
        arr = np.asarray(times, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise ValueError(f"{name} must be a list of durations in seconds") from err
    require(arr.ndim == 1, name, arr.shape, "a flat list of durations")
    if not np.all(np.isfinite(arr)) or np.any(arr < 0.0):
        raise ValueError(f"{name} must hold finite durations >= 0 s")
    return float(arr.mean()) if arr.size else None


# --------------------------------------------------------------------------- config


@dataclass(frozen=True)
class MetricsConfig(Config):
    """Parameters of the trajectory metrics.

    Attributes:
        curvature_ds: Nominal arc-length spacing of the resampled path for the
            curvature estimate (see the module docstring), m, > 0.
        min_step: Points closer than this to the previous kept point are dropped
            before resampling (standing still), m, > 0.
        half_extents: (hx, hy) robot footprint half extents along body x and y, m, > 0;
            defaults to the Go2's collision box.
        offset: (ox, oy) footprint centre in the body frame B, m.
        stopped_speed: A collision with the robot's planar speed below this is "stopped
            and hit" (an obstacle ran into it), m/s, > 0.
    """

    curvature_ds: float = 0.05
    min_step: float = 1e-9
    half_extents: tuple[float, float] = FOOTPRINT_HALF_EXTENTS
    offset: tuple[float, float] = FOOTPRINT_OFFSET_B
    stopped_speed: float = 0.05

    def __post_init__(self) -> None:
        super().__post_init__()
        set_ = object.__setattr__
        set_(self, "curvature_ds", positive("MetricsConfig.curvature_ds", self.curvature_ds))
        set_(self, "min_step", positive("MetricsConfig.min_step", self.min_step))
        half = finite_vector("MetricsConfig.half_extents", self.half_extents, 2, "m")
        require(min(half) > 0.0, "MetricsConfig.half_extents", half, "> 0")
        set_(self, "half_extents", half)
        set_(self, "offset", finite_vector("MetricsConfig.offset", self.offset, 2, "m"))
        set_(self, "stopped_speed", positive("MetricsConfig.stopped_speed", self.stopped_speed))


# --------------------------------------------------------------------------- path metrics


def path_length(xy: Any) -> float:
    """Length of the polyline through the positions.

    Args:
        xy: (T, 2) float (x, y) positions along the path, m, frame W; T >= 1.

    Returns:
        Sum of the segment lengths, m (0.0 for T = 1).

    Raises:
        ValueError: If ``xy`` is not (T, 2) with T >= 1 or holds NaN/inf.
    """
    return frames.path_length(_as_rows(xy, "xy", "x, y"), "xy")


def smoothness(xy: Any, ds: float = 0.05, min_step: float = 1e-9) -> float:
    """Mean curvature along the path, by arc-length resampling (module docstring).

    Args:
        xy: (T, 2) float (x, y) positions along the path, m, frame W; T >= 1.
        ds: Nominal resampling spacing, m, > 0 (actual spacing ``L / round(L / ds)``).
        min_step: Points closer than this to the previous kept point are dropped, m, > 0.

    Returns:
        Arc-length-weighted mean of ``|delta heading| / spacing`` over the interior
        resampled points, 1/m; 0.0 when the path has fewer than three distinct points.

    Raises:
        ValueError: On a bad ``xy`` (shape, T < 1, NaN/inf), ``ds`` or ``min_step``,
            or when ``ds`` is so small that the path would need more than 1e7 points.
    """
    path = _as_rows(xy, "xy", "x, y")
    ds = positive("ds", ds)
    min_step = positive("min_step", min_step)
    kept = [path[0]]
    for p in path[1:]:
        if math.hypot(p[0] - kept[-1][0], p[1] - kept[-1][1]) >= min_step:
            kept.append(p)
    if len(kept) < 3:
        return 0.0
    pts = np.asarray(kept)  # (K, 2), consecutive points distinct
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])
    total = float(s[-1])
    n = max(2, round(total / ds))
    if n + 1 > _MAX_RESAMPLED:
        raise ValueError(
            f"ds = {ds} m is too small for a path of {total:.3f} m "
            f"({n + 1} resampled points > {_MAX_RESAMPLED})"
        )
    spacing = total / n
    targets = np.linspace(0.0, total, n + 1)
    res = np.stack([np.interp(targets, s, pts[:, 0]), np.interp(targets, s, pts[:, 1])], axis=1)
    seg = np.diff(res, axis=0)  # (n, 2)
    # A resampled segment can only vanish where the path doubles back on itself exactly;
    # its heading is undefined, so the turning is measured across it.
    seg = seg[np.linalg.norm(seg, axis=1) > 1e-12 * max(spacing, 1.0)]
    if len(seg) < 2:
        return 0.0
    heading = np.arctan2(seg[:, 1], seg[:, 0])
    turn = np.abs(np.angle(np.exp(1j * np.diff(heading))))  # wrapped to [0, pi]
    # Arc between the midpoints of the first and the last segment: for a path sampled
    # more coarsely than ``ds`` the end segments are the original (straight) chords.
    first, last = max(spacing, s[1] - s[0]), max(spacing, s[-1] - s[-2])
    return float(turn.sum() / max(total - 0.5 * (first + last), spacing))


def min_distance(
    world: World,
    poses: Any,
    half_extents: Any = FOOTPRINT_HALF_EXTENTS,
    offset: Any = FOOTPRINT_OFFSET_B,
    obstacle_xy: Any = None,
) -> float:
    """Minimum over the trajectory of the exact footprint-to-obstacle distance.

    Args:
        world: The world whose obstacles are measured against.
        poses: (T, 3) float (x, y, yaw) base poses, m and rad, frame W; T >= 1.
        half_extents: (hx, hy) footprint half extents along body x and y, m, > 0.
        offset: (ox, oy) footprint centre in the body frame B, m.
        obstacle_xy: (T, K) x 2 float centre of each of the world's K obstacles at each
            pose, m, frame W (moving obstacles keep their yaw); None: the obstacles
            stand where ``world`` has them.

    Returns:
        ``min_t World.footprint_distances(poses)``, m: negative when the footprint
        penetrated an obstacle, +inf for a world without obstacles.

    Raises:
        ValueError: On a bad ``poses`` (shape, T < 1, NaN/inf), footprint or
            ``obstacle_xy``.
    """
    require(isinstance(world, World), "world", type(world).__name__, "a World")
    arr = _as_rows(poses, "poses", "x, y, yaw")
    if obstacle_xy is None:
        return float(world.footprint_distances(arr, half_extents, offset).min())
    xy = np.asarray(obstacle_xy, dtype=np.float64)
    k = len(world.obstacles)
    require(xy.shape == (len(arr), k, 2), "obstacle_xy", xy.shape, f"of shape ({len(arr)}, {k}, 2)")
    require(bool(np.isfinite(xy).all()), "obstacle_xy", "NaN/inf", "finite")
    best = math.inf
    for j, o in enumerate(world.obstacles):
        # translating obstacle j by d is translating the footprint by -d
        shifted = arr.copy()
        shifted[:, :2] -= xy[:, j] - np.asarray(o.center, dtype=np.float64)
        one = World(obstacles=(o,), bounds=world.bounds)
        best = min(best, float(one.footprint_distances(shifted, half_extents, offset).min()))
    return best


@dataclass
class SafetyTrace:
    """A safety layer's per-step record (``NaN`` where a step reported nothing).

    Attributes:
        h: The filter's barrier at each sample, m.
        h_hold: Its minimum over each hold (the inter-sample check), m.
        infeasible: Whether the safety condition could not be met at each step.
        intervention: ``|u - u_ref|`` at each step.
    """

    h: list[float] = field(default_factory=list)
    h_hold: list[float] = field(default_factory=list)
    infeasible: list[float] = field(default_factory=list)
    intervention: list[float] = field(default_factory=list)

    def add(self, report: Mapping[str, Any] | None) -> None:
        """Record one step: ``info["safety"]`` or an agent's ``safety()`` (None: nothing)."""
        r = {} if report is None else report

        def num(key: str) -> float:
            v = r.get(key)
            return math.nan if v is None else float(v)

        self.h.append(num("h"))
        self.h_hold.append(num("h_hold_min"))
        if "infeasible" in r:
            bad = r["infeasible"]
        elif "status" in r:
            bad = r["status"] == "infeasible" or bool(r.get("escape", False))
        else:
            bad = None
        self.infeasible.append(math.nan if bad is None else float(bool(bad)))
        self.intervention.append(num("intervention"))

    def summary(self) -> dict[str, float | None]:
        """The shares and mean of :class:`EpisodeMetrics`' safety fields.

        Shares of the steps with ``h < 0`` at and between samples, infeasible share and
        mean intervention, each over the steps that reported it (None when none did).
        """

        def mean(values: list[float], neg: bool = False) -> float | None:
            a = np.asarray(values, dtype=np.float64)
            a = a[np.isfinite(a)] if not neg else a[~np.isnan(a)]
            if a.size == 0:
                return None
            return float((a < 0.0).mean()) if neg else float(a.mean())

        return {
            "h_negative_share": mean(self.h, neg=True),
            "h_hold_negative_share": mean(self.h_hold, neg=True),
            "infeasible_share": mean(self.infeasible),
            "mean_intervention": mean(self.intervention),
        }


# --------------------------------------------------------------------------- episodes


@dataclass(frozen=True)
class EpisodeMetrics(Config):
    """Metrics of one episode (one method on one world).

    Attributes:
        success: The robot reached the goal (the harness's success rule).
        collision: The episode ended in contact with an obstacle.
        timeout: The episode ran out of time. At most one of the three flags is True.
        path_length: Length of the base's (x, y) path, m.
        smoothness: Mean curvature of that path, 1/m (see the module docstring).
        min_distance: Minimum exact footprint-to-obstacle distance along the path, m
            (negative on penetration, +inf without obstacles).
        mean_t_cbf: Mean wall time of one CBF (safety filter) evaluation, s; None when
            no call was timed.
        mean_t_lp: Mean wall time of one local-planner call, s; None when the method
            has no local planner (or no call was timed).
        steps: Control steps taken (poses recorded minus one).
        sim_time: Simulated time, ``steps * dt``, s.
        collision_moving: The collision came with the robot moving (speed at least
            ``MetricsConfig.stopped_speed``): it drove into the obstacle.
        collision_stopped: The collision came with the robot stopped: it was hit. Both
            False without a collision; exactly one True with one (a collision given
            with neither counts as moving).
        h_negative_share: Share of the steps with the safety layer's ``h < 0`` at the
            sample (None: no layer reported ``h``).
        h_hold_negative_share: Share with ``h < 0`` somewhere in the hold (the
            inter-sample check's minimum; None: not reported).
        infeasible_share: Share of the steps whose safety condition could not be met
            (None: not reported).
        mean_intervention: Mean ``|u - u_ref|`` (None: not reported).
        moving: The obstacles moved (``min_distance`` then follows them).
    """

    success: bool
    collision: bool
    timeout: bool
    path_length: float
    smoothness: float
    min_distance: float
    mean_t_cbf: float | None
    mean_t_lp: float | None
    steps: int
    sim_time: float
    collision_moving: bool = False
    collision_stopped: bool = False
    h_negative_share: float | None = None
    h_hold_negative_share: float | None = None
    infeasible_share: float | None = None
    mean_intervention: float | None = None
    moving: bool = False

    def __post_init__(self) -> None:
        super().__post_init__()
        flags = [boolean(k, getattr(self, k)) for k in ("success", "collision", "timeout")]
        if sum(flags) > 1:
            raise ValueError(
                "at most one of success, collision and timeout may be True, got "
                f"success={flags[0]}, collision={flags[1]}, timeout={flags[2]}"
            )
        for k, v in zip(("success", "collision", "timeout"), flags, strict=True):
            object.__setattr__(self, k, v)
        for k in ("path_length", "smoothness", "sim_time"):
            object.__setattr__(self, k, nonnegative(k, getattr(self, k)))
        d = self.min_distance
        ok = is_real(d) and not math.isnan(d) and d != -math.inf
        require(ok, "min_distance", d, "a number, not NaN or -inf")
        object.__setattr__(self, "min_distance", float(d))
        for k in ("mean_t_cbf", "mean_t_lp"):
            v = getattr(self, k)
            if v is not None:
                object.__setattr__(self, k, nonnegative(k, v))
        object.__setattr__(self, "steps", integer("steps", self.steps, minimum=0))
        moving, stopped = (boolean(k, getattr(self, k)) for k in ("collision_moving",
                                                                  "collision_stopped"))  # fmt: skip
        if self.collision and not stopped:
            moving = True  # a collision of unknown speed counts as driving in
        require(moving + stopped == int(self.collision), "collision_moving/collision_stopped",
                (moving, stopped), f"at most one True, and only with a collision (collision "
                f"= {self.collision})")  # fmt: skip
        object.__setattr__(self, "collision_moving", moving)
        object.__setattr__(self, "collision_stopped", stopped)
        for k in ("h_negative_share", "h_hold_negative_share", "infeasible_share"):
            v = getattr(self, k)
            if v is not None:
                v = nonnegative(k, v)
                require(v <= 1.0, k, v, "a share in [0, 1]")
                object.__setattr__(self, k, v)
        if self.mean_intervention is not None:
            mean_u = nonnegative("mean_intervention", self.mean_intervention)
            object.__setattr__(self, "mean_intervention", mean_u)
        object.__setattr__(self, "moving", boolean("moving", self.moving))

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly mapping (``min_distance`` +inf becomes None); see ``from_dict``."""
        out = asdict(self)
        if math.isinf(out["min_distance"]):
            out["min_distance"] = None
        return out

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> EpisodeMetrics:
        """Rebuild from ``to_dict``'s mapping (``min_distance`` None means +inf).

        Raises:
            ValueError: On missing or unknown keys, or invalid values.
        """
        if not isinstance(data, Mapping):
            raise ValueError(f"EpisodeMetrics data must be a mapping, got {data!r}")
        names = {f.name for f in fields(cls)}
        required = {f.name for f in fields(cls) if f.default is MISSING}
        missing, unknown = required - set(data), set(data) - names
        if missing or unknown:
            raise ValueError(
                f"EpisodeMetrics keys: missing {sorted(missing)}, unknown {sorted(unknown)}"
            )
        values = dict(data)
        if values["min_distance"] is None:
            values["min_distance"] = math.inf
        return cls(**values)


def episode_metrics(
    world: World,
    poses: Any,
    success: bool,
    collision: bool,
    timeout: bool,
    t_cbf: Sequence[float],
    t_lp: Sequence[float] | None,
    dt: float,
    config: MetricsConfig | None = None,
    end_speed: float | None = None,
    obstacle_xy: Any = None,
    safety: SafetyTrace | None = None,
) -> EpisodeMetrics:
    """Compute the metrics of one driven episode.

    Args:
        world: The world the episode ran in.
        poses: (T, 3) float (x, y, yaw) base poses, m and rad, frame W: the start pose
            followed by the pose after each control step (T >= 1, ``steps = T - 1``).
        success: The robot reached the goal.
        collision: The episode ended in contact.
        timeout: The episode ran out of time (at most one of the three flags is True).
        t_cbf: Wall time of each CBF evaluation, s (may be empty).
        t_lp: Wall time of each local-planner call, s; None for a method without a
            local planner.
        dt: Control period, s, > 0.
        config: Curvature spacing and robot footprint; defaults to ``MetricsConfig()``.
        end_speed: The robot's planar speed at the last step, m/s (splits a collision;
            None: a collision counts as moving).
        obstacle_xy: (T, K) x 2 obstacle centres at each pose, m, frame W (moving
            obstacles; see :func:`min_distance`); None: static.
        safety: The safety layer's per-step record; None: none reported.

    Returns:
        The episode's ``EpisodeMetrics``.

    Raises:
        ValueError: On a bad trajectory, flags, timings, ``dt`` or ``end_speed``.
    """
    cfg = MetricsConfig() if config is None else config
    if not isinstance(cfg, MetricsConfig):
        raise ValueError(f"config must be a MetricsConfig, got {type(cfg).__name__}")
    arr = _as_rows(poses, "poses", "x, y, yaw")
    dt = positive("dt", dt)
    steps = len(arr) - 1
    collision = boolean("collision", collision)
    stopped = False
    if end_speed is not None:
        stopped = collision and nonnegative("end_speed", end_speed) < cfg.stopped_speed
    shares = (safety if safety is not None else SafetyTrace()).summary()
    return EpisodeMetrics(
        success=boolean("success", success),
        collision=collision,
        timeout=boolean("timeout", timeout),
        path_length=path_length(arr[:, :2]),
        smoothness=smoothness(arr[:, :2], ds=cfg.curvature_ds, min_step=cfg.min_step),
        min_distance=min_distance(world, arr, cfg.half_extents, cfg.offset, obstacle_xy),
        mean_t_cbf=_mean_time(t_cbf, "t_cbf"),
        mean_t_lp=None if t_lp is None else _mean_time(t_lp, "t_lp"),
        steps=steps,
        sim_time=steps * dt,
        collision_moving=collision and not stopped,
        collision_stopped=stopped,
        moving=obstacle_xy is not None,
        **shares,
    )
