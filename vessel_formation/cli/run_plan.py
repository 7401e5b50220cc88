"""``ros2 run vessel_formation run_plan``: validate a scenario and plan its node graph.

Writes the ROS params file every node of the run reads (``--ros-args --params-file``) and
prints one line per node to start: ``<namespace> <executable>``. ``scripts/run_formation.sh``
uses it so that a bad scenario is reported before any node starts.
"""
from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import yaml

from vessel_formation.cli.common import run_main
from vessel_formation.errors import ConfigError
from vessel_formation.lockstep import ENGINES
from vessel_formation.scenario import load_scenario


def plan(scenario_file: Path, *, duration_s: float | None, mode: str, rate_factor: float,
         input_timeout_s: float, recording: bool) -> tuple[dict[str, Any], list[str]]:
    """The params file content and the ``<namespace> <executable>`` lines."""
    scenario = load_scenario(scenario_file).with_overrides(duration_s=duration_s)
    common = {'scenario_file': str(scenario_file.resolve()), 'mode': mode,
              'rate_factor': rate_factor, 'input_timeout_s': input_timeout_s,
              'recording': recording, 'duration_s': scenario.duration_s}
    params: dict[str, Any] = {'/**': {'ros__parameters': common}}
    clock_vessel = scenario.graph.leader
    params[f'/{clock_vessel}/vessel_sim'] = {'ros__parameters': {'publish_clock': True}}
    nodes = [f'/{v} {role}' for v in scenario.vessels for role in ENGINES]
    return params, nodes


def _main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(prog='ros2 run vessel_formation run_plan',
                                description=__doc__.splitlines()[0])
    p.add_argument('scenario', type=Path)
    p.add_argument('--params-out', type=Path, required=True, help='params file to write')
    p.add_argument('--duration', type=float, metavar='S')
    p.add_argument('--mode', choices=('lockstep', 'realtime'), default='lockstep')
    p.add_argument('--rate-factor', type=float, default=1.0,
                   help='realtime mode: simulated seconds per wall second')
    p.add_argument('--timeout', type=float, default=10.0,
                   help='input timeout of every node [s, wall time]')
    p.add_argument('--recording', action='store_true', help='a recorder will join the run')
    args = p.parse_args(argv)
    if args.rate_factor <= 0:
        raise ConfigError('--rate-factor', 'must be > 0', value=args.rate_factor)
    if args.timeout <= 0:
        raise ConfigError('--timeout', 'must be > 0', value=args.timeout)
    params, nodes = plan(args.scenario, duration_s=args.duration, mode=args.mode,
                         rate_factor=args.rate_factor, input_timeout_s=args.timeout,
                         recording=args.recording)
    args.params_out.write_text(yaml.safe_dump(params, sort_keys=False), encoding='utf-8')
    print('\n'.join(nodes))
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    return run_main(_main, argv)


if __name__ == '__main__':
    sys.exit(main())
