"""Clamped uniaxial stretch tests (strain, stress) read as experiments of the 1-D model.

A clamped specimen in tension never loses contact; its length ratio ``L/L0`` and stress
(kPa) map onto the lumped model's depth and force with the specimen's reference length
``L0`` (m) and cross-section ``A0`` (m^2): ``depth = (L/L0 - first L/L0) L0``,
``force = stress A0``. Per unit (the defaults, ``L0 = 1 m``, ``A0 = 1 m^2``) depth is the
strain from the first sample and force the stress in Pa, so stiffnesses come out in Pa
and damping in Pa s. Time starts at 0 at the first sample.

The layout read is the one of the passive-muscle data set (beards-lab/TitinViscoelasticity,
``AvgRelaxed_*.csv``): columns ``Time`` (s), ``L`` (L/L0), ``F`` (kPa) and optionally ``SD``.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from tissue_sim_ros.core.io.data import DataError
from tissue_sim_ros.core.io.experiment import Experiment


__all__ = ['is_uniaxial_folder', 'read_uniaxial_csv', 'read_uniaxial_folder', 'COLUMNS']

#: the columns a uniaxial file must have: time (s), length ratio (-), stress (kPa)
COLUMNS = ('Time', 'L', 'F')


def read_uniaxial_csv(path, length_m: float = 1.0, area_m2: float = 1.0,
                      specimen: str = 'uniaxial') -> Experiment:
    """Return one stretch test as an Experiment (see module docstring for the mapping).

    Raises
    ------
    DataError
        Missing columns, non-numeric values (file and line), or time not increasing.
    """
    path = Path(path)
    if not (length_m > 0 and area_m2 > 0):
        raise DataError(f'{path}: reference length {length_m!r} m and area {area_m2!r} m^2'
                        ' must be > 0')
    try:
        with open(path, newline='', encoding='utf-8') as fh:
            rows = list(csv.reader(fh))
    except (OSError, UnicodeDecodeError) as exc:
        raise DataError(f'{path}: cannot read: {exc}') from None
    if not rows or any(c not in rows[0] for c in COLUMNS):
        raise DataError(f'{path}: expected the columns {", ".join(COLUMNS)} (time s, length'
                        f' ratio L/L0, stress kPa); found {rows[0] if rows else "nothing"}')
    idx = [rows[0].index(c) for c in COLUMNS]
    values = []
    for line, row in enumerate(rows[1:], start=2):
        if not any(x.strip() for x in row):
            continue
        try:
            values.append([float(row[i]) for i in idx])
        except (ValueError, IndexError):
            raise DataError(f'{path}, line {line}: expected numbers in {", ".join(COLUMNS)},'
                            f' got {row}') from None
    data = np.array(values, dtype=float)
    if data.shape[0] < 3 or not np.all(np.isfinite(data)):
        raise DataError(f'{path}: need at least 3 finite rows, got {data.shape[0]}')
    t, ratio, stress_kpa = data.T
    if np.any(np.diff(t) <= 0):
        bad = int(np.argmax(np.diff(t) <= 0)) + 3
        raise DataError(f'{path}, line {bad}: time does not increase')
    return Experiment(
        specimen, path.stem, 0, t - t[0], (ratio - ratio[0]) * length_m,
        stress_kpa * 1e3 * area_m2, str(path), area_m2=area_m2, height_m=length_m)


def is_uniaxial_folder(path) -> bool:
    """Return true for a folder whose CSV files all have the uniaxial columns."""
    files = sorted(Path(path).glob('*.csv'))
    if not files:
        return False
    for f in files:
        with open(f, newline='', encoding='utf-8') as fh:
            header = next(csv.reader(fh), [])
        if any(c not in header for c in COLUMNS):
            return False
    return True


def read_uniaxial_folder(path, length_m: float = 1.0, area_m2: float = 1.0) -> list[Experiment]:
    """Return every uniaxial CSV of a folder, in the order of their ramp speed (name order).

    Each file is its own specimen's first loading (averaged data of separate tests), so a
    damage between loadings cannot be read into the order of the files.
    """
    files = sorted(Path(path).glob('*.csv'), key=_ramp_key)
    return [read_uniaxial_csv(f, length_m, area_m2, specimen=f.stem) for f in files]


def _ramp_key(path: Path):
    """Sort ``AvgRelaxed_0.1s`` before ``AvgRelaxed_10s``: by the number in the name."""
    import re

    m = re.search(r'(\d+(?:\.\d+)?)', path.stem)
    return (float(m.group(1)) if m else float('inf'), path.stem)
