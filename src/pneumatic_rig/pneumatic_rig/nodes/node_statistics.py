"""What a rig node counts for benchmarks, kept apart from what it does: :class:`NodeStatistics`.

A node counts its own behaviour (samples, rejected inputs, fail-safes, resets: attributes of
the node, which tests and the lockstep read). Benchmarks want more, and that bookkeeping is
here, in one object per node (``node.statistics``):

* messages published per topic, and at every subscription match how many had been published
  by then (soak: a recorder that joins late can tell which messages it should have heard).
  The node creates its publishers with :meth:`NodeStatistics.publisher` and increments
  ``statistics.published[publisher.topic_name]`` at each publish (an increment: a Python
  wrapper around ``publish`` would cost a call per message, at 1 kHz);
* a measurement window (:meth:`NodeStatistics.reset`, on SIGUSR1: a benchmark leaves the
  start-up out): its wall time, the messages in it, the node's counts named in ``windowed``
  counted from its start, and the timings of :class:`TickTiming` (the plant's timer) or
  :class:`SampleTiming` (the controller's samples) restarted there;
* the JSON document (:meth:`NodeStatistics.stats`), written at exit into
  ``$PNEUMATIC_RIG_STATS_DIR`` (:func:`write_stats`), after which the node lingers until its
  reliable subscribers acknowledged what it published (:func:`linger_if_counted`).

Statistics are asked for by setting ``$PNEUMATIC_RIG_STATS_DIR``; without it the match events
are not watched (in an in-process lockstep run on the rclpy EventsExecutor their events delay
the first timers), nothing is written and nothing lingers. The counts are kept all the same.
Importing this module is cheap (no rclpy): a process installs the SIGUSR1 handler
(:func:`install_reset_handler`) before its slow imports.
"""

from __future__ import annotations

import json
import os
import signal
import time
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import Any

#: The environment variable naming the directory the statistics are written into.
STATS_DIR_VARIABLE = 'PNEUMATIC_RIG_STATS_DIR'


def stats_directory() -> Path | None:
    """``$PNEUMATIC_RIG_STATS_DIR``, or None when statistics are not asked for."""
    directory = os.environ.get(STATS_DIR_VARIABLE)
    return Path(directory) if directory else None


class TickTiming:
    """A periodic callback's timing: late ticks, the longest gap, the time spent in it.

    A tick is late when it comes more than 1.5 periods after the one before.
    """

    __slots__ = (
        'period_ns',
        'late_ticks',
        'max_tick_gap_ns',
        'tick_time_ns',
        'max_tick_time_ns',
        '_last_ns',
    )

    def __init__(self, period_ns: int) -> None:
        self.period_ns = period_ns
        self._last_ns: int | None = None
        self.reset()

    def tick(self, now_ns: int, spent_ns: int) -> None:
        """A tick at ``now_ns`` [ns] (the node's clock) that took ``spent_ns`` [ns]."""
        last = self._last_ns
        if last is not None:
            gap = now_ns - last
            if gap > self.max_tick_gap_ns:
                self.max_tick_gap_ns = gap
            if gap * 2 > 3 * self.period_ns:
                self.late_ticks += 1
        self._last_ns = now_ns
        self.tick_time_ns += spent_ns
        if spent_ns > self.max_tick_time_ns:
            self.max_tick_time_ns = spent_ns

    def restart(self) -> None:
        """The clock jumped (sim time reset): no gap across the jump."""
        self._last_ns = None

    def reset(self) -> None:
        self.late_ticks = 0
        self.max_tick_gap_ns = 0
        self.tick_time_ns = 0
        self.max_tick_time_ns = 0

    def stats(self) -> dict[str, Any]:
        return {
            'late_ticks': self.late_ticks,
            'max_tick_gap_s': self.max_tick_gap_ns * 1e-9,
            'tick_time_s': self.tick_time_ns * 1e-9,
            'max_tick_time_s': self.max_tick_time_ns * 1e-9,
        }


class SampleTiming:
    """A sampled loop's timing: the longest run of missed samples, the samples computed late.

    The loop notes a run with :meth:`missed` and increments ``late_samples`` itself (a sample
    computed more than a period after its instant).
    """

    __slots__ = ('longest_miss', 'late_samples')

    def __init__(self) -> None:
        self.reset()

    def missed(self, run: int) -> None:
        """``run`` samples in a row were missed."""
        if run > self.longest_miss:
            self.longest_miss = run

    def reset(self) -> None:
        self.longest_miss = 0
        self.late_samples = 0

    def stats(self) -> dict[str, Any]:
        return {'longest_miss': self.longest_miss, 'late_samples': self.late_samples}


class NodeStatistics:
    """A node's statistics for benchmarks (see the module docstring).

    ``figures``: the node's own counts and state for the document (rejected inputs, resets,
    ...). ``windowed``: JSON key -> name of a count attribute of the node, reported as the
    count since the window opened. ``timing``: a :class:`TickTiming` or :class:`SampleTiming`
    the node updates, restarted with the window. The node has a ``callback_count`` (every rig
    node counts its callbacks: the lockstep's settle reads it).
    """

    def __init__(
        self,
        node: Any,
        figures: Callable[[], dict[str, Any]],
        *,
        windowed: Mapping[str, str] | None = None,
        timing: TickTiming | SampleTiming | None = None,
    ) -> None:
        self.node = node
        self.enabled = stats_directory() is not None
        #: Messages published per topic (full name); the node increments it at each publish.
        self.published: dict[str, int] = {}
        #: Per topic: ``(subscriptions now matched, messages published so far)`` at every match
        #: or unmatch (only when :attr:`enabled`).
        self.matched_at: dict[str, list[tuple[int, int]]] = {}
        self.timing = timing
        self._figures = figures
        self._windowed = dict(windowed or {})
        self._window_t0 = time.monotonic()
        self._window_published: dict[str, int] = {}
        self._window_base = dict.fromkeys(self._windowed, 0)

    def publisher(self, msg_type: Any, topic: str, qos: Any) -> Any:
        """``node.create_publisher`` for a counted topic: its count starts at 0.

        When statistics are asked for, its match events are noted in :attr:`matched_at`.
        """
        node = self.node
        if not self.enabled:
            publisher = node.create_publisher(msg_type, topic, qos)
        else:
            from rclpy.event_handler import PublisherEventCallbacks

            name: list[str] = []  # the full topic name, known once the publisher exists

            def on_matched(info: Any) -> None:
                self.matched_at.setdefault(name[0], []).append(
                    (int(info.current_count), self.published.get(name[0], 0))
                )

            publisher = node.create_publisher(
                msg_type, topic, qos, event_callbacks=PublisherEventCallbacks(matched=on_matched)
            )
            name.append(publisher.topic_name)
        self.published.setdefault(publisher.topic_name, 0)
        return publisher

    def reset(self) -> None:
        """Open a measurement window here (SIGUSR1: :func:`reset_if_requested`)."""
        node = self.node
        self._window_t0 = time.monotonic()
        self._window_published = dict(self.published)
        self._window_base = {key: getattr(node, name) for key, name in self._windowed.items()}
        if self.timing is not None:
            self.timing.reset()

    def stats(self) -> dict[str, Any]:
        """The document written at exit: the window, the counts, the timings, the figures."""
        node = self.node
        base = self._window_published
        out: dict[str, Any] = {
            'window_s': time.monotonic() - self._window_t0,
            'window_published': {k: v - base.get(k, 0) for k, v in self.published.items()},
        }
        for key, name in self._windowed.items():
            out[key] = getattr(node, name) - self._window_base[key]
        out['node'] = node.get_fully_qualified_name()
        out['published'] = dict(self.published)
        out['matched_at'] = {k: list(v) for k, v in self.matched_at.items()}
        out['callbacks'] = node.callback_count
        if self.timing is not None:
            out.update(self.timing.stats())
        out.update(self._figures())
        return out

    @property
    def path(self) -> Path | None:
        """``$PNEUMATIC_RIG_STATS_DIR/<fqn>.<pid>.json``; None when no statistics are asked for."""
        directory = stats_directory()
        if directory is None:
            return None
        name = self.node.get_fully_qualified_name().strip('/').replace('/', '.')
        return directory / f'{name}.{os.getpid()}.json'

    def write(self) -> None:
        """Write :meth:`stats` as JSON where :attr:`path` says (nothing when it is None)."""
        path = self.path
        if path is None:
            return
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            tmp = path.with_suffix('.tmp')
            tmp.write_text(json.dumps(self.stats(), indent=1), encoding='utf-8')
            tmp.replace(path)
        except Exception as error:  # noqa: BLE001 - statistics are best effort
            self.node.get_logger().error(f'cannot write statistics to {path}: {error}')


# --------------------------------------------------------------------------- SIGUSR1: a window

#: SIGUSR1 requests not yet handled (see :func:`reset_if_requested`).
_RESET_REQUESTS: list[int] = []


def _on_reset_signal(signum: int, frame: Any) -> None:
    _RESET_REQUESTS.append(signum)


def install_reset_handler() -> None:
    """Note SIGUSR1 from now on, for :func:`reset_if_requested` (its default would end us).

    Installed once per process; calling it again does nothing.
    """
    try:
        if signal.getsignal(signal.SIGUSR1) is not _on_reset_signal:
            signal.signal(signal.SIGUSR1, _on_reset_signal)
    except (ValueError, AttributeError):  # pragma: no cover - not the main thread, or no SIGUSR1
        pass


def reset_if_requested(nodes: Iterable[Any]) -> None:
    """After a SIGUSR1, open a new window in the statistics of every node of ``nodes``.

    Called by the spin loop between callbacks (:func:`~pneumatic_rig.nodes.common.spin_nodes`).
    """
    if not _RESET_REQUESTS:
        return
    _RESET_REQUESTS.clear()
    for node in nodes:
        statistics = getattr(node, 'statistics', None)
        if statistics is not None:
            statistics.reset()


# --------------------------------------------------------------------------- at exit


def write_stats(node: Any) -> None:
    """Write ``node.statistics`` (if the node has any) into ``$PNEUMATIC_RIG_STATS_DIR``."""
    statistics = getattr(node, 'statistics', None)
    if statistics is not None:
        statistics.write()


def linger_if_counted(nodes: Iterable[Any], timeout_s: float = 5.0) -> None:
    """When statistics are asked for, wait until what ``nodes`` published is acknowledged.

    Every reliable subscriber (a recorder) then has the last messages before the publishers
    go, so its count can equal ours; at most ``timeout_s`` [s] in all (a subscriber that
    died never acknowledges).
    """
    if stats_directory() is None:
        return
    from rclpy.duration import Duration

    end = time.monotonic() + timeout_s
    for node in nodes:
        for publisher in node.publishers:
            left = end - time.monotonic()
            if left <= 0.0:
                return
            publisher.wait_for_all_acked(Duration(nanoseconds=int(left * 1e9)))


def write_and_linger(nodes: Iterable[Any]) -> None:
    """At exit: every node's statistics written, then :func:`linger_if_counted`.

    Written first: the windows end with the spinning, not with the linger.
    """
    nodes = list(nodes)
    for node in nodes:
        write_stats(node)
    linger_if_counted(nodes)
