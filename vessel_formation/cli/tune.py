"""``ros2 run vessel_formation tune``: observer gains per vessel from a bag, without the truth.

Reads only each vessel's odometry and applied control wrench (never a true-disturbance topic,
even when the bag has one), searches the observer's tunable gains for the smallest truth-free
criterion of :mod:`vessel_formation.tuning` (re-estimation passes in process, ``--jobs`` of
them at once) and writes a gains file for ``reestimate --gains``, a scenario's
``observers.tuned`` or the observer node's ``gains_file``. See docs/tuning.md.
"""
from __future__ import annotations

import argparse
import json
import math
import multiprocessing
import os
import sys
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import yaml

from vessel_formation.bag import read_run_bag
from vessel_formation.cli.common import run_main
from vessel_formation.cli.reestimate import parse_models, parse_topics
from vessel_formation.errors import BagError, ConfigError
from vessel_formation.metrics import estimation_metrics
from vessel_formation.observers import GainsFile, gains_from_config, parse_method
from vessel_formation.reestimation import plan_reestimation, reestimate_track
from vessel_formation.tuning import (
    DEFAULT_BLOCKS,
    DEFAULT_BUDGET,
    DEFAULT_HORIZON_S,
    DEFAULT_WARMUP_S,
    Criterion,
    prepare,
    tune_vessels,
)

#: the only roles tune reads: never the true disturbance
TUNE_ROLES = ('odom', 'control_wrench')


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog='ros2 run vessel_formation tune',
        description='Choose observer gains per vessel from a bag WITHOUT the true '
                    'disturbance: only odometry and the applied control wrench are read. '
                    'Criterion: the held estimate\'s k-step-ahead equation error of the '
                    'measured velocity, cross-validated over time blocks; search: a log-space '
                    'grid over the observer\'s tunable gains, then a local refinement '
                    '(docs/tuning.md).',
        epilog='Exit status 2 on bad input (nothing is written).')
    p.add_argument('bag', help='input rosbag2 bag directory (only read)')
    p.add_argument('--observer', required=True, metavar='NAME',
                   help='observer to tune (a built-in or an installed plugin)')
    p.add_argument('--out', required=True, type=Path, metavar='GAINS.yaml',
                   help='gains file to write (must not exist, unless --force)')
    p.add_argument('--model', action='append', default=[], metavar='VESSEL=PRESET|FILE',
                   help='vessel model (required when the bag records no scenario)')
    p.add_argument('--topic', action='append', default=[], metavar='VESSEL:ROLE=TOPIC',
                   help='read ROLE (odom or wrench) of VESSEL from TOPIC; repeatable')
    p.add_argument('--budget', type=int, default=DEFAULT_BUDGET, metavar='N',
                   help=f'gain sets evaluated per vessel (default {DEFAULT_BUDGET})')
    p.add_argument('--jobs', type=int, default=1, metavar='N',
                   help='re-estimation passes at once in worker processes (same result)')
    p.add_argument('--horizon', type=float, default=DEFAULT_HORIZON_S, metavar='S',
                   help=f'prediction horizon [s] (default {DEFAULT_HORIZON_S})')
    p.add_argument('--warmup', type=float, default=DEFAULT_WARMUP_S, metavar='S',
                   help=f'samples before this time are not scored [s] (default '
                        f'{DEFAULT_WARMUP_S:g})')
    p.add_argument('--blocks', type=int, default=DEFAULT_BLOCKS, metavar='N',
                   help=f'time blocks of the cross-validation (default {DEFAULT_BLOCKS})')
    p.add_argument('--no-lag-compensation', dest='lag_compensation', action='store_false',
                   default=None, help='tune for raw interval estimates (default: the bag\'s '
                                      'setting, else on)')
    p.add_argument('--json', action='store_true',
                   help='print the result (chosen gains, criterion, every candidate) as JSON')
    p.add_argument('--report-truth', action='store_true',
                   help='after the choice, if the bag has the true disturbance, also report '
                        'the chosen gains\' steady-state error (never used for the choice)')
    p.add_argument('--force', action='store_true', help='replace an existing gains file')
    p.add_argument('--quiet', action='store_true', help='no progress output')
    return p


def pool_mapper(jobs: int) -> tuple[Callable[..., list[Any]], Callable[[], None]]:
    """``map`` over ``jobs`` worker processes (fork where available) and its shutdown."""
    if jobs <= 1:
        return (lambda fn, xs: [fn(x) for x in xs]), (lambda: None)
    methods = multiprocessing.get_all_start_methods()
    ctx = multiprocessing.get_context('fork' if 'fork' in methods else 'spawn')
    pool = ProcessPoolExecutor(max_workers=jobs, mp_context=ctx)

    def mapper(fn: Callable[[Any], Any], xs: Sequence[Any]) -> list[Any]:
        return list(pool.map(fn, xs, chunksize=max(1, len(xs) // (4 * jobs))))
    return mapper, lambda: pool.shutdown(cancel_futures=True)


def tune_bag(bag: Path, *, observer: str, models: dict[str, Any] | None = None,
             topics: dict[str, dict[str, str]] | None = None, budget: int = DEFAULT_BUDGET,
             jobs: int = 1, criterion: Criterion | None = None,
             lag_compensation: bool | None = None, keep_estimates: bool = False
             ) -> dict[str, Any]:
    """Tune ``observer`` on every vessel of ``bag``; the result object of ``--json`` (with
    :class:`~vessel_formation.tuning.Candidate` objects under ``candidates``)."""
    crit = criterion if criterion is not None else Criterion()
    if budget < 1:
        raise ConfigError('--budget', 'must be an integer >= 1', value=budget)
    if jobs < 1:
        raise ConfigError('--jobs', 'must be an integer >= 1', value=jobs)
    method = parse_method(observer, '--observer')
    for vessel, roles in (topics or {}).items():
        if 'disturbance_true' in roles:
            raise ConfigError(f'--topic {vessel}:truth', 'tune never reads the true '
                              'disturbance (use --report-truth after the choice)')
    if not Path(bag).exists():
        raise BagError(f'{bag}: no such bag directory')
    run = read_run_bag(bag, topics=topics, roles=TUNE_ROLES)
    for vessel, track in run.tracks.items():
        if track.tau_d is not None:                 # read_run_bag honours roles; be sure
            raise BagError(f'{bag}: the true disturbance of {vessel} was read; refusing')
        if track.tau is None:
            raise BagError(f'{bag}: vessel {vessel} has no control wrench topic (expected '
                           f'/{vessel}/control_wrench, or --topic {vessel}:wrench=TOPIC)')
    plan = plan_reestimation(run, method=method.value, models=models,
                             lag_compensation=lag_compensation)
    preps = {v: prepare(v, plan.vessels[v].model, t, crit, source=str(bag))
             for v, t in run.tracks.items()}
    base = {v: plan.vessels[v].gains for v in run.tracks}
    mapper, stop = pool_mapper(min(jobs, os.cpu_count() or 1))
    t0 = time.perf_counter()
    try:
        vessels = tune_vessels(preps, method.value, base, budget=budget,
                               lag_compensation=plan.lag_compensation, mapper=mapper,
                               keep_estimates=keep_estimates)
    finally:
        stop()
    return {'bag': str(bag), 'observer': method.value, 'budget': budget, 'jobs': jobs,
            'lag_compensation': plan.lag_compensation, 'criterion': crit.to_config(),
            'tune_time_s': time.perf_counter() - t0, 'vessels': vessels,
            '_plan': plan}


def truth_report(bag: Path, result: dict[str, Any], topics: dict[str, dict[str, str]] | None,
                 warmup_s: float) -> dict[str, Any]:
    """Steady-state error of the chosen gains where the bag has the truth (after the choice)."""
    run = read_run_bag(bag, topics=topics, roles=(*TUNE_ROLES, 'disturbance_true'))
    plan = result['_plan']
    out: dict[str, Any] = {}
    for v, track in run.tracks.items():
        if track.tau_d is None or v not in result['vessels']:
            continue
        est = reestimate_track(plan.vessels[v].model, track, result['observer'],
                               result['vessels'][v]['gains'], plan.lag_compensation)
        t = track.stamp_ns / 1e9
        m = estimation_metrics(t, est, track.tau_d, tol=1e-3, ss_start_s=float(t[0]) + warmup_s)
        out[v] = {'rms_ss_n': m.rms_ss, 'ss_start_s': warmup_s}
    return out


def to_json(result: dict[str, Any]) -> dict[str, Any]:
    """The JSON form (candidates as plain data)."""
    out = {k: v for k, v in result.items() if not k.startswith('_')}
    out['vessels'] = {}
    for v, r in result['vessels'].items():
        r = dict(r)
        r['candidates'] = [{'gains': c.gains, 'criterion': c.score, 'blocks': c.blocks,
                            'stage': c.stage} for c in r['candidates']]
        out['vessels'][v] = r
    return out


def _text(result: dict[str, Any]) -> str:
    lines = [f"tune {result['observer']} on {result['bag']}: {result['budget']} gain sets per "
             f"vessel, {result['tune_time_s']:.1f} s",
             f"{'vessel':<12}{'gains':<40}{'criterion rms N':>16}{'cv rms N':>10}"
             f"{'folds':>7}" + ('   truth rms_ss N' if 'truth' in result else '')]
    for v, r in result['vessels'].items():
        g = ', '.join(f'{k} = {x:.4g}' for k, x in r['tuned'].items())
        line = (f"{v:<12}{g:<40}{math.sqrt(r['criterion']):>16.4g}"
                f"{math.sqrt(r['cv_criterion']):>10.4g}{r['fold_agreement']:>7.0%}")
        if v in result.get('truth', {}):
            line += f"   {result['truth'][v]['rms_ss_n']:.4g}"
        lines.append(line)
    return '\n'.join(lines)


def _main(argv: list[str]) -> int:
    args = build_parser().parse_args(argv)
    if args.budget < 1:
        raise ConfigError('--budget', 'must be an integer >= 1', value=args.budget)
    if args.jobs < 1:
        raise ConfigError('--jobs', 'must be an integer >= 1', value=args.jobs)
    out: Path = args.out
    if (out.exists() or out.is_symlink()) and not args.force:
        raise ConfigError('--out', f'{out}: exists already, not overwriting (use --force)')
    if out.exists() and out.is_dir():
        raise ConfigError('--out', f'{out}: is a directory; give a file name')
    crit = Criterion(horizon_s=args.horizon, warmup_s=args.warmup, blocks=args.blocks)
    topics = parse_topics(args.topic)
    result = tune_bag(Path(args.bag), observer=args.observer, models=parse_models(args.model),
                      topics=topics, budget=args.budget, jobs=args.jobs, criterion=crit,
                      lag_compensation=args.lag_compensation)
    method = parse_method(result['observer'])
    gains = {v: gains_from_config(method, r['gains'], f'vessels.{v}')
             for v, r in result['vessels'].items()}
    extra = {'tune': {'bag': str(args.bag), 'criterion': crit.to_config(),
                      'budget': args.budget,
                      'criterion_rms_n': {v: r['criterion_rms_n']
                                          for v, r in result['vessels'].items()}}}
    text = yaml.safe_dump(GainsFile(method, gains).to_config(extra), sort_keys=False)
    if args.report_truth:
        result['truth'] = truth_report(Path(args.bag), result, topics, crit.warmup_s)
    tmp = out.with_name(f'.{out.name}.tmp{os.getpid()}')
    tmp.write_text('# written by `ros2 run vessel_formation tune` (docs/tuning.md)\n' + text)
    os.replace(tmp, out)                    # never a half-written gains file
    if args.json:
        json.dump(to_json(result), sys.stdout, default=float)
        sys.stdout.write('\n')
    else:
        print(_text(result))
        if not args.quiet:
            print(f'wrote {out}', file=sys.stderr)
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    return run_main(_main, argv)


if __name__ == '__main__':
    sys.exit(main())
