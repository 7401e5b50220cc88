"""What a failed multi-process bench run leaves to diagnose it: every process's output in a
directory of its own (``run_formation.sh --log-dir``), and a short report that names the
directory and quotes the *earliest* warnings and errors of the run, not only its end (a run
whose nodes gave up prints mostly the consequences: timeouts, teardown warnings)."""
from __future__ import annotations

import re
import time
from collections import Counter
from pathlib import Path

#: the script's own output, in the same directory
SCRIPT_LOG = 'run_formation.log'
#: a ROS log line: ``[LEVEL] [<unix time>] [<logger>]: <message>``
ROS_LINE = re.compile(r'^\[(WARN|ERROR|FATAL)\] \[(\d+(?:\.\d+)?)\] \[([^\]]*)\]: (.*)$')
#: lines without a time stamp that say why a process ended (the nodes' own ``error: ...``,
#: the teardown guard's warning, a Python traceback or fatal error)
UNTIMED = ('error:', 'warning:', 'Traceback', 'Fatal Python error')
#: ``run_formation: <name> failed (exit <code>; output: <its log file>)...``
#: (scripts/lib/nodes.sh, which names the files)
FAILED = re.compile(r'^run_formation: (.+?) failed \(exit (\d+)(?:; output: ([^)]*))?')
STOPPED = re.compile(r'^run_formation: nodes still running after a failure; stopping them: '
                     r'([^ (]*)')
#: quoted lines are cut to this many characters
LINE_CHARS = 400


def _cut(text: str) -> str:
    return text if len(text) <= LINE_CHARS else text[:LINE_CHARS - 3] + '...'


def _clock(stamp: float) -> str:
    return time.strftime('%H:%M:%S', time.gmtime(stamp)) + f'.{int(stamp % 1 * 1000):03d}'


def node_logs(log_dir: Path) -> dict[str, list[str]]:
    """Each process's log (file stem -> lines), the script's own left out."""
    return {p.stem: p.read_text(encoding='utf-8', errors='replace').splitlines()
            for p in sorted(log_dir.glob('*.log')) if p.name != SCRIPT_LOG}


def earliest(logs: dict[str, list[str]], count: int) -> tuple[list[str], int]:
    """The ``count`` earliest WARN/ERROR/FATAL lines over every log, oldest first, as
    ``HH:MM:SS.mmm UTC <process> [LEVEL] <message>``; and how many there are in all."""
    found = []
    for name, lines in logs.items():
        for line in lines:
            m = ROS_LINE.match(line)
            if m:
                found.append((float(m.group(2)), name, m.group(1), m.group(4)))
    found.sort()
    return ([_cut(f'{_clock(t)} {name} [{level}] {msg}') for t, name, level, msg
             in found[:count]], len(found))


def untimed(lines: list[str], count: int) -> list[str]:
    """A log's first ``count`` lines that say why its process ended without a time stamp."""
    return [_cut(line) for line in lines if line.startswith(UNTIMED)][:count]


def failure_report(log_dir: Path, returncode: int, wall_s: float, *,
                   earliest_count: int = 8, tail_lines: int = 5) -> str:
    """The error of a failed ``run_formation.sh --log-dir`` run: its first line names the
    directory that keeps every process's output; then the exit codes, the first process to
    fail, the run's earliest warnings and errors, that process's own error lines, and the
    script's last lines."""
    script = (log_dir / SCRIPT_LOG).read_text(encoding='utf-8', errors='replace').splitlines() \
        if (log_dir / SCRIPT_LOG).is_file() else []
    logs = node_logs(log_dir)
    matches = [m for m in map(FAILED.match, script) if m]
    failed = [(m.group(1), int(m.group(2))) for m in matches]
    stopped = next((m.group(1) for m in map(STOPPED.match, script) if m), '')
    out = [f'run_formation.sh failed (exit {returncode}) after {wall_s:.0f} s; every '
           f"process's output is kept in {log_dir}"]
    if failed:
        codes = Counter(code for _, code in failed)
        out.append(f'{len(failed)} of {len(logs)} processes failed (exit '
                   + ', '.join(f'{code}: {n}' for code, n in sorted(codes.items()))
                   + f'); first to fail: {failed[0][0]} (exit {failed[0][1]})')
    if stopped:
        names = stopped.split(',')
        out.append(f'{len(names)} still running after the failure, stopped by the script: '
                   + _cut(', '.join(names)))
    lines, total = earliest(logs, earliest_count)
    if lines:
        out.append(f'earliest warnings and errors ({len(lines)} of {total}):')
        out += [f'  {line}' for line in lines]
    if failed and matches[0].group(3):
        own = untimed(logs.get(Path(matches[0].group(3)).stem, []), 5)
        if own:
            out.append(f'{failed[0][0]}, its untimed error lines:')
            out += [f'  {line}' for line in own]
    if script:
        out.append("run_formation.sh's last lines:")
        out += [f'  {_cut(line)}' for line in script[-tail_lines:]]
    return '\n'.join(out)
