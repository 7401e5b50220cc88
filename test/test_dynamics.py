"""Tests of vessel_formation.dynamics: J(psi), ssa and the RK4 integrator."""
from __future__ import annotations

import math

import numpy as np
import pytest

from vessel_formation.dynamics import J, rk4_step, ssa
from vessel_formation.models import PRESETS, preset

PAPER_PRESETS = ('cybership2', 'paper_follower')


def simulate(model, eta, nu, tau, disturbance, h: float, t_end: float, substeps: int = 1):
    """Integrate from 0 to t_end with fixed step h; return the final state."""
    steps = int(round(t_end / h))
    assert abs(steps * h - t_end) < 1e-9
    for k in range(steps):
        eta, nu = rk4_step(model, eta, nu, k * h, h, tau, disturbance, substeps)
    return eta, nu


def test_J_is_a_rotation() -> None:
    for psi in np.linspace(-7.0, 7.0, 57):
        R = J(psi)
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-15)
        assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-15)
        np.testing.assert_allclose(R.T, J(-psi), atol=1e-15)
    np.testing.assert_allclose(J(math.pi / 2) @ [1.0, 0.0, 0.3], [0.0, 1.0, 0.3], atol=1e-15)


def test_ssa_wraps_to_half_open_interval() -> None:
    assert ssa(0.0) == 0.0
    assert ssa(math.pi) == -math.pi
    assert ssa(-math.pi) == -math.pi
    assert ssa(3 * math.pi) == pytest.approx(-math.pi)
    assert ssa(2 * math.pi + 0.1) == pytest.approx(0.1, abs=1e-14)
    assert ssa(-2 * math.pi - 0.1) == pytest.approx(-0.1, abs=1e-14)
    assert ssa(math.radians(190.0)) == pytest.approx(math.radians(-170.0))
    assert ssa(-math.pi - 1e-300) == -math.pi  # rounding must not produce +pi
    rng = np.random.default_rng(3)
    angles = rng.uniform(-100.0, 100.0, 1000)
    wrapped = ssa(angles)
    assert wrapped.shape == angles.shape
    assert np.all(wrapped >= -math.pi) and np.all(wrapped < math.pi)
    np.testing.assert_allclose(np.cos(wrapped), np.cos(angles), atol=1e-12)
    np.testing.assert_allclose(np.sin(wrapped), np.sin(angles), atol=1e-12)
    np.testing.assert_allclose([ssa(a) for a in angles[:50]], wrapped[:50], atol=1e-12)


def surge_equilibrium(model, tau_u: float) -> float:
    """Speed u > 0 with d11(u) u = tau_u, by bisection (d11(u) u is increasing)."""
    lo, hi = 0.0, 10.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        d11 = model.D(np.array([mid, 0.0, 0.0]))[0, 0]
        lo, hi = (mid, hi) if d11 * mid < tau_u else (lo, mid)
    return 0.5 * (lo + hi)


@pytest.mark.parametrize('name', sorted(PRESETS))
def test_constant_thrust_reaches_surge_equilibrium(name: str) -> None:
    model = preset(name)
    tau = np.array([3.0, 0.0, 0.0])
    eta, nu = simulate(model, np.zeros(3), np.zeros(3), tau, None, h=0.1, t_end=300.0)
    u_ss = surge_equilibrium(model, 3.0)
    assert nu[0] == pytest.approx(u_ss, rel=1e-9)
    assert nu[1] == 0.0 and nu[2] == 0.0
    assert eta[1] == 0.0 and eta[2] == 0.0
    if name == 'paper_follower':
        assert u_ss == pytest.approx(3.0 / 25.0, rel=1e-9)


@pytest.mark.parametrize('name', PAPER_PRESETS)
def test_kinetic_energy_non_increasing_without_input(name: str) -> None:
    model = preset(name)
    rng = np.random.default_rng(44)
    for nu0 in rng.uniform([-1.0, -0.5, -0.5], [1.0, 0.5, 0.5], size=(5, 3)):
        eta, nu = np.array([1.0, 2.0, 0.5]), nu0
        energy = model.kinetic_energy(nu)
        for k in range(400):
            eta, nu = rk4_step(model, eta, nu, 0.05 * k, 0.05, np.zeros(3), None)
            new = model.kinetic_energy(nu)
            assert new <= energy * (1 + 1e-12)
            energy = new
        assert energy < 0.1 * model.kinetic_energy(nu0)


def test_skjetne_preset_can_gain_energy_without_input() -> None:
    """Consequence of the indefinite published D (see test_models): near rest, with sway and
    yaw of opposite signs, the unforced vessel's kinetic energy grows at first."""
    model = preset('cybership2_skjetne')
    nu0 = np.array([0.0, 0.05, -0.05])
    _, nu = rk4_step(model, np.zeros(3), nu0, 0.0, 0.01, np.zeros(3), None)
    assert model.kinetic_energy(nu) > model.kinetic_energy(nu0)


def test_rk4_fourth_order_convergence() -> None:
    """Smooth problem (constant D, sinusoidal disturbance): halving h divides error by ~16."""
    model = preset('paper_follower')

    def dist(t: float) -> np.ndarray:
        return np.array([2.0 * math.sin(0.7 * t), -1.0 + math.cos(0.5 * t), 0.5 * math.sin(t)])

    eta0, nu0 = np.array([0.0, 0.0, 0.3]), np.array([0.5, 0.2, 0.4])
    tau = np.array([4.0, 1.0, 0.3])
    args = (model, eta0, nu0, tau, dist)
    # h * max|eigenvalue of M^-1 D| = h * 6/s <= 0.15: in the asymptotic regime
    ref = np.concatenate(simulate(*args, h=0.00625, t_end=8.0, substeps=16))
    errors = [np.linalg.norm(np.concatenate(simulate(*args, h=h, t_end=8.0)) - ref)
              for h in (0.025, 0.0125, 0.00625)]
    ratios = [errors[0] / errors[1], errors[1] / errors[2]]
    for ratio in ratios:
        assert 14.0 < ratio < 18.0, (errors, ratios)


def test_substeps_equal_smaller_steps() -> None:
    model = preset('cybership2')

    def dist(t: float) -> np.ndarray:
        return np.array([math.sin(t), math.cos(0.3 * t), 0.1 * t])

    eta, nu = np.array([1.0, 2.0, 0.3]), np.array([0.3, -0.1, 0.05])
    tau = np.array([1.0, 0.5, -0.2])
    one = rk4_step(model, eta, nu, 2.0, 0.2, tau, dist, substeps=4)
    e, n = eta, nu
    for i in range(4):
        e, n = rk4_step(model, e, n, 2.0 + i * 0.05, 0.05, tau, dist)
    np.testing.assert_allclose(one[0], e, rtol=0, atol=1e-13)
    np.testing.assert_allclose(one[1], n, rtol=0, atol=1e-13)


def test_disturbance_evaluated_at_stage_times_and_tau_held() -> None:
    model = preset('paper_follower')
    calls: list[float] = []

    def dist(t: float) -> np.ndarray:
        calls.append(t)
        return np.zeros(3)

    rk4_step(model, np.zeros(3), np.zeros(3), 1.0, 0.1, np.zeros(3), dist, substeps=2)
    assert calls == pytest.approx([1.0, 1.025, 1.05, 1.075, 1.1])
    # a constant disturbance acts exactly like the same extra thrust
    d = np.array([1.5, -1.5, 0.5])
    a = rk4_step(model, np.zeros(3), np.zeros(3), 0.0, 0.1, d, None)
    b = rk4_step(model, np.zeros(3), np.zeros(3), 0.0, 0.1, np.zeros(3), lambda t: d)
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])


def test_pure_inputs_not_mutated_and_heading_not_wrapped() -> None:
    model = preset('cybership2')
    eta = np.array([0.0, 0.0, 3.0])
    nu = np.array([0.0, 0.0, 0.5])
    tau = np.array([0.0, 0.0, 2.0])
    for arr in (eta, nu, tau):
        arr.setflags(write=False)
    e, n = eta, nu
    for k in range(100):
        e, n = rk4_step(model, e, n, 0.1 * k, 0.1, tau, None)
    assert e is not eta and n is not nu
    np.testing.assert_array_equal(eta, [0.0, 0.0, 3.0])
    np.testing.assert_array_equal(nu, [0.0, 0.0, 0.5])
    assert e[2] > 2 * math.pi  # psi keeps accumulating


@pytest.mark.parametrize('h', [0.0, -0.1, float('nan'), float('inf')])
def test_bad_step_rejected(h: float) -> None:
    with pytest.raises(ValueError, match='step h'):
        rk4_step(preset('paper_follower'), np.zeros(3), np.zeros(3), 0.0, h, np.zeros(3), None)


@pytest.mark.parametrize('substeps', [0, -1, 1.5, True])
def test_bad_substeps_rejected(substeps) -> None:
    with pytest.raises(ValueError, match='substeps'):
        rk4_step(preset('paper_follower'), np.zeros(3), np.zeros(3), 0.0, 0.1, np.zeros(3),
                 None, substeps=substeps)


def test_bad_state_shape_rejected() -> None:
    with pytest.raises(ValueError, match='nu'):
        rk4_step(preset('paper_follower'), np.zeros(3), np.zeros(2), 0.0, 0.1, np.zeros(3),
                 None)


def _reference_integrate(accel, state, t0: float, h: float, substeps: int, wrench):
    """RK4 through rhs() at every stage: the form integrate() writes out."""
    from vessel_formation.dynamics import rhs
    x, y, psi, u, v, r = state
    hs = h / substeps
    half, sixth = 0.5 * hs, hs / 6.0
    f_start = wrench(t0)
    for i in range(substeps):
        ts = t0 + i * hs
        tm, te = ts + half, t0 + (i + 1) * hs
        f_mid, f_end = wrench(tm), wrench(te)
        k1 = rhs(accel, ts, psi, u, v, r, *f_start)
        k2 = rhs(accel, tm, psi + half * k1[2], u + half * k1[3], v + half * k1[4],
                 r + half * k1[5], *f_mid)
        k3 = rhs(accel, tm, psi + half * k2[2], u + half * k2[3], v + half * k2[4],
                 r + half * k2[5], *f_mid)
        k4 = rhs(accel, te, psi + hs * k3[2], u + hs * k3[3], v + hs * k3[4],
                 r + hs * k3[5], *f_end)
        x, y, psi, u, v, r = (q + sixth * (a + 2.0 * b + 2.0 * c + d)
                              for q, a, b, c, d in zip((x, y, psi, u, v, r), k1, k2, k3, k4,
                                                         strict=True))
        f_start = f_end
    return x, y, psi, u, v, r


@pytest.mark.parametrize('name', sorted(PRESETS))
@pytest.mark.parametrize('substeps', (1, 4))
def test_integrate_equals_rhs_form_bit_for_bit(name: str, substeps: int) -> None:
    """integrate() is the RK4 of rhs() written out: the same numbers, bit for bit, with a
    time- and heading-dependent right-hand side (as the sea state's)."""
    from vessel_formation.dynamics import integrate
    model = preset(name)

    def accel(t, psi, u, v, r, f1, f2, f3):
        return model.nu_dot_stage(t, psi, u, v, r, f1 + math.sin(t) * math.cos(psi), f2, f3)

    def wrench(t):
        return 3.0 + 0.1 * t, -1.0 + 0.01 * t * t, 0.5 * math.cos(t)
    rng = np.random.default_rng(5)
    for _ in range(50):
        state = tuple(rng.normal(size=6).tolist())
        t0 = float(rng.uniform(0.0, 100.0))
        assert integrate(accel, state, t0, 0.01, substeps, wrench) == \
            _reference_integrate(accel, state, t0, 0.01, substeps, wrench)
