"""Record live rig topics into a rosbag2 bag: rclpy raw subscriptions -> rosbags writer.

:class:`Recorder` subscribes with ``raw=True`` to every topic of the topic table under a
namespace (``/clock`` absolute), or to the topics it is given, and writes the serialized
CDR bytes, as they came off the middleware, straight into rosbags' writer
(:class:`~pneumatic_rig.analysis.bag.BagWriter`: the bag as ROS 2 Jazzy's rosbag2 writes it,
metadata version 9; MCAP storage by default, sqlite3 on request).
Connections are registered with their message definitions (rosbags' Jazzy typestore, or
built from the rclpy message class for types it does not know), so ``ros2 bag``, rosbags,
the mcap library and our :func:`~pneumatic_rig.analysis.bag.read_bag` decode the bag. Log
time = the receive time in the recording node's ROS time (sim time in lockstep). Nothing
is deserialised. :attr:`Recorder.window` limits what is written to a span of log time (a
run of separate processes: from its start for the scenario's duration); a stamped message
taken within :data:`LATE_SAMPLE_NS` of the window's start or after its end is deserialised,
and its stamp decides (a sample of before the start taken late by a busy recorder is left
out, one of before the end taken after it kept).

The plant's ``fault_events`` (latched) are not a bag topic: the recorder subscribes to them
under its namespace and writes what it received into the bag's metadata at :meth:`close`
(``pneumatic_rig.fault_events``, a JSON list, as the in-process graph does; ``simulate``
writes the scenario's faults, ``pneumatic_rig.faults``, whose instants it applies exactly).

Two ways to drive it:

* an executor spins the node (lockstep, ``run``): the subscriptions' callbacks write;
* :meth:`Recorder.take_all` polls the subscriptions itself (``rcl_take``, no executor):
  the ``record`` command's loop, about 3x the throughput of an EventsExecutor.

:class:`GraphRecorder` adds graph discovery (``pneumatic-rig record``): every
:meth:`~GraphRecorder.discover` call subscribes to the matching topics that have
appeared, with a QoS matched to their publishers (reliable unless a publisher is best
effort; transient local if every publisher is), and :meth:`Recorder.flush` bounds what a
killed recording loses: it closes the MCAP chunk being filled and hands it to the OS
(sqlite3: commits), so a SIGKILLed bag is readable up to its last flush
(:mod:`pneumatic_rig.analysis.bag_recovery` makes it a complete bag again).

A write that fails (the disk full: ``ENOSPC``, sqlite's "database or disk is full") raises
out of :meth:`Recorder.take_all`, :meth:`~Recorder.flush` or :meth:`~Recorder.close`
(:data:`WRITE_ERRORS`); :meth:`Recorder.abort` then closes the file without its index (an
unfinished bag, as a kill leaves it) and :meth:`Recorder.write_failure` is the line to print:
the bag, what reached the disk, and how to recover it onto another disk.
"""

from __future__ import annotations

import importlib
import json
import re
import sqlite3
import struct
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from rosbags.interfaces import Qos
from rosbags.rosbag2 import StoragePlugin
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from std_msgs.msg import String

from pneumatic_rig.analysis import topics as tp
from pneumatic_rig.analysis.bag import CUSTOM_FAULT_EVENTS, BagWriter, bag_qos, profile_qos
from pneumatic_rig.analysis.bag_recovery import is_disk_full
from pneumatic_rig.nodes.common import fast_now_ns, stamp_ns
from pneumatic_rig.nodes.qos import DEFAULT_QOS_DEPTH, FAULT_EVENTS_DEPTH, latched_qos, rig_qos

__all__ = [
    'WRITE_ERRORS',
    'GraphRecorder',
    'Recorder',
    'TopicSelection',
    'message_class',
    'msgtype_of',
]

#: How long after the window opens a stamped message is checked for a stamp before it [ns].
LATE_SAMPLE_NS = 1_000_000_000
_STORAGES = {'mcap': StoragePlugin.MCAP, 'sqlite3': StoragePlugin.SQLITE3}
_INFINITE_NS = 9223372036854775807
#: An MCAP message record's head: opcode, record length, channel, sequence, log and publish time.
_MCAP_MESSAGE = struct.Struct('<BQHIQQ')
_MCAP_MESSAGE_HEAD = _MCAP_MESSAGE.size - 9  # the record length counts from the channel on
_MCAP_CHUNK_BYTES = 2**20  # rosbags closes a chunk once it has more than that
#: What a bag write raises when the disk is full (or fails otherwise): the OS's error (MCAP
#: and the metadata) or sqlite's (sqlite3 storage).
WRITE_ERRORS = (OSError, sqlite3.Error)

# rclpy's field type names -> .msg primitive names
_PRIMITIVES = {
    'boolean': 'bool',
    'octet': 'byte',
    'char': 'char',
    'float': 'float32',
    'double': 'float64',
    'int8': 'int8',
    'uint8': 'uint8',
    'int16': 'int16',
    'uint16': 'uint16',
    'int32': 'int32',
    'uint32': 'uint32',
    'int64': 'int64',
    'uint64': 'uint64',
    'string': 'string',
    'wstring': 'wstring',
}


def message_class(msgtype: str) -> type:
    """``'std_msgs/msg/Float64'`` -> the rclpy message class."""
    package, _, name = msgtype.split('/')
    return getattr(importlib.import_module(f'{package}.msg'), name)


def msgtype_of(cls: type) -> str:
    """The rclpy message class -> ``'std_msgs/msg/Float64'``."""
    return f'{cls.__module__.split(".")[0]}/msg/{cls.__name__}'


def _msg_field(rcl_type: str) -> tuple[str, list[str]]:
    """One rclpy field type -> (.msg type text, nested msgtypes it needs)."""
    bound = ''
    suffix = ''
    match = re.fullmatch(r'sequence<(.+?)(?:, (\d+))?>', rcl_type)
    if match:
        rcl_type, size = match.group(1), match.group(2)
        suffix = f'[<={size}]' if size else '[]'
    else:
        match = re.fullmatch(r'(.+)\[(\d+)\]', rcl_type)
        if match:
            rcl_type, suffix = match.group(1), f'[{match.group(2)}]'
    match = re.fullmatch(r'(w?string)<(\d+)>', rcl_type)
    if match:
        rcl_type, bound = match.group(1), f'<={match.group(2)}'
    if rcl_type in _PRIMITIVES:
        return _PRIMITIVES[rcl_type] + bound + suffix, []
    package, _, name = rcl_type.partition('/')
    return f'{package}/{name}{suffix}', [f'{package}/msg/{name}']


def _register(typestore: Any, msgtype: str) -> None:
    """Make ``msgtype`` known to ``typestore``, built from its rclpy class and nested types."""
    if msgtype in typestore.fielddefs:
        return
    cls = message_class(msgtype)
    lines = []
    for name, rcl_type in cls.get_fields_and_field_types().items():
        text, nested = _msg_field(rcl_type)
        for dependency in nested:
            _register(typestore, dependency)
        lines.append(f'{text} {name}')
    typestore.register(get_types_from_msg('\n'.join(lines) + '\n', msgtype))


def subscription_qos(reliable: bool, depth: int, *, transient_local: bool = False) -> QoSProfile:
    """Keep-last ``depth``, reliable or best effort, volatile or transient local."""
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=int(depth),
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL
        if transient_local
        else DurabilityPolicy.VOLATILE,
    )


class _Topic:
    __slots__ = (
        'name',
        'msgtype',
        'cls',
        'connection',
        'subscription',
        'reliable',
        'transient_local',
    )

    def __init__(self, name: str, msgtype: str, cls: type, connection: Any) -> None:
        self.name = name
        self.msgtype = msgtype
        self.cls = cls
        self.connection = connection
        self.subscription: Any = None
        self.reliable = True
        self.transient_local = False


def _note_time(writer: Any, storage: Any, t_ns: int) -> None:
    """A message logged at ``t_ns`` [ns], written past ``Writer.write``: the times both keep.

    rosbags' writer keeps the bag's first and last log time for ``metadata.yaml``
    (``starting_time``, ``duration``), its MCAP storage the file's.
    """
    if t_ns < writer.min_timestamp:
        writer.min_timestamp = t_ns
    if t_ns > writer.max_timestamp:
        writer.max_timestamp = t_ns
    if t_ns < storage.message_start_time:
        storage.message_start_time = t_ns
    if t_ns > storage.message_end_time:
        storage.message_end_time = t_ns


class Recorder:
    """Record ``topics`` (default: the topic table) seen by ``node`` into the bag ``path``.

    Args:
        node: The node that subscribes; its clock gives the log times.
        path: Bag directory to create (must not exist).
        namespace: Rig namespace of the relative topics (``'/rig1'``; ``''`` = root).
        storage: ``'mcap'`` or ``'sqlite3'``.
        qos_depth: History depth of the subscriptions.
        custom_data: Written into the bag metadata's ``custom_data``.
        topics: ``(name, msgtype)`` pairs; relative names are resolved in ``namespace``.
    """

    def __init__(
        self,
        node: Node,
        path: Path,
        *,
        namespace: str = '',
        storage: str = 'mcap',
        qos_depth: int = DEFAULT_QOS_DEPTH,
        custom_data: Mapping[str, str] | None = None,
        topics: Iterable[tuple[str, str]] | None = None,
    ) -> None:
        self.node = node
        self.path = Path(path)
        self.namespace = tp.normalize_namespace(namespace)
        self.storage = storage
        self.qos_depth = qos_depth
        wanted = list(topics) if topics is not None else [(t.name, t.msgtype) for t in tp.TOPICS]
        self.counts: dict[str, int] = {}
        self.topics: dict[str, _Topic] = {}
        self.typestore = get_typestore(Stores.ROS2_JAZZY)
        if storage not in _STORAGES:
            raise ValueError(f'storage must be one of {sorted(_STORAGES)}, got {storage!r}')
        self._writer = BagWriter(self.path, storage_plugin=_STORAGES[storage])
        for key, value in (custom_data or {}).items():
            self._writer.set_custom_data(key, str(value))
        self._writer.open()
        self._mcap = self._fast_mcap()
        self._closed = False
        #: messages per topic on disk at the last :meth:`flush` (at least that much is readable)
        self.flushed_counts: dict[str, int] = {}
        #: ``[first, last]`` log time [ns] written; a message received outside is dropped
        #: (not counted). Default: everything.
        self.window = [0, _INFINITE_NS]
        #: the plant's fault events received (``fault_events``), in order
        self.fault_events: list[dict[str, Any]] = []
        self._now_ns = fast_now_ns(node.get_clock())
        self._fault_subscription = node.create_subscription(
            String,
            tp.resolve(tp.FAULT_EVENTS.name, self.namespace),
            self._on_fault_event,
            latched_qos(FAULT_EVENTS_DEPTH),
        )
        try:
            for name, msgtype in wanted:
                full = tp.resolve(name, self.namespace)
                reliable = full != tp.CLOCK_TOPIC
                self.add_topic(
                    full,
                    msgtype,
                    reliable=reliable,
                    depth=qos_depth if reliable else max(qos_depth, 10),
                    offered=[bag_qos(qos_depth, reliable=reliable)],
                )
        except BaseException:
            self.close()
            raise

    # -- topics ----------------------------------------------------------------------
    def add_topic(
        self,
        name: str,
        msgtype: str,
        *,
        reliable: bool = True,
        transient_local: bool = False,
        depth: int | None = None,
        offered: list[Qos] | None = None,
        type_hash: str | None = None,
    ) -> None:
        """Add the connection of the absolute topic ``name`` to the bag and subscribe to it.

        ``offered``: the publishers' QoS profiles as the bag records them (default: the
        subscription's). ``type_hash``: the publishers' type description hash (``RIHS01_...``)
        for the bag's ``type_description_hash`` (default: the typestore's hash of the message
        definition, the same for the rig's types). Raises ``ImportError``/``AttributeError`` for
        a type without a Python message class here, rosbags' errors for a definition it cannot
        parse.
        """
        cls = message_class(msgtype)
        if msgtype not in self.typestore.fielddefs:
            _register(self.typestore, msgtype)
        depth = self.qos_depth if depth is None else depth
        msgdef = self.typestore.generate_msgdef(msgtype, ros_version=2)[0] if type_hash else None
        connection = self._writer.add_connection(
            name,
            msgtype,
            typestore=self.typestore,
            msgdef=msgdef,
            rihs01=type_hash,
            offered_qos_profiles=offered
            or [bag_qos(depth, reliable=reliable, transient_local=transient_local)],
        )
        topic = _Topic(name, msgtype, cls, connection)
        self.topics[name] = topic
        self.counts[name] = 0
        self.subscribe(topic, reliable=reliable, transient_local=transient_local, depth=depth)

    def subscribe(
        self, topic: _Topic, *, reliable: bool, transient_local: bool, depth: int
    ) -> None:
        """(Re)create the subscription of ``topic`` with this QoS (the bag connection stays)."""
        if topic.subscription is not None:
            self.node.destroy_subscription(topic.subscription)
        write_many, now_ns, counts, connection, name, window = (
            self.write_many,
            self._now_ns,
            self.counts,
            topic.connection,
            topic.name,
            self.window,
        )
        cls = topic.cls
        stamped = 'header' in getattr(cls, '_fields_and_field_types', {})

        def callback(data: bytes) -> None:
            t_ns = now_ns()
            start, end = window
            if stamped and start > 0 and (t_ns - start < LATE_SAMPLE_NS or t_ns > end):
                # near the window's edges a sample's own time decides: one stamped before
                # the start and taken late is left out, one stamped before the end taken
                # after it is kept
                if t_ns > end + LATE_SAMPLE_NS:
                    return
                stamp = stamp_ns(deserialize_message(data, cls).header.stamp)
                if not start <= stamp <= end:
                    return
            elif not start <= t_ns <= end:
                return
            counts[name] += 1
            write_many(connection, t_ns, (data,))

        qos = (
            rig_qos(depth)
            if reliable and not transient_local
            else subscription_qos(reliable, depth, transient_local=transient_local)
        )
        topic.subscription = self.node.create_subscription(
            topic.cls, name, callback, qos, raw=True
        )
        topic.reliable = reliable
        topic.transient_local = transient_local

    @property
    def message_count(self) -> int:
        return sum(self.counts.values())

    # -- batched writes ----------------------------------------------------------------
    def _fast_mcap(self) -> Any:
        """rosbags' MCAP storage if :meth:`write_many` may write into its chunks, else None."""
        storage = getattr(self._writer, 'storage', None)
        if (
            type(storage).__name__ != 'McapWriter'
            or getattr(storage, 'compression', None) != ''
            or getattr(self._writer.compression_mode, 'name', '') != 'NONE'
            or not all(hasattr(storage, a) for a in ('chunk', 'channel_stats', 'close_chunk'))
        ):
            return None
        return storage

    def write_many(self, connection: Any, t_ns: int, datas: Sequence[bytes]) -> None:
        """Write the serialized messages ``datas`` of one connection, all logged at ``t_ns``.

        The same bytes, chunks and indexes as rosbags' ``Writer.write`` one message at a time
        (MCAP: the message records are packed here, in one pass; sqlite3 or compressed: one
        ``Writer.write`` each). Not windowed, not counted (:meth:`batch_sink` is).
        """
        storage = self._mcap
        if storage is None:
            write = self._writer.write
            for data in datas:
                write(connection, t_ns, data)
            return
        cid = connection.id
        count = len(datas)
        self._writer.counts[cid] += count
        storage.channel_stats[cid] += count
        _note_time(self._writer, storage, t_ns)
        pack, head = _MCAP_MESSAGE.pack, _MCAP_MESSAGE_HEAD
        left = count
        for data in datas:
            chunk = storage.chunk
            if t_ns < chunk.message_start_time:
                chunk.message_start_time = t_ns
            if t_ns > chunk.message_end_time:
                chunk.message_end_time = t_ns
            bio = chunk.bio
            chunk.msgs[cid].append((t_ns, bio.tell()))
            bio.write(pack(5, head + len(data), cid, 0, t_ns, t_ns))
            bio.write(data)
            left -= 1
            if bio.tell() > _MCAP_CHUNK_BYTES:
                storage.close_chunk()

    def batch_sink(self) -> tuple[dict[Any, Any], Callable[[list[tuple[Any, bytes]]], None]]:
        """For callers that take the raw messages themselves (the lockstep executor, each step).

        Returns ``(keys, sink)``: ``keys`` maps each topic's subscription to its key; ``sink``
        records a list of ``(key, serialized message)`` taken just now, in that order: logged
        at the node's time of the call, windowed and counted as the subscription's callback
        would, the MCAP records packed in one pass (:meth:`write_many`).
        """
        keys = {
            topic.subscription: (topic.name, topic.connection)
            for topic in self.topics.values()
            if topic.subscription is not None
        }
        now_ns, counts, window = self._now_ns, self.counts, self.window
        writer = self._writer

        def sink(items: list[tuple[Any, bytes]]) -> None:
            t_ns = now_ns()
            if not window[0] <= t_ns <= window[1]:
                return
            storage = self._mcap
            if storage is None:
                for (name, connection), data in items:
                    counts[name] += 1
                    writer.write(connection, t_ns, data)
                return
            _note_time(writer, storage, t_ns)
            channel_stats, writer_counts = storage.channel_stats, writer.counts
            pack, head = _MCAP_MESSAGE.pack, _MCAP_MESSAGE_HEAD
            chunk = storage.chunk
            if t_ns < chunk.message_start_time:
                chunk.message_start_time = t_ns
            if t_ns > chunk.message_end_time:
                chunk.message_end_time = t_ns
            bio, index = chunk.bio, chunk.msgs
            fresh = False  # a chunk just opened: its times are those of its first message
            for (name, connection), data in items:
                if fresh:
                    chunk.message_start_time = chunk.message_end_time = t_ns
                    fresh = False
                counts[name] += 1
                cid = connection.id
                writer_counts[cid] += 1
                channel_stats[cid] += 1
                index[cid].append((t_ns, bio.tell()))
                bio.write(pack(5, head + len(data), cid, 0, t_ns, t_ns))
                bio.write(data)
                if bio.tell() > _MCAP_CHUNK_BYTES:
                    storage.close_chunk()
                    chunk = storage.chunk
                    bio, index = chunk.bio, chunk.msgs
                    fresh = True

        return keys, sink

    # -- recording without an executor -------------------------------------------------
    def take_all(self, observe: Callable[[Any, Any], None] | None = None) -> int:
        """Take every message waiting in the node's subscriptions and handle it; return how many.

        Polls ``rcl_take`` on each subscription of the node (ours raw, others such as
        the TimeSource's ``/clock`` deserialised) until it is empty. ``observe``, if given, is
        called after each message's callback with the subscription and rcl's ``(message,
        message info)`` (a test notes the DDS sequence numbers so).
        """
        taken = 0
        for subscription in self.node.subscriptions:
            handle, msg_type, raw, callback = (
                subscription.handle,
                subscription.msg_type,
                subscription.raw,
                subscription.callback,
            )
            while True:
                with handle:
                    msg_info = handle.take_message(msg_type, raw)
                if msg_info is None:
                    break
                taken += 1
                callback(msg_info[0])
                if observe is not None:
                    observe(subscription, msg_info)
        return taken

    def _on_fault_event(self, msg: String) -> None:
        try:
            self.fault_events.append(json.loads(msg.data))
        except ValueError:
            self.node.get_logger().warning(
                f'{tp.FAULT_EVENTS.name}: not a JSON object, not kept: {msg.data!r}'
            )

    # -- the bag ---------------------------------------------------------------------
    def set_custom_data(self, key: str, value: str) -> None:
        """Add metadata before :meth:`close` (e.g. the air consumption known at the end)."""
        self._writer.set_custom_data(key, str(value))

    def flush(self) -> None:
        """Put what was written so far on disk.

        MCAP closes the chunk being filled, sqlite3 commits. rosbags keeps an MCAP chunk in
        memory until it exceeds 1 MiB, and a sqlite3 bag in one transaction until close; after
        a flush a SIGKILL loses only what came later.
        """
        storage = getattr(self._writer, 'storage', None)
        if storage is None or self._closed:
            return
        chunk = getattr(storage, 'chunk', None)
        if chunk is not None and hasattr(storage, 'close_chunk'):  # rosbags McapWriter
            if chunk.bio.tell():
                storage.close_chunk()
            storage.bio.flush()
        conn = getattr(storage, 'conn', None)
        if conn is not None:  # rosbags Sqlite3Writer
            conn.commit()
        self.flushed_counts = dict(self.counts)

    def close(self) -> None:
        """Stop recording and finish the bag (idempotent)."""
        if self._closed:
            return
        self._closed = True
        if self.fault_events:
            self.set_custom_data(CUSTOM_FAULT_EVENTS, json.dumps(self.fault_events))
        for topic in self.topics.values():
            if topic.subscription is None:
                continue
            try:
                self.node.destroy_subscription(topic.subscription)
            except Exception:  # noqa: BLE001 - node already destroyed
                pass
            topic.subscription = None
        if getattr(self._writer, 'storage', None) is not None:
            self._writer.close()

    def abort(self) -> None:
        """Stop recording and close the file without finishing the bag (after a failed write).

        The bag is then unfinished, as a killed recording leaves it: readable up to the last
        :meth:`flush` and recoverable (``pneumatic-rig record --recover``). Idempotent after
        :meth:`close` too: a bag that :meth:`close` could not finish (no ``metadata.yaml``)
        is left unfinished.
        """
        self._closed = True
        for topic in self.topics.values():
            if topic.subscription is not None:
                try:
                    self.node.destroy_subscription(topic.subscription)
                except Exception:  # noqa: BLE001 - node already destroyed
                    pass
                topic.subscription = None
        try:
            self._writer.abort()  # closes the file; its buffer cannot be written on a full disk
        except WRITE_ERRORS:
            pass
        (self.path / 'metadata.yaml.tmp').unlink(missing_ok=True)

    def write_failure(self, error: BaseException) -> str:
        """One line on a write that failed with ``error`` and stopped the recording.

        It names the bag, says how many messages reached the disk (those up to the last
        :meth:`flush`, at least) and how many came after, and how to recover the bag: on a
        full disk, onto another one (``--recover BAG --out DIR``).
        """
        reason = getattr(error, 'strerror', None) or str(error)
        flushed = sum(self.flushed_counts.values())
        topics = sum(1 for n in self.flushed_counts.values() if n)
        on_topics = f'{topics} topic' + ('s' if topics != 1 else '')
        later = self.message_count - flushed
        what = 'the disk is full' if is_disk_full(error) else 'cannot write to the disk'
        text = (
            f'{self.path}: {what} ({reason}): recording stopped; the bag is unfinished. '
            f'{flushed} messages on {on_topics} reached the disk up to the last flush and are '
            'readable'
            + (f' (the {later} received after it may be lost)' if later > 0 else '')
            + '. Recover it'
        )
        if is_disk_full(error):
            return (
                text + " onto a disk with room (about the bag's size): pneumatic-rig record "
                f'--recover {self.path} --out OTHER_DISK/{self.path.name}   (or free some '
                f'space, then: pneumatic-rig record --recover {self.path})'
            )
        return text + f' with: pneumatic-rig record --recover {self.path}'

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


@dataclass
class TopicSelection:
    """Which topics a :class:`GraphRecorder` records.

    ``names`` (absolute, resolved by the caller) if given; else every topic if ``all``
    (hidden ``_``-prefixed ones only with ``include_hidden``); else the topic table under
    ``namespace``. ``exclude``: a regular expression of absolute names never recorded.
    """

    names: tuple[str, ...] = ()
    all: bool = False
    namespace: str = ''
    exclude: str | None = None
    include_hidden: bool = False

    def __post_init__(self) -> None:
        self._exclude = re.compile(self.exclude) if self.exclude else None
        if self.names:
            self._wanted: set[str] | None = set(self.names)
        elif self.all:
            self._wanted = None
        else:
            ns = tp.normalize_namespace(self.namespace)
            self._wanted = {tp.resolve(t.name, ns) for t in tp.TOPICS}

    def __call__(self, name: str) -> bool:
        if self._exclude is not None and self._exclude.search(name):
            return False
        if self._wanted is not None:
            return name in self._wanted
        return self.include_hidden or not any(part.startswith('_') for part in name.split('/'))

    def missing(self, seen: Iterable[str]) -> list[str]:
        """The explicitly wanted names not in ``seen``."""
        return sorted(set(self._wanted or ()) - set(seen))


class GraphRecorder(Recorder):
    """A :class:`Recorder` that finds its topics in the ROS graph (``pneumatic-rig record``).

    Args:
        node: The recording node.
        path: Bag directory to create.
        selection: The topics to record.
        storage: ``'mcap'`` or ``'sqlite3'``.
        depth: Keep-last depth of the subscriptions (the buffer while the recorder is busy).
        custom_data: Bag metadata.
        log: Called with one line for every topic subscribed or skipped.
    """

    def __init__(
        self,
        node: Node,
        path: Path,
        *,
        selection: TopicSelection,
        storage: str = 'mcap',
        depth: int = 1000,
        custom_data: Mapping[str, str] | None = None,
        log: Callable[[str], None] | None = None,
    ) -> None:
        super().__init__(
            node, path, storage=storage, qos_depth=depth, custom_data=custom_data, topics=()
        )
        self.selection = selection
        self.log = log or (lambda line: None)
        self.skipped: dict[str, str] = {}

    def _publisher_qos(self, name: str) -> tuple[bool, bool, list[Qos]]:
        infos = [i for i in self.node.get_publishers_info_by_topic(name)]
        if not infos:
            return True, False, []
        reliable = all(i.qos_profile.reliability == ReliabilityPolicy.RELIABLE for i in infos)
        transient = all(
            i.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for i in infos
        )
        return reliable, transient, [profile_qos(i.qos_profile) for i in infos]

    def _publisher_type_hash(self, name: str) -> str | None:
        """The type description hash the publishers of ``name`` give, as ``ros2 bag record``
        stores it (the one hash they all give; ``None`` if none gives one or they differ)."""
        hashes = {
            str(i.topic_type_hash)
            for i in self.node.get_publishers_info_by_topic(name)
            if getattr(i.topic_type_hash, 'version', 0) > 0
        }
        return hashes.pop() if len(hashes) == 1 else None

    def discover(self) -> list[str]:
        """Subscribe to the matching topics that appeared since the last call; return their names.

        A topic already recorded reliably is re-subscribed best effort when a best-effort
        publisher joins it (a reliable subscription would not match that publisher).
        """
        new = []
        for name, types in self.node.get_topic_names_and_types():
            if not self.selection(name) or name in self.skipped:
                continue
            topic = self.topics.get(name)
            if topic is not None:
                if topic.reliable and self.node.count_publishers(name):
                    reliable, transient, _ = self._publisher_qos(name)
                    if not reliable:
                        self.subscribe(
                            topic, reliable=False, transient_local=False, depth=self.qos_depth
                        )
                        self.log(
                            f'{name}: a best-effort publisher joined: now subscribed best effort'
                        )
                continue
            if not self.node.count_publishers(name):
                continue  # only subscribers so far: no type and QoS to match yet
            msgtype = types[0]
            if len(types) > 1:
                self.log(f'{name}: published with several types {types}: recording {msgtype}')
            reliable, transient, offered = self._publisher_qos(name)
            try:
                self.add_topic(
                    name,
                    msgtype,
                    reliable=reliable,
                    transient_local=transient,
                    depth=self.qos_depth,
                    offered=offered,
                    type_hash=self._publisher_type_hash(name),
                )
            except Exception as error:  # noqa: BLE001 - an unknown type is skipped, not fatal
                self.skipped[name] = f'{type(error).__name__}: {error}'
                self.log(f'{name}: not recorded ({msgtype}: {self.skipped[name]})')
                continue
            qos = ('reliable' if reliable else 'best effort') + (
                ', transient local' if transient else ''
            )
            self.log(f'recording {name} [{msgtype}] ({qos})')
            new.append(name)
        return new
