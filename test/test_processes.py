"""The four nodes as separate processes in real time (as ros2 run starts them); the loop closes.

Only what holds on any machine is asserted: every node ran as its own process, exited with 0
and left nothing behind, the encoder, duty and gate streams were recorded, and the loop closed
(the final position). Rates and latencies depend on the machine:
bench/bench_realtime_latency.py reports them (encoder rate, controller samples against the
expected ones, gate timing).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
from pneumatic_rig.analysis.bag import read_bag
from pneumatic_rig.configuration.scenario import load_scenario
from pneumatic_rig.runtime import graph_runner, processes

#: wall-clock runs of several processes: `make test` runs them alone, after the parallel part
pytestmark = pytest.mark.realtime


@pytest.mark.slow
def test_separate_processes_close_the_loop_in_real_time(
    tmp_path: Path, ros_domain_id: int, monkeypatch: pytest.MonkeyPatch
) -> None:
    scenario = load_scenario('laship_step_10mm')
    scenario.duration_s = 6.0  # from discovery: the step at 0.5 s, then the loop settles
    scenario.nodes['reference'].update(
        {'reference.step_time_s': 0.5, 'reference.final_value': 0.075}
    )
    started: list[processes.NodeProcesses] = []
    original = processes.NodeProcesses.__init__

    def spy(self, *args, **kwargs):  # noqa: ANN001, ANN002, ANN003, ANN202
        started.append(self)
        original(self, *args, **kwargs)

    monkeypatch.setattr(processes.NodeProcesses, '__init__', spy)
    bag = graph_runner.run_scenario_graph(
        scenario,
        tmp_path,
        realtime=True,
        in_process=False,
        progress=False,
        namespace='/rt',
        domain_id=ros_domain_id,
        startup_timeout_s=60.0,  # generous for a loaded 2-core machine: not a figure
    )
    run = read_bag(bag, namespace='/rt')
    # every node ran as its own process and none is left behind
    procs = {name: proc for group in started for name, proc in group.procs.items()}
    assert sum(len(group.procs) for group in started) == 4  # one process each
    assert set(procs) == {'plant_simulator', 'valve_driver', 'controller', 'reference'}
    for name, proc in procs.items():
        assert proc.poll() == 0, (name, proc.poll())  # SIGINT: a clean exit
        with pytest.raises(ProcessLookupError):
            os.kill(proc.pid, 0)
    # each stream was recorded; how many messages a second is bench_realtime_latency's figure
    assert len(run.encoder_position.t) > 0 and len(run.duty_b.t) > 0 and len(run.gate_b.t) > 0
    final = run.piston_position.y[run.piston_position.t > run.piston_position.t[-1] - 0.5]
    assert np.max(np.abs(final - 0.075)) < 5e-4, final[-5:]
