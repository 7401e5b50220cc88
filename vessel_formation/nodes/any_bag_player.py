"""``bag_player --play BAG``: plays any rosbag2 bag (MCAP or sqlite3) into live nodes.

Each vessel's odometry, control wrench and (where recorded) true disturbance are published on
``/<vessel>/odom``, ``/<vessel>/control_wrench`` and ``/<vessel>/disturbance_true`` exactly as
recorded (the CDR bytes unchanged: header stamps, frames, covariances), each at its log time
scaled by ``rate_factor`` on a steady wall clock, with ``/clock`` (``rosgraph_msgs/Clock``)
at the log time of every message, so nodes with ``use_sim_time`` follow the bag. Which
recorded topics are played follows ``--topic VESSEL:ROLE=TOPIC`` as in ``reestimate``
(:mod:`vessel_formation.replay`). Reliable QoS with the data depth of the graph, so nothing
is lost while subscribers keep up.

It waits until every odometry and command topic has ``observers`` subscribers (plus one on
every topic with ``recording``) and, with ``ready_nodes`` > 0, that many nodes joined the start
barrier (``/vessel_formation/ready``); exits 0 once everything is published and acknowledged,
3 when subscribers do not connect within ``startup_timeout_s`` or stop acknowledging for
``ack_timeout_s``, 2 on a bad bag or option.
"""
from __future__ import annotations

import argparse
import time
from collections.abc import Sequence
from typing import Any

from builtin_interfaces.msg import Time
from geometry_msgs.msg import WrenchStamped
from nav_msgs.msg import Odometry
from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rosgraph_msgs.msg import Clock as ClockMsg

from vessel_formation.errors import VesselFormationError
from vessel_formation.nodes.base import (
    DATA_QOS,
    EXIT_OK,
    EXIT_TIMEOUT,
    PlayerStart,
    StartBarrier,
    StartupError,
    qos_profile,
)
from vessel_formation.reestimation import parse_topics
from vessel_formation.replay import play_messages, play_topics
from vessel_formation.wire import qos as wire_qos
from vessel_formation.wire.names import CLOCK_TOPIC, DISTURBANCE_TRUE, ODOM

#: publish for at most this long per wake-up, so the node stays responsive [s]
SLICE_S = 0.02


class AnyBagPlayerNode(PlayerStart, Node):
    """Plays a bag's vessel topics as recorded (see the module docstring)."""

    def __init__(self, bag: str, *, topics: dict[str, dict[str, str]] | None = None,
                 vessels: list[str] | None = None, rate_factor: float = 1.0,
                 clock: bool = True, observers: int = 1, recording: bool = False,
                 ready_nodes: int = 0, startup_timeout_s: float = 30.0,
                 ack_timeout_s: float = 30.0, **kwargs: Any) -> None:
        super().__init__('bag_player', **kwargs)
        if not rate_factor > 0:
            raise StartupError(f'--rate-factor: must be > 0 (got {rate_factor!r})')
        try:
            self.sources = play_topics(bag, topics, vessels)
        except VesselFormationError as err:
            raise StartupError(f'--play: {err}') from err
        self.bag = bag
        self.rate_factor = float(rate_factor)
        self.startup_timeout_s = startup_timeout_s
        self.ack_timeout_s = ack_timeout_s
        self.publishers_by_topic: dict[str, Any] = {}
        expected: list[tuple[Any, int]] = []
        for out, role in sorted(set(self.sources.values())):
            cls = Odometry if role == ODOM else WrenchStamped
            pub = self.create_publisher(cls, out, DATA_QOS)
            self.publishers_by_topic[out] = pub
            want = (observers if role != DISTURBANCE_TRUE else 0) + int(recording)
            expected.append((pub, want))
        self._expected = expected
        self.clock_pub = (self.create_publisher(ClockMsg, CLOCK_TOPIC, qos_profile(wire_qos.CLOCK))
                          if clock else None)
        self.barrier = StartBarrier(self, ready_nodes) if ready_nodes else None
        self.wall = Clock(clock_type=ClockType.STEADY_TIME)
        self.exit_code: int | None = None
        self.published = 0
        self._items = play_messages(bag, self.sources)
        self._next: Any = None
        self._state = 'connecting'
        self._t0_log: int | None = None
        self._t_play = 0.0
        self._t_start = self._t_progress = self._now()
        self.create_timer(0.001, self.poll, clock=self.wall)

    @staticmethod
    def _now() -> float:
        return time.monotonic()

    @property
    def finished(self) -> bool:
        return self.exit_code is not None

    def _finish(self, code: int, why: str) -> None:
        (self.get_logger().info if code == EXIT_OK else self.get_logger().error)(why)
        self.exit_code = code

    def _publish_clock(self, log_ns: int) -> None:
        if self.clock_pub is not None:
            sec, nanosec = divmod(log_ns, 1_000_000_000)
            self.clock_pub.publish(ClockMsg(clock=Time(sec=sec, nanosec=nanosec)))

    def poll(self) -> float:
        """One step of the player; seconds until it wants to run again."""
        if self.exit_code is not None:
            return 0.1
        now = self._now()
        if self._state == 'connecting':
            if not self._connected(now, self._expected, []):
                return 0.01
            self.get_logger().info(f'playing {self.bag}: {", ".join(sorted(self.sources))} '
                                   f'at {self.rate_factor:g}x')
        if self._state == 'playing':
            deadline = now + SLICE_S
            while True:
                if self._next is None:
                    self._next = next(self._items, None)
                    if self._next is None:
                        self._state = 'flushing'
                        self._t_progress = self._now()
                        break
                item = self._next
                if self._t0_log is None:
                    self._t0_log = item.log_ns
                due = (item.log_ns - self._t0_log) / 1e9 / self.rate_factor
                wait = due - (self._now() - self._t_play)
                if wait > 0:
                    return min(wait, 0.1)
                self._publish_clock(item.log_ns)
                try:
                    self.publishers_by_topic[item.topic].publish(item.data)
                except _rclpy.RCLError as err:     # history full: retry on the next call
                    self.get_logger().debug(f'{item.topic}: {err}; retrying')
                    return self._stalled(0.001)
                self._next = None
                self.published += 1
                self._t_progress = self._now()
                if self._now() > deadline:
                    return 0.0
        left = [p.topic_name for p in self.publishers_by_topic.values()
                if not p.wait_for_all_acked(Duration(seconds=0.05))]
        if not left:
            self._finish(EXIT_OK, f'published {self.published} messages on '
                         f'{len(self.publishers_by_topic)} topics, all acknowledged')
            return 0.0
        return self._stalled(0.005, left)

    def _stalled(self, wait: float, left: list[str] | None = None) -> float:
        if self._now() - self._t_progress > self.ack_timeout_s:
            what = ', '.join(left or sorted(self.publishers_by_topic))
            self._finish(EXIT_TIMEOUT, f'nothing moved for {self.ack_timeout_s:g} s after '
                         f'{self.published} messages: waiting for acknowledgements on {what}')
        return wait


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog='ros2 run vessel_formation bag_player --play',
        description='Play any rosbag2 bag\'s vessel topics (odometry, control wrench, truth) '
                    'as recorded, at their log times, with /clock, on /<vessel>/<role>.')
    p.add_argument('--play', dest='bag', required=True, metavar='BAG',
                   help='the bag directory (MCAP or sqlite3 storage)')
    p.add_argument('--topic', action='append', default=[], metavar='VESSEL:ROLE=TOPIC',
                   help='play ROLE (odom, wrench, truth) of VESSEL from the recorded TOPIC, as '
                        'in reestimate; repeatable (default: the /<vessel>/<role> topics)')
    p.add_argument('--vessels', default='', help='comma-separated vessels to play (default: '
                                                 'all)')
    p.add_argument('--rate-factor', type=float, default=1.0, metavar='F',
                   help='recorded seconds per wall second (default 1)')
    p.add_argument('--no-clock', dest='clock', action='store_false',
                   help='do not publish /clock')
    p.add_argument('--observers', type=int, default=1, metavar='N',
                   help='subscribers each odometry and command topic waits for (default 1)')
    p.add_argument('--recording', action='store_true',
                   help='a recorder subscribes to every played topic: wait for it too')
    p.add_argument('--ready-nodes', type=int, default=0, metavar='N',
                   help='nodes that must join the start barrier before playing (default 0)')
    p.add_argument('--startup-timeout', type=float, default=30.0, metavar='S')
    p.add_argument('--ack-timeout', type=float, default=30.0, metavar='S')
    return p


def node_factory(argv: Sequence[str]) -> Any:
    """The node of ``bag_player --play BAG ...`` (``argv`` without the ROS arguments)."""
    args = build_parser().parse_args(list(argv))
    try:
        topics = parse_topics(args.topic)
    except VesselFormationError as err:
        raise StartupError(str(err)) from err
    vessels = [v.strip() for v in args.vessels.split(',') if v.strip()] or None

    def make() -> AnyBagPlayerNode:
        return AnyBagPlayerNode(args.bag, topics=topics, vessels=vessels,
                                rate_factor=args.rate_factor, clock=args.clock,
                                observers=args.observers, recording=args.recording,
                                ready_nodes=args.ready_nodes,
                                startup_timeout_s=args.startup_timeout,
                                ack_timeout_s=args.ack_timeout)
    return make
