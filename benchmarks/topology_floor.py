"""The transport floor of a lock-step node graph: its topology run with no work in the nodes.

    python benchmarks/topology_floor.py [--scenario config/paper_formation.yaml]
        [--duration 20] [--repeat 3] [--pairs 2000] [--skip-graph] [--domain ID] [--json]

One process per node, as ``run_formation.sh`` starts them, but every node is a *forwarder*:
the same topics, message types, sizes, QoS, subscriptions (the recorder's included, as a
sink) and lock-step dependencies (each role engine's own ``needed(k)``: step k is published
once every input it needs has arrived), driven by the nodes' own wait-set loop
(``nodes.runner.LeanLoop``, raw CDR bytes, the same batching of the nodes off the critical
path), and the shipped Fast DDS profile. What it leaves out is everything a node does with
a message: no decoding, checks, inbox, engine step (vessel, observer, controller), encoding
of new values, and no bag written. So its steps per second bound what any implementation of
the node code can reach with this transport and this graph (an estimate from above: the
floor's nodes wake up as often as the real ones or less).

Each repetition measures, side by side and in this order, DDS round trips per second of the
bare lean pair (``bench``'s probe), the floor, and the real graph (``bench``'s paper run:
``run_formation.sh``, recording on), and prints the medians and the ratios that issue 10
item 3 asks about: steps/s over round trips/s for the floor and for the graph (target 0.15),
and the graph over its floor. Not a test: the numbers depend on the machine and its load.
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
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
DEFAULT_SCENARIO = ROOT / 'config' / 'paper_formation.yaml'
#: how long a forwarder waits for its endpoints to match, and the whole run [s, wall]
MATCH_TIMEOUT_S = 300.0


def _node(scenario_file: Path, duration_s: float, index: int) -> int:
    """Child: forwarder ``index`` of the scenario's engines (-1: the recorder's sink).

    Prints ``matched`` once its own publishers and subscriptions are matched, waits for
    ``go`` on stdin, runs, and prints one JSON line (the sink: first/last wall time)."""
    import rclpy
    from geometry_msgs.msg import WrenchStamped
    from nav_msgs.msg import Odometry
    from rclpy.duration import Duration
    from rclpy.node import Node
    from rosgraph_msgs.msg import Clock as ClockMsg

    from vessel_formation import dds_profile
    from vessel_formation.lockstep import expected_subscribers, scenario_engines
    from vessel_formation.nodes.base import BATCH_MS, DATA_QOS, off_critical_path, qos_profile
    from vessel_formation.nodes.recorder import scenario_keys
    from vessel_formation.nodes.runner import LeanLoop, teardown_guard
    from vessel_formation.scenario import load_scenario
    from vessel_formation.wire.cdr import OdometryCodec, WrenchCodec, encode_clock, stamp_ns
    from vessel_formation.wire.names import CLOCK_TOPIC, ODOM, WORLD_FRAME, base_frame
    from vessel_formation.wire.qos import CLOCK

    dds_profile.apply()
    scenario = load_scenario(scenario_file).with_overrides(duration_s=duration_s)
    engines = scenario_engines(scenario)
    n_steps = scenario.n_steps
    period = scenario.period_ns
    msg_type = {True: Odometry, False: WrenchStamped}
    rclpy.init()

    class Forwarder(Node):
        """A node that publishes step k of its streams once its inputs for k are in."""

        def __init__(self) -> None:
            sink = index < 0
            engine = None if sink else engines[index]
            super().__init__('floor_sink' if sink else f'floor_{engine.role}',
                             namespace='/' if sink else f'/{engine.vessel}')
            self.engine = engine
            inputs = scenario_keys(scenario) if sink else list(engine.inboxes)
            self.newest: dict[Any, int] = dict.fromkeys(inputs, -1)
            self.count = 0
            self.expected = len(inputs) * (n_steps + 1)
            self.first_ns: int | None = None
            self.last_ns: int | None = None
            for key in inputs:
                self.create_subscription(msg_type[key.role == ODOM], key.topic,
                                         self._on(key), DATA_QOS, raw=True)
            self.pubs: list[tuple[Any, Any, int]] = []
            for key in ([] if sink else engine.output_keys()):
                vessel = key.vessel
                encode = (OdometryCodec(WORLD_FRAME, base_frame(vessel)).encode
                          if key.role == ODOM else WrenchCodec(base_frame(vessel)).encode)
                zeros = (0.0,) * (7 if key.role == ODOM else 3)
                pub = self.create_publisher(msg_type[key.role == ODOM], key.topic, DATA_QOS)
                self.pubs.append((pub, lambda s, e=encode, z=zeros: e(s, *z),
                                  expected_subscribers(scenario, key, recording=True)))
            clock = (not sink and engine.role == 'vessel_sim'
                     and engine.vessel == next(iter(scenario.vessels)))
            self.clock_pub = (self.create_publisher(ClockMsg, CLOCK_TOPIC, qos_profile(CLOCK))
                              if clock else None)
            # the nodes' own rule: a node off the critical path and the recorder take their
            # inputs in batches
            self.batch_s = (BATCH_MS / 1000.0 if sink or off_critical_path(scenario, engine)
                            else 0.0)
            self.k = 0
            self.finished = False

        def _on(self, key: Any) -> Any:
            def on_message(data: bytes) -> None:
                self.newest[key] = stamp_ns(data)
                self.count += 1
                if index < 0:
                    self.last_ns = time.time_ns()
                    if self.first_ns is None:
                        self.first_ns = self.last_ns
                    self.finished = self.count >= self.expected
                else:
                    self.advance()
            return on_message

        def matched(self) -> bool:
            return (all(s.get_publisher_count() >= 1 for s in self.subscriptions)
                    and all(p.get_subscription_count() >= want for p, _, want in self.pubs))

        def advance(self) -> None:
            newest = self.newest
            while self.k <= n_steps and all(
                    newest[key] >= stamp for key, stamp in self.engine.needed(self.k)):
                stamp = self.k * period
                for pub, encode, _ in self.pubs:
                    pub.publish(encode(stamp))
                if self.clock_pub is not None:
                    self.clock_pub.publish(encode_clock(stamp))
                self.k += 1
            self.finished = self.k > n_steps

        def poll(self) -> float:
            return 0.1

    node = Forwarder()
    loop = LeanLoop(node)
    deadline = time.monotonic() + MATCH_TIMEOUT_S
    while not node.matched():
        if time.monotonic() > deadline:
            print(f'floor node {index}: endpoints not matched', file=sys.stderr)
            return 1
        loop.spin_once(0.05)
    print('matched', flush=True)
    if sys.stdin.readline().strip() != 'go':
        return 1
    cpu0 = time.process_time()
    if index >= 0:
        node.advance()
    loop.run()
    cpu = time.process_time() - cpu0
    for pub, _, _ in node.pubs:
        pub.wait_for_all_acked(Duration(seconds=30.0))
    print(json.dumps({'index': index, 'cpu_s': cpu, 'first_ns': node.first_ns,
                      'last_ns': node.last_ns, 'count': node.count}), flush=True)
    teardown_guard(0)
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


def floor_run(scenario_file: Path, duration_s: float, domain: int) -> dict[str, Any]:
    """One run of the floor graph: every forwarder and the sink as processes of their own."""
    from vessel_formation.cli.bench.graph import deliveries_per_step, env
    from vessel_formation.lockstep import scenario_engines
    from vessel_formation.scenario import load_scenario

    scenario = load_scenario(scenario_file).with_overrides(duration_s=duration_s)
    count = len(scenario_engines(scenario))
    run_env = env(domain)
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    procs = [subprocess.Popen([sys.executable, __file__, '--node', str(i), '--scenario',
                               str(scenario_file), '--duration', repr(duration_s)],
                              env=run_env, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                              text=True) for i in [-1, *range(count)]]
    try:
        for p in procs:
            assert p.stdout is not None and p.stdin is not None
            if p.stdout.readline().strip() != 'matched':
                raise RuntimeError(f'floor node ended before matching (exit {p.wait()})')
        for p in procs:                    # every endpoint matched on both sides: start
            assert p.stdin is not None
            p.stdin.write('go\n')
            p.stdin.flush()
        outs = [json.loads(p.communicate(timeout=MATCH_TIMEOUT_S)[0].strip().splitlines()[-1])
                for p in procs]
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.wait()
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    sink = outs[0]
    run_s = (sink['last_ns'] - sink['first_ns']) / 1e9
    per_step = deliveries_per_step(scenario, recording=True)
    run_cpu = sum(o['cpu_s'] for o in outs)
    all_cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return {'steps_per_s': scenario.n_steps / run_s, 'deliveries_per_step': per_step,
            'cpu_us_per_delivery': 1e6 * run_cpu / (per_step * scenario.n_steps),
            'cpu_s_all_processes': all_cpu, 'messages_recorded': sink['count']}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    p.add_argument('--scenario', type=Path, default=DEFAULT_SCENARIO)
    p.add_argument('--duration', type=float, default=20.0, help='simulated s of each run')
    p.add_argument('--repeat', type=int, default=3)
    p.add_argument('--pairs', type=int, default=2000, help='round trips per pair measurement')
    p.add_argument('--skip-graph', action='store_true', help='no real-graph runs')
    p.add_argument('--domain', type=int, default=None, metavar='ID',
                   help='ROS domain id of every run (default: a free one, reserved)')
    p.add_argument('--json', action='store_true', help='print one JSON object on stdout')
    p.add_argument('--node', type=int, default=None, help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.node is not None:
        return _node(args.scenario, args.duration, args.node)

    from vessel_formation.cli.bench import _domain, _pair
    from vessel_formation.cli.bench.graph import graph_run

    runs: dict[str, list[float]] = {'round_trips_per_s': [], 'floor_steps_per_s': [],
                                    'floor_cpu_us_per_delivery': [], 'graph_steps_per_s': []}
    load = [os.getloadavg()[0]]
    with _domain(args.domain) as domain, tempfile.TemporaryDirectory():
        for i in range(args.repeat):
            runs['round_trips_per_s'].append(
                _pair('pong', args.pairs, domain, True)['round_trips_per_s'])
            f = floor_run(args.scenario, args.duration, domain)
            runs['floor_steps_per_s'].append(f['steps_per_s'])
            runs['floor_cpu_us_per_delivery'].append(f['cpu_us_per_delivery'])
            if not args.skip_graph:
                g = graph_run(args.scenario, args.duration, domain)
                runs['graph_steps_per_s'].append(g['steps_per_s'])
            print(f'run {i + 1}/{args.repeat}: ' + ', '.join(
                f'{k} {v[-1]:.1f}' for k, v in runs.items() if v), file=sys.stderr)
    load.append(os.getloadavg()[0])
    med = {k: statistics.median(v) for k, v in runs.items() if v}
    rt = med['round_trips_per_s']
    ratios = {'floor_vs_round_trips': med['floor_steps_per_s'] / rt}
    if 'graph_steps_per_s' in med:
        ratios['graph_vs_round_trips'] = med['graph_steps_per_s'] / rt
        ratios['graph_vs_floor'] = med['graph_steps_per_s'] / med['floor_steps_per_s']
    result = {'scenario': str(args.scenario), 'duration_s': args.duration,
              'deliveries_per_step': f['deliveries_per_step'],
              'messages_recorded': f['messages_recorded'], 'runs': runs, 'median': med,
              'ratios': ratios, 'loadavg_start_end': load}
    if args.json:
        print(json.dumps(result, indent=1))
    else:
        for k, v in runs.items():
            if v:
                print(f'{k:<32} {med[k]:>9.1f}   ' + ', '.join(f'{x:.1f}' for x in v))
        for k, v in ratios.items():
            print(f'{k:<32} {v:>9.3f}')
        print(f'load average start/end {load[0]:.1f} / {load[1]:.1f}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
