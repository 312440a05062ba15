"""Plain float64 reference implementation of Mariner (for tests and benchmarks).

A direct transcription of the paper's needle rule in the authors' style: a Python loop over the
needles, each rotating the whole cloud into its frame with numpy, no pruning and no
shared work between needles. ``scripts/bench_planner.py`` reports speed as a ratio to
it; the tests check it against a pure-Python double loop. :func:`needle_scales_dense`
is the plain ``(n, N)`` formulation with the library's per-pair functions (every needle
against every point), a cross-check of the windowed path.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from pcbf_gym.planning.mariner_math import pair_scale_ratio, point_weights

__all__ = ["mariner_reference", "needle_scales_dense"]


def mariner_reference(
    points_b: NDArray[np.floating],
    target_b: NDArray[np.floating],
    angles: NDArray[np.floating],
    needle_axes: tuple[float, float, float] = (0.8, 0.1, 0.2),
    order: int = 2,
    s_min: float = 0.5,
    s_max: float = 2.0,
) -> tuple[NDArray[np.float64], int, NDArray[np.float64] | None]:
    """Needle scales and the chosen subgoal, computed the obvious way.

    Args:
        points_b: ``(N, 3)`` m, body frame.
        target_b: ``(2,)`` or ``(3,)`` m, body frame (xy distance).
        angles: ``(n,)`` needle yaws, rad.
        needle_axes: ``(a_n, b_n, c_n)`` in m.
        order: Needle order ``dbar``.
        s_min: Smallest valid scale.
        s_max: Largest scale.

    Returns:
        ``(scales (n,), index, subgoal (3,) or None)``; ``index = -1`` if no needle is
        valid.
    """
    a, b, c = needle_axes
    p = np.asarray(points_b, dtype=np.float64)
    target = np.asarray(target_b, dtype=np.float64)
    scales = np.full(len(angles), float(s_max))
    tips = np.zeros((len(angles), 3))
    for i, theta in enumerate(np.asarray(angles, dtype=np.float64)):
        rot = np.array(
            [[np.cos(theta), -np.sin(theta), 0.0], [np.sin(theta), np.cos(theta), 0.0], [0, 0, 1]]
        )
        q = p @ rot  # rows: R_z(theta)^T p
        md = 1.0 - np.abs(q[:, 1] / b) ** order - np.abs(q[:, 2] / c) ** order
        hit = (q[:, 0] > 0) & (md > 0)
        if hit.any():
            m = md[hit] ** (1.0 / order)
            scales[i] = min(s_max, float(np.min(q[hit, 0] / ((1.0 + m) * a))))
        tips[i] = 2.0 * a * scales[i] * np.array([np.cos(theta), np.sin(theta), 0.0])
    dist = np.linalg.norm(tips[:, :2] - target[:2], axis=1)
    dist[scales < s_min] = np.inf
    index = int(np.argmin(dist))
    if not np.isfinite(dist[index]):
        return scales, -1, None
    return scales, index, tips[index]


def needle_scales_dense(
    points: NDArray[np.floating],
    angles: NDArray[np.floating],
    axes: tuple[float, float, float],
    order: int,
    s_max: float,
    kappa: float = 0.0,
) -> NDArray[np.float64]:
    """Needle scales by the plain ``(n, N)`` formulation (every needle vs every point).

    Args:
        points: ``(N, 3)`` m, body frame, finite.
        angles: ``(n,)`` yaws, rad.
        axes: ``(a, b, c)`` needle semi-axes, m.
        order: Needle order ``d``.
        s_max: Largest scale.
        kappa: Obstacle speed over preview speed, in ``[0, 1)`` (:func:`pair_inflate`).

    Returns:
        ``(n,)`` float64 scales.
    """
    a, b, c = axes
    p = np.asarray(points, dtype=np.float64)
    th = np.asarray(angles, dtype=np.float64)
    cs, sn = np.cos(th)[:, None], np.sin(th)[:, None]
    x, y = p[:, 0], p[:, 1]
    w = point_weights(p[:, 2], b, c, order)
    t = pair_scale_ratio(cs * x + sn * y, cs * y - sn * x, w, b, order, kappa, 2.0 * a * s_max)
    # the scale of a needle that no point constrains is s_max exactly
    t_min = t.min(axis=1, initial=np.inf)
    return np.minimum((b / a) * t_min, s_max)
