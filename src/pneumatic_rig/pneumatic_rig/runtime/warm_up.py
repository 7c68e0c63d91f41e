"""Compile every numba kernel into its on-disk cache: ``python -m pneumatic_rig.runtime.warm_up``.

``make setup`` runs it (about 50 s), so that no first run, node process or test worker
compiles a kernel: 10 of the 57 were compiled during a fresh clone's tests, by several node
processes at once (its parallel part took 169 s, 115 s with this). Each call below is the
smallest that reaches a kernel with the argument types the product gives it:

* the closed loop (``simulate``) and the valve driver's PWM;
* the plant node's :class:`~pneumatic_rig_model.plant.PlantArray` and its sensors;
* the replay of one candidate and of a block of candidates (``replay``, ``identify``).
"""

from __future__ import annotations

__all__ = ['main']


def main() -> None:
    """Run each kernel once on a 50 ms LASHIP step (laship_step_2mm)."""
    from pneumatic_rig_model.plant import PlantArray
    from pneumatic_rig_model.plant_block import BLOCK_LANES
    from pneumatic_rig_model.plant_parameters import PlantParameters
    from pneumatic_rig_model.pwm import Pwm
    from pneumatic_rig_model.sensors import SensorParameters, SensorSuite

    from pneumatic_rig.analysis.identification import recording_from_run, replay_for
    from pneumatic_rig.configuration.scenario import load_scenario
    from pneumatic_rig.runtime.simulation import simulate_scenario

    source = 'warm-up'
    scenario = load_scenario('laship_step_2mm')
    scenario.duration_s = 0.05
    run = simulate_scenario(scenario)
    pwm = Pwm(0.01)
    pwm.set_duty_cycle(0.5)
    pwm.advance(0.1)
    plant = scenario.nodes['plant_simulator']
    parameters = PlantParameters.from_parameters(plant, source=source)
    sensors = SensorParameters.from_parameters(plant, source=source)
    PlantArray([parameters]).advance(0.001)
    suite = SensorSuite(sensors, sample_rate_hz=1000.0, seed=0)
    suite.pressure_a.read_block(run.pressure_a.y)
    replay = replay_for(
        recording_from_run(run, name=source, plant=plant, source=source), plant, source
    )
    replay.readings([parameters])
    replay.readings([parameters] * BLOCK_LANES)


if __name__ == '__main__':
    main()
