"""Soak, 30 s: the full loop in real time at 1 kHz with the recorder on (bench/bench_soak.py runs 10 minutes)."""

from __future__ import annotations

import pytest
from pneumatic_rig.tools.soak import lost_messages, soak


def test_lost_messages_count_from_the_recorders_match() -> None:
    stats = [
        {
            'node': '/plant_simulator',
            'published': {'/a': 100, '/b': 50},
            'matched_at': {'/a': [(1, 3), (2, 40)], '/b': [(1, 0), (0, 20), (1, 30)]},
        }
    ]
    assert lost_messages(stats, {'/a': 60, '/b': 19}) == {
        '/a': {'published': 60, 'recorded': 60, 'lost': 0},  # joined second, at 40
        '/b': {
            'published': 20,
            'recorded': 19,
            'lost': 1,
        },  # the last join (after an unmatch), at 30
    }


@pytest.mark.slow
@pytest.mark.realtime
def test_30_s_soak_loses_no_message_and_memory_stays_bounded(tmp_path, ros_domain_id: int) -> None:  # noqa: ANN001
    result = soak(
        30.0, out_dir=tmp_path, domain_id=ros_domain_id, qos_depth=1000, sample_every_s=2.0
    )
    assert all(code == 0 for code in result['exit_codes'].values()), result['exit_codes']
    for topic, counts in result['messages'].items():
        assert counts['lost'] <= 0, (
            topic,
            counts,
        )  # a few more recorded than counted: the match event's latency
        assert counts['recorded'] > 500 or topic.endswith('/gate'), (topic, counts)
    assert result['messages_recorded'] > 200_000  # 11 topics, most at 1 kHz
    for name, memory in result['memory'].items():
        if name.startswith('recorder'):
            continue  # this pytest process
        assert memory['rss_growth_mb'] < 8.0, (
            name,
            memory,
        )  # the 10-minute bench's target is 10 MB
    deadlines = result['deadlines']
    assert deadlines['failsafes'] == 0  # the loop never broke off
    assert deadlines['controller_longest_miss'] < 100, deadlines  # no stall of 0.1 s
