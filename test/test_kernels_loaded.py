"""Every node loads its compiled kernels when it is built, never in a callback.

numba compiles a kernel at its first call, or loads it from its cache next to the module.
A node that left that to its first callback stalled there: after a ``colcon build`` (an
empty cache) the valve driver's first duty command waited 5.8 s for its PWM kernels ("5.774 s
of PWM edges skipped ... on valve a"), the plant's first sensor reading 0.13 s ("0.130 s
since the last plant step (stalled or clock jump)"), measured by hand. So each node loads
them while it is built (``load_kernels`` of its core objects, on copies: nothing of the rig
changes).

Checked in a fresh interpreter, where no kernel has been called before: a lockstep graph is
built, then run through a step; a kernel of the model that gains a compiled signature during
the run was left to a callback.
"""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

RUN_AFTER_BUILD = """
import json, sys
import numba
from numba.core.registry import CPUDispatcher
from pneumatic_rig.configuration.scenario import load_scenario
from pneumatic_rig.configuration.params_file import node_parameters
from pneumatic_rig.runtime.lockstep import Lockstep


def loaded():
    found = {}
    for name, module in list(sys.modules.items()):
        if not name.startswith('pneumatic_rig_model'):
            continue
        for attribute, value in vars(module).items():
            if isinstance(value, CPUDispatcher):
                found[f'{name}.{attribute}'] = len(value.signatures)
    return found


scenario = load_scenario(sys.argv[1])
with Lockstep([('', node_parameters(scenario))], domain_id=int(sys.argv[2])) as lockstep:
    built = loaded()
    lockstep.run(float(sys.argv[3]))
    ran = loaded()
print(json.dumps({'built': built, 'ran': ran}))
"""


@pytest.mark.parametrize(
    ('scenario', 'duration_s'),
    [
        ('laship_step_2mm', 0.3),  # analog position sensor, 3/2 valves, PID
        ('ipa_step', 1.6),  # encoder, inlet/outlet valves; the step comes at 1 s
        ('ipa_force_multistep', 0.3),  # force mode: the force estimate from the pressures
    ],
)
def test_no_compiled_kernel_loads_after_the_nodes_are_built(
    scenario: str, duration_s: float, ros_domain_id: int
) -> None:
    result = subprocess.run(
        [sys.executable, '-c', RUN_AFTER_BUILD, scenario, str(ros_domain_id), str(duration_s)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert result.returncode == 0, result.stderr[-3000:]
    figures = json.loads(result.stdout.strip().splitlines()[-1])
    built, ran = figures['built'], figures['ran']
    # the graph ran the kernels the nodes use: the plant's, the PWM's, the PID's
    for kernel in ('plant.advance_many', 'pwm.pwm_next_edge', 'pid.pid_update'):
        assert ran.get(f'pneumatic_rig_model.{kernel}', 0) > 0, kernel
    late = sorted(name for name, count in ran.items() if count > built.get(name, 0))
    assert late == [], f'loaded in a callback, not when the node was built: {late}'


def test_loading_the_kernels_changes_nothing_a_node_goes_on_with() -> None:
    """The core objects go on exactly as twins that never loaded anything: the same PWM edges,
    the same noisy sensor readings (no noise drawn), the same controller outputs."""
    import copy

    import numpy as np
    from pneumatic_rig.configuration.rig_file import config_directory, load_rig_file
    from pneumatic_rig_model.closed_loop import SampleGrid
    from pneumatic_rig_model.controller import ControllerParameters, RigController
    from pneumatic_rig_model.pwm import Pwm
    from pneumatic_rig_model.sensors import SensorParameters, SensorSuite

    rig = load_rig_file(config_directory() / 'laship.yaml')
    pwm, pwm_twin = Pwm(0.033), Pwm(0.033)
    pwm.set_duty_cycle(0.3)
    pwm_twin.set_duty_cycle(0.3)
    pwm.load_kernels()
    assert pwm.advance(0.5) == pwm_twin.advance(0.5)
    sensors = SensorParameters.from_parameters(rig['plant_simulator'], source='laship')
    suite, suite_twin = (SensorSuite(sensors, sample_rate_hz=1000.0, seed=3) for _ in range(2))
    suite.load_kernels()
    readings = [(s.position.read(0.07), s.pressure_a.read(3e5)) for s in (suite, suite_twin)]
    assert readings[0] == readings[1]
    ipa = load_rig_file(config_directory() / 'ipa.yaml')['controller']  # P1's PI
    controller = RigController(ControllerParameters.from_parameters(ipa, source='ipa'))
    controller.update(0.08, 0.07, 3e5, 3e5, 0.001)  # an integral to keep
    twin = copy.deepcopy(controller)
    controller.load_kernels()
    assert controller.update(0.08, 0.07, 3e5, 3e5, 0.001) == twin.update(
        0.08, 0.07, 3e5, 3e5, 0.001
    )
    grid = SampleGrid(1_000_000)
    grid.place(5_000_000)
    state = grid.state.copy()
    grid.load_kernels()
    assert np.array_equal(grid.state, state)
