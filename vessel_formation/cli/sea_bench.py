"""``ros2 run vessel_formation sea_bench``: the step cost of the sea state and the thrusters.

    sea_bench [--scenario config/sea_state_moderate.yaml] [--duration 10] [--repeat 5] [--json]

Runs the scenario in process (as ``bench``'s core row: every engine's step timed) as it is and
with its ``environment:`` and ``actuators:`` sections removed (calm water, ideal actuators),
alternating the two in one process, and prints the median core step cost per vessel [us] of
each, per role and in total, and their ratio. Steps are timed in thread CPU time
(``time.thread_time``), not wall time, so that a loaded machine's preemptions do not land in
one run's numbers. The budget (issue 12): the environment and the thrusters add at most 25 %
to the core step cost per vessel. On a shared machine absolute numbers vary, the ratio less.
"""
from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from vessel_formation import simulation
from vessel_formation.cli.common import run_main
from vessel_formation.cli.runs import default_scenario
from vessel_formation.errors import ConfigError
from vessel_formation.lockstep import ENGINES, scenario_engines
from vessel_formation.scenario import Scenario, scenario_from_config
from vessel_formation.validate import read_yaml_file

#: the budget: core step cost at sea / in calm water, per vessel
BUDGET_RATIO = 1.25


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog='ros2 run vessel_formation sea_bench',
                                description='Core step cost per vessel with and without the '
                                            'sea state and thrusters, side by side.')
    p.add_argument('--scenario', type=Path,
                   default=default_scenario().parent / 'sea_state_moderate.yaml',
                   help='a scenario with environment: (and actuators:) (default %(default)s)')
    p.add_argument('--duration', type=float, default=10.0, help='simulated time [s]')
    p.add_argument('--repeat', type=int, default=5, help='runs of each (medians quoted)')
    p.add_argument('--json', action='store_true', help='print one JSON object on stdout')
    return p


def timed_run(scenario: Scenario) -> dict[str, float]:
    """run_scenario with every engine's step timed in thread CPU time: us per vessel and
    sample, per role and in total."""
    spent = dict.fromkeys(ENGINES, 0.0)
    engines = scenario_engines(scenario)
    clock = time.thread_time

    def timed(engine: Any) -> None:
        step, role = engine._step, engine.role

        def run(k: int) -> Any:
            t0 = clock()
            out = step(k)
            spent[role] += clock() - t0
            return out
        engine._step = run
    for engine in engines:
        timed(engine)
    simulation.scenario_engines = lambda sc: engines
    try:
        simulation.run_scenario(scenario)
    finally:
        simulation.scenario_engines = scenario_engines
    per = (scenario.n_steps + 1) * len(scenario.vessels)
    out = {role: 1e6 * t / per for role, t in spent.items()}
    out['total'] = sum(out.values())
    return out


def _main(argv: list[str]) -> int:
    args = build_parser().parse_args(argv)
    if args.repeat < 1:
        raise ConfigError('--repeat', 'must be at least 1', value=args.repeat)
    cfg = read_yaml_file(args.scenario, what='scenario')
    if 'environment' not in cfg:
        raise ConfigError('environment', 'the scenario has no environment: section',
                          value=str(args.scenario), source=str(args.scenario))
    cfg['scenario']['duration_s'] = float(args.duration)
    calm = {k: v for k, v in cfg.items() if k not in ('environment', 'actuators')}
    runs: dict[str, list[dict[str, float]]] = {'calm': [], 'sea': []}
    scenarios = {'calm': scenario_from_config(calm, source=str(args.scenario)),
                 'sea': scenario_from_config(cfg, source=str(args.scenario))}
    for rep in range(args.repeat):
        for name in ('calm', 'sea'):              # alternate: same load on both
            print(f'sea_bench: {name}, run {rep + 1}/{args.repeat}', file=sys.stderr,
                  flush=True)
            runs[name].append(timed_run(scenarios[name]))
    med = {name: {k: statistics.median(r[k] for r in rs) for k in rs[0]}
           for name, rs in runs.items()}
    ratio = med['sea']['total'] / med['calm']['total']
    result: dict[str, Any] = {
        'scenario': str(args.scenario), 'duration_s': args.duration, 'repeat': args.repeat,
        'core_us_per_vessel_step': med, 'ratio_total': ratio, 'budget_ratio': BUDGET_RATIO,
        'within_budget': ratio <= BUDGET_RATIO,
        'runs': runs}
    if args.json:
        json.dump(result, sys.stdout)
        sys.stdout.write('\n')
        return 0
    roles = list(med['calm'])
    print(f"{'core step cost per vessel [us], median of ' + str(args.repeat):<48}"
          f"{'calm':>10}{'at sea':>10}{'ratio':>8}")
    for k in roles:
        c, s = med['calm'][k], med['sea'][k]
        print(f'{k:<48}{c:>10.1f}{s:>10.1f}{s / c if c else float("nan"):>8.3f}')
    print(f"at sea / calm (total): {ratio:.3f}; budget {BUDGET_RATIO:.2f}: "
          f"{'met' if ratio <= BUDGET_RATIO else 'NOT met'}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    return run_main(_main, argv)


if __name__ == '__main__':
    sys.exit(main())
