"""``sensor_msgs/PointCloud2`` buffers to ``(N, 3)`` points and back, with no ROS install.

A PointCloud2 is a ``height x width`` grid of points, each ``point_step`` bytes, rows
``row_step`` bytes apart, with named fields at byte offsets (``PointField``). This module
reads the ``x``, ``y`` and ``z`` fields of any such layout (extra fields such as
``intensity``, ``ring`` or ``time`` are skipped; padding between rows is allowed) and
writes the dense ``x, y, z`` float32 layout used by the tests' publishers.

A message is read duck-typed: anything with the attributes ``fields`` (each with
``name``, ``offset``, ``datatype``, ``count``), ``data`` (bytes-like or a sequence of
ints), ``point_step``, ``row_step``, ``width``, ``height`` and ``is_bigendian`` works: the
node's CycloneDDS type (:mod:`pcbf_gym.deploy.messages`), a ``rosbags`` message, or a
:class:`CloudBuffer`.

Every inconsistency raises :class:`CloudError` (a ``ValueError``) naming it. Non-finite
points are returned as they are: what to do with them is the caller's decision
(:class:`~pcbf_gym.deploy.core.FilterCore` rejects or drops them, per its config).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from pcbf_gym.utils import checks

__all__ = [
    "DATATYPES",
    "FLOAT32",
    "FLOAT64",
    "CloudBuffer",
    "CloudError",
    "Field",
    "decode_xyz",
    "encode_xyz",
]

#: ``sensor_msgs/PointField`` datatype codes and their element sizes, bytes.
DATATYPES: dict[int, int] = {1: 1, 2: 1, 3: 2, 4: 2, 5: 4, 6: 4, 7: 4, 8: 8}
#: The codes of the float fields that may hold coordinates.
FLOAT32, FLOAT64 = 7, 8
#: Default cap on ``width * height``: a larger cloud is rejected before it is read.
MAX_POINTS = 1_000_000
_XYZ = ("x", "y", "z")


class CloudError(ValueError):
    """A PointCloud2 that cannot be read as ``x, y, z`` points; the message names why."""


@dataclass(frozen=True)
class Field:
    """One ``sensor_msgs/PointField``: a named value at a byte offset of each point.

    Attributes:
        name: Field name (``"x"``, ``"intensity"``, ...).
        offset: Byte offset from the start of the point.
        datatype: A :data:`DATATYPES` code (7: FLOAT32, 8: FLOAT64).
        count: Elements of the field (1 for a scalar).
    """

    name: str
    offset: int
    datatype: int
    count: int = 1


@dataclass(frozen=True)
class CloudBuffer:
    """The wire layout of a PointCloud2 without its header (what :func:`encode_xyz` makes).

    Attributes:
        fields: The point's fields.
        data: ``row_step * height`` bytes.
        point_step: Bytes per point.
        row_step: Bytes per row.
        width: Points per row.
        height: Rows (1 for an unorganised cloud).
        is_bigendian: Byte order of ``data``.
        is_dense: True when no point is NaN/inf.
    """

    fields: tuple[Field, ...]
    data: bytes
    point_step: int
    row_step: int
    width: int
    height: int
    is_bigendian: bool = False
    is_dense: bool = True


def _int_attr(msg: Any, name: str) -> int:
    value = getattr(msg, name, None)
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        raise CloudError(f"PointCloud2.{name} must be an integer, got {value!r}")
    if value < 0:
        raise CloudError(f"PointCloud2.{name} must be >= 0, got {value}")
    return int(value)


def _xyz_fields(fields: Any) -> list[tuple[int, int]]:
    """``(offset, datatype)`` of the x, y, z fields; raises on a missing or bad one."""
    if fields is None:
        raise CloudError("PointCloud2 has no fields")
    by_name: dict[str, Any] = {}
    for f in fields:
        name = getattr(f, "name", None)
        if isinstance(name, str):
            by_name.setdefault(name, f)
    missing = [n for n in _XYZ if n not in by_name]
    if missing:
        have = ", ".join(repr(n) for n in by_name) or "none"
        raise CloudError(f"PointCloud2 has no {'/'.join(missing)} field (fields: {have})")
    out = []
    for n in _XYZ:
        f = by_name[n]
        dt, off, count = (getattr(f, a, None) for a in ("datatype", "offset", "count"))
        if dt not in (FLOAT32, FLOAT64):
            raise CloudError(
                f"field {n!r} has unsupported datatype {dt!r} (x, y, z must be FLOAT32 ({FLOAT32})"
                f" or FLOAT64 ({FLOAT64}))"
            )
        if not isinstance(off, (int, np.integer)) or off < 0:
            raise CloudError(f"field {n!r} has a bad offset {off!r}")
        if count != 1:
            raise CloudError(f"field {n!r} has count {count!r}, expected 1")
        out.append((int(off), int(dt)))
    return out


def decode_xyz(msg: Any, *, max_points: int = MAX_POINTS) -> NDArray[np.float32]:
    """The ``x, y, z`` coordinates of a PointCloud2, in its own frame.

    Args:
        msg: A PointCloud2-like object (see the module docstring).
        max_points: The most points accepted (``width * height``), >= 0; a larger cloud
            is rejected without reading it.

    Returns:
        ``(width * height, 3)`` float32 array, m, row-major over the grid; a new array
        (not a view of ``msg.data``). Non-finite points are kept.

    Raises:
        CloudError: On a missing or non-float x/y/z field, a field past ``point_step``,
            overlapping x/y/z, ``row_step < width * point_step``, a data length other
            than ``row_step * height``, or more than ``max_points`` points.
    """
    max_points = checks.integer("max_points", max_points, minimum=0)
    width, height = _int_attr(msg, "width"), _int_attr(msg, "height")
    point_step, row_step = _int_attr(msg, "point_step"), _int_attr(msg, "row_step")
    n = width * height
    if n > max_points:
        raise CloudError(
            f"cloud has {n} points ({width} x {height}), more than max_points={max_points}"
        )
    xyz = _xyz_fields(getattr(msg, "fields", None))
    spans = sorted((off, off + DATATYPES[dt]) for off, dt in xyz)
    for (_, a1), (b0, _) in itertools.pairwise(spans):
        if b0 < a1:
            raise CloudError(f"x, y, z fields overlap (byte ranges {spans})")
    if spans[-1][1] > point_step:
        raise CloudError(
            f"a coordinate field ends at byte {spans[-1][1]}, past point_step={point_step}"
        )
    if row_step < width * point_step:
        raise CloudError(f"row_step={row_step} < width * point_step = {width} * {point_step}")
    data = getattr(msg, "data", None)
    buf = _as_bytes(data)
    if len(buf) != row_step * height:
        raise CloudError(
            f"data has {len(buf)} bytes, expected row_step * height = "
            f"{row_step} * {height} = {row_step * height}"
        )
    if n == 0:
        return np.zeros((0, 3), np.float32)
    order = ">" if bool(getattr(msg, "is_bigendian", False)) else "<"
    raw = np.frombuffer(buf, np.uint8)
    out = np.empty((n, 3), np.float32)
    for k, (off, dt) in enumerate(xyz):
        dtype = np.dtype(f"{order}f{DATATYPES[dt]}")
        # a strided view over the grid: rows row_step apart, points point_step apart
        col = np.ndarray((height, width), dtype, raw, off, (row_step, point_step))
        out[:, k] = col.reshape(-1)
    return out


def _as_bytes(data: Any) -> bytes | memoryview:
    """``data`` as a byte buffer: bytes-like as is, a sequence of ints packed."""
    if isinstance(data, (bytes, bytearray, memoryview)):
        return data
    if isinstance(data, np.ndarray) and data.dtype == np.uint8:
        return memoryview(np.ascontiguousarray(data)).cast("B")
    if isinstance(data, (list, tuple)):
        try:
            return bytes(data)
        except (TypeError, ValueError) as err:
            raise CloudError(f"data must be bytes (0..255 each): {err}") from None
    raise CloudError(f"data must be bytes-like, got {type(data).__name__}")


def encode_xyz(
    points: Any, *, dtype: str = "float32", big_endian: bool = False, extra_bytes: int = 0
) -> CloudBuffer:
    """The dense unorganised PointCloud2 layout of ``(N, 3)`` points (height 1).

    Args:
        points: ``(N, 3)`` x, y, z, m (NaN/inf are written as they are).
        dtype: ``"float32"`` (FLOAT32 fields, the usual) or ``"float64"``.
        big_endian: Write big-endian values (``is_bigendian``).
        extra_bytes: Unused bytes after z in every point (>= 0), as drivers that add
            fields leave; they are zero.

    Returns:
        A :class:`CloudBuffer`: fields ``x, y, z`` at offsets 0, s, 2s (s = 4 or 8),
        ``point_step = 3 s + extra_bytes``, ``row_step = N point_step``.

    Raises:
        ValueError: On points that are not ``(N, 3)`` numbers or a bad ``dtype``.
    """
    checks.one_of("dtype", dtype, ("float32", "float64"))
    extra = checks.integer("extra_bytes", extra_bytes, minimum=0)
    p = np.asarray(points, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"points must have shape (N, 3), got {p.shape}")
    size = 4 if dtype == "float32" else 8
    code = FLOAT32 if size == 4 else FLOAT64
    step = 3 * size + extra
    order = ">" if big_endian else "<"
    rec = np.zeros(
        len(p),
        np.dtype(
            {
                "names": list(_XYZ),
                "formats": [f"{order}f{size}"] * 3,
                "offsets": [0, size, 2 * size],
                "itemsize": step,
            }
        ),
    )
    for k, name in enumerate(_XYZ):
        rec[name] = p[:, k]
    fields = tuple(Field(n, k * size, code, 1) for k, n in enumerate(_XYZ))
    dense = bool(np.isfinite(p).all())
    return CloudBuffer(fields, rec.tobytes(), step, step * len(p), len(p), 1, big_endian, dense)
