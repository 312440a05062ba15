"""Points that move: when the robust CBF row can be met, and point velocities from scans.

The robust row (:func:`pcbf_gym.cbf.qp.robust_row`) asks for
``Lg h . u >= -gamma h + motion_cost``. On the boundary ``h = 0`` it is feasible within
the action box iff the box's best ascent ``max_box Lg h . u`` reaches ``motion_cost``,
which for one point at speed bound ``v`` is ``v |g|``: the robot must outrun the point
in the direction the barrier cares about. :func:`escape_speeds` gives the box's top
speed in each planar direction, and :func:`check_escape` warns at construction when an
obstacle as fast as the bound can corner the robot from some direction.

:func:`estimate_point_velocities` is the tighter mode's estimate: each point of the new
scan, in the world frame, is matched to its nearest neighbour in the previous scan (the
robot's own motion removed through the two poses), and the displacement over the time
between the scans is the point's velocity, returned in the new body frame.
"""

from __future__ import annotations

import math
import warnings
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from pcbf_gym.utils.checks import finite_vector, nonnegative, positive
from pcbf_gym.utils.frames import to_world

__all__ = ["check_escape", "escape_speeds", "estimate_point_velocities"]


def escape_speeds(lower: Any, upper: Any) -> dict[str, float]:
    """The action box's top planar speeds, m/s, of a ``(vx, vy, wz)`` command.

    Args:
        lower: ``(3,)`` lower action bounds (m/s, m/s, rad/s).
        upper: ``(3,)`` upper action bounds.

    Returns:
        ``forward``, ``backward``, ``left``, ``right`` (the box's reach along each body
        axis, 0 where the box does not reach that way), ``slowest`` (their minimum: the
        least speed at which the robot can move away in every planar direction, the
        distance from 0 to the box's edge) and ``fastest`` (the box's corner speed, the
        most it can move in any direction).
    """
    lo = np.asarray(finite_vector("lower", lower, 3), dtype=np.float64)
    hi = np.asarray(finite_vector("upper", upper, 3), dtype=np.float64)
    reach = {
        "forward": max(hi[0], 0.0),
        "backward": max(-lo[0], 0.0),
        "left": max(hi[1], 0.0),
        "right": max(-lo[1], 0.0),
    }
    slowest = min(reach.values())
    longitudinal = max(reach["forward"], reach["backward"])
    fastest = math.hypot(longitudinal, max(reach["left"], reach["right"]))
    return {**{k: float(v) for k, v in reach.items()}, "slowest": float(slowest),
            "fastest": float(fastest)}  # fmt: skip


def check_escape(speed: float, lower: Any | None, upper: Any | None) -> None:
    """Warn when points at ``speed`` can outrun the robot (``escape_speeds``).

    Above the ``slowest`` direction's reach, a point coming from that direction can
    force ``h`` down whatever the command; above ``fastest``, from every direction. The
    filter still runs (escaping along ``Lg h`` where the row is infeasible) but cannot
    keep ``h >= 0``. No bounds: nothing to check (any speed is reachable).

    Args:
        speed: The obstacle speed bound, m/s.
        lower: ``(3,)`` lower action bounds, or None.
        upper: ``(3,)`` upper action bounds, or None.
    """
    speed = nonnegative("obstacle_speed", speed)
    if speed == 0.0 or lower is None or upper is None:
        return
    s = escape_speeds(lower, upper)
    if speed <= s["slowest"]:
        return
    where = "from any direction" if speed >= s["fastest"] else "from some directions"
    slow = [k for k in ("forward", "backward", "left", "right") if s[k] < speed]
    warnings.warn(
        f"obstacle_speed={speed:g} m/s exceeds the robot's top speed "
        f"(forward {s['forward']:g}, backward {s['backward']:g}, left {s['left']:g}, "
        f"right {s['right']:g}, corner {s['fastest']:g} m/s): a point that fast can "
        f"corner the robot {where} (slower than it: {', '.join(slow)}); the filter then "
        "escapes along Lg h but cannot keep h >= 0",
        stacklevel=3,
    )


def estimate_point_velocities(
    points_b: NDArray[np.floating],
    pose: Any,
    previous_b: NDArray[np.floating],
    previous_pose: Any,
    dt: float,
    max_speed: float,
) -> NDArray[np.float64]:
    """Each point's own velocity, body frame, from two consecutive scans.

    The new scan and the previous one go to the world frame through their poses (which
    removes the robot's own motion); each new point's velocity is its displacement from
    its nearest previous point over ``dt``, capped at ``max_speed`` (a match farther
    than the bound allows is a wrong match; the cap keeps the estimate within the
    velocities the bound admits), and rotated into the new body frame. The error
    against the true velocity (a wrong match, sensor noise over ``dt``, a surface that
    slides along itself) is what the filter's ``velocity_error`` must bound.

    Args:
        points_b: ``(N, 3)`` m, the new scan, body frame at ``pose``.
        pose: ``(3,)`` world pose ``(x m, y m, yaw rad)`` of the new scan.
        previous_b: ``(M, 3)`` m, the previous scan, body frame at ``previous_pose``.
        previous_pose: ``(3,)`` world pose of the previous scan.
        dt: Time between the scans, s (> 0).
        max_speed: Cap on the estimates' norm, m/s (>= 0).

    Returns:
        ``(N, 3)`` float64, m/s, body frame of ``pose``; zeros where ``M == 0``.

    Raises:
        ValueError: On shapes, non-finite values or out-of-range ``dt``/``max_speed``.
    """
    p = np.asarray(points_b, dtype=np.float64)
    q = np.asarray(previous_b, dtype=np.float64)
    for name, arr in (("points_b", p), ("previous_b", q)):
        if arr.ndim != 2 or arr.shape[1] != 3 or not np.isfinite(arr).all():
            raise ValueError(f"{name} must be a finite (N, 3) cloud, got shape {arr.shape}")
    pose = np.asarray(finite_vector("pose", pose, 3), dtype=np.float64)
    previous_pose = np.asarray(finite_vector("previous_pose", previous_pose, 3))
    dt = positive("dt", dt)
    max_speed = nonnegative("max_speed", max_speed)
    if len(q) == 0 or len(p) == 0:
        return np.zeros_like(p)
    now_w = to_world(p, pose)
    before_w = to_world(q, previous_pose)
    _, nearest = cKDTree(before_w).query(now_w)
    v_w = (now_w - before_w[nearest]) / dt
    norm = np.sqrt(np.einsum("nk,nk->n", v_w, v_w))
    v_w *= np.minimum(1.0, max_speed / np.where(norm > 0.0, norm, 1.0))[:, None]
    c, s = math.cos(pose[2]), math.sin(pose[2])
    return np.stack((c * v_w[:, 0] + s * v_w[:, 1], c * v_w[:, 1] - s * v_w[:, 0], v_w[:, 2]), 1)
