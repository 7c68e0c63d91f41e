"""valve_driver alone against a probe node.

PWM edge timing (sim time), fail-safe timing (real time), parameters, the gate states
published at start, fail-safe and restart, time jumps, the smallest period, two commanders.
"""

from __future__ import annotations

import time
from pathlib import Path

import pytest
from pneumatic_rig.configuration.node_parameters import VALVE_DRIVER_PARAMETERS, by_name
from pneumatic_rig.nodes.qos import rig_qos
from pneumatic_rig.nodes.valve_driver import MAX_EDGES_PER_CALLBACK, ValveDriver
from pneumatic_rig_model.pwm import Pwm
from rcl_interfaces.msg import Log
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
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
            and all(p.get_subscription_count() >= 1 for p in node._pub.values())
        )
    )
    return h, node, gates, duty


# ------------------------------------------------------------------ waits (no fixed spins)


def _delivered(node, gates: dict[str, list]) -> bool:  # noqa: ANN001
    """Every gate message the driver published has reached the probe."""
    published = node.statistics.published
    return all(len(gates[v]) == published.get(node._pub_key[v], 0) for v in 'ab')


def _handled(node) -> int:  # noqa: ANN001
    """Duty commands the driver has handled (taken or rejected)."""
    return sum(node._commands.values()) + sum(node.rejected.values())


def _clock(h, node, gates: dict[str, list], t: int) -> None:  # noqa: ANN001
    """``/clock`` = ``t``; return once the driver is at ``t``, has run its timers due by then
    and every gate it published has arrived (tagged ``t`` by the probe)."""
    h.sim_now = t
    h.publish_clock(t)
    assert h.spin_until(lambda: h.node_at(node, t) and _delivered(node, gates))


def _command(h, node, gates: dict[str, list], duty, duties: dict[str, float]) -> None:  # noqa: ANN001
    """Publish ``duties``; return once the driver handled them and its gates arrived."""
    handled = _handled(node)
    for v, value in duties.items():
        duty[v].publish(Float64(data=value))
    assert h.spin_until(
        lambda: (
            _handled(node) >= handled + len(duties)
            and h.node_at(node, h.sim_now)
            and _delivered(node, gates)
        )
    )


def _command_until(h, duty, duties: dict[str, float], condition, timeout_s: float = 30.0) -> bool:  # noqa: ANN001
    """Real time: command ``duties`` about every 10 ms until ``condition()`` holds."""
    end = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > end:
            return False
        for v, value in duties.items():
            duty[v].publish(Float64(data=value))
        h.spin_until(condition, timeout_s=0.01)  # the command rate; ends early once it holds
    return True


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
    _clock_and_command(h, node, gates, duty, 1_000_000, {'a': 0.3, 'b': 0.0})
    t = 1_000_000
    end = 45_000_000
    while t < end:  # step to the earliest due timer of the node, as the lockstep clock owner does
        due = min(
            t + max(tm.time_until_next_call(), 0)
            for tm in node.timers
            if tm.time_until_next_call() is not None
        )
        t = min(due, end) if due > t else t + 1
        _clock_and_command(h, node, gates, duty, t, {'a': 0.3, 'b': 0.0})
    # each step waited until the driver had run its due timers and commands and every gate it
    # counted as published had arrived: the lists below are complete (no fixed wait needed)
    assert _delivered(node, gates)
    edges = gates['a']
    expected = [
        (1_000_000, False),  # the state of both gates at the first command (the start)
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
    assert gates['b'] == [(1_000_000, False)]


def test_fail_safe_de_energises_both_valves_after_the_timeout(ros) -> None:  # noqa: ANN001
    """On the wall clock: both valves go off once commands stop, never before the timeout.

    How soon after the timeout is a matter of scheduling (the sim-time test below pins the
    deadline exactly); the timeout is long against any stall of this loop on a loaded machine.
    """
    h, node, gates, duty = _setup(ros, sim=False, command_timeout_s=1.0, pwm__period_s=0.01)
    both = {'a': 1.0, 'b': 1.0}
    start = time.monotonic()
    while time.monotonic() - start < 0.3:  # commands at ~100 Hz: both valves on
        duty['a'].publish(Float64(data=1.0))
        duty['b'].publish(Float64(data=1.0))
        h.spin_for(0.01)  # the command rate (nothing is asserted on this wait)
    # and on until the probe heard both valves on (the gates travel, and the driver may lag)
    assert _command_until(
        h,
        duty,
        both,
        lambda: gates['a'] and gates['a'][-1][1] and gates['b'] and gates['b'][-1][1],
    )
    duty['a'].publish(Float64(data=1.0))  # the last commands, timed at their publishing
    duty['b'].publish(Float64(data=1.0))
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
    assert _command_until(h, duty, both, lambda: not node.failsafe_active and gates['a'][-1][1])


def test_fail_safe_deadline_in_sim_time(ros) -> None:  # noqa: ANN001
    """Commands every 5 ms keep both valves armed for many timeouts.

    The fail-safe comes at the older valve's last command + command_timeout_s (a valve never
    commanded counts from re-arming).
    """
    h, node, gates, duty = _setup(ros, sim=True, command_timeout_s=0.05, pwm__period_s=0.01)

    def clock(t_ns: int) -> None:
        _clock(h, node, gates, t_ns)

    def command(valves: str) -> None:
        _command(h, node, gates, duty, dict.fromkeys(valves, 0.5))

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
        h.spin_for(0.01)  # the command rate (nothing is asserted on this wait)
    # and on until the probe heard valve a on (the gates travel, and the driver may lag)
    assert _command_until(h, duty, {'a': 1.0, 'b': 0.0}, lambda: gates['a'] and gates['a'][-1][1])
    assert gates['a'] and gates['a'][-1][1] and node.pwm['a'].gate
    late: list[bool] = []
    h.probe.create_subscription(Bool, 'valve_a/gate', lambda m: late.append(m.data), rig_qos(100))

    def keep_commanding() -> bool:
        duty['a'].publish(Float64(data=1.0))
        duty['b'].publish(Float64(data=0.0))
        return bool(late)

    assert h.spin_until(keep_commanding, 30.0), 'the late subscriber heard nothing'
    assert late == [True]


# ------------------------------------------------------------------ sim-time stepping helpers


def _step_to_due_timers(h, node, gates, duty, t: int, end: int, duties: dict[str, float]) -> int:  # noqa: ANN001
    """Step ``/clock`` from ``t`` to ``end`` [ns] to each instant a timer of ``node`` is due,
    as the lockstep clock owner does, commanding ``duties`` at every step; the new time."""
    while t < end:
        lefts = [tm.time_until_next_call() for tm in node.timers]
        due = min((t + max(left, 0) for left in lefts if left is not None), default=end)
        t = min(due, end) if due > t else t + 1
        _clock_and_command(h, node, gates, duty, t, duties)
    return t


def _clock_and_command(h, node, gates, duty, t: int, duties: dict[str, float]) -> None:  # noqa: ANN001
    """``/clock`` = ``t``, then ``duties``: each awaited (:func:`_clock`, :func:`_command`)."""
    _clock(h, node, gates, t)
    _command(h, node, gates, duty, duties)


def _until_quiet(h, gates: dict[str, list], quiet_s: float = 0.3) -> None:  # noqa: ANN001
    """Spin until three spins of ``quiet_s`` in a row brought no gate message (at most 2 min)."""
    end = time.monotonic() + 120.0
    quiet = 0
    while quiet < 3 and time.monotonic() < end:
        heard = len(gates['a']) + len(gates['b'])
        h.spin_for(quiet_s)  # a wait for absence: no more gate messages (a replay) coming
        quiet = quiet + 1 if len(gates['a']) + len(gates['b']) == heard else 0


def _warnings(logs: list[Log], text: str) -> list[str]:
    return [log.msg for log in logs if log.level == Log.WARN and text in log.msg]


# --------------------------------------------------------- gate states at start, fail-safe, reset


def test_both_gates_are_published_off_at_start_fail_safe_and_restart_whatever_is_commanded(
    ros,  # noqa: ANN001
) -> None:
    """Duty 0 on valve a only: nothing would ever switch, yet every subscriber hears both gates
    off once when the driver starts (its first command), fails safe and restarts (the clock
    jumps back), e.g. a plant whose valve a driver killed while energised left open."""
    h, node, gates, duty = _setup(ros, sim=True, command_timeout_s=0.05, pwm__period_s=0.01)
    t = 1_000_000
    for _ in range(5):
        _clock_and_command(h, node, gates, duty, t, {'a': 0.0})
        t += 1_000_000
    assert h.spin_until(lambda: gates['a'] and gates['b'])
    h.spin_for(0.1)  # a wait for absence: no second state message on the way
    assert gates == {'a': [(1_000_000, False)], 'b': [(1_000_000, False)]}  # once, at the start
    while t < 70_000_000:  # no more commands: the fail-safe (b was never commanded)
        t += 5_000_000
        _clock_and_command(h, node, gates, duty, t, {})
    assert h.spin_until(lambda: node.failsafe_count == 1 and len(gates['b']) == 2)
    _clock_and_command(h, node, gates, duty, 10_000_000, {})  # back to 10 ms: a restart
    assert h.spin_until(lambda: node.resets == 1 and len(gates['a']) == 3 and len(gates['b']) == 3)
    h.spin_for(0.1)  # a wait for absence: no further gate message (all of them off) on the way
    assert [state for _, state in gates['a'] + gates['b']] == [False] * 6


# ------------------------------------------------------------------- time jumps, edge storms


def test_a_clock_jump_of_an_hour_resumes_at_the_new_time_without_replaying_the_edges(
    ros,  # noqa: ANN001
) -> None:
    """Period 10 ms, duty 0.5 on both valves, then /clock an hour on (within the fail-safe
    timeout, so that the edges are what the driver has to handle): before, it sent every edge
    of the hour (720,000 a valve); now the state of each gate, the skipped time logged once,
    and the PWM goes on from the next period start after the jump."""
    h, node, gates, duty = _setup(ros, sim=True, pwm__period_s=0.01, command_timeout_s=3600.0)
    logs = h.capture_rosout()
    both = {'a': 0.5, 'b': 0.5}
    _clock_and_command(h, node, gates, duty, 1_000_000, both)
    _step_to_due_timers(h, node, gates, duty, 1_000_000, 45_000_000, both)
    assert h.spin_until(lambda: len(gates['a']) >= 8 and len(gates['b']) >= 8)
    heard = {v: len(gates[v]) for v in 'ab'}
    published = node.statistics.published
    sent = {v: published[node._pub_key[v]] for v in 'ab'}
    jump = 3_600_044_500_000  # an hour on from the last command (45 ms), mid-period
    _clock_and_command(h, node, gates, duty, jump, both)
    _until_quiet(h, gates)
    # one message a valve, not thousands: the current state
    assert {v: published[node._pub_key[v]] - sent[v] for v in 'ab'} == {'a': 1, 'b': 1}
    assert all([state for _, state in gates[v][heard[v] :]] == [False] for v in 'ab')
    assert node.skips == 1 and node.skipped_s == pytest.approx(3600.0, abs=0.1)
    assert node.failsafe_count == 0
    _step_to_due_timers(h, node, gates, duty, jump, jump + 40_000_000, both)
    assert h.spin_until(lambda: any(state for _, state in gates['a'][heard['a'] :]))
    assert h.spin_until(lambda: _delivered(node, gates))  # every gate published has arrived
    for v in 'ab':  # followed again from the next period start (10 ms multiples, ns-rounded up)
        ons = [ts for ts, state in gates[v][heard[v] :] if state]
        assert ons and all((ts + 1) % 10_000_000 <= 2 for ts in ons), ons
        assert ons[0] == pytest.approx(jump + 5_500_000, abs=2)
    assert len(_warnings(logs, 'skipped (clock jump or stall)')) == 1


def test_the_smallest_declared_period_keeps_the_node_responsive(ros) -> None:  # noqa: ANN001
    """pwm.period_s at its declared minimum, duty 0.5, /clock at 1 kHz (a coarse clock for
    such a period, as a bag played with --clock gives): each step publishes a bounded number
    of edges, and the parameter service answers. (At the old minimum, 10 us, a step was 100
    periods: 200 edges a callback; in real time the driver livelocked.)"""
    period = by_name(VALVE_DRIVER_PARAMETERS)['pwm.period_s'].minimum
    Pwm(period)  # the core takes it
    h, node, gates, duty = _setup(ros, sim=True, pwm__period_s=period)
    client = AsyncParameterClient(h.probe, 'valve_driver')
    assert h.spin_until(client.services_are_ready)
    published = node.statistics.published
    keys = {v: node._pub_key[v] for v in 'ab'}
    most = 0
    for k in range(1, 301):
        before = {v: published[keys[v]] for v in 'ab'}
        _clock_and_command(h, node, gates, duty, k * 1_000_000, {'a': 0.5, 'b': 0.5})
        most = max(most, *(published[keys[v]] - before[v] for v in 'ab'))
        if k == 150:
            future = client.get_parameters(['pwm.period_s'])
            assert h.spin_until(future.done, 30.0)
            assert future.result().values[0].double_value == period
    assert 0 < most <= MAX_EDGES_PER_CALLBACK + 1
    assert h.spin_until(lambda: len(gates['a']) > 100)  # the valves do pulse
    assert {state for _, state in gates['a']} == {False, True}


# ------------------------------------------------------------------------- two commanders


def test_a_second_publisher_on_a_duty_topic_is_warned_about_once(ros) -> None:  # noqa: ANN001
    h, node, _, duty = _setup(ros, sim=True)
    logs = h.capture_rosout()
    second = h.probe.create_publisher(Float64, 'valve_a/duty_cycle', rig_qos())
    assert h.spin_until(lambda: second.get_subscription_count() >= 1)
    h.publish_clock(1_000_000)
    for _ in range(350):  # look-ups at commands 1, 101, 201, 301
        handled = _handled(node)
        duty['a'].publish(Float64(data=0.3))
        second.publish(Float64(data=0.6))
        duty['b'].publish(Float64(data=0.0))
        assert h.spin_until(lambda n=handled + 3: _handled(node) >= n)  # none lost to the depth
    assert h.spin_until(lambda: _warnings(logs, 'duty_cycle: 2 publishers'), 30.0)
    h.spin_for(0.2)  # a wait for absence: no second warning on the way
    warnings = _warnings(logs, 'duty_cycle: 2 publishers')
    assert len(warnings) == 1 and warnings[0].startswith('valve_a/duty_cycle'), warnings


# ------------------------------------------------------------- the core's steady fast-forward


def test_a_steady_gate_costs_one_step_however_long_and_matches_the_period_loop() -> None:
    """What keeps a driver callback bounded when no edge is due (duty 0 or 1 for an hour at
    1 ms): Pwm.advance crosses periods that latch a constant gate in one step, to exactly the
    state the period by period loop reaches (random duties, periods, resets and advances).

    The period by period loop: the same advances cut into steps shorter than every period,
    so that no call crosses more than one period start and none takes the shortcut."""
    import random

    def trace(seed: int, fast: bool) -> list[object]:
        rng = random.Random(seed)
        pwm = Pwm(0.02, min_pulse_width_s=rng.choice([0.0, 0.002]))
        t, out = 0.0, []
        for _ in range(1500):
            action = rng.random()
            if action < 0.4:
                pwm.set_duty_cycle(rng.choice([0.0, 1.0, rng.random(), 0.05, 0.95, 0.01]))
            elif action < 0.43:
                pwm.period_s = rng.choice([0.01, 0.02, 0.033])
            elif action < 0.45:
                pwm.reset(t)
            else:
                t_from = t
                t += rng.choice([rng.random() * 0.03, 0.0, rng.random() * 3.0, 0.02])
                if fast:
                    out.append(pwm.advance(t))
                else:
                    edges, step_end = [], t_from
                    while True:
                        step_end = min(step_end + 0.004, t)  # < the shortest period, 0.01 s
                        edges += pwm.advance(step_end)
                        if step_end == t:
                            break
                    out.append(edges)
            out.append(tuple(pwm.state.tolist()))  # the whole state
            out.append(pwm.next_edge_s())
        return out

    for seed in range(10):
        assert trace(seed, fast=True) == trace(seed, fast=False), seed
    pwm = Pwm(1e-3)
    pwm.set_duty_cycle(1.0)
    assert pwm.advance(3600.0) == [(0.0, True)]
    assert pwm.next_period_start_s == pytest.approx(3600.001) and pwm.gate
