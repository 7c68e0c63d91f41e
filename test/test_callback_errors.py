"""A bug in a node callback fails the run that exercises it; a production node logs it, lives on.

The fault is injected into the controller's core (``RigController.update`` raises), so the
node's own callback code is the one under test: under lockstep the run fails with the
traceback; started as a process (``ros2 run``'s way) without ``PNEUMATIC_RIG_STRICT_CALLBACKS``
the node stays alive, logs the traceback once and counts every error; with it (as the test
suite and the harness start nodes) the process ends with exit status 1 and the traceback.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest
from pneumatic_rig.configuration.params_file import node_parameters, write_params_file
from pneumatic_rig.configuration.scenario import load_scenario
from pneumatic_rig.nodes.callback_guard import STRICT_ENV, CallbackError, CallbackErrors
from pneumatic_rig.nodes.controller import Controller
from pneumatic_rig.nodes.qos import rig_qos
from pneumatic_rig.runtime.environment import loopback_environment
from pneumatic_rig.runtime.lockstep import Lockstep, LockstepRunError
from pneumatic_rig.testing.harness import run_rig
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64


class InjectedFault(Exception):
    """The error the faulty core raises."""


def _faulty_update(*args: Any) -> Any:
    raise InjectedFault('injected fault in the control law')


def _faulty_controller(**kwargs: Any) -> Controller:
    node = Controller(**kwargs)
    node.core.update = _faulty_update  # the node calls it in every position-mode sample
    return node


def test_a_callback_error_fails_the_lockstep_run_with_its_traceback(ros_domain_id: int) -> None:
    nodes = node_parameters(load_scenario('laship_step_10mm'))
    with Lockstep(
        [('', nodes)], domain_id=ros_domain_id, node_factories={'controller': _faulty_controller}
    ) as lockstep:
        with pytest.raises(LockstepRunError) as failure:
            lockstep.run(0.5)
    message = str(failure.value)
    assert 'InjectedFault: injected fault in the control law' in message
    assert '_faulty_update' in message  # the traceback, down to the raising frame
    assert isinstance(failure.value.__cause__, CallbackError)
    assert failure.value.sim_time_s < 0.5


def test_a_users_node_that_raises_fails_the_lockstep_run(ros_domain_id: int) -> None:
    class Broken(Node):  # a user's controller node: no guard of ours
        def __init__(self, **kwargs: Any) -> None:
            super().__init__('controller', **kwargs)
            self.create_timer(0.01, self._tick)

        def _tick(self) -> None:
            raise InjectedFault('a bug in the user controller')

    nodes = node_parameters(load_scenario('laship_step_10mm'))
    with Lockstep(
        [('', nodes)], domain_id=ros_domain_id, node_factories={'controller': Broken}
    ) as ls:
        with pytest.raises(LockstepRunError, match='a bug in the user controller'):
            ls.run(0.2)


def test_a_harness_run_with_a_raising_user_controller_reports_its_traceback(
    tmp_path: Path, ros_domain_id: int
) -> None:
    class Raising(Node):
        def __init__(self, **kwargs: Any) -> None:
            super().__init__('my_controller', **kwargs)
            self.create_subscription(JointState, 'encoder/position', self._on_encoder, rig_qos())

        def _on_encoder(self, msg: JointState) -> None:
            raise InjectedFault(f'cannot handle {msg.position[0]:.3f} m')

    with pytest.raises(LockstepRunError) as failure:
        run_rig(controller=Raising, duration_s=0.2, out_dir=tmp_path, domain_id=ros_domain_id)
    assert 'InjectedFault: cannot handle 0.070 m' in str(failure.value)
    assert 'in _on_encoder' in str(failure.value)  # the user's frame


class _Logger:
    def __init__(self) -> None:
        self.lines: list[str] = []

    def error(self, text: str) -> None:
        self.lines.append(text)


def test_the_guard_logs_each_site_once_counts_every_error_and_raises_only_when_strict() -> None:
    logger = _Logger()
    errors = CallbackErrors('/n', logger, strict=False)
    for _ in range(3):
        errors.report('encoder/position', ValueError('bad'))
    errors.report('setpoint', KeyError('k'))
    assert errors.count == 4 and errors.per_site == {'encoder/position': 3, 'setpoint': 1}
    assert len(logger.lines) == 2 and 'ValueError: bad' in logger.lines[0]
    assert errors.summary() == '4 callback errors: encoder/position x3, setpoint x1'
    strict = CallbackErrors('/n', logger, strict=True)
    with pytest.raises(CallbackError, match='/n: setpoint: ValueError: bad'):
        strict.report('setpoint', ValueError('bad'))
    assert strict.count == 1


_SCRIPT = """
import sys
from pneumatic_rig.nodes import controller

def faulty_update(self, *args):
    raise ZeroDivisionError('injected fault in the control law')

controller.RigController.update = faulty_update
sys.exit(controller.main())
"""


def _start_faulty_controller(tmp_path: Path, domain_id: int, *, strict: bool) -> Any:
    script = tmp_path / 'faulty_controller.py'
    script.write_text(_SCRIPT, encoding='utf-8')
    nodes = node_parameters(load_scenario('laship_step_10mm'))
    params = write_params_file(tmp_path / 'params.yaml', {'controller': nodes['controller']})
    env = loopback_environment()
    env['ROS_DOMAIN_ID'] = str(domain_id)
    env.pop(STRICT_ENV, None)
    if strict:
        env[STRICT_ENV] = '1'
    with (tmp_path / 'controller.log').open('wb') as log:
        proc = subprocess.Popen(
            [sys.executable, str(script), '--ros-args', '--params-file', str(params)],
            stdout=log,
            stderr=subprocess.STDOUT,
            env=env,
            stdin=subprocess.DEVNULL,
        )
    return proc, tmp_path / 'controller.log'


def _feed(h: Any, proc: Any, samples: int) -> int:
    """A setpoint, then ``samples`` encoder readings 1 ms apart, once the controller listens."""
    setpoint = h.probe.create_publisher(Float64, 'setpoint', rig_qos())
    encoder = h.probe.create_publisher(JointState, 'encoder/position', rig_qos(100))
    assert h.spin_until(
        lambda: setpoint.get_subscription_count() and encoder.get_subscription_count(), 60.0
    ), 'the controller process did not subscribe'
    setpoint.publish(Float64(data=0.08))
    h.spin_for(0.2)
    sent = 0
    t0 = time.time_ns()
    for k in range(samples):
        if proc.poll() is not None:
            break
        msg = JointState(name=['piston'], position=[0.07])
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(t0 + k * 1_000_000, 1_000_000_000)
        encoder.publish(msg)
        sent += 1
        h.spin_for(0.002)
    return sent


@pytest.mark.realtime
def test_a_production_node_process_logs_the_error_once_and_stays_alive(
    tmp_path: Path,
    ros: Any,
    ros_domain_id: int,
) -> None:
    h = ros()
    proc, log = _start_faulty_controller(tmp_path, ros_domain_id, strict=False)
    try:
        assert _feed(h, proc, 300) == 300
        h.spin_for(0.5)
        assert proc.poll() is None, log.read_text()  # alive
    finally:
        proc.send_signal(signal.SIGINT)
        code = proc.wait(timeout=30)
    text = log.read_text()
    assert code == 0, text
    assert text.count('Traceback') == 1, text  # once per call site
    assert 'ZeroDivisionError: injected fault in the control law' in text
    summary = [line for line in text.splitlines() if 'callback errors: control sample x' in line]
    assert summary, text
    assert int(summary[0].rsplit('x', 1)[1]) > 1  # every error counted


@pytest.mark.realtime
def test_a_strict_node_process_stops_with_the_traceback_and_exit_status_1(
    tmp_path: Path,
    ros: Any,
    ros_domain_id: int,
) -> None:
    h = ros()
    proc, log = _start_faulty_controller(tmp_path, ros_domain_id, strict=True)
    try:
        _feed(h, proc, 300)
        code = proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            os.kill(proc.pid, signal.SIGKILL)
            proc.wait()
    text = log.read_text()
    assert code == 1, text
    assert 'ZeroDivisionError: injected fault in the control law' in text and 'Traceback' in text
