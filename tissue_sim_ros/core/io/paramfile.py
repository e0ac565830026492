"""Parameter sets by name or from a YAML file.

YAML layout (values in the model's SI units; units and bounds come from the model)::

    model: wiechert-nonlinear        # optional: the preset these values are for
    per_area: false                  # optional: true for per-m^2 (N/m^3) values
    parameters:
      k0: 2.03        # N/m
      kappa0: 909.9   # 1/m
      b1: 5073.0      # N*s/m
"""

from __future__ import annotations

from pathlib import Path

import yaml

from tissue_sim_ros.core.mechanics.models import Model, template_parameter
from tissue_sim_ros.core.mechanics.params import parameter_set, ParameterError, ParameterSet
from tissue_sim_ros.core.mechanics.presets import parameter_set_named, PARAMETER_SET_NAMES


__all__ = ['load_parameters', 'save_parameters']


def load_parameters(spec: str, model: Model | None = None) -> ParameterSet:
    """Load parameters from a named set (``takacs-nonlinear``) or a YAML file path.

    Raises
    ------
    ParameterError
        Unknown name, unreadable file, bad layout, or a value out of range (names the
        file and parameter).
    """
    if spec in PARAMETER_SET_NAMES:
        return parameter_set_named(spec)
    path = Path(spec)
    if not path.exists():
        raise ParameterError(
            f"'{spec}' is neither a parameter set ({', '.join(PARAMETER_SET_NAMES)}) nor an"
            ' existing YAML file'
        )
    try:
        doc = yaml.safe_load(path.read_text(encoding='utf-8'))
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as exc:
        raise ParameterError(f'{path}: cannot read parameter file: {exc}') from None
    if not isinstance(doc, dict) or not isinstance(doc.get('parameters'), dict):
        raise ParameterError(
            f"{path}: expected a mapping with a 'parameters:' mapping of name: value"
        )
    file_model = doc.get('model')
    if model is not None and file_model is not None and file_model != model.name:
        raise ParameterError(
            f"{path}: parameters are for model '{file_model}', not '{model.name}'"
        )
    per_area = bool(doc.get('per_area', False))
    params = []
    for name, value in doc['parameters'].items():
        if not isinstance(value, (int, float)) or isinstance(value, bool):
            raise ParameterError(f"{path}: parameter '{name}' = {value!r} is not a number")
        try:
            params.append(template_parameter(str(name), float(value), per_area))
        except ParameterError as exc:
            raise ParameterError(f'{path}: {exc}') from None
    try:
        return parameter_set(path.stem, params, per_area=per_area, source=str(path))
    except ParameterError as exc:
        raise ParameterError(f'{path}: {exc}') from None


def save_parameters(params: ParameterSet, path: str | Path, model: Model | None = None) -> None:
    """Write a set in the layout :func:`load_parameters` reads."""
    doc = {'model': model.name} if model is not None else {}
    doc['per_area'] = params.per_area
    doc['parameters'] = {p.name: float(p.value) for p in params}
    Path(path).write_text(yaml.safe_dump(doc, sort_keys=False), encoding='utf-8')
