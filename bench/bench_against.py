"""Grid diagnoses with this tree's code and another commit's, side by side in one run.

    git worktree add /tmp/old COMMIT
    .venv/bin/python bench/bench_against.py --old /tmp/old --cells coarse [--json F.json]
    .venv/bin/python bench/bench_against.py --summary-from F.json

Every cell is diagnosed twice, each time in a fresh process (the old one imports
``tissue_sim_ros`` from ``--old``), old first on even cells and new first on odd ones, so
both share the machine's state alike. Per cell: both outcomes and times (``grid.run_cell``,
2 workers); then how many verdicts agree, the hits and clean cells of each, and the median,
maximum and total times with their ratios (reported, never asserted).

``--cells``: ``coarse`` (every cell of the large, lag and pair grids whose data have a
coarse stage, ``fitting.coarse_every`` > 1: the cells a change to the full-resolution
solves can move), ``large``, ``lag``, ``pairs`` or ``@FILE`` (one cell label per line).
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
import statistics
import subprocess
import sys
import time

HERE = Path(__file__).resolve()


def _cells(which: str) -> list:
    from tissue_sim_ros.core.identification import grid as G
    from tissue_sim_ros.core.identification.fitting import coarse_every

    every = G.LARGE_GRID + G.LAG_GRID + G.PAIR_GRID
    if which == 'coarse':
        return [c for c in every if coarse_every(G.cell_data(c)[0]) > 1]
    if which in ('large', 'lag', 'pairs'):
        return {'large': G.LARGE_GRID, 'lag': G.LAG_GRID, 'pairs': G.PAIR_GRID}[which]
    if which.startswith('@'):
        known = {c.label: c for c in every}
        wanted = [w.strip() for w in Path(which[1:]).read_text().splitlines() if w.strip()]
        unknown = [w for w in wanted if w not in known]
        if unknown:
            raise SystemExit(f'--cells {which}: unknown cells {unknown}')
        return [known[w] for w in wanted]
    raise SystemExit(f'--cells {which!r}: expected coarse, large, lag, pairs or @FILE')


def _one(label: str) -> None:
    """Diagnose one cell (by label) with the importable code; print its row as JSON."""
    from tissue_sim_ros.core.identification import grid as G

    cell = {c.label: c for c in G.LARGE_GRID + G.LAG_GRID + G.PAIR_GRID}[label]
    print(json.dumps(G.run_cell(cell), default=float))


def _run(label: str, tree: Path | None) -> dict:
    env = dict(os.environ)
    if tree is not None:
        env['PYTHONPATH'] = str(tree) + os.pathsep + env.get('PYTHONPATH', '')
    out = subprocess.run([sys.executable, str(HERE), '--one', label], env=env, check=True,
                         capture_output=True, text=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def summary(rows: list[dict]) -> None:
    """Print agreement, hits and the time ratios of a side-by-side run."""
    from tissue_sim_ros.core.identification import grid as G

    agree = sum(r['old']['outcome'] == r['new']['outcome']
                and r['old']['recommended'] == r['new']['recommended'] for r in rows)
    print(f'{len(rows)} cells; outcome and recommendation the same in {agree}')
    for name in ('old', 'new'):
        s = G.summarise([r[name] for r in rows])
        t = [r[name]['seconds'] for r in rows]
        print(f'{name}: hits {s["hits"]}/{s["judged"]}, clean'
              f' {s["clean"] - s["false_discoveries"]}/{s["clean"]}, absorbed {s["absorbed"]},'
              f' not identifiable {s["declared_not_identifiable"]}, refit/noise max'
              f' {s["refit_over_noise_max"]:.2f}; seconds median {statistics.median(t):.1f},'
              f' max {max(t):.1f}, total {sum(t):.0f}, over 30 s: {sum(x > 30 for x in t)}')
    ratio = [r['new']['seconds'] / r['old']['seconds'] for r in rows]
    total = sum(r['new']['seconds'] for r in rows) / sum(r['old']['seconds'] for r in rows)
    print(f'new/old: median {statistics.median(ratio):.2f}, total {total:.2f}')
    for r in rows:
        o, n = r['old'], r['new']
        if (o['outcome'], o['recommended']) != (n['outcome'], n['recommended']):
            print(f'  differs: {r["cell"]}: old {o["outcome"]} ({o["recommended"]}),'
                  f' new {n["outcome"]} ({n["recommended"]})')


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--old', type=Path, help='a checkout (worktree) of the old commit')
    ap.add_argument('--cells', default='coarse')
    ap.add_argument('--json')
    ap.add_argument('--one', help=argparse.SUPPRESS)
    ap.add_argument('--summary-from', metavar='F.json')
    args = ap.parse_args()
    if args.one:
        _one(args.one)
        return
    if args.summary_from:
        summary(json.loads(Path(args.summary_from).read_text()))
        return
    if args.old is None or not (args.old / 'tissue_sim_ros').is_dir():
        raise SystemExit(f'--old {args.old}: expected a checkout with tissue_sim_ros/ in it')
    rows, t0 = [], time.perf_counter()
    cells = _cells(args.cells)
    for i, cell in enumerate(cells):
        row = {'cell': cell.label}
        for name in (('old', 'new') if i % 2 == 0 else ('new', 'old')):
            row[name] = _run(cell.label, args.old if name == 'old' else None)
        rows.append(row)
        o, n = row['old'], row['new']
        print(f'[{i + 1}/{len(cells)} {time.perf_counter() - t0:5.0f} s] {cell.label:<60}'
              f' old {o["outcome"]:<12} {o["seconds"]:5.1f} s | new {n["outcome"]:<12}'
              f' {n["seconds"]:5.1f} s', flush=True)
        if args.json:
            Path(args.json).write_text(json.dumps(rows, indent=1, default=float))
    summary(rows)


if __name__ == '__main__':
    main()
