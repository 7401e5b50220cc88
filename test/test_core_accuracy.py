"""The simulator's float RK4 against a 64-sub-step reference over 60 s (docs/performance.md,
"A leaner core"): the state error stays within the documented tolerance."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from vessel_formation.lockstep import VesselSimulator, stamp_to_s
from vessel_formation.scenario import load_scenario
from vessel_formation.simulation import run_scenario

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / 'config' / 'paper_formation.yaml'
REFERENCE_SUBSTEPS = 64
#: documented tolerance after 60 s against the 64-sub-step reference (measured with the
#: paper scenario's 4 sub-steps: 1e-11 m and 1e-13 m/s; with 1 sub-step 2e-10 m, 3e-11 m/s)
ETA_TOL = 1e-9          # [m, m, rad]
NU_TOL = 1e-10          # [m/s, m/s, rad/s]


@pytest.fixture(scope='module')
def closed_loop() -> tuple:
    scenario = load_scenario(PAPER).with_overrides(duration_s=60.0)
    return scenario, run_scenario(scenario)


@pytest.mark.parametrize('vessel', ('vessel_1', 'vessel_2', 'vessel_3'))
def test_state_within_tolerance_of_64_substep_reference_over_60_s(closed_loop, vessel) -> None:
    """The closed-loop run's own inputs (tau held, tau_d linear) replayed open-loop through
    the scenario's sub-steps and through 64: the recorded states are the first run's, bit for
    bit, and within the tolerance of the reference at every step."""
    scenario, tracks = closed_loop
    spec, track = scenario.vessels[vessel], tracks[vessel]
    sims = [VesselSimulator(spec.model, spec.eta0, spec.nu0, n)
            for n in (scenario.substeps, REFERENCE_SUBSTEPS)]
    worst_eta = worst_nu = 0.0
    for k in range(scenario.n_steps):
        t0 = stamp_to_s(int(track.stamp_ns[k]))
        h = stamp_to_s(int(track.stamp_ns[k + 1])) - t0
        for sim in sims:
            sim.advance(t0, h, track.tau[k], track.tau_d[k], track.tau_d[k + 1])
        ours, ref = sims
        assert np.array_equal(ours.nu, track.nu[k + 1])
        worst_eta = max(worst_eta, float(np.abs(ours.eta - ref.eta).max()))
        worst_nu = max(worst_nu, float(np.abs(ours.nu - ref.nu).max()))
    assert worst_eta <= ETA_TOL and worst_nu <= NU_TOL, (worst_eta, worst_nu)
    assert worst_eta > 0.0            # the two really integrate differently
