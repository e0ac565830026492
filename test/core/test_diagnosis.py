"""Diagnosis on data with hidden effects.

Diagnosis on data with hidden effects: each effect is found first and brings the error
to the noise; clean data gets no recommendation; two effects are found in turn; real
phantom data shows the convex failure of the linear model.
"""

import json
from pathlib import Path
import sys

import cli_run
import numpy as np
import pytest

from tissue_sim_ros.core.identification.diagnosis import (
    applicable_effects,
    diagnose,
    diagnose_iteratively,
    estimate_noise,
    failure_regions,
    protocol_limits,
    regions_cleared,
)
from tissue_sim_ros.core.identification.effects import EFFECTS, ModelSpec
from tissue_sim_ros.core.identification.synth import (
    seed_experiment_protocols,
    synthesize,
    TRUE_EFFECT_VALUES,
    true_parameters,
)
from tissue_sim_ros.core.io.experiment import Experiment


PHANTOM = Path(__file__).resolve().parents[2] / 'tissue_sim_ros' / 'data' / 'phantom'
# effects synth can hide in its own data (the others need specimen geometry or several
# specimens: tested below on data made for them)
SYNTH_EFFECTS = tuple(TRUE_EFFECT_VALUES)

# Varied cases: noise, protocol depth and the size of the hidden effect differ per effect.
CASES = {
    eid: (noise, depth, scale)
    for eid, noise, depth, scale in zip(
        SYNTH_EFFECTS,
        [0.003, 0.005, 0.004, 0.006, 0.003, 0.004, 0.005, 0.003, 0.004],
        [1.0, 0.9, 1.1, 1.0, 0.95, 1.05, 1.0, 0.9, 1.1],
        [1.0, 1.2, 0.8, 1.1, 0.9, 1.2, 0.8, 1.1, 0.9],
    )
}


def _base_for(effect):
    return ModelSpec('maxwell' if effect == 'residual_stress' else 'wiechert-linear')


@pytest.mark.parametrize('effect', SYNTH_EFFECTS)
def test_hidden_effect_is_recommended_first_and_closes_the_gap(effect):
    noise, depth_scale, scale = CASES[effect]
    base = _base_for(effect)
    truth_spec = base.plus(effect)
    sizes = {k: scale for k in TRUE_EFFECT_VALUES[effect] if k not in ('kappa3',)}
    truth = true_parameters(
        truth_spec,
        scale={k: v for k, v in sizes.items() if k in truth_spec.build().parameter_names},
    )
    data, _ = synthesize(
        truth_spec,
        noise_N=noise,
        seed=SYNTH_EFFECTS.index(effect),
        params=truth,
        protocols=seed_experiment_protocols(depth_scale),
    )
    d = diagnose(base, data, starts=2)
    assert d.noise_N == pytest.approx(noise, rel=0.15)
    assert d.recommended == effect, d.explanation
    assert d.candidates[0]['effect'] == effect
    assert d.candidates[0]['rmse_N'] <= 1.3 * noise
    assert effect in d.explanation and EFFECTS[effect].title in d.explanation


@pytest.mark.parametrize(
    'base_name,noise,seed', [('wiechert-linear', 0.004, 21), ('wiechert-nonlinear', 0.008, 22)]
)
def test_clean_data_gets_no_recommendation(base_name, noise, seed):
    base = ModelSpec(base_name)
    data, _ = synthesize(base, noise_N=noise, seed=seed)
    d = diagnose(base, data, starts=2)
    assert d.recommended is None, d.explanation
    assert 'consistent with noise' in d.explanation
    assert d.baseline.rmse_N <= 1.1 * noise


def test_two_hidden_effects_are_found_one_after_the_other():
    base = ModelSpec('wiechert-linear')
    data, _ = synthesize(
        base.plus('progressive_stiffness').plus('sensor_lag'), noise_N=0.004, seed=8
    )
    rounds = diagnose_iteratively(base, data, starts=2)
    found = [r.recommended for r in rounds]
    assert found[:2] in (
        ['progressive_stiffness', 'sensor_lag'],
        ['sensor_lag', 'progressive_stiffness'],
    )
    assert found[-1] is None
    rmse = [r.baseline.rmse_N for r in rounds]
    assert rmse[0] > rmse[1] > rmse[2] and rmse[2] <= 1.3 * 0.004


def _bumped(n, spans, size=1.0):
    """Return zeros with a bump of ``size`` N over each (start, stop) sample span."""
    r = np.zeros(n)
    for i, j in spans:
        r[i:j] = size
    return r


def test_a_region_is_cleared_exactly_when_no_region_of_the_candidate_overlaps_it():
    t = np.arange(400) * 0.01
    exps = [Experiment('S', name, 0, t, np.minimum(t, 2.0) * 1e-3, np.zeros(400))
            for name in ('a', 'b')]
    base = [_bumped(400, [(50, 100), (200, 260)]), _bumped(400, [(300, 360)])]
    failures = [f for e, r in zip(exps, base) for f in failure_regions(e, r, 0.05)]
    # a moving mean of 25 samples widens each bump by 11 samples before and 10 after
    assert [(f['experiment'], f['t_start_s'], f['t_end_s']) for f in failures] == [
        ('S/a', pytest.approx(0.39), pytest.approx(1.10)),
        ('S/a', pytest.approx(1.89), pytest.approx(2.70)),
        ('S/b', pytest.approx(2.89), pytest.approx(3.70))]
    # the candidate's region from 2.70 s shares one sample with a's second: not cleared
    kept = [_bumped(400, [(50, 100), (281, 320)]), base[1]]
    assert regions_cleared(failures, exps, kept, 0.05) == []
    # from 2.71 s it shares none; b's region lies where a's candidate region is, but in
    # another experiment, and b's own candidate region lies where a's first was
    moved = [_bumped(400, [(282, 330)]), _bumped(400, [(50, 100)])]
    assert regions_cleared(failures, exps, moved, 0.05) == failures
    # a repeated label: the candidate regions of both experiments that bear it count
    twins = [exps[0], Experiment('S', 'a', 1, t, exps[0].depth_m, np.zeros(400))]
    assert regions_cleared(failures[:2], twins, [_bumped(400, []), base[0]], 0.05) == []
    assert regions_cleared(failures[:2], twins, [base[0], _bumped(400, [])], 0.05) == []


def test_noise_estimate_ignores_smooth_signal():
    base = ModelSpec('wiechert-linear')
    for noise in (0.001, 0.01):
        data, _ = synthesize(base.plus('progressive_stiffness'), noise_N=noise, seed=3)
        assert estimate_noise(data) == pytest.approx(noise, rel=0.1)


def test_phantom_linear_model_fails_with_convex_residual_and_the_fix_cuts_the_error():
    from tissue_sim_ros.core.io.phantom import read_phantom_folder

    data = read_phantom_folder(PHANTOM / 'EF30_0T', every=4)[:2]
    d = diagnose(ModelSpec('wiechert-linear'), data, starts=2)
    # convex: residual vs depth curves upward (model too stiff mid-range, too soft at depth)
    for e, r in zip(data, d.baseline.residuals):
        curvature = np.polyfit(e.depth_m / e.depth_m.max(), r, 2)[0]
        assert curvature > 0.0
    assert d.recommended is not None
    best = d.candidates[0]
    factor = d.baseline.rmse_N / best['rmse_N']
    print(
        f'\nphantom EF30_0T: wiechert-linear RMSE {d.baseline.rmse_N:.2f} N -> +{best["effect"]} '
        f'{best["rmse_N"]:.2f} N (factor {factor:.1f})'
    )
    assert factor > 3.0


def test_cli_contract(tmp_path):
    csv = tmp_path / 'd.csv'
    cli = [sys.executable, '-m', 'tissue_sim_ros.cli']
    r = cli_run.run(
        cli
        + [
            'synth',
            '--model',
            'wiechert-linear',
            '--hidden-effect',
            'force_bias',
            '--noise',
            '0.004',
            '--out',
            str(csv),
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0, r.stderr
    assert csv.read_text().splitlines()[0] == 'specimen,experiment,time_s,depth_m,force_N'
    out = tmp_path / 'fit.json'
    r = cli_run.run(
        cli
        + [
            'fit',
            str(csv),
            '--model',
            'wiechert-linear',
            '--add',
            'force_bias',
            '--json',
            str(out),
            '--quiet',
            '--check-optimum',
            '4',
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0, r.stderr
    doc = json.loads(out.read_text())
    assert {'rmse_N', 'per_experiment', 'params'} <= set(doc) and 'bias' in doc['params']
    assert doc['rmse_N'] < 0.0052
    # the default starts ("auto") and the check of the optimum, in the JSON and printed
    assert doc['starts']['run'] >= 3 and doc['starts']['at_best'] >= 2
    check = doc['optimum_check']
    assert check['is_optimum'] and check['starts']['run'] >= 4 and check['ratio'] <= 1.01
    assert 'optimum check: the reported optimum is the best found' in r.stdout
    bad = cli_run.run(cli + ['fit', str(csv), '--starts', '0'], capture_output=True,
                      text=True, timeout=60)
    assert bad.returncode == 2 and "starts '0': expected an integer >= 1 or 'auto'" in bad.stderr
    out = tmp_path / 'diag.json'
    r = cli_run.run(
        cli
        + [
            'diagnose',
            str(csv),
            '--model',
            'wiechert-linear',
            '--json',
            str(out),
            '--report',
            str(tmp_path / 'rep'),
            '--starts',
            '2',
        ],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert r.returncode == 0, r.stderr
    doc = json.loads(out.read_text())
    assert {'baseline', 'noise_N', 'failures', 'candidates', 'recommended'} <= set(doc)
    assert 'rmse_N' in doc['baseline'] and doc['recommended'] == 'force_bias'
    assert {'effect', 'rmse_N', 'cv_rmse_N', 'delta_bic'} <= set(doc['candidates'][0])
    assert (tmp_path / 'rep' / 'index.html').is_file() and (
        tmp_path / 'rep' / 'round0_fit.png'
    ).is_file()
    # the candidate table shows the held-out check: error and the block-by-block t
    assert 'cv_improvement_t' in (tmp_path / 'rep' / 'index.html').read_text()
    assert 'fitting wiechert-linear' in r.stdout  # progress shown unless --quiet


def _candidate(cv_rmse_N):
    return {
        'effect': 'contact_offset',
        'rmse_N': 0.0044,
        'cv_rmse_N': cv_rmse_N,
        'delta_bic': -4854.2,
        'systematic_removed': 0.94,
        'regions_cleared': 12,
        'regions_cleared_where': ['a loading'],
    }


def test_held_out_gate_refuses_strong_evidence_that_predicts_left_out_data_worse():
    """The held-out gate refuses strong dBIC evidence that predicts left-out data worse.

    The gate on its own: a candidate with a huge dBIC but a worse held-out error is not
    recommended, and the verdict says which check failed (no "not significant" beside dBIC -4854).
    """
    from types import SimpleNamespace

    from tissue_sim_ros.core.identification.diagnosis import _recommend

    base, spec, failures = SimpleNamespace(rmse_N=0.031), ModelSpec('wiechert-linear'), [{}] * 12
    recommended, why = _recommend(spec, base, 0.0041, failures, [_candidate(0.035)], 0.020)
    assert recommended is None
    assert 'held-out' in why and '-4854.2' in why and 'significantly' not in why
    recommended, why = _recommend(spec, base, 0.0041, failures, [_candidate(0.010)], 0.020)
    assert recommended == 'contact_offset' and 'held-out prediction error 0.01 N vs 0.02 N' in why


def test_phantom_limits_are_computed_declared_and_not_tried():
    # loading-only ramps at one rate: relaxation, rate dependence and sensor dynamics leave
    # no signature the fitted base cannot absorb (computed, each with its figure); they
    # are reported with the experiment that would show them, and not tried or recommended;
    # repeated loadings make damage testable
    from tissue_sim_ros.core.io.phantom import read_phantom_folder

    data = read_phantom_folder(PHANTOM / 'EF30_0T', every=8)
    assert [e.label for e in data] == ['EF30_0T_A/A1', 'EF30_0T_A/A2', 'EF30_0T_B/B1']
    assert [e.index_in_specimen for e in data] == [0, 1, 0]
    spec = ModelSpec('wiechert-linear', ('progressive_stiffness',))
    d = diagnose(spec, data, effects=None, starts=1)
    limits = d.not_identifiable
    assert set(limits) == {'viscous_part', 'extra_relaxation', 'rate_dependent_damping',
                           'sensor_lag'}  # residual_stress: the spec already has k0
    assert 'rates' in limits['rate_dependent_damping']
    for k in ('extra_relaxation', 'rate_dependent_damping', 'sensor_lag'):
        assert 'expected dBIC' in limits[k] and not d.identifiability[k].identifiable
    assert d.identifiability['damage_softening'].identifiable
    tried = {c['effect'] for c in d.candidates}
    assert not tried & set(limits) and 'damage_softening' in tried
    assert not set(applicable_effects(spec, data, limits=limits)) & set(limits)
    assert d.recommended not in limits
    assert 'Not identifiable from these data' in d.explanation
    assert d.to_json()['not_identifiable'] == limits
    assert protocol_limits(spec, data) == {'viscous_part': limits['viscous_part']}


def test_strong_bic_for_a_change_of_nothing_is_not_recommended():
    # a residual 30x the noise and correlated: BIC calls any small change "very strong";
    # an effect that removes < 5 % of the systematic residual and clears no region is not
    # recommended (switching this gate off must fail here), one that removes more is
    from types import SimpleNamespace

    from tissue_sim_ros.core.identification.diagnosis import _recommend

    base = SimpleNamespace(rmse_N=0.677)
    cand = {'effect': 'contact_offset', 'rmse_N': 0.675, 'delta_bic': -44.3, 'cv_rmse_N': 0.767,
            'systematic_removed': 0.004, 'regions_cleared': 0, 'regions_cleared_where': []}
    spec = ModelSpec('wiechert-linear', ('progressive_stiffness',))
    rec, why = _recommend(spec, base, 0.0204, [{'experiment': 'x'}], [cand], 0.768)
    assert rec is None and 'removes only 0.4 %' in why and 'not recommended' in why
    rec, _ = _recommend(spec, base, 0.0204, [{'experiment': 'x'}],
                        [dict(cand, systematic_removed=0.3)], 0.768)
    assert rec == 'contact_offset'


def _ar1(rng, n, sigma, rho):
    """AR(1) sensor noise of standard deviation sigma and lag-1 correlation rho."""
    w = rng.normal(0.0, sigma * np.sqrt(1.0 - rho**2), n)
    e = np.empty(n)
    e[0] = rng.normal(0.0, sigma)
    for i in range(1, n):
        e[i] = rho * e[i - 1] + w[i]
    return e


@pytest.mark.parametrize('rho', [0.0, 0.5, 0.7])
def test_coloured_noise_is_measured_from_the_data_under_a_moving_signal(rho):
    from tissue_sim_ros.core.identification.diagnosis import coloured_noise, estimate_noise
    from tissue_sim_ros.core.io.experiment import Experiment

    rng = np.random.default_rng(int(rho * 10))
    t = np.linspace(0.0, 80.0, 5000)
    signal = 0.5 * np.sin(t / 5.0) + 0.01 * t + 0.2 * np.minimum(t, 20.0)
    data = [Experiment('s', f'e{i}', i, t, 1e-4 * t, signal + _ar1(rng, t.size, 0.003, rho))
            for i in range(4)]
    sigma, got = coloured_noise(data)
    assert sigma == pytest.approx(0.003, rel=0.15)
    assert got == pytest.approx(rho, abs=0.1)
    if rho >= 0.5:  # what the white-noise estimate misses
        assert estimate_noise(data) < 0.8 * 0.003


@pytest.mark.parametrize('seed, rho', [(1, 0.6), (2, 0.7), (3, 0.85)])
def test_no_discovery_on_clean_data_with_coloured_noise(seed, rho):
    base = ModelSpec('wiechert-linear')
    data, _ = synthesize(base, noise_N=0.0, seed=seed)
    rng = np.random.default_rng(seed)
    data = [e.with_force(e.force_N + _ar1(rng, e.force_N.size, 0.003, rho)) for e in data]
    d = diagnose(base, data, starts=2)
    assert d.recommended is None, d.explanation
    assert d.noise_rho == pytest.approx(rho, abs=0.15)
    # measured: within 30 % up to rho 0.7; beyond, the running median takes the slow part
    # of the noise for signal and the level comes out high (never low: no false discovery)
    assert d.noise_N == pytest.approx(0.003, rel=0.3 if rho <= 0.7 else 0.5)
    assert 'Noise is coloured' in d.explanation and 'consistent with noise' in d.explanation


@pytest.mark.parametrize('effect', ['lateral_tension', 'progressive_stiffness'])
def test_hidden_effect_found_through_coloured_noise(effect):
    base = ModelSpec('wiechert-linear')
    truth_spec = base.plus(effect)
    data, _ = synthesize(truth_spec, noise_N=0.0, seed=5)
    rng = np.random.default_rng(5)
    data = [e.with_force(e.force_N + _ar1(rng, e.force_N.size, 0.003, 0.7)) for e in data]
    d = diagnose(base, data, starts=2)
    assert d.recommended == effect, d.explanation
    assert d.candidates[0]['rmse_N'] <= 1.3 * 0.003


def test_a_simpler_form_is_kept_unless_the_richer_one_predicts_consistently_better():
    # force_bias:drift nests force_bias: with the same held-out blocks won by chance the
    # constant is kept (and said so); with a consistent gain the drift stays first
    from tissue_sim_ros.core.identification.diagnosis import (
        _prefer_simpler_form, HeldOut, simpler_forms)

    drift = {'effect': 'force_bias:drift', 'delta_bic': -60.0, 'params': {'a': 1, 'b': 2}}
    const = {'effect': 'force_bias', 'delta_bic': -50.0, 'params': {'a': 1}}
    other = {'effect': 'contact_offset', 'delta_bic': -40.0, 'params': {'a': 1}}
    weak = {'effect': 'force_bias', 'delta_bic': -5.0, 'params': {'a': 1}}
    cands = [drift, const, other]
    assert simpler_forms(drift, cands) == [const]
    assert simpler_forms(drift, [drift, weak, other]) == []  # not significant: no rival
    rng = np.random.default_rng(1)
    blocks = 1e-5 * (1.0 + rng.random(40))
    noisy = blocks + 1e-7 * rng.normal(size=40)  # wins and loses blocks alike
    held = {'force_bias': HeldOut(float(np.sqrt(blocks.mean())), blocks),
            'force_bias:drift': HeldOut(float(np.sqrt(noisy.mean())), noisy)}
    out, note = _prefer_simpler_form(cands, [const], held)
    assert out[0] is const and set(map(id, out)) == set(map(id, cands))
    assert 'Simpler form kept: force_bias over force_bias:drift' in note
    better = 0.8 * blocks  # every block 20 % lower: consistent and large
    held['force_bias:drift'] = HeldOut(float(np.sqrt(better.mean())), better)
    out, note = _prefer_simpler_form(cands, [const], held)
    assert out[0] is drift and note == ''


def test_only_candidates_that_could_still_reach_the_best_are_refined():
    """Refined: every form of the coarse-stage best's effect, and what is near it.

    Near: within REFINE_BEHIND_BIC on the diagnosis' BIC scale; the rest keep their
    coarse-stage fit.
    """
    from types import SimpleNamespace

    from tissue_sim_ros.core.identification.diagnosis import (
        refined_candidates,
        REFINE_BEHIND_BIC,
    )

    gap = REFINE_BEHIND_BIC
    coarse = {'sensor_lag': -50_000.0, 'sensor_lag:second': -50_000.0 + 3 * gap,
              'force_bias': -50_000.0 + gap, 'contact_offset': -50_000.0 + gap + 1.0,
              'lateral_tension': -50_000.0 + 1.5 * gap}
    fits = {e: SimpleNamespace(bic=b) for e, b in coarse.items()}
    assert refined_candidates(fits, 1.0) == ['sensor_lag', 'sensor_lag:second', 'force_bias']
    # coloured noise: BIC differences count on (1 - rho) / (1 + rho) of the samples
    assert refined_candidates(fits, 0.5) == list(coarse)
