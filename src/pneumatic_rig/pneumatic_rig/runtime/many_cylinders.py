"""Many cylinders (the IPA paper's 20-actuator seating system): N closed loops, two ways.

* ``'namespaces'``: N whole rigs, each its four nodes under ``/rigK``;
* ``'vectorised'``: one plant_simulator simulating the N cylinders in one kernel call
  (``cylinders: N``, cylinder K's topics under ``rigK/``), and N valve_driver + controller +
  reference sets under ``/rigK``.

Either way every cylinder has the rig topics under its own namespace, so the controller
side cannot tell the two apart. :func:`cylinder_graph` lists the nodes of either way;
:class:`GraphLockstep` runs any such list of nodes in lockstep sim time in this process (a
:class:`~pneumatic_rig.runtime.lockstep.Lockstep` that builds these nodes instead of whole
rigs); the benchmark ``bench/bench_many_cylinders.py`` runs them as processes in real time.
"""

from __future__ import annotations

import copy
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from rclpy.context import Context
from rclpy.node import Node

from pneumatic_rig.nodes.registry import NODE_CLASSES
from pneumatic_rig.runtime.lockstep import Lockstep, build_node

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


class GraphLockstep(Lockstep):
    """Any list of rig nodes in one process, lockstep sim time (see the module docstring).

    A :class:`~pneumatic_rig.runtime.lockstep.Lockstep` without rigs whose nodes are those of
    ``specs``: each step ``/clock`` jumps to the earliest due timer of any node and the
    :class:`~pneumatic_rig.runtime.lockstep.LockstepExecutor` runs what is due until idle:
    deterministic, messages over Fast DDS. ``nodes`` maps each spec's fully qualified name
    to its node. Every node has its own ``/clock`` subscription (``shared_clock=False``). No
    recording (the tests look at the nodes and at probes of their own).
    """

    def __init__(self, specs: Sequence[NodeSpec], *, domain_id: int | None = None) -> None:
        self.nodes: dict[str, Node] = {}

        def build(context: Context) -> list[Node]:
            built = []
            for spec in specs:
                node = build_node(
                    NODE_CLASSES[spec.name], context, spec.namespace, spec.parameters
                )
                self.nodes[spec.fully_qualified_name] = node
                built.append(node)
            return built

        super().__init__(domain_id=domain_id, shared_clock=False, build_nodes=build)
