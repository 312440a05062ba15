"""Exact, vectorised 2D geometry used by the worlds package (private module).

All coordinates are float64 metres in the plane of the world frame W (x, y; z up is
dropped because every obstacle is a vertical prism standing on the floor). Angles are
radians, counter-clockwise about +z. Arrays broadcast over leading dimensions ``...``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

# Unit-square corners in counter-clockwise order, scaled by the half extents.
_CORNER_SIGNS = np.array([[1.0, 1.0], [-1.0, 1.0], [-1.0, -1.0], [1.0, -1.0]])


# --------------------------------------------------------------------------- validation


def as_points(points_xy: Any, name: str = "points_xy") -> FloatArray:
    """Validate a batch of 2D points.

    Args:
        points_xy: (M, 2) array-like of x, y coordinates, m, world frame W.
        name: Parameter name used in error messages.

    Returns:
        (M, 2) float64 array (a copy when conversion was needed).

    Raises:
        ValueError: On a wrong shape or NaN/inf entries.
    """
    try:
        arr = np.asarray(points_xy, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise ValueError(f"{name} must be an (M, 2) array of numbers") from err
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise ValueError(f"{name} must have shape (M, 2), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} contains NaN or inf")
    return arr


def as_index_set(indices: Any, size: int, name: str) -> frozenset[int]:
    """Validate a collection of indices into a sequence of length ``size``.

    Raises:
        ValueError: If an entry is not an integer or is outside ``[0, size)``.
    """
    out = set()
    for idx in indices:
        if isinstance(idx, bool) or not isinstance(idx, (int, np.integer)):
            raise ValueError(f"{name} entries must be integers, got {idx!r}")
        if not 0 <= int(idx) < size:
            raise ValueError(f"{name} index {int(idx)} is out of range for {size} obstacles")
        out.add(int(idx))
    return frozenset(out)


# ----------------------------------------------------------------------------- geometry


def rotation(yaw: FloatArray | float) -> FloatArray:
    """Planar rotation matrices R(yaw).

    Args:
        yaw: (...) angles, rad.

    Returns:
        (..., 2, 2) float64 rotation matrices; ``R @ v`` rotates v by ``yaw``.
    """
    c, s = np.cos(yaw), np.sin(yaw)
    return np.stack([np.stack([c, -s], axis=-1), np.stack([s, c], axis=-1)], axis=-2)


def rect_corners(center: FloatArray, half: FloatArray, yaw: FloatArray) -> FloatArray:
    """Corners of rotated rectangles in counter-clockwise order.

    Args:
        center: (..., 2) rectangle centres, m.
        half: (..., 2) half extents along the rectangle's own x and y axes, m.
        yaw: (...) rectangle orientations, rad.

    Returns:
        (..., 4, 2) float64 corner coordinates, m.
    """
    local = _CORNER_SIGNS * np.asarray(half)[..., None, :]  # (..., 4, 2)
    rot = rotation(np.asarray(yaw))  # (..., 2, 2)
    return np.asarray(center)[..., None, :] + np.einsum("...ij,...kj->...ki", rot, local)


def rect_point_signed_distance(
    points: FloatArray, center: FloatArray, half: FloatArray, yaw: FloatArray
) -> FloatArray:
    """Exact signed distance from points to rotated rectangles (negative inside).

    Args:
        points: (..., 2) query points, m.
        center: (..., 2) rectangle centres, m (broadcast against ``points``).
        half: (..., 2) half extents, m.
        yaw: (...) rectangle orientations, rad.

    Returns:
        (...) float64 signed distances, m.
    """
    yaw = np.asarray(yaw, dtype=np.float64)
    c, s = np.cos(yaw), np.sin(yaw)
    rel = np.asarray(points) - np.asarray(center)
    # Rotate into the rectangle frame: q = R(yaw)^T rel.
    qx = c * rel[..., 0] + s * rel[..., 1]
    qy = -s * rel[..., 0] + c * rel[..., 1]
    half = np.asarray(half)
    dx = np.abs(qx) - half[..., 0]
    dy = np.abs(qy) - half[..., 1]
    outside = np.hypot(np.maximum(dx, 0.0), np.maximum(dy, 0.0))
    inside = np.minimum(np.maximum(dx, dy), 0.0)
    return outside + inside


def _point_segment_distance(points: FloatArray, seg_a: FloatArray, seg_b: FloatArray) -> FloatArray:
    """Distances between every point and every segment.

    Args:
        points: (..., P, 2) points, m.
        seg_a: (..., S, 2) segment start points, m.
        seg_b: (..., S, 2) segment end points, m.

    Returns:
        (..., P, S) float64 Euclidean distances, m.
    """
    p = points[..., :, None, :]
    a = seg_a[..., None, :, :]
    ab = (seg_b - seg_a)[..., None, :, :]
    denom = np.maximum(np.sum(ab * ab, axis=-1), 1e-300)
    t = np.clip(np.sum((p - a) * ab, axis=-1) / denom, 0.0, 1.0)
    closest = a + t[..., None] * ab
    return np.linalg.norm(p - closest, axis=-1)


def _edge_normals(poly: FloatArray) -> FloatArray:
    """Unit outward normals of the edges of counter-clockwise convex polygons.

    Args:
        poly: (..., N, 2) vertices, m, counter-clockwise.

    Returns:
        (..., N, 2) float64 unit normals.
    """
    edges = np.roll(poly, -1, axis=-2) - poly
    normals = np.stack([edges[..., 1], -edges[..., 0]], axis=-1)
    return normals / np.linalg.norm(normals, axis=-1, keepdims=True)


def convex_polygon_signed_distance(poly_a: FloatArray, poly_b: FloatArray) -> FloatArray:
    """Exact signed distance between pairs of convex polygons.

    When the polygons are disjoint, this is their Euclidean distance (attained between a
    vertex of one and an edge of the other). When they overlap, it is minus the
    penetration depth: the length of the shortest translation that separates them, found
    by the separating-axis theorem over all edge normals (exact for convex polygons).

    Args:
        poly_a: (..., N, 2) vertices of the first polygons, m, counter-clockwise.
        poly_b: (..., K, 2) vertices of the second polygons, m, counter-clockwise;
            leading dimensions broadcast against ``poly_a``.

    Returns:
        (...) float64 signed distances, m (0 when touching).
    """
    poly_a, poly_b = _broadcast_leading(np.asarray(poly_a), np.asarray(poly_b))
    # Separation along every edge normal (SAT).
    axes = np.concatenate([_edge_normals(poly_a), _edge_normals(poly_b)], axis=-2)
    proj_a = np.einsum("...kd,...nd->...kn", axes, poly_a)
    proj_b = np.einsum("...kd,...nd->...kn", axes, poly_b)
    overlap = np.minimum(
        proj_a.max(axis=-1) - proj_b.min(axis=-1), proj_b.max(axis=-1) - proj_a.min(axis=-1)
    )
    penetration = overlap.min(axis=-1)
    # Vertex-to-edge distances in both directions (exact when disjoint).
    next_a = np.roll(poly_a, -1, axis=-2)
    next_b = np.roll(poly_b, -1, axis=-2)
    d_ab = _point_segment_distance(poly_a, poly_b, next_b).min(axis=(-2, -1))
    d_ba = _point_segment_distance(poly_b, poly_a, next_a).min(axis=(-2, -1))
    separation = np.minimum(d_ab, d_ba)
    return np.where(penetration > 0.0, -penetration, separation)


def _broadcast_leading(poly_a: FloatArray, poly_b: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Broadcast the leading (batch) dimensions of two vertex arrays."""
    lead = np.broadcast_shapes(poly_a.shape[:-2], poly_b.shape[:-2])
    return (
        np.broadcast_to(poly_a, (*lead, *poly_a.shape[-2:])),
        np.broadcast_to(poly_b, (*lead, *poly_b.shape[-2:])),
    )


def format_numbers(values: Sequence[float]) -> str:
    """Format numbers for MJCF attributes with round-trip precision."""
    return " ".join(repr(float(v)) for v in values)
