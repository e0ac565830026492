"""Clamped uniaxial stretch tests read as experiments, and the springpot example effect.

The passive-muscle data (test/data/titin-muscle, copied unchanged from the shared data with
their MIT licence and SOURCE.md); the reader's mapping and errors on files of its own.
"""

from math import gamma
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import quad

from tissue_sim_ros.core.io.data import DataError
from tissue_sim_ros.core.io.uniaxial import is_uniaxial_folder, read_uniaxial_csv, \
    read_uniaxial_folder

ROOT = Path(__file__).resolve().parents[2]
TITIN = ROOT / 'test' / 'data' / 'titin-muscle'


def _springpot():
    import importlib.util

    spec = importlib.util.spec_from_file_location(
        'springpot_example', ROOT / 'examples' / 'effects' / 'springpot.py')
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_mapping_is_strain_from_the_first_sample_and_stress_in_pa(tmp_path):
    p = tmp_path / 'a.csv'
    p.write_text('Time,L,F,SD\n2,0.95,0.5,0.1\n2.5,1.0,3.0,0.1\n3,1.05,6.0,0.2\n')
    ex = read_uniaxial_csv(p, length_m=0.01, area_m2=2e-6)
    np.testing.assert_allclose(ex.time_s, [0.0, 0.5, 1.0])
    np.testing.assert_allclose(ex.depth_m, [0.0, 0.0005, 0.001])  # (L/L0 - 0.95) * 10 mm
    np.testing.assert_allclose(ex.force_N, [1e-3, 6e-3, 12e-3])  # kPa * 1e3 * A0
    assert ex.area_m2 == 2e-6 and ex.height_m == 0.01


@pytest.mark.parametrize('body, expected', [
    ('Time,L\n0,1\n', 'expected the columns Time, L, F'),
    ('Time,L,F\n0,1,2\n1,x,3\n2,1,3\n', 'line 3: expected numbers'),
    ('Time,L,F\n0,1,2\n1,1,3\n1,1,3\n', 'line 4: time does not increase'),
])
def test_a_bad_file_names_its_line(tmp_path, body, expected):
    p = tmp_path / 'bad.csv'
    p.write_text(body)
    with pytest.raises(DataError, match=expected) as info:
        read_uniaxial_csv(p)
    assert str(p) in str(info.value)


def test_the_springpot_stress_is_the_fractional_derivative_of_a_ramp_and_hold():
    """Against the Caputo derivative of a ramp (closed form) and a quadrature of the hold."""
    sp = _springpot()
    c, alpha, rate, t_ramp = 3.0, 0.3, 2.0, 1.0
    t = np.concatenate([np.linspace(0.0, t_ramp, 41), np.linspace(1.05, 5.0, 80)])
    strain = rate * np.minimum(t, t_ramp)
    got = sp.springpot_stress(t, strain, c, alpha)
    ramp = t <= t_ramp
    np.testing.assert_allclose(got[ramp], c * rate * t[ramp] ** (1 - alpha) / gamma(2 - alpha),
                               rtol=1e-10, atol=1e-12)

    def conv(tn):  # c int_0^t_ramp G(tn - s) rate ds, G(t) = t^-alpha / Gamma(1 - alpha)
        val, _ = quad(lambda s: (tn - s) ** -alpha, 0.0, t_ramp, limit=200)
        return c * rate * val / gamma(1 - alpha)

    hold = np.flatnonzero(~ramp)[::10]
    np.testing.assert_allclose(got[hold], [conv(x) for x in t[hold]], rtol=1e-7)
    assert np.all(np.diff(got[~ramp]) < 0)  # it relaxes in the hold, as a power law


def test_the_muscle_data_read_as_four_ramps_with_their_peaks():
    assert is_uniaxial_folder(TITIN)
    ex = read_uniaxial_folder(TITIN)
    assert [e.name for e in ex] == ['AvgRelaxed_0.1s', 'AvgRelaxed_1s', 'AvgRelaxed_10s',
                                    'AvgRelaxed_100s']
    # SOURCE.md: peak stress 17.1 / 12.0 / 9.7 / 8.0 kPa, stretched from 0.95 to 1.175 L0
    np.testing.assert_allclose([e.force_N.max() / 1e3 for e in ex], [17.1, 12.0, 9.7, 8.0],
                               atol=0.05)
    np.testing.assert_allclose([e.depth_m.max() for e in ex], 0.2257, atol=2e-4)
    assert len({e.specimen for e in ex}) == 4 and all(e.index_in_specimen == 0 for e in ex)
