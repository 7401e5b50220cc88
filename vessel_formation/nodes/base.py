"""The thin rclpy wrapper shared by every role node: parameters, topics, lock-step plumbing.

A node wraps one :class:`~vessel_formation.lockstep.Engine`. It

* reads the scenario named by the ``scenario_file`` parameter (one source of truth) and
  declares its run parameters with the scenario's values as defaults, so a params file or
  ``-p`` overrides them; every parameter is validated at start-up (exit status 2 naming it);
* subscribes to the engine's inputs and publishes its output on ``/<vessel>/<role>``;
* waits (wall time) until every output has its expected subscribers and every input a
  matched publisher, announces itself, and starts once every node of the run has
  (:class:`StartBarrier`), so nothing published in lock-step can be lost;
* decodes messages, drops and counts the malformed (NaN/inf fields, stamps older than the
  last one) with a warning naming the topic and field, and publishes the counts on
  ``/diagnostics``;
* exits by itself: 0 when its last step is out, 3 when an input has not arrived for
  ``input_timeout_s`` (naming the topic and stamp it waits for) or discovery did not complete
  within ``startup_timeout_s``.

Pacing and waiting use a steady wall clock, never ROS time.
"""
from __future__ import annotations

import ctypes
import faulthandler
import hashlib
import heapq
import math
import os
import signal
import socket
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import WrenchStamped
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import String

from vessel_formation.dynamics import quaternion_to_yaw, yaw_to_quaternion
from vessel_formation.errors import ConfigError
from vessel_formation.faults import REORDER_HOLD_S, FaultyLink
from vessel_formation.lockstep import Emission, Engine, expected_subscribers, scenario_engines
from vessel_formation.observers import gains_from_config, gains_to_config, parse_method
from vessel_formation.pairing import PaceMonitor
from vessel_formation.scenario import Scenario, load_scenario
from vessel_formation.wire import qos as wire_qos
from vessel_formation.wire.cdr import (
    WRENCH_FIELD_NAMES,
    OdometryCodec,
    Rejected,
    WrenchCodec,
    first_non_finite,
    frame_problem,
    odometry_problem,
    wrench_problem,
)
from vessel_formation.wire.names import (
    ODOM,
    READY_TOPIC,
    STARTUP_TIMEOUT_S,
    WORLD_FRAME,
    Key,
    base_frame,
    node_path,
)
from vessel_formation.wire.qos import QosPreset


def qos_profile(spec: wire_qos.Qos) -> QoSProfile:
    """The rclpy profile of a wire QoS spec (keep-last ``spec.depth``)."""
    reliability = (ReliabilityPolicy.BEST_EFFORT if spec.preset is QosPreset.BEST_EFFORT
                   else ReliabilityPolicy.RELIABLE)
    durability = (DurabilityPolicy.TRANSIENT_LOCAL if spec.preset is QosPreset.TRANSIENT_LOCAL
                  else DurabilityPolicy.VOLATILE)
    return QoSProfile(reliability=reliability, durability=durability,
                      history=HistoryPolicy.KEEP_LAST, depth=spec.depth)


#: lock-step data (why a deep history: vessel_formation.wire.qos.DATA)
DATA_DEPTH = wire_qos.DATA.depth
DATA_QOS = qos_profile(wire_qos.DATA)
#: default ``batch_ms`` [ms, wall] of the nodes off the loop's critical path and of the
#: recorder (:func:`off_critical_path`)
BATCH_MS = 5.0

#: a longer burst (the injector's, on long runs) waits for acknowledgements every this many
#: samples, so the writer never overwrites a sample a reader has not received
PUBLISH_CHUNK = DATA_DEPTH
#: acknowledgements arrive at the writer's heartbeat period (3 s by default): wait longer
ACK_TIMEOUT_S = 10.0
#: how often [s] a node whose run is complete looks whether its samples are acknowledged
ACK_CHECK_S = 0.005

EXIT_OK = 0
EXIT_BAD_PARAMETER = 2
EXIT_TIMEOUT = 3
#: an observer (a plugin) raised or returned a non-finite estimate during the run
EXIT_OBSERVER_FAILED = 2
#: stopped by SIGINT/SIGTERM (128 + SIGINT, what a shell reports)
EXIT_INTERRUPTED = 130
#: a node ended by ``faults.kill`` (128 + SIGKILL, what a shell reports for a killed process)
EXIT_KILLED = 137

MODES = ('lockstep', 'realtime')

#: a node whose construction (creating its DDS endpoints) has made no progress for this
#: fraction of ``startup_timeout_s`` (at least STARTUP_GUARD_MIN_S) is ended by its start-up
#: guard (:func:`startup_guard`), exit EXIT_STARTUP_HUNG: Fast DDS 2.14 can deadlock there
#: for good under load, and the whole run then waited for it (docs/performance.md, "N = 24
#: one process per node: a start-up that hangs in Fast DDS")
STARTUP_GUARD_FRACTION = 0.25
STARTUP_GUARD_MIN_S = 30.0
#: exit status of a node process ended by its start-up guard (SIGALRM's number: the guard is
#: an alarm whose handler is libc's ``_exit``); ``scripts/lib/nodes.sh`` starts it again once
EXIT_STARTUP_HUNG = int(signal.SIGALRM)
#: the guard acts only in a node process of its own (``runner.run_nodes`` turns it on), never
#: in a process that merely constructs nodes (tests, tools)
_guard = {'on': False, 'installed': False}


def enable_startup_guard() -> None:
    """Let :func:`startup_guard` act in this process (``runner.run_nodes``)."""
    _guard['on'] = True


def startup_guard(startup_timeout_s: float | None) -> None:
    """Arm the start-up guard for a node's construction, or arm it anew after progress (each
    further endpoint created: a construction that makes progress is slow, not hung, and the
    recorder's 4 N subscriptions take long under load); None: disarm it, once constructed.
    Nothing unless :func:`enable_startup_guard` was called.

    A deadlock inside Fast DDS (a receive thread holding the discovery mutex while it waits
    for the event thread, which waits for that mutex: eProsima/Fast-DDS#6502) blocks the main
    thread in ``create_publisher`` for good, holding the GIL, so no Python timer can end it.
    The guard needs no GIL: ``faulthandler`` dumps every thread's Python stack at the
    deadline, and a second later SIGALRM, whose handler is libc's ``_exit``, ends the process
    with EXIT_STARTUP_HUNG."""
    if not _guard['on']:
        return
    if startup_timeout_s is None:
        signal.alarm(0)
        faulthandler.cancel_dump_traceback_later()
        return
    if not _guard['installed']:
        libc = ctypes.CDLL(None)
        libc.signal.restype = ctypes.c_void_p
        libc.signal.argtypes = (ctypes.c_int, ctypes.c_void_p)
        libc.signal(int(signal.SIGALRM), ctypes.cast(libc._exit, ctypes.c_void_p))
        _guard['installed'] = True
    guard_s = max(STARTUP_GUARD_MIN_S, STARTUP_GUARD_FRACTION * startup_timeout_s)
    faulthandler.dump_traceback_later(guard_s, exit=False)
    signal.alarm(math.ceil(guard_s) + 1)


READY_QOS = qos_profile(wire_qos.READY)


#: a start-up that has not connected after this fraction of ``startup_timeout_s`` says what
#: it waits for (the error at the timeout says it again)
STARTUP_WARN_FRACTION = 0.5
#: the environment that decides where discovery looks (named when a start-up fails)
DISCOVERY_VARS = ('ROS_AUTOMATIC_DISCOVERY_RANGE', 'ROS_STATIC_PEERS', 'ROS_DISCOVERY_SERVER',
                  'FASTRTPS_DEFAULT_PROFILES_FILE', 'FASTDDS_DEFAULT_PROFILES_FILE')

#: last word of the start-up message that carries a node's digest before it is ready
HELLO = 'hello'
#: last word of a node's announcement that it has finished (:meth:`StartBarrier.announce_done`)
DONE = 'done'
#: last word of a node's announcement that it has heard ``n`` nodes announce: ``go=<n>``
GO = 'go='


class StartBarrier:
    """Run-wide start without loss, and the run-wide end: DDS matching is asymmetric (a
    writer can see a reader before the reader sees the writer, and a volatile reader drops
    what came first), so each node announces itself on ``/vessel_formation/ready`` once its
    own endpoints are matched in both directions, and nobody publishes data before every node
    of the run has announced.

    The announcement is ``"<node> <scenario digest> <host>"`` (:func:`scenario_digest`; the
    digest and host are left out where ``digest`` is None); at start each node also sends
    ``"<node> <digest> <host> hello"``, which carries the digest only. A node that hears a
    digest other than its own keeps the first such announcement in ``mismatch`` (the run
    must stop: its nodes would compute different runs).

    Hearing every announcement needs every pair of the run's participants to have discovered
    each other, which a node's own data does not, and a participant announcement that is
    missed is repeated only at Fast DDS's announcement period (3 s): one node could pass the
    barrier seconds after the others, which meanwhile waited for its output and timed out
    (docs/performance.md, "The start-up stall"). So a node that has heard ``n``
    announcements, ``n`` at least its own count, says ``"<node> [<digest> <host>] go=<n>"``
    once, and a node that hears a ``go`` with ``n`` at least its own count passes too, and
    says so in turn: the word travels along the participants a node has discovered (its data
    peers at least) within milliseconds. It claims no more than the count does: every node
    of the run announced its endpoints matched.

    At the end each node says ``"<node> [<digest> <host>] done"`` (:meth:`announce_done`)
    once it has finished: it publishes nothing more and waits for no acknowledgement. With
    ``finishers`` (the nodes of the run expected to say so) the node process leaves without
    tearing DDS down once all of them have (:func:`~vessel_formation.nodes.runner.
    leave_together`): nobody is left who could wait for its readers' acknowledgements."""

    def __init__(self, node: Node, expected_nodes: int, digest: str | None = None, *,
                 finishers: int | None = None, names: set[str] | None = None) -> None:
        self.node = node
        self.expected = expected_nodes
        #: the run's node names where known (a start-up that does not connect names the
        #: missing ones)
        self.names = names
        self.digest = digest
        self.host = socket.gethostname()
        self.seen: set[str] = set()
        self.announced = False
        #: the most nodes another node said it heard announce (its ``go``)
        self.go_heard = 0
        self.go_sent = False
        #: nodes of the run expected to say ``done``; None: this node does not leave together
        self.finishers = finishers
        #: nodes that said ``done``
        self.finished: set[str] = set()
        self.done_sent = False
        #: (other node, its host, its digest) of the first announcement with another digest
        self.mismatch: tuple[str, str, str] | None = None
        self._pub = node.create_publisher(String, READY_TOPIC, READY_QOS)
        self.subscription = node.create_subscription(String, READY_TOPIC, self._on_ready,
                                                     READY_QOS)
        if digest is not None:
            # the digest goes out at once, not only with the ready announcement: a node that
            # stops on a mismatch before it is connected must still be seen by the other side
            self._pub.publish(String(data=f'{self._text()} {HELLO}'))

    def _text(self) -> str:
        text = self.node.get_fully_qualified_name()
        if self.digest is not None:
            text += f' {self.digest} {self.host}'
        return text

    def _on_ready(self, msg: String) -> None:
        name, *rest = msg.data.split(' ')
        word = rest[-1] if len(rest) in (1, 3) else None
        other_digest = (self.digest is not None and len(rest) >= 2 and rest[0] != self.digest)
        if word == DONE:
            self.finished.add(name)
        elif word is not None and word.startswith(GO):
            heard = word[len(GO):]
            if heard.isdigit() and not other_digest:
                self.go_heard = max(self.go_heard, int(heard))
        elif word != HELLO:                  # a hello only carries the digest
            self.seen.add(name)
        if other_digest and self.mismatch is None:
            self.mismatch = (name, rest[1], rest[0])

    def update(self, locally_connected: bool) -> bool:
        """Announce once locally connected; True once every node has announced: heard here,
        or heard by a node that said ``go``. Says ``go`` (once) when True."""
        if locally_connected and not self.announced:
            self._pub.publish(String(data=self._text()))
            self.announced = True
        heard = max(len(self.seen), self.go_heard)
        passed = self.announced and heard >= self.expected
        if passed and self.expected > 0 and not self.go_sent:
            self._pub.publish(String(data=f'{self._text()} {GO}{heard}'))
            self.go_sent = True
        return passed

    def announce_done(self) -> None:
        """Say (once) that this node has finished: it publishes nothing more and waits for
        no acknowledgement."""
        if not self.done_sent:
            self._pub.publish(String(data=f'{self._text()} {DONE}'))
            self.done_sent = True

    @property
    def all_finished(self) -> bool:
        """Every node expected to finish has said so (False without ``finishers``)."""
        return self.finishers is not None and len(self.finished) >= self.finishers

    def in_graph(self) -> set[str]:
        """Nodes in the ROS graph (discovered, not yet gone) with a reader on the ready topic."""
        return {f"{info.node_namespace.rstrip('/')}/{info.node_name}"
                for info in self.node.get_subscriptions_info_by_topic(READY_TOPIC)}

    def unfinished_in_graph(self) -> list[str]:
        """Nodes in the ROS graph with a reader on the ready topic that have not said done."""
        return sorted(self.in_graph() - self.finished)

    def done_delivered(self, timeout_s: float) -> bool:
        """Wait up to ``timeout_s`` until every matched reader acknowledged this node's
        announcements; True if they did."""
        return self._pub.wait_for_all_acked(Duration(seconds=timeout_s))

    def mismatch_text(self) -> str | None:
        """The error for a digest mismatch, naming both nodes, hosts and digests."""
        if self.mismatch is None:
            return None
        other, host, digest = self.mismatch
        return (f'scenario mismatch: {other} on host {host} runs scenario digest {digest}, '
                f'{self.node.get_fully_qualified_name()} on host {self.host} runs '
                f'{self.digest}; start every node of the run with the same scenario file and '
                'run options (duration, rate)')

    def status(self) -> str:
        """Who has announced; with ``names``, who has not, and which of those are not even in
        the ROS graph (their process never created its endpoints: see its own output)."""
        if self.names is None:
            names = ', '.join(sorted(self.seen))
            return f'{len(self.seen)} of {self.expected} nodes ready ({names})'
        missing = sorted(self.names - self.seen)
        absent = sorted(set(missing) - self.in_graph())
        return (f'{len(missing)} of {self.expected} nodes not ready: {", ".join(missing)}'
                + (f'; not in the ROS graph at all: {", ".join(absent)} (its process has not '
                   'created its endpoints: look at its own output)' if absent else ''))

    def discovery_status(self) -> str:
        """How many nodes of the run this node discovered and heard announce themselves, and
        what to check when that falls short (for a start-up that does not connect)."""
        found = self.in_graph()
        domain = self.node.context.get_domain_id()
        reach = ', '.join(f'{var}={os.environ[var]}' for var in DISCOVERY_VARS
                          if os.environ.get(var)) or 'no discovery variables set'
        return (f'{len(found)} of {self.expected} nodes of the run discovered, '
                f'{len(self.seen)} announced ready; check that every node runs with '
                f'ROS_DOMAIN_ID={domain} and the same scenario, that discovery reaches them '
                f'({reach}), and on a busy machine or a large graph give more '
                '--startup-timeout')

    def finish_status(self) -> str:
        return f'{len(self.finished)} of {self.finishers} nodes of the run finished'


def scenario_digest(scenario: Scenario) -> str:
    """A short digest [hex] of a run's scenario (its YAML with the run-level overrides):
    every node of a run must compute the same one."""
    return hashlib.sha256(scenario.to_yaml().encode()).hexdigest()[:16]


def run_node_count(scenario: Scenario, recording: bool) -> int:
    """Nodes of a run of ``scenario``: one per role and vessel, plus the recorder."""
    return len(scenario_engines(scenario)) + int(recording)


def run_node_names(scenario: Scenario, recording: bool) -> set[str]:
    """The fully qualified names of :func:`run_node_count`'s nodes."""
    return ({node_path(e.vessel, e.role) for e in scenario_engines(scenario)}
            | ({'/recorder'} if recording else set()))


def run_finishers(scenario: Scenario, nodes: int) -> int:
    """Nodes of a run of ``nodes`` that will say ``done``: all but those faults.kill ends."""
    return nodes - len({kill.node for kill in scenario.faults.kill})


def endpoint_gaps(publishers: list[tuple[Any, int]], subscriptions: list[Any]) -> list[str]:
    """What keeps a node's endpoints from being matched: writer side and reader side."""
    gaps = []
    for pub, expected in publishers:
        have = pub.get_subscription_count()
        if have < expected:
            gaps.append(f'{pub.topic_name} has {have} of {expected} subscribers')
    for sub in subscriptions:
        if sub.get_publisher_count() < 1:
            gaps.append(f'{sub.topic_name} has no publisher')
    return gaps


class PlayerStart:
    """The start of a bag player (mixed into its Node): ``_connected`` is True once every
    publisher has its subscribers, every subscription a publisher and, with ``barrier``,
    every node of the run announced itself; it then moves ``_state`` to ``playing``. After
    ``startup_timeout_s`` without that the player finishes with exit status 3 naming what is
    missing. The player provides ``barrier``, ``startup_timeout_s``, ``_t_start``, ``_state``,
    ``_t_play``, ``_t_progress`` and ``_finish(code, why)``."""

    barrier: StartBarrier | None
    startup_timeout_s: float
    _t_start: float
    _state: str
    _t_play: float
    _t_progress: float

    def _finish(self, code: int, why: str) -> None:
        raise NotImplementedError

    def _connected(self, now: float, publishers: list[tuple[Any, int]],
                   subscriptions: list[Any]) -> bool:
        gaps = endpoint_gaps(publishers, subscriptions)
        ready = not gaps
        if self.barrier is not None:
            ready = self.barrier.update(not gaps)
        if ready:
            self._state = 'playing'
            self._t_play = self._t_progress = now
        elif now - self._t_start > self.startup_timeout_s:
            why = '; '.join(gaps) if gaps else (self.barrier.status() if self.barrier else '')
            self._finish(EXIT_TIMEOUT, f'the subscribers did not connect within '
                         f'{self.startup_timeout_s:g} s: {why}')
        return ready


#: rclpy node services a graph node does without: the six parameter services, the type-
#: description service and the /rosout publisher are 15 of a node's ~22 DDS endpoints, and
#: endpoint discovery exchanges every endpoint with every other participant (quadratic in the
#: node count). Parameters still come from params files and ``-p``; log lines still go to
#: the console. Measured in docs/performance.md ("What start-up costs").
LEAN_NODE_KWARGS: dict[str, Any] = {'start_parameter_services': False, 'enable_rosout': False}
TYPE_DESCRIPTION_PARAM = 'start_type_description_service'


#: set to 1 to keep rclpy's parameter services, type-description service and /rosout (for
#: ``ros2 param`` and ``ros2 topic echo /rosout``; start-up is slower at large N)
FULL_NODES_VAR = 'VESSEL_FORMATION_FULL_NODES'


def lean_node_kwargs(kwargs: dict[str, Any]) -> dict[str, Any]:
    """``kwargs`` for ``rclpy.node.Node`` with :data:`LEAN_NODE_KWARGS` and the type-
    description service off, unless the caller or ``VESSEL_FORMATION_FULL_NODES=1`` chose
    otherwise."""
    from rclpy.parameter import Parameter

    if os.environ.get(FULL_NODES_VAR) == '1':
        return kwargs
    out = {**LEAN_NODE_KWARGS, **kwargs}
    overrides = list(out.get('parameter_overrides') or [])
    if not any(p.name == TYPE_DESCRIPTION_PARAM for p in overrides):
        overrides.insert(0, Parameter(TYPE_DESCRIPTION_PARAM, value=False))
    out['parameter_overrides'] = overrides
    return out


class StartupError(Exception):
    """A parameter or the scenario is invalid; the message names the parameter."""


def describe(text: str, *, read_only: bool = False, **kwargs: Any) -> ParameterDescriptor:
    return ParameterDescriptor(description=text, read_only=read_only, **kwargs)


def declare(node: Node, name: str, default: Any, text: str, **kwargs: Any) -> Any:
    """Declare a parameter with its description; returns its (possibly overridden) value."""
    return node.declare_parameter(name, default, describe(text, **kwargs)).value


def declare_positive(node: Node, name: str, default: float, text: str) -> float:
    """Declare a number parameter that must be > 0 (StartupError naming it otherwise)."""
    value = declare(node, name, default, text)
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not value > 0:
        raise StartupError(f'parameter {name}: must be a number > 0 (got {value!r})')
    return float(value)


class Periodic:
    """A node's periodic checks, registered once: each is an rclpy timer (served under an
    executor) and an entry :meth:`poll` runs when due (under the nodes' lean loop, which
    waits on the subscriptions only)."""

    def __init__(self, node: Node, clock: Clock) -> None:
        self.node, self.clock = node, clock
        self._entries: list[list[Any]] = []    # [period s, next due s, check, timer]
        #: when the first check is due [s] (as of the last :meth:`poll`; 0 after a change)
        self.next_due = 0.0

    def every(self, period_s: float, check: Callable[[], None]) -> None:
        timer = self.node.create_timer(period_s, check, clock=self.clock)
        self._entries.append([period_s, 0.0, check, timer])
        self.next_due = 0.0

    def stop(self, check: Callable[[], None]) -> None:
        for entry in [e for e in self._entries if e[2] == check]:
            entry[3].cancel()
            self._entries.remove(entry)

    def poll(self, now: float) -> float:
        """Run the checks due at ``now`` [s]; returns when the next one is due [s]."""
        for entry in self._entries:
            if now >= entry[1]:
                entry[2]()
                entry[1] = now + entry[0]
        self.next_due = min((e[1] for e in self._entries), default=now + 1.0)
        return self.next_due


#: per input topic, the payload this process decoded last and what it decoded to. The
#: subscribers of one topic in one process (:func:`link_in_process`) are handed the very same
#: bytes object, and its publisher enters what they would decode from it when it publishes
#: (:meth:`EngineNode._codec`: from the fields it wrote, without parsing), so none of them
#: parses it; they take the same value, as the in-process core hands every subscriber the
#: same one (a payload taken from DDS is a new object: decoded). The cache holds the payload,
#: so its identity cannot be reused.
_DECODED: dict[str, tuple[bytes, tuple[int, Any, str | None]]] = {}


#: the run-level scenarios this process loaded, with their digests: the nodes of a group
#: process (24 at N = 12) read the same file, and parsing it and dumping it for the digest
#: took each node ~0.1-0.25 s of start-up
_RUNS: dict[tuple[Any, ...], tuple[Scenario, str]] = {}


def _run_scenario(path: Path, duration_s: float, rate_hz: float) -> tuple[Scenario, str]:
    """The scenario of ``path`` with the run-level overrides (0: the scenario's), and its
    digest; loaded once per process for a file that did not change (frozen values: the
    nodes share it as the in-process core's engines share one scenario)."""
    try:
        st = path.stat()
        key: tuple[Any, ...] | None = (str(path.resolve()), st.st_mtime_ns, st.st_size,
                                       duration_s, rate_hz)
    except OSError:
        key = None                         # load_scenario says what is wrong with the path
    if key is not None and key in _RUNS:
        return _RUNS[key]
    run = load_scenario(path).with_overrides(duration_s=duration_s or None,
                                             rate_hz=rate_hz or None)
    result = (run, scenario_digest(run))
    if key is not None:
        _RUNS[key] = result
    return result


class EngineNode(Node):
    """Base of the role nodes; subclasses set ``ENGINE`` and may add parameters."""

    ENGINE: type[Engine]
    NODE_NAME: str

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(self.NODE_NAME, **lean_node_kwargs(kwargs))
        self.wall = Clock(clock_type=ClockType.STEADY_TIME)
        self.scenario = self._load_scenario()
        self.vessel = self._vessel_param()
        batch_ms = self._declare_run_parameters()
        startup_guard(self.startup_timeout_s)    # disarmed once constructed (run_nodes)
        self.scenario = self.configure(self.scenario)
        self._make_engine()
        self.exit_code: int | None = None
        #: why the run ended, from the moment it did (exit_code is set once it is closed;
        #: faults.kill sets both at once)
        self._closing: str | None = None
        self._ack_deadline = 0.0
        self.rejected: dict[str, int] = {}
        self._ready = False
        self._pending: list[Emission] = []
        self._t_start = self._now()
        self._t_progress = self._t_start
        self._k_seen = self.engine.k
        self._make_outputs()
        startup_guard(self.startup_timeout_s)    # progress: each stage gets the guard anew
        self._make_faults()
        self._make_inputs(batch_ms)
        startup_guard(self.startup_timeout_s)
        self.diagnostics = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self._make_barrier()
        self._held_due: float | None = None    # when a held-back message must go out [wall s]
        self._warned = False                   # start-up: said once what it still waits for
        self.periodic = Periodic(self, self.wall)
        self.periodic.every(0.01, self._startup_check)
        self.periodic.every(0.25, self._watchdog)
        self.periodic.every(1.0, self._publish_diagnostics)
        if self.link is not None and self.link.faults.timed:
            self.periodic.every(0.001, self._release_due)
        #: real time: how far the wall-clock steps fall behind (see _tick and _finish)
        self.pace: PaceMonitor | None = None
        self._next_lag_report = 1.0           # [s behind] warn when the lag first exceeds it
        if self.mode == 'realtime' and hasattr(self.engine, 'tick'):
            self.pace = PaceMonitor(self.scenario.period_ns / 1e9 / self.rate_factor)
            self.periodic.every(self.pace.pace_s, self._tick)

    def _declare_run_parameters(self) -> float:
        """mode, timeouts, recording, rate_factor; returns batch_ms (its use needs the
        engine)."""
        self.mode = self._param('mode', 'lockstep', 'lockstep: advance only when every input '
                                'of the step has arrived (deterministic); realtime: paced by '
                                'the wall clock with the latest inputs held')
        if self.mode not in MODES:
            raise StartupError(f'parameter mode: must be one of {list(MODES)} '
                               f'(got {self.mode!r})')
        self.input_timeout_s = self._positive('input_timeout_s', 10.0,
                                              'give up (exit 3) after this long [s, wall time] '
                                              'without the input the next step needs')
        self.startup_timeout_s = self._positive('startup_timeout_s', STARTUP_TIMEOUT_S,
                                                'give up (exit 3) if the graph is not '
                                                'connected after this long [s, wall time]')
        self.recording = bool(self._param('recording', False, 'a recorder subscribes to every '
                                          'topic: wait for it before the first step'))
        extra = self._param('extra_subscribers', 0, 'further subscribers of the main output '
                            'to wait for before the first step, beyond the scenario\'s and the '
                            'recorder (a bag player pacing on the estimates: 1)')
        if not isinstance(extra, int) or isinstance(extra, bool) or extra < 0:
            raise StartupError('parameter extra_subscribers: must be an integer >= 0 '
                               f'(got {extra!r})')
        #: a matched count alone cannot tell which readers matched: a pacing player's reader
        #: could otherwise stand in for the recorder's, which then misses the first samples
        self.extra_subscribers = extra
        batch_ms = self._param('batch_ms', BATCH_MS, 'a node off the critical path of the '
                               'loop (an observer without feed-forward, the injector) takes '
                               'its inputs in batches this often [ms, wall]: fewer wake-ups; '
                               '0: off')
        if not isinstance(batch_ms, (int, float)) or batch_ms < 0:
            raise StartupError(f'parameter batch_ms: must be a number >= 0 (got {batch_ms!r})')
        self.rate_factor = self._positive('rate_factor', 1.0, 'realtime mode: simulated seconds '
                                          'per wall second')
        return float(batch_ms)

    def _make_engine(self) -> None:
        """The lock-step engine of this node's role (ROS-free, vessel_formation.lockstep)."""
        if self.mode == 'lockstep':
            try:
                self.scenario.faults.check_lockstep(self.scenario.source)
            except ConfigError as err:
                raise StartupError(f'parameter scenario_file: {err}') from err
        try:
            self.engine = self.ENGINE(self.scenario, self.vessel,
                                      realtime=self.mode == 'realtime')
        except (ConfigError, KeyError, ValueError) as err:
            raise StartupError(str(err)) from err

    def _make_outputs(self) -> None:
        """The main output's publisher, and the further outputs (the simulator at sea: truth,
        applied wrench), with the subscribers each must have before the first step."""
        out = self.engine.output_key()
        self._encode, msg_type = self._encoder(out)
        self._fields, self._encode_fields, self._seen = self._codec(out)
        self.publisher = self.create_publisher(msg_type, out.topic, DATA_QOS)
        #: its topic (``Publisher.topic_name`` asks rcl on every call: 2 % of a group process)
        self._topic = self.publisher.topic_name
        realtime = self.mode == 'realtime'
        self._expected = expected_subscribers(self.scenario, out, recording=self.recording,
                                              realtime=realtime) + self.extra_subscribers
        #: further outputs, no faults on them
        self.extra: dict[Key, tuple[Any, Callable[[Emission], bytes], int]] = {}
        for key in self.engine.output_keys()[1:]:
            encode, extra_type = self._encoder(key)
            self.extra[key] = (self.create_publisher(extra_type, key.topic, DATA_QOS), encode,
                               expected_subscribers(self.scenario, key,
                                                    recording=self.recording,
                                                    realtime=realtime))
        #: in-process subscribers of the output (:func:`link_in_process`): called with every
        #: payload published on DDS, in the order published
        self.local_listeners: list[Callable[[bytes], None]] = []
        #: ... and of each further output (topic -> listeners; an in-process recorder's)
        self.extra_listeners: dict[str, list[Callable[[bytes], None]]] = {
            key.topic: [] for key in self.extra}
        #: ... and of the main output, those that take the bytes, not the value (the bundle
        #: to a recorder in another process, nodes.bundle)
        self.taps: list[Callable[[bytes], None]] = []
        #: further publishers of the process, with their expected subscribers, that must be
        #: matched before this node announces itself (the bundle's: the recorder's reader)
        self.startup_publishers: list[tuple[Any, int]] = []

    def _make_faults(self) -> None:
        """faults.topics on the main output, and faults.kill of this node."""
        faults = self.scenario.faults
        topic = self.engine.output_key().topic
        link = faults.link(topic)
        #: faults.topics acting on this node's output (None: every message goes out as is)
        self.link: FaultyLink[bytes] | None = (FaultyLink(link, faults.seed, topic)
                                               if link else None)
        self._delayed: list[tuple[float, int, bytes]] = []   # (due wall time, seq, message)
        self._seq = 0
        kill_s = faults.kill_time_s(node_path(self.vessel, self.engine.role))
        #: faults.kill: the stamp from which this node is dead [ns]; None: it lives
        self.kill_at_ns = None if kill_s is None else round(kill_s * 1e9)
        #: True in a node process of its own (run_node): a kill is a real SIGKILL; in a test
        #: process the node only stops, as if it had died
        self.allow_kill = False

    def _make_inputs(self, batch_ms: float) -> None:
        """A raw subscription per input stream; nodes off the loop's critical path batch."""
        self.batch_s = (batch_ms / 1000.0 if off_critical_path(
            self.scenario, self.engine, realtime=self.mode == 'realtime') else 0.0)
        self.inputs = []
        #: the message handler of each input topic (serialized CDR bytes in)
        self.handlers: dict[str, Callable[[bytes], None]] = {}
        for key in self.engine.inboxes:
            msg_cls, decode = ((Odometry, decode_odometry) if key.role == ODOM
                               else (WrenchStamped, decode_wrench))
            handler = self.handlers[key.topic] = self._callback(key, decode)
            self.inputs.append(self.create_subscription(
                msg_cls, key.topic, handler, DATA_QOS, raw=True))

    def _make_barrier(self) -> None:
        """The start barrier: every node of the run connected and announced, same digest."""
        ready_nodes = self._param('ready_nodes', 0, 'nodes of the run that must be connected '
                                  'before anyone starts; 0: the scenario\'s graph (plus the '
                                  'recorder when recording)')
        if not isinstance(ready_nodes, int) or ready_nodes < 0:
            raise StartupError(f'parameter ready_nodes: must be an integer >= 0 '
                               f'(got {ready_nodes!r})')
        count = ready_nodes or run_node_count(self.scenario, self.recording)
        self.barrier = StartBarrier(self, count, self.digest,
                                    finishers=run_finishers(self.scenario, count),
                                    names=None if ready_nodes else run_node_names(
                                        self.scenario, self.recording))

    def quiet_subscriptions(self) -> list[Any]:
        """Lean-loop hint: subscriptions whose messages may be taken up to
        ``runner.QUIET_S`` late, outside the wait set: the start barrier's while the node
        runs (once started it needs the announcements only when it has finished)."""
        return [self.barrier.subscription] if self._ready and self.exit_code is None else []

    def poll(self) -> float:
        """Lean-loop hook: run the periodic checks that are due; seconds until the next.
        Called on every wake-up of the loop, for every node of the process (24 in a group
        process): nothing due is the common case, answered first."""
        now = self._now()
        if self.link is None and now < self.periodic.next_due:
            return self.periodic.next_due - now
        due = self.periodic.poll(now)
        if self._delayed:
            due = min(due, self._delayed[0][0])
        if self._held_due is not None:
            due = min(due, self._held_due)
        return max(0.0, due - self._now())

    # ------------------------------------------------------------------ parameters
    def _param(self, name: str, default: Any, text: str, **kwargs: Any) -> Any:
        return declare(self, name, default, text, **kwargs)

    def _positive(self, name: str, default: float, text: str) -> float:
        return declare_positive(self, name, default, text)

    def _load_scenario(self) -> Scenario:
        path = self._param('scenario_file', '', 'the scenario YAML every node of the run '
                           'reads (models, disturbances, graph, gains)', read_only=True)
        if not path:
            raise StartupError('parameter scenario_file: required (a scenario YAML path)')
        try:
            duration = self._param('duration_s', 0.0, 'simulated time [s]; 0: the scenario\'s')
            rate = self._param('rate_hz', 0.0, 'sample rate [Hz]; 0: the scenario\'s')
            run, digest = _run_scenario(Path(path), duration, rate)
            ff = self._param('feedforward', run.controller.feedforward,
                             'controllers subtract the disturbance estimate from the command '
                             '(a run-level setting: every node must agree)')
            #: digest of the run-level scenario (the recorder's too), announced at start
            self.digest = digest
            return run.with_overrides(feedforward=bool(ff))
        except ConfigError as err:
            raise StartupError(f'parameter scenario_file: {err}') from err

    def _vessel_param(self) -> str:
        default = self.get_namespace().strip('/').split('/')[-1]
        vessel = self._param('vessel', default, 'the vessel this node serves (default: the '
                             'last element of the node namespace)')
        if vessel not in self.scenario.vessels:
            raise StartupError(f'parameter vessel: {vessel!r} is not a vessel of '
                               f'{self.scenario.source} {list(self.scenario.vessels)}')
        return vessel

    def configure(self, scenario: Scenario) -> Scenario:
        """Role-specific parameters (overridden by subclasses); returns the scenario to run."""
        return scenario

    # ------------------------------------------------------------------ plumbing
    @staticmethod
    def _now() -> float:
        """Steady wall time [s] (never ROS time: waiting on sim time would deadlock)."""
        return time.monotonic()

    def _encoder(self, key: Key) -> tuple[Callable[[Emission], bytes], type]:
        """Serialize an emission straight to CDR bytes (see :mod:`vessel_formation.wire.cdr`)."""
        fields, encode, _ = self._codec(key)
        return (lambda em: encode(*fields(em))), (Odometry if key.role == ODOM else WrenchStamped)

    @staticmethod
    def _codec(key: Key) -> tuple[Callable[[Emission], tuple[Any, ...]],
                                  Callable[..., bytes], Callable[..., tuple[int, Any, Any]]]:
        """(the wire fields of an emission, their encoder, what a subscriber decodes from
        them): one place for both, so the value an in-process subscriber is handed is the
        one :func:`decode_odometry` / :func:`decode_wrench` would read from the bytes."""
        if key.role == ODOM:
            odom = OdometryCodec(WORLD_FRAME, base_frame(key.vessel))

            def odom_fields(em: Emission) -> tuple[Any, ...]:
                eta, nu = em.value
                qz, qw = yaw_to_quaternion(float(eta[2]))
                return (em.stamp_ns, float(eta[0]), float(eta[1]), qz, qw, float(nu[0]),
                        float(nu[1]), float(nu[2]))

            def odom_seen(stamp: int, x: float, y: float, qz: float, qw: float, u: float,
                          v: float, r: float) -> tuple[int, Any, str | None]:
                return odometry_value(int(stamp), (x, y, 0.0, 0.0, 0.0, qz, qw),
                                      (u, v, 0.0, 0.0, 0.0, r))
            return odom_fields, odom.encode, odom_seen
        wrench = WrenchCodec(base_frame(key.vessel))

        def wrench_fields(em: Emission) -> tuple[Any, ...]:
            tau = em.value
            return em.stamp_ns, float(tau[0]), float(tau[1]), float(tau[2])

        def wrench_seen(stamp: int, fx: float, fy: float, tz: float
                        ) -> tuple[int, Any, str | None]:
            return wrench_value(int(stamp), (fx, fy, tz))
        return wrench_fields, wrench.encode, wrench_seen

    def _callback(self, key: Key, decode: Callable[..., tuple[int, Any, str | None]]
                  ) -> Callable[[bytes], None]:
        # the frames the project's publishers use (REP-105): anything else is rejected
        frames = ((WORLD_FRAME, base_frame(key.vessel)) if key.role == ODOM
                  else (base_frame(key.vessel),))
        period, n_steps = self.engine.clock.period_ns, self.engine.clock.n_steps
        topic, shared = key.topic, _DECODED

        def on_message(data: bytes) -> None:
            if self._closing is not None:
                return                         # finished (or killed): inputs change nothing
            last = shared.get(topic)
            if last is not None and last[0] is data:     # in process: decoded already
                stamp, value, bad_field = last[1]
            else:
                try:
                    decoded = decode(data, *frames)
                except Rejected as err:
                    self._reject(key, err.reason, err.detail)
                    return
                except ValueError as err:
                    self._reject(key, f'malformed message ({err})')
                    return
                shared[topic] = (data, decoded)
                stamp, value, bad_field = decoded
            if bad_field is not None:
                self._reject(key, f'non-finite {bad_field}')
                return
            problem = stamp_problem(stamp, period, n_steps)
            if problem is not None:
                self._reject(key, *problem)
                return
            # the decode checked every field for finiteness (bad_field): not again
            out, reason = self.engine.on_input(key, stamp, value, finite=True)
            if reason is not None:
                self._reject(key, reason)
            self._emit(out)
        return on_message

    def _reject(self, key: Key, reason: str, detail: str = '') -> None:
        label = f'{key.topic}: {reason}'
        self.rejected[label] = self.rejected.get(label, 0) + 1
        self.get_logger().warning(f'dropped a message on {label}{detail}',
                                  throttle_duration_sec=1.0)

    def _emit(self, emissions: list[Emission]) -> None:
        if not self._ready:
            self._pending.extend(emissions)
            return
        for i, em in enumerate(emissions, 1):
            if self.kill_at_ns is not None and em.stamp_ns >= self.kill_at_ns:
                self._die(em.stamp_ns)
                return
            self.publish(em)
            if i % PUBLISH_CHUNK == 0 and not self._wait_acked():   # a long burst
                self._finish(EXIT_TIMEOUT, 'subscribers stopped acknowledging samples')
                return
        if self.engine.k != self._k_seen:
            self._k_seen = self.engine.k
            self._t_progress = self._now()
        if self.engine.done and self._closing is None:
            self._finish(EXIT_OK, 'run complete')

    def publish(self, em: Emission) -> None:
        extra = self.extra.get(em.key)
        if extra is not None:
            payload = extra[1](em)
            extra[0].publish(payload)
            for listener in self.extra_listeners[em.key.topic]:
                listener(payload)
            return
        if self.link is None:
            if not self.local_listeners:
                self._out(self._encode(em))
                return
            fields = self._fields(em)
            data = self._encode_fields(*fields)
            try:
                # in-process subscribers take the value decoded from these very bytes
                # (_DECODED) without parsing them: their frames are the publisher's own
                _DECODED[self._topic] = (data, self._seen(*fields))
            except Rejected:
                pass                           # each subscriber decodes it and says why
            self._out(data)
            return
        data = self._encode(em)
        if em.stamp_ns >= self.engine.clock.stamp(self.engine.clock.n_steps):
            # the end-of-run sample is never faulted, so every node can tell the run is over;
            # whatever is held back or delayed goes out before it
            self._release_all()
            self._out(data)
            return
        self._send(self.link.route(data))
        if self.link.holding and self._held_due is None:
            self._held_due = self._now() + REORDER_HOLD_S

    def _out(self, payload: bytes) -> None:
        """One message of the output: on DDS, and to the in-process subscribers."""
        self.publisher.publish(payload)
        for listener in self.local_listeners:
            listener(payload)
        for tap in self.taps:
            tap(payload)

    def _send(self, routed: list[tuple[float, bytes]]) -> None:
        scale = self.rate_factor if self.mode == 'realtime' else 1.0  # simulated s per wall s
        for delay_s, payload in routed:
            if delay_s <= 0.0:
                self._out(payload)
            else:
                heapq.heappush(self._delayed, (self._now() + delay_s / scale, self._seq, payload))
                self._seq += 1
        if self.link is not None and not self.link.holding:
            self._held_due = None

    def _release_due(self) -> None:
        """Publish the delayed messages whose time has come (faults.topics delay_s), and a
        held-back one that waited REORDER_HOLD_S for a successor."""
        now = self._now()
        if self._held_due is not None and now >= self._held_due and self.link is not None:
            self._send(self.link.flush())
        while self._delayed and self._delayed[0][0] <= now:
            self._out(heapq.heappop(self._delayed)[2])

    def _release_all(self) -> None:
        if self.link is None:
            return
        for _, payload in self.link.flush():
            self._out(payload)
        self._held_due = None
        while self._delayed:
            self._out(heapq.heappop(self._delayed)[2])

    def _die(self, stamp_ns: int) -> None:
        """faults.kill: end abruptly, as a crashed process would (no flush, no goodbye)."""
        self.get_logger().error(f'faults.kill: this node dies at t={stamp_ns / 1e9:.3f} s '
                                '(fault injection)')
        if self.allow_kill:
            os.kill(os.getpid(), signal.SIGKILL)
        self._delayed.clear()
        self._closing = 'faults.kill'
        self.exit_code = EXIT_KILLED

    def fault_report(self) -> list[str]:
        """What fault injection and degraded inputs did to this node, one line each."""
        lines = []
        if self.link is not None:
            lines.append(f'faults on {self.publisher.topic_name}: {self.link.summary()}')
        lines += [f'{what}: {n} steps' for what, n in sorted(self.engine.degraded.items())]
        return lines

    @property
    def ack_timeout_s(self) -> float:
        """How long [s, wall] subscribers may take to acknowledge every sample."""
        return max(self.input_timeout_s, ACK_TIMEOUT_S)

    def _not_acked(self, pub: Any) -> None:
        self.get_logger().error(f'{pub.topic_name}: not every subscriber acknowledged within '
                                f'{self.ack_timeout_s:g} s')

    def _wait_acked(self) -> bool:
        """Block until every subscriber acknowledged every sample (False after the timeout)."""
        deadline = self._now() + self.ack_timeout_s
        for pub in [self.publisher] + [e[0] for e in self.extra.values()]:
            while not pub.wait_for_all_acked(Duration(seconds=0.5)):
                if self._now() > deadline or not self.context.ok():
                    self._not_acked(pub)
                    return False
        return True

    def _finish(self, code: int, why: str) -> None:
        """End the run with ``code``. A run that completed first stays until every subscriber
        acknowledged every sample (exiting earlier would lose them), without blocking: the
        other nodes of the process go on meanwhile (:meth:`_ack_check`)."""
        if self._closing is not None:
            return
        self._closing = why
        self._release_all()
        for line in self.fault_report():
            self.get_logger().warning(line)
        if code != EXIT_OK:
            self.get_logger().error(why)
            self._close(code)
            return
        self._ack_deadline = self._now() + self.ack_timeout_s
        self._ack_check()
        if self.exit_code is None:
            self.periodic.every(ACK_CHECK_S, self._ack_check)

    def _ack_check(self) -> None:
        """A completed run: close once every subscriber acknowledged every sample (exit 3
        if that takes longer than the larger of ``input_timeout_s`` and ACK_TIMEOUT_S)."""
        if self._closing is None or self.exit_code is not None:
            return
        code = EXIT_OK
        for pub in [self.publisher] + [e[0] for e in self.extra.values()]:
            if not pub.wait_for_all_acked(Duration(seconds=0)):
                if self._now() <= self._ack_deadline and self.context.ok():
                    return
                self._not_acked(pub)
                code = EXIT_TIMEOUT
                break
        cpu = time.process_time() - self._cpu_ready
        steps = max(1, self.engine.k)
        wall = self._now() - self._t_ready
        if code == EXIT_OK:
            self.get_logger().info(f'{self._closing}: {self.engine.k} steps in {wall:.2f} s '
                                   f'wall ({steps / wall:.0f} steps/s, '
                                   f'{1e6 * cpu / steps:.0f} us CPU per step)')
        if self.pace is not None:
            sim_s = self.scenario.n_steps * self.scenario.period_ns / 1e9
            line = self.pace.summary(sim_s, wall, self.rate_factor)
            (self.get_logger().warning if self.pace.behind
             else self.get_logger().info)(line)
        self._close(code)

    def request_stop(self) -> None:
        """SIGINT/SIGTERM in a process that drains on a signal (``vessel_nodes --record``,
        the recorder's host): this node ends at once, as in a process of its own without a
        drain (exit 130), and the loop goes on for the recorder's drain alone."""
        if self.exit_code is None:
            self._closing = self._closing or 'stopped'
            self.periodic.stop(self._ack_check)
            self.exit_code = EXIT_INTERRUPTED

    def _close(self, code: int) -> None:
        self.periodic.stop(self._ack_check)
        self.exit_code = code
        self.barrier.announce_done()

    # ------------------------------------------------------------------ timers
    def _startup_check(self) -> None:
        if self._ready or self.exit_code is not None:
            return
        gaps = endpoint_gaps([(self.publisher, self._expected)]
                             + [(e[0], e[2]) for e in self.extra.values()]
                             + self.startup_publishers, self.inputs)
        connected = self.barrier.update(not gaps)
        mismatch = self.barrier.mismatch_text()
        if mismatch is not None:
            self._finish(EXIT_BAD_PARAMETER, mismatch)
            return
        if not connected:
            waited = self._now() - self._t_start
            timed_out = waited > self.startup_timeout_s
            if timed_out or (waited > STARTUP_WARN_FRACTION * self.startup_timeout_s
                             and not self._warned):
                why = (f"waiting for {'; '.join(gaps) if gaps else self.barrier.status()}; "
                       + self.barrier.discovery_status())
                if timed_out:
                    self._finish(EXIT_TIMEOUT, 'the graph did not connect within '
                                 f'{self.startup_timeout_s:g} s: {why}')
                else:
                    self._warned = True      # once, long before the timeout ends
                    self.get_logger().warning(f'not connected after {waited:.0f} of '
                                              f'{self.startup_timeout_s:g} s: {why}')
            return
        self._ready = True
        self._cpu_ready = time.process_time()
        self._t_ready = self._now()
        if self.pace is not None:
            self.pace.start(self._t_ready)
        self.periodic.stop(self._startup_check)    # no more wake-ups at 100 Hz once running
        self._t_progress = self._now()
        pending, self._pending = self._pending, []
        self._emit(self.engine.start() + pending)

    def _tick(self) -> None:
        """Real-time mode: the simulator's wall-clock step; says when it falls behind (the
        lag first past 1 s, 2 s, 4 s, ...)."""
        if self._ready and self._closing is None:
            out = self.engine.tick()
            if self.pace is not None:        # before _emit: the last step ends the run
                lag = self.pace.step(self._now(), self.engine.k - 1)   # k = 0 came at start
                if lag > self._next_lag_report:
                    self.get_logger().warning(
                        f'real time: step {self.engine.k} is {lag:.2f} s behind the wall clock '
                        f'({self.pace.late_steps} of {self.engine.k} steps late so far)')
                    self._next_lag_report *= 2
            self._emit(out)

    def _watchdog(self) -> None:
        if not self._ready or self._closing is not None:
            return
        if self._now() - self._t_progress > self.input_timeout_s:
            waiting = ', '.join(f'{key.topic} at t={stamp / 1e9:.3f} s'
                                for key, stamp in self.engine.missing())
            self._finish(EXIT_TIMEOUT, f'no progress for {self.input_timeout_s:g} s at step '
                         f'{self.engine.k}: waiting for {waiting}')

    def _publish_diagnostics(self) -> None:
        status = DiagnosticStatus(
            level=DiagnosticStatus.WARN if self.rejected else DiagnosticStatus.OK,
            name=self.get_fully_qualified_name(),
            message=f'step {self.engine.k} of {self.engine.clock.n_steps}',
            values=[KeyValue(key=k, value=str(v)) for k, v in self.rejected.items()]
            + [KeyValue(key=f'fault {k}', value=str(v))
               for k, v in (self.link.counts.items() if self.link else ())]
            + [KeyValue(key=k, value=str(v)) for k, v in self.engine.degraded.items()]
            + ([KeyValue(key='real time: late steps', value=str(self.pace.late_steps)),
                KeyValue(key='real time: behind [s]', value=f'{self.pace.lag_s:.3f}')]
               if self.pace is not None else []))
        self.diagnostics.publish(DiagnosticArray(status=[status]))

    @property
    def finished(self) -> bool:
        return self.exit_code is not None


_ODOM_FIELDS = ('pose.pose.position.x', 'pose.pose.position.y', 'pose.pose.orientation.x',
                'pose.pose.orientation.y', 'pose.pose.orientation.z', 'pose.pose.orientation.w',
                'twist.twist.linear.x', 'twist.twist.linear.y', 'twist.twist.angular.z')


def off_critical_path(scenario: Scenario, engine: Any, *, realtime: bool = False) -> bool:
    """Whether no step of the loop waits for ``engine``'s output: no graph node reads it (a
    leaf, e.g. an observer without feed-forward) or it runs a window ahead (the injector).
    Such a node, like the recorder, may take its inputs in ``batch_ms`` batches."""
    leaf = expected_subscribers(scenario, engine.output_key(), recording=False,
                                realtime=realtime) == 0
    return leaf or getattr(engine, 'window', 0) > 0


def stamp_problem(stamp: int, period_ns: int, n_steps: int) -> tuple[str, str] | None:
    """(reason, detail) if ``stamp`` [ns] is not a sample time k * period_ns of the run
    (k = 0 ... n_steps); every publisher of the graph stamps on that grid. Without this a
    stamp from another clock (wall time, 1.7e18 ns) would sit in an inbox for ever."""
    if 0 <= stamp <= n_steps * period_ns and stamp % period_ns == 0:
        return None
    detail = f' (got {stamp} ns; the grid is k x {period_ns} ns, k = 0..{n_steps})'
    if stamp < 0:
        return 'stamp before the start of the run', detail
    if stamp > n_steps * period_ns:
        return 'stamp after the end of the run', detail
    return 'stamp not on the sample grid', detail


def odometry_value(stamp: int, p: tuple[float, ...], t: tuple[float, ...],
                   frames: Callable[[], tuple[str, str] | None] | None = None
                   ) -> tuple[int, Any, str | None]:
    """(stamp, (eta, nu), first non-finite field) of odometry fields ``p`` = (x, y, z, qx, qy,
    qz, qw) and ``t`` = (u, v, w, p, q, r); eta as consumers see it (psi through the
    quaternion; the general yaw formula for non-planar orientations). ``frames``: the
    frame-id problem, if any (asked only of finite, plausible values).

    Raises :class:`~wire.cdr.Rejected` for finite values beyond the plausibility limits of
    :mod:`wire.cdr` (a non-unit quaternion, |u| > 1e3 m/s, ...) or a frame problem."""
    x, y, _, qx, qy, qz, qw = p
    u, v, r = t[0], t[1], t[5]
    bad = first_non_finite(_ODOM_FIELDS, (x, y, qx, qy, qz, qw, u, v, r))
    if bad is not None:
        return stamp, None, bad
    problem = odometry_problem(p, t)
    if problem is None and frames is not None:
        problem = frames()
    if problem is not None:
        raise Rejected(*problem)
    if qx == 0.0 and qy == 0.0:
        psi = quaternion_to_yaw(qz, qw)
    else:
        psi = math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
    return stamp, (np.array([x, y, psi]), np.array([u, v, r])), None


#: codecs of the frame ids subscribers expect, for the byte-for-byte comparison first
_ODOM_FRAMES: dict[tuple[str, str], OdometryCodec] = {}
_WRENCH_FRAMES: dict[str, WrenchCodec] = {}


def decode_odometry(data: bytes, frame_id: str | None = None,
                    child_frame_id: str | None = None) -> tuple[int, Any, str | None]:
    """(stamp, (eta, nu), first non-finite field) of serialized odometry
    (:func:`odometry_value`).

    Raises ``ValueError`` for a malformed payload and :class:`~wire.cdr.Rejected` for finite
    values beyond the plausibility limits of :mod:`wire.cdr` or, when given, frame ids other
    than ``frame_id``/``child_frame_id``."""
    stamp, p, t = OdometryCodec.decode(data)
    if frame_id is None and child_frame_id is None:
        return odometry_value(stamp, p, t)

    def frames() -> tuple[str, str] | None:
        if frame_id and child_frame_id:
            codec = _ODOM_FRAMES.get((frame_id, child_frame_id))
            if codec is None:
                codec = _ODOM_FRAMES[frame_id, child_frame_id] = OdometryCodec(
                    frame_id, child_frame_id)
            if codec.has_frames(data):       # as the project's publishers write them
                return None
        frame, child = OdometryCodec.frames(data)
        return (frame_problem('header.frame_id', frame, frame_id) if frame_id else None) \
            or (frame_problem('child_frame_id', child, child_frame_id) if child_frame_id
                else None)
    return odometry_value(stamp, p, t, frames)


def wrench_value(stamp: int, values: tuple[float, float, float],
                 frame: Callable[[], tuple[str, str] | None] | None = None
                 ) -> tuple[int, Any, str | None]:
    """(stamp, [fx, fy, tz], first non-finite field) of the wrench fields ``values`` =
    (force.x, force.y, torque.z); raises :class:`~wire.cdr.Rejected` beyond
    ``cdr.MAX_WRENCH`` or for the problem ``frame`` returns."""
    bad = first_non_finite(WRENCH_FIELD_NAMES, values)
    if bad is not None:
        return stamp, None, bad
    problem = wrench_problem(values)
    if problem is None and frame is not None:
        problem = frame()
    if problem is not None:
        raise Rejected(*problem)
    return stamp, np.array(values), None


def decode_wrench(data: bytes, frame_id: str | None = None) -> tuple[int, Any, str | None]:
    """(stamp, [fx, fy, tz], first non-finite field) of a serialized WrenchStamped; raises
    ``ValueError`` if malformed, :class:`~wire.cdr.Rejected` beyond ``cdr.MAX_WRENCH`` or
    (when given) in another frame than ``frame_id``."""
    stamp, force, torque = WrenchCodec.decode(data)
    values = (force[0], force[1], torque[2])
    if frame_id is None:
        return wrench_value(stamp, values)

    def frame() -> tuple[str, str] | None:
        codec = _WRENCH_FRAMES.get(frame_id)
        if codec is None:
            codec = _WRENCH_FRAMES[frame_id] = WrenchCodec(frame_id)
        if codec.has_frame(data):            # as the project's publishers write it
            return None
        return frame_problem('header.frame_id', WrenchCodec.frame(data), frame_id)
    return wrench_value(stamp, values, frame)


def override_gains(scenario: Scenario, vessel: str, method: str | None,
                   gains: dict[str, Any]) -> Scenario:
    """The scenario with ``vessel``'s observer method/gains replaced (node parameters)."""
    spec = scenario.vessels[vessel]
    m = parse_method(method) if method else spec.observer
    base = gains_to_config(spec.gains if m == spec.observer else scenario.observer_gains[m])
    base.update(gains)
    new = replace(spec, observer=m, gains=gains_from_config(m, base, 'observer parameters'))
    return replace(scenario, vessels={**scenario.vessels, vessel: new})



def link_in_process(nodes: list[Any], post: Callable[[Callable[[bytes], None], bytes], None]
                    ) -> int:
    """Deliver messages between the nodes of one process without DDS.

    For every input of a node that another node of ``nodes`` publishes, the DDS subscription
    is dropped and the publisher hands each payload it publishes (the very bytes DDS carries)
    to ``post(handler, payload)``, which queues it for the subscriber's handler. The topic is
    still published on DDS for every other subscriber (recorder, other processes), whose
    expected count is lowered by the in-process ones. Returns the number of links made.

    Publishers are the engine nodes (their main output and further outputs); subscribers are
    the engine nodes and any other node with ``inputs`` (its data subscriptions, which its
    start-up check reads) and ``handlers`` (topic -> raw handler): a recorder hosted in a
    ``vessel_nodes --record`` process.

    Fast DDS delivers to readers of the same participant synchronously in the publisher's
    thread and then wakes the wait set: measured here ~230 us of wall time per message, more
    than a delivery to another process; see docs/performance.md."""
    sources: dict[str, tuple[EngineNode, Key | None]] = {}
    for n in nodes:
        if isinstance(n, EngineNode):
            sources[n.publisher.topic_name] = (n, None)
            for key in n.extra:
                sources[key.topic] = (n, key)
    links = 0
    for node in nodes:
        if not (hasattr(node, 'inputs') and hasattr(node, 'handlers')):
            continue
        for sub in list(node.inputs):
            source, key = sources.get(sub.topic_name, (None, None))
            if source is None or source is node:
                continue
            handler = node.handlers[sub.topic_name]
            listener = lambda data, h=handler: post(h, data)   # noqa: E731
            if key is None:
                source.local_listeners.append(listener)
                source._expected -= 1
            else:
                pub, encode, expected = source.extra[key]
                source.extra_listeners[key.topic].append(listener)
                source.extra[key] = (pub, encode, expected - 1)
            node.inputs.remove(sub)
            node.destroy_subscription(sub)
            links += 1
    return links
