"""Warp kernels of the Vessel CBF, optionally fused with the CBF-QP.

The per-point functions restate :mod:`pcbf_gym.cbf.vessel_math` for the device; the
tests check that both agree. One thread block handles one environment: each thread
strides over the points keeping an online softmin (running minimum, and sums relative
to it) in registers, then one block-wide tile reduction with :func:`merge` combines the
threads, so each cloud is read from device memory once and no atomics are needed. On
CPU, Warp runs a block as a single thread, which the strided loop handles unchanged.

The kernel takes its clouds, parameters and outputs as structs (:class:`Cloud`, also
read by the hold check's and Mariner's kernels, :class:`VesselParams`,
:class:`VesselOutputs`, and ``qp_kernels.QPParams``/``QPOutputs`` for the fused QP),
so each argument list is written once.

Public entry points are the typed wrappers in :mod:`pcbf_gym.cbf.vessel` and
:mod:`pcbf_gym.cbf.batch_filter`; nothing here validates input.
"""

from __future__ import annotations

import warp as wp

from pcbf_gym.cbf.qp_kernels import QPOutputs, QPParams, all_finite, robust_row, write_qp_result
from pcbf_gym.cbf.vessel_types import (
    STATUS_EMPTY,
    STATUS_INFEASIBLE,
    STATUS_NONFINITE,
    STATUS_OK,
)
from pcbf_gym.utils.warp_init import forward_only

forward_only(__name__)  # no kernel here is differentiated (see MODULE_OPTIONS)

vec6 = wp.types.vector(length=6, dtype=wp.float32)
#: Online softmin accumulator; the slots are documented in :func:`merge`.
acc13 = wp.types.vector(length=13, dtype=wp.float32)

#: Start of the running minimum: above any finite alpha, and exp(-RUNNING_MIN_START / delta) == 0.
RUNNING_MIN_START = wp.constant(1.0e30)


@wp.struct
class VesselParams:
    """The Vessel's parameters (``VesselConfig``).

    Attributes:
        inv_axes_sq: ``1 / semi_axes^2``, 1/m^2.
        inv_axes: ``1 / semi_axes``, 1/m.
        far_radius: ``vessel_math.far_radius(order)``, semi-axes.
        center: The Vessel's centre in the body frame, m.
        order: Ellipsoid order ``d``.
        beta: Safety margin.
        delta: Softmin temperature.
        mean_mode: 1 for the paper's softmin (1/N in the log), 0 for ``"sum"``.
        obstacle_speed: Bound on the world points' speed, m/s (0: a static scene, and
            the motion cost is not accumulated).
    """

    inv_axes_sq: wp.vec3
    inv_axes: wp.vec3
    far_radius: float
    center: wp.vec3
    order: int
    beta: float
    delta: float
    mean_mode: int
    obstacle_speed: float


@wp.struct
class Cloud:
    """``B`` clouds of ``N`` slots as the kernels read them (:func:`make_cloud`).

    Attributes:
        points: ``(B, N)`` points, m (each kernel names their frame).
        mask: ``(B, N)`` nonzero where a slot holds a point (read where ``use_mask``).
        use_mask: 1 to read ``mask``, 0 where every slot holds a point.
    """

    points: wp.array2d(dtype=wp.vec3)
    mask: wp.array2d(dtype=wp.uint8)
    use_mask: int


def make_cloud(points: wp.array, mask: wp.array, use_mask: int) -> Cloud:
    """The :class:`Cloud` of ``points`` ``(B, N)`` vec3 and ``mask`` ``(B, N)`` uint8."""
    cloud = Cloud()
    cloud.points, cloud.mask, cloud.use_mask = points, mask, use_mask
    return cloud


@wp.struct
class VesselOutputs:
    """Per-env outputs, each ``(B,)``: the fields of ``VesselBatchResult``.

    ``status`` also carries the fused QP's ``STATUS_INFEASIBLE``.
    """

    h: wp.array(dtype=float)
    h_min: wp.array(dtype=float)
    grad: wp.array(dtype=wp.vec3)
    twist: wp.array(dtype=vec6)
    index: wp.array(dtype=int)
    count: wp.array(dtype=int)
    status: wp.array(dtype=int)
    motion_cost: wp.array(dtype=float)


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
def max_abs_scaled(q: wp.vec3, scale: wp.vec3) -> float:
    """``max_k |q_k| scale_k``."""
    return wp.max(wp.max(wp.abs(q[0]) * scale[0], wp.abs(q[1]) * scale[1]), wp.abs(q[2]) * scale[2])


@wp.func
def pull_in(q: wp.vec3, inv_axes: wp.vec3, far_radius: float) -> wp.vec3:
    """``q`` moved in to ``far_radius`` semi-axes if beyond (``vessel_math.pull_in``).

    The common case (a point within range) costs one product per axis; only a far
    point (or one whose scaled size overflowed) is normalised by ``max_k |q_k|``.
    """
    if max_abs_scaled(q, inv_axes) > far_radius:
        unit = q / max_abs_scaled(q, wp.vec3(1.0))
        return unit * (far_radius / max_abs_scaled(unit, inv_axes))
    return q


@wp.func
def vessel_alpha_lower(q: wp.vec3, reach: float, inv_axes_sq: wp.vec3, order: int) -> float:
    """``vessel_math.growth_lower``: the growth value of ``q`` less ``reach |g|``."""
    a = vessel_alpha(q, inv_axes_sq, order)
    if reach > 0.0:
        a -= reach * wp.length(vessel_grad_alpha(q, inv_axes_sq, order))
    return a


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
def point_motion_cost(g: wp.vec3, speed: float) -> float:
    """Worst-case loss of ``dh_j/dt`` from a point moving at ``speed`` (1/s).

    ``speed |g|`` for the growth gradient ``g`` (``vessel_math.point_motion_cost``).
    """
    return speed * wp.length(g)


@wp.func
def point_valid(cloud: Cloud, b: int, j: int) -> bool:
    """Whether slot ``j`` of env ``b`` holds a point (every slot when ``use_mask == 0``)."""
    if cloud.use_mask == 0:
        return True
    return cloud.mask[b, j] != wp.uint8(0)


@wp.func
def twist_to_u(tw: vec6) -> wp.vec3:
    """The ``(vx, vy, wz)`` rows of a twist gradient (mirrors ``vessel_types.U_AXES``)."""
    return wp.vec3(tw[0], tw[1], tw[5])


@wp.func
def softmin_step(m: float, a: float, inv_delta: float) -> wp.vec3:
    """One point ``a`` of the online softmin with running minimum ``m``.

    Returns ``(new running minimum, rescale of the sums so far, weight of the point)``:
    the sums are kept relative to the running minimum: ``exp((min(m, a) - m) / delta)``
    and ``exp((min(m, a) - a) / delta)``. One of them is ``exp(0) = 1``, so one ``exp``
    (of the same argument) gives both: the point loops of every kernel run this once
    per point and pose.
    """
    d = a - m
    e = wp.exp(-wp.abs(d) * inv_delta)
    if d < 0.0:
        return wp.vec3(a, e, 1.0)
    return wp.vec3(wp.min(m, a), 1.0, e)


@wp.func
def softmin_h(a_min: float, s: float, count: float, v: VesselParams) -> float:
    """The Vessel's ``h`` from the least growth value, the weight sum and the point count."""
    if v.mean_mode != 0:
        return (a_min - v.beta) - v.delta * wp.log(s / count)
    return (a_min - v.beta) - v.delta * wp.log(s)


@wp.func
def write_env_result(
    b: int, tot: acc13, v: VesselParams, qp: QPParams, out: VesselOutputs, qp_out: QPOutputs
):
    """Finish one environment: softmin value, gradients, motion cost, status and QP action.

    The QP's row is the robust one (``qp_kernels.robust_row``) where ``obstacle_speed > 0``.
    """
    a_best = tot[0]
    count = int(tot[8])
    out.count[b] = count
    status = STATUS_OK
    h = float(wp.inf)
    h_min = float(wp.inf)
    tw = vec6()
    cost = float(0.0)
    if tot[11] != 0.0:
        status = STATUS_NONFINITE
        h = wp.nan
        h_min = wp.nan
    elif a_best < wp.inf:
        s = tot[1]
        h_min = a_best - v.beta
        h = softmin_h(a_best, s, float(count), v)
        inv_s = -1.0 / s
        lin = wp.vec3(tot[2], tot[3], tot[4]) * inv_s
        # rotation is about the body origin: p x g = (q + c) x g (vessel_math.shift_moment)
        rot = wp.vec3(tot[5], tot[6], tot[7]) * inv_s + wp.cross(v.center, lin)
        tw = vec6(lin[0], lin[1], lin[2], rot[0], rot[1], rot[2])
        cost = tot[12] / s
    else:
        status = STATUS_EMPTY
    out.h[b] = h
    out.h_min[b] = h_min
    grad = twist_to_u(tw)
    out.grad[b] = grad
    out.twist[b] = tw
    out.index[b] = int(tot[9])
    out.motion_cost[b] = cost
    if qp.solve != 0:
        h_row = h
        if v.obstacle_speed > 0.0:
            h_row = robust_row(h, cost, qp.gamma)
        status = write_qp_result(b, grad, h_row, status, qp, qp_out)
        moving = v.obstacle_speed > 0.0
        qp_out.escape[b] = wp.uint8(wp.where(moving and status == STATUS_INFEASIBLE, 1, 0))
    out.status[b] = status


@wp.func
def merge(x: acc13, y: acc13) -> acc13:
    """Combine two partial softmin accumulators (associative and commutative).

    Slots: 0 min alpha, 1 weight sum, 2-7 weighted twist features, 8 valid count,
    9 index of the min, 10 1/delta, 11 non-finite flag, 12 weighted motion cost. Sums
    are kept relative to their own minimum, so the one with the larger minimum is
    rescaled by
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
    cloud: Cloud, v: VesselParams, qp: QPParams, out: VesselOutputs, qp_out: QPOutputs
):
    """Vessel h, Lg h and (optionally) the CBF-QP action for env ``b`` (body-frame points).

    The QP (``qp_kernels.write_qp_result``: lag row, closed form or exact box solve,
    fallback) runs in the thread that finishes the env, after the reduction.

    One pass: each thread keeps an online softmin over its strided points in registers,
    and a single block-wide reduction with :func:`merge` combines the threads.
    """
    b, t = wp.tid()
    n = cloud.points.shape[1]
    inv_delta = 1.0 / v.delta
    # Per-thread online softmin in registers: sums relative to the running minimum m.
    # Branch-free on purpose: every point rescales the sums by exp((m_new - m) / delta)
    # (1 when the minimum stays), which costs a second exp but keeps the warp's threads
    # in lockstep; the branchy update (exp only on a new minimum) measured 86 us instead
    # of 49 us for 4096 x 1024 points on an H100 (docs/performance.md).
    m = float(RUNNING_MIN_START)
    s = float(0.0)
    g_lin = wp.vec3(0.0)
    g_rot = wp.vec3(0.0)
    count = float(0.0)
    index = float(-1.0)
    bad = float(0.0)
    cost = float(0.0)
    moving = v.obstacle_speed > 0.0
    for j in range(t, n, wp.block_dim()):
        if point_valid(cloud, b, j):
            p = cloud.points[b, j] - v.center
            bad = wp.max(bad, wp.where(all_finite(p), 0.0, 1.0))
            p = pull_in(p, v.inv_axes, v.far_radius)
            a = vessel_alpha(p, v.inv_axes_sq, v.order)
            g = vessel_grad_alpha(p, v.inv_axes_sq, v.order)
            c = wp.cross(p, g)
            count += 1.0
            step = softmin_step(m, a, inv_delta)
            index = wp.where(a < m, float(j), index)
            r = step[1]
            w = step[2]
            s = s * r + w
            g_lin = g_lin * r + w * g
            g_rot = g_rot * r + w * c
            if moving:  # uniform per launch: no divergence, nothing added when static
                cost = cost * r + w * point_motion_cost(g, v.obstacle_speed)
            m = step[0]
    if count == 0.0:
        m = float(wp.inf)
    acc = acc13(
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
        cost,
    )
    tot = wp.tile_reduce(merge, wp.tile(acc, preserve_type=True))[0]
    if t == 0:
        write_env_result(b, tot, v, qp, out, qp_out)
