"""How a run of the node graph fails, and the one failure every way of running checks for:
another rig publishing on its topics in its ROS domain.

A run's nodes talk over DDS, so any participant in the same domain on this host can publish
on the same topics: a second run beside it (a lockstep run's ``/clock`` too), nodes a killed
run left behind, a ``ros2 topic pub``. Their messages would mix with the run's own.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any

__all__ = ['SHARED_TOPICS', 'RigRunError', 'foreign_publishers', 'foreign_rig_error']

#: Topics that every rig (every ROS node) publishes by design, never one rig's own: rcl's log
#: and parameter events, and the absolute ``/diagnostics`` that an aggregator reads from all
SHARED_TOPICS = ('/rosout', '/parameter_events', '/diagnostics')


class RigRunError(RuntimeError):
    """A run of the rig's nodes failed: a node exited, the rig did not come up, nothing was
    commanded after the start, or another rig publishes on its topics. The message names the
    node or topics (and the logs of a run of processes)."""


def foreign_publishers(nodes: Iterable[Any], graph: Any) -> dict[str, tuple[int, int]]:
    """The topics that ``nodes`` (rclpy nodes: one run's) both publish and subscribe to, with
    more publishers in the graph of ``graph`` (any node of the run's context) than ``nodes``
    have: ``{topic: (publishers in the graph, the run's own)}``, sorted by topic.

    Those are the topics whose messages the run's nodes act on and that the run makes itself
    (the loop's, a lockstep run's ``/clock``); :data:`SHARED_TOPICS` are left out. A topic the
    run only listens to (one a user's node takes from outside, ``/tf``) is not checked.
    """
    own: dict[str, int] = {}
    subscribed: set[str] = set()
    for node in nodes:
        for publisher in node.publishers:
            own[publisher.topic_name] = own.get(publisher.topic_name, 0) + 1
        subscribed.update(subscription.topic_name for subscription in node.subscriptions)
    return {
        topic: (n, own[topic])
        for topic in sorted(subscribed & own.keys())
        if topic not in SHARED_TOPICS and (n := graph.count_publishers(topic)) > own[topic]
    }


def foreign_rig_error(
    domain_id: int, counts: Mapping[str, tuple[int, int]], note: str = ''
) -> RigRunError:
    """The error of a run that finds more publishers on its topics than it has (``counts``:
    ``{topic: (publishers, expected)}``, as :func:`foreign_publishers` gives them): another
    rig in ``domain_id`` whose messages would mix with its own. ``note`` ends the message
    (where the logs are, the sim time)."""
    extra = ', '.join(f'{t} ({n} publishers, {k} expected)' for t, (n, k) in counts.items())
    return RigRunError(
        f"another rig publishes in ROS domain {domain_id} on this run's topics: {extra}; its "
        "messages would mix with this run's (stop it, or choose another domain: --domain-id "
        f'or ROS_DOMAIN_ID{"; " + note if note else ""})'
    )
