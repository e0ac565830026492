"""Closed-loop teleoperation sweeps (reported, never asserted).

Closed-loop teleoperation sweeps (reported, never asserted). ``--sweep delays`` (default):
every scheme (and the extra ones) at one-way delays 0, 50, 200, 1000 and 2000 ms with the
jitter and loss presets. ``--sweep users``: what users vary, one thing at a time around
200 ms: the link presets (lan, intercontinental, space), the tissue's stiffness 0.5-1.5x the
prior's, and the unmodelled effect (lateral tension, an extra relaxation branch). Run:

    .venv/bin/python bench/bench_teleop.py [--duration-s 60] [--out bench/teleop] [--delays-ms 0
    50 200 1000 2000]
    .venv/bin/python bench/bench_teleop.py --sweep users [--duration-s 30]

``delays`` writes OUT/sweep.json, OUT/sweep.png (RMS error vs delay), OUT/sweep.md (the
teleoperation guide's table) and one HTML report per delay (OUT/<delay>ms/index.html), the
same runs as ``tissue-sim teleop-bench --delay-ms D``; ``users`` writes OUT/users.md and
OUT/users.json.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
import time

from tissue_sim_ros.core.teleop.bench import (EXTRA_SCHEMES, run_scheme, SCHEMES, teleop_bench,
                                              TeleopConfig)
from tissue_sim_ros.core.teleop.report import result_to_json, sweep_png, write_teleop_report


def users_sweep(duration_s: float, out: Path) -> None:
    """Vary one thing at a time around 200 ms; print and write a markdown table."""
    rows = [(f'link preset {p}', {'link_preset': p}) for p in ('lan', 'intercontinental', 'space')]
    rows += [(f'stiffness {s:g}x the prior', {'tissue_stiffness_scale': s})
             for s in (0.5, 0.7, 1.0, 1.3, 1.5)]
    rows += [('unmodelled: lateral tension', {'tissue': 'wiechert-nonlinear+lateral_tension'}),
             ('unmodelled: extra relaxation branch',
              {'tissue': 'wiechert-nonlinear+extra_relaxation'})]
    lines = ['| 200 ms one way unless named | direct [mN] | predictor [mN] | predictor +'
             ' two-port [mN] | predictor vs direct | first cycle: direct / predictor / with'
             ' prior [mN] | switches 0 <-> force per s (two-port) |',
             '|---|---|---|---|---|---|---|']
    figures = []
    for label, change in rows:
        cfg = TeleopConfig(delay_s=0.2, duration_s=duration_s, **change)
        # predictor_prior: the nominal tissue's own springs as the prior, which the
        # stiffness rows scale away from
        schemes = ('direct', 'predictor', 'predictor_two_port', 'predictor_prior')
        m = {s: run_scheme(s, cfg)['metrics'] for s in schemes}
        m['prior'] = m.pop('predictor_prior')
        figures.append({'row': label, **m})
        ms = {k: v['rms_N'] * 1e3 for k, v in m.items()}
        first = {k: v['first_contact_rms_N'] * 1e3 for k, v in m.items()}
        line = (f'| {label} | {ms["direct"]:.1f} | {ms["predictor"]:.1f} |'
                f' {ms["predictor_two_port"]:.1f} | {ms["direct"] / ms["predictor"]:.2f}× |'
                f' {first["direct"]:.0f} / {first["predictor"]:.0f} / {first["prior"]:.0f} |'
                f' {m["predictor_two_port"]["chatter_per_s"]:.2f} |')
        print(line, flush=True)
        lines.append(line)
    out.mkdir(parents=True, exist_ok=True)
    (out / 'users.md').write_text('\n'.join(lines) + '\n')
    with open(out / 'users.json', 'w', encoding='utf-8') as fh:
        json.dump(figures, fh, indent=1, default=float)
    print(f'wrote {out / "users.md"} and {out / "users.json"}')


def delays_table(results: list[dict]) -> list[str]:
    """Return the teleoperation guide's table of a delay sweep, as markdown lines."""
    lines = ['| one-way delay | direct RMS / peak [mN] | direct + PC | predictor | predictor +'
             ' PC | predictor + two-port | predictor vs direct | predictor in use after'
             ' contact, then RMS | two-port: switches 0 ↔ force per s | energy injected,'
             ' direct / predictor [mJ] | predictor with a prior (the nominal tissue) |',
             '|---|---|---|---|---|---|---|---|---|---|---|']
    for r in results:
        s = r['schemes']
        rms = {k: v['rms_N'] * 1e3 for k, v in s.items()}
        p = s['predictor']
        lines.append(
            f'| {r["delay_ms"]:g} ms | {rms["direct"]:.1f} / {s["direct"]["peak_N"] * 1e3:.0f} |'
            f' {rms["direct_passive"]:.1f} | {rms["predictor"]:.1f} |'
            f' {rms["predictor_passive"]:.1f} | {rms["predictor_two_port"]:.1f} |'
            f' {rms["direct"] / rms["predictor"]:.2f}× |'
            f' {p["converged_after_contact_s"]:.2f} s,'
            f' {p["rms_after_convergence_N"] * 1e3:.1f} mN |'
            f' {s["predictor_two_port"]["chatter_per_s"]:.2f} |'
            f' {s["direct"]["energy_J"] * 1e3:.1f} / {p["energy_J"] * 1e3:.2f} |'
            + (f' {rms["predictor_prior"]:.1f} |' if 'predictor_prior' in rms else ' – |'))
    return lines


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--sweep', choices=('delays', 'users'), default='delays')
    ap.add_argument('--duration-s', type=float, default=60.0)
    ap.add_argument(
        '--delays-ms', type=float, nargs='+', default=[0.0, 50.0, 200.0, 1000.0, 2000.0]
    )
    ap.add_argument('--out', default='bench/teleop')
    ap.add_argument('--table-from', metavar='SWEEP.json',
                    help="print the guide's table of a delay sweep's sweep.json")
    args = ap.parse_args()
    out = Path(args.out)
    if args.table_from:
        print('\n'.join(delays_table(json.loads(Path(args.table_from).read_text()))))
        return
    if args.sweep == 'users':
        users_sweep(args.duration_s, out)
        return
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
    table = delays_table(results)
    (out / 'sweep.md').write_text('\n'.join(table) + '\n')
    print('\n'.join(table))
    print(f'wrote {out / "sweep.json"}, {out / "sweep.png"}, {out / "sweep.md"} and a report'
          f' per delay under {out}/')


if __name__ == '__main__':
    main()
