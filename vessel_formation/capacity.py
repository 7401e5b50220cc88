"""Will a node graph fit in this machine's memory? (ROS-free; used by run_formation.sh).

Each node process holds a Python interpreter, rclpy, numpy and a Fast DDS participant. The
peaks below are the VmHWM measured by ``bench`` on the project machine (docs/performance.md,
"Memory"); a run needs roughly their sum, which is checked against ``MemAvailable`` before
anything starts. ``python -m vessel_formation.capacity --nodes K --vessel-nodes M
[--recorder]`` prints nothing and exits 0 if the run fits, else names the numbers and exits 2.
"""
from __future__ import annotations

import argparse
import resource
import sys
from collections.abc import Sequence
from pathlib import Path

from vessel_formation.errors import ConfigError

#: measured peak resident set per process [MB] (bench, VmHWM, max over the runs)
PEAK_MB = {'node': 90.0, 'vessel_nodes': 110.0, 'recorder': 125.0, 'ros2 run wrapper': 15.0}
#: refuse a run that would need more than this share of the available memory
MAX_SHARE = 0.9


def vm_hwm_mb() -> float:
    """This process's peak resident set [MB] (VmHWM; ru_maxrss where /proc is missing)."""
    for ln in Path('/proc/self/status').read_text().splitlines():
        if ln.startswith('VmHWM:'):
            return int(ln.split()[1]) / 1024
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def needed_mb(nodes: int, vessel_nodes: int, recorder: bool) -> float:
    """Estimated peak memory [MB] of a run: processes times their measured peaks, plus one
    ``ros2 run`` wrapper per process."""
    processes = nodes + vessel_nodes + int(recorder)
    return (nodes * PEAK_MB['node'] + vessel_nodes * PEAK_MB['vessel_nodes']
            + int(recorder) * PEAK_MB['recorder'] + processes * PEAK_MB['ros2 run wrapper'])


def available_mb(meminfo: Path = Path('/proc/meminfo')) -> float | None:
    """``MemAvailable`` [MB], or None where the kernel does not say."""
    try:
        for line in meminfo.read_text().splitlines():
            if line.startswith('MemAvailable:'):
                return int(line.split()[1]) / 1024
    except OSError:
        return None
    return None


def check(nodes: int, vessel_nodes: int, recorder: bool, available: float | None) -> None:
    """Raise :class:`ConfigError` with the numbers if the run would not fit."""
    need = needed_mb(nodes, vessel_nodes, recorder)
    if available is not None and need > MAX_SHARE * available:
        processes = nodes + vessel_nodes + int(recorder)
        hint = (' (--process-per vessel needs about a quarter of the processes)'
                if nodes else '')
        raise ConfigError('scenario', f'the run needs {processes} node processes, about '
                          f'{need:.0f} MB at the measured peaks ({PEAK_MB["node"]:.0f} MB per '
                          f'node, {PEAK_MB["vessel_nodes"]:.0f} MB per vessel_nodes process), '
                          f'but only {available:.0f} MB of memory are available{hint}')


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog='python -m vessel_formation.capacity',
                                description=__doc__.splitlines()[0])
    p.add_argument('--nodes', type=int, default=0, help='one-node processes')
    p.add_argument('--vessel-nodes', type=int, default=0, help='vessel_nodes processes')
    p.add_argument('--recorder', action='store_true', help='a recorder process too')
    args = p.parse_args(argv)
    try:
        check(args.nodes, args.vessel_nodes, args.recorder, available_mb())
    except ConfigError as err:
        print(f'run_formation: {err}', file=sys.stderr)
        return 2
    return 0


if __name__ == '__main__':
    sys.exit(main())
