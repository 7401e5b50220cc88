"""Direct CDR encoding/decoding of the two message types on the lock-step hot path.

rclpy's conversion of ``nav_msgs/Odometry`` to and from Python objects (two 36-element
covariance arrays, nested messages) costs more CPU than the DDS delivery itself. The nodes
therefore subscribe with ``raw=True`` and publish serialized bytes, reading and writing only
the fields they use at their CDR offsets (XCDR1 little endian, the encoding rmw_fastrtps uses;
primitives aligned to their size relative to the end of the 4-byte encapsulation header).
The bytes are exactly what ``rclpy.serialization.serialize_message`` produces (tested).
"""
from __future__ import annotations

import math
import struct

_HEAD = 4                      # encapsulation header: 00 01 00 00 (CDR, little endian)
_STAMP = struct.Struct('<iI')
_U32 = struct.Struct('<I')
_F64x3 = struct.Struct('<3d')
_F64x2 = struct.Struct('<2d')
NS = 1_000_000_000


def _align(offset: int, size: int) -> int:
    """Align a data offset (absolute buffer offset) for a primitive of ``size`` bytes."""
    rel = offset - _HEAD
    return offset + (-rel % size)


def _string_end(data: bytes | bytearray, offset: int) -> int:
    """Offset just past the CDR string starting at (aligned) ``offset``."""
    offset = _align(offset, 4)
    (length,) = _U32.unpack_from(data, offset)
    end = offset + 4 + length
    if length == 0 or end > len(data):
        raise ValueError('malformed CDR string')
    return end


def _string_bytes(text: str) -> bytes:
    raw = text.encode('utf-8') + b'\0'
    return _U32.pack(len(raw)) + raw


def _pad_to(buf: bytearray, size: int) -> None:
    buf.extend(b'\0' * (_align(len(buf), size) - len(buf)))


def stamp_ns(data: bytes | bytearray) -> int:
    """Header stamp [ns] of a message whose first field is a std_msgs/Header."""
    sec, nanosec = _STAMP.unpack_from(data, _HEAD)
    return sec * NS + nanosec


class OdometryCodec:
    """Odometry with fixed frame ids: encode (stamp, x, y, qz, qw, u, v, r), decode any."""

    SIZE_AFTER_STRINGS = 8 * (3 + 4 + 36 + 6 + 36)

    def __init__(self, frame_id: str, child_frame_id: str) -> None:
        buf = bytearray(b'\0\x01\0\0') + _STAMP.pack(0, 0) + _string_bytes(frame_id)
        _pad_to(buf, 4)
        buf += _string_bytes(child_frame_id)
        _pad_to(buf, 8)
        self._pose = len(buf)
        buf += b'\0' * self.SIZE_AFTER_STRINGS
        struct.pack_into('<d', buf, self._pose + 8 * 6, 1.0)      # orientation.w = 1
        self._template = bytes(buf)
        self._twist = self._pose + 8 * (3 + 4 + 36)

    def encode(self, stamp: int, x: float, y: float, qz: float, qw: float, u: float,
               v: float, r: float) -> bytes:
        buf = bytearray(self._template)
        sec, nanosec = divmod(int(stamp), NS)
        _STAMP.pack_into(buf, _HEAD, sec, nanosec)
        _F64x2.pack_into(buf, self._pose, x, y)
        _F64x2.pack_into(buf, self._pose + 8 * 5, qz, qw)
        _F64x2.pack_into(buf, self._twist, u, v)
        struct.pack_into('<d', buf, self._twist + 8 * 5, r)
        return bytes(buf)

    @staticmethod
    def decode(data: bytes | bytearray) -> tuple[int, tuple[float, ...], tuple[float, ...]]:
        """(stamp_ns, (x, y, z, qx, qy, qz, qw), (u, v, w, p, q, r)) of any Odometry."""
        if len(data) < _HEAD + 8:
            raise ValueError('truncated Odometry')
        end = _string_end(data, _HEAD + 8)               # header.frame_id
        end = _string_end(data, end)                      # child_frame_id
        pose = _align(end, 8)
        twist = pose + 8 * (3 + 4 + 36)
        if twist + 8 * (6 + 36) > len(data):
            raise ValueError('truncated Odometry')
        p = struct.unpack_from('<7d', data, pose)
        t = struct.unpack_from('<6d', data, twist)
        return stamp_ns(data), p, t


class WrenchCodec:
    """WrenchStamped with a fixed frame id: encode (stamp, fx, fy, tz), decode any."""

    def __init__(self, frame_id: str) -> None:
        buf = bytearray(b'\0\x01\0\0') + _STAMP.pack(0, 0) + _string_bytes(frame_id)
        _pad_to(buf, 8)
        self._wrench = len(buf)
        buf += b'\0' * (8 * 6)
        self._template = bytes(buf)

    def encode(self, stamp: int, fx: float, fy: float, tz: float) -> bytes:
        buf = bytearray(self._template)
        sec, nanosec = divmod(int(stamp), NS)
        _STAMP.pack_into(buf, _HEAD, sec, nanosec)
        _F64x2.pack_into(buf, self._wrench, fx, fy)
        struct.pack_into('<d', buf, self._wrench + 8 * 5, tz)
        return bytes(buf)

    @staticmethod
    def decode(data: bytes | bytearray) -> tuple[int, tuple[float, ...], tuple[float, ...]]:
        """(stamp_ns, (fx, fy, fz), (tx, ty, tz)) of any WrenchStamped."""
        if len(data) < _HEAD + 8:
            raise ValueError('truncated WrenchStamped')
        wrench = _align(_string_end(data, _HEAD + 8), 8)
        if wrench + 48 > len(data):
            raise ValueError('truncated WrenchStamped')
        return stamp_ns(data), _F64x3.unpack_from(data, wrench), \
            _F64x3.unpack_from(data, wrench + 24)


def first_non_finite(names: tuple[str, ...], values: tuple[float, ...]) -> str | None:
    """Name of the first non-finite value, or None."""
    for name, value in zip(names, values):
        if not math.isfinite(value):
            return name
    return None
