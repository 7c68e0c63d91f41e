"""`pneumatic-rig simulate laship_step_10mm`: real-time factor of the loop and the whole command.

Target (issue #3): >= 100x. Prints figures; asserts nothing.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from pneumatic_rig.analysis.bag import write_bag
from pneumatic_rig.analysis.metrics import compute_metrics
from pneumatic_rig.analysis.plots import plot_run
from pneumatic_rig.configuration.scenario import load_scenario
from pneumatic_rig.runtime.simulation import build_closed_loop, loop_record_to_run

SCENARIO = 'laship_step_10mm'


def main() -> None:
    scenario = load_scenario(SCENARIO)
    loop = build_closed_loop(scenario)
    loop.run(0.5)  # compile / load the numba caches
    loops = []
    for _ in range(5):
        start = time.process_time()
        record = loop.run(scenario.duration_s)
        loops.append(time.process_time() - start)
    best = min(loops)
    print(f'simulate {SCENARIO} ({scenario.duration_s:g} s simulated):')
    print(
        f'  loop alone: CPU best {best * 1e3:.0f} ms, median {sorted(loops)[2] * 1e3:.0f} ms -> '
        f'{scenario.duration_s / best:.0f}x (best), '
        f'{scenario.duration_s / sorted(loops)[2]:.0f}x (median) real time; target >= 100x'
    )
    run = loop_record_to_run(record, scenario)
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        write_bag(Path(tmp) / 'run', run)
        t1 = time.perf_counter()
        compute_metrics(run)
        t2 = time.perf_counter()
        plot_run(run, Path(tmp))
        t3 = time.perf_counter()
        messages = sum(len(ts) for ts in run.series().values()) - 2 * len(run.piston_position)
        print(
            f'  bag {t1 - t0:.2f} s ({messages} messages + /clock), '
            f'metrics {(t2 - t1) * 1e3:.1f} ms, plots {t3 - t2:.2f} s'
        )
        commands = []
        for i in range(3):
            start = time.perf_counter()
            subprocess.run(
                [
                    sys.executable,
                    '-m',
                    'pneumatic_rig.cli.main',
                    'simulate',
                    SCENARIO,
                    '--out',
                    f'{tmp}/cmd{i}',
                    '--quiet',
                ],
                check=True,
                capture_output=True,
                env=os.environ,
            )
            commands.append(time.perf_counter() - start)
        whole = min(commands)
        print(
            '  whole command (interpreter start, imports, loop, bag, metrics, plots): '
            f'best {whole:.2f} s -> '
            f'{scenario.duration_s / whole:.1f}x real time'
        )


if __name__ == '__main__':
    main()
