"""The benchmark's printed table and its ratios (every ratio of two numbers of one run)."""
from __future__ import annotations

import statistics
from collections.abc import Sequence
from typing import Any

from vessel_formation.cli.bench.graph import MODE_FAMILY, PROCESS_PER, VARIANT


def ratios(result: dict[str, Any], sweep: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """The suite's ratios, each of two numbers measured in this run (None where one is
    missing): the paper graph's steps/s over the lean DDS round-trip rate; one process per
    vessel over one per node at N = 3 (steps/s); per N, the best multi-process mode's
    steps/s over the in-process core's."""
    def rate(n: int, mode: str) -> float | None:
        return next((r['steps_per_s'] for r in sweep
                     if r['n'] == n and r['mode'] == mode and r.get('steps_per_s')), None)

    paper = next((r['steps_per_s'] for r in result.get('node_graph', [])
                  if r.get('scenario') == 'paper'), None)
    rt = result.get('dds_round_trips_per_s')
    pv, pn = rate(3, 'multi_process_per_vessel'), rate(3, 'multi_process')
    graph_vs_core, beside = {}, {}
    for n in sorted({r['n'] for r in sweep}):
        core = rate(n, 'in_process')
        rows = [r for r in sweep if r['n'] == n and r['mode'] in PROCESS_PER
                and r.get('steps_per_s')]
        best = max(rows, key=lambda r: r['steps_per_s'], default=None)
        graph_vs_core[str(n)] = best['steps_per_s'] / core if best and core else None
        beside[str(n)] = best.get('vs_core_beside') if best else None
    return {'paper_graph_vs_lean_round_trip': paper / rt if paper and rt else None,
            'per_vessel_vs_per_node_n3': pv / pn if pv and pn else None,
            'graph_vs_core': graph_vs_core,
            'graph_vs_core_beside': beside,
            'graph_vs_transport_estimate': transport_estimates(result, result.get(
                'node_graph', []))}


def transport_estimates(result: dict[str, Any], rows: Sequence[dict[str, Any]]
                        ) -> dict[str, dict[str, float]]:
    """Per multi-process row (``paper`` or ``<mode>_n<N>``): the steps/s the DDS transport
    alone would allow, cores / (DDS deliveries per step x the bare lean pair's CPU per
    delivery), and the row's steps/s over it. An estimate, not a bound: the pair wakes up
    once per message, a busy graph's readers may take several per wake-up; but it is what
    one delivery costs here with nothing else to do (docs/performance.md)."""
    pair = (result.get('pair_cpu_us_per_delivery') or {}).get('lean')
    cores = (result.get('machine') or {}).get('cpus')
    out: dict[str, dict[str, float]] = {}
    if not pair or not cores:
        return out
    for r in rows:
        dds = r.get('dds_deliveries_per_step')
        if not dds or not r.get('steps_per_s'):
            continue
        name = 'paper' if r.get('scenario') == 'paper' else f"{r['mode']}_n{r['n']}"
        limit = cores * 1e6 / (dds * pair)
        out[name] = {'dds_deliveries_per_step': dds, 'transport_steps_per_s': limit,
                     'transport_real_time_factor': (limit * r['real_time_factor']
                                                    / r['steps_per_s']
                                                    if r.get('real_time_factor') else None),
                     'ratio': r['steps_per_s'] / limit}
    return out


def startup_table(sweep: Sequence[dict[str, Any]]) -> dict[str, dict[str, float | None]]:
    """Start-up time [s] (script launch to first recorded message) per variant and N."""
    out: dict[str, dict[str, float | None]] = {}
    for r in sweep:
        if MODE_FAMILY.get(r['mode']) == 'multi_process':
            out.setdefault(VARIANT[r['mode']], {})[str(r['n'])] = r.get('startup_s')
    return out


def table(result: dict[str, Any], rows: dict[str, list[float]]) -> str:
    med = {k: statistics.median(v) for k, v in rows.items()}
    lines = [f"{'quantity':<60}{'median':>10}   runs"]

    def row(label: str, key: str, fmt: str) -> None:
        if key in med:
            lines.append(f'{label:<60}{format(med[key], fmt):>10}   '
                         + ', '.join(format(x, fmt) for x in rows[key]))

    row('DDS round trips/s, 2 processes, lean loop + raw', 'lean_round_trips_per_s', '.0f')
    row('DDS round trips/s, 2 processes, stock rclpy', 'stock_round_trips_per_s', '.0f')
    row('bare pub/sub pair, 1 kHz: CPU us/delivery, lean', 'lean_cpu_us_per_delivery', '.1f')
    row('bare pub/sub pair, 1 kHz: CPU us/delivery, stock', 'stock_cpu_us_per_delivery',
        '.1f')
    row('paper scenario, node graph: simulated steps / wall s', 'graph_steps_per_s', '.0f')
    row('paper scenario, node graph: real-time factor', 'graph_real_time_factor', '.2f')
    if 'paper' in result:
        lines.append(f"{'paper scenario, node graph: deliveries per step':<60}"
                     f"{result['paper']['deliveries_per_step']:>10d}")
    row('paper scenario, node graph: CPU us per delivery', 'graph_cpu_us_per_delivery', '.1f')
    row('paper scenario, node graph: wall s incl. start-up', 'graph_wall_total_s', '.1f')
    sweep = [r for r in result['node_graph'] if r.get('scenario') != 'paper']
    if sweep:
        lines += ['', f"N-vessel sweep ({result['sweep']['topology']} graph, "
                  f"{result['sweep']['shape']}, {result['sweep']['rate_hz']:g} Hz, "
                  f"{result['sweep']['duration_s']:g} s simulated, lock-step)",
                  f"{'N':>3} {'edges':>5}  {'mode':<25}{'steps/s':>9}{'x real':>8}"
                  f"{'us/step':>10}{'us/(N+E)':>10}{'deliv':>7}{'peak MB/node':>14}"]
        mode_of = {v: k for k, v in VARIANT.items()}   # JSON rows: mode family + variant
        for r in sweep:
            mode = mode_of.get(r.get('variant', ''), r['mode'])
            if r.get('steps_per_s') is None:
                why = r['error'].splitlines() or ['']
                lines.append(f"{r['n']:>3} {r['edges']:>5}  {mode:<25}   failed: {why[0]}")
                lines += [f'{"":>12}{line.strip()}' for line in why[1:3]]
                continue
            mem = (r['memory']['node_max_mb'] if 'memory' in r
                   else r.get('peak_rss_mb_per_node'))
            lines.append(f"{r['n']:>3} {r['edges']:>5}  {mode:<25}"
                         f"{r['steps_per_s']:>9.0f}{r['real_time_factor']:>8.2f}"
                         f"{r['us_per_step']:>10.0f}{r['us_per_step_per_n_plus_edges']:>10.1f}"
                         f"{r.get('deliveries_per_step', '-'):>7}"
                         f"{'-' if mem is None else format(mem, '.0f'):>14}")
        for s in result['scaling'].values():
            lines.append(s['statement'])
        core = result.get('core_step_us_per_vessel')
        if core:
            lines += ['', f"core step cost per vessel, N = {core['n']} (in process, us): "
                      + ', '.join(f'{k} {v:.1f}' for k, v in core['us'].items())]
        target = result.get('target_n12_multi_process')
        if target:
            rtf = ', '.join(f'{mode} {x:.2f}x' for mode, x in target['real_time_factor'].items())
            lines.append(f"target N = 12 multi-process >= 2x real time: {rtf}: "
                         f"{'met' if target['met'] else 'NOT met'}")
    rat = result.get('ratios')
    if rat:
        def fmt(x: float | None) -> str:
            return '-' if x is None else f'{x:.3f}'
        lines += ['', 'ratios (same run): paper graph / lean round trips '
                  f"{fmt(rat['paper_graph_vs_lean_round_trip'])}; per vessel / per node at "
                  f"N = 3 {fmt(rat['per_vessel_vs_per_node_n3'])}; best graph / core: "
                  + ', '.join(f'N = {n} {fmt(x)}' for n, x in rat['graph_vs_core'].items())]
        beside = rat.get('graph_vs_core_beside') or {}
        if any(beside.values()):
            lines.append('best graph / core, each graph run over the core run right after '
                         'it (median): ' + ', '.join(f'N = {n} {fmt(x)}'
                                                     for n, x in beside.items()))
        est = rat.get('graph_vs_transport_estimate') or {}
        if est:
            parts = [f"{k} {v['transport_steps_per_s']:.0f} "
                     f"({v['dds_deliveries_per_step']} DDS deliveries) {v['ratio']:.2f}"
                     for k, v in est.items()]
            lines.append('transport estimate (cores / (DDS deliveries per step x bare-pair CPU '
                         'per delivery)), steps/s, and the graph over it: ' + '; '.join(parts))
    for variant, by_n in (result.get('startup_s') or {}).items():
        lines.append(f'start-up [s], {variant}: ' + ', '.join(
            f"N = {n} {'-' if x is None else format(x, '.1f')}" for n, x in by_n.items()))
    mem = result.get('peak_memory_per_node_mb')
    if mem:
        lines += ['', 'peak memory per node process (VmHWM, MB, max over the multi-process '
                  'runs): ' + ', '.join(f'{k} {v:.0f}' for k, v in mem.items())]
    re_ = result.get('reestimate')
    if re_:
        lines += ['', f"offline re-estimation, {re_['bag_s']:g} s bag x {re_['vessels']} "
                  f"vessels, tsmo: observer pass {re_['estimate_x_real_time']:.0f}x real time "
                  f"({re_['estimate_messages_per_s']:.0f} msgs/s); whole reestimate command "
                  f"{re_['command_x_real_time']:.0f}x ({re_['command_messages_per_s']:.0f} "
                  'msgs/s)']
    return '\n'.join(lines)
