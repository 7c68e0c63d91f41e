"""ROS domain ids for tests: one of its own for every test, apart from every other test run here.

Discovery stays on this host, so two tests in one domain hear each other: two xdist workers,
or a second pytest session beside this one (a developer's and a helper's, CI's and a
benchmark's). A domain is therefore taken with an exclusive ``flock`` on
``$TMPDIR/pneumatic_rig_domains/<id>.lock``; this process keeps its last
:data:`HELD_DOMAINS` domains locked (a test and the module fixtures around it), and another
process looking for a domain skips every locked one. The lock goes with the process.
"""

from __future__ import annotations

import fcntl
import os
import tempfile
import zlib
from collections import deque
from pathlib import Path
from typing import IO

__all__ = ['FIRST_TEST_DOMAIN', 'HELD_DOMAINS', 'LAST_TEST_DOMAIN', 'next_domain_id']

#: the domain ids tests use (0..9 left to the user's graphs; ROS 2's portable range ends at 101)
FIRST_TEST_DOMAIN = 10
LAST_TEST_DOMAIN = 101
#: domains this process keeps locked: the newest ones it handed out
HELD_DOMAINS = 12

_COUNT = LAST_TEST_DOMAIN - FIRST_TEST_DOMAIN + 1
_HELD: deque[tuple[int, IO[bytes]]] = deque()
_NEXT = [-1]


def _lock_dir() -> Path:
    path = Path(tempfile.gettempdir()) / 'pneumatic_rig_domains'
    path.mkdir(parents=True, exist_ok=True)
    return path


def _try_lock(domain: int) -> IO[bytes] | None:
    handle = (_lock_dir() / f'{domain}.lock').open('ab')
    try:
        fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        handle.close()
        return None
    return handle


def _start() -> int:
    """Where this process starts looking: spread by worker and session, to find a free one fast."""
    worker = os.environ.get('PYTEST_XDIST_WORKER', 'gw0')
    index = int(''.join(ch for ch in worker if ch.isdigit()) or 0)
    uid = os.environ.get('PYTEST_XDIST_TESTRUNUID') or str(os.getppid())
    return zlib.crc32(uid.encode()) % _COUNT + (_COUNT // 2) * index


def next_domain_id() -> int:
    """A ROS domain id in [10, 101] that no other test on this machine uses at the same time.

    Raises RuntimeError when every id is locked (more than 92 concurrent test domains).
    """
    if _NEXT[0] < 0:
        _NEXT[0] = _start()
    held = {domain for domain, _ in _HELD}
    for _ in range(_COUNT):
        domain = FIRST_TEST_DOMAIN + _NEXT[0] % _COUNT
        _NEXT[0] += 1
        if domain in held:
            continue
        handle = _try_lock(domain)
        if handle is None:
            continue  # another process's test domain
        _HELD.append((domain, handle))
        while len(_HELD) > HELD_DOMAINS:
            _, old = _HELD.popleft()
            old.close()  # releases its lock
        return domain
    raise RuntimeError(
        f'no free ROS domain in [{FIRST_TEST_DOMAIN}, {LAST_TEST_DOMAIN}]: every one is locked '
        f'by a test process ({_lock_dir()})'
    )
