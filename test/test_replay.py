"""``pneumatic-rig replay``: a bag's gate edges through the plant reproduce its readings.

The bag is the calibration scenario ``laship_identification`` from ``simulate`` with the
shipped rig (sensor noise on); replayed with the same rig, the readings must agree within the
noise (issue 16: position RMS below 2 x the rig file's noise std).
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
from pneumatic_rig.analysis.bag import BagError, read_bag, write_bag
from pneumatic_rig.analysis.identification import (
    MAX_GATE_START_S,
    channel_sigmas,
    recording_from_run,
    replay_recording,
)
from pneumatic_rig.analysis.run_data import RunData, TimeSeries
from pneumatic_rig.cli.main import main
from pneumatic_rig.configuration.rig_file import config_directory, load_rig_file, resolve_rig_file
from pneumatic_rig.configuration.scenario import load_scenario
from pneumatic_rig.runtime.simulation import simulate_scenario
from pneumatic_rig_model.plant import Plant, advance_sampled
from pneumatic_rig_model.plant_block import BLOCK_LANES, block_supported
from pneumatic_rig_model.plant_parameters import PlantParameters, ValveParameters
from pneumatic_rig_model.replay import GateSchedule, Replay

pytestmark = pytest.mark.xdist_group('replay')


@pytest.fixture(scope='module')
def laship_plant() -> dict:
    return load_rig_file(resolve_rig_file('laship'))['plant_simulator']


@pytest.fixture(scope='module')
def laship_bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp('replay') / 'run'
    write_bag(out, simulate_scenario(load_scenario('laship_identification')))
    return out


@pytest.fixture(scope='module')
def laship_run(laship_bag: Path) -> RunData:
    return read_bag(laship_bag)


def _without(run: RunData, **changes: TimeSeries) -> RunData:
    return dataclasses.replace(run, **changes)


def _first(run: RunData, seconds: float) -> RunData:
    """The run's first ``seconds`` (short bags: the bag I/O is most of these tests' time)."""
    series = {
        name: TimeSeries(ts.t[ts.t < seconds], ts.y[ts.t < seconds])
        for name, ts in run.series().items()
    }
    return dataclasses.replace(run, **series)


@pytest.fixture(scope='module')
def short_bag(laship_run: RunData, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp('short') / 'run'
    write_bag(out, _first(laship_run, 3.0))
    return out


def test_replay_of_a_simulate_bag_reproduces_its_readings_within_the_noise(
    laship_run: RunData, laship_plant: dict
) -> None:
    recording = recording_from_run(laship_run, name='run', plant=laship_plant, source='laship')
    result = replay_recording(recording, laship_plant, source='laship')
    sigma = channel_sigmas(laship_plant, source='laship')
    s = result.summary
    assert s['rms_position_error_m'] < 2.0 * sigma['position']  # the bound (20 um)
    assert s['rms_pressure_a_error_pa'] < 2.0 * sigma['pressure_a']
    assert s['rms_pressure_b_error_pa'] < 2.0 * sigma['pressure_b']
    assert s['duration_s'] == pytest.approx(15.0, abs=2e-3)
    assert s['gate_edges'] > 20  # steps in both directions


def test_a_real_rig_bag_without_ground_truth_and_on_epoch_time_replays_alike(
    laship_run: RunData, laship_plant: dict
) -> None:
    epoch = 1.7e9  # a real rig's bag is stamped with the wall clock
    shifted = {
        name: TimeSeries(ts.t + epoch, ts.y)
        for name, ts in laship_run.series().items()
        if not name.startswith('piston_')
    }
    real = RunData(**shifted, scenario='real rig')
    recording = recording_from_run(real, name='real', plant=laship_plant, source='laship')
    result = replay_recording(recording, laship_plant, source='laship')
    reference = replay_recording(
        recording_from_run(laship_run, name='run', plant=laship_plant, source='laship'),
        laship_plant,
        source='laship',
    )
    assert result.summary['rms_position_error_m'] == pytest.approx(
        reference.summary['rms_position_error_m'], rel=1e-3
    )


def _alone(replay: Replay, p: PlantParameters) -> np.ndarray:
    """The sampled states of candidate ``p`` replayed alone by the scalar plant kernel."""
    out = np.zeros((len(replay.sample_time_s), 5))
    advance_sampled(
        replay.initial_state(p),
        Plant(p).packed_parameters,
        replay.schedule.end_s,
        replay.schedule.gate_a,
        replay.schedule.gate_b,
        replay.sample_time_s,
        p.integration_step_s,
        out,
    )
    return out


def test_the_batch_kernel_gives_each_candidate_what_the_plant_alone_gives(
    laship_run: RunData, laship_plant: dict
) -> None:
    recording = recording_from_run(laship_run, name='run', plant=laship_plant, source='laship')
    from pneumatic_rig.analysis.identification import replay_for

    replay = replay_for(recording, laship_plant, 'laship')
    base = PlantParameters.from_parameters(laship_plant, source='laship')
    candidates = [
        dataclasses.replace(base, moving_mass_kg=m, external_force_n=f)
        for m, f in ((2.16, 0.0), (3.0, 20.0), (1.5, -30.0))
    ]
    batch = replay.states(candidates)
    for k, p in enumerate(candidates):
        assert np.array_equal(batch[k], _alone(replay, p))
    assert not np.array_equal(batch[0], batch[1])


def test_blocks_on_the_vector_units_give_each_candidate_what_the_plant_alone_gives(
    laship_run: RunData, laship_plant: dict
) -> None:
    """17 candidates: a block of 16 and one filled up with copies, masses, loads and valve
    timings far apart (their pistons stick, slip and stop at different instants, their spools
    wait, travel or rest at different instants: the lanes disagree on the branches), each bit
    for bit the scalar kernel's replay."""
    recording = recording_from_run(laship_run, name='run', plant=laship_plant, source='laship')
    from pneumatic_rig.analysis.identification import replay_for

    replay = replay_for(recording, laship_plant, 'laship')
    base = PlantParameters.from_parameters(laship_plant, source='laship')

    def timed(k: int, ideal: ValveParameters) -> ValveParameters:
        # k % 3 == 0: ideal (LASHIP's), else a few ms of delay and travel (a real MHE3's
        # order): both ports partly open while a spool travels
        return dataclasses.replace(
            ideal,
            opening_delay_s=1.0e-3 * (k % 3),
            closing_delay_s=0.5e-3 * (k % 3),
            switching_time_s=1.5e-3 * (k % 3),
        )

    candidates = [
        dataclasses.replace(
            base,
            moving_mass_kg=1.0 + 0.25 * k,
            external_force_n=15.0 * (k - 8),
            valve_a=timed(k, base.valve_a),
            valve_b=timed(k // 3, base.valve_b),  # lanes 0 and 9 ideal on both: the shipped rig
        )
        for k in range(BLOCK_LANES + 1)
    ]
    assert block_supported(np.stack([Plant(p).packed_parameters for p in candidates]))
    batch = replay.states(candidates)
    for k, p in enumerate(candidates):
        assert np.array_equal(batch[k], _alone(replay, p)), k
    assert len({batch[k].tobytes() for k in range(len(candidates))}) == len(candidates)
    # a configuration the blocks do not cover (IPA: orifice law, inlet/outlet valves) is not
    # taken for one
    ipa = PlantParameters.from_parameters(
        load_rig_file(config_directory() / 'ipa.yaml')['plant_simulator'], source='ipa'
    )
    assert not block_supported(np.stack([Plant(ipa).packed_parameters]))


def test_gate_schedule_holds_off_before_the_first_message_and_merges_repeats() -> None:
    schedule = GateSchedule.from_edges(
        np.array([1.0, 2.0, 2.5, 3.0]),
        np.array([True, True, False, True]),
        np.array([2.0]),
        np.array([True]),
        start_s=0.5,
        end_s=4.0,
    )
    # plant time from 0.5 s: a off until 1.0, on to 2.5 (2.0 repeats), off to 3.0, on to the end
    assert schedule.end_s.tolist() == [0.5, 1.5, 2.0, 2.5, 3.5]
    assert schedule.gate_a.tolist() == [False, True, True, False, True]
    assert schedule.gate_b.tolist() == [False, False, True, True, True]
    assert schedule.edges == 4


def test_cli_replay_writes_replay_json_plots_and_the_table(
    short_bag: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(['replay', str(short_bag), '--rig', 'laship', '--out', str(tmp_path)]) == 0
    data = json.loads((tmp_path / 'replay.json').read_text())
    for key in (
        'rms_position_error_m',
        'max_position_error_m',
        'rms_pressure_a_error_pa',
        'rms_pressure_b_error_pa',
        'duration_s',
    ):
        assert isinstance(data[key], float)
    assert (tmp_path / 'replay_position.png').stat().st_size > 10_000
    assert (tmp_path / 'replay_pressures.png').is_file()
    out = capsys.readouterr().out
    assert 'rms_position_error_m' in out and 'replay.json' in out


@pytest.mark.parametrize(
    ('change', 'topic', 'words'),
    [
        ('no gate a', 'valve_a/gate', 'no messages'),
        # the piston pressed into its stop: only chamber a shows the unknown valve states
        ('late gate b', 'valve_b/gate', 'too sparse: first message 1.220 s after the first'),
        ('late gate b', 'valve_b/gate', 'and chamber a not at rest'),
    ],
)
def test_a_bag_whose_gates_are_missing_or_too_sparse_is_one_line_naming_the_topic(
    laship_run: RunData,
    laship_plant: dict,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    change: str,
    topic: str,
    words: str,
) -> None:
    short = _first(laship_run, 2.0)
    if change == 'no gate a':
        broken = _without(short, gate_a=TimeSeries.empty(boolean=True))
    else:  # the piston moves from 0.3 s on (laship_identification's first step)
        late = short.gate_b.t > MAX_GATE_START_S + 0.1
        broken = _without(short, gate_b=TimeSeries(short.gate_b.t[late], short.gate_b.y[late]))
    bag = tmp_path / 'broken'
    write_bag(bag, broken)
    status = main(['replay', str(bag), '--rig', 'laship', '--out', str(tmp_path / 'out')])
    err = capsys.readouterr().err.strip()
    assert status == 2
    assert len(err.splitlines()) == 1
    assert topic in err and words in err and 'broken' in err
    with pytest.raises(BagError, match=topic):
        recording_from_run(broken, name='broken', plant=laship_plant, source='x')


def test_a_bag_without_a_chamber_sensor_starts_that_chamber_at_the_rigs_start_value(
    laship_run: RunData, laship_plant: dict
) -> None:
    """A rig written by ``rig new`` (``initial.equilibrium: true``, no start pressures): the
    missing chamber starts where the plant would, at its equilibrium (it raised KeyError)."""
    plant = {k: v for k, v in laship_plant.items() if not k.startswith('initial.pressure_')}
    plant['initial.equilibrium'] = True
    no_b = _without(_first(laship_run, 2.0), pressure_b=TimeSeries.empty())
    recording = recording_from_run(no_b, name='no_b', plant=plant, source='rig new file')
    rig = PlantParameters.from_parameters(plant, source='rig new file')
    assert recording.initial.pressure_b_pa == rig.initial_pressure_b_pa
    assert rig.ambient_pressure_pa < recording.initial.pressure_b_pa <= rig.supply_pressure_pa
    assert np.isfinite(replay_recording(recording, plant, source='x').summary['duration_s'])


def test_a_recording_beyond_the_rigs_stroke_is_refused_as_another_cylinders(
    laship_run: RunData, laship_plant: dict
) -> None:
    reached = float(np.max(laship_run.encoder_position.y))
    short_stroke = {**laship_plant, 'cylinder.stroke_m': reached - 0.01}
    with pytest.raises(BagError, match=r'encoder/position: reaches .* outside the stroke'):
        recording_from_run(laship_run, name='run', plant=short_stroke, source='short.yaml')
    # the rig's own recording with a glitch far beyond the stroke: not refused for it
    position = laship_run.encoder_position
    glitched = position.y.copy()
    glitched[len(glitched) // 2] = 1.0
    one_glitch = _without(laship_run, encoder_position=TimeSeries(position.t, glitched))
    recording_from_run(one_glitch, name='run', plant=laship_plant, source='laship')


def test_a_recording_started_before_the_run_replays_from_the_first_gates(
    laship_run: RunData, laship_plant: dict
) -> None:
    """`pneumatic-rig record` started before `pneumatic-rig run`: the plant publishes its held
    state until the start (here 3 s), the driver its first gates at the first command. The
    replay starts there and reproduces the readings within the noise, as from a bag of the run
    alone; a piston that moved before the gates is refused (the test above)."""
    hold_s = 3.0
    short = _first(laship_run, 3.0)
    shifted = {name: TimeSeries(ts.t + hold_s, ts.y) for name, ts in short.series().items()}
    rng = np.random.default_rng(1)
    sigma = channel_sigmas(laship_plant, source='laship')
    held_t = np.arange(0.0, hold_s, 1e-3)
    for name in ('encoder_position', 'pressure_a', 'pressure_b'):
        ts = shifted[name]
        noise = rng.normal(0.0, sigma[name.removeprefix('encoder_')], held_t.size)
        shifted[name] = TimeSeries(np.r_[held_t, ts.t], np.r_[ts.y[0] + noise, ts.y])
    early = dataclasses.replace(short, **shifted)
    recording = recording_from_run(early, name='early', plant=laship_plant, source='laship')
    assert recording.start_s == pytest.approx(hold_s + float(short.gate_a.t[0]), abs=1e-3)
    summary = replay_recording(recording, laship_plant, source='laship').summary
    alone = replay_recording(
        recording_from_run(short, name='alone', plant=laship_plant, source='laship'),
        laship_plant,
        source='laship',
    ).summary
    assert summary['rms_position_error_m'] < 2.0 * sigma['position']
    assert summary['duration_s'] == pytest.approx(alone['duration_s'], abs=2e-3)


def test_gates_heard_after_the_readings_start_the_replay_once_both_are_known(
    laship_run: RunData, laship_plant: dict
) -> None:
    """A recorder that joined a running rig: the gates come ~0.1 s after the readings."""
    short = _first(laship_run, 2.0)
    gate = short.gate_b
    late = gate.t > 0.3  # the state at 0.3 s is what the driver sends the joining recorder
    state = gate.y[np.searchsorted(gate.t, 0.3, side='right') - 1]
    heard = TimeSeries(np.r_[0.3, gate.t[late]], np.r_[state, gate.y[late]])
    position = short.encoder_position
    gap = (position.t < 0.3) | (position.t >= 0.33)  # and a 30 ms gap in the readings then
    joined = _without(
        short, gate_b=heard, encoder_position=TimeSeries(position.t[gap], position.y[gap])
    )
    recording = recording_from_run(joined, name='joined', plant=laship_plant, source='laship')
    assert recording.start_s == 0.3
    assert abs(recording.initial.position_m - float(position.y[0])) < 1e-3  # still at rest
    full = recording_from_run(short, name='full', plant=laship_plant, source='laship')
    assert full.start_s == float(short.encoder_position.t[0])  # gates with the first command
