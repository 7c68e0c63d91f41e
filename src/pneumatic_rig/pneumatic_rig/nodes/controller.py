"""controller: the rig's PID in position or force mode, and its duty-cycle law, as a ROS 2 node.

A thin adapter over :class:`pneumatic_rig_model.controller.RigController`. Each sample
publishes ``valve_a/duty_cycle``, ``valve_b/duty_cycle`` and ``control_effort`` (u in
[-1, 1]; with ``publish_only_subscribed`` only while something subscribes to it).

Sampling (``trigger``):

* ``sensor`` (default): sampled as the dSPACE/PSoC loop is, on the sensor reading: the
  samples lie on a grid of period ``sample_period_s`` (placed half a period before the
  first reading, and during the first ``GRID_SETTLE_SAMPLES`` samples moved earlier to a
  reading that comes earlier in its slot: a late first reading would otherwise leave the
  readings near the slot boundaries, where latency jitter drops them), and sample k is
  computed as soon as the readings it needs carry a stamp at or after grid point k
  (position and open-loop mode: ``encoder/position``; force mode: both chamber
  pressures). The loop latency is then the transport and compute time only, and under
  sim time the result does not depend on the order in which callbacks run
  (deterministic lockstep). A grid point without a reading counts as a missed deadline,
  and the PID's dt covers the gap.
* ``timer``: a timer at ``sample_period_s`` uses the latest readings.

The setpoint used is the latest one received strictly before the sample's time (ROS
time), so a setpoint published at the same instant as the sample never races it.

Modes: ``position`` (setpoint in m), ``force`` (setpoint in N, force estimated from the
chamber pressures), ``open_loop`` (u = setpoint, clipped to [-1, 1]; no PID). The gains
``pid.*`` change at run time, validated by building the new gains and by the PID core for
the loop's state and for every error and sample time the loop can produce (refused with the
core's message, naming the ``pid.*`` parameter; the old gains kept); the rest is read-only.

Bad input never reaches the PID: a setpoint that is NaN, infinite or out of range
(position: outside [0, ``cylinder.stroke_m``]; force: outside what the supply can push,
[-(p_s - p_atm) A_b, (p_s - p_atm) A_a]; open loop: only non-finite ones, the rest is
clipped) and a non-finite reading are rejected with a throttled warning naming the topic,
the last valid value kept. A reading stamped before the latest one (late, out of order) is
dropped. A reading after more than ``reading_timeout_s`` without one (a sensor or plant
that stopped) restarts the PID instead of integrating the gap. A backward jump of the
clock (sim time reset), and the service ``~/reset`` (``std_srvs/srv/Trigger``), restart the
controller likewise (the last setpoint is kept).

``/diagnostics`` every ``diagnostics_period_s`` (task ``control``): WARN when, since the last
status, samples were missed, inputs rejected, the PID restarted for want of readings, or u
was saturated at +-1 in more than half of the samples; OK otherwise (controlling, or waiting
for a setpoint); figures: mode, gains, last u and error, counts (docs/DIAGNOSTICS.md).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

from pneumatic_rig_model.closed_loop import GRID_SETTLE_SAMPLES, SampleGrid
from pneumatic_rig_model.controller import ControllerParameters, RigController
from pneumatic_rig_model.cylinder_geometry import with_datasheet_geometry
from pneumatic_rig_model.duty_cycle import duty_cycle_law
from pneumatic_rig_model.errors import ConfigError
from pneumatic_rig_model.pid import GainError, SignalBounds
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from sensor_msgs.msg import FluidPressure, JointState
from std_msgs.msg import Float64

from ..configuration.node_parameters import CONTROLLER_PARAMETERS as SPECS
from ..configuration.node_parameters import PID_SPECS, controller_input_topics
from ..configuration.rig_check import controller_setpoint_range
from . import parameters as P
from .callback_guard import CallbackErrors, guarded
from .common import fast_now_ns, on_clock_reset, reset_service, run_node, stamp_ns
from .diagnostics import OK, WARN, NodeDiagnostics, Status
from .node_statistics import NodeStatistics, SampleTiming
from .qos import rig_qos

NODE_NAME = 'controller'
__all__ = ['GRID_SETTLE_SAMPLES', 'Controller', 'controller_parameters', 'main']
_CORE_KEYS = P.names(PID_SPECS) | {
    'sample_period_s',
    'mode',
    'duty_cycle_law',
    'cylinder.piston_area_a_m2',
    'cylinder.piston_area_b_m2',
    'ambient_pressure_pa',
}


def controller_parameters(flat: dict[str, Any], *, source: str) -> ControllerParameters:
    """ControllerParameters from the node's flat parameters (open_loop read as position).

    A rig file in datasheet terms (``cylinder.bore_m``, ...) gives the areas as the plant
    derives them (:func:`~pneumatic_rig_model.cylinder_geometry.with_datasheet_geometry`).
    """
    geometry = with_datasheet_geometry(flat, source=source)
    core = {k: v for k, v in geometry.items() if k in _CORE_KEYS}
    if core.get('mode') == 'open_loop':
        core['mode'] = 'position'
    return ControllerParameters.from_parameters(core, source=source)


class Controller(Node):
    """The controller node (see the module docstring)."""

    def __init__(self, node_name: str = NODE_NAME, **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        self.callback_errors = CallbackErrors(self.get_fully_qualified_name(), self.get_logger())
        P.declare(self, SPECS)
        self._source = self.get_fully_qualified_name()
        self._flat = P.flat_values(self, SPECS)
        parameters = controller_parameters(self._flat, source=self._source)
        self.mode = self._flat['mode']
        self.core = RigController(parameters)
        self._law = duty_cycle_law(parameters.duty_cycle_law)
        self._period_ns = round(parameters.sample_period_s * 1e9)
        self._period_s = self._period_ns * 1e-9
        self.callback_count = 0
        self.sample_count = 0
        self.readings_heard = 0  # accepted readings (a timer-triggered loop samples without)
        self.missed_deadlines = 0
        self.late_readings = 0
        self.rejected: dict[str, int] = {
            'setpoint': 0,
            'encoder/position': 0,
            'chamber_a/pressure': 0,
            'chamber_b/pressure': 0,
        }
        self.restarts = 0
        self.resets = 0
        self.last_error = math.nan
        self.last_effort = math.nan
        self.saturated_samples = 0  # samples with u at -1 or +1
        self._timing = SampleTiming()  # the longest run of missed samples, late samples
        self.statistics = NodeStatistics(
            self,
            self._figures,
            windowed={
                'window_samples': 'sample_count',
                'missed_deadlines': 'missed_deadlines',
                'late_readings': 'late_readings',
            },
            timing=self._timing,
        )
        self._setpoint_range = self._range(self._flat)
        self._reading_timeout_ns = round(self._flat['reading_timeout_s'] * 1e9)
        # latest readings: value and stamp [ns]
        self._x = 0.0
        self._x_ns = -1
        self._pa = 0.0
        self._pa_ns = -1
        self._pb = 0.0
        self._pb_ns = -1
        # setpoint: latest (value, receive time [ns]) and the one before it
        self._sp = None
        self._sp_ns = 0
        self._sp_prev = None
        self._now_ns = fast_now_ns(self.get_clock())
        # the sample grid (trigger sensor), the core's: simulate samples on the same instants
        self._grid = SampleGrid(self._period_ns)
        # the compiled PID, law and grid loaded now, not in the first sample
        self.core.load_kernels()
        self._grid.load_kernels()
        self._last_sample_ns: int | None = None
        qos = rig_qos(self.get_parameter('qos_depth').value)
        self._pub_u = self.statistics.publisher(Float64, 'control_effort', qos)
        self._pub_a = self.statistics.publisher(Float64, 'valve_a/duty_cycle', qos)
        self._pub_b = self.statistics.publisher(Float64, 'valve_b/duty_cycle', qos)
        self._keys = (self._pub_u.topic_name, self._pub_a.topic_name, self._pub_b.topic_name)
        self._msg_u = Float64()
        self._only_subscribed = self.get_parameter('publish_only_subscribed').value
        self._effort_wanted = True
        # samples between subscription look-ups
        self._lookup_every = max(1, round(0.1 / self._period_s))
        self._msg_a = Float64()
        self._msg_b = Float64()
        self.create_subscription(Float64, 'setpoint', self._on_setpoint, qos)
        trigger = self._flat['trigger']
        sensor_trigger = self._sensor_trigger = trigger == 'sensor'
        inputs = controller_input_topics(self.mode)
        #: what the status names while no reading came (its full name: a namespace typo shows)
        self._reading_topic = self.resolve_topic_name(inputs[0])
        readings = {
            'encoder/position': (
                JointState,
                self._on_encoder_trigger if sensor_trigger else self._on_encoder,
            ),
            'chamber_a/pressure': (
                FluidPressure,
                self._on_pa_trigger if sensor_trigger else self._on_pa,
            ),
            'chamber_b/pressure': (
                FluidPressure,
                self._on_pb_trigger if sensor_trigger else self._on_pb,
            ),
        }
        for topic in inputs:
            msgtype, callback = readings[topic]
            self.create_subscription(msgtype, topic, callback, qos)
        if not sensor_trigger:
            self.create_timer(self._period_s, self._on_timer)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self._jump_handle = on_clock_reset(self, self._on_clock_reset)
        reset_service(self, self._on_reset)
        # samples, missed, rejected, restarts, saturated at the last status
        self._reported = (0, 0, 0, 0, 0)
        self.diagnostics = NodeDiagnostics(self, 'control', self._status)
        self.get_logger().info(
            f'{self.mode} control, {parameters.duty_cycle_law} law, sample period '
            f'{parameters.sample_period_s} s ({trigger}-triggered)'
        )

    @staticmethod
    def _range(flat: dict[str, Any]) -> tuple[float, float, str]:
        """The valid setpoints ``(low, high, unit)`` of the mode.

        Open loop: any finite value (clipped).
        """
        mode = flat['mode']
        low, high = controller_setpoint_range(flat, mode)
        return low, high, 'm' if mode == 'position' else ('N' if mode == 'force' else 'u')

    # -- inputs ----------------------------------------------------------------------
    @guarded('setpoint')
    def _on_setpoint(self, msg: Float64) -> None:
        self.callback_count += 1
        value = msg.data
        low, high, unit = self._setpoint_range
        if not (low <= value <= high) or not math.isfinite(value):  # NaN fails the comparisons
            self.rejected['setpoint'] += 1
            self.get_logger().warning(
                f'setpoint: {value!r} rejected (valid: [{low:g}, {high:g}] {unit}, finite); '
                f'keeping {self._sp!r}',
                throttle_duration_sec=1.0,
            )
            return
        self._sp_prev = self._sp
        self._sp = value
        self._sp_ns = self._now_ns()

    def _encoder_value(self, msg: JointState) -> bool:
        """Take the reading of joint ``piston`` (or the only joint).

        False if there is none to use.
        """
        names = msg.name
        index = 0
        if names and names[0] != 'piston':
            if 'piston' in names:
                index = names.index('piston')
            elif len(names) > 1:
                return False
        position = msg.position
        if len(position) <= index:
            return False
        x = position[index]
        if not math.isfinite(x):
            self.rejected['encoder/position'] += 1
            self.get_logger().warning(
                f'encoder/position: {x!r} rejected (not finite); keeping {self._x!r}',
                throttle_duration_sec=1.0,
            )
            return False
        t = stamp_ns(msg.header.stamp)
        if t < self._x_ns:
            self.late_readings += 1
            return False
        self._x = x
        self._x_ns = t
        self.readings_heard += 1
        return True

    def _pa_value(self, msg: FluidPressure) -> bool:
        t, p = stamp_ns(msg.header.stamp), msg.fluid_pressure
        if not math.isfinite(p):
            self.rejected['chamber_a/pressure'] += 1
            self.get_logger().warning(
                f'chamber_a/pressure: {p!r} rejected (not finite); keeping {self._pa!r}',
                throttle_duration_sec=1.0,
            )
            return False
        if t < self._pa_ns:
            self.late_readings += 1
            return False
        self._pa = p
        self._pa_ns = t
        self.readings_heard += 1
        return True

    def _pb_value(self, msg: FluidPressure) -> bool:
        t, p = stamp_ns(msg.header.stamp), msg.fluid_pressure
        if not math.isfinite(p):
            self.rejected['chamber_b/pressure'] += 1
            self.get_logger().warning(
                f'chamber_b/pressure: {p!r} rejected (not finite); keeping {self._pb!r}',
                throttle_duration_sec=1.0,
            )
            return False
        if t < self._pb_ns:
            self.late_readings += 1
            return False
        self._pb = p
        self._pb_ns = t
        self.readings_heard += 1
        return True

    @guarded('encoder/position')
    def _on_encoder(self, msg: JointState) -> None:
        self.callback_count += 1
        self._encoder_value(msg)

    @guarded('chamber_a/pressure')
    def _on_pa(self, msg: FluidPressure) -> None:
        self.callback_count += 1
        self._pa_value(msg)

    @guarded('chamber_b/pressure')
    def _on_pb(self, msg: FluidPressure) -> None:
        self.callback_count += 1
        self._pb_value(msg)

    @guarded('encoder/position')
    def _on_encoder_trigger(self, msg: JointState) -> None:
        self.callback_count += 1
        if self._encoder_value(msg) and self._x_ns >= self._grid.next_due_ns:
            self._sample(self._x_ns)

    @guarded('chamber_a/pressure')
    def _on_pa_trigger(self, msg: FluidPressure) -> None:
        self.callback_count += 1
        if self._pa_value(msg):
            self._sample_pressures_if_due()

    @guarded('chamber_b/pressure')
    def _on_pb_trigger(self, msg: FluidPressure) -> None:
        self.callback_count += 1
        if self._pb_value(msg):
            self._sample_pressures_if_due()

    def _sample_pressures_if_due(self) -> None:
        """Sample once both chamber pressures have reached the grid's next instant."""
        t = min(self._pa_ns, self._pb_ns)
        if t >= self._grid.next_due_ns:
            self._sample(t)

    def _on_timer(self) -> None:
        self.callback_count += 1
        self._sample(self._now_ns())

    def _restart(self) -> None:
        self.core.reset()
        self._grid.restart()
        self._last_sample_ns = None

    @guarded('clock reset')
    def _on_clock_reset(self, now_ns: int) -> None:
        """Sim time went back: restart as if created at ``now_ns`` (the setpoint is kept)."""
        self._reset()
        self.get_logger().warning(
            f'clock jumped back to {now_ns * 1e-9:.6f} s: controller restarted'
        )

    def _on_reset(self) -> str:
        """``~/reset``: the PID and the sample grid restart (the last setpoint is kept)."""
        self._reset()
        return 'controller restarted (integrator cleared; the setpoint kept)'

    def _reset(self) -> None:
        self.resets += 1
        self._restart()
        self._x_ns = self._pa_ns = self._pb_ns = -1
        self._sp_prev = self._sp
        self._sp_ns = -1

    def _status(self) -> Status:
        """The controller's ``/diagnostics`` status (levels: the module docstring)."""
        rejected = sum(self.rejected.values())
        now = (
            self.sample_count,
            self.missed_deadlines,
            rejected,
            self.restarts,
            self.saturated_samples,
        )
        samples, missed, new_rejected, restarts, saturated = (
            max(0, a - b) for a, b in zip(now, self._reported, strict=True)
        )
        self._reported = now
        warnings = []
        if samples and self.readings_heard == 0:  # on its timer, with no reading at all
            warnings.append(f'sampling with no reading on {self._reading_topic}')
        if missed:
            warnings.append(f'{missed} samples missed')
        if new_rejected:
            warnings.append(f'{new_rejected} inputs rejected')
        if restarts:
            warnings.append('restarted: no readings')
        if samples and saturated * 2 > samples:
            warnings.append(f'saturated (u at +-1) in {saturated} of {samples} samples')
        if warnings:
            level, message = WARN, '; '.join(warnings)
        elif self._sp is None:
            level, message = OK, 'waiting for a setpoint'
        elif self.readings_heard == 0:  # a setpoint, no reading yet: its sensors elsewhere?
            level, message = OK, f'waiting for readings ({self._reading_topic})'
        else:
            level, message = OK, f'{self.mode} control'
        return Status(
            level,
            message,
            {
                'mode': self.mode,
                'sample_period_s': self._period_s,
                'pid_p': self.core.pid.gains.p,
                'pid_i': self.core.pid.gains.i,
                'pid_d': self.core.pid.gains.d,
                'setpoint': self._sp if self._sp is not None else 'none',
                'last_error': self.last_error,
                'last_effort': self.last_effort,
                'samples': self.sample_count,
                'missed_samples': self.missed_deadlines,
                'saturated_samples': self.saturated_samples,
                'rejected': rejected,
                'restarts': self.restarts,
                'resets': self.resets,
                'callback_errors': self.callback_errors.count,
            },
        )

    # -- the sample ------------------------------------------------------------------
    @guarded('control sample')
    def _sample(self, t_ns: int) -> None:
        period = self._period_ns
        last = self._last_sample_ns
        if last is not None and t_ns - last > self._reading_timeout_ns:
            self.restarts += 1
            self.get_logger().warning(
                f'no reading for {(t_ns - last) * 1e-9:.3f} s: controller restarted',
                throttle_duration_sec=1.0,
            )
            self._restart()
            last = None
        self._grid.place(t_ns)
        slots = 1 if last is None else round((t_ns - last) / period)
        self._last_sample_ns = t_ns
        # the latest setpoint received strictly before the sample (never one of the same instant)
        setpoint = self._sp if self._sp_ns < t_ns else self._sp_prev
        if setpoint is None:
            return  # nothing to track yet: no command (the valve driver stays de-energised)
        dt = self._period_s
        if slots > 1:  # samples of a loop that controls; waiting for a setpoint misses none
            self.missed_deadlines += slots - 1
            self._timing.missed(slots - 1)
            dt = slots * self._period_s
        if self.mode == 'open_loop':
            u = -1.0 if setpoint < -1.0 else (1.0 if setpoint > 1.0 else float(setpoint))
            duty_a, duty_b = self._law(u)
        else:
            u, duty_a, duty_b = self.core.update(setpoint, self._x, self._pa, self._pb, dt)
            self.last_error = setpoint - (
                self._x
                if self.mode == 'position'
                else self.core.measured_value(self._x, self._pa, self._pb)
            )
        self.sample_count += 1
        self.last_effort = u
        if u <= -1.0 or u >= 1.0:
            self.saturated_samples += 1
        # the duty cycles first: they are on the loop's critical path, the effort is for the record
        self._msg_a.data = duty_a
        self._pub_a.publish(self._msg_a)
        self._msg_b.data = duty_b
        self._pub_b.publish(self._msg_b)
        published, keys = self.statistics.published, self._keys
        published[keys[1]] += 1
        published[keys[2]] += 1
        if self._only_subscribed and self.sample_count % self._lookup_every == 1:
            self._effort_wanted = self._pub_u.get_subscription_count() > 0
        if self._effort_wanted:
            self._msg_u.data = u
            self._pub_u.publish(self._msg_u)
            published[keys[0]] += 1
        if self._sensor_trigger and self._now_ns() - t_ns > period:
            self._timing.late_samples += 1  # computed more than a period after its instant

    def _figures(self) -> dict[str, Any]:
        """What the statistics report of the node itself (:class:`NodeStatistics`)."""
        return {
            'sample_period_s': self._period_s,
            'samples': self.sample_count,
            'rejected': dict(self.rejected),
            'restarts': self.restarts,
            'resets': self.resets,
            'last_error': self.last_error,
            'setpoint': self._sp,
        }

    def _signal_bounds(self) -> SignalBounds | None:
        """What this loop can feed its PID, for the core's check of new gains.

        Errors up to twice the span of the valid setpoints (a reading may lie outside it:
        noise, an end stop's give; position: 2 x the stroke); sample times from one period
        to the reading timeout plus a period (a longer gap restarts the PID). None if the
        setpoints are unbounded (no ``cylinder.stroke_m`` or ``supply_pressure_pa``): then
        the core checks the gains for the current state only.
        """
        low, high, _ = self._setpoint_range
        span = high - low
        if not 0.0 < span < math.inf:
            return None
        period = self._period_s
        return SignalBounds(
            error=2.0 * span,
            dt_min_s=period,
            dt_max_s=max(period, self._reading_timeout_ns * 1e-9) + period,
        )

    def _on_set_parameters(self, changes: list[Any]) -> SetParametersResult:
        ours = [c for c in changes if c.name in P.names(PID_SPECS)]
        if not ours:
            return SetParametersResult(successful=True)
        would_be = P.with_changes(self._flat, ours)
        try:
            parameters = controller_parameters(would_be, source=self._source)
            self.core.pid.set_gains(parameters.gains, bounds=self._signal_bounds())
        except GainError as error:  # the core refuses them for this loop: name the parameter
            reason = str(ConfigError(self._source, 'pid.' + error.field, error.reason))
            return SetParametersResult(successful=False, reason=reason)
        except (ConfigError, ValueError) as error:
            return SetParametersResult(successful=False, reason=str(error))
        self._flat = would_be
        self.core.parameters = dataclasses.replace(self.core.parameters, gains=parameters.gains)
        self.get_logger().info('new gains: ' + ', '.join(f'{c.name} = {c.value}' for c in ours))
        return SetParametersResult(successful=True)


def main(args: list[str] | None = None) -> int:
    return run_node(Controller, NODE_NAME, args)


if __name__ == '__main__':
    raise SystemExit(main())
