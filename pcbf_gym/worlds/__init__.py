"""Static 2D worlds: obstacles, exact distances, occupancy grids, MJCF, generators.

Everything is in the world frame W (z up), in metres and radians. Obstacles are
vertical boxes and cylinders standing on the floor (z = 0).
"""

from __future__ import annotations

from pcbf_gym.worlds.generators import (
    PaperWorldConfig,
    WallWorldConfig,
    benchmark_worlds,
    empty_world,
    load_worlds_yaml,
    paper_world,
    prefetch_paper_worlds,
    save_worlds_yaml,
    wall_world,
    world_from_dict,
)
from pcbf_gym.worlds.obstacles import (
    Box,
    Cylinder,
    Obstacle,
    obstacle_distance,
    obstacle_from_dict,
)
from pcbf_gym.worlds.occupancy import OccupancyGrid, rasterize
from pcbf_gym.worlds.world import DEFAULT_HIGHLIGHT_RGBA, DEFAULT_OBSTACLE_RGBA, World

__all__ = [
    "DEFAULT_HIGHLIGHT_RGBA",
    "DEFAULT_OBSTACLE_RGBA",
    "Box",
    "Cylinder",
    "Obstacle",
    "OccupancyGrid",
    "PaperWorldConfig",
    "WallWorldConfig",
    "World",
    "benchmark_worlds",
    "empty_world",
    "load_worlds_yaml",
    "obstacle_distance",
    "obstacle_from_dict",
    "paper_world",
    "prefetch_paper_worlds",
    "rasterize",
    "save_worlds_yaml",
    "wall_world",
    "world_from_dict",
]
