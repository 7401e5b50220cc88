"""Reading run bags: topic plan, hostile-input checks, the fast path and the reference."""
from __future__ import annotations

import math
import os
import struct
import zlib
from collections.abc import Collection, Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
from rosbags.interfaces import (
    Connection,
)
from rosbags.rosbag2 import Reader, ReaderError
from rosbags.serde import SerdeError

from vessel_formation.bag.layout import (
    _NS,
    MAX_BAG_YAML_BYTES,
    SCENARIO_KEY,
    WALL_FIRST_KEY,
    WALL_LAST_KEY,
    RunBag,
    VesselTrack,
    _typestore,
)
from vessel_formation.bag.mcap import (
    MAGIC,
    OP_CHANNEL,
    OP_CHUNK,
    OP_FOOTER,
    OP_MESSAGE,
    OP_MESSAGE_INDEX,
    OP_SCHEMA,
    chunk_records,
    iter_records,
)
from vessel_formation.errors import BagError, ConfigError, VesselFormationError
from vessel_formation.wire.cdr import (
    ODOM_COLUMNS,
    ODOM_DOUBLES,
    WRENCH_COLUMNS,
    WRENCH_DOUBLES,
)
from vessel_formation.wire.names import (
    ODOMETRY,
    ROLE_TYPES,
    ROLES,
    SCENARIO_TOPIC,
    STRING,
    WRENCH_FIELDS,
    check_role,
    is_vessel_name,
    parse_topic,
    topic,
)

# ---------------------------------------------------------------------------------------------
# Reading

def _odom_row(m: Any) -> tuple[float, ...]:
    s, p, t = m.header.stamp, m.pose.pose, m.twist.twist
    q = p.orientation
    return (s.sec, s.nanosec, p.position.x, p.position.y, q.x, q.y, q.z, q.w,
            t.linear.x, t.linear.y, t.angular.z)


def _wrench_row(m: Any) -> tuple[float, ...]:
    s, w = m.header.stamp, m.wrench
    return (s.sec, s.nanosec, w.force.x, w.force.y, w.torque.z)


def _string_row(m: Any) -> str:
    return m.data


def _yaw(qx: np.ndarray, qy: np.ndarray, qz: np.ndarray, qw: np.ndarray) -> np.ndarray:
    """Continuous yaw [rad] from quaternions (see the module docstring)."""
    psi = 2.0 * np.arctan2(qz, qw)
    # Of psi and its two neighbouring doubles, prefer one whose quaternion is the stored one.
    exact = (np.sin(0.5 * psi) == qz) & (np.cos(0.5 * psi) == qw)
    for cand in (np.nextafter(psi, np.inf), np.nextafter(psi, -np.inf)):
        hit = ~exact & (np.sin(0.5 * cand) == qz) & (np.cos(0.5 * cand) == qw)
        psi = np.where(hit, cand, psi)
        exact |= hit
    planar = (qx == 0.0) & (qy == 0.0)
    if not planar.all():
        general = np.arctan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
        psi = np.where(planar, psi, general)
    psi = psi - 2.0 * math.pi * np.round(psi / (2.0 * math.pi))
    return np.unwrap(psi)


def _stamps_of(rows: np.ndarray) -> np.ndarray:
    return rows[:, 0].astype(np.int64) * _NS + rows[:, 1].astype(np.int64)


# Decoding. The reference is rosbags' deserializer (:func:`_decode_slow`); the fast path reads
# the same fields straight from the CDR bytes with numpy, for all messages of a topic at once,
# and declines (returns None) whenever a message does not have the expected little-endian
# layout, so the reference decides (and names the problem).

#: fields kept per type: doubles counted from the first double after the header strings
_ODOM_COLS = tuple(ODOM_COLUMNS.values())     # position x y; orientation x y z w; u v; r
_WRENCH_COLS = tuple(WRENCH_COLUMNS.values())  # force x y; torque z
_BYTES4 = np.arange(4)
_BYTES8 = np.arange(8)


class _Payloads(NamedTuple):
    """The CDR payloads of one topic, in order: ``buf[start[k]:start[k] + length[k]]``."""

    buf: np.ndarray       # uint8
    start: np.ndarray     # int64
    length: np.ndarray    # int64

    @classmethod
    def of(cls, items: Sequence[bytes | memoryview]) -> _Payloads:
        length = np.fromiter((memoryview(x).nbytes for x in items), dtype=np.int64,
                             count=len(items))
        start = np.zeros(len(items), dtype=np.int64)
        np.cumsum(length[:-1], out=start[1:])
        return cls(np.frombuffer(b''.join(items), dtype=np.uint8), start, length)

    def __len__(self) -> int:
        return int(self.start.size)

    def items(self) -> Iterator[bytes]:
        for s, n in zip(self.start.tolist(), self.length.tolist(), strict=True):
            yield self.buf[s:s + n].tobytes()


def _decode_slow(payloads: _Payloads, msgtype: str) -> tuple[np.ndarray, np.ndarray]:
    """(stamps [ns], values) of Odometry or WrenchStamped messages, via rosbags."""
    deserialize = _typestore().deserialize_cdr
    row = _odom_row if msgtype == ODOMETRY else _wrench_row
    width = 2 + (len(_ODOM_COLS) if msgtype == ODOMETRY else len(_WRENCH_COLS))
    rows = np.array([row(deserialize(raw, msgtype)) for raw in payloads.items()],
                    dtype=np.float64).reshape(-1, width)
    return _stamps_of(rows), np.ascontiguousarray(rows[:, 2:])


def _gather(buf: np.ndarray, at: np.ndarray, dtype: str) -> np.ndarray:
    """The little-endian value of ``dtype`` at each byte offset ``at`` of ``buf``.

    Offsets are grouped by their remainder modulo the item size; each group is read from a
    view of ``buf`` shifted by that remainder (one fancy index per group, no byte copies).
    """
    width = np.dtype(dtype).itemsize
    out = np.empty(at.size, dtype=dtype)
    rem = at % width
    for r in np.unique(rem).tolist():
        view = buf[r:r + (buf.size - r) // width * width].view(dtype)
        sel = rem == r
        out[sel] = view[(at[sel] - r) // width]
    return out


def _aligned(body: np.ndarray, at: np.ndarray, size: int) -> np.ndarray:
    """CDR alignment: offsets are aligned relative to the body (after the 4-byte header)."""
    return body + (at - body + size - 1) // size * size


def _decode_fast(payloads: _Payloads, msgtype: str) -> tuple[np.ndarray, np.ndarray] | None:
    """As :func:`_decode_slow`, vectorised; None if any message is not plain CDR_LE."""
    buf, start, length = payloads
    n = start.size
    if n == 0 or int(length.min()) < 20:
        return None
    end = start + length
    if not (np.all(buf[start] == 0) and np.all(buf[start + 1] == 1)):
        return None                               # not little-endian plain CDR
    body = start + 4
    sec = _gather(buf, body, '<i4').astype(np.int64)
    nanosec = _gather(buf, body + 4, '<u4').astype(np.int64)
    at = body + 8                                 # frame_id: uint32 length, then the bytes
    for i in range(2 if msgtype == ODOMETRY else 1):   # frame_id [, child_frame_id]
        if i:
            at = _aligned(body, at, 4)
        if np.any(at + 4 > end):
            return None
        at = at + 4 + _gather(buf, at, '<u4').astype(np.int64)
    cols, count = ((_ODOM_COLS, ODOM_DOUBLES) if msgtype == ODOMETRY
                   else (_WRENCH_COLS, WRENCH_DOUBLES))
    first = _aligned(body, at, 8)
    if np.any(first + 8 * count > end):
        return None
    values = np.empty((n, len(cols)))
    for j, col in enumerate(cols):
        values[:, j] = _gather(buf, first + 8 * col, '<f8')
    return sec * _NS + nanosec, values


def _decode(payloads: _Payloads, msgtype: str) -> tuple[np.ndarray, np.ndarray]:
    fast = _decode_fast(payloads, msgtype)
    return fast if fast is not None else _decode_slow(payloads, msgtype)


# Raw messages. The reference is rosbags' reader; the fast path locates the messages of the
# one MCAP file of a bag through the message index records that follow each (uncompressed)
# chunk, checks every indexed record and each chunk's CRC (when the writer stored one), and
# declines (None) whenever anything is unusual, so the reference handles it (and rosbags
# raises on a CRC mismatch: a flipped byte never becomes a silently different number).

def _scan_payloads(reader: Reader, wanted: Mapping[str, str],
                   conns: Sequence[Connection]) -> dict[str, _Payloads] | None:
    """CDR payloads of the ``wanted`` topics (topic -> type), in log-time order."""
    storages = getattr(getattr(reader, 'storage', None), 'storages', None) or []
    paths = [Path(str(getattr(s, 'path', ''))) for s in storages]
    if len(paths) != 1 or paths[0].suffix != '.mcap' or not paths[0].is_file():
        return None
    data = paths[0].read_bytes()
    if data[:8] != MAGIC:
        return None
    buf = np.frombuffer(data, dtype=np.uint8)
    schemas: dict[int, str] = {}
    channels: dict[int, tuple[str, int]] = {}
    index: dict[int, list[tuple[np.ndarray, int, int]]] = {}   # channel -> (entries, chunk)
    chunk: tuple[int, int] | None = None              # records region of the last chunk
    try:
        for rec in iter_records(data, len(MAGIC), len(data)):
            body = rec.body
            if rec.op is None or rec.end > len(data) or rec.op == OP_MESSAGE:
                return None                           # cut short, or messages outside chunks
            if rec.op == OP_CHUNK:
                start, end, crc, clen = chunk_records(data, rec)
                if clen or end > rec.end:
                    return None                       # compressed: leave it to rosbags
                chunk = (start, end)
                if crc and zlib.crc32(memoryview(data)[start:end]) != crc:
                    return None                       # corrupt: rosbags' reader names it
            elif rec.op == OP_MESSAGE_INDEX:          # message index of the last chunk
                cid, nbytes = struct.unpack_from('<HI', data, body)
                if chunk is None or nbytes % 16 or body + 6 + nbytes > rec.end:
                    return None
                entries = np.frombuffer(data, dtype='<u8', count=nbytes // 8,
                                        offset=body + 6).reshape(-1, 2)
                index.setdefault(cid, []).append((entries, *chunk))
            elif rec.op == OP_SCHEMA:
                sid, nlen = struct.unpack_from('<HI', data, body)
                schemas[sid] = data[body + 6:body + 6 + nlen].decode()
            elif rec.op == OP_CHANNEL:
                cid, sid, tlen = struct.unpack_from('<HHI', data, body)
                channels[cid] = (data[body + 8:body + 8 + tlen].decode(), sid)
            elif rec.op == OP_FOOTER:
                break
        else:
            return None                               # no footer
    except (struct.error, UnicodeDecodeError, ValueError):
        return None
    out: dict[str, _Payloads] = {}
    for name, msgtype in wanted.items():
        ids = [cid for cid, (t, sid) in channels.items()
               if t == name and schemas.get(sid) == msgtype]
        times, offsets, ends, owners = [], [], [], []
        for cid in ids:
            for entries, rstart, rend in index.get(cid, ()):
                times.append(entries[:, 0].astype(np.int64))
                offsets.append(entries[:, 1].astype(np.int64) + rstart)
                ends.append(np.full(len(entries), rend, dtype=np.int64))
                owners.append(np.full(len(entries), cid, dtype=np.int64))
        expected = sum(c.msgcount for c in conns if c.topic == name)
        if not times:
            if expected:
                return None
            out[name] = _Payloads(buf, np.zeros(0, np.int64), np.zeros(0, np.int64))
            continue
        t, at = np.concatenate(times), np.concatenate(offsets)
        rend, owner = np.concatenate(ends), np.concatenate(owners)
        if t.size != expected or np.any(at + 31 > rend):
            return None                               # the index disagrees: let rosbags decide
        length = _gather(buf, at + 1, '<u8').astype(np.int64)
        if (np.any(buf[at] != 0x05) or np.any(_gather(buf, at + 9, '<u2') != owner)
                or np.any(length < 22) or np.any(at + 9 + length > rend)
                or np.any(_gather(buf, at + 15, '<u8').astype(np.int64) != t)):
            return None
        order = np.lexsort((at, t))                   # log time, then file order
        out[name] = _Payloads(buf, (at + 31)[order], (length - 22)[order])
    return out


def _plan(path: Path, bag_topics: Mapping[str, set[str]],
          topics: Mapping[str, Mapping[str, str]] | None,
          roles: Collection[str]) -> dict[str, dict[str, str]]:
    """Vessel -> role -> topic to read, checked against the bag's topics and types."""
    plan: dict[str, dict[str, str]] = {}
    if topics is None:
        for name in sorted(bag_topics):
            if parsed := parse_topic(name):
                vessel, role = parsed
                entry = plan.setdefault(vessel, {})
                if role in roles:
                    entry[role] = name
    else:
        for vessel, mapping in topics.items():
            entry = plan.setdefault(vessel, {})
            for role, name in mapping.items():
                if name not in bag_topics:
                    raise BagError(f'{path}: topic {name} (role {role} of vessel {vessel}) '
                                   'is not in the bag')
                if role in roles:
                    entry[role] = name
            if is_vessel_name(vessel):
                for role in roles:
                    if role not in entry and role not in mapping \
                            and topic(vessel, role) in bag_topics:
                        entry[role] = topic(vessel, role)
    if not plan:
        raise BagError(f'{path}: no vessel topics in the bag (expected /<vessel>/'
                       f'{{{",".join(ROLES)}}}); topics: {sorted(bag_topics)}')
    for vessel, entry in plan.items():
        if 'odom' not in entry:
            raise BagError(f'{path}: vessel {vessel} has no odometry topic (expected '
                           f'/{vessel}/odom, or pass topics=)')
        for role, name in entry.items():
            expected, actual = ROLE_TYPES[role], bag_topics[name]
            if actual != {expected}:
                raise BagError(f'{path}: topic {name} has type {", ".join(sorted(actual))}, '
                               f'expected {expected}')
    return plan


def topic_plan(path: str | os.PathLike[str],
               topics: Mapping[str, Mapping[str, str]] | None = None,
               roles: Collection[str] = ROLES) -> dict[str, dict[str, str]]:
    """Vessel -> role -> topic that :func:`read_run_bag` reads from the bag at ``path`` with
    the same ``topics`` and ``roles`` (checked against the bag's topics and types)."""
    path = Path(path)
    _check_topics_arg(topics)
    _check_metadata(path)
    with Reader(path) as reader:
        bag_topics: dict[str, set[str]] = {}
        for conn in reader.connections:
            bag_topics.setdefault(conn.topic, set()).add(conn.msgtype)
    return _plan(path, bag_topics, topics, tuple(r for r in ROLES if r in roles or r == 'odom'))


def _check_increasing(path: Path, name: str, stamps: np.ndarray) -> None:
    steps = np.flatnonzero(np.diff(stamps) <= 0)
    if steps.size:
        k = int(steps[0]) + 1
        raise BagError(f'{path}: topic {name}: header stamps not strictly increasing at '
                       f'message {k} ({int(stamps[k - 1])} -> {int(stamps[k])} ns)')


def _read(reader: Reader, path: Path, topics: Mapping[str, Mapping[str, str]] | None,
          roles: Collection[str]) -> RunBag:
    bag_topics: dict[str, set[str]] = {}
    for conn in reader.connections:
        bag_topics.setdefault(conn.topic, set()).add(conn.msgtype)
    plan = _plan(path, bag_topics, topics, roles)
    wanted = {name: ROLE_TYPES[role] for entry in plan.values() for role, name in entry.items()}
    if SCENARIO_TOPIC in bag_topics:
        if bag_topics[SCENARIO_TOPIC] != {STRING}:
            raise BagError(f'{path}: topic {SCENARIO_TOPIC} has type '
                           f'{", ".join(sorted(bag_topics[SCENARIO_TOPIC]))}, expected {STRING}')
        wanted[SCENARIO_TOPIC] = STRING
    conns = [conn for conn in reader.connections if conn.topic in wanted]
    payloads = _scan_payloads(reader, wanted, conns)
    if payloads is None:
        found: dict[str, list[bytes]] = {name: [] for name in wanted}
        for conn, _, raw in reader.messages(connections=conns):
            found[conn.topic].append(raw)
        payloads = {name: _Payloads.of(items) for name, items in found.items()}

    series: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    for name, msgtype in wanted.items():
        if name == SCENARIO_TOPIC:
            continue
        try:
            stamps, values = _decode(payloads[name], msgtype)
        except (SerdeError, struct.error, ValueError, IndexError, UnicodeDecodeError) as err:
            raise BagError(f'{path}: topic {name}: cannot decode {msgtype} messages: '
                           f'{type(err).__name__}: {err}') from err
        _check_increasing(path, name, stamps)
        series[name] = (stamps, values)
    tracks: dict[str, VesselTrack] = {}
    for vessel, entry in plan.items():
        stamps, odom = series[entry['odom']]
        if stamps.size == 0:
            raise BagError(f'{path}: vessel {vessel} has no odometry messages on '
                           f'{entry["odom"]}')
        psi = _yaw(odom[:, 2], odom[:, 3], odom[:, 4], odom[:, 5])
        track = VesselTrack(stamp_ns=stamps,
                            eta=np.column_stack((odom[:, 0], odom[:, 1], psi)),
                            nu=np.ascontiguousarray(odom[:, 6:9]))
        for role, attr in WRENCH_FIELDS.items():
            if role not in entry:
                continue
            role_stamps, values = series[entry[role]]
            setattr(track, attr, values)
            if not np.array_equal(role_stamps, stamps):
                track.role_stamps[role] = role_stamps
        tracks[vessel] = track
    scenario = payloads.get(SCENARIO_TOPIC)
    if scenario is not None and len(scenario):
        first_message = next(scenario.items())
        scenario_yaml: str | None = _typestore().deserialize_cdr(first_message, STRING).data
    else:
        custom = getattr(getattr(reader.storage, 'metadata', None), 'custom', None) or {}
        scenario_yaml = custom.get(SCENARIO_KEY)
    return RunBag(path=path, tracks=tracks, scenario_yaml=scenario_yaml)


def _check_topics_arg(topics: Mapping[str, Mapping[str, str]] | None) -> None:
    if topics is None:
        return
    if not isinstance(topics, Mapping):
        raise ConfigError('topics', 'must map vessel -> {role: topic}', value=topics)
    for vessel, roles in topics.items():
        if not isinstance(roles, Mapping):
            raise ConfigError(f'topics.{vessel}', 'must map role -> topic', value=roles)
        for role, name in roles.items():
            check_role(role, f'topics.{vessel}.{role}')
            if not isinstance(name, str) or not name.startswith('/'):
                raise ConfigError(f'topics.{vessel}.{role}', 'must be an absolute topic name',
                                  value=name)


def _repair_hint(path: Path) -> str:
    return (f'if its writer was killed, restore it with: ros2 run vessel_formation bag_repair '
            f'{path}')


def read_run_bag(path: str | os.PathLike[str], *,
                 topics: Mapping[str, Mapping[str, str]] | None = None,
                 roles: Collection[str] | None = None) -> RunBag:
    """Read a run bag into per-vessel arrays (see the module docstring for the layout).

    Vessels are found from topics ``/<vessel>/<role>``. ``topics`` overrides the topic of
    any role per vessel for foreign bags, e.g. ``{'boat': {'odom': '/boat/odometry/filtered',
    'control_wrench': '/boat/cmd_wrench'}}``; only the vessels it names are then read, and
    roles it leaves out default to ``/<vessel>/<role>`` when present. ``roles`` limits what
    is read (odometry always is), e.g. ``('odom', 'control_wrench')``. The bag is opened
    read-only. Raises :class:`BagError` naming the path or topic.
    """
    _check_topics_arg(topics)
    if roles is None:
        wanted_roles: tuple[str, ...] = ROLES
    else:
        for role in roles:
            check_role(role, 'roles')
        wanted_roles = tuple(r for r in ROLES if r in roles or r == 'odom')
    path = Path(path)
    if not path.exists():
        raise BagError(f'{path}: no such bag directory')
    if not path.is_dir():
        raise BagError(f'{path}: not a bag directory (a rosbag2 bag is a directory holding '
                       'metadata.yaml and the .mcap file)')
    if not (path / 'metadata.yaml').is_file():
        hint = f'; {_repair_hint(path)}' if any(path.rglob('*.mcap')) else ''
        raise BagError(f'{path}: not a bag directory (no metadata.yaml){hint}')
    _check_metadata(path)
    try:
        with Reader(path) as reader:
            run = _read(reader, path, topics, wanted_roles)
    except VesselFormationError:
        raise
    except (ReaderError, SerdeError, OSError, struct.error, EOFError, ValueError, KeyError,
            IndexError, TypeError, AssertionError, RecursionError) as err:
        raise BagError(f'{path}: cannot read bag: {type(err).__name__}: {err} '
                       f'(truncated or corrupt? {_repair_hint(path)})') from err
    if run.scenario_yaml is not None:
        _check_recorded_scenario(run)
    return run


def recorded_wall_ns(path: str | os.PathLike[str]) -> tuple[int | None, int | None]:
    """(first, last) wall time [ns since the epoch] of the messages a live recorder wrote, as
    it notes them in the bag's custom data (:data:`WALL_FIRST_KEY`); None where absent."""
    try:
        info = _bag_info(Path(path))
    except ConfigError as err:
        raise BagError(str(err)) from err
    custom = (info if isinstance(info, Mapping) else {}).get('custom_data') or {}
    first, last = (int(custom.get(k, 0) or 0) for k in (WALL_FIRST_KEY, WALL_LAST_KEY))
    return first or None, last or None


def _bag_info(path: Path) -> Any:
    """``rosbag2_bagfile_information`` of bag ``path``'s metadata.yaml (None if it has none),
    read within :data:`MAX_BAG_YAML_BYTES` as safe YAML; ConfigError naming the file."""
    from vessel_formation.validate import load_yaml_text, read_text_file

    meta_path = path / 'metadata.yaml'
    text = read_text_file(meta_path, what='metadata.yaml', max_bytes=MAX_BAG_YAML_BYTES)
    meta = load_yaml_text(text, source=str(meta_path), what='metadata.yaml',
                          max_bytes=MAX_BAG_YAML_BYTES)
    return meta.get('rosbag2_bagfile_information') if isinstance(meta, Mapping) else None


def _check_metadata(path: Path) -> None:
    """Refuse a hostile ``metadata.yaml`` before rosbags parses it: larger than
    :data:`MAX_BAG_YAML_BYTES`, not safe YAML (alias bombs, deep nesting), or storage files
    (``relative_file_paths``) that are not plain file names of regular files inside the bag
    directory (``../../etc/passwd``, absolute paths, symbolic links leading out)."""
    meta_path = path / 'metadata.yaml'
    try:
        info = _bag_info(path)
    except ConfigError as err:
        raise BagError(f'{err} ({_repair_hint(path)})') from err
    if not isinstance(info, Mapping):
        raise BagError(f'{meta_path}: no rosbag2_bagfile_information mapping '
                       f'({_repair_hint(path)})')
    files = info.get('relative_file_paths')
    if not isinstance(files, list) or not files:
        raise BagError(f'{meta_path}: relative_file_paths must be a non-empty list of file '
                       f'names (got {type(files).__name__})')
    root = path.resolve()
    for k, name in enumerate(files):
        where = f'{meta_path}: relative_file_paths[{k}]'
        if not isinstance(name, str) or not name or Path(name).name != name \
                or name in ('.', '..'):
            raise BagError(f'{where} = {name!r}: must be the name of a file in the bag '
                           'directory (no directories, no absolute paths)')
        target = path / name
        if not target.resolve().is_relative_to(root):
            raise BagError(f'{where} = {name!r}: leads outside the bag directory (to '
                           f'{target.resolve()})')
        if not target.is_file():
            raise BagError(f'{where} = {name!r}: no such storage file in {path} '
                           f'({_repair_hint(path)})')


def _check_recorded_scenario(run: RunBag) -> None:
    """A recorded scenario must be safe YAML and self-contained: model ``file:`` references
    would make readers of the bag open files of this machine (``Scenario.to_config`` always
    records models inline)."""
    path = run.path
    try:
        cfg = run.scenario_cfg
    except ConfigError as err:
        raise BagError(str(err)) from err
    vessels = cfg.get('vessels') if isinstance(cfg, Mapping) else None
    for name, vcfg in (vessels.items() if isinstance(vessels, Mapping) else ()):
        model = vcfg.get('model') if isinstance(vcfg, Mapping) else None
        if isinstance(model, Mapping) and 'file' in model:
            raise BagError(f'{path} (recorded scenario): vessels.{name}.model.file: a '
                           'recorded scenario must carry its models inline, not name files '
                           f'(got {str(model["file"])[:80]!r})')


