"""The valve driver and the controller on ``/diagnostics``, and their reset services.

Over Fast DDS on loopback from a probe node, as ``ros2 topic echo /diagnostics`` and
``ros2 service call /valve_driver/reset std_srvs/srv/Trigger`` do; sim time stepped by the
probe. The level rules are docs/DIAGNOSTICS.md's: a fail-safe is ERROR, a rejected command
WARN.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
from diagnostic_msgs.msg import DiagnosticArray
from pneumatic_rig.nodes.controller import Controller
from pneumatic_rig.nodes.qos import rig_qos
from pneumatic_rig.nodes.reference import Reference
from pneumatic_rig.nodes.valve_driver import ValveDriver
from rcl_interfaces.msg import Log
from rclpy.parameter import Parameter
from std_msgs.msg import Float64
from std_srvs.srv import Trigger

LASHIP = Path(__file__).resolve().parents[1] / 'config' / 'laship.yaml'
MS = 1_000_000
OK, WARN, ERROR = b'\x00', b'\x01', b'\x02'


class Probe:
    """One node of ours in sim time, and what a user hears of it."""

    def __init__(self, ros: Any, node_class: type, **parameters: Any) -> None:
        self.h = ros(
            args=['--ros-args', '--params-file', str(LASHIP), '-p', 'diagnostics_period_s:=0.01']
        )
        overrides = [
            Parameter(k, value=v) for k, v in {'use_sim_time': True, **parameters}.items()
        ]
        self.node = self.h.add(node_class(context=self.h.context, parameter_overrides=overrides))
        self.statuses: list[Any] = []
        self.h.probe.create_subscription(
            DiagnosticArray, '/diagnostics', lambda m: self.statuses.extend(m.status), 100
        )
        self.reset = self.h.probe.create_client(
            Trigger, f'{self.node.get_fully_qualified_name()}/reset'
        )
        assert self.h.spin_until(self.reset.service_is_ready)
        self.t_ns = 0
        self.h.publish_clock(0)

    def run_to(self, t_s: float) -> None:
        while self.t_ns < round(t_s * 1e9):
            self.t_ns += MS
            self.h.publish_clock(self.t_ns)
        self.h.spin_for(0.05)

    def latest(self, task: str) -> Any:
        """The status of the last diagnostics period (published after the last step)."""
        count = len(self.statuses)
        self.run_to(self.t_ns * 1e-9 + 0.011)  # one more status period
        assert len(self.statuses) > count
        return [s for s in self.statuses if s.name.endswith(task)][-1]

    def since(self, count: int, task: str) -> list[Any]:
        """The statuses of ``task`` published after the first ``count`` statuses."""
        return [s for s in self.statuses[count:] if s.name.endswith(task)]

    def call_reset(self) -> Any:
        return self.h.call(self.reset, Trigger.Request())


@pytest.fixture
def driver(ros: Any) -> Probe:
    return Probe(ros, ValveDriver)


@pytest.fixture
def controller(ros: Any) -> Probe:
    return Probe(ros, Controller)


def test_a_valve_driver_waiting_for_its_first_command_is_no_fault(driver: Probe) -> None:
    """A driver up before its controller (every rig brought up by hand or in processes): its
    watchdog's time-out before any command warns of nothing and counts no fail-safe; the first
    command arms the valves."""
    logs = driver.h.capture_rosout()
    driver.run_to(0.7)  # past command_timeout_s (0.5 s), no command
    status = driver.latest('valves')
    assert (status.level, status.message) == (
        OK,
        'waiting for duty commands (valves de-energised)',
    )
    # what it has no publisher of, as it sees it (what pneumatic-rig run waits on)
    values = {kv.key: kv.value for kv in status.values}
    assert values['inputs_without_publisher'] == '/valve_a/duty_cycle, /valve_b/duty_cycle'
    assert driver.node.failsafe_count == 0
    assert driver.h.spin_until(lambda: any('since the start' in log.msg for log in logs))
    assert [log.msg for log in logs if log.level >= Log.WARN] == []
    duty = {
        v: driver.h.probe.create_publisher(Float64, f'valve_{v}/duty_cycle', rig_qos())
        for v in 'ab'
    }
    assert driver.h.spin_until(lambda: all(p.get_subscription_count() for p in duty.values()))
    for pub in duty.values():
        pub.publish(Float64(data=0.5))
    assert driver.h.spin_until(lambda: not driver.node.failsafe_active)
    status = driver.latest('valves')
    assert status.message == 'driving valves'
    assert {kv.key: kv.value for kv in status.values}['inputs_without_publisher'] == 'none'
    assert driver.h.spin_until(lambda: any('valves armed' in log.msg for log in logs))


def test_the_latched_start_a_node_waits_for_is_no_missing_input(ros: Any) -> None:
    """A reference with ``wait_for_start`` before anyone sends the start (by hand: ``ros2 topic
    pub --once``, gone after it): its start has no publisher, yet it is not listed, or a user
    who waits for ``none`` before sending the start would wait forever."""
    profile = {'kind': 'step', 'initial_value': 0.07, 'final_value': 0.08, 'step_time_s': 1.0}
    overrides = [Parameter(f'reference.{k}', value=v) for k, v in profile.items()]
    h = ros()
    waiting = Parameter('wait_for_start', value=True)
    node = h.add(Reference(context=h.context, parameter_overrides=[*overrides, waiting]))
    start = [s for s in node.subscriptions if s.topic_name == '/start']
    assert len(start) == 1 and start[0].get_publisher_count() == 0
    values = {kv.key: kv.value for kv in node.diagnostics.message().status[0].values}
    assert values['inputs_without_publisher'] == 'none'


def test_valve_driver_status_ok_warn_on_a_rejected_command_error_on_fail_safe(
    driver: Probe,
) -> None:
    duty = {
        v: driver.h.probe.create_publisher(Float64, f'valve_{v}/duty_cycle', rig_qos())
        for v in 'ab'
    }
    assert driver.h.spin_until(lambda: all(p.get_subscription_count() for p in duty.values()))
    status = driver.latest('valves')
    assert (status.level, status.message) == (
        OK,
        'waiting for duty commands (valves de-energised)',
    )
    assert status.name == 'valve_driver: valves'
    for pub in duty.values():
        pub.publish(Float64(data=0.5))
    driver.run_to(0.05)
    status = driver.latest('valves')
    assert (status.level, status.message) == (OK, 'driving valves')
    values = {kv.key: kv.value for kv in status.values}
    assert values['pwm_period_s'] == '0.033' and values['duty_a'] == '0.5'
    before = len(driver.statuses)
    duty['a'].publish(Float64(data=1.5))  # outside [0, 1]: rejected
    driver.run_to(0.08)
    warned = [s for s in driver.since(before, 'valves') if s.level == WARN]
    assert [s.message for s in warned] == ['1 duty commands rejected (outside [0, 1])']
    assert driver.latest('valves').level == OK  # the warning was of that period only
    # no command for command_timeout_s (0.5 s): fail-safe, both valves off: ERROR
    driver.run_to(0.7)
    status = driver.latest('valves')
    assert status.level == ERROR and status.message.startswith('fail-safe')
    assert driver.node.failsafe_active
    response = driver.call_reset()
    assert response.success and driver.node.resets >= 1
    assert driver.latest('valves').level == OK


def test_controller_status_warns_on_a_rejected_setpoint_and_reset_restarts_it(
    controller: Probe,
) -> None:
    status = controller.latest('control')
    assert (status.level, status.message) == (OK, 'waiting for a setpoint')
    assert status.name == 'controller: control'
    values = {kv.key: kv.value for kv in status.values}
    assert values['mode'] == 'position' and values['pid_p'] == '1000'
    setpoint = controller.h.probe.create_publisher(Float64, 'setpoint', rig_qos())
    assert controller.h.spin_until(lambda: setpoint.get_subscription_count() > 0)
    before = len(controller.statuses)
    setpoint.publish(Float64(data=1.0))  # 1 m on a 0.16 m stroke: rejected
    controller.run_to(0.05)
    warned = [s for s in controller.since(before, 'control') if s.level == WARN]
    assert [s.message for s in warned] == ['1 inputs rejected']
    _waits_for_readings(controller, setpoint)
    response = controller.call_reset()
    assert response.success and controller.node.resets >= 1


def _no_readings_status(controller: Probe, setpoint: Any) -> Any:
    """The status after a valid setpoint and no reading (the sensors in another namespace)."""
    setpoint.publish(Float64(data=0.08))
    assert controller.h.spin_until(lambda: controller.node._sp == 0.08)
    controller.run_to(controller.t_ns * 1e-9 + 0.05)
    return controller.latest('control')


def _waits_for_readings(controller: Probe, setpoint: Any) -> None:
    status = _no_readings_status(controller, setpoint)  # sensor-triggered: it waits, says so
    assert (status.level, status.message) == (OK, 'waiting for readings (/encoder/position)')


def test_a_timer_triggered_controller_without_readings_warns_it_samples_none(ros: Any) -> None:
    """It samples on its timer with no reading at all: a warning, not 'position control'."""
    controller = Probe(ros, Controller, trigger='timer')
    setpoint = controller.h.probe.create_publisher(Float64, 'setpoint', rig_qos())
    assert controller.h.spin_until(lambda: setpoint.get_subscription_count() > 0)
    status = _no_readings_status(controller, setpoint)
    assert status.level == WARN, status.message
    assert status.message.startswith('sampling with no reading on /encoder/position'), status
    assert controller.node.sample_count > 0
