"""Real time at 1 kHz, the four nodes as separate processes: latency, missed deadlines, CPU, RAM.

A probe node in this process (EventsExecutor) listens to ``encoder/position``,
``valve_b/duty_cycle`` and ``valve_b/gate`` while laship_step_10mm runs in real time.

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

    .venv/bin/python bench/bench_realtime_latency.py [--duration 10] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import psutil

os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')

import rclpy
from pneumatic_rig.nodes.common import fast_now_ns, make_executor, reduce_timer_slack
from pneumatic_rig.nodes.qos import rig_qos
from pneumatic_rig.tools.graph_runner import (
    NodeProcesses,
    loopback_environment,
    node_parameters,
    write_params_file,
)
from pneumatic_rig.tools.scenario import load_scenario
from rclpy.context import Context
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool, Float64


def _pct(values: np.ndarray, q: float) -> float:
    return float(np.percentile(values, q)) if values.size else float('nan')


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument('--duration', type=float, default=10.0, help='measurement window [s]')
    parser.add_argument(
        '--domain-id', type=int, default=int(os.environ.get('BENCH_DOMAIN_ID', '151'))
    )
    parser.add_argument('--json', type=Path)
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

    def on_encoder(msg: JointState) -> None:
        enc_arrivals.append(now())
        enc_stamps.append(msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec)

    def on_duty(msg: Float64) -> None:
        duty_events.append((now(), enc_stamps[-1] if enc_stamps else -1))

    def on_gate(msg: Bool) -> None:
        if msg.data:
            gate_on.append(now())

    probe.create_subscription(JointState, 'encoder/position', on_encoder, rig_qos(100))
    probe.create_subscription(Float64, 'valve_b/duty_cycle', on_duty, rig_qos(100))
    probe.create_subscription(Bool, 'valve_b/gate', on_gate, rig_qos(100))
    executor = make_executor('events', context=context)
    executor.add_node(probe)
    with tempfile.TemporaryDirectory() as tmp:
        params = write_params_file(Path(tmp) / 'params.yaml', nodes)
        children = NodeProcesses(params, namespace='', env=env, log_dir=Path(tmp) / 'logs')
        try:
            deadline = time.monotonic() + 30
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
        finally:
            children.stop()
    executor.shutdown()
    probe.destroy_node()
    rclpy.try_shutdown(context=context)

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
        'loadavg': os.getloadavg()[0],
    }
    print(json.dumps(result, indent=2))
    if args.json:
        args.json.write_text(json.dumps(result, indent=2))
    return 0


if __name__ == '__main__':
    sys.exit(main())
