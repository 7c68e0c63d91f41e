"""``pneumatic-rig validate``: every paper scenario, the paper's figures beside ours.

Written to VALIDATION.md.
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


def validate(
    out_dir: Path,
    *,
    scenarios: Sequence[str] | None = None,
    simulate: Callable[..., dict] | None = None,
    progress: bool = True,
) -> str:
    """Simulate every scenario with a ``paper`` section; write ``out_dir/VALIDATION.md``.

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
    lines = [
        '# Validation against the papers',
        '',
        "Each scenario simulated with `pneumatic-rig simulate`; the paper's figure beside ours.",
        '',
    ]
    summary: list[tuple[str, int, int]] = []
    for name in names:
        scenario = load_scenario(name)
        metrics = simulate(name, out_dir / name, progress=progress)
        paper = dict(scenario.paper)
        source = str(paper.pop('source', ''))
        lines += [
            f'## {name}',
            '',
            scenario.description + (f' — paper: {source}' if source else ''),
            '',
            '| metric | paper | ours | |',
            '|---|---|---|---|',
        ]
        passed = total = 0
        for key, spec in paper.items():
            ours = metrics.get(key)
            text, ok = check_metric(ours, spec, source=str(scenario.path), key=key)
            total += 1
            passed += bool(ok)
            shown = (
                'n/a'
                if ours is None
                else (
                    f'{ours:.4g}' if isinstance(ours, float) and math.isfinite(ours) else str(ours)
                )
            )
            verdict = 'ok' if ok else ('—' if ok is None else '**off**')
            lines.append(f'| `{key}` | {text} | {shown} | {verdict} |')
        if not total:
            lines.append(
                '| (the paper publishes no figures for this run: compare the plots) | | | |'
            )
        lines += ['', f'![overview]({name}/overview.png)', '']
        summary.append((name, passed, total))
    lines[4:4] = (
        ['| scenario | paper figures met |', '|---|---|']
        + [f'| {n} | {p} / {t} |' for n, p, t in summary]
        + ['']
    )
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
