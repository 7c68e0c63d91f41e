"""Soak: the full loop in real time for a long time, recorded.

Lost messages, memory growth, missed deadlines, message rates.

:func:`soak` runs a scenario's four nodes as separate processes (their console scripts, as
``ros2 run`` starts them) at the rig file's rates (1 kHz sensors and control) on the wall clock,
with the recorder (:class:`~pneumatic_rig.runtime.recorder.Recorder`, ``take_all`` loop) in this
process writing every rig topic into a bag. The reference is laship_sine_8mm's sine, so the
setpoint changes at every sample and the valves switch all along.

* Lost messages, per topic: the nodes count what they publish and, at every subscription match,
  how many they had published by then (``$PNEUMATIC_RIG_STATS_DIR``); the recorder joins after
  the loop runs, so the count at its match is where its share starts. Lost = published after
  the recorder's match - recorded (<= 0: nothing lost; a few more recorded than counted is the
  latency of the match event). The nodes stop first (SIGINT, one process at a time:
  :meth:`~pneumatic_rig.runtime.processes.NodeProcesses.stop`; before their publishers go
  they wait until the recorder acknowledged what they published), the recorder drains until
  nothing has come for ``quiet_s``, then the bag is closed.
* Memory: RSS and USS of every node process and of this one (the recorder) every
  ``sample_every_s``; growth = last - first sample after ``warmup_s``, and the slope of a
  straight-line fit [MB/min].
* Deadlines: the controller's missed sample instants (a sample period without an encoder
  reading) and the longest run of them, the plant's late ticks (a gap > 1.5 periods) and its
  longest gap, from the window opened at the recorder's start (SIGUSR1).
* Rates: messages per second each node published on each topic in that window.

Every wait (the loop running, the recorder hearing every topic, the nodes exiting) is bounded
by ``startup_timeout_s`` (default 60 s: generous for a loaded 2-core machine); none of them is
a figure. The deadline and memory figures are reported, not judged: bench/bench_soak.py
compares them with its targets.
"""

from __future__ import annotations

import json
import os
import signal
import tempfile
import time
from pathlib import Path
from typing import Any

from pneumatic_rig.analysis import topics as tp
from pneumatic_rig.configuration.params_file import node_parameters, write_params_file
from pneumatic_rig.configuration.scenario import load_scenario
from pneumatic_rig.runtime.environment import domain_id_or_default, loopback_environment
from pneumatic_rig.runtime.processes import NodeProcesses, read_stats

__all__ = ['soak', 'lost_messages']

MB = 2**20


def _last_join(events: list[list[int]] | list[tuple[int, int]]) -> tuple[int, int] | None:
    """``(subscriptions, published)`` at the last match that added a subscription.

    That is the recorder's match: it joins last.
    """
    joined, previous = None, 0
    for count, published in events:
        if count > previous:
            joined = (count, published)
        previous = count
    return joined


def lost_messages(
    stats: list[dict[str, Any]], recorded: dict[str, int]
) -> dict[str, dict[str, int]]:
    """Per topic: published after the recorder's match, recorded, and lost.

    lost = published - recorded.
    """
    out: dict[str, dict[str, int]] = {}
    for node in stats:
        for topic, total in node.get('published', {}).items():
            join = _last_join(node.get('matched_at', {}).get(topic, []))
            since = total - (join[1] if join else 0)
            got = recorded.get(topic, 0)
            out[topic] = {'published': since, 'recorded': got, 'lost': since - got}
    return out


def _fit_mb_per_min(samples: list[tuple[float, float]]) -> float | None:
    if len(samples) < 3:
        return None
    import numpy as np

    t = np.array([s[0] for s in samples]) / 60.0
    y = np.array([s[1] for s in samples]) / MB
    return float(np.polyfit(t, y, 1)[0])


def soak(
    duration_s: float,
    *,
    out_dir: Path | None = None,
    domain_id: int | None = None,
    scenario: str = 'laship_sine_8mm',
    sample_every_s: float = 5.0,
    warmup_s: float = 5.0,
    qos_depth: int | None = None,
    progress: Any = None,
    startup_timeout_s: float = 60.0,
    quiet_s: float = 0.5,
) -> dict[str, Any]:
    """Run the soak for ``duration_s`` [s] of recording; return the figures (module docstring).

    ``out_dir`` keeps the bag, the logs and the node statistics (default: a temporary
    directory, removed). ``qos_depth``: the nodes' and the recorder's history depth (default:
    the rig file's, 10). ``startup_timeout_s`` bounds each wait (start-up, every topic heard,
    the nodes' exit); ``quiet_s``: the recorder drains until nothing came for that long.
    """
    import psutil
    import rclpy
    from rclpy.context import Context
    from rclpy.node import Node
    from rclpy.signals import SignalHandlerOptions
    from std_msgs.msg import Float64

    from pneumatic_rig.nodes.common import make_executor, reduce_timer_slack
    from pneumatic_rig.nodes.qos import DEFAULT_QOS_DEPTH, rig_qos
    from pneumatic_rig.runtime.recorder import Recorder

    reduce_timer_slack()
    keep = out_dir is not None
    tmp_dir = None if keep else tempfile.TemporaryDirectory(prefix='pneumatic_rig_soak_')
    root = Path(out_dir) if keep else Path(tmp_dir.name)  # type: ignore[union-attr]
    root.mkdir(parents=True, exist_ok=True)
    nodes = node_parameters(load_scenario(scenario))
    depth = qos_depth or DEFAULT_QOS_DEPTH
    if qos_depth is not None:
        for section in nodes.values():
            section['qos_depth'] = qos_depth
    params = write_params_file(root / 'params.yaml', nodes)
    domain = domain_id_or_default(domain_id)
    env = loopback_environment()
    env['ROS_DOMAIN_ID'] = str(domain)
    env['PNEUMATIC_RIG_STATS_DIR'] = str(root / 'stats')
    context = Context()
    rclpy.init(context=context, domain_id=domain, signal_handler_options=SignalHandlerOptions.NO)
    listener = Node('soak_recorder', context=context)
    children = None
    recorder = None
    memory: dict[str, list[tuple[float, int, int]]] = {}
    result: dict[str, Any] = {'scenario': scenario, 'duration_s': duration_s, 'qos_depth': depth}
    try:
        children = NodeProcesses(params, namespace='', env=env, log_dir=root / 'logs')
        # the loop runs (duty commands flow) before the recorder joins: its match then comes last
        seen: list[int] = []
        probe = listener.create_subscription(
            Float64, 'valve_b/duty_cycle', lambda m: seen.append(1), rig_qos()
        )
        executor = make_executor('events', context=context)
        executor.add_node(listener)
        deadline = time.monotonic() + startup_timeout_s
        while len(seen) < 500:
            children.check_alive()
            if time.monotonic() > deadline:
                raise RuntimeError(
                    f'the loop did not run within {startup_timeout_s:g} s '
                    f'(logs in {root / "logs"})'
                )
            executor.spin_once(timeout_sec=0.05)
        executor.remove_node(listener)
        executor.shutdown()
        listener.destroy_subscription(probe)
        recorder = Recorder(
            listener,
            root / 'run',
            qos_depth=depth,
            custom_data={'pneumatic_rig.scenario': scenario, 'pneumatic_rig.mode': 'position'},
        )
        take_all = recorder.take_all
        wanted = [tp.resolve(t, '') for t in tp.RIG_TOPICS]
        deadline = time.monotonic() + startup_timeout_s
        while any(recorder.counts.get(t, 0) == 0 for t in wanted):
            if not take_all():
                time.sleep(0.0005)
            if time.monotonic() > deadline:
                missing = [t for t in wanted if recorder.counts.get(t, 0) == 0]
                raise RuntimeError(
                    f'the recorder got nothing on {missing} within {startup_timeout_s:g} s'
                )
        for proc in children.procs.values():
            os.kill(proc.pid, signal.SIGUSR1)  # deadline and tick counts from here
        procs = {name: psutil.Process(p.pid) for name, p in children.procs.items()}
        procs['recorder (this process)'] = psutil.Process()
        for p in procs.values():
            p.cpu_percent(None)
        start = time.monotonic()
        next_sample = start
        next_check = start
        while (now := time.monotonic()) - start < duration_s:
            if not take_all():
                time.sleep(0.0005)
            if now >= next_sample:
                for name, p in procs.items():
                    info = p.memory_full_info()
                    memory.setdefault(name, []).append((now - start, info.rss, info.uss))
                next_sample += sample_every_s
                if progress is not None:
                    progress(now - start)
            if now >= next_check:
                children.check_alive()
                next_check = now + 0.5
        result['cpu_percent'] = {name: round(p.cpu_percent(None), 1) for name, p in procs.items()}
        for name, p in procs.items():
            info = p.memory_full_info()
            memory.setdefault(name, []).append((time.monotonic() - start, info.rss, info.uss))
        # the nodes stop first, one at a time (NodeProcesses.stop) while the recorder takes
        # what they send until they exit (they linger until it acknowledged it all); then it
        # takes what is still on its way and closes the bag
        result['exit_codes'] = children.stop(startup_timeout_s, while_waiting=take_all)
        # what is still on its way: until nothing has come for quiet_s (bounded)
        last_taken = time.monotonic()
        drain_deadline = last_taken + startup_timeout_s
        while (now := time.monotonic()) - last_taken < quiet_s and now < drain_deadline:
            if take_all():
                last_taken = now
            else:
                time.sleep(0.001)
    finally:
        if children is not None:
            children.stop()
        if recorder is not None:
            recorder.close()
        listener.destroy_node()
        rclpy.try_shutdown(context=context)
    stats = read_stats(root / 'stats')
    recorded = dict(recorder.counts) if recorder is not None else {}
    lost = lost_messages(stats, recorded)
    result['messages'] = lost
    result['messages_lost'] = sum(max(0, v['lost']) for v in lost.values())
    result['messages_recorded'] = sum(recorded.values())
    result['memory'] = {}
    for name, series in memory.items():
        after = [s for s in series if s[0] >= warmup_s] or series
        result['memory'][name] = {
            'rss_start_mb': round(after[0][1] / MB, 2),
            'rss_end_mb': round(after[-1][1] / MB, 2),
            'rss_growth_mb': round((after[-1][1] - after[0][1]) / MB, 2),
            'uss_growth_mb': round((after[-1][2] - after[0][2]) / MB, 2),
            'rss_slope_mb_per_min': None
            if (f := _fit_mb_per_min([(t, r) for t, r, _ in after])) is None
            else round(f, 3),
        }
    by_node = {s['node'].strip('/'): s for s in stats}
    ctrl = by_node.get('controller', {})
    plant = by_node.get('plant_simulator', {})
    result['deadlines'] = {
        'controller_samples': ctrl.get('window_samples'),
        'controller_missed': ctrl.get('missed_deadlines'),
        'controller_longest_miss': ctrl.get('longest_miss'),
        'controller_late_samples': ctrl.get('late_samples'),
        'plant_samples': plant.get('window_samples'),
        'plant_late_ticks': plant.get('late_ticks'),
        'plant_max_tick_gap_ms': None
        if plant.get('max_tick_gap_s') is None
        else round(plant['max_tick_gap_s'] * 1e3, 2),
        'failsafes': by_node.get('valve_driver', {}).get('window_failsafes'),
        'window_s': ctrl.get('window_s'),
    }
    result['rates_hz'] = {
        topic: round(count / node['window_s'], 1)
        for node in stats
        if node.get('window_s')
        for topic, count in node.get('window_published', {}).items()
    }
    if keep:
        (root / 'soak.json').write_text(json.dumps(result, indent=2), encoding='utf-8')
    else:
        tmp_dir.cleanup()  # type: ignore[union-attr]
    return result
