"""Warp kernels of the moving obstacles: one step of N worlds in one or two launches.

Two ``@wp.func`` restate, per slot, the float64 formulas of
:func:`pcbf_gym.worlds.motion_math.advance` (the numpy reference a test compares them
with) in the same order: :func:`candidate` gives a slot its candidate position and
velocity (steps 1-3: paths, the social force, ``p + v dt``), :func:`resolve` keeps or
rejects a mover's candidate against every other slot's candidate and current centre and
the walls, and moves the pedestrians' goals (steps 4-5), writing the state in place
(the candidate pass snapshots the centres it reads, so no copy-back follows). The batched
env runs them as two launches of a thread per slot (:func:`candidate_kernel`, then
:func:`resolve_kernel`, on its device: :class:`~pcbf_gym.vector.motion.MotionBatch`);
the single env, whose one world has a dozen slots, as one launch of a thread per world
that visits its slots in turn (:func:`world_step_kernel`, on the CPU:
:class:`KernelMotion`), which halves the launch overhead that dominates its step.

Slots hold the packed plans of :class:`~pcbf_gym.vector.motion.MotionBatch`: ``floats``
``(N, K, FLOAT_WIDTH)`` float64 at the offsets of :data:`FLOAT_LAYOUT`, ``ints`` ``(N,
K, 2)`` int64 (model code, goals in the cycle).
"""

from __future__ import annotations

import numpy as np
import warp as wp

from pcbf_gym.utils.checks import require
from pcbf_gym.utils.warp_init import forward_only, init_warp
from pcbf_gym.worlds.motion import (
    EMPTY_SEGMENT,
    MAX_WAYPOINTS,
    MODELS,
    MotionPlan,
    SocialForceConfig,
)
from pcbf_gym.worlds.motion_math import parts_of

__all__ = [
    "FLOAT_LAYOUT",
    "FLOAT_WIDTH",
    "INT_LAYOUT",
    "INT_WIDTH",
    "SHAPES",
    "KernelMotion",
    "MotionParams",
    "candidate_kernel",
    "motion_params",
    "pack_plans",
    "resolve_kernel",
    "restart_kernel",
    "step_end",
    "world_step_kernel",
]

init_warp()  # quietly, before the first kernel builds
forward_only(__name__)  # no kernel here is differentiated (see MODULE_OPTIONS)

#: Shape after ``(N, K)`` of each plan field; ``model`` and ``n_goals`` are the ints.
SHAPES: dict[str, tuple[int, ...]] = {
    "model": (), "n_goals": (), "radius": (), "pos0": (2,), "vel0": (2,), "speed": (),
    "seg": (MAX_WAYPOINTS, 6), "loop": (), "center": (2,), "rho": (), "omega": (),
    "phase": (),
}  # fmt: skip
_INTS = ("model", "n_goals")


def _layout(names: list[str]) -> tuple[dict[str, tuple[int, int]], int]:
    out, at = {}, 0
    for name in names:
        width = int(np.prod(SHAPES[name], dtype=np.int64))
        out[name], at = (at, at + width), at + width
    return out, at


#: ``(start, stop)`` of each int field in the last axis of ``ints``, and its width.
INT_LAYOUT, INT_WIDTH = _layout(list(_INTS))
#: ``(start, stop)`` of each float field in the last axis of ``floats``, and its width.
FLOAT_LAYOUT, FLOAT_WIDTH = _layout([k for k in SHAPES if k not in _INTS])

_R = wp.constant(FLOAT_LAYOUT["radius"][0])
_SPEED = wp.constant(FLOAT_LAYOUT["speed"][0])
_SEG = wp.constant(FLOAT_LAYOUT["seg"][0])
_LOOP = wp.constant(FLOAT_LAYOUT["loop"][0])
_CENTER = wp.constant(FLOAT_LAYOUT["center"][0])
_RHO = wp.constant(FLOAT_LAYOUT["rho"][0])
_OMEGA = wp.constant(FLOAT_LAYOUT["omega"][0])
_PHASE = wp.constant(FLOAT_LAYOUT["phase"][0])
_POS0 = wp.constant(FLOAT_LAYOUT["pos0"][0])
_VEL0 = wp.constant(FLOAT_LAYOUT["vel0"][0])
_W = wp.constant(MAX_WAYPOINTS)
_NONE = wp.constant(wp.int64(MODELS["none"]))
_BOUNCE = wp.constant(wp.int64(MODELS["bounce"]))
_WAYPOINTS = wp.constant(wp.int64(MODELS["waypoints"]))
_CIRCLE = wp.constant(wp.int64(MODELS["circle"]))
_CROWD = wp.constant(wp.int64(MODELS["crowd"]))
_EPS = wp.constant(wp.float64(1e-12))
_EXP_CAP = wp.constant(wp.float64(50.0))
_ZERO = wp.constant(wp.float64(0.0))
_INF = wp.constant(wp.float64(np.inf))


@wp.struct
class MotionParams:
    """A step's scalars: its length, the social force and which parts run."""

    dt: wp.float64  # s
    tau: wp.float64  # s, relaxation time
    strength: wp.float64  # m/s^2, obstacle and wall repulsion
    range: wp.float64  # m, the repulsion's decay length
    robot_strength: wp.float64  # m/s^2
    robot_radius: wp.float64  # m
    max_speed_factor: wp.float64
    goal_radius: wp.float64  # m
    paths: wp.int32  # 1: some slot may follow a loop or circle
    crowd: wp.int32  # 1: some slot may be a pedestrian
    movers: wp.int32  # 1: some slot may bounce or be a pedestrian


@wp.func
def _norm(x: wp.float64, y: wp.float64) -> wp.float64:
    return wp.sqrt(x * x + y * y)


@wp.func
def _push(strength: wp.float64, gap: wp.float64, decay: wp.float64) -> wp.float64:
    return strength * wp.exp(wp.min(-gap / decay, _EXP_CAP))


@wp.func
def step_end(elapsed: wp.int64, dt: wp.float64) -> wp.float64:
    """The time (s) at the end of a world's step after ``elapsed`` steps of ``dt`` (s).

    Both envs' launches take it from the step count, so they agree bit for bit.
    """
    return wp.float64(elapsed + wp.int64(1)) * dt


@wp.func
def candidate(
    i: int,
    k: int,
    floats: wp.array3d(dtype=wp.float64),
    ints: wp.array3d(dtype=wp.int64),
    arena: wp.array2d(dtype=wp.float64),
    pos: wp.array3d(dtype=wp.float64),
    vel: wp.array3d(dtype=wp.float64),
    goal: wp.array2d(dtype=wp.int64),
    t: wp.float64,
    robot: wp.array2d(dtype=wp.float64),
    p: MotionParams,
    cand: wp.array3d(dtype=wp.float64),
    v_try: wp.array3d(dtype=wp.float64),
    prev: wp.array3d(dtype=wp.float64),
):
    """Steps 1-3 for slot ``(i, k)``: its candidate centre and velocity (``cand``, ``v_try``).

    ``t``: the time at the step's end, s. ``prev[i, k]`` gets the centre now, which
    :func:`resolve` reads for every slot while it writes ``pos`` in place.
    """
    model = ints[i, k, 0]
    r = floats[i, k, _R]
    speed = floats[i, k, _SPEED]
    px, py = wp.float64(pos[i, k, 0]), wp.float64(pos[i, k, 1])
    vx, vy = wp.float64(vel[i, k, 0]), wp.float64(vel[i, k, 1])
    tx, ty = wp.float64(vx), wp.float64(vy)
    if p.crowd != 0 and model == _CROWD:
        g = int(goal[i, k])
        gx, gy = floats[i, k, _SEG + 6 * g], floats[i, k, _SEG + 6 * g + 1]
        dx, dy = gx - px, gy - py
        dg = wp.max(_norm(dx, dy), _EPS)
        fx = (speed * (dx / dg) - vx) / p.tau
        fy = (speed * (dy / dg) - vy) / p.tau
        sx, sy = wp.float64(0.0), wp.float64(0.0)
        for j in range(pos.shape[1]):
            other = ints[i, j, 0]  # the slot's loads before its test: in flight together
            ex, ey = px - pos[i, j, 0], py - pos[i, j, 1]
            rj = floats[i, j, _R]
            if j != k and other != _NONE:
                dist = _norm(ex, ey)
                gap = dist - (r + rj)
                w = _push(p.strength, gap, p.range) / wp.max(dist, _EPS)
                sx += w * ex
                sy += w * ey
        fx, fy = fx + sx, fy + sy
        rx, ry = px - robot[i, 0], py - robot[i, 1]
        dr = _norm(rx, ry)
        x = wp.min((r + p.robot_radius - dr) / p.range, _EXP_CAP)
        wr = p.robot_strength * wp.exp(x) / wp.max(dr, _EPS)
        w0 = _push(p.strength, px - r - arena[i, 0], p.range)
        w1 = _push(p.strength, py - r - arena[i, 2], p.range)
        w2 = _push(p.strength, arena[i, 1] - px - r, p.range)
        w3 = _push(p.strength, arena[i, 3] - py - r, p.range)
        fx = fx + wr * rx + (w0 - w2)
        fy = fy + wr * ry + (w1 - w3)
        ux, uy = vx + fx * p.dt, vy + fy * p.dt
        cap = p.max_speed_factor * speed
        scale = wp.min(cap / wp.max(_norm(ux, uy), _EPS), wp.float64(1.0))
        tx, ty = ux * scale, uy * scale
    cx, cy = wp.float64(px), wp.float64(py)
    if p.movers != 0 and (model == _BOUNCE or model == _CROWD):
        cx, cy = px + tx * p.dt, py + ty * p.dt
    if p.paths != 0 and model == _WAYPOINTS:
        s = wp.mod(speed * t, floats[i, k, _LOOP])
        m = int(0)
        for j in range(_W):
            if floats[i, k, _SEG + 6 * j + 5] <= s:
                m += 1
        o = _SEG + 6 * m
        ax, ay = floats[i, k, o], floats[i, k, o + 1]
        abx, aby = floats[i, k, o + 2] - ax, floats[i, k, o + 3] - ay
        length = floats[i, k, o + 4]
        frac = (s - (floats[i, k, o + 5] - length)) / length
        cx, cy = ax + frac * abx, ay + frac * aby
        tx, ty = (speed / length) * abx, (speed / length) * aby
    if p.paths != 0 and model == _CIRCLE:
        ang = floats[i, k, _PHASE] + floats[i, k, _OMEGA] * t
        c, sn = wp.cos(ang), wp.sin(ang)
        rho = floats[i, k, _RHO]
        cx, cy = floats[i, k, _CENTER] + rho * c, floats[i, k, _CENTER + 1] + rho * sn
        rw = rho * floats[i, k, _OMEGA]
        tx, ty = rw * (-sn), rw * c
    cand[i, k, 0] = cx
    cand[i, k, 1] = cy
    v_try[i, k, 0] = tx
    v_try[i, k, 1] = ty
    prev[i, k, 0] = px
    prev[i, k, 1] = py


@wp.func
def _wall(arena: wp.array2d(dtype=wp.float64), i: int, w: int, x: wp.float64, y: wp.float64,
          r: wp.float64) -> wp.float64:  # fmt: skip
    """Gap of a disc at (x, y) to wall ``w`` (xmin, ymin, xmax, ymax), m."""
    if w == 0:
        return x - r - arena[i, 0]
    if w == 1:
        return y - r - arena[i, 2]
    if w == 2:
        return arena[i, 1] - x - r
    return arena[i, 3] - y - r


@wp.func
def _deeper(dx: wp.float64, dy: wp.float64, rr: wp.float64, gap: wp.float64,
            best: wp.float64, ax: wp.float64, ay: wp.float64):  # fmt: skip
    """The deeper of a contact and ``(best, ax, ay)``: ``(gn, dx, dy)`` or the latter.

    ``gn = |(dx, dy)| - rr`` (m) wins where it is an overlap deeper than both the gap
    now and ``best`` (strictly: the first one keeps a tie).
    """
    gn = _norm(dx, dy) - rr
    if gn < _ZERO and gn < gap and gn < best:
        return gn, dx, dy
    return best, ax, ay


@wp.func
def resolve(
    i: int,
    k: int,
    floats: wp.array3d(dtype=wp.float64),
    ints: wp.array3d(dtype=wp.int64),
    arena: wp.array2d(dtype=wp.float64),
    pos: wp.array3d(dtype=wp.float64),
    vel: wp.array3d(dtype=wp.float64),
    goal: wp.array2d(dtype=wp.int64),
    cand: wp.array3d(dtype=wp.float64),
    v_try: wp.array3d(dtype=wp.float64),
    prev: wp.array3d(dtype=wp.float64),
    stepping: wp.array(dtype=wp.bool),
    p: MotionParams,
    geom: wp.array3d(dtype=wp.float64),
    follow: int,
):
    """Steps 4-5 for slot ``(i, k)``: its state at ``t``, written into ``pos``, ``vel``, ``goal``.

    Envs not ``stepping`` keep theirs. Every slot's centre before the step is read from
    ``prev`` (:func:`candidate`'s snapshot), so the writes race no reader. Where
    ``follow``, the world slot's centre ``geom[i, k, 0:2]`` takes the new centre too.
    """
    model = ints[i, k, 0]
    px, py = wp.float64(prev[i, k, 0]), wp.float64(prev[i, k, 1])
    vx, vy = wp.float64(vel[i, k, 0]), wp.float64(vel[i, k, 1])
    cx, cy = wp.float64(cand[i, k, 0]), wp.float64(cand[i, k, 1])
    nx, ny = wp.float64(v_try[i, k, 0]), wp.float64(v_try[i, k, 1])
    g = wp.int64(goal[i, k])
    mover = model == _BOUNCE or model == _CROWD
    if not (mover or model == _WAYPOINTS or model == _CIRCLE):
        cx, cy, nx, ny = px, py, _ZERO, _ZERO
    if p.movers != 0 and mover:
        r = floats[i, k, _R]
        # the worst contact, first one on a tie: the others' candidates, then their
        # centres (one pass over the slots, an accumulator for each, the candidates'
        # kept on a tie), then the walls; a slot's loads come before its tests, so they
        # are in flight together
        best, ax, ay = wp.float64(_INF), wp.float64(0.0), wp.float64(0.0)
        best1, ax1, ay1 = wp.float64(_INF), wp.float64(0.0), wp.float64(0.0)
        for j in range(pos.shape[1]):
            other = ints[i, j, 0]
            rr = r + floats[i, j, _R]
            ox, oy = wp.float64(prev[i, j, 0]), wp.float64(prev[i, j, 1])
            qx, qy = wp.float64(cand[i, j, 0]), wp.float64(cand[i, j, 1])
            if j != k and other != _NONE:
                gap = _norm(px - ox, py - oy) - rr
                best, ax, ay = _deeper(cx - qx, cy - qy, rr, gap, best, ax, ay)
                best1, ax1, ay1 = _deeper(cx - ox, cy - oy, rr, gap, best1, ax1, ay1)
        if best1 < best:
            best, ax, ay = best1, ax1, ay1
        for w in range(4):
            wn = _wall(arena, i, w, cx, cy, r)
            if wn < _ZERO and wn < _wall(arena, i, w, px, py, r) and wn < best:
                best = wn
                ax, ay = _ZERO, _ZERO
                if w == 0:
                    ax = wp.float64(1.0)
                elif w == 1:
                    ay = wp.float64(1.0)
                elif w == 2:
                    ax = wp.float64(-1.0)
                else:
                    ay = wp.float64(-1.0)
        if best < _INF:
            cx, cy = px, py
            nx, ny = _ZERO, _ZERO
            if model == _BOUNCE:
                d = wp.max(_norm(ax, ay), _EPS)
                ux, uy = ax / d, ay / d
                vn = wp.min(vx * ux + vy * uy, _ZERO)
                nx, ny = vx - (wp.float64(2.0) * vn) * ux, vy - (wp.float64(2.0) * vn) * uy
    if p.crowd != 0 and model == _CROWD:
        gi = int(g)
        gx, gy = floats[i, k, _SEG + 6 * gi], floats[i, k, _SEG + 6 * gi + 1]
        if _norm(gx - cx, gy - cy) < p.goal_radius:
            g = wp.mod(g + wp.int64(1), ints[i, k, 1])
    if stepping[i]:
        pos[i, k, 0] = cx
        pos[i, k, 1] = cy
        vel[i, k, 0] = nx
        vel[i, k, 1] = ny
        goal[i, k] = g
    else:
        cx, cy = px, py
    if follow != 0:
        geom[i, k, 0] = cx
        geom[i, k, 1] = cy


@wp.kernel
def candidate_kernel(
    floats: wp.array3d(dtype=wp.float64),
    ints: wp.array3d(dtype=wp.int64),
    arena: wp.array2d(dtype=wp.float64),
    pos: wp.array3d(dtype=wp.float64),
    vel: wp.array3d(dtype=wp.float64),
    goal: wp.array2d(dtype=wp.int64),
    elapsed: wp.array(dtype=wp.int64),
    robot: wp.array2d(dtype=wp.float64),
    p: MotionParams,
    cand: wp.array3d(dtype=wp.float64),
    v_try: wp.array3d(dtype=wp.float64),
    prev: wp.array3d(dtype=wp.float64),
):
    """:func:`candidate` of slot ``(i, k)`` (the batched env: a thread per obstacle).

    Env ``i`` steps to :func:`step_end` of its step count ``elapsed[i]``, read in place.
    """
    i, k = wp.tid()
    t = step_end(elapsed[i], p.dt)
    candidate(i, k, floats, ints, arena, pos, vel, goal, t, robot, p, cand, v_try, prev)


@wp.kernel
def resolve_kernel(
    floats: wp.array3d(dtype=wp.float64),
    ints: wp.array3d(dtype=wp.int64),
    arena: wp.array2d(dtype=wp.float64),
    cand: wp.array3d(dtype=wp.float64),
    v_try: wp.array3d(dtype=wp.float64),
    prev: wp.array3d(dtype=wp.float64),
    stepping: wp.array(dtype=wp.bool),
    p: MotionParams,
    follow: int,
    pos: wp.array3d(dtype=wp.float64),
    vel: wp.array3d(dtype=wp.float64),
    goal: wp.array2d(dtype=wp.int64),
    geom: wp.array3d(dtype=wp.float64),
):
    """:func:`resolve` of slot ``(i, k)``, after every slot's :func:`candidate`."""
    i, k = wp.tid()
    resolve(i, k, floats, ints, arena, pos, vel, goal, cand, v_try, prev, stepping, p, geom,
            follow)  # fmt: skip


@wp.kernel
def restart_kernel(
    mask: wp.array(dtype=wp.bool),
    floats: wp.array3d(dtype=wp.float64),
    pos: wp.array3d(dtype=wp.float64),
    vel: wp.array3d(dtype=wp.float64),
    goal: wp.array2d(dtype=wp.int64),
    geom: wp.array3d(dtype=wp.float64),
    follow: int,
):
    """Slot ``(i, k)`` back at time 0 where ``mask[i]``: its plan's ``pos0``, ``vel0``.

    The first goal too, and where ``follow`` the world slot's centre ``geom[i, k, 0:2]``
    (the other envs' centres already follow their obstacles).
    """
    i, k = wp.tid()
    if mask[i]:
        for c in range(2):
            x = floats[i, k, _POS0 + c]
            pos[i, k, c] = x
            vel[i, k, c] = floats[i, k, _VEL0 + c]
            if follow != 0:
                geom[i, k, c] = x
        goal[i, k] = wp.int64(0)


@wp.kernel
def world_step_kernel(
    floats: wp.array3d(dtype=wp.float64),
    ints: wp.array3d(dtype=wp.int64),
    arena: wp.array2d(dtype=wp.float64),
    elapsed: wp.array(dtype=wp.int64),
    robot: wp.array2d(dtype=wp.float64),
    stepping: wp.array(dtype=wp.bool),
    p: MotionParams,
    cand: wp.array3d(dtype=wp.float64),
    v_try: wp.array3d(dtype=wp.float64),
    prev: wp.array3d(dtype=wp.float64),
    pos: wp.array3d(dtype=wp.float64),
    vel: wp.array3d(dtype=wp.float64),
    goal: wp.array2d(dtype=wp.int64),
):
    """Both steps of world ``i``, its slots in turn, in place: one launch (the single env's)."""
    i = wp.tid()
    t = step_end(elapsed[i], p.dt)
    for k in range(pos.shape[1]):
        candidate(i, k, floats, ints, arena, pos, vel, goal, t, robot, p, cand, v_try, prev)
    for k in range(pos.shape[1]):
        resolve(i, k, floats, ints, arena, pos, vel, goal, cand, v_try, prev, stepping, p, pos,
                0)  # no world slots follow (geom never written)  # fmt: skip


#: What an empty slot holds (the rest 0): a loop and a cycle that never divide by 0.
_EMPTY = {"seg": EMPTY_SEGMENT, "loop": 1.0, "n_goals": 1}


def pack_plans(plans: list[MotionPlan] | tuple[MotionPlan, ...], capacity: int,
               rows: int | None = None) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """``(P, K, FLOAT_WIDTH)`` float64 and ``(P, K, INT_WIDTH)`` int64 packed plans.

    Args:
        plans: The plans, one per row.
        capacity: ``K`` slots per row (at least each plan's obstacle count).
        rows: ``P`` (default ``len(plans)``); rows past the plans are empty.
    """
    packed, rows = [], len(plans) if rows is None else rows
    for layout, width, dtype in ((FLOAT_LAYOUT, FLOAT_WIDTH, np.float64),
                                 (INT_LAYOUT, INT_WIDTH, np.int64)):  # fmt: skip
        out = np.zeros((rows, capacity, width), dtype=dtype)
        for name, (a, b) in layout.items():
            out[..., a:b] = np.resize(np.ravel(_EMPTY.get(name, 0)), b - a)  # tiled per row
            for j, p in enumerate(plans):
                value = getattr(p, name)
                out[j, : len(value), a:b] = value.reshape(len(value), b - a)
        packed.append(out)
    return packed[0], packed[1]


def motion_params(social: SocialForceConfig, parts: tuple[bool, bool, bool]) -> MotionParams:
    """The kernels' scalars (``dt`` left 0: each step's launch sets it).

    Args:
        social: The pedestrians' social force.
        parts: ``(paths, crowd, movers)``, as :func:`~pcbf_gym.worlds.motion_math.advance`'s.
    """
    p = MotionParams()
    for name in ("tau", "strength", "range", "robot_strength", "robot_radius",
                 "max_speed_factor", "goal_radius"):  # fmt: skip
        setattr(p, name, wp.float64(getattr(social, name)))
    p.paths, p.crowd, p.movers = (wp.int32(int(v)) for v in parts)
    return p


class KernelMotion:
    """One world's moving obstacles, advanced by the kernels on the CPU (the single env).

    The launch is recorded once per step length, the inputs written into fixed arrays:
    a step costs one kernel launch, in place, and no argument packing.

    Args:
        plan: The world's motion plan.
        social: The pedestrians' social force.

    """

    def __init__(self, plan: MotionPlan, social: SocialForceConfig) -> None:
        require(isinstance(plan, MotionPlan), "plan", type(plan).__name__, "a MotionPlan")
        self.plan, k = plan, max(1, len(plan.model))
        floats, ints = pack_plans([plan], k)
        dev = "cpu"
        self._a = {"floats": wp.array(floats, dtype=wp.float64, device=dev),
                   "ints": wp.array(ints, dtype=wp.int64, device=dev),
                   "arena": wp.array(plan.arena[None], dtype=wp.float64, device=dev)}  # fmt: skip
        for name in ("pos", "vel", "cand", "v_try", "prev"):
            self._a[name] = wp.zeros((1, k, 2), dtype=wp.float64, device=dev)
        self._a["goal"] = wp.zeros((1, k), dtype=wp.int64, device=dev)
        self._a["elapsed"] = wp.zeros(1, dtype=wp.int64, device=dev)
        self._a["robot"] = wp.zeros((1, 2), dtype=wp.float64, device=dev)
        self._a["stepping"] = wp.ones(1, dtype=wp.bool, device=dev)
        self._np = {name: arr.numpy() for name, arr in self._a.items()}  # CPU: views
        self._params = motion_params(social, parts_of(plan.model))
        self._launches: tuple[float, wp.Launch] | None = None
        self._n = len(plan.model)
        self.reset()

    @property
    def pos(self) -> np.ndarray:
        """``(K, 2)`` float64 centres now, m, world frame (a view)."""
        return self._np["pos"][0, : self._n]

    @property
    def vel(self) -> np.ndarray:
        """``(K, 2)`` float64 velocities now, m/s (a view)."""
        return self._np["vel"][0, : self._n]

    def reset(self) -> None:
        """Back to time 0."""
        n = self._n
        self._np["pos"][0, :n], self._np["vel"][0, :n] = self.plan.pos0, self.plan.vel0
        self._np["goal"][:] = 0

    def step(self, elapsed: int, dt: float, robot_xy: np.ndarray) -> None:
        """Advance by ``dt`` (s) after ``elapsed`` steps; pedestrians avoid ``robot_xy`` (m).

        The step ends at ``(elapsed + 1) dt`` (:func:`step_end`, as the batched env's).
        """
        a, v = self._a, self._np
        v["elapsed"][0] = elapsed
        v["robot"][0] = robot_xy
        if self._launches is None or self._launches[0] != dt:
            self._params.dt = wp.float64(dt)
            launch = wp.launch(world_step_kernel, dim=1,
                               inputs=[a["floats"], a["ints"], a["arena"], a["elapsed"],
                                       a["robot"], a["stepping"], self._params],
                               outputs=[a["cand"], a["v_try"], a["prev"], a["pos"], a["vel"],
                                        a["goal"]],
                               device="cpu", record_cmd=True)  # fmt: skip
            self._launches = (dt, launch)
        self._launches[1].launch()
