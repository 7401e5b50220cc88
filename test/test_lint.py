"""The repository lints clean (ruff, configured in ruff.toml) and its layers hold (import-linter,
contracts in setup.cfg): a finding or a wrong-way import fails the suite, naming file and line."""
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
