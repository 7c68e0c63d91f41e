"""`simulate` and `run --in-process` (lockstep) are one rig: every shipped scenario agrees.

The core's closed loop (``pneumatic_rig_model.closed_loop``) runs the node graph's timeline,
so both bags hold the same messages: same topics, same bag times, same payload bytes, in the
same order per topic; and so the metrics are identical (tolerance 0, but the wall-clock
figures ``wall_time_s`` and ``real_time_factor``, which are never compared). Two topics are
transport, not behaviour, and compared as far as both carry the same thing
(docs/ARCHITECTURE.md, "Three modes, one rig"):

* ``piston/state``: the node adds the valve spool openings as joints ``valve_a``, ``valve_b``;
  the joint ``piston`` (position, velocity, effort) and the stamps must be equal;
* ``/clock``: the lockstep clock owner publishes every instant a timer of the graph was due
  (PWM edges, watchdogs too), a ``simulate`` bag one per sensor sample: its instants must be
  among the lockstep's.

The graph's bag has ``/diagnostics`` too (the nodes' health at 1 Hz): no node, no diagnostics,
so a ``simulate`` bag has none; and, with faults, the plant node's ``/fault_events``, which
a ``simulate`` bag does not carry as a topic (the loop keeps them: ``LoopRecord.fault_events``).

Test time: a lockstep run costs about half a second of CPU per simulated second here, so a
scenario is compared up to :data:`AFTER_S` after the last of its first reference change and
its faults' ends (at least :data:`AT_LEAST_S`): the start, a step response, every fault's start
and end (any difference in the mechanics shows within the first PWM periods and grows from
there); set ``PNEUMATIC_RIG_MODES_FULL=1`` to compare the whole scenario. One test per
scenario, so the parallel workers spread them.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
from pathlib import Path

import numpy as np
import pytest
from pneumatic_rig.analysis.bag import raw_messages, read_bag, write_bag
from pneumatic_rig.analysis.metrics import compute_metrics
from pneumatic_rig.configuration.scenario import Scenario, available_scenarios, load_scenario
from pneumatic_rig.nodes.reference import build_profile
from pneumatic_rig.runtime.graph_runner import run_scenario_graph
from pneumatic_rig.runtime.simulation import simulate_scenario
from rosbags.typesys import Stores, get_typestore

#: Compared up to this long [s] after the first reference change and the faults' ends ...
AFTER_S = 1.5
#: ... and at least this long [s] (PNEUMATIC_RIG_MODES_FULL=1: the whole scenario).
AT_LEAST_S = 3.0
#: Metrics that measure the computer, not the rig.
WALL_CLOCK_METRICS = ('wall_time_s', 'real_time_factor')
#: Topics compared in part (see the module docstring).
TRANSPORT_TOPICS = ('/clock', '/piston/state')
#: Topics only the node graph records (see the module docstring).
GRAPH_ONLY_TOPICS = {'/diagnostics', '/fault_events'}

_TYPESTORE = get_typestore(Stores.ROS2_JAZZY)


def _first_difference(a: list[tuple[int, bytes]], b: list[tuple[int, bytes]]) -> str | None:
    for k, (x, y) in enumerate(zip(a, b, strict=False)):
        if x != y:
            return f'message {k}: bag time {x[0]} vs {y[0]} ns, payload equal: {x[1] == y[1]}'
    if len(a) != len(b):
        return f'{len(a)} vs {len(b)} messages'
    return None


def _piston(messages: list[tuple[int, bytes]]) -> list[tuple]:
    """(bag time, stamp, position, velocity, effort) of joint ``piston`` in each message."""
    out = []
    for t_ns, data in messages:
        msg = _TYPESTORE.deserialize_cdr(data, 'sensor_msgs/msg/JointState')
        k = list(msg.name).index('piston')
        stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        out.append((t_ns, stamp, msg.position[k], msg.velocity[k], msg.effort[k]))
    return out


def _first_change_s(scenario: Scenario) -> float:
    """When the reference first leaves its value at t = 0 [s] (on the 1 ms grid; 0: never)."""
    profile = build_profile(scenario.nodes['reference'], source=str(scenario.path))
    start = profile.value(0.0)
    times = np.arange(0.0, scenario.duration_s, 1e-3)
    changed = np.flatnonzero([profile.value(float(t)) != start for t in times])
    return float(times[changed[0]]) if changed.size else 0.0


def _compared(name: str) -> Scenario:
    scenario = load_scenario(name)
    if os.environ.get('PNEUMATIC_RIG_MODES_FULL') == '1':
        return scenario
    ends = [f.end_s for f in scenario.faults if math.isfinite(f.end_s)]
    ends += [f.start_s for f in scenario.faults if not math.isfinite(f.end_s)]
    horizon = max(AT_LEAST_S, max([_first_change_s(scenario), *ends]) + AFTER_S)
    return dataclasses.replace(scenario, duration_s=min(scenario.duration_s, horizon))


@pytest.mark.slow
@pytest.mark.parametrize('name', available_scenarios())
def test_simulate_and_lockstep_publish_the_sameraw_messages(
    name: str, tmp_path: Path, ros_domain_id: int
) -> None:
    scenario = _compared(name)
    model = simulate_scenario(scenario)
    write_bag(tmp_path / 'simulate', model)
    graph_bag = run_scenario_graph(
        scenario,
        tmp_path / 'lockstep',
        realtime=False,
        in_process=True,
        progress=False,
        domain_id=ros_domain_id,
    )
    ours, theirs = raw_messages(tmp_path / 'simulate'), raw_messages(graph_bag)
    assert set(ours) <= set(theirs)
    assert set(theirs) - set(ours) <= GRAPH_ONLY_TOPICS
    differences = {
        topic: _first_difference(ours[topic], theirs[topic])
        for topic in sorted(ours)
        if topic not in TRANSPORT_TOPICS
    }
    assert {t: d for t, d in differences.items() if d is not None} == {}
    assert _piston(ours['/piston/state']) == _piston(theirs['/piston/state'])
    lockstep_instants = {t for t, _ in theirs['/clock']}
    assert {t for t, _ in ours['/clock']} <= lockstep_instants

    model_metrics = compute_metrics(model)
    graph_metrics = compute_metrics(read_bag(graph_bag))
    for key in WALL_CLOCK_METRICS:
        model_metrics.pop(key, None)
        graph_metrics.pop(key, None)
    # as text: a NaN metric equals a NaN metric
    assert json.dumps(model_metrics, sort_keys=True, default=str) == json.dumps(
        graph_metrics, sort_keys=True, default=str
    )
    assert model.air_consumption_kg == read_bag(graph_bag).air_consumption_kg
