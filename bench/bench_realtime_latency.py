"""Real time at 1 kHz, the four nodes as separate processes: latency, missed deadlines, CPU, RAM.

A probe node in this process (EventsExecutor) listens to ``encoder/position``,
``valve_b/duty_cycle`` and both gates while laship_step_10mm runs in real time.

* encoder -> duty: for each duty command, its arrival at the probe minus the stamp of the
  encoder sample the controller computed it from (the controller samples on the reading,
  so it is the latest encoder the probe saw before the duty). An upper bound: it includes
  the probe's own receive path.
* encoder delivery: arrival of each encoder sample at the probe minus its stamp (the plant's
  publish, one DDS hop and a Python receive: the part of encoder -> duty before the controller).
* duty -> gate: a command takes effect at the next PWM period start (the duty register is
  latched there), so the gate's part of the chain is its timing error: arrival of each
  period-start edge of valve b minus the ideal edge time (the PWM grid, fitted as the
  earliest arrival phase modulo the period).
* chain: encoder -> duty plus gate timing error, sample by sample (p99 of the sum's bound:
  p99(enc->duty) + p99(gate)).
* missed controller deadlines: sample periods without a duty command, of all periods
  between the first and last command; late samples: encoder -> duty > one sample period.
* CPU (% of one core over the measurement window) and memory (RSS, USS) per node process.
* encoder rate and controller samples against the expected ones (what the wall-clock tests
  used to bound: they now assert only that the loop closes).
* fail-safe (``failsafe``), after the window: the controller is killed by its PID (SIGKILL);
  the last duty command's arrival at the probe minus the kill, the valve driver's fail-safe
  (the time stamp of its log line) and the gates' off edges at the probe, each after the last
  duty command's arrival at the probe, against ``command_timeout_s`` (the probe hears that
  command a little after the valve driver: the fail-safe can look a few ms early). The node
  restart test asserts only that the fail-safe fires and the valves end de-energised.
* the record command (``record``, unless ``--no-record``): ``pneumatic-rig record`` in its own
  process, every rig topic (reliable, the rig's depth 10) and one best-effort topic published
  from here at 1 kHz for ``--record-duration`` s. A clean run (SIGINT once every reliable
  message is acknowledged): reliable messages lost at the rig's and the recorder's default
  depths, and the share of best-effort messages recorded. Killed runs (``--record-kills``,
  SIGKILL while the messages flow, ``--flush-interval`` 0.25 s): what each kill lost, in ms of
  publishing (the most of any topic), against the flush interval (test_recorder asserts only
  that the bag holds every topic up to a flush, and recovers).

    .venv/bin/python bench/bench_realtime_latency.py [--duration 10] [--no-record] [--json F]
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
import psutil

os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')

import rclpy
from _common import bench_parser, report
from pneumatic_rig.cli.record import record_command
from pneumatic_rig.configuration.params_file import node_parameters, write_params_file
from pneumatic_rig.configuration.scenario import load_scenario
from pneumatic_rig.nodes.common import fast_now_ns, make_executor, reduce_timer_slack
from pneumatic_rig.nodes.qos import rig_qos
from pneumatic_rig.runtime.environment import loopback_environment
from pneumatic_rig.runtime.processes import NodeProcesses
from rclpy.context import Context
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool, Float64

WAIT_S = 60.0  # start-up and discovery: generous for a loaded machine
RECORD_FLUSH_S = 0.25
BEST_EFFORT_TOPIC = 'bench/best_effort'
#: ``[WARN] [1700000000.123456789] [valve_driver]: fail-safe: ...`` (rcutils' default format)
FAILSAFE_LINE = re.compile(r'\[(\d+)\.(\d{9})\] \[[^\]]*valve_driver\]: fail-safe:')


def _pct(values: np.ndarray, q: float) -> float:
    return float(np.percentile(values, q)) if values.size else float('nan')


def _ms(ns: float | None) -> float | None:
    return None if ns is None else round(ns * 1e-6, 3)


def _measure_failsafe(
    children: NodeProcesses,
    executor: Any,
    now: Any,
    duty_events: list[tuple[int, int]],
    gate_edges: dict[str, list[tuple[int, bool]]],
    timeout_s: float,
) -> dict[str, Any]:
    """Kill the controller (SIGKILL, by PID); time the fail-safe after its last duty command."""
    log = children.logs['valve_driver']
    offset = log.stat().st_size
    t_kill = now()
    # by its PID, without waiting: the probe keeps taking the last commands as they come
    os.kill(children.procs['controller'].pid, signal.SIGKILL)
    stamp = None
    end = time.monotonic() + timeout_s + WAIT_S
    while stamp is None and time.monotonic() < end:
        executor.spin_once(timeout_sec=0.05)
        found = FAILSAFE_LINE.search(log.read_bytes()[offset:].decode(errors='replace'))
        if found:
            stamp = int(found.group(1)) * 1_000_000_000 + int(found.group(2))
    settle = time.monotonic() + 0.5  # the off edges on their way
    while time.monotonic() < settle:
        executor.spin_once(timeout_sec=0.05)
    children.kill('controller')  # reaped
    last_duty = duty_events[-1][0] if duty_events else None
    off = [t for edges in gate_edges.values() for t, on in edges if not on and t > t_kill]
    if last_duty is None:
        return {'command_timeout_ms': timeout_s * 1e3, 'error': 'no duty command heard'}
    to_failsafe = None if stamp is None else stamp - last_duty
    return {
        'command_timeout_ms': round(timeout_s * 1e3, 3),
        'kill_to_last_duty_ms': _ms(last_duty - t_kill),
        'last_duty_to_failsafe_ms': _ms(to_failsafe),
        'failsafe_after_timeout_ms': None
        if to_failsafe is None
        else _ms(to_failsafe - timeout_s * 1e9),
        # None: both valves were already off when it fired (no edge to send)
        'last_duty_to_gates_off_ms': _ms(max(off) - last_duty) if off else None,
        'valves_off_at_the_end': all(
            not edges or edges[-1][1] is False for edges in gate_edges.values()
        ),
    }


class _RecordLoad:
    """Every rig topic (reliable, depth ``depth``) and one best-effort topic, from this process."""

    def __init__(self, domain: int, depth: int) -> None:
        from pneumatic_rig.analysis import topics as tp
        from pneumatic_rig.runtime.recorder import message_class
        from rclpy.qos import QoSProfile, ReliabilityPolicy

        self.context = Context()
        rclpy.init(
            context=self.context, domain_id=domain, signal_handler_options=SignalHandlerOptions.NO
        )
        self.node = Node('record_load', context=self.context)
        self.reliable = []
        for name in tp.RIG_TOPICS:
            cls = message_class(tp.TOPIC_TYPES[name])
            self.reliable.append((self.node.create_publisher(cls, name, rig_qos(depth)), cls()))
        qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT)
        self.best_effort = (self.node.create_publisher(Float64, BEST_EFFORT_TOPIC, qos), Float64())
        self.names = [pub.topic_name for pub, _ in self.reliable]

    def all(self) -> list[Any]:
        return [*self.reliable, self.best_effort]

    def wait_matched(self, proc: subprocess.Popen[bytes]) -> None:
        end = time.monotonic() + WAIT_S
        while not all(pub.get_subscription_count() >= 1 for pub, _ in self.all()):
            if proc.poll() is not None or time.monotonic() > end:
                raise RuntimeError('the recorder did not subscribe to every topic')
            time.sleep(0.02)

    def publish(self, seconds: float, rate_hz: float = 1000.0) -> int:
        """Publish every topic at ``rate_hz`` for ``seconds``; the messages per topic."""
        n = round(seconds * rate_hz)
        start = time.perf_counter()
        for k in range(n):
            while time.perf_counter() < start + k / rate_hz:
                pass
            for pub, msg in self.all():
                pub.publish(msg)
        return n

    def wait_acked(self) -> bool:
        from rclpy.duration import Duration

        return all(
            pub.wait_for_all_acked(Duration(seconds=WAIT_S / len(self.reliable)))
            for pub, _ in self.reliable
        )

    def close(self) -> None:
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


def _record_once(load: _RecordLoad, bag: Path, domain: int, seconds: float, kill: bool) -> Any:
    """One recording by ``pneumatic-rig record``; (messages per topic, topic -> recorded)."""
    cmd = record_command(
        bag,
        domain,
        '--flush-interval',
        str(RECORD_FLUSH_S),
        '--quiet',
        '--topics',
        *load.names,
        '/' + BEST_EFFORT_TOPIC,
    )
    env = dict(loopback_environment(), ROS_DOMAIN_ID=str(domain))
    proc = subprocess.Popen(
        cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, env=env, stdin=subprocess.DEVNULL
    )
    try:
        load.wait_matched(proc)
        n = load.publish(seconds)
        if kill:
            proc.send_signal(signal.SIGKILL)  # while the messages still flow
            proc.communicate(timeout=WAIT_S)
            from pneumatic_rig.analysis.bag_recovery import scan_mcap

            return n, True, scan_mcap(bag / f'{bag.name}.mcap').counts()
        acked = load.wait_acked()
        proc.send_signal(signal.SIGINT)
        proc.communicate(timeout=WAIT_S)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    from rosbags.rosbag2 import Reader

    with Reader(bag) as reader:
        return n, acked, {c.topic: c.msgcount for c in reader.connections}


def _measure_record(domain: int, seconds: float, kills: int, tmp: Path) -> dict[str, Any]:
    """``pneumatic-rig record`` at 1 kHz: a clean run and killed ones (the module docstring)."""

    def once(bag: Path, kill: bool) -> Any:
        # a new participant each time: it never hears of the readers of a killed recorder, which
        # the old one would count as subscribers until their lease ran out
        load = _RecordLoad(domain, depth=10)
        try:
            return load.names, *_record_once(load, bag, domain, seconds, kill)
        finally:
            load.close()

    names, n, acked, clean = once(tmp / 'clean', kill=False)
    lost = {t: n - clean.get(t, 0) for t in names}
    best_effort = clean.get('/' + BEST_EFFORT_TOPIC, 0)
    cut: list[float] = []
    for j in range(kills):
        _, k, _, killed = once(tmp / f'killed{j}', kill=True)
        cut.append(float(max(k - killed.get(t, 0) for t in names)))  # 1 kHz: 1 ms a message
    return {
        'rate_hz': 1000.0,
        'messages_per_topic': n,
        'topics': len(names),
        'reliable_all_acknowledged': acked,
        'reliable_lost': int(sum(lost.values())),
        'reliable_lost_per_topic': {t: v for t, v in lost.items() if v},
        'best_effort_recorded_percent': round(100.0 * best_effort / n, 2) if n else None,
        'flush_interval_ms': RECORD_FLUSH_S * 1e3,
        'killed_lost_ms': cut,
    }


def main(argv: list[str] | None = None) -> int:
    parser = bench_parser(__doc__, 151)
    parser.add_argument('--duration', type=float, default=10.0, help='measurement window [s]')
    parser.add_argument(
        '--no-record', action='store_true', help='leave out the record command figures'
    )
    parser.add_argument(
        '--record-duration', type=float, default=3.0, help='publishing per recording [s]'
    )
    parser.add_argument('--record-kills', type=int, default=3, help='killed recordings')
    parser.add_argument(
        '--record-domain-id',
        type=int,
        default=int(os.environ.get('BENCH_RECORD_DOMAIN_ID', '154')),
    )
    args = parser.parse_args(argv)
    reduce_timer_slack()
    scenario = load_scenario('laship_step_10mm')
    nodes = node_parameters(scenario)
    nodes['reference']['reference.step_time_s'] = 2.0
    period_s = nodes['valve_driver']['pwm.period_s']
    sample_s = nodes['controller']['sample_period_s']
    env = loopback_environment()
    env['ROS_DOMAIN_ID'] = str(args.domain_id)
    context = Context()
    rclpy.init(
        context=context, domain_id=args.domain_id, signal_handler_options=SignalHandlerOptions.NO
    )
    probe = Node('latency_probe', context=context)
    now = fast_now_ns(probe.get_clock())
    enc_stamps: list[int] = []
    enc_arrivals: list[int] = []
    duty_events: list[tuple[int, int]] = []  # (arrival, latest encoder stamp)
    gate_on: list[int] = []
    gate_edges: dict[str, list[tuple[int, bool]]] = {'a': [], 'b': []}  # (arrival, state)

    def on_encoder(msg: JointState) -> None:
        enc_arrivals.append(now())
        enc_stamps.append(msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec)

    def on_duty(msg: Float64) -> None:
        duty_events.append((now(), enc_stamps[-1] if enc_stamps else -1))

    def on_gate(msg: Bool) -> None:
        t = now()
        gate_edges['b'].append((t, msg.data))
        if msg.data:
            gate_on.append(t)

    probe.create_subscription(JointState, 'encoder/position', on_encoder, rig_qos(100))
    probe.create_subscription(Float64, 'valve_b/duty_cycle', on_duty, rig_qos(100))
    probe.create_subscription(Bool, 'valve_b/gate', on_gate, rig_qos(100))
    probe.create_subscription(
        Bool, 'valve_a/gate', lambda m: gate_edges['a'].append((now(), m.data)), rig_qos(100)
    )
    executor = make_executor('events', context=context)
    executor.add_node(probe)
    with tempfile.TemporaryDirectory() as tmp:
        params = write_params_file(Path(tmp) / 'params.yaml', nodes)
        children = NodeProcesses(params, namespace='', env=env, log_dir=Path(tmp) / 'logs')
        try:
            deadline = time.monotonic() + WAIT_S
            while not (enc_stamps and duty_events) and time.monotonic() < deadline:
                executor.spin_once(timeout_sec=0.05)
            warm = time.monotonic() + 1.0
            while time.monotonic() < warm:
                executor.spin_once(timeout_sec=0.05)
            procs = {name: psutil.Process(p.pid) for name, p in children.procs.items()}
            for p in procs.values():
                p.cpu_percent(None)
            enc_stamps.clear()
            enc_arrivals.clear()
            duty_events.clear()
            gate_on.clear()
            end = time.monotonic() + args.duration
            while time.monotonic() < end:
                executor.spin_once(timeout_sec=0.05)
            usage = {}
            for name, p in procs.items():
                info = p.memory_full_info()
                usage[name] = {
                    'cpu_percent': round(p.cpu_percent(None), 1),
                    'rss_mb': round(info.rss / 2**20, 1),
                    'uss_mb': round(info.uss / 2**20, 1),
                }
            me = psutil.Process()
            usage['probe (this process)'] = {'rss_mb': round(me.memory_info().rss / 2**20, 1)}
            # the window ends here: what the probe hears from now on is the fail-safe's
            window = [list(x) for x in (enc_stamps, enc_arrivals, duty_events, gate_on)]
            failsafe = _measure_failsafe(
                children,
                executor,
                now,
                duty_events,
                gate_edges,
                nodes['valve_driver']['command_timeout_s'],
            )
        finally:
            children.stop()
        executor.shutdown()
        probe.destroy_node()
        rclpy.try_shutdown(context=context)
        record = (
            None
            if args.no_record
            else _measure_record(
                args.record_domain_id, args.record_duration, args.record_kills, Path(tmp)
            )
        )
    enc_stamps, enc_arrivals, duty_events, gate_on = window

    lat = np.array([(a - s) * 1e-6 for a, s in duty_events if s > 0])  # ms
    arrivals = np.array([a for a, _ in duty_events], dtype=np.int64)
    span = (arrivals[-1] - arrivals[0]) * 1e-9 if arrivals.size > 1 else 0.0
    expected = round(span / sample_s) + 1 if span else 0
    missed = max(0, expected - arrivals.size)
    on = np.array(gate_on, dtype=np.int64)
    gate_err = np.array([])
    if on.size > 2:
        period_ns = round(period_s * 1e9)
        phase = np.mod(on, period_ns)
        base = int(np.min(phase))
        gate_err = ((phase - base) % period_ns) * 1e-6
        gate_err = gate_err[gate_err < period_s * 1e3 / 2]
    enc = np.array(enc_stamps, dtype=np.int64)
    hop = (
        np.array(enc_arrivals, dtype=np.int64) - enc
    ) * 1e-6  # ms: plant publish + one DDS hop + a Python receive
    enc_rate = (enc.size - 1) / ((enc[-1] - enc[0]) * 1e-9) if enc.size > 1 else 0.0
    result = {
        'duration_s': args.duration,
        'encoder_rate_hz': round(enc_rate, 1),
        'encoder_to_duty_ms': {
            'median': round(_pct(lat, 50), 3),
            'p99': round(_pct(lat, 99), 3),
            'max': round(float(lat.max()) if lat.size else float('nan'), 3),
        },
        'encoder_delivery_ms': {'median': round(_pct(hop, 50), 3), 'p99': round(_pct(hop, 99), 3)},
        'gate_timing_error_ms': {
            'median': round(_pct(gate_err, 50), 3),
            'p99': round(_pct(gate_err, 99), 3),
            'edges': int(gate_err.size),
        },
        'chain_p99_bound_ms': round(_pct(lat, 99) + _pct(gate_err, 99), 3),
        'controller_samples': int(arrivals.size),
        'expected_samples': int(expected),
        'missed_deadlines_percent': round(100.0 * missed / expected, 3) if expected else None,
        'late_samples_percent': round(100.0 * float(np.mean(lat > sample_s * 1e3)), 3)
        if lat.size
        else None,
        'per_node': usage,
        'failsafe': failsafe,
        'record': record,
        'loadavg': os.getloadavg()[0],
    }
    report(result, args.json)
    return 0


if __name__ == '__main__':
    sys.exit(main())
