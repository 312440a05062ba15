"""The frames toolkit: planar frame changes, angle wrapping and path length.

Shared by the wrappers, planners, baselines, the benchmark and the Go2 model code, so
that every site transforms and measures the same way. Planar poses are ``(x, y, yaw)``
in m, m, rad; a body frame ``B`` has its origin at the pose and its x axis along yaw.
"""

from __future__ import annotations

import math
from types import ModuleType
from typing import Any

import numpy as np
from numpy.typing import NDArray

from pcbf_gym.utils import checks

__all__ = ["path_length", "quat_to_mat", "to_body", "to_body_poses", "to_world", "wrap_angle"]


def to_body(points_w: NDArray[np.floating], pose: NDArray[np.floating]) -> NDArray[np.float64]:
    """World points expressed in the body frame of planar ``pose = (x, y, yaw)``.

    Args:
        points_w: ``(2,)`` or ``(K, >= 2)`` points; only x and y (the first two
            entries) change, further columns (e.g. z) are copied.
        pose: ``(3,)`` pose of the body frame in the world, m, m, rad; or ``(B, 3)``,
            one per row of ``(B, >= 2)`` points (a batch of envs, one point each).

    Returns:
        float64 array of the input's shape.
    """
    p = np.array(points_w, dtype=np.float64)
    x, y, c, s = _pose_parts(pose)
    dx, dy = p[..., 0] - x, p[..., 1] - y
    p[..., 0], p[..., 1] = c * dx + s * dy, -s * dx + c * dy
    return p


def to_body_poses(points: NDArray[np.floating], poses: NDArray[np.floating]) -> NDArray[np.float64]:
    """:func:`to_body` for many poses at once: ``B`` clouds, each seen from ``n`` poses.

    Args:
        points: ``(B, N, 3)`` points in a frame (e.g. the body frame at the start of a
            hold); z is copied.
        poses: ``(B, n, 3)`` planar poses ``(x, y, yaw)`` in that frame (m, m, rad).

    Returns:
        ``(B, n, N, 3)`` float64: cloud ``b`` in the body frame of pose ``(b, j)``.
    """
    points = np.asarray(points, dtype=np.float64)
    poses = np.asarray(poses, dtype=np.float64)
    c, s = np.cos(poses[..., 2])[..., None], np.sin(poses[..., 2])[..., None]
    dx = points[:, None, :, 0] - poses[..., 0, None]
    dy = points[:, None, :, 1] - poses[..., 1, None]
    z = np.broadcast_to(points[:, None, :, 2], dx.shape)
    return np.stack((c * dx + s * dy, c * dy - s * dx, z), axis=-1)


def to_world(points_b: NDArray[np.floating], pose: NDArray[np.floating]) -> NDArray[np.float64]:
    """Body-frame points of planar ``pose = (x, y, yaw)`` expressed in the world frame.

    The inverse of :func:`to_body`; the same shapes and column rules.
    """
    p = np.array(points_b, dtype=np.float64)
    x, y, c, s = _pose_parts(pose)
    bx, by = p[..., 0].copy(), p[..., 1].copy()
    p[..., 0], p[..., 1] = x + c * bx - s * by, y + s * bx + c * by
    return p


def _pose_parts(pose: Any) -> tuple[Any, Any, Any, Any]:
    """``(x, y, cos yaw, sin yaw)`` of a ``(3,)`` pose (floats) or ``(B, 3)`` poses (arrays).

    One pose keeps ``math``'s scalar functions, so single-env results stay bit for bit.
    """
    if np.ndim(pose) == 1:
        return pose[0], pose[1], math.cos(pose[2]), math.sin(pose[2])
    q = np.asarray(pose, dtype=np.float64)
    if q.ndim != 2 or q.shape[1] != 3:
        raise ValueError(f"pose must have shape (3,) or (B, 3) (x, y, yaw), got {q.shape}")
    return q[:, 0], q[:, 1], np.cos(q[:, 2]), np.sin(q[:, 2])


def wrap_angle(angle: Any) -> Any:
    """Angles (rad) wrapped to ``[-pi, pi)``: a float, or an array of the input's shape."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


def path_length(points: Any, name: str = "points") -> float:
    """Length of the polyline through ``points``.

    Args:
        points: ``(T, D)`` finite positions along the path (m), ``T >= 1``; typically
            ``D = 2`` (x, y).
        name: The argument's name in error messages.

    Returns:
        Sum of the segment lengths, m (0.0 for ``T = 1``).

    Raises:
        ValueError: If ``points`` is not a 2-D finite array with at least one row.
    """
    p = checks.finite_array(name, points, ("T", "D"), min_rows=1)
    return float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum())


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
