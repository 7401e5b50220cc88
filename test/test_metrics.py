"""Tests of vessel_formation.metrics on hand-computed series."""
from __future__ import annotations

import math

import numpy as np
import pytest

from vessel_formation.metrics import (
    estimation_metrics,
    formation_errors,
    formation_metrics,
    rms,
    rms_over,
    settling_time,
)

T5 = np.array([0.0, 1.0, 2.0, 3.0, 4.0])


def test_settling_time_is_stamp_of_last_sample_above_tol() -> None:
    assert settling_time(T5, np.array([5.0, 2.0, 0.5, 2e-3, 1e-4]), 1e-3) == 3.0
    # a late excursion above tol counts: the error must *stay* below
    assert settling_time(T5, np.array([5.0, 1e-4, 1e-4, 2e-3, 1e-4]), 1e-3) == 3.0
    # exactly at tol is within
    assert settling_time(T5, np.array([5.0, 1e-3, 1e-3, 1e-3, 1e-3]), 1e-3) == 0.0


def test_settling_time_never_settled_and_always_within() -> None:
    assert settling_time(T5, np.array([5.0, 2.0, 0.5, 1e-4, 2e-3]), 1e-3) is None
    assert settling_time(T5, np.full(5, 1e-4), 1e-3) == 0.0
    assert settling_time(np.array([7.0]), np.array([1.0]), 0.5) is None


def test_settling_time_rejects_mismatched_series() -> None:
    with pytest.raises(ValueError):
        settling_time(T5, np.ones(4), 1e-3)
    with pytest.raises(ValueError):
        settling_time(np.array([]), np.array([]), 1e-3)


def test_rms_and_rms_over() -> None:
    assert rms(np.array([3.0, 4.0])) == pytest.approx(math.sqrt(12.5), rel=1e-15)
    assert math.isnan(rms(np.array([])))
    assert rms_over([3.0, 4.0]) == pytest.approx(math.sqrt(12.5), rel=1e-15)
    assert rms_over([6.5, 6.8, 0.0]) == pytest.approx(math.sqrt((6.5**2 + 6.8**2) / 3))
    assert rms_over([1.0, None, 2.0]) is None


def test_estimation_metrics_on_hand_computed_series() -> None:
    """Errors along x only, so ||e_k|| is the x error: [5, 2, 0.5, 2e-3, 1e-4]."""
    e = np.array([5.0, 2.0, 0.5, 2e-3, 1e-4])
    tau_d = np.column_stack([np.ones(5), -np.ones(5), 0.5 * np.ones(5)])
    tau_hat = tau_d + np.column_stack([e, np.zeros(5), np.zeros(5)])
    m = estimation_metrics(T5, tau_hat, tau_d, tol=1e-3, ss_start_s=3.0)
    assert m.t_s == 3.0
    r_all = math.sqrt((25.0 + 4.0 + 0.25 + 4e-6 + 1e-8) / 5)
    assert m.rms_all == pytest.approx(r_all, rel=1e-14)
    # rms_ss uses t >= ss_start_s: samples at t = 3 and t = 4
    assert m.rms_ss == pytest.approx(math.sqrt((4e-6 + 1e-8) / 2), rel=1e-14)
    assert m.max_ss == pytest.approx(2e-3, rel=1e-12)
    # the paper's ||t_s||: after which ||e|| <= ||e||_R (= 2.41): the last sample above is t=0
    assert m.t_s_paper == 0.0
    assert (m.tol, m.ss_start_s) == (1e-3, 3.0)
    assert m.to_dict()['t_s'] == 3.0
    # the window boundary is inclusive: ss_start_s = 2.5 and 3.0 agree, 2.0 takes t = 2 in
    assert estimation_metrics(T5, tau_hat, tau_d, ss_start_s=2.5).rms_ss == m.rms_ss
    assert estimation_metrics(T5, tau_hat, tau_d, ss_start_s=2.0).max_ss == 0.5


def test_estimation_metrics_uses_euclidean_norm_over_axes() -> None:
    tau_hat = np.array([[3.0, 4.0, 0.0], [0.0, 0.0, 0.0]])
    m = estimation_metrics(np.array([0.0, 1.0]), tau_hat, np.zeros((2, 3)), tol=1.0,
                           ss_start_s=0.0)
    assert m.max_ss == 5.0 and m.t_s == 0.0
    assert m.rms_all == pytest.approx(math.sqrt(12.5))


def test_estimation_metrics_run_shorter_than_steady_state_window() -> None:
    m = estimation_metrics(T5, np.zeros((5, 3)), np.zeros((5, 3)), ss_start_s=10.0)
    assert m.rms_ss is None and m.max_ss is None
    assert m.t_s == 0.0 and m.rms_all == 0.0


def test_formation_errors_relative_to_leader_slot() -> None:
    offsets = {'l': np.array([0.0, 0.0, 0.0]), 'a': np.array([-25.0, -10.0, 0.0]),
               'b': np.array([25.0, -10.0, 0.0])}
    leader = np.array([[0.0, 0.0, 0.3], [1.0, 2.0, 0.3]])
    eta = {'l': leader,
           'a': leader + [-25.0, -10.0, 1.0] + np.array([[3.0, 4.0, 0.0], [0.0, 0.0, 0.0]]),
           'b': leader + [25.0, -10.0, -2.0]}      # exact slot; heading does not count
    errs = formation_errors(eta, offsets, 'l')
    assert set(errs) == {'a', 'b'}
    np.testing.assert_allclose(errs['a'], [5.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(errs['b'], [0.0, 0.0], atol=1e-12)


def test_formation_metrics_summary() -> None:
    t = np.array([0.0, 5.0, 10.0, 15.0])
    offsets = {'l': np.zeros(3), 'a': np.array([0.0, -5.0, 0.0])}
    leader = np.zeros((4, 3))
    a = leader + [0.0, -5.0, 0.0] + np.array([[10.0, 0.0, 0.0], [1.0, 0.0, 0.0],
                                             [0.3, 0.0, 0.0], [0.0, 0.4, 0.0]])
    m = formation_metrics(t, {'l': leader, 'a': a}, offsets, 'l', ss_start_s=10.0)
    assert m['leader'] == 'l' and m['ss_start_s'] == 10.0
    va = m['vessels']['a']
    assert va['rms_ss_m'] == pytest.approx(math.sqrt((0.09 + 0.16) / 2), rel=1e-12)
    assert va['max_ss_m'] == pytest.approx(0.4, rel=1e-12)
    assert va['final_m'] == pytest.approx(0.4, rel=1e-12)
    assert m['rms_ss_m_worst'] == va['rms_ss_m']
    two = formation_metrics(t, {'l': leader, 'a': a, 'b': leader + [0.0, -5.0, 0.0]},
                            {**offsets, 'b': offsets['a']}, 'l', ss_start_s=10.0)
    assert two['vessels']['b']['rms_ss_m'] == 0.0
    assert two['rms_ss_m_worst'] == va['rms_ss_m']     # the worse follower
    empty = formation_metrics(t, {'l': leader, 'a': a}, offsets, 'l', ss_start_s=99.0)
    assert empty['vessels']['a']['rms_ss_m'] is None
    assert empty['vessels']['a']['max_ss_m'] is None
    assert empty['rms_ss_m_worst'] is None
    assert empty['vessels']['a']['final_m'] == pytest.approx(0.4, rel=1e-12)


def test_nan_errors_do_not_count_as_settled() -> None:
    """The contract (settling_time's docstring): NaN counts as not settled, so a series that
    ends in NaN never settled (None, no exception), and a NaN sample marks a stamp like any
    value above tol."""
    err = np.array([5.0, math.nan, math.nan, math.nan, math.nan])
    assert settling_time(T5, err, 1e-3) is None
    assert settling_time(T5, np.array([5.0, math.nan, 1e-4, 1e-4, 1e-4]), 1e-3) == 1.0
    assert settling_time(T5, np.array([1e-4, 1e-4, 1e-4, math.nan, 1e-4]), 1e-3) == 3.0
