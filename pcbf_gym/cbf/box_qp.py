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
there and one interpolation finds ``lam`` (no sort needed). If even the box's best
``max_{box} a . u`` stays below ``b``, or an intermediate is not finite, the problem is
infeasible and the documented fallback (:func:`box_fallback`) is returned, flagged.

``a`` and ``b`` are divided by ``max_k |a_k|`` first: the problem is unchanged and no
product overflows for a large gradient (the float32 Warp statement,
``qp_kernels.box_qp``, relies on it; the tests check that both agree). Only an exactly
zero ``a`` is a zero gradient: the row then reads ``0 >= b``.

:func:`box_qp` is the one numpy statement of this algorithm; :class:`pcbf_gym.cbf.CBFQP`
uses it for bounds with a diagonal ``W`` and no extra rows.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ["FALLBACKS", "box_fallback", "box_qp"]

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
    return np.where(a > 0, upper, np.where(a < 0, lower, zero))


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
    b = np.asarray(b, dtype=np.float64)
    lo, hi = np.asarray(lower, dtype=np.float64), np.asarray(upper, dtype=np.float64)
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        size = np.abs(a).max(axis=-1)
        scale = np.where(size > 0.0, size, 1.0)  # a = 0: the row reads 0 >= b
        an = a / scale[..., None]
        bn = b / scale
        u0 = np.clip(u_ref, lo, hi)
        f0 = _dot(an, u0)
        holds0 = f0 >= bn
        inside = ((u_ref >= lo) & (u_ref <= hi)).all(axis=-1)
        # The breakpoints: where each moving component meets its two bounds (>= 0).
        d = an * w_inv
        moving = d != 0.0
        t = (np.stack((lo, hi)) - u_ref[..., None, :]) / np.where(moving, d, 1.0)[..., None, :]
        t = np.where(moving[..., None, :], np.maximum(t, 0.0), 0.0)
        t = t.reshape(*t.shape[:-2], -1)
        u_t = np.clip(u_ref[..., None, :] + t[..., None] * d[..., None, :], lo, hi)
        ft = _dot(an[..., None, :], u_t)
        reach = ft >= bn[..., None]
        t_hi = np.where(reach, t, np.inf).min(axis=-1)
        f_hi = np.where(reach, ft, np.inf).min(axis=-1)
        t_lo = np.where(reach, 0.0, t).max(axis=-1)
        f_lo = np.maximum(np.where(reach, -np.inf, ft).max(axis=-1), f0)
        frac = np.clip((bn - f_lo) / (f_hi - f_lo), 0.0, 1.0)
        # No breakpoint reaching b (rounding at the box's best): the last one, the corner.
        lam = np.where(t_hi < np.inf, t_lo + frac * (t_hi - t_lo), t.max(axis=-1))
        u = np.where(holds0[..., None], u0, np.clip(u_ref + lam[..., None] * d, lo, hi))
        box_max = np.maximum(an * lo, an * hi).sum(axis=-1)
        infeasible = ~(holds0 | (box_max >= bn)) | ~np.isfinite(u).all(axis=-1)
    u = np.where(infeasible[..., None], box_fallback(a, lo, hi, fallback), u)
    active = ~(inside & holds0)
    if a.ndim == 1:
        return u, bool(active), bool(infeasible)
    return u, active, infeasible
