"""One row per input: what each command's JSON says, side by side (CSV and Parquet).

Columns common to every command: ``input``, ``command``, ``status`` (done, diverged,
failed), ``error``, ``seconds``, ``peak_rss_MB``. Per command:

* diagnose: ``recommended`` (the effects named, round by round, joined by ``;``),
  ``rmse_before_N``, ``rmse_after_N`` (the last round's baseline, or the recommended
  candidate's), ``noise_N``, ``rounds``;
* fit: ``model``, ``rmse_N``, then ``param:NAME`` and ``se:NAME`` per parameter;
* materials: ``best_law``, ``held_out_kPa``, ``best_law_published``, ``specimen_cv_percent``,
  ``param:NAME`` with ``lo:NAME``/``hi:NAME`` (95 % jackknife interval);
* replay: ``passed``, ``mode``, ``max_abs_N``, ``rms_N``, ``first_divergence_s``,
  ``tolerance_N``.
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path


__all__ = ['rows', 'write_tables', 'COMMON']

COMMON = ('input', 'command', 'status', 'error', 'seconds', 'peak_rss_MB')


def _diagnose(doc: dict) -> dict:
    rounds = doc.get('rounds') or [doc]
    named = [r['recommended'] for r in rounds if r.get('recommended')]
    last = rounds[-1]
    after = last['baseline']['rmse_N']
    if last.get('recommended'):
        after = next((c['rmse_N'] for c in last['candidates']
                      if c['effect'] == last['recommended']), after)
    return {'recommended': ';'.join(named), 'rmse_before_N': rounds[0]['baseline']['rmse_N'],
            'rmse_after_N': after, 'noise_N': doc.get('noise_N'), 'rounds': len(rounds)}


def _fit(doc: dict) -> dict:
    row = {'model': '+'.join([doc['model'], *doc.get('effects', [])]), 'rmse_N': doc['rmse_N']}
    for name, p in doc['params'].items():
        row[f'param:{name}'] = p['value']
        row[f'se:{name}'] = p.get('std_error')
    return row


def _materials(doc: dict) -> dict:
    (_, entry), *more = doc['phantoms'].items()
    entry = entry.get('engineering', entry) if 'best_law' not in entry else entry
    law = entry['best_law']
    chosen = entry['selection']['laws'].get(law, {})
    row = {'best_law': law, 'held_out_kPa': chosen.get('held_out_kPa'),
           'best_law_published': entry.get('best_law_published'),
           'specimen_cv_percent': entry.get('specimens', {}).get('cv_percent')}
    for (name, value), (lo, hi) in zip(chosen.get('parameters', {}).items(),
                                       chosen.get('interval_95', {}).values()):
        row[f'param:{name}'], row[f'lo:{name}'], row[f'hi:{name}'] = value, lo, hi
    return row


def _replay(doc: dict) -> dict:
    return {k: doc.get(k) for k in ('passed', 'mode', 'max_abs_N', 'rms_N',
                                    'first_divergence_s', 'tolerance_N')}


READERS = {'diagnose': _diagnose, 'fit': _fit, 'materials': _materials, 'replay': _replay}


def rows(records: list[dict]) -> list[dict]:
    """Return one row per record: the common columns, then the command's figures."""
    out = []
    for rec in records:
        row = {k: rec.get(k) for k in COMMON}
        path = Path(rec.get('json', ''))
        if rec.get('status') in ('done', 'diverged') and path.is_file():
            row.update(READERS[rec['command']](json.loads(path.read_text(encoding='utf-8'))))
        out.append(row)
    return out


def _columns(table: list[dict]) -> list[str]:
    cols = list(COMMON)
    for row in table:
        cols += [k for k in row if k not in cols]
    return cols


def write_tables(table: list[dict], out: Path) -> list[Path]:
    """Write ``summary.csv`` and, where pyarrow is installed, ``summary.parquet``."""
    out.mkdir(parents=True, exist_ok=True)
    cols = _columns(table)
    written = [out / 'summary.csv']
    with open(written[0], 'w', newline='', encoding='utf-8') as f:
        w = csv.DictWriter(f, fieldnames=cols)
        w.writeheader()
        for row in table:
            w.writerow({k: row.get(k) for k in cols})
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        return written
    arrays = {}
    for c in cols:
        values = [row.get(c) for row in table]
        if all(v is None or isinstance(v, (int, float)) and not isinstance(v, bool)
               for v in values):
            arrays[c] = pa.array([math.nan if v is None else float(v) for v in values],
                                 pa.float64())
        elif all(v is None or isinstance(v, bool) for v in values):
            arrays[c] = pa.array(values, pa.bool_())
        else:
            arrays[c] = pa.array([None if v is None else str(v) for v in values], pa.string())
    pq.write_table(pa.table(arrays), out / 'summary.parquet')
    written.append(out / 'summary.parquet')
    return written
