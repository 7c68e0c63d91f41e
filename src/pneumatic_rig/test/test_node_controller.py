"""controller alone against a probe node.

The PID's output, sensor-triggered sampling, gains at run time, startup errors.
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
from pathlib import Path

import pytest
from pneumatic_rig.nodes.controller import Controller
from pneumatic_rig.nodes.qos import rig_qos
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64

LASHIP = Path(__file__).resolve().parents[3] / 'config' / 'laship.yaml'


@pytest.fixture
def loop(ros):  # noqa: ANN001, ANN201
    h = ros(args=['--ros-args', '--params-file', str(LASHIP)])
    node = h.add(
        Controller(context=h.context, parameter_overrides=[Parameter('use_sim_time', value=True)])
    )
    out: dict[str, list[float]] = {
        'control_effort': [],
        'valve_a/duty_cycle': [],
        'valve_b/duty_cycle': [],
    }
    for topic in out:
        h.probe.create_subscription(
            Float64, topic, lambda m, t=topic: out[t].append(m.data), rig_qos(100)
        )
    setpoint = h.probe.create_publisher(Float64, 'setpoint', rig_qos())
    encoder = h.probe.create_publisher(JointState, 'encoder/position', rig_qos())
    assert h.spin_until_matched(setpoint, encoder, node._pub_u)

    def delivered() -> bool:
        """Every output the node published has reached the probe."""
        published = node.statistics.published
        return all(
            len(out[t]) == published.get(k, 0) for t, k in zip(out, node._keys, strict=True)
        )

    def reading(t_ns: int, x: float) -> None:
        """Publish the clock and an encoder reading at ``t_ns``; return once the controller
        has handled the reading and whatever it published in answer has arrived."""
        msg = JointState(name=['piston'], position=[x])
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(t_ns, 1_000_000_000)
        handled = node.callback_count
        h.publish_clock(t_ns)
        encoder.publish(msg)
        assert h.spin_until(lambda: node.callback_count > handled and delivered())

    return h, node, out, setpoint, reading


def test_parameters_from_the_params_file(loop) -> None:  # noqa: ANN001
    _, node, *_ = loop
    assert node.get_parameter('pid.p').value == 1000.0
    assert node.get_parameter('sample_period_s').value == 0.001
    assert node.describe_parameter('sample_period_s').read_only
    assert not node.describe_parameter('pid.p').read_only


def test_sensor_triggered_pid_and_laship_duty_law(loop) -> None:  # noqa: ANN001
    h, node, out, setpoint, reading = loop
    h.publish_clock(500_000)
    setpoint.publish(Float64(data=0.0705))
    assert h.spin_until(lambda: node._sp == 0.0705)  # the controller has it
    reading(1_000_000, 0.070)  # e = 0.5 mm: u = P e = 0.5 (no integral yet, no derivative kick)
    assert out['control_effort'] == [pytest.approx(0.5)]
    assert out['valve_a/duty_cycle'] == [1.0] and out['valve_b/duty_cycle'] == [pytest.approx(0.5)]
    reading(1_400_000, 0.070)  # not a new sample period: no output
    assert len(out['control_effort']) == 1
    reading(2_000_000, 0.0702)
    assert len(out['control_effort']) == 2
    assert (
        out['control_effort'][-1] < 0.5
    )  # moved towards the setpoint; derivative on measurement damps
    reading(5_000_000, 0.0702)  # two sample instants without a reading
    assert node.missed_deadlines == 2


def test_a_controller_waiting_for_a_setpoint_misses_no_samples(loop) -> None:  # noqa: ANN001
    """Readings with gaps before any setpoint: nothing is controlled, so nothing is missed (a
    loaded machine's controller warned of samples missed while it waited); then it counts."""
    h, node, _, setpoint, reading = loop
    reading(1_000_000, 0.070)
    reading(4_000_000, 0.070)  # two sample instants without a reading, no setpoint yet
    assert node.missed_deadlines == 0
    setpoint.publish(Float64(data=0.0705))
    assert h.spin_until(lambda: node._sp == 0.0705)
    reading(5_000_000, 0.070)
    reading(8_000_000, 0.070)  # the same gap while controlling
    assert node.missed_deadlines == 2


def test_gains_change_at_run_time_validated(loop) -> None:  # noqa: ANN001
    h, node, out, setpoint, reading = loop
    assert not node.set_parameters([Parameter('pid.p', value=-5.0)])[0].successful
    result = node.set_parameters([Parameter('pid.u_min', value=2.0)])[
        0
    ]  # u_min >= u_max: the core refuses
    assert not result.successful and 'u_min' in result.reason
    assert node.core.pid.gains.p == 1000.0
    assert node.set_parameters([Parameter('pid.p', value=100.0), Parameter('pid.d', value=0.0)])[
        0
    ].successful
    h.publish_clock(500_000)
    setpoint.publish(Float64(data=0.071))
    assert h.spin_until(lambda: node._sp == 0.071)  # the controller has it
    reading(1_000_000, 0.070)
    assert out['control_effort'][-1] == pytest.approx(0.1)


def test_an_integral_gain_of_1e308_restored_to_70_leaves_the_duty_cycles_free(loop) -> None:  # noqa: ANN001
    """Issue 13: pid.i = 1e308 for a few samples, then 70: the loop is not pinned at a limit."""
    h, node, out, setpoint, reading = loop
    h.publish_clock(500_000)
    setpoint.publish(Float64(data=0.0705))
    assert h.spin_until(lambda: node._sp == 0.0705)  # the controller has it
    reading(1_000_000, 0.070)  # e = 0.5 mm: u = 0.5, not saturated, so the integral integrates
    t_ns = 1_000_000
    if node.set_parameters([Parameter('pid.i', value=1e308)])[0].successful:
        for _ in range(5):  # 5e298 per sample
            t_ns += 1_000_000
            reading(t_ns, 0.070)
        assert out['control_effort'][-1] == 1.0
    assert node.set_parameters([Parameter('pid.i', value=70.0)])[0].successful
    assert abs(node.core.pid.integral) <= 1.0
    held = {}
    for x in (0.0720, 0.0710):  # 1.5 mm, then 0.5 mm past the setpoint: each held 30 samples
        for _ in range(30):  # (the derivative filter, Tf = 10 ms, settles)
            t_ns += 1_000_000
            reading(t_ns, x)
        held[x] = (
            out['control_effort'][-1],
            out['valve_a/duty_cycle'][-1],
            out['valve_b/duty_cycle'][-1],
        )
    efforts = out['control_effort'] + out['valve_a/duty_cycle'] + out['valve_b/duty_cycle']
    assert all(math.isfinite(v) for v in efforts)
    (u_far, a_far, b_far), (u_near, a_near, b_near) = held[0.0720], held[0.0710]
    # u follows the error (P = 1000 u/m: +1 for 1 mm) inside (-1, 1); neither valve is pinned
    assert -1.0 < u_far < u_near < 1.0
    assert u_near - u_far == pytest.approx(1.0, abs=0.05)
    assert 0.0 < a_far < 1.0 or 0.0 < b_far < 1.0
    assert 0.0 < a_near < 1.0 or 0.0 < b_near < 1.0


def test_a_gain_the_core_refuses_for_this_loop_is_refused_with_its_reason(loop) -> None:  # noqa: ANN001
    """d = 1e306 with readings up to 2 x the 0.16 m stroke apart, 1 ms apart: d * D = inf."""
    _, node, *_ = loop
    result = node.set_parameters([Parameter('pid.d', value=1e306)])[0]
    assert not result.successful
    assert 'pid.d: ' in result.reason and 'non-finite' in result.reason
    assert node.core.pid.gains.d == 1.0
    assert node.get_parameter('pid.d').value == 1.0


def test_a_bad_parameter_file_value_exits_with_code_2_and_one_clear_line(
    tmp_path: Path, ros_domain_id: int
) -> None:
    bad = tmp_path / 'bad.yaml'
    bad.write_text(LASHIP.read_text().replace('p: 1000.0', 'p: 1000'))
    env = {**os.environ, 'ROS_DOMAIN_ID': str(ros_domain_id)}
    proc = subprocess.run(
        [
            sys.executable,
            '-m',
            'pneumatic_rig.nodes.controller',
            '--ros-args',
            '--params-file',
            str(bad),
        ],
        capture_output=True,
        text=True,
        timeout=60,
        env=env,
    )
    assert proc.returncode == 2
    assert 'Traceback' not in proc.stderr + proc.stdout
    fatal = [line for line in (proc.stderr + proc.stdout).splitlines() if 'FATAL' in line]
    assert len(fatal) == 1 and 'pid.p' in fatal[0] and '1000.0' in fatal[0]


def test_a_late_first_reading_does_not_leave_the_sample_grid_on_the_slot_boundaries(loop) -> None:  # noqa: ANN001
    """1 kHz readings jittering by +-0.1 ms after a first one 0.45 ms late.

    Every reading is a sample, none is dropped as 'same slot' and no deadline is counted as
    missed.
    """
    h, node, out, setpoint, reading = loop
    h.publish_clock(500_000)
    setpoint.publish(Float64(data=0.0705))
    assert h.spin_until(lambda: node._sp == 0.0705)  # the controller has it
    for t_us in (1450, 2000, 3080, 3980, 4930, 6020, 6950, 8050):
        reading(t_us * 1000, 0.070)
    assert len(out['control_effort']) == 8
    assert node.missed_deadlines == 0


def test_a_rig_file_in_datasheet_terms_gives_the_controller_its_piston_areas(ros) -> None:  # noqa: ANN001
    # config/examples/dsnu_25_200.yaml gives bore and rod, not areas (docs/YOUR_CYLINDER.md):
    # started on it with --params-file, the force estimate uses pi/4 D^2 and pi/4 (D^2 - d^2)
    example = LASHIP.parent / 'examples' / 'dsnu_25_200.yaml'
    h = ros(args=['--ros-args', '--params-file', str(example)])
    node = h.add(Controller(context=h.context))
    bore, rod = 0.025, 0.010
    assert node.core.parameters.area_a_m2 == pytest.approx(math.pi / 4 * bore**2)
    assert node.core.parameters.area_b_m2 == pytest.approx(math.pi / 4 * (bore**2 - rod**2))


def test_the_shipped_rig_file_configures_a_node_in_a_namespace(ros) -> None:  # noqa: ANN001
    # its sections are /**/<node>: -r __ns:=/rig1 moves the rig and keeps its parameters
    h = ros(args=['--ros-args', '--params-file', str(LASHIP), '-r', '__ns:=/rig1'])
    node = h.add(Controller(context=h.context))
    assert node.get_fully_qualified_name() == '/rig1/controller'
    assert node.get_parameter('pid.p').value == 1000.0
