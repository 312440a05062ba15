"""Plain float64 reference implementation of Mariner (for tests and benchmarks).

A direct transcription of the paper's needle rule in the authors' style: a Python loop over the
needles, each rotating the whole cloud into its frame with numpy, no pruning and no
shared work between needles. ``scripts/bench_planner.py`` reports speed as a ratio to
it; the tests check it against a pure-Python double loop.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

__all__ = ["mariner_reference"]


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
