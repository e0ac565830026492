"""CSV trajectories and measurements: columns named by quantity and unit, read into SI.

A column header is ``<quantity>_<unit>``: ``time_s``/``time_ms``, ``depth_m``/``depth_mm``/
``depth_um``, ``force_N``/``force_mN``. Values are converted to SI on reading. Errors
name the file, line and column, and say what was expected.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
import math
from pathlib import Path

import numpy as np

from tissue_sim_ros.errors import OutputError, TissueSimError


__all__ = ['DataError', 'Table', 'read_csv_columns', 'read_trajectory_csv', 'write_csv']

UNITS: dict[str, dict[str, float]] = {
    'time': {'s': 1.0, 'ms': 1e-3, 'min': 60.0},
    'depth': {'m': 1.0, 'mm': 1e-3, 'um': 1e-6},
    'force': {'N': 1.0, 'mN': 1e-3, 'kN': 1e3},
}


class DataError(TissueSimError, ValueError):
    """Malformed data file; the message names file, line and column."""


@dataclass(frozen=True)
class Table:
    """Columns of a CSV file in SI units, keyed by quantity (``time``, ``depth``, ...).

    Attributes
    ----------
    path : str
    columns : dict of str to ndarray
        Numeric columns converted to SI, keyed by quantity.
    text : dict of str to list of str
        Non-numeric columns requested as text (e.g. ``specimen``).
    lines : ndarray of int
        File line number of each row (for error messages downstream).
    """

    path: str
    columns: dict
    text: dict
    lines: np.ndarray


def _resolve(header: list[str], quantity: str, path: str) -> tuple[int, float] | None:
    for i, name in enumerate(header):
        q, sep, unit = name.strip().partition('_')
        if q == quantity and sep:
            factors = UNITS[quantity]
            if unit not in factors:
                raise DataError(
                    f"{path}:1: column '{name}' has unknown unit '{unit}' for {quantity}; "
                    f'expected one of {", ".join(f"{quantity}_{u}" for u in factors)}'
                )
            return i, factors[unit]
    return None


def read_csv_columns(
    path: str | Path,
    required: tuple[str, ...],
    optional_numeric: tuple[str, ...] = (),
    text_columns: tuple[str, ...] = (),
) -> Table:
    """Read a headed CSV, converting the requested quantities to SI.

    Raises
    ------
    DataError
        Missing file or column, unknown unit, non-numeric or non-finite value.
    """
    path = str(path)
    try:
        fh = open(path, newline='', encoding='utf-8')
    except OSError as exc:
        raise DataError(f'{path}: cannot open: {exc.strerror}') from None
    with fh:
        reader = csv.reader(fh)
        try:
            header = next(reader)
        except StopIteration:
            raise DataError(
                f'{path}:1: empty file; expected a header with columns {", ".join(required)}'
            ) from None
        except (csv.Error, UnicodeDecodeError) as exc:
            raise DataError(f'{path}:1: unreadable header: {exc}') from None
        header = [h.strip() for h in header]
        where: dict[str, tuple[int, float]] = {}
        for q in required + optional_numeric:
            r = _resolve(header, q, path)
            if r is None and q in required:
                raise DataError(
                    f'{path}:1: missing column for {q} (e.g. {q}_{next(iter(UNITS[q]))}); header'
                    f' is {",".join(header)}'
                )
            if r is not None:
                where[q] = r
        text_idx = {c: header.index(c) for c in text_columns if c in header}
        values: dict[str, list[float]] = {q: [] for q in where}
        text: dict[str, list[str]] = {c: [] for c in text_idx}
        lines: list[int] = []
        try:
            for row in reader:
                line = reader.line_num
                if not row or all(not c.strip() for c in row):
                    continue
                if len(row) != len(header):
                    raise DataError(f'{path}:{line}: {len(row)} fields, header has {len(header)}')
                for q, (i, factor) in where.items():
                    cell = row[i].strip()
                    try:
                        v = float(cell)
                    except ValueError:
                        raise DataError(
                            f"{path}:{line}: column '{header[i]}' = {cell!r} is not a number"
                        ) from None
                    if not math.isfinite(v):
                        raise DataError(
                            f"{path}:{line}: column '{header[i]}' = {cell!r} is not finite"
                        )
                    values[q].append(v * factor)
                for c, i in text_idx.items():
                    text[c].append(row[i].strip())
                lines.append(line)
        except (csv.Error, UnicodeDecodeError) as exc:
            raise DataError(f'{path}:{reader.line_num}: unreadable CSV: {exc}') from None
    if not lines:
        raise DataError(f'{path}: no data rows after the header')
    return Table(path, {q: np.array(v) for q, v in values.items()}, text, np.array(lines))


def read_trajectory_csv(path: str | Path) -> tuple[np.ndarray, np.ndarray, Table]:
    """Read ``time_s,depth_m`` (any supported units); time must increase strictly.

    Returns
    -------
    time_s, depth_m : ndarray
    table : Table
        Everything read, for writing the columns back.
    """
    table = read_csv_columns(path, ('time', 'depth'))
    t = table.columns['time']
    bad = np.flatnonzero(np.diff(t) <= 0.0)
    if bad.size:
        i = bad[0] + 1
        raise DataError(
            f'{table.path}:{table.lines[i]}: time {float(t[i])!r} s does not increase '
            f'(previous row {float(t[i - 1])!r} s)'
        )
    return t, table.columns['depth'], table


def _open_for_writing(path: str | Path):
    try:
        Path(path).parent.mkdir(parents=True, exist_ok=True)  # an output folder is made
        return open(path, 'w', newline='', encoding='utf-8')
    except OSError as exc:
        raise OutputError(f'{path}: cannot write: {exc.strerror or exc}') from None


def write_csv(path: str | Path, columns: dict[str, np.ndarray]) -> None:
    """Write equal-length columns with a header (full float precision)."""
    names = list(columns)
    arrays = [np.asarray(columns[n]) for n in names]
    n = {a.size for a in arrays}
    if len(n) != 1:
        raise ValueError(
            f'columns have different lengths: { {k: a.size for k, a in zip(names, arrays)} }'
        )
    with _open_for_writing(path) as fh:
        w = csv.writer(fh)
        w.writerow(names)
        for row in zip(*arrays):
            w.writerow([repr(float(v)) for v in row])


def read_measurements_csv(path: str | Path) -> list:
    """Measurement CSV ``specimen,experiment,time_s,depth_m,force_N`` -> list of Experiment.

    ``specimen`` and ``experiment`` are optional (one experiment per file without them);
    other units (``time_ms``, ``depth_mm``, ``force_mN``) are converted. Experiments keep
    the order they first appear in (the order they were performed); time restarts at 0 for
    each and must increase within it.

    Raises
    ------
    DataError
        With file and line.
    """
    from tissue_sim_ros.core.io.experiment import Experiment

    table = read_csv_columns(
        path, ('time', 'depth', 'force'), text_columns=('specimen', 'experiment')
    )
    spec = table.text.get('specimen', [''] * table.lines.size)
    expt = table.text.get('experiment', ['1'] * table.lines.size)
    groups: dict[tuple[str, str], list[int]] = {}
    for i, key in enumerate(zip(spec, expt)):
        groups.setdefault(key, []).append(i)
    out, seen_per_specimen = [], {}
    for (sp, ex), rows in groups.items():
        idx = np.array(rows)
        t = table.columns['time'][idx]
        bad = np.flatnonzero(np.diff(t) <= 0.0)
        if bad.size:
            line = table.lines[idx[bad[0] + 1]]
            raise DataError(
                f'{table.path}:{line}: time {float(t[bad[0] + 1])!r} s does not increase within '
                f'experiment {ex!r} of specimen {sp!r} (previous {float(t[bad[0]])!r} s)'
            )
        if idx.size < 3:
            raise DataError(
                f'{table.path}:{table.lines[idx[0]]}: experiment {ex!r} has {idx.size} rows; need'
                ' >= 3'
            )
        n = seen_per_specimen.get(sp, 0)
        seen_per_specimen[sp] = n + 1
        out.append(
            Experiment(
                sp,
                ex,
                n,
                t - t[0],
                table.columns['depth'][idx],
                table.columns['force'][idx],
                f'{table.path}:{table.lines[idx[0]]}',
            )
        )
    return out


def write_measurements_csv(path: str | Path, experiments: list) -> None:
    """Write experiments in the measurement CSV layout (SI units)."""
    with _open_for_writing(path) as fh:
        w = csv.writer(fh)
        w.writerow(['specimen', 'experiment', 'time_s', 'depth_m', 'force_N'])
        for ex in experiments:
            for t, d, f in zip(ex.time_s, ex.depth_m, ex.force_N):
                w.writerow([ex.specimen, ex.name, repr(float(t)), repr(float(d)), repr(float(f))])
