"""The observer without a scenario file (issue 14): a model preset, remapped topics, a test
publisher with irregular stamps, a lost sample, a duplicate and an out-of-order message; the
live estimates equal the offline computation. Launch-free: private context and domain."""
from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from conftest import spin_until, spin_while_progressing
from ragged import CHILD_FRAME, MODEL, TOPICS, TS, Ragged, make_ragged, odometry_msg, wrench_msg

rclpy = pytest.importorskip('rclpy')

from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from geometry_msgs.msg import WrenchStamped  # noqa: E402
from nav_msgs.msg import Odometry  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402

from vessel_formation.bag import VesselTrack  # noqa: E402
from vessel_formation.models import preset  # noqa: E402
from vessel_formation.nodes.base import DATA_QOS, StartupError, decode_wrench  # noqa: E402
from vessel_formation.nodes.observer import make_observer_node  # noqa: E402
from vessel_formation.nodes.standalone_observer import StandaloneObserverNode  # noqa: E402
from vessel_formation.reestimation import reestimate_track  # noqa: E402
from vessel_formation.wire.cdr import WrenchCodec  # noqa: E402

REMAP = ['--ros-args', '-r', f'odom:={TOPICS["odom"]}',
         '-r', f'control_wrench:={TOPICS["control_wrench"]}']
ESTIMATE = '/boat/disturbance_estimate'


def offline(data: Ragged, method: str = 'tsmo', **gains: Any) -> np.ndarray:
    track = VesselTrack(stamp_ns=data.odom_t, nu=data.nu, tau=data.tau,
                        role_stamps={'control_wrench': data.cmd_t})
    return reestimate_track(preset(MODEL), track, method, gains or None)


class Rig:
    """A test publisher on the foreign topics and a collector of estimates and diagnostics."""

    def __init__(self, ctx: Any) -> None:
        self.node = rclpy.create_node('test_rig', context=ctx)
        self.odom = self.node.create_publisher(Odometry, TOPICS['odom'], DATA_QOS)
        self.cmd = self.node.create_publisher(WrenchStamped, TOPICS['control_wrench'], DATA_QOS)
        self.got: dict[int, np.ndarray] = {}
        self.frames: set[str] = set()
        self.repeats = 0
        self.diags: list[Any] = []
        self.est_sub = self.node.create_subscription(WrenchStamped, ESTIMATE, self._on_est,
                                                     DATA_QOS, raw=True)
        self.node.create_subscription(DiagnosticArray, '/diagnostics', self.diags.append, 10)

    def _on_est(self, data: bytes) -> None:
        stamp, value, _ = decode_wrench(data)
        self.repeats += stamp in self.got
        self.got[stamp] = value
        self.frames.add(WrenchCodec.frame(data))

    def connected(self) -> bool:
        return (self.odom.get_subscription_count() >= 1 and self.cmd.get_subscription_count() >= 1
                and self.est_sub.get_publisher_count() >= 1)

    def send(self, items: list[tuple[str, int]], data: Ragged) -> None:
        for stream, i in items:
            if stream == 'odom':
                msg = odometry_msg(int(data.odom_t[i]), data.eta[i], data.nu[i])
                self.odom.publish(bytes(TS.serialize_cdr(msg, 'nav_msgs/msg/Odometry')))
            else:
                msg = wrench_msg(int(data.cmd_t[i]), data.tau[i])
                self.cmd.publish(bytes(TS.serialize_cdr(msg, 'geometry_msgs/msg/WrenchStamped')))


def arrival_order(data: Ragged) -> list[tuple[str, int]]:
    items = [(int(t), 'odom', k) for k, t in enumerate(data.odom_t)]
    items += [(int(t), 'cmd', j) for j, t in enumerate(data.cmd_t)]
    items.sort(key=lambda i: (i[0], i[1] == 'odom'))
    return [(s, i) for _, s, i in items]


def observer(ros_context: Any, made: list, ex: Any, **params: Any) -> StandaloneObserverNode:
    params = {'model': MODEL, 'flush_after_s': 0.3, 'diagnostics_period_s': 0.2, **params}
    node = make_observer_node(context=ros_context, namespace='/boat', cli_args=REMAP,
                              parameter_overrides=[Parameter(k, value=v)
                                                   for k, v in params.items()])
    assert isinstance(node, StandaloneObserverNode)
    made.append(node)
    ex.add_node(node)
    return node


def connected(ros_context: Any, made: list, ex: Any, **params: Any
              ) -> tuple[StandaloneObserverNode, Rig]:
    """An observer and a test rig, connected both ways."""
    node = observer(ros_context, made, ex, **params)
    rig = Rig(ros_context)
    made.append(rig.node)
    ex.add_node(rig.node)
    assert spin_until(ex, rig.connected, 20.0)
    return node, rig


def test_live_estimates_equal_offline_on_irregular_data(ros_context: Any, executor: Any) -> None:
    ex, made = executor
    data = make_ragged(3.0)
    assert data.lost >= 1                         # a lost sample: a longer step
    node, rig = connected(ros_context, made, ex, reorder_window_s=0.05)
    order = arrival_order(data)
    i = order.index(('odom', 100))                # out of order: 100 after 101 and 102
    order.insert(order.index(('odom', 102)) + 1, order.pop(i))
    order.insert(order.index(('odom', 150)) + 1, ('odom', 150))     # a duplicate
    rig.send(order, data)
    n = len(data.odom_t) - 1                      # the first odometry precedes any command
    assert spin_while_progressing(ex, lambda: len(rig.got) >= n, lambda: len(rig.got))
    assert rig.repeats == 0 and rig.frames == {CHILD_FRAME}
    stamps = data.odom_t[1:].tolist()
    assert sorted(rig.got) == stamps
    est = np.array([rig.got[s] for s in stamps])
    diff = np.abs(est - offline(data)[1:]).max()
    assert diff <= 1e-9, diff
    assert np.abs(est).max() > 1.0
    # diagnostics: the duplicate, the gap(s), the rates
    assert spin_until(ex, lambda: any(_values(d).get('estimates published') == str(n)
                                      for d in rig.diags), 5.0)
    values = _values(rig.diags[-1])
    assert values['dropped /boat/nav/odom: duplicate header.stamp'] == '1'
    assert int(values['gaps']) >= 1 and values['odom before the first command'] == '1'
    assert 80 <= float(values['odom rate [Hz]']) <= 125
    assert 0.008 <= float(values['last step [s]']) <= 0.012 * 3
    assert node.live.pairing.odom.dropped == {'duplicate header.stamp': 1}


def _values(array: Any) -> dict[str, str]:
    return {kv.key: kv.value for s in array.status for kv in s.values}


def test_parameters_are_declared_with_descriptions(ros_context: Any, executor: Any) -> None:
    ex, made = executor
    node = observer(ros_context, made, ex, method='ecdo', k0=3.0)
    for name in ('model', 'method', 'k0', 'lag_compensation', 'reorder_window_s',
                 'command_timeout_s', 'input_reliability', 'gains_file'):
        assert node.describe_parameter(name).description, name
    assert node.odom_sub.topic_name == TOPICS['odom']
    assert node.cmd_sub.topic_name == TOPICS['control_wrench']
    assert node.est_pub.topic_name == ESTIMATE
    assert node.gains.k0 == 3.0


def test_a_plugin_observer_runs_by_name(ros_context: Any, executor: Any,
                                       monkeypatch: pytest.MonkeyPatch) -> None:
    from test_observer_plugins import TOY

    import vessel_formation.observers as obs

    reg = obs.ObserverRegistry.discover()
    reg.entries['toy'] = obs.RegisteredObserver('toy', 'toys:TOY', 'toy-dist',
                                                loader=lambda: TOY)
    monkeypatch.setattr(obs, '_REGISTRY', reg)
    ex, made = executor
    node = observer(ros_context, made, ex, method='toy', k=4.0)
    assert node.method == 'toy' and node.gains.k == 4.0
    assert node.describe_parameter('k').description.startswith('toy gain')


@pytest.mark.parametrize('params, needle', [
    ({'model': ''}, 'parameter model: required without scenario_file'),
    ({'model': 'no_such_boat'}, 'parameter model'),
    ({'method': 'no_such_observer'}, 'parameter method'),
    ({'ke1': -1.0}, 'ke1'),
    ({'reorder_window_s': -0.1}, 'parameter reorder_window_s'),
    ({'input_reliability': 'sometimes'}, 'parameter input_reliability'),
])
def test_bad_parameters_fail_at_start_naming_the_parameter(ros_context: Any, params: dict,
                                                           needle: str) -> None:
    with pytest.raises(StartupError, match=needle):
        make_observer_node(context=ros_context, parameter_overrides=[
            Parameter(k, value=v) for k, v in {'model': MODEL, **params}.items()])


# ------------------------------------------------------------------ bad input

def test_bad_messages_are_dropped_counted_named_and_change_nothing(
        ros_context: Any, executor: Any, capfd: pytest.CaptureFixture[str]) -> None:
    ex, made = executor
    data = make_ragged(2.0)
    node, rig = connected(ros_context, made, ex, reorder_window_s=0.05)
    order = arrival_order(data)
    bad_odom = []
    nan = data.nu[50].copy()
    nan[1] = np.nan
    bad_odom.append((order.index(('odom', 50)),
                     odometry_msg(int(data.odom_t[50]), data.eta[50], nan)))
    bad_odom.append((order.index(('odom', 60)),
                     odometry_msg(int(data.odom_t[60]), data.eta[60], data.nu[60], child='')))
    back = order.index(('odom', 100)) + 1          # stamp of sample 10, long estimated
    bad_odom.append((back, odometry_msg(int(data.odom_t[10]), data.eta[10], data.nu[10])))
    j = next(j for j, t in enumerate(data.cmd_t) if t > data.odom_t[120])
    bad_tau = data.tau[j].copy()
    bad_tau[2] = np.inf
    bad_cmd = (order.index(('cmd', j)), wrench_msg(int(data.cmd_t[j]) - 1, bad_tau))
    # send in order, the bad ones just before the position given
    inserts: dict[int, list[tuple[Any, str]]] = {}
    for i, msg in bad_odom:
        inserts.setdefault(i, []).append((msg, 'nav_msgs/msg/Odometry'))
    inserts.setdefault(bad_cmd[0], []).append((bad_cmd[1], 'geometry_msgs/msg/WrenchStamped'))
    for i, item in enumerate(order):
        for msg, msgtype in inserts.get(i, []):
            pub = rig.odom if msgtype.startswith('nav') else rig.cmd
            pub.publish(bytes(TS.serialize_cdr(msg, msgtype)))
        rig.send([item], data)
    n = len(data.odom_t) - 1
    assert spin_while_progressing(ex, lambda: len(rig.got) >= n, lambda: len(rig.got))
    est = np.array([rig.got[s] for s in data.odom_t[1:].tolist()])
    assert np.abs(est - offline(data)[1:]).max() <= 1e-9     # the state was never corrupted
    odom, cmd = TOPICS['odom'], TOPICS['control_wrench']
    assert node.rejected == {
        f'{odom}: non-finite twist.twist.linear.y': 1,
        f'{odom}: child_frame_id empty': 1,
        f'{odom}: header.stamp older than the reorder window': 1,
        f'{cmd}: non-finite wrench.torque.z': 1}
    assert spin_until(ex, lambda: any(_values(d).get('dropped') == '4' for d in rig.diags),
                      5.0)
    err = capfd.readouterr().err
    for label in node.rejected:
        assert f'dropped a message on {label}' in err, label


def test_a_silent_command_topic_warns_and_nothing_is_published(
        ros_context: Any, executor: Any, capfd: pytest.CaptureFixture[str]) -> None:
    ex, made = executor
    data = make_ragged(1.0)
    node, rig = connected(ros_context, made, ex, command_timeout_s=0.3, reorder_window_s=0.0)
    rig.send([('odom', k) for k in range(len(data.odom_t))], data)
    assert spin_until(ex, lambda: node.live.pairing.odom.received == len(data.odom_t), 10.0)
    warned = spin_until(ex, lambda: any(
        s.message == f'no command on {TOPICS["control_wrench"]}' for d in rig.diags
        for s in d.status), 5.0)
    assert warned and rig.got == {} and node.published == 0
    assert node.live.pairing.before_first_command == len(data.odom_t)
    assert f'no command on {TOPICS["control_wrench"]} for 0.3 s' in capfd.readouterr().err


@pytest.mark.parametrize('params, needle', [
    ([], 'parameter model: required without scenario_file'),
    (['-p', 'model:=no_such_boat'], 'parameter model'),
    (['-p', f'model:={MODEL}', '-p', 'method:=warp'], 'parameter method'),
    (['-p', f'model:={MODEL}', '-p', 'command_timeout_s:=0.0'], 'parameter command_timeout_s'),
])
def test_start_up_errors_exit_2_naming_the_parameter(params: list[str], needle: str,
                                                     ros_domain: int) -> None:
    import os
    import subprocess
    import sys

    env = {**os.environ, 'ROS_DOMAIN_ID': str(ros_domain),
           'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST'}
    proc = subprocess.run([sys.executable, '-m', 'vessel_formation.nodes.observer',
                           '--ros-args', *params], env=env, capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == 2 and needle in proc.stderr, proc.stderr
