"""Many cylinders (the IPA paper's 20-actuator seating system): N closed loops, two ways.

* ``'namespaces'``: N whole rigs, each its four nodes under ``/rigK``;
* ``'vectorised'``: one plant_simulator simulating the N cylinders in one kernel call
  (``cylinders: N``, cylinder K's topics under ``rigK/``), and N valve_driver + controller +
  reference sets under ``/rigK``.

Either way every cylinder has the DESIGN topics under its own namespace, so the controller
side cannot tell the two apart. :func:`cylinder_graph` lists the nodes of either way;
:class:`GraphLockstep` runs any such list of nodes in lockstep sim time in this process (the
:class:`~pneumatic_rig.runtime.lockstep.LockstepExecutor` of the single-rig harness, which
builds four nodes per rig); the benchmark ``bench/bench_many_cylinders.py`` runs them as
processes in real time.
"""

from __future__ import annotations

import copy
import os
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

__all__ = ['WAYS', 'GraphLockstep', 'NodeSpec', 'cylinder_graph', 'cylinder_namespaces']

WAYS = ('namespaces', 'vectorised')


@dataclass
class NodeSpec:
    """One node to build: its name (``plant_simulator``, ...), namespace and flat parameters."""

    name: str
    namespace: str
    parameters: dict[str, Any]

    @property
    def fully_qualified_name(self) -> str:
        return f'{self.namespace.rstrip("/")}/{self.name}'


def cylinder_namespaces(count: int) -> list[str]:
    """``['rig1', ..., 'rigN']`` (the plant_simulator's default ``cylinder_namespaces``)."""
    return [f'rig{k + 1}' for k in range(count)]


def cylinder_graph(
    nodes: Mapping[str, Mapping[str, Any]],
    count: int,
    *,
    way: str,
    references: Sequence[Mapping[str, Any]] | None = None,
    overrides: Mapping[str, Mapping[str, Any]] | None = None,
) -> list[NodeSpec]:
    """The nodes of ``count`` closed loops of the rig ``nodes``, ``way`` of :data:`WAYS`.

    ``nodes``: a scenario's node sections.

    ``references``: per cylinder, ``reference.*`` values (without the prefix) replacing the
    scenario's; ``overrides``: per node name, parameters for every node of that name.
    Cylinder K (from 0) keeps the plant's seed + K either way, so the two ways simulate the
    same sensors.
    """
    if way not in WAYS:
        raise ValueError(f'way must be one of {WAYS}, got {way!r}')
    if count < 1:
        raise ValueError(f'count must be >= 1, got {count}')
    namespaces = cylinder_namespaces(count)

    def section(name: str) -> dict[str, Any]:
        flat = copy.deepcopy(dict(nodes.get(name, {})))
        flat.update((overrides or {}).get(name, {}))
        return flat

    specs: list[NodeSpec] = []
    plant = section('plant_simulator')
    seed = int(plant.get('seed', 1))
    if way == 'vectorised':
        plant.update({'cylinders': count, 'cylinder_namespaces': namespaces})
        specs.append(NodeSpec('plant_simulator', '/', plant))
    for k, ns in enumerate(namespaces):
        if way == 'namespaces':
            specs.append(
                NodeSpec('plant_simulator', f'/{ns}', {**copy.deepcopy(plant), 'seed': seed + k})
            )
        reference = section('reference')
        if references is not None:
            reference.update({f'reference.{key}': value for key, value in references[k].items()})
        specs += [
            NodeSpec('valve_driver', f'/{ns}', section('valve_driver')),
            NodeSpec('controller', f'/{ns}', section('controller')),
            NodeSpec('reference', f'/{ns}', reference),
        ]
    return specs


def node_classes() -> dict[str, Any]:
    from pneumatic_rig.nodes.controller import Controller
    from pneumatic_rig.nodes.plant_simulator import PlantSimulator
    from pneumatic_rig.nodes.reference import Reference
    from pneumatic_rig.nodes.valve_driver import ValveDriver

    return {
        'plant_simulator': PlantSimulator,
        'valve_driver': ValveDriver,
        'controller': Controller,
        'reference': Reference,
    }


class GraphLockstep:
    """Any list of rig nodes in one process, lockstep sim time (see the module docstring).

    Each step ``/clock`` jumps to the earliest due timer of any node and the
    :class:`~pneumatic_rig.runtime.lockstep.LockstepExecutor` runs what is due until idle:
    deterministic, messages over Fast DDS. ``nodes`` maps each spec's fully qualified name
    to its node. No recording (the tests look at the nodes and at probes of their own).
    """

    def __init__(self, specs: Sequence[NodeSpec], *, domain_id: int | None = None) -> None:
        import rclpy
        from rclpy.context import Context
        from rclpy.node import Node
        from rclpy.signals import SignalHandlerOptions
        from rosgraph_msgs.msg import Clock

        from pneumatic_rig.nodes.common import make_executor, reduce_timer_slack
        from pneumatic_rig.nodes.qos import clock_qos
        from pneumatic_rig.runtime.lockstep import LockstepExecutor, parameter_overrides

        reduce_timer_slack()
        os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
        self.context = Context()
        if domain_id is None:
            domain_id = int(os.environ.get('ROS_DOMAIN_ID', '0') or 0)
        rclpy.init(
            context=self.context,
            domain_id=domain_id,
            signal_handler_options=SignalHandlerOptions.NO,
        )
        self._closed = False
        self.nodes: dict[str, Any] = {}
        self._all: list[Any] = []
        try:
            self.clock_node = Node('graph_lockstep_clock', context=self.context)
            self._all.append(self.clock_node)
            self._clock_pub = self.clock_node.create_publisher(Clock, '/clock', clock_qos())
            classes = node_classes()
            for spec in specs:
                node = classes[spec.name](
                    context=self.context,
                    namespace=spec.namespace,
                    parameter_overrides=parameter_overrides(spec.parameters, use_sim_time=True),
                )
                self.nodes[spec.fully_qualified_name] = node
                self._all.append(node)
            self._wait_for_matching(make_executor('events', context=self.context))
            self.executor = LockstepExecutor(self._all)
        except BaseException:
            self.close()
            raise
        self._timers = [timer for node in self._all[1:] for timer in node.timers]
        self._clock = Clock()
        self.now_ns = 0

    def _unmatched(self) -> list[str]:
        wanted: dict[str, int] = {}
        for node in self._all:
            for subscription in node.subscriptions:
                wanted[subscription.topic_name] = wanted.get(subscription.topic_name, 0) + 1
        return [
            p.topic_name
            for node in self._all
            for p in node.publishers
            if p.get_subscription_count() < wanted.get(p.topic_name, 0)
        ]

    def _wait_for_matching(self, executor: Any, timeout_s: float = 20.0) -> None:
        for node in self._all:
            executor.add_node(node)
        deadline = time.monotonic() + timeout_s
        try:
            while self._unmatched():
                if time.monotonic() > deadline:
                    raise RuntimeError(
                        f'graph lockstep: not matched within {timeout_s} s: '
                        f'{self._unmatched()[:5]}'
                    )
                executor.spin_once(timeout_sec=0.01)
        finally:
            for node in self._all:
                executor.remove_node(node)
            executor.shutdown()

    def _publish_clock(self, t_ns: int) -> None:
        self._clock.clock.sec, self._clock.clock.nanosec = divmod(t_ns, 1_000_000_000)
        self.now_ns = t_ns
        self._clock_pub.publish(self._clock)

    def run(self, duration_s: float) -> float:
        """Advance sim time to ``duration_s`` [s]; return the wall time it took [s]."""
        end_ns = round(duration_s * 1e9)
        wall0 = time.perf_counter()
        self._publish_clock(self.now_ns)
        self.executor.settle()
        stalled = 0
        while True:
            best, due = None, []
            now = self.now_ns
            for timer in self._timers:
                left = timer.time_until_next_call()
                if left is None:
                    continue
                t = now + (left if left > 0 else 0)
                if best is None or t < best:
                    best, due = t, [timer]
                elif t == best:
                    due.append(timer)
            if best is None or best > end_ns:
                break
            if best <= now:
                stalled += 1
                if stalled > 100:
                    self._publish_clock(now + 1)
                    stalled = 0
            else:
                stalled = 0
                self._publish_clock(best)
            self.executor.settle(due)
        if self.now_ns < end_ns:
            self._publish_clock(end_ns)
            self.executor.settle()
        return time.perf_counter() - wall0

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        from pneumatic_rig.runtime.lockstep import destroy_nodes

        destroy_nodes(self._all, self.context)

    def __enter__(self) -> GraphLockstep:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
