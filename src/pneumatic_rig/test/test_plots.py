"""Plots: files exist and are real, non-blank PNGs; decimation keeps envelopes, every gate edge."""

from __future__ import annotations

import struct
import zlib
from pathlib import Path

import numpy as np
import pytest
from matplotlib.image import imread
from pneumatic_rig.analysis.plots import (
    PANELS,
    decimate_minmax,
    plot_compare,
    plot_run,
    step_points,
)
from pneumatic_rig.analysis.run_data import RunData, TimeSeries

PNG_SIGNATURE = b'\x89PNG\r\n\x1a\n'


def synthetic_run(duration_s: float = 15.0, dt_s: float = 1e-3, mode: str = 'position') -> RunData:
    """A step response with PWM valves, as a closed loop would roughly give it."""
    t = np.arange(round(duration_s / dt_s)) * dt_s
    r = np.where(t >= 1.0, 0.1, 0.0)
    zeta, wn = 0.4, 12.0
    wd = wn * np.sqrt(1 - zeta**2)
    tau = np.clip(t - 1.0, 0.0, None)
    s = 1 - np.exp(-zeta * wn * tau) * (
        np.cos(wd * tau) + zeta / np.sqrt(1 - zeta**2) * np.sin(wd * tau)
    )
    y = np.round(0.1 * np.where(t >= 1.0, s, 0.0) / 1e-5) * 1e-5
    u = np.clip(30.0 * (r - y), -1.0, 1.0)
    duty_a, duty_b = np.clip(u, 0, 1), np.clip(-u, 0, 1)
    phase = (t * 40.0) % 1.0
    series = {
        'setpoint': r,
        'control_effort': u,
        'duty_a': duty_a,
        'duty_b': duty_b,
        'gate_a': phase < duty_a,
        'gate_b': phase < duty_b,
        'encoder_position': y,
        'pressure_a': 3e5 + 2e5 * np.tanh(4 * u),
        'pressure_b': 3e5 - 2e5 * np.tanh(4 * u),
        'supply_pressure': np.full(t.size, 7e5),
        'piston_position': y,
        'piston_velocity': np.gradient(y, dt_s),
        'piston_effort': 500.0 * u,
    }
    if mode == 'force':
        series['setpoint'] = 500.0 * r
    return RunData(
        **{k: TimeSeries(t, v) for k, v in series.items()}, mode=mode, scenario='synthetic'
    )


def assert_png(path: Path) -> None:
    data = path.read_bytes()
    assert data[:8] == PNG_SIGNATURE, path
    length, kind = struct.unpack('>I4s', data[8:16])
    assert kind == b'IHDR' and length == 13
    width, height = struct.unpack('>II', data[16:24])
    assert width > 300 and height > 150
    assert zlib.crc32(data[12:29]) == struct.unpack('>I', data[29:33])[0], 'IHDR CRC'
    assert data.endswith(b'IEND\xaeB`\x82')
    pixels = imread(path)
    assert pixels.shape[:2] == (height, width)
    assert float(pixels[..., :3].std()) > 0.02, f'{path.name} looks blank'


@pytest.mark.parametrize('mode', ['position', 'force'])
def test_plot_run_writes_every_panel_and_overview(tmp_path: Path, mode: str) -> None:
    out = tmp_path / 'plots'
    paths = plot_run(synthetic_run(mode=mode), out, title='IPA step 100 mm')
    assert [p.name for p in paths] == [f'{name}.png' for name in PANELS] + ['overview.png']
    for path in paths:
        assert path.parent == out
        assert_png(path)
    panel_h = imread(paths[0]).shape[0]
    assert imread(paths[-1]).shape[0] > 3 * panel_h  # the overview stacks the panels


def test_an_open_loop_run_has_no_error_panel(tmp_path: Path) -> None:
    """Open loop the setpoint is the command u (the control panel): no tracking error."""
    paths = plot_run(synthetic_run(mode='open_loop'), tmp_path)
    names = [name for name in PANELS if name != 'error']
    assert [p.name for p in paths] == [f'{name}.png' for name in names] + ['overview.png']
    for path in paths:
        assert_png(path)
    closed = plot_run(synthetic_run(), tmp_path / 'closed')
    # a panel fewer in the overview
    assert imread(paths[-1]).shape[0] < imread(closed[-1]).shape[0]


def test_plot_run_of_a_real_rig_bag_without_ground_truth_or_gates(tmp_path: Path) -> None:
    full = synthetic_run(duration_s=3.0)
    run = RunData(
        setpoint=full.setpoint, encoder_position=full.encoder_position, pressure_a=full.pressure_a
    )
    for path in plot_run(run, tmp_path):
        assert_png(path)


def test_plot_run_of_an_empty_run(tmp_path: Path) -> None:
    for path in plot_run(RunData(), tmp_path / 'empty'):
        assert path.stat().st_size > 0
        assert path.read_bytes()[:8] == PNG_SIGNATURE


def test_plot_compare(tmp_path: Path) -> None:
    a = synthetic_run(duration_s=6.0)
    b = synthetic_run(duration_s=5.0, dt_s=2e-3)
    paths = plot_compare(a, b, tmp_path, labels=('sim', 'rig'))
    assert [p.name for p in paths] == [
        'compare_position.png',
        'compare_error.png',
        'compare_pressures.png',
        'compare_overview.png',
    ]
    for path in paths:
        assert_png(path)


def test_step_points_keep_every_gate_edge() -> None:
    run = synthetic_run(duration_s=4.0)
    gate = run.gate_a
    t, y = step_points(gate, end_s=4.0)
    edges = np.count_nonzero(gate.y[1:] != gate.y[:-1])
    assert t.size == edges + 2  # first sample, every change, end point
    # Sample-and-hold of the change points reproduces the gate at every sample.
    held = y[np.searchsorted(t, gate.t, side='right') - 1]
    np.testing.assert_array_equal(held.astype(bool), gate.y)
    assert t[-1] == 4.0 and y[-1] == y[-2]


def test_decimate_minmax_keeps_envelope() -> None:
    rng = np.random.default_rng(3)
    t = np.arange(150_000) * 1e-4
    y = np.sin(t) + rng.normal(0, 0.1, t.size)
    y[77_777] = 5.0
    y[123_456] = -5.0
    td, yd = decimate_minmax(t, y, max_points=2000)
    assert td.size <= 2002
    assert np.all(np.diff(td) > 0)
    assert (td[0], td[-1]) == (t[0], t[-1])
    assert yd.max() == 5.0 and yd.min() == -5.0
    # Each output point is an input sample.
    idx = np.searchsorted(t, td)
    np.testing.assert_array_equal(y[idx], yd)
    short_t, short_y = decimate_minmax(t[:100], y[:100])
    assert short_t.size == 100 and np.array_equal(short_y, y[:100])


def test_the_error_and_force_axes_are_scaled_to_the_data_after_the_start_up() -> None:
    """A -100 N start-up spike in the first second does not stretch an axis of +-35 N data."""
    from matplotlib.figure import Figure
    from pneumatic_rig.analysis.plots import _draw_error, _draw_position

    t = np.arange(5000) * 1e-3
    force = 35.0 * np.sin(2 * np.pi * 3.0 * t)
    force[70] = 100.0  # the error is -100 N at 0.07 s
    run = RunData(
        setpoint=TimeSeries(t, np.zeros(t.size)), piston_effort=TimeSeries(t, force), mode='force'
    )
    ax = Figure().add_subplot()
    _draw_error(ax, run, 0.0)
    low, high = ax.get_ylim()
    assert -40.0 < low < -35.0 and 35.0 < high < 40.0
    notes = [text.get_text() for text in ax.texts]
    assert notes == ['start-up off the axis: -100 N at 0.07 s']
    # and the force panel of the same run (ipa_force_multistep's spans -100..550 N otherwise)
    ax = Figure().add_subplot()
    _draw_position(ax, run, 0.0, float(t[-1]))
    low, high = ax.get_ylim()
    assert -40.0 < low < -35.0 and 35.0 < high < 40.0
    assert [text.get_text() for text in ax.texts] == ['start-up off the axis: 100 N at 0.07 s']


def test_plot_titles_name_the_scenario_of_the_bag(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import argparse

    from pneumatic_rig.analysis import plots
    from pneumatic_rig.analysis.bag import write_bag
    from pneumatic_rig.cli import plot as plot_cli

    run = synthetic_run(duration_s=2.0)
    run.scenario = 'laship_step_10mm'
    write_bag(tmp_path / 'bag', run)
    titles = []
    new_figure = plots._new_figure
    monkeypatch.setattr(
        plots, '_new_figure', lambda rows, title: titles.append(title) or new_figure(rows, title)
    )
    plot_cli.main(
        argparse.Namespace(bag=tmp_path / 'bag', out=tmp_path / 'png', mode=None, namespace=None)
    )
    assert titles and set(titles) == {'laship_step_10mm'}


def test_a_long_title_and_a_six_entry_legend_stay_inside_the_figure() -> None:
    """``compare``'s plots: a 150-character title and six labelled lines (they were cut at
    both edges of the figure)."""
    from pneumatic_rig.analysis.plots import _legend, _new_figure

    title = 'sim vs graph, aligned on the first reference change (sim 2.999 s, graph 2.999 s)'
    fig, (ax,) = _new_figure(1, title + ': graph is +0.000 s from sim')
    for label in ('chamber a', 'chamber b', 'supply'):
        for run in ('sim', 'graph'):
            ax.plot([0.0, 1.0], [0.0, 1.0], label=f'{run} {label}')
    _legend(ax)
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    inside = fig.bbox
    for artist in (ax.get_legend(), fig._suptitle):
        box = artist.get_window_extent(renderer)
        assert inside.x0 <= box.x0 and box.x1 <= inside.x1, (artist, box, inside)
