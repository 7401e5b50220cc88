"""Throughput of offline re-estimation, beside the time to merely read and decode the bag.

    python benchmarks/reestimate_bench.py [--bag DIR] [--duration 300] [--repeat 3] [--json]

Uses (and on first use writes, with ``simulate``) a bag of the paper scenario: 3 vessels at
100 Hz for ``--duration`` seconds. In one run it times, median of ``--repeat``:

* ``read (rosbags)``: rosbags' reader and deserializer over the topics re-estimation needs
  (odometry, control wrench, truth): the reference implementation;
* ``read``: :func:`vessel_formation.bag.read_run_bag` on the same topics (the fast path);
* per observer (tsmo, ftdo): ``estimate`` (the observers over the decoded arrays), ``write``
  (the output bag), ``report`` (reading the output back for the metrics), and ``reestimate``:
  the whole command, in process, end to end; ``estimate`` and ``reestimate`` also with one
  worker process per vessel (``--jobs``, up to the number of CPUs).

Messages/s count the input messages the step consumes (3 per vessel and sample); the
real-time factor is simulated seconds per wall second. Not a test: numbers depend on the
machine. Needs the project environment (``source scripts/env.sh``).
"""
from __future__ import annotations

import argparse
import contextlib
import io
import json
import os
import shutil
import statistics
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from vessel_formation import bag as bagmod
from vessel_formation.analysis import run_report
from vessel_formation.bag import read_run_bag, write_run_bag
from vessel_formation.cli import reestimate, simulate
from vessel_formation.reestimation import plan_reestimation, reestimate_run

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / 'config' / 'paper_formation.yaml'
READ_ROLES = ('odom', 'control_wrench', 'disturbance_true')
OBSERVERS = ('tsmo', 'ftdo')


def median_time(fn: Callable[[], Any], repeat: int) -> tuple[float, Any]:
    times, result = [], None
    for _ in range(repeat):
        t0 = time.perf_counter()
        result = fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), result


def rosbags_read(path: Path) -> int:
    """Read and deserialize the re-estimation topics with rosbags alone (the reference)."""
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_JAZZY)
    n = 0
    with Reader(path) as reader:
        conns = [c for c in reader.connections if c.topic.rsplit('/', 1)[-1] in READ_ROLES]
        for conn, _, raw in reader.messages(connections=conns):
            ts.deserialize_cdr(raw, conn.msgtype)
            n += 1
    return n


def ensure_bag(path: Path, duration: float) -> Path:
    if not (path / 'metadata.yaml').is_file():
        print(f'writing the benchmark bag {path} ({duration:g} s, 3 vessels, 100 Hz) ...',
              file=sys.stderr)
        code = simulate.main([str(PAPER), '--duration', str(duration), '--out', str(path),
                              '--force', '--quiet'])
        if code:
            raise SystemExit(code)
    return path


def bench(path: Path, repeat: int, work: Path) -> dict[str, Any]:
    run = read_run_bag(path, roles=READ_ROLES)
    samples = sum(t.stamp_ns.size for t in run.tracks.values())
    span_s = max((t.stamp_ns[-1] - t.stamp_ns[0]) / 1e9 for t in run.tracks.values())
    inputs = 3 * samples                               # odom, wrench, truth per sample
    rows: list[dict[str, Any]] = []

    def row(step: str, observer: str | None, seconds: float, messages: int,
            jobs: int = 1) -> None:
        rows.append({'step': step, 'observer': observer, 'jobs': jobs, 'seconds': seconds,
                     'messages': messages, 'messages_per_s': messages / seconds,
                     'realtime_factor': span_s / seconds})

    t, n = median_time(lambda: rosbags_read(path), repeat)
    row('read (rosbags)', None, t, n)
    t, _ = median_time(lambda: read_run_bag(path, roles=READ_ROLES), repeat)
    row('read', None, t, inputs)
    cpus = os.cpu_count() or 1
    jobs_list = [1] + ([min(cpus, len(run.tracks))] if cpus > 1 and len(run.tracks) > 1 else [])
    for method in OBSERVERS:
        plan = plan_reestimation(run, method=method)
        tracks: Any = None
        for jobs in jobs_list:
            def estimate(plan: Any = plan, jobs: int = jobs) -> Any:
                return reestimate_run(run, plan, jobs=jobs)
            t, tracks = median_time(estimate, repeat)
            row('estimate', method, t, inputs, jobs)
        out = work / f'out_{method}'

        def write(out: Path = out, tracks: Any = tracks, plan: Any = plan) -> Path:
            return write_run_bag(out, tracks, scenario_yaml=plan.scenario_yaml, force=True)
        t, _ = median_time(write, repeat)
        row('write', method, t, 4 * samples)
        t, _ = median_time(lambda out=out: run_report(read_run_bag(out)), repeat)
        row('report', method, t, 4 * samples)
        cli_out = work / f'cli_{method}'
        for jobs in jobs_list:
            def command(method: str = method, cli_out: Path = cli_out, jobs: int = jobs) -> int:
                with contextlib.redirect_stdout(io.StringIO()):   # the metrics JSON
                    return reestimate.main([str(path), '--observer', method, '--out',
                                            str(cli_out), '--force', '--quiet', '--json',
                                            '--jobs', str(jobs)])
            t, code = median_time(command, repeat)
            assert code == 0
            row('reestimate', method, t, inputs, jobs)
    return {'bag': str(path), 'vessels': len(run.tracks), 'samples': samples,
            'span_s': span_s, 'repeat': repeat, 'fast_read_path': _fast_path_used(path),
            'rows': rows}


def _fast_path_used(path: Path) -> bool:
    used = []
    real = bagmod._scan_payloads

    def spy(*args: Any) -> Any:
        result = real(*args)
        used.append(result is not None)
        return result
    bagmod._scan_payloads = spy
    try:
        read_run_bag(path, roles=READ_ROLES)
    finally:
        bagmod._scan_payloads = real
    return all(used) and bool(used)


def table(result: dict[str, Any]) -> str:
    lines = [f"bag {result['bag']}: {result['vessels']} vessels, {result['samples']} samples, "
             f"{result['span_s']:.0f} s; median of {result['repeat']}",
             f"{'step':<16}{'observer':<10}{'jobs':>5}{'seconds':>9}{'messages':>11}"
             f"{'msgs/s':>11}{'x real time':>13}"]
    for r in result['rows']:
        lines.append(f"{r['step']:<16}{r['observer'] or '-':<10}{r['jobs']:>5}"
                     f"{r['seconds']:>9.3f}"
                     f"{r['messages']:>11}{r['messages_per_s']:>11.0f}"
                     f"{r['realtime_factor']:>13.1f}")
    return '\n'.join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument('--bag', type=Path,
                   default=Path(tempfile.gettempdir()) / 'vessel_formation_bench' / 'paper_300s',
                   help='benchmark bag (written with simulate if missing)')
    p.add_argument('--duration', type=float, default=300.0, help='of a new bag [s]')
    p.add_argument('--repeat', type=int, default=3, help='runs per step (median)')
    p.add_argument('--json', action='store_true', help='print one JSON object')
    args = p.parse_args(argv)
    path = ensure_bag(args.bag, args.duration)
    work = Path(tempfile.mkdtemp(prefix='reestimate_bench.'))
    try:
        result = bench(path, args.repeat, work)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    if args.json:
        print(json.dumps(result))
    else:
        print(table(result))
    return 0


if __name__ == '__main__':
    sys.exit(main())
