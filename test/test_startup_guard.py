"""A node process whose start-up hangs inside DDS is ended by its guard (exit 14) and started
again once by the run scripts; a start-up that does not connect names the nodes missing.

The hang itself (a Fast DDS deadlock under load, seen with 97 processes) cannot be made on
demand: the guard is tested against a main thread blocked in C while holding the GIL, which
is what the deadlock does, and the restart with stand-in commands."""
from __future__ import annotations

import os
import subprocess
import sys
import textwrap
import time
from pathlib import Path
from types import SimpleNamespace

import pytest

from vessel_formation.nodes.base import EXIT_STARTUP_HUNG, StartBarrier

ROOT = Path(__file__).resolve().parents[1]
NODES_SH = ROOT / 'scripts' / 'lib' / 'nodes.sh'


def _guarded(body: str) -> subprocess.CompletedProcess:
    code = textwrap.dedent('''
        import ctypes, sys
        from vessel_formation.nodes import base
        base.STARTUP_GUARD_MIN_S = 0.5
        base.enable_startup_guard()
        base.startup_guard(1.0)               # 0.5 s: the stacks; SIGALRM 1 s later
    ''') + textwrap.dedent(body)
    return subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                          timeout=60)


def test_the_guard_ends_a_start_up_blocked_in_c_holding_the_gil() -> None:
    t0 = time.monotonic()
    # libc sleep through PyDLL keeps the GIL, as rclpy's create_publisher does
    proc = _guarded('ctypes.PyDLL(None).sleep(30)\nprint("not ended")\n')
    assert proc.returncode == EXIT_STARTUP_HUNG == 14, proc
    assert time.monotonic() - t0 < 20
    assert 'Timeout' in proc.stderr and '<module>' in proc.stderr, proc.stderr  # the stacks
    assert 'not ended' not in proc.stdout


def test_a_disarmed_guard_and_a_test_process_leave_the_process_alone() -> None:
    proc = _guarded('base.startup_guard(None)\nimport time; time.sleep(3)\nprint("alive")\n')
    assert proc.returncode == 0 and 'alive' in proc.stdout, proc
    code = ('from vessel_formation.nodes import base; base.STARTUP_GUARD_MIN_S = 0.1\n'
            'base.startup_guard(0.1)\nimport time; time.sleep(3); print("alive")\n')
    proc = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == 0 and 'alive' in proc.stdout, proc      # not enabled


def _nodes_script(tmp_path: Path, starts: str) -> subprocess.CompletedProcess:
    script = tmp_path / 'run.sh'
    script.write_text(textwrap.dedent(f'''
        source {NODES_SH}
        NODES_PROG=t NODES_WORK={tmp_path / 'work'} NODES_LOG_DIR={tmp_path}
        NODES_RESTART_DELAY_S=0.2
    ''') + textwrap.dedent(starts) + 'nodes_wait 1; echo "status $?"\n', encoding='utf-8')
    return subprocess.run(['bash', str(script)], capture_output=True, text=True, timeout=60)


def test_a_node_ended_by_its_guard_is_started_again_once(tmp_path: Path) -> None:
    flag = tmp_path / 'flag'
    proc = _nodes_script(tmp_path, f'''
        nodes_start /v/once bash -c 'if [[ -e {flag} ]]; then echo second; else
            touch {flag}; echo first; exit 14; fi'
        nodes_start /v/fine bash -c 'sleep 1; echo fine'
    ''')
    assert proc.stdout.split() == ['status', '0'], proc
    assert (tmp_path / 'v.once.log').read_text().split() == ['first', 'second']
    assert (tmp_path / 'v.fine.log').read_text().split() == ['fine']
    assert proc.stderr.count('its start-up made no progress') == 1, proc.stderr
    assert 'failed' not in proc.stderr, proc.stderr
    proc = _nodes_script(tmp_path, "nodes_start /v/twice bash -c 'echo again; exit 14'\n")
    assert proc.stdout.split() == ['status', '1'], proc
    assert (tmp_path / 'v.twice.log').read_text().split() == ['again', 'again']
    assert proc.stderr.count('its start-up made no progress') == 1, proc.stderr
    assert 't: /v/twice failed (exit 14; output: ' in proc.stderr, proc.stderr


def test_the_watchdog_stops_the_nodes_left_after_a_failure(tmp_path: Path) -> None:
    """One node fails, another would run for ever: TIMEOUT_S + 15 s later the watchdog stops
    it, names it and where every node's output is, and the run exits 1. (Its trap once had
    an unbalanced quote: the script died of the USR1 and left the node running.)"""
    pid_file = tmp_path / 'stuck.pid'
    proc = _nodes_script(tmp_path, f'''
        nodes_start /v/fails bash -c 'exit 3'
        nodes_start /v/stuck bash -c 'echo $$ > {pid_file}; exec sleep 1000'
    ''')
    assert proc.returncode == 1 and 'status' not in proc.stdout, proc
    assert 't: /v/fails failed (exit 3; output: ' in proc.stderr, proc.stderr
    assert (f'nodes still running after a failure; stopping them: /v/stuck (the output of '
            f'every node: {tmp_path})') in proc.stderr, proc.stderr
    assert 'unexpected EOF' not in proc.stderr, proc.stderr
    pid = int(pid_file.read_text())
    with pytest.raises(ProcessLookupError):
        os.kill(pid, 0)


def test_a_start_up_that_does_not_connect_names_the_missing_nodes() -> None:
    barrier = SimpleNamespace(
        names={'/a/sim', '/a/observer', '/b/sim', '/recorder'}, expected=4,
        seen={'/a/sim', '/recorder'}, in_graph=lambda: {'/a/sim', '/recorder', '/b/sim'})
    text = StartBarrier.status(barrier)
    assert text.startswith('2 of 4 nodes not ready: /a/observer, /b/sim'), text
    assert 'not in the ROS graph at all: /a/observer' in text
    barrier.names = None
    assert StartBarrier.status(barrier) == '2 of 4 nodes ready (/a/sim, /recorder)'
