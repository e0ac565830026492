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


def jitter_values(dist, j=0.01, seed=3, n=N, model='per_message'):
    """Jitter draws; the time model sampled 10 correlation times apart (independent draws)."""
    cfg = LatencyConfig(
        delay_s=1.0, jitter_s=j, jitter_distribution=dist, preserve_order=False, seed=seed,
        jitter_model=model, jitter_correlation_s=0.01,
    )
    _, out = delays(cfg, n, spacing_s=1e-3 if model == 'per_message' else 0.1)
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
@pytest.mark.parametrize('model', ['per_message', 'time'])
def test_jitter_matches_requested_distribution(dist, frozen, model):
    x = jitter_values(dist, model=model)
    assert stats.kstest(x, frozen.cdf).pvalue > 1e-3
    # and is *not* one of the other distributions (the test can fail)
    other = stats.norm(0, 0.01) if dist != 'normal' else stats.uniform(-0.01, 0.02)
    assert stats.kstest(x, other.cdf).pvalue < 1e-6


@pytest.mark.parametrize('model', ['per_message', 'time'])
def test_paretonormal_is_the_documented_mixture(model):
    # 40 000 draws: the sample sd of this heavy tail (shape-3 Pareto: no fourth moment)
    # scatters by ~8 % at 4 000 (measured over 8 seeds), ~5 % at 40 000
    x = jitter_values('paretonormal', seed=11, model=model, n=40000)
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
        jitter_model='per_message',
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


@pytest.mark.parametrize('model', ['per_message', 'time'])
def test_preserve_order_never_overtakes_and_reorder_does(model):
    base = {'delay_s': 0.05, 'jitter_s': 0.02, 'jitter_distribution': 'normal', 'seed': 1,
            'jitter_model': model, 'jitter_correlation_s': 0.02}
    proc, kept = delays(LatencyConfig(**base, preserve_order=True))
    rel = [d.release_s[0] for d in kept]
    assert len(rel) == N and all(b >= a for a, b in zip(rel, rel[1:]))
    assert all(d.delay_s >= 0 for d in kept)
    _, free = delays(LatencyConfig(**base, preserve_order=False))
    rel = [d.release_s[0] for d in free]
    overtaken = sum(b < a for a, b in zip(rel, rel[1:]))
    # per message, jitter reorders (netem); in time, never: the path falls at most
    # jitter_max_fall (0.25) s per s, so releases stay in order and at least 3/4 of the arrival
    # spacing apart, even with this much jitter for its correlation time (uncapped, the
    # path would fall faster than time a quarter of the time)
    if model == 'per_message':
        assert overtaken > 100
    else:
        assert overtaken == 0 and proc.held_back == 0
        assert np.min(np.diff(rel)) >= 0.75e-3 * (1 - 1e-4)  # the fall is tabulated
    assert proc.held_back >= overtaken  # each message that would overtake is held back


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


def _rank_autocorrelation_by_quadrature(s):
    """Return the draining path's rank autocorrelation at lag s / rate, by quadrature.

    Derived independently of the code: u(t) = expit(max(l0 - s, M)) where M, the best of
    the jumps after 0 drained to t, has P(M <= m) = (1 + e^(-m-s)) / (1 + e^-m); u is
    uniform, so the correlation is 12 E[u0 u(t)] - 3.
    """
    from scipy import integrate
    from scipy.special import expit

    def cdf(m):
        return (1 + math.exp(-m - s)) / (1 + math.exp(-m))

    def density(m):
        return math.exp(-m) * (1 - math.exp(-s)) / (1 + math.exp(-m)) ** 2

    def mean_u_given(a):
        tail, _ = integrate.quad(lambda m: expit(m) * density(m), a, np.inf, limit=200)
        return expit(a) * cdf(a) + tail

    val, _ = integrate.quad(
        lambda l0: expit(l0) * (1 - expit(l0)) * expit(l0) * mean_u_given(l0 - s), -50, 50,
        limit=200)
    return 12 * val - 3


def test_drain_constant_is_the_lag_of_rank_autocorrelation_one_over_e():
    from scipy.optimize import brentq

    from tissue_sim_ros.core.runtime.latency import RANK_CORRELATION_LAG

    root = brentq(lambda s: _rank_autocorrelation_by_quadrature(s) - math.exp(-1), 0.5, 3.0,
                  xtol=1e-11)
    assert RANK_CORRELATION_LAG == pytest.approx(root, abs=1e-8)


def test_the_draining_path_is_uniform_in_u_has_the_stated_autocorrelation_and_never_falls_fast():
    """The time model's path against figures computed without it.

    Marginal: u = expit(l) uniform (KS on samples 10 tau apart). Autocorrelation: the
    quadrature above at several lags, sampled at two rates. Path: the same at 1 kHz and at
    10 Hz (a function of the seed, not of the sampling); between jumps l falls at exactly
    the rate; it never falls faster.
    """
    from scipy import stats
    from scipy.special import expit

    from tissue_sim_ros.core.runtime.latency import DrainingDelayPath

    tau = 0.05
    path = DrainingDelayPath(tau, np.random.default_rng(1))
    u = expit([path.log_odds(t) for t in np.arange(0.0, 4000 * tau, 10 * tau)])
    assert stats.kstest(u, 'uniform').pvalue > 1e-3
    for spacing in (0.005, 0.02):
        path = DrainingDelayPath(tau, np.random.default_rng(2))
        u = expit([path.log_odds(t) for t in np.arange(0.0, 3000.0, spacing)])
        for lag_s in (0.02, 0.05, 0.1, 0.2):
            k = round(lag_s / spacing)
            rho = np.corrcoef(u[:-k], u[k:])[0, 1]
            want = _rank_autocorrelation_by_quadrature(k * spacing * path.rate_per_s)
            assert rho == pytest.approx(want, abs=0.03), (spacing, lag_s)
        if spacing == 0.005:
            assert np.corrcoef(u[:-10], u[10:])[0, 1] == pytest.approx(math.exp(-1), abs=0.03)
    fast, slow = (DrainingDelayPath(tau, np.random.default_rng(3)) for _ in range(2))
    t_fast = np.arange(0.0, 20.0, 1e-3)
    l_fast = np.array([fast.log_odds(t) for t in t_fast])
    l_slow = np.array([slow.log_odds(t) for t in t_fast[::100]])
    np.testing.assert_allclose(l_slow, l_fast[::100], atol=1e-9)
    step = np.diff(l_fast)
    assert step.min() == pytest.approx(-fast.rate_per_s * 1e-3, rel=1e-6)  # falls at the rate
    assert np.mean(step > 0) == pytest.approx(fast.rate_per_s * 1e-3 / 2, rel=0.3)  # jumps


def _configured_jitter_quantile(dist, q, j):
    """Return the configured jitter's q-quantile (s), from scipy (paretonormal sampled)."""
    from scipy import stats

    pareto = stats.pareto(3.0)
    p_mean, p_sd = pareto.mean(), pareto.std()
    if dist == 'uniform':
        return j * (2 * q - 1)
    if dist == 'normal':
        return j * stats.norm.ppf(q)
    if dist == 'pareto':
        return j * (pareto.ppf(q) - p_mean) / p_sd
    rng = np.random.default_rng(0)
    tail = (pareto.rvs(400_000, random_state=rng) - p_mean) / p_sd
    x = 0.25 * rng.standard_normal(400_000) + 0.75 * tail
    return j * np.quantile(x / math.hypot(0.25, 0.75), q)


@pytest.mark.parametrize('dist', ['uniform', 'normal', 'pareto', 'paretonormal'])
@pytest.mark.parametrize('j,tau', [(0.005, 0.01), (0.02, 0.1)], ids=['5ms-10ms', '20ms-100ms'])
def test_time_model_delivers_the_configured_delay_at_any_message_rate_with_order_kept(
        dist, j, tau):
    """10 Hz to 2 kHz, order kept: the receiver sees the configured link.

    Every distribution: the path (order not kept) has the configured p50 and p90 within
    10 % of the jitter's sd and p99 within 10 %, and with the order kept the mean is the
    configured 150 ms within 2 % with no message held back (the path's falls are capped at
    a quarter of time's speed, so keeping the order costs nothing). Light tails (uniform,
    normal), with the order kept: the sd within 10 %, the p99 within 10 % of the jitter's
    p99, the rank autocorrelation at lag tau 1/e where the cap does not bind. (A heavy
    tail's sd is no stable statistic: shape-3 Pareto has no fourth moment, so its quantiles
    are checked.) The per-message model of the same link, for contrast, delivers a mean that
    grows with the rate.
    """
    want_sd = j / math.sqrt(3.0) if dist == 'uniform' else j
    # the path is a function of the seed, not of the sampling (test above): its marginal is
    # checked once, sampled sparsely over 20 000 correlation times
    free = LatencyConfig(delay_s=0.15, jitter_s=j, jitter_distribution=dist,
                         jitter_correlation_s=tau, seed=7, preserve_order=False)
    path = np.array([o.delay_s for o in delays(free, 20000, spacing_s=tau)[1]]) - 0.15
    for q in (0.5, 0.9, 0.99):
        want = _configured_jitter_quantile(dist, q, j)
        tol = 0.1 * abs(want) if q == 0.99 else 0.1 * want_sd
        assert np.quantile(path, q) == pytest.approx(want, abs=tol), q
    for rate in (10, 100, 1000, 2000):
        # >= 500 correlation times at every rate (the p99 of a light tail within 10 %)
        n = int(min(300.0, max(500 * tau, 1e5 / rate)) * rate)
        cfg = LatencyConfig(delay_s=0.15, jitter_s=j, jitter_distribution=dist,
                            jitter_correlation_s=tau, seed=7)
        proc, out = delays(cfg, n, spacing_s=1.0 / rate)
        d = np.array([o.delay_s for o in out])
        rel = np.array([o.release_s[0] for o in out])
        assert np.all(np.diff(rel) >= 0)  # the order is kept
        assert d.mean() == pytest.approx(0.15, rel=0.02), (rate, d.mean())
        assert proc.held_back == 0  # the path never falls faster than time: nothing waits
        if dist in ('uniform', 'normal'):
            assert np.std(d) == pytest.approx(want_sd, rel=0.1), (rate, np.std(d))
            p99 = _configured_jitter_quantile(dist, 0.99, j)
            assert np.quantile(d, 0.99) - 0.15 == pytest.approx(p99, rel=0.1), rate
            k = round(tau * rate)
            if k >= 1:
                rho = stats_spearman(d[:-k], d[k:])
                # uncapped (the fall never reaches jitter_max_fall): 1/e at tau; capped
                # (5 ms jitter at 10 ms correlation), the path stays correlated longer
                capped = tau < (4.06 if dist == 'normal' else 3.24) * j
                if capped:
                    assert rho > math.exp(-1) - 0.03, (rate, rho)
                else:
                    assert rho == pytest.approx(math.exp(-1), abs=0.08), (rate, rho)
    per_message = LatencyConfig(delay_s=0.15, jitter_s=j, jitter_distribution=dist,
                                jitter_model='per_message', seed=7)
    slow = np.mean([o.delay_s for o in delays(per_message, 3000, 0.1)[1]])
    fast = np.mean([o.delay_s for o in delays(per_message, 20000, 1e-3)[1]])
    assert fast > slow + j / 4  # the per-message model's rate dependence, shown


def stats_spearman(a, b):
    from scipy import stats

    return stats.spearmanr(a, b).statistic


def test_live_parameter_change_keeps_the_time_models_path():
    """A process reconfigured with the same correlation time continues its path."""
    cfg = LatencyConfig(delay_s=0.1, jitter_s=0.02, jitter_distribution='normal', seed=4)
    a = LatencyProcess(cfg)
    d_before = [a.on_message(i * 1e-3).delay_s for i in range(500)]
    b = a.reconfigured(LatencyConfig(**{**cfg.__dict__, 'delay_s': 0.2}))
    assert (b.seq, b.received) == (500, 500)
    d_after = b.on_message(0.5).delay_s
    assert d_after - 0.1 == pytest.approx(d_before[-1], abs=0.003)


def test_rate_sends_one_message_at_a_time_at_the_bandwidth():
    """Rate (netem), its defining property: a burst of 1 MB messages leaves size / rate apart.

    10 messages of 1 MB (+ 100 bytes of overhead each) arrive at once on a 10 MB/s link with
    20 ms of delay: the k-th leaves at 20 ms + k (1e6 + 100) / 1e7 s; a small message behind
    them waits for the last large one.
    """
    cfg = LatencyConfig(delay_s=0.02, rate_bytes_per_s=1e7, rate_overhead_bytes=100)
    proc = LatencyProcess(cfg)
    big = [proc.on_message(0.0, size_bytes=10**6).release_s[0] for _ in range(10)]
    want = [0.02 + (k + 1) * (10**6 + 100) / 1e7 for k in range(10)]
    assert big == pytest.approx(want, abs=1e-12)
    small = proc.on_message(0.001, size_bytes=10).release_s[0]
    assert small == pytest.approx(want[-1] + 110 / 1e7, abs=1e-12)
    # an idle link sends at once after the delay
    late = proc.on_message(10.0, size_bytes=1000).release_s[0]
    assert late == pytest.approx(10.02 + 1100 / 1e7, abs=1e-12)


@pytest.mark.parametrize('max_messages', [0, 3])
def test_slot_releases_only_on_slot_boundaries_and_at_most_n_per_slot(max_messages):
    """Slot (netem): every release on the grid first arrival + k slot_s, <= N per slot."""
    cfg = LatencyConfig(delay_s=0.01, jitter_s=0.004, jitter_distribution='uniform',
                        slot_s=0.025, slot_max_messages=max_messages, seed=2)
    proc, out = delays(cfg, 2000, spacing_s=1e-3)
    rel = np.array([d.release_s[0] for d in out])
    k = rel / 0.025
    assert np.allclose(k, np.round(k), atol=1e-6)  # on the slot grid (first arrival at 0)
    assert np.all(np.diff(rel) >= 0)
    arrivals = np.arange(2000) * 1e-3
    assert np.all(rel >= arrivals + 0.01 - 0.004 - 1e-12)  # never before the delay
    per_slot = np.bincount(np.round(k).astype(int))
    if max_messages:
        assert per_slot.max() == max_messages  # full slots, none over the limit
    else:
        assert per_slot.max() >= 20  # ~25 messages per 25 ms slot at 1 kHz


def test_rate_and_slot_together_keep_the_delay_bounded():
    """The order stage compares delayed times, not what rate and slots made of them.

    100 B messages every 5.6 ms, 10 ms delay, a 40 kB/s link (2.5 ms a message) into 20 ms
    slots: every delay is at most delay + one slot + one message's sending time.
    """
    proc = LatencyProcess(LatencyConfig(delay_s=0.01, slot_s=0.02, rate_bytes_per_s=4e4,
                                        rate_overhead_bytes=20.0))
    d = np.array([proc.on_message(i * 0.0056, 80).delay_s for i in range(500)])
    assert d.min() >= 0.01 and d.max() <= 0.01 + 0.02 + 100 / 4e4 + 1e-9


@pytest.mark.parametrize('gap', [1, 3, 5])
def test_reorder_gap_sends_every_nth_message_at_once_overtaking_the_delayed(gap):
    """With netem's ``reorder 100% gap N``, messages N, 2N, ... leave on arrival.

    Each overtakes the N - 1 before it; at 25 % (gap 1) a quarter of the messages do.
    """
    cfg = LatencyConfig(delay_s=0.02, reorder_probability=1.0, reorder_gap=gap,
                        preserve_order=False, seed=3)
    _, out = delays(cfg, 600)
    at_once = [o.seq for o in out if o.delay_s == 0.0]
    assert at_once == list(range(gap - 1, 600, gap))
    rel = [o.release_s[0] for o in out]
    for k in at_once[1:] if gap > 1 else ():
        assert rel[k] < rel[k - 1]  # it overtakes the one before it
    _, out = delays(LatencyConfig(delay_s=0.02, reorder_probability=0.25, preserve_order=False,
                                  seed=4), 20000)
    assert np.mean([o.delay_s == 0.0 for o in out]) == pytest.approx(0.25, abs=0.01)


def test_reorder_with_the_order_kept_is_refused_with_the_reason():
    with pytest.raises(LatencyError, match='reorder_probability = 0.1 needs preserve_order'):
        LatencyConfig(delay_s=0.02, reorder_probability=0.1)


def test_four_state_loss_has_the_occupancy_and_loss_runs_of_its_matrix():
    """The 4-state loss (netem ``loss state p13 p31 p32 p23 p14``) against its matrix.

    The stationary occupancy (left eigenvector) gives the loss rate pi3 + pi4; a run of
    losses inside a burst lasts 1 / (p31 + p32) messages on average (state 3 is left with
    that probability per message); isolated losses (state 4) are single.
    """
    p13, p31, p32, p23, p14 = 0.02, 0.3, 0.2, 0.1, 0.01
    P = np.array([[1 - p13 - p14, 0, p13, p14],
                  [0, 1 - p23, p23, 0],
                  [p31, p32, 1 - p31 - p32, 0],
                  [1, 0, 0, 0]])
    w, v = np.linalg.eig(P.T)
    pi = np.real(v[:, np.argmin(abs(w - 1))])
    pi /= pi.sum()
    cfg = LatencyConfig(delay_s=0.01, loss_state_p13=p13, loss_state_p31=p31,
                        loss_state_p32=p32, loss_state_p23=p23, loss_state_p14=p14, seed=9)
    proc = LatencyProcess(cfg)
    states, lost = [], []
    for i in range(200_000):
        lost.append(proc.on_message(i * 1e-3).dropped)
        states.append(proc._loss_state)
    states = np.array(states)
    occupancy = np.bincount(states, minlength=5)[1:] / len(states)
    np.testing.assert_allclose(occupancy, pi, atol=0.01)
    assert np.mean(lost) == pytest.approx(pi[2] + pi[3], rel=0.05)
    in3 = states == 3
    starts = np.flatnonzero(in3 & ~np.r_[False, in3[:-1]])
    ends = np.flatnonzero(in3 & ~np.r_[in3[1:], False])
    assert np.mean(ends - starts + 1) == pytest.approx(1 / (p31 + p32), rel=0.05)
    assert not np.any((states[1:] == 4) & (states[:-1] == 4))  # isolated: never two in a row


def test_four_state_loss_refuses_probabilities_that_leave_a_state_twice():
    with pytest.raises(LatencyError, match='loss_state_p13 \\+ loss_state_p14 = 1.2 > 1'):
        LatencyConfig(loss_state_p13=0.6, loss_state_p14=0.6)


def _write_netem_table(path, quantiles):
    """Write a table as iproute2's maketable does: a comment, then integers, 8 a line."""
    ints = [int(round(q * 8192)) for q in quantiles]
    lines = ['# a test distribution table (netem .dist format)']
    lines += [' '.join(str(v) for v in ints[k:k + 8]) for k in range(0, len(ints), 8)]
    path.write_text('\n'.join(lines) + '\n')


@pytest.mark.parametrize('model', ['time', 'per_message'])
def test_a_netem_distribution_table_gives_its_distribution(tmp_path, model):
    """A user table is the jitter's distribution.

    Here a standardised exponential, 4096 points as netem's: its quantiles come back,
    scaled by jitter_s.
    """
    from scipy import stats

    from tissue_sim_ros.core.runtime.latency import load_jitter_table

    probs = (np.arange(4096) + 0.5) / 4096
    _write_netem_table(tmp_path / 'exp.dist', stats.expon.ppf(probs) - 1.0)
    table = load_jitter_table(tmp_path / 'exp.dist')
    assert len(table) == 4096 and table == tuple(sorted(table))
    # (the time model at 0.1 s: its fall never reaches the cap, samples 10 tau apart)
    cfg = LatencyConfig(delay_s=1.0, jitter_s=0.01, jitter_distribution='table',
                        jitter_table=table, jitter_model=model, jitter_correlation_s=0.1,
                        preserve_order=False, seed=5)
    _, out = delays(cfg, 20000, spacing_s=1e-3 if model == 'per_message' else 1.0)
    jitter = np.array([o.delay_s for o in out]) - 1.0
    for q in (0.1, 0.5, 0.9, 0.99):
        assert np.quantile(jitter, q) == pytest.approx(0.01 * (stats.expon.ppf(q) - 1.0),
                                                       abs=0.001), q


@pytest.mark.parametrize('text,needle', [
    ('# header\n1 2 x\n', "exp.dist:2: 'x' is not an integer"),
    ('# only a comment\n', 'at least 2 values, got 0'),
])
def test_a_bad_distribution_table_names_file_line_and_value(tmp_path, text, needle):
    from tissue_sim_ros.core.runtime.latency import load_jitter_table

    (tmp_path / 'exp.dist').write_text(text)
    with pytest.raises(LatencyError, match=needle):
        load_jitter_table(tmp_path / 'exp.dist')
    with pytest.raises(LatencyError, match='cannot read jitter table'):
        load_jitter_table(tmp_path / 'missing.dist')


@pytest.mark.parametrize('dist', ['normal', 'pareto', 'paretonormal'])
@pytest.mark.parametrize('max_fall', [0.5, 0.9])
def test_a_capped_fall_keeps_the_marginal_exact_and_never_falls_faster(dist, max_fall):
    """20 ms jitter with 10 ms correlation: uncapped, the path would fall at 2 s/s and more.

    Capped at ``jitter_max_fall``, the delay falls no faster than that (1 ms samples), so
    with the order kept no message waits; and the marginal is still the configured one
    (the jump law balances the slower fall): p10, p50, p90, p99 against scipy's within 10 %
    of the jitter's sd (p99: of itself).
    """
    cfg = LatencyConfig(delay_s=0.2, jitter_s=0.02, jitter_distribution=dist,
                        jitter_correlation_s=0.01, jitter_max_fall=max_fall, seed=11)
    proc, out = delays(cfg, 20000, spacing_s=1e-3)
    d = np.array([o.delay_s for o in out])
    assert np.min(np.diff(d)) >= -max_fall * 1e-3 * (1 + 1e-4)
    assert proc.held_back == 0
    sparse = np.array([o.delay_s for o in delays(
        LatencyConfig(**{**cfg.__dict__, 'preserve_order': False}), 20000, spacing_s=0.05)[1]])
    for q in (0.1, 0.5, 0.9, 0.99):
        want = _configured_jitter_quantile(dist, q, 0.02)
        tol = 0.1 * abs(want) if q == 0.99 else 0.1 * 0.02
        assert np.quantile(sparse - 0.2, q) == pytest.approx(want, abs=tol), q


def test_random_slots_fall_between_their_bounds_and_hold_at_most_b_bytes():
    """With netem's ``slot 10ms 30ms bytes 500``: lengths uniform in [10, 30] ms, <= 500 B.

    200 B messages every 2 ms: at most two fit a slot; each release is a slot boundary, the
    boundaries' spacings cover [10, 30] ms (mean 20), and no message leaves before its delay.
    """
    cfg = LatencyConfig(delay_s=0.005, slot_s=0.01, slot_max_s=0.03, slot_max_bytes=500,
                        seed=4)
    proc = LatencyProcess(cfg)
    arrivals = np.arange(3000) * 2e-3
    rel = np.array([proc.on_message(a, 200).release_s[0] for a in arrivals])
    assert np.all(np.diff(rel) >= 0) and np.all(rel >= arrivals + 0.005 - 1e-12)
    slots, per_slot = np.unique(np.round(rel, 9), return_counts=True)
    assert per_slot.max() == 2  # 2 x 200 B fit in 500 B, a third does not
    gaps = np.diff(slots)
    assert gaps.min() >= 0.01 - 1e-9 and gaps.max() <= 0.06 + 1e-9  # a skipped slot: <= 2 x 30
    one = gaps[gaps <= 0.03 + 1e-9]
    assert one.min() < 0.011 and one.max() > 0.029 and np.mean(one) == pytest.approx(0.02,
                                                                                     abs=0.0015)


def test_slot_max_below_slot_is_refused():
    with pytest.raises(LatencyError, match='slot_max_s = 0.01 is below slot_s = 0.02'):
        LatencyConfig(slot_s=0.02, slot_max_s=0.01)


_FLOOR_CONFIGS = {
    'time, order kept': {'delay_s': 0.05, 'jitter_s': 0.02,
                         'jitter_distribution': 'paretonormal'},
    'time, order free': {'delay_s': 0.01, 'jitter_s': 0.008, 'jitter_distribution': 'normal',
                         'preserve_order': False, 'jitter_correlation_s': 0.005},
    'time, fall cap 1': {'delay_s': 0.02, 'jitter_s': 0.01, 'jitter_distribution': 'pareto',
                         'preserve_order': False, 'jitter_max_fall': 1.0},
    'per message, uniform': {'delay_s': 0.03, 'jitter_s': 0.01, 'jitter_model': 'per_message',
                             'preserve_order': False},
    'per message, pareto': {'delay_s': 0.03, 'jitter_s': 0.01, 'jitter_model': 'per_message',
                            'jitter_distribution': 'pareto', 'preserve_order': False},
    'per message, normal': {'delay_s': 0.03, 'jitter_s': 0.01, 'jitter_model': 'per_message',
                            'jitter_distribution': 'normal', 'preserve_order': False},
    'per message, AR(1)': {'delay_s': 0.03, 'jitter_s': 0.01, 'jitter_model': 'per_message',
                           'jitter_correlation': 0.9, 'preserve_order': False},
    'reorder': {'delay_s': 0.03, 'preserve_order': False, 'reorder_probability': 0.3},
    'rate and slots': {'delay_s': 0.005, 'jitter_s': 0.002, 'rate_bytes_per_s': 2e5,
                       'slot_s': 0.004, 'preserve_order': False},
}


@pytest.mark.parametrize('name', list(_FLOOR_CONFIGS))
def test_no_later_message_leaves_before_the_earliest_release_the_link_announced(name):
    """``earliest_release_s`` is a true lower bound, and a useful one where the link has one.

    delay_node's release thread takes its input only by that time: a wrong bound would
    release a message late.
    """
    cfg = LatencyConfig(seed=5, **_FLOOR_CONFIGS[name])
    proc = LatencyProcess(cfg)
    rng = np.random.default_rng(1)
    arrivals = np.cumsum(rng.exponential(1e-3, 20000))  # Poisson, 1 kHz
    assert proc.earliest_release_s() == -math.inf
    margins = []
    for t in arrivals:
        floor = proc.earliest_release_s()
        d = proc.on_message(t, 200)
        for r in d.release_s:
            assert r >= floor - 1e-9, (t, r, floor)
        if not d.dropped:
            margins.append(floor - t)
    margins = np.array(margins[1:])
    # where a bound exists it lies ahead of the arrivals (the thread may sleep until then)
    if name in ('per message, normal', 'per message, AR(1)', 'reorder'):
        assert np.all(margins <= 0.0)
    else:
        assert np.median(margins) > 0.5 * min(cfg.delay_s, 0.01), np.median(margins)
    # a live change forgets the bound: the new link may give shorter delays
    new = proc.reconfigured(LatencyConfig(**dict(_FLOOR_CONFIGS[name], delay_s=0.0,
                                                 preserve_order=False)))
    assert new.earliest_release_s() == -math.inf


@pytest.mark.parametrize('dist', ['uniform', 'normal', 'pareto', 'paretonormal'])
def test_the_time_models_delay_is_the_same_at_any_sampling(dist):
    """A message gets the delay of the path at its arrival, whatever else was sampled.

    Sampled at 1 kHz and at 7 Hz, the messages at common times get the same delay to the
    last bit (paretonormal's two paths once shared one generator, and the order of reading
    them changed the path).
    """
    cfg = LatencyConfig(delay_s=0.15, jitter_s=0.02, jitter_distribution=dist,
                        jitter_correlation_s=0.1, preserve_order=False, seed=4)
    fast, slow = LatencyProcess(cfg), LatencyProcess(cfg)
    common = {}
    for i in range(20000):
        t = i * 1e-3
        d = fast.on_message(t).delay_s
        if i % 143 == 0:
            common[i] = d
    for i, d in common.items():
        assert slow.on_message(i * 1e-3).delay_s == d, i


@pytest.mark.parametrize('dist', ['normal', 'uniform', 'pareto', 'table', 'paretonormal'])
def test_the_marginal_at_once_is_the_per_message_draws(dist):
    """marginal_delays_s: the draws one message at a time, at once (the link's reference).

    The same seed gives the same delays in order; paretonormal draws its two parts as
    arrays, so there the distribution is the same (a two-sample KS test), not the order.
    A jitter larger than the delay checks the floor at 0.
    """
    from scipy.stats import ks_2samp

    table = tuple(np.linspace(-1.5, 1.5, 9) ** 3) if dist == 'table' else ()
    cfg = LatencyConfig(delay_s=0.01, jitter_s=0.02, jitter_distribution=dist,
                        jitter_table=table, jitter_model='per_message', preserve_order=False,
                        seed=7)
    one = LatencyProcess(cfg)
    each = np.array([one.on_message(0.0).delay_s for _ in range(20_000)])
    at_once = LatencyProcess(cfg).marginal_delays_s(20_000)
    assert at_once.shape == each.shape and at_once.min() >= 0.0
    assert np.mean(each == 0.0) > 0.05  # the floor is reached, in both
    if dist == 'paretonormal':
        assert not np.array_equal(at_once, each)
        assert ks_2samp(at_once, each).pvalue > 1e-3
    else:
        assert np.array_equal(at_once, each)
