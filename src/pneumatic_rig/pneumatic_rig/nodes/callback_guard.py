"""One guard for every callback of the rig nodes: production lives on, a test run fails.

A node on a rig (``ros2 run``, the console commands) must not die of one bad callback:
the guard logs the traceback once per call site, counts every error and keeps the node
alive (the valve driver's watchdog then fail-safes a loop that stopped commanding). Under
lockstep, in the harness and in the tests (``strict``) the same error is re-raised after it
is counted, so a bug fails the run or the test that exercises it, with its traceback:

* :class:`~pneumatic_rig.runtime.lockstep.Lockstep` makes the guards of its nodes strict;
* ``PNEUMATIC_RIG_STRICT_CALLBACKS=1`` in the environment makes every node strict from its
  start (the test suite sets it; a strict node process ends with the traceback and exit
  status 1, so the run that started it fails).
"""

from __future__ import annotations

import functools
import os
import traceback
from collections.abc import Callable
from typing import Any, TypeVar

__all__ = ['STRICT_ENV', 'CallbackError', 'CallbackErrors', 'guarded']

#: environment variable: ``1`` makes every node's callback guard strict from its start
STRICT_ENV = 'PNEUMATIC_RIG_STRICT_CALLBACKS'

Method = TypeVar('Method', bound=Callable[..., Any])


class CallbackError(RuntimeError):
    """An exception raised in a rig node's callback, re-raised by a strict guard.

    Its ``__cause__`` is the original exception.
    """


def strict_from_environment() -> bool:
    """True when ``$PNEUMATIC_RIG_STRICT_CALLBACKS`` asks for strict guards."""
    return os.environ.get(STRICT_ENV, '').strip().lower() in ('1', 'true', 'yes', 'on')


class CallbackErrors:
    """The errors of one node's callbacks: counted per call site, the first traceback of each kept.

    ``logger``: the node's rclpy logger (``error(text)``). ``strict`` (default: from
    ``$PNEUMATIC_RIG_STRICT_CALLBACKS``): re-raise every error as :class:`CallbackError`.
    """

    def __init__(self, node_name: str, logger: Any, *, strict: bool | None = None) -> None:
        self.node_name = node_name
        self.logger = logger
        self.strict = strict_from_environment() if strict is None else strict
        #: errors per call site (``'controller: control sample'``: count)
        self.per_site: dict[str, int] = {}
        #: the first traceback at each call site
        self.first_traceback: dict[str, str] = {}

    @property
    def count(self) -> int:
        """Errors raised in callbacks since the node started."""
        return sum(self.per_site.values())

    def report(self, site: str, error: BaseException) -> None:
        """Count ``error`` raised at ``site``; log its traceback if it is the site's first.

        A strict guard then re-raises it as :class:`CallbackError`.
        """
        seen = self.per_site.get(site, 0)
        self.per_site[site] = seen + 1
        if not seen:
            text = ''.join(traceback.format_exception(error)).rstrip()
            self.first_traceback[site] = text
            self.logger.error(
                f'{site}: {type(error).__name__}: {error} (later errors here are counted, not '
                f'logged)\n{text}'
            )
        if self.strict:
            raise CallbackError(
                f'{self.node_name}: {site}: {type(error).__name__}: {error}'
            ) from error

    def summary(self) -> str | None:
        """One line with the counts per site, or None when no callback raised."""
        if not self.per_site:
            return None
        sites = ', '.join(f'{site} x{n}' for site, n in self.per_site.items())
        return f'{self.count} callback errors: {sites}'


def guarded(site: str, *, on_error: str | None = None) -> Callable[[Method], Method]:
    """Decorate a node method so that an exception in it goes to ``self.callback_errors``.

    ``site`` names the call site in the log (``str.format``-ed with the call's positional
    arguments: ``'valve_{0} edge'``). ``on_error`` names a method of the node called with
    the error and the call's positional arguments before the error is reported (the valve
    driver's fail-safe). The method returns None
    when it raised (production).
    """

    def decorate(method: Method) -> Method:
        @functools.wraps(method)
        def wrapper(self: Any, *args: Any) -> Any:
            try:
                return method(self, *args)
            except CallbackError:
                raise  # a strict guard inside this one has counted it
            except Exception as error:  # noqa: BLE001 - the guard: counted, logged, strict re-raise
                if on_error is not None:
                    getattr(self, on_error)(error, *args)
                self.callback_errors.report(site.format(*args), error)
                return None

        return wrapper  # type: ignore[return-value]

    return decorate
