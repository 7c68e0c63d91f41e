"""``pneumatic-rig compare BAG_A BAG_B --out DIR``: overlay two bags, difference their metrics."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

HELP = 'overlay two bags and difference their metrics (e.g. real rig vs simulation)'
DESCRIPTION = (
    "overlay two bags and difference their metrics: the papers' experimental vs simulation figures"
)


def compare_bags(bag_a: Path, bag_b: Path, out_dir: Path, *, labels: tuple[str, str]) -> dict:
    """Overlay plots and metric differences (``b - a``) of two bags; ``out_dir/compare.json``."""
    from pneumatic_rig.analysis.bag import read_bag
    from pneumatic_rig.analysis.metrics import compute_metrics
    from pneumatic_rig.analysis.plots import plot_compare

    run_a, run_b = read_bag(bag_a), read_bag(bag_b)
    out_dir.mkdir(parents=True, exist_ok=True)
    metrics_a, metrics_b = compute_metrics(run_a), compute_metrics(run_b)
    table = {}
    for key, a in metrics_a.items():
        b = metrics_b.get(key)
        numeric = (
            isinstance(a, (int, float)) and isinstance(b, (int, float)) and not isinstance(a, bool)
        )
        table[key] = {labels[0]: a, labels[1]: b, 'difference': (b - a) if numeric else None}
    (out_dir / 'compare.json').write_text(json.dumps(table, indent=2) + '\n', encoding='utf-8')
    plot_compare(run_a, run_b, out_dir, labels=labels, title=f'{labels[0]} vs {labels[1]}')
    return table


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('bag_a', type=Path, metavar='BAG_A')
    parser.add_argument('bag_b', type=Path, metavar='BAG_B')
    parser.add_argument('--out', type=Path, required=True, metavar='DIR')
    parser.add_argument(
        '--labels',
        nargs=2,
        metavar=('LABEL_A', 'LABEL_B'),
        help='legend labels (default: the bag names)',
    )


def main(args: argparse.Namespace) -> int:
    labels = (
        (args.labels[0], args.labels[1]) if args.labels else (args.bag_a.name, args.bag_b.name)
    )
    table = compare_bags(args.bag_a, args.bag_b, args.out, labels=labels)
    print(f'{"metric":28s} {labels[0]:>14s} {labels[1]:>14s} {"difference":>14s}')
    for key, row in table.items():
        cells = [row[labels[0]], row[labels[1]], row['difference']]
        print(
            f'{key:28s} '
            + ' '.join(f'{c:14.6g}' if isinstance(c, float) else f'{str(c):>14s}' for c in cells)
        )
    print(f'plots and compare.json in {args.out}')
    return 0
