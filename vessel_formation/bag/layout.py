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

from collections.abc import Mapping
from dataclasses import dataclass, field
from functools import cache, cached_property
from pathlib import Path
from typing import Any

import numpy as np
from rosbags.interfaces import (
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)
from rosbags.typesys import Stores, get_typestore
from rosbags.typesys.store import Typestore

from vessel_formation.errors import ConfigError
from vessel_formation.wire.names import (
    ROLES,
    WRENCH_FIELDS,
    check_role,
    check_vessel_name,
)
from vessel_formation.wire.qos import QosPreset

SCENARIO_KEY = 'vessel_formation.scenario'
#: wall time [ns since the epoch] of the first and last message a live recorder wrote
WALL_FIRST_KEY = 'vessel_formation.wall_first_ns'
WALL_LAST_KEY = 'vessel_formation.wall_last_ns'
LAYOUT_KEY = 'vessel_formation.bag_layout'
LAYOUT_VERSION = '1'
BAG_VERSION = 9
STORAGE = 'mcap'

_NS = 1_000_000_000
_MAX_STAMP_NS = 2**31 * _NS  # builtin_interfaces/Time.sec is int32
_INFINITE = QosTime(9223372036, 854775807)  # rmw's "infinite" duration, as rosbag2 writes it
#: Largest metadata.yaml and recorded scenario read [bytes]: a recorded scenario holds every
#: model inline, so it is larger than the (at most 1 MiB) scenario file it came from.
MAX_BAG_YAML_BYTES = 8 << 20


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
        check_role(role)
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
        check_vessel_name(vessel, where)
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


