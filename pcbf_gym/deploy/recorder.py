"""MCAP logs of the filter: its inputs, outputs, barrier value and status, for Foxglove.

:class:`McapWriter` writes ROS 2 messages (CDR, each channel with its ``ros2msg`` schema,
as ``ros2 bag record`` does) to one ``.mcap`` file: Foxglove and ``ros2 bag`` open and
decode it, and so does :func:`pcbf_gym.deploy.replay.read_bag`. It has one method per
message kind this runtime uses: ``sensor_msgs/msg/PointCloud2`` (dense ``x, y, z``
float32, :func:`~pcbf_gym.deploy.pointcloud2.encode_xyz`), ``geometry_msgs/msg/Twist``,
``std_msgs/msg/Float64``, ``std_msgs/msg/String`` and ``rosgraph_msgs/msg/Clock``.

:class:`Recorder` logs one :meth:`~pcbf_gym.deploy.core.FilterCore.step` per call, on
the topics of :class:`RecorderTopics`:

- ``/pcbf/cloud`` (PointCloud2, sensor frame) and ``/pcbf/cmd_in`` (Twist): the inputs,
  when a new one arrived (clouds optional: they dominate the file's size);
- ``/pcbf/cmd_out`` (Twist): the command sent;
- ``/pcbf/h`` (Float64): the barrier value (omitted when no filter ran: NaN);
- ``/pcbf/status`` (String): JSON of :meth:`~pcbf_gym.deploy.core.CoreStatus.to_dict`
  plus ``command`` and ``time``, the node's status message.

Log times are the node's clock (``now``), header stamps the scan's stamp or ``now``.
Chunks are zstd-compressed. This module needs rosbags (the ``deploy`` extra).
"""

from __future__ import annotations

import json
import math
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from pcbf_gym.config import Config
from pcbf_gym.deploy.core import CoreStatus
from pcbf_gym.deploy.pointcloud2 import encode_xyz
from pcbf_gym.utils.checks import finite, finite_vector, require
from pcbf_gym.utils.optional import missing_extra

try:
    from rosbags.rosbag2 import CompressionFormat, CompressionMode, Writer
    from rosbags.typesys import Stores, get_typestore
except ImportError as err:
    raise missing_extra(err, extra="deploy", user="pcbf_gym.deploy.recorder") from err

__all__ = ["TYPES", "McapWriter", "Recorder", "RecorderTopics", "stamp_of", "typestore"]

#: The message types written, by kind.
TYPES = {
    "cloud": "sensor_msgs/msg/PointCloud2",
    "twist": "geometry_msgs/msg/Twist",
    "float64": "std_msgs/msg/Float64",
    "string": "std_msgs/msg/String",
    "clock": "rosgraph_msgs/msg/Clock",
}


def typestore() -> Any:
    """The ROS 2 Humble message types (rosbags' built-in store)."""
    return get_typestore(Stores.ROS2_HUMBLE)


def stamp_of(t: float) -> tuple[int, int]:
    """``(sec, nanosec)`` of a time ``t`` >= 0 s (``builtin_interfaces/Time``)."""
    ns = _ns(t)
    return ns // 1_000_000_000, ns % 1_000_000_000


def _ns(t: float) -> int:
    t = finite("time", t)
    require(t >= 0.0, "time", t, "a time >= 0 s")
    return round(t * 1e9)


class McapWriter:
    """ROS 2 messages to one ``.mcap`` file (a context manager; :meth:`close` finishes it).

    Args:
        path: The ``.mcap`` file to create.
        overwrite: Replace an existing file (else refuse).

    Raises:
        FileExistsError: If ``path`` exists and ``overwrite`` is False.
        ValueError: If ``path`` does not end in ``.mcap``.
    """

    def __init__(self, path: str | Path, *, overwrite: bool = False) -> None:
        self.path = Path(path)
        require(self.path.suffix == ".mcap", "path", str(path), "a .mcap file")
        if self.path.exists() and not overwrite:
            raise FileExistsError(f"{self.path} exists; pass overwrite=True to replace it")
        self.store = typestore()
        # rosbags writes a rosbag2 folder (metadata.yaml + <name>.mcap); the MCAP file is
        # complete on its own (schemas, channels, index), so only it is kept
        self._tmp = Path(tempfile.mkdtemp(prefix="pcbf_mcap_", dir=self.path.parent))
        self._dir = self._tmp / self.path.stem
        self._writer = Writer(self._dir, version=9, storage_plugin=_mcap_plugin())
        self._writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
        self._writer.open()
        self._connections: dict[str, Any] = {}
        self.counts: dict[str, int] = {}

    def __enter__(self) -> McapWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _write(self, topic: str, kind: str, t: float, msg: Any) -> None:
        require(bool(self._writer), "writer", "closed", "an open writer")
        require(isinstance(topic, str) and topic.startswith("/"), "topic", topic, "a ROS name /x")
        conn = self._connections.get(topic)
        if conn is None:
            conn = self._writer.add_connection(topic, TYPES[kind], typestore=self.store)
            self._connections[topic] = conn
        require(conn.msgtype == TYPES[kind], "topic", topic, f"one type ({conn.msgtype})")
        self._writer.write(conn, _ns(t), self.store.serialize_cdr(msg, TYPES[kind]))
        self.counts[topic] = self.counts.get(topic, 0) + 1

    def _header(self, stamp: float, frame: str) -> Any:
        t = self.store.types
        sec, nsec = stamp_of(stamp)
        return t["std_msgs/msg/Header"](
            stamp=t["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec), frame_id=str(frame)
        )

    def cloud(self, topic: str, t: float, points: Any, *, stamp: float, frame: str) -> None:
        """A ``sensor_msgs/msg/PointCloud2`` of ``(N, 3)`` points (m) logged at ``t`` s."""
        buf = encode_xyz(np.asarray(points, np.float32).reshape(-1, 3))
        types = self.store.types
        field = types["sensor_msgs/msg/PointField"]
        msg = types[TYPES["cloud"]](
            header=self._header(stamp, frame),
            height=buf.height,
            width=buf.width,
            fields=[
                field(name=f.name, offset=f.offset, datatype=f.datatype, count=f.count)
                for f in buf.fields
            ],
            is_bigendian=buf.is_bigendian,
            point_step=buf.point_step,
            row_step=buf.row_step,
            data=np.frombuffer(buf.data, np.uint8),
            is_dense=buf.is_dense,
        )
        self._write(topic, "cloud", t, msg)

    def twist(self, topic: str, t: float, command: Any) -> None:
        """A ``geometry_msgs/msg/Twist`` of ``(vx, vy, yaw_rate)`` (m/s, rad/s) at ``t`` s."""
        vx, vy, wz = finite_vector("command", command, 3)
        types = self.store.types
        vec = types["geometry_msgs/msg/Vector3"]
        msg = types[TYPES["twist"]](linear=vec(x=vx, y=vy, z=0.0), angular=vec(x=0.0, y=0.0, z=wz))
        self._write(topic, "twist", t, msg)

    def float64(self, topic: str, t: float, value: float) -> None:
        """A ``std_msgs/msg/Float64`` at ``t`` s."""
        self._write(topic, "float64", t, self.store.types[TYPES["float64"]](data=float(value)))

    def string(self, topic: str, t: float, text: str) -> None:
        """A ``std_msgs/msg/String`` at ``t`` s."""
        require(isinstance(text, str), "text", type(text).__name__, "a string")
        self._write(topic, "string", t, self.store.types[TYPES["string"]](data=text))

    def clock(self, t: float, topic: str = "/clock") -> None:
        """A ``rosgraph_msgs/msg/Clock`` of time ``t`` (simulated time), logged at ``t``."""
        types = self.store.types
        sec, nsec = stamp_of(t)
        stamp = types["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec)
        self._write(topic, "clock", t, types[TYPES["clock"]](clock=stamp))

    def close(self) -> None:
        """Finish the file (idempotent)."""
        if self._writer is None:
            return
        writer, self._writer = self._writer, None
        try:
            writer.close()
            shutil.move(str(self._dir / f"{self._dir.name}.mcap"), str(self.path))
        finally:
            shutil.rmtree(self._tmp, ignore_errors=True)


def _mcap_plugin() -> Any:
    from rosbags.rosbag2 import StoragePlugin

    return StoragePlugin.MCAP


@dataclass(frozen=True)
class RecorderTopics(Config):
    """The topics of a :class:`Recorder` (ROS names); ``""`` leaves one out.

    Attributes:
        cloud: The input clouds (PointCloud2, sensor frame).
        command_in: The input commands (Twist).
        command_out: The commands sent (Twist).
        h: The barrier value (Float64).
        status: The status (String, JSON).
    """

    cloud: str = "/pcbf/cloud"
    command_in: str = "/pcbf/cmd_in"
    command_out: str = "/pcbf/cmd_out"
    h: str = "/pcbf/h"
    status: str = "/pcbf/status"

    def __post_init__(self) -> None:
        super().__post_init__()
        for name in ("cloud", "command_in", "command_out", "h", "status"):
            topic = getattr(self, name)
            require(
                topic == "" or (isinstance(topic, str) and topic.startswith("/")),
                f"RecorderTopics.{name}",
                topic,
                "a ROS topic name such as '/pcbf/h', or '' to leave it out",
            )


class Recorder:
    """Logs every :meth:`FilterCore.step <pcbf_gym.deploy.core.FilterCore.step>` to MCAP.

    Args:
        path: The ``.mcap`` file to create.
        topics: The topics (defaults: :class:`RecorderTopics`).
        clouds: Log the input clouds too.
        overwrite: Replace an existing file.
    """

    def __init__(
        self,
        path: str | Path,
        *,
        topics: RecorderTopics | None = None,
        clouds: bool = True,
        overwrite: bool = False,
    ) -> None:
        self.topics = topics if topics is not None else RecorderTopics()
        require(isinstance(self.topics, RecorderTopics), "topics", topics, "a RecorderTopics")
        self.clouds = bool(clouds)
        self.writer = McapWriter(path, overwrite=overwrite)

    @property
    def path(self) -> Path:
        """The ``.mcap`` file."""
        return self.writer.path

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def step(
        self,
        now: float,
        command_out: Any,
        status: CoreStatus,
        *,
        cloud: Any = None,
        stamp: float | None = None,
        frame: str = "",
        command_in: Any = None,
    ) -> None:
        """Log one step.

        Args:
            now: The node's clock, s (the log time).
            command_out: The command the step returned, ``(3,)``.
            status: The step's status.
            cloud: The step's new cloud, ``(N, 3)`` sensor frame, or None.
            stamp: That cloud's stamp, s (None: ``now``).
            frame: That cloud's frame id.
            command_in: The step's new input command, ``(3,)``, or None (a non-finite
                one is logged in the status only: a Twist cannot say it was bad).

        Raises:
            TypeError: If ``status`` is not a :class:`~pcbf_gym.deploy.core.CoreStatus`.
        """
        if not isinstance(status, CoreStatus):
            raise TypeError(f"status must be a CoreStatus, got {type(status).__name__}")
        top, w = self.topics, self.writer
        if cloud is not None and self.clouds and top.cloud:
            w.cloud(top.cloud, now, cloud, stamp=now if stamp is None else stamp, frame=frame)
        u_in = None if command_in is None else np.asarray(command_in, np.float64).ravel()
        if u_in is not None and top.command_in and u_in.shape == (3,) and np.isfinite(u_in).all():
            w.twist(top.command_in, now, u_in)
        u = np.asarray(command_out, np.float64).ravel()
        if top.command_out:
            w.twist(top.command_out, now, u)
        if top.h and math.isfinite(status.h):
            w.float64(top.h, now, status.h)
        if top.status:
            report = {**status.to_dict(), "command": u.tolist(), "time": now}
            w.string(top.status, now, json.dumps(report))

    def close(self) -> None:
        """Finish the file."""
        self.writer.close()
