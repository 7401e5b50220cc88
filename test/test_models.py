"""Tests of vessel_formation.models: presets, model properties, configuration."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from vessel_formation.errors import ConfigError
from vessel_formation.models import (
    PRESETS,
    VesselModel,
    model_from_config,
    model_to_config,
    preset,
)

ROOT = Path(__file__).resolve().parent.parent
EXAMPLE_MODEL = ROOT / 'config' / 'models' / 'example_model.yaml'
PAPER_PRESETS = ('cybership2', 'paper_follower')


def box_grid(n_u: int = 21, n_v: int = 41, n_r: int = 41) -> np.ndarray:
    """Grid over |u| <= 2 m/s, |v| <= 1 m/s, |r| <= 1 rad/s, shape (N, 3)."""
    U, V, R = np.meshgrid(np.linspace(-2, 2, n_u), np.linspace(-1, 1, n_v),
                          np.linspace(-1, 1, n_r), indexing='ij')
    return np.column_stack([U.ravel(), V.ravel(), R.ravel()])


# -- presets as printed ------------------------------------------------------------------

def test_cybership2_matches_paper_32_to_35() -> None:
    m = preset('cybership2')
    np.testing.assert_array_equal(
        m.M, [[25.8, 0, 0], [0, 24.6612, 1.0948], [0, 1.0948, 2.76]])
    u, v, r = 0.4, -0.3, 0.2
    au, av, ar = abs(u), abs(v), abs(r)
    D1 = np.array([
        [0.7225 + 1.3274 * au + 5.8664 * u * u, 0, 0],
        [0, 0.8612 + 36.2823 * av + 8.05 * ar, -0.1079 + 0.845 * av + 3.45 * ar],
        [0, -0.1052 - 5.0437 * av - 0.13 * ar, 1.9 - 0.08 * av + 0.75 * ar]])
    np.testing.assert_allclose(m.D(np.array([u, v, r])), D1, rtol=0, atol=1e-14)
    # (33)
    C1 = np.array([[0, 0, -24.6612 * v - 1.0948 * r], [0, 0, 25.8 * u],
                   [24.6612 * v + 1.0948 * r, -25.8 * u, 0]])
    np.testing.assert_allclose(m.C(np.array([u, v, r])), C1, rtol=0, atol=1e-14)
    np.testing.assert_array_equal(m.g(np.array([1.0, 2.0, 3.0])), np.zeros(3))


def test_paper_follower_matches_36_to_39() -> None:
    m = preset('paper_follower')
    np.testing.assert_array_equal(m.M, np.diag([15.0, 22.0, 2.5]))
    nu = np.array([0.7, -0.2, 0.1])
    np.testing.assert_array_equal(m.D(nu), np.diag([25.0, 25.0, 15.0]))
    u, v = nu[0], nu[1]
    np.testing.assert_allclose(
        m.C(nu), [[0, 0, -22 * v], [0, 0, 15 * u], [22 * v, -15 * u, 0]], atol=1e-15)


def test_cybership2_skjetne_matches_published_model() -> None:
    m = preset('cybership2_skjetne')
    np.testing.assert_allclose(m.M, [[25.8, 0, 0], [0, 33.8, 1.0948], [0, 1.0948, 2.76]],
                               rtol=1e-15)
    u, v, r = -0.5, 0.3, -0.4
    au, av, ar = abs(u), abs(v), abs(r)
    d11 = 0.72253 + 1.32742 * au + 5.86643 * u * u
    d22 = 0.88965 + 36.47287 * av + 0.805 * ar
    d23 = 7.250 + 0.845 * av + 3.450 * ar
    d32 = -0.03130 - 3.95645 * av - 0.130 * ar
    d33 = 1.900 - 0.080 * av + 0.750 * ar
    np.testing.assert_allclose(m.D(np.array([u, v, r])),
                               [[d11, 0, 0], [0, d22, d23], [0, d32, d33]], atol=1e-14)


def test_preset_registry_and_unknown_name() -> None:
    assert set(PRESETS) == {'cybership2', 'cybership2_skjetne', 'paper_follower', 'otter'}
    for name, model in PRESETS.items():
        assert model.name == name
        assert preset(name) is model
    with pytest.raises(ConfigError) as info:
        preset('cybership3')
    text = str(info.value)
    assert 'cybership3' in text
    for name in PRESETS:
        assert name in text


# -- model properties ----------------------------------------------------------------------

@pytest.mark.parametrize('name', sorted(PRESETS))
def test_M_symmetric_positive_definite(name: str) -> None:
    m = preset(name)
    np.testing.assert_array_equal(m.M, m.M.T)
    assert np.linalg.eigvalsh(m.M).min() > 0.0
    np.testing.assert_allclose(m.M @ m.M_inv, np.eye(3), atol=1e-14)


@pytest.mark.parametrize('name', sorted(PRESETS))
def test_C_is_skew_and_does_no_work(name: str) -> None:
    m = preset(name)
    rng = np.random.default_rng(20170601)
    for nu in rng.uniform(-3.0, 3.0, size=(200, 3)):
        C = m.C(nu)
        np.testing.assert_array_equal(C, -C.T)
        assert abs(nu @ C @ nu) <= 1e-12


@pytest.mark.parametrize('name', sorted(PRESETS))
def test_n_equals_C_plus_D(name: str) -> None:
    m = preset(name)
    rng = np.random.default_rng(7)
    for nu in rng.uniform(-2.0, 2.0, size=(100, 3)):
        np.testing.assert_allclose(m.n(nu), m.C(nu) @ nu + m.D(nu) @ nu,
                                   rtol=1e-13, atol=1e-13)
        tau = rng.normal(size=3)
        eta = rng.normal(size=3)
        np.testing.assert_allclose(
            m.nu_dot(eta, nu, tau),
            np.linalg.solve(m.M, tau - m.C(nu) @ nu - m.D(nu) @ nu - m.g(eta)),
            rtol=1e-12, atol=1e-12)


def _reference_n_nu_dot(m: VesselModel, u: float, v: float, r: float, f: tuple[float, ...]
                        ) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """The loop form the float kernels replaced (models._make_kernels), term by term."""
    M, q = m.M.ravel().tolist(), m.M_inv.ravel().tolist()
    a = M[3] * u + M[4] * v + M[5] * r
    b = M[0] * u + M[1] * v + M[2] * r
    out = [-a * r, b * r, a * u - b * v]
    w, x = (1.0, abs(u), u * u, abs(v), abs(r)), (u, v, r)
    for k, key in enumerate(('D0', 'D_abs_u', 'D_uu', 'D_abs_v', 'D_abs_r')):
        D = getattr(m, key)
        for i in range(3):
            for j in range(3):
                if D[i, j] != 0.0:
                    out[i] += float(D[i, j]) * w[k] * x[j]
    e = [f[i] - out[i] for i in range(3)]
    acc = tuple(q[3 * i] * e[0] + q[3 * i + 1] * e[1] + q[3 * i + 2] * e[2] for i in range(3))
    return tuple(out), acc


FULL_MODEL = VesselModel(                  # every damping term and coupling nonzero
    name='full', M=[[30.0, 0.5, -0.25], [0.5, 40.0, 2.0], [-0.25, 2.0, 5.0]],
    D0=[[1.0, 0.1, -0.2], [0.3, 2.0, 0.4], [-0.5, 0.6, 3.0]],
    D_abs_u=np.full((3, 3), 0.7), D_uu=[[4.0, -1.0, 0.0], [0.0, 0.5, 0.0], [0.0, 0.0, 0.1]],
    D_abs_v=np.full((3, 3), -0.3) + 2.0 * np.eye(3), D_abs_r=np.full((3, 3), 0.9))


@pytest.mark.parametrize('name', sorted(PRESETS) + ['full'])
def test_float_kernels_equal_the_loop_form(name: str) -> None:
    """The straight-line kernels reproduce the term-by-term form exactly: bit for bit, and
    where a result is zero, as a number (they leave out products with zero entries of M and
    M^-1, which can change only the sign of a zero sum)."""
    m = FULL_MODEL if name == 'full' else preset(name)
    rng = np.random.default_rng(11)
    special = np.array([0.0, -0.0, 1e-300, -1e-300, 2.5, -3.0])
    for _ in range(3000):
        x = rng.normal(size=6) * rng.choice([1e-4, 1.0, 30.0], size=6)
        pick = rng.random(6) < 0.25
        x[pick] = rng.choice(special, size=int(pick.sum()))
        u, v, r, f1, f2, f3 = x.tolist()
        n_ref, acc_ref = _reference_n_nu_dot(m, u, v, r, (f1, f2, f3))
        got = (m.n_floats(u, v, r), m.nu_dot_floats(u, v, r, f1, f2, f3),
               m.nu_dot_stage(1.0, 0.5, u, v, r, f1, f2, f3))
        want = (n_ref, acc_ref, acc_ref)
        for g, w_ in zip(got, want, strict=True):   # float ==: same bits, or zeros either sign
            assert g == w_, (name, x.tolist())


def test_float_kernels_survive_pickle_and_deepcopy() -> None:
    import copy
    import pickle
    m = FULL_MODEL
    for clone in (pickle.loads(pickle.dumps(m)), copy.deepcopy(m)):
        assert clone == m
        assert clone.n_floats(0.3, -0.2, 0.1) == m.n_floats(0.3, -0.2, 0.1)
        assert clone.nu_dot_stage(0.0, 0.0, 0.3, -0.2, 0.1, 1.0, 2.0, 3.0) == \
            m.nu_dot_stage(0.0, 0.0, 0.3, -0.2, 0.1, 1.0, 2.0, 3.0)


@pytest.mark.parametrize('name', PAPER_PRESETS)
def test_D_dissipative_on_operating_box(name: str) -> None:
    """nu^T D(nu) nu > 0 for nu != 0 on |u| <= 2, |v| <= 1, |r| <= 1 (grid check).

    The quadratic form is compared with |nu|^2 so the bound is not trivially met near 0.
    For the printed leader (34) the infimum of the ratio on this box is 0.7225 (the surge
    term d11(0), approached as u -> 0); in sway/yaw alone it is about 0.95.
    """
    m = preset(name)
    grid = box_grid()
    grid = grid[np.linalg.norm(grid, axis=1) > 0]
    ratios = np.array([nu @ m.D(nu) @ nu / (nu @ nu) for nu in grid])
    assert ratios.min() > 0.5


def test_printed_leader_symmetric_damping_positive_definite_on_box() -> None:
    """Stronger: sym(D(w)) is positive definite for every w in the box (uniform margin)."""
    m = preset('cybership2')
    worst = min(np.linalg.eigvalsh(0.5 * (m.D(w) + m.D(w).T)).min()
                for w in box_grid(5, 21, 21))
    assert worst > 0.7


def test_skjetne_damping_not_dissipative_at_low_speed() -> None:
    """Documented finding: the published CyberShip II D is indefinite near rest.

    d23 = 7.25 dominates d22 = 0.89 and d33 = 1.9 at low speed, so nu^T D(nu) nu < 0 for
    sway/yaw of opposite signs. Keep the preset as published; do not "fix" it.
    """
    m = preset('cybership2_skjetne')
    nu = np.array([0.0, 0.05, -0.05])
    power = nu @ m.D(nu) @ nu
    assert power < 0.0
    # The derivation of -0.006355 W from the published hydrodynamic derivatives (Skjetne,
    # Smogeli and Fossen, MIC 25(1), 2004), written out here independently of the preset.
    # With u = 0 only the sway/yaw block acts: power = d22 v^2 + (d23 + d32) v r + d33 r^2.
    Y_v, Y_vv, Y_rv, Y_r, Y_vr, Y_rr = -0.88965, -36.47287, -0.805, -7.250, -0.845, -3.450
    N_v, N_vv, N_rv, N_r, N_vr, N_rr = 0.03130, 3.95645, 0.130, -1.900, 0.080, -0.750
    v, r = 0.05, -0.05
    d22 = -Y_v - Y_vv * abs(v) - Y_rv * abs(r)       # 0.88965 + 1.8236435 + 0.04025
    d23 = -Y_r - Y_vr * abs(v) - Y_rr * abs(r)       # 7.25 + 0.04225 + 0.1725
    d32 = -N_v - N_vv * abs(v) - N_rv * abs(r)       # -0.0313 - 0.1978225 - 0.0065
    d33 = -N_r - N_vr * abs(v) - N_rr * abs(r)       # 1.9 - 0.004 + 0.0375
    derived = d22 * v * v + (d23 + d32) * v * r + d33 * r * r
    # = 0.00688386 - 0.01807282 + 0.00483375 = -0.00635521 W
    assert derived == pytest.approx(-0.006355, abs=1e-6)
    assert power == pytest.approx(derived, rel=1e-12, abs=1e-15)
    # and more generally: there is such a nu with |v|, |r| <= 0.1 (grid search)
    g = np.linspace(-0.1, 0.1, 41)
    negative = [(v, r) for v in g for r in g
                if np.array([0, v, r]) @ m.D(np.array([0, v, r])) @ np.array([0, v, r]) < 0]
    assert negative
    assert all(v * r < 0 for v, r in negative)
    # the paper's printed leader has no such region
    p = preset('cybership2')
    assert all(np.array([0, v, r]) @ p.D(np.array([0, v, r])) @ np.array([0, v, r]) >= 0
               for v, r in negative)


# -- validation -----------------------------------------------------------------------------

def test_non_positive_definite_M_rejected() -> None:
    with pytest.raises(ConfigError) as info:
        VesselModel(name='bad', M=np.diag([1.0, -1.0, 1.0]))
    assert info.value.field == 'M'
    assert 'positive definite' in str(info.value)
    assert '-1.0' in str(info.value)


def test_asymmetric_M_rejected() -> None:
    M = np.array([[25.8, 0, 0], [0, 24.6612, 1.0948], [0, 1.2, 2.76]])
    with pytest.raises(ConfigError) as info:
        VesselModel(name='bad', M=M)
    assert info.value.field == 'M'
    assert 'symmetric' in str(info.value)
    assert '1.2' in str(info.value)


def test_tiny_asymmetry_is_symmetrised() -> None:
    M = np.diag([2.0, 3.0, 4.0])
    M[0, 1] = 1e-12
    m = VesselModel(name='ok', M=M)
    np.testing.assert_array_equal(m.M, m.M.T)


@pytest.mark.parametrize('key, value', [
    ('M', np.eye(2)),
    ('M', np.full((3, 3), np.nan)),
    ('D0', np.ones((3, 4))),
    ('D_abs_r', np.array([[np.inf, 0, 0], [0, 0, 0], [0, 0, 0]])),
])
def test_bad_array_rejected(key: str, value: np.ndarray) -> None:
    kwargs = {'name': 'bad', 'M': np.eye(3), key: value}
    with pytest.raises(ConfigError) as info:
        VesselModel(**kwargs)
    assert info.value.field == key


def test_arrays_read_only_and_copied() -> None:
    M = np.diag([1.0, 2.0, 3.0])
    m = VesselModel(name='x', M=M, D0=np.eye(3))
    M[0, 0] = 100.0
    assert m.M[0, 0] == 1.0
    for key in ('M', 'M_inv', 'D0', 'D_abs_u', 'D_uu', 'D_abs_v', 'D_abs_r'):
        with pytest.raises(ValueError):
            getattr(m, key)[0, 0] = 5.0


# -- configuration --------------------------------------------------------------------------

def test_model_from_preset_forms() -> None:
    assert model_from_config('cybership2') is PRESETS['cybership2']
    assert model_from_config({'preset': 'paper_follower'}) is PRESETS['paper_follower']
    with pytest.raises(ConfigError) as info:
        model_from_config({'preset': 'nope'}, field='vessels.vessel_1.model')
    assert info.value.field == 'vessels.vessel_1.model.preset'
    assert "'nope'" in str(info.value)
    with pytest.raises(ConfigError) as info:
        model_from_config({'preset': 'cybership2', 'M': 1}, field='vessels.vessel_1.model')
    assert info.value.field == 'vessels.vessel_1.model.M'


def test_inline_model_defaults_and_paths() -> None:
    m = model_from_config({'M': [[1, 0, 0], [0, 2, 0], [0, 0, 3]],
                           'D0': [[1, 0, 0], [0, 1, 0], [0, 0, 1]]})
    assert m.name == 'custom'
    np.testing.assert_array_equal(m.D_abs_v, np.zeros((3, 3)))
    field = 'vessels.vessel_2.model'
    base = {'M': np.eye(3).tolist(), 'D0': np.eye(3).tolist()}
    cases = [
        ({**base, 'M': [[1, 0, 0], [0, -1, 0], [0, 0, 1]]}, f'{field}.M', 'positive definite'),
        ({**base, 'M': [[1, 0.5, 0], [0, 1, 0], [0, 0, 1]]}, f'{field}.M', 'symmetric'),
        ({**base, 'D_uu': [[1, 0], [0, 1]]}, f'{field}.D_uu', 'rows'),
        ({**base, 'D0': [[1, 0, 0], [0, 'x', 0], [0, 0, 1]]}, f'{field}.D0[1][1]', 'number'),
        ({**base, 'Dzero': 1}, f'{field}.Dzero', 'unknown field'),
        ({'M': base['M']}, f'{field}.D0', 'missing'),
        ({**base, 'name': 5}, f'{field}.name', 'string'),
    ]
    for cfg, where, problem in cases:
        with pytest.raises(ConfigError) as info:
            model_from_config(cfg, field=field, source='scenario.yaml')
        assert info.value.field == where, cfg
        assert problem in str(info.value)
        assert str(info.value).startswith('scenario.yaml: ')
    with pytest.raises(ConfigError) as info:
        model_from_config(42, field=field)
    assert info.value.field == field


def test_example_model_file_is_paper_follower() -> None:
    m = model_from_config({'file': str(EXAMPLE_MODEL)})
    assert m.name == 'example_follower'
    ref = PRESETS['paper_follower']
    for key in ('M', 'D0', 'D_abs_u', 'D_uu', 'D_abs_v', 'D_abs_r'):
        np.testing.assert_array_equal(getattr(m, key), getattr(ref, key))
    # relative path, resolved against the referencing file's directory
    m2 = model_from_config({'file': 'models/example_model.yaml'},
                           source=str(ROOT / 'config' / 'scenario.yaml'))
    assert m2 == m


def test_model_file_errors_name_the_file(tmp_path: Path) -> None:
    bad = tmp_path / 'bad_model.yaml'
    bad.write_text('M: [[1, 0, 0], [0, 1, 0], [0, 0, -1]]\nD0: [[0,0,0],[0,0,0],[0,0,0]]\n')
    with pytest.raises(ConfigError) as info:
        model_from_config({'file': 'bad_model.yaml'}, field='vessels.vessel_3.model',
                          source=str(tmp_path / 'scenario.yaml'))
    assert info.value.source == str(bad)
    assert info.value.field == 'M'
    assert 'vessels.vessel_3.model.file' in str(info.value)
    with pytest.raises(ConfigError) as info:
        model_from_config({'file': str(tmp_path / 'missing.yaml')})
    assert info.value.field == 'model.file'
    assert 'missing.yaml' in str(info.value)
    (tmp_path / 'list.yaml').write_text('- 1\n- 2\n')
    with pytest.raises(ConfigError) as info:
        model_from_config({'file': str(tmp_path / 'list.yaml')})
    assert 'list.yaml' in str(info.value)


def test_model_file_python_tag_is_not_executed(tmp_path: Path) -> None:
    marker = tmp_path / 'pwned'
    evil = tmp_path / 'evil.yaml'
    evil.write_text(
        f'name: !!python/object/apply:os.system ["touch {marker}"]\n'
        'M: [[1, 0, 0], [0, 1, 0], [0, 0, 1]]\nD0: [[0,0,0],[0,0,0],[0,0,0]]\n')
    with pytest.raises(ConfigError) as info:
        model_from_config({'file': str(evil)})
    assert 'evil.yaml' in str(info.value)
    assert not marker.exists()
    evil.write_text('!!python/object:vessel_formation.models.VesselModel {}\n')
    with pytest.raises(ConfigError):
        model_from_config({'file': str(evil)})


@pytest.mark.parametrize('name', sorted(PRESETS))
def test_model_to_config_round_trip(name: str) -> None:
    m = PRESETS[name]
    cfg = model_to_config(m)
    text = yaml.safe_dump(cfg)
    back = model_from_config(yaml.safe_load(text))
    assert back == m
    assert back is not m
    assert isinstance(cfg['M'], list) and isinstance(cfg['M'][0][0], float)


def test_core_does_not_import_rclpy() -> None:
    code = ('import sys, vessel_formation.models, vessel_formation.dynamics, '
            'vessel_formation.disturbances; '
            'assert "rclpy" not in sys.modules, "rclpy imported"')
    subprocess.run([sys.executable, '-c', code], check=True, cwd=ROOT)
