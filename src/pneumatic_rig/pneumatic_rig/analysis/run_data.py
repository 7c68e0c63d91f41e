"""One run of the rig as numpy arrays: what a bag holds, what metrics and plots read.

SI units throughout (m, m/s, N, Pa, duty in [0, 1], u in [-1, 1]); times are
seconds (float64) at which the value holds: the header stamp of stamped
messages, the bag log time otherwise. Times are kept as recorded (simulated
runs start at 0 s, a real rig's bag at its epoch time); metrics and plots work
relative to :meth:`RunData.start_time_s`. No rclpy here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from typing import ClassVar

import numpy as np
from numpy.typing import ArrayLike, NDArray
from pneumatic_rig_model.modes import CONTROLLER_MODES

__all__ = ['MODES', 'SIGNAL_TOPICS', 'RunData', 'TimeSeries']

#: Control modes: the setpoint is a position [m], a force [N], or (``open_loop``) the command u
#: itself [-], with no tracking error (the controller's modes).
MODES: tuple[str, ...] = CONTROLLER_MODES

#: RunData signal → relative topic it is published on (rig topic table).
SIGNAL_TOPICS: dict[str, str] = {
    'setpoint': 'setpoint',
    'control_effort': 'control_effort',
    'duty_a': 'valve_a/duty_cycle',
    'duty_b': 'valve_b/duty_cycle',
    'gate_a': 'valve_a/gate',
    'gate_b': 'valve_b/gate',
    'encoder_position': 'encoder/position',
    'pressure_a': 'chamber_a/pressure',
    'pressure_b': 'chamber_b/pressure',
    'supply_pressure': 'supply/pressure',
    'piston_position': 'piston/state',
    'piston_velocity': 'piston/state',
    'piston_effort': 'piston/state',
}

_BOOL_SIGNALS = frozenset({'gate_a', 'gate_b'})


@dataclass(eq=False)
class TimeSeries:
    """Samples ``y[i]`` holding from time ``t[i]`` on.

    Attributes:
        t: Sample times [s], float64, shape ``(n,)``, non-decreasing.
        y: Values, shape ``(n,)``: float64 in SI units, or bool for gates.
    """

    t: NDArray[np.float64]
    y: NDArray[np.generic]

    def __post_init__(self) -> None:
        """Coerce to 1-D arrays and check the shapes agree."""
        self.t = np.asarray(self.t, dtype=np.float64).reshape(-1)
        y = np.asarray(self.y)
        if y.dtype != np.bool_:
            y = y.astype(np.float64, copy=False)
        self.y = y.reshape(-1)
        if self.t.shape != self.y.shape:
            msg = f'TimeSeries: t has {self.t.size} samples but y has {self.y.size}'
            raise ValueError(msg)

    @classmethod
    def empty(cls, *, boolean: bool = False) -> TimeSeries:
        """Return a series without samples (float64, or bool if ``boolean``)."""
        return cls(np.empty(0), np.empty(0, dtype=np.bool_ if boolean else np.float64))

    def __len__(self) -> int:
        """Number of samples."""
        return int(self.t.size)

    def hold(self, times: ArrayLike, *, before: float = math.nan) -> NDArray[np.float64]:
        """Sample-and-hold (zero-order hold) the series onto ``times`` [s].

        The value at time ``tau`` is ``y[i]`` of the last sample with
        ``t[i] <= tau``; before the first sample it is ``before`` (NaN).
        Returns float64 (bools as 0.0 / 1.0).
        """
        tq = np.asarray(times, dtype=np.float64)
        out = np.full(tq.shape, before, dtype=np.float64)
        if self.t.size == 0:
            return out
        idx = np.searchsorted(self.t, tq, side='right') - 1
        ok = idx >= 0
        out[ok] = self.y.astype(np.float64, copy=False)[idx[ok]]
        return out

    def equals(self, other: TimeSeries, *, atol_t_s: float = 0.0) -> bool:
        """Whether ``other`` has the same values and dtype kind, times within ``atol_t_s``."""
        return (
            self.t.shape == other.t.shape
            and self.y.dtype.kind == other.y.dtype.kind
            and bool(np.all(np.abs(self.t - other.t) <= atol_t_s))
            and bool(np.array_equal(self.y, other.y, equal_nan=self.y.dtype.kind == 'f'))
        )


def _float_series() -> TimeSeries:
    return TimeSeries.empty()


def _bool_series() -> TimeSeries:
    return TimeSeries.empty(boolean=True)


@dataclass(eq=False)
class RunData:
    """One run: every signal of the rig topic table, any of them possibly empty.

    Attributes:
        setpoint: Reference, position [m] or force [N], or open loop the command u [-]
            (``mode``).
        control_effort: Controller output u in [-1, 1].
        duty_a, duty_b: PWM duty cycles in [0, 1].
        gate_a, gate_b: Solenoid energised (bool ``y``).
        encoder_position: Reported position [m] (``encoder/position``).
        pressure_a, pressure_b: Reported chamber absolute pressures [Pa].
        supply_pressure: Supply absolute pressure [Pa].
        piston_position, piston_velocity, piston_effort: Ground truth from
            ``piston/state``: [m], [m/s], net pneumatic force [N]; empty for a
            real rig's bag.
        mode: ``'position'``, ``'force'`` or ``'open_loop'`` (:data:`MODES`).
        scenario: Scenario name ('' if unknown).
        air_consumption_kg: Air mass drawn from the supply [kg] if known (the
            plant knows it; a real rig's bag does not).
    """

    SIGNALS: ClassVar[tuple[str, ...]] = tuple(SIGNAL_TOPICS)

    setpoint: TimeSeries = field(default_factory=_float_series)
    control_effort: TimeSeries = field(default_factory=_float_series)
    duty_a: TimeSeries = field(default_factory=_float_series)
    duty_b: TimeSeries = field(default_factory=_float_series)
    gate_a: TimeSeries = field(default_factory=_bool_series)
    gate_b: TimeSeries = field(default_factory=_bool_series)
    encoder_position: TimeSeries = field(default_factory=_float_series)
    pressure_a: TimeSeries = field(default_factory=_float_series)
    pressure_b: TimeSeries = field(default_factory=_float_series)
    supply_pressure: TimeSeries = field(default_factory=_float_series)
    piston_position: TimeSeries = field(default_factory=_float_series)
    piston_velocity: TimeSeries = field(default_factory=_float_series)
    piston_effort: TimeSeries = field(default_factory=_float_series)
    mode: str = 'position'
    scenario: str = ''
    air_consumption_kg: float | None = None

    def __post_init__(self) -> None:
        """Check the mode and make gate series boolean."""
        if self.mode not in MODES:
            msg = f'RunData: mode: expected one of {MODES}, got {self.mode!r}'
            raise ValueError(msg)
        for name in _BOOL_SIGNALS:
            ts = getattr(self, name)
            if ts.y.dtype != np.bool_:
                setattr(self, name, TimeSeries(ts.t, ts.y != 0))

    def series(self) -> dict[str, TimeSeries]:
        """Return signal name → series for every signal (empty ones included)."""
        return {name: getattr(self, name) for name in self.SIGNALS}

    def start_time_s(self) -> float:
        """Earliest sample time over all signals [s] (0.0 if the run is empty)."""
        starts = [ts.t[0] for ts in self.series().values() if len(ts)]
        return float(min(starts)) if starts else 0.0

    def end_time_s(self) -> float:
        """Latest sample time over all signals [s] (0.0 if the run is empty)."""
        ends = [ts.t[-1] for ts in self.series().values() if len(ts)]
        return float(max(ends)) if ends else 0.0

    def duration_s(self) -> float:
        """``end_time_s() - start_time_s()`` [s]."""
        return self.end_time_s() - self.start_time_s()

    def equals(self, other: RunData, *, atol_t_s: float = 0.0) -> bool:
        """Whether both runs hold the same samples (times within ``atol_t_s``) and metadata."""
        same_meta = (self.mode, self.scenario) == (other.mode, other.scenario) and (
            self.air_consumption_kg == other.air_consumption_kg
        )
        return same_meta and all(
            getattr(self, f.name).equals(getattr(other, f.name), atol_t_s=atol_t_s)
            for f in fields(self)
            if f.name in self.SIGNALS
        )
