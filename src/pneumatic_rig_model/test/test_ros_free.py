"""The core never imports ROS: it must import with rclpy unavailable."""

from __future__ import annotations

import subprocess
import sys

BLOCK_RCLPY = """
import importlib.abc, sys
class Block(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path, target=None):
        if name.split('.')[0] in ('rclpy', 'rosidl_runtime_py', 'std_msgs', 'sensor_msgs'):
            raise ImportError('blocked: ' + name)
sys.meta_path.insert(0, Block())
import pkgutil, importlib, pneumatic_rig_model
for module in pkgutil.iter_modules(pneumatic_rig_model.__path__):
    importlib.import_module('pneumatic_rig_model.' + module.name)
print('ok', len(list(pkgutil.iter_modules(pneumatic_rig_model.__path__))))
"""


def test_every_core_module_imports_without_rclpy() -> None:
    result = subprocess.run(
        [sys.executable, '-c', BLOCK_RCLPY], capture_output=True, text=True, timeout=120
    )
    assert result.returncode == 0, result.stderr
    assert result.stdout.startswith('ok ')
    assert int(result.stdout.split()[1]) >= 10
