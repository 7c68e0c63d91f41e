"""Write and read rosbag2 bags of a rig run, without rclpy.

Message types and CDR come from the rosbags typestore of ROS 2 Jazzy
(``Stores.ROS2_JAZZY``); the bag is a rosbag2 directory as ROS 2 Jazzy's
rosbag2 writes it (metadata version 9, ``ros_distro: jazzy``, see
:class:`BagWriter`) with MCAP storage by default, sqlite3 on request.

Writing: one message object per topic is reused and patched field by field,
and every message is serialised by the typestore's generated CDR serialiser
(``typestore.get_msgdef(type).serialize_cdr_le``) straight into one
preallocated buffer per topic; the 4-byte encapsulation header is the one
``typestore.serialize_cdr`` produces. The bytes are identical to
``typestore.serialize_cdr`` of a fresh message per sample (a test checks it),
at about a third of its cost. Measured on the 2-CPU dev machine, 15 s run,
180k messages: serialising 0.27 s per 100k messages (baseline with
``serialize_cdr`` on fresh messages: 0.87 s); ``Writer.write`` itself costs
0.79 s per 100k even for a constant payload, so the whole ``write_bag`` takes
about 1.1 s per 100k messages with either storage.
"""

from __future__ import annotations

import struct
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import yaml
from rosbags.interfaces import (
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)
from rosbags.rosbag2 import Reader, ReaderError, StoragePlugin, Writer, WriterError
from rosbags.serde import SerdeError
from rosbags.typesys import Stores, get_typestore

from pneumatic_rig.analysis import topics as tp
from pneumatic_rig.analysis.bag_recovery import RecoveryError, describe_unfinished, is_unfinished
from pneumatic_rig.analysis.run_data import MODES, SIGNAL_TOPICS, RunData, TimeSeries

if TYPE_CHECKING:
    from numpy.typing import NDArray

__all__ = [
    'raw_messages',
    'BAG_VERSION',
    'ROS_DISTRO',
    'BagError',
    'BagWriter',
    'INFINITE',
    'bag_qos',
    'profile_qos',
    'detect_namespace',
    'jazzy_metadata',
    'read_bag',
    'write_bag',
]

#: rosbag2 metadata version of ROS 2 Jazzy (rosbag2_storage's ``BagMetadata``: ``int version =
#: 9``): QoS profiles as a YAML list with policy names, ``type_description_hash``, ``ros_distro``.
BAG_VERSION = 9
#: ``ros_distro`` of our bags: rosbag2's writer stores ``$ROS_DISTRO``; the bags hold Jazzy's
#: message definitions and type hashes (rosbags' ``Stores.ROS2_JAZZY``).
ROS_DISTRO = 'jazzy'
#: The top-level key of ``metadata.yaml``.
METADATA_KEY = 'rosbag2_bagfile_information'

#: custom_data keys of our bags (rosbag2 metadata ``custom_data``).
CUSTOM_SCENARIO = 'pneumatic_rig.scenario'
CUSTOM_MODE = 'pneumatic_rig.mode'
CUSTOM_AIR = 'pneumatic_rig.air_consumption_kg'
#: the scenario's faults (JSON list of kind, target, start_s, end_s, value)
CUSTOM_FAULTS = 'pneumatic_rig.faults'
#: the fault starts and ends the plant applied (JSON list, plant time [s])
CUSTOM_FAULT_EVENTS = 'pneumatic_rig.fault_events'

_STORAGES = {'mcap': StoragePlugin.MCAP, 'sqlite3': StoragePlugin.SQLITE3}

_TYPESTORE = get_typestore(Stores.ROS2_JAZZY)

#: rosbag2's "infinite" duration, as ros2 bag record writes it.
INFINITE = QosTime(9223372036, 854775807)
_INFINITE_NS = 9223372036854775807  # the same in ns (int64's maximum)


class BagError(RuntimeError):
    """A bag that cannot be written or read; the message names the path."""


def jazzy_metadata(text: str) -> str:
    """rosbags' bag metadata (YAML) with rosbag2's ``ros_distro``, :data:`ROS_DISTRO`.

    ``text`` is a whole ``metadata.yaml`` (the :data:`METADATA_KEY` mapping) or that mapping
    alone (the copy the storage keeps: MCAP's ``rosbag2`` metadata record, sqlite3's
    ``metadata`` table). Nothing else changes.
    """
    data = yaml.safe_load(text)
    info = data[METADATA_KEY] if METADATA_KEY in data else data
    info['ros_distro'] = ROS_DISTRO
    return yaml.safe_dump(data, default_flow_style=False, sort_keys=True, width=1_000)


class BagWriter(Writer):
    """rosbags' :class:`~rosbags.rosbag2.Writer` writing the bag as ROS 2 Jazzy's rosbag2 does.

    rosbags writes metadata version 9 (:data:`BAG_VERSION`) in rosbag2's layout (QoS
    profiles, ``type_description_hash``, ``files``, ``custom_data``) but always puts
    ``ros_distro: rosbags``, which it cannot be told otherwise; at :meth:`close` this writer
    sets :data:`ROS_DISTRO` in ``metadata.yaml`` and in the storage's copy of it, with
    :func:`jazzy_metadata`. Everything else (messages, connections, the rest of the
    metadata) is rosbags' own.
    """

    def __init__(self, path: Path | str, *, storage_plugin: StoragePlugin) -> None:
        super().__init__(path, version=BAG_VERSION, storage_plugin=storage_plugin)

    def close(self) -> None:
        """Close the storage and write ``metadata.yaml`` (rosbags), with :data:`ROS_DISTRO`."""
        storage = self.storage
        if storage is not None:
            close_storage = storage.close

            def close_with_distro(version: int, metadata: str) -> None:
                close_storage(version, jazzy_metadata(metadata).strip())

            storage.close = close_with_distro  # type: ignore[method-assign]
        super().close()
        tmp = self.metapath.with_suffix('.yaml.tmp')
        tmp.write_text(jazzy_metadata(self.metapath.read_text('utf8')), 'utf8')
        tmp.replace(self.metapath)


def bag_qos(depth: int, *, reliable: bool = True, transient_local: bool = False) -> Qos:
    """A bag's offered QoS: keep-last ``depth``, reliable or best effort, volatile or transient
    local, every duration infinite (the default: reliable, volatile, the rig QoS)."""
    return Qos(
        history=QosHistory.KEEP_LAST,
        depth=depth,
        reliability=QosReliability.RELIABLE if reliable else QosReliability.BEST_EFFORT,
        durability=QosDurability.TRANSIENT_LOCAL if transient_local else QosDurability.VOLATILE,
        deadline=INFINITE,
        lifespan=INFINITE,
        liveliness=QosLiveliness.AUTOMATIC,
        liveliness_lease_duration=INFINITE,
        avoid_ros_namespace_conventions=False,
    )


def profile_qos(profile: Any) -> Qos:
    """The bag's copy of an rclpy ``QoSProfile`` (read by attribute: no rclpy here); an
    infinite or unset duration becomes :data:`INFINITE`."""

    def duration(d: Any) -> QosTime:
        ns = int(getattr(d, 'nanoseconds', 0))
        if ns >= _INFINITE_NS or ns <= 0:
            return INFINITE
        return QosTime(*divmod(ns, 1_000_000_000))

    return Qos(
        history=QosHistory(int(profile.history)),
        depth=int(profile.depth),
        reliability=QosReliability(int(profile.reliability)),
        durability=QosDurability(int(profile.durability)),
        deadline=duration(profile.deadline),
        lifespan=duration(profile.lifespan),
        liveliness=QosLiveliness(int(profile.liveliness)),
        liveliness_lease_duration=duration(profile.liveliness_lease_duration),
        avoid_ros_namespace_conventions=bool(profile.avoid_ros_namespace_conventions),
    )


def _to_ns(t_s: NDArray[np.float64]) -> NDArray[np.int64]:
    """Seconds → integer nanoseconds, rounded to nearest."""
    return np.rint(np.asarray(t_s, dtype=np.float64) * 1e9).astype(np.int64)


@dataclass
class _Batch:
    """The messages of one topic, serialised into one buffer.

    Message ``i`` (CDR encapsulation header included) is
    ``data[starts[i]:starts[i] + size]``, logged at ``stamps_ns[i]``.
    """

    topic: str
    msgtype: str
    stamps_ns: NDArray[np.int64]
    size: int
    starts: NDArray[np.int64]
    data: bytearray


class _Slots:
    """A buffer with one slot per message, each payload 8-byte aligned.

    CDR aligns fields relative to the payload start (after the 4-byte
    encapsulation header). Putting every payload at an offset that is a
    multiple of 8 lets the typestore's generated serialiser
    (``msgdef.serialize_cdr_le(rawdata, pos, message, typestore)``) write
    straight into the shared buffer at ``pos``, with the alignment it would
    have in a buffer of its own. Padding bytes stay zero, as in
    ``typestore.serialize_cdr``.
    """

    def __init__(self, msgtype: str, message: object, n: int) -> None:
        """Lay out ``n`` messages of ``msgtype``, sized like ``message``."""
        first = _TYPESTORE.serialize_cdr(message, msgtype, little_endian=True)
        self.msgtype = msgtype
        self.size = len(first)
        stride = -(-self.size // 8) * 8
        self.payload = 8 + stride * np.arange(n, dtype=np.int64)
        self.data = bytearray(8 + stride * n)
        raw = np.frombuffer(self.data, dtype=np.uint8)
        header = np.frombuffer(bytes(first[:4]), dtype=np.uint8)
        raw[(self.payload - 4)[:, None] + np.arange(4)] = header
        self.view = memoryview(self.data)
        self.serialize = _TYPESTORE.get_msgdef(msgtype).serialize_cdr_le
        self.positions: list[int] = self.payload.tolist()

    def batch(self, topic: str, stamps_ns: NDArray[np.int64], last_size: int) -> _Batch:
        """Return the filled slots; ``last_size`` = payload size of the last message."""
        if self.positions and last_size != self.size - 4:
            msg = f'{topic}: a message serialised to {last_size + 4} bytes, expected {self.size}'
            raise BagError(msg)
        return _Batch(topic, self.msgtype, stamps_ns, self.size, self.payload - 4, self.data)


def _split_ns(stamps_ns: NDArray[np.int64]) -> tuple[list[int], list[int]]:
    """Split nanosecond stamps into ``builtin_interfaces/Time`` sec / nanosec lists."""
    sec, nsec = np.divmod(stamps_ns, 1_000_000_000)
    return sec.tolist(), nsec.tolist()


def _scalar_batch(topic: str, msgtype: str, ts: TimeSeries) -> _Batch:
    """``std_msgs/Float64`` or ``std_msgs/Bool`` (field ``data``), time = log time."""
    boolean = msgtype == tp.BOOL
    msg = _TYPESTORE.types[msgtype](data=False if boolean else 0.0)
    values = (ts.y.astype(np.bool_) if boolean else ts.y.astype(np.float64)).tolist()
    slots = _Slots(msgtype, msg, len(values))
    serialize, view, store = slots.serialize, slots.view, _TYPESTORE
    end = 0
    for pos, value in zip(slots.positions, values, strict=True):
        msg.data = value
        end = serialize(view, pos, msg, store) - pos
    return slots.batch(topic, _to_ns(ts.t), end)


def _header() -> Any:
    """A ``std_msgs/Header`` with stamp 0 and frame_id ''."""
    types = _TYPESTORE.types
    stamp = types['builtin_interfaces/msg/Time'](0, 0)
    return types['std_msgs/msg/Header'](stamp=stamp, frame_id='')


def _pressure_batch(topic: str, ts: TimeSeries) -> _Batch:
    """``sensor_msgs/FluidPressure``: stamp = sample time, fluid_pressure [Pa], variance 0."""
    header = _header()
    stamp = header.stamp
    msg = _TYPESTORE.types[tp.FLUID_PRESSURE](header=header, fluid_pressure=0.0, variance=0.0)
    stamps = _to_ns(ts.t)
    sec, nsec = _split_ns(stamps)
    slots = _Slots(tp.FLUID_PRESSURE, msg, stamps.size)
    serialize, view, store = slots.serialize, slots.view, _TYPESTORE
    end = 0
    for pos, s, ns, value in zip(
        slots.positions, sec, nsec, ts.y.astype(np.float64).tolist(), strict=True
    ):
        stamp.sec = s
        stamp.nanosec = ns
        msg.fluid_pressure = value
        end = serialize(view, pos, msg, store) - pos
    return slots.batch(topic, stamps, end)


def _joint_batch(topic: str, t: NDArray[np.float64], columns: list[NDArray[np.float64]]) -> _Batch:
    """``sensor_msgs/JointState`` of joint ``piston``.

    ``columns`` = position [m], velocity [m/s], effort [N]; an empty column
    gives an empty array in every message (``encoder/position`` has only
    position).
    """
    header = _header()
    stamp = header.stamp
    empty = np.empty(0, dtype=np.float64)
    arrays = [np.zeros(1) if col.size else empty for col in columns]
    msg = _TYPESTORE.types[tp.JOINT_STATE](
        header=header,
        name=[tp.JOINT_NAME],
        position=arrays[0],
        velocity=arrays[1],
        effort=arrays[2],
    )
    stamps = _to_ns(t)
    sec, nsec = _split_ns(stamps)
    slots = _Slots(tp.JOINT_STATE, msg, stamps.size)
    serialize, view, store = slots.serialize, slots.view, _TYPESTORE
    end = 0
    filled = [
        (arr, col.astype(np.float64).tolist())
        for arr, col in zip(arrays, columns, strict=True)
        if col.size
    ]
    if len(filled) == 1:
        ((arr, values),) = filled
        for pos, s, ns, value in zip(slots.positions, sec, nsec, values, strict=True):
            stamp.sec = s
            stamp.nanosec = ns
            arr[0] = value
            end = serialize(view, pos, msg, store) - pos
    else:
        rows = (
            zip(*(values for _, values in filled), strict=True)
            if filled
            else iter(() for _ in sec)
        )
        targets = [arr for arr, _ in filled]
        for pos, s, ns, row in zip(slots.positions, sec, nsec, rows, strict=True):
            stamp.sec = s
            stamp.nanosec = ns
            for arr, value in zip(targets, row, strict=True):
                arr[0] = value
            end = serialize(view, pos, msg, store) - pos
    return slots.batch(topic, stamps, end)


def _clock_batch(stamps: NDArray[np.int64]) -> _Batch:
    """``rosgraph_msgs/Clock`` at ``stamps`` [ns]."""
    stamp = _TYPESTORE.types['builtin_interfaces/msg/Time'](0, 0)
    msg = _TYPESTORE.types[tp.CLOCK](clock=stamp)
    sec, nsec = _split_ns(stamps)
    slots = _Slots(tp.CLOCK, msg, stamps.size)
    serialize, view, store = slots.serialize, slots.view, _TYPESTORE
    end = 0
    for pos, s, ns in zip(slots.positions, sec, nsec, strict=True):
        stamp.sec = s
        stamp.nanosec = ns
        end = serialize(view, pos, msg, store) - pos
    return slots.batch(tp.CLOCK_TOPIC, stamps, end)


def _check_times(name: str, ts: TimeSeries) -> None:
    """Sample times must be finite, >= 0 (ROS time) and non-decreasing."""
    t = ts.t
    if t.size and not (bool(np.all(np.isfinite(t))) and t[0] >= 0.0):
        msg = f'write_bag: {name}: sample times must be finite and >= 0 s'
        raise ValueError(msg)
    if t.size > 1 and bool(np.any(np.diff(t) < 0)):
        msg = f'write_bag: {name}: sample times are not in time order'
        raise ValueError(msg)


def _batches(run: RunData) -> list[_Batch]:
    """One batch per rig topic, in the order of :data:`topics.TOPICS`."""
    for name, series in run.series().items():
        _check_times(name, series)
    state_t = run.piston_position.t
    for name in ('piston_velocity', 'piston_effort'):
        other = getattr(run, name)
        if len(other) and not np.array_equal(other.t, state_t):
            msg = (
                f'write_bag: {name}: piston/state carries position, velocity and effort in one '
                'message, so its times must equal piston_position.t'
            )
            raise ValueError(msg)
    sensors = [
        run.encoder_position.t,
        run.pressure_a.t,
        run.pressure_b.t,
        run.supply_pressure.t,
        state_t,
    ]
    clock = np.unique(_to_ns(np.concatenate(sensors)))

    scalars = {
        'setpoint': run.setpoint,
        'control_effort': run.control_effort,
        'valve_a/duty_cycle': run.duty_a,
        'valve_b/duty_cycle': run.duty_b,
        'valve_a/gate': run.gate_a,
        'valve_b/gate': run.gate_b,
    }
    out: list[_Batch] = []
    for topic in tp.TOPICS:
        name = topic.name
        if name == tp.CLOCK_TOPIC:
            out.append(_clock_batch(clock))
        elif name in scalars:
            out.append(_scalar_batch(name, topic.msgtype, scalars[name]))
        elif name == 'encoder/position':
            enc = run.encoder_position
            out.append(_joint_batch(name, enc.t, [enc.y, np.empty(0), np.empty(0)]))
        elif name == 'chamber_a/pressure':
            out.append(_pressure_batch(name, run.pressure_a))
        elif name == 'chamber_b/pressure':
            out.append(_pressure_batch(name, run.pressure_b))
        elif name == 'supply/pressure':
            out.append(_pressure_batch(name, run.supply_pressure))
        elif name == 'piston/state':
            cols = [run.piston_position.y, run.piston_velocity.y, run.piston_effort.y]
            if len(run.piston_position) == 0 and (cols[1].size or cols[2].size):
                msg = 'write_bag: piston_velocity/effort given without piston_position'
                raise ValueError(msg)
            out.append(_joint_batch(name, state_t, cols))
        else:  # pragma: no cover - TOPICS and this table are edited together
            msg = f'write_bag: no writer for topic {name!r}'
            raise AssertionError(msg)
    return out


def write_bag(
    path: Path,
    run: RunData,
    *,
    namespace: str = '',
    storage: str = 'mcap',
    qos_depth: int = 10,
    custom_data: Mapping[str, str] | None = None,
) -> None:
    """Write ``run`` as a rosbag2 bag directory at ``path`` (which must not exist).

    The bag has exactly the rig topics (under ``namespace``; ``/clock``
    absolute) with their types, each topic's messages in time order, and all
    messages in global log-time order (ties: ``/clock`` first, then the
    causal order of :data:`topics.TOPICS`). Log time = sample time [ns]; stamped messages
    carry ``header.stamp`` = sample time and ``frame_id`` ''. ``/clock`` ticks
    at every sensor sample time. Empty signals give topics without messages.
    Scenario, mode and air consumption go into the metadata ``custom_data``
    (keys ``pneumatic_rig.*``), so :func:`read_bag` restores them.

    Args:
        path: Bag directory to create [must not exist].
        run: The run; sample times [s] must be non-decreasing per signal.
        namespace: Rig namespace, e.g. ``'/rig1'`` ('' = root).
        storage: ``'mcap'`` (default) or ``'sqlite3'``.
        qos_depth: Offered QoS history depth recorded for each topic
            (reliable, volatile, keep-last).
        custom_data: More metadata ``custom_data`` (a scenario's faults:
            ``runtime.graph_runner.bag_custom_data``).

    Raises:
        BagError: The bag cannot be created (path exists, unknown storage, I/O).
        ValueError: Inconsistent run data (unsorted times, piston/state columns).
    """
    path = Path(path)
    try:
        plugin = _STORAGES[storage]
    except KeyError:
        msg = f'{path}: unknown storage {storage!r}; expected one of {sorted(_STORAGES)}'
        raise BagError(msg) from None
    batches = _batches(run)
    ns = tp.normalize_namespace(namespace)

    # Global write order: by log time; ties: /clock first, then the causal
    # order of topics.TOPICS (setpoint, sensors, controller, valves).
    stamps = np.concatenate([b.stamps_ns for b in batches])
    which = np.concatenate(
        [np.full(b.stamps_ns.size, k, dtype=np.int64) for k, b in enumerate(batches)]
    )
    rank = np.array([-1 if b.topic == tp.CLOCK_TOPIC else k for k, b in enumerate(batches)])
    order = np.lexsort((rank[which], stamps))
    base = np.cumsum([0] + [len(b.data) for b in batches])[:-1]
    sizes = np.array([b.size for b in batches], dtype=np.int64)
    starts = (np.concatenate([b.starts + base[k] for k, b in enumerate(batches)]))[order]
    ends = starts + sizes[which][order]
    blob = memoryview(b''.join(b.data for b in batches))

    try:
        writer = BagWriter(path, storage_plugin=plugin)
        writer.set_custom_data(CUSTOM_SCENARIO, run.scenario)
        writer.set_custom_data(CUSTOM_MODE, run.mode)
        if run.air_consumption_kg is not None:
            writer.set_custom_data(CUSTOM_AIR, repr(float(run.air_consumption_kg)))
        for key, value in (custom_data or {}).items():
            writer.set_custom_data(key, value)
        writer.open()
    except (WriterError, OSError) as exc:
        msg = f'{path}: cannot create bag: {exc}'
        raise BagError(msg) from None
    try:
        qos = [bag_qos(qos_depth)]
        conns = [
            writer.add_connection(
                tp.resolve(b.topic, ns), b.msgtype, typestore=_TYPESTORE, offered_qos_profiles=qos
            )
            for b in batches
        ]
        write = writer.write
        for k, t_ns, start, end in zip(
            which[order].tolist(),
            stamps[order].tolist(),
            starts.tolist(),
            ends.tolist(),
            strict=True,
        ):
            write(conns[k], t_ns, blob[start:end])
        writer.close()
    except BaseException as exc:
        writer.abort()
        if isinstance(exc, (WriterError, OSError)):
            msg = f'{path}: cannot write bag: {exc}'
            raise BagError(msg) from None
        raise


# --------------------------------------------------------------------------- reading


def detect_namespace(topic_names: list[str] | set[str] | tuple[str, ...]) -> str | None:
    """Return the namespace holding the most rig topics among ``topic_names``.

    Ties go to the alphabetically first namespace (so ``'/rig1'`` before
    ``'/rig2'``, root ``''`` before both). ``None`` if no rig topic is there.
    """
    counts: dict[str, int] = {}
    for name in topic_names:
        for rel in tp.RIG_TOPICS:
            suffix = '/' + rel
            if name.endswith(suffix):
                ns = tp.normalize_namespace(name[: -len(suffix)])
                counts[ns] = counts.get(ns, 0) + 1
    if not counts:
        return None
    return min(counts, key=lambda ns: (-counts[ns], ns))


def _custom_data(path: Path) -> dict[str, str]:
    """``custom_data`` of a bag directory's metadata.yaml ({} if absent)."""
    meta = path / 'metadata.yaml'
    if not path.is_dir() or not meta.is_file():
        return {}
    try:
        info = yaml.safe_load(meta.read_text('utf8')) or {}
        custom = info.get('rosbag2_bagfile_information', {}).get('custom_data') or {}
    except (yaml.YAMLError, OSError, AttributeError):
        return {}
    return {str(k): str(v) for k, v in custom.items()} if isinstance(custom, dict) else {}


def _series(t_ns: list[int], values: list[Any], *, boolean: bool = False) -> TimeSeries:
    """Samples at ``t_ns`` [ns] → a :class:`TimeSeries` [s], sorted by time (stable)."""
    t = np.asarray(t_ns, dtype=np.int64)
    y = np.asarray(values, dtype=np.bool_ if boolean else np.float64)
    order = np.argsort(t, kind='stable')
    return TimeSeries(t[order] / 1e9, y[order])


def _decode(datas: list[bytes], msgtype: str) -> list[Any]:
    """Deserialise raw CDR messages of ``msgtype`` with the typestore.

    Little-endian messages (what every x86/ARM host writes) go straight to the
    generated deserialiser; others through ``typestore.deserialize_cdr``.
    """
    msgdef = _TYPESTORE.get_msgdef(msgtype)
    deser, cls, store = msgdef.deserialize_cdr_le, msgdef.cls, _TYPESTORE
    out = []
    for data in datas:
        if data[:2] == b'\x00\x01':
            out.append(deser(memoryview(data)[4:], 0, cls, store)[0])
        else:
            out.append(store.deserialize_cdr(data, msgtype))
    return out


def _stamps_ns(msgs: list[Any]) -> list[int]:
    """``header.stamp`` of each message [ns]."""
    return [m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec for m in msgs]


def _joint_columns(
    msgs: list[Any],
    fields_: tuple[str, ...],
) -> list[tuple[list[int], list[float]]]:
    """Per field (``'position'``, ...): stamps [ns] and values of joint ``piston``.

    The joint is found by name, or is the only joint of a message without
    names; messages without it, or without that field's entry, are skipped.
    """
    out: list[tuple[list[int], list[float]]] = [([], []) for _ in fields_]
    for msg in msgs:
        names = msg.name
        if names and names[0] == tp.JOINT_NAME:
            idx = 0
        elif tp.JOINT_NAME in names:
            idx = names.index(tp.JOINT_NAME)
        elif len(names) <= 1:
            idx = 0
        else:
            continue
        stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        for (t_col, y_col), field_ in zip(out, fields_, strict=True):
            arr = getattr(msg, field_)
            if len(arr) > idx:
                t_col.append(stamp)
                y_col.append(float(arr[idx]))
    return out


def raw_messages(path: Path) -> dict[str, list[tuple[int, bytes]]]:
    """Every message of the bag ``path`` as ``{topic: [(log time [ns], CDR bytes), ...]}``.

    In the bag's order per topic, undecoded: what two bags are compared by, message for
    message.
    """
    out: dict[str, list[tuple[int, bytes]]] = {}
    with Reader(path) as reader:
        for connection, t_ns, data in reader.messages():
            out.setdefault(connection.topic, []).append((t_ns, bytes(data)))
    return out


def read_bag(path: Path, *, namespace: str | None = None) -> RunData:
    """Read a bag with the rig topics into a :class:`RunData`.

    Reads our bags and ones recorded from a real rig or the live node graph,
    MCAP or sqlite3 storage (a rosbag2 directory, or a bare ``.mcap`` /
    ``.db3`` file). Missing topics give empty series; ``/clock`` is ignored.
    Times [s]: ``header.stamp`` of stamped messages, log time otherwise;
    each series is sorted by time. For joint states the joint ``piston`` is
    taken (or the only joint); messages without it are skipped.

    Args:
        path: Bag directory or storage file.
        namespace: Rig namespace (``'/rig1'``; ``''`` = root); ``None``
            autodetects the namespace holding the most rig topics.

    Returns:
        The run; ``scenario``, ``mode`` and ``air_consumption_kg`` from the
        bag's ``custom_data`` if written by :func:`write_bag`, otherwise the
        bag's name, ``'position'`` and ``None``.

    Raises:
        BagError: The path does not exist or is not a readable bag, a rig
            topic has an unexpected type, or a message cannot be decoded.
    """
    path = Path(path)
    try:
        reader = Reader(path)
        reader.open()
    except (ReaderError, OSError, KeyError, ValueError) as exc:
        msg = f'{path}: cannot read bag: {exc}'
        if is_unfinished(path):  # a recording killed before it closed
            try:
                msg = describe_unfinished(path)
            except RecoveryError as error:  # not even that: say why, with the plain message
                msg += f' (an unfinished recording: {error})'
        elif path.is_dir() and not (path / 'metadata.yaml').exists():
            inside = sorted(path.glob('*/metadata.yaml'))  # an output folder, not its bag
            if inside:
                msg += f' (the bag is the folder {", ".join(str(p.parent) for p in inside)})'
        raise BagError(msg) from None
    try:
        return _read(reader, path, namespace)
    finally:
        reader.close()


def rig_namespaces(path: Path) -> list[str]:
    """The namespaces of the rigs in a bag: those with an ``encoder/position``, sorted.

    [] for a bag that cannot be read (:func:`read_bag` then says why).
    """
    try:
        with Reader(Path(path)) as reader:
            names = {c.topic for c in reader.connections}
    except (ReaderError, OSError):
        return []
    suffix = '/encoder/position'
    return sorted(tp.normalize_namespace(n[: -len(suffix)]) for n in names if n.endswith(suffix))


def _read(reader: Reader, path: Path, namespace: str | None) -> RunData:
    names = {c.topic for c in reader.connections}
    ns = detect_namespace(names) if namespace is None else tp.normalize_namespace(namespace)
    if ns is None:
        ns = ''
    wanted = {tp.resolve(rel, ns): rel for rel in tp.RIG_TOPICS}
    conns = []
    for conn in reader.connections:
        rel = wanted.get(conn.topic)
        if rel is None:
            continue
        expected = tp.TOPIC_TYPES[rel]
        if conn.msgtype != expected:
            msg = f'{path}: topic {conn.topic}: type {conn.msgtype}, expected {expected}'
            raise BagError(msg)
        conns.append(conn)

    raw: dict[str, tuple[list[int], list[bytes]]] = {rel: ([], []) for rel in tp.RIG_TOPICS}
    by_id = {conn.id: raw[wanted[conn.topic]] for conn in conns}
    series: dict[str, TimeSeries] = {}
    try:
        # An empty connection list would mean "all connections" to rosbags.
        for conn, t_ns, data in reader.messages(conns) if conns else ():
            t_list, d_list = by_id[conn.id]
            t_list.append(t_ns)
            d_list.append(data)
        for signal, rel in SIGNAL_TOPICS.items():
            log_ns, datas = raw[rel]
            if not datas or signal in series:
                continue
            msgs = _decode(datas, tp.TOPIC_TYPES[rel])
            if rel == 'encoder/position':
                ((t_col, y_col),) = _joint_columns(msgs, ('position',))
                series[signal] = _series(t_col, y_col)
            elif rel == 'piston/state':
                cols = _joint_columns(msgs, ('position', 'velocity', 'effort'))
                for name, (t_col, y_col) in zip(
                    ('piston_position', 'piston_velocity', 'piston_effort'), cols, strict=True
                ):
                    series[name] = _series(t_col, y_col)
            elif tp.TOPIC_TYPES[rel] == tp.FLUID_PRESSURE:
                series[signal] = _series(_stamps_ns(msgs), [m.fluid_pressure for m in msgs])
            else:
                series[signal] = _series(
                    log_ns, [m.data for m in msgs], boolean=tp.TOPIC_TYPES[rel] == tp.BOOL
                )
    except (
        ReaderError,
        SerdeError,
        OSError,
        ValueError,
        IndexError,
        AttributeError,
        struct.error,
        UnicodeDecodeError,
    ) as exc:
        msg = f'{path}: cannot decode bag: {exc}'
        raise BagError(msg) from None

    custom = _custom_data(path)
    mode = custom.get(CUSTOM_MODE, 'position')
    if mode not in MODES:
        mode = 'position'
    air = custom.get(CUSTOM_AIR)
    try:
        air_kg = float(air) if air not in (None, '', 'None') else None
    except ValueError:
        air_kg = None
    scenario = custom.get(CUSTOM_SCENARIO, path.stem if path.is_file() else path.name)
    return RunData(**series, mode=mode, scenario=scenario, air_consumption_kg=air_kg)
