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

from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from pneumatic_rig.analysis.metrics import tracking_error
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
_PA_PER_BAR = 1e5
_COLORS = {'a': 'tab:blue', 'b': 'tab:red', 'ref': 'black', 'supply': 'tab:gray'}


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
    ax: Axes, ts: TimeSeries, t0: float, scale: float = 1.0, offset: float = 0.0, **kw: Any
) -> None:
    """Draw ``ts`` (times relative to ``t0`` [s], values × ``scale`` + ``offset``), decimated."""
    if len(ts) == 0:
        return
    t, y = decimate_minmax(ts.t, ts.y.astype(np.float64))
    kw.setdefault('linewidth', 1.0)
    ax.plot(_rel(t, t0), y * scale + offset, **kw)


def _steps(
    ax: Axes,
    ts: TimeSeries,
    t0: float,
    end_s: float,
    scale: float = 1.0,
    offset: float = 0.0,
    **kw: Any,
) -> None:
    """Draw a held signal as an exact step plot up to ``end_s`` [s]."""
    if len(ts) == 0:
        return
    t, y = step_points(ts, end_s)
    ax.plot(_rel(t, t0), y * scale + offset, drawstyle='steps-post', linewidth=1.0, **kw)


def _measured(run: RunData) -> TimeSeries:
    return run.piston_effort if run.mode == 'force' else run.encoder_position


def _units(run: RunData) -> tuple[str, float, str]:
    """(quantity, scale from SI, unit) of the reference / reported signal."""
    if run.mode == 'force':
        return 'Force', 1.0, 'N'
    return 'Position', 1e3, 'mm'


def _no_data(ax: Axes) -> None:
    ax.text(0.5, 0.5, 'no data', transform=ax.transAxes, ha='center', va='center', color='gray')


def _legend(ax: Axes) -> None:
    """Legend in one row above the panel (never over the data)."""
    if ax.get_legend_handles_labels()[0]:
        ax.legend(
            loc='lower right',
            bbox_to_anchor=(1.0, 1.0),
            ncols=6,
            fontsize='small',
            frameon=False,
            borderaxespad=0.1,
            handlelength=1.8,
            columnspacing=1.2,
        )


def _draw_position(ax: Axes, run: RunData, t0: float, t1: float, label: str = '') -> None:
    quantity, scale, unit = _units(run)
    meas = _measured(run)
    prefix = f'{label} ' if label else ''
    _steps(
        ax,
        run.setpoint,
        t0,
        t1,
        scale,
        color=_COLORS['ref'],
        linestyle='--',
        label=f'{prefix}reference',
    )
    _line(ax, meas, t0, scale, label=f'{prefix}{"force" if run.mode == "force" else "position"}')
    if not len(meas) and not len(run.setpoint):
        _no_data(ax)
    ax.set_ylabel(f'{quantity} [{unit}]')


def _draw_error(ax: Axes, run: RunData, t0: float, label: str = '') -> None:
    quantity, scale, unit = _units(run)
    err = tracking_error(run.setpoint, _measured(run))
    _line(ax, err, t0, scale, label=label or None)
    if not len(err):
        _no_data(ax)
    ax.axhline(0.0, color='gray', linewidth=0.5)
    ax.set_ylabel(f'Error [{unit}]')


def _draw_pressures(ax: Axes, run: RunData, t0: float, label: str = '', **kw: Any) -> None:
    prefix = f'{label} ' if label else ''
    scale = 1.0 / _PA_PER_BAR
    _line(
        ax,
        run.pressure_a,
        t0,
        scale,
        label=f'{prefix}chamber a',
        **kw.get('a', {'color': _COLORS['a']}),
    )
    _line(
        ax,
        run.pressure_b,
        t0,
        scale,
        label=f'{prefix}chamber b',
        **kw.get('b', {'color': _COLORS['b']}),
    )
    _line(
        ax,
        run.supply_pressure,
        t0,
        scale,
        label=f'{prefix}supply',
        **kw.get('supply', {'color': _COLORS['supply'], 'linestyle': ':'}),
    )
    if not (len(run.pressure_a) or len(run.pressure_b) or len(run.supply_pressure)):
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
    _steps(ax, run.gate_a, t0, t1, 1.0, 1.5, color=_COLORS['a'])
    _steps(ax, run.gate_b, t0, t1, 1.0, 0.0, color=_COLORS['b'])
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
    top_in = 0.3 + (0.3 if title else 0.0)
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
        fig.suptitle(title, fontsize='medium', y=1.0 - 0.08 / height_in, va='top')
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


def plot_run(run: RunData, out_dir: Path, *, title: str = '') -> list[Path]:
    """Draw the papers' panels of ``run`` into ``out_dir`` (created if needed).

    Writes one PNG per panel (``position.png``, ``error.png``,
    ``pressures.png``, ``control.png``, ``valves.png``; see :data:`PANELS`)
    and ``overview.png`` with all panels stacked on a shared time axis.
    Position and error in mm (force mode: N), pressures in bar absolute,
    u in [-1, 1], gates as step plots. Empty signals give a "no data" panel.

    Returns:
        The written paths, panels first, ``overview.png`` last.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    t0, t1 = _span(run)
    draw = {
        'position': lambda ax: _draw_position(ax, run, t0, t1),
        'error': lambda ax: _draw_error(ax, run, t0),
        'pressures': lambda ax: _draw_pressures(ax, run, t0),
        'control': lambda ax: _draw_control(ax, run, t0),
        'valves': lambda ax: _draw_valves(ax, run, t0, t1),
    }
    paths = []
    for name in PANELS:
        fig, (ax,) = _new_figure(1, title)
        draw[name](ax)
        ax.set_xlim(0.0, max(t1 - t0, 1e-9))
        _legend(ax)
        paths.append(_save(fig, out / f'{name}.png'))
    fig, axes = _new_figure(len(PANELS), title)
    for name, ax in zip(PANELS, axes, strict=True):
        draw[name](ax)
        _legend(ax)
    axes[0].set_xlim(0.0, max(t1 - t0, 1e-9))
    for ax in axes[:-1]:
        ax.tick_params(labelbottom=False)
    paths.append(_save(fig, out / 'overview.png'))
    return paths


def plot_compare(
    run_a: RunData,
    run_b: RunData,
    out_dir: Path,
    *,
    labels: tuple[str, str] = ('A', 'B'),
    title: str = '',
) -> list[Path]:
    """Overlay two runs (e.g. simulated vs a real rig's bag) into ``out_dir``.

    Writes ``compare_position.png`` (both references and responses),
    ``compare_error.png``, ``compare_pressures.png`` and
    ``compare_overview.png`` (the three stacked). Each run's time axis starts
    at its own first sample.

    Returns:
        The written paths, ``compare_overview.png`` last.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    (a0, a1), (b0, b1) = _span(run_a), _span(run_b)
    t_max = max(a1 - a0, b1 - b0, 1e-9)
    la, lb = labels
    styles_b = {
        'a': {'color': _COLORS['a'], 'linestyle': '--'},
        'b': {'color': _COLORS['b'], 'linestyle': '--'},
        'supply': {'color': _COLORS['supply'], 'linestyle': '-.'},
    }

    def position(ax: Axes) -> None:
        quantity, scale, unit = _units(run_a)
        _steps(
            ax,
            run_a.setpoint,
            a0,
            a1,
            scale,
            color='black',
            linestyle='--',
            label=f'{la} reference',
        )
        _steps(
            ax, run_b.setpoint, b0, b1, scale, color='gray', linestyle=':', label=f'{lb} reference'
        )
        _line(ax, _measured(run_a), a0, scale, color='tab:blue', label=la)
        _line(ax, _measured(run_b), b0, scale, color='tab:orange', label=lb)
        ax.set_ylabel(f'{quantity} [{unit}]')

    def error(ax: Axes) -> None:
        _, scale, unit = _units(run_a)
        _line(
            ax,
            tracking_error(run_a.setpoint, _measured(run_a)),
            a0,
            scale,
            color='tab:blue',
            label=la,
        )
        _line(
            ax,
            tracking_error(run_b.setpoint, _measured(run_b)),
            b0,
            scale,
            color='tab:orange',
            label=lb,
        )
        ax.axhline(0.0, color='gray', linewidth=0.5)
        ax.set_ylabel(f'Error [{unit}]')

    def pressures(ax: Axes) -> None:
        _draw_pressures(ax, run_a, a0, la)
        _draw_pressures(ax, run_b, b0, lb, **styles_b)

    panels = {'position': position, 'error': error, 'pressures': pressures}
    paths = []
    for name, draw in panels.items():
        fig, (ax,) = _new_figure(1, title)
        draw(ax)
        ax.set_xlim(0.0, t_max)
        _legend(ax)
        paths.append(_save(fig, out / f'compare_{name}.png'))
    fig, axes = _new_figure(len(panels), title)
    for draw, ax in zip(panels.values(), axes, strict=True):
        draw(ax)
        _legend(ax)
    axes[0].set_xlim(0.0, t_max)
    for ax in axes[:-1]:
        ax.tick_params(labelbottom=False)
    paths.append(_save(fig, out / 'compare_overview.png'))
    return paths
