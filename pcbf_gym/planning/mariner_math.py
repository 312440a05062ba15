"""Mariner's needle formulas in numpy: their one statement in the library.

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
:func:`pair_scale_ratio` returns ``t_ij = x' / (b + mu^(1/d)) = (a / b) s_ij`` (``+inf``
where the point does not constrain the needle); its denominator is ``>= b > 0``, so no
pair divides by zero or takes the root of a negative number. The needle's scale is
``s_i = min(s_max, (b / a) min_j t_ij)``.

**Points that move** (``kappa > 0``): see :mod:`pcbf_gym.planning.mariner_motion`.

**Points as complex numbers.** ``x + i y`` times ``exp(-i theta)`` is ``x' + i y'``, so
the rotation of every (needle, point) pair is one complex product.

**Exact pruning** (no approximation; the tests compare against a brute-force loop):

* ``w_j <= 0`` (``|z| >= c``): then ``m^d <= 0`` for every needle.
* ``r_j^2 >= (2 a s_max)^2 + b^2`` with ``r_j = |p_xy|``: a constraining pair has
  ``|y'| < b`` so ``x' > sqrt(r^2 - b^2) >= 2 a s_max``, and ``m <= 1`` gives
  ``s_ij >= x' / (2 a) > s_max``: the point cannot shorten any needle. (The plain
  ``r > 2 a s_max`` bound holds only when ``y' = 0``; orders ``d > 2`` can reach it.)
* Angular window: a constraining pair needs ``|sin(phi_j - theta_i)| < w_j^(1/d) / r_j``
  and ``cos(phi_j - theta_i) > 0`` (``phi_j`` = the point's azimuth), i.e.
  ``|phi_j - theta_i| < h_j = asin(min(1, w_j^(1/d) / r_j)) <= pi / 2``; as
  ``w_j^(1/d) <= b``, every ``h_j <= h = asin(min(1, b / min_j r_j))``. The fast path
  (:func:`needle_scales`) therefore evaluates each point only against the ``K``
  consecutive needles (in angle order) that can lie within ``h`` of it, not all ``n``:
  for the paper's 100 needles and points beyond 0.8 m, ``K`` is 5. Extra candidates are
  harmless (the exact test above rejects them), missing ones are not, so every bound is
  taken with a margin. Cost grows with ``K``, i.e. with the nearest point: a point
  within ``b`` of the centre makes ``K`` about ``n / 2``. (The Warp ``"window"`` kernel
  uses each point's own ``h_j``.)

**Precision.** The functions follow the input's precision: float64 input gives the
brute-force result up to rounding; float32 (the Mariner numpy backend's choice, ~2x
faster per operation) has relative errors ~1e-7, up to ~1e-5 for pairs whose point sits
at the needle's lateral edge (``m`` near 0, where ``s_ij`` jumps).

:func:`~pcbf_gym.planning.mariner_reference.needle_scales_dense` is the plain
``(n, N)`` formulation (every needle against every point), a cross-check of the
windowed path.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from pcbf_gym.planning.mariner_motion import pair_inflate, window_sine
from pcbf_gym.utils.checks import require
from pcbf_gym.utils.frames import wrap_angle

__all__ = [
    "BIN_WIDTH",
    "DISTRIBUTIONS",
    "WINDOW_MARGIN",
    "NeedleSet",
    "candidate_goals",
    "choose_needle",
    "commit_needle",
    "commit_needles",
    "needle_angles",
    "needle_scales",
    "needle_scales_batch",
    "needle_tips",
    "pair_lateral",
    "pair_ratio",
    "pair_scale_ratio",
    "pair_valid",
    "point_weights",
    "prune_radius",
]

#: ``"paper"``: ``2 pi i / n - pi``; ``"release"``: ``n`` angles evenly over
#: ``[-7 pi / 8, 7 pi / 8]`` (both ends); ``"custom"``: explicit angles.
DISTRIBUTIONS = ("paper", "release", "custom")

#: Width (rad) of the azimuth bins that map a point to its first candidate needle.
BIN_WIDTH = 4.0 * math.pi / 2048
#: Angular safety margin (rad) of the candidate window: covers rounding of ``atan2``,
#: ``asin`` and the bin arithmetic (~1e-6 rad in float32); extra candidates cost nothing.
WINDOW_MARGIN = 1e-5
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
    """``x^(1/d)`` for ``x >= 0``, in place."""
    if order == 1:
        return x
    if order == 2:
        return np.sqrt(x, out=x)
    if order == 4:
        np.sqrt(x, out=x)
        return np.sqrt(x, out=x)
    return np.power(x, 1.0 / order, out=x)


def point_weights(z: NDArray[np.float64], b: float, c: float, order: int) -> NDArray[np.float64]:
    """Per-point ``w_j = b^d (1 - |z_j / c|^d) = b^d - (b / c)^d |z_j|^d``.

    ``w_j <= 0`` means the point is out of every needle's height band (``|z| >= c``).
    """
    w = _abs_pow(z, order)
    w *= (b / c) ** order
    return np.subtract(b**order, w, out=w)


def pair_lateral(yp: NDArray[np.floating], w: NDArray[np.floating], order: int) -> NDArray:
    """``mu = w - |y'|^d = b^d m^d`` per pair (``w`` broadcast against ``yp``)."""
    return np.subtract(w, _abs_pow(yp, order))


def pair_valid(xp: NDArray[np.floating], mu: NDArray[np.floating]) -> NDArray[np.bool_]:
    """Whether the point constrains the needle: ``x' > 0`` and ``mu > 0``."""
    return np.minimum(mu, xp) > 0.0


def pair_ratio(xp: NDArray[np.floating], mu: NDArray[np.floating], b: float, order: int):
    """``t = x' / (b + mu^(1/d)) = (a / b) s_ij`` for constraining pairs (``mu > 0``).

    Overwrites ``mu``.
    """
    num = _root(mu, order)
    num += b
    return np.divide(xp, num, out=num)


def pair_scale_ratio(
    xp: NDArray[np.floating],
    yp: NDArray[np.floating],
    w: NDArray[np.floating],
    b: float,
    order: int,
    kappa: float = 0.0,
    reach: float | None = None,
) -> NDArray[np.floating]:
    """``t = x' / (b + mu^(1/d)) = (a / b) s_ij`` per (needle, point) pair.

    Composes :func:`pair_lateral`, :func:`pair_valid` and :func:`pair_ratio`, which the
    windowed path applies to its candidate pairs.

    Args:
        xp: Needle-frame ``x'`` of the pairs (any shape broadcastable with ``yp``).
        yp: Needle-frame ``y'`` of the pairs.
        w: :func:`point_weights` of the pairs' points (broadcast against ``yp``).
        b: Needle half width ``b_n`` (m).
        order: Needle order ``d``.
        kappa: Obstacle speed over preview speed, in ``[0, 1)`` (:func:`pair_inflate`).
        reach: ``2 a s_max`` (m), required with ``kappa > 0`` (:func:`pair_inflate`).

    Returns:
        ``t`` (m, positive) where the point constrains the needle (``x' > 0`` and
        ``m^d > 0``, i.e. ``mu > 0``), ``+inf`` elsewhere.
    """
    if kappa:
        require(reach is not None, "reach", reach, "2 a s_max (m) when kappa > 0")
        xp, yp = pair_inflate(xp, yp, kappa, _root(np.maximum(w, 0.0), order), reach)
    mu = pair_lateral(yp, w, order)
    valid = pair_valid(xp, mu)
    np.maximum(mu, 0.0, out=mu)  # the root of the (masked-out) rest stays real
    return np.where(valid, pair_ratio(xp, mu, b, order), np.inf)


@dataclass(frozen=True)
class NeedleSet:
    """Needle directions and the angle-sorted tables of the windowed fast path.

    Build with :meth:`build`; constant for a Mariner.

    Attributes:
        angles: ``(n,)`` yaws, rad, in the caller's order.
        cos, sin: ``(n,)`` ``cos``/``sin`` of ``angles`` (the only trig every path uses).
        dirs: ``(n, 3)`` unit directions ``(cos, sin, 0)``.
        order: ``(n,)`` permutation sorting the angles (wrapped to ``[-pi, pi)``), or
            None when they are sorted already.
        rot_ext: ``(3n,)`` ``exp(-i theta)`` of the sorted needles repeated three times
            (the needle circle unrolled over ``[-3 pi, 3 pi)``); ``rot_ext32``: the same
            in complex64.
        ext_angle: ``(3n,)`` the sorted wrapped angles unrolled: ``-2 pi``, ``0``, ``+2 pi``
            copies (rad).
        ext_needle: ``(3n,)`` caller's needle index of each unrolled slot.
        first_in_bin: First unrolled needle index at or after each azimuth bin start
            ``-2 pi + g * BIN_WIDTH``.
        span: ``span[m - 1]`` = the narrowest angular window (rad) that holds ``m``
            consecutive needles, ``m = 1..n`` (non-decreasing).
    """

    angles: NDArray[np.float64]
    cos: NDArray[np.float64]
    sin: NDArray[np.float64]
    dirs: NDArray[np.float64]
    order: NDArray[np.intp] | None
    rot_ext: NDArray[np.complex128]
    rot_ext32: NDArray[np.complex64]
    ext_angle: NDArray[np.float64]
    ext_needle: NDArray[np.intp]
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
        n_bins = math.ceil(4.0 * math.pi / BIN_WIDTH)
        first_in_bin = ext.searchsorted(-2.0 * math.pi + BIN_WIDTH * np.arange(n_bins))
        span = np.array([(ext[m - 1 : m - 1 + n] - ext[:n]).min() for m in range(1, n + 1)])
        dirs = np.stack((cos, sin, np.zeros(n)), axis=1)
        for arr in (th, cos, sin, dirs):
            arr.flags.writeable = False
        rot_ext = np.tile(cos[order] - 1j * sin[order], 3)
        return cls(
            angles=th,
            cos=cos,
            sin=sin,
            dirs=dirs,
            order=None if (order == np.arange(n)).all() else order,
            rot_ext=rot_ext,
            rot_ext32=rot_ext.astype(np.complex64),
            ext_angle=ext,
            ext_needle=np.tile(order, 3),
            first_in_bin=first_in_bin,
            span=np.maximum.accumulate(span),
        )

    @property
    def n(self) -> int:
        """Number of needles."""
        return int(self.angles.size)


def prune_radius(a: float, b: float, s_max: float, kappa: float = 0.0) -> float:
    """Points with ``r >=`` this cannot shorten a needle (module docstring).

    A static point constrains only within ``sqrt(L^2 + b^2)``, ``L = 2 a s_max``; a moved
    one only if the robot can meet it before ``L`` (``mariner_motion``): within ``kappa L``
    of the needle's strip, so ``r < sqrt(L^2 + b^2) + kappa L``. The 1e-6 relative
    margin covers float32 rounding of ``r`` (keeping a point that cannot matter is fine).
    """
    reach = 2.0 * a * s_max
    return (math.sqrt(reach**2 + b**2) + kappa * reach) * (1.0 + 1e-6)


def _ratio_init(a: float, b: float, s_max: float, size: int, dtype: Any) -> NDArray:
    """Accumulator of ``min_j t_ij`` starting just above ``(a / b) s_max``.

    Slightly above (1e-6 relative, more than a float32 ulp), so that
    ``min(s_max, (b / a) t)`` is exactly ``s_max`` for a needle that no point
    constrains, whatever the rounding.
    """
    return np.full(size, (a / b) * s_max * (1.0 + 1e-6), dtype=dtype)


def _window_min(
    zc: NDArray[np.complexfloating],
    w: NDArray[np.floating],
    r_min: float,
    needles: NeedleSet,
    b: float,
    order: int,
    slot_offset: NDArray[np.intp] | None,
    t_out: NDArray[np.floating],
    kappa: float,
    reach: float,
) -> None:
    """Min of :func:`pair_ratio` over constraining pairs per needle slot, into ``t_out``.

    Args:
        zc: ``(M,)`` pruned points ``x + i y`` (m), complex64 or complex128 (the pair
            arithmetic follows it).
        w: ``(M,)`` their :func:`point_weights` (all > 0), same precision.
        r_min: Smallest ``|zc|``, which bounds the angular window.
        needles: The tables.
        b: Needle half width ``b_n`` (m).
        order: Needle order ``d``.
        slot_offset: ``(M,)`` offset added to each point's slots (``env * 3n`` in a
            batch), or None.
        t_out: Flat accumulator (same precision as ``w``), ``3n`` unrolled needle slots
            per env, holding the running minima.
        kappa: Obstacle speed over preview speed (:func:`pair_inflate`).
        reach: ``2 a s_max``, m (:func:`pair_inflate`).
    """
    sigma = float(window_sine(b, r_min, kappa, reach)) if r_min > 0.0 else 1.0
    half = math.asin(sigma) if sigma < 1.0 else 0.5 * math.pi
    half += WINDOW_MARGIN
    k = int(needles.span.searchsorted(2.0 * half + BIN_WIDTH + WINDOW_MARGIN, side="right"))
    k = min(k, needles.n)
    lo = np.angle(zc)
    lo += 2.0 * math.pi - half
    lo *= 1.0 / BIN_WIDTH
    slots = needles.first_in_bin.take(lo.astype(np.intp))
    slots = slots + (_ARANGE[:k] if k <= len(_ARANGE) else np.arange(k)[:, None])
    table = needles.rot_ext32 if zc.dtype == np.complex64 else needles.rot_ext
    rotated = table.take(slots)
    rotated *= zc
    xp, yp = rotated.real, rotated.imag
    if kappa:
        xp, yp = pair_inflate(xp, yp, kappa, _root(np.maximum(w, 0.0), order), reach)
    mu = pair_lateral(yp, w, order)
    sel = np.flatnonzero(pair_valid(xp, mu))
    if sel.size == 0:
        return
    t = pair_ratio(xp.take(sel), mu.take(sel), b, order)
    if slot_offset is not None:
        slots += slot_offset
    np.minimum.at(t_out, slots.take(sel), t)


#: ``(k, 1)`` row offsets of the candidate slots.
_ARANGE = np.arange(4096)[:, None]


def _fold(t_ext: NDArray[np.floating], needles: NeedleSet) -> NDArray[np.floating]:
    """``(..., 3n)`` unrolled minima -> ``(..., n)`` in the caller's needle order."""
    n = needles.n
    t = np.minimum(t_ext[..., :n], t_ext[..., n : 2 * n])
    np.minimum(t, t_ext[..., 2 * n :], out=t)
    if needles.order is None:
        return t
    out = np.empty_like(t)
    out[..., needles.order] = t
    return out


def _scales(t_min: NDArray[np.floating], a: float, b: float, s_max: float) -> NDArray[np.float64]:
    """``min(s_max, (b / a) t)`` in float64."""
    s = np.multiply(t_min, b / a, dtype=np.float64)
    return np.minimum(s, s_max, out=s)


def _prune(
    points: NDArray[np.floating],
    a: float,
    b: float,
    c: float,
    order: int,
    s_max: float,
    kappa: float = 0.0,
) -> tuple[NDArray, NDArray, NDArray, NDArray]:
    """``(zc, w, keep, r)`` of an ``(M, 3)`` C-contiguous cloud (module docstring, pruning)."""
    cplx = np.complex64 if points.dtype == np.float32 else np.complex128
    zc = points[:, :2].view(cplx)[:, 0]
    r = np.abs(zc)
    w = point_weights(points[:, 2], b, c, order)
    keep = r < prune_radius(a, b, s_max, kappa)
    keep &= w > 0.0
    return zc, w, keep, r


def needle_scales(
    points: NDArray[np.floating],
    needles: NeedleSet,
    axes: tuple[float, float, float],
    order: int,
    s_max: float,
    kappa: float = 0.0,
) -> NDArray[np.float64]:
    """Needle scales ``s_i`` of one cloud (windowed fast path).

    Args:
        points: ``(N, 3)`` C-contiguous float64 (exact up to rounding) or float32
            (faster; relative error ~1e-7), m, body frame, all finite.
        needles: :class:`NeedleSet` of the ``n`` needles.
        axes: ``(a, b, c)`` needle semi-axes, m.
        order: Needle order ``d``.
        s_max: Largest scale.
        kappa: Obstacle speed over preview speed, in ``[0, 1)`` (:func:`pair_inflate`).

    Returns:
        ``(n,)`` float64 scales in ``(0, s_max]`` (exactly ``s_max`` where nothing
        constrains).
    """
    a, b, c = axes
    zc, w, keep, r = _prune(points, a, b, c, order, s_max, kappa)
    idx = np.flatnonzero(keep)
    t_ext = _ratio_init(a, b, s_max, 3 * needles.n, w.dtype)
    if idx.size:
        r_min = float(r.take(idx).min())
        _window_min(zc.take(idx), w.take(idx), r_min, needles, b, order, None, t_ext, kappa,
                    2.0 * a * s_max)  # fmt: skip
    return _scales(_fold(t_ext, needles), a, b, s_max)


def needle_scales_batch(
    points: NDArray[np.floating],
    mask: NDArray[np.bool_] | None,
    needles: NeedleSet,
    axes: tuple[float, float, float],
    order: int,
    s_max: float,
    dtype: Any = np.float64,
    kappa: float = 0.0,
) -> NDArray[np.float64]:
    """Needle scales of ``B`` masked clouds with the same per-pair functions.

    Args:
        points: ``(B, N, 3)`` float, m, body frame. Masked-out slots may hold anything
            (NaN included); valid slots must be finite (not checked here).
        mask: ``(B, N)`` bool validity, or None (all valid).
        needles: :class:`NeedleSet` of the ``n`` needles.
        axes: ``(a, b, c)`` needle semi-axes, m.
        order: Needle order ``d``.
        s_max: Largest scale.
        dtype: ``np.float64`` or ``np.float32`` arithmetic.
        kappa: Obstacle speed over preview speed, in ``[0, 1)`` (:func:`pair_inflate`).

    Returns:
        ``(B, n)`` float64 scales.
    """
    bsz, n_pts = points.shape[:2]
    a, b, c = axes
    n3 = 3 * needles.n
    t_ext = _ratio_init(a, b, s_max, bsz * n3, dtype)
    flat = points.reshape(bsz * n_pts, 3)
    valid = None if mask is None else mask.reshape(-1)
    step = max(1, _BATCH_CHUNK_POINTS // max(n_pts, 1)) * max(n_pts, 1)
    for start in range(0, bsz * n_pts, step):
        chunk = np.ascontiguousarray(flat[start : start + step], dtype=dtype)
        with np.errstate(invalid="ignore", over="ignore"):  # garbage in masked-out slots
            zc, w, keep, r = _prune(chunk, a, b, c, order, s_max, kappa)
        if valid is not None:
            keep &= valid[start : start + step]
        idx = np.flatnonzero(keep)
        if idx.size == 0:
            continue
        r_min = float(r.take(idx).min())
        env = (idx + start) // n_pts
        offset = env * n3
        _window_min(zc.take(idx), w.take(idx), r_min, needles, b, order, offset, t_ext, kappa,
                    2.0 * a * s_max)  # fmt: skip
    return _scales(_fold(t_ext.reshape(bsz, n3), needles), a, b, s_max)


def needle_tips(scales: NDArray[np.float64], dirs: NDArray[np.float64], a: float):
    """Tips ``t_i = 2 a s_i (cos theta_i, sin theta_i, 0)``: ``(..., n)`` -> ``(..., n, 3)``."""
    length = (2.0 * a) * scales
    return length[..., None] * dirs


def choose_needle(
    tips: NDArray[np.float64], valid: NDArray[np.bool_], target_xy: NDArray[np.float64]
) -> NDArray[np.intp]:
    """The valid needle whose tip is closest to the target in the xy plane.

    Args:
        tips: ``(..., n, 3)`` needle tips, m.
        valid: ``(..., n)`` bool, needle ``i`` may be chosen.
        target_xy: ``(..., 2)`` target, m, body frame.

    Returns:
        ``(...,)`` index of the chosen needle; -1 where none is valid. Ties go to the
        lowest index.
    """
    diff = tips[..., :2] - target_xy[..., None, :]
    diff *= diff
    d2 = diff.dot(_ONES2)
    d2 = np.where(valid, d2, np.inf)
    index = d2.argmin(axis=-1)
    if index.ndim == 0:
        return index if valid[index] else np.intp(-1)
    return np.where(np.take_along_axis(valid, index[..., None], axis=-1)[..., 0], index, -1)


_ONES2 = np.ones(2)


def candidate_goals(
    tips_xy: NDArray[np.float64], target_xy: NDArray[np.float64], segment: bool
) -> NDArray[np.float64]:
    """Each needle's candidate subgoal (``MarinerSubgoal``'s ``selection``).

    Args:
        tips_xy: ``(..., n, 2)`` needle tips, m, body frame (``(B, n, 2)``: a batch).
        target_xy: ``(..., 2)`` target, m, body frame.
        segment: False: the tips themselves (the paper). True: the point of each
            needle's segment (robot to tip) closest to the target, or its tip where
            it points away (else a robot whose free needles all do would stop).

    Returns:
        ``(..., n, 2)`` candidates, m.
    """
    if not segment:
        return tips_xy
    length_sq = np.maximum((tips_xy * tips_xy).sum(axis=-1), 1e-12)
    along = (tips_xy * np.asarray(target_xy)[..., None, :]).sum(axis=-1)
    t = np.where(along < 0.0, 1.0, np.clip(along / length_sq, 0.0, 1.0))
    return tips_xy * t[..., None]


def commit_needle(
    goals_xy: NDArray[np.float64],
    valid: NDArray[np.bool_],
    target_xy: NDArray[np.float64],
    angles: NDArray[np.float64],
    heading_b: float | None,
    margin: float,
) -> int:
    """One cloud's needle by :func:`commit_needles` (a batch of one); same arguments unbatched.

    ``goals_xy`` ``(n, 2)`` m, ``valid`` ``(n,)``, ``target_xy`` ``(2,)`` m, ``heading_b``
    rad or None (no previous choice). Returns the index, -1 if no needle is valid.
    """
    heading = np.array([np.nan if heading_b is None else heading_b])
    return int(
        commit_needles(goals_xy[None], valid[None], target_xy[None], angles, heading, margin)[0]
    )


def commit_needles(
    goals_xy: NDArray[np.float64],
    valid: NDArray[np.bool_],
    target_xy: NDArray[np.float64],
    angles: NDArray[np.float64],
    heading_b: NDArray[np.float64],
    margin: float,
) -> NDArray[np.intp]:
    """The chosen needle of ``B`` clouds, with ``MarinerSubgoal``'s commitment.

    Per cloud: the best valid candidate (closest to the target), unless the valid one
    along the previous heading is at most ``margin`` farther from the target.

    Args:
        goals_xy: ``(B, n, 2)`` :func:`candidate_goals`, m.
        valid: ``(B, n)`` needle validity.
        target_xy: ``(B, 2)`` targets, m.
        angles: ``(n,)`` needle yaws, rad, body frame.
        heading_b: ``(B,)`` previous subgoal's direction in the current body frame
            (rad); NaN where there is no previous choice.
        margin: m, >= 0; 0 is the paper's memoryless rule.

    Returns:
        ``(B,)`` needle indices (ties to the lowest), -1 where none is valid.
    """
    dist = np.linalg.norm(goals_xy - target_xy[:, None, :], axis=-1)
    dist[~valid] = np.inf
    best = dist.argmin(axis=-1)
    rows = np.arange(len(best))
    best_d = dist[rows, best]
    off = np.abs(wrap_angle(angles[None, :] - heading_b[:, None]))
    off[~valid] = np.inf
    keep = off.argmin(axis=-1)
    commit = ~np.isnan(heading_b) & (margin > 0) & (dist[rows, keep] <= best_d + margin)
    chosen = np.where(commit, keep, best)
    return np.where(valid.any(axis=-1), chosen, -1)
