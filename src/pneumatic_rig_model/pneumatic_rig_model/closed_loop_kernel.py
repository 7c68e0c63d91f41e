"""The closed loop's event timeline compiled with numba (the engine of :mod:`.closed_loop`).

The same callbacks as :class:`pneumatic_rig_model.closed_loop._Run` (reference, plant,
controller, valve driver; the same order per instant; the same float operations in the same
order, no fastmath), with the state of the four nodes in arrays so that a run can stop at an
instant and resume. What the kernel cannot call is prepared by the caller:

* the reference values at every reference tick (``Profile.value``, the plain-float method);
* the sensors' noise, drawn from their generators in the order the reads take it;
* the plant parameters after each fault change (``pack_parameters``) and the supply pressure.

The Python objects (PID, PWMs, sensor filters) are copied in before and back after a run.
Sensor faults and controllers or laws other than :class:`RigController` / :class:`Pid` and
the named duty-cycle laws stay on the Python engine.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .plant import S_FORCE, S_POSITION, S_PRESSURE_A, S_PRESSURE_B, S_VELOCITY, advance

INF = math.inf
NONE_NS = -1  # an unset optional instant / period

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
    I_GRID_HAS_ORIGIN,
    I_GRID_ORIGIN,
    I_GRID_SAMPLES,
    I_GRID_NEXT_DUE,
    I_PWM_K,  # 2 slots (a, b)
    _I_PWM_K_B,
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
    I_PID_HAS_PREV,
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
    C_MODE,  # 0 position, 1 force, 2 open loop
    C_LAW,  # 0 laship, 1 ipa, 2 symmetric
    C_POSITION_KIND,  # 0 encoder, 1 analog
    C_FILTERED,  # 3: position, pressure a, pressure b
    _C_FILTERED_PA,
    _C_FILTERED_PB,
    C_PID_MODE,  # 0 none, 1 conditional, 2 back calculation
    C_PID_ON_ERROR,
    INT_STATE_SIZE,
) = range(65)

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
    F_PID_INTEGRAL,
    F_PID_DERIVATIVE,
    F_PID_X_PREV,
    F_PID_COMMAND,
    F_PID_ERROR,
    F_PID_DT,
    F_LAST_U,
    F_LAST_DA,
    F_LAST_DB,
    # configuration
    G_PERIOD_S,
    G_SP_LOW,
    G_SP_HIGH,
    G_PITCH,
    G_STEP_S,
    G_P,
    G_I,
    G_D,
    G_U_MIN,
    G_U_MAX,
    G_I_MIN,
    G_I_MAX,
    G_TT,
    G_TF,
    G_AREA_A,
    G_AREA_B,
    G_AMBIENT,
    G_I0,
    FLOAT_STATE_SIZE,
) = range(37)

# --- one PWM generator (a row of pwm) ----------------------------------------------------
(
    W_PERIOD,
    W_PENDING,
    W_MIN_PULSE,
    W_PHASE,
    W_ANCHOR,
    W_NEXT_START,
    W_T_OFF,
    W_T_NOW,
    W_GATE,
    W_DUTY,
    W_LATCHED,
    PWM_SIZE,
) = range(12)

#: Room a buffer must have left before an instant is run (the most one instant publishes).
MARGIN_SAMPLES = 2
MARGIN_SETPOINTS = 2
MARGIN_OUTPUTS = 4
MARGIN_GATES = 64

DONE, STOPPED, FULL = 0, 1, 2


# --- PWM (pwm.py, the same arithmetic) ---------------------------------------------------
@njit(cache=True, error_model='numpy')
def _latch(
    duty: float,
    period: float,
    min_pulse: float,
    anchor: float,
    k: int,
    start: float,
    next_start: float,
) -> tuple[bool, float]:
    on_time = duty * period
    if duty <= 0.0 or on_time < min_pulse:
        return False, INF
    if duty >= 1.0 or period - on_time < min_pulse:
        return True, INF
    t_off = anchor + (k + duty) * period
    if t_off <= start:
        return False, INF
    if t_off >= next_start:
        return True, INF
    return True, t_off


@njit(cache=True, error_model='numpy')
def _constant(duty: float, period: float, min_pulse: float) -> bool:
    on_time = duty * period
    return duty <= 0.0 or duty >= 1.0 or on_time < min_pulse or period - on_time < min_pulse


@njit(cache=True, error_model='numpy')
def _last_period_at_or_before(anchor: float, period: float, k: int, t_s: float) -> int:
    j = max(k, int(math.floor((t_s - anchor) / period)))
    while j > k and anchor + j * period > t_s:
        j -= 1
    while anchor + (j + 1) * period <= t_s:
        j += 1
    return j


@njit(cache=True, error_model='numpy')
def pwm_reset(pwm: np.ndarray, st: np.ndarray, v: int, t_s: float) -> None:
    w = pwm[v]
    period = w[W_PENDING]
    w[W_PERIOD] = period
    anchor = w[W_PHASE]
    k0 = int(math.ceil((t_s - anchor) / period))
    while anchor + (k0 - 1) * period >= t_s:
        k0 -= 1
    while anchor + k0 * period < t_s:
        k0 += 1
    w[W_ANCHOR] = anchor
    st[I_PWM_K + v] = k0 - 1
    w[W_NEXT_START] = anchor + k0 * period
    w[W_T_OFF] = INF
    w[W_T_NOW] = t_s
    w[W_GATE] = 0.0
    w[W_DUTY] = 0.0
    w[W_LATCHED] = 0.0


@njit(cache=True, error_model='numpy')
def _pwm_set_duty(pwm: np.ndarray, v: int, duty: float) -> None:
    pwm[v, W_DUTY] = 1.0 if duty > 1.0 else (0.0 if duty < 0.0 else duty)


@njit(cache=True, error_model='numpy')
def _pwm_next_edge(pwm: np.ndarray, st: np.ndarray, v: int) -> float:
    w = pwm[v]
    if w[W_T_OFF] < INF:
        return w[W_T_OFF]
    start = w[W_NEXT_START]
    period = w[W_PENDING]
    if period != w[W_PERIOD]:
        anchor = start
        k = 0
    else:
        anchor = w[W_ANCHOR]
        k = st[I_PWM_K + v] + 1
    on, t_off = _latch(
        w[W_DUTY], period, w[W_MIN_PULSE], anchor, k, start, anchor + (k + 1) * period
    )
    if on != (w[W_GATE] != 0.0):
        return start
    return t_off


@njit(cache=True, error_model='numpy')
def _pwm_advance(pwm: np.ndarray, st: np.ndarray, v: int, t_end: float, edges: np.ndarray) -> int:
    """Pwm.advance; the edges' states into ``edges`` (all if at most 3, else the last)."""
    w = pwm[v]
    t_off = w[W_T_OFF]
    next_start = w[W_NEXT_START]
    if t_end < next_start and t_end < t_off:
        w[W_T_NOW] = t_end
        return 0
    n = 0
    gate = w[W_GATE] != 0.0
    min_pulse = w[W_MIN_PULSE]
    while True:
        if t_off <= t_end and t_off < next_start:
            gate = False
            if n < 3:
                edges[n] = False
            edges[3] = False
            n += 1
            t_off = INF
            continue
        if next_start > t_end:
            break
        start = next_start
        period = w[W_PENDING]
        if period != w[W_PERIOD]:
            w[W_PERIOD] = period
            w[W_ANCHOR] = start
            k = 0
        else:
            k = st[I_PWM_K + v] + 1
        st[I_PWM_K + v] = k
        anchor = w[W_ANCHOR]
        next_start = anchor + (k + 1) * period
        duty = w[W_DUTY]
        w[W_LATCHED] = duty
        on, t_off = _latch(duty, period, min_pulse, anchor, k, start, next_start)
        if on != gate:
            gate = on
            if n < 3:
                edges[n] = on
            edges[3] = on
            n += 1
        if next_start <= t_end and _constant(duty, period, min_pulse):
            k = _last_period_at_or_before(anchor, period, k, t_end)
            st[I_PWM_K + v] = k
            next_start = anchor + (k + 1) * period
    w[W_GATE] = 1.0 if gate else 0.0
    w[W_T_OFF] = t_off
    w[W_NEXT_START] = next_start
    w[W_T_NOW] = t_end
    return n


# --- plant -------------------------------------------------------------------------------
@njit(cache=True, error_model='numpy')
def _integrate(t_ns: int, st: np.ndarray, fs: np.ndarray, s: np.ndarray, pr: np.ndarray) -> None:
    last = st[I_LAST_NS]
    if t_ns <= last:
        return
    advance(s, pr, st[I_GATE] != 0, st[I_GATE + 1] != 0, (t_ns - last) * 1e-9, fs[G_STEP_S])
    st[I_LAST_NS] = t_ns


@njit(cache=True, error_model='numpy')
def _advance_to(
    now: int,
    st: np.ndarray,
    fs: np.ndarray,
    s: np.ndarray,
    pr: np.ndarray,
    changes: np.ndarray,
    ptab: np.ndarray,
    stab: np.ndarray,
) -> None:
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
    order = b.shape[0] - 1
    yn = b[0] * x + z[0]
    for i in range(order - 1):
        z[i] = b[i + 1] * x + z[i + 1] - a[i + 1] * yn
    z[order - 1] = b[order] * x - a[order] * yn
    return yn


# --- valve driver ------------------------------------------------------------------------
@njit(cache=True, error_model='numpy')
def _publish_gate(
    v: int,
    state: bool,
    now: int,
    st: np.ndarray,
    fs: np.ndarray,
    s: np.ndarray,
    pr: np.ndarray,
    changes: np.ndarray,
    ptab: np.ndarray,
    stab: np.ndarray,
    gate_t: np.ndarray,
    gate_v: np.ndarray,
) -> None:
    n = st[I_N_GATE + v]
    gate_t[v, n] = now
    gate_v[v, n] = state
    st[I_N_GATE + v] = n + 1
    if (st[I_GATE + v] != 0) == state:
        return
    _advance_to(now, st, fs, s, pr, changes, ptab, stab)
    st[I_GATE + v] = 1 if state else 0


@njit(cache=True, error_model='numpy')
def _publish_states(
    now: int,
    st: np.ndarray,
    fs: np.ndarray,
    pwm: np.ndarray,
    s: np.ndarray,
    pr: np.ndarray,
    changes: np.ndarray,
    ptab: np.ndarray,
    stab: np.ndarray,
    gate_t: np.ndarray,
    gate_v: np.ndarray,
) -> None:
    for v in range(2):
        _publish_gate(
            v, pwm[v, W_GATE] != 0.0, now, st, fs, s, pr, changes, ptab, stab, gate_t, gate_v
        )


@njit(cache=True, error_model='numpy')
def _driver_advance(
    v: int,
    t_s: float,
    now: int,
    st: np.ndarray,
    fs: np.ndarray,
    pwm: np.ndarray,
    s: np.ndarray,
    pr: np.ndarray,
    changes: np.ndarray,
    ptab: np.ndarray,
    stab: np.ndarray,
    gate_t: np.ndarray,
    gate_v: np.ndarray,
    edges: np.ndarray,
) -> None:
    t_now = pwm[v, W_T_NOW]
    n = _pwm_advance(pwm, st, v, t_s if t_s > t_now else t_now, edges)
    if n > 3:
        _publish_gate(v, edges[3], now, st, fs, s, pr, changes, ptab, stab, gate_t, gate_v)
    else:
        for i in range(n):
            _publish_gate(v, edges[i], now, st, fs, s, pr, changes, ptab, stab, gate_t, gate_v)


@njit(cache=True, error_model='numpy')
def _schedule(
    v: int, now_s: float, now: int, st: np.ndarray, fs: np.ndarray, pwm: np.ndarray
) -> None:
    edge_s = _pwm_next_edge(pwm, st, v)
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
def _catch_up(
    now_s: float,
    now: int,
    st: np.ndarray,
    fs: np.ndarray,
    pwm: np.ndarray,
    s: np.ndarray,
    pr: np.ndarray,
    changes: np.ndarray,
    ptab: np.ndarray,
    stab: np.ndarray,
    gate_t: np.ndarray,
    gate_v: np.ndarray,
) -> None:
    late_a = now_s - _pwm_next_edge(pwm, st, 0) > pwm[0, W_PENDING]
    late_b = now_s - _pwm_next_edge(pwm, st, 1) > pwm[1, W_PENDING]
    if not (late_a or late_b):
        return
    for v in range(2):
        if late_a if v == 0 else late_b:
            duty = pwm[v, W_DUTY]
            t_now = pwm[v, W_T_NOW]
            pwm_reset(pwm, st, v, now_s if now_s >= t_now else t_now)
            _pwm_set_duty(pwm, v, duty)
            st[I_HAS_SCHED + v] = 0
            _schedule(v, now_s, now, st, fs, pwm)
    _publish_states(now, st, fs, pwm, s, pr, changes, ptab, stab, gate_t, gate_v)


@njit(cache=True, error_model='numpy')
def _arm_watchdog(now: int, st: np.ndarray) -> None:
    deadline = min(st[I_COMMANDED_NS], st[I_COMMANDED_NS + 1]) + st[C_COMMAND_TIMEOUT_NS]
    st[I_WATCHDOG_DUE] = now + max(1, deadline - now)


@njit(cache=True, error_model='numpy')
def _on_duty(
    v: int,
    duty: float,
    now: int,
    st: np.ndarray,
    fs: np.ndarray,
    pwm: np.ndarray,
    s: np.ndarray,
    pr: np.ndarray,
    changes: np.ndarray,
    ptab: np.ndarray,
    stab: np.ndarray,
    gate_t: np.ndarray,
    gate_v: np.ndarray,
    edges: np.ndarray,
) -> None:
    if not 0.0 <= duty <= 1.0:
        return
    now_s = now * 1e-9
    _catch_up(now_s, now, st, fs, pwm, s, pr, changes, ptab, stab, gate_t, gate_v)
    _driver_advance(v, now_s, now, st, fs, pwm, s, pr, changes, ptab, stab, gate_t, gate_v, edges)
    if st[I_STATES_SENT] == 0:
        st[I_STATES_SENT] = 1
        _publish_states(now, st, fs, pwm, s, pr, changes, ptab, stab, gate_t, gate_v)
    _pwm_set_duty(pwm, v, duty)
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
def _edge_timer(
    v: int,
    now: int,
    st: np.ndarray,
    fs: np.ndarray,
    pwm: np.ndarray,
    s: np.ndarray,
    pr: np.ndarray,
    changes: np.ndarray,
    ptab: np.ndarray,
    stab: np.ndarray,
    gate_t: np.ndarray,
    gate_v: np.ndarray,
    edges: np.ndarray,
) -> None:
    now_s = now * 1e-9
    _catch_up(now_s, now, st, fs, pwm, s, pr, changes, ptab, stab, gate_t, gate_v)
    target = now_s
    if st[I_HAS_SCHED + v] != 0:
        scheduled = fs[F_SCHED + v]
        if not (now_s >= scheduled or scheduled - now_s > 1e-6):
            target = scheduled
    _driver_advance(v, target, now, st, fs, pwm, s, pr, changes, ptab, stab, gate_t, gate_v, edges)
    st[I_HAS_SCHED + v] = 0
    st[I_EDGE_DUE + v] = NONE_NS
    _schedule(v, now_s, now, st, fs, pwm)


@njit(cache=True, error_model='numpy')
def _watchdog(
    now: int,
    st: np.ndarray,
    fs: np.ndarray,
    pwm: np.ndarray,
    s: np.ndarray,
    pr: np.ndarray,
    changes: np.ndarray,
    ptab: np.ndarray,
    stab: np.ndarray,
    gate_t: np.ndarray,
    gate_v: np.ndarray,
) -> None:
    if st[I_FAILSAFE] != 0:
        st[I_WATCHDOG_DUE] = NONE_NS
        return
    _catch_up(now * 1e-9, now, st, fs, pwm, s, pr, changes, ptab, stab, gate_t, gate_v)
    v = 0 if st[I_COMMANDED_NS] <= st[I_COMMANDED_NS + 1] else 1
    if now - st[I_COMMANDED_NS + v] >= st[C_COMMAND_TIMEOUT_NS]:
        st[I_WATCHDOG_DUE] = NONE_NS
        now_s = now * 1e-9
        for w in range(2):
            t_now = pwm[w, W_T_NOW]
            pwm_reset(pwm, st, w, now_s if now_s >= t_now else t_now)
            st[I_EDGE_DUE + w] = NONE_NS
            st[I_HAS_SCHED + w] = 0
        _publish_states(now, st, fs, pwm, s, pr, changes, ptab, stab, gate_t, gate_v)
        st[I_FAILSAFE] = 1
        st[I_COMMANDED] = 0
        st[I_COMMANDED + 1] = 0
    else:
        _arm_watchdog(now, st)


# --- controller --------------------------------------------------------------------------
@njit(cache=True, error_model='numpy')
def _law(code: int, u: float) -> tuple[float, float]:
    """duty_cycle.py's laws, ``u`` clipped as ``_clipped`` does."""
    u = 1.0 if u > 1.0 else (-1.0 if u < -1.0 else u)
    if code == 0:
        if u > 0.0:
            return 1.0, 1.0 - u
        return 1.0 + u, 1.0
    if code == 1:
        if u > 0.0:
            return u, 0.0
        return 0.0, 0.0 - u
    return 0.5 * (1.0 + u), 0.5 * (1.0 - u)


@njit(cache=True, error_model='numpy')
def _pid_reset(st: np.ndarray, fs: np.ndarray) -> None:
    fs[F_PID_INTEGRAL] = fs[G_I0]
    fs[F_PID_DERIVATIVE] = 0.0
    fs[F_PID_X_PREV] = 0.0
    st[I_PID_HAS_PREV] = 0
    fs[F_PID_COMMAND] = 0.0
    fs[F_PID_ERROR] = 0.0
    fs[F_PID_DT] = 0.0


@njit(cache=True, error_model='numpy')
def _pid_update(
    setpoint: float, measurement: float, dt_s: float, st: np.ndarray, fs: np.ndarray
) -> float:
    """Pid.update (``dt_s`` > 0 and finite here)."""
    error = setpoint - measurement
    if not math.isfinite(error):
        return fs[F_PID_COMMAND]
    x = error if st[C_PID_ON_ERROR] != 0 else -measurement
    if st[I_PID_HAS_PREV] != 0:
        raw = (x - fs[F_PID_X_PREV]) / dt_s
        tf = fs[G_TF]
        if tf > 0.0:
            a = math.exp(-dt_s / tf)
            derivative = a * fs[F_PID_DERIVATIVE] + (1.0 - a) * raw
        else:
            derivative = raw
    else:
        derivative = 0.0
    integral = fs[F_PID_INTEGRAL]
    unsat = fs[G_P] * error + integral + fs[G_D] * derivative
    if not math.isfinite(unsat):
        return fs[F_PID_COMMAND]
    st[I_PID_HAS_PREV] = 1
    fs[F_PID_X_PREV] = x
    fs[F_PID_DERIVATIVE] = derivative
    u_max = fs[G_U_MAX]
    u_min = fs[G_U_MIN]
    if unsat > u_max:
        u = u_max
    elif unsat < u_min:
        u = u_min
    else:
        u = unsat
    mode = st[C_PID_MODE]
    if mode == 0:
        integral += fs[G_I] * error * dt_s
    elif mode == 1:
        if not ((unsat > u_max and error > 0.0) or (unsat < u_min and error < 0.0)):
            integral += fs[G_I] * error * dt_s
    else:
        tt = fs[G_TT]
        k = dt_s / tt if tt > dt_s else 1.0
        integral += fs[G_I] * error * dt_s + k * (u - unsat)
    if integral > fs[G_I_MAX]:
        integral = fs[G_I_MAX]
    elif integral < fs[G_I_MIN]:
        integral = fs[G_I_MIN]
    elif not math.isfinite(integral):
        integral = 0.0
    fs[F_PID_INTEGRAL] = integral
    fs[F_PID_ERROR] = error
    fs[F_PID_DT] = dt_s
    fs[F_PID_COMMAND] = u
    return u


@njit(cache=True, error_model='numpy')
def _grid_place(t_ns: int, st: np.ndarray) -> None:
    period = st[C_PERIOD_NS]
    if st[I_GRID_HAS_ORIGIN] == 0:
        st[I_GRID_HAS_ORIGIN] = 1
        st[I_GRID_ORIGIN] = t_ns - period // 2
    origin = st[I_GRID_ORIGIN]
    if st[I_GRID_SAMPLES] < 20:  # GRID_SETTLE_SAMPLES
        st[I_GRID_SAMPLES] += 1
        phase = (t_ns - origin) % period
        if phase < period // 2:
            origin = origin - (period // 2 - phase)
            st[I_GRID_ORIGIN] = origin
    slot = (t_ns - origin) // period
    st[I_GRID_NEXT_DUE] = origin + (slot + 1) * period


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
    _pid_reset(st, fs)
    u = 0.0
    da, db = _law(st[C_LAW], 0.0)
    fs[F_LAST_U] = u
    fs[F_LAST_DA] = da
    fs[F_LAST_DB] = db
    st[I_GRID_HAS_ORIGIN] = 0
    st[I_GRID_ORIGIN] = 0
    st[I_GRID_SAMPLES] = 0
    st[I_GRID_NEXT_DUE] = 0
    st[I_HAS_LAST_SAMPLE] = 0


@njit(cache=True, error_model='numpy')
def _sample(
    t_ns: int,
    now: int,
    st: np.ndarray,
    fs: np.ndarray,
    pwm: np.ndarray,
    s: np.ndarray,
    pr: np.ndarray,
    changes: np.ndarray,
    ptab: np.ndarray,
    stab: np.ndarray,
    gate_t: np.ndarray,
    gate_v: np.ndarray,
    edges: np.ndarray,
    out_t: np.ndarray,
    out_f: np.ndarray,
) -> None:
    has_last = st[I_HAS_LAST_SAMPLE] != 0
    last = st[I_LAST_SAMPLE_NS]
    if has_last and t_ns - last > st[C_TIMEOUT_NS]:
        _restart_controller(st, fs)
        has_last = False
    _grid_place(t_ns, st)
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
        duty_a, duty_b = _law(st[C_LAW], u)
    else:
        if mode == 0:
            measured = fs[F_X]
        else:
            ambient = fs[G_AMBIENT]
            measured = (fs[F_PA] - ambient) * fs[G_AREA_A] - (fs[F_PB] - ambient) * fs[G_AREA_B]
        u = _pid_update(setpoint, measured, dt, st, fs)
        duty_a, duty_b = _law(st[C_LAW], u)
        fs[F_LAST_U] = u
        fs[F_LAST_DA] = duty_a
        fs[F_LAST_DB] = duty_b
    n = st[I_N_OUTPUTS]
    out_t[n] = now
    out_f[n, 0] = u
    out_f[n, 1] = duty_a
    out_f[n, 2] = duty_b
    st[I_N_OUTPUTS] = n + 1
    _on_duty(0, duty_a, now, st, fs, pwm, s, pr, changes, ptab, stab, gate_t, gate_v, edges)
    _on_duty(1, duty_b, now, st, fs, pwm, s, pr, changes, ptab, stab, gate_t, gate_v, edges)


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
    sample_t: np.ndarray,
    sample_f: np.ndarray,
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
    edges = np.zeros(4, dtype=np.bool_)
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
                _advance_to(now, st, fs, s, pr, changes, ptab, stab)
                x = s[S_POSITION]
                pa = s[S_PRESSURE_A]
                pb = s[S_PRESSURE_B]
                if not (math.isfinite(x) and math.isfinite(pa) and math.isfinite(pb)):
                    st[I_FAILED] = 1
                else:
                    r = st[I_N_READS]
                    st[I_N_READS] = r + 1
                    if st[C_POSITION_KIND] == 0:
                        pitch = fs[G_PITCH]
                        rx = pitch * math.floor(x / pitch + 1e-9)
                    else:
                        rx = _analog(x, noise_x, r, st, 0, bx, ax, zx, zix)
                    ra = _analog(pa, noise_a, r, st, 1, ba, aa, za, zia)
                    rb = _analog(pb, noise_b, r, st, 2, bb, ab, zb, zib)
                    n = st[I_N_SAMPLES]
                    sample_t[n] = now
                    sample_f[n, 0] = rx
                    sample_f[n, 1] = ra
                    sample_f[n, 2] = rb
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
                                        t, now, st, fs, pwm, s, pr, changes, ptab, stab,
                                        gate_t, gate_v, edges, out_t, out_f,
                                    )  # fmt: skip
                    elif math.isfinite(rx) and now >= st[I_X_NS]:
                        fs[F_X] = rx
                        st[I_X_NS] = now
                        if sensor and now >= st[I_GRID_NEXT_DUE]:
                            _sample(
                                now, now, st, fs, pwm, s, pr, changes, ptab, stab,
                                gate_t, gate_v, edges, out_t, out_f,
                            )  # fmt: skip
        # controller timer
        if st[I_NEXT_CTRL] == now:
            st[I_NEXT_CTRL] += st[C_CTRL_PERIOD]
            _sample(
                now, now, st, fs, pwm, s, pr, changes, ptab, stab,
                gate_t, gate_v, edges, out_t, out_f,
            )  # fmt: skip
        # valve driver
        for v in range(2):
            if st[I_EDGE_DUE + v] == now:
                _edge_timer(v, now, st, fs, pwm, s, pr, changes, ptab, stab, gate_t, gate_v, edges)
        if st[I_WATCHDOG_DUE] == now:
            _watchdog(now, st, fs, pwm, s, pr, changes, ptab, stab, gate_t, gate_v)
