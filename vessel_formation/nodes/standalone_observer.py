"""``observer`` without a scenario file: the disturbance observer on any vessel's topics.

Started as ``ros2 run vessel_formation observer --ros-args -p model:=PRESET|MODEL.yaml
[-p method:=tsmo -p ke1:=...] [-r odom:=/boat/nav/odom -r control_wrench:=/boat/cmd]``
(docs/observer_on_your_vessel.md). It subscribes to the relative topics ``odom``
(``nav_msgs/Odometry``; twist in the child frame, REP-105) and ``control_wrench``
(``geometry_msgs/WrenchStamped``, the wrench applied from its stamp until the next one) and
publishes ``disturbance_estimate`` (``WrenchStamped``) stamped with the odometry stamp it
belongs to, in the odometry's child frame, plus ``/diagnostics``. The pairing of irregular
odometry with held commands, the reorder window and the drop counters are the ROS-free
:class:`vessel_formation.pairing.LiveObserver`; this node converts messages and reports.

Time: stamps are the messages' own; the node's clock (``use_sim_time`` follows ``/clock``)
only serves the latency reported in the diagnostics. Timeouts use the steady wall clock.
"""
from __future__ import annotations

import time
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import WrenchStamped
from nav_msgs.msg import Odometry
from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Header

from vessel_formation.errors import ConfigError
from vessel_formation.models import PRESETS
from vessel_formation.nodes.base import (
    ACK_TIMEOUT_S,
    DATA_QOS,
    EXIT_OK,
    StartBarrier,
    StartupError,
    declare,
    decode_odometry,
    decode_wrench,
    endpoint_gaps,
)
from vessel_formation.observers import (
    gain_info,
    gains_class,
    gains_from_config,
    gains_to_config,
    make_observer,
    observer_names,
    parse_method,
    read_gains_file,
)
from vessel_formation.pairing import LiveObserver
from vessel_formation.reestimation import model_from_arg
from vessel_formation.wire.cdr import OdometryCodec, Rejected, WrenchCodec
from vessel_formation.wire.names import CONTROL_WRENCH, DISTURBANCE_ESTIMATE, ODOM

NODE_NAME = 'observer'
#: reliable inputs (what a recorder or the bag player offers; nothing lost on a replay) or
#: best effort (matches any publisher, the sensor-data convention of REP-2003)
RELIABILITY = {'reliable': ReliabilityPolicy.RELIABLE,
               'best_effort': ReliabilityPolicy.BEST_EFFORT}
#: the node's periodic checks (diagnostics, timeouts) run at least this often [s, wall]
CHECK_PERIOD_S = 0.05
#: exit_when_unpublished: the odometry publisher gone and nothing taken for this long [s, wall]
EXIT_QUIET_S = 0.3


def input_qos(reliability: str) -> QoSProfile:
    """Input QoS: reliable keeps the data QoS of the project's graph (deep history)."""
    if reliability == 'reliable':
        return DATA_QOS
    return QoSProfile(reliability=ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.VOLATILE,
                      history=HistoryPolicy.KEEP_LAST, depth=100)


class StandaloneObserverNode(Node):
    """The observer on a vessel's own topics (see the module docstring)."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(NODE_NAME, **kwargs)
        self.wall = Clock(clock_type=ClockType.STEADY_TIME)
        self.exit_code: int | None = None
        self._configure()
        self.est_pub = self.create_publisher(WrenchStamped, DISTURBANCE_ESTIMATE, DATA_QOS)
        self.diagnostics = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        qos = input_qos(self.reliability)
        self.odom_sub = self.create_subscription(Odometry, ODOM, self._on_odom, qos, raw=True)
        self.cmd_sub = self.create_subscription(WrenchStamped, CONTROL_WRENCH, self._on_command,
                                                qos, raw=True)
        self.odom_topic = self.odom_sub.topic_name
        self.cmd_topic = self.cmd_sub.topic_name
        self.rejected: dict[str, int] = {}
        self._codecs: dict[str, WrenchCodec] = {}
        self.child_frame: str | None = None
        self.published = 0
        self._t_start = self._now()
        self._t_first_odom: float | None = None
        self._t_input: float | None = None         # the last message in [s, wall]
        self._warned_no_command = False
        self._next_check = 0.0
        self._next_diag = 0.0
        self._cpu_first: float | None = None       # process time at the first odometry
        #: driven by the lean loop (poll() after every batch): release there, not per message
        self.batched = False
        announce = self._param('announce_ready', False, 'join the start barrier '
                               '(/vessel_formation/ready) once both inputs have a publisher '
                               '(a replay\'s player waits for it)', read_only=True)
        self.barrier = StartBarrier(self, 0) if announce is True else None
        self.create_timer(CHECK_PERIOD_S, self._check, clock=self.wall)
        self.get_logger().info(
            f'observer {self.method.value} ({self.model_name}) on {self.odom_topic} and '
            f'{self.cmd_topic} -> {self.est_pub.topic_name}; reorder window '
            f'{self.window_s:g} s, lag compensation {"on" if self.lag else "off"}')

    # ------------------------------------------------------------------ parameters
    def _param(self, name: str, default: Any, text: str, **kwargs: Any) -> Any:
        return declare(self, name, default, text, **kwargs)

    def _number(self, name: str, default: float, text: str, *, minimum: float,
                strict: bool = False) -> float:
        value = self._param(name, default, text)
        ok = (not isinstance(value, bool) and isinstance(value, (int, float))
              and (value > minimum if strict else value >= minimum))
        if not ok:
            sign = '>' if strict else '>='
            raise StartupError(f'parameter {name}: must be a number {sign} {minimum:g} '
                               f'(got {value!r})')
        return float(value)

    def _configure(self) -> None:
        self._param('scenario_file', '', 'empty here: the node runs on its own topics (with a '
                    'scenario file it is a node of the project\'s graph)', read_only=True)
        model = self._param('model', '', 'the vessel model: a preset ('
                            + ', '.join(sorted(PRESETS)) + ') or a model YAML file '
                            '(docs/scenario.md); required without scenario_file',
                            read_only=True)
        if not model:
            raise StartupError('parameter model: required without scenario_file (a preset: '
                               f'{", ".join(sorted(PRESETS))}, or a model YAML file)')
        try:
            self.model = model_from_arg('', str(model), field='parameter model')
        except ConfigError as err:
            raise StartupError(str(err)) from err
        self.model_name = str(model)
        self.vessel = self._param('vessel', self.get_namespace().strip('/').split('/')[-1]
                                  or 'vessel', 'the vessel (names its gains in gains_file and '
                                  'its diagnostics); default: the last namespace element')
        tuned = self._param('gains_file', '', 'a gains file written by `tune` '
                            '(docs/tuning.md): the observer and this vessel\'s gains from it; '
                            'empty: none')
        try:
            file = read_gains_file(tuned, field='gains_file') if tuned else None
            tuned_gains = None
            if file is not None:
                if self.vessel in file.vessels:
                    tuned_gains = file.vessels[self.vessel]
                elif len(file.vessels) == 1:
                    tuned_gains = next(iter(file.vessels.values()))
                else:
                    raise ConfigError('gains_file', f'{tuned}: has no gains for vessel '
                                      f'{self.vessel} (it has {", ".join(file.vessels)}; set '
                                      'the parameter vessel)')
            method = self._param('method', file.method.value if file else 'tsmo',
                                 f'observer: one of {", ".join(observer_names())}')
            self.method = parse_method(method, 'method')
            base = (tuned_gains if file is not None and self.method == file.method
                    else gains_from_config(self.method, None))
            infos = gain_info(gains_class(self.method))
        except ConfigError as err:
            raise StartupError(f'parameter {err}') from err
        gains = {g.name: self._param(g.name, getattr(base, g.name), g.text) for g in infos}
        lag = self._param('lag_compensation', True, 'extrapolate each interval estimate to '
                          'its stamp (docs/observers.md); false: the raw interval estimate')
        if not isinstance(lag, bool):
            raise StartupError(f'parameter lag_compensation: must be true or false '
                               f'(got {lag!r})')
        self.lag = lag
        self.window_s = self._number('reorder_window_s', 0.05, 'a sample is estimated once a '
                                     'message stamped this much later has arrived [s]; '
                                     'messages out of order by less are reordered, older ones '
                                     'dropped and counted; 0: estimate on arrival',
                                     minimum=0.0)
        self.command_timeout_s = self._number('command_timeout_s', 5.0, 'warn when odometry '
                                              'has come for this long [s, wall] without any '
                                              'command (no estimate is published without '
                                              'one)', minimum=0.0, strict=True)
        self.flush_after_s = self._number('flush_after_s', 0.5, 'estimate the samples still '
                                          'in the reorder window once no message has come for '
                                          'this long [s, wall]', minimum=0.0, strict=True)
        self.idle_exit_s = self._number('idle_exit_s', 0.0, 'exit (status 0) once no message '
                                        'has come for this long after the first [s, wall]; '
                                        '0: run until stopped (a replay sets it)', minimum=0.0)
        self.exit_when_unpublished = self._param(
            'exit_when_unpublished', False, 'exit (status 0) once odometry has come and its '
            'publisher is gone (a replay\'s player finished)') is True
        self.diag_period_s = self._number('diagnostics_period_s', 1.0, 'period of /diagnostics '
                                          '[s, wall]', minimum=0.0, strict=True)
        self.reliability = self._param('input_reliability', 'reliable', 'QoS of the inputs: '
                                       'reliable (nothing lost; needs reliable publishers) or '
                                       'best_effort (matches any publisher)', read_only=True)
        if self.reliability not in RELIABILITY:
            raise StartupError(f'parameter input_reliability: one of {list(RELIABILITY)} '
                               f'(got {self.reliability!r})')
        try:
            self.gains = gains_from_config(self.method, {**gains_to_config(base), **gains},
                                           'observer parameters')
            observer = make_observer(self.method, self.model, self.gains,
                                     lag_compensation=self.lag)
        except ConfigError as err:
            raise StartupError(f'parameter {err}') from err
        self.live = LiveObserver(observer, round(self.window_s * 1e9))

    # ------------------------------------------------------------------ inputs
    @staticmethod
    def _now() -> float:
        return time.monotonic()

    def _reject(self, topic: str, reason: str, detail: str = '') -> None:
        label = f'{topic}: {reason}'
        first = label not in self.rejected
        self.rejected[label] = self.rejected.get(label, 0) + 1
        text = f'dropped a message on {label}{detail}'
        if first:
            self.get_logger().warning(text)
        else:
            self.get_logger().warning(text, throttle_duration_sec=5.0)

    def _decode(self, topic: str, decode: Any, data: bytes) -> tuple[int, Any] | None:
        """(stamp, value) of a message, or None after rejecting it (malformed, implausible,
        non-finite: the log names the topic and the field)."""
        try:
            stamp, value, bad = decode(data)
        except Rejected as err:
            self._reject(topic, err.reason, err.detail)
            return None
        except ValueError as err:
            self._reject(topic, f'malformed message ({err})')
            return None
        if bad is not None:
            self._reject(topic, f'non-finite {bad}', f' (stamp {stamp} ns)')
            return None
        return stamp, value

    def _taken(self, topic: str, stamp: int, result: tuple[list, str | None]) -> None:
        out, reason = result
        if reason is not None:
            self._reject(topic, reason, f' (stamp {stamp} ns; last estimated '
                         f'{self.live.pairing.last_ns} ns)')
        self._publish(out)

    def _on_odom(self, data: bytes) -> None:
        now = self._now()
        self._t_input = now
        if self._t_first_odom is None:
            self._t_first_odom = now
            self._cpu_first = time.process_time()
        decoded = self._decode(self.odom_topic, decode_odometry, data)
        if decoded is None:
            return
        stamp, (_, nu) = decoded
        child = OdometryCodec.frames(data)[1]
        if not child:
            self._reject(self.odom_topic, 'child_frame_id empty', ' (REP-105: the twist is in '
                         'the child frame; the estimate is published in it)')
            return
        if self.child_frame is None:
            self.child_frame = child
        elif child != self.child_frame:
            self._reject(self.odom_topic, f'child_frame_id is not {self.child_frame!r}',
                         f' (got {child!r}; stamp {stamp} ns)')
            return
        self._taken(self.odom_topic, stamp,
                    self.live.add_odom(stamp, nu, child, release=not self.batched))

    def _on_command(self, data: bytes) -> None:
        self._t_input = self._now()
        decoded = self._decode(self.cmd_topic, decode_wrench, data)
        if decoded is not None:
            self._taken(self.cmd_topic, decoded[0], self.live.add_command(*decoded))

    def _publish(self, estimates: list[tuple[int, Any, Any]]) -> None:
        for stamp, est, frame in estimates:
            codec = self._codecs.get(frame)
            if codec is None:
                codec = self._codecs[frame] = WrenchCodec(frame)
            self.est_pub.publish(codec.encode(stamp, float(est[0]), float(est[1]),
                                              float(est[2])))
            self.published += 1

    # ------------------------------------------------------------------ periodic
    def poll(self) -> float:
        """Under the lean loop (called after every batch of messages): estimate what the
        batch released, run the periodic checks when due; seconds until the next."""
        # the lean loop takes a batch topic by topic (all odometry, then all commands):
        # releasing after the batch lets its commands count for its odometry
        self.batched = True
        self._publish(self.live.release())
        now = self._now()
        if now >= self._next_check:
            self._check()
            self._next_check = now + CHECK_PERIOD_S
        return max(0.0, self._next_check - self._now())

    def _check(self) -> None:
        if self.exit_code is not None:
            return
        if self.barrier is not None and not self.barrier.announced:
            self.barrier.update(not endpoint_gaps([], [self.odom_sub, self.cmd_sub]))
        now = self._now()
        quiet = None if self._t_input is None else now - self._t_input
        if quiet is not None and quiet >= self.flush_after_s and self.live.pairing.pending:
            self._publish(self.live.flush())
        if (not self.live.pairing.has_command and not self._warned_no_command
                and self._t_first_odom is not None
                and now - self._t_first_odom >= self.command_timeout_s):
            self._warned_no_command = True
            self.get_logger().warning(
                f'no command on {self.cmd_topic} for {self.command_timeout_s:g} s of odometry '
                f'on {self.odom_topic}: publishing no estimate (the applied wrench is unknown; '
                'remap control_wrench to the vessel\'s command topic)')
        if now >= self._next_diag:
            self._next_diag = now + self.diag_period_s
            self.diagnostics.publish(DiagnosticArray(
                header=self._header(), status=[self.diagnostic_status()]))
        if quiet is None or self.exit_code is not None:
            return
        if self.idle_exit_s > 0 and quiet >= self.idle_exit_s:
            self._exit(f'no input for {self.idle_exit_s:g} s')
        elif (self.exit_when_unpublished and quiet >= EXIT_QUIET_S
              and self.odom_sub.get_publisher_count() == 0):
            self._exit(f'{self.odom_topic} has no publisher any more')

    def _exit(self, why: str) -> None:
        """Estimate what waits, stay until every subscriber has every estimate (exiting
        earlier would lose them), exit 0."""
        self._publish(self.live.flush())
        deadline = self._now() + ACK_TIMEOUT_S
        while not self.est_pub.wait_for_all_acked(Duration(seconds=0.1)):
            if self._now() > deadline or not self.context.ok():
                self.get_logger().warning(f'{self.est_pub.topic_name}: not every subscriber '
                                          f'acknowledged within {ACK_TIMEOUT_S:g} s')
                break
        self.get_logger().info(f'{why}: {self.published} estimates published; exiting '
                               f'({self.cpu_per_odometry_us():.0f} us CPU per odometry '
                               'message)')
        self.exit_code = EXIT_OK

    def _header(self) -> Header:
        return Header(stamp=self.get_clock().now().to_msg())

    def cpu_per_odometry_us(self) -> float:
        """Process CPU time (every thread: executor, DDS, observer) since the first odometry
        message, per odometry message received [us]."""
        if self._cpu_first is None:
            return 0.0
        n = max(1, self.live.pairing.odom.received)
        return 1e6 * (time.process_time() - self._cpu_first) / n

    def diagnostic_status(self) -> DiagnosticStatus:
        """The node's health: rates, gaps, drops, the last step (see
        docs/observer_on_your_vessel.md)."""
        p = self.live.pairing
        values: list[tuple[str, Any]] = [
            ('odom topic', self.odom_topic), ('command topic', self.cmd_topic),
            ('observer', self.method.value), ('model', self.model_name),
            ('odom received', p.odom.received), ('commands received', p.command.received),
            ('estimates published', self.published),
            ('odom rate [Hz]', _fmt(p.odom.rate_hz())),
            ('command rate [Hz]', _fmt(p.command.rate_hz())),
            ('last step [s]', _fmt(None if p.last_step_ns is None else p.last_step_ns / 1e9)),
            ('longest step [s]', _fmt(None if p.max_step_ns is None else p.max_step_ns / 1e9)),
            ('gaps', p.gaps), ('waiting in reorder window', p.pending),
            ('odom before the first command', p.before_first_command),
            ('dropped', sum(self.rejected.values())),
        ]
        if self.live.last_stamp_ns is not None:
            lag = self.get_clock().now().nanoseconds - self.live.last_stamp_ns
            values.append(('latency [s]', _fmt(lag / 1e9)))
        values += [(f'dropped {label}', n) for label, n in sorted(self.rejected.items())]
        if not p.has_command and self._warned_no_command:
            level, message = DiagnosticStatus.WARN, f'no command on {self.cmd_topic}'
        elif p.odom.received == 0:
            level, message = DiagnosticStatus.WARN, f'no odometry on {self.odom_topic}'
        elif self.rejected:
            level, message = DiagnosticStatus.WARN, f'{sum(self.rejected.values())} ' \
                'messages dropped'
        else:
            level, message = DiagnosticStatus.OK, 'estimating'
        return DiagnosticStatus(level=level, name=f'{self.get_fully_qualified_name()}: '
                                'disturbance observer', message=message,
                                hardware_id=self.child_frame or self.vessel,
                                values=[KeyValue(key=k, value=str(v)) for k, v in values])

    @property
    def finished(self) -> bool:
        return self.exit_code is not None


def _fmt(value: float | None) -> str:
    return 'n/a' if value is None else f'{value:.6g}'

