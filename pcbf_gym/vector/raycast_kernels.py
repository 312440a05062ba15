"""Warp kernels of the batched env: LiDAR ray casting and the robot's obstacle clearance.

All geometry runs in float64, as MuJoCo does, so that a ray grazing an obstacle edge
takes the same side of it as the single env's ``mj_multiRay``. The intersection tests
follow MuJoCo's ray-geom conventions: the nearest non-negative hit over the floor plane
(hit from above only), boxes rotated about z (faces tested in the box frame) and
vertical cylinders (caps, then the side as a quadratic); ``-1`` is a miss.

Obstacle slots (see :mod:`pcbf_gym.vector.worlds`): ``kind[e, k]`` is ``KIND_NONE``,
``KIND_BOX`` or ``KIND_CYLINDER``; ``geom[e, k]`` holds ``(cx, cy, a, b, height, cos
yaw, sin yaw, rb)`` in the world frame, m, with ``(a, b)`` a box's half extents or
``(radius, 0)`` for a cylinder and ``rb`` the radius of a circle around the footprint
(rays that pass outside it, or beyond the range, skip the exact test, as MuJoCo's
bounding-sphere test does). Every obstacle stands on the floor (``0 <= z <= height``).
"""

from __future__ import annotations

import warp as wp

from pcbf_gym.utils.warp_init import forward_only

forward_only(__name__)  # no kernel here is differentiated (see MODULE_OPTIONS)

__all__ = [
    "KIND_BOX",
    "KIND_CYLINDER",
    "KIND_NONE",
    "Obstacles",
    "clearance_boxes_kernel",
    "clearance_kernel",
    "scan_kernel",
    "scan_posed_kernel",
]

KIND_NONE = wp.constant(0)
KIND_BOX = wp.constant(1)
KIND_CYLINDER = wp.constant(2)
#: MuJoCo's ``mjMINVAL``: directions closer to parallel than this count as parallel.
_MINVAL = wp.constant(wp.float64(1.0e-15))
_ZERO = wp.constant(wp.float64(0.0))
_ONE = wp.constant(wp.float64(1.0))
_HALF = wp.constant(wp.float64(0.5))
_MISS = wp.constant(wp.float64(-1.0))


@wp.struct
class Obstacles:
    """Every env's obstacle slots (module docstring), as all the kernels here read them."""

    kind: wp.array2d(dtype=wp.int32)  # (N, K) KIND_* of each slot
    geom: wp.array3d(dtype=wp.float64)  # (N, K, 8) slot geometry, world frame, m


@wp.struct
class ScanParams:
    """What each scan of one LiDAR reads besides the poses and the worlds.

    The mount, the rays, the range window, the perturbations with their draws (``(N, R)``
    buffers the LiDAR refills before a scan) and ground removal.
    """

    pos_bs: wp.vec3d  # LiDAR origin in the body frame, m
    dirs_b: wp.array(dtype=wp.vec3d)  # (R,) unit ray directions, body frame
    base_z: wp.float64  # base origin height above the floor, m
    range_min: wp.float64
    range_max: wp.float64
    noise_std: wp.float64  # range noise std, m (0: the noise array is not read)
    dropout: wp.float64  # dropout probability (0: the uniform array is not read)
    noise: wp.array2d(dtype=wp.float64)  # (N, R) standard normal draws
    uniform: wp.array2d(dtype=wp.float64)  # (N, R) uniform [0, 1) draws
    ground_check: wp.int32  # 1: remove returns with body-frame z below z_min_b
    z_min_b: wp.float64


@wp.struct
class ScanOutputs:
    """Where the scan kernels write, all ``(N, R)``: see :func:`scan_kernel`."""

    ranges: wp.array2d(dtype=wp.float32)
    points_b: wp.array2d(dtype=wp.vec3f)
    mask: wp.array2d(dtype=wp.int8)
    invalid: wp.array2d(dtype=wp.int8)


@wp.struct
class Footprint:
    """The robot's collision box: planar rectangle in the body frame plus its z span."""

    half: wp.vec2d  # (hx, hy), m
    offset: wp.vec2d  # rectangle centre, body frame, m
    z_low: wp.float64  # box bottom above the floor, m
    z_high: wp.float64  # box top above the floor, m
    cap: wp.float64  # distances saturate here, m


@wp.func
def _nearer(best: wp.float64, t: wp.float64) -> wp.float64:
    if t >= _ZERO and (best < _ZERO or t < best):
        return t
    return best


@wp.func
def _box_face(
    p: wp.float64, v: wp.float64, size: wp.float64,
    pa: wp.float64, va: wp.float64, sa: wp.float64,
    pb: wp.float64, vb: wp.float64, sb: wp.float64,
    best: wp.float64,
) -> wp.float64:  # fmt: skip
    """Hits of the two faces normal to one box axis (``a``, ``b``: the other axes)."""
    out = best
    if wp.abs(v) > _MINVAL:
        for side in range(2):
            sign = wp.float64(2 * side - 1)
            x = (sign * size - p) / v
            if x >= _ZERO and wp.abs(pa + x * va) <= sa and wp.abs(pb + x * vb) <= sb:
                out = _nearer(out, x)
    return out


@wp.func
def _ray_box(lp: wp.vec3d, lv: wp.vec3d, size: wp.vec3d) -> wp.float64:
    t = _MISS
    t = _box_face(lp[0], lv[0], size[0], lp[1], lv[1], size[1], lp[2], lv[2], size[2], t)
    t = _box_face(lp[1], lv[1], size[1], lp[0], lv[0], size[0], lp[2], lv[2], size[2], t)
    t = _box_face(lp[2], lv[2], size[2], lp[0], lv[0], size[0], lp[1], lv[1], size[1], t)
    return t


@wp.func
def _ray_cylinder(lp: wp.vec3d, lv: wp.vec3d, radius: wp.float64, half_h: wp.float64) -> wp.float64:
    t = _MISS
    r2 = radius * radius
    if wp.abs(lv[2]) > _MINVAL:
        for side in range(2):
            sign = wp.float64(2 * side - 1)
            x = (sign * half_h - lp[2]) / lv[2]
            if x >= _ZERO:
                px = lp[0] + x * lv[0]
                py = lp[1] + x * lv[1]
                if px * px + py * py <= r2:
                    t = _nearer(t, x)
    a = lv[0] * lv[0] + lv[1] * lv[1]
    b = lv[0] * lp[0] + lv[1] * lp[1]
    c = lp[0] * lp[0] + lp[1] * lp[1] - r2
    det = b * b - a * c
    if a > _MINVAL and det >= _MINVAL:
        root = wp.sqrt(det)
        x = (-b - root) / a
        if x < _ZERO:
            x = (-b + root) / a
        if x >= _ZERO and wp.abs(lp[2] + x * lv[2]) <= half_h:
            t = _nearer(t, x)
    return t


@wp.func
def _misses_bound(
    g: wp.array(dtype=wp.float64), o: wp.vec3d, d: wp.vec3d, reach: wp.float64
) -> bool:
    """Whether the ray surely misses the obstacle or meets it only beyond ``reach``.

    Tests the footprint's bounding circle (radius ``g[7]``, padded by 1e-9 m so that
    rounding never culls a true hit) in the plane; vertical rays are never culled.
    """
    dx = d[0]
    dy = d[1]
    a = dx * dx + dy * dy
    if a <= _MINVAL:
        return False
    rx = g[0] - o[0]
    ry = g[1] - o[1]
    rb = g[7] + wp.float64(1.0e-9)
    dist2 = rx * rx + ry * ry
    along = (rx * dx + ry * dy) / wp.sqrt(a)
    if dist2 <= rb * rb:
        return False
    if along < _ZERO or dist2 - along * along > rb * rb:
        return True
    return wp.sqrt(dist2) - rb > reach


@wp.func
def _ray_obstacle(
    kind: wp.int32, g: wp.array(dtype=wp.float64), o: wp.vec3d, d: wp.vec3d
) -> wp.float64:
    half_h = _HALF * g[4]
    c = g[5]
    s = g[6]
    rx = o[0] - g[0]
    ry = o[1] - g[1]
    lp = wp.vec3d(c * rx + s * ry, -s * rx + c * ry, o[2] - half_h)
    lv = wp.vec3d(c * d[0] + s * d[1], -s * d[0] + c * d[1], d[2])
    if kind == KIND_BOX:
        return _ray_box(lp, lv, wp.vec3d(g[2], g[3], half_h))
    return _ray_cylinder(lp, lv, g[2], half_h)


@wp.func
def _scan_ray(
    e: int, r: int, o: wp.vec3d, d: wp.vec3d, db: wp.vec3d,
    obstacles: Obstacles, params: ScanParams, out: ScanOutputs,
):  # fmt: skip
    """Ray ``r`` of env ``e`` from ``o`` along ``d`` (world; ``db`` its body-frame direction).

    Casts, then the range window, noise, dropout, ground removal (body frame) and the
    outputs, as documented at :func:`scan_kernel`.
    """
    best = _MISS
    if d[2] < -_MINVAL:  # the floor plane z = 0, seen from above
        best = _nearer(best, -o[2] / d[2])
    for k in range(obstacles.kind.shape[1]):
        kd = obstacles.kind[e, k]
        if kd != KIND_NONE:
            g = obstacles.geom[e, k]
            if not _misses_bound(g, o, d, params.range_max):
                best = _nearer(best, _ray_obstacle(kd, g, o, d))
    valid = best >= params.range_min and best <= params.range_max
    blind = best >= _ZERO and best < params.range_min
    dist = best
    if params.noise_std > _ZERO and valid:
        dist = wp.clamp(
            dist + params.noise_std * params.noise[e, r], params.range_min, params.range_max
        )
    if params.dropout > _ZERO and params.uniform[e, r] < params.dropout:
        valid = False
        blind = True
    out.invalid[e, r] = wp.int8(0)
    if blind:
        out.invalid[e, r] = wp.int8(1)
    ob = params.pos_bs
    if params.ground_check != 0 and db[2] * dist + ob[2] < params.z_min_b:
        valid = False
    if valid:
        out.ranges[e, r] = wp.float32(dist)
        out.points_b[e, r] = wp.vec3f(
            wp.float32(db[0] * dist + ob[0]),
            wp.float32(db[1] * dist + ob[1]),
            wp.float32(db[2] * dist + ob[2]),
        )
        out.mask[e, r] = wp.int8(1)
    else:
        out.ranges[e, r] = wp.float32(-1.0)
        out.points_b[e, r] = wp.vec3f(0.0, 0.0, 0.0)
        out.mask[e, r] = wp.int8(0)


@wp.kernel
def scan_kernel(
    pose: wp.array2d(dtype=wp.float64), obstacles: Obstacles, params: ScanParams, out: ScanOutputs
):
    """One ray of one env whose body stands level (cast, post-process, package).

    Cast, range window, noise, dropout, ground removal. Launch dims ``(N, R)``.
    ``pose`` (N, 3) world (x, y, yaw), the body at height ``params.base_z``;
    ``params.noise`` / ``params.uniform`` (N, R) standard normal / uniform draws (read
    only when the matching perturbation is on); outputs ``ranges`` (N, R) m (-1 where
    invalid), ``points_b`` (N, R) m, body frame (0 where invalid), ``mask`` (N, R) 1 =
    valid, ``invalid`` (N, R) 1 = the ray tells nothing (dropped, or a hit nearer than
    ``range_min``: the single env's ``LidarScan.invalid``); a miss is neither.
    """
    e, r = wp.tid()
    c = wp.cos(pose[e, 2])
    s = wp.sin(pose[e, 2])
    ob = params.pos_bs
    o = wp.vec3d(
        pose[e, 0] + c * ob[0] - s * ob[1],
        pose[e, 1] + s * ob[0] + c * ob[1],
        params.base_z + ob[2],
    )
    db = params.dirs_b[r]
    d = wp.vec3d(c * db[0] - s * db[1], s * db[0] + c * db[1], db[2])
    _scan_ray(e, r, o, d, db, obstacles, params, out)


@wp.kernel
def scan_posed_kernel(
    position: wp.array(dtype=wp.vec3d),
    rotation: wp.array(dtype=wp.mat33d),
    obstacles: Obstacles,
    params: ScanParams,
    out: ScanOutputs,
):
    """:func:`scan_kernel` for bodies with a full 3-D pose (roll and pitch tilt the rays).

    ``position`` (N,) the body origin, m, world frame (``params.base_z`` is not read);
    ``rotation`` (N,) body -> world. Points stay in the (tilted) body frame.
    """
    e, r = wp.tid()
    rot = rotation[e]
    db = params.dirs_b[r]
    o = position[e] + rot @ params.pos_bs
    d = rot @ db
    _scan_ray(e, r, o, d, db, obstacles, params, out)


# --------------------------------------------------------------------- clearance
@wp.func
def _corner(center: wp.vec2d, half: wp.vec2d, c: wp.float64, s: wp.float64, i: int) -> wp.vec2d:
    """Corner ``i`` of a rotated rectangle, counter-clockwise from (+hx, +hy)."""
    sx = _ONE
    sy = _ONE
    if i == 1 or i == 2:
        sx = -_ONE
    if i >= 2:
        sy = -_ONE
    lx = sx * half[0]
    ly = sy * half[1]
    return wp.vec2d(center[0] + c * lx - s * ly, center[1] + s * lx + c * ly)


@wp.func
def _point_segment(p: wp.vec2d, a: wp.vec2d, b: wp.vec2d) -> wp.float64:
    ab = b - a
    denom = wp.max(wp.dot(ab, ab), wp.float64(1.0e-300))
    t = wp.clamp(wp.dot(p - a, ab) / denom, _ZERO, _ONE)
    return wp.length(p - (a + t * ab))


@wp.func
def _axis_overlap(
    axis: wp.vec2d,
    ca: wp.vec2d, ha: wp.vec2d, cosa: wp.float64, sina: wp.float64,
    cb: wp.vec2d, hb: wp.vec2d, cosb: wp.float64, sinb: wp.float64,
) -> wp.float64:  # fmt: skip
    """Overlap of two rectangles' projections on ``axis`` (negative when apart)."""
    amin = wp.float64(1.0e300)
    amax = wp.float64(-1.0e300)
    bmin = wp.float64(1.0e300)
    bmax = wp.float64(-1.0e300)
    for i in range(4):
        pa = wp.dot(axis, _corner(ca, ha, cosa, sina, i))
        pb = wp.dot(axis, _corner(cb, hb, cosb, sinb, i))
        amin = wp.min(amin, pa)
        amax = wp.max(amax, pa)
        bmin = wp.min(bmin, pb)
        bmax = wp.max(bmax, pb)
    return wp.min(amax - bmin, bmax - amin)


@wp.func
def _rect_rect(
    ca: wp.vec2d, ha: wp.vec2d, cosa: wp.float64, sina: wp.float64,
    cb: wp.vec2d, hb: wp.vec2d, cosb: wp.float64, sinb: wp.float64,
) -> wp.float64:  # fmt: skip
    """Signed distance of two rectangles: SAT depth if overlapping, else vertex-edge gap."""
    pen = wp.float64(1.0e300)
    pen = wp.min(pen, _axis_overlap(wp.vec2d(cosa, sina), ca, ha, cosa, sina, cb, hb, cosb, sinb))
    pen = wp.min(pen, _axis_overlap(wp.vec2d(-sina, cosa), ca, ha, cosa, sina, cb, hb, cosb, sinb))
    pen = wp.min(pen, _axis_overlap(wp.vec2d(cosb, sinb), ca, ha, cosa, sina, cb, hb, cosb, sinb))
    pen = wp.min(pen, _axis_overlap(wp.vec2d(-sinb, cosb), ca, ha, cosa, sina, cb, hb, cosb, sinb))
    if pen > _ZERO:
        return -pen
    gap = wp.float64(1.0e300)
    for i in range(4):
        a0 = _corner(ca, ha, cosa, sina, i)
        a1 = _corner(ca, ha, cosa, sina, (i + 1) % 4)
        b0 = _corner(cb, hb, cosb, sinb, i)
        b1 = _corner(cb, hb, cosb, sinb, (i + 1) % 4)
        for j in range(4):
            gap = wp.min(gap, _point_segment(_corner(ca, ha, cosa, sina, j), b0, b1))
            gap = wp.min(gap, _point_segment(_corner(cb, hb, cosb, sinb, j), a0, a1))
    return gap


@wp.func
def _rect_point(
    p: wp.vec2d, center: wp.vec2d, half: wp.vec2d, c: wp.float64, s: wp.float64
) -> wp.float64:
    rx = p[0] - center[0]
    ry = p[1] - center[1]
    dx = wp.abs(c * rx + s * ry) - half[0]
    dy = wp.abs(-s * rx + c * ry) - half[1]
    outside = wp.length(wp.vec2d(wp.max(dx, _ZERO), wp.max(dy, _ZERO)))
    return outside + wp.min(wp.max(dx, dy), _ZERO)


@wp.func
def _box_clearance(
    e: int, center: wp.vec2d, half: wp.vec2d, c: wp.float64, s: wp.float64,
    z_low: wp.float64, z_high: wp.float64, cap: wp.float64, obstacles: Obstacles,
) -> wp.float64:  # fmt: skip
    """Distance (m) of a vertical box to env ``e``'s obstacles, capped at ``cap``.

    The box: centre ``center``, half extents ``half`` along its yaw ``atan2(s, c)``, from
    ``z_low`` to ``z_high`` above the floor.
    """
    best = cap
    for k in range(obstacles.kind.shape[1]):
        kd = obstacles.kind[e, k]
        if kd != KIND_NONE:
            g = obstacles.geom[e, k]
            oc = wp.vec2d(g[0], g[1])
            if kd == KIND_BOX:
                d = _rect_rect(center, half, c, s, oc, wp.vec2d(g[2], g[3]), g[5], g[6])
            else:
                d = _rect_point(oc, center, half, c, s) - g[2]
            gap = wp.max(-z_high, z_low - g[4])
            if d <= _ZERO and gap <= _ZERO:
                dist = wp.max(d, gap)
            else:
                dist = wp.length(wp.vec2d(wp.max(d, _ZERO), wp.max(gap, _ZERO)))
            best = wp.min(best, dist)
    return best


@wp.kernel
def clearance_kernel(
    pose: wp.array2d(dtype=wp.float64),
    obstacles: Obstacles,
    foot: Footprint,
    distance: wp.array(dtype=wp.float64),
):
    """Exact distance (m) from each env's collision box to its nearest obstacle.

    Launch dim ``N``. Both are vertical prisms, so the distance combines the planar
    footprint distance ``d`` with the vertical gap ``g``: ``max(d, g)`` when both are
    <= 0 (penetration: the shallower way out), else ``hypot(max(d, 0), max(g, 0))``.
    Saturates at ``foot.cap`` (also without obstacles).
    """
    e = wp.tid()
    c = wp.cos(pose[e, 2])
    s = wp.sin(pose[e, 2])
    off = foot.offset
    center = wp.vec2d(pose[e, 0] + c * off[0] - s * off[1], pose[e, 1] + s * off[0] + c * off[1])
    distance[e] = _box_clearance(
        e, center, foot.half, c, s, foot.z_low, foot.z_high, foot.cap, obstacles
    )


@wp.kernel
def clearance_boxes_kernel(
    pose: wp.array2d(dtype=wp.float64),
    box: wp.array2d(dtype=wp.float64),
    obstacles: Obstacles,
    cap: wp.float64,
    distance: wp.array(dtype=wp.float64),
):
    """:func:`clearance_kernel` for a box given per env, in the world frame.

    ``box`` (N, 6): centre (x, y), half extents along the yaw ``pose[e, 2]`` axes and
    the z span (low, high above the floor), m: e.g. the bounding box of a tilted
    collision box (:func:`~pcbf_gym.vector.legged.upright_bounds`).
    """
    e = wp.tid()
    center = wp.vec2d(box[e, 0], box[e, 1])
    half = wp.vec2d(box[e, 2], box[e, 3])
    c = wp.cos(pose[e, 2])
    s = wp.sin(pose[e, 2])
    distance[e] = _box_clearance(e, center, half, c, s, box[e, 4], box[e, 5], cap, obstacles)
