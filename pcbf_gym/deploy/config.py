"""Configs of the deployed safety filter: the transport-free core and the DDS node.

:class:`CoreConfig` is what :class:`~pcbf_gym.deploy.core.FilterCore` needs (frames, the
sensor-to-body transform, timeouts, the library's filter settings); :class:`NodeConfig`
adds the DDS side (topics, QoS, rates, the Go2 sport API). Both are frozen dataclasses
checked on construction and loadable from YAML (``configs/deploy/go2.yaml``,
``configs/deploy/ros2.yaml``; :func:`~pcbf_gym.config.load_yaml`).

Frames: the sensor frame S is the cloud's own (``frame_id``); the body frame B is the
filter's (x forward, y left, z up, origin at the base centre, the frame the command is
in). A point maps as ``p_B = R p_S + t`` with ``t = sensor_to_body.translation`` and
``R`` from ``sensor_to_body.quaternion`` or ``.rpy``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from pcbf_gym.config import (
    Config,
    NonNegative,
    NonNegativeInt,
    Positive,
    PositiveInt,
    require,
)
from pcbf_gym.envs.config import Go2NavConfig
from pcbf_gym.utils import checks
from pcbf_gym.utils.frames import quat_to_mat
from pcbf_gym.wrappers.safety_filter import SafetyFilterConfig

__all__ = ["CoreConfig", "NodeConfig", "QosConfig", "TransformConfig"]

#: How far a unit quaternion's norm may be from 1 (it is normalised within this).
_QUAT_TOL = 1e-3


@dataclass(frozen=True)
class TransformConfig(Config):
    """The sensor-to-body transform: ``p_B = R p_S + t``.

    Attributes:
        translation: ``t``, m: the sensor's origin in the body frame (where its rays
            start; the range margin shortens rays toward it).
        quaternion: ``R`` as a unit quaternion ``(w, x, y, z)`` (normalised if within
            1e-3 of unit norm), or None to use ``rpy``.
        rpy: ``R`` as roll, pitch, yaw, rad (``R = Rz(yaw) Ry(pitch) Rx(roll)``, the
            ROS/URDF convention); must be zero when ``quaternion`` is given.
    """

    translation: tuple[float, float, float] = (0.0, 0.0, 0.0)
    quaternion: tuple[float, float, float, float] | None = None
    rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        super().__post_init__()
        checks.finite_vector("TransformConfig.translation", self.translation, 3, "m")
        checks.finite_vector("TransformConfig.rpy", self.rpy, 3, "rad")
        q = self.quaternion
        if q is not None:
            checks.finite_vector("TransformConfig.quaternion", q, 4)
            norm = math.sqrt(sum(v * v for v in q))
            require(
                abs(norm - 1.0) <= _QUAT_TOL,
                "TransformConfig.quaternion",
                q,
                "a unit quaternion (w, x, y, z)",
            )
            object.__setattr__(self, "quaternion", tuple(v / norm for v in q))
            require(
                self.rpy == (0.0, 0.0, 0.0),
                "TransformConfig.rpy",
                self.rpy,
                "(0, 0, 0) when quaternion is given (one rotation, not two)",
            )

    def rotation(self) -> NDArray[np.float64]:
        """``R``, ``(3, 3)`` float64: sensor-frame coordinates to body-frame ones."""
        if self.quaternion is not None:
            return np.asarray(quat_to_mat(np.asarray(self.quaternion, np.float64)))
        r, p, y = self.rpy
        cr, sr, cp, sp, cy, sy = (
            math.cos(r),
            math.sin(r),
            math.cos(p),
            math.sin(p),
            math.cos(y),
            math.sin(y),
        )
        return np.array(
            [
                [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                [-sp, cp * sr, cp * cr],
            ]
        )


@dataclass(frozen=True)
class CoreConfig(Config):
    """The transport-free filter core (:class:`~pcbf_gym.deploy.core.FilterCore`).

    Attributes:
        frame_id: The frame every cloud must be in (the Go2's LiDAR: ``"utlidar_lidar"``);
            ``""`` accepts any frame.
        sensor_to_body: The transform from ``frame_id`` to the body frame.
        filter: The library's safety-filter settings (Vessel, CBF-QP, inter-sample
            check, scan-fault thresholds, range margin), as in
            ``configs/safety_filter.yaml``. ``center_b: null`` centres the Vessel on
            ``sensor_to_body.translation``; ``fault.policy`` must be ``"stop"``;
            ``intersample.control_dt: null`` checks each command over
            ``scan_period + control_dt`` (a command is computed on a cloud that is up to
            one scan period old and holds for one control period), or over
            ``control_dt`` with ``motion_compensation``.
        command_low: ``(vx, vy, wz)`` lower bounds, m/s, m/s, rad/s, body frame
            (default: the Go2Nav env's action box). Commands are clipped into the box.
        command_high: Upper bounds.
        control_dt: s, the node's control period (it publishes at least this often).
        scan_period: s, the LiDAR's nominal period. A scan is stale when older than
            ``filter.fault.stale_periods * scan_period``.
        command_timeout: s, T: no fresh command for longer than this stops the robot.
        max_future: s, how far a stamp may lie ahead of the node's clock (clock skew);
            a scan stamped later is invalid.
        max_points: The most points a cloud may have; a larger one is invalid (and the
            Vessel's softmin bound is checked for this size).
        nonfinite: What a scan with NaN/inf points is: ``"reject"`` (invalid: stop) or
            ``"drop"`` (the points are dropped and count as invalid rays; the scan is
            degraded, so stops, when more than ``filter.fault.max_invalid_fraction`` of
            them are).
        allow_empty: Accept a scan with no points as an open field. Off by default: a
            LiDAR that returns nothing has more likely failed than seen nothing (an
            empty scan is then invalid: stop).
        z_min_b: m, body frame: points below this height are dropped before the filter
            (ground removal, as the simulator's LiDAR does with its own ``z_min_b``);
            None: none dropped.
        z_max_b: m, body frame: points above this height are dropped (overhangs the
            robot passes under); None: none dropped.
        lag_tau: s, the robot's first-order lag from command to velocity (0: none).
        range_noise_std: m, the LiDAR's range noise std; ``filter.range_margin="auto"``
            shortens every ray by ``filter.range_margin_k`` times it.
        on_infeasible: What to send when no command is verified safe (the QP or the
            hold check falls back): ``"stop"`` or the library's ``"fallback"`` command.
        motion_compensation: Move the latest cloud by the robot's motion since its stamp
            before every step (the exact arcs of the commands the core returned since,
            each held until the next: the robot is taken to track them), and check each
            command over ``control_dt`` only. Off: the cloud stays as scanned and each
            command is checked over ``scan_period + control_dt`` from the scan's pose.
    """

    frame_id: str = "utlidar_lidar"
    sensor_to_body: TransformConfig = field(default_factory=TransformConfig)
    filter: SafetyFilterConfig = field(default_factory=SafetyFilterConfig)
    command_low: tuple[float, float, float] = Go2NavConfig.action_low
    command_high: tuple[float, float, float] = Go2NavConfig.action_high
    control_dt: Positive = 0.02
    scan_period: Positive = 0.1
    command_timeout: Positive = 0.5
    max_future: NonNegative = 0.05
    max_points: PositiveInt = 200_000
    nonfinite: Literal["reject", "drop"] = "reject"
    allow_empty: bool = False
    z_min_b: float | None = None
    z_max_b: float | None = None
    lag_tau: NonNegative = 0.0
    range_noise_std: NonNegative = 0.0
    on_infeasible: Literal["stop", "fallback"] = "stop"
    motion_compensation: bool = False

    def __post_init__(self) -> None:
        super().__post_init__()
        lo = checks.finite_vector("CoreConfig.command_low", self.command_low, 3)
        hi = checks.finite_vector("CoreConfig.command_high", self.command_high, 3)
        require(
            all(a < 0.0 < b for a, b in zip(lo, hi, strict=True)),
            "command_low/high",
            (lo, hi),
            "low < 0 < high per axis (the stop command must be in the box)",
        )
        require(
            self.filter.fault.policy == "stop",
            "CoreConfig.filter.fault.policy",
            self.filter.fault.policy,
            "'stop' (a deployed filter stops on a bad scan)",
        )
        require(
            self.command_timeout >= self.control_dt,
            "CoreConfig.command_timeout",
            self.command_timeout,
            f">= control_dt = {self.control_dt} s",
        )
        lo_z, hi_z = self.z_min_b, self.z_max_b
        for name, z in (("z_min_b", lo_z), ("z_max_b", hi_z)):
            if z is not None:
                checks.finite(f"CoreConfig.{name}", z)
        if lo_z is not None and hi_z is not None:
            require(lo_z < hi_z, "CoreConfig.z_min_b/z_max_b", (lo_z, hi_z), "z_min_b < z_max_b")
        qp = self.filter.qp
        require(
            qp.lower is None and qp.upper is None,
            "CoreConfig.filter.qp.lower/upper",
            (qp.lower, qp.upper),
            "null: the bounds are command_low/command_high",
        )
        vessel = self.filter.vessel
        require(
            self.max_points <= vessel.max_points,
            "CoreConfig.max_points",
            self.max_points,
            f"<= {vessel.max_points:g}, the most points the Vessel's softmin bound allows "
            "(beta - 1 > delta ln N); lower it or change filter.vessel",
        )

    @property
    def hold_dt(self) -> float:
        """s, the hold each command is checked over (``filter.intersample.control_dt``).

        Unset: ``control_dt`` with ``motion_compensation``, else ``scan_period +
        control_dt``.
        """
        dt = self.filter.intersample.control_dt
        if dt is not None:
            return float(dt)
        return self.control_dt + (0.0 if self.motion_compensation else self.scan_period)

    @property
    def stale_after(self) -> float:
        """s, the scan age beyond which it is stale (``stale_periods * scan_period``)."""
        return self.filter.fault.stale_periods * self.scan_period


@dataclass(frozen=True)
class QosConfig(Config):
    """One reader's or writer's DDS QoS (the ROS 2 profiles' terms).

    Attributes:
        reliability: ``"best_effort"`` (ROS's sensor-data QoS) or ``"reliable"``.
        depth: History depth (keep-last).
        durability: ``"volatile"`` or ``"transient_local"``.
    """

    reliability: Literal["best_effort", "reliable"] = "reliable"
    depth: PositiveInt = 10
    durability: Literal["volatile", "transient_local"] = "volatile"


def _sensor_qos() -> QosConfig:
    return QosConfig(reliability="best_effort", depth=5)


@dataclass(frozen=True)
class NodeConfig(Config):
    """The CycloneDDS node (:mod:`pcbf_gym.deploy.node`): topics, QoS, rates, outputs.

    Topic names are DDS names: a ROS 2 topic ``/cmd_vel`` is ``rt/cmd_vel`` on the wire.

    Attributes:
        core: The filter core.
        domain_id: DDS domain (``ROS_DOMAIN_ID``).
        cloud_topic: The PointCloud2 input.
        command_topic: The input command (``command_type``), body frame.
        output_topic: The filtered command (``command_type``); ``""``: not published.
        status_topic: The status, a ``std_msgs/String`` of JSON; ``""``: not published.
        command_type: ``"Twist"`` or ``"TwistStamped"`` (``geometry_msgs``), input and
            output alike.
        output_frame_id: ``header.frame_id`` of a TwistStamped output.
        sport_api: Also drive a Unitree Go2 through its sport API: ``Move`` (api_id
            1008) with the filtered command every period, ``StopMove`` (1003) while a
            stop is due.
        sport_topic: The sport API's request topic.
        use_arrival_time: Judge a scan's age by when it arrived (the node's clock)
            instead of its header stamp (for a sensor whose clock is not synchronised).
        stop_hold_time: s, how long stops keep being published after a fault starts;
            then the node falls silent until the fault clears (so that another
            controller can take over; the robot's own timeout keeps it stopped).
        cloud_qos: QoS of the cloud reader (ROS's sensor-data profile by default).
        command_qos: QoS of the command reader and the writers.
        status_every: Publish the status every this many periods (and on each change).
    """

    core: CoreConfig = field(default_factory=CoreConfig)
    domain_id: NonNegativeInt = 0
    cloud_topic: str = "rt/utlidar/cloud"
    command_topic: str = "rt/pcbf/cmd_vel_in"
    output_topic: str = "rt/pcbf/cmd_vel"
    status_topic: str = "rt/pcbf/status"
    command_type: Literal["Twist", "TwistStamped"] = "Twist"
    output_frame_id: str = "base_link"
    sport_api: bool = False
    sport_topic: str = "rt/api/sport/request"
    use_arrival_time: bool = False
    stop_hold_time: Positive = 2.0
    cloud_qos: QosConfig = field(default_factory=_sensor_qos)
    command_qos: QosConfig = field(default_factory=QosConfig)
    status_every: PositiveInt = 10

    def __post_init__(self) -> None:
        super().__post_init__()
        require(
            self.domain_id <= 232,
            "NodeConfig.domain_id",
            self.domain_id,
            "a DDS domain id in [0, 232]",
        )
        for name in ("cloud_topic", "command_topic", "sport_topic"):
            value = getattr(self, name)
            require(
                bool(value) and " " not in value,
                f"NodeConfig.{name}",
                value,
                "a DDS topic name such as 'rt/cmd_vel'",
            )
        require(
            bool(self.output_topic) or self.sport_api,
            "NodeConfig.output_topic",
            self.output_topic,
            "a topic, unless sport_api drives the robot",
        )
        require(
            self.stop_hold_time >= self.core.control_dt,
            "NodeConfig.stop_hold_time",
            self.stop_hold_time,
            f">= core.control_dt = {self.core.control_dt} s",
        )
