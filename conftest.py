"""Workspace-wide pytest setup: DDS on loopback, a ROS domain per test, a small rclpy test harness.

* Discovery stays on this host (``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``,
  and ``ROS_LOCALHOST_ONLY=1`` on Humble) unless the caller set them.
* ``ros_domain_id``: a domain id of its own for each test
  (:func:`pneumatic_rig.testing.domains.leased_domain`, shared with the harness plugin), so
  tests on the two workers (and a second pytest session beside this one) do not hear each other.
* Every rig node is strict (``PNEUMATIC_RIG_STRICT_CALLBACKS=1``, inherited by the node
  processes tests start): an exception in a callback fails the test that exercises it.
* ``ros``: a factory of :class:`RosHarness` (private ``Context`` in that domain, an
  EventsExecutor, a probe node, ``/clock`` publishing for sim-time tests).
* ``restart_process``: start a killed node process again, once more if Fast DDS left it deaf.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Iterator
from typing import Any

import pytest
from pneumatic_rig.nodes.callback_guard import STRICT_ENV
from pneumatic_rig.runtime.processes import NODE_NAME_UNKNOWN, NodeProcesses
from pneumatic_rig.testing.domains import leased_domain

os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
os.environ.setdefault(STRICT_ENV, '1')
if os.environ.get('ROS_DISTRO') == 'humble':  # Jazzy deprecates it (and warns at every node start)
    os.environ.setdefault('ROS_LOCALHOST_ONLY', '1')


@pytest.fixture
def ros_domain_id() -> Iterator[int]:
    """A ROS domain id no other test on this machine uses at the same time (held until the
    test's end; a module fixture takes its own with ``leased_domain``)."""
    with leased_domain() as domain:
        yield domain


class RosHarness:
    """A private rclpy context in ``domain_id`` with an EventsExecutor and a probe node."""

    def __init__(self, domain_id: int, args: list[str] | None = None) -> None:
        import rclpy
        from rclpy.context import Context
        from rclpy.experimental import EventsExecutor
        from rclpy.node import Node
        from rclpy.signals import SignalHandlerOptions

        self.domain_id = domain_id
        self.context = Context()
        rclpy.init(
            args=args,
            context=self.context,
            domain_id=domain_id,
            signal_handler_options=SignalHandlerOptions.NO,
        )
        self.executor = EventsExecutor(context=self.context)
        self.nodes: list[Any] = []
        self.probe = self.add(Node('probe', context=self.context))
        self._clock_pub = None

    def add(self, node: Any) -> Any:
        self.nodes.append(node)
        self.executor.add_node(node)
        return node

    def spin_for(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=min(0.01, max(0.0, end - time.monotonic())))

    @staticmethod
    def timers_done(node: Any) -> bool:
        """No timer of ``node`` is due now without having run (a cancelled one never is)."""
        lefts = (timer.time_until_next_call() for timer in node.timers)
        return all(left is None or left > 0 for left in lefts)

    @classmethod
    def node_at(cls, node: Any, t_ns: int) -> bool:
        """``node``'s (sim) time is ``t_ns`` and every timer of it due by then has run."""
        return node.get_clock().now().nanoseconds == t_ns and cls.timers_done(node)

    def spin_until(self, condition: Callable[[], bool], timeout_s: float = 30.0) -> bool:
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            if condition():
                return True
            self.executor.spin_once(timeout_sec=0.01)
        return condition()

    def spin_until_matched(self, *publishers: Any, timeout_s: float = 30.0) -> bool:
        """Spin until every publisher has a subscription; ``(publisher, n)``: ``n`` of them."""
        wanted = [p if isinstance(p, tuple) else (p, 1) for p in publishers]
        return self.spin_until(
            lambda: all(p.get_subscription_count() >= n for p, n in wanted), timeout_s
        )

    def call(self, client: Any, request: Any, timeout_s: float = 60.0) -> Any:
        """The answer to ``request`` of the service ``client`` calls.

        A request that reaches the server before its response writer has matched this
        client's response reader gets no answer (a DDS discovery race of ROS 2 services, more
        likely on a loaded machine): it is sent again until ``timeout_s``, so a service that
        is not idempotent may have run more than once.
        """
        deadline = time.monotonic() + timeout_s
        while True:
            future = client.call_async(request)
            if self.spin_until(future.done, 2.0):
                return future.result()
            client.remove_pending_request(future)
            assert time.monotonic() < deadline, f'no answer from {client.srv_name}'

    def capture_rosout(self) -> list[Any]:
        """Every ``/rosout`` record from now on (and the latched ones), appended as they come."""
        from rcl_interfaces.msg import Log
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

        logs: list[Any] = []
        qos = QoSProfile(
            depth=1000,
            reliability=ReliabilityPolicy.RELIABLE,
            durability=DurabilityPolicy.TRANSIENT_LOCAL,
        )
        self.probe.create_subscription(Log, '/rosout', logs.append, qos)
        return logs

    def publish_clock(self, t_ns: int, settle: int = 30) -> None:
        """Publish ``/clock`` = ``t_ns`` and handle what it triggers (sim-time tests)."""
        from pneumatic_rig.nodes.qos import clock_qos
        from rosgraph_msgs.msg import Clock

        if self._clock_pub is None:
            self._clock_pub = self.probe.create_publisher(Clock, '/clock', clock_qos())
        msg = Clock()
        msg.clock.sec, msg.clock.nanosec = divmod(int(t_ns), 1_000_000_000)
        self._clock_pub.publish(msg)
        for _ in range(settle):
            self.executor.spin_once(timeout_sec=0.0)

    def close(self) -> None:
        import rclpy

        self.executor.shutdown()
        for node in self.nodes:
            node.destroy_node()
        rclpy.try_shutdown(context=self.context)


@pytest.fixture
def ros(ros_domain_id: int) -> Iterator[Callable[..., RosHarness]]:
    """``ros(args=[...])`` -> a :class:`RosHarness` in this test's domain, closed afterwards."""
    made: list[RosHarness] = []

    def factory(args: list[str] | None = None) -> RosHarness:
        harness = RosHarness(ros_domain_id, args)
        made.append(harness)
        return harness

    yield factory
    for harness in made:
        harness.close()


#: A node process restarted after ``kill -9`` that is not heard this long [s] is looked at for
#: the middleware's deafness (generous for a loaded machine: a restart is heard within seconds)
DEAF_AFTER_S = 20.0


def _deaf_endpoints(graph: Any) -> list[str]:
    """The topics on which ``graph`` (a node) knows endpoints of no known node."""
    return sorted(
        topic
        for topic, _ in graph.get_topic_names_and_types()
        if any(
            info.node_name == NODE_NAME_UNKNOWN
            for info in graph.get_publishers_info_by_topic(topic)
            + graph.get_subscriptions_info_by_topic(topic)
        )
    )


@pytest.fixture
def restart_process() -> Callable[..., None]:
    """``restart_process(children, label, graph, wait, timeout_s)``: start the killed process
    ``label`` of ``children`` (a :class:`NodeProcesses`) again, and ``wait(seconds)`` (raises
    AssertionError when it times out) until it is heard, ``timeout_s`` [s] at most.

    Fast DDS's shared-memory transport, which rmw_fastrtps always adds under localhost
    discovery, sometimes leaves a process restarted after ``kill -9`` deaf (eProsima/Fast-DDS
    issue 5053; 3 in about 300 restarts here): ``graph`` (the test's probe node) knows its
    endpoints but never its node names, and no data goes either way. That case, and only it,
    gets one more restart (as the README tells a user), with a note; anything else fails.
    """

    def restart(
        children: NodeProcesses,
        label: str,
        graph: Any,
        wait: Callable[[float], None],
        timeout_s: float,
    ) -> None:
        children.start(label)
        try:
            wait(min(DEAF_AFTER_S, timeout_s))
            return
        except AssertionError:
            deaf = _deaf_endpoints(graph)
            if not deaf:  # slow, not deaf: the rest of its time
                wait(max(0.0, timeout_s - DEAF_AFTER_S))
                return
        # (a warning would be an error here: pytest.ini's filterwarnings)
        print(f'{label} restarted deaf (endpoints of an unknown node on {deaf}): once more')
        children.kill(label)
        children.start(label)
        wait(timeout_s)

    return restart
