"""Whether the default fit of the true model finds the optimum (reported, never asserted).

    .venv/bin/python bench/bench_optimum.py --cells pairs|small|large-every-3[-from-1] [--json F]

For every cell of a grid (``identification.grid``) with hidden effects, the true model
(base + the hidden effects) is fitted three ways, in one run:

* **new**: the default fit (``starts="auto"``: data-chosen starts, the stopping rule);
* **old**: the former default (3 starts: the guess and two perturbations, no data-chosen
  starts), run next to it (alternating which runs first) for the time ratio;
* **reference**: ``check_optimum`` from CHECK_STARTS (30) starts, which also starts at
  the better of the two; the best of all is the optimum.

Printed per cell: each fit's RMSE over the reference's and over the noise, seconds, and
how many of the default fit's starts reached its best. The summary gives the share of
cells where the default fit is within 1.05x of the best of 30 starts (the fit issue's
goal: >= 98 %), for old and new, and the median time ratio new/old on single-effect cells
(goal <= 2). Quote it with the machine's ``Stepper.step`` median (bench_core.py).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
import statistics
import time

from tissue_sim_ros.core.identification import grid as G
from tissue_sim_ros.core.identification.fitting import check_optimum, CHECK_STARTS, fit

#: the fit issue's bar: the default fit within this factor of the best of 30 starts
WITHIN = 1.05


def _cells(which: str) -> list:
    if which == 'pairs':
        return G.PAIR_GRID
    if which == 'small':
        return [c for c in G.SMALL_GRID if c.effect]
    if which.startswith('large-every-'):  # large-every-N or large-every-N-from-K
        parts = which.removeprefix('large-every-').split('-from-')
        every, first = int(parts[0]), int(parts[1]) if len(parts) > 1 else 0
        hidden = [c for c in G.LARGE_GRID if c.effect]
        return hidden[first::every]
    if which.startswith('@'):  # @FILE: the cells named in FILE, one label per line
        wanted = Path(which[1:]).read_text().split('\n')
        known = {c.label: c for c in G.LARGE_GRID + G.PAIR_GRID + G.SMALL_GRID}
        unknown = [w for w in wanted if w.strip() and w.strip() not in known]
        if unknown:
            raise SystemExit(f'--cells {which}: unknown cells {unknown}')
        return [known[w.strip()] for w in wanted if w.strip()]
    raise SystemExit(f'--cells {which!r}: expected pairs, small, large-every-N[-from-K] or @FILE')


def run(cells: list, reference_starts: int, json_path: str | None) -> list[dict]:
    """Fit every cell's true model the three ways; print and return one row per cell."""
    rows = []
    t_all = time.perf_counter()
    for i, cell in enumerate(cells):
        data, _, truth_spec, sigma = G.cell_data(cell)
        order = ('new', 'old') if i % 2 == 0 else ('old', 'new')
        fits, seconds = {}, {}
        for which in order:
            kw = {} if which == 'new' else {'starts': 3, 'data_starts': False}
            t0 = time.perf_counter()
            fits[which] = fit(truth_spec, data, uncertainty=False, **kw)
            seconds[which] = time.perf_counter() - t0
        t0 = time.perf_counter()
        check = check_optimum(min(fits.values(), key=lambda f: f.rmse_N), data,
                              starts=reference_starts)
        seconds['reference'] = time.perf_counter() - t0
        best = min(check.best_rmse_N, *(f.rmse_N for f in fits.values()))
        row = {
            'cell': cell.label, 'effects': list(cell.effects), 'pair': len(cell.effects) > 1,
            'new_over_best': fits['new'].rmse_N / best, 'old_over_best': fits['old'].rmse_N / best,
            'best_over_noise': best / sigma, 'new_over_noise': fits['new'].rmse_N / sigma,
            'seconds_new': seconds['new'], 'seconds_old': seconds['old'],
            'seconds_reference': seconds['reference'],
            'new_starts': {k: v for k, v in fits['new'].starts.items()
                           if k not in ('costs', 'labels')},
            'reference_at_best': check.starts.get('at_best'),
        }
        rows.append(row)
        print(f'[{i + 1}/{len(cells)} {time.perf_counter() - t_all:5.0f} s] {cell.label:<70}'
              f' new {row["new_over_best"]:.3f} ({seconds["new"]:.1f} s, '
              f'{row["new_starts"]["at_best"]}/{row["new_starts"]["run"]} at best)'
              f'  old {row["old_over_best"]:.3f} ({seconds["old"]:.1f} s)'
              f'  best/noise {row["best_over_noise"]:.2f}', flush=True)
        if json_path:
            Path(json_path).write_text(json.dumps(rows, indent=1, default=float))
    summary(rows)
    return rows


def summary(rows: list[dict]) -> None:
    """Print the shares within WITHIN of the best and the time ratio."""
    if not rows:
        print('no cells')
        return
    for label, sub in (('all', rows), ('one effect', [r for r in rows if not r['pair']]),
                       ('two effects', [r for r in rows if r['pair']])):
        if not sub:
            continue
        new = sum(r['new_over_best'] <= WITHIN for r in sub)
        old = sum(r['old_over_best'] <= WITHIN for r in sub)
        ratio = statistics.median(r['seconds_new'] / r['seconds_old'] for r in sub)
        print(f'{label:<12} cells {len(sub):>3}: default within {WITHIN}x of the best of '
              f'{CHECK_STARTS}: new {new}/{len(sub)} ({100 * new / len(sub):.0f} %), old '
              f'{old}/{len(sub)} ({100 * old / len(sub):.0f} %); time new/old median '
              f'{ratio:.2f} (new {statistics.median(r["seconds_new"] for r in sub):.1f} s, old '
              f'{statistics.median(r["seconds_old"] for r in sub):.1f} s)')
    worst = sorted(rows, key=lambda r: -r['new_over_best'])[:3]
    for r in worst:
        print(f'  worst new: {r["cell"]}: {r["new_over_best"]:.3f}x the best')


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--cells', default='pairs',
                    help='pairs, small, large-every-N[-from-K] or @FILE (cell labels, one a line)')
    ap.add_argument('--reference-starts', type=int, default=CHECK_STARTS)
    ap.add_argument('--json')
    ap.add_argument('--summary-from', metavar='F.json', help='print the summary of a run')
    args = ap.parse_args()
    if args.summary_from:
        summary(json.loads(Path(args.summary_from).read_text()))
        return
    run(_cells(args.cells), args.reference_starts, args.json)


if __name__ == '__main__':
    main()
