"""What ``simulate``, ``run`` and ``demo`` leave in ``--out``: the bag, metrics.json, plots."""

from __future__ import annotations

import argparse
import shutil
from pathlib import Path

from pneumatic_rig_model.errors import ConfigError

from pneumatic_rig.analysis.metrics import METRIC_KEYS
from pneumatic_rig.analysis.run_data import RunData

__all__ = [
    'SUMMARY_KEYS',
    'add_scenario_arguments',
    'finish_outputs',
    'print_summary',
    'segment_lines',
]

_TIMES = ('sim_time_s', 'wall_time_s', 'real_time_factor')
#: the metrics printed after a run, in metrics.json's order, the times last (``segments``
#: as a table below them; metrics.json holds them all)
SUMMARY_KEYS = (
    tuple(key for key in METRIC_KEYS if key not in ('scenario', 'segments', *_TIMES)) + _TIMES
)


def add_scenario_arguments(parser: argparse.ArgumentParser) -> None:
    """``SCENARIO --out DIR [--no-plots] [--quiet]`` (``simulate``, ``run``)."""
    parser.add_argument(
        'scenario',
        metavar='SCENARIO',
        help='a name from config/scenarios/ (e.g. laship_step_10mm) or a path',
    )
    parser.add_argument(
        '--out',
        type=Path,
        required=True,
        metavar='DIR',
        help='output directory (bag in DIR/run, metrics.json, PNG plots)',
    )
    parser.add_argument('--no-plots', action='store_true', help='skip the PNG plots')
    parser.add_argument('--quiet', action='store_true', help='no progress output')


def replace_bag_dir(bag_dir: Path) -> None:
    """Make room for a new bag at ``bag_dir``: an earlier run's bag is replaced, else refused."""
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


def add_bag_arguments(parser: argparse.ArgumentParser) -> None:
    """``BAG``, ``--mode`` and ``--namespace`` of a verb that reads one run from a bag."""
    from pneumatic_rig.analysis.run_data import MODES

    parser.add_argument('bag', type=Path, metavar='BAG')
    parser.add_argument(
        '--mode',
        choices=MODES,
        help='control mode of the run (default: from the bag, else position)',
    )
    parser.add_argument(
        '--namespace',
        metavar='NS',
        help='the rig of a bag with several (e.g. /rig2; default: the only one)',
    )


def read_run_bag(args: argparse.Namespace) -> RunData:
    """The run of ``args.bag`` (:func:`add_bag_arguments`): the rig ``args.namespace``, or
    the only one; a bag of several rigs without ``--namespace`` is refused naming them."""
    from pneumatic_rig.analysis.bag import BagError, read_bag, rig_namespaces
    from pneumatic_rig.analysis.topics import normalize_namespace

    rigs = rig_namespaces(args.bag)
    shown = ', '.join(ns or '/' for ns in rigs)
    if args.namespace is None and len(rigs) > 1:
        raise BagError(
            f'{args.bag}: holds {len(rigs)} rigs ({shown}): choose one with --namespace'
        )
    if args.namespace is not None and rigs and normalize_namespace(args.namespace) not in rigs:
        raise BagError(f'{args.bag}: no rig {args.namespace} (it holds {shown})')
    run = read_bag(args.bag, namespace=args.namespace)
    if args.mode:
        run.mode = args.mode
    return run


def finish_outputs(run: RunData, out_dir: Path, *, wall_time_s: float | None, plots: bool) -> dict:
    """Write ``out_dir/metrics.json`` (and the plots) of ``run``; return the metrics."""
    from pneumatic_rig.analysis.metrics import compute_metrics, write_metrics
    from pneumatic_rig.analysis.plots import plot_run

    metrics = compute_metrics(run, wall_time_s=wall_time_s)
    write_metrics(out_dir / 'metrics.json', metrics)
    if plots:
        plot_run(run, out_dir)  # titled with the run's scenario
    return metrics


def _cell(value: object, scale: float = 1.0) -> str:
    if value is None:
        return '-'
    return f'{value * scale:.4g}' if isinstance(value, float) else str(value)


def segment_lines(segments: list[dict]) -> list[str]:
    """The ``segments`` of metrics.json as a table: one line each (mm or N, s, %)."""
    if not segments:
        return []
    unit = segments[0].get('unit', 'm')
    scale, shown = (1e3, 'mm') if unit == 'm' else (1.0, 'N')
    header = ('start', 'reference', 'ss error', 'overshoot', 'rise', 'settling')
    lines = [f'  segments ({shown}, s, %):', '    ' + '  '.join(f'{c:>9s}' for c in header)]
    for seg in segments:
        cells = (
            _cell(seg.get('start_s')),
            _cell(seg.get('reference'), scale),
            _cell(seg.get('steady_state_error'), scale),
            _cell(seg.get('overshoot_percent')),
            _cell(seg.get('rise_time_s')),
            _cell(seg.get('settling_time_s')),
        )
        lines.append('    ' + '  '.join(f'{c:>9s}' for c in cells))
    return lines


def print_summary(metrics: dict, out_dir: Path) -> None:
    """The summary metrics, the segments, and where the bag, metrics.json and plots are."""
    print(f'scenario {metrics.get("scenario")}')
    for key in SUMMARY_KEYS:
        value = metrics.get(key)
        if value is not None:
            text = f'{value:.6g}' if isinstance(value, float) else f'{value}'
            print(f'  {key:28s} {text}')
    for line in segment_lines(metrics.get('segments') or []):
        print(line)
    print(f'bag:     {out_dir / "run"}')
    print(f'metrics: {out_dir / "metrics.json"}')
    print(f'plots:   {out_dir}/*.png')
