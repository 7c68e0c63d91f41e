"""``pneumatic-rig replay BAG --rig RIG --out DIR``: drive the plant with a bag's gate edges."""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

HELP = "replay a bag's valve gates through the plant and compare the readings"
DESCRIPTION = (
    "Drive the plant open-loop with the bag's recorded gate edges (valve_a/gate, valve_b/gate), "
    'from the state the bag starts in, and compare the simulated sensor readings with the '
    'recorded ones: DIR/replay.json, overlay plots, and the same as a table '
    '(docs/CALIBRATION.md). Works on bags of simulate, run and of a real rig with the topics '
    'of docs/ARCHITECTURE.md (piston/state is not needed).'
)


def add_bag_arguments(parser: argparse.ArgumentParser) -> None:
    """``BAG --rig RIG --out DIR [--namespace NS] [--no-plots]`` (``replay``, ``identify``)."""
    parser.add_argument('bag', type=Path, metavar='BAG', help='a rosbag2 bag (directory or file)')
    parser.add_argument(
        '--rig', required=True, metavar='RIG', help='rig file: a name in config/ or a path'
    )
    parser.add_argument('--out', type=Path, required=True, metavar='DIR', help='output directory')
    parser.add_argument(
        '--namespace', metavar='NS', help="the rig's namespace in the bag (default: detected)"
    )
    parser.add_argument('--no-plots', action='store_true', help='skip the PNG plots')


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_bag_arguments(parser)


def load_recording(args: argparse.Namespace) -> tuple[Any, dict[str, Any], str, Path]:
    """The bag's recording, the rig's flat plant parameters, the rig's source, its path."""
    from pneumatic_rig.analysis.bag import read_bag
    from pneumatic_rig.analysis.identification import recording_from_run
    from pneumatic_rig.configuration.rig_check import check_rig
    from pneumatic_rig.configuration.rig_file import load_rig_file, resolve_rig_file

    rig_path = resolve_rig_file(args.rig)
    source = str(rig_path)
    nodes = load_rig_file(rig_path)
    check_rig(nodes, source=source)
    plant = nodes['plant_simulator']
    run = read_bag(args.bag, namespace=args.namespace)
    bag = args.bag.resolve()
    # our runs keep their bag in DIR/run: name it DIR/run, not just run
    name = f'{bag.parent.name}/{bag.name}' if bag.name == 'run' else bag.name
    return recording_from_run(run, name=name, plant=plant, source=source), plant, source, rig_path


def main(args: argparse.Namespace) -> int:
    from pneumatic_rig.analysis.identification import replay_recording, write_json
    from pneumatic_rig.analysis.identification_report import plot_replay, replay_table

    start = time.perf_counter()
    recording, plant, source, _ = load_recording(args)
    result = replay_recording(recording, plant, source=source)
    args.out.mkdir(parents=True, exist_ok=True)
    summary = {**result.summary, 'rig': source, 'wall_time_s': time.perf_counter() - start}
    write_json(args.out / 'replay.json', summary)
    if not args.no_plots:
        plot_replay(recording, result.predicted, args.out)
    for line in replay_table(summary):
        print(line)
    print(f'replay: {args.out / "replay.json"}')
    if not args.no_plots:
        print(f'plots:  {args.out}/replay_*.png')
    return 0
