"""The node graph at scale: discovery past 32 participants on loopback only, bad profiles,
one process per node at N = 9 (37 processes) equal to ``simulate``."""
from __future__ import annotations

import os
import re
import socket
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from vessel_formation import capacity, dds_profile
from vessel_formation.bag import read_run_bag
from vessel_formation.cli import generate, simulate
from vessel_formation.errors import ConfigError

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / 'config' / 'paper_formation.yaml'
SCRIPT = ROOT / 'scripts' / 'run_formation.sh'
FIELDS = ('eta', 'nu', 'tau', 'tau_d', 'tau_hat')
#: a participant slot past rmw_fastrtps's 32 (LOCALHOST) that no test process takes (the
#: profile probes slots 0-119: a domain's port block)
HIGH_SLOT = 110
#: RTPS parameter ids of the locators a participant announces (SPDP)
LOCATOR_PIDS = {0x31: 'default unicast', 0x32: 'metatraffic unicast',
                0x33: 'metatraffic multicast', 0x48: 'default multicast'}
LOCATOR_UDPV4, LOCATOR_SHM = 1, 16


def _local_env(domain: int) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items()
           if k not in (*dds_profile.PROFILE_VARS, dds_profile.MARKER_VAR, 'ROS_STATIC_PEERS')}
    env.update(ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    return env


def spdp_locators(datagram: bytes) -> list[tuple[str, int, str]]:
    """(kind of list, locator kind, address) of every locator in an SPDP announcement."""
    assert datagram[:4] == b'RTPS'
    out, i = [], 20
    while i + 4 <= len(datagram):
        sub_id, flags = datagram[i], datagram[i + 1]
        end = '<' if flags & 1 else '>'
        length = struct.unpack(end + 'H', datagram[i + 2:i + 4])[0]
        body = datagram[i + 4:i + 4 + length] if length else datagram[i + 4:]
        if sub_id == 0x15:                                   # DATA: serialized ParameterList
            to_inline = struct.unpack(end + 'H', body[2:4])[0]
            payload = body[4 + to_inline:]
            pe = '<' if payload[:2] in (b'\x00\x03', b'\x00\x01') else '>'
            k, plist = 0, payload[4:]
            while k + 4 <= len(plist):
                pid, plen = struct.unpack(pe + 'HH', plist[k:k + 4])
                if pid == 1:                                 # PID_SENTINEL
                    break
                if pid in LOCATOR_PIDS:
                    kind = struct.unpack(pe + 'i', plist[k + 4:k + 8])[0]
                    raw = plist[k + 12:k + 28]
                    addr = '.'.join(map(str, raw[12:])) if kind == LOCATOR_UDPV4 else raw.hex()
                    out.append((LOCATOR_PIDS[pid], kind, addr))
                k += 4 + plen
        i += 4 + length if length else len(datagram)
    return out


def test_shipped_profile_announces_loopback_only_and_reaches_slots_past_32(ros_domain: int
                                                                             ) -> None:
    """A node started the way the run scripts start it announces only 127.0.0.1 (and shared
    memory) and sends its announcement to participant slot 110 (rmw's own setting: 0-31)."""
    env = _local_env(ros_domain)
    dds_profile.apply(env)
    assert env['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'SYSTEM_DEFAULT'
    port = 7400 + 250 * ros_domain + 10 + 2 * HIGH_SLOT     # metatraffic unicast of the slot
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(('127.0.0.1', port))
        sock.settimeout(30.0)
        node = subprocess.Popen([sys.executable, '-c', 'import rclpy, time; rclpy.init(); '
                                 'n = rclpy.create_node("announcer"); time.sleep(8)'], env=env)
        try:
            datagram, _ = sock.recvfrom(65536)
        finally:
            node.kill()
            node.wait()
    locators = spdp_locators(datagram)
    udp = [(what, addr) for what, kind, addr in locators if kind == LOCATOR_UDPV4]
    assert udp, locators
    assert all(addr == '127.0.0.1' for _, addr in udp), locators
    assert {kind for _, kind, _ in locators} <= {LOCATOR_UDPV4, LOCATOR_SHM}, locators
    assert not [x for x in locators if 'multicast' in x[0]], locators


def test_rmw_localhost_alone_does_not_reach_slot_110(
        ros_domain: int) -> None:
    """Why the profile exists: without it no announcement reaches slot 110 (the 32-slot
    limit), so a 33rd process of the host is never discovered."""
    port = 7400 + 250 * ros_domain + 10 + 2 * HIGH_SLOT
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(('127.0.0.1', port))
        sock.settimeout(8.0)
        node = subprocess.Popen([sys.executable, '-c', 'import rclpy, time; rclpy.init(); '
                                 'n = rclpy.create_node("announcer"); time.sleep(6)'],
                                env=_local_env(ros_domain))
        try:
            with pytest.raises(socket.timeout):
                sock.recvfrom(65536)
        finally:
            node.kill()
            node.wait()


def test_discovery_env_choices(tmp_path: Path) -> None:
    ours = str(dds_profile.shipped_profile())
    local = dds_profile.discovery_env({'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST'})
    assert local['FASTRTPS_DEFAULT_PROFILES_FILE'] == ours
    assert local['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'SYSTEM_DEFAULT'
    applied = {'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST'}
    dds_profile.apply(applied)
    assert dds_profile.discovery_env(applied) == local          # idempotent
    # multi-host: widened later, or static peers: ours is taken back
    widened = {**applied, 'ROS_AUTOMATIC_DISCOVERY_RANGE': 'SUBNET'}
    dds_profile.apply(widened)
    assert widened == {'ROS_AUTOMATIC_DISCOVERY_RANGE': 'SUBNET'}
    peers = {**applied, 'ROS_STATIC_PEERS': '10.0.0.2'}
    dds_profile.apply(peers)
    assert peers == {'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST', 'ROS_STATIC_PEERS': '10.0.0.2'}
    assert dds_profile.discovery_env({'ROS_AUTOMATIC_DISCOVERY_RANGE': 'SUBNET'}) == {}
    # a profile of the user's own: kept, once checked
    own = tmp_path / 'mine.xml'
    own.write_text('<?xml version="1.0"?><dds><profiles/></dds>')
    env = {'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST', 'FASTDDS_DEFAULT_PROFILES_FILE': str(own)}
    assert dds_profile.discovery_env(env) == {}


@pytest.mark.parametrize('content, problem', [
    (None, 'cannot be read'),
    ('<dds><profiles>', 'not well-formed XML'),
    ('<yaml/>', 'root element'),
])
def test_bad_user_profile_is_refused_before_any_node_starts(tmp_path: Path, ros_domain: int,
                                                           content: str | None, problem: str
                                                           ) -> None:
    profile = tmp_path / 'profile.xml'
    if content is not None:
        profile.write_text(content)
    with pytest.raises(ConfigError, match=problem):
        dds_profile.discovery_env({'FASTRTPS_DEFAULT_PROFILES_FILE': str(profile)})
    env = dict(_local_env(ros_domain), FASTRTPS_DEFAULT_PROFILES_FILE=str(profile))
    out = tmp_path / 'bag'
    proc = subprocess.run(['bash', str(SCRIPT), str(PAPER), '--duration', '0.1', '--out',
                           str(out)], env=env, capture_output=True, text=True, timeout=120,
                          stdin=subprocess.DEVNULL)
    assert proc.returncode == 2, proc.stderr
    assert f'FASTRTPS_DEFAULT_PROFILES_FILE={profile}' in proc.stderr
    assert problem in proc.stderr
    assert 'ready' not in proc.stderr and not out.exists()        # nothing started
    # a node started by hand refuses it too, before it joins DDS
    node = subprocess.run([sys.executable, '-m', 'vessel_formation.nodes.vessel_sim',
                           '--ros-args', '-p', f'scenario_file:={PAPER}'], env=env,
                          capture_output=True, text=True, timeout=120)
    assert node.returncode == 2 and problem in node.stderr, node.stderr


def test_one_process_per_node_at_n9_starts_and_equals_simulate(tmp_path: Path,
                                                               ros_domain: int) -> None:
    """37 processes (past the old 32-participant limit): the run connects, completes 1 s of
    lock-step, and its bag is `simulate`'s bit for bit."""
    scenario = tmp_path / 'n9.yaml'
    assert generate.main(['--n', '9', '--duration', '1', '--out', str(scenario)]) == 0
    out, ref = tmp_path / 'graph', tmp_path / 'ref'
    env = _local_env(ros_domain)
    # start-up is CPU-bound on a small machine: 37 Python processes import rclpy at once
    proc = subprocess.run(['bash', str(SCRIPT), str(scenario), '--out', str(out),
                           '--startup-timeout', '600', '--timeout', '120'], env=env,
                          capture_output=True, text=True, timeout=1800,
                          stdin=subprocess.DEVNULL)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert simulate.main([str(scenario), '--out', str(ref), '--quiet']) == 0
    got, want = read_run_bag(out), read_run_bag(ref)
    assert len(got.tracks) == 9
    for v, track in want.tracks.items():
        assert got.tracks[v].stamp_ns.size == 101
        for f in FIELDS:
            assert np.array_equal(getattr(got.tracks[v], f), getattr(track, f)), (v, f)


def raw_messages(bag: Path) -> dict[str, list[tuple[int, bytes]]]:
    """Every topic's (log time, serialized message) in the bag's order."""
    from rosbags.rosbag2 import Reader

    out: dict[str, list[tuple[int, bytes]]] = {}
    with Reader(bag) as reader:
        for conn, stamp, data in reader.messages():
            out.setdefault(conn.topic, []).append((stamp, bytes(data)))
    return out


#: run_formation.sh options of each mode of the test below (group: two processes, the recorder
#: in the second by default; group_own: the recorder in a process of its own)
MODE_ARGS = {'node': ['--process-per', 'node'], 'vessel': ['--process-per', 'vessel'],
             'group': ['--process-per', 'group', '--processes', '2'],
             'group_own': ['--process-per', 'group', '--processes', '2', '--recorder', 'own']}


def plan_lines(scenario: Path, mode: str) -> list[str]:
    """run_plan's process lines of a recorded run in ``mode`` (:data:`MODE_ARGS`)."""
    from vessel_formation.cli.run_plan import plan

    args = MODE_ARGS[mode]
    return plan(scenario, duration_s=None, mode='lockstep', rate_factor=1.0,
                input_timeout_s=10.0, recording=True, recording_here=True,
                process_per=args[1], processes=2 if '--processes' in args else None,
                recorder='own' if '--recorder' in args else None)[1]


@pytest.mark.parametrize(('n', 'modes'), [(3, ('vessel', 'node', 'group')),
                                          (6, ('vessel', 'node', 'group', 'group_own'))])
def test_per_vessel_per_group_and_per_node_give_identical_bags(
        tmp_path: Path, ros_domain: int, n: int, modes: tuple[str, ...]) -> None:
    """`vessel_nodes` passes messages between the nodes of its process in process (and still
    publishes every topic on DDS): the bag of one process per vessel, and of two group
    processes (`--process-per group --processes 2`: at N = 6 three vessels each, a ring
    edge and every vessel's own topics in process, the other edges across), with the recorder
    in the second group process (its vessels' topics reach it in process, the others' in
    bundles) or at N = 6 in one of its own, is the one-process-per-node bag (every topic to
    the recorder over DDS) and `simulate`'s, every topic's messages byte for byte, every topic
    complete. Every vessel_nodes process that does not host the recorder sends it its topics
    in bundles (`--bundle`), each message once."""
    scenario = tmp_path / f'n{n}.yaml'
    assert generate.main(['--n', str(n), '--duration', '1', '--out', str(scenario)]) == 0
    env = dict(_local_env(ros_domain), VESSEL_FORMATION_LOOP_STATS='1')   # loop counters
    bags = {}
    for mode in modes:
        out = bags[mode] = tmp_path / mode
        proc = subprocess.run(['bash', str(SCRIPT), str(scenario), '--out', str(out),
                               *MODE_ARGS[mode], '--startup-timeout', '600',
                               '--timeout', '120'], env=env, capture_output=True, text=True,
                              timeout=1800, stdin=subprocess.DEVNULL)
        assert proc.returncode == 0, proc.stderr[-3000:]
        # where the recorder ran: its process's loop (the recorder its first node) has
        # in-process links only when it shares the process with vessels
        links = re.findall(r'\[recorder\]: lean loop: .* \((\d+) in-process links\)',
                           proc.stderr)
        assert len(links) == 1, proc.stderr[-3000:]
        assert (int(links[0]) > 0) == (mode == 'group'), (mode, links)
        # every vessel_nodes process but the recorder's sent its topics in bundles (each
        # vessel's 4 topics x 101 messages; run_plan's --bundle lines), one per node none
        sent = [int(k) for k in re.findall(r'bundles: (\d+) messages in \d+ bundles',
                                           proc.stderr)]
        lines = [ln for ln in plan_lines(scenario, mode) if ln.endswith(' --bundle')]
        vessels = sum(len(ln.split()[3].split(',')) if '--vessels' in ln else 1
                      for ln in lines)
        assert len(sent) == len(lines) and sum(sent) == 4 * 101 * vessels, (mode, sent)
        assert (vessels > 0) == (mode != 'node'), mode
    bags['simulate'] = tmp_path / 'simulate'
    assert simulate.main([str(scenario), '--out', str(bags['simulate']), '--quiet']) == 0
    want = read_run_bag(bags['node'])
    assert len(want.tracks) == n
    raw = raw_messages(bags['node'])
    assert len(raw) == 4 * n + 1                    # every vessel's 4 topics and the scenario
    for mode in (*modes, 'simulate'):
        got = read_run_bag(bags[mode])
        assert set(got.tracks) == set(want.tracks), mode
        for v, track in want.tracks.items():
            assert got.tracks[v].stamp_ns.size == 101, (mode, v)
            for f in FIELDS:
                assert np.array_equal(getattr(got.tracks[v], f), getattr(track, f)), (mode, v, f)
        assert raw_messages(bags[mode]) == raw, mode


def test_vessel_nodes_with_bad_vessels_starts_nothing(tmp_path: Path, ros_domain: int) -> None:
    """`vessel_nodes --vessels`: --help; malformed or repeated names, vessels the scenario
    lacks and an __ns remap (each node is in its own vessel's namespace) are exit 2 naming
    the problem, before any node is connected."""
    env = _local_env(ros_domain)
    exe = [sys.executable, '-m', 'vessel_formation.nodes.vessel_nodes']
    ros = ['--ros-args', '-p', f'scenario_file:={PAPER}', '-p', 'startup_timeout_s:=60.0']

    def run(*args: str) -> subprocess.CompletedProcess:
        return subprocess.run([*exe, *args], env=env, capture_output=True, text=True,
                              timeout=120, stdin=subprocess.DEVNULL)

    help_ = run('--help')
    assert help_.returncode == 0 and '--vessels' in help_.stdout
    for args, problem in (
            (('--vessels', 'vessel_1,,vessel_2'), 'expects comma-separated vessel names'),
            (('--vessels', 'vessel_1,vessel_1'), 'names a vessel twice'),
            (('--vessels', ''), 'names no vessel'),
            (('--vessels', 'vessel_1,vessel_9', *ros), 'vessel_9 not a vessel of'),
            (('--vessels', 'vessel_2', *ros, '-r', '__ns:=/vessel_1'), 'give no __ns remap')):
        proc = run(*args)
        assert proc.returncode == 2 and problem in proc.stderr, (args, proc.stderr)
        assert 'ready' not in proc.stderr and 'Traceback' not in proc.stderr, proc.stderr


def test_vessel_nodes_record_with_bad_input_starts_nothing(tmp_path: Path,
                                                          ros_domain: int) -> None:
    """`vessel_nodes --record`: without --vessels, without `out`, onto an existing bag, with a
    node of the process to be killed (faults.kill would take the recorder along) or a vessel
    the scenario lacks: exit 2 naming the problem, no node connected, no bag written (an
    existing one left as it was)."""
    env = _local_env(ros_domain)
    exe = [sys.executable, '-m', 'vessel_formation.nodes.vessel_nodes']
    killed = tmp_path / 'killed.yaml'
    killed.write_text(PAPER.read_text(encoding='utf-8') + '\nfaults:\n  kill:\n'
                      '    - {node: /vessel_2/observer, at_s: 1.0}\n', encoding='utf-8')
    bag, existing = tmp_path / 'bag', tmp_path / 'existing'
    existing.mkdir()
    (existing / 'metadata.yaml').write_text('kept\n', encoding='utf-8')

    def ros(scenario: Path = PAPER, out: Path | None = bag) -> list[str]:
        return ['--ros-args', '-p', f'scenario_file:={scenario}', '-p',
                'startup_timeout_s:=60.0', *(['-p', f'out:={out}'] if out else [])]

    for args, problem in (
            (('--record', *ros()), '--record: only with --vessels'),
            (('--vessels', 'vessel_1', '--record', *ros(out=None)), 'parameter out: required'),
            (('--vessels', 'vessel_1', '--record', *ros(out=existing)), 'exists already'),
            (('--vessels', 'vessel_1,vessel_2', '--record', *ros(killed)),
             '--record: faults.kill ends /vessel_2/observer'),
            (('--vessels', 'vessel_1,vessel_9', '--record', *ros()), 'vessel_9 not a vessel of'),
            (('--vessels', 'vessel_1', '--record=yes', *ros()), 'ignored explicit argument')):
        proc = subprocess.run([*exe, *args], env=env, capture_output=True, text=True,
                              timeout=120, stdin=subprocess.DEVNULL)
        assert proc.returncode == 2 and problem in proc.stderr, (args, proc.stderr)
        assert not re.search(r'\bready\b', proc.stderr), proc.stderr
        assert 'Traceback' not in proc.stderr, proc.stderr
        assert not bag.exists() and not list(tmp_path.glob('*.partial-*')), args
        assert (existing / 'metadata.yaml').read_text(encoding='utf-8') == 'kept\n'


def test_mismatched_scenario_digests_fail_fast_naming_both(tmp_path: Path,
                                                          ros_domain: int) -> None:
    """Two halves of a split run started with different run options (here the duration):
    the nodes see each other's digest in the ready announcements and exit 2 naming both
    nodes, hosts and digests, long before the start-up timeout."""
    env = _local_env(ros_domain)
    # a node still starting when the others heard the mismatch and left never hears it: the
    # script's watchdog stops it the input timeout + 15 s after the first failure, so a short
    # input timeout (it plays no other part before the start) keeps the test short
    common = ['--startup-timeout', '600', '--timeout', '5']
    a = subprocess.Popen(['bash', str(SCRIPT), str(PAPER), '--vessels', 'vessel_1',
                          '--remote-recorder', '--duration', '1', *common], env=env,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         stdin=subprocess.DEVNULL)
    b = subprocess.Popen(['bash', str(SCRIPT), str(PAPER), '--vessels', 'vessel_2,vessel_3',
                          '--out', str(tmp_path / 'bag'), '--duration', '2', *common], env=env,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         stdin=subprocess.DEVNULL)
    # well inside the 600 s start-up timeout: a timeout would fail this test instead
    _, err_a = a.communicate(timeout=400)
    _, err_b = b.communicate(timeout=400)
    assert a.returncode != 0 and b.returncode != 0
    for err in (err_a, err_b):
        assert 'scenario mismatch' in err and 'failed (exit 2)' in err, err[-3000:]
        assert 'did not connect' not in err
    line = next(ln for ln in err_a.splitlines() if 'scenario mismatch' in ln)
    digests = re.findall(r'\b[0-9a-f]{16}\b', line)
    assert len(set(digests)) == 2, line
    # nothing of the mismatched run is recorded: the recorder removes its bag when it heard
    # the mismatch itself; stopped by the script before it did, it leaves a valid, empty bag
    bag = tmp_path / 'bag'
    if bag.exists():
        import yaml
        info = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
        data = [t for t in info['topics_with_message_count']
                if t['topic_metadata']['name'] != '/vessel_formation/scenario']
        assert all(t['message_count'] == 0 for t in data), data


def test_unknown_process_per_and_a_run_too_large_for_memory_start_nothing(
        tmp_path: Path, ros_domain: int) -> None:
    env = _local_env(ros_domain)
    out = tmp_path / 'bag'
    bad = subprocess.run(['bash', str(SCRIPT), str(PAPER), '--process-per', 'host', '--out',
                          str(out)], env=env, capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2
    assert "--process-per: must be node, vessel or group (got 'host')" in bad.stderr
    bad = subprocess.run(['bash', str(SCRIPT), str(PAPER), '--process-per', 'vessel',
                          '--processes', '2', '--out', str(out)], env=env, capture_output=True,
                         text=True, timeout=120)
    assert bad.returncode == 2 and '--processes: only with --process-per group' in bad.stderr
    for args, problem in ((['--process-per', 'group', '--recorder', 'elsewhere', '--out',
                            str(out)], "--recorder: must be one of own, group (got 'elsewhere')"),
                          (['--process-per', 'vessel', '--recorder', 'group', '--out', str(out)],
                           '--recorder: only with --process-per group'),
                          (['--process-per', 'group', '--recorder', 'group'],
                           '--recorder: needs the recorder on this host (--out)'),
                          (['--log-dir', str(PAPER / 'logs'), '--out', str(out)],
                           f'--log-dir: {PAPER / "logs"}: cannot create or write to it')):
        bad = subprocess.run(['bash', str(SCRIPT), str(PAPER), *args], env=env,
                             capture_output=True, text=True, timeout=120)
        assert bad.returncode == 2 and problem in bad.stderr, (args, bad.stderr)
        assert not out.exists() and 'ready' not in bad.stderr
    for processes, problem in (('0', 'must be an integer >= 1'),
                               ('4', 'more processes than the 3 vessels')):
        bad = subprocess.run(['bash', str(SCRIPT), str(PAPER), '--process-per', 'group',
                              '--processes', processes, '--out', str(out)], env=env,
                             capture_output=True, text=True, timeout=120)
        assert bad.returncode == 2 and problem in bad.stderr, bad.stderr
    huge = tmp_path / 'n400.yaml'
    assert generate.main(['--n', '400', '--duration', '1', '--out', str(huge)]) == 0
    available = capacity.available_mb()
    # --process-per group: the recorder in the last group process (run_plan's default)
    for mode, processes in (('node', 1601), ('vessel', 401), ('group', 200)):
        need = capacity.needed_mb(processes - 1 if mode == 'node' else 0,
                                  400 if mode == 'vessel' else 0, mode != 'group',
                                  [2] * 200 if mode == 'group' else [],
                                  group_recorder=mode == 'group')
        if available is None or need <= capacity.MAX_SHARE * available:
            continue                    # a machine this large would really start it
        extra = ['--processes', '200'] if mode == 'group' else []
        proc = subprocess.run(['bash', str(SCRIPT), str(huge), '--process-per', mode, *extra,
                               '--out', str(out)], env=env, capture_output=True, text=True,
                              timeout=300)
        assert proc.returncode == 2, proc.stderr
        assert f'needs {processes} node processes' in proc.stderr
        assert 'MB of memory are available' in proc.stderr
        assert not out.exists() and 'ready' not in proc.stderr
    with pytest.raises(ConfigError, match='needs 5 node processes, about'):
        capacity.check(4, 0, True, available=100.0)
    capacity.check(4, 0, True, available=100_000.0)
    # a group process holds one vessel's process and each further vessel's four nodes
    assert capacity.plan_processes('/v1 vessel_sim\n/v1 observer\n/v2 vessel_nodes\n'
                                   '/ vessel_nodes --vessels v3,v4,v5\n') == (2, 1, [3], False)
    assert capacity.needed_mb(0, 0, False, [3]) == pytest.approx(
        capacity.PEAK_MB['vessel_nodes'] + 2 * capacity.PEAK_MB['group vessel']
        + capacity.PEAK_MB['ros2 run wrapper'])
    # ... and a recorder hosted in one (--record): its share, no process of its own
    assert capacity.plan_processes('/ vessel_nodes --vessels v1,v2\n'
                                   '/ vessel_nodes --vessels v3 --record\n') == (0, 0, [2, 1],
                                                                              True)
    assert capacity.needed_mb(0, 0, False, [2, 1], group_recorder=True) == pytest.approx(
        capacity.group_mb(2) + capacity.group_mb(1) + capacity.PEAK_MB['group recorder']
        + 2 * capacity.PEAK_MB['ros2 run wrapper'])
    with pytest.raises(ConfigError, match='needs 3 node processes.*per vessel_nodes --vessels'):
        capacity.check(0, 0, True, 100.0, [6, 6])
