"""The live replay path: bag_player + observer nodes re-estimate a bag exactly as the offline
`reestimate` does (in-process, private context and domain), and scripts/replay_reestimate.sh
end to end with `ros2 run`."""
from __future__ import annotations

import os
import subprocess
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from conftest import graph_timeout, skip_realtime, spin_until, spin_while_progressing

rclpy = pytest.importorskip('rclpy')

from geometry_msgs.msg import WrenchStamped  # noqa: E402
from nav_msgs.msg import Odometry  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402

from vessel_formation.bag import read_run_bag  # noqa: E402
from vessel_formation.cli import reestimate, simulate  # noqa: E402
from vessel_formation.cli.replay_plan import plan_replay  # noqa: E402
from vessel_formation.nodes.bag_player import BagPlayerNode  # noqa: E402
from vessel_formation.nodes.base import (  # noqa: E402
    DATA_QOS,
    EXIT_TIMEOUT,
    StartBarrier,
    StartupError,
    decode_wrench,
    endpoint_gaps,
)
from vessel_formation.nodes.observer import ObserverNode  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / 'config' / 'paper_formation.yaml'
SCRIPT = ROOT / 'scripts' / 'replay_reestimate.sh'
VESSELS = ('vessel_1', 'vessel_2', 'vessel_3')


@pytest.fixture(scope='module')
def short_bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp('sim') / 'paper2'
    assert simulate.main([str(PAPER), '--duration', '2', '--out', str(out), '--quiet']) == 0
    return out


class EstimateCollector:
    """Subscribes to every vessel's estimate; joins the run's start barrier when matched."""

    def __init__(self, ctx: Any) -> None:
        self.node = rclpy.create_node('estimates', context=ctx)
        self.got: dict[str, dict[int, np.ndarray]] = {v: {} for v in VESSELS}
        self.subs = [self.node.create_subscription(WrenchStamped, f'/{v}/disturbance_estimate',
                                                   self._cb(v), DATA_QOS, raw=True)
                     for v in VESSELS]
        self.barrier = StartBarrier(self.node, 0)
        self.node.create_timer(0.01, lambda: self.barrier.update(
            not endpoint_gaps([], self.subs)))

    def _cb(self, vessel: str) -> Any:
        def on_message(data: bytes) -> None:
            stamp, value, _ = decode_wrench(data)
            self.got[vessel][stamp] = value
        return on_message

    def series(self, vessel: str) -> np.ndarray:
        return np.array([self.got[vessel][s] for s in sorted(self.got[vessel])])


def test_player_and_live_observers_reproduce_the_recorded_estimates(
        short_bag: Path, tmp_path: Path, ros_context: Any, executor: Any) -> None:
    ex, made = executor
    scenario = tmp_path / 'replay.yaml'
    assert plan_replay(short_bag, scenario, observer='tsmo', params={},
                       lag_compensation=None) == list(VESSELS)
    ready = len(VESSELS) + 2                        # observers, player, collector
    observers = [ObserverNode(context=ros_context, namespace=f'/{v}', parameter_overrides=[
        Parameter('scenario_file', value=str(scenario)), Parameter('method', value='tsmo'),
        Parameter('recording', value=True), Parameter('ready_nodes', value=ready),
        Parameter('extra_subscribers', value=1)])             # the collector and the player
        for v in VESSELS]
    collector = EstimateCollector(ros_context)
    player = BagPlayerNode(context=ros_context, parameter_overrides=[
        Parameter('bag', value=str(short_bag)), Parameter('publish_truth', value=False),
        Parameter('pace_on_estimates', value=True), Parameter('window_steps', value=20),
        Parameter('ready_nodes', value=ready)])
    for node in [*observers, collector.node, player]:
        ex.add_node(node)
        made.append(node)
    done = spin_until(ex, lambda: player.finished and all(o.finished for o in observers), 90.0)
    assert done, f'player {player._state} {player.published}; observers ' \
                 f'{[o.engine.k for o in observers]}'
    assert player.exit_code == 0 and [o.exit_code for o in observers] == [0, 0, 0]
    assert player.published == 3 * 2 * 201
    assert spin_until(ex, lambda: all(len(collector.got[v]) == 201 for v in VESSELS), 10.0)
    recorded = read_run_bag(short_bag)
    for v in VESSELS:
        est = collector.series(v)
        want = recorded.tracks[v].tau_hat
        assert np.abs(est - want).max() <= 1e-12
        assert np.abs(want).max() > 0.1


def _replay_vessel_3(short_bag: Path, ros_context: Any, ex: Any, **params: Any
                     ) -> tuple[list[tuple[int, float]], float]:
    """Replay vessel_3's topics of ``short_bag`` to a listener of its commands: the (stamp,
    steady arrival time) of each command, and the last moment nothing had been published."""
    listener = rclpy.create_node('listener', context=ros_context)
    got: list[tuple[int, float]] = []
    listener.create_subscription(
        WrenchStamped, '/vessel_3/control_wrench',
        lambda data: got.append((decode_wrench(data)[0], time.monotonic())), DATA_QOS, raw=True)
    listener.create_subscription(Odometry, '/vessel_3/odom', lambda data: None, DATA_QOS,
                                 raw=True)       # the player waits for one on each topic
    player = BagPlayerNode(context=ros_context, parameter_overrides=[
        Parameter('bag', value=str(short_bag)), Parameter('vessels', value='vessel_3'),
        Parameter('publish_truth', value=False),
        *(Parameter(k, value=v) for k, v in params.items())])
    before_play = [time.monotonic()]

    def done() -> bool:
        if player.published == 0:
            before_play[0] = time.monotonic()
        return player.finished and len(got) == 201
    try:
        for node in (listener, player):
            ex.add_node(node)
        assert spin_while_progressing(ex, done, lambda: (player.published, len(got))), \
            (player.exit_code, player.published, len(got), params)
        assert player.exit_code == 0
    finally:
        for node in (listener, player):
            ex.remove_node(node)
            node.destroy_node()
    return got, before_play[0]


@pytest.mark.timeout(graph_timeout(2.0, runs=2, rate_factor=0.5))
def test_realtime_mode_paces_at_the_rate_factor(short_bag: Path, ros_context: Any,
                                                executor: Any) -> None:
    ex, _ = executor
    # half speed: the 2 s bag on a 4 s schedule, which the flat-out replay (~0.7 s on a
    # shared 2-core machine) fits into with room on machines several times slower
    rate_factor = 0.5
    # the same replay flat out (lockstep): how long this machine needs for the work itself
    fast, _ = _replay_vessel_3(short_bag, ros_context, ex)
    work_s = fast[-1][1] - fast[0][1]
    got, before_play = _replay_vessel_3(short_bag, ros_context, ex, mode='realtime',
                                        rate_factor=rate_factor)
    stamps = [s for s, _ in got]
    np.testing.assert_array_equal(stamps, read_run_bag(short_bag).tracks['vessel_3'].stamp_ns)
    # Message i goes out at its stamp / rate_factor after the replay starts, never earlier:
    # a hard bound from the last moment nothing had been published.
    due = (np.array(stamps) - stamps[0]) / 1e9 / rate_factor
    lateness = np.array([t for _, t in got]) - before_play - due
    assert lateness.min() >= 0.0, lateness.min()
    # ... and on time, in terms of the pace the machine reached: when the flat-out replay
    # needs at most half the schedule, the real-time one ends within a quarter of the
    # schedule plus the flat-out time after its last due time. A player that ignored
    # rate_factor (2 s instead of 4 s: early) or misread it (8 s; 1 s) misses these by far;
    # when the machine needs more than half the schedule for the work itself, the late side
    # is not measurable (skipped, counted).
    span = got[-1][1] - got[0][1]
    if work_s > due[-1] / 2:
        skip_realtime(f'bag_player at {rate_factor:g}x: the flat-out replay took {work_s:.3f} '
                      f's, more than half the {due[-1]:g} s schedule')
    assert span <= 1.25 * due[-1] + work_s, (span, due[-1], work_s)


@pytest.mark.parametrize('params, needle', [
    ({}, 'parameter bag: required'),
    ({'bag': '/nonexistent/bag'}, 'parameter bag: /nonexistent/bag: no such bag'),
    ({'vessels': 'vessel_9'}, 'parameter vessels'),
    ({'mode': 'warp'}, 'parameter mode'),
    ({'rate_factor': -1.0}, 'parameter rate_factor'),
    ({'window_steps': 0}, 'parameter window_steps'),
])
def test_bad_parameters_fail_naming_the_parameter(short_bag: Path, ros_context: Any,
                                                  params: dict, needle: str) -> None:
    overrides = {'bag': str(short_bag), **params} if params else {}   # {}: no bag at all
    with pytest.raises(StartupError, match=needle):
        BagPlayerNode(context=ros_context,
                      parameter_overrides=[Parameter(k, value=v) for k, v in overrides.items()])


def test_no_subscriber_times_out_naming_the_topics(short_bag: Path, ros_context: Any,
                                                   executor: Any) -> None:
    ex, made = executor
    player = BagPlayerNode(context=ros_context, parameter_overrides=[
        Parameter('bag', value=str(short_bag)), Parameter('vessels', value='vessel_2'),
        Parameter('startup_timeout_s', value=0.3)])
    ex.add_node(player)
    made.append(player)
    assert spin_until(ex, lambda: player.finished, 10.0)
    assert player.exit_code == EXIT_TIMEOUT
    assert player.published == 0
    assert [s.topic for s in player.streams] == ['/vessel_2/odom', '/vessel_2/control_wrench',
                                                 '/vessel_2/disturbance_true']


def test_plan_replay_refuses_bags_the_graph_cannot_replay(tmp_path: Path,
                                                          short_bag: Path) -> None:
    from vessel_formation.bag import VesselTrack, write_run_bag
    from vessel_formation.errors import BagError

    bare = write_run_bag(tmp_path / 'bare', {'v1': VesselTrack(
        stamp_ns=np.arange(3), eta=np.zeros((3, 3)), nu=np.zeros((3, 3)),
        tau=np.zeros((3, 3)))}, scenario_yaml=None)
    with pytest.raises(BagError, match='records no scenario'):
        plan_replay(bare, tmp_path / 's.yaml', observer='tsmo', params={},
                    lag_compensation=None)
    run = read_run_bag(short_bag)
    cut = {v: VesselTrack(stamp_ns=t.stamp_ns[:50], eta=t.eta[:50], nu=t.nu[:50],
                          tau=t.tau[:50], tau_d=t.tau_d[:50]) for v, t in run.tracks.items()}
    short = write_run_bag(tmp_path / 'short', cut, scenario_yaml=run.scenario_yaml)
    with pytest.raises(BagError, match="not the scenario's grid"):
        plan_replay(short, tmp_path / 's.yaml', observer='tsmo', params={},
                    lag_compensation=None)
    assert not (tmp_path / 's.yaml').exists()


# ------------------------------------------------------------------ end to end

def _env(domain: int) -> dict[str, str]:
    return dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')


def test_replay_script_end_to_end_equals_offline_reestimate(short_bag: Path, tmp_path: Path,
                                                            ros_domain: int) -> None:
    out, logs = tmp_path / 'replayed', tmp_path / 'logs'
    proc = subprocess.run(['bash', str(SCRIPT), str(short_bag), 'ecdo', '--out', str(out),
                           '--param', 'k0=7', '--log-dir', str(logs)], env=_env(ros_domain),
                          capture_output=True,
                          text=True, timeout=graph_timeout(2.0, processes=True),
                          stdin=subprocess.DEVNULL)
    assert proc.returncode == 0, proc.stderr[-3000:]
    # --log-dir: each process's output in its own file, none of it on the console
    assert sorted(f.name for f in logs.iterdir()) == sorted(
        ['bag_player.log', 'recorder.log', *(f'{v}.observer.log' for v in VESSELS)])
    assert 'wrote' in (logs / 'recorder.log').read_text() and '[recorder]' not in proc.stderr
    offline = tmp_path / 'offline'
    assert reestimate.main([str(short_bag), '--observer', 'ecdo', '--param', 'k0=7',
                            '--out', str(offline), '--quiet']) == 0
    live, ref, src = read_run_bag(out), read_run_bag(offline), read_run_bag(short_bag)
    for v in VESSELS:
        for attr in ('stamp_ns', 'eta', 'nu', 'tau', 'tau_d'):
            np.testing.assert_array_equal(getattr(live.tracks[v], attr),
                                          getattr(src.tracks[v], attr))
        assert np.abs(live.tracks[v].tau_hat - ref.tracks[v].tau_hat).max() <= 1e-12
        assert not np.array_equal(live.tracks[v].tau_hat, src.tracks[v].tau_hat)
    cfg = yaml.safe_load(live.scenario_yaml)
    assert cfg['vessels']['vessel_1']['observer'] == {'method': 'ecdo', 'k0': 7}


def test_replay_script_bad_input_exits_2_before_starting_nodes(short_bag: Path,
                                                               tmp_path: Path,
                                                               ros_domain: int) -> None:
    env = _env(ros_domain)
    cases = [([str(tmp_path / 'missing'), 'tsmo', '--out', str(tmp_path / 'o')],
              'no such bag directory'),
             ([str(short_bag), 'tsmo', '--out', str(short_bag)], 'exists already'),
             ([str(short_bag), 'tsmo', '--out', str(short_bag / 'x')], 'inside the input'),
             ([str(short_bag), 'warp_drive', '--out', str(tmp_path / 'o')], '--observer'),
             ([str(short_bag), 'tsmo', '--param', 'ke9=1', '--out', str(tmp_path / 'o')],
              'ke9'),
             ([str(short_bag), 'tsmo', '--out', str(tmp_path / 'o'), '--log-dir',
               str(short_bag / 'metadata.yaml' / 'logs')], 'cannot create or write to it')]
    for args, needle in cases:
        proc = subprocess.run(['bash', str(SCRIPT), *args], env=env, capture_output=True,
                              text=True, timeout=60, stdin=subprocess.DEVNULL)
        assert proc.returncode == 2 and needle in proc.stderr, (args, proc.stderr)
    assert not (tmp_path / 'o').exists()
