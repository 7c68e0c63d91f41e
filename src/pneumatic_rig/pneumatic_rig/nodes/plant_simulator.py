"""plant_simulator: pneumatic cylinders, their valves and their sensors as a ROS 2 node.

A thin adapter over :class:`pneumatic_rig_model.plant.PlantArray` (one or more cylinders
integrated in one kernel call), :class:`pneumatic_rig_model.sensors.SensorSuite` and the
fault model :mod:`pneumatic_rig_model.faults`. Per cylinder (topics relative to the node's
namespace, under the cylinder's namespace when there are several):

* ``valve_a/gate``, ``valve_b/gate`` (std_msgs/Bool): a gate message that changes the gate
  first integrates the plant up to the node's ``now`` with the gates held so far, then
  switches the gate: the edge takes effect at the instant it is received (exactly at the
  PWM edge in lockstep); one that repeats the state changes nothing.
* A dead valve driver releases its valves (real time, ``gate_liveliness_lease_s`` > 0): the
  gate subscriptions request DDS liveliness with that lease
  (:func:`~pneumatic_rig.nodes.qos.gate_qos`; a gate publisher must offer a lease at most
  as long, as the valve driver does). Gates are edges only, so without it a driver killed
  while a valve is energised would leave the valve open for good. When no publisher of a
  gate is alive any more (killed, stopped, starved longer than the lease) the plant
  de-energises that valve at once and logs it once; when one is alive again it follows the
  gates again: the state last received if the publisher that lapsed came back (a stalled
  driver), off if it is a new one (a restarted driver, which has sent nothing yet). A gate
  message also counts as a sign of life. Under ``use_sim_time`` the gates are not watched
  (liveliness runs on the wall clock; in lockstep the driver is alive all along), nor is a
  driver in the plant's own process (Fast DDS keeps no liveliness within one participant:
  :meth:`PlantSimulator._publishers_in_this_participant`).
* a timer at ``1 / publish_rate_hz`` integrates from the last time to ``now`` and
  publishes ``encoder/position``, ``chamber_a/pressure``, ``chamber_b/pressure``,
  ``supply/pressure`` (the supply actually delivered: ``supply_pressure_pa``, or a supply
  fault's value while it lasts) and the ground truth ``piston/state``, all stamped ``now``
  (the ROS time at which the values hold); ``supply/pressure`` and ``piston/state`` only every
  ``round(publish_rate_hz / supply_rate_hz)``-th and ``round(publish_rate_hz /
  state_rate_hz)``-th sample from the first (0, the default: every sample), as the hardware
  justifies (a supply transducer on a regulated supply). One sample per stamp: a tick at
  the instant of the last sample is skipped. Under sim time rcl calls a timer more than once at one
  instant: one called late by a whole number of periods (``/clock`` stepped on before the
  timer ran) gets its next call at ``now`` itself (``rcl_timer_call`` skips ahead only while
  the next call is < now), so it is ready again before the clock moves; the plant published
  that sample again, same stamp, same values. ``piston/state`` has three joints: ``piston``
  (position [m], velocity [m/s], effort = net pneumatic force [N]) and ``valve_a``,
  ``valve_b`` (position = spool opening, 0 = de-energised position .. 1 = energised;
  velocity and effort 0), so stuck and slow valves show in the bag.

Many cylinders: ``cylinders`` (N, read-only) cylinders with identical parameters, cylinder
k under ``cylinder_namespaces[k]`` (default ``rig1`` .. ``rigN``; one cylinder: the node's
own namespace) with the sensor seed ``seed + k``. They share the node's clock and timer.
Messages per second are what limits many cylinders in Python (a publish costs 20-40 us):
``publish_only_subscribed: true`` skips the topics nobody subscribes to (a position
controller listens to the encoder only); the subscription counts are looked up every
0.1 s, so a late subscriber (``ros2 topic echo``, a recorder) is served from then on. Off
by default: a lockstep run must publish the same messages whoever joins when.

Faults (``faults.kind``, ``.target``, ``.start_s``, ``.end_s``, ``.value``: parallel arrays,
the table of :mod:`pneumatic_rig_model.faults`; empty by default, changeable at run time,
validated as a whole; a change sets all five in one ``set_parameters_atomically`` call, one
alone is refused: :data:`TIMED_FAULTS_TOGETHER`). Fault
times are seconds of the node's clock since the node started (0 under sim time). They
apply to every cylinder of the node. Plant faults take effect exactly at their instants:
an advance that crosses a fault's start or end integrates up to it with the old
parameters and goes on with the new ones (no timer: in lockstep and in real time alike the
timing error is 0 in plant time). Sensor faults change the published readings at the
samples within ``[start_s, end_s)`` (dropout: that topic is not published).
``inject_faults`` (a string: a scenario's ``faults:`` list in YAML flow style, times relative
to when it is set) injects faults into the live rig now, beside the timed ones; setting it
again ends those still active and starts the new ones, ``''`` clears them. Every start
and end is logged, kept in :attr:`PlantSimulator.fault_events` and published on
``fault_events`` (std_msgs/String, one JSON object ``{t_s, event, kind, target, value}`` a
message; latched, so a recorder that joins later gets them all: it keeps them in the bag's
metadata).

Start (real time, ``wait_for_start: true``, as ``pneumatic-rig run`` sets it): the plant holds
its initial state until the run's start (``start``, std_msgs/Header, latched; t = 0 at its
stamp, a zero stamp: when received): it publishes that state at its rate and follows the
gates, but does not integrate, and fault times count from the start. A plant started after
the start (a restart) begins at once, its fault times still counted from the start.

Status and reset: ``/diagnostics`` every ``diagnostics_period_s`` (task ``plant``: ERROR
when a cylinder's state is not finite; WARN while a fault is active, a piston is at an end
stop, a valve is released for want of a live driver, or ticks came late or time was skipped
since the last status; docs/DIAGNOSTICS.md). The service ``~/reset``
(``std_srvs/srv/Trigger``, ``/plant_simulator/reset``) puts every cylinder back in its
initial state now, fault times counted from then, as a backward clock jump does.

Real time: the plant integrates against the node clock; one advance is capped at
``max_advance_s`` so that a stalled process does not integrate minutes in one go (the
time skipped is logged). A backward jump of the clock (sim time reset) restarts every
cylinder from its initial state at the new time. Every plant parameter is structural:
read-only.
"""

from __future__ import annotations

import dataclasses
import json
import math
import re
import time
from typing import Any

import numpy as np
import yaml
from pneumatic_rig_model.closed_loop import CHANNELS, read_sensors
from pneumatic_rig_model.errors import ConfigError
from pneumatic_rig_model.faults import (
    FAULT_PARAMETER_KEYS,
    PLANT_FAULTS,
    SENSOR_FAULTS,
    Fault,
    SensorFaults,
    apply_plant_faults,
    faults_from_arrays,
    faults_from_parameters,
)
from pneumatic_rig_model.plant import (
    S_FORCE,
    S_OPENING_A,
    S_OPENING_B,
    S_POSITION,
    S_PRESSURE_A,
    S_PRESSURE_B,
    S_SUPPLY_MASS,
    S_VELOCITY,
    PlantArray,
)
from pneumatic_rig_model.plant_parameters import PlantParameters
from pneumatic_rig_model.sensors import SensorParameters, SensorSuite
from rcl_interfaces.msg import SetParametersResult
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.node import Node
from sensor_msgs.msg import FluidPressure, JointState
from std_msgs.msg import Bool, Header, String
from std_srvs.srv import Trigger

from ..configuration.node_parameters import (
    CYLINDER_NAMESPACES,
    FAULT_SPECS,
    INJECT_FAULTS,
    PLANT_SPECS,
    SENSOR_SPECS,
    sample_every,
)
from ..configuration.node_parameters import PLANT_NODE_SPECS as NODE_SPECS
from ..configuration.rig_file import load_yaml
from . import parameters as P
from .callback_guard import CallbackErrors, guarded
from .common import fast_now_ns, on_clock_reset, run_node, stamp, stamp_ns
from .diagnostics import ERROR, OK, WARN, NodeDiagnostics, Status
from .node_statistics import NodeStatistics, TickTiming
from .qos import FAULT_EVENTS_DEPTH, gate_qos, latched_qos, rig_qos

NODE_NAME = 'plant_simulator'
JOINT_NAME = 'piston'
#: Joints of ``piston/state``: the piston, then the spool openings of the two valves.
STATE_JOINTS = (JOINT_NAME, 'valve_a', 'valve_b')
#: A piston this close to either end of the stroke is at the end stop [m] (1 um: the encoder
#: pitches of the rigs are 5 um and more, so a reading cannot tell closer).
ENDSTOP_M = 1.0e-6


def _same_table(a: dict[str, Any], b: dict[str, Any]) -> bool:
    """Whether two ``faults.*`` tables hold the same values (a NaN value equals a NaN)."""
    return a.keys() == b.keys() and all(
        len(a[k]) == len(b[k])
        and all(x == y or (x != x and y != y) for x, y in zip(a[k], b[k], strict=True))
        for k in a
    )


#: Why a change of some of the timed faults' arrays alone is refused: with the others' old
#: values it can make a valid table nobody asked for (``ros2 param load`` sets a file's values
#: one after the other: a new kind and target with the old times start a fault at once).
TIMED_FAULTS_TOGETHER = (
    'faults.kind, .target, .start_s, .end_s, .value change together, in one call of the '
    "node's set_parameters_atomically service (one alone, as ros2 param set and ros2 param "
    "load set them, would combine with the others' old values)"
)


_NAMESPACE = re.compile(r'^[A-Za-z][A-Za-z0-9_]*(/[A-Za-z][A-Za-z0-9_]*)*$')


def default_cylinder_namespaces(count: int) -> list[str]:
    """``['']`` (the node's namespace) for one cylinder, ``['rig1', ..., 'rigN']`` for N."""
    return [''] if count == 1 else [f'rig{k + 1}' for k in range(count)]


def _check_namespaces(namespaces: list[str], count: int, source: str) -> list[str]:
    key = 'cylinder_namespaces'
    if len(namespaces) != count:
        raise ConfigError(
            source, key, f'expected {count} namespaces (one per cylinder), got {len(namespaces)}'
        )
    cleaned = [ns.strip('/') for ns in namespaces]
    for ns in cleaned:
        if ns == '' and count == 1:
            continue
        if not _NAMESPACE.match(ns):
            raise ConfigError(
                source, key, f'{ns!r} is not a relative namespace (letters, digits, _ and /)'
            )
    if len(set(cleaned)) != len(cleaned):
        raise ConfigError(source, key, f'namespaces must be distinct, got {namespaces}')
    return cleaned


def _publish_pressure(publisher: Any, msg: FluidPressure, t_ns: int, pressure_pa: float) -> None:
    """Stamp ``msg`` with ``t_ns`` [ns], set its pressure [Pa] and publish it.

    The message object is reused.
    """
    stamp(msg.header.stamp, t_ns)
    msg.fluid_pressure = pressure_pa
    publisher.publish(msg)


def _topic(namespace: str, name: str) -> str:
    return f'{namespace}/{name}' if namespace else name


class _Cylinder:
    """One cylinder's sensors, sensor faults, publishers and reused messages."""

    __slots__ = (
        'index',
        'namespace',
        'sensors',
        'sensor_faults',
        'faulted_channels',
        'pub_encoder',
        'pub_pa',
        'pub_pb',
        'pub_supply',
        'pub_state',
        'msg_encoder',
        'msg_pa',
        'msg_pb',
        'msg_supply',
        'msg_state',
        'keys',
        'failed',
        'seed',
        'wanted',
    )

    def __init__(self, index: int, namespace: str, sensors: SensorSuite, seed: int) -> None:
        self.index = index
        self.namespace = namespace
        self.sensors = sensors
        self.seed = seed
        self.sensor_faults: SensorFaults | None = None
        self.faulted_channels: tuple[str, ...] = ()
        self.failed = False
        self.msg_encoder = JointState(name=[JOINT_NAME], position=[0.0])
        self.msg_state = JointState(
            name=list(STATE_JOINTS),
            position=[0.0, 0.0, 0.0],
            velocity=[0.0, 0.0, 0.0],
            effort=[0.0, 0.0, 0.0],
        )
        self.msg_pa = FluidPressure(variance=0.0)
        self.msg_pb = FluidPressure(variance=0.0)
        self.msg_supply = FluidPressure(variance=0.0)
        # encoder, pressure a, pressure b, supply, state: publish (see publish_only_subscribed)
        self.wanted = [True] * 5


class PlantSimulator(Node):
    """The plant node (see the module docstring)."""

    def __init__(self, node_name: str = NODE_NAME, **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        self.callback_errors = CallbackErrors(self.get_fully_qualified_name(), self.get_logger())
        P.declare(self, PLANT_SPECS + SENSOR_SPECS + NODE_SPECS + FAULT_SPECS + (INJECT_FAULTS,))
        source = self._source = self.get_fully_qualified_name()
        count = self.get_parameter('cylinders').value
        namespaces_default = tuple(default_cylinder_namespaces(count))
        P.declare(self, (dataclasses.replace(CYLINDER_NAMESPACES, default=namespaces_default),))
        namespaces = _check_namespaces(
            list(self.get_parameter('cylinder_namespaces').value), count, source
        )
        flat = P.flat_values(self, PLANT_SPECS + SENSOR_SPECS)
        plant_flat = {k: v for k, v in flat.items() if not k.startswith('sensors.')}
        self.plant_parameters = PlantParameters.from_parameters(plant_flat, source=source)
        sensor_flat = {k: v for k, v in flat.items() if k.startswith('sensors.')}
        self.sensor_parameters = SensorParameters.from_parameters(sensor_flat, source=source)
        self._fault_flat = P.flat_values(self, FAULT_SPECS)
        faults = faults_from_arrays(self._fault_flat, source=source)
        self._scheduled = list(faults)  # faults.* (times since the origin)
        self._injected: list[Fault] = []  # inject_faults (times since the origin)
        rate = self.get_parameter('publish_rate_hz').value
        self.publish_period_s = 1.0 / rate
        self._period_ns = round(1e9 / rate)
        seed = self.get_parameter('seed').value
        self.array = PlantArray([self.plant_parameters] * count)
        self._states = self.array.states
        self._gates = self.array.gates
        try:
            self.cylinders = [
                _Cylinder(
                    k,
                    ns,
                    SensorSuite(self.sensor_parameters, sample_rate_hz=rate, seed=seed + k),
                    seed + k,
                )
                for k, ns in enumerate(namespaces)
            ]
        except ValueError as error:
            # e.g. a filter cut-off at or above the Nyquist frequency of publish_rate_hz
            raise ConfigError(source, 'sensors', f'{error} (publish_rate_hz = {rate})') from None
        self._max_advance_ns = int(self.get_parameter('max_advance_s').value * 1e9)
        # load the compiled kernels now, not in the first step (seconds without numba's cache)
        self.array.advance(0.0)
        self.cylinders[0].sensors.load_kernels()
        self._now_ns = fast_now_ns(self.get_clock())
        self._origin_ns = self._now_ns()
        self._last_ns = self._origin_ns  # every cylinder has been integrated to here
        # each cylinder's own time (>= _last_ns)
        self._cylinder_ns = np.full(count, self._origin_ns, dtype=np.int64)
        self._cylinders_apart = False  # True: some cylinder is ahead of _last_ns
        self._started = False
        self.callback_count = 0
        self.samples = 0
        self.skipped_s = 0.0
        self.resets = 0
        self.driver_losses = 0  # gate publishers found not alive (liveliness)
        self._last_sample_ns: int | None = None  # the stamp of the last sample published
        self.fault_events: list[dict[str, Any]] = []
        self._ticks = TickTiming(self._period_ns)  # late ticks, the longest gap, time spent
        self.statistics = NodeStatistics(
            self, self._figures, windowed={'window_samples': 'samples'}, timing=self._ticks
        )
        self.faults: list[Fault] = []
        self._fault_ns: list[tuple[int, int | None]] = []
        self._changes_ns: list[int] = []
        self._active_plant: tuple[int, ...] = ()
        self._active: tuple[int, ...] = ()

        depth = self.get_parameter('qos_depth').value
        qos = rig_qos(depth)
        lease_s = self.get_parameter('gate_liveliness_lease_s').value
        sim_time = self.get_parameter('use_sim_time').value
        self._lease_s = lease_s if lease_s > 0.0 and not sim_time else 0.0
        gate_subscription_qos = gate_qos(depth, self._lease_s)
        # per cylinder and valve: the gate last received, and whether a publisher of it is
        # alive (or not known dead: before any event, and always when not watched)
        self._gate_heard = np.zeros((count, 2), dtype=np.bool_)
        self._driver_alive = np.ones((count, 2), dtype=np.bool_)
        self._incompatible_logged: set[str] = set()
        self._same_participant_logged: set[str] = set()  # gates published in this process
        publisher = self.statistics.publisher  # counted topics
        for cyl in self.cylinders:
            ns = cyl.namespace
            cyl.pub_encoder = publisher(JointState, _topic(ns, 'encoder/position'), qos)
            cyl.pub_pa = publisher(FluidPressure, _topic(ns, 'chamber_a/pressure'), qos)
            cyl.pub_pb = publisher(FluidPressure, _topic(ns, 'chamber_b/pressure'), qos)
            cyl.pub_supply = publisher(FluidPressure, _topic(ns, 'supply/pressure'), qos)
            cyl.pub_state = publisher(JointState, _topic(ns, 'piston/state'), qos)
            cyl.keys = tuple(
                p.topic_name
                for p in (cyl.pub_encoder, cyl.pub_pa, cyl.pub_pb, cyl.pub_supply, cyl.pub_state)
            )
            for valve, name in enumerate(('valve_a/gate', 'valve_b/gate')):
                self.create_subscription(
                    Bool,
                    _topic(ns, name),
                    lambda m, k=cyl.index, v=valve: self._on_gate(k, v, m),
                    gate_subscription_qos,
                    event_callbacks=self._gate_events(cyl.index, valve, _topic(ns, name)),
                )
        self._pub_fault_events = self.create_publisher(
            String, 'fault_events', latched_qos(FAULT_EVENTS_DEPTH)
        )
        # wait_for_start: holding until the run's start, at _start_ns once it is known
        self._holding = self.get_parameter('wait_for_start').value and not sim_time
        self._start_ns: int | None = None
        if self._holding:
            self.create_subscription(Header, 'start', self._on_start, latched_qos())
        self._only_subscribed = self.get_parameter('publish_only_subscribed').value
        self._wanted_every = max(1, round(0.1 * rate))  # samples between subscription look-ups
        # supply/pressure and piston/state every that many samples (sample_every)
        self._supply_every = sample_every(rate, self.get_parameter('supply_rate_hz').value)
        self._state_every = sample_every(rate, self.get_parameter('state_rate_hz').value)
        self._set_faults(faults, self._origin_ns)
        injected = self.get_parameter(INJECT_FAULTS.name).value
        if injected:
            self._inject(injected, self._origin_ns)
        # the initial state under the faults active at t = 0 (as the core's closed loop)
        self.array.reset()
        self.create_timer(self.publish_period_s, self._on_timer)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self._jump_handle = on_clock_reset(self, self._on_clock_reset)
        self.create_service(Trigger, '~/reset', self._on_reset)
        self._reported = (0, 0.0)  # late ticks and skipped time at the last status
        self.diagnostics = NodeDiagnostics(self, 'plant', self._status)
        where = f'{count} cylinders ({", ".join(namespaces)})' if count > 1 else 'one cylinder'
        watched = (
            f', valves released {self._lease_s} s after their driver is gone'
            if self._lease_s
            else ''
        )
        self.get_logger().info(
            f'plant ready: {where}, {self.plant_parameters.wiring}, '
            f'x0 = {self.plant_parameters.initial_position_m} m, '
            f'publishing at {rate} Hz'
            + (f', {len(self.faults)} faults' if self.faults else '')
            + watched
            + (', holding its initial state until start' if self._holding else '')
        )

    def _gate_events(
        self, index: int, valve: int, topic: str
    ) -> SubscriptionEventCallbacks | None:
        """The liveliness and QoS events of a gate subscription (None: gates not watched)."""
        if not self._lease_s:
            return None
        return SubscriptionEventCallbacks(
            liveliness=lambda info: self._on_gate_liveliness(index, valve, topic, info),
            incompatible_qos=lambda info: self._on_gate_incompatible(topic, info),
        )

    # -- faults ----------------------------------------------------------------------
    def _set_faults(self, faults: list[Fault], now_ns: int, *, go_on: bool = True) -> None:
        """Install ``faults`` and apply those active at ``now_ns``.

        The fault times are relative to the node's origin. ``go_on``: an active fault that is
        in the new list too goes on (no end and start; a frozen sensor keeps its value); else
        (a reset: a new origin) every active one ends here and the sensors' faults start anew.
        """
        origin = self._origin_ns
        continuing: dict[int, int] = {}  # the others replaced while active end here
        for k in self._active:
            same = (j for j, f in enumerate(faults) if f == self.faults[k])
            j = next((j for j in same if j not in continuing.values()), None) if go_on else None
            if j is None:
                self._fault_event((now_ns - origin) / 1e9, 'end', self.faults[k], ' (replaced)')
            else:
                continuing[k] = j
        self.faults = list(faults)
        self._fault_ns = [
            (
                origin + round(f.start_s * 1e9),
                None if math.isinf(f.end_s) else origin + round(f.end_s * 1e9),
            )
            for f in self.faults
        ]
        self._changes_ns = sorted(
            {t for pair in self._fault_ns for t in pair if t is not None and t > now_ns}
        )
        pitch = self.sensor_parameters.encoder_pitch_m
        for cyl in self.cylinders:
            channels = tuple(
                c
                for c in CHANNELS
                if any(f.kind in SENSOR_FAULTS and f.target == c for f in self.faults)
            )
            cyl.faulted_channels = channels
            before = cyl.sensor_faults
            cyl.sensor_faults = (
                SensorFaults(self.faults, seed=cyl.seed, encoder_pitch_m=pitch)
                if channels
                else None
            )
            if go_on and before is not None and cyl.sensor_faults is not None:
                cyl.sensor_faults.continue_from(before)
        self._active_plant = ()
        self._active = tuple(sorted(continuing.values()))
        self._apply_faults(now_ns, force=True)

    def _fault_event(self, t_s: float, event: str, fault: Fault, why: str = '') -> None:
        """Keep, publish (``fault_events``) and log that ``fault`` starts or ends at ``t_s``."""
        target = f' {fault.target}' if fault.target else ''
        self.get_logger().info(
            f'fault {fault.kind}{target} (value {fault.value:g}) {event}s at {t_s:.6f} s{why}'
        )
        record = {
            't_s': t_s,
            'event': event,
            'kind': fault.kind,
            'target': fault.target,
            'value': fault.value,
        }
        self.fault_events.append(record)
        self._pub_fault_events.publish(String(data=json.dumps(record)))

    def _apply_faults(self, t_ns: int, *, force: bool = False) -> None:
        """Plant parameters with the faults active at ``t_ns``, for every cylinder.

        A fault is active from its start (included) to its end (excluded).
        """
        active = tuple(
            k
            for k, (start, end) in enumerate(self._fault_ns)
            if start <= t_ns and (end is None or t_ns < end)
        )
        if active != self._active:
            t_s = (t_ns - self._origin_ns) / 1e9
            for k in sorted(set(active) ^ set(self._active)):
                self._fault_event(t_s, 'start' if k in active else 'end', self.faults[k])
            self._active = active
        plant_active = tuple(k for k in active if self.faults[k].kind in PLANT_FAULTS)
        if plant_active == self._active_plant and not force:
            return
        self._active_plant = plant_active
        always = [
            dataclasses.replace(self.faults[k], start_s=0.0, end_s=math.inf) for k in plant_active
        ]
        parameters = apply_plant_faults(self.plant_parameters, always, 0.0)
        for plant in self.array.plants:
            plant.set_parameters(parameters)

    # -- integration -----------------------------------------------------------------
    def _set_time(self, t_ns: int) -> None:
        """Every cylinder is at ``t_ns``.

        Integrated there; or start-up, clock going back: go on from there.
        """
        self._last_ns = t_ns
        self._cylinder_ns[:] = t_ns
        self._cylinders_apart = False

    def _capped(self, elapsed_ns: int) -> int:
        """``elapsed_ns`` capped at ``max_advance_s`` (the rest skipped, with a warning)."""
        if elapsed_ns <= self._max_advance_ns:
            return elapsed_ns
        self.get_logger().warning(
            f'{elapsed_ns * 1e-9:.3f} s since the last plant step (stalled or clock jump); '
            f'integrating {self._max_advance_ns * 1e-9} s of it',
            throttle_duration_sec=5.0,
        )
        self.skipped_s += (elapsed_ns - self._max_advance_ns) * 1e-9
        return self._max_advance_ns

    def _integrate(self, t_ns: int) -> None:
        """Every cylinder from its own time to ``t_ns`` (one kernel call)."""
        if t_ns <= self._last_ns:
            return
        if self._cylinders_apart:  # a gate change integrated some cylinder alone since
            elapsed = t_ns - self._cylinder_ns
            longest = int(elapsed.max())
            if longest > self._max_advance_ns:
                elapsed = np.minimum(elapsed, self._capped(longest))
            self.array.advance(elapsed * 1e-9)
        else:
            self.array.advance(self._capped(t_ns - self._last_ns) * 1e-9)
        self._set_time(t_ns)

    def _integrate_cylinder(self, index: int, t_ns: int) -> None:
        """Cylinder ``index`` alone from its own time to ``t_ns``.

        For a gate change of that cylinder.
        """
        elapsed = t_ns - int(self._cylinder_ns[index])
        if elapsed <= 0:
            return
        self.array.advance_cylinder(index, self._capped(elapsed) * 1e-9)
        self._cylinder_ns[index] = t_ns
        self._cylinders_apart = True

    def _translate(self, delta_ns: int) -> None:
        """Move the origin and the fault instants by ``delta_ns`` [ns] (the plant as it is)."""
        self._origin_ns += delta_ns
        self._fault_ns = [
            (start + delta_ns, None if end is None else end + delta_ns)
            for start, end in self._fault_ns
        ]
        self._changes_ns = [t + delta_ns for t in self._changes_ns]

    def _hold(self, now_ns: int) -> None:
        """Waiting for the start: the plant stays in its initial state, its time 0 at now."""
        if now_ns > self._last_ns:
            self._translate(now_ns - self._origin_ns)
            self._set_time(now_ns)

    @guarded('start')
    def _on_start(self, msg: Header) -> None:
        """The run's start (``start``): t = 0 at its stamp, or now for a zero stamp."""
        self.callback_count += 1
        if not self._holding:
            return
        now_ns = self._now_ns()
        self._start_ns = stamp_ns(msg.stamp) or now_ns
        self.get_logger().info(
            f'start at {self._start_ns * 1e-9:.6f} s ({(self._start_ns - now_ns) * 1e-9:+.3f} s '
            'from now)'
        )

    def _begin(self, now_ns: int) -> None:
        """The start is due: run from the initial state at the start (or now, if long past)."""
        start_ns = self._start_ns
        assert start_ns is not None
        self._holding = False
        if now_ns - start_ns <= 2 * self._period_ns:
            self._hold(start_ns)
        else:  # started after the start (a restart): from now, fault times from the start
            self._hold(now_ns)
            self._translate(start_ns - now_ns)

    def _advance_to(self, now_ns: int) -> None:
        """Integrate to ``now_ns``.

        The fault parameters are switched exactly at their instants on the way.
        """
        if self._holding:
            if self._start_ns is None or now_ns < self._start_ns:
                self._hold(now_ns)
                return
            self._begin(now_ns)
        changes = self._changes_ns
        while changes and changes[0] <= now_ns:
            t_change = changes.pop(0)
            self._integrate(t_change)
            self._apply_faults(t_change)
        self._integrate(now_ns)

    @guarded('valve gate of cylinder {0}')
    def _on_gate(self, index: int, valve: int, msg: Bool) -> None:
        self.callback_count += 1
        state = bool(msg.data)
        self._gate_heard[index, valve] = state
        if not self._driver_alive[index, valve]:  # a gate message: its publisher is alive
            self._driver_alive[index, valve] = True
            self._log_driver_back(index, valve)
        self._switch_gate(index, valve, state)

    def _switch_gate(self, index: int, valve: int, state: bool) -> None:
        """Set a gate at the node's now: the plant integrated up to now first, if it changes."""
        if bool(self._gates[index, valve]) == state:
            return
        now_ns = self._now_ns()
        if self._holding:
            self._advance_to(now_ns)
        if self._changes_ns and self._changes_ns[0] <= now_ns:
            self._advance_to(now_ns)  # a fault instant on the way: every cylinder through it
        elif len(self.cylinders) > 1:
            # the other cylinders catch up at the next tick
            self._integrate_cylinder(index, now_ns)
        else:
            self._integrate(now_ns)
        self._gates[index, valve] = state

    @guarded('gate liveliness of cylinder {0}')
    def _on_gate_liveliness(self, index: int, valve: int, topic: str, info: Any) -> None:
        """A gate publisher lost or regained liveliness (see the module docstring)."""
        self.callback_count += 1
        alive = bool(self._driver_alive[index, valve])
        if info.alive_count == 0:
            if not alive or self._publishers_in_this_participant(topic):
                return
            self._driver_alive[index, valve] = False
            self.driver_losses += 1
            self._switch_gate(index, valve, False)
            self.get_logger().warning(
                f'{topic}: no publisher alive (its valve driver killed or stopped? no '
                f'liveliness within {self._lease_s} s): valve {"ab"[valve]} de-energised'
            )
            return
        if alive:
            return
        self._driver_alive[index, valve] = True
        if info.not_alive_count_change >= 0:
            # a new publisher, not the one that lapsed: it has sent nothing yet, so off
            self._gate_heard[index, valve] = False
        self._switch_gate(index, valve, bool(self._gate_heard[index, valve]))
        self._log_driver_back(index, valve)

    def _publishers_in_this_participant(self, topic: str) -> bool:
        """Whether ``topic`` has publishers in the graph and every one is in this node's DDS
        participant (its process, its context: ``run --in-process --realtime``, nodes composed
        in one process). Fast DDS does not keep AUTOMATIC liveliness between a writer and a
        reader of one participant: it reports the writer lost a lease after its last message
        (eProsima/Fast-DDS issue 6306), which a valve held on by a saturated duty (no edges)
        would take for a dead driver. Such a loss is ignored (logged once): a driver in this
        process is not killed apart from the plant, and a destroyed one leaves the graph. Not
        covered: a driver of this process that stalls while the plant runs (another
        executor's thread) keeps its valve as it was, and one restarted in this process
        starts from the last gate heard, not off. Participants are told apart by their GUID
        prefix, the endpoint GID's first 12 bytes (Fast DDS and Cyclone DDS GIDs)."""
        own = [
            info.endpoint_gid[:12]
            for info in self.get_subscriptions_info_by_topic(topic)
            if info.node_name == self.get_name() and info.node_namespace == self.get_namespace()
        ]
        publishers = self.get_publishers_info_by_topic(topic)
        same = bool(own and publishers) and all(
            p.endpoint_gid[:12] == prefix for p in publishers for prefix in own
        )
        if same and topic not in self._same_participant_logged:
            self._same_participant_logged.add(topic)
            self.get_logger().info(
                f'{topic}: its publisher is in this process: a lapsed liveliness does not '
                'de-energise the valve (Fast DDS keeps none within one participant)'
            )
        return same

    def _log_driver_back(self, index: int, valve: int) -> None:
        topic = _topic(self.cylinders[index].namespace, f'valve_{"ab"[valve]}/gate')
        self.get_logger().info(f'{topic}: a publisher is alive again: following its gates')

    @guarded('gate QoS of {0}')
    def _on_gate_incompatible(self, topic: str, info: Any) -> None:
        """A gate publisher this subscription cannot match (logged once per topic)."""
        self.callback_count += 1
        if topic in self._incompatible_logged:
            return
        self._incompatible_logged.add(topic)
        policy = getattr(info.last_policy_kind, 'name', info.last_policy_kind)
        self.get_logger().error(
            f'{topic}: a publisher offers incompatible QoS ({policy}); its gates are not '
            f'heard. This plant requests liveliness with a lease of {self._lease_s} s '
            '(gate_liveliness_lease_s): a gate publisher must offer AUTOMATIC liveliness with '
            "a lease no longer (the valve driver's gate_liveliness_lease_s), or set the "
            "plant's to 0"
        )

    @guarded('plant step')
    def _on_timer(self) -> None:
        self.callback_count += 1
        t0 = time.perf_counter_ns()
        now_ns = self._now_ns()
        if now_ns == self._last_sample_ns:
            return  # a second call at the instant of the last sample (see the module docstring)
        # the clock went back without a jump callback (system time): go on from here
        if now_ns < self._last_ns:
            self._set_time(now_ns)
        if not self._started:
            # the plant runs from its creation; but a first step after a slow start-up
            # (executor creation, discovery) starts the clock of the plant here instead
            self._started = True
            if now_ns - self._last_ns > 2 * self._period_ns:
                self._set_time(now_ns)
        self._advance_to(now_ns)
        self._publish(now_ns)
        self._last_sample_ns = now_ns
        self._ticks.tick(now_ns, time.perf_counter_ns() - t0)

    @guarded('clock reset')
    def _on_clock_reset(self, now_ns: int) -> None:
        """Sim time went back: every cylinder restarts from its initial state at ``now_ns``."""
        self._restart(now_ns, keep_gates=False)
        self.get_logger().warning(
            f'clock jumped back to {now_ns * 1e-9:.6f} s: plant restarted from its initial state'
        )

    def _on_reset(self, request: Trigger.Request, response: Trigger.Response) -> Any:
        """``~/reset``: every cylinder back in its initial state now."""
        self.callback_count += 1
        try:
            now_ns = self._now_ns()
            self._restart(now_ns, keep_gates=True)
        except Exception as error:  # noqa: BLE001 - reported (strict: raised); the client told
            response.success = False
            response.message = f'reset failed: {error}'
            self.callback_errors.report('reset', error)
            return response
        response.success = True
        response.message = (
            f'{len(self.cylinders)} cylinder(s) back in the initial state at '
            f'{now_ns * 1e-9:.6f} s; fault times count from now'
        )
        self.get_logger().info(f'reset: {response.message}')
        return response

    def _restart(self, now_ns: int, *, keep_gates: bool) -> None:
        """Every cylinder in its initial state at ``now_ns``, the faults timed from then.

        ``keep_gates``: the valves stay as their live drivers last set them (a reset service:
        the driver sends gates only at edges, and a saturated duty has none); otherwise off
        (a clock reset: the drivers reset too and send both gates off).
        """
        self.resets += 1
        self._origin_ns = now_ns
        self._set_time(now_ns)
        self._ticks.restart()
        self._last_sample_ns = None
        if keep_gates:
            self._gates[:] = self._gate_heard & self._driver_alive
        else:
            self._gates[:] = False
            self._gate_heard[:] = False
        self._injected = []  # a reset clears the injected faults
        self._set_faults(self._scheduled, now_ns, go_on=False)
        self.array.reset()
        for cyl in self.cylinders:
            cyl.sensors.reset()
            cyl.failed = False

    # -- publishing ------------------------------------------------------------------
    def _look_up_subscriptions(self) -> None:
        """``publish_only_subscribed``: which topics of each cylinder have a subscriber now."""
        for cyl in self.cylinders:
            cyl.wanted = [
                p.get_subscription_count() > 0
                for p in (cyl.pub_encoder, cyl.pub_pa, cyl.pub_pb, cyl.pub_supply, cyl.pub_state)
            ]

    def _publish(self, now_ns: int) -> None:
        if self._only_subscribed and self.samples % self._wanted_every == 0:
            self._look_up_subscriptions()
        supply_due = self.samples % self._supply_every == 0
        state_due = self.samples % self._state_every == 0
        self.samples += 1
        states = self._states
        published = self.statistics.published
        t_s = (now_ns - self._origin_ns) / 1e9  # the faults' time
        for cyl in self.cylinders:
            s = states[cyl.index].tolist()  # Python floats in one call
            x, v, pa, pb = s[S_POSITION], s[S_VELOCITY], s[S_PRESSURE_A], s[S_PRESSURE_B]
            if not (math.isfinite(x) and math.isfinite(pa) and math.isfinite(pb)):
                if not cyl.failed:
                    self.get_logger().error(
                        f'plant state of cylinder {cyl.index} is not finite; publishing stopped'
                    )
                cyl.failed = True
                continue
            readings, valid = read_sensors(
                cyl.sensors, cyl.sensor_faults, cyl.faulted_channels, t_s, x, pa, pb
            )
            keys = cyl.keys
            wanted = cyl.wanted  # the sensors are read every sample all the same (filter states)
            if valid[0] and wanted[0]:
                enc = cyl.msg_encoder
                stamp(enc.header.stamp, now_ns)
                enc.position[0] = readings[0]
                cyl.pub_encoder.publish(enc)
                published[keys[0]] += 1
            if valid[1] and wanted[1]:
                _publish_pressure(cyl.pub_pa, cyl.msg_pa, now_ns, readings[1])
                published[keys[1]] += 1
            if valid[2] and wanted[2]:
                _publish_pressure(cyl.pub_pb, cyl.msg_pb, now_ns, readings[2])
                published[keys[2]] += 1
            if wanted[3] and supply_due:
                _publish_pressure(
                    cyl.pub_supply,
                    cyl.msg_supply,
                    now_ns,
                    float(self.array.plants[cyl.index].parameters.supply_pressure_pa),
                )
                published[keys[3]] += 1
            if wanted[4] and state_due:
                st = cyl.msg_state
                stamp(st.header.stamp, now_ns)
                position = st.position
                position[0] = x
                position[1] = s[S_OPENING_A]
                position[2] = s[S_OPENING_B]
                st.velocity[0] = v
                st.effort[0] = s[S_FORCE]
                cyl.pub_state.publish(st)
                published[keys[4]] += 1

    # -- parameters ------------------------------------------------------------------
    def _on_set_parameters(self, changes: list[Any]) -> SetParametersResult:
        ours = [c for c in changes if c.name in FAULT_PARAMETER_KEYS]
        injected = [c for c in changes if c.name == INJECT_FAULTS.name]
        if not ours and not injected:
            return SetParametersResult(successful=True)
        would_be = P.with_changes(self._fault_flat, ours)
        now_ns = self._now_ns()
        try:
            scheduled = faults_from_arrays(would_be, source=self._source)
            if not _same_table(would_be, self._fault_flat) and {c.name for c in ours} != set(
                FAULT_PARAMETER_KEYS
            ):
                raise ConfigError(self._source, 'faults', TIMED_FAULTS_TOGETHER)
            new = self._injection(injected[-1].value, now_ns) if injected else self._injected
        except (ConfigError, TypeError, ValueError) as error:
            return SetParametersResult(successful=False, reason=str(error))
        try:
            self._advance_to(now_ns)  # up to now with the faults so far
            self._set_faults(scheduled + new, now_ns)
        except Exception as error:  # noqa: BLE001 - never half a change: the old faults stay
            self.callback_errors.report('fault parameters', error)
            return SetParametersResult(successful=False, reason=f'faults: {error}')
        self._fault_flat = would_be
        self._scheduled, self._injected = scheduled, new
        self.get_logger().info(
            f'faults: {len(scheduled)} timed, '
            f'{sum(f.end_s > (now_ns - self._origin_ns) / 1e9 for f in new)} injected, set at '
            f'{(now_ns - self._origin_ns) / 1e9:.6f} s'
        )
        return SetParametersResult(successful=True)

    def _injection(self, text: str, now_ns: int) -> list[Fault]:
        """``inject_faults`` = ``text`` at ``now_ns``: the injected faults from now on.

        Those injected before and still active end now; the new ones start ``start_s`` after
        now. Raises :class:`ConfigError` naming the entry and key.
        """
        now_s = (now_ns - self._origin_ns) / 1e9
        ended = [
            dataclasses.replace(f, end_s=now_s) if f.active(now_s) else f
            for f in self._injected
            if f.start_s < now_s
        ]
        try:  # numbers as a scenario's faults: list reads them (rcl's reading: 5.0e5 a double)
            entries = load_yaml(text) if text.strip() else []
        except yaml.YAMLError as error:
            problem = str(error).splitlines()[0]
            raise ConfigError(self._source, INJECT_FAULTS.name, f'not YAML: {problem}') from None
        if entries is None:
            entries = []
        if isinstance(entries, list):
            entries = [{'start_s': 0.0, **e} if isinstance(e, dict) else e for e in entries]
        parsed = faults_from_parameters(entries, source=self._source, key=INJECT_FAULTS.name)
        return ended + [
            dataclasses.replace(f, start_s=f.start_s + now_s, end_s=f.end_s + now_s)
            for f in parsed
        ]

    def _inject(self, text: str, now_ns: int) -> None:
        """``inject_faults`` given at start: injected at ``now_ns`` beside the timed ones."""
        self._injected = self._injection(text, now_ns)
        self._set_faults(self._scheduled + self._injected, now_ns)

    # -- status ----------------------------------------------------------------------
    def _status(self) -> Status:
        """The plant's ``/diagnostics`` status (levels: the module docstring)."""
        late, skipped = self._ticks.late_ticks, self.skipped_s
        late_before, skipped_before = self._reported
        new_late = late - late_before if late >= late_before else late  # a benchmark window
        new_skipped = max(0.0, skipped - skipped_before)
        self._reported = (late, skipped)
        stroke = self.plant_parameters.cylinder.stroke_m
        x = self._states[:, S_POSITION]
        ends = [
            f'{cyl.namespace or "piston"} at x = {"0" if x[k] <= ENDSTOP_M else "L"}'
            for k, cyl in enumerate(self.cylinders)
            if x[k] <= ENDSTOP_M or x[k] >= stroke - ENDSTOP_M
        ]
        faults = [
            ' '.join(filter(None, (self.faults[k].kind, self.faults[k].target)))
            for k in self._active
        ]
        released = int(np.count_nonzero(~self._driver_alive))
        failed = [cyl.index for cyl in self.cylinders if cyl.failed]
        problems = [f'cylinders {failed}: state not finite, publishing stopped'] if failed else []
        warnings = []
        if faults:
            warnings.append(f'fault active: {", ".join(faults)}')
        if ends:
            warnings.append(f'end stop: {", ".join(ends)}')
        if released:
            warnings.append(f'{released} valve(s) released: no live driver')
        if new_late:
            warnings.append(f'{new_late} late ticks')
        if new_skipped:
            warnings.append(f'{new_skipped:.3f} s skipped (stalled)')
        level = ERROR if problems else WARN if warnings else OK
        idle = 'holding the initial state until start' if self._holding else 'running'
        return Status(
            level,
            '; '.join(problems + warnings) or idle,
            {
                't_s': (self._last_ns - self._origin_ns) * 1e-9,
                'holding_for_start': self._holding,
                'active_faults': faults or 'none',
                'end_stop': ends or 'none',
                'position_m': [float(v) for v in x],
                'supply_pressure_pa': float(self.array.plants[0].parameters.supply_pressure_pa),
                'valves_released': released,
                'late_ticks': new_late,
                'skipped_s': new_skipped,
                'samples': self.samples,
                'pressure_substeps': self.array.plants[0].pressure_substeps,
                'resets': self.resets,
                'callback_errors': self.callback_errors.count,
            },
        )

    # -- results ---------------------------------------------------------------------
    @property
    def supply_air_mass_kg(self) -> float:
        """Air mass drawn from the supply since the start by the first cylinder [kg]."""
        return float(self._states[0, S_SUPPLY_MASS])

    def _figures(self) -> dict[str, Any]:
        """What the statistics report of the node itself (:class:`NodeStatistics`)."""
        return {
            'rate_hz': 1.0 / self.publish_period_s,
            'namespaces': [c.namespace for c in self.cylinders],
            'cylinders': len(self.cylinders),
            'samples': self.samples,
            'skipped_s': self.skipped_s,
            'resets': self.resets,
            'driver_losses': self.driver_losses,
            'final_position_m': [float(x) for x in self._states[:, S_POSITION]],
            'air_consumption_kg': [float(m) for m in self._states[:, S_SUPPLY_MASS]],
        }


def main(args: list[str] | None = None) -> int:
    return run_node(PlantSimulator, NODE_NAME, args)


if __name__ == '__main__':
    raise SystemExit(main())
