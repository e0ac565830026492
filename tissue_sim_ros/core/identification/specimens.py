"""Specimen effects of a characterisation: samples that differ, tests that drift with order.

A phantom's tests share one law; what differs between them is scored here on the tests'
*stiffness scales*: each test's force-depth curve divided, in least squares, by the law's
(``s_j``, 1 = the shared law). Candidate explanations of the scales are fitted and scored
like every effect, by BIC and by a held-out check (leave one test out: predict its scale
from the others):

* ``none``: one scale for every test (the shared law explains all tests);
* ``specimen``: a scale per sample (A, B): samples differ (cast, cure, geometry);
* ``order_trend``: a scale linear in the test's order within its sample (softening or
  stiffening with repeated loading);
* ``mullins``: the first loading of a sample stiffer than the rest (Mullins softening);
* ``specimen+order_trend``.

The force errors say which error is largest: the law's (what remains with a free scale per
test), the samples' (what a per-sample scale removes) and the drift's.
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np
from scipy import stats

from tissue_sim_ros.core.io.phantom import StressStrainTest
from tissue_sim_ros.core.mechanics.hyperelastic import Law


__all__ = ['force_depth', 'test_scales', 'specimen_effects', 'SCALE_MODELS']

SCALE_MODELS = ('none', 'specimen', 'order_trend', 'mullins', 'specimen+order_trend')


def force_depth(test: StressStrainTest) -> tuple[np.ndarray, np.ndarray]:
    """Depth (m) and force (N, compression positive) of a test from its stress-strain columns."""
    return -test.eng_strain * test.height_m, -test.eng_stress_kPa * 1e3 * test.area_m2


def _law_force(law_: Law, p, test: StressStrainTest) -> np.ndarray:
    return -1e3 * test.area_m2 * law_(1.0 + test.eng_strain, p)


def test_scales(tests: Sequence[StressStrainTest], law_: Law, p) -> tuple[np.ndarray, dict]:
    """Each test's stiffness scale against the law, and the force RMS errors (N).

    Returns the scales and ``{"shared_N", "per_specimen_N", "per_test_N"}``: the RMS force
    residual over all samples of all tests with one scale, a scale per sample and a scale
    per test.
    """
    ys, preds = [], []
    for t in tests:
        _, f = force_depth(t)
        ys.append(f)
        preds.append(_law_force(law_, p, t))
    scales = np.array([float(y @ m / (m @ m)) for y, m in zip(ys, preds)])

    def rms(scale_of):
        r = np.concatenate([y - scale_of(i) * m for i, (y, m) in enumerate(zip(ys, preds))])
        return float(np.sqrt(np.mean(r**2)))

    samples = [t.sample for t in tests]
    per_sample = {}
    for s in set(samples):
        idx = [i for i, x in enumerate(samples) if x == s]
        per_sample[s] = (sum(float(ys[i] @ preds[i]) for i in idx)
                         / sum(float(preds[i] @ preds[i]) for i in idx))
    shared = (sum(float(y @ m) for y, m in zip(ys, preds))
              / sum(float(m @ m) for m in preds))
    errors = {'shared_N': rms(lambda i: shared),
              'per_specimen_N': rms(lambda i: per_sample[samples[i]]),
              'per_test_N': rms(lambda i: scales[i])}
    return scales, errors


def _design(model: str, samples: list[str], order: np.ndarray) -> np.ndarray:
    cols = []
    names = sorted(set(samples))
    if model.startswith('specimen'):
        cols += [np.array([1.0 if s == n else 0.0 for s in samples]) for n in names]
    else:
        cols.append(np.ones(len(samples)))
    if model.endswith('order_trend'):
        cols.append(order - order.mean())
    if model == 'mullins':
        cols.append((order == order.min()).astype(float))
    return np.column_stack(cols)


def _score(y: np.ndarray, a: np.ndarray) -> tuple[float, float, np.ndarray]:
    """Return BIC (Gaussian, variance fitted), leave-one-out RMSE and coefficients."""
    n, k = a.shape
    coef, *_ = np.linalg.lstsq(a, y, rcond=None)
    sse = float(np.sum((y - a @ coef) ** 2))
    bic = n * math.log(max(sse, 1e-300) / n) + (k + 1) * math.log(n)
    errs = []
    for i in range(n):
        keep = np.arange(n) != i
        if np.linalg.matrix_rank(a[keep]) < k:
            return bic, math.nan, coef
        c, *_ = np.linalg.lstsq(a[keep], y[keep], rcond=None)
        errs.append(float(y[i] - a[i] @ c))
    return bic, float(np.sqrt(np.mean(np.square(errs)))), coef


def specimen_effects(tests: Sequence[StressStrainTest], law_: Law, p) -> dict:
    """Score the specimen explanations of a phantom's test-to-test differences.

    Returns a JSON-ready dict: per-sample scale with its 95 % confidence interval (t,
    from its tests), CV % between samples and between tests, the candidates with BIC and
    held-out error, the recommended explanation, the force errors and a sentence for
    the researcher.
    """
    scales, errors = test_scales(tests, law_, p)
    samples = [t.sample for t in tests]
    order = np.array([float(t.order) for t in tests])
    out = {'scale_by_test': {t.name: float(s) for t, s in zip(tests, scales)}, 'samples': {}}
    for name in sorted(set(samples)):
        v = scales[[i for i, s in enumerate(samples) if s == name]]
        half = (float(stats.t.ppf(0.975, v.size - 1) * v.std(ddof=1) / math.sqrt(v.size))
                if v.size > 1 else math.nan)
        out['samples'][name] = {'tests': int(v.size), 'scale': float(v.mean()),
                                'ci95': [float(v.mean() - half), float(v.mean() + half)],
                                'scale_by_test': [float(x) for x in v]}
    means = np.array([s['scale'] for s in out['samples'].values()])
    if means.size > 1:
        out['cv_percent'] = float(100.0 * means.std(ddof=1) / means.mean())
    out['test_cv_percent'] = float(100.0 * scales.std(ddof=1) / scales.mean()) if len(
        scales) > 1 else math.nan
    cands = {}
    for model in SCALE_MODELS:
        if model.startswith('specimen') and len(set(samples)) < 2:
            continue
        if model != 'none' and model != 'specimen' and len(set(order)) < 2:
            continue
        a = _design(model, samples, order)
        if a.shape[0] <= a.shape[1] + 1:
            continue
        bic, cv, coef = _score(scales, a)
        cands[model] = {'bic': bic, 'cv_rmse': cv, 'coefficients': [float(c) for c in coef]}
    base = cands['none']
    for c in cands.values():
        c['delta_bic'] = c['bic'] - base['bic']
    # recommended: the lowest BIC that is significant (dBIC < -2) *and* predicts held-out
    # tests better than one shared scale
    good = [m for m, c in cands.items() if m != 'none' and c['delta_bic'] < -2.0
            and c['cv_rmse'] < base['cv_rmse']]
    best = min(good, key=lambda m: cands[m]['bic']) if good else 'none'
    out['candidates'] = cands
    out['recommended'] = best
    out['force_error'] = errors
    law_err = errors['per_test_N']
    spec_err = math.sqrt(max(errors['shared_N'] ** 2 - errors['per_specimen_N'] ** 2, 0.0))
    drift_err = math.sqrt(max(errors['per_specimen_N'] ** 2 - errors['per_test_N'] ** 2, 0.0))
    out['force_error'].update(law_N=law_err, specimen_N=spec_err, test_to_test_N=drift_err)
    out['summary'] = _summary(out, best, law_err, spec_err, drift_err)
    return out


def _summary(out: dict, best: str, law_err: float, spec_err: float, drift_err: float) -> str:
    s = out['samples']
    parts = []
    if len(s) > 1:
        (a, va), (b, vb) = list(s.items())[:2]
        parts.append(f'samples {a} and {b} differ by {abs(va["scale"] - vb["scale"]) * 100:.1f} %'
                     f' in stiffness (CV {out.get("cv_percent", math.nan):.1f} %)')
    parts.append(f'tests scatter by {out["test_cv_percent"]:.1f} % (CV)')
    ranked = sorted([('the law', law_err), ('the sample-to-sample difference', spec_err),
                     ('the drift between tests of a sample', drift_err)], key=lambda x: -x[1])
    parts.append('largest force error: '
                 + ', then '.join(f'{n} ({v:.2f} N RMS)' for n, v in ranked))
    verdict = ('no specimen effect is significant and predictive' if best == 'none'
               else f'best explanation of the test-to-test differences: {best}')
    return '; '.join(parts) + '; ' + verdict + '.'
