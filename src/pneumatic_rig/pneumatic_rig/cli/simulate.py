"""``pneumatic-rig simulate``: a scenario as a closed loop in the model alone (no middleware)."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from pneumatic_rig.cli.outputs import (
    add_scenario_arguments,
    finish_outputs,
    print_summary,
    replace_bag_dir,
)

HELP = 'run a scenario as a closed loop in the model alone (no middleware)'


def simulate_to(
    scenario_name: str, out_dir: Path, *, plots: bool = True, progress: bool = True
) -> dict:
    """Closed loop in the core; bag, metrics.json and plots in ``out_dir``; the metrics."""
    from pneumatic_rig.analysis.bag import write_bag
    from pneumatic_rig.configuration.scenario import load_scenario
    from pneumatic_rig.runtime.graph_runner import bag_custom_data
    from pneumatic_rig.runtime.progress import progress_bar
    from pneumatic_rig.runtime.simulation import simulate_scenario

    scenario = load_scenario(scenario_name)
    out_dir.mkdir(parents=True, exist_ok=True)
    # no progress for runs of a second or less (they are over before it says anything)
    enabled = progress and scenario.duration_s > 1.0
    start = time.perf_counter()
    with progress_bar(scenario.duration_s, scenario.name, enabled=enabled) as bar:
        run = simulate_scenario(scenario, progress=bar.update if bar.enabled else None)
    wall = time.perf_counter() - start
    replace_bag_dir(out_dir / 'run')
    write_bag(out_dir / 'run', run, custom_data=bag_custom_data(scenario))  # its faults too
    return finish_outputs(run, out_dir, wall_time_s=wall, plots=plots)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_scenario_arguments(parser)


def main(args: argparse.Namespace) -> int:
    metrics = simulate_to(
        args.scenario, args.out, plots=not args.no_plots, progress=not args.quiet
    )
    print_summary(metrics, args.out)
    return 0
