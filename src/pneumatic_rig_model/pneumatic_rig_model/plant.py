"""The pneumatic plant: valves, pipes, flow-control valves, chambers, piston, friction, end stops.

Equations (SI, absolute pressures):

* chamber pressures, Faudzi eq. 4 / Locateli eq. 3:
  ``dp/dt = n R T / V * q_in - n p / V * dV/dt`` with ``V_a = V_a0 + A_a x``,
  ``V_b = V_b0 + A_b (L - x)`` and n the polytropic index (k: adiabatic);
* pipe volumes between on/off valve and flow-control valve, Locateli eq. 4:
  ``dp_pipe/dt = n_pipe R T / V_pipe * (q_valve - q_fcv)``;
* piston, Faudzi eq. 3 / Locateli eq. 5:
  ``M x'' = p_a A_a - p_b A_b - p_atm (A_a - A_b) - F_friction - F_load``
  (the rod side's ambient term vanishes for a through-rod, symmetric cylinder);
* valve and flow-control-valve flows: :mod:`pneumatic_rig_model.flow`.

Integration: fixed step ``h`` (the papers' 5e-5 s), compiled with numba. Stick is a
set-valued constraint (the piston stays at rest while the force is within static friction), and
the instants of stopping, reversing and breaking away are located inside the step, position
follows the new velocity (symplectic Euler), and the pressures are explicit Heun (2nd order) on
sub-steps chosen once, from the largest flow slope into the smallest volume, so that
``lambda * h_sub <= 1``: stable for the stiff 9e-6 m^3 pipes whatever the step. End stops are
inelastic: the piston never leaves [0, L] and a stop never adds energy.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numba import njit

from .flow import (
    COEFFICIENTS,
    LAW_ISO6358,
    LAW_ORIFICE,
    directed_flow,
    iso6358_coefficients,
    max_flow_slope_per_pa,
    orifice_coefficients,
    restriction_direction,
)
from .plant_parameters import PlantParameters, Restriction, ValveParameters

# --- state vector -----------------------------------------------------------------------
S_POSITION = 0  # piston position x [m]
S_VELOCITY = 1  # piston velocity [m/s]
S_PRESSURE_A = 2  # chamber a [Pa]
S_PRESSURE_B = 3  # chamber b [Pa]
S_PIPE_A = 4  # pipe a (between valve a and flow-control valve a) [Pa]
S_PIPE_B = 5
S_OPENING_A = 6  # spool opening of valve a, 0 (de-energised position) .. 1 (energised)
S_OPENING_B = 7
S_DELAY_A = 8  # time left before the spool of valve a starts to move [s]
S_DELAY_B = 9
S_GATE_A = 10  # last gate command of valve a (0 or 1)
S_GATE_B = 11
S_SUPPLY_MASS = 12  # air mass drawn from the supply since reset [kg]
S_TIME = 13  # plant time [s]
S_FORCE = 14  # net pneumatic force of the last step [N]
STATE_SIZE = 15

# --- parameter vector -------------------------------------------------------------------
(
    P_STROKE,
    P_AREA_A,
    P_AREA_B,
    P_DEAD_A,
    P_DEAD_B,
    P_SUPPLY,
    P_AMBIENT,
    P_R,
    P_TEMPERATURE,
    P_HEAT_RATIO,
    P_N,
    P_N_PIPE,
    P_RHO0,
    P_T0,
    P_LAMINAR,
    P_MASS,
    P_LOAD,
    P_FS_POS,
    P_FS_NEG,
    P_VLIM_POS,
    P_VLIM_NEG,
    P_STICK_RATIO,
    P_CP0,
    P_CP1,
    P_CP2,
    P_CN0,
    P_CN1,
    P_CN2,
    P_WIRING,
    P_LAW,
    P_SUBSTEPS,
) = range(31)
P_VALVE_A = 31  # supply path (1-2) coefficients, exhaust path (2-3) coefficients, 3 dynamics
RESTRICTION = 2 * COEFFICIENTS  # coefficients of both directions of one restriction
V_SUPPLY, V_EXHAUST = 0, RESTRICTION
V_OPEN_DELAY, V_CLOSE_DELAY, V_SWITCH = 2 * RESTRICTION, 2 * RESTRICTION + 1, 2 * RESTRICTION + 2
V_STUCK = 2 * RESTRICTION + 3  # -1: works; 0: stuck de-energised; 1: stuck energised
VALVE_SIZE = 2 * RESTRICTION + 4
P_VALVE_B = P_VALVE_A + VALVE_SIZE
P_FCV_A = (
    P_VALVE_B + VALVE_SIZE
)  # enabled, path coefficients (1 = pipe side, 2 = chamber side), 1 / pipe volume
F_PATH, F_INVERSE_VOLUME = 1, 1 + RESTRICTION
FCV_SIZE = 2 + RESTRICTION
P_FCV_B = P_FCV_A + FCV_SIZE
P_LEAKS = P_FCV_B + FCV_SIZE  # flag, then leak a-b, a-atmosphere, b-atmosphere coefficients
P_LEAK_AB, P_LEAK_A, P_LEAK_B = (
    P_LEAKS + 1,
    P_LEAKS + 1 + RESTRICTION,
    P_LEAKS + 1 + 2 * RESTRICTION,
)
P_FRICTION_SCALE = P_LEAKS + 1 + 3 * RESTRICTION
PARAMETER_SIZE = P_FRICTION_SCALE + 1
WIRING_THREE_WAY = 0  # a 3/2 valve per chamber: energised = supply, de-energised = exhaust
WIRING_INLET_OUTLET = (
    1  # chamber a: 2/2 inlet valve a, 2/2 outlet valve b; chamber b held at supply
)


def _restriction_coefficients(r: Restriction, p: PlantParameters) -> list[float]:
    g = p.gas
    blocks = []
    for size, ratio in ((r.size_12, r.critical_ratio_12), (r.size_21, r.critical_ratio_21)):
        if p.flow_law == 'iso6358':
            blocks += list(
                iso6358_coefficients(
                    size,
                    ratio,
                    g.temperature_k,
                    g.reference_density_kg_per_m3,
                    g.reference_temperature_k,
                    p.laminar_ratio,
                )
            )
        else:
            blocks += list(
                orifice_coefficients(
                    size,
                    g.temperature_k,
                    g.heat_capacity_ratio,
                    g.gas_constant_j_per_kg_k,
                    p.laminar_ratio,
                )
            )
    return blocks


def _valve_values(v: ValveParameters, p: PlantParameters) -> list[float]:
    return (
        _restriction_coefficients(v.supply_path, p)
        + _restriction_coefficients(v.exhaust_path, p)
        + [
            v.opening_delay_s,
            v.closing_delay_s,
            v.switching_time_s,
            {'none': -1.0, 'de_energised': 0.0, 'energised': 1.0}[v.stuck],
        ]
    )


def pack_parameters(p: PlantParameters) -> np.ndarray:
    """The kernel's parameter vector for ``p`` (substeps included)."""
    c, g, f = p.cylinder, p.gas, p.friction
    values = [
        c.stroke_m,
        c.piston_area_a_m2,
        c.piston_area_b_m2,
        c.dead_volume_a_m3,
        c.dead_volume_b_m3,
        p.supply_pressure_pa,
        p.ambient_pressure_pa,
        g.gas_constant_j_per_kg_k,
        g.temperature_k,
        g.heat_capacity_ratio,
        g.polytropic_index,
        g.pipe_polytropic_index,
        g.reference_density_kg_per_m3,
        g.reference_temperature_k,
        p.laminar_ratio,
        p.moving_mass_kg,
        p.external_force_n,
        f.static_positive_n,
        f.static_negative_n,
        f.limit_speed_positive_m_per_s,
        f.limit_speed_negative_m_per_s,
        f.stick_speed_ratio,
        *f.curve_positive,
        *f.curve_negative,
        float(WIRING_THREE_WAY if p.wiring == 'three_way_per_chamber' else WIRING_INLET_OUTLET),
        float(LAW_ISO6358 if p.flow_law == 'iso6358' else LAW_ORIFICE),
        float(pressure_substeps(p)),
    ]
    values += _valve_values(p.valve_a, p) + _valve_values(p.valve_b, p)
    for fcv in (p.flow_control_a, p.flow_control_b):
        inverse_volume = 1.0 / fcv.pipe_volume_m3 if fcv.enabled else 0.0
        values += [
            1.0 if fcv.enabled else 0.0,
            *_restriction_coefficients(fcv.path, p),
            inverse_volume,
        ]
    leaks = (
        p.leak_ab_conductance_m3_per_s_pa,
        p.leak_a_conductance_m3_per_s_pa,
        p.leak_b_conductance_m3_per_s_pa,
    )
    values.append(1.0 if any(c > 0.0 for c in leaks) else 0.0)
    iso_law = dataclasses.replace(
        p, flow_law='iso6358'
    )  # leaks are ISO 6358 orifices whatever the valves are
    for conductance in leaks:
        ratio = p.leak_critical_ratio
        values += _restriction_coefficients(
            Restriction(max(conductance, 1e-30), ratio, max(conductance, 1e-30), ratio), iso_law
        )
    values.append(p.friction_scale)
    packed = np.array(values, dtype=np.float64)
    assert packed.shape == (PARAMETER_SIZE,)
    return packed


def pressure_substeps(p: PlantParameters) -> int:
    """Explicit pressure sub-steps per integration step so that ``lambda_max * h_sub <= 1``.

    Heun is stable up to 2 and free of sign flips up to 1.
    """
    g = p.gas
    law = LAW_ISO6358 if p.flow_law == 'iso6358' else LAW_ORIFICE

    def path_slope(r: Restriction) -> float:
        c = np.array(_restriction_coefficients(r, p))
        return max(
            max_flow_slope_per_pa(law, c[:COEFFICIENTS]),
            max_flow_slope_per_pa(law, c[COEFFICIENTS:]),
        )

    rt = g.gas_constant_j_per_kg_k * g.temperature_k
    worst = 0.0
    for valve, fcv, dead in (
        (p.valve_a, p.flow_control_a, p.cylinder.dead_volume_a_m3),
        (p.valve_b, p.flow_control_b, p.cylinder.dead_volume_b_m3),
    ):
        valve_slope = path_slope(valve.supply_path) + path_slope(valve.exhaust_path)
        if p.wiring == 'inlet_outlet_chamber_a':  # both valves act on chamber a
            valve_slope = path_slope(p.valve_a.supply_path) + path_slope(p.valve_b.exhaust_path)
        if fcv.enabled:
            fcv_slope = path_slope(fcv.path)
            worst = max(
                worst,
                g.pipe_polytropic_index * rt / fcv.pipe_volume_m3 * (valve_slope + fcv_slope),
            )
            worst = max(worst, g.polytropic_index * rt / dead * fcv_slope)
        else:
            worst = max(worst, g.polytropic_index * rt / dead * valve_slope)
    for leak, dead in (
        (
            p.leak_ab_conductance_m3_per_s_pa + p.leak_a_conductance_m3_per_s_pa,
            p.cylinder.dead_volume_a_m3,
        ),
        (
            p.leak_ab_conductance_m3_per_s_pa + p.leak_b_conductance_m3_per_s_pa,
            p.cylinder.dead_volume_b_m3,
        ),
    ):
        if leak > 0.0:
            worst = max(
                worst,
                g.polytropic_index
                * rt
                / dead
                * (leak / (1.0 - p.laminar_ratio))
                * g.reference_density_kg_per_m3,
            )
    return max(1, math.ceil(worst * p.integration_step_s / 1.0))


# --- the compiled kernel ------------------------------------------------------------------
# Laid out for speed: a step reads the parameters it needs before it branches, LLVM inlines
# the helpers (see the package's ``__init__``), and each flow law and leak setting has a
# compiled pressure sub-step of its own (the law a constant there). bench_plant.py: 36 ns per
# integration step (115 ns with the helpers as calls and reads inside their branches, bit for
# bit the same results).


class FrictionLaw(NamedTuple):
    """The friction law and the moving mass as one step reads them (Locateli Fig. 2-3)."""

    static_positive_n: float
    static_negative_n: float
    limit_speed_positive_m_per_s: float
    limit_speed_negative_m_per_s: float
    stick_speed_ratio: float
    curve_positive: tuple[float, float, float]  # c0 [N], c1 [N s/m], c2 [N s^2/m^2]
    curve_negative: tuple[float, float, float]
    scale: float
    moving_mass_kg: float


@njit(cache=True, error_model='numpy')
def _friction_of(pr: np.ndarray) -> FrictionLaw:
    """The friction law and the mass, read once per step (see :func:`_sliding_friction`)."""
    return FrictionLaw(
        pr[P_FS_POS],
        pr[P_FS_NEG],
        pr[P_VLIM_POS],
        pr[P_VLIM_NEG],
        pr[P_STICK_RATIO],
        (pr[P_CP0], pr[P_CP1], pr[P_CP2]),
        (pr[P_CN0], pr[P_CN1], pr[P_CN2]),
        pr[P_FRICTION_SCALE],
        pr[P_MASS],
    )


@njit(cache=True, error_model='numpy')
def _sliding_friction(speed: float, direction: float, law: FrictionLaw) -> float:
    """Friction magnitude [N] while sliding at ``speed`` >= 0 in ``direction`` (+1 or -1).

    Locateli Fig. 2-3: the static friction F_s up to the stick speed v0 (trajectory C/D),
    then linear down to curve A at the limit speed (trajectory B), curve A above it.
    """
    positive = direction > 0.0
    static = law.static_positive_n if positive else law.static_negative_n
    limit = law.limit_speed_positive_m_per_s if positive else law.limit_speed_negative_m_per_s
    c0, c1, c2 = law.curve_positive if positive else law.curve_negative
    scale = law.scale
    if speed >= limit:
        return scale * (c0 + c1 * speed + c2 * speed * speed)
    stick = law.stick_speed_ratio * limit
    if speed <= stick:
        return scale * static
    at_limit = c0 + c1 * limit + c2 * limit * limit
    return scale * (static + (at_limit - static) * (speed - stick) / (limit - stick))


@njit(cache=True, error_model='numpy')
def _static_friction(direction: float, law: FrictionLaw) -> float:
    """Static friction [N] against motion in ``direction`` (+1 or -1)."""
    return law.scale * (law.static_positive_n if direction > 0.0 else law.static_negative_n)


@njit(cache=True, error_model='numpy')
def _from_rest(applied_force: float, h: float, law: FrictionLaw) -> tuple[float, float]:
    """``(v_new, dx)`` after ``h`` from rest: stuck unless the force exceeds static friction."""
    direction = 1.0 if applied_force >= 0.0 else -1.0
    static = _static_friction(direction, law)
    if abs(applied_force) <= static:
        return 0.0, 0.0
    v_new = h * (applied_force - direction * static) / law.moving_mass_kg
    return v_new, 0.5 * v_new * h


@njit(cache=True, error_model='numpy')
def _motion_update(
    v: float, applied_force: float, h: float, law: FrictionLaw
) -> tuple[float, float]:
    """Velocity after ``h`` [s] of ``applied_force`` [N] against stick-slip friction, and distance.

    Stick is set-valued: a piston at rest stays there while the applied force is within the
    static friction. A sliding piston whose speed reaches zero inside the step stops at that
    instant (located exactly) and then sticks or slides the other way for the rest of the
    step. Returns ``(v_new, dx)``; ``dx`` is the trapezoid of the speed.
    """
    if v == 0.0:
        return _from_rest(applied_force, h, law)
    direction = 1.0 if v > 0.0 else -1.0
    friction = _sliding_friction(abs(v), direction, law)
    acceleration = (applied_force - direction * friction) / law.moving_mass_kg
    v_new = v + h * acceleration
    if v_new * direction > 0.0:
        return v_new, 0.5 * (v + v_new) * h
    to_rest = -v / acceleration  # in (0, h]: the instant the speed reaches zero
    v_after, dx_after = _from_rest(applied_force, h - to_rest, law)
    return v_after, 0.5 * v * to_rest + dx_after


@njit(cache=True, error_model='numpy')
def _spool_update(
    opening: float, delay: float, gate: float, h: float, switching: float
) -> tuple[float, float]:
    """Advance a spool opening by ``h``: wait out the delay, then travel at 1 / ``switching``
    time [s]."""
    if opening == gate:
        return opening, 0.0
    if delay >= h:
        return opening, delay - h
    moving = h - delay
    if switching <= 0.0:
        return gate, 0.0
    step = moving / switching
    if gate > opening:
        return min(gate, opening + step), 0.0
    return max(gate, opening - step), 0.0


@njit(cache=True, error_model='numpy')
def _mechanics_step(s: np.ndarray, pr: np.ndarray, h: float) -> tuple[float, float]:
    """The spools and the piston over one step ``h`` [s] (in place): implicit friction,
    trapezoidal position, inelastic stops. Returns the step's mean speed [m/s] and mid-step
    position [m], for the pressure sub-steps (volumes at the mid-step position)."""
    friction = _friction_of(pr)
    switching_a, switching_b = pr[P_VALVE_A + V_SWITCH], pr[P_VALVE_B + V_SWITCH]
    stroke, area_a, area_b = pr[P_STROKE], pr[P_AREA_A], pr[P_AREA_B]
    ambient, load = pr[P_AMBIENT], pr[P_LOAD]
    last_force = s[S_FORCE]
    s[S_OPENING_A], s[S_DELAY_A] = _spool_update(
        s[S_OPENING_A], s[S_DELAY_A], s[S_GATE_A], h, switching_a
    )
    s[S_OPENING_B], s[S_DELAY_B] = _spool_update(
        s[S_OPENING_B], s[S_DELAY_B], s[S_GATE_B], h, switching_b
    )
    force = s[S_PRESSURE_A] * area_a - s[S_PRESSURE_B] * area_b - ambient * (area_a - area_b)
    applied = force - load
    x = s[S_POSITION]
    v = s[S_VELOCITY]
    duration = h
    if v == 0.0:
        # breakaway within the last step: slide from the instant the force crossed static
        # friction
        direction = 1.0 if applied >= 0.0 else -1.0
        static = _static_friction(direction, friction)
        before = (last_force - load) * direction
        now = applied * direction
        if now > static >= before:
            duration = h + h * (now - static) / (now - before)
    s[S_FORCE] = force
    v, dx = _motion_update(v, applied, duration, friction)
    x_new = x + dx
    if x_new <= 0.0:
        x_new = 0.0
        if v < 0.0:
            v = 0.0
    elif x_new >= stroke:
        x_new = stroke
        if v > 0.0:
            v = 0.0
    s[S_POSITION] = x_new
    s[S_VELOCITY] = v
    return (x_new - x) / h, 0.5 * (x + x_new)


@njit(cache=True, error_model='numpy')
def _side_rates(
    side: int,
    chamber: float,
    pipe: float,
    opening_a: float,
    opening_b: float,
    inverse_volume: float,
    dv_dt: float,
    pr: np.ndarray,
    law: int,
) -> tuple[float, float, float]:
    """``(dp_chamber/dt, dp_pipe/dt, supply mass flow)`` of one side [Pa/s, Pa/s, kg/s]."""
    rt = pr[P_R] * pr[P_TEMPERATURE]
    n, n_pipe = pr[P_N], pr[P_N_PIPE]
    wiring = int(pr[P_WIRING])
    fcv = P_FCV_A + FCV_SIZE * side
    has_fcv = pr[fcv] > 0.0
    inverse_pipe_volume = pr[fcv + F_INVERSE_VOLUME]
    port = pipe if has_fcv else chamber
    three_way = wiring == WIRING_THREE_WAY
    valve = P_VALVE_A + VALVE_SIZE * side
    own_opening = opening_a if side == 0 else opening_b
    supply_opening = own_opening if three_way else opening_a
    exhaust_opening = 1.0 - own_opening if three_way else opening_b
    # the paths: a 3/2 valve's own, or (inlet/outlet, chamber a) valve a's supply path and
    # valve b's exhaust path
    exhaust_path = valve + V_EXHAUST if three_way else P_VALVE_B + V_EXHAUST
    supply = restriction_direction(pr[P_SUPPLY], port, pr, valve + V_SUPPLY)
    exhaust = restriction_direction(port, pr[P_AMBIENT], pr, exhaust_path)
    fcv_path = restriction_direction(pipe, chamber, pr, fcv + F_PATH)
    if wiring == WIRING_INLET_OUTLET and side == 1:
        # chamber b held at the supply pressure by the regulator: it supplies what the volume
        # change needs
        return 0.0, 0.0, chamber / rt * dv_dt
    q_supply = 0.0
    if supply_opening > 0.0:
        q_supply = supply_opening * directed_flow(law, supply)
    q_exhaust = 0.0
    if exhaust_opening > 0.0:
        q_exhaust = exhaust_opening * directed_flow(law, exhaust)
    if has_fcv:
        q_in = directed_flow(law, fcv_path)
        dpipe = n_pipe * rt * inverse_pipe_volume * (q_supply - q_exhaust - q_in)
    else:
        q_in = q_supply - q_exhaust
        dpipe = 0.0
    dchamber = n * inverse_volume * (rt * q_in - chamber * dv_dt)
    return dchamber, dpipe, q_supply


@njit(cache=True, error_model='numpy')
def _leak_rates(
    pa: float,
    pb: float,
    da: float,
    db: float,
    qb: float,
    inverse_va: float,
    inverse_vb: float,
    pr: np.ndarray,
) -> tuple[float, float, float]:
    """Add the leak flows (fault injection) to the chamber pressure rates and supply flow."""
    rt = pr[P_R] * pr[P_TEMPERATURE]
    n = pr[P_N]
    ambient = pr[P_AMBIENT]
    inlet_outlet = int(pr[P_WIRING]) == WIRING_INLET_OUTLET
    q_ab = directed_flow(LAW_ISO6358, restriction_direction(pa, pb, pr, P_LEAK_AB))
    q_a = directed_flow(LAW_ISO6358, restriction_direction(pa, ambient, pr, P_LEAK_A))
    q_b = directed_flow(LAW_ISO6358, restriction_direction(pb, ambient, pr, P_LEAK_B))
    da -= n * inverse_va * rt * (q_ab + q_a)
    if inlet_outlet:  # chamber b held by the regulator: it makes up the loss
        return da, db, qb + q_b - q_ab
    return da, db + n * inverse_vb * rt * (q_ab - q_b), qb


@njit(cache=True, error_model='numpy')
def _pressure_step(
    s: np.ndarray,
    pr: np.ndarray,
    h: float,
    dva_dt: float,
    dvb_dt: float,
    inverse_va: float,
    inverse_vb: float,
    law: int,
    leaks: bool,
) -> None:
    """Heun (explicit trapezoidal, 2nd order) sub-step of the pipe and chamber pressures over
    ``h`` [s] (in place), with the chamber volumes' rates [m^3/s] and inverses [1/m^3] of the
    step. ``law``: the flow law (a constant of the compiled loop); ``leaks``: whether the leak
    flows are computed.
    """
    oa, ob = s[S_OPENING_A], s[S_OPENING_B]
    pa, pb, ppa, ppb = s[S_PRESSURE_A], s[S_PRESSURE_B], s[S_PIPE_A], s[S_PIPE_B]
    da1, dpa1, qa1 = _side_rates(0, pa, ppa, oa, ob, inverse_va, dva_dt, pr, law)
    db1, dpb1, qb1 = _side_rates(1, pb, ppb, oa, ob, inverse_vb, dvb_dt, pr, law)
    if leaks:
        da1, db1, qb1 = _leak_rates(pa, pb, da1, db1, qb1, inverse_va, inverse_vb, pr)
    pa2, pb2 = pa + h * da1, pb + h * db1
    da2, dpa2, qa2 = _side_rates(0, pa2, ppa + h * dpa1, oa, ob, inverse_va, dva_dt, pr, law)
    db2, dpb2, qb2 = _side_rates(1, pb2, ppb + h * dpb1, oa, ob, inverse_vb, dvb_dt, pr, law)
    if leaks:
        da2, db2, qb2 = _leak_rates(pa2, pb2, da2, db2, qb2, inverse_va, inverse_vb, pr)
    s[S_PRESSURE_A] = pa + 0.5 * h * (da1 + da2)
    s[S_PRESSURE_B] = pb + 0.5 * h * (db1 + db2)
    s[S_PIPE_A] = ppa + 0.5 * h * (dpa1 + dpa2)
    s[S_PIPE_B] = ppb + 0.5 * h * (dpb1 + dpb2)
    s[S_SUPPLY_MASS] += 0.5 * h * (qa1 + qa2 + qb1 + qb2)


@njit(cache=True, error_model='numpy')
def advance(
    s: np.ndarray, pr: np.ndarray, gate_a: bool, gate_b: bool, duration_s: float, step_s: float
) -> None:
    """Integrate the plant state ``s`` (in place) for ``duration_s`` with the gates held.

    ``duration_s`` is split into equal steps no longer than ``step_s``, so the plant lands
    exactly on the next gate edge.
    """
    if duration_s <= 0.0:
        return
    steps = int(math.ceil(duration_s / step_s - 1e-9))
    h = duration_s / steps
    substeps = int(pr[P_SUBSTEPS])
    h_sub = h / substeps
    ga = 1.0 if gate_a else 0.0
    gb = 1.0 if gate_b else 0.0
    if pr[P_VALVE_A + V_STUCK] >= 0.0:
        ga = pr[P_VALVE_A + V_STUCK]
    if pr[P_VALVE_B + V_STUCK] >= 0.0:
        gb = pr[P_VALVE_B + V_STUCK]
    if ga != s[S_GATE_A]:
        s[S_DELAY_A] = pr[P_VALVE_A + V_OPEN_DELAY] if ga > 0.0 else pr[P_VALVE_A + V_CLOSE_DELAY]
        s[S_GATE_A] = ga
    if gb != s[S_GATE_B]:
        s[S_DELAY_B] = pr[P_VALVE_B + V_OPEN_DELAY] if gb > 0.0 else pr[P_VALVE_B + V_CLOSE_DELAY]
        s[S_GATE_B] = gb
    stroke, area_a, area_b = pr[P_STROKE], pr[P_AREA_A], pr[P_AREA_B]
    iso6358 = int(pr[P_LAW]) == LAW_ISO6358
    leaks = pr[P_LEAKS] > 0.0
    for _ in range(steps):
        dx_dt, x_mid = _mechanics_step(s, pr, h)
        # pneumatics over the same step, volumes at the mid-step position
        inverse_va = 1.0 / (pr[P_DEAD_A] + area_a * x_mid)
        inverse_vb = 1.0 / (pr[P_DEAD_B] + area_b * (stroke - x_mid))
        dva_dt, dvb_dt = area_a * dx_dt, -area_b * dx_dt
        for _ in range(substeps):  # a compiled sub-step per flow law and leak setting
            if iso6358 and not leaks:
                _pressure_step(
                    s, pr, h_sub, dva_dt, dvb_dt, inverse_va, inverse_vb, LAW_ISO6358, False
                )
            elif iso6358:
                _pressure_step(
                    s, pr, h_sub, dva_dt, dvb_dt, inverse_va, inverse_vb, LAW_ISO6358, True
                )
            elif not leaks:
                _pressure_step(
                    s, pr, h_sub, dva_dt, dvb_dt, inverse_va, inverse_vb, LAW_ORIFICE, False
                )
            else:
                _pressure_step(
                    s, pr, h_sub, dva_dt, dvb_dt, inverse_va, inverse_vb, LAW_ORIFICE, True
                )
        s[S_TIME] += h


@njit(cache=True, error_model='numpy')
def advance_many(
    states: np.ndarray,
    parameters: np.ndarray,
    gates: np.ndarray,
    durations_s: np.ndarray,
    step_s: float,
) -> None:
    """Integrate N cylinders, cylinder i for ``durations_s[i]`` [s] (shape (N,)).

    The cylinders are the rows of ``states`` / ``parameters``; ``gates``: (N, 2) bool.
    """
    for i in range(states.shape[0]):
        if durations_s[i] > 0.0:
            advance(states[i], parameters[i], gates[i, 0], gates[i, 1], durations_s[i], step_s)


#: Columns of :func:`advance_sampled`'s output.
SAMPLED_STATE = (S_POSITION, S_VELOCITY, S_PRESSURE_A, S_PRESSURE_B, S_FORCE)


@njit(cache=True, error_model='numpy')
def advance_sampled(
    s: np.ndarray,
    pr: np.ndarray,
    segment_end_s: np.ndarray,
    segment_gate_a: np.ndarray,
    segment_gate_b: np.ndarray,
    sample_time_s: np.ndarray,
    step_s: float,
    out: np.ndarray,
) -> None:
    """Integrate through gate segments and record the state at the sample times (in place).

    Segment ``i`` holds gates ``(segment_gate_a[i], segment_gate_b[i])`` until
    ``segment_end_s[i]`` [s, absolute plant time]; ``sample_time_s`` (sorted, within the
    segments) are the instants whose ``SAMPLED_STATE`` columns go to ``out[j, :]``.
    """
    j = 0
    n_samples = sample_time_s.shape[0]
    for i in range(segment_end_s.shape[0]):
        end = segment_end_s[i]
        while True:
            target = end
            if j < n_samples and sample_time_s[j] < end:
                target = sample_time_s[j]
            if target > s[S_TIME]:
                t_before = s[S_TIME]
                advance(s, pr, segment_gate_a[i], segment_gate_b[i], target - t_before, step_s)
                s[S_TIME] = target  # no round-off drift: the plant is exactly at the event time
            if j < n_samples and sample_time_s[j] <= target and target < end:
                for c in range(5):
                    out[j, c] = s[SAMPLED_STATE[c]]
                j += 1
            elif target >= end:
                break
    while j < n_samples and sample_time_s[j] <= s[S_TIME]:
        for c in range(5):
            out[j, c] = s[SAMPLED_STATE[c]]
        j += 1


@dataclass(frozen=True)
class PlantState:
    """A snapshot of the plant, SI units, absolute pressures."""

    time_s: float
    position_m: float
    velocity_m_per_s: float
    pressure_a_pa: float
    pressure_b_pa: float
    pipe_pressure_a_pa: float
    pipe_pressure_b_pa: float
    valve_opening_a: float
    valve_opening_b: float
    pneumatic_force_n: float
    supply_air_mass_kg: float


class Plant:
    """One cylinder with its valves. ``advance(duration_s, gate_a, gate_b)`` integrates it."""

    def __init__(self, parameters: PlantParameters) -> None:
        self.parameters = parameters
        self._packed = pack_parameters(parameters)
        self.state_vector = np.zeros(STATE_SIZE)
        self.reset()

    @property
    def packed_parameters(self) -> np.ndarray:
        """The kernel's parameter vector (for loops that call :func:`advance` directly)."""
        return self._packed

    @property
    def pressure_substeps(self) -> int:
        return int(self._packed[P_SUBSTEPS])

    def set_parameters(self, parameters: PlantParameters) -> None:
        """Change parameters at run time (faults, load, supply), keeping the state."""
        self.parameters = parameters
        self._packed[:] = pack_parameters(parameters)

    def reset(self) -> None:
        """Back to the initial conditions of the parameters (valves de-energised, at rest)."""
        p = self.parameters
        s = self.state_vector
        s[:] = 0.0
        s[S_POSITION] = p.initial_position_m
        s[S_PRESSURE_A] = p.initial_pressure_a_pa
        s[S_PRESSURE_B] = (
            p.supply_pressure_pa
            if p.wiring == 'inlet_outlet_chamber_a'
            else p.initial_pressure_b_pa
        )
        s[S_PIPE_A] = s[S_PRESSURE_A]
        s[S_PIPE_B] = s[S_PRESSURE_B]
        c = p.cylinder
        s[S_FORCE] = (
            s[S_PRESSURE_A] * c.piston_area_a_m2
            - s[S_PRESSURE_B] * c.piston_area_b_m2
            - p.ambient_pressure_pa * (c.piston_area_a_m2 - c.piston_area_b_m2)
        )

    def advance(self, duration_s: float, gate_a: bool, gate_b: bool) -> None:
        """Integrate for ``duration_s`` [s] with the solenoids energised (True) or not."""
        advance(
            self.state_vector,
            self._packed,
            bool(gate_a),
            bool(gate_b),
            float(duration_s),
            self.parameters.integration_step_s,
        )

    @property
    def time_s(self) -> float:
        return float(self.state_vector[S_TIME])

    def state(self) -> PlantState:
        s = self.state_vector
        return PlantState(
            time_s=float(s[S_TIME]),
            position_m=float(s[S_POSITION]),
            velocity_m_per_s=float(s[S_VELOCITY]),
            pressure_a_pa=float(s[S_PRESSURE_A]),
            pressure_b_pa=float(s[S_PRESSURE_B]),
            pipe_pressure_a_pa=float(s[S_PIPE_A]),
            pipe_pressure_b_pa=float(s[S_PIPE_B]),
            valve_opening_a=float(s[S_OPENING_A]),
            valve_opening_b=float(s[S_OPENING_B]),
            pneumatic_force_n=float(s[S_FORCE]),
            supply_air_mass_kg=float(s[S_SUPPLY_MASS]),
        )


class PlantArray:
    """N cylinders integrated together in one kernel call.

    For the IPA paper's 20-actuator seating system. Each cylinder has its own parameters (one
    integration step for all); ``gates`` is an (N, 2) bool array of valve a / valve b solenoid
    commands.
    """

    def __init__(self, parameters: list[PlantParameters]) -> None:
        if not parameters:
            raise ValueError('PlantArray needs at least one cylinder')
        steps = {p.integration_step_s for p in parameters}
        if len(steps) != 1:
            raise ValueError(
                f'all cylinders need the same integration_step_s, got {sorted(steps)}'
            )
        self.plants = [Plant(p) for p in parameters]
        self.step_s = steps.pop()
        self.states = np.stack([plant.state_vector for plant in self.plants])
        self.packed = np.stack([plant.packed_parameters for plant in self.plants])
        for i, plant in enumerate(self.plants):  # the plants now view rows of the shared arrays
            plant.state_vector = self.states[i]
            plant._packed = self.packed[i]
        self.gates = np.zeros((len(parameters), 2), dtype=bool)
        self._durations = np.zeros(len(parameters))  # reused by advance()

    def __len__(self) -> int:
        return len(self.plants)

    def reset(self) -> None:
        for plant in self.plants:
            plant.reset()

    def advance(self, duration_s: float | np.ndarray) -> None:
        """Integrate every cylinder for ``duration_s`` [s] with the current ``gates``.

        ``duration_s``: a float, or one per cylinder (shape (N,)).
        """
        if np.ndim(duration_s) == 0:
            durations = self._durations
            durations.fill(duration_s)
        else:
            durations = np.ascontiguousarray(duration_s, dtype=np.float64)
            if durations.shape != (len(self.plants),):
                raise ValueError(
                    f'one duration per cylinder ({len(self.plants)}) expected, '
                    f'got shape {durations.shape}'
                )
        advance_many(self.states, self.packed, self.gates, durations, self.step_s)

    def advance_cylinder(self, index: int, duration_s: float) -> None:
        """Integrate cylinder ``index`` alone for ``duration_s`` [s] with its current ``gates`` row
        (the others wait: bring them to the same time with a per-cylinder :meth:`advance`)."""
        self.plants[index].advance(duration_s, self.gates[index, 0], self.gates[index, 1])
