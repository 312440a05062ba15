"""Warp kernels of the closed-form CBF-QP (CPU and CUDA).

:func:`closed_form_qp` is the Warp statement of :func:`pcbf_gym.cbf.qp.closed_form`
(the tests check that both agree); :func:`write_qp_result` solves one environment and
is shared by :data:`qp_closed_form_kernel` (precomputed ``h`` and ``Lg h``) and the
Vessel kernel that fuses the QP (``vessel_kernels.vessel_filter_kernel``).

Public entry points are :meth:`pcbf_gym.cbf.CBFQP.solve_batch` and
:class:`pcbf_gym.cbf.BatchSafetyFilter`; nothing here validates input.
"""

from __future__ import annotations

import warp as wp

from pcbf_gym.cbf.vessel_types import (
    STATUS_EMPTY,
    STATUS_INFEASIBLE,
    STATUS_NONFINITE,
    STATUS_OK,
)

#: ``a^T W^-1 a`` at or below this counts as a zero gradient (``qp._TINY`` in numpy).
_TINY = wp.constant(1.0e-12)


@wp.struct
class QPParams:
    """The closed-form CBF-QP's inputs.

    Attributes:
        solve: 0 to skip the QP (the Vessel kernel without it), else 1.
        u_ref: ``(B,)`` reference actions ``(vx, vy, wz)``, m/s, m/s, rad/s.
        w_inv: Inverse of the weight matrix ``W``.
        gamma: Class-K gain of the CBF condition, 1/s.
    """

    solve: int
    u_ref: wp.array(dtype=wp.vec3)
    w_inv: wp.mat33
    gamma: float


@wp.struct
class QPOutputs:
    """The closed-form CBF-QP's outputs, each ``(B,)``.

    Attributes:
        u: Safe actions.
        active: 1 where the filter changed the action.
        fallback: 1 where it returned ``u = 0`` (infeasible or non-finite input).
    """

    u: wp.array(dtype=wp.vec3)
    active: wp.array(dtype=wp.uint8)
    fallback: wp.array(dtype=wp.uint8)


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
def is_fallback(status: int) -> wp.uint8:
    """1 where the QP returned its fallback (infeasible or non-finite input)."""
    if status == STATUS_INFEASIBLE or status == STATUS_NONFINITE:
        return wp.uint8(1)
    return wp.uint8(0)


@wp.func
def qp_action(u_ref: wp.vec3, grad: wp.vec3, h: float, gamma: float, w_inv: wp.mat33, status: int):
    """Closed-form CBF-QP action with its fallback (``u = 0``) and status."""
    if status == STATUS_EMPTY:
        return u_ref, wp.uint8(0), status
    if status == STATUS_NONFINITE:
        return wp.vec3(0.0), wp.uint8(1), status
    u, code = closed_form_qp(u_ref, grad, -gamma * h, w_inv)
    if code == 2:
        return wp.vec3(0.0), wp.uint8(1), STATUS_INFEASIBLE
    return u, wp.uint8(code), status


@wp.func
def write_qp_result(
    b: int, grad: wp.vec3, h: float, status: int, qp: QPParams, out: QPOutputs
) -> int:
    """Solve env ``b``'s QP and store ``u``, ``active``, ``fallback``; returns the new status."""
    u, active, new_status = qp_action(qp.u_ref[b], grad, h, qp.gamma, qp.w_inv, status)
    out.u[b] = u
    out.active[b] = active
    out.fallback[b] = is_fallback(new_status)
    return new_status


@wp.kernel
def qp_closed_form_kernel(
    h: wp.array(dtype=float),
    grad: wp.array(dtype=wp.vec3),
    qp: QPParams,
    out: QPOutputs,
    status_out: wp.array(dtype=int),
):
    """Closed-form CBF-QP for precomputed ``h (B,)`` and ``Lg h (B, 3)``."""
    b = wp.tid()
    hb = h[b]
    status = STATUS_OK
    if wp.isnan(hb) or not all_finite(grad[b]):
        status = STATUS_NONFINITE
    elif hb == wp.inf:
        status = STATUS_EMPTY
    status_out[b] = write_qp_result(b, grad[b], hb, status, qp, out)
