"""Fault injection: what a scenario's ``faults`` section may break, and how, deterministically.

A scenario file may add::

    faults:
      seed: 7                               # every random draw below is seeded: same bag twice
      velocity_noise_std: [0.01, 0.01, 0.002]   # white Gaussian noise on the measured nu
                                                # [m/s, m/s, rad/s] of every vessel's odometry
      hold_timeout_s: 0.5                   # real time: a command older than this is not held
      topics:                               # per topic (fnmatch pattern, first match wins)
        /vessel_2/odom: {drop: 0.05, delay_s: 0.02, jitter_s: 0.01}
        /*/control_wrench: {duplicate: 0.01, reorder: 0.01}
      kill:                                 # a node dies (SIGKILL) once its step reaches at_s
        - {node: /vessel_3/observer, at_s: 20.0}

* Velocity noise is sensor noise: the simulator keeps the true state and publishes
  ``nu + n_k`` with ``n_k ~ N(0, diag(std^2))`` drawn from a generator seeded by
  ``(seed, vessel)``, so the run (and its bag) is the same every time. Every consumer
  (observer, controllers, recorder) sees the noisy odometry, as on a real vessel.
* Message faults act at the publisher of a topic (:class:`LinkFaults`): a message is lost
  with probability ``drop``, sent twice with probability ``duplicate``, held back and sent
  after the next one with probability ``reorder`` (or after ``REORDER_HOLD_S`` of wall time
  if no next one comes: in lock-step the next one waits for this one), and sent
  ``delay_s + U(0, jitter_s)`` simulated seconds late (lock-step: wall seconds). Lock-step
  runs wait for every message, so ``drop`` needs real-time mode (refused by ``run_plan``,
  the nodes and ``simulate`` otherwise); duplicates, reordering and delays are harmless
  there (inputs are matched by stamp) and only cost time.
* ``kill`` ends a graph node abruptly mid-run: in lock-step the others stop with a clear
  "waiting for" error and the recorder closes a complete bag up to that point; in real time
  the others carry on (observers take the gap as a longer step, the simulator stops holding a
  command older than ``hold_timeout_s`` and applies zero thrust).
"""
from __future__ import annotations

import fnmatch
import zlib
from collections import Counter
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Generic, TypeVar

import numpy as np

from vessel_formation.errors import ConfigError
from vessel_formation.validate import as_float, as_int, as_mapping, as_str, as_vector, check_keys
from vessel_formation.wire.names import (
    CONTROL_WRENCH,
    DISTURBANCE_ESTIMATE,
    DISTURBANCE_TRUE,
    ODOM,
    topic,
)

#: the roles a ``kill`` entry may name (graph nodes; the recorder is not a fault target)
KILLABLE_ROLES = ('vessel_sim', 'disturbance_injector', 'observer', 'formation_controller')
#: the data topics of a vessel a fault may target
TOPIC_ROLES = (ODOM, CONTROL_WRENCH, DISTURBANCE_TRUE, DISTURBANCE_ESTIMATE)
#: default real-time hold of a stale command [s, simulated time]
HOLD_TIMEOUT_S = 0.5
#: a reordered (held back) message goes out at the latest this long after it was due [s, wall]
REORDER_HOLD_S = 0.05
#: upper bound on an injected delay [s]: longer would only hide a configuration mistake
MAX_DELAY_S = 60.0

P = TypeVar('P')


@dataclass(frozen=True)
class LinkFaults:
    """Faults of one topic's messages (probabilities per message, delays in simulated s)."""

    drop: float = 0.0
    duplicate: float = 0.0
    reorder: float = 0.0
    delay_s: float = 0.0
    jitter_s: float = 0.0

    @property
    def delays(self) -> bool:
        return self.delay_s > 0.0 or self.jitter_s > 0.0

    @property
    def timed(self) -> bool:
        """True when the publisher needs a timer (delayed or held-back messages)."""
        return self.delays or self.reorder > 0.0

    def to_config(self) -> dict[str, float]:
        return {k: getattr(self, k) for k in ('drop', 'duplicate', 'reorder', 'delay_s',
                                              'jitter_s') if getattr(self, k)}


@dataclass(frozen=True)
class NodeKill:
    """Node ``node`` (``/<vessel>/<role>``) dies once its step reaches ``at_s`` [s]."""

    node: str
    at_s: float


@dataclass(frozen=True)
class Faults:
    """A scenario's ``faults`` section (all off by default)."""

    seed: int = 0
    velocity_noise_std: np.ndarray = field(default_factory=lambda: np.zeros(3))
    hold_timeout_s: float = HOLD_TIMEOUT_S
    topics: tuple[tuple[str, LinkFaults], ...] = ()
    kill: tuple[NodeKill, ...] = ()

    @property
    def noisy(self) -> bool:
        return bool(np.any(self.velocity_noise_std > 0.0))

    @property
    def active(self) -> bool:
        """True when anything is configured (the section is then written into bags)."""
        return (self.noisy or bool(self.topics) or bool(self.kill)
                or self.hold_timeout_s != HOLD_TIMEOUT_S)

    def link(self, topic: str) -> LinkFaults | None:
        """The faults of ``topic`` (first matching pattern), or None."""
        for pattern, faults in self.topics:
            if fnmatch.fnmatchcase(topic, pattern):
                return faults
        return None

    def check_lockstep(self, source: str | None = None) -> None:
        """Refuse message loss in a lock-step run: it waits for every message and would
        stop at the first lost one (ConfigError naming the pattern)."""
        for pattern, spec in self.topics:
            if spec.drop > 0:
                raise ConfigError(f'faults.topics.{pattern}.drop', 'message loss needs '
                                  'real-time mode (a lock-step run waits for every message '
                                  'and would stop at the first lost one)', value=spec.drop,
                                  source=source)

    def kill_time_s(self, node: str) -> float | None:
        """When node ``/<vessel>/<role>`` is to die [s], or None."""
        times = [k.at_s for k in self.kill if k.node == node]
        return min(times) if times else None

    def to_config(self) -> dict[str, Any]:
        out: dict[str, Any] = {'seed': self.seed}
        if self.noisy:
            out['velocity_noise_std'] = [float(x) for x in self.velocity_noise_std]
        if self.hold_timeout_s != HOLD_TIMEOUT_S:
            out['hold_timeout_s'] = self.hold_timeout_s
        if self.topics:
            out['topics'] = {p: f.to_config() for p, f in self.topics}
        if self.kill:
            out['kill'] = [{'node': k.node, 'at_s': k.at_s} for k in self.kill]
        return out


def _probability(value: Any, fld: str) -> float:
    return as_float(value, fld, min_value=0.0, max_value=1.0)


def link_faults_from_config(cfg: Any, fld: str) -> LinkFaults:
    cfg = as_mapping(cfg, fld)
    check_keys(cfg, fld, optional=('drop', 'duplicate', 'reorder', 'delay_s', 'jitter_s'))
    out = LinkFaults(
        drop=_probability(cfg.get('drop', 0.0), f'{fld}.drop'),
        duplicate=_probability(cfg.get('duplicate', 0.0), f'{fld}.duplicate'),
        reorder=_probability(cfg.get('reorder', 0.0), f'{fld}.reorder'),
        delay_s=as_float(cfg.get('delay_s', 0.0), f'{fld}.delay_s', min_value=0.0,
                         max_value=MAX_DELAY_S),
        jitter_s=as_float(cfg.get('jitter_s', 0.0), f'{fld}.jitter_s', min_value=0.0,
                          max_value=MAX_DELAY_S))
    if out.drop == 1.0:
        raise ConfigError(f'{fld}.drop', 'must be < 1 (a topic that never delivers is a '
                          'missing node: use `kill`)', value=out.drop)
    return out


def faults_from_config(cfg: Any, vessels: Mapping[str, Any], duration_s: float) -> Faults:
    """Validate a ``faults`` section; topics and nodes must belong to the scenario."""
    cfg = as_mapping(cfg, 'faults')
    check_keys(cfg, 'faults', optional=('seed', 'velocity_noise_std', 'hold_timeout_s',
                                        'topics', 'kill'))
    seed = as_int(cfg.get('seed', 0), 'faults.seed', min_value=0)
    std = as_vector(cfg.get('velocity_noise_std', [0.0, 0.0, 0.0]), 'faults.velocity_noise_std')
    if np.any(std < 0):
        raise ConfigError('faults.velocity_noise_std', 'must be >= 0 on every axis',
                          value=std.tolist())
    hold = as_float(cfg.get('hold_timeout_s', HOLD_TIMEOUT_S), 'faults.hold_timeout_s',
                    min_value=0.0, strict_min=True)
    topics = []
    for pattern, spec in as_mapping(cfg.get('topics', {}), 'faults.topics').items():
        where = f'faults.topics.{pattern}'
        if not isinstance(pattern, str) or not pattern.startswith('/'):
            raise ConfigError(where, 'must be a topic name or pattern starting with /',
                              value=pattern)
        known = [topic(v, role) for v in vessels for role in TOPIC_ROLES]
        if not fnmatch.filter(known, pattern):
            raise ConfigError(where, f'matches no topic of the scenario (topics are '
                              f'/<vessel>/<role>, role in {list(TOPIC_ROLES)})', value=pattern)
        topics.append((pattern, link_faults_from_config(spec, where)))
    kills = []
    raw_kills = cfg.get('kill', [])
    if not isinstance(raw_kills, list):
        raise ConfigError('faults.kill', 'must be a list of {node, at_s}', value=raw_kills)
    for i, entry in enumerate(raw_kills):
        where = f'faults.kill[{i}]'
        entry = as_mapping(entry, where)
        check_keys(entry, where, required=('node', 'at_s'))
        node = as_str(entry['node'], f'{where}.node')
        parts = node.split('/')
        if len(parts) != 3 or parts[0] or parts[1] not in vessels \
                or parts[2] not in KILLABLE_ROLES:
            raise ConfigError(f'{where}.node', f'must be /<vessel>/<role> with a vessel of the '
                              f'scenario {sorted(vessels)} and a role in {list(KILLABLE_ROLES)}',
                              value=node)
        at_s = as_float(entry['at_s'], f'{where}.at_s', min_value=0.0, max_value=duration_s)
        kills.append(NodeKill(node, at_s))
    return Faults(seed=seed, velocity_noise_std=std, hold_timeout_s=hold, topics=tuple(topics),
                  kill=tuple(kills))


def stream_rng(seed: int, name: str) -> np.random.Generator:
    """A generator of its own for each named stream (vessel, topic): reproducible whatever
    order the nodes start or run in."""
    return np.random.default_rng([seed, zlib.crc32(name.encode('utf-8'))])


class VelocityNoise:
    """The noise added to one vessel's measured nu, one draw per published sample."""

    def __init__(self, faults: Faults, vessel: str) -> None:
        self.std = np.asarray(faults.velocity_noise_std, dtype=float)
        self._rng = stream_rng(faults.seed, f'{vessel}/velocity_noise')

    def __call__(self, nu: np.ndarray) -> np.ndarray:
        return nu + self.std * self._rng.standard_normal(3)


class FaultyLink(Generic[P]):
    """Applies a topic's :class:`LinkFaults` to its outgoing messages, in publish order.

    :meth:`route` returns ``(delay_s, payload)`` pairs to send for one message (none when it
    is dropped; two when duplicated; a held-back message comes out after the next one).
    Random draws are per message in a fixed order, so the fault pattern depends only on the
    seed and the topic. ``counts`` holds what was done, for the node's log and diagnostics.
    """

    def __init__(self, faults: LinkFaults, seed: int, topic: str) -> None:
        self.faults = faults
        self._rng = stream_rng(seed, topic)
        self._held: P | None = None
        self.counts: Counter[str] = Counter()

    def route(self, payload: P) -> list[tuple[float, P]]:
        f = self.faults
        u_drop, u_dup, u_reorder, u_jitter = self._rng.random(4)
        self.counts['published'] += 1
        if u_drop < f.drop:
            self.counts['dropped'] += 1
            return []
        delay = f.delay_s + f.jitter_s * u_jitter
        if f.delays:
            self.counts['delayed'] += 1
        copies = 2 if u_dup < f.duplicate else 1
        if copies == 2:
            self.counts['duplicated'] += 1
        out = [(delay, payload)] * copies
        if self._held is not None:                  # the held message goes after this one
            out.append((delay, self._held))
            self._held = None
        elif u_reorder < f.reorder:
            self.counts['reordered'] += 1
            self._held = payload
            return out[1:]                          # sent later (its duplicate, if any, now)
        return out

    @property
    def holding(self) -> bool:
        return self._held is not None

    def flush(self) -> list[tuple[float, P]]:
        """What is held back, to send now: a reordered message is late, never lost."""
        held, self._held = self._held, None
        return [] if held is None else [(0.0, held)]

    def summary(self) -> str:
        return ', '.join(f'{n} {what}' for what, n in sorted(self.counts.items()))
