"""``ros2 run vessel_formation bench``: the benchmark suite, measured side by side in one run.

On this machine, in one command (medians of ``--repeat``):

1. **DDS limits**: the round-trip rate between two processes (Odometry ping-pong), which a
   lock-step step cannot beat (a step needs at least sim -> controller -> sim), and the CPU
   cost per delivered message of a bare publisher/subscriber pair in two processes (lean
   loop + raw bytes, as the nodes run, and stock rclpy);
2. **the paper scenario** through ``scripts/run_formation.sh`` (13 processes, lock-step,
   recording on): steps per wall second over the run phase, real-time factor, deliveries per
   step, CPU per delivery;
3. **the N-vessel sweep** on generated scenarios (``--n``, ``--topology``, ``--shape``; see
   :mod:`vessel_formation.generators`), each N in up to five modes (``--modes``):

   * ``in_process``: :func:`vessel_formation.simulation.run_scenario` -- every lock-step
     engine of the run in one process, wired by an in-memory bus: no DDS, no bag (what
     ``simulate`` computes). Each engine's step is timed, which gives the **core step cost
     per vessel** [us] per role;
   * ``in_process_rclpy``: every rclpy node of the run (4 per vessel + the recorder) in one
     process, one ``SingleThreadedExecutor``, talking over DDS;
   * ``multi_process``: ``scripts/run_formation.sh``: every node its own ``ros2 run``
     process (4 N + 1 nodes), lock-step, recording on;
   * ``multi_process_per_vessel``: the same with ``--process-per vessel``: one
     ``vessel_nodes`` process per vessel (N + 1 processes, the same nodes and topics);
   * ``multi_process_per_group``: the same with ``--process-per group``: the vessels in one
     ``vessel_nodes --vessels`` process per CPU (P + 1 processes), contiguous blocks;

   In the JSON each row's ``mode`` is ``in_process`` or ``multi_process`` and its
   ``variant`` says which (``core``, ``rclpy_one_process``, ``process_per_node``,
   ``process_per_vessel``, ``process_per_group``); multi-process rows carry their
   ``processes``;

   with, per row, the cost per step divided by N + E (E = directed graph edges, so
   N + E counts the vessels and the odometry streams the controllers take), and where that
   ratio bends (grows by more than ``BEND_FACTOR`` over the smallest N);
4. **peak memory per node**: each node process's VmHWM (peak resident set, from
   ``/proc/<pid>/status``, read every ``--mem-interval`` s while the run lasts; the last
   reading before a process exits is its peak, up to one interval of growth), summarised per
   executable; beside it the peak of the summed PSS (``/proc/<pid>/smaps_rollup``) of every
   process of the run, which counts shared libraries once. For the one-process modes the
   process's VmHWM is given, and divided by the node count;
5. **offline re-estimation rate**: a ``--reestimate-duration`` s bag of the paper scenario,
   re-estimated in process with the TSMO: the observer pass alone and the whole
   ``reestimate`` command (read, estimate, write, report), in x real time and messages/s.

Prints a table and, with ``--json``, one JSON object (the table then goes to stderr); progress
on stderr. A benchmark, not a test: run it on an otherwise idle machine.
"""
from __future__ import annotations

import argparse
import contextlib
import json
import os
import statistics
import sys
import tempfile
import time
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

from vessel_formation import dds_profile
from vessel_formation.cli.bench.graph import (
    DEFAULT_MODES,
    MODE_FAMILY,
    MODES,
    VARIANT,
    child_json,
    graph_run,
    measure_sweep,
    scaling,
    worker_core,
)
from vessel_formation.cli.bench.offline import reestimate_rate
from vessel_formation.cli.bench.report import ratios, startup_table, table
from vessel_formation.cli.common import run_main
from vessel_formation.cli.runs import default_scenario
from vessel_formation.errors import ConfigError


def _int_list(text: str) -> list[int]:
    try:
        out = [int(x) for x in text.split(',') if x.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f'expected integers like 3,6,12 (got {text!r})') \
            from None
    if not out or min(out) < 1:
        raise argparse.ArgumentTypeError(f'expected integers >= 1 (got {text!r})')
    return out


def _modes(text: str) -> list[str]:
    out = [x.strip() for x in text.split(',') if x.strip()]
    bad = [m for m in out if m not in MODES]
    if bad or not out:
        raise argparse.ArgumentTypeError(f'modes are {",".join(MODES)} (got {text!r})')
    return out


def build_parser() -> argparse.ArgumentParser:
    from vessel_formation.generators import Shape, Topology

    p = argparse.ArgumentParser(
        prog='ros2 run vessel_formation bench',
        description='The benchmark suite: DDS limits, the paper scenario through the node '
                    'graph, an N-vessel sweep (core step cost, in-process and multi-process '
                    'node graphs, lock-step), peak memory per node and offline '
                    're-estimation, side by side in one run.',
        formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument('--scenario', type=Path, default=default_scenario(),
                   help='scenario of the paper-scenario run (default: the paper scenario)')
    p.add_argument('--duration', type=float, default=60.0,
                   help='simulated time of the paper-scenario run [s]')
    p.add_argument('--repeat', type=int, default=3, help='repetitions (medians are quoted)')
    p.add_argument('--pairs', type=int, default=2000, help='messages per pair measurement')
    p.add_argument('--n', type=_int_list, default=[3, 12, 24], metavar='LIST',
                   help='vessel counts of the sweep, e.g. 3,6,12,24')
    p.add_argument('--modes', type=_modes, default=list(DEFAULT_MODES), metavar='LIST',
                   help=f'sweep modes, from {",".join(MODES)}')
    p.add_argument('--sweep-repeat', type=int, default=1, metavar='K',
                   help='repetitions of each sweep run (the paper run and the pairs take '
                        '--repeat): the sweep is what takes long')
    p.add_argument('--graph-duration', type=float, default=10.0, metavar='S',
                   help='simulated time of each sweep run [s]')
    p.add_argument('--rate', type=float, default=100.0, metavar='HZ',
                   help='sample rate of the sweep scenarios [Hz]')
    p.add_argument('--topology', choices=[t.value for t in Topology], default='ring',
                   help='graph of the sweep scenarios')
    p.add_argument('--shape', choices=[s.value for s in Shape], default='wedge',
                   help='formation of the sweep scenarios')
    p.add_argument('--seed', type=int, default=0, help='seed of the sweep scenarios')
    p.add_argument('--reestimate-duration', type=float, default=300.0, metavar='S',
                   help='length of the re-estimation bag [s]; 0: skip')
    p.add_argument('--mem-interval', type=float, default=1.0, metavar='S',
                   help='memory sampling period of multi-process runs [s]')
    p.add_argument('--timeout', type=float, default=30.0, metavar='S',
                   help='input timeout of the multi-process nodes [s, wall]')
    p.add_argument('--log-dir', type=Path, default=None, metavar='DIR',
                   help='where each multi-process run writes every process\'s output, in a '
                        'directory of its own, removed when the run succeeds and kept (and '
                        'named in the error) when it fails (default: the temporary '
                        'directory, TMPDIR)')
    p.add_argument('--domain', type=int, default=None, metavar='ID',
                   help='ROS domain id of every run (default: a free one, reserved)')
    p.add_argument('--skip-pairs', action='store_true', help='no DDS pair measurements')
    p.add_argument('--skip-paper', action='store_true', help='no paper-scenario run')
    p.add_argument('--json', action='store_true', help='print one JSON object on stdout')
    p.add_argument('--worker', choices=('core',), help=argparse.SUPPRESS)
    return p


def _say(text: str) -> None:
    print(f'bench: {text}', file=sys.stderr, flush=True)


def _pair(role: str, count: int, domain: int, lean: bool) -> dict[str, Any]:
    """One DDS pair measurement, run by the nodes' probe (two processes of their own)."""
    args = ['vessel_formation.nodes.probes', 'pair', '--role', role, '--count', str(count)]
    return child_json(args + (['--lean'] if lean else []), domain, f'pair probe ({role})', 600)


def _measure_pairs(args: argparse.Namespace, domain: int) -> dict[str, list[float]]:
    rows: dict[str, list[float]] = {}
    for rep in range(args.repeat):
        _say(f'DDS pairs, repetition {rep + 1}/{args.repeat}')
        for lean, tag in ((False, 'stock'), (True, 'lean')):
            rt = _pair('pong', args.pairs, domain, lean)
            rows.setdefault(f'{tag}_round_trips_per_s', []).append(rt['round_trips_per_s'])
            sink = _pair('sink', args.pairs, domain, lean)
            rows.setdefault(f'{tag}_cpu_us_per_delivery', []).append(
                sink['cpu_us_per_delivery'])
    return rows


@contextlib.contextmanager
def _domain(explicit: int | None) -> Iterator[int]:
    """The ROS domain of the runs: the one given, or a free one reserved meanwhile."""
    if explicit is not None:
        if not 0 <= explicit <= 232:
            raise ConfigError('--domain', 'must be a ROS domain id in 0..232', value=explicit)
        yield explicit
        return
    import domain_coordinator

    with domain_coordinator.domain_id() as domain:
        yield int(domain)


def _main(argv: list[str]) -> int:
    args = build_parser().parse_args(argv)
    dds_profile.apply()                  # this process's own DDS: as the nodes run
    if args.worker:
        print(json.dumps(worker_core(args.scenario)), flush=True)
        return 0
    if args.repeat < 1:
        raise ConfigError('--repeat', 'must be >= 1', value=args.repeat)
    if args.sweep_repeat < 1:
        raise ConfigError('--sweep-repeat', 'must be >= 1', value=args.sweep_repeat)
    t_bench = time.perf_counter()
    rows: dict[str, list[float]] = {}
    node_graph: list[dict[str, Any]] = []
    result: dict[str, Any] = {
        'machine': {'cpus': os.cpu_count(), 'python': sys.version.split()[0]},
        'scenario': str(args.scenario), 'duration_s': args.duration, 'repeat': args.repeat}
    with _domain(args.domain) as domain, tempfile.TemporaryDirectory(prefix='vf_bench.') as tmp:
        work = Path(tmp)
        if not args.skip_pairs:
            rows.update(_measure_pairs(args, domain))
            result.update(
                dds_round_trips_per_s=statistics.median(rows['lean_round_trips_per_s']),
                dds_round_trips_per_s_stock=statistics.median(rows['stock_round_trips_per_s']),
                pair_cpu_us_per_delivery={
                    'stock': statistics.median(rows['stock_cpu_us_per_delivery']),
                    'lean': statistics.median(rows['lean_cpu_us_per_delivery'])})
        if not args.skip_paper:
            runs = []
            for rep in range(args.repeat):
                _say(f'paper scenario, node graph, repetition {rep + 1}/{args.repeat}')
                g = graph_run(args.scenario, args.duration, domain,
                               mem_interval=args.mem_interval, timeout_s=args.timeout,
                               log_root=args.log_dir)
                runs.append(g)
                for key in ('steps_per_s', 'real_time_factor', 'cpu_us_per_delivery',
                            'wall_total_s'):
                    rows.setdefault(f'graph_{key}', []).append(g[key])
            g0 = runs[0]
            result['paper'] = {'deliveries_per_step': g0['deliveries_per_step']}
            node_graph.append({
                'n': len(g0['samples_recorded']), 'mode': 'multi_process', 'scenario': 'paper',
                'steps_per_s': statistics.median(rows['graph_steps_per_s']),
                'real_time_factor': statistics.median(rows['graph_real_time_factor']),
                'deliveries_per_step': g0['deliveries_per_step'],
                'dds_deliveries_per_step': g0['deliveries_per_step'],   # one process per node
                'cpu_us_per_delivery': statistics.median(rows['graph_cpu_us_per_delivery']),
                'wall_total_s': statistics.median(rows['graph_wall_total_s']),
                'startup_s': g0['startup_s'],
                'recording': True, 'memory': g0['memory']})
        if args.modes and args.n:
            node_graph += measure_sweep(args, domain, work, _say)
        if args.reestimate_duration > 0:
            result['reestimate'] = reestimate_rate(args.reestimate_duration, args.repeat,
                                                    work, _say)
    sweep = [r for r in node_graph if r.get('scenario') != 'paper']
    result.update(node_graph=node_graph, runs=rows,
                  sweep={'n': args.n, 'modes': args.modes, 'topology': args.topology,
                         'shape': args.shape, 'rate_hz': args.rate,
                         'duration_s': args.graph_duration, 'seed': args.seed},
                  scaling=scaling([r for r in sweep if r.get('steps_per_s')]))
    core = [r for r in sweep if r['mode'] == 'in_process' and r.get('steps_per_s')]
    if core:
        first = min(core, key=lambda r: r['n'])
        result['core_step_us_per_vessel'] = {'n': first['n'],
                                             'us': first['core_us_per_vessel_step']}
    n12 = {r['mode']: r['real_time_factor'] for r in sweep
           if MODE_FAMILY.get(r['mode']) == 'multi_process' and r['n'] == 12
           and r.get('real_time_factor')}
    if n12:
        result['target_n12_multi_process'] = {
            'real_time_factor': n12, 'target': 2.0, 'met': max(n12.values()) >= 2.0}
    result['ratios'] = ratios(result, sweep)
    result['startup_s'] = startup_table(sweep)
    result['machine']['load_average'] = list(os.getloadavg())
    result['wall_s'] = time.perf_counter() - t_bench
    peaks: dict[str, float] = {}
    for r in node_graph:
        for exe, m in (r.get('memory') or {}).get('per_executable', {}).items():
            peaks[exe] = max(peaks.get(exe, 0.0), m['max_mb'])
    if peaks:
        result['peak_memory_per_node_mb'] = peaks
    text = table(result, rows)
    for r in node_graph:                 # the JSON schema: mode in_process | multi_process
        r['variant'] = VARIANT[r['mode']]
        r['mode'] = MODE_FAMILY[r['mode']]
    print(text, file=sys.stderr if args.json else sys.stdout)
    if args.json:
        print(json.dumps(result))
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    return run_main(_main, argv)


if __name__ == '__main__':
    sys.exit(main())
