"""2D occupancy grids of a world's obstacles, for global planners and plots.

Cell ``(row, col)`` covers ``x in [ox + col*res, ox + (col+1)*res)`` and
``y in [oy + row*res, oy + (row+1)*res)`` in the world frame W, where ``(ox, oy)`` is the
grid's lower-left corner: rows index y, columns index x (so ``occupied[row, col]`` reads
like an image with y growing upwards when plotted with ``origin="lower"``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from pcbf_gym.utils import checks
from pcbf_gym.worlds._geometry import (
    FloatArray,
    as_points,
)
from pcbf_gym.worlds.obstacles import Obstacle

__all__ = ["OccupancyGrid", "rasterize"]

IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]


@dataclass(frozen=True, eq=False)
class OccupancyGrid:
    """A boolean occupancy grid in the plane of the world frame W.

    Attributes:
        occupied: (H, W) bool, read-only; ``occupied[row, col]`` is True when the cell is
            blocked. Row = y index, column = x index.
        origin: (x, y) of the grid's lower-left corner, m, frame W.
        resolution: Cell edge length, m, > 0.
    """

    occupied: BoolArray
    origin: tuple[float, float]
    resolution: float

    def __post_init__(self) -> None:
        occ = np.asarray(self.occupied)
        if occ.ndim != 2 or occ.shape[0] == 0 or occ.shape[1] == 0:
            raise ValueError(f"occupied must be a non-empty (H, W) array, got shape {occ.shape}")
        if occ.dtype != np.bool_:
            raise ValueError(f"occupied must have dtype bool, got {occ.dtype}")
        occ = occ.copy()
        occ.setflags(write=False)
        object.__setattr__(self, "occupied", occ)
        object.__setattr__(self, "origin", checks.finite_vector("origin", self.origin, 2))
        object.__setattr__(self, "resolution", checks.positive("resolution", self.resolution))

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, OccupancyGrid):
            return NotImplemented
        return (
            self.origin == other.origin
            and self.resolution == other.resolution
            and self.occupied.shape == other.occupied.shape
            and bool(np.array_equal(self.occupied, other.occupied))
        )

    __hash__ = None  # type: ignore[assignment]

    @property
    def shape(self) -> tuple[int, int]:
        """(H, W): number of rows (y) and columns (x)."""
        return (int(self.occupied.shape[0]), int(self.occupied.shape[1]))

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """(xmin, xmax, ymin, ymax) covered by the grid's cells, m, frame W."""
        h, w = self.shape
        ox, oy = self.origin
        return (ox, ox + w * self.resolution, oy, oy + h * self.resolution)

    def world_to_cell(self, points_xy: Any) -> IntArray:
        """Cell indices containing each point.

        Args:
            points_xy: (M, 2) float (x, y) points, m, frame W.

        Returns:
            (M, 2) int64 ``(row, col)`` indices; points outside the grid give indices
            outside ``[0, H) x [0, W)`` (check with ``in_grid``).

        Raises:
            ValueError: If ``points_xy`` is not (M, 2) or holds NaN/inf.
        """
        pts = as_points(points_xy)
        rel = (pts - np.array(self.origin)) / self.resolution
        return np.floor(rel[:, ::-1]).astype(np.int64)

    def cell_to_world(self, cells: Any) -> FloatArray:
        """Centres of cells.

        Args:
            cells: (M, 2) integer ``(row, col)`` indices (need not lie inside the grid).

        Returns:
            (M, 2) float64 (x, y) cell centres, m, frame W.

        Raises:
            ValueError: If ``cells`` is not an (M, 2) integer array.
        """
        idx = _as_cells(cells)
        xy = (idx[:, ::-1].astype(np.float64) + 0.5) * self.resolution
        return xy + np.array(self.origin)

    def in_grid(self, cells: Any) -> BoolArray:
        """Whether each ``(row, col)`` index lies inside the grid.

        Args:
            cells: (M, 2) integer ``(row, col)`` indices.

        Returns:
            (M,) bool.
        """
        idx = _as_cells(cells)
        h, w = self.shape
        return (idx[:, 0] >= 0) & (idx[:, 0] < h) & (idx[:, 1] >= 0) & (idx[:, 1] < w)

    def is_free(self, points_xy: Any) -> BoolArray:
        """Whether each point lies in a free cell (points outside the grid are occupied).

        Args:
            points_xy: (M, 2) float (x, y) points, m, frame W.

        Returns:
            (M,) bool; True only for points inside the grid in an unoccupied cell.

        Raises:
            ValueError: If ``points_xy`` is not (M, 2) or holds NaN/inf.
        """
        cells = self.world_to_cell(points_xy)
        inside = self.in_grid(cells)
        free = np.zeros(len(cells), dtype=bool)
        rows, cols = cells[inside, 0], cells[inside, 1]
        free[inside] = ~self.occupied[rows, cols]
        return free

    def cell_centers(self) -> FloatArray:
        """(H, W, 2) float64 (x, y) centres of all cells, m, frame W."""
        return _cell_centers(self.origin, self.resolution, self.shape)


def _as_cells(cells: Any) -> IntArray:
    arr = np.asarray(cells)
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise ValueError(f"cells must have shape (M, 2), got {arr.shape}")
    if arr.size and not np.issubdtype(arr.dtype, np.integer):
        raise ValueError(f"cells must be integer (row, col) indices, got dtype {arr.dtype}")
    return arr.astype(np.int64)


def _cell_centers(
    origin: tuple[float, float], resolution: float, shape: tuple[int, int]
) -> FloatArray:
    h, w = shape
    xs = origin[0] + (np.arange(w) + 0.5) * resolution
    ys = origin[1] + (np.arange(h) + 0.5) * resolution
    gx, gy = np.meshgrid(xs, ys)  # (H, W) each, row = y
    return np.stack([gx, gy], axis=-1)


def _cells_along(length: float, resolution: float) -> int:
    # Tolerance keeps e.g. 12 / 0.05 = 240.00000000000003 at 240 cells.
    return max(1, math.ceil(length / resolution - 1e-9))


def rasterize(
    obstacles: Sequence[Obstacle],
    bounds: tuple[float, float, float, float],
    resolution: float = 0.05,
    inflate: float = 0.0,
) -> OccupancyGrid:
    """Rasterise obstacles: a cell is occupied when its centre is within ``inflate``.

    Args:
        obstacles: Obstacles to draw (all of them; filter before calling).
        bounds: (xmin, xmax, ymin, ymax) area to cover, m, frame W; the grid's origin is
            (xmin, ymin) and it extends up to one cell past xmax/ymax when the extent is
            not a multiple of ``resolution``.
        resolution: Cell size, m, > 0.
        inflate: Growth radius, m, >= 0: a cell is occupied when the signed distance from
            its centre to some obstacle is <= ``inflate``.

    Returns:
        The ``OccupancyGrid``.

    Raises:
        ValueError: On non-finite or inconsistent bounds, resolution <= 0 or inflate < 0.
    """
    xmin, xmax, ymin, ymax = checks.finite_vector("bounds", bounds, 4)
    if not (xmin < xmax and ymin < ymax):
        raise ValueError(f"bounds must satisfy xmin < xmax and ymin < ymax, got {bounds}")
    resolution = checks.positive("resolution", resolution)
    inflate = checks.finite("inflate", inflate)
    if inflate < 0.0:
        raise ValueError(f"inflate must be >= 0, got {inflate}")
    shape = (_cells_along(ymax - ymin, resolution), _cells_along(xmax - xmin, resolution))
    centers = _cell_centers((xmin, ymin), resolution, shape).reshape(-1, 2)
    occupied = np.zeros(len(centers), dtype=bool)
    for obs in obstacles:
        occupied |= obs.signed_distance(centers) <= inflate
    return OccupancyGrid(occupied.reshape(shape), (xmin, ymin), resolution)
