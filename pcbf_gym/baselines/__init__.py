"""The paper's comparison baselines, written to plug into our harness.

Baseline A after Jian et al. (ICRA 2023), baseline B after Unlu et al. (ICRA 2024).

- :class:`SDFBarrier`: baseline B's smoothed signed-distance barrier of a rectangular
  footprint; a :class:`~pcbf_gym.cbf.Barrier`, so it runs in our CBF-QP and filter
  ("Mariner + baseline B").
- :class:`CirculationFilter`: baseline B's CBF-QP with circulation for a given
  direction ``omega`` (the rollout-based direction choice lives elsewhere).
- :class:`EllipseBarrier`: baseline A's ellipse barrier of DBSCAN clusters (needs the
  ``baselines`` extra: scikit-learn); a :class:`~pcbf_gym.cbf.Barrier` too
  ("Mariner + baseline A").
- :class:`EllipseNMPC`: baseline A's discrete-time CBF NMPC (CasADi + IPOPT, the
  ``baselines`` extra); with ellipse velocities it predicts their centres.
- :class:`EllipseTracker`: constant-velocity Kalman tracking of baseline A's ellipses
  across scans (world frame, the robot's motion removed).
- :class:`VelocityObstacleShield`: the admissible command closest to a reference,
  outside every truncated velocity obstacle of tracked discs.

The closed-loop agents built on them are consumers of the library and live in the
top-level ``agents`` package: ``agents.nmpc.NMPCAgent`` (baseline A) and
``agents.circulation.CirculationAgent`` (baseline B, with the rollout-based direction
choice of :mod:`~pcbf_gym.baselines.direction_choice`).

The heavy dependencies are imported on first use, so ``import pcbf_gym.baselines``
works without the extra.
"""

from pcbf_gym.baselines.circulation import (
    CCW,
    CW,
    CirculationConfig,
    CirculationFilter,
)
from pcbf_gym.baselines.ellipse_barrier import (
    EllipseBarrier,
    EllipseBarrierConfig,
    EllipseBarrierResult,
)
from pcbf_gym.baselines.ellipse_fit import Ellipse, EllipseFitConfig, fit_ellipse, fit_ellipses
from pcbf_gym.baselines.nmpc import EllipseNMPC, NMPCConfig, NMPCInfo
from pcbf_gym.baselines.sdf_barrier import (
    RELEASE_FOOTPRINT,
    SDFBarrier,
    SDFBarrierConfig,
    SDFBarrierResult,
)
from pcbf_gym.baselines.tracking import EllipseTracker, Track, TrackerConfig
from pcbf_gym.baselines.velocity_obstacle import VelocityObstacleShield, VOConfig, VOResult

__all__ = [
    "CCW",
    "CW",
    "RELEASE_FOOTPRINT",
    "CirculationConfig",
    "CirculationFilter",
    "Ellipse",
    "EllipseBarrier",
    "EllipseBarrierConfig",
    "EllipseBarrierResult",
    "EllipseFitConfig",
    "EllipseNMPC",
    "EllipseTracker",
    "NMPCConfig",
    "NMPCInfo",
    "SDFBarrier",
    "SDFBarrierConfig",
    "SDFBarrierResult",
    "Track",
    "TrackerConfig",
    "VOConfig",
    "VOResult",
    "VelocityObstacleShield",
    "fit_ellipse",
    "fit_ellipses",
]
