"""``pneumatic-rig validate``: every paper scenario, the paper's figures beside ours.

Written to ``DIR/VALIDATION.md``: a summary table, then per scenario its figures (paper,
ours, met or off). A figure that is off says why (:data:`DEVIATIONS`, or ``why:`` beside
the figure in the scenario's ``paper`` section); one off without a recorded reason is
flagged as such. A scenario whose paper publishes no numbers says what the paper gives for
it instead, the figure's axes and what its text states (:data:`PAPER_GIVES`, or
``gives:`` in the scenario's ``paper`` section), with our metrics to read beside the plot.
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

from pneumatic_rig_model.errors import ConfigError

from pneumatic_rig.configuration.scenario import available_scenarios, load_scenario

HELP = 'run every paper scenario and write DIR/VALIDATION.md'
DESCRIPTION = "run every paper scenario and compare with the papers' figures"

#: How a paper figure is compared:
#: ``{max: v}``, ``{min: v}`` or ``{value: v, tolerance_percent: p}``.
CHECKS = ('max', 'min', 'value')
#: Keys of a scenario's ``paper`` section that are not figures.
PAPER_TEXT_KEYS = ('source', 'gives')

#: Why a paper figure is not met, per (scenario, metric): what was measured.
DEVIATIONS: dict[tuple[str, str], str] = {
    ('ipa_step', 'settling_time_s'): (
        "Table II's 5.8 s contradicts its own other figures, and no plausible parameter set "
        'gives it together with them. (1) It is 53 rise times (0.109 s) and longer than '
        "Fig. 7's own 0-5 s axis. A second-order response with Table II's 35.3 % overshoot "
        '(damping ratio 0.315) and 0.2083 s peak time (damped frequency 15.1 rad/s) settles '
        'into the 2 % band in 4 / (damping ratio x natural frequency) = 0.80 s; to need 5.8 s '
        'its decay rate would be 0.69 1/s, damping ratio 0.046, and it would overshoot 87 %. '
        'Ours settles as that estimate says. (2) Measured in this model (step 0.1 m, band '
        '2 mm, Kp 70 and Ki 250 unless named): the overshoot is the integral wound up during '
        'the flow-limited rise, and the same integral pulls the piston back into the band. '
        'Every gain pair that keeps 28-50 % overshoot (Kp 30-150, Ki 150-400) settles in '
        '0.61-1.13 s; lower Ki settles later only by giving up the overshoot (Ki 100: 16 %, '
        '1.5 s; Ki 20: 6.7 %, 2.5 s; Kp 30, Ki 5: 4.0 %, 5.5 s with a 1.2 % error left 9 s '
        "after the step, against Table II's 0.01 %). Static friction 50 -> 400 N (over half "
        'the 754 N the cap side pushes at 0.6 MPa gauge) moves settling from 0.93 to 1.46 s '
        'only; viscous friction 0-500 N s/m: 0.91-1.07 s. A load of 0.5-3 kg settles in '
        '0.93-0.94 s; from about 3.5 kg the loop may instead lock into a +-26-28 mm limit '
        'cycle that never settles (so does one with ten times the dead volumes): it settles '
        'within about 1 s or never, no load gives a slowly decaying ring. Orifices of 1.5-3 mm '
        "settle in 0.81-1.38 s but move the rise time off Table II's (0.31-0.075 s). (3) "
        'Only a band 10-20 times narrower than the usual 2 % puts ours in the seconds '
        '(ground-truth position: 0.2 % -> 2.0 s, 0.1 % -> 8.7 s, where hunting below one '
        'encoder count decides it); the paper names no band. So 5.8 s is kept as the paper '
        'states it, and reported off.'
    ),
}

#: Remarks beside figures that are met, per (scenario, metric).
NOTES: dict[tuple[str, str], str] = {
    ('ipa_step', 'steady_state_error_percent'): (
        'Table II states 0.01 %; checked against 0.1 % because one encoder count (0.169 mm) '
        'is 0.169 % of the 0.1 m step, so a reported position resolves no finer.'
    ),
}

#: What the paper gives for the scenarios it publishes no numbers for: axes and text.
PAPER_GIVES: dict[str, str] = {
    'ipa_open_loop_multisine': (
        'Faudzi 2012 Fig. 5, open loop: (a) the input, axis -1.5 to 1.5 over 0-100 s; (b) the '
        'output position, axis -0.01 to 0.01 m over 0-100 s. The text states the sample time '
        '(0.1 s) and that the open loop "gives big error from the input signal as no '
        'controller is being applied"; no frequency, amplitude or error value. Ours: the '
        'input is assumed (see the scenario file); an open-loop cylinder integrates its input '
        '(no position equilibrium), so ours wanders over much of the stroke and onto the cap '
        "end instead of keeping the figure's +-0.01 m: compare the plots."
    ),
    'ipa_sine': (
        'Faudzi 2012 Fig. 8: position axis -0.2 to 0.15 m over 0-120 s (Output, Input, '
        'Reference). The text states no number: the closed loop "give[s] better response '
        'compared to open-loop control system"; amplitude and frequency are not stated (ours '
        'assumed: +-0.09 m at 0.025 Hz about mid-stroke, see the scenario file).'
    ),
    'ipa_multistep': (
        'Faudzi 2012 Fig. 9: position axis -0.02 to 0.12 m over 0-120 s, levels between 0 and '
        '0.1 m (Output, Input, Reference). The text states no number ("The PI controller '
        'gives a better steady state response"); the staircase is assumed from the axes '
        "(ours shifted +0.05 m, see the scenario file). Table II's figures are the single "
        "step's (scenario ipa_step)."
    ),
    'ipa_force_multistep': (
        'Faudzi 2012 Fig. 10: force axis -20 to 120 N over 0-120 s (Output, Input, '
        'Reference). The text: "The output force of IPA follows the input given. However, '
        'some error is observed due to the mechanical friction from certain inaccurate '
        'parameters in the model"; no error value. The staircase (0-100 N in 20 N steps) is '
        'assumed from the axes (see the scenario file).'
    ),
}

#: Our metrics shown beside a scenario without paper numbers, when they apply.
BESIDE_THE_PLOT = (
    'steady_state_error_m',
    'steady_state_error_n',
    'max_abs_error_m',
    'max_abs_error_n',
    'rms_error_m',
    'rms_error_n',
    'overshoot_percent',
    'pressure_a_min_pa',
    'pressure_a_max_pa',
    'pressure_b_min_pa',
    'pressure_b_max_pa',
)


def check_metric(
    ours: float | None, spec: Mapping[str, Any], *, source: str, key: str
) -> tuple[str, bool | None]:
    """``(paper figure as text, whether ours meets it)``; None when we have no value."""
    if not isinstance(spec, Mapping) or not (set(spec) & set(CHECKS)):
        raise ConfigError(
            source,
            f'scenario.paper.{key}',
            'expected {max: v}, {min: v} or {value: v, tolerance_percent: p}',
        )
    if 'value' in spec:
        value, tolerance = float(spec['value']), float(spec.get('tolerance_percent', 20.0))
        text = f'{value:.4g} (±{tolerance:g} %)'
        ok = None if ours is None else abs(ours - value) <= abs(value) * tolerance / 100.0
    elif 'max' in spec:
        text = f'≤ {float(spec["max"]):.4g}'
        ok = None if ours is None else ours <= float(spec['max'])
    else:
        text = f'≥ {float(spec["min"]):.4g}'
        ok = None if ours is None else ours >= float(spec['min'])
    return text, ok


def _shown(value: Any) -> str:
    if value is None:
        return 'n/a'
    if isinstance(value, float):
        return f'{value:.4g}' if math.isfinite(value) else str(value)
    return str(value)


def _scenario_section(
    name: str, scenario: Any, metrics: Mapping[str, Any]
) -> tuple[list[str], str]:
    """The markdown of one scenario and its summary cell."""
    paper = dict(scenario.paper)
    source = str(paper.get('source', ''))
    figures = {k: v for k, v in paper.items() if k not in PAPER_TEXT_KEYS}
    figure = source.split('(', 1)[0].strip()
    shown_source = source if figures else figure
    lines = [
        f'## {name}',
        '',
        scenario.description + (f' — paper: {shown_source}' if shown_source else ''),
        '',
    ]
    if not source and not figures:  # by --scenarios: a scenario of no paper (identification)
        lines += ['**Not a paper scenario**: nothing to compare with.', '']
        lines += [f'![overview]({name}/overview.png)', '']
        return lines, 'not a paper scenario: its plots below'
    if not figures:
        gives = str(paper.get('gives') or PAPER_GIVES.get(name, ''))
        lines += [
            '**No numbers in the paper.** '
            + (gives or 'The paper gives the figure only: compare the plots.'),
            '',
        ]
        ours = [
            f'`{key}` {_shown(metrics.get(key))}'
            for key in BESIDE_THE_PLOT
            if metrics.get(key) is not None
        ]
        if ours:
            lines += ['Ours, to read beside the figure: ' + ', '.join(ours) + '.', '']
        lines += [f'![overview]({name}/overview.png)', '']
        return lines, f'no numbers published: {figure or "a figure"}; what it shows: below'
    lines += ['| metric | paper | ours | |', '|---|---|---|---|']
    passed = 0
    off: list[str] = []
    remarks: list[tuple[str, str]] = []
    for key, spec in figures.items():
        ours = metrics.get(key)
        text, ok = check_metric(ours, spec, source=str(scenario.path), key=key)
        passed += bool(ok)
        why = str(spec.get('why') or DEVIATIONS.get((name, key), ''))
        note = NOTES.get((name, key), '')
        if ok is False:
            off.append(key)
            remarks.append(
                (
                    key,
                    f'**off:** {why}'
                    if why
                    else '**off, and no reason is recorded**: a regression, or a '
                    'deviation still to be explained.',
                )
            )
            verdict = '**off** (why: below)'
        elif ok is None:
            verdict = '— (no value of ours)'
        else:
            verdict = 'ok (note below)' if note else 'ok'
            if note:
                remarks.append((key, note))
        lines.append(f'| `{key}` | {text} | {_shown(ours)} | {verdict} |')
    lines.append('')
    for key, remark in remarks:
        lines += [f'- `{key}`: {remark}', '']
    lines += [f'![overview]({name}/overview.png)', '']
    cell = f'{passed} / {len(figures)}'
    if off:
        cell += ' (off: ' + ', '.join(f'`{k}`' for k in off) + '; why: below)'
    return lines, cell


def validate(
    out_dir: Path,
    *,
    scenarios: Sequence[str] | None = None,
    simulate: Callable[..., dict] | None = None,
    progress: bool = True,
) -> str:
    """Simulate every scenario with a ``paper`` section; write ``out_dir/VALIDATION.md``.

    Args:
        out_dir: Output directory.
        scenarios: Only these, names or paths (default: every scenario with
            ``paper.source``); each one's run in ``out_dir/<its name>``.
        simulate: ``simulate(name, dir, progress=...) -> metrics`` (default:
            ``pneumatic-rig simulate``'s).
        progress: Show progress.

    Returns its path.
    """
    if simulate is None:
        from pneumatic_rig.cli.simulate import simulate_to as simulate
    out_dir.mkdir(parents=True, exist_ok=True)
    names = (
        list(scenarios)
        if scenarios
        else [n for n in available_scenarios() if 'source' in load_scenario(n).paper]
    )
    body: list[str] = []
    summary: list[tuple[str, str]] = []
    for name_or_path in names:
        scenario = load_scenario(name_or_path)
        metrics = simulate(name_or_path, out_dir / scenario.name, progress=progress)
        lines, cell = _scenario_section(scenario.name, scenario, metrics)
        body += lines
        summary.append((scenario.name, cell))
    lines = [
        '# Validation against the papers',
        '',
        "Each scenario simulated with `pneumatic-rig simulate`; the paper's figure beside ours. "
        'A figure that is off says why; a scenario whose paper publishes no numbers says what '
        'the paper gives for it.',
        '',
        '| scenario | paper figures met |',
        '|---|---|',
        *[f'| {n} | {c} |' for n, c in summary],
        '',
        *body,
    ]
    report = out_dir / 'VALIDATION.md'
    report.write_text('\n'.join(lines) + '\n', encoding='utf-8')
    return str(report)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('--out', type=Path, required=True, metavar='DIR')
    parser.add_argument('--scenarios', nargs='*', metavar='SCENARIO', help='only these')
    parser.add_argument('--quiet', action='store_true')


def main(args: argparse.Namespace) -> int:
    print(validate(args.out, scenarios=args.scenarios or None, progress=not args.quiet))
    return 0
