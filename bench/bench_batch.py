"""Batch figures: the phantom database and a hidden-effect grid through ``tissue-sim batch``.

    .venv/bin/python bench/bench_batch.py [--database DIR] [--workers 1 2] [--json F]

Runs, with each worker count in turn (an embedded LocalCluster each time, every result
recomputed: a fresh output folder; the database ``--repeats`` times, alternating, medians):

* ``tissue-sim batch materials DATABASE`` (default ``../shared/data/external/phantom-ecoflex``,
  14 phantoms: one task each);
* ``tissue-sim batch diagnose`` over the small grid's cells (``identification.grid``) written
  as measurement CSVs by ``tissue-sim synth``'s code.

Reported per run: wall time, the sum of the tasks' own times, the speed-up over one worker
(the issue's goal: >= 1.6x with 2 workers on the database), the cluster's overhead per
task ((wall x workers - sum of task times) / tasks: start-up, scheduling, idle tails) and
each worker's peak memory. Reported, never asserted; quote with ``Stepper.step``'s median.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
import shutil
import statistics
import tempfile
import time

from tissue_sim_ros.batch.runner import run_batch
from tissue_sim_ros.core.identification import grid as G
from tissue_sim_ros.core.io.data import write_measurements_csv

ROOT = Path(__file__).resolve().parents[1]
DATABASE = ROOT.parent / 'shared' / 'data' / 'external' / 'phantom-ecoflex'


def _grid_inputs(folder: Path) -> list[str]:
    folder.mkdir(parents=True, exist_ok=True)
    for i, cell in enumerate(G.SMALL_GRID):
        data, _, _, _ = G.cell_data(cell)
        write_measurements_csv(folder / f'cell{i}.csv', data)
    return [str(folder)]


def _run(name: str, command: str, inputs: list[str], extra: list[str], workers: int,
         scratch: Path) -> dict:
    out = scratch / f'{name}-{workers}'
    shutil.rmtree(out, ignore_errors=True)
    t0 = time.perf_counter()
    res = run_batch(command, inputs, out, extra, workers=workers)
    wall = time.perf_counter() - t0
    tasks = [r['seconds'] for r in res.records]
    row = {
        'run': name, 'workers': workers, 'tasks': len(tasks), 'wall_s': wall,
        'task_sum_s': sum(tasks), 'failed': len(res.failed),
        'overhead_per_task_s': (wall * workers - sum(tasks)) / max(len(tasks), 1),
        'peak_rss_MB_max': max(r.get('peak_rss_MB', 0.0) for r in res.records),
        'peak_rss_MB_median': statistics.median(r.get('peak_rss_MB', 0.0) for r in res.records),
    }
    print(f'{name:<10} {workers} worker(s): {len(tasks)} tasks in {wall:.1f} s wall '
          f'(tasks {sum(tasks):.1f} s; overhead {row["overhead_per_task_s"]:.2f} s/task; '
          f'worker peak memory {row["peak_rss_MB_max"]:.0f} MB; {row["failed"]} failed)',
          flush=True)
    return row


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--database', default=str(DATABASE))
    ap.add_argument('--workers', type=int, nargs='+', default=[1, 2])
    ap.add_argument('--skip-grid', action='store_true')
    ap.add_argument('--repeats', type=int, default=3,
                    help='database runs per worker count, alternating (the grid runs once)')
    ap.add_argument('--json')
    args = ap.parse_args()
    scratch = Path(tempfile.mkdtemp(prefix='bench-batch-'))
    runs = []
    grid_in = None if args.skip_grid else _grid_inputs(scratch / 'grid-inputs')
    for rep in range(args.repeats):
        order = args.workers if rep % 2 == 0 else args.workers[::-1]
        for w in order:
            runs.append(_run('database', 'materials', [args.database], [], w, scratch))
    if grid_in:
        for w in args.workers:
            runs.append(_run('grid', 'diagnose', grid_in, ['--model', 'wiechert-linear'], w,
                             scratch))
    for name in ('database', 'grid'):
        walls = {w: statistics.median(r['wall_s'] for r in runs
                                      if r['run'] == name and r['workers'] == w)
                 for w in args.workers if any(r['run'] == name and r['workers'] == w
                                              for r in runs)}
        if 1 in walls:
            for w, wall in sorted(walls.items()):
                if w > 1:
                    print(f'{name}: speed-up with {w} workers {walls[1] / wall:.2f}x (median '
                          f'wall {walls[1]:.1f} s -> {wall:.1f} s)')
    if args.json:
        Path(args.json).write_text(json.dumps(runs, indent=1))
    shutil.rmtree(scratch, ignore_errors=True)


if __name__ == '__main__':
    main()
