"""Closed-loop teleoperation bench (short runs; the full sweep is bench/bench_teleop.py)."""

import json
import math

import numpy as np
import pytest

from tissue_sim_ros.cli import main as cli
from tissue_sim_ros.core.teleop.bench import run_scheme, SCHEMES, teleop_bench, TeleopConfig


@pytest.fixture(scope='module')
def at_200ms():
    return teleop_bench(TeleopConfig(delay_s=0.2, duration_s=12.0))


@pytest.mark.xdist_group('teleop_200ms')  # one worker: the module fixture runs once
def test_schemes_side_by_side_give_the_figures_of_schemes_one_after_the_other(at_200ms):
    # the module's run used every core: one after the other must give the same figures,
    # series and ratio to the bit (simulated time; only the run's wall clock differs)
    one = teleop_bench(TeleopConfig(delay_s=0.2, duration_s=12.0), workers=1)
    assert list(one['schemes']) == list(at_200ms['schemes']) == list(SCHEMES)

    def figures(m):
        return {k: v for k, v in m.items() if k != 'wall_s'}

    for name in SCHEMES:
        assert figures(one['schemes'][name]) == figures(at_200ms['schemes'][name]), name
        for key, series in one['series'][name].items():
            assert np.array_equal(series, at_200ms['series'][name][key], equal_nan=True), key
    assert one['predictor_vs_direct_rms_ratio'] == at_200ms['predictor_vs_direct_rms_ratio']


def test_a_report_keeps_the_schemes_order_whatever_order_they_finish_in(monkeypatch):
    # the pool reports schemes as they finish (CI once saw direct_passive finish before
    # direct and the report came out in that order); the report must not depend on it
    import tissue_sim_ros.core.teleop.bench as bench

    def backwards(fn, items, workers, on_result=None, costs=None):
        out = [{'metrics': {'rms_N': 1.0, 'first_contact_rms_N': 1.0, 'name': s},
                'series': {'name': s}} for s, _ in items]
        for item, r in reversed(list(zip(items, out))):
            on_result(item, r)
        return out

    monkeypatch.setattr(bench, 'parallel_map', backwards)
    report = teleop_bench(TeleopConfig(delay_s=0.2, duration_s=1.0), workers=2)
    assert list(report['schemes']) == list(report['series']) == list(SCHEMES)
    assert all(report['schemes'][s]['name'] == s == report['series'][s]['name']
               for s in SCHEMES)


@pytest.mark.xdist_group('teleop_200ms')  # one worker: the module fixture runs once
def test_predictor_beats_delayed_direct_feedback_at_200ms(at_200ms):
    s = at_200ms['schemes']
    # a short run: the first contact, felt through direct feedback until data arrive, weighs
    # more than in the 60 s default (5.7x there); after convergence the gap is much larger
    assert s['predictor']['rms_N'] < s['direct']['rms_N'] / 2.0  # 2.7x measured for this 12 s run
    assert s['predictor']['rms_after_convergence_N'] < s['direct']['rms_N'] / 10
    assert (
        0.1 < s['predictor']['converged_after_contact_s'] < 1.0
    )  # > the 0.4 s round trip minus the ramp
    assert s['predictor']['fallbacks'] == 0


@pytest.mark.xdist_group('teleop_200ms')  # one worker: the module fixture runs once
def test_passivity_layer_keeps_energy_nonnegative_and_direct_goes_active(at_200ms):
    s = at_200ms['schemes']
    assert s['direct']['observed_energy_min_J'] < -1e-3  # delayed feedback hands energy back
    for name in ('direct_passive', 'predictor_passive'):
        assert s[name]['observed_energy_min_J'] >= 0.0 and s[name]['energy_J'] == 0.0
        assert s[name]['passivity_active_steps'] > 0
    for name in SCHEMES:
        assert s[name]['finite'] and s[name]['peak_felt_N'] <= 50.0


def test_two_second_delay_stays_bounded_and_passive():
    cfg = TeleopConfig(delay_s=2.0, duration_s=14.0)
    for scheme in ('predictor', 'predictor_passive'):
        r = run_scheme(scheme, cfg)
        m, felt = r['metrics'], r['series']['felt_N']
        assert m['finite'] and np.all(felt >= 0.0)
        assert m['peak_felt_N'] < 2.0 * np.max(r['series']['true_N'])  # bounded: no runaway
        assert (
            m['updates'] >= 1 and m['converged_after_contact_s'] > 4.0
        )  # data need the 4 s round trip
        if scheme == 'predictor_passive':
            assert m['observed_energy_min_J'] >= 0.0


def test_same_seed_same_run():
    a = run_scheme('direct', TeleopConfig(delay_s=0.05, duration_s=3.0))
    b = run_scheme('direct', TeleopConfig(delay_s=0.05, duration_s=3.0))
    np.testing.assert_array_equal(a['series']['felt_N'], b['series']['felt_N'])


def test_cli_teleop_bench_writes_the_documented_json(tmp_path, capsys):
    out = tmp_path / 'tb.json'
    assert (
        cli(
            [
                'teleop-bench',
                '--delay-ms',
                '50',
                '--duration-s',
                '4',
                '--json',
                str(out),
                '--report',
                str(tmp_path / 'rep'),
            ]
        )
        == 0
    )
    doc = json.loads(out.read_text())
    assert doc['delay_ms'] == 50.0
    assert set(doc['schemes']) == set(SCHEMES)
    for m in doc['schemes'].values():
        assert {'rms_N', 'peak_N', 'energy_J'} <= set(m)
        assert all(
            isinstance(m[k], float) and math.isfinite(m[k])
            for k in ('rms_N', 'peak_N', 'energy_J')
        )
    assert (tmp_path / 'rep' / 'index.html').exists() and (
        tmp_path / 'rep' / 'teleop_forces_50ms.png'
    ).exists()
    assert 'predictor vs delayed direct feedback' in capsys.readouterr().out


def test_cli_rejects_a_negative_delay(capsys):
    assert cli(['teleop-bench', '--delay-ms', '-5']) == 2
    assert '--delay-ms' in capsys.readouterr().err


@pytest.mark.parametrize('args, named', [(['--tissue-stiffness', '0'], '--tissue-stiffness'),
                                         (['--prior-scale-range', '1.5', '0.5'],
                                          'prior_scale_range'),
                                         (['--prior-set', 'ecoflex-00-30'], 'prior_set')])
def test_cli_teleop_bench_names_a_bad_prior_or_tissue_option(args, named, capsys):
    assert cli(['teleop-bench', '--delay-ms', '200', *args]) == 2
    assert named in capsys.readouterr().err
