"""``ros2 run vessel_formation reestimate``: re-run an observer over a bag, offline (no DDS).

Reads each vessel's odometry and applied control wrench (and the true disturbance, where the
bag has it), runs the chosen observer of the core over them (see
:mod:`vessel_formation.reestimation`), writes a new bag with odometry, control wrench, truth
and the new estimates, and prints the metrics of that bag as ``report`` does. The input bag is
only read.
"""
from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from vessel_formation.analysis import run_report
from vessel_formation.bag import RunBag, read_run_bag, write_run_bag
from vessel_formation.cli.common import Progress, parse_params, run_main
from vessel_formation.cli.report import check_recorded_settings, check_values, print_report
from vessel_formation.errors import BagError, ConfigError
from vessel_formation.models import PRESETS
from vessel_formation.observers import read_gains_file
from vessel_formation.reestimation import (
    first_nonfinite,
    parse_models,
    parse_topics,
    plan_reestimation,
    reestimate_run,
)
from vessel_formation.wire.names import topic

READ_ROLES = ('odom', 'control_wrench', 'disturbance_true')
#: show progress from this many samples (all vessels) on: about 1 minute of 3 vessels at 100 Hz
PROGRESS_MIN_SAMPLES = 18_000


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog='ros2 run vessel_formation reestimate',
        description='Re-run a disturbance observer over the recorded odometry and applied '
                    'control wrench of every vessel of a bag (offline, no DDS), write a new '
                    'bag with odometry, wrench, true disturbance (where recorded) and the new '
                    'estimates, and print its metrics as `report` does. Works on bags the '
                    'project did not write: see --topic and --model.',
        epilog='Gains: a vessel\'s recorded gains when the observer is the one it was '
               'recorded with, else the recorded scenario\'s gains for that observer, else '
               'the defaults (the paper\'s); --param overrides them. Exit status 2 on bad '
               'input (nothing is written).')
    p.add_argument('bag', help='input rosbag2 bag directory (never modified)')
    p.add_argument('--out', required=True, help='output bag directory (must not exist)')
    p.add_argument('--observer', metavar='NAME',
                   help='observer for every vessel: a built-in (tsmo, ftdo, ...) or an installed '
                        'plugin (default: the one the bag records)')
    p.add_argument('--gains', type=Path, metavar='GAINS.yaml',
                   help='a gains file (written by `tune`): its observer and each vessel\'s '
                        'gains (--param still overrides)')
    p.add_argument('--param', action='append', default=[], metavar='NAME=VALUE',
                   help='observer gain override, repeatable (e.g. --param ke2=50)')
    p.add_argument('--model', action='append', default=[], metavar='VESSEL=PRESET|FILE',
                   help='vessel model: a preset (' + ', '.join(sorted(PRESETS)) + ') or a '
                        'model YAML file; required for each vessel when the bag records no '
                        'scenario; repeatable')
    p.add_argument('--topic', action='append', default=[], metavar='VESSEL:ROLE=TOPIC',
                   help='read ROLE of VESSEL from TOPIC; ROLE is odom, wrench (the applied '
                        'control wrench) or truth (the true disturbance); repeatable. With '
                        '--topic only the vessels it names are read')
    p.add_argument('--no-lag-compensation', dest='lag_compensation', action='store_false',
                   default=None, help='publish raw interval estimates (default: the bag\'s '
                                      'setting, else on)')
    p.add_argument('--jobs', type=int, default=1, metavar='N',
                   help='re-estimate up to N vessels at once in worker processes (same '
                        'numbers; default 1)')
    p.add_argument('--json', action='store_true',
                   help='print the metrics as one JSON object (the same as report --json)')
    p.add_argument('--force', action='store_true', help='replace an existing output bag')
    p.add_argument('--quiet', action='store_true', help='no progress output')
    return p


def _check_output(src: Path, out: Path, force: bool) -> None:
    """Refuse before any work: an existing output (without --force), or one that is, holds or
    lies inside the input bag (never, even with --force)."""
    s, o = src.resolve(), out.resolve()
    if o == s or o.is_relative_to(s) or s.is_relative_to(o):
        raise BagError(f'{out}: is or overlaps the input bag {src}; choose another --out')
    if (out.exists() or out.is_symlink()) and not force:
        raise BagError(f'{out}: exists already, not overwriting (use --force to replace it)')


def _topic_names(run: RunBag, topics: dict[str, dict[str, str]] | None, vessel: str,
                 role: str) -> str:
    mapped = (topics or {}).get(vessel, {}).get(role)
    return mapped if mapped is not None else topic(vessel, role)


def _check_inputs(run: RunBag, topics: dict[str, dict[str, str]] | None) -> None:
    """Every vessel needs a control wrench; every value must be finite (errors name the bag,
    topic, message and field)."""
    fields = {'odom': (('eta', 'pose (x, y, yaw)'), ('nu', 'twist (u, v, r)')),
              'control_wrench': (('tau', 'wrench'),), 'disturbance_true': (('tau_d', 'wrench'),)}
    for vessel, track in run.tracks.items():
        if track.tau is None:
            raise BagError(f'{run.path}: vessel {vessel} has no control wrench topic (expected '
                           f'/{vessel}/control_wrench, or --topic {vessel}:wrench=TOPIC)')
        for role, pairs in fields.items():
            for attr, what in pairs:
                values = getattr(track, attr)
                if values is None:
                    continue
                k = first_nonfinite(values)
                if k is not None:
                    stamp = int(track.stamps(role)[k])
                    raise BagError(f'{run.path}: topic {_topic_names(run, topics, vessel, role)}'
                                   f': message {k} (stamp {stamp} ns): non-finite {what} '
                                   f'{values[k].tolist()}')
        ctrl = track.stamps('control_wrench')
        if int(ctrl[0]) > int(track.stamp_ns[-1]):
            raise BagError(f'{run.path}: vessel {vessel}: the first command (stamp '
                           f'{int(ctrl[0])} ns) comes after the last odometry sample')


def _main(argv: list[str]) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    params = parse_params(args.param, parser)
    if args.jobs < 1:
        raise ConfigError('--jobs', 'must be an integer >= 1', value=args.jobs)
    topics = parse_topics(args.topic)
    models = parse_models(args.model)
    gains_file = read_gains_file(args.gains) if args.gains is not None else None
    src, out = Path(args.bag), Path(args.out)
    if not src.exists():
        raise BagError(f'{src}: no such bag directory')
    _check_output(src, out, args.force)
    run = read_run_bag(src, topics=topics, roles=READ_ROLES)
    _check_inputs(run, topics)
    check_values(run)              # absurd values would overflow the observer's model terms
    plan = plan_reestimation(run, method=args.observer, params=params, models=models,
                             lag_compensation=args.lag_compensation, gains_file=gains_file)
    for warning in plan.warnings:
        print(f'warning: {warning}', file=sys.stderr)
    methods = sorted({p.method.value for p in plan.vessels.values()})
    samples = sum(t.stamp_ns.size for t in run.tracks.values())
    progress = Progress(f'reestimate {"/".join(methods)}',
                        quiet=args.quiet or samples < PROGRESS_MIN_SAMPLES)
    tracks = reestimate_run(run, plan, progress=progress, jobs=args.jobs)
    written = write_run_bag(out, tracks, scenario_yaml=plan.scenario_yaml, force=args.force)
    # truth on other stamps than the estimates is compared where both exist (run_report)
    result = read_run_bag(written)
    check_recorded_settings(result)
    report = run_report(result)
    if not args.quiet:
        print(f'wrote {written} ({len(tracks)} vessels, {samples} estimates)',
              file=sys.stderr)
    print_report(report, as_json=args.json)
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    return run_main(_main, argv)


if __name__ == '__main__':
    sys.exit(main())
