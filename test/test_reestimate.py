"""Offline re-estimation: the core (wrench means, exact reproduction) and the `reestimate` CLI
(project bags, foreign bags, bad input that must leave no output and an untouched input)."""
from __future__ import annotations

import hashlib
import json
import os
import shutil
from pathlib import Path

import numpy as np
import pytest
import yaml
from rosbags.typesys import Stores, get_typestore

from vessel_formation.bag import BagStreamWriter, VesselTrack, read_run_bag, write_run_bag
from vessel_formation.cli import reestimate, report, simulate
from vessel_formation.errors import ConfigError
from vessel_formation.models import preset
from vessel_formation.observers import make_observer
from vessel_formation.reestimation import (
    interval_means,
    mean_wrench,
    plan_reestimation,
    reestimate_track,
)

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / 'config' / 'paper_formation.yaml'
TS = get_typestore(Stores.ROS2_JAZZY)
VESSELS = ('vessel_1', 'vessel_2', 'vessel_3')


def tree_hash(path: Path) -> dict[str, str]:
    """sha256 of every file under ``path`` (and the listing itself)."""
    return {str(p.relative_to(path)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(path.rglob('*')) if p.is_file()}


def leftovers(directory: Path) -> list[str]:
    return sorted(p.name for p in directory.iterdir() if '.partial-' in p.name)


@pytest.fixture(scope='module')
def paper_bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The issue's check bag: `simulate config/paper_formation.yaml --duration 5`."""
    out = tmp_path_factory.mktemp('sim') / 'paper5'
    assert simulate.main([str(PAPER), '--duration', '5', '--out', str(out), '--quiet']) == 0
    return out


# ------------------------------------------------------------------ the mean applied wrench

def brute_mean(cs: np.ndarray, tau: np.ndarray, t0: int, t1: int) -> np.ndarray:
    """Mean over (t0, t1] from the held command at every nanosecond's midpoint (exact for
    integer breakpoints)."""
    t = np.arange(t0, t1) + 0.5
    j = np.searchsorted(cs, t, side='right') - 1
    return tau[j].mean(axis=0)


def test_mean_wrench_is_the_exact_piecewise_integral() -> None:
    cs = np.array([0, 10, 25, 40])
    tau = np.array([[1.0, 0, 0], [2, 0, 0], [4, 0, 0], [8, 0, -1]])
    assert mean_wrench(cs, tau, 5, 30)[0] == pytest.approx((5 * 1 + 15 * 2 + 5 * 4) / 25)
    # a command stamped exactly at t0 applies over (t0, t1]; the last one holds
    np.testing.assert_array_equal(mean_wrench(cs, tau, 10, 25), tau[1])
    np.testing.assert_array_equal(mean_wrench(cs, tau, 40, 90), tau[3])
    rng = np.random.default_rng(4)
    for _ in range(50):
        cs = np.unique(rng.integers(0, 400, 12))
        tau = rng.normal(size=(cs.size, 3))
        t = np.unique(rng.integers(cs[0], 500, 8))
        got = interval_means(cs, tau, t)
        want = np.array([brute_mean(cs, tau, a, b) for a, b in zip(t[:-1], t[1:], strict=True)])
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)


def test_one_command_per_interval_is_returned_bit_for_bit() -> None:
    rng = np.random.default_rng(5)
    stamps = np.arange(100, dtype=np.int64) * 10_000_000
    tau = rng.normal(size=(100, 3)) * 1e3
    np.testing.assert_array_equal(interval_means(stamps, tau, stamps), tau[:-1])


def test_mean_wrench_rejects_intervals_before_the_first_command() -> None:
    with pytest.raises(ValueError, match='before the first command'):
        mean_wrench(np.array([10, 20]), np.ones((2, 3)), 5, 15)
    with pytest.raises(ValueError, match='empty interval'):
        mean_wrench(np.array([10, 20]), np.ones((2, 3)), 15, 15)


# ------------------------------------------------------------------ exact reproduction

def test_reestimation_reproduces_the_recorded_estimates_bit_for_bit(paper_bag: Path) -> None:
    run = read_run_bag(paper_bag)
    plan = plan_reestimation(run)
    for vessel, track in run.tracks.items():
        p = plan.vessels[vessel]
        assert p.method.value == 'tsmo' and p.gains.ke2 == 100.25
        est = reestimate_track(p.model, track, p.method, p.gains, plan.lag_compensation)
        assert np.abs(est - track.tau_hat).max() <= 1e-12
        np.testing.assert_array_equal(est, track.tau_hat)
        assert np.abs(est).max() > 0.1       # not a comparison of zeros


@pytest.mark.parametrize('method', ['ecdo', 'ftdo', 'nonlinear_sign'])
def test_other_observers_and_no_lag_compensation_reproduce_too(tmp_path: Path,
                                                               method: str) -> None:
    bag = tmp_path / 'b'
    assert simulate.main([str(PAPER), '--duration', '1', '--observer', method,
                          '--no-lag-compensation', '--out', str(bag), '--quiet']) == 0
    run = read_run_bag(bag)
    plan = plan_reestimation(run)
    assert plan.lag_compensation is False
    out = tmp_path / 'again'
    assert reestimate.main([str(bag), '--out', str(out), '--quiet']) == 0
    again = read_run_bag(out)
    for vessel, track in run.tracks.items():
        np.testing.assert_array_equal(again.tracks[vessel].tau_hat, track.tau_hat)


def test_commands_on_another_grid_use_the_interval_mean() -> None:
    """Odometry at 10 Hz, commands at 40 Hz: the observer gets the mean of four commands."""
    model = preset('paper_follower')
    rng = np.random.default_rng(6)
    odom = np.arange(30, dtype=np.int64) * 100_000_000
    ctrl = np.arange(120, dtype=np.int64) * 25_000_000
    tau = rng.normal(size=(120, 3))
    nu = np.cumsum(rng.normal(size=(30, 3)) * 0.01, axis=0)
    track = VesselTrack(stamp_ns=odom, eta=np.zeros((30, 3)), nu=nu, tau=tau,
                        role_stamps={'control_wrench': ctrl})
    got = reestimate_track(model, track, 'ecdo', {'k0': 3.0})
    obs = make_observer('ecdo', model, {'k0': 3.0})
    want = [obs.update(0.0, nu[0], np.zeros(3))]
    for k in range(1, 30):
        want.append(obs.update(k * 0.1, nu[k], tau[4 * (k - 1):4 * k].mean(axis=0)))
    np.testing.assert_allclose(got, np.array(want), rtol=0, atol=1e-12)


def test_odometry_before_the_first_command_gets_zero_estimates() -> None:
    model = preset('paper_follower')
    odom = np.arange(10, dtype=np.int64) * 100
    track = VesselTrack(stamp_ns=odom, eta=np.zeros((10, 3)), nu=np.ones((10, 3)),
                        tau=np.ones((5, 3)),
                        role_stamps={'control_wrench': np.arange(5, dtype=np.int64) * 100 + 350})
    est = reestimate_track(model, track, 'ecdo')
    np.testing.assert_array_equal(est[:4], 0.0)     # the observer starts at t = 400 ns
    obs = make_observer('ecdo', model)
    obs.update(400e-9, np.ones(3), np.zeros(3))
    np.testing.assert_array_equal(est[5], obs.update(500e-9, np.ones(3), np.ones(3)))


# ------------------------------------------------------------------ the command, project bags

def run_cli(args: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    capsys.readouterr()
    code = reestimate.main(args)
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def test_cli_json_is_the_report_of_the_written_bag(paper_bag: Path, tmp_path: Path,
                                                   capsys: pytest.CaptureFixture[str]) -> None:
    before = tree_hash(paper_bag)
    out = tmp_path / 'ftdo'
    code, stdout, _ = run_cli([str(paper_bag), '--observer', 'ftdo', '--param', 'L=2',
                               '--out', str(out), '--json', '--quiet'], capsys)
    assert code == 0
    got = json.loads(stdout)
    assert report.main([str(out), '--json']) == 0
    assert json.loads(capsys.readouterr().out) == got
    assert {v['observer'] for v in got['vessels'].values()} == {'ftdo'}
    assert got['formation'] is not None and all(v['rms_all'] for v in got['vessels'].values())
    cfg = yaml.safe_load(read_run_bag(out).scenario_yaml)
    assert cfg['vessels']['vessel_2']['observer'] == {'method': 'ftdo', 'L': 2,
                                                      'lambda0': 1.5, 'lambda1': 1.1}
    src, new = read_run_bag(paper_bag), read_run_bag(out)
    for v in VESSELS:       # odometry, wrench and truth are carried over unchanged
        for attr in ('stamp_ns', 'eta', 'nu', 'tau', 'tau_d'):
            np.testing.assert_array_equal(getattr(new.tracks[v], attr),
                                          getattr(src.tracks[v], attr))
        assert not np.array_equal(new.tracks[v].tau_hat, src.tracks[v].tau_hat)
    assert tree_hash(paper_bag) == before


def test_cli_with_the_recorded_observer_reproduces_the_bag(paper_bag: Path, tmp_path: Path,
                                                           capsys) -> None:
    out = tmp_path / 'same'
    code, stdout, _ = run_cli([str(paper_bag), '--observer', 'tsmo', '--out', str(out)],
                              capsys)
    assert code == 0 and 'vessel_1' in stdout and 'tsmo' in stdout
    src, new = read_run_bag(paper_bag), read_run_bag(out)
    for v in VESSELS:
        np.testing.assert_array_equal(new.tracks[v].tau_hat, src.tracks[v].tau_hat)
    assert yaml.safe_load(new.scenario_yaml) == yaml.safe_load(src.scenario_yaml)


def test_parallel_vessels_give_the_same_numbers(paper_bag: Path, tmp_path: Path,
                                                capsys) -> None:
    out = tmp_path / 'jobs'
    assert run_cli([str(paper_bag), '--observer', 'ftdo', '--jobs', '2', '--out', str(out),
                    '--quiet'], capsys)[0] == 0
    run = read_run_bag(paper_bag)
    plan = plan_reestimation(run, method='ftdo')
    for v, track in read_run_bag(out).tracks.items():
        p = plan.vessels[v]
        np.testing.assert_array_equal(
            track.tau_hat, reestimate_track(p.model, run.tracks[v], p.method, p.gains))
    assert run_cli([str(paper_bag), '--jobs', '0', '--out', str(tmp_path / 'x')],
                   capsys)[0] == 2


def test_force_replaces_and_the_input_is_never_the_output(paper_bag: Path, tmp_path: Path,
                                                          capsys) -> None:
    out = tmp_path / 'o'
    assert run_cli([str(paper_bag), '--out', str(out), '--quiet'], capsys)[0] == 0
    code, _, err = run_cli([str(paper_bag), '--out', str(out), '--quiet'], capsys)
    assert code == 2 and f'{out}: exists already' in err
    assert run_cli([str(paper_bag), '--out', str(out), '--observer', 'ecdo', '--force',
                    '--quiet'], capsys)[0] == 0
    assert yaml.safe_load(read_run_bag(out).scenario_yaml)['vessels']['vessel_1'][
        'observer']['method'] == 'ecdo'
    before = tree_hash(paper_bag)
    for target in (paper_bag, paper_bag / 'inside', paper_bag.parent):
        code, _, err = run_cli([str(paper_bag), '--out', str(target), '--force'], capsys)
        assert code == 2 and 'overlaps the input bag' in err
    assert tree_hash(paper_bag) == before


# ------------------------------------------------------------------ foreign bags

def odometry(stamp: int, nu: np.ndarray, frame: str = 'odom') -> object:
    t = TS.types
    return t['nav_msgs/msg/Odometry'](
        header=t['std_msgs/msg/Header'](
            stamp=t['builtin_interfaces/msg/Time'](sec=stamp // 10**9, nanosec=stamp % 10**9),
            frame_id=frame),
        child_frame_id='boat_base',
        pose=t['geometry_msgs/msg/PoseWithCovariance'](
            pose=t['geometry_msgs/msg/Pose'](
                position=t['geometry_msgs/msg/Point'](x=1.0, y=2.0, z=0.5),
                orientation=t['geometry_msgs/msg/Quaternion'](x=0.0, y=0.0, z=0.0, w=1.0)),
            covariance=np.full(36, 0.1)),
        twist=t['geometry_msgs/msg/TwistWithCovariance'](
            twist=t['geometry_msgs/msg/Twist'](
                linear=t['geometry_msgs/msg/Vector3'](x=nu[0], y=nu[1], z=0.0),
                angular=t['geometry_msgs/msg/Vector3'](x=0.0, y=0.0, z=nu[2])),
            covariance=np.zeros(36)))


def wrench(stamp: int, tau: np.ndarray, frame: str = 'boat_base') -> object:
    t = TS.types
    vec = t['geometry_msgs/msg/Vector3']
    return t['geometry_msgs/msg/WrenchStamped'](
        header=t['std_msgs/msg/Header'](
            stamp=t['builtin_interfaces/msg/Time'](sec=stamp // 10**9, nanosec=stamp % 10**9),
            frame_id=frame),
        wrench=t['geometry_msgs/msg/Wrench'](force=vec(x=tau[0], y=tau[1], z=0.0),
                                             torque=vec(x=0.0, y=0.0, z=tau[2])))


T0 = 1_700_000_000 * 10**9


def foreign_bag(path: Path, n: int = 200, *, odom_type: str = 'nav_msgs/msg/Odometry',
                nan_at: int | None = None, backwards_at: int | None = None) -> tuple[Path, dict]:
    """A real-vessel style bag: /boat/odometry/filtered at 50 Hz, /boat/cmd at 25 Hz."""
    rng = np.random.default_rng(7)
    nu = np.cumsum(rng.normal(size=(n, 3)) * 0.01, axis=0)
    tau = rng.normal(size=(n // 2, 3)) * 5
    odom_t = T0 + 20_000_000 * np.arange(n)
    cmd_t = T0 + 40_000_000 * np.arange(n // 2)
    if backwards_at is not None:
        odom_t[backwards_at] = odom_t[backwards_at - 2]
    with BagStreamWriter(path) as w:
        w.add_topic('/boat/odometry/filtered', odom_type)
        w.add_topic('/boat/cmd', 'geometry_msgs/msg/WrenchStamped', 'best_effort')
        for k in range(n):
            v = nu[k].copy()
            if k == nan_at:
                v[1] = np.nan
            msg = (odometry(int(odom_t[k]), v) if odom_type.endswith('Odometry')
                   else wrench(int(odom_t[k]), v))
            w.write('/boat/odometry/filtered', int(odom_t[k]), msg)
            if k % 2 == 0:
                w.write('/boat/cmd', int(cmd_t[k // 2]), wrench(int(cmd_t[k // 2]), tau[k // 2]))
    return path, {'nu': nu, 'tau': tau, 'odom_t': odom_t, 'cmd_t': cmd_t}


MAP = ['--topic', 'boat:odom=/boat/odometry/filtered', '--topic', 'boat:wrench=/boat/cmd']


def test_foreign_bag_needs_a_model_then_reestimates(tmp_path: Path, capsys) -> None:
    bag, data = foreign_bag(tmp_path / 'boat')
    before = tree_hash(bag)
    out = tmp_path / 'est'
    code, _, err = run_cli([str(bag), *MAP, '--observer', 'tsmo', '--out', str(out)], capsys)
    assert code == 2 and '--model boat' in err and 'vessel boat' in err
    assert not out.exists() and leftovers(tmp_path) == []
    code, stdout, _ = run_cli([str(bag), *MAP, '--model', 'boat=paper_follower', '--observer',
                               'tsmo', '--out', str(out), '--json'], capsys)
    assert code == 0
    rep = json.loads(stdout)['vessels']['boat']
    assert rep['observer'] == 'tsmo' and rep['samples'] == 200
    assert rep['rms_all'] is None and rep['t_s'] is None          # no truth: null metrics
    assert rep['rate_hz'] == pytest.approx(50.0)
    got = read_run_bag(out).tracks['boat']
    np.testing.assert_array_equal(got.stamp_ns, data['odom_t'])
    np.testing.assert_array_equal(got.nu, data['nu'])
    np.testing.assert_array_equal(got.stamps('control_wrench'), data['cmd_t'])
    assert got.tau_d is None
    want = reestimate_track(preset('paper_follower'),
                            VesselTrack(stamp_ns=data['odom_t'], nu=data['nu'],
                                        tau=data['tau'],
                                        role_stamps={'control_wrench': data['cmd_t']}), 'tsmo')
    np.testing.assert_array_equal(got.tau_hat, want)
    assert tree_hash(bag) == before
    # the output records enough to be re-estimated again without --model
    again = tmp_path / 'again'
    assert run_cli([str(out), '--out', str(again), '--quiet'], capsys)[0] == 0
    np.testing.assert_array_equal(read_run_bag(again).tracks['boat'].tau_hat, want)


def test_model_file_and_parameters(tmp_path: Path, capsys) -> None:
    bag, _ = foreign_bag(tmp_path / 'boat', n=40)
    model = ROOT / 'config' / 'models' / 'example_model.yaml'
    out = tmp_path / 'o'
    code, _, err = run_cli([str(bag), *MAP, '--model', f'boat={model}', '--observer', 'ecdo',
                            '--param', 'k0=3', '--out', str(out), '--quiet'], capsys)
    assert code == 0, err
    cfg = yaml.safe_load(read_run_bag(out).scenario_yaml)
    assert cfg['vessels']['boat']['observer'] == {'method': 'ecdo', 'k0': 3}
    for args, needle in ((['--model', 'boat=no_such_preset_or_file'], '--model boat'),
                         (['--model', 'ship=paper_follower'], "no such vessel in the bag"),
                         (['--model', 'boat=paper_follower', '--param', 'ke9=1'], 'ke9'),
                         (['--model', 'boat=paper_follower', '--topic', 'boat:speed=/x'],
                          'unknown role')):
        code, _, err = run_cli([str(bag), *MAP, '--observer', 'ecdo', *args, '--out',
                                str(tmp_path / 'x')], capsys)
        assert code == 2 and needle in err, err
        assert not (tmp_path / 'x').exists()


# ------------------------------------------------------------------ bad input

def _truncated(tmp_path: Path, paper_bag: Path) -> Path:
    dst = tmp_path / 'truncated'
    shutil.copytree(paper_bag, dst)
    mcap = next(dst.glob('*.mcap'))
    os.truncate(mcap, mcap.stat().st_size // 2)
    return dst


def _corrupt(tmp_path: Path, paper_bag: Path) -> Path:
    dst = tmp_path / 'corrupt'
    shutil.copytree(paper_bag, dst)
    mcap = next(dst.glob('*.mcap'))
    data = bytearray(mcap.read_bytes())
    data[-30:-20] = b'\xff' * 10                  # the footer's summary offsets
    mcap.write_bytes(bytes(data))
    return dst


def _foreign(name: str, **kwargs: object):
    return lambda tmp, paper: foreign_bag(tmp / name, **kwargs)[0]


#: case -> (make the input, text the error must contain, is it a foreign bag)
BAD_INPUTS = {
    'missing path': (lambda tmp, paper: tmp / 'nope', 'no such bag directory', False),
    'not a bag (empty dir)': (lambda tmp, paper: (tmp / 'empty').mkdir() or tmp / 'empty',
                              'no metadata.yaml', False),
    'not a bag (a file)': (lambda tmp, paper: next(paper.glob('*.mcap')),
                           'not a bag directory', False),
    'truncated mcap': (_truncated, 'bag_repair', False),
    'corrupt mcap': (_corrupt, 'cannot read bag', False),
    'wrong topic type': (_foreign('wrongtype', odom_type='geometry_msgs/msg/WrenchStamped'),
                         '/boat/odometry/filtered has type geometry_msgs/msg/WrenchStamped, '
                         'expected nav_msgs/msg/Odometry', True),
    'non-monotonic stamps': (_foreign('back', backwards_at=50),
                             '/boat/odometry/filtered: header stamps not strictly increasing',
                             True),
    'non-finite value': (_foreign('nan', nan_at=30),
                         'topic /boat/odometry/filtered: message 30', True),
}


def _fingerprint(src: Path) -> object:
    if src.is_dir():
        return tree_hash(src)
    return hashlib.sha256(src.read_bytes()).hexdigest() if src.exists() else None


@pytest.mark.parametrize('case', list(BAD_INPUTS))
def test_bad_input_exits_2_names_the_problem_and_writes_nothing(
        case: str, paper_bag: Path, tmp_path: Path, capsys) -> None:
    make, needle, foreign = BAD_INPUTS[case]
    work = tmp_path / 'in'
    work.mkdir()
    src = make(work, paper_bag)
    before = _fingerprint(src)
    outdir = tmp_path / 'outdir'
    outdir.mkdir()
    args = [str(src), '--out', str(outdir / 'new'), '--quiet']
    if foreign:
        args += [*MAP, '--model', 'boat=paper_follower', '--observer', 'tsmo']
    code, _, err = run_cli(args, capsys)
    assert code == 2, err
    assert needle in err and str(src) in err, err
    assert list(outdir.iterdir()) == []          # no output, no partial directory
    assert _fingerprint(src) == before           # the input is untouched


def test_vessel_without_odometry_or_wrench(tmp_path: Path, capsys) -> None:
    bag = tmp_path / 'noodom'
    with BagStreamWriter(bag) as w:
        w.add_topic('/v1/control_wrench', 'geometry_msgs/msg/WrenchStamped')
        w.write('/v1/control_wrench', T0, wrench(T0, np.ones(3)))
    code, _, err = run_cli([str(bag), '--model', 'v1=paper_follower', '--observer', 'tsmo',
                            '--out', str(tmp_path / 'o')], capsys)
    assert code == 2 and 'vessel v1 has no odometry' in err and str(bag) in err
    nowrench = tmp_path / 'nowrench'
    write_run_bag(nowrench, {'v1': VesselTrack(stamp_ns=np.arange(5) * 10, eta=np.zeros((5, 3)),
                                               nu=np.zeros((5, 3)))}, scenario_yaml=None)
    code, _, err = run_cli([str(nowrench), '--model', 'v1=paper_follower', '--observer',
                            'tsmo', '--out', str(tmp_path / 'o')], capsys)
    assert code == 2 and 'vessel v1 has no control wrench topic' in err
    assert not (tmp_path / 'o').exists()


def test_plan_names_the_vessel_without_a_model(tmp_path: Path) -> None:
    bag, _ = foreign_bag(tmp_path / 'boat', n=10)
    run = read_run_bag(bag, topics={'boat': {'odom': '/boat/odometry/filtered',
                                             'control_wrench': '/boat/cmd'}})
    with pytest.raises(ConfigError, match='vessel boat'):
        plan_reestimation(run, method='tsmo')
    with pytest.raises(ConfigError, match='--observer'):
        plan_reestimation(run, models={'boat': preset('paper_follower')})


# ------------------------------------------------------------------ the reference bags

def readme_commands() -> list[list[str]]:
    """The `simulate` commands of bags/README.md's "Regenerate" block, as argument lists."""
    text = (ROOT / 'bags' / 'README.md').read_text()
    block = text.split('## Regenerate', 1)[1].split('```bash', 1)[1].split('```', 1)[0]
    prefix = 'ros2 run vessel_formation simulate '
    return [line[len(prefix):].split() for line in block.splitlines()
            if line.startswith(prefix)]


def test_reference_bags_match_the_current_code(tmp_path: Path) -> None:
    commands = readme_commands()
    assert len(commands) == 2
    total = 0
    for args in commands:
        out = Path(args[args.index('--out') + 1])
        ref = ROOT / out
        assert ref.is_dir(), f'{ref} is listed in bags/README.md but missing'
        size = sum(p.stat().st_size for p in ref.iterdir())
        assert size <= 10 * 2**20
        total += size
        fresh = tmp_path / out.name
        args = [str(ROOT / a) if a.startswith('config/') else a for a in args]
        args[args.index('--out') + 1] = str(fresh)
        assert simulate.main([*args, '--quiet']) == 0
        want, got = read_run_bag(fresh), read_run_bag(ref)
        assert got.scenario_yaml == want.scenario_yaml
        assert set(got.tracks) == set(want.tracks) == set(VESSELS)
        for v in VESSELS:
            for attr in ('stamp_ns', 'eta', 'nu', 'tau', 'tau_d', 'tau_hat'):
                np.testing.assert_array_equal(getattr(got.tracks[v], attr),
                                              getattr(want.tracks[v], attr), err_msg=attr)
            assert got.tracks[v].role_stamps == {}
        # and the re-estimator reproduces each reference bag exactly
        plan = plan_reestimation(got)
        p = plan.vessels['vessel_1']
        np.testing.assert_array_equal(
            reestimate_track(p.model, got.tracks['vessel_1'], p.method, p.gains,
                             plan.lag_compensation), got.tracks['vessel_1'].tau_hat)
    assert total <= 8 * 2**20                     # the committed total stays small
