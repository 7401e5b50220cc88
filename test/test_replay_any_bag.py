"""Playing any bag into live standalone observers (issue 14): ragged bags with foreign topic
names (MCAP, and sqlite3 from `rosbags-convert`) and the project's own bags; the live estimates
equal `reestimate`'s to <= 1e-9 N at every stamp; the observer follows the player's /clock.
In process (private context and domain), and scripts/replay_reestimate.sh end to end."""
from __future__ import annotations

import json
import os
import subprocess
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from conftest import graph_timeout, spin_until, spin_while_progressing
from ragged import MODEL, T0_NS, TOPIC_ARGS, TOPICS, make_ragged, ragged_bag

rclpy = pytest.importorskip('rclpy')

from geometry_msgs.msg import WrenchStamped  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402

from vessel_formation.bag import read_run_bag  # noqa: E402
from vessel_formation.cli import reestimate, report, simulate  # noqa: E402
from vessel_formation.nodes.any_bag_player import AnyBagPlayerNode  # noqa: E402
from vessel_formation.nodes.base import DATA_QOS, decode_wrench  # noqa: E402
from vessel_formation.nodes.observer import make_observer_node  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / 'scripts' / 'replay_reestimate.sh'
MAPPING = {'boat': {'odom': TOPICS['odom'], 'control_wrench': TOPICS['control_wrench'],
                    'disturbance_true': TOPICS['disturbance_true']}}
DURATION_S = 6.0


@pytest.fixture(scope='module')
def ragged(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return ragged_bag(tmp_path_factory.mktemp('ragged') / 'boat', make_ragged(DURATION_S))


@pytest.fixture(scope='module')
def ragged_sqlite(ragged: Path) -> Path:
    out = ragged.parent / 'boat_sqlite3'
    subprocess.run(['rosbags-convert', '--src', str(ragged), '--dst', str(out),
                    '--dst-storage', 'sqlite3'], check=True, capture_output=True)
    assert list(out.glob('*.db3'))
    return out


def offline(bag: Path, tmp_path: Path, *args: str) -> Any:
    """`reestimate`'s track of the vessel of ``bag`` (args: its mapping and model)."""
    out = tmp_path / 'offline'
    assert reestimate.main([str(bag), '--out', str(out), '--observer', 'tsmo', '--quiet',
                            *args]) == 0
    return read_run_bag(out).tracks


def estimates(track: Any) -> dict[int, np.ndarray]:
    """A recorded track's estimates by stamp."""
    return dict(zip(track.stamps('disturbance_estimate').tolist(), track.tau_hat, strict=True))


def check_equal(live: dict[int, np.ndarray], track: Any) -> float:
    """Live estimates, by stamp, against the offline track: every stamp from the first
    command on, the largest difference [N]."""
    first = int(track.stamps('control_wrench')[0])
    stamps = track.stamp_ns[track.stamp_ns >= first].tolist()
    assert sorted(live) == stamps
    k = np.searchsorted(track.stamp_ns, stamps)
    diff = float(np.abs(np.array([live[s] for s in stamps]) - track.tau_hat[k]).max())
    assert diff <= 1e-9, diff
    assert np.abs(track.tau_hat).max() > 1.0
    return diff


def play_in_process(bag: Path, ros_context: Any, ex: Any, made: list) -> tuple[dict, Any]:
    observer = make_observer_node(context=ros_context, namespace='/boat', parameter_overrides=[
        Parameter('model', value=MODEL), Parameter('use_sim_time', value=True),
        Parameter('reorder_window_s', value=5.0), Parameter('flush_after_s', value=2.0)])
    collector = rclpy.create_node('collector', context=ros_context)
    got: dict[int, np.ndarray] = {}
    sub = collector.create_subscription(
        WrenchStamped, '/boat/disturbance_estimate',
        lambda data: got.__setitem__(decode_wrench(data)[0], decode_wrench(data)[1]),
        DATA_QOS, raw=True)
    for node in (observer, collector):
        made.append(node)
        ex.add_node(node)
    assert spin_until(ex, lambda: sub.get_publisher_count() >= 1, 20.0)
    player = AnyBagPlayerNode(str(bag), topics=MAPPING, rate_factor=20.0, context=ros_context)
    made.append(player)
    ex.add_node(player)
    assert spin_while_progressing(ex, lambda: player.finished and not observer.live.pairing
                                  .pending, lambda: (player.published, len(got)))
    assert player.exit_code == 0
    n = observer.live.estimates
    assert spin_until(ex, lambda: len(got) >= n, 10.0)
    return got, observer


def test_player_and_standalone_observer_equal_reestimate_on_a_ragged_bag(
        ragged: Path, tmp_path: Path, ros_context: Any, executor: Any) -> None:
    ex, made = executor
    got, observer = play_in_process(ragged, ros_context, ex, made)
    track = offline(ragged, tmp_path, *TOPIC_ARGS, '--model', f'boat={MODEL}')['boat']
    check_equal(got, track)
    # use_sim_time: the node's clock is the bag's (the player's /clock), not the wall clock
    now = observer.get_clock().now().nanoseconds
    assert T0_NS <= now <= T0_NS + round((DURATION_S + 1) * 1e9)
    p = observer.live.pairing
    assert p.odom.dropped == {} and p.command.dropped == {} and p.gaps >= 1


def test_player_reads_a_sqlite3_bag_from_rosbags_convert(
        ragged_sqlite: Path, tmp_path: Path, ros_context: Any, executor: Any) -> None:
    ex, made = executor
    got, _ = play_in_process(ragged_sqlite, ros_context, ex, made)
    check_equal(got, offline(ragged_sqlite, tmp_path, *TOPIC_ARGS,
                             '--model', f'boat={MODEL}')['boat'])


def _script(args: list[str], domain: int) -> subprocess.CompletedProcess:
    env = {**os.environ, 'ROS_DOMAIN_ID': str(domain),
           'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST'}
    return subprocess.run(['bash', str(SCRIPT), *args], env=env, capture_output=True,
                          text=True, timeout=graph_timeout(DURATION_S, processes=True))


def test_replay_script_on_a_ragged_bag_records_what_report_reads(
        ragged: Path, tmp_path: Path, ros_domain: int, capsys) -> None:
    out = tmp_path / 'live'
    res = _script([str(ragged), 'tsmo', '--out', str(out), '--model', f'boat={MODEL}',
                   *TOPIC_ARGS, '--rate-factor', '4'], ros_domain)
    assert res.returncode == 0, res.stderr[-3000:]
    live = read_run_bag(out).tracks['boat']
    track = offline(ragged, tmp_path, *TOPIC_ARGS, '--model', f'boat={MODEL}')['boat']
    check_equal(estimates(live), track)
    np.testing.assert_array_equal(live.stamp_ns, track.stamp_ns)        # odometry replayed
    np.testing.assert_array_equal(live.tau_d, track.tau_d)              # and the truth
    capsys.readouterr()
    assert report.main([str(out), '--json']) == 0
    rep = json.loads(capsys.readouterr().out)['vessels']['boat']
    assert rep['observer'] == 'tsmo' and rep['compared_samples'] == live.tau_hat.shape[0]
    # times count from the first stamp (the bag's clock reads 1.7e9 s)
    assert rep['t_s'] is not None and 0 < rep['t_s'] < DURATION_S and rep['rms_all'] < 1.0


def test_replay_script_standalone_on_a_project_bag(tmp_path: Path, ros_domain: int) -> None:
    bag = tmp_path / 'paper'
    assert simulate.main([str(ROOT / 'config' / 'paper_formation.yaml'), '--duration', '2',
                          '--out', str(bag), '--quiet']) == 0
    out = tmp_path / 'live'
    res = _script([str(bag), 'ftdo', '--out', str(out), '--standalone', '--rate-factor', '4'],
                  ros_domain)
    assert res.returncode == 0, res.stderr[-3000:]
    live = read_run_bag(out).tracks
    offline_ftdo = tmp_path / 'offline'
    assert reestimate.main([str(bag), '--out', str(offline_ftdo), '--observer', 'ftdo',
                            '--quiet']) == 0
    want = read_run_bag(offline_ftdo).tracks
    assert live.keys() == want.keys()
    for vessel, track in want.items():
        est = live[vessel]
        check_equal(estimates(est), track)


def test_play_help_lists_the_play_options(capsys) -> None:
    """``bag_player --play BAG --help`` prints the --play mode's options, starts nothing."""
    from vessel_formation.nodes import bag_player

    assert bag_player.main(['--play', 'some_bag', '--help']) == 0
    out = capsys.readouterr().out
    assert out.startswith('usage: ros2 run vessel_formation bag_player --play')
    assert '--topic' in out and '--no-clock' in out
