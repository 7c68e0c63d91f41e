"""``pneumatic-rig plot BAG --out DIR``: the papers' panels from a bag."""

from __future__ import annotations

import argparse
from pathlib import Path

from pneumatic_rig.cli.outputs import add_bag_arguments, read_run_bag

HELP = "draw the papers' panels from a bag"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_bag_arguments(parser)
    parser.add_argument('--out', type=Path, required=True, metavar='DIR')


def main(args: argparse.Namespace) -> int:
    from pneumatic_rig.analysis.plots import plot_run

    run = read_run_bag(args)
    args.out.mkdir(parents=True, exist_ok=True)
    for path in plot_run(run, args.out):  # titled with the bag's scenario (its metadata)
        print(path)
    return 0
