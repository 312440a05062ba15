"""``FilterCore``: the deployed safety filter, free of any transport.

One call per control tick, :meth:`FilterCore.step`, takes what arrived since the last
(a scan, a command, both or neither) and returns the command to send and a
:class:`CoreStatus`. The DDS node (:mod:`pcbf_gym.deploy.node`), a replay of a recorded
bag and the tests all drive the same core, so what is tested is what runs.

What it does with a scan: checks it (stamp, frame, size, NaN/inf points; a PointCloud2
is decoded by :func:`~pcbf_gym.deploy.pointcloud2.decode_xyz`), moves it from the sensor
frame to the body frame (``config.sensor_to_body``), crops it to ``[z_min_b, z_max_b]``
(ground removal), shortens its rays by the range
margin (:func:`~pcbf_gym.sensors.point_cloud.shorten_rays`), and keeps it. With a fresh
scan and a fresh command it runs the library's filter,
:class:`~pcbf_gym.wrappers.safety_filter.SafetyFilterCore` (Vessel barrier, CBF-QP,
inter-sample hold check; the same object :class:`~pcbf_gym.wrappers.VesselSafetyFilter`
uses), on them; with ``motion_compensation``, on the cloud moved by the robot's motion
since its stamp (:meth:`FilterCore.pose_since_scan`). The robot's velocity for the hold
check and the lag row is the ``velocity`` passed in, else the last command this core
returned (what was sent: the robot is taken to track it).

When it stops (sends ``(0, 0, 0)``), and the status code that says why:

- ``"invalid_scan"``: the latest scan was rejected (the detail names the problem:
  ``"scan has 12 NaN points"``, ``"stamp 3.2 s in the future"``,
  ``"frame 'base' != 'utlidar_lidar'"``, a decoding error, an empty scan...), or it is
  degraded (too many NaN/inf points dropped, ``nonfinite="drop"``). It holds until a
  valid scan arrives.
- ``"stale_scan"``: no scan yet, or the latest is older than
  ``fault.stale_periods * scan_period`` at the node's clock, or its stamp repeated more
  than ``stale_periods`` times (the library's
  :func:`~pcbf_gym.wrappers.scan_watchdog.scan_faults`).
- ``"invalid_command"`` / ``"stale_command"``: the latest command is not 3 finite
  numbers, or none came for longer than ``command_timeout``.
- ``"invalid_velocity"``: a measured velocity that is not 3 finite numbers.
- ``"infeasible"``: no command could be verified safe (the QP or the hold check fell
  back), with ``on_infeasible="stop"``.
- ``"error"``: the filter raised (a bug; the exception is in the detail).

Otherwise the code is ``"clear"`` (the command passed unchanged) or ``"active"`` (the
filter changed it). ``step`` never raises on bad input; :class:`CoreConfig` raises on a bad
config when the core is built.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
from gymnasium import spaces
from numpy.typing import NDArray

from pcbf_gym.config import coerce, replace
from pcbf_gym.deploy.config import CoreConfig
from pcbf_gym.deploy.pointcloud2 import CloudError, decode_xyz
from pcbf_gym.robots.kinematic import arc_end_pose
from pcbf_gym.sensors.point_cloud import shorten_rays
from pcbf_gym.utils import checks
from pcbf_gym.utils.frames import to_body
from pcbf_gym.wrappers.safety_filter import SafetyFilterCore
from pcbf_gym.wrappers.scan_watchdog import FAULTS, scan_faults

__all__ = ["CODES", "MOVING", "CoreStatus", "FilterCore"]

#: Every status code (see the module docstring).
CODES: tuple[str, ...] = (
    "clear",
    "active",
    "infeasible",
    "stale_scan",
    "invalid_scan",
    "stale_command",
    "invalid_command",
    "invalid_velocity",
    "error",
)
#: The codes under which the filter's command is sent (every other one stops, except
#: ``"infeasible"`` with ``on_infeasible="fallback"``).
MOVING: tuple[str, ...] = ("clear", "active")
_STOP = np.zeros(3)


@dataclass(frozen=True)
class CoreStatus:
    """What one :meth:`FilterCore.step` did.

    Attributes:
        code: One of :data:`CODES`.
        h: The barrier at the filtered command's cloud (dimensionless, >= 0 safe); NaN
            when no filter ran this step (a fault stopped the robot first).
        detail: What happened, for a person (``""`` when clear).
        scan_age: s, the node's clock minus the latest accepted scan's stamp; NaN before
            one.
        points: Points of the latest accepted scan (body frame, after NaN/inf drops).
    """

    code: str
    h: float
    detail: str
    scan_age: float
    points: int

    def __post_init__(self) -> None:
        checks.one_of("CoreStatus.code", self.code, CODES)

    @property
    def moving(self) -> bool:
        """True when the filter's command is sent (``code`` in :data:`MOVING`)."""
        return self.code in MOVING

    def to_dict(self) -> dict[str, Any]:
        """The fields as a JSON-ready dict (NaN as None)."""
        d = asdict(self)
        return {k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in d.items()}


class _DeclaredBody:
    """What :class:`SafetyFilterCore` reads of an env, declared by a :class:`CoreConfig`.

    A real robot has no env: its action box, hold length, lag, largest cloud and sensor
    origin come from the config instead (the attributes of
    :mod:`pcbf_gym.wrappers.cloud_source`'s protocol).
    """

    def __init__(self, cfg: CoreConfig) -> None:
        self.unwrapped = self
        self.action_space = spaces.Box(
            np.array(cfg.command_low), np.array(cfg.command_high), dtype=np.float64
        )
        self.cloud_origin_b = cfg.sensor_to_body.translation
        self.dt = cfg.hold_dt
        self.command_lag_tau = cfg.lag_tau
        self.max_cloud_points = cfg.max_points
        self.range_noise_std = cfg.range_noise_std


class _Rejected(Exception):
    """A scan, command or velocity that the core refuses; the message says why."""


class FilterCore:
    """The safety filter of one robot: scans and commands in, safe commands out.

    Args:
        config: A :class:`~pcbf_gym.deploy.config.CoreConfig`, a mapping, a YAML path,
            or None (defaults: a Go2 whose LiDAR frame is the body frame).
        **overrides: :class:`CoreConfig` fields (nested mappings allowed).

    Raises:
        ConfigError: On an invalid config.

    Example:
        >>> import numpy as np
        >>> core = FilterCore(frame_id="")
        >>> wall = np.array([[0.8, y, 0.0] for y in np.linspace(-1, 1, 21)])
        >>> u, status = core.step(wall, stamp=0.0, command=(1.0, 0.0, 0.0), now=0.01)
        >>> status.code, bool(u[0] < 1.0)
        ('active', True)
    """

    def __init__(
        self, config: CoreConfig | Mapping[str, Any] | str | Path | None = None, **overrides: Any
    ) -> None:
        self.config = cfg = coerce(CoreConfig, config, overrides)
        body = _DeclaredBody(cfg)
        self._rotation = cfg.sensor_to_body.rotation()
        self._translation = np.asarray(cfg.sensor_to_body.translation, np.float64)
        self._rotated = not np.array_equal(self._rotation, np.eye(3))
        self.range_margin = cfg.filter.range_margin_for(body)
        """m, how far every ray is shortened toward the sensor (``filter.range_margin``)."""
        # The library's filter; the core judges scans itself (its clock is the node's, not
        # the env's steps), so the inner watchdog only passes, and the rays arrive shortened.
        inner = replace(
            cfg.filter,
            range_margin=0.0,
            timing=False,
            fault={"policy": "pass"},
            use_action_bounds=True,
            cloud_source="info",
        )
        self.filter = SafetyFilterCore(body, inner)
        """The library's filter (:class:`~pcbf_gym.wrappers.safety_filter.SafetyFilterCore`)."""
        self._body = body
        self.reset()

    def reset(self) -> None:
        """Forget every scan and command (the next step stops until both arrive)."""
        self._cloud_b: NDArray[np.float64] | None = None
        self._stamp = math.nan
        self._held = 0
        self._invalid = 0.0
        self._scan_fault = ""
        self._scan_version = 0
        self._command: NDArray[np.float64] | None = None
        self._command_time = math.nan
        self._command_fault = ""
        self._command_version = 0
        self._sent = _STOP.copy()
        self._sent_log: list[tuple[float, NDArray[np.float64]]] = []
        self._key: tuple[Any, ...] | None = None
        self._result: tuple[NDArray[np.float64], str, float, str] | None = None
        self._observed = False

    # ------------------------------------------------------------------ inputs
    @property
    def cloud_b(self) -> NDArray[np.float64] | None:
        """``(K, 3)`` m, body frame: the latest accepted cloud as the filter sees it."""
        return self._cloud_b

    @property
    def last_command(self) -> NDArray[np.float64]:
        """``(3,)`` the command the latest step returned (zeros before one)."""
        return self._sent.copy()

    def body_cloud(self, points_s: Any) -> NDArray[np.float64]:
        """Sensor-frame points in the body frame, ``p_B = R p_S + t``.

        Args:
            points_s: ``(N, 3)`` m, sensor frame.

        Returns:
            ``(N, 3)`` float64, m, body frame (before the range margin).

        Raises:
            ValueError: If ``points_s`` is not ``(N, 3)``.
        """
        p = np.asarray(points_s)
        if p.ndim != 2 or p.shape[1] != 3:
            raise ValueError(f"points_s must have shape (N, 3), got {p.shape}")
        # column by column: numpy broadcasts over a trailing axis of 3 several times slower
        out = np.empty(p.shape, np.float64)
        cols = [p[:, k].astype(np.float64) for k in range(3)] if self._rotated else None
        for k in range(3):
            if cols is None:
                np.add(p[:, k], self._translation[k], out=out[:, k])
            else:
                r = self._rotation[k]
                out[:, k] = r[0] * cols[0] + r[1] * cols[1] + r[2] * cols[2] + self._translation[k]
        return out

    def _points(self, cloud: Any) -> NDArray[np.floating]:
        """``(N, 3)`` float sensor-frame points of an array or a PointCloud2-like."""
        cfg = self.config
        if hasattr(cloud, "fields"):
            return decode_xyz(cloud, max_points=cfg.max_points)
        try:
            p = np.asarray(cloud, dtype=np.float64)
        except (TypeError, ValueError) as err:
            raise _Rejected(f"cloud is not numeric: {err}") from None
        if p.ndim != 2 or p.shape[1] != 3:
            raise _Rejected(f"cloud must have shape (N, 3), got {p.shape}")
        if len(p) > cfg.max_points:
            raise _Rejected(f"cloud has {len(p)} points, more than max_points={cfg.max_points}")
        return p

    def _take_scan(self, cloud: Any, stamp: Any, frame: str | None, now: float) -> None:
        """Check and keep a scan; a rejected one latches ``invalid_scan``."""
        cfg = self.config
        try:
            if not (checks.is_real(stamp) and math.isfinite(stamp)):
                raise _Rejected(f"stamp {stamp!r} is not a finite time")
            stamp = float(stamp)
            if frame is not None and cfg.frame_id and frame != cfg.frame_id:
                raise _Rejected(f"frame {frame!r} != {cfg.frame_id!r}")
            if stamp > now + cfg.max_future:
                raise _Rejected(
                    f"stamp {stamp - now:.3g} s in the future (max_future {cfg.max_future:g} s)"
                )
            if stamp == self._stamp:  # the same scan again: counts toward staleness
                self._held += 1
                return
            if stamp < self._stamp:
                raise _Rejected(
                    f"stamp {stamp:.6f} s is {self._stamp - stamp:.3g} s before the "
                    "previous scan's (out of order)"
                )
            p = self._points(cloud)
            n = len(p)
            if n == 0 and not cfg.allow_empty:
                raise _Rejected("scan is empty (0 points)")
            x, y, z = p[:, 0], p[:, 1], p[:, 2]
            finite = np.isfinite(x) & np.isfinite(y) & np.isfinite(z)
            bad = n - int(np.count_nonzero(finite))
            if bad:
                nan = int(np.count_nonzero(np.isnan(x) | np.isnan(y) | np.isnan(z)))
                what = " and ".join(f"{k} {w}" for k, w in ((nan, "NaN"), (bad - nan, "inf")) if k)
                if cfg.nonfinite == "reject":
                    raise _Rejected(f"scan has {what} points (of {n})")
                p = p[finite]
        except (_Rejected, CloudError) as err:
            self._scan_fault = str(err)
            return
        cloud_b = self.body_cloud(p)
        lo, hi = cfg.z_min_b, cfg.z_max_b
        if lo is not None or hi is not None:
            z = cloud_b[:, 2]
            keep = (z >= (-math.inf if lo is None else lo)) & (
                z <= (math.inf if hi is None else hi)
            )
            if not keep.all():
                cloud_b = cloud_b[keep]
        self._cloud_b = shorten_rays(cloud_b, self._translation, self.range_margin)
        self._stamp, self._held, self._invalid = stamp, 0, bad / n if n else 0.0
        self._scan_fault = ""
        self._scan_version += 1

    def _take_command(self, command: Any, now: float) -> None:
        """Check and keep a command (received now); a bad one latches ``invalid_command``."""
        try:
            u = _vector3(command, "command")
        except _Rejected as err:
            self._command_fault = str(err)
            return
        self._command, self._command_time, self._command_fault = u, now, ""
        self._command_version += 1

    def deadline(self) -> float:
        """When a timeout stops the robot if nothing new arrives, s on the node's clock.

        The earlier of the latest scan's stamp plus ``stale_periods * scan_period`` and the
        latest command's arrival plus ``command_timeout`` (either may have passed);
        ``inf`` when neither is pending. A node that wakes just after it stops the robot
        on time, not at its next tick.
        """
        t = math.inf
        if self._cloud_b is not None and not self._scan_fault:
            t = self._stamp + self.config.stale_after
        if self._command is not None and not self._command_fault:
            t = min(t, self._command_time + self.config.command_timeout)
        return t

    # ------------------------------------------------------------------ the step
    def step(
        self,
        cloud: Any,
        stamp: Any,
        command: Any,
        now: float,
        *,
        frame: str | None = None,
        velocity: Any = None,
    ) -> tuple[NDArray[np.float64], CoreStatus]:
        """The command to send now, and why.

        Args:
            cloud: A new scan, sensor frame: an ``(N, 3)`` array (m) or a
                PointCloud2-like message (decoded here); None when no new scan arrived.
            stamp: s, when the scan was taken, on the node's clock (ignored without a
                cloud).
            command: The new reference ``(vx, vy, wz)``, m/s, m/s, rad/s, body frame;
                None when no new command arrived (the previous one stays until it times
                out).
            now: s, the node's clock now (monotonic; the stamps' time base).
            frame: The scan's frame id, checked against ``config.frame_id``; None: not
                checked.
            velocity: The measured body velocity ``(vx, vy, wz)``; None: the last
                command returned is taken as the velocity.

        Returns:
            ``(command, status)``: a new ``(3,)`` float64 array (``(0, 0, 0)`` on a stop)
            and a :class:`CoreStatus`.

        Raises:
            ValueError: Only on a non-finite ``now`` (the node's own clock, not input).
        """
        now = checks.finite("now", now)
        if cloud is not None:
            self._take_scan(cloud, stamp, frame, now)
        if command is not None:
            self._take_command(command, now)
        age = now - self._stamp
        fault = self._fault(now, age)
        v = self._sent
        if not fault and velocity is not None:
            try:
                v = _vector3(velocity, "measured velocity")
            except _Rejected as err:
                fault = ("invalid_velocity", str(err))
        if fault:
            u, code, h, detail = _STOP, fault[0], math.nan, fault[1]
        else:
            u, code, h, detail = self._filtered(v, now)
        self._sent = u.copy()
        if self.config.motion_compensation:
            self._log_sent(now)
        n = 0 if self._cloud_b is None else len(self._cloud_b)
        return u.copy(), CoreStatus(code, h, detail, age, n)

    def _fault(self, now: float, age: float) -> tuple[str, str] | None:
        """``(code, detail)`` of the first fault that stops the robot, or None."""
        cfg = self.config
        if self._scan_fault:
            return "invalid_scan", self._scan_fault
        if self._cloud_b is None:
            return "stale_scan", "no scan received yet"
        fault_cfg = cfg.filter.fault
        code = int(
            scan_faults(
                np.array([self._held]),
                np.array([age]),
                np.array([self._invalid]),
                fault_cfg,
                cfg.scan_period,
            )[0]
        )
        if FAULTS[code] == "stale":
            if self._held > fault_cfg.stale_periods:
                return "stale_scan", f"scan stamp repeated {self._held} times"
            return "stale_scan", f"scan is {age:.3f} s old (> {cfg.stale_after:.3g} s)"
        if FAULTS[code] == "degraded":
            return "invalid_scan", (
                f"{self._invalid:.0%} of the scan's points are NaN/inf (> "
                f"max_invalid_fraction {fault_cfg.max_invalid_fraction:g})"
            )
        if self._command_fault:
            return "invalid_command", self._command_fault
        if self._command is None:
            return "stale_command", "no command received yet"
        silent = now - self._command_time
        if silent > cfg.command_timeout:
            return "stale_command", (
                f"no command for {silent:.3f} s (> command_timeout {cfg.command_timeout:g} s)"
            )
        return None

    def _log_sent(self, now: float) -> None:
        """Record the command returned at ``now``; forget those before the latest scan's."""
        log = self._sent_log
        if log and now < log[-1][0]:  # the clock went back: the motion since is unknown
            log.clear()
        log.append((now, self._sent.copy()))
        # keep the command in force at the scan's stamp and every later one
        first = next((i for i, (t, _) in enumerate(log) if t > self._stamp), len(log))
        del log[: max(0, first - 1)]

    def pose_since_scan(self, now: float) -> tuple[float, float, float]:
        """The body pose now, in the body frame at the latest scan's stamp.

        The exact arcs (:func:`~pcbf_gym.robots.kinematic.arc_end_pose`) of the commands
        this core returned since the stamp, each held until the next (the first one: the
        command in force at the stamp); ``(0, 0, 0)`` without ``motion_compensation``.

        Args:
            now: s, the node's clock.

        Returns:
            ``(x m, y m, yaw rad)``.
        """
        pose = (0.0, 0.0, 0.0)
        if not self.config.motion_compensation or math.isnan(self._stamp):
            return pose
        log = self._sent_log
        for i, (t, u) in enumerate(log):
            start = max(t, self._stamp)
            end = min(log[i + 1][0] if i + 1 < len(log) else now, now)
            if end > start:
                pose = arc_end_pose(*pose, *u.tolist(), end - start)
        return pose

    def _filtered(
        self, v: NDArray[np.float64], now: float
    ) -> tuple[NDArray[np.float64], str, float, str]:
        """The library filter's command for the kept scan and command (cached per input)."""
        pose = self.pose_since_scan(now)
        key = (self._scan_version, self._command_version, *v.tolist(), *pose)
        if key == self._key and self._result is not None:
            return self._result
        cloud = self._cloud_b if pose == (0.0, 0.0, 0.0) else to_body(self._cloud_b, pose)
        f = self.filter
        try:
            info = {"points_b": cloud, "velocity_b": v}
            f.observe(self._body, None, info, reset=not self._observed)
            self._observed = True
            u = np.asarray(f.filter(self._command), np.float64)
        except Exception as err:  # a bug must stop the robot, not the node
            result = (_STOP, "error", math.nan, f"filter failed: {type(err).__name__}: {err}")
        else:
            last = f.last or {}
            h = float(last.get("h", math.nan))
            if last.get("fallback"):
                hold = last.get("hold_status", "off")
                detail = (
                    f"no command verified safe (h={h:.3g}, QP {last.get('status')}, hold {hold})"
                )
                stop = self.config.on_infeasible == "stop"
                result = (
                    _STOP if stop else u,
                    "infeasible",
                    h,
                    detail + ("; stopping" if stop else "; sending the fallback"),
                )
            elif last.get("intervened"):
                change = float(np.linalg.norm(u - self._command))
                result = (u, "active", h, f"command changed by {change:.3g} (h={h:.3g})")
            else:
                result = (u, "clear", h, "")
        self._key, self._result = key, result
        return result


def _vector3(value: Any, what: str) -> NDArray[np.float64]:
    """``value`` as 3 finite float64 numbers, else :class:`_Rejected` naming it."""
    try:
        u = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise _Rejected(f"{what} {value!r} is not 3 numbers") from None
    if u.shape != (3,):
        raise _Rejected(f"{what} must be 3 numbers (vx, vy, wz), got shape {u.shape}")
    if not np.isfinite(u).all():
        raise _Rejected(f"{what} {tuple(u.tolist())} is not finite")
    return u
