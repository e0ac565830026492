"""Importer for the silicone phantom compression data.

Importer for the silicone phantom compression data (Tissue Phantom Material Database,
CC BY 4.0; see the folder's SOURCE.md for credit).

File layout: 7 metadata lines (sample, test type, cylinder size, speed, machine, load cell),
a header, then rows ``Time (s), Compression (mm), Load (N), Engineering Strain [-], ...``.
Compression and load are positive; the strain columns are negative (compression) and not
used. Each file is one loading of one sample, from rest.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
import math
from pathlib import Path

import numpy as np

from tissue_sim_ros.core.io.data import DataError
from tissue_sim_ros.core.io.experiment import Experiment


__all__ = ['read_phantom_csv', 'read_phantom_folder', 'PHANTOM_CREDIT', 'StressStrainTest',
           'read_stress_strain_csv', 'read_stress_strain_folder', 'BundledCurve',
           'read_mean_curve_csv']

PHANTOM_CREDIT = (
    'Dawood, A.B., Zhang, Z., Suulker, C., Osman, D., Abdulali, A., Angelmahr, M., Althoefer, K.'
    ' (2026). Hyperelastic Characterisation of Silicone Tissue Phantoms: A Parametric Database'
    ' with Model Selection and Inverse Design Framework. Tissue Phantom Material Database v1.0.0,'
    ' CC BY 4.0.'
)
METADATA_LINES = 7


def _read_columns(path: Path, columns: list[str]) -> tuple[list[str], np.ndarray]:
    """Return the file's lines and its data rows in ``columns`` (header names), checked.

    Errors name the file and line: unreadable, too short, a missing column, a value that
    is not a finite number.
    """
    try:
        lines = path.read_text(encoding='utf-8', errors='strict').splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise DataError(f'{path}: cannot read: {exc}') from None
    if len(lines) < METADATA_LINES + 3:
        raise DataError(
            f'{path}: {len(lines)} lines; expected {METADATA_LINES} metadata lines, a header and'
            ' data'
        )
    header = [h.strip() for h in lines[METADATA_LINES].split(',')]
    missing = [c for c in columns if c not in header]
    if missing:
        raise DataError(f'{path}:{METADATA_LINES + 1}: header lacks {missing}; got {header}')
    idx = [header.index(c) for c in columns]
    rows = []
    for ln, row in enumerate(csv.reader(lines[METADATA_LINES + 1:]), start=METADATA_LINES + 2):
        if not row:
            continue
        try:
            vals = [float(row[i]) for i in idx]
        except (ValueError, IndexError):
            raise DataError(
                f'{path}:{ln}: expected numbers in columns {columns}, got {row}'
            ) from None
        if not all(math.isfinite(v) for v in vals):
            raise DataError(f'{path}:{ln}: non-finite value in {row}')
        rows.append(vals)
    return lines, np.array(rows)


def _sample_and_order(stem: str) -> tuple[str, str, int]:
    """Return (phantom, sample, test number) of a file stem ``EF30_0T_A1``, else (stem, '', 0)."""
    phantom, _, tag = stem.rpartition('_')
    if phantom and len(tag) >= 2 and tag[0].isalpha() and tag[1:].isdigit():
        return phantom, tag[0], int(tag[1:])
    return stem, '', 0


def read_phantom_csv(path: str | Path, every: int = 1) -> Experiment:
    """One phantom test as an Experiment in SI units (every ``every``-th row).

    A database file ``EF30_0T_A3`` is the third loading of specimen ``EF30_0T_A`` (sample A):
    specimen ``EF30_0T_A``, name ``A3``, ``index_in_specimen`` 2; other names are one
    loading of their own specimen.
    """
    path = Path(path)
    lines, rows = _read_columns(path, ['Time (s)', 'Compression (mm)', 'Load (N)'])
    a = rows[::every]
    t, d, f = a[:, 0], a[:, 1] * 1e-3, a[:, 2]
    keep = np.concatenate([[True], np.diff(t) > 0])
    phantom, sample, order = _sample_and_order(path.stem)
    specimen, name, index = ((f'{phantom}_{sample}', f'{sample}{order}', order - 1) if sample
                             else (path.stem, 'compression', 0))
    diameter = _metadata_mm(lines, 'Cylinder Diameter', path)
    height = _metadata_mm(lines, 'Cylinder Height', path)
    return Experiment(specimen, name, index, t[keep] - t[0], d[keep], f[keep], str(path),
                      math.pi * diameter**2 / 4.0, height)


def read_phantom_folder(
    folder: str | Path, pattern: str = '*.csv', every: int = 1
) -> list[Experiment]:
    """Every test file of one phantom folder (e.g. EF30_0T), in specimen and test order."""
    files = sorted(Path(folder).glob(pattern))
    if not files:
        raise DataError(f'{folder}: no files matching {pattern}')
    exps = [read_phantom_csv(f, every) for f in files]
    return sorted(exps, key=lambda e: (e.specimen, e.index_in_specimen))


STRESS_STRAIN_COLUMNS = {
    'eng_strain': 'Engineering Strain [-]', 'eng_stress_kPa': 'Engineering Stress (kPa)',
    'true_strain': 'True Strain [-]', 'true_stress_kPa': 'True Stress (kPa)',
}


@dataclass(frozen=True)
class StressStrainTest:
    """One test of the database in its stress-strain columns (negative in compression).

    Attributes
    ----------
    name, phantom, sample : str
        File stem (``EF30_0T_A1``), phantom (``EF30_0T``) and sample (``A``).
    order : int
        Test number within the sample (1..5).
    eng_strain, eng_stress_kPa, true_strain, true_stress_kPa : ndarray
    diameter_m, height_m : float
        Cylinder geometry from the metadata header.
    time_s : ndarray or None
        Time of each row (s).
    """

    name: str
    phantom: str
    sample: str
    order: int
    eng_strain: np.ndarray
    eng_stress_kPa: np.ndarray
    true_strain: np.ndarray
    true_stress_kPa: np.ndarray
    diameter_m: float
    height_m: float
    time_s: np.ndarray | None = None

    @property
    def area_m2(self) -> float:
        """Return the loaded (end-face) area of the cylinder (m^2)."""
        return math.pi * self.diameter_m**2 / 4.0


def _metadata_mm(lines: list[str], key: str, path: Path) -> float:
    for ln, line in enumerate(lines[:METADATA_LINES], start=1):
        if line.lower().startswith(key.lower()):
            text = line.split(':', 1)[1].strip().rstrip(';').strip().lower()
            try:
                return float(text.removesuffix('mm')) * 1e-3
            except ValueError:
                raise DataError(f'{path}:{ln}: {key} {text!r}: expected e.g. "50mm"') from None
    raise DataError(f'{path}: no "{key}" in the {METADATA_LINES} metadata lines')


def read_stress_strain_csv(path: str | Path) -> StressStrainTest:
    """One database test in its stress-strain columns, with sample, order and geometry."""
    path = Path(path)
    lines, a = _read_columns(path, list(STRESS_STRAIN_COLUMNS.values()) + ['Time (s)'])
    stem = path.stem
    phantom, sample, order = _sample_and_order(stem)
    return StressStrainTest(stem, phantom, sample, order, a[:, 0], a[:, 1], a[:, 2],
                            a[:, 3], _metadata_mm(lines, 'Cylinder Diameter', path),
                            _metadata_mm(lines, 'Cylinder Height', path), a[:, 4])


def read_stress_strain_folder(folder: str | Path) -> list[StressStrainTest]:
    """Every test of one phantom folder, in sample and test order."""
    files = sorted(Path(folder).glob('*.csv'))
    if not files:
        raise DataError(f'{folder}: no test files (*.csv)')
    tests = [read_stress_strain_csv(f) for f in files]
    return sorted(tests, key=lambda t: (t.sample, t.order))


@dataclass(frozen=True)
class BundledCurve:
    """A phantom's mean engineering stress-strain curve as bundled with the package.

    Attributes
    ----------
    phantom : str
        Database folder name (``EF30_0T``).
    eng_strain, eng_stress_kPa, sd_kPa : ndarray
        Strain (negative in compression), mean stress and its standard deviation between
        tests (kPa).
    meta : dict
        The header's ``# key: value`` lines (geometry, tests, sample scales, source).
    """

    phantom: str
    eng_strain: np.ndarray
    eng_stress_kPa: np.ndarray
    sd_kPa: np.ndarray
    meta: dict


def read_mean_curve_csv(path: str | Path) -> BundledCurve:
    """Read a bundled mean curve (``# key: json`` header lines, then three columns)."""
    import json

    path = Path(path)
    try:
        lines = path.read_text(encoding='utf-8').splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise DataError(f'{path}: cannot read: {exc}') from None
    meta, rows = {}, []
    for ln, line in enumerate(lines, start=1):
        if line.startswith('#'):
            key, _, value = line[1:].partition(':')
            try:
                meta[key.strip()] = json.loads(value)
            except ValueError:
                raise DataError(f'{path}:{ln}: header value of {key.strip()!r} is not JSON: '
                                f'{value.strip()!r}') from None
        elif line.strip() and not line.startswith('eng_strain'):
            try:
                row = [float(v) for v in line.split(',')]
            except ValueError:
                raise DataError(f'{path}:{ln}: expected three numbers, got {line!r}') from None
            if len(row) != 3 or not all(math.isfinite(v) for v in row):
                raise DataError(f'{path}:{ln}: expected three finite numbers, got {line!r}')
            rows.append(row)
    if len(rows) < 10:
        raise DataError(f'{path}: {len(rows)} data rows; expected a curve (>= 10)')
    a = np.array(rows)
    return BundledCurve(meta.get('phantom', path.stem), a[:, 0], a[:, 1], a[:, 2], meta)
