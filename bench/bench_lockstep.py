"""Lockstep real-time factor of laship_step_10mm through the node graph (issue #4).

For control rates 1 kHz, 500 Hz and 250 Hz (the controller's sample period and the plant's
sensor rate together, so the messages per sim second scale with the rate) and for each
executor (our deterministic polling ``lockstep`` executor, rclpy's ``EventsExecutor``,
rclpy's ``SingleThreadedExecutor``), run the in-process lockstep graph with the recorder
and report sim time / wall time. Every message crosses Fast DDS (publish -> rcl_take).

    .venv/bin/python bench/bench_lockstep.py [--duration 4] [--executors lockstep,events,single]
        [--no-record] [--json out.json]

``--no-record``: without the recorder (the graph's own cost; bench_message_floor.py prices both).

The profile of where the time goes (``--profile``) uses cProfile on the lockstep executor.
"""

from __future__ import annotations

import json
import os
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')

from _common import bench_parser
from pneumatic_rig.configuration.params_file import node_parameters
from pneumatic_rig.configuration.scenario import load_scenario
from pneumatic_rig.runtime.lockstep import Lockstep


def measure(
    rate_hz: float, executor: str, duration_s: float, domain_id: int, *, record: bool = True
) -> dict:
    scenario = load_scenario('laship_step_10mm')
    nodes = node_parameters(scenario)
    nodes['controller']['sample_period_s'] = 1.0 / rate_hz
    nodes['plant_simulator']['publish_rate_hz'] = float(rate_hz)
    nodes['reference']['reference.step_time_s'] = min(1.0, duration_s / 3)
    with tempfile.TemporaryDirectory() as tmp:
        with Lockstep(
            [('', nodes)],
            bag_path=Path(tmp) / 'run' if record else None,
            domain_id=domain_id,
            executor=executor,
        ) as lockstep:
            stats = lockstep.run(duration_s)
    return {
        'rate_hz': rate_hz,
        'executor': executor,
        'sim_time_s': stats.sim_time_s,
        'wall_time_s': round(stats.wall_time_s, 3),
        'real_time_factor': round(stats.real_time_factor, 3),
        'clock_steps': stats.steps,
        'messages_recorded': stats.messages_recorded,
        'recorded': record,
        'us_per_step': round(stats.wall_time_s / max(stats.steps, 1) * 1e6, 1),
    }


def main(argv: list[str] | None = None) -> int:
    parser = bench_parser(__doc__, 150)
    parser.add_argument(
        '--duration', type=float, default=4.0, help='sim seconds per run (single: half)'
    )
    parser.add_argument('--rates', default='1000,500,250')
    parser.add_argument('--executors', default='lockstep,events,single')
    parser.add_argument('--no-record', action='store_true', help='run without the recorder')
    parser.add_argument('--profile', action='store_true', help='cProfile one 1 kHz lockstep run')
    args = parser.parse_args(argv)
    if args.profile:
        import cProfile
        import pstats

        profiler = cProfile.Profile()
        profiler.enable()
        measure(1000.0, 'lockstep', args.duration, args.domain_id)
        profiler.disable()
        pstats.Stats(profiler).sort_stats('tottime').print_stats(25)
        return 0
    results = []
    print(f'{"rate":>6} {"executor":>9} {"sim s":>6} {"wall s":>7} {"RTF":>6} {"us/step":>8}')
    for executor in args.executors.split(','):
        for rate in (float(r) for r in args.rates.split(',')):
            duration = args.duration / 2 if executor == 'single' else args.duration
            row = measure(rate, executor, duration, args.domain_id, record=not args.no_record)
            results.append(row)
            print(
                f'{rate:6.0f} {executor:>9} {row["sim_time_s"]:6.1f} {row["wall_time_s"]:7.2f} '
                f'{row["real_time_factor"]:6.2f} {row["us_per_step"]:8.1f}',
                flush=True,
            )
    load = os.getloadavg()
    print(
        f'load average during the benchmark: {load[0]:.2f} '
        '(2 cores: other processes share the CPU)'
    )
    if args.json:
        args.json.write_text(
            json.dumps({'results': results, 'loadavg': load, 'time': time.time()}, indent=2)
        )
    return 0


if __name__ == '__main__':
    sys.exit(main())
