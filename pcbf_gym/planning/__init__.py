"""Planning: local preview planning (Mariner) and global planning.

- :class:`Mariner`: needle-based preview planner; picks a collision-free local subgoal
  toward a target from the body-frame point cloud (one cloud or a batch).
- :class:`GlobalPlanner`: RRT* waypoints on a 2D occupancy map.
"""

from pcbf_gym.planning.global_planner import (
    DEFAULT_INFLATE,
    GlobalPath,
    GlobalPlanner,
    GlobalPlannerConfig,
    path_is_free,
)
from pcbf_gym.planning.mariner import Mariner, MarinerConfig
from pcbf_gym.planning.mariner_types import MarinerBatchResult, MarinerResult

__all__ = [
    "DEFAULT_INFLATE",
    "GlobalPath",
    "GlobalPlanner",
    "GlobalPlannerConfig",
    "Mariner",
    "MarinerBatchResult",
    "MarinerConfig",
    "MarinerResult",
    "path_is_free",
]
