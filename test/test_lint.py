"""The repository lints clean (ruff, configured in ruff.toml) and its layers hold (import-linter,
contracts in setup.cfg): a finding or a wrong-way import fails the suite, naming file and line."""
import configparser
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _tool(name: str) -> str:
    """The pinned tool next to this interpreter (the project venv), else on PATH."""
    here = Path(sys.executable).with_name(name)
    found = str(here) if here.exists() else shutil.which(name)
    if found is None:
        pytest.fail(f'{name} is not installed: pinned in requirements.in, run scripts/setup.sh')
    return found


def test_ruff_finds_nothing() -> None:
    res = subprocess.run([_tool('ruff'), 'check', '--no-cache', '--output-format', 'concise',
                          str(ROOT)], capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert res.returncode == 0, res.stdout + res.stderr


def test_ruff_would_catch_a_finding(tmp_path) -> None:
    """The check above can fail: the same configuration flags an unsorted, unused import."""
    bad = tmp_path / 'bad.py'
    bad.write_text('import sys\nimport os\n')
    res = subprocess.run([_tool('ruff'), 'check', '--no-cache', '--config',
                          str(ROOT / 'ruff.toml'), str(bad)],
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 1 and 'F401' in res.stdout and 'I001' in res.stdout, res.stdout


def test_layers_hold() -> None:
    """core <- nodes, core <- cli; nodes and cli never import each other (setup.cfg)."""
    res = subprocess.run([_tool('lint-imports'), '--no-cache', '--config',
                          str(ROOT / 'setup.cfg')], capture_output=True, text=True, cwd=ROOT,
                         timeout=300)
    assert res.returncode == 0, res.stdout + res.stderr
    assert 'BROKEN' not in res.stdout and res.stdout.count('KEPT') == 2, res.stdout


def test_layer_contract_names_every_core_module() -> None:
    """A new core module is checked too: the contract's list is the package's top level."""
    cfg = configparser.ConfigParser()
    cfg.read(ROOT / 'setup.cfg')
    listed = set(cfg['importlinter:contract:core']['source_modules'].split())
    core = {f'vessel_formation.{p.stem}' for p in (ROOT / 'vessel_formation').glob('*.py')
            if p.stem != '__init__'}
    core |= {f'vessel_formation.{p.parent.name}' for p in (ROOT / 'vessel_formation').glob(
        '*/__init__.py') if p.parent.name not in ('nodes', 'cli')}
    assert listed == core, (sorted(core - listed), sorted(listed - core))


def test_layers_would_catch_a_wrong_way_import(tmp_path) -> None:
    """The contract can fail: a copy of the package whose core imports cli breaks it."""
    copy = tmp_path / 'vessel_formation'
    shutil.copytree(ROOT / 'vessel_formation', copy,
                    ignore=shutil.ignore_patterns('__pycache__'))
    (copy / 'metrics.py').write_text((copy / 'metrics.py').read_text()
                                     + '\nfrom vessel_formation.cli import common  # noqa\n')
    res = subprocess.run([_tool('lint-imports'), '--no-cache', '--config',
                          str(ROOT / 'setup.cfg')], capture_output=True, text=True,
                         cwd=tmp_path, timeout=300,
                         env={'PATH': '/usr/bin:/bin', 'PYTHONPATH': str(tmp_path)})
    assert res.returncode == 1 and 'vessel_formation.metrics' in res.stdout, res.stdout
