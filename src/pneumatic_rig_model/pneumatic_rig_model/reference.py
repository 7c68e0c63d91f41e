"""Reference (setpoint) profiles: value in SI units (m, or N in force mode) against time.

Profiles of the papers' scenarios: steps (LASHIP Fig. 6: 10 mm and 2 mm steps; IPA
Fig. 7), a sine (LASHIP Fig. 11: 8 mm amplitude at 0.05 Hz), plus multi-step, multi-sine
and ramp. Each profile is a frozen dataclass with

* ``value(t_s)``: plain-float evaluation at one time [s] (cheap enough for every
  controller step);
* ``values(t)``: vectorised evaluation on a NumPy array of times [s], same shape.

A non-finite time raises ``ValueError``. Constructors validate their arguments
(``ValueError`` naming the argument); :func:`reference_from_parameters` builds a profile
from flat ROS-style parameters and raises :class:`~pneumatic_rig_model.errors.ConfigError`
naming the key.
"""

from __future__ import annotations

import array
import math
from abc import ABC, abstractmethod
from bisect import bisect_right
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, fields
from typing import Any, ClassVar

import numpy as np
import numpy.typing as npt

from pneumatic_rig_model.errors import ConfigError
from pneumatic_rig_model.parameter_reader import require_float

__all__ = [
    'PROFILE_KINDS',
    'MultiSine',
    'MultiStep',
    'Profile',
    'Ramp',
    'Sine',
    'Step',
    'reference_from_parameters',
]

_isfinite = math.isfinite
_sin = math.sin
_TWO_PI = 2.0 * math.pi


class _FieldError(ValueError):
    """A ``ValueError`` that remembers which constructor argument it is about."""

    def __init__(self, field: str, message: str) -> None:
        self.field = field
        self.reason = message
        super().__init__(f'{field}: {message}')


def _number(field: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise _FieldError(field, f'expected a number, got {type(value).__name__} {value!r}')
    value = float(value)
    if not _isfinite(value):
        raise _FieldError(field, f'expected a finite number, got {value!r}')
    return value


def _every_field_a_number(profile: Profile) -> None:
    """Replace each field of the frozen dataclass ``profile`` by :func:`_number` of it."""
    for f in fields(profile):
        object.__setattr__(profile, f.name, _number(f.name, getattr(profile, f.name)))


def _numbers(field: str, value: Any) -> tuple[float, ...]:
    if isinstance(value, (str, bytes)) or not isinstance(
        value, (Sequence, array.array, np.ndarray)
    ):
        raise _FieldError(
            field, f'expected a list of numbers, got {type(value).__name__} {value!r}'
        )
    if len(value) == 0:
        raise _FieldError(field, 'expected a non-empty list of numbers, got []')
    out = []
    for index, item in enumerate(value):
        try:
            out.append(_number(field, item))
        except _FieldError as error:
            raise _FieldError(field, f'element {index}: {error.reason}') from None
    return tuple(out)


def _same_length(
    field: str, reference_field: str, a: tuple[float, ...], b: tuple[float, ...]
) -> None:
    if len(a) != len(b):
        raise _FieldError(
            field, f'expected {len(b)} elements (as many as {reference_field}), got {len(a)}'
        )


def _check_time(t_s: float) -> float:
    if not _isfinite(t_s):
        raise ValueError(f't_s must be finite, got {t_s!r}')
    return t_s


def _as_times(t: npt.ArrayLike) -> np.ndarray:
    times = np.asarray(t, dtype=np.float64)
    if not np.all(np.isfinite(times)):
        raise ValueError('t must hold finite times')
    return times


class Profile(ABC):
    """A reference profile: value [m or N] against time [s]."""

    #: Name of the profile in ``reference.kind``.
    kind: ClassVar[str]

    @abstractmethod
    def value(self, t_s: float) -> float:
        """Reference value at time ``t_s`` [s] (plain float math)."""

    @abstractmethod
    def values(self, t: npt.ArrayLike) -> np.ndarray:
        """Reference values at the times ``t`` [s]; float64 array of the same shape."""


@dataclass(frozen=True)
class Step(Profile):
    """``initial_value`` before ``step_time_s`` [s], ``final_value`` from it on."""

    kind: ClassVar[str] = 'step'

    initial_value: float
    final_value: float
    step_time_s: float

    def __post_init__(self) -> None:
        _every_field_a_number(self)

    def value(self, t_s: float) -> float:
        _check_time(t_s)
        return self.final_value if t_s >= self.step_time_s else self.initial_value

    def values(self, t: npt.ArrayLike) -> np.ndarray:
        times = _as_times(t)
        return np.where(times >= self.step_time_s, self.final_value, self.initial_value)


@dataclass(frozen=True, init=False)
class MultiStep(Profile):
    """Piecewise constant: ``initial_value`` before ``times_s[0]``, ``values[i]`` from
    ``times_s[i]`` [s] to the next time (the last one held forever).

    ``times_s`` strictly increasing, as many as ``values``, at least one. The
    ``values`` argument is stored as :attr:`levels` (``values`` is the vectorised method).
    """

    kind: ClassVar[str] = 'multi_step'

    initial_value: float
    times_s: tuple[float, ...]
    levels: tuple[float, ...]
    _times_array: np.ndarray = field(repr=False, compare=False)
    _levels_array: np.ndarray = field(repr=False, compare=False)

    def __init__(
        self, initial_value: float, times_s: Sequence[float], values: Sequence[float]
    ) -> None:
        object.__setattr__(self, 'initial_value', _number('initial_value', initial_value))
        times = _numbers('times_s', times_s)
        levels = _numbers('values', values)
        _same_length('values', 'times_s', levels, times)
        for index in range(1, len(times)):
            if not times[index] > times[index - 1]:
                raise _FieldError(
                    'times_s',
                    f'expected strictly increasing times, got {times[index - 1]!r} '
                    f'then {times[index]!r} (elements {index - 1}, {index})',
                )
        object.__setattr__(self, 'times_s', times)
        object.__setattr__(self, 'levels', levels)
        object.__setattr__(self, '_times_array', np.array(times))
        object.__setattr__(self, '_levels_array', np.array((self.initial_value,) + levels))

    def value(self, t_s: float) -> float:
        _check_time(t_s)
        index = bisect_right(self.times_s, t_s)
        return self.levels[index - 1] if index else self.initial_value

    def values(self, t: npt.ArrayLike) -> np.ndarray:
        times = _as_times(t)
        index = np.searchsorted(self._times_array, times, side='right')
        return self._levels_array[index]


@dataclass(frozen=True)
class Sine(Profile):
    """``offset`` before ``start_time_s``, then
    ``offset + amplitude * sin(2*pi*frequency_hz*(t - start_time_s) + phase_rad)``.

    ``frequency_hz`` > 0. With ``phase_rad = 0`` the profile is continuous at the start.
    """

    kind: ClassVar[str] = 'sine'

    offset: float
    amplitude: float
    frequency_hz: float
    phase_rad: float = 0.0
    start_time_s: float = 0.0

    def __post_init__(self) -> None:
        _every_field_a_number(self)
        if not self.frequency_hz > 0.0:
            raise _FieldError('frequency_hz', f'expected a value > 0, got {self.frequency_hz!r}')

    def value(self, t_s: float) -> float:
        _check_time(t_s)
        if t_s < self.start_time_s:
            return self.offset
        return self.offset + self.amplitude * _sin(
            _TWO_PI * self.frequency_hz * (t_s - self.start_time_s) + self.phase_rad
        )

    def values(self, t: npt.ArrayLike) -> np.ndarray:
        times = _as_times(t)
        wave = self.offset + self.amplitude * np.sin(
            _TWO_PI * self.frequency_hz * (times - self.start_time_s) + self.phase_rad
        )
        return np.where(times < self.start_time_s, self.offset, wave)


@dataclass(frozen=True, init=False)
class MultiSine(Profile):
    """``offset`` before ``start_time_s``, then ``offset`` plus a sum of sines.

    ``value(t) = offset + sum_i A_i * sin(2*pi*f_i*tau + phi_i)`` with
    ``tau = t - start_time_s``, ``A = amplitudes``, ``f = frequencies_hz`` [Hz],
    ``phi = phases_rad`` [rad].

    ``amplitudes``, ``frequencies_hz`` (each > 0) and ``phases_rad`` (default all 0) of
    equal, non-zero length.
    """

    kind: ClassVar[str] = 'multi_sine'

    offset: float
    amplitudes: tuple[float, ...]
    frequencies_hz: tuple[float, ...]
    phases_rad: tuple[float, ...]
    start_time_s: float
    _components: tuple[tuple[float, float, float], ...] = field(repr=False, compare=False)

    def __init__(
        self,
        offset: float,
        amplitudes: Sequence[float],
        frequencies_hz: Sequence[float],
        phases_rad: Sequence[float] | None = None,
        start_time_s: float = 0.0,
    ) -> None:
        object.__setattr__(self, 'offset', _number('offset', offset))
        amps = _numbers('amplitudes', amplitudes)
        freqs = _numbers('frequencies_hz', frequencies_hz)
        _same_length('frequencies_hz', 'amplitudes', freqs, amps)
        for index, f in enumerate(freqs):
            if not f > 0.0:
                raise _FieldError(
                    'frequencies_hz', f'element {index}: expected a value > 0, got {f!r}'
                )
        if phases_rad is None:
            phases = (0.0,) * len(amps)
        else:
            phases = _numbers('phases_rad', phases_rad)
            _same_length('phases_rad', 'amplitudes', phases, amps)
        object.__setattr__(self, 'amplitudes', amps)
        object.__setattr__(self, 'frequencies_hz', freqs)
        object.__setattr__(self, 'phases_rad', phases)
        object.__setattr__(self, 'start_time_s', _number('start_time_s', start_time_s))
        object.__setattr__(
            self,
            '_components',
            tuple((a, _TWO_PI * f, p) for a, f, p in zip(amps, freqs, phases, strict=True)),
        )

    def value(self, t_s: float) -> float:
        _check_time(t_s)
        if t_s < self.start_time_s:
            return self.offset
        tau = t_s - self.start_time_s
        total = self.offset
        for amplitude, omega, phase in self._components:
            total += amplitude * _sin(omega * tau + phase)
        return total

    def values(self, t: npt.ArrayLike) -> np.ndarray:
        times = _as_times(t)
        tau = times - self.start_time_s
        total = np.full(times.shape, self.offset)
        for amplitude, omega, phase in self._components:
            total = total + amplitude * np.sin(omega * tau + phase)
        return np.where(times < self.start_time_s, self.offset, total)


@dataclass(frozen=True)
class Ramp(Profile):
    """``initial_value`` until ``start_time_s``, linear to ``final_value`` at
    ``end_time_s`` [s], then held. ``end_time_s > start_time_s``.
    """

    kind: ClassVar[str] = 'ramp'

    initial_value: float
    final_value: float
    start_time_s: float
    end_time_s: float

    def __post_init__(self) -> None:
        _every_field_a_number(self)
        if not self.end_time_s > self.start_time_s:
            raise _FieldError(
                'end_time_s',
                f'expected end_time_s > start_time_s ({self.start_time_s!r}), '
                f'got {self.end_time_s!r}',
            )

    def value(self, t_s: float) -> float:
        _check_time(t_s)
        if t_s <= self.start_time_s:
            return self.initial_value
        if t_s >= self.end_time_s:
            return self.final_value
        fraction = (t_s - self.start_time_s) / (self.end_time_s - self.start_time_s)
        return self.initial_value + fraction * (self.final_value - self.initial_value)

    def values(self, t: npt.ArrayLike) -> np.ndarray:
        times = _as_times(t)
        fraction = np.clip(
            (times - self.start_time_s) / (self.end_time_s - self.start_time_s), 0.0, 1.0
        )
        return self.initial_value + fraction * (self.final_value - self.initial_value)


#: Constructor of each ``reference.kind``.
PROFILE_KINDS: dict[str, type[Profile]] = {
    'step': Step,
    'multi_step': MultiStep,
    'sine': Sine,
    'multi_sine': MultiSine,
    'ramp': Ramp,
}

# (required, optional, list-valued) parameter names per kind: the constructor arguments
_KIND_FIELDS: dict[str, tuple[tuple[str, ...], tuple[str, ...], frozenset[str]]] = {
    'step': (('initial_value', 'final_value', 'step_time_s'), (), frozenset()),
    'multi_step': (('initial_value', 'times_s', 'values'), (), frozenset({'times_s', 'values'})),
    'sine': (('offset', 'amplitude', 'frequency_hz'), ('phase_rad', 'start_time_s'), frozenset()),
    'multi_sine': (
        ('offset', 'amplitudes', 'frequencies_hz'),
        ('phases_rad', 'start_time_s'),
        frozenset({'amplitudes', 'frequencies_hz', 'phases_rad'}),
    ),
    'ramp': (('initial_value', 'final_value', 'start_time_s', 'end_time_s'), (), frozenset()),
}


def reference_from_parameters(
    params: Mapping[str, Any],
    *,
    source: str,
    prefix: str = 'reference.',
) -> Profile:
    """Build a profile from flat keys ``<prefix>kind`` and ``<prefix><argument>``.

    ``<prefix>kind`` is one of :data:`PROFILE_KINDS`; the other keys under the prefix are
    that kind's constructor arguments by name (e.g. ``reference.step_time_s``). Scalars
    must be ``float`` and lists lists of ``float`` (ROS 2 parameters are typed: write
    ``0.01``/``[1.0, 2.0]``, an integer ``1`` is refused as rclpy would refuse it where a
    double is declared). Keys outside the prefix are ignored; every key under it must
    belong to the kind, so pass only the parameters that are set.

    Raises:
        ConfigError: ``ConfigError(source, '<prefix><name>', ...)`` for a missing or
            unknown key, a wrong type, NaN/inf, mismatched list lengths, non-increasing
            times or any other value the constructor refuses.
    """
    ours = {key[len(prefix) :]: value for key, value in params.items() if key.startswith(prefix)}
    kind_key = prefix + 'kind'
    if 'kind' not in ours:
        allowed = ', '.join(repr(k) for k in PROFILE_KINDS)
        raise ConfigError(source, kind_key, f'missing; expected one of {allowed}') from None
    kind = ours.pop('kind')
    if not isinstance(kind, str) or kind not in PROFILE_KINDS:
        allowed = ', '.join(repr(k) for k in PROFILE_KINDS)
        raise ConfigError(source, kind_key, f'expected one of {allowed}, got {kind!r}') from None
    required, optional, lists = _KIND_FIELDS[kind]
    for name in ours:
        if name not in required and name not in optional:
            allowed = ', '.join(prefix + n for n in ('kind',) + required + optional)
            raise ConfigError(
                source, prefix + name, f'unknown key for kind {kind!r}; expected one of {allowed}'
            ) from None
    for name in required:
        if name not in ours:
            what = 'a list of floats' if name in lists else 'a float'
            raise ConfigError(
                source, prefix + name, f'missing; kind {kind!r} expects {what}'
            ) from None
    for name, value in ours.items():
        key = prefix + name
        if name in lists:
            if isinstance(value, (str, bytes)) or not isinstance(
                value, (Sequence, array.array, np.ndarray)
            ):
                raise ConfigError(
                    source, key, f'expected a list of floats, got {type(value).__name__} {value!r}'
                ) from None
            for index, item in enumerate(value):
                if isinstance(item, bool) or not isinstance(item, float):
                    raise ConfigError(
                        source,
                        key,
                        f'element {index}: expected a float, got {type(item).__name__} {item!r}',
                    ) from None
        else:
            require_float(source, key, value)
    try:
        return PROFILE_KINDS[kind](**ours)
    except _FieldError as error:
        raise ConfigError(source, prefix + error.field, error.reason) from None
