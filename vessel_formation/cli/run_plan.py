"""``ros2 run vessel_formation run_plan``: validate a scenario and plan its node graph.

Writes the ROS params file every node of the run reads (``--ros-args --params-file``) and
prints one line per process to start: ``<namespace> <executable> [<argument>...]`` (namespace
``/`` where the nodes name their own: ``vessel_nodes --vessels``). ``scripts/run_formation.sh``
uses it so that a bad scenario is reported before any node starts.

``--vessels`` limits the printed nodes to some vessels, for a run split across hosts: every
host plans the same run (same scenario and options, so the same params and the same start
barrier count) and starts only its share.
"""
from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import yaml

from vessel_formation.cli.common import run_main
from vessel_formation.errors import ConfigError
from vessel_formation.lockstep import ENGINES
from vessel_formation.scenario import load_scenario
from vessel_formation.wire.names import STARTUP_S_PER_PROCESS, STARTUP_TIMEOUT_S, parse_vessels

#: the ways ``run_formation.sh --process-per`` may split a run into processes
PROCESS_PER = ('node', 'vessel', 'group')


def default_processes() -> int:
    """``--process-per group``'s default process count: the CPUs this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:              # not Linux
        return os.cpu_count() or 1


def group_count(vessels: int, processes: int | None = None) -> int:
    """The process count of a ``--process-per group`` run of ``vessels`` vessels:
    ``processes`` where given, else one per CPU (:func:`default_processes`), at most one per
    vessel."""
    return processes or min(default_processes(), max(1, vessels))


#: the recorder's process takes this many times the others' share of the vessels. Once 1.4
#: (5 + 7 at N = 12), when the other processes wrote every topic to the recorder over DDS
#: and a vessel in the recorder's process saved its DDS writes; since they send them in
#: bundles (``--bundle``), a vessel there saves little and recording costs the process more
#: than two vessels do: N = 12, P = 2, run-phase CPU per step of the two processes (other
#: process / recorder's): 5 + 7 1240 / 1900 us, 6 + 6 1960 / 2450, 7 + 5 1620 / 1985
#: (docs/performance.md, "The recorder's traffic in batches")
RECORDER_REMOTE_COST = 0.8


def vessel_blocks(vessels: Sequence[str], processes: int, *,
                  recorder_last: bool = False) -> list[list[str]]:
    """``vessels`` in ``processes`` contiguous blocks of their order, as equal as possible
    (the first ``len % processes`` one larger): on a ring, or any graph whose neighbours are
    near in the scenario's order, that leaves the fewest edges between processes.

    ``recorder_last``: the last process hosts the recorder; it gets ``RECORDER_REMOTE_COST``
    times the others' share of the vessels (12 vessels in 2: 7 and 5; 24: 13 and 11)."""
    n = len(vessels)
    if recorder_last and processes > 1:
        last = min(n - (processes - 1), max(1, round(
            n * RECORDER_REMOTE_COST / (processes - 1 + RECORDER_REMOTE_COST))))
        return vessel_blocks(vessels[:n - last], processes - 1) + [list(vessels[n - last:])]
    size, extra = divmod(n, processes)
    out, i = [], 0
    for b in range(processes):
        k = size + (b < extra)
        out.append(list(vessels[i:i + k]))
        i += k
    return [block for block in out if block]


#: where ``run_formation.sh --recorder`` may run the recorder: a process of its own, or in the
#: last ``--process-per group`` process (``vessel_nodes --record``)
RECORDER = ('own', 'group')


def recorder_in_group(scenario: Any, *, process_per: str, recording_here: bool,
                      split: bool, recorder: str | None = None) -> bool:
    """True if the recorder runs in the last group process, False for a process of its own.

    Default (``recorder`` None): in the group process when that can be -- ``--process-per
    group``, the recorder on this host of an unsplit run, no ``faults.kill`` (a killed node
    takes its whole process down, which must not be the recorder's) -- since its own group's
    messages then reach it in process instead of over DDS (docs/performance.md, "The
    recorder in a group process"). ``'group'`` where it cannot be is an error."""
    if recorder is not None and recorder not in RECORDER:
        raise ConfigError('--recorder', f'must be one of {", ".join(RECORDER)}', value=recorder)
    if recorder == 'own':
        return False
    why = ('only with --process-per group' if process_per != 'group'
           else 'needs the recorder on this host (--out)' if not recording_here
           else 'not in a split run (--vessels, --remote-recorder): the recorder runs in a '
                'process of its own there' if split
           else 'not with faults.kill (a killed node ends its whole process): the recorder '
                'runs in a process of its own' if scenario.faults.kill
           else None)
    if why is not None and recorder == 'group':
        raise ConfigError('--recorder', why, value=recorder)
    return why is None


def bundles_here(scenario: Any, *, process_per: str, recording_here: bool,
                 split: bool) -> bool:
    """True if the ``vessel_nodes`` processes that do not host the recorder send it their
    topics in batches (``--bundle``; the recorder's ``bundles`` parameter names their
    vessels, one block per process): with ``--process-per vessel`` or ``group``, the recorder
    on this host of an unsplit run (the plan then knows every process's vessels; a split
    run's hosts plan their own shares) and no ``faults.kill`` (a killed process would take
    its last unsent batch along, which per topic was on the wire already)."""
    return (process_per in ('vessel', 'group') and recording_here and not split
            and not scenario.faults.kill)


def plan(scenario_file: Path, *, duration_s: float | None, mode: str, rate_factor: float,
         input_timeout_s: float, recording: bool, startup_timeout_s: float | None = None,
         vessels: list[str] | None = None, process_per: str = 'node',
         processes: int | None = None, recorder: str | None = None,
         recording_here: bool = False) -> tuple[dict[str, Any], list[str]]:
    """The params file content and the ``<namespace> <executable> [<argument>...]`` lines.

    The params describe the whole run whichever ``vessels`` (default: all) this host starts,
    so that hosts which plan the same run agree on every parameter and the barrier count.
    ``process_per='vessel'`` starts a vessel's four nodes in one ``vessel_nodes`` process;
    ``'group'`` starts this host's vessels in ``processes`` (default: one per CPU, at most
    one per vessel) ``vessel_nodes --vessels ...`` processes, contiguous blocks of the
    scenario's order (namespace ``/``: each node is in its vessel's). ``recording_here``:
    the recorder runs on this host; in the last group process (its line ends in
    ``--record``) where :func:`recorder_in_group` says so.
    """
    if process_per not in PROCESS_PER:
        raise ConfigError('--process-per', f'must be one of {", ".join(PROCESS_PER)}',
                          value=process_per)
    if processes is not None and process_per != 'group':
        raise ConfigError('--processes', 'only with --process-per group', value=processes)
    if processes is not None and (isinstance(processes, bool) or not isinstance(processes, int)
                                  or processes < 1):
        raise ConfigError('--processes', 'must be an integer >= 1', value=processes)
    scenario = load_scenario(scenario_file).with_overrides(duration_s=duration_s)
    if mode == 'lockstep':
        scenario.faults.check_lockstep(str(scenario_file))
    split_run = vessels is not None
    if vessels is None:
        vessels = list(scenario.vessels)
    unknown = [v for v in vessels if v not in scenario.vessels]
    if unknown:
        raise ConfigError('--vessels', f'not a vessel of the scenario; valid: '
                          f'{", ".join(scenario.vessels)}', value=','.join(unknown),
                          source=str(scenario_file))
    here = [v for v in scenario.vessels if v in vessels]     # in the scenario's order
    if processes is not None and here and processes > len(here):
        raise ConfigError('--processes', f'more processes than the {len(here)} vessels '
                          'this host starts', value=processes)
    groups = group_count(len(here), processes)
    in_group = recorder_in_group(scenario, process_per=process_per,
                                 recording_here=recording and recording_here,
                                 split=split_run,
                                 recorder=recorder)
    common = {'scenario_file': str(scenario_file.resolve()), 'mode': mode,
              'rate_factor': rate_factor, 'input_timeout_s': input_timeout_s,
              'recording': recording, 'duration_s': scenario.duration_s}
    if startup_timeout_s is None:           # derived from the work: the run's process count
        # a group process creates its vessels' nodes one after the other and each announces
        # its endpoints: its start-up grows with the vessels, not the processes (N = 24 in
        # 2 processes: 18-28 s, one process per vessel 28-44 s), so it is allowed as much as
        # one process per vessel
        n = len(scenario.vessels)
        count = n * len(ENGINES) if process_per == 'node' else n
        count += int(recording)
        startup_timeout_s = max(STARTUP_TIMEOUT_S, STARTUP_S_PER_PROCESS * count)
    common['startup_timeout_s'] = startup_timeout_s
    params: dict[str, Any] = {'/**': {'ros__parameters': common}}
    clock_vessel = scenario.graph.leader
    params[f'/{clock_vessel}/vessel_sim'] = {'ros__parameters': {'publish_clock': True}}
    bundle = bundles_here(scenario, process_per=process_per,
                          recording_here=recording and recording_here, split=split_run)
    if process_per == 'group':
        blocks = vessel_blocks(here, groups, recorder_last=in_group)
        nodes = [f'/ vessel_nodes --vessels {",".join(block)}' for block in blocks]
        if in_group:
            nodes[-1] += ' --record'
    else:
        roles = list(ENGINES) if process_per == 'node' else ['vessel_nodes']
        nodes = [f'/{v} {role}' for v in here for role in roles]
        blocks = [[v] for v in here]
    if bundle:
        senders = blocks[:-1] if in_group else blocks
        nodes = [line + ' --bundle' if i < len(senders) else line
                 for i, line in enumerate(nodes)]
        params['/recorder'] = {'ros__parameters': {
            'bundles': ';'.join(','.join(block) for block in senders)}}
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
    p.add_argument('--startup-timeout', type=float, metavar='S',
                   help='startup timeout of every node [s, wall time]; default: '
                        f'{STARTUP_S_PER_PROCESS:g} s per node process of the run (per vessel '
                        'with --process-per vessel or group) and the recorder, at least '
                        f'{STARTUP_TIMEOUT_S:g} s')
    p.add_argument('--recording', action='store_true',
                   help='a recorder will join the run (on this host or another)')
    p.add_argument('--vessels', metavar='V1,V2',
                   help='print only these vessels\' nodes (a run split across hosts); '
                        "'' for none")
    p.add_argument('--process-per', choices=PROCESS_PER, default='node',
                   help='one process per node (default), per vessel (its four nodes in one '
                        '`vessel_nodes` process) or per group of vessels (`vessel_nodes '
                        '--vessels`, --processes of them): fewer processes, same graph and '
                        'numbers')
    p.add_argument('--processes', type=int, metavar='P',
                   help='--process-per group: this host\'s vessels in P processes, '
                        'contiguous blocks of the scenario\'s order (default: one per CPU, '
                        f'here {default_processes()}, at most one per vessel)')
    p.add_argument('--recorder', metavar='WHERE',
                   help='with --record-here: where the recorder runs, own (a process of its '
                        'own) or group (in the last --process-per group process); default '
                        'group where it can be (an unsplit group run without faults.kill), '
                        'else own')
    p.add_argument('--record-here', action='store_true',
                   help='the recorder runs on this host (run_formation.sh --out)')
    args = p.parse_args(argv)
    if args.rate_factor <= 0:
        raise ConfigError('--rate-factor', 'must be > 0', value=args.rate_factor)
    if args.timeout <= 0:
        raise ConfigError('--timeout', 'must be > 0', value=args.timeout)
    if args.startup_timeout is not None and not args.startup_timeout > 0:
        raise ConfigError('--startup-timeout', 'must be > 0', value=args.startup_timeout)
    vessels = None if args.vessels is None else parse_vessels(args.vessels)
    params, nodes = plan(args.scenario, duration_s=args.duration, mode=args.mode,
                         rate_factor=args.rate_factor, input_timeout_s=args.timeout,
                         recording=args.recording, startup_timeout_s=args.startup_timeout,
                         vessels=vessels, process_per=args.process_per,
                         processes=args.processes, recorder=args.recorder,
                         recording_here=args.record_here)
    args.params_out.write_text(yaml.safe_dump(params, sort_keys=False), encoding='utf-8')
    if nodes:
        print('\n'.join(nodes))
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    return run_main(_main, argv)


if __name__ == '__main__':
    sys.exit(main())
