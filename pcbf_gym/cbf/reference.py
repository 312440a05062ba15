"""Plain float64 reference implementation of the Vessel (for tests and benchmarks).

A direct transcription of the paper's Vessel with no optimisation: per-point gradients, explicit
cross products, ``scipy.special.logsumexp`` for the softmin. The tests validate the fast
paths against it, and ``scripts/bench_filter.py`` reports speed as a ratio to it.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy.special import logsumexp

__all__ = ["vessel_reference"]


def vessel_reference(
    points_b: NDArray[np.floating],
    semi_axes: tuple[float, float, float] = (0.5, 0.3, 0.2),
    order: int = 1,
    beta: float = 1.5,
    delta: float = 1e-3,
    softmin: str = "mean",
    center_b: tuple[float, float, float] = (0.0, 0.0, 0.0),
) -> tuple[float, float, NDArray[np.float64], int]:
    """Vessel value and twist gradient, computed the obvious way.

    Args:
        points_b: ``(N, 3)`` m, body frame, ``N >= 1``.
        semi_axes: ``(a, b, c)`` in m.
        order: Vessel order ``d``.
        beta: Safety margin.
        delta: Softmin temperature.
        softmin: ``"mean"`` or ``"sum"``.
        center_b: Vessel centre in the body frame, m.

    Returns:
        ``(h, h_min, grad_twist (6,), index)``.
    """
    p = np.asarray(points_b, dtype=np.float64)
    axes = np.asarray(semi_axes, dtype=np.float64)
    q = p - np.asarray(center_b, dtype=np.float64)
    alpha = np.sum(np.abs(q / axes) ** (2 * order), axis=1)
    h_j = alpha - beta
    log_n = np.log(len(p)) if softmin == "mean" else 0.0
    h = -delta * (logsumexp(-h_j / delta) - log_n)
    grad_alpha = 2 * order * np.sign(q) * np.abs(q / axes) ** (2 * order - 1) / axes
    lg_j = np.concatenate([-grad_alpha, -np.cross(p, grad_alpha)], axis=1)
    w = np.exp(-(h_j - h_j.min()) / delta)
    grad_twist = (w[:, None] * lg_j).sum(axis=0) / w.sum()
    return float(h), float(h_j.min()), grad_twist, int(np.argmin(h_j))
