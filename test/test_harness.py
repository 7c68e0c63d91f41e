"""The pytest harness: a user's node class and an executable against the rig, readable failures,
parallel tests without crosstalk (an inner pytest -n 2 session that loads the plugin by its entry
point).

The wall-clock test (an executable controller) asserts only that the loop closed; start-up and
scheduling shift the transient and the message rate (bench/bench_realtime_latency.py reports
those).
"""

from __future__ import annotations

import importlib.util
import os
import re
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from pneumatic_rig.testing.harness import RigAssertionError
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / 'examples' / 'test_my_controller.py'


def _example_module():  # noqa: ANN202
    spec = importlib.util.spec_from_file_location('my_controller_example', EXAMPLE)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_a_wrong_sign_controller_fails_the_assertions_readably(rig_run) -> None:  # noqa: ANN001
    example = _example_module()
    run = rig_run(
        'laship_step_10mm',
        controller=example.MyPositionController,
        duration_s=1.5,
        controller_parameters={'kp': -1000.0, 'ki': -70.0, 'kd': -1.0},  # the sign flipped
        reference={'step_time_s': 0.3, 'final_value': 0.075},
    )
    assert run.controller.endswith('MyPositionController') and run.execution == 'lockstep'
    assert repr(run).startswith("RigRun('laship_step_10mm', controller=") and '\n' not in repr(run)
    assert run.time.shape == run.position.shape == run.pressure_a.shape == run.gate_b.shape
    assert run.gate_b.dtype == bool and np.isfinite(run.control_effort[-1])
    with pytest.raises(RigAssertionError) as failure:
        run.assert_settles(within_s=1.0, tolerance=5e-4)
    text = str(failure.value)
    assert text.startswith('settles within 1 s to within 0.5 mm: FAILED')
    assert re.search(
        r'setpoint 75 mm from 0\.300 s: \|error\| \d+\.\d+ mm at \d\.\d+ s; '
        r'never entered the band',
        text,
    ), text
    assert f'bag:   {run.bag}' in text and 'plots:' in text
    assert (run.bag / 'metadata.yaml').is_file() and (run.out_dir / 'position.png').is_file()
    with pytest.raises(ValueError, match="steps='frist': expected 'all' or 'first'"):
        run.assert_settles(within_s=1.0, tolerance=5e-4, steps='frist')  # not taken for 'all'
    with pytest.raises(
        RigAssertionError, match=r'tracking error below 2 mm after 0\.5 s: FAILED: \|error\| '
    ):
        run.assert_tracking_error_below(2e-3, after_s=0.5)
    # a bound no chamber keeps: each chamber's extreme, named as its min (or max)
    low_a, low_b = float(np.min(run.run.pressure_a.y)), float(np.min(run.run.pressure_b.y))
    with pytest.raises(RigAssertionError) as failure:
        run.assert_pressures_within(min_pa=max(low_a, low_b) + 1.0)
    first = str(failure.value).splitlines()[0]
    assert f'chamber a min {low_a / 1e5:.3f} bar at ' in first
    assert f'chamber b min {low_b / 1e5:.3f} bar at ' in first


class SilentController(Node):
    """A controller whose author got the topic names wrong: it publishes nothing the rig hears."""

    def __init__(self, **kwargs) -> None:  # noqa: ANN003
        super().__init__('controller', **kwargs)
        self.create_publisher(Float64, 'valve_a/duty', 10)


def test_a_controller_that_never_commands_fails_the_run_and_keeps_its_bag(rig_run) -> None:  # noqa: ANN001
    with pytest.raises(RigAssertionError) as failure:
        rig_run('laship_step_10mm', controller=SilentController, duration_s=0.6)
    text = str(failure.value)
    assert text.startswith('the controller commanded the valves: no message on valve_a/duty_cycle')
    assert 'expect_commands=False' in text
    run = failure.value.run
    assert run is not None and (run.bag / 'metadata.yaml').is_file()
    assert (run.out_dir / 'position.png').is_file()  # plots drawn for the failure
    # a test of a silent controller (the driver's fail-safe) says so
    quiet = rig_run(
        'laship_step_10mm', controller=SilentController, duration_s=0.6, expect_commands=False
    )
    assert len(quiet.run.duty_a) == 0 and len(quiet.run.gate_a) > 0


def test_an_open_loop_run_refuses_the_tracking_checks(rig_run) -> None:  # noqa: ANN001
    """Open loop the setpoint is the command u: no tracking error to check (not u - x)."""
    run = rig_run('ipa_open_loop_multisine', duration_s=0.5)
    assert run.mode == 'open_loop' and len(run.run.duty_a) > 0
    for check in (
        lambda: run.assert_settles(within_s=0.1, tolerance=1.0),
        lambda: run.assert_tracking_error_below(1.0, after_s=0.1),
        lambda: run.assert_overshoot_below(100.0),
        lambda: run.assert_steady_state_error_below(1.0),
    ):
        with pytest.raises(RigAssertionError, match='NOT CHECKED: an open-loop run'):
            check()
    run.assert_pressures_within(min_pa=0.5e5, max_pa=7.5e5)  # the rest still applies


class QuietController(Node):
    """Publishers on the rig's duty topics, never a command: the fail-safe's test subject."""

    def __init__(self, **kwargs) -> None:  # noqa: ANN003
        super().__init__('controller', **kwargs)
        self.create_publisher(Float64, 'valve_a/duty_cycle', 10)
        self.create_publisher(Float64, 'valve_b/duty_cycle', 10)
        self.create_subscription(Float64, 'setpoint', lambda msg: None, 10)
        self.create_subscription(JointState, 'encoder/position', lambda msg: None, 10)


@pytest.mark.realtime
def test_a_silent_controller_runs_to_its_end_in_processes_when_expected(rig_run) -> None:  # noqa: ANN001
    run = rig_run(
        'laship_step_10mm',
        controller=QuietController,
        execution='processes',
        duration_s=2.5,  # past the 2 s within which a run waits for a command
        expect_commands=False,
        startup_timeout_s=60.0,  # generous for a loaded 2-core machine: not a figure
    )
    assert len(run.run.duty_a) == 0 and run.time.size > 0


USER_EXECUTABLE = """
import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64


class MyController(Node):
    def __init__(self):
        super().__init__('my_controller')  # not named controller
        self.kp = self.declare_parameter('kp', 800.0).value
        self.get_logger().info(f'kp={self.kp}')
        self.a = self.create_publisher(Float64, 'valve_a/duty_cycle', 10)
        self.b = self.create_publisher(Float64, 'valve_b/duty_cycle', 10)
        self.create_subscription(JointState, 'encoder/position', self.on_position, 10)
        self.create_subscription(Float64, 'setpoint', lambda msg: None, 10)

    def on_position(self, msg):
        self.a.publish(Float64(data=0.5))
        self.b.publish(Float64(data=0.5))


rclpy.init()
try:
    rclpy.spin(MyController())
except (KeyboardInterrupt, ExternalShutdownException):
    pass
"""


@pytest.mark.realtime
def test_an_executable_controller_of_its_own_name_is_given_the_parameters(
    rig_run,  # noqa: ANN001
    tmp_path: Path,
) -> None:
    script = tmp_path / 'my_controller.py'
    script.write_text(USER_EXECUTABLE, encoding='utf-8')
    run = rig_run(
        'laship_step_10mm',
        controller=[sys.executable, str(script)],
        controller_parameters={'kp': 1234.0},
        duration_s=1.0,
        startup_timeout_s=60.0,  # generous for a loaded 2-core machine: not a figure
    )
    log = (run.out_dir / 'logs' / 'controller.log').read_text()
    assert 'kp=1234.0' in log, log
    assert len(run.run.duty_a) > 0


def test_the_plugin_works_in_a_session_that_turns_warnings_into_errors(tmp_path: Path) -> None:
    """A user project with ``-W error``: rclpy's own import of the deprecated sre_parse (through
    lark) must not fail the first node the harness builds."""
    (tmp_path / 'test_my_controller.py').write_text(
        EXAMPLE.read_text(encoding='utf-8'), encoding='utf-8'
    )
    env = {k: v for k, v in os.environ.items() if not k.startswith('PYTEST_')}
    inner = subprocess.run(
        [sys.executable, '-m', 'pytest', '-q', '-p', 'no:cacheprovider', '-W', 'error'],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert inner.returncode == 0, inner.stdout[-3000:] + inner.stderr[-2000:]


@pytest.mark.slow
@pytest.mark.realtime
def test_an_executable_controller_runs_with_the_nodes_as_processes(rig_run) -> None:  # noqa: ANN001
    """Our controller's console script standing for a user's executable; wall clock."""
    run = rig_run(
        'laship_step_10mm',
        controller=[sys.executable, '-m', 'pneumatic_rig.nodes.controller'],
        controller_parameters={'pid.p': 1000.0},
        duration_s=4.0,
        namespace='/exe',
        reference={'step_time_s': 0.5, 'final_value': 0.075},
        startup_timeout_s=60.0,  # generous for a loaded 2-core machine: not a figure
    )
    assert run.execution == 'processes'
    assert run.time.size > 0  # the rate is bench_realtime_latency's figure, not this test's
    # wall clock: start-up and scheduling shift the transient and where the piston sticks
    # (0.31-0.39 mm measured on a loaded machine, 0.01 mm in lockstep), so check that the loop
    # closed on the 5 mm step: within a fifth of it
    run.assert_steady_state_error_below(1e-3)
    assert abs(run.position[-1] - 0.075) < 1e-3
    run.assert_pressures_within(min_pa=1.0e5, max_pa=7.1e5)
    assert (run.out_dir / 'logs' / 'controller.log').is_file()


PARALLEL_TEST = """
import json, os, time
from pathlib import Path
import numpy as np

BARRIER = Path(os.environ['RIG_BARRIER'])
RUNNING = BARRIER.parent / 'running'
FINAL = {final}


def wait_for_the_other(directory, what):
    (directory / str(FINAL)).touch()
    deadline = time.monotonic() + 120
    while len(list(directory.iterdir())) < 2:
        assert time.monotonic() < deadline, what
        time.sleep(0.01)


def controller(**kwargs):
    # our controller, built only once the other test's run is being built too: whatever the
    # scheduling, each run starts before the other ends
    wait_for_the_other(RUNNING, "the other test's run never started")
    from pneumatic_rig.nodes.controller import Controller
    return Controller(**kwargs)


def test_parallel(rig_run, rig_domain_id):
    wait_for_the_other(BARRIER, 'the other test never started')  # one on each xdist worker
    start = time.time()
    run = rig_run('laship_step_10mm', controller=controller, duration_s=2.0,
                  namespace='/parallel', reference={{'step_time_s': 0.2, 'final_value': FINAL}})
    end = time.time()
    from rosbags.rosbag2 import Reader
    with Reader(run.bag) as reader:
        counts = {{c.topic: c.msgcount for c in reader.connections}}
    # exactly one rig's messages: 1 kHz sensors, its own setpoints only
    assert counts['/parallel/encoder/position'] == 2000
    assert set(np.unique(run.run.setpoint.y)) == {{0.07, FINAL}}
    assert abs(run.position[-1] - FINAL) < 1e-3
    (BARRIER.parent / f'{{FINAL}}.json').write_text(json.dumps(
        {{'domain': rig_domain_id, 'start': start, 'end': end, 'pid': os.getpid()}}))
"""

FAILING_TEST = """
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64


def test_a_plain_assert_failure_keeps_bag_and_plots(rig_run):
    run = rig_run('laship_step_10mm', duration_s=0.5, name='failing')
    assert run.metrics['valve_a_switches'] == -1, 'deliberately failing'


class CrashingController(Node):
    def __init__(self, **kwargs):
        super().__init__('controller', **kwargs)
        self.a = self.create_publisher(Float64, 'valve_a/duty_cycle', 10)
        self.b = self.create_publisher(Float64, 'valve_b/duty_cycle', 10)
        self.create_subscription(JointState, 'encoder/position', self.on_position, 10)
        self.readings = 0

    def on_position(self, msg):
        self.readings += 1
        if self.readings > 200:
            raise RuntimeError('boom from my callback')
        self.a.publish(Float64(data=0.6))
        self.b.publish(Float64(data=0.4))


def test_a_controller_that_raises_keeps_what_its_run_recorded(rig_run):
    rig_run('laship_step_10mm', controller=CrashingController, duration_s=0.5, name='crashing')
"""


@pytest.mark.realtime
def test_parallel_harness_tests_do_not_hear_each_other_and_failures_keep_artifacts(
    tmp_path: Path,
) -> None:
    (tmp_path / 'barrier').mkdir()
    (tmp_path / 'running').mkdir()
    (tmp_path / 'test_parallel_a.py').write_text(
        PARALLEL_TEST.format(final=0.075), encoding='utf-8'
    )
    (tmp_path / 'test_parallel_b.py').write_text(
        PARALLEL_TEST.format(final=0.065), encoding='utf-8'
    )
    (tmp_path / 'test_failing.py').write_text(FAILING_TEST, encoding='utf-8')
    (tmp_path / 'test_my_controller.py').write_text(
        EXAMPLE.read_text(encoding='utf-8'), encoding='utf-8'
    )
    env = dict(os.environ, RIG_BARRIER=str(tmp_path / 'barrier'))
    env.pop('PYTEST_XDIST_WORKER', None)
    env.pop('PYTEST_XDIST_TESTRUNUID', None)
    env.pop('PYTEST_ADDOPTS', None)
    artifacts = tmp_path / 'artifacts'
    inner = subprocess.run(
        [
            sys.executable,
            '-m',
            'pytest',
            '-n',
            '2',
            '--dist',
            'loadfile',
            '-p',
            'no:cacheprovider',
            '-q',
            '-W',
            'ignore::DeprecationWarning',
            f'--rig-artifacts={artifacts}',
            'test_parallel_a.py',
            'test_parallel_b.py',
            'test_failing.py',
            'test_my_controller.py',
        ],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    out = inner.stdout + inner.stderr
    assert re.search(r'2 failed, 4 passed', out), out
    import json

    a, b = (json.loads((tmp_path / f'{f}.json').read_text()) for f in ('0.075', '0.065'))
    assert a['pid'] != b['pid'] and a['domain'] != b['domain']  # two workers, two ROS domains
    # the runs overlapped in time (by construction: each controller waits for the other run)
    assert a['start'] < b['end'] and b['start'] < a['end']
    # the plain assert's failure report names where the bag and plots are; they were copied there
    assert 'rig runs of this test (bag and plots kept)' in out and 'deliberately failing' in out
    kept = (
        artifacts / 'test_failing.py_test_a_plain_assert_failure_keeps_bag_and_plots' / 'failing'
    )
    assert (kept / 'run' / 'metadata.yaml').is_file() and (kept / 'overview.png').is_file(), out
    # a run that raised (the controller's callback): its bag up to there, plotted, kept too
    assert 'boom from my callback' in out and 'its bag up to the failure' in out, out
    crashed = (
        artifacts
        / 'test_failing.py_test_a_controller_that_raises_keeps_what_its_run_recorded'
        / 'crashing'
    )
    assert (crashed / 'run' / 'metadata.yaml').is_file(), out
    assert (crashed / 'overview.png').is_file(), out


def test_a_run_shorter_than_its_scenarios_faults_is_refused(tmp_path: Path) -> None:
    """``duration_s`` below a fault's start: the fault would never act (refused, not run)."""
    from pneumatic_rig.testing.harness import run_rig
    from pneumatic_rig_model.errors import ConfigError

    with pytest.raises(ConfigError, match=r'faults\[0\].start_s: 6 s: .* would never act'):
        run_rig('laship_step_10mm_valve_b_stuck_closed', out_dir=tmp_path, duration_s=1.0)


@pytest.mark.realtime
def test_another_rig_in_the_domain_fails_a_processes_run_not_mixed_into_it(
    rig_run: Any, ros: Any
) -> None:
    """A setpoint publisher of someone else's rig in this domain and namespace: the run says so
    (its messages were recorded as this run's, silently)."""
    from pneumatic_rig.nodes.qos import rig_qos
    from pneumatic_rig.runtime.run_errors import RigRunError

    foreign = ros().probe.create_publisher(Float64, 'setpoint', rig_qos())
    foreign.publish(Float64(data=0.09))
    with pytest.raises(RigRunError, match=r'another rig publishes in ROS domain \d+ .*setpoint'):
        rig_run(
            'laship_step_10mm',
            execution='processes',
            duration_s=1.0,
            startup_timeout_s=60.0,  # generous for a loaded 2-core machine: not a figure
        )
