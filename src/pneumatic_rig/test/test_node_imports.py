"""A node process imports only what it runs: no scipy.signal for a node that designs no filter.

Every ``ros2 run`` of a node is a fresh interpreter. ``scipy.signal`` (with ``scipy.stats``)
took 0.7 s of the 1.5-2 s it took to import a node module and 60 MB of its memory, for the
one use a node has for it: the plant's sensor filters (``FilteredTransducer``). The other
three nodes never design a filter, and the plant imports it when it builds one (the model's
sensor tests build filters, so the deferred import is exercised there). numba itself imports
scipy's base package (9 ms), which is left alone.
"""

from __future__ import annotations

import subprocess
import sys

import pytest

NODE_MODULES = (
    'pneumatic_rig.nodes.plant_simulator',
    'pneumatic_rig.nodes.valve_driver',
    'pneumatic_rig.nodes.controller',
    'pneumatic_rig.nodes.reference',
)

#: scipy's subpackages that take a node's start-up time (scipy.signal pulls scipy.stats in)
HEAVY_SCIPY = ('scipy.signal', 'scipy.stats', 'scipy.optimize', 'scipy.interpolate')

IMPORTED = """
import importlib, sys
importlib.import_module(sys.argv[1])
print(' '.join(sorted(sys.modules)))
"""


@pytest.mark.parametrize('module', NODE_MODULES)
def test_importing_a_node_module_imports_no_heavy_scipy_subpackage(module: str) -> None:
    result = subprocess.run(
        [sys.executable, '-c', IMPORTED, module], capture_output=True, text=True, timeout=120
    )
    assert result.returncode == 0, result.stderr
    modules = result.stdout.split()
    assert 'rclpy' in modules  # the node module itself was imported
    heavy = [m for m in modules if '.'.join(m.split('.')[:2]) in HEAVY_SCIPY]
    assert heavy == [], f'{module} imports {heavy[:5]}'
