"""Fault injection: timed changes of the plant and the sensors.

For testing controllers on rigs that misbehave.

A :class:`Fault` holds from ``start_s`` to ``end_s`` (inf: to the end) [s]. Plant faults change
:class:`~pneumatic_rig_model.plant_parameters.PlantParameters` at run time and are undone at the
end; sensor faults change what a sensor reports. Kinds, with ``target`` and ``value``:

=====================  ================================  ========================================
kind                   target                            value
=====================  ================================  ========================================
valve_stuck_open       valve a or b                      --   (spool held energised)
valve_stuck_closed     valve a or b                      --   (spool held de-energised)
valve_slow             valve a or b                      switching time [s]
leak_between_chambers  --                                ISO 6358 conductance [m^3/(s*Pa)]
leak_to_atmosphere     chamber a or b                    ISO 6358 conductance [m^3/(s*Pa)]
supply_pressure        --                                supply pressure [Pa abs] (ambient: loss)
load_force             --                                external load force [N]
friction_increase      --                                friction scale factor [-]
sensor_dropout         position, pressure_a, pressure_b  -- (no messages)
sensor_frozen          position, pressure_a, pressure_b  -- (the last reading repeats)
sensor_bias            position, pressure_a, pressure_b  bias [m or Pa]
sensor_noise_burst     position, pressure_a, pressure_b  extra noise std [m or Pa]
encoder_missed_counts  position                          counts lost at the start (stay lost)
=====================  ================================  ========================================
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numba import njit

from .errors import ConfigError
from .parameter_reader import ParameterReader
from .plant_parameters import PlantParameters

PLANT_FAULTS = (
    'valve_stuck_open',
    'valve_stuck_closed',
    'valve_slow',
    'leak_between_chambers',
    'leak_to_atmosphere',
    'supply_pressure',
    'load_force',
    'friction_increase',
)
SENSOR_FAULTS = (
    'sensor_dropout',
    'sensor_frozen',
    'sensor_bias',
    'sensor_noise_burst',
    'encoder_missed_counts',
)
#: The sensor channels, in the order the plant reads them (and draws their fault noise).
CHANNELS = ('position', 'pressure_a', 'pressure_b')
(_DROPOUT, _FROZEN, _BIAS, _NOISE_BURST, _MISSED_COUNTS) = range(len(SENSOR_FAULTS))
_TARGETS = {
    'valve_stuck_open': ('a', 'b'),
    'valve_stuck_closed': ('a', 'b'),
    'valve_slow': ('a', 'b'),
    'leak_to_atmosphere': ('a', 'b'),
    **{kind: ('position', 'pressure_a', 'pressure_b') for kind in SENSOR_FAULTS[:4]},
    'encoder_missed_counts': ('position',),
}
#: the kinds with no value (``--`` in the module table); every other kind needs one
_VALUELESS = frozenset(
    {'valve_stuck_open', 'valve_stuck_closed', 'sensor_dropout', 'sensor_frozen'}
)
_NEEDS_VALUE = frozenset(PLANT_FAULTS + SENSOR_FAULTS) - _VALUELESS


@dataclass(frozen=True)
class Fault:
    """One timed fault (see the module table)."""

    kind: str
    start_s: float
    end_s: float = math.inf
    target: str = ''
    value: float = 0.0

    def active(self, t_s: float) -> bool:
        return self.start_s <= t_s < self.end_s


def faults_from_parameters(
    entries: Sequence[Mapping[str, Any]], *, source: str, key: str = 'scenario.faults'
) -> list[Fault]:
    """Faults from a scenario's ``faults:`` list; :class:`ConfigError` naming the entry's key."""
    if not isinstance(entries, Sequence) or isinstance(entries, str):
        raise ConfigError(source, key, 'expected a list of {kind, start_s, end_s, target, value}')
    faults = []
    for i, entry in enumerate(entries):
        where = f'{key}[{i}].'
        if not isinstance(entry, Mapping):
            raise ConfigError(source, f'{key}[{i}]', 'expected a mapping {kind, start_s, ...}')
        # the entry's keys under its place in the file, so that every error names it there
        reader = ParameterReader(
            {where + str(k): v for k, v in entry.items()}, source=source, prefix=where
        )
        kind = reader.choice('kind', PLANT_FAULTS + SENSOR_FAULTS) if 'kind' in entry else None
        if kind is None:
            raise ConfigError(source, where + 'kind', 'missing (required)')
        start = reader.number('start_s', minimum=0.0, unit='s')
        end = (
            reader.number('end_s', math.inf, unit='s')
            if entry.get('end_s') is not None
            else math.inf
        )
        if end <= start:
            raise ConfigError(source, where + 'end_s', f'must be after start_s ({start} s)')
        target = ''
        if kind in _TARGETS:
            target = reader.choice('target', _TARGETS[kind])
        value = 0.0
        if kind in _NEEDS_VALUE:
            value = reader.number(
                'value', minimum=0.0 if kind not in ('load_force', 'sensor_bias') else None
            )
        for extra in entry:
            if where + str(extra) not in reader.used and extra != 'end_s':
                raise ConfigError(source, where + str(extra), f'unknown key for a {kind} fault')
        faults.append(Fault(kind, start, end, target, value))
    return faults


FAULT_PARAMETER_KEYS = (
    'faults.kind',
    'faults.target',
    'faults.start_s',
    'faults.end_s',
    'faults.value',
)


def faults_to_parameters(faults: Sequence[Fault]) -> dict[str, list[Any]]:
    """Faults as flat parallel-array parameters (``faults.kind``, ...) for plant_simulator.

    Empty arrays when there are none (ROS 2 parameter files cannot type an empty list, so the
    node declares these with defaults and a scenario without faults leaves them out).
    """
    return {
        'faults.kind': [f.kind for f in faults],
        'faults.target': [f.target for f in faults],
        'faults.start_s': [float(f.start_s) for f in faults],
        'faults.end_s': [float(f.end_s) for f in faults],
        'faults.value': [float(f.value) for f in faults],
    }


def faults_from_arrays(params: Mapping[str, Any], *, source: str) -> list[Fault]:
    """The inverse of :func:`faults_to_parameters`, validated as a scenario's ``faults:`` list."""
    columns = {key: list(params.get(key, [])) for key in FAULT_PARAMETER_KEYS}
    lengths = {len(v) for v in columns.values()}
    if len(lengths) > 1:
        raise ConfigError(
            source,
            'faults',
            'faults.kind, .target, .start_s, .end_s, .value must have equal lengths (set them '
            'together, atomically), got '
            + ', '.join(f'{key.split(".")[1]} {len(v)}' for key, v in columns.items()),
        )
    entries = []
    for i in range(lengths.pop() if lengths else 0):
        entry: dict[str, Any] = {
            'kind': columns['faults.kind'][i],
            'start_s': float(columns['faults.start_s'][i]),
        }
        if columns['faults.target'][i]:
            entry['target'] = columns['faults.target'][i]
        if math.isfinite(columns['faults.end_s'][i]):
            entry['end_s'] = float(columns['faults.end_s'][i])
        if entry['kind'] in _NEEDS_VALUE:
            entry['value'] = float(columns['faults.value'][i])
        entries.append(entry)
    return faults_from_parameters(entries, source=source, key='faults')


def apply_plant_faults(
    nominal: PlantParameters, faults: Sequence[Fault], t_s: float
) -> PlantParameters:
    """The plant parameters with every plant fault active at ``t_s`` applied to ``nominal``."""
    p = nominal
    for fault in faults:
        if fault.kind not in PLANT_FAULTS or not fault.active(t_s):
            continue
        kind, target = fault.kind, fault.target
        if kind in ('valve_stuck_open', 'valve_stuck_closed', 'valve_slow'):
            name = f'valve_{target}'
            valve = getattr(p, name)
            if kind == 'valve_slow':
                valve = dataclasses.replace(valve, switching_time_s=fault.value)
            else:
                valve = dataclasses.replace(
                    valve, stuck='energised' if kind == 'valve_stuck_open' else 'de_energised'
                )
            p = dataclasses.replace(p, **{name: valve})
        elif kind == 'leak_between_chambers':
            p = dataclasses.replace(p, leak_ab_conductance_m3_per_s_pa=fault.value)
        elif kind == 'leak_to_atmosphere':
            p = dataclasses.replace(p, **{f'leak_{target}_conductance_m3_per_s_pa': fault.value})
        elif kind == 'supply_pressure':
            p = dataclasses.replace(p, supply_pressure_pa=max(fault.value, p.ambient_pressure_pa))
        elif kind == 'load_force':
            p = dataclasses.replace(p, external_force_n=fault.value)
        else:
            p = dataclasses.replace(p, friction_scale=fault.value)
    return p


@njit(cache=True, error_model='numpy')
def sensor_fault_reading(
    t_s: float,
    channel: int,
    reading: float,
    draws: np.ndarray,
    kinds: np.ndarray,
    channels: np.ndarray,
    starts: np.ndarray,
    ends: np.ndarray,
    values: np.ndarray,
    pitch_m: float,
    last: np.ndarray,
    has_last: np.ndarray,
) -> tuple[float, bool]:
    """One reading of ``channel`` (an index of :data:`CHANNELS`) at ``t_s`` [s] with the sensor
    faults applied in their order: ``(reading, valid)``, ``valid`` False if dropped.

    The faults are the arrays of :class:`SensorFaults` (kind code, channel, start, end,
    value); ``draws`` holds the noise bursts' standard-normal draws at this instant (one per
    fault, :meth:`SensorFaults.noise_draws`); ``last`` / ``has_last`` (per channel) the last
    reading kept, which a frozen sensor repeats and which a kept reading updates.
    """
    out = reading
    valid = True
    for j in range(kinds.shape[0]):
        if channels[j] != channel:
            continue
        kind = kinds[j]
        if kind == _MISSED_COUNTS:
            if t_s >= starts[j]:
                out -= values[j] * pitch_m
            continue
        if not (starts[j] <= t_s < ends[j]):
            continue
        if kind == _DROPOUT:
            valid = False
        elif kind == _BIAS:
            out += values[j]
        elif kind == _NOISE_BURST:
            out += draws[j] * values[j]
        elif has_last[channel]:  # frozen: the last reading kept repeats
            out = last[channel]
    if valid:
        last[channel] = out
        has_last[channel] = True
    return out, valid


class SensorFaults:
    """What the sensor faults do to the readings (:func:`sensor_fault_reading`).

    The faults as arrays (the compiled closed loop takes them as they are), the noise
    generator of the noise bursts, and the last reading kept per channel.
    """

    def __init__(
        self, faults: Sequence[Fault], *, seed: int, encoder_pitch_m: float = 0.0
    ) -> None:
        self.faults = [f for f in faults if f.kind in SENSOR_FAULTS]
        self.encoder_pitch_m = float(encoder_pitch_m)
        self.kinds = np.array([SENSOR_FAULTS.index(f.kind) for f in self.faults], dtype=np.int64)
        self.channels = np.array([CHANNELS.index(f.target) for f in self.faults], dtype=np.int64)
        self.starts = np.array([f.start_s for f in self.faults], dtype=np.float64)
        self.ends = np.array([f.end_s for f in self.faults], dtype=np.float64)
        self.values = np.array([f.value for f in self.faults], dtype=np.float64)
        #: The channels some fault targets, in :data:`CHANNELS` order.
        self.faulted_channels = tuple(sorted(set(self.channels.tolist())))
        self._rng = np.random.default_rng(np.random.SeedSequence([seed, 7]))
        self.last = np.zeros(len(CHANNELS))
        self.has_last = np.zeros(len(CHANNELS), dtype=np.bool_)

    def reset(self) -> None:
        """Forget the last readings kept."""
        self.has_last[:] = False

    def continue_from(self, before: SensorFaults) -> None:
        """Go on where ``before`` (the faults this set replaces) was: the last readings kept of
        the channels both fault (a sensor frozen under both keeps its value; another channel's
        reading ``before`` no longer kept is forgotten) and the noise bursts' generator."""
        for c in set(self.faulted_channels) & set(before.faulted_channels):
            self.last[c] = before.last[c]
            self.has_last[c] = before.has_last[c]
        self._rng = before._rng

    def noise_draws(self, times: np.ndarray, channels: Sequence[int] | None = None) -> np.ndarray:
        """The noise bursts' standard-normal draws at ``times`` [s], shape ``(n, faults)``.

        Drawn from the generator instant by instant, at each instant channel by channel
        (``channels``, default :attr:`faulted_channels`), then fault by fault: one draw for
        each noise burst in force, the order in which readings instant by instant take them,
        so that a whole run drawn at once gives what the plant node draws sample by sample.
        """
        times = np.asarray(times, dtype=np.float64)
        draws = np.zeros((times.size, len(self.faults)))
        order = [
            j
            for c in (self.faulted_channels if channels is None else channels)
            for j in range(len(self.faults))
            if self.channels[j] == c and self.kinds[j] == _NOISE_BURST
        ]
        if order:
            on = np.stack(
                [(times >= self.starts[j]) & (times < self.ends[j]) for j in order], axis=1
            )
            taken = np.zeros(on.shape)
            taken[on] = self._rng.standard_normal(int(on.sum()))  # row by row
            draws[:, order] = taken
        return draws

    def reading(
        self, t_s: float, channel: int, reading: float, draws: np.ndarray
    ) -> tuple[float, bool]:
        """:func:`sensor_fault_reading` of this object's faults and state."""
        return sensor_fault_reading(
            t_s, channel, reading, draws, self.kinds, self.channels, self.starts, self.ends,
            self.values, self.encoder_pitch_m, self.last, self.has_last,
        )  # fmt: skip

    def apply(
        self, channel: str, times: np.ndarray, readings: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """``(readings, valid)`` for a block of ``channel``'s readings at ``times``, sample by
        sample; ``valid`` is False where a reading is dropped."""
        c = CHANNELS.index(channel)
        draws = self.noise_draws(times, (c,))
        out = np.array(readings, dtype=float)
        valid = np.ones(out.shape, dtype=bool)
        for i, t_s in enumerate(np.asarray(times, dtype=float).tolist()):
            out[i], valid[i] = self.reading(t_s, c, float(out[i]), draws[i])
        return out, valid
