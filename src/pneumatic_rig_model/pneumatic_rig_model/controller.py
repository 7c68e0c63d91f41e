"""The rig's controller: PID in position or force mode, then a duty-cycle law.

Position mode (both papers): error in m between the setpoint and the reported position.
Force mode (Faudzi et al. 2012, eq. 1): the controlled force is computed from the measured
chamber pressures as the PSoC does, ``F = (p_a - p_atm) A_a - (p_b - p_atm) A_b`` [N]
(gauge pressures, which makes it the net pneumatic force on the piston in +x).
"""

from __future__ import annotations

import copy
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from .duty_cycle import DUTY_CYCLE_LAWS, DutyCycleLaw, duty_cycle_law
from .modes import MODES
from .parameter_reader import ParameterReader
from .pid import Pid, PidGains

#: When the controller node samples: on the sensor reading (``sensor``) or on a timer.
SAMPLE_TRIGGERS = ('sensor', 'timer')


def pneumatic_force_estimate(
    pressure_a_pa: float,
    pressure_b_pa: float,
    area_a_m2: float,
    area_b_m2: float,
    ambient_pressure_pa: float,
) -> float:
    """Net pneumatic force [N] in +x from absolute chamber pressures.

    Faudzi eq. 1 with gauge pressures.
    """
    return (pressure_a_pa - ambient_pressure_pa) * area_a_m2 - (
        pressure_b_pa - ambient_pressure_pa
    ) * area_b_m2


@dataclass(frozen=True)
class ControllerParameters:
    """The ``controller`` section of a rig file (with ``/**`` merged in)."""

    gains: PidGains
    mode: str
    duty_cycle_law: str
    sample_period_s: float
    area_a_m2: float
    area_b_m2: float
    ambient_pressure_pa: float

    @classmethod
    def from_parameters(cls, params: Mapping[str, Any], *, source: str) -> ControllerParameters:
        reader = ParameterReader(params, source=source)
        parameters = cls(
            gains=PidGains.from_parameters(params, source=source, prefix='pid.'),
            mode=reader.choice('mode', MODES),
            duty_cycle_law=reader.choice('duty_cycle_law', tuple(DUTY_CYCLE_LAWS)),
            # 1e-5 s (100 kHz) as the controller node declares: no loop of the modelled rigs
            # comes near it (dSPACE: 5e-5 s, the PSoC: 1e-3 s); below, a ROS node cannot keep up
            sample_period_s=reader.number(
                'sample_period_s', positive=True, minimum=1.0e-5, maximum=0.1, unit='s'
            ),
            area_a_m2=reader.number('cylinder.piston_area_a_m2', positive=True, unit='m^2'),
            area_b_m2=reader.number('cylinder.piston_area_b_m2', positive=True, unit='m^2'),
            ambient_pressure_pa=reader.number('ambient_pressure_pa', positive=True, unit='Pa'),
        )
        duty_cycle_law(parameters.duty_cycle_law, source=source)
        return parameters


class RigController:
    """PID + duty-cycle law. ``update`` returns ``(u, duty_a, duty_b)``."""

    def __init__(self, parameters: ControllerParameters) -> None:
        self.parameters = parameters
        self.pid = Pid(parameters.gains)
        self.mode = parameters.mode
        self._law: DutyCycleLaw = duty_cycle_law(parameters.duty_cycle_law)
        self.last_output = (0.0, *self._law(0.0))

    def reset(self) -> None:
        self.pid.reset()
        self.last_output = (0.0, *self._law(0.0))

    def load_kernels(self) -> None:
        """Load (or compile) the compiled PID, duty-cycle law and force estimate now, on a
        copy: a node calls it before its first sample, which would otherwise wait for them.
        This controller does not change, and :meth:`update` is not called (a test may
        replace it to inject a fault into the samples)."""
        twin = copy.deepcopy(self)
        p = self.parameters
        ambient = p.ambient_pressure_pa
        twin.measured_value(0.0, ambient, ambient)
        twin.pid.update(0.0, 0.0, p.sample_period_s)
        twin._law(0.0)
        twin.pid.reset()

    def measured_value(
        self, position_m: float, pressure_a_pa: float, pressure_b_pa: float
    ) -> float:
        """The controlled variable: position [m] or the force estimate [N]."""
        if self.mode == 'position':
            return position_m
        p = self.parameters
        return pneumatic_force_estimate(
            pressure_a_pa, pressure_b_pa, p.area_a_m2, p.area_b_m2, p.ambient_pressure_pa
        )

    def update(
        self,
        setpoint: float,
        position_m: float,
        pressure_a_pa: float,
        pressure_b_pa: float,
        dt_s: float,
    ) -> tuple[float, float, float]:
        """One controller sample: ``(u in [-1, 1], duty_a, duty_b)``."""
        if self.mode == 'position':
            measured = position_m
        else:
            measured = self.measured_value(position_m, pressure_a_pa, pressure_b_pa)
        u = self.pid.update(setpoint, measured, dt_s)
        output = (u, *self._law(u))
        self.last_output = output
        return output
