"""Warp kernels of the inter-sample hold check (:mod:`pcbf_gym.cbf.intersample`).

:func:`secure_kernel` runs :meth:`HoldCheck.secure <pcbf_gym.cbf.intersample.HoldCheck.secure>`
for one environment per thread block, the whole algorithm in one launch: the pass test,
the projection (``projection_steps`` rows, each a forward-difference gradient at the
worst sub-time and an exact projection QP, ``hold_qp_kernels.rows_qp``, in registers),
the push along ``Lg h`` (its far end, then ``bisection_steps`` Illinois steps), the
retreat toward the stop command (the escape candidates, then ``bisection_steps`` steps),
the keep-u rule and the fallback. Every hold evaluation (:func:`hold_min`) visits the
``n`` sub-times; at each the block's threads stride over the cloud, moved by the inverse
of the predicted pose (:func:`pcbf_gym.robots.kinematic_kernels.hold_pose`), with the
Vessel kernel's online softmin, and one tile reduction with ``vessel_kernels.merge``
combines them.

Why one block per env for everything (rather than a fixed sequence of launches, an
evaluation kernel per ``(env, sub-time)`` and a per-env update kernel between them):
the algorithm is a chain of data-dependent choices (which segment, where the next
Illinois point lies), each a few flops on top of a pass over the cloud; one block keeps
that state in registers, needs no per-env state buffers, and is one launch instead of
two per evaluation (an env uses up to 20 evaluations with the defaults: ``2
projection_steps + 3 + bisection_steps + len(ESCAPE_STEPS)`` where no projection passes
(``+ len(ESCAPE_HEADINGS)`` among moving points),
``1 + 2 projection_steps + bisection_steps`` where one does). It relies on every thread of
the block seeing each reduced value: ``tile_reduce`` leaves its result in thread 0's
registers, and reading it with ``[0]`` (``tile_extract``) broadcasts it to all threads
of the block through shared memory (Warp's ``tile_extract`` documentation: "extract an
element from the tile and broadcast its value to all threads in the block"; on CUDA
``tile_register_t::extract`` in ``native/tile.h`` writes it to a ``__shared__`` slot
between two barriers). Every thread then makes the same decisions from the same values,
so the whole block reaches every tile operation, as it must. Tile operations inside
``@wp.func`` (:func:`cloud_h`) are what Warp's own tile tests do on CUDA. On the CPU a
block is one thread unless ``wp.config.enable_cpu_blocks`` is set; the tests run the
kernel with cooperative CPU blocks of 8 threads too, with the outputs written by the
block's last thread, which only the broadcast gives the reduced values. The cost: an
env far from everything needs no pass over its cloud where the Vessel's result at the
sample is given, one otherwise (:func:`screened`, the screen of
:mod:`pcbf_gym.cbf.hold_screen`); one near an obstacle ``n`` more for its pass test
(the points within the screen's keep radius), and a failing env's block up to 20
evaluations; the launch lasts as long as its slowest env.

Per-env masks, not branches on the host: an env that the screen passes skips the pass
test; one whose command passes writes its result after the pass test and skips the
rest; one whose push passes skips the retreat. The
kernels restate ``HoldCheck``'s numpy code line by line (same candidates, Illinois
updates, keep-u and fallback rules, boxing) in float32; the tests compare both. Public
entry point: :class:`pcbf_gym.cbf.intersample_warp.DeviceHoldCheck`; nothing here
validates input.
"""

from __future__ import annotations

import warp as wp

import pcbf_gym.cbf.hold_qp_kernels as QK
import pcbf_gym.cbf.vessel_kernels as K
from pcbf_gym.cbf.hold_qp import FD_STEP
from pcbf_gym.cbf.hold_screen_kernels import (
    ScreenParams,
    hull_top,
    keep_radius_sq,
    screen_lower,
)
from pcbf_gym.cbf.intersample import ESCAPE_HEADINGS, ESCAPE_STEPS, HOLD_STATUSES, PUSH_MAX
from pcbf_gym.robots.kinematic_kernels import HoldMotion, hold_pose, hold_step
from pcbf_gym.utils.warp_init import forward_only

forward_only(__name__)  # no kernel here is differentiated (see MODULE_OPTIONS)

__all__ = ["HoldParams", "SecureInputs", "SecureOutputs", "hold_h_kernel", "secure_kernel"]

_ESCAPES = wp.constant(wp.types.vector(len(ESCAPE_STEPS), float)(*ESCAPE_STEPS))
_N_ESCAPES = wp.constant(len(ESCAPE_STEPS))
_HEADINGS = wp.constant(wp.types.vector(len(ESCAPE_HEADINGS), float)(*ESCAPE_HEADINGS))
_N_HEADINGS = wp.constant(len(ESCAPE_HEADINGS))
_PUSH_MAX = wp.constant(PUSH_MAX)
#: Illinois steps stay this far (as a fraction of the bracket) from its ends.
_FRAC_EDGE = wp.constant(1.0e-3)
_FD_STEP = wp.constant(FD_STEP)
#: A keep radius (squared) that culls no point.
_ALL = wp.constant(float("inf"))
PASS = wp.constant(HOLD_STATUSES.index("pass"))
TIGHTENED = wp.constant(HOLD_STATUSES.index("tightened"))
FALLBACK = wp.constant(HOLD_STATUSES.index("fallback"))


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
        screen: ``HoldCheck.screen``'s constants (:func:`screened`).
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


@wp.struct
class SecureInputs:
    """Per-env inputs of :func:`secure_kernel`, each ``(B,)``.

    Attributes:
        commands: Candidate commands (vx m/s, vy m/s, wz rad/s), body frame.
        velocities: Velocities at the start of the hold (the commands where unknown).
        h0: Barrier values at the sample.
        grad: ``Lg h`` at the sample (read when ``use_grad`` is 1).
        use_grad: 1 when ``grad`` is given.
        crit_h: The Vessel's hard minimum ``h_min`` at the sample (its least growth
            value less ``beta``; read when ``use_critical`` is 1).
        crit_index: The point of that minimum (``-1``: none).
        crit_count: The cloud's valid points.
        use_critical: 1 when the three above are given (the screen then makes no pass).
    """

    commands: wp.array(dtype=wp.vec3)
    velocities: wp.array(dtype=wp.vec3)
    h0: wp.array(dtype=float)
    grad: wp.array(dtype=wp.vec3)
    use_grad: int
    crit_h: wp.array(dtype=float)
    crit_index: wp.array(dtype=wp.int32)
    crit_count: wp.array(dtype=wp.int32)
    use_critical: int


@wp.struct
class SecureOutputs:
    """Per-env outputs of :func:`secure_kernel`, each ``(B,)``.

    Attributes:
        u: Commands to apply.
        h_hold_min: ``min h`` over the hold of ``u``.
        status: Index into ``HOLD_STATUSES``.
        evaluations: Hold evaluations (one command at all sub-times) the env used.
    """

    u: wp.array(dtype=wp.vec3)
    h_hold_min: wp.array(dtype=float)
    status: wp.array(dtype=wp.int8)
    evaluations: wp.array(dtype=wp.int32)


@wp.func
def point_reach(k: int, latency: float, motion: HoldMotion, v: K.VesselParams) -> float:
    """How far a point may have moved by sub-time ``k`` (m; ``HoldCheck._point_reach``)."""
    return v.obstacle_speed * (latency + float(k) * motion.sub_dt)


@wp.func
def cloud_acc(
    cloud: K.Cloud, b: int, t: int, pose: wp.vec3, reach: float, keep2: float,
    v: K.VesselParams,
) -> K.acc13:  # fmt: skip
    """Cloud ``b`` seen from planar pose ``pose``, reduced over the block, in every thread.

    Each thread strides over the points with an online softmin of the value only, then
    one tile reduction; its ``[0]`` broadcasts the total to the block: ``[0]`` the least
    growth value (``+inf`` for an empty cloud), ``[1]`` the weight sum, ``[8]`` the
    valid points, ``[9]`` the index of the least one, ``[11]`` nonzero where a valid
    point is not finite. Every thread must call it. ``reach > 0`` (m): every point at
    its worst after moving that far (``vessel_math.growth_lower``). Points farther than
    ``sqrt(keep2)`` (m, planar, in the cloud's frame) are counted but add nothing: the
    screen's keep radius (:func:`screened`), beyond which their weights are exactly 0.
    """
    c = wp.cos(pose[2])
    s = wp.sin(pose[2])
    inv_delta = 1.0 / v.delta
    m = float(K.RUNNING_MIN_START)
    w_sum = float(0.0)
    count = float(0.0)
    index = float(-1.0)
    bad = float(0.0)
    for j in range(t, cloud.points.shape[1], wp.block_dim()):
        if K.point_valid(cloud, b, j):
            p = cloud.points[b, j]
            count += 1.0
            if p[0] * p[0] + p[1] * p[1] <= keep2:
                dx = p[0] - pose[0]
                dy = p[1] - pose[1]
                q = wp.vec3(c * dx + s * dy, c * dy - s * dx, p[2]) - v.center
                bad = wp.max(bad, wp.where(K.all_finite(q), 0.0, 1.0))
                q = K.pull_in(q, v.inv_axes, v.far_radius)
                a = K.vessel_alpha_lower(q, reach, v.inv_axes_sq, v.order)
                step = K.softmin_step(m, a, inv_delta)
                index = wp.where(a < m, float(j), index)
                w_sum = w_sum * step[1] + step[2]
                m = step[0]
            else:  # a NaN coordinate fails the test above: flagged here
                bad = wp.max(bad, wp.where(K.all_finite(p), 0.0, 1.0))
    if count == 0.0:
        m = float(wp.inf)
    acc = K.acc13(m, w_sum, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, count, index, inv_delta, bad, 0.0)
    return wp.tile_reduce(K.merge, wp.tile(acc, preserve_type=True))[0]


@wp.func
def cloud_h(
    cloud: K.Cloud, b: int, t: int, pose: wp.vec3, reach: float, keep2: float,
    v: K.VesselParams,
) -> float:  # fmt: skip
    """The Vessel ``h`` of :func:`cloud_acc`, in every thread.

    ``+inf`` for an empty cloud, NaN where a valid point is not finite. Every thread
    must call it.
    """
    tot = cloud_acc(cloud, b, t, pose, reach, keep2, v)
    value = float(wp.inf)
    if tot[11] != 0.0:
        value = wp.nan
    elif tot[0] < wp.inf:
        value = K.softmin_h(tot[0], tot[1], tot[8], v)
    return value


@wp.func
def screened(
    cloud: K.Cloud, b: int, t: int, inp: SecureInputs, u: wp.vec3, v0: wp.vec3, hp: HoldParams,
    v: K.VesselParams,
):  # fmt: skip
    """``(lower, keep2, keep2_box)``: the screen's bound and squared keep radii, m^2.

    ``lower`` bounds ``min h`` over the hold of ``u`` from ``v0`` from below. The least
    growth value, the valid points and the critical point come from the Vessel's
    result at the sample where ``inp.use_critical`` is 1, else from one pass over the
    cloud; then :func:`~pcbf_gym.cbf.hold_screen_kernels.screen_lower` and
    ``keep_radius_sq`` over the per-component hull of ``u`` and ``v0`` (the pass
    test's, as ``HoldCheck._evaluator``). ``keep2_box`` holds for every command of the
    action box (and ``u``, ``v0``, one forward-difference step beyond): the radius of
    the tightening stages, ``inf`` (no cull) without a box. ``(-inf, inf, inf)`` (no
    screen, no cull) where a point, ``u`` or ``v0`` is not finite. Every thread must
    call it.
    """
    alpha_min = float(0.0)
    count = float(0.0)
    index = int(-1)
    bad = int(0)
    if inp.use_critical != 0:
        alpha_min = inp.crit_h[b] + v.beta
        count = float(inp.crit_count[b])
        index = inp.crit_index[b]
        bad = int(wp.isnan(alpha_min))
    else:
        tot = cloud_acc(cloud, b, t, wp.vec3(0.0), 0.0, _ALL, v)
        alpha_min = tot[0]
        count = tot[8]
        index = int(tot[9])
        bad = int(tot[11] != 0.0)
    if bad != 0 or not (K.all_finite(u) and K.all_finite(v0)):
        return -float(wp.inf), _ALL, _ALL
    top = hull_top(u, v0)
    r0 = float(0.0)
    if index >= 0 and index < cloud.points.shape[1]:
        p = cloud.points[b, index]
        r0 = wp.sqrt(p[0] * p[0] + p[1] * p[1])
    keep2 = keep_radius_sq(alpha_min, r0, top, hp.screen, v)
    keep2_box = _ALL
    if hp.box.boxed != 0:
        wide = hull_top(top, hull_top(hp.box.lower, hp.box.upper)) + wp.vec3(_FD_STEP)
        keep2_box = keep_radius_sq(alpha_min, r0, wide, hp.screen, v)
    if not (keep2 >= 0.0):  # NaN: no cull
        keep2 = _ALL
    if not (keep2_box >= 0.0):
        keep2_box = _ALL
    return screen_lower(alpha_min, count, top, hp.screen, v), keep2, keep2_box


@wp.func
def nan_min(a: float, b: float) -> float:
    """``min(a, b)``, NaN if either is (as numpy's ``min``)."""
    if wp.isnan(a) or wp.isnan(b):
        return wp.nan
    return wp.min(a, b)


@wp.func
def hold_min_k(
    cloud: K.Cloud, b: int, t: int, u: wp.vec3, v0: wp.vec3, keep2: float, hp: HoldParams,
    v: K.VesselParams,
):  # fmt: skip
    """``(min_k h(t_k), its k)`` over the hold of ``u`` from ``v0``.

    ``k`` counts from 1 and is the first minimum (as ``np.argmin``); the min is NaN if
    any ``h`` is. ``keep2``: :func:`cloud_acc`'s (``_ALL``: every point).
    """
    pose = wp.vec3(0.0)
    gain = float(hp.motion.mean_gain)
    out = float(wp.inf)
    k_min = int(1)
    for k in range(1, hp.motion.n + 1):
        pose = hold_step(pose, u, v0, k, gain, hp.motion)
        gain = gain * hp.motion.decay
        value = cloud_h(cloud, b, t, pose, point_reach(k, hp.latency, hp.motion, v), keep2, v)
        if value < out:
            k_min = k
        out = nan_min(out, value)
    return out, k_min


@wp.func
def hold_min(
    cloud: K.Cloud, b: int, t: int, u: wp.vec3, v0: wp.vec3, keep2: float, hp: HoldParams,
    v: K.VesselParams,
) -> float:  # fmt: skip
    """``min_k h(t_k)`` over the hold of ``u`` from ``v0`` (``HoldCheck.hold_h(...).min(1)``)."""
    out, _k = hold_min_k(cloud, b, t, u, v0, keep2, hp, v)
    return out


@wp.func
def project(
    cloud: K.Cloud,
    b: int,
    t: int,
    u: wp.vec3,
    h_u: float,
    k_u: int,
    v0: wp.vec3,
    bound: float,
    keep2: float,
    hp: HoldParams,
    v: K.VesselParams,
):
    """``hold_qp.project_hold`` of one env: ``(command, its min h, passed, evaluations)``.

    ``h_u``, ``k_u``: the min of ``h`` over the hold of ``u`` and its sub-time; ``keep2``:
    :func:`screened`'s ``keep2_box``.
    """
    a = QK.Rows()
    rhs = QK.RowsRhs()
    x = u
    h_x = h_u
    k_x = k_u
    chosen = u
    best = h_u
    can = int(0)
    todo = int(1)
    evals = int(0)
    for i in range(hp.projection_steps):
        if todo != 0 and not wp.isfinite(h_x):
            todo = 0
        if todo != 0:
            jac = wp.vec3(0.0)
            for d in range(3):
                e = wp.vec3(0.0)
                e[d] = _FD_STEP
                pose = hold_pose(x + e, v0, k_x, hp.motion)
                reach = point_reach(k_x, hp.latency, hp.motion, v)
                jac[d] = (cloud_h(cloud, b, t, pose, reach, keep2, v) - h_x) / _FD_STEP
            # the row jac . u >= bound + slack - h_x + jac . x, in z = W^(1/2) u, unit
            az = wp.cw_div(jac, hp.box.sqrt_w)
            norm = wp.length(az)
            scale = wp.where(norm > 0.0, 1.0 / norm, 0.0)
            a[i] = az * scale
            rhs[i] = (bound + hp.projection_slack - h_x + wp.dot(jac, x)) * scale
            cand, feasible = QK.rows_qp(u, a, rhs, i + 1, hp.box)
            h_c, k_c = hold_min_k(cloud, b, t, cand, v0, keep2, hp, v)
            evals += 2
            if feasible != 0 and h_c >= bound:
                chosen = cand
                best = h_c
                can = 1
                todo = 0
            elif feasible == 0:
                todo = 0
            else:
                x = cand
                h_x = h_c
                k_x = k_c
    return chosen, best, can, evals


@wp.func
def unit(g: wp.vec3) -> wp.vec3:
    """``g / |g|``, 0 for a zero ``g`` (``intersample._unit``)."""
    n = wp.length(g)
    if n > 0.0:
        return g / n
    return wp.vec3(0.0)


@wp.func
def bisect(
    cloud: K.Cloud,
    b: int,
    t: int,
    start: wp.vec3,
    h_start: float,
    end: wp.vec3,
    h_end: float,
    v0: wp.vec3,
    bound: float,
    keep2: float,
    hp: HoldParams,
    v: K.VesselParams,
):
    """The point nearest ``end`` on ``start -> end`` found to pass (``hold_qp.bisect_segment``).

    ``h_start``/``h_end``: the ends' ``min h`` (``start`` already evaluated). Returns
    ``(command, its min h, passed (1/0), evaluations)``; where ``start`` fails, no step
    is taken and ``start`` comes back.
    """
    best = float(h_start)
    can = int(0)
    evals = int(0)
    lo = float(0.0)
    if best >= bound:
        can = 1
        hi = float(1.0)
        f_hi = float(h_end - bound)
        f_lo = float(best - bound)
        last = int(0)  # +1: lo moved last, -1: hi moved last
        for _ in range(hp.steps):
            drop = f_lo - f_hi
            frac = float(0.5)
            if drop > 0.0:
                frac = f_lo / drop
            mid = lo + (hi - lo) * wp.clamp(frac, _FRAC_EDGE, 1.0 - _FRAC_EDGE)
            h_mid = hold_min(cloud, b, t, start + mid * (end - start), v0, keep2, hp, v)
            evals += 1
            if h_mid >= bound:
                if last == 1:
                    f_hi = f_hi * 0.5
                lo = mid
                best = h_mid
                f_lo = h_mid - bound
                last = 1
            else:
                if last == -1:
                    f_lo = f_lo * 0.5
                hi = mid
                f_hi = h_mid - bound
                last = -1
    return start + lo * (end - start), best, can, evals


@wp.func
def better(
    cloud: K.Cloud,
    b: int,
    t: int,
    cand: wp.vec3,
    base: wp.vec3,
    h_base: float,
    v0: wp.vec3,
    keep2: float,
    hp: HoldParams,
    v: K.VesselParams,
):
    """``cand`` and its min ``h`` where it dips less than ``base`` (np.argmax: NaN wins)."""
    h_cand = hold_min(cloud, b, t, cand, v0, keep2, hp, v)
    if not wp.isnan(h_base) and (wp.isnan(h_cand) or h_cand > h_base):
        return cand, h_cand
    return base, h_base


@wp.func
def tighten(
    cloud: K.Cloud,
    b: int,
    t: int,
    u: wp.vec3,
    h_u: float,
    k_u: int,
    v0: wp.vec3,
    bound: float,
    g: wp.vec3,
    use_grad: int,
    keep2: float,
    hp: HoldParams,
    v: K.VesselParams,
):
    """The stages of a failing ``u`` (``HoldCheck.secure`` after the pass test).

    ``g``: the unit ``Lg h`` (read where ``use_grad`` is 1); ``keep2``: the keep radius
    of every command these stages try (:func:`screened`'s ``keep2_box``). Returns
    ``(command, its min h, status, evaluations)``.
    """
    chosen = u
    best = h_u
    evals = int(0)
    can = int(0)
    if hp.projection_steps > 0:
        chosen, best, can, n = project(cloud, b, t, u, h_u, k_u, v0, bound, keep2, hp, v)
        evals += n
        if can != 0:  # toward u while bound + slack holds (HoldCheck._project)
            aim = bound + hp.projection_slack
            r_u, r_h, r_ok, n = bisect(cloud, b, t, chosen, best, u, h_u, v0, aim, keep2, hp, v)
            evals += n
            if r_ok != 0:
                chosen = r_u
                best = r_h
    if use_grad != 0 and can == 0:
        far = QK.boxed(u + _PUSH_MAX * g, hp.box)
        h_far = hold_min(cloud, b, t, far, v0, keep2, hp, v)
        chosen, best, can, n = bisect(cloud, b, t, far, h_far, u, h_u, v0, bound, keep2, hp, v)
        evals += 1 + n
    if can == 0:
        stop = QK.boxed(hp.stop_gain * v0, hp.box)
        base = wp.vec3(stop)
        h_base = float(hold_min(cloud, b, t, base, v0, keep2, hp, v))
        evals += 1
        if use_grad != 0:  # the best escape (np.argmax: the first max, or NaN)
            for i in range(_N_ESCAPES):
                cand = QK.boxed(stop + _ESCAPES[i] * g, hp.box)
                base, h_base = better(cloud, b, t, cand, base, h_base, v0, keep2, hp, v)
                evals += 1
        if v.obstacle_speed > 0.0:  # moving points: the planar escapes too
            for i in range(_N_HEADINGS):
                a = _HEADINGS[i]
                cand = QK.boxed(stop + _PUSH_MAX * wp.vec3(wp.cos(a), wp.sin(a), 0.0), hp.box)
                base, h_base = better(cloud, b, t, cand, base, h_base, v0, keep2, hp, v)
                evals += 1
        chosen, best, can, n = bisect(cloud, b, t, base, h_base, u, h_u, v0, bound, keep2, hp, v)
        evals += n
        if can == 0 and h_u > best:  # keep u where it dips less than the base
            chosen = u
            best = h_u
    status = wp.where(can != 0, TIGHTENED, FALLBACK)
    if not (K.all_finite(u) and K.all_finite(chosen)):  # a bad value is flagged
        status = FALLBACK
        if not K.all_finite(chosen):  # never NaN out: the boxed zero command
            chosen = QK.boxed(wp.vec3(0.0), hp.box)
    return chosen, best, status, evals


@wp.kernel
def secure_kernel(
    cloud: K.Cloud, inp: SecureInputs, hp: HoldParams, v: K.VesselParams, out: SecureOutputs
):
    """``HoldCheck.secure`` of env ``b``: one block, every thread in lockstep.

    An env whose screen (:func:`screened`) clears the bound passes with that bound as its
    ``min h`` and no evaluation, as a numpy-Vessel ``HoldCheck`` does.
    """
    b, t = wp.tid()
    u = inp.commands[b]
    v0 = inp.velocities[b]
    h0 = inp.h0[b]
    bound = wp.where(wp.isnan(h0), h0, wp.min(h0, hp.margin))  # np.minimum keeps NaN
    chosen = u
    best, keep2, keep2_box = screened(cloud, b, t, inp, u, v0, hp, v)
    status = PASS
    evals = int(0)
    if not (best >= bound):  # the pass test, on the points within the keep radius
        h_u, k_u = hold_min_k(cloud, b, t, u, v0, keep2, hp, v)
        evals = 1
        best = h_u
        if not (h_u >= bound):
            g = wp.vec3(0.0)
            if inp.use_grad != 0:
                g = unit(inp.grad[b])
            chosen, best, status, n = tighten(
                cloud, b, t, u, h_u, k_u, v0, bound, g, inp.use_grad, keep2_box, hp, v
            )
            evals += n
    # The block's last thread writes: tile_reduce leaves its result in thread 0 alone, so
    # this (with CPU blocks in the tests) checks that every thread saw the broadcast.
    if t == wp.block_dim() - 1:
        out.u[b] = chosen
        out.h_hold_min[b] = best
        out.status[b] = wp.int8(status)
        out.evaluations[b] = wp.int32(evals)


@wp.kernel
def hold_h_kernel(
    cloud: K.Cloud,
    commands: wp.array(dtype=wp.vec3),
    velocities: wp.array(dtype=wp.vec3),
    motion: HoldMotion,
    latency: float,
    v: K.VesselParams,
    h: wp.array2d(dtype=float),
):
    """``h[b, k]``: the Vessel of cloud ``b`` at sub-time ``k + 1`` of its command's hold.

    One block per ``(b, k)`` (:func:`cloud_h` at :func:`hold_pose`).
    """
    r, t = wp.tid()
    b = r // motion.n
    k = r - b * motion.n
    pose = hold_pose(commands[b], velocities[b], k + 1, motion)
    value = cloud_h(cloud, b, t, pose, point_reach(k + 1, latency, motion, v), _ALL, v)
    if t == wp.block_dim() - 1:  # the last thread: see secure_kernel
        h[b, k] = value
