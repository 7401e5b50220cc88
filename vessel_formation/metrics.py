"""Estimation and formation metrics (the paper's (46) and Table I, made explicit).

With e_k = tau_hat(t_k) - tau_d(t_k) and ||.|| the Euclidean norm over the three axes:

* ``t_s``       the time after which ||e|| stays <= tol (tol = 1e-3 N by default): the stamp
                of the last sample with ||e|| > tol; 0 if no sample exceeds it; ``None`` if the
                last sample still exceeds it (never settled within the run).
* ``rms_all``   ||e||_R of (46), sqrt(sum_k ||e_k||^2 / N) over the whole run.
* ``rms_ss``    the same over the steady state t >= t_ss (10 s by default).
* ``max_ss``    max_k ||e_k|| over the steady state.
* ``t_s_paper`` the paper's ||t_s||: the time after which ||e|| <= ||e||_R (= ``rms_all``).
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass

import numpy as np

DEFAULT_TOL_N = 1e-3
DEFAULT_SS_START_S = 10.0


def _as_series(t: np.ndarray, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    t = np.asarray(t, dtype=float)
    x = np.asarray(x, dtype=float)
    if t.ndim != 1 or x.shape[0] != t.shape[0] or t.shape[0] == 0:
        raise ValueError(f'series shapes do not match: t {t.shape}, values {x.shape}')
    return t, x


def settling_time(t: np.ndarray, err_norm: np.ndarray, tol: float) -> float | None:
    """Stamp of the last sample with err_norm > tol (0.0 if none; None if the last one is)."""
    t, err_norm = _as_series(t, err_norm)
    over = np.flatnonzero(~(err_norm <= tol))      # NaN counts as not settled
    if over.size == 0:
        return 0.0
    if over[-1] == t.size - 1:
        return None
    return float(t[over[-1]])


def rms(x: np.ndarray) -> float:
    """Root mean square of a norm series (nan for an empty one)."""
    x = np.asarray(x, dtype=float)
    return float(np.sqrt(np.mean(x * x))) if x.size else float('nan')


@dataclass(frozen=True)
class EstimationMetrics:
    """Per-vessel estimation metrics; see the module docstring for the definitions."""

    t_s: float | None
    t_s_paper: float | None
    rms_all: float
    rms_ss: float | None        # None when the run ends before the steady-state window
    max_ss: float | None
    tol: float
    ss_start_s: float

    def to_dict(self) -> dict[str, float | None]:
        return asdict(self)


def estimation_metrics(t: np.ndarray, tau_hat: np.ndarray, tau_d: np.ndarray, *,
                       tol: float = DEFAULT_TOL_N,
                       ss_start_s: float = DEFAULT_SS_START_S) -> EstimationMetrics:
    """Metrics of an estimate series against the true disturbance, both (N, 3)."""
    t, tau_hat = _as_series(t, tau_hat)
    _, tau_d = _as_series(t, tau_d)
    e = np.linalg.norm(tau_hat - tau_d, axis=1)
    ss = e[t >= ss_start_s]
    r_all = rms(e)
    return EstimationMetrics(
        t_s=settling_time(t, e, tol),
        t_s_paper=settling_time(t, e, r_all),
        rms_all=r_all,
        rms_ss=rms(ss) if ss.size else None,
        max_ss=float(ss.max()) if ss.size else None,
        tol=tol, ss_start_s=ss_start_s)


def formation_errors(eta: Mapping[str, np.ndarray], offsets: Mapping[str, np.ndarray],
                     leader: str) -> dict[str, np.ndarray]:
    """Position error [m] of each follower from its slot relative to the leader.

    ||(p_i - delta_i) - (p_leader - delta_leader)|| per sample, world frame, x-y only.
    """
    base = eta[leader][:, :2] - np.asarray(offsets[leader])[:2]
    return {v: np.linalg.norm(eta[v][:, :2] - np.asarray(offsets[v])[:2] - base, axis=1)
            for v in eta if v != leader}


def formation_metrics(t: np.ndarray, eta: Mapping[str, np.ndarray],
                      offsets: Mapping[str, np.ndarray], leader: str, *,
                      ss_start_s: float = DEFAULT_SS_START_S) -> dict[str, object]:
    """Formation-keeping summary: per follower rms/max over the steady state (None if the run
    ends before it), final error."""
    t = np.asarray(t, dtype=float)
    errs = formation_errors(eta, offsets, leader)
    mask = t >= ss_start_s
    per = {v: {'rms_ss_m': rms(e[mask]) if mask.any() else None,
               'max_ss_m': float(e[mask].max()) if mask.any() else None,
               'final_m': float(e[-1])} for v, e in errs.items()}
    values = [p['rms_ss_m'] for p in per.values() if p['rms_ss_m'] is not None]
    worst = max(values) if values else None
    return {'leader': leader, 'ss_start_s': ss_start_s, 'rms_ss_m_worst': worst,
            'vessels': per}


def rms_over(values: Sequence[float | None]) -> float | None:
    """||t_s||_RMS across vessels (None if any vessel never settled)."""
    if any(v is None for v in values):
        return None
    arr = np.asarray(values, dtype=float)
    return float(np.sqrt(np.mean(arr * arr)))
