"""Soak, 30 s: the full loop in real time at 1 kHz with the recorder on.

Only what holds on any machine is asserted: no message lost (the nodes' own counts against
the recorder's), every node alive to the end and exiting with 0, memory growth bounded with a
wide margin. The wall-clock figures (missed deadlines and their longest run, late plant
ticks, fail-safes, message rates) depend on the machine and its load: bench/bench_soak.py
reports them (10 minutes by default) and compares them with its targets.
"""

from __future__ import annotations

from pathlib import Path

import pytest
from pneumatic_rig.analysis import topics as tp
from pneumatic_rig.runtime.soak import lost_messages, soak

#: RSS growth per node process over the 25 s after the warm-up [MB], a wide margin: measured
#: 0.1 MB on a quiet machine; history queues (depth 1000 per topic) filling up behind a slow
#: recorder on a loaded one add a few MB at most; a leak of ~1 kB per message on one 1 kHz topic
#: (25 MB) fails it. bench/bench_soak.py's target is 10 MB in 10 minutes.
MEMORY_GROWTH_LIMIT_MB = 16.0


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
        # the last join (after an unmatch), at 30
        '/b': {'published': 20, 'recorded': 19, 'lost': 1},
    }


@pytest.mark.slow
@pytest.mark.realtime
def test_30_s_soak_loses_no_message_and_memory_stays_bounded(
    tmp_path: Path, ros_domain_id: int
) -> None:
    result = soak(
        30.0, out_dir=tmp_path, domain_id=ros_domain_id, qos_depth=1000, sample_every_s=2.0
    )
    # the nodes ran to the end (soak checks them every 0.5 s) and exited cleanly on SIGINT
    assert all(code == 0 for code in result['exit_codes'].values()), result['exit_codes']
    messages = result['messages']
    # every rig topic was counted by its node and heard by the recorder
    assert {tp.resolve(t, '') for t in tp.RIG_TOPICS} <= set(messages), sorted(messages)
    for topic, counts in messages.items():
        assert counts['published'] > 0 and counts['recorded'] > 0, (topic, counts)
        # <= 0: a few more recorded than counted is the latency of the match event
        assert counts['lost'] <= 0, (topic, counts)
    assert result['messages_lost'] == 0
    nodes = {k: v for k, v in result['memory'].items() if not k.startswith('recorder')}
    assert len(nodes) == 4, result['memory']  # the recorder is this pytest process: left out
    for name, memory in nodes.items():
        assert memory['rss_growth_mb'] < MEMORY_GROWTH_LIMIT_MB, (name, memory)
