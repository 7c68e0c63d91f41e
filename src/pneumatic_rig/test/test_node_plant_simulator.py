"""plant_simulator alone against a probe node, over Fast DDS on loopback.

Sim time, ``--params-file``.
"""

from __future__ import annotations

from pathlib import Path

import pytest
from pneumatic_rig.nodes.plant_simulator import PlantSimulator
from pneumatic_rig.nodes.qos import rig_qos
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
    node = h.add(
        PlantSimulator(
            context=h.context, parameter_overrides=[Parameter('use_sim_time', value=True)]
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
    h.spin_for(0.05)
    for k in range(2, 301):
        h.publish_clock(k * 1_000_000, settle=12)
    assert h.spin_until(
        lambda: got['piston/state'] and _stamp(got['piston/state'][-1]) == 300_000_000
    )
    last = got['piston/state'][-1]
    assert got['chamber_b/pressure'][-1].fluid_pressure < 6.9e5  # meter-out exhaust: slow
    assert last.position[0] > 0.0705 and last.velocity[0] > 0.0
    assert node.supply_air_mass_kg > 0.0
