"""Figures and an HTML page for the closed-loop teleoperation benchmark."""

from __future__ import annotations

import html
import math
from pathlib import Path

import numpy as np

from tissue_sim_ros.core.io.plots import _pyplot, save_png


__all__ = ['write_teleop_report', 'sweep_png']

LABELS = {
    'direct': 'delayed direct',
    'direct_passive': 'direct + passivity',
    'predictor': 'predictor',
    'predictor_passive': 'predictor + passivity',
    'predictor_two_port': 'predictor + two-port passivity',
    'direct_two_port': 'direct + two-port passivity',
    'predictor_recursive': 'recursive (RLS) predictor',
}


def _fig_forces(path: Path, result: dict) -> Path:
    """Felt vs true force, whole run and a zoom on the first contact, per scheme."""
    plt = _pyplot()
    names = list(result['series'])
    fig, axes = plt.subplots(
        len(names),
        2,
        figsize=(12.0, 2.3 * len(names)),
        dpi=90,
        squeeze=False,
        gridspec_kw={'width_ratios': [2.2, 1.0]},
    )
    for row, s in enumerate(names):
        ser = result['series'][s]
        t = ser['time_s']
        t_c = result['schemes'][s]['first_contact_s']
        zoom = (t >= (t_c - 0.2 if math.isfinite(t_c) else 0.0)) & (
            t <= (t_c if math.isfinite(t_c) else 0.0) + 2.0 * result['delay_ms'] / 1e3 + 2.0
        )
        for ax, m in ((axes[row][0], slice(None)), (axes[row][1], zoom)):
            ax.plot(
                t[m],
                ser['true_N'][m],
                lw=1.2,
                color='0.3',
                label="true force at the operator's pose",
            )
            ax.plot(t[m], ser['felt_N'][m], lw=1.0, color='C0', label='felt (displayed)')
            if s.startswith('predictor'):
                ax.fill_between(
                    t[m],
                    0,
                    ser['mode'][m] * max(ser['true_N'].max(), 1e-9),
                    color='C2',
                    alpha=0.08,
                    lw=0,
                    label='model in use',
                )
            ax.set_ylabel('force [N]')
            ax.grid(True, alpha=0.3)
        m = result['schemes'][s]
        axes[row][0].set_title(
            f'{LABELS.get(s, s)}: RMS error {m["rms_N"] * 1e3:.1f} mN, peak'
            f' {m["peak_N"] * 1e3:.0f} mN',
            fontsize=9,
        )
        axes[row][1].set_title('first contact (zoom)', fontsize=9)
        if row == 0:
            axes[row][0].legend(fontsize=7, loc='upper right')
    for ax in axes[-1]:
        ax.set_xlabel('time [s]')
    fig.suptitle(
        f'{result["delay_ms"]:g} ms one way, jitter {result["jitter_ms"]:g} ms, loss '
        f'{100 * result["loss"]:g} %',
        fontsize=10,
    )
    return save_png(fig, path)


def _fig_energy(path: Path, result: dict) -> Path:
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7.5, 3.6), dpi=100)
    for s, ser in result['series'].items():
        ax.plot(ser['time_s'], ser['energy_J'] * 1e3, lw=1.2, label=LABELS.get(s, s))
    ax.axhline(0, color='k', lw=0.6)
    ax.set_xlabel('time [s]')
    ax.set_ylabel('observed energy [mJ]')
    ax.set_title('Energy the operator put into the remote side (< 0: the channel is active)')
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    return save_png(fig, path)


def sweep_png(path: str | Path, results: list[dict]) -> Path:
    """RMS force error vs one-way delay, one line per scheme."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7.0, 4.0), dpi=100)
    delays = [r['delay_ms'] for r in results]
    for s in LABELS:
        if all(s in r['schemes'] for r in results):
            ax.plot(
                delays, [r['schemes'][s]['rms_N'] * 1e3 for r in results], 'o-', label=LABELS[s]
            )
    ax.set_xscale('symlog', linthresh=50)
    ax.set_yscale('log')
    ax.set_xlabel('one-way delay [ms]')
    ax.set_ylabel('RMS error of the felt force [mN]')
    ax.set_title('Closed-loop teleoperation: error vs delay')
    ax.grid(True, which='both', alpha=0.3)
    ax.legend(fontsize=8)
    return save_png(fig, path)


def _table(result: dict) -> str:
    cols = [
        ('rms_N', 'RMS error [mN]', 1e3),
        ('peak_N', 'peak error [mN]', 1e3),
        ('energy_J', 'energy injected [mJ]', 1e3),
        ('observed_energy_min_J', 'min observed energy [mJ]', 1e3),
        ('peak_felt_N', 'peak felt [N]', 1.0),
        ('passivity_active_steps', 'PC active steps', 1),
        ('passivity_limited_steps', 'PC at damping bound', 1),
        ('chatter_per_s', 'switches 0 <-> force per s of contact', 1.0),
        ('converged_after_contact_s', 'model in use after contact [s]', 1.0),
        ('rms_after_convergence_N', 'RMS after that [mN]', 1e3),
        ('fallbacks', 'fallbacks', 1),
    ]
    head = ''.join(f'<th>{html.escape(c[1])}</th>' for c in cols)
    rows = []
    for s, m in result['schemes'].items():
        cells = []
        for key, _, scale in cols:
            v = m.get(key)
            cells.append(
                '<td>-</td>'
                if v is None
                else f'<td>{v * scale:.4g}</td>'
                if isinstance(v, float)
                else f'<td>{v}</td>'
            )
        rows.append(f'<tr><th>{html.escape(LABELS.get(s, s))}</th>{"".join(cells)}</tr>')
    return f'<table border=1 cellpadding=4><tr><th>scheme</th>{head}</tr>{"".join(rows)}</table>'


def write_teleop_report(out_dir: str | Path, result: dict) -> Path:
    """Write PNG figures and index.html for one teleop_bench result; the page's path."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    tag = f'{result["delay_ms"]:g}ms'
    figs = [
        _fig_forces(out / f'teleop_forces_{tag}.png', result),
        _fig_energy(out / f'teleop_energy_{tag}.png', result),
    ]
    ratio = result.get('predictor_vs_direct_rms_ratio')
    notes = [
        (
            f'Real tissue: {html.escape(result["tissue"])}, surface at'
            f" {result['surface_m'] * 1e3:g} mm (the master believes 0); the predictor's model"
            ' lacks the lateral tension.'
        ),
        (
            f'{result["duration_s"]:g} s of palpation cycles; passivity damping bound '
            f'{result["max_damping_ns_per_m"]:g} N*s/m.'
        ),
    ]
    if ratio is not None:
        notes.append(
            f'Predictor vs delayed direct feedback, RMS error ratio: <b>{ratio:.2f}x</b>.'
        )
    page = [
        (
            "<html><head><meta charset='utf-8'><title>tissue_sim_ros teleoperation"
            ' benchmark</title></head><body>'
        ),
        f'<h1>Closed-loop teleoperation, {result["delay_ms"]:g} ms one way</h1>',
        '<ul>' + ''.join(f'<li>{n}</li>' for n in notes) + '</ul>',
        _table(result),
    ]
    page += [f"<p><img src='{f.name}'></p>" for f in figs]
    page.append('</body></html>')
    index = out / 'index.html'
    index.write_text('\n'.join(page), encoding='utf-8')
    return index


def result_to_json(result: dict) -> dict:
    """Return the result without the time series, floats made JSON-safe."""

    def clean(x):
        if isinstance(x, dict):
            return {k: clean(v) for k, v in x.items()}
        if isinstance(x, (list, tuple)):
            return [clean(v) for v in x]
        if isinstance(x, (np.floating, float)):
            return float(x) if math.isfinite(float(x)) else None
        if isinstance(x, np.integer):
            return int(x)
        return x

    return clean({k: v for k, v in result.items() if k != 'series'})
