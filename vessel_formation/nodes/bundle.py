"""``vessel_nodes --bundle``: this process's recorded topics sent to the recorder in batches.

Every message the process's engine nodes publish (the very bytes written on DDS, after
faults.topics acted, in publish order) is also gathered here and sent to the recorder in
another process as one message on ``/vessel_formation/bundle`` (framing:
:mod:`vessel_formation.wire.bundle`) every ``nodes.base.BATCH_MS`` of wall time, sooner when
:data:`MAX_BYTES` are gathered, and at once when the process's nodes have all finished or
were stopped. The recorder takes these topics from the bundles (its ``bundles`` parameter
names the vessels) and has no reader of its own on them, so each publisher waits for one
subscriber less at start and every node of the process waits for the recorder's bundle
reader instead. One DDS write per batch instead of one per message and reader: the writes to
the recorder were half of such a process's time (docs/performance.md, "The recorder's
traffic in batches").
"""
from __future__ import annotations

import time
from typing import Any

from rclpy.duration import Duration
from std_msgs.msg import UInt8MultiArray

from vessel_formation.nodes.base import (
    BATCH_MS,
    DATA_QOS,
    EXIT_OK,
    EXIT_TIMEOUT,
    EngineNode,
    StartupError,
)
from vessel_formation.nodes.recorder import scenario_keys
from vessel_formation.wire import bundle as framing
from vessel_formation.wire.names import BUNDLE_TOPIC

#: a bundle goes out once it holds this many bytes of records, whatever the time: well under
#: the 64 KB of one UDP datagram, so Fast DDS never fragments one
MAX_BYTES = 32 * 1024


class BundleSender:
    """Gathers the payloads of ``nodes``' engine nodes and publishes them in bundles.

    Driven by the process's lean loop like a node (``poll``, ``finished``, ``exit_code``,
    ``request_stop``) but not one: it has no subscriptions and takes no part in the start
    barrier; its publisher is created on the process's first engine node."""

    def __init__(self, nodes: list[Any], *, batch_ms: float = BATCH_MS,
                 max_bytes: int = MAX_BYTES) -> None:
        engines = [n for n in nodes if isinstance(n, EngineNode)]
        if not engines:
            raise StartupError('--bundle: no node of this process publishes')
        host = engines[0]
        not_recording = [n.get_fully_qualified_name() for n in engines if not n.recording]
        if not_recording:
            raise StartupError(f'--bundle: {not_recording[0]} has parameter recording false: '
                               'bundles go to a recorder (give recording:=true)')
        self.node = host
        self.batch_s = batch_ms / 1000.0
        self.max_bytes = max_bytes
        ids = framing.topic_ids(key.topic for key in scenario_keys(
            host.scenario, realtime=host.mode == 'realtime'))
        self.publisher = host.create_publisher(UInt8MultiArray, BUNDLE_TOPIC, DATA_QOS)
        self._parts: list[bytes] = []
        self._size = 0
        self._due: float | None = None       # when the gathered records must go out [s]
        self.engines = engines
        #: bundles and records sent
        self.sent = [0, 0]
        for node in engines:
            node.taps.append(self._tap(ids[node.publisher.topic_name]))
            node._expected -= 1              # the recorder reads this topic from bundles
            for key, (pub, encode, expected) in list(node.extra.items()):
                node.extra_listeners[key.topic].append(self._tap(ids[key.topic]))
                node.extra[key] = (pub, encode, expected - 1)
            node.startup_publishers.append((self.publisher, 1))   # the recorder's reader
        self.exit_code: int | None = None
        self._closing: float | None = None     # the last bundle's ack deadline [s]
        self._stopped = False

    def _tap(self, topic_id: int) -> Any:
        def take(payload: bytes) -> None:
            self.add(topic_id, payload)
        return take

    def add(self, topic_id: int, payload: bytes) -> None:
        """Gather one published message; send the bundle when it is full or due."""
        grow = framing.RECORD.size + len(payload)
        if self._size + grow > self.max_bytes and self._parts:
            self.flush()
        self._parts.append(framing.record_head(topic_id, payload))
        self._parts.append(payload)
        self._size += grow
        now = time.monotonic()
        if self._due is None:
            self._due = now + self.batch_s
        elif now >= self._due:
            self.flush()

    def flush(self) -> None:
        """Publish what is gathered as one bundle (nothing if nothing is)."""
        if not self._parts:
            return
        parts, size = self._parts, self._size
        self._parts, self._size, self._due = [], 0, None
        self.publisher.publish(framing.pack(parts, size))
        self.sent[0] += 1
        self.sent[1] += len(parts) // 2

    def request_stop(self) -> None:
        """SIGINT/SIGTERM: send what is gathered (the process's nodes stop at once)."""
        self._stopped = True

    def poll(self) -> float:
        """Lean-loop hook: send a due bundle; once every engine node of the process has
        finished (or was stopped), the last one, then wait for its acknowledgement; seconds
        until the next check."""
        if self.exit_code is not None:
            return 1.0
        now = time.monotonic()
        if self._closing is None:
            if not (self._stopped or all(n._closing is not None for n in self.engines)):
                if self._due is None:
                    return 1.0
                if now >= self._due:
                    self.flush()
                    return 1.0
                return self._due - now
            self.flush()
            timeout = (max(n.ack_timeout_s for n in self.engines) if not self._stopped
                       else 1.0)
            self._closing = now + timeout
        if self.publisher.wait_for_all_acked(Duration(seconds=0)):
            self.exit_code = EXIT_OK
        elif now > self._closing or not self.node.context.ok():
            self.node.get_logger().error(f'{BUNDLE_TOPIC}: the recorder did not acknowledge '
                                         'every bundle in time')
            self.exit_code = EXIT_TIMEOUT
        return 0.005

    @property
    def finished(self) -> bool:
        return self.exit_code is not None

    def summary(self) -> str:
        return f'bundles: {self.sent[1]} messages in {self.sent[0]} bundles to the recorder'
