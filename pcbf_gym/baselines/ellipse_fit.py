"""Baseline A's obstacle model: ellipses around DBSCAN clusters.

Points are projected to the ground plane (their x, y; z dropped) and clustered with
DBSCAN (scikit-learn; ``eps = 0.5`` m, ``min_samples = 4``, noise dropped). Clusters
wider than 3 m in x or y are dropped (walls and the like, which the release leaves to its
global planner). Each remaining cluster gets Khachiyan's minimum-volume enclosing
ellipse of its convex-hull vertices (tolerance 1e-4, at most 1000 iterations), and its
shape matrix is then rescaled so that the farthest point lies exactly on the boundary:
every point of the cluster is enclosed, whatever the iteration stopped at.

Our choices (the baseline leaves them open): a collinear cluster (one face of a box seen
by a planar LiDAR, or fewer than 3 distinct points) becomes a thin ellipse along its
segment with the minor semi-axis ``min_axis = 0.1`` m (the grid resolution); any fitted
minor semi-axis below ``min_axis`` is widened to it, which only grows the ellipse.

Khachiyan's iteration is affine-equivariant, so a rigid motion of the cloud moves the
fitted ellipse with it: the barrier built on it has a Lie derivative that finite
differences of moved clouds confirm (tests/test_ellipse_baseline.py).
"""

from __future__ import annotations

import dataclasses
import math
import typing
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from pcbf_gym.config import Config, Positive, PositiveInt
from pcbf_gym.utils.optional import require_extra

__all__ = ["Ellipse", "EllipseFitConfig", "cluster_points", "fit_ellipse", "fit_ellipses", "mvee"]

#: Backends of :func:`mvee`.
Backend = Literal["warp", "numpy"]
BACKENDS: tuple[str, ...] = typing.get_args(Backend)
#: A cluster whose second principal extent is below this fraction of its first is
#: treated as collinear (the hull of exactly collinear points does not exist).
_COLLINEAR_RATIO = 1e-9


@dataclass(frozen=True)
class EllipseFitConfig(Config):
    """Segmentation and ellipse-fit settings.

    Attributes:
        eps: DBSCAN neighbourhood radius, m.
        min_samples: DBSCAN core-point count (points in ``eps``, the point included).
        max_extent: Clusters wider than this in x or y are dropped, m.
        tol: Khachiyan stopping tolerance on the change of the weights.
        max_iter: Khachiyan iteration cap.
        min_axis: Minor semi-axis of a collinear cluster, and the smallest minor
            semi-axis kept, m (choice: the grid resolution).
        backend: Khachiyan's loop in ``"warp"`` (compiled, CPU) or ``"numpy"``.
    """

    eps: Positive = 0.5
    min_samples: PositiveInt = 4
    max_extent: Positive = 3.0
    tol: Positive = 1e-4
    max_iter: PositiveInt = 1000
    min_axis: Positive = 0.1
    backend: Backend = "warp"


@dataclass(frozen=True)
class Ellipse:
    """A planar ellipse ``{p : (p - c)^T A (p - c) <= 1}``.

    Attributes:
        center: ``(2,)`` centre ``c``, m (frame of the points it was fitted to).
        a: Major semi-axis, m.
        b: Minor semi-axis, m (``0 < b <= a``).
        theta: Angle of the major axis from the frame's x axis, rad.
        z: Mean height of the cluster's points, m (0 when fitted to planar points).
    """

    center: NDArray[np.float64]
    a: float
    b: float
    theta: float
    z: float = 0.0

    @property
    def shape(self) -> NDArray[np.float64]:
        """``(2, 2)`` shape matrix ``A = R diag(1/a^2, 1/b^2) R^T``, 1/m^2."""
        c, s = math.cos(self.theta), math.sin(self.theta)
        r = np.array([[c, -s], [s, c]])
        return (r * (1.0 / self.a**2, 1.0 / self.b**2)) @ r.T

    def support(self, direction: NDArray[np.float64]) -> float:
        """Farthest extent of the ellipse from its centre along unit ``direction``, m."""
        c, s = math.cos(self.theta), math.sin(self.theta)
        along = direction[0] * c + direction[1] * s
        across = -direction[0] * s + direction[1] * c
        return math.hypot(self.a * along, self.b * across)

    def contains(self, points_xy: NDArray[np.float64], slack: float = 1e-9) -> NDArray[np.bool_]:
        """``(K,)`` whether each ``(K, 2)`` point lies inside (up to ``slack``)."""
        q = np.asarray(points_xy, dtype=np.float64) - self.center
        return np.einsum("ki,ij,kj->k", q, self.shape, q) <= 1.0 + slack


def cluster_points(points_xy: NDArray[np.float64], cfg: EllipseFitConfig) -> list[NDArray]:
    """DBSCAN clusters of ``(K, 2)`` ground-plane points (noise dropped), as index arrays."""
    cluster = require_extra("sklearn.cluster", extra="baselines", user="baseline A")
    if len(points_xy) < cfg.min_samples:
        return []
    labels = cluster.DBSCAN(eps=cfg.eps, min_samples=cfg.min_samples).fit_predict(points_xy)
    return [np.flatnonzero(labels == k) for k in range(int(labels.max()) + 1)]


def _weights_numpy(p: NDArray, ok: NDArray, tol: float, max_iter: int) -> NDArray:
    """Khachiyan's weights ``(B, K)`` for padded sets ``p (B, K, 2)``, vectorised."""
    q = np.concatenate([p, np.ones((*p.shape[:2], 1))], axis=2)  # (B, K, 3)
    u = ok / ok.sum(axis=1, keepdims=True)
    rows = np.arange(len(p))
    active = np.ones(len(p), bool)
    for _ in range(max_iter):
        x = np.swapaxes(q * u[..., None], 1, 2) @ q  # (B, 3, 3)
        m = ((q @ np.linalg.inv(x)) * q).sum(axis=2)
        m[~ok] = -np.inf
        j = m.argmax(axis=1)
        mj = m[rows, j]
        step = (mj - 3.0) / (3.0 * (mj - 1.0))
        new_u = (1.0 - step)[:, None] * u
        new_u[rows, j] += step
        err = np.linalg.norm(new_u - u, axis=1)
        u = np.where(active[:, None], new_u, u)
        active &= err >= tol
        if not active.any():
            break
    return u


def _weights_warp(p: NDArray, ok: NDArray, tol: float, max_iter: int) -> NDArray:
    """The same weights from :mod:`~pcbf_gym.baselines.khachiyan_kernels` (CPU)."""
    import warp as wp

    from pcbf_gym.baselines.khachiyan_kernels import khachiyan_weights_kernel

    # valid points first, so that a set is the prefix of length count
    order = np.argsort(~ok, axis=1, kind="stable")
    packed = np.ascontiguousarray(np.take_along_axis(p, order[..., None], axis=1))
    count = ok.sum(axis=1).astype(np.int32)
    u = wp.zeros(ok.shape, dtype=wp.float64, device="cpu")
    wp.launch(
        khachiyan_weights_kernel,
        dim=len(p),
        inputs=[
            wp.array(packed, dtype=wp.vec2d, device="cpu"),
            wp.array(count, device="cpu"),
            float(tol),
            int(max_iter),
        ],
        outputs=[u],
        device="cpu",
    )
    out = np.zeros(ok.shape)
    np.put_along_axis(out, order, u.numpy(), axis=1)
    return out


def mvee(
    points_xy: NDArray[np.float64],
    valid: NDArray[np.bool_] | None = None,
    tol: float = 1e-4,
    max_iter: int = 1000,
    backend: str = "warp",
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Khachiyan's minimum-volume enclosing ellipses of ``B`` planar point sets at once.

    Each set runs its own iteration (stopping when its weights change by less than
    ``tol``, or at ``max_iter``); batching only shares the numpy calls.

    Args:
        points_xy: ``(B, K, 2)`` points, m (or ``(K, 2)`` for one set); each set must
            span the plane (at least 3 valid points, not collinear).
        valid: ``(B, K)`` mask of the points that belong to each set (padding False).
        tol: Stopping tolerance on the change of the weights.
        max_iter: Iteration cap.
        backend: ``"warp"`` (one compiled loop per set, on the CPU) or ``"numpy"``
            (the reference: the same iteration, vectorised over the sets).

    Returns:
        Centres ``(B, 2)`` and shape matrices ``(B, 2, 2)`` (1/m^2) (no batch axis for a
        ``(K, 2)`` input), each rescaled so that its farthest point has
        ``(p - c)^T A (p - c) = 1`` exactly. A set whose weights end on a segment
        (collinear to within rounding) gets a NaN shape matrix.
    """
    single = np.ndim(points_xy) == 2
    p = np.asarray(points_xy, dtype=np.float64)
    p = p[None] if single else p
    if p.ndim != 3 or p.shape[2] != 2:
        raise ValueError(
            f"points_xy must have shape (K, 2) or (B, K, 2), got {np.shape(points_xy)}"
        )
    ok = np.ones(p.shape[:2], bool) if valid is None else np.asarray(valid, bool)
    if ok.shape != p.shape[:2]:
        raise ValueError(f"valid must have shape {p.shape[:2]}, got {ok.shape}")
    if not np.isfinite(p[ok]).all():
        raise ValueError("points_xy has NaN or inf coordinates among the valid points")
    if (ok.sum(axis=1) < 3).any():
        raise ValueError("every set needs at least 3 valid points (use fit_ellipse for fewer)")
    if backend == "warp":
        u = _weights_warp(p, ok, tol, max_iter)
    elif backend == "numpy":
        u = _weights_numpy(p, ok, tol, max_iter)
    else:
        raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
    c = (p * u[..., None]).sum(axis=1)
    cov = np.swapaxes(p * u[..., None], 1, 2) @ p - c[:, :, None] * c[:, None, :]
    det = cov[:, 0, 0] * cov[:, 1, 1] - cov[:, 0, 1] ** 2
    flat = det <= _COLLINEAR_RATIO * np.trace(cov, axis1=1, axis2=2) ** 2
    cov[flat] = np.eye(2)  # placeholder, replaced by NaN below
    shape = np.linalg.inv(cov) / 2.0
    shape[flat] = np.nan
    rel = p - c[:, None, :]
    scale = np.where(ok, np.einsum("bki,bij,bkj->bk", rel, shape, rel), -np.inf).max(axis=1)
    shape /= scale[:, None, None]
    return (c[0], shape[0]) if single else (c, shape)


def _segment_ellipse(points_xy: NDArray[np.float64], min_axis: float) -> Ellipse:
    """Thin ellipse along the principal axis of (nearly) collinear points."""
    mean = points_xy.mean(axis=0)
    _, _, vt = np.linalg.svd(points_xy - mean, full_matrices=False)
    axis = vt[0]
    t = (points_xy - mean) @ axis
    center = mean + 0.5 * (t.max() + t.min()) * axis
    half = 0.5 * float(t.max() - t.min())
    # float residue off the axis is covered by _enclose's rescale
    a, b = max(half, min_axis), min_axis
    theta = math.atan2(axis[1], axis[0])
    return _enclose(points_xy, Ellipse(center, a, b, theta))


def _enclose(points_xy: NDArray[np.float64], e: Ellipse) -> Ellipse:
    """Scale ``e`` about its centre just enough to contain every point (never shrink)."""
    q = points_xy - e.center
    worst = float(np.einsum("ki,ij,kj->k", q, e.shape, q).max())
    if worst <= 1.0:
        return e
    s = math.sqrt(worst)
    return Ellipse(e.center, e.a * s, e.b * s, e.theta, e.z)


def _hull(pts: NDArray[np.float64]) -> NDArray[np.float64] | None:
    """Convex-hull vertices of a cluster, or None when it is (nearly) collinear."""
    spread = np.linalg.svd(pts - pts.mean(axis=0), compute_uv=False)
    if len(pts) < 3 or spread[1] <= _COLLINEAR_RATIO * max(spread[0], 1e-300):
        return None
    from scipy.spatial import ConvexHull, QhullError

    try:
        return pts[ConvexHull(pts).vertices]
    except QhullError:  # nearly collinear beyond what the ratio caught
        return None


def _from_shape(pts: NDArray, center: NDArray, shape: NDArray, min_axis: float) -> Ellipse:
    evals, evecs = np.linalg.eigh(shape)  # ascending: evals[0] belongs to the major axis
    a, b = 1.0 / math.sqrt(evals[0]), 1.0 / math.sqrt(evals[1])
    theta = math.atan2(evecs[1, 0], evecs[0, 0])
    return _enclose(pts, Ellipse(center, a, max(b, min_axis), theta))


def _check_xy(points_xy: Any, min_rows: int) -> NDArray[np.float64]:
    pts = np.asarray(points_xy, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 2 or len(pts) < min_rows:
        raise ValueError(f"points_xy must have shape (K, 2) with K >= {min_rows}, got {pts.shape}")
    if not np.isfinite(pts).all():
        raise ValueError("points_xy has NaN or inf coordinates")
    return pts


def fit_ellipse(points_xy: Any, cfg: EllipseFitConfig | None = None) -> Ellipse:
    """The enclosing ellipse of one cluster (see the module docstring for the rules).

    Args:
        points_xy: ``(K, 2)`` points, m, ``K >= 1``.
        cfg: Fit settings (defaults if None).

    Returns:
        An :class:`Ellipse` containing every point.
    """
    return _fit_clusters([_check_xy(points_xy, 1)], cfg or EllipseFitConfig())[0]


def _fit_clusters(clusters: list[NDArray[np.float64]], cfg: EllipseFitConfig) -> list[Ellipse]:
    """Ellipses of several clusters, with one batched Khachiyan run for all hulls."""
    hulls = [_hull(c) for c in clusters]
    spanning = [i for i, h in enumerate(hulls) if h is not None]
    out: list[Ellipse | None] = [
        None if h is not None else _segment_ellipse(c, cfg.min_axis)
        for c, h in zip(clusters, hulls, strict=True)
    ]
    if spanning:
        k = max(len(hulls[i]) for i in spanning)
        pad = np.zeros((len(spanning), k, 2))
        ok = np.zeros((len(spanning), k), bool)
        for r, i in enumerate(spanning):
            pad[r, : len(hulls[i])], ok[r, : len(hulls[i])] = hulls[i], True
        centers, shapes = mvee(pad, ok, cfg.tol, cfg.max_iter, cfg.backend)
        for r, i in enumerate(spanning):
            # a thin hull can end the weights on a segment: a shape that is not finite
            # or not positive definite (round-off) is fitted as the segment it is
            if np.isfinite(shapes[r]).all() and np.linalg.eigvalsh(shapes[r])[0] > 0.0:
                out[i] = _from_shape(clusters[i], centers[r], shapes[r], cfg.min_axis)
            else:
                out[i] = _segment_ellipse(clusters[i], cfg.min_axis)
    return out  # every slot is filled by now


def fit_ellipses(points: Any, cfg: EllipseFitConfig | None = None) -> list[Ellipse]:
    """Segment a cloud's ground projection and fit one ellipse per kept cluster.

    Args:
        points: ``(K, 2)`` ground-plane or ``(K, 3)`` points, m (x, y are fitted; z only
            sets each ellipse's mean height ``z``); ``K = 0`` gives no ellipse.
        cfg: Segmentation and fit settings (defaults if None).

    Returns:
        Ellipses of the clusters no wider than ``cfg.max_extent`` in x and y.
    """
    cfg = cfg or EllipseFitConfig()
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] not in (2, 3):
        raise ValueError(f"points must have shape (K, 2) or (K, 3), got {pts.shape}")
    if not np.isfinite(pts).all():
        raise ValueError("points has NaN or inf coordinates")
    xy = pts[:, :2]
    clusters = [
        idx
        for idx in cluster_points(xy, cfg)
        if not (np.ptp(xy[idx], axis=0) > cfg.max_extent).any()
    ]
    if not clusters:
        return []
    fitted = _fit_clusters([xy[idx] for idx in clusters], cfg)
    if pts.shape[1] == 2:
        return fitted
    return [
        dataclasses.replace(e, z=float(pts[idx, 2].mean()))
        for e, idx in zip(fitted, clusters, strict=True)
    ]
