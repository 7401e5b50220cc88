"""rosbag2 MCAP bags of formation runs: writing, reading, topic and type mapping.

Uses ``rosbags`` (pure Python); nothing here imports rclpy, so it works offline.

Bag layout (the project's contract)
-----------------------------------
A run bag is a rosbag2 directory: ``metadata.yaml`` (version 9) plus one ``<name>.mcap`` file,
storage ``mcap``, serialization ``cdr``, types from the ROS 2 Jazzy typestore. Per vessel ``<v>``
(a ROS-name-safe name, ``[A-Za-z][A-Za-z0-9_]*``, e.g. ``vessel_1``):

``/<v>/odom`` (``nav_msgs/msg/Odometry``)
    ``header.stamp`` = sample time; ``header.frame_id`` = ``map`` (world frame, REP-105);
    ``child_frame_id`` = ``<v>/base_link``. ``pose.pose.position.x/y`` = eta x, y [m], z = 0;
    ``orientation`` = yaw quaternion (x = y = 0, z = sin(psi/2), w = cos(psi/2)).
    ``twist.twist.linear.x/y`` = u, v [m/s] and ``twist.twist.angular.z`` = r [rad/s], in the
    BODY (child) frame. Covariances are zero.
``/<v>/control_wrench`` (``geometry_msgs/msg/WrenchStamped``, frame ``<v>/base_link``)
    ``force.x`` surge [N], ``force.y`` sway [N], ``torque.z`` yaw [N m]. A wrench stamped t_k is
    the wrench applied from t_k until the next one (zero-order hold).
``/<v>/disturbance_true`` (WrenchStamped, same axes)
    true disturbance tau_d(t_k); absent in bags from real vessels.
``/<v>/disturbance_estimate`` (WrenchStamped, same axes)
    the observer's estimate stamped t_k.
``/<v>/applied_wrench``, ``/<v>/disturbance_profile`` (WrenchStamped; runs at sea only, see
    docs/sea_state.md) what the thrusters produced over [t_k, t_k+1), and the scenario's
    synthetic disturbance profile (then ``disturbance_true`` is the lumped total).
``/vessel_formation/scenario`` (``std_msgs/msg/String``)
    one message at the bag's first stamp holding the effective scenario YAML. The same text is
    stored in ``metadata.yaml`` ``custom_data['vessel_formation.scenario']``.

Stamps are integer nanoseconds; every message's log time equals its header stamp. Offered
QoS is written as ``ros2 bag record`` writes it (history unknown, depth 0, infinite
durations): reliable + volatile for data topics, reliable + transient_local for the scenario.
Messages are written in stamp order, interleaved across topics as a recorder would (ties:
vessel order, then :data:`ROLES` order).

Writers never overwrite an existing path unless asked (``force=True``). They write into a
sibling directory ``<path>.partial-<pid>`` (the bag itself is ``<path>.partial-<pid>/<name>``,
so the storage file is ``<name>.mcap``) and rename it to ``path`` only after a successful
close; a failure leaves neither ``path`` nor the partial directory behind. A writer that is
killed leaves the partial directory: :func:`repair_bag` (``bag_repair``) turns it into a
proper bag with every complete message.

Every MCAP channel carries the metadata ``offered_qos_profiles`` and ``topic_type_hash`` (the
RIHS01 type hash rosbag2's own MCAP reader looks for; rosbags alone writes only the first),
and every chunk its CRC-32 (rosbags alone writes 0, "none"), so a corrupt chunk is an error.

Hostile bags: :func:`read_run_bag` refuses a ``metadata.yaml`` that is oversized or unsafe
YAML or whose ``relative_file_paths`` lead outside the bag directory, a chunk whose CRC does
not match, and a recorded scenario that is unsafe YAML or names model files; always with a
:class:`BagError` naming the file.

Reading: rosbags' reader and deserializer are the reference. For the project's topics the
reader takes a fast path with the same result: it locates the messages through the MCAP
message indexes and decodes the fields it needs straight from the CDR bytes, vectorised; it
declines, and rosbags does the work, whenever a file or message is not as expected.

Yaw on reading: a quaternion only knows psi modulo 2 pi. :func:`read_run_bag` returns
psi = 2 atan2(z, w) wrapped to [-pi, pi] and then unwrapped over time (``numpy.unwrap``): the
first sample lies in [-pi, pi], the series is continuous, and it equals the written psi
modulo 2 pi. For |psi| < pi and steps below pi it is the written series to within one ulp
(bit-exact recovery is impossible: for about 7 % of uniformly drawn psi a neighbouring double
has the same quaternion); the value returned is always one whose quaternion is bit-identical to
the stored one, so read -> write -> read is a fixed point. Non-planar quaternions (foreign
bags) use the general yaw formula atan2(2(wz + xy), 1 - 2(y^2 + z^2)).
"""
from __future__ import annotations

import heapq
import math
import os
import re
import shutil
import struct
import zlib
from collections.abc import Collection, Iterator, Mapping, Sequence
from contextlib import suppress
from dataclasses import dataclass, field
from enum import Enum
from functools import cache, cached_property
from io import BytesIO
from pathlib import Path
from types import TracebackType
from typing import Any, NamedTuple

import numpy as np
from rosbags.interfaces import (
    Connection,
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)
from rosbags.rosbag2 import Reader, ReaderError, StoragePlugin, Writer, WriterError
from rosbags.rosbag2 import storage_mcap as _rosbags_mcap
from rosbags.serde import SerdeError
from rosbags.typesys import Stores, get_typestore
from rosbags.typesys.store import Typestore

from vessel_formation.dynamics import yaw_to_quaternion
from vessel_formation.errors import BagError, ConfigError, VesselFormationError
from vessel_formation.nodes.cdr import OdometryCodec, WrenchCodec   # math/struct only

__all__ = [
    'BAG_VERSION', 'ODOMETRY', 'ROLES', 'SCENARIO_KEY', 'SCENARIO_TOPIC', 'STRING',
    'WORLD_FRAME', 'WRENCH_STAMPED', 'BagStreamWriter', 'McapScan', 'QosPreset', 'RepairResult',
    'RunBag', 'VesselTrack', 'base_frame', 'read_run_bag', 'repair_bag', 'scan_mcap', 'topic',
    'topic_plan',
    'unfinished_storage', 'write_run_bag',
]

ROLES = ('odom', 'control_wrench', 'disturbance_true', 'disturbance_estimate',
         'applied_wrench', 'disturbance_profile')
ODOMETRY = 'nav_msgs/msg/Odometry'
WRENCH_STAMPED = 'geometry_msgs/msg/WrenchStamped'
STRING = 'std_msgs/msg/String'
ROLE_TYPES: Mapping[str, str] = {
    'odom': ODOMETRY,
    'control_wrench': WRENCH_STAMPED,
    'disturbance_true': WRENCH_STAMPED,
    'disturbance_estimate': WRENCH_STAMPED,
    'applied_wrench': WRENCH_STAMPED,
    'disturbance_profile': WRENCH_STAMPED,
}
#: VesselTrack attribute holding each wrench role's (N, 3) array.
WRENCH_FIELDS: Mapping[str, str] = {
    'control_wrench': 'tau',
    'disturbance_true': 'tau_d',
    'disturbance_estimate': 'tau_hat',
    'applied_wrench': 'tau_applied',
    'disturbance_profile': 'tau_profile',
}
SCENARIO_TOPIC = '/vessel_formation/scenario'
SCENARIO_KEY = 'vessel_formation.scenario'
LAYOUT_KEY = 'vessel_formation.bag_layout'
LAYOUT_VERSION = '1'
WORLD_FRAME = 'map'
BAG_VERSION = 9
STORAGE = 'mcap'

_NAME_RE = re.compile(r'[A-Za-z][A-Za-z0-9_]*')
_TOPIC_RE = re.compile(r'/([A-Za-z][A-Za-z0-9_]*)/(' + '|'.join(ROLES) + r')')
_NS = 1_000_000_000
_MAX_STAMP_NS = 2**31 * _NS  # builtin_interfaces/Time.sec is int32
_INFINITE = QosTime(9223372036, 854775807)  # rmw's "infinite" duration, as rosbag2 writes it
#: Largest metadata.yaml and recorded scenario read [bytes]: a recorded scenario holds every
#: model inline, so it is larger than the (at most 1 MiB) scenario file it came from.
MAX_BAG_YAML_BYTES = 8 << 20


class QosPreset(str, Enum):
    """Offered QoS profile written for a topic (as ``ros2 bag record`` stores it)."""

    RELIABLE = 'reliable'
    BEST_EFFORT = 'best_effort'
    TRANSIENT_LOCAL = 'transient_local'


def _qos(reliability: QosReliability, durability: QosDurability) -> Qos:
    return Qos(QosHistory.UNKNOWN, 0, reliability, durability, _INFINITE, _INFINITE,
               QosLiveliness.AUTOMATIC, _INFINITE, False)


_QOS: Mapping[QosPreset, Qos] = {
    QosPreset.RELIABLE: _qos(QosReliability.RELIABLE, QosDurability.VOLATILE),
    QosPreset.BEST_EFFORT: _qos(QosReliability.BEST_EFFORT, QosDurability.VOLATILE),
    QosPreset.TRANSIENT_LOCAL: _qos(QosReliability.RELIABLE, QosDurability.TRANSIENT_LOCAL),
}


@cache
def _typestore() -> Typestore:
    """The ROS 2 Jazzy typestore (built once)."""
    return get_typestore(Stores.ROS2_JAZZY)


def _check_vessel_name(vessel: str, field_name: str = 'vessel') -> None:
    if not isinstance(vessel, str) or not _NAME_RE.fullmatch(vessel):
        raise ConfigError(field_name, 'vessel names must match [A-Za-z][A-Za-z0-9_]*',
                          value=vessel)


def _check_role(role: str, field_name: str = 'role') -> None:
    if role not in ROLES:
        raise ConfigError(field_name, f'unknown role; valid roles: {", ".join(ROLES)}',
                          value=role)


def topic(vessel: str, role: str) -> str:
    """Topic name of ``role`` for ``vessel``, e.g. ``topic('vessel_1', 'odom')``."""
    _check_vessel_name(vessel)
    _check_role(role)
    return f'/{vessel}/{role}'


def base_frame(vessel: str) -> str:
    """Body frame id of ``vessel`` (``<vessel>/base_link``, REP-105)."""
    _check_vessel_name(vessel)
    return f'{vessel}/base_link'


@dataclass
class VesselTrack:
    """One vessel's time series (float64 arrays, rows = samples).

    ``stamp_ns`` (N,) int64 are the odometry stamps [ns]. ``eta`` (N, 3) = x [m], y [m],
    psi [rad] in the world frame; ``nu`` (N, 3) = u, v [m/s], r [rad/s] in the body frame;
    ``tau``, ``tau_d``, ``tau_hat`` (M, 3) = commanded control wrench, true disturbance and
    estimate [N, N, N m]; at sea also ``tau_applied`` (the thrusters' wrench) and
    ``tau_profile`` (the synthetic part of tau_d). A wrench role whose stamps differ from
    ``stamp_ns`` has them in ``role_stamps[role]``; otherwise it shares ``stamp_ns``.
    """

    stamp_ns: np.ndarray
    eta: np.ndarray | None = None
    nu: np.ndarray | None = None
    tau: np.ndarray | None = None
    tau_d: np.ndarray | None = None
    tau_hat: np.ndarray | None = None
    tau_applied: np.ndarray | None = None
    tau_profile: np.ndarray | None = None
    role_stamps: dict[str, np.ndarray] = field(default_factory=dict)

    def stamps(self, role: str) -> np.ndarray:
        """Stamps [ns] of ``role``'s samples."""
        _check_role(role)
        if role == 'odom':
            return self.stamp_ns
        return self.role_stamps.get(role, self.stamp_ns)

    def roles(self) -> tuple[str, ...]:
        """Roles with data, in :data:`ROLES` order."""
        have = {'odom': self.eta is not None and self.nu is not None}
        have.update({r: getattr(self, a) is not None for r, a in WRENCH_FIELDS.items()})
        return tuple(r for r in ROLES if have[r])


@dataclass
class RunBag:
    """A run read back from a bag: per-vessel tracks and the scenario YAML (if recorded)."""

    path: Path
    tracks: dict[str, VesselTrack]
    scenario_yaml: str | None

    @cached_property
    def scenario_cfg(self) -> Any:
        """The recorded scenario parsed by the strict loader, once per bag (pure-Python YAML
        is slow: 0.3 s for a 12-vessel scenario); None if none is recorded. Callers that
        change it must copy it first. ConfigError naming the bag if it is unsafe YAML."""
        if not self.scenario_yaml:
            return None
        from vessel_formation.validate import load_yaml_text

        return load_yaml_text(self.scenario_yaml, source=f'{self.path} (recorded scenario)',
                              max_bytes=MAX_BAG_YAML_BYTES)


# ---------------------------------------------------------------------------------------------
# Validation of tracks handed to the writer

def _check_stamps(stamps: Any, where: str) -> np.ndarray:
    arr = np.asarray(stamps)
    if arr.ndim != 1 or arr.size == 0:
        raise ConfigError(where, 'stamps must be a non-empty 1-D array', value=arr.shape)
    if not np.issubdtype(arr.dtype, np.integer):
        raise ConfigError(where, 'stamps must be integer nanoseconds', value=str(arr.dtype))
    arr = arr.astype(np.int64, copy=False)
    bad = np.flatnonzero((arr < 0) | (arr >= _MAX_STAMP_NS))
    if bad.size:
        raise ConfigError(f'{where}[{bad[0]}]', 'stamp out of range [0, 2**31 s)',
                          value=int(arr[bad[0]]))
    steps = np.flatnonzero(np.diff(arr) <= 0)
    if steps.size:
        k = int(steps[0]) + 1
        raise ConfigError(f'{where}[{k}]', 'stamps must be strictly increasing',
                          value=(int(arr[k - 1]), int(arr[k])))
    return arr


def _check_series(values: Any, n: int, where: str) -> np.ndarray:
    try:
        arr = np.asarray(values, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise ConfigError(where, f'not a numeric array ({err})') from err
    if arr.shape != (n, 3):
        raise ConfigError(where, f'expected shape ({n}, 3)', value=arr.shape)
    bad = np.flatnonzero(~np.isfinite(arr).all(axis=1))
    if bad.size:
        raise ConfigError(f'{where}[{bad[0]}]', 'values must be finite',
                          value=arr[bad[0]].tolist())
    return arr


@dataclass
class _Checked:
    """Validated arrays of one vessel, ready to serialise."""

    vessel: str
    series: dict[str, tuple[np.ndarray, tuple[np.ndarray, ...]]]  # role -> (stamps, arrays)


def _validate_tracks(tracks: Mapping[str, VesselTrack]) -> list[_Checked]:
    if not isinstance(tracks, Mapping) or not tracks:
        raise ConfigError('tracks', 'need a non-empty mapping vessel name -> VesselTrack')
    out = []
    for vessel, track in tracks.items():
        where = f'tracks.{vessel}'
        _check_vessel_name(vessel, where)
        if not isinstance(track, VesselTrack):
            raise ConfigError(where, 'must be a VesselTrack', value=type(track).__name__)
        if track.eta is None or track.nu is None:
            raise ConfigError(where, 'a vessel needs odometry: eta and nu must both be given')
        for role in track.role_stamps:
            if role not in WRENCH_FIELDS:
                raise ConfigError(f'{where}.role_stamps', 'keys must be wrench roles '
                                  f'({", ".join(WRENCH_FIELDS)})', value=role)
        stamps = _check_stamps(track.stamp_ns, f'{where}.stamp_ns')
        n = stamps.size
        series = {'odom': (stamps, (_check_series(track.eta, n, f'{where}.eta'),
                                    _check_series(track.nu, n, f'{where}.nu')))}
        for role, attr in WRENCH_FIELDS.items():
            values = getattr(track, attr)
            if values is None:
                continue
            if role in track.role_stamps:
                rs = _check_stamps(track.role_stamps[role], f'{where}.role_stamps.{role}')
            else:
                rs = stamps
            series[role] = (rs, (_check_series(values, rs.size, f'{where}.{attr}'),))
        out.append(_Checked(vessel, series))
    return out


# ---------------------------------------------------------------------------------------------
# Serialisation: per topic one CDR byte template (fixed frame ids, zero covariances), into which
# each sample's fields are packed at their offsets (vessel_formation.nodes.cdr, the codecs the
# nodes publish with; the bytes are those rosbags' serializer produces for the same message).

Payloads = Iterator[tuple[int, int, bytes]]  # (stamp_ns, tie-break order, CDR bytes)


def _odom_payloads(vessel: str, order: int, stamps: np.ndarray, eta: np.ndarray,
                   nu: np.ndarray) -> Payloads:
    encode = OdometryCodec(WORLD_FRAME, base_frame(vessel)).encode
    quats = [yaw_to_quaternion(psi) for psi in eta[:, 2].tolist()]
    cols = (eta[:, 0].tolist(), eta[:, 1].tolist(), [q[0] for q in quats],
            [q[1] for q in quats], nu[:, 0].tolist(), nu[:, 1].tolist(), nu[:, 2].tolist())
    for k, x, y, qz, qw, u, v, r in zip(stamps.tolist(), *cols):
        yield k, order, encode(k, x, y, qz, qw, u, v, r)


def _wrench_payloads(vessel: str, order: int, stamps: np.ndarray,
                     tau: np.ndarray) -> Payloads:
    encode = WrenchCodec(base_frame(vessel)).encode
    cols = (tau[:, 0].tolist(), tau[:, 1].tolist(), tau[:, 2].tolist())
    for k, fx, fy, tz in zip(stamps.tolist(), *cols):
        yield k, order, encode(k, fx, fy, tz)


# ---------------------------------------------------------------------------------------------
# Writing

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


_MESSAGE_RECORD = struct.Struct('<BQHIQQ')  # opcode, length, channel, sequence, log, publish
_CHUNK_LIMIT = 2**20                            # rosbags' chunk size [bytes of records]
_CHUNK_CRC_AT = 9 + 24                          # record header, 3 x uint64, then the CRC


class _McapStorage(_rosbags_mcap.McapWriter):
    """rosbags' MCAP storage writer, plus the channel metadata rosbag2 itself writes.

    rosbag2's MCAP plugin stores two channel metadata keys, ``offered_qos_profiles`` and
    ``topic_type_hash`` (the type's RIHS01 hash, which its reader uses to match types);
    rosbags 0.11 writes only the first. This subclass writes both: the hash is the
    connection's digest, computed by rosbags from the type (the value metadata.yaml stores as
    ``type_description_hash``). :meth:`write` emits the same message record as rosbags, packed
    in one call (it runs once per message).
    """

    def add_connection(self, connection: Connection, offered_qos_profiles: str) -> None:
        meta = BytesIO()
        _rosbags_mcap.write_string(meta, 'offered_qos_profiles')
        _rosbags_mcap.write_string(meta, offered_qos_profiles)
        if connection.digest:
            _rosbags_mcap.write_string(meta, 'topic_type_hash')
            _rosbags_mcap.write_string(meta, connection.digest)
        ext = connection.ext
        encoding = getattr(ext, 'serialization_format', 'cdr')
        self.channels.append(_rosbags_mcap.Channel(connection.id, connection.msgtype,
                                                   connection.topic, encoding, meta.getvalue()))
        self.channel_stats[connection.id] = 0
        _rosbags_mcap.write_channel(self.chunk.bio, self.channels[-1], self.schemas)

    def write(self, connection: Connection, timestamp: int, data: bytes | memoryview) -> None:
        size = data.nbytes if isinstance(data, memoryview) else len(data)
        if timestamp < self.message_start_time:
            self.message_start_time = timestamp
        if timestamp > self.message_end_time:
            self.message_end_time = timestamp
        self.channel_stats[connection.id] += 1
        chunk = self.chunk
        if timestamp < chunk.message_start_time:
            chunk.message_start_time = timestamp
        if timestamp > chunk.message_end_time:
            chunk.message_end_time = timestamp
        bio = chunk.bio
        chunk.msgs[connection.id].append((timestamp, bio.tell()))
        bio.write(_MESSAGE_RECORD.pack(0x05, 22 + size, connection.id, 0, timestamp, timestamp))
        bio.write(data)
        if bio.tell() > _CHUNK_LIMIT:
            self.close_chunk()

    def close_chunk(self) -> None:
        """rosbags' chunk, with its ``uncompressed_crc`` filled in (rosbags writes 0, "no
        checksum"): readers (rosbags, the mcap libraries, rosbag2) then detect a corrupt chunk
        instead of returning flipped bytes as data."""
        crc = zlib.crc32(self.chunk.bio.getbuffer())
        start = self.bio.tell()
        super().close_chunk()
        end = self.bio.tell()
        self.bio.seek(start + _CHUNK_CRC_AT)
        self.bio.write(struct.pack('<I', crc))
        self.bio.seek(end)


class BagStreamWriter:
    """Incremental writer of one rosbag2 MCAP bag (for live recording).

    The bag grows in ``<path>.partial-<pid>/`` and appears at ``path`` only when
    :meth:`close` succeeds; leaving a ``with`` block by an exception, or :meth:`abort`,
    removes it. An existing ``path`` is refused unless ``force=True`` (it is then replaced
    only after the new bag is complete).
    """

    def __init__(self, path: str | os.PathLike[str], *, force: bool = False) -> None:
        self.path = Path(path)
        self._force = force
        if not self.path.name or self.path.name in {'.', '..'}:
            raise ConfigError('path', 'must name a bag directory', value=str(path))
        _check_target(self.path, force)
        self._partial = _partial_dir(self.path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        try:
            self._partial.mkdir()
        except FileExistsError as err:
            raise BagError(f'{self._partial}: exists already (another writer of {self.path} '
                           'in this process, or left by a crash); remove it') from err
        self._writer: Writer | None = Writer(self._partial / self.path.name,
                                             version=BAG_VERSION,
                                             storage_plugin=StoragePlugin.MCAP)
        # our storage class (topic_type_hash), for this writer only
        self._writer.STORAGE_PLUGINS = {**Writer.STORAGE_PLUGINS,  # type: ignore[misc]
                                        StoragePlugin.MCAP: _McapStorage}
        try:
            self._writer.open()
        except BaseException:
            self._writer = None
            _remove(self._partial)
            raise
        self._topics: dict[str, tuple[Connection, str]] = {}

    # -- setup --------------------------------------------------------------------------------
    def add_topic(self, topic: str, msgtype: str, qos: QosPreset | str | None = None) -> None:
        """Register ``topic`` of ``msgtype`` (e.g. ``nav_msgs/msg/Odometry``).

        ``qos`` names the offered profile (:class:`QosPreset`; default ``reliable``, volatile).
        """
        writer = self._open_writer()
        if not isinstance(topic, str) or not topic.startswith('/'):
            raise ConfigError('topic', 'must be an absolute topic name', value=topic)
        if topic in self._topics:
            raise BagError(f'{self.path}: topic {topic} added twice')
        if msgtype not in _typestore().types:
            raise ConfigError(f'topics.{topic}.msgtype',
                              'unknown message type (not in the ROS 2 Jazzy typestore)',
                              value=msgtype)
        try:
            preset = QosPreset(QosPreset.RELIABLE if qos is None else qos)
        except ValueError as err:
            raise ConfigError(f'topics.{topic}.qos', 'unknown QoS profile; valid: '
                              + ', '.join(p.value for p in QosPreset), value=qos) from err
        conn = writer.add_connection(topic, msgtype, typestore=_typestore(),
                                     serialization_format='cdr',
                                     offered_qos_profiles=[_QOS[preset]])
        self._topics[topic] = (conn, msgtype)

    def add_topic_definition(self, topic: str, msgtype: str, *, msgdef: str, rihs01: str,
                             qos_profiles: Sequence[Qos] = (),
                             serialization_format: str = 'cdr') -> None:
        """Register ``topic`` with an explicit message definition, hash and offered QoS.

        For copying topics of any type from another bag (:func:`repair_bag`): ``msgdef`` is
        the rosbag2 message definition text (``ros2msg`` or ``ros2idl``), ``rihs01`` its
        ``RIHS01_...`` type hash. Messages are then written as CDR bytes.
        """
        writer = self._open_writer()
        if not isinstance(topic, str) or not topic.startswith('/'):
            raise ConfigError('topic', 'must be an absolute topic name', value=topic)
        if topic in self._topics:
            raise BagError(f'{self.path}: topic {topic} added twice')
        if not isinstance(rihs01, str) or not rihs01.startswith('RIHS01_'):
            raise ConfigError(f'topics.{topic}.rihs01', 'must be a RIHS01_ type hash',
                              value=rihs01)
        try:
            conn = writer.add_connection(topic, msgtype, msgdef=msgdef, rihs01=rihs01,
                                         serialization_format=serialization_format,
                                         offered_qos_profiles=list(qos_profiles))
        except WriterError as err:
            raise BagError(f'{self.path}: cannot add topic {topic} ({msgtype}): {err}') from err
        self._topics[topic] = (conn, msgtype)

    def set_custom_data(self, key: str, value: str) -> None:
        """Store ``key: value`` in metadata.yaml ``custom_data``."""
        if not isinstance(key, str) or not isinstance(value, str):
            raise ConfigError('custom_data', 'keys and values must be strings',
                              value=(key, type(value).__name__))
        self._open_writer().set_custom_data(key, value)

    # -- data ---------------------------------------------------------------------------------
    def write(self, topic: str, stamp_ns: int, msg_or_cdr_bytes: object) -> None:
        """Write one message (a typestore message object or CDR bytes) with log time stamp_ns."""
        writer = self._open_writer()
        try:
            conn, msgtype = self._topics[topic]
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
        writer.write(conn, int(stamp_ns), data)

    def _write_payloads(self, streams: list[tuple[str, Payloads]]) -> None:
        """Write several stamp-ordered streams merged by (stamp, order)."""
        writer = self._open_writer()
        conns = [self._topics[name][0] for name, _ in streams]
        write = writer.write
        for stamp, order, data in heapq.merge(*(s for _, s in streams)):
            write(conns[order], stamp, data)

    # -- finish -------------------------------------------------------------------------------
    def close(self) -> Path:
        """Finish the bag and move it to ``path``; returns ``path``. Idempotent."""
        if self._writer is None:
            return self.path
        writer, self._writer = self._writer, None
        try:
            writer.close()
        except BaseException as err:
            with suppress(Exception):
                writer.abort()
            _remove(self._partial)
            if isinstance(err, (WriterError, OSError)):
                raise BagError(f'{self.path}: could not finish the bag: {err}') from err
            raise
        self._commit()
        return self.path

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

    def _open_writer(self) -> Writer:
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
_ODOM_COLS = (0, 1, 3, 4, 5, 6, 43, 44, 48)  # position x y; orientation x y z w; u v; r
_ODOM_DOUBLES = 85                            # pose 7 + cov 36, twist 6 + cov 36
_WRENCH_COLS = (0, 1, 5)                      # force x y; torque z
_WRENCH_DOUBLES = 6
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
        for s, n in zip(self.start.tolist(), self.length.tolist()):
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
    cols, count = ((_ODOM_COLS, _ODOM_DOUBLES) if msgtype == ODOMETRY
                   else (_WRENCH_COLS, _WRENCH_DOUBLES))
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

_MAGIC = b'\x89MCAP0\r\n'
_RECORD = struct.Struct('<BQ')              # opcode, body length
_CHUNK_HEAD = struct.Struct('<QQQII')       # start, end, uncompressed size, crc, len(compr.)
_U64 = struct.Struct('<Q')


def _scan_payloads(reader: Reader, wanted: Mapping[str, str],
                   conns: Sequence[Connection]) -> dict[str, _Payloads] | None:
    """CDR payloads of the ``wanted`` topics (topic -> type), in log-time order."""
    storages = getattr(getattr(reader, 'storage', None), 'storages', None) or []
    paths = [Path(str(getattr(s, 'path', ''))) for s in storages]
    if len(paths) != 1 or paths[0].suffix != '.mcap' or not paths[0].is_file():
        return None
    data = paths[0].read_bytes()
    if data[:8] != _MAGIC:
        return None
    buf = np.frombuffer(data, dtype=np.uint8)
    schemas: dict[int, str] = {}
    channels: dict[int, tuple[str, int]] = {}
    index: dict[int, list[tuple[np.ndarray, int, int]]] = {}   # channel -> (entries, chunk)
    chunk: tuple[int, int] | None = None              # records region of the last chunk
    pos, size = 8, len(data)
    try:
        while True:
            if pos + 9 > size:
                return None
            op, length = _RECORD.unpack_from(data, pos)
            body, nxt = pos + 9, pos + 9 + length
            if nxt > size:
                return None
            if op == 0x06:                            # chunk
                *_, clen = _CHUNK_HEAD.unpack_from(data, body)
                if clen:
                    return None                       # compressed: leave it to rosbags
                (rlen,) = _U64.unpack_from(data, body + 32)
                chunk = (body + 40, body + 40 + rlen)
                if chunk[1] > nxt:
                    return None
                crc = _CHUNK_HEAD.unpack_from(data, body)[3]
                if crc and zlib.crc32(memoryview(data)[chunk[0]:chunk[1]]) != crc:
                    return None                       # corrupt: rosbags' reader names it
            elif op == 0x07:                          # message index of the last chunk
                cid, nbytes = struct.unpack_from('<HI', data, body)
                if chunk is None or nbytes % 16 or body + 6 + nbytes > nxt:
                    return None
                entries = np.frombuffer(data, dtype='<u8', count=nbytes // 8,
                                        offset=body + 6).reshape(-1, 2)
                index.setdefault(cid, []).append((entries, *chunk))
            elif op == 0x03:                          # schema
                sid, nlen = struct.unpack_from('<HI', data, body)
                schemas[sid] = data[body + 6:body + 6 + nlen].decode()
            elif op == 0x04:                          # channel
                cid, sid, tlen = struct.unpack_from('<HHI', data, body)
                channels[cid] = (data[body + 8:body + 8 + tlen].decode(), sid)
            elif op == 0x05:
                return None                           # messages outside chunks
            elif op == 0x02:                          # footer
                break
            pos = nxt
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
            if m := _TOPIC_RE.fullmatch(name):
                entry = plan.setdefault(m.group(1), {})
                if m.group(2) in roles:
                    entry[m.group(2)] = name
    else:
        for vessel, mapping in topics.items():
            entry = plan.setdefault(vessel, {})
            for role, name in mapping.items():
                if name not in bag_topics:
                    raise BagError(f'{path}: topic {name} (role {role} of vessel {vessel}) '
                                   'is not in the bag')
                if role in roles:
                    entry[role] = name
            if _NAME_RE.fullmatch(vessel):
                for role in roles:
                    if role not in entry and role not in mapping \
                            and f'/{vessel}/{role}' in bag_topics:
                        entry[role] = f'/{vessel}/{role}'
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
            _check_role(role, f'topics.{vessel}.{role}')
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
            _check_role(role, 'roles')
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


def _check_metadata(path: Path) -> None:
    """Refuse a hostile ``metadata.yaml`` before rosbags parses it: larger than
    ``validate.MAX_YAML_BYTES``, not safe YAML (alias bombs, deep nesting), or storage files
    (``relative_file_paths``) that are not plain file names of regular files inside the bag
    directory (``../../etc/passwd``, absolute paths, symbolic links leading out)."""
    from vessel_formation.validate import load_yaml_text, read_text_file

    meta_path = path / 'metadata.yaml'
    try:
        text = read_text_file(meta_path, what='metadata.yaml', max_bytes=MAX_BAG_YAML_BYTES)
        meta = load_yaml_text(text, source=str(meta_path), what='metadata.yaml',
                              max_bytes=MAX_BAG_YAML_BYTES)
    except ConfigError as err:
        raise BagError(f'{err} ({_repair_hint(path)})') from err
    info = meta.get('rosbag2_bagfile_information') if isinstance(meta, Mapping) else None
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


# ---------------------------------------------------------------------------------------------
# Recovery of unfinished bags
#
# A writer that is killed leaves ``<path>.partial-<pid>/<name>/<name>.mcap`` without
# metadata.yaml, and the MCAP file without its summary and footer; its last record (usually a
# chunk or a message index) may be cut short. rosbags writes chunks of about 1 MiB whole, so
# the file holds every chunk completed before the kill. :func:`scan_mcap` reads such a file
# record by record (the ``mcap`` library parses the records), keeps every complete message
# (also those of a chunk cut short, when it is uncompressed) and stops at the first incomplete
# record; :func:`repair_bag` writes them into a proper bag.

_OPCODES = {0x01: 'header', 0x02: 'footer', 0x03: 'schema', 0x04: 'channel', 0x05: 'message',
            0x06: 'chunk', 0x07: 'message index', 0x08: 'chunk index', 0x09: 'attachment',
            0x0A: 'attachment index', 0x0B: 'statistics', 0x0C: 'metadata',
            0x0D: 'metadata index', 0x0E: 'summary offset', 0x0F: 'data end'}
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


def _scan_records(scan: McapScan, view: memoryview, pos: int, end: int, *, base: int,
                  where: str) -> None:
    """Records of ``view[pos:end]`` (a chunk's records, or the file's data section)."""
    from mcap.records import Channel as McapChannel
    from mcap.records import Schema as McapSchema

    while pos < end:
        if pos + 9 > end:
            scan.problems.append(f'{where}: incomplete record header at byte {base + pos}')
            return
        op, length = _RECORD.unpack_from(view, pos)
        body, nxt = pos + 9, pos + 9 + length
        if nxt > end:
            name = _OPCODES.get(op, f'opcode 0x{op:02x}')
            scan.problems.append(f'{where}: incomplete {name} record at byte {base + pos} '
                                 f'({end - body} of {length} bytes)')
            return
        try:
            if op == 0x05:
                if length < 22:
                    raise ValueError('shorter than a message header')
                cid, _, log_time = struct.unpack_from('<HIQ', view, body)
                scan.messages.append((cid, log_time, view[body + 22:nxt]))
            elif op == 0x03:
                s = McapSchema.read(_mcap_stream(view[body:nxt]))
                scan.schemas[s.id] = (s.name, s.encoding, bytes(s.data).decode())
            elif op == 0x04:
                c = McapChannel.read(_mcap_stream(view[body:nxt]))
                scan.channels[c.id] = (c.topic, c.schema_id, c.message_encoding,
                                       dict(c.metadata))
        except Exception as err:  # noqa: BLE001 (a malformed record: report, skip it)
            scan.problems.append(f'{where}: malformed {_OPCODES.get(op, "record")} record at '
                                 f'byte {base + pos} ({type(err).__name__}: {err}); skipped')
        pos = nxt


def _scan_chunk(scan: McapScan, view: memoryview, pos: int, end: int) -> None:
    """One chunk record at ``pos`` (complete when ``end`` is its end, else cut short)."""
    from mcap.records import Chunk
    from mcap.stream_reader import get_chunk_data_stream

    body = pos + 9
    (length,) = _U64.unpack_from(view, pos + 1)
    where = f'chunk at byte {pos}'
    if body + length <= end:                      # complete: the mcap library decodes it
        try:
            chunk = Chunk.read(_mcap_stream(view[body:body + length]))
            stream, size = get_chunk_data_stream(chunk, validate_crc=True)
            if size != chunk.uncompressed_size:
                raise ValueError(f'{size} bytes of records, the chunk says '
                                 f'{chunk.uncompressed_size}')
            records = memoryview(stream.read(size)) if size else memoryview(b'')
        except Exception as err:  # noqa: BLE001 (any decoder failure: skip this chunk)
            scan.problems.append(f'{where}: unreadable ({type(err).__name__}: {err}); '
                                 'its messages are skipped')
            return
        _scan_records(scan, records, 0, len(records), base=0, where=f'{where} (inside)')
        return
    if body + 32 > end:
        scan.problems.append(f'{where}: cut short in its header; nothing in it is complete')
        return
    *_, clen = _CHUNK_HEAD.unpack_from(view, body)
    if clen:
        scan.problems.append(f'{where}: compressed and cut short; its messages are lost')
        return
    start = body + 40
    records_end = start + _U64.unpack_from(view, body + 32)[0]
    _scan_records(scan, view, start, min(end, records_end), base=0,
                  where=f'{where} (cut short)')


def _scan_summary(scan: McapScan, view: memoryview, pos: int) -> None:
    """Schemas and channels of the summary section that the data section did not yield (they
    were in a chunk that is corrupt): the messages of the intact chunks keep their topics."""
    known_schemas, known_channels = set(scan.schemas), set(scan.channels)
    while pos + 9 <= scan.size:
        op, length = _RECORD.unpack_from(view, pos)
        nxt = pos + 9 + length
        if op == 0x02 or nxt > scan.size:         # footer, or a cut-short summary
            return
        if op in (0x03, 0x04):
            probe = McapScan(path=scan.path, size=scan.size)
            _scan_records(probe, view, pos, nxt, base=0, where='summary')
            for sid, schema in probe.schemas.items():
                if sid not in known_schemas:
                    scan.schemas[sid] = schema
            for cid, channel in probe.channels.items():
                if cid not in known_channels:
                    scan.channels[cid] = channel
        pos = nxt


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
    if data[:8] != _MAGIC:
        raise BagError(f'{path}: not an MCAP file (no MCAP magic at the start)')
    view = memoryview(data)
    scan = McapScan(path=path, size=len(data))
    pos = 8
    while True:
        if pos >= scan.size:
            scan.problems.append(f'file ends at byte {scan.size} without the MCAP footer')
            break
        if pos + 9 > scan.size:
            scan.problems.append(f'incomplete record header at byte {pos} (file ends at '
                                 f'{scan.size})')
            break
        op, length = _RECORD.unpack_from(view, pos)
        nxt = pos + 9 + length
        if op == 0x06:
            _scan_chunk(scan, view, pos, scan.size)
            if nxt > scan.size:
                scan.problems.append(f'file ends at byte {scan.size} inside the chunk at '
                                     f'byte {pos}')
                break
        elif nxt > scan.size:
            name = _OPCODES.get(op, f'opcode 0x{op:02x}')
            scan.problems.append(f'incomplete {name} record at byte {pos} (file ends at '
                                 f'{scan.size})')
            break
        elif op in (0x03, 0x04, 0x05):
            _scan_records(scan, view, pos, nxt, base=0, where='data section')
        elif op == 0x0C:
            with suppress(Exception):             # only a copy of metadata.yaml: optional
                meta = Metadata.read(_mcap_stream(view[pos + 9:nxt]))
                if meta.name == 'rosbag2':
                    scan.rosbag2_metadata = meta.metadata.get('serialized_metadata')
        elif op == 0x0F:                          # data end: the summary follows
            scan.complete = True
            _scan_summary(scan, view, nxt)
            break
        elif op == 0x02:
            scan.complete = True
            break
        pos = nxt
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
