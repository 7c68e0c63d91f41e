"""Progress of a run over simulated seconds: a tqdm bar on a terminal, a few plain lines elsewhere.

A bar redrawn ten times a second is right on a terminal and wrong in a file or a pipe (CI,
``> log``): every redraw stays in the log. So :func:`progress_bar` draws a tqdm bar only when
the stream is a TTY; otherwise it writes a plain line at most every ``interval_s`` wall seconds
(default 5 s) and one line at the end::

    laship_step_10mm: 6.0 / 15.0 s simulated
    laship_step_10mm: done, 15.0 / 15.0 s simulated in 12.3 s

ROS-free (no rclpy): the model-only ``simulate`` uses it too.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from types import TracebackType
from typing import Any, TextIO

__all__ = ['DEFAULT_INTERVAL_S', 'ProgressBar', 'progress_bar']

#: Wall seconds between two plain progress lines (off a terminal).
DEFAULT_INTERVAL_S = 5.0

_BAR_FORMAT = '{desc}: {percentage:3.0f}%|{bar}| {n:.1f}/{total:.1f} sim s [{elapsed}<{remaining}]'


def _is_tty(stream: TextIO) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError, OSError):  # no isatty, or a closed stream
        return False


class ProgressBar:
    """Progress over ``total_s`` simulated seconds; make one with :func:`progress_bar`.

    ``update(t_s)`` reports the simulated time reached [s] (cheap: call it as often as the loop
    likes), ``close()`` ends the progress output (idempotent). Also a context manager.
    """

    def __init__(
        self,
        total_s: float,
        description: str,
        *,
        enabled: bool,
        stream: TextIO,
        interval_s: float,
        clock: Callable[[], float],
    ) -> None:
        """See :func:`progress_bar`."""
        self.total_s = float(total_s)
        self.description = description
        self._stream = stream
        self._interval_s = max(float(interval_s), 1.0)
        self._clock = clock
        self._start = clock()
        self._next_line = self._start + self._interval_s
        self._t_s = 0.0
        self._closed = not enabled
        self._tqdm: Any = None
        #: ``'bar'`` (tqdm on a terminal), ``'lines'`` (plain lines) or ``'off'``.
        self.style = 'off'
        if not enabled:
            return
        self.style = 'lines'
        if _is_tty(stream):
            try:
                from tqdm import tqdm
            except ImportError:  # pragma: no cover - tqdm is in requirements.txt
                return
            self._tqdm = tqdm(
                total=round(self.total_s, 3),
                unit='sim s',
                desc=description,
                leave=False,
                file=stream,
                bar_format=_BAR_FORMAT,
            )
            self.style = 'bar'

    @property
    def enabled(self) -> bool:
        """True while progress is being shown (not disabled, not closed)."""
        return not self._closed

    def update(self, t_s: float) -> None:
        """The run has reached ``t_s`` simulated seconds."""
        if self._closed:
            return
        self._t_s = min(float(t_s), self.total_s)
        if self._tqdm is not None:
            self._tqdm.update(round(self._t_s, 3) - self._tqdm.n)
            return
        now = self._clock()
        if now >= self._next_line:
            self._write(f'{self.description}: {self._t_s:.1f} / {self.total_s:.1f} s simulated')
            self._next_line = now + self._interval_s

    def close(self) -> None:
        """End the progress output: clear the bar, or write the closing line."""
        if self._closed:
            return
        self._closed = True
        if self._tqdm is not None:
            self._tqdm.close()
            return
        wall = self._clock() - self._start
        # done when shown as the total (a wall-clock run's last tick stamped just before it)
        done = self._t_s > 0.0 and round(self._t_s, 1) >= round(self.total_s, 1)
        state = 'done' if done else 'stopped'
        took = f'{wall:.1f} s' if wall >= 0.1 else f'{wall * 1e3:.0f} ms'  # not "in 0.0 s"
        self._write(
            f'{self.description}: {state}, {self._t_s:.1f} / {self.total_s:.1f} s simulated '
            f'in {took}'
        )

    def _write(self, line: str) -> None:
        self._stream.write(line + '\n')
        self._stream.flush()

    def __enter__(self) -> ProgressBar:
        """Return self; :meth:`close` on leaving."""
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        """Close the progress output."""
        self.close()


def progress_bar(
    total_s: float,
    description: str,
    *,
    enabled: bool = True,
    stream: TextIO | None = None,
    interval_s: float = DEFAULT_INTERVAL_S,
    clock: Callable[[], float] = time.monotonic,
) -> ProgressBar:
    """Show the progress of a run of ``total_s`` simulated seconds.

    Args:
        total_s: Simulated seconds of the whole run [s].
        description: What runs, e.g. the scenario name; starts every line.
        enabled: False gives a bar that shows nothing (``--quiet``).
        stream: Where to write (default: ``sys.stderr`` at call time). A TTY gets a tqdm
            bar; anything else plain lines.
        interval_s: Least wall time between two plain lines [s] (at least 1 s).
        clock: Wall clock [s] for the plain lines' rate (tests pass a fake one).

    Returns:
        The :class:`ProgressBar`: call ``update(t_s)`` as the run advances and ``close()`` at
        the end (or use it in a ``with`` block).
    """
    return ProgressBar(
        total_s,
        description,
        enabled=enabled,
        stream=sys.stderr if stream is None else stream,
        interval_s=interval_s,
        clock=clock,
    )
