"""Tests of vessel_formation.simulation.run_scenario on a short (2 s) run of the paper scenario.

The recorded series must be self-consistent: each vessel re-simulated alone from its recorded
commands and disturbance samples gives the recorded odometry, each observer re-run offline over
the recorded nu and tau gives the recorded estimates, and two runs are bit-identical.
"""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from vessel_formation.control import FormationController
from vessel_formation.dynamics import seen_eta
from vessel_formation.observers import make_observer
from vessel_formation.scenario import load_scenario
from vessel_formation.simulation import VesselSimulator, run_scenario, stamp_to_s

ROOT = Path(__file__).resolve().parents[1]
PAPER_FILE = ROOT / 'config' / 'paper_formation.yaml'
DURATION_S = 2.0
FIELDS = ('eta', 'nu', 'tau', 'tau_d', 'tau_hat')


@pytest.fixture(scope='module')
def scenario():
    return load_scenario(PAPER_FILE).with_overrides(duration_s=DURATION_S)


@pytest.fixture(scope='module')
def tracks(scenario):
    return run_scenario(scenario)


def test_shapes_and_stamps(scenario, tracks) -> None:
    n = scenario.n_steps
    assert n == 200
    assert set(tracks) == set(scenario.vessels)
    for track in tracks.values():
        assert track.stamp_ns.dtype == np.int64
        np.testing.assert_array_equal(track.stamp_ns,
                                      np.arange(n + 1, dtype=np.int64) * 10_000_000)
        for f in FIELDS:
            arr = getattr(track, f)
            assert arr.shape == (n + 1, 3), f
            assert np.all(np.isfinite(arr)), f


def test_initial_state_and_first_estimate(scenario, tracks) -> None:
    for name, spec in scenario.vessels.items():
        track = tracks[name]
        np.testing.assert_array_equal(track.eta[0], spec.eta0)
        np.testing.assert_array_equal(track.nu[0], spec.nu0)
        np.testing.assert_array_equal(track.tau_hat[0], np.zeros(3))   # chi(0) = nu(0)
        assert np.any(track.tau_hat[1] != 0.0)


def test_recorded_disturbance_is_the_profile_at_each_stamp(scenario, tracks) -> None:
    for name, spec in scenario.vessels.items():
        track = tracks[name]
        for k in range(0, scenario.n_steps + 1, 20):
            np.testing.assert_array_equal(track.tau_d[k],
                                          spec.disturbance(stamp_to_s(int(track.stamp_ns[k]))))


def test_commands_respect_saturation(scenario, tracks) -> None:
    tau_max = scenario.controller.tau_max
    for track in tracks.values():
        assert np.all(np.abs(track.tau) <= tau_max)


@pytest.mark.parametrize('vessel', ('vessel_1', 'vessel_2', 'vessel_3'))
def test_recorded_tau_is_the_command_applied_over_the_next_interval(scenario, tracks,
                                                                   vessel) -> None:
    """Re-simulate the vessel alone: tau[k] held over [t_k, t_k+1), tau_d linear between the
    recorded samples at t_k and t_k+1; the odometry must be reproduced to 1e-12."""
    spec, track = scenario.vessels[vessel], tracks[vessel]
    sim = VesselSimulator(spec.model, spec.eta0, spec.nu0, scenario.substeps)
    for k in range(scenario.n_steps):
        t0 = stamp_to_s(int(track.stamp_ns[k]))
        t1 = stamp_to_s(int(track.stamp_ns[k + 1]))
        sim.advance(t0, t1 - t0, track.tau[k], track.tau_d[k], track.tau_d[k + 1])
        np.testing.assert_allclose(sim.eta, track.eta[k + 1], rtol=0, atol=1e-12)
        np.testing.assert_allclose(sim.nu, track.nu[k + 1], rtol=0, atol=1e-12)
    # the alternative reading (tau[k] applied over the interval *ending* at t_k) is not it
    shifted = VesselSimulator(spec.model, spec.eta0, spec.nu0, scenario.substeps)
    for k in range(scenario.n_steps):
        shifted.advance(k * 0.01, 0.01, track.tau[k + 1], track.tau_d[k], track.tau_d[k + 1])
    assert np.max(np.abs(shifted.nu - track.nu[-1])) > 1e-6


@pytest.mark.parametrize('vessel', ('vessel_1', 'vessel_2', 'vessel_3'))
def test_recorded_commands_reproduced_by_offline_controller(scenario, tracks, vessel) -> None:
    """The command at t_k follows from the odometry at t_k (as a consumer decodes it)."""
    ctl = FormationController(vessel, scenario.graph, scenario.offsets, scenario.controller,
                              scenario.reference)
    neighbours = list(ctl.neighbour_weights)
    track = tracks[vessel]
    for k in range(scenario.n_steps + 1):
        t = stamp_to_s(int(track.stamp_ns[k]))
        nb = {j: (seen_eta(tracks[j].eta[k]), tracks[j].nu[k]) for j in neighbours}
        cmd = ctl.update(t, seen_eta(track.eta[k]), track.nu[k], nb)
        np.testing.assert_allclose(cmd, track.tau[k], rtol=0, atol=1e-12)


def _offline_estimates(scenario, track, vessel):
    """Re-run a fresh observer over the recorded nu and the command stamped t_k-1."""
    spec = scenario.vessels[vessel]
    obs = make_observer(spec.observer, spec.model, spec.gains,
                        lag_compensation=scenario.lag_compensation)
    out = []
    for k in range(len(track.stamp_ns)):
        applied = track.tau[k - 1] if k > 0 else np.zeros(3)
        out.append(obs.update(stamp_to_s(int(track.stamp_ns[k])), track.nu[k], applied))
    return np.array(out)


@pytest.mark.parametrize('vessel', ('vessel_1', 'vessel_2', 'vessel_3'))
def test_in_loop_observer_equals_offline_re_estimation(scenario, tracks, vessel) -> None:
    est = _offline_estimates(scenario, tracks[vessel], vessel)
    assert np.max(np.abs(est - tracks[vessel].tau_hat)) <= 1e-12


@pytest.mark.parametrize('method', ('nonlinear_sign', 'ftdo'))
def test_re_estimation_exact_for_other_observers(scenario, method) -> None:
    s = scenario.with_overrides(observer=method)
    tr = run_scenario(s)
    for vessel, spec in s.vessels.items():
        assert spec.observer.value == method
        est = _offline_estimates(s, tr[vessel], vessel)
        assert np.max(np.abs(est - tr[vessel].tau_hat)) <= 1e-12


def test_two_runs_are_bit_identical(scenario, tracks) -> None:
    again = run_scenario(scenario)
    for vessel, track in tracks.items():
        np.testing.assert_array_equal(again[vessel].stamp_ns, track.stamp_ns)
        for f in FIELDS:
            assert np.array_equal(getattr(again[vessel], f), getattr(track, f)), (vessel, f)


def test_estimates_converge_in_the_closed_loop(tracks) -> None:
    """Even with the controller saturated at the start, the TSMO estimate is within 1e-3 N
    of tau_d from 0.1 s on (the observer does not care what the command is)."""
    for vessel, track in tracks.items():
        e = np.linalg.norm(track.tau_hat - track.tau_d, axis=1)
        assert e[10:].max() < 1e-3, vessel


def test_progress_reports_monotone_and_finishes(scenario) -> None:
    calls = []
    run_scenario(scenario.with_overrides(duration_s=0.5), progress=lambda k, n: calls.append(
        (k, n)))
    assert calls[-1] == (50, 50)
    ks = [k for k, _ in calls]
    assert ks == sorted(ks) and ks[0] == 0


def test_core_does_not_import_rclpy() -> None:
    code = ('import sys\n'
            'import vessel_formation.simulation, vessel_formation.observers, '
            'vessel_formation.control, vessel_formation.graph, vessel_formation.metrics, '
            'vessel_formation.scenario\n'
            'assert "rclpy" not in sys.modules, "rclpy imported by the core"\n')
    result = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                            cwd=ROOT, timeout=60, env={**os.environ, 'PYTHONPATH': str(ROOT)})
    assert result.returncode == 0, result.stderr
