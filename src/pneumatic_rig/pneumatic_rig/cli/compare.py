"""``pneumatic-rig compare BAG_A BAG_B --out DIR``: two runs aligned, overlaid and differenced.

The alignment and the differences are ``analysis/comparison.py``; this verb reads the
bags, prints the tables and writes ``DIR/differences.json``, ``DIR/compare.json`` (the
metrics of both runs and their differences) and the overlay plots ``DIR/compare_*.png``.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from pneumatic_rig.analysis.comparison import Comparison

HELP = 'align two bags in time, overlay them and difference them (e.g. real rig vs simulation)'
DESCRIPTION = (
    'align two bags in time (on their first reference change, or --offset-s), overlay them '
    "and difference them: the papers' experimental vs simulation figures. Prints the "
    'position and pressure differences over the overlapping time and the metrics of both; '
    'writes DIR/differences.json, DIR/compare.json and DIR/compare_*.png'
)

#: How the printed difference table shows each signal: (row name, SI unit -> shown unit, scale).
_SHOWN = {
    'setpoint': ('setpoint', None),
    'position': ('position', ('mm', 1e3)),
    'pressure_a': ('pressure a', ('bar', 1e-5)),
    'pressure_b': ('pressure b', ('bar', 1e-5)),
    'force': ('force', ('N', 1.0)),
}


@dataclass
class CompareResult:
    """What :func:`compare` produced: the alignment and differences, the metric table, files."""

    comparison: Comparison
    metrics: dict[str, dict[str, Any]]
    plots: list[Path]


def default_labels(bag_a: Path, bag_b: Path) -> tuple[str, str]:
    """Labels from the paths: a bag named ``run`` (``DIR/run``) by its folder ``DIR``.

    Two equal names get `` (A)`` and `` (B)``.
    """

    def name(path: Path) -> str:
        path = Path(path).resolve()
        return path.parent.name if path.name == 'run' and path.parent.name else path.name

    a, b = name(bag_a), name(bag_b)
    return (f'{a} (A)', f'{b} (B)') if a == b else (a, b)


def compare(
    bag_a: Path,
    bag_b: Path,
    out_dir: Path,
    *,
    labels: tuple[str, str],
    offset_s: float | None = None,
) -> CompareResult:
    """Align, difference and overlay two bags into ``out_dir``.

    Raises:
        ComparisonError: No reference change to align on and no ``offset_s``
            (naming the bag), or equal labels.
        BagError: A bag cannot be read.
    """
    from pneumatic_rig.analysis.bag import read_bag
    from pneumatic_rig.analysis.comparison import aligned_runs, compare_runs, metric_differences
    from pneumatic_rig.analysis.metrics import compute_metrics
    from pneumatic_rig.analysis.plots import plot_compare

    run_a, run_b = read_bag(bag_a), read_bag(bag_b)
    comparison = compare_runs(
        run_a, run_b, labels=labels, offset_s=offset_s, names=(str(bag_a), str(bag_b))
    )
    metrics = metric_differences(compute_metrics(run_a), compute_metrics(run_b), labels)
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / 'differences.json').write_text(
        json.dumps(comparison.to_dict(), indent=2) + '\n', encoding='utf-8'
    )
    (out_dir / 'compare.json').write_text(json.dumps(metrics, indent=2) + '\n', encoding='utf-8')
    shown_a, shown_b = aligned_runs(run_a, run_b, comparison)
    plots = plot_compare(
        shown_a,
        shown_b,
        out_dir,
        labels=labels,
        title=f'{labels[0]} vs {labels[1]}, {_alignment_text(comparison)}',
    )
    return CompareResult(comparison=comparison, metrics=metrics, plots=plots)


def _alignment_text(comparison: Comparison) -> str:
    from pneumatic_rig.analysis.comparison import ALIGN_REFERENCE

    la, lb = comparison.labels
    how = (
        f'aligned on the first reference change ({la} {comparison.change_a_s:.3f} s, '
        f'{lb} {comparison.change_b_s:.3f} s)'
        if comparison.aligned_on == ALIGN_REFERENCE
        else 'aligned by the given offset'
    )
    return f'{how}: {lb} is {comparison.offset_s:+.3f} s from {la}'


def _cell(value: Any, scale: float = 1.0, width: int = 12) -> str:
    if isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value):
        return f'{value * scale:{width}.6g}'
    return f'{"n/a" if value is None else str(value):>{width}s}'


def difference_lines(comparison: Comparison) -> list[str]:
    """The printed table of differences over the overlap (position in mm, pressures in bar)."""
    la, lb = comparison.labels
    lines = [
        _alignment_text(comparison),
        f'overlap: {comparison.overlap_start_s:.3f} .. {comparison.overlap_end_s:.3f} s '
        f'of {la} ({comparison.overlap_s:.3f} s)',
        f'{f"difference {lb} - {la}":28s} {"rms":>12s} {"max |diff|":>12s} {"mean":>12s}',
    ]
    for diff in comparison.differences:
        row, shown = _SHOWN.get(diff.signal, (diff.signal, None))
        unit, scale = shown if shown else (diff.unit, 1.0)
        name = f'{row} [{unit}]' if unit else row
        cells = (diff.rms, diff.max_abs, diff.mean)
        lines.append(f'{name:28s} ' + ' '.join(_cell(c, scale) for c in cells))
    return lines


def metric_lines(table: dict[str, dict[str, Any]], labels: tuple[str, str]) -> list[str]:
    """The printed metric table (scalar metrics only; the rest is in compare.json)."""
    la, lb = labels
    rows = {
        key: [row[la], row[lb], row['difference']]
        for key, row in table.items()
        if not any(isinstance(c, (list, dict)) for c in (row[la], row[lb]))
    }
    texts = [str(c) for cells in rows.values() for c in cells if isinstance(c, str)]
    width = max([12, len(la), len(lb)] + [len(t) for t in texts])
    lines = [f'{"metric":28s} {la:>{width}s} {lb:>{width}s} {"difference":>{width}s}']
    for key, cells in rows.items():
        lines.append(f'{key:28s} ' + ' '.join(_cell(c, width=width) for c in cells))
    return lines


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('bag_a', type=Path, metavar='BAG_A')
    parser.add_argument('bag_b', type=Path, metavar='BAG_B')
    parser.add_argument('--out', type=Path, required=True, metavar='DIR')
    parser.add_argument(
        '--labels',
        nargs=2,
        metavar=('LABEL_A', 'LABEL_B'),
        help="names of the two runs in the tables, JSON and legends (default: the bags' "
        'folder names; DIR for a bag DIR/run)',
    )
    parser.add_argument(
        '--offset-s',
        type=float,
        metavar='SECONDS',
        help="align by this offset instead: BAG_B's events happen SECONDS after BAG_A's "
        "(times from each bag's start; default: align on the first reference change)",
    )


def main(args: argparse.Namespace) -> int:
    from pneumatic_rig.analysis.comparison import ComparisonError
    from pneumatic_rig.cli.main import EXIT_CONFIG

    labels = (
        (args.labels[0], args.labels[1]) if args.labels else default_labels(args.bag_a, args.bag_b)
    )
    try:
        result = compare(args.bag_a, args.bag_b, args.out, labels=labels, offset_s=args.offset_s)
    except ComparisonError as error:
        print(f'error: {error}', file=sys.stderr)
        return EXIT_CONFIG
    print('\n'.join(difference_lines(result.comparison)))
    print()
    print('\n'.join(metric_lines(result.metrics, labels)))
    print(f'plots, differences.json and compare.json in {args.out}')
    return 0
