"""Fixtures of the package's node tests (the `ros` harness: the workspace's conftest.py)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import pytest
from pneumatic_rig.nodes.reference import Reference
from rclpy.parameter import Parameter


@pytest.fixture
def step_reference() -> Callable[..., Reference]:
    """``step_reference(h, *overrides)``: a reference node added to the harness ``h``.

    Under sim time, at 1 kHz, a step from 0.07 to 0.08 at 5 ms; ``overrides`` after those.
    """

    def make(h: Any, *overrides: Parameter) -> Reference:
        step = [
            Parameter('use_sim_time', value=True),
            Parameter('reference.kind', value='step'),
            Parameter('reference.initial_value', value=0.07),
            Parameter('reference.final_value', value=0.08),
            Parameter('reference.step_time_s', value=0.005),
            Parameter('publish_rate_hz', value=1000.0),
        ]
        return h.add(Reference(context=h.context, parameter_overrides=[*step, *overrides]))

    return make
