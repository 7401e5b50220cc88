"""End to end: scripts/run_formation.sh starts every node with `ros2 run`, one process each."""
from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import time
import uuid
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from conftest import SLOWNESS, graph_timeout, script_startup_args

from vessel_formation.bag import read_run_bag
from vessel_formation.cli import simulate

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / 'config' / 'paper_formation.yaml'
SCRIPT = ROOT / 'scripts' / 'run_formation.sh'
FIELDS = ('eta', 'nu', 'tau', 'tau_d', 'tau_hat')


def _tagged_env(domain: int) -> tuple[dict[str, str], str]:
    tag = uuid.uuid4().hex
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
               VF_TEST_RUN_TAG=tag)
    return env, tag


def _processes_with(tag: str) -> list[int]:
    """Pids of live processes whose environment carries ``tag`` (the run's processes)."""
    found = []
    for entry in Path('/proc').iterdir():
        if not entry.name.isdigit() or int(entry.name) == os.getpid():
            continue
        try:
            if f'VF_TEST_RUN_TAG={tag}'.encode() in (entry / 'environ').read_bytes():
                status = (entry / 'status').read_text()
                if 'State:\tZ' not in status:
                    found.append(int(entry.name))
        except OSError:
            continue
    return found


def _wait_gone(tag: str, timeout_s: float) -> list[int]:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        left = _processes_with(tag)
        if not left:
            return []
        time.sleep(0.1)
    return _processes_with(tag)


def _cmdlines(pids: list[int]) -> list[str]:
    out = []
    for pid in pids:
        try:
            out.append(f"{pid}: {(Path('/proc') / str(pid) / 'cmdline').read_bytes()!r}")
        except OSError:
            continue
    return out


def _kill_group(pgid: int, sig: int) -> None:
    try:
        os.killpg(pgid, sig)
    except ProcessLookupError:          # the group is gone: nothing of it left
        pass


def _default_signals() -> None:
    """In the child: SIGINT and SIGQUIT back to their defaults. A test run started in the
    background by a shell inherits them ignored, and bash cannot trap a signal ignored on
    entry, so the script's SIGINT handling would silently not run (seen: a SIGINT test whose
    run went on to its end)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)
    signal.signal(signal.SIGQUIT, signal.SIG_DFL)


@contextlib.contextmanager
def _started(args: list[str], env: dict[str, str], tag: str) -> Iterator[subprocess.Popen]:
    """scripts/run_formation.sh in a process group (session) of its own, tagged ``tag``.

    On the way out -- a failed assertion, a timeout and pytest-timeout's interruption
    included -- the whole group is stopped (SIGTERM: the script stops its nodes; SIGKILL to the
    group after 30 s), not only bash; then nothing of the run may be left: a tagged process
    still alive 10 s later is killed and fails the test.
    """
    proc = subprocess.Popen(['bash', str(SCRIPT), *script_startup_args(), *args], env=env,
                            stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, stdin=subprocess.DEVNULL,
                            start_new_session=True, preexec_fn=_default_signals)
    try:
        yield proc
    finally:
        if proc.poll() is None:
            _kill_group(proc.pid, signal.SIGTERM)
            try:
                proc.communicate(timeout=30)
            except subprocess.TimeoutExpired:
                _kill_group(proc.pid, signal.SIGKILL)
                proc.communicate()
        left = _wait_gone(tag, 10.0)
        if left:
            described = _cmdlines(left)
            _kill_group(proc.pid, signal.SIGKILL)
            for pid in left:
                try:
                    os.kill(pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
            raise AssertionError(f'processes of the run outlived it: {described}')


def _run(args: list[str], env: dict[str, str], tag: str,
         timeout: float | None = None) -> subprocess.CompletedProcess:
    """Run scripts/run_formation.sh to its end (or ``timeout``); see :func:`_started`."""
    with _started(args, env, tag) as proc:
        out, err = proc.communicate(timeout=timeout)
    return subprocess.CompletedProcess(proc.args, proc.returncode, out, err)


@pytest.mark.timeout(graph_timeout(1.0, runs=2, processes=True, extra_s=2.0))
def test_script_run_equals_simulate_and_repeats_bit_for_bit(tmp_path: Path, ros_domain: int
                                                            ) -> None:
    env, tag = _tagged_env(ros_domain)
    a, b, ref = tmp_path / 'a', tmp_path / 'b', tmp_path / 'ref'
    for out in (a, b):
        proc = _run([str(PAPER), '--duration', '1', '--out', str(out)], env, tag)
        assert proc.returncode == 0, proc.stderr[-3000:]
    assert simulate.main([str(PAPER), '--duration', '1', '--out', str(ref), '--quiet']) == 0
    ra, rb, rr = (read_run_bag(p) for p in (a, b, ref))
    assert set(ra.tracks) == {'vessel_1', 'vessel_2', 'vessel_3'}
    for v in ra.tracks:
        assert ra.tracks[v].stamp_ns.size == 101
        for f in FIELDS:
            x, y, z = (getattr(r.tracks[v], f) for r in (ra, rb, rr))
            assert np.array_equal(x, y), (v, f)               # two script runs: identical
            assert np.abs(x - z).max() <= 1e-12, (v, f)       # script run == in-process run
    assert 'paper_formation' in ra.scenario_yaml


@pytest.mark.timeout(graph_timeout(2.0, processes=True, extra_s=5.0))
def test_sigint_stops_every_node_and_leaves_a_valid_bag(tmp_path: Path, ros_domain: int
                                                        ) -> None:
    env, tag = _tagged_env(ros_domain)
    out = tmp_path / 'cut'
    with _started([str(PAPER), '--duration', '600', '--out', str(out)], env, tag) as proc:
        _wait_progress(proc, out)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate()
    assert proc.returncode == 130, err[-3000:]
    run = read_run_bag(out)                 # complete and valid after the interruption
    n = {v: t.stamp_ns.size for v, t in run.tracks.items()}
    assert min(n.values()) > 200          # it had got past t = 2 s on every vessel


@pytest.mark.timeout(graph_timeout(2.0, processes=True, extra_s=5.0))
def test_sigint_with_the_recorder_in_a_group_process_leaves_a_complete_bag(
        tmp_path: Path, ros_domain: int) -> None:
    """--process-per group, the recorder in the second group process: SIGINT mid-run stops
    its vessel nodes at once while the recorder drains what is queued and closes the bag
    (exit 130, nothing left running); the bag is readable, every topic's stamps are the
    sample grid from the start without a gap."""
    import re

    env, tag = _tagged_env(ros_domain)
    env['VESSEL_FORMATION_LOOP_STATS'] = '1'        # the recorder's process says its links
    out = tmp_path / 'cut'
    with _started([str(PAPER), '--duration', '600', '--out', str(out), '--process-per',
                   'group', '--processes', '2'], env, tag) as proc:
        _wait_progress(proc, out)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate()
    assert proc.returncode == 130, err[-3000:]
    assert '[recorder]: stopped: wrote' in err, err[-3000:]
    links = re.findall(r'\[recorder\]: lean loop: .* \((\d+) in-process links\)', err)
    assert len(links) == 1 and int(links[0]) > 0, err[-3000:]     # it shared a process
    run = read_run_bag(out)                 # complete and valid after the interruption
    period_ns = 10_000_000                  # the paper scenario's 100 Hz
    for v, track in run.tracks.items():
        assert track.stamp_ns.size > 200, v     # it had got past t = 2 s on every vessel
        for stamps in (track.stamp_ns, *track.role_stamps.values()):
            assert np.array_equal(stamps, np.arange(stamps.size) * period_ns), v


def _newest_stamp_s(out: Path, topic: str) -> float:
    """The newest log time [s] (= header stamp) of ``topic`` in the complete chunks of the
    run's growing bag (``out``.partial-*), 0 while there is none."""
    from vessel_formation.bag import scan_mcap
    from vessel_formation.errors import BagError

    newest = 0
    for f in out.parent.glob(f'{out.name}.partial-*/**/*.mcap'):
        try:
            scan = scan_mcap(f)
        except BagError:                    # not yet past its magic bytes
            continue
        ids = {cid for cid, (name, *_) in scan.channels.items() if name == topic}
        newest = max((t for cid, t, _ in scan.messages if cid in ids), default=newest)
    return 1e-9 * newest


def _wait_progress(proc: subprocess.Popen, out: Path, stamp_s: float = 2.0) -> None:
    """Block until /vessel_2/odom (a follower: the whole loop runs) has passed ``stamp_s`` in
    the run's growing bag ``out``.

    Watched in the bag, not by a probe on the run's domain: a participant that joins a running
    graph makes every process do discovery work mid-run, and a probe that subscribes during
    start-up can be counted by a publisher in place of one of the run's own readers (publishers
    count matched subscribers, not which ones), so the run starts before that reader is matched
    and loses its first sample (docs/performance.md, "The start-up stall (resolved)"). The
    recorder closes a chunk about every second of log time, so this returns about a second
    after the graph got there. No deadline of its own that assumes the machine's speed: the
    test's time cap bounds it.
    """
    while proc.poll() is None:
        if _newest_stamp_s(out, '/vessel_2/odom') >= stamp_s:
            return
        time.sleep(0.2)
    _, err = proc.communicate()
    raise AssertionError(f'the run ended (exit {proc.returncode}) before /vessel_2/odom passed '
                         f'{stamp_s:g} s:\n{err[-3000:]}')


#: the longest a running paper graph leaves a node without its next input on the development
#: machine [s]: the nodes pass the start barrier within 0.05 s of each other in 21 of 22 runs
#: at load 12-44 and 0.24 s apart in one (a node scheduled late); before the fix they were up
#: to 2.3 s apart (docs/performance.md "The start-up stall (resolved)"); a step takes ~3 ms.
#: The worst measured gap, rounded up, not the typical one: CI machines are slower.
INPUT_GAP_S = 0.3
#: the nodes' input timeout in the tests that kill a node: short, so the others give up soon,
#: and at least SLOWNESS times the longest gap between inputs of a run that is fine. It is
#: the scripts' default (10 s), not SLOWNESS x INPUT_GAP_S = 6 s: with 6 s a CI run once
#: ended (exit 1) before t = 2 s, before any kill, on a machine 1.5x slower than this one;
#: the test kept no output then (it does now), so the cause was not seen, nor reproduced
#: here in 16 runs under load
KILL_TIMEOUT_S = max(SLOWNESS * INPUT_GAP_S, 10.0)


@pytest.mark.timeout(graph_timeout(2.0, processes=True, extra_s=KILL_TIMEOUT_S + 30.0))
def test_killed_node_fails_the_run_with_a_report(tmp_path: Path, ros_domain: int) -> None:
    env, tag = _tagged_env(ros_domain)
    with _started([str(PAPER), '--duration', '600', '--timeout', str(KILL_TIMEOUT_S), '--out',
                   str(tmp_path / 'k')], env, tag) as proc:
        _wait_progress(proc, tmp_path / 'k')
        victim = None
        for pid in _processes_with(tag):
            try:
                cmd = (Path('/proc') / str(pid) / 'cmdline').read_bytes().split(b'\0')
            except OSError:
                continue
            if any(c.endswith(b'lib/vessel_formation/formation_controller') for c in cmd) \
                    and b'__ns:=/vessel_2' in cmd:
                victim = pid
        assert victim is not None
        os.kill(victim, signal.SIGKILL)
        _, err = proc.communicate()
    assert proc.returncode != 0
    assert 'formation_controller failed' in err, err[-3000:]
    # the others report the missing input themselves and exit within the timeout
    assert 'waiting for /vessel_2/control_wrench' in err, err[-3000:]
    assert 'waiting for /vessel_2/odom' in err, err[-3000:]
    assert read_run_bag(tmp_path / 'k').tracks['vessel_2'].stamp_ns.size > 10


@pytest.mark.timeout(graph_timeout(10.0, processes=True, extra_s=KILL_TIMEOUT_S + 5.0))
def test_sigkilled_recorder_leaves_a_bag_that_bag_repair_restores(tmp_path: Path,
                                                                  ros_domain: int) -> None:
    from vessel_formation.bag import repair_bag, scan_mcap

    env, tag = _tagged_env(ros_domain)
    out = tmp_path / 'killed'
    with _started([str(PAPER), '--duration', '600', '--timeout', str(KILL_TIMEOUT_S), '--out',
                   str(out)], env,
                  tag) as proc:
        _wait_progress(proc, out)
        # until the recorder has flushed a few chunks (the test's time cap bounds the wait)
        while proc.poll() is None and not any(
                f.stat().st_size > 3_000_000 for f in tmp_path.glob('killed.partial-*/*/*.mcap')):
            time.sleep(0.2)
        recorder = [pid for pid in _processes_with(tag)
                    if b'lib/vessel_formation/recorder' in
                    (Path('/proc') / str(pid) / 'cmdline').read_bytes()]
        assert len(recorder) == 1
        os.kill(recorder[0], signal.SIGKILL)
        _, err = proc.communicate()
    assert proc.returncode != 0 and 'recorder failed' in err
    assert not out.exists()                          # the writer never got to close it
    partial = list(tmp_path.glob('killed.partial-*'))
    assert len(partial) == 1
    mcap_file = next(partial[0].rglob('*.mcap'))
    complete = len(scan_mcap(mcap_file).messages)   # every message written in full
    # the recorder closes (and flushes) a chunk before a message a second of log time past the
    # newest when the chunk began (chunk_span_s), so a kill loses about the last second: there
    # is a chunk per second of the run (by size alone, one per MiB: a few for these seconds),
    # and within a chunk each topic covers about a second or less (the message indexes)
    from vessel_formation.bag.mcap import OP_CHUNK, OP_MESSAGE_INDEX, iter_records
    from vessel_formation.nodes.recorder import CHUNK_SPAN_S
    data = mcap_file.read_bytes()
    spans, chunks, newest = [], 0, 0
    for r in iter_records(data, 8, len(data)):
        if r.end > len(data):
            break
        if r.op == OP_CHUNK:
            chunks += 1
        elif r.op == OP_MESSAGE_INDEX:
            times = np.frombuffer(data, '<u8', count=(r.end - r.body - 6) // 8,
                                  offset=r.body + 6)[::2]
            spans.append(int(times.max() - times.min()))
            newest = max(newest, int(times.max()))
    assert chunks >= 0.8 * newest / (CHUNK_SPAN_S * 1e9) and chunks >= 3, (chunks, newest)
    assert float(np.median(spans)) <= 1.1 * CHUNK_SPAN_S * 1e9, \
        sorted(spans)[::max(1, len(spans) // 20)]
    repaired = repair_bag(partial[0])
    assert repaired.out == out                      # the bag the recorder meant to write
    run = read_run_bag(out)
    restored = sum(t.stamp_ns.size for t in run.tracks.values())
    assert restored > 300 and set(run.tracks) == {'vessel_1', 'vessel_2', 'vessel_3'}
    assert sum(yaml_counts(out).values()) == complete
    assert sum(n for _, n in repaired.topics.values()) == complete


def yaml_counts(bag: Path) -> dict[str, int]:
    import yaml

    info = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    return {t['topic_metadata']['name']: t['message_count']
            for t in info['topics_with_message_count']}


@pytest.mark.timeout(graph_timeout(1.0, processes=True, extra_s=2.0))
def test_process_per_vessel_gives_the_same_bag(tmp_path: Path, ros_domain: int) -> None:
    from vessel_formation.cli.run_plan import plan
    _, lines = plan(PAPER, duration_s=1.0, mode='lockstep', rate_factor=1.0,
                    input_timeout_s=10.0, recording=True, process_per='vessel')
    assert lines == ['/vessel_1 vessel_nodes', '/vessel_2 vessel_nodes', '/vessel_3 vessel_nodes']
    env, tag = _tagged_env(ros_domain)
    out, ref = tmp_path / 'per_vessel', tmp_path / 'ref'
    proc = _run([str(PAPER), '--duration', '1', '--out', str(out), '--process-per', 'vessel'],
                env, tag)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert simulate.main([str(PAPER), '--duration', '1', '--out', str(ref), '--quiet']) == 0
    ra, rr = read_run_bag(out), read_run_bag(ref)
    for v in rr.tracks:
        for f in FIELDS:
            x, z = getattr(ra.tracks[v], f), getattr(rr.tracks[v], f)
            assert x.shape == z.shape and np.abs(x - z).max() <= 1e-12, (v, f)


def test_run_plan_default_startup_timeout_grows_with_the_process_count() -> None:
    """No --startup-timeout: 5 s per node process of the whole run, never below the nodes' 30 s;
    an explicit value is kept; every host of a split run plans the same value."""
    from vessel_formation.cli.run_plan import plan

    def timeout(**kw: object) -> float:
        params, _ = plan(PAPER, duration_s=None, mode='lockstep', rate_factor=1.0,
                         input_timeout_s=10.0, **kw)
        return params['/**']['ros__parameters']['startup_timeout_s']

    assert timeout(recording=True) == 65.0                        # 12 node processes + recorder
    assert timeout(recording=True, process_per='vessel') == 30.0    # 4 processes: the floor
    assert timeout(recording=True, startup_timeout_s=7.5) == 7.5
    assert timeout(recording=True, vessels=['vessel_1']) == 65.0    # the whole run's count
    # a group process starts its vessels' nodes one by one: allowed as much as per vessel
    assert timeout(recording=True, process_per='group', processes=2) == 30.0  # the floor


def test_run_plan_groups_contiguous_blocks_of_the_scenario_order(tmp_path: Path) -> None:
    """--process-per group: --processes blocks as equal as possible, in the scenario's order
    (a split host: of its own vessels); bad counts are refused before anything starts."""
    from vessel_formation.cli import generate
    from vessel_formation.cli.run_plan import default_processes, plan, vessel_blocks
    from vessel_formation.errors import ConfigError

    scenario = tmp_path / 'n7.yaml'
    assert generate.main(['--n', '7', '--duration', '1', '--out', str(scenario)]) == 0

    def lines(**kw: object) -> list[str]:
        return plan(scenario, duration_s=None, mode='lockstep', rate_factor=1.0,
                    input_timeout_s=10.0, recording=True, process_per='group', **kw)[1]

    assert lines(processes=3) == ['/ vessel_nodes --vessels vessel_1,vessel_2,vessel_3',
                                  '/ vessel_nodes --vessels vessel_4,vessel_5',
                                  '/ vessel_nodes --vessels vessel_6,vessel_7']
    assert lines(processes=1) == ['/ vessel_nodes --vessels ' + ','.join(
        f'vessel_{i}' for i in range(1, 8))]
    assert len(lines()) == min(default_processes(), 7)           # default: one per CPU
    assert lines(processes=2, vessels=['vessel_7', 'vessel_2', 'vessel_3']) == [
        '/ vessel_nodes --vessels vessel_2,vessel_3', '/ vessel_nodes --vessels vessel_7']
    assert lines(processes=2, vessels=[]) == []                  # a recorder-only host
    params = plan(scenario, duration_s=None, mode='lockstep', rate_factor=1.0,
                  input_timeout_s=10.0, recording=True)[0]
    assert plan(scenario, duration_s=None, mode='lockstep', rate_factor=1.0,
                input_timeout_s=10.0, recording=True, process_per='group',
                processes=2)[0]['/vessel_1/vessel_sim'] == params['/vessel_1/vessel_sim']
    assert vessel_blocks(list('abcde'), 2) == [list('abc'), list('de')]
    # the last block hosts the recorder: 0.8 times the others' share
    assert [[len(x) for x in vessel_blocks([str(i) for i in range(n)], p, recorder_last=True)]
            for n, p in ((12, 2), (24, 2), (12, 3), (3, 3), (2, 2), (1, 1))] == [
        [7, 5], [13, 11], [5, 4, 3], [1, 1, 1], [1, 1], [1]]
    assert plan(scenario, duration_s=None, mode='lockstep', rate_factor=1.0,
                input_timeout_s=10.0, recording=True, process_per='group', processes=2)[0][
        '/**']['ros__parameters']['startup_timeout_s'] == 40.0     # 5 s x (7 + 1)
    for bad, match in ((0, 'must be an integer >= 1'), (-1, 'must be an integer >= 1'),
                       (8, 'more processes than the 7 vessels')):
        with pytest.raises(ConfigError, match=match):
            lines(processes=bad)
    with pytest.raises(ConfigError, match='only with --process-per group'):
        plan(scenario, duration_s=None, mode='lockstep', rate_factor=1.0,
             input_timeout_s=10.0, recording=True, process_per='vessel', processes=2)


def test_run_plan_puts_the_recorder_in_the_last_group_process_where_it_can(
        tmp_path: Path) -> None:
    """An unsplit --process-per group run that records here: the last group process hosts the
    recorder (`--record`); --recorder own, a split run, faults.kill, another --process-per or
    no recorder here keep it in a process of its own; asking for `group` where it cannot be
    is an error naming the reason. The vessel_nodes processes that do not host it send it
    their topics in bundles where the plan knows every process (not split, no kill)."""
    from vessel_formation.cli.run_plan import plan
    from vessel_formation.errors import ConfigError

    def lines(scenario: Path = PAPER, **kw: object) -> list[str]:
        return plan(scenario, duration_s=None, mode='lockstep', rate_factor=1.0,
                    input_timeout_s=10.0, recording=True, **kw)[1]

    def params(scenario: Path = PAPER, **kw: object) -> dict:
        return plan(scenario, duration_s=None, mode='lockstep', rate_factor=1.0,
                    input_timeout_s=10.0, recording=True, **kw)[0]

    group = {'process_per': 'group', 'processes': 2}
    # the recorder's process takes the smaller block: recording costs it more than the
    # others' bundles to it cost theirs (run_plan.RECORDER_REMOTE_COST); the other process
    # sends it its topics in bundles (--bundle; the recorder's bundles parameter names their
    # vessels, one block per process)
    assert lines(**group, recording_here=True) == [
        '/ vessel_nodes --vessels vessel_1,vessel_2 --bundle',
        '/ vessel_nodes --vessels vessel_3 --record']
    assert params(**group, recording_here=True)['/recorder'] == {
        'ros__parameters': {'bundles': 'vessel_1,vessel_2'}}
    assert lines(**group, recording_here=True, recorder='group') == lines(
        **group, recording_here=True)
    plain = ['/ vessel_nodes --vessels vessel_1,vessel_2', '/ vessel_nodes --vessels vessel_3']
    assert lines(**group, recording_here=True, recorder='own') == [
        line + ' --bundle' for line in plain]
    assert params(**group, recording_here=True, recorder='own')['/recorder'] == {
        'ros__parameters': {'bundles': 'vessel_1,vessel_2;vessel_3'}}
    assert lines(process_per='vessel', recording_here=True) == [
        f'/vessel_{i} vessel_nodes --bundle' for i in (1, 2, 3)]
    assert params(process_per='vessel', recording_here=True)['/recorder'] == {
        'ros__parameters': {'bundles': 'vessel_1;vessel_2;vessel_3'}}
    # no bundles: one process per node, the recorder on another host, a split run, a kill
    assert '/recorder' not in params(recording_here=True)
    assert '/recorder' not in params(**group)
    assert lines(**group) == plain                               # --remote-recorder
    assert lines(**group, recording_here=True, vessels=['vessel_1', 'vessel_2', 'vessel_3']
                 ) == plain                                      # a split run
    assert not any('--record' in ln for ln in lines(process_per='vessel', recording_here=True))
    killed = tmp_path / 'killed.yaml'
    text = PAPER.read_text(encoding='utf-8')
    assert '\nfaults:' not in text
    killed.write_text(text + '\nfaults:\n  kill:\n    - {node: /vessel_1/observer, at_s: 1.0}\n',
                      encoding='utf-8')
    assert lines(killed, **group, recording_here=True) == plain
    assert '/recorder' not in params(killed, process_per='vessel', recording_here=True)
    for kw, match in (({**group, 'recorder': 'group'}, 'needs the recorder on this host'),
                      ({'process_per': 'vessel', 'recorder': 'group', 'recording_here': True},
                       'only with --process-per group'),
                      ({**group, 'recorder': 'group', 'recording_here': True,
                        'vessels': ['vessel_1', 'vessel_2']}, 'not in a split run'),
                      ({**group, 'recorder': 'elsewhere', 'recording_here': True},
                       'must be one of own, group')):
        with pytest.raises(ConfigError, match=match):
            lines(**kw)
    with pytest.raises(ConfigError, match='not with faults.kill'):
        lines(killed, **group, recorder='group', recording_here=True)
