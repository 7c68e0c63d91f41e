"""valve_driver: duty cycles -> solenoid gate edges, as the PWM peripheral of the rig does.

A thin adapter over two :class:`pneumatic_rig_model.pwm.Pwm` (double-buffered duty
register latched at each period start; LASHIP period 0.033 s):

* ``valve_a/duty_cycle``, ``valve_b/duty_cycle`` (std_msgs/Float64, in [0, 1]): a command
  first advances the PWM to ``now`` (edges due up to now are published with the duty
  latched before), then writes the duty register. So a command received at a period
  start never changes that period, whichever callback runs first: deterministic.
* ``valve_a/gate``, ``valve_b/gate`` (std_msgs/Bool) are published at the PWM edges: one
  re-armed timer per valve fires at the next edge (:meth:`Pwm.next_edge_s`). Under sim
  time the clock owner steps ``/clock`` to those instants, so in lockstep an edge is
  published at its exact time (ns-rounded up); in real time the error is the timer's
  wake-up latency. The state of both gates (off) is published once when the driver starts
  (at its first duty command, when the plant listens), restarts (clock reset) or fails safe,
  whatever the controller sends. A subscriber that joins later is sent the state again
  (looked up every ``READER_LOOKUP_EVERY`` commands).
* Liveliness: the gate publishers offer DDS AUTOMATIC liveliness with the lease
  ``gate_liveliness_lease_s`` (:func:`~pneumatic_rig.nodes.qos.gate_qos`): the middleware
  asserts it from its own thread, so a plant watching it de-energises the valves of a
  driver that was killed or stopped (``plant_simulator``).
* Fail-safe: if a valve's duty command is older than ``command_timeout_s``, both valves
  are de-energised at once (PWMs reset, gates off) with a warning (before the first command
  since the start or a reset, when they are off anyway, as information); the next command
  re-arms them from the next period start. A command only notes its time: one watchdog
  timer is armed at the deadline (the older of the two last commands + the timeout) and,
  when it fires, fails safe or re-arms at the deadline the commands meanwhile moved it to
  (one timer wake-up per timeout instead of a timer reset per command).
* Time jumps and stalls: the past is not replayed. When a callback finds an edge of a
  valve due more than a period ago (``/clock`` jumped forward, the process was stopped or
  starved), that valve's PWM resumes at the current time: the edges on the way are skipped,
  the period in progress is off and the duty in the register applies from the next period
  start; the state of both gates is published once and the skipped time logged once. So
  one callback publishes at most ``MAX_EDGES_PER_CALLBACK`` edges per valve, whatever the
  period, the clock or the scheduling (and a steady gate costs one step however long:
  :meth:`Pwm.advance`).
* Two controllers: more than one publisher on a duty topic is warned about once (looked up
  with the gate subscribers; a killed publisher counts until DDS discovery forgets it).
* Bad commands: a duty cycle that is NaN, infinite or outside [0, 1] is rejected with a
  throttled warning naming the topic; the last valid duty stays in the register, and a
  rejected command does not count as a command for the fail-safe (a controller sending
  only garbage is a dead controller).
* A backward jump of the clock (sim time reset), and the service ``~/reset``
  (``std_srvs/srv/Trigger``), restart the driver as if it had just been created at that
  time: PWMs reset (gates off), waiting for commands.
* ``/diagnostics`` every ``diagnostics_period_s`` (task ``valves``): ERROR while failed safe
  after commands stopped; WARN when commands were rejected or PWM time skipped since the
  last status, or two controllers command a valve; OK otherwise (driving, or waiting for
  the first command); figures: PWM period, duties, gates (docs/DIAGNOSTICS.md).

PWM time is the node's ROS time minus the time the node started (0 under sim time).
``pwm.period_s`` and ``command_timeout_s`` change at run time (validated; a new period
takes effect at the next period start).
"""

from __future__ import annotations

import math
from typing import Any

from pneumatic_rig_model.closed_loop import MAX_EDGES_PER_CALLBACK
from pneumatic_rig_model.errors import ConfigError
from pneumatic_rig_model.pwm import Pwm
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from std_msgs.msg import Bool, Float64

from ..configuration.node_parameters import VALVE_DRIVER_PARAMETERS as SPECS
from . import parameters as P
from .callback_guard import CallbackErrors, guarded
from .common import fast_now_ns, on_clock_reset, reset_service, run_node
from .diagnostics import ERROR, OK, WARN, NodeDiagnostics, Status
from .node_statistics import NodeStatistics
from .qos import gate_qos, rig_qos

NODE_NAME = 'valve_driver'

VALVES = ('a', 'b')
#: Duty commands between two look-ups of a gate topic's subscriptions and a duty topic's
#: publishers (see ``_look_up_peers``).
READER_LOOKUP_EVERY = 100


class ValveDriver(Node):
    """The valve driver node (see the module docstring)."""

    def __init__(self, node_name: str = NODE_NAME, **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        self.callback_errors = CallbackErrors(self.get_fully_qualified_name(), self.get_logger())
        P.declare(self, SPECS)
        source = self.get_fully_qualified_name()
        period = self.get_parameter('pwm.period_s').value
        min_pulse = self.get_parameter('pwm.min_pulse_width_s').value
        try:
            self.pwm = {v: Pwm(period, min_pulse_width_s=min_pulse) for v in VALVES}
        except ValueError as error:
            raise ConfigError(source, 'pwm.min_pulse_width_s', str(error)) from None
        self.pwm['a'].load_kernels()  # now, not in the first callback
        self._timeout_s = self.get_parameter('command_timeout_s').value
        self._timeout_ns = round(self._timeout_s * 1e9)
        lease_s = self.get_parameter('gate_liveliness_lease_s').value
        self._clock_ns = fast_now_ns(self.get_clock())
        self._origin_ns = self._clock_ns()
        self.callback_count = 0
        self.failsafe_active = False
        self.failsafe_count = 0
        self.rejected = {v: 0 for v in VALVES}
        self._rejection_warned_ns: dict[str, int | None] = {v: None for v in VALVES}
        self.resets = 0
        self.skips = 0  # jumps or stalls the PWMs resumed after
        self.skipped_s = 0.0  # PWM time skipped by them [s]
        self.statistics = NodeStatistics(
            self, self._figures, windowed={'window_failsafes': 'failsafe_count'}
        )
        # when each valve's duty was last commanded [ns]; before the first command (and after a
        # fail-safe or a clock reset) the time the wait for it began
        self._commanded_ns = {v: self._origin_ns for v in VALVES}
        self._commanded = {v: False for v in VALVES}
        self._scheduled_s: dict[str, float | None] = {v: None for v in VALVES}
        self._gate_msg = Bool()
        depth = self.get_parameter('qos_depth').value
        qos = rig_qos(depth)
        gates = gate_qos(depth, lease_s)
        self._pub = {v: self.statistics.publisher(Bool, f'valve_{v}/gate', gates) for v in VALVES}
        # subscriptions when the gate states were last published to all (None: not yet)
        self._gate_readers: dict[str, int | None] = {v: None for v in VALVES}
        self._commands = {v: 0 for v in VALVES}
        self._pub_key = {v: self._pub[v].topic_name for v in VALVES}
        self._duty_sub = {
            'a': self.create_subscription(Float64, 'valve_a/duty_cycle', self._on_duty_a, qos),
            'b': self.create_subscription(Float64, 'valve_b/duty_cycle', self._on_duty_b, qos),
        }
        self._many_commanders = {v: False for v in VALVES}  # warned: several duty publishers
        self._edge_timer = {
            v: self.create_timer(period, lambda v=v: self._on_edge_timer(v)) for v in VALVES
        }
        for timer in self._edge_timer.values():
            timer.cancel()
        self._watchdog = self.create_timer(self._timeout_s, self._on_watchdog)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self._jump_handle = on_clock_reset(self, self._on_clock_reset)
        reset_service(self, self._on_reset)
        self.commands_received = 0  # valid duty commands since the start or the last reset
        self._reported = (0, 0)  # rejected commands and skips at the last status
        self.diagnostics = NodeDiagnostics(self, 'valves', self._status)
        self.get_logger().info(
            f'PWM period {period} s, fail-safe after {self._timeout_s} s without a command, '
            f'gate liveliness lease {lease_s} s'
        )

    # -- time ------------------------------------------------------------------------
    def _now_s(self) -> float:
        return (self._clock_ns() - self._origin_ns) * 1e-9

    def _advance(self, valve: str, t_s: float) -> None:
        """Publish the valve's edges up to ``t_s`` (callbacks :meth:`_catch_up` first)."""
        pwm = self.pwm[valve]
        edges = pwm.advance(t_s if t_s > pwm.t_now_s else pwm.t_now_s)
        if len(edges) > MAX_EDGES_PER_CALLBACK:  # never after _catch_up; a guard all the same
            edges = edges[-1:]
        for _, state in edges:
            self._publish_gate(valve, state)

    def _catch_up(self, now_s: float) -> None:
        """Resume the PWMs at ``now_s`` if an edge was due more than a period ago.

        A jump of the clock or a stall of the process: the edges on the way are not replayed
        (see the module docstring); the duty register is kept and applies from the next
        period start. The state of both gates is published, the skipped time logged once.
        """
        late = {}
        for valve in VALVES:
            pwm = self.pwm[valve]
            late_s = now_s - pwm.next_edge_s()  # -inf: no edge to come
            if late_s > pwm.period_s:
                late[valve] = late_s
        if not late:
            return
        for valve in late:
            self.pwm[valve].skip_to(now_s)
            self._scheduled_s[valve] = None
            self._schedule(valve, now_s)
        skipped_s = max(late.values())
        self.skips += 1
        self.skipped_s += skipped_s
        self._publish_states()
        self.get_logger().warning(
            f'{skipped_s:.3f} s of PWM edges skipped (clock jump or stall) on valve '
            f'{" and ".join(late)}: resumed at {now_s:.6f} s, the duty from the next period '
            'start',
            throttle_duration_sec=5.0,
        )

    def _publish_states(self) -> None:
        """Publish the state of both gates to every subscriber (and note how many there are)."""
        for valve in VALVES:
            self._publish_gate(valve, self.pwm[valve].gate)
            self._gate_readers[valve] = self._pub[valve].get_subscription_count()

    def _publish_gate(self, valve: str, state: bool) -> None:
        msg = self._gate_msg
        msg.data = state
        self._pub[valve].publish(msg)
        self.statistics.published[self._pub_key[valve]] += 1

    def _schedule(self, valve: str, now_s: float) -> None:
        """Arm the valve's edge timer at its next edge (or cancel it if there is none)."""
        edge_s = self.pwm[valve].next_edge_s()
        timer = self._edge_timer[valve]
        if edge_s == math.inf:
            self._scheduled_s[valve] = None
            timer.cancel()
            return
        if self._scheduled_s[valve] == edge_s and not timer.is_canceled():
            return
        self._scheduled_s[valve] = edge_s
        delay_ns = max(1, math.ceil((edge_s - now_s) * 1e9))
        timer.timer_period_ns = delay_ns
        timer.reset()

    # -- callbacks -------------------------------------------------------------------
    def _on_duty_a(self, msg: Float64) -> None:
        duty = msg.data
        if 0.0 <= duty <= 1.0:  # NaN fails both comparisons
            self._on_duty('a', duty)
        else:
            self._reject('a', duty)

    def _on_duty_b(self, msg: Float64) -> None:
        duty = msg.data
        if 0.0 <= duty <= 1.0:
            self._on_duty('b', duty)
        else:
            self._reject('b', duty)

    def _reject(self, valve: str, duty: float) -> None:
        """A duty cycle outside [0, 1] or not finite: counted, warned (at most 1/s per valve)."""
        self.callback_count += 1
        self.rejected[valve] += 1
        now_ns = self._clock_ns()
        last = self._rejection_warned_ns[valve]
        if last is not None and 0 <= now_ns - last < 1_000_000_000:
            return
        self._rejection_warned_ns[valve] = now_ns
        self.get_logger().warning(
            f'valve_{valve}/duty_cycle: {duty!r} rejected (a duty cycle is in [0, 1]); keeping '
            f'{self.pwm[valve].duty_cycle!r}'
        )

    @guarded('valve_{0}/duty_cycle')
    def _on_duty(self, valve: str, duty: float) -> None:
        self.callback_count += 1
        now_ns = self._clock_ns()
        now_s = (now_ns - self._origin_ns) * 1e-9
        self._catch_up(now_s)
        self._advance(valve, now_s)
        if self._gate_readers[valve] is None:  # the first command since the start
            self._publish_states()
        commands = self._commands[valve] = self._commands[valve] + 1
        self.commands_received += 1
        if commands % READER_LOOKUP_EVERY == 1:
            self._look_up_peers(valve)
        self.pwm[valve].set_duty_cycle(duty)
        self._commanded_ns[valve] = now_ns
        self._commanded[valve] = True
        if self.failsafe_active:
            self.failsafe_active = False
            for other in VALVES:  # the other valve's command is due within a timeout from here
                if not self._commanded[other]:
                    self._commanded_ns[other] = now_ns
            self._arm_watchdog(now_ns)
            if self.commands_received > 1:
                self.get_logger().info('duty commands again: valves re-armed')
        if self.commands_received == 1:
            self.get_logger().info('first duty command: valves armed')
        self._schedule(valve, now_s)

    @guarded('valve_{0} PWM edge', on_error='_on_pwm_error')
    def _on_edge_timer(self, valve: str) -> None:
        self.callback_count += 1
        now_s = self._now_s()
        self._catch_up(now_s)
        scheduled = self._scheduled_s[valve]
        # the timer fires at the ns-rounded edge; never advance short of the edge itself
        target = (
            now_s
            if scheduled is None or now_s >= scheduled or scheduled - now_s > 1e-6
            else scheduled
        )
        self._advance(valve, target)
        self._scheduled_s[valve] = None
        self._schedule(valve, now_s)

    def _look_up_peers(self, valve: str) -> None:
        """Send the gate's state again if a subscriber joined; warn of a second commander.

        Gates are sent at their edges only and volatile QoS keeps nothing for a late joiner
        (a restarted plant, a recorder started late): at duty 1 it would never hear that the
        valve is open. Looked up at the first command (the states were just published: a
        baseline) and every ``READER_LOOKUP_EVERY`` commands after it (a publisher event
        callback would do it at once, but its events delay the first timers of an
        EventsExecutor lockstep run). More than one publisher on the valve's duty topic is
        warned about once (again if it comes back after a look-up found one).
        """
        count = self._pub[valve].get_subscription_count()
        known = self._gate_readers[valve]
        if known is not None and count > known:
            self._publish_gate(valve, self.pwm[valve].gate)
        self._gate_readers[valve] = count
        subscription = self._duty_sub[valve]
        commanders = subscription.get_publisher_count()
        if commanders > 1 and not self._many_commanders[valve]:
            nodes = sorted(
                f'{info.node_namespace.rstrip("/")}/{info.node_name}'
                for info in self.get_publishers_info_by_topic(subscription.topic_name)
            )
            self.get_logger().warning(
                f'valve_{valve}/duty_cycle: {commanders} publishers ({", ".join(nodes)}): two '
                'controllers? The last command received counts (a killed publisher counts '
                'until DDS discovery forgets it)'
            )
        self._many_commanders[valve] = commanders > 1

    def _arm_watchdog(self, now_ns: int) -> None:
        """Arm the watchdog at the fail-safe deadline.

        The deadline is the older valve's last command + the timeout.
        """
        deadline_ns = min(self._commanded_ns.values()) + self._timeout_ns
        self._watchdog.timer_period_ns = max(1, deadline_ns - now_ns)
        self._watchdog.reset()

    def _on_pwm_error(self, error: Exception, valve: str) -> None:
        """A PWM edge failed: de-energise both valves (the hardware's driver would stop too)."""
        self._failsafe(f'PWM error on valve {valve} ({type(error).__name__})')

    @guarded('watchdog')
    def _on_watchdog(self) -> None:
        self.callback_count += 1
        if self.failsafe_active:
            self._watchdog.cancel()  # the next command re-arms it
            return
        now_ns = self._clock_ns()
        self._catch_up((now_ns - self._origin_ns) * 1e-9)  # after a stall, before failing safe
        valve = min(VALVES, key=self._commanded_ns.__getitem__)
        if now_ns - self._commanded_ns[valve] >= self._timeout_ns:
            self._watchdog.cancel()
            what = 'no new' if self._commanded[valve] else 'no'
            self._failsafe(
                f'{what} duty command on valve_{valve}/duty_cycle within {self._timeout_s} s',
                self.commands_received == 0,  # waiting (the guard passes positional arguments)
            )
        else:
            self._arm_watchdog(now_ns)  # commands came meanwhile: the deadline moved

    @guarded('fail-safe')
    def _failsafe(self, reason: str, waiting: bool = False) -> None:
        """Both valves off until the next command. ``waiting``: no command yet since the start
        (or a reset): the valves were off already, a controller still coming up is no fault
        (logged as information, as the status says ``waiting for duty commands``)."""
        now_s = self._now_s()
        for valve in VALVES:
            pwm = self.pwm[valve]
            pwm.reset(max(now_s, pwm.t_now_s))
            self._edge_timer[valve].cancel()
            self._scheduled_s[valve] = None
        self._publish_states()  # both off, whatever they were
        self.failsafe_active = True
        self.failsafe_count += 0 if waiting else 1  # fail-safes after commands stopped
        self._commanded = {v: False for v in VALVES}  # commands from before no longer count
        if waiting:
            self.get_logger().info(
                f'{reason} since the start (or reset): both valves stay de-energised until the '
                'first command'
            )
        else:
            self.get_logger().warning(f'fail-safe: {reason}; both valves de-energised')

    @guarded('clock reset')
    def _on_clock_reset(self, now_ns: int) -> None:
        """Sim time went back: restart as if created at ``now_ns``."""
        self._restart(now_ns)
        self.get_logger().warning(
            f'clock jumped back to {now_ns * 1e-9:.6f} s: PWM restarted, valves de-energised'
        )

    def _on_reset(self) -> str:
        """``~/reset``: restart as if created now (gates off, waiting for commands)."""
        now_ns = self._clock_ns()
        self._restart(now_ns)
        return f'PWM restarted at {now_ns * 1e-9:.6f} s, valves de-energised'

    def _restart(self, now_ns: int) -> None:
        """As if created at ``now_ns``: the gates go off, and the driver waits for commands."""
        self.resets += 1
        self.commands_received = 0
        self._origin_ns = now_ns
        for valve in VALVES:
            pwm = self.pwm[valve]
            pwm.reset(0.0)
            self._edge_timer[valve].cancel()
            self._scheduled_s[valve] = None
            self._commanded[valve] = False
            self._commanded_ns[valve] = now_ns
        self._publish_states()  # both off, whatever they were
        self.failsafe_active = False
        self._arm_watchdog(now_ns)

    def _status(self) -> Status:
        """The driver's ``/diagnostics`` status (levels: the module docstring)."""
        rejected, skips = sum(self.rejected.values()), self.skips
        rejected_before, skips_before = self._reported
        self._reported = (rejected, skips)
        new_rejected = rejected - rejected_before
        warnings = []
        if new_rejected:
            warnings.append(f'{new_rejected} duty commands rejected (outside [0, 1])')
        if skips > skips_before:
            warnings.append('PWM edges skipped (clock jump or stall)')
        if any(self._many_commanders.values()):
            warnings.append('more than one controller commands a valve')
        waiting = self.commands_received == 0
        if self.failsafe_active and not waiting:
            level, message = ERROR, 'fail-safe: no duty commands, both valves de-energised'
        elif warnings:
            level, message = WARN, '; '.join(warnings)
        else:
            level = OK
            message = (
                'waiting for duty commands (valves de-energised)' if waiting else 'driving valves'
            )
        if level == ERROR and warnings:
            message += '; ' + '; '.join(warnings)
        return Status(
            level,
            message,
            {
                'pwm_period_s': self.pwm['a'].period_s,
                'duty_a': self.pwm['a'].duty_cycle,
                'duty_b': self.pwm['b'].duty_cycle,
                'gate_a': self.pwm['a'].gate,
                'gate_b': self.pwm['b'].gate,
                'failsafe_active': self.failsafe_active,
                'failsafe_count': self.failsafe_count,
                'rejected_a': self.rejected['a'],
                'rejected_b': self.rejected['b'],
                'skipped_s': self.skipped_s,
                'resets': self.resets,
                'callback_errors': self.callback_errors.count,
            },
        )

    def _figures(self) -> dict[str, Any]:
        """What the statistics report of the node itself (:class:`NodeStatistics`)."""
        return {
            'failsafe_count': self.failsafe_count,
            'rejected': dict(self.rejected),
            'resets': self.resets,
            'skips': self.skips,
            'skipped_s': self.skipped_s,
        }

    def _on_set_parameters(self, changes: list[Any]) -> SetParametersResult:
        period = None
        timeout = None
        for change in changes:
            if change.name == 'pwm.period_s':
                period = change.value
            elif change.name == 'command_timeout_s':
                timeout = change.value
        if period is not None:
            try:
                Pwm(period, min_pulse_width_s=self.pwm['a'].min_pulse_width_s)
            except (TypeError, ValueError) as error:
                return SetParametersResult(successful=False, reason=f'pwm.period_s: {error}')
        if timeout is not None and not (isinstance(timeout, float) and timeout > 0.0):
            return SetParametersResult(
                successful=False, reason='command_timeout_s: expected a float > 0'
            )
        if period is not None:
            for pwm in self.pwm.values():
                pwm.period_s = period
        if timeout is not None:
            self._timeout_s = timeout
            self._timeout_ns = round(timeout * 1e9)
            if not self.failsafe_active:
                self._arm_watchdog(self._clock_ns())
        return SetParametersResult(successful=True)


def main(args: list[str] | None = None) -> int:
    return run_node(ValveDriver, NODE_NAME, args)


if __name__ == '__main__':
    raise SystemExit(main())
