"""Which inputs a batch command runs on: files, folders and globs, expanded per command."""

from __future__ import annotations

import glob
from pathlib import Path

from tissue_sim_ros.errors import ConfigurationError


__all__ = ['COMMANDS', 'expand_inputs', 'is_bag', 'is_phantom_folder']

#: the single-input commands a batch runs, and what each takes as one input
COMMANDS = {
    'diagnose': 'a measurement CSV, a measurement bag or a phantom folder',
    'fit': 'a measurement CSV, a measurement bag or a phantom folder',
    'materials': 'a phantom folder (a database root gives each of its phantoms)',
    'replay': 'a recorded bag (directory with metadata.yaml, or .mcap file)',
}


def is_bag(path: Path) -> bool:
    """Return true for a rosbag2 directory or an .mcap file."""
    return path.suffix == '.mcap' or (path.is_dir() and (path / 'metadata.yaml').is_file())


def is_phantom_folder(path: Path) -> bool:
    """Return true for a folder of the phantom database's per-test CSVs.

    Their files open with metadata lines (the test's name, then ``Compression test;``),
    where a measurement CSV opens with its header (``specimen,experiment,...``).
    """
    if not path.is_dir() or is_bag(path):
        return False
    first = next(iter(sorted(path.glob('*.csv'))), None)
    if first is None:
        return False
    with open(first, encoding='utf-8', errors='replace') as f:
        return ',' not in f.readline()


def _one_level(path: Path, command: str) -> list[Path]:
    """Return the inputs a named file or folder stands for."""
    if command == 'replay':
        if is_bag(path):
            return [path]
        if path.is_dir():  # a folder of bags
            return sorted(p for p in path.iterdir() if is_bag(p))
        return []
    if command == 'materials':
        if is_phantom_folder(path):
            return [path]
        if path.is_dir():  # the database root
            return sorted(p for p in path.iterdir() if is_phantom_folder(p))
        return []
    # diagnose / fit
    if path.is_file() or is_bag(path) or is_phantom_folder(path):
        return [path]
    if path.is_dir():
        return sorted(p for p in path.iterdir()
                      if (p.is_file() and p.suffix == '.csv') or is_bag(p) or is_phantom_folder(p))
    return []


def expand_inputs(command: str, patterns: list[str]) -> list[Path]:
    """Return the inputs of ``command`` named by ``patterns``, each once, in order.

    A pattern is a file, a folder (its inputs, one level down) or a glob. A pattern that
    names nothing is a clear error (a typo must not shrink a batch silently).
    """
    if command not in COMMANDS:
        raise ConfigurationError(
            f'batch command {command!r}: expected one of {", ".join(COMMANDS)}')
    out: list[Path] = []
    for pat in patterns:
        matches = [Path(p) for p in sorted(glob.glob(pat))] if glob.has_magic(pat) else [Path(pat)]
        found = [q for m in matches if m.exists() for q in _one_level(m, command)]
        if not found:
            raise ConfigurationError(
                f'batch {command}: {pat!r} names no input ({COMMANDS[command]} expected)')
        out += [q for q in found if q.resolve() not in {o.resolve() for o in out}]
    return out
