"""Bad input gets a clear error naming the parameter/file/line, the value and what was expected."""

from hypothesis import given, settings, strategies as st
import numpy as np
import pytest

from tissue_sim_ros.core import InputError, parameter_set_named, ParameterError, preset, simulate
from tissue_sim_ros.core.io.data import DataError, read_csv_columns, read_trajectory_csv
from tissue_sim_ros.core.io.paramfile import load_parameters, save_parameters
from tissue_sim_ros.core.mechanics.params import Parameter, ParameterSet


NONLIN = parameter_set_named('takacs-nonlinear')
WN = preset('wiechert-nonlinear')
T = np.linspace(0, 1, 11)


@pytest.mark.parametrize(
    'name,value,needle',
    [
        ('k1', -3.0, r"'k1' = -3.0 N/m is out of range \[0, 1e\+09\] N/m"),
        ('b2', 0.0, r"'b2' = 0.0 N\*s/m is out of range \[1e-12, 1e\+12\]"),
        ('kappa0', float('nan'), r"'kappa0' = nan 1/m is out of range"),
        ('k0', float('inf'), r"'k0' = inf"),
    ],
)
def test_bad_parameter_value(name, value, needle):
    with pytest.raises(ParameterError, match=needle):
        NONLIN.with_values({name: value})


@settings(max_examples=60, deadline=None)
@given(st.dictionaries(st.sampled_from(NONLIN.names),
                       st.floats(1e-3, 1e3, allow_nan=False), max_size=len(NONLIN)),
       st.sets(st.sampled_from(NONLIN.names)))
def test_with_values_and_subset_equal_a_set_built_and_validated_whole(values, names):
    # the fast paths share the index and skip re-validating unchanged parameters: they
    # must give what building the set from scratch gives, lookups included
    fast = NONLIN.with_values(values)
    whole = ParameterSet(NONLIN.name, tuple(
        Parameter(p.name, values.get(p.name, p.value), p.unit, p.lower, p.upper,
                  p.description, p.fixed) for p in NONLIN), NONLIN.per_area, NONLIN.source)
    assert fast == whole and fast.values() == whole.values()
    assert all(fast[n] == whole[n] for n in NONLIN.names)
    part = fast.subset(names)
    assert part.names == tuple(n for n in NONLIN.names if n in names)
    assert all(part[n] == whole[n] for n in part.names)
    assert NONLIN.values() == parameter_set_named('takacs-nonlinear').values()  # untouched


def test_unknown_and_missing_parameters():
    with pytest.raises(ParameterError, match='unknown parameter'):
        NONLIN.with_values({'k9': 1.0})
    with pytest.raises(ParameterError, match=r"not used by model 'wiechert-linear'"):
        simulate(preset('wiechert-linear'), NONLIN, T, T * 1e-3)
    with pytest.raises(ParameterError, match='needs parameter'):
        simulate(WN, parameter_set_named('takacs-linear'), T, T * 1e-3)
    with pytest.raises(ParameterError, match='per m\\^2'):
        simulate(WN, parameter_set_named('takacs-specific'), T, T * 1e-3)


def test_unknown_preset():
    with pytest.raises(KeyError, match="unknown model preset 'wiechert'.*kelvin-voigt"):
        preset('wiechert')


@pytest.mark.parametrize(
    't,d,needle',
    [
        ([0.0, 1.0, 1.0], [0, 1e-3, 2e-3], r'time_s\[2\] = 1.0 s follows time_s\[1\] = 1.0 s'),
        ([0.0, 2.0, 1.0], [0, 1e-3, 2e-3], r'must increase strictly'),
        ([0.0, 1.0], [0.0, 1e-3, 2e-3], r'time_s has 2 samples but depth_m has 3'),
        ([0.0, 1.0, 2.0], [0.0, float('nan'), 0.0], r'depth_m\[1\] = nan is not finite'),
        ([0.0, float('inf')], [0.0, 0.0], r'time_s\[1\] = inf'),
        ([], [], 'empty'),
    ],
)
def test_bad_trajectory(t, d, needle):
    with pytest.raises(InputError, match=needle):
        simulate(WN, NONLIN, t, d)


def test_bad_step():
    with pytest.raises(InputError, match='max_step_s = 0'):
        simulate(WN, NONLIN, T, T * 1e-3, max_step_s=0)


def _write(tmp_path, text, name='in.csv'):
    p = tmp_path / name
    p.write_text(text)
    return p


@pytest.mark.parametrize(
    'text,needle',
    [
        ('time_s,force_N\n0,1\n', r'in.csv:1: missing column for depth'),
        ('time_s,depth_in\n0,1\n', r"in.csv:1: column 'depth_in' has unknown unit 'in'"),
        ('time_s,depth_m\n0,0\n0.1,abc\n', r"in.csv:3: column 'depth_m' = 'abc' is not a number"),
        ('time_s,depth_m\n0,0\n0.1,nan\n', r"in.csv:3: column 'depth_m' = 'nan' is not finite"),
        ('time_s,depth_m\n0,0\n0.2,0\n0.1,0\n', r'in.csv:4: time 0.1 s does not increase'),
        ('time_s,depth_m\n0,0\n0.1\n', r'in.csv:3: 1 fields, header has 2'),
        ('', r'in.csv:1: empty file'),
        ('time_s,depth_m\n', r'no data rows'),
    ],
)
def test_bad_csv(tmp_path, text, needle):
    with pytest.raises(DataError, match=needle):
        read_trajectory_csv(_write(tmp_path, text))


def test_csv_units_converted(tmp_path):
    p = _write(tmp_path, 'time_ms,depth_mm,force_mN\n0,0,0\n500,2.5,1200\n')
    tab = read_csv_columns(p, ('time', 'depth', 'force'))
    np.testing.assert_allclose(tab.columns['time'], [0.0, 0.5])
    np.testing.assert_allclose(tab.columns['depth'], [0.0, 2.5e-3])
    np.testing.assert_allclose(tab.columns['force'], [0.0, 1.2])


def test_yaml_parameters_roundtrip_and_errors(tmp_path):
    p = tmp_path / 'p.yaml'
    save_parameters(NONLIN, p, WN)
    back = load_parameters(str(p), WN)
    assert back.values() == NONLIN.values()
    p.write_text('model: wiechert-nonlinear\nparameters:\n  k0: -2\n')
    with pytest.raises(ParameterError, match=r"p.yaml: parameter 'k0' = -2.0 N/m is out of range"):
        load_parameters(str(p), WN)
    p.write_text('parameters: [1, 2]\n')
    with pytest.raises(ParameterError, match='expected a mapping'):
        load_parameters(str(p))
    p.write_text('model: sls\nparameters:\n  k0: 1\n')
    with pytest.raises(ParameterError, match="for model 'sls', not 'wiechert-nonlinear'"):
        load_parameters(str(p), WN)
    with pytest.raises(ParameterError, match='neither a parameter set'):
        load_parameters(str(tmp_path / 'missing.yaml'))


def test_bundled_config_file_is_table_10_1():
    from pathlib import Path

    cfg = Path(__file__).resolve().parents[2] / 'config' / 'takacs-nonlinear.yaml'
    assert load_parameters(str(cfg), WN).values() == NONLIN.values()
