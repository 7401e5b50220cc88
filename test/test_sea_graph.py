"""At sea through the node graph: scripts/run_formation.sh == `simulate`, bit for bit, with the
environment and thrusters on (the simulator publishes the lumped truth and the applied wrench,
the injector the synthetic profile; the observer takes the applied wrench when configured)."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from vessel_formation.bag import read_run_bag
from vessel_formation.cli import simulate

ROOT = Path(__file__).resolve().parents[1]
MODERATE = ROOT / 'config' / 'sea_state_moderate.yaml'
FIELDS = ('nu', 'tau', 'tau_d', 'tau_hat', 'tau_applied', 'tau_profile')


@pytest.mark.parametrize('layout', [['--process-per', 'vessel'],
                                    # the recorder in the second group process: the
                                    # simulators' further outputs (truth, applied wrench)
                                    # reach it in process or, from the first, in bundles
                                    ['--process-per', 'group', '--processes', '2']])
def test_graph_at_sea_equals_simulate_bit_for_bit(tmp_path: Path, ros_domain: int,
                                                  layout: list[str]) -> None:
    from test_run_formation import _run, _tagged_env, _wait_gone

    cfg = yaml.safe_load(MODERATE.read_text())
    cfg['actuators']['observer_input'] = 'applied'
    cfg['vessels']['vessel_1']['disturbance'] = {'type': 'constant', 'value': [0.3, -0.2, 0.1]}
    scenario = tmp_path / 'sea.yaml'
    scenario.write_text(yaml.safe_dump(cfg))
    env, tag = _tagged_env(ros_domain)
    out, ref = tmp_path / 'graph', tmp_path / 'ref'
    proc = _run([str(scenario), '--duration', '1', '--out', str(out), *layout], env, tag)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert _wait_gone(tag, 5.0) == []
    assert simulate.main([str(scenario), '--duration', '1', '--out', str(ref), '--quiet']) == 0
    ra, rr = read_run_bag(out), read_run_bag(ref)
    assert set(ra.tracks) == set(rr.tracks) == {'vessel_1', 'vessel_2', 'vessel_3'}
    for v in rr.tracks:
        for f in FIELDS:
            x, z = getattr(ra.tracks[v], f), getattr(rr.tracks[v], f)
            assert x is not None and x.shape == (101, 3), (v, f)
            assert np.array_equal(x, z), (v, f)
        assert np.abs(ra.tracks[v].eta - rr.tracks[v].eta).max() <= 1e-12   # psi via quaternion
    t1 = rr.tracks['vessel_1']
    np.testing.assert_array_equal(t1.tau_profile, np.tile([0.3, -0.2, 0.1], (101, 1)))
    assert np.abs(t1.tau_d - t1.tau_profile).max() > 1e-3                 # the sea's part
