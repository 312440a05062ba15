"""Baseline A's barrier: the robot's disc against the cloud's enclosing ellipses.

After Jian et al., ICRA 2023. For an ellipse with centre ``c``, semi-axes ``a >= b`` and shape
matrix ``A = R(theta) diag(1/a^2, 1/b^2) R(theta)^T`` and the robot as a disc of radius
``r_s`` centred at ``p``:

    rho(p) = sqrt((p - c)^T A (p - c)),     h(p) = b (rho(p) - 1) - r_s   (m)

``b (rho - 1)`` is a lower bound on the distance from ``p`` to the ellipse, so
``h >= 0`` keeps the disc outside. :func:`ellipse_h` is the one place the formula
lives: the numpy barrier below and the CasADi NMPC (:mod:`~pcbf_gym.baselines.nmpc`)
both call it. Its gradient ``grad_p h = b A (p - c) / rho``.

:class:`EllipseBarrier` turns a body-frame cloud into a :class:`~pcbf_gym.cbf.Barrier`
("Mariner + baseline A": the ellipse h inside our CBF-QP): it fits the ellipses
(:mod:`~pcbf_gym.baselines.ellipse_fit`) and returns the smallest ``h`` over them (hard
minimum: the QP then constrains the most critical obstacle). The disc's centre is
``center_b`` in the body frame B; the obstacles are static, so relative to them that
centre moves relative to them as a body-fixed point does: by ``v`` under translation
and by ``w_z x center_b`` under yaw (rotating cloud and disc together leaves ``h``
unchanged). Roll and pitch tilt the projection instead: the projected points of a
cluster at height ``z`` shift by ``(-w_y z, w_x z)``. With ``g = grad_p h`` in B,
``c = center_b`` and ``z`` the critical cluster's mean height (:attr:`Ellipse.z`):

    Lg h (vx, vy, wz)                 = (g_x, g_y, c_x g_y - c_y g_x)
    Lg h (vx, vy, vz, wx, wy, wz)     = (g_x, g_y, 0, -z g_y, z g_x, c_x g_y - c_y g_x)

The roll/pitch entries are exact for a cluster in one horizontal plane (a ring LiDAR's
hits) and use the mean height otherwise. The default ``center_b = 0`` makes the yaw
entry zero (a disc turning about its centre).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from pcbf_gym.baselines.ellipse_fit import Ellipse, EllipseFitConfig, fit_ellipses
from pcbf_gym.config import Config, Finite, Positive, coerce

__all__ = ["EllipseBarrier", "EllipseBarrierConfig", "EllipseBarrierResult", "ellipse_h"]

#: Keeps ``rho``'s square root differentiable at the ellipse's centre, 1 (rho^2 units).
RHO_EPS = 1e-12


def ellipse_h(
    qx: Any, qy: Any, a11: Any, a12: Any, a22: Any, b: Any, r_s: float, sqrt: Callable = np.sqrt
) -> Any:
    """``h = b (rho - 1) - r_s`` for the offset ``q = p - c`` (numpy or CasADi values).

    Args:
        qx: Disc centre minus the ellipse's centre, x, m.
        qy: The same, y, m.
        a11: Shape matrix entry ``A[0, 0]``, 1/m^2.
        a12: ``A[0, 1] = A[1, 0]``, 1/m^2.
        a22: ``A[1, 1]``, 1/m^2.
        b: Minor semi-axis, m.
        r_s: Disc radius, m.
        sqrt: The square root of the array library in use (``casadi.sqrt`` for CasADi).
    """
    rho = sqrt(a11 * qx * qx + 2.0 * a12 * qx * qy + a22 * qy * qy + RHO_EPS)
    return b * (rho - 1.0) - r_s


@dataclass(frozen=True)
class EllipseBarrierConfig(Config):
    """Baseline A's barrier settings.

    Attributes:
        robot_radius: Disc radius ``r_s``, m (choice: 0.5, the Vessel's major semi-axis).
        center_b: ``(3,)`` disc centre in the body frame, m (z is unused: a planar
            barrier; kept 3-D so configs match the Vessel's).
        fit: Segmentation and ellipse-fit settings.
    """

    robot_radius: Positive = 0.5
    center_b: tuple[Finite, Finite, Finite] = (0.0, 0.0, 0.0)
    fit: EllipseFitConfig = field(default_factory=EllipseFitConfig)


@dataclass(frozen=True)
class EllipseBarrierResult:
    """The barrier on one cloud (satisfies :class:`~pcbf_gym.cbf.BarrierResult`).

    Attributes:
        h: ``min_j h_j`` over the ellipses, m; ``+inf`` when there is none.
        grad: ``(3,)`` Lg h for ``u = (vx, vy, wz)``.
        grad_twist: ``(6,)`` Lg h for the body twist.
        h_min: Same as ``h`` (the barrier is already a hard minimum).
        index: Index of the critical ellipse in ``ellipses``; ``-1`` if none.
        ellipses: The fitted ellipses, body frame.
        n_points: Number of points in the cloud.
    """

    h: float
    grad: NDArray[np.float64]
    grad_twist: NDArray[np.float64]
    h_min: float
    index: int
    ellipses: tuple[Ellipse, ...]
    n_points: int


class EllipseBarrier:
    """Baseline A's ellipse barrier as a point-cloud CBF (see the module docstring).

    Args:
        config: An :class:`EllipseBarrierConfig`, or None for the defaults; keyword
            arguments override its fields.
    """

    def __init__(self, config: EllipseBarrierConfig | None = None, **overrides: Any) -> None:
        self.config = coerce(EllipseBarrierConfig, config, overrides)

    def __repr__(self) -> str:
        return f"EllipseBarrier({self.config})"

    def __call__(self, points_b: Any) -> EllipseBarrierResult:
        """Evaluate on a ``(N, 3)`` body-frame cloud, m (``N = 0``: open field)."""
        p = np.asarray(points_b, dtype=np.float64)
        if p.ndim != 2 or p.shape[1] != 3:
            raise ValueError(f"points_b must have shape (N, 3), got {p.shape}")
        if not np.isfinite(p).all():
            bad = np.flatnonzero(~np.isfinite(p).all(axis=1))
            raise ValueError(f"points_b has NaN or inf coordinates in rows {bad[:10].tolist()}")
        ellipses = tuple(fit_ellipses(p, self.config.fit))
        return self.evaluate(ellipses, len(p))

    def evaluate(self, ellipses: tuple[Ellipse, ...], n_points: int = 0) -> EllipseBarrierResult:
        """The barrier for already fitted body-frame ellipses."""
        if not ellipses:
            return EllipseBarrierResult(
                math.inf, np.zeros(3), np.zeros(6), math.inf, -1, (), n_points
            )
        cx, cy, _ = self.config.center_b
        r_s = self.config.robot_radius
        hs = []
        for e in ellipses:
            (a11, a12), (_, a22) = e.shape
            q = (cx - e.center[0], cy - e.center[1])
            hs.append(ellipse_h(q[0], q[1], a11, a12, a22, e.b, r_s))
        j = int(np.argmin(hs))
        e = ellipses[j]
        q = np.array([cx, cy]) - e.center
        rho = math.sqrt(float(q @ e.shape @ q) + RHO_EPS)
        gx, gy = e.b * (e.shape @ q) / rho
        yaw = cx * gy - cy * gx
        twist = np.array([gx, gy, 0.0, -e.z * gy, e.z * gx, yaw])
        return EllipseBarrierResult(
            float(hs[j]), twist[[0, 1, 5]], twist, float(hs[j]), j, ellipses, n_points
        )
