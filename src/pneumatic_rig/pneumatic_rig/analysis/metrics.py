"""Metrics of one run: the ``metrics.json`` of the product contract (docs/ARCHITECTURE.md).

Definitions (SI units; times relative to the start of the run, the earliest
sample of any signal):

- error ``e = r - y`` at the reported samples: ``y`` = ``encoder/position``
  [m] in position mode, the net force [N] in force mode (``piston/state``
  effort unless the caller passes another measured series); the setpoint
  ``r`` is sample-and-held onto those times (samples before the first
  setpoint are left out).
- constant-reference segments: maximal intervals over which the setpoint
  keeps its value; a segment ends at the next change, the last one at the
  last error sample. ``steady_state_error_m`` (``_n``): over the segments at
  least 2 s long, the mean ``|e|`` over each one's last 1 s; the largest.
- ``max_abs_error_m`` / ``rms_error_m`` (``_n``): over ``t >= start + 1 s``.
- the first step: the first change of the setpoint, from ``r0`` to ``r1``
  (step size ``|r1 - r0|``), after which the new value holds for at least
  :data:`STEP_MIN_HOLD_S` (so the tiny increments of a sine or ramp are not
  steps). With ``z = (y - r0) / (r1 - r0)`` over that step's segment, times
  from the step time:
  ``overshoot_percent = max(0, max z - 1) * 100``; ``peak_time_s`` = time of
  the first maximum of ``z``; ``rise_time_s`` = time from ``z`` first reaching
  0.1 to first reaching 0.9 (crossings linearly interpolated; ``None`` if it
  never reaches 0.9); ``settling_time_s`` = time after which
  ``|y - r1| <= 0.02 |r1 - r0|`` for the rest of the segment (crossing
  interpolated; ``None`` if it is outside the band at the segment's end);
  ``steady_state_error_percent`` = ``|mean e|`` over the last
  ``min(1 s, segment / 2)`` of the segment, in percent of the step size.
- ``valve_a_switches`` / ``_b``: changes of the gate between consecutive
  messages (the state before the first message is unknown, so not counted).
- pressures: min / max of the reported chamber pressures [Pa].
- ``air_consumption_kg``: from the run (the plant knows it; a bag does not).

Keys that do not apply (no step, no data, other mode) are ``None`` (JSON
``null``), never missing; NaN is never written. No rclpy here.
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
    'STEP_MIN_HOLD_S',
    'SteadySegment',
    'Step',
    'compute_metrics',
    'constant_segments',
    'find_first_step',
    'step_metrics',
    'tracking_error',
    'write_metrics',
]

#: metrics.json keys, in the order of the contract (docs/ARCHITECTURE.md, "Metrics").
METRIC_KEYS: tuple[str, ...] = (
    'scenario',
    'sim_time_s',
    'wall_time_s',
    'real_time_factor',
    'steady_state_error_m',
    'steady_state_error_n',
    'max_abs_error_m',
    'max_abs_error_n',
    'rms_error_m',
    'rms_error_n',
    'overshoot_percent',
    'peak_time_s',
    'rise_time_s',
    'settling_time_s',
    'steady_state_error_percent',
    'pressure_a_min_pa',
    'pressure_a_max_pa',
    'pressure_b_min_pa',
    'pressure_b_max_pa',
    'valve_a_switches',
    'valve_b_switches',
    'air_consumption_kg',
)

#: A setpoint change counts as a step if the new value then holds this long [s].
STEP_MIN_HOLD_S = 1.0
#: Segments at least this long enter the steady-state error [s].
STEADY_MIN_SEGMENT_S = 2.0
#: The steady-state error is averaged over the last this-many seconds of a segment [s].
STEADY_WINDOW_S = 1.0
#: Error statistics start this long after the start of the run [s].
ERROR_SKIP_S = 1.0
#: Settling band, fraction of the step size.
SETTLING_BAND = 0.02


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


def _change_tolerance(y: NDArray[np.float64]) -> float:
    """Setpoint changes smaller than this are float noise, not changes."""
    scale = float(np.max(np.abs(y))) if y.size else 0.0
    return 1e-9 * max(scale, 1e-12)


def constant_segments(reference: TimeSeries, end_s: float) -> list[SteadySegment]:
    """Split a sample-and-hold reference into constant-value segments.

    Args:
        reference: Setpoint samples (times [s], values).
        end_s: End of the last segment [s] (e.g. the last error sample).

    Returns:
        Segments in time order; the last one ends at ``end_s``.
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


def find_first_step(
    reference: TimeSeries, end_s: float, *, min_hold_s: float = STEP_MIN_HOLD_S
) -> Step | None:
    """The first setpoint change whose new value holds at least ``min_hold_s`` [s].

    Returns ``None`` for a reference without such a change (constant, sine,
    ramp).
    """
    segs = constant_segments(reference, end_s)
    for prev, seg in pairwise(segs):
        if seg.length_s >= min_hold_s - 1e-9:
            return Step(seg.start_s, prev.value, seg.value, seg.end_s, closed=seg is segs[-1])
    return None


def tracking_error(reference: TimeSeries, measured: TimeSeries) -> TimeSeries:
    """``e = r - y`` at the measured times, the reference sample-and-held onto them.

    Samples before the first reference sample are dropped.
    """
    r = reference.hold(measured.t)
    ok = np.isfinite(r)
    return TimeSeries(measured.t[ok], r[ok] - measured.y.astype(np.float64)[ok])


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


def step_metrics(step: Step, measured: TimeSeries) -> dict[str, float | None]:
    """Overshoot, peak, rise, settling and steady-state error of one step.

    Args:
        step: The step (times [s], levels in m or N).
        measured: Reported response ``y`` (times [s], m or N).

    Returns:
        ``overshoot_percent``, ``peak_time_s``, ``rise_time_s``,
        ``settling_time_s``, ``steady_state_error_percent`` (times from the
        step time); ``None`` where undefined (see the module docstring).
    """
    out: dict[str, float | None] = dict.fromkeys(
        (
            'overshoot_percent',
            'peak_time_s',
            'rise_time_s',
            'settling_time_s',
            'steady_state_error_percent',
        )
    )
    delta = step.r1 - step.r0
    in_seg = (measured.t >= step.time_s) & (
        (measured.t <= step.end_s) if step.closed else (measured.t < step.end_s)
    )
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


def _steady_state_error(segs: list[SteadySegment], error: TimeSeries) -> float | None:
    best: float | None = None
    for seg in segs:
        if seg.length_s < STEADY_MIN_SEGMENT_S - 1e-9:
            continue
        last = seg is segs[-1]
        sel = (error.t >= seg.end_s - STEADY_WINDOW_S) & (
            (error.t <= seg.end_s) if last else (error.t < seg.end_s)
        )
        if np.any(sel):
            value = float(np.mean(np.abs(error.y[sel])))
            best = value if best is None else max(best, value)
    return best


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
            pressures and piston areas.

    Returns:
        A dict with exactly :data:`METRIC_KEYS`, in that order; values are
        ``str``, ``int``, ``float`` or ``None``.
    """
    force = run.mode == 'force'
    if measured is None:
        measured = run.piston_effort if force else run.encoder_position
    start = run.start_time_s()
    sim = run.duration_s() if sim_time_s is None else float(sim_time_s)
    rtf = sim / wall_time_s if wall_time_s is not None and wall_time_s > 0 else None

    m: dict[str, Any] = dict.fromkeys(METRIC_KEYS)
    m['scenario'] = run.scenario
    m['sim_time_s'] = sim
    m['wall_time_s'] = wall_time_s
    m['real_time_factor'] = rtf

    error = tracking_error(run.setpoint, measured)
    suffix = '_n' if force else '_m'
    if len(error):
        end = float(error.t[-1])
        segs = constant_segments(run.setpoint, end)
        m['steady_state_error' + suffix] = _steady_state_error(segs, error)
        late = error.y[error.t >= start + ERROR_SKIP_S]
        if late.size:
            m['max_abs_error' + suffix] = float(np.max(np.abs(late)))
            m['rms_error' + suffix] = float(np.sqrt(np.mean(late * late)))
        step = find_first_step(run.setpoint, end)
        if step is not None:
            m.update(step_metrics(step, measured))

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
