"""Fitting and diagnosis figures (reported, never asserted).

    .venv/bin/python bench/bench_diagnosis.py [--json bench/results-diagnosis.json]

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
    args = ap.parse_args()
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


if __name__ == '__main__':
    main()
