"""Vessel + CBF-QP for ``B`` environments in one call.

:class:`BatchSafetyFilter` is what a vector environment needs: ``B`` masked clouds and
``B`` reference actions in, ``B`` safe actions out. The QP is the closed form, or within
action bounds the exact box solve (:func:`pcbf_gym.cbf.box_qp.box_qp`), optionally on the
lag row (:func:`pcbf_gym.cbf.qp.lag_row`). On the Warp backend the Vessel and the QP run
in one fused kernel launch; inputs may stay on the GPU (torch or Warp arrays), the
outputs then stay there too, and a call on device tensors reads nothing back to the host
(unless ``validate``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from pcbf_gym.cbf.qp import CBFQP, lag_row, robust_row
from pcbf_gym.cbf.qp_warp import QPSpec
from pcbf_gym.cbf.vessel import Vessel
from pcbf_gym.cbf.vessel_types import VesselBatchResult
from pcbf_gym.utils.checks import boolean

__all__ = ["BatchFilterResult", "BatchSafetyFilter"]


@dataclass(frozen=True)
class BatchFilterResult:
    """Safe actions for ``B`` environments (arrays of the input's kind).

    On the Warp backend the arrays are views of buffers that the next call of the same
    size overwrites: copy what you keep.

    Attributes:
        u: ``(B, 3)`` safe action ``(vx, vy, wz)``.
        active: ``(B,)`` True (numpy bool / uint8 on device) where the filter changed
            the action (``QPInfo.active``: the CBF row or the box).
        fallback: ``(B,)`` True where no action met the CBF row (within the bounds), or
            an input was not finite: ``u`` is then ``CBFQP.fallback_action`` (``0``
            without bounds).
        vessel: The :class:`VesselBatchResult` (h, gradients, indices, status; the
            fused QP adds status 3, infeasible). ``h`` and ``grad`` are the Vessel's,
            not the lag row's or the robust row's.
        escape: ``(B,)`` True (numpy bool / uint8 or bool on device) where the Vessel
            has an ``obstacle_speed`` and its robust row was infeasible within the
            bounds: ``u`` is then the escape, the box corner that raises ``h`` fastest
            (``fallback`` is True too). All False for a static scene.
    """

    u: Any
    active: Any
    fallback: Any
    vessel: VesselBatchResult
    escape: Any


def check_escape_fallback(fallback: str) -> None:
    """Require the escape fallback (``"max_ascent"``) of a filter among moving points.

    Raises:
        ValueError: For ``"zero"``: a stopped robot is no safer from a moving point.
    """
    if fallback != "max_ascent":
        raise ValueError(
            "qp.fallback must be 'max_ascent' (the escape along Lg h) when obstacle_speed > 0: "
            f"stopping does not keep a moving point away, got fallback={fallback!r}"
        )


class BatchSafetyFilter:
    """Batched Vessel CBF-QP (control ``u = (vx, vy, wz)``).

    Args:
        vessel: The barrier; its backend (numpy or Warp) and device are used.
        qp: A :class:`CBFQP` with ``m = 3`` and no extra rows; with bounds, a diagonal
            ``W`` (solved exactly, :func:`~pcbf_gym.cbf.box_qp.box_qp`).
        lag_gain: The plant lag's mean gain over one hold, ``g`` in ``[0, 1)`` (e.g.
            ``robots.kinematic.lag_gains(dt, tau)[1]``); 0 for no lag. With a gain and a
            call's ``velocity``, the QP's row is ``qp.lag_row``'s.

    With ``vessel.config.obstacle_speed > 0`` the row is the robust one
    (:func:`~pcbf_gym.cbf.qp.robust_row`: ``Lg h . u >= -gamma h + motion_cost``), and
    an infeasible row returns the escape (``qp.config.fallback`` must be
    ``"max_ascent"``: stopping is no refuge from a point that moves).

    Raises:
        ValueError: If ``qp`` does not fit, or ``lag_gain`` is out of range, or a
            moving scene has the ``"zero"`` fallback.
    """

    def __init__(self, vessel: Vessel, qp: CBFQP, lag_gain: float = 0.0) -> None:
        self._spec = QPSpec.of(qp, lag_gain)
        self.obstacle_speed = vessel.config.obstacle_speed
        if self.obstacle_speed > 0.0:
            check_escape_fallback(qp.config.fallback)
        self.vessel = vessel
        self.qp = qp
        self.lag_gain = self._spec.lag_gain

    def __reduce__(self) -> tuple[Any, ...]:
        """Pickle, copy and deep-copy from the Vessel and the QP (both rebuild their own)."""
        return BatchSafetyFilter, (self.vessel, self.qp, self.lag_gain)

    def __call__(
        self,
        points_b: Any,
        u_ref: Any,
        mask: Any | None = None,
        *,
        velocity: Any | None = None,
        validate: bool | None = None,
        point_velocity_b: Any | None = None,
        velocity_error: float = 0.0,
    ) -> BatchFilterResult:
        """Filter ``B`` reference actions.

        Args:
            points_b: ``(B, N, 3)`` float, m, body frame (numpy, torch or Warp).
            u_ref: ``(B, 3)`` reference actions (m/s, m/s, rad/s), same kind/device
                (float32 for torch/Warp).
            mask: ``(B, N)`` validity or None.
            velocity: ``(B, 3)`` body velocity at the start of the hold (m/s, m/s,
                rad/s), same kind/device as ``u_ref``, for the lag row; None (or
                ``lag_gain = 0``): the Vessel's own row.
            validate: See :meth:`Vessel.batch`. With False (the default for device
                arrays) nothing is read back to the host; non-finite values become a
                flagged fallback.
            point_velocity_b: ``(B, N, 3)`` m/s, finite (any value in masked-out slots),
                estimates of each point's own velocity (:meth:`Vessel.batch`; the numpy
                backend): the row is then the robust one; None: the speed bound alone.
            velocity_error: m/s, bound on each estimate's error.

        Returns:
            A :class:`BatchFilterResult`.

        Raises:
            ValueError: On shapes, dtypes or devices that do not fit (and, with
                ``validate``, non-finite valid points).
        """
        if validate is not None:
            boolean("validate", validate)
        lagged = velocity if self.lag_gain > 0.0 else None
        warp_runtime = self.vessel.runtime
        if warp_runtime is None:
            res = self.vessel.batch(points_b, mask, validate=validate,
                                    point_velocity_b=point_velocity_b,
                                    velocity_error=velocity_error)  # fmt: skip
            h, grad = res.h, res.grad
            if lagged is not None:
                v = np.asarray(lagged, dtype=np.float64)
                if v.shape != np.shape(grad):
                    raise ValueError(f"velocity must have shape {np.shape(grad)}, got {v.shape}")
                h, grad = lag_row(h, grad, v, self.lag_gain, self.qp.config.gamma)
            moving = self.obstacle_speed > 0.0 or point_velocity_b is not None
            if moving:
                h = robust_row(h, res.motion_cost, self.qp.config.gamma)
            u, active, fallback = self.qp.solve_batch(u_ref, h, grad)
            escape = np.asarray(fallback, bool) & np.isfinite(np.asarray(h, np.float64))
            escape &= moving
            return BatchFilterResult(u, active, fallback, res, escape)
        if point_velocity_b is not None:
            raise ValueError("point_velocity_b is supported on the numpy backend only")
        from pcbf_gym.cbf.vessel_warp import raise_on_nonfinite
        from pcbf_gym.cbf.warp_interop import launch_stream

        qp_args = (self._spec, u_ref, lagged)
        buf, kind = warp_runtime.launch(points_b, mask, self.vessel.check_count, qp=qp_args)
        if validate if validate is not None else kind == "numpy":
            raise_on_nonfinite(buf.status, launch_stream(points_b))
        res = warp_runtime.result(buf, kind)
        e = warp_runtime.export
        q = buf.qp
        u, active, fallback = e(q.u, kind), e(q.active, kind), e(q.fallback, kind)
        escape = e(q.escape, kind)
        if kind == "numpy":
            active, fallback = active.view(np.bool_), fallback.view(np.bool_)
            escape = escape.view(np.bool_)
        return BatchFilterResult(u, active, fallback, res, escape)
