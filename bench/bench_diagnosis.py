"""Fitting and diagnosis figures (reported, never asserted).

    .venv/bin/python bench/bench_diagnosis.py [--json bench/results-diagnosis.json]
    .venv/bin/python bench/bench_diagnosis.py --grid large [--json G.json]

* ``--grid small|large|lag|pairs``: the effects x regimes x noise matrix of
  ``identification.grid`` (hidden effect named first, false discoveries on clean cells,
  refit with the true effect / noise, seconds per diagnose), one line per cell as it
  finishes and a table per regime and noise; ``lag``: the sensor-lag family on
  loading-only protocols.

* nonlinear Wiechert fitted to 4 experiments (synthetic seed protocols, 62.5 Hz):
  goal <= 2 s; reported for 1 and 3 starts.
* full diagnose of a 4-experiment dataset against all applicable effects: goal <= 30 s on
  2 cores, with progress shown.
* the real phantom data: error of wiechert-linear before and after the recommended effect.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
import statistics
import time

from tissue_sim_ros.core.identification.diagnosis import diagnose
from tissue_sim_ros.core.identification.effects import ModelSpec
from tissue_sim_ros.core.identification.fitting import fit
from tissue_sim_ros.core.identification.synth import synthesize
from tissue_sim_ros.core.io.phantom import read_phantom_folder


PHANTOM = Path(__file__).resolve().parents[1] / 'tissue_sim_ros' / 'data' / 'phantom' / 'EF30_0T'


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--json')
    ap.add_argument('--grid', choices=('small', 'large', 'lag', 'pairs'))
    ap.add_argument('--first', type=int, default=0,
                    help='with --grid: start at this cell (0-based), e.g. to finish a run')
    ap.add_argument('--side-by-side', action='store_true',
                    help='diagnoses with and without the data-chosen starts on the same '
                    'cells, alternating, medians')
    ap.add_argument('--table-from', metavar='GRID.json',
                    help='print the markdown table of a grid run written with --json')
    args = ap.parse_args()
    if args.side_by_side:
        side_by_side()
        return
    if args.table_from:
        markdown_table(json.loads(Path(args.table_from).read_text()))
        return
    if args.grid:
        run_grid(args.grid, args.json, args.first)
        return
    res = {}
    spec = ModelSpec('wiechert-nonlinear')
    data, _ = synthesize(spec, noise_N=0.005, seed=1)
    n = sum(e.time_s.size for e in data)
    fit(spec, data[:1], starts=1)  # compile
    for starts in (1, 3):
        runs = []
        for _ in range(3):
            t0 = time.perf_counter()
            r = fit(spec, data, starts=starts)
            runs.append(time.perf_counter() - t0)
        res[f'fit_wiechert_nonlinear_{starts}_starts_s'] = statistics.median(runs)
        print(
            f'fit wiechert-nonlinear, 4 experiments, {n} samples, {starts} start(s):'
            f' {statistics.median(runs):.2f} s median (goal <= 2 s), RMSE {r.rmse_N:.4f} N,'
            f' {r.nfev} evaluations'
        )
    base = ModelSpec('wiechert-linear')
    data, _ = synthesize(base.plus('lateral_tension'), noise_N=0.004, seed=2)
    t0 = time.perf_counter()
    d = diagnose(base, data, progress=lambda m: print('  ' + m, flush=True))
    res['diagnose_s'] = time.perf_counter() - t0
    res['diagnose_candidates'] = len(d.candidates)
    print(
        f'diagnose wiechert-linear vs {len(d.candidates)} applicable effects:'
        f' {res["diagnose_s"]:.1f} s (goal <= 30 s), recommended {d.recommended}'
    )
    phantom = read_phantom_folder(PHANTOM, every=2)
    t0 = time.perf_counter()
    d = diagnose(base, phantom, progress=None)
    best = d.candidates[0]
    res['phantom'] = {
        'baseline_rmse_N': d.baseline.rmse_N,
        'recommended': d.recommended,
        'best_rmse_N': best['rmse_N'],
        'factor': d.baseline.rmse_N / best['rmse_N'],
        'seconds': time.perf_counter() - t0,
    }
    print(
        f'phantom EF30_0T ({len(phantom)} tests): wiechert-linear {d.baseline.rmse_N:.2f} N -> '
        f'+{best["effect"]} {best["rmse_N"]:.2f} N (factor {res["phantom"]["factor"]:.0f}), '
        f'{res["phantom"]["seconds"]:.1f} s'
    )
    if args.json:
        Path(args.json).write_text(json.dumps(res, indent=2))


def run_grid(which: str, json_path: str | None, first: int = 0) -> None:
    """Diagnose every cell of a grid; print per cell, per regime x noise and overall."""
    from tissue_sim_ros.core.identification import grid as G

    todo = {'small': G.SMALL_GRID, 'large': G.LARGE_GRID, 'lag': G.LAG_GRID,
            'pairs': G.PAIR_GRID}[which][first:]
    rows = []
    t0 = time.perf_counter()
    for i, cell in enumerate(todo):
        r = G.run_cell(cell)
        rows.append(r)
        print(f'[{i + 1}/{len(todo)} {time.perf_counter() - t0:5.0f} s] {cell.label:<62}'
              f' {r["outcome"]:<26} rec {r["recommended"]}  refit/noise'
              f' {r.get("refit_over_noise", float("nan")):.2f}  {r["seconds"]:.1f} s', flush=True)
        if json_path:
            Path(json_path).write_text(json.dumps(rows, indent=1, default=float))
    print()
    print(f'{"regime":<22}{"noise":<16}{"hits":>9}{"clean":>8}{"absorbed":>9}{"not id.":>8}'
          f'{"refit/noise max":>16}{"s median":>10}')
    for reg in dict.fromkeys(r['regime'] for r in rows):
        for noise in dict.fromkeys(r['noise'] for r in rows):
            sub = [r for r in rows if r['regime'] == reg and r['noise'] == noise]
            if sub:
                _table_row(reg, noise, G.summarise(sub))
    _table_row('all', '', G.summarise(rows))
    for r in rows:
        if r['outcome'] in ('miss', 'false discovery'):
            print(f'{r["outcome"]}: {r["cell"]}: {r["explanation"][:400]}')


def side_by_side(repeats: int = 2) -> None:
    """Diagnose four grid cells with and without the data-chosen starts, alternating; medians.

    Old: the guess and seeded perturbations only (``fitting.DATA_STARTS = False``, the
    strategy before starts.py); new: plus the onset profile, the holds' relaxation times
    and the lag from the residual.
    """
    from tissue_sim_ros.core.identification import diagnosis as D
    from tissue_sim_ros.core.identification import fitting as F
    from tissue_sim_ros.core.identification import grid as G

    todo = [G.Cell('seed-linear', 'seed', 'white', 'lateral_tension'),
            G.Cell('fast-nonlinear', 'depth-sequence', 'ar1-0.7', 'lateral_tension'),
            G.Cell('table10.1-nonlinear', 'ramps', 'white', 'contact_offset'),
            G.Cell('seed-linear', 'step-holds', 'white', 'extra_relaxation')]
    for cell in todo:
        data, _, truth_spec, _ = G.cell_data(cell)
        spec = ModelSpec(truth_spec.base)
        times = {'old': [], 'new': []}
        recs = {}
        for r in range(repeats):
            for name in (('old', 'new') if r % 2 == 0 else ('new', 'old')):
                F.DATA_STARTS = name == 'new'
                t0 = time.perf_counter()
                d = D.diagnose(spec, data, workers=2)
                times[name].append(time.perf_counter() - t0)
                recs[name] = d.recommended
        F.DATA_STARTS = True
        old, new = statistics.median(times['old']), statistics.median(times['new'])
        print(f'{cell.label}: old {old:.1f} s ({recs["old"]}), new {new:.1f} s'
              f' ({recs["new"]}), new/old {new / old:.2f}', flush=True)


def markdown_table(rows: list[dict]) -> None:
    """Print the per regime x noise summary of a grid run as a markdown table."""
    from tissue_sim_ros.core.identification import grid as G

    print('| regime | noise | named first | nothing on clean data | absorbed / not'
          ' identifiable | refit with the true effect / noise (max) | diagnose s (median) |')
    print('|---|---|---|---|---|---|---|')
    groups = [(reg, noise) for reg in dict.fromkeys(r['regime'] for r in rows)
              for noise in dict.fromkeys(r['noise'] for r in rows)]
    for reg, noise in groups + [('all', '')]:
        sub = [r for r in rows if reg == 'all' or (r['regime'] == reg and r['noise'] == noise)]
        if not sub:
            continue
        s = G.summarise(sub)
        print(f'| {reg} | {noise} | {s["hits"]}/{s["judged"]} |'
              f' {s["clean"] - s["false_discoveries"]}/{s["clean"]} |'
              f' {s["absorbed"]} / {s["declared_not_identifiable"]} |'
              f' {s["refit_over_noise_max"]:.2f} | {s["seconds_median"]:.1f} |')


def _table_row(regime: str, noise: str, s: dict) -> None:
    print(f'{regime:<22}{noise:<16}{s["hits"]:>4}/{s["judged"]:<4}'
          f'{s["clean"] - s["false_discoveries"]:>4}/{s["clean"]:<3}{s["absorbed"]:>9}'
          f'{s["declared_not_identifiable"]:>8}{s["refit_over_noise_max"]:>16.2f}'
          f'{s["seconds_median"]:>10.1f}')


if __name__ == '__main__':
    main()
