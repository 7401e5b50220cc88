"""``ros2 run vessel_formation report``: estimation and formation metrics of a bag."""
from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from vessel_formation.analysis import format_metric, run_report
from vessel_formation.bag import read_run_bag
from vessel_formation.cli.common import run_main


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog='ros2 run vessel_formation report',
        description='Per-vessel disturbance-estimation metrics (t_s, the paper\'s t_s, '
                    '||e||_R over the whole run and the steady state, max steady error) and '
                    'the formation-keeping error of a recorded run.')
    p.add_argument('bag', nargs='+',
                   help='rosbag2 bag directory written by simulate or the node graph (several '
                        'bags: one report each)')
    p.add_argument('--json', action='store_true',
                   help='print one JSON object on stdout (several bags: {"bags": [...]})')
    p.add_argument('--out', metavar='DIR',
                   help='also write figures (PNG) and report.md into DIR/<bag name>/')
    p.add_argument('--tol', type=float, metavar='N',
                   help='settling tolerance on ||e|| [N] (default: the scenario\'s, 1e-3)')
    p.add_argument('--ss-start', type=float, metavar='S',
                   help='start of the steady-state window [s] (default: the scenario\'s, 10)')
    return p


def format_table(report: dict[str, Any]) -> str:
    """Human-readable form of :func:`run_report`'s object."""
    lines = [f"bag: {report['bag']}   (tol {report['tol_n']:g} N, steady state from "
             f"{report['ss_start_s']:g} s)",
             f"{'vessel':<12}{'observer':<16}{'rate Hz':>8}{'t_s s':>10}{'t_s_paper s':>13}"
             f"{'rms_all N':>12}{'rms_ss N':>12}{'max_ss N':>12}"]
    for name, v in report['vessels'].items():
        lines.append(f"{name:<12}{str(v['observer']):<16}{v['rate_hz'] or 0:>8.1f}"
                     f"{format_metric(v['t_s'], 's'):>10}"
                     f"{format_metric(v['t_s_paper'], 's'):>13}"
                     f"{format_metric(v['rms_all'], 'e'):>12}"
                     f"{format_metric(v['rms_ss'], 'e'):>12}"
                     f"{format_metric(v['max_ss'], 'e'):>12}")
    form = report.get('formation')
    if form:
        lines.append(f"formation (leader {form['leader']}): slot error per follower, steady "
                     f"state")
        for name, f in form['vessels'].items():
            rms_m = '-' if f['rms_ss_m'] is None else f"{f['rms_ss_m']:.4f}"
            max_m = '-' if f['max_ss_m'] is None else f"{f['max_ss_m']:.4f}"
            lines.append(f"  {name:<10} rms {rms_m} m   max {max_m} m   final "
                         f"{f['final_m']:.4f} m")
    return '\n'.join(lines)


def print_report(report: dict[str, Any], *, as_json: bool) -> None:
    """Print a report: one JSON object on stdout, or the table."""
    if as_json:
        json.dump(report, sys.stdout, allow_nan=False, default=float)
        sys.stdout.write('\n')
    else:
        print(format_table(report))


def _out_dirs(bags: Sequence[str], out: str) -> list[Path]:
    """DIR/<bag name> per bag; a repeated name gets a suffix (_2, _3, ...)."""
    seen: dict[str, int] = {}
    dirs = []
    for bag in bags:
        name = Path(bag).resolve().name or 'bag'
        seen[name] = seen.get(name, 0) + 1
        dirs.append(Path(out) / (name if seen[name] == 1 else f'{name}_{seen[name]}'))
    return dirs


def _main(argv: list[str]) -> int:
    args = build_parser().parse_args(argv)
    out_dirs = _out_dirs(args.bag, args.out) if args.out else [None] * len(args.bag)
    reports = []
    for bag, out_dir in zip(args.bag, out_dirs):
        run = read_run_bag(bag)
        report = run_report(run, tol=args.tol, ss_start_s=args.ss_start)
        reports.append(report)
        if out_dir is not None:
            from vessel_formation.plots import write_bag_report   # matplotlib only if asked
            md = write_bag_report(run, report, out_dir)
            print(f'wrote {md} and its figures', file=sys.stderr)
    if len(reports) == 1:
        print_report(reports[0], as_json=args.json)
    elif args.json:
        json.dump({'bags': reports}, sys.stdout, allow_nan=False, default=float)
        sys.stdout.write('\n')
    else:
        print('\n\n'.join(format_table(r) for r in reports))
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    return run_main(_main, argv)


if __name__ == '__main__':
    sys.exit(main())
