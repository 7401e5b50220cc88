"""The offline re-estimation rate: a paper-scenario bag re-estimated in process."""
from __future__ import annotations

import contextlib
import io
import statistics
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from vessel_formation.bag import read_run_bag, write_run_bag
from vessel_formation.cli import reestimate
from vessel_formation.cli.runs import default_scenario
from vessel_formation.reestimation import plan_reestimation, reestimate_run
from vessel_formation.scenario import load_scenario
from vessel_formation.simulation import run_scenario


def reestimate_rate(duration_s: float, repeat: int, work: Path,
                     progress: Callable[[str], None]) -> dict[str, Any]:
    """Offline re-estimation of a paper-scenario bag with the TSMO: rates in x real time."""
    scenario = load_scenario(default_scenario()).with_overrides(duration_s=duration_s)
    bag = work / 'reestimate_in'
    progress(f're-estimation: writing a {duration_s:g} s bag of the paper scenario')
    write_run_bag(bag, run_scenario(scenario), scenario_yaml=scenario.to_yaml())
    roles = ('odom', 'control_wrench', 'disturbance_true')
    run = read_run_bag(bag, roles=roles)
    samples = sum(t.stamp_ns.size for t in run.tracks.values())
    span = scenario.duration_s
    messages = 3 * samples                        # odometry, wrench, truth per sample
    plan = plan_reestimation(run, method='tsmo')
    est, cmd = [], []
    for _ in range(repeat):
        t0 = time.perf_counter()
        reestimate_run(run, plan)
        est.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        with contextlib.redirect_stdout(io.StringIO()):
            code = reestimate.main([str(bag), '--observer', 'tsmo', '--out',
                                    str(work / 'reestimate_out'), '--force', '--quiet',
                                    '--json'])
        cmd.append(time.perf_counter() - t0)
        if code != 0:
            raise RuntimeError(f'reestimate failed with exit {code}')
    e, c = statistics.median(est), statistics.median(cmd)
    return {'bag_s': span, 'vessels': len(run.tracks), 'input_messages': messages,
            'observer': 'tsmo', 'estimate_s': e, 'estimate_x_real_time': span / e,
            'estimate_messages_per_s': messages / e, 'command_s': c,
            'command_x_real_time': span / c, 'command_messages_per_s': messages / c,
            'runs_command_s': cmd, 'runs_estimate_s': est}
