"""Hostile input (issue 6, item 4): every way in is attacked, and each attack must give a clear
error (file, field, value; CLI exit 2 with one line) or a counted, logged rejection -- never a
crash, a hang or a corrupted state.

Sections: node inputs (raw CDR delivered to the real node classes), scenario and model files,
bags (paths, corrupt chunks, recorded scenarios), output paths of the CLIs. Where a case is
already covered elsewhere (test_nodes: NaN twist and a stale stamp over DDS; test_scenario:
python/object/apply tag, bad values of many fields; test_bag_repair: truncated bags) it is
not repeated. Everything is deterministic (fixed payloads, seeded RNG) and time-bounded.
"""
from __future__ import annotations

import math
import os
import shutil
import struct
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from vessel_formation import bag as bagmod
from vessel_formation.bag import VesselTrack, read_run_bag, repair_bag, scan_mcap, write_run_bag
from vessel_formation.cli import bag_repair, reestimate, report, simulate
from vessel_formation.disturbances import (
    MAX_RANDOM_COMPONENTS,
    MAX_SINE_TERMS,
    disturbance_from_config,
)
from vessel_formation.dynamics import yaw_to_quaternion
from vessel_formation.errors import BagError, ConfigError
from vessel_formation.lockstep import Emission, ObserverEngine
from vessel_formation.models import model_from_config
from vessel_formation.scenario import load_scenario, scenario_from_config
from vessel_formation.simulation import run_scenario
from vessel_formation.validate import (
    MAX_YAML_BYTES,
    MAX_YAML_DEPTH,
    as_float,
    as_vector,
    load_yaml_text,
)
from vessel_formation.wire import cdr
from vessel_formation.wire.cdr import OdometryCodec, WrenchCodec
from vessel_formation.wire.names import ROLE_TYPES, ROLES

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / 'config' / 'paper_formation.yaml'
DURATION = 0.5                 # node tests: 50 steps at the paper's 100 Hz
PERIOD = 10_000_000            # [ns]
N_STEPS = 50
BAD_NUMBERS = [math.nan, math.inf, -math.inf, 1e300]
ERROR_LINE_MAX = 600           # an error message is one readable line, not a dump


def best_time(fn: Callable[[], Any], repeat: int = 3) -> float:
    """The shortest of ``repeat`` wall times [s] of ``fn()`` (the one least disturbed by
    other load on the machine)."""
    best = math.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def assert_cheaper(refusal: Callable[[], Any], reference: Callable[[], Any], factor: float,
                   what: str) -> None:
    """``refusal`` costs less than ``factor`` times ``reference``, both timed here and now.

    "Refused quickly" is a claim about work, not about this machine: a hostile input must be
    refused for less than the cost of accepting the largest allowed one (or of reading an
    intact file), so the check holds on a machine of any speed and under any load; an
    implementation that processed the hostile size first costs orders of magnitude more.
    """
    t_ref = best_time(reference)
    t_refusal = best_time(refusal)

    assert t_refusal < factor * t_ref, \
        f'{what}: refused in {t_refusal:.4f} s, the reference took {t_ref:.4f} s'


def one_line(text: str) -> str:
    """The single line of an error message (asserting there is exactly one)."""
    lines = text.strip().splitlines()
    assert len(lines) == 1, text[:2000]
    assert len(lines[0]) <= ERROR_LINE_MAX, lines[0][:2000]
    return lines[0]


# ============================================================================ node inputs

# rclpy is a pinned dependency: without it this module fails to import (loudly), rather than
# skipping the ROS-free sections below with the node tests
import rclpy  # noqa: E402
from geometry_msgs.msg import WrenchStamped  # noqa: E402
from nav_msgs.msg import Odometry  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.serialization import serialize_message  # noqa: E402

from vessel_formation.nodes.base import EngineNode, stamp_problem  # noqa: E402
from vessel_formation.nodes.formation_controller import FormationControllerNode  # noqa: E402
from vessel_formation.nodes.observer import ObserverNode  # noqa: E402
from vessel_formation.nodes.vessel_sim import VesselSimNode  # noqa: E402


@pytest.fixture(scope='module')
def reference() -> dict[str, VesselTrack]:
    """The in-process run the legitimate messages are taken from."""
    return run_scenario(load_scenario(PAPER).with_overrides(duration_s=DURATION))


def odom_msg(vessel: str, k: int, track: VesselTrack) -> Odometry:
    """The legitimate odometry of ``vessel`` at step k, as an rclpy message."""
    m = Odometry()
    m.header.stamp.sec, m.header.stamp.nanosec = divmod(k * PERIOD, 10**9)
    m.header.frame_id, m.child_frame_id = 'map', f'{vessel}/base_link'
    x, y, psi = track.eta[k].tolist()
    m.pose.pose.position.x, m.pose.pose.position.y = x, y
    m.pose.pose.orientation.z, m.pose.pose.orientation.w = yaw_to_quaternion(psi)
    u, v, r = track.nu[k].tolist()
    m.twist.twist.linear.x, m.twist.twist.linear.y, m.twist.twist.angular.z = u, v, r
    return m


def wrench_msg(vessel: str, k: int, tau: np.ndarray) -> WrenchStamped:
    m = WrenchStamped()
    m.header.stamp.sec, m.header.stamp.nanosec = divmod(k * PERIOD, 10**9)
    m.header.frame_id = f'{vessel}/base_link'
    m.wrench.force.x, m.wrench.force.y, m.wrench.torque.z = (float(x) for x in tau[k])
    return m


def set_field(msg: Any, dotted: str, value: Any) -> Any:
    *path, last = dotted.split('.')
    obj = msg
    for name in path:
        obj = getattr(obj, name)
    setattr(obj, last, value)
    return msg


class Fed:
    """A real node (private context, never spun) whose subscription callbacks are called
    directly with raw CDR bytes, exactly as the executor calls them."""

    def __init__(self, node: EngineNode) -> None:
        self.node = node
        self.subs = {sub.topic_name: sub for sub in node.inputs}

    def send(self, topic: str, payload: bytes | Any) -> None:
        data = payload if isinstance(payload, bytes) else serialize_message(payload)
        self.subs[topic].callback(data)

    @property
    def outputs(self) -> list[Emission]:
        return list(self.node._pending)        # not started: emissions wait here, in order

    def count(self, topic: str, reason: str) -> int:
        return self.node.rejected.get(f'{topic}: {reason}', 0)


@pytest.fixture
def observer(ros_context: Any) -> Iterator[Fed]:
    """vessel_1's observer node on the paper scenario, 0.5 s."""
    node = ObserverNode(context=ros_context, namespace='/vessel_1', parameter_overrides=[
        Parameter('scenario_file', value=str(PAPER)), Parameter('duration_s', value=DURATION)])
    try:
        yield Fed(node)
    finally:
        node.destroy_node()


def feed_legit(fed: Fed, ref: VesselTrack, ks: range) -> None:
    """Steps ks of the leader's legitimate odometry and command, in the order of a run."""
    for k in ks:
        fed.send('/vessel_1/odom', odom_msg('vessel_1', k, ref))
        fed.send('/vessel_1/control_wrench', wrench_msg('vessel_1', k, ref.tau))


def assert_unharmed(fed: Fed, ref: VesselTrack) -> None:
    """The node ran every step exactly once and its estimates are the undisturbed ones,
    bit for bit (so they are finite and bounded too)."""
    engine = ObserverEngine(load_scenario(PAPER).with_overrides(duration_s=DURATION),
                            'vessel_1')
    clean = []
    for k in range(N_STEPS + 1):
        clean += engine.on_input(engine.input_keys()[0],
                                 k * PERIOD, (ref.eta[k], ref.nu[k]))[0]
        clean += engine.on_input(engine.input_keys()[1], k * PERIOD, ref.tau[k])[0]
    got = fed.outputs
    assert [e.stamp_ns for e in got] == [k * PERIOD for k in range(N_STEPS + 1)]
    values = np.array([e.value for e in got])
    assert np.isfinite(values).all() and np.abs(values).max() < 1e3
    np.testing.assert_array_equal(values, np.array([e.value for e in clean]))
    assert fed.node.exit_code is None          # still running: nothing made it give up


ODOM_FIELDS = ['pose.pose.position.x', 'pose.pose.position.y', 'pose.pose.orientation.x',
               'pose.pose.orientation.y', 'pose.pose.orientation.z', 'pose.pose.orientation.w',
               'twist.twist.linear.x', 'twist.twist.linear.y', 'twist.twist.angular.z']


def expected_odom_reason(field: str, value: float) -> str:
    if not math.isfinite(value):
        return f'non-finite {field}'
    if 'orientation' in field:
        return 'pose.pose.orientation not a unit quaternion'
    limit = {'position': cdr.MAX_POSITION_M, 'linear': cdr.MAX_SPEED_M_S,
             'angular': cdr.MAX_YAW_RATE_RAD_S}[field.split('.')[2]]
    return f'{field} beyond +-{limit:g}'


@pytest.mark.parametrize('value', BAD_NUMBERS, ids=['nan', 'inf', '-inf', '1e300'])
@pytest.mark.parametrize('field', ODOM_FIELDS)
def test_hostile_odometry_field_is_counted_and_changes_nothing(observer: Fed, reference,
                                                               field: str, value: float,
                                                               capfd) -> None:
    ref = reference['vessel_1']
    feed_legit(observer, ref, range(0, 10))
    # the hostile copy of step 10 arrives first; the genuine one after it must still be used
    observer.send('/vessel_1/odom', set_field(odom_msg('vessel_1', 10, ref), field, value))
    feed_legit(observer, ref, range(10, N_STEPS + 1))
    reason = expected_odom_reason(field, value)
    assert observer.count('/vessel_1/odom', reason) == 1
    assert sum(observer.node.rejected.values()) == 1
    assert f'dropped a message on /vessel_1/odom: {reason}' in capfd.readouterr().err
    assert_unharmed(observer, ref)


WRENCH_FIELDS = ['wrench.force.x', 'wrench.force.y', 'wrench.torque.z']


@pytest.mark.parametrize('value', BAD_NUMBERS, ids=['nan', 'inf', '-inf', '1e300'])
@pytest.mark.parametrize('field', WRENCH_FIELDS)
def test_hostile_wrench_field_is_counted_and_changes_nothing(observer: Fed, reference,
                                                             field: str, value: float) -> None:
    ref = reference['vessel_1']
    feed_legit(observer, ref, range(0, 10))
    observer.send('/vessel_1/odom', odom_msg('vessel_1', 10, ref))
    observer.send('/vessel_1/control_wrench',
                  set_field(wrench_msg('vessel_1', 10, ref.tau), field, value))
    observer.send('/vessel_1/control_wrench', wrench_msg('vessel_1', 10, ref.tau))
    feed_legit(observer, ref, range(11, N_STEPS + 1))
    reason = (f'non-finite {field}' if not math.isfinite(value)
              else f'{field} beyond +-{cdr.MAX_WRENCH:g}')
    assert observer.count('/vessel_1/control_wrench', reason) == 1
    assert_unharmed(observer, ref)


def test_limits_accept_large_but_plausible_values(observer: Fed, reference) -> None:
    """The bounds reject the absurd, not the merely large: values just inside them pass."""
    ref = reference['vessel_1']
    m = odom_msg('vessel_1', 0, ref)
    m.pose.pose.position.x = 0.99 * cdr.MAX_POSITION_M
    m.twist.twist.linear.x = 0.99 * cdr.MAX_SPEED_M_S
    q = 1.0 + 0.9 * cdr.QUATERNION_NORM2_TOL            # |q|^2 just inside tf2's tolerance
    m.pose.pose.orientation.z, m.pose.pose.orientation.w = 0.0, math.sqrt(q)
    observer.send('/vessel_1/odom', m)
    assert observer.node.rejected == {}
    assert observer.node.engine.k == 1                   # step 0 ran on it


@pytest.mark.parametrize('make, reason', [
    (lambda r: set_field(odom_msg('vessel_1', 10, r), 'header.frame_id', 'odom'),
     "header.frame_id is not 'map'"),
    (lambda r: set_field(odom_msg('vessel_1', 10, r), 'child_frame_id', 'vessel_2/base_link'),
     "child_frame_id is not 'vessel_1/base_link'"),
    (lambda r: set_field(odom_msg('vessel_1', 10, r), 'child_frame_id', 'x' * 100_000),
     "child_frame_id is not 'vessel_1/base_link'"),
], ids=['odom_frame', 'other_vessel_child', 'huge_frame'])
def test_wrong_frame_ids_are_rejected(observer: Fed, reference, make: Callable[[Any], Any],
                                      reason: str) -> None:
    """Decision: a pose in another frame (no TF here to convert it) is rejected and counted,
    not accepted with a warning -- it would be wrong by an unknown transform."""
    ref = reference['vessel_1']
    feed_legit(observer, ref, range(0, 10))
    observer.send('/vessel_1/odom', make(ref))
    feed_legit(observer, ref, range(10, N_STEPS + 1))
    assert observer.count('/vessel_1/odom', reason) == 1
    assert all(len(label) < 200 for label in observer.node.rejected)   # no 100 kB label
    assert_unharmed(observer, ref)


def test_wrench_in_the_world_frame_is_rejected(observer: Fed, reference) -> None:
    ref = reference['vessel_1']
    feed_legit(observer, ref, range(0, 10))
    observer.send('/vessel_1/odom', odom_msg('vessel_1', 10, ref))
    observer.send('/vessel_1/control_wrench',
                  set_field(wrench_msg('vessel_1', 10, ref.tau), 'header.frame_id', 'map'))
    observer.send('/vessel_1/control_wrench', wrench_msg('vessel_1', 10, ref.tau))
    feed_legit(observer, ref, range(11, N_STEPS + 1))
    assert observer.count('/vessel_1/control_wrench',
                          "header.frame_id is not 'vessel_1/base_link'") == 1
    assert_unharmed(observer, ref)


def stamped(msg: Any, sec: int, nanosec: int) -> Any:
    msg.header.stamp.sec, msg.header.stamp.nanosec = sec, nanosec
    return msg


@pytest.mark.parametrize('sec, nanosec, reason', [
    (-1, 0, 'stamp before the start of the run'),
    (1_700_000_000, 0, 'stamp after the end of the run'),      # a wall-clock stamp
    (2**31 - 1, 999_999_999, 'stamp after the end of the run'),
    (0, N_STEPS * PERIOD + PERIOD, 'stamp after the end of the run'),
    (0, 10 * PERIOD + 1, 'stamp not on the sample grid'),
    (0, 10 * PERIOD + PERIOD // 2, 'stamp not on the sample grid'),
], ids=['negative', 'wall_clock', 'int32_max', 'one_past_end', 'off_grid_1ns', 'half_step'])
def test_stamps_off_the_run_grid_are_rejected(observer: Fed, reference, sec: int,
                                              nanosec: int, reason: str) -> None:
    """Without this a wall-clock stamp would sit in the inbox for ever (and one just after
    the needed stamp would, under an older-than-newest rule, block the genuine one)."""
    ref = reference['vessel_1']
    feed_legit(observer, ref, range(0, 10))
    for _ in range(3):
        observer.send('/vessel_1/odom', stamped(odom_msg('vessel_1', 10, ref), sec, nanosec))
    feed_legit(observer, ref, range(10, N_STEPS + 1))
    assert observer.count('/vessel_1/odom', reason) == 3
    assert_unharmed(observer, ref)


def test_future_stamp_on_the_grid_does_not_skip_steps_or_stall(observer: Fed,
                                                               reference) -> None:
    """A sample stamped a few steps ahead (legitimately early, e.g. a reordering link) waits
    for its step: no step is skipped, none is waited for silently."""
    ref = reference['vessel_1']
    feed_legit(observer, ref, range(0, 10))
    observer.send('/vessel_1/odom', odom_msg('vessel_1', 15, ref))
    assert observer.node.engine.k == 10                  # step 10 still needs its inputs
    assert [(k.topic, s) for k, s in observer.node.engine.missing()] == [
        ('/vessel_1/odom', 10 * PERIOD)]                  # ... and the watchdog would say so
    feed_legit(observer, ref, range(10, N_STEPS + 1))     # includes a second copy of 15
    assert sum(observer.node.rejected.values()) == 1     # the second copy of step 15
    assert observer.count('/vessel_1/odom', 'duplicate stamp') == 1
    assert_unharmed(observer, ref)


def test_stale_stamps_are_counted(observer: Fed, reference) -> None:
    ref = reference['vessel_1']
    feed_legit(observer, ref, range(0, 20))
    for k in (0, 5, 18):
        observer.send('/vessel_1/odom', odom_msg('vessel_1', k, ref))
    feed_legit(observer, ref, range(20, N_STEPS + 1))
    assert sum(n for label, n in observer.node.rejected.items()
               if label.startswith('/vessel_1/odom: ')) == 3
    assert_unharmed(observer, ref)


def _odom_bytes(ref: VesselTrack, k: int = 10) -> bytes:
    return serialize_message(odom_msg('vessel_1', k, ref))


GARBAGE: list[tuple[str, Callable[[bytes], bytes]]] = [
    ('empty', lambda d: b''),
    ('3_bytes', lambda d: d[:3]),
    ('header_only', lambda d: d[:12]),
    ('cut_in_frame_id', lambda d: d[:14]),
    ('cut_in_twist', lambda d: d[:-8]),
    ('big_endian', lambda d: b'\x00\x00' + d[2:]),
    ('pl_cdr', lambda d: b'\x00\x03' + d[2:]),
    ('xcdr2', lambda d: b'\x00\x07' + d[2:]),
    ('frame_length_huge', lambda d: d[:12] + struct.pack('<I', 0xFFFFFFFF) + d[16:]),
    ('frame_length_zero', lambda d: d[:12] + struct.pack('<I', 0) + d[16:]),
    ('frame_no_nul', lambda d: d[:12] + struct.pack('<I', 3) + b'map' + d[19:]),
    ('frame_not_utf8', lambda d: d[:16] + b'\xff\xfe\xfd' + d[19:]),
]


@pytest.mark.parametrize('mangle', [g[1] for g in GARBAGE], ids=[g[0] for g in GARBAGE])
def test_malformed_odometry_payload_is_counted(observer: Fed, reference,
                                               mangle: Callable[[bytes], bytes]) -> None:
    ref = reference['vessel_1']
    feed_legit(observer, ref, range(0, 10))
    observer.send('/vessel_1/odom', mangle(_odom_bytes(ref)))
    feed_legit(observer, ref, range(10, N_STEPS + 1))
    labels = list(observer.node.rejected)
    assert len(labels) == 1 and sum(observer.node.rejected.values()) == 1, labels
    assert labels[0].startswith('/vessel_1/odom: ')
    assert ('malformed message' in labels[0] or 'frame_id' in labels[0]), labels
    assert_unharmed(observer, ref)


def test_random_garbage_never_raises(observer: Fed, reference) -> None:
    """500 seeded random payloads (random bytes, and random flips of a genuine message):
    each is rejected or, if a flip happens to leave a valid message, passes the same checks;
    the callback never raises and the rejection labels stay few (no value in a label)."""
    rng = np.random.default_rng(20170606)
    genuine = _odom_bytes(reference['vessel_1'], 40)
    for i in range(500):
        if i % 2:
            data = rng.integers(0, 256, size=int(rng.integers(0, 800)), dtype=np.uint8)
            payload = data.tobytes()
        else:
            buf = bytearray(genuine)
            for at in rng.integers(0, len(buf), size=3):
                buf[at] = int(rng.integers(0, 256))
            payload = bytes(buf)
        observer.send('/vessel_1/odom', payload)
        observer.send('/vessel_1/control_wrench', payload)
    assert observer.node.exit_code is None
    assert sum(observer.node.rejected.values()) > 900
    assert len(observer.node.rejected) < 40


def test_neighbour_odometry_checks_the_neighbours_frame(ros_context: Any, reference) -> None:
    """A follower's controller reads the leader's odometry: child frame vessel_1/base_link,
    and (like every input) finite, plausible values."""
    node = FormationControllerNode(context=ros_context, namespace='/vessel_2',
                                   parameter_overrides=[
                                       Parameter('scenario_file', value=str(PAPER)),
                                       Parameter('duration_s', value=DURATION)])
    try:
        fed = Fed(node)
        ref1, ref2 = reference['vessel_1'], reference['vessel_2']
        fed.send('/vessel_1/odom', set_field(odom_msg('vessel_1', 0, ref1), 'child_frame_id',
                                             'vessel_2/base_link'))
        fed.send('/vessel_1/odom', set_field(odom_msg('vessel_1', 0, ref1),
                                             'twist.twist.angular.z', 1e300))
        others = [t for t in fed.subs if t not in ('/vessel_1/odom', '/vessel_2/odom')]
        for k in range(N_STEPS + 1):
            fed.send('/vessel_1/odom', odom_msg('vessel_1', k, ref1))
            fed.send('/vessel_2/odom', odom_msg('vessel_2', k, ref2))
            for t in others:
                v = t.split('/')[1]
                fed.send(t, odom_msg(v, k, reference[v]))
        assert fed.count('/vessel_1/odom', "child_frame_id is not 'vessel_1/base_link'") == 1
        assert fed.count('/vessel_1/odom',
                         f'twist.twist.angular.z beyond +-{cdr.MAX_YAW_RATE_RAD_S:g}') == 1
        cmds = np.array([e.value for e in fed.outputs])
        assert cmds.shape == (N_STEPS + 1, 3)
        np.testing.assert_array_equal(cmds, ref2.tau)      # the in-process run's commands
    finally:
        node.destroy_node()


def test_simulator_rejects_an_absurd_disturbance(ros_context: Any, reference) -> None:
    node = VesselSimNode(context=ros_context, namespace='/vessel_3', parameter_overrides=[
        Parameter('scenario_file', value=str(PAPER)), Parameter('duration_s', value=DURATION)])
    try:
        fed = Fed(node)
        ref = reference['vessel_3']
        node._emit(node.engine.start())
        fed.send('/vessel_3/disturbance_true', wrench_msg('vessel_3', 0, np.full((1, 3),
                                                                               -1e300)))
        for k in range(N_STEPS + 1):
            fed.send('/vessel_3/disturbance_true', wrench_msg('vessel_3', k, ref.tau_d))
            fed.send('/vessel_3/control_wrench', wrench_msg('vessel_3', k, ref.tau))
        assert fed.count('/vessel_3/disturbance_true',
                         f'wrench.force.x beyond +-{cdr.MAX_WRENCH:g}') == 1
        eta = np.array([e.value[0] for e in fed.outputs])
        np.testing.assert_array_equal(eta[:, :2], ref.eta[:, :2])
    finally:
        node.destroy_node()


def test_stamp_problem_is_exact_on_the_grid() -> None:
    assert all(stamp_problem(k * PERIOD, PERIOD, N_STEPS) is None for k in range(N_STEPS + 1))
    assert stamp_problem(N_STEPS * PERIOD + PERIOD, PERIOD, N_STEPS)[0].endswith('end of the run')


def test_over_dds_a_hostile_publisher_cannot_stop_or_bend_a_run(ros_context: Any,
                                                                 reference) -> None:
    """The whole graph of the paper scenario in one executor; a second publisher on
    /vessel_3/odom sends one of each hostile kind mid-run. Every node completes (exit 0), the
    observer counts each rejection, and its estimates equal the undisturbed run's."""
    from conftest import spin_until
    from rclpy.executors import SingleThreadedExecutor

    from vessel_formation.lockstep import ENGINES
    from vessel_formation.nodes.base import DATA_QOS
    from vessel_formation.nodes.disturbance_injector import DisturbanceInjectorNode

    classes = {'vessel_sim': VesselSimNode, 'disturbance_injector': DisturbanceInjectorNode,
               'observer': ObserverNode, 'formation_controller': FormationControllerNode}
    assert set(classes) == set(ENGINES)
    params = [Parameter('scenario_file', value=str(PAPER)),
              Parameter('duration_s', value=DURATION), Parameter('input_timeout_s', value=20.0)]
    nodes = [cls(context=ros_context, namespace=f'/{v}', parameter_overrides=params)
             for v in ('vessel_1', 'vessel_2', 'vessel_3') for cls in classes.values()]
    obs = next(n for n in nodes if n.get_namespace() == '/vessel_3'
               and isinstance(n, ObserverNode))
    estimates: list[Emission] = []
    publish = obs.publish
    obs.publish = lambda em: (estimates.append(em), publish(em))[1]
    hostile = rclpy.create_node('hostile', context=ros_context)
    pub = hostile.create_publisher(Odometry, '/vessel_3/odom', DATA_QOS)
    executor = SingleThreadedExecutor(context=ros_context)
    for n in nodes + [hostile]:
        executor.add_node(n)
    try:
        ref = reference['vessel_3']
        assert spin_until(executor, lambda: obs.engine.k >= 10, 60.0)
        k = obs.engine.k + 3
        attacks = [
            set_field(odom_msg('vessel_3', k, ref), 'twist.twist.linear.x', 1e300),
            set_field(odom_msg('vessel_3', k, ref), 'pose.pose.orientation.w', 3.0),
            set_field(odom_msg('vessel_3', k, ref), 'header.frame_id', 'odom'),
            set_field(odom_msg('vessel_3', k, ref), 'child_frame_id', 'vessel_1/base_link'),
            stamped(odom_msg('vessel_3', k, ref), 1_700_000_000, 0),
            stamped(odom_msg('vessel_3', k, ref), 0, k * PERIOD + 1),
        ]
        for msg in attacks:
            pub.publish(msg)
        pub.publish(b'\x00\x00' + serialize_message(attacks[0])[2:])    # big-endian header
        assert spin_until(executor, lambda: all(n.finished for n in nodes), 120.0)
        assert [n.exit_code for n in nodes] == [0] * len(nodes)
        assert sum(v for label, v in obs.rejected.items()
                   if label.startswith('/vessel_3/odom: ')) == len(attacks) + 1
        assert len(obs.rejected) == len(attacks) + 1          # one label per kind
        got = np.array([e.value for e in estimates])
        np.testing.assert_array_equal(got, ref.tau_hat)
    finally:
        executor.shutdown()
        for n in nodes + [hostile]:
            n.destroy_node()


# ============================================================================ scenario files

@pytest.fixture(scope='module')
def paper_cfg() -> dict[str, Any]:
    return yaml.safe_load(PAPER.read_text(encoding='utf-8'))


def _with(cfg: dict[str, Any], dotted: str, value: Any) -> dict[str, Any]:
    out = yaml.safe_load(yaml.safe_dump(cfg))
    *path, last = dotted.split('.')
    node = out
    for key in path:
        node = node[key]
    node[last] = value
    return out


def load_error(path: Path) -> ConfigError:
    """load_scenario's ConfigError for ``path``: one line, naming the file (a load that hangs
    fails at the test's time cap)."""
    with pytest.raises(ConfigError) as info:
        load_scenario(path)
    text = one_line(str(info.value))
    assert text.startswith(f'{path}: ')
    return info.value


# (field, hostile value, text the error must show); fields of every kind: numbers, bools,
# strings, vectors, mappings, lists of mappings
WRONG_TYPES = [
    ('scenario.duration_s', '60', "'60'"),                        # string for a number
    ('scenario.duration_s', True, 'True'),                        # bool for a float
    ('scenario.duration_s', -5.0, '-5.0'),                        # negative duration
    ('scenario.duration_s', math.nan, 'nan'),                     # YAML .nan
    ('scenario.duration_s', math.inf, 'inf'),                     # YAML .inf
    ('scenario.rate_hz', [100], '[100]'),                         # list for a number
    ('scenario.substeps', 4.5, '4.5'),                            # float for an integer
    ('scenario.lag_compensation', 1, '1'),                        # int for a bool
    ('scenario.name', 5, '5'),                                    # number for a string
    ('scenario', [1, 2], '[1, 2]'),                               # list for a mapping
    ('vessels', None, 'must be a mapping'),                       # null for a mapping
    ('vessels.vessel_1.initial.x_m', -math.inf, '-inf'),
    ('vessels.vessel_1.initial.nu', {'u': 1}, "{'u': 1}"),       # mapping for a vector
    ('vessels.vessel_1.initial.nu', 'fast', "'fast'"),
    ('vessels.vessel_1.offset_m', [0.0, math.nan], 'nan'),
    ('vessels.vessel_1.model', 7, '7'),
    ('vessels.vessel_1.disturbance.axes', {'a': 1}, "{'a': 1}"),
    ('vessels.vessel_1.disturbance_bound', '8.21', "'8.21'"),
    ('observers.tsmo.ke1', [275], '[275]'),
    ('observers.tsmo.p', 97.0, '97.0'),
    ('graph', 'all', "'all'"),
]


@pytest.mark.parametrize('where, value, shown', WRONG_TYPES,
                         ids=[f'{w}={v!r}'[:50] for w, v, _ in WRONG_TYPES])
def test_wrong_types_name_file_field_and_value(tmp_path: Path, paper_cfg, where: str,
                                               value: Any, shown: str) -> None:
    path = tmp_path / 'scenario.yaml'
    path.write_text(yaml.safe_dump(_with(paper_cfg, where, value)), encoding='utf-8')
    err = load_error(path)
    assert err.field.startswith(where), err.field
    assert shown in str(err).split(f'{where}', 1)[-1], str(err)


def test_huge_vector_is_refused_with_a_short_message(paper_cfg) -> None:
    cfg = _with(paper_cfg, 'vessels.vessel_1.initial.nu', [0.0] * 10**6)
    with pytest.raises(ConfigError) as info:
        scenario_from_config(cfg, source='mem.yaml')
    # refused for less than half of what validating each of the million items costs: they
    # are counted, not each checked (nor all printed)
    huge = cfg['vessels']['vessel_1']['initial']['nu']
    assert_cheaper(lambda: pytest.raises(ConfigError, scenario_from_config, cfg,
                                         source='mem.yaml'),
                   lambda: [as_float(x, 'f') for x in huge], 0.5, 'a million-element vector')
    text = one_line(str(info.value))
    assert 'vessels.vessel_1.initial.nu: must have 3 elements' in text
    assert '1000000 items' in text


@pytest.mark.parametrize('value', [[1.0] * 10**6, 'x' * 10**7, 10**4000, {str(k): k for k in
                                                                            range(10**5)}],
                         ids=['list', 'string', 'integer', 'mapping'])
def test_error_messages_stay_short_for_huge_values(value: Any) -> None:
    with pytest.raises(ConfigError) as info:
        as_vector(value, 'f')
    one_line(str(info.value))


def _sines(n_terms: int) -> dict[str, Any]:
    term = {'amplitude': 1.0, 'omega_rad_s': 0.1, 'phase_rad': 0.0}
    return {'type': 'sum_of_sines', 'axes': [{'terms': [term] * n_terms}, {}, {}]}


def test_sum_of_sines_with_a_million_terms_is_refused_quickly() -> None:
    with pytest.raises(ConfigError, match=f'at most {MAX_SINE_TERMS} terms') as info:
        disturbance_from_config(_sines(10**6))
    assert info.value.field == 'disturbance.axes[0].terms' and info.value.value == 10**6
    disturbance_from_config(_sines(MAX_SINE_TERMS))        # the limit itself is allowed
    # quickly: for less than accepting the limit costs (parsing 10**6 terms first would cost
    # 1000 times that)
    assert_cheaper(lambda: pytest.raises(ConfigError, disturbance_from_config, _sines(10**6)),
                   lambda: disturbance_from_config(_sines(MAX_SINE_TERMS)), 1.0,
                   'a million sine terms')


def test_random_disturbance_with_a_billion_components_is_refused() -> None:
    cfg = {'type': 'random', 'seed': 1, 'std': [1, 1, 1], 'cutoff_hz': 1.0,
           'components': 10**9}
    with pytest.raises(ConfigError, match=f'<= {MAX_RANDOM_COMPONENTS}'):
        disturbance_from_config(cfg)


def _bomb(levels: int = 9) -> str:
    text = 'a: &a ["lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol"]\n'
    prev = 'a'
    for name in 'bcdefghijklmnop'[:levels]:
        text += f'{name}: &{name} [' + ', '.join([f'*{prev}'] * 9) + ']\n'
        prev = name
    return text


def _write(tmp_path: Path, content: str | bytes, name: str = 'scenario.yaml') -> Path:
    path = tmp_path / name
    if isinstance(content, bytes):
        path.write_bytes(content)
    else:
        path.write_text(content, encoding='utf-8')
    return path


def _paper_with(old: str, new: str) -> str:
    text = PAPER.read_text(encoding='utf-8')
    assert old in text
    return text.replace(old, new, 1)


HOSTILE_FILES: list[tuple[str, Callable[[], str | bytes], str]] = [
    ('alias_bomb', lambda: _bomb(9) + PAPER.read_text(encoding='utf-8'),
     'once aliases are expanded'),
    ('alias_bomb_in_a_field', lambda: _paper_with('scenario:\n', _bomb(9) + 'scenario:\n'),
     'once aliases are expanded'),
    ('recursive_alias', lambda: 'x: &x [*x]\n', 'recursive alias'),
    ('deep_nesting', lambda: '[' * 100_000 + ']' * 100_000, f'deeper than {MAX_YAML_DEPTH}'),
    ('python_object', lambda: '!!python/object:vessel_formation.scenario.Scenario {}\n',
     'could not determine a constructor'),
    ('python_name', lambda: 'x: !!python/name:os.system\n', 'could not determine'),
    ('custom_tag', lambda: _paper_with('rate_hz: 100', 'rate_hz: !rate 100'),
     "could not determine a constructor for the tag '!rate'"),
    ('binary_tag', lambda: _paper_with('rate_hz: 100', 'rate_hz: !!binary AAAA #'),
     'scenario.rate_hz: must be a number'),
    ('timestamp', lambda: _paper_with('rate_hz: 100', 'rate_hz: 2001-12-14'),
     'scenario.rate_hz: must be a number'),
    ('duplicate_key', lambda: _paper_with('rate_hz: 100', 'rate_hz: 100\n  rate_hz: 1000'),
     "found duplicate key 'rate_hz'"),
    ('huge_integer', lambda: _paper_with('rate_hz: 100', 'rate_hz: ' + '9' * 5000 + ' #'),
     'not valid YAML'),
    ('ten_megabytes', lambda: '# padding\n' * (10 * 2**20 // 10), f'limit of {MAX_YAML_BYTES}'),
    ('million_element_vector',
     lambda: _paper_with('nu: [0.0, 0.0, 0.0]', 'nu: [' + '0, ' * 10**6 + '0]'),
     f'limit of {MAX_YAML_BYTES}'),
    ('binary', lambda: bytes(np.random.default_rng(6).integers(0, 256, 4096, dtype=np.uint8)),
     'not UTF-8 text'),
    ('nul_bytes', lambda: 'scenario:\x00\n', 'not valid YAML'),
    ('empty', lambda: '', '(top level): must be a mapping'),
    ('only_comments', lambda: '# nothing\n', '(top level): must be a mapping'),
    ('two_documents', lambda: 'a: 1\n---\nb: 2\n', 'not valid YAML'),
]


@pytest.mark.parametrize('make, needle', [(m, n) for _, m, n in HOSTILE_FILES],
                         ids=[i for i, _, _ in HOSTILE_FILES])
def test_hostile_scenario_files_give_one_clear_error(tmp_path: Path, make, needle: str) -> None:
    path = _write(tmp_path, make())
    err = load_error(path)
    assert needle in str(err), str(err)


def test_nesting_within_the_limit_is_fine() -> None:
    depth = MAX_YAML_DEPTH - 1
    assert load_yaml_text('[' * depth + ']' * depth) is not None


def test_merge_keys_and_plain_aliases_still_work() -> None:
    """Aliases are not banned (safe_dump writes them for shared objects), only bombs."""
    out = load_yaml_text('base: &b {ke1: 275, ke2: 100.25}\ntsmo: {<<: *b, ke2: 50}\n'
                         'again: *b\n')
    assert out['tsmo'] == {'ke1': 275, 'ke2': 50} and out['again'] == out['base']


@pytest.mark.timeout(30)     # a blocking open() or an endless read fails here, not hangs
def test_directory_fifo_and_device_are_refused_without_blocking(tmp_path: Path) -> None:
    folder = tmp_path / 'dir.yaml'
    folder.mkdir()
    assert 'a directory' in str(load_error(folder))
    fifo = tmp_path / 'fifo.yaml'
    os.mkfifo(fifo)                        # open() on a FIFO would block for ever
    assert 'not a regular file' in str(load_error(fifo))
    dev = Path('/dev/zero')                # endless
    assert 'not a regular file' in str(load_error(dev))


def test_unreadable_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    path = _write(tmp_path, PAPER.read_text(encoding='utf-8'))
    real_open = open

    def deny(file: Any, *args: Any, **kwargs: Any) -> Any:
        if Path(file) == path:
            raise PermissionError(13, 'Permission denied', str(file))
        return real_open(file, *args, **kwargs)

    monkeypatch.setattr('builtins.open', deny)   # works as root too (chmod would not)
    err = load_error(path)
    assert 'cannot read scenario: Permission denied' in str(err)


# ---------------------------------------------------------------------------- model files

@pytest.mark.parametrize('target, needle', [
    ('/etc/passwd', 'must be a .yaml or .yml file'),
    ('../../../../etc/passwd', 'must be a .yaml or .yml file'),
    ('/dev/zero.yaml', 'cannot read model file'),
    ('models', 'must be a .yaml or .yml file'),
])
def test_model_file_rule(tmp_path: Path, target: str, needle: str) -> None:
    """Rule: relative to the scenario's directory, ~ expanded, absolute allowed; only regular
    .yaml/.yml files of at most 1 MiB, parsed safely; errors never echo file contents."""
    (tmp_path / 'models').mkdir()
    with pytest.raises(ConfigError) as info:
        model_from_config({'file': target}, field='vessels.v.model',
                          source=str(tmp_path / 'scenario.yaml'))
    text = one_line(str(info.value))
    assert needle in text and 'vessels.v.model.file' in text
    assert 'root:' not in text


def test_model_file_contents_are_not_echoed(tmp_path: Path) -> None:
    secret = _write(tmp_path, 'the secret is swordfish\n', 'secret.yaml')
    with pytest.raises(ConfigError) as info:
        model_from_config({'file': 'secret.yaml'}, source=str(tmp_path / 'scenario.yaml'))
    assert 'swordfish' not in str(info.value)
    assert str(secret) in str(info.value) and 'must contain a mapping' in str(info.value)


def test_model_file_alias_bomb(tmp_path: Path) -> None:
    _write(tmp_path, _bomb(9) + 'M: [[1, 0, 0], [0, 1, 0], [0, 0, 1]]\n', 'bomb.yaml')
    with pytest.raises(ConfigError, match='once aliases are expanded'):
        model_from_config({'file': 'bomb.yaml'}, source=str(tmp_path / 'scenario.yaml'))
    # refused for less than loading the paper scenario costs (expanding 9**10 nodes: never)
    assert_cheaper(lambda: pytest.raises(ConfigError, model_from_config, {'file': 'bomb.yaml'},
                                         source=str(tmp_path / 'scenario.yaml')),
                   lambda: load_scenario(PAPER), 1.0, 'an alias bomb')


# ============================================================================ bags

@pytest.fixture(scope='module')
def paper_bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """6 s of the paper scenario: 12 topics x 601 messages in two chunks (about 2 MB)."""
    out = tmp_path_factory.mktemp('sim') / 'paper'
    assert simulate.main([str(PAPER), '--duration', '6', '--out', str(out), '--quiet']) == 0
    return out


def copy_bag(src: Path, dst: Path) -> tuple[Path, Path]:
    shutil.copytree(src, dst)
    return dst, next(dst.glob('*.mcap'))


def edit_metadata(bag: Path, edit: Callable[[dict[str, Any]], None]) -> None:
    meta = bag / 'metadata.yaml'
    data = yaml.safe_load(meta.read_text(encoding='utf-8'))
    edit(data['rosbag2_bagfile_information'])
    meta.write_text(yaml.safe_dump(data), encoding='utf-8')


def chunk_offsets(mcap: Path) -> list[int]:
    """Byte offsets of the chunk records (opcode 0x06) of an MCAP file."""
    data, out, pos = mcap.read_bytes(), [], 8
    while pos + 9 <= len(data):
        op, length = struct.unpack_from('<BQ', data, pos)
        if op == 0x06:
            out.append(pos)
        if op in (0x02, 0x0F):
            break
        pos += 9 + length
    return out


def cli(main: Callable[[list[str]], int], args: list[str], capsys) -> tuple[int, str]:
    capsys.readouterr()
    code = main(args)
    return code, capsys.readouterr().err


def every_reader_refuses(bag: Path, needle: str, capsys, tmp_path: Path,
                         ros_context: Any | None = None) -> None:
    """read_run_bag, report, reestimate and bag_player (both its planner and its node) give
    one clear error naming the bag; nothing is written."""
    from vessel_formation.cli.replay_plan import plan_replay
    from vessel_formation.nodes.bag_player import BagPlayerNode
    from vessel_formation.nodes.base import StartupError

    with pytest.raises(BagError) as info:
        read_run_bag(bag)
    assert str(bag) in one_line(str(info.value)) and needle in str(info.value)
    for main, args in ((report.main, [str(bag)]),
                       (reestimate.main, [str(bag), '--out', str(tmp_path / 'out'), '--quiet'])):
        code, err = cli(main, args, capsys)
        assert code == 2 and needle in one_line(err), err
    assert not (tmp_path / 'out').exists()
    with pytest.raises(BagError, match=needle):
        plan_replay(bag, tmp_path / 'replay.yaml', observer=None, params={},
                    lag_compensation=None)
    assert not (tmp_path / 'replay.yaml').exists()
    if ros_context is not None:
        with pytest.raises(StartupError, match=needle):
            BagPlayerNode(context=ros_context, parameter_overrides=[
                Parameter('bag', value=str(bag))])


@pytest.mark.parametrize('name, needle', [
    ('../../etc/passwd', 'must be the name of a file in the bag directory'),
    ('/etc/passwd', 'must be the name of a file in the bag directory'),
    ('sub/paper.mcap', 'must be the name of a file in the bag directory'),
    ('..', 'must be the name of a file in the bag directory'),
    ('escape.mcap', 'leads outside the bag directory'),         # a symlink to /etc/passwd
    ('absent.mcap', 'no such storage file'),
], ids=['dotdot', 'absolute', 'subdir', 'parent', 'symlink', 'absent'])
def test_storage_paths_outside_the_bag_are_refused_by_every_reader(
        paper_bag: Path, tmp_path: Path, capsys, ros_context: Any, name: str,
        needle: str) -> None:
    bag, _ = copy_bag(paper_bag, tmp_path / 'bag')
    (bag / 'escape.mcap').symlink_to('/etc/passwd')

    def point(info: dict[str, Any]) -> None:
        info['relative_file_paths'] = [name]
        info['files'][0]['path'] = name
    edit_metadata(bag, point)
    every_reader_refuses(bag, needle, capsys, tmp_path, ros_context)


def test_repair_refuses_a_storage_symlink_leading_out(paper_bag: Path, tmp_path: Path) -> None:
    bag, mcap = copy_bag(paper_bag, tmp_path / 'bag')
    mcap.unlink()
    (bag / 'paper.mcap').symlink_to(paper_bag / mcap.name)     # a real MCAP, elsewhere
    with pytest.raises(BagError, match='leads outside the bag directory'):
        repair_bag(bag, tmp_path / 'out')
    assert not (tmp_path / 'out').exists()


@pytest.mark.parametrize('content, needle', [
    (lambda: bytes(range(256)) * 8, 'not UTF-8 text'),
    (lambda: _bomb(9), 'once aliases are expanded'),
    (lambda: '# pad\n' * (9 * 2**20 // 6), f'limit of {bagmod.MAX_BAG_YAML_BYTES}'),
    (lambda: '- 1\n- 2\n', 'no rosbag2_bagfile_information'),
    (lambda: 'rosbag2_bagfile_information: {version: 9}\n', 'relative_file_paths'),
    (lambda: 'rosbag2_bagfile_information: {a: 1, a: 2}\n', 'duplicate key'),
    (lambda: 'rosbag2_bagfile_information: [\n', 'not valid metadata.yaml'),
], ids=['binary', 'alias_bomb', 'nine_megabytes', 'list', 'no_files', 'duplicate', 'broken'])
def test_corrupt_metadata_yaml(paper_bag: Path, tmp_path: Path, capsys, content,
                               needle: str) -> None:
    bag, _ = copy_bag(paper_bag, tmp_path / 'bag')
    _write(bag, content(), 'metadata.yaml')
    every_reader_refuses(bag, needle, capsys, tmp_path)
    # every reader together refuses for less than one read of the intact bag costs
    assert_cheaper(lambda: every_reader_refuses(bag, needle, capsys, tmp_path),
                   lambda: read_run_bag(paper_bag), 1.0, 'a corrupt metadata.yaml')


def flip_in_chunk(mcap: Path, which: int = 0) -> None:
    data = bytearray(mcap.read_bytes())
    start = chunk_offsets(mcap)[which]
    at = start + 9 + 40 + 5000              # inside the chunk's message records
    data[at] ^= 0x40
    mcap.write_bytes(bytes(data))


CORRUPTIONS: list[tuple[str, Callable[[Path], None], str]] = [
    ('flipped_byte', flip_in_chunk, 'Chunk checksum mismatch'),
    ('truncated', lambda m: os.truncate(m, m.stat().st_size // 2), 'cannot read bag'),
    ('no_magic', lambda m: m.write_bytes(b'\0' * 8 + m.read_bytes()[8:]), 'cannot read bag'),
    ('empty_file', lambda m: m.write_bytes(b''), 'cannot read bag'),
    ('missing_mcap', lambda m: m.unlink(), 'no such storage file'),
]


@pytest.mark.parametrize('corrupt, needle', [(c, n) for _, c, n in CORRUPTIONS],
                         ids=[i for i, _, _ in CORRUPTIONS])
def test_corrupt_mcap_gives_a_clear_bag_error(paper_bag: Path, tmp_path: Path, capsys,
                                              corrupt, needle: str) -> None:
    bag, mcap = copy_bag(paper_bag, tmp_path / 'bag')
    corrupt(mcap)
    every_reader_refuses(bag, needle, capsys, tmp_path)


def test_a_flipped_byte_anywhere_is_an_error_or_changes_nothing(paper_bag: Path,
                                                                tmp_path: Path) -> None:
    """60 seeded single-byte flips all over the file, one at a time: each gives a BagError
    naming the bag or (a byte no reader needs, e.g. in an index) exactly the original data --
    never silently different numbers."""
    ref = read_run_bag(paper_bag)
    bag, mcap = copy_bag(paper_bag, tmp_path / 'bag')
    original = mcap.read_bytes()
    rng = np.random.default_rng(4994)
    outcomes = {'error': 0, 'same': 0}
    for at in rng.integers(8, len(original) - 8, size=60).tolist():
        data = bytearray(original)
        data[at] ^= 1 << int(rng.integers(0, 8))
        mcap.write_bytes(bytes(data))
        try:
            run = read_run_bag(bag)
        except BagError as err:
            assert str(bag) in one_line(str(err))
            outcomes['error'] += 1
            continue
        for v, track in ref.tracks.items():
            for f in ('stamp_ns', 'eta', 'nu', 'tau', 'tau_d', 'tau_hat'):
                np.testing.assert_array_equal(getattr(run.tracks[v], f), getattr(track, f),
                                              err_msg=f'flip at byte {at}: {v}.{f}')
        assert run.scenario_yaml == ref.scenario_yaml
        outcomes['same'] += 1
    assert outcomes['error'] > 30, outcomes        # most bytes are chunk data


def test_zeroed_chunk_crc_means_unchecked_not_corrupt(paper_bag: Path, tmp_path: Path) -> None:
    """MCAP: CRC 0 = "not computed". Our writer stores real CRCs (rosbags alone writes 0);
    zeroing one leaves a valid bag with identical data."""
    bag, mcap = copy_bag(paper_bag, tmp_path / 'bag')
    data = bytearray(mcap.read_bytes())
    offsets = chunk_offsets(mcap)
    assert len(offsets) >= 2
    crcs = [struct.unpack_from('<I', data, at + 9 + 24)[0] for at in offsets]
    assert all(crcs), crcs                  # the writer filled them in
    struct.pack_into('<I', data, offsets[0] + 9 + 24, 0)
    mcap.write_bytes(bytes(data))
    a, b = read_run_bag(paper_bag), read_run_bag(bag)
    for v in a.tracks:
        for f in ('stamp_ns', 'eta', 'nu', 'tau', 'tau_d', 'tau_hat'):
            np.testing.assert_array_equal(getattr(a.tracks[v], f), getattr(b.tracks[v], f))


def test_bag_repair_salvages_the_intact_chunks(paper_bag: Path, tmp_path: Path,
                                               capsys) -> None:
    bag, mcap = copy_bag(paper_bag, tmp_path / 'bag')
    total = scan_mcap(mcap)
    flip_in_chunk(mcap, 0)
    code, _ = cli(bag_repair.main, [str(bag), '--out', str(tmp_path / 'fixed')], capsys)
    assert code == 0
    scan = scan_mcap(mcap)
    assert any('CRCValidationError' in p for p in scan.problems)
    fixed = scan_mcap(next((tmp_path / 'fixed').glob('*.mcap')))
    assert fixed.complete and not fixed.problems
    assert 0 < len(fixed.messages) < len(total.messages)
    run = read_run_bag(tmp_path / 'fixed')         # what is left reads cleanly
    assert all(t.stamp_ns.size > 0 for t in run.tracks.values())
    lost = set(range(601)) - set((run.tracks['vessel_1'].stamp_ns // PERIOD).tolist())
    assert lost and min(lost) == 0                  # the first chunk's samples


def test_cli_on_a_corrupt_bag_exits_2_with_one_line_no_traceback(paper_bag: Path,
                                                                  tmp_path: Path) -> None:
    bag, mcap = copy_bag(paper_bag, tmp_path / 'bag')
    flip_in_chunk(mcap, 1)
    env = {**os.environ, 'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST'}
    for module, extra in (('report', []), ('reestimate', ['--out', str(tmp_path / 'o')])):
        proc = subprocess.run([sys.executable, '-m', f'vessel_formation.cli.{module}',
                               str(bag), *extra], capture_output=True, text=True, timeout=120,
                              env=env, cwd=ROOT)
        assert proc.returncode == 2, proc.stderr
        line = one_line(proc.stderr)
        assert line.startswith(f'error: {bag}: ') and 'Traceback' not in proc.stderr


# ---------------------------------------------------------------------------- recorded scenarios

def small_tracks() -> dict[str, VesselTrack]:
    n = 20
    rng = np.random.default_rng(46)
    return {'vessel_1': VesselTrack(stamp_ns=np.arange(n, dtype=np.int64) * PERIOD,
                                    **{f: rng.normal(size=(n, 3)) for f in
                                       ('eta', 'nu', 'tau', 'tau_d', 'tau_hat')})}


@pytest.mark.parametrize('text, needle', [
    (_bomb(9), 'once aliases are expanded'),
    ('vessels: {vessel_1: {model: {file: /etc/shadow.yaml}}}\n',
     'a recorded scenario must carry its models inline'),
    ('a: 1\na: 2\n', 'duplicate key'),
], ids=['alias_bomb', 'model_file', 'duplicate'])
def test_hostile_recorded_scenario_is_refused(tmp_path: Path, capsys, text: str,
                                              needle: str) -> None:
    bag = write_run_bag(tmp_path / 'bag', small_tracks(), scenario_yaml=text)
    every_reader_refuses(bag, needle, capsys, tmp_path)


@pytest.mark.parametrize('text, field', [
    ('scenario: [1, 2]\n', 'scenario'),
    ('scenario: {metrics: {tol_n: abc}}\n', 'scenario.metrics.tol_n'),
    ('scenario: {rate_hz: .inf}\n', 'scenario.rate_hz'),
    ('vessels: {vessel_1: [1]}\n', 'vessels.vessel_1'),
    ('vessels: {vessel_1: {observer: tsmo}}\n', 'vessels.vessel_1.observer'),
    ('vessels: {vessel_1: {offset_m: abc}}\ngraph: {leader: vessel_1}\n',
     'vessels.vessel_1.offset_m'),
    ('graph: [1]\n', 'graph'),
    ('vessels: 5\n', 'vessels'),
])
def test_report_on_a_recorded_scenario_of_wrong_types(tmp_path: Path, capsys, text: str,
                                                      field: str) -> None:
    bag = write_run_bag(tmp_path / 'bag', small_tracks(), scenario_yaml=text)
    code, err = cli(report.main, [str(bag)], capsys)
    assert code == 2
    assert one_line(err).startswith(f'error: {bag} (recorded scenario): {field}: ')


# ---------------------------------------------------------------------------- output paths

def test_report_figures_stay_inside_the_output_directory(paper_bag: Path, tmp_path: Path,
                                                         capsys) -> None:
    """File names come from the bag's topic names, which must be ROS name tokens: a recorded
    scenario naming a vessel '../../escape' and a topic '/../odom' cannot steer them."""
    run = read_run_bag(paper_bag)
    cfg = yaml.safe_load(run.scenario_yaml)
    cfg['vessels']['../../escape'] = cfg['vessels']['vessel_3']
    tracks = {'vessel_1': run.tracks['vessel_1']}          # one vessel: fewer figures to draw
    bag = write_run_bag(tmp_path / 'bag', tracks, scenario_yaml=yaml.safe_dump(cfg))
    out = tmp_path / 'deep' / 'out'
    code, _ = cli(report.main, [str(bag), '--out', str(out)], capsys)
    assert code == 0
    written = [p for p in tmp_path.rglob('*') if p.is_file()
               and not p.is_relative_to(bag)]
    assert written and all(p.is_relative_to(out) for p in written), written
    assert not list(tmp_path.rglob('*escape*'))


def test_outputs_inside_the_input_bag_are_refused(paper_bag: Path, tmp_path: Path,
                                                  capsys) -> None:
    bag, _ = copy_bag(paper_bag, tmp_path / 'bag')
    before = sorted(p.name for p in bag.rglob('*'))
    for main, args in ((reestimate.main, [str(bag), '--out', str(bag / 'x'), '--force']),
                       (reestimate.main, [str(bag), '--out', str(bag), '--force']),
                       (bag_repair.main, [str(bag), '--out', str(bag / '..' / 'bag'),
                                          '--force'])):
        code, err = cli(main, args, capsys)
        assert code == 2 and 'overlaps' in one_line(err), err
    assert sorted(p.name for p in bag.rglob('*')) == before


def foreign_bag(path: Path, *, odom_x: float = 0.0, estimate: float = 1.0) -> Path:
    """A one-vessel bag with odometry x at step 20 and the estimate at step 30 as given
    (the project's writer refuses non-finite arrays; a foreign recorder does not)."""
    with bagmod.BagStreamWriter(path) as w:
        for role in ROLES:
            w.add_topic(f'/v/{role}', ROLE_TYPES[role])
        odom, wrench = OdometryCodec('map', 'v/base_link'), WrenchCodec('v/base_link')
        for k in range(50):
            s = k * PERIOD
            w.write('/v/odom', s, odom.encode(s, odom_x if k == 20 else 0.0, 0.0, 0.0, 1.0,
                                              0.1, 0.0, 0.0))
            w.write('/v/control_wrench', s, wrench.encode(s, 1.0, 0.0, 0.0))
            w.write('/v/disturbance_true', s, wrench.encode(s, 1.0, 0.0, 0.0))
            w.write('/v/disturbance_estimate', s,
                    wrench.encode(s, estimate if k == 30 else 1.0, 0.0, 0.0))
    return path


@pytest.mark.parametrize('kwargs, topic, needle', [
    ({'estimate': math.nan}, '/v/disturbance_estimate', 'message 30 (stamp 300000000 ns): '
     'wrench.force.x non-finite (got nan)'),
    ({'estimate': math.inf}, '/v/disturbance_estimate', 'wrench.force.x non-finite'),
    ({'estimate': 1e300}, '/v/disturbance_estimate', 'wrench.force.x beyond +-1e+09'),
    ({'odom_x': 1e300}, '/v/odom', 'message 20 (stamp 200000000 ns): pose.position.x beyond'),
])
@pytest.mark.parametrize('args', [[], ['--json'], ['--out', 'OUT']], ids=['table', 'json',
                                                                          'figures'])
def test_report_refuses_non_finite_and_absurd_values_in_a_bag(tmp_path: Path, capsys, kwargs,
                                                              topic: str, needle: str,
                                                              args: list[str]) -> None:
    """Before: inf metrics crashed --json (JSON has no inf) and --out (matplotlib)."""
    bag = foreign_bag(tmp_path / 'bag', **kwargs)
    args = [str(tmp_path / 'out') if a == 'OUT' else a for a in args]
    code, err = cli(report.main, [str(bag), *args], capsys)
    assert code == 2
    assert one_line(err).startswith(f'error: {bag}: topic {topic}: ') and needle in err, err
    assert not (tmp_path / 'out').exists()


def test_reestimate_refuses_absurd_values(tmp_path: Path, capsys) -> None:
    bag = foreign_bag(tmp_path / 'bag', odom_x=1e300)
    code, err = cli(reestimate.main, [str(bag), '--out', str(tmp_path / 'o'), '--quiet',
                                      '--model', 'v=paper_follower', '--observer', 'tsmo'],
                    capsys)
    assert code == 2 and 'pose.position.x beyond' in one_line(err)
    assert not (tmp_path / 'o').exists()
