"""``pneumatic-rig metrics BAG``: the metrics (JSON) of any bag with the rig topics."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

HELP = 'print the metrics of a bag with the rig topics'
DESCRIPTION = 'print the metrics (JSON) of a bag with the rig topics'


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from pneumatic_rig.analysis.run_data import MODES

    parser.add_argument('bag', type=Path, metavar='BAG')
    parser.add_argument(
        '--mode',
        choices=MODES,
        help='control mode of the run (default: from the bag, else position)',
    )


def main(args: argparse.Namespace) -> int:
    from pneumatic_rig.analysis.bag import read_bag
    from pneumatic_rig.analysis.metrics import compute_metrics

    run = read_bag(args.bag)
    if args.mode:
        run.mode = args.mode
    print(json.dumps(compute_metrics(run), indent=2))
    return 0
