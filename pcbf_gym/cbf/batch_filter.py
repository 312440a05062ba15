"""Vessel + closed-form CBF-QP for ``B`` environments in one call.

:class:`BatchSafetyFilter` is what a vector environment needs: ``B`` masked clouds and
``B`` reference actions in, ``B`` safe actions out. On the Warp backend the Vessel and
the QP run in one fused kernel launch; inputs may stay on the GPU (torch or Warp
arrays) and the outputs then stay there too.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import warp as wp

from pcbf_gym.cbf.qp import CBFQP
from pcbf_gym.cbf.vessel import Vessel
from pcbf_gym.cbf.vessel_types import VesselBatchResult
from pcbf_gym.utils.checks import boolean

__all__ = ["BatchFilterResult", "BatchSafetyFilter"]


@dataclass(frozen=True)
class BatchFilterResult:
    """Safe actions for ``B`` environments (arrays of the input's kind).

    Attributes:
        u: ``(B, 3)`` safe action ``(vx, vy, wz)``.
        active: ``(B,)`` True (numpy bool / uint8 on device) where the filter intervened.
        fallback: ``(B,)`` True where no action met the CBF condition (``u = 0``) or a
            valid point was not finite.
        vessel: The :class:`VesselBatchResult` (h, gradients, indices, status).
    """

    u: Any
    active: Any
    fallback: Any
    vessel: VesselBatchResult


class BatchSafetyFilter:
    """Batched Vessel CBF-QP (closed form, control ``u = (vx, vy, wz)``).

    Args:
        vessel: The barrier; its backend (numpy or Warp) and device are used.
        qp: A :class:`CBFQP` with ``m = 3``, no bounds and no extra rows.

    Raises:
        ValueError: If ``qp`` is not a 3-D closed-form problem.
    """

    def __init__(self, vessel: Vessel, qp: CBFQP) -> None:
        if qp.m != 3 or qp.bounded or qp.config.n_extra:
            raise ValueError(
                "BatchSafetyFilter needs a 3-D CBFQP without bounds or extra constraints "
                f"(closed form); got m={qp.m}, bounded={qp.bounded}, n_extra={qp.config.n_extra}"
            )
        self.vessel = vessel
        self.qp = qp
        self._w_inv = wp.mat33(*qp.W_inv.ravel().tolist())
        self._w_key = tuple(qp.W_inv.ravel().tolist())

    def __reduce__(self) -> tuple[Any, ...]:
        """Pickle, copy and deep-copy from the Vessel and the QP (both rebuild their own)."""
        return BatchSafetyFilter, (self.vessel, self.qp)

    def __call__(
        self, points_b: Any, u_ref: Any, mask: Any | None = None, *, validate: bool | None = None
    ) -> BatchFilterResult:
        """Filter ``B`` reference actions.

        Args:
            points_b: ``(B, N, 3)`` float, m, body frame (numpy, torch or Warp).
            u_ref: ``(B, 3)`` reference actions (m/s, m/s, rad/s), same kind/device.
            mask: ``(B, N)`` validity or None.
            validate: See :meth:`Vessel.batch`.

        Returns:
            A :class:`BatchFilterResult`.
        """
        if validate is not None:
            boolean("validate", validate)
        warp_runtime = self.vessel.runtime
        if warp_runtime is None:
            res = self.vessel.batch(points_b, mask, validate=validate)
            u, active, fallback = self.qp.solve_batch(u_ref, res.h, res.grad)
            return BatchFilterResult(u, active, fallback, res)
        from pcbf_gym.cbf.vessel_warp import raise_on_nonfinite

        qp_args = (u_ref, self._w_inv, float(self.qp.config.gamma), self._w_key)
        buf, kind = warp_runtime.launch(points_b, mask, self.vessel.check_count, qp=qp_args)
        if validate if validate is not None else kind == "numpy":
            raise_on_nonfinite(buf.status)
        res = warp_runtime.result(buf, kind)
        e = warp_runtime.export
        q = buf.qp
        u, active, fallback = e(q.u, kind), e(q.active, kind), e(q.fallback, kind)
        if kind == "numpy":
            active, fallback = active.view(np.bool_), fallback.view(np.bool_)
        return BatchFilterResult(u, active, fallback, res)
