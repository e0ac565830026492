"""Link emulation: distributions (KS tests), correlation, loss models, order, seeds, traces."""

import math

import numpy as np
import pytest
from scipy import stats

from tissue_sim_ros.core.runtime.latency import (
    LatencyConfig,
    LatencyError,
    LatencyProcess,
    load_delay_trace,
)


N = 4000


def delays(cfg, n=N, spacing_s=1e-3):
    proc = LatencyProcess(cfg)
    out = [proc.on_message(i * spacing_s) for i in range(n)]
    return proc, out


def jitter_values(dist, j=0.01, seed=3, n=N):
    cfg = LatencyConfig(
        delay_s=1.0, jitter_s=j, jitter_distribution=dist, preserve_order=False, seed=seed
    )
    _, out = delays(cfg, n)
    return np.array([d.delay_s for d in out]) - 1.0


@pytest.mark.parametrize(
    'dist,frozen',
    [
        ('uniform', stats.uniform(loc=-0.01, scale=0.02)),
        ('normal', stats.norm(loc=0.0, scale=0.01)),
        (
            'pareto',
            stats.pareto(b=3.0, loc=-1.5 * 0.01 / math.sqrt(0.75), scale=0.01 / math.sqrt(0.75)),
        ),
    ],
)
def test_jitter_matches_requested_distribution(dist, frozen):
    x = jitter_values(dist)
    assert stats.kstest(x, frozen.cdf).pvalue > 1e-3
    # and is *not* one of the other distributions (the test can fail)
    other = stats.norm(0, 0.01) if dist != 'normal' else stats.uniform(-0.01, 0.02)
    assert stats.kstest(x, other.cdf).pvalue < 1e-6


def test_paretonormal_is_the_documented_mixture():
    x = jitter_values('paretonormal', seed=11)
    rng = np.random.default_rng(0)
    par = ((rng.pareto(3.0, 50000) + 1.0) - 1.5) / math.sqrt(0.75)
    ref = 0.01 * (0.25 * rng.standard_normal(50000) + 0.75 * par) / math.sqrt(0.25**2 + 0.75**2)
    assert stats.ks_2samp(x, ref).pvalue > 1e-3
    assert np.std(x) == pytest.approx(0.01, rel=0.1)
    assert stats.skew(x) > 0.5  # heavy right tail


def test_jitter_correlation_is_ar1_and_keeps_variance():
    cfg = LatencyConfig(
        delay_s=1.0,
        jitter_s=0.01,
        jitter_distribution='normal',
        jitter_correlation=0.8,
        preserve_order=False,
        seed=5,
    )
    _, out = delays(cfg, 20000)
    x = np.array([d.delay_s for d in out]) - 1.0
    assert np.corrcoef(x[:-1], x[1:])[0, 1] == pytest.approx(0.8, abs=0.03)
    assert np.std(x) == pytest.approx(0.01, rel=0.1)


def test_seed_reproduces_exact_sequence():
    cfg = LatencyConfig(
        delay_s=0.15,
        jitter_s=0.02,
        jitter_distribution='paretonormal',
        jitter_correlation=0.5,
        ge_p=0.01,
        ge_r=0.2,
        ge_loss_bad=0.8,
        duplicate_probability=0.01,
        seed=42,
    )
    _, a = delays(cfg, 2000)
    _, b = delays(cfg, 2000)
    assert a == b
    _, c = delays(LatencyConfig(**{**cfg.__dict__, 'seed': 43}), 2000)
    assert a != c


def test_preserve_order_never_overtakes_and_reorder_does():
    base = {'delay_s': 0.05, 'jitter_s': 0.02, 'jitter_distribution': 'normal', 'seed': 1}
    _, kept = delays(LatencyConfig(**base, preserve_order=True))
    rel = [d.release_s[0] for d in kept]
    assert all(b >= a for a, b in zip(rel, rel[1:]))
    assert all(d.delay_s >= 0 for d in kept)
    _, free = delays(LatencyConfig(**base, preserve_order=False))
    rel = [d.release_s[0] for d in free]
    assert sum(b < a for a, b in zip(rel, rel[1:])) > 100


def test_bernoulli_loss_rate_and_correlation():
    proc, out = delays(LatencyConfig(loss_probability=0.2, loss_correlation=0.6, seed=9), 40000)
    lost = np.array([d.dropped for d in out], dtype=float)
    assert lost.mean() == pytest.approx(0.2, abs=0.015)
    assert np.corrcoef(lost[:-1], lost[1:])[0, 1] == pytest.approx(0.6, abs=0.03)
    assert proc.dropped == int(lost.sum()) and proc.released == len(out) - proc.dropped


def test_gilbert_elliott_bursts():
    p, r, lg, lb = 0.02, 0.25, 0.01, 0.9
    _, out = delays(LatencyConfig(ge_p=p, ge_r=r, ge_loss_good=lg, ge_loss_bad=lb, seed=4), 60000)
    lost = np.array([d.dropped for d in out], dtype=float)
    pi_bad = p / (p + r)
    assert lost.mean() == pytest.approx(pi_bad * lb + (1 - pi_bad) * lg, rel=0.1)
    # bursty: losses cluster far more than independent losses would
    assert np.corrcoef(lost[:-1], lost[1:])[0, 1] > 0.4


def test_all_or_nothing_loss_and_duplication():
    _, none = delays(LatencyConfig(loss_probability=0.0), 500)
    assert not any(d.dropped for d in none)
    _, all_ = delays(LatencyConfig(loss_probability=1.0), 500)
    assert all(d.dropped and d.release_s == () for d in all_)
    proc, dup = delays(LatencyConfig(duplicate_probability=0.1, seed=2), 20000)
    frac = np.mean([d.duplicated for d in dup])
    assert frac == pytest.approx(0.1, abs=0.01)
    assert all(len(d.release_s) == (2 if d.duplicated else 1) for d in dup)
    assert proc.released == len(dup) + proc.duplicated


def test_delay_trace(tmp_path):
    p = tmp_path / 'trace.csv'
    p.write_text('time_s,delay_s\n0,0.1\n1,0.3\n2,0.3\n')
    times, values = load_delay_trace(p)
    proc = LatencyProcess(LatencyConfig(delay_s=0.01, trace_times_s=times, trace_delays_s=values))
    d = [proc.on_message(10.0 + t).delay_s for t in (0.0, 0.5, 1.0, 5.0)]
    np.testing.assert_allclose(d, [0.11, 0.21, 0.31, 0.31])


@pytest.mark.parametrize(
    'text,needle',
    [
        ('t,d\n0,1\n', "header must be 'time_s,delay_s'"),
        ('time_s,delay_s\n0,0.1\n0,0.2\n', 'trace.csv:3: time_s 0.0 does not increase'),
        ('time_s,delay_s\n0,-1\n', 'trace.csv:2: values must be finite and delay_s >= 0'),
        ('time_s,delay_s\n0,x\n', 'trace.csv:2: expected two numbers'),
    ],
)
def test_bad_trace(tmp_path, text, needle):
    p = tmp_path / 'trace.csv'
    p.write_text(text)
    with pytest.raises(LatencyError, match=needle):
        load_delay_trace(p)


@pytest.mark.parametrize(
    'kw,needle',
    [
        ({'delay_s': -1.0}, 'delay_s = -1.0 is out of range'),
        ({'loss_probability': 1.5}, 'loss_probability = 1.5'),
        (
            {'jitter_distribution': 'cauchy'},
            'expected one of uniform, normal, pareto, paretonormal',
        ),
        ({'jitter_correlation': 1.0}, 'jitter_correlation = 1.0 is out of range'),
    ],
)
def test_bad_config(kw, needle):
    with pytest.raises(LatencyError, match=needle):
        LatencyConfig(**kw)
    with pytest.raises(LatencyError, match='unknown link parameter'):
        LatencyConfig.from_mapping({'dealy_s': 1.0})
