"""The recorder in real time (``pneumatic-rig record``'s loop): CPU per message against its floor.

A publisher process publishes one 1 kHz lockstep tick's message set of laship_step_10mm (the
encoder and ``piston/state`` as JointState, three FluidPressure, four Float64, ``/clock``) at
``--rate`` ticks per second for ``--seconds``, rig QoS; this process records them as the
``record`` command does (:class:`~pneumatic_rig.runtime.recorder.Recorder`, raw subscriptions
of depth ``--depth``, a ``take_all`` loop sleeping 0.5 ms when nothing came, MCAP) until
nothing more comes. Reported:

* ``recorder_us_per_message``: CPU of this process (every thread: the middleware's receive
  threads too) over the recording, per message recorded;
* ``recorder_floor_us_per_message``: the same messages at the bare calls' cost, measured in
  this run: a bare loop of raw ``rcl_take`` on the same raw subscriptions, across the same
  process boundary, writing nothing (its CPU per message, the middleware's receive threads
  included), plus one ``rosbags`` MCAP ``Writer.write`` each
  (``bench_message_floor.bag_write_us``); ``recorder_floor_in_process_us_per_message``: the
  raw take in one process (``bench_message_floor.api_costs``) plus that write, the issue's
  first estimate (it leaves out what receiving from another process costs);
* ``lost``: published - recorded (0: lossless; the publisher waits until the recorder matched).

    .venv/bin/python bench/bench_recorder.py [--rate 1000] [--seconds 5] [--repeat 3]
        [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')

from _common import bench_parser, write_json

#: (topic, type, kind priced by the floor) of one lockstep tick's messages
TOPICS = (
    ('/encoder/position', 'sensor_msgs/msg/JointState', 'JointState'),
    ('/piston/state', 'sensor_msgs/msg/JointState', 'JointState'),
    ('/chamber_a/pressure', 'sensor_msgs/msg/FluidPressure', 'FluidPressure'),
    ('/chamber_b/pressure', 'sensor_msgs/msg/FluidPressure', 'FluidPressure'),
    ('/supply/pressure', 'sensor_msgs/msg/FluidPressure', 'FluidPressure'),
    ('/setpoint', 'std_msgs/msg/Float64', 'Float64'),
    ('/control_effort', 'std_msgs/msg/Float64', 'Float64'),
    ('/valve_a/duty_cycle', 'std_msgs/msg/Float64', 'Float64'),
    ('/valve_b/duty_cycle', 'std_msgs/msg/Float64', 'Float64'),
    ('/clock', 'rosgraph_msgs/msg/Clock', 'Clock'),
)


def publisher(rate_hz: float, seconds: float, readers: int) -> dict:
    """The publishing child: waits for ``readers`` matched subscriptions on every topic."""
    import rclpy
    from pneumatic_rig.nodes.qos import clock_qos, rig_qos
    from pneumatic_rig.runtime.recorder import message_class
    from rclpy.signals import SignalHandlerOptions

    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node('bench_recorder_pub')
    pubs = []
    for name, msgtype, _ in TOPICS:
        cls = message_class(msgtype)
        qos = clock_qos() if name == '/clock' else rig_qos()
        msg = cls()
        if hasattr(msg, 'position'):
            msg.name, msg.position = ['piston'], [0.05]
        pubs.append((node.create_publisher(cls, name, qos), msg))
    end = time.monotonic() + 30.0
    while any(p.get_subscription_count() < readers for p, _ in pubs):
        if time.monotonic() > end:
            raise RuntimeError('the recorder did not match every topic within 30 s')
        time.sleep(0.05)
    time.sleep(0.5)
    published = 0
    period = 1.0 / rate_hz
    start = time.monotonic()
    next_tick = start
    while next_tick < start + seconds:
        for pub, msg in pubs:
            pub.publish(msg)
        published += len(pubs)
        next_tick += period
        delay = next_tick - time.monotonic()
        if delay > 0:
            time.sleep(delay)
    wall = time.monotonic() - start
    node.destroy_node()
    rclpy.try_shutdown()
    return {'published': published, 'wall_s': wall}


class _BareTakes:
    """The floor's recorder: raw subscriptions taken in the same loop, nothing written."""

    def __init__(self, node: Any, depth: int) -> None:
        from pneumatic_rig.nodes.qos import rig_qos
        from pneumatic_rig.runtime.recorder import message_class, subscription_qos

        self.message_count = 0
        self.subscriptions = [
            node.create_subscription(
                message_class(msgtype),
                name,
                lambda _m: None,
                subscription_qos(False, 10) if name == '/clock' else rig_qos(depth),
                raw=True,
            )
            for name, msgtype, _ in TOPICS
        ]

    def take_all(self) -> int:
        taken = 0
        for subscription in self.subscriptions:
            handle, msg_type = subscription.handle, subscription.msg_type
            with handle:
                while handle.take_message(msg_type, True) is not None:
                    taken += 1
        self.message_count += taken
        return taken

    def close(self) -> None:
        pass


def record(args: argparse.Namespace, env: dict[str, str], *, bare: bool = False) -> dict:
    """One trial: the publisher child, this process recording (``bare``: taking only)."""
    import rclpy
    from pneumatic_rig.runtime.recorder import Recorder
    from rclpy.context import Context
    from rclpy.signals import SignalHandlerOptions

    context = Context()
    rclpy.init(
        context=context, domain_id=args.domain_id, signal_handler_options=SignalHandlerOptions.NO
    )
    node = rclpy.create_node('bench_recorder', context=context)
    child = subprocess.Popen(
        [sys.executable, __file__, '--child', str(args.rate), str(args.seconds)],
        env=env,
        stdout=subprocess.PIPE,
        text=True,
    )
    with tempfile.TemporaryDirectory(prefix='bench_recorder_') as tmp:
        recorder: Any = (
            _BareTakes(node, args.depth)
            if bare
            else Recorder(
                node,
                Path(tmp) / 'bag',
                qos_depth=args.depth,
                topics=[(name, msgtype) for name, msgtype, _ in TOPICS],
            )
        )
        take_all, sleep = recorder.take_all, time.sleep
        cpu0 = wall0 = None
        quiet_since = None
        try:
            while True:
                got = take_all()
                now = time.monotonic()
                if got:
                    if cpu0 is None:
                        cpu0, wall0 = time.process_time(), now
                    quiet_since = None
                    last = (time.process_time(), now)
                    continue
                if child.poll() is not None:
                    quiet_since = quiet_since or now
                    if now - quiet_since > 0.5:
                        break
                sleep(0.0005)
        finally:
            out, _ = child.communicate(timeout=60)
            recorder.close()
            node.destroy_node()
            rclpy.try_shutdown(context=context)
    if child.returncode != 0 or cpu0 is None:
        raise RuntimeError(f'the publisher failed (exit {child.returncode})')
    sent = json.loads(out.strip().splitlines()[-1])
    recorded = recorder.message_count
    cpu_s, wall_s = last[0] - cpu0, last[1] - wall0
    return {
        'published': sent['published'],
        'recorded': recorded,
        'lost': sent['published'] - recorded,
        'recorder_cpu_s': round(cpu_s, 3),
        'recording_wall_s': round(wall_s, 3),
        'recorder_us_per_message': round(1e6 * cpu_s / max(recorded, 1), 2),
        'recorder_cpu_percent': round(100 * cpu_s / max(wall_s, 1e-9), 1),
    }


def main(argv: list[str] | None = None) -> int:
    parser = bench_parser(__doc__, 156)
    parser.add_argument('--child', nargs=2, help=argparse.SUPPRESS)
    parser.add_argument('--rate', type=float, default=1000.0, help='ticks per second')
    parser.add_argument('--seconds', type=float, default=5.0)
    parser.add_argument('--depth', type=int, default=1000, help="the subscriptions' depth")
    parser.add_argument('--repeat', type=int, default=3)
    args = parser.parse_args(argv)
    if args.child:
        print(json.dumps(publisher(float(args.child[0]), float(args.child[1]), 1)), flush=True)
        return 0
    from bench_message_floor import api_costs, bag_write_us
    from pneumatic_rig.runtime.environment import loopback_environment

    env = loopback_environment()
    env['ROS_DOMAIN_ID'] = str(args.domain_id)
    api = api_costs(args.domain_id + 1, kinds=('JointState', 'FluidPressure', 'Float64', 'Clock'))
    write_us = bag_write_us()
    in_process = sum(api[kind]['raw_take_us'] + write_us for _, _, kind in TOPICS) / len(TOPICS)
    trials = []
    bare = []
    for _ in range(args.repeat):
        bare.append(record(args, env, bare=True))
        floor = statistics.median(t['recorder_us_per_message'] for t in bare) + write_us
        trial = record(args, env)
        trials.append(trial)
        print(
            f'{trial["recorded"]} of {trial["published"]} recorded (lost {trial["lost"]}), '
            f'{trial["recorder_us_per_message"]:.1f} us CPU per message '
            f'({trial["recorder_cpu_percent"]:.0f} % of a core), floor {floor:.1f} us '
            f'-> {trial["recorder_us_per_message"] / floor:.2f}x',
            flush=True,
        )
    per_message = [t['recorder_us_per_message'] for t in trials]
    result = {
        'recorder_us_per_message': round(statistics.median(per_message), 2),
        'recorder_us_per_message_min': round(min(per_message), 2),
        'recorder_floor_us_per_message': round(floor, 2),
        'recorder_floor_ratio': round(statistics.median(per_message) / floor, 2),
        'recorder_floor_cross_process_take_us': round(floor - write_us, 2),
        'recorder_floor_in_process_us_per_message': round(in_process, 2),
        'bare_take_trials': bare,
        'lost': sum(t['lost'] for t in trials),
        'messages_per_s': args.rate * len(TOPICS),
        'floor_api_costs': api,
        'floor_bag_write_us': write_us,
        'trials': trials,
        'loadavg': os.getloadavg(),
    }
    print(
        f'recorder: median {result["recorder_us_per_message"]} us per message (min '
        f'{result["recorder_us_per_message_min"]}), floor '
        f'{result["recorder_floor_us_per_message"]} us -> {result["recorder_floor_ratio"]}x; '
        f'lost {result["lost"]}'
    )
    write_json(result, args.json)
    return 0


if __name__ == '__main__':
    sys.exit(main())
