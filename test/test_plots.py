"""``report --out``: figures (valid PNGs of the documented size), report.md, several bags."""
from __future__ import annotations

import dataclasses
import json
import re
from pathlib import Path

import pytest

from vessel_formation import plots
from vessel_formation.bag import read_run_bag, write_run_bag
from vessel_formation.cli import report, simulate

PAPER = Path(__file__).resolve().parents[1] / 'config' / 'paper_formation.yaml'
PNG_SIGNATURE = b'\x89PNG\r\n\x1a\n'
VESSELS = ('vessel_1', 'vessel_2', 'vessel_3')


@pytest.fixture(scope='module')
def bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp('bags') / 'run5s'
    assert simulate.main([str(PAPER), '--out', str(out), '--duration', '5', '--quiet']) == 0
    return out


@pytest.fixture(scope='module')
def bag_without_truth(bag: Path) -> Path:
    run = read_run_bag(bag)
    tracks = {v: dataclasses.replace(t, tau_d=None) for v, t in run.tracks.items()}
    return write_run_bag(bag.parent / 'notruth', tracks, scenario_yaml=run.scenario_yaml)


def _check_png(path: Path) -> None:
    import matplotlib.image

    assert path.read_bytes()[:8] == PNG_SIGNATURE, path
    img = matplotlib.image.imread(path)
    w_in, h_in = plots.FIG_SIZE_IN
    assert img.shape[:2] == (round(h_in * plots.FIG_DPI), round(w_in * plots.FIG_DPI)), path


def _links(md: str) -> set[str]:
    return set(re.findall(r'!\[[^\]]*\]\(([^)]+)\)', md))


def test_out_writes_valid_figures_and_report_md(bag: Path, tmp_path: Path,
                                                capsys: pytest.CaptureFixture[str]) -> None:
    assert report.main([str(bag), '--out', str(tmp_path / 'figs')]) == 0
    out = capsys.readouterr().out
    assert out.startswith(f'bag: {bag}')       # the table, as without --out
    d = tmp_path / 'figs' / bag.name
    pngs = {p.name for p in d.glob('*.png')}
    expected = ({f'disturbance_{v}.png' for v in VESSELS} | {f'error_{v}.png' for v in VESSELS}
                | {'formation.png'})
    assert pngs == expected
    for name in pngs:
        _check_png(d / name)
    md = (d / 'report.md').read_text(encoding='utf-8')
    assert _links(md) == pngs                   # every PNG linked, relative, nothing dangling
    assert '| vessel | observer |' in md and '| vessel_1 | tsmo |' in md
    assert 'Formation (leader vessel_1)' in md


def test_one_bag_without_out_is_unchanged(bag: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from vessel_formation.analysis import run_report

    assert report.main([str(bag), '--json']) == 0
    got = json.loads(capsys.readouterr().out)
    assert got == json.loads(json.dumps(run_report(read_run_bag(bag)), default=float))
    assert report.main([str(bag)]) == 0
    assert capsys.readouterr().out == report.format_table(run_report(read_run_bag(bag))) + '\n'


def test_several_bags(bag: Path, bag_without_truth: Path, tmp_path: Path,
                      capsys: pytest.CaptureFixture[str]) -> None:
    assert report.main([str(bag), str(bag_without_truth), '--json']) == 0
    got = json.loads(capsys.readouterr().out)
    assert list(got) == ['bags']
    assert [b['bag'] for b in got['bags']] == [str(bag), str(bag_without_truth)]
    assert report.main([str(bag), str(bag_without_truth)]) == 0
    text = capsys.readouterr().out
    assert text.count('bag: ') == 2
    assert report.main([str(bag), str(bag_without_truth), '--out', str(tmp_path)]) == 0
    for b in (bag, bag_without_truth):
        assert (tmp_path / b.name / 'report.md').is_file()
        assert (tmp_path / b.name / 'formation.png').is_file()


def test_bag_without_truth_still_plots_trajectories(bag_without_truth: Path,
                                                    tmp_path: Path) -> None:
    assert report.main([str(bag_without_truth), '--out', str(tmp_path)]) == 0
    d = tmp_path / bag_without_truth.name
    pngs = {p.name for p in d.glob('*.png')}
    assert 'formation.png' in pngs
    assert not any(n.startswith('error_') for n in pngs)
    # estimate-only disturbance figures are still drawn
    assert {f'disturbance_{v}.png' for v in VESSELS} <= pngs
    for name in pngs:
        _check_png(d / name)
    md = (d / 'report.md').read_text(encoding='utf-8')
    assert _links(md) == pngs
    assert 'No true disturbance' in md and 'skipped' in md


def test_initial_window() -> None:
    import numpy as np

    assert plots.initial_window(np.array([0.0, 20.0])) == pytest.approx(1.0)
    assert plots.initial_window(np.array([0.0, 5.0])) == pytest.approx(0.5)
