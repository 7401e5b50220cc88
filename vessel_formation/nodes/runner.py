"""``main()`` of every node: init, drive the node until it finishes, clean Jazzy shutdown.

A node process is driven by :class:`LeanLoop`: one rcl wait set over the node's
subscriptions and services plus the SIGINT/SIGTERM guard condition, messages taken and handed
to the subscription callbacks directly, and the node's periodic checks run from
:meth:`poll`. That skips the executor machinery, which costs more CPU per message than DDS
itself (measured in ``bench``). The same node classes run under any rclpy executor too (the
pytest integration tests do that), where rclpy timers call the same periodic checks.
"""
from __future__ import annotations

import faulthandler
import os
import signal
import sys
import threading
import time
import traceback
from collections import deque
from collections.abc import Callable, Sequence
from typing import Any

import rclpy
from rclpy._rclpy_pybind11 import RCLError
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.signals import SignalHandlerGuardCondition, SignalHandlerOptions

from vessel_formation import dds_profile
from vessel_formation.errors import ConfigError, ObserverFailure
from vessel_formation.nodes.base import (
    EXIT_BAD_PARAMETER,
    EXIT_INTERRUPTED,
    EXIT_OBSERVER_FAILED,
    StartupError,
    enable_startup_guard,
    link_in_process,
    startup_guard,
)

#: how often [s] the lean loop takes what its quiet subscriptions hold (LeanLoop._sort_quiet)
QUIET_S = 0.05
#: the longest [s] the lean loop hands over in-process messages before it takes what DDS
#: brought (LeanLoop.spin_once)
LOCAL_SLICE_S = 0.02
#: set to 1 to log the lean loop's counters when a node process ends
LOOP_STATS_VAR = 'VESSEL_FORMATION_LOOP_STATS'


class LeanLoop:
    """Drive one node, or several of one process, without an executor (single thread; never
    also add them to an executor).

    Several engine nodes of one process (``vessel_nodes``) pass messages to each other
    through an in-process queue instead of DDS (:func:`~vessel_formation.nodes.base.
    link_in_process`); every topic is still published on DDS. Counters (``stats``): wake-ups
    of the wait set, empty wake-ups (nothing to take), seconds blocked in it, messages taken
    from DDS and delivered in process."""

    def __init__(self, node: Any | Sequence[Any], *, in_process: bool = True,
                 tasks: Sequence[Any] = ()) -> None:
        self.nodes = list(node) if isinstance(node, (list, tuple)) else [node]
        #: polled like the nodes until they report ``finished``, but no nodes (no
        #: subscriptions): the process's bundle to the recorder (nodes.bundle)
        self.tasks = list(tasks)
        self.node = self.nodes[0]
        self.context = self.node.context
        self._local: deque[tuple[Callable[[bytes], None], bytes]] = deque()
        self.links = (link_in_process(self.nodes, lambda h, data: self._local.append((h, data)))
                      if in_process and len(self.nodes) > 1 else 0)
        self._subs = [sub for n in self.nodes for sub in n.subscriptions]
        self._srvs = [srv for n in self.nodes for srv in n.services]
        #: the subscriptions in the wait set, and those taken every QUIET_S instead
        #: (:meth:`_sort_quiet`)
        self._active, self._quiet = self._subs, []
        self._t_quiet = 0.0
        self._signal = SignalHandlerGuardCondition(self.context)
        self._ws = _rclpy.WaitSet(len(self._subs), 1, 0, 0, len(self._srvs), 0,
                                  self.context.handle)
        self.stats = {'wakeups': 0, 'empty_wakeups': 0, 'blocked_s': 0.0, 'dds_taken': 0,
                      'in_process': 0}

    def _sort_quiet(self) -> None:
        """Every QUIET_S: take what the quiet subscriptions hold (a node's
        ``quiet_subscriptions()``: ones it may be handed up to QUIET_S late, the start
        barrier's of a running node), and sort them out of the wait set anew. Each
        subscription in the wait set costs every wake-up: 24 such per group process."""
        quiet_ids = {id(sub) for n in self.nodes
                     for sub in getattr(n, 'quiet_subscriptions', list)()}
        self._quiet = [sub for sub in self._subs if id(sub) in quiet_ids]
        self._active = [sub for sub in self._subs if id(sub) not in quiet_ids]
        for sub in self._quiet:
            self._take_all(sub)

    def _take_all(self, sub: Any) -> None:
        take = sub.handle.take_message
        while True:                        # drain: several samples may be queued
            taken = take(sub.msg_type, sub.raw)
            if taken is None:
                return
            self.stats['dds_taken'] += 1
            sub.callback(taken[0])

    def spin_once(self, timeout_s: float) -> None:
        """Wait up to ``timeout_s`` for messages or requests (not at all while in-process
        messages are queued), then handle all that are ready and the in-process queue (for up
        to LOCAL_SLICE_S)."""
        ws = self._ws
        stats = self.stats
        now = time.monotonic()
        if now >= self._t_quiet:
            self._t_quiet = now + QUIET_S
            self._sort_quiet()
        if self._quiet:
            timeout_s = min(timeout_s, self._t_quiet - now)
        active = self._active
        ws.clear_entities()                # rcl_wait clears non-ready slots: add every time
        for sub in active:
            ws.add_subscription(sub.handle)
        for srv in self._srvs:
            ws.add_service(srv.handle)
        ws.add_guard_condition(self._signal.handle)
        t0 = time.perf_counter()
        ws.wait(0 if self._local else max(0, int(timeout_s * 1e9)))
        stats['blocked_s'] += time.perf_counter() - t0
        stats['wakeups'] += 1
        if not self.context.ok():
            raise ExternalShutdownException()
        taken_before = stats['dds_taken']
        for i, sub in enumerate(active):
            if ws.is_ready('subscription', i):
                self._take_all(sub)
        served = False
        for i, srv in enumerate(self._srvs):
            if ws.is_ready('service', i):
                request, header = srv.handle.service_take_request(srv.srv_type.Request)
                if header is not None:
                    served = True
                    srv.send_response(srv.callback(request, srv.srv_type.Response()), header)
        local = self._local
        if stats['dds_taken'] == taken_before and not served and not local:
            stats['empty_wakeups'] += 1
        # FIFO, as DDS would deliver them; for at most LOCAL_SLICE_S, then back to the wait
        # set (at once: the queue is not empty): a vessel whose inputs are all in process (a
        # leader) would otherwise run its whole run in one drain while the process's other
        # nodes' DDS inputs wait, and with them the other processes
        deadline = time.monotonic() + LOCAL_SLICE_S
        while local:
            handler, data = local.popleft()
            stats['in_process'] += 1
            handler(data)
            if time.monotonic() >= deadline:
                break

    def run(self) -> None:
        """Spin until every node reports ``finished`` or the context shuts down."""
        nodes = self.nodes
        # batching (a node off the critical path sleeping between wake-ups) only pays off
        # for a process of its own: its neighbours in a shared process would wait too
        batch_s = float(getattr(self.node, 'batch_s', 0.0)) if len(nodes) == 1 else 0.0
        while True:
            live = [n for n in (*nodes, *self.tasks) if not n.finished]
            if not live:
                return
            self.spin_once(min(n.poll() for n in live))
            if batch_s:
                time.sleep(batch_s)        # let inputs queue up: one wake-up takes many

    def summary(self) -> str:
        """The counters as one log line."""
        s = self.stats
        return (f"lean loop: {s['wakeups']} wake-ups ({s['empty_wakeups']} empty), "
                f"{s['blocked_s']:.2f} s blocked, {s['dds_taken']} messages from DDS, "
                f"{s['in_process']} in process ({self.links} in-process links)")

    def destroy(self) -> None:
        self._signal.destroy()
        self._ws.destroy_when_not_in_use()


#: the longest a node process may take to tear DDS down once its work is done [s]
TEARDOWN_TIMEOUT_S = 5.0


def teardown_guard(status: int) -> None:
    """Exit with ``status`` if DDS teardown hangs.

    Fast DDS 2.14 can deadlock while destroying a participant when others leave at the same
    moment (main thread spinning in ``DomainParticipant::set_listener``, a discovery thread
    waiting on its mutex: seen once when a whole run ended together; eProsima/Fast-DDS has
    several such reports). By then the node's outputs are delivered and any bag is closed,
    so the process leaves instead of hanging the run."""
    def leave() -> None:
        print(f'warning: DDS teardown took over {TEARDOWN_TIMEOUT_S:g} s; exiting',
              file=sys.stderr, flush=True)
        os._exit(status)
    timer = threading.Timer(TEARDOWN_TIMEOUT_S, leave)
    timer.daemon = True
    timer.start()
    # The hang can hold the GIL (seen: the main thread spinning in set_listener for minutes),
    # and then the timer above never runs. faulthandler's watchdog is a C thread: it prints
    # the stacks and ends the process (status 1) without needing the GIL.
    faulthandler.dump_traceback_later(3 * TEARDOWN_TIMEOUT_S, exit=True)


#: after every node of the run said ``done``, stay at least this long [s] so this process's
#: readers acknowledge the last announcements (5 heartbeat periods of the shipped profile)
LEAVE_GRACE_S = 0.25
#: ... and at most this long for every reader to acknowledge this node's own ``done`` (Fast
#: DDS's default heartbeat period: a user's profile without the shipped one's 50 ms)
LEAVE_ACK_S = 3.0
#: how often [s] a finished node looks in the ROS graph for the unfinished ones
LEAVE_CHECK_S = 1.0


def takes_part(nodes: Sequence[Any]) -> bool:
    """True if every node announces its end and knows how many nodes of the run will."""
    return bool(nodes) and all(
        getattr(getattr(n, 'barrier', None), 'finishers', None) is not None for n in nodes)


def leave_together(loop: LeanLoop, nodes: Sequence[Any],
                   stopped: Callable[[], bool] = lambda: False) -> bool:
    """Wait until every node of the run has finished; True if the process may now leave
    without DDS teardown.

    Destroying a Fast DDS participant sends disposals of its endpoints and of itself, which
    every other participant processes under its discovery (PDP) mutex. When a whole graph of
    ~100 processes leaves at once that is ~10,000 remote-participant removals on a few
    cores: teardowns of 5-15 s each, and Fast DDS 2.14 can deadlock a process for good while
    a remote participant's lease check fires during such a removal (eProsima/Fast-DDS#6502;
    docs/performance.md, "Teardown"). Leaving without teardown avoids both, but only once no
    other node can still be waiting for this process's readers to acknowledge samples: a
    reader of a vanished process stays matched until its lease ends.

    So every node says ``done`` when it has finished (its outputs acknowledged, its bag
    closed, or given up: :meth:`StartBarrier.announce_done`), and a process leaves only when
    every node expected to finish has said so -- or the ones that have not are gone from the
    ROS graph (a node that died says nothing; it is dropped when its lease ends) -- after its
    own ``done`` was acknowledged (at most :data:`LEAVE_ACK_S`) and at least
    :data:`LEAVE_GRACE_S` (its readers acknowledge the last ones). The loop keeps taking (and
    the finished nodes ignoring) messages meanwhile. False -- tear down as usual -- on
    SIGINT/SIGTERM (``stopped``, or the context shut down)."""
    if not takes_part(nodes):
        return False
    barriers = [n.barrier for n in nodes]
    t_check = time.monotonic() + LEAVE_CHECK_S
    try:
        while not all(b.all_finished for b in barriers):
            loop.spin_once(0.1)
            if stopped():
                return False
            now = time.monotonic()
            if now >= t_check and not all(b.all_finished for b in barriers):
                t_check = now + LEAVE_CHECK_S
                if not barriers[0].unfinished_in_graph():
                    nodes[0].get_logger().warning(
                        f'{barriers[0].finish_status()}; the others are gone from the ROS '
                        'graph without saying so')
                    break
        t_all = time.monotonic()
        while True:
            delivered = all(b.done_delivered(0.0) for b in barriers)
            now = time.monotonic()
            if (delivered and now - t_all >= LEAVE_GRACE_S) or now - t_all >= LEAVE_ACK_S:
                return True
            loop.spin_once(0.02)
            if stopped():
                return False
    except (KeyboardInterrupt, ExternalShutdownException):
        return False


def make_executor(context: Any) -> Any:
    """An executor for nodes spun together in one process (tests, tools)."""
    return SingleThreadedExecutor(context=context)


def spin_until_finished(node: Any, executor: Any | None = None) -> None:
    """Spin ``node`` in an executor until its ``finished`` flag is set."""
    own = executor is None
    executor = executor or make_executor(node.context)
    executor.add_node(node)
    try:
        while not node.finished and node.context.ok():
            executor.spin_once(timeout_sec=0.1)
    finally:
        executor.remove_node(node)
        if own:
            executor.shutdown()


def run_node(factory: Callable[[], Any], args: Sequence[str] | None = None, *,
             on_exit: Callable[[Any], None] | None = None, drain_on_signal: bool = False) -> int:
    """Create the node, drive it to completion with a :class:`LeanLoop`, return its status.

    ``drain_on_signal``: SIGINT/SIGTERM call ``node.request_stop()`` instead of shutting the
    context down at once, so the node can still take what is queued (the recorder does).
    """
    return run_nodes([factory], args, on_exit=on_exit, drain_on_signal=drain_on_signal)


def run_nodes(factories: Sequence[Callable[[], Any]], args: Sequence[str] | None = None, *,
              on_exit: Callable[[Any], None] | None = None,
              drain_on_signal: bool = False,
              tasks: Callable[[list[Any]], list[Any]] | None = None) -> int:
    """:func:`run_node` for several nodes in one process (one wait set): the status is the
    first non-zero exit code of the nodes, else 0. ``tasks``: made from the nodes once they
    exist, polled by the loop with them (:class:`LeanLoop`), stopped by a signal with them
    and counted in the status (the process's bundle sender, ``nodes.bundle``)."""
    try:
        dds_profile.apply()                # past 32 participants on one host, loopback only
    except ConfigError as err:
        print(f'error: {err}', file=sys.stderr)
        return EXIT_BAD_PARAMETER
    if drain_on_signal:
        rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    else:
        rclpy.init(args=args)
    nodes: list[Any] = []
    loop = None
    status = EXIT_INTERRUPTED
    signalled = [False]
    try:
        enable_startup_guard()                 # a node that hangs in DDS while constructed
        for factory in factories:              # ends (exit 14) instead of stalling the run
            nodes.append(factory())
        extra = tasks(nodes) if tasks is not None else []    # its publisher: guarded too
        startup_guard(None)                    # every node constructed (nodes.base)
        for node in nodes:
            if hasattr(node, 'allow_kill'):
                node.allow_kill = True         # its own process: faults.kill is a real SIGKILL
        if drain_on_signal:
            for sig in (signal.SIGINT, signal.SIGTERM):
                signal.signal(sig, lambda *_: [signalled.__setitem__(0, True)]
                              + [n.request_stop() for n in (*nodes, *extra)])
        loop = LeanLoop(nodes, tasks=extra)
        loop.run()
        if os.environ.get(LOOP_STATS_VAR) == '1':
            nodes[0].get_logger().info(loop.summary())
            for task in extra:
                nodes[0].get_logger().info(task.summary())
        codes = [int(n.exit_code) for n in (*nodes, *extra)]
        status = next((c for c in codes if c != 0), 0)
        return status
    except StartupError as err:
        print(f'error: {err}', file=sys.stderr)
        status = EXIT_BAD_PARAMETER
        return status
    except (KeyboardInterrupt, ExternalShutdownException):
        return EXIT_INTERRUPTED
    except RCLError:
        if nodes and not nodes[0].context.ok():   # shut down while publishing
            return EXIT_INTERRUPTED
        traceback.print_exc()
        status = 1
        return status
    except ObserverFailure as err:    # a plugin observer raised or returned NaN: stop, say why
        print(f'error: observer stopped: {err}', file=sys.stderr)
        status = EXIT_OBSERVER_FAILED
        return status
    except Exception:  # noqa: BLE001 -- the process ends in `finally`: say why first
        traceback.print_exc()
        status = 1
        return status
    finally:
        startup_guard(None)                    # a node that failed to start: no guard left
        for node in nodes:
            if on_exit is not None:
                on_exit(node)
        if status == 0 and loop is not None and leave_together(loop, nodes,
                                                               lambda: signalled[0]):
            if os.environ.get(LOOP_STATS_VAR) == '1':
                nodes[0].get_logger().info(f'left together: {nodes[0].barrier.finish_status()}'
                                           ', no DDS teardown')
            sys.stdout.flush()
            sys.stderr.flush()
            os._exit(status)               # every node of the run finished: no DDS teardown
        teardown_guard(status)
        if loop is not None:
            loop.destroy()
        for node in nodes:
            node.destroy_node()
        rclpy.try_shutdown()
