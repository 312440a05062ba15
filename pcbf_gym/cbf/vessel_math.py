"""The Vessel's formulas in numpy: per-point terms and their softmin reductions.

This module is the single numpy statement of the Vessel; the single-cloud and
batched numpy paths both call it, and the Warp kernels (``vessel_kernels.py``) restate
the same per-point functions for the device and are tested against it.

Notation (body frame B, metres): a point ``p = (x, y, z)``, semi-axes ``(a, b, c)``,
order ``d``, ``ia = (1/a^2, 1/b^2, 1/c^2)``. Per point

    q_k    = p_k^2 ia_k                           k in {x, y, z}
    alpha  = sum_k q_k^d                          (> 1 outside the Vessel)
    g_k    = dalpha/dp_k = 2 d q_k^(d-1) p_k ia_k

A static point moves in B as ``dp/dt = -v - w x p`` under the body twist ``(v, w)``, so
the twist gradient of ``h_j = alpha_j - beta`` is ``(-g_j, -(p_j x g_j))``. The softmin
gradient is the weighted mean of these with ``w_j = exp(-(h_j - h_min)/delta)``.

Both sums are linear in the weights, so they are computed as one product ``F @ w`` of a
``(6, N)`` feature matrix ``F`` and scaled by a ``(6,)`` coefficient: the twist gradient
is ``-coef * (F @ w) / sum(w)``. For ``d = 1``, ``g = 2 ia p`` and
``p x g = 2 (yz (ia_z - ia_y), zx (ia_x - ia_z), xy (ia_y - ia_x))``, so ``F`` holds
``(x, y, z, yz, zx, xy)``: no per-point gradient is ever formed.

**Far points.** ``alpha`` grows like ``r^(2d)`` with the distance ``r`` in semi-axes,
so a finite point can overflow it (float32 on Warp: order 16 beyond ~20 semi-axes, order
4 at ~20 km). :func:`pull_in` moves every point with ``max_k |q_k| / ax_k > R`` in along
its ray from the Vessel centre to that bound ``R = (FAR_GROWTH / 3)^(1/(2d))``
(:func:`far_radius`): its ``alpha`` is then between ``FAR_GROWTH / 3`` and
``FAR_GROWTH``, huge and finite, and never above the true value (moving a point closer
only lowers ``h``: conservative). Both backends apply it, so they agree on such input.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "SOFTMIN_MODES",
    "WEIGHT_CUTOFF",
    "far_radius",
    "feature_coef",
    "features",
    "grad_alpha",
    "growth",
    "growth_lower",
    "point_motion_cost",
    "pull_in",
    "shift_moment",
    "softmin_offset",
]

#: ``"mean"``: the paper's softmin with 1/N inside the log (an upper bound of the min).
#: ``"sum"``: without 1/N (a lower bound of the min; conservative).
SOFTMIN_MODES = ("mean", "sum")

#: ``exp(-x)`` is exactly 0.0 in float64 for ``x > 745.2``: points whose
#: ``(alpha_j - alpha_min) / delta`` exceeds this contribute nothing to any softmin sum,
#: so the single-cloud path skips them without changing the result.
WEIGHT_CUTOFF = 746.0

#: Largest growth value a point keeps (see "Far points" above). With it the growth, its
#: gradient and the twist features of any order stay finite in float32 (max 3.4e38), and
#: it stays below the Warp kernel's running-minimum start (1e30).
FAR_GROWTH = 1e28

_ONES3 = np.ones(3)


def far_radius(order: int) -> float:
    """``R``, in semi-axes, beyond which :func:`pull_in` moves a point in (order ``d``)."""
    return (FAR_GROWTH / 3.0) ** (0.5 / order)


def pull_in(
    q: NDArray[np.float64], inv_axes_sq: NDArray[np.float64], order: int
) -> NDArray[np.float64]:
    """Points relative to the Vessel centre with the far ones moved in to ``far_radius``.

    Computed on ``q / max_k |q_k|`` so that no finite input overflows.

    Args:
        q: ``(..., 3)`` float64, m, finite, body-frame offsets from the Vessel centre.
        inv_axes_sq: ``(3,)`` float64, ``1 / (a^2, b^2, c^2)`` in 1/m^2.
        order: Vessel order ``d >= 1``.

    Returns:
        ``(..., 3)``: ``q`` itself where no point is beyond ``far_radius(order)``
        semi-axes (along any axis), else a copy with those points on that bound.
    """
    size = np.abs(q).max(axis=-1, keepdims=True)
    nonzero = size > 0.0
    unit = q / np.where(nonzero, size, 1.0)
    # |q_k| / ax_k = size * reach; reach >= min_k 1 / ax_k where the point is not 0
    reach = (np.abs(unit) * np.sqrt(inv_axes_sq)).max(axis=-1, keepdims=True)
    reach = np.where(nonzero, reach, 1.0)
    radius = far_radius(order)
    far = size > radius / reach
    if not far.any():
        return q
    return np.where(far, unit * (radius / reach), q)


def growth(
    points_b: NDArray[np.float64],
    inv_axes_sq: NDArray[np.float64],
    order: int,
    center_b: NDArray[np.float64] | None = None,
) -> NDArray[np.float64]:
    """Growth value ``alpha_j = sum_k ((p_jk - c_k)^2 ia_k)^d`` (> 1 outside the Vessel).

    Args:
        points_b: ``(..., N, 3)`` float64, m, body frame.
        inv_axes_sq: ``(3,)`` float64, ``1 / (a^2, b^2, c^2)`` in 1/m^2.
        order: Vessel order ``d >= 1``.
        center_b: ``(3,)`` Vessel centre ``c``, m, or None for the origin. For ``d = 1``
            the square is expanded (``p^2 ia - 2 p (ia c) + c^2 ia``) so the cloud is
            never shifted as a whole.

    Returns:
        ``(..., N)`` float64, dimensionless.
    """
    if order == 1:
        sq = points_b * points_b
        alpha = sq.dot(inv_axes_sq)
        if center_b is not None:
            alpha -= points_b.dot(2.0 * inv_axes_sq * center_b)
            alpha += float(inv_axes_sq.dot(center_b * center_b))
        return alpha
    if center_b is not None:
        points_b = points_b - center_b
    sq = points_b * points_b
    sq *= inv_axes_sq
    return (sq**order).dot(_ONES3)


def features(
    points_t: NDArray[np.float64], inv_axes_sq: NDArray[np.float64], order: int
) -> NDArray[np.float64]:
    """Gradient features of a transposed cloud (see the module docstring).

    Args:
        points_t: ``(..., 3, N)`` float64, m, body frame, coordinates as rows.
        inv_axes_sq: ``(3,)`` float64, ``1 / (a^2, b^2, c^2)`` in 1/m^2.
        order: Vessel order ``d >= 1``.

    Returns:
        ``F``: ``(..., 6, N)`` such that ``sum_j w_j (g_j, p_j x g_j) = coef * (F @ w)``
        with ``coef = feature_coef(inv_axes_sq, order)``.
    """
    x, y, z = points_t[..., 0, :], points_t[..., 1, :], points_t[..., 2, :]
    ia = inv_axes_sq
    f = np.empty((*points_t.shape[:-2], 6, points_t.shape[-1]))
    if order == 1:
        f[..., :3, :] = points_t
        np.multiply(y, z, out=f[..., 3, :])
        np.multiply(z, x, out=f[..., 4, :])
        np.multiply(x, y, out=f[..., 5, :])
        return f
    q = points_t * points_t * ia[:, None]
    q_dm1 = q ** (order - 1)
    g = q_dm1 * points_t * (2.0 * order * ia[:, None])
    f[..., :3, :] = g
    gx, gy, gz = g[..., 0, :], g[..., 1, :], g[..., 2, :]
    f[..., 3, :] = y * gz - z * gy
    f[..., 4, :] = z * gx - x * gz
    f[..., 5, :] = x * gy - y * gx
    return f


def feature_coef(inv_axes_sq: NDArray[np.float64], order: int) -> NDArray[np.float64]:
    """``(6,)`` scale of :func:`features` (constant per Vessel: compute it once)."""
    ia = inv_axes_sq
    if order == 1:
        return 2.0 * np.concatenate((ia, (ia[2] - ia[1], ia[0] - ia[2], ia[1] - ia[0])))
    return np.ones(6)


def grad_alpha(
    q: NDArray[np.float64], inv_axes_sq: NDArray[np.float64], order: int
) -> NDArray[np.float64]:
    """Spatial gradient ``g = dalpha/dq = 2 d q_k^(d-1) q_k ia_k`` of each point (1/m).

    Args:
        q: ``(..., 3)`` float64, m, body-frame offsets from the Vessel centre.
        inv_axes_sq: ``(3,)`` float64, ``1 / (a^2, b^2, c^2)`` in 1/m^2.
        order: Vessel order ``d >= 1``.

    Returns:
        ``(..., 3)`` float64 (``vessel_kernels.vessel_grad_alpha`` is the Warp statement).
    """
    if order == 1:
        return (2.0 * inv_axes_sq) * q
    sq = q * q * inv_axes_sq
    return (2.0 * order) * sq ** (order - 1) * q * inv_axes_sq


def growth_lower(
    offsets_b: NDArray[np.float64],
    alpha: NDArray[np.float64],
    inv_axes_sq: NDArray[np.float64],
    order: int,
    reach: NDArray[np.float64] | float,
) -> NDArray[np.float64]:
    """A lower bound of each point's growth value after it moves by at most ``reach``.

    ``alpha`` is convex in the point (a sum of even powers), so for any displacement
    ``e`` with ``|e| <= r``: ``alpha(q + e) >= alpha(q) + g . e >= alpha(q) - r |g|``
    (``g``: :func:`grad_alpha`). The hold check evaluates moving points with it; it is
    the integral over a hold of the CBF row's :func:`point_motion_cost`.
    ``vessel_kernels.vessel_alpha_lower`` is the Warp statement.

    Args:
        offsets_b: ``(..., 3)`` float64, m, body-frame offsets from the Vessel centre.
        alpha: ``(...)`` float64, :func:`growth` of the same points.
        inv_axes_sq: ``(3,)`` float64, 1/m^2.
        order: Vessel order ``d >= 1``.
        reach: m, ``>= 0``, how far each point may have moved (broadcast to ``alpha``).

    Returns:
        ``(...)`` float64, ``alpha - reach |g|``.
    """
    g = grad_alpha(offsets_b, inv_axes_sq, order)
    return alpha - reach * np.sqrt(np.einsum("...k,...k->...", g, g))


def point_motion_cost(
    g: NDArray[np.float64],
    speed: float,
    velocity: NDArray[np.float64] | None = None,
    error: float = 0.0,
) -> NDArray[np.float64]:
    """Worst-case loss of ``dh_j/dt`` from each point's own motion, per unit of ``dh/dh_j``.

    A world point moving at ``pdot`` (``|pdot| <= speed``) moves in the body frame by
    ``R^T pdot``, of the same norm, on top of the motion the robot causes; it changes
    ``h_j = alpha_j - beta`` at ``g . R^T pdot``, whose least value over the ball is
    ``-speed |g|``. With an estimate ``v`` of the point's body-frame velocity and an
    error bound ``|R^T pdot - v| <= error``, the least value over both balls is at least
    ``max(-speed |g|, g . v - error |g|)``. The cost returned is minus that bound, so
    ``dh_j/dt >= Lg h_j . u - cost_j``. ``vessel_kernels.point_motion_cost`` is the Warp
    statement (the speed bound only).

    Args:
        g: ``(..., 3)`` float64, 1/m, :func:`grad_alpha` of the points.
        speed: Bound on every world point's speed, m/s, >= 0.
        velocity: ``(..., 3)`` float64, m/s, estimated body-frame velocity of each point's
            own motion (not the motion the robot causes), or None (the bound only).
        error: Bound on each estimate's error, m/s, >= 0 (read with ``velocity``).

    Returns:
        ``(...,)`` float64 cost, 1/s, >= 0 where ``velocity`` is None.
    """
    norm = np.sqrt(np.einsum("...k,...k->...", g, g))
    cost = speed * norm
    if velocity is None:
        return cost
    drift = np.einsum("...k,...k->...", g, velocity)
    return np.minimum(cost, error * norm - drift)


def shift_moment(twist: NDArray[np.float64], center_b: NDArray[np.float64]) -> None:
    """Re-centre the rotational rows of twist gradients computed on ``q = p - c``.

    The motion model rotates points about the body origin, so the rotational part needs
    ``p x g = (q + c) x g``; its weighted mean is ``mean(q x g) + c x mean(g)``, i.e.
    ``rot += c x lin`` for the (negated, normalised) twist rows. In place.

    Args:
        twist: ``(..., 6)`` twist gradients ``(lin, rot)`` computed on ``q``.
        center_b: ``(3,)`` Vessel centre ``c`` in the body frame, m.
    """
    c0, c1, c2 = (float(v) for v in center_b)
    if twist.ndim == 1:  # np.cross costs ~50 us on one vector; plain floats ~1 us
        l0, l1, l2 = twist[:3].tolist()
        twist[3:] += (c1 * l2 - c2 * l1, c2 * l0 - c0 * l2, c0 * l1 - c1 * l0)
        return
    l0, l1, l2 = twist[..., 0], twist[..., 1], twist[..., 2]
    twist[..., 3] += c1 * l2 - c2 * l1
    twist[..., 4] += c2 * l0 - c0 * l2
    twist[..., 5] += c0 * l1 - c1 * l0


def softmin_offset(
    weight_sum: NDArray[np.float64] | float,
    n_points: NDArray[np.float64] | float,
    delta: float,
    mode: str,
) -> NDArray[np.float64] | float:
    """``h - h_min`` of the shifted softmin: ``-delta ln(S / N)`` or ``-delta ln S``.

    Args:
        weight_sum: ``S = sum_j exp(-(h_j - h_min)/delta)``, >= 1 for a non-empty cloud.
        n_points: number of points ``N``.
        delta: softmin temperature, > 0.
        mode: one of :data:`SOFTMIN_MODES`.
    """
    log = math.log if isinstance(weight_sum, float) else np.log
    if mode == "mean":
        return -delta * log(weight_sum / n_points)
    return -delta * log(weight_sum)
