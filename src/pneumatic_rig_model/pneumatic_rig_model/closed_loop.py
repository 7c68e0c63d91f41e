"""The whole loop in the core alone, no middleware: the node graph's timeline, event by event.

Reference -> controller -> PWM -> plant -> sensors, as the four nodes run them under the
lockstep clock owner (``pneumatic-rig run --in-process``), with the same core objects called
in the same order on the same integer-nanosecond instants, so that a run gives the same
messages, value for value, as the node graph (one core, two transports; the test
``test/test_modes_agree.py`` holds them to it):

* time is integer nanoseconds from 0; a timer of period ``T`` [s] ticks every
  ``int(T * 1e9)`` ns from ``int(T * 1e9)`` on (as rclpy's ``create_timer``);
* plant (``plant_simulator``): a tick integrates from the last instant to now
  (``PlantArray.advance((now - last) * 1e-9)``, faults switched exactly at their
  nanosecond instants on the way) and publishes the sensors stamped now; a gate that changes
  first integrates up to now, then switches: at the (ns-rounded-up) instant the driver
  publishes it;
* reference: a tick evaluates the profile at now and publishes it if it changed, or at least
  every ``repeat_period_s``;
* controller: sensor-triggered on a grid of its sample period (:func:`next_sample_due`), or on
  a timer; the setpoint is the latest received strictly before the sample; no command before
  the first setpoint;
* valve driver: a duty command advances that valve's PWM to now (edges due up to now with the
  duty latched before), then writes the duty register; each valve's next edge is a timer
  re-armed at ``ceil((edge - now) * 1e9)`` ns from now; both gates' state is published at the
  first command and at a fail-safe (``command_timeout_s`` without a command);
* at one instant the timers run in the node graph's order: reference, plant, controller,
  driver (edge a, edge b, watchdog); a message is handled at the instant it is published.

One engine runs this timeline: the compiled kernel (:mod:`.closed_loop_kernel`), which calls
the same compiled steps the nodes call through the core objects (the PID's
:func:`~.pid.pid_update`, the PWM steps of :mod:`.pwm`, the plant's ``advance``, the sensor
faults' :func:`~.faults.sensor_fault_reading`), so each of them has one implementation. The
kernel takes the reference values, the sensor noise (and the sensor faults' noise) and the
plant parameters after each fault change precomputed (the noise is drawn for every plant tick
of the run: a run whose plant fails early leaves the noise generators further on than the
node does; a run starts them again from the seed either way). A run works on the loop's own
objects: the PID's and the PWMs' state arrays, the sensor filters and the plant state carry on
from one run to the next as they would in the nodes.

Where the node graph differs, on purpose, from a loop without middleware: nothing. What the
two bags still differ in is transport, not behaviour: ``/clock`` (the clock owner publishes
every instant any timer was due; a ``simulate`` bag has one per sensor sample) and the
valve-spool joints of ``piston/state`` (docs/ARCHITECTURE.md, "Three modes, one rig").
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from . import closed_loop_kernel as kernel
from .closed_loop_kernel import GRID_SETTLE_SAMPLES, MAX_EDGES_PER_CALLBACK
from .controller import RigController
from .duty_cycle import (
    IPA_LAW,
    LASHIP_LAW,
    SYMMETRIC_LAW,
    ipa_duty_cycles,
    laship_duty_cycles,
    symmetric_duty_cycles,
)
from .faults import CHANNELS, PLANT_FAULTS, Fault, SensorFaults, apply_plant_faults
from .modes import CONTROLLER_MODES, MEASURED_CHANNELS
from .pid import Pid
from .plant import (
    S_SUPPLY_MASS,
    Plant,
    PlantArray,
    pack_parameters,
)
from .plant_parameters import PlantParameters
from .pwm import Pwm
from .reference import MultiStep, Profile, Step
from .sensors import FilteredTransducer, QuantisingEncoder, SensorSuite

__all__ = [
    'CHANNELS',
    'GRID_SETTLE_SAMPLES',
    'MAX_EDGES_PER_CALLBACK',
    'ClosedLoop',
    'LoopRecord',
    'SampleGrid',
    'read_sensors',
    'timer_period_ns',
]

VALVES = ('a', 'b')
_LAW_CODES = {
    laship_duty_cycles: LASHIP_LAW,
    ipa_duty_cycles: IPA_LAW,
    symmetric_duty_cycles: SYMMETRIC_LAW,
}


def timer_period_ns(period_s: float) -> int:
    """A timer's period [ns] for ``period_s`` [s], as rclpy's ``Node.create_timer`` takes it."""
    return int(float(period_s) * 1e9)


def read_sensors(
    sensors: SensorSuite,
    faults: SensorFaults,
    faulted: tuple[str, ...],
    t_s: float,
    x: float,
    pa: float,
    pb: float,
) -> tuple[list[float], list[bool]]:
    """One sample of the channels (:data:`CHANNELS`): the plant node's read.

    The sensors read the position ``x`` [m] and the pressures ``pa``, ``pb`` [Pa]; the
    faults of the ``faulted`` channels apply at ``t_s`` [s] (the faults' time), as the
    compiled loop applies them. Returns the readings and whether each is valid (published).
    """
    readings = [sensors.position.read(x), sensors.pressure_a.read(pa), sensors.pressure_b.read(pb)]
    valid = [True, True, True]
    if faulted:
        channels = [CHANNELS.index(channel) for channel in faulted]
        draws = faults.noise_draws(np.array([t_s]), channels)[0]
        for c in channels:
            readings[c], valid[c] = faults.reading(t_s, c, readings[c], draws)
    return readings, valid


class SampleGrid:
    """The sample grid of a sensor-triggered controller (integer ns), shared with the node.

    The grid is placed half a period before the first reading and, during the first
    ``GRID_SETTLE_SAMPLES`` samples, moved earlier to a reading that comes earlier in its slot
    (:func:`~.closed_loop_kernel.grid_place`, which the compiled loop calls too).
    """

    __slots__ = ('period_ns', 'state')

    def __init__(self, period_ns: int) -> None:
        self.period_ns = int(period_ns)
        #: The grid's state (int64, layout ``closed_loop_kernel.GRID_*``).
        self.state = np.zeros(kernel.GRID_SIZE, dtype=np.int64)

    @property
    def next_due_ns(self) -> int:
        """The next grid instant [ns] a reading must reach for a sample (0 before the first)."""
        return int(self.state[kernel.GRID_NEXT_DUE])

    def restart(self) -> None:
        self.state[:] = 0

    def place(self, t_ns: int) -> None:
        """A sample at ``t_ns`` [ns]: the grid and the next due instant from it."""
        kernel.grid_place(self.state, int(t_ns), self.period_ns)

    def load_kernels(self) -> None:
        """Load (or compile) the compiled placement now, on a scratch grid (this one does not
        change): for a node, before its first sample."""
        kernel.grid_place(np.zeros_like(self.state), self.period_ns, self.period_ns)


@dataclass
class LoopRecord:
    """What the loop published, per topic: times [ns] and SI values, in publication order."""

    sensor_time_ns: np.ndarray
    encoder_position_m: np.ndarray
    pressure_a_pa: np.ndarray
    pressure_b_pa: np.ndarray
    reading_valid: np.ndarray  # (n, 3) bool: position, pressure a, pressure b published
    supply_pressure_pa: np.ndarray
    piston_position_m: np.ndarray
    piston_velocity_m_per_s: np.ndarray
    piston_force_n: np.ndarray
    setpoint_time_ns: np.ndarray
    setpoint: np.ndarray
    control_time_ns: np.ndarray
    control_effort: np.ndarray
    duty_a: np.ndarray
    duty_b: np.ndarray
    #: every gate message (time [ns], state): edges, and both states at the driver's first
    #: command and at a fail-safe
    gate_a: list[tuple[int, bool]] = field(default_factory=list)
    gate_b: list[tuple[int, bool]] = field(default_factory=list)
    #: the instants [ns] at which some timer of the graph was due (the clock owner's /clock)
    instants_ns: np.ndarray | None = None
    air_consumption_kg: float = 0.0
    fault_events: list[dict] = field(default_factory=list)


@dataclass(kw_only=True, eq=False)
class ClosedLoop:
    """Run a rig as its node graph does (see the module docstring).

    ``controller=None`` is open loop (``u`` = the setpoint, clipped to [-1, 1], through
    ``open_loop_law``). The timing arguments are the nodes' parameters: ``control_period_s``
    (controller ``sample_period_s``), ``trigger``, ``reading_timeout_s``; ``reference_rate_hz``
    and ``reference_repeat_s`` (reference ``publish_rate_hz``, ``repeat_period_s``);
    ``command_timeout_s`` (valve driver); ``setpoint_range`` (the setpoints the controller
    accepts, inclusive); the sensor rate is ``sensors.sample_rate_hz`` (plant
    ``publish_rate_hz``).
    """

    plant: Plant
    sensors: SensorSuite
    controller: RigController | None
    pwm_a: Pwm
    pwm_b: Pwm
    reference: Profile
    control_period_s: float
    open_loop_law: Callable[[float], tuple[float, float]] | None = None
    faults: Sequence[Fault] = ()
    trigger: str = 'sensor'
    reading_timeout_s: float = 0.1
    reference_rate_hz: float = 1000.0
    reference_repeat_s: float = 0.1
    command_timeout_s: float = 0.5
    setpoint_range: tuple[float, float] = (-math.inf, math.inf)

    def __post_init__(self) -> None:
        if self.controller is None and self.open_loop_law is None:
            raise ValueError('open loop needs open_loop_law (a duty-cycle law)')
        if self.trigger not in ('sensor', 'timer'):
            raise ValueError(f"trigger must be 'sensor' or 'timer', got {self.trigger!r}")
        _check_parts(self.sensors, self.controller, (self.pwm_a, self.pwm_b), self.open_loop_law)
        self.faults = list(self.faults)

    def run(
        self, duration_s: float, *, progress: Callable[[float], None] | None = None
    ) -> LoopRecord:
        """Simulate ``duration_s`` [s] from the plant's initial state.

        ``progress(t_s)`` is called about every 50 ms of simulated time.
        """
        return _Run(self).run(round(duration_s * 1e9), progress)


def _check_parts(
    sensors: SensorSuite,
    controller: RigController | None,
    pwms: tuple[Pwm, Pwm],
    open_loop_law: Callable[[float], tuple[float, float]] | None,
) -> None:
    """The loop's parts are the core's own (what the compiled timeline runs), else
    ``TypeError``."""
    if type(sensors.position) not in (QuantisingEncoder, FilteredTransducer) or any(
        type(t) is not FilteredTransducer for t in (sensors.pressure_a, sensors.pressure_b)
    ):
        raise TypeError(
            'sensors: expected a QuantisingEncoder or FilteredTransducer position '
            'sensor and FilteredTransducer pressure sensors'
        )
    if any(type(p) is not Pwm for p in pwms):
        raise TypeError('pwm_a, pwm_b: expected Pwm generators')
    if controller is None:
        if open_loop_law not in _LAW_CODES:
            raise TypeError('open_loop_law: expected one of the named duty-cycle laws')
    elif (
        type(controller) is not RigController
        or type(controller.pid) is not Pid
        or controller._law not in _LAW_CODES
        or controller.mode not in ('position', 'force')
    ):
        raise TypeError(
            'controller: expected a RigController with its Pid and a named duty-cycle law'
        )


class _Run:
    """One run of a :class:`ClosedLoop` on the compiled timeline: what the four nodes start
    from, the kernel's inputs, and the record of what they published."""

    def __init__(self, loop: ClosedLoop) -> None:
        self.loop = loop
        nominal = loop.plant.parameters
        self.nominal = nominal
        self.faults = loop.faults
        # -- plant (as plant_simulator with one cylinder, origin 0) --
        self.array = PlantArray([nominal])
        self.states = self.array.states
        self.fault_ns = [
            (round(f.start_s * 1e9), None if math.isinf(f.end_s) else round(f.end_s * 1e9))
            for f in self.faults
        ]
        self.changes_ns = sorted(
            {t for pair in self.fault_ns for t in pair if t is not None and t > 0}
        )
        self.active, self.fault_events, self.active_plant, parameters = self.fault_step(
            0, (), (), force=True
        )
        if parameters is not None:
            self.array.plants[0].set_parameters(parameters)
        self.array.reset()
        sensors = loop.sensors
        sensors.reset()
        self.sensors = sensors
        pitch = getattr(sensors.position, 'pitch_m', 0.0)
        self.sensor_faults = SensorFaults(self.faults, seed=sensors.seed, encoder_pitch_m=pitch)
        # -- controller --
        self.core = loop.controller
        if self.core is not None:
            self.core.reset()
        self.mode = 'open_loop' if self.core is None else self.core.mode
        self.period_ns = round(loop.control_period_s * 1e9)
        self.period_s = self.period_ns * 1e-9
        # -- valve driver --
        self.pwm = {'a': loop.pwm_a, 'b': loop.pwm_b}
        for pwm in self.pwm.values():
            pwm.reset(0.0)

    def fault_step(
        self, t_ns: int, active: tuple[int, ...], active_plant: tuple[int, ...], *, force: bool
    ) -> tuple[tuple[int, ...], list[dict], tuple[int, ...], PlantParameters | None]:
        """The faults at ``t_ns`` after ``active`` / ``active_plant``: the new active set, its
        fault events, the active plant faults and the plant parameters if they change."""
        now_active = tuple(
            k
            for k, (start, end) in enumerate(self.fault_ns)
            if start <= t_ns and (end is None or t_ns < end)
        )
        events = []
        if now_active != active:
            for k in sorted(set(now_active) ^ set(active)):
                f = self.faults[k]
                events.append(
                    {
                        't_s': t_ns / 1e9,
                        'event': 'start' if k in now_active else 'end',
                        'kind': f.kind,
                        'target': f.target,
                        'value': f.value,
                    }
                )
        plant_active = tuple(k for k in now_active if self.faults[k].kind in PLANT_FAULTS)
        if plant_active == active_plant and not force:
            return now_active, events, active_plant, None
        always = [
            dataclasses.replace(self.faults[k], start_s=0.0, end_s=math.inf) for k in plant_active
        ]
        return now_active, events, plant_active, apply_plant_faults(self.nominal, always, 0.0)

    def _fault_schedule(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[list[dict]]]:
        """Each fault change instant, the packed plant parameters and supply pressure from it
        on, and its fault events (as the plant node applies them)."""
        active, active_plant = self.active, self.active_plant
        parameters = self.array.plants[0].parameters
        packed = self.array.packed[0].copy()
        rows, supplies, events = [], [], []
        for t_change in self.changes_ns:
            active, new_events, active_plant, changed = self.fault_step(
                t_change, active, active_plant, force=False
            )
            if changed is not None:
                parameters = changed
                packed = pack_parameters(parameters)
            rows.append(packed)
            supplies.append(float(parameters.supply_pressure_pa))
            events.append(new_events)
        width = self.array.packed.shape[1]
        table = np.array(rows, dtype=np.float64).reshape(len(rows), width)
        return (
            np.array(self.changes_ns, dtype=np.int64),
            table,
            np.array(supplies, dtype=np.float64),
            events,
        )

    def _reference_values(self, period_ns: int, end_ns: int) -> np.ndarray:
        """The profile at every reference tick up to ``end_ns``, as ``reference_tick``
        evaluates it."""
        count = end_ns // period_ns
        t_s = np.arange(1, count + 1, dtype=np.int64) * period_ns * 1e-9
        reference = self.loop.reference
        if type(reference) in (Step, MultiStep):  # selections of stored values: exact
            return np.asarray(reference.values(t_s), dtype=np.float64)
        value = reference.value
        return np.array([value(t) for t in t_s.tolist()], dtype=np.float64)

    @staticmethod
    def _filter_arrays(sensor: object) -> tuple[np.ndarray, ...]:
        if isinstance(sensor, FilteredTransducer) and sensor.filtered:
            z = np.zeros(len(sensor._b) - 1)
            if sensor._z is not None:
                z[:] = sensor._z
            return (
                np.ascontiguousarray(sensor._b),
                np.ascontiguousarray(sensor._a),
                z,
                np.ascontiguousarray(sensor._steady_state, dtype=np.float64),
            )
        dummy = np.zeros(2)
        return dummy, dummy, np.zeros(1), np.zeros(1)

    def run(self, end_ns: int, progress: Callable[[float], None] | None) -> LoopRecord:
        """Run the timeline up to ``end_ns`` [ns] (:mod:`.closed_loop_kernel`)."""
        k = kernel
        loop, sensors = self.loop, self.sensors
        plant_period = timer_period_ns(1.0 / sensors.sample_rate_hz)
        reference_period = timer_period_ns(1.0 / loop.reference_rate_hz)
        control_period = timer_period_ns(self.period_s) if loop.trigger == 'timer' else k.NONE_NS
        changes, table, supplies, change_events = self._fault_schedule()
        ref_values = self._reference_values(reference_period, end_ns)
        reads = end_ns // plant_period
        noises = []
        for sensor in (sensors.position, sensors.pressure_a, sensors.pressure_b):
            if isinstance(sensor, FilteredTransducer):
                noises.append(np.ascontiguousarray(sensor._noise_block(reads), dtype=np.float64))
            else:
                noises.append(np.zeros(1))
        filters = [
            self._filter_arrays(t)
            for t in (sensors.position, sensors.pressure_a, sensors.pressure_b)
        ]
        st = np.zeros(k.INT_STATE_SIZE, dtype=np.int64)
        fs = np.zeros(k.FLOAT_STATE_SIZE, dtype=np.float64)
        pwm = np.stack([self.pwm[valve].state for valve in VALVES])
        # -- the nodes at the start (the kernel's zeros: no reading, setpoint, sample yet) --
        st[k.I_NEXT_PLANT] = plant_period
        st[k.I_NEXT_REF] = reference_period
        st[k.I_NEXT_CTRL] = control_period
        st[k.I_X_NS] = st[k.I_PA_NS] = st[k.I_PB_NS] = -1
        st[k.I_EDGE_DUE] = st[k.I_EDGE_DUE + 1] = k.NONE_NS
        st[k.I_WATCHDOG_DUE] = timer_period_ns(loop.command_timeout_s)
        st[k.C_PLANT_PERIOD] = plant_period
        st[k.C_REF_PERIOD] = reference_period
        st[k.C_CTRL_PERIOD] = control_period
        st[k.C_REPEAT_NS] = int(loop.reference_repeat_s * 1e9)
        st[k.C_PERIOD_NS] = self.period_ns
        st[k.C_TIMEOUT_NS] = round(loop.reading_timeout_s * 1e9)
        st[k.C_COMMAND_TIMEOUT_NS] = round(loop.command_timeout_s * 1e9)
        st[k.C_TRIGGER] = 0 if loop.trigger == 'sensor' else 1
        st[k.C_MODE] = CONTROLLER_MODES.index(self.mode)  # the kernel's numbering
        core = self.core
        law = loop.open_loop_law if core is None else core._law
        st[k.C_LAW] = _LAW_CODES[law]
        position = sensors.position
        st[k.C_POSITION_KIND] = 0 if isinstance(position, QuantisingEncoder) else 1
        for which, sensor in enumerate((position, sensors.pressure_a, sensors.pressure_b)):
            filtered = isinstance(sensor, FilteredTransducer) and sensor.filtered
            st[k.C_FILTERED + which] = int(filtered)
            st[k.I_ZINIT + which] = int(filtered and sensor._z is not None)
        fs[k.F_SUPPLY] = float(self.array.plants[0].parameters.supply_pressure_pa)
        fs[k.G_PERIOD_S] = self.period_s
        fs[k.G_SP_LOW], fs[k.G_SP_HIGH] = (float(v) for v in loop.setpoint_range)
        fs[k.G_PITCH] = position.pitch_m if isinstance(position, QuantisingEncoder) else 1.0
        fs[k.G_STEP_S] = self.array.step_s
        if core is not None:
            pid = core.pid
            fs[k.F_PID : k.G_PID] = pid.state
            fs[k.G_PID :] = pid.coefficients
            params = core.parameters
            fs[k.G_AREA_A], fs[k.G_AREA_B] = params.area_a_m2, params.area_b_m2
            fs[k.G_AMBIENT] = params.ambient_pressure_pa
            fs[k.F_LAST_U], fs[k.F_LAST_DA], fs[k.F_LAST_DB] = core.last_output
        faults = self.sensor_faults
        faulted = np.array(faults.faulted_channels, dtype=np.int64)
        read_times = np.arange(1, reads + 1, dtype=np.int64) * plant_period / 1e9
        fault_draws = faults.noise_draws(read_times)
        # -- buffers (grown when the kernel says FULL) --
        ticks = reads + 2
        controls = 0 if control_period == k.NONE_NS else end_ns // control_period
        setpoints = end_ns // reference_period + 2
        outputs = len(MEASURED_CHANNELS[self.mode]) * ticks + controls + 4
        # in the kernel's order: samples (times, values, valid), setpoints (times, values),
        # outputs (times, values), gates (times, states), instants
        published = [
            np.zeros(ticks, dtype=np.int64),
            np.zeros((ticks, 7)),
            np.zeros((ticks, 3), dtype=np.bool_),
            np.zeros(setpoints, dtype=np.int64),
            np.zeros(setpoints),
            np.zeros(outputs, dtype=np.int64),
            np.zeros((outputs, 3)),
            np.zeros((2, 1024), dtype=np.int64),
            np.zeros((2, 1024), dtype=np.bool_),
            np.zeros(ticks + setpoints + controls + 2048, dtype=np.int64),
        ]
        s, pr = self.states[0], self.array.packed[0]
        stop_ns = end_ns if progress is None else 0
        while True:
            status = k.run_timeline(
                end_ns, stop_ns, st, fs, pwm, s, pr, changes, table, supplies, ref_values,
                *noises, *filters[0], *filters[1], *filters[2],
                faulted, faults.kinds, faults.channels, faults.starts, faults.ends, faults.values,
                faults.encoder_pitch_m, fault_draws, faults.last, faults.has_last,
                *published,
            )  # fmt: skip
            if status == k.DONE:
                break
            if status == k.STOPPED:
                progress(int(st[k.I_LAST_INSTANT]) / 1e9)
                stop_ns += 50_000_000
                continue
            # the gate buffers grow along their second axis (one row per valve)
            published = [
                _grown(array, axis=1 if i in (7, 8) else 0) for i, array in enumerate(published)
            ]
        if progress is not None:
            progress(end_ns / 1e9)
        # -- state out --
        for new_events in change_events[: int(st[k.I_CHANGE])]:
            self.fault_events.extend(new_events)
        for which, sensor in enumerate((position, sensors.pressure_a, sensors.pressure_b)):
            if isinstance(sensor, FilteredTransducer) and sensor.filtered:
                sensor._z = filters[which][2].copy() if st[k.I_ZINIT + which] else None
        if core is not None:
            core.pid.state[:] = fs[k.F_PID : k.G_PID]
            core.last_output = (
                float(fs[k.F_LAST_U]),
                float(fs[k.F_LAST_DA]),
                float(fs[k.F_LAST_DB]),
            )
        for v, valve in enumerate(VALVES):
            self.pwm[valve].state[:] = pwm[v]
        return self._record(st, published, end_ns)

    def _record(self, st: np.ndarray, published: list[np.ndarray], end_ns: int) -> LoopRecord:
        """The :class:`LoopRecord` of the kernel's buffers ``published`` (its order)."""
        k = kernel
        sample_t, sample_f, sample_valid, setpoint_t, setpoint_v = published[:5]
        out_t, out_f, gate_t, gate_v, instants = published[5:]
        instants_ns = np.concatenate(([0], instants[: int(st[k.I_N_INSTANTS])]))
        if instants_ns[-1] < end_ns:
            instants_ns = np.append(instants_ns, end_ns)
        n = int(st[k.I_N_SAMPLES])
        m = int(st[k.I_N_OUTPUTS])
        q = int(st[k.I_N_SETPOINTS])
        f = sample_f[:n]
        gates = [
            list(
                zip(
                    gate_t[v, : st[k.I_N_GATE + v]].tolist(),
                    gate_v[v, : st[k.I_N_GATE + v]].tolist(),
                    strict=True,
                )
            )
            for v in range(2)
        ]
        self.loop.plant.state_vector[:] = self.states[0]
        self.loop.plant.set_parameters(self.nominal)
        return LoopRecord(
            sensor_time_ns=sample_t[:n].copy(),
            encoder_position_m=f[:, 0].copy(),
            pressure_a_pa=f[:, 1].copy(),
            pressure_b_pa=f[:, 2].copy(),
            reading_valid=sample_valid[:n].copy(),
            supply_pressure_pa=f[:, 3].copy(),
            piston_position_m=f[:, 4].copy(),
            piston_velocity_m_per_s=f[:, 5].copy(),
            piston_force_n=f[:, 6].copy(),
            setpoint_time_ns=setpoint_t[:q].copy(),
            setpoint=setpoint_v[:q].copy(),
            control_time_ns=out_t[:m].copy(),
            control_effort=out_f[:m, 0].copy(),
            duty_a=out_f[:m, 1].copy(),
            duty_b=out_f[:m, 2].copy(),
            gate_a=gates[0],
            gate_b=gates[1],
            instants_ns=instants_ns.astype(np.int64),
            air_consumption_kg=float(self.states[0, S_SUPPLY_MASS]),
            fault_events=self.fault_events,
        )


def _grown(array: np.ndarray, axis: int = 0) -> np.ndarray:
    """``array`` with its length along ``axis`` doubled (zeros appended)."""
    shape = list(array.shape)
    shape[axis] = array.shape[axis]
    return np.concatenate((array, np.zeros(shape, dtype=array.dtype)), axis=axis)
