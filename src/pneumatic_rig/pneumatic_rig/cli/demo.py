"""``pneumatic-rig demo``: the main job, the LASHIP 10 mm step through the four nodes."""

from __future__ import annotations

import argparse
from pathlib import Path

from pneumatic_rig.cli.outputs import print_summary
from pneumatic_rig.cli.run import run_to

HELP = 'the main job: the LASHIP 10 mm step'


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('--out', type=Path, default=Path('out/demo'), metavar='DIR')
    parser.add_argument('--quiet', action='store_true')


def main(args: argparse.Namespace) -> int:
    out = args.out
    print(
        'pneumatic-rig demo: LASHIP 10 mm step (Locateli Fig. 6-10) through the four ROS 2 nodes '
        '(plant_simulator, valve_driver, controller, reference), lockstep sim time, '
        'recorded as a rosbag2 bag'
    )
    metrics = run_to(
        'laship_step_10mm', out, realtime=False, in_process=True, progress=not args.quiet
    )
    print_summary(metrics, out)
    print(
        'same scenario without middleware: '
        f'pneumatic-rig simulate laship_step_10mm --out {out}-simulate'
    )
    return 0
