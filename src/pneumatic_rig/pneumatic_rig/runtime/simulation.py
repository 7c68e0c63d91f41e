"""Build the closed loop of a scenario from its rig parameters and run it without middleware.

The loop (:mod:`pneumatic_rig_model.closed_loop`) runs the node graph's timeline with the
nodes' own parameters, defaults included (the node parameter tables), so a ``simulate`` run
publishes what ``run --in-process`` records, message for message (docs/ARCHITECTURE.md,
"Three modes, one rig").
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from pneumatic_rig_model.closed_loop import ClosedLoop, LoopRecord
from pneumatic_rig_model.controller import ControllerParameters, RigController
from pneumatic_rig_model.duty_cycle import duty_cycle_law
from pneumatic_rig_model.parameter_reader import ParameterReader
from pneumatic_rig_model.plant import Plant
from pneumatic_rig_model.plant_parameters import PlantParameters
from pneumatic_rig_model.pwm import Pwm
from pneumatic_rig_model.sensors import SensorParameters, SensorSuite

from pneumatic_rig.analysis.run_data import RunData, TimeSeries
from pneumatic_rig.configuration.node_parameters import NODE_PARAMETERS, sample_every
from pneumatic_rig.configuration.params_file import node_parameters
from pneumatic_rig.configuration.rig_check import controller_setpoint_range
from pneumatic_rig.configuration.scenario import Scenario


def effective_parameters(scenario: Scenario) -> dict[str, dict[str, Any]]:
    """Each node's parameters as the node sees them: the table's defaults, then the scenario's."""
    out = {}
    for name, flat in node_parameters(scenario).items():
        values = {s.name: s.default for s in NODE_PARAMETERS[name] if s.default is not None}
        values.update(flat)
        out[name] = values
    return out


def build_closed_loop(scenario: Scenario) -> ClosedLoop:
    """The scenario's plant, sensors, PWMs, controller (none in open loop) and reference."""
    source = str(scenario.rig_path)
    nodes = effective_parameters(scenario)
    plant_params = scenario.nodes['plant_simulator']
    plant = Plant(PlantParameters.from_parameters(plant_params, source=source))
    reader = ParameterReader(nodes['plant_simulator'], source=source)
    sensors = SensorSuite(
        SensorParameters.from_parameters(plant_params, source=source),
        sample_rate_hz=reader.number('publish_rate_hz', positive=True, unit='Hz'),
        seed=reader.integer('seed', 0, minimum=0),
    )
    driver = ParameterReader(nodes['valve_driver'], source=source, prefix='pwm.')
    period = driver.number('period_s', positive=True, unit='s')
    min_pulse = driver.number('min_pulse_width_s', 0.0, minimum=0.0, unit='s')
    controller_parameters = ControllerParameters.from_parameters(
        scenario.nodes['controller'], source=source
    )
    controller = None if scenario.mode == 'open_loop' else RigController(controller_parameters)
    ctrl, ref = nodes['controller'], nodes['reference']
    return ClosedLoop(
        plant=plant,
        sensors=sensors,
        controller=controller,
        pwm_a=Pwm(period, min_pulse_width_s=min_pulse),
        pwm_b=Pwm(period, min_pulse_width_s=min_pulse),
        reference=scenario.reference,
        control_period_s=controller_parameters.sample_period_s,
        open_loop_law=duty_cycle_law(controller_parameters.duty_cycle_law, source=source),
        faults=scenario.faults,
        trigger=ctrl['trigger'],
        reading_timeout_s=float(ctrl['reading_timeout_s']),
        reference_rate_hz=float(ref['publish_rate_hz']),
        reference_repeat_s=float(ref['repeat_period_s']),
        command_timeout_s=float(nodes['valve_driver']['command_timeout_s']),
        setpoint_range=controller_setpoint_range(ctrl, ctrl.get('mode')),
    )


def _seconds(t_ns: np.ndarray) -> np.ndarray:
    """[ns] -> [s] as :func:`pneumatic_rig.analysis.bag.read_bag` converts bag times."""
    return np.asarray(t_ns, dtype=np.int64) / 1e9


def _gates(messages: list[tuple[int, bool]]) -> TimeSeries:
    """Every gate message the driver published (edges, the states at its start)."""
    return TimeSeries(
        _seconds(np.array([t for t, _ in messages], dtype=np.int64)),
        np.array([g for _, g in messages], dtype=bool),
    )


def loop_record_to_run(record: LoopRecord, scenario: Scenario) -> RunData:
    """The topics the node graph publishes, as a :class:`RunData`."""
    t_sensor = _seconds(record.sensor_time_ns)
    t_control = _seconds(record.control_time_ns)
    valid = record.reading_valid

    def published(column: int, values: np.ndarray) -> TimeSeries:
        return TimeSeries(t_sensor[valid[:, column]], values[valid[:, column]])

    # supply/pressure and piston/state every k-th sample from the first, as the plant node
    plant = effective_parameters(scenario)['plant_simulator']
    rate = float(plant['publish_rate_hz'])
    supply = slice(None, None, sample_every(rate, float(plant['supply_rate_hz'])))
    state = slice(None, None, sample_every(rate, float(plant['state_rate_hz'])))
    return RunData(
        setpoint=TimeSeries(_seconds(record.setpoint_time_ns), record.setpoint),
        control_effort=TimeSeries(t_control, record.control_effort),
        duty_a=TimeSeries(t_control, record.duty_a),
        duty_b=TimeSeries(t_control, record.duty_b),
        gate_a=_gates(record.gate_a),
        gate_b=_gates(record.gate_b),
        encoder_position=published(0, record.encoder_position_m),
        pressure_a=published(1, record.pressure_a_pa),
        pressure_b=published(2, record.pressure_b_pa),
        supply_pressure=TimeSeries(t_sensor[supply], record.supply_pressure_pa[supply]),
        piston_position=TimeSeries(t_sensor[state], record.piston_position_m[state]),
        piston_velocity=TimeSeries(t_sensor[state], record.piston_velocity_m_per_s[state]),
        piston_effort=TimeSeries(t_sensor[state], record.piston_force_n[state]),
        mode=scenario.mode,
        scenario=scenario.name,
        air_consumption_kg=record.air_consumption_kg,
    )


def simulate_scenario(
    scenario: Scenario, *, progress: Callable[[float], None] | None = None
) -> RunData:
    """Run the scenario's closed loop in the core for its duration."""
    loop = build_closed_loop(scenario)
    return loop_record_to_run(loop.run(scenario.duration_s, progress=progress), scenario)
