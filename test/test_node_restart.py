"""Node death and restart: the four nodes as separate real-time processes, one killed by its PID.

* controller killed: the valve driver's fail-safe fires (logged after the kill) and both
  valves end de-energised and stay so; controller restarted: the loop closes again (it
  tracks a step the reference made while the controller was dead);
* plant killed and restarted: it publishes from its initial state and the loop closes again.

A node whose middleware shutdown hangs (seen in rcl's node destruction after a peer was
killed, on a loaded machine) ends after ``SHUTDOWN_GRACE_S`` with its stacks and exit status 1.

A probe node in this process listens to the gates, ``valve_b/duty_cycle``, ``setpoint`` and
``piston/state``. Only the processes the test started are ended, by PID
(:class:`NodeProcesses`); the ones running at the end must exit with 0 on SIGINT.

Nothing here is timed: every step waits (generously, for a loaded 2-core machine) for a
condition, and how soon the fail-safe fires after the last duty command is a figure of
bench/bench_realtime_latency.py (``failsafe``).
"""

from __future__ import annotations

import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from pneumatic_rig.configuration.params_file import node_parameters, write_params_file
from pneumatic_rig.configuration.scenario import load_scenario
from pneumatic_rig.nodes.qos import rig_qos
from pneumatic_rig.runtime.environment import loopback_environment
from pneumatic_rig.runtime.processes import NodeProcesses
from rcl_interfaces.srv import SetParameters
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool, Float64

# real time: one after the other (with the other real-time process tests), not beside each other
pytestmark = [pytest.mark.slow, pytest.mark.realtime]

WAIT_S = 60.0  # for start-up, discovery and the loop: generous, none of them is a figure
BAND_M = 5e-4  # the loop closed: every position of the last SETTLED_S within this of the setpoint
SETTLED_S = 0.5
INITIAL_M = (
    0.070  # laship_step_10mm: the plant's initial position and the reference before its step
)
FINAL_M = 0.075


class Probe:
    def __init__(self, h: Any) -> None:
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
        condition: Callable[[], object],
        what: str,
        children: NodeProcesses,
        skip: tuple[str, ...] = (),
        timeout_s: float = WAIT_S,
    ) -> None:
        end = time.monotonic() + timeout_s
        while not condition():
            children.check_alive(skip=skip)
            assert time.monotonic() < end, (
                f'{what} within {timeout_s} s\n{self.rig_state(children)}'
            )
            self.h.spin_for(0.05)

    def restart_controller(
        self, children: NodeProcesses, restart_process: Callable[..., None]
    ) -> float:
        """Start the killed controller again and wait for its duty commands; when [s]."""
        t_restart = time.monotonic()
        restart_process(
            children,
            'controller',
            self.h.probe,
            lambda timeout_s: self.wait(
                lambda: self.duty and self.duty[-1] > t_restart,
                'duty commands',
                children,
                timeout_s=timeout_s,
            ),
            WAIT_S,
        )
        return t_restart

    def rig_state(self, children: NodeProcesses) -> str:
        """What a failed wait saw: the loop topics' endpoints as this process's graph knows
        them, how much the probe heard, and the end of every node's log (a restarted node the
        middleware never connected shows up here: its endpoints discovered, nothing heard)."""
        lines = [
            f'probe heard: {len(self.duty)} duty, {len(self.states)} states, '
            f'{len(self.setpoints)} setpoints'
        ]
        node = self.h.probe
        for topic in ('setpoint', 'encoder/position', 'valve_b/duty_cycle', 'valve_b/gate'):
            publishers = [i.node_name for i in node.get_publishers_info_by_topic(topic)]
            readers = [i.node_name for i in node.get_subscriptions_info_by_topic(topic)]
            lines.append(f'{topic}: publishers {publishers}, subscriptions {readers}')
        for name, log in children.logs.items():
            tail = log.read_text(errors='replace').splitlines()[-4:] if log.exists() else []
            lines.append(f'{name} (exit code {children.procs[name].poll()}):')
            lines.extend(f'  {line[:200]}' for line in tail)
        return '\n'.join(lines)

    def position_since(self, t: float) -> np.ndarray:
        return np.array([x for ts, x in self.states if ts >= t])

    def settled_at(self, target: float) -> bool:
        """Every position heard in the last SETTLED_S (one at least) within BAND_M of target."""
        if not self.states:
            return False
        recent = self.position_since(self.states[-1][0] - SETTLED_S)
        return bool(recent.size) and bool(np.all(np.abs(recent - target) < BAND_M))

    def quiet(self, seconds: float) -> bool:
        """Spin ``seconds``; True if no piston state came meanwhile (the plant is silent)."""
        before = len(self.states)
        self.spin(seconds)
        return len(self.states) == before

    def set_parameters(
        self,
        node: str,
        values: dict[str, float],
        children: NodeProcesses,
        skip: tuple[str, ...] = (),
    ) -> None:
        """Set ``node``'s parameters through its service (the request sent again if no reply)."""
        client = self.h.probe.create_client(SetParameters, f'/{node}/set_parameters')
        request = SetParameters.Request()
        request.parameters = [
            Parameter(name, value=value).to_parameter_msg() for name, value in values.items()
        ]
        self.wait(client.service_is_ready, f'the {node} parameter service', children, skip)
        end = time.monotonic() + WAIT_S
        while True:
            future = client.call_async(request)
            retry = time.monotonic() + 5.0
            while not future.done() and time.monotonic() < retry:
                children.check_alive(skip=skip)
                self.h.spin_for(0.05)
            if future.done():
                results = future.result().results
                assert all(r.successful for r in results), [r.reason for r in results]
                return
            assert time.monotonic() < end, f'no reply from /{node}/set_parameters'


def _start(
    tmp_path: Path, ros_domain_id: int, *, step_time_s: float, **plant: float
) -> NodeProcesses:
    scenario = load_scenario('laship_step_10mm')
    nodes = node_parameters(scenario)
    nodes['reference'].update(
        {'reference.step_time_s': step_time_s, 'reference.final_value': FINAL_M}
    )
    nodes['plant_simulator'].update(plant)
    params = write_params_file(tmp_path / 'params.yaml', nodes)
    env = loopback_environment()
    env['ROS_DOMAIN_ID'] = str(ros_domain_id)
    return NodeProcesses(params, namespace='', env=env, log_dir=tmp_path / 'logs')


def _failsafe_logged_since(log: Path, offset: int) -> bool:
    """The valve driver's log from byte ``offset`` on ends in a fail-safe (not re-armed since)."""
    text = log.read_bytes()[offset:].decode(errors='replace')
    return text.rfind('fail-safe:') > text.rfind('valves re-armed')


def _stopped_cleanly(children: NodeProcesses) -> None:
    """SIGINT to every node still running: each exits with 0 (waited for generously)."""
    codes = children.stop(timeout_s=30.0)
    logs = {name: log.read_text(errors='replace') for name, log in children.logs.items()}
    # Fast DDS's own bug (README): rcl's node destruction hanging after a peer was killed;
    # the node then ends as designed, exit 1 with the hang's stack (shutdown_deadline, tested
    # on its own above). Reported, not taken for a clean exit or for a failure of ours.
    hung = [
        name
        for name, code in codes.items()
        if code == 1 and 'Timeout' in logs[name] and 'in destroy_node' in logs[name]
    ]
    if hung:  # (a warning would be an error here: pytest.ini's filterwarnings)
        print(f'middleware shutdown hang (exit 1 with its stack): {hung}')
    tails = {name: logs[name].splitlines()[-12:] for name in codes if codes[name] != 0}
    expected = {name: 1 if name in hung else 0 for name in children.procs}
    assert codes == expected, (codes, tails)


def _ended(children: NodeProcesses) -> None:
    children.stop()
    for proc in children.procs.values():
        assert proc.poll() is not None


def test_controller_killed_the_valves_fail_safe_then_restarted_the_loop_closes(
    tmp_path: Path,
    ros: Callable[..., Any],
    ros_domain_id: int,
    restart_process: Callable[..., None],
) -> None:
    probe = Probe(ros())
    # the reference holds INITIAL_M (its step is an hour away) until the test moves the step
    children = _start(tmp_path, ros_domain_id, step_time_s=3600.0)
    log = children.logs['valve_driver']
    dead = ('controller',)
    try:
        probe.wait(
            lambda: (
                len(probe.duty) > 300 and probe.setpoints and any(g for _, g in probe.gates['b'])
            ),
            'the loop runs',
            children,
        )
        probe.spin(1.0)
        offset = log.stat().st_size  # a fail-safe before this (the start-up's) does not count
        assert children.kill('controller') is not None  # SIGKILL: no goodbye
        # the fail-safe fires (how soon after the last duty command: bench_realtime_latency)
        probe.wait(
            lambda: (
                _failsafe_logged_since(log, offset)
                and all(edges and edges[-1][1] is False for edges in probe.gates.values())
            ),
            'the fail-safe logged after the kill, both valves de-energised',
            children,
            dead,
        )
        heard = {v: len(edges) for v, edges in probe.gates.items()}
        # a step the restarted controller has to track, made while it is dead
        probe.set_parameters('reference', {'reference.step_time_s': 0.0}, children, dead)
        probe.wait(lambda: probe.setpoints[-1][1] == FINAL_M, 'the new setpoint', children, dead)
        probe.spin(1.0)
        for v, edges in probe.gates.items():
            assert not any(g for _, g in edges[heard[v] :]), (
                f'valve {v} energised after the fail-safe: {edges[heard[v] :]}'
            )
        assert probe.states and abs(probe.states[-1][1] - FINAL_M) > BAND_M  # nothing moved it
        t_restart = probe.restart_controller(children, restart_process)
        probe.wait(lambda: probe.settled_at(FINAL_M), 'the loop closed on the new step', children)
        assert any(g for t, g in probe.gates['a'] + probe.gates['b'] if t > t_restart)
        _stopped_cleanly(children)
    finally:
        _ended(children)


def test_plant_restarted_publishes_from_its_initial_state_and_the_loop_closes_again(
    tmp_path: Path,
    ros: Callable[..., Any],
    ros_domain_id: int,
    restart_process: Callable[..., None],
) -> None:
    """The controller is stopped with the plant: nothing moves the new plant before it is heard.

    (Chambers initially at ambient pressure: with both valves de-energised -- the fail-safe
    fired before the new plant starts -- its piston stays where it starts, however long the
    probe takes to discover it.)
    """
    probe = Probe(ros())
    children = _start(
        tmp_path,
        ros_domain_id,
        step_time_s=0.5,
        **{'initial.pressure_a_pa': 101325.0, 'initial.pressure_b_pa': 101325.0},
    )
    log = children.logs['valve_driver']
    dead = ('plant_simulator', 'controller')
    try:
        probe.wait(
            lambda: (
                len(probe.states) > 300 and probe.setpoints and probe.setpoints[-1][1] == FINAL_M
            ),
            'the loop runs and the reference stepped',
            children,
        )
        probe.wait(lambda: probe.settled_at(FINAL_M), 'the piston at the setpoint', children)
        offset = log.stat().st_size
        assert children.kill('plant_simulator') is not None
        assert children.kill('controller') is not None
        # dead: its stream stops once what was on its way has arrived
        probe.wait(lambda: probe.quiet(0.5), 'the piston states stop', children, dead)
        probe.wait(lambda: _failsafe_logged_since(log, offset), 'the fail-safe', children, dead)
        heard = len(probe.states)
        restart_process(
            children,
            'plant_simulator',
            probe.h.probe,
            lambda timeout_s: probe.wait(
                lambda: len(probe.states) - heard > 100,
                'the plant publishes again',
                children,
                ('controller',),
                timeout_s,
            ),
            WAIT_S,
        )
        again = np.array([x for _, x in probe.states[heard:]])
        # initial.position_m, not FINAL_M where it was killed
        assert np.all(np.abs(again - INITIAL_M) < 1e-5), again[:5]
        probe.restart_controller(children, restart_process)
        probe.wait(lambda: probe.settled_at(FINAL_M), 'the loop closed again', children)
        _stopped_cleanly(children)
    finally:
        _ended(children)


# A rig node whose destruction hangs as rcl's was seen to: in a C call that holds the
# interpreter's lock (``ctypes.PyDLL`` keeps it). It asks for its own SIGINT once spinning.
_HANGING_NODE = """
import ctypes, os, signal, sys
from pneumatic_rig.nodes import common, registry
from pneumatic_rig.nodes.reference import Reference

class HangingReference(Reference):
    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.create_timer(0.2, lambda: os.kill(os.getpid(), signal.SIGINT))

    def destroy_node(self):
        ctypes.PyDLL(None).sleep(600)

common.SHUTDOWN_GRACE_S = 1.0
"""
_RUNNERS = {
    'run_node': "raise SystemExit(common.run_node(HangingReference, 'reference', sys.argv))",
    'compose_main': (
        "registry.NODE_CLASSES['reference'] = HangingReference\n"
        'from pneumatic_rig.runtime.processes import compose_main\n'
        "raise SystemExit(compose_main(['reference@/', *sys.argv[1:]]))"
    ),
}


@pytest.mark.parametrize('runner', sorted(_RUNNERS))
def test_a_node_whose_shutdown_hangs_in_the_middleware_ends_with_its_stacks_and_1(
    runner: str, tmp_path: Path, ros_domain_id: int
) -> None:
    """A node's ``main()`` (``run_node``) and the group runner (``compose_main``, several
    nodes in one process): the hung destruction ends after the grace with exit status 1 and
    the stack of the hang."""
    params = write_params_file(
        tmp_path / 'params.yaml', node_parameters(load_scenario('laship_step_10mm'))
    )
    env = loopback_environment()
    env['ROS_DOMAIN_ID'] = str(ros_domain_id)
    done = subprocess.run(
        [sys.executable, '-c', _HANGING_NODE + _RUNNERS[runner]]
        + ['--ros-args', '--params-file', str(params)],
        capture_output=True,
        text=True,
        timeout=120,
        env=env,
        stdin=subprocess.DEVNULL,
    )
    assert done.returncode == 1, done
    assert 'Timeout' in done.stderr and 'in destroy_node' in done.stderr, done.stderr
    assert f'in {runner}' in done.stderr, done.stderr
