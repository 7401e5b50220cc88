"""Figures of a recorded run (the paper's Figs. 2-9 from a bag) and its ``report.md``.

Pure matplotlib on the Agg backend; nothing here imports rclpy. Entry point:
:func:`write_bag_report` (used by ``ros2 run vessel_formation report BAG --out DIR``).

Figures written into the output directory (one set per bag):

``disturbance_<vessel>.png``
    3 x 3 grid, rows surge [N] / sway [N] / yaw [N m], columns whole run / initial response /
    steady state. Whole and initial show the true disturbance tau_d and the estimate; the
    steady-state column is drawn relative to the truth (tau_hat - tau_d, truth = 0) because
    the steady error (~1e-4 N) is invisible at the scale of the disturbance (~N).
    Without truth only the estimate is drawn, at its own scale.
``error_<vessel>.png``
    e = tau_hat - tau_d per axis: |e| on a log scale over the whole run (with the settling
    tolerance), e over the initial response, |e| on a log scale over the steady state.
    Not written when the bag has no truth.
``formation.png``
    x-y paths [m] of all vessels with the desired formation (slots from the recorded
    scenario) at a few instants, and the formation-keeping error [m] of every follower.
"""
from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use('Agg')   # before pyplot: no display needed, same output everywhere

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from vessel_formation.analysis import format_metric, scenario_config  # noqa: E402
from vessel_formation.bag import RunBag, VesselTrack
from vessel_formation.metrics import formation_errors  # noqa: E402

__all__ = ['AXES', 'FIG_SIZE_IN', 'FIG_DPI', 'Figure', 'initial_window', 'markdown_tables',
           'plot_disturbance', 'plot_error', 'plot_formation', 'write_bag_report']

#: (name, unit) of the three disturbance axes, in wrench order.
AXES = (('surge', 'N'), ('sway', 'N'), ('yaw', 'N·m'))
FIG_SIZE_IN = (14.0, 9.0)
FIG_DPI = 100           # 1400 x 900 px
N_FORMATION_SNAPSHOTS = 5
_TRUTH_STYLE = {'color': 'black', 'lw': 1.6, 'label': r'actual $\tau_d$'}
_EST_STYLE = {'color': 'tab:red', 'lw': 1.2, 'ls': '--', 'label': r'estimate $\hat{\tau}$'}
_VESSEL_COLOURS = ('tab:blue', 'tab:orange', 'tab:green', 'tab:purple', 'tab:brown',
                   'tab:pink', 'tab:olive', 'tab:cyan')


@dataclass
class Figure:
    """One written figure: file name (relative to the bag's directory) and caption."""

    name: str
    caption: str


def initial_window(t: np.ndarray) -> float:
    """End [s] of the initial-response window: 1 s after the start, or 10 % of the run if
    that is shorter."""
    span = float(t[-1] - t[0]) if t.size else 0.0
    return float(t[0]) + min(1.0, 0.1 * span) if span > 0 else float(t[0]) if t.size else 0.0


def _new_figure(nrows: int, ncols: int, **kw: Any) -> tuple[Any, Any]:
    fig, axs = plt.subplots(nrows, ncols, figsize=FIG_SIZE_IN, dpi=FIG_DPI, squeeze=False, **kw)
    return fig, axs


def _save(fig: Any, path: Path) -> None:
    fig.savefig(path, dpi=FIG_DPI)      # no bbox 'tight': keeps the size exactly 1400 x 900
    plt.close(fig)


def _seconds(stamps_ns: np.ndarray) -> np.ndarray:
    return np.asarray(stamps_ns, dtype=np.int64) / 1e9


def _observer_label(observer: str | None) -> str:
    return f'observer {observer}' if observer else 'observer unknown'


def _steady_mask(t: np.ndarray, ss_start: float) -> tuple[np.ndarray, str]:
    """Samples of the steady state; if the run ends before ss_start, its last half."""
    mask = t >= ss_start
    if mask.any():
        return mask, f't ≥ {ss_start:g} s'
    mid = t[0] + 0.5 * (t[-1] - t[0])
    return t >= mid, f'run ends before {ss_start:g} s: last half'


def _compared(track: VesselTrack) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """(t [s], tau_hat, tau_d) on the stamps both have, or None."""
    if track.tau_hat is None or track.tau_d is None:
        return None
    common, i_hat, i_d = np.intersect1d(track.stamps('disturbance_estimate'),
                                        track.stamps('disturbance_true'), return_indices=True)
    if not common.size:
        return None
    return _seconds(common), track.tau_hat[i_hat], track.tau_d[i_d]


def _zoom_y(ax: Any, *series: np.ndarray, pad: float = 0.08) -> None:
    vals = np.concatenate([np.ravel(s) for s in series if np.size(s)]) if series else None
    if vals is None or not vals.size:
        return
    lo, hi = float(np.min(vals)), float(np.max(vals))
    span = hi - lo
    if span <= 0:
        span = max(abs(hi), 1e-12)
    ax.set_ylim(lo - pad * span, hi + pad * span)


def plot_disturbance(path: Path, vessel: str, track: VesselTrack, *, observer: str | None,
                     ss_start: float) -> bool:
    """The 3 x 3 actual-vs-estimate figure of one vessel (False if it has no estimate)."""
    if track.tau_hat is None:
        return False
    t_hat = _seconds(track.stamps('disturbance_estimate'))
    has_truth = track.tau_d is not None
    t_d = _seconds(track.stamps('disturbance_true')) if has_truth else None
    comp = _compared(track)
    t_ref = t_d if t_d is not None else t_hat
    t_init = initial_window(t_ref)
    fig, axs = _new_figure(3, 3)
    for row, (axis, unit) in enumerate(AXES):
        # whole run and initial response: actual values
        for col, (lo, hi, label) in enumerate(
                ((t_ref[0], t_ref[-1], 'whole run'),
                 (t_ref[0], t_init, f'initial response (first {t_init - t_ref[0]:.2g} s)'))):
            ax = axs[row, col]
            shown = []
            if has_truth:
                m = (t_d >= lo) & (t_d <= hi)
                ax.plot(t_d[m], track.tau_d[m, row], **_TRUTH_STYLE)
                shown.append(track.tau_d[m, row])
            m = (t_hat >= lo) & (t_hat <= hi)
            ax.plot(t_hat[m], track.tau_hat[m, row], **_EST_STYLE)
            shown.append(track.tau_hat[m, row])
            ax.set_xlim(lo, hi)
            _zoom_y(ax, *shown)
            ax.set_title(f'{axis}: {label}', fontsize=10)
            ax.set_ylabel(f'{axis} disturbance [{unit}]')
        # steady state: relative to the truth (error scale), or the estimate alone
        ax = axs[row, 2]
        if comp is not None:
            t_c, hat_c, d_c = comp
            mask, what = _steady_mask(t_c, ss_start)
            e = hat_c[mask, row] - d_c[mask, row]
            ax.axhline(0.0, **_TRUTH_STYLE)
            ax.plot(t_c[mask], e, color='tab:red', lw=1.0, label=r'$\hat{\tau} - \tau_d$')
            ax.set_xlim(t_c[mask][0], t_c[mask][-1])
            _zoom_y(ax, e, np.zeros(1))
            ax.set_ylabel(rf'$\hat{{\tau}} - \tau_d$, {axis} [{unit}]')
            ax.set_title(f'{axis}: steady state ({what}), relative to actual', fontsize=10)
        else:
            mask, what = _steady_mask(t_hat, ss_start)
            ax.plot(t_hat[mask], track.tau_hat[mask, row], **_EST_STYLE)
            ax.set_xlim(t_hat[mask][0], t_hat[mask][-1])
            _zoom_y(ax, track.tau_hat[mask, row])
            ax.set_ylabel(f'{axis} disturbance [{unit}]')
            ax.set_title(f'{axis}: steady state ({what})', fontsize=10)
        ax.ticklabel_format(axis='y', style='sci', scilimits=(-3, 3), useMathText=True)
    for ax in axs[-1]:
        ax.set_xlabel('time t [s]')
    for ax in axs.flat:
        ax.grid(True, alpha=0.3)
    axs[0, 0].legend(loc='best', fontsize=9)
    axs[0, 2].legend(loc='best', fontsize=9)
    what = ('actual vs estimated disturbance' if has_truth
            else 'estimated disturbance (no truth in the bag)')
    fig.suptitle(f'{vessel} ({_observer_label(observer)}): {what}', fontsize=13)
    fig.tight_layout(rect=(0, 0, 1, 0.96))
    _save(fig, path)
    return True


def plot_error(path: Path, vessel: str, track: VesselTrack, *, observer: str | None,
               ss_start: float, tol: float) -> bool:
    """The 3 x 3 estimation-error figure of one vessel (False without truth or estimate)."""
    comp = _compared(track)
    if comp is None:
        return False
    t, hat, d = comp
    e = hat - d
    t_init = initial_window(t)
    init = t <= t_init
    mask, what = _steady_mask(t, ss_start)
    floor = 1e-12      # |e| = 0 cannot be drawn on a log axis
    fig, axs = _new_figure(3, 3)
    for row, (axis, unit) in enumerate(AXES):
        ax = axs[row, 0]
        ax.semilogy(t, np.maximum(np.abs(e[:, row]), floor), color='tab:red', lw=1.0,
                    label='|e|')
        ax.axhline(tol, color='tab:gray', ls=':', lw=1.2, label=f'tolerance {tol:g} N')
        if t[0] < ss_start < t[-1]:
            ax.axvline(ss_start, color='tab:green', ls='--', lw=1.0,
                       label=f'steady state from {ss_start:g} s')
        ax.set_xlim(t[0], t[-1])
        ax.set_ylabel(f'|e| {axis} [{unit}] (log)')
        ax.set_title(f'{axis}: whole run, |e| log scale', fontsize=10)

        ax = axs[row, 1]
        ax.semilogy(t[init], np.maximum(np.abs(e[init, row]), floor), color='tab:red', lw=1.0,
                    marker='.', ms=3)
        ax.axhline(tol, color='tab:gray', ls=':', lw=1.2)
        ax.set_xlim(t[0], t_init)
        ax.set_ylabel(f'|e| {axis} [{unit}] (log)')
        ax.set_title(f'{axis}: initial response (first {t_init - t[0]:.2g} s), |e| log scale',
                     fontsize=10)

        ax = axs[row, 2]
        ax.semilogy(t[mask], np.maximum(np.abs(e[mask, row]), floor), color='tab:red', lw=1.0)
        ax.axhline(tol, color='tab:gray', ls=':', lw=1.2)
        ax.set_xlim(t[mask][0], t[mask][-1])
        ax.set_ylabel(f'|e| {axis} [{unit}] (log)')
        ax.set_title(f'{axis}: steady state ({what}), |e| log scale', fontsize=10)
    for ax in axs[-1]:
        ax.set_xlabel('time t [s]')
    for ax in axs.flat:
        ax.grid(True, which='major', alpha=0.3)
    axs[0, 0].legend(loc='upper right', fontsize=8)
    fig.suptitle(f'{vessel} ({_observer_label(observer)}): estimation error '
                 f'e = estimate − actual', fontsize=13)
    fig.tight_layout(rect=(0, 0, 1, 0.96))
    _save(fig, path)
    return True


def _formation_setup(run: RunBag) -> tuple[str | None, dict[str, np.ndarray]]:
    cfg = scenario_config(run) or {}
    leader = (cfg.get('graph') or {}).get('leader')
    vessels_cfg = cfg.get('vessels') or {}
    offsets = {}
    for v in run.tracks:
        off = (vessels_cfg.get(v) or {}).get('offset_m')
        if off is not None:
            offsets[v] = np.asarray(off, dtype=float)[:2]
    if leader not in run.tracks or set(offsets) != set(run.tracks):
        return None, offsets
    return leader, offsets


def _on_leader_time(run: RunBag, leader: str) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Leader stamps [s] and every vessel's x, y, psi on them (interpolated if needed)."""
    t = _seconds(run.tracks[leader].stamp_ns)
    eta = {}
    for v, tr in run.tracks.items():
        if np.array_equal(tr.stamp_ns, run.tracks[leader].stamp_ns):
            eta[v] = tr.eta
        else:
            tv = _seconds(tr.stamp_ns)
            eta[v] = np.column_stack([np.interp(t, tv, tr.eta[:, k]) for k in range(3)])
    return t, eta


def plot_formation(path: Path, run: RunBag, *, ss_start: float) -> str:
    """x-y paths with the desired formation, and the formation error; returns a caption
    fragment saying what could be drawn."""
    tracks = {v: tr for v, tr in run.tracks.items() if tr.eta is not None}
    leader, offsets = _formation_setup(run)
    has_formation = leader is not None and leader in tracks and len(tracks) > 1
    fig, axs = _new_figure(1, 2, gridspec_kw={'width_ratios': [1.0, 1.15]})
    ax = axs[0, 0]
    colours = {v: _VESSEL_COLOURS[i % len(_VESSEL_COLOURS)] for i, v in enumerate(tracks)}
    for v, tr in tracks.items():
        ax.plot(tr.eta[:, 0], tr.eta[:, 1], color=colours[v], lw=1.5,
                label=v + (' (leader)' if v == leader else ''))
        ax.plot(tr.eta[0, 0], tr.eta[0, 1], marker='o', color=colours[v], ms=6)
        ax.plot(tr.eta[-1, 0], tr.eta[-1, 1], marker='s', color=colours[v], ms=6)
    note = ''
    if has_formation:
        t, eta = _on_leader_time(run, leader)
        idx = np.unique(np.linspace(0, t.size - 1, N_FORMATION_SNAPSHOTS).round().astype(int))
        base = eta[leader][:, :2] - offsets[leader]
        order = list(tracks)
        cmap = plt.get_cmap('viridis')
        for k, i in enumerate(idx):
            colour = cmap(0.85 * k / max(len(idx) - 1, 1))
            slots = np.array([base[i] + offsets[v] for v in order])
            closed = np.vstack([slots, slots[:1]])
            ax.plot(closed[:, 0], closed[:, 1], color=colour, ls='--', lw=1.0,
                    label=f'desired formation at t = {t[i]:.3g} s')
            ax.scatter(slots[:, 0], slots[:, 1], marker='x', color=colour, s=40, zorder=3)
    else:
        note = ' (no leader/offsets in the recorded scenario: desired formation not drawn)'
    ax.plot([], [], marker='o', ls='none', color='gray', label='vessel start')
    ax.plot([], [], marker='s', ls='none', color='gray', label='vessel end')
    if has_formation:
        ax.plot([], [], marker='x', ls='none', color='gray', label='slot (desired position)')
    ax.set_aspect('equal', adjustable='datalim')
    ax.set_xlabel('x (east) [m]')
    ax.set_ylabel('y (north) [m]')
    ax.set_title('x–y paths, world frame' + (f', desired formation at '
                                              f'{len(idx)} instants' if has_formation else ''),
                 fontsize=11)
    ax.legend(loc='best', fontsize=8)
    ax.grid(True, alpha=0.3)

    ax = axs[0, 1]
    if has_formation:
        errs = formation_errors(eta, offsets, leader)
        for v, e in errs.items():
            ax.plot(t, e, color=colours[v], lw=1.4, label=v)
        if t[0] < ss_start < t[-1]:
            ax.axvline(ss_start, color='tab:green', ls='--', lw=1.0,
                       label=f'steady state from {ss_start:g} s')
        ax.set_xlim(t[0], t[-1])
        ax.set_ylim(bottom=0.0)
        ax.legend(loc='best', fontsize=9)
        ax.set_title(f'formation-keeping error of each follower (slot relative to {leader})',
                     fontsize=11)
    else:
        ax.text(0.5, 0.5, 'no formation in the recorded scenario', ha='center', va='center',
                transform=ax.transAxes)
        ax.set_title('formation-keeping error', fontsize=11)
    ax.set_xlabel('time t [s]')
    ax.set_ylabel(r'formation error $\|(p_i - \delta_i) - (p_L - \delta_L)\|$ [m]')
    ax.grid(True, alpha=0.3)
    fig.suptitle('Formation: paths and formation-keeping error', fontsize=13)
    fig.tight_layout(rect=(0, 0, 1, 0.95))
    _save(fig, path)
    return note


def markdown_tables(report: Mapping[str, Any]) -> str:
    """The metrics of :func:`run_report` as Markdown tables (the columns ``report`` prints)."""
    lines = [f"Settling tolerance {report['tol_n']:g} N, steady state from "
             f"{report['ss_start_s']:g} s.", '',
             '| vessel | observer | rate Hz | t_s s | t_s_paper s | rms_all N | rms_ss N '
             '| max_ss N |',
             '|---|---|---:|---:|---:|---:|---:|---:|']
    for name, v in report['vessels'].items():
        lines.append(f"| {name} | {v['observer']} | {v['rate_hz'] or 0:.1f} | "
                     + ' | '.join(format_metric(v[k], 's' if k.startswith('t_s') else 'e')
                                  for k in ('t_s', 't_s_paper', 'rms_all', 'rms_ss', 'max_ss'))
                     + ' |')
    form = report.get('formation')
    if form:
        lines += ['', f"Formation (leader {form['leader']}): slot error per follower, steady "
                      f"state.", '',
                  '| follower | rms m | max m | final m |', '|---|---:|---:|---:|']
        for name, f in form['vessels'].items():
            rms_m = '-' if f['rms_ss_m'] is None else f"{f['rms_ss_m']:.4f}"
            max_m = '-' if f['max_ss_m'] is None else f"{f['max_ss_m']:.4f}"
            lines.append(f"| {name} | {rms_m} | {max_m} | {f['final_m']:.4f} |")
    return '\n'.join(lines)


def write_bag_report(run: RunBag, report: Mapping[str, Any],
                     out_dir: str | os.PathLike[str]) -> Path:
    """Write every figure of ``run`` and ``report.md`` into ``out_dir``; returns report.md."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    ss_start = float(report['ss_start_s'])
    tol = float(report['tol_n'])
    figures: list[Figure] = []
    missing_truth: list[str] = []
    for v, track in run.tracks.items():
        observer = report['vessels'].get(v, {}).get('observer')
        name = f'disturbance_{v}.png'
        if plot_disturbance(out / name, v, track, observer=observer, ss_start=ss_start):
            if track.tau_d is not None:
                cap = ('actual vs estimated disturbance per axis — whole run, initial '
                       'response, steady state relative to actual (error scale).')
            else:
                cap = ('estimated disturbance per axis (no truth in the bag) — whole run, '
                       'initial response, steady state.')
            figures.append(Figure(name, f'{v} ({_observer_label(observer)}): {cap}'))
        name = f'error_{v}.png'
        if plot_error(out / name, v, track, observer=observer, ss_start=ss_start, tol=tol):
            figures.append(Figure(name, f'{v} ({_observer_label(observer)}): estimation '
                                        f'error e = estimate − actual per axis (|e| log scale '
                                        f'over the whole run and the steady state).'))
        elif track.tau_d is None or track.tau_hat is None:
            missing_truth.append(v)
    note = plot_formation(out / 'formation.png', run, ss_start=ss_start)
    figures.append(Figure('formation.png', 'x–y paths of all vessels with the desired '
                                           'formation at a few instants, and the formation-'
                                           f'keeping error of each follower{note} (the '
                                           f'error is in the right panel: at the paths\' '
                                           f'scale it is too small to see).'))
    md = [f'# Report: {Path(report["bag"]).name}', '', f'Bag: `{report["bag"]}`', '',
          '## Metrics', '', markdown_tables(report), '']
    if missing_truth:
        md += [f'No true disturbance or no estimate in the bag for {", ".join(missing_truth)}:'
               ' the truth and estimation-error panels are skipped for '
               f'{"it" if len(missing_truth) == 1 else "them"}.', '']
    md += ['## Figures', '']
    for fig in figures:
        md += [f'![{Path(fig.name).stem}]({fig.name})', '', f'*{fig.caption}*', '']
    path = out / 'report.md'
    path.write_text('\n'.join(md), encoding='utf-8')
    return path
