"""The law ``tissue-sim materials`` chooses: admissible, determined, best on held-out tests.

Each refusal is checked against the figure it stands on: a planted cancelling fit (the
lowest AIC there is) is refused for its terms and its undetermined moduli and never
chosen; an unstable law is refused where its tangent turns negative, found against an
independent finite difference of the law's stress; the held-out error is the error of a
fit that never saw the test; the simpler law is kept only within the paired standard
error.
"""

import math
from pathlib import Path

import numpy as np
import pytest

from tissue_sim_ros.core.identification import law_selection as S
from tissue_sim_ros.core.identification.materials import characterise, fit_law, LawFit, mean_curve
from tissue_sim_ros.core.io.phantom import read_stress_strain_folder
from tissue_sim_ros.core.mechanics.hyperelastic import engineering_stress, LAWS

PHANTOM = Path(__file__).resolve().parents[1] / 'data' / 'phantom'


@pytest.fixture(scope='module')
def tests_and_fits():
    tests = read_stress_strain_folder(PHANTOM / 'EF30_0T')
    curve = mean_curve(tests)
    return tests, curve, {lid: fit_law(law_, curve) for lid, law_ in LAWS.items()}


@pytest.mark.xdist_group('law_fits')  # one worker: the module fixture runs once
def test_a_planted_cancelling_fit_is_refused_though_its_aic_is_lowest(tests_and_fits):
    tests, curve, fits = tests_and_fits
    # Ogden-3 with moduli of +-1e7 kPa whose terms cancel to the data's few kPa (the kind
    # of fit the issue found): refit the moduli for near-equal exponents
    from tissue_sim_ros.core.identification.materials import _moduli_for

    exps = (-0.26, -0.25, -0.27)
    moduli, sse = _moduli_for(LAWS['ogden-3'], curve, exps)
    assert max(abs(m) for m in moduli) > 1e4  # it does cancel
    planted = LawFit('ogden-3', dict(zip(LAWS['ogden-3'].parameters,
                                         [*map(float, moduli), *exps])),
                     1.0, float(sse), -1e9)  # AIC: the lowest of all
    sel = S.select_law({**fits, 'ogden-3': planted}, tests)
    refused = sel.laws['ogden-3'].refused
    assert any('terms cancel' in r for r in refused), refused
    assert sel.best != 'ogden-3' and sel.best is not None
    assert sel.laws[sel.best].admissible and sel.laws[sel.best].cancellation <= 100


@pytest.mark.xdist_group('law_fits')  # one worker: the module fixture runs once
def test_stability_is_the_sign_of_the_tangent_of_the_law(tests_and_fits):
    # Mooney-Rivlin-2 with a large negative C01: stable near the reference, unstable in
    # deeper compression; the reported tangent is a finite difference of the stress
    p = [10.0, -9.0]
    st = S.stability('mooney-rivlin-2', p, -0.5)
    lam = st['at_stretch']
    h = 1e-6
    fd = (engineering_stress('mooney-rivlin-2', lam + h, p)
          - engineering_stress('mooney-rivlin-2', lam - h, p)) / (2 * h)
    assert st['min_tangent_kPa'] == pytest.approx(float(fd), rel=1e-3, abs=1e-3)
    assert not st['stable'] and st['min_tangent_kPa'] < 0
    assert S.stability('neo-hookean', [30.0], -0.5)['stable']
    # a negative initial modulus is refused whatever the rest
    assert not S.stability('neo-hookean', [-30.0], -0.5)['stable']
    # the range checked reaches EXTRAPOLATION beyond the data: stable on the data alone
    # is not enough
    lam = np.linspace(0.5, 1.0, 200)
    on_data = np.gradient(engineering_stress('mooney-rivlin-2', lam, [10.0, -3.0]), lam)
    assert on_data.min() > 0
    assert not S.stability('mooney-rivlin-2', [10.0, -3.0], -0.5)['stable']


@pytest.mark.xdist_group('law_fits')  # one worker: the module fixture runs once
def test_the_held_out_error_is_of_a_fit_that_never_saw_the_test(tests_and_fits):
    tests, _, fits = tests_and_fits
    errs, refits = S.held_out('yeoh-2', tests, full=fits['yeoh-2'])
    assert len(errs) == len(tests)
    # the left-out test's error of its own refit is larger than of a fit that saw it
    seen = [S._rmse_on('yeoh-2', list(fits['yeoh-2'].parameters.values()), [t], 'engineering')
            for t in tests]
    assert np.mean(np.square(errs)) > np.mean(np.square(seen))
    # and each refit is a fit of the other tests: their mean curve, fitted afresh
    rest = mean_curve(tests[1:])
    fresh = fit_law(LAWS['yeoh-2'], rest)
    assert list(refits[0].parameters.values()) == pytest.approx(
        list(fresh.parameters.values()), rel=1e-6)


@pytest.mark.xdist_group('law_fits')  # one worker: the module fixture runs once
def test_the_simpler_law_is_kept_only_within_the_paired_error(tests_and_fits):
    tests, _, fits = tests_and_fits
    sel = S.select_law({k: fits[k] for k in ('neo-hookean', 'yeoh-2', 'yeoh-3')}, tests)
    v = sel.laws
    assert v['neo-hookean'].held_out_kPa > 2 * v['yeoh-3'].held_out_kPa
    assert sel.best in ('yeoh-2', 'yeoh-3')
    best = min((x for x in v.values() if x.admissible), key=lambda x: x.held_out_kPa)
    if sel.best != best.law:  # kept simpler: then within one paired standard error
        assert v[sel.best].k < best.k and 'fewer parameters' in sel.reason


def test_characterise_reports_the_choice_the_aic_and_the_database_side_by_side():
    import json

    tests = read_stress_strain_folder(PHANTOM / 'EF30_0T')
    published = json.loads((PHANTOM / 'hyperelastic_parameters.json').read_text())
    r = characterise(tests, 'engineering', published, with_force_depth=False)
    sel = r.selection
    assert r.best_law == sel['best'] and sel['laws'][r.best_law]['refused'] == []
    assert r.best_law_by_aic in LAWS
    assert sel['published_choice']['law'] == r.best_law_published
    assert math.isfinite(sel['published_choice']['held_out_kPa'])
    for name, (lo, hi) in sel['laws'][r.best_law]['interval_95'].items():
        value = sel['laws'][r.best_law]['parameters'][name]
        assert lo < value < hi and not lo <= 0 <= hi


@pytest.mark.xdist_group('law_fits')  # one worker: the module fixture runs once
def test_the_preset_of_the_phantom_is_the_law_the_selection_chooses(tests_and_fits):
    # the presets are fitted to the bundled mean curves (no per-test data to hold out);
    # on the whole phantom the held-out selection picks the same law
    from tissue_sim_ros.core.identification.presets_fit import fit_presets, PRESET_OF

    tests, _, fits = tests_and_fits
    curves = Path(__file__).resolve().parents[2] / 'tissue_sim_ros' / 'data' / 'phantom' / (
        'mean_curves')
    preset = fit_presets(curves)[PRESET_OF['EF30_0T']]
    assert S.select_law(fits, tests).best == preset['law']
