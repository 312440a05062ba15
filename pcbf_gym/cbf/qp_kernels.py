"""Warp kernels of the CBF-QP (CPU and CUDA): the closed form and the exact box solve.

:func:`closed_form_qp` is the Warp statement of :func:`pcbf_gym.cbf.qp.closed_form`,
:func:`box_qp` that of :func:`pcbf_gym.cbf.box_qp.box_qp` and :func:`lag_row` that of
:func:`pcbf_gym.cbf.qp.lag_row` (the tests check that each pair agrees).
:func:`write_qp_result` solves one environment (lag row, then the closed form or the box
solve, then the fallback) and is shared by :data:`qp_kernel` (precomputed ``h`` and
``Lg h``) and the Vessel kernel that fuses the QP (``vessel_kernels.vessel_filter_kernel``).

Public entry points are :meth:`pcbf_gym.cbf.CBFQP.solve_batch` and
:class:`pcbf_gym.cbf.BatchSafetyFilter`; nothing here validates input.
"""

from __future__ import annotations

import warp as wp

from pcbf_gym.cbf.box_qp import FALLBACKS
from pcbf_gym.cbf.vessel_types import (
    STATUS_EMPTY,
    STATUS_INFEASIBLE,
    STATUS_NONFINITE,
    STATUS_OK,
)
from pcbf_gym.utils.warp_init import forward_only

forward_only(__name__)  # no kernel here is differentiated (see MODULE_OPTIONS)

#: ``a^T W^-1 a`` at or below this counts as a zero gradient (``qp._TINY`` in numpy).
_TINY = wp.constant(1.0e-12)
#: The largest breakpoint kept (float32's largest finite number; ``box_qp._T_MAX``).
_T_MAX = wp.constant(3.4028234663852886e38)
#: ``QPParams.fallback`` of ``CBFQPConfig.fallback == "zero"`` (an index of ``FALLBACKS``).
FALLBACK_ZERO = wp.constant(FALLBACKS.index("zero"))


@wp.struct
class QPParams:
    """The CBF-QP's inputs.

    Attributes:
        solve: 0 to skip the QP (the Vessel kernel without it), else 1.
        u_ref: ``(B,)`` reference actions ``(vx, vy, wz)``, m/s, m/s, rad/s.
        w_inv: Inverse of the weight matrix ``W`` (diagonal where ``bounded``).
        gamma: Class-K gain of the CBF condition, 1/s.
        bounded: 1 to solve within ``lower <= u <= upper`` (:func:`box_qp`), else 0.
        lower: Lower action bounds (used where ``bounded``).
        upper: Upper action bounds.
        fallback: Index of ``CBFQPConfig.fallback`` in ``box_qp.FALLBACKS``.
        lag_gain: The lag's mean gain over the hold for the lag row (:func:`lag_row`);
            0 for none.
        use_v0: 1 where ``v0`` holds the start velocities (the lag row), else 0.
        v0: ``(B,)`` velocities at the start of the hold, same units as ``u_ref``.
    """

    solve: int
    u_ref: wp.array(dtype=wp.vec3)
    w_inv: wp.mat33
    gamma: float
    bounded: int
    lower: wp.vec3
    upper: wp.vec3
    fallback: int
    lag_gain: float
    use_v0: int
    v0: wp.array(dtype=wp.vec3)


@wp.struct
class QPOutputs:
    """The CBF-QP's outputs, each ``(B,)``.

    Attributes:
        u: Safe actions.
        active: 1 where the filter changed the action (``QPInfo.active``).
        fallback: 1 where it returned the fallback (infeasible or non-finite input).
        escape: 1 where the Vessel kernel's robust row (points that move) was
            infeasible, so ``u`` is the escape; written by that kernel only.
    """

    u: wp.array(dtype=wp.vec3)
    active: wp.array(dtype=wp.uint8)
    fallback: wp.array(dtype=wp.uint8)
    escape: wp.array(dtype=wp.uint8)


@wp.func
def all_finite(v: wp.vec3) -> bool:
    """Whether every component of ``v`` is finite (``length_sq`` could overflow)."""
    return wp.isfinite(v[0]) and wp.isfinite(v[1]) and wp.isfinite(v[2])


@wp.func
def closed_form_qp(u_ref: wp.vec3, a: wp.vec3, b: float, w_inv: wp.mat33):
    """``argmin (u-u_ref)^T W (u-u_ref) s.t. a.u >= b`` (one constraint, no bounds).

    Returns ``(u, code)``: code 0 where the constraint is inactive (``u = u_ref``), 1
    where ``u`` is the projection, 2 where it binds but no reliable action exists
    (``a^T W^-1 a <= 1e-12``, or a non-finite intermediate; the caller falls back).
    ``a`` and ``b`` are divided by ``max_k |a_k|`` first, which leaves the problem
    unchanged and keeps ``a^T W^-1 a`` from overflowing float32 for a large gradient.
    """
    size = wp.max(wp.max(wp.abs(a[0]), wp.abs(a[1])), wp.abs(a[2]))
    if size == 0.0:
        if b <= 0.0:
            return u_ref, 0
        return u_ref, 2
    an = a / size
    viol = b / size - wp.dot(an, u_ref)
    if viol <= 0.0:
        return u_ref, 0
    w_a = w_inv * an
    denom = wp.dot(an, w_a)
    if size * size * denom <= _TINY:
        return u_ref, 2
    u = u_ref + (viol / denom) * w_a
    if not all_finite(u):
        return u_ref, 2
    return u, 1


@wp.func
def clip3(u: wp.vec3, lower: wp.vec3, upper: wp.vec3) -> wp.vec3:
    """``u`` clipped into the box, component by component."""
    return wp.min(wp.max(u, lower), upper)


@wp.func
def box_corner(d: wp.vec3, lower: wp.vec3, upper: wp.vec3, rest: wp.vec3) -> wp.vec3:
    """The box corner along ``d``: ``upper`` where ``d > 0``, ``lower`` where ``d < 0``.

    ``rest`` where ``d`` is 0 or NaN (``box_qp._corner``).
    """
    u = rest
    for k in range(3):
        if d[k] > 0.0:
            u[k] = upper[k]
        elif d[k] < 0.0:
            u[k] = lower[k]
    return u


@wp.func
def box_fallback(a: wp.vec3, lower: wp.vec3, upper: wp.vec3, mode: int) -> wp.vec3:
    """The bounded fallback action (``box_qp.box_fallback``; NaN in ``a`` counts as 0)."""
    zero = clip3(wp.vec3(0.0), lower, upper)
    if mode == FALLBACK_ZERO:
        return zero
    return box_corner(a, lower, upper, zero)


@wp.func
def box_qp(u_ref: wp.vec3, a: wp.vec3, b: float, w_inv: wp.vec3, lower: wp.vec3, upper: wp.vec3):
    """``argmin (u-u_ref)^T W (u-u_ref) s.t. a.u >= b, lower <= u <= upper``, W diagonal.

    The algorithm of :func:`pcbf_gym.cbf.box_qp.box_qp` (see its module docstring),
    ``w_inv`` the diagonal of ``W^-1``. Returns ``(u, code)``: code 0 where ``u_ref``
    is feasible (``u = u_ref``), 1 where ``u`` differs (clipped and/or on the row), 2
    where the problem is infeasible or an intermediate is not finite (the caller falls
    back). ``a`` and ``b`` are divided by ``max_k |a_k|`` first, as in the closed form.
    """
    size = wp.max(wp.max(wp.abs(a[0]), wp.abs(a[1])), wp.abs(a[2]))
    scale = wp.where(size > 0.0, size, 1.0)
    an = a / scale
    bn = b / scale
    u0 = clip3(u_ref, lower, upper)
    f0 = wp.dot(an, u0)
    if f0 >= bn:
        if u0 == u_ref:
            return u_ref, 0
        return u0, 1
    box_max = float(0.0)
    for k in range(3):
        box_max += wp.max(an[k] * lower[k], an[k] * upper[k])
    if not box_max >= bn:
        return u0, 2
    # Breakpoints: where a moving component meets a bound (in [0, T_MAX], as in numpy).
    # f(lam) = an . u(lam) is nondecreasing, so the root lies between the last one below
    # bn (lam = 0 at least) and the first one at or above it, where u is linear in lam.
    d = wp.cw_mul(an, w_inv)
    t_lo = float(0.0)
    f_lo = float(f0)
    u_lo = u0
    t_hi = float(wp.inf)
    f_hi = float(0.0)
    u_hi = u0
    for k in range(3):
        if d[k] != 0.0:
            for j in range(2):
                bound = wp.where(j == 0, lower[k], upper[k])
                t = wp.clamp((bound - u_ref[k]) / d[k], 0.0, _T_MAX)
                u_t = clip3(u_ref + t * d, lower, upper)
                f = wp.dot(an, u_t)
                if f >= bn:
                    if t < t_hi:
                        t_hi = t
                        f_hi = f
                        u_hi = u_t
                elif t > t_lo:
                    t_lo = t
                    f_lo = f
                    u_lo = u_t
    if t_hi == wp.inf:  # no point reaching bn (rounding at the box's best): the corner
        return box_corner(d, lower, upper, u0), 1
    # interpolate u, not lam: a . u = bn holds by construction (see box_qp's numpy)
    frac = wp.clamp((bn - f_lo) / (f_hi - f_lo), 0.0, 1.0)
    u = clip3(u_lo + frac * (u_hi - u_lo), lower, upper)
    if not all_finite(u):
        return u0, 2
    return u, 1


@wp.func
def lag_row(h: float, grad: wp.vec3, v0: wp.vec3, gain: float, gamma: float):
    """``(h_eff, grad_eff)``: the CBF row for the lag's mean velocity (``qp.lag_row``)."""
    return h + (gain / gamma) * wp.dot(grad, v0), (1.0 - gain) * grad


@wp.func
def robust_row(h: float, motion_cost: float, gamma: float) -> float:
    """``h_eff``: the CBF row with the points' worst-case motion (``qp.robust_row``)."""
    return h - motion_cost / gamma


@wp.func
def qp_action(u_ref: wp.vec3, grad: wp.vec3, h: float, v0: wp.vec3, status: int, qp: QPParams):
    """One env's CBF-QP: ``(u, active, new status)``, the fallback included.

    The row is first restated for the lag (a no-op for ``lag_gain = 0``), then solved
    by the closed form, or within the bounds by :func:`box_qp`. Non-finite points
    (``STATUS_NONFINITE``), a non-finite ``u_ref``/``v0``/row, or an infeasible problem
    give the fallback (``u = 0`` unbounded, :func:`box_fallback` bounded), flagged.
    """
    h_eff, a = lag_row(h, grad, v0, qp.lag_gain, qp.gamma)
    ok = status != STATUS_NONFINITE and all_finite(u_ref) and all_finite(v0)
    ok = ok and all_finite(a) and not wp.isnan(h_eff)
    u = wp.vec3(0.0)
    code = int(2)
    if ok:
        if qp.bounded != 0:
            w_diag = wp.vec3(qp.w_inv[0, 0], qp.w_inv[1, 1], qp.w_inv[2, 2])
            u, code = box_qp(u_ref, a, -qp.gamma * h_eff, w_diag, qp.lower, qp.upper)
        else:
            u, code = closed_form_qp(u_ref, a, -qp.gamma * h_eff, qp.w_inv)
    if code == 2:
        if status != STATUS_NONFINITE:
            status = STATUS_INFEASIBLE
        if qp.bounded != 0:
            return box_fallback(grad, qp.lower, qp.upper, qp.fallback), wp.uint8(1), status
        return wp.vec3(0.0), wp.uint8(1), status
    return u, wp.uint8(wp.where(code == 0, 0, 1)), status


@wp.func
def is_fallback(status: int) -> wp.uint8:
    """1 where the QP returned its fallback (infeasible or non-finite input)."""
    if status == STATUS_INFEASIBLE or status == STATUS_NONFINITE:
        return wp.uint8(1)
    return wp.uint8(0)


@wp.func
def write_qp_result(
    b: int, grad: wp.vec3, h: float, status: int, qp: QPParams, out: QPOutputs
) -> int:
    """Solve env ``b``'s QP and store ``u``, ``active``, ``fallback``; returns the new status."""
    v0 = wp.vec3(0.0)
    if qp.use_v0 != 0:
        v0 = qp.v0[b]
    u, active, new_status = qp_action(qp.u_ref[b], grad, h, v0, status, qp)
    out.u[b] = u
    out.active[b] = active
    out.fallback[b] = is_fallback(new_status)
    return new_status


@wp.kernel
def qp_kernel(
    h: wp.array(dtype=float),
    grad: wp.array(dtype=wp.vec3),
    qp: QPParams,
    out: QPOutputs,
    status_out: wp.array(dtype=int),
):
    """CBF-QP for precomputed ``h (B,)`` and ``Lg h (B, 3)``."""
    b = wp.tid()
    hb = h[b]
    status = STATUS_OK
    if wp.isnan(hb) or not all_finite(grad[b]):
        status = STATUS_NONFINITE
    elif hb == wp.inf:
        status = STATUS_EMPTY
    status_out[b] = write_qp_result(b, grad[b], hb, status, qp, out)
