"""A cylinder in the terms of its datasheet -> the plant's areas and dead volumes.

Sign convention (the one of the whole project, stated once): chamber a grows with x. x = 0
is the end of the stroke where chamber a is smallest (the piston against the a-side end
cap), x runs positive towards the b-side end cap, up to the stroke L:
``V_a = V_a0 + A_a x``, ``V_b = V_b0 + A_b (L - x)``. With the rod in chamber b
(``cylinder.rod_side: b``, the usual choice) x = 0 is the retracted end and x > 0 extends
the rod; with ``rod_side: a`` x = 0 is the extended end and x > 0 retracts it.

The datasheet keys (all ``cylinder.``; SI units):

* ``bore_m`` (piston diameter D), ``rod_diameter_m`` (d; 0 for a rodless piston),
  ``second_rod_diameter_m`` (a double-rod cylinder's rod in the other chamber; default 0),
  ``rod_side`` (``a`` or ``b``: the chamber the rod passes through): the areas
  ``A_rod side = pi/4 (D^2 - d^2)``, ``A_other = pi/4 (D^2 - d_2^2)``;
* per chamber c in {a, b}: ``end_volume_c_m3`` (the volume left in the cylinder at that end
  of the stroke: cushion, port bore) and optionally the tube from the valve to the port,
  ``tube_c.inner_diameter_m`` and ``tube_c.length_m``: ``V_c0 = end volume + pi/4 d_t^2 l_t``.

Either form may be used per quantity, not both: ``bore_m`` with a ``piston_area_*_m2``, or
``end_volume_c_m3`` / ``tube_c.*`` with ``dead_volume_c_m3``, is refused naming both keys
(a rig like LASHIP whose paper gives the area keeps ``piston_area_*_m2``).
:func:`with_datasheet_geometry` turns a flat section with datasheet keys into one with the
plant's keys only (``piston_area_a_m2``, ``piston_area_b_m2``, ``dead_volume_a_m3``,
``dead_volume_b_m3``), so every reader downstream sees one form.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from .errors import ConfigError
from .parameter_reader import ParameterReader

__all__ = [
    'DATASHEET_KEYS',
    'ROD_SIDES',
    'DatasheetCylinder',
    'circle_area',
    'read_datasheet_cylinder',
    'with_datasheet_geometry',
]

ROD_SIDES = ('a', 'b')
_AREA_KEYS = ('bore_m', 'rod_diameter_m', 'second_rod_diameter_m', 'rod_side')


def _volume_keys(chamber: str) -> tuple[str, ...]:
    return (
        f'end_volume_{chamber}_m3',
        f'tube_{chamber}.inner_diameter_m',
        f'tube_{chamber}.length_m',
    )


#: Every datasheet key (with the ``cylinder.`` prefix).
DATASHEET_KEYS = tuple(
    f'cylinder.{key}' for key in (*_AREA_KEYS, *_volume_keys('a'), *_volume_keys('b'))
)


def circle_area(diameter_m: float) -> float:
    """``pi/4 d^2`` [m^2]."""
    return math.pi / 4.0 * diameter_m * diameter_m


@dataclass(frozen=True)
class DatasheetCylinder:
    """What a flat section gives in datasheet terms (None: given as plant keys instead)."""

    bore_m: float | None
    rod_diameter_m: float | None
    second_rod_diameter_m: float | None
    rod_side: str | None
    end_volume_m3: tuple[float | None, float | None]
    tube_volume_m3: tuple[float | None, float | None]
    areas_m2: tuple[float, float] | None  # (a, b), derived from the bore
    dead_volumes_m3: tuple[float | None, float | None]  # derived per chamber, else None


def _conflict(source: str, given: str, other: str, what: str) -> ConfigError:
    return ConfigError(
        source,
        given,
        f'{what} is given twice: by {given} and by {other}; give one of them',
    )


def read_datasheet_cylinder(params: Mapping[str, Any], *, source: str) -> DatasheetCylinder:
    """The datasheet keys of a flat section, checked, and the areas/volumes they give."""
    cyl = ParameterReader(params, source=source, prefix='cylinder.')
    areas = None
    bore = rod = second = side = None
    if cyl.has('bore_m'):
        for chamber in ROD_SIDES:
            if cyl.has(f'piston_area_{chamber}_m2'):
                raise _conflict(
                    source,
                    f'cylinder.piston_area_{chamber}_m2',
                    'cylinder.bore_m',
                    f'the piston area of chamber {chamber}',
                )
        bore = cyl.number('bore_m', positive=True, unit='m')
        rod = cyl.number('rod_diameter_m', minimum=0.0, unit='m')
        second = cyl.number('second_rod_diameter_m', 0.0, minimum=0.0, unit='m')
        for key, value in (('rod_diameter_m', rod), ('second_rod_diameter_m', second)):
            if value >= bore:
                raise ConfigError(
                    source,
                    f'cylinder.{key}',
                    f'a rod of {value} m does not fit the bore cylinder.bore_m ({bore} m)',
                )
        side = cyl.choice('rod_side', ROD_SIDES)
        rod_side_area = circle_area(bore) - circle_area(rod)
        other_area = circle_area(bore) - circle_area(second)
        areas = (rod_side_area, other_area) if side == 'a' else (other_area, rod_side_area)
    else:
        for key in _AREA_KEYS[1:]:
            if cyl.has(key):
                raise ConfigError(
                    source, f'cylinder.{key}', 'needs cylinder.bore_m (the areas come from it)'
                )
    ends: list[float | None] = []
    tubes: list[float | None] = []
    dead: list[float | None] = []
    for chamber in ROD_SIDES:
        end_key, tube_d_key, tube_l_key = _volume_keys(chamber)
        given = [key for key in (end_key, tube_d_key, tube_l_key) if cyl.has(key)]
        if not given:
            ends.append(None)
            tubes.append(None)
            dead.append(None)
            continue
        if cyl.has(f'dead_volume_{chamber}_m3'):
            raise _conflict(
                source,
                f'cylinder.dead_volume_{chamber}_m3',
                f'cylinder.{given[0]}',
                f'the dead volume of chamber {chamber}',
            )
        end = cyl.number(end_key, minimum=0.0, unit='m^3')
        tube = 0.0
        if cyl.has(tube_d_key) or cyl.has(tube_l_key):
            diameter = cyl.number(tube_d_key, positive=True, unit='m')
            length = cyl.number(tube_l_key, minimum=0.0, unit='m')
            tube = circle_area(diameter) * length
        if end + tube <= 0.0:
            raise ConfigError(
                source,
                f'cylinder.{end_key}',
                'the dead volume (end volume + tube) must be positive: a chamber is never empty',
            )
        ends.append(end)
        tubes.append(tube)
        dead.append(end + tube)
    return DatasheetCylinder(
        bore_m=bore,
        rod_diameter_m=rod,
        second_rod_diameter_m=second,
        rod_side=side,
        end_volume_m3=(ends[0], ends[1]),
        tube_volume_m3=(tubes[0], tubes[1]),
        areas_m2=areas,
        dead_volumes_m3=(dead[0], dead[1]),
    )


def with_datasheet_geometry(params: Mapping[str, Any], *, source: str) -> dict[str, Any]:
    """``params`` with the datasheet keys replaced by the plant's area and dead-volume keys.

    A section without datasheet keys comes back as a copy, unchanged. Problems (both forms
    for one chamber, a rod wider than the bore, ...) are one :class:`ConfigError`.
    """
    if not any(key in params for key in DATASHEET_KEYS):
        return dict(params)
    sheet = read_datasheet_cylinder(params, source=source)
    out = {key: value for key, value in params.items() if key not in DATASHEET_KEYS}
    if sheet.areas_m2 is not None:
        out['cylinder.piston_area_a_m2'], out['cylinder.piston_area_b_m2'] = sheet.areas_m2
    for chamber, volume in zip(ROD_SIDES, sheet.dead_volumes_m3, strict=True):
        if volume is not None:
            out[f'cylinder.dead_volume_{chamber}_m3'] = volume
    return out
