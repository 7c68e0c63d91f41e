"""Test domains: no two processes on this machine get the same one at the same time."""

from __future__ import annotations

import subprocess
import sys

from pneumatic_rig.testing import domains

CHILD = """
import sys
from pneumatic_rig.testing.domains import next_domain_id
print(' '.join(str(next_domain_id()) for _ in range(5)), flush=True)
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
