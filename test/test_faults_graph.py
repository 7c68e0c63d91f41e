"""Faults through the node graph (lockstep).

The plant_simulator applies them, the bag shows them, simulate agrees.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from pneumatic_rig.analysis.bag import read_bag
from pneumatic_rig.configuration.scenario import Scenario, load_scenario
from pneumatic_rig.runtime.graph_runner import run_scenario_graph
from pneumatic_rig.testing.domains import leased_domain
from pneumatic_rig_model.faults import Fault, faults_to_parameters
from pneumatic_rig_model.reference import reference_from_parameters
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_typestore

_TYPESTORE = get_typestore(Stores.ROS2_JAZZY)


def _scenario(
    name: str, *, duration_s: float, reference: dict[str, Any], faults: list[Fault]
) -> Scenario:
    scenario = load_scenario(name)
    scenario.duration_s = duration_s
    scenario.nodes['reference'].update({f'reference.{k}': v for k, v in reference.items()})
    flat = {k: v for k, v in scenario.nodes['reference'].items() if k.startswith('reference.')}
    scenario.reference = reference_from_parameters(flat, source=name, prefix='reference.')
    scenario.faults = list(faults)
    for key in faults_to_parameters([]):
        scenario.nodes['plant_simulator'].pop(key, None)
    if faults:
        scenario.nodes['plant_simulator'].update(faults_to_parameters(faults))
    return scenario


def _run(scenario: Scenario, out: Path, domain_id: int) -> Path:
    return run_scenario_graph(
        scenario, out, realtime=False, in_process=True, progress=False, domain_id=domain_id
    )


def _custom(bag: Path) -> dict[str, str]:
    info = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    return info.get('custom_data') or {}


def _joint_states(bag: Path, topic: str = '/piston/state') -> dict[str, np.ndarray]:
    """Stamps [s] and every joint's position/velocity/effort columns of ``topic``."""
    t, rows, names = [], [], None
    with Reader(bag) as reader:
        connections = [c for c in reader.connections if c.topic == topic]
        for connection, _, data in reader.messages(connections):
            msg = _TYPESTORE.deserialize_cdr(data, connection.msgtype)
            names = list(msg.name)
            t.append(msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9)
            rows.append((list(msg.position), list(msg.velocity), list(msg.effort)))
    out = {'t': np.array(t), 'names': names}
    for k, field in enumerate(('position', 'velocity', 'effort')):
        out[field] = np.array([r[k] for r in rows])
    return out


def _stamps(bag: Path, topic: str) -> np.ndarray:
    with Reader(bag) as reader:
        connections = [c for c in reader.connections if c.topic == topic]
        out = []
        for connection, _, data in reader.messages(connections):
            msg = _TYPESTORE.deserialize_cdr(data, connection.msgtype)
            out.append(msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9)
    return np.array(out)


def _within(t: np.ndarray, start: float, end: float) -> np.ndarray:
    return (t >= start - 1e-9) & (t < end - 1e-9)


def test_run_agrees_with_simulate_under_a_valve_fault(tmp_path: Path, ros_domain_id: int) -> None:
    """laship_step_10mm_valve_b_stuck_closed, shortened.

    The graph's piston follows simulate's within 0.1 mm.
    """
    from pneumatic_rig.runtime.simulation import simulate_scenario

    fault = Fault('valve_stuck_closed', 2.0, 3.0, 'b')
    scenario = _scenario(
        'laship_step_10mm_valve_b_stuck_closed',
        duration_s=3.6,
        reference={'step_time_s': 0.5},
        faults=[fault],
    )
    bag = _run(scenario, tmp_path, ros_domain_id)
    graph, model = read_bag(bag), simulate_scenario(scenario)
    t = np.arange(0.01, 3.6, 0.005)
    xg, xm = graph.piston_position.hold(t), model.piston_position.hold(t)
    assert np.max(np.abs(xg - xm)) < 1e-4
    during = (t > 2.3) & (t < 3.0)
    before = (t > 1.6) & (t < 2.0)
    # chamber b exhausts: the piston is pushed off by > 0.5 mm
    assert np.mean(xg[during]) - np.mean(xg[before]) > 5e-4
    events = json.loads(_custom(bag)['pneumatic_rig.fault_events'])
    assert [(e['event'], e['t_s']) for e in events] == [('start', 2.0), ('end', 3.0)]
    assert json.loads(_custom(bag)['pneumatic_rig.faults']) == [
        {'kind': 'valve_stuck_closed', 'target': 'b', 'start_s': 2.0, 'end_s': 3.0, 'value': 0.0}
    ]
    # simulate's bag of the shipped scenario lists its faults the same way
    from pneumatic_rig.cli.simulate import simulate_to

    name = 'laship_step_10mm_valve_b_stuck_closed'
    simulate_to(name, tmp_path / 'simulate', plots=False, progress=False)
    (shipped,) = load_scenario(name).faults
    assert json.loads(_custom(tmp_path / 'simulate' / 'run')['pneumatic_rig.faults']) == [
        {
            'kind': shipped.kind,
            'target': shipped.target,
            'start_s': shipped.start_s,
            'end_s': shipped.end_s,
            'value': shipped.value,
        }
    ]
    # the stuck valve itself, in piston/state: spool b closed throughout, though its gate still
    # switches
    state = _joint_states(bag)
    assert state['names'] == ['piston', 'valve_a', 'valve_b']
    # the sample at 2.0 s holds the state before the fault acts
    stuck = _within(state['t'], 2.0005, 3.0)
    assert np.all(state['position'][stuck, 2] == 0.0)
    assert np.any(state['position'][_within(state['t'], 1.0, 2.0), 2] > 0.5)
    assert np.max(graph.gate_b.hold(state['t'][stuck])) == 1.0


# one short IPA step (encoder, ideal valves, noisy pressure transducers) carries every fault with
# a direct observable, each in its own window
DIRECT_FAULTS = [
    Fault('valve_stuck_open', 0.30, 0.40, 'a'),
    Fault('valve_stuck_closed', 0.45, 0.55, 'b'),
    Fault('valve_slow', 0.60, 0.70, 'a', 0.01),
    Fault('supply_pressure', 0.75, 0.85, '', 5.0e5),
    Fault('sensor_dropout', 0.90, 0.95, 'position'),
    Fault('sensor_frozen', 1.00, 1.05, 'pressure_a'),
    Fault('sensor_bias', 1.10, 1.15, 'position', 1.0e-3),
    Fault('sensor_noise_burst', 1.20, 1.25, 'pressure_b', 2.0e4),
    Fault('encoder_missed_counts', 1.30, math.inf, 'position', 5.0),
]


def test_every_fault_with_a_direct_observable_shows_in_the_bag(
    tmp_path: Path, ros_domain_id: int
) -> None:
    scenario = _scenario(
        'ipa_step',
        duration_s=1.4,
        reference={'step_time_s': 0.1, 'final_value': 0.07},
        faults=DIRECT_FAULTS,
    )
    bag = _run(scenario, tmp_path, ros_domain_id)
    run = read_bag(bag)
    state = _joint_states(bag)
    ts, opening_a, opening_b = state['t'], state['position'][:, 1], state['position'][:, 2]
    truth = run.piston_position
    # valves: held open / closed whatever the gate says; slow: a spool between its ends for ~10 ms
    # per edge (the sample at a fault's start holds the state before the fault acts: windows from
    # the next one)
    assert np.all(opening_a[_within(ts, 0.3005, 0.40)] == 1.0)
    assert np.min(run.gate_a.hold(ts[_within(ts, 0.30, 0.40)])) == 0.0  # de-energised at times
    assert np.all(opening_b[_within(ts, 0.4505, 0.55)] == 0.0)
    assert np.max(run.gate_b.hold(ts[_within(ts, 0.45, 0.55)])) == 1.0  # energised at times
    partial = (opening_a > 0.0) & (opening_a < 1.0)
    assert np.sum(partial & _within(ts, 0.60, 0.71)) >= 10
    assert not np.any(
        partial & ~_within(ts, 0.60, 0.71)
    )  # ideal IPA valves otherwise: fully open or closed
    # supply: supply/pressure reports the supply delivered
    supply = run.supply_pressure
    assert np.all(supply.y[_within(supply.t, 0.75, 0.85)] == 5.0e5)
    assert np.all(supply.y[~_within(supply.t, 0.75, 0.85)] == pytest.approx(7.013e5))
    # sensors: reported vs ground truth
    enc = run.encoder_position
    assert not np.any(_within(enc.t, 0.90, 0.95)) and np.sum(_within(truth.t, 0.90, 0.95)) == 50
    pa = run.pressure_a
    frozen = pa.y[_within(pa.t, 1.00, 1.05)]
    assert (
        frozen.size == 50
        and np.all(frozen == frozen[0])
        and np.std(pa.y[_within(pa.t, 0.95, 1.00)]) > 0
    )
    pitch = 1.69e-4
    quantised = pitch * np.floor(truth.hold(enc.t) / pitch + 1e-9)
    offset = enc.y - quantised
    assert np.allclose(offset[_within(enc.t, 1.10, 1.15)], 1.0e-3, atol=1e-9)
    assert np.allclose(offset[_within(enc.t, 0.0, 1.10)], 0.0, atol=1e-9)
    assert np.allclose(offset[enc.t >= 1.30 - 1e-9], -5 * pitch, atol=1e-9)
    pb = run.pressure_b
    burst = np.diff(pb.y[_within(pb.t, 1.20, 1.25)])
    calm = np.diff(pb.y[_within(pb.t, 1.15, 1.20)])
    assert np.std(burst) > 10 * np.std(calm)
    # every start and end at its instant, in the bag's metadata
    events = json.loads(_custom(bag)['pneumatic_rig.fault_events'])
    expected = sorted(
        [(f.start_s, 'start', f.kind) for f in DIRECT_FAULTS]
        + [(f.end_s, 'end', f.kind) for f in DIRECT_FAULTS if f.end_s < 1.4]
    )
    assert sorted((e['t_s'], e['event'], e['kind']) for e in events) == expected


@pytest.fixture(scope='module')
def step_baseline(
    tmp_path_factory: pytest.TempPathFactory,
) -> tuple[dict[str, Any], Any]:
    scenario = _scenario(
        'ipa_step', duration_s=0.5, reference={'step_time_s': 0.1, 'final_value': 0.07}, faults=[]
    )
    with leased_domain() as domain:
        bag = _run(scenario, tmp_path_factory.mktemp('baseline'), domain)
    return _joint_states(bag), read_bag(bag)


@pytest.mark.parametrize(
    'fault',
    [
        Fault('leak_between_chambers', 0.15, 0.4, '', 2.0e-9),
        Fault('leak_to_atmosphere', 0.15, 0.4, 'a', 2.0e-9),
        Fault('leak_to_atmosphere', 0.15, 0.4, 'b', 2.0e-9),
        Fault('load_force', 0.15, 0.4, '', 150.0),
        Fault('friction_increase', 0.15, 0.4, '', 3.0),
    ],
    ids=lambda f: f'{f.kind}_{f.target}'.rstrip('_'),
)
def test_plant_faults_change_the_ground_truth_from_their_start(
    tmp_path: Path, ros_domain_id: int, step_baseline: tuple[dict[str, Any], Any], fault: Fault
) -> None:
    """Against the fault-free run (lockstep is deterministic).

    piston/state is identical before the fault's start, not after.
    """
    base, base_run = step_baseline
    scenario = _scenario(
        'ipa_step',
        duration_s=0.5,
        reference={'step_time_s': 0.1, 'final_value': 0.07},
        faults=[fault],
    )
    bag = _run(scenario, tmp_path, ros_domain_id)
    state = _joint_states(bag)
    assert np.array_equal(state['t'], base['t'])
    before = state['t'] < 0.15 - 1e-9
    assert np.array_equal(state['position'][before], base['position'][before])
    assert np.array_equal(state['effort'][before], base['effort'][before])
    after = _within(state['t'], 0.15, 0.4)
    deviation = np.max(np.abs(state['position'][after, 0] - base['position'][after, 0]))
    force_change = np.max(np.abs(state['effort'][after, 0] - base['effort'][after, 0]))
    assert deviation > 2e-5 or force_change > 5.0, (deviation, force_change)
    if (
        fault.kind == 'leak_to_atmosphere'
    ):  # the air lost through the leak is drawn from the supply
        assert read_bag(bag).air_consumption_kg > base_run.air_consumption_kg
    events = json.loads(_custom(bag)['pneumatic_rig.fault_events'])
    assert [(e['t_s'], e['event']) for e in events] == [(0.15, 'start'), (0.4, 'end')]


def test_encoder_dropout_scenario_silences_the_encoder_for_0_2_s(
    tmp_path: Path, ros_domain_id: int
) -> None:
    scenario = load_scenario('ipa_step_encoder_dropout')
    assert [(f.kind, f.target, f.start_s, f.end_s) for f in scenario.faults] == [
        ('sensor_dropout', 'position', 1.05, 1.25)
    ]
    scenario.duration_s = 1.5
    bag = _run(scenario, tmp_path, ros_domain_id)
    enc = _stamps(bag, '/encoder/position')
    state = _stamps(bag, '/piston/state')
    assert not np.any(_within(enc, 1.05, 1.25)) and np.sum(_within(enc, 0.85, 1.05)) == 200
    assert np.sum(_within(state, 1.05, 1.25)) == 200
    run = read_bag(bag)
    duty = run.duty_a
    assert not np.any(
        _within(duty.t, 1.051, 1.25)
    )  # the sensor-triggered controller waits for readings
    assert np.sum(_within(duty.t, 1.25, 1.5)) >= 240  # and samples again once they are back
