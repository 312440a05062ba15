"""Warp statements of the kinematic Go2's hold motion (:mod:`pcbf_gym.robots.kinematic`).

Each function restates one numpy/float function of :mod:`~pcbf_gym.robots.kinematic`
for kernels (the tests check that they agree): :func:`arc_end_pose` is
``kinematic.arc_end_pose``, :func:`hold_step` one sub-time of ``kinematic.hold_poses``
(the exact arc of the lag's mean velocity over the sub-step, as ``_lag_means`` and
``_arc_chain`` chain them; without lag the arc from the hold's start, as the batched
``hold_poses`` computes it), and :func:`hold_pose` the pose at sub-time ``k``.

Nothing here validates input; the callers' typed wrappers do.
"""

from __future__ import annotations

import warp as wp

from pcbf_gym.robots.kinematic import SINC_SERIES_BELOW

__all__ = ["HoldMotion", "arc_end_pose", "hold_pose", "hold_step", "sinc"]

_SERIES_BELOW = wp.constant(SINC_SERIES_BELOW)


@wp.struct
class HoldMotion:
    """The motion of one hold of ``n`` sub-steps (``kinematic.hold_poses``' parameters).

    Attributes:
        sub_dt: Sub-step length ``duration / n``, s.
        n: Sub-times per hold.
        lag: 1 with a first-order lag (``tau > 0``), else 0.
        decay: ``kinematic.lag_gains(sub_dt, tau)[0]``.
        mean_gain: ``kinematic.lag_gains(sub_dt, tau)[1]``.
    """

    sub_dt: float
    n: int
    lag: int
    decay: float
    mean_gain: float


@wp.func
def sinc(x: float) -> float:
    """``sin(x)/x``, its Taylor series ``1 - x^2/6`` below ``SINC_SERIES_BELOW``."""
    if wp.abs(x) < _SERIES_BELOW:
        return 1.0 - x * x / 6.0
    return wp.sin(x) / x


@wp.func
def arc_end_pose(pose: wp.vec3, v: wp.vec3, dt: float) -> wp.vec3:
    """The pose ``(x, y, yaw)`` after the exact arc of velocity ``v`` held ``dt`` s."""
    theta = v[2] * dt
    s = dt * sinc(theta)
    half = sinc(0.5 * theta)
    k = dt * 0.5 * theta * half * half
    dx_r = s * v[0] - k * v[1]  # displacement in the start-of-step body frame
    dy_r = k * v[0] + s * v[1]
    c = wp.cos(pose[2])
    sn = wp.sin(pose[2])
    return wp.vec3(pose[0] + c * dx_r - sn * dy_r, pose[1] + sn * dx_r + c * dy_r, pose[2] + theta)


@wp.func
def hold_step(
    pose: wp.vec3, u: wp.vec3, v0: wp.vec3, k: int, gain: float, m: HoldMotion
) -> wp.vec3:
    """The pose at sub-time ``k >= 1`` of a hold of ``u`` from the pose at ``k - 1``.

    ``gain``: the lag's mean gain of sub-step ``k``, ``mean_gain decay^(k-1)``. Without
    lag the pose is the arc of ``u`` from the start over ``k sub_dt`` (``pose`` unused).
    """
    if m.lag == 0:
        return arc_end_pose(wp.vec3(0.0), u, m.sub_dt * float(k))
    return arc_end_pose(pose, u + (v0 - u) * gain, m.sub_dt)


@wp.func
def hold_pose(u: wp.vec3, v0: wp.vec3, k: int, m: HoldMotion) -> wp.vec3:
    """The pose at sub-time ``k >= 1`` of a hold of ``u`` from velocity ``v0``."""
    pose = wp.vec3(0.0)
    gain = float(m.mean_gain)
    first = wp.where(m.lag == 0, k, 1)  # without lag one arc reaches t_k
    for i in range(first, k + 1):
        pose = hold_step(pose, u, v0, i, gain, m)
        gain = gain * m.decay
    return pose
