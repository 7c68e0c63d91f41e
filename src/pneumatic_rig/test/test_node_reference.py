"""reference alone against a probe node: the profile on setpoint (sim time), run-time changes."""

from __future__ import annotations

import pytest
from pneumatic_rig.nodes.qos import rig_qos
from rclpy.parameter import Parameter
from std_msgs.msg import Float64


@pytest.fixture
def ref(ros, step_reference):  # noqa: ANN001, ANN201
    h = ros()
    node = step_reference(h)
    got: list[tuple[int, float]] = []
    h.now = 0
    h.probe.create_subscription(
        Float64, 'setpoint', lambda m: got.append((h.now, m.data)), rig_qos(100)
    )
    assert h.spin_until(lambda: node._pub.get_subscription_count() >= 1)

    def run_to(ms: int) -> None:
        """Step the clock 1 ms at a time to ``ms``; at each step wait until the node ran its
        timer there and what it published arrived (so the probe tags it with that time)."""
        start = h.now // 1_000_000
        published = node.statistics.published
        for k in range(start + 1, ms + 1):
            h.now = k * 1_000_000
            h.publish_clock(h.now)
            assert h.spin_until(
                lambda: h.node_at(node, h.now) and len(got) == published[node._key]
            )

    return h, node, got, run_to


def test_step_published_on_change(ref) -> None:  # noqa: ANN001
    _, _, got, run_to = ref
    run_to(10)
    assert got == [(1_000_000, 0.07), (5_000_000, 0.08)]


def test_profile_changes_at_run_time_validated(ref) -> None:  # noqa: ANN001
    _, node, got, run_to = ref
    bad = node.set_parameters_atomically(
        [
            Parameter('reference.kind', value='sine'),
            Parameter('reference.offset', value=0.07),
            Parameter('reference.amplitude', value=0.01),
            Parameter('reference.frequency_hz', value=-1.0),
        ]
    )
    assert not bad.successful and 'frequency_hz' in bad.reason
    assert node.profile.kind == 'step'  # nothing applied
    single = node.set_parameters([Parameter('reference.final_value', value=0.09)])[0]
    assert single.successful and node.profile.final_value == 0.09
    assert node.set_parameters_atomically(
        [
            Parameter('reference.kind', value='sine'),
            Parameter('reference.offset', value=0.07),
            Parameter('reference.amplitude', value=0.01),
            Parameter('reference.frequency_hz', value=50.0),
        ]
    ).successful
    run_to(5)
    assert got[-1] == (
        5_000_000,
        pytest.approx(0.07 + 0.01 * __import__('math').sin(2 * 3.141592653589793 * 50 * 0.005)),
    )
