"""``VesselSafetyFilterVec``: the safety filter for a Gymnasium vector env, in one batch.

All ``B`` clouds go through one :class:`~pcbf_gym.cbf.BatchSafetyFilter` call (numpy,
or the fused Warp kernel with ``backend="warp"``) that solves every env's bounded
CBF-QP exactly (box bounds and the CBF row, with the lag-aware row where the env
declares a lag), so the result equals :class:`VesselSafetyFilter` per env.

Clouds come from the batched observation (``cloud_source="obs"``: ``obs["points"]``
``(B, N, 3)`` with ``obs["mask"]`` ``(B, N)``) or from ``info["points_b"]`` (one cloud
per env, padded into a batch); the config's ``range_margin`` shortens their rays as in
:class:`~pcbf_gym.wrappers.VesselSafetyFilter` (the same formula on the padded batch).

**Two paths.** Over a numpy env (or ``backend="numpy"``) the filter works on host
arrays and ``info["safety"]`` holds ``(B,)`` numpy arrays: ``h``, ``intervened``,
``fallback``, ``intervention``, ``fault`` (str per env, as
:class:`~pcbf_gym.wrappers.VesselSafetyFilter`'s), ``(B, 3)`` ``u_ref``, ``u_safe``
(after the ``fault.policy``) and, with the inter-sample check (on by default: all envs'
holds in one vectorised evaluation), ``h_hold_min`` and ``hold_status`` (str). With
``backend="warp"`` over a device-batched env that returns torch tensors
(:class:`~pcbf_gym.vector.Go2NavVecEnv`, CPU or CUDA) every step stays on the env's
device (:mod:`pcbf_gym.wrappers.safety_filter_device`): ``info["safety"]`` then holds
tensors there, ``fault`` and ``hold_status`` as int8 codes, and non-finite actions
become the stop command, flagged in ``invalid_action`` (``strict=True`` raises instead).
With ``obstacle_speed > 0`` both paths add ``escape`` (``(B,)`` bool: no command keeps
the worst case safe, the robust row being infeasible (see
:class:`~pcbf_gym.cbf.BatchFilterResult`) or no command passing the hold check, and the
env's command is the escape).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from pcbf_gym.cbf import CBFQP, BatchSafetyFilter, Vessel
from pcbf_gym.cbf.intersample_warp import DeviceHoldCheck
from pcbf_gym.cbf.moving import check_escape
from pcbf_gym.cbf.warp_interop import array_kind, check_device
from pcbf_gym.config import coerce, replace
from pcbf_gym.sensors.point_cloud import shorten_rays
from pcbf_gym.utils.arrays import host_array
from pcbf_gym.utils.checks import boolean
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
        backend: ``"numpy"`` or ``"warp"``.
        device: Where the Warp backend runs (``"cpu"``, ``"cuda[:K]"``); None: the env's
            ``device`` where it declares one (a device-batched env), else ``"cpu"``.
        strict: On the device path, read every step's actions on the host and raise on
            non-finite or out-of-box ones (debugging; a host round trip per step).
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
        device: str | None = None,
        strict: bool = False,
        **overrides: Any,
    ) -> None:
        box = env.single_action_space
        if not isinstance(box, spaces.Box) or box.shape != (3,):
            raise TypeError(
                f"VesselSafetyFilterVec requires a (3,) Box single action space, got {box}"
            )
        boolean("strict", strict)
        gym.utils.RecordConstructorArgs.__init__(
            self, config=config, backend=backend, device=device, strict=strict, **overrides
        )
        gym.vector.VectorActionWrapper.__init__(self, env)
        env_device = getattr(env.unwrapped, "device", None)
        device = device if device is not None else str(env_device or "cpu")
        self.config = cfg = coerce(SafetyFilterConfig, config, overrides)
        vessel = Vessel.from_config(cfg.vessel_for(env), backend, device)
        check_cloud_size(vessel, env)
        bounded = cfg.use_action_bounds or cfg.qp.lower is not None
        lo, hi = (cfg.qp.lower, cfg.qp.upper) if cfg.qp.lower is not None else (box.low, box.high)
        lo, hi = tuple(map(float, lo)), tuple(map(float, hi))
        qp_box = (lo, hi) if bounded else (None, None)
        qp = replace(cfg.qp, lower=qp_box[0], upper=qp_box[1], method="auto")
        self.hold = hold_check_for(env, cfg.intersample, vessel, *qp_box, cfg.qp.weights,
                                   cfg.scan_latency)  # fmt: skip
        lag = self.hold.lag_gain if self.hold is not None else 0.0
        self._batch = BatchSafetyFilter(vessel, CBFQP(qp), lag_gain=lag)
        self._moving = cfg.obstacle_speed > 0.0
        if cfg.obstacle_velocity == "estimate":
            raise ValueError(
                "obstacle_velocity='estimate' runs in the single-env VesselSafetyFilter only; "
                "the batched filter uses the speed bound ('bound')"
            )
        if self._moving:
            check_escape(cfg.obstacle_speed, *qp_box)
        self._velocity: Any = None
        self._cloud: tuple[Any, Any] | None = None
        self._last: dict[str, Any] | None = None
        self._watchdog = ScanWatchdog(cfg.fault, control_period(env), cfg.cloud_key, self.num_envs)
        self.range_margin = cfg.cloud_margin_for(env, held=self.hold is not None)
        """m, how far every point is moved toward the sensor (``config.range_margin``
        plus, among moving points where no inter-sample check runs,
        ``config.motion_margin_for``)."""
        self._ray_origin = cloud_origin_b(env)
        self._device_step: Any = None
        self._on_device = False
        if backend == "warp" and env_device is not None:  # torch is there: the env needs it
            import torch

            from pcbf_gym.wrappers.safety_filter_device import DeviceFilterStep

            dev = torch.device(check_device(str(env_device)))  # "cuda" -> "cuda:0", as Warp's
            if torch.device(check_device(device)) != dev:
                raise ValueError(f"device {device!r} differs from the env's device {dev}")
            watchdog = ScanWatchdog(cfg.fault, control_period(env), cfg.cloud_key,
                                    self.num_envs, device=dev)  # fmt: skip
            hold = DeviceHoldCheck(self.hold) if self.hold is not None else None
            self._device_step = DeviceFilterStep(
                self._batch, hold, watchdog, np.asarray(lo), np.asarray(hi),
                self._ray_origin, self.range_margin, self.num_envs, dev, strict,
            )  # fmt: skip

    @property
    def cloud(self) -> tuple[Any, Any] | None:
        """The latest clouds as the barrier sees them; None before ``reset``.

        ``(B, N, 3)`` float32 points, m, body frame (rays shortened by ``range_margin``)
        and their ``(B, N)`` bool mask; ``N`` is the padded size the barrier is called with.
        Numpy arrays, or, on the device path, tensors on the env's device.
        """
        return self._cloud

    @property
    def on_device(self) -> bool:
        """Whether steps run on the env's device (Warp, the last reset's clouds tensors)."""
        return self._on_device

    def _observe(self, obs: Any, info: dict[str, Any], reset: bool = False) -> None:
        """Read a step's clouds, scan health and velocities (a reset picks the path)."""
        cfg = self.config
        pts, mask = read_batched_cloud(cfg.cloud_source, cfg.cloud_key, cfg.mask_key, obs, info)
        if reset:  # the device path where the env hands out tensors (an env may not)
            self._on_device = self._device_step is not None and array_kind(pts) == "torch"
        if self._on_device:  # into the device step's buffers, in place
            self._cloud = self._device_step.observe(pts, mask, velocity_from_info(info))
            self._device_step.watchdog.observe(info, reset=reset)
            return
        pts, mask = host_array(pts, np.float32), host_array(mask, bool)
        self._cloud = shorten_rays(pts, self._ray_origin, self.range_margin), mask
        self._watchdog.observe(info, reset=reset)
        v = velocity_from_info(info)
        self._velocity = None if v is None else host_array(v)

    def reset(
        self, *, seed: int | list[int] | None = None, options: dict | None = None
    ) -> tuple[Any, dict]:
        """Reset every env and read the first clouds."""
        obs, info = self.env.reset(seed=seed, options=options)
        self._observe(obs, info, reset=True)
        return obs, info

    def step(self, actions: Any) -> tuple[Any, Any, Any, Any, dict[str, Any]]:
        """Filter ``(B, 3)`` actions in one batch, step, report ``info["safety"]``."""
        safe = self.actions(actions)
        obs, rew, term, trunc, info = self.env.step(safe)
        info["safety"] = self._last
        self._observe(obs, info)
        return obs, rew, term, trunc, info

    def actions(self, actions: Any) -> Any:
        """Safe ``(B, 3)`` actions for the latest clouds (a tensor on the device path)."""
        if self._cloud is None:
            raise RuntimeError("call reset() before step(): the filter needs the first clouds")
        if self._on_device:
            applied, self._last = self._device_step(actions)
            return applied
        u_ref = host_array(actions, np.float64)
        if u_ref.shape != (self.num_envs, 3):
            raise ValueError(f"actions must have shape ({self.num_envs}, 3), got {u_ref.shape}")
        pts, mask = self._cloud
        v = self._velocity if self.hold is not None and self.hold.tau > 0.0 else None
        res = self._batch(pts, u_ref, mask, velocity=v)
        u = np.array(host_array(res.u), dtype=np.float64)
        active = np.array(host_array(res.active), bool)
        fallback = np.array(host_array(res.fallback), bool)
        h = host_array(res.vessel.h, np.float64)
        grad = host_array(res.vessel.grad, np.float64)
        hold = None
        if self.hold is not None:
            crit = (host_array(res.vessel.h_min), host_array(res.vessel.index))
            hold = self.hold.secure(pts, u, h, self._velocity, mask, grad, crit)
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
        if self._moving:
            escape = np.array(host_array(res.escape), bool)
            self._last["escape"] = escape if hold is None else escape | (hold.status == "fallback")
        return applied.astype(self.single_action_space.dtype)

