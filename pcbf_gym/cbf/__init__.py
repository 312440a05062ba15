"""Point-cloud control barrier functions and the CBF-QP safety filter.

- :class:`Vessel`: the higher-order-ellipsoid point-cloud CBF (one cloud or a batch).
- :class:`CBFQP`: the CBF-QP filter (closed form, exact within bounds, or OSQP with extra
  constraints).
- :class:`BatchSafetyFilter`: Vessel + CBF-QP (bounds, lag row) for ``B`` environments.
"""

from pcbf_gym.cbf.barrier import Barrier, BarrierResult
from pcbf_gym.cbf.batch_filter import BatchFilterResult, BatchSafetyFilter
from pcbf_gym.cbf.qp import CBFQP, CBFQPConfig, QPInfo, closed_form
from pcbf_gym.cbf.vessel import Vessel, VesselConfig
from pcbf_gym.cbf.vessel_types import VesselBatchResult, VesselResult

__all__ = [
    "CBFQP",
    "Barrier",
    "BarrierResult",
    "BatchFilterResult",
    "BatchSafetyFilter",
    "CBFQPConfig",
    "QPInfo",
    "Vessel",
    "VesselBatchResult",
    "VesselConfig",
    "VesselResult",
    "closed_form",
]
