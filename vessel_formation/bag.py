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
close; a failure leaves neither ``path`` nor the partial directory behind.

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
from collections.abc import Callable, Iterator, Mapping
from contextlib import suppress
from dataclasses import dataclass, field
from enum import Enum
from functools import cache
from pathlib import Path
from types import TracebackType
from typing import Any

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
from rosbags.serde import SerdeError
from rosbags.typesys import Stores, get_typestore
from rosbags.typesys.store import Typestore

from vessel_formation.dynamics import yaw_to_quaternion
from vessel_formation.errors import BagError, ConfigError, VesselFormationError

__all__ = [
    'BAG_VERSION', 'ODOMETRY', 'ROLES', 'SCENARIO_KEY', 'SCENARIO_TOPIC', 'STRING',
    'WORLD_FRAME', 'WRENCH_STAMPED', 'BagStreamWriter', 'QosPreset', 'RunBag', 'VesselTrack',
    'base_frame', 'read_run_bag', 'topic', 'write_run_bag',
]

ROLES = ('odom', 'control_wrench', 'disturbance_true', 'disturbance_estimate')
ODOMETRY = 'nav_msgs/msg/Odometry'
WRENCH_STAMPED = 'geometry_msgs/msg/WrenchStamped'
STRING = 'std_msgs/msg/String'
ROLE_TYPES: Mapping[str, str] = {
    'odom': ODOMETRY,
    'control_wrench': WRENCH_STAMPED,
    'disturbance_true': WRENCH_STAMPED,
    'disturbance_estimate': WRENCH_STAMPED,
}
#: VesselTrack attribute holding each wrench role's (N, 3) array.
WRENCH_FIELDS: Mapping[str, str] = {
    'control_wrench': 'tau',
    'disturbance_true': 'tau_d',
    'disturbance_estimate': 'tau_hat',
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
    ``tau``, ``tau_d``, ``tau_hat`` (M, 3) = applied control wrench, true disturbance and
    estimate [N, N, N m]. A wrench role whose stamps differ from ``stamp_ns`` has them in
    ``role_stamps[role]``; otherwise it shares ``stamp_ns``.
    """

    stamp_ns: np.ndarray
    eta: np.ndarray | None = None
    nu: np.ndarray | None = None
    tau: np.ndarray | None = None
    tau_d: np.ndarray | None = None
    tau_hat: np.ndarray | None = None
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
# Serialisation: one prototype message per topic, mutated and serialised per sample (safe: the
# bytes are produced before the next mutation).

Payloads = Iterator[tuple[int, int, memoryview]]  # (stamp_ns, tie-break order, CDR bytes)


def _split_stamps(stamps: np.ndarray) -> tuple[list[int], list[int], list[int]]:
    sec, nsec = np.divmod(stamps, _NS)
    return stamps.tolist(), sec.tolist(), nsec.tolist()


def _odom_payloads(vessel: str, order: int, stamps: np.ndarray, eta: np.ndarray,
                   nu: np.ndarray) -> Payloads:
    ts = _typestore()
    t = ts.types
    zero_cov = np.zeros(36)
    msg = t[ODOMETRY](
        header=t['std_msgs/msg/Header'](
            stamp=t['builtin_interfaces/msg/Time'](sec=0, nanosec=0), frame_id=WORLD_FRAME),
        child_frame_id=base_frame(vessel),
        pose=t['geometry_msgs/msg/PoseWithCovariance'](
            pose=t['geometry_msgs/msg/Pose'](
                position=t['geometry_msgs/msg/Point'](x=0.0, y=0.0, z=0.0),
                orientation=t['geometry_msgs/msg/Quaternion'](x=0.0, y=0.0, z=0.0, w=1.0)),
            covariance=zero_cov),
        twist=t['geometry_msgs/msg/TwistWithCovariance'](
            twist=t['geometry_msgs/msg/Twist'](
                linear=t['geometry_msgs/msg/Vector3'](x=0.0, y=0.0, z=0.0),
                angular=t['geometry_msgs/msg/Vector3'](x=0.0, y=0.0, z=0.0)),
            covariance=zero_cov))
    stamp, pos = msg.header.stamp, msg.pose.pose.position
    quat, lin, ang = msg.pose.pose.orientation, msg.twist.twist.linear, msg.twist.twist.angular
    quats = [yaw_to_quaternion(psi) for psi in eta[:, 2].tolist()]
    cols = (eta[:, 0].tolist(), eta[:, 1].tolist(), [q[0] for q in quats],
            [q[1] for q in quats], nu[:, 0].tolist(), nu[:, 1].tolist(), nu[:, 2].tolist())
    serialize = ts.serialize_cdr
    for k, sec, nsec, x, y, qz, qw, u, v, r in zip(*_split_stamps(stamps), *cols):
        stamp.sec, stamp.nanosec = sec, nsec
        pos.x, pos.y, quat.z, quat.w = x, y, qz, qw
        lin.x, lin.y, ang.z = u, v, r
        yield k, order, serialize(msg, ODOMETRY)


def _wrench_payloads(vessel: str, order: int, stamps: np.ndarray,
                     tau: np.ndarray) -> Payloads:
    ts = _typestore()
    t = ts.types
    vec = t['geometry_msgs/msg/Vector3']
    msg = t[WRENCH_STAMPED](
        header=t['std_msgs/msg/Header'](
            stamp=t['builtin_interfaces/msg/Time'](sec=0, nanosec=0),
            frame_id=base_frame(vessel)),
        wrench=t['geometry_msgs/msg/Wrench'](force=vec(x=0.0, y=0.0, z=0.0),
                                             torque=vec(x=0.0, y=0.0, z=0.0)))
    stamp, force, torque = msg.header.stamp, msg.wrench.force, msg.wrench.torque
    serialize = ts.serialize_cdr
    cols = (tau[:, 0].tolist(), tau[:, 1].tolist(), tau[:, 2].tolist())
    for k, sec, nsec, fx, fy, tz in zip(*_split_stamps(stamps), *cols):
        stamp.sec, stamp.nanosec = sec, nsec
        force.x, force.y, torque.z = fx, fy, tz
        yield k, order, serialize(msg, WRENCH_STAMPED)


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
        raise BagError(f'{path}: exists already, not overwriting (pass force=True to replace)')
    if not _is_replaceable(path):
        raise BagError(f'{path}: exists and is not a bag directory (no metadata.yaml); '
                       'refusing to replace it even with force=True')


def _remove(path: Path) -> None:
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path, ignore_errors=True)
    elif path.exists() or path.is_symlink():
        path.unlink(missing_ok=True)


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


def _plan(path: Path, bag_topics: Mapping[str, set[str]],
          topics: Mapping[str, Mapping[str, str]] | None) -> dict[str, dict[str, str]]:
    """Vessel -> role -> topic to read, checked against the bag's topics and types."""
    plan: dict[str, dict[str, str]] = {}
    if topics is None:
        for name in sorted(bag_topics):
            if m := _TOPIC_RE.fullmatch(name):
                plan.setdefault(m.group(1), {})[m.group(2)] = name
    else:
        for vessel, roles in topics.items():
            entry = plan.setdefault(vessel, {})
            for role, name in roles.items():
                if name not in bag_topics:
                    raise BagError(f'{path}: topic {name} (role {role} of vessel {vessel}) '
                                   'is not in the bag')
                entry[role] = name
            if _NAME_RE.fullmatch(vessel):
                for role in ROLES:
                    if role not in entry and f'/{vessel}/{role}' in bag_topics:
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


def _check_increasing(path: Path, name: str, stamps: np.ndarray) -> None:
    steps = np.flatnonzero(np.diff(stamps) <= 0)
    if steps.size:
        k = int(steps[0]) + 1
        raise BagError(f'{path}: topic {name}: header stamps not strictly increasing at '
                       f'message {k} ({int(stamps[k - 1])} -> {int(stamps[k])} ns)')


def _read(reader: Reader, path: Path,
          topics: Mapping[str, Mapping[str, str]] | None) -> RunBag:
    bag_topics: dict[str, set[str]] = {}
    for conn in reader.connections:
        bag_topics.setdefault(conn.topic, set()).add(conn.msgtype)
    plan = _plan(path, bag_topics, topics)
    wanted = {name: ROLE_TYPES[role] for entry in plan.values() for role, name in entry.items()}
    if SCENARIO_TOPIC in bag_topics:
        if bag_topics[SCENARIO_TOPIC] != {STRING}:
            raise BagError(f'{path}: topic {SCENARIO_TOPIC} has type '
                           f'{", ".join(sorted(bag_topics[SCENARIO_TOPIC]))}, expected {STRING}')
        wanted[SCENARIO_TOPIC] = STRING
    extract = {ODOMETRY: _odom_row, WRENCH_STAMPED: _wrench_row, STRING: _string_row}
    rows: dict[str, list[Any]] = {name: [] for name in wanted}
    sinks: dict[int, tuple[Callable[[Any], None], Callable[[Any], Any], str]] = {}
    conns: list[Connection] = []
    for conn in reader.connections:
        if conn.topic in wanted:
            conns.append(conn)
            sinks[conn.id] = (rows[conn.topic].append, extract[conn.msgtype], conn.msgtype)
    deserialize = _typestore().deserialize_cdr
    for conn, _, raw in reader.messages(connections=conns):
        append, row, msgtype = sinks[conn.id]
        append(row(deserialize(raw, msgtype)))

    arrays: dict[str, np.ndarray] = {}
    for name, found in rows.items():
        if name == SCENARIO_TOPIC:
            continue
        width = 11 if wanted[name] == ODOMETRY else 5
        arr = np.array(found, dtype=np.float64).reshape(-1, width)
        _check_increasing(path, name, _stamps_of(arr))
        arrays[name] = arr
    tracks: dict[str, VesselTrack] = {}
    for vessel, entry in plan.items():
        odom = arrays[entry['odom']]
        if odom.shape[0] == 0:
            raise BagError(f'{path}: vessel {vessel} has no odometry messages on '
                           f'{entry["odom"]}')
        stamps = _stamps_of(odom)
        psi = _yaw(odom[:, 4], odom[:, 5], odom[:, 6], odom[:, 7])
        track = VesselTrack(stamp_ns=stamps,
                            eta=np.column_stack((odom[:, 2], odom[:, 3], psi)),
                            nu=np.ascontiguousarray(odom[:, 8:11]))
        for role, attr in WRENCH_FIELDS.items():
            if role not in entry:
                continue
            arr = arrays[entry[role]]
            setattr(track, attr, np.ascontiguousarray(arr[:, 2:5]))
            role_stamps = _stamps_of(arr)
            if not np.array_equal(role_stamps, stamps):
                track.role_stamps[role] = role_stamps
        tracks[vessel] = track
    scenario = rows.get(SCENARIO_TOPIC)
    if scenario:
        scenario_yaml: str | None = scenario[0]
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


def read_run_bag(path: str | os.PathLike[str], *,
                 topics: Mapping[str, Mapping[str, str]] | None = None) -> RunBag:
    """Read a run bag into per-vessel arrays (see the module docstring for the layout).

    Vessels are found from topics ``/<vessel>/<role>``. ``topics`` overrides the topic of
    any role per vessel for foreign bags, e.g. ``{'boat': {'odom': '/boat/odometry/filtered',
    'control_wrench': '/boat/cmd_wrench'}}``; only the vessels it names are then read, and
    roles it leaves out default to ``/<vessel>/<role>`` when present. The bag is opened
    read-only. Raises :class:`BagError` naming the path or topic.
    """
    _check_topics_arg(topics)
    path = Path(path)
    if not path.exists():
        raise BagError(f'{path}: no such bag directory')
    if not path.is_dir():
        raise BagError(f'{path}: not a bag directory (a rosbag2 bag is a directory holding '
                       'metadata.yaml and the .mcap file)')
    if not (path / 'metadata.yaml').is_file():
        raise BagError(f'{path}: not a bag directory (no metadata.yaml)')
    try:
        with Reader(path) as reader:
            return _read(reader, path, topics)
    except VesselFormationError:
        raise
    except (ReaderError, SerdeError, OSError, struct.error, EOFError, ValueError, KeyError,
            IndexError, TypeError, AssertionError) as err:
        raise BagError(f'{path}: cannot read bag: {type(err).__name__}: {err}') from err
