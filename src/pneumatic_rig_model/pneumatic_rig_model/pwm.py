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
"""

from __future__ import annotations

import math

__all__ = ['Pwm']

_isfinite = math.isfinite
_INF = math.inf


class Pwm:
    """PWM generator for one valve; time in seconds, duty cycle in [0, 1].

    Args:
        period_s: PWM period T [s], finite and > 0 (LASHIP: 0.033 s).
        min_pulse_width_s: shortest on-pulse or off-gap the valve driver produces [s],
            ``0 <= min_pulse_width_s < period_s``; shorter ones are dropped (see module
            docstring).
        phase_s: time of the start of period 0 [s], finite; periods start at
            ``phase_s + k * period_s`` for every integer ``k``.

    The generator starts as after ``reset(0.0)``: time 0, duty 0, gate off.
    """

    __slots__ = (
        '_period',
        '_pending_period',
        '_min_pulse',
        '_phase',
        '_anchor',
        '_k',
        '_next_start',
        '_t_off',
        '_t_now',
        '_gate',
        '_duty',
        '_latched_duty',
    )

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
        self._period = period_s
        self._pending_period = period_s
        self._min_pulse = min_pulse_width_s
        self._phase = phase_s
        self._duty = 0.0
        self.reset(0.0)

    # -- configuration -------------------------------------------------------------

    @property
    def period_s(self) -> float:
        """PWM period [s]: the value last set (active from the next period start on).

        Setting it validates the value (finite, > 0, > ``min_pulse_width_s``; else
        ``ValueError`` and no change). The period in progress keeps its length; at the
        next period start ``s`` the timeline is re-anchored there, so periods then
        start at ``s + k * new_period``.
        """
        return self._pending_period

    @period_s.setter
    def period_s(self, value: float) -> None:
        value = _check_period(value)
        if not self._min_pulse < value:
            raise ValueError(
                f'period_s must be > min_pulse_width_s ({self._min_pulse!r}), got {value!r}'
            )
        self._pending_period = value

    @property
    def min_pulse_width_s(self) -> float:
        """Shortest pulse or gap produced [s]."""
        return self._min_pulse

    @property
    def phase_s(self) -> float:
        """Start of period 0 [s] (the timeline origin used by :meth:`reset`)."""
        return self._phase

    # -- state ---------------------------------------------------------------------

    @property
    def t_now_s(self) -> float:
        """Time [s] up to which the generator has been advanced."""
        return self._t_now

    @property
    def next_period_start_s(self) -> float:
        """Start of the next period not yet latched [s]: a duty set before it is latched there."""
        return self._next_start

    @property
    def gate(self) -> bool:
        """Gate state at :attr:`t_now_s` (True: solenoid energised)."""
        return self._gate

    @property
    def duty_cycle(self) -> float:
        """Duty cycle last set, in [0, 1] (latched at the next period start)."""
        return self._duty

    @property
    def latched_duty_cycle(self) -> float:
        """Duty cycle latched for the period in progress, in [0, 1]."""
        return self._latched_duty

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
        self._duty = 1.0 if duty > 1.0 else (0.0 if duty < 0.0 else duty)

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
        period = self._pending_period
        self._period = period
        anchor = self._phase
        k0 = math.ceil((t_s - anchor) / period)
        # guard the rounding of the division: s_{k0} is the first start >= t_s
        while anchor + (k0 - 1) * period >= t_s:
            k0 -= 1
        while anchor + k0 * period < t_s:
            k0 += 1
        self._anchor = anchor
        self._k = k0 - 1  # the (partial) period in progress, latched with duty 0
        self._next_start = anchor + k0 * period
        self._t_off = _INF
        self._t_now = t_s
        self._gate = False
        self._duty = 0.0
        self._latched_duty = 0.0

    def skip_to(self, t_s: float) -> None:
        """Go on at ``t_s`` [s] (:attr:`t_now_s` if later) without the edges on the way.

        After a clock jump or a stall: :meth:`reset` there with the duty register kept, so
        the gate is off until the duty applies from the next period start.
        """
        duty = self._duty
        self.reset(max(t_s, self._t_now))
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
        t_off = self._t_off
        next_start = self._next_start
        if t_end_s < next_start and t_end_s < t_off:
            # fast path: nothing happens before t_end
            if not t_end_s >= self._t_now:
                raise ValueError(
                    f't_end_s must be finite and >= t_now_s ({self._t_now!r}), got {t_end_s!r}'
                )
            self._t_now = t_end_s
            return []
        if not (self._t_now <= t_end_s < _INF):
            raise ValueError(
                f't_end_s must be finite and >= t_now_s ({self._t_now!r}), got {t_end_s!r}'
            )
        edges: list[tuple[float, bool]] = []
        gate = self._gate
        while True:
            if t_off <= t_end_s and t_off < next_start:
                gate = False
                edges.append((t_off, False))
                t_off = _INF
                continue
            if next_start > t_end_s:
                break
            # a period starts at next_start: latch the duty
            start = next_start
            period = self._pending_period
            if period != self._period:
                self._period = period
                self._anchor = start
                self._k = k = 0
            else:
                self._k = k = self._k + 1
            anchor = self._anchor
            next_start = anchor + (k + 1) * period
            duty = self._duty
            self._latched_duty = duty
            on, t_off = _latch(duty, period, self._min_pulse, anchor, k, start, next_start)
            if on != gate:
                gate = on
                edges.append((start, on))
            if next_start <= t_end_s and _constant(duty, period, self._min_pulse):
                # every later period latches the same constant gate: no edge up to t_end; on
                # to the last period start <= t_end, with the start times of the loop
                k = _last_period_at_or_before(anchor, period, k, t_end_s)
                self._k = k
                next_start = anchor + (k + 1) * period
        self._gate = gate
        self._t_off = t_off
        self._next_start = next_start
        self._t_now = t_end_s
        return edges

    def next_edge_s(self) -> float:
        """Time [s] of the next gate change after :attr:`t_now_s` if no duty is written meanwhile.

        ``math.inf`` if the gate stays as it is (duty 0 with the gate off, duty 1 or a
        dropped gap with the gate on). The same instant as the first edge :meth:`advance`
        would report; the generator is not changed.
        """
        if self._t_off < _INF:
            return self._t_off  # on, and switching off within the period in progress
        start = self._next_start
        period = self._pending_period
        if period != self._period:
            anchor, k = start, 0
        else:
            anchor, k = self._anchor, self._k + 1
        on, t_off = _latch(
            self._duty, period, self._min_pulse, anchor, k, start, anchor + (k + 1) * period
        )
        if on != self._gate:
            return start
        return t_off  # on all along to t_off (inf: no change; later periods latch the same duty)


def _latch(
    duty: float,
    period: float,
    min_pulse: float,
    anchor: float,
    k: int,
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


def _constant(duty: float, period: float, min_pulse: float) -> bool:
    """Whether ``duty`` latches the same gate in every period (no float-resolution case).

    Duty 0 or 1, or the on-pulse or the off-gap shorter than the minimum width (the first
    two cases of :func:`_latch`, which do not depend on the period index).
    """
    on_time = duty * period
    return duty <= 0.0 or duty >= 1.0 or on_time < min_pulse or period - on_time < min_pulse


def _last_period_at_or_before(anchor: float, period: float, k: int, t_s: float) -> int:
    """The largest period index ``j >= k`` whose start ``anchor + j * period`` is <= ``t_s``.

    The starts are computed as :meth:`Pwm.advance` computes them; period ``k`` starts at or
    before ``t_s``.
    """
    j = max(k, math.floor((t_s - anchor) / period))
    # guard the rounding of the division
    while j > k and anchor + j * period > t_s:
        j -= 1
    while anchor + (j + 1) * period <= t_s:
        j += 1
    return j


def _check_period(period_s: float) -> float:
    period_s = float(period_s)
    if not (0.0 < period_s < _INF):
        raise ValueError(f'period_s must be finite and > 0, got {period_s!r}')
    return period_s
