"""The closed loop's two engines agree: the compiled timeline (``closed_loop_kernel``) and the
Python callbacks it was translated from give the same record, value for value and bit for bit,
for every shipped scenario (through its faults), and the loop objects end in the same state.

``test_modes_agree`` holds ``simulate`` (the compiled engine where it covers the loop) to the
node graph; this test keeps the Python engine, the readable reference, in step too.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from pneumatic_rig.configuration.scenario import available_scenarios, load_scenario
from pneumatic_rig.runtime.simulation import build_closed_loop
from pneumatic_rig_model.closed_loop import _Run
from pneumatic_rig_model.pid import Pid
from pneumatic_rig_model.pwm import Pwm


def _horizon(scenario) -> float:  # noqa: ANN001
    """Long enough to cross every fault change, short enough for the Python engine."""
    changes = [t for f in scenario.faults for t in (f.start_s, f.end_s) if math.isfinite(t)]
    return min(scenario.duration_s, max([4.0, *(t + 0.5 for t in changes)]))


def _same(a: object, b: object) -> bool:
    if isinstance(a, np.ndarray):
        if a.dtype != b.dtype or a.shape != b.shape:
            return False
        if a.dtype.kind == 'f':  # bit for bit (NaN, signed zeros)
            return a.tobytes() == b.tobytes()
        return np.array_equal(a, b)
    if isinstance(a, list):
        return len(a) == len(b) and all(
            type(x) is type(y) and (_same(x, y) if isinstance(x, tuple) else x == y)
            for x, y in zip(a, b, strict=True)
        )
    if isinstance(a, tuple):
        return all(type(x) is type(y) and x == y for x, y in zip(a, b, strict=True))
    return type(a) is type(b) and a == b


def _state(loop) -> tuple:  # noqa: ANN001
    """What a run leaves in the loop's objects: PWMs, PID, controller, filters, plant."""
    pwms = tuple(
        tuple(getattr(p, slot) for slot in Pwm.__slots__) for p in (loop.pwm_a, loop.pwm_b)
    )
    core = loop.controller
    pid = () if core is None else tuple(getattr(core.pid, slot) for slot in Pid.__slots__)
    output = () if core is None else core.last_output
    sensors = loop.sensors
    filters = tuple(
        None if getattr(t, '_z', None) is None else t._z.tobytes()
        for t in (sensors.position, sensors.pressure_a, sensors.pressure_b)
    )
    return pwms, pid, output, filters, loop.plant.state_vector.tobytes()


@pytest.mark.parametrize('name', available_scenarios())
def test_compiled_and_python_engines_give_the_same_record(name: str) -> None:
    scenario = load_scenario(name)
    duration = _horizon(scenario)
    loop = build_closed_loop(scenario)
    python = loop.run(duration, engine='python')
    python_state = _state(loop)
    compiled = loop.run(duration)  # auto: compiled unless the kernel does not cover the loop
    for field in dataclasses.fields(python):
        assert _same(getattr(python, field.name), getattr(compiled, field.name)), field.name
    assert _state(loop) == python_state


def test_the_compiled_engine_says_what_it_does_not_cover() -> None:
    scenario = load_scenario('ipa_step_encoder_dropout')
    loop = build_closed_loop(scenario)
    assert _Run(loop).not_compiled_because() == 'sensor faults'
    with pytest.raises(ValueError, match='sensor faults'):
        loop.run(0.1, engine='compiled')
    with pytest.raises(ValueError, match='engine'):
        loop.run(0.1, engine='fast')
