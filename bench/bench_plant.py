"""Plant alone: real-time factor of 15 s of the LASHIP plant at its settings, and step convergence.

The plant is driven by the gate schedule the closed loop of ``laship_step_10mm`` produces
(its recorded valve edges, replayed open loop: the plant's own workload in a run, without
the controller and the PWM). Prints figures; asserts nothing (speed targets are checked by
reading these numbers). Target (issue #2): >= 200x real time on one core.
"""

from __future__ import annotations

import dataclasses
import math
import time

import numpy as np
from pneumatic_rig.configuration.scenario import load_scenario
from pneumatic_rig.runtime.simulation import build_closed_loop
from pneumatic_rig_model.plant import Plant
from pneumatic_rig_model.plant_parameters import PlantParameters
from pneumatic_rig_model.replay import GateSchedule

SCENARIO = 'laship_step_10mm'
DURATION_S = 15.0


def closed_loop_gates() -> tuple[PlantParameters, GateSchedule]:
    """The scenario's plant parameters and the gate schedule of its closed loop."""
    loop = build_closed_loop(load_scenario(SCENARIO))
    record = loop.run(DURATION_S)
    (ta, sa), (tb, sb) = (np.array(g, dtype=float).T for g in (record.gate_a, record.gate_b))
    schedule = GateSchedule.from_edges(ta / 1e9, sa, tb / 1e9, sb, start_s=0.0, end_s=DURATION_S)
    return loop.plant.parameters, schedule


def gating_run(
    parameters: PlantParameters, schedule: GateSchedule
) -> tuple[float, float, float, float]:
    """The plant through ``schedule``: (CPU s, final x [m], min p_a, min p_b [Pa] at the edges)."""
    plant = Plant(parameters)
    low_a = low_b = math.inf
    t_s = 0.0
    start = time.process_time()
    for end_s, gate_a, gate_b in zip(
        schedule.end_s.tolist(), schedule.gate_a.tolist(), schedule.gate_b.tolist(), strict=True
    ):
        plant.advance(end_s - t_s, gate_a, gate_b)
        t_s = end_s
        s = plant.state_vector
        low_a, low_b = min(low_a, s[2]), min(low_b, s[3])
    wall = time.process_time() - start
    return wall, plant.state().position_m, low_a, low_b


def main() -> None:
    parameters, schedule = closed_loop_gates()
    gating_run(parameters, schedule)  # compile / load the numba cache
    sim = DURATION_S
    walls = [gating_run(parameters, schedule)[0] for _ in range(5)]
    best = min(walls)
    print(
        f'plant alone, LASHIP, step {parameters.integration_step_s:g} s, {sim:.3f} s simulated, '
        f'{schedule.edges} gate edges of the {SCENARIO} closed loop:'
    )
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
        _, x, pa, pb = gating_run(
            dataclasses.replace(parameters, integration_step_s=step), schedule
        )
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
