"""ROS domain ids for tests: one of its own for every test, apart from every other test run here.

Discovery stays on this host, so two tests in one domain hear each other: two xdist workers,
or a second pytest session beside this one (a developer's and a helper's, CI's and a
benchmark's). A domain is therefore taken with an exclusive ``flock`` on
``$TMPDIR/pneumatic_rig_domains/<id>.lock``, and another process looking for a domain skips
every locked one. The lock goes with the process.

:func:`leased_domain` holds its domain for as long as its block runs (a test, a module
fixture); :func:`next_domain_id` hands one out with no end. After its use, a domain stays
locked while it is among this process's :data:`HELD_DOMAINS` newest ones (a node process of
the test that used it may still be ending), then goes back to the pool: a process holds its
live leases and at most :data:`HELD_DOMAINS` more, so that many xdist workers find domains.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import tempfile
import zlib
from collections import deque
from collections.abc import Iterator
from pathlib import Path
from typing import IO

__all__ = [
    'FIRST_TEST_DOMAIN',
    'HELD_DOMAINS',
    'LAST_TEST_DOMAIN',
    'held_domains',
    'leased_domain',
    'next_domain_id',
]

#: the domain ids tests use (0..9 left to the user's graphs; ROS 2's portable range ends at 101)
FIRST_TEST_DOMAIN = 10
LAST_TEST_DOMAIN = 101
#: domains this process keeps locked after their use: the newest ones (8 xdist workers hold
#: 8 x (4 + their live leases) of the 92)
HELD_DOMAINS = 4

_COUNT = LAST_TEST_DOMAIN - FIRST_TEST_DOMAIN + 1
_LEASED: dict[int, IO[bytes]] = {}  # the domains of blocks still running
_HELD: deque[tuple[int, IO[bytes]]] = deque()  # used (or handed out with no end), newest last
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


def _take() -> tuple[int, IO[bytes]]:
    """A domain no process holds, locked by this one."""
    if _NEXT[0] < 0:
        _NEXT[0] = _start()
    ours = set(held_domains())
    for _ in range(_COUNT):
        domain = FIRST_TEST_DOMAIN + _NEXT[0] % _COUNT
        _NEXT[0] += 1
        if domain in ours:
            continue
        handle = _try_lock(domain)
        if handle is None:
            continue  # another process's test domain
        return domain, handle
    raise RuntimeError(
        f'no free ROS domain in [{FIRST_TEST_DOMAIN}, {LAST_TEST_DOMAIN}]: every one is locked '
        f'by a test process ({_lock_dir()})'
    )


def _keep(domain: int, handle: IO[bytes]) -> None:
    """Keep a used domain locked while it is among the :data:`HELD_DOMAINS` newest."""
    _HELD.append((domain, handle))
    while len(_HELD) > HELD_DOMAINS:
        _, old = _HELD.popleft()
        old.close()  # releases its lock


def next_domain_id() -> int:
    """A ROS domain id in [10, 101] that no other test on this machine uses at the same time,
    held while it is among this process's :data:`HELD_DOMAINS` newest (for a block with an
    end, :func:`leased_domain`).

    Raises RuntimeError when every id is locked (more than 92 concurrent test domains).
    """
    domain, handle = _take()
    _keep(domain, handle)
    return domain


@contextlib.contextmanager
def leased_domain() -> Iterator[int]:
    """A domain as :func:`next_domain_id`'s, held until the block ends (however many are
    handed out meanwhile), then as a used one."""
    domain, handle = _take()
    _LEASED[domain] = handle
    try:
        yield domain
    finally:
        del _LEASED[domain]
        _keep(domain, handle)


def held_domains() -> list[int]:
    """The domains this process holds locked now: its live leases, then the used ones."""
    return [*_LEASED, *(domain for domain, _ in _HELD)]
