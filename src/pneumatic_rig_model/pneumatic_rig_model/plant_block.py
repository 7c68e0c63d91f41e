"""The plant for a block of candidate parameter sets at once, on the processor's vector units.

Calibration (docs/CALIBRATION.md) replays one recording with many parameter sets. Here
:data:`BLOCK_LANES` of them are integrated side by side: state and parameters in
structure-of-arrays layout (row ``k`` of a block at ``k * BLOCK_LANES + lane``), one loop over
the lanes per piece of each step, which LLVM vectorises (AVX-512: 8 doubles at a time).

What makes the loops vectorise (measured on the development machine, docs/CALIBRATION.md
"Speed"): every branch of the scalar kernel's step computed and one result selected (no
control flow: ``&``/``|`` between conditions, never ``and``/``or``), both directions of a
restriction read and blended arithmetically (no address that depends on a pressure), the
helpers inlined (``inline='always'``, small), and one flat array per block (slices of one
buffer as separate arguments make LLVM give up on the overlap checks).

The arithmetic is that of :mod:`pneumatic_rig_model.plant` operation for operation: a block
gives the scalar kernel's results bit for bit (``test_plant_block.py`` holds them together;
a change to the plant's physics must be made in both). It covers the configuration of a
LASHIP-like rig (:func:`block_supported`): the ISO 6358 law, a 3/2 valve per chamber, both
flow-control valves, no leak, no stuck valve, one pressure sub-step per step. Other
parameter sets are replayed by the scalar kernel.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from . import plant as P
from .flow import LAW_ISO6358

__all__ = ['BLOCK_LANES', 'block_supported', 'replay_blocks']

#: Candidates per block. LLVM's cost model leaves a loop of 8 lanes scalar; 16 vectorise
#: (16 and 32 measured alike: 11.7 ns per candidate-step against the scalar 50 ns).
BLOCK_LANES = 16
L = BLOCK_LANES  # short for the row stride in the index arithmetic below (a compile-time constant)


def block_supported(parameters: np.ndarray) -> bool:
    """Whether every packed parameter row (N, PARAMETER_SIZE) is of the configuration the
    block kernel covers (the module docstring)."""
    p = np.asarray(parameters)
    return bool(
        p.shape[0] > 0
        and np.all(p[:, P.P_LAW] == LAW_ISO6358)
        and np.all(p[:, P.P_WIRING] == P.WIRING_THREE_WAY)
        and np.all(p[:, P.P_FCV_A] > 0.0)
        and np.all(p[:, P.P_FCV_B] > 0.0)
        and np.all(p[:, P.P_LEAKS] == 0.0)
        and np.all(p[:, P.P_VALVE_A + P.V_STUCK] < 0.0)
        and np.all(p[:, P.P_VALVE_B + P.V_STUCK] < 0.0)
        and np.all(p[:, P.P_SUBSTEPS] == 1.0)
    )


@njit(cache=True, error_model='numpy', inline='always')
def _flow(p1: float, p2: float, pr: np.ndarray, o: int, i: int) -> float:
    """Signed mass flow [kg/s] 1 -> 2 of lane ``i``'s restriction at coefficient row ``o``:
    :func:`~pneumatic_rig_model.flow.restriction_direction` + ``directed_flow`` (ISO 6358)."""
    forward = p1 >= p2
    up = p1 if forward else p2
    down = p2 if forward else p1
    sign = 1.0 if forward else -1.0
    w = 1.0 if forward else 0.0  # both directions read and blended (exact for w in {0, 1})
    v = 1.0 - w
    c0 = pr[o * L + i] * w + pr[(o + 6) * L + i] * v
    c1 = pr[(o + 1) * L + i] * w + pr[(o + 7) * L + i] * v
    c2 = pr[(o + 2) * L + i] * w + pr[(o + 8) * L + i] * v
    c3 = pr[(o + 3) * L + i] * w + pr[(o + 9) * L + i] * v
    c4 = pr[(o + 4) * L + i] * w + pr[(o + 10) * L + i] * v
    ratio = down / up
    s = (ratio - c1) * c2
    subsonic = c0 * up * (1.0 - s * s) ** 0.5
    laminar = c0 * up * c4 * (1.0 - ratio)
    q = c0 * up if ratio <= c1 else (laminar if ratio > c3 else subsonic)
    return sign * (0.0 if up <= down else q)


@njit(cache=True, error_model='numpy', inline='always')
def _side_rates(
    side: int,
    chamber: float,
    pipe: float,
    opening: float,
    inverse_volume: float,
    dv_dt: float,
    pr: np.ndarray,
    i: int,
) -> tuple[float, float, float]:
    """``plant._side_rates`` of a 3/2 valve with a flow-control valve, lane ``i``."""
    rt = pr[P.P_R * L + i] * pr[P.P_TEMPERATURE * L + i]
    fcv = P.P_FCV_A + P.FCV_SIZE * side
    valve = P.P_VALVE_A + P.VALVE_SIZE * side
    q_in = _flow(pipe, chamber, pr, fcv + P.F_PATH, i)
    supply = _flow(pr[P.P_SUPPLY * L + i], pipe, pr, valve + P.V_SUPPLY, i)
    exhaust = _flow(pipe, pr[P.P_AMBIENT * L + i], pr, valve + P.V_EXHAUST, i)
    q_supply = opening * supply if opening > 0.0 else 0.0
    closing = 1.0 - opening
    q_exhaust = closing * exhaust if closing > 0.0 else 0.0
    dpipe = (
        pr[P.P_N_PIPE * L + i]
        * rt
        * pr[(fcv + P.F_INVERSE_VOLUME) * L + i]
        * (q_supply - q_exhaust - q_in)
    )
    dchamber = pr[P.P_N * L + i] * inverse_volume * (rt * q_in - chamber * dv_dt)
    return dchamber, dpipe, q_supply


@njit(cache=True, error_model='numpy', inline='always')
def _from_rest(
    applied: float, h: float, positive_n: float, negative_n: float, scale: float, mass: float
) -> tuple[float, float]:
    """``plant._from_rest``: ``(v_new, dx)`` after ``h`` from rest."""
    direction = 1.0 if applied >= 0.0 else -1.0
    static = scale * (positive_n if direction > 0.0 else negative_n)
    v_new = h * (applied - direction * static) / mass
    stuck = abs(applied) <= static
    return (0.0 if stuck else v_new), (0.0 if stuck else 0.5 * v_new * h)


@njit(cache=True, error_model='numpy', inline='always')
def _spool(opening: float, delay: float, gate: float, h: float, switching: float) -> tuple:
    """``plant._spool_update``: the opening and the delay left after ``h``."""
    step = (h - delay) / switching
    travelled = min(gate, opening + step) if gate > opening else max(gate, opening - step)
    moved = opening if delay >= h else (gate if switching <= 0.0 else travelled)
    new_opening = opening if opening == gate else moved
    new_delay = 0.0 if opening == gate else (delay - h if delay >= h else 0.0)
    return new_opening, new_delay


@njit(cache=True, error_model='numpy')
def _mechanics(s: np.ndarray, pr: np.ndarray, h: float, volumes: np.ndarray) -> None:
    """``plant._mechanics_step`` of every lane; ``volumes`` rows: 1 / V_a, 1 / V_b [1/m^3],
    dV_a/dt, dV_b/dt [m^3/s] at the step's mid position."""
    for i in range(L):
        positive_n, negative_n = pr[P.P_FS_POS * L + i], pr[P.P_FS_NEG * L + i]
        scale, mass = pr[P.P_FRICTION_SCALE * L + i], pr[P.P_MASS * L + i]
        stroke = pr[P.P_STROKE * L + i]
        area_a, area_b = pr[P.P_AREA_A * L + i], pr[P.P_AREA_B * L + i]
        load = pr[P.P_LOAD * L + i]
        s[P.S_OPENING_A * L + i], s[P.S_DELAY_A * L + i] = _spool(
            s[P.S_OPENING_A * L + i],
            s[P.S_DELAY_A * L + i],
            s[P.S_GATE_A * L + i],
            h,
            pr[(P.P_VALVE_A + P.V_SWITCH) * L + i],
        )
        s[P.S_OPENING_B * L + i], s[P.S_DELAY_B * L + i] = _spool(
            s[P.S_OPENING_B * L + i],
            s[P.S_DELAY_B * L + i],
            s[P.S_GATE_B * L + i],
            h,
            pr[(P.P_VALVE_B + P.V_SWITCH) * L + i],
        )
        force = (
            s[P.S_PRESSURE_A * L + i] * area_a
            - s[P.S_PRESSURE_B * L + i] * area_b
            - pr[P.P_AMBIENT * L + i] * (area_a - area_b)
        )
        applied = force - load
        x = s[P.S_POSITION * L + i]
        v = s[P.S_VELOCITY * L + i]
        # breakaway within the last step (at rest only)
        towards = 1.0 if applied >= 0.0 else -1.0
        static = scale * (positive_n if towards > 0.0 else negative_n)
        before = (s[P.S_FORCE * L + i] - load) * towards
        now = applied * towards
        broke = (v == 0.0) & (now > static) & (static >= before)
        duration = h + h * (now - static) / (now - before) if broke else h
        s[P.S_FORCE * L + i] = force
        # the motion: from rest, or sliding (plant._motion_update with _sliding_friction)
        v_rest, dx_rest = _from_rest(applied, duration, positive_n, negative_n, scale, mass)
        direction = 1.0 if v > 0.0 else -1.0
        positive = direction > 0.0
        speed = abs(v)
        static_n = positive_n if positive else negative_n
        limit = pr[P.P_VLIM_POS * L + i] if positive else pr[P.P_VLIM_NEG * L + i]
        c0 = pr[P.P_CP0 * L + i] if positive else pr[P.P_CN0 * L + i]
        c1 = pr[P.P_CP1 * L + i] if positive else pr[P.P_CN1 * L + i]
        c2 = pr[P.P_CP2 * L + i] if positive else pr[P.P_CN2 * L + i]
        stick = pr[P.P_STICK_RATIO * L + i] * limit
        at_limit = c0 + c1 * limit + c2 * limit * limit
        curve = scale * (c0 + c1 * speed + c2 * speed * speed)
        blend = scale * (static_n + (at_limit - static_n) * (speed - stick) / (limit - stick))
        friction = curve if speed >= limit else (scale * static_n if speed <= stick else blend)
        acceleration = (applied - direction * friction) / mass
        v_new = v + duration * acceleration
        keeps = v_new * direction > 0.0
        to_rest = -v / acceleration
        v_after, dx_after = _from_rest(
            applied, duration - to_rest, positive_n, negative_n, scale, mass
        )
        v_slide = v_new if keeps else v_after
        dx_slide = 0.5 * (v + v_new) * duration if keeps else 0.5 * v * to_rest + dx_after
        v_end = v_rest if v == 0.0 else v_slide
        x_new = x + (dx_rest if v == 0.0 else dx_slide)
        low = x_new <= 0.0
        high = (x_new > 0.0) & (x_new >= stroke)
        x_new = 0.0 if low else (stroke if high else x_new)
        v_end = 0.0 if (low & (v_end < 0.0)) | (high & (v_end > 0.0)) else v_end
        s[P.S_POSITION * L + i] = x_new
        s[P.S_VELOCITY * L + i] = v_end
        dx_dt = (x_new - x) / h
        x_mid = 0.5 * (x + x_new)
        volumes[i] = 1.0 / (pr[P.P_DEAD_A * L + i] + area_a * x_mid)
        volumes[L + i] = 1.0 / (pr[P.P_DEAD_B * L + i] + area_b * (stroke - x_mid))
        volumes[2 * L + i] = area_a * dx_dt
        volumes[3 * L + i] = -area_b * dx_dt


@njit(cache=True, error_model='numpy')
def _pressures(s: np.ndarray, pr: np.ndarray, h: float, volumes: np.ndarray) -> None:
    """``plant._pressure_step`` (Heun) of every lane over ``h`` [s], then the step's time."""
    for i in range(L):
        pa, pb = s[P.S_PRESSURE_A * L + i], s[P.S_PRESSURE_B * L + i]
        ppa, ppb = s[P.S_PIPE_A * L + i], s[P.S_PIPE_B * L + i]
        oa, ob = s[P.S_OPENING_A * L + i], s[P.S_OPENING_B * L + i]
        iva, ivb = volumes[i], volumes[L + i]
        dva, dvb = volumes[2 * L + i], volumes[3 * L + i]
        da1, dpa1, qa1 = _side_rates(0, pa, ppa, oa, iva, dva, pr, i)
        db1, dpb1, qb1 = _side_rates(1, pb, ppb, ob, ivb, dvb, pr, i)
        pa2, pb2 = pa + h * da1, pb + h * db1
        da2, dpa2, qa2 = _side_rates(0, pa2, ppa + h * dpa1, oa, iva, dva, pr, i)
        db2, dpb2, qb2 = _side_rates(1, pb2, ppb + h * dpb1, ob, ivb, dvb, pr, i)
        s[P.S_PRESSURE_A * L + i] = pa + 0.5 * h * (da1 + da2)
        s[P.S_PRESSURE_B * L + i] = pb + 0.5 * h * (db1 + db2)
        s[P.S_PIPE_A * L + i] = ppa + 0.5 * h * (dpa1 + dpa2)
        s[P.S_PIPE_B * L + i] = ppb + 0.5 * h * (dpb1 + dpb2)
        s[P.S_SUPPLY_MASS * L + i] += 0.5 * h * (qa1 + qa2 + qb1 + qb2)
        s[P.S_TIME * L + i] += h


@njit(cache=True, error_model='numpy')
def _advance(
    s: np.ndarray,
    pr: np.ndarray,
    gate_a: bool,
    gate_b: bool,
    duration_s: float,
    step_s: float,
    volumes: np.ndarray,
) -> None:
    """``plant.advance`` of every lane (the same gates, the same steps)."""
    if duration_s <= 0.0:
        return
    steps = int(math.ceil(duration_s / step_s - 1e-9))
    h = duration_s / steps
    ga = 1.0 if gate_a else 0.0
    gb = 1.0 if gate_b else 0.0
    for i in range(L):
        if ga != s[P.S_GATE_A * L + i]:
            opening = pr[(P.P_VALVE_A + P.V_OPEN_DELAY) * L + i]
            closing = pr[(P.P_VALVE_A + P.V_CLOSE_DELAY) * L + i]
            s[P.S_DELAY_A * L + i] = opening if ga > 0.0 else closing
            s[P.S_GATE_A * L + i] = ga
        if gb != s[P.S_GATE_B * L + i]:
            opening = pr[(P.P_VALVE_B + P.V_OPEN_DELAY) * L + i]
            closing = pr[(P.P_VALVE_B + P.V_CLOSE_DELAY) * L + i]
            s[P.S_DELAY_B * L + i] = opening if gb > 0.0 else closing
            s[P.S_GATE_B * L + i] = gb
    for _ in range(steps):
        _mechanics(s, pr, h, volumes)
        _pressures(s, pr, h, volumes)


@njit(cache=True, error_model='numpy')
def _record(s: np.ndarray, out: np.ndarray, j: int) -> None:
    for i in range(L):
        for c in range(5):
            out[i, j, c] = s[P.SAMPLED_STATE[c] * L + i]


@njit(cache=True, error_model='numpy')
def _sampled(
    s: np.ndarray,
    pr: np.ndarray,
    segment_end_s: np.ndarray,
    segment_gate_a: np.ndarray,
    segment_gate_b: np.ndarray,
    sample_time_s: np.ndarray,
    step_s: float,
    out: np.ndarray,
) -> None:
    """``plant.advance_sampled`` of one block; ``out`` (BLOCK_LANES, n_samples, 5)."""
    volumes = np.empty(4 * L)
    j = 0
    n_samples = sample_time_s.shape[0]
    t = P.S_TIME * L  # every lane's time is the same: lane 0's drives the events
    for k in range(segment_end_s.shape[0]):
        end = segment_end_s[k]
        while True:
            target = end
            if j < n_samples and sample_time_s[j] < end:
                target = sample_time_s[j]
            if target > s[t]:
                duration = target - s[t]
                _advance(s, pr, segment_gate_a[k], segment_gate_b[k], duration, step_s, volumes)
                for i in range(L):
                    s[t + i] = target  # as the scalar kernel: exactly at the event time
            if j < n_samples and sample_time_s[j] <= target and target < end:
                _record(s, out, j)
                j += 1
            elif target >= end:
                break
    while j < n_samples and sample_time_s[j] <= s[t]:
        _record(s, out, j)
        j += 1


@njit(parallel=True, cache=True, error_model='numpy')
def replay_blocks(
    states: np.ndarray,
    parameters: np.ndarray,
    segment_end_s: np.ndarray,
    segment_gate_a: np.ndarray,
    segment_gate_b: np.ndarray,
    sample_time_s: np.ndarray,
    step_s: float,
    out: np.ndarray,
) -> None:
    """Integrate blocks of :data:`BLOCK_LANES` candidates through the same gate segments,
    sampled at the same times, the blocks spread over the cores.

    ``states`` (B, STATE_SIZE * BLOCK_LANES) and ``parameters``
    (B, PARAMETER_SIZE * BLOCK_LANES): one block per row in structure-of-arrays layout (row
    ``k`` of lane ``i`` at ``k * BLOCK_LANES + i``), in place; ``out``
    (B, BLOCK_LANES, n_samples, 5): the ``SAMPLED_STATE`` columns of each candidate.
    """
    for b in prange(states.shape[0]):
        _sampled(
            states[b],
            parameters[b],
            segment_end_s,
            segment_gate_a,
            segment_gate_b,
            sample_time_s,
            step_s,
            out[b],
        )
