"""Duty-cycle laws: controller output ``u`` -> PWM duty cycles of valves a and b.

A law maps ``u`` (dimensionless, clipped to [-1, 1]) to ``(duty_a, duty_b)`` in
[0, 1]^2, the fraction of each PWM period for which the solenoid of valve a / valve b is
energised. Which physical valve is ``a`` and which is ``b`` is the rig file's mapping
(LASHIP: valve A = 1V1, valve B = 1V2; IPA: valve 1, valve 2).

Laws, chosen by name (:func:`duty_cycle_law`):

* ``'laship'``: Locateli et al., servo-pneumatic positioning with on/off valves, eq. (6)
  (keeps at least one chamber pressurised at all times)::

      u > 0:  duty_a = 1,      duty_b = 1 - u
      u < 0:  duty_a = 1 + u,  duty_b = 1
      u = 0:  duty_a = 1,      duty_b = 1

  Sign check against the discussion of Fig. 10: a negative position error gives
  u ~ -0.2, "the duty cycle of the valve B control signal is set at 100 % and
  approximately at 80 % for valve A": ``laship_duty_cycles(-0.2) == (0.8, 1.0)``.

* ``'ipa'``: Faudzi et al. 2012 (intelligent pneumatic actuator), valve table of §II.
  Valve a is the inlet 2/2 valve of the regulated chamber, valve b its outlet valve;
  they are never energised together (both on is "no operation")::

      u > 0:  duty_a = u,  duty_b = 0
      u < 0:  duty_a = 0,  duty_b = -u
      u = 0:  duty_a = 0,  duty_b = 0

* ``'symmetric'``: complementary duty cycles, 50 % each at rest (assumed, a common
  textbook law)::

      duty_a = (1 + u) / 2,  duty_b = (1 - u) / 2

All laws are continuous in ``u`` (also at 0) and return plain Python floats. A
non-finite ``u`` is the caller's bug and raises ``ValueError``.
"""

from __future__ import annotations

import math
from collections.abc import Callable

from numba import njit

from pneumatic_rig_model.errors import ConfigError

__all__ = [
    'DUTY_CYCLE_LAWS',
    'IPA_LAW',
    'LASHIP_LAW',
    'SYMMETRIC_LAW',
    'DutyCycleLaw',
    'duty_cycle_law',
    'duty_cycles',
    'ipa_duty_cycles',
    'laship_duty_cycles',
    'symmetric_duty_cycles',
]

#: A duty-cycle law: ``u`` [-] -> ``(duty_a, duty_b)`` [-], both in [0, 1].
DutyCycleLaw = Callable[[float], tuple[float, float]]

_isfinite = math.isfinite


def _clipped(u: float) -> float:
    """``u`` [-] as a Python float clipped to [-1, 1].

    Raises:
        ValueError: ``u`` is not finite.
    """
    u = float(u)
    if not _isfinite(u):
        raise ValueError(f'controller output u must be finite, got {u!r}')
    return 1.0 if u > 1.0 else (-1.0 if u < -1.0 else u)


#: The laws' codes in :func:`duty_cycles` (and the compiled loop's state).
LASHIP_LAW, IPA_LAW, SYMMETRIC_LAW = 0, 1, 2


@njit(cache=True, error_model='numpy')
def duty_cycles(law: int, u: float) -> tuple[float, float]:
    """``(duty_a, duty_b)`` of the law coded ``law`` for ``u`` [-], ``u`` clipped to [-1, 1].

    The one implementation of the laws below, which the compiled loop
    (``closed_loop_kernel``) calls directly; ``u`` is not checked here (they check it).
    """
    u = 1.0 if u > 1.0 else (-1.0 if u < -1.0 else u)
    if law == LASHIP_LAW:
        if u > 0.0:
            return 1.0, 1.0 - u
        return 1.0 + u, 1.0
    if law == IPA_LAW:
        if u > 0.0:
            return u, 0.0
        return 0.0, 0.0 - u  # 0 - u: +0.0 at u = +-0, not -0.0
    return 0.5 * (1.0 + u), 0.5 * (1.0 - u)


def laship_duty_cycles(u: float) -> tuple[float, float]:
    """Locateli et al. eq. (6): ``(duty_a, duty_b)`` for ``u`` (clipped to [-1, 1]).

    ``u > 0``: ``(1, 1 - u)``; else ``(1 + u, 1)``: one chamber always pressurised.

    Raises:
        ValueError: ``u`` is not finite.
    """
    return duty_cycles(LASHIP_LAW, _clipped(u))


def ipa_duty_cycles(u: float) -> tuple[float, float]:
    """Faudzi et al. 2012 valve table: ``duty_a = max(u, 0)``, ``duty_b = max(-u, 0)``.

    Valve a is the inlet, valve b the outlet of the regulated chamber; ``u`` is clipped
    to [-1, 1]; the two valves are never both on.

    Raises:
        ValueError: ``u`` is not finite.
    """
    return duty_cycles(IPA_LAW, _clipped(u))


def symmetric_duty_cycles(u: float) -> tuple[float, float]:
    """Complementary law ``((1 + u) / 2, (1 - u) / 2)``, ``u`` clipped to [-1, 1].

    Raises:
        ValueError: ``u`` is not finite.
    """
    return duty_cycles(SYMMETRIC_LAW, _clipped(u))


#: The laws by name.
DUTY_CYCLE_LAWS: dict[str, DutyCycleLaw] = {
    'laship': laship_duty_cycles,
    'ipa': ipa_duty_cycles,
    'symmetric': symmetric_duty_cycles,
}


def duty_cycle_law(
    name: str,
    *,
    source: str = '<parameters>',
    key: str = 'duty_cycle_law',
) -> DutyCycleLaw:
    """Return the duty-cycle law called ``name`` (one of :data:`DUTY_CYCLE_LAWS`).

    Raises:
        ConfigError: ``ConfigError(source, key, ...)`` listing the allowed names if
            ``name`` is not a string or not a known law.
    """
    law = DUTY_CYCLE_LAWS.get(name) if isinstance(name, str) else None
    if law is None:
        allowed = ', '.join(repr(n) for n in DUTY_CYCLE_LAWS)
        message = f'expected one of {allowed}, got {name!r}'
        raise ConfigError(source, key, message) from None
    return law
