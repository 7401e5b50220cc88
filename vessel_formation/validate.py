"""Validation helpers for configuration read from YAML or ROS parameters.

Each helper takes the value and its dotted field name and either returns a normalised value
(floats, ``numpy`` arrays) or raises :class:`~vessel_formation.errors.ConfigError` naming
the field and the value.
"""
from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np

from vessel_formation.errors import ConfigError


def as_mapping(value: Any, field: str) -> Mapping[str, Any]:
    """Require a mapping (YAML dict)."""
    if not isinstance(value, Mapping):
        raise ConfigError(field, 'must be a mapping', value=value)
    return value


def check_keys(cfg: Mapping[str, Any], field: str, *, required: Iterable[str] = (),
               optional: Iterable[str] = ()) -> None:
    """Reject missing required keys and unknown keys (typos must not pass silently)."""
    required = tuple(required)
    allowed = set(required) | set(optional)
    for key in required:
        if key not in cfg:
            raise ConfigError(f'{field}.{key}' if field else key, 'missing required field')
    for key in cfg:
        if key not in allowed:
            raise ConfigError(f'{field}.{key}' if field else str(key),
                              f'unknown field; expected one of {sorted(allowed)}')


def as_float(value: Any, field: str, *, min_value: float | None = None,
             max_value: float | None = None, strict_min: bool = False) -> float:
    """Require a finite real number (bools are rejected), optionally bounded."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(field, 'must be a number', value=value)
    out = float(value)
    if not math.isfinite(out):
        raise ConfigError(field, 'must be finite', value=value)
    if min_value is not None:
        if strict_min and out <= min_value:
            raise ConfigError(field, f'must be > {min_value}', value=value)
        if not strict_min and out < min_value:
            raise ConfigError(field, f'must be >= {min_value}', value=value)
    if max_value is not None and out > max_value:
        raise ConfigError(field, f'must be <= {max_value}', value=value)
    return out


def as_int(value: Any, field: str, *, min_value: int | None = None) -> int:
    """Require an integer (bools and floats are rejected)."""
    if isinstance(value, bool) or not isinstance(value, int):
        raise ConfigError(field, 'must be an integer', value=value)
    if min_value is not None and value < min_value:
        raise ConfigError(field, f'must be >= {min_value}', value=value)
    return int(value)


def as_vector(value: Any, field: str, length: int = 3) -> np.ndarray:
    """Require a list of ``length`` finite numbers; return a float64 array."""
    if isinstance(value, (str, bytes, Mapping)) or not isinstance(value, Iterable):
        raise ConfigError(field, f'must be a list of {length} numbers', value=value)
    items = list(value)
    if len(items) != length:
        raise ConfigError(field, f'must have {length} elements', value=value)
    return np.array([as_float(x, f'{field}[{k}]') for k, x in enumerate(items)])


def as_matrix(value: Any, field: str, shape: tuple[int, int] = (3, 3)) -> np.ndarray:
    """Require a nested list of finite numbers of the given shape."""
    if isinstance(value, (str, bytes, Mapping)) or not isinstance(value, Iterable):
        raise ConfigError(field, f'must be a {shape[0]}x{shape[1]} nested list', value=value)
    rows = list(value)
    if len(rows) != shape[0]:
        raise ConfigError(field, f'must have {shape[0]} rows', value=value)
    return np.vstack([as_vector(row, f'{field}[{i}]', shape[1]) for i, row in enumerate(rows)])


def as_bool(value: Any, field: str) -> bool:
    """Require a real boolean (YAML true/false), not a string or number."""
    if not isinstance(value, bool):
        raise ConfigError(field, 'must be true or false', value=value)
    return value


def as_str(value: Any, field: str, *, choices: Iterable[str] | None = None) -> str:
    """Require a string, optionally one of ``choices``."""
    if not isinstance(value, str):
        raise ConfigError(field, 'must be a string', value=value)
    if choices is not None:
        options = sorted(choices)
        if value not in options:
            raise ConfigError(field, f'unknown value; expected one of {options}', value=value)
    return value
