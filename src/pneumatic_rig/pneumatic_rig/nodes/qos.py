"""QoS of the rig topics (the contract: reliable, volatile, keep-last; depth a parameter).

The gates add DDS liveliness (:func:`gate_qos`): the valve driver's gate publishers offer
AUTOMATIC liveliness with a lease (its participant asserts it every 2/3 of the lease, from a
middleware thread, whatever the node's callbacks do), and a plant watching them requests a
lease at least as long (DDS matches a subscription only if its requested lease is >= the
offered one; the subscription's lease is how long after the last assertion it declares the
publisher gone). A lease of 0 is the plain :func:`rig_qos`: an infinite lease, matched by any
publisher, never lost.
"""

from __future__ import annotations

from rclpy.duration import Duration
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    LivelinessPolicy,
    QoSProfile,
    ReliabilityPolicy,
)

#: Default history depth of every rig topic (the ``qos_depth`` parameter).
DEFAULT_QOS_DEPTH = 10


def rig_qos(depth: int = DEFAULT_QOS_DEPTH) -> QoSProfile:
    """Reliable, volatile, keep-last ``depth`` (rig topic table).

    Liveliness AUTOMATIC with an infinite lease, spelt out (what the middleware's default
    is): rclpy's ``qos_check_compatible`` then calls a subscription of it OK with a gate
    publisher (:func:`gate_qos`), not "may not match".
    """
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=int(depth),
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.VOLATILE,
        liveliness=LivelinessPolicy.AUTOMATIC,
    )


def gate_qos(depth: int = DEFAULT_QOS_DEPTH, lease_s: float = 0.0) -> QoSProfile:
    """:func:`rig_qos` with AUTOMATIC liveliness and a lease of ``lease_s`` [s] (0: none).

    Offered by a publisher, requested by a subscription (see the module docstring).
    """
    qos = rig_qos(depth)
    if lease_s > 0.0:
        qos.liveliness = LivelinessPolicy.AUTOMATIC
        qos.liveliness_lease_duration = Duration(nanoseconds=round(lease_s * 1e9))
    return qos


def clock_qos() -> QoSProfile:
    """``/clock`` as rclpy's TimeSource subscribes to it (reliable, volatile, keep-last 1)."""
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=1,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.VOLATILE,
    )


def latched_qos(depth: int = 1) -> QoSProfile:
    """Reliable, transient local, keep-last ``depth``: the run's ``start`` and ``fault_events``.

    A subscription that joins later still receives the last ``depth`` messages (the
    ``RUN_TOPICS`` of :mod:`pneumatic_rig.analysis.topics`).
    """
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=int(depth),
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL,
    )


#: History of ``fault_events`` a late subscriber still receives [messages].
FAULT_EVENTS_DEPTH = 1000
