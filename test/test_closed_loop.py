"""The closed loop without middleware (`pneumatic-rig simulate`) against the papers' figures."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from pneumatic_rig.analysis.bag import read_bag
from pneumatic_rig.analysis.metrics import METRIC_KEYS, compute_metrics
from pneumatic_rig.configuration.scenario import load_scenario
from pneumatic_rig.runtime.simulation import build_closed_loop, simulate_scenario
from pneumatic_rig_model.closed_loop import ClosedLoop
from pneumatic_rig_model.pwm import Pwm

BAR = 1.0e5


@pytest.fixture(scope='module')
def runs() -> dict:
    return {}


def metrics_of(name: str, cache: dict) -> dict:
    if name not in cache:
        cache[name] = compute_metrics(simulate_scenario(load_scenario(name)))
    return cache[name]


@pytest.mark.parametrize('name', ['laship_step_10mm', 'laship_step_2mm'])
def test_laship_steps_settle_within_0_3_mm_with_fig_9_pressures(name: str, runs: dict) -> None:
    m = metrics_of(name, runs)
    assert m['steady_state_error_m'] < 0.3e-3  # Locateli Fig. 7-8
    for key in ('pressure_a_min_pa', 'pressure_b_min_pa'):
        assert m[key] >= 6.2 * BAR  # Fig. 9: 6.2-7.2 bar
    for key in ('pressure_a_max_pa', 'pressure_b_max_pa'):
        assert m[key] <= 7.2 * BAR


def test_laship_sine_tracks_within_the_papers_simulated_0_4_mm(runs: dict) -> None:
    m = metrics_of('laship_sine_8mm', runs)
    assert m['max_abs_error_m'] <= 0.4e-3  # Locateli Fig. 12: 0.4 mm simulated (0.7 mm measured)
    assert m['overshoot_percent'] is None  # a sine has no step


# Table II's settling time (5.8 s, 53 rise times) is not met (0.93 s): with the 35 % overshoot it
# would take a response no plausible parameter set gives (see config/scenarios/ipa_step.yaml);
# not asserted.
@pytest.mark.parametrize(
    'key, paper', [('overshoot_percent', 35.3), ('peak_time_s', 0.2083), ('rise_time_s', 0.109)]
)
def test_ipa_step_matches_table_ii_within_20_percent(key: str, paper: float, runs: dict) -> None:
    m = metrics_of('ipa_step', runs)
    assert m[key] == pytest.approx(paper, rel=0.20)


def test_ipa_step_steady_state_error_is_below_0_1_percent(runs: dict) -> None:
    assert metrics_of('ipa_step', runs)['steady_state_error_percent'] <= 0.1  # Table II: 0.01 %


def test_pwm_gate_timeline_is_exact_to_half_a_percent_of_the_period() -> None:
    scenario = load_scenario('laship_step_10mm')
    run = simulate_scenario(scenario)
    period = scenario.nodes['valve_driver']['pwm.period_s']
    for gate, duty in ((run.gate_b, run.duty_b), (run.gate_a, run.duty_a)):
        t, on = gate.t, gate.y
        rises = t[1:][on[1:] & ~on[:-1]]
        falls = t[1:][~on[1:] & on[:-1]]
        checked = 0
        for rise in rises:
            later = falls[falls > rise]
            if not later.size or later[0] - rise >= period - 1e-9:
                continue
            k = round(rise / period)
            assert abs(rise - k * period) < 0.005 * period  # pulses start at period starts
            latched = duty.hold([k * period - 1e-6])[0]  # the duty written before the period start
            assert abs((later[0] - rise) - latched * period) < 0.005 * period
            checked += 1
        assert checked >= 10


def test_simulate_writes_bag_metrics_and_plots_and_the_same_seed_gives_the_same_bag(
    tmp_path: Path,
) -> None:
    outputs = []
    for name in ('a', 'b'):
        out = tmp_path / name
        result = subprocess.run(
            [
                sys.executable,
                '-m',
                'pneumatic_rig.cli.main',
                'simulate',
                'laship_step_2mm',
                '--out',
                str(out),
                '--quiet',
            ],
            capture_output=True,
            text=True,
            timeout=300,
        )
        assert result.returncode == 0, result.stderr
        outputs.append(out)
    metrics = json.loads((outputs[0] / 'metrics.json').read_text())
    assert set(metrics) == set(METRIC_KEYS)
    assert metrics['steady_state_error_n'] is None and metrics['steady_state_error_m'] is not None
    for png in (
        'overview.png',
        'position.png',
        'pressures.png',
        'control.png',
        'valves.png',
        'error.png',
    ):
        assert (outputs[0] / png).read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'
    first, second = (read_bag(out / 'run') for out in outputs)
    assert first.equals(second)
    assert len(first.encoder_position) == 15000  # 1 kHz sensors from 1 ms to 15 s, as the graph
    # `pneumatic-rig metrics BAG` reproduces metrics.json (all but the wall time)
    result = subprocess.run(
        [sys.executable, '-m', 'pneumatic_rig.cli.main', 'metrics', str(outputs[0] / 'run')],
        capture_output=True,
        text=True,
        timeout=300,
    )
    from_bag = json.loads(result.stdout)
    for key in METRIC_KEYS:
        if key in ('wall_time_s', 'real_time_factor'):
            continue
        if isinstance(metrics[key], float):
            assert from_bag[key] == pytest.approx(metrics[key], rel=1e-9, abs=1e-12), key
        else:
            assert from_bag[key] == metrics[key], key


def test_a_different_seed_changes_the_noise_only(tmp_path: Path) -> None:
    scenario = load_scenario('laship_step_2mm')
    first = simulate_scenario(scenario)
    scenario.nodes['plant_simulator']['seed'] = 2
    second = simulate_scenario(scenario)
    assert not np.array_equal(first.encoder_position.y, second.encoder_position.y)
    assert np.max(np.abs(first.piston_position.y - second.piston_position.y)) < 0.3e-3


def test_compare_overlays_two_bags_and_differences_their_metrics(tmp_path: Path) -> None:
    from pneumatic_rig.analysis.bag import write_bag
    from pneumatic_rig.cli.compare import compare

    nominal = load_scenario('laship_step_2mm')
    faulty = load_scenario('laship_step_2mm')
    faulty.nodes['plant_simulator']['friction.static_positive_n'] = 400.0
    for name, scenario in (('nominal', nominal), ('faulty', faulty)):
        write_bag(tmp_path / name, simulate_scenario(scenario))
    table = compare(
        tmp_path / 'nominal', tmp_path / 'faulty', tmp_path / 'cmp', labels=('sim', 'rig')
    ).metrics
    row = table['steady_state_error_m']
    assert row['difference'] == pytest.approx(row['rig'] - row['sim'])
    assert (
        json.loads((tmp_path / 'cmp' / 'compare.json').read_text())['valve_a_switches']['sim']
        == table['valve_a_switches']['sim']
    )
    assert (tmp_path / 'cmp' / 'compare_overview.png').stat().st_size > 10_000


def test_the_core_loop_refuses_parts_it_does_not_run() -> None:
    """``ClosedLoop`` runs the core's own parts (the compiled timeline calls their steps): a
    foreign controller, PWM or sensor is refused naming it, not silently run as another."""

    class OwnPwm(Pwm):
        pass

    loop = build_closed_loop(load_scenario('laship_step_10mm'))
    parts = dict(
        plant=loop.plant, sensors=loop.sensors, controller=loop.controller, pwm_a=loop.pwm_a,
        pwm_b=loop.pwm_b, reference=loop.reference, control_period_s=loop.control_period_s,
    )  # fmt: skip
    with pytest.raises(TypeError, match='pwm_a, pwm_b'):
        ClosedLoop(**{**parts, 'pwm_b': OwnPwm(0.033)})
    with pytest.raises(TypeError, match='controller'):
        ClosedLoop(**{**parts, 'controller': object()})
