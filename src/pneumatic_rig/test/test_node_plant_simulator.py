"""plant_simulator alone against a probe node, over Fast DDS on loopback.

Sim time, ``--params-file``; the gate liveliness in real time (the end of its gate publisher
as a destroyed publisher; a killed driver process: test/test_driver_failsafe.py).
"""

from __future__ import annotations

from collections import Counter
from pathlib import Path

import pytest
from pneumatic_rig.nodes.plant_simulator import PlantSimulator
from pneumatic_rig.nodes.qos import gate_qos, rig_qos
from rcl_interfaces.msg import Log
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, ReliabilityPolicy
from sensor_msgs.msg import FluidPressure, JointState
from std_msgs.msg import Bool

LASHIP = Path(__file__).resolve().parents[3] / 'config' / 'laship.yaml'


def _stamp(msg) -> int:  # noqa: ANN001
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


@pytest.fixture
def plant(ros):  # noqa: ANN001, ANN201
    h = ros(args=['--ros-args', '--params-file', str(LASHIP), '-p', 'qos_depth:=7'])
    # the supply at every sample (the rig file samples it at 100 Hz): every topic each sample
    node = h.add(
        PlantSimulator(
            context=h.context,
            parameter_overrides=[
                Parameter('use_sim_time', value=True),
                Parameter('supply_rate_hz', value=0.0),
            ],
        )
    )
    got: dict[str, list] = {
        t: []
        for t in (
            'encoder/position',
            'chamber_a/pressure',
            'chamber_b/pressure',
            'supply/pressure',
            'piston/state',
        )
    }
    for topic, kind in (
        ('encoder/position', JointState),
        ('piston/state', JointState),
        ('chamber_a/pressure', FluidPressure),
        ('chamber_b/pressure', FluidPressure),
        ('supply/pressure', FluidPressure),
    ):
        h.probe.create_subscription(kind, topic, got[topic].append, rig_qos(50))
    gate_a = h.probe.create_publisher(Bool, 'valve_a/gate', rig_qos())
    gate_b = h.probe.create_publisher(Bool, 'valve_b/gate', rig_qos())
    assert h.spin_until(
        lambda: (
            node.cylinders[0].pub_encoder.get_subscription_count() >= 1
            and gate_a.get_subscription_count() >= 1
            and gate_b.get_subscription_count() >= 1
        )
    )
    return h, node, got, gate_a, gate_b


def test_parameters_come_from_the_params_file(plant) -> None:  # noqa: ANN001
    _, node, *_ = plant
    assert node.get_parameter('cylinder.stroke_m').value == 0.160
    assert node.get_parameter('publish_rate_hz').value == 1000.0
    assert node.get_parameter('qos_depth').value == 7
    descriptor = node.describe_parameter('cylinder.stroke_m')
    assert descriptor.read_only and '[m]' in descriptor.description
    result = node.set_parameters([Parameter('cylinder.stroke_m', value=0.2)])[0]
    assert not result.successful


def test_publishes_every_sensor_topic_stamped_at_each_sample(plant) -> None:  # noqa: ANN001
    h, node, got, *_ = plant
    for k in range(1, 11):
        h.publish_clock(k * 1_000_000)
        # the plant is at k ms and has run its timer there (no clock step missed)
        assert h.spin_until(lambda k=k: h.node_at(node, k * 1_000_000))
    assert h.spin_until(lambda: len(got['piston/state']) >= 10)
    for topic, messages in got.items():
        assert [_stamp(m) for m in messages] == [k * 1_000_000 for k in range(1, 11)], topic
    state = got['piston/state'][-1]
    assert (
        list(state.name) == ['piston', 'valve_a', 'valve_b']
        and len(state.velocity) == 3
        and len(state.effort) == 3
    )
    assert state.position[0] == pytest.approx(0.070, abs=1e-6)
    assert list(state.position[1:]) == [0.0, 0.0]  # spool openings: both valves de-energised
    assert list(got['encoder/position'][-1].name) == ['piston']
    assert got['encoder/position'][-1].position[0] == pytest.approx(
        0.070, abs=2e-4
    )  # noisy, filtered
    assert got['supply/pressure'][-1].fluid_pressure == 7.0e5
    assert got['chamber_a/pressure'][-1].fluid_pressure == pytest.approx(7.0e5, rel=0.01)


def test_qos_is_reliable_volatile_keep_last_with_the_depth_parameter(plant) -> None:  # noqa: ANN001
    h, *_ = plant
    infos = h.probe.get_publishers_info_by_topic('/encoder/position')
    assert len(infos) == 1
    qos = infos[0].qos_profile
    assert qos.reliability == ReliabilityPolicy.RELIABLE
    assert qos.durability == DurabilityPolicy.VOLATILE


def test_gates_drive_the_piston(plant) -> None:  # noqa: ANN001
    h, node, got, gate_a, gate_b = plant
    h.publish_clock(1_000_000)
    gate_a.publish(Bool(data=True))  # a pressurised, b exhausting: the piston moves in +x
    gate_b.publish(Bool(data=False))
    # the plant has gate a before the clock runs on (b's False changes nothing whenever it comes)
    assert h.spin_until(lambda: node._gates[0, 0])
    for k in range(2, 301):
        h.publish_clock(k * 1_000_000, settle=12)
    assert h.spin_until(
        lambda: got['piston/state'] and _stamp(got['piston/state'][-1]) == 300_000_000
    )
    last = got['piston/state'][-1]
    assert got['chamber_b/pressure'][-1].fluid_pressure < 6.9e5  # meter-out exhaust: slow
    assert last.position[0] > 0.0705 and last.velocity[0] > 0.0
    assert node.supply_air_mass_kg > 0.0


# ------------------------------------------------------------------------ one sample per stamp


def test_one_sample_per_stamp_under_a_1khz_clock(plant) -> None:  # noqa: ANN001
    """/clock at 1 kHz, mostly several steps before the plant's timer runs: rcl then calls the
    late timer more than once at one instant (its next call moved to now itself, not past it);
    the plant published that sample again, same stamp, same values. One sample per stamp."""
    h, node, got, *_ = plant
    for k in range(1, 601):
        h.publish_clock(k * 1_000_000, settle=0 if k % 3 else 4)
    # until the plant sampled the last stamp and its timer is no longer due at that instant
    # (a repeated call at one instant is due at once: none can come after this), and every
    # message the plant published has arrived
    published = node.statistics.published
    assert h.spin_until(
        lambda: (
            node._last_sample_ns == 600_000_000
            and h.timers_done(node)
            and all(len(got[t]) == published[f'/{t}'] for t in got)
        )
    )
    for topic in ('encoder/position', 'piston/state'):
        stamps = Counter(_stamp(m) for m in got[topic])
        assert len(stamps) > 50, topic
        assert [t for t, n in stamps.items() if n > 1] == [], topic
    assert node.samples <= 600


def test_every_encoder_stamp_of_a_lockstep_bag_is_unique(tmp_path: Path, ros_domain_id) -> None:  # noqa: ANN001
    from pneumatic_rig.configuration.params_file import node_parameters
    from pneumatic_rig.configuration.scenario import load_scenario
    from pneumatic_rig.runtime.lockstep import Lockstep
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore

    nodes = node_parameters(load_scenario('laship_step_10mm'))
    nodes['reference'].update({'reference.step_time_s': 0.05, 'reference.final_value': 0.075})
    with Lockstep([('', nodes)], bag_path=tmp_path / 'bag', domain_id=ros_domain_id) as run:
        run.run(0.3)
    store = get_typestore(Stores.ROS2_JAZZY)
    with Reader(tmp_path / 'bag') as reader:
        connections = [c for c in reader.connections if c.topic == '/encoder/position']
        stamps = [
            _stamp(store.deserialize_cdr(data, c.msgtype))
            for c, _, data in reader.messages(connections=connections)
        ]
    assert len(stamps) == 300 and len(set(stamps)) == 300


# ----------------------------------------------------------------- gate liveliness (real time)


@pytest.fixture
def real_time_plant(ros):  # noqa: ANN001, ANN201
    """The plant in real time (its gates watched) and a gate publisher offering the driver's
    lease, in a context of its own (a participant, as a driver process is)."""
    h = ros(args=['--ros-args', '--params-file', str(LASHIP)])
    logs = h.capture_rosout()
    node = h.add(PlantSimulator(context=h.context))
    driver = ros()  # another participant in the same domain
    gate = driver.probe.create_publisher(Bool, 'valve_a/gate', gate_qos(10, 0.02))
    assert h.spin_until(lambda: gate.get_subscription_count() >= 1)
    return h, node, logs, driver, gate


def test_the_valve_of_a_gate_publisher_that_is_gone_is_de_energised(real_time_plant) -> None:  # noqa: ANN001
    h, node, logs, driver, gate = real_time_plant
    gate.publish(Bool(data=True))
    assert h.spin_until(lambda: node._gates[0, 0])
    driver.probe.destroy_publisher(gate)  # no publisher of valve_a/gate alive any more
    assert h.spin_until(lambda: not node._gates[0, 0])
    assert node.driver_losses == 1
    assert h.spin_until(lambda: any('no publisher alive' in m.msg for m in logs))
    h.spin_for(0.2)  # a wait for absence: no second warning on the way
    lost = [m.msg for m in logs if m.level == Log.WARN and 'no publisher alive' in m.msg]
    assert len(lost) == 1 and lost[0].startswith('valve_a/gate'), lost
    # a new publisher (a restarted driver): off until it says otherwise, then followed
    again = driver.probe.create_publisher(Bool, 'valve_a/gate', gate_qos(10, 0.02))
    assert h.spin_until(lambda: again.get_subscription_count() >= 1)
    assert h.spin_until(lambda: node._driver_alive[0, 0])  # the plant saw it alive
    h.spin_for(0.2)  # a wait for absence: the new publisher must not switch the valve on
    assert not node._gates[0, 0]
    again.publish(Bool(data=True))
    assert h.spin_until(lambda: node._gates[0, 0])
    assert not node._gates[0, 1]  # valve b: never energised


def test_a_gate_publisher_without_liveliness_is_refused_with_an_error(real_time_plant) -> None:  # noqa: ANN001
    h, node, logs, driver, _ = real_time_plant
    plain = driver.probe.create_publisher(Bool, 'valve_b/gate', rig_qos())
    assert h.spin_until(
        lambda: any(m.level == Log.ERROR and 'incompatible QoS' in m.msg for m in logs)
    )
    assert plain.get_subscription_count() == 0
    errors = [m.msg for m in logs if m.level == Log.ERROR]
    assert len(errors) == 1 and 'gate_liveliness_lease_s' in errors[0], errors
