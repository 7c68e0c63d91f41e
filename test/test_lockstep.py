"""The whole loop in lockstep.

Deterministic, identical across executors, rigs in namespaces independent, close to simulate.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from pneumatic_rig.analysis.bag import raw_messages
from pneumatic_rig.configuration.params_file import node_parameters
from pneumatic_rig.configuration.scenario import load_scenario
from pneumatic_rig.runtime.graph_runner import run_scenario_graph
from pneumatic_rig.runtime.lockstep import Lockstep
from pneumatic_rig.runtime.run_errors import RigRunError


def _short_step(duration_s: float = 0.6, step_time_s: float = 0.1, final: float = 0.075):  # noqa: ANN202
    scenario = load_scenario('laship_step_10mm')
    nodes = node_parameters(scenario)
    nodes['reference'].update(
        {'reference.step_time_s': step_time_s, 'reference.final_value': final}
    )
    return scenario, nodes, duration_s


def _run(
    tmp: Path,
    name: str,
    rigs: Sequence[tuple[str, Mapping[str, Mapping[str, Any]]]],
    duration: float,
    domain: int,
    executor: str = 'lockstep',
) -> Path:
    bag = tmp / name
    with Lockstep(rigs, bag_path=bag, domain_id=domain, executor=executor) as lockstep:
        stats = lockstep.run(duration)
    assert stats.sim_time_s == pytest.approx(duration)
    return bag


def test_two_runs_record_identicalraw_messages(tmp_path: Path, ros_domain_id: int) -> None:
    _, nodes, duration = _short_step()
    first = raw_messages(_run(tmp_path, 'a', [('', nodes)], duration, ros_domain_id))
    second = raw_messages(_run(tmp_path, 'b', [('', nodes)], duration, ros_domain_id))
    assert set(first) == {
        '/setpoint',
        '/encoder/position',
        '/chamber_a/pressure',
        '/chamber_b/pressure',
        '/supply/pressure',
        '/piston/state',
        '/control_effort',
        '/valve_a/duty_cycle',
        '/valve_b/duty_cycle',
        '/valve_a/gate',
        '/valve_b/gate',
        '/clock',
    }
    assert len(first['/encoder/position']) == round(duration * 1000)
    assert len(first['/valve_b/gate']) > 4
    assert first == second  # value for value, time for time


def test_the_rclpy_events_executor_gives_the_sameraw_messages(
    tmp_path: Path, ros_domain_id: int
) -> None:
    _, nodes, _ = _short_step()
    duration = 0.25
    ours = raw_messages(_run(tmp_path, 'a', [('', nodes)], duration, ros_domain_id, 'lockstep'))
    events = raw_messages(_run(tmp_path, 'b', [('', nodes)], duration, ros_domain_id, 'events'))
    assert ours == events


def test_rigs_in_namespaces_do_not_interfere(tmp_path: Path, ros_domain_id: int) -> None:
    _, nodes, duration = _short_step(duration_s=0.4)
    other = {k: dict(v) for k, v in nodes.items()}
    other['reference']['reference.final_value'] = 0.065  # the other way
    other['plant_simulator']['seed'] = 7
    alone = raw_messages(_run(tmp_path, 'alone', [('/rig1', nodes)], duration, ros_domain_id))
    both = _run(tmp_path, 'both', [('/rig1', nodes), ('/rig2', other)], duration, ros_domain_id)
    rig1 = raw_messages(both / 'rig1')
    rig2 = raw_messages(both / 'rig2')
    # /clock is shared (absolute) and also ticks at rig2's PWM edges; everything else is equal
    assert {k: v for k, v in rig1.items() if k != '/clock'} == {
        k: v for k, v in alone.items() if k != '/clock'
    }
    assert all(topic.startswith(('/rig2/', '/clock')) for topic in rig2)
    assert rig2['/rig2/setpoint'][-1] != rig1['/rig1/setpoint'][-1]


def _wait_for_publishers(lockstep: Lockstep, topic: str, count: int) -> None:
    """Until ``lockstep``'s graph lists ``count`` publishers of ``topic`` (discovery; the
    timeout is generous, no figure)."""
    deadline = time.monotonic() + 30.0
    while lockstep.clock_node.count_publishers(topic) < count:
        assert time.monotonic() < deadline, f'{topic}: not discovered'
        time.sleep(0.02)


def test_a_second_lockstep_run_in_the_domain_fails_the_run_naming_clock(
    ros_domain_id: int,
) -> None:
    """Two `run --in-process` in one domain: each would step its nodes on the other's /clock."""
    _, nodes, duration = _short_step(duration_s=0.4)
    with (
        Lockstep([('/rig1', nodes)], domain_id=ros_domain_id) as first,
        Lockstep([('/rig2', nodes)], domain_id=ros_domain_id),
    ):
        _wait_for_publishers(first, '/clock', 2)
        with pytest.raises(RigRunError) as e:
            first.run(duration)
    assert str(e.value).startswith(
        f"another rig publishes in ROS domain {ros_domain_id} on this run's topics: "
        '/clock (2 publishers, 1 expected); its messages would mix'
    )


def test_a_publisher_that_joins_a_lockstep_run_on_its_topics_stops_it(
    ros_domain_id: int, ros: Callable[..., Any]
) -> None:
    """A `ros2 topic pub` of a setpoint into a running lockstep run: the run stops within the
    next second of sim time, naming the topic, instead of recording a mixed run."""
    from std_msgs.msg import Float64

    _, nodes, _ = _short_step()
    intruder = ros().probe  # a node of another context in this test's domain
    with Lockstep([('/rig1', nodes)], domain_id=ros_domain_id) as lockstep:
        joined: list[object] = []

        def join(sim_time_s: float) -> None:  # the first progress call: at the start
            if not joined:
                joined.append(intruder.create_publisher(Float64, '/rig1/setpoint', 10))
                _wait_for_publishers(lockstep, '/rig1/setpoint', 2)

        with pytest.raises(RigRunError) as e:
            lockstep.run(3.0, progress=join)
    message = str(e.value)
    assert '/rig1/setpoint (2 publishers, 1 expected)' in message
    # the first check after the start: one second of sim time later
    sim_time_s = float(message.partition('at sim time ')[2].partition(' s)')[0])
    assert 0.9 < sim_time_s < 1.1


def test_topics_every_node_shares_and_inputs_from_outside_stop_no_lockstep_run(
    ros_domain_id: int, ros: Callable[..., Any]
) -> None:
    """A node of the run that listens to /rosout, /parameter_events, /diagnostics (published
    by every ROS node, here by one outside the run too) and to a topic only others publish
    (/tf from outside): none is another rig, and the run goes to its end."""
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from rcl_interfaces.msg import Log, ParameterEvent
    from rclpy.context import Context
    from std_msgs.msg import Float64

    _, nodes, duration = _short_step(duration_s=1.5)
    outsider = ros().probe  # a node of another context in this test's domain
    outsider.create_publisher(Float64, '/tf', 10)
    outsider.create_publisher(DiagnosticArray, '/diagnostics', 10)
    types = {
        '/rosout': Log,
        '/parameter_events': ParameterEvent,
        '/diagnostics': DiagnosticArray,
        '/tf': Float64,
    }

    def listening(context: Context) -> list[Any]:
        node = rclpy.create_node('listening', context=context)
        for topic, msgtype in types.items():
            node.create_subscription(msgtype, topic, lambda m: None, 10)
        return [node]

    with Lockstep([('', nodes)], domain_id=ros_domain_id, build_nodes=listening) as lockstep:
        _wait_for_publishers(lockstep, '/tf', 1)  # the outsider's endpoints are known
        stats = lockstep.run(duration)
    assert stats.sim_time_s == pytest.approx(duration)


@pytest.mark.realtime
def test_a_publisher_on_its_topics_stops_an_in_process_wall_clock_run(
    tmp_path: Path, ros_domain_id: int, ros: Callable[..., Any]
) -> None:
    """`run --in-process --realtime` checks for another rig every second of its run too."""
    from pneumatic_rig.nodes.qos import rig_qos
    from std_msgs.msg import Float64

    scenario, _, _ = _short_step()
    scenario.duration_s = 20.0  # ends at the first check that sees the publisher (~1 s)
    ros().probe.create_publisher(Float64, '/setpoint', rig_qos())
    with pytest.raises(RigRunError) as e:
        run_scenario_graph(
            scenario,
            tmp_path,
            realtime=True,
            in_process=True,
            progress=False,
            domain_id=ros_domain_id,
        )
    assert '/setpoint (2 publishers, 1 expected)' in str(e.value)


@pytest.mark.slow
def test_harness_with_our_controller_reproduces_simulate(rig_run) -> None:  # noqa: ANN001
    """laship_step_10mm through the pytest harness (lockstep): steady-state error within 0.05 mm,
    max tracking error within 10 % of simulate's."""
    from pneumatic_rig.analysis.metrics import compute_metrics
    from pneumatic_rig.runtime.simulation import simulate_scenario

    run = rig_run('laship_step_10mm')
    model = compute_metrics(simulate_scenario(load_scenario('laship_step_10mm')))
    assert run.metrics['steady_state_error_m'] == pytest.approx(
        model['steady_state_error_m'], abs=5e-5
    )
    assert run.metrics['max_abs_error_m'] == pytest.approx(model['max_abs_error_m'], rel=0.10)
    assert run.run.air_consumption_kg is not None and run.run.air_consumption_kg > 0.0
    assert np.all(np.diff(run.time) > 0) and run.time[-1] == pytest.approx(15.0, abs=2e-3)
    run.assert_settles(within_s=2.0, tolerance=5e-4).assert_pressures_within(
        min_pa=6.0e5, max_pa=7.2e5
    )


@pytest.mark.slow
def test_run_agrees_with_simulate(tmp_path: Path, ros_domain_id: int) -> None:
    """laship_sine_8mm through `run --in-process`.

    Steady-state error within 0.05 mm, max tracking error within 10 %.
    """
    from pneumatic_rig.analysis.bag import read_bag
    from pneumatic_rig.analysis.metrics import compute_metrics
    from pneumatic_rig.runtime.simulation import simulate_scenario

    scenario = load_scenario('laship_sine_8mm')
    bag = run_scenario_graph(
        scenario,
        tmp_path,
        realtime=False,
        in_process=True,
        progress=False,
        domain_id=ros_domain_id,
    )
    graph = compute_metrics(read_bag(bag))
    model = compute_metrics(simulate_scenario(scenario))
    assert graph['steady_state_error_m'] == pytest.approx(model['steady_state_error_m'], abs=5e-5)
    assert graph['max_abs_error_m'] == pytest.approx(model['max_abs_error_m'], rel=0.10)
    run = read_bag(bag)
    assert run.air_consumption_kg is not None and run.air_consumption_kg > 0.0
    assert np.all(np.diff(run.encoder_position.t) > 0)
