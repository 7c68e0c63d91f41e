"""Node death and restart: the four nodes as separate real-time processes, one killed by its PID and started again.

* controller killed: the valve driver de-energises both valves within ``command_timeout_s``
  of the last duty command; controller restarted: the loop closes again (it tracks a step
  the reference made while the controller was dead);
* plant killed and restarted: it publishes from its initial state and the loop closes again.

A probe node in this process listens to the gates, ``valve_b/duty_cycle`` and ``piston/state``.
Only the processes the test started are ended, by PID (:class:`NodeProcesses`).
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest
from pneumatic_rig.nodes.qos import rig_qos
from pneumatic_rig.tools.graph_runner import (
    NodeProcesses,
    loopback_environment,
    node_parameters,
    write_params_file,
)
from pneumatic_rig.tools.scenario import load_scenario
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool, Float64

# real time: run one after the other (with the other real-time process tests), not beside each other
pytestmark = [pytest.mark.slow, pytest.mark.realtime]

TIMEOUT_S = 0.5  # laship.yaml: command_timeout_s


class Probe:
    def __init__(self, h) -> None:  # noqa: ANN001
        self.h = h
        self.gates: dict[str, list[tuple[float, bool]]] = {'a': [], 'b': []}
        self.duty: list[float] = []
        self.states: list[tuple[float, float]] = []
        self.setpoints: list[tuple[float, float]] = []
        now = time.monotonic
        for v in 'ab':
            h.probe.create_subscription(
                Bool,
                f'valve_{v}/gate',
                lambda m, v=v: self.gates[v].append((now(), m.data)),
                rig_qos(100),
            )
        h.probe.create_subscription(
            Float64, 'valve_b/duty_cycle', lambda m: self.duty.append(now()), rig_qos(100)
        )
        h.probe.create_subscription(
            Float64, 'setpoint', lambda m: self.setpoints.append((now(), m.data)), rig_qos(100)
        )
        h.probe.create_subscription(
            JointState,
            'piston/state',
            lambda m: self.states.append((now(), m.position[0])),
            rig_qos(100),
        )

    def spin(self, seconds: float) -> None:
        self.h.spin_for(seconds)

    def wait(
        self,
        condition,
        timeout_s: float,
        what: str,
        children: NodeProcesses,
        skip: tuple[str, ...] = (),
    ) -> None:
        end = time.monotonic() + timeout_s
        while not condition():
            children.check_alive(skip=skip)
            assert time.monotonic() < end, f'{what} within {timeout_s} s'
            self.h.spin_for(0.05)

    def position_since(self, t: float) -> np.ndarray:
        return np.array([x for ts, x in self.states if ts >= t])


def _start(
    tmp_path: Path, ros_domain_id: int, *, step_time_s: float, **plant: float
) -> NodeProcesses:
    scenario = load_scenario('laship_step_10mm')
    nodes = node_parameters(scenario)
    nodes['reference'].update(
        {'reference.step_time_s': step_time_s, 'reference.final_value': 0.075}
    )
    nodes['plant_simulator'].update(plant)
    params = write_params_file(tmp_path / 'params.yaml', nodes)
    env = loopback_environment()
    env['ROS_DOMAIN_ID'] = str(ros_domain_id)
    return NodeProcesses(params, namespace='', env=env, log_dir=tmp_path / 'logs')


def _ended(children: NodeProcesses) -> None:
    children.stop()
    for proc in children.procs.values():
        assert proc.poll() is not None


def test_controller_killed_valves_off_within_the_timeout_then_restarted_loop_closes(
    tmp_path: Path, ros, ros_domain_id: int
) -> None:
    probe = Probe(ros())
    children = _start(tmp_path, ros_domain_id, step_time_s=5.0)
    try:
        probe.wait(
            lambda: (
                len(probe.duty) > 300 and probe.setpoints and any(g for _, g in probe.gates['b'])
            ),
            30.0,
            'the loop runs',
            children,
        )
        reference_start = probe.setpoints[0][
            0
        ]  # the reference republishes every 0.1 s from its start
        probe.spin(1.0)
        assert children.kill('controller') is not None  # SIGKILL: no goodbye
        t_kill = time.monotonic()
        probe.spin(TIMEOUT_S + 1.0)
        t_last = probe.duty[-1]
        assert t_kill - 0.2 < t_last <= t_kill + 0.05
        for v in 'ab':
            edges = probe.gates[v]
            assert edges and edges[-1][1] is False, f'valve {v} left energised: {edges[-3:]}'
            late_on = [t for t, g in edges if g and t > t_last + TIMEOUT_S + 0.1]
            assert late_on == [], f'valve {v} energised after the fail-safe'
        off_since = max(edges_v[-1][0] for edges_v in probe.gates.values())
        assert off_since - t_last <= TIMEOUT_S + 0.2, (
            off_since - t_last
        )  # within the timeout (+ delivery, scheduling)
        assert 'fail-safe' in children.logs['valve_driver'].read_text()
        # the controller dies before the reference's step at 5 s; restarted after it, it tracks the step
        while time.monotonic() < reference_start + 5.3:
            probe.spin(0.1)
        assert probe.setpoints[-1][1] == 0.075
        t_restart = time.monotonic()
        children.start('controller')
        probe.wait(
            lambda: probe.duty and probe.duty[-1] > t_restart,
            30.0,
            'duty commands again',
            children,
        )
        t_back = probe.duty[-1]
        probe.wait(lambda: time.monotonic() > t_back + 4.0, 10.0, '', children)
        final = probe.position_since(time.monotonic() - 0.5)
        assert final.size and np.max(np.abs(final - 0.075)) < 5e-4, final[-5:]
        assert any(g for t, g in probe.gates['a'] + probe.gates['b'] if t > t_back)
    finally:
        _ended(children)


def test_plant_restarted_publishes_from_its_initial_state_and_the_loop_closes_again(
    tmp_path: Path, ros, ros_domain_id: int
) -> None:
    """The controller is stopped with the plant, so nothing moves the new plant before the probe hears it.

    (Chambers initially at ambient pressure: with both valves de-energised the new plant's piston
    stays where it starts, however long the probe takes to discover it.)
    """
    probe = Probe(ros())
    children = _start(
        tmp_path,
        ros_domain_id,
        step_time_s=0.5,
        **{'initial.pressure_a_pa': 101325.0, 'initial.pressure_b_pa': 101325.0},
    )
    try:
        probe.wait(
            lambda: (
                len(probe.states) > 300 and probe.setpoints and probe.setpoints[-1][1] == 0.075
            ),
            30.0,
            'the loop runs and the reference stepped',
            children,
        )
        probe.wait(
            lambda: abs(probe.states[-1][1] - 0.075) < 5e-4,
            15.0,
            f'the piston at the setpoint (at {probe.states[-1][1] if probe.states else None})',
            children,
        )
        assert children.kill('plant_simulator') is not None
        assert children.kill('controller') is not None
        t_kill = time.monotonic()
        probe.spin(1.0)
        assert not [t for t, _ in probe.states if t > t_kill + 0.05]  # dead
        children.start('plant_simulator')
        t_restart = time.monotonic()
        probe.wait(
            lambda: probe.position_since(t_restart).size > 100,
            30.0,
            'the plant publishes again',
            children,
            skip=('controller',),
        )
        again = probe.position_since(t_restart)
        # initial.position_m, not 0.075 where it was killed
        assert np.all(np.abs(again - 0.070) < 1e-5), again[:5]
        children.start('controller')
        t_controller = time.monotonic()
        probe.wait(
            lambda: probe.duty and probe.duty[-1] > t_controller,
            30.0,
            'duty commands again',
            children,
        )
        probe.wait(
            lambda: abs(probe.states[-1][1] - 0.075) < 5e-4,
            20.0,
            'the loop closed again',
            children,
        )
    finally:
        _ended(children)
