"""The closed loop's event timeline, compiled with numba: the engine of :mod:`.closed_loop`.

The four nodes' callbacks (reference, plant, controller, valve driver) in the node graph's
order per instant, with their state in arrays so that a run can stop at an instant and resume.
The steps the nodes take through the model core are the same compiled functions here:
:func:`~.pid.pid_update` (the controller's PID), :func:`~.pwm.pwm_advance` and the other PWM
steps (the valve driver's generators), :func:`~.plant.advance` (the plant) and
:func:`~.faults.sensor_fault_reading` (the sensor faults). What the kernel cannot call is
prepared by the caller:

* the reference values at every reference tick (``Profile.value``, the plain-float method);
* the sensors' noise and the sensor faults' noise, drawn from their generators in the order
  the reads take it;
* the plant parameters after each fault change (``pack_parameters``) and the supply pressure.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from . import pid as pid_core
from .duty_cycle import duty_cycles
from .faults import sensor_fault_reading
from .plant import S_FORCE, S_POSITION, S_PRESSURE_A, S_PRESSURE_B, S_VELOCITY, advance
from .pwm import (
    W_DUTY,
    W_GATE,
    W_PENDING,
    W_T_NOW,
    pwm_advance,
    pwm_next_edge,
    pwm_reset,
    pwm_set_duty,
)
from .sensors import encoder_reading, filter_step

INF = math.inf
NONE_NS = -1  # an unset optional instant / period
#: Samples after a (re)start during which the controller's sample grid may still move earlier
#: (the controller node's ``trigger: sensor``).
GRID_SETTLE_SAMPLES = 20
#: The most gate edges one valve driver callback publishes per valve: a callback at most a period
#: after the valve's next edge (later ones resume) sees at most three.
MAX_EDGES_PER_CALLBACK = 3

# --- integer state (st) ------------------------------------------------------------------
(
    I_LAST_NS,
    I_CHANGE,
    I_FAILED,
    I_NEXT_PLANT,
    I_NEXT_REF,
    I_NEXT_CTRL,
    I_REF_COUNT,
    I_REF_LAST_NS,
    I_HAS_REF_LAST,
    I_X_NS,
    I_PA_NS,
    I_PB_NS,
    I_HAS_SP,
    I_HAS_SP_PREV,
    I_SP_NS,
    I_HAS_LAST_SAMPLE,
    I_LAST_SAMPLE_NS,
    I_GRID,  # the sample grid (GRID_SIZE slots)
    _I_GRID_ORIGIN,
    _I_GRID_SAMPLES,
    I_GRID_NEXT_DUE,
    I_HAS_SCHED,  # 2
    _I_HAS_SCHED_B,
    I_EDGE_DUE,  # 2
    _I_EDGE_DUE_B,
    I_STATES_SENT,
    I_FAILSAFE,
    I_WATCHDOG_DUE,
    I_COMMANDED_NS,  # 2
    _I_COMMANDED_NS_B,
    I_COMMANDED,  # 2
    _I_COMMANDED_B,
    I_GATE,  # 2: the plant's gates
    _I_GATE_B,
    I_N_SAMPLES,
    I_N_SETPOINTS,
    I_N_OUTPUTS,
    I_N_GATE,  # 2
    _I_N_GATE_B,
    I_N_INSTANTS,
    I_N_READS,
    I_ZINIT,  # 3: position, pressure a, pressure b
    _I_ZINIT_PA,
    _I_ZINIT_PB,
    I_LAST_INSTANT,
    # configuration
    C_PLANT_PERIOD,
    C_REF_PERIOD,
    C_CTRL_PERIOD,
    C_REPEAT_NS,
    C_PERIOD_NS,
    C_TIMEOUT_NS,
    C_COMMAND_TIMEOUT_NS,
    C_TRIGGER,  # 0 sensor, 1 timer
    C_MODE,  # the index in modes.CONTROLLER_MODES: 0 position, 1 force, 2 open loop
    C_LAW,  # 0 laship, 1 ipa, 2 symmetric
    C_POSITION_KIND,  # 0 encoder, 1 analog
    C_FILTERED,  # 3: position, pressure a, pressure b
    _C_FILTERED_PA,
    _C_FILTERED_PB,
    INT_STATE_SIZE,
) = range(60)

# --- the controller's sample grid (int64; a block of st, and SampleGrid's state) ----------
GRID_HAS_ORIGIN, GRID_ORIGIN, GRID_SAMPLES, GRID_NEXT_DUE, GRID_SIZE = range(5)

# --- float state (fs) --------------------------------------------------------------------
(
    F_REF_LAST,
    F_X,
    F_PA,
    F_PB,
    F_SP,
    F_SP_PREV,
    F_SUPPLY,
    F_SCHED,  # 2
    _F_SCHED_B,
    F_LAST_U,
    F_LAST_DA,
    F_LAST_DB,
    # configuration
    G_PERIOD_S,
    G_SP_LOW,
    G_SP_HIGH,
    G_PITCH,
    G_STEP_S,
    G_AREA_A,
    G_AREA_B,
    G_AMBIENT,
    F_PID,  # the PID's state (pid.STATE_SIZE slots), then its coefficients
) = range(21)
G_PID = F_PID + pid_core.STATE_SIZE
FLOAT_STATE_SIZE = G_PID + pid_core.COEFFICIENTS_SIZE

#: Room a buffer must have left before an instant is run (the most one instant publishes).
MARGIN_SAMPLES = 2
MARGIN_SETPOINTS = 2
MARGIN_OUTPUTS = 4
MARGIN_GATES = 64

DONE, STOPPED, FULL = 0, 1, 2


# --- plant -------------------------------------------------------------------------------
@njit(cache=True, error_model='numpy')
def _integrate(t_ns: int, st: np.ndarray, fs: np.ndarray, s: np.ndarray, pr: np.ndarray) -> None:
    last = st[I_LAST_NS]
    if t_ns <= last:
        return
    advance(s, pr, st[I_GATE] != 0, st[I_GATE + 1] != 0, (t_ns - last) * 1e-9, fs[G_STEP_S])
    st[I_LAST_NS] = t_ns


@njit(cache=True, error_model='numpy')
def _advance_to(now: int, graph: tuple) -> None:
    st, fs, pwm, s, pr, changes, ptab, stab, gate_t, gate_v = graph
    while st[I_CHANGE] < changes.shape[0] and changes[st[I_CHANGE]] <= now:
        k = st[I_CHANGE]
        st[I_CHANGE] = k + 1
        _integrate(changes[k], st, fs, s, pr)
        pr[:] = ptab[k]
        fs[F_SUPPLY] = stab[k]
    _integrate(now, st, fs, s, pr)


@njit(cache=True, error_model='numpy')
def _analog(
    true_value: float,
    noise: np.ndarray,
    index: int,
    st: np.ndarray,
    which: int,
    b: np.ndarray,
    a: np.ndarray,
    z: np.ndarray,
    zi: np.ndarray,
) -> float:
    x = true_value + noise[index]
    if st[C_FILTERED + which] == 0:
        return x
    if st[I_ZINIT + which] == 0:
        for i in range(z.shape[0]):
            z[i] = zi[i] * x
        st[I_ZINIT + which] = 1
    return filter_step(b, a, z, x)


# --- valve driver ------------------------------------------------------------------------
@njit(cache=True, error_model='numpy')
def _publish_gate(v: int, state: bool, now: int, graph: tuple) -> None:
    st, fs, pwm, s, pr, changes, ptab, stab, gate_t, gate_v = graph
    n = st[I_N_GATE + v]
    gate_t[v, n] = now
    gate_v[v, n] = state
    st[I_N_GATE + v] = n + 1
    if (st[I_GATE + v] != 0) == state:
        return
    _advance_to(now, graph)
    st[I_GATE + v] = 1 if state else 0


@njit(cache=True, error_model='numpy')
def _publish_states(now: int, graph: tuple) -> None:
    st, fs, pwm, s, pr, changes, ptab, stab, gate_t, gate_v = graph
    for v in range(2):
        _publish_gate(v, pwm[v, W_GATE] != 0.0, now, graph)


@njit(cache=True, error_model='numpy')
def _driver_advance(v: int, t_s: float, now: int, graph: tuple) -> None:
    st, fs, pwm, s, pr, changes, ptab, stab, gate_t, gate_v = graph
    t_now = pwm[v, W_T_NOW]
    times = np.empty(MAX_EDGES_PER_CALLBACK + 1)
    states = np.empty(MAX_EDGES_PER_CALLBACK + 1, dtype=np.bool_)
    n = pwm_advance(pwm[v], t_s if t_s > t_now else t_now, times, states)
    if n > MAX_EDGES_PER_CALLBACK:  # the last one only, as the valve driver node
        _publish_gate(v, states[-1], now, graph)
    else:
        for i in range(n):
            _publish_gate(v, states[i], now, graph)


@njit(cache=True, error_model='numpy')
def _schedule(
    v: int, now_s: float, now: int, st: np.ndarray, fs: np.ndarray, pwm: np.ndarray
) -> None:
    edge_s = pwm_next_edge(pwm[v])
    if edge_s == INF:
        st[I_HAS_SCHED + v] = 0
        st[I_EDGE_DUE + v] = NONE_NS
        return
    if st[I_HAS_SCHED + v] != 0 and fs[F_SCHED + v] == edge_s and st[I_EDGE_DUE + v] != NONE_NS:
        return
    st[I_HAS_SCHED + v] = 1
    fs[F_SCHED + v] = edge_s
    st[I_EDGE_DUE + v] = now + max(1, int(math.ceil((edge_s - now_s) * 1e9)))


@njit(cache=True, error_model='numpy')
def _catch_up(now_s: float, now: int, graph: tuple) -> None:
    st, fs, pwm, s, pr, changes, ptab, stab, gate_t, gate_v = graph
    late_a = now_s - pwm_next_edge(pwm[0]) > pwm[0, W_PENDING]
    late_b = now_s - pwm_next_edge(pwm[1]) > pwm[1, W_PENDING]
    if not (late_a or late_b):
        return
    for v in range(2):
        if late_a if v == 0 else late_b:
            duty = pwm[v, W_DUTY]
            t_now = pwm[v, W_T_NOW]
            pwm_reset(pwm[v], now_s if now_s >= t_now else t_now)
            pwm_set_duty(pwm[v], duty)
            st[I_HAS_SCHED + v] = 0
            _schedule(v, now_s, now, st, fs, pwm)
    _publish_states(now, graph)


@njit(cache=True, error_model='numpy')
def _arm_watchdog(now: int, st: np.ndarray) -> None:
    deadline = min(st[I_COMMANDED_NS], st[I_COMMANDED_NS + 1]) + st[C_COMMAND_TIMEOUT_NS]
    st[I_WATCHDOG_DUE] = now + max(1, deadline - now)


@njit(cache=True, error_model='numpy')
def _on_duty(v: int, duty: float, now: int, graph: tuple) -> None:
    st, fs, pwm, s, pr, changes, ptab, stab, gate_t, gate_v = graph
    if not 0.0 <= duty <= 1.0:
        return
    now_s = now * 1e-9
    _catch_up(now_s, now, graph)
    _driver_advance(v, now_s, now, graph)
    if st[I_STATES_SENT] == 0:
        st[I_STATES_SENT] = 1
        _publish_states(now, graph)
    pwm_set_duty(pwm[v], duty)
    st[I_COMMANDED_NS + v] = now
    st[I_COMMANDED + v] = 1
    if st[I_FAILSAFE] != 0:
        st[I_FAILSAFE] = 0
        for other in range(2):
            if st[I_COMMANDED + other] == 0:
                st[I_COMMANDED_NS + other] = now
        _arm_watchdog(now, st)
    _schedule(v, now_s, now, st, fs, pwm)


@njit(cache=True, error_model='numpy')
def _edge_timer(v: int, now: int, graph: tuple) -> None:
    st, fs, pwm, s, pr, changes, ptab, stab, gate_t, gate_v = graph
    now_s = now * 1e-9
    _catch_up(now_s, now, graph)
    target = now_s
    if st[I_HAS_SCHED + v] != 0:
        scheduled = fs[F_SCHED + v]
        if not (now_s >= scheduled or scheduled - now_s > 1e-6):
            target = scheduled
    _driver_advance(v, target, now, graph)
    st[I_HAS_SCHED + v] = 0
    st[I_EDGE_DUE + v] = NONE_NS
    _schedule(v, now_s, now, st, fs, pwm)


@njit(cache=True, error_model='numpy')
def _watchdog(now: int, graph: tuple) -> None:
    st, fs, pwm, s, pr, changes, ptab, stab, gate_t, gate_v = graph
    if st[I_FAILSAFE] != 0:
        st[I_WATCHDOG_DUE] = NONE_NS
        return
    _catch_up(now * 1e-9, now, graph)
    v = 0 if st[I_COMMANDED_NS] <= st[I_COMMANDED_NS + 1] else 1
    if now - st[I_COMMANDED_NS + v] >= st[C_COMMAND_TIMEOUT_NS]:
        st[I_WATCHDOG_DUE] = NONE_NS
        now_s = now * 1e-9
        for w in range(2):
            t_now = pwm[w, W_T_NOW]
            pwm_reset(pwm[w], now_s if now_s >= t_now else t_now)
            st[I_EDGE_DUE + w] = NONE_NS
            st[I_HAS_SCHED + w] = 0
        _publish_states(now, graph)
        st[I_FAILSAFE] = 1
        st[I_COMMANDED] = 0
        st[I_COMMANDED + 1] = 0
    else:
        _arm_watchdog(now, st)


# --- controller --------------------------------------------------------------------------
@njit(cache=True, error_model='numpy')
def grid_place(grid: np.ndarray, t_ns: int, period_ns: int) -> None:
    """A sample at ``t_ns`` [ns]: the sample grid ``grid`` (layout ``GRID_*``) and its next due
    instant. The grid is placed half a period before the first reading and, during the first
    ``GRID_SETTLE_SAMPLES`` samples, moved earlier to a reading that comes earlier in its slot
    (that first one came late)."""
    if grid[GRID_HAS_ORIGIN] == 0:
        grid[GRID_HAS_ORIGIN] = 1
        grid[GRID_ORIGIN] = t_ns - period_ns // 2
    origin = grid[GRID_ORIGIN]
    if grid[GRID_SAMPLES] < GRID_SETTLE_SAMPLES:
        grid[GRID_SAMPLES] += 1
        phase = (t_ns - origin) % period_ns
        if phase < period_ns // 2:
            origin = origin - (period_ns // 2 - phase)
            grid[GRID_ORIGIN] = origin
    slot = (t_ns - origin) // period_ns
    grid[GRID_NEXT_DUE] = origin + (slot + 1) * period_ns


@njit(cache=True, error_model='numpy')
def _round(x: float) -> int:
    """Python's ``round`` of a float (half to even), as an int."""
    f = math.floor(x)
    diff = x - f
    n = int(f)
    if diff > 0.5:
        return n + 1
    if diff < 0.5:
        return n
    return n + (n % 2)


@njit(cache=True, error_model='numpy')
def _restart_controller(st: np.ndarray, fs: np.ndarray) -> None:
    pid_core.pid_reset(fs[G_PID:], fs[F_PID:G_PID])
    u = 0.0
    da, db = duty_cycles(st[C_LAW], 0.0)
    fs[F_LAST_U] = u
    fs[F_LAST_DA] = da
    fs[F_LAST_DB] = db
    st[I_GRID : I_GRID + GRID_SIZE] = 0  # the sample grid restarts
    st[I_HAS_LAST_SAMPLE] = 0


@njit(cache=True, error_model='numpy')
def _sample(
    t_ns: int,
    now: int,
    graph: tuple,
    out_t: np.ndarray,
    out_f: np.ndarray,
) -> None:
    st, fs, pwm, s, pr, changes, ptab, stab, gate_t, gate_v = graph
    has_last = st[I_HAS_LAST_SAMPLE] != 0
    last = st[I_LAST_SAMPLE_NS]
    if has_last and t_ns - last > st[C_TIMEOUT_NS]:
        _restart_controller(st, fs)
        has_last = False
    grid_place(st[I_GRID : I_GRID + GRID_SIZE], t_ns, st[C_PERIOD_NS])
    dt = fs[G_PERIOD_S]
    if has_last:
        slots = _round((t_ns - last) / st[C_PERIOD_NS])
        if slots > 1:
            dt = slots * fs[G_PERIOD_S]
    st[I_HAS_LAST_SAMPLE] = 1
    st[I_LAST_SAMPLE_NS] = t_ns
    if st[I_SP_NS] < t_ns:
        if st[I_HAS_SP] == 0:
            return
        setpoint = fs[F_SP]
    else:
        if st[I_HAS_SP_PREV] == 0:
            return
        setpoint = fs[F_SP_PREV]
    mode = st[C_MODE]
    if mode == 2:
        u = -1.0 if setpoint < -1.0 else (1.0 if setpoint > 1.0 else setpoint)
        duty_a, duty_b = duty_cycles(st[C_LAW], u)
    else:
        if mode == 0:
            measured = fs[F_X]
        else:
            ambient = fs[G_AMBIENT]
            measured = (fs[F_PA] - ambient) * fs[G_AREA_A] - (fs[F_PB] - ambient) * fs[G_AREA_B]
        u = pid_core.pid_update(fs[G_PID:], fs[F_PID:G_PID], setpoint, measured, dt)
        duty_a, duty_b = duty_cycles(st[C_LAW], u)
        fs[F_LAST_U] = u
        fs[F_LAST_DA] = duty_a
        fs[F_LAST_DB] = duty_b
    n = st[I_N_OUTPUTS]
    out_t[n] = now
    out_f[n, 0] = u
    out_f[n, 1] = duty_a
    out_f[n, 2] = duty_b
    st[I_N_OUTPUTS] = n + 1
    _on_duty(0, duty_a, now, graph)
    _on_duty(1, duty_b, now, graph)


@njit(cache=True, error_model='numpy')
def run_timeline(
    end_ns: int,
    stop_ns: int,
    st: np.ndarray,
    fs: np.ndarray,
    pwm: np.ndarray,
    s: np.ndarray,
    pr: np.ndarray,
    changes: np.ndarray,
    ptab: np.ndarray,
    stab: np.ndarray,
    ref_values: np.ndarray,
    noise_x: np.ndarray,
    noise_a: np.ndarray,
    noise_b: np.ndarray,
    bx: np.ndarray,
    ax: np.ndarray,
    zx: np.ndarray,
    zix: np.ndarray,
    ba: np.ndarray,
    aa: np.ndarray,
    za: np.ndarray,
    zia: np.ndarray,
    bb: np.ndarray,
    ab: np.ndarray,
    zb: np.ndarray,
    zib: np.ndarray,
    sf_faulted: np.ndarray,
    sf_kinds: np.ndarray,
    sf_channels: np.ndarray,
    sf_starts: np.ndarray,
    sf_ends: np.ndarray,
    sf_values: np.ndarray,
    sf_pitch: float,
    sf_draws: np.ndarray,
    sf_last: np.ndarray,
    sf_has_last: np.ndarray,
    sample_t: np.ndarray,
    sample_f: np.ndarray,
    sample_valid: np.ndarray,
    setpoint_t: np.ndarray,
    setpoint_v: np.ndarray,
    out_t: np.ndarray,
    out_f: np.ndarray,
    gate_t: np.ndarray,
    gate_v: np.ndarray,
    instants: np.ndarray,
) -> int:
    """Run the instants up to ``end_ns``; returns DONE, or STOPPED before the first instant
    after ``stop_ns``, or FULL before an instant that might not fit in a buffer."""
    # the node graph's state and what it publishes to, as the callbacks take it
    graph = (st, fs, pwm, s, pr, changes, ptab, stab, gate_t, gate_v)
    while True:
        due = st[I_NEXT_PLANT]
        if st[I_NEXT_REF] < due:
            due = st[I_NEXT_REF]
        if st[I_NEXT_CTRL] != NONE_NS and st[I_NEXT_CTRL] < due:
            due = st[I_NEXT_CTRL]
        for v in range(2):
            if st[I_EDGE_DUE + v] != NONE_NS and st[I_EDGE_DUE + v] < due:
                due = st[I_EDGE_DUE + v]
        if st[I_WATCHDOG_DUE] != NONE_NS and st[I_WATCHDOG_DUE] < due:
            due = st[I_WATCHDOG_DUE]
        if due > end_ns:
            return DONE
        if due > stop_ns:
            return STOPPED
        if (
            st[I_N_SAMPLES] + MARGIN_SAMPLES > sample_t.shape[0]
            or st[I_N_SETPOINTS] + MARGIN_SETPOINTS > setpoint_t.shape[0]
            or st[I_N_OUTPUTS] + MARGIN_OUTPUTS > out_t.shape[0]
            or st[I_N_GATE] + MARGIN_GATES > gate_t.shape[1]
            or st[I_N_GATE + 1] + MARGIN_GATES > gate_t.shape[1]
            or st[I_N_INSTANTS] + 1 > instants.shape[0]
        ):
            return FULL
        now = due
        instants[st[I_N_INSTANTS]] = now
        st[I_N_INSTANTS] += 1
        st[I_LAST_INSTANT] = now
        # reference
        if st[I_NEXT_REF] == now:
            st[I_NEXT_REF] += st[C_REF_PERIOD]
            value = ref_values[st[I_REF_COUNT]]
            st[I_REF_COUNT] += 1
            if (
                st[I_HAS_REF_LAST] == 0
                or value != fs[F_REF_LAST]
                or now - st[I_REF_LAST_NS] >= st[C_REPEAT_NS]
            ):
                n = st[I_N_SETPOINTS]
                setpoint_t[n] = now
                setpoint_v[n] = value
                st[I_N_SETPOINTS] = n + 1
                st[I_HAS_REF_LAST] = 1
                fs[F_REF_LAST] = value
                st[I_REF_LAST_NS] = now
                if fs[G_SP_LOW] <= value <= fs[G_SP_HIGH] and math.isfinite(value):
                    st[I_HAS_SP_PREV] = st[I_HAS_SP]
                    fs[F_SP_PREV] = fs[F_SP]
                    st[I_HAS_SP] = 1
                    fs[F_SP] = value
                    st[I_SP_NS] = now
        # plant
        if st[I_NEXT_PLANT] == now:
            st[I_NEXT_PLANT] += st[C_PLANT_PERIOD]
            if st[I_FAILED] == 0:
                _advance_to(now, graph)
                x = s[S_POSITION]
                pa = s[S_PRESSURE_A]
                pb = s[S_PRESSURE_B]
                if not (math.isfinite(x) and math.isfinite(pa) and math.isfinite(pb)):
                    st[I_FAILED] = 1
                else:
                    r = st[I_N_READS]
                    st[I_N_READS] = r + 1
                    if st[C_POSITION_KIND] == 0:
                        rx = encoder_reading(x, fs[G_PITCH])
                    else:
                        rx = _analog(x, noise_x, r, st, 0, bx, ax, zx, zix)
                    ra = _analog(pa, noise_a, r, st, 1, ba, aa, za, zia)
                    rb = _analog(pb, noise_b, r, st, 2, bb, ab, zb, zib)
                    vx = va = vb = True
                    if sf_faulted.shape[0] > 0:
                        t_s = now / 1e9  # the faults' time
                        for c in sf_faulted:
                            value = rx if c == 0 else (ra if c == 1 else rb)
                            value, ok = sensor_fault_reading(
                                t_s, c, value, sf_draws[r], sf_kinds, sf_channels, sf_starts,
                                sf_ends, sf_values, sf_pitch, sf_last, sf_has_last,
                            )  # fmt: skip
                            if c == 0:
                                rx, vx = value, ok
                            elif c == 1:
                                ra, va = value, ok
                            else:
                                rb, vb = value, ok
                    n = st[I_N_SAMPLES]
                    sample_t[n] = now
                    sample_f[n, 0] = rx
                    sample_f[n, 1] = ra
                    sample_f[n, 2] = rb
                    sample_valid[n, 0] = vx
                    sample_valid[n, 1] = va
                    sample_valid[n, 2] = vb
                    sample_f[n, 3] = fs[F_SUPPLY]
                    sample_f[n, 4] = x
                    sample_f[n, 5] = s[S_VELOCITY]
                    sample_f[n, 6] = s[S_FORCE]
                    st[I_N_SAMPLES] = n + 1
                    sensor = st[C_TRIGGER] == 0
                    if st[C_MODE] == 1:
                        for which in range(2):
                            p = ra if which == 0 else rb
                            slot = I_PB_NS if which else I_PA_NS
                            if not (va if which == 0 else vb):
                                continue
                            if not math.isfinite(p) or now < st[slot]:
                                continue
                            if which:
                                fs[F_PB] = p
                            else:
                                fs[F_PA] = p
                            st[slot] = now
                            if sensor:
                                t = min(st[I_PA_NS], st[I_PB_NS])
                                if t >= st[I_GRID_NEXT_DUE]:
                                    _sample(
                                        t, now, graph, out_t, out_f,
                                    )  # fmt: skip
                    elif vx and math.isfinite(rx) and now >= st[I_X_NS]:
                        fs[F_X] = rx
                        st[I_X_NS] = now
                        if sensor and now >= st[I_GRID_NEXT_DUE]:
                            _sample(
                                now, now, graph, out_t, out_f,
                            )  # fmt: skip
        # controller timer
        if st[I_NEXT_CTRL] == now:
            st[I_NEXT_CTRL] += st[C_CTRL_PERIOD]
            _sample(
                now, now, graph, out_t, out_f,
            )  # fmt: skip
        # valve driver
        for v in range(2):
            if st[I_EDGE_DUE + v] == now:
                _edge_timer(v, now, graph)
        if st[I_WATCHDOG_DUE] == now:
            _watchdog(now, graph)
