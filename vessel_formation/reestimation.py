"""Offline re-estimation: run any observer of the core over recorded tracks (no ROS).

At each odometry stamp t_k an observer takes the velocity nu_k and the mean of the wrench
applied over (t_{k-1}, t_k] (see :mod:`vessel_formation.observers`). A recorded command
stamped t_j is the wrench applied from t_j until the next command (zero-order hold), so that
mean is an exact piecewise integral (:func:`interval_means`). In the project's own bags the
commands carry the odometry stamps, the mean over (t_{k-1}, t_k] is exactly the command
stamped t_{k-1}, and :func:`reestimate_track` does the arithmetic of
:class:`vessel_formation.lockstep.ObserverEngine` in the same order: re-estimating a bag with
the observer and gains it was recorded with gives the recorded estimates bit for bit.

Samples before the first command: the observer starts (chi(0) = nu(0), estimate 0) at the
first odometry sample at or after the first command stamp; the estimate is 0 before it.
After the last command, the last command holds.

:func:`plan_reestimation` decides, per vessel, the model (from ``--model``, else the scenario
recorded in the bag), the observer and its gains, and the scenario text the output bag
records; :func:`reestimate_run` produces the output tracks.
"""
from __future__ import annotations

import bisect
import copy
import re
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from vessel_formation.analysis import scenario_config
from vessel_formation.bag import RunBag, VesselTrack
from vessel_formation.errors import ConfigError
from vessel_formation.lockstep import stamp_to_s
from vessel_formation.metrics import DEFAULT_SS_START_S, DEFAULT_TOL_N
from vessel_formation.models import PRESETS, VesselModel, model_from_config, model_to_config
from vessel_formation.observers import (
    GainsFile,
    ObserverMethod,
    gains_from_config,
    gains_to_config,
    make_observer,
    parse_method,
)
from vessel_formation.scenario import Scenario, scenario_from_config

__all__ = ['REESTIMATE_KEY', 'TOPIC_ROLES', 'ReestimationPlan', 'VesselPlan', 'first_nonfinite',
           'interval_means', 'mean_wrench', 'model_from_arg', 'parse_models', 'parse_topics',
           'plan_reestimation',
           'reestimate_run', 'reestimate_track']

#: top-level key of the description recorded in re-estimated bags that had no full scenario
REESTIMATE_KEY = 'reestimate'

Progress = Callable[[int, int], None]


#: ``--topic VESSEL:ROLE=TOPIC`` role names (short forms of the issue, and the bag roles)
TOPIC_ROLES = {'odom': 'odom', 'wrench': 'control_wrench', 'control_wrench': 'control_wrench',
               'truth': 'disturbance_true', 'disturbance_true': 'disturbance_true'}
_VESSEL_RE = re.compile(r'[A-Za-z][A-Za-z0-9_]*')


def parse_topics(items: Sequence[str]) -> dict[str, dict[str, str]] | None:
    """``VESSEL:ROLE=TOPIC`` items -> ``{vessel: {role: topic}}`` (None if none given)."""
    if not items:
        return None
    out: dict[str, dict[str, str]] = {}
    for item in items:
        head, sep, name = item.partition('=')
        vessel, colon, role = head.partition(':')
        if not sep or not colon or not vessel or not role or not name:
            raise ConfigError('--topic', 'expected VESSEL:ROLE=TOPIC', value=item)
        if not _VESSEL_RE.fullmatch(vessel):
            raise ConfigError(f'--topic {vessel}:{role}', 'vessel names must match '
                              '[A-Za-z][A-Za-z0-9_]* (they name the output topics)',
                              value=vessel)
        if role not in TOPIC_ROLES:
            raise ConfigError(f'--topic {vessel}:{role}', 'unknown role; expected one of '
                              'odom, wrench, truth', value=role)
        if not name.startswith('/'):
            raise ConfigError(f'--topic {vessel}:{role}', 'must be an absolute topic name',
                              value=name)
        out.setdefault(vessel, {})[TOPIC_ROLES[role]] = name
    return out



# ---------------------------------------------------------------------------- wrench means

def interval_means(ctrl_stamps_ns: np.ndarray, tau: np.ndarray,
                   stamps_ns: np.ndarray) -> np.ndarray:
    """Mean zero-order-held wrench over each interval (t_{k-1}, t_k] of ``stamps_ns``.

    ``ctrl_stamps_ns`` (M,) strictly increasing [ns] and ``tau`` (M, 3): the command stamped
    t_j applies from t_j until t_{j+1} (the last one holds). Returns (N - 1, 3). An interval
    covered by a single command gets that command exactly (no arithmetic); otherwise the
    integral is summed piece by piece with integer-nanosecond widths. Raises ``ValueError``
    if an interval starts before the first command or the stamps are not increasing.
    """
    cs = np.asarray(ctrl_stamps_ns, dtype=np.int64)
    tau = np.asarray(tau, dtype=np.float64)
    ts = np.asarray(stamps_ns, dtype=np.int64)
    if cs.ndim != 1 or tau.shape != (cs.size, 3):
        raise ValueError(f'need (M,) command stamps and (M, 3) wrenches, got {cs.shape} and '
                         f'{tau.shape}')
    if ts.size < 2:
        return np.zeros((0, 3))
    if np.any(np.diff(ts) <= 0) or np.any(np.diff(cs) <= 0):
        raise ValueError('stamps must be strictly increasing')
    if cs.size == 0 or ts[0] < cs[0]:
        raise ValueError(f'the interval from {int(ts[0])} ns starts before the first command'
                         + (f' ({int(cs[0])} ns)' if cs.size else ' (there is none)'))
    t0, t1 = ts[:-1], ts[1:]
    j0 = np.searchsorted(cs, t0, side='right') - 1      # the command in force at t0
    j1 = np.searchsorted(cs, t1, side='left')           # commands j0 .. j1-1 act in between
    count = j1 - j0
    out = tau[j0].copy()
    multi = np.flatnonzero(count > 1)
    if multi.size:
        n = count[multi]
        first = np.zeros(n.size, dtype=np.int64)
        np.cumsum(n[:-1], out=first[1:])
        # piece p of interval i is command j0[i] + (p - first[i])
        j = np.repeat(j0[multi] - first, n) + np.arange(int(n.sum()))
        lo = np.maximum(cs[j], np.repeat(t0[multi], n))
        nxt = np.append(cs, np.iinfo(np.int64).max)[j + 1]
        hi = np.minimum(nxt, np.repeat(t1[multi], n))
        width = (hi - lo).astype(np.float64)
        sums = np.add.reduceat(width[:, None] * tau[j], first, axis=0)
        out[multi] = sums / (t1[multi] - t0[multi]).astype(np.float64)[:, None]
    return out


def mean_wrench(ctrl_stamps_ns: Sequence[int] | np.ndarray, tau: Any, t0_ns: int,
                t1_ns: int) -> np.ndarray:
    """Mean of the zero-order-held command series over (t0, t1] [N, N, N m].

    The command stamped t_j applies from t_j until the next stamp; ``ctrl_stamps_ns`` must
    be strictly increasing (not checked here) and ``tau`` has one row of 3 per stamp. The
    arithmetic of :func:`interval_means`, bit for bit (tested): one command covering the
    interval is returned as is (found without numpy: the live observer's per-sample path,
    :mod:`vessel_formation.pairing`, mostly takes this branch); otherwise
    :func:`interval_means` integrates the commands acting in the interval.
    """
    if not t1_ns > t0_ns:
        raise ValueError(f'empty interval ({t0_ns}, {t1_ns}] ns')
    cs = ctrl_stamps_ns.tolist() if isinstance(ctrl_stamps_ns, np.ndarray) else ctrl_stamps_ns
    t0, t1 = int(t0_ns), int(t1_ns)
    j0 = bisect.bisect_right(cs, t0) - 1              # the command in force at t0
    if j0 < 0:
        raise ValueError(f'the interval from {t0} ns starts before the first command'
                         + (f' ({int(cs[0])} ns)' if len(cs) else ' (there is none)'))
    j1 = bisect.bisect_left(cs, t1)                   # commands j0 .. j1-1 act in between
    if j1 - j0 == 1:
        return np.array(tau[j0], dtype=np.float64)
    return interval_means(np.array(cs[j0:j1], dtype=np.int64),
                          np.array(tau[j0:j1], dtype=np.float64), np.array([t0, t1]))[0]


# ---------------------------------------------------------------------------- one track

def reestimate_track(model: VesselModel, track: VesselTrack, method: ObserverMethod | str,
                     gains: Any = None, lag_compensation: bool = True, *,
                     progress: Progress | None = None) -> np.ndarray:
    """The estimates (N, 3) [N, N, N m] of ``method`` at every odometry stamp of ``track``.

    ``gains`` is a gains dataclass or mapping (None: the paper's defaults). Needs the track's
    velocity and control wrench (with its own stamps, if they differ). ``progress(done,
    total)`` is called about every 1 % of the samples.
    """
    if track.nu is None or track.tau is None:
        raise ValueError('the track needs odometry (nu) and the control wrench (tau)')
    stamps = np.asarray(track.stamp_ns, dtype=np.int64)
    n = stamps.size
    ctrl = track.stamps('control_wrench')
    observer = make_observer(method, model, gains, lag_compensation=lag_compensation)
    out = np.zeros((n, 3))
    k0 = int(np.searchsorted(stamps, ctrl[0], side='left')) if ctrl.size else n
    if k0 >= n:
        raise ValueError('no odometry sample at or after the first command')
    means = interval_means(ctrl, track.tau, stamps[k0:])
    times = [stamp_to_s(s) for s in stamps[k0:].tolist()]
    update = observer.update
    out[k0] = update(times[0], track.nu[k0], np.zeros(3))
    every = max(1, n // 100)
    steps = zip(times[1:], track.nu[k0 + 1:], means, strict=True)
    for i, (t, nu, tau) in enumerate(steps, start=k0 + 1):
        out[i] = update(t, nu, tau)
        if progress is not None and i % every == 0:
            progress(i, n)
    if progress is not None:
        progress(n, n)
    return out


# ---------------------------------------------------------------------------- a whole bag

@dataclass(frozen=True)
class VesselPlan:
    """How one vessel is re-estimated."""

    model: VesselModel
    method: ObserverMethod
    gains: Any


@dataclass(frozen=True)
class ReestimationPlan:
    """Per-vessel plans, the lag-compensation setting and the output bag's scenario text."""

    vessels: dict[str, VesselPlan]
    lag_compensation: bool
    scenario_yaml: str
    warnings: tuple[str, ...] = ()


def model_from_arg(vessel: str, value: str, *, field: str | None = None) -> VesselModel:
    """``--model VESSEL=PRESET|FILE``: a preset name or a model YAML file (errors name
    ``field``, default ``--model VESSEL``)."""
    where = field or f'--model {vessel}'
    if value in PRESETS:
        return model_from_config(value, field=where)
    if not Path(value).expanduser().is_file():
        raise ConfigError(where, f'neither a model preset ({", ".join(sorted(PRESETS))}) '
                          'nor an existing model file', value=value)
    return model_from_config({'file': value}, field=where)


def parse_models(items: Sequence[str]) -> dict[str, VesselModel]:
    """``VESSEL=PRESET|FILE`` items -> ``{vessel: VesselModel}``."""
    models = {}
    for item in items:
        vessel, sep, value = item.partition('=')
        if not sep or not vessel or not value:
            raise ConfigError('--model', 'expected VESSEL=PRESET|FILE', value=item)
        models[vessel] = model_from_arg(vessel, value)
    return models


def _recorded(run: RunBag) -> tuple[Scenario | None, dict[str, Any] | None]:
    """The bag's scenario, parsed: (full scenario, None), (None, minimal description) or
    (None, None) when the bag records none."""
    if not run.scenario_yaml:
        return None, None
    cfg = scenario_config(run)
    if isinstance(cfg, dict) and REESTIMATE_KEY in cfg and 'graph' not in cfg:
        return None, cfg
    try:
        source = f'{run.path} (recorded scenario)'
        return scenario_from_config(copy.deepcopy(run.scenario_cfg), source=source), None
    except ConfigError as err:
        raise ConfigError(err.field, f'{err.problem} (the scenario recorded in the bag does '
                          'not validate with this version)', source=err.source) from err


def _minimal_observer(desc: Mapping[str, Any], vessel: str) -> tuple[str | None, dict]:
    obs = ((desc.get('vessels') or {}).get(vessel) or {}).get('observer') or {}
    if not isinstance(obs, Mapping):
        return None, {}
    gains = {k: v for k, v in obs.items() if k != 'method'}
    return obs.get('method'), gains


def plan_reestimation(run: RunBag, *, method: str | None = None,
                      params: Mapping[str, Any] | None = None,
                      models: Mapping[str, VesselModel] | None = None,
                      lag_compensation: bool | None = None,
                      gains_file: GainsFile | None = None) -> ReestimationPlan:
    """Decide model, observer and gains of every vessel of ``run``.

    Models: ``models[vessel]`` if given, else the scenario recorded in the bag; a vessel with
    neither is a :class:`ConfigError` naming it. Observer: ``method`` for every vessel, else
    the one the bag records. Gains: the vessel's recorded gains when the method is the one it
    was recorded with, else the recorded scenario's gains of that method, else the
    defaults (the paper's); ``gains_file`` (``--gains``, e.g. from ``tune``) gives its
    observer and each vessel's gains instead (every vessel must be in it); ``params``
    override them (``--param``). Lag compensation: the
    given value, else the recorded setting, else on.
    """
    models = dict(models or {})
    params = dict(params or {})
    for vessel in models:
        if vessel not in run.tracks:
            raise ConfigError(f'--model {vessel}', 'no such vessel in the bag (vessels: '
                              f'{", ".join(run.tracks)})', value=vessel)
    scenario, desc = _recorded(run)
    full = scenario is not None and all(v in scenario.vessels for v in run.tracks)
    if lag_compensation is None:
        if scenario is not None:
            lag_compensation = scenario.lag_compensation
        elif desc is not None:
            lag_compensation = bool((desc.get(REESTIMATE_KEY) or {}).get('lag_compensation',
                                                                          True))
        else:
            lag_compensation = True
    wanted = parse_method(method, '--observer') if method else None
    if gains_file is not None:
        if wanted is not None and wanted != gains_file.method:
            raise ConfigError('--observer', f'differs from the observer of --gains '
                              f'{gains_file.source} ({gains_file.method.value})', value=method)
        wanted = gains_file.method
        missing = [v for v in run.tracks if v not in gains_file.vessels]
        if missing:
            raise ConfigError('--gains', f'{gains_file.source}: has no gains for vessel(s) '
                              f'{", ".join(missing)} of the bag (it has '
                              f'{", ".join(gains_file.vessels)})')
    plans: dict[str, VesselPlan] = {}
    for vessel in run.tracks:
        spec = scenario.vessels.get(vessel) if scenario is not None else None
        rec_method: ObserverMethod | None = spec.observer if spec is not None else None
        rec_gains: Any = spec.gains if spec is not None else None
        if spec is None and desc is not None:
            name, gains = _minimal_observer(desc, vessel)
            if name:
                rec_method = parse_method(name, f'(recorded) vessels.{vessel}.observer.method')
                rec_gains = gains_from_config(rec_method, gains,
                                              f'(recorded) vessels.{vessel}.observer')
        if vessel in models:
            model = models[vessel]
        elif spec is not None:
            model = spec.model
        elif desc is not None and ((desc.get('vessels') or {}).get(vessel) or {}).get('model'):
            model = model_from_config(desc['vessels'][vessel]['model'],
                                      field=f'(recorded) vessels.{vessel}.model')
        else:
            raise ConfigError(f'--model {vessel}', 'required: the bag records no model for '
                              f'vessel {vessel} (give --model {vessel}=PRESET|FILE, presets: '
                              f'{", ".join(sorted(PRESETS))})')
        m = wanted or rec_method
        if m is None:
            raise ConfigError('--observer', f'required: the bag records no observer for '
                              f'vessel {vessel}')
        if gains_file is not None:
            base = gains_to_config(gains_file.vessels[vessel])
        elif m == rec_method and rec_gains is not None:
            base = gains_to_config(rec_gains)
        elif scenario is not None:
            base = gains_to_config(scenario.observer_gains[m])
        else:
            base = gains_to_config(gains_from_config(m, None))
        try:
            gains = gains_from_config(m, {**base, **params}, '--param')
        except ConfigError as err:
            raise ConfigError(err.field, f'{err.problem} (observer {m.value})',
                              **({'value': err.value} if err.value is not None else {})) from err
        plans[vessel] = VesselPlan(model=model, method=m, gains=gains)
    if full:
        assert scenario is not None
        vessels = {**scenario.vessels}
        for vessel, p in plans.items():
            vessels[vessel] = replace(vessels[vessel], model=p.model, observer=p.method,
                                      gains=p.gains)
        out = replace(scenario, vessels=vessels,
                      lag_compensation=bool(lag_compensation)).with_overrides()
        return ReestimationPlan(plans, bool(lag_compensation), out.to_yaml(), out.warnings)
    text = _minimal_yaml(run, plans, bool(lag_compensation), scenario, desc)
    return ReestimationPlan(plans, bool(lag_compensation), text)


def _minimal_yaml(run: RunBag, plans: Mapping[str, VesselPlan], lag: bool,
                  scenario: Scenario | None, desc: Mapping[str, Any] | None) -> str:
    """What a re-estimated bag records when the input had no (complete) scenario: enough for
    ``report`` (observer per vessel, metrics settings) and for re-estimating it again."""
    if scenario is not None:
        tol, ss = scenario.tol_n, scenario.ss_start_s
    else:
        metrics = ((desc or {}).get('scenario') or {}).get('metrics') or {}
        tol = float(metrics.get('tol_n', DEFAULT_TOL_N))
        ss = float(metrics.get('ss_start_s', DEFAULT_SS_START_S))
    cfg = {
        REESTIMATE_KEY: {'note': 'written by `ros2 run vessel_formation reestimate`; not a '
                                 'scenario file (the input bag recorded no complete scenario)',
                         'source_bag': str(run.path), 'lag_compensation': lag},
        'scenario': {'name': f'reestimate of {Path(run.path).name}', 'lag_compensation': lag,
                     'metrics': {'tol_n': tol, 'ss_start_s': ss}},
        'vessels': {v: {'model': model_to_config(p.model),
                        'observer': {'method': p.method.value, **gains_to_config(p.gains)}}
                    for v, p in plans.items()},
    }
    return yaml.safe_dump(cfg, sort_keys=False)


def _track_job(model: VesselModel, track: VesselTrack, method: ObserverMethod, gains: Any,
               lag: bool) -> np.ndarray:
    return reestimate_track(model, track, method, gains, lag)


def reestimate_run(run: RunBag, plan: ReestimationPlan, *, progress: Progress | None = None,
                   jobs: int = 1) -> dict[str, VesselTrack]:
    """Output tracks: each vessel's odometry, control wrench and truth (where recorded, with
    their own stamps) and the new estimates at the odometry stamps.

    ``jobs`` > 1 re-estimates that many vessels at once in worker processes (vessels are
    independent; the numbers are the same bit for bit).
    """
    total = sum(t.stamp_ns.size for t in run.tracks.values())
    estimates: dict[str, np.ndarray] = {}
    if jobs > 1 and len(run.tracks) > 1:
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor

        done = 0
        context = multiprocessing.get_context('fork' if 'fork' in
                                              multiprocessing.get_all_start_methods()
                                              else 'spawn')
        with ProcessPoolExecutor(max_workers=min(jobs, len(run.tracks)),
                                 mp_context=context) as pool:
            futures = {v: pool.submit(_track_job, plan.vessels[v].model, t,
                                      plan.vessels[v].method, plan.vessels[v].gains,
                                      plan.lag_compensation) for v, t in run.tracks.items()}
            for vessel, future in futures.items():
                estimates[vessel] = future.result()
                done += run.tracks[vessel].stamp_ns.size
                if progress is not None:
                    progress(done, total)
    else:
        done = 0
        for vessel, track in run.tracks.items():
            p = plan.vessels[vessel]
            step: Progress | None = None
            if progress is not None:
                def step(k: int, n: int, base: int = done) -> None:
                    progress(base + k, total)
            estimates[vessel] = reestimate_track(p.model, track, p.method, p.gains,
                                                 plan.lag_compensation, progress=step)
            done += track.stamp_ns.size
    out: dict[str, VesselTrack] = {}
    for vessel, track in run.tracks.items():
        role_stamps = {r: s for r, s in track.role_stamps.items()
                       if r in ('control_wrench', 'disturbance_true')}
        out[vessel] = VesselTrack(stamp_ns=track.stamp_ns, eta=track.eta, nu=track.nu,
                                  tau=track.tau, tau_d=track.tau_d, tau_hat=estimates[vessel],
                                  role_stamps=role_stamps)
    return out


def first_nonfinite(values: np.ndarray) -> int | None:
    """Index of the first row with a NaN or infinity (None if all finite)."""
    bad = np.flatnonzero(~np.isfinite(values).all(axis=1))
    return int(bad[0]) if bad.size else None

