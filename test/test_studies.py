"""The "beyond the paper" studies: variants, results, the offline search, the graph runner."""
from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from vessel_formation import studies as st
from vessel_formation.bag import read_run_bag
from vessel_formation.cli import study
from vessel_formation.cli.runs import Runner, run_variants, variant_yaml
from vessel_formation.errors import ConfigError
from vessel_formation.models import preset
from vessel_formation.observers import TsmoGains, tsmo_settling_bound
from vessel_formation.scenario import load_scenario, scenario_from_yaml

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / 'config' / 'paper_formation.yaml'


def _short(duration: float = 3.0, ss_start: float = 1.0):
    """The paper scenario, short, with an early steady-state window (quick tests)."""
    base = load_scenario(PAPER).with_overrides(duration_s=duration)
    return replace(base, ss_start_s=ss_start)


def test_variants_cover_every_observer_and_setting(tmp_path: Path) -> None:
    base = _short()
    ff = st.feedforward_variants(base, tmp_path)
    assert [(v.fields['observer'], v.fields['feedforward']) for v in ff] == [
        (m, f) for m in st.OBSERVERS for f in (False, True)]
    assert all(v.scenario.controller.feedforward == v.fields['feedforward'] for v in ff)
    assert all(s.observer.value == v.fields['observer']
               for v in ff for s in v.scenario.vessels.values())
    rates = st.sample_rate_variants(base, tmp_path)
    assert sorted({v.scenario.rate_hz for v in rates}) == list(st.RATES_HZ)
    assert len({v.bag for v in rates}) == len(rates) == 4 * len(st.RATES_HZ)


def test_variant_yaml_loads_back_identically() -> None:
    v = st.sample_rate_variants(_short(), Path('/nonexistent'), rates=(50.0,),
                                observers=('ftdo',))[0]
    text = variant_yaml(v.scenario, 'x.yaml')
    again = scenario_from_yaml(text)
    assert again.to_config() == v.scenario.to_config()
    assert again.rate_hz == 50.0 and again.ss_start_s == 1.0


def test_study_base_rejects_a_run_shorter_than_the_steady_state() -> None:
    with pytest.raises(ConfigError, match='ss_start_s'):
        st.study_base(load_scenario(PAPER), 'noise', 5.0)
    with pytest.raises(ConfigError, match='unknown study'):
        st.study_base(load_scenario(PAPER), 'nosuch', 20.0)


def test_feedforward_changes_the_run(tmp_path: Path) -> None:
    variants = st.feedforward_variants(_short(), tmp_path, observers=('tsmo',))
    reports = run_variants(variants, runner=Runner.INPROCESS, jobs=1)
    runs = [read_run_bag(v.bag) for v in variants]
    result = st.feedforward_result(variants, reports, runs)
    off, on = result['rows']
    assert (off['feedforward'], on['feedforward']) == (False, True)
    # the estimate fed forward cancels the leader's disturbance: its path error drops
    assert on['leader_path_rms_ss_m'] < 0.9 * off['leader_path_rms_ss_m']
    tau_off, tau_on = (r.tracks['vessel_1'].tau for r in runs)
    assert np.max(np.abs(tau_off - tau_on)) > 0.5       # [N]: the commands differ
    lines = st.feedforward_table(result)
    assert len(lines) == 4 and lines[2].startswith('| tsmo | off |')


def test_sample_rate_result_and_table(tmp_path: Path) -> None:
    variants = st.sample_rate_variants(_short(2.0), tmp_path, rates=(20.0, 100.0),
                                       observers=('ecdo',))
    result = st.sample_rate_result(variants, run_variants(variants, runner=Runner.INPROCESS))
    rows = result['rows']
    assert [r['rate_hz'] for r in rows] == [20.0, 100.0]
    assert all(set(r['vessels']) == {'vessel_1', 'vessel_2', 'vessel_3'} for r in rows)
    samples = [read_run_bag(v.bag).tracks['vessel_1'].stamp_ns.size for v in variants]
    assert samples == [41, 201]
    # the faster rate estimates the constant follower disturbance more accurately
    assert rows[1]['vessels']['vessel_2']['rms_ss'] < rows[0]['vessels']['vessel_2']['rms_ss']
    assert len(st.sample_rate_table(result)) == 2 + 2


def test_noise_search_is_exact_and_picks_the_best(tmp_path: Path) -> None:
    sigma = 1e-3
    variants = st.noise_variants(_short(), tmp_path, levels=(sigma,), observers=('ecdo',))
    reports = run_variants(variants, runner=Runner.INPROCESS)
    run = read_run_bag(variants[0].bag)
    result = st.noise_result(variants, reports, [run])
    assert result['rows'][0]['worst_ratio'] > 0.0
    grid = [{'k0': 20.0}, {'k0': 2.0}, {'k0': 0.5}]
    found = st.gain_search(run, variants[0].scenario, 'ecdo', grid)
    ratios = [c['worst_ratio'] for c in found['candidates']]
    assert found['best']['worst_ratio'] == min(ratios)
    assert len(set(ratios)) == 3                     # the gains matter under noise
    # the default gains (first candidate) reproduce the recorded run's metrics exactly
    recorded = {v: e['rms_ss'] for v, e in reports[0]['vessels'].items()}
    assert found['candidates'][0]['rms_ss'] == recorded
    # a recorded run with the best gains gives the numbers of the offline search
    tuned = st.tuned_noise_variants(variants[0].scenario, tmp_path, sigma,
                                    {'ecdo': found['best']['gains']})
    rep = run_variants(tuned, runner=Runner.INPROCESS)[0]
    assert {v: e['rms_ss'] for v, e in rep['vessels'].items()} == found['best']['rms_ss']
    # noise really is in the recorded odometry
    clean = run_variants(st.noise_variants(_short(), tmp_path / 'clean', levels=(0.0,),
                                           observers=('ecdo',)), runner=Runner.INPROCESS)[0]
    assert clean['vessels']['vessel_2']['rms_ss'] < 1e-2 * recorded['vessel_2']


def test_bound_study_measures_within_the_bound(tmp_path: Path) -> None:
    M = preset('cybership2').M
    gains = TsmoGains(ke3=25.0)
    bound = tsmo_settling_bound(M, gains, st.PI0)
    small, zero = st.observer_only_settling(M, gains, horizon_s=2 * bound)
    assert small is not None and zero is not None
    assert small < zero
    assert small <= bound
    assert zero == pytest.approx(bound, rel=0.1)     # nearly tight for ke2 = 0
    variants = st.bound_variants(_short(2.0), tmp_path)
    run_variants(variants, runner=Runner.INPROCESS)
    res = st.bound_result(read_run_bag(variants[0].bag), variants[0].scenario,
                          sweeps={'ke3': [{'ke3': 25.0}], 'ke1': [{'ke1': 1000.0}]})
    assert set(res['sweeps']) == {'ke3', 'ke1'}
    row = res['sweeps']['ke3'][0]
    assert row['bound_s'] == bound and row['measured_ke2_0_s'] == small
    # with the paper's ke2 the sgn term settles Pi in a few samples, far inside the bound
    assert row['measured_recorded_s'] is not None and row['measured_recorded_s'] < 0.1 * bound
    assert math.isfinite(res['sweeps']['ke1'][0]['bound_s'])
    assert len(st.bound_table(res)) == 2 + 2


def test_graph_runner_equals_inprocess(tmp_path: Path, ros_domain: int) -> None:
    """A 2-s run through scripts/run_formation.sh (installed package) vs in-process."""
    base = _short(2.0)
    graph = st.sample_rate_variants(base, tmp_path / 'graph', rates=(100.0,),
                                    observers=('tsmo',))
    inproc = st.sample_rate_variants(base, tmp_path / 'inproc', rates=(100.0,),
                                     observers=('tsmo',))
    rep_g = run_variants(graph, runner=Runner.GRAPH, domain_base=ros_domain)[0]
    rep_i = run_variants(inproc, runner=Runner.INPROCESS)[0]
    assert (graph[0].bag.with_name(graph[0].bag.name + '.scenario.yaml')).is_file()
    assert rep_g['vessels'] == rep_i['vessels']
    g = read_run_bag(graph[0].bag).tracks['vessel_1']
    i = read_run_bag(inproc[0].bag).tracks['vessel_1']
    assert g.stamp_ns.size == 201
    assert np.array_equal(g.tau_hat, i.tau_hat) and np.array_equal(g.eta, i.eta)


def test_study_cli_writes_report_json_and_figure(tmp_path: Path,
                                                 capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / 'studies'
    assert study.main(['feedforward', '--runner', 'inprocess', '--duration', '11',
                       '--out', str(out), '--quiet', '--jobs', '1']) == 0
    printed = capsys.readouterr().out
    assert '## Disturbance-compensated formation control' in printed
    result = json.loads((out / 'feedforward' / 'result.json').read_text())
    assert result['runner'] == 'inprocess' and len(result['rows']) == 8
    png = out / 'figures' / 'feedforward.png'
    assert png.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'
    assert '(figures/feedforward.png)' in (out / 'report.md').read_text()
    # existing bags are not replaced without --force; a too-short run is a usage error
    assert study.main(['feedforward', '--runner', 'inprocess', '--duration', '11',
                       '--out', str(out), '--quiet']) == 2
    assert 'exists already' in capsys.readouterr().err
    assert study.main(['noise', '--runner', 'inprocess', '--duration', '5', '--out',
                       str(tmp_path / 'x'), '--quiet']) == 2
    assert 'ss_start_s' in capsys.readouterr().err
