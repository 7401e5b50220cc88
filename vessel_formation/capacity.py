"""Will a node graph fit in this machine's memory? (ROS-free; used by run_formation.sh).

Each node process holds a Python interpreter, rclpy, numpy and a Fast DDS participant. The
peaks below are the VmHWM measured by ``bench`` on the project machine (docs/performance.md,
"Memory"); a run needs roughly their sum, which is checked against ``MemAvailable`` before
anything starts. ``python -m vessel_formation.capacity --nodes K --vessel-nodes M
[--groups V1,V2] [--recorder]``, or ``--plan TEXT`` (``run_plan``'s lines), prints nothing and
exits 0 if the run fits, else names the numbers and exits 2.
"""
from __future__ import annotations

import argparse
import resource
import sys
from collections.abc import Sequence
from pathlib import Path

from vessel_formation.errors import ConfigError

#: measured peak resident set per process [MB] (bench, VmHWM, max over the runs)
#: (``group vessel``: each further vessel of a ``vessel_nodes --vessels`` process; measured 86-90
#: MB for one vessel, 111 MB for 6 and 173 MB for 12, ring N = 12 and 24, 10 s)
#: (``group recorder``: a recorder hosted in a ``vessel_nodes --record`` process, on top of
#: the process's vessels: measured 124 MB against 109-110 MB without it, ring N = 12 (6
#: vessels), 10 s; 208 MB for 14 vessels and it at N = 24, against 169 MB for 12 without)
PEAK_MB = {'node': 90.0, 'vessel_nodes': 110.0, 'recorder': 125.0, 'ros2 run wrapper': 15.0,
           'group vessel': 10.0, 'group recorder': 20.0}
#: refuse a run that would need more than this share of the available memory
MAX_SHARE = 0.9


def vm_hwm_mb() -> float:
    """This process's peak resident set [MB] (VmHWM; ru_maxrss where /proc is missing)."""
    for ln in Path('/proc/self/status').read_text().splitlines():
        if ln.startswith('VmHWM:'):
            return int(ln.split()[1]) / 1024
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def group_mb(vessels: int) -> float:
    """Estimated peak [MB] of a ``vessel_nodes --vessels`` process of ``vessels`` vessels:
    one vessel's process and each further vessel's four nodes (a hosted recorder on top:
    ``PEAK_MB['group recorder']``, :func:`needed_mb`)."""
    return PEAK_MB['vessel_nodes'] + (vessels - 1) * PEAK_MB['group vessel']


def needed_mb(nodes: int, vessel_nodes: int, recorder: bool,
              groups: Sequence[int] = (), group_recorder: bool = False) -> float:
    """Estimated peak memory [MB] of a run: processes times their measured peaks, plus one
    ``ros2 run`` wrapper per process; ``groups``: the vessel count of each group process,
    ``group_recorder``: one of them hosts the recorder (``recorder``: a process of its own)."""
    processes = nodes + vessel_nodes + len(groups) + int(recorder)
    return (nodes * PEAK_MB['node'] + vessel_nodes * PEAK_MB['vessel_nodes']
            + sum(group_mb(k) for k in groups) + int(group_recorder) * PEAK_MB['group recorder']
            + int(recorder) * PEAK_MB['recorder'] + processes * PEAK_MB['ros2 run wrapper'])


def plan_processes(text: str) -> tuple[int, int, list[int], bool]:
    """(one-node processes, one-vessel ``vessel_nodes`` processes, vessels of each group
    process, whether one hosts the recorder) of ``run_plan``'s lines ``<namespace>
    <executable> [--vessels V1,V2 [--record]]``."""
    nodes, vessel_nodes, groups, group_recorder = 0, 0, [], False
    for line in text.splitlines():
        words = line.split()
        if len(words) < 2:
            continue
        if '--vessels' in words[2:-1]:
            groups.append(len(words[words.index('--vessels') + 1].split(',')))
            group_recorder = group_recorder or '--record' in words
        elif words[1] == 'vessel_nodes':
            vessel_nodes += 1
        else:
            nodes += 1
    return nodes, vessel_nodes, groups, group_recorder


def available_mb(meminfo: Path = Path('/proc/meminfo')) -> float | None:
    """``MemAvailable`` [MB], or None where the kernel does not say."""
    try:
        for line in meminfo.read_text().splitlines():
            if line.startswith('MemAvailable:'):
                return int(line.split()[1]) / 1024
    except OSError:
        return None
    return None


def check(nodes: int, vessel_nodes: int, recorder: bool, available: float | None,
          groups: Sequence[int] = (), group_recorder: bool = False) -> None:
    """Raise :class:`ConfigError` with the numbers if the run would not fit."""
    need = needed_mb(nodes, vessel_nodes, recorder, groups, group_recorder)
    if available is not None and need > MAX_SHARE * available:
        processes = nodes + vessel_nodes + len(groups) + int(recorder)
        hint = (' (--process-per vessel needs about a quarter of the processes, '
                '--process-per group fewer still)' if nodes
                else ' (--process-per group --processes P runs them in P processes)'
                if vessel_nodes else '')
        per_group = (f', {group_mb(1):.0f} MB + {PEAK_MB["group vessel"]:.0f} MB per further '
                     'vessel per vessel_nodes --vessels process' if groups else '')
        raise ConfigError('scenario', f'the run needs {processes} node processes, about '
                          f'{need:.0f} MB at the measured peaks ({PEAK_MB["node"]:.0f} MB per '
                          f'node, {PEAK_MB["vessel_nodes"]:.0f} MB per vessel_nodes process'
                          f'{per_group}), but only {available:.0f} MB of memory are '
                          f'available{hint}')


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog='python -m vessel_formation.capacity',
                                description=__doc__.splitlines()[0])
    p.add_argument('--nodes', type=int, default=0, help='one-node processes')
    p.add_argument('--vessel-nodes', type=int, default=0, help='vessel_nodes processes')
    p.add_argument('--groups', default='', metavar='K1,K2',
                   help='vessels of each vessel_nodes --vessels process')
    p.add_argument('--plan', metavar='TEXT', help="run_plan's lines: count the processes "
                   'from them (instead of --nodes, --vessel-nodes, --groups)')
    p.add_argument('--recorder', action='store_true', help='a recorder process too')
    args = p.parse_args(argv)
    try:
        groups = [int(k) for k in args.groups.split(',') if k.strip()]
    except ValueError:
        p.error(f'--groups: expects comma-separated vessel counts (got {args.groups!r})')
    nodes, vessel_nodes, group_recorder = args.nodes, args.vessel_nodes, False
    if args.plan is not None:
        nodes, vessel_nodes, groups, group_recorder = plan_processes(args.plan)
    try:
        check(nodes, vessel_nodes, args.recorder, available_mb(), groups, group_recorder)
    except ConfigError as err:
        print(f'run_formation: {err}', file=sys.stderr)
        return 2
    return 0


if __name__ == '__main__':
    sys.exit(main())
