"""Warp kernel of ``MarinerSubgoalVec``'s update on the device (``B`` envs at once).

:data:`subgoal_batch_kernel` runs after the scale kernels of
:mod:`pcbf_gym.planning.mariner_kernels` (told which envs are due): per env, the
schedule's restart, the single wrapper's candidates and committed choice
(:func:`~pcbf_gym.planning.mariner_kernels.commit_index`, the same function as
``subgoal_kernel``'s), the world-frame subgoal it holds, and its body-frame view.
:func:`to_world_xy` and :func:`to_body_xy` restate :mod:`pcbf_gym.utils.frames` in
float64; the tests check that both agree. Nothing here validates input.
"""

from __future__ import annotations

import warp as wp

from pcbf_gym.planning.mariner_kernels import candidate_goal, commit_index, needle_tip, tip3
from pcbf_gym.planning.mariner_types import (
    STATUS_NO_VALID_NEEDLE,
    STATUS_NONFINITE_POINT,
    STATUS_NONFINITE_TARGET,
    STATUS_OK,
)
from pcbf_gym.utils.warp_init import forward_only

forward_only(__name__)  # no kernel here is differentiated (see MODULE_OPTIONS)


@wp.func
def to_world_xy(p_b: wp.vec2d, pose: wp.vec3d) -> wp.vec2d:
    """``pcbf_gym.utils.frames.to_world`` of one point: body frame of ``pose`` to world."""
    c = wp.cos(pose[2])
    s = wp.sin(pose[2])
    return wp.vec2d(pose[0] + c * p_b[0] - s * p_b[1], pose[1] + s * p_b[0] + c * p_b[1])


@wp.func
def to_body_xy(p_w: wp.vec2d, pose: wp.vec3d) -> wp.vec2d:
    """``pcbf_gym.utils.frames.to_body`` of one point: world to the body frame of ``pose``."""
    c = wp.cos(pose[2])
    s = wp.sin(pose[2])
    dx = p_w[0] - pose[0]
    dy = p_w[1] - pose[1]
    return wp.vec2d(c * dx + s * dy, -s * dx + c * dy)


@wp.struct
class SubgoalState:
    """Per-env state of ``MarinerSubgoalVec`` on the device, written in place.

    ``subgoal_w`` ``(B,)`` vec2d m world frame and ``heading_w`` ``(B,)`` float64 rad
    world frame (NaN: no previous choice) persist between updates; ``index``,
    ``status`` and ``tips`` ``(B, n)`` vec3 (m, body frame) are those of each env's
    last update; ``subgoal_b`` ``(B,)`` vec2d is this step's subgoal, m, body frame.
    """

    subgoal_w: wp.array(dtype=wp.vec2d)
    heading_w: wp.array(dtype=wp.float64)
    index: wp.array(dtype=int)
    status: wp.array(dtype=int)
    tips: wp.array2d(dtype=wp.vec3)
    subgoal_b: wp.array(dtype=wp.vec2d)


@wp.struct
class SubgoalRule:
    """The needles and the wrapper's choice rule, as :func:`commit_index` reads them.

    ``angles`` float32 and ``angles64`` float64 rad, body frame; ``a``, ``s_min``;
    ``segment`` (``selection == "segment"``) and ``switch_margin`` m.
    """

    dirs: wp.array(dtype=wp.vec2)
    angles: wp.array(dtype=float)
    angles64: wp.array(dtype=wp.float64)
    a: float
    s_min: float
    segment: int
    switch_margin: float


@wp.kernel
def subgoal_batch_kernel(
    scales: wp.array2d(dtype=float),
    bad: wp.array(dtype=int),
    target: wp.array2d(dtype=float),
    pose: wp.array(dtype=wp.vec3d),
    fresh: wp.array(dtype=wp.uint8),
    due: wp.array(dtype=wp.uint8),
    rule: SubgoalRule,
    state: SubgoalState,
):
    """``MarinerSubgoal``'s update of env ``e`` after the scale kernels, in place.

    A ``fresh`` env (just reset) restarts at its own position with no heading; a
    ``due`` env takes its tips, :func:`commit_index`'s needle (the previous heading
    carried into the current body frame in float64, as the single wrapper does) and,
    when one is valid, its candidate as the new world-frame subgoal and heading; an
    env with a non-finite valid point (``bad``) or target keeps its subgoal, with
    ``index = -1`` and the status code. Every env's ``subgoal_b`` is then its
    world subgoal seen from its ``pose`` ``(x, y, yaw)`` (m, m, rad, world frame).
    """
    e = wp.tid()
    q = pose[e]
    if fresh[e] != wp.uint8(0):
        state.subgoal_w[e] = wp.vec2d(q[0], q[1])
        state.heading_w[e] = wp.float64(wp.nan)
    if due[e] != wp.uint8(0):
        a = rule.a
        for i in range(rule.dirs.shape[0]):
            state.tips[e, i] = tip3(needle_tip(rule.dirs[i], scales[e, i], a))
        target_xy = wp.vec2(target[e, 0], target[e, 1])
        index = int(-1)
        status = STATUS_OK
        if bad[e] != 0:
            status = STATUS_NONFINITE_POINT
        elif not (wp.isfinite(target_xy[0]) and wp.isfinite(target_xy[1])):
            status = STATUS_NONFINITE_TARGET
        else:
            h = state.heading_w[e]
            has_heading = int(0)
            heading_b = float(0.0)
            if not wp.isnan(h):
                has_heading = 1
                heading_b = float(h - q[2])
            index = commit_index(
                scales, e, rule.dirs, rule.angles, a, rule.s_min, target_xy, heading_b,
                has_heading, rule.segment, rule.switch_margin,
            )  # fmt: skip
            if index < 0:
                status = STATUS_NO_VALID_NEEDLE
        if index >= 0:
            g = candidate_goal(rule.dirs[index], scales[e, index], a, target_xy, rule.segment)
            state.subgoal_w[e] = to_world_xy(wp.vec2d(g), q)
            state.heading_w[e] = rule.angles64[index] + q[2]
        state.index[e] = index
        state.status[e] = status
    state.subgoal_b[e] = to_body_xy(state.subgoal_w[e], q)
