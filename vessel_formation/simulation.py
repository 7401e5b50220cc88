"""In-process simulation of a scenario: every lock-step engine, wired by an in-memory bus.

One step k (stamp t_k = k * period), as the node graph runs it (see :mod:`lockstep`):

1. every simulator publishes odometry (eta_k, nu_k);
2. every observer takes nu_k and the command applied over (t_{k-1}, t_k] -> estimate at t_k;
3. every controller takes its own and its graph neighbours' odometry (and, with feed-forward,
   its estimate) -> command stamped t_k, applied over [t_k, t_{k+1});
4. every simulator integrates to t_{k+1} (RK4 with sub-steps) under that command and the true
   disturbance, applied as the first-order hold (linear interpolation) of the injector's
   samples at t_k and t_{k+1}. At 100 Hz the hold differs from the continuous profile (44)
   by at most h^2 max|d^2 tau_d/dt^2| / 8, about 2e-6 N.

Consumers receive odometry as they would from a message: psi through the quaternion.
Because the engines are the ones the nodes run, an in-process run and a node-graph run of the
same scenario produce the same numbers.
"""
from __future__ import annotations

from collections import defaultdict, deque
from collections.abc import Callable

import numpy as np

from vessel_formation.bag import VesselTrack
from vessel_formation.dynamics import seen_eta
from vessel_formation.graph import CONTROL_WRENCH, DISTURBANCE_ESTIMATE, DISTURBANCE_TRUE, ODOM
from vessel_formation.lockstep import (  # noqa: F401 (re-exported for callers)
    Emission, Engine, Key, VesselSimulator, scenario_engines, stamp_to_s)
from vessel_formation.scenario import Scenario

#: bag field of each wrench role
WRENCH_FIELD = {CONTROL_WRENCH: 'tau', DISTURBANCE_TRUE: 'tau_d',
                DISTURBANCE_ESTIMATE: 'tau_hat'}


def delivered(emission: Emission) -> Emission:
    """What a subscriber decodes from the message carrying ``emission``."""
    if emission.key.role == ODOM:
        eta, nu = emission.value
        return emission._replace(value=(seen_eta(eta), nu))
    return emission


def run_scenario(scenario: Scenario, *,
                 progress: Callable[[int, int], None] | None = None) -> dict[str, VesselTrack]:
    """Run the whole scenario in this process; returns every vessel's recorded series."""
    n = scenario.n_steps
    period = scenario.period_ns
    engines = scenario_engines(scenario)
    subscribers: dict[Key, list[Engine]] = defaultdict(list)
    for engine in engines:
        for key in engine.inboxes:
            subscribers[key].append(engine)
    rec = {v: {f: np.zeros((n + 1, 3)) for f in ('eta', 'nu', 'tau', 'tau_d', 'tau_hat')}
           for v in scenario.vessels}
    queue: deque[Emission] = deque()
    for engine in engines:
        queue.extend(engine.start())
    step_every = max(1, n // 100)
    while queue:
        em = queue.popleft()
        k = em.stamp_ns // period
        r = rec[em.key.vessel]
        if em.key.role == ODOM:
            r['eta'][k], r['nu'][k] = em.value
            if progress is not None and em.key.vessel == engines[0].vessel and \
                    k % step_every == 0:
                progress(k, n)
        else:
            r[WRENCH_FIELD[em.key.role]][k] = em.value
        msg = delivered(em)
        for engine in subscribers[em.key]:
            out, reason = engine.on_input(msg.key, msg.stamp_ns, msg.value)
            if reason is not None:
                raise RuntimeError(f'{engine.role} {engine.vessel} rejected {em.key.topic} at '
                                   f'{em.stamp_ns} ns: {reason}')
            queue.extend(out)
    stuck = [(e.role, e.vessel, e.missing()) for e in engines if not e.done]
    if stuck:
        raise RuntimeError(f'lock-step run did not complete: {stuck}')
    if progress is not None:
        progress(n, n)
    stamps = np.arange(n + 1, dtype=np.int64) * period
    return {v: VesselTrack(stamp_ns=stamps.copy(), **rec[v]) for v in scenario.vessels}
