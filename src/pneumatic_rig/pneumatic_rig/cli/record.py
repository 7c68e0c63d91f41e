"""``pneumatic-rig record DIR``: record live topics into a rosbag2 bag, without ROS installed.

An rclpy node with raw subscriptions (:class:`~pneumatic_rig.runtime.recorder.GraphRecorder`)
writing through rosbags: MCAP by default, sqlite3 (Humble's default) with ``--storage
sqlite3``. Topics are found by graph discovery every ``--discovery-interval`` seconds, so
topics that appear while recording are picked up; each subscription's QoS is matched to its
publishers. The loop takes messages itself (no executor), flushes the bag every
``--flush-interval`` seconds, and closes it cleanly on SIGINT, SIGTERM or ``--duration``.
A SIGKILLed recording is readable up to its last flush; ``--recover DIR`` makes it a
complete bag again (:mod:`pneumatic_rig.analysis.bag_recovery`), in place or, with ``--out
NEW_DIR``, as a new bag elsewhere (the way out when the bag's disk is full). A write that
fails (a full disk) stops the recording with one line naming the bag, what reached the disk
and how to recover it, exit status 2.

This module imports rclpy only inside :func:`main`.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import threading
import time
from pathlib import Path

__all__ = ['add_arguments', 'main', 'record_command']

HELP = 'record the live topics of a rig into a rosbag2 bag'

EXIT_ERROR = 2


def record_command(bag: Path, domain_id: int, *options: str) -> list[str]:
    """The command line of ``pneumatic-rig record BAG --domain-id N OPTIONS...`` run by this
    Python (``-m pneumatic_rig.cli.main``): how tests and benchmarks start a recording."""
    return [
        sys.executable,
        '-m',
        'pneumatic_rig.cli.main',
        'record',
        str(bag),
        '--domain-id',
        str(domain_id),
        *options,
    ]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The arguments of ``pneumatic-rig record``."""
    parser.add_argument(
        'out',
        type=Path,
        metavar='DIR',
        help='bag directory to create (or, with --recover, to recover)',
    )
    which = parser.add_mutually_exclusive_group()
    which.add_argument(
        '--topics',
        nargs='+',
        metavar='TOPIC',
        help='record these topics (relative names are resolved in --namespace); '
        'default: the rig topics of the topic table and /clock',
    )
    which.add_argument(
        '-a',
        '--all',
        action='store_true',
        help='record every topic of the graph (hidden ones with --include-hidden)',
    )
    parser.add_argument(
        '--namespace', default='', metavar='NS', help='namespace of the rig (e.g. /rig1)'
    )
    parser.add_argument(
        '--exclude', metavar='REGEX', help='never record topics whose absolute name matches REGEX'
    )
    parser.add_argument(
        '--include-hidden', action='store_true', help='with --all: also topics with a _hidden part'
    )
    parser.add_argument(
        '--storage',
        choices=('mcap', 'sqlite3'),
        default='mcap',
        help='storage plugin (default: mcap)',
    )
    parser.add_argument(
        '--duration', type=float, metavar='S', help='stop after S seconds (wall clock)'
    )
    parser.add_argument(
        '--domain-id', type=int, metavar='N', help='ROS domain (default: $ROS_DOMAIN_ID)'
    )
    parser.add_argument(
        '--use-sim-time',
        action='store_true',
        help='log times from /clock instead of the system clock',
    )
    parser.add_argument(
        '--depth',
        type=int,
        default=1000,
        metavar='N',
        help=(
            'keep-last depth of each subscription: messages buffered while the recorder is busy '
            '(default 1000)'
        ),
    )
    parser.add_argument(
        '--flush-interval',
        type=float,
        default=1.0,
        metavar='S',
        help='put the bag on disk every S seconds: what a killed recording can lose (default 1)',
    )
    parser.add_argument(
        '--discovery-interval',
        type=float,
        default=0.5,
        metavar='S',
        help='look for new topics every S seconds (default 0.5)',
    )
    parser.add_argument(
        '--recover',
        action='store_true',
        help='make the unfinished bag DIR (a killed recording) a complete bag, then exit',
    )
    parser.add_argument(
        '--out',
        type=Path,
        metavar='NEW_DIR',
        dest='recover_out',
        help='with --recover: write the complete bag to the new directory NEW_DIR (e.g. on '
        'another disk) and leave DIR as it is',
    )
    parser.add_argument(
        '--quiet', action='store_true', help='print only errors and the final summary'
    )


def _recover(bag: Path, out: Path | None) -> int:
    from pneumatic_rig.analysis.bag_recovery import RecoveryError, recover_bag

    try:
        report = recover_bag(bag, out)
    except RecoveryError as error:
        print(f'error: {error}', file=sys.stderr)
        return EXIT_ERROR
    print(report.summary())
    return 0


def _refuse_existing(bag: Path) -> int:
    from pneumatic_rig.analysis.bag_recovery import describe_unfinished, is_unfinished

    if is_unfinished(bag):
        print(f'error: {describe_unfinished(bag)}', file=sys.stderr)
    else:
        print(f'error: {bag} exists; choose another directory', file=sys.stderr)
    return EXIT_ERROR


def main(args: argparse.Namespace) -> int:
    """Run ``pneumatic-rig record`` with the parsed ``args`` (:func:`add_record_arguments`)."""
    bag = Path(args.out)
    out = getattr(args, 'recover_out', None)
    if args.recover:
        return _recover(bag, out)
    if out is not None:
        print(
            'error: --out NEW_DIR goes with --recover (the bag to record is DIR)', file=sys.stderr
        )
        return EXIT_ERROR
    if bag.exists():
        return _refuse_existing(bag)
    for name in ('depth', 'flush_interval', 'discovery_interval'):
        if getattr(args, name) <= 0:
            print(f'error: --{name.replace("_", "-")} must be positive', file=sys.stderr)
            return EXIT_ERROR

    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    if os.environ.get('ROS_DISTRO') == 'humble':
        os.environ.setdefault('ROS_LOCALHOST_ONLY', '1')

    import rclpy
    from rclpy.context import Context
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from rclpy.signals import SignalHandlerOptions

    from pneumatic_rig.analysis import topics as tp
    from pneumatic_rig.nodes.common import reduce_timer_slack
    from pneumatic_rig.runtime.environment import domain_id_or_default
    from pneumatic_rig.runtime.recorder import WRITE_ERRORS, GraphRecorder, TopicSelection

    stop: list[int] = []
    previous = {}
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM):
            previous[sig] = signal.signal(sig, lambda signum, frame: stop.append(signum))
    quiet = args.quiet

    def log(line: str) -> None:
        if not quiet:
            print(line, flush=True)

    reduce_timer_slack()
    domain = domain_id_or_default(args.domain_id)
    context = Context()
    rclpy.init(context=context, domain_id=domain, signal_handler_options=SignalHandlerOptions.NO)
    node = None
    recorder = None
    failure: BaseException | None = None
    try:
        node = Node(
            'pneumatic_rig_record',
            context=context,
            start_parameter_services=False,
            parameter_overrides=[Parameter('use_sim_time', value=bool(args.use_sim_time))],
        )
        names = tuple(tp.resolve(name, args.namespace) for name in (args.topics or ()))
        selection = TopicSelection(
            names=names,
            all=bool(args.all),
            namespace=args.namespace,
            exclude=args.exclude,
            include_hidden=bool(args.include_hidden),
        )
        try:
            recorder = GraphRecorder(
                node, bag, selection=selection, storage=args.storage, depth=args.depth, log=log
            )
        except WRITE_ERRORS as error:
            reason = getattr(error, 'strerror', None) or error
            print(f'error: {bag}: cannot create the bag ({reason})', file=sys.stderr)
            return EXIT_ERROR
        log(
            f'recording into {bag} ({args.storage}, ROS domain {domain}); '
            'Ctrl-C or SIGTERM stops and closes the bag. '
            f'If this process is killed, the bag is readable up to its last flush '
            f'(every {args.flush_interval:g} s): pneumatic-rig record --recover {bag}'
        )
        start = time.monotonic()
        next_discovery = start
        next_flush = start + args.flush_interval
        end = start + args.duration if args.duration is not None else None
        take_all, sleep = recorder.take_all, time.sleep
        try:
            while not stop:
                now = time.monotonic()
                if now >= next_discovery:
                    recorder.discover()
                    next_discovery = now + args.discovery_interval
                if now >= next_flush:
                    recorder.flush()
                    next_flush = now + args.flush_interval
                if end is not None and now >= end:
                    break
                if not take_all():
                    sleep(0.0005)
            take_all()
            recorder.close()
        except WRITE_ERRORS as error:  # a full disk: the bag stays unfinished, recoverable
            failure = error
            recorder.abort()
    finally:
        if recorder is not None:
            recorder.close()
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown(context=context)
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    if failure is not None:
        print(f'error: {recorder.write_failure(failure)}', file=sys.stderr)
        return EXIT_ERROR
    reason = f'signal {signal.Signals(stop[0]).name}' if stop else 'duration reached'
    print(
        f'{bag}: {recorder.message_count} messages on {len(recorder.topics)} topics '
        f'({reason}); bag closed'
    )
    for name in sorted(recorder.topics):
        print(f'  {name:32s} {recorder.counts[name]:8d}')
    for name in selection.missing(recorder.topics):
        print(f'  {name:32s} never published (not in the bag)')
    for name, why in sorted(recorder.skipped.items()):
        print(f'  {name:32s} skipped: {why}')
    return 0
