"""Exceptions of the core. Messages name the file (``source``) and key they are about."""

from __future__ import annotations


class ConfigError(ValueError):
    """A rig, scenario or parameter value that cannot be used.

    ``str(error)`` is one line: ``<source>: <key>: <what was expected>``.
    """

    def __init__(self, source: str, key: str, message: str) -> None:
        self.source = source
        self.key = key
        self.reason = message
        super().__init__(f'{source}: {key}: {message}' if key else f'{source}: {message}')
