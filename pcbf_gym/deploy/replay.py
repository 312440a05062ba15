"""Recorded bags through the filter core, offline: what the node would have sent.

:func:`replay` reads a ROS 2 bag (a rosbag2 folder, or a bare ``.mcap`` or ``.db3``
file; ROS 1 ``.bag`` too) with rosbags: the cloud topic (``sensor_msgs/msg/PointCloud2``)
and the command topic (``geometry_msgs/msg/Twist`` or ``TwistStamped``), named by a
:class:`~pcbf_gym.deploy.config.NodeConfig` (its DDS names ``rt/x`` are the ROS topics
``/x``). It then runs a :class:`~pcbf_gym.deploy.core.FilterCore` on them as the node
does, in the order the messages were received (their log times):

- ``tick="control"`` (the node's loop): a clock ticking every ``core.control_dt`` from
  the first message; each tick takes the newest cloud and the newest command logged
  since the previous tick and makes one ``step`` at ``now`` = the tick's time;
- ``tick="message"``: one ``step`` per message, at its log time.

A cloud's stamp is its header stamp (``use_arrival_time``: its log time) and its frame
its ``header.frame_id``, as on the robot. :class:`ReplayResult` holds every step and its
:meth:`~ReplayResult.summary` (steps, stops by status code, interventions, the smallest
barrier value); with ``record=`` the steps are also written to MCAP
(:class:`~pcbf_gym.deploy.recorder.Recorder`). A bag that lacks a topic, carries it with
another type, or cannot be read raises :class:`BagError` naming the problem.

rosbags (pure Python) was chosen over ``mcap`` + ``mcap-ros2-support``: one package
reads rosbag2's sqlite3 and MCAP storage (and ROS 1 bags) and writes MCAP with ROS 2
schemas, with the ROS 2 message definitions built in. This module needs it (the
``deploy`` extra).
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from pcbf_gym.config import coerce
from pcbf_gym.deploy.config import NodeConfig
from pcbf_gym.deploy.core import CODES, CoreStatus, FilterCore
from pcbf_gym.deploy.pointcloud2 import CloudError, decode_xyz
from pcbf_gym.utils.checks import one_of, require
from pcbf_gym.utils.optional import missing_extra

try:
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore
except ImportError as err:
    raise missing_extra(err, extra="deploy", user="pcbf_gym.deploy.replay") from err

__all__ = [
    "CLOUD_TYPES",
    "COMMAND_TYPES",
    "TICKS",
    "BagError",
    "BagMessage",
    "ReplayResult",
    "read_bag",
    "replay",
    "ros_topic",
]

CLOUD_TYPES = ("sensor_msgs/msg/PointCloud2",)
"""Accepted types of the cloud topic."""
COMMAND_TYPES = ("geometry_msgs/msg/Twist", "geometry_msgs/msg/TwistStamped")
"""Accepted types of the command topic."""
TICKS = ("control", "message")
"""Replay clocks (see the module docstring)."""


class BagError(ValueError):
    """A bag that cannot be replayed; the message names the file and the problem."""


def ros_topic(dds_topic: str) -> str:
    """The ROS 2 name of a DDS topic name: ``rt/utlidar/cloud`` -> ``/utlidar/cloud``.

    A name already in ROS form (``/x``) is returned as it is.
    """
    require(isinstance(dds_topic, str) and bool(dds_topic), "topic", dds_topic, "a topic name")
    if dds_topic.startswith("/"):
        return dds_topic
    return "/" + dds_topic.removeprefix("rt/")


@dataclass(frozen=True)
class BagMessage:
    """One decoded input message.

    Attributes:
        time: Log (receive) time, s.
        kind: ``"cloud"`` or ``"command"``.
        value: The cloud message (rosbags' PointCloud2: the core decodes it) or the
            command ``(vx, vy, yaw_rate)`` ``(3,)`` float64.
        stamp: The header stamp, s (NaN for a plain Twist).
        frame: The header frame id (``""`` for a plain Twist).
    """

    time: float
    kind: str
    value: Any
    stamp: float
    frame: str


def _seconds(stamp: Any) -> float:
    return float(stamp.sec) + 1e-9 * float(stamp.nanosec)


def _twist(msg: Any) -> np.ndarray:
    t = getattr(msg, "twist", msg)
    return np.array([t.linear.x, t.linear.y, t.angular.z], dtype=np.float64)


def read_bag(path: str | Path, cloud_topic: str, command_topic: str) -> Iterator[BagMessage]:
    """The cloud and command messages of a bag, in log-time order.

    Args:
        path: A rosbag2 folder, or a ``.mcap``, ``.db3`` or ROS 1 ``.bag`` file.
        cloud_topic: The PointCloud2 topic (ROS name).
        command_topic: The Twist or TwistStamped topic (ROS name).

    Yields:
        :class:`BagMessage` per message.

    Raises:
        FileNotFoundError: If ``path`` does not exist.
        BagError: If the bag cannot be opened or read (e.g. truncated), lacks a topic,
            or carries it with another type.
    """
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"no bag {path}")
    try:
        reader = AnyReader([path], default_typestore=get_typestore(Stores.ROS2_HUMBLE))
        reader.open()
    except Exception as err:  # rosbags raises its own errors, and struct/OS errors
        raise BagError(
            f"cannot open bag {path} (truncated, or not a rosbag2/MCAP/ROS 1 bag?): "
            f"{type(err).__name__}: {err}"
        ) from err
    try:
        topics = {c.topic: c.msgtype for c in reader.connections}
        wanted = {cloud_topic: CLOUD_TYPES, command_topic: COMMAND_TYPES}
        for topic, types in wanted.items():
            if topic not in topics:
                raise BagError(
                    f"bag {path} has no topic {topic!r}; its topics: "
                    f"{', '.join(f'{k} ({v})' for k, v in sorted(topics.items())) or 'none'}"
                )
            if topics[topic] not in types:
                raise BagError(
                    f"bag {path}: topic {topic!r} is {topics[topic]}, expected one of {types}"
                )
        conns = [c for c in reader.connections if c.topic in wanted]
        try:
            for conn, t_ns, raw in reader.messages(connections=conns):
                msg = reader.deserialize(raw, conn.msgtype)
                header = getattr(msg, "header", None)
                stamp = _seconds(header.stamp) if header is not None else math.nan
                frame = str(header.frame_id) if header is not None else ""
                if conn.topic == cloud_topic:
                    yield BagMessage(t_ns * 1e-9, "cloud", msg, stamp, frame)
                else:
                    yield BagMessage(t_ns * 1e-9, "command", _twist(msg), stamp, frame)
        except BagError:
            raise
        except Exception as err:
            raise BagError(
                f"cannot read bag {path} (truncated or corrupt?): {type(err).__name__}: {err}"
            ) from err
    finally:
        reader.close()


@dataclass
class ReplayResult:
    """The steps of a replay.

    Attributes:
        times: ``(T,)`` s, ``now`` of each step.
        commands_in: ``(T, 3)`` the step's new input command (NaN rows: none).
        commands: ``(T, 3)`` the commands the core returned.
        statuses: The ``T`` statuses.
        scans: ``(T,)`` bool, whether the step had a new cloud.
        messages: Messages read, by kind.
    """

    times: np.ndarray
    commands_in: np.ndarray
    commands: np.ndarray
    statuses: list[CoreStatus]
    scans: np.ndarray
    messages: dict[str, int] = field(default_factory=dict)

    def summary(self) -> dict[str, Any]:
        """Steps, messages, steps by status code, stops, interventions and the smallest h.

        ``stops``: steps whose status is not moving (the robot was sent a stop);
        ``interventions``: steps whose command the filter changed (``"active"``);
        ``min_h``: the smallest barrier value over the steps that ran the filter (None if
        none did).
        """
        codes = [s.code for s in self.statuses]
        h = np.array([s.h for s in self.statuses], dtype=np.float64)
        ran = np.isfinite(h)
        return {
            "steps": len(codes),
            "messages": dict(self.messages),
            "by_code": {c: codes.count(c) for c in CODES if c in codes},
            "stops": sum(not s.moving for s in self.statuses),
            "interventions": codes.count("active"),
            "min_h": float(h[ran].min()) if ran.any() else None,
            "duration_s": float(self.times[-1] - self.times[0]) if len(codes) else 0.0,
        }


def _ticks(messages: list[BagMessage], tick: str, dt: float) -> Iterator[tuple[float, list]]:
    """``(now, messages since the previous step)`` per step."""
    if tick == "message":
        for m in messages:
            yield m.time, [m]
        return
    start, i, k = messages[0].time, 0, 0
    while i < len(messages):
        now = start + k * dt
        batch = []
        while i < len(messages) and messages[i].time <= now:
            batch.append(messages[i])
            i += 1
        yield now, batch
        k += 1


def _points_or_none(msg: Any) -> np.ndarray | None:
    """The cloud's points to record; None for one that does not decode (see the status)."""
    try:
        return decode_xyz(msg)
    except CloudError:
        return None


def replay(
    path: str | Path,
    config: NodeConfig | Mapping[str, Any] | str | Path | None = None,
    *,
    tick: str = "control",
    record: str | Path | None = None,
    record_clouds: bool = True,
    overwrite: bool = False,
) -> ReplayResult:
    """Run a bag's clouds and commands through a fresh :class:`FilterCore`.

    Args:
        path: The bag (see :func:`read_bag`).
        config: The node config (a :class:`~pcbf_gym.deploy.config.NodeConfig`,
            mapping or YAML path): its topics, ``use_arrival_time`` and ``core``; None:
            the defaults.
        tick: ``"control"`` (every ``core.control_dt``, as the node) or ``"message"``.
        record: Write the steps to this ``.mcap`` file
            (:class:`~pcbf_gym.deploy.recorder.Recorder`); None: not.
        record_clouds: Include the input clouds in the recording.
        overwrite: Replace an existing recording.

    Returns:
        The :class:`ReplayResult`.

    Raises:
        FileNotFoundError: If the bag does not exist.
        BagError: If it cannot be read, lacks a topic or has no message.
        ValueError: On an unknown ``tick``.
    """
    config = coerce(NodeConfig, config, {})
    one_of("tick", tick, TICKS)
    cloud_topic, command_topic = ros_topic(config.cloud_topic), ros_topic(config.command_topic)
    messages = list(read_bag(path, cloud_topic, command_topic))
    counts = {k: sum(m.kind == k for m in messages) for k in ("cloud", "command")}
    if not messages:
        raise BagError(f"bag {path} has no message on {cloud_topic} or {command_topic}")
    core = FilterCore(config.core)
    rec = None
    if record is not None:
        from pcbf_gym.deploy.recorder import Recorder, RecorderTopics

        rec = Recorder(record, topics=RecorderTopics(), clouds=record_clouds, overwrite=overwrite)
    times, u_in, u_out, statuses, scans = [], [], [], [], []
    try:
        for now, batch in _ticks(messages, tick, config.core.control_dt):
            cloud = next((m for m in reversed(batch) if m.kind == "cloud"), None)
            cmd = next((m for m in reversed(batch) if m.kind == "command"), None)
            stamp = frame = None
            if cloud is not None:
                stamp = cloud.time if config.use_arrival_time else cloud.stamp
                frame = cloud.frame
            command = None if cmd is None else cmd.value
            u, status = core.step(
                None if cloud is None else cloud.value, stamp, command, now, frame=frame
            )
            if rec is not None:
                rec.step(
                    now,
                    u,
                    status,
                    cloud=None if cloud is None else _points_or_none(cloud.value),
                    stamp=stamp,
                    frame=frame or "",
                    command_in=command,
                )
            times.append(now)
            u_in.append(np.full(3, np.nan) if command is None else command)
            u_out.append(u)
            statuses.append(status)
            scans.append(cloud is not None)
    finally:
        if rec is not None:
            rec.close()
    return ReplayResult(
        times=np.array(times),
        commands_in=np.array(u_in).reshape(-1, 3),
        commands=np.array(u_out).reshape(-1, 3),
        statuses=statuses,
        scans=np.array(scans, dtype=bool),
        messages=counts,
    )
