"""Plant alone: real-time factor of 15 s of the LASHIP plant at its settings, and step convergence.

Prints figures; asserts nothing (speed targets are checked by reading these numbers).
Target (issue #2): >= 200x real time on one core.
"""

from __future__ import annotations

import dataclasses
import math
import time
from itertools import pairwise
from pathlib import Path

from pneumatic_rig.configuration.rig_file import load_rig_file
from pneumatic_rig_model.plant import Plant
from pneumatic_rig_model.plant_parameters import PlantParameters

RIG = Path(__file__).resolve().parents[1] / 'config' / 'laship.yaml'
PERIOD = 0.033  # LASHIP PWM period [s]
PHASES = [
    (1.0, 0.4),
    (1.0, 1.0),
    (0.4, 1.0),
    (1.0, 1.0),
    (1.0, 0.3),
    (1.0, 1.0),
    (0.5, 1.0),
    (1.0, 1.0),
]


def gating_run(parameters: PlantParameters) -> tuple[float, float, float, float]:
    """The fixed gating pattern of ``make demo`` for 15 s: (wall s, final x, min p_a, min p_b)."""
    plant = Plant(parameters)
    low_a = low_b = math.inf
    start = time.process_time()
    for k in range(round(15.0 / PERIOD)):
        duty_a, duty_b = PHASES[int(k * PERIOD) % len(PHASES)] if k * PERIOD < 14.0 else (1.0, 1.0)
        cuts = sorted({0.0, duty_a * PERIOD, duty_b * PERIOD, PERIOD})
        for t0, t1 in pairwise(cuts):
            middle = 0.5 * (t0 + t1)
            plant.advance(t1 - t0, middle < duty_a * PERIOD, middle < duty_b * PERIOD)
        s = plant.state_vector
        low_a, low_b = min(low_a, s[2]), min(low_b, s[3])
    wall = time.process_time() - start
    return wall, plant.state().position_m, low_a, low_b


def main() -> None:
    parameters = PlantParameters.from_parameters(
        load_rig_file(RIG)['plant_simulator'], source=str(RIG)
    )
    gating_run(parameters)  # compile / load the numba cache
    sim = round(15.0 / PERIOD) * PERIOD
    walls = [gating_run(parameters)[0] for _ in range(5)]
    best = min(walls)
    print(f'plant alone, LASHIP, step {parameters.integration_step_s:g} s, {sim:.3f} s simulated:')
    print(f'  CPU time best of 5 {best * 1e3:.1f} ms, median {sorted(walls)[2] * 1e3:.1f} ms')
    print(
        f'  real-time factor {sim / best:.0f}x (best), {sim / sorted(walls)[2]:.0f}x (median); '
        'target >= 200x'
    )
    print(
        f'  {best / (sim / parameters.integration_step_s) * 1e9:.0f} ns per integration step, '
        f'{Plant(parameters).pressure_substeps} pressure sub-step(s) per step'
    )
    print('convergence (final position, lowest chamber pressures) when halving the step:')
    previous = None
    for step in (1e-4, 5e-5, 2.5e-5, 1.25e-5):
        _, x, pa, pb = gating_run(dataclasses.replace(parameters, integration_step_s=step))
        line = (
            f'  step {step:.3g} s: x_final {x * 1e3:.5f} mm, '
            f'min p_a {pa:.1f} Pa, min p_b {pb:.1f} Pa'
        )
        if previous is not None:
            line += (
                f'  | vs step {2 * step:.3g}: dx {abs(x - previous[0]) * 1e6:.3f} um, '
                f'dp_a {abs(pa - previous[1]) / previous[1] * 100:.4f} %, '
                f'dp_b {abs(pb - previous[2]) / previous[2] * 100:.4f} %'
            )
        print(line)
        previous = (x, pa, pb)


if __name__ == '__main__':
    main()
