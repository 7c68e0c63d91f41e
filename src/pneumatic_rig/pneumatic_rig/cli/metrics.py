"""``pneumatic-rig metrics BAG``: the metrics (JSON) of any bag with the rig topics."""

from __future__ import annotations

import argparse
import json

from pneumatic_rig.cli.outputs import add_bag_arguments, read_run_bag

HELP = 'print the metrics of a bag with the rig topics'
DESCRIPTION = 'print the metrics (JSON) of a bag with the rig topics'


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_bag_arguments(parser)


def main(args: argparse.Namespace) -> int:
    from pneumatic_rig.analysis.metrics import compute_metrics

    print(json.dumps(compute_metrics(read_run_bag(args)), indent=2))
    return 0
