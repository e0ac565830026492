"""Finite-strain laws and the phantom characterisation (``tissue-sim materials``).

The laws' stresses are checked against an independent reference: the derivative of each
law's strain energy along the incompressible uniaxial path, ``sigma_eng = dW/dlam``,
taken numerically from energies written here. The characterisation reproduces the
database's published S of all 11 laws on one whole phantom and fits at least as well.
"""

import json
from pathlib import Path
import sys

import cli_run
from hypothesis import given, settings, strategies as st
import numpy as np
import pytest

from tissue_sim_ros.core.identification.materials import (
    characterise, evaluate, fit_law, mean_curve, N_GRID)
from tissue_sim_ros.core.io.data import DataError
from tissue_sim_ros.core.io.phantom import read_stress_strain_csv, read_stress_strain_folder
from tissue_sim_ros.core.mechanics.hyperelastic import law, LAWS, true_stress
from tissue_sim_ros.errors import UnknownNameError

PHANTOM = Path(__file__).resolve().parents[1] / 'data' / 'phantom'


def _i(lam):
    return lam**2 + 2 / lam, 2 * lam + lam**-2


def _energy(law_id, lam, p):
    """Strain energy along lam (the reference: written from the laws' W, not their stress)."""
    i1, i2 = _i(lam)
    if law_id == 'neo-hookean':
        return p[0] / 2 * (i1 - 3)
    if law_id.startswith('mooney-rivlin'):
        return p[0] * (i1 - 3) + p[1] * (i2 - 3) + (p[2] * (i1 - 3) ** 2 if len(p) > 2 else 0)
    if law_id.startswith('yeoh'):
        return sum(c * (i1 - 3) ** (k + 1) for k, c in enumerate(p))
    if law_id.startswith('ogden'):
        n = len(p) // 2
        return sum(mu / a * (lam**a + 2 * lam ** (-a / 2) - 3) for mu, a in zip(p[:n], p[n:]))
    if law_id == 'veronda-westmann':
        return p[0] * (np.exp(p[1] * (i1 - 3)) - 1) - p[0] * p[1] / 2 * (i2 - 3)
    if law_id == 'humphrey':
        return p[0] * (np.exp(p[1] * (i1 - 3)) - 1)
    raise AssertionError(law_id)


def _params(law_id, draw):
    k = LAWS[law_id].k
    if law_id.startswith('ogden'):
        n = k // 2
        return [draw(st.floats(-5, 5)) for _ in range(n)] + [
            draw(st.floats(0.5, 8) | st.floats(-8, -0.5)) for _ in range(n)]
    if law_id in ('veronda-westmann', 'humphrey'):
        return [draw(st.floats(0.1, 10)), draw(st.floats(-1.5, 1.5))]
    return [draw(st.floats(-20, 20)) for _ in range(k)]


@pytest.mark.parametrize('law_id', sorted(LAWS))
@settings(max_examples=40, deadline=None)
@given(data=st.data(), lam=st.floats(0.35, 1.8))
def test_stress_is_the_derivative_of_the_strain_energy(law_id, data, lam):
    p = _params(law_id, data.draw)
    h = 1e-6 * lam
    ref = (_energy(law_id, lam + h, p) - _energy(law_id, lam - h, p)) / (2 * h)
    got = float(law(law_id)(lam, p))
    scale = max(1.0, abs(ref), *(abs(v) for v in p))
    assert got == pytest.approx(ref, abs=1e-6 * scale), (law_id, p, lam)
    assert float(law(law_id)(1.0, p)) == pytest.approx(0.0, abs=1e-12 * scale)
    assert float(true_stress(law_id, lam, p)) == pytest.approx(lam * got, rel=1e-12, abs=1e-300)


def test_unknown_law_and_bad_files_say_what_is_wrong(tmp_path):
    with pytest.raises(UnknownNameError, match='ogden-4.*neo-hookean'):
        law('ogden-4')
    with pytest.raises(DataError, match='no test files'):
        read_stress_strain_folder(tmp_path)
    src = (PHANTOM / 'EF30_0T' / 'EF30_0T_A1.csv').read_text().splitlines()
    bad = tmp_path / 'EF30_0T_A9.csv'
    bad.write_text('\n'.join(src[:2] + ['Cylinder Diameter: fifty;'] + src[3:]))
    with pytest.raises(DataError, match=r'EF30_0T_A9.csv:3: Cylinder Diameter'):
        read_stress_strain_csv(bad)
    fields = src[20].split(',')
    fields[4] = 'n/a'  # the engineering stress column
    src[20] = ','.join(fields)
    bad.write_text('\n'.join(src))
    with pytest.raises(DataError, match=r'EF30_0T_A9.csv:21: expected numbers'):
        read_stress_strain_csv(bad)


@pytest.fixture(scope='module')
def phantom():
    tests = read_stress_strain_folder(PHANTOM / 'EF30_0T')
    published = json.loads((PHANTOM / 'hyperelastic_parameters.json').read_text())
    return tests, published


def test_the_folder_reads_as_two_samples_of_five_tests(phantom):
    tests, _ = phantom
    assert [(t.sample, t.order) for t in tests] == [(s, k) for s in 'AB' for k in range(1, 6)]
    assert {(t.diameter_m, t.height_m) for t in tests} == {(0.05, 0.03)}
    curve = mean_curve(tests, 'engineering')
    assert curve.strain.size == N_GRID and curve.per_test_kPa.shape == (10, N_GRID)
    np.testing.assert_allclose(curve.stretch, 1 + curve.strain)
    assert np.exp(mean_curve(tests, 'true').strain[0]) == pytest.approx(
        mean_curve(tests, 'true').stretch[0])


@pytest.mark.parametrize('measure', ['engineering', 'true'])
def test_published_table_reproduced_and_beaten_on_a_whole_phantom(phantom, measure):
    tests, published = phantom
    res = characterise(tests, measure, published)
    assert set(res.laws) == set(LAWS)
    for law_id, entry in res.laws.items():
        assert entry['S_at_published_kPa'] == pytest.approx(entry['S_published_kPa'],
                                                            rel=0.01), law_id
        assert entry['S_kPa'] <= 1.001 * entry['S_published_kPa'], law_id
    assert res.best_law_published == 'mooney-rivlin-3'  # the database's choice by AIC
    assert res.laws[res.best_law]['AIC'] <= res.laws[res.best_law_published]['AIC']
    assert set(res.specimens['samples']) == {'A', 'B'}
    assert 0.0 < res.specimens['cv_percent'] < 10.0


def test_fits_recover_known_parameters_of_synthetic_curves(phantom):
    tests, _ = phantom
    curve = mean_curve(tests, 'engineering')
    for law_id, p in (('ogden-2', [0.5, 20.0, 6.0, -2.0]), ('humphrey', [3.0, 0.4]),
                      ('yeoh-3', [8.0, -0.3, 0.2])):
        law_ = LAWS[law_id]
        exact = type(curve)(curve.strain, law_(curve.stretch, p), curve.stretch,
                            curve.measure, curve.per_test_kPa)
        fit = fit_law(law_, exact)
        assert fit.S_kPa < 1e-6 * np.max(np.abs(exact.stress_kPa)), (law_id, fit)
        assert evaluate(law_, exact, p).S_kPa == 0.0


def test_materials_command_writes_the_contract(tmp_path):
    out = tmp_path / 'm.json'
    run = cli_run.run(
     [sys.executable, '-m', 'tissue_sim_ros.cli', 'materials', str(PHANTOM), '--json',
      str(out), '--report', str(tmp_path / 'rep')],
     capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stdout + run.stderr
    assert 'reproduced' in run.stdout
    doc = json.loads(out.read_text())
    ph = doc['phantoms']['EF30_0T']
    assert {'laws', 'best_law', 'best_law_published', 'specimens'} <= set(ph)
    for entry in ph['laws'].values():
        assert {'parameters', 'S_kPa', 'AIC', 'S_at_published_kPa', 'S_published_kPa',
                'AIC_published'} <= set(entry)
    assert list(ph['laws']['ogden-2']['parameters']) == ['mu1', 'mu2', 'alpha1', 'alpha2']
    assert (tmp_path / 'rep' / 'EF30_0T.png').stat().st_size > 20_000
    bad = cli_run.run([sys.executable, '-m', 'tissue_sim_ros.cli', 'materials',
                       str(tmp_path / 'none'), '--json', str(out)],
                      capture_output=True, text=True, timeout=300)
    assert bad.returncode == 2 and 'not a folder' in bad.stderr
