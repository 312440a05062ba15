"""The crowd scenario's world: an open corridor that only pedestrians share with the robot.

The robot crosses a ``length x width`` arena along x, from ``(-length/2 + 1, 0)`` to
``(length/2 - 1, 0)``; the arena's bounds keep the pedestrians of a crowd motion
(:class:`~pcbf_gym.worlds.motion.MotionConfig` ``crowd``) inside it, walking between
goals drawn across the whole corridor, so they cross the robot's line from either side
and walk along it. The corridor has no walls (baseline A drops clusters wider than
3 m, so walls would be invisible to it; the bounds play their part for the crowd).
"""

from __future__ import annotations

from pcbf_gym.utils import checks
from pcbf_gym.worlds.world import World

__all__ = ["corridor_world"]


def corridor_world(seed: int, length: float = 12.0, width: float = 4.0) -> World:
    """Corridor world ``seed`` (the seed only varies the crowd a motion config draws).

    Args:
        seed: World seed (>= 0): the motion plan of a crowd is drawn from it.
        length: Corridor length along x, m (> 2).
        width: Corridor width along y, m (> 0).

    Returns:
        A world without obstacles, bounds ``(-length/2, length/2, -width/2, width/2)``.
    """
    seed = checks.integer("seed", seed, minimum=0)
    length = checks.positive("length", length)
    width = checks.positive("width", width)
    checks.require(length > 2.0, "length", length, "> 2 m (the start and goal lie 1 m in)")
    half = 0.5 * length
    return World(
        obstacles=(),
        start=(-half + 1.0, 0.0, 0.0),
        goal=(half - 1.0, 0.0),
        bounds=(-half, half, -0.5 * width, 0.5 * width),
        name=f"corridor_{seed:03d}",
        seed=seed,
    )
