"""The plant and the reference as a ROS user sees them: ``/diagnostics``, reset, run-time faults.

Over Fast DDS on loopback, from a probe node, as ``ros2 topic echo /diagnostics``,
``ros2 service call /plant_simulator/reset std_srvs/srv/Trigger`` and ``ros2 param set`` do.
Sim time: the probe steps ``/clock``, so what the status says at each instant is exact.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest
from diagnostic_msgs.msg import DiagnosticArray
from pneumatic_rig.nodes.plant_simulator import PlantSimulator
from pneumatic_rig.nodes.qos import gate_qos, latched_qos, rig_qos
from pneumatic_rig.nodes.reference import Reference
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool, Float64, String
from std_srvs.srv import Trigger

LASHIP = Path(__file__).resolve().parents[1] / 'config' / 'laship.yaml'
MS = 1_000_000
#: the status every 10 ms of sim time, so that a test steps few clock instants
PERIOD = ['-p', 'diagnostics_period_s:=0.01']
#: the laship.yaml profile has no reference section (scenarios give it): a step at 1 s
STEP = [
    '-p',
    'reference.kind:=step',
    '-p',
    'reference.initial_value:=0.07',
    '-p',
    'reference.final_value:=0.08',
    '-p',
    'reference.step_time_s:=1.0',
]


class Rig:
    """A plant (and a reference) in sim time with a probe that hears what a user would."""

    def __init__(self, ros: Any) -> None:
        self.h = ros(args=['--ros-args', '--params-file', str(LASHIP), *PERIOD, *STEP])
        sim_time = [Parameter('use_sim_time', value=True)]
        self.plant = self.h.add(
            PlantSimulator(context=self.h.context, parameter_overrides=sim_time)
        )
        self.reference = self.h.add(
            Reference(context=self.h.context, parameter_overrides=sim_time)
        )
        probe = self.h.probe
        self.statuses: list[Any] = []
        probe.create_subscription(
            DiagnosticArray,
            '/diagnostics',
            lambda m: self.statuses.extend(m.status),
            rig_qos(100),
        )
        self.states: list[JointState] = []
        probe.create_subscription(JointState, 'piston/state', self.states.append, rig_qos(100))
        self.events: list[dict] = []
        probe.create_subscription(
            String,
            'fault_events',
            lambda m: self.events.append(json.loads(m.data)),
            latched_qos(100),
        )
        self.setpoints: list[float] = []
        probe.create_subscription(Float64, 'setpoint', lambda m: self.setpoints.append(m.data), 10)
        self.gate_a = probe.create_publisher(Bool, 'valve_a/gate', gate_qos(10, 0.02))
        self.parameters = AsyncParameterClient(probe, 'plant_simulator')
        self.reset_plant = probe.create_client(Trigger, '/plant_simulator/reset')
        self.reset_reference = probe.create_client(Trigger, '/reference/reset')
        assert self.h.spin_until(
            lambda: (
                self.gate_a.get_subscription_count() >= 1
                and self.reset_plant.service_is_ready()
                and self.reset_reference.service_is_ready()
                and self.parameters.services_are_ready()
            )
        )
        self.t_ns = 0
        self.h.publish_clock(0)

    def run_to(self, t_s: float) -> None:
        """Step ``/clock`` ms by ms to ``t_s``, each step once the plant has sampled it."""
        while self.t_ns < round(t_s * 1e9):
            self.t_ns += MS
            self.h.publish_clock(self.t_ns, settle=1)
            # the probe has the plant's sample of this instant (so it lags behind in nothing)
            assert self.h.spin_until(lambda t=self.t_ns: self.last_state_ns() == t), self.t_ns
        self.h.spin_for(0.05)

    def last_state_ns(self) -> int | None:
        if not self.states:
            return None
        stamp = self.states[-1].header.stamp
        return stamp.sec * 1_000_000_000 + stamp.nanosec

    def call(self, client: Any) -> Any:
        return self.h.call(client, Trigger.Request())

    def status(self, name: str) -> Any:
        return [s for s in self.statuses if s.name == name][-1]


@pytest.fixture
def rig(ros: Any) -> Rig:
    return Rig(ros)


def _values(status: Any) -> dict[str, str]:
    return {kv.key: kv.value for kv in status.values}


def test_plant_status_is_ok_then_warns_while_a_fault_injected_at_run_time_is_active(
    rig: Rig,
) -> None:
    rig.run_to(0.05)
    status = rig.status('plant_simulator: plant')
    assert (status.level, status.message) == (b'\x00', 'running')
    assert status.hardware_id == '/'
    assert _values(status)['supply_pressure_pa'] == '700000'
    # as `ros2 param set`: a leak on chamber a from 0.1 s to 0.2 s, set over DDS
    future = rig.parameters.set_parameters_atomically(
        [
            Parameter('faults.kind', value=['leak_to_atmosphere']),
            Parameter('faults.target', value=['a']),
            Parameter('faults.start_s', value=[0.1]),
            Parameter('faults.end_s', value=[0.2]),
            Parameter('faults.value', value=[2.0e-9]),
        ]
    )
    assert rig.h.spin_until(future.done)
    assert future.result().result.successful
    # as `ros2 param load` of a file with another fault: one array at a time, so each alone
    # is refused (a new kind with the old times would start a fault now) and nothing changes
    future = rig.parameters.set_parameters([Parameter('faults.kind', value=['valve_stuck_open'])])
    assert rig.h.spin_until(future.done)
    (refused,) = future.result().results
    assert not refused.successful and 'change together' in refused.reason, refused
    # the same value again alone, as `ros2 param load` of a `ros2 param dump` sends it: no change
    future = rig.parameters.set_parameters([Parameter('faults.value', value=[2.0e-9])])
    assert rig.h.spin_until(future.done)
    assert future.result().results[0].successful
    rig.run_to(0.15)
    status = rig.status('plant_simulator: plant')
    assert status.level == b'\x01', status.message
    assert 'fault active: leak_to_atmosphere a' in status.message
    assert _values(status)['active_faults'] == 'leak_to_atmosphere a'
    # a fault injected beside it, and cleared: the leak goes on through both changes (it
    # ended and started again, "replaced", and a frozen sensor froze anew); 1e-3 a number, as
    # rcl and a scenario file read it (YAML 1.1 reads a string)
    for t_s, text in (
        (0.15, '[{kind: sensor_bias, target: position, value: 1e-3}]'),
        (0.18, ''),
    ):
        rig.run_to(t_s)
        future = rig.parameters.set_parameters([Parameter('inject_faults', value=text)])
        assert rig.h.spin_until(future.done) and future.result().results[0].successful
    rig.run_to(0.25)
    assert rig.status('plant_simulator: plant').level == b'\x00'
    # the faults' starts and ends reached the probe on fault_events, at their instants
    assert [(e['event'], e['t_s'], e['kind']) for e in rig.events] == [
        ('start', 0.1, 'leak_to_atmosphere'),
        ('start', 0.15, 'sensor_bias'),
        ('end', 0.18, 'sensor_bias'),
        ('end', 0.2, 'leak_to_atmosphere'),
    ]


def test_reset_puts_the_plant_back_in_its_initial_state_and_restarts_the_reference(
    rig: Rig,
) -> None:
    x0 = rig.plant.plant_parameters.initial_position_m
    rig.gate_a.publish(Bool(data=True))  # valve a energised: the piston moves
    rig.run_to(0.3)
    assert abs(rig.states[-1].position[0] - x0) > 1e-4
    response = rig.call(rig.reset_plant)
    assert response.success and 'initial state' in response.message
    rig.run_to(0.301)
    (after,) = [m for m in rig.states if m.header.stamp.nanosec == 301 * MS]
    # 1 ms after the reset: back at the initial position (it moved > 0.1 mm before)
    assert abs(after.position[0] - x0) < 1e-5
    # and valve a still energised: its driver sent no new edge, the valve stays as it set it
    assert after.position[1] == 1.0
    assert rig.plant.resets >= 1  # a retried call may have reset twice
    assert rig.status('plant_simulator: plant').values  # still reporting after the reset
    assert rig.call(rig.reset_reference).success
    assert rig.reference.resets >= 1
    rig.run_to(0.35)
    reference = rig.status('reference: reference')
    assert reference.level == b'\x00'
    # the profile's time restarted at the reset (0.301 s): about 0.05 s now
    assert float(_values(reference)['t_s']) < 0.06


def test_a_fault_injected_now_with_a_parameter_shows_in_the_state_and_the_status(
    rig: Rig,
) -> None:
    rig.gate_a.publish(Bool(data=True))  # valve a energised: its spool opens
    rig.run_to(0.1)
    assert rig.states[-1].position[1] == 1.0  # joint valve_a: opening 1 = energised
    # as `ros2 param set /plant_simulator inject_faults "[{kind: valve_stuck_closed, ...}]"`
    future = rig.parameters.set_parameters(
        [Parameter('inject_faults', value='[{kind: valve_stuck_closed, target: a}]')]
    )
    assert rig.h.spin_until(future.done)
    assert future.result().results[0].successful
    rig.run_to(0.15)
    assert rig.states[-1].position[1] == 0.0  # stuck closed although energised
    status = rig.status('plant_simulator: plant')
    assert status.level == b'\x01' and 'valve_stuck_closed a' in status.message
    # cleared: the valve follows its gate again
    future = rig.parameters.set_parameters([Parameter('inject_faults', value='')])
    assert rig.h.spin_until(future.done)
    assert future.result().results[0].successful
    rig.run_to(0.2)
    assert rig.states[-1].position[1] == 1.0
    assert [e['event'] for e in rig.events] == ['start', 'end']
    assert 0.1 <= rig.events[0]['t_s'] < rig.events[1]['t_s'] <= 0.2
    # a bad description is refused with the reason, and changes nothing
    future = rig.parameters.set_parameters(
        [Parameter('inject_faults', value='[{kind: no_such_fault}]')]
    )
    assert rig.h.spin_until(future.done)
    result = future.result().results[0]
    assert not result.successful and 'inject_faults[0].kind' in result.reason


def test_wait_for_start_holds_the_initial_state_until_the_start_message(ros: Any) -> None:
    """Real time, as `pneumatic-rig run` starts the processes: nothing moves before `start`."""
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from std_msgs.msg import Header

    h = ros(
        args=[
            '--ros-args',
            '--params-file',
            str(LASHIP),
            *PERIOD,
            *STEP,
            '-p',
            'wait_for_start:=true',
            '-p',
            'gate_liveliness_lease_s:=0.0',
        ]
    )
    plant = h.add(PlantSimulator(context=h.context))
    h.add(Reference(context=h.context))
    states: list[JointState] = []
    setpoints: list[float] = []
    statuses: list[Any] = []
    h.probe.create_subscription(JointState, 'piston/state', states.append, rig_qos(100))
    h.probe.create_subscription(Float64, 'setpoint', lambda m: setpoints.append(m.data), 10)
    h.probe.create_subscription(
        DiagnosticArray, '/diagnostics', lambda m: statuses.extend(m.status), 100
    )
    gate_a = h.probe.create_publisher(Bool, 'valve_a/gate', rig_qos())
    latched = QoSProfile(
        depth=1,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL,
    )
    start = h.probe.create_publisher(Header, 'start', latched)
    assert h.spin_until(lambda: gate_a.get_subscription_count() >= 1)
    gate_a.publish(Bool(data=True))  # energised: it would move the piston at once
    assert h.spin_until(lambda: len(states) >= 200)
    x0 = plant.plant_parameters.initial_position_m
    assert {m.position[0] for m in states} == {x0}  # held, and published
    assert setpoints == []  # the reference has not started
    held = [s for s in statuses if s.name == 'plant_simulator: plant']
    # (the level and message may also tell of late ticks: real time on a busy machine)
    assert held
    for status in held:
        values = {kv.key: kv.value for kv in status.values}
        assert (values['holding_for_start'], values['t_s']) == ('true', '0')
    start.publish(Header())  # a zero stamp: t = 0 when received
    assert h.spin_until(lambda: abs(states[-1].position[0] - x0) > 1e-4)  # it runs now
    assert h.spin_until(lambda: len(setpoints) > 0)
    assert setpoints[0] == 0.07  # the profile from its t = 0
