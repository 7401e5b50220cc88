"""The live pairing of irregular odometry with held commands (vessel_formation.pairing): it
feeds an observer exactly what the offline path does, whatever the arrival order within the
reorder window; late, duplicate and non-finite messages are dropped and counted."""
from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from ragged import MODEL, make_ragged

from vessel_formation.bag import VesselTrack
from vessel_formation.models import preset
from vessel_formation.observers import make_observer
from vessel_formation.pairing import (
    DUPLICATE,
    NON_FINITE,
    TOO_OLD,
    LiveObserver,
    OdomCommandPairing,
)
from vessel_formation.reestimation import interval_means, mean_wrench, reestimate_track


def offline(data, method: str = 'tsmo') -> np.ndarray:
    track = VesselTrack(stamp_ns=data.odom_t, nu=data.nu, tau=data.tau,
                        role_stamps={'control_wrench': data.cmd_t})
    return reestimate_track(preset(MODEL), track, method)


def arrivals(data) -> list[tuple[int, str, int]]:
    """(arrival key, stream, index) in stamp order, commands before odometry on ties."""
    items = [(int(t), 'odom', k) for k, t in enumerate(data.odom_t)]
    items += [(int(t), 'cmd', j) for j, t in enumerate(data.cmd_t)]
    items.sort(key=lambda i: (i[0], i[1] == 'odom'))
    return items


def feed(live: LiveObserver, data, order) -> tuple[dict[int, np.ndarray], list[str]]:
    got: dict[int, np.ndarray] = {}
    reasons = []
    for _, stream, i in order:
        if stream == 'odom':
            out, reason = live.add_odom(data.odom_t[i], data.nu[i])
        else:
            out, reason = live.add_command(data.cmd_t[i], data.tau[i])
        if reason:
            reasons.append(reason)
        for stamp, est, _ in out:
            assert stamp not in got
            got[stamp] = est
    for stamp, est, _ in live.flush():
        got[stamp] = est
    return got, reasons


@pytest.mark.parametrize('method', ['tsmo', 'ecdo', 'ftdo'])
def test_in_order_stream_equals_offline(method: str) -> None:
    data = make_ragged(4.0)
    want = offline(data, method)
    live = LiveObserver(make_observer(method, preset(MODEL)), window_ns=0)
    got, reasons = feed(live, data, arrivals(data))
    assert reasons == []
    k0 = int(np.searchsorted(data.odom_t, data.cmd_t[0]))
    assert k0 == 1 and live.pairing.before_first_command == 1      # t0 precedes any command
    assert sorted(got) == data.odom_t[k0:].tolist()
    est = np.array([got[s] for s in data.odom_t[k0:].tolist()])
    assert np.abs(est - want[k0:]).max() <= 1e-9
    assert np.abs(want).max() > 1.0                                 # it estimated something


def test_reordering_within_the_window_and_drops_beyond_it() -> None:
    data = make_ragged(4.0)
    want = offline(data)
    order = arrivals(data)
    # odometry 100 comes after 101 and 102 (out of order by ~20 ms < 50 ms window), and
    # odometry 200 twice (a duplicate); a command arrives after its interval was estimated
    i100 = next(i for i, o in enumerate(order) if o[1:] == ('odom', 100))
    moved = order.pop(i100)
    i102 = next(i for i, o in enumerate(order) if o[1:] == ('odom', 102))
    order.insert(i102 + 1, moved)
    i200 = next(i for i, o in enumerate(order) if o[1:] == ('odom', 200))
    order.insert(i200 + 1, order[i200])
    late = next(o for o in order if o[1] == 'cmd' and o[0] > data.odom_t[300])
    order.remove(late)
    order.append(late)
    live = LiveObserver(make_observer('tsmo', preset(MODEL)), window_ns=50_000_000)
    got, reasons = feed(live, data, order)
    assert reasons == [DUPLICATE, TOO_OLD]
    stats = live.pairing
    assert stats.odom.dropped == {DUPLICATE: 1} and stats.command.dropped == {TOO_OLD: 1}
    est = np.array([got[s] for s in data.odom_t[1:].tolist()])
    j = late[2]
    # up to the late command's interval the estimates are the offline ones ...
    k_late = int(np.searchsorted(data.odom_t, data.cmd_t[j]))
    assert np.abs(est[:k_late - 1] - want[1:k_late]).max() <= 1e-9
    # ... and the whole run is the offline run of the log without that command
    without = make_ragged(4.0)
    without.cmd_t = np.delete(without.cmd_t, j)
    without.tau = np.delete(without.tau, j, axis=0)
    assert np.abs(est - offline(without)[1:]).max() <= 1e-9


def test_batches_taken_topic_by_topic_release_after_the_batch() -> None:
    """A lean loop takes all queued odometry, then all queued commands: with release after
    the batch even a window of 0 loses no command."""
    data = make_ragged(4.0)
    want = offline(data)
    live = LiveObserver(make_observer('tsmo', preset(MODEL)), window_ns=0)
    got: dict[int, np.ndarray] = {}
    edges = np.arange(data.odom_t[0], data.odom_t[-1] + 200_000_000, 200_000_000)
    for lo, hi in zip(edges[:-1], edges[1:], strict=True):      # a 200 ms batch: odometry first
        for k in np.flatnonzero((data.odom_t >= lo) & (data.odom_t < hi)).tolist():
            assert live.add_odom(data.odom_t[k], data.nu[k], release=False) == ([], None)
        for j in np.flatnonzero((data.cmd_t >= lo) & (data.cmd_t < hi)).tolist():
            assert live.add_command(data.cmd_t[j], data.tau[j])[1] is None
        got.update({s: e for s, e, _ in live.release()})
    got.update({s: e for s, e, _ in live.flush()})
    est = np.array([got[s] for s in data.odom_t[1:].tolist()])
    assert np.abs(est - want[1:]).max() <= 1e-9


def test_gaps_are_longer_steps_and_counted() -> None:
    data = make_ragged(4.0, lost_fraction=0.02)
    pairing = OdomCommandPairing(0)
    for _, stream, i in arrivals(data):
        if stream == 'odom':
            pairing.add_odom(data.odom_t[i], data.nu[i])
        else:
            pairing.add_command(data.cmd_t[i], data.tau[i])
    # a lost sample makes a step of two intervals (16-24 ms against a median of ~10 ms);
    # some pairs of short intervals stay below 1.5 x the median
    assert 0.5 * data.lost <= pairing.gaps <= data.lost + 2
    assert pairing.max_step_ns >= 16_000_000
    assert 80 <= pairing.odom.rate_hz() <= 125


def test_bad_samples_are_rejected_and_change_nothing() -> None:
    pairing = OdomCommandPairing(0)
    assert pairing.add_odom(10, [0.0, 0.0, 0.0]) == ([], None)      # before any command
    assert pairing.before_first_command == 1
    assert pairing.add_command(20, [1.0, np.nan, 0.0]) == ([], NON_FINITE)
    assert pairing.add_command(20, [1.0, 2.0, 3.0]) == ([], None)
    out, _ = pairing.add_odom(30, [0.1, 0.2, 0.3])
    assert [s.tau for s in out] == [None]                          # the observer starts
    assert pairing.add_odom(25, [0.0, 0.0, 0.0]) == ([], TOO_OLD)
    assert pairing.add_odom(30, [0.0, 0.0, 0.0]) == ([], DUPLICATE)
    assert pairing.add_odom(40, [np.inf, 0.0, 0.0]) == ([], NON_FINITE)
    assert pairing.add_command(29, [0.0, 0.0, 0.0]) == ([], TOO_OLD)
    out, reason = pairing.add_odom(40, [0.1, 0.2, 0.3])
    assert reason is None and len(out) == 1
    np.testing.assert_array_equal(out[0].tau, [1.0, 2.0, 3.0])
    assert pairing.odom.dropped == {TOO_OLD: 1, DUPLICATE: 1, NON_FINITE: 1}
    with pytest.raises(ValueError, match='window_ns'):
        OdomCommandPairing(-1)


def test_mean_wrench_is_interval_means_bit_for_bit() -> None:
    """The live path's one-interval mean (lists in) is the offline vectorised one exactly."""
    rng = np.random.default_rng(3)
    for _ in range(50):
        cs = np.cumsum(rng.integers(1, 5_000_000, size=30)).astype(np.int64)
        tau = rng.normal(size=(30, 3)) * rng.choice([1e-3, 1.0, 1e3])
        ts = np.unique(rng.integers(cs[0], cs[-1] + 10_000_000, size=25)).astype(np.int64)
        want = interval_means(cs, tau, ts)
        got = [mean_wrench(cs.tolist(), [tuple(r) for r in tau.tolist()], int(a), int(b))
               for a, b in zip(ts[:-1].tolist(), ts[1:].tolist(), strict=True)]
        np.testing.assert_array_equal(np.array(got), want)


def test_the_core_stays_free_of_ros() -> None:
    code = 'import sys, vessel_formation.pairing; assert "rclpy" not in sys.modules'
    subprocess.run([sys.executable, '-c', code], check=True)


def test_pace_monitor_says_how_far_and_how_often_a_run_falls_behind() -> None:
    from vessel_formation.pairing import PaceMonitor

    pace = PaceMonitor(0.01)
    pace.start(100.0)
    for k in range(1, 101):                      # on time: each step at its due wall time
        assert abs(pace.step(100.0 + 0.01 * k, k)) < 1e-9
    assert not pace.behind and pace.summary(1.0, 1.0, 1.0).startswith('kept real time')
    slow = PaceMonitor(0.01)
    slow.start(0.0)
    for k in range(1, 101):                      # 12.8 s for 10 s: 2.8 ms late per step
        slow.step(0.0128 * k, k)
    assert slow.late_steps == 100 - 3 and abs(slow.max_lag_s - 0.28) < 1e-9
    text = slow.summary(1.0, 1.28, 1.0)
    assert 'fell behind' in text and '97 of 100 steps' in text and '0.280 s' in text
    with pytest.raises(ValueError, match='pace_s'):
        PaceMonitor(0.0)


def test_realtime_observer_engine_takes_the_applied_wrench_and_its_mean_over_a_gap() -> None:
    """The project's graph in real time: the observer takes what the simulator applied
    (applied_wrench stamped t_k-1, sent with the odometry of t_k); when odometry is lost, the
    mean of the applied wrenches over the longer step."""
    from pathlib import Path

    from vessel_formation.lockstep import ObserverEngine
    from vessel_formation.scenario import load_scenario
    from vessel_formation.wire.names import APPLIED_WRENCH, ODOM, Key

    scenario = load_scenario(Path(__file__).resolve().parents[1] / 'config'
                             / 'paper_formation.yaml').with_overrides(duration_s=1.0)
    engine = ObserverEngine(scenario, 'vessel_2', realtime=True)
    assert engine.wrench_key == Key('vessel_2', APPLIED_WRENCH)
    assert ObserverEngine(scenario, 'vessel_2').wrench_key.role == 'control_wrench'
    period = scenario.period_ns
    rng = np.random.default_rng(5)
    nu, tau = rng.normal(size=(12, 3)) * 0.01, rng.normal(size=(12, 3))
    lost = {4, 5}
    got = {}
    for k in range(12):
        if k > 0:
            assert engine.on_input(Key('vessel_2', APPLIED_WRENCH), (k - 1) * period,
                                   tau[k - 1])[1] is None
        if k not in lost:
            out, reason = engine.on_input(Key('vessel_2', ODOM), k * period,
                                          (np.zeros(3), nu[k]))
            assert reason is None
            got.update({e.stamp_ns: e.value for e in out})
    spec = scenario.vessels['vessel_2']
    ref = make_observer(spec.observer, spec.model, spec.gains,
                        lag_compensation=scenario.lag_compensation)
    want = {0: ref.update(0.0, nu[0], np.zeros(3))}
    prev = 0
    for k in [k for k in range(1, 12) if k not in lost]:
        want[k * period] = ref.update(k * period / 1e9, nu[k], tau[prev:k].mean(axis=0))
        prev = k
    assert sorted(got) == sorted(want)
    for s, value in want.items():
        np.testing.assert_allclose(got[s], value, rtol=0, atol=1e-12)
