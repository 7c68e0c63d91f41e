"""Hardware-like PWM generator for one on/off valve (gate = solenoid energised).

Modelled on a timer/PWM peripheral such as the PSoC PWM block (Faudzi et al. 2012, IPA)
or the dSPACE PWM output (Locateli et al., LASHIP, period 0.033 s): the duty-cycle
register is double-buffered and latched at the start of each period, so a duty written
mid-period takes effect at the next period start.

Timeline. Period ``k`` starts at ``s_k = t_anchor + k * T`` where ``T`` is the period
and ``t_anchor = phase_s`` (moved to the period start at which a new period takes
effect, see :attr:`Pwm.period_s`). With the duty ``d`` latched at ``s_k``:

* ``d * T < min_pulse_width_s``: the on-pulse is dropped, the gate is off all period;
* else ``(1 - d) * T < min_pulse_width_s``: the off-gap is dropped, the gate is on all
  period;
* else the gate switches on at ``s_k`` (if ``d > 0``) and off at ``s_k + d * T`` (if
  ``d < 1``).

``d = 0`` is always off, ``d = 1`` always on. Edge times are computed from the period
index, never by accumulating increments, so they are exact to float precision however
long the run. Only real changes of the gate are reported as edges.

Periods that latch the same constant gate (duty 0 or 1, or a pulse or gap dropped by the
minimum width) are crossed in one step of :meth:`Pwm.advance`, to the state the period by
period loop reaches: an advance over an hour at duty 1 costs what one period does (with
pulses an advance still costs a step a period; a caller bounds how far it advances).

One implementation for every caller: the generator's state is a float array (layout ``W_*``)
and its steps are numba-compiled functions on it (:func:`pwm_reset`, :func:`pwm_set_duty`,
:func:`pwm_next_edge`, :func:`pwm_advance`), which :class:`Pwm` wraps for the valve driver
node and which the compiled closed loop (:mod:`.closed_loop_kernel`) calls directly.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ['PWM_STATE_SIZE', 'Pwm', 'pwm_advance', 'pwm_next_edge', 'pwm_reset', 'pwm_set_duty']

_isfinite = math.isfinite
_INF = math.inf

# --- the state of one generator (a float64 array) ------------------------------------------
(
    W_PERIOD,  # period of the timeline in use [s]
    W_PENDING,  # period last set [s], in use from the next period start
    W_MIN_PULSE,  # shortest pulse or gap [s]
    W_PHASE,  # start of period 0 [s]
    W_ANCHOR,  # start of period index 0 of the timeline in use [s]
    W_K,  # index of the period in progress (an integer, exact in a float up to 2**53)
    W_NEXT_START,  # start of the next period not yet latched [s]
    W_T_OFF,  # time the gate switches off in the period in progress [s] (inf: none)
    W_T_NOW,  # time advanced to [s]
    W_GATE,  # 1.0 on, 0.0 off
    W_DUTY,  # the duty-cycle register, in [0, 1]
    W_LATCHED,  # the duty latched for the period in progress
    PWM_STATE_SIZE,
) = range(13)

#: Edges :func:`_edges` collects in one go before it runs again with room for all.
_EDGE_ROOM = 8


@njit(cache=True, error_model='numpy')
def _latch(
    duty: float,
    period: float,
    min_pulse: float,
    anchor: float,
    k: float,
    start: float,
    next_start: float,
) -> tuple[bool, float]:
    """The gate at the start of period ``k`` and the time it switches off within that period.

    Period ``k`` runs from ``start`` up to ``next_start`` with ``duty`` latched; the time is inf
    if the gate does not switch off in it.
    """
    on_time = duty * period
    if duty <= 0.0 or on_time < min_pulse:
        return False, _INF
    if duty >= 1.0 or period - on_time < min_pulse:
        return True, _INF
    t_off = anchor + (k + duty) * period
    if t_off <= start:  # pulse shorter than float resolution
        return False, _INF
    if t_off >= next_start:  # gap shorter than float resolution
        return True, _INF
    return True, t_off


@njit(cache=True, error_model='numpy')
def _constant(duty: float, period: float, min_pulse: float) -> bool:
    """Whether ``duty`` latches the same gate in every period (no float-resolution case).

    Duty 0 or 1, or the on-pulse or the off-gap shorter than the minimum width (the first
    two cases of :func:`_latch`, which do not depend on the period index).
    """
    on_time = duty * period
    return duty <= 0.0 or duty >= 1.0 or on_time < min_pulse or period - on_time < min_pulse


@njit(cache=True, error_model='numpy')
def _last_period_at_or_before(anchor: float, period: float, k: float, t_s: float) -> float:
    """The largest period index ``j >= k`` whose start ``anchor + j * period`` is <= ``t_s``.

    The starts are computed as :func:`pwm_advance` computes them; period ``k`` starts at or
    before ``t_s``.
    """
    j = max(k, float(math.floor((t_s - anchor) / period)))
    # guard the rounding of the division
    while j > k and anchor + j * period > t_s:
        j -= 1.0
    while anchor + (j + 1.0) * period <= t_s:
        j += 1.0
    return j


@njit(cache=True, error_model='numpy')
def pwm_reset(w: np.ndarray, t_s: float) -> None:
    """:meth:`Pwm.reset` on the state ``w`` (``t_s`` [s] finite)."""
    period = w[W_PENDING]
    w[W_PERIOD] = period
    anchor = w[W_PHASE]
    k0 = float(math.ceil((t_s - anchor) / period))
    # guard the rounding of the division: s_{k0} is the first start >= t_s
    while anchor + (k0 - 1.0) * period >= t_s:
        k0 -= 1.0
    while anchor + k0 * period < t_s:
        k0 += 1.0
    w[W_ANCHOR] = anchor
    w[W_K] = k0 - 1.0  # the (partial) period in progress, latched with duty 0
    w[W_NEXT_START] = anchor + k0 * period
    w[W_T_OFF] = _INF
    w[W_T_NOW] = t_s
    w[W_GATE] = 0.0
    w[W_DUTY] = 0.0
    w[W_LATCHED] = 0.0


@njit(cache=True, error_model='numpy')
def pwm_set_duty(w: np.ndarray, duty: float) -> None:
    """:meth:`Pwm.set_duty_cycle` on ``w`` (``duty`` finite): the register, clipped to [0, 1]."""
    w[W_DUTY] = 1.0 if duty > 1.0 else (0.0 if duty < 0.0 else duty)


@njit(cache=True, error_model='numpy')
def pwm_next_edge(w: np.ndarray) -> float:
    """:meth:`Pwm.next_edge_s` of ``w`` [s]."""
    if w[W_T_OFF] < _INF:
        return w[W_T_OFF]  # on, and switching off within the period in progress
    start = w[W_NEXT_START]
    period = w[W_PENDING]
    if period != w[W_PERIOD]:
        anchor = start
        k = 0.0
    else:
        anchor = w[W_ANCHOR]
        k = w[W_K] + 1.0
    on, t_off = _latch(
        w[W_DUTY], period, w[W_MIN_PULSE], anchor, k, start, anchor + (k + 1.0) * period
    )
    if on != (w[W_GATE] != 0.0):
        return start
    return t_off  # on all along to t_off (inf: no change; later periods latch the same duty)


@njit(cache=True, error_model='numpy')
def pwm_advance(w: np.ndarray, t_end: float, times: np.ndarray, states: np.ndarray) -> int:
    """:meth:`Pwm.advance` of ``w`` to ``t_end`` [s] (``t_now <= t_end < inf``).

    Returns the number ``n`` of edges on the way. Their times [s] and new gate states go into
    ``times`` and ``states`` (room ``m``): all of them if ``n <= m``, else the first ``m - 1``
    and the last one in slot ``m - 1``.
    """
    room = times.shape[0]
    t_off = w[W_T_OFF]
    next_start = w[W_NEXT_START]
    if t_end < next_start and t_end < t_off:  # nothing happens before t_end
        w[W_T_NOW] = t_end
        return 0
    n = 0
    gate = w[W_GATE] != 0.0
    min_pulse = w[W_MIN_PULSE]
    while True:
        if t_off <= t_end and t_off < next_start:
            gate = False
            slot = n if n < room else room - 1
            times[slot] = t_off
            states[slot] = False
            n += 1
            t_off = _INF
            continue
        if next_start > t_end:
            break
        # a period starts at next_start: latch the duty
        start = next_start
        period = w[W_PENDING]
        if period != w[W_PERIOD]:
            w[W_PERIOD] = period
            w[W_ANCHOR] = start
            k = 0.0
        else:
            k = w[W_K] + 1.0
        w[W_K] = k
        anchor = w[W_ANCHOR]
        next_start = anchor + (k + 1.0) * period
        duty = w[W_DUTY]
        w[W_LATCHED] = duty
        on, t_off = _latch(duty, period, min_pulse, anchor, k, start, next_start)
        if on != gate:
            gate = on
            slot = n if n < room else room - 1
            times[slot] = start
            states[slot] = on
            n += 1
        if next_start <= t_end and _constant(duty, period, min_pulse):
            # every later period latches the same constant gate: no edge up to t_end; on
            # to the last period start <= t_end, with the start times of the loop
            k = _last_period_at_or_before(anchor, period, k, t_end)
            w[W_K] = k
            next_start = anchor + (k + 1.0) * period
    w[W_GATE] = 1.0 if gate else 0.0
    w[W_T_OFF] = t_off
    w[W_NEXT_START] = next_start
    w[W_T_NOW] = t_end
    return n


@njit(cache=True, error_model='numpy')
def _edges(w: np.ndarray, t_end: float) -> np.ndarray:
    """:func:`pwm_advance` of ``w`` to ``t_end`` [s] with every edge: shape ``(n, 2)``, rows
    ``(time [s], new gate state 1.0 or 0.0)``."""
    before = w.copy()
    times = np.empty(_EDGE_ROOM)
    states = np.empty(_EDGE_ROOM, dtype=np.bool_)
    n = pwm_advance(w, t_end, times, states)
    if n > _EDGE_ROOM:  # again from the same state, with room for all
        w[:] = before
        times = np.empty(n)
        states = np.empty(n, dtype=np.bool_)
        pwm_advance(w, t_end, times, states)
    edges = np.empty((n, 2))
    for i in range(n):
        edges[i, 0] = times[i]
        edges[i, 1] = 1.0 if states[i] else 0.0
    return edges


class Pwm:
    """PWM generator for one valve; time in seconds, duty cycle in [0, 1].

    Args:
        period_s: PWM period T [s], finite and > 0 (LASHIP: 0.033 s).
        min_pulse_width_s: shortest on-pulse or off-gap the valve driver produces [s],
            ``0 <= min_pulse_width_s < period_s``; shorter ones are dropped (see module
            docstring).
        phase_s: time of the start of period 0 [s], finite; periods start at
            ``phase_s + k * period_s`` for every integer ``k``.

    The generator starts as after ``reset(0.0)``: time 0, duty 0, gate off. Its whole state is
    the array :attr:`state` (layout ``W_*``).
    """

    __slots__ = ('state',)

    def __init__(
        self, period_s: float, *, min_pulse_width_s: float = 0.0, phase_s: float = 0.0
    ) -> None:
        period_s = _check_period(period_s)
        min_pulse_width_s = float(min_pulse_width_s)
        if not (0.0 <= min_pulse_width_s < period_s):
            raise ValueError(
                'min_pulse_width_s must satisfy 0 <= min_pulse_width_s < period_s '
                f'({period_s!r}), got {min_pulse_width_s!r}'
            )
        phase_s = float(phase_s)
        if not _isfinite(phase_s):
            raise ValueError(f'phase_s must be finite, got {phase_s!r}')
        #: The generator's state (float64, ``PWM_STATE_SIZE``), what the compiled steps take.
        self.state = np.zeros(PWM_STATE_SIZE)
        self.state[W_PERIOD] = self.state[W_PENDING] = period_s
        self.state[W_MIN_PULSE] = min_pulse_width_s
        self.state[W_PHASE] = phase_s
        self.reset(0.0)

    def __copy__(self) -> Pwm:
        """An independent generator in the same state (``copy.copy``)."""
        twin = Pwm.__new__(Pwm)
        twin.state = self.state.copy()
        return twin

    def load_kernels(self) -> None:
        """Load (or compile) the compiled steps of every method now, on a copy: a node calls
        it before its first callback, which would otherwise wait for them (seconds without
        numba's cache). This generator does not change."""
        twin = self.__copy__()
        twin.set_duty_cycle(0.5)
        twin.advance(twin.t_now_s + 2.5 * twin.period_s)
        twin.next_edge_s()
        twin.skip_to(twin.t_now_s + 4.0 * twin.period_s)
        twin.reset(0.0)

    # -- configuration -------------------------------------------------------------

    @property
    def period_s(self) -> float:
        """PWM period [s]: the value last set (active from the next period start on).

        Setting it validates the value (finite, > 0, > ``min_pulse_width_s``; else
        ``ValueError`` and no change). The period in progress keeps its length; at the
        next period start ``s`` the timeline is re-anchored there, so periods then
        start at ``s + k * new_period``.
        """
        return float(self.state[W_PENDING])

    @period_s.setter
    def period_s(self, value: float) -> None:
        value = _check_period(value)
        if not self.min_pulse_width_s < value:
            raise ValueError(
                f'period_s must be > min_pulse_width_s ({self.min_pulse_width_s!r}), got {value!r}'
            )
        self.state[W_PENDING] = value

    @property
    def min_pulse_width_s(self) -> float:
        """Shortest pulse or gap produced [s]."""
        return float(self.state[W_MIN_PULSE])

    @property
    def phase_s(self) -> float:
        """Start of period 0 [s] (the timeline origin used by :meth:`reset`)."""
        return float(self.state[W_PHASE])

    # -- state ---------------------------------------------------------------------

    @property
    def t_now_s(self) -> float:
        """Time [s] up to which the generator has been advanced."""
        return float(self.state[W_T_NOW])

    @property
    def next_period_start_s(self) -> float:
        """Start of the next period not yet latched [s]: a duty set before it is latched there."""
        return float(self.state[W_NEXT_START])

    @property
    def gate(self) -> bool:
        """Gate state at :attr:`t_now_s` (True: solenoid energised)."""
        return bool(self.state[W_GATE] != 0.0)

    @property
    def duty_cycle(self) -> float:
        """Duty cycle last set, in [0, 1] (latched at the next period start)."""
        return float(self.state[W_DUTY])

    @property
    def latched_duty_cycle(self) -> float:
        """Duty cycle latched for the period in progress, in [0, 1]."""
        return float(self.state[W_LATCHED])

    def set_duty_cycle(self, duty: float) -> None:
        """Write the duty-cycle register: ``duty`` clipped to [0, 1].

        Takes effect at the next period start (a start at exactly :attr:`t_now_s` after
        :meth:`reset` counts as next).

        Raises:
            ValueError: ``duty`` is not finite.
        """
        duty = float(duty)
        if not _isfinite(duty):
            raise ValueError(f'duty cycle must be finite, got {duty!r}')
        self.state[W_DUTY] = 1.0 if duty > 1.0 else (0.0 if duty < 0.0 else duty)  # pwm_set_duty

    def reset(self, t_s: float = 0.0) -> None:
        """Restart at time ``t_s`` [s]: duty 0, gate off, a pending period applied.

        The timeline is re-anchored at ``phase_s`` with the current period. The first
        period start at or after ``t_s`` is not yet latched: a duty set right after
        ``reset(t_s)`` applies from that start, even if it is ``t_s`` itself; then the
        next :meth:`advance` reports its edge at ``t_s`` (the one case of an edge at the
        start time of an ``advance`` interval).
        """
        t_s = float(t_s)
        if not _isfinite(t_s):
            raise ValueError(f't_s must be finite, got {t_s!r}')
        pwm_reset(self.state, t_s)

    def skip_to(self, t_s: float) -> None:
        """Go on at ``t_s`` [s] (:attr:`t_now_s` if later) without the edges on the way.

        After a clock jump or a stall: :meth:`reset` there with the duty register kept, so
        the gate is off until the duty applies from the next period start.
        """
        duty = self.duty_cycle
        self.reset(max(t_s, self.t_now_s))
        self.set_duty_cycle(duty)

    def advance(self, t_end_s: float) -> list[tuple[float, bool]]:
        """Advance to ``t_end_s`` [s] and return the gate edges on the way.

        Returns:
            ``[(time_s, new_gate_state), ...]`` for every change of the gate with
            ``t_now < time_s <= t_end_s``, in time order; afterwards ``t_now_s ==
            t_end_s``. A period starting exactly at ``t_end_s`` is latched in this call.

        Raises:
            ValueError: ``t_end_s`` is before :attr:`t_now_s` or not finite.
        """
        t_end_s = float(t_end_s)
        state = self.state
        if not (state[W_T_NOW] <= t_end_s < _INF):
            raise ValueError(
                f't_end_s must be finite and >= t_now_s ({self.t_now_s!r}), got {t_end_s!r}'
            )
        if t_end_s < state[W_NEXT_START] and t_end_s < state[W_T_OFF]:
            state[W_T_NOW] = t_end_s  # nothing happens before t_end (pwm_advance's first case)
            return []
        return [(t, gate != 0.0) for t, gate in _edges(state, t_end_s).tolist()]

    def next_edge_s(self) -> float:
        """Time [s] of the next gate change after :attr:`t_now_s` if no duty is written meanwhile.

        ``math.inf`` if the gate stays as it is (duty 0 with the gate off, duty 1 or a
        dropped gap with the gate on). The same instant as the first edge :meth:`advance`
        would report; the generator is not changed.
        """
        return pwm_next_edge(self.state)


def _check_period(period_s: float) -> float:
    period_s = float(period_s)
    if not (0.0 < period_s < _INF):
        raise ValueError(f'period_s must be finite and > 0, got {period_s!r}')
    return period_s
