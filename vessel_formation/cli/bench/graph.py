"""The node-graph benchmarks: the paper scenario and the N-vessel sweep through
``scripts/run_formation.sh`` (one process per node, per vessel or per group of vessels), the
in-process core with
its step timed per role, and the one-process rclpy graph (run by
:mod:`vessel_formation.nodes.probes` in a child process); rows, scaling and ratios."""
from __future__ import annotations

import json
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from vessel_formation import dds_profile
from vessel_formation.bag import read_run_bag, recorded_wall_ns
from vessel_formation.capacity import vm_hwm_mb
from vessel_formation.cli.bench.logs import SCRIPT_LOG, failure_report
from vessel_formation.cli.bench.memory import ProcessMemory
from vessel_formation.cli.runs import RUN_FORMATION, graph_env
from vessel_formation.scenario import load_scenario

#: a per-step cost / (N + E) this many times the smallest N's is called a bend
BEND_FACTOR = 1.25
MODES = ('in_process', 'in_process_rclpy', 'multi_process', 'multi_process_per_vessel',
         'multi_process_per_group')
#: ``run_formation.sh --process-per`` of each multi-process sweep mode
PROCESS_PER = {'multi_process': 'node', 'multi_process_per_vessel': 'vessel',
               'multi_process_per_group': 'group'}
#: JSON ``mode`` of each sweep mode (the variant is kept in ``variant``)
MODE_FAMILY = {'in_process': 'in_process', 'in_process_rclpy': 'in_process',
               **dict.fromkeys(PROCESS_PER, 'multi_process')}
#: large graphs (97 processes for N = 24) take long to discover each other on 2 cores
STARTUP_TIMEOUT_S = 600.0
#: a failed row's ``error`` keeps this many characters of the report, from its start
ERROR_CHARS = 6000
#: the sweep's default modes (``in_process_rclpy`` on request: slow at large N)
DEFAULT_MODES = ('in_process', 'multi_process', 'multi_process_per_vessel',
                 'multi_process_per_group')
#: JSON ``variant`` of each sweep mode
VARIANT = {'in_process': 'core', 'in_process_rclpy': 'rclpy_one_process',
           **{mode: f'process_per_{per}' for mode, per in PROCESS_PER.items()}}



def env(domain: int) -> dict[str, str]:
    """A run's environment: its domain, discovery as the run scripts set it up."""
    out = graph_env(domain, field='--domain')
    dds_profile.apply(out)
    return out


def deliveries_per_step(scenario: Any, *, recording: bool) -> int:
    """Messages delivered per lock-step step: every stream times its subscribers."""
    from vessel_formation.lockstep import expected_subscribers, scenario_engines

    keys = [e.output_key() for e in scenario_engines(scenario)]
    return sum(expected_subscribers(scenario, k, recording=recording) for k in keys)


def _layout(scenario: Any, process_per: str, processes: int | None = None
            ) -> tuple[dict[str, int], int | None]:
    """``run_plan``'s layout of a ``run_formation.sh --out`` run with the default
    ``--recorder``: the vessel_nodes process of each vessel (its block's index;
    ``processes``: of a group run, default ``run_plan``'s), and the process hosting the
    recorder (the last block, ``run_plan.recorder_in_group``; None: a process of its own)."""
    from vessel_formation.cli.run_plan import group_count, recorder_in_group, vessel_blocks

    vessels = list(scenario.vessels)
    count = (len(vessels) if process_per == 'vessel'
             else group_count(len(vessels), processes))
    hosted = recorder_in_group(scenario, process_per=process_per, recording_here=True,
                               split=False)
    blocks = vessel_blocks(vessels, count, recorder_last=hosted)
    where = {v: i for i, block in enumerate(blocks) for v in block}
    return where, len(blocks) - 1 if hosted else None


def process_of(scenario: Any, process_per: str, processes: int | None = None
               ) -> dict[str, int]:
    """Which vessel_nodes process each vessel's nodes run in (:func:`_layout`)."""
    return _layout(scenario, process_per, processes)[0]


def process_count(scenario: Any, process_per: str, processes: int | None = None) -> int:
    """Processes of a recorded multi-process run, the recorder's included (none of its own
    where a group process hosts it)."""
    from vessel_formation.lockstep import ENGINES

    if process_per == 'node':
        return len(ENGINES) * len(scenario.vessels) + 1
    where, host = _layout(scenario, process_per, processes)
    return len(set(where.values())) + int(host is None)


def dds_deliveries_per_step(scenario: Any, process_per: str, processes: int | None = None
                            ) -> int:
    """The deliveries of a step that cross a process boundary, so pay the DDS transport:
    all of them with one process per node; with one process per vessel or group, all but
    those between nodes of one process (handed over in process,
    ``nodes.base.link_in_process``) and the recorder's (those of the vessels of the group
    process that hosts it in process, the other processes' in bundles, ``run_plan.
    bundles_here``: one DDS message per process every ``nodes.base.BATCH_MS``, not counted
    here): a process's edges to other processes."""
    from vessel_formation.cli.run_plan import bundles_here
    from vessel_formation.lockstep import scenario_engines

    total = deliveries_per_step(scenario, recording=True)
    if process_per == 'node':
        return total
    where, host = _layout(scenario, process_per, processes)
    engines = scenario_engines(scenario)
    own = sum(1 for e in engines for key in e.inboxes
              if where[key.vessel] == where[e.vessel])
    bundled = bundles_here(scenario, process_per=process_per, recording_here=True,
                           split=False)
    recorded = sum(1 for e in engines if bundled or where[e.vessel] == host)
    return total - own - recorded


def graph_run(scenario_file: Path, duration: float | None, domain: int, *,
               mem_interval: float = 1.0, timeout_s: float = 10.0,
               process_per: str = 'node', log_root: Path | None = None) -> dict[str, Any]:
    """One run of ``scripts/run_formation.sh`` (multi-process, recording on), measured.

    Every process's output goes to a directory of its own under ``log_root`` (default: the
    temporary directory), removed when the run succeeds and kept when it fails: the error
    names it and quotes the run's earliest warnings and errors (:mod:`.logs`)."""
    scenario = load_scenario(scenario_file).with_overrides(duration_s=duration)
    if log_root is not None:
        log_root.mkdir(parents=True, exist_ok=True)
    log_dir = Path(tempfile.mkdtemp(prefix=f'vf_bench_{scenario.name}_{process_per}.',
                                    dir=log_root))
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / 'bench'
        cmd = ['bash', str(RUN_FORMATION), str(scenario_file),
               '--duration', repr(scenario.duration_s), '--out', str(out),
               '--timeout', repr(timeout_s), '--process-per', process_per,
               '--startup-timeout', repr(STARTUP_TIMEOUT_S), '--log-dir', str(log_dir)]
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        errlog = log_dir / SCRIPT_LOG
        with open(errlog, 'w') as err, open(os.devnull, 'w') as devnull:
            t0, t0_ns = time.perf_counter(), time.time_ns()
            proc = subprocess.Popen(cmd, env=env(domain), stdout=devnull, stderr=err)
            mem = ProcessMemory(proc.pid)
            deadline = time.monotonic() + 3600
            while proc.poll() is None and time.monotonic() < deadline:
                mem.sample()
                time.sleep(mem_interval)
            if proc.poll() is None:
                proc.terminate()
            proc.wait()
            wall = time.perf_counter() - t0
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        if proc.returncode != 0:
            raise RuntimeError(failure_report(log_dir, proc.returncode, wall))
        shutil.rmtree(log_dir, ignore_errors=True)
        run = read_run_bag(out)
        first_ns, last_ns = recorded_wall_ns(out)
        run_phase = (last_ns - first_ns) / 1e9 if first_ns and last_ns and last_ns > first_ns \
            else wall
    # start-up: from launching the script to the first recorded message (every node of the
    # run connected and announced; the first step's messages are out)
    startup = (first_ns - t0_ns) / 1e9 if first_ns else None
    steps = scenario.n_steps
    per_step = deliveries_per_step(scenario, recording=True)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return {'steps': steps, 'wall_total_s': wall, 'wall_run_s': run_phase,
            'steps_per_s': steps / run_phase,
            'real_time_factor': scenario.duration_s / run_phase,
            'deliveries_per_step': per_step,
            'cpu_us_per_delivery': 1e6 * cpu / (per_step * steps),
            'cpu_s_all_processes': cpu, 'memory': mem.summary(), 'startup_s': startup,
            'samples_recorded': {v: int(t.stamp_ns.size) for v, t in run.tracks.items()}}


def worker_core(scenario_file: Path) -> dict[str, Any]:
    """In this process: run_scenario with every engine's step timed (mode ``in_process``)."""
    from vessel_formation import simulation
    from vessel_formation.lockstep import ENGINES
    scenario = load_scenario(scenario_file)
    spent = dict.fromkeys(ENGINES, 0.0)
    made = simulation.scenario_engines

    def timed_engines(sc: Any) -> list[Any]:
        engines = made(sc)
        for engine in engines:
            step = engine._step

            def timed(k: int, _step: Any = step, _role: str = engine.role) -> Any:
                t0 = time.thread_time()      # CPU time: other jobs of a shared machine
                out = _step(k)               # barely change it
                spent[_role] += time.thread_time() - t0
                return out
            engine._step = timed
        return engines

    simulation.scenario_engines = timed_engines
    try:
        cpu0, t0 = time.process_time(), time.perf_counter()
        simulation.run_scenario(scenario)
        wall, cpu = time.perf_counter() - t0, time.process_time() - cpu0
    finally:
        simulation.scenario_engines = made
    samples = scenario.n_steps + 1                   # every engine steps at every sample
    n = len(scenario.vessels)
    role_us = {role: 1e6 * s / (samples * n) for role, s in spent.items()}
    return {'steps': scenario.n_steps, 'wall_run_s': wall, 'cpu_s': cpu,
            'core_us_per_vessel_step': {**role_us, 'total': sum(role_us.values())},
            'peak_rss_mb': vm_hwm_mb(), 'nodes': 4 * n}


def child_json(args: list[str], domain: int, what: str, timeout_s: float) -> dict[str, Any]:
    """Run ``python -m ARGS`` in the run's DDS environment; its last stdout line, as JSON."""
    proc = subprocess.run([sys.executable, '-m', *args], env=env(domain), capture_output=True,
                          text=True, timeout=timeout_s)
    if proc.returncode != 0:
        raise RuntimeError(f'bench {what} failed (exit {proc.returncode}):\n'
                           f'{proc.stderr[-3000:]}')
    return json.loads(proc.stdout.strip().splitlines()[-1])


#: the child of each one-process mode: the core (this command) or the rclpy graph (nodes side)
WORKERS = {'core': ['vessel_formation.cli.bench', '--worker', 'core'],
           'rclpy': ['vessel_formation.nodes.probes', 'graph']}


def worker(kind: str, scenario_file: Path, domain: int) -> dict[str, Any]:
    """Run a one-process mode in a fresh child process (clean memory peak and rclpy state)."""
    return child_json([*WORKERS[kind], '--scenario', str(scenario_file)], domain,
                      f'worker {kind}', 7200)


def sweep_scenarios(ns: Sequence[int], *, topology: str, shape: str, duration_s: float,
                    rate_hz: float, seed: int, where: Path) -> list[tuple[int, int, Path]]:
    """Write one generated scenario per N into ``where``: (n, directed edges, file)."""
    from vessel_formation.generators import (
        GeneratorSpec,
        edge_count,
        generate_config,
        generate_yaml,
    )

    out = []
    for n in ns:
        spec = GeneratorSpec(n=n, topology=topology, shape=shape, duration_s=duration_s,
                             rate_hz=rate_hz, seed=seed)
        cfg = generate_config(spec)
        path = where / f'{spec.scenario_name}.yaml'
        path.write_text(generate_yaml(spec, cfg), encoding='utf-8')
        out.append((n, edge_count(cfg), path))
    return out


def scaling(rows: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Per mode: cost per step / (N + E) against N, and the first N where it bends.

    ``rows`` are node-graph rows with ``n``, ``edges``, ``mode`` and ``steps_per_s``. The
    ratio is normalised by the smallest N's; a bend is the first N whose ratio exceeds
    :data:`BEND_FACTOR`. Linear growth in N + E keeps the ratio near 1.
    """
    out: dict[str, Any] = {}
    modes = sorted({r['mode'] for r in rows})
    for mode in modes:
        ok = sorted((r for r in rows if r['mode'] == mode and r.get('steps_per_s')),
                    key=lambda r: r['n'])
        if not ok:
            continue
        unit = [1e6 / r['steps_per_s'] / (r['n'] + r['edges']) for r in ok]
        rel = [u / unit[0] for u in unit]
        bend = next((r['n'] for r, x in zip(ok, rel, strict=True) if x > BEND_FACTOR), None)
        ns = [r['n'] for r in ok]
        if len(ok) < 2:
            text = f'{mode}: one N only ({ns[0]}), no growth measured'
        elif bend is None:
            text = (f'{mode}: cost per step grows no worse than linearly in N + E over N = '
                    f'{ns[0]}..{ns[-1]} (per-(N+E) cost within x{max(rel):.2f} of N = {ns[0]})')
        else:
            text = (f'{mode}: per-(N+E) cost bends at N = {bend} (x{rel[ns.index(bend)]:.2f} '
                    f'of N = {ns[0]}; x{rel[-1]:.2f} at N = {ns[-1]})')
        out[mode] = {'n': ns, 'us_per_step_per_n_plus_edges': unit,
                     'relative_to_smallest_n': rel, 'bends_at_n': bend, 'statement': text}
    return out


def steps_per_s(run: dict[str, Any]) -> float:
    """Simulated steps per wall second of one run's stepping phase."""
    return run['steps'] / run['wall_run_s']


def graph_row(n: int, edges: int, mode: str, scenario: Any, runs: list[dict[str, Any]],
               name: str) -> dict[str, Any]:
    """One node_graph row: medians over the repetitions of one (N, mode)."""
    def med(key: str) -> float:
        return statistics.median(r[key] for r in runs)

    rates = [steps_per_s(r) for r in runs]
    median = statistics.median(rates)
    row: dict[str, Any] = {
        'n': n, 'mode': mode, 'scenario': name, 'edges': edges, 'steps': runs[0]['steps'],
        'rate_hz': scenario.rate_hz, 'steps_per_s': median,
        'real_time_factor': median / scenario.rate_hz,
        'us_per_step': 1e6 / median,
        'us_per_step_per_n_plus_edges': 1e6 / median / (n + edges),
        'runs_steps_per_s': rates}
    beside = [r.get('core_beside_steps_per_s') for r in runs]
    if all(beside):
        # the core run right after each graph run: the machine's speed drifts (2x within a
        # minute seen here), so a ratio of runs seconds apart says more than one of medians
        row['runs_core_beside_steps_per_s'] = beside
        row['vs_core_beside'] = statistics.median(
            g / c for g, c in zip(rates, beside, strict=True))
    if mode == 'in_process':
        row['core_us_per_vessel_step'] = {
            k: statistics.median(r['core_us_per_vessel_step'][k] for r in runs)
            for k in runs[0]['core_us_per_vessel_step']}
    else:
        per_step = deliveries_per_step(scenario, recording=True)
        cpu_key = 'cpu_s_all_processes' if MODE_FAMILY[mode] == 'multi_process' else 'cpu_s'
        if MODE_FAMILY[mode] == 'multi_process':
            row['dds_deliveries_per_step'] = dds_deliveries_per_step(
                scenario, PROCESS_PER[mode])
            row['processes'] = process_count(scenario, PROCESS_PER[mode])
        row.update(deliveries_per_step=per_step,
                   cpu_us_per_delivery=1e6 * med(cpu_key) / (per_step * runs[0]['steps']),
                   recording=True)
    if MODE_FAMILY[mode] == 'multi_process':
        row['wall_total_s'] = med('wall_total_s')
        starts = [r['startup_s'] for r in runs if r.get('startup_s') is not None]
        row['startup_s'] = statistics.median(starts) if starts else None
        row['memory'] = max((r['memory'] for r in runs),
                            key=lambda m: m['node_max_mb'] or 0.0)
    else:                                # one process: its own peak, shared by the nodes
        row['peak_rss_mb'] = max(r['peak_rss_mb'] for r in runs)
        if mode == 'in_process_rclpy':
            row['peak_rss_mb_per_node'] = row['peak_rss_mb'] / runs[0]['nodes']
    return row


def measure_sweep(args: Any, domain: int, work: Path,
                  say: Callable[[str], None]) -> list[dict[str, Any]]:
    rows = []
    for n, edges, path in sweep_scenarios(args.n, topology=args.topology, shape=args.shape,
                                          duration_s=args.graph_duration, rate_hz=args.rate,
                                          seed=args.seed, where=work):
        scenario = load_scenario(path)
        for mode in args.modes:
            runs = []
            try:
                for rep in range(args.sweep_repeat):
                    say(f'N = {n} ({edges} edges), {mode}, repetition {rep + 1}/'
                         f'{args.sweep_repeat}')
                    if MODE_FAMILY[mode] == 'multi_process':
                        runs.append(graph_run(
                            path, None, domain, mem_interval=args.mem_interval,
                            timeout_s=args.timeout, process_per=PROCESS_PER[mode],
                            log_root=args.log_dir))
                        if 'in_process' in args.modes:
                            runs[-1]['core_beside_steps_per_s'] = steps_per_s(
                                worker('core', path, domain))
                    else:
                        runs.append(worker('core' if mode == 'in_process' else 'rclpy',
                                            path, domain))
                rows.append(graph_row(n, edges, mode, scenario, runs, scenario.name))
            except (RuntimeError, subprocess.TimeoutExpired) as err:
                say(f'N = {n}, {mode} failed: {err}')
                rows.append({'n': n, 'mode': mode, 'scenario': scenario.name, 'edges': edges,
                             'steps_per_s': None, 'real_time_factor': None,
                             'error': str(err)[:ERROR_CHARS]})
    return rows
