"""The paper's comparison baselines (BASELINES.md), written to plug into our harness.

- :class:`SDFBarrier`: baseline B's smoothed signed-distance barrier of a rectangular
  footprint; a :class:`~pcbf_gym.cbf.Barrier`, so it runs in our CBF-QP and filter
  ("Mariner + baseline B").
- :class:`CirculationFilter`: baseline B's CBF-QP with circulation for a given
  direction ``omega`` (the rollout-based direction choice, B.4, lives elsewhere).
"""

from pcbf_gym.baselines.circulation import (
    CCW,
    CW,
    CirculationConfig,
    CirculationFilter,
)
from pcbf_gym.baselines.sdf_barrier import (
    RELEASE_FOOTPRINT,
    SDFBarrier,
    SDFBarrierConfig,
    SDFBarrierResult,
)

__all__ = [
    "CCW",
    "CW",
    "RELEASE_FOOTPRINT",
    "CirculationConfig",
    "CirculationFilter",
    "SDFBarrier",
    "SDFBarrierConfig",
    "SDFBarrierResult",
]
