"""Warp kernel of Khachiyan's weight iteration for baseline A's ellipse fits (CPU, CUDA).

One thread per point set runs the whole iteration of
:func:`pcbf_gym.baselines.ellipse_fit.mvee` (its numpy path is the reference; the tests
check that both agree) in float64: with ``q_i = (x_i, y_i, 1)`` and weights ``u``,
``X = sum_i u_i q_i q_i^T``, ``M_i = q_i^T X^-1 q_i``, ``j = argmax M``, step
``(M_j - 3) / (3 (M_j - 1))`` toward vertex ``j``, until the weights move by less
than ``tol`` or ``max_iter`` is reached. The centre and shape matrix are then formed
from the weights on the host (:func:`~pcbf_gym.baselines.ellipse_fit.mvee`).

Nothing here validates input: :func:`~pcbf_gym.baselines.ellipse_fit.mvee` does.
"""

from __future__ import annotations

import warp as wp

from pcbf_gym.cbf import warp_interop  # noqa: F401  (initialises Warp)
from pcbf_gym.utils.warp_init import forward_only

forward_only(__name__)  # no kernel here is differentiated (see MODULE_OPTIONS)


@wp.kernel
def khachiyan_weights_kernel(
    points: wp.array2d(dtype=wp.vec2d),
    count: wp.array(dtype=wp.int32),
    tol: wp.float64,
    max_iter: wp.int32,
    u: wp.array2d(dtype=wp.float64),
):
    """Khachiyan weights ``u[b, :count[b]]`` of set ``b`` (its points first in the row)."""
    b = wp.tid()
    n = count[b]
    one = wp.float64(1.0)
    three = wp.float64(3.0)
    for i in range(n):
        u[b, i] = one / wp.float64(n)
    for _it in range(max_iter):
        x = wp.mat33d()
        for i in range(n):
            p = points[b, i]
            q = wp.vec3d(p[0], p[1], one)
            x += u[b, i] * wp.outer(q, q)
        xi = wp.inverse(x)
        best = wp.float64(-1.0e300)
        j = int(0)
        for i in range(n):
            p = points[b, i]
            q = wp.vec3d(p[0], p[1], one)
            m = wp.dot(q, xi * q)
            if m > best:
                best = m
                j = i
        step = (best - three) / (three * (best - one))
        err2 = wp.float64(0.0)
        for i in range(n):
            old = u[b, i]
            new = (one - step) * old
            if i == j:
                new += step
            err2 += (new - old) * (new - old)
            u[b, i] = new
        if wp.sqrt(err2) < tol:
            break
