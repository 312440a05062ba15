"""Warp statement of the hold check's screen (:mod:`pcbf_gym.cbf.hold_screen`).

:func:`screen_lower` and :func:`keep_radius_sq` restate ``hold_screen.screen_lower``
and ``hold_screen.keep_radius`` for one env in float32 (the tests compare them);
``intersample_kernels.secure_kernel`` passes an env whose bound clears the hold's bound
without evaluating its hold, and evaluates the others' pass test on the points within
the keep radius. Nothing here validates input.
"""

from __future__ import annotations

import warp as wp

import pcbf_gym.cbf.vessel_kernels as K
import pcbf_gym.cbf.vessel_math as vessel_math
from pcbf_gym.cbf.hold_screen import Screen

__all__ = ["ScreenParams", "hull_top", "keep_radius_sq", "screen_lower", "screen_params",
           "travel_turn"]  # fmt: skip


@wp.struct
class ScreenParams:
    """``hold_screen.Screen``'s constants as the kernels read them.

    Attributes:
        dt: Hold length, s.
        radius: ``Screen.radius``, m.
        inv_min_axis: ``1 / Screen.min_axis``, 1/m.
        center_xy: ``Screen.center_xy``, m.
        motion_weight: ``Screen.motion_weight`` (0 for static points).
        cutoff: ``vessel_math.WEIGHT_CUTOFF * delta``: growth above the least by more
            than this weighs exactly 0.
    """

    dt: float
    radius: float
    inv_min_axis: float
    center_xy: float
    motion_weight: float
    cutoff: float


def screen_params(sc: Screen) -> ScreenParams:
    """The kernels' struct of ``sc``.

    ``order``, ``beta``, ``delta`` and the softmin mode come from the Vessel's own
    ``VesselParams``.
    """
    p = ScreenParams()
    p.dt, p.radius, p.inv_min_axis = sc.dt, sc.radius, 1.0 / sc.min_axis
    p.center_xy, p.motion_weight = sc.center_xy, sc.motion_weight
    p.cutoff = vessel_math.WEIGHT_CUTOFF * sc.delta
    return p


@wp.func
def hull_top(u: wp.vec3, v0: wp.vec3) -> wp.vec3:
    """Largest ``|component|`` of ``u`` and ``v0`` (``hold_screen.hull_top`` of the two)."""
    return wp.vec3(wp.max(wp.abs(u[0]), wp.abs(v0[0])), wp.max(wp.abs(u[1]), wp.abs(v0[1])),
                   wp.max(wp.abs(u[2]), wp.abs(v0[2])))  # fmt: skip


@wp.func
def travel_turn(top: wp.vec3, sp: ScreenParams) -> wp.vec2:
    """``(T, Theta)``: the most distance (m) and yaw (rad) of a hold within ``top``."""
    return wp.vec2(sp.dt * wp.sqrt(top[0] * top[0] + top[1] * top[1]), sp.dt * top[2])


@wp.func
def screen_lower(
    alpha_min: float, count: float, top: wp.vec3, sp: ScreenParams, v: K.VesselParams
) -> float:
    """Lower bound of ``min h`` over every hold within ``top`` (``hold_screen.screen_lower``).

    ``top``: bounds of ``|vx|``, ``|vy|``, ``|wz|`` over the hold; ``count``: the cloud's
    valid points. ``+inf`` for an empty cloud, NaN where ``alpha_min`` is.
    """
    if count == 0.0:
        return float(wp.inf)
    d2 = 2.0 * float(v.order)
    tt = travel_turn(top, sp)
    travel = tt[0]
    turn = tt[1]
    k = 1.0 - turn * sp.radius * sp.inv_min_axis
    s_min = wp.pow(alpha_min, 1.0 / d2)
    s_low = wp.max(k * s_min - (travel + turn * sp.center_xy) * sp.inv_min_axis, 0.0)
    w = sp.motion_weight
    s_eff = wp.max(s_low, (d2 - 1.0) * w / d2)
    if wp.isnan(s_min):  # wp.max would drop the NaN
        s_eff = s_min
    lower = K.int_pow(s_eff, 2 * v.order) - w * K.int_pow(s_eff, 2 * v.order - 1) - v.beta
    if v.mean_mode == 0:  # the "sum" softmin lies up to delta ln N below the minimum
        lower -= v.delta * wp.log(count)
    return lower


@wp.func
def keep_radius_sq(
    alpha_min: float, r0: float, top: wp.vec3, sp: ScreenParams, v: K.VesselParams
) -> float:
    """``hold_screen.keep_radius`` squared, m^2: no point beyond it changes ``h``.

    Over the holds within ``top``; ``r0``: the critical point's planar distance, m.
    """
    d2 = 2.0 * float(v.order)
    tt = travel_turn(top, sp)
    travel = tt[0]
    turn = tt[1]
    high = wp.pow(wp.pow(alpha_min, 1.0 / d2) + (travel + turn * r0) * sp.inv_min_axis, d2)
    r = (wp.pow(high + sp.cutoff, 1.0 / d2) + sp.motion_weight) * sp.radius + sp.center_xy
    r = r + travel
    return r * r
