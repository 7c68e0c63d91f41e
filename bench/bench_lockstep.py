"""Lockstep real-time factor of laship_step_10mm through the node graph (issue #4), and its floor.

For control rates 1 kHz, 500 Hz and 250 Hz (the controller's sample period and the plant's
sensor rate together, so the messages per sim second scale with the rate) and for each
executor (our deterministic polling ``lockstep`` executor, rclpy's ``EventsExecutor``,
rclpy's ``SingleThreadedExecutor``), run the in-process lockstep graph with the recorder
and report sim time / wall time. Every message crosses Fast DDS (publish -> rcl_take).

The ``lockstep`` executor also runs without the recorder, and both are priced against their
floor, measured in this run (``bench_message_floor.api_costs``, the bare rclpy calls in one
process, no executor): the run's own message set, topic by topic (the recorded run's message
counts; lockstep is deterministic, so the unrecorded run publishes the same), at the cost of
its publishes and of its subscriptions' takes (deserialised), and recorded, of one raw take
and one ``rosbags`` MCAP write each on top. ``floor ratio`` = us per control tick / floor us
per control tick (a tick = one sample period: 1 ms at 1 kHz). Messages of types the floor
does not price (``/diagnostics``, ``fault_events``, ``start``: rare) are priced as a
JointState.

    .venv/bin/python bench/bench_lockstep.py [--duration 4] [--executors lockstep,events,single]
        [--rates 1000,500,250] [--repeat 3] [--no-record] [--no-floor] [--json out.json]

``--no-record``: without the recorder only (no floor: its message counts come from the
recorded run). ``--repeat N``: every run N times, the summary gives min and median.
``--profile``: cProfile one 1 kHz lockstep run (with ``--no-record``: unrecorded); prints the
top entries by own time and by cumulative time.
"""

from __future__ import annotations

import os
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')

from _common import bench_parser, write_json
from pneumatic_rig.configuration.params_file import node_parameters
from pneumatic_rig.configuration.scenario import load_scenario
from pneumatic_rig.runtime.lockstep import Lockstep

_KINDS = {
    'sensor_msgs/msg/JointState': 'JointState',
    'sensor_msgs/msg/FluidPressure': 'FluidPressure',
    'std_msgs/msg/Float64': 'Float64',
    'std_msgs/msg/Bool': 'Bool',
    'rosgraph_msgs/msg/Clock': 'Clock',
}


def message_set(lockstep: Lockstep) -> dict[str, dict[str, Any]]:
    """Per recorded topic: its type, messages published, subscriptions of the graph taking it."""
    recorder = lockstep.recorder
    assert recorder is not None
    ours = {id(t.subscription) for r in lockstep.recorders for t in r.topics.values()}
    takers: dict[str, int] = {}
    for node in lockstep._all_nodes:  # the bench looks inside
        for subscription in node.subscriptions:
            if id(subscription) not in ours:
                takers[subscription.topic_name] = takers.get(subscription.topic_name, 0) + 1
    return {
        name: {
            'kind': _KINDS.get(topic.msgtype, 'JointState'),
            'messages': recorder.counts[name],
            'takers': takers.get(name, 0),
        }
        for name, topic in recorder.topics.items()
        if recorder.counts[name]
    }


def floor_us(messages: dict[str, dict[str, Any]], api: dict, write_us: float) -> dict:
    """CPU [us] of ``messages`` at the bare calls' cost: the graph, and recorded."""
    graph = sum(
        m['messages'] * (api[m['kind']]['publish_us'] + m['takers'] * api[m['kind']]['take_us'])
        for m in messages.values()
    )
    recording = sum(
        m['messages'] * (api[m['kind']]['raw_take_us'] + write_us) for m in messages.values()
    )
    return {'graph_us': graph, 'recorded_us': graph + recording}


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
            cpu0 = time.process_time()
            stats = lockstep.run(duration_s)
            cpu_s = time.process_time() - cpu0
            messages = message_set(lockstep) if record else None
    ticks = max(stats.sim_time_s * rate_hz, 1)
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
        # per control tick (1 / rate): the figure the floor prices
        'us_per_tick': round(stats.wall_time_s / ticks * 1e6, 1),
        # CPU of this process (every thread, the middleware's included) per control tick:
        # less sensitive than wall time to other processes sharing the cores
        'cpu_us_per_tick': round(cpu_s / ticks * 1e6, 1),
        'ticks': ticks,
        'message_set': messages,
    }


def _stats(values: list[float], digits: int = 1) -> dict[str, float]:
    return {
        'min': round(min(values), digits),
        'median': round(statistics.median(values), digits),
    }


def summarise(rows: list[dict], api: dict | None, write_us: float | None) -> dict[str, Any]:
    """Per rate (lockstep executor): recorded and unrecorded us per tick, floors, ratios."""
    out: dict[str, Any] = {}
    for rate in sorted({r['rate_hz'] for r in rows if r['executor'] == 'lockstep'}, reverse=True):
        mine = [r for r in rows if r['executor'] == 'lockstep' and r['rate_hz'] == rate]
        entry: dict[str, Any] = {}
        for label, recorded in (('recorded', True), ('unrecorded', False)):
            runs = [r for r in mine if r['recorded'] is recorded]
            if runs:
                entry[label] = {
                    'us_per_tick': _stats([r['us_per_tick'] for r in runs]),
                    'cpu_us_per_tick': _stats([r['cpu_us_per_tick'] for r in runs]),
                    'runs': len(runs),
                }
        if 'recorded' in entry and 'unrecorded' in entry:
            pairs = [
                (a['us_per_tick'] / b['us_per_tick'], a['cpu_us_per_tick'] / b['cpu_us_per_tick'])
                for a, b in zip(
                    [r for r in mine if r['recorded']],
                    [r for r in mine if not r['recorded']],
                    strict=False,
                )
            ]
            entry['recorded_over_unrecorded'] = {
                'wall': _stats([p[0] for p in pairs], 3) | {'of_medians': 0.0},
                'cpu': _stats([p[1] for p in pairs], 3),
            }
            entry['recorded_over_unrecorded']['wall']['of_medians'] = round(
                entry['recorded']['us_per_tick']['median']
                / entry['unrecorded']['us_per_tick']['median'],
                3,
            )
        sets = [r['message_set'] for r in mine if r.get('message_set')]
        if api is not None and write_us is not None and sets:
            ticks = next(r['ticks'] for r in mine if r.get('message_set'))
            floor = floor_us(sets[0], api, write_us)
            entry['floor'] = {
                'us_per_tick': round(floor['graph_us'] / ticks, 1),
                'recorded_us_per_tick': round(floor['recorded_us'] / ticks, 1),
                'messages_per_tick': round(
                    sum(m['messages'] for m in sets[0].values()) / ticks, 2
                ),
                'takes_per_tick': round(
                    sum(m['messages'] * m['takers'] for m in sets[0].values()) / ticks, 2
                ),
            }
            for label, key in (
                ('unrecorded', 'us_per_tick'),
                ('recorded', 'recorded_us_per_tick'),
            ):
                if label in entry:
                    base = entry['floor'][key]
                    entry[label]['floor_ratio'] = {
                        'wall': round(entry[label]['us_per_tick']['median'] / base, 2),
                        'wall_min': round(entry[label]['us_per_tick']['min'] / base, 2),
                        'cpu': round(entry[label]['cpu_us_per_tick']['median'] / base, 2),
                        'cpu_min': round(entry[label]['cpu_us_per_tick']['min'] / base, 2),
                    }
        out[f'{rate:g}'] = entry
    return out


def main(argv: list[str] | None = None) -> int:
    parser = bench_parser(__doc__, 150)
    parser.add_argument(
        '--duration', type=float, default=4.0, help='sim seconds per run (single: half)'
    )
    parser.add_argument('--rates', default='1000,500,250')
    parser.add_argument('--executors', default='lockstep,events,single')
    parser.add_argument('--repeat', type=int, default=1, help='runs of each case (min, median)')
    parser.add_argument('--no-record', action='store_true', help='run without the recorder only')
    parser.add_argument('--no-floor', action='store_true', help='do not measure the floor')
    parser.add_argument('--profile', action='store_true', help='cProfile one 1 kHz lockstep run')
    args = parser.parse_args(argv)
    if args.profile:
        import cProfile
        import pstats

        profiler = cProfile.Profile()
        profiler.enable()
        measure(1000.0, 'lockstep', args.duration, args.domain_id, record=not args.no_record)
        profiler.disable()
        pstats.Stats(profiler).sort_stats('tottime').print_stats(30)
        pstats.Stats(profiler).sort_stats('cumulative').print_stats(30)
        return 0
    api = write_us = None
    if not args.no_floor and not args.no_record:
        from bench_message_floor import api_costs, bag_write_us

        api = api_costs(args.domain_id)
        write_us = bag_write_us()
    results = []
    print(
        f'{"rate":>6} {"executor":>9} {"rec":>3} {"sim s":>6} {"wall s":>7} {"RTF":>6} '
        f'{"us/step":>8} {"us/tick":>8} {"CPU us/tick":>11}'
    )
    for executor in args.executors.split(','):
        for rate in (float(r) for r in args.rates.split(',')):
            duration = args.duration / 2 if executor == 'single' else args.duration
            modes = [False] if args.no_record else [True]
            if executor == 'lockstep' and not args.no_record:
                modes.append(False)
            for _ in range(args.repeat):
                for record in modes:
                    row = measure(rate, executor, duration, args.domain_id, record=record)
                    results.append(row)
                    print(
                        f'{rate:6.0f} {executor:>9} {"yes" if record else "no":>3} '
                        f'{row["sim_time_s"]:6.1f} {row["wall_time_s"]:7.2f} '
                        f'{row["real_time_factor"]:6.2f} {row["us_per_step"]:8.1f} '
                        f'{row["us_per_tick"]:8.1f} {row["cpu_us_per_tick"]:11.1f}',
                        flush=True,
                    )
    summary = summarise(results, api, write_us)
    for rate, entry in summary.items():
        parts = []
        for label in ('recorded', 'unrecorded'):
            if label in entry:
                e = entry[label]
                ratio = e.get('floor_ratio')
                parts.append(
                    f'{label} {e["us_per_tick"]["median"]:.0f} us/tick '
                    f'(min {e["us_per_tick"]["min"]:.0f}; '
                    f'CPU {e["cpu_us_per_tick"]["median"]:.0f})'
                    + (
                        f', {ratio["wall"]:.2f}x its floor (CPU {ratio["cpu"]:.2f}x)'
                        if ratio
                        else ''
                    )
                )
        if 'floor' in entry:
            parts.append(
                f'floor {entry["floor"]["us_per_tick"]:.0f} us/tick, recorded '
                f'{entry["floor"]["recorded_us_per_tick"]:.0f}'
            )
        if 'recorded_over_unrecorded' in entry:
            r = entry['recorded_over_unrecorded']
            parts.append(
                f'recorded/unrecorded {r["wall"]["of_medians"]:.2f}x '
                f'(pairs: min {r["wall"]["min"]:.2f}, median {r["wall"]["median"]:.2f}; '
                f'CPU median {r["cpu"]["median"]:.2f})'
            )
        print(f'lockstep {rate} Hz: ' + '; '.join(parts))
    load = os.getloadavg()
    print(
        f'load average during the benchmark: {load[0]:.2f} '
        '(2 cores: other processes share the CPU)'
    )
    write_json(
        {
            'results': results,
            'summary': summary,
            'floor_api_costs': api,
            'floor_bag_write_us': write_us,
            'loadavg': load,
            'time': time.time(),
        },
        args.json,
    )
    return 0


if __name__ == '__main__':
    sys.exit(main())
