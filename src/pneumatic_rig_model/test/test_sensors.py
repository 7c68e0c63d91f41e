"""Sensors as the hardware reports them: the encoder counts pitches, transducers filter (scipy)."""

from __future__ import annotations

import numpy as np
import pytest
from pneumatic_rig_model.sensors import (
    FilteredTransducer,
    QuantisingEncoder,
    SensorParameters,
    SensorSuite,
)
from scipy import signal


def test_encoder_readings_are_multiples_of_the_pitch() -> None:
    pitch = 1.69e-4  # Faudzi: 0.169 mm laser stripe pitch
    encoder = QuantisingEncoder(pitch)
    x = np.linspace(0.0, 0.2, 10007)
    readings = np.array([encoder.read(v) for v in x])
    counts = readings / pitch
    assert np.allclose(counts, np.round(counts), atol=1e-6)
    assert np.all(np.abs(readings - x) < pitch + 1e-12)
    assert np.all(readings <= x + 1e-12)
    assert np.array_equal(encoder.read_block(x), readings)


@pytest.mark.parametrize('order, cutoff_hz', [(1, 100.0), (2, 70.0), (4, 30.0)])
def test_transducer_filter_is_the_butterworth_of_scipy(order: int, cutoff_hz: float) -> None:
    rng = np.random.default_rng(3)
    x = rng.standard_normal(600)
    sensor = FilteredTransducer(
        noise_std=0.0,
        filter_order=order,
        cutoff_hz=cutoff_hz,
        sample_rate_hz=1000.0,
        rng=np.random.default_rng(0),
    )
    b, a = signal.butter(order, cutoff_hz, fs=1000.0)
    expected, _ = signal.lfilter(b, a, x, zi=signal.lfilter_zi(b, a) * x[0])
    one_by_one = [sensor.read(v) for v in x[:300]]
    block = sensor.read_block(x[300:])
    assert np.allclose(np.concatenate([one_by_one, block]), expected, rtol=0, atol=1e-12)


def test_low_pass_passes_dc_and_attenuates_the_noise() -> None:
    sensor = FilteredTransducer(
        noise_std=1e-4,
        filter_order=2,
        cutoff_hz=70.0,
        sample_rate_hz=1000.0,
        rng=np.random.default_rng(1),
    )
    readings = sensor.read_block(np.full(20000, 0.1))
    assert np.mean(readings) == pytest.approx(0.1, abs=2e-6)
    # white noise through a 70 Hz low-pass at 1 kHz keeps about sqrt(2 * 70 * 1.11 / 1000) of
    # its rms
    assert 0.2e-4 < np.std(readings) < 0.6e-4


def test_the_same_seed_gives_the_same_readings() -> None:
    parameters = SensorParameters('analog', 0.0, 2e-5, 2, 70.0, 200.0, 1, 100.0)
    first, second = (SensorSuite(parameters, sample_rate_hz=1000.0, seed=7) for _ in range(2))
    a = [first.position.read(0.07) for _ in range(50)] + [
        first.pressure_a.read(7e5) for _ in range(50)
    ]
    b = [second.position.read(0.07) for _ in range(50)] + [
        second.pressure_a.read(7e5) for _ in range(50)
    ]
    assert a == b
    other = SensorSuite(parameters, sample_rate_hz=1000.0, seed=8)
    assert [other.position.read(0.07) for _ in range(50)] != a[:50]
    first.reset()
    assert [first.position.read(0.07) for _ in range(50)] == a[:50]
