"""The whole loop in the core alone, no middleware.

Reference -> controller -> PWM -> plant -> sensors.

It samples and publishes exactly what the node graph does: sensors at the sensor rate,
controller outputs at its sample period, gate edges when they happen (the plant is integrated
up to each edge, so the gate timeline is exact), setpoint at every controller sample. At an
instant where a PWM period start, a sensor sample and a controller sample coincide, the order
is: PWM latch (the duty written before the period start), sensors, controller, like a PWM
peripheral whose compare register is written by the control interrupt.

Because a PWM latches its duty only at period starts, the gates up to the next period start
are known in advance: the loop integrates the plant through one whole PWM period per kernel
call (recording the state at every sensor instant), filters the sensor block, then runs the
controller samples of that period. This is exact, not an approximation, and keeps Python out
of the per-step work.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from .controller import RigController
from .faults import Fault, SensorFaults, apply_plant_faults, change_times
from .plant import Plant, advance_sampled
from .pwm import Pwm
from .reference import Profile
from .sensors import SensorSuite

#: Instants closer than this [s] are the same instant (k * period and j * sample period in floats).
SIMULTANEOUS_S = 1e-9


@dataclass
class LoopRecord:
    """What the loop published, as arrays (times [s], SI values)."""

    sensor_time_s: np.ndarray
    encoder_position_m: np.ndarray
    pressure_a_pa: np.ndarray
    pressure_b_pa: np.ndarray
    piston_position_m: np.ndarray
    piston_velocity_m_per_s: np.ndarray
    piston_force_n: np.ndarray
    control_time_s: np.ndarray
    setpoint: np.ndarray
    control_effort: np.ndarray
    duty_a: np.ndarray
    duty_b: np.ndarray
    reading_valid: np.ndarray | None = (
        None  # (n, 3) bool: position, pressure a, pressure b published
    )
    gate_a_edges: list[tuple[float, bool]] = field(default_factory=list)
    gate_b_edges: list[tuple[float, bool]] = field(default_factory=list)
    supply_pressure_pa: float = 0.0
    air_consumption_kg: float = 0.0


def _gate_segments(
    t_start: float,
    t_end: float,
    gate_a: bool,
    gate_b: bool,
    edges_a: list[tuple[float, bool]],
    edges_b: list[tuple[float, bool]],
) -> tuple[np.ndarray, np.ndarray, np.ndarray, bool, bool]:
    """Piecewise-constant gates on [t_start, t_end] from the edges.

    Returns ends, gates a, gates b, final gates.
    """
    events = sorted([(t, 0, g) for t, g in edges_a] + [(t, 1, g) for t, g in edges_b])
    ends: list[float] = []
    gates_a: list[bool] = []
    gates_b: list[bool] = []
    for t, which, gate in events:
        if t > t_start and (not ends or t > ends[-1]):
            ends.append(t)
            gates_a.append(gate_a)
            gates_b.append(gate_b)
        if which == 0:
            gate_a = gate
        else:
            gate_b = gate
    ends.append(t_end)
    gates_a.append(gate_a)
    gates_b.append(gate_b)
    return np.array(ends), np.array(gates_a), np.array(gates_b), gate_a, gate_b


class ClosedLoop:
    """Run a rig.

    ``controller=None`` is open loop (``u`` = the reference's value, clipped to [-1, 1]).
    """

    def __init__(
        self,
        *,
        plant: Plant,
        sensors: SensorSuite,
        controller: RigController | None,
        pwm_a: Pwm,
        pwm_b: Pwm,
        reference: Profile,
        control_period_s: float,
        open_loop_law: Callable[[float], tuple[float, float]] | None = None,
        faults: Sequence[Fault] = (),
    ) -> None:
        if controller is None and open_loop_law is None:
            raise ValueError('open loop needs open_loop_law (a duty-cycle law)')
        self.plant = plant
        self.sensors = sensors
        self.controller = controller
        self.open_loop_law = open_loop_law
        self.pwm_a = pwm_a
        self.pwm_b = pwm_b
        self.reference = reference
        self.control_period_s = control_period_s
        self.faults = list(faults)
        pitch = getattr(sensors.position, 'pitch_m', 0.0)
        self.sensor_faults = SensorFaults(self.faults, seed=sensors.seed, encoder_pitch_m=pitch)

    def run(
        self, duration_s: float, *, progress: Callable[[float], None] | None = None
    ) -> LoopRecord:
        """Simulate ``duration_s`` [s] from the plant's initial state.

        ``progress(t_s)`` is called once per PWM period.
        """
        plant, sensors = self.plant, self.sensors
        nominal = plant.parameters
        fault_times = [t for t in change_times(self.faults) if t < duration_s]
        plant.set_parameters(apply_plant_faults(nominal, self.faults, 0.0))
        plant.reset()
        sensors.reset()
        self.sensor_faults.reset()
        if self.controller is not None:
            self.controller.reset()
        pwm_a, pwm_b = self.pwm_a, self.pwm_b
        pwm_a.reset(0.0)
        pwm_b.reset(0.0)
        state = plant.state_vector
        packed, step_s = plant.packed_parameters, plant.parameters.integration_step_s
        sensor_t = (
            np.arange(int(math.floor(duration_s * sensors.sample_rate_hz + 1e-9)) + 1)
            / sensors.sample_rate_hz
        )
        control_t = (
            np.arange(int(math.floor(duration_s / self.control_period_s + 1e-9)) + 1)
            * self.control_period_s
        )
        sampled = np.empty((sensor_t.size, 5))
        readings = np.empty((sensor_t.size, 3))
        valid = np.ones((sensor_t.size, 3), dtype=bool)
        latest_valid = [0.0, 0.0, 0.0]
        control: list[tuple[float, float, float, float]] = []
        reference_value = self.reference.value
        controller_update = self.controller.update if self.controller is not None else None
        open_loop_law = self.open_loop_law
        edges_a: list[tuple[float, bool]] = []
        edges_b: list[tuple[float, bool]] = []
        gate_a = gate_b = False
        i_sensor = i_control = 0
        t_plant = 0.0
        first_window = True
        while True:
            horizon = min(pwm_a.next_period_start_s, pwm_b.next_period_start_s)
            while fault_times and fault_times[0] <= t_plant + SIMULTANEOUS_S:
                fault_times.pop(0)
                plant.set_parameters(apply_plant_faults(nominal, self.faults, t_plant))
            window_end = min(horizon, duration_s, fault_times[0] if fault_times else math.inf)
            # the rig was at rest under control before t = 0: the samples at t = 0 precede the
            # first latch
            include_end = first_window and window_end <= t_plant
            first_window = False
            # edges strictly before the horizon: the latch at the horizon waits for the controller
            at_period_start = window_end == horizon
            before = math.nextafter(window_end, -math.inf) if at_period_start else window_end
            new_a = pwm_a.advance(before) if before >= pwm_a.t_now_s else []
            new_b = pwm_b.advance(before) if before >= pwm_b.t_now_s else []
            edges_a += new_a
            edges_b += new_b
            ends, gates_a, gates_b, gate_a_end, gate_b_end = _gate_segments(
                t_plant, window_end, gate_a, gate_b, new_a, new_b
            )
            # apply edges exactly at t_plant (period-start edges) before integrating
            # a sample within SIMULTANEOUS_S of the period start belongs to it
            # (float times of k * period)
            edge = window_end + SIMULTANEOUS_S if include_end else window_end - SIMULTANEOUS_S
            j_end = int(np.searchsorted(sensor_t, edge, side='left'))
            if window_end >= duration_s:
                j_end = sensor_t.size
            if j_end > i_sensor or window_end > t_plant:
                advance_sampled(
                    state,
                    packed,
                    ends,
                    gates_a,
                    gates_b,
                    sensor_t[i_sensor:j_end],
                    step_s,
                    sampled[i_sensor:j_end],
                )
                t_plant = window_end
            gate_a, gate_b = gate_a_end, gate_b_end
            block = sampled[i_sensor:j_end]
            times_block = sensor_t[i_sensor:j_end]
            for column, (channel, sensor, source) in enumerate(
                (
                    ('position', sensors.position, 0),
                    ('pressure_a', sensors.pressure_a, 2),
                    ('pressure_b', sensors.pressure_b, 3),
                )
            ):
                values = sensor.read_block(block[:, source])
                if self.sensor_faults.faults:
                    values, valid[i_sensor:j_end, column] = self.sensor_faults.apply(
                        channel, times_block, values
                    )
                readings[i_sensor:j_end, column] = values
            # controller samples in [t_start, window_end): each sees the latest reading at or
            # before it
            k_end = int(np.searchsorted(control_t, edge, side='left'))
            if window_end >= duration_s:
                k_end = control_t.size
            if k_end > i_control:
                times = control_t[i_control:k_end]
                if self.sensor_faults.faults:
                    # the controller keeps the last reading that was published
                    values = []
                    for t_c in times.tolist():
                        j_last = (
                            int(np.searchsorted(sensor_t, t_c + SIMULTANEOUS_S, side='right')) - 1
                        )
                        for column in range(3):
                            if valid[j_last, column]:
                                latest_valid[column] = readings[j_last, column]
                        values.append(tuple(latest_valid))
                else:
                    latest = np.searchsorted(sensor_t, times + SIMULTANEOUS_S, side='right') - 1
                    values = readings[latest].tolist()
                dt = self.control_period_s
                for t_c, (position, pressure_a, pressure_b) in zip(
                    times.tolist(), values, strict=True
                ):
                    r = reference_value(t_c)
                    if controller_update is not None:
                        u, duty_a, duty_b = controller_update(
                            r, position, pressure_a, pressure_b, dt if control else 0.0
                        )
                    else:
                        u = min(1.0, max(-1.0, r))
                        duty_a, duty_b = open_loop_law(u)  # type: ignore[misc]
                    control.append((r, u, duty_a, duty_b))
                pwm_a.set_duty_cycle(duty_a)
                pwm_b.set_duty_cycle(duty_b)
            i_sensor, i_control = j_end, k_end
            if progress is not None:
                progress(window_end)
            if window_end >= duration_s:
                break
            if not at_period_start:
                continue
            # latch the period starting at the horizon (its start edges included)
            for t_edge, gate in pwm_a.advance(horizon):
                edges_a.append((t_edge, gate))
                gate_a = gate
            for t_edge, gate in pwm_b.advance(horizon):
                edges_b.append((t_edge, gate))
                gate_b = gate
        outputs = np.array(control)
        plant.set_parameters(nominal)
        return LoopRecord(
            sensor_time_s=sensor_t,
            encoder_position_m=readings[:, 0].copy(),
            pressure_a_pa=readings[:, 1].copy(),
            pressure_b_pa=readings[:, 2].copy(),
            piston_position_m=sampled[:, 0].copy(),
            piston_velocity_m_per_s=sampled[:, 1].copy(),
            piston_force_n=sampled[:, 4].copy(),
            control_time_s=control_t,
            setpoint=outputs[:, 0].copy(),
            control_effort=outputs[:, 1].copy(),
            duty_a=outputs[:, 2].copy(),
            duty_b=outputs[:, 3].copy(),
            reading_valid=valid,
            gate_a_edges=edges_a,
            gate_b_edges=edges_b,
            supply_pressure_pa=plant.parameters.supply_pressure_pa,
            air_consumption_kg=plant.state().supply_air_mass_kg,
        )
