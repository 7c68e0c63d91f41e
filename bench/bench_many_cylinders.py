"""Many cylinders in real time: for N = 1, 5, 10, 20, the highest sensor/control rate that holds.

Two ways. The IPA paper's PASS seating system has 20 IPAs. Each trial runs N closed IPA loops
(ipa_step's rig, P1's simulation gains; cylinder K steps from 0.05 m to 0.06 + 0.002 K m) in real
time over Fast DDS, either way of :mod:`pneumatic_rig.runtime.many_cylinders`:

* ``namespaces``: N plant_simulator nodes (one per rig, each its own timer and kernel call);
* ``vectorised``: one plant_simulator with ``cylinders: N`` (one timer, one kernel call for all).

The rest is the same both ways: N controllers, N valve drivers and N references, each under
``/rigK``. Processes (``python -m pneumatic_rig.runtime.processes NODE@NS ...``): the plant
node(s) in one, every other node in another (``--layout rigs``, default: the duty cycles stay
inside one process), or plants | controllers | valve drivers + references (``--layout roles``);
on 2 cores, N x 4 one-node processes would spend the machine switching between them. Sensor
rate = control rate = R (``publish_rate_hz``, ``sample_period_s = 1 / R``); the references
evaluate their step at 50 Hz (the step is all they publish); PWM as the rig file (20 ms).

A trial: start, wait until every node is built, 2 s of warm-up, SIGUSR1 (every node starts its
counts afresh), a window of ``--window`` seconds (the references step inside it), SIGINT; every
node writes its counts at exit. R holds real time when, over the window:

* the plant node(s) sampled >= 98 % of R x window, with <= 1 % late ticks (gap > 1.5 / R);
* the controllers missed <= 1 % of their sample instants;
* every loop closed: each cylinder within 1 mm of its own target at the end, its controller on
  that target;
* no process died.

Rates are tried upwards (``--rates``) until two in a row fail the plant's or the controllers'
check (or a process died); the highest that held is reported. A trial whose only failure is a
loop that did not close does not stop the search: the graph kept real time there, and what
failed is the loop at that rate: P1's PI sampled at 100 Hz ended 1.2 to 11 mm off in
10-cylinder graphs whose controllers missed no sample, and within 0.15 mm in ``simulate``. At
100 Hz that loop has less than 20 % of gain margin (in ``simulate`` a P gain 1.2x as high hunts
by 9 mm; at 1 kHz 1.5x still settles), which the transport latency and jitter of a graph can
tip.

Gains scaled to the rate: the rig's PI gains are continuous-time (``pid.p`` in u/m, ``pid.i`` in
u/(m s), no derivative term) and the discrete PID integrates with h = the sample period 1 / R,
so the per-sample integral gain i h scales with the rate and the loop is the same continuous
controller at every R (no retuning); the pressure filter's cut-off is min(50 Hz, R / 4), below
Nyquist. Below 100 Hz that controller no longer settles the step: a control limit, not a
real-time one.

``--floor``: first measure bench_message_floor's per-message costs in this run and report, for
each highest rate, the graph's CPU per message published (``cpu_us_per_message``: every
process's CPU over the window / messages published) against that floor's
(``floor_us_per_message``: the same N and R's messages and timer callbacks at the bare costs).

Messages per second: published by all nodes in the window (``msgs_published_per_s``) and
delivered to a subscriber (``msgs_delivered_per_s``: encoder, duty cycles, gates and setpoints
have one; pressures, supply and piston/state have none here). CPU: % of one core per process over
the window.

    .venv/bin/python bench/bench_many_cylinders.py [--counts 1 5 10 20]
        [--ways namespaces vectorised] [--rates 100 200 ...] [--window 6] [--json out.json]
"""

from __future__ import annotations

import json
import os
import signal
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import psutil

os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')

from _common import bench_parser, write_json
from bench_message_floor import many_cylinders_floor
from pneumatic_rig.configuration.params_file import node_parameters, write_node_params_file
from pneumatic_rig.configuration.scenario import load_scenario
from pneumatic_rig.runtime.environment import loopback_environment
from pneumatic_rig.runtime.many_cylinders import WAYS, cylinder_graph
from pneumatic_rig.runtime.processes import NodeProcesses, read_stats

DELIVERED = (
    'encoder/position',
    'valve_a/duty_cycle',
    'valve_b/duty_cycle',
    'valve_a/gate',
    'valve_b/gate',
    'setpoint',
)


def targets(count: int) -> list[float]:
    return [0.06 + 0.002 * (k % 20) for k in range(count)]


READY = (
    'plant ready',
    'PWM period',
    ' control, ',
    'reference: ',
)  # the line each node logs when it is built


def wait_ready(children: NodeProcesses, nodes: int, *, timeout_s: float) -> None:
    """Until every node of every process has logged that it is built."""
    end = time.monotonic() + timeout_s
    while True:
        children.check_alive()
        text = ''.join(
            log.read_text(errors='replace') for log in children.logs.values() if log.exists()
        )
        if sum(text.count(marker) for marker in READY) >= nodes:
            return
        if time.monotonic() > end:
            raise RuntimeError(f'the nodes were not up within {timeout_s} s')
        time.sleep(0.2)


def process_groups(
    specs: list,
    count: int,
    rig_processes: int,
    *,
    with_plants: tuple[str, ...] = (),
    layout: str = 'rigs',
) -> dict[str, list[str]]:
    """Processes and the nodes in each.

    ``layout='roles'``: the plant node(s), the controllers, the valve drivers with the references.
    ``layout='rigs'``: the plant node(s) (with the nodes named in ``with_plants``), and cylinder
    K's other nodes in rig process K mod ``rig_processes``.
    """
    if layout == 'roles':
        return {
            'plants': [f'{s.name}@{s.namespace}' for s in specs if s.name == 'plant_simulator'],
            'controllers': [f'{s.name}@{s.namespace}' for s in specs if s.name == 'controller'],
            'drivers': [
                f'{s.name}@{s.namespace}' for s in specs if s.name in ('valve_driver', 'reference')
            ],
        }
    groups: dict[str, list[str]] = {
        'plants': [
            f'{s.name}@{s.namespace}'
            for s in specs
            if s.name == 'plant_simulator' or s.name in with_plants
        ]
    }
    processes = max(1, min(rig_processes, count))
    for spec in specs:
        if spec.name == 'plant_simulator' or spec.name in with_plants:
            continue
        k = int(spec.namespace.strip('/').removeprefix('rig')) - 1
        groups.setdefault(f'rigs{k % processes + 1}', []).append(f'{spec.name}@{spec.namespace}')
    return groups


#: The checks of a trial that say whether the graph kept real time (``loops_closed`` aside).
REAL_TIME_CHECKS = ('all_nodes_reported', 'plant_rate', 'plant_late_ticks', 'controller_deadlines')


def trial(
    way: str,
    count: int,
    rate_hz: float,
    *,
    window_s: float,
    domain_id: int,
    keep: Path | None = None,
    rig_processes: int = 1,
    with_plants: tuple[str, ...] = (),
    layout: str = 'rigs',
    all_topics: bool = False,
) -> dict:
    nodes = node_parameters(load_scenario('ipa_step'))
    goal = targets(count)
    specs = cylinder_graph(
        nodes,
        count,
        way=way,
        references=[{'initial_value': 0.05, 'final_value': g, 'step_time_s': 2.0} for g in goal],
        overrides={
            'plant_simulator': {
                'publish_rate_hz': float(rate_hz),  # the pressure filter below Nyquist
                'sensors.pressure.filter_cutoff_hz': min(50.0, rate_hz / 4.0),
                'publish_only_subscribed': not all_topics,
            },
            'controller': {
                'sample_period_s': 1.0 / rate_hz,
                'publish_only_subscribed': not all_topics,
            },
            'reference': {'publish_rate_hz': 50.0},
        },
    )
    groups = process_groups(specs, count, rig_processes, with_plants=with_plants, layout=layout)
    with tempfile.TemporaryDirectory(prefix='bench_cyl_') as tmp_name:
        tmp = keep or Path(tmp_name)
        params = write_node_params_file(
            tmp / 'params.yaml', {s.fully_qualified_name: s.parameters for s in specs}
        )
        env = loopback_environment()
        env['ROS_DOMAIN_ID'] = str(domain_id)
        env['PNEUMATIC_RIG_STATS_DIR'] = str(tmp / 'stats')
        children = NodeProcesses(
            params, namespace='', env=env, log_dir=tmp / 'logs', groups=groups
        )
        died = None
        cpu: dict[str, float] = {}
        try:
            wait_ready(children, len(specs), timeout_s=60.0 + count)
            end_warm = time.monotonic() + 2.0
            while time.monotonic() < end_warm:
                children.check_alive()
                time.sleep(0.2)
            procs = {label: psutil.Process(p.pid) for label, p in children.procs.items()}
            for p in procs.values():
                p.cpu_percent(None)
            for p in children.procs.values():
                os.kill(p.pid, signal.SIGUSR1)
            end = time.monotonic() + window_s
            while time.monotonic() < end:
                children.check_alive()
                time.sleep(0.2)
            cpu = {label: round(p.cpu_percent(None), 1) for label, p in procs.items()}
        except RuntimeError as error:
            died = str(error).splitlines()[0]
        finally:
            children.stop()
        stats = read_stats(tmp / 'stats')
    result = evaluate(way, count, rate_hz, window_s, stats, cpu, died, goal)
    result['all_topics'] = all_topics
    return result


def evaluate(
    way: str,
    count: int,
    rate_hz: float,
    window_s: float,
    stats: list[dict[str, Any]],
    cpu: dict[str, float],
    died: str | None,
    goal: list[float],
) -> dict:
    plants = [s for s in stats if 'cylinders' in s]
    controllers = {s['node']: s for s in stats if 'missed_deadlines' in s}
    window = min((s['window_s'] for s in stats if s.get('window_s')), default=window_s)
    published = sum(sum(s['window_published'].values()) for s in stats)
    delivered = sum(
        n
        for s in stats
        for topic, n in s['window_published'].items()
        if topic.split('/', 2)[-1] in DELIVERED
    )
    finals: dict[str, float] = {}
    for plant in plants:
        for ns, x in zip(plant['namespaces'], plant['final_position_m'], strict=True):
            key = '/' + '/'.join(p for p in (plant['node'].rsplit('/', 1)[0].strip('/'), ns) if p)
            finals[key] = x
    samples = [p['window_samples'] for p in plants]
    expected = rate_hz * window
    errors = [abs(finals.get(f'/rig{k + 1}', float('nan')) - g) for k, g in enumerate(goal)]
    on_target = all(
        controllers.get(f'/rig{k + 1}/controller', {}).get('setpoint') == g
        for k, g in enumerate(goal)
    )
    missed = sum(c['missed_deadlines'] for c in controllers.values())
    ctrl_samples = sum(c['window_samples'] for c in controllers.values())
    checks = {
        'all_nodes_reported': died is None
        and len(plants) == (1 if way == 'vectorised' else count)
        and len(controllers) == count,
        'plant_rate': bool(samples) and min(samples) >= 0.98 * expected,
        'plant_late_ticks': bool(plants)
        and all(p['late_ticks'] <= 0.01 * max(1, p['window_samples']) for p in plants),
        'controller_deadlines': ctrl_samples > 0 and missed <= 0.01 * (ctrl_samples + missed),
        'loops_closed': on_target and bool(errors) and max(errors) < 1e-3,
    }
    return {
        'way': way,
        'cylinders': count,
        'rate_hz': rate_hz,
        'holds': all(checks.values()),
        'checks': checks,
        'died': died,
        'window_s': round(window, 2),
        'plant_samples_per_s': round(min(samples) / window, 1) if samples else None,
        'plant_late_ticks': sum(p['late_ticks'] for p in plants),
        'plant_max_tick_gap_ms': round(
            max((p['max_tick_gap_s'] for p in plants), default=0.0) * 1e3, 2
        ),
        'plant_tick_ms_mean': round(
            sum(p['tick_time_s'] for p in plants) / max(1, sum(samples)) * 1e3, 3
        ),
        'controller_missed_deadlines': missed,
        'controller_samples': ctrl_samples,
        'controller_longest_miss': max(
            (c['longest_miss'] for c in controllers.values()), default=None
        ),
        'controller_late_samples': sum(c['late_samples'] for c in controllers.values()),
        'max_final_error_mm': round(max(errors) * 1e3, 3) if errors else None,
        'msgs_published_per_s': round(published / window),
        'msgs_delivered_per_s': round(delivered / window),
        'cpu_percent': cpu,
        # the graph's CPU (every process, % of one core -> us per s) per message published
        'cpu_us_per_message': round(sum(cpu.values()) * 1e4 / published * window, 2)
        if published and cpu
        else None,
        'loadavg_1min': round(os.getloadavg()[0], 2),
    }


def main(argv: list[str] | None = None) -> int:
    parser = bench_parser(__doc__, 152)
    parser.add_argument('--counts', type=int, nargs='+', default=[1, 5, 10, 20])
    parser.add_argument('--ways', nargs='+', choices=WAYS, default=list(WAYS))
    parser.add_argument(
        '--rates', type=float, nargs='+', default=[100, 200, 300, 500, 700, 1000, 1500]
    )
    parser.add_argument(
        '--window', type=float, default=6.0, help='measurement window per trial [s]'
    )
    parser.add_argument(
        '--layout',
        choices=('rigs', 'roles'),
        default='rigs',
        help='rigs: plants | the other nodes (in --rig-processes processes); '
        'roles: plants | controllers | valve drivers + references',
    )
    parser.add_argument('--rig-processes', type=int, default=1)
    parser.add_argument(
        '--all-topics',
        action='store_true',
        help='the plants publish every topic (default: publish_only_subscribed, the topics a '
        'subscriber listens to: the encoder for position control)',
    )
    parser.add_argument(
        '--floor',
        action='store_true',
        help="measure bench_message_floor's per-message costs first (in this run) and price "
        "each highest rate's messages at them (the graph's CPU per message against the floor's)",
    )
    parser.add_argument('--floor-seconds', type=float, default=4.0)
    args = parser.parse_args(argv)
    floor_costs = None
    if args.floor:
        import argparse as _argparse

        from bench_message_floor import measure as measure_floor

        floor_costs = measure_floor(
            _argparse.Namespace(
                domain_id=args.domain_id, topics=20, rate=250.0, seconds=args.floor_seconds
            )
        )
    signal.signal(
        signal.SIGTERM, lambda signum, frame: sys.exit(128 + signum)
    )  # children stopped on the way out
    results = []
    best: dict[str, dict[int, Any]] = {way: {} for way in args.ways}
    for way in args.ways:
        for count in args.counts:
            best[way][count] = None
            failures = 0
            for rate in sorted(args.rates):
                result = trial(
                    way,
                    count,
                    rate,
                    window_s=args.window,
                    domain_id=args.domain_id,
                    layout=args.layout,
                    rig_processes=args.rig_processes,
                    all_topics=args.all_topics,
                )
                results.append(result)
                print(json.dumps(result), flush=True)
                if not result['holds']:
                    if all(result['checks'][check] for check in REAL_TIME_CHECKS):
                        continue  # only a loop did not close: not the limit (the docstring)
                    failures += 1
                    if (
                        failures == 2
                    ):  # two rates in a row: the limit (one may be a scheduling accident)
                        break
                    continue
                failures = 0
                best[way][count] = {
                    'rate_hz': rate,
                    'msgs_published_per_s': result['msgs_published_per_s'],
                    'msgs_delivered_per_s': result['msgs_delivered_per_s'],
                    'cpu_percent': result['cpu_percent'],
                    'cpu_us_per_message': result['cpu_us_per_message'],
                    'max_final_error_mm': result['max_final_error_mm'],
                }
                if floor_costs is not None:
                    floor = many_cylinders_floor(floor_costs, count, rate)
                    best[way][count]['floor_us_per_message'] = round(
                        floor['total'] * 1e4 / floor['messages_per_s'], 2
                    )
                    best[way][count]['floor_ratio'] = (
                        round(
                            result['cpu_us_per_message']
                            / best[way][count]['floor_us_per_message'],
                            2,
                        )
                        if result['cpu_us_per_message']
                        else None
                    )
    summary = {
        'highest_rate_holding_real_time': best,
        'floor_costs': floor_costs,
        'layout': args.layout,
        'rig_processes': args.rig_processes,
        'all_topics': args.all_topics,
        'loadavg': os.getloadavg()[0],
        'cpus': os.cpu_count(),
    }
    print(json.dumps(summary, indent=2))
    write_json({'summary': summary, 'trials': results}, args.json)
    return 0


if __name__ == '__main__':
    sys.exit(main())
