"""Kinematics J(psi), angle wrapping and fixed-step RK4 integration of eq. (4)-(5).

State: ``eta = [x, y, psi]`` (m, m, rad; world frame), ``nu = [u, v, r]`` (m/s, m/s, rad/s;
body frame). The integrator is pure: it returns new arrays and never mutates its inputs.
"""
from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

from vessel_formation.models import VesselModel

#: A body-frame disturbance wrench tau_d(t) [N, N, N*m] as a function of time [s].
DisturbanceFn = Callable[[float], Any]

_TWO_PI = 2.0 * math.pi


def J(psi: float) -> np.ndarray:
    """Rotation from body to world frame, eq. (4): ``eta_dot = J(psi) nu``."""
    c, s = math.cos(psi), math.sin(psi)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def yaw_to_quaternion(psi: float) -> tuple[float, float]:
    """Planar orientation as a quaternion (z, w) = (sin(psi/2), cos(psi/2)); x = y = 0.

    Every producer of odometry (simulator node, in-process simulation, bag writer) uses this
    one function, so the same psi always gives the same bits on the wire.
    """
    half = 0.5 * float(psi)
    return math.sin(half), math.cos(half)


def quaternion_to_yaw(z: float, w: float) -> float:
    """Heading [rad] in (-pi, pi] of a planar quaternion; what odometry consumers see."""
    return 2.0 * math.atan2(z, w)


def seen_eta(eta: np.ndarray) -> np.ndarray:
    """The pose a consumer decodes from odometry of ``eta``: psi through the quaternion."""
    return np.array([eta[0], eta[1], quaternion_to_yaw(*yaw_to_quaternion(eta[2]))])


def ssa(angle: Any) -> Any:
    """Smallest signed angle: ``angle`` [rad] wrapped to [-pi, pi) (scalar or array)."""
    if np.ndim(angle) == 0:
        out = math.fmod(float(angle) + math.pi, _TWO_PI)
        if out < 0.0:
            out += _TWO_PI
        out -= math.pi
        # rounding can land exactly on +pi (e.g. for tiny negative angle + pi)
        return -math.pi if out >= math.pi else out
    arr = np.mod(np.asarray(angle, dtype=float) + math.pi, _TWO_PI) - math.pi
    return np.where(arr >= math.pi, -math.pi, arr)


def _vec3(value: Any, name: str) -> tuple[float, float, float]:
    arr = np.asarray(value, dtype=float)
    if arr.shape != (3,):
        raise ValueError(f'{name} must have shape (3,), got {arr.shape}')
    x, y, z = arr.tolist()
    return x, y, z


def rk4_step(model: VesselModel, eta: Any, nu: Any, t: float, h: float, tau: Any,
             disturbance: DisturbanceFn | None, substeps: int = 1
             ) -> tuple[np.ndarray, np.ndarray]:
    """Advance eq. (4)-(5) from ``t`` to ``t + h`` [s] with classic RK4.

    Integrates ``eta_dot = J(psi) nu`` and ``M nu_dot = tau + tau_d(t) - n(nu) - g(eta)``
    (``g = 0`` for :class:`VesselModel`) with ``substeps`` RK4 sub-steps of ``h/substeps``.

    - ``tau`` [N, N, N*m] (body frame) is held constant over the whole step (zero-order
      hold, as a controller node's wrench is).
    - ``disturbance`` is a callable ``t -> array(3)`` [N, N, N*m] (body frame) evaluated at
      the RK4 stage times (it is continuous in time); ``None`` means no disturbance.
    - ``psi`` is NOT wrapped: heading stays continuous so that it can be differentiated and
      compared across steps; wrap with :func:`ssa` for display or messages.

    Returns new arrays ``(eta_new, nu_new)``; the inputs are never mutated. Raises
    ``ValueError`` if ``h`` is not a finite positive number or ``substeps`` is not an
    integer >= 1.
    """
    if isinstance(h, bool) or not isinstance(h, (int, float, np.floating)) \
            or not math.isfinite(h) or h <= 0.0:
        raise ValueError(f'step h must be a finite number > 0, got {h!r}')
    if isinstance(substeps, bool) or not isinstance(substeps, (int, np.integer)) \
            or substeps < 1:
        raise ValueError(f'substeps must be an integer >= 1, got {substeps!r}')
    x, y, psi = _vec3(eta, 'eta')
    u, v, r = _vec3(nu, 'nu')
    t1, t2, t3 = _vec3(tau, 'tau')
    t0 = float(t)
    hs = float(h) / int(substeps)
    half = 0.5 * hs
    sixth = hs / 6.0
    accel = model.nu_dot_floats

    def wrench(time: float) -> tuple[float, float, float]:
        if disturbance is None:
            return t1, t2, t3
        d1, d2, d3 = _vec3(disturbance(time), 'disturbance(t)')
        return t1 + d1, t2 + d2, t3 + d3

    f_start = wrench(t0)
    for i in range(int(substeps)):
        ts = t0 + i * hs
        f_mid = wrench(ts + half)
        f_end = wrench(t0 + (i + 1) * hs)
        # stage 1
        c, s = math.cos(psi), math.sin(psi)
        kx1, ky1, kp1 = c * u - s * v, s * u + c * v, r
        ku1, kv1, kr1 = accel(u, v, r, *f_start)
        # stage 2
        ps, us, vs, rs = psi + half * kp1, u + half * ku1, v + half * kv1, r + half * kr1
        c, s = math.cos(ps), math.sin(ps)
        kx2, ky2, kp2 = c * us - s * vs, s * us + c * vs, rs
        ku2, kv2, kr2 = accel(us, vs, rs, *f_mid)
        # stage 3
        ps, us, vs, rs = psi + half * kp2, u + half * ku2, v + half * kv2, r + half * kr2
        c, s = math.cos(ps), math.sin(ps)
        kx3, ky3, kp3 = c * us - s * vs, s * us + c * vs, rs
        ku3, kv3, kr3 = accel(us, vs, rs, *f_mid)
        # stage 4
        ps, us, vs, rs = psi + hs * kp3, u + hs * ku3, v + hs * kv3, r + hs * kr3
        c, s = math.cos(ps), math.sin(ps)
        kx4, ky4, kp4 = c * us - s * vs, s * us + c * vs, rs
        ku4, kv4, kr4 = accel(us, vs, rs, *f_end)
        x += sixth * (kx1 + 2.0 * kx2 + 2.0 * kx3 + kx4)
        y += sixth * (ky1 + 2.0 * ky2 + 2.0 * ky3 + ky4)
        psi += sixth * (kp1 + 2.0 * kp2 + 2.0 * kp3 + kp4)
        u += sixth * (ku1 + 2.0 * ku2 + 2.0 * ku3 + ku4)
        v += sixth * (kv1 + 2.0 * kv2 + 2.0 * kv3 + kv4)
        r += sixth * (kr1 + 2.0 * kr2 + 2.0 * kr3 + kr4)
        f_start = f_end
    return np.array([x, y, psi]), np.array([u, v, r])


def rk4_step_env(model: VesselModel, eta: Any, nu: Any, t: float, h: float, tau: Any,
                 disturbance: DisturbanceFn | None, substeps: int, env: Any
                 ) -> tuple[np.ndarray, np.ndarray]:
    """:func:`rk4_step` with the sea state in the right-hand side (issue 12).

    ``env`` is a :class:`~vessel_formation.environment.VesselEnvironment`: its
    ``accel(t, psi, u, v, r, f1, f2, f3)`` replaces ``M^-1 (f - n(nu))`` at every stage (wind,
    waves and the relative-velocity damping and Coriolis terms of the current),
    ``begin(t, psi, u, v, r)`` prepares the sample interval from its starting state. Same stage
    times, wrench hold and update as rk4_step.
    """
    x, y, psi = _vec3(eta, 'eta')
    u, v, r = _vec3(nu, 'nu')
    t1, t2, t3 = _vec3(tau, 'tau')
    t0 = float(t)
    hs = float(h) / int(substeps)
    half = 0.5 * hs
    sixth = hs / 6.0
    env.begin(t0, psi, u, v, r)
    accel = env.accel

    def wrench(time: float) -> tuple[float, float, float]:
        if disturbance is None:
            return t1, t2, t3
        d1, d2, d3 = _vec3(disturbance(time), 'disturbance(t)')
        return t1 + d1, t2 + d2, t3 + d3

    f_start = wrench(t0)
    for i in range(int(substeps)):
        ts = t0 + i * hs
        te = t0 + (i + 1) * hs
        f_mid = wrench(ts + half)
        f_end = wrench(te)
        c, s = math.cos(psi), math.sin(psi)
        kx1, ky1, kp1 = c * u - s * v, s * u + c * v, r
        ku1, kv1, kr1 = accel(ts, psi, u, v, r, *f_start)
        ps, us, vs, rs = psi + half * kp1, u + half * ku1, v + half * kv1, r + half * kr1
        c, s = math.cos(ps), math.sin(ps)
        kx2, ky2, kp2 = c * us - s * vs, s * us + c * vs, rs
        ku2, kv2, kr2 = accel(ts + half, ps, us, vs, rs, *f_mid)
        ps, us, vs, rs = psi + half * kp2, u + half * ku2, v + half * kv2, r + half * kr2
        c, s = math.cos(ps), math.sin(ps)
        kx3, ky3, kp3 = c * us - s * vs, s * us + c * vs, rs
        ku3, kv3, kr3 = accel(ts + half, ps, us, vs, rs, *f_mid)
        ps, us, vs, rs = psi + hs * kp3, u + hs * ku3, v + hs * kv3, r + hs * kr3
        c, s = math.cos(ps), math.sin(ps)
        kx4, ky4, kp4 = c * us - s * vs, s * us + c * vs, rs
        ku4, kv4, kr4 = accel(te, ps, us, vs, rs, *f_end)
        x += sixth * (kx1 + 2.0 * kx2 + 2.0 * kx3 + kx4)
        y += sixth * (ky1 + 2.0 * ky2 + 2.0 * ky3 + ky4)
        psi += sixth * (kp1 + 2.0 * kp2 + 2.0 * kp3 + kp4)
        u += sixth * (ku1 + 2.0 * ku2 + 2.0 * ku3 + ku4)
        v += sixth * (kv1 + 2.0 * kv2 + 2.0 * kv3 + kv4)
        r += sixth * (kr1 + 2.0 * kr2 + 2.0 * kr3 + kr4)
        f_start = f_end
    return np.array([x, y, psi]), np.array([u, v, r])
