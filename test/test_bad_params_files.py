"""Issue 13: every bad parameter, rig or scenario file is one line naming it; start-up stays
interruptible; a full disk while recording names the bag and the way out; the documented
recipe for a killed bag reads it.

* Nodes (``python -m pneumatic_rig.nodes.<node> --ros-args --params-file F``, as
  ``ros2 run`` starts them): a binary file, a list where a mapping goes, a file beyond the
  size or parameter limits is one FATAL line naming the file, exit status 2.
* The ROS-less readers (``pneumatic-rig simulate SCENARIO``): the same for a scenario or the
  rig file it names: one ``error:`` line, exit status 2.
* SIGINT during start-up (the params-file pre-check, then ``rclpy.init``) ends the node with
  one line. The start-up is held in either step by giving it a FIFO as its params file: the
  pre-check blocks reading it until this test writes it; rcl then opens it again and blocks
  until a writer comes.
* ``pneumatic-rig record`` on a disk that fills (the bag's file object refuses writes beyond
  a byte budget with ``ENOSPC``, as a full file system does), and ``--recover`` in place on a
  full disk: one line with the bag, what is readable and ``--recover BAG --out DIR``.
* The ``NonSeekingReader`` snippet of docs/RECORDING.md, taken from the file and run as it
  is written, against a killed recording.
"""

from __future__ import annotations

import ast
import contextlib
import errno
import fcntl
import io
import os
import random
import re
import shutil
import signal
import struct
import subprocess
import sys
import termios
import textwrap
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
from pneumatic_rig.analysis.bag_recovery import is_unfinished, scan_mcap
from pneumatic_rig.configuration.rig_file import MAX_FILE_BYTES, MAX_PARAMETERS
from rosbags.rosbag2 import Reader, StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

ROOT = Path(__file__).resolve().parents[1]
LASHIP = ROOT / 'config' / 'laship.yaml'
RECORDING_MD = ROOT / 'docs' / 'RECORDING.md'
WAIT_S = 60.0  # generous: a loaded 2-core machine; nothing here measures time


def _random_bytes() -> bytes:
    data = random.Random(13).randbytes(4096)
    with pytest.raises(UnicodeDecodeError):
        data.decode('utf-8')
    return data


def _laship_with_load_as_list() -> str:
    """laship.yaml with the plant's group ``load:`` (a mapping) written as ``load: [1, 2]``."""
    text, n = re.subn(
        r'^    load:.*\n(?:      .*\n)+',
        '    load: [1, 2]\n',
        LASHIP.read_text(),
        count=1,
        flags=re.M,
    )
    assert n == 1
    return text


def _many_parameters(count: int) -> str:
    return '/**:\n  ros__parameters:\n' + ''.join(f'    p{k}: {k}.5\n' for k in range(count))


# --------------------------------------------------------------------- nodes: one FATAL line


def _node(node: str, params_file: Path, domain: int) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, '-m', f'pneumatic_rig.nodes.{node}', '--ros-args', '--params-file']
        + [str(params_file)],
        capture_output=True,
        text=True,
        timeout=WAIT_S,
        env={**os.environ, 'ROS_DOMAIN_ID': str(domain)},
        stdin=subprocess.DEVNULL,
    )


NODE_CASES = {
    'binary': ('controller', _random_bytes, ['not a text file', 'not UTF-8']),
    'node_as_list': (
        'controller',
        lambda: 'plant_simulator: [1, 2]\n',
        ['plant_simulator: expected a mapping with ros__parameters, got a list'],
    ),
    'ros__parameters_as_list': (
        'controller',
        lambda: 'controller:\n  ros__parameters: [a]\n',
        ['controller.ros__parameters: expected a mapping of parameters, got a list'],
    ),
    # before: "load.moving_mass_kg: missing (required)"
    'group_as_list': (
        'plant_simulator',
        _laship_with_load_as_list,
        ['load: expected a mapping of the load.* parameters, got a list'],
    ),
    # before: accepted, and the node started
    'too_large': (
        'controller',
        lambda: LASHIP.read_text() + '#' * MAX_FILE_BYTES + '\n',
        ['larger than the 1 MiB'],
    ),
    'too_many_parameters': (
        'controller',
        lambda: _many_parameters(MAX_PARAMETERS + 1),
        [f'{MAX_PARAMETERS + 1} parameters, more than the {MAX_PARAMETERS}'],
    ),
}


@pytest.mark.parametrize('case', list(NODE_CASES))
def test_a_bad_params_file_is_one_fatal_line_naming_it_and_exit_2(
    tmp_path: Path, ros_domain_id: int, case: str
) -> None:
    node, content, needles = NODE_CASES[case]
    path = tmp_path / 'params.yaml'
    data = content()
    path.write_bytes(data if isinstance(data, bytes) else data.encode())
    proc = _node(node, path, ros_domain_id)
    text = proc.stdout + proc.stderr
    assert proc.returncode == 2, text
    assert 'Traceback' not in text and '[ERROR]' not in text, text
    assert len(text.strip().splitlines()) == 1, text
    fatal = text.strip()
    assert '[FATAL]' in fatal and f'cannot start: {path}: ' in fatal, fatal
    for needle in needles:
        assert needle in fatal, fatal


def test_the_limits_leave_room_for_many_rigs(tmp_path: Path) -> None:
    """The params file of one rig is far below both limits (about 90 rigs fit in one file)."""
    import yaml
    from pneumatic_rig.configuration.params_file import node_parameters, write_params_file
    from pneumatic_rig.configuration.rig_file import count_parameters
    from pneumatic_rig.configuration.scenario import load_scenario

    for name in ('laship_step_10mm_valve_b_stuck_closed', 'ipa_step'):
        path = write_params_file(tmp_path / f'{name}.yaml', node_parameters(load_scenario(name)))
        count = count_parameters(yaml.safe_load(path.read_text()))
        assert 50 * count < MAX_PARAMETERS and 50 * path.stat().st_size < MAX_FILE_BYTES, (
            count,
            path.stat().st_size,
        )


# ------------------------------------------------------ ROS-less readers: one line, exit 2

SCENARIO = (
    'scenario:\n'
    '  rig: {rig}\n'
    '  duration_s: 0.5\n'
    '  mode: position\n'
    '  reference: {{kind: step, initial_value: 0.07, final_value: 0.08, step_time_s: 0.2}}\n'
)

#: case -> (scenario text or bytes, rig text or bytes or None (laship), where, needles)
SCENARIO_CASES = {
    'binary_scenario': (_random_bytes, None, 'scenario', ['<file>: not a text file']),
    'binary_rig': (None, _random_bytes, 'rig', ['<file>: not a text file']),
    'overrides_as_list': (
        lambda: SCENARIO.format(rig='rig.yaml') + '  overrides: [x]\n',
        None,
        'scenario',
        ['scenario.overrides: expected a mapping of node names to parameters, got a list'],
    ),
    'override_group_as_list': (
        lambda: SCENARIO.format(rig='rig.yaml') + '  overrides:\n    controller: {pid: [1]}\n',
        None,
        'scenario',
        ['scenario.overrides.controller.pid: expected a mapping of the pid.* parameters, got'],
    ),
    'node_as_list': (
        None,
        lambda: LASHIP.read_text() + '\nvalve_driver: [1, 2]\n',
        'rig',
        ['valve_driver: expected a mapping with one key, ros__parameters, got a list'],
    ),
    'ros__parameters_as_list': (
        None,
        lambda: LASHIP.read_text() + '\ncontroller:\n  ros__parameters: [a]\n',
        'rig',
        ['controller.ros__parameters: expected a mapping of parameters, got a list'],
    ),
    'group_as_list': (
        None,
        _laship_with_load_as_list,
        'rig',
        ['plant_simulator.load: expected a mapping of the load.* parameters, got a list'],
    ),
    'too_large_rig': (
        None,
        lambda: LASHIP.read_text() + '#' * MAX_FILE_BYTES + '\n',
        'rig',
        ['<file>: ', 'larger than the 1 MiB'],
    ),
    'too_many_parameters': (
        None,
        lambda: LASHIP.read_text().replace(
            '/**:\n  ros__parameters:\n',
            '/**:\n  ros__parameters:\n'
            + ''.join(f'    p{k}: 1\n' for k in range(MAX_PARAMETERS)),
            1,
        ),
        'rig',
        ['parameters, more than the 10000'],
    ),
}


@pytest.mark.parametrize('case', list(SCENARIO_CASES))
def test_a_bad_scenario_or_rig_file_is_one_error_line_naming_it_and_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], case: str
) -> None:
    from pneumatic_rig.cli.main import main

    scenario_text, rig_text, where, needles = SCENARIO_CASES[case]
    files = {'scenario': tmp_path / 'scenario.yaml', 'rig': tmp_path / 'rig.yaml'}
    for path, content in (
        (files['scenario'], scenario_text or (lambda: SCENARIO.format(rig='rig.yaml'))),
        (files['rig'], rig_text or LASHIP.read_text),
    ):
        data = content()
        path.write_bytes(data if isinstance(data, bytes) else data.encode())
    out = tmp_path / 'out'
    assert main(['simulate', str(files['scenario']), '--out', str(out), '--quiet']) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert err[0].startswith(f'error: {files[where]}'), err[0]
    for needle in needles:
        assert needle in err[0], err[0]
    assert not out.exists()


# ------------------------------------------------------------- SIGINT while a node starts


def _fifo_has_a_reader(fifo: Path) -> int | None:
    """A write end of ``fifo`` if a process has it open for reading (or is opening it)."""
    try:
        return os.open(fifo, os.O_WRONLY | os.O_NONBLOCK)
    except OSError as error:
        if error.errno != errno.ENXIO:
            raise
        return None


def _holds_open(pid: int, path: Path) -> bool:
    for fd in os.listdir(f'/proc/{pid}/fd'):
        with contextlib.suppress(OSError):
            if os.readlink(f'/proc/{pid}/fd/{fd}') == str(path):
                return True
    return False


def _wait(condition, proc: subprocess.Popen[bytes], what: str):  # noqa: ANN001, ANN202
    deadline = time.monotonic() + WAIT_S
    while True:
        value = condition()
        if value:
            return value
        assert proc.poll() is None, proc.communicate()[0].decode()
        assert time.monotonic() < deadline, f'not {what} within {WAIT_S} s'
        time.sleep(0.005)


@pytest.fixture
def starting_node(tmp_path: Path, ros_domain_id: int) -> Iterator[tuple[subprocess.Popen, Path]]:
    """A controller process whose params file is a FIFO (its start-up waits for this test)."""
    fifo = tmp_path / 'params.yaml'
    os.mkfifo(fifo)
    proc = subprocess.Popen(
        [sys.executable, '-m', 'pneumatic_rig.nodes.controller', '--ros-args', '--params-file']
        + [str(fifo)],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        stdin=subprocess.DEVNULL,
        env={**os.environ, 'ROS_DOMAIN_ID': str(ros_domain_id)},
    )
    yield proc, fifo
    if proc.poll() is None:
        proc.kill()
        proc.communicate()


def _interrupt_then_feed(proc: subprocess.Popen[bytes], writer: int) -> tuple[int, list[str]]:
    """SIGINT, then the file's content and its end through ``writer``; the output lines.

    The file comes after the signal: a SIGINT that lands between two system calls (not in
    the blocked read, which it would interrupt) acts when the read returns, as it would
    after reading a regular file.
    """
    proc.send_signal(signal.SIGINT)
    os.set_blocking(writer, True)
    with contextlib.suppress(BrokenPipeError):  # the reader gave up (its read interrupted)
        os.write(writer, LASHIP.read_bytes())
    os.close(writer)
    out, _ = proc.communicate(timeout=WAIT_S)  # ends: no bound but the generous timeout
    return proc.returncode, out.decode().strip().splitlines()


def _one_interrupted_line(status: int, lines: list[str]) -> None:
    text = '\n'.join(lines)
    assert status == 130, text
    assert 'Traceback' not in text and 'KeyboardInterrupt' not in text and 'FATAL' not in text
    ours = [line for line in lines if '[controller]' in line]
    assert len(ours) == 1 and 'interrupted by SIGINT while starting: not started' in ours[0], text


def test_sigint_while_the_params_file_is_read_ends_the_node_with_one_line(
    starting_node: tuple[subprocess.Popen, Path],
) -> None:
    proc, fifo = starting_node
    writer = _wait(lambda: _fifo_has_a_reader(fifo), proc, 'reading the params file')
    # the pre-check has the FIFO open and waits for its content
    _one_interrupted_line(*_interrupt_then_feed(proc, writer))


def test_sigint_while_rcl_reads_the_params_file_ends_the_node_with_one_line(
    starting_node: tuple[subprocess.Popen, Path],
) -> None:
    """rcl's parser holds the GIL: a SIGINT while it runs acts as soon as it returns.

    If the signal interrupts rcl's read of the FIFO, rcl fails at once instead (and logs its
    own "[rcl]: Failed to parse global arguments"); the one line is the same.
    """
    proc, fifo = starting_node
    writer = _wait(lambda: _fifo_has_a_reader(fifo), proc, 'reading the params file')
    os.set_blocking(writer, True)
    os.write(writer, LASHIP.read_bytes())  # the pre-check reads a good rig file ...

    def unread() -> int:
        buf = bytearray(4)
        fcntl.ioctl(writer, termios.FIONREAD, buf)
        return struct.unpack('i', buf)[0]

    _wait(lambda: unread() == 0, proc, 'read by the pre-check')
    assert _holds_open(proc.pid, fifo)
    os.close(writer)  # ... to its end, and closes it; then rcl opens it again and waits
    writer = _wait(
        lambda: not _holds_open(proc.pid, fifo) and _fifo_has_a_reader(fifo),
        proc,
        'opened by rcl',
    )
    status, lines = _interrupt_then_feed(proc, writer)
    _one_interrupted_line(status, [line for line in lines if '[rcl]' not in line])


# ------------------------------------------------------------- killed bags and a full disk

FLOAT64 = 'std_msgs/msg/Float64'


def _killed_recording(bag: Path, *, flushes: int = 3, per_flush: int = 40) -> dict[str, int]:
    """An MCAP bag as a SIGKILL leaves it: flushed as the recorder flushes, never closed.

    Returns the messages per topic that reached the file (those up to the last flush).
    """
    store = get_typestore(Stores.ROS2_JAZZY)
    cls = store.types[FLOAT64]
    work = bag.parent / f'{bag.name}.writing'
    writer = Writer(work, version=8, storage_plugin=StoragePlugin.MCAP)
    writer.open()
    topics = ('/setpoint', '/control_effort')
    connections = [writer.add_connection(t, FLOAT64, typestore=store) for t in topics]
    t_ns = 1_000_000_000
    for _ in range(flushes):
        for k in range(per_flush):
            for connection in connections:
                data = store.serialize_cdr(cls(data=float(k)), FLOAT64)
                writer.write(connection, t_ns, data)
                t_ns += 1_000_000
        writer.storage.close_chunk()  # what Recorder.flush does
        writer.storage.bio.flush()
    for connection in connections:  # after the last flush: in memory, lost at the kill
        writer.write(connection, t_ns, store.serialize_cdr(cls(data=-1.0), FLOAT64))
    bag.mkdir(parents=True)
    shutil.copyfile(work / f'{work.name}.mcap', bag / f'{bag.name}.mcap')  # the file at the kill
    writer.abort()
    shutil.rmtree(work)
    return {topic: flushes * per_flush for topic in topics}


def _recording_md_snippet() -> str:
    blocks = re.findall(r'^( *)```python\n(.*?)^\1```$', RECORDING_MD.read_text(), re.M | re.S)
    snippets = [textwrap.dedent(code) for _, code in blocks if 'NonSeekingReader' in code]
    assert len(snippets) == 1, f'one python block with NonSeekingReader in {RECORDING_MD}'
    return snippets[0]


def test_the_documented_stream_read_of_a_killed_bag_reads_every_flushed_message(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    snippet = _recording_md_snippet()
    expected = _killed_recording(tmp_path / 'out' / 'run1')
    assert is_unfinished(tmp_path / 'out' / 'run1')
    monkeypatch.chdir(tmp_path)  # the snippet reads out/run1/run1.mcap
    exec(compile(snippet, str(RECORDING_MD), 'exec'), {'__name__': '__recipe__'})
    printed = ast.literal_eval(capsys.readouterr().out.strip().splitlines()[-1])
    assert printed == expected == scan_mcap(tmp_path / 'out' / 'run1' / 'run1.mcap').counts()


class _SmallDisk(io.RawIOBase):
    """A file on a disk with ``room`` bytes left: writes beyond it fail with ``ENOSPC``."""

    def __init__(self, path: Path, room: int) -> None:
        self._fd = os.open(path, os.O_WRONLY)
        os.lseek(self._fd, 0, os.SEEK_END)
        self.room = room

    def writable(self) -> bool:
        return True

    def seekable(self) -> bool:
        return True

    def seek(self, offset: int, whence: int = os.SEEK_SET) -> int:
        return os.lseek(self._fd, offset, whence)

    def write(self, data: bytes) -> int:  # type: ignore[override]
        if self.room <= 0:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        written = os.write(self._fd, bytes(data)[: self.room])
        self.room -= written
        return written

    def close(self) -> None:
        if not self.closed:
            os.close(self._fd)
        super().close()


def _record_on_a_small_disk(script: Path, room: int, argv: list[str]) -> Path:
    """A script running ``pneumatic-rig ARGV`` with its MCAP files on a disk ``room`` from full."""
    import inspect

    script.write_text(
        'import errno, io, os, sys\n'
        'from pathlib import Path\n'
        'from rosbags.rosbag2 import storage_mcap\n\n'
        + inspect.getsource(_SmallDisk)
        + f"""
_init = storage_mcap.McapWriter.__init__


def _on_small_disk(self, path, compression):
    _init(self, path, compression)
    self.bio.flush()
    self.bio.close()
    self.bio = io.BufferedWriter(_SmallDisk(self.path, {room}))


storage_mcap.McapWriter.__init__ = _on_small_disk

from pneumatic_rig.cli.main import main

sys.exit(main({argv!r}))
"""
    )
    return script


@pytest.fixture
def small_disk(monkeypatch: pytest.MonkeyPatch) -> Callable[[int], None]:
    """``small_disk(room)``: MCAP files written from now on have ``room`` bytes of disk."""
    from rosbags.rosbag2 import storage_mcap

    init = storage_mcap.McapWriter.__init__

    def make(room: int) -> None:
        def on_small_disk(self, path, compression) -> None:  # noqa: ANN001
            init(self, path, compression)
            self.bio.flush()
            self.bio.close()
            self.bio = io.BufferedWriter(_SmallDisk(self.path, room))

        monkeypatch.setattr(storage_mcap.McapWriter, '__init__', on_small_disk)

    return make


def test_recover_in_place_on_a_full_disk_says_what_is_readable_and_recovers_with_out(
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    small_disk: Callable[[int], None],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    from pneumatic_rig.cli.main import main

    bag = tmp_path / 'run1'
    expected = _killed_recording(bag)
    before = sorted((p.name, p.read_bytes()) for p in bag.iterdir())
    small_disk(200)  # the rewritten MCAP needs about the bag's size again beside it
    assert main(['record', '--recover', str(bag)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    line = err[0]
    assert line.startswith(f'error: {bag}: no space left on the disk'), line
    assert f'{sum(expected.values())} messages on {len(expected)} topics' in line, line
    assert 'are readable' in line and 'The recovery needs about' in line, line
    assert f'pneumatic-rig record --recover {bag} --out ' in line, line
    # nothing changed, nothing left beside it
    assert sorted((p.name, p.read_bytes()) for p in bag.iterdir()) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ['run1']

    monkeypatch.undo()  # another disk, with room
    other = tmp_path / 'other_disk' / 'run1'
    assert main(['record', '--recover', str(bag), '--out', str(other)]) == 0
    assert f'{other}: recovered {sum(expected.values())} messages' in capsys.readouterr().out
    with Reader(other) as reader:
        assert {c.topic: c.msgcount for c in reader.connections} == expected
    assert sorted((p.name, p.read_bytes()) for p in bag.iterdir()) == before  # left as it was
    # --out takes a new directory, and goes with --recover only
    assert main(['record', '--recover', str(bag), '--out', str(other)]) == 2
    assert 'exists' in capsys.readouterr().err
    assert main(['record', str(tmp_path / 'new'), '--out', str(other)]) == 2
    assert '--out NEW_DIR goes with --recover' in capsys.readouterr().err


def test_a_killed_sqlite3_bag_recovers_into_a_new_directory(tmp_path: Path) -> None:
    from pneumatic_rig.analysis.bag_recovery import recover_bag

    store = get_typestore(Stores.ROS2_JAZZY)
    cls = store.types[FLOAT64]
    bag = tmp_path / 'db'
    writer = Writer(bag, version=8, storage_plugin=StoragePlugin.SQLITE3)
    writer.open()
    connection = writer.add_connection('/setpoint', FLOAT64, typestore=store)
    for k in range(50):
        writer.write(connection, 1_000 + k, store.serialize_cdr(cls(data=float(k)), FLOAT64))
    writer.storage.conn.commit()  # what Recorder.flush does
    writer.write(connection, 2_000, store.serialize_cdr(cls(data=-1.0), FLOAT64))
    writer.abort()  # the last one never committed
    before = sorted((p.name, p.read_bytes()) for p in bag.iterdir())
    report = recover_bag(bag, tmp_path / 'copy')
    assert report.bag == tmp_path / 'copy' and report.message_count == 50
    with Reader(tmp_path / 'copy') as reader:
        assert reader.message_count == 50
    assert sorted((p.name, p.read_bytes()) for p in bag.iterdir()) == before


@pytest.mark.realtime
def test_a_full_disk_while_recording_names_the_bag_what_is_readable_and_the_recovery(
    tmp_path: Path,
    ros,  # noqa: ANN001
) -> None:
    """The recorder's MCAP file lives on a disk with 16 kB left; a publisher here fills it."""
    from pneumatic_rig.cli.main import main
    from pneumatic_rig.nodes.qos import rig_qos
    from std_msgs.msg import Float64

    h = ros()
    bag = tmp_path / 'run1'
    script = _record_on_a_small_disk(
        tmp_path / 'record_on_a_small_disk.py',
        16_000,
        ['record', str(bag), '--topics', '/setpoint', '--domain-id', str(h.domain_id)]
        + ['--flush-interval', '0.1', '--discovery-interval', '0.1', '--quiet'],
    )
    recorder = subprocess.Popen(
        [sys.executable, str(script)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        stdin=subprocess.DEVNULL,
        env={**os.environ, 'ROS_DOMAIN_ID': str(h.domain_id)},
    )
    publisher = h.probe.create_publisher(Float64, '/setpoint', rig_qos(100))
    try:
        deadline = time.monotonic() + WAIT_S
        # a first few messages, flushed to the disk before the flood: what a full disk must
        # leave readable (how many arrive before the first flush is up to the scheduler)
        while not list(bag.glob('*.mcap')):
            assert recorder.poll() is None and time.monotonic() < deadline, 'no bag file'
            h.spin_for(0.05)
        assert h.spin_until(lambda: publisher.get_subscription_count() > 0, WAIT_S)
        mcap = next(bag.glob('*.mcap'))
        empty = mcap.stat().st_size
        for k in range(20):
            publisher.publish(Float64(data=float(k)))
        while mcap.stat().st_size == empty:  # the recorder's periodic flush wrote them
            assert recorder.poll() is None and time.monotonic() < deadline, 'never flushed'
            h.spin_for(0.05)
        k = 20
        while recorder.poll() is None:  # until the disk is full and the recorder stops
            assert time.monotonic() < deadline, 'the recorder never filled its disk'
            publisher.publish(Float64(data=float(k)))
            k += 1
            time.sleep(0.0005)
        out, err = recorder.communicate(timeout=WAIT_S)
    finally:
        if recorder.poll() is None:
            recorder.kill()
            recorder.communicate()
    lines = err.decode().strip().splitlines()
    assert recorder.returncode == 2 and len(lines) == 1, (out, err)
    line = lines[0]
    assert line.startswith(f'error: {bag}: the disk is full (No space left on device)'), line
    assert f'pneumatic-rig record --recover {bag} --out OTHER_DISK/run1' in line, line
    readable = re.search(r'(\d+) messages on 1 topic reached the disk', line)
    assert readable is not None and int(readable.group(1)) > 0, line
    assert is_unfinished(bag)

    other = tmp_path / 'other_disk' / 'run1'
    assert main(['record', '--recover', str(bag), '--out', str(other)]) == 0
    with Reader(other) as reader:  # at least what the recorder says reached the disk
        assert reader.message_count >= int(readable.group(1)) > 0
