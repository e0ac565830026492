"""Make the ``ecoflex-*`` presets: bundle each pure phantom's mean curve, fit its law.

Run from the repository root::

    python scripts/fit_presets.py [--database ../shared/data/external/phantom-ecoflex]

With the database present it first writes the mean engineering stress-strain curve of each
pure Ecoflex phantom (EF10_0T, EF30_0T, EF50_0T; all 10 tests) to
``tissue_sim_ros/data/phantom/mean_curves/`` (small: 200 strains each, with the scatter
between tests and the per-sample stiffness scales in its header). It then fits the
presets from those bundled curves, so the presets can be re-made (and are checked by the
tests) from what the package ships, writes ``tissue_sim_ros/data/presets/ecoflex.json`` and
the README's figure ``docs/ecoflex_presets.png`` (each preset stepped as the node runs it).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
import sys

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from tissue_sim_ros.core.identification.presets_fit import (  # noqa: E402
    export_mean_curve,
    fit_presets,
    PURE_PHANTOMS,
)

CURVES = ROOT / 'tissue_sim_ros' / 'data' / 'phantom' / 'mean_curves'
OUT = ROOT / 'tissue_sim_ros' / 'data' / 'presets' / 'ecoflex.json'


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    default_db = ROOT.parent / 'shared' / 'data' / 'external' / 'phantom-ecoflex'
    ap.add_argument('--database', default=str(default_db))
    args = ap.parse_args()
    db = Path(args.database)
    CURVES.mkdir(parents=True, exist_ok=True)
    if db.is_dir():
        for phantom in PURE_PHANTOMS:
            path = export_mean_curve(db / phantom, CURVES / f'{phantom}.csv')
            print(f'wrote {path.relative_to(ROOT)}')
    else:
        print(f'{db}: not found; fitting from the bundled curves only')
    presets = fit_presets(CURVES)
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps(presets, indent=1) + '\n', encoding='utf-8')
    for name, p in presets.items():
        print(f"{name}: {p['law']} (best by AIC: {p['best_law_by_AIC']}), S {p['S_kPa']:.3f} kPa,"
              f" sample scale CV {p['sample_scale_cv_percent']:.2f} %")
    print(f'wrote {OUT.relative_to(ROOT)}')
    from tissue_sim_ros.core.identification.report import presets_png
    png = presets_png(CURVES, ROOT / 'docs' / 'ecoflex_presets.png')
    print(f'wrote {png.relative_to(ROOT)}')


if __name__ == '__main__':
    main()
