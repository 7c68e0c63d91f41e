"""Replay a recording through the plant and identify rig parameters from it (least squares).

docs/CALIBRATION.md is the guide. A recording (:class:`~pneumatic_rig.analysis.run_data.RunData`
from a bag of ``simulate``, of the node graph or of a real rig with the topics of
docs/ARCHITECTURE.md) gives:

* the gate edges (``valve_a/gate``, ``valve_b/gate``): the plant is driven open-loop with
  them (:mod:`pneumatic_rig_model.replay`);
* the start state: the position from the readings of the first :data:`REST_WINDOW_S` (the
  piston at rest), the chamber pressures from their first readings;
* the readings (``encoder/position``, ``chamber_a/pressure``, ``chamber_b/pressure``) the
  replay is compared with. ``piston/state`` (ground truth only a simulation has) is not used.

**Residuals**: for each channel, (replayed - recorded) / sigma, sigma the rig file's sensor
noise standard deviation (:func:`channel_sigmas`); so position and pressures weigh as their
sensors are trusted.

**Fit** (:func:`identify`): ``scipy.optimize.least_squares`` (trust-region reflective, with
bounds) over the listed plant parameters, each as ``value = initial + scale * x``. The
Jacobian is a forward difference whose candidates (one per parameter) are replayed in ONE
batched kernel call (:meth:`pneumatic_rig_model.replay.Replay.readings`).

**Uncertainty**: the covariance of the fitted values is the Gauss-Newton one,
``(J^T J)^-1 * residual variance``, made robust to residuals that are correlated in time (the
sensors' low-pass filters colour the noise, and model error is slow): the residual variance
term is the Newey-West (Bartlett-weighted) sum of the residual-times-Jacobian products over
the lags where the residuals are still correlated (:func:`covariance`). Without that, the
standard deviations of filtered 1 kHz readings would come out 2-3x too small. Correlations
follow from the covariance. A value is flagged ``determined: false`` when the Jacobian is
rank-deficient in its direction, when its standard deviation exceeds
:data:`UNDETERMINED_RELATIVE_STD` of its value, or when it ends on a bound.
"""

from __future__ import annotations

import math
import re
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from pneumatic_rig_model.errors import ConfigError
from pneumatic_rig_model.parameter_reader import close_match
from pneumatic_rig_model.plant_parameters import PHYSICS_GROUPS, PlantParameters
from pneumatic_rig_model.replay import (
    CHANNELS,
    ENCODER_OFFSET_PITCHES,
    GateSchedule,
    InitialState,
    Replay,
)
from pneumatic_rig_model.sensors import SensorParameters

from pneumatic_rig.analysis.bag import BagError
from pneumatic_rig.analysis.run_data import RunData, TimeSeries

__all__ = [
    'FIT_PREFIXES',
    'GATE_SOON_S',
    'MAX_GATE_START_S',
    'REST_BAND_SIGMAS',
    'REST_CHECK_S',
    'REST_WINDOW_S',
    'UNDETERMINED_RELATIVE_STD',
    'FitKey',
    'Identification',
    'Recording',
    'ReplayResult',
    'channel_sigmas',
    'covariance',
    'fit_keys',
    'identify',
    'recording_from_run',
    'replay_for',
    'replay_recording',
]

#: The position is the mean of the readings of the first 20 ms: the piston is taken to be at
#: rest there (a calibration run starts at rest; 20 ms averages the first readings' noise
#: while a piston breaking away at the very start moves < 0.1 mm in it at 4 cm/s).
REST_WINDOW_S = 0.02
#: A gate whose first message comes later than this after the first reading leaves the valve
#: state unknown for too long to replay (the driver publishes both gates at its first command
#: and to a recorder that joins, which hears them within ~0.1 s: the replay starts once both
#: are known, the readings before left out) ...
MAX_GATE_START_S = 1.0
#: ... unless the rig was at rest when they came: in the last REST_CHECK_S [s] before, no
#: position or chamber reading drifts by more than REST_BAND_SIGMAS standard errors
#: (:func:`_not_at_rest_before`; 5: white noise fails it in 1 of ~2 million per channel; a
#: piston moving 0.1 mm/s or a chamber settling 1 kPa/s fails it at LASHIP's noise, 1 kHz)
REST_CHECK_S = 0.5
REST_BAND_SIGMAS = 5.0
#: Gates heard within this of the first reading are taken as known from it [s] (the valve
#: driver's first command follows the first reading by a controller sample, 1 ms).
GATE_SOON_S = 0.05
#: A fitted value whose standard deviation exceeds 10 % of it is reported as not determined:
#: a calibration that moves a value by tens of percent must be able to tell it to 10 %.
UNDETERMINED_RELATIVE_STD = 0.10
#: Singular values of the scaled Jacobian below this fraction of the largest: a direction of
#: parameter space the recording does not show (rank deficiency).
RANK_TOLERANCE = 1e-7
#: Forward-difference step of the Jacobian, as a fraction of each parameter's scale: small
#: enough for the 5-10 % changes a fit makes, large against the kernel's round-off (1e-16)
#: and its in-step event location (breakaway, stops), which keeps the residuals smooth.
FD_STEP = 1e-2
#: Smallest noise standard deviations the residuals are scaled by (a noise-free sensor in the
#: rig file must not divide by zero): 1 um, 10 Pa (below any real transducer's).
MIN_SIGMA = {'position': 1e-6, 'pressure_a': 10.0, 'pressure_b': 10.0}
#: The plant parameters a fit may change (flat keys of the plant_simulator section): the
#: physics, not the sensors, rates, seed, start state or integration step.
FIT_PREFIXES = (
    *PHYSICS_GROUPS,
    'pneumatics.laminar_ratio',
    'supply_pressure_pa',
    'ambient_pressure_pa',
)
_INDEX = re.compile(r'^(?P<key>[^\[\]]+)\[(?P<index>\d+)\]$')
_TOPICS = {
    'position': 'encoder/position',
    'pressure_a': 'chamber_a/pressure',
    'pressure_b': 'chamber_b/pressure',
}
_UNITS = {'position': 'm', 'pressure_a': 'Pa', 'pressure_b': 'Pa'}


# --------------------------------------------------------------------------- recording


@dataclass
class Recording:
    """What a replay needs from a run: reading times and values, gates, the start state.

    Times are plant time [s] from the replay's start (``start_s`` on the run's clock): the first
    position reading, or the instant both gates are known when they came later.
    ``readings[c]`` / ``indices[c]``: channel ``c``'s recorded values and their positions in
    ``sample_time_s``; a channel the run lacks is absent.
    """

    name: str
    start_s: float
    sample_time_s: NDArray[np.float64]
    readings: dict[str, NDArray[np.float64]]
    indices: dict[str, NDArray[np.int64]]
    schedule: GateSchedule
    initial: InitialState
    sample_rate_hz: float

    @property
    def duration_s(self) -> float:
        return float(self.sample_time_s[-1]) if len(self.sample_time_s) else 0.0


def _bag_error(name: str, topic: str, message: str) -> BagError:
    return BagError(f'{name}: topic {topic}: {message}')


def recording_from_run(
    run: RunData,
    *,
    name: str,
    plant: Mapping[str, Any],
    source: str,
) -> Recording:
    """The replay's view of ``run``; ``plant`` the rig's flat plant_simulator parameters.

    Raises :class:`BagError` naming the topic for missing or too sparse readings or gates.
    """
    position = run.encoder_position
    if len(position) < 2:
        raise _bag_error(
            name, _TOPICS['position'], f'{len(position)} readings; a replay needs the position'
        )
    t0 = float(position.t[0])
    t1 = float(position.t[-1])
    for valve, ts in (('a', run.gate_a), ('b', run.gate_b)):
        if len(ts) == 0:
            raise _bag_error(
                name,
                f'valve_{valve}/gate',
                'no messages: a replay drives the plant with the recorded gates',
            )
    # a recorder that joined a running rig hears the gates ~0.1 s after the readings: the
    # replay then starts once both valve states are known (a run recorded from its start has
    # them with the first command, within GATE_SOON_S)
    both_known = max(float(run.gate_a.t[0]), float(run.gate_b.t[0]))
    if both_known - t0 > MAX_GATE_START_S:
        # long before both states are known: a rig holding for its start (a recorder started
        # before `pneumatic-rig run`, whose plant publishes its held state until the start and
        # whose driver its first gates at the first command) replays from then, at rest; one
        # still moving then did so under valve states the bag does not hold
        moving = _not_at_rest_before(run, both_known, channel_sigmas(plant, source=source))
        if moving:
            valve = 'a' if run.gate_a.t[0] >= run.gate_b.t[0] else 'b'
            raise _bag_error(
                name,
                f'valve_{valve}/gate',
                f'too sparse: first message {both_known - t0:.3f} s after the first reading, '
                f'and {moving} not at rest when it came (more than {MAX_GATE_START_S} s with '
                'valve states unknown: a replay needs both from its start, or the rig at rest '
                'when they come)',
            )
    if both_known - t0 > GATE_SOON_S:
        t0 = both_known
    series = {'position': position, 'pressure_a': run.pressure_a, 'pressure_b': run.pressure_b}
    kept = {}
    for channel, ts in series.items():
        inside = (ts.t >= t0) & (ts.t <= t1) & np.isfinite(ts.y)
        if np.count_nonzero(inside) >= 2:
            kept[channel] = TimeSeries(ts.t[inside], ts.y[inside])
    if 'position' not in kept:
        raise _bag_error(name, _TOPICS['position'], 'fewer than 2 readings after both gates')
    times = np.unique(np.concatenate([ts.t for ts in kept.values()]))
    sample_time = times - t0
    indices = {c: np.searchsorted(times, ts.t).astype(np.int64) for c, ts in kept.items()}
    readings = {c: np.asarray(ts.y, dtype=np.float64) for c, ts in kept.items()}
    sensors = SensorParameters.from_parameters(plant, source=source)
    if sensors.position_kind == 'encoder':
        readings['position'] = readings['position'] + ENCODER_OFFSET_PITCHES * (
            sensors.encoder_pitch_m
        )
    window = kept['position'].t <= kept['position'].t[0] + REST_WINDOW_S  # its first readings
    initial_position = _start_value(
        sample_time[indices['position'][window]], readings['position'][window]
    )

    rig = PlantParameters.from_parameters(plant, source=source)
    _check_within_stroke(name, kept['position'].y, rig.cylinder.stroke_m, plant, source)

    def first_pressure(channel: str, rig_start_pa: float) -> float:
        if channel in readings:
            return float(readings[channel][0])
        return rig_start_pa  # no such sensor: the rig's start value (given, or equilibrium)

    initial = InitialState(
        position_m=initial_position,
        pressure_a_pa=first_pressure('pressure_a', rig.initial_pressure_a_pa),
        pressure_b_pa=first_pressure('pressure_b', rig.initial_pressure_b_pa),
    )
    schedule = GateSchedule.from_edges(
        run.gate_a.t, run.gate_a.y, run.gate_b.t, run.gate_b.y, start_s=t0, end_s=t1
    )
    rate = 1.0 / float(np.median(np.diff(kept['position'].t)))
    return Recording(
        name=name,
        start_s=t0,
        sample_time_s=np.ascontiguousarray(sample_time),
        readings=readings,
        indices=indices,
        schedule=schedule,
        initial=initial,
        sample_rate_hz=rate,
    )


def _not_at_rest_before(run: RunData, until_s: float, sigmas: Mapping[str, float]) -> str:
    """The channels (``'the position'``, ``'chamber a'``...) not at rest in the last
    :data:`REST_CHECK_S` before ``until_s`` [s]: their readings drift (least-squares slope x
    that time) by more than :data:`REST_BAND_SIGMAS` standard errors of that drift for white
    noise of the channel's standard deviation (``sigmas``, :func:`channel_sigmas`),
    ``sigma sqrt(12 / N)`` for N readings, whatever the sensor's rate; ``''`` if all rest."""
    labels = {'position': 'the position', 'pressure_a': 'chamber a', 'pressure_b': 'chamber b'}
    series = {
        'position': run.encoder_position,
        'pressure_a': run.pressure_a,
        'pressure_b': run.pressure_b,
    }
    moving = []
    for channel, ts in series.items():
        tail = (ts.t > until_s - REST_CHECK_S) & (ts.t <= until_s) & np.isfinite(ts.y)
        if np.count_nonzero(tail) < 3:
            continue
        t, y = ts.t[tail], ts.y[tail]
        slope = float(np.polyfit(t - t.mean(), y, 1)[0])
        limit = REST_BAND_SIGMAS * sigmas[channel] * math.sqrt(12.0 / len(y))
        if abs(slope) * REST_CHECK_S > limit:
            moving.append(labels[channel])
    return ' and '.join(moving)


def _check_within_stroke(
    name: str, position_m: np.ndarray, stroke_m: float, plant: Mapping[str, Any], source: str
) -> None:
    """Refuse a recording whose positions [m] leave the rig's stroke by more than the sensor
    could (5 noise std, at least 2 % of the stroke; the 0.1 and 99.9 percentiles of the
    readings): a recording of another cylinder, or the wrong rig."""
    # 2 % of the stroke beyond it: an analog transducer's filter overshoots a stop hit at speed
    # (~1 mm at 1 m/s through 20 Hz), and a glitch or two must not refuse the bag
    margin = max(5.0 * channel_sigmas(plant, source=source)['position'], 0.02 * stroke_m)
    low, high = (float(v) for v in np.percentile(position_m, [0.1, 99.9]))
    if low < -margin or high > stroke_m + margin:
        raise _bag_error(
            name,
            _TOPICS['position'],
            f'reaches {low:.4g} to {high:.4g} m, outside the stroke of {source} (0 to '
            f'{stroke_m:g} m, cylinder.stroke_m): a recording of another cylinder, or another '
            'rig file',
        )


def _start_value(t: np.ndarray, y: np.ndarray) -> float:
    """The value at t = 0 of a straight line through ``(t, y)`` (least squares): the mean of
    the first readings' noise, unbiased by a piston that starts to creep."""
    if len(t) < 3 or np.ptp(t) == 0.0:
        return float(y[0])
    slope, intercept = np.polyfit(t, y, 1)
    return float(intercept)


def channel_sigmas(plant: Mapping[str, Any], *, source: str) -> dict[str, float]:
    """Each channel's noise standard deviation from the rig file [m, Pa, Pa].

    An encoder's is its quantisation's, pitch / sqrt(12).
    """
    s = SensorParameters.from_parameters(plant, source=source)
    position = (
        s.encoder_pitch_m / math.sqrt(12.0)
        if s.position_kind == 'encoder'
        else s.position_noise_std_m
    )
    values = {
        'position': position,
        'pressure_a': s.pressure_noise_std_pa,
        'pressure_b': s.pressure_noise_std_pa,
    }
    return {c: max(v, MIN_SIGMA[c]) for c, v in values.items()}


def replay_for(recording: Recording, plant: Mapping[str, Any], source: str) -> Replay:
    """The replay of ``recording`` ready for candidates, with the sensors of ``plant`` (flat
    plant_simulator parameters; ``source`` names them in errors)."""
    return Replay(
        recording.schedule,
        recording.sample_time_s,
        recording.initial,
        SensorParameters.from_parameters(plant, source=source),
        sample_rate_hz=recording.sample_rate_hz,
    )


def errors_of(recording: Recording, predicted: NDArray[np.float64]) -> dict[str, np.ndarray]:
    """Replayed minus recorded, per channel the recording has, at its reading times."""
    return {
        c: predicted[recording.indices[c], CHANNELS.index(c)] - recording.readings[c]
        for c in recording.readings
    }


@dataclass
class ReplayResult:
    """A replay's predicted readings ``(n, 3)`` and its comparison with the recording."""

    recording: Recording
    predicted: NDArray[np.float64]
    summary: dict[str, Any]


def _rms(values: np.ndarray | None) -> float | None:
    return None if values is None else float(np.sqrt(np.mean(values * values)))


def _max_abs(values: np.ndarray | None) -> float | None:
    return None if values is None else float(np.max(np.abs(values)))


def replay_summary(
    recording: Recording, predicted: NDArray[np.float64], sigmas: Mapping[str, float]
) -> dict[str, Any]:
    """What ``replay.json`` holds (errors are replayed minus recorded; null: no readings)."""
    err = errors_of(recording, predicted)
    return {
        'bag': recording.name,
        'duration_s': recording.duration_s,
        'samples': len(recording.sample_time_s),
        'gate_edges': recording.schedule.edges,
        'rms_position_error_m': _rms(err.get('position')),
        'max_position_error_m': _max_abs(err.get('position')),
        'rms_pressure_a_error_pa': _rms(err.get('pressure_a')),
        'max_pressure_a_error_pa': _max_abs(err.get('pressure_a')),
        'rms_pressure_b_error_pa': _rms(err.get('pressure_b')),
        'max_pressure_b_error_pa': _max_abs(err.get('pressure_b')),
        'position_noise_std_m': sigmas['position'],
        'pressure_noise_std_pa': sigmas['pressure_a'],
        'initial_position_m': recording.initial.position_m,
        'initial_pressure_a_pa': recording.initial.pressure_a_pa,
        'initial_pressure_b_pa': recording.initial.pressure_b_pa,
    }


def replay_recording(
    recording: Recording, plant: Mapping[str, Any], *, source: str
) -> ReplayResult:
    """Replay ``recording`` with the plant parameters ``plant`` (flat, plant_simulator)."""
    parameters = PlantParameters.from_parameters(plant, source=source)
    predicted = replay_for(recording, plant, source).readings([parameters])[0]
    summary = replay_summary(recording, predicted, channel_sigmas(plant, source=source))
    return ReplayResult(recording, predicted, summary)


# --------------------------------------------------------------------------- fit keys


@dataclass(frozen=True)
class FitKey:
    """One fitted value: ``name`` as given (``plant_simulator.friction.static_positive_n``),
    ``flat`` its plant key, ``index`` an element of a list value (``KEY[1]``) or None."""

    name: str
    flat: str
    index: int | None
    initial: float
    bounds: tuple[float, float]

    @property
    def scale(self) -> float:
        """What ``x = 1`` is in the parameter's unit: its initial size, else the bounds'."""
        if self.initial != 0.0:
            return abs(self.initial)
        low, high = self.bounds
        if math.isfinite(low) and math.isfinite(high):
            return 0.5 * (high - low)
        return 1.0


def _declared_range(flat: str) -> tuple[float, float]:
    """The range the plant node declares for ``flat`` (docs/PARAMETERS.md; unbounded if none)."""
    from pneumatic_rig.configuration.node_parameters import PLANT_SIMULATOR_PARAMETERS

    spec = next((s for s in PLANT_SIMULATOR_PARAMETERS if s.name == flat), None)
    low = -math.inf if spec is None or spec.minimum is None else spec.minimum
    high = math.inf if spec is None or spec.maximum is None else spec.maximum
    return low, high


def _fit_bounds(
    name: str, flat: str, initial: float, given: tuple[float, float] | None
) -> tuple[float, float]:
    """The bounds of one fitted value, inside the range the plant declares for it.

    Given (``--bounds``): an open side is the declared limit; a side beyond it is refused.
    Else a decade either way of a positive value (signed ones free), within the declared range
    (a critical ratio inside [0, 0.999], a polytropic index in [1, 1.7], ...).
    """
    low, high = _declared_range(flat)
    if given is None:
        lo, hi = (initial / 10.0, initial * 10.0) if initial > 0.0 else (-math.inf, math.inf)
        return max(lo, low), min(hi, high)
    lo = low if given[0] == -math.inf else given[0]
    hi = high if given[1] == math.inf else given[1]
    if lo < low or hi > high:
        raise ConfigError(
            '--bounds',
            name,
            f'{given[0]:g}:{given[1]:g} leaves the range the plant takes, {low:g} to {high:g}',
        )
    return lo, hi


def parse_bounds(
    texts: Sequence[str], *, source: str = '--bounds'
) -> dict[str, tuple[float, float]]:
    """``KEY=LO:HI`` (either side may be empty: unbounded) -> ``{KEY: (LO, HI)}``."""
    out = {}
    for text in texts:
        key, sep, span = text.partition('=')
        low, colon, high = span.partition(':')
        try:
            if not sep or not colon or not key:
                raise ValueError
            pair = (float(low) if low else -math.inf, float(high) if high else math.inf)
        except ValueError:
            raise ConfigError(
                source, text, 'expected KEY=LO:HI (numbers; one side may be empty)'
            ) from None
        if not pair[0] < pair[1]:
            raise ConfigError(source, key, f'bounds {pair[0]}:{pair[1]}: LO must be below HI')
        out[key] = pair
    return out


def plant_key(name: str) -> str:
    """``plant_simulator.friction.static_positive_n`` (or ``/**.``, or bare) -> the flat key."""
    for prefix in ('plant_simulator.', '/**.'):
        if name.startswith(prefix):
            return name[len(prefix) :]
    return name


def fit_keys(
    names: Sequence[str],
    plant: Mapping[str, Any],
    *,
    source: str,
    bounds: Mapping[str, tuple[float, float]] | None = None,
) -> list[FitKey]:
    """The fitted values, checked: each a number of the plant section that the physics uses."""
    bounds = dict(bounds or {})
    keys = []
    seen = set()
    for name in names:
        flat = plant_key(name)
        match = _INDEX.match(flat)
        index = None
        if match:
            flat, index = match['key'], int(match['index'])
        if not flat.startswith(FIT_PREFIXES):
            raise ConfigError(
                source,
                name,
                'not a plant parameter a replay can fit (the physics: '
                + ', '.join(p.rstrip('.') for p in FIT_PREFIXES)
                + '; not sensors, rates, seed, initial state or integration step)',
            )
        if flat not in plant:
            raise ConfigError(
                source,
                name,
                'not written in the rig file'
                + (close_match(flat, plant) or ' (write it there to fit it)'),
            )
        value = plant[flat]
        if index is not None:
            if not isinstance(value, list) or index >= len(value):
                raise ConfigError(source, name, f'no element {index} in {value!r}')
            value = value[index]
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(source, name, f'not a number: {value!r}')
        if (flat, index) in seen:
            raise ConfigError(source, name, 'listed twice')
        seen.add((flat, index))
        initial = float(value)
        span = _fit_bounds(name, flat, initial, bounds.pop(name, None) or bounds.pop(flat, None))
        if not span[0] <= initial <= span[1]:
            raise ConfigError(
                source,
                name,
                f'initial value {initial:g} outside its bounds {span[0]:g}:{span[1]:g}',
            )
        keys.append(FitKey(name, flat, index, initial, (float(span[0]), float(span[1]))))
    if bounds:
        raise ConfigError('--bounds', next(iter(bounds)), 'not one of the --fit keys')
    if not keys:
        raise ConfigError(source, '--fit', 'no parameter to fit')
    return keys


def with_values(plant: Mapping[str, Any], keys: Sequence[FitKey], values: Sequence[float]) -> dict:
    """A copy of the flat plant parameters with ``keys`` set to ``values``."""
    out = dict(plant)
    for key, value in zip(keys, values, strict=True):
        if key.index is None:
            out[key.flat] = float(value)
        else:
            items = list(out[key.flat])
            items[key.index] = float(value)
            out[key.flat] = items
    return out


# --------------------------------------------------------------------------- covariance


def _correlation_lag(residuals: np.ndarray, max_lag: int) -> int:
    """The first lag at which the autocorrelation of ``residuals`` falls below 0.05."""
    r = residuals - residuals.mean()
    n = len(r)
    if n < 4 or not np.any(r):
        return 0
    size = 1 << (2 * n - 1).bit_length()
    spectrum = np.fft.rfft(r, size)
    acf = np.fft.irfft(spectrum * np.conj(spectrum), size)[: min(n, max_lag + 1)]
    acf = acf / acf[0]
    below = np.flatnonzero(acf < 0.05)
    return int(below[0]) if below.size else min(n - 1, max_lag)


def covariance(
    jacobian: np.ndarray,
    residuals: np.ndarray,
    blocks: Sequence[slice],
    *,
    max_lag: int,
) -> tuple[np.ndarray, np.ndarray, int]:
    """Covariance of the parameters (in ``x``), the singular values of J, and the lag used.

    ``jacobian`` (m, n) and ``residuals`` (m,) of the scaled residuals; ``blocks``: the rows of
    each channel, in time order (the lag sums stay inside a channel). Newey-West:
    ``A^-1 S A^-1`` with ``A = J^T J`` and ``S = sum_l w_l sum_t g_t g_{t+l}^T``,
    ``g_t = J_t r_t``, Bartlett weights ``w_l = 1 - |l| / (L + 1)``; L the longest correlation
    lag of the channels' residuals. With uncorrelated residuals (L = 0) this is
    ``(J^T J)^-1 J^T diag(r^2) J (J^T J)^-1``, the robust form of ``(J^T J)^-1 s^2``.
    """
    n = jacobian.shape[1]
    lag = max(_correlation_lag(residuals[b], max_lag) for b in blocks)
    scores = jacobian * residuals[:, None]
    s = np.zeros((n, n))
    for b in blocks:
        g = scores[b]
        s += g.T @ g
        for k in range(1, lag + 1):
            w = 1.0 - k / (lag + 1.0)
            c = g[:-k].T @ g[k:]
            s += w * (c + c.T)
    _, singular, vt = np.linalg.svd(jacobian, full_matrices=False)
    keep = singular > RANK_TOLERANCE * singular[0] if singular.size else singular > 0
    inverse = (vt[keep].T / singular[keep] ** 2) @ vt[keep]  # (J^T J)^+
    cov = inverse @ s @ inverse
    for j in np.flatnonzero(~keep):  # a direction the data do not see: unbounded along it
        seen = np.abs(vt[j]) > 1e-3
        cov[np.ix_(seen, seen)] = np.inf
    return cov, singular, lag


# --------------------------------------------------------------------------- the fit


@dataclass
class Identification:
    """The result of :func:`identify` (``identification.json`` is :meth:`as_json`)."""

    recording: Recording
    keys: list[FitKey]
    fitted: np.ndarray
    std: np.ndarray
    correlation: np.ndarray
    determined: list[bool]
    reasons: list[str]
    rms_before: dict[str, float | None]
    rms_after: dict[str, float | None]
    normalised_rms_before: float
    normalised_rms_after: float
    predicted_before: np.ndarray
    predicted_after: np.ndarray
    sigmas: dict[str, float]
    iterations: int
    evaluations: int
    candidates: int
    wall_time_s: float
    singular_values: np.ndarray
    correlation_lag: int
    status: str
    windows: list[dict[str, Any]] = field(default_factory=list)

    def as_json(self) -> dict[str, Any]:
        def finite(v: float) -> float | None:
            return float(v) if math.isfinite(v) else None

        parameters = {}
        for k, key in enumerate(self.keys):
            parameters[key.name] = {
                'initial': key.initial,
                'fitted': float(self.fitted[k]),
                'std': finite(self.std[k]),
                'relative_std': finite(self.std[k] / abs(self.fitted[k]))
                if self.fitted[k]
                else None,
                'bounds': [finite(key.bounds[0]), finite(key.bounds[1])],
                'determined': self.determined[k],
                'reason': self.reasons[k],
            }
        return {
            'bag': self.recording.name,
            'parameters': parameters,
            'correlation': [[finite(v) for v in row] for row in self.correlation],
            'residual_rms_before': self.rms_before,
            'residual_rms_after': self.rms_after,
            'normalised_residual_rms_before': self.normalised_rms_before,
            'normalised_residual_rms_after': self.normalised_rms_after,
            'noise_std': self.sigmas,
            'iterations': self.iterations,
            'evaluations': self.evaluations,
            'candidates_replayed': self.candidates,
            'wall_time_s': self.wall_time_s,
            'correlation_lag_samples': self.correlation_lag,
            'singular_values': [float(v) for v in self.singular_values],
            'status': self.status,
            'worst_windows': self.windows,
        }


class _Problem:
    """Residuals of candidate parameter vectors, replayed in batches."""

    def __init__(
        self,
        recording: Recording,
        plant: Mapping[str, Any],
        keys: Sequence[FitKey],
        source: str,
    ) -> None:
        self.recording = recording
        self.plant = dict(plant)
        self.keys = list(keys)
        self.source = source
        self.replay = replay_for(recording, plant, source)
        self.sigmas = channel_sigmas(plant, source=source)
        self.channels = [c for c in CHANNELS if c in recording.readings]
        self.scale = np.array([k.scale for k in keys])
        self.initial = np.array([k.initial for k in keys])
        lengths = [len(recording.readings[c]) for c in self.channels]
        edges = np.cumsum([0, *lengths])
        self.blocks = [slice(int(a), int(b)) for a, b in zip(edges[:-1], edges[1:], strict=True)]
        self.candidates = 0
        self.batches = 0
        self._cache: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None

    def values(self, x: np.ndarray) -> np.ndarray:
        return self.initial + self.scale * x

    def predict(self, xs: Sequence[np.ndarray]) -> np.ndarray:
        """Readings ``(N, n, 3)`` of N parameter vectors, one kernel call."""
        parameters = []
        for x in xs:
            flat = with_values(self.plant, self.keys, self.values(x))
            parameters.append(PlantParameters.from_parameters(flat, source=self.source))
        self.candidates += len(xs)
        self.batches += 1
        return self.replay.readings(parameters)

    def residuals_of(self, predicted: np.ndarray) -> np.ndarray:
        err = errors_of(self.recording, predicted)
        parts = [err[c] / self.sigmas[c] for c in self.channels]
        r = np.concatenate(parts)
        return np.where(np.isfinite(r), r, 1e6)  # a diverged candidate: a huge residual

    def evaluate(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(residuals, predicted readings)`` of ``x`` (the last one cached: least_squares
        asks for the Jacobian where it has just evaluated the residuals)."""
        if self._cache is None or not np.array_equal(self._cache[0], x):
            predicted = self.predict([x])[0]
            self._cache = (x.copy(), self.residuals_of(predicted), predicted)
        return self._cache[1], self._cache[2]

    def residuals(self, x: np.ndarray) -> np.ndarray:
        return self.evaluate(x)[0]

    def jacobian(self, x: np.ndarray, low: np.ndarray, high: np.ndarray) -> np.ndarray:
        """Forward differences, every perturbed candidate in one batch."""
        r0 = self.residuals(x)
        steps = np.full(len(x), FD_STEP)
        steps[x + steps > high] *= -1.0  # step inwards at an upper bound
        xs = []
        for j in range(len(x)):
            xj = x.copy()
            xj[j] += steps[j]
            xs.append(xj)
        predicted = self.predict(xs)
        jac = np.empty((len(r0), len(x)))
        for j in range(len(x)):
            jac[:, j] = (self.residuals_of(predicted[j]) - r0) / steps[j]
        return jac


def _channel_rms(recording: Recording, predicted: np.ndarray) -> dict[str, float | None]:
    err = errors_of(recording, predicted)
    return {c: _rms(err.get(c)) for c in CHANNELS}


def worst_windows(
    recording: Recording,
    predicted: np.ndarray,
    sigmas: Mapping[str, float],
    *,
    window_s: float = 0.5,
    count: int = 5,
) -> list[dict[str, Any]]:
    """The ``count`` windows of ``window_s`` with the largest normalised residual RMS."""
    err = errors_of(recording, predicted)
    t = recording.sample_time_s
    edges = np.arange(0.0, recording.duration_s + window_s, window_s)
    rows = []
    for start in edges[:-1]:
        row: dict[str, Any] = {'start_s': float(start), 'end_s': float(start + window_s)}
        total, n = 0.0, 0
        for c, e in err.items():
            times = t[recording.indices[c]]
            inside = (times >= start) & (times < start + window_s)
            if not np.any(inside):
                continue
            rms = float(np.sqrt(np.mean(e[inside] ** 2)))
            row[f'rms_{c}_{_UNITS[c].lower()}'] = rms
            total += (rms / sigmas[c]) ** 2
            n += 1
        if n:
            row['normalised_rms'] = math.sqrt(total / n)
            rows.append(row)
    rows.sort(key=lambda r: -r['normalised_rms'])
    return rows[:count]


def identify(
    recording: Recording,
    plant: Mapping[str, Any],
    keys: Sequence[FitKey],
    *,
    source: str,
    max_evaluations: int = 60,
    progress: Callable[[str], None] | None = None,
) -> Identification:
    """Fit ``keys`` to ``recording`` from the values in ``plant`` (flat, plant_simulator)."""
    start = time.perf_counter()
    problem = _Problem(recording, plant, keys, source)
    scale = problem.scale
    low = np.array([(k.bounds[0] - k.initial) / s for k, s in zip(keys, scale, strict=True)])
    high = np.array([(k.bounds[1] - k.initial) / s for k, s in zip(keys, scale, strict=True)])
    x0 = np.zeros(len(keys))
    r_before, predicted_before = problem.evaluate(x0)
    iterations = 0

    def jac(x: np.ndarray) -> np.ndarray:
        nonlocal iterations
        iterations += 1
        if progress is not None:
            cost = 0.5 * float(np.sum(problem.residuals(x) ** 2))
            progress(f'iteration {iterations}: cost {cost:.6g}, values {problem.values(x)}')
        return problem.jacobian(x, low, high)

    from scipy.optimize import least_squares

    result = least_squares(
        problem.residuals,
        x0,
        jac=jac,
        bounds=(low, high),
        method='trf',
        # the first trust region: 10 % of each scale (with 1, 100 %, the first steps left the
        # basin: friction to 10 % of itself, a dead volume to a tenth)
        x_scale=0.1,
        # stop when a step changes no value by more than ~1e-5 of its scale, or the cost by
        # 1e-6 of itself: far below the noise-limited std of a determined value (>= 1e-4)
        xtol=1e-5,
        ftol=1e-6,
        gtol=1e-8,
        max_nfev=max_evaluations,
    )
    x = result.x
    r_after, predicted_after = problem.evaluate(x)
    jacobian = problem.jacobian(x, low, high)
    cov_x, singular, lag = covariance(
        jacobian, r_after, problem.blocks, max_lag=int(2.0 * recording.sample_rate_hz)
    )
    fitted = problem.values(x)
    with np.errstate(invalid='ignore'):
        std = np.sqrt(np.diag(cov_x)) * scale
        denominator = np.sqrt(np.outer(np.diag(cov_x), np.diag(cov_x)))
        correlation = np.where(denominator > 0, cov_x / denominator, np.nan)
    np.fill_diagonal(correlation, 1.0)
    determined, reasons = [], []
    for k in range(len(keys)):
        at_bound = (x[k] - low[k] < 1e-6 * max(1.0, abs(low[k]))) or (
            high[k] - x[k] < 1e-6 * max(1.0, abs(high[k]))
        )
        if result.status == 0:  # scipy's: the evaluations ran out before any tolerance held
            determined.append(False)
            reasons.append(
                f'not determined: the fit stopped after {result.nfev} evaluations, before it '
                'converged (a larger --max-evaluations)'
            )
        elif not math.isfinite(std[k]):
            determined.append(False)
            reasons.append(
                'not determined: the recording does not show it (rank-deficient Jacobian)'
            )
        elif at_bound:
            determined.append(False)
            reasons.append('not determined: the fit ends on a bound')
        elif std[k] > UNDETERMINED_RELATIVE_STD * abs(fitted[k]):
            determined.append(False)
            reasons.append(
                f'not determined: std {std[k] / abs(fitted[k]) * 100:.0f} % of the value '
                f'(above {UNDETERMINED_RELATIVE_STD * 100:.0f} %)'
            )
        else:
            determined.append(True)
            reasons.append('')
    m = len(r_after)
    return Identification(
        recording=recording,
        keys=list(keys),
        fitted=fitted,
        std=std,
        correlation=correlation,
        determined=determined,
        reasons=reasons,
        rms_before=_channel_rms(recording, predicted_before),
        rms_after=_channel_rms(recording, predicted_after),
        normalised_rms_before=float(np.sqrt(np.sum(r_before**2) / m)),
        normalised_rms_after=float(np.sqrt(np.sum(r_after**2) / m)),
        predicted_before=predicted_before,
        predicted_after=predicted_after,
        sigmas=problem.sigmas,
        iterations=iterations,
        evaluations=int(result.nfev),
        candidates=problem.candidates,
        wall_time_s=time.perf_counter() - start,
        singular_values=singular,
        correlation_lag=lag,
        status=str(result.message),
        windows=worst_windows(recording, predicted_after, problem.sigmas),
    )


def write_json(path: Path, data: Mapping[str, Any]) -> None:
    import json

    path.write_text(json.dumps(data, indent=2, allow_nan=False) + '\n')
