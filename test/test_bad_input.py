"""Bad input over real DDS: every case refused or absorbed with a reason.

No callback raises, no node dies.

Each node runs in this process against a probe node (the conftest ``ros`` harness, a ROS
domain per test); warnings are read from ``/rosout``, parameters are set through the
nodes' parameter services, as ``ros2 param set`` does. Malformed parameter files and
scenarios run the real commands.
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from pneumatic_rig.nodes.controller import Controller
from pneumatic_rig.nodes.plant_simulator import PlantSimulator
from pneumatic_rig.nodes.qos import rig_qos
from pneumatic_rig.nodes.reference import Reference
from pneumatic_rig.nodes.registry import NODE_CLASSES
from pneumatic_rig.nodes.valve_driver import ValveDriver
from rcl_interfaces.msg import Log
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from sensor_msgs.msg import FluidPressure, JointState
from std_msgs.msg import Bool, Float64

ROOT = Path(__file__).resolve().parents[1]
LASHIP = ROOT / 'config' / 'laship.yaml'
MS = 1_000_000
BAD_NUMBERS = [math.nan, math.inf, -math.inf]


def _sim(**overrides: Any) -> list[Parameter]:
    return [Parameter('use_sim_time', value=True)] + [
        Parameter(k, value=v) for k, v in overrides.items()
    ]


def _warnings(logs: list[Log], text: str, level: int = Log.WARN) -> list[str]:
    return [log.msg for log in logs if log.level == level and text in log.msg]


def _errors(logs: list[Log]) -> list[str]:
    return [f'{log.name}: {log.msg}' for log in logs if log.level >= Log.ERROR]


def _stamped(msg: Any, t_ns: int) -> Any:
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(t_ns, 1_000_000_000)
    return msg


# --------------------------------------------------------------------------- duty cycles


@pytest.fixture
def driver(ros):  # noqa: ANN001, ANN201
    h = ros(args=['--ros-args', '--params-file', str(LASHIP)])
    logs = h.capture_rosout()
    node = h.add(
        ValveDriver(context=h.context, parameter_overrides=_sim(**{'pwm.period_s': 0.01}))
    )
    gates: dict[str, list[bool]] = {'a': [], 'b': []}
    for v in 'ab':
        h.probe.create_subscription(
            Bool, f'valve_{v}/gate', lambda m, v=v: gates[v].append(m.data), rig_qos(100)
        )
    duty = {
        v: h.probe.create_publisher(Float64, f'valve_{v}/duty_cycle', rig_qos(100)) for v in 'ab'
    }
    assert h.spin_until_matched(*duty.values(), node._pub['a'])
    h.publish_clock(1 * MS)
    return h, node, logs, duty, gates


@pytest.mark.parametrize('value', BAD_NUMBERS + [-0.1, 1.5])
@pytest.mark.parametrize('valve', ['a', 'b'])
def test_bad_duty_cycles_are_rejected_with_one_throttled_warning_and_the_last_valid_one_kept(
    driver: tuple[Any, ...], valve: str, value: float
) -> None:
    h, node, logs, duty, _ = driver
    duty[valve].publish(Float64(data=0.3))
    assert h.spin_until(lambda: node.pwm[valve].duty_cycle == 0.3)
    for _ in range(8):  # a burst within the subscription's depth (10): every one arrives
        duty[valve].publish(Float64(data=value))
    assert h.spin_until(lambda: node.rejected[valve] == 8)
    assert h.spin_until(lambda: len(_warnings(logs, f'valve_{valve}/duty_cycle')) >= 1, 30.0)
    h.spin_for(0.1)  # a wait for absence: no second (unthrottled) warning on the way
    warnings = _warnings(logs, f'valve_{valve}/duty_cycle')
    assert len(warnings) == 1 and 'rejected' in warnings[0] and 'keeping 0.3' in warnings[0], (
        warnings
    )
    assert node.pwm[valve].duty_cycle == 0.3
    duty[valve].publish(Float64(data=0.6))  # still listening
    assert h.spin_until(lambda: node.pwm[valve].duty_cycle == 0.6)
    assert _errors(logs) == []


def test_rejected_commands_do_not_hold_off_the_fail_safe(ros) -> None:  # noqa: ANN001
    """A controller that sends only garbage is a dead one.

    The valves are de-energised after the timeout.
    """
    h = ros(args=['--ros-args', '--params-file', str(LASHIP)])
    node = h.add(
        ValveDriver(
            context=h.context, parameter_overrides=[Parameter('command_timeout_s', value=0.2)]
        )
    )
    duty = h.probe.create_publisher(Float64, 'valve_a/duty_cycle', rig_qos())
    assert h.spin_until(lambda: duty.get_subscription_count() >= 1)
    duty.publish(Float64(data=1.0))
    assert h.spin_until(lambda: node.commands_received == 1)  # the last valid command
    for _ in range(30):  # garbage over >= 0.6 s, three timeouts
        duty.publish(Float64(data=math.nan))
        h.spin_for(0.02)  # the command rate (nothing is asserted on this wait)
    # every rejected command handled: by then the fail-safe came, 0.4 s or more before the last
    assert h.spin_until(lambda: node.rejected['a'] == 30)
    assert node.failsafe_active and node.rejected['a'] == 30


# -------------------------------------------------------------------------- setpoints and readings


@pytest.fixture
def controller(ros):  # noqa: ANN001, ANN201
    def make(**overrides: Any):  # noqa: ANN202
        h = ros(args=['--ros-args', '--params-file', str(LASHIP)])
        logs = h.capture_rosout()
        node = h.add(Controller(context=h.context, parameter_overrides=_sim(**overrides)))
        out: list[float] = []
        h.probe.create_subscription(
            Float64, 'control_effort', lambda m: out.append(m.data), rig_qos(100)
        )
        setpoint = h.probe.create_publisher(Float64, 'setpoint', rig_qos(100))
        encoder = h.probe.create_publisher(JointState, 'encoder/position', rig_qos(100))
        pa = h.probe.create_publisher(FluidPressure, 'chamber_a/pressure', rig_qos(100))
        pb = h.probe.create_publisher(FluidPressure, 'chamber_b/pressure', rig_qos(100))
        assert h.spin_until(
            lambda: (
                setpoint.get_subscription_count() >= 1
                and node._pub_u.get_subscription_count() >= 1
                and (encoder.get_subscription_count() >= 1 or pa.get_subscription_count() >= 1)
            )
        )
        h.publish_clock(500_000)

        def reading(t_ns: int, x: float, *, clock: bool = True, wait: bool = True) -> None:
            """An encoder reading at ``t_ns`` (and ``/clock`` = ``t_ns`` first); ``wait``:
            return once the controller handled it and the effort it published has arrived."""
            handled = node.callback_count
            if clock:
                h.publish_clock(t_ns)
            encoder.publish(_stamped(JointState(name=['piston'], position=[x]), t_ns))
            if wait:
                published = node.statistics.published
                assert h.spin_until(
                    lambda: (
                        node.callback_count > handled
                        and len(out) == published[node._pub_u.topic_name]
                    )
                )

        return h, node, logs, out, setpoint, reading, (pa, pb)

    return make


@pytest.mark.parametrize('value', BAD_NUMBERS + [-0.01, 0.2])  # LASHIP stroke: [0, 0.16] m
def test_bad_position_setpoints_are_rejected_and_the_last_valid_one_kept(
    controller: Callable[..., tuple[Any, ...]], value: float
) -> None:
    h, node, logs, out, setpoint, reading, _ = controller()
    setpoint.publish(Float64(data=0.0705))
    assert h.spin_until(lambda: node._sp == 0.0705)  # the controller has it
    for _ in range(10):
        setpoint.publish(Float64(data=value))
    assert h.spin_until(lambda: node.rejected['setpoint'] == 10)
    reading(1 * MS, 0.070)
    assert out == [pytest.approx(0.5)]  # P = 1000 u/m on the kept 0.0705 m
    assert h.spin_until(lambda: len(_warnings(logs, 'setpoint:')) >= 1, 30.0)
    warnings = _warnings(logs, 'setpoint:')
    assert (
        len(warnings) == 1 and '[0, 0.16] m' in warnings[0] and 'keeping 0.0705' in warnings[0]
    ), warnings
    assert _errors(logs) == []


def test_force_setpoints_beyond_what_the_supply_can_push_are_rejected(controller) -> None:  # noqa: ANN001
    h, node, logs, out, setpoint, _, (pa, pb) = controller(mode='force')
    reach = (7.0e5 - 101325.0) * 1.15e-2  # LASHIP: (p_s - p_atm) A = 6885 N either way
    for value in (reach * 1.01, -reach * 1.01, math.nan):
        setpoint.publish(Float64(data=value))
    setpoint.publish(Float64(data=reach * 0.5))
    assert h.spin_until(
        lambda: node.rejected['setpoint'] == 3 and node._sp == pytest.approx(reach * 0.5)
    )


@pytest.mark.parametrize('value', BAD_NUMBERS)
def test_non_finite_readings_are_rejected(controller, value: float) -> None:  # noqa: ANN001
    h, node, logs, out, setpoint, reading, _ = controller()
    setpoint.publish(Float64(data=0.0705))
    assert h.spin_until(lambda: node._sp == 0.0705)  # the controller has it
    reading(1 * MS, 0.070)
    reading(2 * MS, value)
    assert node.rejected['encoder/position'] == 1 and len(out) == 1  # no sample on a bad reading
    reading(3 * MS, 0.070)
    assert len(out) == 2 and math.isfinite(out[-1])
    assert h.spin_until(lambda: len(_warnings(logs, 'encoder/position:')) == 1, 30.0)


def test_late_and_bursty_readings(controller) -> None:  # noqa: ANN001
    """A burst of readings: one sample per grid point, none missed; an older one is dropped."""
    h, node, logs, out, setpoint, reading, _ = controller()
    setpoint.publish(Float64(data=0.0705))
    assert h.spin_until(lambda: node._sp == 0.0705)  # the controller has it
    reading(1 * MS, 0.070)
    h.publish_clock(12 * MS)
    assert h.spin_until(lambda: h.node_at(node, 12 * MS))  # the clock is on before the burst
    for k in range(2, 12):  # ten readings at once, as after a stalled network
        reading(k * MS, 0.070 + k * 1e-6, clock=False, wait=False)
    assert h.spin_until(lambda: len(out) == 11)
    assert node.missed_deadlines == 0
    reading(5 * MS, 0.060, clock=False)  # older than the latest: out of order, dropped
    assert node.late_readings == 1 and len(out) == 11 and node._x == pytest.approx(0.070 + 11e-6)
    for _ in range(20):  # a burst of setpoints: the latest counts
        setpoint.publish(Float64(data=0.075))
    setpoint.publish(Float64(data=0.071))
    assert h.spin_until(lambda: node._sp == 0.071)
    assert _errors(logs) == []


# ------------------------------------------------------------ bursts into the plant and the driver


def test_bursts_of_gates_and_duty_cycles_are_absorbed(ros) -> None:  # noqa: ANN001
    h = ros(args=['--ros-args', '--params-file', str(LASHIP)])
    logs = h.capture_rosout()
    plant = h.add(PlantSimulator(context=h.context, parameter_overrides=_sim()))
    driver = h.add(
        ValveDriver(context=h.context, parameter_overrides=_sim(**{'pwm.period_s': 0.01}))
    )
    states: list[JointState] = []
    h.probe.create_subscription(JointState, 'piston/state', states.append, rig_qos(100))
    gate = h.probe.create_publisher(Bool, 'valve_a/gate', rig_qos(100))
    duty = h.probe.create_publisher(Float64, 'valve_b/duty_cycle', rig_qos(100))
    assert h.spin_until_matched(gate, duty, plant.cylinders[0].pub_state)
    h.publish_clock(1 * MS)
    for k in range(100):
        gate.publish(Bool(data=k % 2 == 0))
        duty.publish(Float64(data=k / 100.0))
    assert h.spin_until(lambda: driver.pwm['b'].duty_cycle == 0.99)
    assert h.spin_until(lambda: not plant._gates[0, 0])  # the last one: k = 99, False
    for k in range(2, 6):  # the plant goes on sampling
        h.publish_clock(k * MS)
        assert h.spin_until(lambda k=k: h.node_at(plant, k * MS))  # its timer ran at k ms
    assert h.spin_until(lambda: len(states) >= 4)
    assert _errors(logs) == []


# --------------------------------------------------------- the clock jumping back (sim time reset)


def test_clock_jumping_back_restarts_the_plant_from_its_initial_state(ros) -> None:  # noqa: ANN001
    h = ros(args=['--ros-args', '--params-file', str(LASHIP)])
    logs = h.capture_rosout()
    plant = h.add(PlantSimulator(context=h.context, parameter_overrides=_sim()))
    states: list[JointState] = []
    h.probe.create_subscription(JointState, 'piston/state', states.append, rig_qos(500))
    gate = h.probe.create_publisher(Bool, 'valve_a/gate', rig_qos())
    assert h.spin_until_matched(gate, plant.cylinders[0].pub_state)
    h.publish_clock(1 * MS)
    gate.publish(Bool(data=True))
    assert h.spin_until(lambda: plant._gates[0, 0])  # the plant has it before the clock runs on
    for k in range(2, 301):
        h.publish_clock(k * MS, settle=12)
    assert h.spin_until(lambda: states and states[-1].header.stamp.nanosec == 300 * MS)
    assert states[-1].position[0] > 0.0705  # moved
    count = len(states)
    for k in range(100, 103):  # back to 0.1 s
        h.publish_clock(k * MS, settle=12)
    assert h.spin_until(lambda: len(states) >= count + 2)
    after = states[count:]
    assert plant.resets == 1
    assert [s.header.stamp.nanosec for s in after] == [101 * MS, 102 * MS][: len(after)]
    assert after[0].position[0] == pytest.approx(0.070, abs=1e-6) and after[0].velocity[
        0
    ] == pytest.approx(0.0, abs=1e-3)
    assert _warnings(logs, 'plant restarted') and _errors(logs) == []


def test_clock_jumping_back_restarts_the_driver_controller_and_reference(ros) -> None:  # noqa: ANN001
    h = ros(args=['--ros-args', '--params-file', str(LASHIP)])
    logs = h.capture_rosout()
    driver = h.add(
        ValveDriver(context=h.context, parameter_overrides=_sim(**{'pwm.period_s': 0.01}))
    )
    ctrl = h.add(Controller(context=h.context, parameter_overrides=_sim()))
    ref = h.add(
        Reference(
            context=h.context,
            parameter_overrides=_sim(
                **{
                    'reference.kind': 'step',
                    'reference.initial_value': 0.07,
                    'reference.final_value': 0.08,
                    'reference.step_time_s': 0.05,
                    'publish_rate_hz': 1000.0,
                }
            ),
        )
    )
    gates: list[bool] = []
    setpoints: list[float] = []
    h.probe.create_subscription(Bool, 'valve_a/gate', lambda m: gates.append(m.data), rig_qos(100))
    h.probe.create_subscription(
        Float64, 'setpoint', lambda m: setpoints.append(m.data), rig_qos(100)
    )
    duty = h.probe.create_publisher(Float64, 'valve_a/duty_cycle', rig_qos())
    encoder = h.probe.create_publisher(JointState, 'encoder/position', rig_qos())
    assert h.spin_until_matched(duty, encoder, (ref._pub, 2), driver._pub['a'])
    for k in range(1, 81):  # to 80 ms: the reference steps at 50 ms, valve a runs at duty 1
        h.publish_clock(k * MS, settle=10)
        duty.publish(Float64(data=1.0))
        encoder.publish(_stamped(JointState(name=['piston'], position=[0.07]), k * MS))
        h.spin_for(0.002)  # the step rate (nothing is asserted on it: the end state is awaited)
    assert h.spin_until(lambda: gates and gates[-1] and setpoints and setpoints[-1] == 0.08)
    assert h.spin_until(lambda: ctrl._x_ns == 80 * MS)  # every reading handled: samples is final
    samples = ctrl.sample_count
    h.publish_clock(10 * MS, settle=10)  # back to 10 ms
    assert h.spin_until(lambda: not gates[-1])  # valves off at once
    # each node has its own /clock subscription: the jump reaches them one after another
    assert h.spin_until(lambda: driver.resets >= 1 and ctrl.resets >= 1 and ref.resets >= 1)
    assert driver.resets == ctrl.resets == ref.resets == 1 and not driver.pwm['a'].gate
    for k in range(
        11, 14
    ):  # everything goes on from the new time (rcl re-arms the timers one period on)
        h.publish_clock(k * MS, settle=10)
        encoder.publish(_stamped(JointState(name=['piston'], position=[0.07]), k * MS))
        h.spin_for(0.002)  # the step rate (nothing is asserted on it: the end state is awaited)
    assert h.spin_until(
        lambda: ctrl.sample_count >= samples + 3 and setpoints[-1] == 0.07
    )  # the profile from its start
    assert _errors(logs) == []


# -------------------------------------------------------------------------- parameters at run time


def _remote_set(
    h: Any, node_name: str, parameters: list[Parameter], *, atomically: bool = False
) -> list[Any]:
    client = AsyncParameterClient(h.probe, node_name)
    assert h.spin_until(client.services_are_ready, 30.0)
    future = (client.set_parameters_atomically if atomically else client.set_parameters)(
        parameters
    )
    assert h.spin_until(future.done, 30.0)
    return list(future.result().results) if not atomically else [future.result().result]


NODES = NODE_CLASSES
REFERENCE = {
    'reference.kind': 'step',
    'reference.initial_value': 0.07,
    'reference.final_value': 0.08,
    'reference.step_time_s': 1.0,
}

REFUSED = [
    ('valve_driver', 'pwm.period_s', -1.0, 'out of range'),
    ('valve_driver', 'pwm.period_s', 1, 'Wrong parameter type'),
    ('valve_driver', 'command_timeout_s', 'soon', 'Wrong parameter type'),
    ('valve_driver', 'pwm.min_pulse_width_s', 0.001, 'read-only'),
    ('controller', 'pid.p', -5.0, 'out of range'),
    ('controller', 'pid.u_min', 2.0, 'u_min'),
    ('controller', 'pid.antiwindup', 'magic', 'antiwindup'),
    ('controller', 'pid.i', [1.0], 'Wrong parameter type'),
    ('controller', 'sample_period_s', 0.002, 'read-only'),
    ('reference', 'reference.kind', 'zigzag', 'kind'),
    ('reference', 'reference.step_time_s', 'later', 'Wrong parameter type'),
    ('plant_simulator', 'faults.kind', ['valve_stuck_open'], 'equal lengths'),
    ('plant_simulator', 'faults.start_s', [1], 'Wrong parameter type'),
    ('plant_simulator', 'cylinder.stroke_m', 0.2, 'read-only'),
]


@pytest.mark.parametrize(
    ('node_name', 'name', 'value', 'reason'),
    REFUSED,
    ids=[f'{n}-{p}-{v!r}' for n, p, v, _ in REFUSED],
)
def test_bad_parameters_are_refused_with_a_reason_and_the_node_keeps_running(
    ros: Callable[..., Any], node_name: str, name: str, value: Any, reason: str
) -> None:
    h = ros(args=['--ros-args', '--params-file', str(LASHIP)])
    extra = REFERENCE if node_name == 'reference' else {}
    node = h.add(
        NODES[node_name](
            context=h.context,
            parameter_overrides=[Parameter(k, value=v) for k, v in extra.items()],
        )
    )
    before = node.get_parameter(name).value
    (result,) = _remote_set(h, f'/{node_name}', [Parameter(name, value=value)])
    assert not result.successful and reason in result.reason, result.reason
    assert node.get_parameter(name).value == before
    client = AsyncParameterClient(h.probe, f'/{node_name}')  # still serving
    future = client.get_parameters([name])
    assert h.spin_until(future.done, 30.0) and future.result().values


def _faults(**arrays: list[Any]) -> list[Parameter]:
    """The ``faults.<key>`` parameters (parallel arrays), in the order given."""
    return [Parameter(f'faults.{key}', value=value) for key, value in arrays.items()]


def test_faults_change_at_run_time_atomically(ros) -> None:  # noqa: ANN001
    h = ros(args=['--ros-args', '--params-file', str(LASHIP)])
    # the supply at every sample (the rig file samples it at 100 Hz): each sample shows it
    node = h.add(PlantSimulator(context=h.context, parameter_overrides=_sim(supply_rate_hz=0.0)))
    supply: list[tuple[int, float]] = []
    h.probe.create_subscription(
        FluidPressure,
        'supply/pressure',
        lambda m: supply.append((m.header.stamp.nanosec, m.fluid_pressure)),
        rig_qos(100),
    )
    assert h.spin_until(lambda: node.cylinders[0].pub_supply.get_subscription_count() >= 1)
    for k in range(1, 4):
        h.publish_clock(k * MS)
        assert h.spin_until(lambda k=k: h.node_at(node, k * MS))  # its timer ran at k ms
    faults = _faults(
        kind=['supply_pressure'], target=[''], start_s=[0.005], end_s=[0.007], value=[4.0e5]
    )
    (result,) = _remote_set(
        h, '/plant_simulator', faults[:1]
    )  # one array alone: the lengths disagree
    assert not result.successful
    (result,) = _remote_set(h, '/plant_simulator', faults, atomically=True)
    assert result.successful, result.reason
    bad = _faults(
        kind=['valve_stuck_sideways'], target=['a'], start_s=[0.0], end_s=[1.0], value=[0.0]
    )
    (result,) = _remote_set(h, '/plant_simulator', bad, atomically=True)
    assert not result.successful and 'valve_stuck_sideways' in result.reason
    for k in range(4, 10):
        h.publish_clock(k * MS)
        assert h.spin_until(lambda k=k: h.node_at(node, k * MS))  # its timer ran at k ms
    assert h.spin_until(lambda: supply and supply[-1][0] == 9 * MS)
    assert [p for t, p in supply if 3 * MS < t] == [7.0e5, 4.0e5, 4.0e5, 7.0e5, 7.0e5, 7.0e5]
    assert [(e['t_s'], e['event']) for e in node.fault_events] == [
        (0.005, 'start'),
        (0.007, 'end'),
    ]
    # an injected fault replaced while active ends there: published and logged like the rest
    logs = h.capture_rosout()
    for value in ('[{kind: valve_stuck_closed, target: b}]', ''):
        (result,) = _remote_set(h, '/plant_simulator', [Parameter('inject_faults', value=value)])
        assert result.successful, result.reason
    assert [(e['event'], e['kind']) for e in node.fault_events[2:]] == [
        ('start', 'valve_stuck_closed'),
        ('end', 'valve_stuck_closed'),
    ]
    for what in ('starts', 'ends'):
        assert h.spin_until(
            lambda what=what: any(
                f'fault valve_stuck_closed b (value 0) {what} at' in log.msg for log in logs
            )
        ), [log.msg for log in logs]


# ------------------------------------------------------- malformed files: one clear error at start


def _start(
    node_name: str, params_file: Path, ros_domain_id: int
) -> subprocess.CompletedProcess[str]:
    """Run the node ``node_name`` as ``ros2 run`` would, with ``--params-file params_file``."""
    command = [
        sys.executable,
        '-m',
        f'pneumatic_rig.nodes.{node_name}',
        '--ros-args',
        '--params-file',
        str(params_file),
    ]
    env = {**os.environ, 'ROS_DOMAIN_ID': str(ros_domain_id)}
    return subprocess.run(
        command, capture_output=True, text=True, timeout=60, env=env, stdin=subprocess.DEVNULL
    )


def _one_fatal_line(proc: subprocess.CompletedProcess[str], *needles: str) -> None:
    text = proc.stdout + proc.stderr
    assert proc.returncode == 2, text
    assert 'Traceback' not in text and '[ERROR]' not in text, text
    fatal = [line for line in text.splitlines() if 'FATAL' in line]
    assert len(fatal) == 1, text
    for needle in needles:
        assert needle in fatal[0], fatal[0]


BROKEN_FILES = [
    (
        'plant_simulator',
        'plant_simulator:\n  ros__parameters:\n    seed: [1, 2\n',
        'not valid YAML',
    ),
    ('valve_driver', 'valve_driver:\n  ros__parameters:\n\tpwm: 1\n', 'not valid YAML'),
    ('controller', '- just\n- a list\n', 'expected a mapping'),
    ('reference', 'reference:\n  parameters: {}\n', 'ros__parameters'),
    ('plant_simulator', None, 'cannot read'),
]


@pytest.mark.parametrize(('node_name', 'text', 'needle'), BROKEN_FILES)
def test_a_malformed_parameter_file_is_one_fatal_line_and_exit_2(
    tmp_path: Path, ros_domain_id: int, node_name: str, text: str | None, needle: str
) -> None:
    path = tmp_path / 'broken.yaml'
    if text is not None:
        path.write_text(text)
    proc = _start(node_name, path, ros_domain_id)
    _one_fatal_line(proc, str(path), needle)


@pytest.mark.parametrize(
    ('change', 'needle'),
    [
        (
            'faults:\n'
            '      kind: [valve_stuck_sideways]\n'
            '      target: [a]\n'
            '      start_s: [1.0]\n'
            '      end_s: [2.0]\n'
            '      value: [0.0]\n',
            'valve_stuck_sideways',
        ),
        (
            'faults:\n'
            '      kind: [supply_pressure]\n'
            "      target: ['']\n"
            '      start_s: [3.0]\n'
            '      end_s: [2.0]\n'
            '      value: [5.0e+5]\n',
            'end_s',
        ),
        ('cylinders: 2\n    cylinder_namespaces: [left, left]\n', 'cylinder_namespaces'),
    ],
)
def test_bad_fault_or_cylinder_parameters_in_the_file_are_one_fatal_line(
    tmp_path: Path, ros_domain_id: int, change: str, needle: str
) -> None:
    path = tmp_path / 'rig.yaml'
    path.write_text(
        LASHIP.read_text().replace(
            'plant_simulator:\n  ros__parameters:\n',
            'plant_simulator:\n  ros__parameters:\n    ' + change,
            1,
        )
    )
    proc = _start('plant_simulator', path, ros_domain_id)
    _one_fatal_line(proc, needle)


#: A valid scenario up to its ``faults:`` list: a case adds one fault entry.
STEP_SCENARIO_FAULTS = (
    'scenario:\n'
    '  rig: laship\n'
    '  duration_s: 1.0\n'
    '  mode: position\n'
    '  reference: {kind: step, initial_value: 0.07, final_value: 0.08, step_time_s: 0.5}\n'
    '  faults:\n'
)


@pytest.mark.parametrize(
    ('text', 'needle'),
    [
        ('scenario:\n  rig: laship\n  duration_s: [1.0\n', 'cannot read as YAML'),
        (
            STEP_SCENARIO_FAULTS + '    - {kind: valve_stuck_sideways, target: a, start_s: 0.1}\n',
            'valve_stuck_sideways',
        ),
        (
            STEP_SCENARIO_FAULTS
            + '    - {kind: sensor_dropout, target: position, start_s: 0.5, end_s: 0.2}\n',
            'end_s',
        ),
    ],
)
def test_a_malformed_scenario_is_one_error_line_and_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], text: str, needle: str
) -> None:
    from pneumatic_rig.cli.main import main

    path = tmp_path / 'bad_scenario.yaml'
    path.write_text(text)
    assert main(['run', str(path), '--out', str(tmp_path / 'out'), '--in-process', '--quiet']) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(path) in err[0] and needle in err[0], err
    assert not (tmp_path / 'out' / 'run').exists()


def test_a_sensor_filter_above_the_nyquist_frequency_is_one_fatal_line(
    tmp_path: Path, ros_domain_id: int
) -> None:
    path = tmp_path / 'rig.yaml'
    text = LASHIP.read_text()
    assert 'publish_rate_hz: 1000.0' in text
    path.write_text(
        text.replace('publish_rate_hz: 1000.0', 'publish_rate_hz: 150.0', 1)
    )  # 100 Hz filters, 75 Hz Nyquist
    proc = _start('plant_simulator', path, ros_domain_id)
    _one_fatal_line(proc, 'sensors', 'Nyquist', 'publish_rate_hz = 150.0')


def test_a_failed_run_is_one_error_line_and_exit_1(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    """`pneumatic-rig run` turns a failed run of the processes into one line, exit status 1."""
    from pneumatic_rig.cli import main, run
    from pneumatic_rig.runtime import processes

    def failing(*args, **kwargs) -> None:  # noqa: ANN002, ANN003
        raise processes.RigRunError(
            'controller exited with code 1 (log: /tmp/logs/controller.log)\n'
            'Traceback (most recent call last):\n  ...'
        )

    monkeypatch.setattr(run, 'run_to', failing)
    assert main.main(['run', 'laship_step_10mm', '--out', str(tmp_path)]) == 1
    lines = capsys.readouterr().err.strip().splitlines()
    # the first line only: what failed and where its log is (the log's tail stays in the log)
    assert lines == [
        'error: the run failed: controller exited with code 1 (log: /tmp/logs/controller.log)'
    ]
