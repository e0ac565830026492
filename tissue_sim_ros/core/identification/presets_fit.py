"""The ``ecoflex-*`` presets: a finite-strain law fitted to each pure Ecoflex phantom.

Each preset is the elastic part of a real material, fitted to the phantom's mean
engineering stress-strain curve (the database's way, :mod:`materials`) as bundled with
the package. The law is the lowest-AIC law whose moduli do not cancel: Ogden-3 has the
lowest AIC on every phantom but reaches it with moduli of 10^4-10^7 kPa of opposite signs
whose sum is a few hundred kPa, so a relative change of 1e-6 in one of them moves the
curve by more than its fit error; such a law extrapolates badly and is not a preset.
The viscous part is *not identified* by this data (loading only, one rate), and the
presets say so.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from tissue_sim_ros.core.identification.materials import (
    characterise,
    fit_law,
    mean_curve,
    MeanCurve,
)
from tissue_sim_ros.core.io.phantom import read_mean_curve_csv, read_stress_strain_folder
from tissue_sim_ros.core.mechanics.hyperelastic import engineering_stress, LAWS


__all__ = ['PURE_PHANTOMS', 'PRESET_OF', 'export_mean_curve', 'bundled_curve', 'fit_presets',
           'cancellation_ratio', 'MAX_CANCELLATION']

PURE_PHANTOMS = ('EF10_0T', 'EF30_0T', 'EF50_0T')
PRESET_OF = {'EF10_0T': 'ecoflex-00-10', 'EF30_0T': 'ecoflex-00-30', 'EF50_0T': 'ecoflex-00-50'}
BUNDLED_POINTS = 200
# sum |modulus| / initial modulus above which a fit is made of cancelling terms
MAX_CANCELLATION = 100.0
VISCOUS_NOTE = ('not identified by this data: loading only, one rate (10 mm/min), no hold or'
                ' unloading; identify it with a hold (relaxation), a second rate or an'
                ' unloading ramp')


def _moduli(law_id: str, p: list[float]) -> list[float]:
    return list(p)[:LAWS[law_id].n_moduli]


def cancellation_ratio(law_id: str, p) -> float:
    """Sum of the moduli's magnitudes over the initial (small-strain) modulus (-).

    Near 1 for a well-determined law; large when terms of opposite sign cancel.
    """
    p = [float(v) for v in p]
    h = 1e-6
    e0 = (engineering_stress(law_id, 1.0 + h, p)
          - engineering_stress(law_id, 1.0 - h, p)) / (2 * h)
    return float(sum(abs(m) for m in _moduli(law_id, p)) / max(abs(float(e0)), 1e-300))


def export_mean_curve(folder: str | Path, out: str | Path, points: int = BUNDLED_POINTS) -> Path:
    """Write the mean engineering curve of a database phantom folder, with its scatter."""
    tests = read_stress_strain_folder(folder)
    res = characterise(tests, 'engineering')
    curve = mean_curve(tests, 'engineering')
    idx = np.unique(np.linspace(0, curve.strain.size - 1, points).round().astype(int))
    sd = curve.per_test_kPa.std(axis=0, ddof=1)
    samples = res.specimens['samples']
    meta = {
        'phantom': res.name,
        'source': 'Tissue Phantom Material Database v1.0.0 (CC BY 4.0), all tests of '
                  f'{res.name}; mean curve on the database grid, every '
                  f'{curve.strain.size // points}th strain',
        'tests': [t.name for t in tests],
        'diameter_m': tests[0].diameter_m,
        'height_m': tests[0].height_m,
        'speed_m_per_s': 10e-3 / 60.0,
        'sample_scale': {s: v['scale'] for s, v in samples.items()},
        'test_scale': {s: v['scale_by_test'] for s, v in samples.items()},
        'scale_law': res.best_law,
    }
    out = Path(out)
    lines = [f'# {k}: {json.dumps(v)}' for k, v in meta.items()]
    lines.append('eng_strain,eng_stress_kPa,sd_kPa')
    lines += [f'{curve.strain[i]:.8g},{curve.stress_kPa[i]:.8g},{sd[i]:.6g}' for i in idx]
    out.write_text('\n'.join(lines) + '\n', encoding='utf-8')
    return out


def bundled_curve(path: str | Path) -> tuple[MeanCurve, dict]:
    """Return a bundled mean curve as a :class:`MeanCurve` (engineering), and its header."""
    c = read_mean_curve_csv(path)
    return MeanCurve(c.eng_strain, c.eng_stress_kPa, 1.0 + c.eng_strain, 'engineering',
                     c.eng_stress_kPa[None, :]), c.meta


def fit_presets(curves_dir: str | Path) -> dict:
    """Fit the preset of every bundled pure phantom: ``{preset name: description}``.

    Each description holds the chosen law and why, its parameters in SI (``h_<name>``: Pa
    for moduli, - for exponents), the specimen geometry (point contact: the whole
    cylinder; per m^2: ``A0_m2 = 1`` with the height as block thickness), the fit error and
    the scatter between samples (the preset's uncertainty).
    """
    out = {}
    for phantom in PURE_PHANTOMS:
        path = Path(curves_dir) / f'{phantom}.csv'
        curve, meta = bundled_curve(path)
        fits = {lid: fit_law(law_, curve) for lid, law_ in LAWS.items()}
        ranked = sorted(fits, key=lambda k: fits[k].AIC)
        ratios = {lid: cancellation_ratio(lid, list(fits[lid].parameters.values()))
                  for lid in ranked}
        law_id = next(lid for lid in ranked if ratios[lid] <= MAX_CANCELLATION)
        fit = fits[law_id]
        scales = np.array(list(meta['sample_scale'].values()), dtype=float)
        tests = np.array([s for v in meta['test_scale'].values() for s in v], dtype=float)
        area = math.pi * meta['diameter_m'] ** 2 / 4.0
        params_pa = {f'h_{n}': (v * 1e3 if n in _moduli_names(law_id) else v)
                     for n, v in fit.parameters.items()}
        out[PRESET_OF[phantom]] = {
            'phantom': phantom,
            'law': law_id,
            'model': f'hyperelastic-{law_id}',
            'parameters': {**params_pa, 'A0_m2': area, 'H0_m': meta['height_m']},
            'parameters_per_m2': {**params_pa, 'A0_m2': 1.0, 'H0_m': meta['height_m']},
            'S_kPa': fit.S_kPa,
            'best_law_by_AIC': ranked[0],
            'law_choice': (f'{law_id}: lowest AIC among laws whose moduli do not cancel '
                           f'(sum |modulus| / initial modulus {ratios[law_id]:.2f}; '
                           f'{ranked[0]} has {ratios[ranked[0]]:.3g})'),
            'cancellation_ratio': ratios,
            'strain_range': [float(curve.strain[0]), 0.0],
            'sample_scale': meta['sample_scale'],
            'sample_scale_cv_percent': float(100.0 * np.std(scales, ddof=1) / np.mean(scales)),
            'test_scale_cv_percent': float(100.0 * np.std(tests, ddof=1) / np.mean(tests)),
            'viscous': VISCOUS_NOTE,
            'source': meta['source'],
        }
    return out


def _moduli_names(law_id: str) -> tuple:
    law_ = LAWS[law_id]
    return tuple(_moduli(law_id, list(law_.parameters)))
