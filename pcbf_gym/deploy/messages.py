"""The DDS types the node speaks: ROS 2 messages and the Unitree sport API's request.

A ROS 2 node on ``rmw_cyclonedds_cpp`` publishes ``pkg/msg/Name`` as the DDS type
``pkg::msg::dds_::Name_`` on the topic ``rt/<topic>``, in plain (XCDR1) CDR; the Go2's
firmware speaks the same way. The structs below declare those types field for field (in
the order of the ``.msg`` files), so a pure-Python CycloneDDS participant interoperates
with both. ``uint8[]`` fields are declared ``sequence<uint8>`` (the type object that
discovery compares with the peers') but read and written as ``bytes`` (the same wire form,
a length and the bytes, without a Python int per byte: :func:`_bytes_field`).

Defined here: ``builtin_interfaces/Time``, ``std_msgs/Header``, ``std_msgs/String``,
``sensor_msgs/PointField``, ``sensor_msgs/PointCloud2``, ``geometry_msgs/Vector3``,
``geometry_msgs/Twist``, ``geometry_msgs/TwistStamped``, and ``unitree_api/Request`` with
its header (identity: request id and ``api_id``; lease; policy: priority, noreply).

Needs the ``deploy`` extra (Cyclone DDS's Python binding).
"""

# No ``from __future__ import annotations``: CycloneDDS reads the fields' annotations as
# objects, and cannot resolve them as strings.
import itertools
import json
import math
import time
from dataclasses import dataclass, field
from typing import Any

from pcbf_gym.deploy.pointcloud2 import CloudBuffer
from pcbf_gym.utils.optional import missing_extra

try:
    from cyclonedds.idl import IdlStruct
    from cyclonedds.idl import types as t
    from cyclonedds.idl._machinery import BytesMachine
except ImportError as err:  # pragma: no cover - the deploy extra is missing
    raise missing_extra(err, extra="deploy", user="pcbf_gym.deploy.messages") from err

__all__ = [
    "SPORT_MOVE",
    "SPORT_STOP_MOVE",
    "Header_",
    "PointCloud2_",
    "PointField_",
    "RequestHeader_",
    "RequestIdentity_",
    "RequestLease_",
    "RequestPolicy_",
    "Request_",
    "String_",
    "Time_",
    "TwistStamped_",
    "Twist_",
    "Vector3_",
    "cloud_message",
    "seconds",
    "sport_request",
    "time_of",
    "twist_command",
    "twist_message",
]

#: The Go2 sport API's ``api_id`` of Move (velocity ``{"x": vx, "y": vy, "z": wz}``).
SPORT_MOVE = 1008
#: ... and of StopMove (no parameter).
SPORT_STOP_MOVE = 1003


@dataclass
class Time_(IdlStruct, typename="builtin_interfaces::msg::dds_::Time_"):
    """``builtin_interfaces/Time``: ``sec`` s and ``nanosec`` ns since the epoch."""

    sec: t.int32 = 0
    nanosec: t.uint32 = 0


@dataclass
class Header_(IdlStruct, typename="std_msgs::msg::dds_::Header_"):
    """``std_msgs/Header``: the stamp and the frame of the data."""

    stamp: Time_ = field(default_factory=Time_)
    frame_id: str = ""


@dataclass
class String_(IdlStruct, typename="std_msgs::msg::dds_::String_"):
    """``std_msgs/String`` (the node's status, as JSON)."""

    data: str = ""


@dataclass
class PointField_(IdlStruct, typename="sensor_msgs::msg::dds_::PointField_"):
    """``sensor_msgs/PointField``."""

    name: str = ""
    offset: t.uint32 = 0
    datatype: t.uint8 = 0
    count: t.uint32 = 0


@dataclass
class PointCloud2_(IdlStruct, typename="sensor_msgs::msg::dds_::PointCloud2_"):
    """``sensor_msgs/PointCloud2``; ``data`` is ``row_step * height`` bytes."""

    header: Header_ = field(default_factory=Header_)
    height: t.uint32 = 0
    width: t.uint32 = 0
    fields: t.sequence[PointField_] = field(default_factory=list)
    is_bigendian: bool = False
    point_step: t.uint32 = 0
    row_step: t.uint32 = 0
    data: t.sequence[t.uint8] = b""
    is_dense: bool = False


@dataclass
class Vector3_(IdlStruct, typename="geometry_msgs::msg::dds_::Vector3_"):
    """``geometry_msgs/Vector3``."""

    x: t.float64 = 0.0
    y: t.float64 = 0.0
    z: t.float64 = 0.0


@dataclass
class Twist_(IdlStruct, typename="geometry_msgs::msg::dds_::Twist_"):
    """``geometry_msgs/Twist``: linear m/s, angular rad/s."""

    linear: Vector3_ = field(default_factory=Vector3_)
    angular: Vector3_ = field(default_factory=Vector3_)


@dataclass
class TwistStamped_(IdlStruct, typename="geometry_msgs::msg::dds_::TwistStamped_"):
    """``geometry_msgs/TwistStamped``."""

    header: Header_ = field(default_factory=Header_)
    twist: Twist_ = field(default_factory=Twist_)


@dataclass
class RequestIdentity_(IdlStruct, typename="unitree_api::msg::dds_::RequestIdentity_"):
    """``unitree_api/RequestIdentity``: the request's id and the API call's ``api_id``."""

    id: t.int64 = 0
    api_id: t.int64 = 0


@dataclass
class RequestLease_(IdlStruct, typename="unitree_api::msg::dds_::RequestLease_"):
    """``unitree_api/RequestLease``."""

    id: t.int64 = 0


@dataclass
class RequestPolicy_(IdlStruct, typename="unitree_api::msg::dds_::RequestPolicy_"):
    """``unitree_api/RequestPolicy``."""

    priority: t.int32 = 0
    noreply: bool = False


@dataclass
class RequestHeader_(IdlStruct, typename="unitree_api::msg::dds_::RequestHeader_"):
    """``unitree_api/RequestHeader``."""

    identity: RequestIdentity_ = field(default_factory=RequestIdentity_)
    lease: RequestLease_ = field(default_factory=RequestLease_)
    policy: RequestPolicy_ = field(default_factory=RequestPolicy_)


@dataclass
class Request_(IdlStruct, typename="unitree_api::msg::dds_::Request_"):
    """``unitree_api/Request``: one sport-API call (``parameter`` is JSON)."""

    header: RequestHeader_ = field(default_factory=RequestHeader_)
    parameter: str = ""
    binary: t.sequence[t.uint8] = b""


def _bytes_field(cls: type, name: str) -> None:
    """Serialise ``cls.<name>``, a ``sequence<uint8>``, from and to ``bytes``.

    CycloneDDS's Python binding reads a ``sequence<uint8>`` into a list of ints (a
    20,000-point cloud is 320,000 of them); its ``bytes`` codec writes the same CDR (a
    uint32 length, then the bytes) but has no XTypes type object, so the field keeps its
    declared type and only its codec is swapped, in both CDR versions. The wire bytes are
    tested against an independent CDR serializer (rosbags).
    """
    idl = cls.__idl__
    idl.populate()
    for machine in (idl.v1_machine, idl.v2_machine):
        machine.members_machines[name] = BytesMachine()


_bytes_field(PointCloud2_, "data")
_bytes_field(Request_, "binary")


# ---------------------------------------------------------------------- conversions
def time_of(stamp: float) -> Time_:
    """``Time_`` of ``stamp`` s (rounded to the nanosecond; negative floors the seconds)."""
    ns = round(stamp * 1e9)
    return Time_(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def seconds(stamp: Any) -> float:
    """S of a ``Time_``-like ``stamp`` (``sec``, ``nanosec``)."""
    return stamp.sec + stamp.nanosec * 1e-9


def cloud_message(buffer: CloudBuffer, frame_id: str, stamp: float) -> PointCloud2_:
    """A ``PointCloud2_`` of an encoded buffer (:func:`~pcbf_gym.deploy.pointcloud2.encode_xyz`)."""
    fields = [PointField_(f.name, f.offset, f.datatype, f.count) for f in buffer.fields]
    return PointCloud2_(Header_(time_of(stamp), frame_id), buffer.height, buffer.width, fields,
                        buffer.is_bigendian, buffer.point_step, buffer.row_step,
                        bytes(buffer.data), buffer.is_dense)  # fmt: skip


def twist_message(u: Any, *, stamped: bool = False, frame_id: str = "", stamp: float = 0.0) -> Any:
    """``Twist_`` (or ``TwistStamped_``) of ``u = (vx, vy, wz)``, m/s and rad/s."""
    vx, vy, wz = (float(v) for v in u)
    twist = Twist_(Vector3_(vx, vy, 0.0), Vector3_(0.0, 0.0, wz))
    return TwistStamped_(Header_(time_of(stamp), frame_id), twist) if stamped else twist


def twist_command(msg: Any) -> tuple[float, float, float]:
    """``(vx, vy, wz)`` of a ``Twist_`` or ``TwistStamped_`` (the planar part)."""
    twist = getattr(msg, "twist", msg)
    return (twist.linear.x, twist.linear.y, twist.angular.z)


_REQUEST_IDS = itertools.count(time.time_ns())


def sport_request(u: Any) -> Request_:
    """The Go2 sport API request for ``u = (vx, vy, wz)``.

    ``Move`` (api_id 1008, parameter ``{"x": vx, "y": vy, "z": wz}``), except for an
    all-zero or non-finite command: ``StopMove`` (1003), since some bridges drop a zero
    Move and a stop must always arrive as one.
    """
    vx, vy, wz = (float(v) for v in u)
    finite = all(math.isfinite(v) for v in (vx, vy, wz))
    if finite and (vx, vy, wz) != (0.0, 0.0, 0.0):
        api_id, parameter = SPORT_MOVE, json.dumps({"x": vx, "y": vy, "z": wz})
    else:
        api_id, parameter = SPORT_STOP_MOVE, ""
    identity = RequestIdentity_(id=next(_REQUEST_IDS), api_id=api_id)
    return Request_(RequestHeader_(identity=identity), parameter, b"")
