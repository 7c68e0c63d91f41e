"""Our bags' ``metadata.yaml`` is the one ROS 2 Jazzy's rosbag2 writes, so ``ros2 bag`` opens them.

The schema below is rosbag2's (branch ``jazzy``), read from its sources:

* ``rosbag2_storage/include/rosbag2_storage/bag_metadata.hpp``: ``int version = 9``;
* ``rosbag2_storage/include/rosbag2_storage/yaml.hpp``: the keys ``convert<BagMetadata>::encode``,
  ``convert<TopicInformation>``, ``convert<TopicMetadata>`` (version 9: ``offered_qos_profiles``
  a YAML list, not a string; ``type_description_hash``) and ``convert<FileInformation>`` write;
* ``rosbag2_storage/src/rosbag2_storage/qos.cpp``: a QoS profile's keys, the policies by name
  from version 9 (rmw's ``rmw_qos_*_policy_to_str``: ``keep_last``, ``reliable``, ...), the
  durations as ``{sec, nsec}`` (rmw's infinite: 9223372036 s 854775807 ns);
* ``rosbag2_cpp/src/rosbag2_cpp/writers/sequential_writer.cpp``: ``ros_distro`` is
  ``$ROS_DISTRO`` (``jazzy``), one ``files`` entry per storage file with its count and span;
* ``rosbag2_transport/src/rosbag2_transport/recorder.cpp``: ``type_description_hash`` is the
  publishers' type hash (``RIHS01_...``), here checked against rclpy's own.

Checked for a ``simulate`` bag (MCAP and sqlite3) and a bag the recorder wrote from the node
graph (lockstep); rosbags and the mcap library (with mcap-ros2-support) read them.
"""

from __future__ import annotations

import dataclasses
import sqlite3
from pathlib import Path
from typing import Any

import pytest
import yaml
from pneumatic_rig.analysis.bag import write_bag
from pneumatic_rig.configuration.scenario import load_scenario
from pneumatic_rig.runtime.simulation import simulate_scenario
from pneumatic_rig.testing.domains import next_domain_id
from rosbags.rosbag2 import Reader

SCENARIO = 'laship_step_10mm'
DURATION_S = 1.0

#: convert<BagMetadata>::encode, every key it writes.
BAG_KEYS = {
    'version',
    'storage_identifier',
    'duration',
    'starting_time',
    'message_count',
    'topics_with_message_count',
    'compression_format',
    'compression_mode',
    'relative_file_paths',
    'files',
    'custom_data',
    'ros_distro',
}
TOPIC_INFORMATION_KEYS = {'topic_metadata', 'message_count'}
TOPIC_METADATA_KEYS = {
    'name',
    'type',
    'serialization_format',
    'offered_qos_profiles',
    'type_description_hash',
}
FILE_KEYS = {'path', 'starting_time', 'duration', 'message_count'}
#: convert<rclcpp::QoS>::encode
QOS_KEYS = {
    'history',
    'depth',
    'reliability',
    'durability',
    'deadline',
    'lifespan',
    'liveliness',
    'liveliness_lease_duration',
    'avoid_ros_namespace_conventions',
}
#: rmw's qos_string_conversions.c (and "unknown", qos.cpp's for the unknown policy)
POLICY_NAMES = {
    'history': {'system_default', 'keep_last', 'keep_all', 'unknown'},
    'reliability': {'system_default', 'reliable', 'best_effort', 'best_available', 'unknown'},
    'durability': {'system_default', 'transient_local', 'volatile', 'best_available', 'unknown'},
    'liveliness': {'system_default', 'automatic', 'manual_by_topic', 'best_available', 'unknown'},
}
#: RMW_DURATION_INFINITE (rmw/time.h)
INFINITE = {'sec': 9223372036, 'nsec': 854775807}
#: what the rig's publishers offer (nodes/qos.py: reliable, volatile, keep-last 10)
RIG_QOS = {
    'history': 'keep_last',
    'depth': 10,
    'reliability': 'reliable',
    'durability': 'volatile',
    'deadline': INFINITE,
    'lifespan': INFINITE,
    'liveliness': 'automatic',
    'liveliness_lease_duration': INFINITE,
    'avoid_ros_namespace_conventions': False,
}


def _scenario():  # noqa: ANN202
    return dataclasses.replace(load_scenario(SCENARIO), duration_s=DURATION_S)


@pytest.fixture(scope='module')
def bags(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """``simulate`` bags (MCAP, sqlite3) and a recorded one (lockstep graph), 1 s each."""
    from pneumatic_rig.runtime.graph_runner import run_scenario_graph

    root = tmp_path_factory.mktemp('bags')
    run = simulate_scenario(_scenario())
    write_bag(root / 'simulate', run)
    write_bag(root / 'simulate_sqlite3', run, storage='sqlite3')
    recorded = run_scenario_graph(
        _scenario(),
        root / 'lockstep',
        realtime=False,
        in_process=True,
        progress=False,
        domain_id=next_domain_id(),
    )
    return {'simulate': root / 'simulate', 'simulate_sqlite3': root / 'simulate_sqlite3',
            'recorded': Path(recorded)}  # fmt: skip


def _info(bag: Path) -> dict[str, Any]:
    data = yaml.safe_load((bag / 'metadata.yaml').read_text('utf8'))
    assert set(data) == {'rosbag2_bagfile_information'}
    return data['rosbag2_bagfile_information']


def _topics(info: dict[str, Any]) -> dict[str, dict[str, Any]]:
    return {t['topic_metadata']['name']: t for t in info['topics_with_message_count']}


@pytest.mark.parametrize('which', ['simulate', 'simulate_sqlite3', 'recorded'])
def test_metadata_has_rosbag2_jazzy_schema(bags: dict[str, Path], which: str) -> None:
    bag = bags[which]
    info = _info(bag)
    assert set(info) == BAG_KEYS
    assert info['version'] == 9
    assert info['ros_distro'] == 'jazzy'
    assert info['storage_identifier'] == ('sqlite3' if which.endswith('sqlite3') else 'mcap')
    assert info['compression_format'] == '' and info['compression_mode'] == ''
    assert isinstance(info['custom_data'], dict)
    assert info['custom_data']['pneumatic_rig.scenario'] == SCENARIO
    assert set(info['duration']) == {'nanoseconds'}
    assert set(info['starting_time']) == {'nanoseconds_since_epoch'}

    # one storage file, listed twice as rosbag2 lists it, with its own count and span
    (name,) = info['relative_file_paths']
    assert (bag / name).is_file()
    (file_info,) = info['files']
    assert set(file_info) == FILE_KEYS
    assert file_info['path'] == name
    assert file_info['message_count'] == info['message_count']
    assert file_info['duration'] == info['duration']
    assert file_info['starting_time'] == info['starting_time']

    topics = info['topics_with_message_count']
    assert sum(t['message_count'] for t in topics) == info['message_count']
    for topic in topics:
        assert set(topic) == TOPIC_INFORMATION_KEYS
        meta = topic['topic_metadata']
        assert set(meta) == TOPIC_METADATA_KEYS, meta['name']
        assert meta['serialization_format'] == 'cdr'
        assert meta['type_description_hash'].startswith('RIHS01_')
        assert len(meta['type_description_hash']) == len('RIHS01_') + 64
        profiles = meta['offered_qos_profiles']
        assert isinstance(profiles, list) and profiles, meta['name']  # version 9: a YAML list
        for qos in profiles:
            assert set(qos) == QOS_KEYS, meta['name']
            for policy, names in POLICY_NAMES.items():
                assert qos[policy] in names, (meta['name'], policy, qos[policy])
            for duration in ('deadline', 'lifespan', 'liveliness_lease_duration'):
                assert set(qos[duration]) == {'sec', 'nsec'}
            assert isinstance(qos['depth'], int)
            assert isinstance(qos['avoid_ros_namespace_conventions'], bool)
    rig = {n: t for n, t in _topics(info).items() if n not in ('/clock', '/fault_events')}
    for name, topic in rig.items():
        assert topic['topic_metadata']['offered_qos_profiles'] == [RIG_QOS], name


@pytest.mark.parametrize('which', ['simulate', 'simulate_sqlite3'])
def test_the_storage_keeps_the_same_metadata(bags: dict[str, Path], which: str) -> None:
    """rosbag2 reads the storage's copy when metadata.yaml is missing (``ros2 bag reindex``)."""
    bag = bags[which]
    info = _info(bag)
    if which == 'simulate':
        from mcap.reader import make_reader

        with open(bag / info['relative_file_paths'][0], 'rb') as stream:
            records = [m for m in make_reader(stream).iter_metadata() if m.name == 'rosbag2']
        (record,) = records
        stored = yaml.safe_load(record.metadata['serialized_metadata'])
    else:
        with sqlite3.connect(bag / info['relative_file_paths'][0]) as db:
            ((version, text),) = db.execute('SELECT metadata_version, metadata FROM metadata')
        assert version == 9
        stored = yaml.safe_load(text)
    assert stored == info


def test_type_hashes_are_rclpy_s(bags: dict[str, Path], ros: Any) -> None:
    """Every topic's ``type_description_hash`` is the one rclpy's publishers announce
    (what ``ros2 bag record`` stores), an independent reference: rosidl's generated type
    support, not rosbags' computation."""
    from pneumatic_rig.runtime.recorder import message_class

    harness = ros()
    node = harness.probe
    types = {
        t['topic_metadata']['type']
        for which in ('simulate', 'recorded')
        for t in _info(bags[which])['topics_with_message_count']
    }
    assert {'std_msgs/msg/Float64', 'sensor_msgs/msg/JointState'} <= types
    expected = {}
    for k, msgtype in enumerate(sorted(types)):
        topic = f'/type_hash_probe_{k}'
        node.create_publisher(message_class(msgtype), topic, 1)
        (endpoint,) = node.get_publishers_info_by_topic(topic)
        assert endpoint.topic_type == msgtype
        expected[msgtype] = str(endpoint.topic_type_hash)
    for which in ('simulate', 'simulate_sqlite3', 'recorded'):
        for name, topic in _topics(_info(bags[which])).items():
            meta = topic['topic_metadata']
            assert meta['type_description_hash'] == expected[meta['type']], (which, name)


@pytest.mark.parametrize('which', ['simulate', 'simulate_sqlite3', 'recorded'])
def test_rosbags_reads_what_the_metadata_says(bags: dict[str, Path], which: str) -> None:
    info = _info(bags[which])
    counts = {name: t['message_count'] for name, t in _topics(info).items()}
    seen: dict[str, int] = dict.fromkeys(counts, 0)
    first, last = None, None
    with Reader(bags[which]) as reader:
        assert reader.ros_distro == 'jazzy'
        types = {c.topic: c.msgtype for c in reader.connections}
        hashes = {c.topic: c.digest for c in reader.connections}
        for connection, t_ns, data in reader.messages():
            seen[connection.topic] += 1
            first = t_ns if first is None else min(first, t_ns)
            last = t_ns if last is None else max(last, t_ns)
            assert data[:2] in (b'\x00\x01', b'\x00\x00')
    assert seen == counts
    assert types == {n: t['topic_metadata']['type'] for n, t in _topics(info).items()}
    assert hashes == {
        n: t['topic_metadata']['type_description_hash'] for n, t in _topics(info).items()
    }
    assert info['starting_time']['nanoseconds_since_epoch'] == first
    assert info['duration']['nanoseconds'] == last - first


@pytest.mark.parametrize('which', ['simulate', 'recorded'])
def test_mcap_reads_and_decodes_every_message(bags: dict[str, Path], which: str) -> None:
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    info = _info(bags[which])
    counts = {name: t['message_count'] for name, t in _topics(info).items()}
    seen: dict[str, int] = dict.fromkeys(counts, 0)
    with open(bags[which] / info['relative_file_paths'][0], 'rb') as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        assert summary.statistics.message_count == info['message_count']
        for schema in summary.schemas.values():
            assert schema.encoding == 'ros2msg'
        for channel in summary.channels.values():
            assert channel.message_encoding == 'cdr'
            stored = yaml.safe_load(channel.metadata['offered_qos_profiles'])
            meta = _topics(info)[channel.topic]['topic_metadata']
            assert stored == meta['offered_qos_profiles'], channel.topic
        for _, channel, _, decoded in reader.iter_decoded_messages():
            seen[channel.topic] += 1
            assert decoded is not None
    assert seen == counts
