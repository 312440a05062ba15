"""Scan watchdog: the safety filter never trusts a blind or stale LiDAR scan.

A CBF-QP filter sees only what the cloud shows: an empty cloud reads as an open field,
and a frozen one as the world of the moment it froze. The watchdog judges each scan
before the filter's command is applied and, on a fault, applies the configured
:class:`FaultConfig` policy to that command in the same step (so a stop takes effect
within one control period of the fault being detectable).

What is detected (the items come from ``info``, see
:func:`~pcbf_gym.wrappers.cloud_source.scan_health`):

- ``"stale"``: the scan's stamp has not advanced for more than ``stale_periods``
  steps (a frozen sensor or driver), or the scan is older than ``stale_periods``
  control periods at the env's time now (``now - stamp > stale_periods * dt``: a
  lagging one). The first needs a stamp; the second also the env's time and its
  control period.
- ``"degraded"``: the scan's invalid fraction (rays that told nothing, e.g. dropped)
  is above ``max_invalid_fraction``; a blind LiDAR has 1.0.

A stale scan is reported as ``"stale"`` even when it is degraded too.

What is not detected: a scan whose stamp advances while its content is old (a driver
that restamps a cached scan); obstacles the sensor cannot see while its rays are
valid (glass, objects above or below the rays, thin objects between rays); a cloud
given as a plain array without a stamp or an invalid fraction (then the watchdog checks
only what the env reports, and warns once at reset if it reports neither); misses,
which are not invalid (an empty cloud of valid misses is an open field).

On a device-batched env (torch tensors in ``info``) the watchdog keeps its state in
tensors on that device and :meth:`ScanWatchdog.guard` returns the fault *codes*
(``(B,)`` int8 tensor, indices into :data:`FAULTS`), so that no step reads a value back
to the host; :func:`fault_names` turns codes into names when they are read.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

import gymnasium as gym
import numpy as np

from pcbf_gym.config import Config, NonNegative, Positive, PositiveInt, Probability
from pcbf_gym.utils.arrays import is_tensor
from pcbf_gym.wrappers.cloud_source import scan_health

__all__ = [
    "FAULTS",
    "FaultConfig",
    "ScanWatchdog",
    "apply_fault_policy",
    "fault_names",
    "scan_faults",
]

#: Fault names by code: 0 = none (``""``, falsy), 1 = stale, 2 = degraded.
FAULTS: tuple[str, ...] = ("", "stale", "degraded")
_STALE, _DEGRADED = 1, 2
def _torch() -> Any:
    import torch

    return torch


# A scan exactly ``stale_periods`` periods old is not stale: slack for the rounding of
# ``now - stamp`` on a clock that counts periods.
_AGE_SLACK = 1e-6


@dataclass(frozen=True)
class FaultConfig(Config):
    """What the safety filter does when its scan is stale or degraded.

    Attributes:
        policy: ``"stop"`` (default: command zero), ``"slow"`` (scale the command so its
            linear speed is at most ``slow_speed``; the angular rates scale by the same
            factor) or ``"pass"`` (apply the filtered command unchanged; the fault is
            still reported).
        stale_periods: A scan is stale once its stamp has not advanced for more than
            this many steps, or it is older than this many control periods.
        max_invalid_fraction: A scan with more invalid rays / all rays than this is
            degraded (1.0: never).
        slow_speed: Linear speed cap of ``policy="slow"``, m/s.
        control_dt: Control period, s, used when the env declares none
            (``env.unwrapped.dt`` or ``env.unwrapped.config.control_dt``). With neither,
            only the stamp-advance test of staleness runs.
    """

    policy: Literal["stop", "slow", "pass"] = "stop"
    stale_periods: PositiveInt = 2
    max_invalid_fraction: Probability = 0.5
    slow_speed: NonNegative = 0.2
    control_dt: Positive | None = None


def scan_faults(held: Any, age: Any, invalid_fraction: Any, config: FaultConfig,
                dt: float | None) -> Any:  # fmt: skip
    """Fault codes of ``B`` scans (indices into :data:`FAULTS`).

    Args:
        held: (B,) int, steps since each scan's stamp last advanced.
        age: (B,) float, s, the env's time now minus the stamp; NaN if unknown.
        invalid_fraction: (B,) float in [0, 1]; NaN if unknown.
        config: The thresholds.
        dt: Control period, s; ``None`` disables the age test.

    Returns:
        (B,) int8 codes: 0 none, 1 stale, 2 degraded; a torch tensor on the inputs'
        device if ``held`` is a tensor (then all three are), else numpy.
    """
    on_device = is_tensor(held)
    if not on_device:
        held, age, invalid_fraction = (np.asarray(a) for a in (held, age, invalid_fraction))
    stale = held > config.stale_periods
    if dt is not None:
        stale = stale | (age > (config.stale_periods + _AGE_SLACK) * dt)
    degraded = invalid_fraction > config.max_invalid_fraction
    xp = _torch() if on_device else np
    codes = xp.where(stale, _STALE, xp.where(degraded, _DEGRADED, 0))
    return codes.to(xp.int8) if on_device else codes.astype(np.int8)


def fault_names(codes: Any) -> np.ndarray:
    """``(B,)`` str names (:data:`FAULTS`) of fault codes (numpy or a tensor: read here)."""
    c = codes.cpu().numpy() if is_tensor(codes) else np.asarray(codes)
    return np.asarray(FAULTS)[c]


def apply_fault_policy(u: Any, codes: Any, config: FaultConfig) -> Any:
    """The commands to apply: ``config.policy`` on the rows with a fault.

    Args:
        u: (B, m) float, the filtered commands: ``m = 3`` ``(vx, vy, wz)`` or ``m = 6``
            ``(vx, vy, vz, wx, wy, wz)``, m/s and rad/s, body frame. numpy, or a torch
            tensor (then ``codes`` is one on the same device, and so is the result).
        codes: (B,) fault codes of :func:`scan_faults`.
        config: The policy.

    Returns:
        (B, m) float64 numpy array (a new one) or a new tensor of ``u``'s dtype; rows
        without a fault are unchanged.

    Raises:
        ValueError: On a command that is not ``(B, 3)`` or ``(B, 6)``, or codes that
            are not ``(B,)``.
    """
    on_device = is_tensor(u)
    u = u if on_device else np.array(u, dtype=np.float64)
    faulty = codes != 0 if on_device else np.asarray(codes) != 0
    if u.ndim != 2 or u.shape[1] not in (3, 6) or tuple(faulty.shape) != tuple(u.shape[:1]):
        raise ValueError(f"u must be (B, 3) or (B, 6) with codes (B,), got {tuple(u.shape)} "
                         f"and {tuple(faulty.shape)}")  # fmt: skip
    xp = _torch() if on_device else np
    if config.policy == "stop":
        return xp.where(faulty[:, None], 0.0, u)
    if config.policy == "slow":
        lin = u[:, : 2 if u.shape[1] == 3 else 3]
        speed = xp.sqrt((lin * lin).sum(1))
        over = faulty & (speed > config.slow_speed)
        scale = xp.where(over, config.slow_speed / xp.where(over, speed, 1.0), 1.0)
        return u * scale[:, None]
    return u.clone() if on_device else u


class ScanWatchdog:
    """Tracks the scans of one env or of a vector env's ``B`` envs; guards commands.

    Call :meth:`observe` with every ``reset``/``step`` info, and :meth:`guard` on each
    filtered command before it is applied.

    Args:
        config: The thresholds and policy.
        dt: The env's control period, s (``None``: ``config.control_dt``, which may be
            ``None`` too).
        key: Key of the cloud in ``info``.
        num_envs: ``None`` for one env (commands ``(m,)``, fault a ``str``), else the
            vector env's ``B`` (commands ``(B, m)``, faults a ``(B,)`` str array).
        device: None (numpy state), or the torch device of a device-batched env: state
            in tensors there, ``info`` read as tensors, commands and fault codes
            returned as tensors (no host round trip).
    """

    def __init__(
        self,
        config: FaultConfig,
        dt: float | None,
        key: str = "points_b",
        num_envs: int | None = None,
        device: Any = None,
    ) -> None:
        self.config = config
        self.dt = dt if dt is not None else config.control_dt
        self.key = key
        self._single = num_envs is None
        n = 1 if num_envs is None else num_envs
        self.device = None if device is None else _torch().device(device)
        if self.device is None:
            self._stamp, self._held = np.full(n, np.nan), np.zeros(n, np.int64)
            self._age, self._invalid = np.full(n, np.nan), np.full(n, np.nan)
        else:
            torch = _torch()
            nan = torch.full((n,), float("nan"), dtype=torch.float64, device=self.device)
            self._stamp, self._age, self._invalid = nan, nan.clone(), nan.clone()
            self._held = torch.zeros(n, dtype=torch.int64, device=self.device)
        self._warned = False

    def observe(self, info: dict[str, Any], reset: bool = False) -> None:
        """Read the latest scan's health from ``info`` (of ``reset`` when ``reset``).

        A stamp that goes back (a vector env's autoreset) starts that env afresh.
        """
        if self.device is not None:
            self._observe_tensors(info, reset)
            return
        shape = self._stamp.shape
        stamp, invalid, now = (np.broadcast_to(a, shape) for a in scan_health(info, self.key))
        held = (stamp == self._stamp) & (not reset)
        self._held = np.where(held, self._held + 1, 0)
        self._stamp, self._invalid = stamp.copy(), invalid.copy()
        self._age = now - stamp
        if reset and not self._warned and self.config.policy != "pass":
            self._warn_if_blind()

    def _observe_tensors(self, info: dict[str, Any], reset: bool) -> None:
        """:meth:`observe` for a device-batched env: ``info``'s health entries as tensors.

        Reads ``info["scan_time"]``, ``info["scan_invalid_fraction"]`` and
        ``info["sim_time"]`` (what :class:`~pcbf_gym.vector.Go2NavVecEnv` reports); a
        missing one is not checked.
        """
        torch = _torch()

        def field(name: str) -> Any:
            value = info.get(name)
            if value is None:
                return torch.full_like(self._stamp, float("nan"))
            if not is_tensor(value):
                raise TypeError(f"info[{name!r}] must be a tensor on {self.device} for a "
                                f"device watchdog, got {type(value).__name__}")  # fmt: skip
            return value.to(torch.float64).expand_as(self._stamp)

        stamp, invalid, now = field("scan_time"), field("scan_invalid_fraction"), field("sim_time")
        held = (stamp == self._stamp) & (not reset)
        self._held.copy_(torch.where(held, self._held + 1, 0))
        self._stamp.copy_(stamp)
        self._invalid.copy_(invalid)
        self._age.copy_(now - stamp)
        if reset and not self._warned and self.config.policy != "pass":
            self._warn_if_blind()

    def _warn_if_blind(self) -> None:
        nan = _torch().isnan if self.device is not None else np.isnan
        if bool(nan(self._stamp).all()) and bool(nan(self._invalid).all()):
            self._warned = True
            gym.logger.warn(
                f"the env reports neither a scan stamp nor an invalid fraction (info[{self.key!r}]"
                " is no PointCloud with them, no info['scan_time'] or "
                "info['scan_invalid_fraction']): the scan watchdog cannot detect a stale or "
                "blind sensor"
            )

    def guard(self, u: Any) -> tuple[Any, Any]:
        """The command to apply for the latest scans, and the fault names.

        Args:
            u: The filtered command, ``(m,)`` (one env) or ``(B, m)``; a tensor on
                ``device`` for a device watchdog.

        Returns:
            ``(u_applied, fault)``: float64 of ``u``'s shape, and ``fault`` a ``str``
            (one env) or a ``(B,)`` str array; ``""`` where the scan is sound. A device
            watchdog returns a tensor of ``u``'s dtype and the ``(B,)`` int8 fault codes.
        """
        codes = scan_faults(self._held, self._age, self._invalid, self.config, self.dt)
        if self.device is not None:
            return apply_fault_policy(u, codes, self.config), codes
        applied = apply_fault_policy(np.atleast_2d(u), codes, self.config)
        names = np.asarray(FAULTS)[codes]
        if self._single:
            return applied[0], str(names[0])
        return applied, names
