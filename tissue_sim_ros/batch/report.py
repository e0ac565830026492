"""One page for a batch (``index.html``): the comparisons people want across inputs.

Per command: diagnose, the error before and after per input and how often each effect was
named; fit and materials, each parameter across the inputs (materials with its 95 %
interval); replay, the bags that diverged and where. Always the whole table, failed inputs
with their error.
"""

from __future__ import annotations

from collections import Counter
import html
import math
from pathlib import Path


__all__ = ['write_batch_report']


def _figure(width_in: float, height_in: float):
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    return plt, plt.subplots(figsize=(width_in, height_in), constrained_layout=True)


def _errors_png(table: list[dict], path: Path) -> Path | None:
    done = [r for r in table if r.get('rmse_before_N') is not None]
    if not done:
        return None
    plt, (fig, ax) = _figure(8.0, max(2.5, 0.3 * len(done) + 1.2))
    y = range(len(done))
    ax.barh([i + 0.2 for i in y], [r['rmse_before_N'] * 1e3 for r in done], 0.4,
            label='before (base model)')
    ax.barh([i - 0.2 for i in y], [r['rmse_after_N'] * 1e3 for r in done], 0.4,
            label='after (effects added)')
    ax.scatter([r['noise_N'] * 1e3 for r in done], list(y), marker='|', s=200, color='k',
               label='noise estimate', zorder=3)
    ax.set_yticks(list(y), [Path(r['input']).name for r in done])
    ax.set_xlabel('RMSE (mN)')
    ax.set_xscale('log')
    ax.legend(loc='lower right', fontsize=8)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def _effects_png(table: list[dict], path: Path) -> Path | None:
    counts = Counter(e for r in table for e in (r.get('recommended') or '').split(';') if e)
    nothing = sum(1 for r in table if r.get('rounds') and not r.get('recommended'))
    if not counts and not nothing:
        return None
    items = counts.most_common() + ([('(nothing)', nothing)] if nothing else [])
    plt, (fig, ax) = _figure(7.0, max(2.0, 0.3 * len(items) + 1.0))
    ax.barh([k for k, _ in items][::-1], [v for _, v in items][::-1])
    ax.set_xlabel('inputs where it was named')
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def _parameters_png(table: list[dict], path: Path) -> Path | None:
    names = sorted({k.split(':', 1)[1] for r in table for k in r if k.startswith('param:')})
    if not names:
        return None
    plt, (fig, axes) = _figure(8.0, 1.3 * len(names) + 0.6)
    fig.clf()
    axes = fig.subplots(len(names), 1, squeeze=False)[:, 0]
    for ax, name in zip(axes, names):
        pts = [(i, r[f'param:{name}'], r.get(f'lo:{name}'), r.get(f'hi:{name}'))
               for i, r in enumerate(table) if r.get(f'param:{name}') is not None]
        xs = [v for _, v, _, _ in pts]
        ys = [i for i, _, _, _ in pts]
        err = [[v - lo for _, v, lo, _ in pts], [hi - v for _, v, _, hi in pts]] if all(
            lo is not None and hi is not None for _, _, lo, hi in pts) else None
        ax.errorbar(xs, ys, xerr=err, fmt='o', ms=4, capsize=2)
        ax.set_ylabel(name, rotation=0, ha='right', fontsize=8)
        ax.set_yticks([])
        if xs and min(xs) > 0 and max(xs) / min(xs) > 20:
            ax.set_xscale('log')
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def _cell(v) -> str:
    if isinstance(v, float):
        return '' if math.isnan(v) else f'{v:.4g}'
    return html.escape('' if v is None else str(v))


def _table(table: list[dict], cols: list[str]) -> str:
    head = ''.join(f'<th>{html.escape(c)}</th>' for c in cols)
    body = ''.join('<tr>' + ''.join(f'<td>{_cell(r.get(c))}</td>' for c in cols) + '</tr>'
                   for r in table)
    return f'<table><tr>{head}</tr>{body}</table>'


def write_batch_report(table: list[dict], command: str, out: Path, how: str) -> Path:
    """Write ``out/index.html`` (and its PNGs) for a batch's ``table``; return its path."""
    out.mkdir(parents=True, exist_ok=True)
    parts = [f'<h1>tissue-sim batch {html.escape(command)}</h1>',
             f'<p>{html.escape(how)}</p>']
    figures = [('Error before and after, per input', _errors_png(table, out / 'errors.png')),
               ('Effects named, over the inputs', _effects_png(table, out / 'effects.png')),
               ('Parameters across the inputs', _parameters_png(table, out / 'parameters.png'))]
    for title, png in figures:
        if png is not None:
            parts.append(f'<h2>{title}</h2><img src="{png.name}" alt="{html.escape(title)}" '
                         'style="max-width:100%">')
    diverged = [r for r in table if r.get('status') == 'diverged']
    if command == 'replay':
        parts.append(f'<h2>Regression bags: {len(diverged)} diverged of {len(table)}</h2>')
        if diverged:
            parts.append(_table(diverged, ['input', 'max_abs_N', 'tolerance_N',
                                           'first_divergence_s', 'mode']))
    failed = [r for r in table if r.get('status') == 'failed']
    if failed:
        parts.append(f'<h2>Failed inputs ({len(failed)})</h2>'
                     + _table(failed, ['input', 'error']))
    cols = [c for c in table[0] if not c.startswith(('se:', 'lo:', 'hi:'))] if table else []
    cols = list(dict.fromkeys(cols + [c for r in table for c in r
                                      if not c.startswith(('se:', 'lo:', 'hi:'))]))
    parts.append('<h2>All inputs</h2>' + _table(table, cols))
    style = ('<style>body{font-family:sans-serif;max-width:1250px;margin:auto}'
             'table{border-collapse:collapse;font-size:12px}'
             'td,th{border:1px solid #ccc;padding:2px 6px}</style>')
    path = out / 'index.html'
    path.write_text(f"<!doctype html><html><head><meta charset='utf-8'><title>tissue-sim "
                    f'batch {html.escape(command)}</title>{style}</head><body>'
                    + ''.join(parts) + '</body></html>', encoding='utf-8')
    return path
