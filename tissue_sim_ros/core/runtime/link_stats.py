"""What a link delivered, from its per-message events, against what it was configured to.

delay_node reports every message on ``~/events`` as ``[seq, arrival_s, delay_s, dropped,
duplicated, overflow]``; :func:`link_stats` turns a run of those rows into the figures a
teleoperation researcher checks (delivered mean, sd, quantiles, loss and its runs, order
violations, the delay's rank autocorrelation over time), and :func:`configured_reference`
gives the same figures for a :class:`LatencyConfig` from the core itself, so the two can be
laid side by side (``tissue-sim link-report``).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import math

import numpy as np

from tissue_sim_ros.core.runtime.latency import LatencyConfig, LatencyError, LatencyProcess


__all__ = ['LinkStats', 'link_stats', 'configured_reference', 'rank_autocorrelation', 'agreement',
           'agreement_lines', 'LONG_RUN_TOLERANCE']

EVENT_COLUMNS = ('seq', 'arrival_s', 'delay_s', 'dropped', 'duplicated', 'overflow')
#: what a long run must deliver (issue #24): mean within 2 %, sd and p99 within 10 %
LONG_RUN_TOLERANCE = {'mean_ms': 0.02, 'sd_ms': 0.10, 'p99_ms': 0.10}
#: the figures a run is judged on, and the central share of runs as long that spans its range
JUDGED = ('mean_ms', 'sd_ms', 'p99_ms')
WINDOW_SHARE = 0.95


@dataclass(frozen=True)
class LinkStats:
    """Delivered figures of one link direction (delays in ms).

    Attributes
    ----------
    messages, dropped, duplicated, overflow : int
        Counts over the run (``dropped`` includes the overflows).
    mean_ms, sd_ms, p50_ms, p99_ms : float
        Applied delay of the messages that went through.
    loss_runs : tuple of int
        Lengths of the runs of consecutive dropped messages.
    order_violations : int
        Messages released before one that arrived earlier.
    lags_s, rank_acf : tuple of float
        The delay's rank (Spearman) autocorrelation at time lags ``lags_s``.
    correlation_s : float
        The first lag at which ``rank_acf`` falls below 1/e (s; NaN if it never does).
    delays_ms : numpy.ndarray
        The applied delays (for histograms), not part of ``as_dict``.
    window_s : float
        Reference only: the length of the runs ``window_ranges`` describes (s; NaN if none).
    window_ranges : dict
        Reference only: per figure of :data:`JUDGED`, the (low, high) that the central
        :data:`WINDOW_SHARE` of the link's runs of ``window_s`` show, and ``'windows'``, how
        many such runs the range comes from.
    """

    messages: int
    dropped: int
    duplicated: int
    overflow: int
    mean_ms: float
    sd_ms: float
    p50_ms: float
    p99_ms: float
    loss_runs: tuple
    order_violations: int
    lags_s: tuple
    rank_acf: tuple
    correlation_s: float
    delays_ms: np.ndarray = field(repr=False, compare=False)
    window_s: float = float('nan')
    window_ranges: dict = field(default_factory=dict, compare=False)

    @property
    def loss(self) -> float:
        """Fraction of messages dropped."""
        return self.dropped / max(self.messages, 1)

    @property
    def mean_loss_run(self) -> float:
        """Mean length of a loss run (messages; NaN without losses)."""
        return float(np.mean(self.loss_runs)) if self.loss_runs else float('nan')

    def as_dict(self) -> dict:
        """JSON-ready figures."""
        return {
            'messages': self.messages, 'dropped': self.dropped,
            'duplicated': self.duplicated, 'overflow': self.overflow, 'loss': self.loss,
            'mean_ms': self.mean_ms, 'sd_ms': self.sd_ms, 'p50_ms': self.p50_ms,
            'p99_ms': self.p99_ms, 'loss_runs': len(self.loss_runs),
            'mean_loss_run': self.mean_loss_run,
            'longest_loss_run': max(self.loss_runs, default=0),
            'order_violations': self.order_violations,
            'lags_s': list(self.lags_s), 'rank_acf': list(self.rank_acf),
            'correlation_s': self.correlation_s,
            **({'window_s': self.window_s, 'window_ranges': {
                k: list(v) if isinstance(v, tuple) else v
                for k, v in self.window_ranges.items()}} if self.window_ranges else {}),
        }


def rank_autocorrelation(times_s: np.ndarray, values: np.ndarray, lags_s) -> tuple:
    """Return the Spearman correlation of ``values`` with themselves ``lag`` seconds later.

    Each sample is paired with the first one at least ``lag`` later, so irregular sampling
    (a link's arrivals) is fine. NaN where fewer than 20 pairs exist.
    """
    t = np.asarray(times_s, dtype=float)
    ranks = np.argsort(np.argsort(values)).astype(float)
    out = []
    for lag in lags_s:
        j = np.searchsorted(t, t + lag)
        ok = j < t.size
        if ok.sum() < 20:
            out.append(float('nan'))
            continue
        out.append(float(np.corrcoef(ranks[ok], ranks[j[ok]])[0, 1]))
    return tuple(out)


def _runs(flags: np.ndarray) -> tuple:
    """Return the lengths of the runs of True in ``flags``."""
    padded = np.r_[False, flags.astype(bool), False]
    edges = np.flatnonzero(padded[1:] != padded[:-1])
    return tuple(int(n) for n in edges[1::2] - edges[::2])


def link_stats(events: np.ndarray, lags_s=None) -> LinkStats:
    """Return the figures of a run of delay_node events.

    Parameters
    ----------
    events : array of shape (n, 6)
        Rows ``[seq, arrival_s, delay_s, dropped, duplicated, overflow]``.
    lags_s : sequence of float, optional
        Lags of the autocorrelation (s); default 25 lags spaced evenly in log from twice the
        median message spacing to a tenth of the run.
    """
    ev = np.asarray(events, dtype=float)
    if ev.ndim != 2 or ev.shape[1] != len(EVENT_COLUMNS) or ev.shape[0] == 0:
        raise LatencyError(
            f'link events: expected rows of {len(EVENT_COLUMNS)} values '
            f'({", ".join(EVENT_COLUMNS)}), got an array of shape {ev.shape}')
    ev = ev[np.argsort(ev[:, 0], kind='stable')]
    dropped = ev[:, 3] > 0.5
    kept = ev[~dropped]
    arrival, delay = kept[:, 1], kept[:, 2]
    release = arrival + delay
    violations = int(np.sum(release[1:] < np.maximum.accumulate(release)[:-1] - 1e-12))
    if lags_s is None:
        span = float(ev[-1, 1] - ev[0, 1])
        spacing = float(np.median(np.diff(ev[:, 1]))) if ev.shape[0] > 1 else 0.0
        lo = max(2.0 * spacing, span * 1e-5)
        lags_s = np.geomspace(lo, span / 10.0, 25) if 0.0 < lo < span / 10.0 else ()
    d_ms = delay * 1e3
    have = d_ms.size > 0
    acf = rank_autocorrelation(arrival, d_ms, lags_s) if have else ()
    below = [lag for lag, r in zip(lags_s, acf) if r < np.exp(-1)]
    correlation_s = float(below[0]) if below else float('nan')
    return LinkStats(
        messages=int(ev.shape[0]), dropped=int(dropped.sum()),
        duplicated=int(np.sum(ev[:, 4] > 0.5)), overflow=int(np.sum(ev[:, 5] > 0.5)),
        mean_ms=float(np.mean(d_ms)) if have else float('nan'),
        sd_ms=float(np.std(d_ms)) if have else float('nan'),
        p50_ms=float(np.percentile(d_ms, 50)) if have else float('nan'),
        p99_ms=float(np.percentile(d_ms, 99)) if have else float('nan'),
        loss_runs=_runs(dropped), order_violations=violations,
        lags_s=tuple(float(x) for x in lags_s), rank_acf=acf, correlation_s=correlation_s,
        delays_ms=d_ms,
    )


#: messages of a reference run (configured_reference) beyond what a range of windows needs:
#: a cost cap, not a statistic (the intercontinental preset at 1 kHz: 400 000 messages took
#: 7.4 s, 100 000 took 3.9 s, Stepper.step 1.20 us)
REFERENCE_MAX_MESSAGES = 400_000
#: quarter-window starts a range of the judged figures needs: a 95 % range cuts 2.5 % off
#: each end, which is at least one whole run of 20 disjoint ones (20 runs x 4 starts)
RANGE_MIN_STARTS = 80


def _window_ranges(rows: np.ndarray, window_s: float) -> dict:
    """Return the spread of the judged figures over runs of ``window_s`` within ``rows``.

    The runs start every quarter window (they overlap): a heavy tail's rare long
    excursion then lands whole in some runs and not in others, and the range's ends do not
    hang on where one cut falls (with disjoint runs, two demo runs of one link gave upper
    ends of 156 and 179 ms for the mean).
    """
    kept = rows[rows[:, 3] < 0.5]
    t, d_ms = kept[:, 1] - kept[0, 1], kept[:, 2] * 1e3
    figures = {name: [] for name in JUDGED}
    starts = np.arange(0.0, t[-1] - window_s + 1e-12, window_s / 4.0)
    lo_idx = np.searchsorted(t, starts)
    hi_idx = np.searchsorted(t, starts + window_s)
    for a, b in zip(lo_idx, hi_idx):
        if b - a < 10:
            continue
        w = d_ms[a:b]
        figures['mean_ms'].append(np.mean(w))
        figures['sd_ms'].append(np.std(w))
        figures['p99_ms'].append(np.percentile(w, 99))
    tail = 50.0 * (1.0 - WINDOW_SHARE)
    out: dict = {'windows': len(figures['mean_ms'])}
    if out['windows'] >= RANGE_MIN_STARTS:  # fewer: no 95 % range is measured
        for name, values in figures.items():
            out[name] = (float(np.percentile(values, tail)),
                         float(np.percentile(values, 100.0 - tail)))
    return out


def agreement_lines(verdict: dict, run_s: float) -> list:
    """Return the verdict of :func:`agreement` as lines for a terminal (ms)."""
    lines = []
    for name, label in zip(JUDGED, ('mean', 'sd', 'p99')):
        v = verdict[name]
        spread = (f'runs of {run_s:.1f} s show {v["range"][0]:.1f}-{v["range"][1]:.1f}'
                  if v['range'] else 'no measured spread')
        lines.append(f'{label} {v["delivered"]:.1f} vs {v["configured"]:.1f} ms: '
                     f'{"within" if v["within_tolerance"] else "outside"} '
                     f'{100 * v["tolerance"]:g} %, {spread}: '
                     f'{"agrees" if v["agrees"] else "DIFFERS"}')
    return lines


def agreement(delivered: LinkStats, configured: LinkStats) -> dict:
    """Judge a delivered run against its configured reference, figure by figure.

    Returns, for each of :data:`JUDGED`: ``within_tolerance`` (the long-run tolerance of
    :data:`LONG_RUN_TOLERANCE`), ``range`` (what runs of this length show, from the
    reference's ``window_ranges``; None where not measured) and ``agrees``: inside that
    range, the test that holds at any run length (a run of a few correlation times scatters
    by more than the long-run tolerance), or within the tolerance where no range exists.
    """
    out = {}
    for name in JUDGED:
        got, want = getattr(delivered, name), getattr(configured, name)
        tol = LONG_RUN_TOLERANCE[name]
        within = bool(abs(got - want) <= tol * abs(want))
        spread = configured.window_ranges.get(name)
        inside = bool(spread[0] <= got <= spread[1]) if spread else None
        out[name] = {'delivered': got, 'configured': want, 'within_tolerance': within,
                     'tolerance': tol, 'range': list(spread) if spread else None,
                     'agrees': inside if spread else within}
    out['agrees'] = all(out[name]['agrees'] for name in JUDGED)
    return out


def configured_reference(config: LatencyConfig, spacing_s: float, duration_s: float,
                         lags_s, window_s: float | None = None) -> LinkStats:
    """Return what ``config`` delivers, from the core: the same figures for the reference.

    The loss, its runs and the autocorrelation come from a run of the core at the measured
    message spacing for at least 1000 correlation times (at most 400 000 messages), with a
    seed of its own: a second draw of the same link, not a copy of the measured one. The
    delay distribution (histogram, mean, sd, p50, p99) is the configured one itself: 200 000
    independent draws of the link's marginal (the time model's path has that marginal
    exactly; a heavy tail's rare long peaks would make a run's figures noisy). With a rate,
    slots or a delay trace, which shape the delay beyond its marginal, it comes from the run.

    With ``window_s`` (a measured run's length), the run also gives the spread of the
    judged figures over its consecutive runs of that length (``window_ranges``), lengthened
    to hold 60 of them where the message cap allows.
    """
    duration_s = max(duration_s, 1000.0 * config.jitter_correlation_s,
                     60.0 * (window_s or 0.0))
    # never fewer than the runs a range needs (RANGE_MIN_STARTS quarter-window starts span
    # RANGE_MIN_STARTS / 4 + 1 windows; one more for the dropped): a 22 s run at 1 kHz had
    # 69 starts and no range
    windows = RANGE_MIN_STARTS / 4 + 2
    cap = max(REFERENCE_MAX_MESSAGES, math.ceil(windows * (window_s or 0.0) / spacing_s))
    n = int(min(max(duration_s / spacing_s, 1000), cap))
    proc = LatencyProcess(replace(config, seed=config.seed + 1))
    rows = []
    for i in range(n):
        d = proc.on_message(i * spacing_s)
        rows.append((i, i * spacing_s, d.delay_s, float(d.dropped), float(d.duplicated), 0.0))
    rows = np.array(rows)
    run = link_stats(rows, lags_s)
    if window_s:
        run = replace(run, window_s=float(window_s), window_ranges=_window_ranges(rows, window_s))
    if config.rate_bytes_per_s > 0.0 or config.slot_s > 0.0 or config.trace_times_s:
        return run
    marginal = replace(
        config, jitter_model='per_message', jitter_correlation=0.0, preserve_order=False,
        loss_probability=0.0, ge_p=0.0, loss_state_p13=0.0, loss_state_p14=0.0,
        duplicate_probability=0.0, reorder_probability=0.0, seed=config.seed + 2)
    d_ms = LatencyProcess(marginal).marginal_delays_s(200_000) * 1e3
    return replace(run, mean_ms=float(np.mean(d_ms)), sd_ms=float(np.std(d_ms)),
                   p50_ms=float(np.percentile(d_ms, 50)),
                   p99_ms=float(np.percentile(d_ms, 99)), delays_ms=d_ms)
