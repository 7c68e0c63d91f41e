"""Two runs of one experiment side by side: aligned in time, their signals differenced.

A simulation and a recording of the same experiment rarely start at the same
moment: a rig's bag starts when the operator starts recording, a simulation at
0 s. Before their signals are differenced, run B's time axis is shifted onto
run A's:

- times are taken from each run's own start (:meth:`RunData.start_time_s`, as
  the metrics and plots do);
- by default both are aligned on their first reference change (the first
  sample at which the setpoint takes a new value): the offset is
  ``t_change_B - t_change_A`` [s];
- or by a given offset [s]: B's events happen ``offset_s`` after A's, so B's
  time ``t`` is A's time ``t - offset_s``.

Over the overlapping time (both runs have samples) each signal is
differenced, ``B - A``: RMS, largest magnitude and mean, in SI units. Signals:
the setpoint, the reported position (``encoder/position``, else the ground
truth), both chamber pressures, and in force mode the net force. The measured
signals are interpolated linearly onto one uniform grid (the finer of the two
median sample periods). The setpoint holds each value until the next, so it
is held, and its difference is exact: time-weighted over every change of
either run, changes less than :data:`SIMULTANEOUS_S` apart being simultaneous.
No rclpy here.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field, fields
from typing import Any

import numpy as np
from numpy.typing import NDArray

from pneumatic_rig.analysis.metrics import constant_segments
from pneumatic_rig.analysis.run_data import RunData, TimeSeries

__all__ = [
    'ALIGN_OFFSET',
    'ALIGN_REFERENCE',
    'MAX_GRID_POINTS',
    'SIMULTANEOUS_S',
    'Comparison',
    'ComparisonError',
    'SignalDifference',
    'aligned_runs',
    'alignment_offset_s',
    'compare_runs',
    'first_reference_change_s',
    'metric_differences',
]

#: How the runs were aligned: on their first reference changes, or by a given offset.
ALIGN_REFERENCE = 'first reference change'
ALIGN_OFFSET = 'given offset'
#: The difference grid has at most this many points (its step grows beyond).
MAX_GRID_POINTS = 500_000
#: Setpoint changes of the two runs closer than this count as simultaneous [s].
SIMULTANEOUS_S = 1.0e-6


class ComparisonError(ValueError):
    """Two runs cannot be compared as asked (no reference change to align on, ...)."""


@dataclass(frozen=True)
class SignalDifference:
    """``B - A`` of one signal over the overlapping time.

    Attributes:
        signal: Name, e.g. ``'position'``, ``'pressure_a'``.
        unit: SI unit of the values (``'m'``, ``'Pa'``, ``'N'``).
        rms: Root mean square of the difference [unit]; None without overlap.
        max_abs: Largest magnitude of the difference [unit]; None without overlap.
        mean: Mean difference [unit] (its sign: B above A); None without overlap.
        start_s, end_s: The interval differenced, in A's time from its start [s].
        samples: Grid points differenced (0 when a run lacks the signal).
    """

    signal: str
    unit: str
    rms: float | None
    max_abs: float | None
    mean: float | None
    start_s: float | None
    end_s: float | None
    samples: int


@dataclass(frozen=True)
class Comparison:
    """How two runs were aligned, and their signal differences.

    Attributes:
        labels: Names of run A and run B (e.g. ``('sim', 'rig')``).
        aligned_on: :data:`ALIGN_REFERENCE` or :data:`ALIGN_OFFSET`.
        offset_s: B's time minus A's time for the same event [s].
        change_a_s, change_b_s: First reference change of each run from its
            start [s] (None if its setpoint never changes).
        overlap_start_s, overlap_end_s: Time both runs cover, in A's time from
            its start [s] (equal when they do not overlap).
        differences: One :class:`SignalDifference` per signal.
    """

    labels: tuple[str, str]
    aligned_on: str
    offset_s: float
    change_a_s: float | None
    change_b_s: float | None
    overlap_start_s: float
    overlap_end_s: float
    differences: list[SignalDifference] = field(default_factory=list)

    @property
    def overlap_s(self) -> float:
        """Length of the overlapping time [s]."""
        return max(0.0, self.overlap_end_s - self.overlap_start_s)

    def difference(self, signal: str) -> SignalDifference:
        """The difference of ``signal`` (KeyError if it is not compared)."""
        for diff in self.differences:
            if diff.signal == signal:
                return diff
        raise KeyError(signal)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form: alignment, overlap and ``differences`` keyed by signal."""
        out: dict[str, Any] = {
            'labels': list(self.labels),
            'aligned_on': self.aligned_on,
            'offset_s': self.offset_s,
            'first_reference_change_s': {
                self.labels[0]: self.change_a_s,
                self.labels[1]: self.change_b_s,
            },
            'overlap_start_s': self.overlap_start_s,
            'overlap_end_s': self.overlap_end_s,
            'overlap_s': self.overlap_s,
            'differences': {},
        }
        for diff in self.differences:
            row = asdict(diff)
            out['differences'][row.pop('signal')] = row
        return out


def first_reference_change_s(run: RunData) -> float | None:
    """Time of the first setpoint change from the run's start [s]; None if it never changes."""
    segments = constant_segments(run.setpoint, run.end_time_s())
    if len(segments) < 2:
        return None
    return segments[1].start_s - run.start_time_s()


def alignment_offset_s(
    run_a: RunData,
    run_b: RunData,
    *,
    offset_s: float | None = None,
    names: tuple[str, str] = ('A', 'B'),
) -> tuple[float, str, float | None, float | None]:
    """``(offset_s, aligned_on, change_a_s, change_b_s)`` of B against A.

    With ``offset_s`` given it is used as it is; otherwise the runs are
    aligned on their first reference changes.

    Raises:
        ComparisonError: ``offset_s`` is not finite, or without it a run's
            setpoint never changes (the message names that run by ``names``).
    """
    change_a, change_b = first_reference_change_s(run_a), first_reference_change_s(run_b)
    if offset_s is not None:
        if not math.isfinite(offset_s):
            msg = f'offset: expected a finite number of seconds, got {offset_s!r}'
            raise ComparisonError(msg)
        return float(offset_s), ALIGN_OFFSET, change_a, change_b
    for name, change in zip(names, (change_a, change_b), strict=True):
        if change is None:
            msg = (
                f'{name}: its setpoint never changes, so there is no reference change to '
                'align on; give the offset (--offset-s SECONDS)'
            )
            raise ComparisonError(msg)
    assert change_a is not None and change_b is not None
    return change_b - change_a, ALIGN_REFERENCE, change_a, change_b


def _position(run: RunData) -> TimeSeries:
    return run.encoder_position if len(run.encoder_position) else run.piston_position


def _signals(run_a: RunData, run_b: RunData) -> list[tuple[str, str, TimeSeries, TimeSeries]]:
    """(name, unit, series of A, series of B) of every compared signal."""
    force = run_a.mode == 'force' and run_b.mode == 'force'
    setpoint_unit = 'N' if force else ('m' if run_a.mode == run_b.mode == 'position' else '')
    rows = [
        ('setpoint', setpoint_unit, run_a.setpoint, run_b.setpoint),
        ('position', 'm', _position(run_a), _position(run_b)),
        ('pressure_a', 'Pa', run_a.pressure_a, run_b.pressure_a),
        ('pressure_b', 'Pa', run_a.pressure_b, run_b.pressure_b),
    ]
    if force:
        rows.append(('force', 'N', run_a.piston_effort, run_b.piston_effort))
    return rows


def _median_step(t: NDArray[np.float64]) -> float:
    steps = np.diff(t)
    steps = steps[steps > 0.0]
    return float(np.median(steps)) if steps.size else math.inf


Series = tuple[NDArray[np.float64], NDArray[np.float64]]
"""A signal's (time, value) arrays."""
Statistics = tuple[float, float, float, int]
"""A difference's rms, maximum absolute value, mean and number of samples."""


def _difference(
    name: str, unit: str, a: Series, b: Series, window: tuple[float, float], *, held: bool
) -> SignalDifference:
    """``b - a`` over ``window`` and both series' spans (A's time).

    Two sample-and-hold series (``held``) exactly, time-weighted between all their
    changes; others on a uniform grid.
    """
    (ta, _), (tb, _) = a, b
    if ta.size == 0 or tb.size == 0:
        return SignalDifference(name, unit, None, None, None, None, None, 0)
    start = max(window[0], float(ta[0]), float(tb[0]))
    # a held value holds past its last sample
    end = window[1] if held else min(window[1], float(ta[-1]), float(tb[-1]))
    if not end >= start:
        return SignalDifference(name, unit, None, None, None, None, None, 0)
    rms, max_abs, mean, samples = (_held_statistics if held else _grid_statistics)(
        a, b, start, end
    )
    return SignalDifference(
        signal=name,
        unit=unit,
        rms=rms,
        max_abs=max_abs,
        mean=mean,
        start_s=start,
        end_s=end,
        samples=samples,
    )


def _grid_statistics(a: Series, b: Series, start: float, end: float) -> Statistics:
    """``b - a`` interpolated on a uniform grid over ``[start, end]``."""
    (ta, ya), (tb, yb) = a, b
    step = min(_median_step(ta), _median_step(tb))
    span = end - start
    if not math.isfinite(step) or span <= 0.0:
        n = 1
    else:
        n = int(min(math.floor(span / step), MAX_GRID_POINTS - 1)) + 1
    grid = np.linspace(start, end, n) if n > 1 else np.array([start])
    diff = np.interp(grid, tb, yb) - np.interp(grid, ta, ya)
    rms = float(np.sqrt(np.mean(diff**2)))
    return rms, float(np.max(np.abs(diff))), float(np.mean(diff)), int(grid.size)


def _held_statistics(a: Series, b: Series, start: float, end: float) -> Statistics:
    """``b - a`` of two sample-and-hold series over ``[start, end]``, exact."""
    (ta, ya), (tb, yb) = a, b
    inner = np.concatenate((ta, tb))
    points = np.unique(np.concatenate(([start], inner[(inner > start) & (inner < end)])))

    def hold(t: NDArray[np.float64], y: NDArray[np.float64]) -> NDArray[np.float64]:
        return y[np.searchsorted(t, points, side='right') - 1]

    diff = hold(tb, yb) - hold(ta, ya)
    weights = np.diff(np.concatenate((points, [end])))
    if weights.sum() > 0.0:
        rms = float(np.sqrt(np.sum(weights * diff**2) / weights.sum()))
        mean = float(np.sum(weights * diff) / weights.sum())
    else:
        rms, mean = float(abs(diff[0])), float(diff[0])
    # an interval shorter than SIMULTANEOUS_S is two runs' change at the same instant
    lasting = weights >= SIMULTANEOUS_S
    max_abs = float(np.max(np.abs(diff[lasting]))) if lasting.any() else abs(float(diff[0]))
    return rms, max_abs, mean, int(points.size)


def compare_runs(
    run_a: RunData,
    run_b: RunData,
    *,
    labels: tuple[str, str] = ('A', 'B'),
    offset_s: float | None = None,
    names: tuple[str, str] | None = None,
) -> Comparison:
    """Align B onto A and difference their signals over the overlapping time.

    Args:
        run_a, run_b: The two runs (e.g. a simulation and a rig's recording).
        labels: Their names in the result.
        offset_s: B's time minus A's time for the same event [s]; None aligns
            on the first reference changes.
        names: How errors name the runs (e.g. the bag paths); default ``labels``.

    Raises:
        ComparisonError: See :func:`alignment_offset_s`.
    """
    offset, aligned_on, change_a, change_b = alignment_offset_s(
        run_a, run_b, offset_s=offset_s, names=names or labels
    )
    a0, b0 = run_a.start_time_s(), run_b.start_time_s()
    overlap_start = max(0.0, -offset)
    overlap_end = max(
        overlap_start, min(run_a.end_time_s() - a0, run_b.end_time_s() - b0 - offset)
    )
    differences = [
        _difference(
            name,
            unit,
            (sa.t - a0, sa.y.astype(np.float64)),
            (sb.t - b0 - offset, sb.y.astype(np.float64)),
            (overlap_start, overlap_end),
            held=name == 'setpoint',
        )
        for name, unit, sa, sb in _signals(run_a, run_b)
    ]
    return Comparison(
        labels=labels,
        aligned_on=aligned_on,
        offset_s=offset,
        change_a_s=change_a,
        change_b_s=change_b,
        overlap_start_s=overlap_start,
        overlap_end_s=overlap_end,
        differences=differences,
    )


def _crop(ts: TimeSeries, start: float, end: float) -> TimeSeries:
    """Samples in ``[start, end]``; the value held at ``start`` prepended if one holds there."""
    keep = (ts.t >= start) & (ts.t <= end)
    t, y = ts.t[keep], ts.y[keep]
    before = np.flatnonzero(ts.t < start)
    if before.size and (t.size == 0 or t[0] > start):
        t = np.concatenate(([start], t))
        y = np.concatenate((ts.y[before[-1] : before[-1] + 1], y))
    return TimeSeries(t, y)


def _crop_run(run: RunData, start: float, end: float) -> RunData:
    values = {f.name: getattr(run, f.name) for f in fields(run) if f.name not in RunData.SIGNALS}
    signals = {name: _crop(ts, start, end) for name, ts in run.series().items()}
    return RunData(**signals, **values)


def aligned_runs(
    run_a: RunData, run_b: RunData, comparison: Comparison
) -> tuple[RunData, RunData]:
    """Both runs cut to their overlapping time, so each one's start is the same instant.

    Plots that draw each run from its own start (``plots.plot_compare``)
    then overlay the two aligned; their time axis starts at the overlap.
    Without overlap the runs are returned whole.
    """
    if comparison.overlap_s <= 0.0:
        return run_a, run_b
    a0, b0 = run_a.start_time_s(), run_b.start_time_s()
    start, end, offset = comparison.overlap_start_s, comparison.overlap_end_s, comparison.offset_s
    return (
        _crop_run(run_a, a0 + start, a0 + end),
        _crop_run(run_b, b0 + offset + start, b0 + offset + end),
    )


def metric_differences(
    metrics_a: Mapping[str, Any], metrics_b: Mapping[str, Any], labels: tuple[str, str]
) -> dict[str, dict[str, Any]]:
    """Metric -> ``{label_a: a, label_b: b, 'difference': b - a}`` (None unless both numbers).

    Every key of either run, A's order first; a key one run lacks is None there.
    """
    if labels[0] == labels[1] or 'difference' in labels:
        msg = f"labels: expected two different labels other than 'difference', got {labels}"
        raise ComparisonError(msg)
    table: dict[str, dict[str, Any]] = {}
    for key in list(metrics_a) + [k for k in metrics_b if k not in metrics_a]:
        a, b = metrics_a.get(key), metrics_b.get(key)
        numeric = all(
            isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
            for v in (a, b)
        )
        table[key] = {labels[0]: a, labels[1]: b, 'difference': (b - a) if numeric else None}
    return table
