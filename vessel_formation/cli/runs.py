"""Running scenario variants to bags: through the node graph or in this process.

Shared by ``paper_table`` and ``study``. A *variant* is a validated :class:`Scenario` (the
paper scenario with overrides) and the bag it is recorded to.

* ``graph``: the variant's YAML (``Scenario.to_yaml()``, checked to load back to the same
  scenario) is written beside the bag as ``<bag>.scenario.yaml`` and run by
  ``scripts/run_formation.sh`` (one ``ros2 run`` process per node, lock-step, recorder on).
  Each concurrent run gets a ROS domain of its own (``domain_base + slot``); discovery stays on
  this machine (``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``).
* ``inprocess``: :func:`vessel_formation.simulation.run_scenario` and
  :func:`vessel_formation.bag.write_run_bag` (the same numbers, bit for bit; no DDS).

Either way the metrics are read back from the bag (:func:`vessel_formation.analysis.run_report`).
"""
from __future__ import annotations

import contextlib
import multiprocessing
import os
import queue
import signal
import subprocess
import threading
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import Executor, ProcessPoolExecutor, ThreadPoolExecutor
from enum import Enum
from pathlib import Path
from typing import Any

from vessel_formation.errors import ConfigError, VesselFormationError
from vessel_formation.scenario import Scenario, scenario_from_yaml
from vessel_formation.studies import Variant

__all__ = ['Runner', 'RunError', 'Variant', 'run_graph', 'run_inprocess', 'run_variants',
           'variant_yaml']

#: the checkout, when running from one (env.sh exports it)
ROOT = Path(os.environ.get('VESSEL_FORMATION_ROOT') or Path(__file__).resolve().parents[2])


def package_file(*parts: str) -> Path:
    """A file the package installs under ``share/vessel_formation/`` (found through the ament
    index), else the source tree's copy (a checkout without a build)."""
    try:
        from ament_index_python.packages import get_package_share_directory
        installed = Path(get_package_share_directory('vessel_formation'), *parts)
        if installed.is_file():
            return installed
    except Exception:  # noqa: BLE001 - no ament index entry: running from the source tree
        pass
    return ROOT.joinpath(*parts)


def default_scenario() -> Path:
    """The installed paper scenario (falls back to the source tree's config/)."""
    return package_file('config', 'paper_formation.yaml')


#: the node-graph launcher every graph run goes through
RUN_FORMATION = package_file('scripts', 'run_formation.sh')
#: first ROS domain of the graph runner's concurrent runs (this project's block: 60-69)
DEFAULT_DOMAIN_BASE = 60
#: concurrent graph runs: measured on the 2-core machine, 2 concurrent runs of the paper
#: scenario took as long as 2 in a row (33.2 s vs 2 x 16.9 s for 30 s runs), so 1
DEFAULT_GRAPH_JOBS = 1
DEFAULT_INPROCESS_JOBS = 2
#: wall-clock limit of one graph run [s] (a 20 s, 1000 Hz run takes about 70 s)
GRAPH_RUN_TIMEOUT_S = 1800.0


class Runner(str, Enum):
    """Where a variant runs: the node graph (recorded by the recorder node) or in-process."""

    GRAPH = 'graph'
    INPROCESS = 'inprocess'


RUNNER_NAMES: tuple[str, ...] = tuple(r.value for r in Runner)


class RunError(VesselFormationError):
    """A variant run failed (the node graph exited non-zero, or timed out)."""


def default_jobs(runner: Runner) -> int:
    """Concurrent runs when ``--jobs`` is not given (see DEFAULT_GRAPH_JOBS)."""
    return DEFAULT_GRAPH_JOBS if runner is Runner.GRAPH else DEFAULT_INPROCESS_JOBS


def variant_yaml(scenario: Scenario, where: str) -> str:
    """``scenario.to_yaml()``, checked to load back to the very same scenario."""
    text = scenario.to_yaml()
    again = scenario_from_yaml(text, source=where)
    if again.to_config() != scenario.to_config():
        raise ConfigError('(variant)', 'the variant scenario does not load back identically '
                          'from its YAML', source=where)
    return text


def graph_env(domain: int, field: str = '--domain-base') -> dict[str, str]:
    """The environment of one graph run: its own ROS domain, discovery on this machine
    (``field`` names the option the domain came from in the error)."""
    if not 0 <= domain <= 232:
        raise ConfigError(field, 'ROS domain ids must lie in 0..232', value=domain)
    return dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')


def run_graph(scenario: Scenario, bag: Path, *, domain: int, force: bool,
              timeout_s: float = GRAPH_RUN_TIMEOUT_S) -> Path:
    """Record ``scenario`` through ``scripts/run_formation.sh``; returns the bag path.

    The variant file ``<bag>.scenario.yaml`` stays beside the bag (it is what was run).
    """
    bag = Path(bag)
    if bag.exists() and not force:
        raise RunError(f'{bag}: exists already (use --force to replace it)')
    bag.parent.mkdir(parents=True, exist_ok=True)
    spec = bag.with_name(bag.name + '.scenario.yaml')
    spec.write_text(variant_yaml(scenario, str(spec)), encoding='utf-8')
    cmd = ['bash', str(RUN_FORMATION), str(spec), '--out', str(bag),
           '--force']
    proc = subprocess.Popen(cmd, env=graph_env(domain), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    with _LIVE_LOCK:
        _LIVE.add(proc)
    try:
        _, stderr = proc.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired as err:
        _stop(proc)
        raise RunError(f'{spec}: run_formation.sh did not finish within {timeout_s:g} s') \
            from err
    except BaseException:
        _stop(proc)          # interrupted: run_formation.sh stops its nodes on SIGTERM
        raise
    finally:
        with _LIVE_LOCK:
            _LIVE.discard(proc)
    if proc.returncode != 0:
        tail = '\n'.join(stderr.strip().splitlines()[-15:])
        raise RunError(f'{spec}: run_formation.sh exited {proc.returncode} '
                       f'(ROS_DOMAIN_ID={domain}):\n{tail}')
    return bag


_LIVE: set[subprocess.Popen[str]] = set()     # graph runs in flight (stopped on interrupt)
_LIVE_LOCK = threading.Lock()


def _stop(proc: subprocess.Popen[str], grace_s: float = 30.0) -> None:
    """SIGTERM a run_formation.sh (it stops every node and closes the bag), then wait."""
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout=grace_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def stop_live_runs() -> None:
    """Stop every graph run in flight (on Ctrl-C or SIGTERM of the calling tool)."""
    with _LIVE_LOCK:
        live = list(_LIVE)
    for proc in live:
        _stop(proc)


@contextlib.contextmanager
def sigterm_as_interrupt() -> Iterator[None]:
    """While inside, SIGTERM raises KeyboardInterrupt in the main thread, so graph runs in
    flight are stopped cleanly (``run_main`` turns it into exit status 130)."""
    def handler(signum: int, frame: Any) -> None:
        raise KeyboardInterrupt

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def run_inprocess(scenario: Scenario, bag: Path, *, force: bool) -> Path:
    """Simulate ``scenario`` in this process and write its bag (same numbers as the graph)."""
    from vessel_formation.bag import write_run_bag
    from vessel_formation.simulation import run_scenario

    bag = Path(bag)
    bag.parent.mkdir(parents=True, exist_ok=True)
    tracks = run_scenario(scenario)
    return write_run_bag(bag, tracks, scenario_yaml=scenario.to_yaml(), force=force)


def _inprocess_job(task: tuple[str, str, bool]) -> dict[str, Any]:
    """Process-pool worker: (scenario YAML, bag, force) -> the bag's report."""
    from vessel_formation.analysis import run_report
    from vessel_formation.bag import read_run_bag

    text, bag, force = task
    scenario = scenario_from_yaml(text, source=bag)
    return run_report(read_run_bag(run_inprocess(scenario, Path(bag), force=force)))


def run_variants(variants: Sequence[Variant], *, runner: Runner, jobs: int | None = None,
                 domain_base: int = DEFAULT_DOMAIN_BASE, force: bool = False,
                 progress: Callable[[int, int], None] | None = None) -> list[dict[str, Any]]:
    """Run every variant and return, in order, the report read back from its bag.

    Graph runs use ``jobs`` ROS domains ``domain_base .. domain_base + jobs - 1``, one per
    concurrent run; a domain is handed to the next run only when the previous one is done.
    """
    from vessel_formation.analysis import run_report
    from vessel_formation.bag import read_run_bag

    jobs = max(1, jobs if jobs is not None else default_jobs(runner))
    bags = [str(v.bag) for v in variants]
    if len(set(bags)) != len(bags):
        raise ConfigError('(variants)', 'two variants record to the same bag', value=bags)
    if not force:
        for v in variants:
            if v.bag.exists():
                raise RunError(f'{v.bag}: exists already (use --force to replace it)')
    total = len(variants)
    done = 0
    if progress is not None:
        progress(0, total)
    reports: list[dict[str, Any]] = []
    pool: Executor
    if runner is Runner.INPROCESS:
        tasks = [(variant_yaml(v.scenario, str(v.bag)), str(v.bag), force) for v in variants]
        if jobs == 1 or len(tasks) == 1:       # no pool: cheaper, and works from any __main__
            for task in tasks:
                reports.append(_inprocess_job(task))
                done += 1
                if progress is not None:
                    progress(done, total)
            return reports
        pool = ProcessPoolExecutor(max_workers=jobs,
                                   mp_context=multiprocessing.get_context('spawn'))
        with pool:
            for rep in pool.map(_inprocess_job, tasks):
                reports.append(rep)
                done += 1
                if progress is not None:
                    progress(done, total)
        return reports
    graph_env(domain_base + jobs - 1)          # validates the whole domain block up front
    domains: queue.Queue[int] = queue.Queue()
    for slot in range(jobs):
        domains.put(domain_base + slot)

    def one(v: Variant) -> dict[str, Any]:
        domain = domains.get()
        try:
            bag = run_graph(v.scenario, v.bag, domain=domain, force=force)
        finally:
            domains.put(domain)
        return run_report(read_run_bag(bag))

    threads = ThreadPoolExecutor(max_workers=jobs)
    try:
        for rep in threads.map(one, variants):
            reports.append(rep)
            done += 1
            if progress is not None:
                progress(done, total)
    except BaseException:
        threads.shutdown(wait=False, cancel_futures=True)
        stop_live_runs()
        raise
    threads.shutdown()
    return reports
