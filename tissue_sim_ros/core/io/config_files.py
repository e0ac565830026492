"""Find the package's config/*.yaml files: installed share dir, or the source tree."""

from __future__ import annotations

from pathlib import Path
import sys

import yaml

from tissue_sim_ros.errors import TissueSimError


__all__ = ['config_dir', 'load_ros_parameters', 'ConfigError']


class ConfigError(TissueSimError, ValueError):
    """A config file is missing or malformed."""


def config_dir() -> Path:
    """Directory holding the package's YAML files (colcon install, pip prefix or source tree)."""
    candidates = []
    try:  # a ROS workspace
        from ament_index_python.packages import get_package_share_directory

        candidates.append(Path(get_package_share_directory('tissue_sim_ros')) / 'config')
    except Exception:  # noqa: BLE001 - not installed through ament: fall through
        pass
    candidates.append(Path(sys.prefix) / 'share' / 'tissue_sim_ros' / 'config')
    candidates.append(Path(__file__).resolve().parents[3] / 'config')
    for c in candidates:
        if c.is_dir():
            return c
    raise ConfigError(f'config directory not found; looked in {", ".join(map(str, candidates))}')


def load_ros_parameters(path: str | Path) -> dict:
    """Return the ``ros__parameters`` mapping of a ROS 2 parameter file (first node entry)."""
    path = Path(path)
    try:
        doc = yaml.safe_load(path.read_text(encoding='utf-8'))
    except (OSError, yaml.YAMLError) as exc:
        raise ConfigError(f'{path}: cannot read: {exc}') from None
    if isinstance(doc, dict):
        for entry in doc.values():
            if isinstance(entry, dict) and isinstance(entry.get('ros__parameters'), dict):
                return dict(entry['ros__parameters'])
    raise ConfigError(f"{path}: expected '<node>: ros__parameters: {{...}}'")
