"""The Vessel's result types, status codes and error helpers (no Warp, no kernels).

The facade (:mod:`pcbf_gym.cbf.vessel`) and the Warp runtime
(:mod:`pcbf_gym.cbf.vessel_warp`) both build these results, so they live below both:
the runtime imports this module, never the facade.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "STATUS_EMPTY",
    "STATUS_INFEASIBLE",
    "STATUS_NONFINITE",
    "STATUS_OK",
    "U_AXES",
    "VesselBatchResult",
    "VesselResult",
    "empty_result",
    "raise_nonfinite",
    "raise_on_status",
    "twist_to_u",
]

#: Status codes per environment (``VesselBatchResult.status``; the fused QP adds 3).
STATUS_OK = 0
STATUS_EMPTY = 1
STATUS_NONFINITE = 2
STATUS_INFEASIBLE = 3

#: Rows of the twist gradient ``(vx, vy, vz, wx, wy, wz)`` that form ``u = (vx, vy, wz)``
#: (the Warp kernels' ``twist_to_u`` mirrors this).
U_AXES = np.array([0, 1, 5])


@dataclass(frozen=True)
class VesselResult:
    """The Vessel evaluated on one cloud.

    Attributes:
        h: Softmin barrier value (dimensionless); ``+inf`` for an empty cloud.
        h_min: Hard minimum ``min_j h_j``; ``+inf`` for an empty cloud.
        grad: ``(3,)`` Lg h for ``u = (vx, vy, wz)``: dh/dt per (m/s, m/s, rad/s).
        grad_twist: ``(6,)`` Lg h for the body twist ``(vx, vy, vz, wx, wy, wz)``.
        index: Row of the most critical point (the hard minimum), ``-1`` if empty.
        n_points: Number of points ``N`` used.
        motion_cost: 1/s, the worst-case loss of ``dh/dt`` from the points' own motion
            (``VesselConfig.obstacle_speed``; with estimated velocities, their bound):
            ``dh/dt >= grad . u - motion_cost``. 0 for a static scene or an empty cloud.
    """

    h: float
    h_min: float
    grad: NDArray[np.float64]
    grad_twist: NDArray[np.float64]
    index: int
    n_points: int
    motion_cost: float = 0.0


@dataclass(frozen=True)
class VesselBatchResult:
    """The Vessel evaluated on ``B`` masked clouds.

    Arrays are numpy, torch or Warp, matching the input. On the Warp backend they are
    views of buffers that the next call of the same size overwrites: copy what you keep.

    Attributes:
        h: ``(B,)`` softmin value; ``+inf`` where an env has no valid point; NaN where
            a valid point was not finite (``status == 2``).
        h_min: ``(B,)`` hard minimum.
        grad: ``(B, 3)`` Lg h for ``(vx, vy, wz)``.
        grad_twist: ``(B, 6)`` Lg h for ``(vx, vy, vz, wx, wy, wz)``.
        index: ``(B,)`` most critical point per env, ``-1`` if none.
        n_points: ``(B,)`` valid points per env.
        status: ``(B,)`` 0 ok, 1 empty cloud, 2 non-finite point.
        motion_cost: ``(B,)`` 1/s, worst-case loss of ``dh/dt`` from the points' own
            motion (``VesselConfig.obstacle_speed``; 0 for a static scene).
    """

    h: Any
    h_min: Any
    grad: Any
    grad_twist: Any
    index: Any
    n_points: Any
    status: Any
    motion_cost: Any


def twist_to_u(twist: NDArray[np.float64]) -> NDArray[np.float64]:
    """The ``(vx, vy, wz)`` rows of ``(..., 6)`` twist gradients: ``(..., 3)``."""
    return twist.take(U_AXES, axis=-1)


def empty_result() -> VesselResult:
    """The result for an empty cloud (open field): ``h = +inf``, zero gradients."""
    return VesselResult(math.inf, math.inf, np.zeros(3), np.zeros(6), -1, 0)


def raise_nonfinite(points_b: NDArray[np.floating]) -> None:
    """Raise ``ValueError`` naming the non-finite rows of an ``(N, 3)`` cloud."""
    bad = np.flatnonzero(~np.isfinite(points_b).all(axis=1))
    raise ValueError(f"points_b has NaN or inf coordinates in rows {bad[:10].tolist()}")


def raise_on_status(status: NDArray[np.integer]) -> None:
    """Raise ``ValueError`` naming the envs whose valid points were not finite.

    Args:
        status: ``(B,)`` status codes (host numpy).
    """
    bad = np.flatnonzero(np.asarray(status) == STATUS_NONFINITE)
    if bad.size:
        raise ValueError(f"points_b has NaN or inf valid points in envs {bad[:10].tolist()}")
