"""The recorder's bundle: several serialized messages of a run in one DDS message (ROS-free).

A ``vessel_nodes --bundle`` process (one that does not host the recorder) hands the recorder
the messages its nodes publish in batches on :data:`~vessel_formation.wire.names.BUNDLE_TOPIC`
(``std_msgs/msg/UInt8MultiArray``) instead of one DDS write per message and reader; every
topic is still published on DDS as well (docs/node_graph.md, "The recorder's bundles").

Framing: the message's ``layout`` is empty (no ``dim``, ``data_offset`` 0) and its ``data``
is a sequence of records, each

====== ================ ================================================================
bytes  field            meaning
====== ================ ================================================================
2      topic id         uint16, little endian: the topic's index in the run's topic list
4      length           uint32, little endian: the bytes that follow
length message          the serialized message (CDR, encapsulation header included),
                        the very bytes published on that topic
====== ================ ================================================================

in publish order. The topic list (:func:`topic_ids`) is every stream of the run in the
recorder's order (each engine's outputs, vessel by vessel), which every node computes from
the same scenario (the start barrier's digest checks that they read the same one).
"""
from __future__ import annotations

import struct
from collections.abc import Iterable

#: one record's header: topic id, length
RECORD = struct.Struct('<HI')
#: the outer message's fields before ``data``: CDR little-endian encapsulation header,
#: ``layout.dim`` length 0, ``layout.data_offset`` 0; then ``data``'s length (uint32)
_EMPTY_LAYOUT = b'\x00\x01\x00\x00' + b'\x00' * 8
_U32 = struct.Struct('<I')
#: header of a serialized record: its CDR encapsulation and a std_msgs/Header stamp
MIN_MESSAGE = 12


class BundleError(ValueError):
    """A bundle whose framing cannot be read: ``reason`` says why."""


def topic_ids(topics: Iterable[str]) -> dict[str, int]:
    """Topic -> id of the run's topic list (its order)."""
    return {name: i for i, name in enumerate(topics)}


def pack(records: Iterable[bytes], size: int) -> bytes:
    """The serialized ``UInt8MultiArray`` whose ``data`` is the joined ``records`` (each a
    :data:`RECORD` header and its message, :func:`record_head`), ``size`` bytes in all."""
    return _EMPTY_LAYOUT + _U32.pack(size) + b''.join(records)


def record_head(topic_id: int, message: bytes) -> bytes:
    """The header of ``message``'s record."""
    return RECORD.pack(topic_id, len(message))


def unpack(bundle: bytes) -> list[tuple[int, bytes]]:
    """(topic id, message) of every record of a serialized bundle, in order.

    Raises :class:`BundleError` where the framing is broken: another encapsulation than CDR
    little endian, a layout, a ``data`` length past the end of the message, a record header
    or message cut short. A bundle is taken whole or not at all."""
    if len(bundle) < len(_EMPTY_LAYOUT) + 4:
        raise BundleError(f'shorter than a bundle header ({len(bundle)} bytes)')
    if bundle[:len(_EMPTY_LAYOUT)] != _EMPTY_LAYOUT:
        raise BundleError('not a CDR little-endian UInt8MultiArray with an empty layout '
                          f'(starts {bundle[:len(_EMPTY_LAYOUT)].hex()})')
    (size,) = _U32.unpack_from(bundle, len(_EMPTY_LAYOUT))
    data = memoryview(bundle)[len(_EMPTY_LAYOUT) + 4:]
    if size > len(data):
        raise BundleError(f'data length {size} past the end ({len(data)} bytes follow)')
    out = []
    i = 0
    while i < size:
        if size - i < RECORD.size:
            raise BundleError(f'record header cut short at byte {i} of {size}')
        topic_id, length = RECORD.unpack_from(data, i)
        i += RECORD.size
        if length > size - i:
            raise BundleError(f'record of topic id {topic_id} cut short: length {length}, '
                              f'{size - i} bytes left')
        out.append((topic_id, bytes(data[i:i + length])))
        i += length
    return out
