"""``pneumatic-rig``: simulate, run, record, measure and plot pneumatic servo rigs.

Every subcommand has ``--help``. Bad scenario or rig files end with one line naming the file
and the key, and exit status 2.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from pneumatic_rig_model.errors import ConfigError

from pneumatic_rig.runtime.progress import progress_bar

if TYPE_CHECKING:
    from pneumatic_rig.analysis.run_data import RunData

EXIT_CONFIG = 2


def _finish_outputs(
    run: RunData, out_dir: Path, *, wall_time_s: float | None, plots: bool
) -> dict:
    from pneumatic_rig.analysis.metrics import compute_metrics, write_metrics
    from pneumatic_rig.analysis.plots import plot_run

    metrics = compute_metrics(run, wall_time_s=wall_time_s)
    write_metrics(out_dir / 'metrics.json', metrics)
    if plots:
        plot_run(run, out_dir, title=run.scenario)
    return metrics


def _print_summary(metrics: dict, out_dir: Path) -> None:
    keys = (
        'steady_state_error_m',
        'steady_state_error_n',
        'max_abs_error_m',
        'max_abs_error_n',
        'rms_error_m',
        'overshoot_percent',
        'rise_time_s',
        'settling_time_s',
        'pressure_a_min_pa',
        'pressure_a_max_pa',
        'pressure_b_min_pa',
        'pressure_b_max_pa',
        'valve_a_switches',
        'valve_b_switches',
        'air_consumption_kg',
        'sim_time_s',
        'wall_time_s',
        'real_time_factor',
    )
    print(f'scenario {metrics.get("scenario")}')
    for key in keys:
        value = metrics.get(key)
        if value is not None:
            print(
                f'  {key:28s} {value:.6g}' if isinstance(value, float) else f'  {key:28s} {value}'
            )
    print(f'bag:     {out_dir / "run"}')
    print(f'metrics: {out_dir / "metrics.json"}')
    print(f'plots:   {out_dir}/*.png')


def _replace_bag_dir(bag_dir: Path) -> None:
    """Make room for a new bag at ``bag_dir``.

    An earlier run's bag is replaced, anything else refused.
    """
    import shutil

    if not bag_dir.exists():
        return
    if bag_dir.is_dir() and (bag_dir / 'metadata.yaml').is_file():
        shutil.rmtree(bag_dir)
        return
    raise ConfigError(
        str(bag_dir),
        '<output>',
        'exists and is not a rosbag2 bag of an earlier run; choose another --out',
    )


def simulate_to(
    scenario_name: str, out_dir: Path, *, plots: bool = True, progress: bool = True
) -> dict:
    """``simulate``: closed loop in the core, bag + metrics.json + plots in ``out_dir``."""
    from pneumatic_rig.analysis.bag import write_bag
    from pneumatic_rig.configuration.scenario import load_scenario
    from pneumatic_rig.runtime.simulation import simulate_scenario

    scenario = load_scenario(scenario_name)
    out_dir.mkdir(parents=True, exist_ok=True)
    # no progress for runs of a second or less (they are over before it says anything)
    enabled = progress and scenario.duration_s > 1.0
    start = time.perf_counter()
    with progress_bar(scenario.duration_s, scenario.name, enabled=enabled) as bar:
        run = simulate_scenario(scenario, progress=bar.update if bar.enabled else None)
    wall = time.perf_counter() - start
    _replace_bag_dir(out_dir / 'run')
    write_bag(out_dir / 'run', run)
    return _finish_outputs(run, out_dir, wall_time_s=wall, plots=plots)


def _cmd_simulate(args: argparse.Namespace) -> int:
    metrics = simulate_to(
        args.scenario, args.out, plots=not args.no_plots, progress=not args.quiet
    )
    _print_summary(metrics, args.out)
    return 0


def run_to(
    scenario_name: str,
    out_dir: Path,
    *,
    realtime: bool,
    in_process: bool,
    plots: bool = True,
    progress: bool = True,
    **graph_options: object,
) -> dict:
    """``run``: the scenario through the node graph, recorded; metrics.json + plots in out_dir."""
    from pneumatic_rig.analysis.bag import read_bag
    from pneumatic_rig.configuration.scenario import load_scenario
    from pneumatic_rig.runtime.graph_runner import run_scenario_graph

    scenario = load_scenario(scenario_name)
    out_dir.mkdir(parents=True, exist_ok=True)
    _replace_bag_dir(out_dir / 'run')
    start = time.perf_counter()
    bag = run_scenario_graph(
        scenario,
        out_dir,
        realtime=realtime,
        in_process=in_process,
        progress=progress,
        **graph_options,
    )  # type: ignore[arg-type]
    wall = time.perf_counter() - start
    run = read_bag(bag)
    run.scenario = scenario.name
    run.mode = 'force' if scenario.mode == 'force' else 'position'
    return _finish_outputs(run, out_dir, wall_time_s=wall, plots=plots)


def _cmd_run(args: argparse.Namespace) -> int:
    from pneumatic_rig.runtime.graph_runner import graph_options

    metrics = run_to(
        args.scenario,
        args.out,
        realtime=args.realtime,
        in_process=args.in_process,
        plots=not args.no_plots,
        progress=not args.quiet,
        **graph_options(args),
    )
    _print_summary(metrics, args.out)
    return 0


def _cmd_metrics(args: argparse.Namespace) -> int:
    from pneumatic_rig.analysis.bag import read_bag
    from pneumatic_rig.analysis.metrics import compute_metrics

    run = read_bag(args.bag)
    if args.mode:
        run.mode = args.mode
    print(json.dumps(compute_metrics(run), indent=2))
    return 0


def _cmd_plot(args: argparse.Namespace) -> int:
    from pneumatic_rig.analysis.bag import read_bag
    from pneumatic_rig.analysis.plots import plot_run

    run = read_bag(args.bag)
    if args.mode:
        run.mode = args.mode
    args.out.mkdir(parents=True, exist_ok=True)
    for path in plot_run(run, args.out, title=args.bag.name):
        print(path)
    return 0


def compare_bags(bag_a: Path, bag_b: Path, out_dir: Path, *, labels: tuple[str, str]) -> dict:
    """Overlay plots and metric differences (``b - a``) of two bags.

    Writes ``out_dir/compare.json``.
    """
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


def _cmd_compare(args: argparse.Namespace) -> int:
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


def _cmd_validate(args: argparse.Namespace) -> int:
    from pneumatic_rig.cli.validate import validate

    report = validate(args.out, scenarios=args.scenarios or None, progress=not args.quiet)
    print(report)
    return 0


def _cmd_demo(args: argparse.Namespace) -> int:
    out = args.out
    print(
        'pneumatic-rig demo: LASHIP 10 mm step (Locateli Fig. 6-10) through the four ROS 2 nodes '
        '(plant_simulator, valve_driver, controller, reference), lockstep sim time, '
        'recorded as a rosbag2 bag'
    )
    metrics = run_to(
        'laship_step_10mm', out, realtime=False, in_process=True, progress=not args.quiet
    )
    _print_summary(metrics, out)
    print(
        'same scenario without middleware: '
        f'pneumatic-rig simulate laship_step_10mm --out {out}-simulate'
    )
    return 0


def _cmd_record(args: argparse.Namespace) -> int:
    from pneumatic_rig.cli.record import record

    return record(args)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog='pneumatic-rig', description=__doc__.split('\n\n')[0])
    sub = parser.add_subparsers(dest='command', required=True, metavar='COMMAND')

    def scenario_command(name: str, help_text: str) -> argparse.ArgumentParser:
        p = sub.add_parser(name, help=help_text, description=help_text)
        p.add_argument(
            'scenario',
            metavar='SCENARIO',
            help='a name from config/scenarios/ (e.g. laship_step_10mm) or a path',
        )
        p.add_argument(
            '--out',
            type=Path,
            required=True,
            metavar='DIR',
            help='output directory (bag in DIR/run, metrics.json, PNG plots)',
        )
        p.add_argument('--no-plots', action='store_true', help='skip the PNG plots')
        p.add_argument('--quiet', action='store_true', help='no progress bar')
        return p

    p = scenario_command(
        'simulate', 'run a scenario as a closed loop in the model alone (no middleware)'
    )
    p.set_defaults(func=_cmd_simulate)
    p = scenario_command('run', 'run a scenario through the ROS 2 node graph and record it')
    p.add_argument(
        '--realtime',
        action='store_true',
        help='wall-clock time (with --in-process; separate processes always run in real time)',
    )
    p.add_argument(
        '--in-process',
        action='store_true',
        help=(
            'all nodes in one process, lockstep sim time (default: separate processes, real time)'
        ),
    )
    from pneumatic_rig.runtime.graph_runner import add_run_arguments

    add_run_arguments(p)
    p.set_defaults(func=_cmd_run)
    p = sub.add_parser(
        'metrics',
        help='print the metrics of a bag with the rig topics',
        description='print the metrics (JSON) of a bag with the rig topics',
    )
    p.add_argument('bag', type=Path, metavar='BAG')
    p.add_argument(
        '--mode',
        choices=('position', 'force'),
        help='control mode of the run (default: from the bag, else position)',
    )
    p.set_defaults(func=_cmd_metrics)
    p = sub.add_parser(
        'plot',
        help="draw the papers' panels from a bag",
        description="draw the papers' panels from a bag",
    )
    p.add_argument('bag', type=Path, metavar='BAG')
    p.add_argument('--out', type=Path, required=True, metavar='DIR')
    p.add_argument('--mode', choices=('position', 'force'))
    p.set_defaults(func=_cmd_plot)
    p = sub.add_parser(
        'compare',
        help='overlay two bags and difference their metrics (e.g. real rig vs simulation)',
        description=(
            'overlay two bags and difference their metrics: '
            "the papers' experimental vs simulation figures"
        ),
    )
    p.add_argument('bag_a', type=Path, metavar='BAG_A')
    p.add_argument('bag_b', type=Path, metavar='BAG_B')
    p.add_argument('--out', type=Path, required=True, metavar='DIR')
    p.add_argument(
        '--labels',
        nargs=2,
        metavar=('LABEL_A', 'LABEL_B'),
        help='legend labels (default: the bag names)',
    )
    p.set_defaults(func=_cmd_compare)
    p = sub.add_parser(
        'validate',
        help='run every paper scenario and write DIR/VALIDATION.md',
        description="run every paper scenario and compare with the papers' figures",
    )
    p.add_argument('--out', type=Path, required=True, metavar='DIR')
    p.add_argument('--scenarios', nargs='*', metavar='SCENARIO', help='only these')
    p.add_argument('--quiet', action='store_true')
    p.set_defaults(func=_cmd_validate)
    p = sub.add_parser(
        'demo',
        help='the main job: the LASHIP 10 mm step',
        description='the main job: the LASHIP 10 mm step',
    )
    p.add_argument('--out', type=Path, default=Path('out/demo'), metavar='DIR')
    p.add_argument('--quiet', action='store_true')
    p.set_defaults(func=_cmd_demo)
    p = sub.add_parser(
        'record',
        help='record the live topics of a rig into a rosbag2 bag',
        description='record the live topics of a rig into a rosbag2 bag',
    )
    from pneumatic_rig.cli.record import add_record_arguments

    add_record_arguments(p)
    p.set_defaults(func=_cmd_record, parser=p)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    from pneumatic_rig.analysis.bag import BagError

    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except ConfigError as error:
        print(f'error: {error}', file=sys.stderr)
        return EXIT_CONFIG
    except (BagError, OSError) as error:
        print(f'error: {error}', file=sys.stderr)
        return EXIT_CONFIG
    except KeyboardInterrupt:
        print('interrupted', file=sys.stderr)
        return 130


if __name__ == '__main__':
    sys.exit(main())
