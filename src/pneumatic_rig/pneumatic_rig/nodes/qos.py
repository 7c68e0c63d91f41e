"""QoS of the rig topics (the contract: reliable, volatile, keep-last; depth a parameter)."""

from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

#: Default history depth of every rig topic (the ``qos_depth`` parameter).
DEFAULT_QOS_DEPTH = 10


def rig_qos(depth: int = DEFAULT_QOS_DEPTH) -> QoSProfile:
    """Reliable, volatile, keep-last ``depth`` (rig topic table)."""
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=int(depth),
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.VOLATILE,
    )


def clock_qos() -> QoSProfile:
    """``/clock`` as rclpy's TimeSource subscribes to it (reliable, volatile, keep-last 1)."""
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=1,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.VOLATILE,
    )
