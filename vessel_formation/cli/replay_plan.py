"""``ros2 run vessel_formation replay_plan BAG --scenario-out FILE ...``: the planning step of
``scripts/replay_reestimate.sh`` (no ROS).

It decides how a bag is replayed through live nodes and writes what the nodes read:

* **graph**: a bag that records its scenario with every topic on the scenario's sample grid
  (``simulate``, ``run_formation.sh --out``) replays through the project's node graph; the
  scenario every node reads (the recorded one, observer and gains replaced as ``reestimate``
  does) goes to ``--scenario-out``;
* **standalone**: any other bag, or any bag with ``--model``, ``--topic`` or ``--standalone``,
  replays through standalone observers (``bag_player --play``,
  docs/observer_on_your_vessel.md); ``record.yaml`` (the recorder's plan) and one params file
  ``observer_<vessel>.yaml`` per vessel go next to ``--scenario-out``.

It prints the kind (``graph`` or ``standalone``) and then the vessels, one a line. Exit
status 2 on bad input (naming the bag, topic or option), nothing written.
"""
from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from vessel_formation.bag import read_run_bag
from vessel_formation.cli.common import parse_params, run_main
from vessel_formation.errors import BagError, VesselFormationError
from vessel_formation.reestimation import parse_models, parse_topics, plan_reestimation
from vessel_formation.replay import PLAY_ROLES, plan_standalone_replay
from vessel_formation.scenario import scenario_from_yaml
from vessel_formation.wire.names import ODOM, WRENCH_FIELDS, topic


def plan_replay(bag: Path, scenario_out: Path, *, observer: str | None,
                params: dict[str, Any], lag_compensation: bool | None) -> list[str]:
    """Check that ``bag`` can be replayed through the node graph, write the replay's scenario
    file, and return the vessels. Raises BagError/ConfigError naming the bag and topic."""
    run = read_run_bag(bag, roles=PLAY_ROLES)
    if not run.scenario_yaml:
        raise BagError(f'{bag}: records no scenario; the node graph needs one (use '
                       '`reestimate --model ...` for such bags)')
    plan = plan_reestimation(run, method=observer, params=params,
                             lag_compensation=lag_compensation)
    try:
        scenario = scenario_from_yaml(plan.scenario_yaml, source=f'{bag} (recorded scenario)')
    except VesselFormationError as err:
        raise BagError(f'{bag}: its recorded scenario is not a complete scenario file ({err});'
                       ' use `reestimate` for it') from err
    grid = np.arange(scenario.n_steps + 1, dtype=np.int64) * scenario.period_ns
    for vessel, track in run.tracks.items():
        if vessel not in scenario.vessels:
            raise BagError(f'{bag}: vessel {vessel} is not in the recorded scenario')
        for role in PLAY_ROLES:
            attr = 'nu' if role == ODOM else WRENCH_FIELDS[role]
            if getattr(track, attr) is None:
                raise BagError(f'{bag}: topic {topic(vessel, role)} is missing; the replay '
                               'records every scenario topic (use `reestimate` for this bag)')
            if not np.array_equal(track.stamps(role), grid):
                raise BagError(f'{bag}: topic {topic(vessel, role)}: stamps are not the '
                               f'scenario\'s grid (k x {scenario.period_ns} ns, '
                               f'k = 0..{scenario.n_steps}); use `reestimate` for this bag')
    missing = [v for v in scenario.vessels if v not in run.tracks]
    if missing:
        raise BagError(f'{bag}: the recorded scenario has vessels without odometry in the bag: '
                       f'{missing}')
    scenario_out.write_text(plan.scenario_yaml, encoding='utf-8')
    for warning in plan.warnings:
        print(f'warning: {warning}', file=sys.stderr)
    return list(run.tracks)


def write_standalone_plan(bag: Path, work_dir: Path, **options: Any) -> list[str]:
    """Plan a replay of ``bag`` through standalone observers
    (:func:`vessel_formation.replay.plan_standalone_replay`): writes ``record.yaml`` (the
    recorder's plan) and one params file ``observer_<vessel>.yaml`` per vessel into
    ``work_dir``; returns the vessels."""
    plan = plan_standalone_replay(bag, work_dir, **options)
    record = {'description': plan.description,
              'topics': {t: {'type': msgtype, 'count': n}
                         for t, (msgtype, n) in plan.record.items()}}
    (work_dir / RECORD_PLAN).write_text(yaml.safe_dump(record, sort_keys=False),
                                        encoding='utf-8')
    for vessel, params in plan.vessels.items():
        text = yaml.safe_dump({f'/{vessel}/observer': {'ros__parameters': params}},
                              sort_keys=False)
        (work_dir / f'observer_{vessel}.yaml').write_text(text, encoding='utf-8')
    for warning in plan.warnings:
        print(f'warning: {warning}', file=sys.stderr)
    return list(plan.vessels)


#: the recorder's plan of a standalone replay (see :func:`write_standalone_plan`)
RECORD_PLAN = 'record.yaml'


def _main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(prog='ros2 run vessel_formation replay_plan',
                                description='Plan a replay of BAG through live observer '
                                            'nodes (scripts/replay_reestimate.sh). Prints the '
                                            'kind of replay (graph: the project\'s node '
                                            'graph; standalone: standalone observers) and '
                                            'the vessels, one a line.')
    p.add_argument('bag', type=Path, metavar='BAG', help='the bag to replay')
    p.add_argument('--scenario-out', type=Path, required=True,
                   help='scenario file to write for the replay nodes (graph); the standalone '
                        'plan files go into its directory')
    p.add_argument('--observer', metavar='NAME')
    p.add_argument('--param', action='append', default=[], metavar='NAME=VALUE')
    p.add_argument('--model', action='append', default=[], metavar='VESSEL=PRESET|FILE')
    p.add_argument('--topic', action='append', default=[], metavar='VESSEL:ROLE=TOPIC')
    p.add_argument('--standalone', action='store_true',
                   help='standalone observers even for a bag the graph could replay')
    p.add_argument('--no-lag-compensation', dest='lag_compensation', action='store_false',
                   default=None)
    args = p.parse_args(argv)
    params = parse_params(args.param, p)
    mapped = bool(args.model or args.topic or args.standalone)
    if not mapped:
        try:
            vessels = plan_replay(args.bag, args.scenario_out, observer=args.observer,
                                  params=params, lag_compensation=args.lag_compensation)
            print('\n'.join(['graph', *vessels]))
            return 0
        except BagError as err:          # not the graph's kind of bag: standalone observers
            graph_error = err
    vessels = write_standalone_plan(args.bag, args.scenario_out.parent,
                                    topics=parse_topics(args.topic),
                                    models=parse_models(args.model), method=args.observer,
                                    params=params, lag_compensation=args.lag_compensation)
    if not mapped:
        print(f'note: {graph_error}; replaying through standalone observers', file=sys.stderr)
    print('\n'.join(['standalone', *vessels]))
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    return run_main(_main, argv)


if __name__ == '__main__':
    sys.exit(main())
