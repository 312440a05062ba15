"""The bounded single-row CBF-QP with a diagonal weight, solved exactly (numpy).

    minimise   (u - u_ref)^T W (u - u_ref)        W = diag(w), w > 0
    subject to a . u >= b                         (the CBF row; b = -inf: no row)
               lower <= u <= upper

**Solution.** For the row's multiplier ``lam >= 0`` the KKT point is
``u(lam) = clip(u_ref + lam W^-1 a, lower, upper)`` (the box is separable under a
diagonal ``W``). If ``u(0) = clip(u_ref)`` meets the row, ``lam = 0``. Otherwise
``f(lam) = a . u(lam)`` is nondecreasing and piecewise linear: component ``k`` moves
linearly between the two values of ``lam`` where it meets its bounds, which gives at
most ``2 m`` breakpoints (``u_ref`` may lie outside the box, so some are at ``0``). The
answer is the smallest ``lam`` with ``f(lam) = b``: no breakpoint lies strictly between
the largest one with ``f < b`` and the smallest one with ``f >= b``, so ``f`` is linear
there and one interpolation between the two finds ``u`` (no sort needed; ``u`` is
interpolated, not ``lam``, so that ``a . u = b`` holds up to rounding even where
``u_ref`` lies far outside the box). If even the box's best ``max_{box} a . u`` stays
below ``b``, or an intermediate is not finite, the problem is infeasible and the
documented fallback (:func:`box_fallback`) is returned, flagged.

``a`` and ``b`` are divided by ``max_k |a_k|`` first: the problem is unchanged and no
product overflows for a large gradient (the float32 Warp statement,
``qp_kernels.box_qp``, relies on it; the tests check that both agree). Only an exactly
zero ``a`` is a zero gradient: the row then reads ``0 >= b``.

:func:`box_qp` is the one numpy statement of this algorithm; :class:`pcbf_gym.cbf.CBFQP`
uses it for bounds with a diagonal ``W`` and no extra rows.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ["FALLBACKS", "box_fallback", "box_qp", "meet_row"]

#: The fallback actions of an infeasible CBF-QP (``CBFQPConfig.fallback``; the Warp
#: kernels take the index).
FALLBACKS = ("max_ascent", "zero")


def box_fallback(
    a: NDArray[np.float64], lower: NDArray[np.float64], upper: NDArray[np.float64], mode: str
) -> NDArray[np.float64]:
    """The bounded CBF-QP's fallback action for constraint normals ``a``.

    Args:
        a: ``(..., m)`` constraint normal ``Lg h`` (NaN entries count as zero).
        lower: ``(m,)`` lower bounds.
        upper: ``(m,)`` upper bounds.
        mode: ``"max_ascent"``: the box corner that raises ``h`` fastest (``clip(0)`` in
            the components where ``a`` is zero); ``"zero"``: ``clip(0, lower, upper)``.

    Returns:
        ``(..., m)`` float64 action.
    """
    zero = np.clip(0.0, lower, upper)
    if mode == "zero":
        return np.broadcast_to(zero, np.shape(a)).copy()
    return _corner(a, lower, upper, zero)


def _corner(d: Any, lower: Any, upper: Any, rest: Any) -> NDArray[np.float64]:
    """``(..., m)`` box corner along ``d``: ``upper`` where ``d > 0``, ``lower`` where ``d < 0``.

    ``rest`` (broadcast) where ``d`` is 0 or NaN.
    """
    return np.where(d > 0.0, upper, np.where(d < 0.0, lower, rest))


#: The largest breakpoint kept (float64's largest finite number).
_T_MAX = float(np.finfo(np.float64).max)


def _dot(x: NDArray[np.float64], y: NDArray[np.float64]) -> NDArray[np.float64]:
    return np.einsum("...i,...i->...", x, y)


def box_qp(
    u_ref: Any,
    a: Any,
    b: Any,
    w_inv: Any,
    lower: Any,
    upper: Any,
    fallback: str = "max_ascent",
) -> tuple[NDArray[np.float64], Any, Any]:
    """Exact bounded single-row CBF-QP (module docstring), one problem or a batch.

    Args:
        u_ref: ``(..., m)`` reference action (e.g. m/s, m/s, rad/s).
        a: ``(..., m)`` constraint normal ``Lg h``.
        b: ``(...,)`` right-hand side ``-gamma h`` (``-inf``: no row).
        w_inv: ``(m,)`` diagonal of ``W^-1`` (> 0).
        lower: ``(m,)`` lower bounds.
        upper: ``(m,)`` upper bounds (``lower < upper``).
        fallback: ``"max_ascent"`` or ``"zero"`` (:func:`box_fallback`).

    Returns:
        ``u``: ``(..., m)`` float64 action; ``active``: ``(...,)`` True where ``u`` is not
        ``u_ref`` (``u_ref`` outside the box, or the row violated at ``u_ref``);
        ``fallback``: ``(...,)`` True where the problem is infeasible (``u`` is then the
        fallback). One problem (1-D ``a``) gives plain bools.

    Nothing is validated here: inputs are expected finite (``b`` may be ``-inf``);
    :meth:`pcbf_gym.cbf.CBFQP.solve` and ``solve_batch`` check them.
    """
    u_ref = np.asarray(u_ref, dtype=np.float64)
    a = np.asarray(a, dtype=np.float64)
    lo, hi = np.asarray(lower, dtype=np.float64), np.asarray(upper, dtype=np.float64)
    if a.ndim == 1:
        return _one(u_ref, a, float(b), np.asarray(w_inv, dtype=np.float64), lo, hi, fallback)
    b = np.asarray(b, dtype=np.float64)
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        size = np.abs(a).max(axis=-1)
        scale = np.where(size > 0.0, size, 1.0)  # a = 0: the row reads 0 >= b
        an = a / scale[..., None]
        bn = b / scale
        u0 = np.clip(u_ref, lo, hi)
        f0 = _dot(an, u0)
        holds0 = f0 >= bn
        inside = ((u_ref >= lo) & (u_ref <= hi)).all(axis=-1)
        # The breakpoints: where each moving component meets its two bounds, in
        # [0, T_MAX] (one beyond the float range is never reached: T_MAX is merely one
        # more point where f is evaluated, and t * 0 stays 0 for the still components),
        # after lam = 0 itself; u(t) and f(t) at each.
        d = an * w_inv
        moving = d != 0.0
        t = (np.stack((lo, hi)) - u_ref[..., None, :]) / np.where(moving, d, 1.0)[..., None, :]
        t = np.where(moving[..., None, :], np.clip(t, 0.0, _T_MAX), 0.0)
        t = np.concatenate((np.zeros_like(bn)[..., None], t.reshape(*t.shape[:-2], -1)), -1)
        u_t = np.clip(u_ref[..., None, :] + t[..., None] * d[..., None, :], lo, hi)
        f_t = _dot(an[..., None, :], u_t)
        reach = f_t >= bn[..., None]
        # the segment: the last point below bn (lam = 0 at least) and the first at or above
        i_lo = np.where(reach, -1.0, t).argmax(axis=-1)[..., None]
        i_hi = np.where(reach, t, np.inf).argmin(axis=-1)[..., None]
        f_lo = np.take_along_axis(f_t, i_lo, -1)
        f_hi = np.take_along_axis(f_t, i_hi, -1)
        u_lo = np.take_along_axis(u_t, i_lo[..., None], -2)[..., 0, :]
        u_hi = np.take_along_axis(u_t, i_hi[..., None], -2)[..., 0, :]
        # u is linear in lam between them: interpolating u (not lam, whose product with
        # d cancels badly for a far u_ref) meets an . u = bn by construction
        frac = np.clip((bn[..., None] - f_lo) / (f_hi - f_lo), 0.0, 1.0)
        u_row = np.clip(u_lo + frac * (u_hi - u_lo), lo, hi)
        # no point reaching bn (rounding at the box's best): the best corner itself
        u_row = np.where(reach.any(axis=-1)[..., None], u_row, _corner(d, lo, hi, u0))
        u_row = _repair(u_row, an, bn, d, lo, hi)
        u = np.where(holds0[..., None], u0, u_row)
        box_max = np.maximum(an * lo, an * hi).sum(axis=-1)
        infeasible = ~(holds0 | (box_max >= bn)) | ~np.isfinite(u).all(axis=-1)
    u = np.where(infeasible[..., None], box_fallback(a, lo, hi, fallback), u)
    return u, ~(inside & holds0), infeasible


def _one(
    u_ref: NDArray[np.float64],
    a: NDArray[np.float64],
    b: float,
    w_inv: NDArray[np.float64],
    lo: NDArray[np.float64],
    hi: NDArray[np.float64],
    fallback: str,
) -> tuple[NDArray[np.float64], bool, bool]:
    """:func:`box_qp` for one problem, in Python floats (~10x faster than the array ops).

    The same steps as the batched statement and as ``qp_kernels.box_qp`` (the tests
    check all three agree): scale, ``u(0)``, the box's best, then the segment search.
    """
    ur, lo_, hi_ = u_ref.tolist(), lo.tolist(), hi.tolist()
    size = float(np.abs(a).max())
    an = (a / size if size > 0.0 else a).tolist()
    bn = b / size if size > 0.0 else b
    u0 = _clip1(ur, lo_, hi_)
    f0 = _dot1(an, u0)
    if f0 >= bn:
        return np.array(u0), u0 != ur, False
    box_max = sum(max(x * lk, x * hk) for x, lk, hk in zip(an, lo_, hi_, strict=True))
    if not box_max >= bn:
        return box_fallback(a, lo, hi, fallback), True, True
    d = [x * w for x, w in zip(an, w_inv.tolist(), strict=True)]
    t_lo, f_lo, u_lo = 0.0, f0, u0
    t_hi, f_hi, u_hi = math.inf, 0.0, u0
    for k, dk in enumerate(d):
        if dk == 0.0:
            continue
        for bound in (lo_[k], hi_[k]):
            t = min(max((bound - ur[k]) / dk, 0.0), _T_MAX)
            u_t = _clip1([x + t * y for x, y in zip(ur, d, strict=True)], lo_, hi_)
            f = _dot1(an, u_t)
            if f >= bn:
                if t < t_hi:
                    t_hi, f_hi, u_hi = t, f, u_t
            elif t > t_lo:
                t_lo, f_lo, u_lo = t, f, u_t
    if t_hi == math.inf:  # no point reaching bn (rounding at the box's best): the corner
        return _corner(np.array(d), lo, hi, np.array(u0)), True, False
    frac = min(max((bn - f_lo) / (f_hi - f_lo), 0.0), 1.0)
    u = _clip1([x + frac * (y - x) for x, y in zip(u_lo, u_hi, strict=True)], lo_, hi_)
    u = _repair(np.array(u), np.array(an), bn, np.array(d), lo, hi).tolist()
    if not all(map(math.isfinite, u)):
        return box_fallback(a, lo, hi, fallback), True, True
    return np.array(u), True, False


def meet_row(u: Any, a: Any, b: Any, free: Any = None) -> Any:
    """``u`` with its row component re-solved where ``a . u >= b`` fails by rounding.

    A projection onto ``a . u = b`` is exact in exact arithmetic, but where ``a`` has very
    unequal components (``|Lg h|`` near the float range) or ``b`` is tiny next to
    ``a . u_ref``, rounding ``u``'s components can leave the row violated by far more than
    its own rounding. There the component with the largest ``|a_k|`` (among ``free``
    ones) is solved from the row, ``u_k = (b - sum_{j != k} a_j u_j) / a_k``; elsewhere
    ``u`` is returned as it is.

    Args:
        u: ``(..., m)`` candidate actions.
        a: ``(..., m)`` row normals.
        b: ``(...,)`` right-hand sides (``-inf``: no row).
        free: ``(..., m)`` bool, the components that may change (None: all).

    Returns:
        ``(..., m)`` float64, a new array.
    """
    u = np.array(u, dtype=np.float64)
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        fails = np.asarray(np.einsum("...i,...i->...", a, u) < b)
        if not fails.any():
            return u
        size = np.abs(a) if free is None else np.where(free, np.abs(a), 0.0)
        k = size.argmax(axis=-1)[..., None]
        a_k = np.take_along_axis(a, k, -1)
        # the other terms summed on their own (a total minus a_k u_k would cancel them)
        others = np.arange(u.shape[-1]) != k
        rest = np.where(others, a * u, 0.0).sum(axis=-1)[..., None]
        fix = (fails[..., None] & (a_k != 0.0)) & np.isfinite(rest)
        value = np.where(fix, (np.asarray(b)[..., None] - rest) / np.where(fix, a_k, 1.0), 0.0)
        solved = u.copy()
        np.put_along_axis(solved, k, np.where(fix, value, np.take_along_axis(u, k, -1)), -1)
    return solved


def _repair(
    u: NDArray[np.float64],
    an: NDArray[np.float64],
    bn: Any,
    d: NDArray[np.float64],
    lo: NDArray[np.float64],
    hi: NDArray[np.float64],
) -> NDArray[np.float64]:
    """``u`` with the row re-solved on a component ``d`` still moves inside the box.

    The segment search lands on ``an . u = bn`` up to the rounding of ``u``'s components;
    where ``bn`` is tiny next to them (a far ``u_ref``, a gradient of very unequal
    components) that can leave the row violated (:func:`meet_row`).
    """
    free = ((d > 0.0) & (u < hi)) | ((d < 0.0) & (u > lo))
    return np.clip(meet_row(u, an, bn, free), lo, hi)


def _dot1(x: list[float], y: list[float]) -> float:
    return sum(p * q for p, q in zip(x, y, strict=True))


def _clip1(u: list[float], lo: list[float], hi: list[float]) -> list[float]:
    return [min(max(x, lk), hk) for x, lk, hk in zip(u, lo, hi, strict=True)]
