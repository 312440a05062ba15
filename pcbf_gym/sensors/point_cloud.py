"""``PointCloud``: the variable-size cloud an env puts in ``info`` for safety filters.

A plain ``(K, 3)`` array would break Gymnasium's vector envs, which batch every
ndarray in ``info`` and assume a fixed shape. ``PointCloud`` is array-like instead
(``np.asarray(cloud)`` is the ``(K, 3)`` float32 array, no copy), so vector envs keep one
per env in an object array and everything that accepts arrays accepts it.

Beside the points, a cloud carries what a consumer needs to judge the scan it came from:
its ``stamp`` (when it was taken) and its ``invalid_fraction`` (how much of the scan
told nothing). Both are ``None`` when the producer does not know them.

:func:`shorten_rays` moves a cloud's points toward the sensor along their rays: how a
consumer budgets for range errors of up to a known bound.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from pcbf_gym.utils import checks
from pcbf_gym.utils.arrays import is_tensor

__all__ = ["PointCloud", "as_points", "shorten_rays"]


class PointCloud:
    """An immutable ``(K, 3)`` float32 cloud, m, body frame (x forward, y left, z up).

    Args:
        points_b: ``(K, 3)`` points; ``K = 0`` is an open field, or a blind scan (see
            ``invalid_fraction``).
        stamp: When the scan was taken, s, on the producer's clock (Go2Nav: the env's
            simulated time, 0 at reset); ``None`` if unknown.
        invalid_fraction: Invalid rays / all rays of the scan, in [0, 1] (rays that
            told nothing, e.g. dropped; a miss is not invalid); ``None`` if unknown.

    Raises:
        ValueError: On a wrong shape, a non-finite stamp or a fraction outside [0, 1].
    """

    __slots__ = ("_invalid_fraction", "_points", "_stamp")

    def __init__(
        self, points_b: Any, stamp: float | None = None, invalid_fraction: float | None = None
    ) -> None:
        p = np.asarray(points_b, dtype=np.float32)
        if p.ndim != 2 or p.shape[1] != 3:
            raise ValueError(f"points_b must have shape (K, 3), got {p.shape}")
        p.flags.writeable = False
        self._points = p
        self._stamp = None if stamp is None else checks.finite("stamp", stamp)
        self._invalid_fraction = (
            None
            if invalid_fraction is None
            else checks.probability("invalid_fraction", invalid_fraction)
        )

    @property
    def points_b(self) -> np.ndarray:
        """The ``(K, 3)`` float32 array (read-only)."""
        return self._points

    @property
    def stamp(self) -> float | None:
        """When the scan was taken, s (``None``: unknown)."""
        return self._stamp

    @property
    def invalid_fraction(self) -> float | None:
        """Invalid rays / all rays of the scan, in [0, 1] (``None``: unknown)."""
        return self._invalid_fraction

    @property
    def shape(self) -> tuple[int, int]:
        """``(K, 3)``."""
        return self._points.shape

    def __len__(self) -> int:
        return self._points.shape[0]

    def __getitem__(self, index: Any) -> np.ndarray:
        return self._points[index]

    def __array__(self, dtype: Any = None, copy: bool | None = None) -> np.ndarray:
        if dtype is None or np.dtype(dtype) == self._points.dtype:
            return self._points.copy() if copy else self._points
        return self._points.astype(dtype)

    def __repr__(self) -> str:
        return (
            f"PointCloud(K={len(self)}, stamp={self._stamp}, "
            f"invalid_fraction={self._invalid_fraction})"
        )

    def __eq__(self, other: object) -> bool:
        return (
            isinstance(other, PointCloud)
            and self._stamp == other._stamp
            and self._invalid_fraction == other._invalid_fraction
            and np.array_equal(self._points, other._points)
        )

    __hash__ = None  # type: ignore[assignment]


def as_points(cloud: Any) -> np.ndarray:
    """``(K, 3)`` array of a :class:`PointCloud` or any array-like cloud."""
    return cloud.points_b if isinstance(cloud, PointCloud) else np.asarray(cloud)


def shorten_rays(points_b: Any, origin_b: Any, margin: float) -> np.ndarray:
    """Every point moved toward the ray origin by ``margin`` along its ray.

    A point ``p`` at range ``r = |p - o|`` from the origin ``o`` becomes
    ``o + (p - o) max(0, 1 - margin / r)``: its range shrinks by ``margin``, to 0 (the
    origin itself) when ``r <= margin``, and no point crosses the origin. For a LiDAR
    whose ranges err by at most ``margin``, the shortened return lies no farther from
    the sensor than the true surface along the same ray.

    Args:
        points_b: ``(..., 3)`` points, m, in the frame of ``origin_b`` (e.g. body frame);
            any leading shape (one cloud ``(K, 3)``, padded batches ``(B, N, 3)``).
        origin_b: ``(3,)`` m, where the rays start, same frame (Go2Nav:
            ``env.unwrapped.cloud_origin_b``); a tensor on the points' device for a
            tensor cloud is used as it is (no copy, its values not checked).
        margin: Range reduction, m, finite and >= 0.

    Returns:
        The moved points, same shape; the input's floating dtype (float64 for integer
        input); a torch tensor gives a tensor on its device (computed there).
        ``margin == 0`` returns ``points_b`` itself (no copy), so results downstream
        stay bit-identical. Non-finite points stay non-finite.

    Raises:
        ValueError: On a negative or non-finite ``margin``; with ``margin > 0`` also on an
            ``origin_b`` that is not 3 finite numbers or points whose last axis is not 3.
    """
    if checks.nonnegative("margin", margin) == 0.0:
        return points_b if is_tensor(points_b) else np.asarray(points_b)
    if is_tensor(points_b) and is_tensor(origin_b):  # a device step: no host copy
        checks.require(tuple(origin_b.shape) == (3,), "origin_b", tuple(origin_b.shape), "(3,)")
        return _shorten_rays_torch(points_b, origin_b, margin)
    origin = np.array(checks.finite_vector("origin_b", origin_b, 3, "m"))
    if is_tensor(points_b):
        return _shorten_rays_torch(points_b, origin, margin)
    p = np.asarray(points_b)
    if p.ndim < 1 or p.shape[-1] != 3:
        raise ValueError(f"points_b must have shape (..., 3), got {p.shape}")
    rel = p.astype(np.float64) - origin
    r = np.sqrt(np.einsum("...k,...k->...", rel, rel))[..., None]
    with np.errstate(divide="ignore", invalid="ignore"):
        # a point at the origin (r = 0) stays there
        keep = np.where(r > margin, 1.0 - margin / r, np.where(np.isnan(r), np.nan, 0.0))
    dtype = p.dtype if p.dtype.kind == "f" else np.float64
    return (origin + rel * keep).astype(dtype)


def _shorten_rays_torch(points_b: Any, origin: Any, margin: float) -> Any:
    """:func:`shorten_rays` on a torch tensor, on its device (float32 stays float32).

    ``origin``: ``(3,)`` numpy (copied to the device) or a tensor on the points' device.
    """
    p = points_b
    if p.ndim < 1 or p.shape[-1] != 3:
        raise ValueError(f"points_b must have shape (..., 3), got {tuple(p.shape)}")
    p = p if p.is_floating_point() else p.double()
    o = origin.to(p.dtype) if is_tensor(origin) else p.new_tensor(origin)
    rel = p - o
    r = rel.norm(dim=-1, keepdim=True)
    # within the margin: 0 (to the origin); r * 0 keeps a NaN range NaN
    keep = (1.0 - margin / r).where(r > margin, r * 0.0)
    return o + rel * keep
