"""Sensors as the hardware reports them.

* :class:`QuantisingEncoder`: the IPA's optical reflective encoder on a 0.169 mm laser-stripe
  code strip (Faudzi et al. 2012, §I): whole counts of the pitch.
* :class:`FilteredTransducer`: an analog transducer with white noise and a digital
  Butterworth low-pass at the sampling rate: LASHIP's Balluff position transducer (2nd order,
  70 Hz) and HBM pressure transducers (1st order, 100 Hz) (Locateli et al.).

Noise is drawn from a seeded :class:`numpy.random.Generator`, so the same seed gives the
same readings. Filters are designed with :func:`scipy.signal.butter` and start in their
steady state at the first reading (a real filter has been running before the recording).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numba import njit

from .parameter_reader import ParameterReader

_NOISE_BLOCK = 4096
#: ``sensors.position.kind``: a quantising encoder or a filtered analog transducer.
POSITION_SENSOR_KINDS = ('encoder', 'analog')


@njit(cache=True, error_model='numpy')
def encoder_reading(x: float, pitch_m: float) -> float:
    """What an incremental encoder of pitch ``pitch_m`` [m] reports at ``x`` [m]: its completed
    counts, ``pitch * floor(x / pitch)`` (a 1e-9 count of slack, so that a position on a line
    reads that line). The encoder node's reading and the compiled loop's."""
    return pitch_m * math.floor(x / pitch_m + 1e-9)


class QuantisingEncoder:
    """Incremental encoder: reports ``pitch * floor(x / pitch)`` [m] (completed counts)."""

    def __init__(self, pitch_m: float) -> None:
        if not pitch_m > 0.0:
            raise ValueError(f'pitch_m must be positive, got {pitch_m!r}')
        self.pitch_m = pitch_m

    def read(self, true_value: float) -> float:
        return encoder_reading(true_value, self.pitch_m)

    def load_kernel(self) -> None:
        """Load (or compile) the compiled reading now (nothing is read)."""
        encoder_reading(0.0, self.pitch_m)

    def read_block(self, true_values: np.ndarray) -> np.ndarray:
        return self.pitch_m * np.floor(np.asarray(true_values, dtype=float) / self.pitch_m + 1e-9)

    def reset(self) -> None:
        """Stateless; present for a uniform sensor interface."""


@njit(cache=True, error_model='numpy')
def filter_step(b: np.ndarray, a: np.ndarray, z: np.ndarray, x: float) -> float:
    """One sample ``x`` of the direct form II transposed IIR filter, the recursion of
    :func:`scipy.signal.lfilter` (``a[0] == 1``); state ``z`` (``zi`` -> ``zf``) updated in
    place; returns the output. The plant node's readings and the compiled loop's
    (``closed_loop_kernel``) both filter through it."""
    order = b.shape[0] - 1
    yn = b[0] * x + z[0]
    for i in range(order - 1):
        z[i] = b[i + 1] * x + z[i + 1] - a[i + 1] * yn
    z[order - 1] = b[order] * x - a[order] * yn
    return yn


@njit(cache=True, error_model='numpy')
def _filter_block(
    b: np.ndarray, a: np.ndarray, z: np.ndarray, x: np.ndarray, y: np.ndarray
) -> None:
    """:func:`filter_step` over the block ``x``, output into ``y``."""
    for n in range(x.shape[0]):
        y[n] = filter_step(b, a, z, x[n])


class FilteredTransducer:
    """Noisy analog transducer followed by a digital Butterworth low-pass.

    ``noise_std`` in the unit of the measured value; ``cutoff_hz = 0`` means no filter.
    :meth:`read_block` filters a block, :meth:`read` one sample; the filter state carries
    over between calls (``zi`` -> ``zf``), so block and sample-wise reading agree.
    """

    def __init__(
        self,
        *,
        noise_std: float,
        filter_order: int,
        cutoff_hz: float,
        sample_rate_hz: float,
        rng: np.random.Generator,
    ) -> None:
        if noise_std < 0.0 or not math.isfinite(noise_std):
            raise ValueError(f'noise_std must be finite and >= 0, got {noise_std!r}')
        if cutoff_hz < 0.0 or (cutoff_hz > 0.0 and cutoff_hz >= sample_rate_hz / 2.0):
            raise ValueError(
                f'cutoff_hz must be in [0, {sample_rate_hz / 2.0}) (Nyquist), got {cutoff_hz!r}'
            )
        self.noise_std = noise_std
        self._rng = rng
        self._noise = np.empty(0)
        self._next = 0
        self.filtered = cutoff_hz > 0.0 and filter_order > 0
        if self.filtered:
            # imported here: scipy.signal takes ~0.7 s to import (scipy.stats with it), which
            # only a process that designs a filter pays, not every node that imports sensors
            from scipy import signal

            self._b, self._a = (
                np.asarray(v, dtype=float)
                for v in signal.butter(filter_order, cutoff_hz, fs=sample_rate_hz)
            )
            self._steady_state = signal.lfilter_zi(self._b, self._a)
        self._z: np.ndarray | None = None

    def reset(self) -> None:
        """Forget the filter state; the next reading restarts it in steady state."""
        self._z = None

    def load_kernel(self) -> None:
        """Load (or compile) the compiled filter step now, on a scratch state: nothing is
        read, no noise drawn, the filter state untouched."""
        if self.filtered:
            filter_step(self._b, self._a, np.zeros(self._a.size - 1), 0.0)

    def _refill(self) -> None:
        """Draw the next block of the noise stream."""
        self._noise = self._rng.standard_normal(_NOISE_BLOCK) * self.noise_std
        self._next = 0

    def _noise_block(self, n: int) -> np.ndarray:
        """The next ``n`` samples of this sensor's noise stream."""
        if self.noise_std == 0.0 or n == 0:
            return np.zeros(n)
        parts = []
        while n > 0:
            if self._next >= self._noise.size:
                self._refill()
            take = min(n, self._noise.size - self._next)
            parts.append(self._noise[self._next : self._next + take])
            self._next += take
            n -= take
        return parts[0] if len(parts) == 1 else np.concatenate(parts)

    def read_block(self, true_values: np.ndarray) -> np.ndarray:
        """Readings [unit of the value] of a block of true values, shape ``(n,)``."""
        x = np.asarray(true_values, dtype=float) + self._noise_block(len(true_values))
        if not self.filtered or x.size == 0:
            return x
        if self._z is None:
            self._z = self._steady_state * x[0]
        y = np.empty_like(x)
        _filter_block(self._b, self._a, self._z, x, y)
        return y

    def read(self, true_value: float) -> float:
        """One reading [unit of the value] of ``true_value`` (as :meth:`read_block` of one)."""
        noise = 0.0
        if self.noise_std != 0.0:
            if self._next >= self._noise.size:
                self._refill()
            noise = float(self._noise[self._next])
            self._next += 1
        x = true_value + noise
        if not self.filtered:
            return x
        if self._z is None:
            self._z = self._steady_state * x
        return filter_step(self._b, self._a, self._z, x)


@dataclass(frozen=True)
class SensorParameters:
    """Sensor configuration from the rig file's ``sensors.*`` keys."""

    position_kind: str  # 'encoder' or 'analog'
    encoder_pitch_m: float
    position_noise_std_m: float
    position_filter_order: int
    position_filter_cutoff_hz: float
    pressure_noise_std_pa: float
    pressure_filter_order: int
    pressure_filter_cutoff_hz: float

    @classmethod
    def from_parameters(cls, params: Mapping[str, Any], *, source: str) -> SensorParameters:
        reader = ParameterReader(params, source=source, prefix='sensors.')
        pos = reader.child('position.')
        kind = pos.choice('kind', POSITION_SENSOR_KINDS)
        if kind == 'encoder':
            pitch = pos.number('encoder_pitch_m', positive=True, unit='m')
            noise, order, cutoff = 0.0, 0, 0.0
        else:
            pitch = 0.0
            noise = pos.number('noise_std_m', minimum=0.0, unit='m')
            order = pos.integer('filter_order', minimum=0)
            cutoff = pos.number('filter_cutoff_hz', minimum=0.0, unit='Hz')
        prs = reader.child('pressure.')
        sensors = cls(
            position_kind=kind,
            encoder_pitch_m=pitch,
            position_noise_std_m=noise,
            position_filter_order=order,
            position_filter_cutoff_hz=cutoff,
            pressure_noise_std_pa=prs.number('noise_std_pa', minimum=0.0, unit='Pa'),
            pressure_filter_order=prs.integer('filter_order', minimum=0),
            pressure_filter_cutoff_hz=prs.number('filter_cutoff_hz', minimum=0.0, unit='Hz'),
        )
        reader.refuse_unknown()
        return sensors


class SensorSuite:
    """Position sensor and the two chamber pressure transducers of one rig.

    The supply pressure is the regulator's, noise-free.
    """

    def __init__(self, parameters: SensorParameters, *, sample_rate_hz: float, seed: int) -> None:
        self.parameters = parameters
        self.sample_rate_hz = sample_rate_hz
        self.seed = seed
        streams = np.random.SeedSequence(seed).spawn(3)
        p = parameters
        self.position: QuantisingEncoder | FilteredTransducer
        if p.position_kind == 'encoder':
            self.position = QuantisingEncoder(p.encoder_pitch_m)
        else:
            self.position = FilteredTransducer(
                noise_std=p.position_noise_std_m,
                filter_order=p.position_filter_order,
                cutoff_hz=p.position_filter_cutoff_hz,
                sample_rate_hz=sample_rate_hz,
                rng=np.random.default_rng(streams[0]),
            )
        self.pressure_a, self.pressure_b = (
            FilteredTransducer(
                noise_std=p.pressure_noise_std_pa,
                filter_order=p.pressure_filter_order,
                cutoff_hz=p.pressure_filter_cutoff_hz,
                sample_rate_hz=sample_rate_hz,
                rng=np.random.default_rng(stream),
            )
            for stream in streams[1:]
        )

    def load_kernels(self) -> None:
        """Load (or compile) every sensor's compiled reading now: a node calls it before its
        first sample, which would otherwise wait for them. Nothing is read, no state changes."""
        for sensor in (self.position, self.pressure_a, self.pressure_b):
            sensor.load_kernel()

    def reset(self) -> None:
        """Restart the filters and the noise streams from the seed."""
        self.__init__(self.parameters, sample_rate_hz=self.sample_rate_hz, seed=self.seed)  # type: ignore[misc]
