"""What ``replay`` and ``identify`` leave in ``--out``: plots, ``report.md``, the table printed.

Plots (PNG, the papers' panels: position, chamber pressures): recorded vs replayed
(``replay_position.png``, ``replay_pressures.png``); recorded vs simulated before and after a
fit (``fit_position.png``, ``fit_pressures.png``) and the residuals after it, normalised by
the sensor noise, with their RMS over 0.5 s windows (``fit_residuals.png``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from pneumatic_rig_model.replay import CHANNELS

from pneumatic_rig.analysis.identification import (
    UNDETERMINED_RELATIVE_STD,
    Identification,
    Recording,
    errors_of,
)

__all__ = ['plot_fit', 'plot_replay', 'replay_table', 'report_markdown', 'fit_table']

_SCALE = {
    'position': (1e3, 'mm'),
    'pressure_a': (1e-5, 'bar abs'),
    'pressure_b': (1e-5, 'bar abs'),
}
_PRESSURES = ('pressure_a', 'pressure_b')
_LABEL = {'position': 'position', 'pressure_a': 'chamber a', 'pressure_b': 'chamber b'}


def _figure(rows: int, title: str) -> tuple[Any, Any]:
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(rows, 1, figsize=(10, 2.6 * rows + 0.6), sharex=True, squeeze=False)
    fig.suptitle(title)
    return fig, [row[0] for row in axes]


def _save(fig: Any, path: Path) -> Path:
    import matplotlib.pyplot as plt

    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def _panels(
    recording: Recording,
    curves: Sequence[tuple[str, np.ndarray, dict[str, Any]]],
    channels: Sequence[str],
    title: str,
    path: Path,
) -> list[Path]:
    """Recorded vs ``curves``, a panel for each of ``channels`` recorded; none: no plot, ``[]``."""
    channels = [c for c in channels if c in recording.readings]
    if not channels:
        return []
    t = recording.sample_time_s
    fig, axes = _figure(len(channels), title)
    for ax, channel in zip(axes, channels, strict=True):
        scale, unit = _SCALE[channel]
        times = t[recording.indices[channel]]
        ax.plot(times, recording.readings[channel] * scale, color='0.3', lw=1.2, label='recorded')
        for label, predicted, style in curves:
            column = predicted[recording.indices[channel], CHANNELS.index(channel)]
            ax.plot(times, column * scale, label=label, **style)
        ax.set_ylabel(f'{_LABEL[channel]} [{unit}]')
        ax.grid(alpha=0.3)
        ax.legend(loc='best', fontsize=8)
    axes[-1].set_xlabel("time from the replay's start [s]")
    return [_save(fig, path)]


def plot_replay(recording: Recording, predicted: np.ndarray, out_dir: Path) -> list[Path]:
    """Recorded vs replayed position (and its error), and the chamber pressures."""
    paths = []
    curves = [('replayed', predicted, {'color': 'tab:red', 'lw': 0.9})]
    if 'position' in recording.readings:
        fig, (ax, ax_err) = _figure(2, f'replay of {recording.name}: position')
        t = recording.sample_time_s[recording.indices['position']]
        ax.plot(t, recording.readings['position'] * 1e3, color='0.3', lw=1.2, label='recorded')
        ax.plot(
            t,
            predicted[recording.indices['position'], 0] * 1e3,
            color='tab:red',
            lw=0.9,
            label='replayed',
        )
        ax.set_ylabel('position [mm]')
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3)
        err = errors_of(recording, predicted)['position']
        ax_err.plot(t, err * 1e3, color='tab:red', lw=0.8)
        ax_err.set_ylabel('replayed - recorded [mm]')
        ax_err.set_xlabel('time from the first reading [s]')
        ax_err.grid(alpha=0.3)
        paths.append(_save(fig, out_dir / 'replay_position.png'))
    paths += _panels(
        recording,
        curves,
        _PRESSURES,
        f'replay of {recording.name}: chamber pressures',
        out_dir / 'replay_pressures.png',
    )
    return paths


def plot_fit(identification: Identification, out_dir: Path) -> list[Path]:
    """Recorded vs before / after the fit, and the normalised residuals after it."""
    rec = identification.recording
    curves = [
        (
            'before (rig file)',
            identification.predicted_before,
            {'color': 'tab:blue', 'lw': 0.8, 'ls': '--'},
        ),
        ('after the fit', identification.predicted_after, {'color': 'tab:red', 'lw': 0.9}),
    ]
    paths = [
        *_panels(
            rec,
            curves,
            ['position'],
            f'identification from {rec.name}: position',
            out_dir / 'fit_position.png',
        ),
        *_panels(
            rec,
            curves,
            _PRESSURES,
            f'identification from {rec.name}: chamber pressures',
            out_dir / 'fit_pressures.png',
        ),
    ]
    channels = [c for c in CHANNELS if c in rec.readings]
    err = errors_of(rec, identification.predicted_after)
    fig, axes = _figure(len(channels), f'residuals after the fit ({rec.name}), / sensor noise std')
    for ax, channel in zip(axes, channels, strict=True):
        t = rec.sample_time_s[rec.indices[channel]]
        r = err[channel] / identification.sigmas[channel]
        ax.plot(t, r, color='0.5', lw=0.5, label='residual')
        edges = np.arange(0.0, rec.duration_s + 0.5, 0.5)
        which = np.minimum(np.digitize(t, edges) - 1, len(edges) - 2)  # the end in the last
        rms = [
            math.sqrt(float(np.mean(r[which == k] ** 2))) if np.any(which == k) else np.nan
            for k in range(len(edges) - 1)
        ]
        # each window's RMS over the whole window, the last (partial) one included
        ax.stairs(rms, edges, baseline=None, color='tab:red', label='RMS over 0.5 s')
        ax.set_ylabel(f'{_LABEL[channel]} [std]')
        ax.grid(alpha=0.3)
        ax.legend(loc='best', fontsize=8)
    axes[-1].set_xlabel("time from the replay's start [s]")
    paths.append(_save(fig, out_dir / 'fit_residuals.png'))
    return paths


def _g(value: float | None, unit: str = '') -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return '-'
    return f'{value:.4g}{unit}'


def replay_table(summary: Mapping[str, Any]) -> list[str]:
    """The replay's comparison as lines of a table (what ``replay`` prints)."""
    rows = [
        ('duration_s', summary['duration_s'], 's'),
        ('rms_position_error_m', summary['rms_position_error_m'], 'm'),
        ('max_position_error_m', summary['max_position_error_m'], 'm'),
        ('rms_pressure_a_error_pa', summary['rms_pressure_a_error_pa'], 'Pa'),
        ('max_pressure_a_error_pa', summary['max_pressure_a_error_pa'], 'Pa'),
        ('rms_pressure_b_error_pa', summary['rms_pressure_b_error_pa'], 'Pa'),
        ('max_pressure_b_error_pa', summary['max_pressure_b_error_pa'], 'Pa'),
        ('position_noise_std_m', summary['position_noise_std_m'], 'm'),
        ('pressure_noise_std_pa', summary['pressure_noise_std_pa'], 'Pa'),
    ]
    lines = [
        f'replay of {summary["bag"]} ({summary["gate_edges"]} gate edges, '
        f'{summary["samples"]} readings)'
    ]
    lines += [f'  {name:28s} {_g(value)}' for name, value, _ in rows]
    return lines


def fit_table(identification: Identification) -> list[str]:
    """The fitted values as a markdown table."""
    lines = [
        '| key | initial | fitted | std | std / value | bounds | determined |',
        '|---|---|---|---|---|---|---|',
    ]
    for k, key in enumerate(identification.keys):
        fitted, std = float(identification.fitted[k]), float(identification.std[k])
        relative = std / abs(fitted) * 100 if fitted and math.isfinite(std) else None
        status = 'yes' if identification.determined[k] else f'**no**: {identification.reasons[k]}'
        lines.append(
            f'| `{key.name}` | {key.initial:.5g} | {fitted:.5g} | {_g(std)} | '
            f'{_g(relative, " %")} | {_g(key.bounds[0])} : {_g(key.bounds[1])} | {status} |'
        )
    return lines


def report_markdown(
    identification: Identification, *, rig: str, plots: Sequence[Path] = ()
) -> str:
    """``report.md``: the recording, the fit, the table, correlations, residuals, plots."""
    ident = identification
    rec = ident.recording
    lines = [
        f'# Identification from {rec.name}',
        '',
        f'Rig file: `{rig}`. Recording: {rec.duration_s:.3f} s, {len(rec.sample_time_s)} '
        f'readings, {rec.schedule.edges} gate edges. Fit: scipy.optimize.least_squares (trf), '
        f'{ident.iterations} iterations, {ident.evaluations} evaluations, '
        f'{ident.candidates} candidates replayed, {ident.wall_time_s:.1f} s; {ident.status}',
        '',
        '## Fitted values',
        '',
        *fit_table(ident),
        '',
        'Standard deviations from the Jacobian at the fit, (J^T J)^-1 J^T S J (J^T J)^-1 with '
        f"S the residuals' covariance over {ident.correlation_lag} lags (Newey-West: the "
        'filtered readings and any model error are correlated in time). A value is '
        f'**not determined** when its std exceeds {100 * UNDETERMINED_RELATIVE_STD:.0f} % of '
        'it, when the recording does not show it (rank-deficient Jacobian) or when the fit '
        'ends on a bound: do not use it, change the excitation (docs/CALIBRATION.md).',
        '',
        '## Correlations',
        '',
    ]
    names = [f'`{k.flat}`' + (f'[{k.index}]' if k.index is not None else '') for k in ident.keys]
    lines.append('| | ' + ' | '.join(names) + ' |')
    lines.append('|---' * (len(names) + 1) + '|')
    for name, row in zip(names, ident.correlation, strict=True):
        lines.append(f'| {name} | ' + ' | '.join(_g(float(v)) for v in row) + ' |')
    lines += [
        '',
        '## Residuals (simulated - recorded)',
        '',
        '| channel | noise std | RMS before | RMS after |',
        '|---|---|---|---|',
    ]
    for c in CHANNELS:
        if c in rec.readings:
            unit = 'm' if c == 'position' else 'Pa'
            lines.append(
                f'| {c} | {_g(ident.sigmas[c], " " + unit)} | '
                f'{_g(ident.rms_before[c], " " + unit)} | {_g(ident.rms_after[c], " " + unit)} |'
            )
    lines += [
        '',
        f'Normalised RMS (1 = the sensor noise): {ident.normalised_rms_before:.3g} before, '
        f'{ident.normalised_rms_after:.3g} after: '
        + (
            'close to the sensor noise, the model explains the recording.'
            if ident.normalised_rms_after <= 1.5
            else 'well above 1, so the model misses something the recording holds (a leak, '
            'a parameter not fitted): the windows below show where.'
        ),
        '',
        '## Where the residuals are (after the fit, worst 0.5 s windows)',
        '',
        '| from [s] | to [s] | normalised RMS | position RMS | pressure a RMS | pressure b RMS |',
        '|---|---|---|---|---|---|',
    ]
    for w in ident.windows:
        lines.append(
            f'| {w["start_s"]:.1f} | {w["end_s"]:.1f} | {w["normalised_rms"]:.3g} | '
            f'{_g(w.get("rms_position_m"), " m")} | {_g(w.get("rms_pressure_a_pa"), " Pa")} | '
            f'{_g(w.get("rms_pressure_b_pa"), " Pa")} |'
        )
    if plots:
        lines += ['', '## Plots', '']
        lines += [f'![{p.stem}]({p.name})' for p in plots]
    return '\n'.join(lines) + '\n'
