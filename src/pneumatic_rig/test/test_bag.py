"""Bags: write → read round trips, independent readers (mcap, sqlite3), foreign bags, errors."""

from __future__ import annotations

import sqlite3
from pathlib import Path

import numpy as np
import pytest
import yaml
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from pneumatic_rig.analysis import topics as tp
from pneumatic_rig.analysis.bag import BagError, detect_namespace, read_bag, write_bag
from pneumatic_rig.analysis.run_data import RunData, TimeSeries
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
STORAGES = ('mcap', 'sqlite3')


def make_run(
    n: int = 300, *, dt_s: float = 1e-3, t0_s: float = 0.0, mode: str = 'position'
) -> RunData:
    """All signals at ``dt_s``; controller topics at half the sensor rate, offset by dt/2."""
    rng = np.random.default_rng(42)
    t = t0_s + np.arange(n) * dt_s
    tc = t0_s + np.arange(n // 2) * 2 * dt_s + dt_s / 2

    def s(times: np.ndarray, y: np.ndarray) -> TimeSeries:
        return TimeSeries(times, y)

    return RunData(
        setpoint=s(tc, np.where(tc >= t[n // 3], 0.1, 0.0)),
        control_effort=s(tc, rng.uniform(-1, 1, tc.size)),
        duty_a=s(tc, rng.uniform(0, 1, tc.size)),
        duty_b=s(tc, rng.uniform(0, 1, tc.size)),
        gate_a=s(t, rng.uniform(size=n) > 0.5),
        gate_b=s(t, rng.uniform(size=n) > 0.7),
        encoder_position=s(t, rng.normal(0.05, 0.01, n)),
        pressure_a=s(t, rng.uniform(1e5, 6e5, n)),
        pressure_b=s(t, rng.uniform(1e5, 6e5, n)),
        supply_pressure=s(t, np.full(n, 7.0e5)),
        piston_position=s(t, rng.normal(0.05, 0.01, n)),
        piston_velocity=s(t, rng.normal(0.0, 0.1, n)),
        piston_effort=s(t, rng.normal(0.0, 100.0, n)),
        mode=mode,
        scenario='test_run',
        air_consumption_kg=1.25e-3,
    )


def metadata(bag: Path) -> dict:
    return yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']


def expected_counts(run: RunData, namespace: str = '') -> dict[str, int]:
    counts = {
        tp.resolve('setpoint', namespace): len(run.setpoint),
        tp.resolve('control_effort', namespace): len(run.control_effort),
        tp.resolve('valve_a/duty_cycle', namespace): len(run.duty_a),
        tp.resolve('valve_b/duty_cycle', namespace): len(run.duty_b),
        tp.resolve('valve_a/gate', namespace): len(run.gate_a),
        tp.resolve('valve_b/gate', namespace): len(run.gate_b),
        tp.resolve('encoder/position', namespace): len(run.encoder_position),
        tp.resolve('chamber_a/pressure', namespace): len(run.pressure_a),
        tp.resolve('chamber_b/pressure', namespace): len(run.pressure_b),
        tp.resolve('supply/pressure', namespace): len(run.supply_pressure),
        tp.resolve('piston/state', namespace): len(run.piston_position),
    }
    sensor_t = np.concatenate(
        [
            run.encoder_position.t,
            run.pressure_a.t,
            run.pressure_b.t,
            run.supply_pressure.t,
            run.piston_position.t,
        ]
    )
    counts['/clock'] = np.unique(np.rint(sensor_t * 1e9).astype(np.int64)).size
    return counts


# ---------------------------------------------------------------- topics helper


@pytest.mark.parametrize(
    ('name', 'namespace', 'expected'),
    [
        ('setpoint', '/rig1', '/rig1/setpoint'),
        ('setpoint', '', '/setpoint'),
        ('setpoint', None, '/setpoint'),
        ('encoder/position', 'rig1/', '/rig1/encoder/position'),
        ('valve_a/gate', '/lab/rig2', '/lab/rig2/valve_a/gate'),
        ('/clock', '/rig1', '/clock'),
    ],
)
def test_resolve(name: str, namespace: str | None, expected: str) -> None:
    assert tp.resolve(name, namespace) == expected


def test_topic_table_matches_design() -> None:
    assert set(tp.RIG_TOPICS) == {
        'setpoint',
        'valve_a/duty_cycle',
        'valve_b/duty_cycle',
        'valve_a/gate',
        'valve_b/gate',
        'encoder/position',
        'chamber_a/pressure',
        'chamber_b/pressure',
        'supply/pressure',
        'piston/state',
        'control_effort',
    }
    assert tp.TOPIC_TYPES['/clock'] == 'rosgraph_msgs/msg/Clock'
    assert tp.TOPIC_TYPES['encoder/position'] == 'sensor_msgs/msg/JointState'
    assert tp.TOPIC_TYPES['chamber_b/pressure'] == 'sensor_msgs/msg/FluidPressure'
    assert tp.TOPIC_TYPES['valve_b/gate'] == 'std_msgs/msg/Bool'
    assert tp.TOPIC_TYPES['control_effort'] == 'std_msgs/msg/Float64'
    for msgtype in tp.TOPIC_TYPES.values():
        assert msgtype in TYPESTORE.types


# ---------------------------------------------------------------- round trips


@pytest.mark.parametrize('storage', STORAGES)
@pytest.mark.parametrize('namespace', ['', '/rig1'])
@pytest.mark.parametrize('mode', ['position', 'force', 'open_loop'])
def test_round_trip(tmp_path: Path, storage: str, namespace: str, mode: str) -> None:
    run = make_run(mode=mode)
    bag = tmp_path / 'bag'
    write_bag(bag, run, namespace=namespace, storage=storage)
    back = read_bag(bag)
    assert back.equals(run, atol_t_s=1e-12)
    assert back.gate_a.y.dtype == np.bool_
    assert (back.mode, back.scenario, back.air_consumption_kg) == (mode, 'test_run', 1.25e-3)
    assert read_bag(bag, namespace=namespace).equals(run, atol_t_s=1e-12)


def test_round_trip_epoch_times(tmp_path: Path) -> None:
    """A real rig's times (epoch seconds) survive within float64 resolution (ulp 0.24 us)."""
    run = make_run(t0_s=1_765_000_000.0)
    write_bag(tmp_path / 'bag', run)
    back = read_bag(tmp_path / 'bag')
    assert back.equals(run, atol_t_s=1e-6)
    np.testing.assert_allclose(np.diff(back.encoder_position.t), 1e-3, rtol=0, atol=1e-6)


@pytest.mark.parametrize('storage', STORAGES)
def test_topics_types_and_counts_are_exact(tmp_path: Path, storage: str) -> None:
    run = make_run()
    write_bag(tmp_path / 'bag', run, namespace='/rig1', storage=storage)
    meta = metadata(tmp_path / 'bag')
    assert meta['version'] == 9
    assert meta['storage_identifier'] == storage
    topics = {
        t['topic_metadata']['name']: (t['topic_metadata']['type'], t['message_count'])
        for t in meta['topics_with_message_count']
    }
    expected_types = {
        tp.resolve(name, '/rig1'): msgtype for name, msgtype in tp.TOPIC_TYPES.items()
    }
    assert {k: v[0] for k, v in topics.items()} == expected_types
    counts = expected_counts(run, '/rig1')
    assert {k: v[1] for k, v in topics.items()} == counts
    assert meta['message_count'] == sum(counts.values())


def test_empty_signals_give_topics_without_messages(tmp_path: Path) -> None:
    """A run with only setpoint and encoder still has every rig topic; reading tolerates it."""
    full = make_run()
    run = RunData(setpoint=full.setpoint, encoder_position=full.encoder_position)
    write_bag(tmp_path / 'bag', run)
    topics = {
        t['topic_metadata']['name']: t['message_count']
        for t in metadata(tmp_path / 'bag')['topics_with_message_count']
    }
    assert len(topics) == len(tp.TOPICS)
    assert topics['/setpoint'] == len(full.setpoint)
    assert topics['/piston/state'] == 0
    assert topics['/clock'] == len(full.encoder_position)
    back = read_bag(tmp_path / 'bag')
    assert back.equals(
        RunData(setpoint=full.setpoint, encoder_position=full.encoder_position), atol_t_s=1e-12
    )
    assert len(back.pressure_a) == 0 and len(back.piston_effort) == 0
    assert back.air_consumption_kg is None


# ---------------------------------------------------------------- independent readers


def test_mcap_library_decodes_every_message(tmp_path: Path) -> None:
    run = make_run(n=120)
    write_bag(tmp_path / 'bag', run, namespace='/rig1')
    files = list((tmp_path / 'bag').glob('*.mcap'))
    assert len(files) == 1
    got: dict[str, list[tuple[int, object]]] = {}
    schemas = {}
    last_log_time = -1
    with files[0].open('rb') as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        assert summary is not None
        for schema, channel, message, decoded in reader.iter_decoded_messages(
            log_time_order=False
        ):
            assert message.log_time >= last_log_time, 'messages are written in log-time order'
            last_log_time = message.log_time
            assert channel.message_encoding == 'cdr'
            schemas[channel.topic] = schema
            got.setdefault(channel.topic, []).append((message.log_time, decoded))
    assert set(got) == set(expected_counts(run, '/rig1'))
    for topic, schema in schemas.items():
        assert schema.encoding == 'ros2msg'
        assert schema.name == tp.TOPIC_TYPES[topic.removeprefix('/rig1/')]
        assert schema.data, f'{topic}: message definition stored'
    for topic, count in expected_counts(run, '/rig1').items():
        assert len(got[topic]) == count, topic
        log_times = [lt for lt, _ in got[topic]]
        assert log_times == sorted(log_times), f'{topic} in time order'

    # Values, stamps, joint names, variance, frame ids.
    enc = got['/rig1/encoder/position']
    for (log_time, msg), t, y in zip(
        enc, run.encoder_position.t, run.encoder_position.y, strict=True
    ):
        assert log_time == round(t * 1e9)
        assert msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec == log_time
        assert msg.header.frame_id == ''
        assert list(msg.name) == ['piston']
        assert list(msg.position) == [y]
        assert list(msg.velocity) == [] and list(msg.effort) == []
    states = got['/rig1/piston/state']
    for (_, msg), i in zip(states, range(len(run.piston_position)), strict=True):
        assert list(msg.position) == [run.piston_position.y[i]]
        assert list(msg.velocity) == [run.piston_velocity.y[i]]
        assert list(msg.effort) == [run.piston_effort.y[i]]
    for (log_time, msg), y in zip(got['/rig1/chamber_b/pressure'], run.pressure_b.y, strict=True):
        assert msg.fluid_pressure == y
        assert msg.variance == 0.0
        assert msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec == log_time
    assert [m.data for _, m in got['/rig1/valve_b/gate']] == run.gate_b.y.tolist()
    assert [m.data for _, m in got['/rig1/setpoint']] == run.setpoint.y.tolist()
    assert [lt for lt, _ in got['/rig1/setpoint']] == np.rint(run.setpoint.t * 1e9).astype(
        int
    ).tolist()
    for log_time, msg in got['/clock']:
        assert msg.clock.sec * 10**9 + msg.clock.nanosec == log_time


def test_sqlite3_bag_opens_with_sqlite(tmp_path: Path) -> None:
    run = make_run(n=80)
    write_bag(tmp_path / 'bag', run, storage='sqlite3')
    files = list((tmp_path / 'bag').glob('*.db3'))
    assert len(files) == 1
    con = sqlite3.connect(files[0])
    try:
        topics = dict(con.execute('SELECT name, type FROM topics').fetchall())
        assert topics == {tp.resolve(k): v for k, v in tp.TOPIC_TYPES.items()}
        defs = dict(
            con.execute(
                'SELECT topic_type, encoded_message_definition FROM message_definitions'
            ).fetchall()
        )
        assert set(defs) == set(tp.TOPIC_TYPES.values())
        assert all(defs.values())
        rows = con.execute(
            'SELECT t.name, COUNT(*) FROM messages m JOIN topics t ON m.topic_id = t.id '
            'GROUP BY t.name'
        ).fetchall()
        assert dict(rows) == {k: v for k, v in expected_counts(run).items() if v}
        raw = con.execute(
            'SELECT m.timestamp, m.data FROM messages m JOIN topics t ON m.topic_id = t.id '
            "WHERE t.name = '/chamber_a/pressure' ORDER BY m.id"
        ).fetchall()
    finally:
        con.close()
    for (stamp, data), t, y in zip(raw, run.pressure_a.t, run.pressure_a.y, strict=True):
        msg = TYPESTORE.deserialize_cdr(data, 'sensor_msgs/msg/FluidPressure')
        assert stamp == round(t * 1e9)
        assert msg.fluid_pressure == y


def test_bytes_equal_typestore_serialize_cdr_of_fresh_messages(tmp_path: Path) -> None:
    """The fast path writes exactly what ``typestore.serialize_cdr`` gives for a new message."""
    run = make_run(n=40)
    write_bag(tmp_path / 'bag', run)
    types = TYPESTORE.types
    Time, Header = types['builtin_interfaces/msg/Time'], types['std_msgs/msg/Header']

    def header(ns: int) -> object:
        return Header(Time(ns // 10**9, ns % 10**9), '')

    with (next((tmp_path / 'bag').glob('*.mcap'))).open('rb') as f:
        reader = make_reader(f)
        seen = set()
        for schema, channel, message in reader.iter_messages():
            ns = message.log_time
            topic = channel.topic
            i = int(np.searchsorted(np.rint(_series_t(run, topic) * 1e9).astype(np.int64), ns))
            if topic == '/clock':
                msg = types[tp.CLOCK](Time(ns // 10**9, ns % 10**9))
            elif topic == '/encoder/position':
                msg = types[tp.JOINT_STATE](
                    header(ns),
                    ['piston'],
                    np.array([run.encoder_position.y[i]]),
                    np.empty(0),
                    np.empty(0),
                )
            elif topic == '/piston/state':
                msg = types[tp.JOINT_STATE](
                    header(ns),
                    ['piston'],
                    np.array([run.piston_position.y[i]]),
                    np.array([run.piston_velocity.y[i]]),
                    np.array([run.piston_effort.y[i]]),
                )
            elif schema.name == tp.FLUID_PRESSURE:
                msg = types[tp.FLUID_PRESSURE](header(ns), float(_series(run, topic).y[i]), 0.0)
            elif schema.name == tp.BOOL:
                msg = types[tp.BOOL](bool(_series(run, topic).y[i]))
            else:
                msg = types[tp.FLOAT64](float(_series(run, topic).y[i]))
            assert bytes(TYPESTORE.serialize_cdr(msg, schema.name)) == message.data, topic
            seen.add(topic)
    assert len(seen) == len(tp.TOPICS)


_TOPIC_SIGNAL = {
    '/setpoint': 'setpoint',
    '/control_effort': 'control_effort',
    '/valve_a/duty_cycle': 'duty_a',
    '/valve_b/duty_cycle': 'duty_b',
    '/valve_a/gate': 'gate_a',
    '/valve_b/gate': 'gate_b',
    '/encoder/position': 'encoder_position',
    '/chamber_a/pressure': 'pressure_a',
    '/chamber_b/pressure': 'pressure_b',
    '/supply/pressure': 'supply_pressure',
    '/piston/state': 'piston_position',
    '/clock': 'encoder_position',
}


def _series(run: RunData, topic: str) -> TimeSeries:
    return getattr(run, _TOPIC_SIGNAL[topic])


def _series_t(run: RunData, topic: str) -> np.ndarray:
    return _series(run, topic).t


# ---------------------------------------------------------------- foreign bags


def _foreign_bag(path: Path, *, storage: StoragePlugin = StoragePlugin.MCAP) -> dict[str, list]:
    """A bag as ``ros2 bag record`` of a real rig might give: two namespaces, other topics,
    log (receive) times later than the header stamps, several joints, no custom_data,
    no piston/state."""
    types = TYPESTORE.types
    Time, Header = types['builtin_interfaces/msg/Time'], types['std_msgs/msg/Header']
    base = 1_765_000_000 * 10**9
    truth: dict[str, list] = {'enc': [], 'pa': [], 'sp': [], 'gate': []}
    writer = Writer(path, version=8, storage_plugin=storage)
    writer.open()
    conn = {
        'enc': writer.add_connection(
            '/rig2/encoder/position', tp.JOINT_STATE, typestore=TYPESTORE
        ),
        'pa': writer.add_connection(
            '/rig2/chamber_a/pressure', tp.FLUID_PRESSURE, typestore=TYPESTORE
        ),
        'sp': writer.add_connection('/rig2/setpoint', tp.FLOAT64, typestore=TYPESTORE),
        'gate': writer.add_connection('/rig2/valve_a/gate', tp.BOOL, typestore=TYPESTORE),
        'other_sp': writer.add_connection('/rig3/setpoint', tp.FLOAT64, typestore=TYPESTORE),
        'unrelated': writer.add_connection(
            '/diagnostics_value', 'std_msgs/msg/Float32', typestore=TYPESTORE
        ),
    }
    for i in range(50):
        stamp = base + i * 2_000_000
        received = stamp + 350_000  # the recorder logs on receipt
        hdr = Header(Time(stamp // 10**9, stamp % 10**9), 'rig2')
        pos = 0.01 * i
        js = types[tp.JOINT_STATE](
            hdr, ['rod_lock', 'piston'], np.array([9.0, pos]), np.array([0.0, 0.1]), np.empty(0)
        )
        writer.write(conn['enc'], received, TYPESTORE.serialize_cdr(js, tp.JOINT_STATE))
        truth['enc'].append((stamp, pos))
        fp = types[tp.FLUID_PRESSURE](hdr, 2e5 + i, 0.5)
        writer.write(conn['pa'], received + 1000, TYPESTORE.serialize_cdr(fp, tp.FLUID_PRESSURE))
        truth['pa'].append((stamp, 2e5 + i))
        if i % 10 == 0:
            writer.write(
                conn['sp'],
                received,
                TYPESTORE.serialize_cdr(types[tp.FLOAT64](0.02 * i), tp.FLOAT64),
            )
            truth['sp'].append((received, 0.02 * i))
            writer.write(
                conn['other_sp'],
                received,
                TYPESTORE.serialize_cdr(types[tp.FLOAT64](-1.0), tp.FLOAT64),
            )
        writer.write(
            conn['gate'], received, TYPESTORE.serialize_cdr(types[tp.BOOL](i % 3 == 0), tp.BOOL)
        )
        truth['gate'].append((received, i % 3 == 0))
        writer.write(
            conn['unrelated'],
            received,
            TYPESTORE.serialize_cdr(types['std_msgs/msg/Float32'](1.0), 'std_msgs/msg/Float32'),
        )
    writer.close()
    return truth


@pytest.mark.parametrize('storage', [StoragePlugin.MCAP, StoragePlugin.SQLITE3])
def test_foreign_bag_autodetects_namespace_and_uses_stamps(
    tmp_path: Path, storage: StoragePlugin
) -> None:
    truth = _foreign_bag(tmp_path / 'rig_recording', storage=storage)
    run = read_bag(tmp_path / 'rig_recording')
    assert run.scenario == 'rig_recording'
    assert run.mode == 'position'
    assert run.air_consumption_kg is None
    stamps, pos = zip(*truth['enc'], strict=True)
    np.testing.assert_allclose(run.encoder_position.t, np.array(stamps) / 1e9, rtol=0, atol=1e-6)
    np.testing.assert_array_equal(run.encoder_position.y, pos)
    stamps, pa = zip(*truth['pa'], strict=True)
    np.testing.assert_allclose(run.pressure_a.t, np.array(stamps) / 1e9, rtol=0, atol=1e-6)
    np.testing.assert_array_equal(run.pressure_a.y, pa)
    log, sp = zip(*truth['sp'], strict=True)
    np.testing.assert_allclose(run.setpoint.t, np.array(log) / 1e9, rtol=0, atol=1e-6)
    np.testing.assert_array_equal(run.setpoint.y, sp)
    assert run.gate_a.y.tolist() == [g for _, g in truth['gate']]
    for empty in (
        'pressure_b',
        'supply_pressure',
        'control_effort',
        'duty_a',
        'gate_b',
        'piston_position',
        'piston_velocity',
        'piston_effort',
    ):
        assert len(getattr(run, empty)) == 0, empty


def test_foreign_bag_explicit_namespace(tmp_path: Path) -> None:
    _foreign_bag(tmp_path / 'bag')
    other = read_bag(tmp_path / 'bag', namespace='/rig3')
    assert other.setpoint.y.tolist() == [-1.0] * 5
    assert len(other.encoder_position) == 0
    assert len(read_bag(tmp_path / 'bag', namespace='/nowhere').setpoint) == 0


def test_bare_mcap_file(tmp_path: Path) -> None:
    run = make_run(n=50)
    write_bag(tmp_path / 'bag', run)
    back = read_bag(tmp_path / 'bag' / 'bag.mcap')
    assert back.equals(RunData(**run.series(), mode='position', scenario='bag'), atol_t_s=1e-12)


@pytest.mark.parametrize(
    ('names', 'expected'),
    [
        (['/setpoint', '/encoder/position', '/clock'], ''),
        (['/rig1/setpoint', '/rig1/encoder/position', '/clock'], '/rig1'),
        (
            [
                '/rig2/setpoint',
                '/rig1/setpoint',
                '/rig2/encoder/position',
                '/rig1/encoder/position',
            ],
            '/rig1',
        ),
        (['/rig2/setpoint', '/rig2/valve_a/gate', '/rig1/setpoint'], '/rig2'),
        (['/lab/rig/piston/state'], '/lab/rig'),
        (['/clock', '/rosout'], None),
    ],
)
def test_detect_namespace(names: list[str], expected: str | None) -> None:
    assert detect_namespace(names) == expected


# ---------------------------------------------------------------- errors


def test_read_missing_path_names_it(tmp_path: Path) -> None:
    missing = tmp_path / 'no_such_bag'
    with pytest.raises(BagError, match='no_such_bag'):
        read_bag(missing)


def test_read_directory_without_bag(tmp_path: Path) -> None:
    (tmp_path / 'empty').mkdir()
    with pytest.raises(BagError, match='empty.*cannot read bag'):
        read_bag(tmp_path / 'empty')


def test_a_recording_killed_before_its_first_flush_is_one_bag_error(tmp_path: Path) -> None:
    """An empty storage file and no metadata.yaml (a recorder killed at once): a BagError."""
    (tmp_path / 'run').mkdir()
    (tmp_path / 'run' / 'run.mcap').write_bytes(b'')
    with pytest.raises(BagError, match=r'run: cannot read bag: .*an unfinished recording'):
        read_bag(tmp_path / 'run')


def test_reading_an_output_folder_names_the_bag_inside(tmp_path: Path) -> None:
    """``simulate --out DIR`` writes the bag to ``DIR/run``: given ``DIR``, the error says so."""
    write_bag(tmp_path / 'out' / 'run', make_run())
    with pytest.raises(BagError, match=r'cannot read bag: .*\(the bag is the folder .*out/run\)'):
        read_bag(tmp_path / 'out')


@pytest.mark.parametrize('name', ['junk.mcap', 'junk.db3', 'junk.txt'])
def test_read_garbage_file(tmp_path: Path, name: str) -> None:
    path = tmp_path / name
    path.write_bytes(b'this is not a bag at all' * 10)
    with pytest.raises(BagError, match=name):
        read_bag(path)


def test_read_wrong_type_names_topic(tmp_path: Path) -> None:
    writer = Writer(tmp_path / 'bag', version=8, storage_plugin=StoragePlugin.MCAP)
    writer.open()
    conn = writer.add_connection('/setpoint', 'std_msgs/msg/Float32', typestore=TYPESTORE)
    writer.write(
        conn,
        1,
        TYPESTORE.serialize_cdr(
            TYPESTORE.types['std_msgs/msg/Float32'](1.0), 'std_msgs/msg/Float32'
        ),
    )
    writer.close()
    with pytest.raises(
        BagError, match='/setpoint: type std_msgs/msg/Float32, expected std_msgs/msg/Float64'
    ):
        read_bag(tmp_path / 'bag')


def test_write_refuses_existing_path(tmp_path: Path) -> None:
    (tmp_path / 'bag').mkdir()
    with pytest.raises(BagError, match='bag.*exists'):
        write_bag(tmp_path / 'bag', make_run(n=10))


def test_write_unknown_storage(tmp_path: Path) -> None:
    with pytest.raises(BagError, match="unknown storage 'rosbag1'"):
        write_bag(tmp_path / 'bag', make_run(n=10), storage='rosbag1')
    assert not (tmp_path / 'bag').exists()


def test_write_refuses_unsorted_times(tmp_path: Path) -> None:
    run = RunData(setpoint=TimeSeries([0.0, 2.0, 1.0], [0.0, 1.0, 2.0]))
    with pytest.raises(ValueError, match='setpoint: sample times are not in time order'):
        write_bag(tmp_path / 'bag', run)
    assert not (tmp_path / 'bag').exists()


def test_write_refuses_mismatched_piston_state(tmp_path: Path) -> None:
    run = RunData(
        piston_position=TimeSeries([0.0, 1.0], [0.0, 0.1]),
        piston_velocity=TimeSeries([0.0, 0.5], [0.0, 0.1]),
    )
    with pytest.raises(ValueError, match='piston_velocity: .*must equal piston_position.t'):
        write_bag(tmp_path / 'bag', run)


# ---------------------------------------------------------------- no middleware


def test_metrics_and_plot_of_a_bag_of_several_rigs_ask_which_one(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A bag of a fleet (two rigs, as over two hosts): ``metrics`` and ``plot`` refuse to pick
    one silently (they took the first); ``--namespace`` chooses."""
    import json

    from pneumatic_rig.cli.main import main

    types = TYPESTORE.types
    Time, Header = types['builtin_interfaces/msg/Time'], types['std_msgs/msg/Header']
    writer = Writer(tmp_path / 'fleet', version=8)
    writer.open()
    for k, ns in enumerate(('/rig1', '/rig2')):
        enc = writer.add_connection(f'{ns}/encoder/position', tp.JOINT_STATE, typestore=TYPESTORE)
        sp = writer.add_connection(f'{ns}/setpoint', tp.FLOAT64, typestore=TYPESTORE)
        for i in range(200):
            t = (i + 1) * 1_000_000
            js = types[tp.JOINT_STATE](
                Header(Time(0, t), ''), ['piston'], np.array([0.05 + 0.01 * k]), np.empty(0),
                np.empty(0),
            )  # fmt: skip
            writer.write(enc, t, TYPESTORE.serialize_cdr(js, tp.JOINT_STATE))
            if i % 50 == 0:
                setpoint = types[tp.FLOAT64](0.05 + 0.01 * k)
                writer.write(sp, t, TYPESTORE.serialize_cdr(setpoint, tp.FLOAT64))
    writer.close()
    bag = str(tmp_path / 'fleet')
    for verb in (['metrics', bag], ['plot', bag, '--out', str(tmp_path / 'png')]):
        assert main(verb) == 2
        err = capsys.readouterr().err.strip()
        assert err.endswith('holds 2 rigs (/rig1, /rig2): choose one with --namespace'), err
    assert main(['metrics', bag, '--namespace', '/rig2']) == 0
    assert json.loads(capsys.readouterr().out)['scenario'] == 'fleet'
    assert main(['metrics', bag, '--namespace', '/rig3']) == 2  # not all nulls from no rig
    assert capsys.readouterr().err.strip().endswith('no rig /rig3 (it holds /rig1, /rig2)')
