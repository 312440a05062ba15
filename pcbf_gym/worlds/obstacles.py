"""Static obstacles: vertical boxes and cylinders standing on the floor (z = 0).

Every obstacle is a vertical prism occupying ``0 <= z <= height`` in the world frame W
(z up), so its cross-section is the same at every height below its top; a LiDAR plane
at about 0.52 m above the floor crosses every obstacle of the default height 1.0 m.
Distances are therefore computed exactly in 2D (x, y), in metres.

Example:
    >>> box = Box(center=(1.0, 0.0), half_size=(0.5, 0.25))
    >>> float(box.signed_distance([[2.0, 0.0]])[0])
    0.5
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import MISSING, dataclass, fields
from typing import Any, ClassVar

import numpy as np

from pcbf_gym.config import ConfigError, from_dict, require
from pcbf_gym.utils import checks
from pcbf_gym.worlds._geometry import (
    FloatArray,
    as_points,
    convex_polygon_signed_distance,
    format_numbers,
    rect_corners,
    rect_point_signed_distance,
)

__all__ = [
    "Box",
    "Cylinder",
    "Obstacle",
    "obstacle_distance",
    "obstacle_from_dict",
]


@dataclass(frozen=True)
class Box:
    """A vertical box (rectangular prism) standing on the floor, rotated about z.

    Attributes:
        center: (x, y) centre of the footprint, m, world frame W.
        half_size: (hx, hy) half extents along the box's own x and y axes, m, > 0.
        height: Full height above the floor, m, > 0 (the box spans 0 <= z <= height).
        yaw: Rotation about +z from W's x axis to the box's x axis, rad.
        label: Free-form tag (e.g. ``"vertical_0"``); not used by any geometry.
    """

    center: tuple[float, float]
    half_size: tuple[float, float]
    height: float = 1.0
    yaw: float = 0.0
    label: str = ""

    kind: ClassVar[str] = "box"

    def __post_init__(self) -> None:
        object.__setattr__(self, "center", checks.finite_vector("Box.center", self.center, 2))
        half = checks.finite_vector("Box.half_size", self.half_size, 2)
        if min(half) <= 0.0:
            raise ValueError(f"Box.half_size must be > 0, got {half}")
        object.__setattr__(self, "half_size", half)
        object.__setattr__(self, "height", checks.positive("Box.height", self.height))
        object.__setattr__(self, "yaw", checks.finite("Box.yaw", self.yaw))
        require(isinstance(self.label, str), "label", self.label, "a string")

    def corners(self) -> FloatArray:
        """Footprint corners.

        Returns:
            (4, 2) float64 corner (x, y) coordinates, m, world frame W, counter-clockwise.
        """
        return rect_corners(np.array(self.center), np.array(self.half_size), np.array(self.yaw))

    def signed_distance(self, points_xy: Any) -> FloatArray:
        """Exact 2D signed distance from points to the footprint (negative inside).

        Args:
            points_xy: (M, 2) float array of (x, y) points, m, world frame W.

        Returns:
            (M,) float64 signed distances, m: Euclidean distance to the rectangle when
            outside, minus the distance to its boundary when inside.

        Raises:
            ValueError: If ``points_xy`` is not (M, 2) or holds NaN/inf.
        """
        pts = as_points(points_xy)
        return rect_point_signed_distance(
            pts, np.array(self.center), np.array(self.half_size), np.array(self.yaw)
        )

    def aabb(self) -> tuple[float, float, float, float]:
        """Axis-aligned bounds (xmin, xmax, ymin, ymax) of the footprint, m, frame W."""
        c = self.corners()
        return (
            float(c[:, 0].min()),
            float(c[:, 0].max()),
            float(c[:, 1].min()),
            float(c[:, 1].max()),
        )

    def mjcf(self, name: str, rgba: tuple[float, float, float, float]) -> str:
        """One MJCF ``<geom>`` element for this box (see ``World.mjcf_geoms``)."""
        hx, hy = self.half_size
        half_h = 0.5 * self.height
        quat = (math.cos(0.5 * self.yaw), 0.0, 0.0, math.sin(0.5 * self.yaw))
        return (
            f'<geom name="{name}" type="box" pos="{format_numbers((*self.center, half_h))}" '
            f'size="{format_numbers((hx, hy, half_h))}" quat="{format_numbers(quat)}" '
            f'rgba="{format_numbers(rgba)}" contype="1" conaffinity="1" group="0"/>'
        )

    def to_dict(self) -> dict[str, Any]:
        """Plain-Python mapping (YAML friendly) with a ``type: box`` entry."""
        return {
            "type": "box",
            "center": list(self.center),
            "half_size": list(self.half_size),
            "height": self.height,
            "yaw": self.yaw,
            "label": self.label,
        }


@dataclass(frozen=True)
class Cylinder:
    """A vertical cylinder standing on the floor.

    Attributes:
        center: (x, y) axis position, m, world frame W.
        radius: Radius, m, > 0.
        height: Full height above the floor, m, > 0 (spans 0 <= z <= height).
        label: Free-form tag (e.g. ``"horizontal_2"``); not used by any geometry.
    """

    center: tuple[float, float]
    radius: float
    height: float = 1.0
    label: str = ""

    kind: ClassVar[str] = "cylinder"

    def __post_init__(self) -> None:
        object.__setattr__(self, "center", checks.finite_vector("Cylinder.center", self.center, 2))
        object.__setattr__(self, "radius", checks.positive("Cylinder.radius", self.radius))
        object.__setattr__(self, "height", checks.positive("Cylinder.height", self.height))
        require(isinstance(self.label, str), "label", self.label, "a string")

    def signed_distance(self, points_xy: Any) -> FloatArray:
        """Exact 2D signed distance from points to the circular footprint.

        Args:
            points_xy: (M, 2) float array of (x, y) points, m, world frame W.

        Returns:
            (M,) float64 signed distances, m (``|p - center| - radius``; negative inside).

        Raises:
            ValueError: If ``points_xy`` is not (M, 2) or holds NaN/inf.
        """
        pts = as_points(points_xy)
        return np.linalg.norm(pts - np.array(self.center), axis=1) - self.radius

    def aabb(self) -> tuple[float, float, float, float]:
        """Axis-aligned bounds (xmin, xmax, ymin, ymax) of the footprint, m, frame W."""
        x, y = self.center
        r = self.radius
        return (x - r, x + r, y - r, y + r)

    def mjcf(self, name: str, rgba: tuple[float, float, float, float]) -> str:
        """One MJCF ``<geom>`` element for this cylinder (see ``World.mjcf_geoms``)."""
        half_h = 0.5 * self.height
        return (
            f'<geom name="{name}" type="cylinder" pos="{format_numbers((*self.center, half_h))}" '
            f'size="{format_numbers((self.radius, half_h))}" rgba="{format_numbers(rgba)}" '
            'contype="1" conaffinity="1" group="0"/>'
        )

    def to_dict(self) -> dict[str, Any]:
        """Plain-Python mapping (YAML friendly) with a ``type: cylinder`` entry."""
        return {
            "type": "cylinder",
            "center": list(self.center),
            "radius": self.radius,
            "height": self.height,
            "label": self.label,
        }


Obstacle = Box | Cylinder
"""Any obstacle type the worlds package knows."""

_TYPES: dict[str, type[Box] | type[Cylinder]] = {"box": Box, "cylinder": Cylinder}


def obstacle_distance(a: Obstacle, b: Obstacle) -> float:
    """Exact surface-to-surface signed distance between two obstacle footprints.

    Args:
        a: First obstacle.
        b: Second obstacle.

    Returns:
        Gap between the footprints, m; 0 when touching, minus the penetration depth
        (shortest separating translation) when they overlap.

    Raises:
        ValueError: If an argument is not a ``Box`` or ``Cylinder``.
    """
    for name, obs in (("a", a), ("b", b)):
        if not isinstance(obs, (Box, Cylinder)):
            raise ValueError(f"{name} must be a Box or Cylinder, got {type(obs).__name__}")
    if isinstance(a, Cylinder) and isinstance(b, Cylinder):
        gap = math.hypot(a.center[0] - b.center[0], a.center[1] - b.center[1])
        return gap - a.radius - b.radius
    if isinstance(a, Cylinder):
        a, b = b, a
    if isinstance(b, Cylinder):
        return float(a.signed_distance(np.array([b.center]))[0]) - b.radius
    return float(convex_polygon_signed_distance(a.corners(), b.corners()))


def obstacle_from_dict(data: Mapping[str, Any]) -> Obstacle:
    """Build an obstacle from a mapping such as ``Box.to_dict()`` produces.

    Args:
        data: ``{"type": "box" | "cylinder", ...fields of that class...}``.

    Returns:
        The ``Box`` or ``Cylinder``.

    Raises:
        ConfigError: If ``type`` is missing or unknown, a key is not a field of the class,
            or a required field (``center``, ``half_size`` / ``radius``) is missing.
        ValueError: If a value is invalid (e.g. a non-positive size).
    """
    if not isinstance(data, Mapping):
        raise ConfigError(f"an obstacle must be a mapping, got {data!r}")
    kind = data.get("type")
    if kind not in _TYPES:
        raise ConfigError(f"obstacle 'type' must be one of {sorted(_TYPES)}, got {kind!r}")
    cls = _TYPES[kind]
    rest = {k: v for k, v in data.items() if k != "type"}
    required = [f.name for f in fields(cls) if f.default is MISSING]
    missing = [name for name in required if name not in rest]
    if missing:
        raise ConfigError(f"{kind} obstacle is missing key(s): {', '.join(missing)}")
    return from_dict(cls, rest, _where=kind)
