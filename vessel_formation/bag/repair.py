"""Recovery of unfinished bags: scan an MCAP file record by record, write what is whole."""
from __future__ import annotations

import os
import re
import struct
from collections.abc import Sequence
from contextlib import suppress
from dataclasses import dataclass, field
from io import BytesIO
from pathlib import Path
from typing import Any

from rosbags.typesys import Stores, get_typestore

from vessel_formation.bag.layout import SCENARIO_KEY, _typestore
from vessel_formation.bag.mcap import (
    CHUNK_HEAD,
    MAGIC,
    MESSAGE_HEAD,
    OP_CHANNEL,
    OP_CHUNK,
    OP_DATA_END,
    OP_FOOTER,
    OP_MESSAGE,
    OP_METADATA,
    OP_SCHEMA,
    U64,
    Record,
    chunk_records,
    iter_records,
)
from vessel_formation.bag.write import BagStreamWriter, _check_target
from vessel_formation.errors import BagError
from vessel_formation.wire.names import (
    SCENARIO_TOPIC,
    STRING,
)

# ---------------------------------------------------------------------------------------------
# Recovery of unfinished bags
#
# A writer that is killed leaves ``<path>.partial-<pid>/<name>/<name>.mcap`` without
# metadata.yaml, and the MCAP file without its summary and footer; its last record (usually a
# chunk or a message index) may be cut short. Chunks are written whole and flushed as they
# close (about 1 MiB, and at least every ``chunk_span_s`` of log time for a live recorder), so
# the file holds every chunk closed before the kill. :func:`scan_mcap` walks such a file with
# :func:`vessel_formation.bag.mcap.iter_records` (the ``mcap`` library parses the records),
# keeps every complete message (also those of a chunk cut short, when it is uncompressed) and
# stops at the first incomplete record; :func:`repair_bag` writes them into a proper bag.

_PARTIAL_RE = re.compile(r'(?P<name>.+)\.partial-\d+')


@dataclass
class McapScan:
    """What :func:`scan_mcap` found in one MCAP file.

    ``messages`` are ``(channel id, log time [ns], CDR bytes)`` in file order, every one of
    them complete. ``schemas`` maps id -> (name, encoding, definition text); ``channels`` id
    -> (topic, schema id, message encoding, metadata). ``rosbag2_metadata`` is the
    metadata.yaml text rosbag2 writers store in the file when they close it (None if never
    written). ``complete`` is True when the footer was reached; ``problems`` say where
    reading stopped or what was skipped, with byte offsets.
    """

    path: Path
    size: int
    schemas: dict[int, tuple[str, str, str]] = field(default_factory=dict)
    channels: dict[int, tuple[str, int, str, dict[str, str]]] = field(default_factory=dict)
    messages: list[tuple[int, int, memoryview]] = field(default_factory=list)
    rosbag2_metadata: str | None = None
    complete: bool = False
    problems: list[str] = field(default_factory=list)


def _mcap_stream(body: memoryview) -> Any:
    from mcap.data_stream import ReadDataStream

    return ReadDataStream(BytesIO(body))


def _scan_records(scan: McapScan, view: memoryview, pos: int, end: int, *,
                  where: str) -> None:
    """Schemas, channels and messages of ``view[pos:end]`` (a chunk's records, or part of
    the file); a record cut short ends the region (reported)."""
    from mcap.records import Channel as McapChannel
    from mcap.records import Schema as McapSchema

    for rec in iter_records(view, pos, end):
        if rec.op is None:
            scan.problems.append(f'{where}: incomplete record header at byte {rec.pos}')
            return
        if rec.end > end:
            scan.problems.append(f'{where}: incomplete {rec.name} record at byte {rec.pos} '
                                 f'({end - rec.body} of {rec.end - rec.body} bytes)')
            return
        try:
            if rec.op == OP_MESSAGE:
                if rec.end - rec.body < MESSAGE_HEAD:
                    raise ValueError('shorter than a message header')
                cid, _, log_time = struct.unpack_from('<HIQ', view, rec.body)
                scan.messages.append((cid, log_time, view[rec.body + MESSAGE_HEAD:rec.end]))
            elif rec.op == OP_SCHEMA:
                s = McapSchema.read(_mcap_stream(view[rec.body:rec.end]))
                scan.schemas[s.id] = (s.name, s.encoding, bytes(s.data).decode())
            elif rec.op == OP_CHANNEL:
                c = McapChannel.read(_mcap_stream(view[rec.body:rec.end]))
                scan.channels[c.id] = (c.topic, c.schema_id, c.message_encoding,
                                       dict(c.metadata))
        except Exception as err:  # noqa: BLE001 (a malformed record: report, skip it)
            scan.problems.append(f'{where}: malformed {rec.name} record at byte {rec.pos} '
                                 f'({type(err).__name__}: {err}); skipped')


def _scan_chunk(scan: McapScan, view: memoryview, rec: Record) -> None:
    """One chunk record (complete when it ends within the file, else cut short)."""
    from mcap.records import Chunk
    from mcap.stream_reader import get_chunk_data_stream

    where = f'chunk at byte {rec.pos}'
    if rec.end <= scan.size:                      # complete: the mcap library decodes it
        try:
            chunk = Chunk.read(_mcap_stream(view[rec.body:rec.end]))
            stream, size = get_chunk_data_stream(chunk, validate_crc=True)
            if size != chunk.uncompressed_size:
                raise ValueError(f'{size} bytes of records, the chunk says '
                                 f'{chunk.uncompressed_size}')
            records = memoryview(stream.read(size)) if size else memoryview(b'')
        except Exception as err:  # noqa: BLE001 (any decoder failure: skip this chunk)
            scan.problems.append(f'{where}: unreadable ({type(err).__name__}: {err}); '
                                 'its messages are skipped')
            return
        _scan_records(scan, records, 0, len(records), where=f'{where} (inside)')
        return
    if rec.body + CHUNK_HEAD.size + U64.size > scan.size:
        scan.problems.append(f'{where}: cut short in its header; nothing in it is complete')
        return
    start, records_end, _, clen = chunk_records(view, rec)
    if clen:
        scan.problems.append(f'{where}: compressed and cut short; its messages are lost')
        return
    _scan_records(scan, view, start, min(scan.size, records_end),
                  where=f'{where} (cut short)')


def _scan_summary(scan: McapScan, view: memoryview, pos: int) -> None:
    """Schemas and channels of the summary section that the data section did not yield (they
    were in a chunk that is corrupt): the messages of the intact chunks keep their topics."""
    known_schemas, known_channels = set(scan.schemas), set(scan.channels)
    for rec in iter_records(view, pos, scan.size):
        if rec.op in (None, OP_FOOTER) or rec.end > scan.size:   # footer, or cut short
            return
        if rec.op in (OP_SCHEMA, OP_CHANNEL):
            probe = McapScan(path=scan.path, size=scan.size)
            _scan_records(probe, view, rec.pos, rec.end, where='summary')
            for sid, schema in probe.schemas.items():
                if sid not in known_schemas:
                    scan.schemas[sid] = schema
            for cid, channel in probe.channels.items():
                if cid not in known_channels:
                    scan.channels[cid] = channel


def scan_mcap(path: str | os.PathLike[str]) -> McapScan:
    """Read every complete record of an MCAP file, with or without its summary and footer.

    Never writes. Raises :class:`BagError` if the file cannot be read or is not MCAP.
    """
    from mcap.records import Metadata

    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as err:
        raise BagError(f'{path}: cannot read: {err.strerror or err}') from err
    if data[:8] != MAGIC:
        raise BagError(f'{path}: not an MCAP file (no MCAP magic at the start)')
    view = memoryview(data)
    scan = McapScan(path=path, size=len(data))
    for rec in iter_records(view, len(MAGIC), scan.size):
        if rec.op is None:
            scan.problems.append(f'incomplete record header at byte {rec.pos} (file ends at '
                                 f'{scan.size})')
            return scan
        if rec.op == OP_CHUNK:
            _scan_chunk(scan, view, rec)
            if rec.end > scan.size:
                scan.problems.append(f'file ends at byte {scan.size} inside the chunk at '
                                     f'byte {rec.pos}')
                return scan
        elif rec.end > scan.size:
            scan.problems.append(f'incomplete {rec.name} record at byte {rec.pos} (file ends '
                                 f'at {scan.size})')
            return scan
        elif rec.op in (OP_SCHEMA, OP_CHANNEL, OP_MESSAGE):
            _scan_records(scan, view, rec.pos, rec.end, where='data section')
        elif rec.op == OP_METADATA:
            with suppress(Exception):             # only a copy of metadata.yaml: optional
                meta = Metadata.read(_mcap_stream(view[rec.body:rec.end]))
                if meta.name == 'rosbag2':
                    scan.rosbag2_metadata = meta.metadata.get('serialized_metadata')
        elif rec.op == OP_DATA_END:               # the summary follows
            scan.complete = True
            _scan_summary(scan, view, rec.end)
            return scan
        elif rec.op == OP_FOOTER:
            scan.complete = True
            return scan
    scan.problems.append(f'file ends at byte {scan.size} without the MCAP footer')
    return scan


@dataclass
class RepairResult:
    """What :func:`repair_bag` did: ``topics`` maps topic -> (type, messages recovered)."""

    out: Path
    sources: list[Path]
    topics: dict[str, tuple[str, int]]
    complete: bool
    problems: list[str]
    dropped: dict[str, int]        # reason -> messages that could not be kept

    @property
    def messages(self) -> int:
        return sum(n for _, n in self.topics.values())


def _natural_key(path: Path) -> tuple[Any, ...]:
    return tuple(int(t) if t.isdigit() else t for t in re.split(r'(\d+)', path.name))


def unfinished_storage(src: str | os.PathLike[str]) -> tuple[list[Path], Path, Path]:
    """Locate the MCAP file(s) of a bag, finished or not: (files, input root, default out).

    ``src`` is a bag directory (with or without metadata.yaml), a writer's
    ``<path>.partial-<pid>`` directory, or an ``.mcap`` file. The input root is the directory
    nothing may be written into (the partial directory, else the bag directory). The default
    output is the path the writer meant to create (for a partial directory, when it does not
    exist yet), else ``<bag name>_repaired`` beside the input root.
    """
    src = Path(src)
    if not src.exists():
        raise BagError(f'{src}: no such file or directory')
    if src.is_file():
        files, bagdir = [src], src.parent
    else:
        bagdir = src
        files = sorted(src.glob('*.mcap'), key=_natural_key)
        if not files:
            subs = sorted(d for d in src.iterdir() if d.is_dir() and any(d.glob('*.mcap')))
            if len(subs) != 1:
                what = 'no .mcap file' if not subs else f'{len(subs)} bag directories'
                raise BagError(f'{src}: {what} in it (expected a bag directory, a '
                               '<bag>.partial-<pid> directory or an .mcap file)')
            bagdir = subs[0]
            files = sorted(bagdir.glob('*.mcap'), key=_natural_key)
    if not src.is_file():                         # found by globbing: must live there
        for f in files:
            if not f.is_file() or not f.resolve().is_relative_to(bagdir.resolve()):
                raise BagError(f'{f}: leads outside the bag directory {bagdir} (to '
                               f'{f.resolve()}) or is not a regular file; refusing it')
    m = _PARTIAL_RE.fullmatch(bagdir.parent.name)
    intended = None
    if m and m.group('name') == bagdir.name:      # <bag>.partial-<pid>/<bag>/
        root, intended = bagdir.parent, bagdir.parent.with_name(bagdir.name)
    elif src.is_file() and not (bagdir / 'metadata.yaml').exists():
        root = src                                # a lone .mcap file
    else:
        root = bagdir
    if intended is not None and not (intended.exists() or intended.is_symlink()):
        default = intended
    else:
        stem = src.stem if root == src else bagdir.name
        default = root.with_name(f'{stem}_repaired')
    return files, root, default


def _type_hash(source: Path, topic_name: str, msgtype: str, encoding: str, definition: str,
               known: str | None) -> str:
    """RIHS01 hash of a recovered topic's type: stored, else from the typestore or schema."""
    if known:
        return known
    store = _typestore()
    if msgtype in store.types:
        return store.hash_rihs01(msgtype)
    try:
        from rosbags.typesys import get_types_from_idl, get_types_from_msg

        store = get_typestore(Stores.ROS2_JAZZY)
        parse = get_types_from_idl if encoding == 'ros2idl' else get_types_from_msg
        types = parse(definition) if encoding == 'ros2idl' else parse(definition, msgtype)
        store.register(types)
        return store.hash_rihs01(msgtype)
    except Exception as err:  # noqa: BLE001 (any parser failure means: cannot type it)
        raise BagError(f'{source}: topic {topic_name}: cannot determine the type hash of '
                       f'{msgtype} from its stored definition: {err}') from err


def _check_repair_target(out: Path, root: Path, files: Sequence[Path]) -> None:
    """The input is never modified: refuse an output that is, contains or lies in it."""
    o, r = out.resolve(), root.resolve()
    if o == r or o.is_relative_to(r) or r.is_relative_to(o) or \
            any(o == f.resolve() for f in files):
        raise BagError(f'{out}: is or overlaps the bag being repaired ({root}); choose '
                       'another --out')


def repair_bag(src: str | os.PathLike[str], out: str | os.PathLike[str] | None = None, *,
               force: bool = False) -> RepairResult:
    """Write every complete message of an unfinished (or any) bag into a proper new bag.

    Keeps each message's topic, type and log time (publish time is set to the log time, as
    rosbags writes it), the offered QoS and the type hash of each topic, and the bag's custom
    data (from the metadata rosbag2 stores at close, an existing metadata.yaml, or else the
    recorded scenario topic). The input is only read. Raises :class:`BagError`.
    """
    files, root, default = unfinished_storage(src)
    bagdir = files[0].parent
    out_path = Path(out) if out is not None else default
    _check_repair_target(out_path, root, files)
    _check_target(out_path, force)
    scans = [scan_mcap(f) for f in files]
    meta: dict[str, Any] = {}
    old_yaml = bagdir / 'metadata.yaml'
    texts = [s.rosbag2_metadata for s in scans if s.rosbag2_metadata]
    if old_yaml.is_file():
        with suppress(OSError):
            texts.append(old_yaml.read_text(encoding='utf-8'))
    for text in texts:
        with suppress(Exception):
            import yaml

            loaded = yaml.safe_load(text)    # metadata.yaml, or the same without its key
            if isinstance(loaded, dict):
                info = loaded.get('rosbag2_bagfile_information', loaded)
                if isinstance(info, dict) and 'topics_with_message_count' in info:
                    meta = info
                    break
    stored_hashes = {t['topic_metadata']['name']: t['topic_metadata'].get(
                     'type_description_hash') for t in meta.get('topics_with_message_count', [])
                     if isinstance(t, dict) and 'topic_metadata' in t}
    custom = {str(k): str(v) for k, v in (meta.get('custom_data') or {}).items()}

    from rosbags.rosbag2.metadata import parse_qos

    topics: dict[str, tuple[str, int]] = {}
    dropped: dict[str, int] = {}
    problems = [f'{s.path}: {p}' for s in scans for p in s.problems]
    with BagStreamWriter(out_path, force=force) as writer:
        for scan in scans:
            routes: dict[int, str] = {}
            for cid, (name, sid, encoding, cmeta) in scan.channels.items():
                if sid not in scan.schemas:
                    continue                      # schemaless: counted as dropped below
                msgtype, schema_encoding, definition = scan.schemas[sid]
                if name in topics:
                    if topics[name][0] != msgtype:
                        raise BagError(f'{scan.path}: topic {name} has two types, '
                                       f'{topics[name][0]} and {msgtype}')
                    routes[cid] = name
                    continue
                try:
                    qos = parse_qos(cmeta.get('offered_qos_profiles', ''))
                except Exception:  # noqa: BLE001 (unreadable QoS: store none)
                    qos = []
                rihs01 = _type_hash(scan.path, name, msgtype, schema_encoding, definition,
                                    cmeta.get('topic_type_hash') or stored_hashes.get(name))
                writer.add_topic_definition(name, msgtype, msgdef=definition, rihs01=rihs01,
                                            qos_profiles=qos, serialization_format=encoding)
                topics[name] = (msgtype, 0)
                routes[cid] = name
            for cid, log_time, data in scan.messages:
                name = routes.get(cid)
                if name is None:
                    reason = ('its channel has no schema' if cid in scan.channels
                              else 'its channel record was lost')
                    dropped[reason] = dropped.get(reason, 0) + 1
                    continue
                writer.write(name, log_time, data)
                msgtype, count = topics[name]
                topics[name] = (msgtype, count + 1)
        if SCENARIO_KEY not in custom and topics.get(SCENARIO_TOPIC, ('', 0))[1]:
            for scan in scans:
                cids = {c for c, ch in scan.channels.items() if ch[0] == SCENARIO_TOPIC}
                first = next((d for c, _, d in scan.messages if c in cids), None)
                if first is not None:
                    with suppress(Exception):
                        custom[SCENARIO_KEY] = _typestore().deserialize_cdr(
                            bytes(first), STRING).data
                    break
        for key, value in custom.items():
            writer.set_custom_data(key, value)
        if not topics:
            raise BagError(f'{bagdir}: nothing to recover (no complete channel with a '
                           'schema); ' + '; '.join(problems or ['the file is empty']))
    return RepairResult(out=out_path, sources=files, topics=topics,
                        complete=all(s.complete for s in scans), problems=problems,
                        dropped=dropped)
