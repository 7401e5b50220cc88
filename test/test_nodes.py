"""Launch-free integration tests: the node classes spun inside pytest on a private domain."""
from __future__ import annotations

import re
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from conftest import PaceProbe, check_steps_follow_the_probe, graph_timeout, spin_until

rclpy = pytest.importorskip('rclpy')

from geometry_msgs.msg import WrenchStamped  # noqa: E402
from nav_msgs.msg import Odometry  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402

from vessel_formation.lockstep import ENGINES  # noqa: E402
from vessel_formation.nodes.base import (  # noqa: E402
    DATA_QOS,
    EXIT_TIMEOUT,
    StartBarrier,
    StartupError,
    decode_odometry,
    decode_wrench,
    endpoint_gaps,
)
from vessel_formation.nodes.disturbance_injector import DisturbanceInjectorNode  # noqa: E402
from vessel_formation.nodes.formation_controller import FormationControllerNode  # noqa: E402
from vessel_formation.nodes.observer import ObserverNode  # noqa: E402
from vessel_formation.nodes.vessel_sim import VesselSimNode  # noqa: E402
from vessel_formation.scenario import load_scenario  # noqa: E402
from vessel_formation.simulation import run_scenario  # noqa: E402
from vessel_formation.wire.cdr import OdometryCodec  # noqa: E402
from vessel_formation.wire.names import ODOM  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / 'config' / 'paper_formation.yaml'
NODE_CLASSES = {'vessel_sim': VesselSimNode, 'disturbance_injector': DisturbanceInjectorNode,
                'observer': ObserverNode, 'formation_controller': FormationControllerNode}
assert set(NODE_CLASSES) == set(ENGINES)


class Collector:
    """A plain node recording every scenario topic it hears (stands in for the recorder)."""

    def __init__(self, ctx: Any, vessels: list[str], realtime: bool = False) -> None:
        self.node = rclpy.create_node('collector', context=ctx)
        self.got: dict[tuple[str, str], dict[int, Any]] = {}
        #: steady wall time [s] each sample arrived, by stamp
        self.when: dict[tuple[str, str], dict[int, float]] = {}
        self.subs = []
        for v in vessels:
            self._sub(v, ODOM, Odometry, decode_odometry)
            # in real time the simulators also publish the wrench they applied
            for role in ('control_wrench', 'disturbance_true', 'disturbance_estimate',
                         *(('applied_wrench',) if realtime else ())):
                self._sub(v, role, WrenchStamped, decode_wrench)
        # like the recorder: join the run's start barrier once every topic is matched
        self.barrier = StartBarrier(self.node, 0)
        self.node.create_timer(0.01, lambda: self.barrier.update(
            not endpoint_gaps([], self.subs)))

    def _sub(self, v: str, role: str, cls: type, decode: Any) -> None:
        store = self.got.setdefault((v, role), {})
        when = self.when.setdefault((v, role), {})

        def cb(data: bytes) -> None:
            stamp, value, _ = decode(data)        # the nodes' own decoders
            store[stamp] = value
            when.setdefault(stamp, time.monotonic())
        self.subs.append(self.node.create_subscription(cls, f'/{v}/{role}', cb, DATA_QOS,
                                                       raw=True))

    def series(self, v: str, role: str) -> list[Any]:
        store = self.got[(v, role)]
        return [store[s] for s in sorted(store)]


def make_nodes(ctx: Any, scenario_file: Path, **params: Any) -> list[Any]:
    scenario = load_scenario(scenario_file)
    overrides = [Parameter('scenario_file', value=str(scenario_file))]
    overrides += [Parameter(k, value=v) for k, v in params.items()]
    clock = [Parameter('publish_clock', value=True)]    # the leader's simulator, as run_plan
    return [cls(context=ctx, namespace=f'/{v}', parameter_overrides=overrides + (
                clock if cls is VesselSimNode and v == scenario.graph.leader else []))
            for v in scenario.vessels for cls in NODE_CLASSES.values()]


@pytest.fixture
def graph(ros_context: Any):
    """Factory: nodes of a scenario + a collector in one executor; torn down in order."""
    made: list[Any] = []
    executor = SingleThreadedExecutor(context=ros_context)

    def build(scenario_file: Path = PAPER, collect: bool = True, **params: Any):
        nodes = make_nodes(ros_context, scenario_file, recording=collect, **params)
        collector = Collector(ros_context, list(load_scenario(scenario_file).vessels),
                              realtime=params.get('mode') == 'realtime') \
            if collect else None
        for n in nodes + ([collector.node] if collector else []):
            executor.add_node(n)
            made.append(n)
        return nodes, collector, executor

    yield build
    executor.shutdown()
    for n in made:
        n.destroy_node()


def test_node_graph_equals_in_process_simulation(graph) -> None:
    nodes, col, ex = graph(duration_s=2.0)
    assert spin_until(ex, lambda: all(n.finished for n in nodes), 60.0)
    assert [n.exit_code for n in nodes] == [0] * len(nodes)
    spin_until(ex, lambda: all(len(col.got[(v, 'disturbance_estimate')]) == 201
                               for v in ('vessel_1', 'vessel_2', 'vessel_3')), 5.0)
    ref = run_scenario(load_scenario(PAPER).with_overrides(duration_s=2.0))
    for v, track in ref.items():
        odom = col.series(v, ODOM)
        assert len(odom) == 201
        nu = np.array([o[1] for o in odom])
        xy = np.array([o[0][:2] for o in odom])
        est = np.array(col.series(v, 'disturbance_estimate'))
        tau = np.array(col.series(v, 'control_wrench'))
        assert np.abs(nu - track.nu).max() <= 1e-12
        assert np.abs(xy - track.eta[:, :2]).max() <= 1e-12
        assert np.abs(est - track.tau_hat).max() <= 1e-12
        assert np.abs(tau - track.tau).max() <= 1e-12
        assert np.abs(est).max() > 0.1          # the comparison is not between zeros


def test_a_finished_node_waits_for_acknowledgements_without_holding_the_others(graph) -> None:
    """A node whose run is complete stays until its samples are acknowledged, and the other
    nodes spun with it (a group process: one loop) go on meanwhile; it closes with exit 0
    once they are. The leader's injector finishes first (a window ahead): its publisher
    reports 'not acknowledged' for 0.3 s here."""
    nodes, _, ex = graph(duration_s=1.0, collect=False)
    inj = next(n for n in nodes if n.get_fully_qualified_name()
               == '/vessel_1/disturbance_injector')
    others = [n for n in nodes if n is not inj]
    real = inj.publisher.wait_for_all_acked
    seen: dict[str, Any] = {}

    def slow_acks(timeout: Any) -> bool:
        now = time.monotonic()
        first = seen.setdefault('first', (now, sum(n.engine.k for n in others)))
        if now - first[0] < 0.3:
            return False
        seen.setdefault('acked', sum(n.engine.k for n in others))
        return bool(real(timeout))
    inj.publisher.wait_for_all_acked = slow_acks
    assert spin_until(ex, lambda: all(n.finished for n in nodes), 60.0)
    assert [n.exit_code for n in nodes] == [0] * len(nodes)
    assert 'first' in seen and 'acked' in seen
    assert seen['acked'] > seen['first'][1]   # the others stepped while it waited


def _chain_scenario(tmp_path: Path) -> Path:
    """The paper scenario on a chain graph: 1 -> 2 -> 3 (vessel_3 does not hear the leader)."""
    cfg = yaml.safe_load(PAPER.read_text())
    cfg['graph']['neighbours'] = {'vessel_2': {'vessel_1': 1.0}, 'vessel_3': {'vessel_2': 1.0}}
    path = tmp_path / 'chain.yaml'
    path.write_text(yaml.safe_dump(cfg))
    return path


def test_controllers_subscribe_to_exactly_their_graph_neighbours(graph, tmp_path) -> None:
    nodes, _, ex = graph(_chain_scenario(tmp_path), collect=False, duration_s=0.5)
    spin_until(ex, lambda: False, 0.5)
    probe = nodes[0]
    expected = {'vessel_1': {'/vessel_1/odom'},
                'vessel_2': {'/vessel_2/odom', '/vessel_1/odom'},
                'vessel_3': {'/vessel_3/odom', '/vessel_2/odom'}}
    for v, topics in expected.items():
        subs = probe.get_subscriber_names_and_types_by_node('formation_controller', f'/{v}')
        odom_topics = {name for name, types in subs if 'nav_msgs/msg/Odometry' in types}
        assert odom_topics == topics
        # and the ROS graph agrees from the topics' side
        for j in ('vessel_1', 'vessel_2', 'vessel_3'):
            infos = probe.get_subscriptions_info_by_topic(f'/{j}/odom')
            hears = any(i.node_name == 'formation_controller' and i.node_namespace == f'/{v}'
                        for i in infos)
            assert hears == (f'/{j}/odom' in topics)


def _node(nodes: list[Any], vessel: str, name: str) -> Any:
    return next(n for n in nodes if n.get_namespace() == f'/{vessel}' and n.get_name() == name)


def test_dead_node_is_reported_and_its_dependants_exit_within_timeout(graph) -> None:
    nodes, _, ex = graph(collect=False, duration_s=5.0, input_timeout_s=1.0)
    victim = _node(nodes, 'vessel_2', 'formation_controller')
    assert spin_until(ex, lambda: victim.engine.k >= 50, 30.0)
    ex.remove_node(victim)                       # the node dies: no more commands for vessel_2
    victim.destroy_node()
    nodes.remove(victim)
    assert spin_until(ex, lambda: all(n.finished for n in nodes), 30.0)
    codes = {(n.get_namespace(), n.get_name()): n.exit_code for n in nodes}
    # the leader hears nobody: it completes; everything downstream of vessel_2's missing
    # commands stalls and says so
    done = {k for k in codes if k[0] == '/vessel_1'}
    assert all(codes[k] == 0 for k in done)
    assert all(c == EXIT_TIMEOUT for k, c in codes.items() if k not in done)
    sim2 = _node(nodes, 'vessel_2', 'vessel_sim')
    assert [k.topic for k, _ in sim2.engine.missing()] == ['/vessel_2/control_wrench']
    ctrl3 = _node(nodes, 'vessel_3', 'formation_controller')
    assert [k.topic for k, _ in ctrl3.engine.missing()] == ['/vessel_2/odom']


def test_feedforward_controller_reports_the_missing_estimate(graph) -> None:
    nodes, _, ex = graph(collect=False, duration_s=30.0, input_timeout_s=1.0, feedforward=True)
    victim = _node(nodes, 'vessel_2', 'observer')
    ctrl = _node(nodes, 'vessel_2', 'formation_controller')
    assert spin_until(ex, lambda: ctrl.engine.k >= 20, 30.0)
    ex.remove_node(victim)
    victim.destroy_node()
    nodes.remove(victim)
    assert spin_until(ex, lambda: ctrl.finished, 10.0)
    assert ctrl.exit_code == EXIT_TIMEOUT
    assert [k.topic for k, _ in ctrl.engine.missing()] == ['/vessel_2/disturbance_estimate']


def test_nan_and_stale_messages_are_dropped_and_counted(graph, ros_context) -> None:
    nodes, col, ex = graph(duration_s=1.0)
    obs = _node(nodes, 'vessel_3', 'observer')
    # a hostile publisher on the observer's odometry topic
    bad = rclpy.create_node('hostile', context=ros_context)
    pub = bad.create_publisher(Odometry, '/vessel_3/odom', DATA_QOS)
    ex.add_node(bad)
    enc = OdometryCodec('map', 'vessel_3/base_link').encode
    assert spin_until(ex, lambda: obs.engine.k >= 10, 30.0)
    pub.publish(enc(obs.engine.clock.stamp(obs.engine.k + 50), 0, 0, 0, 1, np.nan, 0, 0))
    pub.publish(enc(0, 0, 0, 0, 1, 0, 0, 0))              # stale
    assert spin_until(ex, lambda: all(n.finished for n in nodes), 60.0)
    assert all(n.exit_code == 0 for n in nodes)
    assert obs.rejected.get('/vessel_3/odom: non-finite twist.twist.linear.x') == 1
    assert obs.rejected.get('/vessel_3/odom: stamp of a step already taken', 0) \
        + obs.rejected.get('/vessel_3/odom: duplicate stamp', 0) >= 1
    # the state was not corrupted: the estimates equal the undisturbed in-process run
    ref = run_scenario(load_scenario(PAPER).with_overrides(duration_s=1.0))
    spin_until(ex, lambda: len(col.got[('vessel_3', 'disturbance_estimate')]) == 101, 5.0)
    est = np.array(col.series('vessel_3', 'disturbance_estimate'))
    assert np.abs(est - ref['vessel_3'].tau_hat).max() <= 1e-12
    ex.remove_node(bad)
    bad.destroy_node()


@pytest.mark.timeout(graph_timeout(0.0, extra_s=4.0))       # + the start-up timeout
def test_a_start_up_that_does_not_connect_says_why_before_and_at_its_timeout(
        graph, ros_domain, capfd) -> None:
    """Discovery falls short (the run expects 14 nodes, 13 exist): each node says, half-way
    through its start-up timeout and again when it gives up, how many nodes it discovered and
    heard, and what to check."""
    nodes, _, ex = graph(ready_nodes=14, startup_timeout_s=4.0)
    assert spin_until(ex, lambda: all(n.finished for n in nodes), graph_timeout(0.0) + 4.0)
    assert [n.exit_code for n in nodes] == [EXIT_TIMEOUT] * len(nodes)
    err = capfd.readouterr().err
    hint = (r'(\d+) of 14 nodes of the run discovered, (\d+) announced ready; check that '
            f'every node runs with ROS_DOMAIN_ID={ros_domain} and the same scenario, that '
            r'discovery reaches them \(ROS_AUTOMATIC_DISCOVERY_RANGE=')
    for n in nodes:
        logger = re.escape(n.get_fully_qualified_name()[1:].replace('/', '.'))
        warn = re.search(rf'\[{logger}\]: not connected after \d+ of 4 s: waiting for .*; '
                         + hint, err)
        fail = re.search(rf'\[{logger}\]: the graph did not connect within 4 s: waiting for '
                         rf'13 of 14 nodes ready .*; {hint}', err)
        assert warn and fail and warn.start() < fail.start(), err[-3000:]
        assert fail.groups() == ('13', '13')     # 12 nodes and the collector


@pytest.mark.parametrize('params, needle', [
    ({'input_timeout_s': -1.0}, 'parameter input_timeout_s'),
    ({'mode': 'warp'}, 'parameter mode'),
    ({'vessel': 'vessel_9'}, 'parameter vessel'),
    ({'scenario_file': '/nonexistent.yaml'}, 'parameter scenario_file'),
    ({'rate_hz': 300.0}, 'rate'),
    ({'extra_subscribers': -1}, 'parameter extra_subscribers'),
])
def test_bad_parameters_fail_at_start_naming_the_parameter(ros_context, params, needle
                                                           ) -> None:
    overrides = [Parameter('scenario_file', value=str(PAPER))]
    overrides = [p for p in overrides if p.name not in params]
    overrides += [Parameter(k, value=v) for k, v in params.items()]
    with pytest.raises(StartupError, match=needle):
        ObserverNode(context=ros_context, namespace='/vessel_1', parameter_overrides=overrides)


def test_bad_observer_gains_fail_naming_the_parameter(ros_context) -> None:
    overrides = [Parameter('scenario_file', value=str(PAPER)), Parameter('p', value=103)]
    with pytest.raises(StartupError, match='p'):
        ObserverNode(context=ros_context, namespace='/vessel_1', parameter_overrides=overrides)
    overrides = [Parameter('scenario_file', value=str(PAPER)), Parameter('method', value='x')]
    with pytest.raises(StartupError, match='unknown observer'):
        ObserverNode(context=ros_context, namespace='/vessel_1', parameter_overrides=overrides)


def test_parameters_are_declared_with_descriptions(ros_context) -> None:
    node = ObserverNode(context=ros_context, namespace='/vessel_1',
                        parameter_overrides=[Parameter('scenario_file', value=str(PAPER))])
    try:
        names = [n for n in node._parameters if n != 'use_sim_time']
        assert {'scenario_file', 'mode', 'input_timeout_s', 'method', 'ke1', 'ke2'} <= set(names)
        for desc in node.describe_parameters(names):
            assert desc.description, desc.name
        assert node.get_parameter('ke2').value == 100.25
    finally:
        node.destroy_node()


def realtime_pace_checks(col: Collector, probe: PaceProbe, t0: float, wall: float,
                         n_steps: int, period_s: float, rate_factor: float) -> None:
    """The leader's simulator stepped at ``rate_factor`` x real time, bounded from both sides:
    never faster (each step waits for a tick of period / rate_factor: a hard lower bound on
    the wall time), and once per tick the machine delivered at that rate (the probe), so a
    simulator that ignored rate_factor or ran flat out fails on any machine."""
    tick_s = period_s / rate_factor
    # the first tick after start-up may have been due up to one tick before it
    assert wall >= (n_steps - 2) * tick_s, (wall, n_steps, tick_s)
    when = col.when[('vessel_1', ODOM)]
    stamps = sorted(when)
    assert len(stamps) == n_steps + 1
    t_first, t_last = when[stamps[1]], when[stamps[-1]]     # from the first tick to the end
    assert t0 <= t_first < t_last
    check_steps_follow_the_probe(n_steps - 1, probe, t_first, t_last, '/vessel_1/vessel_sim')


@pytest.mark.timeout(graph_timeout(1.0, rate_factor=4.0))
def test_realtime_mode_paces_on_the_wall_clock_and_publishes_clock(graph, ros_context) -> None:
    rate_factor = 4.0
    nodes, col, ex = graph(duration_s=1.0, mode='realtime', rate_factor=rate_factor)
    probe = PaceProbe(ros_context, ex, 0.01 / rate_factor)
    sim_time = rclpy.create_node('sim_time_user', context=ros_context,
                                 parameter_overrides=[Parameter('use_sim_time', value=True)])
    ex.add_node(sim_time)
    seen: list[int] = []

    def sample_clock() -> None:
        now = sim_time.get_clock().now().nanoseconds
        if now:
            seen.append(now)
    tick = sim_time.create_timer(0.02, sample_clock,
                                 clock=rclpy.clock.Clock(clock_type=rclpy.clock.ClockType
                                                         .STEADY_TIME))
    t0 = time.monotonic()
    assert spin_until(ex, lambda: all(n.finished for n in nodes), 60.0)
    wall = time.monotonic() - t0
    assert [n.exit_code for n in nodes] == [0] * len(nodes)
    # a use_sim_time consumer follows /clock, which only the leader's simulator publishes
    assert seen and max(seen) >= 0.9e9 and seen == sorted(seen)
    pubs = nodes[0].get_publishers_info_by_topic('/clock')
    assert [(p.node_namespace, p.node_name) for p in pubs] == [('/vessel_1', 'vessel_sim')]
    spin_until(ex, lambda: len(col.got[('vessel_2', ODOM)]) == 101
               and len(col.got[('vessel_1', ODOM)]) == 101, 5.0)
    assert len(col.got[('vessel_2', ODOM)]) == 101
    est = np.array(col.series('vessel_2', 'disturbance_estimate'))
    assert np.all(np.isfinite(est)) and np.abs(est).max() < 100.0
    tick.cancel()
    ex.remove_node(sim_time)
    sim_time.destroy_node()
    realtime_pace_checks(col, probe, t0, wall, 100, 0.01, rate_factor)     # last: may skip
    probe.close()


def test_a_realtime_run_that_falls_behind_says_so(graph, capfd) -> None:
    """At 200x (50 us of wall time per step, a tenth of one DDS round trip) twelve nodes in one
    executor cannot keep up: the simulators say how far and how often they fell behind."""
    nodes, _, ex = graph(duration_s=0.5, mode='realtime', rate_factor=200.0, collect=False)
    assert spin_until(ex, lambda: all(n.finished for n in nodes), 60.0)
    sims = [n for n in nodes if isinstance(n, VesselSimNode)]
    assert sims and all(n.pace is not None and n.pace.behind for n in sims)
    assert all(n.pace is None for n in nodes if not isinstance(n, VesselSimNode))
    lead = sims[0]
    assert lead.pace.steps == 50 and lead.pace.max_lag_s > 0.0
    err = capfd.readouterr().err
    assert 'fell behind the wall clock' in err and 'asked 200x' in err


def test_simulator_at_sea_publishes_clock_once_per_step(ros_context: Any) -> None:
    """At sea the simulator emits the truth and the applied wrench beside the odometry, all of
    one stamp: /clock goes out once per step, with the odometry."""
    from vessel_formation.lockstep import Emission
    from vessel_formation.wire.cdr import encode_clock

    sim = VesselSimNode(context=ros_context, namespace='/vessel_1', parameter_overrides=[
        Parameter('scenario_file', value=str(ROOT / 'config' / 'sea_state_moderate.yaml')),
        Parameter('publish_clock', value=True)])
    try:
        sent: list[bytes] = []

        class Recorded:
            publish = staticmethod(sent.append)
        sim.clock_pub = Recorded()
        keys = sim.engine.output_keys()
        assert len(keys) == 3                            # odometry, truth, applied wrench
        for stamp in (0, 10_000_000):
            for key in reversed(keys):                   # the further outputs first, too
                zero = np.zeros(3)
                sim.publish(Emission(key, stamp, (zero, zero) if key.role == ODOM else zero))
        assert sent == [encode_clock(0), encode_clock(10_000_000)]
    finally:
        sim.destroy_node()


def test_bundle_framing_is_a_plain_uint8_multi_array_and_round_trips() -> None:
    """wire.bundle: the bytes a typed subscriber (`ros2 topic echo`) reads as a
    std_msgs/UInt8MultiArray whose data is the records, and unpack gives them back."""
    from rclpy.serialization import deserialize_message, serialize_message
    from std_msgs.msg import UInt8MultiArray

    from vessel_formation.wire import bundle

    messages = [(3, b'\x00\x01\x00\x00' + bytes(range(20))), (0, b'\x00\x01\x00\x00' * 5)]
    parts = [x for tid, m in messages for x in (bundle.record_head(tid, m), m)]
    size = sum(map(len, parts))
    packed = bundle.pack(parts, size)
    assert deserialize_message(packed, UInt8MultiArray).data.tobytes() == b''.join(parts)
    assert packed == serialize_message(UInt8MultiArray(data=b''.join(parts)))
    assert bundle.unpack(packed) == messages
    assert bundle.unpack(bundle.pack([], 0)) == []


def test_recorder_rejects_malformed_bundles_and_unknown_topic_ids(ros_context, tmp_path,
                                                                  capfd) -> None:
    """A recorder whose `bundles` names vessel_1 takes that vessel's topics from bundles (no
    reader of its own on them) and the rest per topic. A bundle cut short (its data length,
    a record header or a record), of another layout, with an unknown topic id (or one of a
    topic not bundled here) or a message too short for a header is left out, counted under
    its reason and logged, never a crash; good records around it are recorded. Bad
    `bundles` values fail at start naming the parameter."""
    from vessel_formation.nodes.recorder import RecorderNode, scenario_keys
    from vessel_formation.wire import bundle
    from vessel_formation.wire.names import BUNDLE_TOPIC

    def recorder(bundles: str, out: Path) -> RecorderNode:
        return RecorderNode(context=ros_context, parameter_overrides=[
            Parameter('scenario_file', value=str(PAPER)), Parameter('out', value=str(out)),
            Parameter('duration_s', value=0.05), Parameter('bundles', value=bundles)])

    for bad, problem in (('vessel_9', 'vessel_9 not a vessel of'),
                         ('vessel_1;vessel_1', 'names a vessel twice'),
                         ('vessel_1,,vessel_2', 'expects comma-separated vessel names')):
        with pytest.raises(StartupError, match=f'parameter bundles: .*{problem}'):
            recorder(bad, tmp_path / 'bad')
        assert not (tmp_path / 'bad').exists()
    rec = recorder('vessel_1', tmp_path / 'bag')
    try:
        subscribed = {sub.topic_name for sub in rec.inputs}
        assert not any(t.startswith('/vessel_1/') for t in subscribed)
        assert '/vessel_2/odom' in subscribed and rec.bundle_sub is not None
        assert rec._bundle_gaps() == [f'{BUNDLE_TOPIC} has 0 of 1 publishers']
        ids = bundle.topic_ids(k.topic for k in scenario_keys(load_scenario(PAPER)))
        codec = OdometryCodec('map', 'vessel_1/base_link')
        odom = [codec.encode(k * 10_000_000, 1.0 * k, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0)
                for k in range(3)]

        def packed(*records: tuple[int, bytes]) -> bytes:
            parts = [x for tid, m in records for x in (bundle.record_head(tid, m), m)]
            return bundle.pack(parts, sum(map(len, parts)))

        good = packed((ids['/vessel_1/odom'], odom[0]))
        rec._on_bundle(good[:-1])                                   # data length past the end
        rec._on_bundle(good[:16] + good[16:20])                     # ... so is this
        cut = packed((ids['/vessel_1/odom'], odom[1]))
        short = cut[:12] + bundle._U32.pack(3) + cut[16:19]         # a record header cut short
        rec._on_bundle(short)
        rec._on_bundle(b'\x00\x01\x00\x00' + bundle._U32.pack(1) + bytes(16))   # a layout
        rec._on_bundle(b'\x01\x02')                                 # not even a header
        rec._on_bundle(packed((ids['/vessel_1/odom'], odom[0]), (999, odom[1]),
                              (ids['/vessel_2/odom'], odom[1]),
                              (ids['/vessel_1/control_wrench'], b'\x00\x01\x00\x00'),
                              (ids['/vessel_1/odom'], odom[1])))
        assert rec.counts['/vessel_1/odom'] == 2
        assert rec.skipped == {f'{BUNDLE_TOPIC}: malformed bundle': 5,
                               f'{BUNDLE_TOPIC}: unknown topic id': 2,
                               '/vessel_1/control_wrench: malformed message in a bundle': 1}
        rec.close(EXIT_TIMEOUT, 'test over')
    finally:
        rec.destroy_node()
    err = capfd.readouterr().err
    assert 'not recorded: a message on /vessel_formation/bundle: malformed bundle: data ' \
           'length' in err, err
    assert 'not recorded: 5 messages on /vessel_formation/bundle: malformed bundle' in err
    from rosbags.rosbag2 import Reader

    with Reader(tmp_path / 'bag') as reader:
        got = [(c.topic, t, bytes(d)) for c, t, d in reader.messages()
               if c.topic.startswith('/vessel_') and c.topic != '/vessel_formation/scenario']
    assert got == [('/vessel_1/odom', 0, odom[0]), ('/vessel_1/odom', 10_000_000, odom[1])]
