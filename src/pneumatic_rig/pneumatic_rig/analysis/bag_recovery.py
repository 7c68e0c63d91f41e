"""Unfinished bags (a recording killed before it closed): what is readable, and recovery. No rclpy.

A rosbag2 writer finishes a bag at close: the MCAP summary and footer (rosbags' reader
needs them) and ``metadata.yaml`` (every rosbag2 reader needs it). A recording killed with
SIGKILL (or a power cut) leaves neither; what reached the file is still there:

* MCAP: every chunk the recorder flushed (``pneumatic-rig record`` flushes one a second),
  with the schemas and channels in the first ones. :func:`scan_mcap` reads the file as a
  stream, leniently: complete records, then what is complete inside a truncated
  uncompressed chunk; the bytes after that are lost.
* sqlite3: every committed transaction (``pneumatic-rig record`` commits once a second);
  sqlite rolls the unfinished one back when the file is opened.

:func:`recover_bag` turns such a directory into a complete bag again: MCAP is rewritten
(the original kept as ``<name>.mcap.unfinished``) with its summary and a ``metadata.yaml``;
sqlite3 gets the ``metadata.yaml`` rebuilt from its tables. That is what ``ros2 bag reindex
DIR`` does for a ROS user (it rebuilds ``metadata.yaml`` from the storage files), plus the
MCAP index, which rosbags needs and rosbag2 does not.
"""

from __future__ import annotations

import shutil
import sqlite3
import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

__all__ = [
    'McapScan',
    'RecoveryError',
    'RecoveryReport',
    'describe_unfinished',
    'find_storage_file',
    'is_unfinished',
    'recover_bag',
    'scan_mcap',
]

MAGIC = b'\x89MCAP0\r\n'
_OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE, _OP_CHUNK, _OP_FOOTER, _OP_DATA_END = (
    0x03,
    0x04,
    0x05,
    0x06,
    0x02,
    0x0F,
)
CUSTOM_RECOVERED = 'pneumatic_rig.recovered'


class RecoveryError(RuntimeError):
    """A directory that is not an unfinished bag, or a storage file that cannot be read."""


@dataclass
class McapScan:
    """What a lenient stream read of an MCAP file found.

    ``messages``: ``(channel_id, log_time_ns, data)`` in file order; ``complete``: the file
    has its footer; ``lost_bytes``: bytes at the end that form no complete record (a
    chunk cut short while it was written); ``partial_chunk_messages``: complete messages
    taken from that cut chunk (uncompressed chunks only).
    """

    path: Path
    schemas: dict[int, tuple[str, str, str]] = field(
        default_factory=dict
    )  # id -> (name, encoding, data)
    channels: dict[int, tuple[int, str, str, dict[str, str]]] = field(
        default_factory=dict
    )  # id -> (schema, topic, enc, metadata)
    messages: list[tuple[int, int, bytes]] = field(default_factory=list)
    complete: bool = False
    file_bytes: int = 0
    lost_bytes: int = 0
    partial_chunk_messages: int = 0

    def counts(self) -> dict[str, int]:
        """Topic -> number of messages."""
        out = {topic: 0 for _, topic, _, _ in self.channels.values()}
        for channel_id, _, _ in self.messages:
            topic = (
                self.channels[channel_id][1]
                if channel_id in self.channels
                else f'<channel {channel_id}>'
            )
            out[topic] = out.get(topic, 0) + 1
        return out

    def time_range_ns(self) -> tuple[int, int] | None:
        if not self.messages:
            return None
        times = [t for _, t, _ in self.messages]
        return min(times), max(times)


def _string(buf: memoryview, pos: int) -> tuple[str, int]:
    (n,) = struct.unpack_from('<I', buf, pos)
    end = pos + 4 + n
    if end > len(buf):
        raise IndexError
    return bytes(buf[pos + 4 : end]).decode(), end


def _records(buf: memoryview, scan: McapScan, *, in_chunk: bool) -> int:
    """Parse records of ``buf``; return the offset after the last complete one."""
    pos = 0
    size = len(buf)
    while pos + 9 <= size:
        op = buf[pos]
        (length,) = struct.unpack_from('<Q', buf, pos + 1)
        body_start = pos + 9
        end = body_start + length
        if end > size:
            if op == _OP_CHUNK and not in_chunk:
                _partial_chunk(buf[body_start:], scan)
            return pos
        body = buf[body_start:end]
        try:
            if op == _OP_SCHEMA:
                (sid,) = struct.unpack_from('<H', body, 0)
                name, p = _string(body, 2)
                encoding, p = _string(body, p)
                (n,) = struct.unpack_from('<I', body, p)
                scan.schemas[sid] = (name, encoding, bytes(body[p + 4 : p + 4 + n]).decode())
            elif op == _OP_CHANNEL:
                cid, sid = struct.unpack_from('<HH', body, 0)
                topic, p = _string(body, 4)
                encoding, p = _string(body, p)
                (n,) = struct.unpack_from('<I', body, p)
                p += 4
                stop = p + n
                metadata = {}
                while p < stop:
                    key, p = _string(body, p)
                    value, p = _string(body, p)
                    metadata[key] = value
                scan.channels[cid] = (sid, topic, encoding, metadata)
            elif op == _OP_MESSAGE:
                cid, _seq, log_time, _pub = struct.unpack_from('<HIQQ', body, 0)
                scan.messages.append((cid, log_time, bytes(body[22:])))
            elif op == _OP_CHUNK and not in_chunk:
                _chunk(body, scan)
            elif op == _OP_FOOTER:
                scan.complete = True
        except (struct.error, IndexError, UnicodeDecodeError):
            return pos
        pos = end
    return pos


def _chunk_header(body: memoryview) -> tuple[str, int, int]:
    """Compression, records length and records offset of a chunk body."""
    (_start, _end, _usize, _crc) = struct.unpack_from('<QQQI', body, 0)
    compression, p = _string(body, 28)
    (n,) = struct.unpack_from('<Q', body, p)
    return compression, n, p + 8


def _chunk(body: memoryview, scan: McapScan) -> None:
    compression, n, p = _chunk_header(body)
    data = bytes(body[p : p + n])
    if compression == 'zstd':
        try:
            from compression import zstd  # type: ignore[import-not-found]
        except ImportError:
            from backports import zstd  # type: ignore[no-redef]
        data = zstd.decompress(data)
    elif compression == 'lz4':
        import lz4.frame  # type: ignore[import-untyped]

        data = lz4.frame.decompress(data)
    elif compression:
        raise RecoveryError(f'{scan.path}: chunk compression {compression!r} not supported')
    _records(memoryview(data), scan, in_chunk=True)


def _partial_chunk(body: memoryview, scan: McapScan) -> None:
    """The complete records of a chunk cut short (uncompressed chunks only)."""
    try:
        compression, _n, p = _chunk_header(body)
    except (struct.error, IndexError, UnicodeDecodeError):
        return
    if compression:
        return
    before = len(scan.messages)
    _records(body[p:], scan, in_chunk=True)
    scan.partial_chunk_messages = len(scan.messages) - before


def scan_mcap(path: Path) -> McapScan:
    """Read the MCAP file ``path`` as a stream, keeping everything complete.

    See the module docstring.
    """
    path = Path(path)
    data = path.read_bytes()
    scan = McapScan(path=path, file_bytes=len(data))
    if not data.startswith(MAGIC):
        raise RecoveryError(f'{path}: not an MCAP file (no magic)')
    used = _records(memoryview(data)[len(MAGIC) :], scan, in_chunk=False) + len(MAGIC)
    scan.lost_bytes = 0 if scan.complete else len(data) - used
    return scan


def find_storage_file(bag: Path) -> Path:
    """The one ``.mcap`` or ``.db3`` file of the bag directory ``bag``."""
    files = sorted(p for p in Path(bag).iterdir() if p.suffix in ('.mcap', '.db3'))
    if len(files) != 1:
        raise RecoveryError(
            f'{bag}: expected one .mcap or .db3 storage file, '
            f'found {[p.name for p in files] or "none"}'
        )
    return files[0]


def is_unfinished(bag: Path) -> bool:
    """A bag directory with a storage file, no ``metadata.yaml``: a recording not closed."""
    bag = Path(bag)
    if not bag.is_dir() or (bag / 'metadata.yaml').exists():
        return False
    return any(p.suffix in ('.mcap', '.db3') for p in bag.iterdir())


@dataclass
class RecoveryReport:
    """What :func:`recover_bag` did: messages per topic, time range [ns], bytes lost at the end."""

    bag: Path
    storage: str
    counts: dict[str, int]
    time_range_ns: tuple[int, int] | None
    lost_bytes: int = 0
    partial_chunk_messages: int = 0
    backup: Path | None = None

    @property
    def message_count(self) -> int:
        return sum(self.counts.values())

    def summary(self) -> str:
        span = ''
        if self.time_range_ns:
            span = f', {(self.time_range_ns[1] - self.time_range_ns[0]) * 1e-9:.3f} s of log time'
        lines = [
            f'{self.bag}: recovered {self.message_count} messages on {len(self.counts)} topics'
            f'{span} ({self.storage})'
        ]
        if self.lost_bytes > 0:
            lines.append(
                f'  the last {self.lost_bytes} bytes of the file were a record cut short '
                f'({self.partial_chunk_messages} complete messages taken from it, the rest lost)'
            )
        if self.backup is not None:
            lines.append(f'  the unfinished file is kept as {self.backup}')
        return '\n'.join(lines)


def _rihs01(msgtype: str, msgdef: str) -> str:
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    if msgtype not in store.fielddefs:
        store.register(get_types_from_msg(msgdef, msgtype))
    return store.hash_rihs01(msgtype)


def _recover_mcap(bag: Path, storage_file: Path) -> RecoveryReport:
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.rosbag2.metadata import parse_qos

    scan = scan_mcap(storage_file)
    work = bag.parent / f'.{bag.name}.recovering'
    if work.exists():
        shutil.rmtree(work)
    work.mkdir()
    target = work / bag.name
    writer = Writer(target, version=8, storage_plugin=StoragePlugin.MCAP)
    writer.set_custom_data(CUSTOM_RECOVERED, 'rebuilt from an unfinished recording')
    writer.open()
    connections: dict[int, Any] = {}
    try:
        for cid, (sid, topic, encoding, metadata) in sorted(scan.channels.items()):
            name, _enc, msgdef = scan.schemas.get(sid, ('', '', ''))
            if not name:
                continue
            qos = parse_qos(metadata.get('offered_qos_profiles', '') or [])
            connections[cid] = writer.add_connection(
                topic,
                name,
                msgdef=msgdef,
                rihs01=_rihs01(name, msgdef),
                serialization_format=encoding or 'cdr',
                offered_qos_profiles=qos,
            )
        for cid, t_ns, data in sorted(scan.messages, key=lambda m: m[1]):
            connection = connections.get(cid)
            if connection is not None:
                writer.write(connection, t_ns, data)
        writer.close()
    except BaseException:
        writer.abort()
        shutil.rmtree(work, ignore_errors=True)
        raise
    backup = storage_file.with_name(storage_file.name + '.unfinished')
    storage_file.rename(backup)
    new_file = target / f'{bag.name}.mcap'
    new_file.rename(bag / new_file.name)
    (target / 'metadata.yaml').rename(bag / 'metadata.yaml')
    shutil.rmtree(work, ignore_errors=True)
    counts = {
        scan.channels[c][1]: n
        for c, n in ((c, sum(1 for m in scan.messages if m[0] == c)) for c in connections)
    }
    return RecoveryReport(
        bag=bag,
        storage='mcap',
        counts=counts,
        time_range_ns=scan.time_range_ns(),
        lost_bytes=scan.lost_bytes,
        partial_chunk_messages=scan.partial_chunk_messages,
        backup=backup,
    )


def _recover_sqlite3(bag: Path, storage_file: Path) -> RecoveryReport:
    import yaml

    try:
        db = sqlite3.connect(str(storage_file))  # rolls an unfinished transaction back
        try:
            topics = db.execute(
                'SELECT id, name, type, serialization_format, offered_qos_profiles, '
                'type_description_hash FROM topics ORDER BY id'
            ).fetchall()
            counts = dict(
                db.execute('SELECT topic_id, COUNT(*) FROM messages GROUP BY topic_id').fetchall()
            )
            first, last = db.execute(
                'SELECT MIN(timestamp), MAX(timestamp) FROM messages'
            ).fetchone()
        finally:
            db.close()
    except sqlite3.DatabaseError as error:
        raise RecoveryError(
            f'{storage_file}: cannot read as a rosbag2 sqlite3 file: {error}'
        ) from None
    total = sum(counts.values())
    start = first if first is not None else 0
    duration = (last - first) if first is not None else 0
    info = {
        'version': 8,
        'storage_identifier': 'sqlite3',
        'relative_file_paths': [storage_file.name],
        'duration': {'nanoseconds': duration},
        'starting_time': {'nanoseconds_since_epoch': start},
        'message_count': total,
        'topics_with_message_count': [
            {
                'topic_metadata': {
                    'name': name,
                    'type': msgtype,
                    'serialization_format': fmt,
                    'offered_qos_profiles': qos,
                    'type_description_hash': digest,
                },
                'message_count': counts.get(tid, 0),
            }
            for tid, name, msgtype, fmt, qos, digest in topics
        ],
        'compression_format': '',
        'compression_mode': '',
        'files': [
            {
                'path': storage_file.name,
                'starting_time': {'nanoseconds_since_epoch': start},
                'duration': {'nanoseconds': duration},
                'message_count': total,
            }
        ],
        'custom_data': {CUSTOM_RECOVERED: 'rebuilt from an unfinished recording'},
        'ros_distro': 'rosbags',
    }
    tmp = bag / 'metadata.yaml.tmp'
    tmp.write_text(
        yaml.safe_dump({'rosbag2_bagfile_information': info}, sort_keys=False), encoding='utf-8'
    )
    tmp.replace(bag / 'metadata.yaml')
    return RecoveryReport(
        bag=bag,
        storage='sqlite3',
        counts={name: counts.get(tid, 0) for tid, name, *_ in topics},
        time_range_ns=(first, last) if first is not None else None,
    )


def recover_bag(bag: Path) -> RecoveryReport:
    """Make the unfinished bag directory ``bag`` a complete bag (see the module docstring).

    Raises:
        RecoveryError: ``bag`` is complete already, or holds no single storage file.
    """
    bag = Path(bag)
    if not bag.is_dir():
        raise RecoveryError(f'{bag}: no such bag directory')
    if (bag / 'metadata.yaml').exists():
        raise RecoveryError(f'{bag}: has a metadata.yaml: the bag is complete, nothing to recover')
    storage_file = find_storage_file(bag)
    if storage_file.suffix == '.mcap':
        return _recover_mcap(bag, storage_file)
    return _recover_sqlite3(bag, storage_file)


def describe_unfinished(bag: Path) -> str:
    """One paragraph on an unfinished bag: what is readable now and how to recover it."""
    bag = Path(bag)
    storage_file = find_storage_file(bag)
    if storage_file.suffix == '.mcap':
        scan = scan_mcap(storage_file)
        counts = scan.counts()
        span = scan.time_range_ns()
        length = f' over {(span[1] - span[0]) * 1e-9:.3f} s' if span else ''
        text = (
            f'{bag} is an unfinished recording (no metadata.yaml, MCAP without its summary): '
            f'{sum(counts.values())} messages on {len(counts)} topics{length} are readable'
        )
        if scan.lost_bytes:
            text += f'; the last {scan.lost_bytes} bytes are a record cut short'
    else:
        text = (
            f'{bag} is an unfinished recording '
            '(no metadata.yaml; sqlite3 keeps what was committed)'
        )
    return (
        text + f'. Recover it with: pneumatic-rig record --recover {bag}   '
        f'(ROS 2: ros2 bag reindex {bag})'
    )
