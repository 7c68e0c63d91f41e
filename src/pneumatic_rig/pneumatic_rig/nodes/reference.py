"""reference: the scenario's reference profile on ``setpoint`` (std_msgs/Float64).

A thin adapter over :func:`pneumatic_rig_model.reference.reference_from_parameters`
(``reference.kind`` = step, multi_step, sine, multi_sine or ramp, and that kind's fields).
A timer at ``publish_rate_hz`` evaluates the profile at ``t = now - start`` (start = the
node's ROS time when it was created: 0 under sim time; with ``wait_for_start``, the run's
start) and publishes the value when it changed, and at least every ``repeat_period_s``
otherwise (so a late subscriber gets it, and a constant reference costs almost nothing).

Start (real time, ``wait_for_start: true``, as ``pneumatic-rig run`` sets it): nothing is
published until the run's start (``start``, std_msgs/Header, latched; t = 0 at its stamp, a
zero stamp: when received), so the controller commands nothing and the plant holds its
initial state. A reference started after the start (a restart) goes on with the profile at
the time since the start.

The profile changes at run time: setting any ``reference.*`` parameter builds the new
profile from the would-be parameter set (the fields of the new kind only; fields of other
kinds are ignored) and refuses the change with the core's message if it is invalid.
A backward jump of the clock (sim time reset), and the service ``~/reset``
(``std_srvs/srv/Trigger``), restart the profile now. ``/diagnostics`` every
``diagnostics_period_s`` (task ``reference``: OK with the profile and its time; WARN after a
callback error; docs/DIAGNOSTICS.md).
"""

from __future__ import annotations

import inspect
from typing import Any

from pneumatic_rig_model.errors import ConfigError
from pneumatic_rig_model.reference import PROFILE_KINDS, Profile, reference_from_parameters
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from std_msgs.msg import Float64, Header

from ..configuration.node_parameters import REFERENCE_PARAMETERS as SPECS
from ..configuration.node_parameters import REFERENCE_SPECS
from . import parameters as P
from .callback_guard import CallbackErrors, guarded
from .common import fast_now_ns, on_clock_reset, reset_service, run_node, stamp_ns
from .diagnostics import OK, WARN, NodeDiagnostics, Status
from .node_statistics import NodeStatistics
from .qos import latched_qos, rig_qos

NODE_NAME = 'reference'
PREFIX = 'reference.'


def _kind_fields(kind: str) -> set[str]:
    return set(inspect.signature(PROFILE_KINDS[kind]).parameters)


def build_profile(flat: dict[str, Any], *, source: str) -> Profile:
    """The profile of ``flat``'s ``reference.*`` keys, ignoring fields of other kinds."""
    kind = flat.get(PREFIX + 'kind')
    keys = {PREFIX + 'kind'}
    if isinstance(kind, str) and kind in PROFILE_KINDS:
        keys |= {PREFIX + name for name in _kind_fields(kind)}
    ours = {k: v for k, v in flat.items() if k in keys}
    return reference_from_parameters(ours, source=source, prefix=PREFIX)


class Reference(Node):
    """The reference node (see the module docstring)."""

    def __init__(self, node_name: str = NODE_NAME, **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        self.callback_errors = CallbackErrors(self.get_fully_qualified_name(), self.get_logger())
        P.declare(self, SPECS)
        self._source = self.get_fully_qualified_name()
        self._flat = P.flat_values(self, REFERENCE_SPECS)
        self.profile = build_profile(self._flat, source=self._source)
        self._clock_ns = fast_now_ns(self.get_clock())
        self._origin_ns = self._clock_ns()
        self._repeat_ns = int(self.get_parameter('repeat_period_s').value * 1e9)
        self._last_value: float | None = None
        self._last_publish_ns = 0
        self.callback_count = 0
        self.resets = 0
        self.statistics = NodeStatistics(self, self._figures)
        self._msg = Float64()
        self._pub = self.statistics.publisher(
            Float64, 'setpoint', rig_qos(self.get_parameter('qos_depth').value)
        )
        self._key = self._pub.topic_name
        # wait_for_start: nothing published until the start is known (it is the origin then)
        self._holding = self.get_parameter('wait_for_start').value and not (
            self.get_parameter('use_sim_time').value
        )
        self._start_known = False
        if self._holding:
            self.create_subscription(Header, 'start', self._on_start, latched_qos())
        self.create_timer(1.0 / self.get_parameter('publish_rate_hz').value, self._on_timer)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self._jump_handle = on_clock_reset(self, self._on_clock_reset)
        reset_service(self, self._on_reset)
        self.diagnostics = NodeDiagnostics(self, 'reference', self._status)
        waiting = ', waiting for start' if self._holding else ''
        self.get_logger().info(f'reference: {self.profile!r}{waiting}')

    @guarded('reference')
    def _on_timer(self) -> None:
        self.callback_count += 1
        now_ns = self._clock_ns()
        if self._holding:
            if not self._start_known or now_ns < self._origin_ns:
                return
            self._holding = False
        t_s = (now_ns - self._origin_ns) * 1e-9
        value = self.profile.value(t_s if t_s > 0.0 else 0.0)
        if value != self._last_value or now_ns - self._last_publish_ns >= self._repeat_ns:
            self._msg.data = value
            self._pub.publish(self._msg)
            self.statistics.published[self._key] += 1
            self._last_value = value
            self._last_publish_ns = now_ns

    @guarded('start')
    def _on_start(self, msg: Header) -> None:
        """The run's start (``start``): the profile's t = 0 at its stamp, or now (zero stamp)."""
        self.callback_count += 1
        if not self._holding:
            return
        self._origin_ns = stamp_ns(msg.stamp) or self._clock_ns()
        self._start_known = True
        self.get_logger().info(f'start at {self._origin_ns * 1e-9:.6f} s')

    @guarded('clock reset')
    def _on_clock_reset(self, now_ns: int) -> None:
        """Sim time went back: the profile restarts at ``now_ns``."""
        self._restart(now_ns)
        self.get_logger().warning(f'clock jumped back to {now_ns * 1e-9:.6f} s: profile restarted')

    def _on_reset(self) -> str:
        """``~/reset``: the profile restarts now (t = 0 now)."""
        now_ns = self._clock_ns()
        self._restart(now_ns)
        return f'profile restarted at {now_ns * 1e-9:.6f} s'

    def _restart(self, now_ns: int) -> None:
        self.resets += 1
        self._origin_ns = now_ns
        self._start_known = True  # a reset starts a reference that waited for the start
        self._last_value = None
        self._last_publish_ns = 0

    def _status(self) -> Status:
        """The reference's ``/diagnostics`` status."""
        errors = self.callback_errors.count
        t_s = (self._clock_ns() - self._origin_ns) * 1e-9
        if self._holding:
            message = 'waiting for start'
        else:
            message = f'{self.profile.__class__.__name__} at t = {t_s:.3f} s'
        if errors:
            message += f'; {errors} callback errors'
        return Status(
            WARN if errors else OK,
            message,
            {
                'profile': repr(self.profile),
                't_s': t_s if not self._holding else 0.0,
                'waiting_for_start': self._holding,
                'last_value': self._last_value if self._last_value is not None else 'none',
                'resets': self.resets,
                'callback_errors': errors,
            },
        )

    def _figures(self) -> dict[str, Any]:
        """What the statistics report of the node itself (:class:`NodeStatistics`)."""
        return {'resets': self.resets}

    def _on_set_parameters(self, changes: list[Any]) -> SetParametersResult:
        ours = [c for c in changes if c.name.startswith(PREFIX)]
        if not ours:
            return SetParametersResult(successful=True)
        would_be = P.with_changes(self._flat, ours)
        try:
            profile = build_profile(would_be, source=self._source)
        except (ConfigError, ValueError) as error:
            return SetParametersResult(successful=False, reason=str(error))
        self._flat = would_be
        self.profile = profile
        self.get_logger().info(f'new reference: {profile!r}')
        return SetParametersResult(successful=True)


def main(args: list[str] | None = None) -> int:
    return run_node(Reference, NODE_NAME, args)


if __name__ == '__main__':
    raise SystemExit(main())
