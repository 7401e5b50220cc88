"""The benchmark suite: a tiny smoke run of every part, and its pure helpers."""
from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import graph_timeout

from vessel_formation.cli import bench
from vessel_formation.cli.bench import memory as bench_memory


def test_scaling_finds_linear_growth_and_the_bend() -> None:
    def rows(us_per_unit: dict[int, float]) -> list[dict]:
        # ring: E = 2N - 2, so N + E = 3N - 2
        return [{'n': n, 'edges': 2 * n - 2, 'mode': 'm',
                 'steps_per_s': 1e6 / (u * (3 * n - 2))} for n, u in us_per_unit.items()]

    linear = bench.scaling(rows({3: 100.0, 6: 104.0, 12: 110.0, 24: 120.0}))['m']
    assert linear['bends_at_n'] is None
    assert linear['relative_to_smallest_n'][-1] == pytest.approx(1.2)
    assert 'no worse than linearly' in linear['statement']
    bent = bench.scaling(rows({3: 100.0, 6: 110.0, 12: 160.0, 24: 300.0}))['m']
    assert bent['bends_at_n'] == 12
    assert 'bends at N = 12' in bent['statement']
    assert bench.scaling([]) == {}


def test_process_memory_sees_the_children_and_their_labels() -> None:
    # The child says 'ready' once its 30 MiB buffer is written: sampling before that raced the
    # memset on a slow CI machine (VmHWM, which counts shared libraries, passed 30 MiB while
    # PSS, the buffer's own pages, was still 135 kB short).
    child = subprocess.Popen([sys.executable, '-c', 'import sys, time; x = bytearray(30 << 20); '
                              'print("ready", flush=True); time.sleep(60)'],
                             stdout=subprocess.PIPE, text=True)
    try:
        assert child.stdout is not None and child.stdout.readline().strip() == 'ready'
        mem = bench_memory.ProcessMemory(child.pid)
        mem.sample()
        assert mem.peak_kb[child.pid] > 30 * 1024         # the 30 MiB buffer is resident
        assert mem.pss_peak_kb > 30 * 1024
    finally:
        child.kill()
        child.wait()
    # a process labelled before its exec is labelled again once it is a node
    child = subprocess.Popen([sys.executable, '-c', 'import os, sys; sys.stdin.readline(); '
                              'os.execv(sys.executable, [sys.executable, "-c", '
                              '"import time; print(1, flush=True); time.sleep(60)", '
                              '"/i/lib/" + "vessel_formation/vessel_nodes"])'],
                             stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        mem = bench_memory.ProcessMemory(child.pid)
        mem.sample()
        assert mem.labels[child.pid] == Path(sys.executable).name
        assert child.stdin is not None and child.stdout is not None
        child.stdin.write('go\n')
        child.stdin.flush()
        assert child.stdout.readline().strip() == '1'     # exec'd
        mem.sample()
        assert mem.labels[child.pid] == 'vessel_nodes'
        assert mem.summary()['per_executable']['vessel_nodes']['processes'] == 1
    finally:
        child.kill()
        child.wait()
    assert bench_memory.label(['/v/bin/python3', '/i/lib/vessel_formation/observer',
                               '--ros-args']) \
        == 'observer'
    assert bench_memory.label(['/v/bin/python3', '/s/fallback/ros2', 'run', 'vessel_formation',
                         'observer']) == bench_memory.WRAPPER


# extra_s: three in-process core runs beside the multi-process ones (child processes)
@pytest.mark.timeout(graph_timeout(0.5, runs=6, processes=True, extra_s=40.0))
def test_bench_smoke_run_prints_every_part(ros_domain: int, capsys) -> None:
    """N = 3 for half a simulated second in every mode; JSON keys present, numbers > 0."""
    code = bench.main(['--domain', str(ros_domain), '--repeat', '1', '--pairs', '50',
                       '--skip-paper', '--n', '3', '--graph-duration', '0.5',
                       '--reestimate-duration', '1', '--mem-interval', '0.2', '--json',
                       '--modes', 'in_process,in_process_rclpy,multi_process,'
                       'multi_process_per_vessel,multi_process_per_group'])
    out = capsys.readouterr()
    assert code == 0, out.err[-2000:]
    result = json.loads(out.out)
    assert result['dds_round_trips_per_s'] > 0
    assert result['pair_cpu_us_per_delivery']['lean'] > 0
    assert {r['mode'] for r in result['node_graph']} == {'in_process', 'multi_process'}
    rows = {r['variant']: r for r in result['node_graph']}
    assert set(rows) == {'core', 'rclpy_one_process', 'process_per_node', 'process_per_vessel',
                         'process_per_group'}
    for row in rows.values():
        assert row['n'] == 3 and row['edges'] == 4, row
        assert row['steps'] == 50
        assert row['steps_per_s'] > 0 and row['real_time_factor'] > 0, row
        assert row['real_time_factor'] == pytest.approx(row['steps_per_s'] / 100.0)
    assert rows['process_per_node']['deliveries_per_step'] == rows['rclpy_one_process'][
        'deliveries_per_step'] == rows['process_per_vessel']['deliveries_per_step'] \
        == rows['process_per_group']['deliveries_per_step'] > 0
    groups = min(len(os.sched_getaffinity(0)), 3)           # run_plan's default: one per CPU
    # the recorder runs in the last group process (run_plan's default for an unsplit run)
    assert rows['process_per_group']['processes'] == groups
    assert rows['process_per_vessel']['processes'] == 4 and rows['process_per_node'][
        'processes'] == 13
    assert rows['process_per_group']['dds_deliveries_per_step'] <= rows['process_per_vessel'][
        'dds_deliveries_per_step'] < rows['process_per_node']['dds_deliveries_per_step']
    core = result['core_step_us_per_vessel']
    assert core['n'] == 3 and core['us']['total'] > 0
    assert core['us']['total'] == pytest.approx(sum(
        v for k, v in core['us'].items() if k != 'total'))
    mem = result['peak_memory_per_node_mb']
    assert {'vessel_sim', 'observer', 'formation_controller', 'disturbance_injector',
            'recorder'} <= set(mem)
    assert all(v > 1.0 for v in mem.values())
    assert rows['process_per_node']['memory']['per_executable']['vessel_sim']['processes'] == 3
    assert rows['process_per_vessel']['memory']['per_executable']['vessel_nodes'][
        'processes'] == 3
    assert rows['process_per_group']['memory']['per_executable']['vessel_nodes'][
        'processes'] == groups
    assert result['reestimate']['command_x_real_time'] > 0
    assert result['reestimate']['estimate_messages_per_s'] > 0
    assert set(result['scaling']) == {'in_process', 'in_process_rclpy', 'multi_process',
                                      'multi_process_per_vessel', 'multi_process_per_group'}
    assert 'N-vessel sweep' in out.err                     # the table goes to stderr
    ratios = result['ratios']
    assert ratios['paper_graph_vs_lean_round_trip'] is None      # --skip-paper
    assert ratios['per_vessel_vs_per_node_n3'] == pytest.approx(
        rows['process_per_vessel']['steps_per_s'] / rows['process_per_node']['steps_per_s'])
    best = max(rows[v]['steps_per_s']
               for v in ('process_per_vessel', 'process_per_node', 'process_per_group'))
    assert ratios['graph_vs_core']['3'] == pytest.approx(best / rows['core']['steps_per_s'])
    for v in ('process_per_vessel', 'process_per_node', 'process_per_group'):
        graph, core = rows[v]['runs_steps_per_s'], rows[v]['runs_core_beside_steps_per_s']
        assert len(graph) == len(core) and all(c > 0 for c in core)
        assert rows[v]['vs_core_beside'] == pytest.approx(statistics.median(
            g / c for g, c in zip(graph, core, strict=True)))
    best_row = max(('process_per_vessel', 'process_per_node', 'process_per_group'),
                   key=lambda v: rows[v]['steps_per_s'])
    assert ratios['graph_vs_core_beside']['3'] == rows[best_row]['vs_core_beside']
    assert set(result['startup_s']) == {'process_per_node', 'process_per_vessel',
                                        'process_per_group'}
    assert all(result['startup_s'][v]['3'] > 0 for v in result['startup_s'])


def test_bench_rejects_bad_lists(capsys) -> None:
    with pytest.raises(SystemExit):
        bench.main(['--n', '3,x'])
    with pytest.raises(SystemExit):
        bench.main(['--modes', 'in_process,threads'])
    assert 'modes are' in capsys.readouterr().err


def test_dds_deliveries_count_only_what_crosses_a_process() -> None:
    """The paper graph: 34 deliveries a step (12 to the recorder, 22 between nodes). With one
    process per vessel the 18 between a vessel's own nodes go in process and the recorder's
    12 in bundles; what stays on DDS is the leader's odometry to both followers' controllers
    and the followers' to each other's (4). With groups, the recorder is in the last group
    process."""
    from pathlib import Path

    from vessel_formation.cli.bench.graph import (
        dds_deliveries_per_step,
        deliveries_per_step,
        process_count,
        process_of,
    )
    from vessel_formation.scenario import load_scenario

    sc = load_scenario(Path(__file__).resolve().parents[1] / 'config' / 'paper_formation.yaml')
    assert deliveries_per_step(sc, recording=True) == 34
    assert dds_deliveries_per_step(sc, 'node') == 34
    # the recorder's 12 a step travel in bundles (run_plan.bundles_here): the ring's 4 cross
    assert dds_deliveries_per_step(sc, 'vessel') == 16 - 12
    # the recorder runs in the last group process, which has the smaller block (vessel_1,
    # vessel_2 | vessel_3): what crosses is the odometry of vessel_1 and vessel_2 to
    # vessel_3's controller and vessel_3's to vessel_2's (the first process's 8 topics to the
    # recorder go in bundles)
    assert process_of(sc, 'group', processes=2) == {'vessel_1': 0, 'vessel_2': 0,
                                                    'vessel_3': 1}
    assert dds_deliveries_per_step(sc, 'group', processes=2) == 3
    # one vessel per process: as one process per vessel
    assert dds_deliveries_per_step(sc, 'group', processes=3) == 16 - 12
    # one process, the recorder's too: nothing crosses a process boundary
    assert dds_deliveries_per_step(sc, 'group', processes=1) == 0
    assert process_count(sc, 'group', processes=1) == 1
    assert process_count(sc, 'group', processes=3) == 3 and process_count(sc, 'vessel') == 4
    # ... unless the scenario kills a node (run_plan then keeps the recorder on its own,
    # every topic to it over DDS)
    from dataclasses import replace

    from vessel_formation.faults import NodeKill
    killed = replace(sc, faults=replace(sc.faults, kill=(NodeKill('/vessel_2/observer', 1.0),)))
    assert dds_deliveries_per_step(killed, 'group', processes=3) == 16
    assert process_of(killed, 'group', processes=2) == {'vessel_1': 0, 'vessel_2': 0,
                                                        'vessel_3': 1}
    assert process_count(killed, 'group', processes=3) == 4


def test_transport_estimate_is_cores_over_dds_deliveries_times_pair_cost() -> None:
    from vessel_formation.cli.bench.report import transport_estimates

    result = {'pair_cpu_us_per_delivery': {'lean': 125.0}, 'machine': {'cpus': 2}}
    rows = [{'scenario': 'paper', 'mode': 'multi_process', 'n': 3, 'steps_per_s': 300.0,
             'real_time_factor': 3.0, 'dds_deliveries_per_step': 32},
            {'scenario': 'ring_n12', 'mode': 'multi_process_per_vessel', 'n': 12,
             'steps_per_s': 100.0, 'real_time_factor': 1.0, 'dds_deliveries_per_step': 80},
            {'scenario': 'ring_n3', 'mode': 'in_process', 'n': 3, 'steps_per_s': 1400.0}]
    est = transport_estimates(result, rows)
    assert set(est) == {'paper', 'multi_process_per_vessel_n12'}
    assert est['paper']['transport_steps_per_s'] == pytest.approx(2e6 / (32 * 125.0))   # 500
    assert est['paper']['transport_real_time_factor'] == pytest.approx(5.0)
    assert est['paper']['ratio'] == pytest.approx(0.6)
    assert est['multi_process_per_vessel_n12']['ratio'] == pytest.approx(100.0 / 200.0)
    assert transport_estimates({'machine': {'cpus': 2}}, rows) == {}    # no pair measured


def _log(path: Path, *lines: str) -> None:
    path.write_text(''.join(f'{line}\n' for line in lines), encoding='utf-8')


def test_failure_report_names_the_log_dir_and_quotes_the_earliest_errors(tmp_path: Path
                                                                         ) -> None:
    """The report of a failed run leads with where every process's output is, then the
    earliest warnings and errors of any process (not the script's tail alone), the first
    process to fail and its untimed error lines."""
    from vessel_formation.cli.bench import logs

    _log(tmp_path / 'vessel_1.observer.log',
         '[INFO] [1000.5] [vessel_1.observer]: started',
         '[ERROR] [1600.0] [vessel_1.observer]: the graph did not connect within 600 s')
    _log(tmp_path / 'vessel_3.observer.log',
         '[WARN] [1300.25] [vessel_3.observer]: not connected after 300 of 600 s',
         'Timeout (0:02:30)!', 'error: something untimed')
    _log(tmp_path / 'recorder.log', '[ERROR] [1650.0] [recorder]: stopped: wrote x (0 messages)')
    _log(tmp_path / logs.SCRIPT_LOG,
         f'run_formation: /vessel_3/observer failed (exit 14; output: '
         f'{tmp_path / "vessel_3.observer.log"})',
         f'run_formation: /vessel_1/observer failed (exit 3; output: '
         f'{tmp_path / "vessel_1.observer.log"}): [ERROR] the graph did not connect',
         'run_formation: nodes still running after a failure; stopping them: recorder,/v/a '
         f'(the output of every node: {tmp_path})')
    text = logs.failure_report(tmp_path, 1, 612.0, earliest_count=2)
    lines = text.splitlines()
    assert str(tmp_path) in lines[0] and 'exit 1' in lines[0] and '612 s' in lines[0]
    assert '2 of 3 processes failed (exit 3: 1, 14: 1)' in lines[1]
    assert 'first to fail: /vessel_3/observer (exit 14)' in lines[1]
    assert '2 still running after the failure, stopped by the script: recorder, /v/a' in text
    earliest = text.index('earliest warnings and errors (2 of 3)')
    warn = text.index('vessel_3.observer [WARN] not connected after 300')
    err = text.index('vessel_1.observer [ERROR] the graph did not connect')
    assert earliest < warn < err and '(0 messages)' not in text.split('its untimed')[0]
    assert '  error: something untimed' in text
    assert "run_formation.sh's last lines:" in text


@pytest.mark.timeout(graph_timeout(1.0, processes=True, extra_s=60.0))
def test_a_failed_multi_process_run_keeps_every_process_output(tmp_path: Path,
                                                               ros_domain: int) -> None:
    """A multi-process bench run that fails (a node killed by faults.kill) raises an error
    whose first line names a directory that keeps every process's output, one file each."""
    from vessel_formation.cli.bench.graph import graph_run

    paper = Path(__file__).resolve().parents[1] / 'config' / 'paper_formation.yaml'
    killed = tmp_path / 'killed.yaml'
    killed.write_text(paper.read_text(encoding='utf-8') + '\nfaults:\n  kill:\n'
                      '    - {node: /vessel_2/formation_controller, at_s: 0.2}\n',
                      encoding='utf-8')
    with pytest.raises(RuntimeError) as err:
        graph_run(killed, 1.0, ros_domain, timeout_s=3.0, log_root=tmp_path / 'logs')
    text = str(err.value)
    kept = [p for p in (tmp_path / 'logs').iterdir() if p.is_dir()]
    assert len(kept) == 1 and str(kept[0]) in text.splitlines()[0], text
    names = {p.name for p in kept[0].iterdir()}
    assert {'vessel_2.formation_controller.log', 'vessel_1.vessel_sim.log', 'recorder.log',
            'run_formation.log'} <= names, names
    assert 'first to fail: /vessel_2/formation_controller (exit ' in text, text
    assert 'formation_controller [ERROR] faults.kill: this node dies' in text, text
    assert 'waiting for /vessel_2/control_wrench' in text, text
