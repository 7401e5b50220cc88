"""Thrusters (actuators.py): allocation, saturation, dynamics; the Otter preset; scenarios."""
from __future__ import annotations

import itertools
import math
from operator import mul
from pathlib import Path

import numpy as np
import pytest
import yaml

from vessel_formation.actuators import Allocator, ThrusterBank, ThrusterLayout, layout_from_config
from vessel_formation.errors import ConfigError
from vessel_formation.models import PRESETS, model_from_config, model_to_config
from vessel_formation.scenario import scenario_from_config
from vessel_formation.simulation import run_scenario

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / 'config' / 'paper_formation.yaml'
LAYOUTS = ('cybership2', 'otter')


def paper_cfg(duration: float = 1.0) -> dict:
    cfg = yaml.safe_load(PAPER.read_text())
    cfg['scenario']['duration_s'] = duration
    return cfg


def random_layout(rng: np.random.Generator, count: int) -> ThrusterLayout:
    """``count`` thrusters of random types, positions, angles and limits."""
    kinds = ('fixed', 'tunnel', 'rudder_propeller')
    out = []
    for i in range(count):
        kind = kinds[int(rng.integers(3))]
        th = {'name': f't{i}', 'type': kind, 'x_m': float(rng.uniform(-1, 1)),
              'y_m': float(rng.uniform(-0.5, 0.5)), 'max_n': float(rng.uniform(0.5, 5)),
              'max_reverse_n': float(rng.uniform(0.5, 5)), 'time_constant_s': 0.2,
              'rate_n_s': 20.0}
        if kind == 'fixed':
            th['angle_deg'] = float(rng.uniform(-180, 180))
        if kind == 'rudder_propeller':
            th['max_lateral_n'] = float(rng.uniform(0.2, 2))
        out.append(th)
    return layout_from_config(out, 'thrusters')


def layouts() -> list[tuple[str, ThrusterLayout]]:
    """Both presets, three propellers in a row (surge and yaw only, redundant) and seeded random
    layouts of 1-3 thrusters (1-5 force variables here)."""
    rng = np.random.default_rng(2026)
    aft = [{'name': f'p{i}', 'type': 'fixed', 'x_m': -1.0, 'y_m': y, 'max_n': m,
            'max_reverse_n': rev, 'time_constant_s': 0.2, 'rate_n_s': 20.0}
           for i, (y, m, rev) in enumerate(((0.33, 3.56, 0.9), (0.31, 1.88, 3.32),
                                            (0.5, 0.99, 2.2)))]
    return ([(n, PRESETS[n].thrusters) for n in LAYOUTS]
            + [('three_aft', layout_from_config(aft, 'thrusters'))]    # rank 2, redundant
            + [(f'random{k}', random_layout(rng, 1 + k % 3)) for k in range(12)])


def attainable(B: np.ndarray, lower: np.ndarray, upper: np.ndarray, tau: np.ndarray) -> bool:
    """Independent feasibility of B f = tau, lower <= f <= upper: a non-empty polytope has a
    vertex, i.e. a basic solution (rank(B) basic variables, the others at a bound) inside the
    bounds (the fundamental theorem of linear programming)."""
    d = np.linalg.matrix_rank(B)
    r = B.shape[1]
    tol = 1e-10 * (1 + np.abs(tau).max())
    for basis in itertools.combinations(range(r), d):
        if np.linalg.matrix_rank(B[:, basis]) < d:
            continue
        rest = [j for j in range(r) if j not in basis]
        for at_upper in itertools.product((False, True), repeat=len(rest)):
            f = np.zeros(r)
            for j, up in zip(rest, at_upper, strict=True):
                f[j] = upper[j] if up else lower[j]
            f[list(basis)] = np.linalg.lstsq(B[:, basis], tau - B @ f, rcond=None)[0]
            if (np.abs(B @ f - tau).max() <= tol and np.all(f >= lower - 1e-10)
                    and np.all(f <= upper + 1e-10)):
                return True
    return False


def exact(B: np.ndarray, f: np.ndarray, tau: np.ndarray) -> bool:
    return bool(np.abs(B @ f - tau).max() <= 1e-9 * (1 + np.abs(tau).max()))


@pytest.mark.parametrize('name, layout', layouts(), ids=lambda x: x if isinstance(x, str)
                         else '')
def test_allocation_reproduces_every_feasible_wrench_exactly(name: str,
                                                            layout: ThrusterLayout) -> None:
    """Every attainable wrench comes back exactly (1e-9 relative) inside the limits, and the exact
    fallback (for the redistribution's residual) on its own returns the minimum-norm one; for a
    layout of rank < 3 that holds for the part of the wrench it can produce (its projection on the
    range of B, what the pseudo-inverse reproduces). Wrenches B f of thrusts f inside the limits,
    many with some thrusts at a bound (the edge of the attainable set, where the redistributed
    pseudo-inverse alone missed 16 of CyberShip II's 1378 attainable ones here), half of them plus
    a component the layout cannot produce, and random wrenches whose feasibility the test decides
    itself (:func:`attainable`); unattainable ones come back inside the limits, flagged saturated,
    without NaN and without reversing a DOF the layout can produce."""
    alloc = Allocator(layout)
    B, lo, hi = alloc.B, alloc.lower, alloc.upper
    rng = np.random.default_rng(3)
    n = 1000 if name in LAYOUTS else 150
    scale = np.abs(B) @ np.maximum(-lo, hi)                       # per DOF, beyond capacity
    checked = {'feasible': 0, 'infeasible': 0, 'minimum norm': 0}
    for k in range(2 * n):
        if k < n:
            f = rng.uniform(lo, hi)
            edge = rng.random(alloc.r) < 0.3
            f[edge] = np.where(rng.random(alloc.r) < 0.5, lo, hi)[edge]
            tau, feasible = B @ f, True
            if k % 2:                                   # plus what the layout cannot produce
                tau = tau + (np.eye(3) - B @ np.linalg.pinv(B)) @ rng.normal(0, 1, 3)
        else:
            tau = rng.uniform(-1, 1, 3) * scale
            tau = B @ np.linalg.pinv(B) @ tau if k % 4 else tau       # some in range(B)
            feasible = attainable(B, lo, hi, B @ np.linalg.pinv(B) @ tau)
        got, sat = alloc.allocate(tau)
        assert np.all(np.isfinite(got)) and np.all(got >= lo) and np.all(got <= hi)
        want = B @ np.linalg.pinv(B) @ tau                 # what the layout can produce
        if not feasible:
            checked['infeasible'] += 1
            assert sat
            out = B @ got
            assert np.all(out * want >= -1e-9 * np.abs(want).max()), (name, tau, out)
            continue
        checked['feasible'] += 1
        assert exact(B, got, want), (name, tau, got)
        # the exact fallback on its own (as when the redistribution leaves a residual)
        fx = np.array(alloc._exact(*tau.tolist(), [math.nan] * alloc.r))
        assert np.all(fx >= lo) and np.all(fx <= hi) and exact(B, fx, want), (name, tau, fx)
        assert_minimum_norm(B, lo, hi, fx, rng)
        checked['minimum norm'] += 1
    assert checked['feasible'] >= n and checked['minimum norm'] >= n


def assert_minimum_norm(B: np.ndarray, lo: np.ndarray, hi: np.ndarray, f: np.ndarray,
                        rng: np.random.Generator) -> None:
    """No feasible direction d (B d = 0, into the bounds at active variables) lowers |f|:
    the steepest descent inside f's face vanishes, and random directions leaving it ascend."""
    active = (f <= lo + 1e-12) | (f >= hi - 1e-12)
    free = ~active
    if free.any():                                  # descent along the face: -f projected
        Bf = B[:, free]
        proj = np.eye(free.sum()) - np.linalg.pinv(Bf) @ Bf
        assert np.abs(proj @ f[free]).max() <= 1e-7 * (1 + np.abs(f).max()), f
    null = np.linalg.svd(B)[2][np.linalg.matrix_rank(B):]
    for _ in range(50 if len(null) else 0):
        d = rng.normal(size=len(null)) @ null
        if np.all(np.where(f <= lo + 1e-12, d >= 0, True) & np.where(f >= hi - 1e-12, d <= 0,
                                                                          True)):
            assert f @ d >= -1e-7 * np.linalg.norm(f) * np.linalg.norm(d), (f, d)


@pytest.mark.parametrize('name, layout', layouts(), ids=lambda x: x if isinstance(x, str)
                         else '')
def test_fast_path_is_the_plain_pseudo_inverse(name: str, layout: ThrusterLayout) -> None:
    """Whenever the plain pseudo-inverse lies inside the bounds it is returned bit for bit
    (plain floats, row by row) and not flagged saturated: unsaturated runs keep their bags."""
    alloc = Allocator(layout)
    P = np.linalg.pinv(alloc.B, rcond=1e-10).tolist()
    rng = np.random.default_rng(5)
    inside = 0
    for _ in range(500):
        t1, t2, t3 = (rng.uniform(-1, 1, 3) * np.abs(alloc.B).sum(axis=1)).tolist()
        plain = [a * t1 + b * t2 + c * t3 for a, b, c in P]
        if all(lo <= x <= hi for x, lo, hi in zip(plain, alloc._lower, alloc._upper,
                                                  strict=True)):
            inside += 1
            assert alloc.allocate_floats(t1, t2, t3) == (plain, False)
    assert inside > 0


def test_otter_allocation_is_the_inverse_of_its_propeller_matrix() -> None:
    """Fossen's Otter: tau_X = T1 + T2, tau_N = -l1 T1 - l2 T2 (l1 = -0.395 m, l2 = 0.395 m)."""
    alloc = Allocator(PRESETS['otter'].thrusters)
    f, sat = alloc.allocate([60.0, 0.0, 8.0])
    l1, l2 = -0.395, 0.395
    np.testing.assert_allclose([f.sum(), -l1 * f[0] - l2 * f[1]], [60.0, 8.0], atol=1e-12)
    assert not sat

@pytest.mark.parametrize('name, layout', layouts(), ids=lambda x: x if isinstance(x, str)
                         else '')
def test_scaled_fallback_is_the_pseudo_inverse_scaled_into_the_bounds(
        name: str, layout: ThrusterLayout, monkeypatch: pytest.MonkeyPatch) -> None:
    """When the allocation would reverse a DOF, the result is the plain pseudo-inverse x times
    scale = min(1, min_i bound_i / x_i) over every variable, clipped to the bounds, bit for bit
    (the allocator takes the minimum over the variables out of bounds only and clips only
    those); otherwise the allocation is kept. The reversal is forced: the exact fallback
    returns the redistribution negated, and the test decides from it which case applies."""
    alloc = Allocator(layout)
    seen: list[list[float]] = []

    def negated(t1: float, t2: float, t3: float, f: list[float], got: object = None
                ) -> list[float]:
        seen.append([-x for x in f])
        return seen[-1]
    monkeypatch.setattr(alloc, '_exact', negated)
    P = np.linalg.pinv(alloc.B, rcond=1e-10).tolist()
    brows = alloc.B.tolist()
    rng = np.random.default_rng(6)
    checked = {'scaled': 0, 'kept': 0}
    for _ in range(300):
        t1, t2, t3 = (rng.uniform(-1, 1, 3) * np.abs(alloc.B).sum(axis=1)
                      * 10 ** rng.uniform(0, 2)).tolist()
        full = [a * t1 + b * t2 + c * t3 for a, b, c in P]
        bounds = list(zip(alloc._lower, alloc._upper, strict=True))
        if all(lo <= x <= hi for x, (lo, hi) in zip(full, bounds, strict=True)):
            continue
        f, sat = alloc.allocate_floats(t1, t2, t3)
        assert sat
        got = [sum(map(mul, row, seen[-1])) for row in brows]
        w = [sum(map(mul, row, full)) for row in brows]
        tol = 1e-9 * (1.0 + max(map(abs, w)))
        if not any(g * x < -tol for g, x in zip(got, w, strict=True)):
            assert f is seen[-1]
            checked['kept'] += 1
            continue
        scale = min([1.0] + [hi / x if x > hi else (lo / x if x < lo else 1.0)
                             for x, (lo, hi) in zip(full, bounds, strict=True)])
        want = [min(max(scale * x, lo), hi) for x, (lo, hi) in zip(full, bounds, strict=True)]
        assert [float(x).hex() for x in f] == [float(x).hex() for x in want], (t1, t2, t3)
        checked['scaled'] += 1
    assert checked['scaled'] >= 10, checked


@pytest.mark.parametrize('name', LAYOUTS)
def test_saturation_without_nan_or_sign_flips(name: str) -> None:
    """Far beyond capacity: finite thrusts at their limits, and every single-DOF command the
    layout can produce comes out with its own sign and no opposite push (surge stays surge)."""
    layout = PRESETS[name].thrusters
    alloc = Allocator(layout)
    missing = layout.missing_dofs()
    for axis in range(3):
        if ('surge', 'sway', 'yaw')[axis] in missing:
            continue
        for sign in (1.0, -1.0):
            tau = np.zeros(3)
            tau[axis] = sign * 1e4
            f, sat = alloc.allocate(tau)
            assert sat and np.all(np.isfinite(f))
            assert np.all(f >= alloc.lower) and np.all(f <= alloc.upper)
            out = alloc.B @ f
            assert np.sign(out[axis]) == sign
            assert abs(out[axis]) >= 0.5 * np.max(np.abs(np.delete(out, axis)))
    rng = np.random.default_rng(8)
    for _ in range(500):
        tau = rng.normal(0.0, 1.0, 3) * 10 ** rng.uniform(0, 4)
        f, _ = alloc.allocate(tau)
        assert np.all(np.isfinite(f))
        assert np.all(f >= alloc.lower) and np.all(f <= alloc.upper)
        want = alloc.B @ np.linalg.pinv(alloc.B) @ tau    # what the layout can produce
        out = alloc.B @ f
        assert np.all(out * want >= -1e-9 * np.abs(want).max()), (tau, out)   # no DOF flips


@pytest.mark.parametrize('name', ['cybership2', 'paper_follower', 'otter'])
def test_a_thruster_bank_allocates_without_building_anything(name: str) -> None:
    """The bank builds the allocator's caches up front (a first saturated step would
    otherwise build the active sets, milliseconds in real time), and a prepared allocator
    gives the lazily built one's numbers bit for bit."""
    layout = PRESETS[name].thrusters
    bank = ThrusterBank(layout, 0.01)
    al = bank.allocator
    sizes = (len(al._pinv), len(al._prow), len(al._passes), al._hs is not None,
             al._sets is not None)
    assert sizes[1] == sizes[2] and sizes[3] and sizes[4]
    lazy = Allocator(layout)
    rng = np.random.default_rng(4)
    for tau in rng.normal(0.0, 20.0, (300, 3)).tolist():
        assert al.allocate_floats(*tau) == lazy.allocate_floats(*tau)
    assert (len(al._pinv), len(al._prow), len(al._passes), al._hs is not None,
            al._sets is not None) == sizes


@pytest.mark.parametrize('name', ['cybership2', 'otter'])
def test_a_bank_step_is_lag_rate_limit_and_b_f(name: str) -> None:
    """One pass of ThrusterBank.step_floats (lag, rate limit and the wrench summed in the
    loop) is the textbook step: f_k = f_cmd + (f_{k-1} - f_cmd) e^{-h/T}, its change clipped
    to rate h, wrench B f_k; step() gives the same floats as an array, and wrench() the last
    step's wrench bit for bit."""
    layout = PRESETS[name].thrusters
    bank, twin = ThrusterBank(layout, 0.01), ThrusterBank(layout, 0.01)
    var = layout.variables()
    decay = np.exp(-0.01 / np.array([v[7] for v in var]))
    rate = np.array([v[8] for v in var]) * 0.01
    f = np.zeros(len(var))
    rng = np.random.default_rng(9)
    size = 2.0 * max(v[6] for v in var)            # commands inside and beyond the limits
    for tau in rng.normal(0.0, size, (400, 3)).tolist():
        cmd, _ = bank.allocator.allocate(tau)
        f = f + np.clip(cmd + (f - cmd) * decay - f, -rate, rate)
        w, sat = bank.step_floats(*tau)
        np.testing.assert_allclose(bank.f, f, rtol=0.0, atol=1e-12)
        np.testing.assert_allclose(w, layout.B @ f, rtol=0.0, atol=1e-12)
        arr, sat2 = twin.step(np.array(tau))
        assert arr.tolist() == list(w) and sat2 == sat
        assert bank.wrench().tolist() == list(w)
    assert bank.steps == 400 and 0 < bank.saturated_steps < 400


def test_thruster_dynamics_reach_63_percent_after_one_time_constant() -> None:
    layout = layout_from_config([{'name': 'a', 'type': 'fixed', 'x_m': -1.0, 'y_m': 0.0,
                                  'max_n': 100.0, 'max_reverse_n': 100.0,
                                  'time_constant_s': 0.5, 'rate_n_s': 1e6}], 'thrusters')
    bank = ThrusterBank(layout, 0.01)
    for _ in range(50):                              # 50 x 0.01 s = one time constant
        tau, _ = bank.step([10.0, 0.0, 0.0])
    assert tau[0] == pytest.approx(10.0 * (1.0 - math.exp(-1.0)), rel=1e-12)


def test_rate_limit_and_thrust_limit() -> None:
    layout = layout_from_config([{'name': 'a', 'type': 'fixed', 'x_m': 0.0, 'y_m': 0.0,
                                  'max_n': 5.0, 'max_reverse_n': 2.0,
                                  'time_constant_s': 1e-6, 'rate_n_s': 10.0}], 'thrusters')
    bank = ThrusterBank(layout, 0.1)
    got = [bank.step([100.0, 0.0, 0.0])[0][0] for _ in range(8)]
    np.testing.assert_allclose(got, [1.0, 2.0, 3.0, 4.0, 5.0, 5.0, 5.0, 5.0], atol=1e-9)
    got = [bank.step([-100.0, 0.0, 0.0])[0][0] for _ in range(10)]
    assert got[0] == pytest.approx(4.0) and got[-1] == pytest.approx(-2.0)


@pytest.mark.parametrize('bad, fld', [
    ({'max_n': 0.0}, 'thrusters[0].max_n'),
    ({'max_reverse_n': -1.0}, 'thrusters[0].max_reverse_n'),
    ({'time_constant_s': 0.0}, 'thrusters[0].time_constant_s'),
    ({'rate_n_s': -5.0}, 'thrusters[0].rate_n_s'),
    ({'type': 'voith'}, 'thrusters[0].type'),
])
def test_bad_thruster_limits(bad: dict, fld: str) -> None:
    th = {'name': 'a', 'type': 'fixed', 'x_m': 0.0, 'y_m': 0.0, 'max_n': 5.0,
          'max_reverse_n': 2.0, 'time_constant_s': 0.2, 'rate_n_s': 10.0, **bad}
    with pytest.raises(ConfigError) as info:
        layout_from_config([th], 'thrusters')
    assert info.value.field == fld


# ------------------------------------------------------------------------ Otter preset

def test_otter_matches_fossens_published_numbers() -> None:
    m = PRESETS['otter']
    np.testing.assert_allclose(m.M, [[85.5, 0, 0], [0, 162.5, 11.0], [0, 11.0, 41.445078125]])
    assert m.D0[0, 0] == pytest.approx(24.4 * 9.81 / (6 * 0.5144))    # X_u from U_max
    assert m.D0[2, 2] == pytest.approx(m.M[2, 2] / 1.0)                # N_r = -m66 / T_yaw
    assert m.hull.scale == 1.0 and m.hull.length_m == 2.0
    assert m.thrusters.missing_dofs() == ['sway']
    assert model_from_config(model_to_config(m)) == m


def test_otter_damping_dissipative_in_its_valid_range() -> None:
    """nu^T D(nu) nu >= 0 on |u| <= 3 (6 knots), |v| <= 1, |r| <= 1, and > 0 off v = r = 0
    or u != 0 (Y_v = 0: sway damping is quadratic only)."""
    m = PRESETS['otter']
    axes = [np.linspace(-3, 3, 13), np.linspace(-1, 1, 11), np.linspace(-1, 1, 11)]
    for nu in np.array(np.meshgrid(*axes)).reshape(3, -1).T:
        q = nu @ m.D(nu) @ nu
        assert q >= 0.0
        if np.any(nu != 0):
            assert q > 0.0


# ------------------------------------------------------------------------ scenarios

def test_actuated_run_records_applied_wrench_and_observer_input() -> None:
    cfg = paper_cfg(1.0)
    cfg['actuators'] = {'vessels': 'all'}
    tr = run_scenario(scenario_from_config(cfg))
    calm = run_scenario(scenario_from_config(paper_cfg(1.0)))
    for v in tr:
        assert tr[v].tau_applied is not None and tr[v].tau_applied.shape == (101, 3)
        assert np.abs(tr[v].tau_applied - tr[v].tau).max() > 1e-3     # lag + limits
        np.testing.assert_array_equal(tr[v].tau_d, calm[v].tau_d)     # truth: the profile
    # the observer with the applied wrench sees no actuator mismatch: smaller error
    cfg['actuators']['observer_input'] = 'applied'
    tr_a = run_scenario(scenario_from_config(cfg))
    for v in tr:
        e_cmd = np.abs(tr[v].tau_hat - tr[v].tau_d)[50:].mean()
        e_app = np.abs(tr_a[v].tau_hat - tr_a[v].tau_d)[50:].mean()
        assert e_app < e_cmd


def test_otter_in_a_formation_warns_about_sway() -> None:
    cfg = paper_cfg(1.0)
    cfg['vessels']['vessel_2']['model'] = 'otter'
    cfg['actuators'] = {'vessels': ['vessel_2']}
    sc = scenario_from_config(cfg)
    assert any('vessel_2' in w and 'sway' in w for w in sc.warnings)


def test_layout_without_yaw_is_an_error(tmp_path: Path) -> None:
    model = model_to_config(PRESETS['paper_follower'])
    model['thrusters'] = [{'name': 'a', 'type': 'fixed', 'x_m': 0.0, 'y_m': 0.0, 'max_n': 5.0,
                           'max_reverse_n': 2.0, 'time_constant_s': 0.2, 'rate_n_s': 10.0}]
    cfg = paper_cfg(1.0)
    cfg['vessels']['vessel_3']['model'] = model
    cfg['actuators'] = {'vessels': ['vessel_3']}
    with pytest.raises(ConfigError) as info:
        scenario_from_config(cfg, source='act.yaml')
    assert 'yaw' in str(info.value) and 'vessel_3' in str(info.value)


def test_actuators_need_thrusters_in_the_model() -> None:
    cfg = paper_cfg(1.0)
    model = model_to_config(PRESETS['paper_follower'], particulars=False)
    cfg['vessels']['vessel_3']['model'] = model
    cfg['actuators'] = {'vessels': 'all'}
    with pytest.raises(ConfigError) as info:
        scenario_from_config(cfg)
    assert info.value.field == 'actuators.vessels' and 'thrusters' in str(info.value)


def test_sea_state_study_variants_and_result(tmp_path: Path) -> None:
    from vessel_formation import studies as st
    from vessel_formation.analysis import run_report
    from vessel_formation.bag import read_run_bag, write_run_bag
    from vessel_formation.scenario import load_scenario

    base = load_scenario(ROOT / 'config' / 'sea_state_moderate.yaml')
    variants = st.sea_state_variants(st.study_base(base, 'sea_state'), tmp_path)
    assert len(variants) == 3 * len(st.SEA_OBSERVERS) * 2 * 2
    assert len({v.bag for v in variants}) == len(variants)
    rough = [v for v in variants if v.fields['sea_state'] == 'rough']
    assert all(v.scenario.environment.vessels['vessel_1'].waves.hs_m == 5.0 for v in rough)
    pick = [v for v in variants if v.fields['observer'] == 'ecdo' and v.fields['gain_set']
            == 'noise' and v.fields['feedforward'] and v.fields['sigma'] > 0][:1]
    assert pick[0].scenario.vessels['vessel_1'].gains.k0 == 2.0
    assert pick[0].scenario.faults.noisy and pick[0].scenario.controller.feedforward
    cfg = pick[0].scenario.to_config()
    cfg['scenario']['duration_s'] = 1.0
    cfg['scenario']['metrics']['ss_start_s'] = 0.5
    sc = scenario_from_config(cfg)
    v = st.Variant(pick[0].label, sc, tmp_path / 'one', pick[0].fields)
    write_run_bag(v.bag, run_scenario(sc), scenario_yaml=sc.to_yaml())
    run = read_run_bag(v.bag)
    result = st.sea_state_result([v], [run_report(run)], [run])
    row = result['rows'][0]
    assert row['est_rms_ss_worst'] > 0 and row['eff_rms_ss_worst'] > 0
    assert 0.0 <= row['saturation_fraction'] <= 1.0
    assert 0.0 <= row['saturation_fraction_ss'] <= 1.0
    assert len(st.sea_state_table(result)) == 3


def test_sea_study_limits_lie_inside_what_the_thrusters_can_produce() -> None:
    """config/sea_state_study.yaml: every corner of the PID's box tau_max allocates without
    clipping on every vessel's layout (so the allocation never clips a command the PID may
    give), while the paper-scale box of the example scenarios does not."""
    import itertools

    from vessel_formation.scenario import load_scenario

    study = load_scenario(ROOT / 'config' / 'sea_state_study.yaml')
    example = load_scenario(ROOT / 'config' / 'sea_state_moderate.yaml')
    for sc, inside in ((study, True), (example, False)):
        box = np.asarray(sc.controller.tau_max)
        for name in sc.actuators.vessels:
            alloc = Allocator(sc.vessels[name].model.thrusters)
            clipped = []
            for signs in itertools.product((-1.0, 1.0), repeat=3):
                f, sat = alloc.allocate(np.array(signs) * box)
                clipped.append(sat)
                if not sat:
                    np.testing.assert_allclose(alloc.B @ f, np.array(signs) * box, atol=1e-9)
            assert (not any(clipped)) if inside else all(clipped)


def test_sea_study_starts_in_formation_at_the_reference() -> None:
    """The study's vessels start in their slots, on the reference course, at its speed."""
    from vessel_formation.scenario import load_scenario

    sc = load_scenario(ROOT / 'config' / 'sea_state_study.yaml')
    ref, _ = sc.reference.at(0.0)
    for v in sc.vessels.values():
        np.testing.assert_allclose(v.eta0[:2] - v.offset[:2], ref[:2], atol=1e-9)
        assert v.eta0[2] == pytest.approx(ref[2])
        np.testing.assert_allclose(v.nu0, [sc.reference.speed_m_s, 0.0, 0.0])


def test_saturation_counts_commands_at_the_controller_limit(tmp_path: Path) -> None:
    """A command held at tau_max counts as saturated even when the allocation does not clip;
    the steady-state fraction counts only the window from ss_start_s."""
    from vessel_formation import studies as st
    from vessel_formation.bag import read_run_bag, write_run_bag
    from vessel_formation.scenario import load_scenario

    cfg = load_scenario(ROOT / 'config' / 'sea_state_study.yaml').to_config()
    cfg['scenario']['duration_s'] = 1.0
    cfg['scenario']['metrics']['ss_start_s'] = 0.5
    sc = scenario_from_config(cfg)
    write_run_bag(tmp_path / 'b', run_scenario(sc), scenario_yaml=sc.to_yaml())
    run = read_run_bag(tmp_path / 'b')
    calm = st.saturation_fractions(run, sc)
    assert calm is not None and calm['allocation_ss'] == 0.0
    tau = run.tracks['vessel_2'].tau
    n = tau.shape[0] - 1
    tau[: n // 4] = np.asarray(sc.controller.tau_max)      # first quarter: at the limit
    got = st.saturation_fractions(run, sc)
    assert got['allocation_ss'] == 0.0
    assert got['all'] >= 0.25 - 1e-9 and got['ss'] == calm['ss']
    tau[n - 1] = -np.asarray(sc.controller.tau_max)         # one step in the window
    assert st.saturation_fractions(run, sc)['ss'] > calm['ss']
