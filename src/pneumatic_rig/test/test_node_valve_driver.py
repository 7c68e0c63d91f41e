"""valve_driver alone against a probe node.

PWM edge timing (sim time), fail-safe timing (real time), parameters.
"""

from __future__ import annotations

import time
from pathlib import Path

from pneumatic_rig.nodes.qos import rig_qos
from pneumatic_rig.nodes.valve_driver import ValveDriver
from rclpy.parameter import Parameter
from std_msgs.msg import Bool, Float64

LASHIP = Path(__file__).resolve().parents[3] / 'config' / 'laship.yaml'


def _setup(ros, *, sim: bool, **overrides: float):  # noqa: ANN001, ANN202
    """The node with laship.yaml through --params-file; ``overrides`` as node parameter overrides.

    (A ``-p name:=value`` on the command line applies to ``/**`` and so loses against the
    file's ``valve_driver:`` section, as in any ROS 2 node.)
    """
    h = ros(args=['--ros-args', '--params-file', str(LASHIP)])
    params = [Parameter(k.replace('__', '.'), value=v) for k, v in overrides.items()]
    if sim:
        params.append(Parameter('use_sim_time', value=True))
    node = h.add(ValveDriver(context=h.context, parameter_overrides=params))
    gates: dict[str, list] = {'a': [], 'b': []}
    now = (lambda: h.sim_now) if sim else (lambda: h.probe.get_clock().now().nanoseconds)
    h.sim_now = 0
    for v in 'ab':
        h.probe.create_subscription(
            Bool, f'valve_{v}/gate', lambda m, v=v: gates[v].append((now(), m.data)), rig_qos(100)
        )
    duty = {v: h.probe.create_publisher(Float64, f'valve_{v}/duty_cycle', rig_qos()) for v in 'ab'}
    assert h.spin_until(
        lambda: (
            all(p.get_subscription_count() >= 1 for p in duty.values())
            and node._pub['a'].get_subscription_count() >= 1
        )
    )
    return h, node, gates, duty


def test_parameters_from_the_params_file_and_validated_changes(ros) -> None:  # noqa: ANN001
    h, node, _, _ = _setup(ros, sim=True)
    assert node.get_parameter('pwm.period_s').value == 0.033
    assert node.get_parameter('command_timeout_s').value == 0.5
    assert not node.set_parameters([Parameter('pwm.period_s', value=-1.0)])[0].successful
    assert not node.set_parameters([Parameter('pwm.period_s', value=1)])[
        0
    ].successful  # an integer
    assert not node.set_parameters([Parameter('pwm.min_pulse_width_s', value=0.001)])[
        0
    ].successful  # read-only
    assert node.set_parameters([Parameter('pwm.period_s', value=0.02)])[0].successful
    assert node.pwm['a'].period_s == 0.02


def test_edges_at_the_pwm_timing_in_sim_time(ros) -> None:  # noqa: ANN001
    """Period 10 ms, duty 0.3: on at each period start, off 3 ms later, exactly.

    The clock is stepped to the edges.
    """
    h, node, gates, duty = _setup(ros, sim=True, pwm__period_s=0.01)
    h.sim_now = 1_000_000
    h.publish_clock(1_000_000)
    duty['a'].publish(Float64(data=0.3))
    duty['b'].publish(Float64(data=0.0))
    h.spin_for(0.05)
    t = 1_000_000
    end = 45_000_000
    while t < end:  # step to the earliest due timer of the node, as the lockstep clock owner does
        due = min(
            t + max(tm.time_until_next_call(), 0)
            for tm in node.timers
            if tm.time_until_next_call() is not None
        )
        t = min(due, end) if due > t else t + 1
        h.sim_now = t
        h.publish_clock(t)
        for v in 'ab':
            duty[v].publish(Float64(data=0.3 if v == 'a' else 0.0))
        h.spin_for(0.002)
    h.spin_for(0.05)
    edges = gates['a']
    expected = [
        (10_000_000, True),
        (13_000_000, False),
        (20_000_000, True),
        (23_000_000, False),
        (30_000_000, True),
        (33_000_000, False),
        (40_000_000, True),
        (43_000_000, False),
    ]
    assert [(round(ts, -3), state) for ts, state in edges] == expected
    assert all(
        0 <= ts - exp < 2 for (ts, _), (exp, _) in zip(edges, expected, strict=True)
    )  # ns-rounded up
    assert gates['b'] == []


def test_fail_safe_de_energises_both_valves_after_the_timeout(ros) -> None:  # noqa: ANN001
    """On the wall clock: both valves go off once commands stop, never before the timeout.

    How soon after the timeout is a matter of scheduling (the sim-time test below pins the
    deadline exactly); the timeout is long against any stall of this loop on a loaded machine.
    """
    h, node, gates, duty = _setup(ros, sim=False, command_timeout_s=1.0, pwm__period_s=0.01)
    start = time.monotonic()
    while time.monotonic() - start < 0.3:  # commands at ~100 Hz: both valves on
        duty['a'].publish(Float64(data=1.0))
        duty['b'].publish(Float64(data=1.0))
        h.spin_for(0.01)
    last_command = h.probe.get_clock().now().nanoseconds
    assert not node.failsafe_active
    assert gates['a'] and gates['a'][-1][1] and gates['b'][-1][1]
    assert h.spin_until(
        lambda: node.failsafe_active and not gates['a'][-1][1] and not gates['b'][-1][1], 30.0
    )
    off_a = gates['a'][-1][0] - last_command
    assert off_a >= 1.0e9 - 0.02e9, (
        off_a * 1e-9
    )  # not before the timeout (the probe hears it later)
    # commands again: re-armed from the next period start
    for _ in range(5):
        duty['a'].publish(Float64(data=1.0))
        duty['b'].publish(Float64(data=1.0))
        h.spin_for(0.01)
    assert h.spin_until(lambda: not node.failsafe_active and gates['a'][-1][1], 30.0)


def test_fail_safe_deadline_in_sim_time(ros) -> None:  # noqa: ANN001
    """Commands every 5 ms keep both valves armed for many timeouts.

    The fail-safe comes at the older valve's last command + command_timeout_s (a valve never
    commanded counts from re-arming).
    """
    h, node, gates, duty = _setup(ros, sim=True, command_timeout_s=0.05, pwm__period_s=0.01)

    def clock(t_ns: int) -> None:
        h.sim_now = t_ns
        h.publish_clock(t_ns)
        h.spin_for(0.004)

    def command(valves: str) -> None:
        for v in valves:
            duty[v].publish(Float64(data=0.5))
        h.spin_for(0.004)

    t = 1_000_000
    clock(t)
    for _ in range(40):  # 0.2 s = 4 timeouts
        command('ab')
        t += 5_000_000
        clock(t)
    assert node.failsafe_count == 0
    last = t - 5_000_000  # the last commands were received at this sim time
    while t < last + 49_000_000:
        t += 1_000_000
        clock(t)
    assert node.failsafe_count == 0, 'fail-safe before the timeout'
    t = last + 51_000_000
    clock(t)
    assert h.spin_until(lambda: node.failsafe_active, 30.0)
    assert not gates['a'][-1][1] and not gates['b'][-1][1]
    # only valve a commanded again: re-armed, then b's missing command fails safe a timeout later
    command('a')
    rearmed = t
    assert not node.failsafe_active
    while t < rearmed + 49_000_000:
        t += 1_000_000
        clock(t)
        command('a')
    assert node.failsafe_count == 1, 'fail-safe before the timeout'
    t = rearmed + 51_000_000
    clock(t)
    assert h.spin_until(lambda: node.failsafe_count == 2, 30.0)


def test_a_late_subscriber_hears_an_energised_gate(ros) -> None:  # noqa: ANN001
    """Gates are sent at their edges only; a subscriber that joins while a valve is on (duty 1:
    no more edges) is sent the state, e.g. a restarted plant or a recorder started late."""
    # a timeout long against any stall of this loop on a loaded machine: no fail-safe edge
    h, node, gates, duty = _setup(ros, sim=False, command_timeout_s=5.0, pwm__period_s=0.01)
    end = time.monotonic() + 0.2
    while time.monotonic() < end:
        duty['a'].publish(Float64(data=1.0))
        duty['b'].publish(Float64(data=0.0))
        h.spin_for(0.01)
    assert gates['a'] and gates['a'][-1][1] and node.pwm['a'].gate
    late: list[bool] = []
    h.probe.create_subscription(Bool, 'valve_a/gate', lambda m: late.append(m.data), rig_qos(100))

    def keep_commanding() -> bool:
        duty['a'].publish(Float64(data=1.0))
        duty['b'].publish(Float64(data=0.0))
        return bool(late)

    assert h.spin_until(keep_commanding, 30.0), 'the late subscriber heard nothing'
    assert late == [True]
