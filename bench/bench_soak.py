"""Soak: 10 minutes of the full loop in real time at 1 kHz with the recorder on.

:mod:`pneumatic_rig.runtime.soak` does the run.

The four nodes as separate processes (laship_sine_8mm: the setpoint changes every sample, the
valves switch all along), the recorder in this process writing every rig topic. Figures:

* messages per topic: published while the recorder listened, recorded, lost (target: none lost);
* memory per node process (and the recorder's): RSS growth after the warm-up and the fitted
  slope (target: < 10 MB per node over the 10 minutes);
* missed controller deadlines and their longest run, the plant's late ticks and longest gap,
  fail-safes (targets: no burst, i.e. no run of more than 10 missed 1 ms samples; no fail-safe);
* messages recorded in all, and the rate each node published each topic at in the window;
* CPU per process, load average before and after (the machine is shared: a busy neighbour
  shows as missed deadlines).

The wall-clock figures are reported here only: test/test_soak.py (the same run for 30 s)
asserts what holds on any machine (no message lost, clean exits, memory growth with a wide
margin); ``--duration 30`` gives its deadline figures.

``--qos-depth`` (default 1000): the nodes' and the recorder's history depth. With the rig files'
10, a recorder stall of 10 ms loses messages (keep-last); ``ros2 bag record`` uses deep queues
for the same reason.

    .venv/bin/python bench/bench_soak.py [--duration 600] [--qos-depth 1000] [--out DIR] [--json F]
"""

from __future__ import annotations

import os
import signal
import sys
from pathlib import Path

os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')

from _common import bench_parser, report
from pneumatic_rig.runtime.soak import soak

MEMORY_TARGET_MB = 10.0
BURST_TARGET = 10  # samples (1 ms each)


def main(argv: list[str] | None = None) -> int:
    parser = bench_parser(__doc__, 153)
    parser.add_argument(
        '--duration', type=float, default=600.0, help='recording time [s] (default 600)'
    )
    parser.add_argument('--qos-depth', type=int, default=1000)
    parser.add_argument(
        '--sample-every', type=float, default=10.0, help='memory sampling period [s]'
    )
    parser.add_argument('--out', type=Path, help='keep the bag, logs and node statistics here')
    args = parser.parse_args(argv)
    signal.signal(
        signal.SIGTERM, lambda signum, frame: sys.exit(128 + signum)
    )  # children stopped on the way out
    load_before = os.getloadavg()

    def progress(t_s: float) -> None:
        print(f'  {t_s:6.0f} / {args.duration:.0f} s', file=sys.stderr, flush=True)

    result = soak(
        args.duration,
        out_dir=args.out,
        domain_id=args.domain_id,
        qos_depth=args.qos_depth,
        sample_every_s=args.sample_every,
        warmup_s=min(30.0, args.duration / 10),
        progress=progress,
    )
    nodes = {k: v for k, v in result['memory'].items() if not k.startswith('recorder')}
    deadlines = result['deadlines']
    result['targets'] = {
        'no_message_lost': result['messages_lost'] == 0,
        'memory_growth_below_10_mb_per_node': all(
            v['rss_growth_mb'] < MEMORY_TARGET_MB for v in nodes.values()
        ),
        'no_burst_of_missed_deadlines': (deadlines['controller_longest_miss'] or 0)
        <= BURST_TARGET,
        'no_failsafe': not deadlines['failsafes'],
    }
    result['loadavg_before'] = [round(x, 2) for x in load_before]
    result['loadavg_after'] = [round(x, 2) for x in os.getloadavg()]
    report(result, args.json)
    return 0


if __name__ == '__main__':
    sys.exit(main())
