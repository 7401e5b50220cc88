"""Round trips and failure modes of the rosbag2 MCAP bag module (all in tmp_path)."""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from rosbags.typesys import Stores, get_typestore

from vessel_formation.bag import BagStreamWriter, VesselTrack, read_run_bag, write_run_bag
from vessel_formation.errors import BagError, ConfigError
from vessel_formation.wire.names import SCENARIO_TOPIC, topic

T0 = 1_700_000_000 * 10**9  # a realistic epoch stamp [ns]
DT = 10_000_000  # 100 Hz
SCENARIO = 'name: triangle\nvessels: [vessel_1, vessel_2]\nnote: "ψ wraps, ±π"\n'
TS = get_typestore(Stores.ROS2_JAZZY)


def make_tracks(n: int = 200, vessels: int = 2, seed: int = 0) -> dict[str, VesselTrack]:
    """Random tracks with psi a random walk wrapped into (-pi, pi)."""
    rng = np.random.default_rng(seed)
    tracks = {}
    for i in range(vessels):
        stamps = T0 + DT * np.arange(n, dtype=np.int64) + 7  # odd nanoseconds on purpose
        psi = np.cumsum(rng.normal(0.0, 0.05, n)) + rng.uniform(-3.0, 3.0)
        psi = (psi + np.pi) % (2 * np.pi) - np.pi
        eta = np.column_stack((rng.normal(50.0, 20.0, n), rng.normal(50.0, 20.0, n), psi))
        tracks[f'vessel_{i + 1}'] = VesselTrack(
            stamp_ns=stamps, eta=eta, nu=rng.normal(size=(n, 3)), tau=rng.normal(size=(n, 3)),
            tau_d=rng.normal(size=(n, 3)), tau_hat=rng.normal(size=(n, 3)))
    return tracks


def leftovers(tmp_path: Path) -> list[Path]:
    return sorted(p for p in tmp_path.iterdir() if '.partial-' in p.name
                  or '.replaced-' in p.name)


def assert_tracks_equal(got: VesselTrack, want: VesselTrack, *, psi_exact: bool) -> None:
    np.testing.assert_array_equal(got.stamp_ns, want.stamp_ns)
    assert got.stamp_ns.dtype == np.int64
    np.testing.assert_array_equal(got.eta[:, :2], want.eta[:, :2])
    if psi_exact:
        np.testing.assert_array_equal(got.eta[:, 2], want.eta[:, 2])
    else:
        # A yaw quaternion fixes psi only to within one ulp (see bag module docstring).
        assert np.max(np.abs(got.eta[:, 2] - want.eta[:, 2])) <= np.spacing(np.pi)
    for attr in ('nu', 'tau', 'tau_d', 'tau_hat'):
        np.testing.assert_array_equal(getattr(got, attr), getattr(want, attr), err_msg=attr)
    assert got.role_stamps.keys() == want.role_stamps.keys()


@pytest.fixture
def run_bag(tmp_path: Path) -> tuple[Path, dict[str, VesselTrack]]:
    tracks = make_tracks()
    return write_run_bag(tmp_path / 'run', tracks, scenario_yaml=SCENARIO), tracks


def test_topic_names() -> None:
    assert topic('vessel_1', 'odom') == '/vessel_1/odom'
    with pytest.raises(ConfigError, match='valid roles'):
        topic('vessel_1', 'odometry')
    with pytest.raises(ConfigError, match='vessel'):
        topic('1vessel', 'odom')


def test_core_does_not_import_rclpy() -> None:
    code = 'import sys, vessel_formation.bag; sys.exit("rclpy" in sys.modules)'
    assert subprocess.run([sys.executable, '-c', code], check=False).returncode == 0


def test_round_trip(run_bag: tuple[Path, dict[str, VesselTrack]], tmp_path: Path) -> None:
    path, tracks = run_bag
    before = {p.name: p.read_bytes() for p in path.iterdir()}
    got = read_run_bag(path)
    assert {p.name: p.read_bytes() for p in path.iterdir()} == before  # input untouched
    assert sorted(before) == ['metadata.yaml', 'run.mcap']
    assert got.path == path and got.scenario_yaml == SCENARIO
    assert list(got.tracks) == list(tracks)
    for vessel, want in tracks.items():
        assert_tracks_equal(got.tracks[vessel], want, psi_exact=False)
        assert np.all(np.abs(got.tracks[vessel].eta[:, 2]) < np.pi)
    # What was read is a fixed point: writing it again and reading gives identical arrays.
    again = read_run_bag(write_run_bag(tmp_path / 'again', got.tracks, scenario_yaml=SCENARIO))
    for vessel, first in got.tracks.items():
        assert_tracks_equal(again.tracks[vessel], first, psi_exact=True)


def test_psi_beyond_pi_comes_back_continuous(tmp_path: Path) -> None:
    tracks = make_tracks(n=300, vessels=1)
    psi = np.linspace(-2.0, 11.0, 300)  # continuous, crosses +pi several times
    tracks['vessel_1'].eta[:, 2] = psi
    got = read_run_bag(write_run_bag(tmp_path / 'b', tracks, scenario_yaml=None))
    np.testing.assert_allclose(got.tracks['vessel_1'].eta[:, 2], psi, rtol=0, atol=1e-14)
    psi[0] = 4.0  # starts beyond pi: the read series starts at 4 - 2 pi
    tracks['vessel_1'].eta[:, 2] = psi
    got = read_run_bag(write_run_bag(tmp_path / 'c', tracks, scenario_yaml=None))
    assert got.tracks['vessel_1'].eta[0, 2] == pytest.approx(4.0 - 2 * np.pi, abs=1e-14)


def test_per_role_stamps_and_missing_roles(tmp_path: Path) -> None:
    tracks = make_tracks(n=100, vessels=1)
    track = tracks['vessel_1']
    track.tau_d = None
    track.tau_hat = track.tau_hat[::2]
    track.role_stamps['disturbance_estimate'] = track.stamp_ns[::2] + 3
    path = write_run_bag(tmp_path / 'b', tracks, scenario_yaml=None)
    got = read_run_bag(path).tracks['vessel_1']
    assert got.tau_d is None
    np.testing.assert_array_equal(got.tau_hat, track.tau_hat)
    np.testing.assert_array_equal(got.stamps('disturbance_estimate'), track.stamp_ns[::2] + 3)
    assert 'control_wrench' not in got.role_stamps  # shares the odometry stamps
    meta = yaml.safe_load((path / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    names = {t['topic_metadata']['name'] for t in meta['topics_with_message_count']}
    assert names == {'/vessel_1/odom', '/vessel_1/control_wrench',
                     '/vessel_1/disturbance_estimate'}


def test_refuses_overwrite_and_force_replaces(tmp_path: Path) -> None:
    path = write_run_bag(tmp_path / 'b', make_tracks(seed=1), scenario_yaml='old: 1\n')
    with pytest.raises(BagError, match=str(path)):
        write_run_bag(path, make_tracks(seed=2), scenario_yaml='new: 1\n')
    assert read_run_bag(path).scenario_yaml == 'old: 1\n'
    new = make_tracks(seed=2)
    write_run_bag(path, new, scenario_yaml='new: 1\n', force=True)
    got = read_run_bag(path)
    assert got.scenario_yaml == 'new: 1\n'
    np.testing.assert_array_equal(got.tracks['vessel_1'].tau, new['vessel_1'].tau)
    assert leftovers(tmp_path) == []
    precious = tmp_path / 'not_a_bag'
    precious.mkdir()
    (precious / 'thesis.tex').write_text('x')
    with pytest.raises(BagError, match='not a bag directory'):
        write_run_bag(precious, new, scenario_yaml=None, force=True)
    assert (precious / 'thesis.tex').exists()


def test_invalid_array_leaves_nothing(tmp_path: Path) -> None:
    tracks = make_tracks()
    tracks['vessel_2'].tau[150, 1] = np.nan
    with pytest.raises(ConfigError, match=r'tracks\.vessel_2\.tau\[150\]'):
        write_run_bag(tmp_path / 'b', tracks, scenario_yaml=None)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize('mutate, match', [
    (lambda t: setattr(t, 'nu', t.nu[:-1]), r'vessel_1\.nu.*shape'),
    (lambda t: t.stamp_ns.__setitem__(5, t.stamp_ns[4]), r'stamp_ns\[5\].*increasing'),
    (lambda t: setattr(t, 'stamp_ns', t.stamp_ns.astype(float)), 'integer'),
    (lambda t: setattr(t, 'eta', None), 'odometry'),
])
def test_validation_names_vessel_and_field(tmp_path: Path, mutate, match: str) -> None:
    tracks = make_tracks(n=20, vessels=1)
    mutate(tracks['vessel_1'])
    with pytest.raises(ConfigError, match=match):
        write_run_bag(tmp_path / 'b', tracks, scenario_yaml=None)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize('target', ['encode', 'write'])
def test_failure_mid_write_leaves_nothing(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                          target: str) -> None:
    """A failure after 300 messages, while encoding a payload or in the writer's write call,
    leaves neither the new path nor a partial directory, and a bag being replaced survives."""
    old = write_run_bag(tmp_path / 'b', make_tracks(seed=1), scenario_yaml='old: 1\n')
    calls = {'n': 0}
    if target == 'encode':
        from vessel_formation.wire.cdr import OdometryCodec, WrenchCodec

        targets = [(OdometryCodec, 'encode'), (WrenchCodec, 'encode')]
    else:
        from vessel_formation.bag.mcap import McapWriter

        targets = [(McapWriter, 'write')]

    def flaky_of(real):
        def flaky(*args, **kwargs):
            calls['n'] += 1
            if calls['n'] > 300:
                raise RuntimeError('disk on fire')
            return real(*args, **kwargs)
        return flaky

    for obj, name in targets:
        monkeypatch.setattr(obj, name, flaky_of(getattr(obj, name)))
    with pytest.raises(RuntimeError, match='disk on fire'):
        write_run_bag(tmp_path / 'new', make_tracks(), scenario_yaml=None)
    with pytest.raises(RuntimeError, match='disk on fire'):
        calls['n'] = 0
        write_run_bag(old, make_tracks(), scenario_yaml=None, force=True)
    assert calls['n'] > 300  # it really failed mid-way
    assert sorted(p.name for p in tmp_path.iterdir()) == ['b']
    monkeypatch.undo()
    assert read_run_bag(old).scenario_yaml == 'old: 1\n'  # the old bag survived


def test_mcap_library_decodes_same_numbers(run_bag: tuple[Path, dict[str, VesselTrack]]) -> None:
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    path, tracks = run_bag
    odom: dict[str, list] = {}
    odom_stamps: dict[str, list[int]] = {}
    wrench: dict[str, list] = {}
    with (path / 'run.mcap').open('rb') as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for channel in reader.get_summary().channels.values():
            assert channel.message_encoding == 'cdr'
            assert 'offered_qos_profiles' in channel.metadata
        for _, channel, message, msg in reader.iter_decoded_messages():
            if channel.topic == SCENARIO_TOPIC:
                assert msg.data == SCENARIO
                continue
            stamp = msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
            assert message.log_time == stamp
            vessel, role = channel.topic.split('/')[1:]
            if role == 'odom':
                assert msg.header.frame_id == 'map'
                assert msg.child_frame_id == f'{vessel}/base_link'
                p, q, t = msg.pose.pose.position, msg.pose.pose.orientation, msg.twist.twist
                odom_stamps.setdefault(vessel, []).append(stamp)
                odom.setdefault(vessel, []).append(
                    (0, p.x, p.y, p.z, q.x, q.y, q.z, q.w, t.linear.x, t.linear.y,
                     t.angular.z))
            elif role == 'control_wrench':
                assert msg.header.frame_id == f'{vessel}/base_link'
                w = msg.wrench
                wrench.setdefault(vessel, []).append((w.force.x, w.force.y, w.torque.z))
    for vessel, want in tracks.items():
        got = np.array(odom[vessel])
        np.testing.assert_array_equal(np.array(odom_stamps[vessel]), want.stamp_ns)
        np.testing.assert_array_equal(got[:, 1:3], want.eta[:, :2])
        np.testing.assert_array_equal(got[:, [3, 4, 5]], 0.0)
        np.testing.assert_array_equal(got[:, 6], np.sin(want.eta[:, 2] / 2))
        np.testing.assert_array_equal(got[:, 7], np.cos(want.eta[:, 2] / 2))
        np.testing.assert_array_equal(got[:, 8:], want.nu)
        np.testing.assert_array_equal(np.array(wrench[vessel]), want.tau)


def test_metadata(run_bag: tuple[Path, dict[str, VesselTrack]]) -> None:
    path, tracks = run_bag
    meta = yaml.safe_load((path / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert meta['version'] == 9
    assert meta['storage_identifier'] == 'mcap'
    assert meta['relative_file_paths'] == ['run.mcap']
    assert meta['custom_data']['vessel_formation.scenario'] == SCENARIO
    n = len(tracks['vessel_1'].stamp_ns)
    assert meta['message_count'] == 1 + n * len(tracks['vessel_1'].roles()) * len(tracks)
    assert meta['starting_time']['nanoseconds_since_epoch'] == T0 + 7
    for entry in meta['topics_with_message_count']:
        tm = entry['topic_metadata']
        assert tm['serialization_format'] == 'cdr'
        assert tm['type_description_hash'].startswith('RIHS01_')
        (qos,) = tm['offered_qos_profiles']
        assert qos['reliability'] == 'reliable'
        if tm['name'] == SCENARIO_TOPIC:
            assert (entry['message_count'], tm['type']) == (1, 'std_msgs/msg/String')
            assert qos['durability'] == 'transient_local'
        else:
            assert entry['message_count'] == n
            assert qos['durability'] == 'volatile'
            want = 'nav_msgs/msg/Odometry' if tm['name'].endswith('/odom') else \
                'geometry_msgs/msg/WrenchStamped'
            assert tm['type'] == want


def test_scenario_absent(tmp_path: Path) -> None:
    path = write_run_bag(tmp_path / 'b', make_tracks(n=10), scenario_yaml=None)
    assert read_run_bag(path).scenario_yaml is None
    meta = yaml.safe_load((path / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert SCENARIO_TOPIC not in {t['topic_metadata']['name']
                                  for t in meta['topics_with_message_count']}


def odometry(stamp_ns: int, x: float, yaw: float, frame: str = 'boat/base_link') -> object:
    t = TS.types
    return t['nav_msgs/msg/Odometry'](
        header=t['std_msgs/msg/Header'](
            stamp=t['builtin_interfaces/msg/Time'](sec=stamp_ns // 10**9,
                                                   nanosec=stamp_ns % 10**9),
            frame_id='odom'),
        child_frame_id=frame,
        pose=t['geometry_msgs/msg/PoseWithCovariance'](
            pose=t['geometry_msgs/msg/Pose'](
                position=t['geometry_msgs/msg/Point'](x=x, y=-x, z=0.0),
                orientation=t['geometry_msgs/msg/Quaternion'](
                    x=0.0, y=0.0, z=np.sin(yaw / 2), w=np.cos(yaw / 2))),
            covariance=np.zeros(36)),
        twist=t['geometry_msgs/msg/TwistWithCovariance'](
            twist=t['geometry_msgs/msg/Twist'](
                linear=t['geometry_msgs/msg/Vector3'](x=1.0, y=2.0, z=0.0),
                angular=t['geometry_msgs/msg/Vector3'](x=0.0, y=0.0, z=0.5)),
            covariance=np.zeros(36)))


def wrench(stamp_ns: int, fx: float) -> object:
    t = TS.types
    vec = t['geometry_msgs/msg/Vector3']
    return t['geometry_msgs/msg/WrenchStamped'](
        header=t['std_msgs/msg/Header'](
            stamp=t['builtin_interfaces/msg/Time'](sec=stamp_ns // 10**9,
                                                   nanosec=stamp_ns % 10**9),
            frame_id='boat/base_link'),
        wrench=t['geometry_msgs/msg/Wrench'](force=vec(x=fx, y=0.0, z=0.0),
                                             torque=vec(x=0.0, y=0.0, z=-fx)))


def test_stream_writer_and_topic_overrides(tmp_path: Path) -> None:
    path = tmp_path / 'foreign'
    stamps = [T0 + k * DT for k in range(50)]
    with BagStreamWriter(path) as writer:
        writer.add_topic('/boat/odometry/filtered', 'nav_msgs/msg/Odometry')
        writer.add_topic('/boat/cmd_wrench', 'geometry_msgs/msg/WrenchStamped', 'best_effort')
        writer.add_topic('/boat/disturbance_estimate', 'geometry_msgs/msg/WrenchStamped')
        for k, s in enumerate(stamps):
            writer.write('/boat/odometry/filtered', s, odometry(s, float(k), 0.01 * k))
            writer.write('/boat/cmd_wrench', s + 5, TS.serialize_cdr(
                wrench(s + 5, -float(k)), 'geometry_msgs/msg/WrenchStamped'))  # raw CDR
            writer.write('/boat/disturbance_estimate', s, wrench(s, 2.0 * k))
        assert not path.exists()  # only the partial directory exists while writing
        assert len(leftovers(tmp_path)) == 1
    assert leftovers(tmp_path) == []
    with pytest.raises(BagError, match='vessel boat has no odometry topic'):
        read_run_bag(path)  # /boat/disturbance_estimate matches, /boat/odom does not exist
    got = read_run_bag(path, topics={'boat': {'odom': '/boat/odometry/filtered',
                                              'control_wrench': '/boat/cmd_wrench'}})
    boat = got.tracks['boat']
    assert list(got.tracks) == ['boat'] and got.scenario_yaml is None
    np.testing.assert_array_equal(boat.stamp_ns, stamps)
    np.testing.assert_array_equal(boat.eta[:, 0], np.arange(50.0))
    np.testing.assert_allclose(boat.eta[:, 2], 0.01 * np.arange(50), rtol=0, atol=1e-15)
    np.testing.assert_array_equal(boat.nu, np.tile([1.0, 2.0, 0.5], (50, 1)))
    np.testing.assert_array_equal(boat.tau[:, 0], -np.arange(50.0))
    np.testing.assert_array_equal(boat.stamps('control_wrench'), np.array(stamps) + 5)
    np.testing.assert_array_equal(boat.tau_hat[:, 2], -2.0 * np.arange(50))  # default name
    assert boat.tau_d is None
    with pytest.raises(BagError, match='/boat/odom_typo'):
        read_run_bag(path, topics={'boat': {'odom': '/boat/odom_typo'}})
    with pytest.raises(ConfigError, match='valid roles'):
        read_run_bag(path, topics={'boat': {'odometry': '/boat/odometry/filtered'}})


def test_stream_writer_rejects_misuse_and_cleans_up(tmp_path: Path) -> None:
    path = tmp_path / 'b'
    with pytest.raises(BagError, match='expects nav_msgs/msg/Odometry'):
        with BagStreamWriter(path) as writer:
            writer.add_topic('/v/odom', 'nav_msgs/msg/Odometry')
            writer.write('/v/odom', T0, odometry(T0, 0.0, 0.0))
            writer.write('/v/odom', T0 + DT, wrench(T0, 1.0))
    assert list(tmp_path.iterdir()) == []
    writer = BagStreamWriter(path)
    with pytest.raises(ConfigError, match='unknown QoS profile'):
        writer.add_topic('/v/odom', 'nav_msgs/msg/Odometry', qos='latched')
    with pytest.raises(ConfigError, match='unknown message type'):
        writer.add_topic('/v/odom', 'nav_msgs/msg/Odometri')
    with pytest.raises(BagError, match='not added'):
        writer.write('/v/odom', T0, b'\x00\x01\x00\x00')
    writer.abort()
    assert list(tmp_path.iterdir()) == []


def write_foreign(path: Path, topics: dict[str, str], odom_stamps: list[int]) -> Path:
    with BagStreamWriter(path) as writer:
        for name, msgtype in topics.items():
            writer.add_topic(name, msgtype)
        for s in odom_stamps:
            for name, msgtype in topics.items():
                msg = odometry(s, 1.0, 0.0) if msgtype.endswith('Odometry') else wrench(s, 1.0)
                writer.write(name, T0, msg)  # log times equal: header stamps are checked
    return path


def test_read_errors_name_path_or_topic(run_bag: tuple[Path, dict[str, VesselTrack]],
                                        tmp_path: Path) -> None:
    with pytest.raises(BagError, match='no such bag'):
        read_run_bag(tmp_path / 'missing')
    empty = tmp_path / 'empty'
    empty.mkdir()
    with pytest.raises(BagError, match=f'{empty}.*no metadata.yaml'):
        read_run_bag(empty)
    with pytest.raises(BagError, match='not a bag directory'):
        read_run_bag(run_bag[0] / 'run.mcap')
    wrong = write_foreign(tmp_path / 'wrong', {'/v1/odom': 'geometry_msgs/msg/WrenchStamped'},
                          [T0])
    with pytest.raises(BagError, match='/v1/odom has type geometry_msgs/msg/WrenchStamped, '
                                       'expected nav_msgs/msg/Odometry'):
        read_run_bag(wrong)
    no_odom = write_foreign(tmp_path / 'no_odom',
                            {'/v1/control_wrench': 'geometry_msgs/msg/WrenchStamped'}, [T0])
    with pytest.raises(BagError, match='vessel v1 has no odometry'):
        read_run_bag(no_odom)
    unrelated = write_foreign(tmp_path / 'unrelated',
                              {'/a/b/odom': 'nav_msgs/msg/Odometry'}, [T0])
    with pytest.raises(BagError, match=f'{unrelated}: no vessel topics'):
        read_run_bag(unrelated)
    backwards = write_foreign(tmp_path / 'backwards', {'/v1/odom': 'nav_msgs/msg/Odometry'},
                              [T0 + DT, T0, T0 + 2 * DT])
    with pytest.raises(BagError, match='/v1/odom: header stamps not strictly increasing'):
        read_run_bag(backwards)


def test_truncated_mcap_raises(run_bag: tuple[Path, dict[str, VesselTrack]],
                               tmp_path: Path) -> None:
    broken = tmp_path / 'broken'
    shutil.copytree(run_bag[0], broken)
    mcap = broken / 'run.mcap'
    os.truncate(mcap, mcap.stat().st_size // 2)
    with pytest.raises(BagError, match=str(broken)) as info:
        read_run_bag(broken)
    assert info.value.__cause__ is not None


def test_rosbags_convert_round_trip(run_bag: tuple[Path, dict[str, VesselTrack]],
                                    tmp_path: Path) -> None:
    path, tracks = run_bag
    sqlite, back = tmp_path / 'sqlite', tmp_path / 'back'
    for src, dst, storage in ((path, sqlite, 'sqlite3'), (sqlite, back, 'mcap')):
        subprocess.run([sys.executable, '-m', 'rosbags.convert', '--src', str(src),
                        '--dst', str(dst), '--dst-storage', storage], check=True,
                       capture_output=True, timeout=120)
    assert (sqlite / 'sqlite.db3').is_file()
    got, want = read_run_bag(back), read_run_bag(path)
    assert got.scenario_yaml == SCENARIO  # survives via the topic (convert drops custom_data)
    for vessel in tracks:
        assert_tracks_equal(got.tracks[vessel], want.tracks[vessel], psi_exact=True)
