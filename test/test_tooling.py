"""Tests of the project tooling: colcon build type, the fallback `ros2`, env.sh and setup.sh.

They run inside the environment scripts/test.sh sets up (venv active, install/ sourced).
"""
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
FALLBACK = ROOT / 'scripts' / 'fallback' / 'ros2'
ENV_SH = ROOT / 'scripts' / 'env.sh'
TIMEOUT = 60  # s, upper bound for any single command here; none should come close


def run(cmd, **kwargs):
    kwargs.setdefault('timeout', TIMEOUT)
    return subprocess.run(cmd, capture_output=True, text=True, stdin=subprocess.DEVNULL,
                          **kwargs)


def fallback(*args, env=None):
    """Run the fallback itself (not whatever `ros2` is on PATH)."""
    return run([str(FALLBACK), *args], env=env)


def wait_for(path, deadline_s=TIMEOUT):
    deadline = time.monotonic() + deadline_s
    while not path.exists():
        assert time.monotonic() < deadline, f'{path} did not appear within {deadline_s} s'
        time.sleep(0.02)


@pytest.fixture
def fake_prefix(tmp_path):
    """An ament prefix with package `fakepkg`; returns (prefix, env, add_executable)."""
    prefix = tmp_path / 'prefix'
    (prefix / 'share/ament_index/resource_index/packages').mkdir(parents=True)
    (prefix / 'share/ament_index/resource_index/packages/fakepkg').touch()
    (prefix / 'lib/fakepkg').mkdir(parents=True)
    env = dict(os.environ)
    env['AMENT_PREFIX_PATH'] = os.pathsep.join(
        p for p in (str(prefix), os.environ.get('AMENT_PREFIX_PATH')) if p)

    def add_executable(relpath, body, mode=0o755):
        path = prefix / 'lib/fakepkg' / relpath
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text('#!/bin/bash\n' + body)
        path.chmod(mode)
        return path

    return prefix, env, add_executable


# --- build -----------------------------------------------------------------------------

def test_colcon_sees_package_as_ament_python():
    result = run([sys.executable, '-m', 'colcon', '--log-base', os.devnull,
                  'list', '--base-paths', str(ROOT)])
    assert result.returncode == 0, result.stderr
    assert result.stdout.split() == ['vessel_formation', str(ROOT), '(ros.ament_python)']


def test_install_has_ament_index_entry_and_hook():
    share = ROOT / 'install' / 'share'
    assert (share / 'ament_index/resource_index/packages/vessel_formation').is_file()
    assert (share / 'vessel_formation/hook/ament_prefix_path.dsv').is_file()
    assert str(ROOT / 'install') in os.environ['AMENT_PREFIX_PATH'].split(os.pathsep)


# --- fallback ros2: resolution ------------------------------------------------------------

def test_pkg_executables_lists_console_entries():
    result = fallback('pkg', 'executables', 'vessel_formation')
    assert result.returncode == 0, result.stderr
    lines = result.stdout.splitlines()
    assert lines == sorted(lines)
    assert {'vessel_formation simulate', 'vessel_formation report',
            'vessel_formation paper_table'} <= set(lines)


def test_run_simulate_help():
    if not (ROOT / 'install/lib/vessel_formation/simulate').exists():
        pytest.skip('install/lib/vessel_formation/simulate missing: package not built')
    result = fallback('run', 'vessel_formation', 'simulate', '--help')
    assert result.returncode == 0, result.stdout + result.stderr
    assert 'usage' in result.stdout.lower()


def test_unknown_package():
    result = fallback('run', 'nope', 'simulate')
    assert result.returncode != 0
    assert "Package 'nope' not found" in result.stderr
    result = fallback('pkg', 'executables', 'nope')
    assert result.returncode != 0
    assert "Package 'nope' not found" in result.stderr


def test_unknown_executable():
    result = fallback('run', 'vessel_formation', 'no_such_exe')
    assert result.returncode == 1
    assert 'No executable found' in result.stderr


def test_only_executable_files_outside_hidden_dirs_count(fake_prefix):
    _, env, add = fake_prefix
    add('tool', 'exit 0\n', mode=0o644)       # not executable
    add('.hidden/tool', 'exit 0\n')           # in a hidden directory
    result = fallback('run', 'fakepkg', 'tool', env=env)
    assert result.returncode == 1
    assert 'No executable found' in result.stderr
    add('sub/tool', 'exit 0\n')
    assert fallback('pkg', 'executables', 'fakepkg', env=env).stdout == 'fakepkg tool\n'
    assert fallback('run', 'fakepkg', 'tool', env=env).returncode == 0


def test_multiple_executables(fake_prefix):
    _, env, add = fake_prefix
    first, second = add('a/tool', 'exit 0\n'), add('b/tool', 'exit 0\n')
    result = fallback('run', 'fakepkg', 'tool', env=env)
    assert result.returncode == 1
    assert result.stderr == f'Multiple executables found:\n- {first}\n- {second}\n'


def test_unsupported_command():
    for args in (['topic', 'list'], ['pkg', 'list']):
        result = fallback(*args)
        assert result.returncode == 2
        assert 'minimal fallback' in result.stderr
        assert 'ros2 run' in result.stderr and 'ros2 pkg executables' in result.stderr


# --- fallback ros2: running ---------------------------------------------------------------

ECHOARGS = '''for a in "$@"; do printf '<%s>\\n' "$a"; done
echo "FOO=${FOO-unset}"
exit 3
'''


def test_run_passes_args_and_return_code(fake_prefix):
    _, env, add = fake_prefix
    add('echoargs', ECHOARGS)
    args = ['a', '--ros-args', '-p', 'x:=1', '--', '--prefix', 'two words']
    result = fallback('run', 'fakepkg', 'echoargs', *args, env=env)
    assert result.returncode == 3
    lines = result.stdout.splitlines()
    assert [line[1:-1] for line in lines if line.startswith('<')] == args
    assert 'FOO=unset' in lines
    assert lines[-1] == '[ros2run]: Process exited with failure 3'


def test_run_prefix(fake_prefix):
    _, env, add = fake_prefix
    add('echoargs', ECHOARGS)
    result = fallback('run', '--prefix', 'env FOO=bar', 'fakepkg', 'echoargs', 'z', env=env)
    assert result.returncode == 3
    assert '<z>' in result.stdout.splitlines()
    assert 'FOO=bar' in result.stdout.splitlines()


def test_run_reports_child_killed_by_signal(fake_prefix):
    _, env, add = fake_prefix
    add('suicide', 'kill -KILL $$\n')
    result = fallback('run', 'fakepkg', 'suicide', env=env)
    assert result.returncode == 256 - signal.SIGKILL  # sys.exit(-9), as ros2cli
    assert result.stdout.splitlines()[-1] == '[ros2run]: Killed'


@pytest.mark.parametrize('sig', [signal.SIGTERM, signal.SIGINT])
def test_signal_reaches_child(fake_prefix, tmp_path, sig):
    _, env, add = fake_prefix
    ready, got = tmp_path / 'ready', tmp_path / 'got'
    # bounded loop: the child gives up after ~60 s even if no signal ever comes
    add('trapper', f'''trap 'echo {sig.name} > "{got}"; exit 7' {sig.name[3:]}
touch "{ready}"
for _ in $(seq 600); do sleep 0.1; done
exit 9
''')
    # Under a shell that ignores SIGINT (a background job) the fallback and the child would
    # inherit SIG_IGN: restore the default. Own session: cleanup can kill the whole group.
    proc = subprocess.Popen([str(FALLBACK), 'run', 'fakepkg', 'trapper'], env=env,
                            stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, text=True,
                            start_new_session=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        wait_for(ready)
        proc.send_signal(sig)   # to `ros2 run` only, not to its process group
        out, _ = proc.communicate(timeout=TIMEOUT)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.communicate()
    assert got.read_text().strip() == sig.name
    assert proc.returncode == 7
    assert '[ros2run]: Process exited with failure 7' in out


# --- env.sh --------------------------------------------------------------------------------

def source_env(script, env, env_sh=ENV_SH):
    return run(['bash', '-c', f'source "$1"\n{script}', 'bash', str(env_sh)], env=env)


def clean_env(**extra):
    env = {k: v for k, v in os.environ.items() if k != 'ROS_AUTOMATIC_DISCOVERY_RANGE'}
    env.update(extra)
    return env


def test_env_sh_under_nounset_keeps_options_and_sets_localhost(tmp_path):
    script = ('set -u\nsource "$1"\n'
              'echo "$ROS_AUTOMATIC_DISCOVERY_RANGE"\necho "$VESSEL_FORMATION_ROOT"\n'
              'echo "$-"\ncommand -v ros2\necho "$FASTRTPS_DEFAULT_PROFILES_FILE"\n'
              'echo "$VESSEL_FORMATION_DDS_PROFILE"\n')
    result = run(['bash', '-c', script, 'bash', str(ENV_SH)],
                 env=clean_env(), cwd=tmp_path)   # sourced from another directory
    assert result.returncode == 0, result.stderr
    rng, root, flags, ros2, profile, marker = result.stdout.splitlines()
    # LOCALHOST by default, carried out by the shipped loopback-only Fast DDS profile, which
    # rmw must run as SYSTEM_DEFAULT (vessel_formation/dds_profile.py)
    assert rng == 'SYSTEM_DEFAULT'
    assert profile == marker and Path(profile).name == 'fastdds_localhost.xml'
    assert Path(profile).is_file()
    assert root == str(ROOT)
    assert 'u' in flags and 'e' not in flags
    assert os.access(ros2, os.X_OK)   # the fallback, or a real ros2 where one exists


def test_env_sh_respects_user_choices():
    result = source_env('echo "$ROS_AUTOMATIC_DISCOVERY_RANGE $ROS_DOMAIN_ID"',
                        clean_env(ROS_AUTOMATIC_DISCOVERY_RANGE='SUBNET', ROS_DOMAIN_ID='42'))
    assert result.returncode == 0, result.stderr
    assert result.stdout.split() == ['SUBNET', '42']


def test_env_sh_keeps_errexit_and_prefers_real_ros2(tmp_path):
    real = tmp_path / 'bin' / 'ros2'
    real.parent.mkdir()
    real.write_text('#!/bin/sh\necho real\n')
    real.chmod(0o755)
    env = clean_env(PATH=f'{real.parent}{os.pathsep}{os.environ["PATH"]}')
    result = run(['bash', '-c', 'set -e\nsource "$1"\necho "flags=$-"\ncommand -v ros2',
                  'bash', str(ENV_SH)], env=env)
    assert result.returncode == 0, result.stderr
    assert 'e' in result.stdout.splitlines()[0]
    assert result.stdout.splitlines()[1] == str(real)


def test_env_sh_fails_cleanly_before_setup(tmp_path):
    (tmp_path / 'scripts').mkdir()
    copy = tmp_path / 'scripts' / 'env.sh'
    shutil.copy(ENV_SH, copy)
    result = source_env('echo "rc=$?"', clean_env(), env_sh=copy)
    assert result.stdout == 'rc=1\n'   # `return 1`, the calling shell survives
    assert 'scripts/setup.sh' in result.stderr


# --- setup.sh ------------------------------------------------------------------------------

def test_setup_second_run_does_not_reinstall():
    # Already set up by scripts/test.sh: this run must skip pip and only rebuild.
    stamp = ROOT / '.venv' / '.requirements.sha256'
    before = stamp.read_text()
    result = run(['bash', str(ROOT / 'scripts' / 'setup.sh')], timeout=300)
    assert result.returncode == 0, result.stderr
    assert 'python dependencies up to date' in result.stderr
    assert 'installing python dependencies' not in result.stderr
    assert all(line.startswith('[setup] ') for line in result.stderr.splitlines())
    assert result.stdout == ''
    assert stamp.read_text() == before
