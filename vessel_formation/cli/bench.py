"""``ros2 run vessel_formation bench``: node-graph throughput beside its DDS limits.

Measured side by side in one run, on this machine:

1. the DDS round-trip rate between two processes (Odometry ping-pong), which a lock-step step
   cannot beat (a step needs at least sim -> controller -> sim);
2. the CPU cost per delivered message of a bare rclpy publisher/subscriber pair in two
   processes, driven by the same spin loop the nodes use;
3. the paper scenario through ``scripts/run_formation.sh`` (every node its own process,
   lock-step, recording on): simulated steps per wall second over the run phase, the real-time
   factor, message deliveries per step and CPU time per delivery (all node processes' CPU
   divided by the deliveries).

Prints a table and, with ``--json``, one JSON object. A benchmark, not a test: quote medians.
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from vessel_formation.cli.common import run_main
from vessel_formation.cli.paper_table import default_scenario

#: the checkout (scripts/run_formation.sh lives there); env.sh exports it
ROOT = Path(os.environ.get('VESSEL_FORMATION_ROOT') or Path(__file__).resolve().parents[2])


def _env(domain: int) -> dict[str, str]:
    return dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')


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

    from vessel_formation.nodes.base import DATA_QOS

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

    node.create_subscription(Odometry, '/bench/ping', on_msg, DATA_QOS, raw=lean)
    spin = _drive(node, lean)
    end = time.monotonic() + 120.0
    while got[0] < count and time.monotonic() < end:
        spin(0.1)
    cpu = time.process_time() - cpu0[0]
    if role == 'sink':
        print(json.dumps({'received': got[0], 'cpu_s': cpu}), flush=True)
    pub.wait_for_all_acked()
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
        time.sleep(0.5)                    # let the peer match our writer too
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

def deliveries_per_step(scenario: Any, *, recording: bool) -> int:
    """Messages delivered per lock-step step: every stream times its subscribers."""
    from vessel_formation.lockstep import expected_subscribers, scenario_engines

    keys = [e.output_key() for e in scenario_engines(scenario)]
    return sum(expected_subscribers(scenario, k, recording=recording) for k in keys)


def _graph_run(scenario_file: Path, duration: float, domain: int) -> dict[str, Any]:
    from vessel_formation.bag import read_run_bag
    from vessel_formation.scenario import load_scenario

    scenario = load_scenario(scenario_file).with_overrides(duration_s=duration)
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / 'bench'
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        t0 = time.perf_counter()
        proc = subprocess.run(['bash', str(ROOT / 'scripts' / 'run_formation.sh'),
                               str(scenario_file), '--duration', str(duration), '--out',
                               str(out)], env=_env(domain), capture_output=True, text=True,
                              timeout=3600)
        wall = time.perf_counter() - t0
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        if proc.returncode != 0:
            raise RuntimeError(f'run_formation.sh failed:\n{proc.stderr[-3000:]}')
        run = read_run_bag(out)
        meta = (out / 'metadata.yaml').read_text()
    import yaml
    custom = yaml.safe_load(meta)['rosbag2_bagfile_information'].get('custom_data') or {}
    first = int(custom.get('vessel_formation.wall_first_ns', 0))
    last = int(custom.get('vessel_formation.wall_last_ns', 0))
    steps = scenario.n_steps
    run_phase = (last - first) / 1e9 if last > first else wall
    per_step = deliveries_per_step(scenario, recording=True)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return {'steps': steps, 'wall_total_s': wall, 'wall_run_s': run_phase,
            'steps_per_s': steps / run_phase,
            'real_time_factor': scenario.duration_s / run_phase,
            'deliveries_per_step': per_step,
            'cpu_us_per_delivery': 1e6 * cpu / (per_step * steps),
            'cpu_s_all_processes': cpu,
            'samples_recorded': {v: int(t.stamp_ns.size) for v, t in run.tracks.items()}}


def _main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(prog='ros2 run vessel_formation bench',
                                description=__doc__.splitlines()[0])
    p.add_argument('--scenario', type=Path, default=default_scenario(),
                   help='scenario file (default: the paper scenario)')
    p.add_argument('--duration', type=float, default=60.0, help='simulated time [s]')
    p.add_argument('--repeat', type=int, default=3, help='repetitions (medians are quoted)')
    p.add_argument('--pairs', type=int, default=2000, help='messages per pair measurement')
    p.add_argument('--json', action='store_true')
    p.add_argument('--peer', choices=('pong', 'sink'), help=argparse.SUPPRESS)
    p.add_argument('--count', type=int, default=0, help=argparse.SUPPRESS)
    p.add_argument('--lean', action='store_true', help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.peer:
        return _peer(args.peer, args.count, args.lean)
    import domain_coordinator

    rows: dict[str, list[float]] = {}
    graph_runs = []
    with domain_coordinator.domain_id() as domain:
        for rep in range(args.repeat):
            print(f'bench: repetition {rep + 1}/{args.repeat}', file=sys.stderr)
            for lean, tag in ((False, 'stock'), (True, 'lean')):
                rt = _pair('pong', args.pairs, domain, lean)
                rows.setdefault(f'{tag}_round_trips_per_s', []).append(rt['round_trips_per_s'])
                sink = _pair('sink', args.pairs, domain, lean)
                rows.setdefault(f'{tag}_cpu_us_per_delivery', []).append(
                    sink['cpu_us_per_delivery'])
            g = _graph_run(args.scenario, args.duration, domain)
            graph_runs.append(g)
            for key in ('steps_per_s', 'real_time_factor', 'cpu_us_per_delivery',
                        'wall_total_s'):
                rows.setdefault(f'graph_{key}', []).append(g[key])
    med = {k: statistics.median(v) for k, v in rows.items()}
    g0 = graph_runs[0]
    result = {
        'machine': {'cpus': os.cpu_count(), 'python': sys.version.split()[0]},
        'scenario': str(args.scenario), 'duration_s': args.duration, 'repeat': args.repeat,
        'dds_round_trips_per_s': med['lean_round_trips_per_s'],
        'dds_round_trips_per_s_stock': med['stock_round_trips_per_s'],
        'pair_cpu_us_per_delivery': {'stock': med['stock_cpu_us_per_delivery'],
                                     'lean': med['lean_cpu_us_per_delivery']},
        'node_graph': [{'n': len(g0['samples_recorded']), 'mode': 'multi_process',
                        'steps_per_s': med['graph_steps_per_s'],
                        'real_time_factor': med['graph_real_time_factor'],
                        'deliveries_per_step': g0['deliveries_per_step'],
                        'cpu_us_per_delivery': med['graph_cpu_us_per_delivery'],
                        'wall_total_s': med['graph_wall_total_s'], 'recording': True}],
        'runs': rows,
    }
    lines = [f"{'quantity':<56}{'median':>10}   runs"]

    def row(label: str, key: str, fmt: str) -> None:
        lines.append(f'{label:<56}{format(med[key], fmt):>10}   '
                     + ', '.join(format(x, fmt) for x in rows[key]))

    row('DDS round trips/s, 2 processes, lean loop + raw', 'lean_round_trips_per_s', '.0f')
    row('DDS round trips/s, 2 processes, stock rclpy', 'stock_round_trips_per_s', '.0f')
    row('bare pub/sub pair, 1 kHz: CPU us/delivery, lean', 'lean_cpu_us_per_delivery', '.1f')
    row('bare pub/sub pair, 1 kHz: CPU us/delivery, stock', 'stock_cpu_us_per_delivery', '.1f')
    row('node graph: simulated steps / wall s (run phase)', 'graph_steps_per_s', '.0f')
    row('node graph: real-time factor', 'graph_real_time_factor', '.2f')
    lines.append(f"{'node graph: deliveries per step':<56}{g0['deliveries_per_step']:>10d}")
    row('node graph: CPU us per delivery (all processes)', 'graph_cpu_us_per_delivery', '.1f')
    row('node graph: wall s incl. start-up and shutdown', 'graph_wall_total_s', '.1f')
    print('\n'.join(lines), file=sys.stderr if args.json else sys.stdout)
    if args.json:
        print(json.dumps(result))
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    return run_main(_main, argv)


if __name__ == '__main__':
    sys.exit(main())
