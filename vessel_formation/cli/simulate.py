"""``ros2 run vessel_formation simulate``: run a scenario in one process and record a bag."""
from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from vessel_formation.bag import write_run_bag
from vessel_formation.cli.common import Progress, parse_params, run_main
from vessel_formation.scenario import load_scenario
from vessel_formation.simulation import run_scenario


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog='ros2 run vessel_formation simulate',
        description='Run a formation scenario in this process (no DDS): vessel simulation, '
                    'observers and formation controllers with the same per-step logic as the '
                    'node graph, recorded to a rosbag2 MCAP bag.')
    p.add_argument('scenario', help='scenario YAML file (e.g. config/paper_formation.yaml)')
    p.add_argument('--out', required=True, help='output bag directory (must not exist)')
    p.add_argument('--duration', type=float, metavar='S', help='simulated time [s]')
    p.add_argument('--rate', type=float, metavar='HZ', help='sample rate of every node [Hz]')
    p.add_argument('--observer', metavar='NAME',
                   help='observer for every vessel: a built-in (tsmo, ftdo, ...) or an installed '
                        'plugin (default: as the scenario says)')
    p.add_argument('--param', action='append', default=[], metavar='NAME=VALUE',
                   help='observer gain override, repeatable (e.g. --param ke2=50)')
    ff = p.add_mutually_exclusive_group()
    ff.add_argument('--feedforward', dest='feedforward', action='store_true', default=None,
                    help='feed the disturbance estimate forward in the PID')
    ff.add_argument('--no-feedforward', dest='feedforward', action='store_false')
    p.add_argument('--no-lag-compensation', dest='lag_compensation', action='store_false',
                   default=None, help='publish raw interval estimates (half a step late)')
    p.add_argument('--force', action='store_true', help='replace an existing output bag')
    p.add_argument('--quiet', action='store_true', help='no progress output')
    return p


def _main(argv: list[str]) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    params = parse_params(args.param, parser)
    scenario = load_scenario(args.scenario).with_overrides(
        duration_s=args.duration, rate_hz=args.rate, observer=args.observer, gains=params,
        feedforward=args.feedforward, lag_compensation=args.lag_compensation)
    for warning in scenario.warnings:
        print(f'warning: {warning}', file=sys.stderr)
    tracks = run_scenario(scenario, progress=Progress(f'simulate {scenario.name}',
                                                      quiet=args.quiet))
    out = write_run_bag(args.out, tracks, scenario_yaml=scenario.to_yaml(), force=args.force)
    if not args.quiet:
        print(f'wrote {out} ({scenario.n_steps + 1} samples x {len(tracks)} vessels)',
              file=sys.stderr)
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    return run_main(_main, argv)


if __name__ == '__main__':
    sys.exit(main())
