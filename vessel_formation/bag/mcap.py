"""MCAP records: one iterator every reader walks with, and the storage writer of a bag.

The record formats are the ``mcap`` library's (:mod:`mcap.records`, serialised with its
``RecordBuilder``); this module adds what it lacks for rosbag2 bags:

* :func:`iter_records`, the walk over a region of records (the file's data and summary
  sections, a chunk's records) shared by the reader's fast path and by repair, which must
  also see a record cut short by a killed writer;
* :class:`McapWriter`, the storage file of a bag: chunks closed by size *and* by log time (a
  live recorder that is killed loses at most one chunk span of messages), every chunk with its
  CRC-32, the rosbag2 channel metadata, and the ``rosbag2`` metadata record rosbag2 writers
  add at close. The message record inside a chunk is packed in one ``struct`` call: the
  ``mcap`` library's ``Writer.add_message`` cost 9.0 us per message here against 1.4 us for
  the packed record (200,000 messages of 744 bytes, CPU time, 2026-12-18), and a run bag holds
  a few hundred thousand messages. Everything else goes through the library's records.
"""
from __future__ import annotations

import struct
import zlib
from collections import defaultdict
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import BinaryIO, NamedTuple

from mcap.data_stream import RecordBuilder
from mcap.records import (
    Channel,
    Chunk,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    MessageIndex,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)

MAGIC = b'\x89MCAP0\r\n'
RECORD = struct.Struct('<BQ')                 # opcode, body length
CHUNK_HEAD = struct.Struct('<QQQII')          # start, end, uncompressed size, crc, len(compr.)
U64 = struct.Struct('<Q')
OP_HEADER, OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE = 0x01, 0x02, 0x03, 0x04, 0x05
OP_CHUNK, OP_MESSAGE_INDEX, OP_CHUNK_INDEX = 0x06, 0x07, 0x08
OP_STATISTICS, OP_METADATA, OP_METADATA_INDEX, OP_DATA_END = 0x0B, 0x0C, 0x0D, 0x0F
OPCODES = {0x01: 'header', 0x02: 'footer', 0x03: 'schema', 0x04: 'channel', 0x05: 'message',
           0x06: 'chunk', 0x07: 'message index', 0x08: 'chunk index', 0x09: 'attachment',
           0x0A: 'attachment index', 0x0B: 'statistics', 0x0C: 'metadata',
           0x0D: 'metadata index', 0x0E: 'summary offset', 0x0F: 'data end'}
#: a message record: opcode, length, channel, sequence, log time, publish time; then the data
MESSAGE_RECORD = struct.Struct('<BQHIQQ')
MESSAGE_HEAD = MESSAGE_RECORD.size - RECORD.size       # 22 bytes of body before the data
#: rosbags' chunk size, kept [bytes of records]
CHUNK_BYTES = 2**20


class Record(NamedTuple):
    """One record of a region: ``op`` and the byte offsets of its start, body and end.

    ``op`` is None for a record header cut short (fewer than 9 bytes left); ``end`` beyond
    the region's end means the record is cut short."""

    op: int | None
    pos: int
    body: int
    end: int

    @property
    def name(self) -> str:
        return 'record header' if self.op is None else OPCODES.get(self.op,
                                                                   f'opcode 0x{self.op:02x}')


def iter_records(view: bytes | memoryview, pos: int, end: int) -> Iterator[Record]:
    """The records of ``view[pos:end]`` in order. The last one may be cut short (``op`` None,
    or ``end`` past the region): iteration stops after it."""
    while pos < end:
        if pos + RECORD.size > end:
            yield Record(None, pos, pos, end)
            return
        op, length = RECORD.unpack_from(view, pos)
        rec = Record(op, pos, pos + RECORD.size, pos + RECORD.size + length)
        yield rec
        if rec.end > end:
            return
        pos = rec.end


def chunk_records(view: bytes | memoryview, rec: Record) -> tuple[int, int, int, int]:
    """(records start, records end, stored CRC, compressed length) of an uncompressed chunk
    record's body (the end may lie beyond the record if it is malformed or cut short)."""
    *_, crc, clen = CHUNK_HEAD.unpack_from(view, rec.body)
    start = rec.body + CHUNK_HEAD.size + U64.size
    (rlen,) = U64.unpack_from(view, rec.body + CHUNK_HEAD.size)
    return start, start + rlen, crc, clen


class McapWriter:
    """The MCAP storage file of one bag, written as rosbag2 reads it (profile ``ros2``).

    A chunk closes when its records exceed ``chunk_bytes`` or before a message whose log time
    is ``chunk_span_ns`` or more past the newest log time written when the chunk began (a
    straggler of a trailing topic opening a chunk does not shorten it; None: size only);
    each closed chunk is flushed to the file, so a killed writer leaves every closed chunk
    readable (:func:`vessel_formation.bag.repair_bag`). ``counts`` (messages per channel) and
    :meth:`span` are what the bag's metadata.yaml reports.
    """

    def __init__(self, path: Path, *, library: str, chunk_bytes: int = CHUNK_BYTES,
                 chunk_span_ns: int | None = None) -> None:
        self.path = path
        self._out: BinaryIO = path.open('xb')
        self.chunk_bytes = chunk_bytes
        self.chunk_span_ns = chunk_span_ns
        self._schemas: list[Schema] = []
        self._channels: list[Channel] = []
        self._chunk_indexes: list[ChunkIndex] = []
        #: messages per channel written so far
        self.counts: dict[int, int] = {}
        #: messages per channel in the chunks written to the file so far
        self.flushed: dict[int, int] = {}
        self._start = 2**63 - 1
        self._end = 0
        self._new_chunk()
        head = RecordBuilder()
        Header(profile='ros2', library=library).write(head)
        self._out.write(MAGIC + head.end())

    def _new_chunk(self) -> None:
        self._records = bytearray()
        self._index: defaultdict[int, list[tuple[int, int]]] = defaultdict(list)
        self._chunk_start = 2**63 - 1
        self._chunk_end = 0
        self._chunk_first = 0

    def add_schema(self, name: str, encoding: str, data: str) -> int:
        """Register a schema (in the current chunk and the summary); returns its id."""
        schema = Schema(id=len(self._schemas) + 1, name=name, encoding=encoding,
                        data=data.encode())
        self._schemas.append(schema)
        self._append(schema)
        return schema.id

    def add_channel(self, topic: str, schema_id: int, message_encoding: str,
                    metadata: Mapping[str, str]) -> int:
        """Register a channel; returns its id (1, 2, ... in order)."""
        channel = Channel(id=len(self._channels) + 1, topic=topic,
                          message_encoding=message_encoding, schema_id=schema_id,
                          metadata=dict(metadata))
        self._channels.append(channel)
        self.counts[channel.id] = 0
        self.flushed[channel.id] = 0
        self._append(channel)
        return channel.id

    def _append(self, record: Schema | Channel) -> None:
        builder = RecordBuilder()
        record.write(builder)
        self._records += builder.end()

    def write(self, channel_id: int, log_time: int, data: bytes | memoryview) -> None:
        """One message; publish time = log time (as rosbag2 and rosbags write them)."""
        if (self.chunk_span_ns is not None and self._index
                and log_time - self._chunk_first >= self.chunk_span_ns):
            self.close_chunk()
        records = self._records
        if not self._index:       # the span counts from the newest log time at the chunk's start
            self._chunk_first = max(log_time, self._end, self._chunk_end)
        self._index[channel_id].append((log_time, len(records)))
        size = data.nbytes if isinstance(data, memoryview) else len(data)
        records += MESSAGE_RECORD.pack(OP_MESSAGE, MESSAGE_HEAD + size, channel_id, 0,
                                       log_time, log_time)
        records += data
        self.counts[channel_id] += 1
        if log_time < self._chunk_start:
            self._chunk_start = log_time
        if log_time > self._chunk_end:
            self._chunk_end = log_time
        if len(records) > self.chunk_bytes:
            self.close_chunk()

    def close_chunk(self) -> None:
        """Write the pending chunk (if it holds anything), its message indexes, and flush."""
        if not self._records:
            return
        out, records = self._out, bytes(self._records)
        start, end = (self._chunk_start, self._chunk_end) if self._index else (0, 0)
        builder = RecordBuilder()
        Chunk(message_start_time=start, message_end_time=end, uncompressed_size=len(records),
              uncompressed_crc=zlib.crc32(records), compression='', data=records).write(builder)
        chunk_pos = out.tell()
        out.write(builder.end())
        index_pos = out.tell()
        offsets = {}
        for cid, entries in self._index.items():
            offsets[cid] = out.tell()
            builder = RecordBuilder()
            MessageIndex(channel_id=cid, records=entries).write(builder)
            out.write(builder.end())
            self.flushed[cid] += len(entries)
        self._chunk_indexes.append(ChunkIndex(
            message_start_time=start, message_end_time=end, chunk_start_offset=chunk_pos,
            chunk_length=index_pos - chunk_pos, message_index_offsets=offsets,
            message_index_length=out.tell() - index_pos, compression='',
            compressed_size=len(records), uncompressed_size=len(records)))
        if self._index:
            self._start = min(self._start, start)
            self._end = max(self._end, end)
        out.flush()
        self._new_chunk()

    def span(self) -> tuple[int, int]:
        """(first, last) log time written [ns], the pending chunk included; (2**63 - 1, 0)
        before any message."""
        return min(self._start, self._chunk_start), max(self._end, self._chunk_end)

    def finish(self, rosbag2_metadata: str) -> None:
        """Close the last chunk; write the ``rosbag2`` metadata record, the summary (schemas,
        channels, chunk indexes, metadata index, statistics, summary offsets) and the footer.
        """
        self.close_chunk()
        out = self._out
        metadata_pos = out.tell()
        builder = RecordBuilder()
        Metadata(name='rosbag2', metadata={'serialized_metadata': rosbag2_metadata}).write(
            builder)
        out.write(builder.end())
        metadata_len = out.tell() - metadata_pos
        builder = RecordBuilder()
        DataEnd(data_section_crc=0).write(builder)
        out.write(builder.end())
        summary_pos = out.tell()
        groups: list[tuple[int, int, int]] = []       # (opcode, start, length)

        def group(op: int, records: list) -> None:
            if not records:
                return
            start = out.tell()
            builder = RecordBuilder()
            for r in records:
                r.write(builder)
            out.write(builder.end())
            groups.append((op, start, out.tell() - start))

        group(OP_SCHEMA, self._schemas)
        group(OP_CHANNEL, self._channels)
        group(OP_CHUNK_INDEX, self._chunk_indexes)
        group(OP_METADATA_INDEX, [MetadataIndex(offset=metadata_pos, length=metadata_len,
                                                name='rosbag2')])
        count = sum(self.counts.values())
        group(OP_STATISTICS, [Statistics(
            message_count=count, schema_count=len(self._schemas),
            channel_count=len(self._channels), attachment_count=0, metadata_count=1,
            chunk_count=len(self._chunk_indexes),
            message_start_time=self._start if count else 0, message_end_time=self._end,
            channel_message_counts=dict(sorted(self.counts.items())))])
        offsets_pos = out.tell()
        builder = RecordBuilder()
        for op, start, length in groups:
            SummaryOffset(group_opcode=op, group_start=start, group_length=length).write(
                builder)
        out.write(builder.end())
        builder = RecordBuilder()
        Footer(summary_start=summary_pos, summary_offset_start=offsets_pos,
               summary_crc=0).write(builder)
        out.write(builder.end() + MAGIC)
        out.close()

    def abort(self) -> None:
        """Close the file as it is (no summary, no footer)."""
        self._out.close()
