"""Validation helpers for configuration read from YAML or ROS parameters.

Each helper takes the value and its dotted field name and either returns a normalised value
(floats, ``numpy`` arrays) or raises :class:`~vessel_formation.errors.ConfigError` naming
the field and the value. A value too big to print (a 10^6-element list, a 10 MB string) is
shown abbreviated (:func:`shown`).

:func:`read_yaml_file` and :func:`load_yaml_text` are the one way YAML enters the package
(scenario files, model files, scenarios recorded in bags): ``yaml.SafeLoader`` (no Python
tags) plus limits against hostile files -- at most :data:`MAX_YAML_BYTES` bytes, nesting at
most :data:`MAX_YAML_DEPTH` levels, at most :data:`MAX_YAML_NODES` nodes once aliases are
expanded (a "billion laughs" alias bomb is refused before it is built), no recursive
aliases and no duplicate mapping keys (PyYAML would silently keep the last one).
"""
from __future__ import annotations

import math
import os
import reprlib
import stat
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from vessel_formation.errors import ConfigError

#: Largest YAML document read [bytes] (the paper's scenario is about 5 kB).
MAX_YAML_BYTES = 1 << 20
#: Deepest nesting of YAML collections (the paper's scenario nests 6 levels).
MAX_YAML_DEPTH = 64
#: Most YAML nodes after alias expansion (the paper's scenario has about 500, a generated
#: 100-vessel complete graph about 26,000).
MAX_YAML_NODES = 1_000_000

_REPR = reprlib.Repr()
_REPR.maxlist = _REPR.maxtuple = _REPR.maxdict = 8
_REPR.maxstring = _REPR.maxother = 80
_REPR.maxlevel = 3


class _Brief:
    """Stands in for a value too large to print; ``repr`` is a bounded abbreviation."""

    def __init__(self, value: Any) -> None:
        size = f', {len(value)} items' if isinstance(value, (list, tuple, Mapping)) else ''
        if isinstance(value, (str, bytes)):
            size = f', {len(value)} characters'
        try:
            text = _REPR.repr(value)
        except ValueError:          # an int too long to print (Python's 4300-digit limit)
            text = f'<{value.bit_length()}-bit integer>' if isinstance(value, int) else '?'
        self.text = f'{text} ({type(value).__name__}{size})'

    def __repr__(self) -> str:
        return self.text


def _is_small(value: Any, depth: int = 3) -> bool:
    if isinstance(value, int) and not isinstance(value, bool):
        return value.bit_length() <= 64
    if value is None or isinstance(value, (bool, float)):
        return True
    if isinstance(value, (str, bytes)):
        return len(value) <= 200
    if depth and isinstance(value, (list, tuple)) and len(value) <= 16:
        return all(_is_small(v, depth - 1) for v in value)
    if depth and isinstance(value, Mapping) and len(value) <= 16:
        return all(_is_small(k, 0) and _is_small(v, depth - 1) for k, v in value.items())
    return False


def shown(value: Any) -> Any:
    """``value`` itself if it prints short, else a bounded abbreviation of it (for errors).

    The check visits at most 16^3 items, so it is cheap even for an alias bomb."""
    return value if _is_small(value) else _Brief(value)


def as_mapping(value: Any, field: str) -> Mapping[str, Any]:
    """Require a mapping (YAML dict)."""
    if not isinstance(value, Mapping):
        raise ConfigError(field, 'must be a mapping', value=shown(value))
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
            key = _REPR.repr(key) if not _is_small(key) else key
            raise ConfigError(f'{field}.{key}' if field else str(key),
                              f'unknown field; expected one of {sorted(allowed)}')


def as_float(value: Any, field: str, *, min_value: float | None = None,
             max_value: float | None = None, strict_min: bool = False) -> float:
    """Require a finite real number (bools are rejected), optionally bounded."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(field, 'must be a number', value=shown(value))
    try:
        out = float(value)
    except OverflowError as err:
        raise ConfigError(field, 'must be finite (too large for a float)',
                          value=shown(value)) from err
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


def as_int(value: Any, field: str, *, min_value: int | None = None,
           max_value: int | None = None) -> int:
    """Require an integer (bools and floats are rejected), optionally bounded."""
    if isinstance(value, bool) or not isinstance(value, int):
        raise ConfigError(field, 'must be an integer', value=shown(value))
    if min_value is not None and value < min_value:
        raise ConfigError(field, f'must be >= {min_value}', value=shown(value))
    if max_value is not None and value > max_value:
        raise ConfigError(field, f'must be <= {max_value}', value=shown(value))
    return int(value)


def as_vector(value: Any, field: str, length: int = 3) -> np.ndarray:
    """Require a list of ``length`` finite numbers; return a float64 array."""
    if isinstance(value, (str, bytes, Mapping)) or not isinstance(value, Iterable):
        raise ConfigError(field, f'must be a list of {length} numbers', value=shown(value))
    items = list(value)
    if len(items) != length:
        raise ConfigError(field, f'must have {length} elements', value=shown(value))
    return np.array([as_float(x, f'{field}[{k}]') for k, x in enumerate(items)])


def as_matrix(value: Any, field: str, shape: tuple[int, int] = (3, 3)) -> np.ndarray:
    """Require a nested list of finite numbers of the given shape."""
    if isinstance(value, (str, bytes, Mapping)) or not isinstance(value, Iterable):
        raise ConfigError(field, f'must be a {shape[0]}x{shape[1]} nested list',
                          value=shown(value))
    rows = list(value)
    if len(rows) != shape[0]:
        raise ConfigError(field, f'must have {shape[0]} rows', value=shown(value))
    return np.vstack([as_vector(row, f'{field}[{i}]', shape[1]) for i, row in enumerate(rows)])


def as_bool(value: Any, field: str) -> bool:
    """Require a real boolean (YAML true/false), not a string or number."""
    if not isinstance(value, bool):
        raise ConfigError(field, 'must be true or false', value=shown(value))
    return value


def as_str(value: Any, field: str, *, choices: Iterable[str] | None = None) -> str:
    """Require a string, optionally one of ``choices``."""
    if not isinstance(value, str):
        raise ConfigError(field, 'must be a string', value=shown(value))
    if choices is not None:
        options = sorted(choices)
        if value not in options:
            raise ConfigError(field, f'unknown value; expected one of {options}',
                              value=shown(value))
    return value


# ---------------------------------------------------------------------------- YAML input

class _StrictLoader(yaml.SafeLoader):
    """``yaml.SafeLoader`` that refuses deep nesting and duplicate mapping keys."""

    def __init__(self, stream: str) -> None:
        super().__init__(stream)
        self._depth = 0

    def compose_node(self, parent: Any, index: Any) -> Any:
        self._depth += 1
        try:
            if self._depth > MAX_YAML_DEPTH:
                raise yaml.composer.ComposerError(
                    None, None, f'nested deeper than {MAX_YAML_DEPTH} levels',
                    self.peek_event().start_mark)
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1

    def construct_mapping(self, node: Any, deep: bool = False) -> Any:
        if isinstance(node, yaml.MappingNode):
            seen: set[Any] = set()
            for key_node, _ in node.value:
                if key_node.tag == 'tag:yaml.org,2002:merge':
                    continue            # '<<' merges: later keys override on purpose
                key = self.construct_object(key_node, deep=True)
                try:
                    duplicate = key in seen
                except TypeError:
                    continue            # unhashable: the base class reports it
                if duplicate:
                    raise yaml.constructor.ConstructorError(
                        'while constructing a mapping', node.start_mark,
                        f'found duplicate key {shown(key)!r}', key_node.start_mark)
                seen.add(key)
        return super().construct_mapping(node, deep=deep)


def _expanded_nodes(root: yaml.Node) -> int:
    """Nodes of the document with every alias expanded, without expanding anything: shared
    nodes are counted once per reference from memoised subtree sizes. Raises ComposerError
    on a recursive alias (a node inside itself)."""
    sizes: dict[int, int] = {}
    active: set[int] = set()

    def size(node: yaml.Node) -> int:
        key = id(node)
        if key in sizes:
            return sizes[key]
        if key in active:
            raise yaml.composer.ComposerError(None, None, 'recursive alias (a node that '
                                              'contains itself)', node.start_mark)
        active.add(key)
        total = 1
        if isinstance(node, yaml.SequenceNode):
            total += sum(size(child) for child in node.value)
        elif isinstance(node, yaml.MappingNode):
            total += sum(size(k) + size(v) for k, v in node.value)
        active.discard(key)
        sizes[key] = total = min(total, MAX_YAML_NODES + 1)
        return total

    return size(root)


def load_yaml_text(text: str, *, source: str | None = None, what: str = 'YAML',
                   max_bytes: int = MAX_YAML_BYTES) -> Any:
    """Parse one YAML document safely (see the module docstring); ConfigError naming the
    line and column otherwise. ``what`` names the document in messages; ``max_bytes``
    bounds its length (pure-Python YAML parses about 0.2-1 MB/s here)."""
    if not isinstance(text, str):
        raise ConfigError('(file)', f'{what} must be text', value=type(text).__name__,
                          source=source)
    if len(text) > max_bytes:
        raise ConfigError('(file)', f'{what} is larger than the limit of {max_bytes} '
                          'bytes', value=len(text), source=source)
    loader = None
    try:
        loader = _StrictLoader(text)          # the reader already refuses e.g. NUL bytes
        node = loader.get_single_node()
        if node is None:
            return None
        if _expanded_nodes(node) > MAX_YAML_NODES:
            raise yaml.composer.ComposerError(
                None, None, f'more than {MAX_YAML_NODES} nodes once aliases are expanded '
                '(an alias bomb?)', node.start_mark)
        return loader.construct_document(node)
    except yaml.YAMLError as err:
        mark = getattr(err, 'problem_mark', None)
        where = f'line {mark.line + 1}, column {mark.column + 1}' if mark else '(yaml)'
        problem = ' '.join(str(getattr(err, 'problem', None) or err).split())   # one line
        raise ConfigError(where, f'not valid {what}: {problem}', source=source) from err
    except RecursionError as err:
        raise ConfigError('(yaml)', f'not valid {what}: nested too deeply',
                          source=source) from err
    except ValueError as err:       # e.g. an integer of more than 4300 digits
        raise ConfigError('(yaml)', f'not valid {what}: {err}', source=source) from err
    finally:
        if loader is not None:
            loader.dispose()


def read_text_file(path: str | os.PathLike[str], *, field: str = '(file)',
                   what: str = 'file', source: str | None = None,
                   max_bytes: int = MAX_YAML_BYTES) -> str:
    """The UTF-8 text of a regular file of at most ``max_bytes`` bytes.

    A directory, a device or FIFO (which could block forever), an unreadable, oversized or
    binary file raises ConfigError naming ``field`` and the path (``source``: the file that
    referenced it, if any; else the path itself).
    """
    path = Path(path)

    def fail(problem: str) -> ConfigError:
        if source is None:
            return ConfigError(field, problem, source=str(path))
        return ConfigError(field, problem, value=str(path), source=source)

    try:
        info = path.stat()
        if not stat.S_ISREG(info.st_mode):
            kind = 'a directory' if stat.S_ISDIR(info.st_mode) else 'not a regular file'
            raise fail(f'cannot read {what}: {kind}')
        if info.st_size > max_bytes:
            raise fail(f'{what} is {info.st_size} bytes, larger than the limit of {max_bytes}')
        with open(path, 'rb') as stream:
            data = stream.read(max_bytes + 1)
    except OSError as err:
        raise fail(f'cannot read {what}: {err.strerror or err}') from err
    if len(data) > max_bytes:
        raise fail(f'{what} is larger than the limit of {max_bytes} bytes')
    try:
        return data.decode('utf-8')
    except UnicodeDecodeError as err:
        raise fail(f'{what} is not UTF-8 text (a binary file?): byte {err.start} '
                   f'is 0x{data[err.start]:02x}') from err


def read_yaml_file(path: str | os.PathLike[str], *, field: str = '(file)',
                   what: str = 'YAML file', source: str | None = None) -> Any:
    """:func:`read_text_file` + :func:`load_yaml_text`: one YAML file, safely. Parse errors
    name the file itself."""
    text = read_text_file(path, field=field, what=what, source=source)
    return load_yaml_text(text, source=str(path), what=what)
