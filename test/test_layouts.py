"""The Foxglove and PlotJuggler layouts in docs/layouts/ name only topics and fields a bag has.

Each layout file is loaded as the tool stores it, every topic and field path it plots is taken
out of it, and each is looked up in a ``simulate`` bag: the topic is there and every one of its
messages (decoded with rosbags) has that field, a number.

* Foxglove (``foxglove_pneumatic_rig.json``): the Plot panels' message paths
  (``/encoder/position.position[0]``); a path on a user script's output
  (``/studio_script/...``) must be a script of the layout, whose ``inputs`` are bag topics and
  whose ``event.message.<field>`` reads exist in them.
* PlotJuggler (``plotjuggler_pneumatic_rig.xml``): the curves' series names as its ROS parser
  makes them (``/chamber_a/pressure/fluid_pressure``; a ``sensor_msgs/JointState`` by joint
  name, ``/encoder/position/piston/position``); a curve of a custom series
  (``customMathEquations``) must be one of the layout, on series of the bag.
"""

from __future__ import annotations

import dataclasses
import json
import re
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any

import pytest
from pneumatic_rig.analysis import topics as tp
from pneumatic_rig.analysis.bag import write_bag
from pneumatic_rig.configuration.scenario import load_scenario
from pneumatic_rig.runtime.simulation import simulate_scenario
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_typestore

LAYOUTS = Path(__file__).resolve().parents[1] / 'docs' / 'layouts'
FOXGLOVE = LAYOUTS / 'foxglove_pneumatic_rig.json'
PLOTJUGGLER = LAYOUTS / 'plotjuggler_pneumatic_rig.xml'
SCRIPT_PREFIX = '/studio_script/'

#: the papers' panels (docs/ARCHITECTURE.md; analysis/plots.py): what each layout must plot
PANEL_TOPICS = {tp.resolve(t.name) for t in tp.TOPICS if t.name != tp.CLOCK_TOPIC}

_TYPESTORE = get_typestore(Stores.ROS2_JAZZY)


@pytest.fixture(scope='module')
def bag_messages(tmp_path_factory: pytest.TempPathFactory) -> dict[str, list[Any]]:
    """Every message of a 1 s ``simulate`` bag of laship_step_10mm, decoded, by topic."""
    scenario = dataclasses.replace(load_scenario('laship_step_10mm'), duration_s=1.0)
    bag = tmp_path_factory.mktemp('layouts') / 'bag'
    write_bag(bag, simulate_scenario(scenario))
    out: dict[str, list[Any]] = {}
    with Reader(bag) as reader:
        for connection in reader.connections:
            out[connection.topic] = []
        for connection, _, data in reader.messages():
            out[connection.topic].append(_TYPESTORE.deserialize_cdr(data, connection.msgtype))
    return out


_STEP = re.compile(r'([A-Za-z_]\w*)(?:\[(\d+)\])?')


def _walk(message: Any, steps: list[str]) -> Any:
    """The value at ``steps`` (``['header', 'stamp', 'sec']``, ``['position[0]']``)."""
    value = message
    for step in steps:
        match = _STEP.fullmatch(step)
        assert match, f'not a field step: {step!r}'
        value = getattr(value, match.group(1))  # AttributeError: no such field
        if match.group(2) is not None:
            value = value[int(match.group(2))]  # IndexError: no such element
    return value


def _assert_number(topic: str, path: str, messages: list[Any], steps: list[str]) -> None:
    assert messages, f'{topic}: no messages in the bag'
    for k, message in enumerate(messages):
        try:
            value = _walk(message, steps)
        except (AttributeError, IndexError) as exc:
            pytest.fail(f'{topic} message {k}: no field {path!r} ({exc})')
        assert isinstance(value, (bool, int, float)) or hasattr(value, 'dtype'), (topic, path)


# ------------------------------------------------------------------------------- Foxglove


def _foxglove_paths(layout: dict[str, Any]) -> list[str]:
    paths = []
    for panel_id, config in layout['configById'].items():
        assert panel_id.startswith('Plot!'), f'{panel_id}: only Plot panels are checked here'
        paths += [p['value'] for p in config['paths']]
    return paths


def _split_message_path(path: str) -> tuple[str, list[str]]:
    """Foxglove's message path ``/topic.field[0].sub`` -> ('/topic', ['field[0]', 'sub'])."""
    topic, _, fields = path.partition('.')
    return topic, fields.split('.') if fields else []


def _leaves(node: Any) -> list[str]:
    if isinstance(node, str):
        return [node]
    assert node['direction'] in ('row', 'column')
    return _leaves(node['first']) + _leaves(node['second'])


def _script(source: str) -> tuple[list[str], str, set[str], list[str]]:
    """A user script's inputs, output topic, output fields, and the message fields it reads."""
    inputs = re.search(r'export const inputs = \[([^\]]*)\]', source)
    output = re.search(r'export const output = "([^"]+)"', source)
    fields = re.search(r'type Output = \{([^}]*)\}', source)
    assert inputs and output and fields, 'script without inputs, output or Output type'
    names = re.findall(r'"([^"]+)"', inputs.group(1))
    out_fields = set(re.findall(r'(\w+)\s*:', fields.group(1)))
    reads = re.findall(r'event\.message\.([\w.\[\]]+)', source)
    return names, output.group(1), out_fields, reads


def test_foxglove_layout_names_only_what_the_bag_has(bag_messages: dict[str, list[Any]]) -> None:
    layout = json.loads(FOXGLOVE.read_text('utf8'))
    assert set(_leaves(layout['layout'])) == set(layout['configById'])
    scripts = {}
    for node in layout['userNodes'].values():
        inputs, output, out_fields, reads = _script(node['sourceCode'])
        assert reads, f'{node["name"]}: reads no field'
        for topic in inputs:
            assert topic in bag_messages, f'script {node["name"]}: input {topic} not in the bag'
        for read in reads:
            steps = read.split('.')
            assert any(all(_has(m, steps) for m in bag_messages[t]) for t in inputs), (
                f'script {node["name"]}: no input has the field {read!r}'
            )
        assert output.startswith(SCRIPT_PREFIX)
        scripts[output] = out_fields

    plotted = set()
    for path in _foxglove_paths(layout):
        topic, steps = _split_message_path(path)
        if topic.startswith(SCRIPT_PREFIX):
            assert topic in scripts, f'{path}: no user script publishes {topic}'
            assert len(steps) == 1 and steps[0] in scripts[topic], path
            continue
        assert topic in bag_messages, f'{path}: topic {topic} not in the bag'
        _assert_number(topic, path, bag_messages[topic], steps)
        plotted.add(topic)
    assert plotted == PANEL_TOPICS


def _has(message: Any, steps: list[str]) -> bool:
    try:
        _walk(message, steps)
    except (AttributeError, IndexError):
        return False
    return True


# ---------------------------------------------------------------------------- PlotJuggler


def _series(name: str, bag_messages: dict[str, list[Any]]) -> tuple[str, list[str]]:
    """A series name of PlotJuggler's ROS parser -> (topic, field steps).

    The topic is the longest bag topic the name starts with; a ``sensor_msgs/JointState``
    series is ``<topic>/<joint name>/<position|velocity|effort>`` (ParserROS's
    ``parseJointStateMsg``), turned into ``<field>[<index of the joint>]`` here.
    """
    topics = [t for t in bag_messages if name.startswith(t + '/')]
    assert topics, f'{name}: no topic of the bag'
    topic = max(topics, key=len)
    rest = name[len(topic) + 1 :].split('/')
    messages = bag_messages[topic]
    if messages and getattr(messages[0], '__msgtype__', '') == tp.JOINT_STATE:
        assert len(rest) == 2 and rest[1] in ('position', 'velocity', 'effort'), name
        joint, field_ = rest
        indices = set()
        for message in messages:
            assert joint in list(message.name), f'{name}: joint {joint!r} not in every message'
            indices.add(list(message.name).index(joint))
        assert len(indices) == 1, f'{name}: joint {joint!r} at different indices'
        return topic, [f'{field_}[{indices.pop()}]']
    return topic, rest


def test_plotjuggler_layout_names_only_what_the_bag_has(
    bag_messages: dict[str, list[Any]],
) -> None:
    root = ET.parse(PLOTJUGGLER).getroot()
    assert root.tag == 'root'
    docks = root.findall('./tabbed_widget/Tab/Container/DockSplitter')
    assert docks, 'no DockSplitter: not a PlotJuggler 3 layout'
    custom = {s.get('name'): s for s in root.findall('./customMathEquations/snippet')}

    def check(name: str) -> str:
        topic, steps = _series(name, bag_messages)
        _assert_number(topic, name, bag_messages[topic], steps)
        return topic

    plotted = set()
    curves = [c.get('name') for c in root.iter('curve')]
    assert curves
    for name in curves:
        if name in custom:
            snippet = custom[name]
            assert snippet.findtext('function', '').strip()
            sources = [snippet.findtext('linked_source', '').strip()]
            sources += [v.text.strip() for v in snippet.findall('./additional_sources/*')]
            for source in sources:
                plotted.add(check(source))
            continue
        plotted.add(check(name))
    assert plotted == PANEL_TOPICS
