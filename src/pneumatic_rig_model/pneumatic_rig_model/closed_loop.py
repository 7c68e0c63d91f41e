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

Two engines run this timeline (``ClosedLoop.run(engine=...)``): the Python callbacks of
:class:`_Run` (the readable reference, and the engine for sensor faults or a controller other
than :class:`RigController`), and the same callbacks compiled with numba
(:mod:`.closed_loop_kernel`: the same order, the same float operations, no fastmath), which
``auto`` picks wherever it covers the loop; ``test/test_closed_loop_engines.py`` holds the two
to the same record, bit for bit. The kernel takes the reference values, the sensor noise and
the plant parameters after each fault change precomputed (the noise is drawn for every plant
tick of the run: a run whose plant fails early leaves the noise generators further on than the
Python engine does; a run starts them again from the seed either way).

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
from .controller import RigController
from .duty_cycle import ipa_duty_cycles, laship_duty_cycles, symmetric_duty_cycles
from .faults import PLANT_FAULTS, SENSOR_FAULTS, Fault, SensorFaults, apply_plant_faults
from .pid import Pid
from .plant import (
    S_FORCE,
    S_POSITION,
    S_PRESSURE_A,
    S_PRESSURE_B,
    S_SUPPLY_MASS,
    S_VELOCITY,
    Plant,
    PlantArray,
    pack_parameters,
)
from .plant_parameters import PlantParameters
from .pwm import Pwm
from .reference import MultiStep, Profile, Step
from .sensors import FilteredTransducer, QuantisingEncoder, SensorSuite

#: Samples after a (re)start during which the controller's sample grid may still move earlier
#: (the controller node's ``trigger: sensor``).
GRID_SETTLE_SAMPLES = 20
#: The most gate edges one valve driver callback publishes per valve: a callback at most a period
#: after the valve's next edge (later ones resume) sees at most three.
MAX_EDGES_PER_CALLBACK = 3
CHANNELS = ('position', 'pressure_a', 'pressure_b')
VALVES = ('a', 'b')
#: ``ClosedLoop.run(engine=...)``: the compiled timeline where it covers the loop, else Python
#: (``auto``); or one of them (``compiled`` raises where the kernel does not cover the loop).
ENGINES = ('auto', 'compiled', 'python')
_LAW_CODES = {laship_duty_cycles: 0, ipa_duty_cycles: 1, symmetric_duty_cycles: 2}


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
    """One sample of the channels (:data:`CHANNELS`), shared with the plant node.

    The sensors read the position ``x`` [m] and the pressures ``pa``, ``pb`` [Pa]; the
    faults of the ``faulted`` channels apply at ``t_s`` [s] (the faults' time). Returns the
    readings and whether each is valid (published).
    """
    readings = [sensors.position.read(x), sensors.pressure_a.read(pa), sensors.pressure_b.read(pb)]
    valid = [True, True, True]
    if faulted:
        times = np.array([t_s])
        for channel in faulted:
            column = CHANNELS.index(channel)
            value, ok = faults.apply(channel, times, np.array([readings[column]]))
            readings[column] = float(value[0])
            valid[column] = bool(ok[0])
    return readings, valid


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
        self,
        duration_s: float,
        *,
        progress: Callable[[float], None] | None = None,
        engine: str = 'auto',
    ) -> LoopRecord:
        """Simulate ``duration_s`` [s] from the plant's initial state.

        ``progress(t_s)`` is called about every 50 ms of simulated time. ``engine``: one of
        :data:`ENGINES`; both engines give the same record, value for value.
        """
        if engine not in ENGINES:
            raise ValueError(f'engine must be one of {ENGINES}, got {engine!r}')
        run = _Run(self)
        end_ns = round(duration_s * 1e9)
        reason = run.not_compiled_because()
        if engine == 'compiled' and reason:
            raise ValueError(f'the compiled engine does not cover this loop: {reason}')
        if engine == 'python' or reason:
            return run.run(end_ns, progress)
        return run.run_compiled(end_ns, progress)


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

    def apply_faults(self, t_ns: int, *, force: bool = False) -> None:
        self.active, events, self.active_plant, parameters = self.fault_step(
            t_ns, self.active, self.active_plant, force=force
        )
        self.fault_events.extend(events)
        if parameters is not None:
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
        readings, valid = read_sensors(
            self.sensors, self.sensor_faults, self.faulted, now_ns / 1e9, x, pa, pb
        )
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
            self.pwm[valve].skip_to(now_s)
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

    # -- the compiled engine ---------------------------------------------------------
    def not_compiled_because(self) -> str:
        """Why the kernel cannot run this loop ('' if it can)."""
        loop, sensors = self.loop, self.sensors
        if self.faulted:
            return 'sensor faults'
        if len(self.array.plants) != 1:
            return 'more than one cylinder'
        if type(sensors.position) not in (QuantisingEncoder, FilteredTransducer) or any(
            type(t) is not FilteredTransducer for t in (sensors.pressure_a, sensors.pressure_b)
        ):
            return 'sensor types'
        if any(type(p) is not Pwm or p.period_s != p._period for p in self.pwm.values()):
            return 'PWM generators'
        core = self.core
        if core is None:
            if loop.open_loop_law not in _LAW_CODES:
                return 'an open-loop law that is not one of the named duty-cycle laws'
        elif (
            type(core) is not RigController
            or type(core.pid) is not Pid
            or core._law not in _LAW_CODES
            or core.mode not in ('position', 'force')
        ):
            return 'a controller other than RigController with Pid and a named law'
        return ''

    def _fault_schedule(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[list[dict]]]:
        """Each plant-fault change instant, the packed parameters and supply pressure from it
        on, and its fault events (as :meth:`advance_to` would apply them)."""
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
            events.append((new_events, parameters))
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

    def run_compiled(self, end_ns: int, progress: Callable[[float], None] | None) -> LoopRecord:
        """:meth:`run` on the compiled timeline (:mod:`.closed_loop_kernel`)."""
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
        pwm = np.zeros((2, k.PWM_SIZE), dtype=np.float64)
        # -- state in --
        st[k.I_LAST_NS] = self.last_ns
        st[k.I_NEXT_PLANT] = plant_period
        st[k.I_NEXT_REF] = reference_period
        st[k.I_NEXT_CTRL] = control_period
        st[k.I_X_NS] = self.x_ns
        st[k.I_PA_NS] = self.pa_ns
        st[k.I_PB_NS] = self.pb_ns
        st[k.I_SP_NS] = self.sp_ns
        st[k.I_EDGE_DUE] = st[k.I_EDGE_DUE + 1] = k.NONE_NS
        st[k.I_WATCHDOG_DUE] = k.NONE_NS if self.watchdog_due is None else self.watchdog_due
        st[k.I_GATE] = int(bool(self.gates[0, 0]))
        st[k.I_GATE + 1] = int(bool(self.gates[0, 1]))
        st[k.C_PLANT_PERIOD] = plant_period
        st[k.C_REF_PERIOD] = reference_period
        st[k.C_CTRL_PERIOD] = control_period
        st[k.C_REPEAT_NS] = self.repeat_ns
        st[k.C_PERIOD_NS] = self.period_ns
        st[k.C_TIMEOUT_NS] = self.timeout_ns
        st[k.C_COMMAND_TIMEOUT_NS] = self.command_timeout_ns
        st[k.C_TRIGGER] = 0 if loop.trigger == 'sensor' else 1
        st[k.C_MODE] = {'position': 0, 'force': 1, 'open_loop': 2}[self.mode]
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
            fs[k.G_P], fs[k.G_I], fs[k.G_D] = pid._p, pid._i, pid._d
            fs[k.G_U_MIN], fs[k.G_U_MAX] = pid._u_min, pid._u_max
            fs[k.G_I_MIN], fs[k.G_I_MAX] = pid._i_min, pid._i_max
            fs[k.G_TT], fs[k.G_TF] = pid._tt, pid._tf
            fs[k.G_I0] = pid.gains.initial_integral
            st[k.C_PID_MODE] = pid._mode
            st[k.C_PID_ON_ERROR] = int(pid._on_error)
            params = core.parameters
            fs[k.G_AREA_A], fs[k.G_AREA_B] = params.area_a_m2, params.area_b_m2
            fs[k.G_AMBIENT] = params.ambient_pressure_pa
            fs[k.F_PID_INTEGRAL] = pid._integral
            fs[k.F_PID_DERIVATIVE] = pid._derivative
            fs[k.F_PID_X_PREV] = pid._x_prev
            st[k.I_PID_HAS_PREV] = int(pid._has_prev)
            fs[k.F_PID_COMMAND] = pid._command
            fs[k.F_PID_ERROR] = pid._error
            fs[k.F_PID_DT] = pid._dt
            fs[k.F_LAST_U], fs[k.F_LAST_DA], fs[k.F_LAST_DB] = core.last_output
        for v, valve in enumerate(VALVES):
            g = self.pwm[valve]
            row = pwm[v]
            row[k.W_PERIOD], row[k.W_PENDING] = g._period, g._pending_period
            row[k.W_MIN_PULSE], row[k.W_PHASE], row[k.W_ANCHOR] = g._min_pulse, g._phase, g._anchor
            row[k.W_NEXT_START], row[k.W_T_OFF], row[k.W_T_NOW] = g._next_start, g._t_off, g._t_now
            row[k.W_GATE] = float(g._gate)
            row[k.W_DUTY], row[k.W_LATCHED] = g._duty, g._latched_duty
            st[k.I_PWM_K + v] = g._k
        # -- buffers (grown when the kernel says FULL) --
        ticks = reads + 2
        controls = 0 if control_period == k.NONE_NS else end_ns // control_period
        sample_t = np.zeros(ticks, dtype=np.int64)
        sample_f = np.zeros((ticks, 7))
        setpoint_t = np.zeros(end_ns // reference_period + 2, dtype=np.int64)
        setpoint_v = np.zeros(setpoint_t.shape[0])
        outputs = (2 if self.mode == 'force' else 1) * ticks + controls + 4
        out_t = np.zeros(outputs, dtype=np.int64)
        out_f = np.zeros((outputs, 3))
        gate_t = np.zeros((2, 1024), dtype=np.int64)
        gate_v = np.zeros((2, 1024), dtype=np.bool_)
        instants = np.zeros(ticks + setpoint_t.shape[0] + controls + 2048, dtype=np.int64)
        s, pr = self.states[0], self.array.packed[0]
        stop_ns = end_ns if progress is None else 0
        while True:
            status = k.run_timeline(
                end_ns, stop_ns, st, fs, pwm, s, pr, changes, table, supplies, ref_values,
                *noises[:1], noises[1], noises[2], *filters[0], *filters[1], *filters[2],
                sample_t, sample_f, setpoint_t, setpoint_v, out_t, out_f, gate_t, gate_v,
                instants,
            )  # fmt: skip
            if status == k.DONE:
                break
            if status == k.STOPPED:
                progress(int(st[k.I_LAST_INSTANT]) / 1e9)
                stop_ns += 50_000_000
                continue
            sample_t, sample_f = _grown(sample_t), _grown(sample_f)
            setpoint_t, setpoint_v = _grown(setpoint_t), _grown(setpoint_v)
            out_t, out_f = _grown(out_t), _grown(out_f)
            gate_t, gate_v = _grown(gate_t, axis=1), _grown(gate_v, axis=1)
            instants = _grown(instants)
        if progress is not None:
            progress(end_ns / 1e9)
        # -- state out --
        applied = int(st[k.I_CHANGE])
        for new_events, _parameters in change_events[:applied]:
            self.fault_events.extend(new_events)
        if applied:
            self.array.plants[0].parameters = change_events[applied - 1][1]
        self.gates[0, 0], self.gates[0, 1] = bool(st[k.I_GATE]), bool(st[k.I_GATE + 1])
        self.failed = bool(st[k.I_FAILED])
        for which, sensor in enumerate((position, sensors.pressure_a, sensors.pressure_b)):
            if isinstance(sensor, FilteredTransducer) and sensor.filtered:
                sensor._z = filters[which][2].copy() if st[k.I_ZINIT + which] else None
        if core is not None:
            pid = core.pid
            pid._integral = float(fs[k.F_PID_INTEGRAL])
            pid._derivative = float(fs[k.F_PID_DERIVATIVE])
            pid._x_prev = float(fs[k.F_PID_X_PREV])
            pid._has_prev = bool(st[k.I_PID_HAS_PREV])
            pid._command = float(fs[k.F_PID_COMMAND])
            pid._error = float(fs[k.F_PID_ERROR])
            pid._dt = float(fs[k.F_PID_DT])
            core.last_output = (
                float(fs[k.F_LAST_U]),
                float(fs[k.F_LAST_DA]),
                float(fs[k.F_LAST_DB]),
            )
        for v, valve in enumerate(VALVES):
            g = self.pwm[valve]
            row = pwm[v].tolist()
            g._period, g._pending_period = row[k.W_PERIOD], row[k.W_PENDING]
            g._anchor, g._next_start = row[k.W_ANCHOR], row[k.W_NEXT_START]
            g._t_off, g._t_now = row[k.W_T_OFF], row[k.W_T_NOW]
            g._gate = row[k.W_GATE] != 0.0
            g._duty, g._latched_duty = row[k.W_DUTY], row[k.W_LATCHED]
            g._k = int(st[k.I_PWM_K + v])
        n_instants = int(st[k.I_N_INSTANTS])
        instants_ns = np.concatenate(([0], instants[:n_instants]))
        if instants_ns[-1] < end_ns:
            instants_ns = np.append(instants_ns, end_ns)
        return self._compiled_record(
            st, sample_t, sample_f, setpoint_t, setpoint_v, out_t, out_f, gate_t, gate_v,
            instants_ns.astype(np.int64),
        )  # fmt: skip

    def _compiled_record(
        self,
        st: np.ndarray,
        sample_t: np.ndarray,
        sample_f: np.ndarray,
        setpoint_t: np.ndarray,
        setpoint_v: np.ndarray,
        out_t: np.ndarray,
        out_f: np.ndarray,
        gate_t: np.ndarray,
        gate_v: np.ndarray,
        instants: np.ndarray,
    ) -> LoopRecord:
        k = kernel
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
            reading_valid=np.ones((n, 3), dtype=bool),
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
            instants_ns=instants,
            air_consumption_kg=float(self.states[0, S_SUPPLY_MASS]),
            fault_events=self.fault_events,
        )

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


def _grown(array: np.ndarray, axis: int = 0) -> np.ndarray:
    """``array`` with its length along ``axis`` doubled (zeros appended)."""
    shape = list(array.shape)
    shape[axis] = array.shape[axis]
    return np.concatenate((array, np.zeros(shape, dtype=array.dtype)), axis=axis)
