"""Writing bags: the streaming writer (metadata.yaml + MCAP storage) and run bags."""
from __future__ import annotations

import heapq
import math
import os
import shutil
from collections.abc import Iterator, Mapping, Sequence
from contextlib import suppress
from pathlib import Path
from types import TracebackType
from typing import Any, NamedTuple

import numpy as np
import yaml
from rosbags.interfaces import Qos
from rosbags.rosbag2.metadata import dump_qos_v9

from vessel_formation.bag.layout import (
    _NS,
    _QOS,
    BAG_VERSION,
    LAYOUT_KEY,
    LAYOUT_VERSION,
    SCENARIO_KEY,
    STORAGE,
    VesselTrack,
    _typestore,
    _validate_tracks,
)
from vessel_formation.bag.mcap import McapWriter
from vessel_formation.dynamics import yaw_to_quaternion
from vessel_formation.errors import BagError, ConfigError
from vessel_formation.wire.cdr import (
    OdometryCodec,
    WrenchCodec,
)
from vessel_formation.wire.names import (
    ODOMETRY,
    ROLES,
    SCENARIO_TOPIC,
    STRING,
    WORLD_FRAME,
    WRENCH_STAMPED,
    base_frame,
    topic,
)
from vessel_formation.wire.qos import QosPreset

# ---------------------------------------------------------------------------------------------
# Serialisation: per topic one CDR byte template (fixed frame ids, zero covariances), into which
# each sample's fields are packed at their offsets (vessel_formation.wire.cdr, the codecs the
# nodes publish with; the bytes are those rosbags' serializer produces for the same message).

Payloads = Iterator[tuple[int, int, bytes]]  # (stamp_ns, tie-break order, CDR bytes)


def _odom_payloads(vessel: str, order: int, stamps: np.ndarray, eta: np.ndarray,
                   nu: np.ndarray) -> Payloads:
    encode = OdometryCodec(WORLD_FRAME, base_frame(vessel)).encode
    quats = [yaw_to_quaternion(psi) for psi in eta[:, 2].tolist()]
    cols = (eta[:, 0].tolist(), eta[:, 1].tolist(), [q[0] for q in quats],
            [q[1] for q in quats], nu[:, 0].tolist(), nu[:, 1].tolist(), nu[:, 2].tolist())
    for k, x, y, qz, qw, u, v, r in zip(stamps.tolist(), *cols, strict=True):
        yield k, order, encode(k, x, y, qz, qw, u, v, r)


def _wrench_payloads(vessel: str, order: int, stamps: np.ndarray,
                     tau: np.ndarray) -> Payloads:
    encode = WrenchCodec(base_frame(vessel)).encode
    cols = (tau[:, 0].tolist(), tau[:, 1].tolist(), tau[:, 2].tolist())
    for k, fx, fy, tz in zip(stamps.tolist(), *cols, strict=True):
        yield k, order, encode(k, fx, fy, tz)


# ---------------------------------------------------------------------------------------------
# Writing

def _yaml(data: Any) -> str:
    """Block-style YAML in insertion order, as rosbag2's metadata is written."""
    return yaml.safe_dump(data, default_flow_style=False, sort_keys=False).strip()


def _partial_dir(path: Path) -> Path:
    return path.with_name(f'{path.name}.partial-{os.getpid()}')


def _is_replaceable(path: Path) -> bool:
    """Only a bag directory, an empty directory or a file may be replaced with force=True."""
    if not path.is_dir() or path.is_symlink():
        return True
    return (path / 'metadata.yaml').is_file() or not any(path.iterdir())


def _check_target(path: Path, force: bool) -> None:
    if not (path.exists() or path.is_symlink()):
        return
    if not force:
        raise BagError(f'{path}: exists already, not overwriting (use --force, or '
                       'force=True, to replace it)')
    if not _is_replaceable(path):
        raise BagError(f'{path}: exists and is not a bag directory (no metadata.yaml); '
                       'refusing to replace it even with force=True')


def _remove(path: Path) -> None:
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path, ignore_errors=True)
    elif path.exists() or path.is_symlink():
        path.unlink(missing_ok=True)


class _Topic(NamedTuple):
    """A registered topic: its MCAP channel, type, and what metadata.yaml says of it."""

    channel: int
    msgtype: str
    serialization_format: str
    qos: list[Qos]
    rihs01: str


class BagStreamWriter:
    """Incremental writer of one rosbag2 MCAP bag (for live recording).

    The bag grows in ``<path>.partial-<pid>/`` and appears at ``path`` only when
    :meth:`close` succeeds; leaving a ``with`` block by an exception, or :meth:`abort`,
    removes it. An existing ``path`` is refused unless ``force=True`` (it is then replaced
    only after the new bag is complete). ``chunk_span_s``: close an MCAP chunk (and flush it
    to the file) at least this often in log time, so a killed writer loses at most that much
    (None: chunks of about 1 MiB only, as rosbags writes them).
    """

    def __init__(self, path: str | os.PathLike[str], *, force: bool = False,
                 chunk_span_s: float | None = None) -> None:
        self.path = Path(path)
        self._force = force
        if not self.path.name or self.path.name in {'.', '..'}:
            raise ConfigError('path', 'must name a bag directory', value=str(path))
        if chunk_span_s is not None and (isinstance(chunk_span_s, bool) or not isinstance(
                chunk_span_s, (int, float)) or not math.isfinite(chunk_span_s)
                or chunk_span_s <= 0):
            raise ConfigError('chunk_span_s', 'must be a number of seconds > 0, or None',
                              value=chunk_span_s)
        _check_target(self.path, force)
        self._partial = _partial_dir(self.path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        try:
            self._partial.mkdir()
        except FileExistsError as err:
            raise BagError(f'{self._partial}: exists already (another writer of {self.path} '
                           'in this process, or left by a crash); remove it') from err
        bag = self._partial / self.path.name
        try:
            bag.mkdir()
            self._writer: McapWriter | None = McapWriter(
                bag / f'{bag.name}.mcap', library='vessel_formation',
                chunk_span_ns=None if chunk_span_s is None else round(chunk_span_s * _NS))
        except BaseException:
            _remove(self._partial)
            raise
        self._topics: dict[str, _Topic] = {}
        self._schemas: dict[str, int] = {}
        self._custom: dict[str, str] = {}

    # -- setup --------------------------------------------------------------------------------
    def add_topic(self, topic: str, msgtype: str, qos: QosPreset | str | None = None) -> None:
        """Register ``topic`` of ``msgtype`` (e.g. ``nav_msgs/msg/Odometry``).

        ``qos`` names the offered profile (:class:`QosPreset`; default ``reliable``, volatile).
        """
        writer = self._new_topic(topic)
        if msgtype not in _typestore().types:
            raise ConfigError(f'topics.{topic}.msgtype',
                              'unknown message type (not in the ROS 2 Jazzy typestore)',
                              value=msgtype)
        try:
            preset = QosPreset(QosPreset.RELIABLE if qos is None else qos)
        except ValueError as err:
            raise ConfigError(f'topics.{topic}.qos', 'unknown QoS profile; valid: '
                              + ', '.join(p.value for p in QosPreset), value=qos) from err
        store = _typestore()
        msgdef, _ = store.generate_msgdef(msgtype, ros_version=2)
        self._register(writer, topic, msgtype, msgdef, store.hash_rihs01(msgtype),
                       [_QOS[preset]], 'cdr')

    def add_topic_definition(self, topic: str, msgtype: str, *, msgdef: str, rihs01: str,
                             qos_profiles: Sequence[Qos] = (),
                             serialization_format: str = 'cdr') -> None:
        """Register ``topic`` with an explicit message definition, hash and offered QoS.

        For copying topics of any type from another bag (:func:`repair_bag`): ``msgdef`` is
        the rosbag2 message definition text (``ros2msg`` or ``ros2idl``), ``rihs01`` its
        ``RIHS01_...`` type hash. Messages are then written as CDR bytes.
        """
        writer = self._new_topic(topic)
        if not isinstance(rihs01, str) or not rihs01.startswith('RIHS01_'):
            raise ConfigError(f'topics.{topic}.rihs01', 'must be a RIHS01_ type hash',
                              value=rihs01)
        self._register(writer, topic, msgtype, msgdef, rihs01, list(qos_profiles),
                       serialization_format)

    def _new_topic(self, topic: str) -> McapWriter:
        """The open writer, once ``topic`` is an absolute name not added yet."""
        writer = self._open_writer()
        if not isinstance(topic, str) or not topic.startswith('/'):
            raise ConfigError('topic', 'must be an absolute topic name', value=topic)
        if topic in self._topics:
            raise BagError(f'{self.path}: topic {topic} added twice')
        return writer

    def _register(self, writer: McapWriter, topic: str, msgtype: str, msgdef: str, rihs01: str,
                  qos: list[Qos], serialization_format: str) -> None:
        """One channel (its schema once per type) with rosbag2's two metadata keys:
        ``offered_qos_profiles`` (YAML, as metadata.yaml has it) and ``topic_type_hash``."""
        if msgtype not in self._schemas:
            fmt = 'ros2idl' if msgdef.startswith('=' * 80 + '\nIDL: ') else 'ros2msg'
            self._schemas[msgtype] = writer.add_schema(msgtype, fmt, msgdef)
        offered = _yaml(dump_qos_v9(qos))
        channel = writer.add_channel(topic, self._schemas[msgtype], serialization_format,
                                     {'offered_qos_profiles': offered,
                                      'topic_type_hash': rihs01})
        self._topics[topic] = _Topic(channel, msgtype, serialization_format, qos, rihs01)

    def set_custom_data(self, key: str, value: str) -> None:
        """Store ``key: value`` in metadata.yaml ``custom_data``."""
        if not isinstance(key, str) or not isinstance(value, str):
            raise ConfigError('custom_data', 'keys and values must be strings',
                              value=(key, type(value).__name__))
        self._open_writer()
        self._custom[key] = value

    # -- data ---------------------------------------------------------------------------------
    def write(self, topic: str, stamp_ns: int, msg_or_cdr_bytes: object) -> None:
        """Write one message (a typestore message object or CDR bytes) with log time stamp_ns."""
        writer = self._open_writer()
        try:
            channel, msgtype = self._topics[topic][:2]
        except KeyError:
            raise BagError(f'{self.path}: topic {topic} was not added '
                           '(call add_topic first)') from None
        if (isinstance(stamp_ns, bool) or not isinstance(stamp_ns, (int, np.integer))
                or not 0 <= stamp_ns < 2**63):
            raise ConfigError(f'topics.{topic}.stamp_ns', 'must be integer nanoseconds >= 0',
                              value=stamp_ns)
        data = msg_or_cdr_bytes
        if not isinstance(data, (bytes, bytearray, memoryview)):
            actual = getattr(data, '__msgtype__', type(data).__name__)
            if actual != msgtype:
                raise BagError(f'{self.path}: topic {topic} expects {msgtype}, got {actual}')
            data = _typestore().serialize_cdr(data, msgtype)
        writer.write(channel, int(stamp_ns), data)

    def _write_payloads(self, streams: list[tuple[str, Payloads]]) -> None:
        """Write several stamp-ordered streams merged by (stamp, order)."""
        writer = self._open_writer()
        channels = [self._topics[name].channel for name, _ in streams]
        write = writer.write
        for stamp, order, data in heapq.merge(*(s for _, s in streams)):
            write(channels[order], stamp, data)

    # -- finish -------------------------------------------------------------------------------
    def close(self) -> Path:
        """Finish the bag and move it to ``path``; returns ``path``. Idempotent."""
        if self._writer is None:
            return self.path
        writer, self._writer = self._writer, None
        try:
            info = self._metadata(writer)
            writer.finish(_yaml(info))
            meta = writer.path.parent / 'metadata.yaml'
            meta.write_text(_yaml({'rosbag2_bagfile_information': info}) + '\n',
                            encoding='utf-8')
        except BaseException as err:
            with suppress(Exception):
                writer.abort()
            _remove(self._partial)
            if isinstance(err, OSError):
                raise BagError(f'{self.path}: could not finish the bag: {err}') from err
            raise
        self._commit()
        return self.path

    def _metadata(self, writer: McapWriter) -> dict[str, Any]:
        """metadata.yaml's ``rosbag2_bagfile_information`` (version 9), as rosbag2 writes it."""
        storage_file = writer.path.name
        count = sum(writer.counts.values())
        start, last = writer.span()
        duration = max(0, last - start)
        return {
            'version': BAG_VERSION,
            'storage_identifier': STORAGE,
            'relative_file_paths': [storage_file],
            'duration': {'nanoseconds': duration},
            'starting_time': {'nanoseconds_since_epoch': start},
            'message_count': count,
            'topics_with_message_count': [
                {'topic_metadata': {'name': name, 'type': t.msgtype,
                                    'serialization_format': t.serialization_format,
                                    'offered_qos_profiles': dump_qos_v9(t.qos),
                                    'type_description_hash': t.rihs01},
                 'message_count': writer.counts[t.channel]}
                for name, t in self._topics.items()],
            'compression_format': '',
            'compression_mode': '',
            'files': [{'path': storage_file, 'starting_time': {'nanoseconds_since_epoch': start},
                       'duration': {'nanoseconds': duration}, 'message_count': count}],
            'custom_data': dict(self._custom) or None,
            'ros_distro': 'jazzy',
        }

    def _commit(self) -> None:
        built = self._partial / self.path.name
        old = None
        if self.path.exists() or self.path.is_symlink():
            if not self._force or not _is_replaceable(self.path):
                raise BagError(f'{self.path}: appeared while writing, not overwriting; the '
                               f'complete new bag was kept at {built}')
            old = self.path.with_name(f'{self.path.name}.replaced-{os.getpid()}')
            _remove(old)
            self.path.rename(old)
        try:
            built.rename(self.path)
        except OSError as err:
            if old is not None:
                old.rename(self.path)
            raise BagError(f'{self.path}: could not move the finished bag from {built}: '
                           f'{err}') from err
        self._partial.rmdir()
        if old is not None:
            _remove(old)

    def abort(self) -> None:
        """Discard the bag being written (nothing is left on disk). Idempotent."""
        writer, self._writer = self._writer, None
        if writer is not None:
            try:
                writer.abort()
            finally:
                _remove(self._partial)

    def _open_writer(self) -> McapWriter:
        if self._writer is None:
            raise BagError(f'{self.path}: bag writer is closed')
        return self._writer

    def __enter__(self) -> BagStreamWriter:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()


def write_run_bag(path: str | os.PathLike[str], tracks: Mapping[str, VesselTrack], *,
                  scenario_yaml: str | None, force: bool = False) -> Path:
    """Write a run bag in the project layout (see the module docstring); returns its path.

    Every role present in a track is written (``None`` arrays are skipped). Arrays are
    validated first (:class:`ConfigError` naming vessel and field); an existing ``path``
    raises :class:`BagError` unless ``force=True``.
    """
    checked = _validate_tracks(tracks)
    if scenario_yaml is not None and not isinstance(scenario_yaml, str):
        raise ConfigError('scenario_yaml', 'must be a string or None',
                          value=type(scenario_yaml).__name__)
    streams: list[tuple[str, Payloads]] = []
    for item in checked:
        for role in ROLES:
            if role not in item.series:
                continue
            stamps, arrays = item.series[role]
            order = len(streams)
            if role == 'odom':
                gen = _odom_payloads(item.vessel, order, stamps, *arrays)
            else:
                gen = _wrench_payloads(item.vessel, order, stamps, arrays[0])
            streams.append((topic(item.vessel, role), gen))
    first = min(int(s[0]) for c in checked for s, _ in c.series.values())
    with BagStreamWriter(path, force=force) as bag:
        bag.set_custom_data(LAYOUT_KEY, LAYOUT_VERSION)
        if scenario_yaml is not None:
            bag.set_custom_data(SCENARIO_KEY, scenario_yaml)
            bag.add_topic(SCENARIO_TOPIC, STRING, QosPreset.TRANSIENT_LOCAL)
        for name, _ in streams:
            bag.add_topic(name, ODOMETRY if name.endswith('/odom') else WRENCH_STAMPED)
        if scenario_yaml is not None:
            bag.write(SCENARIO_TOPIC, first, _typestore().types[STRING](data=scenario_yaml))
        bag._write_payloads(streams)
    return bag.path


