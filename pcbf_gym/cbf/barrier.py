"""The barrier interface a safety filter needs; the Vessel is one implementation.

A point-cloud barrier maps a body-frame cloud to a value and its Lie derivative along
the body velocity command. Anything with this shape plugs into
:class:`~pcbf_gym.wrappers.VesselSafetyFilter` (``barrier=``) and the CBF-QP, so other
CBFs (e.g. the paper's baselines) run in the same filter and benchmark.
"""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

__all__ = ["Barrier", "BarrierResult"]


@runtime_checkable
class BarrierResult(Protocol):
    """What a barrier returns for one cloud.

    Attributes:
        h: Barrier value (>= 0 safe; ``+inf`` when nothing constrains the robot).
        grad: ``(3,)`` Lg h for ``u = (vx, vy, wz)`` (per m/s, m/s, rad/s).
        grad_twist: ``(6,)`` Lg h for the body twist ``(vx, vy, vz, wx, wy, wz)``.
    """

    h: float
    grad: NDArray[np.float64]
    grad_twist: NDArray[np.float64]


@runtime_checkable
class Barrier(Protocol):
    """A callable ``barrier(points_b (K, 3) m, body frame) -> BarrierResult``."""

    def __call__(self, points_b: Any) -> BarrierResult:
        """Evaluate on a ``(K, 3)`` body-frame cloud (m); ``K = 0`` is an open field."""
        ...
