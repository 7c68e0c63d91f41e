"""``pneumatic-rig run``: a scenario through the ROS 2 node graph, recorded.

Three ways (:mod:`pneumatic_rig.runtime.graph_runner`): separate processes on the wall
clock (default, as ``ros2 run`` starts them), ``--in-process`` (lockstep sim time), and
``--in-process --realtime`` (one executor, wall clock).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from pneumatic_rig.cli.outputs import (
    add_scenario_arguments,
    finish_outputs,
    print_summary,
    replace_bag_dir,
)

HELP = 'run a scenario through the ROS 2 node graph and record it'


def run_to(
    scenario_name: str,
    out_dir: Path,
    *,
    realtime: bool,
    in_process: bool,
    plots: bool = True,
    progress: bool = True,
    **graph_options: Any,
) -> dict:
    """The scenario through the node graph, recorded; metrics.json and plots in ``out_dir``."""
    from pneumatic_rig.analysis.bag import read_bag
    from pneumatic_rig.configuration.scenario import load_scenario
    from pneumatic_rig.runtime.graph_runner import run_scenario_graph

    scenario = load_scenario(scenario_name)
    out_dir.mkdir(parents=True, exist_ok=True)
    replace_bag_dir(out_dir / 'run')
    start = time.perf_counter()
    bag = run_scenario_graph(
        scenario,
        out_dir,
        realtime=realtime,
        in_process=in_process,
        progress=progress,
        **graph_options,
    )
    wall = time.perf_counter() - start
    run = read_bag(bag)
    run.scenario = scenario.name
    run.mode = scenario.mode
    if realtime or not in_process:
        warning = missed_states_warning(run.piston_position.t, scenario.duration_s)
        if warning is not None:
            print(f'warning: {warning}', file=sys.stderr)
    return finish_outputs(run, out_dir, wall_time_s=wall, plots=plots)


#: A wall-clock run whose plant published less than this share of its states is reported:
#: its figures are those of a starved machine (a quiet 2-core machine: 99.9 % and more).
STATES_RECEIVED_WARN = 0.95


def missed_states_warning(state_times_s: np.ndarray, duration_s: float) -> str | None:
    """What to say of a wall-clock run of ``duration_s`` [s] whose recorded ``piston/state``
    times [s] (one per plant tick; no sensor fault applies to it) miss more than
    1 - :data:`STATES_RECEIVED_WARN` of the ticks at their usual spacing; None otherwise."""
    t = np.asarray(state_times_s, dtype=float)
    steps = np.diff(t)
    steps = steps[steps > 0.0]
    if steps.size < 2:
        return "the bag holds next to no plant state: see the plant's log"
    tick_s = float(np.median(steps))
    expected = round(duration_s / tick_s)
    if t.size >= STATES_RECEIVED_WARN * expected:
        return None
    return (
        f'the bag holds {t.size} of the {expected} plant states of the {duration_s:g} s run '
        f'({100 * t.size / expected:.1f} %): the machine did not keep up with real time '
        "(other load?), or the plant stopped (its log), so these figures are not the rig's; "
        'run it again on a quieter machine, or --in-process (lockstep) for exact ones'
    )


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_scenario_arguments(parser)
    parser.add_argument(
        '--realtime',
        action='store_true',
        help='wall-clock time (with --in-process; separate processes always run in real time)',
    )
    parser.add_argument(
        '--in-process',
        action='store_true',
        help='all nodes in one process, lockstep sim time (default: separate processes, '
        'real time)',
    )
    parser.add_argument(
        '--namespace', default='', metavar='NS', help='namespace of the rig (e.g. /rig1)'
    )
    parser.add_argument(
        '--executor',
        choices=('auto', 'events', 'single', 'lockstep'),
        default='auto',
        help='executor of the in-process runs (auto: the fastest for the mode)',
    )
    parser.add_argument(
        '--domain-id',
        type=int,
        default=None,
        metavar='N',
        help='ROS domain (default: $ROS_DOMAIN_ID)',
    )


def graph_options(args: argparse.Namespace) -> dict[str, Any]:
    """Keyword arguments of :func:`~pneumatic_rig.runtime.graph_runner.run_scenario_graph`."""
    return {
        'namespace': getattr(args, 'namespace', ''),
        'executor': getattr(args, 'executor', 'auto'),
        'domain_id': getattr(args, 'domain_id', None),
    }


def main(args: argparse.Namespace) -> int:
    metrics = run_to(
        args.scenario,
        args.out,
        realtime=args.realtime,
        in_process=args.in_process,
        plots=not args.no_plots,
        progress=not args.quiet,
        **graph_options(args),
    )
    print_summary(metrics, args.out)
    return 0
