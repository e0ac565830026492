"""Diagnosis report: PNG figures and an HTML page.

Diagnosis report: PNG figures (measured vs model with failure regions shaded, residual
vs time and vs depth, the error falling round by round) bundled in one HTML page.
"""

from __future__ import annotations

import html
import math
from pathlib import Path

import numpy as np

from tissue_sim_ros.core.io.plots import _pyplot, save_png, wrapped


__all__ = ['write_report']


def _fig_fit(path: Path, experiments, fit_result, failures, title: str) -> Path:
    plt = _pyplot()
    n = len(experiments)
    fig, axes = plt.subplots(n, 3, figsize=(12.0, 2.6 * n), dpi=90, squeeze=False)
    for row, (e, pred, res) in enumerate(
        zip(experiments, fit_result.predictions, fit_result.residuals)
    ):
        a, b, c = axes[row]
        a.plot(e.time_s, e.force_N, '.', ms=2, color='0.4', label='measured')
        a.plot(e.time_s, pred, '-', lw=1.4, color='C0', label='model')
        for f in failures:
            if f['experiment'] == e.label:
                color = 'C3' if f['sign'] == 'model too stiff' else 'C2'
                for ax in (a, b):
                    ax.axvspan(f['t_start_s'], f['t_end_s'], color=color, alpha=0.15, lw=0)
        a.set_title(f'{e.label}: measured vs model', fontsize=9)
        a.set_ylabel('force [N]')
        b.plot(e.time_s, res, lw=0.8, color='C1')
        b.axhline(0, color='k', lw=0.5)
        b.set_title('residual (measured - model) vs time', fontsize=9)
        c.plot(e.depth_m * 1e3, res, '.', ms=2, color='C1')
        c.axhline(0, color='k', lw=0.5)
        c.set_title('residual vs depth', fontsize=9)
        c.set_xlabel('depth [mm]')
        b.set_xlabel('time [s]')
        a.set_xlabel('time [s]')
        if row == 0:
            a.legend(fontsize=7)
    fig.suptitle(wrapped(title + '   (red: model too stiff, green: too soft)', 140), fontsize=10)
    return save_png(fig, path)


def _fig_rounds(path: Path, rounds) -> Path:
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6.5, 3.6), dpi=100)
    labels = [r.spec.name.replace('+', '\n+') for r in rounds]
    rmse = [r.baseline.rmse_N for r in rounds]
    ax.plot(range(len(rounds)), rmse, 'o-', label='RMSE of the model')
    ax.axhline(rounds[0].noise_N, color='k', ls=':', label='estimated noise')
    ax.set_yscale('log')
    ax.set_xticks(range(len(rounds)))
    ax.set_xticklabels(labels, fontsize=7)
    ax.set_ylabel('RMSE [N]')
    ax.set_title('The error falling as missing effects are added')
    ax.legend(fontsize=8)
    return save_png(fig, path)


def _table(rows: list[dict], cols: list[str]) -> str:
    def fmt(v):
        if isinstance(v, float):
            return '' if math.isnan(v) else f'{v:.4g}'
        if isinstance(v, list):
            return html.escape(', '.join(map(str, v)))
        return html.escape(str(v))

    head = ''.join(f'<th>{html.escape(c)}</th>' for c in cols)
    body = ''.join(
        '<tr>' + ''.join(f'<td>{fmt(r.get(c, ""))}</td>' for c in cols) + '</tr>' for r in rows
    )
    return f'<table><tr>{head}</tr>{body}</table>'


def write_report(
    out_dir: str | Path,
    experiments,
    rounds,
    title: str = 'tissue_sim_ros diagnosis',
    extra_html: str = '',
) -> Path:
    """Write figures and ``index.html`` for a list of diagnosis rounds; return the HTML path."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    parts = [f'<h1>{html.escape(title)}</h1>', extra_html]
    if len(rounds) > 1:
        _fig_rounds(out / 'error_falling.png', rounds)
        parts.append('<img src="error_falling.png">')
    for i, d in enumerate(rounds):
        png = _fig_fit(
            out / f'round{i}_fit.png',
            experiments,
            d.baseline,
            d.failures,
            f'round {i}: {d.spec.name}, RMSE {d.baseline.rmse_N:.3g} N, noise {d.noise_N:.3g} N',
        )
        parts.append(f'<h2>Round {i}: {html.escape(d.spec.name)}</h2>')
        parts.append(f'<p><b>{html.escape(d.explanation)}</b></p>')
        parts.append(f'<img src="{png.name}" style="max-width:100%">')
        params = [
            {
                'parameter': p.name,
                'value': p.value,
                'unit': p.unit,
                'std_error': d.baseline.std_error.get(p.name, float('nan')),
            }
            for p in d.baseline.params
        ]
        parts.append(
            '<h3>Parameters (with standard errors)</h3>'
            + _table(params, ['parameter', 'value', 'unit', 'std_error'])
        )
        if d.baseline.flags:
            parts.append(
                '<ul>' + ''.join(f'<li>{html.escape(f)}</li>' for f in d.baseline.flags) + '</ul>'
            )
        parts.append(
            '<h3>Where it fails</h3>'
            + _table(
                d.failures,
                [
                    'experiment',
                    'phase',
                    't_start_s',
                    't_end_s',
                    'depth_min_m',
                    'depth_max_m',
                    'rate_m_per_s',
                    'sign',
                    'mean_residual_N',
                ],
            )
        )
        parts.append(
            '<h3>Per experiment and phase</h3>'
            + _table(d.phases, ['experiment', 'phase', 'n', 'rmse_N', 'max_abs_N', 'bias_N'])
        )
        parts.append(
            '<h3>Candidate effects (best first)</h3>'
            + _table(
                d.candidates,
                [
                    'effect',
                    'rmse_N',
                    'cv_rmse_N',
                    'cv_improvement_t',
                    'cv_improvement_z',
                    'delta_bic',
                    'systematic_removed',
                    'regions_cleared',
                    'starts_at_best',
                    'refined',
                ],
            )
        )
    style = (
        '<style>body{font-family:sans-serif;max-width:1250px;margin:auto}'
        'table{border-collapse:collapse;font-size:12px}'
        'td,th{border:1px solid #ccc;padding:2px 6px}'
        '</style>'
    )
    path = out / 'index.html'
    path.write_text(
        '<!doctype html><html><head><meta'
        f" charset='utf-8'><title>{html.escape(title)}</title>{style}"
        f'</head><body>{"".join(parts)}</body></html>',
        encoding='utf-8',
    )
    return path


def materials_png(tests, entry: dict, path: str | Path) -> Path:
    """PNG of one phantom: its tests, the mean curve and the best laws, per stress measure.

    ``entry`` is ``{measure: PhantomResult.as_dict()}`` from ``tissue-sim materials``.
    """
    from tissue_sim_ros.core.identification.materials import _model, mean_curve
    from tissue_sim_ros.core.mechanics.hyperelastic import LAWS

    plt = _pyplot()
    ncol = len(entry) + 1
    fig, axes = plt.subplots(2, ncol, figsize=(4.2 * ncol, 5.6), dpi=110, squeeze=False)
    _specimen_panels(axes[0, -1], axes[1, -1], tests, next(iter(entry.values())))
    for col, (measure, res) in enumerate(entry.items()):
        curve = mean_curve(tests, measure)
        top, bottom = axes[0, col], axes[1, col]
        for y in curve.per_test_kPa:
            top.plot(-curve.strain, -y, color='0.75', lw=0.6)
        top.plot(-curve.strain, -curve.stress_kPa, 'k', lw=1.4, label='mean of the tests')
        shown = [res['best_law']]
        if res.get('best_law_published') and res['best_law_published'] not in shown:
            shown.append(res['best_law_published'])
        for law_id in shown:
            law_ = LAWS[law_id]
            law_res = res['laws'][law_id]
            pred = _model(law_, curve)(list(law_res['parameters'].values()))
            top.plot(-curve.strain, -pred, '--', lw=1.1,
                     label=f"{law_id} (ours, S {law_res['S_kPa']:.3g} kPa)")
            bottom.plot(-curve.strain, pred - curve.stress_kPa, lw=1.0, label=law_id)
        top.set_title(f'{tests[0].phantom}: {measure} stress', fontsize=9)
        top.set_ylabel('compressive stress [kPa]')
        top.legend(fontsize=7)
        top.grid(alpha=0.3)
        bottom.set_xlabel(f'compressive {measure} strain [-]')
        bottom.set_ylabel('law - mean [kPa]')
        bottom.grid(alpha=0.3)
        bottom.legend(fontsize=7)
    return save_png(fig, path)


def _specimen_panels(top, bottom, tests, res: dict) -> None:
    """Per-test stiffness scale by test order, per sample (95 % CI); the force errors."""
    sp = res.get('specimens') or {}
    by_test = sp.get('scale_by_test', {})
    for k, (sample, s) in enumerate(sorted(sp.get('samples', {}).items())):
        orders = [t.order for t in tests if t.sample == sample]
        scales = [by_test[t.name] for t in tests if t.sample == sample]
        top.plot(orders, scales, 'o-', color=f'C{k}', label=f'sample {sample}')
        lo, hi = s['ci95']
        if np.isfinite(lo) and np.isfinite(hi):
            top.axhspan(lo, hi, color=f'C{k}', alpha=0.15, lw=0)
    top.axhline(1.0, color='0.5', lw=0.8)
    top.set_xlabel('test order within its sample')
    top.set_ylabel('stiffness scale vs shared law [-]')
    top.set_title(f"specimens: best explanation {sp.get('recommended', '-')}", fontsize=9)
    top.legend(fontsize=7)
    top.grid(alpha=0.3)
    err = sp.get('force_error', {})
    names = [('law', 'law_N'), ('samples', 'specimen_N'), ('drift', 'test_to_test_N')]
    bottom.bar([n for n, _ in names], [err.get(k, 0.0) for _, k in names], color='C2')
    bottom.set_ylabel('force error it causes [N RMS]')
    bottom.set_title('which error is largest', fontsize=9)
    bottom.grid(alpha=0.3, axis='y')


def presets_png(curves_dir: str | Path, path: str | Path, step_s: float = 1e-3) -> Path:
    """PNG: force-depth of each ``ecoflex-*`` preset as the node runs it, against its data.

    The data are the bundled mean curves (+- one standard deviation between the tests); the
    preset's force is what a :class:`Stepper` of the preset returns along a 10 mm/min ramp
    of the 50 x 30 mm specimen, i.e. exactly what tissue_force_node publishes.
    """
    from tissue_sim_ros.core.identification.presets_fit import bundled_curve, PRESET_OF
    from tissue_sim_ros.core.mechanics.presets import ecoflex_presets, parameter_set_named, preset
    from tissue_sim_ros.core.mechanics.simulate import Stepper

    plt = _pyplot()
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(6.4, 6.0), dpi=110, sharex=True,
                                      gridspec_kw={'height_ratios': [2.2, 1]})
    presets = ecoflex_presets()
    for (phantom, name), color in zip(PRESET_OF.items(), ('C0', 'C1', 'C2')):
        entry = presets[name]
        curve, meta = bundled_curve(Path(curves_dir) / f'{phantom}.csv')
        area = math.pi * meta['diameter_m'] ** 2 / 4.0
        depth_mm = -curve.strain * meta['height_m'] * 1e3
        force = -curve.stress_kPa * 1e3 * area
        sd = np.asarray(read_sd(curves_dir, phantom)) * 1e3 * area
        top.fill_between(depth_mm, force - sd, force + sd, color=color, alpha=0.25, lw=0)
        top.plot(depth_mm, force, color=color, lw=1.0,
                 label=f'{phantom} data (mean of {len(meta["tests"])} tests, +-1 sd)')
        stepper = Stepper(preset(entry['model']), parameter_set_named(name), step_s=step_s)
        speed = meta['speed_m_per_s']
        n = int(round(depth_mm[0] * 1e-3 / speed / step_s))
        d = np.arange(1, n + 1) * speed * step_s
        f = np.array([stepper.step(x) for x in d])
        top.plot(d * 1e3, f, '--', color='k', lw=0.9)
        bottom.plot(depth_mm, np.interp(depth_mm, d * 1e3, f) - force, color=color,
                    label=f"{name}: {entry['law']}, S {entry['S_kPa']:.2g} kPa")
    top.plot([], [], '--', color='k', lw=0.9, label='preset in tissue_force_node (1 kHz steps)')
    top.set_ylabel('force [N]')
    top.set_title('ecoflex-* presets against the phantom data (Tissue Phantom Material DB)',
                  fontsize=9)
    top.legend(fontsize=7)
    top.grid(alpha=0.3)
    bottom.set_xlabel('platen depth [mm] (30 mm tall, 50 mm wide cylinder)')
    bottom.set_ylabel('preset - data [N]')
    bottom.legend(fontsize=7)
    bottom.grid(alpha=0.3)
    return save_png(fig, path)


def read_sd(curves_dir: str | Path, phantom: str) -> np.ndarray:
    """Return the between-test standard deviation (kPa) of a bundled mean curve."""
    from tissue_sim_ros.core.io.phantom import read_mean_curve_csv

    return read_mean_curve_csv(Path(curves_dir) / f'{phantom}.csv').sd_kPa
