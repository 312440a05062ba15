"""The motion models' formulas, written once for numpy and torch.

:func:`advance` moves every obstacle of ``N`` worlds (``K`` slots each, the
:class:`~pcbf_gym.worlds.motion.MotionPlan` fields with a leading batch axis) from time
``t - dt`` to ``t``. It is written against a small array namespace (:class:`Ops`):
:data:`NUMPY` here (the single env, :class:`MotionState`) and
:data:`pcbf_gym.vector.motion.TORCH` (the batched env on its device), so both envs run
the same float64 statements in the same order: their trajectories agree to rounding.
There is no branch on the data: every model is computed for every slot and selected
with ``where`` (a device step makes no host round trip).

One step (``dt``, s; lengths m, world frame W):

1. prescribed paths at ``t``: a loop's arc length ``s = fmod(speed t, loop)``, its
   segment (the number of segment ends ``<= s``) and the point on it; a circle's angle
   ``phase + omega t``;
2. pedestrians: the social force ``(v0 e - v) / tau + sum A exp(-gap / B) n`` (other
   discs, the robot's disc, the four walls), ``v += a dt``, speed capped at
   ``max_speed_factor v0``;
3. candidates: bouncers and pedestrians ``p + v dt``, paths their point at ``t``;
4. a bouncer or pedestrian whose candidate would overlap another disc (at that disc's
   candidate or current centre) or leave the arena more than it already does stays
   put: a bouncer reflects its velocity off the worst such contact, a pedestrian stops.
   So a pair's gap never drops below ``min(0, its gap before)``: discs that start apart
   never overlap (prescribed paths excepted: they do not yield);
5. a pedestrian within ``goal_radius`` of its goal takes the next one of its cycle.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from pcbf_gym.utils import checks
from pcbf_gym.worlds.motion import MODELS, MotionPlan, SocialForceConfig

__all__ = ["NUMPY", "MotionState", "Ops", "advance", "pair_mask", "parts_of"]

#: Exponent cap of the repulsion (``exp(50)``: far beyond any force that matters; keeps
#: deep overlaps and empty slots finite).
_EXP_CAP = 50.0
#: Smallest distance divided by (a normal of coincident centres is 0, not NaN).
_EPS = 1e-12


@dataclass(frozen=True)
class Ops:
    """The array functions :func:`advance` needs, for one array library.

    Attributes:
        where, sqrt, exp, sin, cos, fmod, stack, cat: As numpy's, on arrays.
        sum, any, argmin: Reductions over one axis (``axis`` index).
        gather: ``gather(x, idx)``: ``x[..., idx[...], :]``-like pick along axis
            ``idx.ndim`` (``x`` ``(..., W)`` or ``(..., W, 2)``, ``idx`` ``(...)`` int).
        clamp_max, clamp_min: Elementwise ``min(x, c)`` / ``max(x, c)`` with a scalar.
        minimum: Elementwise minimum of two arrays.
        inf: ``+inf`` as a scalar.
    """

    where: Any
    sqrt: Any
    exp: Any
    sin: Any
    cos: Any
    fmod: Any
    stack: Any
    cat: Any
    sum: Any
    any: Any
    argmin: Any
    gather: Any
    clamp_max: Any
    clamp_min: Any
    minimum: Any
    inf: float = float("inf")


def _np_gather(x: np.ndarray, idx: np.ndarray) -> np.ndarray:
    # advanced indexing: take_along_axis builds the same index with more overhead
    lead = np.ix_(*(np.arange(n) for n in idx.shape))
    return x[(*lead, idx)]


#: The numpy namespace.
NUMPY = Ops(
    where=np.where, sqrt=np.sqrt, exp=np.exp, sin=np.sin, cos=np.cos, fmod=np.fmod,
    stack=lambda xs, axis: np.stack(xs, axis=axis), cat=lambda xs, axis: np.concatenate(xs, axis),
    sum=lambda x, axis: x.sum(axis=axis), any=lambda x, axis: x.any(axis=axis),
    argmin=lambda x, axis: x.argmin(axis=axis), gather=_np_gather,
    clamp_max=np.minimum, clamp_min=np.maximum, minimum=np.minimum,
)  # fmt: skip


def _norm(ops: Ops, v: Any) -> Any:
    return ops.sqrt(ops.sum(v * v, -1))


def pair_mask(model: np.ndarray) -> np.ndarray:
    """``(N, K, K)`` bool: pairs ``(i, j)`` of distinct occupied slots (numpy)."""
    k = model.shape[-1]
    used = model != MODELS["none"]
    return used[..., :, None] & used[..., None, :] & ~np.eye(k, dtype=bool)


def parts_of(model: Any) -> tuple[bool, bool, bool]:
    """``advance``'s ``parts`` for slots of these model codes (any array of them)."""
    m = np.asarray(model)
    paths = bool(np.isin(m, (MODELS["waypoints"], MODELS["circle"])).any())
    crowd = bool((m == MODELS["crowd"]).any())
    return paths, crowd, crowd or bool((m == MODELS["bounce"]).any())


def advance(
    ops: Ops,
    plan: Mapping[str, Any],
    pos: Any,
    vel: Any,
    goal: Any,
    pairs: Any,
    t: Any,
    dt: float,
    robot_xy: Any,
    social: SocialForceConfig,
    parts: tuple[bool, bool, bool] = (True, True, True),
) -> tuple[Any, Any, Any]:
    """Move every obstacle from ``t - dt`` to ``t`` (module docstring).

    Args:
        ops: The array library (:data:`NUMPY` or the torch one).
        plan: The :attr:`MotionPlan.FIELDS` arrays with a leading ``(N, K)``, plus
            ``arena`` ``(N, 4)``.
        pos: ``(N, K, 2)`` float64 centres at ``t - dt``, m.
        vel: ``(N, K, 2)`` float64 velocities at ``t - dt``, m/s.
        goal: ``(N, K)`` int64 index of each pedestrian's current goal.
        pairs: ``(N, K, K)`` bool, :func:`pair_mask` of ``plan["model"]``.
        t: ``(N,)`` float64 time at the end of the step, s.
        dt: The step, s.
        robot_xy: ``(N, 2)`` float64 robot position the pedestrians avoid, m.
        social: The social force's parameters.
        parts: ``(paths, crowd, movers)``: whether any slot may follow a path, be a
            pedestrian, or be a bouncer or pedestrian; a part no slot needs is skipped
            (the same result: its values would not be selected).

    Returns:
        ``(pos, vel, goal)`` at ``t`` (new arrays of the input shapes).
    """
    model = plan["model"]
    is_bounce, is_crowd = model == MODELS["bounce"], model == MODELS["crowd"]
    is_path = (model == MODELS["waypoints"]) | (model == MODELS["circle"])
    mover = is_bounce | is_crowd
    paths, crowd, movers = parts
    tk = t[:, None]
    cand, v_next = pos, 0.0 * vel
    if paths:
        p_path, v_path = _paths(ops, plan, tk)
    if crowd:
        v_crowd, g = _social(ops, plan, pos, vel, goal, pairs, robot_xy, social, dt)
        v_try = ops.where(is_crowd[..., None], v_crowd, vel)
    else:
        v_try = vel
    if movers:
        cand = ops.where(mover[..., None], pos + v_try * dt, pos)
    if paths:
        cand = ops.where(is_path[..., None], p_path, cand)
    if movers:
        blocked, v_blocked = _contacts(ops, plan, pos, vel, cand, pairs, is_bounce)
        blocked = blocked & mover
        v_move = ops.where(blocked[..., None], v_blocked, v_try)
        v_next = ops.where(mover[..., None], v_move, v_next)
        cand = ops.where(blocked[..., None], pos, cand)
    if paths:
        v_next = ops.where(is_path[..., None], v_path, v_next)
    if crowd:  # 5. the pedestrians' next goals
        reached = is_crowd & (_norm(ops, g - cand) < social.goal_radius)
        goal = ops.where(reached, ops.fmod(goal + 1, plan["n_goals"]), goal)
    return cand, v_next, goal


def _paths(ops: Ops, plan: Mapping[str, Any], tk: Any) -> tuple[Any, Any]:
    """Step 1: ``(N, K, 2)`` points and velocities of loops and circles at ``tk`` ``(N, 1)``."""
    speed, is_way = plan["speed"], plan["model"] == MODELS["waypoints"]
    s = ops.fmod(speed * tk, plan["loop"])
    seg = ops.sum(plan["seg_end"] <= s[..., None], -1)
    a, b = ops.gather(plan["way_a"], seg), ops.gather(plan["way_b"], seg)
    length, end = ops.gather(plan["seg_len"], seg), ops.gather(plan["seg_end"], seg)
    frac = (s - (end - length)) / length
    p_way = a + frac[..., None] * (b - a)
    v_way = (speed / length)[..., None] * (b - a)
    ang = plan["phase"] + plan["omega"] * tk
    c, sn = ops.cos(ang), ops.sin(ang)
    p_circle = plan["center"] + plan["rho"][..., None] * ops.stack([c, sn], -1)
    v_circle = (plan["rho"] * plan["omega"])[..., None] * ops.stack([-sn, c], -1)
    return (ops.where(is_way[..., None], p_way, p_circle),
            ops.where(is_way[..., None], v_way, v_circle))  # fmt: skip


def _social(
    ops: Ops, plan: Mapping[str, Any], pos: Any, vel: Any, goal: Any, pairs: Any,
    robot_xy: Any, social: SocialForceConfig, dt: float,
) -> tuple[Any, Any]:  # fmt: skip
    """Step 2: the pedestrians' velocities after ``dt`` and their current goals."""
    r, speed = plan["radius"], plan["speed"]
    g = ops.gather(plan["way_a"], goal)
    to_goal = g - pos
    e = to_goal / ops.clamp_min(_norm(ops, to_goal), _EPS)[..., None]
    force = (speed[..., None] * e - vel) / social.tau
    diff = pos[:, :, None, :] - pos[:, None, :, :]
    dist = _norm(ops, diff)
    gap = dist - r[:, :, None] - r[:, None, :]
    push = social.strength * ops.exp(ops.clamp_max(-gap / social.range, _EXP_CAP))
    push = ops.where(pairs, push, 0.0)
    force = force + ops.sum((push / ops.clamp_min(dist, _EPS))[..., None] * diff, 2)
    to_robot = pos - robot_xy[:, None, :]
    d_robot = _norm(ops, to_robot)
    gap_robot = d_robot - r - social.robot_radius
    push_robot = social.robot_strength * ops.exp(ops.clamp_max(-gap_robot / social.range, _EXP_CAP))
    force = force + (push_robot / ops.clamp_min(d_robot, _EPS))[..., None] * to_robot
    walls = _wall_gaps(ops, pos, r, plan["arena"])
    wall_push = social.strength * ops.exp(ops.clamp_max(-walls / social.range, _EXP_CAP))
    force = force + ops.stack([wall_push[..., 0] - wall_push[..., 1],
                               wall_push[..., 2] - wall_push[..., 3]], -1)  # fmt: skip
    v_crowd = vel + force * dt
    cap = social.max_speed_factor * speed
    sp = _norm(ops, v_crowd)
    return v_crowd * ops.clamp_max(cap / ops.clamp_min(sp, _EPS), 1.0)[..., None], g


def _contacts(
    ops: Ops, plan: Mapping[str, Any], pos: Any, vel: Any, cand: Any, pairs: Any,
    is_bounce: Any,
) -> tuple[Any, Any]:  # fmt: skip
    """Step 4: which movers stay put, and their velocities if they do."""
    r = plan["radius"]
    rr = r[:, :, None] + r[:, None, :]
    gap = _norm(ops, pos[:, :, None, :] - pos[:, None, :, :]) - rr
    walls = _wall_gaps(ops, pos, r, plan["arena"])
    d_new = cand[:, :, None, :] - cand[:, None, :, :]
    d_old = cand[:, :, None, :] - pos[:, None, :, :]
    g_new, g_old = _norm(ops, d_new) - rr, _norm(ops, d_old) - rr
    w_new = _wall_gaps(ops, cand, r, plan["arena"])
    hit_new = pairs & (g_new < 0.0) & (g_new < gap)
    hit_old = pairs & (g_old < 0.0) & (g_old < gap)
    hit_wall = (w_new < 0.0) & (w_new < walls)
    score = ops.cat([ops.where(hit_new, g_new, ops.inf), ops.where(hit_old, g_old, ops.inf),
                     ops.where(hit_wall, w_new, ops.inf)], -1)  # fmt: skip
    blocked = ops.any(score < ops.inf, -1)
    normals = ops.cat([d_new / ops.clamp_min(_norm(ops, d_new), _EPS)[..., None],
                       d_old / ops.clamp_min(_norm(ops, d_old), _EPS)[..., None],
                       _wall_normals(ops, w_new)], -2)  # fmt: skip
    n = ops.gather(normals, ops.argmin(score, -1))
    vn = ops.sum(vel * n, -1)
    reflected = vel - (2.0 * ops.clamp_max(vn, 0.0))[..., None] * n
    return blocked, ops.where(is_bounce[..., None], reflected, 0.0 * vel)


def _wall_gaps(ops: Ops, p: Any, r: Any, arena: Any) -> Any:
    """``(N, K, 4)`` gaps of each disc to the walls xmin, xmax, ymin, ymax, m."""
    x, y = p[..., 0], p[..., 1]
    box = arena[:, None, :]
    return ops.stack([x - r - box[..., 0], box[..., 1] - x - r,
                      y - r - box[..., 2], box[..., 3] - y - r], -1)  # fmt: skip


def _wall_normals(ops: Ops, like: Any) -> Any:
    """``(N, K, 4, 2)`` inward unit normals of the four walls (shaped like ``like``)."""
    one, zero = 0.0 * like[..., 0] + 1.0, 0.0 * like[..., 0]
    return ops.stack([ops.stack([one, zero], -1), ops.stack([-one, zero], -1),
                      ops.stack([zero, one], -1), ops.stack([zero, -one], -1)], -2)  # fmt: skip


class MotionState:
    """One world's moving obstacles, advanced with numpy (the single env).

    Args:
        plan: The world's motion plan.
        social: The pedestrians' social force.

    Attributes:
        pos: ``(K, 2)`` float64 centres now, m, world frame.
        vel: ``(K, 2)`` float64 velocities now, m/s.
    """

    def __init__(self, plan: MotionPlan, social: SocialForceConfig) -> None:
        checks.require(isinstance(plan, MotionPlan), "plan", type(plan).__name__, "a MotionPlan")
        self.plan, self.social = plan, social
        self._arrays = {k: v[None] for k, v in plan.arrays().items()}
        self._arrays["arena"] = plan.arena[None]
        self._pairs = pair_mask(self._arrays["model"])
        self._parts = parts_of(plan.model)
        self.reset()

    def reset(self) -> None:
        """Back to time 0."""
        self.pos = self.plan.pos0.copy()
        self.vel = self.plan.vel0.copy()
        self._goal = np.zeros((1, len(self.pos)), dtype=np.int64)

    def step(self, t: float, dt: float, robot_xy: Any) -> None:
        """Advance to time ``t`` (s) from ``t - dt``; pedestrians avoid ``robot_xy`` (m)."""
        robot = np.asarray(robot_xy, dtype=np.float64).reshape(1, 2)
        pos, vel, self._goal = advance(NUMPY, self._arrays, self.pos[None], self.vel[None],
                                       self._goal, self._pairs, np.array([float(t)]), float(dt),
                                       robot, self.social, self._parts)  # fmt: skip
        self.pos, self.vel = pos[0], vel[0]
