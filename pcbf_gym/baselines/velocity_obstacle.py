"""A velocity-obstacle shield: the admissible command closest to the reference.

The robot is a disc of radius ``r`` at the body frame's origin; obstacle ``j`` a disc of
centre ``c_j`` and radius ``rho_j`` moving at ``v_j`` (body frame B, m and m/s; from
tracked ellipses, :func:`discs_from_ellipses`). Under constant velocities, a robot
velocity ``v`` collides with ``j`` within the horizon ``tau`` iff the relative motion
brings the centres closer than ``R_j = r + rho_j`` for some ``t`` in ``[0, tau]``:

    min_{t in [0, tau]} |c_j - w t| < R_j,   w = v - v_j

(the truncated velocity obstacle ``VO_j``). The minimum is at
``t* = clip(c_j . w / |w|^2, 0, tau)``. A disc already overlapping (``|c_j| < R_j``)
admits only velocities that do not approach it (``c_j . w <= 0``): every velocity
"collides" at ``t = 0`` there, and moving apart is the way out.

:class:`VelocityObstacleShield` samples the action box's planar velocities on a
deterministic ``n x n`` grid (plus the reference's own ``(vx, vy)`` and 0), keeps those
outside every ``VO_j`` and returns the one closest to the reference (Euclidean in
``(vx, vy)``; the yaw rate is the reference's, clipped to the box: it moves no disc).
When no candidate is admissible, the command is a stop ``(0, 0, 0)``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from pcbf_gym.baselines.ellipse_fit import Ellipse
from pcbf_gym.config import Config, NonNegative, Positive, PositiveInt, coerce
from pcbf_gym.utils import checks

__all__ = [
    "VOConfig",
    "VOResult",
    "VelocityObstacleShield",
    "discs_from_ellipses",
    "in_velocity_obstacle",
]


def _discs(centers: Any, radii: Any, velocities: Any) -> tuple[NDArray, NDArray, NDArray]:
    c = np.asarray(centers, dtype=np.float64).reshape(-1, 2)
    rad = np.asarray(radii, dtype=np.float64).reshape(-1)
    v = np.asarray(velocities, dtype=np.float64).reshape(-1, 2)
    if not (len(c) == len(rad) == len(v)):
        raise ValueError(
            f"centers, radii and velocities must describe the same discs, got "
            f"{len(c)}, {len(rad)} and {len(v)}"
        )
    if not (np.isfinite(c).all() and np.isfinite(rad).all() and np.isfinite(v).all()):
        raise ValueError("centers, radii and velocities must be finite")
    if (rad < 0).any():
        raise ValueError(f"radii must be >= 0 m, got {rad[rad < 0][:5].tolist()}")
    return c, rad, v


def in_velocity_obstacle(
    candidates: Any,
    centers: Any,
    radii: Any,
    velocities: Any,
    robot_radius: float,
    tau: float,
) -> NDArray[np.bool_]:
    """Whether each candidate velocity lies in each truncated velocity obstacle.

    Args:
        candidates: ``(K, 2)`` robot velocities, m/s, frame B.
        centers: ``(M, 2)`` obstacle disc centres relative to the robot, m, frame B.
        radii: ``(M,)`` obstacle disc radii, m.
        velocities: ``(M, 2)`` obstacle velocities, m/s, frame B.
        robot_radius: The robot's disc radius, m, >= 0.
        tau: Horizon, s, > 0.

    Returns:
        ``(K, M)`` True where candidate ``k`` collides with disc ``m`` within ``tau``
        (for an overlapping disc: where it does not move apart, module docstring).
    """
    u = np.asarray(candidates, dtype=np.float64)
    if u.ndim != 2 or u.shape[1] != 2 or not np.isfinite(u).all():
        raise ValueError(f"candidates must be a finite (K, 2) array in m/s, got shape {u.shape}")
    c, rad, v = _discs(centers, radii, velocities)
    r = checks.nonnegative("robot_radius", robot_radius)
    tau = checks.positive("tau", tau)
    w = u[:, None, :] - v[None, :, :]  # (K, M, 2) relative velocity
    ww = np.einsum("kmi,kmi->km", w, w)
    cw = np.einsum("mi,kmi->km", c, w)
    t = np.clip(np.divide(cw, ww, out=np.zeros_like(cw), where=ww > 0.0), 0.0, tau)
    gap = c[None, :, :] - w * t[..., None]
    reach = r + rad
    hit = np.einsum("kmi,kmi->km", gap, gap) < reach[None, :] ** 2
    inside = np.einsum("mi,mi->m", c, c) < reach**2
    return np.where(inside[None, :], cw > 0.0, hit)


def discs_from_ellipses(ellipses: tuple[Ellipse, ...] | list[Ellipse]) -> tuple[NDArray, NDArray]:
    """``(centers (M, 2), radii (M,))``: each ellipse's circumscribed disc (radius ``a``), m."""
    for i, e in enumerate(ellipses):
        if not isinstance(e, Ellipse):
            raise TypeError(f"ellipses[{i}] must be an Ellipse, got {type(e).__name__}")
    centers = np.array([e.center for e in ellipses], dtype=np.float64).reshape(-1, 2)
    return centers, np.array([e.a for e in ellipses], dtype=np.float64)


@dataclass(frozen=True)
class VOConfig(Config):
    """The shield's settings.

    Attributes:
        tau: Velocity-obstacle horizon, s.
        robot_radius: The robot's disc radius, m (the Go2's footprint half-diagonal).
        grid: Candidates per planar axis (``grid^2`` velocities over the box).
        margin: Extra radius added to every obstacle disc, m.
    """

    tau: Positive = 2.0
    robot_radius: Positive = 0.45
    grid: PositiveInt = 41
    margin: NonNegative = 0.05


@dataclass(frozen=True)
class VOResult:
    """One shield decision.

    Attributes:
        u: ``(3,)`` command ``(vx, vy, wz)``, m/s and rad/s, frame B.
        admissible: Whether a candidate outside every velocity obstacle was found
            (False: ``u`` is the stop).
        n_admissible: Admissible candidates.
        intervention: ``|u - u_ref|`` over all three components.
    """

    u: NDArray[np.float64]
    admissible: bool
    n_admissible: int
    intervention: float


class VelocityObstacleShield:
    """The admissible ``(vx, vy)`` closest to the reference (see the module docstring).

    Args:
        low: ``(3,)`` lower bounds of ``(vx, vy, wz)``, m/s and rad/s.
        high: ``(3,)`` upper bounds.
        config: A :class:`VOConfig`, or None for the defaults; keyword arguments
            override its fields.
    """

    def __init__(self, low: Any, high: Any, config: VOConfig | None = None, **overrides: Any):
        self.config = coerce(VOConfig, config, overrides)
        self.low = np.asarray(checks.finite_vector("low", low, 3), dtype=np.float64)
        self.high = np.asarray(checks.finite_vector("high", high, 3), dtype=np.float64)
        if not (self.low <= self.high).all():
            raise ValueError(f"low must be <= high, got low={self.low}, high={self.high}")
        gx = np.linspace(self.low[0], self.high[0], self.config.grid)
        gy = np.linspace(self.low[1], self.high[1], self.config.grid)
        grid = np.stack(np.meshgrid(gx, gy, indexing="ij"), axis=-1).reshape(-1, 2)
        self._grid = np.vstack([grid, np.clip(np.zeros(2), self.low[:2], self.high[:2])])

    def __call__(self, u_ref: Any, centers: Any, radii: Any, velocities: Any) -> VOResult:
        """The shielded command.

        Args:
            u_ref: ``(3,)`` reference ``(vx, vy, wz)``, m/s and rad/s, frame B.
            centers: ``(M, 2)`` obstacle disc centres, m, frame B.
            radii: ``(M,)`` disc radii, m (the margin is added here).
            velocities: ``(M, 2)`` obstacle velocities, m/s, frame B.

        Returns:
            A :class:`VOResult`.
        """
        ref = np.asarray(checks.finite_vector("u_ref", u_ref, 3), dtype=np.float64)
        ref_xy = np.clip(ref[:2], self.low[:2], self.high[:2])
        cand = np.vstack([ref_xy[None], self._grid])  # the reference first: kept on ties
        c, rad, v = _discs(centers, radii, velocities)
        cfg = self.config
        bad = in_velocity_obstacle(cand, c, rad + cfg.margin, v, cfg.robot_radius, cfg.tau)
        ok = ~bad.any(axis=1)
        n_ok = int(ok.sum())
        if n_ok == 0:
            u = np.zeros(3)
        else:
            d = np.where(ok, np.einsum("ki,ki->k", cand - ref_xy, cand - ref_xy), np.inf)
            best = cand[int(np.argmin(d))]
            u = np.array([best[0], best[1], np.clip(ref[2], self.low[2], self.high[2])])
        return VOResult(u, n_ok > 0, n_ok, float(np.linalg.norm(u - ref)))
