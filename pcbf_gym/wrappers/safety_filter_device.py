"""The batched safety filter's step on a device-batched env's device: no host round trip.

:class:`VesselSafetyFilterVec` with ``backend="warp"`` over an env that returns torch
tensors (``Go2NavVecEnv``, CPU or CUDA) runs each step here:

1. the actions are taken as a tensor on the env's device (a float32 CUDA tensor is
   used without a copy); a row that is not finite is replaced by zero before the QP,
   and its env gets the stop command (the fallback, zero clipped into the action box),
   flagged in ``info["safety"]["invalid_action"]``;
2. one fused Warp launch computes every env's Vessel ``h``, ``Lg h`` and the exact
   solution of its bounded CBF-QP (the lag-aware row where the env declares a lag;
   :class:`~pcbf_gym.cbf.BatchSafetyFilter`);
3. the inter-sample check and its tightening run on the device for all envs at once
   (:class:`~pcbf_gym.cbf.intersample_warp.DeviceHoldCheck`);
4. the scan watchdog applies its policy (:class:`~pcbf_gym.wrappers.scan_watchdog.
   ScanWatchdog` with tensor state).

``info["safety"]`` holds tensors on the device: ``h``, ``intervened``, ``fallback``,
``invalid_action``, ``intervention``, ``u_ref``, ``u_safe``, ``fault`` (int8 codes,
indices into :data:`~pcbf_gym.wrappers.scan_watchdog.FAULTS`; :func:`~pcbf_gym.wrappers.
scan_watchdog.fault_names` names them) and, with the check, ``h_hold_min`` and
``hold_status`` (int8 codes into :data:`~pcbf_gym.cbf.intersample.HOLD_STATUSES`); among
moving points (``obstacle_speed > 0``) also ``escape`` (bool: the robust row was
infeasible or no command passed the hold check; the command is the escape).

``strict=True`` (the tests' setting) reads the actions on the host and raises a
``ValueError`` naming the envs whose actions are not finite or lie outside the action
box, instead of stopping them silently: a host round trip per step, for debugging.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from pcbf_gym.cbf.batch_filter import BatchSafetyFilter
from pcbf_gym.cbf.intersample import HOLD_STATUSES
from pcbf_gym.cbf.intersample_warp import DeviceHoldCheck
from pcbf_gym.sensors.point_cloud import shorten_rays
from pcbf_gym.wrappers.scan_watchdog import ScanWatchdog

__all__ = ["DeviceFilterStep"]

_PASS, _FALLBACK = HOLD_STATUSES.index("pass"), HOLD_STATUSES.index("fallback")


class DeviceFilterStep:
    """One filtered step of ``B`` envs on their device (module docstring).

    Args:
        batch: The fused Vessel + bounded QP (its Vessel on the Warp backend).
        hold: The device inter-sample check, or None.
        watchdog: A :class:`ScanWatchdog` with ``device`` set.
        low: ``(3,)`` lower bounds of the action box (m/s, m/s, rad/s).
        high: ``(3,)`` upper bounds.
        origin_b: ``(3,)`` m, ray origin of the clouds (body frame).
        range_margin: m, how far every point is moved toward the origin.
        num_envs: ``B``.
        device: The env's torch device.
        strict: Raise on non-finite or out-of-box actions (reads them on the host).
    """

    def __init__(
        self,
        batch: BatchSafetyFilter,
        hold: DeviceHoldCheck | None,
        watchdog: ScanWatchdog,
        low: np.ndarray,
        high: np.ndarray,
        origin_b: Any,
        range_margin: float,
        num_envs: int,
        device: torch.device,
        strict: bool = False,
    ) -> None:
        self.batch, self.hold, self.watchdog = batch, hold, watchdog
        self.num_envs, self.device, self.strict = num_envs, device, strict
        f32 = dict(dtype=torch.float32, device=device)
        self._low, self._high = torch.tensor(low, **f32), torch.tensor(high, **f32)
        self._stop = torch.zeros(3, **f32).clamp(self._low, self._high)
        self._origin = torch.tensor(np.asarray(origin_b, np.float32), **f32)
        self._margin = float(range_margin)
        self._low_np, self._high_np = np.asarray(low, np.float64), np.asarray(high, np.float64)
        # The step's inputs live in buffers written in place: the kernels' recorded
        # launches keep their addresses, and a captured CUDA graph reads this step's
        # values rather than those of the step it was recorded on.
        self._u_ref = torch.zeros((num_envs, 3), **f32)
        self._v = torch.zeros((num_envs, 3), **f32)
        self._has_v = False
        self._pts: torch.Tensor | None = None
        self._mask: torch.Tensor | None = None

    def observe(
        self, points: torch.Tensor, mask: torch.Tensor, velocity: Any
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Copy a step's clouds and start velocities into the step's buffers.

        Args:
            points: ``(B, N, 3)`` m, body frame (rays shortened here by the margin).
            mask: ``(B, N)`` validity (bool or 0/1 integers).
            velocity: ``(B, 3)`` velocity at the start of the next hold (tensor) or None.

        Returns:
            The buffers: ``(B, N, 3)`` float32 points and the ``(B, N)`` bool mask.
        """
        pts = shorten_rays(points.float(), self._origin, self._margin)
        if self._pts is None or self._pts.shape != pts.shape:  # a new cloud size: at a reset
            self._pts = torch.empty(pts.shape, dtype=torch.float32, device=self.device)
            self._mask = torch.empty(mask.shape, dtype=torch.bool, device=self.device)
        self._pts.copy_(pts)
        self._mask.copy_(mask)
        self._has_v = velocity is not None
        if self._has_v:
            self._v.copy_(velocity)
        return self._pts, self._mask

    def __call__(self, actions: Any) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """Safe ``(B, 3)`` float32 actions for ``actions`` and ``info["safety"]``.

        Args:
            actions: ``(B, 3)`` reference commands (m/s, m/s, rad/s): a tensor, or
                anything ``torch.as_tensor`` takes (a host copy).

        Raises:
            RuntimeError: Before the first :meth:`observe`.
        """
        if self._pts is None:
            raise RuntimeError("observe() a step's clouds before filtering its actions")
        a = torch.as_tensor(actions, device=self.device)
        if tuple(a.shape) != (self.num_envs, 3):
            raise ValueError(f"actions must have shape ({self.num_envs}, 3), got {tuple(a.shape)}")
        a = a.to(torch.float32)
        finite = torch.isfinite(a).all(dim=1)
        if self.strict:
            self._raise_on_bad(a)
        u_ref = self._u_ref
        u_ref.copy_(torch.where(finite[:, None], a, 0.0))
        pts, mask = self._pts, self._mask
        v = self._v if self._has_v else None
        res = self.batch(pts, u_ref, mask, velocity=v, validate=False)
        u, active, fallback = res.u, res.active.bool(), res.fallback.bool()
        h, grad = res.vessel.h, res.vessel.grad
        safety: dict[str, torch.Tensor] = {}
        if self.hold is not None:
            crit = (res.vessel.h_min, res.vessel.index, res.vessel.n_points)  # the screen's
            held = self.hold.secure(pts, u, h, v, mask, grad, crit)  # fresh tensors
            u = held.u
            fallback = fallback | (held.status == _FALLBACK)
            active = active | (held.status != _PASS)
            safety.update(h_hold_min=held.h_hold_min, hold_status=held.status,
                          hold_evaluations=held.evaluations)  # fmt: skip
        u = torch.where(finite[:, None], u, self._stop)
        applied, fault = self.watchdog.guard(u)
        safety.update(
            h=h.clone(),
            intervened=active | ~finite,
            fallback=fallback | ~finite,
            invalid_action=~finite,
            intervention=torch.linalg.vector_norm(u - u_ref, dim=1),
            u_ref=u_ref.clone(),
            u_safe=applied,
            fault=fault,
        )
        if self.batch.obstacle_speed > 0.0:  # no command keeps the worst case safe
            escape = res.escape.bool()
            safety["escape"] = escape if self.hold is None else escape | (held.status == _FALLBACK)
        return applied, safety

    def _raise_on_bad(self, a: torch.Tensor) -> None:
        """``strict``: raise naming the envs with non-finite or out-of-box actions."""
        host = a.detach().cpu().numpy().astype(np.float64)
        bad = np.flatnonzero(~np.isfinite(host).all(axis=1))
        if bad.size:
            raise ValueError(f"actions must be finite; envs {bad.tolist()} are not (strict mode)")
        out = np.flatnonzero(((host < self._low_np) | (host > self._high_np)).any(axis=1))
        if out.size:
            raise ValueError(
                f"actions of envs {out.tolist()} lie outside the action box "
                f"{self._low_np.tolist()}..{self._high_np.tolist()} (strict mode)"
            )
