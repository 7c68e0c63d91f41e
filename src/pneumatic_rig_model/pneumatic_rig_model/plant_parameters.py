"""Parameters of the pneumatic plant, read and validated from a flat parameter dictionary.

Keys are those of the rig files' ``plant_simulator`` section merged with ``/**``
(``config/laship.yaml``, ``config/ipa.yaml``); SI units, absolute pressures.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from .cylinder_geometry import with_datasheet_geometry
from .errors import ConfigError
from .parameter_reader import ParameterReader

WIRINGS = ('three_way_per_chamber', 'inlet_outlet_chamber_a')
FLOW_LAWS = ('iso6358', 'orifice')
#: The groups of keys (prefixes) of the plant's physics: with ``pneumatics.`` and ``initial.``
#: every key the plant reads.
PHYSICS_GROUPS = (
    'cylinder.',
    'gas.',
    'valve_a.',
    'valve_b.',
    'flow_control_a.',
    'flow_control_b.',
    'friction.',
    'load.',
)


@dataclass(frozen=True)
class CylinderParameters:
    """Double-acting cylinder.

    Chamber a grows with x: ``V_a = V_a0 + A_a x``, ``V_b = V_b0 + A_b (L - x)``.
    """

    stroke_m: float
    piston_area_a_m2: float
    piston_area_b_m2: float
    dead_volume_a_m3: float
    dead_volume_b_m3: float


@dataclass(frozen=True)
class GasParameters:
    """Air.

    ``polytropic_index`` is k for adiabatic chambers, 1 for isothermal (Faudzi eq. 4, Locateli
    eq. 3).
    """

    gas_constant_j_per_kg_k: float
    heat_capacity_ratio: float
    polytropic_index: float
    pipe_polytropic_index: float
    temperature_k: float
    reference_density_kg_per_m3: float
    reference_temperature_k: float


@dataclass(frozen=True)
class Restriction:
    """One flow path: size and critical ratio from port 1 to 2 and back.

    ``size`` is the sonic conductance C [m^3/(s*Pa)] (ISO 6358) or the effective area
    ``Cf * Av`` [m^2] (orifice law); the orifice law ignores the critical ratios.
    """

    size_12: float
    critical_ratio_12: float
    size_21: float
    critical_ratio_21: float


@dataclass(frozen=True)
class ValveParameters:
    """On/off solenoid valve: supply path (ISO port 1-2), exhaust path (2-3), switching dynamics.

    The spool starts to move ``opening_delay_s`` / ``closing_delay_s`` after the gate edge and
    then travels linearly for ``switching_time_s`` (all zero: an ideal valve).
    """

    supply_path: Restriction
    exhaust_path: Restriction
    opening_delay_s: float
    closing_delay_s: float
    switching_time_s: float
    stuck: str = 'none'  # fault: 'none', 'energised' (stuck open) or 'de_energised' (stuck closed)


@dataclass(frozen=True)
class FlowControlParameters:
    """Flow-control valve with check-valve bypass; the pipe volume before it (Locateli eq. 4)."""

    enabled: bool
    path: Restriction  # port 1 = pipe side, port 2 = chamber side
    pipe_volume_m3: float


@dataclass(frozen=True)
class FrictionParameters:
    """Stick-slip friction (Locateli Fig. 2-3), per direction of motion.

    Sliding at speed s >= v_lim: ``F = c0 + c1 s + c2 s^2`` (curve A); below v_lim the force
    falls linearly from the static friction at rest to curve A at v_lim; the piston sticks
    when its speed is within the stick speed ``stick_speed_ratio * v_lim`` of rest and the
    applied force does not exceed the static friction.
    """

    static_positive_n: float
    static_negative_n: float
    limit_speed_positive_m_per_s: float
    limit_speed_negative_m_per_s: float
    stick_speed_ratio: float
    curve_positive: tuple[float, float, float]
    curve_negative: tuple[float, float, float]


@dataclass(frozen=True)
class PlantParameters:
    """Everything the plant kernel needs."""

    cylinder: CylinderParameters
    gas: GasParameters
    valve_a: ValveParameters
    valve_b: ValveParameters
    flow_control_a: FlowControlParameters
    flow_control_b: FlowControlParameters
    friction: FrictionParameters
    moving_mass_kg: float
    external_force_n: float
    supply_pressure_pa: float
    ambient_pressure_pa: float
    wiring: str
    flow_law: str
    laminar_ratio: float
    integration_step_s: float
    initial_position_m: float
    initial_pressure_a_pa: float
    initial_pressure_b_pa: float
    # faults (zero / one: none): leak orifices (ISO 6358 conductance, critical ratio) and
    # friction scale
    leak_ab_conductance_m3_per_s_pa: float = 0.0
    leak_a_conductance_m3_per_s_pa: float = 0.0  # chamber a to atmosphere
    leak_b_conductance_m3_per_s_pa: float = 0.0  # chamber b to atmosphere
    leak_critical_ratio: float = 0.5  # assumed: a sharp-edged leak orifice
    friction_scale: float = 1.0

    @classmethod
    def from_parameters(cls, params: Mapping[str, Any], *, source: str) -> PlantParameters:
        """Build from flat keys (see ``config/laship.yaml``).

        Raises :class:`ConfigError` naming the key.
        """
        # a cylinder given by its datasheet (bore, rod, end volumes, tubes) -> the plant's keys
        params = with_datasheet_geometry(params, source=source)
        reader = ParameterReader(params, source=source)
        plant = _read_plant(reader)
        reader.refuse_unknown((*PHYSICS_GROUPS, 'pneumatics.', 'initial.'))
        return plant


def _read_restriction_iso(
    reader: ParameterReader, forward: str, backward: str | None
) -> Restriction:
    size_12 = reader.number(f'{forward}_conductance_m3_per_s_pa', positive=True, unit='m^3/(s*Pa)')
    ratio_12 = reader.number(f'{forward}_critical_ratio', minimum=0.0, maximum=0.999)
    if backward is None:
        return Restriction(size_12, ratio_12, size_12, ratio_12)
    size_21 = reader.number(
        f'{backward}_conductance_m3_per_s_pa', positive=True, unit='m^3/(s*Pa)'
    )
    ratio_21 = reader.number(f'{backward}_critical_ratio', minimum=0.0, maximum=0.999)
    return Restriction(size_12, ratio_12, size_21, ratio_21)


def _read_restriction_orifice(
    reader: ParameterReader, path: str, discharge_coefficient: float
) -> Restriction:
    diameter = reader.number(f'{path}_orifice_diameter_m', positive=True, unit='m')
    area = discharge_coefficient * math.pi / 4.0 * diameter * diameter
    return Restriction(area, 0.0, area, 0.0)


def _read_valve(reader: ParameterReader, flow_law: str) -> ValveParameters:
    if flow_law == 'iso6358':
        supply = _read_restriction_iso(reader, 'supply', None)
        exhaust = _read_restriction_iso(reader, 'exhaust', None)
    else:
        cf = reader.number('discharge_coefficient', positive=True, maximum=1.0)
        supply = _read_restriction_orifice(reader, 'supply', cf)
        exhaust = _read_restriction_orifice(reader, 'exhaust', cf)
    return ValveParameters(
        supply_path=supply,
        exhaust_path=exhaust,
        opening_delay_s=reader.number('opening_delay_s', 0.0, minimum=0.0, unit='s'),
        closing_delay_s=reader.number('closing_delay_s', 0.0, minimum=0.0, unit='s'),
        switching_time_s=reader.number('switching_time_s', 0.0, minimum=0.0, unit='s'),
    )


def _read_flow_control(reader: ParameterReader, flow_law: str) -> FlowControlParameters:
    enabled = reader.boolean('enabled', False)
    if not enabled:
        return FlowControlParameters(False, Restriction(0.0, 0.0, 0.0, 0.0), 0.0)
    if flow_law != 'iso6358':
        raise ConfigError(
            reader.source,
            reader.prefix + 'enabled',
            'flow-control valves need pneumatics.flow_law: iso6358',
        )
    path = _read_restriction_iso(reader, 'to_chamber', 'from_chamber')
    pipe = reader.number('pipe_volume_m3', positive=True, unit='m^3')
    return FlowControlParameters(True, path, pipe)


def _read_friction(reader: ParameterReader) -> FrictionParameters:
    return FrictionParameters(
        static_positive_n=reader.number('static_positive_n', minimum=0.0, unit='N'),
        static_negative_n=reader.number('static_negative_n', minimum=0.0, unit='N'),
        limit_speed_positive_m_per_s=reader.number(
            'limit_speed_positive_m_per_s', positive=True, unit='m/s'
        ),
        limit_speed_negative_m_per_s=reader.number(
            'limit_speed_negative_m_per_s', positive=True, unit='m/s'
        ),
        stick_speed_ratio=reader.number('stick_speed_ratio', positive=True, maximum=1.0),
        curve_positive=reader.numbers(
            'curve_positive_coefficients', length=3, unit='N, N*s/m, N*s^2/m^2'
        ),  # type: ignore[arg-type]
        curve_negative=reader.numbers(
            'curve_negative_coefficients', length=3, unit='N, N*s/m, N*s^2/m^2'
        ),  # type: ignore[arg-type]
    )


def _read_plant(reader: ParameterReader) -> PlantParameters:
    cyl = reader.child('cylinder.')
    cylinder = CylinderParameters(
        stroke_m=cyl.number('stroke_m', positive=True, unit='m'),
        piston_area_a_m2=cyl.number('piston_area_a_m2', positive=True, unit='m^2'),
        piston_area_b_m2=cyl.number('piston_area_b_m2', positive=True, unit='m^2'),
        dead_volume_a_m3=cyl.number('dead_volume_a_m3', positive=True, unit='m^3'),
        dead_volume_b_m3=cyl.number('dead_volume_b_m3', positive=True, unit='m^3'),
    )
    g = reader.child('gas.')
    # k = cp / cv > 1 for every gas, and the flow laws divide by k - 1: 1.0001 is the inclusive
    # stand-in for that strict bound; 1.7 lies just above 5/3 (monatomic), the largest k. The
    # node's table (configuration/node_parameters.py) declares the same range.
    k = g.number('heat_capacity_ratio', minimum=1.0001, maximum=1.7)
    gas = GasParameters(
        gas_constant_j_per_kg_k=g.number(
            'gas_constant_j_per_kg_k', positive=True, unit='J/(kg*K)'
        ),
        heat_capacity_ratio=k,
        polytropic_index=g.number('polytropic_index', k, minimum=1.0, maximum=k),
        pipe_polytropic_index=g.number('pipe_polytropic_index', 1.0, minimum=1.0, maximum=k),
        temperature_k=g.number('temperature_k', positive=True, unit='K'),
        reference_density_kg_per_m3=g.number(
            'reference_density_kg_per_m3', 1.185, positive=True, unit='kg/m^3'
        ),
        reference_temperature_k=g.number(
            'reference_temperature_k', 293.15, positive=True, unit='K'
        ),
    )
    pn = reader.child('pneumatics.')
    wiring = pn.choice('wiring', WIRINGS)
    flow_law = pn.choice('flow_law', FLOW_LAWS)
    laminar_ratio = pn.number('laminar_ratio', 0.999, minimum=0.9, maximum=0.99999)
    supply = reader.number('supply_pressure_pa', positive=True, unit='Pa (absolute)')
    ambient = reader.number('ambient_pressure_pa', positive=True, unit='Pa (absolute)')
    if supply <= ambient:
        raise ConfigError(
            reader.source,
            'supply_pressure_pa',
            f'must exceed ambient_pressure_pa ({ambient} Pa); pressures are absolute',
        )
    fr = _read_friction(reader.child('friction.'))
    load = reader.child('load.')
    init = reader.child('initial.')
    position = init.number('position_m', minimum=0.0, maximum=cylinder.stroke_m, unit='m')
    moving_mass = load.number('moving_mass_kg', positive=True, unit='kg')
    external_force = load.number('external_force_n', 0.0, unit='N')
    if init.boolean('equilibrium', False):
        for key in ('pressure_a_pa', 'pressure_b_pa'):
            if init.has(key):
                raise ConfigError(
                    reader.source,
                    f'initial.{key}',
                    'given together with initial.equilibrium: true, which computes it; '
                    'give one of them',
                )
        pressure_a, pressure_b = equilibrium_pressures(
            cylinder,
            supply_pa=supply,
            ambient_pa=ambient,
            external_force_n=external_force,
            static_friction_n=(fr.static_positive_n, fr.static_negative_n),
            wiring=wiring,
            source=reader.source,
        )
    else:
        pressure_a = init.number(
            'pressure_a_pa', minimum=ambient, maximum=supply, unit='Pa (absolute)'
        )
        pressure_b = init.number(
            'pressure_b_pa', minimum=ambient, maximum=supply, unit='Pa (absolute)'
        )
    step = reader.number('integration_step_s', positive=True, maximum=1.0e-3, unit='s')
    return PlantParameters(
        cylinder=cylinder,
        gas=gas,
        valve_a=_read_valve(reader.child('valve_a.'), flow_law),
        valve_b=_read_valve(reader.child('valve_b.'), flow_law),
        flow_control_a=_read_flow_control(reader.child('flow_control_a.'), flow_law),
        flow_control_b=_read_flow_control(reader.child('flow_control_b.'), flow_law),
        friction=fr,
        moving_mass_kg=moving_mass,
        external_force_n=external_force,
        supply_pressure_pa=supply,
        ambient_pressure_pa=ambient,
        wiring=wiring,
        flow_law=flow_law,
        laminar_ratio=laminar_ratio,
        integration_step_s=step,
        initial_position_m=position,
        initial_pressure_a_pa=pressure_a,
        initial_pressure_b_pa=pressure_b,
    )


def equilibrium_pressures(
    cylinder: CylinderParameters,
    *,
    supply_pa: float,
    ambient_pa: float,
    external_force_n: float,
    static_friction_n: tuple[float, float],
    wiring: str,
    source: str,
) -> tuple[float, float]:
    """Chamber pressures (absolute) that hold the piston at rest: ``initial.equilibrium``.

    The rest state of the valves under the controller's resting command ``u_rest`` (the
    controller's ``pid.initial_integral``; ``rig new`` computes it) keeps one chamber at the
    supply and holds the other, on average over a PWM period, at the pressure that balances
    it (the LASHIP law at u < 0: valve b on, valve a pulsing; the IPA wiring: chamber b at the
    supply). So the chamber that needs the higher pressure starts AT the supply and the other
    at the pressure that makes the net force zero,
    ``(p_a - p_0) A_a - (p_b - p_0) A_b - F_ext = 0`` (``F_ext`` against +x).
    With ``inlet_outlet_chamber_a`` chamber b is always at the supply. Where the balancing
    pressure lies outside [ambient, supply], it is clamped there and the piston starts stuck
    if the static friction (``friction.static_*_n``) holds the rest of the force; else there
    is no rest state and the key ``initial.equilibrium`` is refused.
    """
    area_a, area_b = cylinder.piston_area_a_m2, cylinder.piston_area_b_m2
    gauge = supply_pa - ambient_pa

    def clamp(value: float) -> float:
        return min(max(value, 0.0), gauge)

    # first choice: chamber b at the supply, chamber a balancing it
    gauge_a = (gauge * area_b + external_force_n) / area_a
    if wiring == 'inlet_outlet_chamber_a' or gauge_a <= gauge:
        gauge_a, gauge_b = clamp(gauge_a), gauge
    else:  # chamber a at the supply, chamber b balancing it
        gauge_a, gauge_b = gauge, clamp((gauge * area_a - external_force_n) / area_b)
    residual = gauge_a * area_a - gauge_b * area_b - external_force_n  # net force in +x
    holding = static_friction_n[0] if residual > 0.0 else static_friction_n[1]
    if abs(residual) > holding * (1.0 - 1e-9) + 1e-9:
        raise ConfigError(
            source,
            'initial.equilibrium',
            f'no chamber pressures between ambient and supply hold the piston at rest: '
            f'{residual:+.1f} N remain against a static friction of {holding:.1f} N '
            '(load.external_force_n too large for the supply and the areas)',
        )
    return ambient_pa + gauge_a, ambient_pa + gauge_b
