"""The papers' figure panels of a run as PNG files (matplotlib Agg, no display).

Panels: position (or force) and reference, tracking error, chamber pressures
in bar absolute with the supply, control signal u, valve gates with duty
cycles. Times are relative to the start of the run [s].

Speed: figures are drawn with ``matplotlib.figure.Figure`` on the Agg canvas
(no pyplot, no global backend switch). Analogue signals longer than
:data:`MAX_POINTS` are reduced by min/max decimation per time bucket (the
drawn envelope is the same at figure resolution); gates and the reference are
reduced to their change points and drawn as step plots, so every edge is
exact. No rclpy here.
"""

from __future__ import annotations

import math
import textwrap
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from pneumatic_rig.analysis.metrics import ERROR_SKIP_S, measured_series, tracking_error
from pneumatic_rig.analysis.run_data import RunData, TimeSeries

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from numpy.typing import NDArray

__all__ = ['MAX_POINTS', 'PANELS', 'decimate_minmax', 'plot_compare', 'plot_run', 'step_points']

#: Above this many samples a line is min/max decimated.
MAX_POINTS = 4000
#: Panel names of :func:`plot_run`, one PNG each (``<name>.png``), plus ``overview.png``.
PANELS: tuple[str, ...] = ('position', 'error', 'pressures', 'control', 'valves')

_DPI = 110
_PANEL_SIZE_IN = (7.0, 2.4)
#: A title longer than this many characters goes over lines (what 7 in hold at 10 pt)
_TITLE_CHARS = 95
_PA_PER_BAR = 1e5
_COLORS = {
    'a': 'tab:blue',
    'b': 'tab:red',
    'ref': 'black',
    'supply': 'tab:gray',
    'raw': 'lightsteelblue',
    'mean': 'tab:blue',
}


def decimate_minmax(
    t: NDArray[np.float64],
    y: NDArray[np.float64],
    max_points: int = MAX_POINTS,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Reduce a line to at most about ``max_points`` points, keeping its envelope.

    The samples are cut into ``max_points // 2`` buckets; of each the minimum
    and maximum are kept in time order. First and last samples are kept.
    """
    n = t.size
    if n <= max_points:
        return t, y
    buckets = max(1, max_points // 2)
    size = -(-n // buckets)
    buckets = -(-n // size)
    # Pad the last bucket with the last value, so all buckets have ``size`` samples.
    yp = np.concatenate((y, np.full(size * buckets - n, y[-1])))
    blocks = yp.reshape(buckets, size)
    base = np.arange(buckets) * size
    keep = [
        np.array([0, n - 1]),
        np.minimum(base + np.argmin(blocks, axis=1), n - 1),
        np.minimum(base + np.argmax(blocks, axis=1), n - 1),
    ]
    idx = np.unique(np.concatenate(keep))
    return t[idx], y[idx]


def step_points(
    ts: TimeSeries,
    end_s: float | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Change points of a held signal, for ``drawstyle='steps-post'``.

    Keeps the first sample, every sample whose value differs from the one
    before, and a final point at ``end_s`` (default: the last sample time)
    so the last level is drawn to the end. Exact: no edge is lost.
    """
    t, y = ts.t, ts.y.astype(np.float64)
    if t.size == 0:
        return t, y
    keep = np.concatenate(([True], y[1:] != y[:-1]))
    tk, yk = t[keep], y[keep]
    end = float(t[-1]) if end_s is None else max(float(end_s), float(t[-1]))
    return np.append(tk, end), np.append(yk, yk[-1])


def _rel(t: NDArray[np.float64], t0: float) -> NDArray[np.float64]:
    return t - t0


def _line(
    ax: Axes,
    ts: TimeSeries,
    t0: float,
    scale: float = 1.0,
    offset: float = 0.0,
    *,
    end_s: float | None = None,
    **kw: Any,
) -> None:
    """Draw ``ts`` (times relative to ``t0`` [s], values × ``scale`` + ``offset``).

    With ``end_s`` [s] a held signal (reference, gates) is drawn as an exact step plot of
    its change points up to ``end_s``; otherwise a line, min/max decimated.
    """
    if len(ts) == 0:
        return
    if end_s is None:
        t, y = decimate_minmax(ts.t, ts.y.astype(np.float64))
    else:
        t, y = step_points(ts, end_s)
        kw.setdefault('drawstyle', 'steps-post')
    kw.setdefault('linewidth', 1.0)
    ax.plot(_rel(t, t0), y * scale + offset, **kw)


def _reported(run: RunData) -> TimeSeries:
    """The reported signal as published: encoder position, or the net force in force mode."""
    return run.piston_effort if run.mode == 'force' else run.encoder_position


def _units(run: RunData) -> tuple[str, float, str]:
    """(quantity, scale from SI, unit) of the reference / reported signal."""
    if run.mode == 'force':
        return 'Force', 1.0, 'N'
    return 'Position', 1e3, 'mm'


def _no_data(ax: Axes) -> None:
    ax.text(0.5, 0.5, 'no data', transform=ax.transAxes, ha='center', va='center', color='gray')


def _legend(ax: Axes) -> None:
    """Legend in one row above the panel (never over the data); two smaller rows where one
    would be wider than the panel (a comparison's six entries)."""
    handles = ax.get_legend_handles_labels()[0]
    if not handles:
        return
    style = {
        'loc': 'lower right',
        'bbox_to_anchor': (1.0, 1.0),
        'frameon': False,
        'borderaxespad': 0.1,
        'handlelength': 1.8,
        'columnspacing': 1.2,
    }
    legend = ax.legend(ncols=6, fontsize='small', **style)
    renderer = ax.figure.canvas.get_renderer()
    if legend.get_window_extent(renderer).width > ax.get_window_extent(renderer).width:
        ax.legend(ncols=math.ceil(len(handles) / 2), fontsize='x-small', **style)


def _scale_to_data(
    ax: Axes, series: list[tuple[TimeSeries, float]], scale: float, unit: str
) -> None:
    """Y limits from the samples ``ERROR_SKIP_S`` after each run's start ``t0`` [s] on.

    The start-up transient the error statistics leave out does not set the axis; where it
    goes beyond, the panel says how far and when.
    """
    late, early = [], []
    for ts, t0 in series:
        y = ts.y.astype(np.float64) * scale
        ok = np.isfinite(y)
        after = ok & (ts.t >= t0 + ERROR_SKIP_S)
        late.append(y[after])
        early.append((ts.t[ok & ~after] - t0, y[ok & ~after]))
    values = np.concatenate(late) if late else np.empty(0)
    if values.size == 0:
        return
    low, high = float(values.min()), float(values.max())
    margin = max(0.05 * (high - low), 1e-9 * max(abs(low), abs(high), 1.0))
    low, high = low - margin, high + margin
    ax.set_ylim(low, high)
    clipped = [(t[k], y[k]) for t, y in early for k in np.flatnonzero((y < low) | (y > high))]
    if clipped:
        t_far, y_far = max(clipped, key=lambda ty: abs(ty[1]))
        ax.text(
            0.01,
            0.04,
            f'start-up off the axis: {y_far:.3g} {unit} at {t_far:.2f} s',
            transform=ax.transAxes,
            fontsize='small',
            color='gray',
        )


def _draw_reference(
    ax: Axes, run: RunData, t0: float, t1: float, scale: float, label: str, **style: Any
) -> None:
    """The setpoint as a step plot; none open loop (the setpoint is then the command u, which
    the control panel draws)."""
    if run.mode != 'open_loop':
        _line(ax, run.setpoint, t0, scale, end_s=t1, label=label, **style)


def _draw_position(ax: Axes, run: RunData, t0: float, t1: float, label: str = '') -> None:
    quantity, scale, unit = _units(run)
    meas = _reported(run)
    prefix = f'{label} ' if label else ''
    _draw_reference(
        ax,
        run,
        t0,
        t1,
        scale,
        f'{prefix}reference',
        color=_COLORS['ref'],
        linestyle='--',
        zorder=3,  # over the response, which covers it once settled
    )
    name = 'force' if run.mode == 'force' else 'position'
    mean, periods = measured_series(run)
    if periods is None:
        _line(ax, meas, t0, scale, label=f'{prefix}{name}')
    else:
        _line(ax, meas, t0, scale, color=_COLORS['raw'], label=f'{prefix}{name}')
        _line(ax, mean, t0, scale, color=_COLORS['mean'], label=f'{prefix}{name}, PWM-period mean')
    if not len(meas) and not len(run.setpoint):
        _no_data(ax)
    elif run.mode == 'force':  # the chambers' filling at the start spikes the force, as the error
        _scale_to_data(ax, [(meas, t0), (run.setpoint, t0)], scale, unit)
    ax.set_ylabel(f'{quantity} [{unit}]')


def _errors(run: RunData, label: str = '') -> list[tuple[TimeSeries, dict[str, Any]]]:
    """The error series to draw with their styles: the raw error; in force mode the error
    of the PWM-period mean too (what the metrics take)."""
    prefix = f'{label} ' if label else ''
    raw = tracking_error(run.setpoint, _reported(run))
    mean, periods = measured_series(run)
    if periods is None:
        return [(raw, {'label': label or None})]
    return [
        (raw, {'color': _COLORS['raw'], 'label': f'{prefix}error'}),
        (
            tracking_error(run.setpoint, mean),
            {'color': _COLORS['mean'], 'label': f'{prefix}error of the PWM-period mean'},
        ),
    ]


def _draw_error(ax: Axes, run: RunData, t0: float, label: str = '') -> None:
    _, scale, unit = _units(run)
    errors = _errors(run, label)
    for err, style in errors:
        _line(ax, err, t0, scale, **style)
    if not len(errors[0][0]):
        _no_data(ax)
    _scale_to_data(ax, [(err, t0) for err, _ in errors], scale, unit)
    ax.axhline(0.0, color='gray', linewidth=0.5)
    ax.set_ylabel(f'Error [{unit}]')


def _draw_pressures(ax: Axes, run: RunData, t0: float, label: str = '', **kw: Any) -> None:
    """Both chambers and the supply in bar absolute; ``kw``: styles by ``a``, ``b``, ``supply``."""
    prefix = f'{label} ' if label else ''
    lines = (
        ('a', run.pressure_a, 'chamber a', {'color': _COLORS['a']}),
        ('b', run.pressure_b, 'chamber b', {'color': _COLORS['b']}),
        ('supply', run.supply_pressure, 'supply', {'color': _COLORS['supply'], 'linestyle': ':'}),
    )
    for key, series, name, style in lines:
        _line(ax, series, t0, 1.0 / _PA_PER_BAR, label=f'{prefix}{name}', **kw.get(key, style))
    if not any(len(series) for _, series, _, _ in lines):
        _no_data(ax)
    ax.set_ylabel('Pressure [bar abs]')


def _draw_control(ax: Axes, run: RunData, t0: float) -> None:
    _line(ax, run.control_effort, t0, color='tab:green', label='u')
    if not len(run.control_effort):
        _no_data(ax)
    ax.axhline(0.0, color='gray', linewidth=0.5)
    ax.set_ylim(-1.1, 1.1)
    ax.set_ylabel('Control u [-]')


def _draw_valves(ax: Axes, run: RunData, t0: float, t1: float) -> None:
    """Gates as exact 0/1 step plots, valve a drawn above valve b."""
    _line(ax, run.gate_a, t0, 1.0, 1.5, end_s=t1, color=_COLORS['a'])
    _line(ax, run.gate_b, t0, 1.0, 0.0, end_s=t1, color=_COLORS['b'])
    if not (len(run.gate_a) or len(run.gate_b)):
        _no_data(ax)
    ax.set_ylim(-0.2, 2.7)
    ax.set_yticks([0.0, 1.0, 1.5, 2.5], ['b off', 'b on', 'a off', 'a on'])
    ax.set_ylabel('Valve gates')


def _new_figure(rows: int, title: str) -> tuple[Figure, list[Axes]]:
    """A figure of ``rows`` stacked panels sharing the time axis; margins in inches."""
    width_in, panel_in = _PANEL_SIZE_IN
    if rows > 1:
        panel_in = 1.9
    gap_in, bottom_in = 0.45, 0.5
    lines = textwrap.wrap(title, _TITLE_CHARS) if title else []  # a long one over lines
    top_in = 0.3 + (0.3 + 0.18 * (len(lines) - 1) if lines else 0.0)
    height_in = top_in + bottom_in + rows * panel_in + (rows - 1) * gap_in
    fig = Figure(figsize=(width_in, height_in), dpi=_DPI)
    FigureCanvasAgg(fig)
    axes = [fig.add_subplot(rows, 1, i + 1) for i in range(rows)]
    for ax in axes[1:]:
        ax.sharex(axes[0])
    for ax in axes:
        ax.grid(True, linewidth=0.4, alpha=0.5)
    axes[-1].set_xlabel('Time [s]')
    if title:
        fig.suptitle('\n'.join(lines), fontsize='medium', y=1.0 - 0.08 / height_in, va='top')
    fig.subplots_adjust(
        left=0.85 / width_in,
        right=1.0 - 0.2 / width_in,
        bottom=bottom_in / height_in,
        top=1.0 - top_in / height_in,
        hspace=gap_in / panel_in,
    )
    return fig, axes


def _save(fig: Figure, path: Path) -> Path:
    fig.savefig(path, dpi=_DPI, format='png', pil_kwargs={'compress_level': 1})
    return path


def _span(run: RunData) -> tuple[float, float]:
    return run.start_time_s(), run.end_time_s()


def _write_panels(
    panels: dict[str, Callable[[Axes], None]],
    out: Path,
    *,
    prefix: str,
    title: str,
    t_max: float,
) -> list[Path]:
    """Each panel alone (``<prefix><name>.png``), then all stacked (``<prefix>overview.png``)."""
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for name, draw in panels.items():
        fig, (ax,) = _new_figure(1, title)
        draw(ax)
        ax.set_xlim(0.0, t_max)
        _legend(ax)
        paths.append(_save(fig, out / f'{prefix}{name}.png'))
    fig, axes = _new_figure(len(panels), title)
    for draw, ax in zip(panels.values(), axes, strict=True):
        draw(ax)
        _legend(ax)
    axes[0].set_xlim(0.0, t_max)
    for ax in axes[:-1]:
        ax.tick_params(labelbottom=False)
    paths.append(_save(fig, out / f'{prefix}overview.png'))
    return paths


def plot_run(run: RunData, out_dir: Path, *, title: str | None = None) -> list[Path]:
    """Draw the papers' panels of ``run`` into ``out_dir`` (created if needed).

    Writes one PNG per panel (``position.png``, ``error.png``,
    ``pressures.png``, ``control.png``, ``valves.png``; see :data:`PANELS`)
    and ``overview.png`` with all panels stacked on a shared time axis.
    Position and error in mm (force mode: N, with the mean over each PWM period the
    metrics take drawn over the raw force), pressures in bar absolute, u in [-1, 1],
    gates as step plots. Open loop (``run.mode``): the setpoint is the command u, drawn in
    the control panel; no reference in the position panel, no error panel. Empty signals
    give a "no data" panel. The error axis is scaled
    to the data from ``ERROR_SKIP_S`` on (a start-up transient beyond it is noted).

    Args:
        run: The run.
        out_dir: Where the PNG files go.
        title: Figure title; default the run's scenario name (from the bag's metadata).

    Returns:
        The written paths, panels first, ``overview.png`` last.
    """
    t0, t1 = _span(run)
    draw: dict[str, Callable[[Axes], None]] = {
        'position': lambda ax: _draw_position(ax, run, t0, t1),
        'error': lambda ax: _draw_error(ax, run, t0),
        'pressures': lambda ax: _draw_pressures(ax, run, t0),
        'control': lambda ax: _draw_control(ax, run, t0),
        'valves': lambda ax: _draw_valves(ax, run, t0, t1),
    }
    open_loop = run.mode == 'open_loop'
    return _write_panels(
        {name: draw[name] for name in PANELS if not (open_loop and name == 'error')},
        Path(out_dir),
        prefix='',
        title=run.scenario if title is None else title,
        t_max=max(t1 - t0, 1e-9),
    )


def plot_compare(
    run_a: RunData,
    run_b: RunData,
    out_dir: Path,
    *,
    labels: tuple[str, str] = ('A', 'B'),
    title: str = '',
    offset_s: float = 0.0,
) -> list[Path]:
    """Overlay two runs (e.g. simulated vs a real rig's bag) into ``out_dir``.

    Writes ``compare_position.png`` (both references and responses),
    ``compare_error.png`` (not for an open-loop run), ``compare_pressures.png`` and
    ``compare_overview.png`` (the panels stacked). Each run's time axis starts
    at its own first sample; B's is then shifted by ``offset_s`` [s] (B's events happen
    ``offset_s`` after A's, so B is drawn ``offset_s`` earlier).

    Returns:
        The written paths, ``compare_overview.png`` last.
    """
    (a0, a1), (b0, b1) = _span(run_a), _span(run_b)
    b0 += offset_s
    t_max = max(a1 - a0, b1 - b0, 1e-9)
    (la, lb), runs = labels, ((run_a, a0, a1), (run_b, b0, b1))
    styles = (
        {'ref': {'color': 'black', 'linestyle': '--'}, 'y': {'color': 'tab:blue'}, 'p': {}},
        {
            'ref': {'color': 'gray', 'linestyle': ':'},
            'y': {'color': 'tab:orange'},
            'p': {
                'a': {'color': _COLORS['a'], 'linestyle': '--'},
                'b': {'color': _COLORS['b'], 'linestyle': '--'},
                'supply': {'color': _COLORS['supply'], 'linestyle': '-.'},
            },
        },
    )
    quantity, scale, unit = _units(run_a)

    def position(ax: Axes) -> None:
        for (run, t0, t1), label, style in zip(runs, labels, styles, strict=True):
            _draw_reference(ax, run, t0, t1, scale, f'{label} reference', **style['ref'])
        for (run, t0, _), label, style in zip(runs, labels, styles, strict=True):
            _line(ax, measured_series(run)[0], t0, scale, label=label, **style['y'])
        ax.set_ylabel(f'{quantity} [{unit}]')

    def error(ax: Axes) -> None:
        drawn = []
        for (run, t0, _), label, style in zip(runs, labels, styles, strict=True):
            err = tracking_error(run.setpoint, measured_series(run)[0])
            _line(ax, err, t0, scale, label=label, **style['y'])
            drawn.append((err, t0))
        _scale_to_data(ax, drawn, scale, unit)
        ax.axhline(0.0, color='gray', linewidth=0.5)
        ax.set_ylabel(f'Error [{unit}]')

    def pressures(ax: Axes) -> None:
        _draw_pressures(ax, run_a, a0, la, **styles[0]['p'])
        _draw_pressures(ax, run_b, b0, lb, **styles[1]['p'])

    panels = {'position': position, 'error': error, 'pressures': pressures}
    if 'open_loop' in (run_a.mode, run_b.mode):  # no tracking error to compare
        del panels['error']
    return _write_panels(
        panels,
        Path(out_dir),
        prefix='compare_',
        title=title,
        t_max=t_max,
    )
