"""benchmarks/topology_floor.py: the paper graph of forwarder nodes runs to the end and
delivers every stream's every sample to its sink (a wrong dependency would deadlock it)."""
from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import pytest
from conftest import graph_timeout

ROOT = Path(__file__).resolve().parent.parent


def _tool():
    spec = importlib.util.spec_from_file_location('topology_floor',
                                                  ROOT / 'benchmarks' / 'topology_floor.py')
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.timeout(graph_timeout(0.5, runs=1, processes=True, extra_s=10.0))
def test_floor_runs_the_paper_topology_to_the_end(ros_domain: int, capsys) -> None:
    from vessel_formation.lockstep import scenario_engines
    from vessel_formation.scenario import load_scenario

    tool = _tool()
    code = tool.main(['--duration', '0.5', '--repeat', '1', '--pairs', '20', '--skip-graph',
                      '--domain', str(ros_domain), '--json'])
    out = capsys.readouterr()
    assert code == 0, out.err[-2000:]
    result = json.loads(out.out)
    scenario = load_scenario(tool.DEFAULT_SCENARIO).with_overrides(duration_s=0.5)
    streams = sum(len(e.output_keys()) for e in scenario_engines(scenario))
    assert result['messages_recorded'] == streams * (scenario.n_steps + 1)
    assert result['median']['floor_steps_per_s'] > 0
    assert result['median']['round_trips_per_s'] > 0
    assert result['deliveries_per_step'] == 34
