"""Mass flow through pneumatic restrictions.

Two laws, compiled with numba so the plant kernel can call them every step:

* ISO 6358 sonic conductance ``C`` [m^3/(s*Pa)] and critical pressure ratio ``b``
  (Locateli et al., eq. 1-2): ``q = C * rho0 * p_up * sqrt(T0 / T_up) * psi(p_down / p_up)``,
  ``psi = 1`` when choked (ratio <= b), ``sqrt(1 - ((ratio - b) / (1 - b))^2)`` when subsonic.
* The Sanville / Richer-Hurmuzlu orifice (Faudzi et al. 2012, eq. 8-10) with effective area
  ``Cf * Av`` [m^2]: choked ``Cf Av C1 p_up / sqrt(T)``, subsonic
  ``Cf Av C2 p_up / sqrt(T) * r^(1/k) * sqrt(1 - r^((k-1)/k))``, critical ratio
  ``Pcr = (2/(k+1))^(k/(k-1))``.

Both have an infinite slope at ``p_down / p_up -> 1``; above ``laminar_ratio`` the function is
replaced by the straight line to zero through its value at ``laminar_ratio`` (continuous,
finite slope), as Simscape's laminar region does. Pressures absolute [Pa], temperatures [K],
flows [kg/s].

A restriction is stored as six *coefficients* per direction (:func:`iso6358_coefficients`,
:func:`orifice_coefficients`), so that the kernel does no square root or division that does
not depend on the pressures.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

#: Default pressure ratio above which the flow is linearised to zero (see module docstring).
DEFAULT_LAMINAR_RATIO = 0.999
COEFFICIENTS = 6  # per direction of a restriction

LAW_ISO6358 = 0
LAW_ORIFICE = 1


def iso6358_coefficients(
    conductance_m3_per_s_pa: float,
    critical_ratio: float,
    upstream_temperature_k: float,
    reference_density_kg_per_m3: float,
    reference_temperature_k: float,
    laminar_ratio: float,
) -> np.ndarray:
    """``(gain, b, 1/(1-b), laminar_ratio, laminar_slope, 0)`` of one ISO 6358 flow direction."""
    gain = (
        conductance_m3_per_s_pa
        * reference_density_kg_per_m3
        * math.sqrt(reference_temperature_k / upstream_temperature_k)
    )
    s = (laminar_ratio - critical_ratio) / (1.0 - critical_ratio)
    slope = (
        math.sqrt(max(0.0, 1.0 - s * s)) / (1.0 - laminar_ratio)
        if laminar_ratio > critical_ratio
        else 1.0 / (1.0 - laminar_ratio)
    )
    return np.array(
        [gain, critical_ratio, 1.0 / (1.0 - critical_ratio), laminar_ratio, slope, 0.0]
    )


def orifice_coefficients(
    effective_area_m2: float,
    upstream_temperature_k: float,
    heat_capacity_ratio: float,
    gas_constant_j_per_kg_k: float,
    laminar_ratio: float,
) -> np.ndarray:
    """The coefficients of an orifice (Faudzi eq. 8-10).

    ``(choked gain, Pcr, subsonic gain, k, laminar_ratio, laminar_slope)``.
    """
    k, r_gas = heat_capacity_ratio, gas_constant_j_per_kg_k
    scale = effective_area_m2 / math.sqrt(upstream_temperature_k)
    c1 = math.sqrt(k / r_gas * (2.0 / (k + 1.0)) ** ((k + 1.0) / (k - 1.0)))
    c2 = math.sqrt(2.0 * k / (r_gas * (k - 1.0)))
    critical = (2.0 / (k + 1.0)) ** (k / (k - 1.0))
    at_limit = laminar_ratio ** (1.0 / k) * math.sqrt(1.0 - laminar_ratio ** ((k - 1.0) / k))
    return np.array(
        [scale * c1, critical, scale * c2, k, laminar_ratio, at_limit / (1.0 - laminar_ratio)]
    )


@njit(cache=True, error_model='numpy')
def _square_root(x: float) -> float:
    """The square root as the processor's instruction: ``x ** 0.5`` compiles to it, while
    ``math.sqrt`` compiles to a call of the C library's (which sets errno for x < 0). Both
    are correctly rounded: the same value."""
    return x**0.5


@njit(cache=True, error_model='numpy')
def flow_through(
    law: int,
    upstream_pressure_pa: float,
    downstream_pressure_pa: float,
    coefficients: tuple,
) -> float:
    """Mass flow [kg/s] from upstream to downstream (>= 0) of one flow direction whose six
    ``coefficients`` are given (:func:`iso6358_coefficients`, :func:`orifice_coefficients`)."""
    c0, c1, c2, c3, c4, c5 = coefficients
    if upstream_pressure_pa <= downstream_pressure_pa:
        return 0.0
    ratio = downstream_pressure_pa / upstream_pressure_pa
    if law == LAW_ISO6358:
        if ratio <= c1:
            return c0 * upstream_pressure_pa
        if ratio > c3:
            return c0 * upstream_pressure_pa * c4 * (1.0 - ratio)
        s = (ratio - c1) * c2
        return c0 * upstream_pressure_pa * _square_root(1.0 - s * s)
    if ratio <= c1:
        return c0 * upstream_pressure_pa
    k = c3
    if ratio > c4:
        return c2 * upstream_pressure_pa * c5 * (1.0 - ratio)
    return (
        c2
        * upstream_pressure_pa
        * ratio ** (1.0 / k)
        * _square_root(1.0 - ratio ** ((k - 1.0) / k))
    )


@njit(cache=True, error_model='numpy')
def one_way_flow(
    law: int, upstream_pressure_pa: float, downstream_pressure_pa: float, c: np.ndarray, o: int
) -> float:
    """Mass flow [kg/s] from upstream to downstream (>= 0) with coefficients ``c[o:o+6]``."""
    coefficients = (c[o], c[o + 1], c[o + 2], c[o + 3], c[o + 4], c[o + 5])
    return flow_through(law, upstream_pressure_pa, downstream_pressure_pa, coefficients)


@njit(cache=True, error_model='numpy')
def restriction_direction(p1_pa: float, p2_pa: float, c: np.ndarray, o: int) -> tuple:
    """The flow direction through a restriction between ports at ``p1_pa`` and ``p2_pa``:
    ``(sign, upstream [Pa], downstream [Pa], its six coefficients)``, from the coefficients
    ``c[o:o+6]`` for 1 -> 2 and ``c[o+6:o+12]`` for 2 -> 1.

    The coefficients are read whichever way the flow goes, before any branch on them (see
    the plant kernel's notes). With :func:`directed_flow`, the flow.
    """
    forward = p1_pa >= p2_pa
    k = o if forward else o + COEFFICIENTS
    coefficients = (c[k], c[k + 1], c[k + 2], c[k + 3], c[k + 4], c[k + 5])
    if forward:
        return 1.0, p1_pa, p2_pa, coefficients
    return -1.0, p2_pa, p1_pa, coefficients


@njit(cache=True, error_model='numpy')
def directed_flow(law: int, direction: tuple) -> float:
    """Signed mass flow [kg/s] from port 1 to port 2 (negative: from 2 to 1) of a
    :func:`restriction_direction`."""
    sign, upstream, downstream, coefficients = direction
    return sign * flow_through(law, upstream, downstream, coefficients)


def iso6358_mass_flow(
    upstream_pressure_pa: float,
    downstream_pressure_pa: float,
    conductance_m3_per_s_pa: float,
    critical_ratio: float,
    upstream_temperature_k: float,
    reference_density_kg_per_m3: float = 1.185,
    reference_temperature_k: float = 293.15,
    laminar_ratio: float = DEFAULT_LAMINAR_RATIO,
) -> float:
    """ISO 6358 mass flow [kg/s] from upstream to downstream (zero if downstream >= upstream)."""
    c = iso6358_coefficients(
        conductance_m3_per_s_pa,
        critical_ratio,
        upstream_temperature_k,
        reference_density_kg_per_m3,
        reference_temperature_k,
        laminar_ratio,
    )
    return float(one_way_flow(LAW_ISO6358, upstream_pressure_pa, downstream_pressure_pa, c, 0))


def orifice_mass_flow(
    upstream_pressure_pa: float,
    downstream_pressure_pa: float,
    effective_area_m2: float,
    upstream_temperature_k: float,
    heat_capacity_ratio: float = 1.4,
    gas_constant_j_per_kg_k: float = 287.0,
    laminar_ratio: float = DEFAULT_LAMINAR_RATIO,
) -> float:
    """Orifice mass flow [kg/s] (Faudzi eq. 8-10) with ``effective_area_m2 = Cf * Av``."""
    c = orifice_coefficients(
        effective_area_m2,
        upstream_temperature_k,
        heat_capacity_ratio,
        gas_constant_j_per_kg_k,
        laminar_ratio,
    )
    return float(one_way_flow(LAW_ORIFICE, upstream_pressure_pa, downstream_pressure_pa, c, 0))


def max_flow_slope_per_pa(law: int, c: np.ndarray) -> float:
    """Largest |dq/dp_down| [kg/(s*Pa)] of one flow direction: the slope of its laminar segment.

    The plant uses it to choose an explicit step that is stable for the smallest volume.
    """
    p_up = 1.0e5
    ratio = c[3] if law == LAW_ISO6358 else c[4]
    return float(one_way_flow(law, p_up, ratio * p_up, c, 0)) / (p_up * (1.0 - ratio))
