"""Tests of vessel_formation.observers: the paper's TSMO family and the ECDO/FTDO comparators.

The plant is a cheap stand-in for the node graph: RK4 (``rk4_step``) of a preset model under a
known open-loop command held over each sample interval and a known disturbance; the observer is
fed ``update(t_k, nu_k, mean command over (t_{k-1}, t_k])``, exactly as the observer node is.
Because the command is open loop, one plant run serves every observer (cached per setting).

Disturbances: the followers' (45) ``[1.5, -1.5, 0.5]`` on ``paper_follower`` and the leader's
(44), read from ``config/paper_formation.yaml`` with ``disturbance_from_config``, on
``cybership2``.
"""
from __future__ import annotations

import functools
import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from vessel_formation.disturbances import ConstantDisturbance, disturbance_from_config
from vessel_formation.dynamics import rk4_step
from vessel_formation.errors import ConfigError
from vessel_formation.metrics import estimation_metrics
from vessel_formation.models import preset
from vessel_formation.observers import (
    OBSERVER_NAMES,
    EcdoObserver,
    FtdoObserver,
    ObserverMethod,
    TsmoFamilyObserver,
    TsmoGains,
    make_observer,
    tsmo_settling_bound,
)

ROOT = Path(__file__).resolve().parents[1]
SCENARIO_FILE = ROOT / 'config' / 'paper_formation.yaml'

TSMO_FAMILY = ('nonlinear_sign', 'tsmo_sign', 'nonlinear', 'tsmo')
SIGN_LAWS = ('nonlinear_sign', 'tsmo_sign')
SMOOTH_LAWS = ('nonlinear', 'tsmo')
FINITE_TIME = ('tsmo_sign', 'tsmo')
RATES_HZ = (10, 20, 50, 100, 200, 1000)

PI_LEADER = 8.21     # Assumption 1 bound pi_1 [N]
PI_FOLLOWER = 2.18   # pi_2 = pi_3 [N]
FOLLOWER_TAU_D = (1.5, -1.5, 0.5)   # (45) [N, N, N m]
SETTLED_PI = 1e-9    # ||Pi|| [m/s] below which the TSMO error counts as settled


def _leader_disturbance():
    cfg = yaml.safe_load(SCENARIO_FILE.read_text(encoding='utf-8'))
    return disturbance_from_config(cfg['vessels']['vessel_1']['disturbance'],
                                   field='vessels.vessel_1.disturbance')


LEADER_D = _leader_disturbance()
FOLLOWER_D = ConstantDisturbance(FOLLOWER_TAU_D)
CASES = {'follower': ('paper_follower', FOLLOWER_D), 'leader': ('cybership2', LEADER_D)}


def command(t: float) -> np.ndarray:
    """A known open-loop body wrench [N, N, N m] that keeps the vessel moving and turning."""
    return np.array([2.0 + math.sin(0.5 * t), 0.5 * math.sin(0.3 * t), 0.2 * math.cos(0.4 * t)])


def d_rate(dist, t: float, dt: float = 1e-4) -> np.ndarray:
    """d tau_d / dt [N/s] by a central difference (exact enough for sums of slow sines)."""
    return (dist(t + dt) - dist(t - dt)) / (2.0 * dt)


@functools.cache
def plant(case: str, rate_hz: float, duration_s: float, drop_every: int = 0):
    """Simulate the plant; return (t, nu, tau_mean, tau_d) as seen by an observer.

    With ``drop_every = n`` every n-th sample is not delivered, so the next interval is twice
    as long and its wrench is the mean command over the longer interval.
    """
    model_name, dist = CASES[case]
    model = preset(model_name)
    h = 1.0 / rate_hz
    n = int(round(duration_s * rate_hz))
    eta, nu = np.zeros(3), np.zeros(3)
    ts, nus, taus = [0.0], [nu], [np.zeros(3)]
    impulse, span = np.zeros(3), 0.0
    for k in range(n):
        t = k * h
        tau = command(t)
        eta, nu = rk4_step(model, eta, nu, t, h, tau, dist)
        impulse, span = impulse + h * tau, span + h
        if drop_every and (k + 1) % drop_every == 0 and k + 1 < n:
            continue
        ts.append((k + 1) * h)
        nus.append(nu)
        taus.append(impulse / span)
        impulse, span = np.zeros(3), 0.0
    t_arr = np.array(ts)
    out = (t_arr, np.array(nus), np.array(taus), dist.sample(t_arr))
    for arr in out:
        arr.setflags(write=False)
    return out


def estimates(obs, t, nu, tau) -> np.ndarray:
    return np.array([obs.update(float(tk), nk, wk) for tk, nk, wk in zip(t, nu, tau, strict=True)])


def run(method, case, *, rate_hz=100.0, duration_s=15.0, gains=None, lag=True, drop=0):
    """Run one observer over a cached plant run; return (t, estimate, tau_d)."""
    t, nu, tau, tau_d = plant(case, rate_hz, duration_s, drop)
    obs = make_observer(method, preset(CASES[case][0]), gains, lag_compensation=lag)
    return t, estimates(obs, t, nu, tau), tau_d


def rms(x) -> float:
    x = np.asarray(x, dtype=float)
    return float(np.sqrt(np.mean(x * x)))


def err_norm(est, tau_d) -> np.ndarray:
    return np.linalg.norm(est - tau_d, axis=1)


# ------------------------------------------------------------------------------- registry

@pytest.mark.parametrize('method', OBSERVER_NAMES)
def test_make_observer_builds_every_method(method: str) -> None:
    model = preset('paper_follower')
    obs = make_observer(method, model, None)
    assert obs.method is ObserverMethod(method)
    assert make_observer(ObserverMethod(method), model).method is ObserverMethod(method)
    expected = {'ecdo': EcdoObserver, 'ftdo': FtdoObserver}.get(method, TsmoFamilyObserver)
    assert type(obs) is expected
    assert not obs.started
    np.testing.assert_array_equal(obs.estimate, np.zeros(3))


def test_partial_gain_mapping_keeps_paper_defaults() -> None:
    obs = make_observer('tsmo', preset('cybership2'), {'ke2': 50.0})
    assert obs.gains == TsmoGains(ke1=275.0, ke2=50.0, ke3=0.25, p=97, q=101, eps=0.001)


# -------------------------------------------------------------------------- convergence

@pytest.mark.parametrize('method', OBSERVER_NAMES)
def test_converges_on_constant_follower_disturbance(method: str) -> None:
    t, est, tau_d = run(method, 'follower', duration_s=8.0)
    e = err_norm(est, tau_d)
    # the first estimate is zero (chi(0) = nu(0)): the whole (45) is unknown at t = 0
    assert e[0] == pytest.approx(math.hypot(*FOLLOWER_TAU_D), rel=1e-12)
    # steady state: only the trapezoidal quadrature of n(nu) in d_bar remains (~1e-5 N)
    assert e[t >= 4.0].max() < 1e-4
    # settling to 1e-3 N: a few samples for the TSMO family (gain ke2/eps = 1e5),
    # ln(2.3 / 1e-3) / k0 = 0.39 s for ECDO (k0 = 20), about 2 s for FTDO (L = 1)
    limit = {'ecdo': 0.5, 'ftdo': 3.0}.get(method, 0.1)
    over = t[e > 1e-3]
    assert over.max() <= limit


@pytest.mark.parametrize('method', TSMO_FAMILY + ('ftdo',))
def test_converges_on_leader_time_varying_disturbance(method: str) -> None:
    t, est, tau_d = run(method, 'leader', duration_s=12.0)
    e = err_norm(est, tau_d)[t >= 5.0]
    assert np.all(np.isfinite(e))
    assert e.max() < 1e-3
    if method in SIGN_LAWS + ('ftdo',):
        # sliding / super-twisting: exact up to the measurement floor
        assert rms(e) < 1e-5
    else:
        # smooth laws lag by M dPi*/dt with Pi* ~ eps tau_d / ke2 (see the ke2 tests)
        assert 2e-5 < rms(e) < 2e-4


def test_ecdo_lags_time_varying_disturbance_by_rate_over_k0() -> None:
    """ECDO's estimate is a first-order filter of tau_d: the error is ~ -tau_d_dot / k0.

    This documents the finding (ECDO misses the paper's accuracy on (44) by far), with a
    band: at 100 Hz the exact discretisation gives an effective lag h a / (1 - a) with
    a = exp(-k0 h) (= 0.903 / k0), and lag compensation takes h/2 off it.
    """
    k0, h = 20.0, 0.01
    t, est, tau_d = run('ecdo', 'leader', duration_s=15.0, gains={'k0': k0})
    mask = t >= 5.0
    rate = np.array([d_rate(LEADER_D, tk) for tk in t[mask]])
    e = (est - tau_d)[mask]
    continuous = -rate / k0
    ratio = rms(np.linalg.norm(e, axis=1)) / rms(np.linalg.norm(continuous, axis=1))
    assert 0.85 < ratio < 1.02, ratio
    a = math.exp(-k0 * h)
    discrete = -rate * (h * a / (1.0 - a))
    assert rms(np.linalg.norm(e - discrete, axis=1)) < 0.03 * rms(np.linalg.norm(e, axis=1))
    assert rms(np.linalg.norm(e, axis=1)) > 1e-2   # an order above the TSMO's 1e-3 target


# ------------------------------------------------------------------- finite-time settling

def _settle_time(obs, rate_hz: float, t_max: float, nu=None, tau=None):
    """Run on a vessel at rest; return the first stamp with ||Pi|| <= SETTLED_PI."""
    nu = np.zeros(3) if nu is None else nu
    tau = np.zeros(3) if tau is None else tau
    h = 1.0 / rate_hz
    obs.update(0.0, nu, tau)
    for k in range(1, int(t_max * rate_hz) + 2):
        obs.update(k * h, nu, tau)
        if np.linalg.norm(obs.Pi) <= SETTLED_PI:
            return k * h
    return None


PAPER = {}
TIGHT = {'ke1': 1.0, 'ke3': 500.0}       # ke3 large, ke1 small: the terminal term dominates
GAIN_SETS = {'paper': PAPER, 'paper_ke2_0': {'ke2': 0.0},
             'tight': TIGHT, 'tight_ke2_0': {**TIGHT, 'ke2': 0.0}}
PI0 = np.array([0.1, -0.05, 0.02])       # initial observer error [m/s, m/s, rad/s]


@pytest.mark.parametrize('gain_set', GAIN_SETS)
@pytest.mark.parametrize('model_name', ('cybership2', 'paper_follower'))
@pytest.mark.parametrize('method', FINITE_TIME)
def test_tsmo_settles_within_theorem_2_bound(method, model_name, gain_set) -> None:
    model = preset(model_name)
    gains = TsmoGains(**GAIN_SETS[gain_set])
    bound = tsmo_settling_bound(model.M, gains, PI0)
    obs = make_observer(method, model, gains)
    obs.set_initial_error(PI0)
    measured = _settle_time(obs, 100.0, bound)
    assert measured is not None and measured <= bound
    if gains.ke2 == 0.0:
        # without the sgn term only ke1 and ke3 act: the bound is then within a factor ~10
        # (paper ke1/ke3: 1.5-1.8 s vs 14-16 s) or 2 (tight set: 0.6-0.7 s vs 1.0-1.2 s)
        assert measured > bound / 12.0
    else:
        # ke2 = 100.25 N dominates and settles Pi in a few samples; the bound ignores ke2
        assert measured <= 0.1


@pytest.mark.parametrize('model_name', ('cybership2', 'paper_follower'))
def test_settling_bound_tightens_with_large_ke3_small_ke1(model_name) -> None:
    M = preset(model_name).M
    paper = tsmo_settling_bound(M, TsmoGains(), PI0)
    tight = tsmo_settling_bound(M, TsmoGains(**TIGHT), PI0)
    assert 13.0 < paper < 17.0           # the paper's gains: alpha close to 1, ~16 s
    assert tight < paper / 10.0
    # independent of ke2 (Theorem 2)
    assert tsmo_settling_bound(M, TsmoGains(ke2=3.0), PI0) == paper
    assert tsmo_settling_bound(M, TsmoGains(), np.zeros(3)) == 0.0
    assert tsmo_settling_bound(M, TsmoGains(ke3=0.0), PI0) == math.inf


@pytest.mark.parametrize('gain_set', ('paper_ke2_0', 'tight_ke2_0'))
def test_tsmo_follows_continuous_finite_time_solution(gain_set) -> None:
    """For diagonal M and ke2 = 0 every axis obeys m x' = -ke1 x - ke3 |x|^a sgn(x).

    With y = |x|^(1-a): y' = -(1-a)/m (ke1 y + ke3), so the axis reaches |x| = delta at
    T(delta) = m / ((1-a) ke1) ln((ke1 y0 + ke3) / (ke1 delta^(1-a) + ke3)) and exactly 0 at
    T(0), which must be within Theorem 2's bound. The implicit step at 1000 Hz follows it.
    """
    model = preset('paper_follower')
    gains = TsmoGains(**GAIN_SETS[gain_set])
    a, k1, k3 = gains.p / gains.q, gains.ke1, gains.ke3
    m = np.diag(model.M)
    y0 = np.abs(PI0) ** (1.0 - a)
    delta = 1e-9

    def T(d):
        return m / ((1.0 - a) * k1) * np.log((k1 * y0 + k3) / (k1 * d ** (1.0 - a) + k3))

    bound = tsmo_settling_bound(model.M, gains, PI0)
    assert np.all(T(0.0) <= bound)
    assert T(0.0).max() > 0.9 * bound       # the bound is nearly tight for one axis here
    rate = 1000.0
    obs = make_observer('tsmo', model, gains)
    obs.set_initial_error(PI0)
    obs.update(0.0, np.zeros(3), np.zeros(3))
    reached = np.full(3, np.nan)
    k = 0
    while np.any(np.isnan(reached)):
        k += 1
        assert k <= 2 * bound * rate
        obs.update(k / rate, np.zeros(3), np.zeros(3))
        hit = np.isnan(reached) & (np.abs(obs.Pi) <= delta)
        reached[hit] = k / rate
    # backward Euler decays at ln(1 + lambda h)/h instead of lambda = ke1/m: slower by about
    # lambda h / 2 (5.5 % on the light yaw axis, m = 2.5, with ke1 = 275); near delta the
    # terminal term's local rate ke3 h |x|^(a-1) / m is O(0.1-1) per step for ke3 = 500, which
    # costs up to ~10 samples
    rtol = 0.02 + 0.5 * (k1 / m) / rate
    err = np.abs(reached - T(delta))
    assert np.all(err <= rtol * T(delta) + 10.0 / rate), (reached, T(delta))
    assert np.all(reached >= T(delta) - 1.0 / rate)     # the implicit step never runs ahead


@pytest.mark.parametrize('method', FINITE_TIME)
def test_tsmo_settles_on_constant_disturbance(method) -> None:
    """Follower at rest, held by tau = -tau_d, so d_bar = tau_d exactly; start from Pi0."""
    model = preset('paper_follower')
    gains = TsmoGains()
    d = np.array(FOLLOWER_TAU_D)
    obs = make_observer(method, model, gains)
    obs.set_initial_error(PI0)
    bound = tsmo_settling_bound(model.M, gains, PI0)
    h = 0.01
    obs.update(0.0, np.zeros(3), -d)
    t_settled = None
    for k in range(1, int(bound / h) + 2):
        est = obs.update(k * h, np.zeros(3), -d)
        if t_settled is None and np.linalg.norm(est - d) <= 1e-6:
            t_settled = k * h
    assert t_settled is not None and t_settled <= bound
    assert np.linalg.norm(est - d) <= 1e-9
    if method == 'tsmo_sign':
        np.testing.assert_array_equal(obs.Pi, np.zeros(3))   # exactly on the sliding surface
    else:
        # smooth law: Pi rests at f^-1(tau_d) ~ eps ||tau_d|| / ke2 = 2.2e-5 m/s, not at 0
        np.testing.assert_allclose(obs.f(obs.Pi), d, rtol=1e-10)
        assert np.linalg.norm(obs.Pi) == pytest.approx(
            gains.eps * np.linalg.norm(d) / (gains.ke2 - np.linalg.norm(d)), rel=0.01)


# --------------------------------------------------------------------- ke2 independence

KE2_DRAWS = np.random.default_rng(20170601).uniform(PI_LEADER, 300.0, 10)


def _ke2_runs(method):
    return [run(method, 'leader', duration_s=12.0, gains={'ke2': float(k)})
            for k in KE2_DRAWS]


@pytest.mark.parametrize('method', SIGN_LAWS)
def test_sign_law_estimates_independent_of_ke2(method) -> None:
    """Section IV-B holds exactly for the sign laws: with ke2 >= pi the implicit step stays
    on the sliding surface Pi = 0 and publishes d_bar, whatever ke2 is."""
    runs = _ke2_runs(method)
    t, base, tau_d = runs[0]
    for _, est, _ in runs[1:]:
        np.testing.assert_array_equal(est, base)
    m0 = estimation_metrics(t, base, tau_d, tol=1e-3, ss_start_s=5.0)
    assert m0.t_s is not None and m0.t_s <= 0.02
    assert m0.rms_ss < 1e-5


def _pi_star(d: np.ndarray, g: TsmoGains) -> np.ndarray:
    """Pi with (ke1 + ke2 / (||Pi|| + eps)) Pi = d: the smooth law's resting error (ke3 ~ 0)."""
    nd = float(np.linalg.norm(d))
    B = g.ke1 * g.eps + g.ke2 - nd
    n = 2.0 * nd * g.eps / (B + math.sqrt(B * B + 4.0 * g.ke1 * nd * g.eps))
    return d * (n / nd)


@pytest.mark.parametrize('method', SMOOTH_LAWS)
def test_smooth_law_steady_error_scales_like_eps_over_ke2(method) -> None:
    """Section IV-B does NOT hold for the smooth laws' accuracy, and the physics says why.

    Near Pi = 0 the smooth law is linear with gain ~ke2/eps, so Pi tracks
    Pi*(t) = f^-1(tau_d(t)) ~ eps tau_d / (ke2 - ||tau_d||) and the estimate lags by
    M dPi*/dt: rms_ss ~ 1/(ke2 - ||tau_d||) (6.6e-4 N at ke2 = 17.5, 3.1e-5 N at 283). The
    test asserts that honest statement: every run's error equals the predicted lag within
    2 %, the error ratio across ke2 follows the prediction, and t_s (tol 1e-3 N) stays at a
    few samples for every draw (0.02 s, 0.05 s for the smallest ke2 = 17.5, whose lag is
    close to the tolerance: ke2-independent only to a few samples, and only while the lag
    stays below tol; see the next test for ke2 = pi).
    """
    h = 0.01
    runs = _ke2_runs(method)
    rms_ss = []
    for ke2, (t, est, tau_d) in zip(KE2_DRAWS, runs, strict=True):
        g = TsmoGains(ke2=float(ke2))
        pstar = np.array([_pi_star(d, g) for d in tau_d])
        pred = -(preset('cybership2').M @ np.gradient(pstar, h, axis=0).T).T
        mask = t >= 5.0
        e = err_norm(est, tau_d)[mask]
        p = np.linalg.norm(pred[mask], axis=1)
        assert rms(e) == pytest.approx(rms(p), rel=0.02), ke2
        met = estimation_metrics(t, est, tau_d, tol=1e-3, ss_start_s=5.0)
        assert met.t_s is not None and met.t_s <= 0.06
        assert met.rms_ss == pytest.approx(rms(e), rel=1e-12)
        rms_ss.append(met.rms_ss)
    rms_ss = np.array(rms_ss)
    lo, hi = np.argmin(KE2_DRAWS), np.argmax(KE2_DRAWS)
    assert rms_ss[lo] / rms_ss[hi] > 0.8 * KE2_DRAWS[hi] / KE2_DRAWS[lo]
    assert np.all(np.diff(rms_ss[np.argsort(KE2_DRAWS)]) < 0.0)   # monotone in ke2
    # rms_ss * ke2 varies by 30 % over the draws (8.8e-3 at ke2 = 283, 1.15e-2 at 17.5);
    # with the resting error eps ||tau_d|| / (ke2 - ||tau_d||) the product is ~constant
    d_norm = float(np.mean(np.linalg.norm(runs[0][2][runs[0][0] >= 5.0], axis=1)))
    scaled = rms_ss * (KE2_DRAWS - d_norm)
    assert np.ptp(rms_ss * KE2_DRAWS) > 0.2 * np.mean(rms_ss * KE2_DRAWS)
    assert np.ptp(scaled) < 0.1 * np.mean(scaled)   # 7.5 %: ||tau_d(t)|| is not constant


def test_smooth_law_at_ke2_equal_pi_misses_tolerance_sign_law_does_not() -> None:
    """At ke2 = pi_1 = 8.21 N the smooth law's lag eps M tau_d_dot / (ke2 - ||tau_d||) reaches
    ~3e-3 N: t_s(1e-3 N) is never reached, while the sign law is unchanged."""
    t, est, tau_d = run('tsmo', 'leader', duration_s=12.0, gains={'ke2': PI_LEADER})
    met = estimation_metrics(t, est, tau_d, tol=1e-3, ss_start_s=5.0)
    assert 1.5e-3 < met.rms_ss < 3e-3
    assert met.t_s is None          # never: the error is above 1e-3 N at the run's last sample
    _, est_sign, _ = run('tsmo_sign', 'leader', duration_s=12.0, gains={'ke2': PI_LEADER})
    _, est_paper, _ = run('tsmo_sign', 'leader', duration_s=12.0)
    np.testing.assert_array_equal(est_sign, est_paper)


# --------------------------------------------------------------------- discretisation

@pytest.mark.parametrize('rate_hz', RATES_HZ)
@pytest.mark.parametrize('method', OBSERVER_NAMES)
@pytest.mark.parametrize('case', CASES)
def test_no_nan_or_divergence_at_any_rate(case, method, rate_hz) -> None:
    bound = PI_LEADER if case == 'leader' else PI_FOLLOWER
    t, est, tau_d = run(method, case, rate_hz=float(rate_hz), duration_s=4.0)
    assert np.all(np.isfinite(est))
    assert np.abs(est).max() < 1.5 * bound
    e = err_norm(est, tau_d)[t >= 3.0]
    # ECDO's lag on (44) is ~|tau_d_dot|/k0 ~ 2e-2 N; everything else is within 1e-3 N
    assert e.max() < (3e-2 if (method == 'ecdo' and case == 'leader') else 1e-3)


@pytest.mark.parametrize('method', OBSERVER_NAMES)
@pytest.mark.parametrize('case', CASES)
def test_varying_step_stays_accurate(case, method) -> None:
    """Every 7th sample is lost: that interval is 2h and its wrench the mean over 2h."""
    t, est, tau_d = run(method, case, duration_s=12.0)
    t2, est2, tau_d2 = run(method, case, duration_s=12.0, drop=7)
    assert np.any(np.isclose(np.diff(t2), 0.02)) and len(t2) < len(t)
    e, e2 = err_norm(est, tau_d)[t >= 5.0], err_norm(est2, tau_d2)[t2 >= 5.0]
    assert np.all(np.isfinite(e2))
    if method == 'ecdo':
        assert rms(e2) == pytest.approx(rms(e), rel=0.1)
    else:
        assert rms(e2) <= 3.0 * rms(e) + 1e-5
        assert e2.max() < 1e-3


# ------------------------------------------------------------------- input handling

def _feed(obs, k_end: int, case: str = 'leader'):
    t, nu, tau, _ = plant(case, 100.0, 1.0, 0)
    for k in range(k_end):
        obs.update(float(t[k]), nu[k], tau[k])
    return t, nu, tau


@pytest.mark.parametrize('method', OBSERVER_NAMES)
def test_repeated_stamp_returns_previous_estimate(method) -> None:
    obs = make_observer(method, preset('cybership2'))
    t, nu, tau = _feed(obs, 30)
    before = obs.estimate
    again = obs.update(float(t[29]), nu[29] + 0.5, tau[29] + 7.0)   # same stamp, other data
    np.testing.assert_array_equal(again, before)
    twin = make_observer(method, preset('cybership2'))
    _feed(twin, 30)
    np.testing.assert_array_equal(obs.update(float(t[30]), nu[30], tau[30]),
                                  twin.update(float(t[30]), nu[30], tau[30]))


BAD_CALLS = {
    'older_stamp': lambda t, nu, tau: (t - 0.015, nu, tau),   # last stamp was t - 0.01
    'repeated_older': lambda t, nu, tau: (0.0, nu, tau),
    'nan_nu': lambda t, nu, tau: (t, np.array([nu[0], math.nan, nu[2]]), tau),
    'inf_nu': lambda t, nu, tau: (t, np.array([math.inf, nu[1], nu[2]]), tau),
    'nan_tau': lambda t, nu, tau: (t, nu, np.array([tau[0], tau[1], math.nan])),
    'nan_stamp': lambda t, nu, tau: (math.nan, nu, tau),
    'bad_shape': lambda t, nu, tau: (t, nu[:2], tau),
}


@pytest.mark.parametrize('bad', BAD_CALLS)
@pytest.mark.parametrize('method', OBSERVER_NAMES)
def test_bad_sample_raises_and_leaves_state_untouched(method, bad) -> None:
    model = preset('cybership2')
    obs, twin = make_observer(method, model), make_observer(method, model)
    t, nu, tau = _feed(obs, 40)
    _feed(twin, 40)
    before = obs.estimate
    with pytest.raises(ValueError):
        obs.update(*BAD_CALLS[bad](float(t[40]), nu[40], tau[40]))
    np.testing.assert_array_equal(obs.estimate, before)
    for k in range(40, 45):
        np.testing.assert_array_equal(obs.update(float(t[k]), nu[k], tau[k]),
                                      twin.update(float(t[k]), nu[k], tau[k]))
    if isinstance(obs, TsmoFamilyObserver):
        np.testing.assert_array_equal(obs.Pi, twin.Pi)


@pytest.mark.parametrize('method', OBSERVER_NAMES)
def test_reset_replays_identically(method) -> None:
    obs = make_observer(method, preset('cybership2'))
    t, nu, tau = _feed(obs, 50)
    first = obs.estimate
    obs.reset()
    assert not obs.started
    np.testing.assert_array_equal(obs.estimate, np.zeros(3))
    _feed(obs, 50)
    np.testing.assert_array_equal(obs.estimate, first)


# ------------------------------------------------------------------ lag compensation

@pytest.mark.parametrize('method', OBSERVER_NAMES)
def test_lag_compensation_removes_half_step_lag(method) -> None:
    """Without compensation an interval estimate lags tau_d(t_k) by h/2: an error
    h/2 |tau_d_dot| (1.55e-3 N RMS over 5-15 s, 1.69e-3 N over the paper's 60 s)."""
    h = 0.01
    t, on, tau_d = run(method, 'leader', duration_s=15.0, lag=True)
    _, off, _ = run(method, 'leader', duration_s=15.0, lag=False)
    mask = t >= 5.0
    e_on, e_off = err_norm(on, tau_d)[mask], err_norm(off, tau_d)[mask]
    half_step = np.array([np.linalg.norm(0.5 * h * d_rate(LEADER_D, tk)) for tk in t[mask]])
    if method in SIGN_LAWS + ('ftdo',):
        assert rms(e_off) == pytest.approx(rms(half_step), rel=0.01)
        assert rms(e_on) < 0.01 * rms(e_off)
    elif method in SMOOTH_LAWS:
        # off: h/2 lag plus the smooth law's own M dPi*/dt lag (~9e-5 N), which stays on
        assert rms(e_off) == pytest.approx(rms(half_step), rel=0.08)
        assert rms(e_on) < 0.1 * rms(e_off)
    else:
        # ECDO: its own lag 1/k0 = 0.05 s dwarfs h/2 = 0.005 s; compensation removes ~10 %
        assert 0.85 * rms(e_off) < rms(e_on) < 0.95 * rms(e_off)
    # both variants keep the stamp: the compensated estimate is raw + h/2 * slope
    np.testing.assert_allclose(on[2:], off[2:] + 0.5 * (off[2:] - off[1:-1]), rtol=0,
                               atol=1e-12)


def test_half_step_lag_of_44_over_the_paper_run_is_1_7e_3() -> None:
    """DESIGN.md: at 100 Hz the h/2 lag alone costs ~1.7e-3 N RMS on (44) over 60 s."""
    h, dt = 0.01, 1e-4
    t = np.arange(0.0, 60.0, h)
    rate = (LEADER_D.sample(t + dt) - LEADER_D.sample(t - dt)) / (2.0 * dt)
    assert rms(np.linalg.norm(0.5 * h * rate, axis=1)) == pytest.approx(1.69e-3, rel=0.01)


# -------------------------------------------------------------------- gain validation

BAD_GAINS = [
    ('tsmo', {'p': 101, 'q': 101}, 'observer.p', 101),
    ('tsmo_sign', {'p': 103, 'q': 101}, 'observer.p', 103),
    ('tsmo', {'p': 96}, 'observer.p', 96),
    ('tsmo', {'q': 100}, 'observer.q', 100),
    ('tsmo', {'p': 97.0}, 'observer.p', 97.0),
    ('nonlinear', {'ke1': -1.0}, 'observer.ke1', -1.0),
    ('nonlinear_sign', {'ke2': -0.5}, 'observer.ke2', -0.5),
    ('tsmo', {'ke3': -0.25}, 'observer.ke3', -0.25),
    ('tsmo', {'eps': 0.0}, 'observer.eps', 0.0),
    ('nonlinear', {'eps': -1e-3}, 'observer.eps', -1e-3),
    ('tsmo', {'ke1': math.nan}, 'observer.ke1', None),
    ('tsmo', {'ke2': True}, 'observer.ke2', True),
    ('ecdo', {'k0': 0.0}, 'observer.k0', 0.0),
    ('ftdo', {'L': -1.0}, 'observer.L', -1.0),
    ('ftdo', {'lambda1': 0.0}, 'observer.lambda1', 0.0),
    ('tsmo', {'ke4': 1.0}, 'observer.ke4', None),
    ('ecdo', {'ke1': 275.0}, 'observer.ke1', None),
]


@pytest.mark.parametrize('method, gains, field, value', BAD_GAINS)
def test_bad_gains_rejected_naming_the_field(method, gains, field, value) -> None:
    with pytest.raises(ConfigError) as info:
        make_observer(method, preset('cybership2'), gains)
    err = info.value
    assert isinstance(err, ValueError)
    assert err.field == field
    assert str(err).startswith(field)
    if value is not None:
        assert err.value == value and repr(value) in str(err)


def test_gain_dataclass_errors_name_the_bare_field() -> None:
    with pytest.raises(ConfigError) as info:
        TsmoGains(p=99, q=97)
    assert info.value.field == 'p' and 'q = 97' in str(info.value)


def test_unknown_observer_lists_valid_names() -> None:
    with pytest.raises(ConfigError) as info:
        make_observer('tsm0', preset('cybership2'))
    assert info.value.field == 'observer.method'
    for name in OBSERVER_NAMES:
        assert repr(name) in str(info.value)
    assert "'tsm0'" in str(info.value)


def test_gains_of_wrong_type_rejected() -> None:
    with pytest.raises(ConfigError, match='do not fit'):
        make_observer('ecdo', preset('cybership2'), TsmoGains())


# -------------------------------------------------------- implicit-step correctness

def _one_step_records(method, n_steps=200):
    """Feed the leader run (lag compensation off) and record each step's quantities."""
    model = preset('cybership2')
    t, nu, tau, _ = plant('leader', 100.0, 3.0, 0)
    obs = make_observer(method, model, lag_compensation=False)
    obs.update(float(t[0]), nu[0], tau[0])
    out = []
    for k in range(1, n_steps + 1):
        h = float(t[k] - t[k - 1])
        Pi_prev = obs.Pi.copy()
        est = obs.update(float(t[k]), nu[k], tau[k])
        d_bar = (model.M @ (nu[k] - nu[k - 1])) / h - tau[k] + 0.5 * (model.n(nu[k - 1])
                                                                      + model.n(nu[k]))
        out.append((h, Pi_prev, obs.Pi.copy(), est, d_bar, obs))
    return model, out


def _implicit_residuals(method):
    model, recs = _one_step_records(method)
    res = []
    for h, Pi_prev, Pi, est, d_bar, obs in recs:
        lhs = model.M @ Pi + h * obs.f(Pi)
        rhs = model.M @ Pi_prev + h * d_bar
        res.append(np.max(np.abs(lhs - rhs)) / np.max(np.abs(rhs)))
        # the published (raw) estimate is the backward-Euler identity, whatever Pi is
        np.testing.assert_allclose(est, d_bar - model.M @ (Pi - Pi_prev) / h, rtol=0,
                                   atol=1e-12 * np.max(np.abs(d_bar)))
    return np.array(res)


def _large_error_residuals(method):
    """One step from random large initial errors ||Pi0|| ~ 0.1-1 m/s >> eps."""
    model = preset('cybership2')
    rng = np.random.default_rng(11)
    h = 0.01
    res = []
    for _ in range(20):
        obs = make_observer(method, model, lag_compensation=False)
        Pi0 = rng.normal(0.0, 0.5, 3)
        obs.set_initial_error(Pi0)
        obs.update(0.0, np.zeros(3), np.zeros(3))
        nu1, tau = rng.normal(0.0, 0.2, 3), rng.normal(0.0, 5.0, 3)
        est = obs.update(h, nu1, tau)
        d_bar = (model.M @ nu1) / h - tau + 0.5 * (model.n(np.zeros(3)) + model.n(nu1))
        rhs = model.M @ Pi0 + h * d_bar
        lhs = model.M @ obs.Pi + h * obs.f(obs.Pi)
        res.append(np.max(np.abs(lhs - rhs)) / np.max(np.abs(rhs)))
        np.testing.assert_allclose(est, d_bar - model.M @ (obs.Pi - Pi0) / h, rtol=0,
                                   atol=1e-12 * np.max(np.abs(rhs)) / h)
        # est - f(Pi) is the step residual divided by h
        assert np.max(np.abs(est - obs.f(obs.Pi))) <= 1e-6 * np.max(np.abs(rhs)) / h
    return np.array(res)


@pytest.mark.parametrize('method', SMOOTH_LAWS)
def test_smooth_implicit_step_residual_is_small(method) -> None:
    """What holds today: M Pi_k + h f(Pi_k) = M Pi_{k-1} + h d_bar to 1e-6 relative, both
    in the running loop (||Pi|| << eps) and from large initial errors (||Pi|| >> eps).
    The estimate error this costs is at most (M/H) residual / h, ~5e-9 N in the loop."""
    assert _implicit_residuals(method).max() < 1e-6
    assert _large_error_residuals(method).max() < 1e-6


@pytest.mark.parametrize('method', SMOOTH_LAWS)
def test_smooth_implicit_step_solved_to_round_off(method) -> None:
    assert max(_implicit_residuals(method).max(), _large_error_residuals(method).max()) < 1e-12


@pytest.mark.parametrize('method', SIGN_LAWS)
def test_sign_law_slides_and_publishes_d_bar(method) -> None:
    """|d_bar_j| < ke2 on every axis keeps the implicit sign-law step on Pi = 0 (sliding):
    the estimate is then the interval measurement d_bar itself (up to (h d)/h rounding)."""
    _, recs = _one_step_records(method)
    for _h, _Pi_prev, Pi, est, d_bar, _obs in recs:
        np.testing.assert_array_equal(Pi, np.zeros(3))
        np.testing.assert_allclose(est, d_bar, rtol=0, atol=4e-16 * np.max(np.abs(d_bar)))
    assert recs[-1][5].chi is not None
