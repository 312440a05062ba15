"""Warp kernels of Mariner, the needle preview planner (CPU and CUDA).

The per-pair function :func:`needle_pair_scale` restates
:mod:`pcbf_gym.planning.mariner_math` (scaled form, float32); the tests check that
both agree. :data:`needle_scales_tiled_kernel` is the paper's 2-D (needle x point)
formulation: one thread block per ``(env, needle)``, its threads striding over the
env's points, a ``tile_min`` combining them (on CPU, Warp runs a block as one thread).

The dense formulation evaluates all ``n N`` pairs. :data:`window_scales_kernel` is the
point-major alternative of :mod:`mariner_math`'s fast path: one thread per
``(env, point)`` visits only the needles within the point's angular window
(``|phi - theta| < asin(min(1, w^(1/d) / r))``, about 5 of 100 needles beyond 0.8 m) and
lowers their scales with ``atomic_min``; it needs the scales preset to ``s_max``
(:data:`window_init_kernel`). ``scripts/bench_planner.py --warp-kernel`` compares them.

The scale kernels take a per-env ``due`` mask (``use_due = 0``: every env): the rows
not due keep their scales and do no work, so a batch replans only the envs whose turn it
is.

:data:`choose_kernel` then forms tips and validity and picks each env's subgoal.

:data:`subgoal_kernel` is the single-cloud update of ``MarinerSubgoal`` in one launch
(window scales, the wrapper's candidates and its committed choice), for the CPU, where
a launch costs more than the kernel. Its choice, :func:`commit_index`, is also the
batched update's (:mod:`pcbf_gym.planning.mariner_batch_kernels`).

Public entry points are the typed wrappers in :mod:`pcbf_gym.planning.mariner`;
nothing here validates input.
"""

from __future__ import annotations

import warp as wp

from pcbf_gym.cbf.vessel_kernels import Cloud, int_pow, point_valid
from pcbf_gym.planning.mariner_types import (
    STATUS_NO_VALID_NEEDLE,
    STATUS_NONFINITE_POINT,
    STATUS_NONFINITE_TARGET,
    STATUS_OK,
)
from pcbf_gym.utils.warp_init import forward_only

forward_only(__name__)  # no kernel here is differentiated (see MODULE_OPTIONS)


@wp.func
def int_root(x: float, order: int) -> float:
    """``x^(1/d)`` for ``x > 0`` (square roots for ``d`` = 2 and 4)."""
    if order == 1:
        return x
    if order == 2:
        return wp.sqrt(x)
    if order == 4:
        return wp.sqrt(wp.sqrt(x))
    return wp.pow(x, 1.0 / float(order))


@wp.func
def point_weight(z: float, b: float, c: float, order: int) -> float:
    """``w = b^d (1 - |z/c|^d)`` (``mariner_math.point_weights``); ``w <= 0``: out of band."""
    return int_pow(b, order) * (1.0 - int_pow(wp.abs(z) / c, order))


@wp.func
def pair_inflate(xp: float, yp: float, kappa: float, half_width: float, reach: float) -> wp.vec2:
    """``(x' - rho, max(0, |y'| - rho))``, ``rho = kappa s_e`` (``mariner_motion.pair_inflate``).

    ``s_e``: where the robot can first meet the point (``mariner_motion.meeting_distance``);
    a point met only at or beyond ``reach`` (or never) is left where it is.
    """
    ay = wp.abs(yp)
    if xp <= 0.0:
        return wp.vec2(xp, ay)
    ye = wp.max(ay - half_width, 0.0)
    disc = (kappa * xp) * (kappa * xp) - (1.0 - kappa * kappa) * ye * ye
    if disc < 0.0:
        return wp.vec2(xp, ay)
    s = (xp * xp + ye * ye) / (xp + wp.sqrt(disc))
    if s >= reach:
        return wp.vec2(xp, ay)
    rho = kappa * s
    return wp.vec2(xp - rho, wp.max(ay - rho, 0.0))


@wp.func
def window_sine(half_width: float, r: float, kappa: float, reach: float) -> float:
    """Bound on ``|sin(phi - theta)|`` of a point's needles (``mariner_motion.window_sine``)."""
    if kappa == 0.0:
        return half_width / r
    return wp.min(half_width / r + kappa / (1.0 - kappa), (half_width + kappa * reach) / r)


@wp.func
def pair_scale(
    xp_in: float,
    yp_in: float,
    w: float,
    half_width: float,
    a: float,
    b: float,
    order: int,
    s_best: float,
    kappa: float,
    reach: float,
):
    """``min(s_best, s_ij)`` from a pair's needle-frame ``x'``, ``y'`` and its point's ``w``.

    The scaled form of ``mariner_math``: ``mu = w - |y'|^d = b^d m^d`` and
    ``s_ij = x' b / (a (b + mu^(1/d)))`` where ``x' > 0`` and ``mu > 0``. Since
    ``m <= 1``, ``s_ij >= x' / (2 a)``, so ``x' >= 2 a s_best`` is skipped first. With
    ``kappa > 0`` the pair is first moved as its point may move (:func:`pair_inflate`;
    ``half_width = w^(1/d)``, computed once per point by the caller; ``reach = 2 a s_max``).
    """
    xp = xp_in
    yp = yp_in
    if kappa > 0.0 and w > 0.0:
        q = pair_inflate(xp_in, yp_in, kappa, half_width, reach)
        xp = q[0]
        yp = q[1]
    if xp <= 0.0 or xp >= 2.0 * a * s_best:
        return s_best
    mu = w - int_pow(wp.abs(yp), order)
    if mu <= 0.0:
        return s_best
    return wp.min(s_best, xp * b / (a * (b + int_root(mu, order))))


@wp.func
def needle_pair_scale(
    p: wp.vec3,
    u: wp.vec2,
    a: float,
    b: float,
    c: float,
    order: int,
    s_best: float,
    kappa: float,
    reach: float,
) -> float:
    """``min(s_best, s_ij)`` for body-frame point ``p`` and the needle along ``u = (cos, sin)``."""
    xp = u[0] * p[0] + u[1] * p[1]
    yp = u[0] * p[1] - u[1] * p[0]
    w = point_weight(p[2], b, c, order)
    hw = float(0.0)
    if kappa > 0.0 and w > 0.0:
        hw = int_root(w, order)
    return pair_scale(xp, yp, w, hw, a, b, order, s_best, kappa, reach)


@wp.func
def point_is_finite(p: wp.vec3) -> int:
    """1 if all coordinates are finite."""
    if wp.isfinite(p[0]) and wp.isfinite(p[1]) and wp.isfinite(p[2]):
        return 1
    return 0


@wp.func
def row_due(due: wp.array(dtype=wp.uint8), use_due: int, e: int) -> bool:
    """Whether env ``e`` is planned for in this launch (every env when ``use_due == 0``)."""
    if use_due == 0:
        return True
    return due[e] != wp.uint8(0)


@wp.kernel
def needle_scales_tiled_kernel(
    cloud: Cloud,
    due: wp.array(dtype=wp.uint8),
    use_due: int,
    dirs: wp.array(dtype=wp.vec2),
    a: float,
    b: float,
    c: float,
    order: int,
    s_max: float,
    kappa: float,
    scales_out: wp.array2d(dtype=float),
    bad_out: wp.array(dtype=int),
):
    """Scale of needle ``i`` in env ``e``: a block's threads stride over the points.

    A block of an env not due skips the points and writes nothing (it still reaches the
    block-wide ``tile_min``, which every thread of a block must).
    """
    e, i, t = wp.tid()
    u = dirs[i]
    s = s_max
    bad = int(0)
    active = row_due(due, use_due, e)
    count = int(0)
    if active:
        count = cloud.points.shape[1]
    for j in range(t, count, wp.block_dim()):
        if point_valid(cloud, e, j):
            p = cloud.points[e, j]
            if i == 0:
                if point_is_finite(p) == 0:
                    bad = 1
            s = needle_pair_scale(p, u, a, b, c, order, s, kappa, 2.0 * a * s_max)
    s_min_all = wp.tile_min(wp.tile(s))[0]
    bad_any = wp.tile_max(wp.tile(bad))[0]
    if t == 0 and active:
        scales_out[e, i] = s_min_all
        if i == 0:
            bad_out[e] = bad_any


@wp.kernel
def window_init_kernel(
    s_max: float,
    due: wp.array(dtype=wp.uint8),
    use_due: int,
    scales_out: wp.array2d(dtype=float),
    bad_out: wp.array(dtype=int),
):
    """Preset the due envs' scales to ``s_max`` and clear their non-finite flags."""
    e, i = wp.tid()
    if not row_due(due, use_due, e):
        return
    scales_out[e, i] = s_max
    if i == 0:
        bad_out[e] = 0


#: Largest error (rad) of :func:`fast_atan2`, with room for float32 rounding.
FAST_ATAN2_TOL = wp.constant(5e-4)


@wp.func
def fast_atan2(y: float, x: float) -> float:
    """``atan2(y, x)`` within 2e-4 rad (odd 7th-degree polynomial on ``[0, 1]``).

    The angular window only selects candidate needles (the exact pair test decides),
    so it may be approximate as long as the window is widened by the error bound.
    """
    ax = wp.abs(x)
    ay = wp.abs(y)
    hi = wp.max(ax, ay)
    if hi == 0.0:
        return 0.0
    q = wp.min(ax, ay) / hi
    q2 = q * q
    r = ((-0.0464964749 * q2 + 0.15931422) * q2 - 0.327622764) * q2 * q + q
    if ay > ax:
        r = 0.5 * wp.pi - r
    if x < 0.0:
        r = wp.pi - r
    if y < 0.0:
        r = -r
    return r


@wp.func
def asin_upper(s: float) -> float:
    """An upper bound of ``asin(s)`` on ``[0, 1]``: ``s + (pi/2 - 1) s^3`` (exact at 0, 1).

    Within 0.003 rad of ``asin`` up to ``s = 0.2`` (a point 0.5 m away for the paper's
    needles), 0.2 rad at worst; a wider window only adds candidates.
    """
    return s + (0.5 * wp.pi - 1.0) * s * s * s


@wp.struct
class Window:
    """The needles as the windowed kernels see them (``mariner_math.NeedleSet``).

    ``ext_*`` is the angle-sorted needle circle unrolled three times over
    ``[-3 pi, 3 pi)``; ``first_in_bin[g]`` is its first entry at or after azimuth
    ``-2 pi + g * bin_width``. ``margin`` widens every window (rad); points at
    ``r >= prune_radius`` (m) are skipped; ``a``, ``b``, ``c``, ``order`` are the
    needles' semi-axes (m) and order; ``kappa`` the obstacle speed over the preview
    speed and ``reach`` the longest needle, ``2 a s_max`` (m) (``mariner_motion``: they
    move the pairs and widen each window).
    """

    ext_angle: wp.array(dtype=float)
    ext_dir: wp.array(dtype=wp.vec2)
    ext_needle: wp.array(dtype=int)
    first_in_bin: wp.array(dtype=int)
    bin_width: float
    margin: float
    prune_radius: float
    a: float
    b: float
    c: float
    order: int
    kappa: float
    reach: float


@wp.func
def window_point(p: wp.vec3, e: int, win: Window, scales_out: wp.array2d(dtype=float)) -> int:
    """Lower the scales of env ``e``'s needles within point ``p``'s window.

    Returns 1 (and changes nothing) if ``p`` is not finite, else 0.
    """
    if point_is_finite(p) == 0:
        return 1
    order = win.order
    r = wp.sqrt(p[0] * p[0] + p[1] * p[1])
    w = point_weight(p[2], win.b, win.c, order)
    if r < win.prune_radius and w > 0.0:
        half = float(0.5 * wp.pi)
        hw = int_root(w, order)
        if r > 0.0:
            sigma = window_sine(hw, r, win.kappa, win.reach)
            if sigma < 1.0:
                half = wp.min(half, asin_upper(sigma))
        half = half + win.margin + FAST_ATAN2_TOL
        phi = fast_atan2(p[1], p[0])
        k = int(win.first_in_bin[int((phi - half + 2.0 * wp.pi) / win.bin_width)])
        k_end = k + win.ext_needle.shape[0] // 3
        while k < k_end:
            if win.ext_angle[k] > phi + half:
                break
            i = win.ext_needle[k]
            s_old = scales_out[e, i]
            u = win.ext_dir[k]
            xp = u[0] * p[0] + u[1] * p[1]
            yp = u[0] * p[1] - u[1] * p[0]
            s = pair_scale(xp, yp, w, hw, win.a, win.b, order, s_old, win.kappa, win.reach)
            if s < s_old:
                wp.atomic_min(scales_out, e, i, s)
            k += 1
    return 0


@wp.kernel
def window_scales_kernel(
    cloud: Cloud,
    due: wp.array(dtype=wp.uint8),
    use_due: int,
    win: Window,
    stride: int,
    scales_out: wp.array2d(dtype=float),
    bad_out: wp.array(dtype=int),
):
    """Thread ``(e, t)`` handles points ``t, t + stride, ...`` of env ``e`` (if due).

    One thread per point on CUDA; on the CPU one thread per env (a Warp CPU thread
    costs more than a loop step).
    """
    e, t = wp.tid()
    if not row_due(due, use_due, e):
        return
    for j in range(t, cloud.points.shape[1], stride):
        if point_valid(cloud, e, j):
            if window_point(cloud.points[e, j], e, win, scales_out) != 0:
                bad_out[e] = 1


@wp.func
def needle_tip(u: wp.vec2, scale: float, a: float) -> wp.vec2:
    """``mariner_math.needle_tips``: the tip ``2 a s u`` (xy) of the needle along ``u``."""
    return u * (2.0 * a * scale)


@wp.func
def tip3(tip: wp.vec2) -> wp.vec3:
    """A needle tip in 3-D (tips lie in the needles' plane, z = 0)."""
    return wp.vec3(tip[0], tip[1], 0.0)


@wp.kernel
def choose_kernel(
    scales: wp.array2d(dtype=float),
    dirs: wp.array(dtype=wp.vec2),
    target: wp.array2d(dtype=float),
    a: float,
    s_min: float,
    bad: wp.array(dtype=int),
    tips_out: wp.array2d(dtype=wp.vec3),
    valid_out: wp.array2d(dtype=wp.bool),
    index_out: wp.array(dtype=int),
    subgoal_out: wp.array(dtype=wp.vec3),
    valid_any_out: wp.array(dtype=wp.bool),
    status_out: wp.array(dtype=int),
):
    """Tips, validity and the valid tip closest (xy) to env ``e``'s target."""
    e = wp.tid()
    tx = target[e, 0]
    ty = target[e, 1]
    target_ok = bool(True)
    for k in range(target.shape[1]):
        if not wp.isfinite(target[e, k]):
            target_ok = False
    best = float(wp.inf)
    index = int(-1)
    any_valid = bool(False)
    for i in range(scales.shape[1]):
        s = scales[e, i]
        tip = tip3(needle_tip(dirs[i], s, a))
        tips_out[e, i] = tip
        ok = s >= s_min
        valid_out[e, i] = ok
        if ok:
            any_valid = True
            dx = tip[0] - tx
            dy = tip[1] - ty
            d2 = dx * dx + dy * dy
            if d2 < best:
                best = d2
                index = i
    status = STATUS_OK
    if bad[e] != 0:
        status = STATUS_NONFINITE_POINT
        index = -1
    elif not target_ok:
        status = STATUS_NONFINITE_TARGET
        index = -1
    elif not any_valid:
        status = STATUS_NO_VALID_NEEDLE
    index_out[e] = index
    valid_any_out[e] = index >= 0
    if index >= 0:
        subgoal_out[e] = tips_out[e, index]
    else:
        subgoal_out[e] = wp.vec3(wp.nan, wp.nan, wp.nan)
    status_out[e] = status


@wp.func
def wrap_angle(x: float) -> float:
    """``x`` (rad) wrapped to ``[-pi, pi)``; mirrors ``pcbf_gym.utils.frames.wrap_angle``."""
    return x - 2.0 * wp.pi * wp.floor((x + wp.pi) / (2.0 * wp.pi))


@wp.func
def candidate_goal(u: wp.vec2, scale: float, a: float, target: wp.vec2, segment: int) -> wp.vec2:
    """``mariner_math.candidate_goals`` for the needle along ``u`` of this ``scale``."""
    tip = needle_tip(u, scale, a)
    if segment == 0:
        return tip
    along = wp.dot(tip, target)
    if along < 0.0:  # pointing away: its tip (mariner_math.candidate_goals)
        return tip
    return tip * wp.clamp(along / wp.max(wp.dot(tip, tip), 1e-12), 0.0, 1.0)


@wp.func
def commit_index(
    scales: wp.array2d(dtype=float),
    e: int,
    dirs: wp.array(dtype=wp.vec2),
    angles: wp.array(dtype=float),
    a: float,
    s_min: float,
    target: wp.vec2,
    heading_b: float,
    has_heading: int,
    segment: int,
    switch_margin: float,
) -> int:
    """``mariner_math.commit_needles`` for row ``e`` of ``scales``: the chosen needle.

    The valid needle (``s >= s_min``) whose :func:`candidate_goal` is closest to
    ``target`` (m, needle frame), unless the valid one nearest the previous heading
    ``heading_b`` (rad, read when ``has_heading != 0``) is at most ``switch_margin``
    (m) farther; ties to the lowest index; -1 when no needle is valid.
    """
    best = int(-1)
    best_d = float(wp.inf)
    keep = int(-1)
    keep_off = float(wp.inf)
    for i in range(dirs.shape[0]):
        s = scales[e, i]
        if s >= s_min:
            g = candidate_goal(dirs[i], s, a, target, segment)
            d = wp.length(g - target)
            if d < best_d:
                best_d = d
                best = i
            off = wp.abs(wrap_angle(angles[i] - heading_b))
            if off < keep_off:
                keep_off = off
                keep = i
    index = best
    if best >= 0 and has_heading != 0 and switch_margin > 0.0:
        g_keep = candidate_goal(dirs[keep], scales[e, keep], a, target, segment)
        if wp.length(g_keep - target) <= best_d + switch_margin:
            index = keep
    return index


@wp.kernel
def subgoal_kernel(
    points: wp.array(dtype=wp.vec3d),
    ints: wp.array(dtype=int),
    floats: wp.array(dtype=float),
    center: wp.vec3,
    win: Window,
    s_max: float,
    s_min: float,
    dirs: wp.array(dtype=wp.vec2),
    angles: wp.array(dtype=float),
    segment: int,
    switch_margin: float,
    scales_out: wp.array2d(dtype=float),
    goal_out: wp.array(dtype=wp.vec2),
    result_out: wp.array(dtype=int),
):
    """One cloud, one thread: window scales, candidates and the committed choice.

    The whole of ``MarinerSubgoal``'s update (``mariner_math.needle_scales``,
    ``candidate_goals`` and ``commit_needle``) in one launch. ``ints`` = ``(count,
    has_heading)``; ``floats`` = ``(target_x, target_y, heading_b)``; the first
    ``count`` slots of ``points`` hold the cloud before the ``center`` shift (float64,
    so that the caller's float64 cloud is copied without a conversion). Writes
    the scales, the chosen candidate ``goal_out[0]`` and ``result_out`` = ``(index,
    status)``.
    """
    n = dirs.shape[0]
    for i in range(n):
        scales_out[0, i] = s_max
    status = STATUS_OK
    for j in range(ints[0]):
        q = points[j]
        if wp.isfinite(q[0]) and wp.isfinite(q[1]) and wp.isfinite(q[2]):
            # a float64 point beyond float32's range becomes inf: far away, skipped
            window_point(wp.vec3(q) - center, 0, win, scales_out)
        else:
            status = STATUS_NONFINITE_POINT
    a = win.a
    target = wp.vec2(floats[0], floats[1])
    index = commit_index(
        scales_out, 0, dirs, angles, a, s_min, target, floats[2], ints[1], segment, switch_margin
    )
    if status != STATUS_OK:
        index = -1
    elif index < 0:
        status = STATUS_NO_VALID_NEEDLE
    if index >= 0:
        goal_out[0] = candidate_goal(dirs[index], scales_out[0, index], a, target, segment)
    result_out[0] = index
    result_out[1] = status
