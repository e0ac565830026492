r"""ROS 2 message definitions as rosbag2 stores them in MCAP schemas (ros2msg encoding).

rosbag2 writes the type's .msg text followed by each dependency as
``\\n`` + 80 ``=`` + ``\\nMSG: pkg/Name\\n`` + its text. The definitions this package
records are embedded (msgdefs.json, generated from the ROS 2 Jazzy message packages, whose
definitions are Apache-2.0), so bags are written without a ROS install; any other type is
assembled from .msg files found under ``<prefix>/share/<pkg>/msg/``.
"""

from __future__ import annotations

from functools import lru_cache
import json
import os
from pathlib import Path
import re
import sys

from tissue_sim_ros.errors import TissueSimError


__all__ = ['definition', 'build_definition', 'MsgdefError']

SEPARATOR = '=' * 80
PRIMITIVES = {
    'bool',
    'byte',
    'char',
    'float32',
    'float64',
    'int8',
    'uint8',
    'int16',
    'uint16',
    'int32',
    'uint32',
    'int64',
    'uint64',
    'string',
    'wstring',
}
_EMBEDDED_PATH = Path(__file__).with_name('msgdefs.json')


class MsgdefError(TissueSimError, LookupError):
    """A message definition cannot be found."""


@lru_cache(maxsize=1)
def _embedded() -> dict:
    return json.loads(_EMBEDDED_PATH.read_text(encoding='utf-8'))


def _split(type_name: str) -> tuple[str, str]:
    parts = type_name.split('/')
    if len(parts) == 3 and parts[1] == 'msg':
        return parts[0], parts[2]
    if len(parts) == 2:
        return parts[0], parts[1]
    raise MsgdefError(f"message type {type_name!r}: expected 'package/msg/Name'")


def _share_dirs() -> list[Path]:
    dirs = [
        Path(p) / 'share' for p in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p
    ]
    dirs.append(Path(sys.prefix) / 'share')
    return dirs


def _msg_text(pkg: str, name: str, search: list[Path]) -> str:
    for d in search:
        f = d / pkg / 'msg' / f'{name}.msg'
        if f.is_file():
            return f.read_text(encoding='utf-8')
    raise MsgdefError(
        f'definition of {pkg}/msg/{name} not found (looked in {", ".join(map(str, search))})'
    )


def _dependencies(pkg: str, text: str) -> list[tuple[str, str]]:
    deps = []
    for line in text.splitlines():
        line = line.split('#', 1)[0].strip()
        if not line:
            continue
        field_type = line.split()[0]  # constants ('TYPE NAME=VALUE') always have primitive types
        base = re.sub(r'\[.*?\]$', '', field_type)
        base = re.sub(r'<=\d+$', '', base)
        if base in PRIMITIVES:
            continue
        if '/' in base:
            dpkg, dname = _split(base)
        else:
            dpkg, dname = pkg, base
        deps.append((dpkg, dname))
    return deps


def build_definition(type_name: str, search: list[Path] | None = None) -> str:
    """Assemble the concatenated definition of ``type_name`` from .msg files."""
    search = search if search is not None else _share_dirs()
    pkg, name = _split(type_name)
    root = _msg_text(pkg, name, search)
    seen: list[tuple[str, str]] = []
    texts: dict[tuple[str, str], str] = {}

    def visit(p: str, n: str, text: str) -> None:
        for dep in _dependencies(p, text):
            if dep in seen or dep == (pkg, name):
                continue
            seen.append(dep)
            texts[dep] = _msg_text(dep[0], dep[1], search)
            visit(dep[0], dep[1], texts[dep])

    visit(pkg, name, root)
    out = root.rstrip('\n')
    for dep in seen:
        out += f'\n{SEPARATOR}\nMSG: {dep[0]}/{dep[1]}\n{texts[dep].rstrip(chr(10))}'
    return out + '\n'


def definition(type_name: str) -> str:
    """Return the concatenated definition: embedded, else built from installed .msg files."""
    pkg, name = _split(type_name)
    key = f'{pkg}/msg/{name}'
    emb = _embedded()
    if key in emb:
        return emb[key]
    return build_definition(key)
