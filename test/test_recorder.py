"""`pneumatic-rig record`: nothing lost at 1 kHz on every rig topic, clean close on SIGINT/SIGTERM,
a SIGKILLed recording readable up to its last flush and recoverable; definitions other tools
decode.

Nothing here depends on how fast the machine is: the publisher here and the recorder keep every
message of a test in their queues (a stall loses nothing), the recorder is stopped once every
reliable message is acknowledged, and a recording is killed once a flush has put every topic
on disk. What the recorder keeps up with at the rig's queue depths, the share of best-effort
messages it gets and what a kill loses against the flush interval are figures of
bench/bench_realtime_latency.py (``record``).
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from pneumatic_rig.analysis import topics as tp
from pneumatic_rig.analysis.bag_recovery import (
    RecoveryError,
    describe_unfinished,
    is_unfinished,
    recover_bag,
    scan_mcap,
)
from pneumatic_rig.cli.record import record_command
from rosbags.rosbag2 import Reader

RIG_TOPICS = [t for t in tp.TOPICS if t.name != tp.CLOCK_TOPIC]
WAIT_S = 60.0  # discovery, acknowledgements, exits: generous for a loaded 2-core machine

#: wall-clock runs of several processes: `make test` runs them alone, after the parallel part
pytestmark = pytest.mark.realtime


def _record(bag: Path, domain: int, *args: str) -> subprocess.Popen[bytes]:
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain))
    return subprocess.Popen(
        record_command(bag, domain, *args),
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        env=env,
        stdin=subprocess.DEVNULL,
    )


class _Publisher:
    """Every rig topic (and extra best-effort ones) published from here; message k carries k.

    ``depth``: the reliable publishers' history (keep-last): with one at least as deep as what
    a test publishes, no message is dropped before the recorder acknowledged it.
    """

    def __init__(
        self,
        domain: int,
        namespace: str,
        *,
        best_effort: tuple[str, ...] = (),
        depth: int = 10,
    ) -> None:
        import rclpy
        from pneumatic_rig.nodes.qos import rig_qos
        from pneumatic_rig.runtime.recorder import message_class
        from rclpy.context import Context
        from rclpy.node import Node
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from rclpy.signals import SignalHandlerOptions

        self.context = Context()
        rclpy.init(
            context=self.context, domain_id=domain, signal_handler_options=SignalHandlerOptions.NO
        )
        self.node = Node('load', context=self.context, namespace=namespace)
        self.pubs = []
        for topic in RIG_TOPICS:
            cls = message_class(topic.msgtype)
            self.pubs.append(
                (
                    self.node.create_publisher(cls, topic.name, rig_qos(depth)),
                    cls(),
                    topic.msgtype,
                )
            )
        for name in best_effort:
            cls = message_class(tp.FLOAT64)
            qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT)
            self.pubs.append((self.node.create_publisher(cls, name, qos), cls(), tp.FLOAT64))

    def wait_matched(self, timeout_s: float = WAIT_S) -> None:
        deadline = time.monotonic() + timeout_s
        while not all(pub.get_subscription_count() >= 1 for pub, _, _ in self.pubs):
            assert time.monotonic() < deadline, 'the recorder did not subscribe to every topic'
            time.sleep(0.02)

    def wait_acked(self, timeout_s: float = WAIT_S) -> None:
        """Until the recorder acknowledged every reliable message (best effort: at once)."""
        from rclpy.duration import Duration

        deadline = time.monotonic() + timeout_s
        for pub, _, _ in self.pubs:
            left = max(0.0, deadline - time.monotonic())
            assert pub.wait_for_all_acked(Duration(seconds=left)), (
                f'{pub.topic_name}: not acknowledged within {timeout_s} s'
            )

    def publish(self, n: int, rate_hz: float = 1000.0) -> int:
        start = time.perf_counter()
        for k in range(n):
            while time.perf_counter() < start + k / rate_hz:
                pass
            for pub, msg, msgtype in self.pubs:
                if msgtype == tp.JOINT_STATE:
                    msg.position = [float(k)]
                elif msgtype == tp.FLUID_PRESSURE:
                    msg.fluid_pressure = float(k)
                elif msgtype == tp.BOOL:
                    msg.data = bool(k % 2)
                else:
                    msg.data = float(k)
                pub.publish(msg)
        return n

    def close(self) -> None:
        import rclpy

        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


def _on_disk(path: Path) -> dict[str, int]:
    """Messages per topic in the MCAP file ``path`` so far (being written: to its last flush)."""
    try:
        return scan_mcap(path).counts()
    except (OSError, RecoveryError):  # not there yet, or not even the magic written
        return {}


def _value(msg: object) -> float:
    if hasattr(msg, 'fluid_pressure'):
        return msg.fluid_pressure
    if hasattr(msg, 'position'):
        return msg.position[0]
    return float(msg.data)


@pytest.mark.parametrize(
    ('sig', 'storage'), [(signal.SIGINT, 'mcap'), (signal.SIGTERM, 'sqlite3')]
)
def test_every_message_at_1khz_on_every_rig_topic_is_in_the_bag(
    tmp_path: Path, ros_domain_id: int, sig: signal.Signals, storage: str
) -> None:
    n = 1500
    bag = tmp_path / 'bag'
    recorder = _record(
        bag,
        ros_domain_id,
        '--namespace',
        '/rig',
        '--storage',
        storage,
        '--topics',
        *[t.name for t in RIG_TOPICS],
        '/extra/best_effort',
        '--depth',
        str(n),  # a recorder stall of the whole run loses nothing
    )
    publisher = _Publisher(ros_domain_id, '/rig', best_effort=('/extra/best_effort',), depth=n)
    try:
        publisher.wait_matched()  # topics created after the recorder started: found by discovery
        publisher.publish(n)
        publisher.wait_acked()  # every reliable message is in the recorder's queues
        recorder.send_signal(sig)
        out, _ = recorder.communicate(timeout=WAIT_S)
    finally:
        publisher.close()
        if recorder.poll() is None:
            recorder.kill()
            recorder.communicate()
    assert recorder.returncode == 0, out.decode()
    assert f'signal {sig.name}' in out.decode()
    assert not is_unfinished(bag)
    with Reader(bag) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
        qos = {c.topic: c.ext.offered_qos_profiles[0].reliability.name for c in reader.connections}
        values: dict[str, list[float]] = {}
        from rosbags.typesys import Stores, get_typestore

        store = get_typestore(Stores.ROS2_JAZZY)
        for connection, _, data in reader.messages():
            values.setdefault(connection.topic, []).append(
                _value(store.deserialize_cdr(data, connection.msgtype))
            )
    assert {f'/rig/{t.name}': n for t in RIG_TOPICS}.items() <= counts.items()
    for topic, seq in values.items():
        if topic.endswith('/gate'):
            assert seq == [float(k % 2) for k in range(len(seq))]
        elif topic.startswith('/rig/'):
            assert seq == [float(k) for k in range(n)], topic  # in order, no gap, no duplicate
    # the best-effort publisher is recorded best effort (a reliable subscription would not match
    # it); best effort may drop some on a busy machine: the share is bench_realtime_latency's
    assert qos['/extra/best_effort'] == 'BEST_EFFORT' and qos['/rig/setpoint'] == 'RELIABLE'
    assert 0 < counts['/extra/best_effort'] <= n
    if (
        storage == 'mcap'
    ):  # the mcap library with mcap-ros2-support decodes it from the stored definitions
        from mcap.reader import make_reader
        from mcap_ros2.decoder import DecoderFactory

        with (bag / 'bag.mcap').open('rb') as stream:
            reader = make_reader(stream, decoder_factories=[DecoderFactory()])
            decoded = [
                (channel.topic, _value(msg))
                for _, channel, _, msg in reader.iter_decoded_messages()
            ]
        assert sum(1 for topic, _ in decoded if topic == '/rig/encoder/position') == n
    from pneumatic_rig.analysis.bag import read_bag

    run = read_bag(bag, namespace='/rig')
    assert len(run.setpoint) == n and len(run.pressure_a) == n


def test_a_killed_recording_is_readable_up_to_its_last_flush_and_recovers(
    tmp_path: Path, ros_domain_id: int
) -> None:
    bag = tmp_path / 'killed'
    recorder = _record(bag, ros_domain_id, '--flush-interval', '0.25', '--quiet')
    publisher = _Publisher(ros_domain_id, '')
    expected = {tp.resolve(t.name, '') for t in RIG_TOPICS}
    try:
        publisher.wait_matched()
        # 1 kHz until a flush has put every topic on disk (however long that takes here)
        published = 0
        deadline = time.monotonic() + WAIT_S
        while not all(_on_disk(bag / 'killed.mcap').get(t, 0) for t in expected):
            assert time.monotonic() < deadline, f'nothing flushed within {WAIT_S} s'
            published += publisher.publish(100)
        published += publisher.publish(100)
        recorder.send_signal(signal.SIGKILL)  # while the messages still flow
        recorder.communicate(timeout=WAIT_S)
    finally:
        publisher.close()
        if recorder.poll() is None:
            recorder.kill()
            recorder.communicate()
    assert is_unfinished(bag) and not (bag / 'metadata.yaml').exists()

    # the mcap library streams it up to the cut
    from mcap.exceptions import EndOfFile
    from mcap.reader import NonSeekingReader

    streamed: dict[str, int] = {}
    with (bag / 'killed.mcap').open('rb') as stream:
        try:
            for _, channel, _ in NonSeekingReader(stream).iter_messages(log_time_order=False):
                streamed[channel.topic] = streamed.get(channel.topic, 0) + 1
        except EndOfFile:
            pass
    # every topic up to a flush; what came after the last one is lost (how much:
    # bench_realtime_latency's figure, against the flush interval)
    assert expected <= set(streamed), streamed
    assert all(0 < count <= published for count in streamed.values()), (streamed, published)
    assert scan_mcap(bag / 'killed.mcap').counts() == streamed

    # the command says what is readable and how to recover; --recover makes a complete bag
    refused = subprocess.run(
        [sys.executable, '-m', 'pneumatic_rig.cli.main', 'record', str(bag)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert refused.returncode == 2 and f'pneumatic-rig record --recover {bag}' in refused.stderr
    # rosbag2's reindexer finds only <anything>_<number>.<extension>: the rename it needs
    assert f'rename killed.mcap to killed_0.mcap, then ros2 bag reindex {bag}' in refused.stderr
    recovered = subprocess.run(
        [sys.executable, '-m', 'pneumatic_rig.cli.main', 'record', '--recover', str(bag)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert recovered.returncode == 0, recovered.stderr
    assert f'recovered {sum(streamed.values())} messages' in recovered.stdout
    with Reader(bag) as reader:
        assert {c.topic: c.msgcount for c in reader.connections if c.msgcount} == streamed


def _cut(source: Path, target_dir: Path, fraction: float) -> Path:
    target_dir.mkdir()
    data = source.read_bytes()
    target = target_dir / f'{target_dir.name}.mcap'
    target.write_bytes(data[: int(len(data) * fraction)])
    return target


@pytest.mark.parametrize('fraction', [0.3, 0.77])
def test_a_cut_mcap_keeps_every_complete_message_and_recovers(
    tmp_path: Path, fraction: float
) -> None:
    """Without DDS: a written bag cut mid-chunk (as a kill leaves it) -> scan, recover, read."""
    from pneumatic_rig.analysis.bag import write_bag
    from pneumatic_rig.configuration.scenario import load_scenario
    from pneumatic_rig.runtime.simulation import simulate_scenario

    scenario = load_scenario('laship_step_2mm')
    scenario.duration_s = 3.0
    write_bag(tmp_path / 'full', simulate_scenario(scenario))
    full = scan_mcap(tmp_path / 'full' / 'full.mcap')
    assert full.complete and full.lost_bytes == 0
    cut = scan_mcap(_cut(tmp_path / 'full' / 'full.mcap', tmp_path / 'cut', fraction))
    assert not cut.complete and 0 < len(cut.messages) < len(full.messages)
    assert cut.messages == full.messages[: len(cut.messages)]  # a prefix, byte for byte
    assert (
        cut.partial_chunk_messages > 0
    )  # rosbags' chunks are uncompressed: the cut one is read too
    # the metrics, plots and replay read it as an unfinished recording, saying how to recover
    from pneumatic_rig.analysis.bag import BagError, read_bag

    with pytest.raises(BagError, match=r'unfinished recording.*pneumatic-rig record --recover'):
        read_bag(tmp_path / 'cut')
    report = recover_bag(tmp_path / 'cut')
    assert report.message_count == len(cut.messages)
    with Reader(tmp_path / 'cut') as reader, Reader(tmp_path / 'full') as original:
        assert reader.message_count == len(cut.messages)
        assert {c.topic for c in reader.connections} == {c.topic for c in original.connections}


def test_a_sqlite3_bag_without_metadata_gets_it_back(tmp_path: Path) -> None:
    from pneumatic_rig.analysis.bag import read_bag, write_bag
    from pneumatic_rig.configuration.scenario import load_scenario
    from pneumatic_rig.runtime.simulation import simulate_scenario

    scenario = load_scenario('laship_step_2mm')
    scenario.duration_s = 1.0
    run = simulate_scenario(scenario)
    write_bag(tmp_path / 'db', run, storage='sqlite3')
    shutil.copy(tmp_path / 'db' / 'metadata.yaml', tmp_path / 'original.yaml')
    (tmp_path / 'db' / 'metadata.yaml').unlink()
    assert is_unfinished(tmp_path / 'db')
    # a storage file already named rosbag2's way (ros2 bag record's <name>_0): no rename asked
    (tmp_path / 'db' / 'db.db3').rename(tmp_path / 'db' / 'db_0.db3')
    hint = describe_unfinished(tmp_path / 'db')
    assert f'ROS 2: ros2 bag reindex {tmp_path / "db"})' in hint and 'rename' not in hint
    (tmp_path / 'db' / 'db_0.db3').rename(tmp_path / 'db' / 'db.db3')
    report = recover_bag(tmp_path / 'db')
    assert report.storage == 'sqlite3' and report.message_count > 0
    back = read_bag(tmp_path / 'db')
    assert len(back.encoder_position) == len(run.encoder_position)


@pytest.mark.parametrize(
    'msgtype',
    [
        'sensor_msgs/msg/JointState',
        'rcl_interfaces/msg/ParameterDescriptor',
        'rosgraph_msgs/msg/Clock',
        'std_msgs/msg/Float64MultiArray',
    ],
)
def test_definitions_built_from_rclpy_classes_hash_like_the_jazzy_ones(msgtype: str) -> None:
    """For types rosbags does not know, the recorder builds the definition from the rclpy class."""
    from pneumatic_rig.runtime.recorder import _register
    from rosbags.typesys import Stores, get_typestore

    empty = get_typestore(Stores.EMPTY)
    _register(empty, msgtype)
    assert empty.hash_rihs01(msgtype) == get_typestore(Stores.ROS2_JAZZY).hash_rihs01(msgtype)
