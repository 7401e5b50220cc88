"""The project's small error hierarchy.

Every error names where the problem is (file, field, topic) and the offending value, so a
user can fix the input without reading the code.
"""
from __future__ import annotations

from typing import Any

_MISSING = object()


class VesselFormationError(Exception):
    """Base class of every error this package raises on purpose."""


class ConfigError(VesselFormationError, ValueError):
    """A scenario, model, disturbance or gain setting is missing, malformed or out of range.

    ``field`` is a dotted path such as ``vessels.vessel_1.observer.ke1``; ``source`` is the
    file the setting came from, when there is one.
    """

    def __init__(self, field: str, problem: str, *, value: Any = _MISSING,
                 source: str | None = None) -> None:
        self.field = field
        self.problem = problem
        self.value = None if value is _MISSING else value
        self._value = value                     # _MISSING when no value was given
        self.source = source
        text = f'{field}: {problem}'
        if value is not _MISSING:
            text += f' (got {value!r})'
        if source:
            text = f'{source}: {text}'
        super().__init__(text)

    def with_source(self, source: str) -> ConfigError:
        """Return the same error, now naming the file it came from."""
        if self.source:
            return self
        return ConfigError(self.field, self.problem, value=self._value, source=source)


class BagError(VesselFormationError):
    """A bag is missing, unreadable, incomplete, or would be overwritten."""


class ObserverFailure(VesselFormationError):
    """A plugin observer raised or returned a non-finite estimate during a run; the message
    names the plugin and the distribution it comes from."""
