"""An example observer plugin for vessel_formation: a discrete Luenberger observer.

The disturbance is modelled as a constant state beside the velocity (M nu_dot = tau - n(nu)
+ tau_d, tau_d_dot = 0). Each sample predicts the velocity with the estimate held and corrects
both states with the prediction error (the innovation) eps = nu_k - nu_pred::

    nu_pred = nu_hat + h M^-1 (tau - n(nu_{k-1}) + tau_hat)
    nu_hat  = nu_pred + a eps
    tau_hat = tau_hat + (b / h) M eps

With a = 1 - rho^2, b = (1 - rho)^2 and rho = exp(-omega h) the error dynamics (velocity
error, disturbance error) have a double pole at rho: critically damped, bandwidth omega
[rad/s] at every sample interval h. The estimate refers to the stamp (no lag compensation).

It uses only the public observer protocol (update / reset / estimate / gains) and
vessel_formation.observers.gain / ObserverPlugin: see docs/observer_plugins.md.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from vessel_formation.observers import ObserverPlugin, gain


@dataclass(frozen=True)
class LuenbergerGains:
    """Bandwidth of the critically damped observer."""

    omega: float = gain(2.0, unit='rad/s', description='observer bandwidth omega',
                        minimum=0.0, strict=True, tune=(0.05, 200.0))


class LuenbergerObserver:
    """Velocity + constant-disturbance Luenberger observer (see the module docstring)."""

    def __init__(self, model: Any, gains: LuenbergerGains, *,
                 lag_compensation: bool = True) -> None:
        self.model = model
        self.gains = gains
        self._M = np.asarray(model.M, dtype=float)
        self._M_inv = np.linalg.inv(self._M)
        self.reset()

    def reset(self) -> None:
        self._t: float | None = None
        self._nu: np.ndarray | None = None
        self._nu_hat = np.zeros(3)
        self._tau_hat = np.zeros(3)

    @property
    def estimate(self) -> np.ndarray:
        return self._tau_hat.copy()

    def update(self, stamp_s: float, nu: np.ndarray, tau: np.ndarray) -> np.ndarray:
        nu = np.asarray(nu, dtype=float)
        tau = np.asarray(tau, dtype=float)
        if not (math.isfinite(stamp_s) and np.all(np.isfinite(nu))):
            raise ValueError(f'non-finite sample rejected: stamp={stamp_s!r}, nu={nu}')
        if self._t is None:
            self._t, self._nu, self._nu_hat = float(stamp_s), nu.copy(), nu.copy()
            return self.estimate
        h = float(stamp_s) - self._t
        if h == 0.0:
            return self.estimate
        if h < 0.0:
            raise ValueError(f'stamp {stamp_s!r} s is older than the last one {self._t!r} s')
        if not np.all(np.isfinite(tau)):
            raise ValueError(f'non-finite wrench rejected: tau={tau}')
        rho = math.exp(-self.gains.omega * h)
        a, b = 1.0 - rho * rho, (1.0 - rho) ** 2
        n_prev = np.asarray(self.model.n(self._nu), dtype=float)
        nu_pred = self._nu_hat + h * (self._M_inv @ (tau - n_prev + self._tau_hat))
        innovation = nu - nu_pred
        self._nu_hat = nu_pred + a * innovation
        self._tau_hat = self._tau_hat + (b / h) * (self._M @ innovation)
        self._t, self._nu = float(stamp_s), nu.copy()
        return self.estimate


#: the object the entry point ``luenberger = vf_luenberger:PLUGIN`` names
PLUGIN = ObserverPlugin(LuenbergerGains, LuenbergerObserver,
                        'discrete critically damped Luenberger observer (example plugin)')
