"""``World``: a set of static obstacles with a start pose, a goal and map bounds.

All coordinates are in the world frame W (z up), in metres; angles in radians. The
world answers exact geometric queries (point and robot-footprint distances), rasterises
itself into an ``OccupancyGrid`` and writes itself as MJCF ``<geom>`` elements.

Example:
    >>> from pcbf_gym.worlds import Box, World
    >>> w = World(obstacles=(Box((2.0, 0.0), (0.5, 0.5)),), start=(0, 0, 0), goal=(4, 0))
    >>> round(w.footprint_distance((0.0, 0.0, 0.0), half_extents=(0.5, 0.25)), 6)
    1.0
"""

from __future__ import annotations

import re
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, replace
from typing import Any, TypeVar

import numpy as np

from pcbf_gym.config import ConfigError, from_dict
from pcbf_gym.utils import checks
from pcbf_gym.worlds._geometry import (
    FloatArray,
    as_index_set,
    as_points,
    convex_polygon_signed_distance,
    rect_corners,
    rect_point_signed_distance,
)
from pcbf_gym.worlds.obstacles import Box, Cylinder, Obstacle, obstacle_from_dict
from pcbf_gym.worlds.occupancy import OccupancyGrid, rasterize

__all__ = ["DEFAULT_HIGHLIGHT_RGBA", "DEFAULT_OBSTACLE_RGBA", "World", "parse_each"]

DEFAULT_OBSTACLE_RGBA: tuple[float, float, float, float] = (0.55, 0.55, 0.6, 1.0)
"""Colour of obstacles in ``World.mjcf_geoms`` (e.g. those already in the map)."""

DEFAULT_HIGHLIGHT_RGBA: tuple[float, float, float, float] = (0.85, 0.3, 0.2, 1.0)
"""Colour of highlighted obstacles in ``World.mjcf_geoms`` (e.g. ones added later)."""

_NAME_RE = re.compile(r"^[A-Za-z_][A-Za-z0-9_.\-]*$")

_T = TypeVar("_T")


def parse_each(
    items: Iterable[Any], parse: Callable[[Any], _T], label: Callable[[int], str]
) -> list[_T]:
    """``parse(item)`` of every item of a YAML list, in order.

    Args:
        items: The list's items (mappings, as YAML gives them).
        parse: Builds one item (e.g. :func:`~pcbf_gym.worlds.obstacles.obstacle_from_dict`).
        label: Names item ``i`` in an error (e.g. ``"world 3"``).

    Raises:
        ConfigError: That of ``parse``, prefixed with ``label(i)`` of the item it came from.
    """
    out = []
    for i, item in enumerate(items):
        try:
            out.append(parse(item))
        except ConfigError as err:
            raise ConfigError(f"{label(i)}: {err}") from err
    return out


def _check_rgba(rgba: Any, name: str) -> tuple[float, float, float, float]:
    values = checks.finite_vector(name, rgba, 4)
    if not all(0.0 <= v <= 1.0 for v in values):
        raise ValueError(f"{name} entries must lie in [0, 1], got {values}")
    return values  # type: ignore[return-value]


@dataclass(frozen=True)
class World:
    """Static obstacles plus the navigation task's start, goal and map bounds.

    Attributes:
        obstacles: The obstacles, in order; their index is used by ``occupancy_grid``
            (``exclude``) and ``mjcf_geoms`` (geom names, ``highlight``).
        start: (x, y, yaw) start pose of the robot base, m and rad, frame W.
        goal: (x, y) goal position, m, frame W.
        bounds: (xmin, xmax, ymin, ymax) area for occupancy maps and plots, m, frame W.
        name: Human-readable identifier (e.g. ``"paper_007"``).
        seed: Seed the world was generated from, or None for hand-made worlds.
        dropped: Labels of obstacles a generator tried to place but could not (they are
            not in ``obstacles``); empty for hand-made worlds.
    """

    obstacles: tuple[Obstacle, ...] = ()
    start: tuple[float, float, float] = (0.0, 0.0, 0.0)
    goal: tuple[float, float] = (5.0, 0.0)
    bounds: tuple[float, float, float, float] = (-6.0, 6.0, -6.0, 6.0)
    name: str = "world"
    seed: int | None = None
    dropped: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        obstacles = tuple(self.obstacles)
        for i, obs in enumerate(obstacles):
            if not isinstance(obs, (Box, Cylinder)):
                raise ValueError(f"obstacles[{i}] must be a Box or Cylinder, got {obs!r}")
        object.__setattr__(self, "obstacles", obstacles)
        object.__setattr__(self, "start", checks.finite_vector("start", self.start, 3))
        object.__setattr__(self, "goal", checks.finite_vector("goal", self.goal, 2))
        bounds = checks.finite_vector("bounds", self.bounds, 4)
        if not (bounds[0] < bounds[1] and bounds[2] < bounds[3]):
            raise ValueError(f"bounds must satisfy xmin < xmax and ymin < ymax, got {bounds}")
        object.__setattr__(self, "bounds", bounds)
        if not isinstance(self.name, str):
            raise ValueError(f"name must be a string, got {self.name!r}")
        if self.seed is not None:
            if isinstance(self.seed, bool) or not isinstance(self.seed, (int, np.integer)):
                raise ValueError(f"seed must be an integer or None, got {self.seed!r}")
            object.__setattr__(self, "seed", int(self.seed))
        dropped = tuple(self.dropped)
        if not all(isinstance(d, str) for d in dropped):
            raise ValueError(f"dropped must hold strings, got {dropped!r}")
        object.__setattr__(self, "dropped", dropped)

    # ------------------------------------------------------------------ distances

    def distance(self, points_xy: Any) -> FloatArray:
        """Signed distance from each point to the nearest obstacle footprint.

        Outside all obstacles this is the exact Euclidean distance to their union; inside
        it is negative: the minimum over obstacles of each one's signed distance (for
        overlapping obstacles, the depth in the deepest single obstacle).

        Args:
            points_xy: (M, 2) float (x, y) points, m, frame W.

        Returns:
            (M,) float64 distances, m; +inf everywhere when the world has no obstacles.

        Raises:
            ValueError: If ``points_xy`` is not (M, 2) or holds NaN/inf.
        """
        pts = as_points(points_xy)
        out = np.full(len(pts), np.inf)
        for obs in self.obstacles:
            out = np.minimum(out, obs.signed_distance(pts))
        return out

    def footprint_distance(
        self,
        pose: Any,
        half_extents: Any,
        offset: Any = (0.0, 0.0),
    ) -> float:
        """Exact distance between a rectangular robot footprint and the nearest obstacle.

        Args:
            pose: (x, y, yaw) of the robot base, m and rad, frame W.
            half_extents: (hx, hy) footprint half extents along body x and y, m, > 0.
            offset: (ox, oy) footprint centre in the body frame B, m.

        Returns:
            Minimum footprint-to-obstacle gap, m: positive when clear, 0 when touching,
            minus the penetration depth (shortest separating translation against the
            deepest obstacle) when overlapping; +inf without obstacles.

        Raises:
            ValueError: On a wrong length, NaN/inf, or non-positive half extents.
        """
        pose_t = checks.finite_vector("pose", pose, 3)
        return float(self.footprint_distances(np.array([pose_t]), half_extents, offset)[0])

    def footprint_distances(
        self,
        poses: Any,
        half_extents: Any,
        offset: Any = (0.0, 0.0),
    ) -> FloatArray:
        """Vectorised ``footprint_distance`` over many poses (e.g. a trajectory).

        Args:
            poses: (T, 3) float (x, y, yaw) robot base poses, m and rad, frame W.
            half_extents: (hx, hy) footprint half extents along body x and y, m, > 0.
            offset: (ox, oy) footprint centre in the body frame B, m.

        Returns:
            (T,) float64 signed distances, m (see ``footprint_distance``).

        Raises:
            ValueError: On wrong shapes, NaN/inf, or non-positive half extents.
        """
        poses_arr = checks.finite_array("poses", poses, ("T", 3))
        half = np.array(checks.positive_vector("half_extents", half_extents, 2))
        off = np.array(checks.finite_vector("offset", offset, 2))
        yaw = poses_arr[:, 2]
        c, s = np.cos(yaw), np.sin(yaw)
        centers = poses_arr[:, :2] + np.stack(
            [c * off[0] - s * off[1], s * off[0] + c * off[1]], axis=-1
        )  # (T, 2)
        out = np.full(len(poses_arr), np.inf)
        boxes = [o for o in self.obstacles if isinstance(o, Box)]
        cylinders = [o for o in self.obstacles if isinstance(o, Cylinder)]
        if boxes and len(poses_arr):
            foot = rect_corners(centers, np.broadcast_to(half, centers.shape), yaw)  # (T, 4, 2)
            box_corners = np.stack([b.corners() for b in boxes])  # (K, 4, 2)
            sd = convex_polygon_signed_distance(foot[:, None], box_corners[None])  # (T, K)
            out = np.minimum(out, sd.min(axis=1))
        if cylinders and len(poses_arr):
            cyl_c = np.array([cy.center for cy in cylinders])  # (L, 2)
            radii = np.array([cy.radius for cy in cylinders])  # (L,)
            sd = (
                rect_point_signed_distance(cyl_c[None], centers[:, None], half, yaw[:, None])
                - radii
            )  # (T, L)
            out = np.minimum(out, sd.min(axis=1))
        return out

    # ------------------------------------------------------------------ maps and MJCF

    def occupancy_grid(
        self,
        resolution: float = 0.05,
        exclude: Iterable[int] = (),
        inflate: float = 0.0,
    ) -> OccupancyGrid:
        """Rasterise the obstacles over ``bounds``.

        Args:
            resolution: Cell size, m, > 0.
            exclude: Obstacle indices to leave out (e.g. obstacles "added after the map
                was made", which only the point-cloud filter should see).
            inflate: Growth radius, m, >= 0; a cell is occupied when the signed distance
                from its centre to an included obstacle is <= ``inflate``.

        Returns:
            ``OccupancyGrid`` with origin (xmin, ymin) of ``bounds``.

        Raises:
            ValueError: On an out-of-range index, resolution <= 0 or inflate < 0.
        """
        skip = as_index_set(exclude, len(self.obstacles), "exclude")
        kept = [o for i, o in enumerate(self.obstacles) if i not in skip]
        return rasterize(kept, self.bounds, resolution=resolution, inflate=inflate)

    def mjcf_geoms(
        self,
        prefix: str = "obs",
        rgba: Any = DEFAULT_OBSTACLE_RGBA,
        highlight: Iterable[int] = (),
        highlight_rgba: Any = DEFAULT_HIGHLIGHT_RGBA,
    ) -> str:
        """MJCF ``<geom>`` elements for the obstacles, to paste into a ``<worldbody>``.

        Geom ``i`` is named ``f"{prefix}_{i}"``. Boxes use ``size="hx hy h/2"``,
        ``pos="x y h/2"`` and a ``quat`` for the yaw (independent of the compiler's angle
        unit); cylinders use ``size="r h/2"``. Every geom has ``contype="1"
        conaffinity="1" group="0"``.

        Args:
            prefix: Geom name prefix (letters, digits, ``_ . -``; not starting with a digit).
            rgba: (r, g, b, a) colour in [0, 1] of ordinary obstacles.
            highlight: Obstacle indices drawn in ``highlight_rgba`` instead.
            highlight_rgba: (r, g, b, a) colour in [0, 1] of highlighted obstacles.

        Returns:
            The geoms, one per line (empty string without obstacles).

        Raises:
            ValueError: On a bad prefix, colour or index.
        """
        if not isinstance(prefix, str) or not _NAME_RE.match(prefix):
            raise ValueError(f"prefix must be a valid MJCF name fragment, got {prefix!r}")
        base = _check_rgba(rgba, "rgba")
        hl = _check_rgba(highlight_rgba, "highlight_rgba")
        marked = as_index_set(highlight, len(self.obstacles), "highlight")
        return "\n".join(
            obs.mjcf(f"{prefix}_{i}", hl if i in marked else base)
            for i, obs in enumerate(self.obstacles)
        )

    # ------------------------------------------------------------------ editing

    def with_obstacles(self, *obstacles: Obstacle) -> World:
        """Return a copy with ``obstacles`` appended (their indices follow the old ones)."""
        return replace(self, obstacles=(*self.obstacles, *obstacles))

    def without_obstacles(self, indices: Iterable[int]) -> World:
        """Return a copy without the obstacles at ``indices`` (the rest keep their order).

        Raises:
            ValueError: On an out-of-range index.
        """
        skip = as_index_set(indices, len(self.obstacles), "indices")
        kept = tuple(o for i, o in enumerate(self.obstacles) if i not in skip)
        return replace(self, obstacles=kept)

    # ------------------------------------------------------------------ serialisation

    def to_dict(self) -> dict[str, Any]:
        """Plain-Python mapping (lists, floats, strings) that ``from_dict`` reads back."""
        return {
            "name": self.name,
            "seed": self.seed,
            "start": list(self.start),
            "goal": list(self.goal),
            "bounds": list(self.bounds),
            "obstacles": [o.to_dict() for o in self.obstacles],
            "dropped": list(self.dropped),
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> World:
        """Build a world from a mapping such as ``to_dict`` produces.

        Every key is optional (defaults as in the class); each obstacle needs a ``type``
        (``box`` or ``cylinder``) plus that class's fields.

        Raises:
            ConfigError: On an unknown key (world or obstacle) or a malformed obstacle.
            ValueError: On an invalid value.
        """
        if not isinstance(data, Mapping):
            raise ConfigError(f"a world must be a mapping, got {data!r}")
        data = dict(data)
        raw = data.pop("obstacles", None) or []
        if not isinstance(raw, (list, tuple)):
            raise ConfigError(f"world 'obstacles' must be a list, got {raw!r}")
        where = data.get("name", "world")
        obstacles = parse_each(raw, obstacle_from_dict, lambda i: f"{where}: obstacles[{i}]")
        world = from_dict(cls, data, _where=str(where))
        return replace(world, obstacles=tuple(obstacles))
