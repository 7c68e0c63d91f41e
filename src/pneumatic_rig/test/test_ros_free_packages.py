"""The ROS-free packages never import ROS: every module imports with rclpy and the messages gone.

``analysis`` and ``configuration`` (and the model closed loop ``runtime.simulation`` with
``runtime.progress``) are what ``pneumatic-rig simulate | metrics | plot | validate`` need on
a machine without ROS 2.
"""

from __future__ import annotations

import subprocess
import sys

ROS_FREE_PACKAGES = ('pneumatic_rig.analysis', 'pneumatic_rig.configuration')
ROS_FREE_MODULES = ('pneumatic_rig.runtime.simulation', 'pneumatic_rig.runtime.progress')

BLOCK_ROS = f"""
import importlib, importlib.abc, pkgutil, sys
ROS = ('rclpy', 'rcl_interfaces', 'rosidl_runtime_py', 'builtin_interfaces', 'std_msgs',
       'sensor_msgs', 'rosgraph_msgs')
class Block(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path, target=None):
        if name.split('.')[0] in ROS:
            raise ImportError('blocked: ' + name)
sys.meta_path.insert(0, Block())
names = list({ROS_FREE_MODULES!r})
for package in {ROS_FREE_PACKAGES!r}:
    names += [package + '.' + m.name
              for m in pkgutil.iter_modules(importlib.import_module(package).__path__)]
for name in names:
    importlib.import_module(name)
print(len(names), ' '.join(names))
"""


def test_every_module_of_the_ros_free_packages_imports_without_ros() -> None:
    result = subprocess.run(
        [sys.executable, '-c', BLOCK_ROS], capture_output=True, text=True, timeout=120
    )
    assert result.returncode == 0, result.stderr
    count, *names = result.stdout.split()
    assert (
        'pneumatic_rig.analysis.bag' in names and 'pneumatic_rig.configuration.scenario' in names
    )
    assert int(count) == len(names) >= 12
