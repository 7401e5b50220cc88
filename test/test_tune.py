"""`tune`: truth-free gains from a bag; `reestimate --gains`, the scenario's observers.tuned and
the observer node's gains_file take them; bad input is refused with nothing written."""
from __future__ import annotations

import json
from dataclasses import dataclass, replace
from pathlib import Path

import pytest
import yaml

from vessel_formation import observers as obs
from vessel_formation.bag import read_run_bag, write_run_bag
from vessel_formation.cli import reestimate, tune
from vessel_formation.observers import (
    ObserverPlugin,
    ObserverRegistry,
    RegisteredObserver,
    gain,
    read_gains_file,
)
from vessel_formation.scenario import load_scenario, scenario_from_yaml
from vessel_formation.simulation import run_scenario
from vessel_formation.tuning import Criterion, _key, coarse_grid, fine_grid

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / 'config' / 'paper_formation.yaml'
FAST = ['--warmup', '4', '--blocks', '4']


@pytest.fixture(scope='module')
def noisy_bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """12 s of the paper scenario with 1e-3 velocity noise (truth recorded)."""
    sc = load_scenario(PAPER).with_overrides(duration_s=12.0, velocity_noise_std=[1e-3] * 3)
    out = tmp_path_factory.mktemp('tune') / 'noisy'
    write_run_bag(out, run_scenario(sc), scenario_yaml=sc.to_yaml())
    return out


@pytest.fixture(scope='module')
def no_truth_bag(noisy_bag: Path) -> Path:
    run = read_run_bag(noisy_bag)
    tracks = {v: replace(t, tau_d=None, role_stamps={}) for v, t in run.tracks.items()}
    out = noisy_bag.parent / 'no_truth'
    write_run_bag(out, tracks, scenario_yaml=run.scenario_yaml)
    assert all(t.tau_d is None for t in read_run_bag(out).tracks.values())
    return out


def _tune(capsys: pytest.CaptureFixture[str], args: list[str]) -> tuple[int, dict | str]:
    code = tune.main(args)
    out, err = capsys.readouterr()
    return code, (json.loads(out) if code == 0 and '--json' in args else err)


def test_result_is_the_same_without_the_truth_topic(noisy_bag: Path, no_truth_bag: Path,
                                                    tmp_path: Path, capsys) -> None:
    results = []
    for bag in (noisy_bag, no_truth_bag):
        out = tmp_path / f'{bag.name}.yaml'
        code, res = _tune(capsys, [str(bag), '--observer', 'ftdo', '--budget', '8', '--out',
                                   str(out), '--json', *FAST])
        assert code == 0, res
        results.append((res, out.read_text()))
    (a, fa), (b, fb) = results
    assert fa.replace('noisy', 'no_truth') == fb
    for v in a['vessels']:
        assert a['vessels'][v]['gains'] == b['vessels'][v]['gains']
        assert a['vessels'][v]['candidates'] == b['vessels'][v]['candidates']
        assert len(a['vessels'][v]['candidates']) <= 8
    assert 'truth' not in a


def test_tuned_gains_beat_the_papers_on_a_noisy_bag(noisy_bag: Path, tmp_path: Path,
                                                   capsys) -> None:
    """The paper's gains amplify 1e-3 m/s noise to newtons; the choice must do far better
    (truth reported only after the choice, --report-truth)."""
    out = tmp_path / 'tsmo.yaml'
    code, res = _tune(capsys, [str(noisy_bag), '--observer', 'tsmo', '--budget', '9', '--out',
                               str(out), '--json', '--report-truth', '--jobs', '2', *FAST])
    assert code == 0, res
    paper = tmp_path / 'paper'
    assert reestimate.main([str(noisy_bag), '--observer', 'tsmo', '--out', str(paper),
                            '--quiet', '--json']) == 0
    capsys.readouterr()
    tuned = tmp_path / 'tuned'
    assert reestimate.main([str(noisy_bag), '--gains', str(out), '--out', str(tuned),
                            '--quiet']) == 0
    capsys.readouterr()
    from vessel_formation.metrics import estimation_metrics
    for v in res['vessels']:
        errs = []
        for bag in (paper, tuned):
            t = read_run_bag(bag).tracks[v]
            errs.append(estimation_metrics(t.stamp_ns / 1e9, t.tau_hat, t.tau_d, tol=1e-3,
                                           ss_start_s=4.0).rms_ss)
        assert errs[1] < 0.2 * errs[0], (v, errs)
        assert res['truth'][v]['rms_ss_n'] == pytest.approx(errs[1], rel=1e-12)
    # the gains file is what the scenario and reestimate read
    file = read_gains_file(out)
    assert file.method == 'tsmo' and set(file.vessels) == {'vessel_1', 'vessel_2', 'vessel_3'}
    cfg = yaml.safe_load(PAPER.read_text())
    cfg['observers']['tuned'] = str(out)
    sc = scenario_from_yaml(yaml.safe_dump(cfg))
    for v, spec in sc.vessels.items():
        assert spec.observer == 'tsmo' and spec.gains == file.vessels[v]


def test_search_grid_then_refinement_within_budget() -> None:
    ranges = {'ke1': (1.0, 1000.0), 'eps': (1e-4, 100.0)}
    pts, ratios = coarse_grid(ranges, 50)
    assert len(pts) == 25 and ratios['ke1'] == pytest.approx(1000 ** 0.25)
    seen = {_key(p) for p in pts}
    fine = fine_grid(pts[12], ratios, ranges, 25, seen)
    assert len(fine) == 25 and not seen & {_key(p) for p in fine}     # the budget, all new
    for p in fine:
        for k in ranges:
            assert pts[12][k] / ratios[k] * (1 - 1e-12) <= p[k] <= pts[12][k] * ratios[k] * (
                1 + 1e-12)
    corner = fine_grid(pts[0], ratios, ranges, 25, seen)      # clipped at the range's edge
    assert len(corner) == 25 and all(p['ke1'] >= 1.0 and p['eps'] >= 1e-4 for p in corner)
    assert len(coarse_grid({'L': (1e-3, 1e3)}, 1)[0]) == 1
    assert len(coarse_grid({'L': (1e-3, 1e3)}, 50)[0]) == 25


def test_too_short_bag_says_how_long(noisy_bag: Path, tmp_path: Path, capsys) -> None:
    out = tmp_path / 'g.yaml'
    code, err = _tune(capsys, [str(noisy_bag), '--observer', 'ftdo', '--out', str(out)])
    assert code == 2
    assert 'too short' in err and 'at least 12.2 s' in err and 'vessel_1' in err
    assert not out.exists()
    assert Criterion().min_duration_s(0.01) == pytest.approx(12.22)


@pytest.mark.parametrize('args, match', [
    (['--budget', '0'], '--budget: must be an integer >= 1'),
    (['--jobs', '0'], '--jobs'),
    (['--topic', 'vessel_1:truth=/vessel_1/disturbance_true'], 'never reads the true'),
    (['--observer', 'nope'], 'unknown observer'),
])
def test_bad_arguments_exit_2_and_write_nothing(noisy_bag: Path, tmp_path: Path, capsys,
                                                args: list[str], match: str) -> None:
    out = tmp_path / 'g.yaml'
    base = [str(noisy_bag), '--observer', 'ftdo', '--out', str(out), *FAST]
    code, err = _tune(capsys, base + args)
    assert code == 2 and match in err
    assert not out.exists()


def test_existing_output_is_kept(noisy_bag: Path, tmp_path: Path, capsys) -> None:
    out = tmp_path / 'g.yaml'
    out.write_text('mine')
    code, err = _tune(capsys, [str(noisy_bag), '--observer', 'ftdo', '--out', str(out), *FAST])
    assert code == 2 and 'exists' in err and out.read_text() == 'mine'


def test_vessel_without_wrench_is_refused(noisy_bag: Path, tmp_path: Path, capsys) -> None:
    run = read_run_bag(noisy_bag)
    tracks = {v: replace(t, tau_d=None, role_stamps={}) for v, t in run.tracks.items()}
    tracks['vessel_2'] = replace(tracks['vessel_2'], tau=None)
    bag = tmp_path / 'no_wrench'
    write_run_bag(bag, tracks, scenario_yaml=run.scenario_yaml)
    out = tmp_path / 'g.yaml'
    code, err = _tune(capsys, [str(bag), '--observer', 'ftdo', '--out', str(out), *FAST])
    assert code == 2 and 'vessel_2' in err and 'control wrench' in err
    assert not out.exists()


@dataclass(frozen=True)
class FixedGains:
    k: float = gain(1.0, unit='', description='not tunable')


def test_observer_without_tunable_gains(noisy_bag: Path, tmp_path: Path, capsys,
                                        monkeypatch: pytest.MonkeyPatch) -> None:
    plugin = ObserverPlugin(FixedGains, lambda m, g, *, lag_compensation=True: None, 'fixed')
    reg = ObserverRegistry.discover()
    reg.entries['fixed'] = RegisteredObserver('fixed', 'x:P', 'fixed-dist', loader=lambda: plugin)
    monkeypatch.setattr(obs, '_REGISTRY', reg)
    out = tmp_path / 'g.yaml'
    code, err = _tune(capsys, [str(noisy_bag), '--observer', 'fixed', '--out', str(out),
                               *FAST])
    assert code == 2 and 'no tunable gains' in err
    assert not out.exists()


def test_reestimate_gains_file_must_cover_every_vessel(noisy_bag: Path, tmp_path: Path,
                                                      capsys) -> None:
    gains = tmp_path / 'g.yaml'
    gains.write_text(yaml.safe_dump({'vessel_formation_gains': 1, 'observer': 'ftdo',
                                     'vessels': {'vessel_1': {'L': 2.0}}}))
    out = tmp_path / 'out'
    assert reestimate.main([str(noisy_bag), '--gains', str(gains), '--out', str(out)]) == 2
    assert 'vessel_2' in capsys.readouterr().err and not out.exists()
    gains.write_text(yaml.safe_dump({'vessel_formation_gains': 1, 'observer': 'ftdo',
                                     'vessels': {'vessel_1': {'L': -2.0}}}))
    assert reestimate.main([str(noisy_bag), '--gains', str(gains), '--out', str(out)]) == 2
    err = capsys.readouterr().err
    assert 'vessels.vessel_1.L' in err and str(gains) in err


def test_node_takes_a_gains_file(ros_context, tmp_path: Path) -> None:
    from rclpy.parameter import Parameter

    from vessel_formation.nodes.observer import ObserverNode
    gains = tmp_path / 'g.yaml'
    gains.write_text(yaml.safe_dump({'vessel_formation_gains': 1, 'observer': 'ftdo',
                                     'vessels': {'vessel_2': {'L': 0.3}}}))
    node = ObserverNode(context=ros_context, namespace='/vessel_2', parameter_overrides=[
        Parameter('scenario_file', value=str(PAPER)), Parameter('gains_file', value=str(gains))])
    try:
        assert node.get_parameter('method').value == 'ftdo'
        assert node.get_parameter('L').value == 0.3
        assert node.engine.observer.gains.L == 0.3
        desc = node.describe_parameters(['L'])[0].description
        assert 'N/s' in desc
    finally:
        node.destroy_node()
