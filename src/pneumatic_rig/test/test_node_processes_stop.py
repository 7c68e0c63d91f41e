"""``NodeProcesses.stop`` ends its node processes one at a time, in order, then escalates.

One at a time: a node's participant destruction must not meet a peer's (Fast DDS 2.14.5
deadlocks then; NodeProcesses.stop's docstring says how). The next node gets its SIGINT once
the one before says its middleware is down (``announce_stopped``) or has exited. Stand-in node
processes here: each notes when its SIGINT came, when it was shut down and when it exits.
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

import pytest
from pneumatic_rig.runtime import processes

#: A stand-in node: waits for SIGINT (or ignores it, if named in $IGNORE_SIGINT), notes it,
#: takes 0.2 s to shut down and notes that; with $ANNOUNCE it then says so as our nodes do and
#: exits only once the next in $ORDER got its SIGINT (its interpreter's slow exit: the next one
#: must not wait for it). Times are CLOCK_MONOTONIC [ns], one clock for every process.
STAND_IN = """
import os, signal, sys, time
from pathlib import Path
name, record = sys.argv[1], Path(os.environ['STOP_RECORD_DIR'])
order = os.environ['ORDER'].split(',')
def note(what):
    (record / f'{name}.{what}').write_text(str(time.monotonic_ns()))
got = []
if name == os.environ.get('IGNORE_SIGINT'):
    signal.signal(signal.SIGINT, signal.SIG_IGN)
else:
    signal.signal(signal.SIGINT, lambda signum, frame: got.append(note('sigint')))
note('ready')
while not got:
    time.sleep(0.01)
time.sleep(0.2)
note('stopped')
if os.environ.get('ANNOUNCE'):
    from pneumatic_rig.nodes.common import announce_stopped
    announce_stopped()
    following = order[order.index(name) + 1:]
    deadline = time.monotonic() + 20.0
    while following and not (record / f'{following[0]}.sigint').is_file():
        assert time.monotonic() < deadline, 'the next one got no SIGINT'
        time.sleep(0.01)
note('exited')
"""

NAMES = ('plant_simulator', 'valve_driver', 'controller', 'reference')


def _start(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, **env: str) -> processes.NodeProcesses:
    script = tmp_path / 'stand_in.py'
    script.write_text(STAND_IN)
    record = tmp_path / 'record'
    record.mkdir()
    monkeypatch.setattr(
        processes, 'node_command', lambda name: [sys.executable, str(script), name]
    )
    children = processes.NodeProcesses(
        tmp_path / 'params.yaml',
        namespace='',
        env={**os.environ, 'STOP_RECORD_DIR': str(record), 'ORDER': ','.join(NAMES), **env},
        log_dir=tmp_path / 'logs',
        names=NAMES,
    )
    deadline = time.monotonic() + 60.0
    while not all((record / f'{n}.ready').is_file() for n in NAMES):
        children.check_alive()
        assert time.monotonic() < deadline, 'the stand-ins did not start'
        time.sleep(0.01)
    return children


def _times(tmp_path: Path, what: str) -> dict[str, int]:
    return {n: int((tmp_path / 'record' / f'{n}.{what}').read_text()) for n in NAMES}


def test_the_next_process_gets_its_sigint_once_the_one_before_has_shut_down(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    children = _start(tmp_path, monkeypatch, ANNOUNCE='1')
    codes = children.stop()
    assert codes == dict.fromkeys(NAMES, 0), [p.read_text() for p in children.logs.values()]
    sigint, stopped, exited = (_times(tmp_path, w) for w in ('sigint', 'stopped', 'exited'))
    for before, after in zip(NAMES, NAMES[1:], strict=False):
        # after its shutdown, while its interpreter still exits
        assert stopped[before] < sigint[after] < exited[before], (before, after)


def test_a_process_that_does_not_announce_is_waited_for_until_its_exit(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    children = _start(tmp_path, monkeypatch)
    waited: list[int] = []
    codes = children.stop(while_waiting=lambda: waited.append(1))
    assert codes == dict.fromkeys(NAMES, 0)
    sigint, exited = _times(tmp_path, 'sigint'), _times(tmp_path, 'exited')
    for before, after in zip(NAMES, NAMES[1:], strict=False):
        assert sigint[after] > exited[before], (before, after)
    assert waited  # the recorder's callback ran while they shut down


def test_a_process_that_ignores_sigint_gets_sigterm_after_its_wait_and_the_rest_stop(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    children = _start(tmp_path, monkeypatch, IGNORE_SIGINT='valve_driver')
    codes = children.stop(timeout_s=0.5)
    assert codes == {**dict.fromkeys(NAMES, 0), 'valve_driver': -15}
    assert all(proc.poll() is not None for proc in children.procs.values())
