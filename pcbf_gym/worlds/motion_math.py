"""The motion models' formulas in numpy (float64): the reference the kernels follow.

:func:`advance` moves every obstacle of ``N`` worlds (``K`` slots each, the
:class:`~pcbf_gym.worlds.motion.MotionPlan` fields with a leading batch axis) from time
``t - dt`` to ``t`` (:class:`MotionState` runs it for one world). The Warp kernels that
both envs run (:mod:`pcbf_gym.worlds.motion_kernels`: the single env's one world on the
CPU, the batched env's N on its device) restate each statement per slot, in the same
order; a test keeps them within 1e-9 m of this module over 200 steps. Here the
formulas read as array code, on every slot at once, selected with ``where``.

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

import functools
from collections.abc import Mapping
from typing import Any

import numpy as np

from pcbf_gym.utils import checks
from pcbf_gym.worlds.motion import MODELS, MotionPlan, SocialForceConfig

__all__ = ["WALL_NORMALS", "MotionState", "advance", "derived", "parts_of"]

#: Exponent cap of the repulsion (``exp(50)``: far beyond any force that matters; keeps
#: deep overlaps and empty slots finite).
_EXP_CAP = 50.0
#: Smallest distance divided by (a normal of coincident centres is 0, not NaN).
_EPS = 1e-12


@functools.lru_cache(maxsize=64)
def _lead_index(shape: tuple[int, ...]) -> tuple[np.ndarray, ...]:
    return np.ix_(*(np.arange(n) for n in shape))


def _gather(x: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """``x[..., idx[...], :]`` along axis ``idx.ndim``.

    A cached lead index: cheaper than ``take_along_axis`` for these small arrays.
    """
    return x[(*_lead_index(idx.shape), idx)]


#: ``(4, 2)`` inward unit normals of the walls xmin, ymin, xmax, ymax (``plan["walls"]``).
WALL_NORMALS = ((1.0, 0.0), (0.0, 1.0), (-1.0, 0.0), (0.0, -1.0))


def _norm(v: Any) -> Any:
    return np.hypot(v[..., 0], v[..., 1])


def derived(model: Any, radius: Any, eye: Any) -> dict[str, Any]:
    """What every step of a plan reads, computed once per plan.

    Args:
        model: ``(N, K)`` int64 model codes.
        radius: ``(N, K)`` float64 disc radii, m.
        eye: ``(K, K)`` bool identity.

    Returns:
        The ``(N, K)`` bool model masks ``is_bounce``, ``is_crowd``, ``is_path``,
        ``is_way`` and ``mover`` (bounce or crowd), ``rr`` ``(N, K, K)`` radius sums
        (m) and ``pairs`` ``(N, K, K)`` bool, the pairs of distinct occupied slots.
    """
    used = model != MODELS["none"]
    is_bounce, is_crowd = model == MODELS["bounce"], model == MODELS["crowd"]
    is_way = model == MODELS["waypoints"]
    return {"is_bounce": is_bounce, "is_crowd": is_crowd,
            "is_path": is_way | (model == MODELS["circle"]), "is_way": is_way,
            "mover": is_bounce | is_crowd, "rr": radius[:, :, None] + radius[:, None, :],
            "pairs": used[:, :, None] & used[:, None, :] & ~eye}  # fmt: skip


def parts_of(model: Any) -> tuple[bool, bool, bool]:
    """``advance``'s ``parts`` for slots of these model codes (any array of them)."""
    m = np.asarray(model)
    paths = bool(np.isin(m, (MODELS["waypoints"], MODELS["circle"])).any())
    crowd = bool((m == MODELS["crowd"]).any())
    return paths, crowd, crowd or bool((m == MODELS["bounce"]).any())


def advance(
    plan: Mapping[str, Any],
    pos: Any,
    vel: Any,
    goal: Any,
    t: Any,
    dt: float,
    robot_xy: Any,
    social: SocialForceConfig,
    parts: tuple[bool, bool, bool] = (True, True, True),
) -> tuple[Any, Any, Any]:
    """Move every obstacle from ``t - dt`` to ``t`` (module docstring).

    Args:
        plan: The :attr:`MotionPlan.FIELDS` arrays with a leading ``(N, K)``, plus
            ``arena`` ``(N, 4)``, ``walls`` :data:`WALL_NORMALS` ``(4, 2)`` and the
            :func:`derived` arrays.
        pos: ``(N, K, 2)`` float64 centres at ``t - dt``, m.
        vel: ``(N, K, 2)`` float64 velocities at ``t - dt``, m/s.
        goal: ``(N, K)`` int64 index of each pedestrian's current goal.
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
    r, pairs, rr = plan["radius"], plan["pairs"], plan["rr"]
    is_bounce, is_crowd, is_path = plan["is_bounce"], plan["is_crowd"], plan["is_path"]
    mover = plan["mover"]
    paths, crowd, movers = parts
    zero = 0.0 * vel
    cand, v_next = pos, zero
    if crowd or movers:
        diff = pos[:, :, None, :] - pos[:, None, :, :]
        dist = _norm(diff)
        gap = dist - rr
        walls = _wall_gaps(pos, r, plan["arena"])
    v_try = vel
    if crowd:
        v_crowd, g = _social(plan, pos, vel, goal, pairs, robot_xy, social, dt,
                             (diff, dist, gap, walls))  # fmt: skip
        v_try = np.where(is_crowd[..., None], v_crowd, vel)
    if movers:
        cand = np.where(mover[..., None], pos + v_try * dt, pos)
    if paths:
        p_path, v_path = _paths(plan, t[:, None])
        cand = np.where(is_path[..., None], p_path, cand)
    if movers:
        blocked, v_blocked = _contacts(plan, pos, vel, cand, pairs, rr, gap, walls)
        blocked = blocked & mover
        v_move = np.where(blocked[..., None], np.where(is_bounce[..., None], v_blocked, zero),
                           v_try)  # fmt: skip
        v_next = np.where(mover[..., None], v_move, v_next)
        cand = np.where(blocked[..., None], pos, cand)
    if paths:
        v_next = np.where(is_path[..., None], v_path, v_next)
    if crowd:  # 5. the pedestrians' next goals
        reached = is_crowd & (_norm(g - cand) < social.goal_radius)
        goal = np.where(reached, np.fmod(goal + 1, plan["n_goals"]), goal)
    return cand, v_next, goal


def _paths(plan: Mapping[str, Any], tk: Any) -> tuple[Any, Any]:
    """Step 1: ``(N, K, 2)`` points and velocities of loops and circles at ``tk`` ``(N, 1)``."""
    speed, is_way = plan["speed"], plan["is_way"]
    seg = plan["seg"]
    s = np.fmod(speed * tk, plan["loop"])
    k = (seg[..., 5] <= s[..., None]).sum(axis=-1)
    cur = _gather(seg, k)  # (N, K, 6): a, b, length, end
    a, ab, length = cur[..., 0:2], cur[..., 2:4] - cur[..., 0:2], cur[..., 4]
    frac = (s - (cur[..., 5] - length)) / length
    p_way = a + frac[..., None] * ab
    v_way = (speed / length)[..., None] * ab
    ang = plan["phase"] + plan["omega"] * tk
    c, sn = np.cos(ang), np.sin(ang)
    p_circle = plan["center"] + plan["rho"][..., None] * np.stack([c, sn], axis=-1)
    v_circle = (plan["rho"] * plan["omega"])[..., None] * np.stack([-sn, c], axis=-1)
    return (np.where(is_way[..., None], p_way, p_circle),
            np.where(is_way[..., None], v_way, v_circle))  # fmt: skip


def _social(
    plan: Mapping[str, Any], pos: Any, vel: Any, goal: Any, pairs: Any,
    robot_xy: Any, social: SocialForceConfig, dt: float, near: tuple[Any, Any, Any, Any],
) -> tuple[Any, Any]:  # fmt: skip
    """Step 2: the pedestrians' velocities after ``dt`` and their current goals.

    ``near``: the pairs' ``(diff, dist, gap)`` and the walls' gaps at ``pos``.
    """
    r, speed = plan["radius"], plan["speed"]
    diff, dist, gap, walls = near
    g = _gather(plan["seg"], goal)[..., 0:2]
    to_goal = g - pos
    e = to_goal / np.maximum(_norm(to_goal), _EPS)[..., None]
    force = (speed[..., None] * e - vel) / social.tau
    push = social.strength * np.exp(np.minimum(-gap / social.range, _EXP_CAP))
    push = np.where(pairs, push / np.maximum(dist, _EPS), 0.0)
    force = force + (push[..., None] * diff).sum(axis=2)
    to_robot = pos - robot_xy[:, None, :]
    d_robot = _norm(to_robot)
    x = np.minimum((r + social.robot_radius - d_robot) / social.range, _EXP_CAP)
    push_robot = social.robot_strength * np.exp(x) / np.maximum(d_robot, _EPS)
    wall = social.strength * np.exp(np.minimum(-walls / social.range, _EXP_CAP))
    force = force + push_robot[..., None] * to_robot + (wall[..., 0:2] - wall[..., 2:4])
    v_crowd = vel + force * dt
    cap = social.max_speed_factor * speed
    scale = np.minimum(cap / np.maximum(_norm(v_crowd), _EPS), 1.0)
    return v_crowd * scale[..., None], g


def _contacts(
    plan: Mapping[str, Any], pos: Any, vel: Any, cand: Any, pairs: Any,
    rr: Any, gap: Any, walls: Any,
) -> tuple[Any, Any]:  # fmt: skip
    """Step 4: which slots' candidates hit something, and their reflected velocities.

    ``rr``: the pairs' radius sums; ``gap``, ``walls``: the pair and wall gaps at ``pos``.
    """
    d_new = cand[:, :, None, :] - cand[:, None, :, :]
    d_old = cand[:, :, None, :] - pos[:, None, :, :]
    g_new, g_old = _norm(d_new) - rr, _norm(d_old) - rr
    w_new = _wall_gaps(cand, plan["radius"], plan["arena"])
    inf = np.inf
    score = np.concatenate([np.where(pairs & (g_new < 0.0) & (g_new < gap), g_new, inf),
                     np.where(pairs & (g_old < 0.0) & (g_old < gap), g_old, inf),
                     np.where((w_new < 0.0) & (w_new < walls), w_new, inf)], -1)  # fmt: skip
    blocked = (score < inf).any(axis=-1)
    # the worst contact's direction (away from the other disc, or the wall's normal)
    normals = 0.0 * w_new[..., None] + plan["walls"]
    away = _gather(np.concatenate([d_new, d_old, normals], -2), score.argmin(axis=-1))
    n = away / np.maximum(_norm(away), _EPS)[..., None]
    vn = (vel * n).sum(axis=-1)
    return blocked, vel - (2.0 * np.minimum(vn, 0.0))[..., None] * n


def _wall_gaps(p: Any, r: Any, arena: Any) -> Any:
    """``(N, K, 4)`` gaps of each disc to the walls xmin, ymin, xmax, ymax, m."""
    box = arena[:, None, :]
    rk = r[..., None]
    return np.concatenate([p - rk - box[..., 0::2], box[..., 1::2] - p - rk], -1)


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
        self._arrays["walls"] = np.array(WALL_NORMALS)
        k = len(plan.model)
        self._arrays |= derived(self._arrays["model"], self._arrays["radius"],
                                np.eye(k, dtype=bool))  # fmt: skip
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
        pos, vel, self._goal = advance(self._arrays, self.pos[None], self.vel[None],
                                       self._goal, np.array([float(t)]), float(dt),
                                       robot, self.social, self._parts)  # fmt: skip
        self.pos, self.vel = pos[0], vel[0]
