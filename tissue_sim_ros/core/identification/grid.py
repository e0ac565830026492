"""A matrix of synthetic cases with hidden effects, and how the diagnosis does on each.

A *cell* is one dataset: a base regime (model and its true parameters), a protocol (four
experiments on one specimen), a noise (level, colour, sampling rate) and a hidden effect
(or none: a clean control, where the base model is the truth). :func:`run_cell` makes the
data, runs :func:`~tissue_sim_ros.core.identification.diagnosis.diagnose` and scores it:

* hidden effect: *hit* when the recommendation is that effect (any form), *declared* when
  the diagnosis lists it as not identifiable from the data (the right answer for a
  protocol that cannot show it), otherwise a miss; the refit with the true effect is
  reported as a ratio to the true noise (:func:`refit_with_truth`);
* clean: a *false discovery* when anything is recommended;
* two hidden effects (``effect`` "a+b", PAIR_GRID): the diagnosis iterated for PAIR_ROUNDS
  rounds, a *hit* when it names both, *partial* when only one (``absorbed`` says whether
  the other is absorbed: the true model without it within ABSORBED), else a miss; the
  refit is the default fit of the true model.

A hidden effect the base model absorbs (refit without it within 2 % of the RMSE of the
refit with it: other base values reproduce the data to within the noise, e.g. a contact
offset under exponential springs) cannot be told from the data: when nothing is
recommended such a cell is *absorbed by the base*, reported but not counted in the hit
rate; naming another effect there is still a miss.

The regimes differ where the diagnosis was tuned: the seed's base values (0.3 s and 100 s
branches), Table 10.1's own linear set (173 s and 196 s: two branches a fit cannot tell
apart), Table 10.1's nonlinear set (385 s and 3.2 h: slow, near-unidentifiable branches)
and a nonlinear tissue with fast branches (0.6 s, 60 s).
"""

from __future__ import annotations

from dataclasses import dataclass
import itertools
import math
import time
from typing import Callable, Iterable

import numpy as np

from tissue_sim_ros.core.identification.effects import EFFECTS, form_of, ModelSpec, split_effect
from tissue_sim_ros.core.identification.fitting import fit
from tissue_sim_ros.core.identification.synth import (
    DAQ_RATE_HZ,
    load_hold,
    load_hold_unload,
    seed_experiment_protocols,
    SYNTH_BASE_VALUES,
    synthesize,
    TRUE_EFFECT_VALUES,
    true_parameters,
)
from tissue_sim_ros.core.mechanics import trajectories as P
from tissue_sim_ros.core.mechanics.presets import parameter_set_named


__all__ = ['REGIMES', 'PROTOCOLS', 'NOISES', 'Cell', 'cells', 'cell_data', 'effect_size',
           'run_cell', 'summarise', 'grid_effects', 'rotated_grid', 'SMALL_GRID', 'LARGE_GRID',
           'LAG_GRID', 'PAIR_GRID']


def _table_values(set_name: str) -> dict:
    return {p.name: p.value for p in parameter_set_named(set_name)}


# name -> (base model, true base values, what it stands for)
REGIMES: dict[str, tuple[str, Callable[[], dict], str]] = {
    'seed-linear': ('wiechert-linear', lambda: dict(SYNTH_BASE_VALUES['wiechert-linear']),
                    'linear Wiechert, branches 0.3 s and 100 s (the seed-sized specimen)'),
    'table10.1-linear': ('wiechert-linear', lambda: _table_values('takacs-linear'),
                         'Table 10.1 linear set: branches 173 s and 196 s (not separable)'),
    'fast-nonlinear': ('wiechert-nonlinear',
                       lambda: dict(SYNTH_BASE_VALUES['wiechert-nonlinear']),
                       'nonlinear Wiechert, fast branches 0.6 s and 60 s'),
    'table10.1-nonlinear': ('wiechert-nonlinear', lambda: _table_values('takacs-nonlinear'),
                            'Table 10.1 nonlinear set: slow branches 385 s and 3.2 h'),
}

_MM_MIN = P.MM_PER_MIN


def _step_holds() -> list[P.Protocol]:
    # near-steps (750 mm/min) to three depths and the last one again: one rate only
    return [load_hold_unload(750 * _MM_MIN, d * 1e-3, 15.0, f'step{d:g}mm' + tag)
            for d, tag in ((2.5, ''), (3.5, ''), (4.0, ''), (4.0, '-repeat'))]


def _ramps() -> list[P.Protocol]:
    # ramps at three rates to one depth, and the middle rate repeated
    return [load_hold_unload(r * _MM_MIN, 3.6e-3, 8.0, f'ramp{r:g}' + tag)
            for r, tag in ((10, ''), (50, ''), (250, ''), (50, '-repeat'))]


def _depth_sequence() -> list[P.Protocol]:
    # one rate (100 mm/min), deeper each time: 2, 3, 4, 5 mm
    return [load_hold_unload(100 * _MM_MIN, d * 1e-3, 8.0, f'depth{d:g}mm') for d in (2, 3, 4, 5)]


def _ramps_into_hold() -> list[P.Protocol]:
    # loading only (no unloading, no reversal): ramps at 20 and 100 mm/min, a 40 mm/s ramp
    # and a 750 mm/min step into a 60 s hold; a lag shows only at the corners into holds
    return [load_hold(20 * _MM_MIN, 3.6e-3, 8.0, 'ramp20-hold'),
            load_hold(100 * _MM_MIN, 3.6e-3, 8.0, 'ramp100-hold'),
            load_hold(40e-3, 3.6e-3, 8.0, 'ramp40mm_s-hold'),
            load_hold(750 * _MM_MIN, 4.0e-3, 60.0, 'step750-hold60')]


def _sampled_steps() -> list[P.Protocol]:
    # near-steps (750 mm/min) to 2, 3, 4 and 5 mm, each into a hold, loading only
    return [load_hold(750 * _MM_MIN, d * 1e-3, 10.0, f'step{d:g}mm-hold') for d in (2, 3, 4, 5)]


PROTOCOLS: dict[str, Callable[[], list[P.Protocol]]] = {
    'seed': seed_experiment_protocols,
    'step-holds': _step_holds,
    'ramps': _ramps,
    'depth-sequence': _depth_sequence,
}
# loading-only protocols, where a sensor lag shows only at the corners into holds (the
# diagnosis' misses of the identification issue); in the lag family's grid, not rotated
# over every effect
LOADING_ONLY_PROTOCOLS: dict[str, Callable[[], list[P.Protocol]]] = {
    'ramps-into-hold': _ramps_into_hold,
    'sampled-steps': _sampled_steps,
}
PROTOCOLS.update(LOADING_ONLY_PROTOCOLS)


def _three_ramps() -> list[P.Protocol]:
    # the fit issue's case: ramps to 5 mm at 20, 100 and 750 mm/min, each held and unloaded
    return [load_hold_unload(r * _MM_MIN, 5e-3, 8.0, f'ramp{r:g}-5mm') for r in (20, 100, 750)]


def _two_specimens() -> list[P.Protocol]:
    # the seed protocols on two specimens (SPECIMENS), one after the other
    return seed_experiment_protocols() * 2


# protocols of the two-effect cells (not rotated over the single-effect grid)
TWO_EFFECT_PROTOCOLS: dict[str, Callable[[], list[P.Protocol]]] = {
    'three-ramps-5mm': _three_ramps,
    'two-specimens': _two_specimens,
}
PROTOCOLS.update(TWO_EFFECT_PROTOCOLS)
ROTATED_PROTOCOLS = ('seed', 'step-holds', 'ramps', 'depth-sequence')
#: the specimens of the 'two-specimens' protocol (four experiments each), and the second
#: one's force relative to the first's where a specimen factor is hidden
SPECIMENS = ('S1', 'S2')
SPECIMEN_FACTOR = 1.4

# name -> (standard deviation N, lag-1 correlation, sampling rate Hz)
NOISES: dict[str, tuple[float, float, float]] = {
    'white': (4e-3, 0.0, DAQ_RATE_HZ),
    'ar1-0.7': (3e-3, 0.7, DAQ_RATE_HZ),
    'white-50Hz': (4e-3, 0.0, 50.0),
    'ar1-0.7-250Hz': (3e-3, 0.7, 250.0),
    'ar1-0.5-1kHz': (3e-3, 0.5, 1000.0),
    'ar1-0.6-100Hz': (3e-3, 0.6, 100.0),
    'white-1kHz': (4e-3, 0.0, 1000.0),
}

# effects synth cannot hide in one specimen without geometry (finite strain needs the
# specimen's area and height, specimen_stiffness two specimens): their own tests cover them
NOT_IN_GRID = ('finite_strain', 'specimen_stiffness')


# the other forms of an effect are hidden too (each its own row of the grid)
OTHER_FORMS = ('damage_softening:force', 'damage_softening:mullins', 'sensor_lag:second',
               'force_bias:drift')


def grid_effects(base: str) -> list[str]:
    """Return the catalog effects a grid hides in data of model ``base``.

    Every applicable effect in its default form, then the OTHER_FORMS of them.
    """
    spec = ModelSpec(base)
    ids = [eid for eid, eff in EFFECTS.items()
           if eid not in NOT_IN_GRID and eff.applicable(spec)]
    return ids + [f for f in OTHER_FORMS if split_effect(f)[0] in ids]


@dataclass(frozen=True)
class Cell:
    """One synthetic dataset of the grid (``effect`` None: a clean control).

    ``effect_scale`` multiplies the hidden effect's own true values (synth.TRUE_EFFECT_VALUES).
    """

    regime: str
    protocol: str
    noise: str
    effect: str | None
    seed: int = 0
    effect_scale: float = 1.0

    @property
    def effects(self) -> tuple[str, ...]:
        """Return the hidden effects: ``effect``, which may join two with a plus sign."""
        return tuple(self.effect.split('+')) if self.effect else ()

    @property
    def label(self) -> str:
        """Return a one-line name of the cell."""
        size = f' x{self.effect_scale:g}' if self.effect_scale != 1.0 else ''
        return (f'{self.regime}/{self.protocol}/{self.noise}/{self.effect or "clean"}{size}'
                f'#{self.seed}')


def cells(regimes: Iterable[str], protocols: Iterable[str], noises: Iterable[str],
          effects: Iterable[str | None] | None = None, seeds: Iterable[int] = (0,)) -> list[Cell]:
    """Return the cells of a grid: every combination (``effects`` None: all of each base's)."""
    out = []
    for r, p, n, s in itertools.product(regimes, protocols, noises, seeds):
        effs = list(effects) if effects is not None else [None] + grid_effects(REGIMES[r][0])
        for e in effs:
            if e is None or split_effect(e)[0] in grid_effects(REGIMES[r][0]):
                out.append(Cell(r, p, n, e, s))
    return out


def _seed_of(cell: Cell) -> int:
    # a different noise draw per cell, the same on every run
    text = cell.label
    return (cell.seed * 1_000_003 + sum((i + 1) * ord(c) for i, c in enumerate(text))) % 2**31


def cell_data(cell: Cell):
    """Return (experiments, truth ParameterSet, true spec, noise sd N) of a cell."""
    base, values, _ = REGIMES[cell.regime]
    truth_spec = ModelSpec(base, cell.effects)
    sigma, rho, rate = NOISES[cell.noise]
    own = [n for e in cell.effects for n in TRUE_EFFECT_VALUES.get(split_effect(e)[0], {})]
    truth = true_parameters(truth_spec, base_values=values(),
                            scale={n: cell.effect_scale for n in own
                                   if cell.effect_scale != 1.0 and not n.startswith('kappa')})
    if any(split_effect(e)[0] == 'specimen_stiffness' for e in cell.effects):
        truth = truth.with_values({'sscale2': SPECIMEN_FACTOR})
    protocols = PROTOCOLS[cell.protocol]()
    specimens = ([SPECIMENS[i * len(SPECIMENS) // len(protocols)] for i in range(len(protocols))]
                 if cell.protocol == 'two-specimens' else None)
    data, _ = synthesize(truth_spec, sigma, _seed_of(cell), truth, protocols,
                         rate_hz=rate, noise_rho=rho, specimens=specimens)
    return data, truth, truth_spec, sigma


def effect_size(cell: Cell) -> float:
    """RMS (N) of what the hidden effect changes in the clean force, over the noise sd."""
    if cell.effect is None:
        return 0.0
    data, truth, truth_spec, sigma = cell_data(cell)
    with_ = truth_spec.build().simulate(truth, data, 1e-3)
    base = ModelSpec(truth_spec.base)
    base_truth = {n: truth[n].value for n in base.build().parameter_names}
    from tissue_sim_ros.core.identification.effects import parameters_for

    without = base.build().simulate(parameters_for(base.build(), base_truth, 'truth'), data,
                                    1e-3)
    d = np.concatenate([a - b for a, b in zip(with_, without)])
    return float(np.sqrt(np.mean(d * d))) / sigma


REFIT_AGAIN = 1.1  # a candidate fit above this many noise sd is refitted as a user would


def refit_with_truth(spec: ModelSpec, effect: str, data, baseline, candidate, sigma_N: float,
                     starts: int = 3):
    """Return the fit of ``spec`` + the true ``effect``: what a user runs after the verdict.

    The diagnosis' candidate fit (short: warm-started, capped iterations) where it reaches
    REFIT_AGAIN x the noise, else a full fit (``tissue-sim fit --add EFFECT``: ``starts``
    data-scaled starts plus the candidate's and the baseline's values), whichever is lower.
    """
    if candidate is not None and candidate.rmse_N <= REFIT_AGAIN * sigma_N:
        return candidate
    warm = [f.params.values() for f in (candidate, baseline) if f is not None]
    full = fit(spec.plus(effect), data, starts=starts, also_from=warm, uncertainty=False)
    return min([f for f in (candidate, full) if f is not None], key=lambda f: f.rmse_N)


ABSORBED = 1.02  # base refit RMSE within this factor of the true model's: effect absorbed


def run_cell(cell: Cell, starts: int = 3, workers: int = 2) -> dict:
    """Diagnose one cell; return its outcome and figures (see module docstring)."""
    from tissue_sim_ros.core.identification.diagnosis import diagnose

    data, truth, truth_spec, sigma = cell_data(cell)
    spec = ModelSpec(truth_spec.base)
    if len(cell.effects) > 1:
        return _run_pair(cell, data, truth_spec, sigma, starts, workers)
    t0 = time.perf_counter()
    d = diagnose(spec, data, starts=starts, workers=workers)
    seconds = time.perf_counter() - t0
    rec = d.recommended
    row = {
        'cell': cell.label, 'regime': cell.regime, 'protocol': cell.protocol,
        'noise': cell.noise, 'effect': cell.effect, 'seed': cell.seed,
        'samples': int(sum(e.time_s.size for e in data)),
        'recommended': rec, 'seconds': seconds,
        'baseline_over_noise': d.baseline.rmse_N / sigma,
        'noise_estimate_over_true': d.noise_N / sigma,
        'rho_estimate': d.noise_rho,
        'explanation': d.explanation,
        'best': ({k: d.candidates[0].get(k) for k in (
            'effect', 'delta_bic', 'rmse_N', 'cv_rmse_N', 'cv_improvement_t', 'cv_improvement_z',
            'systematic_removed', 'regions_cleared')} if d.candidates else None),
    }
    if cell.effect is None:
        row['outcome'] = 'false discovery' if rec else 'clean'
        return row
    kind = split_effect(cell.effect)[0]
    row['form_named'] = (rec is not None and split_effect(rec)[0] == kind
                         and form_of(rec) == form_of(cell.effect))
    refit = refit_with_truth(spec, cell.effect, data, d.baseline, d.fits.get(cell.effect),
                             sigma, starts)
    row['refit_over_noise'] = refit.rmse_N / sigma
    row['absorbed'] = d.baseline.rmse_N <= ABSORBED * refit.rmse_N
    if rec is not None and split_effect(rec)[0] == kind:
        row['outcome'] = 'hit'
    elif rec is None and kind in d.not_identifiable:
        row['outcome'] = 'declared not identifiable'
    elif rec is None and row['absorbed']:
        row['outcome'] = 'absorbed by the base'
    else:  # nothing found where something shows, or another effect named
        row['outcome'] = 'miss'
    return row


#: rounds in which the diagnosis must name both effects of a two-effect cell (one each)
PAIR_ROUNDS = 2


def _run_pair(cell: Cell, data, truth_spec: ModelSpec, sigma: float, starts, workers: int
              ) -> dict:
    """Diagnose a two-effect cell for PAIR_ROUNDS rounds; *hit* when both are named."""
    from tissue_sim_ros.core.identification.diagnosis import diagnose_iteratively

    t0 = time.perf_counter()
    rounds = diagnose_iteratively(ModelSpec(truth_spec.base), data, max_rounds=PAIR_ROUNDS,
                                  starts=starts, workers=workers)
    seconds = time.perf_counter() - t0
    named = [d.recommended for d in rounds if d.recommended]
    kinds = {split_effect(e)[0] for e in cell.effects}
    found = {split_effect(n)[0] for n in named}
    refit = fit(truth_spec, data, uncertainty=False)
    absorbed = False
    if found == kinds:
        outcome = 'hit'
    elif found and found <= kinds:
        outcome = 'partial'
        # the one not named: do the data tell it apart (as ABSORBED for one effect)?
        without = fit(ModelSpec(truth_spec.base, tuple(
            e for e in cell.effects if split_effect(e)[0] in found)), data, uncertainty=False)
        absorbed = without.rmse_N <= ABSORBED * refit.rmse_N
    else:
        outcome = 'miss'
    return {
        'cell': cell.label, 'regime': cell.regime, 'protocol': cell.protocol,
        'noise': cell.noise, 'effect': cell.effect, 'seed': cell.seed,
        'samples': int(sum(e.time_s.size for e in data)),
        'recommended': '+'.join(named) or None, 'rounds': named, 'seconds': seconds,
        'baseline_over_noise': rounds[0].baseline.rmse_N / sigma,
        'final_over_noise': (rounds[-1].baseline.rmse_N / sigma if not rounds[-1].recommended
                             else min(c['rmse_N'] for c in rounds[-1].candidates) / sigma),
        'refit_over_noise': refit.rmse_N / sigma, 'refit_starts': refit.starts,
        'outcome': outcome, 'form_named': found == kinds, 'absorbed': absorbed,
        'explanation': rounds[-1].explanation,
    }


def summarise(rows: list[dict]) -> dict:
    """Return hit rate, false-discovery rate, refit/noise and time over ``rows``."""
    hidden = [r for r in rows if r['effect'] is not None]
    judged = [r for r in hidden if r['outcome'] in ('hit', 'partial', 'miss')]
    clean = [r for r in rows if r['effect'] is None]
    refits = [r['refit_over_noise'] for r in hidden
              if not math.isnan(r.get('refit_over_noise', math.nan))]
    return {
        'cells': len(rows),
        'hidden': len(hidden),
        'hits': sum(r['outcome'] == 'hit' for r in judged),
        'partial': sum(r['outcome'] == 'partial' for r in judged),
        'judged': len(judged),
        'declared_not_identifiable': sum(r['outcome'] == 'declared not identifiable'
                                         for r in hidden),
        'absorbed': sum(r['outcome'] == 'absorbed by the base' for r in hidden),
        'hit_rate': (sum(r['outcome'] == 'hit' for r in judged) / len(judged)
                     if judged else math.nan),
        'clean': len(clean),
        'false_discoveries': sum(r['outcome'] == 'false discovery' for r in clean),
        'clean_rate': (sum(r['outcome'] == 'clean' for r in clean) / len(clean)
                       if clean else math.nan),
        'refit_over_noise_max': max(refits) if refits else math.nan,
        'refits_within_1.3': sum(x <= 1.3 for x in refits),
        'refits': len(refits),
        'seconds_median': float(np.median([r['seconds'] for r in rows])) if rows else math.nan,
        'seconds_max': max((r['seconds'] for r in rows), default=math.nan),
    }


# the CI grid: one cell of each hard case the issue found, plus clean controls
SMALL_GRID = [
    # the issue's case: a 1 mm contact offset on Table 10.1's slow nonlinear tissue
    Cell('table10.1-nonlinear', 'seed', 'white', 'contact_offset', effect_scale=1e-3 / 3e-4),
    Cell('seed-linear', 'step-holds', 'white', 'damage_softening:force'),
    Cell('fast-nonlinear', 'depth-sequence', 'white', 'damage_softening:mullins'),
    Cell('seed-linear', 'seed', 'ar1-0.7', None),
    Cell('table10.1-linear', 'ramps', 'white', None),
    Cell('fast-nonlinear', 'depth-sequence', 'ar1-0.7', 'lateral_tension'),
    Cell('seed-linear', 'ramps', 'ar1-0.7-250Hz', 'sensor_lag'),
]


def rotated_grid(regimes: Iterable[str], noises: Iterable[str], seeds: Iterable[int] = (0,)
                 ) -> list[Cell]:
    """Return every regime x noise x effect, the protocol rotating over the cells.

    Clean controls on every protocol (false discoveries are rarer than misses, so they
    need more cells to be seen).
    """
    names = list(ROTATED_PROTOCOLS)
    out, i = [], 0
    for s, r, n in itertools.product(seeds, regimes, noises):
        out += [Cell(r, p, n, None, s) for p in names]
        for e in grid_effects(REGIMES[r][0]):
            out.append(Cell(r, names[i % len(names)], n, e, s))
            i += 1
    return out


# the bench grid: every regime x noise x effect, the four protocols rotating over the
# cells, clean controls on every protocol, and a sampling-rate sweep
LARGE_GRID = rotated_grid(REGIMES, ('white', 'ar1-0.7', 'ar1-0.7-250Hz'), seeds=(0,)) + [
    # sampling rates: 50 Hz white, 1 kHz coloured
    Cell(r, p, n, e) for r, n in (('seed-linear', 'white-50Hz'), ('fast-nonlinear', 'white-50Hz'),
                                  ('seed-linear', 'ar1-0.5-1kHz'))
    for p, e in (('seed', None), ('ramps', 'lateral_tension'), ('step-holds', 'sensor_lag'))]

# the sensor-lag family (the identification issue's misses): loading-only protocols, where a
# lag shows only at the corners into holds, 50 Hz to 1 kHz, white and AR(1) noise, time
# constants of 5, 30 and 100 ms (TRUE_EFFECT_VALUES' 0.25 s scaled), and clean controls
LAG_TAUS_S = (0.005, 0.03, 0.1)
LAG_GRID = [
    Cell(r, p, n, e, effect_scale=(tau / TRUE_EFFECT_VALUES['sensor_lag']['tau_sensor']
                                   if e else 1.0))
    for r in ('seed-linear', 'fast-nonlinear')
    for p in LOADING_ONLY_PROTOCOLS
    for n in ('white', 'ar1-0.6-100Hz', 'white-50Hz', 'white-1kHz')
    for e, tau in [(None, 0.0)] + [('sensor_lag', t) for t in LAG_TAUS_S]]

# two hidden effects at once (the fit issue): an onset and a lag, an offset and a bias,
# damage and a specimen factor; the diagnosis must name both in PAIR_ROUNDS rounds
PAIRS = (
    ('three-ramps-5mm', 'lateral_tension+sensor_lag'),
    ('seed', 'contact_offset+force_bias'),
    ('two-specimens', 'damage_softening+specimen_stiffness:S1,S2'),
)
PAIR_GRID = [Cell(r, p, n, e, seed) for r in ('seed-linear', 'fast-nonlinear')
             for n in ('white', 'ar1-0.7') for p, e in PAIRS for seed in (0,)]
