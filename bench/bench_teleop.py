"""Closed-loop teleoperation sweep over one-way delays (reported, never asserted).

Closed-loop teleoperation sweep (reported, never asserted): every scheme (and the
recursive-estimator baseline) at one-way delays 0, 50, 200, 1000 and 2000 ms with the jitter and
loss presets. Run:

    .venv/bin/python bench/bench_teleop.py [--duration-s 60] [--out bench/teleop] [--delays-ms 0
    50 200 1000 2000]

Writes OUT/sweep.json, OUT/sweep.png (RMS error vs delay) and one HTML report per delay
(OUT/<delay>ms/index.html). The same runs as ``tissue-sim teleop-bench --delay-ms D``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
import time

from tissue_sim_ros.core.teleop.bench import EXTRA_SCHEMES, SCHEMES, teleop_bench, TeleopConfig
from tissue_sim_ros.core.teleop.report import result_to_json, sweep_png, write_teleop_report


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--duration-s', type=float, default=60.0)
    ap.add_argument(
        '--delays-ms', type=float, nargs='+', default=[0.0, 50.0, 200.0, 1000.0, 2000.0]
    )
    ap.add_argument('--out', default='bench/teleop')
    args = ap.parse_args()
    out = Path(args.out)
    results = []
    print(
        f'{"delay":>7} {"scheme":<18} {"RMS [mN]":>9} {"peak [mN]":>9} {"injected [mJ]":>13}'
        f' {"min E [mJ]":>10} {"peak felt [N]":>13} {"wall [s]":>8}'
    )
    for d in args.delays_ms:
        t0 = time.perf_counter()
        r = teleop_bench(
            TeleopConfig(delay_s=d / 1e3, duration_s=args.duration_s), SCHEMES + EXTRA_SCHEMES
        )
        wall = time.perf_counter() - t0
        write_teleop_report(out / f'{d:g}ms', r)
        for s, m in r['schemes'].items():
            print(
                f'{d:7g} {s:<18} {m["rms_N"] * 1e3:9.2f} {m["peak_N"] * 1e3:9.1f}'
                f' {m["energy_J"] * 1e3:13.4f} {m["observed_energy_min_J"] * 1e3:10.4f}'
                f' {m["peak_felt_N"]:13.3f} {m["wall_s"]:8.1f}'
            )
        rec = r['schemes']['predictor_recursive']
        print(
            f'{"":7} after convergence: windowed Wiechert refits'
            f' {r["schemes"]["predictor"]["rms_after_convergence_N"] * 1e3:.2f} mN, recursive (RLS'
            f' polynomial) {rec["rms_after_convergence_N"] * 1e3:.2f} mN'
        )
        print(
            f'{"":7} predictor vs direct RMS ratio'
            f' {r.get("predictor_vs_direct_rms_ratio", float("nan")):.2f}x; predictor model in use'
            f' {r["schemes"]["predictor"].get("converged_after_contact_s", float("nan")):.2f} s'
            f' after first contact; whole delay {wall:.0f} s',
            flush=True,
        )
        results.append(r)
    out.mkdir(parents=True, exist_ok=True)
    sweep_png(out / 'sweep.png', results)
    with open(out / 'sweep.json', 'w', encoding='utf-8') as fh:
        json.dump([result_to_json(r) for r in results], fh, indent=2)
    print(f'wrote {out / "sweep.json"}, {out / "sweep.png"} and a report per delay under {out}/')


if __name__ == '__main__':
    main()
