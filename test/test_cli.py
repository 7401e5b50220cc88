"""The offline command-line tools: simulate -> bag -> report, bad input, the paper table."""
from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
import yaml

from vessel_formation.analysis import run_report
from vessel_formation.bag import read_run_bag
from vessel_formation.cli import paper_table, report, simulate
from vessel_formation.metrics import rms_over

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / 'config' / 'paper_formation.yaml'


def _report_json(bag: Path, capsys: pytest.CaptureFixture[str]) -> dict:
    capsys.readouterr()
    assert report.main([str(bag), '--json']) == 0
    return json.loads(capsys.readouterr().out)


@pytest.fixture(scope='module')
def paper_bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The paper scenario at 100 Hz for 60 s with TSMO (31), as the README reports it."""
    out = tmp_path_factory.mktemp('paper') / 'tsmo'
    assert simulate.main([str(PAPER), '--out', str(out), '--quiet']) == 0
    return out


def test_paper_scenario_meets_the_issue_targets(paper_bag: Path,
                                                capsys: pytest.CaptureFixture[str]) -> None:
    rep = _report_json(paper_bag, capsys)
    v = rep['vessels']
    assert set(v) == {'vessel_1', 'vessel_2', 'vessel_3'}
    assert all(x['observer'] == 'tsmo' and x['rate_hz'] == 100.0 for x in v.values())
    assert all(x['samples'] == 6001 for x in v.values())
    assert v['vessel_1']['rms_ss'] <= 1e-4
    assert v['vessel_2']['rms_ss'] <= 5e-5 and v['vessel_3']['rms_ss'] <= 5e-5
    assert all(x['t_s'] is not None and x['t_s'] <= 1.0 for x in v.values())
    assert rep['formation']['leader'] == 'vessel_1'
    assert set(rep['formation']['vessels']) == {'vessel_2', 'vessel_3'}
    # the formation is kept to well under a metre once settled
    assert rep['formation']['rms_ss_m_worst'] < 0.5


def test_bag_is_self_describing(paper_bag: Path) -> None:
    run = read_run_bag(paper_bag)
    cfg = yaml.safe_load(run.scenario_yaml)
    assert cfg['scenario']['rate_hz'] == 100.0
    assert cfg['vessels']['vessel_1']['observer']['method'] == 'tsmo'
    assert cfg['vessels']['vessel_1']['observer']['ke2'] == 100.25


def test_simulate_is_deterministic_and_overrides_apply(tmp_path: Path,
                                                       capsys: pytest.CaptureFixture[str]
                                                       ) -> None:
    a, b = tmp_path / 'a' / 'run', tmp_path / 'b' / 'run'   # same bag name: same bytes
    args = ['--duration', '1', '--rate', '50', '--observer', 'ecdo', '--param', 'k0=5',
            '--quiet']
    assert simulate.main([str(PAPER), '--out', str(a), *args]) == 0
    assert simulate.main([str(PAPER), '--out', str(b), *args]) == 0
    assert (a / 'run.mcap').read_bytes() == (b / 'run.mcap').read_bytes()
    rep = _report_json(a, capsys)
    assert rep['vessels']['vessel_2']['observer'] == 'ecdo'
    assert rep['vessels']['vessel_2']['samples'] == 51
    cfg = yaml.safe_load(read_run_bag(a).scenario_yaml)
    assert cfg['vessels']['vessel_3']['observer'] == {'method': 'ecdo', 'k0': 5}


def test_simulate_refuses_to_overwrite(tmp_path: Path, capsys: pytest.CaptureFixture[str]
                                       ) -> None:
    out = tmp_path / 'run'
    assert simulate.main([str(PAPER), '--out', str(out), '--duration', '0.1', '--quiet']) == 0
    before = sorted(p.name for p in out.iterdir())
    capsys.readouterr()
    assert simulate.main([str(PAPER), '--out', str(out), '--duration', '0.1', '--quiet']) == 2
    assert str(out) in capsys.readouterr().err
    assert sorted(p.name for p in out.iterdir()) == before
    assert simulate.main([str(PAPER), '--out', str(out), '--duration', '0.2', '--quiet',
                          '--force']) == 0
    assert read_run_bag(out).tracks['vessel_1'].stamp_ns.size == 21


@pytest.mark.parametrize('edit, field', [
    (lambda c: c['vessels']['vessel_2'].pop('initial'), 'vessels.vessel_2.initial'),
    (lambda c: c['scenario'].update(rate_hz=300.0), 'scenario.rate_hz'),
    (lambda c: c['observers']['tsmo'].update(p=101, q=97), 'observers.tsmo.p'),
    (lambda c: c['observers']['tsmo'].update(q=100), 'observers.tsmo.q'),
    (lambda c: c['observers']['tsmo'].update(ke1=-1.0), 'observers.tsmo.ke1'),
    (lambda c: c['graph']['neighbours']['vessel_2'].update(vessel_9=1.0),
     'graph.neighbours.vessel_2.vessel_9'),
    (lambda c: c['graph']['neighbours'].update(vessel_2={'vessel_3': 1.0},
                                               vessel_3={'vessel_2': 1.0}),
     'graph.neighbours.vessel_2'),
    (lambda c: c['vessels']['vessel_1'].update(model={'M': [[1, 0, 0], [0, -1, 0], [0, 0, 1]],
                                                      'D0': [[1, 0, 0], [0, 1, 0], [0, 0, 1]]}),
     'vessels.vessel_1.model.M'),
    (lambda c: c['vessels']['vessel_1'].update(speed=3), 'vessels.vessel_1.speed'),
])
def test_bad_scenarios_fail_cleanly(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                    edit, field: str) -> None:
    cfg = yaml.safe_load(PAPER.read_text())
    edit(cfg)
    bad = tmp_path / 'bad.yaml'
    bad.write_text(yaml.safe_dump(cfg))
    out = tmp_path / 'never'
    assert simulate.main([str(bad), '--out', str(out), '--quiet']) == 2
    err = capsys.readouterr().err
    assert str(bad) in err and field in err
    assert not out.exists()
    assert not list(tmp_path.glob('never*'))


def test_ke2_below_bound_warns_with_both_numbers(tmp_path: Path,
                                                 capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / 'low'
    assert simulate.main([str(PAPER), '--out', str(out), '--duration', '0.1',
                          '--param', 'ke2=1', '--quiet']) == 0
    err = capsys.readouterr().err
    assert 'ke2 = 1 ' in err and 'pi = 8.21' in err and 'pi = 2.18' in err


def test_report_on_missing_and_non_bag_paths(tmp_path: Path,
                                             capsys: pytest.CaptureFixture[str]) -> None:
    assert report.main([str(tmp_path / 'nope')]) == 2
    assert 'nope' in capsys.readouterr().err
    (tmp_path / 'empty').mkdir()
    assert report.main([str(tmp_path / 'empty')]) == 2
    assert 'metadata.yaml' in capsys.readouterr().err


def test_report_table_names_every_vessel(paper_bag: Path,
                                         capsys: pytest.CaptureFixture[str]) -> None:
    capsys.readouterr()
    assert report.main([str(paper_bag)]) == 0
    text = capsys.readouterr().out
    for name in ('vessel_1', 'vessel_2', 'vessel_3', 'formation'):
        assert name in text


def test_paper_table_short_run(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / 'paper'
    assert paper_table.main(['--scenario', str(PAPER), '--out', str(out), '--duration', '1',
                             '--ke2-runs', '2', '--jobs', '2', '--runner', 'inprocess',
                             '--json']) == 0
    result = json.loads(capsys.readouterr().out)
    assert set(result['table1']) == {'tsmo', 'ftdo', 'ecdo', 'nonlinear'}
    assert len(result['ivb']['runs']) == 4
    assert all(k >= 8.21 for k in result['ivb']['ke2'])
    # every number comes from a bag written in this run: recompute each entry from its bag
    md = (out / 'paper_table.md').read_text()
    assert md.startswith('# Table I')
    entries = [*result['table1'].values(), *result['ivb']['runs']]
    assert len({e['bag'] for e in entries}) == len(entries) == 4 + 4
    for entry in entries:
        assert Path(entry['bag']).parent == out
        rep = run_report(read_run_bag(entry['bag']))
        assert entry['vessels'] == rep['vessels'] and entry['formation'] == rep['formation']
        vv = rep['vessels'].values()
        assert entry['ts_paper_rms'] == rms_over([m['t_s_paper'] for m in vv])
        assert entry['ts_tol_rms'] == rms_over([m['t_s'] for m in vv])
    # ... and the printed table shows those numbers
    rows = {cells[0]: cells[1:] for line in md.splitlines() if line.startswith('| measured')
            for cells in [[c.strip() for c in line.strip().strip('|').split('|')]]}
    for i, (m, _) in enumerate(paper_table.ESTIMATORS):
        got = result['table1'][m]
        assert rows['measured: ‖e‖_R vessel_2, whole run [N]'][i] == \
            f"{got['vessels']['vessel_2']['rms_all']:.2e}"
        assert rows['measured: ‖t_s‖_RMS, paper definition [s]'][i] == \
            f"{got['ts_paper_rms']:.2f}"
    assert result['runner'] == 'inprocess' and result['ivb_duration_s'] == 1.0
    shutil.rmtree(out)


def test_paper_table_bad_options(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / 'paper'
    assert paper_table.main(['--scenario', str(PAPER), '--out', str(out), '--duration', '1',
                             '--ke2-runs', '1', '--jobs', '0', '--runner', 'inprocess']) == 2
    assert '--jobs' in capsys.readouterr().err
    with pytest.raises(SystemExit):
        paper_table.main(['--runner', 'nosuch'])
