"""``bag_player``: publishes a bag's recorded odometry and control wrench with their stamps.

For every vessel ``<v>`` of the bag (parameter ``vessels``: all by default) it publishes
``/<v>/odom``, ``/<v>/control_wrench`` and, where recorded and ``publish_truth`` is set,
``/<v>/disturbance_true``, in stamp order, with the recorded stamps and values (project
layout: frame ``map``, child ``<v>/base_link``), on the lock-step data QoS (reliable,
keep-last 10000, ``nodes.base.DATA_QOS``), so live ``observer`` nodes re-estimate the run. It

* waits until each publisher has its subscribers (``wait_for_subscribers`` per odometry and
  wrench topic, plus one on every topic with ``recording``) and, with ``ready_nodes`` > 0,
  until that many nodes have joined the run's start barrier (``/vessel_formation/ready``, see
  :class:`~vessel_formation.nodes.base.StartBarrier`);
* ``mode`` lockstep (default): publishes as fast as it can; a subscriber may lag at most the
  10000-sample history, so for longer bags use ``pace_on_estimates`` (the replay script
  does). With
  ``pace_on_estimates`` it also listens to ``/<v>/disturbance_estimate`` and stays at most
  ``window_steps`` steps ahead of the slowest observer, which bounds what is in flight (the
  replay script uses it). ``realtime``: each message at its stamp, scaled by
  ``rate_factor``, on a steady wall clock;
* exits 0 once everything is published and acknowledged by every subscriber; 3 when the
  subscribers do not connect within ``startup_timeout_s`` or nothing moves (published,
  estimated, acknowledged) for ``ack_timeout_s``; 2 on a bad parameter or bag.

``bag_player --play BAG [--topic VESSEL:ROLE=TOPIC ...]`` plays any bag as recorded instead
(:mod:`vessel_formation.nodes.any_bag_player`). The planning step of
``scripts/replay_reestimate.sh`` is ``replay_plan`` (:mod:`vessel_formation.cli.replay_plan`).
"""
from __future__ import annotations

import sys
import time
from typing import Any

import numpy as np
from geometry_msgs.msg import WrenchStamped
from nav_msgs.msg import Odometry
from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node

from vessel_formation.bag import read_run_bag
from vessel_formation.dynamics import yaw_to_quaternion
from vessel_formation.errors import VesselFormationError
from vessel_formation.nodes.base import (
    DATA_QOS,
    EXIT_BAD_PARAMETER,
    EXIT_OK,
    EXIT_TIMEOUT,
    MODES,
    PlayerStart,
    StartBarrier,
    StartupError,
    declare,
    declare_positive,
)
from vessel_formation.nodes.runner import run_node
from vessel_formation.wire.cdr import OdometryCodec, WrenchCodec, stamp_ns
from vessel_formation.wire.names import (
    CONTROL_WRENCH,
    DISTURBANCE_TRUE,
    ODOM,
    WORLD_FRAME,
    base_frame,
)

PLAY_ROLES = (ODOM, CONTROL_WRENCH, DISTURBANCE_TRUE)


class _Stream:
    """One published topic: its publisher, encoder, stamps and values."""

    def __init__(self, node: Node, vessel: str, role: str, stamps: np.ndarray,
                 values: np.ndarray, expected: int, eta: np.ndarray | None = None) -> None:
        self.topic = f'/{vessel}/{role}'
        self.stamps = stamps.tolist()
        self.expected = expected
        if role == ODOM:
            assert eta is not None
            codec = OdometryCodec(WORLD_FRAME, base_frame(vessel))
            quats = [yaw_to_quaternion(psi) for psi in eta[:, 2].tolist()]
            rows = [(x, y, qz, qw, u, v, r) for (x, y), (qz, qw), (u, v, r)
                    in zip(eta[:, :2].tolist(), quats, values.tolist(), strict=True)]
            self.encode = lambda k: codec.encode(self.stamps[k], *rows[k])
            msg_type: type = Odometry
        else:
            wcodec = WrenchCodec(base_frame(vessel))
            wrows = values.tolist()
            self.encode = lambda k: wcodec.encode(self.stamps[k], *wrows[k])
            msg_type = WrenchStamped
        self.publisher = node.create_publisher(msg_type, self.topic, DATA_QOS)


class BagPlayerNode(PlayerStart, Node):
    """Publishes the recorded odometry and wrench topics of a bag (see the module docstring)."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('bag_player', **kwargs)
        self.wall = Clock(clock_type=ClockType.STEADY_TIME)
        bag = self._param('bag', '', 'the rosbag2 bag directory to play (required)',
                          read_only=True)
        vessels = self._param('vessels', '', 'comma-separated vessels to play; empty: all')
        wait = self._param('wait_for_subscribers', 1, 'subscribers each odometry and control '
                           'wrench publisher waits for before playing (e.g. the observer)')
        self.recording = bool(self._param('recording', False, 'a recorder subscribes to every '
                                          'published topic: wait for it too'))
        truth = bool(self._param('publish_truth', True, 'also publish /<v>/disturbance_true '
                                 'where the bag has it'))
        self.mode = self._param('mode', 'lockstep', 'lockstep: as fast as flow control allows; '
                                'realtime: at the recorded stamps, scaled by rate_factor')
        self.rate_factor = self._param('rate_factor', 1.0, 'realtime: recorded seconds per '
                                       'wall second')
        self.window = self._param('window_steps', 50, 'lockstep with pace_on_estimates: '
                                  'steps published ahead of the slowest estimate')
        self.paced = bool(self._param('pace_on_estimates', False, 'lockstep: subscribe to '
                                      '/<v>/disturbance_estimate of the played vessels and '
                                      'stay at most window_steps ahead of them (the observers '
                                      'of a replay; bounds what is in flight)'))
        ready_nodes = self._param('ready_nodes', 0, 'nodes of the run that must join the start '
                                  'barrier before playing; 0: no barrier (subscribers only)')
        self.startup_timeout_s = self._positive('startup_timeout_s', 30.0, 'exit 3 if the '
                                                'subscribers do not connect within this long '
                                                '[s, wall]')
        self.ack_timeout_s = self._positive('ack_timeout_s', 30.0, 'exit 3 if the subscribers '
                                            'acknowledge nothing for this long [s, wall]')
        for name, value, ok in (
                ('wait_for_subscribers', wait, isinstance(wait, int) and wait >= 0),
                ('mode', self.mode, self.mode in MODES),
                ('rate_factor', self.rate_factor,
                 isinstance(self.rate_factor, (int, float)) and self.rate_factor > 0),
                ('window_steps', self.window, isinstance(self.window, int) and self.window > 0),
                ('ready_nodes', ready_nodes, isinstance(ready_nodes, int) and ready_nodes >= 0)):
            if not ok:
                raise StartupError(f'parameter {name}: invalid value {value!r}')
        if not bag:
            raise StartupError('parameter bag: required (a rosbag2 bag directory)')
        try:
            run = read_run_bag(bag, roles=PLAY_ROLES)
        except VesselFormationError as err:
            raise StartupError(f'parameter bag: {err}') from err
        chosen = [v.strip() for v in str(vessels).split(',') if v.strip()] or list(run.tracks)
        unknown = [v for v in chosen if v not in run.tracks]
        if unknown:
            raise StartupError(f'parameter vessels: {unknown} not in {bag} (vessels: '
                               f'{list(run.tracks)})')
        self.streams: list[_Stream] = []
        for vessel in chosen:
            track = run.tracks[vessel]
            if track.tau is None:
                raise StartupError(f'parameter bag: {bag}: vessel {vessel} has no '
                                   f'/{vessel}/control_wrench')
            both = int(wait) + int(self.recording)
            self.streams.append(_Stream(self, vessel, ODOM, track.stamp_ns, track.nu, both,
                                        eta=track.eta))
            self.streams.append(_Stream(self, vessel, CONTROL_WRENCH,
                                        track.stamps(CONTROL_WRENCH), track.tau, both))
            if truth and track.tau_d is not None:
                self.streams.append(_Stream(self, vessel, DISTURBANCE_TRUE,
                                            track.stamps(DISTURBANCE_TRUE), track.tau_d,
                                            int(self.recording)))
        # the play order: by stamp, then vessel and role (as a recorder interleaves them)
        stamps = np.concatenate([np.asarray(s.stamps, dtype=np.int64) for s in self.streams])
        which = np.concatenate([np.full(len(s.stamps), i) for i, s in enumerate(self.streams)])
        row = np.concatenate([np.arange(len(s.stamps)) for s in self.streams])
        order = np.lexsort((which, stamps))
        self._items = list(zip(which[order].tolist(), row[order].tolist(), strict=True))
        self._due = ((stamps[order] - stamps[order][0]) / 1e9).tolist()   # [s from first]
        self._steps = np.unique(stamps)                 # the distinct stamps, in order
        item_step = np.searchsorted(self._steps, stamps[order])
        #: number of items of steps 0..s, for every step s
        self._items_through = np.searchsorted(item_step, np.arange(self._steps.size),
                                              side='right').tolist()
        self._consumed: dict[str, int] = {}             # pace topic -> newest step seen
        self.pace_subs = []
        if self.paced:
            for vessel in chosen:
                name = f'/{vessel}/disturbance_estimate'
                self._consumed[name] = -1
                self.pace_subs.append(self.create_subscription(
                    WrenchStamped, name, self._pace_callback(name), DATA_QOS, raw=True))
        self.barrier = StartBarrier(self, ready_nodes) if ready_nodes else None
        self.exit_code: int | None = None
        self.published = 0
        self._state = 'connecting'
        self._t_start = self._now()
        self._t_progress = self._t_start
        self._t_play = 0.0
        self.create_timer(0.001, self.poll, clock=self.wall)   # under an executor

    # ------------------------------------------------------------------ helpers
    def _param(self, name: str, default: Any, text: str, **kwargs: Any) -> Any:
        return declare(self, name, default, text, **kwargs)

    def _positive(self, name: str, default: float, text: str) -> float:
        return declare_positive(self, name, default, text)

    @staticmethod
    def _now() -> float:
        return time.monotonic()

    def _pace_callback(self, name: str) -> Any:
        def on_estimate(data: bytes) -> None:
            step = int(np.searchsorted(self._steps, stamp_ns(data), side='right')) - 1
            if step > self._consumed[name]:
                self._consumed[name] = step
                self._t_progress = self._now()
        return on_estimate

    def _unacked(self) -> list[str]:
        return [s.topic for s in self.streams
                if not s.publisher.wait_for_all_acked(Duration(seconds=0))]

    def _stream(self, topic: str) -> _Stream:
        return next(s for s in self.streams if s.topic == topic)

    def _finish(self, code: int, why: str) -> None:
        (self.get_logger().info if code == EXIT_OK else self.get_logger().error)(why)
        self.exit_code = code

    @property
    def finished(self) -> bool:
        return self.exit_code is not None

    # ------------------------------------------------------------------ the state machine
    def poll(self) -> float:
        """One step of the player; returns the seconds until it wants to run again."""
        if self.exit_code is not None:
            return 0.1
        now = self._now()
        if self._state == 'connecting':
            if not self._connected(now, [(s.publisher, s.expected) for s in self.streams],
                                   self.pace_subs):
                return 0.01
            self.get_logger().info(f'playing {len(self._items)} messages on '
                                   f'{len(self.streams)} topics ({self.mode})')
        if self._state == 'playing':
            limit = len(self._items)
            if self.mode == 'realtime':
                horizon = (now - self._t_play) * self.rate_factor
                limit = self.published
                while limit < len(self._items) and self._due[limit] <= horizon:
                    limit += 1
            elif self.paced:
                ahead = min(self._consumed.values()) + self.window
                limit = self._items_through[min(ahead, len(self._items_through) - 1)]
            start, deadline = self.published, now + 0.02   # stay responsive: 20 ms at most
            i, full = start, False
            while i < limit:
                s, k = self._items[i]
                stream = self.streams[s]
                try:
                    stream.publisher.publish(stream.encode(k))
                except _rclpy.RCLError as err:   # still full after the blocking time: retry
                    self.get_logger().debug(f'{stream.topic}: {err}; retrying')
                    full = True
                    break
                i += 1
                if not i % 64 and self._now() > deadline:
                    break
            if i > start:
                self.published = i
                self._t_progress = self._now()
            if self.published < len(self._items):
                if self.mode == 'realtime' and not full:
                    wait = self._due[self.published] / self.rate_factor - (now - self._t_play)
                    return max(0.0, min(wait, 0.1))
                if i < limit and not full:
                    return 0.0
                return self._stalled(self._now(), 0.05 if self.paced else 0.001)
            self._state = 'flushing'
            self._t_progress = now
        # flushing: stay until every subscriber has every message
        left = self._unacked()
        if left and self.published:   # blocking wait: acknowledgements come with heartbeats
            left = [t for t in left if not self._stream(t).publisher.wait_for_all_acked(
                Duration(seconds=0.05))]
        if not left:
            self._finish(EXIT_OK, f'published {self.published} messages on '
                         f'{len(self.streams)} topics, all acknowledged')
            return 0.0
        return self._stalled(now, 0.005, left)

    def _stalled(self, now: float, wait: float, left: list[str] | None = None) -> float:
        """Give up (exit 3) when nothing moved (published, estimated, acknowledged) for
        ``ack_timeout_s``."""
        if now - self._t_progress > self.ack_timeout_s:
            if left is not None:
                what = 'acknowledgement on ' + ', '.join(left)
            elif self.paced and self._state == 'playing':
                slow = [t for t, k in self._consumed.items()
                        if k == min(self._consumed.values())]
                what = 'estimates on ' + ', '.join(slow)
            else:
                what = 'subscribers to take messages on ' + ', '.join(
                    s.topic for s in self.streams)
            self._finish(EXIT_TIMEOUT, f'nothing moved for {self.ack_timeout_s:g} s after '
                         f'{self.published} of {len(self._items)} messages: waiting for {what}')
        return wait


def main(args: Any = None) -> int:
    argv = sys.argv[1:] if args is None else list(args)
    own = argv[:argv.index('--ros-args')] if '--ros-args' in argv else argv
    if ('-h' in own or '--help' in own) and '--play' in own:   # the --play mode's options
        from vessel_formation.nodes.any_bag_player import build_parser

        build_parser().print_help()
        return 0
    if '-h' in own or '--help' in own:
        print(__doc__)
        print('Run: ros2 run vessel_formation bag_player --ros-args -p bag:=BAG [-p NAME:=VALUE]'
              ' (parameters above)')
        return 0
    if '--play' in own:
        from vessel_formation.nodes.any_bag_player import node_factory

        try:
            factory = node_factory(own)
        except StartupError as err:
            print(f'error: {err}', file=sys.stderr)
            return EXIT_BAD_PARAMETER
        return run_node(factory, args)
    return run_node(lambda: BagPlayerNode(), args)


if __name__ == '__main__':
    sys.exit(main())
