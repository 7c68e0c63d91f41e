"""The four nodes as separate processes (as ros2 run starts them) run a scenario as simulate does.

Every node runs as its own process, exits with 0 and leaves nothing behind, and the run
starts as `simulate`'s: at t = 0, the plant in its initial state.

`pneumatic-rig run` (no ``--in-process``) starts the four nodes as processes with
``wait_for_start``: the plant holds its initial state and the reference is silent until the
whole loop is matched and the run's ``start`` is sent. Before that start existed the plant
integrated from its own process start while the others came up, the de-energised valves
vented both chambers, and the bag began seconds late with the piston 59 mm off (overshoot
32.5 % against 4.3 %). These tests hold a processes run to what the middleware-free loop
gives for the same scenario (docs/METRICS.md): a step's maximum error within 10 % and its
overshoot within 1 percentage point, a sine's RMS error within 10 % and its largest error
within the rig's measured tracking error (the peak of its stick-slip cycles is a figure of the
run's timing), chamber pressures within 0.1 bar (after the start-up,
:data:`STARTUP_S`), and the steady-state error within the paper's bound (the scenario file's
``paper.steady_state_error_m``, 0.3 mm), as `simulate`'s is. The in-process graph gives
`simulate`'s run message for message; a processes run has real transport latency and jitter,
so its trajectory is another of the same physics, and after the step the piston sticks
(LASHIP's static friction, 85 N) wherever its last slip ends: measured 6 um off in `simulate`,
6 to 125 um in runs of separate processes. Where it sticks is a figure of the run's timing,
so it is held to the bound the paper states for the rig, not to `simulate`'s point (a
documented difference, docs/ARCHITECTURE.md). `run --in-process --realtime` (the nodes on
one executor in this process, on the wall clock) is held to the same figures. Nothing here
depends on how fast the machine is: the runs are on the wall clock, and what is compared is
the physics of the run.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import numpy as np
import pytest
from pneumatic_rig.analysis.bag import read_bag
from pneumatic_rig.analysis.metrics import compute_metrics
from pneumatic_rig.analysis.run_data import RunData
from pneumatic_rig.configuration.scenario import Scenario, load_scenario
from pneumatic_rig.runtime import graph_runner, processes
from pneumatic_rig.runtime.simulation import simulate_scenario

#: wall-clock runs of several processes: `make test` runs them alone, after the parallel part
pytestmark = pytest.mark.realtime

#: scenario -> duration [s]: the step at 3 s and 5 s of settling; half the 20 s sine period
DURATIONS_S = {'laship_step_10mm': 8.0, 'laship_sine_8mm': 10.0}
BAR_PA = 1.0e5
#: The rig's own tracking error of the sine [m], its loop with a real loop's timing (Locateli
#: Fig. 12: "as low as 0.7 mm for the experimental responses and 0.4 mm for the theoretical
#: ones"): a wall-clock run's largest error of a tracking run is held to it
RIG_TRACKING_ERROR_M = 7.0e-4
#: pressure means compared over windows this long [s] (a PWM period is 33 ms: the windows
#: average the valves' ripple, whose phase a wall-clock run shifts by its scheduling jitter)
WINDOW_S = 0.5
#: Chamber pressures are compared from this time on [s]: until the valve driver's first duty
#: command both chambers vent, and how long that takes after the start is the loop's latency
#: through four processes (with one core busy, minima 0.10-0.17 bar lower within the first
#: 0.1 s in 3 of 8 runs of the sine, 0.015 bar at most from 0.5 s on; the latency is
#: bench/bench_realtime_latency.py's figure)
STARTUP_S = 0.5


def _since(run: RunData, name: str, t_s: float) -> tuple[np.ndarray, np.ndarray]:
    """The samples of ``name`` from ``t_s`` [s] after the run's start: times [s], values."""
    series = getattr(run, name)
    t = series.t - run.start_time_s()
    return t[t >= t_s], series.y[t >= t_s]


def _window_means(run: RunData, name: str, duration_s: float) -> np.ndarray:
    t, y = _since(run, name, STARTUP_S)
    edges = np.arange(STARTUP_S, duration_s - WINDOW_S / 2, WINDOW_S)
    return np.array([np.mean(y[(t >= a) & (t < a + WINDOW_S)]) for a in edges])


def _assert_agrees(name: str, scenario: Scenario, simulated: RunData, recorded: RunData) -> None:
    """A wall-clock run's figures against `simulate`'s (the module docstring)."""
    sim, rec = compute_metrics(simulated), compute_metrics(recorded)
    if sim['overshoot_percent'] is None:
        # a tracking run (the sine): its error is a stick-slip sawtooth (the piston stuck while
        # the setpoint moves on, then a slip), and when each slip comes moves with the loop's
        # timing. The sawtooth as a whole, its RMS error, within 10 % (0.198 mm in simulate;
        # 17 runs of separate processes, quiet, with one core busy or another test run beside:
        # -1.7 to +3.9 %; a P gain 20 % off moves it by -16 to +24 % in simulate); its highest
        # peak (0.357 mm in simulate, 0.345 to 0.464 mm in those runs) is a figure of the run's
        # timing, held to the rig's own, RIG_TRACKING_ERROR_M
        assert abs(rec['rms_error_m'] - sim['rms_error_m']) <= 0.1 * sim['rms_error_m'], (
            rec['rms_error_m'],
            sim['rms_error_m'],
        )
        assert rec['max_abs_error_m'] <= RIG_TRACKING_ERROR_M, rec['max_abs_error_m']
    else:  # a step: its largest error is the step
        tolerance = 0.1 * sim['max_abs_error_m']
        assert abs(rec['max_abs_error_m'] - sim['max_abs_error_m']) <= tolerance
    bound = scenario.paper.get('steady_state_error_m', {}).get('max')
    if sim['steady_state_error_m'] is not None:
        assert bound is not None, f'{name} has no paper.steady_state_error_m bound'
        assert sim['steady_state_error_m'] <= bound
        assert rec['steady_state_error_m'] <= bound, (rec['steady_state_error_m'], bound)
    if sim['overshoot_percent'] is not None:
        assert abs(rec['overshoot_percent'] - sim['overshoot_percent']) <= 1.0
    for chamber in ('pressure_a', 'pressure_b'):
        (_, run_y), (_, sim_y) = (_since(r, chamber, STARTUP_S) for r in (recorded, simulated))
        assert abs(np.min(run_y) - np.min(sim_y)) <= 0.1 * BAR_PA, (chamber, 'min')
        assert abs(np.max(run_y) - np.max(sim_y)) <= 0.1 * BAR_PA, (chamber, 'max')
        difference = _window_means(recorded, chamber, scenario.duration_s) - _window_means(
            simulated, chamber, scenario.duration_s
        )
        assert np.max(np.abs(difference)) <= 0.1 * BAR_PA, (chamber, difference / BAR_PA)


@pytest.mark.slow
@pytest.mark.parametrize('name', sorted(DURATIONS_S))
def test_separate_processes_agree_with_simulate(
    name: str, tmp_path: Path, ros_domain_id: int, monkeypatch: pytest.MonkeyPatch
) -> None:
    scenario = load_scenario(name)
    scenario.duration_s = DURATIONS_S[name]
    simulated = simulate_scenario(scenario)
    started: list[processes.NodeProcesses] = []
    original = processes.NodeProcesses.__init__

    def spy(self, *args, **kwargs):  # noqa: ANN001, ANN002, ANN003, ANN202 - a pass-through
        started.append(self)
        original(self, *args, **kwargs)

    monkeypatch.setattr(processes.NodeProcesses, '__init__', spy)
    bag = graph_runner.run_scenario_graph(
        scenario,
        tmp_path,
        realtime=True,
        in_process=False,
        progress=False,
        namespace='/rt',  # a namespaced rig: the start and every topic under it
        domain_id=ros_domain_id,
        startup_timeout_s=60.0,  # generous for a loaded 2-core machine: not a figure
    )
    recorded = read_bag(bag, namespace='/rt')
    # every node ran as its own process, exited cleanly on SIGINT, and none is left behind
    procs = {name: proc for group in started for name, proc in group.procs.items()}
    assert sum(len(group.procs) for group in started) == 4
    assert set(procs) == {'plant_simulator', 'valve_driver', 'controller', 'reference'}
    for node, proc in procs.items():
        assert proc.poll() == 0, (node, proc.poll())
        with pytest.raises(ProcessLookupError):
            os.kill(proc.pid, 0)
    # the bag covers the scenario from its start: the first samples are the initial state
    x0 = scenario.nodes['plant_simulator']['initial.position_m']
    assert abs(recorded.piston_position.y[0] - x0) < 1e-6
    # nothing from before the start (the held state taken late) or after the end: the samples'
    # own times span at most the scenario's duration
    assert recorded.duration_s() <= scenario.duration_s
    p0 = simulated.pressure_a.y[0]
    assert abs(recorded.pressure_a.y[0] - p0) < 0.01 * BAR_PA
    # the step is not before the scenario's step time: the setpoint changes no earlier (its
    # bag time is when the recorder took it, later by the transport), and the loop holds the
    # initial position until then (at its end: on a busy machine the first duty command can
    # come late enough for the vented chambers to let the piston move at the start)
    if name == 'laship_step_10mm':
        setpoint_t = recorded.setpoint.t - recorded.start_time_s()
        changes = setpoint_t[1:][np.diff(recorded.setpoint.y) != 0]
        step_s = scenario.nodes['reference']['reference.step_time_s']
        assert changes[0] >= step_s - 0.002
        x = recorded.piston_position
        t = x.t - recorded.start_time_s()
        holding = x.y[(t > step_s - 0.5) & (t < step_s)]
        assert np.max(np.abs(holding - x0)) < 2e-4
    _assert_agrees(name, scenario, simulated, recorded)


@pytest.mark.slow
def test_an_in_process_wall_clock_run_agrees_with_simulate(
    tmp_path: Path, ros_domain_id: int
) -> None:
    """`run --in-process --realtime`: the four nodes on one executor in this process, on the
    wall clock. Its valve driver is in the plant's DDS participant, where Fast DDS keeps no
    AUTOMATIC liveliness: the plant took the step's saturated duty (no gate edge for longer
    than the lease) for a dead driver and de-energised both valves (steady-state error
    32.9 mm, chambers at ambient) until it told a driver in its own process apart."""
    name = 'laship_step_10mm'
    scenario = load_scenario(name)
    scenario.duration_s = DURATIONS_S[name]
    simulated = simulate_scenario(scenario)
    bag = graph_runner.run_scenario_graph(
        scenario,
        tmp_path,
        realtime=True,
        in_process=True,
        progress=False,
        domain_id=ros_domain_id,
    )
    _assert_agrees(name, scenario, simulated, read_bag(bag))


def _run_step(
    tmp_path: Path,
    domain_id: int,
    controller: list[str] | None,
    *,
    name: str = 'laship_step_10mm',
    **options: float,
) -> None:
    """2 s of scenario ``name`` in processes with the executable ``controller`` (None: ours)."""
    processes.run_processes(
        load_scenario(name).nodes,
        tmp_path / 'run',
        duration_s=2.0,
        log_dir=tmp_path / 'logs',
        domain_id=domain_id,
        controller=controller,
        **options,
    )


def test_a_force_mode_run_starts_with_its_controller_on_the_chamber_pressures(
    tmp_path: Path, rig_domain_id: int
) -> None:
    """A force-mode controller subscribes to the chamber pressures, not the encoder: the start
    waited for a second encoder subscription that never came ('did not come up')."""
    # the timeout is generous for a loaded 2-core machine: not a figure
    _run_step(tmp_path, rig_domain_id, None, name='ipa_force_multistep', startup_timeout_s=30.0)
    run = read_bag(tmp_path / 'run')
    assert len(run.duty_a) > 0 and len(run.pressure_a) > 0 and len(run.pressure_b) > 0


def test_a_controller_that_exits_fails_the_run_naming_it_and_its_log(
    tmp_path: Path, rig_domain_id: int, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A user's controller executable that dies at once: the run ends with a RigRunError that
    names it, its exit code and its log, and the rig's node processes are stopped."""
    started: list[processes.NodeProcesses] = []

    class Noted(processes.NodeProcesses):
        def __init__(self, *args, **kwargs) -> None:  # noqa: ANN002, ANN003
            super().__init__(*args, **kwargs)
            started.append(self)

    monkeypatch.setattr(processes, 'NodeProcesses', Noted)
    with pytest.raises(processes.RigRunError, match='the controller exited with code 3') as e:
        _run_step(tmp_path, rig_domain_id, [sys.executable, '-c', 'import sys; sys.exit(3)'])
    assert str(tmp_path / 'logs' / 'controller.log') in str(e.value)
    assert len(started) == 1 and len(started[0].procs) == 3
    assert all(proc.poll() is not None for proc in started[0].procs.values())


#: A user's controller whose duty commands are best effort: the rig's reliable subscriptions
#: (the valve driver's, the recorder's) refuse them
BEST_EFFORT_CONTROLLER = """
import rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64

rclpy.init()
node = rclpy.create_node('my_controller')
node.create_subscription(Float64, 'setpoint', lambda m: None, 10)
node.create_subscription(JointState, 'encoder/position', lambda m: None, 10)
qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT)
duty = [node.create_publisher(Float64, f'valve_{v}/duty_cycle', qos) for v in 'ab']
node.create_timer(0.01, lambda: [p.publish(Float64(data=0.5)) for p in duty])
rclpy.spin(node)
"""


def test_a_node_that_refuses_its_commanders_qos_fails_the_start_naming_node_topic_and_why(
    tmp_path: Path, rig_domain_id: int
) -> None:
    """The graph lists every endpoint of the loop, but the valve driver has matched no
    publisher of its duty commands (best effort against its reliable subscription): the run
    does not start (its valves would never open), and fails as soon as the node reports it,
    naming the node as it reports itself on /diagnostics, the topic, the publisher and the
    policy, not after the start-up timeout."""
    script = tmp_path / 'my_controller.py'
    script.write_text(BEST_EFFORT_CONTROLLER, encoding='utf-8')
    with pytest.raises(processes.RigRunError, match='refuses the QoS') as e:
        # the timeout is long enough for the nodes' first statuses on a loaded machine (no
        # figure): without the QoS check the run would fail with 'did not come up' after it
        _run_step(tmp_path, rig_domain_id, [sys.executable, str(script)], startup_timeout_s=30.0)
    refused = str(e.value).partition('): ')[2].partition(' (logs in')[0].split(', ')
    why = '/my_controller: ERROR: Best effort publisher and reliable subscription'
    # both inputs, or the one whose publisher the graph listed first (the check fails the
    # start on the first it can tell)
    assert refused and set(refused) <= {
        f'valve_driver on /valve_a/duty_cycle: {why}',
        f'valve_driver on /valve_b/duty_cycle: {why}',
    }, refused


def test_sigterm_to_a_run_stops_its_node_processes(tmp_path: Path, rig_domain_id: int) -> None:
    """``pneumatic-rig run`` ended by SIGTERM (a CI job cancelled, ``kill PID``): it stops the
    nodes it started and exits 143 (they ran on under PID 1 and fed later runs)."""
    import subprocess
    import time

    import psutil
    from pneumatic_rig.runtime.environment import loopback_environment

    command = [sys.executable, '-m', 'pneumatic_rig.cli.main', 'run', 'laship_step_10mm']
    command += ['--out', str(tmp_path / 'out'), '--domain-id', str(rig_domain_id), '--quiet']
    run = subprocess.Popen(command, env=loopback_environment(), stdin=subprocess.DEVNULL)
    nodes: list[psutil.Process] = []
    try:
        deadline = time.monotonic() + 120.0  # start-up on a loaded machine: not a figure
        while len(nodes) < 4:
            assert time.monotonic() < deadline and run.poll() is None, 'the nodes never started'
            nodes = psutil.Process(run.pid).children(recursive=True)
            time.sleep(0.2)
        run.terminate()
        assert run.wait(timeout=120) == 143
        _, alive = psutil.wait_procs(nodes, timeout=30)
        assert alive == [], alive
    finally:  # only what this test started: the run, and the nodes it had started
        for proc in nodes:
            if proc.is_running():
                proc.kill()
        if run.poll() is None:
            run.kill()
