"""The hold check's projection QP: a 3-D command projected onto a few rows and a box.

    minimise   (v - r)^T W (v - r)              W = diag(w), w > 0
    subject to a_i . v >= b_i,  i < R           (linearised sub-time rows, R <= MAX_ROWS)
               lower <= v <= upper              (optional)

:meth:`HoldCheck.secure <pcbf_gym.cbf.intersample.HoldCheck.secure>` solves it once per
step of its projection (the sub-time CBF rows, ``h(t_k)`` linearised in the command).

**Solution (exact, by enumeration).** In ``z = W^(1/2) v`` the objective is the squared
distance to ``W^(1/2) r``; every constraint is normalised to a unit normal there, so its
value is a signed distance. The optimum of a strictly convex QP is the projection of
the target onto the affine hull of some linearly independent subset of its active
constraints, of at most 3 in 3-D; every such projection that is feasible costs at least
the optimum. So the optimum is the cheapest feasible candidate among the target itself
and its projections onto every 1, 2 and 3 constraints (``C = R + 6`` constraints with a
box: at most 1 + 14 + 91 + 364 candidates for ``R = 8``), taken in a fixed order (empty,
singles, pairs, triples, each lexicographic), the first of equal costs winning. Pairs and
triples whose normals are (nearly) dependent are skipped: their projection is either
another candidate or not defined. No candidate feasible (within :data:`FEASIBLE_TOL`):
the problem is reported infeasible and ``r`` comes back.

:func:`rows_qp` is the numpy statement; ``intersample_kernels.rows_qp`` restates it in
float32 for one env per call (the tests compare them).
"""

from __future__ import annotations

from itertools import combinations

import numpy as np
from numpy.typing import NDArray

__all__ = ["DEPENDENT_TOL", "FEASIBLE_TOL", "MAX_ROWS", "rows_qp", "unit_rows"]

#: Most rows of one projection QP (``IntersampleConfig.projection_steps`` adds one per step).
MAX_ROWS = 8
#: A candidate is feasible where every normalised constraint is violated by at most this
#: (a distance in the weighted command space, m/s or rad/s).
FEASIBLE_TOL = 1e-5
#: Pairs (Gram determinant) and triples (triple product) of unit normals below this are
#: treated as dependent and skipped.
DEPENDENT_TOL = 1e-6


def unit_rows(
    a: NDArray[np.float64], b: NDArray[np.float64], weights: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Rows ``a . v >= b`` restated in ``z = W^(1/2) v`` with unit normals.

    Args:
        a: ``(..., 3)`` normals; ``b``: ``(...)`` right-hand sides.
        weights: ``(3,)`` diagonal of ``W``.

    Returns:
        ``(a_z (..., 3), b_z (...))``; a zero normal stays zero (the row reads ``0 >= b``).
    """
    az = a / np.sqrt(weights)
    norm = np.linalg.norm(az, axis=-1)
    scale = np.divide(1.0, norm, out=np.zeros_like(norm), where=norm > 0)
    return az * scale[..., None], b * scale


def rows_qp(
    target: NDArray[np.float64],
    a: NDArray[np.float64],
    b: NDArray[np.float64],
    weights: NDArray[np.float64],
    lower: NDArray[np.float64] | None = None,
    upper: NDArray[np.float64] | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """Project ``F`` targets onto their rows and the box (module docstring).

    Args:
        target: ``(F, 3)`` commands ``r`` (vx m/s, vy m/s, wz rad/s).
        a: ``(F, R, 3)`` row normals, ``R <= MAX_ROWS``.
        b: ``(F, R)`` right-hand sides.
        weights: ``(3,)`` positive diagonal of ``W``.
        lower: ``(3,)`` lower bounds or None (unbounded below); ``upper`` likewise
            (both None: no box).

    Returns:
        ``(v (F, 3), feasible (F,))``; ``v = target`` where infeasible.

    Raises:
        ValueError: On shapes that do not fit, more than :data:`MAX_ROWS` rows or
            non-positive weights.
    """
    r = np.asarray(target, np.float64)
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    w = np.asarray(weights, np.float64)
    f = r.shape[0]
    if r.shape != (f, 3) or a.ndim != 3 or a.shape[::2] != (f, 3) or b.shape != a.shape[:2]:
        raise ValueError(f"target/a/b must be (F, 3), (F, R, 3), (F, R); got "
                         f"{r.shape}, {a.shape}, {b.shape}")  # fmt: skip
    if a.shape[1] > MAX_ROWS:
        raise ValueError(f"a: at most {MAX_ROWS} rows, got {a.shape[1]}")
    if w.shape != (3,) or not (w > 0).all():
        raise ValueError(f"weights must be 3 positive numbers, got {weights!r}")
    az, bz = unit_rows(a, b, w)
    sw = np.sqrt(w)
    if lower is not None or upper is not None:  # faces e_k . z >= sw_k lo_k, -e_k . z >= -sw_k up_k
        eye = np.eye(3)
        lo = np.full(3, -np.inf) if lower is None else np.asarray(lower, np.float64)
        up = np.full(3, np.inf) if upper is None else np.asarray(upper, np.float64)
        box_a, box_b = np.concatenate((eye, -eye)), np.concatenate((sw * lo, -sw * up))
        az = np.concatenate((az, np.broadcast_to(box_a, (f, 6, 3))), axis=1)
        bz = np.concatenate((bz, np.broadcast_to(box_b, (f, 6))), axis=1)
    zr = r * sw
    cands = [zr[:, None]] + [_projections(zr, az, bz, k) for k in (1, 2, 3)]
    z = np.concatenate([c for c in cands if c.shape[1]], axis=1)  # (F, S, 3)
    slack = np.einsum("fsk,fck->fsc", z, az) - bz[:, None]
    ok = np.isfinite(z).all(axis=2) & (slack >= -FEASIBLE_TOL).all(axis=2)
    cost = np.where(ok, np.square(z - zr[:, None]).sum(axis=2), np.inf)
    best = cost.argmin(axis=1)  # the first of equal costs
    feasible = ok[np.arange(f), best]
    v = np.where(feasible[:, None], z[np.arange(f), best] / sw, r)
    return v, feasible


def _projections(
    zr: NDArray[np.float64], az: NDArray[np.float64], bz: NDArray[np.float64], k: int
) -> NDArray[np.float64]:
    """``(F, S_k, 3)`` projections of ``zr`` onto every ``k`` constraints (NaN: skipped)."""
    subsets = list(combinations(range(az.shape[1]), k))
    if not subsets:
        return np.zeros((zr.shape[0], 0, 3))
    idx = np.array(subsets)
    n, c = az[:, idx], bz[:, idx]  # (F, S, k, 3), (F, S, k)
    gap = c - np.einsum("fskd,fd->fsk", n, zr)
    if k == 1:
        return zr[:, None] + gap[..., 0, None] * n[:, :, 0]
    if k == 2:
        g12 = (n[:, :, 0] * n[:, :, 1]).sum(-1)
        det = 1.0 - g12 * g12  # unit normals: the Gram determinant
        good = np.abs(det) > DEPENDENT_TOL
        d = np.where(good, det, 1.0)
        l1 = (gap[..., 0] - g12 * gap[..., 1]) / d
        l2 = (gap[..., 1] - g12 * gap[..., 0]) / d
        z = zr[:, None] + l1[..., None] * n[:, :, 0] + l2[..., None] * n[:, :, 1]
        return np.where(good[..., None], z, np.nan)
    n1, n2, n3 = n[:, :, 0], n[:, :, 1], n[:, :, 2]
    c23, c31, c12 = np.cross(n2, n3), np.cross(n3, n1), np.cross(n1, n2)
    det = (n1 * c23).sum(-1)
    good = np.abs(det) > DEPENDENT_TOL
    d = np.where(good, det, 1.0)[..., None]
    z = (c[..., 0, None] * c23 + c[..., 1, None] * c31 + c[..., 2, None] * c12) / d
    return np.where(good[..., None], z, np.nan)
