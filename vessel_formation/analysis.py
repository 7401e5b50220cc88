"""Metrics of a recorded run, from the bag alone (the object ``report --json`` prints)."""
from __future__ import annotations

import copy
from typing import Any

import numpy as np

from vessel_formation.bag import RunBag
from vessel_formation.metrics import (
    DEFAULT_SS_START_S,
    DEFAULT_TOL_N,
    estimation_metrics,
    formation_metrics,
)


def format_metric(x: Any, spec: str) -> str:
    """A metric for tables: ``spec`` 's' for times (``never`` when None), else errors."""
    if x is None:
        return 'never' if spec == 's' else '-'
    return format(x, '.3f' if spec == 's' else '.3e')


def scenario_config(run: RunBag) -> dict[str, Any] | None:
    """The effective scenario recorded in the bag, as plain data (None if absent); a copy of
    the bag's parsed scenario (:attr:`RunBag.scenario_cfg`), the caller's to change."""
    cfg = run.scenario_cfg
    return copy.deepcopy(cfg) if isinstance(cfg, dict) else None


def effective_disturbance(track: Any) -> np.ndarray | None:
    """tau_d + tau_applied - tau [N, N, N m]: the disturbance an observer fed the commanded
    wrench should estimate (None without an applied wrench on the odometry stamps)."""
    if track.tau_applied is None or track.tau is None or track.tau_d is None:
        return None
    n = track.stamp_ns.size
    roles = ('control_wrench', 'disturbance_true', 'applied_wrench')
    if any(not np.array_equal(track.stamps(r), track.stamp_ns) for r in roles) or n == 0:
        return None
    return track.tau_d + track.tau_applied - track.tau


def _rate_from_stamps(stamps_ns: np.ndarray) -> float | None:
    if stamps_ns.size < 2:
        return None
    return float(1e9 / np.median(np.diff(stamps_ns)))


def run_report(run: RunBag, *, tol: float | None = None,
               ss_start_s: float | None = None) -> dict[str, Any]:
    """``{"vessels": {name: {...metrics}}, "formation": {...}}`` for one bag.

    Settings not given come from the recorded scenario, else the defaults (tol 1e-3 N,
    steady state from 10 s). A vessel without truth or estimate gets null metrics. Times
    (t_s, the steady-state start) count from the vessel's first odometry stamp: 0 in the
    project's bags, a clock reading (e.g. 1.7e18 ns) in a real vessel's.
    """
    cfg = scenario_config(run) or {}
    run_cfg = cfg.get('scenario', {})
    metrics_cfg = run_cfg.get('metrics', {})
    tol = tol if tol is not None else float(metrics_cfg.get('tol_n', DEFAULT_TOL_N))
    ss_start_s = (ss_start_s if ss_start_s is not None
                  else float(metrics_cfg.get('ss_start_s', DEFAULT_SS_START_S)))
    vessels_cfg = cfg.get('vessels', {})
    out: dict[str, Any] = {'bag': str(run.path), 'tol_n': tol, 'ss_start_s': ss_start_s,
                           'vessels': {}, 'formation': None}
    for name, track in run.tracks.items():
        vcfg = vessels_cfg.get(name, {})
        entry: dict[str, Any] = {
            'observer': (vcfg.get('observer') or {}).get('method'),
            'rate_hz': run_cfg.get('rate_hz') or _rate_from_stamps(track.stamp_ns),
            'samples': int(track.stamp_ns.size),
        }
        keys = ('t_s', 't_s_paper', 'rms_all', 'rms_ss', 'max_ss')
        t0 = int(track.stamp_ns[0]) if track.stamp_ns.size else 0
        entry.update(dict.fromkeys(keys))
        if track.tau_hat is not None and track.tau_d is not None:
            # compare sample by sample where both exist (a repaired or foreign bag may hold
            # them on different stamps)
            common, i_hat, i_d = np.intersect1d(track.stamps('disturbance_estimate'),
                                                track.stamps('disturbance_true'),
                                                return_indices=True)
            entry['compared_samples'] = int(common.size)
            if common.size:
                m = estimation_metrics((common - t0) / 1e9, track.tau_hat[i_hat], track.tau_d[i_d],
                                       tol=tol, ss_start_s=ss_start_s).to_dict()
                entry.update({k: m[k] for k in keys})
            eff = effective_disturbance(track)
            if eff is not None:
                # at sea with thrusters: the observer (fed the commanded wrench) sees the
                # truth plus what the thrusters failed to deliver (docs/sea_state.md)
                m = estimation_metrics((track.stamp_ns - t0) / 1e9, track.tau_hat, eff, tol=tol,
                                       ss_start_s=ss_start_s).to_dict()
                entry['vs_effective'] = {k: m[k] for k in keys}
        out['vessels'][name] = entry
    graph = cfg.get('graph') or {}
    leader = graph.get('leader')
    if leader in run.tracks and all(v in vessels_cfg for v in run.tracks):
        offsets = {v: np.array(vessels_cfg[v]['offset_m'], dtype=float) for v in run.tracks}
        stamps = run.tracks[leader].stamp_ns
        if all(np.array_equal(t.stamp_ns, stamps) for t in run.tracks.values()):
            out['formation'] = formation_metrics(
                (stamps - stamps[0]) / 1e9, {v: t.eta for v, t in run.tracks.items()}, offsets,
                leader,
                ss_start_s=ss_start_s)
    return out
