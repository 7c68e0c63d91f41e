"""A dead valve driver releases its valves: the plant and the driver as real-time processes.

Gates are edges only, so a driver killed (SIGKILL, no goodbye) while a valve is energised
left the plant's valve open for good: the plant could not tell a quiet driver from a dead
one. The gate publishers offer DDS liveliness and the plant watches it
(``gate_liveliness_lease_s``): a driver that is stopped (SIGSTOP) or killed loses it and the
plant de-energises its valves and logs it; when the driver goes on (SIGCONT) or a new one
starts, the plant follows the gates again.

A probe node in this process stands in for the controller (duty 1 on valve a, 0 on b,
commanded at ~100 Hz throughout, so the driver's own fail-safe never fires) and watches the
valve a spool opening in ``piston/state`` (joint ``valve_a``). Only the processes the test
started are ended, by PID (:class:`NodeProcesses`). Nothing here is timed: each step waits
(generously, for a loaded 2-core machine) for a state.
"""

from __future__ import annotations

import signal
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from pneumatic_rig.configuration.params_file import node_parameters, write_params_file
from pneumatic_rig.configuration.scenario import load_scenario
from pneumatic_rig.nodes.qos import rig_qos
from pneumatic_rig.runtime.environment import loopback_environment
from pneumatic_rig.runtime.processes import NodeProcesses
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64

# real time: one after the other (with the other real-time process tests), not beside each other
pytestmark = [pytest.mark.slow, pytest.mark.realtime]

WAIT_S = 60.0  # for start-up, discovery and each state: generous, none of them is a figure
OPEN = 0.999  # the spool of valve a energised (its opening, joint valve_a of piston/state)
CLOSED = 0.001


class Controller:
    """The probe: duty 1 on valve a and 0 on valve b, and the valve a opening it hears."""

    def __init__(self, h: Any, children: NodeProcesses) -> None:
        self.h = h
        self.children = children
        self.opening: list[float] = []
        h.probe.create_subscription(
            JointState, 'piston/state', lambda m: self.opening.append(m.position[1]), rig_qos(100)
        )
        self.duty = {
            v: h.probe.create_publisher(Float64, f'valve_{v}/duty_cycle', rig_qos()) for v in 'ab'
        }

    def wait(
        self,
        condition: Callable[[], object],
        what: str,
        skip: tuple[str, ...] = (),
        timeout_s: float = WAIT_S,
    ) -> None:
        """Command both valves every 10 ms until ``condition`` holds, ``timeout_s`` [s] at most."""
        end = time.monotonic() + timeout_s
        while not condition():
            self.children.check_alive(skip=skip)
            assert time.monotonic() < end, f'{what} within {timeout_s} s'
            self.duty['a'].publish(Float64(data=1.0))
            self.duty['b'].publish(Float64(data=0.0))
            self.h.spin_for(0.01)

    def valve_a(self, low: float, high: float) -> Callable[[], bool]:
        """The last few openings heard all within [low, high]."""
        return lambda: len(self.opening) >= 5 and all(low <= x <= high for x in self.opening[-5:])


def _logged_since(log: Path, offset: int, text: str) -> bool:
    return text in log.read_bytes()[offset:].decode(errors='replace')


def test_a_killed_driver_releases_its_valve_and_a_restarted_one_drives_it_again(
    tmp_path: Path,
    ros: Callable[..., Any],
    ros_domain_id: int,
    restart_process: Callable[..., None],
) -> None:
    nodes = node_parameters(load_scenario('laship_step_10mm'))
    params = write_params_file(tmp_path / 'params.yaml', nodes)
    env = loopback_environment()
    env['ROS_DOMAIN_ID'] = str(ros_domain_id)
    children = NodeProcesses(
        params,
        namespace='',
        env=env,
        log_dir=tmp_path / 'logs',
        names=('plant_simulator', 'valve_driver'),
    )
    plant_log = children.logs['plant_simulator']
    dead = ('valve_driver',)
    try:
        probe = Controller(ros(), children)
        probe.wait(probe.valve_a(OPEN, 1.0), 'valve a energised')

        # stopped: the driver's process does not run, its liveliness lapses
        offset = plant_log.stat().st_size
        assert children.kill('valve_driver', signal.SIGSTOP, timeout_s=0.0) is None
        probe.wait(probe.valve_a(0.0, CLOSED), 'valve a released while the driver is stopped')
        probe.wait(
            lambda: _logged_since(plant_log, offset, 'valve_a/gate: no publisher alive'),
            'the plant logs it',
        )
        children.kill('valve_driver', signal.SIGCONT, timeout_s=0.0)
        probe.wait(probe.valve_a(OPEN, 1.0), 'valve a energised again after SIGCONT')

        # killed: no goodbye, and nobody left to fail safe
        offset = plant_log.stat().st_size
        assert children.kill('valve_driver') is not None
        probe.wait(probe.valve_a(0.0, CLOSED), 'valve a released after the kill', dead)
        probe.wait(
            lambda: _logged_since(plant_log, offset, 'valve_a/gate: no publisher alive'),
            'the plant logs it',
            dead,
        )
        probe.h.spin_for(1.0)
        assert probe.valve_a(0.0, CLOSED)(), 'valve a opened again with no driver'
        text = plant_log.read_bytes()[offset:].decode(errors='replace')
        assert text.count('valve_a/gate: no publisher alive') == 1, text  # logged once

        # restarted: the gates are followed again
        restart_process(
            children,
            'valve_driver',
            probe.h.probe,
            lambda timeout_s: probe.wait(
                probe.valve_a(OPEN, 1.0), 'valve a energised by the new driver', (), timeout_s
            ),
            WAIT_S,
        )
        codes = children.stop(timeout_s=30.0)
        assert codes == dict.fromkeys(children.procs, 0), codes
    finally:
        children.stop()
