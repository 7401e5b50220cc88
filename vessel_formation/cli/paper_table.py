"""``ros2 run vessel_formation paper_table``: the paper's Table I and Section IV-B, measured.

Runs the paper scenario once per estimator ((31) tsmo, (30) nonlinear, FTDO, ECDO) and, for
Section IV-B, once per random ke2 >= pi_i with (31) and with its sign version (19); records
every run to a bag, reads the metrics back from the bags, and prints them beside the paper's
published values. Nothing here is tuned to the paper: the paper's numbers are only printed.

``--runner graph`` (the default, what ``scripts/reproduce_paper.sh`` runs) records every run
through the node graph (``scripts/run_formation.sh``: one process per node, lock-step, recorder
on); ``--runner inprocess`` simulates in this process (the same numbers, for quick work and
tests). See :mod:`vessel_formation.cli.runs`.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from vessel_formation.cli.common import Progress, print_result, run_main
from vessel_formation.cli.runs import (
    DEFAULT_DOMAIN_BASE,
    RUNNER_NAMES,
    Runner,
    Variant,
    default_scenario,
    run_variants,
    sigterm_as_interrupt,
)
from vessel_formation.errors import ConfigError
from vessel_formation.metrics import rms_over
from vessel_formation.observers import parse_method
from vessel_formation.scenario import load_scenario

#: Table I estimators in the paper's column order, with the paper's labels
ESTIMATORS = (('tsmo', 'TSMO (31)'), ('ftdo', 'FTDO [37]'), ('ecdo', 'ECDO [36]'),
              ('nonlinear', 'nonlinear (30)'))

#: The paper's Table I as extracted from the PDF (reference/xiao2017-seed-paper.txt).
#: ‖t_s‖_RMS [s] per estimator; the nine ‖e‖_R values are printed in three rows of four
#: (labelled ‖e1‖_R [N], ‖e2‖_R [N], ‖e3‖_R [N m]); which index is vessel and which is
#: axis is ambiguous in the extraction: we read row i as vessel i.
PAPER_TS_RMS = {'tsmo': 6.5, 'ftdo': 6.8, 'ecdo': 105.3, 'nonlinear': 82.6}
PAPER_E_R = {
    'tsmo': (7.6e-4, 7.4e-4, 8.7e-4),
    'ftdo': (5.9e-4, 6.0e-4, 7.9e-4),
    'ecdo': (5.8e-4, 9.5e-4, 6.1e-4),
    'nonlinear': (5.2e-4, 4.0e-4, 5.63e-4),
}
IVB_METHODS = ('tsmo', 'tsmo_sign')


def ke2_draws(n: int, low: float, high: float, seed: int) -> list[float]:
    """n log-uniform ke2 values in [low, high] (seeded): 'ten random ke2 >= pi_i'."""
    rng = np.random.default_rng(seed)
    return [float(x) for x in np.exp(rng.uniform(math.log(low), math.log(high), n))]


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog='ros2 run vessel_formation paper_table',
        description='Reproduce Table I (TSMO (31), nonlinear law (30), FTDO, ECDO) and the '
                    'Section IV-B ke2 study of Xiao, Yang and Huo (IEEE TIE 2017) from '
                    'recorded runs of the paper scenario, beside the paper\'s values.')
    p.add_argument('--scenario', type=Path, default=None,
                   help='scenario file (default: the installed config/paper_formation.yaml)')
    p.add_argument('--out', type=Path, default=Path('results/paper'),
                   help='directory for the bags, paper_table.json and paper_table.md')
    p.add_argument('--duration', type=float, metavar='S', help='override the run length [s]')
    p.add_argument('--ke2-runs', type=int, default=10,
                   help='random ke2 values (IV-B); 0 leaves Section IV-B out')
    p.add_argument('--ke2-max', type=float, default=1002.5,
                   help='upper end of the ke2 draw (lower end: the largest pi_i)')
    p.add_argument('--seed', type=int, default=2017, help='seed of the ke2 draw')
    p.add_argument('--ke2-duration', type=float, metavar='S',
                   help='run length of the IV-B runs [s] (default: that of Table I)')
    p.add_argument('--runner', choices=RUNNER_NAMES, default=Runner.GRAPH.value,
                   help='graph: every run through scripts/run_formation.sh, one process per '
                        'node (default); inprocess: simulate in this process (same numbers)')
    p.add_argument('--jobs', type=int,
                   help='concurrent runs (default: 1 for graph, measured best on 2 cores; '
                        '2 for inprocess)')
    p.add_argument('--domain-base', type=int, default=DEFAULT_DOMAIN_BASE,
                   help='graph runner: ROS_DOMAIN_ID of the first concurrent run; run j '
                        'uses base + j (default %(default)s)')
    p.add_argument('--force', action='store_true', help='replace existing bags in --out')
    p.add_argument('--extra-observers', metavar='A,B,...',
                   help='more Table I columns: observers beside the paper\'s four (built-ins '
                        'or installed plugins, e.g. luenberger; no paper values)')
    p.add_argument('--json', action='store_true', help='print the result object as JSON')
    p.add_argument('--quiet', action='store_true', help='no progress on stderr')
    return p


def _fmt_s(x: float | None) -> str:
    return 'never' if x is None else f'{x:.2f}'


def _fmt_e(x: float | None) -> str:
    return '-' if x is None else f'{x:.2e}'


def table1_lines(results: dict[str, dict[str, Any]], vessels: list[str],
                 ss_start_s: float, estimators: Sequence[tuple[str, str]] = ESTIMATORS
                 ) -> list[str]:
    """Markdown rows of Table I: the paper's values and ours, per estimator."""
    head = f"| quantity | {' | '.join(label for _, label in estimators)} |"
    lines = [head, '|' + '---|' * (len(estimators) + 1)]

    def row(label: str, cell: Any) -> None:
        lines.append(f"| {label} | {' | '.join(cell(m) for m, _ in estimators)} |")

    row('paper: avg estimation time ‖t_s‖_RMS [s]',
        lambda m: f'{PAPER_TS_RMS[m]:g}' if m in PAPER_TS_RMS else '-')
    row('measured: ‖t_s‖_RMS, paper definition [s]',
        lambda m: _fmt_s(results[m]['ts_paper_rms']))
    row('measured: ‖t_s(1e-3 N)‖_RMS [s]', lambda m: _fmt_s(results[m]['ts_tol_rms']))
    for i, v in enumerate(vessels):
        row(f'paper: ‖e{i + 1}‖_R',
            lambda m, i=i: f'{PAPER_E_R[m][i]:.2e}' if m in PAPER_E_R else '-')
        row(f'measured: ‖e‖_R {v}, whole run [N]',
            lambda m, v=v: f"{results[m]['vessels'][v]['rms_all']:.2e}")
        row(f'measured: ‖e‖_R {v}, t >= {ss_start_s:g} s [N]',
            lambda m, v=v: _fmt_e(results[m]['vessels'][v]['rms_ss']))
    return lines


def ivb_lines(runs: list[dict[str, Any]],
              vessels: list[str]) -> tuple[list[str], dict[str, Any]]:
    """Markdown rows of the IV-B runs, and the spread of t_s and rms_ss per method."""
    lines = [f"| method | ke2 | {' | '.join(f't_s {v} [s]' for v in vessels)} | "
             f"{' | '.join(f'rms_ss {v} [N]' for v in vessels)} |",
             '|' + '---|' * (2 + 2 * len(vessels))]
    spread: dict[str, Any] = {}
    for method in IVB_METHODS:
        mine = [r for r in runs if r['method'] == method]
        for r in mine:
            lines.append(f"| {method} | {r['ke2']:.2f} | "
                         + ' | '.join(_fmt_s(r['vessels'][v]['t_s']) for v in vessels) + ' | '
                         + ' | '.join(_fmt_e(r['vessels'][v]['rms_ss']) for v in vessels)
                         + ' |')
        per = {}
        for v in vessels:
            ts = [r['vessels'][v]['t_s'] for r in mine]
            ee = [r['vessels'][v]['rms_ss'] for r in mine
                  if r['vessels'][v]['rms_ss'] is not None]
            ts_f = [x for x in ts if x is not None]
            per[v] = {'t_s_min': min(ts_f, default=None), 't_s_max': max(ts_f, default=None),
                      'never_settled': sum(x is None for x in ts),
                      'rms_ss_min': min(ee, default=None), 'rms_ss_max': max(ee, default=None),
                      'rms_ss_ratio': max(ee) / min(ee) if ee and min(ee) > 0 else None}
        spread[method] = per
    return lines, spread


def _main(argv: list[str]) -> int:
    args = build_parser().parse_args(argv)
    scenario_path = args.scenario or default_scenario()
    base = load_scenario(scenario_path)
    for warning in base.warnings:
        print(f'warning: {warning}', file=sys.stderr)
    vessels = list(base.vessels)
    args.out.mkdir(parents=True, exist_ok=True)
    pi_max = max(s.disturbance_bound for s in base.vessels.values())
    if args.ke2_runs < 0:
        raise ConfigError('--ke2-runs', 'must be 0 or more', value=args.ke2_runs)
    draws = ke2_draws(args.ke2_runs, pi_max, args.ke2_max, args.seed)
    if args.jobs is not None and args.jobs < 1:
        raise ConfigError('--jobs', 'must be at least 1', value=args.jobs)
    table1_base = base.with_overrides(duration_s=args.duration)
    ivb_base = base.with_overrides(duration_s=args.ke2_duration or args.duration)
    extra = [parse_method(m.strip(), '--extra-observers').value
             for m in (args.extra_observers or '').split(',') if m.strip()]
    estimators = [*ESTIMATORS, *((m, m) for m in extra if m not in dict(ESTIMATORS))]
    variants = [Variant(f'table1_{m}', table1_base.with_overrides(observer=m),
                        args.out / f'table1_{m}', {'kind': 'table1', 'observer': m})
                for m, _ in estimators]
    variants += [Variant(f'ivb_{m}_{k:02d}',
                         ivb_base.with_overrides(observer=m, gains={'ke2': ke2}),
                         args.out / f'ivb_{m}_{k:02d}',
                         {'kind': 'ivb', 'observer': m, 'ke2': ke2})
                 for m in IVB_METHODS for k, ke2 in enumerate(draws)]
    runner = Runner(args.runner)
    progress = Progress(f'paper_table: {len(variants)} runs ({runner.value})', quiet=args.quiet)
    reports = run_variants(variants, runner=runner, jobs=args.jobs,
                           domain_base=args.domain_base, force=args.force, progress=progress)
    table1: dict[str, dict[str, Any]] = {}
    ivb_runs: list[dict[str, Any]] = []
    for variant, rep in zip(variants, reports, strict=True):
        info = variant.fields
        vv = rep['vessels']
        entry = {'bag': str(variant.bag), 'vessels': vv,
                 'ts_paper_rms': rms_over([vv[v]['t_s_paper'] for v in vessels]),
                 'ts_tol_rms': rms_over([vv[v]['t_s'] for v in vessels]),
                 'formation': rep['formation']}
        if info['kind'] == 'table1':
            table1[info['observer']] = entry
        else:
            ivb_runs.append({'method': info['observer'], 'ke2': info['ke2'], **entry})
    t1_lines = table1_lines(table1, vessels, base.ss_start_s, estimators)
    ivb_md, spread = ivb_lines(ivb_runs, vessels)
    result = {'scenario': str(scenario_path), 'rate_hz': base.rate_hz,
              'duration_s': table1_base.duration_s, 'ivb_duration_s': ivb_base.duration_s,
              'runner': runner.value, 'vessels': vessels, 'ss_start_s': base.ss_start_s,
              'table1': table1, 'paper': {'ts_rms': PAPER_TS_RMS, 'e_R': PAPER_E_R},
              'ivb': {'ke2': draws, 'seed': args.seed, 'runs': ivb_runs, 'spread': spread}}
    md = ['# Table I, measured beside the paper', '',
          f'Scenario `{scenario_path}`, {base.rate_hz:g} Hz, '
          f"{result['duration_s']:g} s, runner `{runner.value}`"
          f"{' (every run through the node graph)' if runner is Runner.GRAPH else ''}; "
          f'metrics read back from the bags in `{args.out}`.', '',
          *t1_lines, '']
    if draws:
        md += ['# Section IV-B: random ke2 >= pi_i', '',
               f'ke2 drawn log-uniformly in [{pi_max:g}, {args.ke2_max:g}] with seed '
               f'{args.seed}; {ivb_base.duration_s:g} s runs.', '', *ivb_md, '']
    for method, per in (spread if draws else {}).items():
        for v, s in per.items():
            ratio = '-' if s['rms_ss_ratio'] is None else f"{s['rms_ss_ratio']:.2f}"
            md.append(f"- {method}, {v}: t_s from {_fmt_s(s['t_s_min'])} to "
                      f"{_fmt_s(s['t_s_max'])} s, rms_ss from {_fmt_e(s['rms_ss_min'])} to "
                      f"{_fmt_e(s['rms_ss_max'])} N (max/min {ratio})")
    text = '\n'.join(md) + '\n'
    (args.out / 'paper_table.md').write_text(text, encoding='utf-8')
    (args.out / 'paper_table.json').write_text(json.dumps(result, indent=1, default=float),
                                               encoding='utf-8')
    print_result(result, text, as_json=args.json)
    print(f"wrote {args.out / 'paper_table.md'} and {args.out / 'paper_table.json'}",
          file=sys.stderr)
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    with sigterm_as_interrupt():
        return run_main(_main, argv)


if __name__ == '__main__':
    sys.exit(main())
