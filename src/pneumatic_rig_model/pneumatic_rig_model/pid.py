"""Discrete PID controller with output clamp, integral clamp and anti-windup.

Modelled on ros-controls/control_toolbox ``Pid`` (``pid.hpp``/``pid.cpp``): a frozen
gains record with ``validate()``, named anti-windup strategies, ``dt == 0`` returns the
last command, ``dt < 0`` raises, invalid new gains are refused and the old ones kept,
parameters read under a prefix (``pid.p``, ``pid.i``, ...).

Units: the error is ``setpoint - measurement`` in the units of the loop (m in position
mode, N in force mode); the output ``u`` is dimensionless, normally in [-1, 1] (the
duty-cycle laws of :mod:`pneumatic_rig_model.duty_cycle` clip to that range). Hence
``p`` is in u/m, ``i`` in u/(m*s), ``d`` in u*s/m (LASHIP, Locateli et al.: P = 1000,
I = 70, D = 1 with the error in m and |u| <= 1).

Parallel form, step ``k`` with sample time ``h = dt_s``::

    e_k     = r_k - y_k
    x_k     = -y_k   (derivative_on='measurement', default)   or   e_k   ('error')
    D_k     = a * D_{k-1} + (1 - a) * (x_k - x_{k-1}) / h,   a = exp(-h / Tf)
              (Tf = derivative_filter_time_constant_s; Tf = 0 gives a = 0, no filter;
              exact for a ramp in x, i.e. a step in dx/dt, at any h: D follows
              1 - exp(-t / Tf); D_0 = 0 on the first update after construction or
              reset: no kick)
    v_k     = p * e_k + I_k + d * D_k                         (unsaturated command)
    u_k     = clamp(v_k, u_min, u_max)                        (returned command)

followed by the update of the integral contribution ``I`` (output units) for the next
step, chosen by ``antiwindup``:

* ``'none'``::

      I_{k+1} = I_k + h * i * e_k

* ``'conditional_integration'`` (integration frozen while the output is saturated and
  the error would drive it further into the same limit)::

      I_{k+1} = I_k                    if (v_k > u_max and e_k > 0) or (v_k < u_min and e_k < 0)
      I_{k+1} = I_k + h * i * e_k      otherwise

  control_toolbox tests ``e_k * v_k > 0`` instead, which is the same for limits
  symmetric about zero; the test on the limit crossed also holds for asymmetric ones.

* ``'back_calculation'`` (Astrom & Hagglund; control_toolbox ``BACK_CALCULATION``)::

      I_{k+1} = I_k + h * i * e_k + min(h / Tt, 1) * (u_k - v_k)

  ``Tt = tracking_time_constant_s``; ``Tt = 0`` selects control_toolbox's default
  (after its fix #511), ``Tt = sqrt(Ti * Td) = sqrt(d / i)`` if ``d > 0`` and
  ``Tt = Ti = p / i`` if ``d = 0`` (``Ti = p / i``, ``Td = d / p``). The factor
  ``min(h / Tt, 1)`` is the explicit-Euler gain ``h / Tt`` bounded at 1 (dead-beat
  tracking) so that ``Tt < h`` cannot make the correction overshoot; the degenerate
  default with ``p = d = 0`` (``Tt = 0``) is dead-beat too. With ``i = 0`` there is
  no integral and nothing is back-calculated (as in control_toolbox).

Finally, in every strategy, ``I_{k+1}`` is clamped to ``[i_min, i_max]``. The clamp is on
the integral CONTRIBUTION ``I`` (in u, like the output), not on the integral of the error:
``i_max = 1`` with ``|u| <= 1`` lets the integral term alone command at most full output,
whatever ``i``.

The command uses the integral up to the previous step (forward-Euler integral, as in
control_toolbox and Astrom & Hagglund's discrete PID): after ``n`` updates with a constant
error ``e``, ``integral == i * e * n * h`` and the last command is
``p * e + i * e * (n - 1) * h`` (unsaturated).

Finite state, whatever the gains and the inputs (a gain of 1e308 set and then restored to 70
must leave a working loop):

* A step whose unsaturated command ``v_k`` is not finite (a term overflowed: a huge gain
  times the error, or times a derivative that overflowed) is skipped like a non-finite
  input: the last command is returned and the state is left untouched.
* A step whose new integral would not be finite (``h * i * e`` overflowed) leaves it at
  the integral clamp it ran into, if that clamp is finite, and otherwise RESETS it to 0
  (an integral past the float range means nothing any more; 0 restarts it).
* :meth:`Pid.set_gains` refuses gains for which ``v`` or the integral step would not be
  finite: for the current state (the last error, the integral, the derivative, the last
  ``h``) and, given :class:`SignalBounds`, for every error and sample time the loop can
  produce. The ``ValueError`` (a :class:`GainError`) names the gain; the old gains stay.
* A new ``i`` (the gain itself, not just the other fields) also brings the integral into
  ``[min(u_min, 0), max(u_max, 0)]``, the most the output can use. Within that range the
  integral is kept (a bumpless gain change); windup beyond it was accumulated at the old
  rate and would take the new one arbitrarily long to unwind (1e302 at i = 70 u/(m s)
  needs ~1e300 m s of opposite error: a loop pinned at a limit for good).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Any

import numpy as np
from numba import njit

from pneumatic_rig_model.errors import ConfigError
from pneumatic_rig_model.parameter_reader import require_float

__all__ = [
    'ANTIWINDUP_STRATEGIES',
    'DERIVATIVE_SOURCES',
    'GainError',
    'Pid',
    'PidGains',
    'SignalBounds',
    'pid_reset',
    'pid_update',
]

#: Allowed values of :attr:`PidGains.antiwindup`.
ANTIWINDUP_STRATEGIES: tuple[str, ...] = ('none', 'conditional_integration', 'back_calculation')
#: Allowed values of :attr:`PidGains.derivative_on`.
DERIVATIVE_SOURCES: tuple[str, ...] = ('measurement', 'error')

_INF = math.inf
_isfinite = math.isfinite

_ANTIWINDUP_NONE = 0
_ANTIWINDUP_CONDITIONAL = 1
_ANTIWINDUP_BACK_CALCULATION = 2
_ANTIWINDUP_CODES = {
    'none': _ANTIWINDUP_NONE,
    'conditional_integration': _ANTIWINDUP_CONDITIONAL,
    'back_calculation': _ANTIWINDUP_BACK_CALCULATION,
}

# --- what the compiled step reads: the coefficients and the state (float64 arrays) -------
(
    C_P,
    C_I,
    C_D,
    C_U_MIN,
    C_U_MAX,
    C_I_MIN,
    C_I_MAX,
    C_MODE,  # an _ANTIWINDUP_* code
    C_TT,  # the back-calculation Tt in use [s] (0: dead-beat)
    C_TF,  # the derivative filter's Tf [s]
    C_ON_ERROR,  # 1.0: the derivative of the error, 0.0: of -measurement
    C_INITIAL_INTEGRAL,
    COEFFICIENTS_SIZE,
) = range(13)
(
    S_INTEGRAL,  # I for the next update [u]
    S_DERIVATIVE,  # the (filtered) derivative D
    S_X_PREV,  # the previous x (error or -measurement)
    S_HAS_PREV,  # 1.0 once x_prev is set
    S_COMMAND,  # the last command u [u]
    S_ERROR,  # the last error
    S_DT,  # the last sample time [s]
    STATE_SIZE,
) = range(8)

_FLOAT_FIELDS = (
    'p',
    'i',
    'd',
    'u_min',
    'u_max',
    'i_min',
    'i_max',
    'tracking_time_constant_s',
    'derivative_filter_time_constant_s',
    'initial_integral',
)
_STR_FIELDS = ('antiwindup', 'derivative_on')
_REQUIRED_FIELDS = ('p', 'i', 'd')


class GainError(ValueError):
    """Gains refused: ``str(error)`` is ``<field>: <reason>``; ``field`` and ``reason`` kept.

    ``field`` is the :class:`PidGains` field (``'i'``), so a caller reading the gains under
    a prefix can name its parameter (``pid.i``).
    """

    def __init__(self, field: str, message: str) -> None:
        self.field = field
        self.reason = message
        super().__init__(f'{field}: {message}')


@dataclass(frozen=True)
class SignalBounds:
    """What the loop around a :class:`Pid` can feed it, for :meth:`Pid.set_gains`.

    Attributes:
        error: the largest ``|e|`` the loop can produce, and the largest change of the
            derivative's input (``e`` or ``y``) from one sample to the next [unit of the
            error: m, or N in force mode] (position: about the stroke), > 0, finite.
        dt_min_s, dt_max_s: the range of the sample time ``h`` [s] (a controller that
            covers missed samples with a longer ``h`` gives the longest gap it keeps
            integrating over), ``0 < dt_min_s <= dt_max_s``, finite.
    """

    error: float
    dt_min_s: float
    dt_max_s: float

    def __post_init__(self) -> None:
        if not (0.0 < self.error < _INF):
            raise ValueError(f'error: expected a finite value > 0, got {self.error!r}')
        if not (0.0 < self.dt_min_s <= self.dt_max_s < _INF):
            raise ValueError(
                'dt_min_s, dt_max_s: expected 0 < dt_min_s <= dt_max_s, finite, got '
                f'{self.dt_min_s!r}, {self.dt_max_s!r}'
            )


@dataclass(frozen=True)
class PidGains:
    """Gains and limits of :class:`Pid` (see the module docstring for the equations).

    Attributes:
        p: proportional gain [u per unit of error, u/m in position mode], >= 0.
        i: integral gain [u per (unit of error * s)], >= 0; 0 for a PD/P controller.
        d: derivative gain [u * s per unit of error], >= 0; 0 for a PI controller.
        u_min, u_max: output clamp [u], ``u_min < u_max``; may be infinite.
        i_min, i_max: clamp of the integral contribution ``I`` [u], in output units;
            ``i_min <= 0 <= i_max`` (the reset value 0 must be admissible, as in
            control_toolbox); may be infinite.
        antiwindup: one of :data:`ANTIWINDUP_STRATEGIES`.
        tracking_time_constant_s: back-calculation time constant Tt [s], >= 0; 0 selects
            the default ``sqrt(d / i)`` (d > 0) or ``p / i`` (d = 0). Ignored by the other
            strategies.
        derivative_filter_time_constant_s: time constant Tf [s] of the first-order
            low-pass filter on the derivative, >= 0; 0 means no filter.
        derivative_on: ``'measurement'`` (default: ``-dy/dt``, no kick on a setpoint
            step) or ``'error'`` (``de/dt``); one of :data:`DERIVATIVE_SOURCES`.
        initial_integral: the integral contribution ``I`` [u] at construction and after
            :meth:`Pid.reset`, finite and in ``[i_min, i_max]``; 0 by default. A start at
            rest: the command that holds the load where it is (an asymmetric cylinder under
            the LASHIP law needs u < 0 to stand still), so that the loop does not first
            move the piston while the integral winds up to it (control_toolbox keeps the
            integral over a reset with ``reset(save_i_term=true)``; here it is a value).
    """

    p: float
    i: float
    d: float
    u_min: float = -1.0
    u_max: float = 1.0
    i_min: float = -_INF
    i_max: float = _INF
    antiwindup: str = 'none'
    tracking_time_constant_s: float = 0.0
    derivative_filter_time_constant_s: float = 0.0
    derivative_on: str = 'measurement'
    initial_integral: float = 0.0

    def validate(self) -> None:
        """Raise ``ValueError`` (message starts with the field name) if unusable."""
        for name in _FLOAT_FIELDS:
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise GainError(name, f'expected a number, got {value!r}')
            if math.isnan(value):
                raise GainError(name, 'expected a number, got NaN')
        for name in (
            'p',
            'i',
            'd',
            'tracking_time_constant_s',
            'derivative_filter_time_constant_s',
        ):
            value = getattr(self, name)
            if not (0.0 <= value < _INF):
                raise GainError(name, f'expected a finite value >= 0, got {value!r}')
        if not self.u_min < self.u_max:
            raise GainError(
                'u_min', f'expected u_min < u_max, got u_min={self.u_min!r}, u_max={self.u_max!r}'
            )
        if not self.i_min <= 0.0:
            raise GainError('i_min', f'expected i_min <= 0, got {self.i_min!r}')
        if not self.i_max >= 0.0:
            raise GainError('i_max', f'expected i_max >= 0, got {self.i_max!r}')
        if not (
            math.isfinite(self.initial_integral)
            and self.i_min <= self.initial_integral <= self.i_max
        ):
            raise GainError(
                'initial_integral',
                f'expected a finite value in [i_min, i_max] = [{self.i_min!r}, {self.i_max!r}], '
                f'got {self.initial_integral!r}',
            )
        for name, allowed in (
            ('antiwindup', ANTIWINDUP_STRATEGIES),
            ('derivative_on', DERIVATIVE_SOURCES),
        ):
            value = getattr(self, name)
            if value not in allowed:
                names = ', '.join(repr(a) for a in allowed)
                raise GainError(name, f'expected one of {names}, got {value!r}')

    @property
    def effective_tracking_time_constant_s(self) -> float:
        """Back-calculation Tt [s] actually used: the set value, or the default if 0.

        ``inf`` when there is no integral (``i == 0``) or no default can be formed
        (``p == d == 0``, ``Tt == 0``): then the correction is 0 or dead-beat, see
        :class:`Pid`.
        """
        if self.tracking_time_constant_s > 0.0:
            return float(self.tracking_time_constant_s)
        if self.i <= 0.0:
            return _INF
        if self.d > 0.0:
            return math.sqrt(self.d / self.i)
        return self.p / self.i

    @classmethod
    def from_parameters(
        cls,
        params: Mapping[str, Any],
        *,
        source: str,
        prefix: str = 'pid.',
    ) -> PidGains:
        """Read gains from flat parameter keys ``<prefix><field>`` and validate them.

        ``p``, ``i`` and ``d`` are required; the other fields default as in the class.
        Numbers must be ``float`` (ROS 2 parameters are typed: ``1000`` in a YAML file is
        an integer parameter and is refused by rclpy where a double is declared, so it
        is refused here too; write ``1000.0``). Keys of ``params`` outside the prefix
        are ignored.

        Raises:
            ConfigError: ``ConfigError(source, '<prefix><field>', ...)`` for a missing
                required key, an unknown key under the prefix, a wrong type, NaN or a
                value ``validate()`` refuses.
        """
        known = {f.name for f in fields(cls)}
        values: dict[str, Any] = {}
        for key, value in params.items():
            if not key.startswith(prefix):
                continue
            name = key[len(prefix) :]
            if name not in known:
                allowed = ', '.join(prefix + f.name for f in fields(cls))
                raise ConfigError(source, key, f'unknown key; expected one of {allowed}') from None
            if name in _STR_FIELDS:
                if not isinstance(value, str):
                    raise ConfigError(
                        source, key, f'expected a string, got {type(value).__name__} {value!r}'
                    ) from None
            else:
                require_float(source, key, value)
            values[name] = value
        for name in _REQUIRED_FIELDS:
            if name not in values:
                raise ConfigError(source, prefix + name, 'missing; expected a float') from None
        gains = cls(**values)
        try:
            gains.validate()
        except GainError as error:
            raise ConfigError(source, prefix + error.field, error.reason) from None
        return gains


@njit(cache=True, error_model='numpy')
def pid_reset(coefficients: np.ndarray, state: np.ndarray) -> None:
    """:meth:`Pid.reset` on the arrays: the integral to ``initial_integral``, the rest to 0."""
    state[:] = 0.0
    state[S_INTEGRAL] = coefficients[C_INITIAL_INTEGRAL]


@njit(cache=True, error_model='numpy')
def pid_update(
    coefficients: np.ndarray, state: np.ndarray, setpoint: float, measurement: float, dt_s: float
) -> float:
    """One step of the module docstring's equations on the arrays (``0 < dt_s < inf``).

    Returns ``u`` [u]; see :meth:`Pid.update` (which checks ``dt_s`` and calls this), and the
    compiled closed loop (:mod:`.closed_loop_kernel`), which calls it directly.
    """
    error = setpoint - measurement
    if not math.isfinite(error):
        return state[S_COMMAND]
    # derivative (on -y or on e), optionally first-order filtered
    x = error if coefficients[C_ON_ERROR] != 0.0 else -measurement
    if state[S_HAS_PREV] != 0.0:
        raw = (x - state[S_X_PREV]) / dt_s
        tf = coefficients[C_TF]
        if tf > 0.0:
            a = math.exp(-dt_s / tf)
            derivative = a * state[S_DERIVATIVE] + (1.0 - a) * raw
        else:
            derivative = raw
    else:
        derivative = 0.0
    # command
    integral = state[S_INTEGRAL]
    unsat = coefficients[C_P] * error + integral + coefficients[C_D] * derivative
    if not math.isfinite(unsat):
        return state[S_COMMAND]  # an overflowed term: skip the step, the state stays finite
    state[S_HAS_PREV] = 1.0
    state[S_X_PREV] = x
    state[S_DERIVATIVE] = derivative
    u_max = coefficients[C_U_MAX]
    u_min = coefficients[C_U_MIN]
    if unsat > u_max:
        u = u_max
    elif unsat < u_min:
        u = u_min
    else:
        u = unsat
    # integral for the next step
    mode = coefficients[C_MODE]
    if mode == _ANTIWINDUP_NONE:
        integral += coefficients[C_I] * error * dt_s
    elif mode == _ANTIWINDUP_CONDITIONAL:
        if not ((unsat > u_max and error > 0.0) or (unsat < u_min and error < 0.0)):
            integral += coefficients[C_I] * error * dt_s
    else:
        tt = coefficients[C_TT]
        k = dt_s / tt if tt > dt_s else 1.0
        integral += coefficients[C_I] * error * dt_s + k * (u - unsat)
    if integral > coefficients[C_I_MAX]:
        integral = coefficients[C_I_MAX]
    elif integral < coefficients[C_I_MIN]:
        integral = coefficients[C_I_MIN]
    elif not math.isfinite(integral):
        integral = 0.0  # overflowed with no finite clamp on that side: reset
    state[S_INTEGRAL] = integral
    state[S_ERROR] = error
    state[S_DT] = dt_s
    state[S_COMMAND] = u
    return u


class Pid:
    """Discrete PID controller (equations in the module docstring).

    The step is compiled (:func:`pid_update` on the arrays :attr:`coefficients` and
    :attr:`state`), the one implementation the controller node and the compiled closed loop
    share; a call costs about a microsecond.

    Args:
        gains: validated on entry; ``ValueError`` if invalid.
    """

    __slots__ = ('_gains', 'coefficients', 'state')

    def __init__(self, gains: PidGains) -> None:
        gains.validate()
        #: What :func:`pid_update` reads (layout ``C_*``), from :attr:`gains`.
        self.coefficients = np.zeros(COEFFICIENTS_SIZE)
        #: The controller's state (layout ``S_*``).
        self.state = np.zeros(STATE_SIZE)
        self.coefficients[C_ON_ERROR] = float(gains.derivative_on == 'error')
        self._apply(gains)
        self.reset()

    def __copy__(self) -> Pid:
        """An independent controller with the same gains and state (``copy.copy``)."""
        twin = Pid.__new__(Pid)
        twin._gains = self._gains
        twin.coefficients = self.coefficients.copy()
        twin.state = self.state.copy()
        return twin

    def _apply(self, gains: PidGains) -> None:
        self._gains = gains
        c = self.coefficients
        c[C_P], c[C_I], c[C_D] = gains.p, gains.i, gains.d
        c[C_U_MIN], c[C_U_MAX] = gains.u_min, gains.u_max
        c[C_I_MIN], c[C_I_MAX] = gains.i_min, gains.i_max
        mode = _ANTIWINDUP_CODES[gains.antiwindup]
        if mode == _ANTIWINDUP_BACK_CALCULATION and gains.i == 0.0:
            mode = _ANTIWINDUP_NONE  # no integral: nothing to back-calculate
        c[C_MODE] = mode
        tt = gains.effective_tracking_time_constant_s
        c[C_TT] = tt if tt > 0.0 else 0.0  # 0 (p == d == 0): dead-beat, see pid_update()
        c[C_TF] = gains.derivative_filter_time_constant_s
        c[C_INITIAL_INTEGRAL] = gains.initial_integral
        on_error = float(gains.derivative_on == 'error')
        if on_error != c[C_ON_ERROR]:
            # x_prev means something else now: restart the derivative without a kick
            self.state[S_HAS_PREV] = 0.0
            self.state[S_DERIVATIVE] = 0.0
        c[C_ON_ERROR] = on_error

    @property
    def gains(self) -> PidGains:
        """The gains in use."""
        return self._gains

    @property
    def last_command(self) -> float:
        """Command ``u_k`` returned by the last effective update (0 after reset) [u]."""
        return float(self.state[S_COMMAND])

    @property
    def integral(self) -> float:
        """Integral contribution ``I`` for the next update, in output units [u]."""
        return float(self.state[S_INTEGRAL])

    def set_gains(self, gains: PidGains, *, bounds: SignalBounds | None = None) -> None:
        """Use new gains from the next update on; the state (integral, filter) is kept.

        A new ``initial_integral`` applies from the next :meth:`reset`.

        The integral is clamped into the new ``[i_min, i_max]``; a new ``i`` also brings it
        into ``[min(u_min, 0), max(u_max, 0)]`` (windup beyond the output range is dropped,
        see the module docstring). Switching ``derivative_on`` restarts the derivative (0 on
        the next update, no kick).

        Args:
            gains: the new gains.
            bounds: what the loop can feed the PID; if given, gains for which some error
                and sample time within them would make the command or the integral step
                non-finite are refused too (without, only the current state is checked).

        Raises:
            GainError: (a ``ValueError``, message ``<field>: <reason>``) the gains are
                invalid, or would make the command ``v = p e + I + d D`` or the integral
                step ``h i e`` non-finite for the current state or within ``bounds``; the
                old gains stay in use and the state is unchanged.
        """
        gains.validate()
        state = self.state
        integral = float(state[S_INTEGRAL])
        if gains.i != self._gains.i:
            integral = min(max(integral, min(gains.u_min, 0.0)), max(gains.u_max, 0.0))
        integral = min(max(integral, gains.i_min), gains.i_max)
        on_error = gains.derivative_on == 'error'
        same_source = on_error == (self.coefficients[C_ON_ERROR] != 0.0)
        derivative = float(state[S_DERIVATIVE]) if same_source else 0.0
        error = float(state[S_ERROR])
        what = f'the current error {error:g}'
        _check_finite(gains, error, derivative, integral, float(state[S_DT]), what)
        if bounds is not None:
            _check_finite(
                gains,
                bounds.error,
                bounds.error / bounds.dt_min_s,
                abs(integral),
                bounds.dt_max_s,
                f'an error of {bounds.error:g} (the largest the loop can produce)',
            )
        self._apply(gains)
        state[S_INTEGRAL] = integral

    def reset(self) -> None:
        """The integral to ``initial_integral``; zero the derivative filter, the previous
        sample and the command."""
        pid_reset(self.coefficients, self.state)

    def update(self, setpoint: float, measurement: float, dt_s: float) -> float:
        """Advance one step and return the clamped command ``u`` [u].

        Args:
            setpoint: reference ``r`` (m, or N in force mode).
            measurement: measured ``y`` in the same units.
            dt_s: time since the previous update [s]. ``0`` returns the last command
                and changes nothing.

        Returns:
            ``u`` in ``[u_min, u_max]``. A non-finite setpoint or measurement (or a
            non-finite error), or a step whose unsaturated command would not be finite,
            returns the last command and leaves the state untouched.

        Raises:
            ValueError: ``dt_s`` is negative or not finite.
        """
        if not 0.0 < dt_s < _INF:
            if dt_s == 0.0:
                return float(self.state[S_COMMAND])
            raise ValueError(f'dt_s must be >= 0 and finite, got {dt_s!r}')
        return pid_update(
            self.coefficients, self.state, float(setpoint), float(measurement), float(dt_s)
        )


def _check_finite(
    gains: PidGains,
    error: float,
    derivative: float,
    integral: float,
    dt_s: float,
    what: str,
) -> None:
    """Raise :class:`GainError` if ``gains`` make ``v`` or the integral step non-finite.

    ``v = p * error + integral + d * derivative`` and ``h * i * error`` with ``h = dt_s``
    (all finite; ``error``, ``derivative`` may be bounds). ``what`` says which error it is.
    """
    p_term = gains.p * error
    d_term = gains.d * derivative
    i_step = gains.i * error * dt_s
    if not _isfinite(p_term):
        raise GainError(
            'p', f'{gains.p:g} would make the proportional term p * e non-finite for {what}'
        )
    if not _isfinite(d_term):
        raise GainError(
            'd',
            f'{gains.d:g} would make the derivative term d * D non-finite for {what} '
            f'(derivative D {derivative:g})',
        )
    if not _isfinite(p_term + integral + d_term):
        field = 'p' if abs(p_term) >= abs(d_term) else 'd'
        raise GainError(
            field,
            f'{getattr(gains, field):g} would make the command p * e + I + d * D '
            f'non-finite for {what} (integral I {integral:g})',
        )
    if not _isfinite(i_step):
        raise GainError(
            'i',
            f'{gains.i:g} would make the integral step i * e * dt non-finite for {what} '
            f'over dt = {dt_s:g} s',
        )
