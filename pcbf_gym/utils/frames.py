"""Frame changes shared by the wrappers, planners, baselines and the Go2 model code."""

from __future__ import annotations

import math
from types import ModuleType
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ["quat_to_mat", "to_body"]


def to_body(points_w: NDArray[np.floating], pose: NDArray[np.floating]) -> NDArray[np.float64]:
    """World points expressed in the body frame of planar ``pose = (x, y, yaw)``.

    Args:
        points_w: ``(2,)`` or ``(K, >= 2)`` points; only x and y (the first two
            entries) change, further columns (e.g. z) are copied.
        pose: ``(3,)`` pose of the body frame in the world, m, m, rad.

    Returns:
        float64 array of the input's shape.
    """
    p = np.array(points_w, dtype=np.float64)
    c, s = math.cos(pose[2]), math.sin(pose[2])
    dx, dy = p[..., 0] - pose[0], p[..., 1] - pose[1]
    p[..., 0], p[..., 1] = c * dx + s * dy, -s * dx + c * dy
    return p


def quat_to_mat(q: Any, xp: ModuleType = np) -> Any:
    """Rotation matrices of unit quaternions ``(w, x, y, z)``: ``(..., 4)`` -> ``(..., 3, 3)``.

    ``xp`` is the array module (numpy or torch); the matrix maps the rotated frame's
    coordinates to the reference frame's.
    """
    w, x, y, z = (q[..., k] for k in range(4))
    rows = (
        (1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)),
        (2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)),
        (2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)),
    )
    return xp.stack([xp.stack(r, -1) for r in rows], -2)
