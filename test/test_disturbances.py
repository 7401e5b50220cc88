"""Tests of vessel_formation.disturbances: the paper's profiles, random, config errors."""
from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from vessel_formation.disturbances import (
    DISTURBANCE_TYPES,
    ConstantDisturbance,
    Disturbance,
    RandomDisturbance,
    disturbance_from_config,
    norm_bound,
    sup_norm,
)
from vessel_formation.errors import ConfigError

PKG = Path(__file__).resolve().parent.parent / 'vessel_formation'

# The leader's disturbance (44) in the PDF-extraction row order, phases in degrees.
LEADER_44_YAML = """
type: sum_of_sines
axes:
  - offset: -0.9        # surge [N]: -0.9 + 2 sin(0.02 t - pi/6) + 1.5 sin(0.3 t)
    terms:
      - {amplitude: 2.0, omega_rad_s: 0.02, phase_deg: -30}
      - {amplitude: 1.5, omega_rad_s: 0.3, phase_rad: 0.0}
  - offset: 1.3         # sway [N]: 1.3 + 2 sin(0.02 t) + 1.5 sin(0.1 t)
    terms:
      - {amplitude: 2.0, omega_rad_s: 0.02, phase_rad: 0.0}
      - {amplitude: 1.5, omega_rad_s: 0.1, phase_rad: 0.0}
  - offset: 0.0         # yaw [N m]: -sin(0.09 t + pi/3) - 4 sin(0.01 t)
    terms:
      - {amplitude: -1.0, omega_rad_s: 0.09, phase_deg: 60}
      - {amplitude: -4.0, omega_rad_s: 0.01, phase_rad: 0.0}
"""
FOLLOWER_45 = {'type': 'constant', 'value': [1.5, -1.5, 0.5]}


def leader() -> Any:
    return disturbance_from_config(yaml.safe_load(LEADER_44_YAML))


def test_leader_44_values() -> None:
    d = leader()
    # hand-computed (t = 0 exactly: 2 sin(-pi/6) = -1; -sin(pi/3) = -sqrt(3)/2)
    np.testing.assert_allclose(d(0.0), [-1.9, 1.3, -math.sqrt(3) / 2], rtol=0, atol=1e-15)
    np.testing.assert_allclose(d(10.0), [-1.3242811909086865, 2.959545138801967,
                                         -1.3293271451690887], rtol=0, atol=1e-14)
    np.testing.assert_allclose(d(123.4), [0.01988215353034739, 2.2109326178164395,
                                          -3.373755438762289], rtol=0, atol=1e-14)
    for t in np.linspace(0.0, 300.0, 61):
        expected = [-0.9 + 2 * math.sin(0.02 * t - math.pi / 6) + 1.5 * math.sin(0.3 * t),
                    1.3 + 2 * math.sin(0.02 * t) + 1.5 * math.sin(0.1 * t),
                    -math.sin(0.09 * t + math.pi / 3) - 4 * math.sin(0.01 * t)]
        np.testing.assert_allclose(d(t), expected, rtol=0, atol=1e-13)
    assert d(5.0).shape == (3,)


def test_phase_deg_equals_phase_rad() -> None:
    cfg = yaml.safe_load(LEADER_44_YAML)
    cfg['axes'][0]['terms'][0] = {'amplitude': 2.0, 'omega_rad_s': 0.02,
                                  'phase_rad': -math.pi / 6}
    cfg['axes'][2]['terms'][0] = {'amplitude': -1.0, 'omega_rad_s': 0.09,
                                  'phase_rad': math.pi / 3}
    a, b = leader(), disturbance_from_config(cfg)
    for t in (0.0, 1.0, 77.7):
        np.testing.assert_allclose(a(t), b(t), rtol=0, atol=1e-15)


def test_followers_45_constant() -> None:
    d = disturbance_from_config(FOLLOWER_45)
    assert isinstance(d, ConstantDisturbance)
    for t in (0.0, 3.3, 1e4):
        np.testing.assert_array_equal(d(t), [1.5, -1.5, 0.5])


def test_bounds_reproduce_assumption_1() -> None:
    """The analytic bounds give the paper's pi_1 = 8.21 and pi_2 = pi_3 = 2.18."""
    lead, foll = leader(), disturbance_from_config(FOLLOWER_45)
    assert lead.upper_bound() == pytest.approx(math.sqrt(4.4**2 + 4.8**2 + 5.0**2))
    assert round(lead.upper_bound(), 2) == 8.21
    assert round(foll.upper_bound(), 2) == 2.18
    sampled = sup_norm(lead, 2000.0)
    assert 6.0 < sampled <= lead.upper_bound()
    assert sup_norm(foll, 10.0) == pytest.approx(foll.upper_bound())
    assert norm_bound(lead, 10.0) == lead.upper_bound()


def test_step_ramp_sum() -> None:
    step = disturbance_from_config({'type': 'step', 'before': [0, 0, 0], 'after': [1, 2, 3],
                                    't_step_s': 5.0})
    np.testing.assert_array_equal(step(4.999), [0, 0, 0])
    np.testing.assert_array_equal(step(5.0), [1, 2, 3])
    assert step.upper_bound() == pytest.approx(math.sqrt(14.0))
    ramp = disturbance_from_config({'type': 'ramp', 'start': [1, 0, 0],
                                    'slope_per_s': [0.5, -1, 0], 't_start_s': 2.0})
    np.testing.assert_array_equal(ramp(1.0), [1, 0, 0])
    np.testing.assert_allclose(ramp(6.0), [3.0, -4.0, 0.0])
    assert not hasattr(ramp, 'upper_bound')
    assert norm_bound(ramp, 10.0) == pytest.approx(math.hypot(5.0, 8.0))  # sampled fallback
    ramp0 = disturbance_from_config({'type': 'ramp', 'start': [0, 0, 0],
                                     'slope_per_s': [1, 0, 0]})
    np.testing.assert_allclose(ramp0(3.0), [3.0, 0.0, 0.0])
    total = disturbance_from_config({'type': 'sum', 'terms': [FOLLOWER_45,
                                                              yaml.safe_load(LEADER_44_YAML)]})
    lead = leader()
    for t in (0.0, 12.5):
        np.testing.assert_allclose(total(t), lead(t) + [1.5, -1.5, 0.5], atol=1e-15)
    assert total.upper_bound() == pytest.approx(lead.upper_bound() + math.sqrt(4.75))
    with_ramp = disturbance_from_config({'type': 'sum', 'terms': [FOLLOWER_45, ramp0.to_config()]})
    assert norm_bound(with_ramp, 10.0) == pytest.approx(
        float(np.linalg.norm([11.5, -1.5, 0.5])))


RANDOM_CFG = {'type': 'random', 'seed': 42, 'std': [1.0, 2.0, 0.5], 'cutoff_hz': 0.5}


def test_random_reproducible_bit_for_bit() -> None:
    a = disturbance_from_config(RANDOM_CFG)
    b = disturbance_from_config(dict(RANDOM_CFG))
    times = np.linspace(0.0, 500.0, 2001)
    va = np.array([a(t) for t in times])
    vb = np.array([b(t) for t in times])
    assert np.array_equal(va, vb)
    assert a == b
    assert isinstance(a, RandomDisturbance) and isinstance(a, Disturbance)
    c = disturbance_from_config({**RANDOM_CFG, 'seed': 43})
    assert not np.allclose(np.array([c(t) for t in times]), va)
    np.testing.assert_allclose(a.sample(times), va, rtol=0, atol=1e-12)
    # continuous: small time steps give small changes
    assert np.max(np.abs(np.diff(a.sample(np.linspace(0, 10, 100001)), axis=0))) < 1e-3


def test_random_mean_and_std() -> None:
    d = disturbance_from_config({**RANDOM_CFG, 'mean': [0.5, -1.0, 0.0]})
    x = d.sample(np.arange(0.0, 20000.0, 0.25))
    np.testing.assert_allclose(x.std(axis=0), [1.0, 2.0, 0.5], rtol=0.03)
    np.testing.assert_allclose(x.mean(axis=0), [0.5, -1.0, 0.0], atol=0.05)
    assert d.upper_bound() >= np.max(np.linalg.norm(x, axis=1))


def test_random_band_limited() -> None:
    d = disturbance_from_config({**RANDOM_CFG, 'components': 64})
    cutoff = 0.5
    fs, n = 4.0, 2**16
    freqs = d.frequencies_hz
    assert freqs.shape == (3, 64)
    assert np.all(freqs > 0.0) and np.all(freqs <= cutoff)
    x = d.sample(np.arange(n) / fs)
    window = np.hanning(n)[:, None]
    power = np.abs(np.fft.rfft((x - x.mean(axis=0)) * window, axis=0)) ** 2
    f = np.fft.rfftfreq(n, 1.0 / fs)
    total = power.sum(axis=0)
    above = power[f > 1.05 * cutoff].sum(axis=0)
    assert np.all(above / total < 1e-8)
    upper_half = power[(f > 0.5 * cutoff) & (f <= 1.05 * cutoff)].sum(axis=0)
    assert np.all(upper_half / total > 0.2)  # the band is really used up to the cutoff


@pytest.mark.parametrize('cfg', [
    FOLLOWER_45,
    yaml.safe_load(LEADER_44_YAML),
    {'type': 'step', 'before': [0, 0, 0], 'after': [1, 2, 3], 't_step_s': 5},
    {'type': 'ramp', 'start': [1, 0, 0], 'slope_per_s': [0.5, -1, 0], 't_start_s': 2},
    {**RANDOM_CFG, 'mean': [0.1, 0.2, 0.3], 'components': 8},
    {'type': 'sum', 'terms': [FOLLOWER_45, RANDOM_CFG]},
], ids=lambda cfg: cfg['type'])
def test_to_config_round_trip(cfg: dict[str, Any]) -> None:
    d = disturbance_from_config(cfg)
    out = d.to_config()
    assert out['type'] == cfg['type']
    back = disturbance_from_config(yaml.safe_load(yaml.safe_dump(out)))
    assert back == d
    times = np.linspace(0.0, 50.0, 101)
    np.testing.assert_array_equal(back.sample(times), d.sample(times))
    np.testing.assert_allclose(d.sample(times), np.array([d(t) for t in times]),
                               rtol=0, atol=1e-12)


def test_registry_lists_every_type() -> None:
    assert set(DISTURBANCE_TYPES) == {'constant', 'sum_of_sines', 'step', 'ramp', 'random',
                                      'sum'}


def _sines(term: dict[str, Any]) -> dict[str, Any]:
    return {'type': 'sum_of_sines', 'axes': [{'offset': 0.0, 'terms': [term]}, {}, {}]}


BAD_CASES = [
    # (config, field path in the message, value text in the message or None)
    ({'type': 'constant'}, 'disturbance.value', None),
    ({'type': 'constant', 'value': [1, 2, 3], 'gain': 2}, 'disturbance.gain', None),
    ({'type': 'gust', 'value': [1, 2, 3]}, 'disturbance.type', "'gust'"),
    ({'value': [1, 2, 3]}, 'disturbance.type', None),
    ({'type': 'constant', 'value': [1, 2]}, 'disturbance.value', '[1, 2]'),
    ({'type': 'constant', 'value': [1, float('nan'), 2]}, 'disturbance.value[1]', 'nan'),
    ({'type': 'constant', 'value': 'big'}, 'disturbance.value', "'big'"),
    (_sines({'amplitude': 'big', 'omega_rad_s': 1.0, 'phase_rad': 0.0}),
     'disturbance.axes[0].terms[0].amplitude', "'big'"),
    (_sines({'amplitude': 1.0, 'omega_rad_s': 1.0, 'phase_rad': 0.0, 'phase_deg': 0.0}),
     'disturbance.axes[0].terms[0]', "'phase_deg': 0.0"),
    (_sines({'amplitude': 1.0, 'omega_rad_s': 1.0}), 'disturbance.axes[0].terms[0]',
     "'omega_rad_s': 1.0"),
    (_sines({'amplitude': 1.0, 'phase_rad': 0.0}), 'disturbance.axes[0].terms[0].omega_rad_s',
     None),
    (_sines({'amplitude': 1.0, 'omega_rad_s': 1.0, 'phase': 0.0}),
     'disturbance.axes[0].terms[0].phase', None),
    ({'type': 'sum_of_sines', 'axes': [{}, {}]}, 'disturbance.axes', '[{}, {}]'),
    ({'type': 'sum_of_sines', 'axes': [{'offset': float('nan')}, {}, {}]},
     'disturbance.axes[0].offset', 'nan'),
    ({'type': 'sum_of_sines', 'axes': [{'bias': 1.0}, {}, {}]}, 'disturbance.axes[0].bias',
     None),
    ({'type': 'step', 'before': [0, 0, 0], 'after': [1, 2, 3]}, 'disturbance.t_step_s', None),
    ({'type': 'ramp', 'start': [0, 0, 0], 'slope_per_s': [1, 2, 3, 4]},
     'disturbance.slope_per_s', '[1, 2, 3, 4]'),
    ({**RANDOM_CFG, 'cutoff_hz': -1.0}, 'disturbance.cutoff_hz', '-1.0'),
    ({**RANDOM_CFG, 'cutoff_hz': 0}, 'disturbance.cutoff_hz', '0'),
    ({**RANDOM_CFG, 'std': [1.0, -2.0, 0.5]}, 'disturbance.std[1]', '-2.0'),
    ({**RANDOM_CFG, 'seed': 1.5}, 'disturbance.seed', '1.5'),
    ({**RANDOM_CFG, 'components': 0}, 'disturbance.components', '0'),
    ({'type': 'sum', 'terms': []}, 'disturbance.terms', '[]'),
    ({'type': 'sum', 'terms': [FOLLOWER_45, {'type': 'constant', 'value': [1, True, 3]}]},
     'disturbance.terms[1].value[1]', 'True'),
    ('constant', 'disturbance', "'constant'"),
]


@pytest.mark.parametrize('cfg, where, value', BAD_CASES)
def test_bad_config_raises_config_error(cfg: Any, where: str, value: str | None) -> None:
    with pytest.raises(ConfigError) as info:
        disturbance_from_config(cfg)
    assert info.value.field == where
    text = str(info.value)
    assert text.startswith(where + ':')
    if value is not None:
        assert value in text


def test_unknown_type_lists_valid_types_and_field_prefix() -> None:
    for cfg in ({'type': 'gust'}, {}):
        with pytest.raises(ConfigError) as info:
            disturbance_from_config(cfg, field='vessels.vessel_1.disturbance')
        assert info.value.field == 'vessels.vessel_1.disturbance.type'
        for name in DISTURBANCE_TYPES:
            assert name in str(info.value)


def test_core_modules_use_no_eval_and_only_safe_yaml() -> None:
    for name in ('models.py', 'dynamics.py', 'disturbances.py'):
        text = (PKG / name).read_text()
        assert 'eval(' not in text and 'exec(' not in text
        assert 'yaml.load(' not in text and 'yaml.unsafe_load' not in text
