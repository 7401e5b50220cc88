"""Tests of vessel_formation.control: the formation PID, its gains and the line reference."""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from vessel_formation.control import (
    FormationController,
    LineReference,
    PidGains,
    pid_gains_from_config,
    reference_from_config,
)
from vessel_formation.dynamics import J
from vessel_formation.errors import ConfigError
from vessel_formation.graph import graph_from_config

VESSELS = ('vessel_1', 'vessel_2', 'vessel_3')
OFFSETS = {'vessel_1': np.array([0.0, 0.0, 0.0]),
           'vessel_2': np.array([-25.0, -22.6, 0.0]),
           'vessel_3': np.array([25.0, -22.6, 0.0])}
GAINS_CFG = {'kp': [15.0, 15.0, 5.0], 'ki': [1.0, 1.0, 0.5], 'kd': [30.0, 30.0, 6.0],
             'tau_max': [50.0, 50.0, 20.0]}


def make_graph(w2=None, w3=None):
    return graph_from_config({'leader': 'vessel_1', 'neighbours': {
        'vessel_2': w2 or {'vessel_1': 1.0, 'vessel_3': 1.0},
        'vessel_3': w3 or {'vessel_1': 1.0, 'vessel_2': 1.0}}}, VESSELS)


def gains(**overrides) -> PidGains:
    return pid_gains_from_config({**GAINS_CFG, **overrides})


def reference(course_rad=math.pi / 2, speed=0.2, start=(75.0, 72.0)) -> LineReference:
    return LineReference(start=start, course_rad=course_rad, speed_m_s=speed)


def controller(vessel='vessel_1', graph=None, pid=None, ref=None) -> FormationController:
    return FormationController(vessel, graph or make_graph(), OFFSETS, pid or gains(),
                               ref or reference())


def random_state(rng):
    eta = np.array([*rng.uniform(-100.0, 100.0, 2), rng.uniform(-math.pi, math.pi)])
    nu = np.array([*rng.normal(0.0, 0.5, 2), rng.normal(0.0, 0.1)])
    return eta, nu


def no_limit(**kw) -> PidGains:
    return gains(tau_max=[1e12, 1e12, 1e12], **kw)


# --------------------------------------------------------------------- config objects

def test_pid_gains_from_config_reads_vectors() -> None:
    g = pid_gains_from_config({**GAINS_CFG, 'feedforward': True})
    np.testing.assert_array_equal(g.kp, [15.0, 15.0, 5.0])
    np.testing.assert_array_equal(g.tau_max, [50.0, 50.0, 20.0])
    assert g.feedforward is True
    assert gains().feedforward is False
    assert pid_gains_from_config(g.to_config()).to_config() == g.to_config()
    with pytest.raises(ValueError):
        g.kp[0] = 1.0   # read-only


@pytest.mark.parametrize('change, field', [
    ({'kp': [15.0, -1.0, 5.0]}, 'controller.kp[1]'),
    ({'ki': [-0.1, 1.0, 0.5]}, 'controller.ki[0]'),
    ({'kd': [30.0, 30.0, -6.0]}, 'controller.kd[2]'),
    ({'tau_max': [50.0, 0.0, 20.0]}, 'controller.tau_max[1]'),
    ({'kp': [15.0, 15.0]}, 'controller.kp'),
    ({'kp': [15.0, math.inf, 5.0]}, 'controller.kp[1]'),
    ({'feedforward': 'yes'}, 'controller.feedforward'),
    ({'kpp': [1.0, 1.0, 1.0]}, 'controller.kpp'),
])
def test_bad_pid_gains_name_the_field(change, field) -> None:
    with pytest.raises(ConfigError) as info:
        pid_gains_from_config({**GAINS_CFG, **change})
    assert info.value.field == field


def test_missing_pid_gain_named() -> None:
    cfg = dict(GAINS_CFG)
    del cfg['ki']
    with pytest.raises(ConfigError) as info:
        pid_gains_from_config(cfg)
    assert info.value.field == 'controller.ki'


def test_line_reference_moves_along_course() -> None:
    ref = reference_from_config({'type': 'line', 'start': [75.0, 72.0], 'course_deg': 90.0,
                                 'speed_m_s': 0.2})
    eta, rate = ref.at(10.0)
    np.testing.assert_allclose(eta, [75.0, 74.0, math.pi / 2], atol=1e-12)
    np.testing.assert_allclose(rate, [0.0, 0.2, 0.0], atol=1e-15)
    assert ref.to_config()['course_deg'] == pytest.approx(90.0, abs=1e-12)
    with pytest.raises(ConfigError) as info:
        reference_from_config({'type': 'circle', 'start': [0, 0], 'course_deg': 0,
                               'speed_m_s': 0.1})
    assert info.value.field == 'reference.type'
    with pytest.raises(ConfigError) as info:
        reference_from_config({'type': 'line', 'start': [0, 0], 'course_deg': 0,
                               'speed_m_s': -0.1})
    assert info.value.field == 'reference.speed_m_s'


def test_unknown_vessel_rejected() -> None:
    with pytest.raises(ConfigError) as info:
        controller('vessel_9')
    assert info.value.field == 'vessel' and info.value.value == 'vessel_9'


# --------------------------------------------------------------------------- errors

def test_leader_error_is_pose_minus_reference() -> None:
    ref = reference()
    c = controller('vessel_1', ref=ref)
    eta, nu = np.array([76.0, 70.5, 1.4]), np.array([0.3, -0.1, 0.02])
    e, e_dot = c.error(5.0, eta, nu, {})
    eta_ref, rate_ref = ref.at(5.0)
    np.testing.assert_allclose(e, eta - eta_ref, atol=1e-12)
    np.testing.assert_allclose(e_dot, J(eta[2]) @ nu - rate_ref, atol=1e-12)


def test_error_normalised_by_in_degree() -> None:
    """e_2 = (1 (p2 - d2 - (p1 - d1)) + 3 (p2 - d2 - (p3 - d3))) / (1 + 3), rates alike."""
    graph = make_graph(w2={'vessel_1': 1.0, 'vessel_3': 3.0})
    c = controller('vessel_2', graph=graph)
    rng = np.random.default_rng(4)
    (eta1, nu1), (eta2, nu2), (eta3, nu3) = (random_state(rng) for _ in range(3))
    for eta in (eta1, eta2, eta3):
        eta[2] = 0.1 * eta[2]   # keep heading differences inside (-pi, pi): no wrap here
    e, e_dot = c.error(1.0, eta2, nu2, {'vessel_1': (eta1, nu1), 'vessel_3': (eta3, nu3)})
    own = eta2 - OFFSETS['vessel_2']
    expected = (1.0 * (own - (eta1 - OFFSETS['vessel_1']))
                + 3.0 * (own - (eta3 - OFFSETS['vessel_3']))) / 4.0
    np.testing.assert_allclose(e, expected, atol=1e-12)
    r2, r1, r3 = J(eta2[2]) @ nu2, J(eta1[2]) @ nu1, J(eta3[2]) @ nu3
    np.testing.assert_allclose(e_dot, (1.0 * (r2 - r1) + 3.0 * (r2 - r3)) / 4.0, atol=1e-12)
    # scaling every weight leaves the normalised error (and so the gains' meaning) unchanged
    c10 = controller('vessel_2', graph=make_graph(w2={'vessel_1': 10.0, 'vessel_3': 30.0}))
    e10, _ = c10.error(1.0, eta2, nu2, {'vessel_1': (eta1, nu1), 'vessel_3': (eta3, nu3)})
    np.testing.assert_allclose(e10, e, atol=1e-12)
    # a vessel sitting exactly in its slot relative to both neighbours has zero error
    on_slot = eta1 + OFFSETS['vessel_2'] - OFFSETS['vessel_1']
    eta3_slot = eta1 + OFFSETS['vessel_3'] - OFFSETS['vessel_1']
    e0, _ = c.error(1.0, on_slot, nu1, {'vessel_1': (eta1, nu1), 'vessel_3': (eta3_slot, nu1)})
    np.testing.assert_allclose(e0, np.zeros(3), atol=1e-12)


def test_heading_error_wraps() -> None:
    c = controller('vessel_1', ref=reference(course_rad=-math.pi + 0.01, speed=0.0))
    eta = np.array([75.0, 72.0, math.pi - 0.01])
    e, _ = c.error(0.0, eta, np.zeros(3), {})
    assert e[2] == pytest.approx(-0.02, abs=1e-12)
    tau = c.update(0.0, eta, np.zeros(3), {})
    assert abs(tau[2]) == pytest.approx(5.0 * 0.02, rel=1e-9)   # Kp_psi * 0.02, not 2 pi
    # between neighbours as well
    f = controller('vessel_2')
    leader = (np.array([0.0, 0.0, -math.pi + 0.01]), np.zeros(3))
    own = np.array([-25.0, -22.6, math.pi - 0.01])
    e, _ = f.error(0.0, own, np.zeros(3), {'vessel_1': leader,
                                          'vessel_3': (np.array([25.0, -22.6, math.pi - 0.01]),
                                                       np.zeros(3))})
    assert e[2] == pytest.approx(-0.01, abs=1e-12)   # (-0.02 + 0) / 2


# -------------------------------------------------------------------------- command law

def test_command_is_pid_rotated_into_body_frame() -> None:
    pid = no_limit()
    c = controller('vessel_1', pid=pid)
    rng = np.random.default_rng(8)
    eta0, nu0 = random_state(rng)
    eta0[:2] += [75.0, 72.0]
    e0, ed0 = c.error(0.0, eta0, nu0, {})
    tau0 = c.update(0.0, eta0, nu0, {})
    np.testing.assert_allclose(tau0, J(eta0[2]).T @ (-pid.kp * e0 - pid.kd * ed0), rtol=1e-12)
    eta1, nu1 = eta0 + [0.1, -0.2, 0.05], nu0 + 0.01
    e1, ed1 = c.error(0.1, eta1, nu1, {})
    tau1 = c.update(0.1, eta1, nu1, {})
    integral = 0.1 * e1
    np.testing.assert_allclose(c.integral, integral, rtol=1e-12)
    np.testing.assert_allclose(
        tau1, J(eta1[2]).T @ (-pid.kp * e1 - pid.ki * integral - pid.kd * ed1), rtol=1e-12)
    np.testing.assert_array_equal(c.command, tau1)


def test_dt_zero_returns_previous_command() -> None:
    c = controller()
    eta, nu = np.array([80.0, 70.0, 1.0]), np.array([0.1, 0.0, 0.0])
    c.update(0.0, eta, nu, {})
    first = c.update(0.1, eta, nu, {})
    integral = c.integral
    again = c.update(0.1, eta + 5.0, nu - 1.0, {})
    np.testing.assert_array_equal(again, first)
    np.testing.assert_array_equal(c.integral, integral)


BAD_UPDATES = {
    'older_stamp': lambda t, eta, nu, nb: (t - 0.2, eta, nu, nb, None),
    'nan_stamp': lambda t, eta, nu, nb: (math.nan, eta, nu, nb, None),
    'nan_eta': lambda t, eta, nu, nb: (t, eta * math.nan, nu, nb, None),
    'inf_nu': lambda t, eta, nu, nb: (t, eta, nu + math.inf, nb, None),
    'nan_neighbour': lambda t, eta, nu, nb: (t, eta, nu, {**nb, 'vessel_1': (
        nb['vessel_1'][0], nb['vessel_1'][1] * math.nan)}, None),
    'nan_estimate': lambda t, eta, nu, nb: (t, eta, nu, nb, np.array([0.0, math.nan, 0.0])),
    'missing_neighbour': lambda t, eta, nu, nb: (t, eta, nu, {'vessel_1': nb['vessel_1']},
                                                 None),
}


@pytest.mark.parametrize('bad', BAD_UPDATES)
def test_bad_update_raises_without_corrupting_state(bad) -> None:
    pid = gains(feedforward=True)
    c, twin = controller('vessel_2', pid=pid), controller('vessel_2', pid=pid)
    rng = np.random.default_rng(12)
    series = []
    for k in range(6):
        eta, nu = random_state(rng)
        nb = {'vessel_1': random_state(rng), 'vessel_3': random_state(rng)}
        series.append((0.1 * k, eta, nu, nb, rng.normal(0.0, 1.0, 3)))
    for t, eta, nu, nb, est in series[:3]:
        c.update(t, eta, nu, nb, est)
        twin.update(t, eta, nu, nb, est)
    before, integral = c.command, c.integral
    t, eta, nu, nb, _ = series[3]
    with pytest.raises(ValueError):
        c.update(*BAD_UPDATES[bad](t, eta, nu, nb))
    np.testing.assert_array_equal(c.command, before)
    np.testing.assert_array_equal(c.integral, integral)
    for args in series[3:]:
        np.testing.assert_array_equal(c.update(*args), twin.update(*args))
    np.testing.assert_array_equal(c.integral, twin.integral)


def test_output_saturation_respected() -> None:
    pid = gains()
    c, free = controller('vessel_2', pid=pid), controller('vessel_2', pid=no_limit())
    rng = np.random.default_rng(99)
    clipped_axes = 0
    for _ in range(200):
        eta, nu = random_state(rng)
        nb = {'vessel_1': random_state(rng), 'vessel_3': random_state(rng)}
        c.reset()
        free.reset()
        tau = c.update(0.0, eta, nu, nb)
        unsat = free.update(0.0, eta, nu, nb)   # first sample: no integral in either
        assert np.all(np.abs(tau) <= pid.tau_max)
        np.testing.assert_array_equal(tau, np.clip(unsat, -pid.tau_max, pid.tau_max))
        clipped_axes += int(np.sum(np.abs(unsat) > pid.tau_max))
    assert clipped_axes > 50   # the random poses do exercise the limits


def test_anti_windup_keeps_integral_bounded_and_leaves_saturation_promptly() -> None:
    """The leader sits 2 m east of a still reference for 200 s: P alone (-30 N) is inside
    the 50 N limit, P + I would saturate. Then the error reverses to -0.5 m."""
    ref = reference(course_rad=0.0, speed=0.0, start=(0.0, 0.0))
    c = controller('vessel_1', pid=gains(), ref=ref)
    naive = controller('vessel_1', pid=no_limit(), ref=ref)
    tau_max = 50.0
    dt, t = 0.1, 0.0
    far = np.array([2.0, 0.0, 0.0])
    for k in range(2000):
        t = k * dt
        tau = c.update(t, far, np.zeros(3), {})
        big = naive.update(t, far, np.zeros(3), {})
    assert tau[0] == -tau_max                         # held in saturation
    # conditional integration stops where Kp e + Ki I reaches the limit (I = 20 m s)
    assert c.integral[0] == pytest.approx(20.0, abs=0.25)
    assert naive.integral[0] == pytest.approx(2.0 * t, rel=1e-9)   # ~400 m s and growing
    assert np.clip(big[0], -tau_max, tau_max) == -tau_max
    back = np.array([-0.5, 0.0, 0.0])
    steps_to_leave = {}
    for name, ctl in (('anti_windup', c), ('naive', naive)):
        for j in range(1, 3001):
            out = np.clip(ctl.update(t + j * dt, back, np.zeros(3), {}), -tau_max, tau_max)
            if abs(out[0]) < tau_max:
                steps_to_leave[name] = j
                break
    assert steps_to_leave['anti_windup'] == 1            # the very next command
    assert steps_to_leave.get('naive', math.inf) > 1000  # a wound-up integral: > 100 s


@pytest.mark.parametrize('ki', (0.0, 1.0))
def test_reference_step_produces_no_derivative_kick(ki) -> None:
    """Stepping the leader's reference by 1 m changes the next command by the P term only
    (plus Ki dt times the step for the integral's new rectangle); the D term uses the
    measured rates, so a huge Kd gives no kick."""
    pid = gains(ki=[ki, ki, ki], kd=[1e4, 1e4, 1e4], tau_max=[1e12, 1e12, 1e12])
    ref = reference(course_rad=0.3, speed=0.2, start=(0.0, 0.0))
    stepped = replace(ref, start=(1.0, 0.0))
    a, b = controller('vessel_1', pid=pid, ref=ref), controller('vessel_1', pid=pid, ref=ref)
    eta, nu = np.array([0.5, -0.3, 0.4]), np.array([0.2, 0.05, 0.01])
    dt = 0.1
    for k in range(5):
        a.update(k * dt, eta + 0.01 * k, nu, {})
        b.update(k * dt, eta + 0.01 * k, nu, {})
    b.reference = stepped
    t = 5 * dt
    ta, tb = a.update(t, eta + 0.05, nu, {}), b.update(t, eta + 0.05, nu, {})
    step_e = np.array([-1.0, 0.0, 0.0])      # the reference moved +1 m in x
    expected = J(eta[2] + 0.05).T @ (-(pid.kp + ki * dt) * step_e)
    np.testing.assert_allclose(tb - ta, expected, rtol=1e-9, atol=1e-9)
    assert np.max(np.abs(tb - ta)) < 20.0    # a derivative kick would be Kd / dt = 1e5 N


def test_feedforward_subtracts_estimate_exactly() -> None:
    rng = np.random.default_rng(21)
    ff = controller('vessel_2', pid=no_limit(feedforward=True))
    plain = controller('vessel_2', pid=no_limit())
    ignored = controller('vessel_2', pid=no_limit())
    for k in range(20):
        eta, nu = random_state(rng)
        nb = {'vessel_1': random_state(rng), 'vessel_3': random_state(rng)}
        tau_hat = rng.normal(0.0, 2.0, 3)
        t = 0.1 * k
        np.testing.assert_array_equal(ff.update(t, eta, nu, nb, tau_hat),
                                      plain.update(t, eta, nu, nb) - tau_hat)
        # without feed-forward the estimate is ignored
        np.testing.assert_array_equal(ignored.update(t, eta, nu, nb, tau_hat), plain.command)


def test_feedforward_result_is_still_saturated() -> None:
    c = controller('vessel_1', pid=gains(feedforward=True), ref=reference(speed=0.0))
    eta = np.array([75.0, 72.0, math.pi / 2])
    tau = c.update(0.0, eta, np.zeros(3), {}, np.array([100.0, -100.0, 100.0]))
    np.testing.assert_array_equal(tau, [-50.0, 50.0, -20.0])
