"""Recovery of unfinished bags (`bag_repair`), and the other extensions of vessel_formation.bag:
the channel metadata ``topic_type_hash``, the fast reader (same arrays as rosbags' reader),
``read_run_bag(roles=...)``."""
from __future__ import annotations

import hashlib
import json
import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
import yaml
from mcap.reader import make_reader
from rosbags.rosbag2 import Reader

from vessel_formation.bag import (
    SCENARIO_KEY,
    BagStreamWriter,
    RunBag,
    read_run_bag,
    repair_bag,
    scan_mcap,
)
from vessel_formation.bag import read as bag_read
from vessel_formation.bag.layout import _typestore
from vessel_formation.cli import bag_repair, simulate
from vessel_formation.errors import BagError
from vessel_formation.wire.names import SCENARIO_TOPIC

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / 'config' / 'paper_formation.yaml'
FIELDS = ('stamp_ns', 'eta', 'nu', 'tau', 'tau_d', 'tau_hat')


def tree_hash(path: Path) -> dict[str, str]:
    return {str(p.relative_to(path)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(path.rglob('*')) if p.is_file()}


def messages(path: Path) -> list[tuple[str, str, int, bytes]]:
    """(topic, type, log time, CDR bytes) of every message of a bag, as rosbags reads it."""
    with Reader(path) as reader:
        return [(c.topic, c.msgtype, t, bytes(d)) for c, t, d in reader.messages()]


@pytest.fixture(scope='module')
def paper_bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """3 s of the paper scenario: 12 topics x 301 messages, about 1 MB (two chunks)."""
    out = tmp_path_factory.mktemp('sim') / 'paper'
    assert simulate.main([str(PAPER), '--duration', '3', '--out', str(out), '--quiet']) == 0
    return out


def run_cli(args: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    capsys.readouterr()
    code = bag_repair.main(args)
    out = capsys.readouterr()
    return code, out.out, out.err


# ------------------------------------------------------------------ a writer that was killed

KILLED_WRITER = textwrap.dedent('''
    import os, sys
    from rosbags.typesys import Stores, get_typestore
    from vessel_formation.bag import BagStreamWriter
    out, n = sys.argv[1], int(sys.argv[2])
    t = get_typestore(Stores.ROS2_JAZZY).types
    vec = t['geometry_msgs/msg/Vector3']
    w = BagStreamWriter(out)
    w.add_topic('/v/control_wrench', 'geometry_msgs/msg/WrenchStamped')
    w.add_topic('/v/note', 'std_msgs/msg/String')
    w.set_custom_data('note', 'lost with the writer')
    mcap = next(w._partial.rglob('*.mcap'))
    size, flushed = mcap.stat().st_size, 0

    def write(topic, stamp, msg):
        global size, flushed
        w.write(topic, stamp, msg)
        if mcap.stat().st_size != size:      # the writer just wrote a whole chunk to the file
            size, flushed = mcap.stat().st_size, dict(w._writer.flushed)

    for k in range(n):
        stamp = t['builtin_interfaces/msg/Time'](sec=k, nanosec=k)
        header = t['std_msgs/msg/Header'](stamp=stamp, frame_id='v/base_link')
        write('/v/control_wrench', k * 10**9 + k, t['geometry_msgs/msg/WrenchStamped'](
            header=header, wrench=t['geometry_msgs/msg/Wrench'](
                force=vec(x=float(k), y=-1.0, z=0.0), torque=vec(x=0.0, y=0.0, z=0.5))))
        if k % 3 == 0:
            write('/v/note', k * 10**9 + k, t['std_msgs/msg/String'](data=f'note {k}'))
    print(flushed[1], flushed[2], flush=True)   # messages on disk per topic when killed
    os._exit(0)                                  # no close(), no metadata.yaml: a kill
''')


SPAN_WRITER = textwrap.dedent('''
    import os, sys
    from vessel_formation.bag import BagStreamWriter
    from vessel_formation.wire.cdr import WrenchCodec
    out, n, span = sys.argv[1], int(sys.argv[2]), float(sys.argv[3])
    w = BagStreamWriter(out, chunk_span_s=span)
    w.add_topic('/v/control_wrench', 'geometry_msgs/msg/WrenchStamped')
    encode = WrenchCodec('v/base_link').encode
    for k in range(n):                        # 100 Hz, small messages: chunks close by time
        w.write('/v/control_wrench', k * 10**7, encode(k * 10**7, float(k), 0.0, 0.0))
    print((n - 1) * 10**7, flush=True)       # the last log time written [ns]
    os._exit(0)                                # killed: no close(), no metadata.yaml
''')


@pytest.mark.parametrize('span_s', [1.0, 0.25])
def test_writer_killed_loses_at_most_one_chunk_span(tmp_path: Path, span_s: float) -> None:
    """A killed writer with ``chunk_span_s`` loses only messages of the last span of log
    time: what bag_repair restores is every message up to a point at most that far from the
    last one written (messages are ~90 bytes: by size alone, a 1 MiB chunk holds 2.9 min)."""
    target = tmp_path / 'run'
    n = 3001                                    # 30 s of log time at 100 Hz
    proc = subprocess.run([sys.executable, '-c', SPAN_WRITER, str(target), str(n),
                           repr(span_s)], capture_output=True, text=True, timeout=120,
                          check=True)
    last_written = int(proc.stdout)
    (partial,) = tmp_path.glob('run.partial-*')
    repaired = repair_bag(partial)
    stamps = [m[2] for m in messages(repaired.out)]
    assert stamps == [k * 10**7 for k in range(len(stamps))]      # nothing missing before
    lost_s = (last_written - stamps[-1]) / 1e9
    assert 0 < lost_s <= span_s, (lost_s, len(stamps))
    # and a writer without a span (size only) kept nothing of these 30 s
    proc = subprocess.run([sys.executable, '-c', SPAN_WRITER.replace(
        'chunk_span_s=span', 'chunk_span_s=None'), str(tmp_path / 'nospan'), str(n),
        repr(span_s)], capture_output=True, text=True, timeout=120, check=True)
    (partial,) = tmp_path.glob('nospan.partial-*')
    with pytest.raises(BagError, match='not an MCAP file|nothing to recover'):
        repair_bag(partial)                     # not even the header reached the file


def test_killed_writer_is_restored_with_exactly_the_flushed_messages(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    target = tmp_path / 'run'
    proc = subprocess.run([sys.executable, '-c', KILLED_WRITER, str(target), '25000'],
                          capture_output=True, text=True, timeout=120, check=True)
    n_wrench, n_note = map(int, proc.stdout.split())
    assert n_wrench > 5000 and n_note > 1000           # several chunks made it to disk
    (partial,) = tmp_path.glob('run.partial-*')
    assert not target.exists() and not (partial / 'run' / 'metadata.yaml').exists()
    with pytest.raises(BagError, match='bag_repair'):
        read_run_bag(partial / 'run')                   # the reader points at the fix
    before = tree_hash(partial)
    code, out, err = run_cli([str(partial), '--json'], capsys)
    assert code == 0, err
    result = json.loads(out)
    assert result['out'] == str(target)                 # the bag the writer meant to create
    assert result['complete'] is False and result['problems']
    assert result['topics'] == {
        '/v/control_wrench': {'type': 'geometry_msgs/msg/WrenchStamped', 'messages': n_wrench},
        '/v/note': {'type': 'std_msgs/msg/String', 'messages': n_note}}
    assert tree_hash(partial) == before                 # the input is untouched
    got = messages(target)
    wrench_msgs = [m for m in got if m[0] == '/v/control_wrench']
    assert [m[2] for m in wrench_msgs] == [k * 10**9 + k for k in range(n_wrench)]
    ts = _typestore()
    for k in (0, n_wrench // 2, n_wrench - 1):
        msg = ts.deserialize_cdr(wrench_msgs[k][3], 'geometry_msgs/msg/WrenchStamped')
        assert (msg.header.stamp.sec, msg.wrench.force.x) == (k, float(k))
    meta = yaml.safe_load((target / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert meta['version'] == 9 and meta['message_count'] == n_wrench + n_note
    # the same from the .mcap file itself, into an explicit output
    code, out, _ = run_cli([str(next(partial.rglob('*.mcap'))), '--out',
                            str(tmp_path / 'again')], capsys)
    assert code == 0 and f'{n_wrench + n_note} messages on 2 topics' in out
    assert messages(tmp_path / 'again') == got


# ------------------------------------------------------------------ truncated files

def complete_prefix(full: Path, cut: int) -> int:
    """How many messages of ``full`` (in file order) lie wholly in its first ``cut`` bytes:
    found by locating each message's bytes in the file, independently of the scanner."""
    data = next(full.glob('*.mcap')).read_bytes()
    pos, count = 0, 0
    for _, _, _, payload in messages(full):
        at = data.find(payload, pos)
        assert at > 0
        if at + len(payload) > cut:
            break
        pos, count = at + len(payload), count + 1
    return count


@pytest.mark.parametrize('fraction', [0.3, 0.55, 0.97])
def test_truncated_copy_keeps_every_complete_message(paper_bag: Path, tmp_path: Path,
                                                     fraction: float, capsys) -> None:
    broken = tmp_path / 'broken'
    shutil.copytree(paper_bag, broken)
    mcap = next(broken.glob('*.mcap'))
    cut = int(mcap.stat().st_size * fraction)
    os.truncate(mcap, cut)
    want = complete_prefix(paper_bag, cut)
    assert want > 0
    before = tree_hash(broken)
    code, out, err = run_cli([str(broken)], capsys)
    assert code == 0, err
    repaired = tmp_path / 'broken_repaired'
    assert f'wrote {repaired}: {want} messages' in out
    assert messages(repaired) == messages(paper_bag)[:want]
    assert tree_hash(broken) == before
    # the scenario survives (metadata.yaml of the truncated bag holds it)
    meta = yaml.safe_load((repaired / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert meta['custom_data'][SCENARIO_KEY] == read_run_bag(paper_bag).scenario_yaml


def test_complete_bag_is_copied_whole(paper_bag: Path, tmp_path: Path) -> None:
    result = repair_bag(paper_bag, tmp_path / 'copy')
    assert result.complete and result.problems == [] and result.dropped == {}
    assert messages(tmp_path / 'copy') == messages(paper_bag)
    a, b = read_run_bag(paper_bag), read_run_bag(tmp_path / 'copy')
    assert a.scenario_yaml == b.scenario_yaml
    for v, track in a.tracks.items():
        for f in FIELDS:
            np.testing.assert_array_equal(getattr(b.tracks[v], f), getattr(track, f))


def test_scenario_is_restored_from_its_topic_without_metadata(paper_bag: Path,
                                                              tmp_path: Path) -> None:
    partial = tmp_path / 'x.partial-12345' / 'x'
    partial.mkdir(parents=True)
    src = next(paper_bag.glob('*.mcap'))
    data = src.read_bytes()
    (partial / 'x.mcap').write_bytes(data[:len(data) * 2 // 3])
    result = repair_bag(partial.parent)
    assert result.out == tmp_path / 'x'
    custom = yaml.safe_load((tmp_path / 'x' / 'metadata.yaml').read_text())[
        'rosbag2_bagfile_information']['custom_data']
    assert custom[SCENARIO_KEY] == read_run_bag(paper_bag).scenario_yaml
    assert result.topics[SCENARIO_TOPIC] == ('std_msgs/msg/String', 1)


def test_repair_refuses_bad_sources_and_targets(paper_bag: Path, tmp_path: Path,
                                                capsys) -> None:
    junk = tmp_path / 'junk.mcap'
    junk.write_bytes(b'not an mcap file at all')
    cut = tmp_path / 'cut'
    shutil.copytree(paper_bag, cut)
    os.truncate(next(cut.glob('*.mcap')), 40)           # magic and part of the header
    before = tree_hash(cut)
    cases = [([str(tmp_path / 'missing')], 'no such file or directory'),
             ([str(junk)], 'not an MCAP file'),
             ([str(tmp_path / 'empty_dir')], 'no .mcap file'),
             ([str(cut)], 'nothing to recover'),
             ([str(paper_bag), '--out', str(paper_bag / 'inside')], 'overlaps'),
             ([str(paper_bag), '--out', str(paper_bag)], 'overlaps')]
    (tmp_path / 'empty_dir').mkdir()
    for args, needle in cases:
        code, _, err = run_cli(args, capsys)
        assert code == 2 and needle in err, (args, err)
    assert not (tmp_path / 'cut_repaired').exists()
    assert not [p for p in tmp_path.iterdir() if '.partial-' in p.name]
    assert tree_hash(cut) == before
    assert run_cli([str(paper_bag), '--out', str(tmp_path / 'o')], capsys)[0] == 0
    code, _, err = run_cli([str(paper_bag), '--out', str(tmp_path / 'o')], capsys)
    assert code == 2 and 'exists already' in err
    assert run_cli([str(paper_bag), '--out', str(tmp_path / 'o'), '--force'], capsys)[0] == 0


def test_scan_reports_where_it_stopped(paper_bag: Path, tmp_path: Path) -> None:
    data = next(paper_bag.glob('*.mcap')).read_bytes()
    cut = tmp_path / 'c.mcap'
    cut.write_bytes(data[:len(data) // 2])
    scan = scan_mcap(cut)
    assert not scan.complete
    assert any('cut short' in p or 'incomplete' in p for p in scan.problems)
    full = scan_mcap(next(paper_bag.glob('*.mcap')))
    assert full.complete and full.problems == []
    assert len(full.messages) == len(messages(paper_bag))
    assert full.rosbag2_metadata and 'topics_with_message_count' in full.rosbag2_metadata
    # an MCAP file that was finished but lost its metadata.yaml keeps its custom data
    lone = tmp_path / 'lone.mcap'
    lone.write_bytes(data)
    result = repair_bag(lone)
    assert result.out == tmp_path / 'lone_repaired' and result.complete
    custom = yaml.safe_load((result.out / 'metadata.yaml').read_text())[
        'rosbag2_bagfile_information']['custom_data']
    assert custom['vessel_formation.bag_layout'] == '1'


# ------------------------------------------------------------------ bag package extensions

def test_every_channel_carries_its_type_hash(paper_bag: Path, tmp_path: Path) -> None:
    repaired = repair_bag(paper_bag, tmp_path / 'r').out
    for path in (paper_bag, repaired):
        meta = yaml.safe_load((path / 'metadata.yaml').read_text())
        hashes = {t['topic_metadata']['name']: t['topic_metadata']['type_description_hash']
                  for t in meta['rosbag2_bagfile_information']['topics_with_message_count']}
        with next(path.glob('*.mcap')).open('rb') as f:
            channels = make_reader(f).get_summary().channels.values()
            assert len(channels) == 13
            for ch in channels:
                assert ch.metadata['topic_type_hash'] == hashes[ch.topic]
                assert ch.metadata['topic_type_hash'].startswith('RIHS01_')
                assert 'offered_qos_profiles' in ch.metadata
    # the Jazzy hashes rosbag2 itself writes for these types
    assert hashes['/vessel_1/odom'] == ('RIHS01_3cc97dc7fb7502f8714462c526d369e35b603cfc34d946e3f'
                                        '2eda2766dfec6e0')


def _slow_read(path: Path, monkeypatch: pytest.MonkeyPatch, **kwargs: object) -> RunBag:
    with monkeypatch.context() as m:
        m.setattr(bag_read, '_scan_payloads', lambda *a: None)   # rosbags' reader
        m.setattr(bag_read, '_decode_fast', lambda *a: None)     # rosbags' deserializer
        return read_run_bag(path, **kwargs)


def test_fast_reader_gives_the_arrays_of_rosbags(paper_bag: Path, tmp_path: Path,
                                                 monkeypatch: pytest.MonkeyPatch) -> None:
    calls = []
    real = bag_read._decode_fast
    monkeypatch.setattr(bag_read, '_decode_fast', lambda *a: calls.append(1) or real(*a))
    fast = read_run_bag(paper_bag)
    assert calls                                           # the fast path did run
    slow = _slow_read(paper_bag, monkeypatch)
    assert fast.scenario_yaml == slow.scenario_yaml
    for v, track in slow.tracks.items():
        for f in FIELDS:
            np.testing.assert_array_equal(getattr(fast.tracks[v], f), getattr(track, f))
    # odd frame ids (every alignment), per-role stamps, several connections per bag
    foreign = tmp_path / 'foreign'
    rng = np.random.default_rng(3)
    ts = _typestore()
    t = ts.types
    with BagStreamWriter(foreign) as w:
        for i, frame in enumerate(['', 'a', 'ab', 'abc', 'abcdefgh_9']):
            w.add_topic(f'/b{i}/odom', 'nav_msgs/msg/Odometry')
            w.add_topic(f'/b{i}/control_wrench', 'geometry_msgs/msg/WrenchStamped')
            for k in range(40):
                stamp = t['builtin_interfaces/msg/Time'](sec=k, nanosec=7 * k + i)
                x = rng.normal(size=9)
                msg = t['nav_msgs/msg/Odometry'](
                    header=t['std_msgs/msg/Header'](stamp=stamp, frame_id=frame),
                    child_frame_id=frame * 2,
                    pose=t['geometry_msgs/msg/PoseWithCovariance'](
                        pose=t['geometry_msgs/msg/Pose'](
                            position=t['geometry_msgs/msg/Point'](x=x[0], y=x[1], z=x[2]),
                            orientation=t['geometry_msgs/msg/Quaternion'](
                                x=x[3], y=x[4], z=x[5], w=x[6])),
                        covariance=rng.normal(size=36)),
                    twist=t['geometry_msgs/msg/TwistWithCovariance'](
                        twist=t['geometry_msgs/msg/Twist'](
                            linear=t['geometry_msgs/msg/Vector3'](x=x[7], y=x[8], z=1.0),
                            angular=t['geometry_msgs/msg/Vector3'](x=2.0, y=3.0, z=x[0])),
                        covariance=rng.normal(size=36)))
                w.write(f'/b{i}/odom', k * 10**9, msg)
                vec = t['geometry_msgs/msg/Vector3']
                w.write(f'/b{i}/control_wrench', k * 10**9 + 3, t[
                    'geometry_msgs/msg/WrenchStamped'](
                    header=t['std_msgs/msg/Header'](stamp=t['builtin_interfaces/msg/Time'](
                        sec=k, nanosec=500 + i), frame_id=frame * 3),
                    wrench=t['geometry_msgs/msg/Wrench'](force=vec(x=x[1], y=x[2], z=x[3]),
                                                         torque=vec(x=x[4], y=x[5], z=x[6]))))
    fast, slow = read_run_bag(foreign), _slow_read(foreign, monkeypatch)
    assert set(fast.tracks) == {f'b{i}' for i in range(5)}
    for v, track in slow.tracks.items():
        assert track.role_stamps.keys() == fast.tracks[v].role_stamps.keys() == {
            'control_wrench'}
        for f in ('stamp_ns', 'eta', 'nu', 'tau'):
            np.testing.assert_array_equal(getattr(fast.tracks[v], f), getattr(track, f))


def test_read_only_the_roles_asked_for(paper_bag: Path) -> None:
    run = read_run_bag(paper_bag, roles=('control_wrench',))
    track = run.tracks['vessel_2']
    assert track.tau is not None and track.tau_d is None and track.tau_hat is None
    assert track.nu is not None                    # odometry is always read
    with pytest.raises(Exception, match='valid roles'):
        read_run_bag(paper_bag, roles=('speed',))
