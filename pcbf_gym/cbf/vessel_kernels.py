"""Warp kernels of the Vessel CBF and its closed-form CBF-QP (CPU and CUDA).

The per-point functions restate :mod:`pcbf_gym.cbf.vessel_math` for the device; the
tests check that both agree. One thread block handles one environment: each thread
strides over the points keeping an online softmin (running minimum, and sums relative
to it) in registers, then one block-wide tile reduction with :func:`merge` combines the
threads, so each cloud is read from device memory once and no atomics are needed. On
CPU, Warp runs a block as a single thread, which the strided loop handles unchanged.

The kernels take their parameters and outputs as structs (:class:`VesselParams`,
:class:`QPParams`, :class:`VesselOutputs`), so each argument list is written once.

Public entry points are the typed wrappers in :mod:`pcbf_gym.cbf.vessel` and
:mod:`pcbf_gym.cbf.batch_filter`; nothing here validates input.
"""

from __future__ import annotations

import warp as wp

from pcbf_gym.cbf.vessel_types import (
    STATUS_EMPTY,
    STATUS_INFEASIBLE,
    STATUS_NONFINITE,
    STATUS_OK,
)

vec6 = wp.types.vector(length=6, dtype=wp.float32)
#: Online softmin accumulator; the slots are documented in :func:`merge`.
acc12 = wp.types.vector(length=12, dtype=wp.float32)

#: Start of the running minimum: above any finite alpha, and exp(-_BIG / delta) == 0.
_BIG = wp.constant(1.0e30)



@wp.struct
class VesselParams:
    """The Vessel's shape: ``1 / semi_axes^2`` (1/m^2), centre (m, body frame), order
    ``d``, margin ``beta``, softmin temperature ``delta`` and ``mean_mode`` (1: the
    paper's softmin with 1/N, 0: ``"sum"``)."""

    inv_axes_sq: wp.vec3
    center: wp.vec3
    order: int
    beta: float
    delta: float
    mean_mode: int


@wp.struct
class QPParams:
    """The closed-form CBF-QP: ``solve`` (0: Vessel only), ``(B,)`` reference actions
    ``u_ref``, ``W^-1`` and the class-K gain ``gamma`` (1/s)."""

    solve: int
    u_ref: wp.array(dtype=wp.vec3)
    w_inv: wp.mat33
    gamma: float


@wp.struct
class VesselOutputs:
    """Per-env outputs (``VesselBatchResult`` fields, then the QP's ``u``, ``active``,
    ``fallback``); each a ``(B,)`` array."""

    h: wp.array(dtype=float)
    h_min: wp.array(dtype=float)
    grad: wp.array(dtype=wp.vec3)
    twist: wp.array(dtype=vec6)
    index: wp.array(dtype=int)
    count: wp.array(dtype=int)
    status: wp.array(dtype=int)
    u: wp.array(dtype=wp.vec3)
    active: wp.array(dtype=wp.uint8)
    fallback: wp.array(dtype=wp.uint8)


@wp.func
def int_pow(x: float, n: int) -> float:
    """``x**n`` for an integer ``n >= 0`` by repeated multiplication."""
    r = float(1.0)
    for _ in range(n):
        r = r * x
    return r


@wp.func
def vessel_alpha(p: wp.vec3, inv_axes_sq: wp.vec3, order: int) -> float:
    """Growth value ``sum_k ((p_k / ax_k)^2)^d`` of one body-frame point."""
    return (
        int_pow(p[0] * p[0] * inv_axes_sq[0], order)
        + int_pow(p[1] * p[1] * inv_axes_sq[1], order)
        + int_pow(p[2] * p[2] * inv_axes_sq[2], order)
    )


@wp.func
def vessel_grad_alpha(p: wp.vec3, inv_axes_sq: wp.vec3, order: int) -> wp.vec3:
    """Spatial gradient ``2 d q_k^(d-1) p_k / ax_k^2`` of the growth value (1/m)."""
    s = 2.0 * float(order)
    return wp.vec3(
        s * int_pow(p[0] * p[0] * inv_axes_sq[0], order - 1) * p[0] * inv_axes_sq[0],
        s * int_pow(p[1] * p[1] * inv_axes_sq[1], order - 1) * p[1] * inv_axes_sq[1],
        s * int_pow(p[2] * p[2] * inv_axes_sq[2], order - 1) * p[2] * inv_axes_sq[2],
    )


@wp.func
def closed_form_qp(u_ref: wp.vec3, a: wp.vec3, b: float, w_inv: wp.mat33) -> wp.vec3:
    """``argmin (u-u_ref)^T W (u-u_ref) s.t. a.u >= b`` (one constraint, no bounds).

    Returns ``u_ref`` when the constraint is inactive. The caller handles ``a = 0``.
    """
    viol = b - wp.dot(a, u_ref)
    if viol <= 0.0:
        return u_ref
    w_a = w_inv * a
    return u_ref + (viol / wp.dot(a, w_a)) * w_a


@wp.func
def point_valid(mask: wp.array2d(dtype=wp.uint8), use_mask: int, b: int, j: int) -> bool:
    """Whether slot ``j`` of env ``b`` holds a point (every slot when ``use_mask == 0``)."""
    if use_mask == 0:
        return True
    return mask[b, j] != wp.uint8(0)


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
    b = -gamma * h
    if wp.dot(grad, u_ref) >= b:
        return u_ref, wp.uint8(0), status
    if wp.dot(grad, w_inv * grad) <= 1.0e-12:
        return wp.vec3(0.0), wp.uint8(1), STATUS_INFEASIBLE
    return closed_form_qp(u_ref, grad, b, w_inv), wp.uint8(1), status


@wp.func
def twist_to_u(tw: vec6) -> wp.vec3:
    """The ``(vx, vy, wz)`` rows of a twist gradient (mirrors ``vessel_types.U_AXES``)."""
    return wp.vec3(tw[0], tw[1], tw[5])


@wp.func
def write_qp_result(
    b: int, grad: wp.vec3, h: float, status: int, qp: QPParams, out: VesselOutputs
) -> int:
    """Solve env ``b``'s closed-form CBF-QP, store ``u``, ``active``, ``fallback``; new status."""
    u, active, new_status = qp_action(qp.u_ref[b], grad, h, qp.gamma, qp.w_inv, status)
    out.u[b] = u
    out.active[b] = active
    out.fallback[b] = is_fallback(new_status)
    return new_status


@wp.func
def write_env_result(b: int, tot: acc12, v: VesselParams, qp: QPParams, out: VesselOutputs):
    """Finish one environment: softmin value, gradients, status and QP action."""
    a_best = tot[0]
    count = int(tot[8])
    out.count[b] = count
    status = STATUS_OK
    h = float(wp.inf)
    h_min = float(wp.inf)
    tw = vec6()
    if tot[11] != 0.0:
        status = STATUS_NONFINITE
        h = wp.nan
        h_min = wp.nan
    elif a_best < wp.inf:
        s = tot[1]
        h_min = a_best - v.beta
        if v.mean_mode != 0:
            h = h_min - v.delta * wp.log(s / float(count))
        else:
            h = h_min - v.delta * wp.log(s)
        inv_s = -1.0 / s
        lin = wp.vec3(tot[2], tot[3], tot[4]) * inv_s
        # rotation is about the body origin: p x g = (q + c) x g (vessel_math.shift_moment)
        rot = wp.vec3(tot[5], tot[6], tot[7]) * inv_s + wp.cross(v.center, lin)
        tw = vec6(lin[0], lin[1], lin[2], rot[0], rot[1], rot[2])
    else:
        status = STATUS_EMPTY
    out.h[b] = h
    out.h_min[b] = h_min
    grad = twist_to_u(tw)
    out.grad[b] = grad
    out.twist[b] = tw
    out.index[b] = int(tot[9])
    if qp.solve != 0:
        status = write_qp_result(b, grad, h, status, qp, out)
    out.status[b] = status


@wp.func
def merge(x: acc12, y: acc12) -> acc12:
    """Combine two partial softmin accumulators (associative and commutative).

    Slots: 0 min alpha, 1 weight sum, 2-7 weighted twist features, 8 valid count,
    9 index of the min, 10 1/delta, 11 non-finite flag. Sums are kept relative to
    their own minimum, so the one with the larger minimum is rescaled by
    ``exp(-(m_y - m_x) / delta)`` (0 when it holds no point).
    """
    lo = x
    hi = y
    if y[0] < x[0] or (y[0] == x[0] and y[9] < x[9]):
        lo = y
        hi = x
    r = float(0.0)
    if hi[0] < wp.inf:
        r = wp.exp((lo[0] - hi[0]) * lo[10])
    out = lo + r * hi
    out[0] = lo[0]
    out[8] = lo[8] + hi[8]
    out[9] = lo[9]
    out[10] = lo[10]
    out[11] = wp.max(lo[11], hi[11])
    return out


@wp.kernel
def vessel_filter_kernel(
    points: wp.array2d(dtype=wp.vec3),
    mask: wp.array2d(dtype=wp.uint8),
    use_mask: int,
    v: VesselParams,
    qp: QPParams,
    out: VesselOutputs,
):
    """Vessel h, Lg h and (optionally) the closed-form CBF-QP action for env ``b``.

    One pass: each thread keeps an online softmin over its strided points in registers,
    and a single block-wide reduction with :func:`merge` combines the threads.
    """
    b, t = wp.tid()
    n = points.shape[1]
    inv_delta = 1.0 / v.delta
    # Per-thread online softmin in registers: sums relative to the running minimum m.
    # Branch-free on purpose: every point rescales the sums by exp((m_new - m) / delta)
    # (1 when the minimum stays), which costs a second exp but keeps the warp's threads
    # in lockstep; the branchy update (exp only on a new minimum) measured 86 us instead
    # of 49 us for 4096 x 1024 points on an H100 (docs/benchmarks.md).
    m = float(_BIG)
    s = float(0.0)
    g_lin = wp.vec3(0.0)
    g_rot = wp.vec3(0.0)
    count = float(0.0)
    index = float(-1.0)
    bad = float(0.0)
    for j in range(t, n, wp.block_dim()):
        if point_valid(mask, use_mask, b, j):
            p = points[b, j] - v.center
            a = vessel_alpha(p, v.inv_axes_sq, v.order)
            g = vessel_grad_alpha(p, v.inv_axes_sq, v.order)
            c = wp.cross(p, g)
            bad = wp.max(bad, wp.where(wp.isfinite(a), 0.0, 1.0))
            count += 1.0
            m_new = wp.min(m, a)
            index = wp.where(a < m, float(j), index)
            r = wp.exp((m_new - m) * inv_delta)
            w = wp.exp((m_new - a) * inv_delta)
            s = s * r + w
            g_lin = g_lin * r + w * g
            g_rot = g_rot * r + w * c
            m = m_new
    if count == 0.0:
        m = float(wp.inf)
    acc = acc12(
        m,
        s,
        g_lin[0],
        g_lin[1],
        g_lin[2],
        g_rot[0],
        g_rot[1],
        g_rot[2],
        count,
        index,
        inv_delta,
        bad,
    )
    tot = wp.tile_reduce(merge, wp.tile(acc, preserve_type=True))[0]
    if t == 0:
        write_env_result(b, tot, v, qp, out)


@wp.kernel
def qp_closed_form_kernel(
    h: wp.array(dtype=float), grad: wp.array(dtype=wp.vec3), qp: QPParams, out: VesselOutputs
):
    """Closed-form CBF-QP for precomputed ``h (B,)`` and ``Lg h (B, 3)``.

    Writes ``out.u``, ``out.active``, ``out.fallback`` and ``out.status``.
    """
    b = wp.tid()
    hb = h[b]
    status = STATUS_OK
    if wp.isnan(hb) or not wp.isfinite(wp.length_sq(grad[b])):
        status = STATUS_NONFINITE
    elif hb == wp.inf:
        status = STATUS_EMPTY
    out.status[b] = write_qp_result(b, grad[b], hb, status, qp, out)
