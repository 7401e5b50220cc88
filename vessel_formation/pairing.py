"""Live pairing of irregular odometry with held commands, for an observer on real data (no ROS).

A vessel's odometry comes at its own, irregular stamps; its control wrench at another rate,
held between messages (a driver may log a command only when it changes). An observer takes,
at each odometry stamp t_k, the velocity nu_k and the mean of the wrench applied over
(t_{k-1}, t_k]. :class:`OdomCommandPairing` turns the two live streams into exactly the
samples the offline path (:func:`vessel_formation.reestimation.reestimate_track`) feeds the
observer: the same start (the first odometry at or after the first command), the same
interval means (:func:`vessel_formation.reestimation.mean_wrench`, the one home of that
arithmetic), gaps as longer intervals.

Out of order and late messages. Every accepted odometry sample raises the high-water mark
(the newest odometry stamp seen). A sample is released to the observer once the mark is
``window_ns`` past its stamp, in stamp order; so odometry that arrives out of order by less
than the window is put back in order, and a command stamped before t_k is used if it arrives
before odometry stamped t_k + window does. Commands never release anything (two topics have
no common arrival order in ROS, and a held command may be silent for long). A message that
arrives after its moment has passed (an odometry stamp at or before the last released one, a
command stamped before it) is dropped and counted, never used: the observer's state is never
rewound. :meth:`flush` releases whatever waits (the streams went quiet). With ``window_ns`` 0
every sample is released on arrival.

:class:`LiveObserver` wraps an observer of the core with a pairing: messages in, stamped
estimates out, plus the counters a node reports as diagnostics. :class:`PaceMonitor` tells
how far a real-time (wall-clock paced) run falls behind.
"""
from __future__ import annotations

import bisect
import heapq
import math
from collections import Counter, deque
from collections.abc import Sequence
from typing import Any, NamedTuple

import numpy as np

from vessel_formation.lockstep import stamp_to_s
from vessel_formation.reestimation import mean_wrench

__all__ = ['DUPLICATE', 'GAP_FACTOR', 'NON_FINITE', 'TOO_OLD', 'LiveObserver',
           'OdomCommandPairing', 'PaceMonitor', 'Paired', 'StreamStats']

#: rejection reasons (stable labels: they key the drop counters)
DUPLICATE = 'duplicate header.stamp'
TOO_OLD = 'header.stamp older than the reorder window'
NON_FINITE = 'non-finite value'
#: an interval longer than this many times the median of the recent ones counts as a gap
GAP_FACTOR = 1.5
#: intervals the median (gap detection) and the rates are taken over
HISTORY = 64


class Paired(NamedTuple):
    """One observer sample: nu at ``stamp_ns``, ``tau`` the mean wrench applied over the
    interval since the previous sample (None for the first one), and the caller's ``tag``."""

    stamp_ns: int
    nu: np.ndarray
    tau: np.ndarray | None
    tag: Any


class StreamStats:
    """Counts and recent stamps of one input stream."""

    def __init__(self) -> None:
        self.received = 0
        self.accepted = 0
        self.dropped: Counter[str] = Counter()
        self.stamps: deque[int] = deque(maxlen=HISTORY)

    def rate_hz(self) -> float | None:
        """Mean message rate over the recent stamps [Hz] (None with fewer than two)."""
        if len(self.stamps) < 2:
            return None
        span = max(self.stamps) - min(self.stamps)
        return (len(self.stamps) - 1) * 1e9 / span if span > 0 else None


def _finite(values: Sequence[float]) -> bool:
    return all(math.isfinite(x) for x in values)


class OdomCommandPairing:
    """Pairs odometry samples with the mean of the held commands (see the module docstring).

    ``window_ns`` >= 0 [ns of stamp time]: how far the newest stamp must be past a sample
    before it is released (the reorder window).
    """

    def __init__(self, window_ns: int) -> None:
        if not (isinstance(window_ns, int) and window_ns >= 0):
            raise ValueError(f'window_ns must be an integer >= 0, got {window_ns!r}')
        self.window_ns = window_ns
        self._pending: list[tuple[int, int, np.ndarray, Any]] = []   # heap: stamp, seq, nu, tag
        self._pending_stamps: set[int] = set()
        self._seq = 0
        self._cmd_stamps: list[int] = []          # increasing; [0] is in force at the last t
        self._cmd_values: list[tuple[float, float, float]] = []
        self.high_ns: int | None = None           # newest odometry stamp accepted
        self.last_ns: int | None = None           # stamp of the last released sample
        self.odom = StreamStats()
        self.command = StreamStats()
        #: odometry released before any command was in force (no estimate: nothing applied
        #: is known), as the offline path skips them
        self.before_first_command = 0
        self.gaps = 0
        self.last_step_ns: int | None = None
        self.max_step_ns: int | None = None
        self._steps: deque[int] = deque(maxlen=HISTORY)

    # ------------------------------------------------------------------ input
    def add_odom(self, stamp_ns: int, nu: Sequence[float], tag: Any = None, *,
                 release: bool = True) -> tuple[list[Paired], str | None]:
        """Take an odometry sample; returns the samples it released and a rejection reason
        (None: accepted). With ``release`` False nothing is released until :meth:`release`
        (a node that takes a batch of messages topic by topic releases after the batch, so
        the commands of the batch count)."""
        stamp_ns = int(stamp_ns)
        values = [float(x) for x in nu]
        reason = self._verdict(self.odom, values, stamp_ns, stamp_ns == self.last_ns
                               or stamp_ns in self._pending_stamps)
        if reason is not None:
            return [], reason
        heapq.heappush(self._pending, (stamp_ns, self._seq, np.array(values), tag))
        self._seq += 1
        self._pending_stamps.add(stamp_ns)
        if self.high_ns is None or stamp_ns > self.high_ns:
            self.high_ns = stamp_ns
        return (self.release() if release else []), None

    def add_command(self, stamp_ns: int, tau: Sequence[float]
                    ) -> tuple[list[Paired], str | None]:
        """Take a command (applied from its stamp until the next one); returns the samples
        it released (none: only odometry releases) and a rejection reason (None: accepted)."""
        stamp_ns = int(stamp_ns)
        values = tuple(float(x) for x in tau)
        i = bisect.bisect_left(self._cmd_stamps, stamp_ns)
        reason = self._verdict(self.command, values, stamp_ns,
                               i < len(self._cmd_stamps) and self._cmd_stamps[i] == stamp_ns)
        if reason is not None:
            return [], reason
        a, b, c = values
        self._cmd_stamps.insert(i, stamp_ns)
        self._cmd_values.insert(i, (a, b, c))
        return [], None

    def _verdict(self, stats: StreamStats, values: Sequence[float], stamp_ns: int,
                 duplicate: bool) -> str | None:
        """Count a message on ``stats``; its rejection reason, or None (accepted). A command
        stamped before the last estimated odometry would change an interval already
        estimated: too old, as an odometry sample at or before it is."""
        stats.received += 1
        if len(values) != 3 or not _finite(values):
            reason: str | None = NON_FINITE
        elif self.last_ns is not None and stamp_ns < self.last_ns:
            reason = TOO_OLD
        elif duplicate:
            reason = DUPLICATE
        else:
            stats.accepted += 1
            stats.stamps.append(stamp_ns)
            return None
        stats.dropped[reason] += 1
        return reason

    def flush(self) -> list[Paired]:
        """Release every waiting sample (the inputs went quiet)."""
        return self._release(None)

    @property
    def pending(self) -> int:
        """Odometry samples waiting for the reorder window."""
        return len(self._pending)

    @property
    def has_command(self) -> bool:
        return bool(self._cmd_stamps)

    # ------------------------------------------------------------------ release
    def release(self) -> list[Paired]:
        """Release the samples the high-water mark has passed by the window."""
        if self.high_ns is None:
            return []
        return self._release(self.high_ns - self.window_ns)

    def _release(self, limit_ns: int | None) -> list[Paired]:
        out: list[Paired] = []
        pending = self._pending
        while pending and (limit_ns is None or pending[0][0] <= limit_ns):
            stamp, _, nu, tag = heapq.heappop(pending)
            self._pending_stamps.discard(stamp)
            sample = self._pair(stamp, nu, tag)
            if sample is not None:
                out.append(sample)
        return out

    def _pair(self, stamp: int, nu: np.ndarray, tag: Any) -> Paired | None:
        cs = self._cmd_stamps
        if self.last_ns is None:
            if not cs or cs[0] > stamp:
                self.before_first_command += 1
                return None
            self._forget_before(stamp)
            self.last_ns = stamp
            return Paired(stamp, nu, None, tag)
        t0 = self.last_ns
        # the commands kept start with the one in force at t0 (see _forget_before)
        tau = mean_wrench(cs, self._cmd_values, t0, stamp)
        self._note_step(stamp - t0)
        self._forget_before(stamp)
        self.last_ns = stamp
        return Paired(stamp, nu, tau, tag)

    def _forget_before(self, stamp: int) -> None:
        """Keep the command in force at ``stamp`` and the later ones."""
        j = bisect.bisect_right(self._cmd_stamps, stamp) - 1
        if j > 0:
            del self._cmd_stamps[:j]
            del self._cmd_values[:j]

    def _note_step(self, h: int) -> None:
        if len(self._steps) >= 4:
            median = sorted(self._steps)[len(self._steps) // 2]
            if h > GAP_FACTOR * median:
                self.gaps += 1
        self._steps.append(h)
        self.last_step_ns = h
        self.max_step_ns = h if self.max_step_ns is None else max(self.max_step_ns, h)


class LiveObserver:
    """An observer of the core fed by an :class:`OdomCommandPairing`: stamped estimates out.

    ``observer`` is what :func:`vessel_formation.observers.make_observer` builds (any
    registered method). Every released sample gives one estimate, stamped with its odometry
    stamp: (stamp_ns, estimate [N, N, N m], tag).
    """

    def __init__(self, observer: Any, window_ns: int) -> None:
        self.observer = observer
        self.pairing = OdomCommandPairing(window_ns)
        self.estimates = 0
        self.last_stamp_ns: int | None = None

    def add_odom(self, stamp_ns: int, nu: Sequence[float], tag: Any = None, *,
                 release: bool = True) -> tuple[list[tuple[int, np.ndarray, Any]], str | None]:
        released, reason = self.pairing.add_odom(stamp_ns, nu, tag, release=release)
        return self._estimate(released), reason

    def release(self) -> list[tuple[int, np.ndarray, Any]]:
        return self._estimate(self.pairing.release())

    def add_command(self, stamp_ns: int, tau: Sequence[float]
                    ) -> tuple[list[tuple[int, np.ndarray, Any]], str | None]:
        released, reason = self.pairing.add_command(stamp_ns, tau)
        return self._estimate(released), reason

    def flush(self) -> list[tuple[int, np.ndarray, Any]]:
        return self._estimate(self.pairing.flush())

    def _estimate(self, released: list[Paired]) -> list[tuple[int, np.ndarray, Any]]:
        out = []
        update = self.observer.update
        for s in released:
            tau = np.zeros(3) if s.tau is None else s.tau
            out.append((s.stamp_ns, update(stamp_to_s(s.stamp_ns), s.nu, tau), s.tag))
            self.last_stamp_ns = s.stamp_ns
        self.estimates += len(out)
        return out


class PaceMonitor:
    """How far a wall-clock paced run (real-time mode) falls behind the wall clock.

    ``pace_s`` is the wall time one step should take. After each step, ``step(wall_s,
    steps)`` compares the wall time since :meth:`start` with ``steps * pace_s``: the lag
    [s]; a step more than one pace behind counts as late.
    """

    def __init__(self, pace_s: float) -> None:
        if not pace_s > 0:
            raise ValueError(f'pace_s must be > 0, got {pace_s!r}')
        self.pace_s = float(pace_s)
        self.t0: float | None = None
        self.steps = 0
        self.late_steps = 0
        self.lag_s = 0.0
        self.max_lag_s = 0.0

    def start(self, wall_s: float) -> None:
        self.t0 = float(wall_s)

    def step(self, wall_s: float, steps: int) -> float:
        """Record that ``steps`` steps are done at ``wall_s``; returns the lag [s]."""
        if self.t0 is None:
            self.start(wall_s)
        assert self.t0 is not None
        self.steps = steps
        self.lag_s = (wall_s - self.t0) - steps * self.pace_s
        if self.lag_s > self.pace_s:
            self.late_steps += 1
        self.max_lag_s = max(self.max_lag_s, self.lag_s)
        return self.lag_s

    @property
    def behind(self) -> bool:
        return self.late_steps > 0

    def summary(self, sim_s: float, wall_s: float, rate_factor: float) -> str:
        """One line: kept up, or how far and how often the run fell behind."""
        speed = sim_s / wall_s if wall_s > 0 else float('inf')
        head = (f'{wall_s:.2f} s of wall time for {sim_s:.2f} s simulated ({speed:.2f}x, '
                f'asked {rate_factor:g}x)')
        if not self.behind:
            return f'kept real time: {head}'
        return (f'fell behind the wall clock: {self.late_steps} of {self.steps} steps more than '
                f'one step ({1e3 * self.pace_s:.3g} ms) late, at worst {self.max_lag_s:.3f} s '
                f'behind; {head}')
