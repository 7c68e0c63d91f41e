"""Many cylinders: one plant_simulator simulating three (lockstep).

Each cylinder has its own valve driver, controller and reference. (Two whole rigs under two
namespaces not interfering: test_lockstep.py::test_rigs_in_namespaces_do_not_interfere.)
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest
from pneumatic_rig.configuration.params_file import node_parameters
from pneumatic_rig.configuration.scenario import load_scenario
from pneumatic_rig.runtime.many_cylinders import GraphLockstep, cylinder_graph
from pneumatic_rig.testing.domains import leased_domain

pytestmark = pytest.mark.xdist_group('many_cylinders')  # one module fixture, built once

TARGETS = (0.075, 0.072, 0.066)  # from 0.070 m: each cylinder its own way
DURATION_S = 1.5


def _graph(way: str, count: int, targets=TARGETS):  # noqa: ANN001, ANN202
    nodes = node_parameters(load_scenario('laship_step_10mm'))
    references = [{'step_time_s': 0.1, 'final_value': target} for target in targets[:count]]
    return cylinder_graph(nodes, count, way=way, references=references)


@pytest.fixture(scope='module')
def three_in_one_plant() -> Iterator[tuple[Any, ...]]:
    specs = _graph('vectorised', 3)
    with leased_domain() as domain, GraphLockstep(specs, domain_id=domain) as graph:
        names = {name for name, _ in graph.clock_node.get_topic_names_and_types()}
        trace = {k: [] for k in range(3)}
        plant = graph.nodes['/plant_simulator']
        for _ in range(int(DURATION_S / 0.05)):
            graph.run(graph.now_ns * 1e-9 + 0.05)
            for k in range(3):
                trace[k].append(float(plant._states[k, 0]))
        controllers = [graph.nodes[f'/rig{k + 1}/controller'] for k in range(3)]
        yield plant, controllers, names, {k: np.array(v) for k, v in trace.items()}


def test_one_plant_node_three_cylinders_every_loop_closes(three_in_one_plant) -> None:  # noqa: ANN001
    plant, controllers, names, trace = three_in_one_plant
    for k, target in enumerate(TARGETS):
        assert abs(trace[k][-1] - target) < 5e-4, (k, trace[k][-5:])
        assert (
            controllers[k].sample_count > 0.95 * DURATION_S * 1000
        )  # sampled on every reading of its cylinder
        assert controllers[k].missed_deadlines == 0
    assert plant.samples == round(DURATION_S * 1000)


def test_each_cylinder_has_the_design_topics_under_its_namespace(three_in_one_plant) -> None:  # noqa: ANN001
    _, _, names, _ = three_in_one_plant
    for k in range(1, 4):
        for topic in (
            'encoder/position',
            'chamber_a/pressure',
            'chamber_b/pressure',
            'supply/pressure',
            'piston/state',
            'valve_a/gate',
            'valve_b/gate',
            'valve_a/duty_cycle',
            'valve_b/duty_cycle',
            'setpoint',
            'control_effort',
        ):
            assert f'/rig{k}/{topic}' in names
    assert '/encoder/position' not in names


def test_a_cylinder_of_the_vectorised_plant_moves_as_a_plant_of_its_own(
    three_in_one_plant: tuple[Any, ...], ros_domain_id: int
) -> None:
    """Cylinder 2 of three (seed + 1) against a lone rig with that seed and target.

    The lone rig is built the 'namespaces' way.
    """
    _, _, _, trace = three_in_one_plant
    specs = [s for s in _graph('namespaces', 2) if s.namespace == '/rig2']
    with GraphLockstep(specs, domain_id=ros_domain_id) as graph:
        plant = graph.nodes['/rig2/plant_simulator']
        alone = []
        for _ in range(int(DURATION_S / 0.05)):
            graph.run(graph.now_ns * 1e-9 + 0.05)
            alone.append(float(plant._states[0, 0]))
    # the same physics; only where the integration is split differs (the vectorised plant also
    # stops at the other cylinders' gate edges): measured 2 nm
    assert np.max(np.abs(np.array(alone) - trace[1])) < 1e-7, np.max(
        np.abs(np.array(alone) - trace[1])
    )
