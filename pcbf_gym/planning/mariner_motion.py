"""Mariner among moving points: each needle checked against where its points can be.

With ``kappa = v / v_p`` (``MarinerConfig.inflation``: the obstacle speed bound over
the speed the robot previews a needle at), the robot travels a needle from its centre
at ``v_p``: it is at needle-frame ``x' = s`` at time ``t = s / v_p``, and by then a
point may have moved ``v t = kappa s`` in any planar direction. The point can first
meet the needle where the disc it may cover reaches the needle's strip
``|y'| <= h`` (``h = w^(1/d)``, the needle's half width at the point's height, at most
``b``) at the robot's own position:

    s_e = min { s >= 0 : (x' - s)^2 + max(0, |y'| - h)^2 <= (kappa s)^2 }

(the smaller root of a quadratic, :func:`meeting_distance`; a point ahead inside the
strip meets the robot head-on at ``s_e = x' / (1 + kappa)``). The pair is evaluated at
the corner of the disc it may cover by then, radius ``rho = kappa s_e``, that
constrains the needle most: ``x' -> x' - rho``, ``|y'| -> max(0, |y'| - rho)``
(:func:`pair_inflate`). The needle's scale only falls as ``x'`` and ``|y'|`` do, so no
position of the point within that disc gives a shorter needle, and the corner lies no
farther along the needle than ``s_e``. A point that cannot reach the strip before the
longest needle's tip (``s_e >= 2 a s_max``, or never: behind the robot, or falling
behind it sideways) is left where it is; it constrains nothing.

This is the time at which the robot can first meet the point, not the time at which it
reaches the point's position: the point approaching head-on meets the robot at
``x' / (1 + kappa)``, not ``(1 - kappa) x'``, and a point closing in from the side is
charged the distance it covers until it can reach the needle. The bounds of the fast
paths follow: a constraining point lies within ``sqrt((2 a s_max)^2 + b^2) +
kappa 2 a s_max`` of the centre (:func:`~pcbf_gym.planning.mariner_math.prune_radius`),
and its pairs need ``|sin(phi - theta)| < min(h / r + kappa / (1 - kappa),
(h + kappa 2 a s_max) / r)`` (:func:`window_sine`). ``kappa = 0`` leaves every formula
as it was. The points stay at their height: obstacles are taken to move in the plane.

:func:`pair_inflate` is the numpy statement; ``mariner_kernels.pair_inflate`` the Warp
one (the tests check that every path agrees, that ``s_e`` is the first meeting, and that
no sampled position within the disc gives a shorter needle).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from pcbf_gym.utils.checks import positive, require

__all__ = ["meeting_distance", "pair_inflate", "window_sine"]


def meeting_distance(
    xp: NDArray[np.floating], yp: NDArray[np.floating], kappa: float, half_width: NDArray | float
) -> NDArray[np.floating]:
    """``s_e`` (m): where along the needle the robot can first meet the point (``inf``: never).

    Args:
        xp: Needle-frame ``x'`` of the pairs, m (broadcast with ``yp``).
        yp: Needle-frame ``y'`` of the pairs, m.
        kappa: Obstacle speed over preview speed, in ``[0, 1)``.
        half_width: ``h``, the needle's half width at each point's height, m (broadcast).
    """
    _check_kappa(kappa)
    require(bool(np.all(np.asarray(half_width) >= 0.0)), "half_width", half_width,
            "needle half widths >= 0 m")  # fmt: skip
    ye = np.maximum(np.abs(yp) - half_width, 0.0)
    ahead = np.maximum(xp, 0.0)
    disc = (kappa * ahead) ** 2 - (1.0 - kappa * kappa) * ye * ye
    ok = (xp > 0.0) & (disc >= 0.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        # the smaller root (x'^2 + ye^2) / (x' + sqrt(disc)), free of cancellation
        s = (ahead * ahead + ye * ye) / (ahead + np.sqrt(np.maximum(disc, 0.0)))
    return np.where(ok, s, np.inf).astype(np.result_type(xp, yp), copy=False)


def pair_inflate(
    xp: NDArray[np.floating],
    yp: NDArray[np.floating],
    kappa: float,
    half_width: NDArray | float,
    reach: float,
) -> tuple[NDArray[np.floating], NDArray[np.floating]]:
    """``(x' - rho, max(0, |y'| - rho))``, ``rho = kappa s_e``: a pair as its point may be.

    Args:
        xp: Needle-frame ``x'`` of the pairs, m (broadcast with ``yp``).
        yp: Needle-frame ``y'`` of the pairs, m.
        kappa: Obstacle speed over preview speed, in ``[0, 1)``.
        half_width: The needle's half width at each point's height, ``w^(1/d)``, m.
        reach: ``2 a s_max``, m: a point met only beyond it stays as it is.

    Returns:
        The pair moved to the corner of the disc its point may cover before the robot
        can first meet it (module docstring); ``|y'|`` where it is left.
    """
    positive("reach", reach)
    s = meeting_distance(xp, yp, kappa, half_width)
    rho = (kappa * np.where(s < reach, s, 0.0)).astype(s.dtype, copy=False)
    return xp - rho, np.maximum(np.abs(yp) - rho, 0.0)


def window_sine(half_width: NDArray | float, r: NDArray | float, kappa: float, reach: float):
    """Bound on ``|sin(phi - theta)|`` of a point's constraining needles (module docstring).

    ``half_width`` ``h`` (m), ``r`` the point's distance from the centre (m, > 0),
    ``reach`` ``2 a s_max`` (m); ``kappa = 0`` gives the static ``h / r``.
    """
    _check_kappa(kappa)
    positive("reach", reach)
    if kappa == 0.0:
        return np.divide(half_width, r)
    return np.minimum(
        np.divide(half_width, r) + kappa / (1.0 - kappa), np.divide(half_width + kappa * reach, r)
    )


def _check_kappa(kappa: float) -> None:
    ok = isinstance(kappa, (int, float, np.floating)) and 0.0 <= kappa < 1.0
    require(ok, "kappa", kappa, "the obstacle speed over the preview speed, in [0, 1)")
