"""Observer gains from a bag without ground truth: the criterion and the search of ``tune``.

ROS-free; never touches a true disturbance (the tracks it gets have none: ``tune`` reads only
odometry and the applied control wrench). See docs/tuning.md for the reasoning.

Criterion (equation error of a held estimate, k steps ahead). Every interval (t_{j-1}, t_j]
of the recorded run gives the measurement the observers share
(:mod:`vessel_formation.observers`)::

    d_bar_j = M (nu_j - nu_{j-1}) / h_j - tau_j + (n(nu_{j-1}) + n(nu_j)) / 2

an unbiased but very noisy (noise ~ sqrt(2) M sigma / h) sample of the disturbance averaged
over the interval. The estimate published at t_k, held constant, predicts the velocity over
the next H intervals; its prediction error is, to first order, (H h / M) times

    r_k = tau_hat_k - D_k,   D_k = the h-weighted mean of d_bar_j, j = k+2 ... k+1+H

i.e. of the velocity change nu_{k+1+H} - nu_{k+1} with the model terms and the recorded wrench
taken out. The window starts one sample after t_k, so its velocity noise is independent of
everything the estimate has seen: E||r_k||^2 = E||tau_hat_k - tau_d(t_k + s)||^2 + (noise of
D, the same for every gain set) + O(variation of tau_d within the window), s = (1 + H/2) h.
Minimising the mean of ||r_k||^2 therefore minimises the estimate's error against the
disturbance s seconds ahead: the truth-free stand-in for the steady-state error.

Samples before ``warmup_s`` are left out (the observer's transient). The rest is cut into
``blocks`` equal time blocks; the score of a gain set is the mean over blocks, and
``cv_score`` is its leave-one-block-out estimate (the held-out block's score of the gain set
chosen on the others; it is not used for the choice, it says how stable the choice is).

Search: a grid, logarithmic in each tunable gain over its range (the registration's
``tune`` ranges), with about half the budget, then what is left on a finer logarithmic grid
one coarse step either side of the best point (nearest points first). The budget counts gain sets
per vessel.
"""
from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from vessel_formation.bag import VesselTrack
from vessel_formation.errors import ConfigError
from vessel_formation.models import VesselModel
from vessel_formation.observers import gains_from_config, gains_to_config, observer_plugin
from vessel_formation.reestimation import interval_means, reestimate_track

DEFAULT_HORIZON_S = 0.2
DEFAULT_WARMUP_S = 10.0
DEFAULT_BLOCKS = 5
DEFAULT_BUDGET = 50


@dataclass(frozen=True)
class Criterion:
    """Settings of the truth-free criterion (see the module docstring)."""

    horizon_s: float = DEFAULT_HORIZON_S     # H h: the prediction horizon [s]
    warmup_s: float = DEFAULT_WARMUP_S       # samples before this time (from the start) skipped
    blocks: int = DEFAULT_BLOCKS             # time blocks of the cross-validation

    def __post_init__(self) -> None:
        if not (math.isfinite(self.horizon_s) and self.horizon_s > 0):
            raise ConfigError('--horizon', 'must be > 0 s', value=self.horizon_s)
        if not (math.isfinite(self.warmup_s) and self.warmup_s >= 0):
            raise ConfigError('--warmup', 'must be >= 0 s', value=self.warmup_s)
        if self.blocks < 2:
            raise ConfigError('--blocks', 'must be an integer >= 2', value=self.blocks)

    def min_duration_s(self, period_s: float) -> float:
        """The shortest bag the criterion accepts [s]: the warm-up, then ``blocks`` blocks of
        two horizons each, plus one horizon and two samples for the last window."""
        return self.warmup_s + 2 * self.blocks * self.horizon_s + self.horizon_s + 2 * period_s

    def to_config(self) -> dict[str, Any]:
        return {'kind': 'held-estimate k-step equation error, cross-validated over time blocks',
                'horizon_s': self.horizon_s, 'warmup_s': self.warmup_s, 'blocks': self.blocks}


@dataclass
class Prepared:
    """One vessel's data for the criterion: the track (no truth), the start sample k0 of the
    observer, the window targets D_k and the evaluated samples per block."""

    model: VesselModel
    track: VesselTrack
    targets: np.ndarray            # (len(eval_k), 3) D_k
    eval_k: np.ndarray             # sample indices k evaluated
    block_of: np.ndarray           # block index of each evaluated sample
    blocks: int
    horizon_steps: int
    info: dict[str, Any] = field(default_factory=dict)


def _n_rows(model: VesselModel, nu: np.ndarray) -> np.ndarray:
    n_floats = getattr(model, 'n_floats', None)
    if n_floats is not None:
        return np.array([n_floats(*row) for row in nu.tolist()])
    return np.array([np.asarray(model.n(row), dtype=float) for row in nu])


def prepare(vessel: str, model: VesselModel, track: VesselTrack, crit: Criterion,
            source: str = 'bag') -> Prepared:
    """Check the track and compute the criterion's targets; :class:`ConfigError` if the bag
    cannot support the criterion (names the vessel and what is needed)."""
    if track.tau_d is not None:
        raise ValueError('tune is given a track with the true disturbance; it must not be')
    if track.nu is None or track.tau is None:
        missing = 'odometry' if track.nu is None else 'control wrench'
        raise ConfigError(f'vessel {vessel}', f'{source}: no {missing} recorded (tune needs '
                          f'/{vessel}/odom and /{vessel}/control_wrench, or --topic)')
    stamps = np.asarray(track.stamp_ns, dtype=np.int64)
    ctrl = track.stamps('control_wrench')
    k0 = int(np.searchsorted(stamps, ctrl[0], side='left')) if ctrl.size else stamps.size
    if stamps.size - k0 < 3:
        raise ConfigError(f'vessel {vessel}', f'{source}: fewer than 3 odometry samples after '
                          'the first command')
    t = (stamps - stamps[0]) / 1e9
    h = np.diff(stamps[k0:]) / 1e9
    period = float(np.median(h))
    duration = float(t[-1])
    need = crit.min_duration_s(period)
    if duration < need:
        raise ConfigError(f'vessel {vessel}', f'{source}: {duration:.3g} s of samples is too '
                          f'short for the criterion: it needs at least {need:.3g} s (warm-up '
                          f'{crit.warmup_s:g} s, then {crit.blocks} blocks of 2 x the horizon '
                          f'{crit.horizon_s:g} s, plus one horizon); record longer, or lower '
                          '--warmup/--horizon/--blocks', value=round(duration, 6))
    H = max(1, round(crit.horizon_s / period))
    nu = np.asarray(track.nu, dtype=float)[k0:]
    means = interval_means(ctrl, track.tau, stamps[k0:])
    n = _n_rows(model, nu)
    M = np.asarray(model.M, dtype=float)
    dnu = np.diff(nu, axis=0)
    Mdnu = np.stack([dnu[:, 0] * M[i, 0] + dnu[:, 1] * M[i, 1] + dnu[:, 2] * M[i, 2]
                     for i in range(3)], axis=1)
    # h_j d_bar_j for intervals j = 1 .. N-1 (row j-1)
    hd = Mdnu - h[:, None] * means + h[:, None] * 0.5 * (n[:-1] + n[1:])
    csum = np.vstack([np.zeros((1, 3)), np.cumsum(hd, axis=0)])     # csum[j] = sum_{i<=j}
    hsum = np.concatenate([[0.0], np.cumsum(h)])
    m = nu.shape[0]                         # samples 0 .. m-1 relative to k0
    k = np.arange(m)
    ok = (k + 1 + H <= m - 1) & (t[k0:] >= crit.warmup_s)
    k = k[ok]
    lo, hi = k + 1, k + 1 + H               # intervals lo+1 .. hi
    targets = (csum[hi] - csum[lo]) / (hsum[hi] - hsum[lo])[:, None]
    block_of = np.minimum((np.arange(k.size) * crit.blocks) // max(1, k.size), crit.blocks - 1)
    return Prepared(model=model, track=track, targets=targets, eval_k=k + k0,
                    block_of=block_of, blocks=crit.blocks, horizon_steps=H,
                    info={'samples_evaluated': int(k.size), 'horizon_steps': int(H),
                          'period_s': period, 'duration_s': duration})


def block_scores(prep: Prepared, estimates: np.ndarray) -> list[float]:
    """Mean of ||tau_hat_k - D_k||^2 [N^2] per time block."""
    r = estimates[prep.eval_k] - prep.targets
    sq = np.einsum('ij,ij->i', r, r)
    if not np.all(np.isfinite(sq)):
        return [math.inf] * prep.blocks
    sums = np.bincount(prep.block_of, weights=sq, minlength=prep.blocks)
    counts = np.bincount(prep.block_of, minlength=prep.blocks)
    return (sums / np.maximum(counts, 1)).tolist()


# ---------------------------------------------------------------------------- search

def coarse_grid(ranges: Mapping[str, tuple[float, float]], budget: int
                ) -> tuple[list[dict[str, float]], dict[str, float]]:
    """About half the budget as a log-spaced grid (at least 2 per gain when the budget
    allows); returns the points and each gain's grid ratio."""
    d = len(ranges)
    per = int(math.floor((budget / 2) ** (1.0 / d) + 1e-9)) if budget >= 2 ** (d + 1) else 0
    if per < 2:
        per = int(math.floor(budget ** (1.0 / d) + 1e-9))
    axes, ratios = [], {}
    for name, (lo, hi) in ranges.items():
        if per <= 1:
            axes.append([math.sqrt(lo * hi)])
            ratios[name] = math.sqrt(hi / lo)
        else:
            axes.append(np.geomspace(lo, hi, per).tolist())
            ratios[name] = (hi / lo) ** (1.0 / (per - 1))
    names = list(ranges)
    return [dict(zip(names, p, strict=True)) for p in itertools.product(*axes)], ratios


def fine_grid(best: Mapping[str, float], ratios: Mapping[str, float],
              ranges: Mapping[str, tuple[float, float]], budget: int,
              seen: set[tuple[float, ...]]) -> list[dict[str, float]]:
    """At most ``budget`` new points (not in ``seen``) of a log-spaced grid one coarse step
    either side of ``best`` (within the ranges): the coarsest such grid with at least
    ``budget`` new points, nearest to ``best`` first (in log distance)."""
    if budget < 1:
        return []
    names = list(ranges)
    new: list[dict[str, float]] = []
    for per in range(3, budget + 4):
        axes = []
        for name, (lo, hi) in ranges.items():
            a, b = max(lo, best[name] / ratios[name]), min(hi, best[name] * ratios[name])
            axes.append(np.geomspace(a, b, per).tolist() if b > a else [a])
        new, keys = [], set(seen)
        for p in itertools.product(*axes):
            point = dict(zip(names, p, strict=True))
            if _key(point) not in keys:
                keys.add(_key(point))
                new.append(point)
        if len(new) >= budget:
            break

    def dist(p: Mapping[str, float]) -> float:
        return sum(math.log(p[k] / best[k]) ** 2 for k in names)
    return sorted(new, key=dist)[:budget]


def _key(point: Mapping[str, float]) -> tuple[float, ...]:
    return tuple(float(f'{v:.12g}') for _, v in sorted(point.items()))


def _evaluate(task: tuple[Prepared, str, dict[str, Any], bool, bool]
              ) -> tuple[list[float], np.ndarray | None]:
    prep, method, gains, lag, keep = task
    est = reestimate_track(prep.model, prep.track, method, gains, lag)
    return block_scores(prep, est), (est if keep else None)


@dataclass
class Candidate:
    gains: dict[str, float]          # the tuned gains only
    blocks: list[float]
    stage: str                        # 'grid' | 'refine'
    estimates: np.ndarray | None = None

    @property
    def score(self) -> float:
        return float(np.mean(self.blocks))


def choose(cands: Sequence[Candidate]) -> int:
    """Index of the smallest score (the first on a tie)."""
    scores = [c.score for c in cands]
    return int(np.argmin(scores))


def cross_validate(cands: Sequence[Candidate]) -> tuple[float, float]:
    """(cv_score, fold agreement): per held-out block, the block's score of the candidate that
    is best on the other blocks; and the fraction of folds choosing the overall choice."""
    B = np.array([c.blocks for c in cands])             # (candidates, blocks)
    pick = choose(cands)
    held, agree = [], 0
    for b in range(B.shape[1]):
        rest = np.delete(B, b, axis=1).mean(axis=1)
        i = int(np.argmin(rest))
        held.append(B[i, b])
        agree += int(i == pick)
    return float(np.mean(held)), agree / B.shape[1]


Mapper = Callable[[Callable[[Any], Any], Sequence[Any]], list[Any]]


def tune_vessels(preps: Mapping[str, Prepared], method: str, base_gains: Mapping[str, Any],
                 *, budget: int, lag_compensation: bool, mapper: Mapper | None = None,
                 keep_estimates: bool = False) -> dict[str, dict[str, Any]]:
    """Search every vessel's gains; returns per vessel the chosen gains (full set), score,
    cv score, fold agreement and every candidate. ``mapper(fn, tasks)`` runs the
    re-estimation passes (default: in this process, in order)."""
    if budget < 1:
        raise ConfigError('--budget', 'must be an integer >= 1', value=budget)
    plugin = observer_plugin(method, '--observer')
    ranges = plugin.tune_ranges()
    if not ranges:
        raise ConfigError('--observer', f'observer {method!r} has no tunable gains (its '
                          'registration declares no tune ranges)', value=method)
    run = mapper if mapper is not None else (lambda fn, xs: [fn(x) for x in xs])
    base = {v: gains_to_config(g) for v, g in base_gains.items()}

    def full(v: str, point: Mapping[str, float]) -> dict[str, Any]:
        return gains_to_config(gains_from_config(method, {**base[v], **point}, 'tune'))

    coarse, ratios = coarse_grid(ranges, budget)
    cands: dict[str, list[Candidate]] = {v: [] for v in preps}
    tasks = [(v, p) for v in preps for p in coarse]
    results = run(_evaluate, [(preps[v], method, full(v, p), lag_compensation, keep_estimates)
                              for v, p in tasks])
    for (v, p), (blocks, est) in zip(tasks, results, strict=True):
        cands[v].append(Candidate(dict(p), blocks, 'grid', est))
    left = budget - len(coarse)
    tasks = []
    for v in preps:
        best = cands[v][choose(cands[v])].gains
        seen = {_key(c.gains) for c in cands[v]}
        tasks += [(v, p) for p in fine_grid(best, ratios, ranges, left, seen)]
    results = run(_evaluate, [(preps[v], method, full(v, p), lag_compensation, keep_estimates)
                              for v, p in tasks])
    for (v, p), (blocks, est) in zip(tasks, results, strict=True):
        cands[v].append(Candidate(dict(p), blocks, 'refine', est))
    out = {}
    for v, cs in cands.items():
        i = choose(cs)
        cv, agree = cross_validate(cs)
        out[v] = {'gains': full(v, cs[i].gains), 'tuned': dict(cs[i].gains),
                  'criterion': cs[i].score, 'criterion_rms_n': math.sqrt(cs[i].score),
                  'cv_criterion': cv, 'fold_agreement': agree, 'evaluated': len(cs),
                  'chosen_index': i, 'candidates': cs, **preps[v].info}
    return out
