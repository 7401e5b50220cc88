"""PID formation control over the communication graph.

Frames and errors (all in the world frame ``map``, x/y [m], heading psi [rad]):

* each vessel i has a desired offset delta_i (world frame, constant) from the formation
  centre, which follows the reference path eta_ref(t) through the leader;
* formation error, normalised by the vessel's in-degree so the gains mean the same for every
  vessel::

      e_i = ( b_i (eta_i - delta_i - eta_ref) + sum_j a_ij ((eta_i - delta_i) - (eta_j - delta_j)) )
            / (b_i + sum_j a_ij)

  with heading differences wrapped to [-pi, pi);
* its rate e_dot_i uses the measured rates eta_dot = J(psi) nu of the vessel and of its
  neighbours (from their odometry), never a finite difference, so there is no derivative kick;
* the PID acts in the world frame and is rotated into the body frame:
  tau_i = J(psi_i)^T (-Kp e_i - Ki integral(e_i) - Kd e_dot_i) [- tau_hat_i with feed-forward],
  then saturated per axis to |tau| <= tau_max. Anti-windup by conditional integration: the
  integrator is frozen whenever integrating would drive a saturated axis deeper into saturation.
"""
from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from vessel_formation.dynamics import J, ssa
from vessel_formation.errors import ConfigError
from vessel_formation.graph import CommGraph
from vessel_formation.validate import (as_bool, as_float, as_mapping, as_str, as_vector,
                                       check_keys)


# ------------------------------------------------------------------------------ reference

@dataclass(frozen=True)
class LineReference:
    """Straight-line reference for the formation centre: constant course and speed.

    eta_ref(t) = [x0 + U t cos(chi), y0 + U t sin(chi), chi]; speed 0 gives station keeping.
    """

    start: tuple[float, float]
    course_rad: float
    speed_m_s: float

    def at(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Reference pose [m, m, rad] and its rate [m/s, m/s, rad/s] at time t [s]."""
        c, s = math.cos(self.course_rad), math.sin(self.course_rad)
        U = self.speed_m_s
        eta = np.array([self.start[0] + U * t * c, self.start[1] + U * t * s, self.course_rad])
        return eta, np.array([U * c, U * s, 0.0])

    def to_config(self) -> dict[str, Any]:
        return {'type': 'line', 'start': list(self.start),
                'course_deg': math.degrees(self.course_rad), 'speed_m_s': self.speed_m_s}


def reference_from_config(cfg: Any, field: str = 'reference') -> LineReference:
    """``{type: line, start: [x, y], course_deg: float, speed_m_s: float >= 0}``."""
    cfg = as_mapping(cfg, field)
    check_keys(cfg, field, required=('type', 'start', 'course_deg', 'speed_m_s'))
    as_str(cfg['type'], f'{field}.type', choices=('line',))
    start = as_vector(cfg['start'], f'{field}.start', 2)
    return LineReference(start=(float(start[0]), float(start[1])),
                         course_rad=math.radians(as_float(cfg['course_deg'],
                                                          f'{field}.course_deg')),
                         speed_m_s=as_float(cfg['speed_m_s'], f'{field}.speed_m_s',
                                            min_value=0.0))


# ---------------------------------------------------------------------------------- gains

@dataclass(frozen=True)
class PidGains:
    """Per-axis PID gains on the world-frame error [x, y, psi] and body-frame wrench limits.

    kp [N/m, N/m, N m/rad], ki [N/(m s), ..., N m/(rad s)], kd [N s/m, ..., N m s/rad],
    tau_max [N, N, N m] (> 0; use a large number for "no limit"), feedforward: subtract the
    disturbance estimate from the command.
    """

    kp: np.ndarray
    ki: np.ndarray
    kd: np.ndarray
    tau_max: np.ndarray
    feedforward: bool = False

    def to_config(self) -> dict[str, Any]:
        return {'kp': self.kp.tolist(), 'ki': self.ki.tolist(), 'kd': self.kd.tolist(),
                'tau_max': self.tau_max.tolist(), 'feedforward': self.feedforward}


def pid_gains_from_config(cfg: Any, field: str = 'controller') -> PidGains:
    """Validate a controller block: non-negative gains, positive limits."""
    cfg = as_mapping(cfg, field)
    check_keys(cfg, field, required=('kp', 'ki', 'kd', 'tau_max'), optional=('feedforward',))
    vec = {}
    for key in ('kp', 'ki', 'kd', 'tau_max'):
        v = as_vector(cfg[key], f'{field}.{key}')
        for k, x in enumerate(v):
            if x < 0.0 or (key == 'tau_max' and x == 0.0):
                raise ConfigError(f'{field}.{key}[{k}]',
                                  'must be > 0' if key == 'tau_max' else 'must be >= 0',
                                  value=float(x))
        v.setflags(write=False)
        vec[key] = v
    ff = as_bool(cfg.get('feedforward', False), f'{field}.feedforward')
    return PidGains(feedforward=ff, **vec)


# ----------------------------------------------------------------------------- controller

@dataclass
class _PidState:
    integral: np.ndarray = field(default_factory=lambda: np.zeros(3))
    t: float | None = None
    command: np.ndarray = field(default_factory=lambda: np.zeros(3))


class FormationController:
    """One vessel's formation PID. Call :meth:`update` once per sample with fresh odometry."""

    def __init__(self, vessel: str, graph: CommGraph, offsets: Mapping[str, np.ndarray],
                 gains: PidGains, reference: LineReference) -> None:
        if vessel not in graph.vessels:
            raise ConfigError('vessel', f'not in the graph {list(graph.vessels)}', value=vessel)
        self.vessel = vessel
        self.gains = gains
        self.reference = reference
        self.neighbour_weights = graph.neighbours(vessel)
        self.b = graph.reference_gain(vessel)
        self.offsets = {v: np.asarray(offsets[v], dtype=float)
                        for v in [vessel, *self.neighbour_weights]}
        self._norm = self.b + sum(self.neighbour_weights.values())
        self._state = _PidState()

    @property
    def command(self) -> np.ndarray:
        """The last command [N, N, N m] (body frame)."""
        return self._state.command.copy()

    @property
    def integral(self) -> np.ndarray:
        """The integrated formation error [m s, m s, rad s]."""
        return self._state.integral.copy()

    def reset(self) -> None:
        self._state = _PidState()

    def error(self, t: float, eta: np.ndarray, nu: np.ndarray,
              neighbours: Mapping[str, tuple[np.ndarray, np.ndarray]]
              ) -> tuple[np.ndarray, np.ndarray]:
        """Formation error e_i and its rate (world frame), see the module docstring."""
        d_i = self.offsets[self.vessel]
        own = eta - d_i
        own_rate = J(eta[2]) @ nu
        e = np.zeros(3)
        e_dot = np.zeros(3)
        if self.b:
            eta_ref, eta_ref_dot = self.reference.at(t)
            diff = own - eta_ref
            diff[2] = ssa(diff[2])
            e += self.b * diff
            e_dot += self.b * (own_rate - eta_ref_dot)
        for j, a_ij in self.neighbour_weights.items():
            eta_j, nu_j = neighbours[j]
            diff = own - (eta_j - self.offsets[j])
            diff[2] = ssa(diff[2])
            e += a_ij * diff
            e_dot += a_ij * (own_rate - J(eta_j[2]) @ nu_j)
        return e / self._norm, e_dot / self._norm

    def update(self, t: float, eta: np.ndarray, nu: np.ndarray,
               neighbours: Mapping[str, tuple[np.ndarray, np.ndarray]],
               tau_hat: np.ndarray | None = None) -> np.ndarray:
        """Command [N, N, N m] applied from t until the next update.

        ``neighbours`` maps each neighbour to its (eta, nu) at the same stamp. dt = 0 returns
        the previous command; an older stamp or a non-finite input raises ``ValueError`` and
        leaves the state unchanged.
        """
        st = self._state
        values = [np.asarray(eta, float), np.asarray(nu, float)]
        values += [np.asarray(x, float) for pair in neighbours.values() for x in pair]
        if tau_hat is not None:
            values.append(np.asarray(tau_hat, float))
        if not math.isfinite(t) or not all(np.all(np.isfinite(x)) for x in values):
            raise ValueError(f'{self.vessel}: non-finite input rejected at t={t!r}')
        missing = set(self.neighbour_weights) - set(neighbours)
        if missing:
            raise ValueError(f'{self.vessel}: missing neighbour odometry {sorted(missing)}')
        if st.t is not None:
            if t == st.t:
                return self.command
            if t < st.t:
                raise ValueError(f'{self.vessel}: stamp {t!r} s older than last {st.t!r} s')
        g = self.gains
        e, e_dot = self.error(t, np.asarray(eta, float), np.asarray(nu, float), neighbours)
        R_T = J(float(eta[2])).T

        def body_command(integral: np.ndarray) -> np.ndarray:
            tau = R_T @ (-(g.kp * e) - g.ki * integral - g.kd * e_dot)
            if g.feedforward and tau_hat is not None:
                tau = tau - np.asarray(tau_hat, float)
            return tau

        integral = st.integral
        if st.t is not None:
            candidate = st.integral + (t - st.t) * e
            unsat = body_command(candidate)
            over = np.abs(unsat) > g.tau_max
            deeper = np.abs(unsat) > np.abs(body_command(st.integral))
            integral = st.integral if np.any(over & deeper) else candidate
        tau = np.clip(body_command(integral), -g.tau_max, g.tau_max)
        self._state = _PidState(integral=integral, t=float(t), command=tau)
        return tau.copy()
