"""The parameters of the rig nodes, declared once (ROS-free: no rclpy).

Each node's table is a tuple of :class:`ParameterSpec` rows whose names are the flat keys of
the rig files (``cylinder.stroke_m``, ``pid.p``, ...). From these tables:

* the nodes declare their ROS 2 parameters (:mod:`pneumatic_rig.nodes.parameters` turns a
  row into a ``ParameterDescriptor``: description with the unit, an inclusive
  ``FloatingPointRange``/``IntegerRange``, ``read_only`` for structural values);
* the ROS-less rig check (:mod:`pneumatic_rig.configuration.rig_check`) takes the keys each node
  accepts and refuses a value as the node's declare does (:meth:`ParameterSpec.refusal`);
* ``docs/PARAMETERS.md`` is generated (:mod:`pneumatic_rig.configuration.parameter_docs`).

A row without a default is declared by type only: it stays unset unless a parameter file or
``-p`` gives it, and the core then reports it missing by name. Choice lists are the core's
constants. Ranges are the static envelope of what the core accepts: where the core needs
``> 0`` the row says ``minimum=0.0`` (a ROS range is inclusive; the core refuses 0 itself),
and bounds that depend on other values (``initial.position_m`` <= the stroke, the polytropic
indices <= k, ...) are the core's to check.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from pneumatic_rig_model.controller import SAMPLE_TRIGGERS
from pneumatic_rig_model.cylinder_geometry import ROD_SIDES
from pneumatic_rig_model.duty_cycle import DUTY_CYCLE_LAWS
from pneumatic_rig_model.faults import PLANT_FAULTS, SENSOR_FAULTS
from pneumatic_rig_model.modes import CONTROLLER_MODES, MEASURED_CHANNELS
from pneumatic_rig_model.pid import ANTIWINDUP_STRATEGIES, DERIVATIVE_SOURCES
from pneumatic_rig_model.plant_parameters import FLOW_LAWS, WIRINGS
from pneumatic_rig_model.reference import PROFILE_KINDS
from pneumatic_rig_model.sensors import POSITION_SENSOR_KINDS

DOUBLE = 'double'
INTEGER = 'integer'
BOOL = 'bool'
STRING = 'string'
DOUBLE_ARRAY = 'double_array'
STRING_ARRAY = 'string_array'
#: The parameter kinds a row can have (the ROS 2 parameter types the nodes use).
KINDS = (DOUBLE, INTEGER, BOOL, STRING, DOUBLE_ARRAY, STRING_ARRAY)
ARRAY_KINDS = (DOUBLE_ARRAY, STRING_ARRAY)
#: Relative tolerance at the edges of a double range, as rclpy's ``Node.PARAM_REL_TOL``.
RANGE_RELATIVE_TOLERANCE = 1e-6
_INT64 = (-(2**63), 2**63 - 1)


def value_kind(value: Any) -> str:
    """The parameter kind ROS gives ``value`` (as read from YAML), e.g. ``integer_array``.

    As rclpy infers it: a list is typed by its items (all bool, all int, ...); an empty list
    is ``empty_array``, a list of mixed items ``mixed_array``.
    """
    if value is None:
        return 'null'
    if isinstance(value, bool):
        return BOOL
    if isinstance(value, int):
        return INTEGER
    if isinstance(value, float):
        return DOUBLE
    if isinstance(value, str):
        return STRING
    if isinstance(value, (list, tuple)):
        if not value:
            return 'empty_array'
        for kind in (BOOL, INTEGER, DOUBLE, STRING):
            if all(value_kind(item) == kind for item in value):
                return f'{kind}_array'
        return 'mixed_array'
    return type(value).__name__


def _kind_text(kind: str) -> str:
    return kind.replace('_', ' ')


@dataclass(frozen=True)
class ParameterSpec:
    """One declared parameter of a node.

    ``default`` None: declared by type only (unset unless given). ``minimum``/``maximum``
    (doubles and integers only) are inclusive. ``choices`` (strings only) are the allowed
    values. ``description`` carries the unit in brackets.
    """

    name: str
    kind: str
    description: str
    default: Any = None
    read_only: bool = True
    minimum: float | None = None
    maximum: float | None = None
    choices: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f'{self.name}: kind must be one of {KINDS}, got {self.kind!r}')
        if self.kind not in (DOUBLE, INTEGER) and (
            self.minimum is not None or self.maximum is not None
        ):
            raise ValueError(f'{self.name}: a range needs a double or an integer')
        if self.choices and self.kind != STRING:
            raise ValueError(f'{self.name}: choices need a string')
        if self.default is not None and self.refusal(self.default) is not None:
            raise ValueError(
                f'{self.name}: default {self.default!r}: {self.refusal(self.default)}'
            )

    @property
    def type_name(self) -> str:
        """The kind as the messages say it (``double array``)."""
        return _kind_text(self.kind)

    @property
    def has_range(self) -> bool:
        return self.minimum is not None or self.maximum is not None

    def range_text(self) -> str:
        """``[low, high]`` with ``-inf``/``inf`` for an open end."""
        low = '-inf' if self.minimum is None else repr(self.minimum)
        high = 'inf' if self.maximum is None else repr(self.maximum)
        return f'[{low}, {high}]'

    def in_range(self, value: float) -> bool:
        """Whether ``value`` passes the range as rclpy checks it (edges with a tolerance)."""
        if self.kind == INTEGER:
            low = _INT64[0] if self.minimum is None else int(self.minimum)
            high = _INT64[1] if self.maximum is None else int(self.maximum)
            return value in (low, high) or low < value < high
        low = -math.inf if self.minimum is None else float(self.minimum)
        high = math.inf if self.maximum is None else float(self.maximum)
        tolerance = RANGE_RELATIVE_TOLERANCE
        if math.isclose(value, low, rel_tol=tolerance) or math.isclose(
            value, high, rel_tol=tolerance
        ):
            return True
        return low < value < high  # NaN: outside

    def refusal(self, value: Any) -> str | None:
        """Why a node declaring this row refuses ``value``, or None if it takes it.

        The type and the range as rclpy checks them when it declares (an empty list fits
        either array kind), and a string outside ``choices``.
        """
        given = value_kind(value)
        if given != self.kind and not (self.kind in ARRAY_KINDS and given == 'empty_array'):
            hint = ''
            if self.kind == DOUBLE and given == INTEGER:
                hint = ' (write it with a decimal point, e.g. 1000.0)'
            return f'expected a {self.type_name}, got {_kind_text(given)}{hint}'
        if self.kind in (DOUBLE, INTEGER) and self.has_range and not self.in_range(value):
            return f'value out of range ({self.range_text()}): got {value!r}'
        if self.choices and value not in self.choices:
            return f'expected one of {", ".join(self.choices)}, got {value!r}'
        return None


def d(
    name: str,
    description: str,
    default: float | None = None,
    *,
    read_only: bool = True,
    minimum: float | None = None,
    maximum: float | None = None,
) -> ParameterSpec:
    """A double parameter."""
    return ParameterSpec(name, DOUBLE, description, default, read_only, minimum, maximum)


def s(
    name: str,
    description: str,
    default: str | None = None,
    *,
    choices: Iterable[str] = (),
    read_only: bool = True,
) -> ParameterSpec:
    """A string parameter."""
    return ParameterSpec(name, STRING, description, default, read_only, choices=tuple(choices))


def i(
    name: str,
    description: str,
    default: int | None = None,
    *,
    minimum: int | None = None,
    maximum: int | None = None,
    read_only: bool = True,
) -> ParameterSpec:
    """An integer parameter."""
    return ParameterSpec(name, INTEGER, description, default, read_only, minimum, maximum)


def b(
    name: str, description: str, default: bool | None = None, *, read_only: bool = True
) -> ParameterSpec:
    """A bool parameter."""
    return ParameterSpec(name, BOOL, description, default, read_only)


def da(
    name: str, description: str, default: Sequence[float] | None = None, *, read_only: bool = True
) -> ParameterSpec:
    """A double-array parameter."""
    value = None if default is None else tuple(default)
    return ParameterSpec(name, DOUBLE_ARRAY, description, value, read_only)


def sa(
    name: str, description: str, default: Sequence[str] | None = None, *, read_only: bool = True
) -> ParameterSpec:
    """A string-array parameter."""
    value = None if default is None else tuple(default)
    return ParameterSpec(name, STRING_ARRAY, description, value, read_only)


def names(specs: Iterable[ParameterSpec]) -> frozenset[str]:
    """The parameter names of ``specs``."""
    return frozenset(spec.name for spec in specs)


def by_name(specs: Iterable[ParameterSpec]) -> dict[str, ParameterSpec]:
    """``{name: spec}`` of ``specs``."""
    return {spec.name: spec for spec in specs}


QOS_DEPTH = i(
    'qos_depth',
    'History depth of the reliable, volatile, keep-last rig topics [messages]',
    10,
    minimum=1,
    maximum=10000,
)

#: The plant and the reference: hold until the run's start (topic ``start``, latched).
WAIT_FOR_START = b(
    'wait_for_start',
    'Real time: hold until a message on start (std_msgs/Header, t = 0 at its stamp; a zero '
    'stamp: when received): the plant publishes its initial state without integrating, the '
    'reference publishes nothing. pneumatic-rig run sets it and sends start once the whole '
    'graph is matched; by hand: ros2 topic pub --once -w 2 --qos-durability transient_local '
    '/start std_msgs/msg/Header. Ignored '
    "under use_sim_time (t = 0 is the clock owner's first /clock)",
    False,
)

#: Every node: the period of its status on /diagnostics (nodes/diagnostics.py).
DIAGNOSTICS_PERIOD = d(
    'diagnostics_period_s',
    "Period of the node's status on /diagnostics (diagnostic_msgs/DiagnosticArray; levels "
    "in docs/DIAGNOSTICS.md) [s]; 0: none. On the node's clock (sim time: simulated seconds)",
    1.0,
    minimum=0.0,
    maximum=3600.0,
)

# -------------------------------------------------------------------------- plant_simulator


def _valve_specs(prefix: str, label: str) -> list[ParameterSpec]:
    return [
        d(
            f'{prefix}supply_conductance_m3_per_s_pa',
            f'{label}: sonic conductance C of the supply path 1-2 [m^3/(s*Pa)] (ISO 6358)',
            minimum=0.0,
        ),
        d(
            f'{prefix}supply_critical_ratio',
            f'{label}: critical pressure ratio b of the supply path [-]',
            minimum=0.0,
            maximum=0.999,
        ),
        d(
            f'{prefix}exhaust_conductance_m3_per_s_pa',
            f'{label}: sonic conductance C of the exhaust path 2-3 [m^3/(s*Pa)]',
            minimum=0.0,
        ),
        d(
            f'{prefix}exhaust_critical_ratio',
            f'{label}: critical pressure ratio b of the exhaust path [-]',
            minimum=0.0,
            maximum=0.999,
        ),
        d(
            f'{prefix}discharge_coefficient',
            f'{label}: discharge coefficient Cf (orifice law) [-]',
            minimum=0.0,
            maximum=1.0,
        ),
        d(
            f'{prefix}supply_orifice_diameter_m',
            f'{label}: supply orifice diameter (orifice law) [m]',
            minimum=0.0,
        ),
        d(
            f'{prefix}exhaust_orifice_diameter_m',
            f'{label}: exhaust orifice diameter (orifice law) [m]',
            minimum=0.0,
        ),
        d(
            f'{prefix}opening_delay_s',
            f'{label}: delay from energising to spool motion [s]',
            minimum=0.0,
        ),
        d(
            f'{prefix}closing_delay_s',
            f'{label}: delay from de-energising to spool motion [s]',
            minimum=0.0,
        ),
        d(f'{prefix}switching_time_s', f'{label}: spool travel time [s]', minimum=0.0),
    ]


def _flow_control_specs(prefix: str, label: str) -> list[ParameterSpec]:
    return [
        b(
            f'{prefix}enabled',
            f'{label}: flow-control valve (with check valve) and pipe volume present',
        ),
        d(
            f'{prefix}to_chamber_conductance_m3_per_s_pa',
            f'{label}: conductance towards the chamber, path 2-1 [m^3/(s*Pa)]',
            minimum=0.0,
        ),
        d(
            f'{prefix}to_chamber_critical_ratio',
            f'{label}: critical ratio towards the chamber [-]',
            minimum=0.0,
            maximum=0.999,
        ),
        d(
            f'{prefix}from_chamber_conductance_m3_per_s_pa',
            f'{label}: conductance out of the chamber, path 1-2 [m^3/(s*Pa)]',
            minimum=0.0,
        ),
        d(
            f'{prefix}from_chamber_critical_ratio',
            f'{label}: critical ratio out of the chamber [-]',
            minimum=0.0,
            maximum=0.999,
        ),
        d(
            f'{prefix}pipe_volume_m3',
            f'{label}: pipe volume between on/off valve and flow-control valve [m^3]',
            minimum=0.0,
        ),
    ]


#: The keys the rig files put under ``/**`` (cylinder geometry and pressures, shared by the
#: nodes), as the plant declares them (the controller declares some with its own wording).
SHARED_PARAMETERS: tuple[ParameterSpec, ...] = (
    d('cylinder.stroke_m', 'Cylinder stroke L [m]', minimum=0.0),
    d('cylinder.piston_area_a_m2', 'Piston area on the side of chamber a [m^2]', minimum=0.0),
    d('cylinder.piston_area_b_m2', 'Piston area on the side of chamber b [m^2]', minimum=0.0),
    d('cylinder.dead_volume_a_m3', 'Dead volume of chamber a at x = 0 [m^3]', minimum=0.0),
    d('cylinder.dead_volume_b_m3', 'Dead volume of chamber b at x = L [m^3]', minimum=0.0),
    # the datasheet form of the geometry (pneumatic_rig_model.cylinder_geometry): the core
    # derives the areas and dead volumes above from these; one form per quantity
    d(
        'cylinder.bore_m',
        'Bore (piston diameter) D [m]; gives both piston areas (instead of '
        'cylinder.piston_area_*_m2)',
        minimum=0.0,
    ),
    d(
        'cylinder.rod_diameter_m',
        'Rod diameter d [m] (0: rodless); with cylinder.bore_m',
        minimum=0.0,
    ),
    d(
        'cylinder.second_rod_diameter_m',
        'Double-rod cylinder: the rod in the other chamber [m] (default 0: single rod)',
        minimum=0.0,
    ),
    s(
        'cylinder.rod_side',
        'The chamber the rod passes through (b: x = 0 retracted, x > 0 extends the rod; '
        'a: x = 0 extended, x > 0 retracts it)',
        choices=ROD_SIDES,
    ),
    *(
        spec
        for chamber, end in (('a', 'x = 0'), ('b', 'x = L'))
        for spec in (
            d(
                f'cylinder.end_volume_{chamber}_m3',
                f'Volume left in chamber {chamber} at {end} inside the cylinder (cushion, '
                f'port) [m^3]; with the tube gives cylinder.dead_volume_{chamber}_m3',
                minimum=0.0,
            ),
            d(
                f'cylinder.tube_{chamber}.inner_diameter_m',
                f'Inner diameter of the tube from valve {chamber} to its port [m]',
                minimum=0.0,
            ),
            d(
                f'cylinder.tube_{chamber}.length_m',
                f'Length of the tube from valve {chamber} to its port [m]',
                minimum=0.0,
            ),
        )
    ),
    d(
        'supply_pressure_pa',
        'Supply pressure, absolute [Pa]; also published on supply/pressure',
        minimum=0.0,
    ),
    d('ambient_pressure_pa', 'Ambient pressure, absolute [Pa]', minimum=0.0),
)

#: The plant's parameters (rig-file keys). All structural, hence read-only.
PLANT_SPECS: tuple[ParameterSpec, ...] = (
    *SHARED_PARAMETERS,
    d('gas.gas_constant_j_per_kg_k', 'Specific gas constant R of air [J/(kg*K)]', minimum=0.0),
    # k = cp / cv > 1 for every gas and the flow laws divide by k - 1: 1.0001 is the inclusive
    # stand-in for that strict bound, as in the core; 1.7 lies just above 5/3 (monatomic gases),
    # the largest k
    d('gas.heat_capacity_ratio', 'Heat capacity ratio k [-]', minimum=1.0001, maximum=1.7),
    # the core bounds both indices by k itself (1: isothermal .. k: adiabatic)
    d(
        'gas.polytropic_index',
        'Polytropic index n of the chambers [-] (k: adiabatic, 1: isothermal)',
        minimum=1.0,
        maximum=1.7,
    ),
    d(
        'gas.pipe_polytropic_index',
        'Polytropic index of the pipe volumes [-]',
        minimum=1.0,
        maximum=1.7,
    ),
    d('gas.temperature_k', 'Supply and chamber temperature [K]', minimum=0.0),
    d('gas.reference_density_kg_per_m3', 'ISO 6358 reference density rho0 [kg/m^3]', minimum=0.0),
    d('gas.reference_temperature_k', 'ISO 6358 reference temperature T0 [K]', minimum=0.0),
    d('load.moving_mass_kg', 'Moving mass M (piston, rod, load) [kg]', minimum=0.0),
    d('load.external_force_n', 'External load force against +x [N]'),
    s('pneumatics.wiring', 'Valve wiring', choices=WIRINGS),
    s('pneumatics.flow_law', 'Flow law of the valves', choices=FLOW_LAWS),
    d(
        'pneumatics.laminar_ratio',
        'Pressure ratio above which the ISO 6358 flow is linearised [-]',
        minimum=0.9,
        maximum=0.99999,
    ),
    *_valve_specs('valve_a.', 'valve a'),
    *_valve_specs('valve_b.', 'valve b'),
    *_flow_control_specs('flow_control_a.', 'flow-control valve a'),
    *_flow_control_specs('flow_control_b.', 'flow-control valve b'),
    d('friction.static_positive_n', 'Static friction moving in +x [N]', minimum=0.0),
    d('friction.static_negative_n', 'Static friction moving in -x [N]', minimum=0.0),
    d(
        'friction.limit_speed_positive_m_per_s',
        'Limit speed of the stick-slip map in +x [m/s]',
        minimum=0.0,
    ),
    d(
        'friction.limit_speed_negative_m_per_s',
        'Limit speed of the stick-slip map in -x [m/s]',
        minimum=0.0,
    ),
    d(
        'friction.stick_speed_ratio',
        'Stick speed as a fraction of the limit speed [-]',
        minimum=0.0,
        maximum=1.0,
    ),
    da(
        'friction.curve_positive_coefficients',
        'Sliding friction c0 [N], c1 [N*s/m], c2 [N*s^2/m^2] in +x',
    ),
    da(
        'friction.curve_negative_coefficients',
        'Sliding friction c0 [N], c1 [N*s/m], c2 [N*s^2/m^2] in -x',
    ),
    # the core bounds the initial state by the stroke and by [ambient, supply]
    d('initial.position_m', 'Initial piston position [m]', minimum=0.0),
    b(
        'initial.equilibrium',
        'Start at rest: the plant computes chamber pressures of zero net force at '
        'initial.position_m (the chamber needing more at the supply, the valves at u = 0), '
        'instead of initial.pressure_*_pa',
        False,
    ),
    d('initial.pressure_a_pa', 'Initial pressure of chamber a, absolute [Pa]', minimum=0.0),
    d('initial.pressure_b_pa', 'Initial pressure of chamber b, absolute [Pa]', minimum=0.0),
    d(
        'integration_step_s',
        'Largest integration step of the plant [s]',
        minimum=0.0,
        maximum=1.0e-3,
    ),
)

#: Sensor parameters (``sensors.*``), read-only.
SENSOR_SPECS: tuple[ParameterSpec, ...] = (
    s('sensors.position.kind', 'Position sensor', choices=POSITION_SENSOR_KINDS),
    d('sensors.position.encoder_pitch_m', 'Encoder pitch (encoder kind) [m]', minimum=0.0),
    d(
        'sensors.position.noise_std_m',
        'Position noise, standard deviation (analog kind) [m]',
        minimum=0.0,
    ),
    i(
        'sensors.position.filter_order',
        'Butterworth low-pass order of the position transducer (analog kind)',
        minimum=0,
    ),
    d(
        'sensors.position.filter_cutoff_hz',
        'Low-pass cut-off of the position transducer [Hz] (0: none)',
        minimum=0.0,
    ),
    d('sensors.pressure.noise_std_pa', 'Pressure noise, standard deviation [Pa]', minimum=0.0),
    i(
        'sensors.pressure.filter_order',
        'Butterworth low-pass order of the pressure transducers',
        minimum=0,
    ),
    d(
        'sensors.pressure.filter_cutoff_hz',
        'Low-pass cut-off of the pressure transducers [Hz] (0: none)',
        minimum=0.0,
    ),
)

#: The plant node's own parameters (rates, seed, cylinders, QoS).
PLANT_NODE_SPECS: tuple[ParameterSpec, ...] = (
    d(
        'publish_rate_hz',
        'Sensor sampling and publishing rate [Hz]',
        1000.0,
        minimum=1.0,
        maximum=20000.0,
    ),
    d(
        'supply_rate_hz',
        'Rate of supply/pressure [Hz]: every round(publish_rate_hz / supply_rate_hz)-th sample, '
        'from the first (a supply transducer; a regulated supply needs far less than the loop); '
        '0: every sample',
        0.0,
        minimum=0.0,
        maximum=20000.0,
    ),
    d(
        'state_rate_hz',
        'Rate of piston/state, the ground truth [Hz]: every '
        'round(publish_rate_hz / state_rate_hz)-th sample, from the first; 0: every sample',
        0.0,
        minimum=0.0,
        maximum=20000.0,
    ),
    i(
        'seed',
        'Seed of the sensor noise: the same seed gives the same readings (cylinder k: seed + k)',
        1,
        minimum=0,
    ),
    d(
        'max_advance_s',
        'Longest plant advance in one step in real time [s]; more is skipped with a warning',
        0.1,
        minimum=1.0e-4,
        maximum=10.0,
    ),
    i(
        'cylinders',
        'Number of cylinders simulated by this node (one namespace each)',
        1,
        minimum=1,
        maximum=1000,
    ),
    b(
        'publish_only_subscribed',
        'Skip a sensor or state topic nobody subscribes to (subscriptions looked up '
        'every 0.1 s): for many cylinders; false (default): every topic at '
        'publish_rate_hz, as the rig',
        False,
    ),
    # the lease the gate subscriptions request: DDS declares a publisher gone this long after
    # its last liveliness assertion; it must be >= the lease the driver offers (else no match)
    d(
        'gate_liveliness_lease_s',
        'Real time: a valve whose gate publisher (the valve driver) asserts no DDS liveliness '
        'within this is de-energised until a driver is alive again [s]; >= the valve '
        "driver's gate_liveliness_lease_s, else the gates are not matched; 0: not watched "
        '(any gate publisher matches). 50 ms, like the watchdog of a hardware valve driver: '
        'a valve of a dead driver closes within 1.5 LASHIP PWM periods, and 2.5 of the '
        "driver's 20 ms leases keep a scheduling hiccup of a loaded machine from passing for "
        'a dead driver. Not watched under use_sim_time: liveliness runs on the wall clock, '
        "and a lockstep run's pace is not the driver's health; nor for a driver in the "
        "plant's own process (Fast DDS keeps no liveliness within one participant)",
        0.05,
        minimum=0.0,
        maximum=10.0,
    ),
    WAIT_FOR_START,
    DIAGNOSTICS_PERIOD,
    QOS_DEPTH,
)

#: Declared after ``cylinders``, with the default ``rig1`` .. ``rigN`` (one cylinder: ``''``)
#: for the number of cylinders (the node fills it in).
CYLINDER_NAMESPACES = sa(
    'cylinder_namespaces',
    "Namespace of each cylinder, relative to the node's (one cylinder: '' = the node's own)",
)

#: Timed faults (pneumatic_rig_model.faults), parallel arrays; changeable at run time.
FAULT_SPECS: tuple[ParameterSpec, ...] = (
    sa(
        'faults.kind',
        f'Fault kinds ({", ".join(PLANT_FAULTS + SENSOR_FAULTS)}); the five faults.* '
        'arrays change together (set_parameters_atomically), one alone is refused',
        [],
        read_only=False,
    ),
    sa(
        'faults.target',
        "Fault targets: valve a/b, chamber a/b, sensor position/pressure_a/pressure_b, '' (none)",
        [],
        read_only=False,
    ),
    da(
        'faults.start_s',
        'Fault starts [s of the node clock since the start: the node start, the last reset or '
        'the run start of wait_for_start]',
        [],
        read_only=False,
    ),
    da(
        'faults.end_s',
        'Fault ends [s since the start, as faults.start_s] (.inf: never); a fault set to end '
        'before now does nothing',
        [],
        read_only=False,
    ),
    da(
        'faults.value',
        'Fault values (switching time [s], conductance [m^3/(s*Pa)], pressure [Pa], force [N], '
        'friction scale, bias [m or Pa], noise std [m or Pa], counts; 0 where unused)',
        [],
        read_only=False,
    ),
)

#: Faults injected now, at run time (a live rig; ``ros2 param set``).
INJECT_FAULTS = s(
    'inject_faults',
    "Faults that start when this is set, as a scenario's faults: list in YAML flow style, "
    'times relative to now (start_s default 0, end_s default: until changed), e.g. '
    "'[{kind: valve_stuck_closed, target: b}]'; setting it again ends the injected faults "
    'still active and starts the new ones; \'\' (ros2 param set ... inject_faults ""): none '
    '(a bare [] is an array, refused). They apply to every cylinder of the node. A reset '
    'clears them (the parameter keeps its text)',
    '',
    read_only=False,
)

#: Everything plant_simulator declares, in its order.
PLANT_SIMULATOR_PARAMETERS: tuple[ParameterSpec, ...] = (
    *PLANT_SPECS,
    *SENSOR_SPECS,
    *PLANT_NODE_SPECS,
    *FAULT_SPECS,
    INJECT_FAULTS,
    CYLINDER_NAMESPACES,
)

# ------------------------------------------------------------------------------ controller


def _shared(name: str, description: str) -> ParameterSpec:
    """The shared row ``name`` (its kind, range, read-only) in the controller's own words."""
    return dataclasses.replace(by_name(SHARED_PARAMETERS)[name], description=description)


PID_SPECS: tuple[ParameterSpec, ...] = (
    d(
        'pid.p',
        'Proportional gain [u/m in position mode, u/N in force mode]',
        read_only=False,
        minimum=0.0,
    ),
    d('pid.i', 'Integral gain [u/(m*s) or u/(N*s)]', read_only=False, minimum=0.0),
    d('pid.d', 'Derivative gain [u*s/m or u*s/N]', read_only=False, minimum=0.0),
    d('pid.u_min', 'Lower output clamp [u]', read_only=False),
    d('pid.u_max', 'Upper output clamp [u]', read_only=False),
    # the integral's reset value 0 must lie in [i_min, i_max], as PidGains.validate requires
    d(
        'pid.i_min',
        'Lower clamp of the integral contribution [u]',
        read_only=False,
        maximum=0.0,
    ),
    d(
        'pid.i_max',
        'Upper clamp of the integral contribution [u]',
        read_only=False,
        minimum=0.0,
    ),
    s('pid.antiwindup', 'Anti-windup strategy', choices=ANTIWINDUP_STRATEGIES, read_only=False),
    d(
        'pid.tracking_time_constant_s',
        'Back-calculation tracking time constant Tt [s] (0: default)',
        read_only=False,
        minimum=0.0,
    ),
    d(
        'pid.derivative_filter_time_constant_s',
        'Derivative low-pass time constant Tf [s] (0: none)',
        read_only=False,
        minimum=0.0,
    ),
    s(
        'pid.derivative_on',
        'Derivative of the measurement (no kick) or of the error',
        choices=DERIVATIVE_SOURCES,
        read_only=False,
    ),
    d(
        'pid.initial_integral',
        'Integral contribution at the start and after a reset [u], in [i_min, i_max]: the '
        'command that holds the load at rest (0: none)',
        read_only=False,
    ),
)

#: The controller's mode: what it reads (:func:`controller_input_topics`)
CONTROLLER_MODE = s(
    'mode',
    'Controlled variable: position [m], force [N], or open_loop (u = setpoint)',
    'position',
    choices=CONTROLLER_MODES,
)


#: The topic (relative) of each sensor channel's reading
#: (:data:`pneumatic_rig_model.faults.CHANNELS`).
CHANNEL_TOPICS = {
    'position': 'encoder/position',
    'pressure_a': 'chamber_a/pressure',
    'pressure_b': 'chamber_b/pressure',
}


def controller_input_topics(mode: str) -> tuple[str, ...]:
    """The topics (relative) the rig's controller node reads its measurement from in
    ``mode`` (:data:`CONTROLLER_MODE`): those of
    :data:`pneumatic_rig_model.modes.MEASURED_CHANNELS` (the chamber pressures in force mode,
    the encoder in the others). The first is the one its status names while no reading has
    come."""
    return tuple(CHANNEL_TOPICS[channel] for channel in MEASURED_CHANNELS[mode])


#: Everything controller declares, in its order (the PID gains last).
CONTROLLER_PARAMETERS: tuple[ParameterSpec, ...] = (
    # the same bounds as ControllerParameters reads (10 us: see there)
    d('sample_period_s', 'Controller sample period [s]', 0.001, minimum=1.0e-5, maximum=0.1),
    CONTROLLER_MODE,
    s('duty_cycle_law', 'Law from u to the two duty cycles', choices=tuple(DUTY_CYCLE_LAWS)),
    s(
        'trigger',
        'sensor: sample on the reading (low latency, deterministic); timer: on a timer',
        'sensor',
        choices=SAMPLE_TRIGGERS,
    ),
    _shared('cylinder.piston_area_a_m2', 'Piston area a, for the force estimate [m^2]'),
    _shared('cylinder.piston_area_b_m2', 'Piston area b, for the force estimate [m^2]'),
    # a rig file in datasheet terms: the areas above derived from these, as the plant does
    *(
        by_name(SHARED_PARAMETERS)[name]
        for name in (
            'cylinder.bore_m',
            'cylinder.rod_diameter_m',
            'cylinder.second_rod_diameter_m',
            'cylinder.rod_side',
        )
    ),
    _shared('ambient_pressure_pa', 'Ambient pressure, absolute, for the force estimate [Pa]'),
    _shared(
        'cylinder.stroke_m',
        'Cylinder stroke [m]: position setpoints outside [0, stroke] are rejected (unset: '
        'no bound)',
    ),
    _shared(
        'supply_pressure_pa',
        'Supply pressure, absolute [Pa]: force setpoints beyond what it can push are '
        'rejected (unset: no bound)',
    ),
    d(
        'reading_timeout_s',
        'A reading after a longer gap restarts the PID instead of integrating the gap [s]',
        0.5,
        minimum=1.0e-4,
        maximum=3600.0,
    ),
    b(
        'publish_only_subscribed',
        'Skip control_effort while nobody subscribes to it (looked up every 0.1 s; '
        'the duty cycles are always sent): for many cylinders',
        False,
    ),
    DIAGNOSTICS_PERIOD,
    QOS_DEPTH,
    *PID_SPECS,
)

# ---------------------------------------------------------------------------- valve_driver

VALVE_DRIVER_PARAMETERS: tuple[ParameterSpec, ...] = (
    # the smallest period is what the node can serve: every edge is a timer callback and a
    # message to the plant, up to four a period for the two valves
    d(
        'pwm.period_s',
        'PWM period [s]; a change takes effect at the next period start; longer than '
        'pwm.min_pulse_width_s. At least 1 ms, what the node can serve: every edge is a '
        'timer callback and a message (up to 4 a period for the two valves, some 0.1 ms of '
        'Python each), so at 1 ms and duty 0.5 the driver takes about 2/3 of a core, its '
        'parameter services still answered; on/off solenoid valves switch in milliseconds '
        'anyway',
        0.033,
        read_only=False,
        minimum=1.0e-3,
        maximum=10.0,
    ),
    d(
        'pwm.min_pulse_width_s',
        'Shortest on-pulse or off-gap produced [s]; shorter ones are dropped',
        0.0,
        minimum=0.0,
        maximum=10.0,
    ),
    d(
        'command_timeout_s',
        'Fail-safe: both valves de-energised if a duty command is older than this [s]',
        0.5,
        read_only=False,
        minimum=1.0e-4,
        maximum=3600.0,
    ),
    d(
        'gate_liveliness_lease_s',
        'Liveliness lease the gate publishers offer [s] (DDS AUTOMATIC liveliness, asserted '
        'by the middleware every 2/3 of it whatever the callbacks do): a plant requesting a '
        'lease >= it de-energises the valves of a driver that stops asserting (killed, '
        "stopped); <= the plant's gate_liveliness_lease_s, else the gates are not matched. "
        "20 ms: three assertions within the plant's 50 ms",
        0.02,
        minimum=1.0e-3,
        maximum=10.0,
    ),
    DIAGNOSTICS_PERIOD,
    QOS_DEPTH,
)

# ------------------------------------------------------------------------------- reference

#: The profile (``reference.*``), changeable at run time.
REFERENCE_SPECS: tuple[ParameterSpec, ...] = (
    s('reference.kind', 'Profile kind', choices=tuple(PROFILE_KINDS), read_only=False),
    d(
        'reference.initial_value',
        'step, multi_step, ramp: value before the first change [m or N]',
        read_only=False,
    ),
    d('reference.final_value', 'step, ramp: value after the change [m or N]', read_only=False),
    d('reference.step_time_s', 'step: time of the step [s]', read_only=False),
    da('reference.times_s', 'multi_step: times of the steps [s], increasing', read_only=False),
    da('reference.values', 'multi_step: value from each step time on [m or N]', read_only=False),
    d('reference.offset', 'sine, multi_sine: offset [m or N]', read_only=False),
    d('reference.amplitude', 'sine: amplitude [m or N]', read_only=False),
    # the core's Sine needs a frequency > 0
    d('reference.frequency_hz', 'sine: frequency [Hz]', read_only=False, minimum=0.0),
    d('reference.phase_rad', 'sine: phase [rad]', read_only=False),
    d(
        'reference.start_time_s',
        'sine, multi_sine, ramp: start of the wave or ramp [s]',
        read_only=False,
    ),
    da('reference.amplitudes', 'multi_sine: amplitudes [m or N]', read_only=False),
    da('reference.frequencies_hz', 'multi_sine: frequencies [Hz]', read_only=False),
    da('reference.phases_rad', 'multi_sine: phases [rad]', read_only=False),
    d('reference.end_time_s', 'ramp: end of the ramp [s]', read_only=False),
)

#: Everything reference declares, in its order.
REFERENCE_PARAMETERS: tuple[ParameterSpec, ...] = (
    *REFERENCE_SPECS,
    d(
        'publish_rate_hz',
        'Rate at which the profile is evaluated [Hz]',
        1000.0,
        minimum=0.1,
        maximum=20000.0,
    ),
    d(
        'repeat_period_s',
        'An unchanged value is republished at least this often [s]',
        0.1,
        minimum=1.0e-4,
        maximum=3600.0,
    ),
    WAIT_FOR_START,
    DIAGNOSTICS_PERIOD,
    QOS_DEPTH,
)

# ----------------------------------------------------------------------------------- all

#: Every node's table, keyed by node name, in the order each node declares its parameters.
NODE_PARAMETERS: Mapping[str, tuple[ParameterSpec, ...]] = {
    'plant_simulator': PLANT_SIMULATOR_PARAMETERS,
    'valve_driver': VALVE_DRIVER_PARAMETERS,
    'controller': CONTROLLER_PARAMETERS,
    'reference': REFERENCE_PARAMETERS,
}


def node_spec(node: str, key: str) -> ParameterSpec | None:
    """The row of ``key`` for ``node``: its own, else the shared ``/**`` one, else None."""
    for spec in NODE_PARAMETERS[node]:
        if spec.name == key:
            return spec
    for spec in SHARED_PARAMETERS:
        if spec.name == key:
            return spec
    return None


def _check_tables() -> None:
    for node, specs in NODE_PARAMETERS.items():
        seen = [spec.name for spec in specs]
        duplicates = sorted({name for name in seen if seen.count(name) > 1})
        if duplicates:
            raise ValueError(f'{node}: parameters declared twice: {duplicates}')


_check_tables()

__all__ = [
    'ARRAY_KINDS',
    'BOOL',
    'CHANNEL_TOPICS',
    'CONTROLLER_MODE',
    'CONTROLLER_PARAMETERS',
    'CYLINDER_NAMESPACES',
    'DOUBLE',
    'DOUBLE_ARRAY',
    'FAULT_SPECS',
    'INTEGER',
    'KINDS',
    'NODE_PARAMETERS',
    'PID_SPECS',
    'PLANT_NODE_SPECS',
    'PLANT_SIMULATOR_PARAMETERS',
    'PLANT_SPECS',
    'QOS_DEPTH',
    'RANGE_RELATIVE_TOLERANCE',
    'REFERENCE_PARAMETERS',
    'REFERENCE_SPECS',
    'SENSOR_SPECS',
    'SHARED_PARAMETERS',
    'STRING',
    'STRING_ARRAY',
    'VALVE_DRIVER_PARAMETERS',
    'ParameterSpec',
    'b',
    'by_name',
    'controller_input_topics',
    'd',
    'da',
    'i',
    'names',
    'node_spec',
    's',
    'sa',
    'sample_every',
    'value_kind',
]


def sample_every(publish_rate_hz: float, rate_hz: float) -> int:
    """Samples between two messages of a topic published at ``rate_hz`` (0: every sample).

    ``round(publish_rate_hz / rate_hz)``, at least 1: the topic goes out at samples 0, k, 2k,
    ... (the first sample one period after the start), as ``simulate`` records it.
    """
    if rate_hz <= 0.0:
        return 1
    return max(1, round(publish_rate_hz / rate_hz))
