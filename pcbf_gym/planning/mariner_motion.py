"""Mariner among moving points: each needle checked against where its points can be.

With ``kappa = v / v_p`` (``MarinerConfig.inflation``: the obstacle speed bound over
the speed the robot previews a needle at), a needle is checked against where its points
can be when the robot gets there. The robot reaches a point's needle-frame ``x'`` after
``t = x' / v_p``; by then the point may have moved ``v t = kappa x'`` in any planar
direction. The needle's scale only falls as ``x'`` and ``|y'|`` do, so the pair is
evaluated at the corner of that disc's bounding box that constrains the needle most,
``x' -> (1 - kappa) x'`` and ``|y'| -> max(0, |y'| - kappa x')`` (:func:`pair_inflate`):
no position of the point within the disc gives a shorter needle, i.e. the needle's
clearance grows by ``v t`` along it. The angular window of the windowed paths widens
to ``|sin(phi - theta)| < w^(1/d) / r + kappa`` and the pruning radius to
``mariner_math.prune_radius(..., kappa)``. ``kappa = 0`` leaves every formula as it was.
The points stay at their height: obstacles are taken to move in the plane.

:func:`pair_inflate` is the numpy statement; ``mariner_kernels.pair_inflate`` the Warp
one (the tests check that every path agrees and that no sampled motion of the points
gives a shorter needle).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

__all__ = ["pair_inflate"]


def pair_inflate(xp: NDArray[np.floating], yp: NDArray[np.floating], kappa: float):
    """``((1 - kappa) x', max(0, |y'| - kappa x'))``: a pair as its moving point may be.

    The corner of the ball of radius ``kappa x'`` around the point that constrains the
    needle most (module docstring, points that move); ``mariner_kernels.pair_inflate``
    is the Warp statement. Pairs with ``x' <= 0`` stay non-constraining.
    """
    reach = kappa * xp
    return xp - reach, np.maximum(np.abs(yp) - reach, 0.0)
