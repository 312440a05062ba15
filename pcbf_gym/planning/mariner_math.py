"""Mariner's needle formulas in numpy: one statement of METHOD.md's "Mariner" section.

The single-cloud and batched numpy paths of :class:`pcbf_gym.planning.Mariner` call the
functions here; the Warp kernels (``mariner_kernels.py``) restate the per-pair formula
for the device and are tested against it.

Notation (body frame B, metres): needle ``i`` points at yaw ``theta_i`` and is an
order-``d`` ellipsoid with semi-axes ``(s_i a, b, c)`` centred at ``(s_i a, 0, 0)`` of
its own frame. A point ``p = (x, y, z)`` seen from needle ``i`` is
``p' = R_z(theta_i)^T p``: ``x' = cos(theta_i) x + sin(theta_i) y``,
``y' = cos(theta_i) y - sin(theta_i) x``, ``z' = z``. With

    m^d  = 1 - |y'/b|^d - |z/c|^d

the point constrains the needle iff ``x' > 0`` and ``m^d > 0``, at the scale
``s_ij = x' / ((1 + m) a)`` where the needle surface first reaches it; the needle's scale
is ``s_i = min(s_max, min_j s_ij)``.

**Scaled form.** Everything is multiplied by ``b^d`` so that no pair needs a division
by ``b``: ``w_j = b^d (1 - |z/c|^d)`` per point (:func:`point_weights`),
``mu = w_j - |y'|^d = b^d m^d`` and ``mu^(1/d) = b m`` per pair. The per-pair function
:func:`pair_inverse_scale` returns ``q_ij = (b + mu^(1/d)) / x' = b / (a s_ij)`` (0 where
the point does not constrain the needle): larger is tighter, so the needle scale is
``s_i = b / (a max(b / (a s_max), max_j q_ij))``.

**Exact pruning** (no approximation; the tests compare against a brute-force loop):

* ``w_j <= 0`` (``|z| >= c``): then ``m^d <= 0`` for every needle.
* ``r_j^2 >= (2 a s_max)^2 + b^2`` with ``r_j = |p_xy|``: a constraining pair has
  ``|y'| < b`` so ``x' > sqrt(r^2 - b^2) >= 2 a s_max``, and ``m <= 1`` gives
  ``s_ij >= x' / (2 a) > s_max``: the point cannot shorten any needle. (The plain
  ``r > 2 a s_max`` bound holds only when ``y' = 0``; orders ``d > 2`` can reach it.)
* Angular window: a constraining pair needs ``|sin(phi_j - theta_i)| < w_j^(1/d) / r_j``
  and ``cos(phi_j - theta_i) > 0`` (``phi_j`` = the point's azimuth), i.e.
  ``|phi_j - theta_i| < h_j = asin(min(1, w_j^(1/d) / r_j)) <= pi / 2``. The fast path
  (:func:`needle_scales`) therefore evaluates each point only against the ``K``
  consecutive needles (in angle order) that can lie within ``max_j h_j`` of it, not all
  ``n``: for the paper's 100 needles and points beyond 0.8 m, ``K`` is about 6. Extra
  candidates are harmless (the exact test above rejects them), missing ones are not,
  so every bound is taken with a margin. Cost grows with ``K``, i.e. with the nearest
  point: a point within ``b`` of the centre makes ``K`` about ``n / 2``.

:func:`needle_scales_dense` is the plain ``(n, N)`` formulation (every needle against
every point), used as a cross-check and for tiny clouds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "DISTRIBUTIONS",
    "NeedleSet",
    "choose_needle",
    "needle_angles",
    "needle_scales",
    "needle_scales_batch",
    "needle_scales_dense",
    "needle_tips",
    "pair_inverse_scale",
    "point_weights",
]

#: ``"paper"``: ``2 pi i / n - pi``; ``"release"``: ``n`` angles evenly over
#: ``[-7 pi / 8, 7 pi / 8]`` (both ends); ``"custom"``: explicit angles.
DISTRIBUTIONS = ("paper", "release", "custom")

#: Width (rad) of the azimuth bins that map a point to its first candidate needle.
_BIN_WIDTH = 4.0 * math.pi / 2048
#: Angular safety margin (rad) of the candidate window: covers rounding of ``atan2``,
#: ``asin`` and the bin arithmetic (all ~1e-15 rad); extra candidates cost nothing.
_WINDOW_MARGIN = 1e-7
#: Points per chunk of the batched path (bounds its temporary memory).
_BATCH_CHUNK_POINTS = 1 << 17


def needle_angles(distribution: str, n: int) -> NDArray[np.float64]:
    """Needle yaws ``theta_i`` (rad, body frame, 0 = forward, + = left).

    Args:
        distribution: ``"paper"`` (``2 pi i / n - pi``, ``i = 0..n-1``: the first needle
            points backwards, needle ``n/2`` forwards) or ``"release"`` (``n`` angles
            evenly spaced over ``[-7 pi / 8, 7 pi / 8]``, both ends included; ``n = 1``
            gives ``[-7 pi / 8]`` as ``numpy.linspace`` does).
        n: Number of needles, >= 1.
    """
    if distribution == "paper":
        return 2.0 * math.pi * np.arange(n) / n - math.pi
    if distribution == "release":
        return np.linspace(-7.0 * math.pi / 8.0, 7.0 * math.pi / 8.0, n)
    raise ValueError(f"distribution must be 'paper' or 'release' here, got {distribution!r}")


def _abs_pow(x: NDArray[np.float64], order: int) -> NDArray[np.float64]:
    """``|x|^d`` for an integer ``d >= 1`` by multiplication (much faster than ``**``)."""
    if order == 1:
        return np.abs(x)
    if order == 2:
        return x * x
    if order == 4:
        sq = x * x
        return np.multiply(sq, sq, out=sq)
    return np.abs(x) ** order


def _root(x: NDArray[np.float64], order: int) -> NDArray[np.float64]:
    """``x^(1/d)`` (NaN for ``x < 0``, which the callers mask out)."""
    if order == 1:
        return x.copy()
    if order == 2:
        return np.sqrt(x)
    if order == 4:
        r = np.sqrt(x)
        return np.sqrt(r, out=r)
    return np.power(x, 1.0 / order)


def point_weights(
    z: NDArray[np.float64], b: float, c: float, order: int
) -> NDArray[np.float64]:
    """Per-point ``w_j = b^d (1 - |z_j / c|^d)`` (m^d without the lateral term, times b^d).

    ``w_j <= 0`` means the point is out of every needle's height band (``|z| >= c``).
    """
    w = _abs_pow(z * (1.0 / c), order)
    np.subtract(1.0, w, out=w)
    w *= b**order
    return w


def pair_inverse_scale(
    xp: NDArray[np.float64],
    yp: NDArray[np.float64],
    w: NDArray[np.float64],
    b: float,
    order: int,
) -> NDArray[np.float64]:
    """``q = (b + mu^(1/d)) / x' = b / (a s_ij)`` per (needle, point) pair, 0 if unconstrained.

    Args:
        xp, yp: Needle-frame ``x'``, ``y'`` of the pairs (any broadcastable shapes).
        w: :func:`point_weights` of the pairs' points (broadcast against ``yp``).
        b: Needle half width ``b_n`` (m).
        order: Needle order ``d``.

    Returns:
        ``q >= 0`` (1/m scaled by ``b``); 0 exactly where ``x' <= 0`` or ``m^d <= 0``.
    """
    mu = np.subtract(w, _abs_pow(yp, order))
    valid = np.minimum(mu, xp) > 0.0
    with np.errstate(invalid="ignore", divide="ignore"):
        num = _root(mu, order)
        num += b
        num /= xp
    return np.where(valid, num, 0.0)


def _scales_from_inverse(q_max: NDArray[np.float64], a: float, b: float, s_max: float):
    """``s = min(s_max, b / (a q_max))``, exact ``s_max`` where nothing constrains."""
    with np.errstate(divide="ignore"):
        s = (b / a) / q_max
    return np.minimum(s, s_max, out=s)


@dataclass(frozen=True)
class NeedleSet:
    """Needle directions and the angle-sorted tables of the windowed fast path.

    Build with :meth:`build`; constant for a Mariner.

    Attributes:
        angles: ``(n,)`` yaws, rad, in the caller's order.
        cos, sin: ``(n,)`` ``cos``/``sin`` of ``angles`` (the only trig every path uses).
        order: ``(n,)`` permutation sorting the angles (wrapped to ``[-pi, pi)``).
        cos_ext, sin_ext: ``(3n,)`` sorted ``cos``/``sin`` repeated three times (the
            needle circle unrolled over ``[-3 pi, 3 pi)``).
        first_in_bin: first unrolled needle index at or after each azimuth bin start.
        span: ``span[m - 1]`` = the narrowest angular window (rad) that holds ``m``
            consecutive needles, ``m = 1..n`` (non-decreasing).
    """

    angles: NDArray[np.float64]
    cos: NDArray[np.float64]
    sin: NDArray[np.float64]
    order: NDArray[np.intp]
    cos_ext: NDArray[np.float64]
    sin_ext: NDArray[np.float64]
    first_in_bin: NDArray[np.intp]
    span: NDArray[np.float64]

    @classmethod
    def build(cls, angles: NDArray[np.floating]) -> NeedleSet:
        """Precompute the tables for ``(n,)`` finite yaws (any range, duplicates allowed)."""
        th = np.asarray(angles, dtype=np.float64)
        n = th.size
        cos, sin = np.cos(th), np.sin(th)
        wrapped = np.mod(th + math.pi, 2.0 * math.pi) - math.pi
        order = np.argsort(wrapped, kind="stable")
        ts = wrapped[order]
        ext = np.concatenate((ts - 2.0 * math.pi, ts, ts + 2.0 * math.pi))
        bins = -2.0 * math.pi + _BIN_WIDTH * np.arange(int(math.ceil(4.0 * math.pi / _BIN_WIDTH)))
        first_in_bin = ext.searchsorted(bins, side="left")
        span = np.array([(ext[m - 1 : m - 1 + n] - ext[:n]).min() for m in range(1, n + 1)])
        span = np.maximum.accumulate(span)
        return cls(
            angles=th,
            cos=cos,
            sin=sin,
            order=order,
            cos_ext=np.tile(cos[order], 3),
            sin_ext=np.tile(sin[order], 3),
            first_in_bin=first_in_bin,
            span=span,
        )

    @property
    def n(self) -> int:
        """Number of needles."""
        return int(self.angles.size)


def _prune_radius_sq(a: float, b: float, s_max: float) -> float:
    """Points with ``r^2 >=`` this cannot shorten a needle (module docstring); 1e-9 margin."""
    return ((2.0 * a * s_max) ** 2 + b * b) * (1.0 + 1e-9)


def _window_inverse(
    x: NDArray[np.float64],
    y: NDArray[np.float64],
    w: NDArray[np.float64],
    r2: NDArray[np.float64],
    needles: NeedleSet,
    b: float,
    order: int,
    slot_offset: NDArray[np.intp] | None,
    q_out: NDArray[np.float64],
) -> None:
    """Max of :func:`pair_inverse_scale` per unrolled needle slot, into ``q_out``.

    Args:
        x, y, w, r2: ``(M,)`` pruned points (``w > 0``, ``r2 < prune radius``).
        needles: The tables.
        b, order: Needle half width and order.
        slot_offset: ``(M,)`` offset added to each point's slots (``env * 3n`` in a
            batch), or None.
        q_out: Flat accumulator, ``3n`` slots per env, holding the running maxima.
    """
    with np.errstate(divide="ignore"):
        ratio = w / r2 if order == 2 else w / r2 ** (0.5 * order)
    sigma = float(ratio.max()) ** (1.0 / order)
    half = (math.asin(sigma) if sigma < 1.0 else 0.5 * math.pi) + _WINDOW_MARGIN
    k = int(needles.span.searchsorted(2.0 * half + _BIN_WIDTH + _WINDOW_MARGIN, side="right"))
    k = min(k, needles.n)
    lo = np.arctan2(y, x)
    lo -= half - 2.0 * math.pi
    lo *= 1.0 / _BIN_WIDTH
    first = needles.first_in_bin.take(lo.astype(np.intp))
    slots = first + np.arange(k)[:, None]
    cs = needles.cos_ext.take(slots)
    sn = needles.sin_ext.take(slots)
    xp = cs * x
    xp += sn * y
    yp = cs * y
    yp -= sn * x
    q = pair_inverse_scale(xp, yp, w, b, order)
    if slot_offset is not None:
        slots += slot_offset
    np.maximum.at(q_out, slots.ravel(), q.ravel())


def _fold(q_ext: NDArray[np.float64], needles: NeedleSet) -> NDArray[np.float64]:
    """``(..., 3n)`` unrolled maxima -> ``(..., n)`` in the caller's needle order."""
    n = needles.n
    q = np.maximum(q_ext[..., :n], q_ext[..., n : 2 * n])
    np.maximum(q, q_ext[..., 2 * n :], out=q)
    out = np.empty_like(q)
    out[..., needles.order] = q
    return out


def needle_scales(
    points_t: NDArray[np.float64],
    needles: NeedleSet,
    axes: tuple[float, float, float],
    order: int,
    s_max: float,
) -> NDArray[np.float64]:
    """Needle scales ``s_i`` of one cloud (windowed fast path, exact).

    Args:
        points_t: ``(3, N)`` float64, m, body frame, coordinates as rows, all finite.
        needles: :class:`NeedleSet` of the ``n`` needles.
        axes: ``(a, b, c)`` needle semi-axes, m.
        order: Needle order ``d``.
        s_max: Largest scale.

    Returns:
        ``(n,)`` float64 scales in ``(0, s_max]`` (``s_max`` where nothing constrains).
    """
    a, b, c = axes
    x, y, z = points_t
    r2 = x * x
    r2 += y * y
    w = point_weights(z, b, c, order)
    keep = (r2 < _prune_radius_sq(a, b, s_max)) & (w > 0.0)
    q_ext = np.zeros(3 * needles.n)
    if keep.any():
        idx = np.flatnonzero(keep)
        _window_inverse(
            x.take(idx), y.take(idx), w.take(idx), r2.take(idx), needles, b, order, None, q_ext
        )
    return _scales_from_inverse(_fold(q_ext, needles), a, b, s_max)


def needle_scales_batch(
    points: NDArray[np.float64],
    mask: NDArray[np.bool_] | None,
    needles: NeedleSet,
    axes: tuple[float, float, float],
    order: int,
    s_max: float,
) -> NDArray[np.float64]:
    """Needle scales of ``B`` masked clouds with the same per-pair functions.

    Args:
        points: ``(B, N, 3)`` float, m, body frame. Masked-out slots may hold anything
            (NaN included); valid slots must be finite (not checked here).
        mask: ``(B, N)`` bool validity, or None (all valid).
        needles, axes, order, s_max: As :func:`needle_scales`.

    Returns:
        ``(B, n)`` float64 scales.
    """
    bsz, n_pts = points.shape[:2]
    a, b, c = axes
    n3 = 3 * needles.n
    q_ext = np.zeros(bsz * n3)
    flat = points.reshape(bsz * n_pts, 3)
    valid = None if mask is None else mask.reshape(-1)
    step = max(1, _BATCH_CHUNK_POINTS // max(n_pts, 1)) * max(n_pts, 1)
    for start in range(0, bsz * n_pts, step):
        chunk = np.asarray(flat[start : start + step], dtype=np.float64)
        with np.errstate(invalid="ignore"):
            x, y, z = chunk.T
            r2 = x * x + y * y
            w = point_weights(z, b, c, order)
            keep = (r2 < _prune_radius_sq(a, b, s_max)) & (w > 0.0)
        if valid is not None:
            keep &= valid[start : start + step]
        idx = np.flatnonzero(keep)
        if idx.size == 0:
            continue
        env = (idx + start) // n_pts
        _window_inverse(
            x.take(idx), y.take(idx), w.take(idx), r2.take(idx), needles, b, order, env * n3, q_ext
        )
    return _scales_from_inverse(_fold(q_ext.reshape(bsz, n3), needles), a, b, s_max)


def needle_scales_dense(
    points: NDArray[np.floating],
    angles: NDArray[np.floating],
    axes: tuple[float, float, float],
    order: int,
    s_max: float,
) -> NDArray[np.float64]:
    """Needle scales by the plain ``(n, N)`` formulation (every needle vs every point).

    Args:
        points: ``(N, 3)`` m, body frame, finite.
        angles: ``(n,)`` yaws, rad.
        axes, order, s_max: As :func:`needle_scales`.

    Returns:
        ``(n,)`` float64 scales.
    """
    a, b, c = axes
    p = np.asarray(points, dtype=np.float64)
    th = np.asarray(angles, dtype=np.float64)
    cs, sn = np.cos(th)[:, None], np.sin(th)[:, None]
    x, y = p[:, 0], p[:, 1]
    q = pair_inverse_scale(cs * x + sn * y, cs * y - sn * x, point_weights(p[:, 2], b, c, order), b, order)
    q_max = q.max(axis=1) if q.shape[1] else np.zeros(th.size)
    return _scales_from_inverse(q_max, a, b, s_max)


def needle_tips(
    scales: NDArray[np.float64], cos: NDArray[np.float64], sin: NDArray[np.float64], a: float
) -> NDArray[np.float64]:
    """Tips ``t_i = 2 a s_i (cos theta_i, sin theta_i, 0)``: ``(..., n)`` -> ``(..., n, 3)``."""
    length = (2.0 * a) * scales
    tips = np.zeros((*scales.shape, 3))
    np.multiply(length, cos, out=tips[..., 0])
    np.multiply(length, sin, out=tips[..., 1])
    return tips


def choose_needle(
    scales: NDArray[np.float64],
    cos: NDArray[np.float64],
    sin: NDArray[np.float64],
    a: float,
    s_min: float,
    target_xy: NDArray[np.float64],
) -> tuple[NDArray[np.intp], NDArray[np.bool_]]:
    """Valid needles and the one whose tip is closest to the target in the xy plane.

    Args:
        scales: ``(..., n)`` needle scales.
        cos, sin: ``(n,)`` needle directions.
        a: Needle semi-axis ``a_n`` (m).
        s_min: Smallest valid scale; needle ``i`` is valid iff ``s_i >= s_min``.
        target_xy: ``(..., 2)`` target, m, body frame.

    Returns:
        ``(index, valid)``: ``(...,)`` index of the chosen needle (-1 where none is
        valid; ties go to the lowest index) and ``(..., n)`` bool validity.
    """
    valid = scales >= s_min
    # |t - p|^2 - |p|^2 = L (L - 2 u.p) with L = 2 a s and u = (cos, sin): one product.
    length = (2.0 * a) * scales
    along = target_xy[..., :1] * cos
    along += target_xy[..., 1:2] * sin
    score = length - 2.0 * along
    score *= length
    score = np.where(valid, score, np.inf)
    index = score.argmin(axis=-1)
    index = np.where(valid.any(axis=-1), index, -1)
    return index, valid
