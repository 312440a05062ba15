"""The hold check's evaluations on the device: ``min h`` over a command's hold.

A failing env's block evaluates its cloud dozens of times one pass after another (the
pass test, then :mod:`~pcbf_gym.cbf.hold_tighten_kernels`' stages), and the launch lasts
as long as that block. Only the points within the keep radius of the whole action box
(``intersample_kernels.screened``) can change any of those values, so the block first
copies them to its row of a scratch array (:func:`gather_near`, one pass over the
cloud) and every evaluation then strides over that short list alone: the points of
the obstacles near the robot, not the whole scan (a 1,024-ray scan is eight loads per
thread of a 128-thread block), each from memory just written. A hold's evaluation
(:func:`hold_min_k`) takes all :data:`CHUNK` sub-times of a pass at once
(:func:`chunk_h`): each point is loaded once for all its poses, and one block reduction
serves them all, where one per sub-time made a failing env's sequence of reductions
the launch's length. The count of valid
points the softmin divides by stays the whole cloud's. Points the gather leaves out
add an exact 0 to every weight sum, so the values equal those of a pass over the
whole cloud up to float32 rounding. Nothing here validates input.
"""

from __future__ import annotations

import warp as wp

import pcbf_gym.cbf.hold_qp_kernels as QK
import pcbf_gym.cbf.vessel_kernels as K
from pcbf_gym.cbf.hold_qp import FD_STEP
from pcbf_gym.cbf.hold_screen_kernels import ScreenParams
from pcbf_gym.robots.kinematic_kernels import HoldMotion, hold_pose, hold_step

__all__ = ["FD", "HoldParams", "gather_near", "hold_min", "hold_min_k", "nudged_h",
           "point_alpha", "point_reach"]  # fmt: skip

#: ``hold_qp.FD_STEP`` for the kernels: a projection row's forward-difference step.
FD = wp.constant(FD_STEP)

#: Sub-times one pass of :func:`hold_min_k` evaluates together (a longer hold takes
#: more passes): each point is loaded once for all of them, and one block reduction
#: serves them all instead of one each.
CHUNK = 10
_CHUNK = wp.constant(CHUNK)
#: Per sub-time of a chunk its least growth value (slots ``0 .. CHUNK-1``) and weight
#: sum (``CHUNK .. 2 CHUNK-1``), then ``1 / delta`` and the non-finite flag.
acc_chunk = wp.types.vector(length=2 * CHUNK + 2, dtype=wp.float32)
chunk_vec = wp.types.vector(length=CHUNK, dtype=wp.float32)


@wp.struct
class HoldParams:
    """The check's parameters (``HoldCheck``'s attributes).

    Attributes:
        motion: Sub-times and lag of the hold.
        margin: ``h`` kept over the hold.
        steps: Illinois steps per segment.
        stop_gain: The stop command is ``stop_gain * v0`` (boxed).
        box: The action box and the projection's metric.
        projection_steps: Projection steps (``HoldCheck.projection_steps``).
        projection_slack: How far above the bound the rows aim.
        latency: ``HoldCheck.scan_latency``, s (moving points: see :func:`point_reach`).
        screen: ``HoldCheck.screen``'s constants (``intersample_kernels.screened``).
    """

    motion: HoldMotion
    margin: float
    steps: int
    stop_gain: float
    box: QK.QPBox
    projection_steps: int
    projection_slack: float
    latency: float
    screen: ScreenParams


@wp.func
def point_reach(k: int, latency: float, motion: HoldMotion, v: K.VesselParams) -> float:
    """How far a point may have moved by sub-time ``k`` (m; ``HoldCheck._point_reach``)."""
    return v.obstacle_speed * (latency + float(k) * motion.sub_dt)


@wp.func
def point_alpha(p: wp.vec3, pose: wp.vec3, c: float, s: float, reach: float,
                v: K.VesselParams):  # fmt: skip
    """``(alpha, bad)``: the growth value of body-frame point ``p`` seen from ``pose``.

    ``(c, s)``: cos and sin of ``pose[2]``; ``reach`` (m): the point at its worst after
    moving that far; ``bad``: 1.0 where the moved point is not finite.
    """
    dx = p[0] - pose[0]
    dy = p[1] - pose[1]
    q = wp.vec3(c * dx + s * dy, c * dy - s * dx, p[2]) - v.center
    bad = wp.where(K.all_finite(q), 0.0, 1.0)
    q = K.pull_in(q, v.inv_axes, v.far_radius)
    return K.vessel_alpha_lower(q, reach, v.inv_axes_sq, v.order), bad


@wp.func
def merge_softmin(mx: float, wx: float, my: float, wy: float, inv_delta: float) -> wp.vec2:
    """Two partial softmins ``(least value, weight sum relative to it)`` as one.

    ``vessel_kernels.merge``'s slots 0 and 1: the sum with the larger minimum is
    rescaled by ``exp(-(m_hi - m_lo) / delta)`` (0 when it holds no point).
    """
    lo_m, lo_w, hi_m, hi_w = mx, wx, my, wy
    if my < mx:
        lo_m, lo_w, hi_m, hi_w = my, wy, mx, wx
    r = float(0.0)
    if hi_m < wp.inf:
        r = wp.exp((lo_m - hi_m) * inv_delta)
    return wp.vec2(lo_m, lo_w + r * hi_w)


@wp.func
def merge_chunk(x: acc_chunk, y: acc_chunk) -> acc_chunk:
    """:func:`merge_softmin` of every sub-time of two :data:`acc_chunk` accumulators."""
    out = x
    for k in range(_CHUNK):
        both = merge_softmin(x[k], x[_CHUNK + k], y[k], y[_CHUNK + k], x[2 * _CHUNK])
        out[k] = both[0]
        out[_CHUNK + k] = both[1]
    out[2 * _CHUNK + 1] = wp.max(x[2 * _CHUNK + 1], y[2 * _CHUNK + 1])
    return out


@wp.func
def is_near(p: wp.vec3, keep2: float) -> bool:
    """Whether :func:`gather_near` copies ``p``: within ``sqrt(keep2)`` (m), or not finite."""
    return not (p[0] * p[0] + p[1] * p[1] > keep2) or not K.all_finite(p)


@wp.func
def gather_near(cloud: K.Cloud, b: int, t: int, keep2: float,
                near: wp.array2d(dtype=wp.vec3)) -> wp.vec2i:  # fmt: skip
    """Copy cloud ``b``'s valid points within ``sqrt(keep2)`` (m, planar) to ``near[b]``.

    Returns ``(copied, valid)`` in every thread. Points with a non-finite coordinate are
    copied too, so that an evaluation flags them. Every thread must call it; the block
    reduction at the end also orders the copies before any thread reads them.
    """
    mine = int(0)
    for j in range(t, cloud.points.shape[1], wp.block_dim()):
        if K.point_valid(cloud, b, j) and is_near(cloud.points[b, j], keep2):
            mine += 1
    start = wp.untile(wp.tile_scan_exclusive(wp.tile(mine)))
    valid = int(0)
    for j in range(t, cloud.points.shape[1], wp.block_dim()):
        if K.point_valid(cloud, b, j):
            valid += 1
            p = cloud.points[b, j]
            if is_near(p, keep2):
                near[b, start] = p
                start += 1
    return wp.tile_reduce(wp.add, wp.tile(wp.vec2i(mine, valid), preserve_type=True))[0]


@wp.func
def nan_min(a: float, b: float) -> float:
    """``min(a, b)``, NaN if either is (as numpy's ``min``)."""
    if wp.isnan(a) or wp.isnan(b):
        return wp.nan
    return wp.min(a, b)


@wp.func
def chunk_h(
    near: wp.array2d(dtype=wp.vec3), b: int, t: int, span: wp.vec2i, px: chunk_vec,
    py: chunk_vec, yaw: chunk_vec, reach: chunk_vec, count: int, v: K.VesselParams,
) -> chunk_vec:  # fmt: skip
    """The Vessel ``h`` from each of ``count <= CHUNK`` poses in one pass, in every thread.

    ``(px, py, yaw)[k]``: pose ``k`` (m, m, rad); ``reach[k]``: how far a point may have
    moved by then (m). ``span``: :func:`gather_near`'s ``(copied, valid)``. ``+inf``
    for an empty cloud, NaN where a copied point is not finite. Every thread must call
    it.
    """
    inv_delta = 1.0 / v.delta
    acc = acc_chunk()
    for k in range(_CHUNK):
        acc[k] = K.RUNNING_MIN_START
    acc[2 * _CHUNK] = inv_delta
    for j in range(t, span[0], wp.block_dim()):
        p = near[b, j]
        for k in range(count):
            pose = wp.vec3(px[k], py[k], yaw[k])
            a, flag = point_alpha(p, pose, wp.cos(yaw[k]), wp.sin(yaw[k]), reach[k], v)
            acc[2 * _CHUNK + 1] = wp.max(acc[2 * _CHUNK + 1], flag)
            step = K.softmin_step(acc[k], a, inv_delta)
            acc[_CHUNK + k] = acc[_CHUNK + k] * step[1] + step[2]
            acc[k] = step[0]
    tot = wp.tile_reduce(merge_chunk, wp.tile(acc, preserve_type=True))[0]
    out = chunk_vec()
    for k in range(count):
        value = float(wp.inf)
        if tot[2 * _CHUNK + 1] != 0.0:
            value = wp.nan
        elif span[1] > 0:
            value = K.softmin_h(tot[k], tot[_CHUNK + k], float(span[1]), v)
        out[k] = value
    return out


@wp.func
def hold_min_k(
    near: wp.array2d(dtype=wp.vec3), b: int, t: int, span: wp.vec2i, u: wp.vec3, v0: wp.vec3,
    hp: HoldParams, v: K.VesselParams,
):  # fmt: skip
    """``(min_k h(t_k), its k)`` over the hold of ``u`` from ``v0`` (:func:`chunk_h`).

    ``k`` counts from 1 and is the first minimum (as ``np.argmin``); the min is NaN if
    any ``h`` is.
    """
    pose = wp.vec3(0.0)
    gain = float(hp.motion.mean_gain)
    out = float(wp.inf)
    k_min = int(1)
    for first in range(1, hp.motion.n + 1, _CHUNK):
        count = wp.min(_CHUNK, hp.motion.n + 1 - first)
        px = chunk_vec()
        py = chunk_vec()
        yaw = chunk_vec()
        reach = chunk_vec()
        for i in range(count):
            pose = hold_step(pose, u, v0, first + i, gain, hp.motion)
            gain = gain * hp.motion.decay
            px[i] = pose[0]
            py[i] = pose[1]
            yaw[i] = pose[2]
            reach[i] = point_reach(first + i, hp.latency, hp.motion, v)
        h = chunk_h(near, b, t, span, px, py, yaw, reach, count, v)
        for i in range(count):
            if h[i] < out:
                k_min = first + i
            out = nan_min(out, h[i])
    return out, k_min


@wp.func
def nudged_h(
    near: wp.array2d(dtype=wp.vec3), b: int, t: int, span: wp.vec2i, x: wp.vec3, v0: wp.vec3,
    k: int, hp: HoldParams, v: K.VesselParams,
) -> wp.vec3:  # fmt: skip
    """``h`` at sub-time ``k`` of the holds of ``x + FD e_d`` (``d = 0, 1, 2``), one pass.

    The forward differences of a projection row; every thread must call it.
    """
    px = chunk_vec()
    py = chunk_vec()
    yaw = chunk_vec()
    reach = chunk_vec()
    r = point_reach(k, hp.latency, hp.motion, v)
    for d in range(3):
        e = wp.vec3(0.0)
        e[d] = FD
        pose = hold_pose(x + e, v0, k, hp.motion)
        px[d] = pose[0]
        py[d] = pose[1]
        yaw[d] = pose[2]
        reach[d] = r
    h = chunk_h(near, b, t, span, px, py, yaw, reach, 3, v)
    return wp.vec3(h[0], h[1], h[2])


@wp.func
def hold_min(
    near: wp.array2d(dtype=wp.vec3), b: int, t: int, span: wp.vec2i, u: wp.vec3, v0: wp.vec3,
    hp: HoldParams, v: K.VesselParams,
) -> float:  # fmt: skip
    """``min_k h(t_k)`` over the hold of ``u`` from ``v0`` (``HoldCheck.hold_h(...).min(1)``)."""
    out, _k = hold_min_k(near, b, t, span, u, v0, hp, v)
    return out
