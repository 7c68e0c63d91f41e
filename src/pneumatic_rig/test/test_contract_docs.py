"""docs/ARCHITECTURE.md states the contract: its topic table and metric keys are the code's."""

from __future__ import annotations

import re
from pathlib import Path

from pneumatic_rig.analysis.metrics import METRIC_KEYS
from pneumatic_rig.analysis.topics import topics_markdown

ARCHITECTURE = Path(__file__).resolve().parents[3] / 'docs' / 'ARCHITECTURE.md'


def _section(title: str) -> str:
    text = ARCHITECTURE.read_text(encoding='utf-8')
    return text.split(f'\n## {title}\n', 1)[1].split('\n## ', 1)[0]


def test_the_topic_table_is_the_one_in_analysis_topics() -> None:
    block = _section('Topics').split('-->\n', 1)[1].split('<!-- end topics -->', 1)[0]
    assert block == topics_markdown()


def test_the_metrics_are_listed_in_the_order_of_metrics_json() -> None:
    listed = re.findall(r'`([a-z_]+)`', _section('Metrics').split('in this\norder:', 1)[1])
    assert tuple(listed) == METRIC_KEYS


def test_every_module_the_page_names_exists() -> None:
    src = ARCHITECTURE.parents[1] / 'src'
    named = re.findall(r'^\| `([a-z_/]+\.py)`', _section('Layers'), flags=re.M)
    assert len(named) > 30
    roots = (src / 'pneumatic_rig_model', src / 'pneumatic_rig' / 'pneumatic_rig')
    missing = [m for m in named if not any((root / m).is_file() for root in roots)]
    assert missing == []
