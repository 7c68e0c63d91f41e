"""``/diagnostics`` of a rig node, as ROS 2 hardware drivers publish their status.

The convention of ``diagnostic_updater`` (what ``rqt_robot_monitor`` and the diagnostic
aggregator read): a ``diagnostic_msgs/msg/DiagnosticArray`` on the absolute topic
``/diagnostics`` at 1 Hz, one ``DiagnosticStatus`` per task named ``'<node>: <task>'``
(``<node>`` the node's name without the leading slash, as diagnostic_updater names it), with
``hardware_id``, a level (OK, WARN, ERROR), a one-line message and the figures as
``KeyValue`` pairs (strings). Each node gives one task (:class:`Status` from its ``check``
function); the level rules of every node are in docs/DIAGNOSTICS.md. Every status also
names the node's live inputs that no publisher is matched to (:data:`INPUTS_WITHOUT_PUBLISHER`):
what DDS discovery has connected as the node itself sees it, which no other participant's
graph shows (``pneumatic-rig run`` starts a run only when every node reports ``none``).

The period is the node's ``diagnostics_period_s`` (0: no diagnostics); the timer runs on the
node's clock, so under sim time the status comes every simulated second.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy

from .callback_guard import guarded
from .common import fast_now_ns, stamp

__all__ = [
    'DIAGNOSTICS_TOPIC',
    'ERROR',
    'INPUTS_WITHOUT_PUBLISHER',
    'OK',
    'WARN',
    'NodeDiagnostics',
    'Status',
    'inputs_without_publisher',
]

DIAGNOSTICS_TOPIC = '/diagnostics'
#: The levels of ``diagnostic_msgs/msg/DiagnosticStatus`` (a byte each in rclpy).
OK, WARN, ERROR = 0, 1, 2
#: The key of every status that lists the node's live inputs with no matched publisher
#: (:func:`inputs_without_publisher`, comma-separated; ``none`` when every input has one).
INPUTS_WITHOUT_PUBLISHER = 'inputs_without_publisher'


@dataclass
class Status:
    """What a node reports: its level, one line, and figures (SI units in the key names)."""

    level: int
    message: str
    values: Mapping[str, Any] = field(default_factory=dict)


def _text(value: Any) -> str:
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, float):
        return f'{value:.6g}'
    if isinstance(value, (list, tuple)):
        return ', '.join(_text(v) for v in value)
    return str(value)


def inputs_without_publisher(node: Node) -> list[str]:
    """The full topic names of ``node``'s live inputs that no publisher is matched to, sorted.

    Matched as DDS matches a reader with a writer (discovered, QoS compatible): a publisher
    that the graph lists but whose QoS the subscription refuses counts as none. Latched
    subscriptions (transient local: the run's ``start``) are left out: their message comes
    whenever its publisher does (``ros2 topic pub --once`` is gone after it), while every
    input of the loop is volatile and needs its publisher now.
    """
    return sorted(
        s.topic_name
        for s in node.subscriptions
        if s.qos_profile.durability != DurabilityPolicy.TRANSIENT_LOCAL
        and s.get_publisher_count() == 0
    )


class NodeDiagnostics:
    """Publish ``check()`` of ``node`` on ``/diagnostics`` every ``diagnostics_period_s`` [s]
    (the node's parameter; 0: never), history the node's ``qos_depth``.

    ``task``: the status name after the node's (``'plant'``: ``'plant_simulator: plant'``).
    ``hardware_id``: which rig it is (the node's namespace, ``/`` for the root).
    """

    def __init__(self, node: Node, task: str, check: Callable[[], Status]) -> None:
        period_s = node.get_parameter('diagnostics_period_s').value
        depth = node.get_parameter('qos_depth').value
        self.callback_errors = node.callback_errors  # type: ignore[attr-defined]
        self._node = node
        self._check = check
        self._now_ns = fast_now_ns(node.get_clock())
        self.name = f'{node.get_fully_qualified_name().lstrip("/")}: {task}'
        self.hardware_id = node.get_namespace()
        self.published = 0
        self._publisher = node.create_publisher(DiagnosticArray, DIAGNOSTICS_TOPIC, depth)
        self._timer = node.create_timer(period_s, self.publish) if period_s > 0.0 else None

    def message(self) -> DiagnosticArray:
        """The node's status now as a ``DiagnosticArray``."""
        status = self._check()
        values = {
            **status.values,
            INPUTS_WITHOUT_PUBLISHER: inputs_without_publisher(self._node) or 'none',
        }
        array = DiagnosticArray()
        stamp(array.header.stamp, self._now_ns())
        array.status = [
            DiagnosticStatus(
                level=bytes([status.level]),
                name=self.name,
                message=status.message,
                hardware_id=self.hardware_id,
                values=[KeyValue(key=k, value=_text(v)) for k, v in values.items()],
            )
        ]
        return array

    @guarded('diagnostics')
    def publish(self) -> None:
        """Publish the status now (the timer's callback)."""
        self._publisher.publish(self.message())
        self.published += 1
