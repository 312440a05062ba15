"""The hold check's screen: a bound on ``min h`` over a hold from the sample alone.

:class:`~pcbf_gym.cbf.intersample.HoldCheck` evaluates the Vessel at every sub-time of a
candidate command's hold; far from everything that costs ``n`` passes over the cloud for
an answer known in advance. The screen bounds the answer from below with the least
growth value at the sample and the commands' sizes, so an env whose bound clears the
margin passes without any evaluation (and, for a numpy Vessel, the radius beyond which
no point matters lets the evaluation skip the rest).

**The bound.** Over a hold a static point moves in the body frame by at most
``D_j = T + Theta r_j``: ``T = dt hypot(top_x, top_y)`` and ``Theta = dt top_z`` bound
the distance travelled and the yaw turned by every command and lagged mix in the
per-component hull of the commands (``top``: the hull's largest ``|component|``; a
lagged velocity is a convex mix of the command and the start velocity, so it stays in
that hull), and ``r_j`` is the point's planar distance from the body origin. Its Vessel
norm ``s_j = alpha_j^(1/2d)`` then changes by at most ``D_j / a_min`` (the smaller
planar semi-axis). With ``r_j <= s_j R + |c_xy|`` (``R = hypot(a, b)``, ``c`` the
Vessel's centre) every point keeps

    s >= s_low = max(k s_min - (T + Theta |c_xy|) / a_min, 0),   k = 1 - Theta R / a_min

from the least norm ``s_min`` alone. A point that may itself move by ``r`` (moving
points, ``obstacle_speed > 0``) is evaluated at ``alpha - r |grad alpha|``
(:func:`~pcbf_gym.cbf.vessel_math.growth_lower`), and ``|grad alpha| <= 2d s^(2d-1) /
c_min`` (``c_min``: the least semi-axis), so a point of norm ``s`` is worth at least
``s^2d - w s^(2d-1)`` with ``w = 2d r_max / c_min``; that is least at ``s* = (2d-1) w /
2d`` and grows beyond it, hence

    min h >= f(max(s_low, s*)) - beta,   f(s) = s^2d - w s^(2d-1)

less ``delta ln N`` for the ``"sum"`` softmin (which lies that far below the minimum;
the paper's ``"mean"`` softmin never lies below it).

**The radius that matters.** The sample's critical point (norm ``s_min``, planar
distance ``r0``) bounds the least growth value at every sub-time from above by ``U =
(s_min + (T + Theta r0) / a_min)^2d``; a point farther than ``(U + cutoff)^(1/2d) + w)
R + |c_xy| + T`` from the body origin (rotation keeps that distance) never comes within
the softmin cutoff of it (``vessel_math.WEIGHT_CUTOFF delta``) and adds an exact 0 to
every weight sum.

:func:`screen_lower` and :func:`keep_radius` are the numpy statement;
``hold_screen_kernels.screen_lower`` restates the bound in float32 for the device check
(the tests compare them).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

import pcbf_gym.cbf.vessel_math as vessel_math
from pcbf_gym.utils.checks import positive, require

__all__ = ["Screen", "hull_top", "keep_radius", "screen_lower"]


@dataclass(frozen=True)
class Screen:
    """The constants of the screen of one Vessel and hold (module docstring).

    Attributes:
        dt: Hold length, s (> 0).
        semi_axes: The Vessel's ``(a, b, c)``, m (each > 0).
        center_xy: Planar distance of the Vessel's centre from the body origin, m (>= 0).
        order: The Vessel's order ``d`` (>= 1).
        beta: The Vessel's ``beta``.
        delta: Softmin temperature (> 0).
        softmin: ``"mean"`` or ``"sum"`` (``vessel_math.SOFTMIN_MODES``).
        reach: How far a point may move before the hold's last sub-time, m (>= 0; 0
            for static points).
    """

    dt: float
    semi_axes: tuple[float, float, float]
    center_xy: float
    order: int
    beta: float
    delta: float
    softmin: str
    reach: float = 0.0

    def __post_init__(self) -> None:
        positive("dt", self.dt)
        positive("delta", self.delta)
        axes = tuple(float(a) for a in self.semi_axes)
        require(len(axes) == 3 and min(axes) > 0.0, "semi_axes", self.semi_axes,
                "3 positive lengths")  # fmt: skip
        require(int(self.order) == self.order and self.order >= 1, "order", self.order,
                "an integer >= 1")  # fmt: skip
        require(self.softmin in vessel_math.SOFTMIN_MODES, "softmin", self.softmin,
                f"one of {vessel_math.SOFTMIN_MODES}")  # fmt: skip
        require(np.isfinite(self.center_xy) and self.center_xy >= 0.0, "center_xy",
                self.center_xy, "a finite distance >= 0")  # fmt: skip
        require(np.isfinite(self.reach) and self.reach >= 0.0, "reach", self.reach,
                "a finite distance >= 0")  # fmt: skip

    @property
    def min_axis(self) -> float:
        """The smaller planar semi-axis ``a_min``, m."""
        return min(self.semi_axes[:2])

    @property
    def radius(self) -> float:
        """``R = hypot(a, b)``: planar distance per unit of Vessel norm, m."""
        return float(np.hypot(*self.semi_axes[:2]))

    @property
    def motion_weight(self) -> float:
        """``w = 2d reach / c_min``: norm a moving point may lose (0 for static points)."""
        return 2 * self.order * self.reach / min(self.semi_axes)


def hull_top(hull: list[NDArray[np.float64]]) -> NDArray[np.float64]:
    """``(B, 3)`` largest ``|component|`` over ``hull``'s ``(B, 3)`` commands/velocities."""
    return np.max(np.abs(np.stack(hull)), axis=0)


def _travel_turn(top: NDArray[np.float64], sc: Screen) -> tuple[NDArray, NDArray]:
    """``(T, Theta)``: the most distance (m) and yaw (rad) of a hold within ``top``."""
    return sc.dt * np.hypot(top[..., 0], top[..., 1]), sc.dt * top[..., 2]


def screen_lower(
    alpha_min: NDArray[np.float64], counts: NDArray[np.int64], top: NDArray[np.float64], sc: Screen
) -> NDArray[np.float64]:
    """``(B,)`` lower bound of ``min h`` over every hold within ``top`` (module docstring).

    ``+inf`` for an empty cloud, NaN where ``alpha_min`` is (a point not finite).

    Args:
        alpha_min: ``(B,)`` least growth value of each cloud at the sample.
        counts: ``(B,)`` valid points per cloud (the ``"sum"`` softmin's ``N``).
        top: ``(B, 3)`` bounds of ``|vx|`` (m/s), ``|vy|`` (m/s), ``|wz|`` (rad/s).
        sc: The screen's constants.
    """
    d2 = 2 * sc.order
    travel, turn = _travel_turn(top, sc)
    k = 1.0 - turn * sc.radius / sc.min_axis
    empty = np.asarray(counts) == 0
    s_min = np.where(empty, 0.0, alpha_min) ** (1.0 / d2)
    s_low = np.maximum(k * s_min - (travel + turn * sc.center_xy) / sc.min_axis, 0.0)
    w = sc.motion_weight
    s_eff = np.maximum(s_low, (d2 - 1) * w / d2)
    lower = s_eff**d2 - w * s_eff ** (d2 - 1) - sc.beta
    if sc.softmin == "sum":
        lower = lower - sc.delta * np.log(np.maximum(counts, 1))
    return np.where(empty, np.inf, lower)


def keep_radius(
    alpha_min: NDArray[np.float64], r0: NDArray[np.float64], top: NDArray[np.float64], sc: Screen
) -> NDArray[np.float64]:
    """``(B,)`` planar distance (m) beyond which no point changes ``h`` over the holds.

    Args:
        alpha_min: ``(B,)`` least growth value at the sample.
        r0: ``(B,)`` planar distance of that critical point from the body origin, m.
        top: ``(B, 3)`` as :func:`screen_lower`.
        sc: The screen's constants.
    """
    d2 = 2 * sc.order
    travel, turn = _travel_turn(top, sc)
    high = (alpha_min ** (1.0 / d2) + (travel + turn * r0) / sc.min_axis) ** d2
    cutoff = vessel_math.WEIGHT_CUTOFF * sc.delta
    return ((high + cutoff) ** (1.0 / d2) + sc.motion_weight) * sc.radius + sc.center_xy + travel
