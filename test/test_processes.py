"""The four nodes as separate processes in real time (as ros2 run starts them); the loop closes."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
from pneumatic_rig.tools import graph_runner
from pneumatic_rig.tools.bag import read_bag
from pneumatic_rig.tools.scenario import load_scenario

#: wall-clock runs of several processes: `make test` runs them alone, after the parallel part
pytestmark = pytest.mark.realtime


@pytest.mark.slow
def test_separate_processes_close_the_loop_in_real_time(
    tmp_path: Path, ros_domain_id: int, monkeypatch: pytest.MonkeyPatch
) -> None:
    scenario = load_scenario('laship_step_10mm')
    scenario.duration_s = 4.0
    scenario.nodes['reference'].update(
        {'reference.step_time_s': 0.5, 'reference.final_value': 0.075}
    )
    started: list[graph_runner.NodeProcesses] = []
    original = graph_runner.NodeProcesses.__init__

    def spy(self, *args, **kwargs):  # noqa: ANN001, ANN002, ANN003, ANN202
        started.append(self)
        original(self, *args, **kwargs)

    monkeypatch.setattr(graph_runner.NodeProcesses, '__init__', spy)
    bag = graph_runner.run_scenario_graph(
        scenario,
        tmp_path,
        realtime=True,
        in_process=False,
        progress=False,
        namespace='/rt',
        domain_id=ros_domain_id,
    )
    run = read_bag(bag, namespace='/rt')
    # every node ran as its own process and none is left behind
    assert len(started) == 1 and set(started[0].procs) == {
        'plant_simulator',
        'valve_driver',
        'controller',
        'reference',
    }
    for proc in started[0].procs.values():
        assert proc.poll() is not None
        with pytest.raises(ProcessLookupError):
            os.kill(proc.pid, 0)
    assert len(run.encoder_position.t) > 1000  # ~1 kHz for 4 s, less on a loaded machine
    assert len(run.duty_b.t) > 500 and len(run.gate_b.t) > 10
    final = run.piston_position.y[run.piston_position.t > run.piston_position.t[-1] - 0.5]
    assert np.max(np.abs(final - 0.075)) < 5e-4, final[-5:]
