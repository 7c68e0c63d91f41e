"""The rig's node classes by node name: one registry for lockstep, composition and tests."""

from __future__ import annotations

from pneumatic_rig.configuration.rig_file import NODE_NAMES

from .controller import Controller
from .plant_simulator import PlantSimulator
from .reference import Reference
from .valve_driver import ValveDriver

__all__ = ['NODE_CLASSES', 'NODE_NAMES']

#: node name -> class, in the order of :data:`~pneumatic_rig.configuration.rig_file.NODE_NAMES`
NODE_CLASSES = dict(
    zip(NODE_NAMES, (PlantSimulator, ValveDriver, Controller, Reference), strict=True)
)
