"""``ros2 run vessel_formation report``: estimation and formation metrics of a bag."""
from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from vessel_formation.analysis import format_metric, run_report, scenario_config
from vessel_formation.bag import RunBag, read_run_bag
from vessel_formation.cli.common import run_main
from vessel_formation.errors import BagError, ConfigError
from vessel_formation.validate import as_float, as_mapping, as_str, as_vector
from vessel_formation.wire.cdr import (
    MAX_POSITION_M,
    MAX_SPEED_M_S,
    MAX_WRENCH,
    MAX_YAW_RATE_RAD_S,
)
from vessel_formation.wire.names import WRENCH_FIELDS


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
        eff = v.get('vs_effective')
        if eff:                        # at sea with thrusters: against truth + applied - cmd
            lines.append(f"{'  vs effective (truth + applied - commanded)':<44}"
                         f"{format_metric(eff['t_s'], 's'):>10}"
                         f"{format_metric(eff['t_s_paper'], 's'):>13}"
                         f"{format_metric(eff['rms_all'], 'e'):>12}"
                         f"{format_metric(eff['rms_ss'], 'e'):>12}"
                         f"{format_metric(eff['max_ss'], 'e'):>12}")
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


def check_recorded_settings(run: RunBag) -> None:
    """Refuse a recorded scenario whose settings the report reads have the wrong type
    (ConfigError naming the bag, the field and the value; a hostile or foreign bag must
    give exit status 2 with one line, not a traceback from deep inside the metrics)."""
    cfg = scenario_config(run)
    if cfg is None:
        return
    source = f'{run.path} (recorded scenario)'
    try:
        run_cfg = as_mapping(cfg.get('scenario', {}), 'scenario')
        if run_cfg.get('rate_hz') is not None:
            as_float(run_cfg['rate_hz'], 'scenario.rate_hz', min_value=0.0, strict_min=True)
        metrics = as_mapping(run_cfg.get('metrics', {}), 'scenario.metrics')
        for key in ('tol_n', 'ss_start_s'):
            if key in metrics:
                as_float(metrics[key], f'scenario.metrics.{key}', min_value=0.0)
        vessels = as_mapping(cfg.get('vessels', {}) or {}, 'vessels')
        for name, vcfg in vessels.items():
            vcfg = as_mapping(vcfg or {}, f'vessels.{name}')
            obs = vcfg.get('observer')
            if obs is not None:
                obs = as_mapping(obs, f'vessels.{name}.observer')
                if obs.get('method') is not None:
                    as_str(obs['method'], f'vessels.{name}.observer.method')
            if 'offset_m' in vcfg:
                as_vector(vcfg['offset_m'], f'vessels.{name}.offset_m', 2)
        graph = as_mapping(cfg.get('graph', {}) or {}, 'graph')
        if graph.get('leader') is not None:
            as_str(graph['leader'], 'graph.leader')
    except ConfigError as err:
        raise err.with_source(source) from err


#: per role: (track attribute, column names, per-column bound) -- the nodes' plausibility
#: limits (wire/cdr.py); psi is unwrapped, so it has none
_VALUE_LIMITS: tuple[tuple[str, str, tuple[str, ...], tuple[float, ...]], ...] = (
    ('odom', 'eta', ('pose.position.x', 'pose.position.y', 'yaw'),
     (MAX_POSITION_M, MAX_POSITION_M, math.inf)),
    ('odom', 'nu', ('twist.linear.x', 'twist.linear.y', 'twist.angular.z'),
     (MAX_SPEED_M_S, MAX_SPEED_M_S, MAX_YAW_RATE_RAD_S)),
    *((role, attr, ('wrench.force.x', 'wrench.force.y', 'wrench.torque.z'), (MAX_WRENCH,) * 3)
      for role, attr in WRENCH_FIELDS.items()),
)


def check_values(run: RunBag) -> None:
    """Refuse NaN/inf and physically absurd values (beyond the limits the nodes apply to
    messages): metrics of them are inf/NaN, which neither JSON nor a figure can show.
    BagError naming the bag, topic, message index, stamp, field and value."""
    for vessel, track in run.tracks.items():
        for role, attr, names, limits in _VALUE_LIMITS:
            values = getattr(track, attr)
            if values is None:
                continue
            bad = ~np.isfinite(values) | (np.abs(values) > np.array(limits))
            rows = np.flatnonzero(bad.any(axis=1))
            if rows.size:
                k = int(rows[0])
                j = int(np.flatnonzero(bad[k])[0])
                what = 'non-finite' if not math.isfinite(values[k, j]) else \
                    f'beyond +-{limits[j]:g}'
                raise BagError(f'{run.path}: topic /{vessel}/{role}: message {k} (stamp '
                               f'{int(track.stamps(role)[k])} ns): {names[j]} {what} '
                               f'(got {float(values[k, j])!r})')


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
    for bag, out_dir in zip(args.bag, out_dirs, strict=True):
        run = read_run_bag(bag)
        check_recorded_settings(run)
        check_values(run)
        report = run_report(run, tol=args.tol, ss_start_s=args.ss_start)
        reports.append(report)
        if out_dir is not None:
            from vessel_formation.plots import write_bag_report  # matplotlib only if asked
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
