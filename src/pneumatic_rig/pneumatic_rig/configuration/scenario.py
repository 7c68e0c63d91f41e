"""Scenario files (``config/scenarios/<name>.yaml``): one run of a rig.

Format::

    scenario:
      description: LASHIP step of 10 mm (Locateli Fig. 6-10)
      rig: laship                 # a rig file name in config/, or a path (relative to this file)
      duration_s: 15.0
      mode: position              # position | force | open_loop (u = the reference, no controller)
      reference:                  # the reference node's parameters (pneumatic_rig_model.reference)
        kind: step
        initial_value: 0.070
        final_value: 0.080
        step_time_s: 3.0
      overrides:                  # optional: rig parameters per node, nested or dotted
        controller: {pid.p: 800.0}
      faults:                     # optional: timed faults (pneumatic_rig_model.faults)
        - {kind: valve_stuck_closed, target: b, start_s: 5.0, end_s: 8.0}
      paper:                      # optional: the paper's figures for `pneumatic-rig validate`
        source: Locateli Fig. 8
        steady_state_error_m: {max: 3.0e-4}
"""

from __future__ import annotations

import inspect
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from pneumatic_rig_model.cylinder_geometry import with_datasheet_geometry
from pneumatic_rig_model.errors import ConfigError
from pneumatic_rig_model.faults import Fault, faults_from_parameters, faults_to_parameters
from pneumatic_rig_model.modes import CONTROLLER_MODES
from pneumatic_rig_model.parameter_reader import ParameterReader, close_match
from pneumatic_rig_model.reference import (
    PROFILE_KINDS,
    MultiSine,
    MultiStep,
    Profile,
    Ramp,
    Sine,
    Step,
    reference_from_parameters,
)

from pneumatic_rig.configuration.rig_check import check_rig, setpoint_range
from pneumatic_rig.configuration.rig_file import (
    NODE_NAMES,
    check_groups,
    config_directory,
    expected_mapping,
    find_config_file,
    flatten,
    load_rig_file,
    read_yaml_file,
    resolve_rig_file,
)

SCENARIO_MODES = CONTROLLER_MODES
_SCENARIO_KEYS = {
    'description',
    'rig',
    'duration_s',
    'mode',
    'reference',
    'overrides',
    'paper',
    'faults',
}


@dataclass
class Scenario:
    """A loaded scenario: the rig's parameters per node with the overrides applied."""

    name: str
    path: Path
    description: str
    rig_path: Path
    duration_s: float
    mode: str
    reference: Profile
    reference_parameters: dict[str, Any]  # flat, 'reference.' prefix
    nodes: dict[
        str, dict[str, Any]
    ]  # node name -> flat parameters (with /** merged and overrides applied)
    paper: dict[str, Any] = field(default_factory=dict)
    faults: list[Fault] = field(default_factory=list)


def scenario_directory() -> Path:
    return config_directory() / 'scenarios'


def available_scenarios() -> list[str]:
    return sorted(path.stem for path in scenario_directory().glob('*.yaml'))


def resolve_scenario(name_or_path: str) -> Path:
    """A scenario name from ``config/scenarios/`` or a path -> the file."""
    found = find_config_file(name_or_path, scenario_directory())
    if found is None:
        known = available_scenarios()
        raise ConfigError(
            name_or_path,
            '',
            f'no such scenario file or name{close_match(name_or_path, known)} '
            f'(known: {", ".join(known)})',
        )
    return found


def load_scenario(name_or_path: str) -> Scenario:
    """Load and validate a scenario; a problem is one :class:`ConfigError` naming file and key."""
    path = resolve_scenario(name_or_path)
    source = str(path)
    document = read_yaml_file(path)
    if not isinstance(document, Mapping):
        raise ConfigError(
            source, '<top level>', expected_mapping('a mapping with one key, scenario', document)
        )
    for key in document:
        if key != 'scenario':
            raise ConfigError(
                source,
                str(key),
                'unknown top-level key: a scenario file holds one key, scenario (a mapping)',
            )
    if 'scenario' not in document:
        raise ConfigError(source, 'scenario', 'missing: a scenario file holds one key, scenario')
    body = document['scenario']
    if not isinstance(body, Mapping):
        raise ConfigError(source, 'scenario', expected_mapping('a mapping', body))
    for key in body:
        if key not in _SCENARIO_KEYS:
            raise ConfigError(
                source,
                f'scenario.{key}',
                f'unknown key (known: {", ".join(sorted(_SCENARIO_KEYS))})',
            )
    flat = flatten(
        {k: v for k, v in body.items() if k in ('duration_s', 'mode', 'rig', 'description')},
        source=source,
        prefix='scenario.',
    )
    reader = ParameterReader(flat, source=source, prefix='scenario.')
    rig_name = body.get('rig')
    if not isinstance(rig_name, str):
        raise ConfigError(source, 'scenario.rig', 'expected a rig file name (e.g. laship) or path')
    relative = path.parent / rig_name
    try:
        rig_path = relative if relative.is_file() else resolve_rig_file(rig_name)
    except ConfigError as error:  # which scenario asked for it, and where a path was looked for
        raise ConfigError(
            source,
            'scenario.rig',
            f'{rig_name}: {error.reason} (a path: beside {path.parent} or from the current '
            'directory)',
        ) from None
    nodes = load_rig_file(rig_path)
    overrides = body.get('overrides', {}) or {}
    if not isinstance(overrides, Mapping):
        raise ConfigError(
            source,
            'scenario.overrides',
            expected_mapping('a mapping of node names to parameters', overrides),
        )
    for node, values in overrides.items():
        if node not in NODE_NAMES:
            raise ConfigError(
                source,
                f'scenario.overrides.{node}',
                f'unknown node (known: {", ".join(NODE_NAMES)})',
            )
        where = f'scenario.overrides.{node}'
        if not isinstance(values, Mapping):
            raise ConfigError(source, where, expected_mapping('a mapping of parameters', values))
        flat = flatten(values, source=source)
        check_groups(flat, node, source=source, where=f'{where}.')
        nodes[node].update(flat)
    # a cylinder given by its datasheet: every node sees the derived areas and dead volumes
    # (the nodes' params files then hold one form; pneumatic_rig_model.cylinder_geometry)
    geometry_source = (
        f'{rig_path} (with the overrides of {source})' if overrides else str(rig_path)
    )
    for node in list(nodes):
        nodes[node] = with_datasheet_geometry(nodes[node], source=geometry_source)
    reference_tree = body.get('reference')
    if not isinstance(reference_tree, Mapping):
        raise ConfigError(
            source,
            'scenario.reference',
            expected_mapping(
                'a mapping (kind: step | multi_step | sine | multi_sine | ramp, ...)',
                reference_tree,
            ),
        )
    reference_parameters = flatten(reference_tree, source=source, prefix='reference.')
    try:
        profile = reference_from_parameters(
            reference_parameters, source=source, prefix='reference.'
        )
    except ConfigError as error:  # the key as the scenario file spells it, as every other
        raise ConfigError(source, f'scenario.{error.key}', error.reason) from None
    nodes['reference'].update(reference_parameters)
    mode = reader.choice('mode', SCENARIO_MODES)
    if mode != 'open_loop':
        nodes['controller']['mode'] = mode
    check_rig(
        nodes,
        source=f'{rig_path} (with the overrides of {source})' if overrides else str(rig_path),
    )
    duration_s = reader.number('duration_s', positive=True, unit='s')
    check_setpoints(
        nodes,
        mode=mode,
        duration_s=duration_s,
        source=source,
        key_prefix='scenario.',
        profile=profile,
    )
    faults = faults_from_parameters(body.get('faults', []) or [], source=source)
    check_faults(faults, duration_s, source=source)
    if faults:  # the graph's plant_simulator applies them from its parameters
        nodes['plant_simulator'].update(faults_to_parameters(faults))
    paper = body.get('paper', {}) or {}
    if not isinstance(paper, Mapping):
        raise ConfigError(source, 'scenario.paper', expected_mapping('a mapping', paper))
    return Scenario(
        name=path.stem,
        path=path,
        description=str(body.get('description', '')),
        rig_path=rig_path,
        duration_s=duration_s,
        mode=mode,
        reference=profile,
        reference_parameters=reference_parameters,
        nodes=nodes,
        paper=dict(paper),
        faults=faults,
    )


# --------------------------------------------------------------------------- setpoints


@dataclass(frozen=True)
class Extreme:
    """One extreme of a reference over a run: ``value`` at ``t_s``, set by ``field``."""

    value: float
    t_s: float
    field: str  # the profile's parameter that sets it (``final_value``, ``values``, ...)
    element: int | None = None  # of a list-valued field


#: Samples per period of the fastest component when a multi-sine is searched for its peaks.
_SAMPLES_PER_PERIOD = 64
_MAX_SAMPLES = 2_000_000


def _sine_extremes(profile: Sine, t0: float, t1: float) -> tuple[float, float, float, float]:
    """(min, t of min, max, t of max) of the sine part over [t0, t1] (t0 >= start)."""
    omega = 2.0 * math.pi * profile.frequency_hz

    def theta(t: float) -> float:
        return omega * (t - profile.start_time_s) + profile.phase_rad

    candidates = [t0, t1]
    for target in (math.pi / 2.0, -math.pi / 2.0):  # sin = +-1
        k = math.ceil((theta(t0) - target) / (2.0 * math.pi))
        t = profile.start_time_s + (target + 2.0 * math.pi * k - profile.phase_rad) / omega
        if t0 <= t <= t1:
            candidates.append(t)
    values = [(profile.value(t), t) for t in candidates]
    low, high = min(values), max(values)
    return low[0], low[1], high[0], high[1]


def _multisine_extremes(
    profile: MultiSine, t0: float, t1: float
) -> tuple[float, float, float, float]:
    """(min, t, max, t) of the multi-sine over [t0, t1]: a grid, then a fine grid around its
    extremes; beyond ``_MAX_SAMPLES`` the bound offset -+ sum |A_i| (the sines aligned)."""
    count = math.ceil((t1 - t0) * max(profile.frequencies_hz) * _SAMPLES_PER_PERIOD) + 1
    if count > _MAX_SAMPLES:
        reach = sum(abs(a) for a in profile.amplitudes)
        return profile.offset - reach, t0, profile.offset + reach, t0
    times = np.linspace(t0, t1, max(count, 2))
    values = profile.values(times)
    step = times[1] - times[0]
    found = []
    for index in (int(np.argmin(values)), int(np.argmax(values))):
        fine = np.linspace(max(t0, times[index] - step), min(t1, times[index] + step), 1001)
        found.append((fine, profile.values(fine)))
    (low_t, low_v), (high_t, high_v) = found
    lo, hi = int(np.argmin(low_v)), int(np.argmax(high_v))
    return float(low_v[lo]), float(low_t[lo]), float(high_v[hi]), float(high_t[hi])


def reference_extremes(profile: Profile, duration_s: float) -> tuple[Extreme, Extreme]:
    """The lowest and highest value ``profile`` takes over a run from 0 to ``duration_s``.

    Steps and multi-steps: the levels held at some time of the run (the initial value only
    if the first change comes after 0, a level only if its time is within the run); a ramp:
    its values at 0 and at the end (it is monotonic); a sine: the offset before its start,
    then its exact extremes over the rest of the run; a multi-sine: searched on a grid of 64
    samples per period of its fastest component, refined around the extremes found.
    """
    d = duration_s
    found: list[Extreme] = []
    if isinstance(profile, Step):
        if profile.step_time_s > 0.0:
            found.append(Extreme(profile.initial_value, 0.0, 'initial_value'))
        if profile.step_time_s <= d:
            t = max(0.0, profile.step_time_s)
            found.append(Extreme(profile.final_value, t, 'final_value'))
    elif isinstance(profile, MultiStep):
        times = profile.times_s
        if times[0] > 0.0:
            found.append(Extreme(profile.initial_value, 0.0, 'initial_value'))
        for index, (t, level) in enumerate(zip(times, profile.levels, strict=True)):
            held = index + 1 == len(times) or times[index + 1] > 0.0
            if t <= d and held:
                found.append(Extreme(level, max(0.0, t), 'values', index))
    elif isinstance(profile, Ramp):
        at_end = 'initial_value' if d <= profile.start_time_s else 'final_value'
        found.append(Extreme(profile.value(0.0), 0.0, 'initial_value'))
        found.append(Extreme(profile.value(d), d, at_end))
    elif isinstance(profile, (Sine, MultiSine)):
        start = profile.start_time_s
        if start > 0.0:
            found.append(Extreme(profile.offset, 0.0, 'offset'))
        if start <= d:
            t0 = max(0.0, start)
            if isinstance(profile, Sine):
                low, t_low, high, t_high = _sine_extremes(profile, t0, d)
                field_name = 'amplitude'
            else:
                low, t_low, high, t_high = _multisine_extremes(profile, t0, d)
                field_name = 'amplitudes'
            found.append(Extreme(low, t_low, field_name))
            found.append(Extreme(high, t_high, field_name))
    else:  # pragma: no cover - a kind added to the core without its extremes here
        values = profile.values(np.linspace(0.0, d, 10_001))
        found.append(Extreme(float(values.min()), 0.0, 'kind'))
        found.append(Extreme(float(values.max()), 0.0, 'kind'))
    if not found:  # a run of length 0 before every change: the value at 0
        found.append(Extreme(profile.value(0.0), 0.0, 'kind'))
    return min(found, key=lambda e: e.value), max(found, key=lambda e: e.value)


def check_setpoints(
    nodes: Mapping[str, Mapping[str, Any]],
    *,
    mode: str,
    duration_s: float,
    source: str,
    key_prefix: str = '',
    profile: Profile | None = None,
) -> None:
    """Refuse a reference that leaves what the rig can follow during the run.

    ``nodes`` the rig's flat parameters per node (the reference's ``reference.*`` in
    ``nodes['reference']``, read as the reference node reads them: the fields of its kind),
    ``mode`` the scenario's. Position: every value within the stroke; force: within the
    force the rig can make (:func:`~pneumatic_rig.configuration.rig_check.setpoint_range`);
    open loop: not checked (u is clipped to [-1, 1]). The extremes are those of the whole
    run (:func:`reference_extremes`). Otherwise the graph's controller would reject the
    setpoint and hold the last valid one while ``simulate`` drove into the end stop (or
    saturated): one :class:`ConfigError` naming ``source`` and ``key_prefix +
    'reference.<field>'`` instead, in every mode.
    """
    limits = setpoint_range(nodes, mode)
    if limits is None:
        return
    if profile is None:
        profile = _reference_profile(nodes.get('reference', {}), source, key_prefix)
    for extreme in reference_extremes(profile, duration_s):
        if limits.low <= extreme.value <= limits.high:
            continue
        element = '' if extreme.element is None else f' (element {extreme.element})'
        key = f'{key_prefix}reference.{extreme.field}'
        raise ConfigError(
            source,
            key,
            f'the reference reaches {extreme.value:g} {limits.unit}{element} at t = '
            f'{extreme.t_s:g} s, outside {limits.what}: {limits.text()} in {mode} mode '
            '(the controller would reject it and hold)',
        )


def check_faults(faults: Sequence[Fault], duration_s: float, *, source: str) -> None:
    """Refuse a fault that starts at or after the run's end (``duration_s`` [s]): it would
    never act. One :class:`ConfigError` naming ``scenario.faults[k].start_s``."""
    for k, fault in enumerate(faults):
        if fault.start_s >= duration_s:
            raise ConfigError(
                source,
                f'scenario.faults[{k}].start_s',
                f"{fault.start_s:g} s: at or after the run's end ({duration_s:g} s), so it "
                'would never act',
            )


def _reference_profile(flat: Mapping[str, Any], source: str, key_prefix: str) -> Profile:
    kind = flat.get('reference.kind')
    keys = {'reference.kind'}
    if isinstance(kind, str) and kind in PROFILE_KINDS:
        keys |= {f'reference.{name}' for name in inspect.signature(PROFILE_KINDS[kind]).parameters}
    ours = {key: value for key, value in flat.items() if key in keys}
    try:
        return reference_from_parameters(ours, source=source, prefix='reference.')
    except ConfigError as error:
        raise ConfigError(source, key_prefix + error.key, error.reason) from None
