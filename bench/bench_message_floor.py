"""The floor: what one message and one timer callback cost in rclpy + Fast DDS on this machine, and
what the node graph's message sets need at that cost before any node does any work.

Bare nodes (no physics, no control, empty callbacks), the rig QoS (reliable, volatile, keep-last
10), the EventsExecutor, the rig message types: ``Bool`` (gates), ``Float64`` (duty cycles,
setpoints), ``JointState`` (the encoder: joint ``piston``, one position, stamped). Each case
publishes on ``--topics`` topics at ``--rate`` Hz from one timer (a burst per tick, as a plant
node with many cylinders does) and measures CPU time (all threads, the middleware's included)
per message:

* across processes: a publisher process and a subscriber process (the messages cross Fast DDS's
  shared-memory transport); publisher and subscriber cost separately;
* a timer callback (EventsExecutor timers, no message).

From these it prices two targets, as lower bounds (node logic, physics and scheduling margin
come on top):

* many cylinders (issue #6): N cylinders at R Hz, IPA's 20 ms PWM (4 gate edges per period per
  cylinder at duty cycles inside (0, 1)), references at 50 Hz, the bench_many_cylinders ``roles``
  layout (plant | controllers | valve drivers + references), and the highest R the floor
  allows on ``os.cpu_count()`` cores;
* the 1 kHz lockstep tick (issue #4), all in one process, priced at the bare rclpy calls (no
  executor at all: ``Publisher.publish``, ``Subscription.handle.take_message``, deserialized and
  raw, timed in this process): one tick of laship_step_10mm at 1 kHz publishes the encoder and
  piston/state (JointState), three pressures (FluidPressure), two duty cycles, control_effort and
  the setpoint (Float64) and ``/clock``; the recorder takes each raw, a node takes the encoder,
  the setpoint, the duty cycles and the clock; the real-time factor the messaging alone allows,
  and with the recorder's ``rosbags`` MCAP ``Writer.write`` of every message (``run`` records).

    .venv/bin/python bench/bench_message_floor.py [--seconds 6] [--topics 20] [--rate 250]
        [--json out.json]

Prints figures; asserts nothing.
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from _common import bench_parser, write_json

TYPES = ('Bool', 'Float64', 'JointState')


# --------------------------------------------------------------------------- child processes


def _message(kind: str) -> tuple[Any, Any]:
    """The message type ``kind`` and one sample message of it."""
    if kind == 'Bool':
        from std_msgs.msg import Bool

        return Bool, Bool(data=True)
    if kind == 'Float64':
        from std_msgs.msg import Float64

        return Float64, Float64(data=0.5)
    from sensor_msgs.msg import JointState

    msg = JointState()
    msg.name = ['piston']
    msg.position = [0.05]
    msg.header.stamp.sec = 1
    return JointState, msg


def child(role: str, kind: str, topics: int, rate_hz: float, seconds: float) -> dict:
    """One measuring process: ``pub``, ``sub`` or ``timers``."""
    import rclpy
    from pneumatic_rig.nodes.common import make_executor, reduce_timer_slack
    from pneumatic_rig.nodes.qos import rig_qos
    from rclpy.signals import SignalHandlerOptions

    reduce_timer_slack()
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    msg_type, msg = _message(kind)
    qos = rig_qos()
    counts = {'published': 0, 'taken': 0, 'timer_calls': 0}
    nodes = []
    if role == 'pub':
        pub_node = rclpy.create_node('floor_pub')
        nodes.append(pub_node)
        publishers = [
            pub_node.create_publisher(msg_type, f'/floor/t{k}', qos) for k in range(topics)
        ]

        def tick() -> None:
            for publisher in publishers:
                publisher.publish(msg)
            counts['published'] += len(publishers)

        pub_node.create_timer(1.0 / rate_hz, tick)
    if role == 'sub':
        sub_node = rclpy.create_node('floor_sub')
        nodes.append(sub_node)

        def on_message(_msg: Any) -> None:
            counts['taken'] += 1

        for k in range(topics):
            sub_node.create_subscription(msg_type, f'/floor/t{k}', on_message, qos)
    if role == 'timers':
        timer_node = rclpy.create_node('floor_timers')
        nodes.append(timer_node)

        def on_timer() -> None:
            counts['timer_calls'] += 1

        for _ in range(topics):
            timer_node.create_timer(1.0 / rate_hz, on_timer)
    executor = make_executor('events')
    for node in nodes:
        executor.add_node(node)
    warm_end = time.monotonic() + 2.0  # discovery and matching before the window
    while time.monotonic() < warm_end:
        executor.spin_once(timeout_sec=0.05)
    start = (time.monotonic(), time.process_time(), dict(counts))
    end = start[0] + seconds
    while time.monotonic() < end:
        executor.spin_once(timeout_sec=0.05)
    wall, cpu = time.monotonic() - start[0], time.process_time() - start[1]
    done = {k: counts[k] - start[2][k] for k in counts}
    for node in nodes:
        node.destroy_node()
    rclpy.try_shutdown()
    return {'role': role, 'type': kind, 'wall_s': wall, 'cpu_s': cpu, **done}


# --------------------------------------------------------------------------- parent


def _run(args: list[str], env: dict[str, str]) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, __file__, '--child', *args], env=env, stdout=subprocess.PIPE, text=True
    )


def _result(proc: subprocess.Popen) -> dict:
    out, _ = proc.communicate(timeout=120)
    if proc.returncode != 0:
        raise RuntimeError(f'floor child exited with {proc.returncode}')
    return json.loads(out.strip().splitlines()[-1])


def measure(args: argparse.Namespace) -> dict:
    from pneumatic_rig.runtime.environment import loopback_environment

    env = loopback_environment()
    env['ROS_DOMAIN_ID'] = str(args.domain_id)
    common = [str(args.topics), str(args.rate), str(args.seconds)]
    costs: dict[str, dict[str, float]] = {}
    for kind in TYPES:
        sub = _run(['sub', kind, *common], env)
        time.sleep(0.5)
        pub = _result(_run(['pub', kind, *common], env))
        sub = _result(sub)
        costs[kind] = {
            'publish_us': 1e6 * pub['cpu_s'] / max(pub['published'], 1),
            'take_us': 1e6 * sub['cpu_s'] / max(sub['taken'], 1),
        }
    timers = _result(_run(['timers', 'Bool', *common], env))
    costs['timer'] = {'callback_us': 1e6 * timers['cpu_s'] / max(timers['timer_calls'], 1)}
    return costs


def many_cylinders_floor(
    costs: dict,
    cylinders: int,
    rate_hz: float,
    *,
    pwm_hz: float = 50.0,
    reference_hz: float = 50.0,
) -> dict[str, float]:
    """CPU [% of one core] per process of the roles layout at the floor: messages, timers only."""
    enc, f64, gate = costs['JointState'], costs['Float64'], costs['Bool']
    timer = costs['timer']['callback_us']
    n = cylinders
    encoders, duties, gates, setpoints = (
        n * rate_hz,
        2 * n * rate_hz,
        4 * n * pwm_hz,
        n * reference_hz,
    )
    plant = encoders * enc['publish_us'] + gates * gate['take_us'] + rate_hz * timer
    controllers = (
        encoders * enc['take_us'] + duties * f64['publish_us'] + setpoints * f64['take_us']
    )
    drivers = (
        duties * f64['take_us']
        + gates * gate['publish_us']
        + setpoints * f64['publish_us']
        + (gates + setpoints) * timer
    )  # one edge timer per gate edge, one reference timer per setpoint
    per_process = {
        'plant': plant / 1e4,
        'controllers': controllers / 1e4,
        'drivers_and_references': drivers / 1e4,
    }
    per_process['total'] = sum(per_process.values())
    per_process['messages_per_s'] = encoders + duties + gates + setpoints
    return per_process


def highest_rate(costs: dict, cylinders: int, cores: int) -> float:
    """The rate [Hz] at which the many-cylinder floor alone fills every core.

    An upper bound on what holds.
    """
    base = many_cylinders_floor(costs, cylinders, 0.0)['total']
    slope = many_cylinders_floor(costs, cylinders, 1.0)['total'] - base
    return (100.0 * cores - base) / slope


def _publish_take_us(
    pub: Any, msg: Any, msg_type: Any, messages: int, *handles: tuple[Any, bool]
) -> float:
    """CPU [us] per message of ``messages`` publishes, each followed by a take on ``handles``.

    ``handles``: (subscription handle, raw) pairs.
    """
    start = time.process_time()
    for _ in range(messages):
        pub.publish(msg)
        for handle, is_raw in handles:
            handle.take_message(msg_type, is_raw)
    return 1e6 * (time.process_time() - start) / messages


#: One 1 kHz lockstep tick of laship_step_10mm: (type, topics of it, of which a node takes).
TICK = (('JointState', 2, 1), ('FluidPressure', 3, 0), ('Float64', 4, 3), ('Clock', 1, 1))


#: The message types a lockstep graph publishes, priced by :func:`api_costs`.
API_KINDS = ('JointState', 'FluidPressure', 'Float64', 'Clock', 'Bool')


def api_costs(
    domain_id: int, messages: int = 20000, kinds: tuple[str, ...] = API_KINDS
) -> dict[str, dict[str, float]]:
    """CPU [us] of the bare rclpy calls in one process: publish, take (deserialized), raw take."""
    import rclpy
    from pneumatic_rig.nodes.qos import rig_qos
    from rclpy.signals import SignalHandlerOptions
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import FluidPressure

    samples = {
        'Clock': (Clock, Clock()),
        'FluidPressure': (FluidPressure, FluidPressure(fluid_pressure=1.0e5)),
    }
    context = rclpy.Context()
    rclpy.init(
        context=context, domain_id=domain_id, signal_handler_options=SignalHandlerOptions.NO
    )
    node = rclpy.create_node('floor_api', context=context)
    costs: dict[str, dict[str, float]] = {}
    try:
        for kind in kinds:
            msg_type, msg = samples[kind] if kind in samples else _message(kind)
            topic = f'/floor/api_{kind}'
            pub = node.create_publisher(msg_type, topic, rig_qos())
            take = node.create_subscription(msg_type, topic, lambda _m: None, rig_qos()).handle
            raw = node.create_subscription(
                msg_type, topic, lambda _m: None, rig_qos(), raw=True
            ).handle

            timed = functools.partial(_publish_take_us, pub, msg, msg_type, messages)
            timed((take, False), (raw, True))  # warm up
            both = timed((take, False), (raw, True))
            costs[kind] = {
                'publish_us': timed(),
                'take_us': both - timed((raw, True)),
                'raw_take_us': both - timed((take, False)),
            }
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=context)
    return costs


def bag_write_us(messages: int = 20000) -> float:
    """CPU [us] of one ``rosbags`` MCAP ``Writer.write`` of a serialized encoder message.

    The recorder's write.
    """
    import tempfile

    from rclpy.serialization import serialize_message
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    msg_type, msg = _message('JointState')
    data = serialize_message(msg)
    with tempfile.TemporaryDirectory(prefix='floor_bag_') as tmp:
        writer = Writer(Path(tmp) / 'bag', version=8, storage_plugin=StoragePlugin.MCAP)
        writer.open()
        connection = writer.add_connection(
            '/encoder/position',
            'sensor_msgs/msg/JointState',
            typestore=get_typestore(Stores.ROS2_JAZZY),
        )
        start = time.process_time()
        for k in range(messages):
            writer.write(connection, k * 1000, data)
        spent = time.process_time() - start
        writer.close()
    return 1e6 * spent / messages


def lockstep_floor(
    api: dict[str, dict[str, float]], write_us: float, tick_hz: float = 1000.0
) -> dict[str, float]:
    """One lockstep tick's messaging (:data:`TICK`) at the bare calls' cost.

    Without and with the recorder.
    """
    graph_us = sum(
        count * api[kind]['publish_us'] + taken * api[kind]['take_us']
        for kind, count, taken in TICK
    )
    recorded_us = graph_us + sum(
        count * (api[kind]['raw_take_us'] + write_us) for kind, count, _ in TICK
    )
    return {
        'graph_us_per_tick': graph_us,
        'real_time_factor_bound': 1e6 / tick_hz / graph_us,
        'bag_write_us': write_us,
        'recorded_us_per_tick': recorded_us,
        'recorded_real_time_factor_bound': 1e6 / tick_hz / recorded_us,
    }


def main(argv: list[str] | None = None) -> int:
    parser = bench_parser(__doc__, 154)
    parser.add_argument(
        '--child',
        nargs=5,
        metavar=('ROLE', 'TYPE', 'TOPICS', 'RATE', 'SECONDS'),
        help=argparse.SUPPRESS,
    )
    parser.add_argument(
        '--seconds', type=float, default=6.0, help='measurement window per case [s]'
    )
    parser.add_argument('--topics', type=int, default=20, help='topics (or timers) per case')
    parser.add_argument(
        '--rate', type=float, default=250.0, help='publish (timer) rate per topic [Hz]'
    )
    parser.add_argument('--cylinders', type=int, default=20)
    parser.add_argument(
        '--cylinder-rate', type=float, default=200.0, help='sensor/control rate priced [Hz]'
    )
    args = parser.parse_args(argv)
    if args.child:
        role, kind, topics, rate, seconds = args.child
        print(json.dumps(child(role, kind, int(topics), float(rate), float(seconds))), flush=True)
        return 0
    costs = measure(args)
    print(
        f'per message, rig QoS, EventsExecutor, {args.topics} topics x {args.rate:g} Hz '
        f'({args.topics * args.rate:.0f} msg/s):'
    )
    print(f'{"type":>13} {"publish us":>11} {"take us":>8}')
    for kind in TYPES:
        c = costs[kind]
        print(f'{kind:>13} {c["publish_us"]:11.1f} {c["take_us"]:8.1f}')
    print(f'timer callback: {costs["timer"]["callback_us"]:.1f} us')
    cores = os.cpu_count() or 1
    floor = many_cylinders_floor(costs, args.cylinders, args.cylinder_rate)
    print(
        f'\nmany cylinders, N = {args.cylinders} at {args.cylinder_rate:g} Hz, '
        'roles layout, floor '
        f'({floor["messages_per_s"]:.0f} msg/s): '
        + ', '.join(f'{k} {v:.0f} %' for k, v in floor.items() if k != 'messages_per_s')
        + f' of {100 * cores} %'
    )
    rates = {n: highest_rate(costs, n, cores) for n in (1, 5, 10, 20)}
    print(
        'highest rate the floor alone allows on all cores (upper bound): '
        + ', '.join(f'N = {n}: {r:.0f} Hz' for n, r in rates.items())
    )
    api = api_costs(args.domain_id)
    print('\nbare rclpy calls in one process, no executor [us]:')
    print(f'{"type":>13} {"publish":>8} {"take":>6} {"raw take":>9}')
    for kind, c in api.items():
        print(f'{kind:>13} {c["publish_us"]:8.1f} {c["take_us"]:6.1f} {c["raw_take_us"]:9.1f}')
    lockstep = lockstep_floor(api, bag_write_us())
    print(
        f'lockstep 1 kHz tick of laship_step_10mm ({sum(n for _, n, _ in TICK)} publishes, '
        f'{sum(t for _, _, t in TICK)} taken by a node): '
        f'{lockstep["graph_us_per_tick"]:.0f} us of bare messaging '
        f'per 1000 us tick -> real-time factor <= {lockstep["real_time_factor_bound"]:.2f}x'
    )
    print(
        '  recorded (each message also taken raw and written, '
        f'{lockstep["bag_write_us"]:.1f} us per write): '
        f'{lockstep["recorded_us_per_tick"]:.0f} us -> real-time factor <= '
        f'{lockstep["recorded_real_time_factor_bound"]:.2f}x'
    )
    write_json(
        {
            'costs': costs,
            'many_cylinders_floor': floor,
            'highest_rate_hz': rates,
            'api_costs': api,
            'lockstep_floor': lockstep,
            'cpus': cores,
            'loadavg': os.getloadavg(),
        },
        args.json,
    )
    return 0


if __name__ == '__main__':
    sys.exit(main())
