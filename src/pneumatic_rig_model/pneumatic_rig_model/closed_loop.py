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

from .controller import RigController
from .faults import PLANT_FAULTS, SENSOR_FAULTS, Fault, SensorFaults, apply_plant_faults
from .plant import (
    S_FORCE,
    S_POSITION,
    S_PRESSURE_A,
    S_PRESSURE_B,
    S_SUPPLY_MASS,
    S_VELOCITY,
    Plant,
    PlantArray,
)
from .pwm import Pwm
from .reference import Profile
from .sensors import SensorSuite

#: Samples after a (re)start during which the controller's sample grid may still move earlier
#: (the controller node's ``trigger: sensor``).
GRID_SETTLE_SAMPLES = 20
#: The most gate edges one valve driver callback publishes per valve: a callback at most a period
#: after the valve's next edge (later ones resume) sees at most three.
MAX_EDGES_PER_CALLBACK = 3
CHANNELS = ('position', 'pressure_a', 'pressure_b')
VALVES = ('a', 'b')


def timer_period_ns(period_s: float) -> int:
    """A timer's period [ns] for ``period_s`` [s], as rclpy's ``Node.create_timer`` takes it."""
    return int(float(period_s) * 1e9)


@dataclass
class SampleGrid:
    """The sample grid of a sensor-triggered controller (integer ns), shared with the node.

    The grid is placed half a period before the first reading and, during the first
    ``GRID_SETTLE_SAMPLES`` samples, moved earlier to a reading that comes earlier in its slot.
    """

    period_ns: int
    origin_ns: int | None = None
    samples: int = 0
    next_due_ns: int = 0

    def restart(self) -> None:
        self.origin_ns = None
        self.samples = 0
        self.next_due_ns = 0

    def place(self, t_ns: int) -> None:
        """A sample at ``t_ns``: the grid and the next due instant from it."""
        period = self.period_ns
        if self.origin_ns is None:
            self.origin_ns = t_ns - period // 2
        origin = self.origin_ns
        if self.samples < GRID_SETTLE_SAMPLES:
            self.samples += 1
            phase = (t_ns - origin) % period
            # earlier in its slot than the first reading: that one came late
            if phase < period // 2:
                origin = self.origin_ns = origin - (period // 2 - phase)
        slot = (t_ns - origin) // period
        self.next_due_ns = origin + (slot + 1) * period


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
        trigger: str = 'sensor',
        reading_timeout_s: float = 0.1,
        reference_rate_hz: float = 1000.0,
        reference_repeat_s: float = 0.1,
        command_timeout_s: float = 0.5,
        setpoint_range: tuple[float, float] = (-math.inf, math.inf),
    ) -> None:
        if controller is None and open_loop_law is None:
            raise ValueError('open loop needs open_loop_law (a duty-cycle law)')
        if trigger not in ('sensor', 'timer'):
            raise ValueError(f"trigger must be 'sensor' or 'timer', got {trigger!r}")
        self.plant = plant
        self.sensors = sensors
        self.controller = controller
        self.open_loop_law = open_loop_law
        self.pwm_a = pwm_a
        self.pwm_b = pwm_b
        self.reference = reference
        self.control_period_s = control_period_s
        self.faults = list(faults)
        self.trigger = trigger
        self.reading_timeout_s = reading_timeout_s
        self.reference_rate_hz = reference_rate_hz
        self.reference_repeat_s = reference_repeat_s
        self.command_timeout_s = command_timeout_s
        self.setpoint_range = setpoint_range

    def run(
        self, duration_s: float, *, progress: Callable[[float], None] | None = None
    ) -> LoopRecord:
        """Simulate ``duration_s`` [s] from the plant's initial state.

        ``progress(t_s)`` is called about every 50 ms of simulated time.
        """
        return _Run(self).run(round(duration_s * 1e9), progress)


class _Run:
    """One run of a :class:`ClosedLoop`: the four nodes' state and callbacks, ROS-free."""

    def __init__(self, loop: ClosedLoop) -> None:
        self.loop = loop
        nominal = loop.plant.parameters
        self.nominal = nominal
        self.faults = loop.faults
        # -- plant (as plant_simulator with one cylinder, origin 0) --
        self.array = PlantArray([nominal])
        self.states = self.array.states
        self.gates = self.array.gates
        self.last_ns = 0
        self.fault_ns = [
            (round(f.start_s * 1e9), None if math.isinf(f.end_s) else round(f.end_s * 1e9))
            for f in self.faults
        ]
        self.changes_ns = sorted(
            {t for pair in self.fault_ns for t in pair if t is not None and t > 0}
        )
        self.active: tuple[int, ...] = ()
        self.active_plant: tuple[int, ...] = ()
        self.fault_events: list[dict] = []
        sensors = loop.sensors
        sensors.reset()
        self.sensors = sensors
        self.faulted = tuple(
            c
            for c in CHANNELS
            if any(f.kind in SENSOR_FAULTS and f.target == c for f in self.faults)
        )
        pitch = getattr(sensors.position, 'pitch_m', 0.0)
        self.sensor_faults = (
            SensorFaults(self.faults, seed=sensors.seed, encoder_pitch_m=pitch)
            if self.faulted
            else None
        )
        self.apply_faults(0, force=True)
        self.array.reset()
        self.failed = False
        # -- reference --
        self.ref_last: float | None = None
        self.ref_last_ns = 0
        self.repeat_ns = int(loop.reference_repeat_s * 1e9)
        # -- controller --
        self.core = loop.controller
        if self.core is not None:
            self.core.reset()
        self.mode = 'open_loop' if self.core is None else self.core.mode
        period_ns = round(loop.control_period_s * 1e9)
        self.period_ns = period_ns
        self.period_s = period_ns * 1e-9
        self.grid = SampleGrid(period_ns)
        self.timeout_ns = round(loop.reading_timeout_s * 1e9)
        self.x = self.pa = self.pb = 0.0
        self.x_ns = self.pa_ns = self.pb_ns = -1
        self.sp: float | None = None
        self.sp_prev: float | None = None
        self.sp_ns = 0
        self.last_sample_ns: int | None = None
        # -- valve driver --
        self.pwm = {'a': loop.pwm_a, 'b': loop.pwm_b}
        for pwm in self.pwm.values():
            pwm.reset(0.0)
        self.command_timeout_ns = round(loop.command_timeout_s * 1e9)
        self.commanded_ns = {v: 0 for v in VALVES}
        self.commanded = {v: False for v in VALVES}
        self.scheduled: dict[str, float | None] = {v: None for v in VALVES}
        self.edge_due: dict[str, int | None] = {v: None for v in VALVES}
        self.states_sent = False
        self.failsafe_active = False
        self.watchdog_due: int | None = timer_period_ns(loop.command_timeout_s)
        # -- what was published --
        self.samples: list[tuple] = []
        self.setpoints: list[tuple[int, float]] = []
        self.outputs: list[tuple[int, float, float, float]] = []
        self.gate_msgs: dict[str, list[tuple[int, bool]]] = {v: [] for v in VALVES}

    # -- plant -----------------------------------------------------------------------
    def apply_faults(self, t_ns: int, *, force: bool = False) -> None:
        active = tuple(
            k
            for k, (start, end) in enumerate(self.fault_ns)
            if start <= t_ns and (end is None or t_ns < end)
        )
        if active != self.active:
            for k in sorted(set(active) ^ set(self.active)):
                f = self.faults[k]
                self.fault_events.append(
                    {
                        't_s': t_ns / 1e9,
                        'event': 'start' if k in active else 'end',
                        'kind': f.kind,
                        'target': f.target,
                        'value': f.value,
                    }
                )
            self.active = active
        plant_active = tuple(k for k in active if self.faults[k].kind in PLANT_FAULTS)
        if plant_active == self.active_plant and not force:
            return
        self.active_plant = plant_active
        always = [
            dataclasses.replace(self.faults[k], start_s=0.0, end_s=math.inf) for k in plant_active
        ]
        parameters = apply_plant_faults(self.nominal, always, 0.0)
        for plant in self.array.plants:
            plant.set_parameters(parameters)

    def integrate(self, t_ns: int) -> None:
        if t_ns <= self.last_ns:
            return
        self.array.advance((t_ns - self.last_ns) * 1e-9)
        self.last_ns = t_ns

    def advance_to(self, now_ns: int) -> None:
        changes = self.changes_ns
        while changes and changes[0] <= now_ns:
            t_change = changes.pop(0)
            self.integrate(t_change)
            self.apply_faults(t_change)
        self.integrate(now_ns)

    def on_gate(self, valve: int, state: bool, now_ns: int) -> None:
        if bool(self.gates[0, valve]) == state:
            return
        if self.changes_ns and self.changes_ns[0] <= now_ns:
            self.advance_to(now_ns)
        else:
            self.integrate(now_ns)
        self.gates[0, valve] = state

    def plant_tick(self, now_ns: int) -> None:
        self.advance_to(now_ns)
        s = self.states[0].tolist()
        x, v, pa, pb = s[S_POSITION], s[S_VELOCITY], s[S_PRESSURE_A], s[S_PRESSURE_B]
        if not (math.isfinite(x) and math.isfinite(pa) and math.isfinite(pb)):
            self.failed = True  # the node stops publishing
            return
        sensors = self.sensors
        readings = [
            sensors.position.read(x),
            sensors.pressure_a.read(pa),
            sensors.pressure_b.read(pb),
        ]
        valid = [True, True, True]
        if self.faulted:
            t_s = np.array([now_ns / 1e9])
            for channel in self.faulted:
                column = CHANNELS.index(channel)
                value, ok = self.sensor_faults.apply(channel, t_s, np.array([readings[column]]))
                readings[column] = float(value[0])
                valid[column] = bool(ok[0])
        supply = float(self.array.plants[0].parameters.supply_pressure_pa)
        self.samples.append((now_ns, *readings, *valid, supply, x, v, s[S_FORCE]))
        # the controller's subscriptions
        if self.mode == 'force':
            if valid[1]:
                self.on_pressure(0, readings[1], now_ns)
            if valid[2]:
                self.on_pressure(1, readings[2], now_ns)
        elif valid[0]:
            self.on_encoder(readings[0], now_ns)

    # -- reference -------------------------------------------------------------------
    def reference_tick(self, now_ns: int) -> None:
        t_s = now_ns * 1e-9
        value = self.loop.reference.value(t_s if t_s > 0.0 else 0.0)
        if value != self.ref_last or now_ns - self.ref_last_ns >= self.repeat_ns:
            self.setpoints.append((now_ns, value))
            self.ref_last = value
            self.ref_last_ns = now_ns
            self.on_setpoint(value, now_ns)

    # -- controller ------------------------------------------------------------------
    def on_setpoint(self, value: float, now_ns: int) -> None:
        low, high = self.loop.setpoint_range
        if not (low <= value <= high) or not math.isfinite(value):
            return  # rejected, the last valid one kept
        self.sp_prev = self.sp
        self.sp = value
        self.sp_ns = now_ns

    def on_encoder(self, x: float, t_ns: int) -> None:
        if not math.isfinite(x) or t_ns < self.x_ns:
            return
        self.x, self.x_ns = x, t_ns
        if self.loop.trigger == 'sensor' and t_ns >= self.grid.next_due_ns:
            self.sample(t_ns, t_ns)

    def on_pressure(self, which: int, p: float, t_ns: int) -> None:
        if not math.isfinite(p) or t_ns < (self.pb_ns if which else self.pa_ns):
            return
        if which:
            self.pb, self.pb_ns = p, t_ns
        else:
            self.pa, self.pa_ns = p, t_ns
        if self.loop.trigger == 'sensor':
            t = min(self.pa_ns, self.pb_ns)
            if t >= self.grid.next_due_ns:
                self.sample(t, t_ns)

    def restart_controller(self) -> None:
        if self.core is not None:
            self.core.reset()
        self.grid.restart()
        self.last_sample_ns = None

    def sample(self, t_ns: int, now_ns: int) -> None:
        last = self.last_sample_ns
        if last is not None and t_ns - last > self.timeout_ns:
            self.restart_controller()
            last = None
        self.grid.place(t_ns)
        dt = self.period_s
        if last is not None:
            slots = round((t_ns - last) / self.period_ns)
            if slots > 1:
                dt = slots * self.period_s
        self.last_sample_ns = t_ns
        setpoint = self.sp if self.sp_ns < t_ns else self.sp_prev
        if setpoint is None:
            return
        if self.core is None:
            u = -1.0 if setpoint < -1.0 else (1.0 if setpoint > 1.0 else float(setpoint))
            duty_a, duty_b = self.loop.open_loop_law(u)  # type: ignore[misc]
        else:
            u, duty_a, duty_b = self.core.update(setpoint, self.x, self.pa, self.pb, dt)
        self.outputs.append((now_ns, u, duty_a, duty_b))
        self.on_duty('a', duty_a, now_ns)
        self.on_duty('b', duty_b, now_ns)

    # -- valve driver ----------------------------------------------------------------
    def publish_gate(self, valve: str, state: bool, now_ns: int) -> None:
        self.gate_msgs[valve].append((now_ns, state))
        self.on_gate(0 if valve == 'a' else 1, state, now_ns)

    def publish_states(self, now_ns: int) -> None:
        for valve in VALVES:
            self.publish_gate(valve, self.pwm[valve].gate, now_ns)

    def pwm_advance(self, valve: str, t_s: float, now_ns: int) -> None:
        pwm = self.pwm[valve]
        edges = pwm.advance(t_s if t_s > pwm.t_now_s else pwm.t_now_s)
        if len(edges) > MAX_EDGES_PER_CALLBACK:
            edges = edges[-1:]
        for _, state in edges:
            self.publish_gate(valve, state, now_ns)

    def catch_up(self, now_s: float, now_ns: int) -> None:
        late = [v for v in VALVES if now_s - self.pwm[v].next_edge_s() > self.pwm[v].period_s]
        if not late:
            return
        for valve in late:
            pwm = self.pwm[valve]
            duty = pwm.duty_cycle
            pwm.reset(max(now_s, pwm.t_now_s))
            pwm.set_duty_cycle(duty)
            self.scheduled[valve] = None
            self.schedule(valve, now_s, now_ns)
        self.publish_states(now_ns)

    def schedule(self, valve: str, now_s: float, now_ns: int) -> None:
        edge_s = self.pwm[valve].next_edge_s()
        if edge_s == math.inf:
            self.scheduled[valve] = None
            self.edge_due[valve] = None
            return
        if self.scheduled[valve] == edge_s and self.edge_due[valve] is not None:
            return
        self.scheduled[valve] = edge_s
        self.edge_due[valve] = now_ns + max(1, math.ceil((edge_s - now_s) * 1e9))

    def on_duty(self, valve: str, duty: float, now_ns: int) -> None:
        if not 0.0 <= duty <= 1.0:
            return  # rejected
        now_s = now_ns * 1e-9
        self.catch_up(now_s, now_ns)
        self.pwm_advance(valve, now_s, now_ns)
        if not self.states_sent:  # the first command since the start
            self.states_sent = True
            self.publish_states(now_ns)
        self.pwm[valve].set_duty_cycle(duty)
        self.commanded_ns[valve] = now_ns
        self.commanded[valve] = True
        if self.failsafe_active:
            self.failsafe_active = False
            for other in VALVES:
                if not self.commanded[other]:
                    self.commanded_ns[other] = now_ns
            self.arm_watchdog(now_ns)
        self.schedule(valve, now_s, now_ns)

    def edge_timer(self, valve: str, now_ns: int) -> None:
        now_s = now_ns * 1e-9
        self.catch_up(now_s, now_ns)
        scheduled = self.scheduled[valve]
        target = (
            now_s
            if scheduled is None or now_s >= scheduled or scheduled - now_s > 1e-6
            else scheduled
        )
        self.pwm_advance(valve, target, now_ns)
        self.scheduled[valve] = None
        self.edge_due[valve] = None
        self.schedule(valve, now_s, now_ns)

    def arm_watchdog(self, now_ns: int) -> None:
        deadline = min(self.commanded_ns.values()) + self.command_timeout_ns
        self.watchdog_due = now_ns + max(1, deadline - now_ns)

    def watchdog(self, now_ns: int) -> None:
        if self.failsafe_active:
            self.watchdog_due = None
            return
        self.catch_up(now_ns * 1e-9, now_ns)
        valve = min(VALVES, key=self.commanded_ns.__getitem__)
        if now_ns - self.commanded_ns[valve] >= self.command_timeout_ns:
            self.watchdog_due = None
            now_s = now_ns * 1e-9
            for v in VALVES:
                pwm = self.pwm[v]
                pwm.reset(max(now_s, pwm.t_now_s))
                self.edge_due[v] = None
                self.scheduled[v] = None
            self.publish_states(now_ns)
            self.failsafe_active = True
            self.commanded = {v: False for v in VALVES}
        else:
            self.arm_watchdog(now_ns)

    # -- the clock owner -------------------------------------------------------------
    def run(self, end_ns: int, progress: Callable[[float], None] | None) -> LoopRecord:
        loop = self.loop
        plant_period = timer_period_ns(1.0 / self.sensors.sample_rate_hz)
        reference_period = timer_period_ns(1.0 / loop.reference_rate_hz)
        control_period = timer_period_ns(self.period_s) if loop.trigger == 'timer' else None
        next_plant, next_reference, next_control = plant_period, reference_period, control_period
        instants = [0]
        next_progress = 0
        edge_due, inf = self.edge_due, math.inf
        while True:
            due = min(
                next_plant,
                next_reference,
                inf if next_control is None else next_control,
                inf if edge_due['a'] is None else edge_due['a'],
                inf if edge_due['b'] is None else edge_due['b'],
                inf if self.watchdog_due is None else self.watchdog_due,
            )
            if due > end_ns:
                break
            now = int(due)
            instants.append(now)
            if next_reference == now:
                next_reference += reference_period
                self.reference_tick(now)
            if next_plant == now:
                next_plant += plant_period
                if not self.failed:
                    self.plant_tick(now)
            if next_control == now:
                next_control += control_period
                self.sample(now, now)
            for valve in VALVES:
                if edge_due[valve] == now:
                    self.edge_timer(valve, now)
            if self.watchdog_due == now:
                self.watchdog(now)
            if progress is not None and now >= next_progress:
                progress(now / 1e9)
                next_progress = now + 50_000_000
        if instants[-1] < end_ns:
            instants.append(end_ns)
        if progress is not None:
            progress(end_ns / 1e9)
        return self.record(np.array(instants, dtype=np.int64))

    def record(self, instants: np.ndarray) -> LoopRecord:
        n = len(self.samples)
        columns = list(zip(*self.samples, strict=True)) if n else [()] * 11
        float_column = [np.array(c, dtype=float) for c in columns]
        outputs = list(zip(*self.outputs, strict=True)) if self.outputs else [()] * 4
        setpoints = list(zip(*self.setpoints, strict=True)) if self.setpoints else [()] * 2
        self.loop.plant.state_vector[:] = self.states[0]
        self.loop.plant.set_parameters(self.nominal)
        return LoopRecord(
            sensor_time_ns=np.array(columns[0], dtype=np.int64),
            encoder_position_m=float_column[1],
            pressure_a_pa=float_column[2],
            pressure_b_pa=float_column[3],
            reading_valid=np.array(columns[4:7], dtype=bool).T.reshape(n, 3),
            supply_pressure_pa=float_column[7],
            piston_position_m=float_column[8],
            piston_velocity_m_per_s=float_column[9],
            piston_force_n=float_column[10],
            setpoint_time_ns=np.array(setpoints[0], dtype=np.int64),
            setpoint=np.array(setpoints[1], dtype=float),
            control_time_ns=np.array(outputs[0], dtype=np.int64),
            control_effort=np.array(outputs[1], dtype=float),
            duty_a=np.array(outputs[2], dtype=float),
            duty_b=np.array(outputs[3], dtype=float),
            gate_a=self.gate_msgs['a'],
            gate_b=self.gate_msgs['b'],
            instants_ns=instants,
            air_consumption_kg=float(self.states[0, S_SUPPLY_MASS]),
            fault_events=self.fault_events,
        )
