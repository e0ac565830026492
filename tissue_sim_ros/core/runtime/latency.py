"""Master-slave link emulation: delay, jitter, loss, duplication, ordering (ROS-free).

One :class:`LatencyProcess` decides, message by message, whether a message is dropped
and when each copy is released. It is seeded, so a run is repeatable exactly; delay_node
only moves bytes and calls it.

Semantics (compared with Linux netem, which this mirrors where netem is well defined):

* delay: ``delay_s`` plus jitter, or a measured trace ``(time_s, delay_s)`` interpolated
  at the message's arrival time (time since the first message), plus jitter.
* jitter distributions: ``uniform`` on [-j, j]; ``normal`` (sd j); ``pareto``
  (shape 3, shifted to mean 0 and scaled to sd j: heavy right tail); ``paretonormal``
  (netem's mix: 1/4 normal + 3/4 pareto, sd j).
* jitter in time (``jitter_model = "time"``, the default): the jitter is a process of
  the *arrival time*, not of the message count, so two messages 1 ms apart see nearly the
  same path and the delivered figures do not depend on the message rate. The path
  (:class:`DrainingDelayPath`) behaves like a queue's delay: it rises at once (a jump up
  never reorders messages) and drains smoothly; in log-odds it falls at a constant speed
  and jumps up to fresh logistic draws, so ``u = expit(l)`` is exactly uniform and the
  configured distribution's quantile function gives its marginal exactly (``paretonormal``:
  two such paths, one per part). ``jitter_correlation_s`` tau is the lag at which the
  delay's rank autocorrelation falls to 1/e, for every distribution. Its falls are capped
  at ``jitter_max_fall`` (0.25 s per s): where the configured correlation would need a
  faster fall (a pareto tail's peaks always would; normal jitter when ``tau < 4.06 j`` at
  the default), the path falls at that speed and its jump law is changed so that the
  marginal stays exact; there the correlation lasts longer than tau. So keeping the order
  costs nothing: jitter makes no message wait for another (``held_back`` counts only what
  a falling delay trace or a live change to a shorter delay holds back), none overtakes,
  and messages leave at most 1 / (1 - ``jitter_max_fall``) times as densely as they
  arrived, at any rate. 0.25 because messages released more densely are lost downstream:
  through a real delay_node at 1 kHz (intercontinental preset), a depth-10 subscriber
  received 5 585-5 868 of 5 871 released at 0.5 (4 quiet runs), 5 869-5 871 at 0.25.
* jitter from a table (``jitter_distribution = "table"``, netem's ``.dist`` files): the
  standardised jitter's quantiles, read by :func:`load_jitter_table`, interpolated
  linearly, in either jitter model.
* jitter per message (``jitter_model = "per_message"``, netem's way): each message draws
  its own jitter; ``jitter_correlation`` rho makes it an AR(1) process over the message
  index ``z_n = rho z_{n-1} + sqrt(1 - rho^2) e_n`` that keeps the variance (netem's
  correlation shrinks it). With the order kept, a late message holds back all that follow,
  so the delivered delay grows with the rate (measured, 150 +- 20 ms paretonormal: mean
  222 ms at 1 kHz, 158 ms at 100 Hz).
* loss: Bernoulli with stationary probability p and lag-1 correlation rho (a two-state
  Markov chain: P(loss | loss) = p + rho (1 - p), P(loss | kept) = p (1 - rho)), or
  Gilbert-Elliott bursts (``ge_p`` good->bad, ``ge_r`` bad->good, loss probability
  ``ge_loss_good`` / ``ge_loss_bad`` in each state). Both may be on: either drops.
* duplication with probability ``duplicate_probability`` (the copy follows at once).
* order: ``preserve_order`` (default) releases no message before an earlier one (a
  late message holds back the ones behind it, like a TCP-ish link); otherwise jitter may
  reorder messages, as netem does.
* rate (netem ``rate RATE PACKETOVERHEAD``): with ``rate_bytes_per_s`` > 0 the link sends
  one message at a time, each taking ``(size + rate_overhead_bytes) / rate_bytes_per_s``
  after its delay; a message waits for the one before it to finish, so a large message
  delays the ones behind it (the order is then always kept).
* slot (netem ``slot MIN [MAX] packets N bytes B``): with ``slot_s`` > 0 messages leave
  only at slot boundaries, ``first arrival + k slot_s`` (with ``slot_max_s`` > ``slot_s``:
  each slot ``U(slot_s, slot_max_s)`` after the one before, as netem draws them), in bursts
  of at most ``slot_max_messages`` messages and ``slot_max_bytes`` bytes (0: no limit; a
  message larger than the byte limit leaves alone in a slot); a message that would leave
  between two slots waits for the next one with room.
* reorder (netem ``reorder PCT CORR gap N``, order not kept): after ``reorder_gap - 1``
  delayed messages the next one is sent at once with probability ``reorder_probability``
  (lag-1 correlated as the loss), overtaking the ones still delayed.
* 4-state loss (netem ``loss state``, Salsano et al.'s model): states 1 (received, gap),
  2 (received, burst), 3 (lost, burst), 4 (isolated loss); per message one transition
  with netem's probabilities, lost on entering 3 or 4.
* a negative total delay is clipped to 0.
"""

from __future__ import annotations

from bisect import bisect_right
import csv
from dataclasses import dataclass, field, fields
import math
from pathlib import Path
from statistics import NormalDist

import numpy as np

from tissue_sim_ros.errors import TissueSimError


__all__ = [
    'LatencyConfig',
    'LatencyProcess',
    'Decision',
    'LatencyError',
    'load_delay_trace',
    'load_jitter_table',
    'JITTER_DISTRIBUTIONS',
    'JITTER_MODELS',
    'DrainingDelayPath',
    'RANK_CORRELATION_LAG',
]

JITTER_DISTRIBUTIONS = ('uniform', 'normal', 'pareto', 'paretonormal')
JITTER_MODELS = ('time', 'per_message')
_PARETO_SHAPE = 3.0
_PARETO_MEAN = _PARETO_SHAPE / (_PARETO_SHAPE - 1.0)
_PARETO_SD = math.sqrt(_PARETO_SHAPE / ((_PARETO_SHAPE - 1.0) ** 2 * (_PARETO_SHAPE - 2.0)))


class LatencyError(TissueSimError, ValueError):
    """Invalid link configuration or delay trace."""


@dataclass(frozen=True)
class LatencyConfig:
    """Link parameters (seconds, probabilities in [0, 1]).

    Attributes
    ----------
    delay_s : float
        Constant one-way delay (s), added to the trace if one is given.
    jitter_s : float
        Jitter scale (s): half-width for uniform, standard deviation otherwise.
    jitter_distribution : str
        One of ``uniform``, ``normal``, ``pareto``, ``paretonormal``.
    jitter_model : str
        ``time`` (default): the jitter is a process of the arrival time (rises at once,
        drains smoothly, like a queue) with correlation time ``jitter_correlation_s``;
        ``per_message``: a draw per message (netem), AR(1)-correlated over messages by
        ``jitter_correlation``.
    jitter_correlation_s : float
        Correlation time tau (s) of the ``time`` model, > 0: the lag at which the
        delay's rank autocorrelation is 1/e.
    jitter_max_fall : float
        Fastest fall of the ``time`` model's delay (s per s, in (0, 1]): messages leave
        at most ``1 / (1 - jitter_max_fall)`` times as densely as they arrive (0.25: 4/3).
        Below 1 the order is kept without holding any message back.
    jitter_correlation : float
        AR(1) coefficient of successive jitter values of the ``per_message`` model, in
        [0, 1).
    loss_probability, loss_correlation : float
        Correlated Bernoulli loss.
    ge_p, ge_r, ge_loss_good, ge_loss_bad : float
        Gilbert-Elliott burst loss (off while ``ge_p`` is 0).
    duplicate_probability : float
    rate_bytes_per_s, rate_overhead_bytes : float
        netem ``rate``: bandwidth (bytes/s, 0: off) and bytes added to every message.
    slot_s, slot_max_s, slot_max_messages, slot_max_bytes : float, float, int, int
        netem ``slot``: releases only every ``slot_s`` (s, 0: off; ``slot_max_s`` >
        ``slot_s``: random slot lengths uniform in between), at most ``slot_max_messages``
        messages and ``slot_max_bytes`` bytes per slot (0: no limit).
    reorder_probability, reorder_correlation, reorder_gap : float, float, int
        netem ``reorder PCT CORR gap N``: after ``reorder_gap - 1`` delayed messages, the
        next one is sent at once with probability ``reorder_probability`` (lag-1
        correlation ``reorder_correlation``), overtaking those still delayed. Needs
        ``preserve_order`` false.
    loss_state_p13, loss_state_p31, loss_state_p32, loss_state_p23, loss_state_p14 : float
        netem ``loss state``: the 4-state Markov loss model (1 received in a gap, 2 received
        in a burst, 3 lost in a burst, 4 isolated loss); a message is lost when the chain
        enters 3 or 4. Off while p13 and p14 are 0. Defaults p31 = 1, p32 = 0, p23 = 1,
        p14 = 0 (netem defaults p31 to 1 - p13).
    jitter_table : tuple of float
        ``jitter_distribution = "table"``: the standardised jitter's quantiles at evenly
        spaced probabilities (a netem ``.dist`` table divided by 8192; see
        :func:`load_jitter_table`), scaled by ``jitter_s``.
    preserve_order : bool
    trace_times_s, trace_delays_s : tuple of float
        A measured delay trace (s); empty for none.
    seed : int
    """

    delay_s: float = 0.0
    jitter_s: float = 0.0
    jitter_correlation: float = 0.0
    loss_probability: float = 0.0
    loss_correlation: float = 0.0
    ge_p: float = 0.0
    ge_r: float = 1.0
    ge_loss_good: float = 0.0
    ge_loss_bad: float = 1.0
    duplicate_probability: float = 0.0
    jitter_distribution: str = 'uniform'
    jitter_model: str = 'time'
    jitter_correlation_s: float = 0.1
    jitter_max_fall: float = 0.25
    rate_bytes_per_s: float = 0.0
    rate_overhead_bytes: float = 0.0
    slot_s: float = 0.0
    slot_max_s: float = 0.0
    slot_max_messages: int = 0
    slot_max_bytes: int = 0
    reorder_probability: float = 0.0
    reorder_correlation: float = 0.0
    reorder_gap: int = 1
    loss_state_p13: float = 0.0
    loss_state_p31: float = 1.0
    loss_state_p32: float = 0.0
    loss_state_p23: float = 1.0
    loss_state_p14: float = 0.0
    jitter_table: tuple = field(default=())
    preserve_order: bool = True
    trace_times_s: tuple = field(default=())
    trace_delays_s: tuple = field(default=())
    seed: int = 0

    def __post_init__(self) -> None:
        def check(name, lo, hi, hi_open=False):
            v = getattr(self, name)
            ok = (
                isinstance(v, (int, float))
                and math.isfinite(v)
                and lo <= v
                and (v < hi if hi_open else v <= hi)
            )
            if not ok:
                raise LatencyError(
                    f'{name} = {v!r} is out of range [{lo:g}, {hi:g}{")" if hi_open else "]"}'
                )

        check('delay_s', 0.0, 3600.0)
        check('jitter_s', 0.0, 3600.0)
        check('jitter_correlation', 0.0, 1.0, hi_open=True)
        check('jitter_correlation_s', 1e-6, 3600.0)
        check('jitter_max_fall', 1e-3, 1.0)
        check('rate_bytes_per_s', 0.0, 1e12)
        check('rate_overhead_bytes', 0.0, 1e9)
        check('slot_s', 0.0, 3600.0)
        for name in ('reorder_gap',):
            if not isinstance(getattr(self, name), int) or getattr(self, name) < 1:
                raise LatencyError(f'{name} = {getattr(self, name)!r} must be an integer >= 1')
        check('slot_max_s', 0.0, 3600.0)
        if self.slot_max_s and self.slot_max_s < self.slot_s:
            raise LatencyError(f'slot_max_s = {self.slot_max_s:g} is below slot_s = '
                               f'{self.slot_s:g} (the slot length is drawn between them)')
        for name in ('slot_max_messages', 'slot_max_bytes'):
            if not isinstance(getattr(self, name), int) or getattr(self, name) < 0:
                raise LatencyError(
                    f'{name} = {getattr(self, name)!r} must be an integer >= 0')
        if self.jitter_model not in JITTER_MODELS:
            raise LatencyError(
                f'jitter_model = {self.jitter_model!r}; expected one of {", ".join(JITTER_MODELS)}'
            )
        for name in (
            'loss_probability',
            'loss_correlation',
            'ge_p',
            'ge_r',
            'ge_loss_good',
            'ge_loss_bad',
            'duplicate_probability',
            'reorder_probability',
            'loss_state_p13',
            'loss_state_p31',
            'loss_state_p32',
            'loss_state_p23',
            'loss_state_p14',
        ):
            check(name, 0.0, 1.0)
        check('reorder_correlation', 0.0, 1.0, hi_open=True)
        if self.loss_state_p13 + self.loss_state_p14 > 1.0:
            raise LatencyError(
                f'loss_state_p13 + loss_state_p14 = '
                f'{self.loss_state_p13 + self.loss_state_p14:g} > 1 (both leave state 1)')
        if self.loss_state_p31 + self.loss_state_p32 > 1.0:
            raise LatencyError(
                f'loss_state_p31 + loss_state_p32 = '
                f'{self.loss_state_p31 + self.loss_state_p32:g} > 1 (both leave state 3)')
        if self.reorder_probability > 0.0 and self.preserve_order:
            raise LatencyError(
                f'reorder_probability = {self.reorder_probability:g} needs preserve_order '
                'false (a reordered message overtakes the ones still delayed)')
        if self.jitter_distribution == 'table':
            t = np.asarray(self.jitter_table, dtype=float)
            if t.size < 2 or not np.all(np.isfinite(t)):
                raise LatencyError(
                    'jitter_distribution table needs jitter_table: at least 2 finite values '
                    f'(got {t.size})')
        if self.loss_correlation >= 1.0 and 0.0 < self.loss_probability < 1.0:
            raise LatencyError(
                'loss_correlation = 1 with 0 < loss_probability < 1 never changes state; use < 1'
            )
        if self.jitter_distribution not in JITTER_DISTRIBUTIONS + ('table',):
            raise LatencyError(
                f'jitter_distribution = {self.jitter_distribution!r}; expected one of'
                f' {", ".join(JITTER_DISTRIBUTIONS)}, table'
            )
        if len(self.trace_times_s) != len(self.trace_delays_s):
            raise LatencyError('trace_times_s and trace_delays_s differ in length')
        if self.trace_times_s:
            t = np.asarray(self.trace_times_s, dtype=float)
            d = np.asarray(self.trace_delays_s, dtype=float)
            if not (
                np.all(np.isfinite(t))
                and np.all(np.isfinite(d))
                and np.all(np.diff(t) > 0)
                and np.all(d >= 0)
            ):
                raise LatencyError(
                    'delay trace needs finite, strictly increasing time_s and delay_s >= 0'
                )
        if not isinstance(self.seed, int) or self.seed < 0:
            raise LatencyError(f'seed = {self.seed!r} must be an integer >= 0')

    @classmethod
    def from_mapping(cls, values: dict) -> 'LatencyConfig':
        """Build from a plain mapping (e.g. node parameters), rejecting unknown keys."""
        names = {f.name for f in fields(cls)}
        unknown = set(values) - names
        if unknown:
            raise LatencyError(
                f'unknown link parameter(s) {sorted(unknown)}; known: {sorted(names)}'
            )
        return cls(**values)


@dataclass(frozen=True)
class Decision:
    """What happens to one message.

    Attributes
    ----------
    seq : int
        Arrival index (0-based).
    dropped : bool
    release_s : tuple of float
        Release times (s, same clock as the arrival) of each copy; empty when dropped.
    delay_s : float
        Applied delay of the first copy (s), NaN when dropped.
    duplicated : bool
    """

    seq: int
    dropped: bool
    release_s: tuple
    delay_s: float
    duplicated: bool


def load_delay_trace(path: str | Path) -> tuple[tuple, tuple]:
    """Read a measured link trace: CSV with header ``time_s,delay_s``.

    Raises
    ------
    LatencyError
        Naming file and line.
    """
    path = str(path)
    try:
        with open(path, newline='', encoding='utf-8') as fh:
            header = next(csv.reader(fh), [])
    except OSError as exc:
        raise LatencyError(f'{path}: cannot open delay trace: {exc.strerror}') from None
    if [h.strip() for h in header][:2] != ['time_s', 'delay_s']:
        raise LatencyError(
            f"{path}:1: delay trace header must be 'time_s,delay_s', got {','.join(header)!r}"
        )
    rows = []
    with open(path, newline='', encoding='utf-8') as fh:
        reader = csv.reader(fh)
        next(reader)
        for row in reader:
            if not row:
                continue
            try:
                t, d = float(row[0]), float(row[1])
            except (ValueError, IndexError):
                raise LatencyError(
                    f'{path}:{reader.line_num}: expected two numbers time_s,delay_s, got {row}'
                )
            if not (math.isfinite(t) and math.isfinite(d) and d >= 0.0):
                raise LatencyError(
                    f'{path}:{reader.line_num}: values must be finite and delay_s >= 0, got {row}'
                )
            if rows and t <= rows[-1][0]:
                raise LatencyError(f'{path}:{reader.line_num}: time_s {t} does not increase')
            rows.append((t, d))
    if not rows:
        raise LatencyError(f'{path}: delay trace has no rows')
    return tuple(r[0] for r in rows), tuple(r[1] for r in rows)


NETEM_DIST_SCALE = 8192  # iproute2's NETEM_DIST_SCALE: a .dist value of 8192 is 1 sd


def load_jitter_table(path: str | Path) -> tuple:
    """Read a netem distribution table (iproute2 ``.dist``): the standardised quantiles.

    The file holds whitespace-separated integers (``#`` starts a comment), netem's inverse
    CDF at evenly spaced probabilities in units of 1/8192 sd, as iproute2's ``maketable``
    writes them. Returned sorted and divided by 8192 (unitless, scaled by ``jitter_s``).
    """
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise LatencyError(f'{path}: cannot read jitter table ({exc.strerror})') from None
    values = []
    for lineno, line in enumerate(text.splitlines(), start=1):
        for word in line.split('#', 1)[0].split():
            try:
                values.append(int(word))
            except ValueError:
                raise LatencyError(
                    f'{path}:{lineno}: {word!r} is not an integer (a netem .dist table holds '
                    'integers, 8192 = 1 sd)') from None
    if len(values) < 2:
        raise LatencyError(f'{path}: a jitter table needs at least 2 values, got {len(values)}')
    return tuple(v / NETEM_DIST_SCALE for v in sorted(values))


# Rank autocorrelation 1/e at lag RANK_CORRELATION_LAG / rate: the quadrature in
# test_latency.py::test_drain_constant_is_the_lag_of_rank_autocorrelation_one_over_e
RANK_CORRELATION_LAG = 1.6194871961


class DrainingDelayPath:
    """A stationary path that rises at once and drains smoothly, like a queue's delay.

    In log-odds ``l`` the path falls at a constant speed ``lam`` and, at the events of a
    Poisson process of rate ``lam``, jumps up to an independent standard logistic draw when
    that is higher: ``l(t) = max_k (L_k - lam (t - s_k))``. Its marginal is the standard
    logistic at every t (the crossing flux of a level balances exactly), so
    ``u = expit(l)`` is uniform and a quantile function gives any distribution exactly.
    Falls are smooth (``du/dt = -lam u (1 - u)``); rises are jumps, which never reorder
    messages. The rank autocorrelation at lag ``dt`` depends only on ``lam dt`` and is
    ``1/e`` at ``dt = tau``, ``lam = RANK_CORRELATION_LAG / tau``.

    A cap on the fall. Mapped through a quantile function ``x(l)``, the path falls at
    ``lam x'(l)``, without bound in a heavy tail. Given ``slope_of_log_odds`` (``x'(l)``)
    and ``max_fall_per_s`` (``v``), the path falls at ``s(l) = min(lam, v / x'(l))``
    instead, and its jumps go to ``max(l, Y)`` with ``P(Y > l) = (1 - u) s(l) / lam``. The
    flux across every level still balances (``f v = lam F (1 - H)``), so the marginal stays
    exact, and ``x`` never falls faster than ``v``. Where the cap binds, the correlation
    lasts longer than ``tau``. Both are tabulated on ``l`` in [-40, 40]
    (``u`` within 4e-18 of 0 and 1).

    The events are drawn in time order from the generator, so the path is a function of
    the seed alone: sampling it at 10 Hz or 2 kHz reads the same path. After a pause of
    more than ``_RENEW_AFTER`` correlation times the path restarts from a fresh draw
    (what it would have been is independent of its past to within e^-100).

    Parameters
    ----------
    tau_s : float
        Correlation time (s): the lag of rank autocorrelation 1/e (uncapped).
    rng : numpy.random.Generator
        Source of the event times and levels.
    slope_of_log_odds : callable, optional
        ``x'(l)`` of the quantile function the path is read through (arrays in and out).
    max_fall_per_s : float
        Fastest fall of ``x`` (units of x per second); ``inf``: no cap.
    """

    _RENEW_AFTER = 100.0  # correlation times
    _GRID = np.linspace(-40.0, 40.0, 16001)

    def __init__(self, tau_s: float, rng: np.random.Generator, slope_of_log_odds=None,
                 max_fall_per_s: float = math.inf) -> None:
        self.tau_s = float(tau_s)
        self.rate_per_s = RANK_CORRELATION_LAG / self.tau_s
        self._rng = rng
        self._t_event: float | None = None  # time of the last level set (s)
        self._l_event = 0.0  # the level set then
        self._t_next = math.inf
        self.capped = False
        if slope_of_log_odds is not None and math.isfinite(max_fall_per_s):
            lam, grid = self.rate_per_s, self._GRID
            slope = np.maximum(np.asarray(slope_of_log_odds(grid), dtype=float), 1e-300)
            speed = np.minimum(lam, max_fall_per_s / slope)  # s(l), log-odds per second
            self.capped = bool(np.any(speed < lam))
            if self.capped:
                # time to fall from l to grid[0]: psi(l) = int dl / s(l)
                inv = 1.0 / speed
                self._psi = np.concatenate(
                    ([0.0], np.cumsum(0.5 * (inv[1:] + inv[:-1]) * np.diff(grid))))
                # P(Y > l), decreasing: reversed for the interpolation; lists, which
                # _interp1 searches with bisect
                upper = np.exp(-np.logaddexp(0.0, grid)) * speed / lam
                self._upper_rev = upper[::-1].tolist()
                self._grid_rev = grid[::-1].tolist()
                self._psi_list = self._psi.tolist()
                self._grid_list = grid.tolist()

    def _logistic(self) -> float:
        return float(self._rng.logistic())

    def _jump_level(self) -> float:
        if not self.capped:
            return self._logistic()
        v = float(self._rng.random())
        if v >= self._upper_rev[-1]:  # below the grid, where the path is not capped
            return math.log(max(1.0 - v, 1e-300) / max(v, 1e-300))
        return _interp1(v, self._upper_rev, self._grid_rev)

    def _fallen(self, level: float, dt_s: float) -> float:
        """Return where a path at ``level`` is after falling for ``dt_s`` (s)."""
        if not self.capped:
            return level - self.rate_per_s * dt_s
        grid, psi_of = self._grid_list, self._psi_list
        level = min(level, grid[-1])
        psi = _interp1(level, grid, psi_of) - dt_s
        if level < grid[0] or psi < 0.0:  # below the grid: the uncapped fall
            return min(level, grid[0]) + self.rate_per_s * min(psi, 0.0)
        return _interp1(psi, psi_of, grid)

    def _restart(self, t_s: float) -> None:
        self._t_event, self._l_event = t_s, self._logistic()  # the marginal, capped or not
        self._t_next = t_s + float(self._rng.exponential(1.0 / self.rate_per_s))

    def log_odds(self, t_s: float) -> float:
        """Return ``l`` at ``t_s`` (s); times before the latest sample read the latest."""
        if self._t_event is None or t_s - self._t_event > self._RENEW_AFTER * self.tau_s:
            self._restart(t_s)
        lam = self.rate_per_s
        while self._t_next <= t_s:
            level = self._jump_level()
            self._l_event = max(self._fallen(self._l_event, self._t_next - self._t_event),
                                level)
            self._t_event = self._t_next
            self._t_next += float(self._rng.exponential(1.0 / lam))
        return self._fallen(self._l_event, max(0.0, t_s - self._t_event))


def _interp1(x: float, xp: list, fp: list) -> float:
    """Return ``np.interp(x, xp, fp)`` for one float on lists (``xp`` increasing).

    The same search (the last ``xp[j] <= x``) and formula as numpy's, so the value is the
    same to the bit; a call on a scalar costs 0.4 us against 1.3 us for ``np.interp``
    (measured at a 0.84 us ``Stepper.step`` reference), and a capped path makes ~17 of
    them per message in the paretonormal test's link.
    """
    if x <= xp[0]:
        return fp[0]
    if x >= xp[-1]:
        return fp[-1]
    j = bisect_right(xp, x) - 1
    x0 = xp[j]
    if x0 == x:
        return fp[j]
    slope = (fp[j + 1] - fp[j]) / (xp[j + 1] - x0)
    return slope * (x - x0) + fp[j]


def _expit(x: float) -> float:
    """1 / (1 + e^-x) without overflow."""
    if x >= 0.0:
        return 1.0 / (1.0 + math.exp(-x))
    e = math.exp(x)
    return e / (1.0 + e)


_STANDARD_NORMAL = NormalDist()


def _standard_normal_from_log_odds(log_odds: float) -> float:
    """Return the standard normal quantile at u = expit(log_odds), from the nearer tail."""
    q = max(_expit(-abs(log_odds)), 1e-300)  # no rounding of u to 1
    z = _STANDARD_NORMAL.inv_cdf(q)
    return -z if log_odds > 0.0 else z


def _standard_pareto(lomax):
    """Return numpy's Pareto II draw(s) ``lomax`` (shape 3) as Pareto x_m 1: mean 0, sd 1."""
    return ((lomax + 1.0) - _PARETO_MEAN) / _PARETO_SD


def _paretonormal(normal, pareto):
    """Return the paretonormal mixture of standard draw(s): a quarter normal, unit sd."""
    return (0.25 * normal + 0.75 * pareto) / math.sqrt(0.25**2 + 0.75**2)


def _standard_pareto_from_log_odds(log_odds: float) -> float:
    """Return the Pareto (shape 3, x_m 1) quantile at u = expit(log_odds), mean 0, sd 1."""
    q = max(_expit(-log_odds), 1e-300)  # 1 - u, kept exact in the upper tail
    return (q ** (-1.0 / _PARETO_SHAPE) - _PARETO_MEAN) / _PARETO_SD


def _uniform_slope(log_odds: np.ndarray) -> np.ndarray:
    """dx/dl of x = 2 u - 1 = tanh(l / 2)."""
    return 0.5 / np.cosh(0.5 * log_odds) ** 2


def _normal_slope(log_odds: np.ndarray) -> np.ndarray:
    """dx/dl of the standard normal quantile: u (1 - u) / phi(x)."""
    x = np.array([_standard_normal_from_log_odds(v) for v in np.asarray(log_odds).ravel()])
    u_1mu = np.exp(-np.logaddexp(0.0, log_odds) - np.logaddexp(0.0, -log_odds))
    return u_1mu / (np.exp(-0.5 * x * x) / math.sqrt(2.0 * math.pi))


def _pareto_slope(log_odds: np.ndarray) -> np.ndarray:
    """dx/dl of the standardised Pareto quantile: u x_raw / 3 / sd."""
    q = np.exp(-np.logaddexp(0.0, log_odds))  # 1 - u
    u = np.exp(-np.logaddexp(0.0, -log_odds))
    return u * q ** (-1.0 / _PARETO_SHAPE) / _PARETO_SHAPE / _PARETO_SD


def _path_fields(c: 'LatencyConfig') -> tuple:
    return (c.jitter_correlation_s, c.jitter_s, c.jitter_distribution, c.jitter_table,
            c.jitter_max_fall, c.jitter_model)


class LatencyProcess:
    """Seeded per-message decisions for one link direction."""

    def __init__(self, config: LatencyConfig) -> None:
        self.config = config
        self._rng = np.random.Generator(np.random.PCG64(config.seed))
        # the time model's paths draw from a generator of their own: one seed gives the same
        # delay path whatever the loss and duplication settings draw
        # and each of the two paths one of its own: paths sharing a generator would
        # interleave their draws in the order they are read, which depends on the sampling
        path_rngs = tuple(np.random.Generator(np.random.PCG64([config.seed, k])) for k in (1, 3))
        self._table = np.asarray(config.jitter_table, dtype=float)
        self._paths = self._time_paths(*path_rngs)
        self.held_back = 0  # messages released later than their delay, to keep the order
        self._tx_end = -math.inf  # rate: when the link finishes sending the last message
        self._slot_t0: float | None = None  # slot: the first arrival, origin of the slots
        self._slot_k, self._slot_used = -1, 0  # the last slot used and how full it is
        self._slot_bytes = 0  # bytes sent in the last slot used
        self._slot_b = -math.inf  # the boundary of slot _slot_k (random slot lengths)
        self._slot_rng = np.random.Generator(np.random.PCG64([config.seed, 2]))
        self._z = 0.0  # AR(1) state of the standardised jitter (per_message model)
        self._lost_last = False
        self._ge_bad = False
        self._loss_state = 1  # 4-state loss model: 1 received in a gap
        self._reorder_count = 0  # netem's counter: messages delayed since the last reorder
        self._reorder_last = False
        self._last_release = -math.inf
        # no message arriving after the last one leaves before this (s), order aside; not
        # carried over by reconfigured(): a new link may give shorter delays
        self._floor_s = -math.inf
        self._t_first: float | None = None
        self.seq = 0
        self.received = 0
        self.dropped = 0
        self.duplicated = 0
        self.released = 0

    def reconfigured(self, config: LatencyConfig) -> 'LatencyProcess':
        """Return a process for ``config`` that goes on from this one (a live change).

        The counters, the sequence, the order, a rate's transmission in progress and the
        slot grid carry over; so does the delay path when the correlation time is the same
        (no jump at the change). The new link applies from the next message on.
        """
        new = LatencyProcess(config)
        for name in ('seq', 'received', 'dropped', 'duplicated', 'released', 'held_back',
                     '_last_release', '_tx_end', '_slot_t0', '_slot_k', '_slot_used',
                     '_slot_bytes', '_slot_b', '_slot_rng',
                     '_lost_last', '_ge_bad', '_loss_state', '_reorder_count', '_reorder_last'):
            setattr(new, name, getattr(self, name))
        same_path = (config.jitter_correlation_s == self.config.jitter_correlation_s
                     and not any(p.capped for p in new._paths + self._paths))
        if same_path or _path_fields(config) == _path_fields(self.config):
            new._paths = self._paths
        return new

    def _time_paths(self, rng: np.random.Generator, rng2: np.random.Generator) -> tuple:
        """Build the time model's paths (the second: paretonormal's normal part), capped.

        Each path is read through the quantile function of its part; its fall is capped so
        that the delay falls at most ``jitter_max_fall`` seconds per second (the parts of
        paretonormal share the cap by their weights).
        """
        c = self.config
        tau = c.jitter_correlation_s
        if c.jitter_s == 0.0 or c.jitter_model != 'time':
            return DrainingDelayPath(tau, rng), DrainingDelayPath(tau, rng2)
        cap = c.jitter_max_fall / c.jitter_s  # standardised jitter per second
        dist = c.jitter_distribution
        if dist == 'paretonormal':
            w_sum = (0.25 + 0.75) / math.hypot(0.25, 0.75)
            return (DrainingDelayPath(tau, rng, _pareto_slope, cap / w_sum),
                    DrainingDelayPath(tau, rng2, _normal_slope, cap / w_sum))
        slope = {'uniform': _uniform_slope, 'normal': _normal_slope,
                 'pareto': _pareto_slope}.get(dist) or self._table_slope
        return DrainingDelayPath(tau, rng, slope, cap), DrainingDelayPath(tau, rng2)

    def _table_slope(self, log_odds: np.ndarray) -> np.ndarray:
        t = self._table
        u = 1.0 / (1.0 + np.exp(-log_odds))
        x = np.interp(u * (t.size - 1), np.arange(t.size), t)
        return np.gradient(x, log_odds)

    def _standard_jitter(self) -> float:
        """Return a zero-mean, unit-scale draw of the configured distribution."""
        dist = self.config.jitter_distribution
        rng = self._rng
        if dist == 'table':
            return self._table_quantile(rng.random())
        if dist == 'uniform':
            return rng.uniform(-1.0, 1.0)
        if dist == 'normal':
            return rng.standard_normal()
        pareto = _standard_pareto(rng.pareto(_PARETO_SHAPE))
        if dist == 'pareto':
            return pareto
        return _paretonormal(rng.standard_normal(), pareto)

    def marginal_delays_s(self, n: int) -> np.ndarray:
        """Return ``n`` independent draws of this link's delay (s): its marginal, at once.

        What :meth:`on_message` delivers one message at a time on a link configured as
        ``jitter_model='per_message'`` without correlation, loss, order, rate, slots or a
        trace: ``max(0, delay_s + jitter_s * e)``, ``e`` the configured distribution's
        standardised draw. With every distribution but ``paretonormal`` the draws are the
        per-message ones of the same seed, in order; ``paretonormal`` draws its Pareto and
        normal parts as two arrays (the same distribution, another sequence). The link's
        reference (link_stats.configured_reference) takes its 200 000 draws here: 0.1 s
        instead of 4 s one message at a time.
        """
        c = self.config
        if c.trace_times_s:
            raise LatencyError('marginal_delays_s: a delay trace makes the delay depend on time')
        n = int(n)
        dist, rng = c.jitter_distribution, self._rng
        if c.jitter_s == 0.0:
            e = np.zeros(n)
        elif dist == 'table':
            t = self._table
            e = np.interp(rng.random(n) * (t.size - 1), np.arange(t.size), t)
        elif dist == 'uniform':
            e = rng.uniform(-1.0, 1.0, n)
        elif dist == 'normal':
            e = rng.standard_normal(n)
        else:
            e = _standard_pareto(rng.pareto(_PARETO_SHAPE, n))
            if dist != 'pareto':
                e = _paretonormal(rng.standard_normal(n), e)
        return np.maximum(0.0, c.delay_s + c.jitter_s * e)

    def _table_quantile(self, u: float) -> float:
        """Return the table's quantile at probability ``u`` (linear between its points)."""
        t = self._table
        x = u * (t.size - 1)
        k = min(int(x), t.size - 2)
        return float(t[k] + (x - k) * (t[k + 1] - t[k]))

    def _time_jitter(self, arrival_s: float) -> float:
        """Return the time model's standardised jitter at ``arrival_s`` (s)."""
        dist = self.config.jitter_distribution
        log_odds = self._paths[0].log_odds(arrival_s)
        if dist == 'table':
            return self._table_quantile(_expit(log_odds))
        if dist == 'normal':
            return _standard_normal_from_log_odds(log_odds)
        if dist == 'uniform':
            return math.tanh(0.5 * log_odds)  # 2 u - 1
        pareto = _standard_pareto_from_log_odds(log_odds)
        if dist == 'pareto':
            return pareto
        return _paretonormal(_standard_normal_from_log_odds(self._paths[1].log_odds(arrival_s)),
                             pareto)

    def _jitter(self, arrival_s: float) -> float:
        c = self.config
        if c.jitter_s == 0.0:
            return 0.0
        if c.jitter_model == 'time':
            return c.jitter_s * self._time_jitter(arrival_s)
        e = self._standard_jitter()
        rho = c.jitter_correlation
        self._z = rho * self._z + math.sqrt(1.0 - rho * rho) * e if rho > 0.0 else e
        return c.jitter_s * self._z

    def _lost(self) -> bool:
        c = self.config
        lost = False
        if c.loss_probability > 0.0:
            p, rho = c.loss_probability, c.loss_correlation
            q = p + rho * (1.0 - p) if self._lost_last else p * (1.0 - rho)
            lost = self._rng.random() < q
            self._lost_last = lost
        if c.ge_p > 0.0:
            # state transition first, then loss in the new state (netem gemodel order)
            if self._ge_bad:
                self._ge_bad = not (self._rng.random() < c.ge_r)
            else:
                self._ge_bad = self._rng.random() < c.ge_p
            loss = c.ge_loss_bad if self._ge_bad else c.ge_loss_good
            lost = (self._rng.random() < loss) or lost
        if c.loss_state_p13 > 0.0 or c.loss_state_p14 > 0.0:
            lost = self._four_state_lost() or lost
        return lost

    def _four_state_lost(self) -> bool:
        """One step of netem's 4-state loss chain; lost when it enters state 3 or 4."""
        c, r, s = self.config, self._rng.random(), self._loss_state
        if s == 1:
            s = 4 if r < c.loss_state_p14 else 3 if r < c.loss_state_p14 + c.loss_state_p13 else 1
        elif s == 2:
            s = 3 if r < c.loss_state_p23 else 2
        elif s == 3:
            s = 2 if r < c.loss_state_p32 else 1 if r < c.loss_state_p32 + c.loss_state_p31 else 3
        else:
            s = 1
        self._loss_state = s
        return s in (3, 4)

    def _reordered(self) -> bool:
        """Decide netem's reorder: after gap - 1 delayed messages, the next goes at once."""
        c = self.config
        if self._reorder_count < c.reorder_gap - 1:
            self._reorder_count += 1
            return False
        p, rho = c.reorder_probability, c.reorder_correlation
        q = p + rho * (1.0 - p) if self._reorder_last else p * (1.0 - rho)
        now = self._rng.random() < q
        self._reorder_last = now
        self._reorder_count = 0 if now else self._reorder_count + 1
        return now

    def base_delay_s(self, arrival_s: float) -> float:
        """Delay before jitter (s) at an arrival time."""
        c = self.config
        d = c.delay_s
        if c.trace_times_s:
            if self._t_first is None:
                self._t_first = arrival_s
            d += float(np.interp(arrival_s - self._t_first, c.trace_times_s, c.trace_delays_s))
        return d

    def _rate_release(self, ready_s: float, size_bytes: int) -> float:
        """Return the release under a rate (netem): one at a time, (size + overhead) / rate."""
        c = self.config
        start = max(ready_s, self._tx_end)
        self._tx_end = start + (size_bytes + c.rate_overhead_bytes) / c.rate_bytes_per_s
        return self._tx_end

    def _slot_boundary(self, k: int) -> float:
        """Return slot ``k``'s boundary, k = the last one used or the one after it."""
        c = self.config
        if not c.slot_max_s or c.slot_max_s == c.slot_s:
            return self._slot_t0 + k * c.slot_s  # a fixed grid, exact
        if k == 0:
            return self._slot_t0
        return self._slot_b + float(self._slot_rng.uniform(c.slot_s, c.slot_max_s))

    def _slot_release(self, ready_s: float, size_bytes: int) -> float:
        """Return the release under slots (netem): the next slot boundary with room left."""
        c = self.config
        k, b = self._slot_k, self._slot_b
        if not c.slot_max_s or c.slot_max_s == c.slot_s:  # a fixed grid: straight to the slot
            k = max(math.ceil((ready_s - self._slot_t0) / c.slot_s - 1e-9), k, 0)
            b = self._slot_boundary(k)
        elif k < 0:
            k, b = 0, self._slot_boundary(0)
        full = k == self._slot_k and (
            (c.slot_max_messages and self._slot_used >= c.slot_max_messages)
            or (c.slot_max_bytes and self._slot_used
                and self._slot_bytes + size_bytes > c.slot_max_bytes))
        while b < ready_s - 1e-9 or full:
            self._slot_b = b
            k, b = k + 1, self._slot_boundary(k + 1)
            full = False
        if k != self._slot_k:
            self._slot_k, self._slot_used, self._slot_bytes = k, 0, 0
        self._slot_b = b
        self._slot_used += 1
        self._slot_bytes += size_bytes
        return b

    def _floor_after(self, arrival_s: float, base_s: float, jitter_s: float) -> float:
        """Return a time before which no message arriving after ``arrival_s`` leaves (s).

        In the time model the delay path falls slower than time passes (``jitter_max_fall``
        at most 1 s/s), so a later arrival ``t`` leaves at ``t + d(t) >= arrival + d``; a
        per-message draw of bounded support leaves at least ``t + delay_s - jitter_s``.
        A reorder (sent at once), a delay trace (any fall) or an unbounded per-message draw
        give no bound beyond the arrival itself.
        """
        c = self.config
        if c.reorder_probability > 0.0 or c.trace_times_s:
            return arrival_s
        if c.jitter_s == 0.0 or c.jitter_model == 'time':
            return arrival_s + max(0.0, base_s + jitter_s)
        lowest = {'uniform': -1.0,
                  'table': float(self._table.min()) if self._table.size else None,
                  'pareto': (1.0 - _PARETO_MEAN) / _PARETO_SD}.get(c.jitter_distribution)
        if lowest is None or c.jitter_correlation > 0.0:  # AR(1) leaves the draw's support
            return arrival_s
        return arrival_s + max(0.0, base_s + c.jitter_s * lowest)

    def earliest_release_s(self) -> float:
        """Return a time (s) before which no message arriving after the last one leaves.

        ``-inf`` before the first message and after a live change. With the order kept,
        every later message leaves after the last one's release; rate and slots only delay.
        delay_node's release thread takes its input by then, and need not wake for each
        arrival.
        """
        if self.config.preserve_order:
            return max(self._floor_s, self._last_release)
        return self._floor_s

    def on_message(self, arrival_s: float, size_bytes: int = 0) -> Decision:
        """Decide the fate of the message arriving at ``arrival_s`` (s).

        ``size_bytes`` (the serialised message) matters only with a ``rate``.
        """
        seq = self.seq
        self.seq += 1
        self.received += 1
        if self._slot_t0 is None:
            self._slot_t0 = arrival_s
        base = self.base_delay_s(arrival_s)
        # Draw everything in a fixed order so one seed gives one sequence.
        jitter = self._jitter(arrival_s)
        self._floor_s = self._floor_after(arrival_s, base, jitter)
        lost = self._lost()
        dup = (
            self.config.duplicate_probability > 0.0
            and self._rng.random() < self.config.duplicate_probability
        )
        if lost:
            self.dropped += 1
            return Decision(seq, True, (), math.nan, False)
        # stages: the delay path, the order, then the link's sending (rate) and its slots;
        # the order compares the delayed times, not what rate and slots made of them
        release = arrival_s + max(0.0, base + jitter)
        if self.config.reorder_probability > 0.0 and self._reordered():
            release = arrival_s  # sent at once, ahead of the ones still delayed (netem)
        if self.config.preserve_order and release < self._last_release:
            release = self._last_release
            self.held_back += 1
        self._last_release = max(self._last_release, release)
        if self.config.rate_bytes_per_s > 0.0:
            release = self._rate_release(release, size_bytes)
        if self.config.slot_s > 0.0:
            release = self._slot_release(release, size_bytes)
        copies = (release, release) if dup else (release,)
        self.duplicated += int(dup)
        self.released += len(copies)
        return Decision(seq, False, copies, release - arrival_s, dup)
