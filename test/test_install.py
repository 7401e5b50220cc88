"""The package works from an install tree alone: the checkout's scripts, configs and sources
are never needed once colcon has installed it (issue: works from an install)."""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
INSTALL = ROOT / 'install'
VENV = Path(sys.prefix)


@pytest.fixture(scope='module')
def moved_install(tmp_path_factory) -> Path:
    """A copy of the colcon install tree in a directory that has nothing of the checkout."""
    if not (INSTALL / 'setup.bash').is_file():
        pytest.fail(f'{INSTALL} missing: scripts/test.sh builds it first (scripts/setup.sh)')
    dest = tmp_path_factory.mktemp('elsewhere') / 'install'
    shutil.copytree(INSTALL, dest, symlinks=True)
    return dest


def _install_env(install: Path, domain: int) -> dict[str, str]:
    """The environment a user of the install has: the venv (ROS from wheels) as underlay, the
    install's setup.bash sourced; nothing of the checkout on PATH, PYTHONPATH or in the env."""
    base = {k: v for k, v in os.environ.items()
            if not k.startswith(('AMENT_', 'COLCON_', 'VESSEL_FORMATION_', 'PYTHONPATH',
                                 'CMAKE_PREFIX_PATH', 'FASTRTPS_', 'FASTDDS_'))}
    base['PATH'] = os.pathsep.join([str(VENV / 'bin'), '/usr/local/bin', '/usr/bin', '/bin'])
    base['AMENT_PREFIX_PATH'] = str(VENV)
    base.update(ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    script = (f'set +u; source {install}/setup.bash; set -u; '
              'env -0')
    out = subprocess.run(['bash', '-c', script], env=base, capture_output=True, check=True)
    env = dict(item.split('=', 1) for item in out.stdout.decode().split('\0') if '=' in item)
    entries = [Path(e) for key in ('PYTHONPATH', 'PATH', 'AMENT_PREFIX_PATH')
               for e in env.get(key, '').split(os.pathsep) if e]
    from_checkout = [e for e in entries if e.is_relative_to(ROOT) and not e.is_relative_to(VENV)]
    assert not from_checkout, f'the checkout leaks into the environment: {from_checkout}'
    return env


def test_installed_tree_holds_the_scripts_and_configs(moved_install):
    share = moved_install / 'share' / 'vessel_formation'
    for rel in ('scripts/run_formation.sh', 'scripts/replay_reestimate.sh',
                'scripts/lib/nodes.sh', 'scripts/fallback/ros2', 'config/paper_formation.yaml',
                'package.xml'):
        assert (share / rel).is_file(), rel
    assert os.access(share / 'scripts' / 'fallback' / 'ros2', os.X_OK)


def test_paper_table_through_the_graph_from_a_moved_install(moved_install, tmp_path,
                                                              ros_domain):
    """``paper_table --runner graph`` run from the copied install, in a directory without the
    checkout: the scenario and the node-graph script both come from the install (ament index),
    and every Table I run completes through the node graph."""
    env = _install_env(moved_install, ros_domain)
    probe = subprocess.run([sys.executable, '-c', 'import vessel_formation.cli.runs as r; '
                            'print(r.__file__); print(r.RUN_FORMATION)'],
                           cwd=tmp_path, env=env, capture_output=True, text=True, check=True)
    for path in probe.stdout.split():        # the package and the launcher: the install's
        assert Path(path).resolve().is_relative_to(moved_install.resolve()), path
    ros2 = moved_install / 'share' / 'vessel_formation' / 'scripts' / 'fallback' / 'ros2'
    out = tmp_path / 'table'
    cmd = [str(ros2), 'run', 'vessel_formation', 'paper_table', '--runner', 'graph',
           '--duration', '1', '--ke2-runs', '0', '--out', str(out),
           '--domain-base', str(ros_domain), '--quiet', '--json']
    # four 1 s graph runs; each is mostly start-up (seconds on an idle machine): a generous cap
    result = subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True, text=True,
                            timeout=900)
    assert result.returncode == 0, result.stderr[-3000:]
    table = json.loads(result.stdout)
    assert table['runner'] == 'graph'
    assert Path(table['scenario']).resolve().is_relative_to(moved_install.resolve())
    assert set(table['table1']) == {'tsmo', 'ftdo', 'ecdo', 'nonlinear'}
    for method, entry in table['table1'].items():
        bag = Path(entry['bag'])
        assert (bag / 'metadata.yaml').is_file(), method
        assert entry['vessels']['vessel_1']['samples'] == 101, method
