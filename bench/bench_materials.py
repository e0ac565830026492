"""The phantom database characterised with the 11 laws (reported, never asserted).

Run with the venv active, where the project's shared data is present:

    .venv/bin/python bench/bench_materials.py [--root ../shared/data/external/phantom-ecoflex]
        [--json bench/results-materials.json]

Per phantom and stress measure: the published S reproduced (ratio S at the published
parameters / published S, min..max over the 11 laws), our fit against the published S
(max ratio: <= 1 means at least as good for every law; min: the largest gain), the best law
by AIC (ours, the database's), the A/B sample stiffness scatter (CV %) and the time. Then,
per phantom (engineering stress, all tests in force-depth): the best law on all tests, the
specimen explanation the scoring recommends, and the force errors it separates (the law's,
the samples', the drift between tests), largest first.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
import time

from tissue_sim_ros.core.identification.materials import characterise, STRESS_MEASURES
from tissue_sim_ros.core.io.phantom import read_stress_strain_folder

DEFAULT_ROOT = Path(__file__).resolve().parents[2] / 'shared' / 'data' / 'external' / (
    'phantom-ecoflex')


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--root', type=Path, default=DEFAULT_ROOT)
    ap.add_argument('--json')
    args = ap.parse_args()
    published = json.loads((args.root / 'hyperelastic_parameters.json').read_text())
    folders = sorted(d for d in args.root.iterdir() if d.is_dir() and any(d.glob('*.csv')))
    if not folders:
        raise SystemExit(f'{args.root}: no phantom folders')
    rows, out = [], {}
    t_all = time.perf_counter()
    print(f'{"phantom":<12}{"stress":<12}{"reproduced":>16}{"ours/published":>18}'
          f'{"best (ours)":>14}{"best (db)":>17}{"CV %":>7}{"s":>6}')
    for folder in folders:
        tests = read_stress_strain_folder(folder)
        for m in STRESS_MEASURES:
            r = characterise(tests, m, published, name=folder.name)
            repro = [v['reproduced_ratio'] for v in r.laws.values()]
            ours = [v['S_ratio_to_published'] for v in r.laws.values()]
            row = {'phantom': folder.name, 'stress': m, 'reproduced_min': min(repro),
                   'reproduced_max': max(repro), 'ours_over_published_max': max(ours),
                   'ours_over_published_min': min(ours), 'best_law': r.best_law,
                   'best_law_published': r.best_law_published,
                   'sample_cv_percent': r.specimens.get('cv_percent'), 'seconds': r.seconds}
            rows.append(row)
            out.setdefault(folder.name, {})[m] = r.as_dict()
            print(f'{folder.name:<12}{m:<12}{min(repro):>8.4f}-{max(repro):.4f}'
                  f'{min(ours):>9.3f}-{max(ours):.4f}{r.best_law:>14}'
                  f'{r.best_law_published:>17}{row["sample_cv_percent"]:>7.1f}'
                  f'{r.seconds:>6.1f}', flush=True)
    total = time.perf_counter() - t_all
    print()
    print(f'{"phantom":<12}{"best law (F-d)":>16}{"S_N":>7}{"specimen effect":>22}'
          f'{"A/B %":>7}{"law N":>7}{"samples N":>10}{"drift N":>8}  largest')
    for name, entry in out.items():
        sp = entry['engineering']['specimens']
        fd = entry['engineering']['force_depth']
        err = sp['force_error']
        scales = [v['scale'] for v in sp['samples'].values()]
        parts = {'law': err['law_N'], 'samples': err['specimen_N'],
                 'drift': err['test_to_test_N']}
        largest = max(parts, key=parts.get)
        print(f'{name:<12}{fd["best_law"]:>16}{fd[fd["best_law"]]["S_N"]:>7.2f}'
              f'{sp["recommended"]:>22}{100 * (max(scales) - min(scales)):>7.1f}'
              f'{err["law_N"]:>7.2f}{err["specimen_N"]:>10.2f}{err["test_to_test_N"]:>8.2f}'
              f'  {largest}')
        rows_by = [r for r in rows if r['phantom'] == name and r['stress'] == 'engineering']
        rows_by[0].update(specimen_effect=sp['recommended'], largest_error=largest,
                          force_depth_best_law=fd['best_law'])
    print()
    print("Our choice (held out, law_selection) and the database's (lowest AIC), engineering"
          ' and true stress: held-out error = each test predicted from the others (kPa)')
    print("| phantom | stress | our law | held out kPa | database's law | held out kPa |"
          ' lowest AIC (ours) | refused |')
    print('|---|---|---|---|---|---|---|---|')
    for name, entry in out.items():
        for m, r in entry.items():
            sel = r['selection']
            pub = sel.get('published_choice', {})
            refused = [k for k, v in sel['laws'].items() if v['refused']]
            print(f"| {name} | {m} | {r['best_law']} |"
                  f" {sel['laws'][r['best_law']]['held_out_kPa']:.3f} |"
                  f" {pub.get('law', '-')} | {pub.get('held_out_kPa', float('nan')):.3f}"
                  f"{' (refused)' if pub.get('refused') else ''} | {r['best_law_by_aic']} |"
                  f" {', '.join(refused) or '-'} |")
    print()
    repro = [x for r in rows for x in (r['reproduced_min'], r['reproduced_max'])]
    ours = [r['ours_over_published_max'] for r in rows]
    print(f'{len(folders)} phantoms x {len(STRESS_MEASURES)} stress measures x 11 laws in '
          f'{total:.1f} s: published S reproduced {min(repro):.4f}-{max(repro):.4f}x; ours '
          f'<= {max(ours):.4f}x published for every law (goal <= 1.001)')
    if args.json:
        Path(args.json).write_text(json.dumps({'rows': rows, 'phantoms': out,
                                               'seconds': total}, indent=1))
        print(f'wrote {args.json}')


if __name__ == '__main__':
    main()
