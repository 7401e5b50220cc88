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
   :mod:`vessel_formation.generators`), each N in up to three modes (``--modes``):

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

   In the JSON each row's ``mode`` is ``in_process`` or ``multi_process`` and its
   ``variant`` says which (``core``, ``rclpy_one_process``, ``process_per_node``,
   ``process_per_vessel``);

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
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

from vessel_formation import dds_profile
from vessel_formation.cli.common import run_main
from vessel_formation.cli.paper_table import default_scenario
from vessel_formation.cli.runs import RUN_FORMATION, graph_env
from vessel_formation.errors import ConfigError


def _env(domain: int) -> dict[str, str]:
    """A run's environment: its domain, discovery as the run scripts set it up."""
    env = graph_env(domain, field='--domain')
    dds_profile.apply(env)
    return env


# ---------------------------------------------------------------------- pair processes

def _drive(node: Any, lean: bool) -> Callable[[float], None]:
    """A spin-once function: the nodes' lean wait-set loop, or rclpy's stock executor."""
    from vessel_formation.nodes.runner import LeanLoop, make_executor

    if lean:
        return LeanLoop(node).spin_once
    executor = make_executor(node.context)
    executor.add_node(node)
    return lambda timeout: executor.spin_once(timeout_sec=timeout)


def _peer(role: str, count: int, lean: bool) -> int:
    """Child process: 'pong' echoes odometry back; 'sink' counts a stream and reports CPU."""
    import rclpy
    from nav_msgs.msg import Odometry
    from rclpy.duration import Duration

    from vessel_formation.nodes.base import DATA_QOS
    from vessel_formation.nodes.runner import teardown_guard

    rclpy.init()
    node = rclpy.create_node(f'bench_{role}')
    got = [0]
    cpu0 = [0.0]
    pub = node.create_publisher(Odometry, '/bench/pong', DATA_QOS)

    def on_msg(msg: Any) -> None:
        if got[0] == 0:
            cpu0[0] = time.process_time()
        got[0] += 1
        if role == 'pong':
            pub.publish(msg)

    sub = node.create_subscription(Odometry, '/bench/ping', on_msg, DATA_QOS, raw=lean)
    spin = _drive(node, lean)
    end = time.monotonic() + 120.0
    # matched both ways on this side too: only then may the main process start sending
    while time.monotonic() < end and (sub.get_publisher_count() < 1 or (
            role == 'pong' and pub.get_subscription_count() < 1)):
        spin(0.05)
    print('ready', flush=True)
    while got[0] < count and time.monotonic() < end:
        spin(0.1)
    cpu = time.process_time() - cpu0[0]
    if role == 'sink':
        print(json.dumps({'received': got[0], 'cpu_s': cpu}), flush=True)
    pub.wait_for_all_acked(Duration(seconds=10.0))
    teardown_guard(0)                    # a Fast DDS teardown hang must not outlive the run
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


def _pair(role: str, count: int, domain: int, lean: bool) -> dict[str, Any]:
    """One ping-pong or paced-stream measurement against a peer process.

    ``lean``: raw bytes and the nodes' wait-set loop on both sides; else stock rclpy (message
    objects, SingleThreadedExecutor). The stream is paced at 1 kHz, like lock-step traffic.
    """
    import rclpy
    from nav_msgs.msg import Odometry

    from vessel_formation.nodes.base import DATA_QOS

    cmd = [sys.executable, '-m', 'vessel_formation.cli.bench', '--peer', role, '--count',
           str(count)] + (['--lean'] if lean else [])
    peer = subprocess.Popen(cmd, env=_env(domain), stdout=subprocess.PIPE, text=True)
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain)
    node = rclpy.create_node('bench_main', context=ctx)
    try:
        pub = node.create_publisher(Odometry, '/bench/ping', DATA_QOS)
        back = [0]
        sub = node.create_subscription(Odometry, '/bench/pong', lambda m: back.__setitem__(
            0, back[0] + 1), DATA_QOS, raw=lean)
        spin = _drive(node, lean)
        end = time.monotonic() + 60
        while time.monotonic() < end and (pub.get_subscription_count() < 1 or (
                role == 'pong' and sub.get_publisher_count() < 1)):
            spin(0.05)
        # DDS matching is one-sided: wait until the peer's endpoints match ours as well
        if peer.stdout is None or peer.stdout.readline().strip() != 'ready':
            raise RuntimeError(f'bench peer ({role}) ended before its endpoints matched')
        msg = Odometry()
        if role == 'pong':
            t0 = time.perf_counter()
            for k in range(count):
                msg.header.stamp.nanosec = k
                pub.publish(msg)
                while back[0] <= k and time.monotonic() < end:
                    spin(0.1)
            result = {'round_trips_per_s': count / (time.perf_counter() - t0)}
        else:
            t0 = time.perf_counter()
            for k in range(count):
                msg.header.stamp.nanosec = k
                pub.publish(msg)
                delay = t0 + (k + 1) * 1e-3 - time.perf_counter()
                if delay > 0:
                    time.sleep(delay)
            pub.wait_for_all_acked()
            out, _ = peer.communicate(timeout=120)
            sink = json.loads(out.strip().splitlines()[-1])
            result = {'cpu_us_per_delivery': 1e6 * sink['cpu_s'] / max(1, sink['received']),
                      'received': sink['received']}
        return result
    finally:
        node.destroy_node()
        ctx.try_shutdown()
        if peer.poll() is None:
            peer.wait(timeout=30)


# ---------------------------------------------------------------------- node graph

#: a per-step cost / (N + E) this many times the smallest N's is called a bend
BEND_FACTOR = 1.25
#: executables whose memory is summarised (node processes of a run)
NODE_EXECUTABLES = ('vessel_sim', 'disturbance_injector', 'observer', 'formation_controller',
                    'recorder', 'vessel_nodes')
WRAPPER = 'ros2 run (wrapper)'


def deliveries_per_step(scenario: Any, *, recording: bool) -> int:
    """Messages delivered per lock-step step: every stream times its subscribers."""
    from vessel_formation.lockstep import expected_subscribers, scenario_engines

    keys = [e.output_key() for e in scenario_engines(scenario)]
    return sum(expected_subscribers(scenario, k, recording=recording) for k in keys)


def _label(cmdline: list[str]) -> str:
    """Which executable a process of a run is: a node, the ``ros2 run`` wrapper, other."""
    for arg in cmdline:
        if '/lib/vessel_formation/' in arg:
            return Path(arg).name
    if len(cmdline) >= 2 and 'run' in cmdline[:4] and any(
            Path(a).name == 'ros2' for a in cmdline[:3]):
        return WRAPPER
    return Path(cmdline[0]).name if cmdline else '?'


class ProcessMemory:
    """Peak memory of a process tree, sampled from /proc (Linux).

    ``peak_kb[pid]``: the last VmHWM (kB) read for each descendant of ``root``; ``labels``:
    its executable (:func:`_label`); ``pss_peak_kb``: the largest sum of PSS over one sample.
    """

    def __init__(self, root: int) -> None:
        self.root = root
        self.peak_kb: dict[int, int] = {}
        self.labels: dict[int, str] = {}
        self.pss_peak_kb = 0

    @staticmethod
    def _read(path: str) -> str:
        try:
            with open(path, 'rb') as fh:
                return fh.read().decode(errors='replace')
        except OSError:
            return ''

    def _descendants(self) -> list[int]:
        children: dict[int, list[int]] = {}
        for entry in os.listdir('/proc'):
            if not entry.isdigit():
                continue
            stat = self._read(f'/proc/{entry}/stat')
            if not stat:
                continue
            ppid = int(stat.rsplit(')', 1)[1].split()[1])    # comm may contain spaces
            children.setdefault(ppid, []).append(int(entry))
        out, stack = [], [self.root]
        while stack:
            pid = stack.pop()
            out.append(pid)
            stack.extend(children.get(pid, []))
        return out

    def sample(self) -> None:
        pss = 0
        for pid in self._descendants():
            status = self._read(f'/proc/{pid}/status')
            hwm = [ln for ln in status.splitlines() if ln.startswith('VmHWM:')]
            if not hwm:
                continue
            self.peak_kb[pid] = int(hwm[0].split()[1])
            if pid not in self.labels:
                self.labels[pid] = _label(self._read(f'/proc/{pid}/cmdline').split('\0')[:-1])
            for ln in self._read(f'/proc/{pid}/smaps_rollup').splitlines():
                if ln.startswith('Pss:'):
                    pss += int(ln.split()[1])
        self.pss_peak_kb = max(self.pss_peak_kb, pss)

    def summary(self) -> dict[str, Any]:
        """Per executable: processes, median and max peak [MB]; plus the run's PSS peak."""
        by: dict[str, list[float]] = {}
        for pid, kb in self.peak_kb.items():
            by.setdefault(self.labels.get(pid, '?'), []).append(kb / 1024)
        per = {exe: {'processes': len(v), 'median_mb': statistics.median(v), 'max_mb': max(v)}
               for exe, v in sorted(by.items()) if exe in NODE_EXECUTABLES + (WRAPPER,)}
        nodes = [mb for exe in NODE_EXECUTABLES for mb in by.get(exe, [])]
        return {'per_executable': per,
                'node_median_mb': statistics.median(nodes) if nodes else None,
                'node_max_mb': max(nodes) if nodes else None,
                'pss_total_peak_mb': self.pss_peak_kb / 1024}


def _bag_wall_phase(bag: Path) -> float | None:
    """Wall seconds from the first to the last recorded message (the recorder notes them)."""
    import yaml

    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())
    custom = meta['rosbag2_bagfile_information'].get('custom_data') or {}
    first = int(custom.get('vessel_formation.wall_first_ns', 0))
    last = int(custom.get('vessel_formation.wall_last_ns', 0))
    return (last - first) / 1e9 if last > first else None


def _bag_wall_first_ns(bag: Path) -> int | None:
    """Wall time [ns since the epoch] of the first recorded message (the recorder notes it)."""
    import yaml

    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())
    custom = meta['rosbag2_bagfile_information'].get('custom_data') or {}
    first = int(custom.get('vessel_formation.wall_first_ns', 0))
    return first or None


def _graph_run(scenario_file: Path, duration: float | None, domain: int, *,
               mem_interval: float = 1.0, timeout_s: float = 10.0,
               process_per: str = 'node') -> dict[str, Any]:
    """One run of ``scripts/run_formation.sh`` (multi-process, recording on), measured."""
    from vessel_formation.bag import read_run_bag
    from vessel_formation.scenario import load_scenario

    scenario = load_scenario(scenario_file).with_overrides(duration_s=duration)
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / 'bench'
        cmd = ['bash', str(RUN_FORMATION), str(scenario_file),
               '--duration', repr(scenario.duration_s), '--out', str(out),
               '--timeout', repr(timeout_s), '--process-per', process_per,
               '--startup-timeout', repr(STARTUP_TIMEOUT_S)]
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        errlog = Path(tmp) / 'stderr.txt'
        with open(errlog, 'w') as err, open(os.devnull, 'w') as devnull:
            t0, t0_ns = time.perf_counter(), time.time_ns()
            proc = subprocess.Popen(cmd, env=_env(domain), stdout=devnull, stderr=err)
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
            raise RuntimeError(f'run_formation.sh failed (exit {proc.returncode}):\n'
                               f'{errlog.read_text()[-3000:]}')
        run = read_run_bag(out)
        run_phase = _bag_wall_phase(out) or wall
        first_ns = _bag_wall_first_ns(out)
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


def _vm_hwm_mb() -> float:
    """This process's peak resident set [MB] (VmHWM)."""
    for ln in Path('/proc/self/status').read_text().splitlines():
        if ln.startswith('VmHWM:'):
            return int(ln.split()[1]) / 1024
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def _worker_core(scenario_file: Path) -> dict[str, Any]:
    """In this process: run_scenario with every engine's step timed (mode ``in_process``)."""
    from vessel_formation import simulation
    from vessel_formation.lockstep import ENGINES
    from vessel_formation.scenario import load_scenario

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
            'peak_rss_mb': _vm_hwm_mb(), 'nodes': 4 * n}


def _worker_rclpy(scenario_file: Path) -> dict[str, Any]:
    """In this process: every rclpy node of the run + the recorder, one executor, over DDS
    (mode ``in_process_rclpy``); the run phase comes from the recorded bag, as multi-process.
    """
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter

    from vessel_formation.nodes.disturbance_injector import DisturbanceInjectorNode
    from vessel_formation.nodes.formation_controller import FormationControllerNode
    from vessel_formation.nodes.observer import ObserverNode
    from vessel_formation.nodes.recorder import RecorderNode
    from vessel_formation.nodes.vessel_sim import VesselSimNode
    from vessel_formation.scenario import load_scenario

    scenario = load_scenario(scenario_file)
    common = [Parameter('scenario_file', value=str(scenario_file.resolve())),
              Parameter('recording', value=True)]
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    nodes: list[Any] = []
    executor = SingleThreadedExecutor(context=ctx)
    with tempfile.TemporaryDirectory() as tmp:
        bag = Path(tmp) / 'bench'
        try:
            for v in scenario.vessels:
                for cls in (VesselSimNode, DisturbanceInjectorNode, ObserverNode,
                            FormationControllerNode):
                    extra = ([Parameter('publish_clock', value=True)]
                             if cls is VesselSimNode and v == scenario.graph.leader else [])
                    nodes.append(cls(context=ctx, namespace=f'/{v}',
                                     parameter_overrides=common + extra))
            nodes.append(RecorderNode(context=ctx, parameter_overrides=[
                common[0], Parameter('out', value=str(bag))]))
            for node in nodes:
                executor.add_node(node)
            cpu0, t0 = time.process_time(), time.perf_counter()
            deadline = time.monotonic() + 3600
            while not all(n.finished for n in nodes) and time.monotonic() < deadline:
                executor.spin_once(timeout_sec=0.1)
            wall, cpu = time.perf_counter() - t0, time.process_time() - cpu0
            codes = [n.exit_code for n in nodes]
        finally:
            executor.shutdown()
            for node in nodes:
                node.destroy_node()
            ctx.try_shutdown()
        if codes != [0] * len(nodes):
            raise RuntimeError(f'in-process rclpy run failed: exit codes {codes}')
        run_phase = _bag_wall_phase(bag) or wall
    return {'steps': scenario.n_steps, 'wall_total_s': wall, 'wall_run_s': run_phase,
            'cpu_s': cpu, 'peak_rss_mb': _vm_hwm_mb(), 'nodes': len(nodes)}


def _worker(kind: str, scenario_file: Path, domain: int) -> dict[str, Any]:
    """Run a one-process mode in a fresh child process (clean memory peak and rclpy state)."""
    cmd = [sys.executable, '-m', 'vessel_formation.cli.bench', '--worker', kind,
           '--scenario', str(scenario_file)]
    proc = subprocess.run(cmd, env=_env(domain), capture_output=True, text=True, timeout=7200)
    if proc.returncode != 0:
        raise RuntimeError(f'bench worker {kind} failed (exit {proc.returncode}):\n'
                           f'{proc.stderr[-3000:]}')
    return json.loads(proc.stdout.strip().splitlines()[-1])


# ---------------------------------------------------------------------- sweep and scaling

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


def _graph_row(n: int, edges: int, mode: str, scenario: Any, runs: list[dict[str, Any]],
               name: str) -> dict[str, Any]:
    """One node_graph row: medians over the repetitions of one (N, mode)."""
    def med(key: str) -> float:
        return statistics.median(r[key] for r in runs)

    steps_per_s = statistics.median(r['steps'] / r['wall_run_s'] for r in runs)
    row: dict[str, Any] = {
        'n': n, 'mode': mode, 'scenario': name, 'edges': edges, 'steps': runs[0]['steps'],
        'rate_hz': scenario.rate_hz, 'steps_per_s': steps_per_s,
        'real_time_factor': steps_per_s / scenario.rate_hz,
        'us_per_step': 1e6 / steps_per_s,
        'us_per_step_per_n_plus_edges': 1e6 / steps_per_s / (n + edges),
        'runs_steps_per_s': [r['steps'] / r['wall_run_s'] for r in runs]}
    if mode == 'in_process':
        row['core_us_per_vessel_step'] = {
            k: statistics.median(r['core_us_per_vessel_step'][k] for r in runs)
            for k in runs[0]['core_us_per_vessel_step']}
    else:
        per_step = deliveries_per_step(scenario, recording=True)
        cpu_key = 'cpu_s_all_processes' if MODE_FAMILY[mode] == 'multi_process' else 'cpu_s'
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


def _reestimate_rate(duration_s: float, repeat: int, work: Path,
                     progress: Callable[[str], None]) -> dict[str, Any]:
    """Offline re-estimation of a paper-scenario bag with the TSMO: rates in x real time."""
    import io

    from vessel_formation.bag import read_run_bag, write_run_bag
    from vessel_formation.cli import reestimate
    from vessel_formation.reestimation import plan_reestimation, reestimate_run
    from vessel_formation.scenario import load_scenario
    from vessel_formation.simulation import run_scenario

    scenario = load_scenario(default_scenario()).with_overrides(duration_s=duration_s)
    bag = work / 'reestimate_in'
    progress(f're-estimation: writing a {duration_s:g} s bag of the paper scenario')
    write_run_bag(bag, run_scenario(scenario), scenario_yaml=scenario.to_yaml())
    roles = ('odom', 'control_wrench', 'disturbance_true')
    run = read_run_bag(bag, roles=roles)
    samples = sum(t.stamp_ns.size for t in run.tracks.values())
    span = scenario.duration_s
    messages = 3 * samples                        # odometry, wrench, truth per sample
    plan = plan_reestimation(run, method='tsmo')
    est, cmd = [], []
    for _ in range(repeat):
        t0 = time.perf_counter()
        reestimate_run(run, plan)
        est.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        with contextlib.redirect_stdout(io.StringIO()):
            code = reestimate.main([str(bag), '--observer', 'tsmo', '--out',
                                    str(work / 'reestimate_out'), '--force', '--quiet',
                                    '--json'])
        cmd.append(time.perf_counter() - t0)
        if code != 0:
            raise RuntimeError(f'reestimate failed with exit {code}')
    e, c = statistics.median(est), statistics.median(cmd)
    return {'bag_s': span, 'vessels': len(run.tracks), 'input_messages': messages,
            'observer': 'tsmo', 'estimate_s': e, 'estimate_x_real_time': span / e,
            'estimate_messages_per_s': messages / e, 'command_s': c,
            'command_x_real_time': span / c, 'command_messages_per_s': messages / c,
            'runs_command_s': cmd, 'runs_estimate_s': est}


# ---------------------------------------------------------------------- command line

MODES = ('in_process', 'in_process_rclpy', 'multi_process', 'multi_process_per_vessel')
#: JSON ``mode`` of each sweep mode (the variant is kept in ``variant``)
MODE_FAMILY = {'in_process': 'in_process', 'in_process_rclpy': 'in_process',
               'multi_process': 'multi_process', 'multi_process_per_vessel': 'multi_process'}
#: large graphs (97 processes for N = 24) take long to discover each other on 2 cores
STARTUP_TIMEOUT_S = 600.0
#: the sweep's default modes (``in_process_rclpy`` on request: slow at large N)
DEFAULT_MODES = ('in_process', 'multi_process', 'multi_process_per_vessel')
#: JSON ``variant`` of each sweep mode
VARIANT = {'in_process': 'core', 'in_process_rclpy': 'rclpy_one_process',
           'multi_process': 'process_per_node', 'multi_process_per_vessel': 'process_per_vessel'}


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
    p.add_argument('--domain', type=int, default=None, metavar='ID',
                   help='ROS domain id of every run (default: a free one, reserved)')
    p.add_argument('--skip-pairs', action='store_true', help='no DDS pair measurements')
    p.add_argument('--skip-paper', action='store_true', help='no paper-scenario run')
    p.add_argument('--json', action='store_true', help='print one JSON object on stdout')
    p.add_argument('--peer', choices=('pong', 'sink'), help=argparse.SUPPRESS)
    p.add_argument('--count', type=int, default=0, help=argparse.SUPPRESS)
    p.add_argument('--lean', action='store_true', help=argparse.SUPPRESS)
    p.add_argument('--worker', choices=('core', 'rclpy'), help=argparse.SUPPRESS)
    return p


def _say(text: str) -> None:
    print(f'bench: {text}', file=sys.stderr, flush=True)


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


def _measure_sweep(args: argparse.Namespace, domain: int, work: Path) -> list[dict[str, Any]]:
    from vessel_formation.scenario import load_scenario

    rows = []
    for n, edges, path in sweep_scenarios(args.n, topology=args.topology, shape=args.shape,
                                          duration_s=args.graph_duration, rate_hz=args.rate,
                                          seed=args.seed, where=work):
        scenario = load_scenario(path)
        for mode in args.modes:
            runs = []
            try:
                for rep in range(args.sweep_repeat):
                    _say(f'N = {n} ({edges} edges), {mode}, repetition {rep + 1}/'
                         f'{args.sweep_repeat}')
                    if MODE_FAMILY[mode] == 'multi_process':
                        runs.append(_graph_run(
                            path, None, domain, mem_interval=args.mem_interval,
                            timeout_s=args.timeout,
                            process_per='vessel' if mode.endswith('per_vessel') else 'node'))
                    else:
                        runs.append(_worker('core' if mode == 'in_process' else 'rclpy',
                                            path, domain))
                rows.append(_graph_row(n, edges, mode, scenario, runs, scenario.name))
            except (RuntimeError, subprocess.TimeoutExpired) as err:
                _say(f'N = {n}, {mode} failed: {str(err).splitlines()[0]}')
                rows.append({'n': n, 'mode': mode, 'scenario': scenario.name, 'edges': edges,
                             'steps_per_s': None, 'real_time_factor': None,
                             'error': str(err)[-2000:]})
    return rows


def ratios(result: dict[str, Any], sweep: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """The suite's ratios, each of two numbers measured in this run (None where one is
    missing): the paper graph's steps/s over the lean DDS round-trip rate; one process per
    vessel over one per node at N = 3 (steps/s); per N, the best multi-process mode's
    steps/s over the in-process core's."""
    def rate(n: int, mode: str) -> float | None:
        return next((r['steps_per_s'] for r in sweep
                     if r['n'] == n and r['mode'] == mode and r.get('steps_per_s')), None)

    paper = next((r['steps_per_s'] for r in result.get('node_graph', [])
                  if r.get('scenario') == 'paper'), None)
    rt = result.get('dds_round_trips_per_s')
    pv, pn = rate(3, 'multi_process_per_vessel'), rate(3, 'multi_process')
    graph_vs_core = {}
    for n in sorted({r['n'] for r in sweep}):
        core = rate(n, 'in_process')
        best = max((x for x in (rate(n, 'multi_process'), rate(n, 'multi_process_per_vessel'))
                    if x), default=None)
        graph_vs_core[str(n)] = best / core if best and core else None
    return {'paper_graph_vs_lean_round_trip': paper / rt if paper and rt else None,
            'per_vessel_vs_per_node_n3': pv / pn if pv and pn else None,
            'graph_vs_core': graph_vs_core}


def startup_table(sweep: Sequence[dict[str, Any]]) -> dict[str, dict[str, float | None]]:
    """Start-up time [s] (script launch to first recorded message) per variant and N."""
    out: dict[str, dict[str, float | None]] = {}
    for r in sweep:
        if MODE_FAMILY.get(r['mode']) == 'multi_process':
            out.setdefault(VARIANT[r['mode']], {})[str(r['n'])] = r.get('startup_s')
    return out


def _table(result: dict[str, Any], rows: dict[str, list[float]]) -> str:
    med = {k: statistics.median(v) for k, v in rows.items()}
    lines = [f"{'quantity':<60}{'median':>10}   runs"]

    def row(label: str, key: str, fmt: str) -> None:
        if key in med:
            lines.append(f'{label:<60}{format(med[key], fmt):>10}   '
                         + ', '.join(format(x, fmt) for x in rows[key]))

    row('DDS round trips/s, 2 processes, lean loop + raw', 'lean_round_trips_per_s', '.0f')
    row('DDS round trips/s, 2 processes, stock rclpy', 'stock_round_trips_per_s', '.0f')
    row('bare pub/sub pair, 1 kHz: CPU us/delivery, lean', 'lean_cpu_us_per_delivery', '.1f')
    row('bare pub/sub pair, 1 kHz: CPU us/delivery, stock', 'stock_cpu_us_per_delivery',
        '.1f')
    row('paper scenario, node graph: simulated steps / wall s', 'graph_steps_per_s', '.0f')
    row('paper scenario, node graph: real-time factor', 'graph_real_time_factor', '.2f')
    if 'paper' in result:
        lines.append(f"{'paper scenario, node graph: deliveries per step':<60}"
                     f"{result['paper']['deliveries_per_step']:>10d}")
    row('paper scenario, node graph: CPU us per delivery', 'graph_cpu_us_per_delivery', '.1f')
    row('paper scenario, node graph: wall s incl. start-up', 'graph_wall_total_s', '.1f')
    sweep = [r for r in result['node_graph'] if r.get('scenario') != 'paper']
    if sweep:
        lines += ['', f"N-vessel sweep ({result['sweep']['topology']} graph, "
                  f"{result['sweep']['shape']}, {result['sweep']['rate_hz']:g} Hz, "
                  f"{result['sweep']['duration_s']:g} s simulated, lock-step)",
                  f"{'N':>3} {'edges':>5}  {'mode':<25}{'steps/s':>9}{'x real':>8}"
                  f"{'us/step':>10}{'us/(N+E)':>10}{'deliv':>7}{'peak MB/node':>14}"]
        for r in sweep:
            if r.get('steps_per_s') is None:
                lines.append(f"{r['n']:>3} {r['edges']:>5}  {r['mode']:<25}   failed: "
                             f"{r['error'].splitlines()[0][:50]}")
                continue
            mem = (r['memory']['node_max_mb'] if 'memory' in r
                   else r.get('peak_rss_mb_per_node'))
            lines.append(f"{r['n']:>3} {r['edges']:>5}  {r['mode']:<25}"
                         f"{r['steps_per_s']:>9.0f}{r['real_time_factor']:>8.2f}"
                         f"{r['us_per_step']:>10.0f}{r['us_per_step_per_n_plus_edges']:>10.1f}"
                         f"{r.get('deliveries_per_step', '-'):>7}"
                         f"{'-' if mem is None else format(mem, '.0f'):>14}")
        for s in result['scaling'].values():
            lines.append(s['statement'])
        core = result.get('core_step_us_per_vessel')
        if core:
            lines += ['', f"core step cost per vessel, N = {core['n']} (in process, us): "
                      + ', '.join(f'{k} {v:.1f}' for k, v in core['us'].items())]
        target = result.get('target_n12_multi_process')
        if target:
            rtf = ', '.join(f'{mode} {x:.2f}x' for mode, x in target['real_time_factor'].items())
            lines.append(f"target N = 12 multi-process >= 2x real time: {rtf}: "
                         f"{'met' if target['met'] else 'NOT met'}")
    rat = result.get('ratios')
    if rat:
        def fmt(x: float | None) -> str:
            return '-' if x is None else f'{x:.3f}'
        lines += ['', 'ratios (same run): paper graph / lean round trips '
                  f"{fmt(rat['paper_graph_vs_lean_round_trip'])}; per vessel / per node at "
                  f"N = 3 {fmt(rat['per_vessel_vs_per_node_n3'])}; best graph / core: "
                  + ', '.join(f'N = {n} {fmt(x)}' for n, x in rat['graph_vs_core'].items())]
    for variant, by_n in (result.get('startup_s') or {}).items():
        lines.append(f'start-up [s], {variant}: ' + ', '.join(
            f"N = {n} {'-' if x is None else format(x, '.1f')}" for n, x in by_n.items()))
    mem = result.get('peak_memory_per_node_mb')
    if mem:
        lines += ['', 'peak memory per node process (VmHWM, MB, max over the multi-process '
                  'runs): ' + ', '.join(f'{k} {v:.0f}' for k, v in mem.items())]
    re_ = result.get('reestimate')
    if re_:
        lines += ['', f"offline re-estimation, {re_['bag_s']:g} s bag x {re_['vessels']} "
                  f"vessels, tsmo: observer pass {re_['estimate_x_real_time']:.0f}x real time "
                  f"({re_['estimate_messages_per_s']:.0f} msgs/s); whole reestimate command "
                  f"{re_['command_x_real_time']:.0f}x ({re_['command_messages_per_s']:.0f} "
                  'msgs/s)']
    return '\n'.join(lines)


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
    if args.peer:
        return _peer(args.peer, args.count, args.lean)
    if args.worker:
        out = (_worker_core if args.worker == 'core' else _worker_rclpy)(args.scenario)
        print(json.dumps(out), flush=True)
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
                g = _graph_run(args.scenario, args.duration, domain,
                               mem_interval=args.mem_interval, timeout_s=args.timeout)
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
                'cpu_us_per_delivery': statistics.median(rows['graph_cpu_us_per_delivery']),
                'wall_total_s': statistics.median(rows['graph_wall_total_s']),
                'startup_s': g0['startup_s'],
                'recording': True, 'memory': g0['memory']})
        if args.modes and args.n:
            node_graph += _measure_sweep(args, domain, work)
        if args.reestimate_duration > 0:
            result['reestimate'] = _reestimate_rate(args.reestimate_duration, args.repeat,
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
    table = _table(result, rows)
    for r in node_graph:                 # the JSON schema: mode in_process | multi_process
        r['variant'] = VARIANT[r['mode']]
        r['mode'] = MODE_FAMILY[r['mode']]
    print(table, file=sys.stderr if args.json else sys.stdout)
    if args.json:
        print(json.dumps(result))
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    return run_main(_main, argv)


if __name__ == '__main__':
    sys.exit(main())
