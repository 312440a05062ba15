"""``VesselSafetyFilterVec``: the safety filter for a Gymnasium vector env, in one batch.

All ``B`` clouds go through one :class:`~pcbf_gym.cbf.BatchSafetyFilter` call (numpy,
or the fused Warp kernel with ``backend="warp"``); envs whose closed-form action leaves
the action box are re-solved exactly, one by one, by the bounded
:class:`~pcbf_gym.cbf.CBFQP` (so the result equals :class:`VesselSafetyFilter` per env).

Clouds come from the batched observation (``cloud_source="obs"``: ``obs["points"]``
``(B, N, 3)`` with ``obs["mask"]`` ``(B, N)``) or from ``info["points_b"]`` (one cloud
per env, padded into a batch); the config's ``range_margin`` shortens their rays as in
:class:`~pcbf_gym.wrappers.VesselSafetyFilter` (the same formula on the padded batch).
``info["safety"]`` holds ``(B,)`` arrays: ``h``, ``intervened``, ``fallback``,
``intervention``, ``fault`` (str per env, as
:class:`~pcbf_gym.wrappers.VesselSafetyFilter`'s), and ``(B, 3)`` ``u_ref``, ``u_safe``
(after the ``fault.policy``); with the inter-sample check (on by default, as in
:class:`VesselSafetyFilter`: all envs' holds in one vectorised evaluation, the Warp
Vessel's batch on ``backend="warp"``) also ``h_hold_min`` ``(B,)`` and ``hold_status``
``(B,)`` str.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from pcbf_gym.cbf import CBFQP, BatchSafetyFilter, Vessel
from pcbf_gym.cbf.intersample_warp import DeviceHoldCheck
from pcbf_gym.cbf.warp_interop import array_kind
from pcbf_gym.config import coerce, replace
from pcbf_gym.sensors.point_cloud import shorten_rays
from pcbf_gym.utils.arrays import host_array
from pcbf_gym.wrappers.batched_cloud import read_batched_cloud
from pcbf_gym.wrappers.cloud_source import cloud_origin_b, control_period, velocity_from_info
from pcbf_gym.wrappers.safety_filter import SafetyFilterConfig, check_cloud_size, hold_check_for
from pcbf_gym.wrappers.scan_watchdog import ScanWatchdog

__all__ = ["VesselSafetyFilterVec"]


class VesselSafetyFilterVec(gym.vector.VectorActionWrapper, gym.utils.RecordConstructorArgs):
    """Batched Vessel CBF-QP filter for a vector env with ``(B, 3)`` velocity actions.

    Args:
        env: A Gymnasium ``VectorEnv`` whose single action space is a ``(3,)`` Box.
        config: :class:`SafetyFilterConfig`, mapping or YAML path (``cloud_source`` must
            be ``"obs"`` or ``"info"``).
        backend: ``"numpy"`` or ``"warp"``; ``device`` for Warp (``"cpu"``/``"cuda"``).
        **overrides: :class:`SafetyFilterConfig` fields.

    Raises:
        TypeError: If the single action space is not a ``(3,)`` Box.
        ConfigError: If a setting is invalid, e.g. a Vessel softmin that breaks
            ``beta - 1 > delta ln N`` for the sub-envs' largest cloud (``max_cloud_points``).
    """

    def __init__(
        self,
        env: gym.vector.VectorEnv,
        config: SafetyFilterConfig | dict | str | None = None,
        backend: str = "numpy",
        device: str = "cpu",
        **overrides: Any,
    ) -> None:
        box = env.single_action_space
        if not isinstance(box, spaces.Box) or box.shape != (3,):
            raise TypeError(
                f"VesselSafetyFilterVec requires a (3,) Box single action space, got {box}"
            )
        gym.utils.RecordConstructorArgs.__init__(
            self, config=config, backend=backend, device=device, **overrides
        )
        gym.vector.VectorActionWrapper.__init__(self, env)
        self.config = cfg = coerce(SafetyFilterConfig, config, overrides)
        closed = replace(cfg.qp, lower=None, upper=None, method="auto")
        vessel = Vessel.from_config(cfg.vessel_for(env), backend, device)
        check_cloud_size(vessel, env)
        self._batch = BatchSafetyFilter(vessel, CBFQP(closed))
        lo, hi = (cfg.qp.lower, cfg.qp.upper) if cfg.qp.lower is not None else (box.low, box.high)
        bounded = cfg.use_action_bounds or cfg.qp.lower is not None
        self._bounded_qp = (
            CBFQP(replace(cfg.qp, lower=tuple(map(float, lo)), upper=tuple(map(float, hi))))
            if bounded
            else None
        )
        self._low, self._high = np.asarray(lo, np.float64), np.asarray(hi, np.float64)
        box_lo, box_hi = (lo, hi) if bounded else (None, None)
        self.hold = hold_check_for(env, cfg.intersample, vessel, box_lo, box_hi)
        # the Warp backend reads a device-batched env's torch clouds where they lie
        self._on_device = backend == "warp"
        on_device_hold = self._on_device and self.hold is not None
        self._device_hold = DeviceHoldCheck(self.hold) if on_device_hold else None
        self._velocity: np.ndarray | None = None
        self._cloud: tuple[np.ndarray, np.ndarray] | None = None
        self._last: dict[str, np.ndarray] | None = None
        self._watchdog = ScanWatchdog(cfg.fault, control_period(env), cfg.cloud_key, self.num_envs)
        self.range_margin = cfg.range_margin_for(env)
        """m, how far every point is moved toward the sensor (``config.range_margin``)."""
        self._ray_origin = cloud_origin_b(env)

    @property
    def cloud(self) -> tuple[Any, Any] | None:
        """The latest clouds as the barrier sees them; None before ``reset``.

        ``(B, N, 3)`` float32 points, m, body frame (rays shortened by ``range_margin``)
        and their ``(B, N)`` bool mask; ``N`` is the padded size the barrier is called with.
        Numpy arrays, or, on the Warp backend under an env that returns torch tensors,
        tensors on the env's device.
        """
        return self._cloud

    def _read(self, obs: Any, info: dict[str, Any]) -> tuple[Any, Any]:
        """``(B, N, 3)`` clouds (rays shortened by ``range_margin``) and their ``(B, N)`` mask."""
        pts, mask = self._read_raw(obs, info)
        return shorten_rays(pts, self._ray_origin, self.range_margin), mask

    def _read_raw(self, obs: Any, info: dict[str, Any]) -> tuple[Any, Any]:
        cfg = self.config
        pts, mask = read_batched_cloud(cfg.cloud_source, cfg.cloud_key, cfg.mask_key, obs, info)
        if self._on_device and array_kind(pts) == "torch":
            return pts.float().contiguous(), mask.bool().contiguous()
        return host_array(pts, np.float32), host_array(mask, bool)

    def reset(
        self, *, seed: int | list[int] | None = None, options: dict | None = None
    ) -> tuple[Any, dict]:
        """Reset every env and read the first clouds."""
        obs, info = self.env.reset(seed=seed, options=options)
        self._cloud = self._read(obs, info)
        self._watchdog.observe(info, reset=True)
        self._velocity = velocity_from_info(info)
        return obs, info

    def step(self, actions: Any) -> tuple[Any, Any, Any, Any, dict[str, Any]]:
        """Filter ``(B, 3)`` actions in one batch, step, report ``info["safety"]``."""
        safe = self.actions(actions)
        obs, rew, term, trunc, info = self.env.step(safe)
        info["safety"] = self._last
        self._cloud = self._read(obs, info)
        self._watchdog.observe(info)
        self._velocity = velocity_from_info(info)
        return obs, rew, term, trunc, info

    def _solve(self, pts: Any, mask: Any, u_ref: np.ndarray) -> tuple[Any, ...]:
        """Closed-form batch: ``u, active, fallback``, the Vessel result, h, Lg h, QP row.

        Everything but the Vessel result (of the clouds' kind) is a fresh host array
        (``(B,)``/``(B, 3)``: small even when the clouds are on a GPU). With a known lag
        the QP's row is the inter-sample check's lag-aware one (see
        :meth:`~pcbf_gym.cbf.intersample.HoldCheck.lag_constraint`), so the Vessel and
        the QP run apart; otherwise in one (fused, on Warp) call.
        """
        if self.hold is None or self.hold.tau == 0.0 or self._velocity is None:
            res = self._batch(pts, u_ref, mask)
            h, grad = host_array(res.vessel.h, np.float64), host_array(res.vessel.grad, np.float64)
            u = np.array(host_array(res.u), dtype=np.float64)
            flags = np.array(host_array(res.active), bool), np.array(host_array(res.fallback), bool)
            return u, *flags, res.vessel, h, grad, h, grad
        vessel = self._batch.vessel.batch(pts, mask)
        h, grad = host_array(vessel.h, np.float64), host_array(vessel.grad, np.float64)
        gamma = self._batch.qp.config.gamma
        h_qp, g_qp = self.hold.lag_constraint(h, grad, self._velocity, gamma)
        u, active, fallback = self._batch.qp.solve_batch(u_ref, h_qp, g_qp)
        return u, active, fallback, vessel, h, grad, h_qp, g_qp

    def actions(self, actions: Any) -> np.ndarray:
        """Safe ``(B, 3)`` actions for the latest clouds."""
        if self._cloud is None:
            raise RuntimeError("call reset() before step(): the filter needs the first clouds")
        u_ref = host_array(actions, np.float64)
        if u_ref.shape != (self.num_envs, 3):
            raise ValueError(f"actions must have shape ({self.num_envs}, 3), got {u_ref.shape}")
        pts, mask = self._cloud
        u, active, fallback, vessel, h, grad, h_qp, g_qp = self._solve(pts, mask, u_ref)
        if self._bounded_qp is not None:
            out = np.flatnonzero(((u < self._low) | (u > self._high)).any(axis=1) | fallback)
            for i in out:
                u[i], qi = self._bounded_qp.solve(u_ref[i], h_qp[i], g_qp[i])
                active[i], fallback[i] = qi.active, qi.fallback
        hold = None
        if self._device_hold is not None and array_kind(pts) != "numpy":
            hold = self._device_hold.secure(pts, u, h, self._velocity, mask, grad)
        elif self.hold is not None:
            crit = (vessel.h_min, vessel.index)
            hold = self.hold.secure(pts, u, h, self._velocity, mask, grad, crit)
        if hold is not None:
            u, fallback = hold.u, fallback | (hold.status == "fallback")
            active = active | (hold.status != "pass")
        # the watchdog has the last word: a stale or degraded scan overrides the filter
        applied, fault = self._watchdog.guard(u)
        self._last = {
            "h": h,
            "intervened": active,
            "fallback": fallback,
            "intervention": np.linalg.norm(u - u_ref, axis=1),
            "u_ref": u_ref.astype(np.float32),
            "u_safe": applied.astype(np.float32),
            "fault": fault,
        }
        if hold is not None:
            self._last.update(h_hold_min=hold.h_hold_min, hold_status=hold.status)
        return applied.astype(self.single_action_space.dtype)
