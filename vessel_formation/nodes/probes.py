"""DDS probes of the benchmark, run as processes of their own by ``bench``
(``python -m vessel_formation.nodes.probes pair|peer|graph``; each prints one JSON line):

* ``pair --role pong|sink --count N [--lean]``: one ping-pong (round trips/s) or 1 kHz
  stream (CPU per delivery) against a ``peer`` child process;
* ``graph --scenario FILE``: every rclpy node of the run and the recorder in this one process,
  one executor, over DDS (bench mode ``in_process_rclpy``).

The DDS environment (domain, discovery) is the caller's.
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import rclpy
from nav_msgs.msg import Odometry
from rclpy.duration import Duration
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter

from vessel_formation import dds_profile
from vessel_formation.bag import recorded_wall_ns
from vessel_formation.capacity import vm_hwm_mb
from vessel_formation.nodes.base import DATA_QOS
from vessel_formation.nodes.disturbance_injector import DisturbanceInjectorNode
from vessel_formation.nodes.formation_controller import FormationControllerNode
from vessel_formation.nodes.observer import ObserverNode
from vessel_formation.nodes.recorder import RecorderNode
from vessel_formation.nodes.runner import LeanLoop, make_executor, teardown_guard
from vessel_formation.nodes.vessel_sim import VesselSimNode
from vessel_formation.scenario import load_scenario


def _drive(node: Any, lean: bool) -> Callable[[float], None]:
    """A spin-once function: the nodes' lean wait-set loop, or rclpy's stock executor."""
    if lean:
        return LeanLoop(node).spin_once
    executor = make_executor(node.context)
    executor.add_node(node)
    return lambda timeout: executor.spin_once(timeout_sec=timeout)


def _peer(role: str, count: int, lean: bool) -> int:
    """Child process: 'pong' echoes odometry back; 'sink' counts a stream and reports CPU."""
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


def _pair(role: str, count: int, lean: bool) -> dict[str, Any]:
    """One ping-pong or paced-stream measurement against a peer process.

    ``lean``: raw bytes and the nodes' wait-set loop on both sides; else stock rclpy (message
    objects, SingleThreadedExecutor). The stream is paced at 1 kHz, like lock-step traffic.
    """
    cmd = [sys.executable, '-m', 'vessel_formation.nodes.probes', 'peer', '--role', role,
           '--count', str(count)] + (['--lean'] if lean else [])
    peer = subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True)   # this process's DDS env
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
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


def _graph(scenario_file: Path) -> dict[str, Any]:
    """In this process: every rclpy node of the run + the recorder, one executor, over DDS
    (mode ``in_process_rclpy``); the run phase comes from the recorded bag, as multi-process.
    """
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
        first_ns, last_ns = recorded_wall_ns(bag)
        run_phase = (last_ns - first_ns) / 1e9 if first_ns and last_ns and last_ns > first_ns \
            else wall
    return {'steps': scenario.n_steps, 'wall_total_s': wall, 'wall_run_s': run_phase,
            'cpu_s': cpu, 'peak_rss_mb': vm_hwm_mb(), 'nodes': len(nodes)}




def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog='python -m vessel_formation.nodes.probes',
                                description='DDS probes of `ros2 run vessel_formation bench`.')
    sub = p.add_subparsers(dest='probe', required=True)
    for name in ('pair', 'peer'):
        q = sub.add_parser(name)
        q.add_argument('--role', choices=('pong', 'sink'), required=True)
        q.add_argument('--count', type=int, required=True)
        q.add_argument('--lean', action='store_true')
    sub.add_parser('graph').add_argument('--scenario', type=Path, required=True)
    args = p.parse_args(argv)
    dds_profile.apply()                  # this process's own DDS: as the nodes run
    if args.probe == 'peer':
        return _peer(args.role, args.count, args.lean)
    out = (_pair(args.role, args.count, args.lean) if args.probe == 'pair'
           else _graph(args.scenario))
    print(json.dumps(out), flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
