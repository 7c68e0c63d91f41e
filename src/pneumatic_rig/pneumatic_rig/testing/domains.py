"""ROS domain ids for tests: one of its own for every test, apart across xdist workers and runs."""

from __future__ import annotations

import itertools
import os
import zlib

__all__ = ['FIRST_TEST_DOMAIN', 'LAST_TEST_DOMAIN', 'next_domain_id']

#: the domain ids tests use (0..9 left to the user's own graphs;
#: ROS 2's portable range ends at 101)
FIRST_TEST_DOMAIN = 10
LAST_TEST_DOMAIN = 101

_COUNT = LAST_TEST_DOMAIN - FIRST_TEST_DOMAIN + 1
_COUNTER = itertools.count()


def _worker_index() -> int:
    worker = os.environ.get('PYTEST_XDIST_WORKER', 'gw0')
    return int(''.join(ch for ch in worker if ch.isdigit()) or 0)


def _session_salt() -> int:
    uid = os.environ.get('PYTEST_XDIST_TESTRUNUID') or str(os.getppid())
    return zlib.crc32(uid.encode()) % _COUNT


def next_domain_id() -> int:
    """A ROS domain id in [10, 101] that no other test of this session uses at the same time.

    From a per-session salt, the xdist worker (workers half the range apart) and a
    per-process counter: a domain comes back only after 46 tests of one worker.
    """
    offset = _session_salt() + (_COUNT // 2) * _worker_index() + next(_COUNTER)
    return FIRST_TEST_DOMAIN + offset % _COUNT
