"""Metrics of driven trajectories and the paper's comparison table (Table I).

The metrics follow ``METHOD.md`` ("The simulated comparison"): per episode, the path
length, the smoothness (mean curvature along the path), the minimal distance of the
robot to the obstacles along the path, the mean CBF time and the mean local-planner
time; per method, the success rate and, relative to the reference method ("ours"), the
path length, smoothness and minimal distance as ``metric_method / metric_ours`` per
world, averaged over worlds.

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

Failure rule (``relative_metrics``):
    A world enters the relative metrics of a method only when both that method and the
    reference succeeded there; and, per metric, only when the reference's value is
    finite and > 0 and the method's is finite (a ratio is undefined otherwise, e.g.
    the reference drove a perfectly straight path, smoothness 0, or a world without
    obstacles, min distance inf). The counts used are reported (``n_compared`` and
    ``n_rel_<metric>``); a relative metric with no usable world is None.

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
from dataclasses import asdict, dataclass, fields
from typing import Any

import numpy as np
from numpy.typing import NDArray

from pcbf_gym.robots.go2_model import FOOTPRINT_HALF_EXTENTS, FOOTPRINT_OFFSET_B
from pcbf_gym.worlds.world import World

__all__ = [
    "CSV_FIELDS",
    "PAPER_TABLE",
    "EpisodeMetrics",
    "MetricsConfig",
    "PaperRow",
    "episode_metrics",
    "episode_rows",
    "format_table",
    "min_distance",
    "path_length",
    "relative_metrics",
    "smoothness",
    "to_csv_rows",
]

FloatArray = NDArray[np.float64]

_MAX_RESAMPLED = 10_000_000
"""Upper bound on resampled points in ``smoothness`` (guards against a tiny ``ds``)."""

_RELATIVE = ("path_length", "smoothness", "min_distance")
"""EpisodeMetrics fields that are reported relative to the reference method."""


# --------------------------------------------------------------------------- validation


def _as_path(xy: Any, name: str = "xy") -> FloatArray:
    """Validate a (T, 2) finite path with T >= 1."""
    try:
        arr = np.asarray(xy, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise ValueError(f"{name} must be a (T, 2) array of numbers") from err
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise ValueError(f"{name} must have shape (T, 2) = (x, y), got {arr.shape}")
    if arr.shape[0] < 1:
        raise ValueError(f"{name} must hold at least one point (T >= 1), got T = 0")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} contains NaN or inf")
    return arr


def _as_poses(poses: Any) -> FloatArray:
    """Validate a (T, 3) finite pose trajectory with T >= 1."""
    try:
        arr = np.asarray(poses, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise ValueError("poses must be a (T, 3) array of numbers") from err
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise ValueError(f"poses must have shape (T, 3) = (x, y, yaw), got {arr.shape}")
    if arr.shape[0] < 1:
        raise ValueError("poses must hold at least one pose (T >= 1), got T = 0")
    if not np.all(np.isfinite(arr)):
        raise ValueError("poses contains NaN or inf")
    return arr


def _positive(value: Any, name: str) -> float:
    if isinstance(value, bool):
        raise ValueError(f"{name} must be a number, got {value!r}")
    try:
        out = float(value)
    except (TypeError, ValueError) as err:
        raise ValueError(f"{name} must be a number, got {value!r}") from err
    if not math.isfinite(out) or out <= 0.0:
        raise ValueError(f"{name} must be finite and > 0, got {value!r}")
    return out


def _pair(value: Any, name: str) -> tuple[float, float]:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise ValueError(f"{name} must be two numbers, got {value!r}") from err
    if arr.shape != (2,) or not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be two finite numbers, got {value!r}")
    return float(arr[0]), float(arr[1])


def _flag(value: Any, name: str) -> bool:
    if not isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{name} must be a bool, got {value!r}")
    return bool(value)


def _mean_time(times: Any, name: str) -> float | None:
    """Mean of a list of non-negative finite durations (s); None for an empty list."""
    try:
        arr = np.asarray(times, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise ValueError(f"{name} must be a list of durations in seconds") from err
    if arr.ndim != 1:
        raise ValueError(f"{name} must be a flat list of durations, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)) or np.any(arr < 0.0):
        raise ValueError(f"{name} must hold finite durations >= 0 s")
    return float(arr.mean()) if arr.size else None


# --------------------------------------------------------------------------- config


@dataclass(frozen=True)
class MetricsConfig:
    """Parameters of the trajectory metrics.

    Attributes:
        curvature_ds: Nominal arc-length spacing of the resampled path for the
            curvature estimate (see the module docstring), m, > 0.
        min_step: Points closer than this to the previous kept point are dropped
            before resampling (standing still), m, > 0.
        half_extents: (hx, hy) robot footprint half extents along body x and y, m, > 0;
            defaults to the Go2's collision box.
        offset: (ox, oy) footprint centre in the body frame B, m.
    """

    curvature_ds: float = 0.05
    min_step: float = 1e-9
    half_extents: tuple[float, float] = FOOTPRINT_HALF_EXTENTS
    offset: tuple[float, float] = FOOTPRINT_OFFSET_B

    def __post_init__(self) -> None:
        object.__setattr__(
            self, "curvature_ds", _positive(self.curvature_ds, "MetricsConfig.curvature_ds")
        )
        object.__setattr__(self, "min_step", _positive(self.min_step, "MetricsConfig.min_step"))
        half = _pair(self.half_extents, "MetricsConfig.half_extents")
        if min(half) <= 0.0:
            raise ValueError(f"MetricsConfig.half_extents must be > 0, got {half}")
        object.__setattr__(self, "half_extents", half)
        object.__setattr__(self, "offset", _pair(self.offset, "MetricsConfig.offset"))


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
    path = _as_path(xy)
    return float(np.linalg.norm(np.diff(path, axis=0), axis=1).sum())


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
    path = _as_path(xy)
    ds = _positive(ds, "ds")
    min_step = _positive(min_step, "min_step")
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
) -> float:
    """Minimum over the trajectory of the exact footprint-to-obstacle distance.

    Args:
        world: The world whose obstacles are measured against.
        poses: (T, 3) float (x, y, yaw) base poses, m and rad, frame W; T >= 1.
        half_extents: (hx, hy) footprint half extents along body x and y, m, > 0.
        offset: (ox, oy) footprint centre in the body frame B, m.

    Returns:
        ``min_t World.footprint_distances(poses)``, m: negative when the footprint
        penetrated an obstacle, +inf for a world without obstacles.

    Raises:
        ValueError: On a bad ``poses`` (shape, T < 1, NaN/inf) or footprint.
    """
    if not isinstance(world, World):
        raise ValueError(f"world must be a World, got {type(world).__name__}")
    arr = _as_poses(poses)
    return float(world.footprint_distances(arr, half_extents, offset).min())


# --------------------------------------------------------------------------- episodes


@dataclass(frozen=True)
class EpisodeMetrics:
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

    def __post_init__(self) -> None:
        flags = [_flag(getattr(self, k), k) for k in ("success", "collision", "timeout")]
        if sum(flags) > 1:
            raise ValueError(
                "at most one of success, collision and timeout may be True, got "
                f"success={flags[0]}, collision={flags[1]}, timeout={flags[2]}"
            )
        for k, v in zip(("success", "collision", "timeout"), flags, strict=True):
            object.__setattr__(self, k, v)
        for k in ("path_length", "smoothness", "sim_time"):
            v = getattr(self, k)
            if isinstance(v, bool) or not isinstance(v, (int, float, np.floating, np.integer)):
                raise ValueError(f"{k} must be a number, got {v!r}")
            if not math.isfinite(v) or v < 0.0:
                raise ValueError(f"{k} must be finite and >= 0, got {v!r}")
            object.__setattr__(self, k, float(v))
        d = self.min_distance
        if isinstance(d, bool) or not isinstance(d, (int, float, np.floating, np.integer)):
            raise ValueError(f"min_distance must be a number, got {d!r}")
        if math.isnan(d) or d == -math.inf:
            raise ValueError(f"min_distance must not be NaN or -inf, got {d!r}")
        object.__setattr__(self, "min_distance", float(d))
        for k in ("mean_t_cbf", "mean_t_lp"):
            v = getattr(self, k)
            if v is None:
                continue
            if isinstance(v, bool) or not isinstance(v, (int, float, np.floating, np.integer)):
                raise ValueError(f"{k} must be a number or None, got {v!r}")
            if not math.isfinite(v) or v < 0.0:
                raise ValueError(f"{k} must be finite and >= 0 s, got {v!r}")
            object.__setattr__(self, k, float(v))
        if isinstance(self.steps, bool) or not isinstance(self.steps, (int, np.integer)):
            raise ValueError(f"steps must be an integer, got {self.steps!r}")
        if self.steps < 0:
            raise ValueError(f"steps must be >= 0, got {self.steps}")
        object.__setattr__(self, "steps", int(self.steps))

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
        missing, unknown = names - set(data), set(data) - names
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

    Returns:
        The episode's ``EpisodeMetrics``.

    Raises:
        ValueError: On a bad trajectory, flags, timings or ``dt``.
    """
    cfg = MetricsConfig() if config is None else config
    if not isinstance(cfg, MetricsConfig):
        raise ValueError(f"config must be a MetricsConfig, got {type(cfg).__name__}")
    arr = _as_poses(poses)
    dt = _positive(dt, "dt")
    steps = len(arr) - 1
    return EpisodeMetrics(
        success=_flag(success, "success"),
        collision=_flag(collision, "collision"),
        timeout=_flag(timeout, "timeout"),
        path_length=path_length(arr[:, :2]),
        smoothness=smoothness(arr[:, :2], ds=cfg.curvature_ds, min_step=cfg.min_step),
        min_distance=min_distance(world, arr, cfg.half_extents, cfg.offset),
        mean_t_cbf=_mean_time(t_cbf, "t_cbf"),
        mean_t_lp=None if t_lp is None else _mean_time(t_lp, "t_lp"),
        steps=steps,
        sim_time=steps * dt,
    )


# --------------------------------------------------------------------------- aggregation


def _mean_or_none(values: Sequence[float]) -> float | None:
    return float(np.mean(values)) if len(values) else None


def relative_metrics(
    per_world_method: Mapping[str, Sequence[EpisodeMetrics]],
    reference: str = "ours",
) -> dict[str, dict[str, Any]]:
    """Aggregate per-world episodes into the comparison table's figures.

    Args:
        per_world_method: Method name -> its episodes, one per world, in the same world
            order for every method.
        reference: The method the relative metrics divide by.

    Returns:
        Method name -> JSON-friendly dict (insertion order of ``per_world_method``):

        - ``n_worlds``: episodes of the method; ``successes``, ``collisions``,
          ``timeouts``: counts; ``success_rate``: successes / n_worlds in [0, 1];
        - ``n_compared``: worlds where both this method and the reference succeeded;
        - ``rel_path_length``, ``rel_smoothness``, ``rel_min_distance``: mean over those
          worlds of ``metric_method / metric_reference`` (only worlds where the
          reference's value is finite and > 0 and the method's finite), None when no
          world qualifies; ``n_rel_path_length`` etc.: the number of worlds used;
        - ``mean_t_cbf_ms``, ``mean_t_lp_ms``: mean over all episodes (every world
          weighted equally, failures included) of the episode's mean time, ms; None
          when no episode has a value (``mean_t_lp_ms`` None: no local planner).

    Raises:
        ValueError: If the reference is missing, a method has no episodes, the lists
            differ in length, or an entry is not an ``EpisodeMetrics``.
    """
    if not isinstance(per_world_method, Mapping) or not per_world_method:
        raise ValueError("per_world_method must be a non-empty mapping of method -> episodes")
    if reference not in per_world_method:
        raise ValueError(
            f"reference method {reference!r} not in per_world_method "
            f"(methods: {sorted(per_world_method)})"
        )
    n_ref = len(per_world_method[reference])
    for name, eps in per_world_method.items():
        if not isinstance(name, str):
            raise ValueError(f"method names must be strings, got {name!r}")
        if len(eps) == 0:
            raise ValueError(f"method {name!r} has no episodes")
        if len(eps) != n_ref:
            raise ValueError(
                f"method {name!r} has {len(eps)} episodes but reference {reference!r} "
                f"has {n_ref}; every method needs one episode per world"
            )
        for i, ep in enumerate(eps):
            if not isinstance(ep, EpisodeMetrics):
                raise ValueError(f"{name}[{i}] must be an EpisodeMetrics, got {ep!r}")
    ref = per_world_method[reference]
    summary: dict[str, dict[str, Any]] = {}
    for name, eps in per_world_method.items():
        both = [(m, r) for m, r in zip(eps, ref, strict=True) if m.success and r.success]
        row: dict[str, Any] = {
            "n_worlds": len(eps),
            "successes": sum(e.success for e in eps),
            "success_rate": sum(e.success for e in eps) / len(eps),
            "collisions": sum(e.collision for e in eps),
            "timeouts": sum(e.timeout for e in eps),
            "n_compared": len(both),
        }
        for key in _RELATIVE:
            ratios = [
                getattr(m, key) / getattr(r, key)
                for m, r in both
                if math.isfinite(getattr(r, key))
                and getattr(r, key) > 0.0
                and math.isfinite(getattr(m, key))
            ]
            row[f"rel_{key}"] = _mean_or_none(ratios)
            row[f"n_rel_{key}"] = len(ratios)
        for key in ("t_cbf", "t_lp"):
            vals = [getattr(e, f"mean_{key}") for e in eps]
            mean = _mean_or_none([v for v in vals if v is not None])
            row[f"mean_{key}_ms"] = None if mean is None else 1e3 * mean
        summary[name] = row
    return summary


CSV_FIELDS: tuple[str, ...] = (
    "method",
    "n_worlds",
    "successes",
    "success_rate",
    "collisions",
    "timeouts",
    "n_compared",
    "rel_path_length",
    "n_rel_path_length",
    "rel_smoothness",
    "n_rel_smoothness",
    "rel_min_distance",
    "n_rel_min_distance",
    "mean_t_cbf_ms",
    "mean_t_lp_ms",
)
"""Column order of ``to_csv_rows`` (for ``csv.DictWriter(fieldnames=CSV_FIELDS)``)."""


def to_csv_rows(summary: Mapping[str, Mapping[str, Any]]) -> list[dict[str, Any]]:
    """Flatten a ``relative_metrics`` summary into one row per method.

    Args:
        summary: Method name -> its summary dict, as ``relative_metrics`` returns.

    Returns:
        Rows with exactly the keys of ``CSV_FIELDS`` (None where a value is undefined;
        ``csv.DictWriter`` writes it as an empty cell), in the summary's order.

    Raises:
        ValueError: If a summary entry lacks one of the fields.
    """
    rows = []
    for name, row in summary.items():
        missing = [k for k in CSV_FIELDS[1:] if k not in row]
        if missing:
            raise ValueError(f"summary[{name!r}] lacks {missing}")
        rows.append({"method": name, **{k: row[k] for k in CSV_FIELDS[1:]}})
    return rows


def episode_rows(
    per_world_method: Mapping[str, Sequence[EpisodeMetrics]],
    world_names: Sequence[str] | None = None,
) -> list[dict[str, Any]]:
    """Per-world rows (method, world, every ``EpisodeMetrics`` field) for CSV or JSON.

    Args:
        per_world_method: Method name -> episodes, one per world (as for
            ``relative_metrics``).
        world_names: Name of each world (e.g. ``World.name``); defaults to
            ``"world_000"``, ``"world_001"``, ...

    Returns:
        Rows ``{"method", "world", **EpisodeMetrics.to_dict()}``, method by method.

    Raises:
        ValueError: If ``world_names`` does not have one name per episode.
    """
    rows = []
    for name, eps in per_world_method.items():
        if world_names is None:
            names = [f"world_{i:03d}" for i in range(len(eps))]
        else:
            names = [str(w) for w in world_names]
            if len(names) != len(eps):
                raise ValueError(
                    f"world_names has {len(names)} names but method {name!r} has "
                    f"{len(eps)} episodes"
                )
        for world, ep in zip(names, eps, strict=True):
            if not isinstance(ep, EpisodeMetrics):
                raise ValueError(f"episodes of {name!r} must be EpisodeMetrics, got {ep!r}")
            rows.append({"method": name, "world": world, **ep.to_dict()})
    return rows


# --------------------------------------------------------------------------- the table


@dataclass(frozen=True)
class PaperRow:
    """One row of the paper's Table I (Jetson Orin GPU), as stated in ``METHOD.md``.

    Attributes:
        label: Human-readable method name for the table.
        rel_path_length: Path length relative to ours, or None if not reported.
        rel_smoothness: Mean curvature relative to ours, or None if not reported.
        rel_min_distance: Minimal obstacle distance relative to ours, or None.
        t_cbf_ms: Mean CBF time, ms, or None.
        t_lp_ms: Mean local-planner time, ms, or None (not reported, or no planner).
        success_rate: Success fraction in [0, 1], or None if not reported.
        has_local_planner: False for a method without a local planner.
    """

    label: str
    rel_path_length: float | None
    rel_smoothness: float | None
    rel_min_distance: float | None
    t_cbf_ms: float | None
    t_lp_ms: float | None
    success_rate: float | None
    has_local_planner: bool = True


PAPER_TABLE: dict[str, PaperRow] = {
    "ours": PaperRow("Vessel CBF + Mariner (ours)", 1.00, 1.00, 1.00, 0.78, 0.37, 1.00),
    "nmpc_ellipse": PaperRow("Ellipse CBF + NMPC", 1.11, 4.60, 1.33, 7.68, 174.86, None),
    "sdf_circulation": PaperRow(
        "SDF CBF + circulation", 1.11, 4.37, 1.53, 0.65, None, None, has_local_planner=False
    ),
}
"""The paper's Table I by method name; baseline success rates are not given (None)."""

_NA = "—"


def _fmt_rel(v: float | None) -> str:
    return _NA if v is None else f"{v:.2f}"


def _fmt_ms(v: float | None) -> str:
    if v is None:
        return _NA
    return f"{v:.2f}" if v >= 0.1 else f"{v:.2g}"


def _fmt_rate(v: float | None) -> str:
    return _NA if v is None else f"{100.0 * v:.0f}%"


def _cell(ours: str, paper: str | None) -> str:
    return ours if paper is None else f"{ours} (paper {paper})"


def format_table(
    summary: Mapping[str, Mapping[str, Any]],
    paper: Mapping[str, PaperRow] | None = None,
    extras: bool = True,
) -> str:
    """Markdown table in the layout of the paper's Table I, with its numbers beside ours.

    Each cell reads ``"ours (paper X)"`` where the paper reports the value, else just
    ours; ``—`` marks an undefined value and ``no LP`` a method without a local planner.

    Args:
        summary: Method name -> summary dict, as ``relative_metrics`` returns.
        paper: Method name -> ``PaperRow``; defaults to ``PAPER_TABLE``. Methods not in
            it get no paper numbers and their key as label.
        extras: Append columns beyond the paper's: collisions, timeouts and the number
            of worlds compared (both succeeded) out of the total.

    Returns:
        The table, header line first, one row per method in the summary's order.

    Raises:
        ValueError: If a summary entry lacks a field the table needs.
    """
    paper = PAPER_TABLE if paper is None else paper
    header = [
        "method",
        "rel. length",
        "rel. smoothness",
        "rel. min distance",
        "t_CBF [ms]",
        "t_LP [ms]",
        "success",
    ]
    if extras:
        header += ["collisions", "timeouts", "worlds compared"]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for name, row in summary.items():
        missing = [k for k in CSV_FIELDS[1:] if k not in row]
        if missing:
            raise ValueError(f"summary[{name!r}] lacks {missing}")
        p = paper.get(name)
        if p is not None and not isinstance(p, PaperRow):
            raise ValueError(f"paper[{name!r}] must be a PaperRow, got {p!r}")
        ours_lp = "no LP" if row["mean_t_lp_ms"] is None else _fmt_ms(row["mean_t_lp_ms"])
        if p is None:
            paper_lp = None
        elif not p.has_local_planner:
            paper_lp = "no LP"
        else:
            paper_lp = None if p.t_lp_ms is None else _fmt_ms(p.t_lp_ms)

        def _p(attr: str, fmt: Any, p: PaperRow | None = p) -> str | None:
            value = None if p is None else getattr(p, attr)
            return None if value is None else fmt(value)

        cells = [
            p.label if p is not None else name,
            _cell(_fmt_rel(row["rel_path_length"]), _p("rel_path_length", _fmt_rel)),
            _cell(_fmt_rel(row["rel_smoothness"]), _p("rel_smoothness", _fmt_rel)),
            _cell(_fmt_rel(row["rel_min_distance"]), _p("rel_min_distance", _fmt_rel)),
            _cell(_fmt_ms(row["mean_t_cbf_ms"]), _p("t_cbf_ms", _fmt_ms)),
            _cell(ours_lp, paper_lp),
            _cell(_fmt_rate(row["success_rate"]), _p("success_rate", _fmt_rate)),
        ]
        if extras:
            cells += [
                str(row["collisions"]),
                str(row["timeouts"]),
                f"{row['n_compared']}/{row['n_worlds']}",
            ]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)
