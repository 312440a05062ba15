"""``PointCloud``: the variable-size cloud an env puts in ``info`` for safety filters.

A plain ``(K, 3)`` array would break Gymnasium's vector envs, which batch every
ndarray in ``info`` and assume a fixed shape. ``PointCloud`` is array-like instead
(``np.asarray(cloud)`` is the ``(K, 3)`` float32 array, no copy), so vector envs keep one
per env in an object array and everything that accepts arrays accepts it.
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["PointCloud", "as_points"]


class PointCloud:
    """An immutable ``(K, 3)`` float32 cloud, m, body frame (x forward, y left, z up).

    Args:
        points_b: ``(K, 3)`` points; ``K = 0`` is an open field.

    Raises:
        ValueError: On a wrong shape.
    """

    __slots__ = ("_points",)

    def __init__(self, points_b: Any) -> None:
        p = np.asarray(points_b, dtype=np.float32)
        if p.ndim != 2 or p.shape[1] != 3:
            raise ValueError(f"points_b must have shape (K, 3), got {p.shape}")
        p.flags.writeable = False
        self._points = p

    @property
    def points_b(self) -> np.ndarray:
        """The ``(K, 3)`` float32 array (read-only)."""
        return self._points

    @property
    def shape(self) -> tuple[int, int]:
        """``(K, 3)``."""
        return self._points.shape

    def __len__(self) -> int:
        return self._points.shape[0]

    def __array__(self, dtype: Any = None, copy: bool | None = None) -> np.ndarray:
        if dtype is None or np.dtype(dtype) == self._points.dtype:
            return self._points.copy() if copy else self._points
        return self._points.astype(dtype)

    def __repr__(self) -> str:
        return f"PointCloud(K={len(self)})"

    def __eq__(self, other: object) -> bool:
        return isinstance(other, PointCloud) and np.array_equal(self._points, other._points)

    __hash__ = None  # type: ignore[assignment]


def as_points(cloud: Any) -> np.ndarray:
    """``(K, 3)`` array of a :class:`PointCloud` or any array-like cloud."""
    return cloud.points_b if isinstance(cloud, PointCloud) else np.asarray(cloud)
