"""Build the closed loop of a scenario from its rig parameters and run it without middleware."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from pneumatic_rig_model.closed_loop import ClosedLoop, LoopRecord
from pneumatic_rig_model.controller import ControllerParameters, RigController
from pneumatic_rig_model.duty_cycle import duty_cycle_law
from pneumatic_rig_model.faults import Fault
from pneumatic_rig_model.parameter_reader import ParameterReader
from pneumatic_rig_model.plant import Plant
from pneumatic_rig_model.plant_parameters import PlantParameters
from pneumatic_rig_model.pwm import Pwm
from pneumatic_rig_model.sensors import SensorParameters, SensorSuite

from pneumatic_rig.analysis.run_data import RunData, TimeSeries
from pneumatic_rig.configuration.scenario import Scenario


def build_closed_loop(scenario: Scenario) -> ClosedLoop:
    """The scenario's plant, sensors, PWMs, controller (none in open loop) and reference."""
    source = str(scenario.rig_path)
    plant_params = scenario.nodes['plant_simulator']
    plant = Plant(PlantParameters.from_parameters(plant_params, source=source))
    reader = ParameterReader(plant_params, source=source)
    sensors = SensorSuite(
        SensorParameters.from_parameters(plant_params, source=source),
        sample_rate_hz=reader.number('publish_rate_hz', positive=True, unit='Hz'),
        seed=reader.integer('seed', 0, minimum=0),
    )
    driver = ParameterReader(scenario.nodes['valve_driver'], source=source, prefix='pwm.')
    period = driver.number('period_s', positive=True, unit='s')
    min_pulse = driver.number('min_pulse_width_s', 0.0, minimum=0.0, unit='s')
    controller_parameters = ControllerParameters.from_parameters(
        scenario.nodes['controller'], source=source
    )
    controller = None if scenario.mode == 'open_loop' else RigController(controller_parameters)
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
    )


def _edges(edges: list[tuple[float, bool]]) -> TimeSeries:
    """Gate series: the initial de-energised state at t = 0, then every edge."""
    times = [0.0] + [t for t, _ in edges]
    values = [False] + [g for _, g in edges]
    return TimeSeries(np.array(times), np.array(values, dtype=bool))


def _supply_pressure(times: np.ndarray, nominal_pa: float, faults: list[Fault]) -> np.ndarray:
    """The supply pressure [Pa] at ``times`` with supply faults: what the regulator delivers."""
    supply = np.full(times.size, nominal_pa)
    for fault in faults:
        if fault.kind == 'supply_pressure':
            supply[(times >= fault.start_s) & (times < fault.end_s)] = fault.value
    return supply


def loop_record_to_run(record: LoopRecord, scenario: Scenario) -> RunData:
    """The topics the node graph would publish, as a :class:`RunData`."""
    t_sensor, t_control = record.sensor_time_s, record.control_time_s
    open_loop = scenario.mode == 'open_loop'
    valid = (
        record.reading_valid
        if record.reading_valid is not None
        else np.ones((t_sensor.size, 3), dtype=bool)
    )

    def published(column: int, values: np.ndarray) -> TimeSeries:
        return TimeSeries(t_sensor[valid[:, column]], values[valid[:, column]])

    return RunData(
        setpoint=TimeSeries.empty() if open_loop else TimeSeries(t_control, record.setpoint),
        control_effort=TimeSeries(t_control, record.control_effort),
        duty_a=TimeSeries(t_control, record.duty_a),
        duty_b=TimeSeries(t_control, record.duty_b),
        gate_a=_edges(record.gate_a_edges),
        gate_b=_edges(record.gate_b_edges),
        encoder_position=published(0, record.encoder_position_m),
        pressure_a=published(1, record.pressure_a_pa),
        pressure_b=published(2, record.pressure_b_pa),
        supply_pressure=TimeSeries(
            t_sensor, _supply_pressure(t_sensor, record.supply_pressure_pa, scenario.faults)
        ),
        piston_position=TimeSeries(t_sensor, record.piston_position_m),
        piston_velocity=TimeSeries(t_sensor, record.piston_velocity_m_per_s),
        piston_effort=TimeSeries(t_sensor, record.piston_force_n),
        mode='force' if scenario.mode == 'force' else 'position',
        scenario=scenario.name,
        air_consumption_kg=record.air_consumption_kg,
    )


def simulate_scenario(
    scenario: Scenario, *, progress: Callable[[float], None] | None = None
) -> RunData:
    """Run the scenario's closed loop in the core for its duration."""
    loop = build_closed_loop(scenario)
    return loop_record_to_run(loop.run(scenario.duration_s, progress=progress), scenario)
