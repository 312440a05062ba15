"""The hold check's evaluations on the device: ``min h`` over a command's hold.

A failing env's block evaluates its cloud dozens of times one pass after another (the
pass test, then :mod:`~pcbf_gym.cbf.hold_tighten_kernels`' stages), and the launch lasts
as long as that block. Only the points within the keep radius of the whole action box
(``intersample_kernels.screened``) can change any of those values, so the block first
copies them to its row of a scratch array (:func:`gather_near`, one pass over the
cloud) and every evaluation then strides over that short list alone (:func:`near_h`):
near an obstacle a few hundred points of a 1,024-ray scan, one or two loads per thread
instead of eight, each from memory just written. The count of valid points the softmin
divides by stays the whole cloud's. Points the gather leaves out add an exact 0 to every
weight sum, so the values equal those of a pass over the whole cloud up to float32
rounding. Nothing here validates input.
"""

from __future__ import annotations

import warp as wp

import pcbf_gym.cbf.hold_qp_kernels as QK
import pcbf_gym.cbf.vessel_kernels as K
from pcbf_gym.cbf.hold_screen_kernels import ScreenParams
from pcbf_gym.robots.kinematic_kernels import HoldMotion, hold_step

__all__ = ["HoldParams", "gather_near", "hold_min", "hold_min_k", "near_h", "point_alpha",
           "point_reach"]  # fmt: skip

#: ``(least growth value, weight sum relative to it, 1 / delta, non-finite flag)``.
acc4 = wp.types.vector(length=4, dtype=wp.float32)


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
def merge4(x: acc4, y: acc4) -> acc4:
    """Combine two :data:`acc4` accumulators (``vessel_kernels.merge``'s slots 0, 1, 10, 11)."""
    lo = x
    hi = y
    if y[0] < x[0]:
        lo = y
        hi = x
    r = float(0.0)
    if hi[0] < wp.inf:
        r = wp.exp((lo[0] - hi[0]) * lo[2])
    return acc4(lo[0], lo[1] + r * hi[1], lo[2], wp.max(lo[3], hi[3]))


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
        if K.point_valid(cloud, b, j):
            p = cloud.points[b, j]
            if not (p[0] * p[0] + p[1] * p[1] > keep2) or not K.all_finite(p):
                mine += 1
    start = wp.untile(wp.tile_scan_exclusive(wp.tile(mine)))
    valid = int(0)
    for j in range(t, cloud.points.shape[1], wp.block_dim()):
        if K.point_valid(cloud, b, j):
            valid += 1
            p = cloud.points[b, j]
            if not (p[0] * p[0] + p[1] * p[1] > keep2) or not K.all_finite(p):
                near[b, start] = p
                start += 1
    return wp.tile_reduce(wp.add, wp.tile(wp.vec2i(mine, valid), preserve_type=True))[0]


@wp.func
def near_h(near: wp.array2d(dtype=wp.vec3), b: int, t: int, span: wp.vec2i, pose: wp.vec3,
           reach: float, v: K.VesselParams) -> float:  # fmt: skip
    """The Vessel ``h`` from ``pose`` of :func:`gather_near`'s points, in every thread.

    ``span``: :func:`gather_near`'s ``(copied, valid)``. ``+inf`` for an empty cloud,
    NaN where a copied point is not finite. Every thread must call it.
    """
    c = wp.cos(pose[2])
    s = wp.sin(pose[2])
    inv_delta = 1.0 / v.delta
    m = float(K.RUNNING_MIN_START)
    w_sum = float(0.0)
    bad = float(0.0)
    for j in range(t, span[0], wp.block_dim()):
        a, flag = point_alpha(near[b, j], pose, c, s, reach, v)
        bad = wp.max(bad, flag)
        step = K.softmin_step(m, a, inv_delta)
        w_sum = w_sum * step[1] + step[2]
        m = step[0]
    tot = wp.tile_reduce(merge4, wp.tile(acc4(m, w_sum, inv_delta, bad), preserve_type=True))[0]
    value = float(wp.inf)
    if tot[3] != 0.0:
        value = wp.nan
    elif span[1] > 0:
        value = K.softmin_h(tot[0], tot[1], float(span[1]), v)
    return value


@wp.func
def nan_min(a: float, b: float) -> float:
    """``min(a, b)``, NaN if either is (as numpy's ``min``)."""
    if wp.isnan(a) or wp.isnan(b):
        return wp.nan
    return wp.min(a, b)


@wp.func
def hold_min_k(
    near: wp.array2d(dtype=wp.vec3), b: int, t: int, span: wp.vec2i, u: wp.vec3, v0: wp.vec3,
    hp: HoldParams, v: K.VesselParams,
):  # fmt: skip
    """``(min_k h(t_k), its k)`` over the hold of ``u`` from ``v0`` (:func:`near_h`).

    ``k`` counts from 1 and is the first minimum (as ``np.argmin``); the min is NaN if
    any ``h`` is.
    """
    pose = wp.vec3(0.0)
    gain = float(hp.motion.mean_gain)
    out = float(wp.inf)
    k_min = int(1)
    for k in range(1, hp.motion.n + 1):
        pose = hold_step(pose, u, v0, k, gain, hp.motion)
        gain = gain * hp.motion.decay
        value = near_h(near, b, t, span, pose, point_reach(k, hp.latency, hp.motion, v), v)
        if value < out:
            k_min = k
        out = nan_min(out, value)
    return out, k_min


@wp.func
def hold_min(
    near: wp.array2d(dtype=wp.vec3), b: int, t: int, span: wp.vec2i, u: wp.vec3, v0: wp.vec3,
    hp: HoldParams, v: K.VesselParams,
) -> float:  # fmt: skip
    """``min_k h(t_k)`` over the hold of ``u`` from ``v0`` (``HoldCheck.hold_h(...).min(1)``)."""
    out, _k = hold_min_k(near, b, t, span, u, v0, hp, v)
    return out
