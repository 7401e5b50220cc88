"""Tests of vessel_formation.scenario: the paper's scenario file, round trips, overrides and
the errors a user sees for bad input (file, dotted field and value in every message)."""
from __future__ import annotations

import copy
import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from vessel_formation.errors import ConfigError
from vessel_formation.models import preset
from vessel_formation.observers import EcdoGains, FtdoGains, ObserverMethod, TsmoGains
from vessel_formation.scenario import load_scenario, scenario_from_config, scenario_from_yaml

ROOT = Path(__file__).resolve().parents[1]
PAPER_FILE = ROOT / 'config' / 'paper_formation.yaml'
PAPER_GAINS = TsmoGains(ke1=275.0, ke2=100.25, ke3=0.25, p=97, q=101, eps=0.001)


@pytest.fixture(scope='module')
def paper():
    return load_scenario(PAPER_FILE)


@pytest.fixture
def cfg():
    """The paper scenario as plain data, to be broken by each test."""
    return yaml.safe_load(PAPER_FILE.read_text(encoding='utf-8'))


def write(tmp_path: Path, data, name='scenario.yaml') -> Path:
    path = tmp_path / name
    path.write_text(data if isinstance(data, str) else yaml.safe_dump(data, sort_keys=False),
                    encoding='utf-8')
    return path


def load_error(path: Path) -> ConfigError:
    with pytest.raises(ConfigError) as info:
        load_scenario(path)
    err = info.value
    assert isinstance(err, ValueError)
    assert str(err).startswith(str(path))
    assert err.source == str(path)
    return err


# ------------------------------------------------------------------- the paper's values

def test_paper_initial_states(paper) -> None:
    """(40)-(43): eta1 = [75, 50 + 25 sin 65 deg, 60 deg], eta2 = [50, 50, 30 deg],
    eta3 = [100, 50, 60 deg], v_i = 0."""
    v = paper.vessels
    assert list(v) == ['vessel_1', 'vessel_2', 'vessel_3']
    np.testing.assert_allclose(v['vessel_1'].eta0,
                               [75.0, 50.0 + 25.0 * math.sin(math.radians(65.0)),
                                math.radians(60.0)], rtol=0, atol=1e-12)
    np.testing.assert_allclose(v['vessel_2'].eta0, [50.0, 50.0, math.radians(30.0)],
                               rtol=0, atol=1e-12)
    np.testing.assert_allclose(v['vessel_3'].eta0, [100.0, 50.0, math.radians(60.0)],
                               rtol=0, atol=1e-12)
    for spec in v.values():
        np.testing.assert_array_equal(spec.nu0, np.zeros(3))
    assert v['vessel_1'].model == preset('cybership2')
    assert v['vessel_2'].model == preset('paper_follower') == v['vessel_3'].model
    # Fig. 1 triangle: followers 25 m to either side, 25 sin 65 deg behind the leader
    np.testing.assert_allclose(v['vessel_2'].offset,
                               [-25.0, -25.0 * math.sin(math.radians(65.0)), 0.0], atol=1e-12)
    np.testing.assert_allclose(v['vessel_3'].offset,
                               [25.0, -25.0 * math.sin(math.radians(65.0)), 0.0], atol=1e-12)


def test_paper_run_settings_and_gains(paper) -> None:
    assert paper.name == 'paper_formation' and paper.source == str(PAPER_FILE)
    assert paper.duration_s == 60.0 and paper.rate_hz == 100.0
    assert paper.period_ns == 10_000_000 and paper.n_steps == 6000
    assert paper.substeps == 4 and paper.lag_compensation is True
    assert paper.tol_n == 1e-3 and paper.ss_start_s == 10.0
    assert paper.default_observer is ObserverMethod.TSMO
    for spec in paper.vessels.values():
        assert spec.observer is ObserverMethod.TSMO
        assert spec.gains == PAPER_GAINS        # Section IV-A, every vessel
    for m in ('tsmo', 'tsmo_sign', 'nonlinear', 'nonlinear_sign'):
        assert paper.observer_gains[ObserverMethod(m)] == PAPER_GAINS
    assert paper.observer_gains[ObserverMethod.ECDO] == EcdoGains(k0=20.0)
    assert paper.observer_gains[ObserverMethod.FTDO] == FtdoGains(L=1.0, lambda0=1.5,
                                                                  lambda1=1.1)
    assert paper.graph.leader == 'vessel_1'
    assert paper.graph.neighbours('vessel_2') == {'vessel_1': 1.0, 'vessel_3': 1.0}
    np.testing.assert_array_equal(paper.controller.kp, [15.0, 15.0, 5.0])
    assert paper.controller.feedforward is False
    assert paper.reference.course_rad == pytest.approx(math.pi / 2, abs=1e-15)
    assert paper.warnings == ()


def tau_44(t: float) -> np.ndarray:
    """The leader's disturbance (44) as restated in DESIGN.md section 3 [N, N, N m]."""
    return np.array([
        -0.9 + 2.0 * math.sin(0.02 * t - math.pi / 6) + 1.5 * math.sin(0.3 * t),
        1.3 + 2.0 * math.sin(0.02 * t) + 1.5 * math.sin(0.1 * t),
        -math.sin(0.09 * t + math.pi / 3) - 4.0 * math.sin(0.01 * t)])


@pytest.mark.parametrize('t', (0.0, 1.0, 5.5, 17.3, 42.0, 60.0))
def test_paper_disturbances_match_44_and_45(paper, t) -> None:
    np.testing.assert_allclose(paper.vessels['vessel_1'].disturbance(t), tau_44(t),
                               rtol=0, atol=1e-12)
    for v in ('vessel_2', 'vessel_3'):
        np.testing.assert_array_equal(paper.vessels[v].disturbance(t), [1.5, -1.5, 0.5])


def test_paper_disturbance_bounds(paper) -> None:
    """Assumption 1: pi_1 = 8.21, pi_2 = pi_3 = 2.18, and they do bound the disturbances."""
    assert paper.vessels['vessel_1'].disturbance_bound == 8.21
    assert paper.vessels['vessel_2'].disturbance_bound == 2.18
    assert paper.vessels['vessel_3'].disturbance_bound == 2.18
    t = np.linspace(0.0, 60.0, 6001)
    for spec in paper.vessels.values():
        assert np.linalg.norm(spec.disturbance.sample(t), axis=1).max() <= spec.disturbance_bound


def test_omitted_bound_is_sampled_sup_norm(tmp_path, cfg) -> None:
    del cfg['vessels']['vessel_2']['disturbance_bound']
    s = load_scenario(write(tmp_path, cfg))
    assert s.vessels['vessel_2'].disturbance_bound == pytest.approx(math.sqrt(4.75), rel=1e-12)


# ------------------------------------------------------------------ round trip, overrides

def test_to_yaml_round_trips(paper) -> None:
    again = scenario_from_yaml(paper.to_yaml())
    assert again.to_config() == paper.to_config()
    for name, spec in paper.vessels.items():
        other = again.vessels[name]
        assert other.model == spec.model and other.gains == spec.gains
        np.testing.assert_allclose(other.eta0, spec.eta0, rtol=1e-15, atol=0)
        t = np.linspace(0.0, 60.0, 301)
        np.testing.assert_array_equal(other.disturbance.sample(t), spec.disturbance.sample(t))
    # and the written form is stable: dumping the reloaded scenario gives the same text
    assert again.to_yaml() == scenario_from_yaml(again.to_yaml()).to_yaml()


def test_with_overrides_duration_rate_observer(paper) -> None:
    short = paper.with_overrides(duration_s=2.0)
    assert short.duration_s == 2.0 and short.n_steps == 200
    assert paper.duration_s == 60.0                      # the original is unchanged
    fast = paper.with_overrides(rate_hz=200.0)
    assert fast.period_ns == 5_000_000 and fast.n_steps == 12000
    ecdo = paper.with_overrides(observer='ecdo')
    for spec in ecdo.vessels.values():
        assert spec.observer is ObserverMethod.ECDO and spec.gains == EcdoGains(k0=20.0)
    tuned = paper.with_overrides(observer='ftdo', gains={'L': 2.0})
    assert all(s.gains == FtdoGains(L=2.0) for s in tuned.vessels.values())
    assert paper.with_overrides(lag_compensation=False).lag_compensation is False
    assert paper.with_overrides(feedforward=True).controller.feedforward is True
    both = paper.with_overrides(duration_s=5.0, rate_hz=50.0, observer='nonlinear_sign')
    assert (both.n_steps, both.period_ns) == (250, 20_000_000)
    assert both.to_config()['vessels']['vessel_2']['observer']['method'] == 'nonlinear_sign'


@pytest.mark.parametrize('kwargs, field', [
    ({'rate_hz': 300.0}, '--rate'),
    ({'rate_hz': 0.0}, '--rate'),
    ({'duration_s': -1.0}, '--duration'),
    ({'observer': 'kalman'}, '--observer'),
    ({'gains': {'ke9': 1.0}}, '--param.ke9'),
])
def test_bad_overrides_rejected(paper, kwargs, field) -> None:
    with pytest.raises(ConfigError) as info:
        paper.with_overrides(**kwargs)
    assert info.value.field == field


def test_ke2_below_bound_warns_naming_both_numbers(tmp_path, cfg) -> None:
    cfg['observers']['tsmo']['ke2'] = 5.0
    s = load_scenario(write(tmp_path, cfg))
    assert len(s.warnings) == 1                # 5 >= 2.18: the followers are fine
    w = s.warnings[0]
    assert 'vessels.vessel_1.observer.ke2' in w and '5' in w and '8.21' in w
    # the override path warns as well, and a compliant override clears it
    assert len(load_scenario(PAPER_FILE).with_overrides(gains={'ke2': 2.0}).warnings) == 3
    assert s.with_overrides(gains={'ke2': 8.21}).warnings == ()


# ---------------------------------------------------------------------- bad scenarios

def _set(cfg, dotted: str, value) -> None:
    keys = dotted.split('.')
    node = cfg
    for key in keys[:-1]:
        node = node[key]
    if value is _DELETE:
        del node[keys[-1]]
    else:
        node[keys[-1]] = value


_DELETE = object()
NOT_PD = {'M': [[15.0, 0.0, 0.0], [0.0, -22.0, 0.0], [0.0, 0.0, 2.5]],
          'D0': [[25.0, 0.0, 0.0], [0.0, 25.0, 0.0], [0.0, 0.0, 15.0]]}

BAD_FIELDS = [
    # (path to change, new value, expected dotted field, text that must show the value)
    ('scenario.rate_hz', _DELETE, 'scenario.rate_hz', None),
    ('vessels.vessel_2.initial', _DELETE, 'vessels.vessel_2.initial', None),
    ('scenario.duraton_s', 60.0, 'scenario.duraton_s', None),
    ('vessels.vessel_3.disturbnce', {'type': 'constant', 'value': [0, 0, 0]},
     'vessels.vessel_3.disturbnce', None),
    ('vessels.vessel_2.model', NOT_PD, 'vessels.vessel_2.model.M', '-22.0'),
    ('observers.tsmo.p', 101, 'observers.tsmo.p', '101'),
    ('observers.tsmo.q', 100, 'observers.tsmo.q', '100'),
    ('observers.tsmo.ke3', -0.25, 'observers.tsmo.ke3', '-0.25'),
    ('observers.tsmo.ke1', -275.0, 'observers.tsmo.ke1', '-275.0'),
    ('vessels.vessel_1.observer', {'method': 'tsmo', 'ke2': -1.0},
     'vessels.vessel_1.observer.ke2', '-1.0'),
    ('vessels.vessel_1.observer', {'method': 'tsmo', 'p': 103},
     'vessels.vessel_1.observer.p', '103'),
    ('scenario.rate_hz', 300.0, 'scenario.rate_hz', '300.0'),
    ('scenario.rate_hz', 0, 'scenario.rate_hz', '0'),
    ('scenario.duration_s', 'long', 'scenario.duration_s', "'long'"),
    ('graph.neighbours.vessel_2.vessel_9', 1.0, 'graph.neighbours.vessel_2.vessel_9',
     "'vessel_9'"),
    ('graph.leader', 'vessel_7', 'graph.leader', "'vessel_7'"),
    ('observers.default', 'tsmo2', 'observers.default', "'tsmo2'"),
    ('vessels.vessel_1.disturbance_bound', -8.21, 'vessels.vessel_1.disturbance_bound',
     '-8.21'),
    ('vessels.vessel_1.disturbance.axes', [], 'vessels.vessel_1.disturbance.axes', None),
    ('controller.tau_max', [50.0, 50.0, 0.0], 'controller.tau_max[2]', '0.0'),
]


@pytest.mark.parametrize('where, value, field, shown', BAD_FIELDS,
                         ids=[f'{b[2]}={b[1] if b[1] is not _DELETE else "missing"}'[:60]
                              for b in BAD_FIELDS])
def test_bad_field_names_file_field_and_value(tmp_path, cfg, where, value, field,
                                              shown) -> None:
    _set(cfg, where, value)
    path = write(tmp_path, cfg)
    err = load_error(path)
    assert err.field == field
    assert f'{path}: {field}:' in str(err)
    if shown is not None:
        assert '(got ' in str(err) and shown in str(err).split('(got ', 1)[1]
    if value is _DELETE:
        assert 'missing' in str(err)


def test_follower_without_path_from_leader(tmp_path, cfg) -> None:
    cfg['graph']['neighbours'] = {'vessel_2': {'vessel_3': 1.0},
                                  'vessel_3': {'vessel_2': 1.0}}
    path = write(tmp_path, cfg)
    err = load_error(path)
    assert err.field in ('graph.neighbours.vessel_2', 'graph.neighbours.vessel_3')
    assert 'no path from the leader' in str(err)


def test_python_tag_is_not_executed(tmp_path) -> None:
    marker = tmp_path / 'pwned'
    text = PAPER_FILE.read_text(encoding='utf-8').replace(
        'name: paper_formation',
        f'name: !!python/object/apply:os.system ["touch {marker}"]', 1)
    lines = text.splitlines()
    line_no = next(i for i, line in enumerate(lines, 1) if 'python/object' in line)
    path = write(tmp_path, text)
    err = load_error(path)
    assert not marker.exists()
    assert err.field.startswith(f'line {line_no},')
    assert 'not valid YAML' in str(err)
    with pytest.raises(ConfigError):
        scenario_from_yaml(text)
    assert not marker.exists()


def test_malformed_yaml_names_the_line(tmp_path) -> None:
    lines = PAPER_FILE.read_text(encoding='utf-8').splitlines()
    idx = next(i for i, line in enumerate(lines) if line.startswith('  rate_hz:'))
    lines[idx] = '\trate_hz: 100.0'         # a tab cannot start a YAML token
    path = write(tmp_path, '\n'.join(lines) + '\n')
    err = load_error(path)
    assert err.field.startswith(f'line {idx + 1},')
    assert 'not valid YAML' in str(err)


def test_missing_file(tmp_path) -> None:
    path = tmp_path / 'nope' / 'scenario.yaml'
    err = load_error(path)
    assert err.field == '(file)' and 'cannot read scenario' in str(err)


@pytest.mark.parametrize('text', ('', '- a\n- b\n', 'just a string\n'))
def test_non_mapping_documents_rejected(tmp_path, text) -> None:
    path = write(tmp_path, text)
    err = load_error(path)
    assert '(top level)' in str(err)


def test_scenario_from_config_does_not_mutate_input(cfg) -> None:
    before = copy.deepcopy(cfg)
    cfg['vessels']['vessel_1']['observer'] = {'method': 'tsmo', 'ke2': 50.0}
    before['vessels']['vessel_1']['observer'] = {'method': 'tsmo', 'ke2': 50.0}
    s = scenario_from_config(cfg)
    assert cfg == before
    assert s.vessels['vessel_1'].gains == TsmoGains(ke2=50.0)
    assert s.vessels['vessel_2'].gains == PAPER_GAINS


def test_duration_override_resamples_omitted_disturbance_bound(cfg) -> None:
    cfg['vessels']['vessel_2']['disturbance'] = {'type': 'ramp', 'start': [0.0, 0.0, 0.0],
                                                 'slope_per_s': [0.1, 0.0, 0.0]}
    del cfg['vessels']['vessel_2']['disturbance_bound']
    cfg['vessels']['vessel_1']['disturbance_bound'] = 1.0
    cfg['observers']['tsmo']['ke2'] = 50.0
    long_cfg = copy.deepcopy(cfg)
    long_cfg['scenario']['duration_s'] = 600.0
    direct = scenario_from_config(long_cfg)
    assert direct.vessels['vessel_2'].disturbance_bound == pytest.approx(60.0)
    assert len(direct.warnings) == 1                      # 50 N < 60 N after 600 s
    overridden = scenario_from_config(cfg).with_overrides(duration_s=600.0)
    assert overridden.vessels['vessel_2'].disturbance_bound == pytest.approx(60.0)
    assert overridden.warnings == direct.warnings
