"""The nodes' statistics for benchmarks (node_statistics.py): counts, window, SIGUSR1, JSON."""

from __future__ import annotations

import json
import os
import signal
from pathlib import Path

import pytest
from pneumatic_rig.nodes.node_statistics import (
    STATS_DIR_VARIABLE,
    SampleTiming,
    TickTiming,
    install_reset_handler,
    reset_if_requested,
    write_stats,
)
from pneumatic_rig.nodes.qos import rig_qos
from rclpy.parameter import Parameter
from std_msgs.msg import Float64

MS = 1_000_000


def test_tick_timing_late_ticks_longest_gap_and_time_spent() -> None:
    ticks = TickTiming(MS)
    for now, spent in ((0, 10), (MS, 30), (2 * MS, 20), (4 * MS, 5)):  # one 2 ms gap: late
        ticks.tick(now, spent)
    assert ticks.stats() == pytest.approx(
        {'late_ticks': 1, 'max_tick_gap_s': 2e-3, 'tick_time_s': 65e-9, 'max_tick_time_s': 30e-9}
    )
    ticks.restart()  # a clock reset: no gap across it
    ticks.tick(MS // 2, 1)
    assert ticks.late_ticks == 1 and ticks.max_tick_gap_ns == 2 * MS
    ticks.reset()  # a new window; the last tick is kept
    ticks.tick(MS // 2 + 3 * MS, 1)
    assert ticks.stats()['late_ticks'] == 1 and ticks.max_tick_gap_ns == 3 * MS


def test_sample_timing_longest_run_of_misses() -> None:
    timing = SampleTiming()
    timing.missed(3)
    timing.missed(1)
    timing.late_samples += 2
    assert timing.stats() == {'longest_miss': 3, 'late_samples': 2}
    timing.reset()
    assert timing.stats() == {'longest_miss': 0, 'late_samples': 0}


@pytest.fixture
def counted_reference(ros, step_reference, tmp_path: Path, monkeypatch: pytest.MonkeyPatch):  # noqa: ANN001, ANN201
    monkeypatch.setenv(STATS_DIR_VARIABLE, str(tmp_path / 'stats'))
    h = ros()
    node = step_reference(h, Parameter('repeat_period_s', value=0.002))
    got: list[float] = []
    h.probe.create_subscription(Float64, 'setpoint', lambda m: got.append(m.data), rig_qos(100))
    assert h.spin_until(lambda: node.statistics.matched_at.get('/setpoint'))
    clock = [0]

    def run_for(ms: int) -> None:
        """Step the clock ``ms`` times by 1 ms; at each step wait until the node ran its timer
        there and what it published arrived."""
        for _ in range(ms):
            clock[0] += MS
            h.publish_clock(clock[0])
            assert h.spin_until(
                lambda: (
                    h.node_at(node, clock[0])
                    and len(got) == node.statistics.published['/setpoint']
                )
            )

    return h, node, got, run_for, tmp_path / 'stats'


def test_counts_window_sigusr1_and_the_json_written_at_exit(counted_reference) -> None:  # noqa: ANN001
    h, node, got, run_for, directory = counted_reference
    statistics = node.statistics
    assert statistics.enabled
    run_for(10)
    assert h.spin_until(lambda: len(got) == statistics.published['/setpoint'] > 0)
    # the probe's match: one subscription, nothing published yet
    assert statistics.matched_at['/setpoint'] == [(1, 0)]
    before = statistics.published['/setpoint']

    previous = signal.getsignal(signal.SIGUSR1)
    try:
        install_reset_handler()
        install_reset_handler()  # once per process: the same handler
        os.kill(os.getpid(), signal.SIGUSR1)  # a benchmark opens the window
        reset_if_requested([h.probe, node])  # the spin loop, between callbacks
    finally:
        signal.signal(signal.SIGUSR1, previous)
    assert statistics.stats()['window_published'] == {'/setpoint': 0}
    run_for(10)
    assert h.spin_until(lambda: len(got) == statistics.published['/setpoint'])

    write_stats(node)
    (path,) = directory.glob('*.json')
    assert path.name == f'reference.{os.getpid()}.json'
    stats = json.loads(path.read_text(encoding='utf-8'))
    assert stats['node'] == '/reference'
    assert stats['published'] == {'/setpoint': len(got)}
    assert stats['window_published'] == {'/setpoint': len(got) - before}
    assert stats['matched_at'] == {'/setpoint': [[1, 0]]}
    assert stats['resets'] == 0 and stats['callbacks'] >= 20 and stats['window_s'] > 0.0
