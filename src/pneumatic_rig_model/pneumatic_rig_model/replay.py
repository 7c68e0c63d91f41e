"""Replay recorded valve gates through the plant: many parameter sets in one kernel call.

A recording (a bag of a rig, real or simulated) holds the solenoid commands as gate edges
(``valve_a/gate``, ``valve_b/gate``) and the sensor readings. Replaying drives the plant
open-loop with those edges, from the state the recording starts in, and predicts the
readings the sensors would have given: the calibration loop of docs/CALIBRATION.md.

* :class:`GateSchedule`: the edges of both valves as segments of constant gates, plant time
  from the first reading (t = 0).
* :func:`replay_many`: the compiled kernel; candidate ``i`` (a row of ``states`` /
  ``parameters``) is integrated through the schedule by the plant's own
  :func:`~pneumatic_rig_model.plant.advance_sampled`, the candidates spread over the cores
  (``prange``). The plant kernel is used as it is: nothing here changes or slows it. From
  :data:`~pneumatic_rig_model.plant_block.BLOCK_LANES` candidates of a configuration it
  covers on, :mod:`~pneumatic_rig_model.plant_block` integrates them in blocks on the vector
  units instead, bit for bit the same results.
* :class:`Replay`: the schedule, the reading times, the initial state and the sensor models;
  :meth:`Replay.readings` gives the noise-free readings of N parameter sets, ``(N, n, 3)``.

Sensors, noise-free: an analog transducer's Butterworth low-pass (started in steady state at
the first value, as :class:`~pneumatic_rig_model.sensors.FilteredTransducer`), an encoder's
position unquantised (quantisation is not differentiable; the recorded counts are compared
with it after adding half a pitch, see :data:`ENCODER_OFFSET_PITCHES`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numba import njit, prange
from scipy import signal

from .faults import CHANNELS  # the predicted readings, in the last axis of Replay.readings
from .plant import (
    S_FORCE,
    S_GATE_A,
    S_GATE_B,
    S_OPENING_A,
    S_OPENING_B,
    S_PIPE_A,
    S_PIPE_B,
    S_POSITION,
    S_PRESSURE_A,
    S_PRESSURE_B,
    STATE_SIZE,
    advance_sampled,
    pack_parameters,
)
from .plant_block import BLOCK_LANES, block_supported, replay_blocks
from .plant_parameters import PlantParameters
from .sensors import SensorParameters

__all__ = [
    'CHANNELS',
    'ENCODER_OFFSET_PITCHES',
    'GateSchedule',
    'InitialState',
    'Replay',
    'replay_many',
]

#: An encoder reports whole counts (``floor``), so the true position lies on average half a
#: pitch above its reading: recorded encoder readings are compared after adding this.
ENCODER_OFFSET_PITCHES = 0.5
_SAMPLED_POSITION, _SAMPLED_PRESSURE_A, _SAMPLED_PRESSURE_B = 0, 2, 3  # SAMPLED_STATE columns


@njit(parallel=True, cache=True, error_model='numpy')
def replay_many(
    states: np.ndarray,
    parameters: np.ndarray,
    segment_end_s: np.ndarray,
    segment_gate_a: np.ndarray,
    segment_gate_b: np.ndarray,
    sample_time_s: np.ndarray,
    step_s: float,
    out: np.ndarray,
) -> None:
    """Integrate N candidates through the same gate segments, sampled at the same times.

    ``states`` (N, STATE_SIZE) and ``parameters`` (N, PARAMETER_SIZE): one candidate per
    row, in place; ``out`` (N, n_samples, 5): the ``SAMPLED_STATE`` columns of each.
    The segment and sample arrays are those of
    :func:`~pneumatic_rig_model.plant.advance_sampled`.
    """
    for i in prange(states.shape[0]):
        advance_sampled(
            states[i],
            parameters[i],
            segment_end_s,
            segment_gate_a,
            segment_gate_b,
            sample_time_s,
            step_s,
            out[i],
        )


@dataclass(frozen=True)
class GateSchedule:
    """Both gates as segments: gates ``(gate_a[i], gate_b[i])`` hold until ``end_s[i]``.

    Plant time [s] from the replay's start; the last segment ends at the replay's end.
    """

    end_s: np.ndarray
    gate_a: np.ndarray
    gate_b: np.ndarray

    @classmethod
    def from_edges(
        cls,
        times_a_s: np.ndarray,
        states_a: np.ndarray,
        times_b_s: np.ndarray,
        states_b: np.ndarray,
        *,
        start_s: float,
        end_s: float,
    ) -> GateSchedule:
        """Segments from gate messages (times [s] on the recording's clock, states).

        Before a valve's first message its gate is off (the driver de-energises both at its
        start); a message repeating the state is no edge. ``start_s`` / ``end_s`` [s]: the
        replayed span on the recording's clock; plant time 0 is ``start_s``.
        """
        times_a_s, times_b_s = np.asarray(times_a_s, float), np.asarray(times_b_s, float)
        states_a, states_b = np.asarray(states_a, bool), np.asarray(states_b, bool)

        def state_at(times: np.ndarray, states: np.ndarray, t: np.ndarray) -> np.ndarray:
            index = np.searchsorted(times, t, side='right') - 1
            held = np.zeros(t.shape, dtype=bool)
            held[index >= 0] = states[index[index >= 0]]
            return held

        inside = np.concatenate([times_a_s, times_b_s])
        inside = np.unique(inside[(inside > start_s) & (inside < end_s)])
        boundaries = np.append(inside, end_s)  # segment i ends at boundaries[i]
        starts = np.concatenate([[start_s], inside])  # and holds the state at its start
        gate_a = state_at(times_a_s, states_a, starts)
        gate_b = state_at(times_b_s, states_b, starts)
        # merge segments whose gates do not change (repeated states are no edges)
        keep = np.ones(len(starts), dtype=bool)
        keep[1:] = (gate_a[1:] != gate_a[:-1]) | (gate_b[1:] != gate_b[:-1])
        first = np.flatnonzero(keep)
        ends = np.append(boundaries[first[1:] - 1], end_s)
        return cls(
            end_s=np.ascontiguousarray(ends - start_s, dtype=np.float64),
            gate_a=np.ascontiguousarray(gate_a[first]),
            gate_b=np.ascontiguousarray(gate_b[first]),
        )

    @property
    def edges(self) -> int:
        """Gate edges in the schedule (changes of either gate)."""
        return len(self.end_s) - 1


@dataclass(frozen=True)
class InitialState:
    """Where the replay starts: at rest, at this position [m] and chamber pressures [Pa]."""

    position_m: float
    pressure_a_pa: float
    pressure_b_pa: float


def _butter(order: int, cutoff_hz: float, rate_hz: float) -> tuple[np.ndarray, np.ndarray] | None:
    if order <= 0 or cutoff_hz <= 0.0:
        return None
    b, a = signal.butter(order, cutoff_hz, fs=rate_hz)
    return np.asarray(b, float), np.asarray(a, float)


def _filtered(values: np.ndarray, coefficients: tuple[np.ndarray, np.ndarray] | None) -> None:
    """Low-pass ``values`` (N, n) along time, in place, each row started in steady state."""
    if coefficients is None or values.shape[1] == 0:
        return
    b, a = coefficients
    zi = signal.lfilter_zi(b, a)[None, :] * values[:, :1]
    values[:] = signal.lfilter(b, a, values, axis=1, zi=zi)[0]


class Replay:
    """One recording's gates, reading times and start state, ready to replay parameter sets.

    ``sample_time_s``: the reading times (plant time, sorted, within the schedule);
    ``sample_rate_hz``: the sensors' rate (their filters are designed at it).
    """

    def __init__(
        self,
        schedule: GateSchedule,
        sample_time_s: np.ndarray,
        initial: InitialState,
        sensors: SensorParameters,
        *,
        sample_rate_hz: float,
    ) -> None:
        self.schedule = schedule
        self.sample_time_s = np.ascontiguousarray(sample_time_s, dtype=np.float64)
        if np.any(np.diff(self.sample_time_s) < 0.0):
            raise ValueError('sample_time_s must be sorted')
        self.initial = initial
        self.sensors = sensors
        self.sample_rate_hz = sample_rate_hz
        s = sensors
        self._position_filter = (
            None
            if s.position_kind == 'encoder'
            else _butter(s.position_filter_order, s.position_filter_cutoff_hz, sample_rate_hz)
        )
        self._pressure_filter = _butter(
            s.pressure_filter_order, s.pressure_filter_cutoff_hz, sample_rate_hz
        )

    def initial_state(self, parameters: PlantParameters) -> np.ndarray:
        """The kernel's state vector at the start: at rest, the recorded position and pressures,
        the pipes at their chamber's pressure, the spools where the first gates put them."""
        s = np.zeros(STATE_SIZE)
        c = parameters.cylinder
        s[S_POSITION] = min(max(self.initial.position_m, 0.0), c.stroke_m)
        s[S_PRESSURE_A] = self.initial.pressure_a_pa
        s[S_PRESSURE_B] = (
            parameters.supply_pressure_pa
            if parameters.wiring == 'inlet_outlet_chamber_a'
            else self.initial.pressure_b_pa
        )
        s[S_PIPE_A], s[S_PIPE_B] = s[S_PRESSURE_A], s[S_PRESSURE_B]
        if len(self.schedule.gate_a):
            s[S_GATE_A] = s[S_OPENING_A] = float(self.schedule.gate_a[0])
            s[S_GATE_B] = s[S_OPENING_B] = float(self.schedule.gate_b[0])
        s[S_FORCE] = (
            s[S_PRESSURE_A] * c.piston_area_a_m2
            - s[S_PRESSURE_B] * c.piston_area_b_m2
            - parameters.ambient_pressure_pa * (c.piston_area_a_m2 - c.piston_area_b_m2)
        )
        return s

    def states(self, candidates: Sequence[PlantParameters]) -> np.ndarray:
        """The sampled plant states ``(N, n, 5)`` (``SAMPLED_STATE`` columns) of N candidates,
        integrated in one kernel call."""
        if not candidates:
            return np.zeros((0, len(self.sample_time_s), 5))
        steps = {p.integration_step_s for p in candidates}
        if len(steps) != 1:
            raise ValueError(f'candidates need one integration_step_s, got {sorted(steps)}')
        states = np.stack([self.initial_state(p) for p in candidates])
        packed = np.stack([pack_parameters(p) for p in candidates])
        if len(candidates) >= BLOCK_LANES and block_supported(packed):
            return self._states_in_blocks(states, packed, steps.pop())
        out = np.zeros((len(candidates), len(self.sample_time_s), 5))
        replay_many(
            states,
            packed,
            self.schedule.end_s,
            self.schedule.gate_a,
            self.schedule.gate_b,
            self.sample_time_s,
            steps.pop(),
            out,
        )
        return out

    def _states_in_blocks(
        self, states: np.ndarray, packed: np.ndarray, step_s: float
    ) -> np.ndarray:
        """:meth:`states` by :func:`~pneumatic_rig_model.plant_block.replay_blocks`: the
        candidates in blocks of ``BLOCK_LANES`` (the last one filled up with copies of the
        last candidate), bit for bit the scalar kernel's results."""
        n = states.shape[0]
        blocks = -(-n // BLOCK_LANES)
        fill = blocks * BLOCK_LANES - n

        def soa(rows: np.ndarray) -> np.ndarray:
            rows = np.concatenate([rows, np.repeat(rows[-1:], fill, axis=0)])
            by_block = rows.reshape(blocks, BLOCK_LANES, rows.shape[1]).transpose(0, 2, 1)
            return np.ascontiguousarray(by_block.reshape(blocks, -1))

        out = np.zeros((blocks, BLOCK_LANES, len(self.sample_time_s), 5))
        replay_blocks(
            soa(states),
            soa(packed),
            self.schedule.end_s,
            self.schedule.gate_a,
            self.schedule.gate_b,
            self.sample_time_s,
            step_s,
            out,
        )
        return out.reshape(blocks * BLOCK_LANES, len(self.sample_time_s), 5)[:n]

    def readings(self, candidates: Sequence[PlantParameters]) -> np.ndarray:
        """Noise-free readings ``(N, n, 3)`` (:data:`CHANNELS`: m, Pa, Pa) of N candidates."""
        sampled = self.states(candidates)
        out = np.ascontiguousarray(
            sampled[:, :, [_SAMPLED_POSITION, _SAMPLED_PRESSURE_A, _SAMPLED_PRESSURE_B]]
        )
        for channel, coefficients in (
            (0, self._position_filter),
            (1, self._pressure_filter),
            (2, self._pressure_filter),
        ):
            values = np.ascontiguousarray(out[:, :, channel])
            _filtered(values, coefficients)
            out[:, :, channel] = values
        return out
