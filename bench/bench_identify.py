"""Identification speed (issue 16): a 4-parameter fit on a 15 s LASHIP bag; batch evaluation.

The bag: ``simulate laship_identification`` (15 s, sensor noise on) from a rig with a hidden
truth (static friction +30 %, both meter-out conductances -20 %, dead volume a +50 %); the fit
starts from the shipped rig and fits those four values (``identify``'s code path, no plots).

Batch evaluation: N candidate parameter sets are replayed in one kernel call
(``Replay.states``: from ``BLOCK_LANES`` = 16 candidates of a LASHIP-like rig on, blocks of 16
on the vector units, ``plant_block.replay_blocks``, the blocks spread over the cores; fewer,
the plant's ``advance_sampled`` per candidate over the cores, ``replay_many``). Default 32
candidates: one block per core. Compared, per candidate, with one candidate at a time two
ways:

* ``compiled``: the same compiled replay, one candidate per call (what a fit without batches
  would do with this project's kernel);
* ``python_driven``: a ``Plant`` advanced from Python event by event (each reading time and
  gate edge), as the closed loop drives its plant.

Targets: the fit under 60 s on this machine; batch >= 10x faster per candidate than one at a
time: ``vs_compiled`` is the median over ``--rounds`` rounds of the ratio within a round (a
batch call and the same candidates one per call, in turns), ``per_candidate_s`` each way's
fastest round; ``vs_python_driven`` compares the fastest of three Python-driven replays,
timed after the rounds, with the fastest batch. Prints figures, asserts nothing. Wall-clock
figures depend on the machine's load (the number of numba threads is printed).

    .venv/bin/python bench/bench_identify.py [--candidates 32] [--rounds 7] [--json out.json]
"""

from __future__ import annotations

import dataclasses
import tempfile
import time
from pathlib import Path

import numba
import numpy as np
import yaml
from _common import bench_parser, report
from pneumatic_rig.analysis.identification import (
    fit_keys,
    identify,
    recording_from_run,
    replay_for,
)
from pneumatic_rig.configuration.rig_file import load_rig_file
from pneumatic_rig.configuration.scenario import load_scenario
from pneumatic_rig.runtime.simulation import simulate_scenario
from pneumatic_rig_model.plant import Plant
from pneumatic_rig_model.plant_parameters import PlantParameters

ROOT = Path(__file__).resolve().parents[1]
RIG = ROOT / 'config' / 'laship.yaml'
SCENARIO = ROOT / 'config' / 'scenarios' / 'laship_identification.yaml'
FACTORS = {
    'friction.static_positive_n': 1.3,
    'flow_control_a.from_chamber_conductance_m3_per_s_pa': 0.8,
    'flow_control_b.from_chamber_conductance_m3_per_s_pa': 0.8,
    'cylinder.dead_volume_a_m3': 1.5,
}


def truth_run(shipped: dict, directory: Path) -> object:
    document = yaml.safe_load(SCENARIO.read_text())
    body = document['scenario']
    body['rig'] = str(RIG)
    truth = {k: shipped[k] * f for k, f in FACTORS.items()}
    body['overrides']['plant_simulator'].update(truth)
    path = directory / 'bench_identify_truth.yaml'
    path.write_text(yaml.safe_dump(document))
    return simulate_scenario(load_scenario(str(path))), truth


def python_driven(replay: object, parameters: PlantParameters) -> float:
    """One candidate, the plant advanced from Python at every reading and gate edge [s]."""
    schedule = replay.schedule
    plant = Plant(parameters)
    plant.state_vector[:] = replay.initial_state(parameters)
    events = np.unique(np.concatenate([replay.sample_time_s, schedule.end_s]))
    segment = np.searchsorted(schedule.end_s, events, side='left')
    start = time.perf_counter()
    last = 0.0
    out = np.empty(len(events))
    for k, t in enumerate(events):
        i = min(segment[k], len(schedule.end_s) - 1)
        plant.advance(t - last, schedule.gate_a[i], schedule.gate_b[i])
        last = t
        out[k] = plant.state_vector[0]
    return time.perf_counter() - start


def main() -> None:
    parser = bench_parser(__doc__, 160)
    parser.add_argument('--candidates', type=int, default=32)
    parser.add_argument('--rounds', type=int, default=7, help='batch / one-at-a-time rounds')
    args = parser.parse_args()
    if args.rounds < 1:
        parser.error('--rounds must be at least 1')
    shipped = load_rig_file(RIG)['plant_simulator']
    with tempfile.TemporaryDirectory() as directory:
        run, truth = truth_run(shipped, Path(directory))
    recording = recording_from_run(run, name='truth', plant=shipped, source=str(RIG))
    replay = replay_for(recording, shipped, str(RIG))
    base = PlantParameters.from_parameters(shipped, source=str(RIG))
    n = args.candidates
    candidates = [dataclasses.replace(base, moving_mass_kg=2.0 + 0.1 * k) for k in range(n)]
    replay.states(candidates[:2])  # compile / load the numba cache, both kernels
    replay.states(candidates)
    python_driven(replay, base)

    def seconds(f: object) -> float:
        start = time.perf_counter()
        f()
        return time.perf_counter() - start

    # the two ways in turn, round after round, which goes first alternating: this machine's
    # speed drifts by tens of percent within seconds (a shared host), so a ratio is taken
    # within a round and the rounds' median reported, beside each way's fastest round
    batch_rounds, compiled_rounds = [], []
    ways = [
        (batch_rounds, lambda: replay.states(candidates)),
        (compiled_rounds, lambda: [replay.states([c]) for c in candidates]),
    ]
    for k in range(args.rounds):
        for rounds, way in ways if k % 2 == 0 else ways[::-1]:
            rounds.append(seconds(way) / n)
    ratios = [c / b for b, c in zip(batch_rounds, compiled_rounds, strict=True)]
    batch, compiled = min(batch_rounds), min(compiled_rounds)
    driven = min(python_driven(replay, c) for c in candidates[:3])
    keys = fit_keys(list(FACTORS), shipped, source=str(RIG))
    start = time.perf_counter()
    result = identify(recording, shipped, keys, source=str(RIG))
    fit_wall = time.perf_counter() - start
    errors = {k.flat: float(result.fitted[i] / truth[k.flat] - 1.0) for i, k in enumerate(keys)}
    report(
        {
            'bag_duration_s': recording.duration_s,
            'readings': len(recording.sample_time_s),
            'gate_edges': recording.schedule.edges,
            'numba_threads': numba.get_num_threads(),
            'candidates_per_batch': n,
            'per_candidate_s': {
                'batch': batch,
                'one_at_a_time_compiled': compiled,
                'one_at_a_time_python_driven': driven,
            },
            'batch_speedup_per_candidate': {
                'vs_compiled': float(np.median(ratios)),
                'vs_compiled_rounds_min_max': [min(ratios), max(ratios)],
                'vs_python_driven': driven / batch,
                'target': 10.0,
            },
            'fit': {
                'parameters': len(keys),
                'wall_time_s': fit_wall,
                'target_s': 60.0,
                'iterations': result.iterations,
                'evaluations': result.evaluations,
                'candidates_replayed': result.candidates,
                'relative_error_vs_truth': errors,
                'relative_std': {
                    k.flat: float(result.std[i] / result.fitted[i]) for i, k in enumerate(keys)
                },
                'normalised_residual_rms_after': result.normalised_rms_after,
            },
        },
        args.json,
    )


if __name__ == '__main__':
    main()
