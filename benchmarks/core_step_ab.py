"""The core step cost of two or more commits, side by side (A/B), in thread CPU time.

    python benchmarks/core_step_ab.py REV [REV ...] [--repeat 5] [--duration 10]
        [--kinds core,calm,sea] [--sea-scenario sea_state_moderate.yaml] [--json]

Each REV (anything ``git archive`` takes; ``WORKTREE`` for the uncommitted tree) is unpacked
into a temporary directory; every measurement runs in a fresh child process with that code
first on ``sys.path``, the revisions alternating within each repetition so that a shared
machine's load falls on all of them alike. Every revision's engines are timed by this tool's
own code (each engine's ``_step`` wrapped, thread CPU time), not by the revision's bench, so
all of them are measured alike (64349b1^'s bench timed wall-clock time, main's thread time).
Kinds:

* ``core``: ``bench``'s core row (the generated N = 3 ring, wedge, 100 Hz scenario of the
  sweep, ``run_scenario`` with every engine's step timed);
* ``simulate``: the same scenario's whole in-process run (``run_scenario``: the engines and
  the lock-step bookkeeping between them), process CPU time per vessel and sample;
* ``calm`` / ``sea``: ``config/sea_state_moderate.yaml`` without / with its ``environment:``
  and ``actuators:`` (``sea_bench``'s pair), from the revision's own ``config/``, every
  engine's step timed; ``--sea-scenario`` names another scenario of ``config/`` for the pair
  (``sea_state_study.yaml``: the sea study's, vessels in formation, PID limits inside what
  the thrusters give);
* ``calm_run`` / ``sea_run``: the same pair's whole in-process run (engines and lock-step
  bookkeeping, as ``simulate``), process CPU time per vessel and sample.

Prints the median per role [us per vessel and sample] of each revision and kind, the ratio of
each revision's total to the first one's, and (with calm and sea, or calm_run and sea_run) each
revision's sea / calm ratio. The timer's own cost (``time.thread_time`` is a system call, about
1 us here; measured in each child around a step that does nothing) is taken off every timed
step; ``raw`` is the total with it. Not a test: numbers depend on the machine.
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]

#: run in the child: print the per-role cost of one kind as JSON. The timing is this tool's
#: own (not the revision's bench), so every revision is measured by the same code and clock.
CHILD = r'''
import json, sys, tempfile, time
from pathlib import Path
from vessel_formation import simulation
from vessel_formation.lockstep import ENGINES
kind, duration, config = sys.argv[1], float(sys.argv[2]), Path(sys.argv[3])
clock = time.thread_time                 # CPU time: other jobs of a shared machine barely
                                         # change it (a system call: ~1 us here)

def timer(spent, role, step):
    def timed(k):
        t0 = clock()
        out = step(k)
        spent[role] += clock() - t0
        return out
    return timed

def clock_cost():
    # the interval the timer measures around a step that does nothing [s]: median of 51
    # batches of 2000, each batch's mean
    spent = {'x': 0.0}
    noop = timer(spent, 'x', lambda k: None)
    means = []
    for _ in range(51):
        spent['x'] = 0.0
        for k in range(2000):
            noop(k)
        means.append(spent['x'] / 2000)
    return sorted(means)[25]

def timed_run(scenario):
    # run_scenario with every engine's step timed: us per vessel and sample, per role, raw
    # and less the timer's own cost (clock_cost per step)
    spent = dict.fromkeys(ENGINES, 0.0)
    made = simulation.scenario_engines

    def engines(sc, **kw):
        out = made(sc, **kw)
        for e in out:
            e._step = timer(spent, e.role, e._step)
        return out
    simulation.scenario_engines = engines
    try:
        simulation.run_scenario(scenario)
    finally:
        simulation.scenario_engines = made
    per = (scenario.n_steps + 1) * len(scenario.vessels)   # every engine steps every sample
    cost = 1e6 * clock_cost()
    out = {role: 1e6 * t / per - cost for role, t in spent.items()}
    out['total'] = sum(out.values())
    out['total_raw'] = out['total'] + len(spent) * cost
    out['clock_us'] = cost
    return out

if kind in ('core', 'simulate'):
    try:                                      # bench as a package (since the bench split)
        from vessel_formation.cli.bench.graph import sweep_scenarios
    except ImportError:                       # older revisions: one module
        from vessel_formation.cli.bench import sweep_scenarios
    from vessel_formation.scenario import load_scenario
    with tempfile.TemporaryDirectory() as tmp:
        (_, _, path), = sweep_scenarios([3], topology='ring', shape='wedge',
                                        duration_s=duration, rate_hz=100.0, seed=1,
                                        where=Path(tmp))
        scenario = load_scenario(path)
    if kind == 'core':
        out = timed_run(scenario)
    else:                                     # the whole in-process run, no step timers
        t0 = time.process_time()
        simulation.run_scenario(scenario)
        cpu = time.process_time() - t0
        out = {'total': 1e6 * cpu / ((scenario.n_steps + 1) * len(scenario.vessels))}
else:
    from vessel_formation.scenario import scenario_from_config
    from vessel_formation.validate import read_yaml_file
    f = config / sys.argv[4]
    cfg = read_yaml_file(f, what='scenario')
    cfg['scenario']['duration_s'] = duration
    if kind.startswith('calm'):
        cfg = {k: v for k, v in cfg.items() if k not in ('environment', 'actuators')}
    scenario = scenario_from_config(cfg, source=str(f))
    if kind.endswith('_run'):                 # the whole in-process run, no step timers
        t0 = time.process_time()
        simulation.run_scenario(scenario)
        cpu = time.process_time() - t0
        out = {'total': 1e6 * cpu / ((scenario.n_steps + 1) * len(scenario.vessels))}
    else:
        out = timed_run(scenario)
print(json.dumps(out))
'''


def unpack(rev: str, where: Path) -> Path:
    """The revision's package and config in ``where``; ``WORKTREE``: this checkout as is."""
    if rev == 'WORKTREE':
        return ROOT
    archive = subprocess.run(['git', '-C', str(ROOT), 'archive', rev, 'vessel_formation',
                              'config'], check=True, capture_output=True).stdout
    subprocess.run(['tar', '-x', '-C', str(where)], input=archive, check=True)
    return where


def measure(root: Path, kind: str, duration: float,
            sea_scenario: str = 'sea_state_moderate.yaml') -> dict[str, float]:
    env = dict(os.environ, PYTHONPATH=f'{root}{os.pathsep}{os.environ.get("PYTHONPATH", "")}')
    proc = subprocess.run([sys.executable, '-c', CHILD, kind, str(duration),
                           str(root / 'config'), sea_scenario], env=env, cwd=tempfile.gettempdir(),
                          capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        raise RuntimeError(f'{kind} at {root} failed:\n{proc.stderr[-2000:]}')
    return json.loads(proc.stdout.strip().splitlines()[-1])


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    p.add_argument('revs', nargs='+', help='git revisions (WORKTREE: the uncommitted tree)')
    p.add_argument('--repeat', type=int, default=5)
    p.add_argument('--duration', type=float, default=10.0, help='simulated time [s]')
    p.add_argument('--kinds', default='core,calm,sea')
    p.add_argument('--sea-scenario', default='sea_state_moderate.yaml',
                   help='scenario of config/ for the calm/sea pair')
    p.add_argument('--json', action='store_true')
    args = p.parse_args()
    kinds = args.kinds.split(',')
    known = {'core', 'simulate', 'calm', 'sea', 'calm_run', 'sea_run'}
    if args.repeat < 1 or not set(kinds) <= known:
        p.error(f'--repeat must be >= 1 and --kinds a list of {", ".join(sorted(known))}')
    tmp = Path(tempfile.mkdtemp(prefix='core_ab.'))
    try:
        roots = {}
        for i, rev in enumerate(args.revs):
            (tmp / str(i)).mkdir()
            roots[rev] = unpack(rev, tmp / str(i))
        runs: dict[str, dict[str, list[dict[str, float]]]] = {
            rev: {k: [] for k in kinds} for rev in args.revs}
        for rep in range(args.repeat):
            print(f'repetition {rep + 1}/{args.repeat}', file=sys.stderr, flush=True)
            for kind in kinds:
                for rev, root in roots.items():
                    runs[rev][kind].append(measure(root, kind, args.duration, args.sea_scenario))
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    med: dict[str, dict[str, dict[str, float]]] = {
        rev: {k: {role: statistics.median(r[role] for r in rs) for role in rs[0]}
              for k, rs in per.items()} for rev, per in runs.items()}
    load = Path('/proc/loadavg').read_text().split()[:3] if Path('/proc/loadavg').exists() \
        else []
    result: dict[str, Any] = {'repeat': args.repeat, 'duration_s': args.duration,
                              'load_average_after': load, 'median_us': med, 'runs': runs}
    if args.json:
        print(json.dumps(result))
        return 0
    first = args.revs[0]
    for kind in kinds:
        for rev in args.revs:
            m = med[rev][kind]
            roles = ' '.join(f'{role}={x:.1f}' for role, x in m.items()
                             if role not in ('total', 'total_raw', 'clock_us'))
            raw = ''
            if 'total_raw' in m:
                x = m['total_raw'] / med[first][kind]['total_raw']
                raw = f' (raw {m["total_raw"]:.1f}, x{x:.2f}; clock {m["clock_us"]:.2f} us a step)'
            print(f'{kind:5s} {rev:>12s}  total {m["total"]:7.1f} us '
                  f'(x{m["total"] / med[first][kind]["total"]:.2f} of {first}){raw}  {roles}')
    for calm, sea in (('calm', 'sea'), ('calm_run', 'sea_run')):
        if calm in kinds and sea in kinds:
            for rev in args.revs:
                print(f'{sea} / {calm} {rev}: '
                      f'{med[rev][sea]["total"] / med[rev][calm]["total"]:.3f}')
    print(f'load average after: {" ".join(load)}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
