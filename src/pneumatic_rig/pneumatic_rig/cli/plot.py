"""``pneumatic-rig plot BAG --out DIR``: the papers' panels from a bag."""

from __future__ import annotations

import argparse
from pathlib import Path

HELP = "draw the papers' panels from a bag"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from pneumatic_rig.analysis.run_data import MODES

    parser.add_argument('bag', type=Path, metavar='BAG')
    parser.add_argument('--out', type=Path, required=True, metavar='DIR')
    parser.add_argument(
        '--mode',
        choices=MODES,
        help='control mode of the run (default: from the bag, else position)',
    )


def main(args: argparse.Namespace) -> int:
    from pneumatic_rig.analysis.bag import read_bag
    from pneumatic_rig.analysis.plots import plot_run

    run = read_bag(args.bag)
    if args.mode:
        run.mode = args.mode
    args.out.mkdir(parents=True, exist_ok=True)
    for path in plot_run(run, args.out):  # titled with the bag's scenario (its metadata)
        print(path)
    return 0
