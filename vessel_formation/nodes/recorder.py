"""``recorder``: records every scenario topic of a run into a rosbag2 MCAP bag.

Subscribes to ``/<v>/odom``, ``/<v>/control_wrench``, ``/<v>/disturbance_true`` and
``/<v>/disturbance_estimate`` of every vessel with ``raw=True`` and writes the serialized
messages unchanged (log time = header stamp), plus the effective scenario YAML on
``/vessel_formation/scenario`` and in ``metadata.yaml`` custom data, so the bag is
self-describing. The topics of the vessels its ``bundles`` parameter names come instead in
batches from their ``vessel_nodes --bundle`` processes on ``/vessel_formation/bundle``
(framing: :mod:`vessel_formation.wire.bundle`), written under their own topics as if they
had come on them; a malformed bundle or an unknown topic id in one is left out, counted and
logged. In lock-step it closes the bag and exits 0 once every topic has its
n_steps + 1 messages; on SIGINT/SIGTERM, or when inputs stop for ``input_timeout_s``, it closes
the bag with everything received so far (exit 130 or 3), so the bag is always complete and valid.
"""
from __future__ import annotations

import heapq
import math
import shutil
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import yaml
from geometry_msgs.msg import WrenchStamped
from nav_msgs.msg import Odometry
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rosbags.typesys import Stores, get_typestore
from std_msgs.msg import UInt8MultiArray

from vessel_formation.bag import SCENARIO_KEY, WALL_FIRST_KEY, WALL_LAST_KEY, BagStreamWriter
from vessel_formation.errors import ConfigError, VesselFormationError
from vessel_formation.lockstep import scenario_engines
from vessel_formation.nodes.base import (
    BATCH_MS,
    DATA_QOS,
    EXIT_BAD_PARAMETER,
    EXIT_OK,
    EXIT_TIMEOUT,
    StartBarrier,
    StartupError,
    declare,
    endpoint_gaps,
    lean_node_kwargs,
    run_finishers,
    run_node_count,
    scenario_digest,
    startup_guard,
)
from vessel_formation.nodes.runner import EXIT_INTERRUPTED, run_node
from vessel_formation.scenario import load_scenario
from vessel_formation.wire import bundle as bundle_framing
from vessel_formation.wire.cdr import stamp_ns
from vessel_formation.wire.names import (
    BUNDLE_TOPIC,
    ODOM,
    ODOMETRY,
    SCENARIO_TOPIC,
    STARTUP_TIMEOUT_S,
    STRING,
    WRENCH_STAMPED,
    Key,
    parse_topic,
    parse_vessels,
)
from vessel_formation.wire.qos import QosPreset


def scenario_keys(scenario: Any, *, realtime: bool = False) -> list[Key]:
    """Every stream the graph publishes: each engine's output, vessel by vessel."""
    return [key for e in scenario_engines(scenario, realtime=realtime)
            for key in e.output_keys()]


#: how long [s, simulated] a message waits for older, late ones before it is written
REORDER_WINDOW_S = 0.5


class StampOrder:
    """One topic's messages in stamp order: duplicates and messages later than the window
    are refused (returned reason), the rest come out sorted once they are ``window_ns`` behind
    the newest stamp. A bag's per-topic stamps are thus strictly increasing whatever the wire
    did (faults.topics reorder/duplicate, or several DDS paths)."""

    def __init__(self, window_ns: int) -> None:
        self.window_ns = window_ns
        self._heap: list[tuple[int, bytes]] = []
        self._stamps: set[int] = set()
        self._written = -1                    # newest stamp handed out
        self._newest = -1

    def take(self, stamp: int, data: bytes) -> str | None:
        if stamp in self._stamps:
            return 'duplicate'
        if stamp <= self._written:
            return 'late (older than a message already written)'
        self._stamps.add(stamp)
        heapq.heappush(self._heap, (stamp, data))
        self._newest = max(self._newest, stamp)
        return None

    def ready(self) -> list[tuple[int, bytes]]:
        out = []
        while self._heap and self._heap[0][0] <= self._newest - self.window_ns:
            out.append(heapq.heappop(self._heap))
        if out:
            self._written = out[-1][0]
        return out

    def drain(self) -> list[tuple[int, bytes]]:
        out = [heapq.heappop(self._heap) for _ in range(len(self._heap))]
        if out:
            self._written = out[-1][0]
        return out


#: on SIGINT/SIGTERM, keep recording until nothing arrived for this long (at most DRAIN_MAX_S)
DRAIN_QUIET_S = 0.3
DRAIN_MAX_S = 3.0


#: default chunk span of a recorded bag [s of log time]
CHUNK_SPAN_S = 1.0


class RecorderNode(Node):
    """Subscribes to every scenario topic and streams the raw messages into one bag."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('recorder', **lean_node_kwargs(kwargs))
        self.wall = Clock(clock_type=ClockType.STEADY_TIME)

        def param(name: str, default: Any, text: str) -> Any:
            return declare(self, name, default, text)

        path = param('scenario_file', '', 'the run\'s scenario YAML')
        out = param('out', '', 'output bag directory (must not exist unless force)')
        force = bool(param('force', False, 'replace an existing output bag'))
        duration = param('duration_s', 0.0, 'simulated time [s]; 0: the scenario\'s')
        rate = param('rate_hz', 0.0, 'sample rate [Hz]; 0: the scenario\'s')
        self.batch_s = float(param('batch_ms', BATCH_MS, 'take messages in batches this often '
                                   '[ms, wall]: fewer wake-ups; 0: off')) / 1000.0
        self.realtime = param('mode', 'lockstep', 'lockstep: close once every topic has all '
                              'its samples; realtime: once every odometry topic reached the '
                              'end of the run and a moment of quiet followed') == 'realtime'
        self.input_timeout_s = float(param('input_timeout_s', 10.0, 'close the bag and exit 3 '
                                           'after this long [s, wall] without a message'))
        self.startup_timeout_s = float(param('startup_timeout_s', STARTUP_TIMEOUT_S,
                                             'exit 3 if no publisher appears within this '
                                             'long [s, wall]'))
        startup_guard(self.startup_timeout_s)    # disarmed once constructed (run_nodes)
        plan_file = param('plan_file', '', 'instead of scenario_file: a standalone replay\'s '
                          'plan (replay_plan): the topics to record, how many '
                          'messages each, and the bag\'s description')
        if not path and not plan_file:
            raise StartupError('parameter scenario_file: required (a scenario YAML path)')
        if not out:
            raise StartupError('parameter out: required (the bag directory to write)')
        if plan_file:
            topics, text = _read_plan(plan_file)
            scenario = None
            self.n_vessels = 0
            self.final_stamp = 0
        else:
            try:
                scenario = load_scenario(Path(path)).with_overrides(
                    duration_s=duration or None, rate_hz=rate or None)
            except ConfigError as err:
                raise StartupError(f'parameter scenario_file: {err}') from err
            topics = {key.topic: (ODOMETRY if key.role == ODOM else WRENCH_STAMPED,
                                  scenario.n_steps + 1)
                      for key in scenario_keys(scenario, realtime=self.realtime)}
            text = scenario.to_yaml()
            self.final_stamp = scenario.n_steps * scenario.period_ns
            self.n_vessels = len(scenario.vessels)
        bundles = param('bundles', '', 'the vessels whose topics reach this recorder in '
                        'batches on /vessel_formation/bundle instead of per topic, one block '
                        'per sending process (vessel_nodes --bundle): blocks separated by ";", '
                        'each its vessels comma-separated; run_plan sets it; \'\': none')
        #: the bundling processes' vessels, one block each (run_plan's layout)
        self.bundle_blocks = self._bundle_blocks(bundles, scenario)
        bundled = {v for block in self.bundle_blocks for v in block}
        #: messages each topic must have for the bag to be complete
        self.expected = {t: n for t, (_, n) in topics.items()}
        self._odom_at_end: set[str] = set()
        chunk_span_s = param('chunk_span_s', CHUNK_SPAN_S, 'close and flush a bag chunk at '
                             'least this often [s of log time]: a killed recorder loses at '
                             'most about this much of the run (bag_repair restores the rest)')
        if isinstance(chunk_span_s, bool) or not isinstance(chunk_span_s, (int, float)) \
                or not math.isfinite(chunk_span_s) or chunk_span_s <= 0:
            raise StartupError(f'parameter chunk_span_s: must be a number of seconds > 0 '
                               f'(got {chunk_span_s!r})')
        try:
            self.writer: BagStreamWriter | None = BagStreamWriter(
                out, force=force, chunk_span_s=float(chunk_span_s))
        except VesselFormationError as err:
            raise StartupError(f'parameter out: {err}') from err
        self.counts: dict[str, int] = {}
        self.order: dict[str, StampOrder] = {}
        self.skipped: dict[str, int] = {}     # '<topic>: duplicate|late' -> messages left out
        window_ns = round(float(param('reorder_window_s', REORDER_WINDOW_S, 'messages are '
                                      'written in stamp order: each waits until one this much '
                                      'newer [s, simulated] arrived (or the bag closes)')) * 1e9)
        #: the raw handler of each recorded topic, and its DDS subscriptions: in a
        #: ``vessel_nodes --record`` process those of its own nodes' topics are replaced by
        #: in-process deliveries (nodes.base.link_in_process), the start-up check reads the rest
        self.handlers: dict[str, Callable[[bytes], None]] = {}
        self.inputs: list[Any] = []
        from_bundles = {name for name in topics if (parse_topic(name) or ('',))[0] in bundled}
        for name, (type_name, _) in topics.items():
            msg_type = Odometry if type_name == ODOMETRY else WrenchStamped
            self.writer.add_topic(name, type_name)
            self.counts[name] = 0
            self.order[name] = StampOrder(window_ns)
            self.handlers[name] = self._callback(name)
            if name in from_bundles:
                continue                      # taken from the bundles
            startup_guard(self.startup_timeout_s)    # progress: a subscription made
            self.inputs.append(self.create_subscription(msg_type, name, self.handlers[name],
                                                        DATA_QOS, raw=True))
        #: topic id -> (topic, handler) of the bundled topics (wire.bundle's framing)
        self._bundled: dict[int, tuple[str, Callable[[bytes], None]]] = {
            i: (name, self.handlers[name]) for name, i in bundle_framing.topic_ids(
                topics).items() if name in from_bundles}
        self.bundle_sub = (self.create_subscription(UInt8MultiArray, BUNDLE_TOPIC,
                                                    self._on_bundle, DATA_QOS, raw=True)
                           if self.bundle_blocks else None)
        self.writer.add_topic(SCENARIO_TOPIC, STRING, QosPreset.TRANSIENT_LOCAL)
        string_cls = get_typestore(Stores.ROS2_JAZZY).types[STRING]
        self.writer.write(SCENARIO_TOPIC, 0, string_cls(data=text))
        self.writer.set_custom_data(SCENARIO_KEY, text)
        self.bag_path = Path(out)
        self.barrier = StartBarrier(
            self, 0, scenario_digest(scenario) if scenario else None,
            finishers=run_finishers(scenario, run_node_count(scenario, True)) if scenario
            else None)
        self.exit_code: int | None = None
        #: hosted in a ``vessel_nodes --record`` process: once connected, take the DDS inputs
        #: every runner.QUIET_S outside the wait set (:meth:`quiet_subscriptions`), or each
        #: message of another process would wake the shared loop, which is on the lock-step's
        #: critical path; the deep DATA history keeps what waits
        self.quiet_inputs = False
        self._t_start = self._now()
        self._t_last: float | None = None
        self._wall_first_ns: int | None = None      # wall time of the first/last message,
        self._wall_last_ns: int | None = None       # kept in the bag for benchmarks
        self.create_timer(0.25, self._watchdog, clock=self.wall)
        self._next_check = 0.0
        self._stopping: float | None = None
        self._stop_code = EXIT_INTERRUPTED

    def request_stop(self, completed: bool = False) -> None:
        """SIGINT/SIGTERM (or the end of a real-time run): keep taking what is already queued
        for a moment, then close."""
        if self._stopping is None:
            self._stopping = self._now()
            self._stop_code = EXIT_OK if completed else EXIT_INTERRUPTED

    def quiet_subscriptions(self) -> list[Any]:
        """Lean-loop hint: with ``quiet_inputs``, the DDS data subscriptions once connected
        (messages may be taken up to ``runner.QUIET_S`` late: the bag is written in stamp
        order whatever the arrival, and the watchdog counts in seconds)."""
        if not (self.quiet_inputs and self.barrier.announced):
            return []
        return list(self.inputs) + ([self.bundle_sub] if self.bundle_sub else [])

    def _bundle_blocks(self, text: Any, scenario: Any) -> list[list[str]]:
        """The ``bundles`` parameter's blocks of vessels, checked against the scenario."""
        if not isinstance(text, str):
            raise StartupError(f'parameter bundles: must be a string (got {text!r})')
        if not text.strip():
            return []
        if scenario is None:
            raise StartupError('parameter bundles: not with plan_file (a replay has no '
                               'bundling processes)')
        try:
            blocks = [parse_vessels(block) for block in text.split(';')]
        except ConfigError as err:
            raise StartupError(f'parameter bundles: {err}') from err
        names = [v for block in blocks for v in block]
        unknown = [v for v in names if v not in scenario.vessels]
        if unknown or len(set(names)) != len(names) or not all(blocks):
            why = (f'{", ".join(unknown)} not a vessel of {scenario.source}' if unknown
                   else 'names a vessel twice' if len(set(names)) != len(names)
                   else 'an empty block')
            raise StartupError(f'parameter bundles: {why} (got {text!r})')
        return blocks

    def _bundle_gaps(self) -> list[str]:
        """What the bundle reader still waits for: a publisher per bundling process."""
        if self.bundle_sub is None:
            return []
        have, want = self.bundle_sub.get_publisher_count(), len(self.bundle_blocks)
        return [f'{BUNDLE_TOPIC} has {have} of {want} publishers'] if have < want else []

    def _on_bundle(self, data: bytes) -> None:
        """A bundle: each record to its topic's handler, as if it came on that topic."""
        if self.writer is None:
            return
        try:
            records = bundle_framing.unpack(data)
        except bundle_framing.BundleError as err:
            self._skip(BUNDLE_TOPIC, 'malformed bundle', f': {err}')
            return
        for topic_id, payload in records:
            known = self._bundled.get(topic_id)
            if known is None:
                self._skip(BUNDLE_TOPIC, 'unknown topic id',
                           f': {topic_id} (the bundled topics: {len(self._bundled)})')
            elif len(payload) < bundle_framing.MIN_MESSAGE:
                self._skip(known[0], 'malformed message in a bundle',
                           f' ({len(payload)} bytes)')
            else:
                known[1](payload)
            if self.writer is None:
                return                    # the last message closed the bag

    def _skip(self, topic: str, reason: str, detail: str = '') -> None:
        """Count and log a message left out of the bag."""
        label = f'{topic}: {reason}'
        self.skipped[label] = self.skipped.get(label, 0) + 1
        self.get_logger().warning(f'not recorded: a message on {label}{detail}',
                                  throttle_duration_sec=1.0)

    def poll(self) -> float:
        """Lean-loop hook: run the watchdog when due; seconds until the next check."""
        now = self._now()
        if self._stopping is not None and self.exit_code is None:
            quiet = now - max(self._stopping, self._t_last or 0.0)
            if quiet > DRAIN_QUIET_S or now - self._stopping > DRAIN_MAX_S:
                self.close(self._stop_code, 'run complete' if self._stop_code == EXIT_OK
                           else 'stopped')
            return 0.02
        if now >= self._next_check:
            self._watchdog()
            self._next_check = now + (0.25 if self.barrier.announced else 0.01)
        return max(0.0, self._next_check - now)

    @staticmethod
    def _now() -> float:
        """Steady wall time [s], the same clock as ``self.wall`` (CLOCK_MONOTONIC). Read with
        ``time.monotonic`` because ``Clock.now()`` costs 16.7 us a call here against 0.06 us,
        and it runs for every message: a fifth of the recorder's samples in a py-spy profile
        of an N = 12 run (docs/performance.md)."""
        return time.monotonic()

    def _callback(self, topic: str) -> Callable[[bytes], None]:
        order = self.order[topic]

        def on_message(data: bytes) -> None:
            if self.writer is None:
                return
            stamp = stamp_ns(data)
            skipped = order.take(stamp, data)
            if skipped is not None:
                self.skipped[f'{topic}: {skipped}'] = self.skipped.get(f'{topic}: {skipped}',
                                                                         0) + 1
                return
            for s, payload in order.ready():
                self.writer.write(topic, s, payload)
            self.counts[topic] += 1
            if self.realtime and topic.endswith('/odom') and stamp >= self.final_stamp:
                self._odom_at_end.add(topic)
                if len(self._odom_at_end) == self.n_vessels:
                    self.request_stop(completed=True)
            self._t_last = self._now()
            self._wall_last_ns = time.time_ns()
            if self._wall_first_ns is None:
                self._wall_first_ns = self._wall_last_ns
            if self.counts[topic] == self.expected[topic] and all(
                    c >= self.expected[t] for t, c in self.counts.items()):
                self.close(EXIT_OK, 'every topic complete')
        return on_message

    def _watchdog(self) -> None:
        if self.exit_code is not None:
            return
        if not self.barrier.announced:          # join the run's start barrier when connected
            self.barrier.update(not endpoint_gaps([], self.inputs) and not self._bundle_gaps())
        mismatch = self.barrier.mismatch_text()
        if mismatch is not None and self._t_last is None:
            self.close(EXIT_BAD_PARAMETER, mismatch)     # removes the empty bag
            return
        now = self._now()
        if self._t_last is None:
            if now - self._t_start > self.startup_timeout_s:
                self.close(EXIT_TIMEOUT, f'no message within {self.startup_timeout_s:g} s')
        elif now - self._t_last > self.input_timeout_s:
            short = [f'{t} ({c}/{self.expected[t]})' for t, c in self.counts.items()
                     if c < self.expected[t]]
            self.close(EXIT_TIMEOUT, f'no message for {self.input_timeout_s:g} s; incomplete: '
                       + ', '.join(short))

    def close(self, code: int, why: str) -> None:
        """Close the bag (it is complete and valid from here on) and set the exit status."""
        if self.writer is not None:
            for topic, order in self.order.items():
                for stamp, payload in order.drain():
                    self.writer.write(topic, stamp, payload)
            if self.skipped:
                self.writer.set_custom_data('vessel_formation.recorder_skipped',
                                            yaml.safe_dump(self.skipped, sort_keys=True))
                for what, n in sorted(self.skipped.items()):
                    self.get_logger().warning(f'not recorded: {n} messages on {what}')
            if self._wall_first_ns is not None:
                self.writer.set_custom_data(WALL_FIRST_KEY, str(self._wall_first_ns))
                self.writer.set_custom_data(WALL_LAST_KEY, str(self._wall_last_ns))
            self.writer.close()
            self.writer = None
            total = sum(self.counts.values())
            if total == 0 and self.barrier.mismatch is not None:
                # the graph disagreed on the scenario and never ran (the other nodes may have
                # stopped first and had this recorder stopped by signal): no bag of it
                shutil.rmtree(self.bag_path, ignore_errors=True)
                self.get_logger().error(f'{why}: {self.barrier.mismatch_text()}; no bag written')
            else:
                log = self.get_logger().info if code == EXIT_OK else self.get_logger().error
                log(f'{why}: wrote {self.bag_path} ({total} messages)')
        if self.exit_code is None:
            self.exit_code = code
        self.barrier.announce_done()

    def discard(self, code: int) -> None:
        """The process never ran (a node of a ``vessel_nodes --record`` process failed to
        start): remove the bag under way, leave an existing one at ``out`` as it was."""
        if self.writer is not None:
            self.writer.abort()
            self.writer = None
        if self.exit_code is None:
            self.exit_code = code

    @property
    def finished(self) -> bool:
        return self.exit_code is not None


def _read_plan(path: str) -> tuple[dict[str, tuple[str, int]], str]:
    """(topic -> (type, messages), description) of a standalone replay's record plan."""
    from vessel_formation.validate import load_yaml_text, read_text_file

    try:
        cfg = load_yaml_text(read_text_file(Path(path), what='plan_file'), source=path,
                             what='plan_file')
        topics = {str(t): (str(v['type']), int(v['count'])) for t, v in cfg['topics'].items()}
        return topics, str(cfg['description'])
    except (ConfigError, KeyError, TypeError, ValueError, AttributeError) as err:
        raise StartupError(f'parameter plan_file: {path}: not a record plan ({err})') from err


def main(args: Any = None) -> int:
    return run_node(lambda: RecorderNode(), args, drain_on_signal=True,
                    on_exit=lambda node: node.close(EXIT_INTERRUPTED, 'stopped'))


if __name__ == '__main__':
    sys.exit(main())

