"""Scenario generators: graphs, shapes, determinism, validation, the CLI, checked-in examples."""
from __future__ import annotations

import itertools
import json
import math
import shlex
from pathlib import Path

import numpy as np
import pytest
import yaml

from vessel_formation.cli import generate, report, simulate
from vessel_formation.errors import ConfigError
from vessel_formation.generators import (
    GeneratorSpec,
    Shape,
    Topology,
    edge_count,
    follower_models,
    formation_slots,
    generate_config,
    generate_yaml,
    undirected_edges,
    validate_config,
)
from vessel_formation.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = sorted((ROOT / 'config' / 'generated').glob('*.yaml'))
HEADER_CMD = '#   ros2 run vessel_formation generate '


def _neighbours(cfg: dict) -> dict[str, dict[str, float]]:
    return cfg['graph']['neighbours']


@pytest.mark.parametrize('topology,shape', list(itertools.product(
    [t.value for t in Topology], [s.value for s in Shape])))
def test_every_topology_and_shape_validates(topology: str, shape: str) -> None:
    n = 7
    cfg = generate_config(GeneratorSpec(n=n, topology=topology, shape=shape,
                                        weights='random', seed=5))
    scenario = validate_config(cfg)
    assert list(scenario.vessels) == [f'vessel_{k}' for k in range(1, n + 1)]
    assert scenario.graph.leader == 'vessel_1'
    assert scenario.graph.neighbours('vessel_1') == {}          # the leader hears nobody
    assert not scenario.warnings                                 # ke2 >= pi_i everywhere
    nb = _neighbours(cfg)
    for i, row in nb.items():                                    # undirected, minus the leader
        for j, w in row.items():
            assert 0.5 <= w <= 2.0
            if j != 'vessel_1':
                assert nb[j][i] == w
    expected = {'chain': 2 * n - 3, 'ring': 2 * n - 2, 'star': n - 1,
                'complete': (n - 1) ** 2}
    if topology in expected:
        assert edge_count(cfg) == expected[topology]


@pytest.mark.parametrize('seed', range(20))
def test_random_graph_is_a_connected_tree_at_p0(seed: int) -> None:
    rng = np.random.default_rng(seed)
    edges = undirected_edges('random', 15, rng, edge_probability=0.0)
    assert len(edges) == 14
    seen, stack = {0}, [0]
    while stack:
        a = stack.pop()
        for i, j in edges:
            for u, v in ((i, j), (j, i)):
                if u == a and v not in seen:
                    seen.add(v)
                    stack.append(v)
    assert seen == set(range(15))


def test_random_graph_depends_on_the_seed_only() -> None:
    a = generate_yaml(GeneratorSpec(n=10, topology='random', weights='random', seed=3))
    b = generate_yaml(GeneratorSpec(n=10, topology='random', weights='random', seed=3))
    c = generate_yaml(GeneratorSpec(n=10, topology='random', weights='random', seed=4))
    assert a == b
    assert a != c


@pytest.mark.parametrize('shape', [s.value for s in Shape])
@pytest.mark.parametrize('n', [2, 3, 5, 12, 24])
def test_slots_are_spacing_apart_and_the_leader_at_the_centre(shape: str, n: int) -> None:
    slots = formation_slots(shape, n, 10.0)
    assert slots.shape == (n, 2)
    assert np.all(slots[0] == 0.0)
    dist = np.linalg.norm(slots[:, None, :] - slots[None, :, :], axis=2)
    dist[np.diag_indices(n)] = np.inf
    assert dist.min() >= 10.0 - 1e-9


def test_wedge_of_three_is_the_papers_triangle() -> None:
    cfg = generate_config(GeneratorSpec(n=3, shape='wedge', spacing_m=25.0, course_deg=90.0))
    back = 25.0 * math.sin(math.radians(65.0))
    offsets = {v: c['offset_m'] for v, c in cfg['vessels'].items()}
    assert offsets['vessel_1'] == [0.0, 0.0]
    assert np.allclose(offsets['vessel_2'], [-25.0, -back])     # left of a northward course
    assert np.allclose(offsets['vessel_3'], [25.0, -back])


def test_initial_states_are_near_their_slots() -> None:
    spec = GeneratorSpec(n=8, shape='circle', spacing_m=12.0, jitter_m=1.5, jitter_deg=4.0,
                         start_m=(100.0, -50.0), course_deg=30.0, seed=9)
    sc = validate_config(generate_config(spec))
    for v in sc.vessels.values():
        slot = np.array([100.0, -50.0]) + v.offset[:2]
        assert np.all(np.abs(v.eta0[:2] - slot) <= 1.5 + 1e-3)
        assert abs(math.degrees(v.eta0[2]) - 30.0) <= 4.0 + 1e-2
        assert np.all(v.nu0 == 0.0)


def test_disturbances_are_modest_and_bounded() -> None:
    for kind in ('sines', 'constant', 'none'):
        sc = validate_config(generate_config(GeneratorSpec(n=6, disturbance=kind, seed=2)))
        t = np.linspace(0.0, 200.0, 4001)
        for v in sc.vessels.values():
            tau_d = v.disturbance.sample(t)
            peak = np.linalg.norm(tau_d, axis=1).max()
            assert peak <= v.disturbance_bound + 1e-9          # the stated pi_i holds
            assert v.disturbance_bound <= 3.0 and v.gains.ke2 >= v.disturbance_bound
            rate = np.abs(np.diff(tau_d, axis=0) / np.diff(t)[:, None]).max()
            assert rate <= 0.3 + 1e-6                           # <= FTDO's L = 1 N/s
            if kind == 'none':
                assert peak == 0.0
            else:
                assert peak > 0.0


def test_model_mix_cycles_or_counts() -> None:
    cyc = GeneratorSpec(n=5, follower_models=('paper_follower', 'cybership2_skjetne'))
    assert follower_models(cyc) == ['paper_follower', 'cybership2_skjetne'] * 2
    cnt = GeneratorSpec(n=6, follower_models=('cybership2:2', 'paper_follower:3'))
    assert follower_models(cnt) == ['cybership2'] * 2 + ['paper_follower'] * 3
    cfg = generate_config(cnt)
    assert [v['model'] for v in cfg['vessels'].values()] == \
        ['cybership2', 'cybership2', 'cybership2'] + ['paper_follower'] * 3


@pytest.mark.parametrize('kwargs,field', [
    ({'n': 0}, 'n'),
    ({'n': 2, 'topology': 'ring'}, 'topology'),
    ({'n': 4, 'topology': 'tree'}, 'topology'),
    ({'n': 4, 'shape': 'square'}, 'shape'),
    ({'n': 4, 'spacing_m': 0.0}, 'spacing_m'),
    ({'n': 4, 'jitter_m': 6.0}, 'jitter_m'),
    ({'n': 4, 'weight_range': (2.0, 1.0)}, 'weight_range'),
    ({'n': 4, 'edge_probability': 1.5}, 'edge_probability'),
    ({'n': 4, 'follower_models': ('paper_follower:2',)}, 'follower_models'),
    ({'n': 4, 'follower_models': ('dinghy',)}, 'follower_models'),
    ({'n': 4, 'leader_model': 'dinghy'}, 'leader_model'),
    ({'n': 4, 'observer': 'kalman'}, 'observer'),
    ({'n': 4, 'rate_hz': 3.0}, 'scenario.rate_hz'),
])
def test_bad_settings_name_the_field(kwargs: dict, field: str) -> None:
    with pytest.raises(ConfigError) as err:
        generate_config(GeneratorSpec(**kwargs))
    assert err.value.field == field


def test_cli_writes_refuses_overwrite_and_forces(tmp_path: Path, capsys) -> None:
    out = tmp_path / 'f.yaml'
    args = ['--n', '5', '--topology', 'star', '--shape', 'line', '--out', str(out)]
    assert generate.main(args) == 0
    text = out.read_text()
    assert load_scenario(out).graph.neighbours('vessel_3') == {'vessel_1': 1.0}
    assert generate.main(args[:-2] + ['--seed', '1', '--out', str(out)]) == 2
    assert 'exists already' in capsys.readouterr().err
    assert out.read_text() == text                      # untouched
    assert generate.main(args[:-2] + ['--seed', '1', '--out', str(out), '--force']) == 0
    assert out.read_text() != text
    assert sorted(p.name for p in tmp_path.iterdir()) == ['f.yaml']   # no temp files left


def test_cli_errors_name_the_option(tmp_path: Path, capsys) -> None:
    out = tmp_path / 'g.yaml'
    assert generate.main(['--n', '2', '--topology', 'ring', '--out', str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith('error: --topology: a ring needs n >= 3') and not out.exists()
    assert generate.main(['--n', '4', '--spacing', '-3', '--out', str(out)]) == 2
    assert '--spacing' in capsys.readouterr().err and not out.exists()
    with pytest.raises(SystemExit) as ex:
        generate.main(['--help'])
    assert ex.value.code == 0
    assert '--topology {chain,ring,star,complete,random}' in capsys.readouterr().out


def _header_args(path: Path) -> list[str]:
    for line in path.read_text().splitlines():
        if line.startswith(HEADER_CMD):
            args = shlex.split(line[len(HEADER_CMD):])
            assert args[-2:] == ['--out', 'FILE']
            return args[:-2]
    raise AssertionError(f'{path}: no generator command in the header')


def test_examples_exist() -> None:
    names = {p.name for p in EXAMPLES}
    assert {'n6_ring_circle.yaml', 'n12_random_grid.yaml'} <= names


@pytest.mark.parametrize('path', EXAMPLES, ids=[p.name for p in EXAMPLES])
def test_checked_in_examples_are_reproduced_byte_for_byte(path: Path, tmp_path: Path) -> None:
    out = tmp_path / path.name
    assert generate.main(_header_args(path) + ['--out', str(out)]) == 0
    assert out.read_bytes() == path.read_bytes()
    sc = load_scenario(path)
    assert len(sc.vessels) == int(path.name[1:].split('_')[0])


def test_generated_formation_converges(tmp_path: Path, capsys) -> None:
    """simulate + report on a generated 4-vessel star: every follower ends near its slot."""
    scen = tmp_path / 'n4.yaml'
    assert generate.main(['--n', '4', '--topology', 'star', '--shape', 'line', '--seed', '1',
                          '--weights', 'random', '--duration', '30', '--rate', '50',
                          '--out', str(scen)]) == 0
    bag = tmp_path / 'bag'
    assert simulate.main([str(scen), '--out', str(bag), '--quiet']) == 0
    capsys.readouterr()
    assert report.main([str(bag), '--json']) == 0
    formation = json.loads(capsys.readouterr().out)['formation']
    sc = load_scenario(scen)
    lead = sc.vessels['vessel_1']
    for v, row in formation['vessels'].items():
        spec = sc.vessels[v]
        e0 = np.linalg.norm((spec.eta0[:2] - spec.offset[:2]) - (lead.eta0[:2] - lead.offset[:2]))
        assert e0 > 0.5                                  # it had somewhere to converge from
        assert row['final_m'] < 0.3 and row['final_m'] < 0.15 * e0, (v, row, e0)


def test_generated_yaml_is_plain_safe_yaml() -> None:
    text = generate_yaml(GeneratorSpec(n=3))
    cfg = yaml.safe_load(text)
    assert set(cfg) == {'scenario', 'reference', 'controller', 'observers', 'graph', 'vessels'}
    assert all(len(line) <= 99 for line in text.splitlines() if not line.startswith('#'))


def test_generators_are_ros_free() -> None:
    import subprocess
    import sys

    code = ('import sys, vessel_formation.generators, vessel_formation.cli.generate; '
            'sys.exit(int("rclpy" in sys.modules))')
    assert subprocess.run([sys.executable, '-c', code], cwd=ROOT).returncode == 0
