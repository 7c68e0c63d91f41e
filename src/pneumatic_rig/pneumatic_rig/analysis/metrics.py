"""Metrics of one run: the ``metrics.json`` of the product contract.

The definitions, with the papers' figures they follow, are in docs/METRICS.md; in short
(SI units; times relative to the start of the run, the earliest sample of any signal):

- measured ``y``: ``encoder/position`` [m] in position mode; in force mode the net force
  [N] (``piston/state`` effort unless the caller passes another series) averaged over each
  PWM period (:func:`pwm_period`, :func:`period_means`), so the metrics see the force the
  loop makes, not the valves' ripple inside a period. Error ``e = r - y``, the setpoint
  ``r`` sample-and-held onto the times of ``y`` (samples before the first setpoint are
  left out).
- segments: the reference's constant pieces that last at least :data:`SEGMENT_MIN_S`
  (:func:`reference_segments`); each lists start, end, reference, its steady-state error
  (mean ``|e|`` over its last :data:`STEADY_WINDOW_S`, if it lasts at least
  :data:`STEADY_MIN_SEGMENT_S`) and, if it begins with a step (a change from a level held
  at least :data:`STEP_MIN_BEFORE_S`), that step's response (:func:`step_metrics`).
- ``steady_state_error_m`` (``_n``): the largest steady-state error of the segments after
  the first reference change; ``initial_hold_error_m`` (``_n``): that of the hold from the
  start (the first piece of the reference), apart.
- ``max_abs_error_m`` / ``rms_error_m`` (``_n``): over ``t >= start + 1 s``.
- ``overshoot_percent``, ``peak_time_s``, ``rise_time_s`` (10-90 %), ``settling_time_s``
  (2 % band), ``steady_state_error_percent``: of the first step, from its step time.
- ``valve_a_switches`` / ``_b``: gate changes between consecutive messages.
- pressures: min / max of the reported chamber pressures [Pa].
- ``air_consumption_kg``: from the run (the plant knows it; a bag does not).
- ``force_mean_period_s``: the PWM period the force was averaged over (force mode).

Keys that do not apply (no step, no data, other mode) are ``None`` (JSON ``null``), never
missing; NaN is never written. No rclpy here.
"""

from __future__ import annotations

import json
import math
from itertools import pairwise
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from pneumatic_rig.analysis.run_data import RunData, TimeSeries

__all__ = [
    'METRIC_KEYS',
    'SEGMENT_KEYS',
    'STEP_KEYS',
    'STEP_MIN_HOLD_S',
    'PwmPeriod',
    'SteadySegment',
    'Step',
    'compute_metrics',
    'constant_segments',
    'find_first_step',
    'measured_series',
    'period_means',
    'pwm_period',
    'reference_segments',
    'step_metrics',
    'tracking_error',
    'write_metrics',
]

#: the response keys of one step (of the first step at the top level, of each in ``segments``)
STEP_KEYS: tuple[str, ...] = (
    'overshoot_percent',
    'peak_time_s',
    'rise_time_s',
    'settling_time_s',
    'steady_state_error_percent',
)

#: metrics.json keys, in the order of the contract (docs/ARCHITECTURE.md, "Metrics").
METRIC_KEYS: tuple[str, ...] = (
    'scenario',
    'sim_time_s',
    'wall_time_s',
    'real_time_factor',
    'steady_state_error_m',
    'steady_state_error_n',
    'initial_hold_error_m',
    'initial_hold_error_n',
    'max_abs_error_m',
    'max_abs_error_n',
    'rms_error_m',
    'rms_error_n',
    *STEP_KEYS,
    'pressure_a_min_pa',
    'pressure_a_max_pa',
    'pressure_b_min_pa',
    'pressure_b_max_pa',
    'valve_a_switches',
    'valve_b_switches',
    'air_consumption_kg',
    'force_mean_period_s',
    'segments',
)

#: the keys of each entry of ``segments``, in order
SEGMENT_KEYS: tuple[str, ...] = (
    'start_s',
    'end_s',
    'reference',
    'unit',
    'step',
    'steady_state_error',
    *STEP_KEYS,
)

#: A setpoint change counts as a step if the new value then holds this long [s]; the
#: constant pieces this long are the listed segments.
STEP_MIN_HOLD_S = 1.0
SEGMENT_MIN_S = STEP_MIN_HOLD_S
#: ... and the value before it held at least this long [s] (not the increments of a sine or
#: ramp, whose last one into a final hold is no step).
STEP_MIN_BEFORE_S = 0.1
#: Segments at least this long have a steady-state error [s].
STEADY_MIN_SEGMENT_S = 2.0
#: The steady-state error is averaged over the last this-many seconds of a segment [s].
STEADY_WINDOW_S = 1.0
#: Error statistics start this long after the start of the run [s].
ERROR_SKIP_S = 1.0
#: Settling band, fraction of the step size.
SETTLING_BAND = 0.02
#: A PWM period is inferred from at least this many rising gate edges.
PWM_MIN_EDGES = 3


class SteadySegment:
    """A constant-reference interval ``[start_s, end_s)`` at ``value``."""

    __slots__ = ('end_s', 'start_s', 'value')

    def __init__(self, start_s: float, end_s: float, value: float) -> None:
        """Interval [s] and reference value (m or N)."""
        self.start_s = start_s
        self.end_s = end_s
        self.value = value

    @property
    def length_s(self) -> float:
        """``end_s - start_s`` [s]."""
        return self.end_s - self.start_s

    def __repr__(self) -> str:
        """Debug form."""
        return f'SteadySegment({self.start_s!r}, {self.end_s!r}, {self.value!r})'


class Step:
    """A step of the reference at ``time_s`` from ``r0`` to ``r1``; its segment ends at ``end_s``.

    ``closed``: the segment includes ``end_s`` (it is the last one, ending at
    the last sample); otherwise ``end_s`` is the next change and excluded.
    """

    __slots__ = ('closed', 'end_s', 'r0', 'r1', 'time_s')

    def __init__(
        self, time_s: float, r0: float, r1: float, end_s: float, *, closed: bool = True
    ) -> None:
        """Step time [s], levels before / after, end of the constant segment [s]."""
        self.time_s = time_s
        self.r0 = r0
        self.r1 = r1
        self.end_s = end_s
        self.closed = closed

    def __repr__(self) -> str:
        """Debug form."""
        return (
            f'Step({self.time_s!r}, {self.r0!r}, {self.r1!r}, {self.end_s!r}, '
            f'closed={self.closed!r})'
        )


class PwmPeriod:
    """PWM periods ``[anchor_s + k period_s, anchor_s + (k + 1) period_s)`` for integer ``k``."""

    __slots__ = ('anchor_s', 'period_s')

    def __init__(self, period_s: float, anchor_s: float) -> None:
        """Period [s] and the start of one period [s]."""
        self.period_s = period_s
        self.anchor_s = anchor_s

    def __repr__(self) -> str:
        """Debug form."""
        return f'PwmPeriod({self.period_s!r}, {self.anchor_s!r})'


def _change_tolerance(y: NDArray[np.float64]) -> float:
    """Setpoint changes smaller than this are float noise, not changes."""
    scale = float(np.max(np.abs(y))) if y.size else 0.0
    return 1e-9 * max(scale, 1e-12)


def constant_segments(reference: TimeSeries, end_s: float) -> list[SteadySegment]:
    """Split a sample-and-hold reference into constant-value pieces (however short).

    Args:
        reference: Setpoint samples (times [s], values).
        end_s: End of the last piece [s] (e.g. the last error sample).

    Returns:
        Pieces in time order; the last one ends at ``end_s``.
    """
    t, y = reference.t, reference.y.astype(np.float64)
    if t.size == 0:
        return []
    tol = _change_tolerance(y)
    change = np.flatnonzero(np.abs(np.diff(y)) > tol) + 1
    starts = np.concatenate(([0], change))
    segs = []
    for k, i in enumerate(starts):
        seg_end = float(t[starts[k + 1]]) if k + 1 < starts.size else end_s
        segs.append(SteadySegment(float(t[i]), max(seg_end, float(t[i])), float(y[i])))
    return segs


def _is_step(before: SteadySegment, seg: SteadySegment, min_hold_s: float) -> bool:
    """Whether the change from ``before`` into ``seg`` is a step (both held long enough)."""
    return seg.length_s >= min_hold_s - 1e-9 and before.length_s >= STEP_MIN_BEFORE_S - 1e-9


def find_first_step(
    reference: TimeSeries, end_s: float, *, min_hold_s: float = STEP_MIN_HOLD_S
) -> Step | None:
    """The first step of the reference (docs/METRICS.md, "Steps").

    A change whose new value holds at least ``min_hold_s`` [s] after a value held at least
    :data:`STEP_MIN_BEFORE_S`. ``None`` for a reference without one (constant, sine, ramp).
    """
    segs = constant_segments(reference, end_s)
    for prev, seg in pairwise(segs):
        if _is_step(prev, seg, min_hold_s):
            return Step(seg.start_s, prev.value, seg.value, seg.end_s, closed=seg is segs[-1])
    return None


def tracking_error(reference: TimeSeries, measured: TimeSeries) -> TimeSeries:
    """``e = r - y`` at the measured times, the reference sample-and-held onto them.

    Samples before the first reference sample are dropped.
    """
    r = reference.hold(measured.t)
    ok = np.isfinite(r)
    return TimeSeries(measured.t[ok], r[ok] - measured.y.astype(np.float64)[ok])


def pwm_period(*gates: TimeSeries) -> PwmPeriod | None:
    """The PWM period of the valve gates, from their rising edges; ``None`` if too few.

    The PWM switches a gate on at period starts only, so the rising edges of a modulated
    gate lie on ``anchor + k T``. Of the gate with the most rising edges (at least
    :data:`PWM_MIN_EDGES`): ``T`` from the shortest edge intervals, then ``anchor`` and ``T``
    fitted (least squares) to every edge and its period index, so a long run does not drift.
    """
    best: NDArray[np.float64] | None = None
    for gate in gates:
        y = gate.y.astype(np.bool_)
        rising = gate.t[1:][y[1:] & ~y[:-1]]
        if rising.size >= PWM_MIN_EDGES and (best is None or rising.size > best.size):
            best = rising
    if best is None:
        return None
    gaps = np.diff(best)
    gaps = gaps[gaps > 0]
    if gaps.size == 0:
        return None
    rough = float(np.median(gaps[gaps <= 1.5 * gaps.min()]))
    index = np.round((best - best[0]) / rough)
    if index[-1] <= 0:
        return None
    period, anchor = np.polyfit(index, best, 1)
    return PwmPeriod(float(period), float(anchor))


def period_means(series: TimeSeries, periods: PwmPeriod) -> TimeSeries:
    """The mean of ``series`` over each whole PWM period, at the period's middle [s].

    A sample at ``t`` belongs to the period ``[s_k, s_k + T)`` that holds it. The first and
    the last period the series touches are left out (either may be cut by its start or
    end), and so are periods without samples.
    """
    if len(series) == 0:
        return TimeSeries.empty()
    period, anchor = periods.period_s, periods.anchor_s
    k = np.floor((series.t - anchor) / period + 1e-6).astype(np.int64)
    k0 = int(k[0])
    slot = k - k0
    sums = np.bincount(slot, weights=series.y.astype(np.float64))
    counts = np.bincount(slot)
    keep = counts > 0
    keep[0] = keep[-1] = False  # partial periods at the ends
    idx = np.flatnonzero(keep)
    return TimeSeries(anchor + (idx + k0 + 0.5) * period, sums[idx] / counts[idx])


def measured_series(
    run: RunData, measured: TimeSeries | None = None
) -> tuple[TimeSeries, PwmPeriod | None]:
    """The series the metrics take the error against, and the PWM periods averaged over.

    Position mode: ``measured`` (default ``encoder_position``) as it is, ``None``. Force
    mode: ``measured`` (default ``piston_effort``) averaged over each PWM period of the
    run's gates (:func:`pwm_period`, :func:`period_means`); as it is if the gates show no
    period.
    """
    if run.mode != 'force':
        return (run.encoder_position if measured is None else measured), None
    force = run.piston_effort if measured is None else measured
    periods = pwm_period(run.gate_a, run.gate_b)
    if periods is None:
        return force, None
    return period_means(force, periods), periods


def _first_crossing(t: NDArray[np.float64], z: NDArray[np.float64], level: float) -> float | None:
    """First time ``z`` reaches ``level`` (rising), linearly interpolated."""
    idx = np.flatnonzero(z >= level)
    if idx.size == 0:
        return None
    i = int(idx[0])
    if i == 0:
        return float(t[0])
    z0, z1 = z[i - 1], z[i]
    frac = (level - z0) / (z1 - z0) if z1 != z0 else 1.0
    return float(t[i - 1] + frac * (t[i] - t[i - 1]))


def _in_segment(
    t: NDArray[np.float64], start_s: float, end_s: float, *, closed: bool
) -> NDArray[np.bool_]:
    """``start_s <= t < end_s`` (``<= end_s`` if ``closed``)."""
    return (t >= start_s) & ((t <= end_s) if closed else (t < end_s))


def step_metrics(step: Step, measured: TimeSeries) -> dict[str, float | None]:
    """Overshoot, peak, rise, settling and steady-state error of one step.

    Args:
        step: The step (times [s], levels in m or N).
        measured: Reported response ``y`` (times [s], m or N).

    Returns:
        :data:`STEP_KEYS`: ``overshoot_percent``, ``peak_time_s``, ``rise_time_s``,
        ``settling_time_s``, ``steady_state_error_percent`` (times [s] from the step time);
        ``None`` where undefined (docs/METRICS.md).
    """
    out: dict[str, float | None] = dict.fromkeys(STEP_KEYS)
    delta = step.r1 - step.r0
    in_seg = _in_segment(measured.t, step.time_s, step.end_s, closed=step.closed)
    t = measured.t[in_seg] - step.time_s
    y = measured.y.astype(np.float64)[in_seg]
    if t.size < 2 or delta == 0.0:
        return out
    z = (y - step.r0) / delta
    peak = int(np.argmax(z))
    out['overshoot_percent'] = max(0.0, float(z[peak]) - 1.0) * 100.0
    out['peak_time_s'] = float(t[peak])

    t10 = _first_crossing(t, z, 0.1)
    if t10 is not None:
        after = t >= t10
        t90 = _first_crossing(t[after], z[after], 0.9) if np.any(after) else None
        if t90 is not None:
            out['rise_time_s'] = t90 - t10

    dev = np.abs(z - 1.0)
    outside = np.flatnonzero(dev > SETTLING_BAND)
    if outside.size == 0:
        out['settling_time_s'] = 0.0
    elif outside[-1] < t.size - 1:
        j = int(outside[-1])
        d0, d1 = dev[j], dev[j + 1]
        frac = (d0 - SETTLING_BAND) / (d0 - d1) if d0 != d1 else 1.0
        out['settling_time_s'] = float(t[j] + frac * (t[j + 1] - t[j]))

    seg_len = step.end_s - step.time_s
    window = min(STEADY_WINDOW_S, seg_len / 2.0)
    last = t >= seg_len - window
    if np.any(last):
        final_error = float(np.mean(step.r1 - y[last]))
        out['steady_state_error_percent'] = abs(final_error) / abs(delta) * 100.0
    return out


def _segment_error(seg: SteadySegment, error: TimeSeries, *, closed: bool) -> float | None:
    """Mean ``|e|`` over the last :data:`STEADY_WINDOW_S` of a long enough segment."""
    if seg.length_s < STEADY_MIN_SEGMENT_S - 1e-9:
        return None
    sel = _in_segment(error.t, seg.end_s - STEADY_WINDOW_S, seg.end_s, closed=closed)
    return float(np.mean(np.abs(error.y[sel]))) if np.any(sel) else None


def reference_segments(
    reference: TimeSeries,
    measured: TimeSeries,
    *,
    start_s: float = 0.0,
    unit: str = 'm',
) -> list[dict[str, Any]]:
    """The ``segments`` of metrics.json: one entry (:data:`SEGMENT_KEYS`) per listed segment.

    Args:
        reference: The setpoint (times [s], m or N).
        measured: The series the error is taken against (:func:`measured_series`).
        start_s: The start of the run [s]; ``start_s`` / ``end_s`` are given from it.
        unit: ``'m'`` or ``'N'``, the unit of ``reference``, ``step`` and
            ``steady_state_error``.

    Returns:
        The reference's constant pieces of at least :data:`SEGMENT_MIN_S`, in time order, the
        first piece (the hold from the start) always; ``step`` (r1 - r0) and the step keys
        are ``None`` where the segment does not begin with a step.
    """
    error = tracking_error(reference, measured)
    if not len(error):
        return []
    pieces = constant_segments(reference, float(error.t[-1]))
    out = []
    for k, seg in enumerate(pieces):
        if k and seg.length_s < SEGMENT_MIN_S - 1e-9:
            continue
        closed = k == len(pieces) - 1
        entry: dict[str, Any] = dict.fromkeys(SEGMENT_KEYS)
        entry.update(
            start_s=seg.start_s - start_s,
            end_s=seg.end_s - start_s,
            reference=seg.value,
            unit=unit,
            steady_state_error=_segment_error(seg, error, closed=closed),
        )
        before = pieces[k - 1] if k else None
        if before is not None and _is_step(before, seg, STEP_MIN_HOLD_S):
            entry['step'] = seg.value - before.value
            step = Step(seg.start_s, before.value, seg.value, seg.end_s, closed=closed)
            entry.update(step_metrics(step, measured))
        out.append(entry)
    return out


def _count_switches(gate: TimeSeries) -> int | None:
    if len(gate) == 0:
        return None
    y = gate.y.astype(np.bool_)
    return int(np.count_nonzero(y[1:] != y[:-1]))


def _minmax(ts: TimeSeries) -> tuple[float | None, float | None]:
    y = ts.y.astype(np.float64)
    y = y[np.isfinite(y)]
    if y.size == 0:
        return None, None
    return float(np.min(y)), float(np.max(y))


def _clean(value: Any) -> Any:
    """numpy scalars → Python numbers, NaN / inf → None, recursively in lists and dicts."""
    if value is None or isinstance(value, (str, bool, np.bool_)):
        return bool(value) if isinstance(value, np.bool_) else value
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return float(value) if math.isfinite(value) else None
    if isinstance(value, dict):
        return {str(k): _clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple, np.ndarray)):
        return [_clean(v) for v in value]
    return value


def _largest(values: list[float | None]) -> float | None:
    known = [v for v in values if v is not None]
    return max(known) if known else None


def compute_metrics(
    run: RunData,
    *,
    wall_time_s: float | None = None,
    sim_time_s: float | None = None,
    measured: TimeSeries | None = None,
) -> dict[str, Any]:
    """Compute the ``metrics.json`` object of ``run``.

    Args:
        run: The run (SI units, times [s]).
        wall_time_s: Wall-clock time the run took [s], if known.
        sim_time_s: Simulated duration [s] if the caller knows it exactly
            (e.g. the scenario duration); default: last minus first sample
            time of the run.
        measured: The reported quantity the error is taken against (times
            [s], m or N); default: ``encoder_position`` in position mode,
            ``piston_effort`` in force mode. A real rig's force-mode bag has no
            ``piston/state``: pass the force computed from the chamber
            pressures and piston areas. In force mode it is averaged over each
            PWM period (:func:`measured_series`).

    Returns:
        A dict with exactly :data:`METRIC_KEYS`, in that order; values are
        ``str``, ``int``, ``float``, ``None`` or (``segments``) a list of dicts.
    """
    force = run.mode == 'force'
    measured, periods = measured_series(run, measured)
    start = run.start_time_s()
    sim = run.duration_s() if sim_time_s is None else float(sim_time_s)
    rtf = sim / wall_time_s if wall_time_s is not None and wall_time_s > 0 else None

    m: dict[str, Any] = dict.fromkeys(METRIC_KEYS)
    m['scenario'] = run.scenario
    m['sim_time_s'] = sim
    m['wall_time_s'] = wall_time_s
    m['real_time_factor'] = rtf
    m['force_mean_period_s'] = periods.period_s if periods is not None else None

    if run.mode == 'open_loop':  # the setpoint is the command u: nothing to track
        m['segments'] = []
        return _finish(m, run)
    suffix = '_n' if force else '_m'
    segments = reference_segments(
        run.setpoint, measured, start_s=start, unit='N' if force else 'm'
    )
    m['segments'] = segments
    if segments:
        m['initial_hold_error' + suffix] = segments[0]['steady_state_error']
        m['steady_state_error' + suffix] = _largest(
            [seg['steady_state_error'] for seg in segments[1:]]
        )
        first_step = next((seg for seg in segments if seg['step'] is not None), None)
        if first_step is not None:
            m.update({key: first_step[key] for key in STEP_KEYS})
    error = tracking_error(run.setpoint, measured)
    late = error.y[error.t >= start + ERROR_SKIP_S]
    if late.size:
        m['max_abs_error' + suffix] = float(np.max(np.abs(late)))
        m['rms_error' + suffix] = float(np.sqrt(np.mean(late * late)))
    return _finish(m, run)


def _finish(m: dict[str, Any], run: RunData) -> dict[str, Any]:
    """Add the figures of every mode (pressures, valve switches, air) to ``m``, cleaned."""
    m['pressure_a_min_pa'], m['pressure_a_max_pa'] = _minmax(run.pressure_a)
    m['pressure_b_min_pa'], m['pressure_b_max_pa'] = _minmax(run.pressure_b)
    m['valve_a_switches'] = _count_switches(run.gate_a)
    m['valve_b_switches'] = _count_switches(run.gate_b)
    m['air_consumption_kg'] = run.air_consumption_kg
    return {k: _clean(m[k]) for k in METRIC_KEYS}


def write_metrics(path: Path, metrics: dict[str, Any]) -> None:
    """Write ``metrics`` as JSON (indent 2, trailing newline) to ``path``.

    NaN and infinities become ``null``; numpy scalars become Python numbers.
    Missing contract keys are added as ``null``; the contract keys come first.
    """
    ordered = {k: _clean(metrics.get(k)) for k in METRIC_KEYS}
    ordered.update({k: _clean(v) for k, v in metrics.items() if k not in ordered})
    text = json.dumps(ordered, indent=2, allow_nan=False)
    Path(path).write_text(text + '\n', encoding='utf8')
