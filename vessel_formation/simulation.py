"""In-process simulation of a scenario: the same per-step logic the node graph distributes.

One step k (stamp t_k = k * period) in the order the lock-step node graph runs it:

1. every vessel's odometry (eta_k, nu_k) is sampled;
2. every observer takes nu_k and the wrench applied over (t_{k-1}, t_k] -> estimate at t_k;
3. every controller takes its own and its graph neighbours' odometry (and, with feed-forward,
   its estimate) -> command stamped t_k, applied over [t_k, t_{k+1});
4. every vessel is integrated to t_{k+1} (RK4 with sub-steps) under that command and the true
   disturbance, which is applied as the first-order hold (linear interpolation) of the
   disturbance samples at t_k and t_{k+1} -- exactly what a simulator node can do from the
   injector's stamped samples. At 100 Hz the hold differs from the continuous profile (44) by
   at most h^2 max|d^2 tau_d/dt^2| / 8, about 2e-6 N.
"""
from __future__ import annotations

from collections.abc import Callable

import numpy as np

from vessel_formation.bag import VesselTrack
from vessel_formation.control import FormationController
from vessel_formation.dynamics import rk4_step
from vessel_formation.models import VesselModel
from vessel_formation.observers import DisturbanceObserver, make_observer
from vessel_formation.scenario import Scenario


def stamp_to_s(stamp_ns: int) -> float:
    """Simulation time [s] of an integer stamp [ns]; every node converts the same way."""
    return stamp_ns / 1e9


class VesselSimulator:
    """One vessel's state, advanced one sample interval at a time (wrapped by ``vessel_sim``)."""

    def __init__(self, model: VesselModel, eta0: np.ndarray, nu0: np.ndarray,
                 substeps: int) -> None:
        self.model = model
        self.eta = np.array(eta0, dtype=float)
        self.nu = np.array(nu0, dtype=float)
        self.substeps = substeps

    def advance(self, t0_s: float, h_s: float, tau: np.ndarray, tau_d0: np.ndarray,
                tau_d1: np.ndarray) -> None:
        """Integrate over [t0, t0 + h] with tau held and tau_d linear from tau_d0 to tau_d1."""
        d0 = np.asarray(tau_d0, dtype=float)
        slope = (np.asarray(tau_d1, dtype=float) - d0) / h_s

        def tau_d(t: float) -> np.ndarray:
            return d0 + (t - t0_s) * slope

        self.eta, self.nu = rk4_step(self.model, self.eta, self.nu, t0_s, h_s, tau, tau_d,
                                     self.substeps)


def make_controllers(scenario: Scenario) -> dict[str, FormationController]:
    """One formation controller per vessel, wired by the scenario's graph."""
    return {v: FormationController(v, scenario.graph, scenario.offsets, scenario.controller,
                                   scenario.reference) for v in scenario.vessels}


def make_observers(scenario: Scenario) -> dict[str, DisturbanceObserver]:
    """One observer per vessel, as the scenario (and its overrides) select."""
    return {v: make_observer(s.observer, s.model, s.gains,
                             lag_compensation=scenario.lag_compensation)
            for v, s in scenario.vessels.items()}


def run_scenario(scenario: Scenario, *,
                 progress: Callable[[int, int], None] | None = None) -> dict[str, VesselTrack]:
    """Run the whole scenario in this process; returns every vessel's recorded series."""
    names = list(scenario.vessels)
    n = scenario.n_steps
    period_ns = scenario.period_ns
    h = period_ns / 1e9
    stamps = np.arange(n + 1, dtype=np.int64) * period_ns
    sims = {v: VesselSimulator(s.model, s.eta0, s.nu0, scenario.substeps)
            for v, s in scenario.vessels.items()}
    observers = make_observers(scenario)
    controllers = make_controllers(scenario)
    neighbours = {v: list(controllers[v].neighbour_weights) for v in names}
    rec = {v: {key: np.zeros((n + 1, 3)) for key in ('eta', 'nu', 'tau', 'tau_d', 'tau_hat')}
           for v in names}
    applied = {v: np.zeros(3) for v in names}
    tau_d_now = {v: scenario.vessels[v].disturbance(0.0) for v in names}
    feedforward = scenario.controller.feedforward
    step_every = max(1, n // 100)
    for k in range(n + 1):
        t = stamp_to_s(int(stamps[k]))
        state = {v: (sims[v].eta, sims[v].nu) for v in names}
        for v in names:
            est = observers[v].update(t, sims[v].nu, applied[v])
            cmd = controllers[v].update(t, *state[v], {j: state[j] for j in neighbours[v]},
                                        est if feedforward else None)
            r = rec[v]
            r['eta'][k], r['nu'][k], r['tau'][k] = state[v][0], state[v][1], cmd
            r['tau_d'][k], r['tau_hat'][k] = tau_d_now[v], est
            applied[v] = cmd
        if k == n:
            break
        t_next = stamp_to_s(int(stamps[k + 1]))
        for v in names:
            tau_d_next = scenario.vessels[v].disturbance(t_next)
            sims[v].advance(t, h, applied[v], tau_d_now[v], tau_d_next)
            tau_d_now[v] = tau_d_next
        if progress is not None and (k % step_every == 0):
            progress(k, n)
    if progress is not None:
        progress(n, n)
    return {v: VesselTrack(stamp_ns=stamps.copy(), **rec[v]) for v in names}
