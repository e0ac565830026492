"""Passive cardiac muscle: which extension predicts a ramp rate it was not fitted to.

Leave-one-rate-out on the four ramp-hold stretches of test/data/titin-muscle (0.1, 1, 10,
100 s ramps): each model is fitted to three rates and predicts the fourth; printed are the
fit to all four, the parameter count and the held-out RMSE per left-out rate (Pa, per
unit: stress). Compared: the nonlinear Wiechert, with one more Maxwell branch (the
catalog's extra_relaxation), and with a springpot (examples/effects/springpot.py).

    .venv/bin/python bench/bench_titin.py [--starts 3] [--figure docs/effects_titin_held_out.png]

``--figure`` draws each left-out ramp with every model's prediction from the other three.
"""

from __future__ import annotations

import argparse
from pathlib import Path
import time

import numpy as np

from tissue_sim_ros.core.identification.effect_api import load_effect_file
from tissue_sim_ros.core.identification.effects import ModelSpec
from tissue_sim_ros.core.identification.fitting import fit
from tissue_sim_ros.core.io.uniaxial import read_uniaxial_folder

ROOT = Path(__file__).resolve().parents[1]
SPECS = ('wiechert-nonlinear', 'wiechert-nonlinear+extra_relaxation',
         'wiechert-nonlinear+springpot')


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--starts', type=int, default=3)
    ap.add_argument('--figure', type=Path, help='PNG of the held-out predictions')
    args = ap.parse_args()
    load_effect_file(ROOT / 'examples' / 'effects' / 'springpot.py')
    ex = read_uniaxial_folder(ROOT / 'test' / 'data' / 'titin-muscle')
    names = [e.name.replace('AvgRelaxed_', '') for e in ex]
    print(f'| model | parameters | fit to all four [Pa] | held out: {" / ".join(names)} [Pa]'
          ' | mean held out [Pa] | s |')
    print('|---|---|---|---|---|---|')
    predictions = {}
    for name in SPECS:
        t0 = time.perf_counter()
        spec = ModelSpec.parse(name)
        whole = fit(spec, ex, starts=args.starts)
        held, predictions[name] = [], []
        for i in range(len(ex)):
            rest = [e for j, e in enumerate(ex) if j != i]
            part = fit(spec, rest, starts=args.starts)
            pred = spec.build().simulate(part.params, [ex[i]], 5e-3)[0]
            held.append(float(np.sqrt(np.mean((pred - ex[i].force_N) ** 2))))
            predictions[name].append(pred)
        extra = {p.name: p.value for p in whole.params if p.name.endswith('_sp')}
        note = f' (c {extra["c_sp"]:.4g}, alpha {extra["alpha_sp"]:.3f})' if extra else ''
        print(f'| {name}{note} | {len(whole.params)} | {whole.rmse_N:.1f} | '
              + ' / '.join(f'{h:.0f}' for h in held)
              + f' | {np.mean(held):.0f} | {time.perf_counter() - t0:.0f} |', flush=True)
    if args.figure:
        _figure(args.figure, ex, names, predictions)


def _figure(path: Path, ex: list, names: list, predictions: dict) -> None:
    """Draw each ramp rate, measured, with each model's prediction from the other three."""
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(ex), figsize=(4 * len(ex), 3.6), sharey=True)
    for ax, e, title, i in zip(axes, ex, names, range(len(ex))):
        t = np.maximum(e.time_s - e.time_s[0], 1e-3)
        ax.semilogx(t, e.force_N / 1e3, 'k.', ms=3, label='measured')
        for name, style in zip(SPECS, ('-', '--', '-.')):
            label = name.replace('wiechert-nonlinear', 'Wiechert') or name
            ax.semilogx(t, predictions[name][i] / 1e3, style, label=label)
        ax.set_title(f'{title} left out')
        ax.set_xlabel('time from start [s]')
    axes[0].set_ylabel('stress [kPa]')
    axes[0].legend(fontsize=7, loc='lower left')
    fig.suptitle('Passive cardiac muscle: each ramp predicted by a fit to the other three')
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    print(f'figure: {path}')


if __name__ == '__main__':
    main()
