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
MCAP index, which rosbags needs and rosbag2 does not. With ``out``, the complete bag is
written to a new directory instead and the unfinished one is left as it is: the way out
when the bag's disk is full (recovering in place needs about the bag's size again beside
it), which :func:`recover_bag` then says, with what is readable.
"""

from __future__ import annotations

import errno
import re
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
    'is_disk_full',
    'is_unfinished',
    'readable',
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


#: sqlite's result code for "database or disk is full"
_SQLITE_FULL = 13


class RecoveryError(RuntimeError):
    """A directory that is not an unfinished bag, a storage file that cannot be read, or no
    room to write the recovered bag."""


def is_disk_full(error: BaseException) -> bool:
    """``error`` says the disk (or the quota) is full: ``ENOSPC``/``EDQUOT``, sqlite's FULL."""
    if isinstance(error, OSError):
        return error.errno in (errno.ENOSPC, errno.EDQUOT)
    if isinstance(error, sqlite3.Error):
        code = getattr(error, 'sqlite_errorcode', None)  # Python >= 3.11
        return code == _SQLITE_FULL or 'disk is full' in str(error)
    return False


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
    """What :func:`recover_bag` did: messages per topic, time range [ns], bytes lost at the end.

    ``bag``: the complete bag; ``source``: the unfinished one it came from, if elsewhere.
    """

    bag: Path
    storage: str
    counts: dict[str, int]
    time_range_ns: tuple[int, int] | None
    lost_bytes: int = 0
    partial_chunk_messages: int = 0
    backup: Path | None = None
    source: Path | None = None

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
        if self.source is not None:
            lines.append(f'  from the unfinished bag {self.source}, left as it was')
        return '\n'.join(lines)


def _rihs01(msgtype: str, msgdef: str) -> str:
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    if msgtype not in store.fielddefs:
        store.register(get_types_from_msg(msgdef, msgtype))
    return store.hash_rihs01(msgtype)


def _recover_mcap(bag: Path, storage_file: Path, out: Path | None) -> RecoveryReport:
    from rosbags.rosbag2 import StoragePlugin
    from rosbags.rosbag2.metadata import parse_qos

    from pneumatic_rig.analysis.bag import BagWriter

    scan = scan_mcap(storage_file)
    if out is None:  # beside the bag first, then moved in: the bag is never half rewritten
        work = bag.parent / f'.{bag.name}.recovering'
        if work.exists():
            shutil.rmtree(work)
        work.mkdir()
        target = work / bag.name
    else:
        work = target = out
    writer = BagWriter(target, storage_plugin=StoragePlugin.MCAP)  # as our bags: Jazzy's v9
    writer.set_custom_data(CUSTOM_RECOVERED, 'rebuilt from an unfinished recording')
    connections: dict[int, Any] = {}
    try:
        writer.open()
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
        try:
            writer.abort()
        except OSError:  # the disk is full: closing the file cannot write its buffer either
            pass
        shutil.rmtree(work, ignore_errors=True)
        raise
    counts = {
        scan.channels[c][1]: n
        for c, n in ((c, sum(1 for m in scan.messages if m[0] == c)) for c in connections)
    }
    report = RecoveryReport(
        bag=bag if out is None else out,
        storage='mcap',
        counts=counts,
        time_range_ns=scan.time_range_ns(),
        lost_bytes=scan.lost_bytes,
        partial_chunk_messages=scan.partial_chunk_messages,
        source=None if out is None else bag,
    )
    if out is not None:
        return report
    backup = storage_file.with_name(storage_file.name + '.unfinished')
    storage_file.rename(backup)
    new_file = target / f'{bag.name}.mcap'
    new_file.rename(bag / new_file.name)
    (target / 'metadata.yaml').rename(bag / 'metadata.yaml')
    shutil.rmtree(work, ignore_errors=True)
    report.backup = backup
    return report


def _recover_sqlite3(bag: Path, storage_file: Path, out: Path | None) -> RecoveryReport:
    import yaml

    target_dir = bag if out is None else out
    if out is not None:
        out.mkdir(parents=True)
    try:
        db = sqlite3.connect(str(storage_file))  # rolls an unfinished transaction back
        try:
            if out is not None:  # a consistent copy (what was committed), then read that
                copy = sqlite3.connect(str(out / f'{out.name}.db3'))
                try:
                    db.backup(copy)
                finally:
                    copy.close()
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
        if out is not None:
            shutil.rmtree(out, ignore_errors=True)
        if is_disk_full(error):
            raise
        raise RecoveryError(
            f'{storage_file}: cannot read as a rosbag2 sqlite3 file: {error}'
        ) from None
    file_name = storage_file.name if out is None else f'{out.name}.db3'
    total = sum(counts.values())
    start = first if first is not None else 0
    duration = (last - first) if first is not None else 0
    from pneumatic_rig.analysis.bag import ROS_DISTRO

    info = {
        'version': 8,
        'storage_identifier': 'sqlite3',
        'relative_file_paths': [file_name],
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
                'path': file_name,
                'starting_time': {'nanoseconds_since_epoch': start},
                'duration': {'nanoseconds': duration},
                'message_count': total,
            }
        ],
        'custom_data': {CUSTOM_RECOVERED: 'rebuilt from an unfinished recording'},
        # version 8 keeps the QoS profiles as the storage holds them (a YAML string); Jazzy's
        # rosbag2 reads version 8
        'ros_distro': ROS_DISTRO,
    }
    tmp = target_dir / 'metadata.yaml.tmp'
    try:
        tmp.write_text(
            yaml.safe_dump({'rosbag2_bagfile_information': info}, sort_keys=False),
            encoding='utf-8',
        )
    except OSError:
        tmp.unlink(missing_ok=True)
        if out is not None:
            shutil.rmtree(out, ignore_errors=True)
        raise
    tmp.replace(target_dir / 'metadata.yaml')
    return RecoveryReport(
        bag=target_dir,
        storage='sqlite3',
        counts={name: counts.get(tid, 0) for tid, name, *_ in topics},
        time_range_ns=(first, last) if first is not None else None,
        source=None if out is None else bag,
    )


def recover_bag(bag: Path, out: Path | None = None) -> RecoveryReport:
    """Make the unfinished bag directory ``bag`` a complete bag (see the module docstring).

    ``out``: write the complete bag there (a new directory) and leave ``bag`` as it is.

    Raises:
        RecoveryError: ``bag`` is complete already, or holds no single storage file; ``out``
            exists; or the disk is full (the message says what is readable, how much room the
            recovery needs and how to recover onto another disk).
    """
    bag = Path(bag)
    if not bag.is_dir():
        raise RecoveryError(f'{bag}: no such bag directory')
    if (bag / 'metadata.yaml').exists():
        raise RecoveryError(f'{bag}: has a metadata.yaml: the bag is complete, nothing to recover')
    storage_file = find_storage_file(bag)
    if out is not None:
        out = Path(out)
        if out.exists():
            raise RecoveryError(
                f'{out}: exists; --out takes a new directory for the recovered bag'
            )
    recover = _recover_mcap if storage_file.suffix == '.mcap' else _recover_sqlite3
    try:
        return recover(bag, storage_file, out)
    except (OSError, sqlite3.Error) as error:
        if not is_disk_full(error):
            raise
        raise RecoveryError(_no_room(bag, storage_file, out, error)) from None


def _no_room(bag: Path, storage_file: Path, out: Path | None, error: BaseException) -> str:
    size = storage_file.stat().st_size
    where = f'beside it in {bag.parent}' if out is None else f'in {out}'
    return (
        f'{bag}: no space left on the disk to write the recovered bag {where} '
        f'({getattr(error, "strerror", None) or error}); {bag} is unchanged: '
        f'{readable(bag)}. The recovery needs about {_size(size)} free: free some space, or '
        f'recover it onto another disk: pneumatic-rig record --recover {bag} '
        f'--out OTHER_DISK/{bag.name}'
    )


def _size(n_bytes: int) -> str:
    for unit, scale in (('GB', 1e9), ('MB', 1e6), ('kB', 1e3)):
        if n_bytes >= scale:
            return f'{n_bytes / scale:.1f} {unit}'
    return f'{n_bytes} bytes'


def readable(bag: Path, *, scan: McapScan | None = None) -> str:
    """What the unfinished bag ``bag`` holds that can be read, e.g. ``'1200 messages on 11
    topics over 1.100 s are readable'`` (MCAP: a stream read, or ``scan`` if given; sqlite3:
    what was committed)."""
    storage_file = find_storage_file(Path(bag))
    if storage_file.suffix == '.mcap':
        scan = scan or scan_mcap(storage_file)
        counts = scan.counts()
        span = scan.time_range_ns()
        total, topics = sum(counts.values()), len(counts)
    else:
        try:  # read only: what was committed (an unfinished transaction is not seen)
            db = sqlite3.connect(f'{storage_file.resolve().as_uri()}?mode=ro', uri=True)
            try:
                total, first, last = db.execute(
                    'SELECT COUNT(*), MIN(timestamp), MAX(timestamp) FROM messages'
                ).fetchone()
                (topics,) = db.execute('SELECT COUNT(*) FROM topics').fetchone()
            finally:
                db.close()
        except sqlite3.Error:
            return 'what was committed is readable (sqlite3)'
        span = (first, last) if first is not None else None
    length = f' over {(span[1] - span[0]) * 1e-9:.3f} s' if span else ''
    on_topics = f'{topics} topic' + ('s' if topics != 1 else '')
    return f'{total} messages on {on_topics}{length} are readable'


def describe_unfinished(bag: Path) -> str:
    """One paragraph on an unfinished bag: what is readable now and how to recover it."""
    bag = Path(bag)
    storage_file = find_storage_file(bag)
    if storage_file.suffix == '.mcap':
        scan = scan_mcap(storage_file)
        text = (
            f'{bag} is an unfinished recording (no metadata.yaml, MCAP without its summary): '
            f'{readable(bag, scan=scan)}'
        )
        if scan.lost_bytes:
            text += f'; the last {scan.lost_bytes} bytes are a record cut short'
    else:
        text = (
            f'{bag} is an unfinished recording '
            f'(no metadata.yaml; sqlite3 keeps what was committed): {readable(bag)}'
        )
    # rosbag2's reindexer finds only storage files named <anything>_<number>.<extension>
    if re.fullmatch(r'.+_\d+', storage_file.stem):  # so named (ros2 bag record's own)
        reindex = f'ros2 bag reindex {bag}'
    else:
        rosbag2_name = f'{storage_file.stem}_0{storage_file.suffix}'
        reindex = f'rename {storage_file.name} to {rosbag2_name}, then ros2 bag reindex {bag}'
    return (
        text + f'. Recover it with: pneumatic-rig record --recover {bag}   '
        f'(or into a new directory: --out DIR; ROS 2: {reindex})'
    )
