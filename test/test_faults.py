"""Fault injection: the scenario's ``faults`` section in the core, the in-process run and the
node graph (lost, late, duplicated and reordered messages, velocity noise, killed nodes)."""
from __future__ import annotations

import copy
import itertools
import time
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from vessel_formation.errors import ConfigError
from vessel_formation.faults import FaultyLink, LinkFaults, VelocityNoise
from vessel_formation.lockstep import Inbox
from vessel_formation.scenario import load_scenario, scenario_from_config
from vessel_formation.simulation import run_scenario
from vessel_formation.wire.names import Key

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / 'config' / 'paper_formation.yaml'


def paper_with(faults: dict[str, Any], duration_s: float = 2.0) -> Any:
    cfg = load_scenario(PAPER).with_overrides(duration_s=duration_s).to_config()
    cfg['faults'] = copy.deepcopy(faults)
    return scenario_from_config(cfg, source='faulty.yaml')


def write_paper_with(tmp_path: Path, faults: dict[str, Any], duration_s: float) -> Path:
    path = tmp_path / 'faulty.yaml'
    cfg = load_scenario(PAPER).with_overrides(duration_s=duration_s).to_config()
    cfg['faults'] = faults
    path.write_text(yaml.safe_dump(cfg, sort_keys=False), encoding='utf-8')
    return path


# ------------------------------------------------------------------------ the section

@pytest.mark.parametrize('faults, field', [
    ({'seed': -1}, 'faults.seed'),
    ({'seed': 1.5}, 'faults.seed'),
    ({'velocity_noise_std': [0.1, -0.1, 0.0]}, 'faults.velocity_noise_std'),
    ({'velocity_noise_std': [0.1, 0.1]}, 'faults.velocity_noise_std'),
    ({'hold_timeout_s': 0}, 'faults.hold_timeout_s'),
    ({'topics': {'/vessel_2/odom': {'drop': 1.5}}}, 'faults.topics./vessel_2/odom.drop'),
    ({'topics': {'/vessel_2/odom': {'drop': 1.0}}}, 'faults.topics./vessel_2/odom.drop'),
    ({'topics': {'/vessel_2/odom': {'delay_s': -0.1}}}, 'faults.topics./vessel_2/odom.delay_s'),
    ({'topics': {'/vessel_2/odom': {'lose': 0.1}}}, 'faults.topics./vessel_2/odom.lose'),
    ({'topics': {'/vessel_9/odom': {'drop': 0.1}}}, 'faults.topics./vessel_9/odom'),
    ({'topics': {'vessel_2/odom': {'drop': 0.1}}}, 'faults.topics.vessel_2/odom'),
    ({'kill': {'node': '/vessel_2/observer', 'at_s': 1.0}}, 'faults.kill'),
    ({'kill': [{'node': '/vessel_2/recorder', 'at_s': 1.0}]}, 'faults.kill[0].node'),
    ({'kill': [{'node': '/vessel_2/observer', 'at_s': 99.0}]}, 'faults.kill[0].at_s'),
    ({'kill': [{'node': '/vessel_2/observer'}]}, 'faults.kill[0].at_s'),
    ({'shake': 1}, 'faults.shake'),
])
def test_bad_faults_are_rejected_naming_the_field(faults, field) -> None:
    with pytest.raises(ConfigError) as err:
        paper_with(faults)
    assert err.value.field == field
    assert 'faulty.yaml' in str(err.value)


def test_faults_round_trip_through_the_bag_yaml() -> None:
    faults = {'seed': 4, 'velocity_noise_std': [0.01, 0.02, 0.003], 'hold_timeout_s': 0.25,
              'topics': {'/*/odom': {'drop': 0.1, 'delay_s': 0.01}},
              'kill': [{'node': '/vessel_3/observer', 'at_s': 1.5}]}
    scenario = paper_with(faults)
    assert scenario.to_config()['faults'] == faults
    again = scenario_from_config(yaml.safe_load(scenario.to_yaml()))
    assert again.to_yaml() == scenario.to_yaml()
    assert again.faults.link('/vessel_1/odom') == LinkFaults(drop=0.1, delay_s=0.01)
    assert again.faults.link('/vessel_1/control_wrench') is None
    assert again.faults.kill_time_s('/vessel_3/observer') == 1.5


def test_no_faults_section_is_not_written() -> None:
    assert 'faults' not in load_scenario(PAPER).to_config()


def test_shortening_below_a_kill_is_refused() -> None:
    scenario = paper_with({'kill': [{'node': '/vessel_3/observer', 'at_s': 1.5}]})
    with pytest.raises(ConfigError, match='faults.kill'):
        scenario.with_overrides(duration_s=1.0)


# ------------------------------------------------------------------------ the link

def test_link_rates_match_the_probabilities_and_are_seeded() -> None:
    spec = LinkFaults(drop=0.1, duplicate=0.05, reorder=0.05)
    link: FaultyLink[int] = FaultyLink(spec, 1, '/vessel_1/odom')
    n = 20000
    out = [m for k in range(n) for _, m in link.route(k)] + [m for _, m in link.flush()]
    c = link.counts
    assert c['published'] == n
    for what, p in (('dropped', 0.1), ('duplicated', 0.05)):
        assert abs(c[what] / n - p) < 4 * np.sqrt(p * (1 - p) / n), (what, c[what])
    # what went out: every message not dropped, once (twice if duplicated)
    assert len(out) == n - c['dropped'] + c['duplicated']
    assert len(set(out)) == n - c['dropped']
    swaps = sum(1 for a, b in itertools.pairwise(out) if b < a)
    assert swaps == c['reordered'] > 0.8 * 0.05 * n * 0.85   # each hold is one inversion
    again: FaultyLink[int] = FaultyLink(spec, 1, '/vessel_1/odom')
    assert [m for k in range(n) for _, m in again.route(k)] + \
        [m for _, m in again.flush()] == out
    other: FaultyLink[int] = FaultyLink(spec, 1, '/vessel_2/odom')
    assert [m for k in range(200) for _, m in other.route(k)] != out[:200]


def test_link_delays_are_within_the_configured_range() -> None:
    link: FaultyLink[int] = FaultyLink(LinkFaults(delay_s=0.02, jitter_s=0.01), 3, '/t')
    delays = [d for k in range(1000) for d, _ in link.route(k)]
    assert min(delays) >= 0.02 and max(delays) <= 0.03 and np.std(delays) > 0.002
    assert link.counts['delayed'] == 1000


def test_velocity_noise_is_seeded_per_vessel_with_the_given_std() -> None:
    faults = paper_with({'seed': 5, 'velocity_noise_std': [0.01, 0.02, 0.001]}).faults
    a, b, c = (VelocityNoise(faults, v) for v in ('vessel_1', 'vessel_1', 'vessel_2'))
    za = np.array([a(np.zeros(3)) for _ in range(20000)])
    zb = np.array([b(np.zeros(3)) for _ in range(20000)])
    zc = np.array([c(np.zeros(3)) for _ in range(20000)])
    assert np.array_equal(za, zb) and not np.array_equal(za, zc)
    np.testing.assert_allclose(za.std(axis=0), [0.01, 0.02, 0.001], rtol=0.03)
    assert np.abs(za.mean(axis=0)).max() < 5e-4


# ------------------------------------------------------------------------ the inbox

def test_inbox_takes_reordered_samples_and_rejects_stale_and_duplicates() -> None:
    box = Inbox(Key('vessel_1', 'odom'))
    a, b, c, x = (np.full(3, v) for v in (1.0, 2.0, 3.0, 9.0))
    assert box.put(20, b) is None and box.put(10, a) is None          # out of order: fine
    assert box.put(10, x) == Inbox.DUPLICATE and box.get(10) is a      # first copy kept
    box.drop_before(30)                       # steps up to 20 consumed; 20 kept for the hold
    assert box.put(10, x) == Inbox.STALE
    assert box.put(25, c) is None             # newer than the held sample: still usable
    assert box.put(26, np.array([np.nan, 0, 0])) == Inbox.NON_FINITE
    assert box.rejected == Counter({Inbox.DUPLICATE: 1, Inbox.STALE: 1, Inbox.NON_FINITE: 1})
    assert box.held(40, 20) is c and box.held(40, 10) is None


# ------------------------------------------------------------------------ in process

def test_noise_makes_odometry_noisy_but_runs_stay_deterministic() -> None:
    clean = run_scenario(load_scenario(PAPER).with_overrides(duration_s=2.0))
    noisy_s = paper_with({'seed': 1, 'velocity_noise_std': [0.01, 0.01, 0.001]})
    noisy, again = run_scenario(noisy_s), run_scenario(noisy_s)
    for v in clean:
        assert np.array_equal(noisy[v].nu, again[v].nu)
        assert np.array_equal(noisy[v].tau_hat, again[v].tau_hat)
        assert not np.array_equal(noisy[v].nu, clean[v].nu)
        # the positions stay those of the physics (noise is in the measurement only) ...
        assert np.abs(noisy[v].eta - clean[v].eta).max() < 0.05
        # ... and the noise shows in the reported velocity at its std
        residual = (noisy[v].nu - clean[v].nu)[:, 0]
        assert 0.005 < residual.std() < 0.02


def test_lockstep_duplicates_and_reordering_change_nothing() -> None:
    clean = run_scenario(load_scenario(PAPER).with_overrides(duration_s=2.0))
    messy = run_scenario(paper_with({'seed': 2, 'topics': {
        '/*/odom': {'duplicate': 0.2, 'reorder': 0.2},
        '/*/control_wrench': {'reorder': 0.3, 'delay_s': 0.05}}}))
    for v in clean:
        for f in ('eta', 'nu', 'tau', 'tau_d', 'tau_hat'):
            assert np.array_equal(getattr(messy[v], f), getattr(clean[v], f)), (v, f)


def test_in_process_run_refuses_loss_and_kills() -> None:
    with pytest.raises(ConfigError, match='real-time mode') as err:
        run_scenario(paper_with({'topics': {'/vessel_2/odom': {'drop': 0.1}}}))
    assert err.value.field == 'faults.topics./vessel_2/odom.drop'
    with pytest.raises(ConfigError, match='node graph') as err:
        run_scenario(paper_with({'kill': [{'node': '/vessel_2/observer', 'at_s': 1.0}]}))
    assert err.value.field == 'faults.kill'


# ------------------------------------------------------------------------ the node graph

# rclpy is a pinned dependency: without it this module fails to import (loudly), rather than
# skipping the ROS-free tests above with the node tests
import rclpy  # noqa: E402,F401
from conftest import PaceProbe, graph_timeout, skip_realtime, spin_while_progressing  # noqa: E402
from test_nodes import graph, make_nodes  # noqa: E402,F401 (fixture)

from vessel_formation.nodes.base import EXIT_KILLED, EXIT_TIMEOUT  # noqa: E402


def _by_name(nodes: list[Any], vessel: str, role: str) -> Any:
    return next(n for n in nodes if n.vessel == vessel and n.engine.role == role)


def _steps(nodes: list[Any]) -> int:
    return sum(n.engine.k for n in nodes)


@pytest.mark.timeout(graph_timeout(4.0, rate_factor=2.0))
def test_realtime_graph_survives_lost_late_duplicated_and_reordered_messages(
        graph, tmp_path) -> None:
    duration = 4.0
    path = write_paper_with(tmp_path, {'seed': 9, 'topics': {
        '/vessel_2/odom': {'drop': 0.1},
        '/vessel_3/odom': {'delay_s': 0.02, 'jitter_s': 0.02},
        '/vessel_1/control_wrench': {'duplicate': 0.1, 'reorder': 0.1}}}, duration)
    nodes, col, ex = graph(path, mode='realtime', rate_factor=2.0)
    assert spin_while_progressing(ex, lambda: all(n.finished for n in nodes),
                                  lambda: _steps(nodes))
    assert [n.exit_code for n in nodes] == [0] * len(nodes)
    n_samples = round(duration * 100) + 1
    sim2 = _by_name(nodes, 'vessel_2', 'vessel_sim')
    c2 = sim2.link.counts
    assert 0.05 * n_samples < c2['dropped'] < 0.2 * n_samples
    spin_while_progressing(ex, lambda: max(col.got[('vessel_2', 'odom')], default=0)
                           >= round(duration * 1e9), lambda: len(col.got[('vessel_2', 'odom')]),
                           5.0)
    # every sample that was not dropped arrived (the last one is never faulted)
    assert len(col.got[('vessel_2', 'odom')]) == c2['published'] + 1 - c2['dropped']
    ctrl1 = _by_name(nodes, 'vessel_1', 'formation_controller')
    assert ctrl1.link.counts['duplicated'] > 0 and ctrl1.link.counts['reordered'] > 0
    sim1 = _by_name(nodes, 'vessel_1', 'vessel_sim')
    dup = sum(v for k, v in sim1.rejected.items() if 'control_wrench' in k)
    assert dup >= ctrl1.link.counts['duplicated'] // 2      # counted, not applied twice
    assert _by_name(nodes, 'vessel_3', 'vessel_sim').link.counts['delayed'] > 0
    # The estimates stay finite and close after 2 s. The observer takes the command in force
    # as the simulator applies it (the newest one held); a gap in what it hears -- a dropped
    # or late odometry sample, a reordered command -- makes it step with a command that
    # differs from the applied one by at most the change of the command over the gap, and
    # the estimate moves by about that difference. The gaps these faults make are short: a
    # 10 % drop runs to 10 steps in a row with probability 1e-10, delays are at most
    # (0.02 + 0.02) s = 4 steps, a reordered command is held one message. So the error stays
    # below the command's largest change over GAP_STEPS steps (measured from the commands of
    # this very run) on top of the estimate's ordinary error (its median bound, 0.2 pi). A
    # broken hold (zero or a stale command assumed) or a wrong step (time step, sample
    # pairing) gives errors of the size of the command itself, N rather than mN.
    gap_steps = 10
    scenario = load_scenario(path)
    for v in scenario.vessels:
        est, true = col.got[(v, 'disturbance_estimate')], col.got[(v, 'disturbance_true')]
        late = [s for s in est if s >= 2e9 and s in true]
        assert late and all(np.isfinite(est[s]).all() for s in late)
        err = [float(np.linalg.norm(est[s] - true[s])) for s in late]
        pi = scenario.vessels[v].disturbance_bound
        cmd = np.array(col.series(v, 'control_wrench'))[200 - gap_steps:]   # t >= 2 s - gap
        change = float(np.linalg.norm(cmd[gap_steps:] - cmd[:-gap_steps], axis=1).max())
        assert max(err) < change + 0.2 * pi, (v, max(err), change)
        assert float(np.median(err)) < 0.2 * pi, (v, float(np.median(err)))
    obs2 = _by_name(nodes, 'vessel_2', 'observer')
    assert obs2.engine.k > n_samples - 1 - c2['dropped'] // 2   # gaps were steps, not stalls


@pytest.mark.timeout(graph_timeout(3.0, rate_factor=2.0, extra_s=2.0))
def test_realtime_graph_outlives_a_killed_simulator_and_reports_it(graph, ros_context,
                                                                   tmp_path) -> None:
    path = write_paper_with(tmp_path, {'kill': [{'node': '/vessel_3/vessel_sim',
                                                  'at_s': 1.0}], 'hold_timeout_s': 0.3}, 3.0)
    nodes, _, ex = graph(path, collect=False, mode='realtime', rate_factor=2.0,
                         input_timeout_s=2.0)
    rate = load_scenario(path).rate_hz
    probe = PaceProbe(ros_context, ex, 1.0 / (rate * 2.0))   # the simulators' step period
    t0 = time.monotonic()
    # (vessel_3's nodes stop stepping for input_timeout_s before they give up: a stall of
    # more than that is not progress)
    ctrl2 = _by_name(nodes, 'vessel_2', 'formation_controller')
    done_at: list[float] = []

    def finished() -> bool:
        if ctrl2.finished and not done_at:
            done_at.append(time.monotonic())
        return all(n.finished for n in nodes)

    assert spin_while_progressing(ex, finished,
                                  lambda: (_steps(nodes), sum(n.finished for n in nodes)))
    codes = {(n.vessel, n.engine.role): n.exit_code for n in nodes}
    assert codes.pop(('vessel_3', 'vessel_sim')) == EXIT_KILLED
    # vessel_3's own injector, observer and controller have no odometry to run on: they give
    # up clearly; everybody else finishes the run
    for role in ('disturbance_injector', 'observer', 'formation_controller'):
        assert codes.pop(('vessel_3', role)) == EXIT_TIMEOUT
        waiting = _by_name(nodes, 'vessel_3', role).engine.missing()
        assert [k.topic for k, _ in waiting] == ['/vessel_3/odom']
    assert set(codes.values()) == {0}
    # vessel_2 hears vessel_3: it held its command for hold_timeout_s, then commanded zero.
    # Counted in steps (stamps), not wall time: vessel_3's last odometry is stamped 0.99 s
    # (it dies at its 1.00 s step); held() accepts it up to 0.3 s old, so the controller
    # computes normally up to 1.29 s, holds that command for 0.3 s more (1.30 ... 1.59 s:
    # 30 steps), and commands zero from 1.60 s to the end (3.00 s: 141 steps). Staleness can
    # only come sooner than that, never later: when this process's executor cannot keep the
    # rate, vessel_3's odometry may already lag vessel_2's steps by more than the hold.
    hold_steps, kill_step, n_steps = round(0.3 * rate), round(1.0 * rate), round(3.0 * rate)
    ctrl = ctrl2.engine
    degraded = ctrl.degraded
    held = degraded['command held: neighbour odometry stale']
    zero = degraded['zero command: neighbour odometry stale beyond the hold']
    on_time = n_steps - (kill_step - 1) - 2 * hold_steps
    assert 1 <= held <= hold_steps and on_time <= zero and held + zero <= n_steps, degraded
    assert ctrl.k == n_steps + 1, ctrl.k            # vessel_2 ran every step to the end
    ticks, asked = probe.between(t0, done_at[0]), (done_at[0] - t0) / probe.period_s
    probe.close()
    if (held, zero) != (hold_steps, on_time) and ticks < 0.9 * asked:
        skip_realtime(f'killed-simulator run: the executor delivered {ticks} of the '
                      f'{asked:.0f} ticks of {1e3 * probe.period_s:g} ms, and vessel_2 saw '
                      f'vessel_3 stale sooner than on time: {dict(degraded)}')
    assert (held, zero) == (hold_steps, on_time), degraded


# ------------------------------------------------------------------------ separate processes

def _script(args: list[str], domain: int) -> Any:
    from test_run_formation import _run, _tagged_env
    return _run(args, *_tagged_env(domain))


@pytest.mark.timeout(graph_timeout(3.0, processes=True, extra_s=5.0))   # + --timeout 3
def test_lockstep_kill_stops_the_run_clearly_with_a_complete_bag(tmp_path, ros_domain) -> None:
    from vessel_formation.bag import read_run_bag
    path = write_paper_with(tmp_path, {'kill': [{'node': '/vessel_2/formation_controller',
                                                  'at_s': 1.0}]}, 3.0)
    bag = tmp_path / 'bag'
    proc = _script([str(path), '--out', str(bag), '--timeout', '3'], ros_domain)
    assert proc.returncode != 0
    assert 'faults.kill: this node dies at t=1.000 s' in proc.stderr, proc.stderr[-3000:]
    assert 'waiting for /vessel_2/control_wrench at t=1.000 s' in proc.stderr, \
        proc.stderr[-3000:]
    run = read_run_bag(bag)                      # closed and readable, not left half-written
    t2 = run.tracks['vessel_2']
    wrench = t2.role_stamps.get('control_wrench', t2.stamp_ns)
    # every command the controller published before it died, and nothing after
    assert np.array_equal(wrench, np.arange(100) * 10_000_000)
    for v, track in run.tracks.items():          # every topic: contiguous from t = 0
        for stamps in [track.stamp_ns, *track.role_stamps.values()]:
            assert stamps[0] == 0 and np.all(np.diff(stamps) == 10_000_000), v
    # ... and equal to the fault-free run over the samples it holds
    ref = run_scenario(load_scenario(PAPER).with_overrides(duration_s=3.0))
    n = t2.stamp_ns.size
    assert 100 <= n <= 102
    assert np.abs(t2.eta - ref['vessel_2'].eta[:n]).max() <= 1e-12  # psi via the quaternion


@pytest.mark.timeout(graph_timeout(3.0, processes=True, rate_factor=2.0))
def test_realtime_faulty_run_records_a_readable_bag_in_stamp_order(tmp_path, ros_domain
                                                                   ) -> None:
    from vessel_formation.bag import read_run_bag
    path = write_paper_with(tmp_path, {'seed': 3, 'topics': {
        '/vessel_2/odom': {'drop': 0.1, 'duplicate': 0.1, 'reorder': 0.1},
        '/vessel_1/control_wrench': {'delay_s': 0.02, 'jitter_s': 0.03}}}, 3.0)
    bag = tmp_path / 'bag'
    proc = _script([str(path), '--out', str(bag), '--mode', 'realtime', '--rate-factor', '2'],
                   ros_domain)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert 'faults on /vessel_2/odom:' in proc.stderr
    run = read_run_bag(bag)
    odom2 = run.tracks['vessel_2'].stamp_ns
    assert np.all(np.diff(odom2) > 0) and odom2[-1] == 3_000_000_000
    assert 0.03 * 301 < 301 - odom2.size < 0.2 * 301        # the dropped ones are missing
    assert 'not recorded:' in proc.stderr and 'duplicate' in proc.stderr
    assert run.tracks['vessel_1'].stamp_ns.size == 301       # unfaulted topics: complete


def test_lockstep_nodes_refuse_message_loss_at_start_up(ros_context, tmp_path) -> None:
    from vessel_formation.nodes.base import StartupError
    path = write_paper_with(tmp_path, {'topics': {'/vessel_2/odom': {'drop': 0.1}}}, 1.0)
    with pytest.raises(StartupError, match=r'faults.topics./vessel_2/odom.drop.*real-time'):
        make_nodes(ros_context, path)
