"""Typed, validated access to flat parameter dictionaries (``'cylinder.stroke_m': 0.16``).

Rig files are ROS 2 parameter files; once flattened, every core object reads its values
through a :class:`ParameterReader`, which turns a missing key, a wrong type or an
implausible number into one :class:`~pneumatic_rig_model.errors.ConfigError` naming the
file and the key.
"""

from __future__ import annotations

import difflib
import math
from collections.abc import Iterable, Mapping
from typing import Any

from .errors import ConfigError

_MISSING = object()


#: the refusal of a key nobody reads (a rig check and the readers say it alike)
UNKNOWN_KEY = 'unknown key (misspelt, or not a parameter of this rig)'


def close_match(name: str, known: Iterable[str]) -> str:
    """``'; did you mean K?'`` with the known name ``K`` closest to ``name`` (a misspelling),
    else ``''``."""
    found = difflib.get_close_matches(name, sorted(known), n=1, cutoff=0.75)
    return f'; did you mean {found[0]}?' if found else ''


class ParameterReader:
    """Read values below ``prefix`` from ``params`` and remember which keys were used.

    ``source`` names the file (or node) the values came from, for error messages.
    """

    def __init__(self, params: Mapping[str, Any], *, source: str, prefix: str = '') -> None:
        self._params = params
        self.source = source
        self.prefix = prefix
        self.used: set[str] = set()

    def child(self, prefix: str) -> ParameterReader:
        """A reader for ``self.prefix + prefix`` sharing this reader's record of used keys."""
        reader = ParameterReader(self._params, source=self.source, prefix=self.prefix + prefix)
        reader.used = self.used
        return reader

    def has(self, key: str) -> bool:
        return self.prefix + key in self._params

    def _raw(self, key: str, default: Any) -> tuple[str, Any]:
        full = self.prefix + key
        if full in self._params:
            self.used.add(full)
            return full, self._params[full]
        if default is _MISSING:
            raise ConfigError(self.source, full, 'missing (required)')
        return full, default

    def number(
        self,
        key: str,
        default: Any = _MISSING,
        *,
        minimum: float | None = None,
        maximum: float | None = None,
        positive: bool = False,
        unit: str = '',
    ) -> float:
        """A finite float; ``positive`` refuses <= 0, ``minimum``/``maximum`` are inclusive."""
        full, value = self._raw(key, default)
        if isinstance(value, int) and not isinstance(value, bool):
            # rclpy refuses an integer for a declared double: catch it here too, without ROS
            raise ConfigError(
                self.source,
                full,
                f'expected a floating-point number{_in(unit)} (write {value}.0, not {value})',
            )
        if not isinstance(value, float):
            raise ConfigError(self.source, full, f'expected a number{_in(unit)}, got {value!r}')
        if not math.isfinite(value):
            raise ConfigError(
                self.source, full, f'expected a finite number{_in(unit)}, got {value!r}'
            )
        if positive and value <= 0.0:
            raise ConfigError(
                self.source, full, f'expected a positive number{_in(unit)}, got {value!r}'
            )
        if minimum is not None and value < minimum:
            raise ConfigError(
                self.source, full, f'expected a number >= {minimum}{_in(unit)}, got {value!r}'
            )
        if maximum is not None and value > maximum:
            raise ConfigError(
                self.source, full, f'expected a number <= {maximum}{_in(unit)}, got {value!r}'
            )
        return value

    def integer(self, key: str, default: Any = _MISSING, *, minimum: int | None = None) -> int:
        full, value = self._raw(key, default)
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(self.source, full, f'expected an integer, got {value!r}')
        if minimum is not None and value < minimum:
            raise ConfigError(
                self.source, full, f'expected an integer >= {minimum}, got {value!r}'
            )
        return value

    def boolean(self, key: str, default: Any = _MISSING) -> bool:
        full, value = self._raw(key, default)
        if not isinstance(value, bool):
            raise ConfigError(self.source, full, f'expected true or false, got {value!r}')
        return value

    def choice(self, key: str, choices: Iterable[str], default: Any = _MISSING) -> str:
        full, value = self._raw(key, default)
        allowed = tuple(choices)
        if not isinstance(value, str) or value not in allowed:
            raise ConfigError(
                self.source, full, f'expected one of {", ".join(allowed)}, got {value!r}'
            )
        return value

    def numbers(
        self, key: str, default: Any = _MISSING, *, length: int | None = None, unit: str = ''
    ) -> tuple[float, ...]:
        """A list of finite floats, of ``length`` items if given."""
        full, value = self._raw(key, default)
        if not isinstance(value, (list, tuple)) or any(
            not isinstance(item, float) or not math.isfinite(item) for item in value
        ):
            raise ConfigError(
                self.source, full, f'expected a list of finite numbers{_in(unit)}, got {value!r}'
            )
        if length is not None and len(value) != length:
            raise ConfigError(self.source, full, f'expected {length} numbers, got {len(value)}')
        return tuple(float(item) for item in value)

    def refuse_unknown(self, prefixes: Iterable[str] | None = None) -> None:
        """Raise for any key under ``prefixes`` (default: this reader's prefix) not read."""
        heads = tuple(prefixes) if prefixes is not None else (self.prefix,)
        for key in sorted(self._params):
            if key.startswith(heads) and key not in self.used:
                raise ConfigError(self.source, key, UNKNOWN_KEY + close_match(key, self.used))


def require_float(source: str, key: str, value: Any) -> float:
    """``value`` if it is a ``float``, else a :class:`ConfigError` for ``key`` of ``source``.

    As rclpy types a declared double: an integer (``1000`` in YAML) is refused with the
    spelling to use (``1000.0``), a bool or a string by its type. NaN and inf pass (the
    callers' own validation says what range is valid).
    """
    if isinstance(value, bool) or not isinstance(value, float):
        hint = (
            f' (write {float(value)!r}, not {value!r})'
            if isinstance(value, int) and not isinstance(value, bool)
            else ''
        )
        raise ConfigError(
            source, key, f'expected a float{hint}, got {type(value).__name__} {value!r}'
        )
    return value


def _in(unit: str) -> str:
    return f' in {unit}' if unit else ''
