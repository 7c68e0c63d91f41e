"""Test domains: no two processes on this machine get the same one at the same time."""

from __future__ import annotations

import subprocess
import sys

from pneumatic_rig.testing import domains

CHILD = """
import contextlib, sys
from pneumatic_rig.testing.domains import leased_domain
with contextlib.ExitStack() as leases:
    print(' '.join(str(leases.enter_context(leased_domain())) for _ in range(5)), flush=True)
    sys.stdin.read()  # hold the domains until the parent is done
"""


def test_a_domain_held_by_another_process_is_never_handed_out() -> None:
    with subprocess.Popen(
        [sys.executable, '-c', CHILD], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True
    ) as child:
        theirs = {int(d) for d in child.stdout.readline().split()}
        assert len(theirs) == 5
        ours = [domains.next_domain_id() for _ in range(60)]
        child.stdin.close()
        child.wait(timeout=30)
    assert not theirs & set(ours)
    assert all(
        domains.FIRST_TEST_DOMAIN <= d <= domains.LAST_TEST_DOMAIN for d in ours + [*theirs]
    )
    recent = ours[-domains.HELD_DOMAINS :]
    assert len(set(recent)) == len(recent)  # the ones this process still holds are distinct


# what a user reserving a domain runs (docs/HARNESS.md): flock on its documented lock file
TRY_LOCK = """
import fcntl, sys, tempfile
from pathlib import Path
path = Path(tempfile.gettempdir()) / 'pneumatic_rig_domains' / f'{sys.argv[1]}.lock'
with path.open('ab') as handle:
    try:
        fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        print('free')
    except OSError:
        print('locked')
"""


def test_a_lease_is_held_to_its_end_and_a_process_keeps_few_used_domains() -> None:
    """A module fixture's domain stays locked through its module's tests, however many; the
    used ones go back to the pool, so that 8 xdist workers find domains (not 8 x 12)."""
    with domains.leased_domain() as mine:
        for _ in range(30):  # a module's tests, each with a domain of its own
            with domains.leased_domain():
                pass
            domains.next_domain_id()
        assert mine in domains.held_domains()
        seen = subprocess.run(
            [sys.executable, '-c', TRY_LOCK, str(mine)], capture_output=True, text=True, timeout=60
        )
        assert seen.stdout.strip() == 'locked', seen
    assert len(domains.held_domains()) <= domains.HELD_DOMAINS
