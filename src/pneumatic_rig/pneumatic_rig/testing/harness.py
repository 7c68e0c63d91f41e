"""pytest plugin: test a controller against the emulated rig, without launch files.

Installed with the package (entry point ``pytest11``: ``pneumatic_rig``), so any pytest
session in this environment has the fixtures:

* ``rig_run``: a factory. ``rig_run(scenario, *, controller=..., duration_s=..., ...)``
  builds plant_simulator + valve_driver + reference (+ our controller, your rclpy node
  class, or your executable) from the scenario and its rig file, runs it, records every
  topic into a rosbag2 bag and returns a :class:`RigRun`: the run as numpy arrays (time,
  setpoint, position, pressures, gates, duty cycles, control effort) with its
  ``metrics.json`` metrics, the bag's path and assertion helpers.
* ``rig``: the same from a marker, ``@pytest.mark.rig('laship_step_10mm', duration_s=5.0)``.
* ``rig_domain_id``: the ROS domain of the test (the project's ``ros_domain_id`` fixture
  when there is one; else one per test from the xdist worker and a counter).

Execution (``execution=``):

* ``'lockstep'`` (default; nodes and node classes): every node in this process on one
  deterministic executor in simulated time (:mod:`pneumatic_rig.runtime.lockstep`): the same
  call gives the same bag, message for message; about 1.2x real time at 1 kHz.
* ``'processes'`` (default for an executable): our nodes as separate processes, as
  ``ros2 run`` starts them, on the wall clock; an executable controller is started the
  same way; a node class runs in this process beside the recorder.

Every run has its own rclpy ``Context`` in the test's ``ROS_DOMAIN_ID`` (discovery on
loopback), so tests run in parallel under pytest-xdist without hearing each other.

Assertions (:meth:`RigRun.assert_settles`, :meth:`~RigRun.assert_overshoot_below`,
:meth:`~RigRun.assert_no_chatter`, :meth:`~RigRun.assert_pressures_within`,
:meth:`~RigRun.assert_steady_state_error_below`, :meth:`~RigRun.assert_tracking_error_below`)
raise :class:`RigAssertionError` with a readable summary of the run. When a test fails
(through these or a plain ``assert``), the plots of each of its runs are drawn beside the
bag, the directory is printed in the failure report, and with ``--rig-artifacts DIR`` bag
and plots are copied there too.

This module imports rclpy only when a run starts (the plugin loads in every pytest session here).
"""

from __future__ import annotations

import os
import re
import shutil
import time
import warnings
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from pneumatic_rig.testing.domains import leased_domain

__all__ = ['RigAssertionError', 'RigRun', 'run_rig']

EXECUTIONS = ('lockstep', 'processes')
_RUNS_KEY = pytest.StashKey[list]()
#: the runs of a test that raised (a node's callback, a crashed process): (out_dir, title)
_CRASHED_KEY = pytest.StashKey[list]()


class RigAssertionError(AssertionError):
    """A rig check that failed; ``str()`` is the check, what was measured and the run's summary.

    ``run``: the :class:`RigRun` it failed on (its bag and plots are kept).
    """

    def __init__(self, message: str, run: RigRun | None = None) -> None:
        super().__init__(message)
        self.run = run


# --------------------------------------------------------------------------- the result


@dataclass(eq=False, repr=False)
class RigRun:
    """One run of the rig: arrays on the position sensor's sample times, metrics, bag.

    Arrays (numpy, SI units) share :attr:`time` [s from the first sample]; the signals
    published at other instants are sample-and-held onto it (NaN before their first
    message): ``setpoint`` [m or N], ``position`` (reported by the encoder) [m],
    ``true_position`` [m], ``velocity`` [m/s], ``force`` (net pneumatic force) [N],
    ``error`` (setpoint - position; setpoint - force in force mode), ``pressure_a``,
    ``pressure_b``, ``supply_pressure`` [Pa], ``gate_a``, ``gate_b`` (bool),
    ``duty_a``, ``duty_b`` [0..1], ``control_effort`` [-1..1]. ``run`` holds every
    series at its own times (:class:`~pneumatic_rig.analysis.run_data.RunData`), ``metrics``
    the ``metrics.json`` keys, ``bag`` the rosbag2 bag, ``out_dir`` where plots go.
    """

    controller: str
    execution: str
    domain_id: int
    out_dir: Path
    run: Any
    metrics: dict[str, Any]
    wall_time_s: float
    setup_time_s: float
    stats: Any = None
    plots: list[Path] = field(default_factory=list)
    #: the time the arrays count from [s]: 0 in lockstep (sim time), else the first sample
    t0: float = field(init=False, default=0.0)
    arrays: dict[str, Any] = field(init=False, default_factory=dict)

    def __post_init__(self) -> None:
        """The arrays on the position sensor's times, from :attr:`t0`."""
        self.t0 = 0.0 if self.execution == 'lockstep' else self.run.start_time_s()
        self.arrays = _arrays(self.run, self.t0)

    def __repr__(self) -> str:
        """One line (pytest prints it in a failure's traceback; the arrays would fill pages)."""
        return (
            f'RigRun({self.scenario!r}, controller={self.controller!r}, '
            f'execution={self.execution!r}, {self.sim_time_s:g} s, bag={str(self.bag)!r})'
        )

    @property
    def scenario(self) -> str:
        """The scenario's name."""
        return self.run.scenario

    @property
    def mode(self) -> str:
        """``'position'``, ``'force'`` or ``'open_loop'``."""
        return self.run.mode

    @property
    def bag(self) -> Path:
        """The rosbag2 bag of the run (``out_dir/run``)."""
        return self.out_dir / 'run'

    @property
    def sim_time_s(self) -> float:
        """The simulated (lockstep) or recorded duration of the run [s]."""
        return float(self.metrics.get('sim_time_s') or 0.0)

    def __getattr__(self, name: str) -> Any:
        arrays = self.__dict__.get('arrays', {})
        if name in arrays:
            return arrays[name]
        raise AttributeError(
            f'{type(self).__name__} has no attribute {name!r} (arrays: {", ".join(arrays)})'
        )

    @property
    def real_time_factor(self) -> float:
        return self.sim_time_s / self.wall_time_s if self.wall_time_s > 0 else float('inf')

    # -- reporting -------------------------------------------------------------------
    def _length(self, value: float | None) -> str:
        """A position [m] in mm, a force [N] in N; 'n/a' for None."""
        scale, unit = self._units()
        return 'n/a' if value is None else f'{value * scale:.3f} {unit}'

    def summary(self) -> str:
        """A few lines: what ran, the main metrics, where the bag (and plots) are."""
        m = self.metrics
        unit = 'n' if self.mode == 'force' else 'm'

        def number(key: str, fmt: str = '.3g', suffix: str = '') -> str:
            value = m.get(key)
            return 'n/a' if value is None else f'{value:{fmt}}{suffix}'

        def bar(key: str) -> str:
            value = m.get(key)
            return 'n/a' if value is None else f'{value / 1e5:.2f}'

        def switches(valve: str) -> int:
            # our valve driver gates every run: no gate message is no switch
            return m.get(f'valve_{valve}_switches') or 0

        clock = 'simulated' if self.execution == 'lockstep' else 'on the wall clock'
        mean = ' (force: means over each PWM period)' if m.get('force_mean_period_s') else ''
        lines = [
            f'rig run {self.scenario!r}: controller {self.controller}, {self.execution}, '
            f'ROS domain {self.domain_id}; '
            f'{self.sim_time_s:.2f} s {clock} in {self.wall_time_s:.2f} s',
            f'  steady-state error {self._length(m.get("steady_state_error_" + unit))} '
            f'(initial hold {self._length(m.get("initial_hold_error_" + unit))}), '
            f'max |error| {self._length(m.get("max_abs_error_" + unit))}, '
            f'rms {self._length(m.get("rms_error_" + unit))}{mean}',
            f'  first step: overshoot {number("overshoot_percent", ".2f", " %")}, '
            f'rise {number("rise_time_s", ".3f", " s")}, '
            f'settling (2 %) {number("settling_time_s", ".3f", " s")}, '
            f'steady-state error {number("steady_state_error_percent", ".3g", " %")}',
            f'  pressures a {bar("pressure_a_min_pa")}..{bar("pressure_a_max_pa")} bar, '
            f'b {bar("pressure_b_min_pa")}..{bar("pressure_b_max_pa")} bar; '
            f'valve switches a {switches("a")}, b {switches("b")}',
            f'  bag:   {self.bag}',
        ]
        if self.plots:
            lines.append(f'  plots: {self.out_dir}/*.png')
        return '\n'.join(lines)

    def save_plots(self) -> list[Path]:
        """Draw the papers' panels of this run into :attr:`out_dir` (once); return the files."""
        if not self.plots:
            from pneumatic_rig.analysis.plots import plot_run

            self.plots = list(
                plot_run(self.run, self.out_dir, title=f'{self.scenario} ({self.controller})')
            )
        return self.plots

    def _fail(self, check: str, detail: str) -> None:
        try:
            self.save_plots()
        except Exception as error:  # noqa: BLE001 - a plot problem must not hide the failed check
            detail += f'\n(plots failed: {error})'
        raise RigAssertionError(f'{check}: {detail}\n{self.summary()}', self)

    # -- checks ----------------------------------------------------------------------
    def require_commands(self) -> RigRun:
        """The controller published a duty command during the run (either valve)."""
        if not (len(self.run.duty_a) or len(self.run.duty_b)):
            self._fail(
                'the controller commanded the valves',
                'no message on valve_a/duty_cycle or valve_b/duty_cycle in the whole run: the '
                'controller published nothing there (its topics are relative names in the '
                "rig's namespace; expect_commands=False for a test of a silent controller)",
            )
        return self

    def _closed_loop(self, check: str) -> None:
        """Fail ``check`` for an open-loop run: its setpoint is the command u, not a target."""
        if self.mode == 'open_loop':
            self._fail(
                check,
                'NOT CHECKED: an open-loop run (its setpoint is the command u, not a position '
                'to reach): no tracking error; check run.position against what you expect',
            )

    def _error(self) -> Any:
        """``setpoint - measured`` as the metrics take it (force mode: PWM-period means)."""
        from pneumatic_rig.analysis.metrics import measured_series, tracking_error

        return tracking_error(self.run.setpoint, measured_series(self.run)[0])

    def _units(self) -> tuple[float, str]:
        return (1.0, 'N') if self.mode == 'force' else (1e3, 'mm')

    def _what_it_did(self, error: Any, tolerance: float) -> str:
        """The end of the run against the band: final error, since when inside for good."""
        from pneumatic_rig.analysis.metrics import constant_segments

        t, e = error.t, error.y
        segments = constant_segments(self.run.setpoint, float(t[-1]))
        last = segments[-1]
        since_what = 'last setpoint change' if len(segments) > 1 else 'first setpoint'
        outside = np.flatnonzero(np.abs(e) > tolerance)
        if not outside.size:
            band = f'inside the band all run long ({t[-1] - t[0]:.3f} s)'
        elif outside[-1] + 1 < t.size:
            since = t[outside[-1] + 1]
            band = (
                f'inside the band for good from {since - self.t0:.3f} s '
                f'({since - last.start_s:.3f} s after the last change), '
                f'{t[-1] - since:.3f} s until the end'
            )
        else:
            band = 'outside the band at the end'
        return (
            f'the run ends at {t[-1] - self.t0:.3f} s, {t[-1] - last.start_s:.3f} s after its '
            f'{since_what} (at {last.start_s - self.t0:.3f} s): final |error| '
            f'{self._length(abs(float(e[-1])))}; {band}'
        )

    def assert_settles(self, within_s: float, tolerance: float, *, steps: str = 'all') -> RigRun:
        """After every setpoint change, the error stays within ``tolerance`` from ``within_s`` on.

        After every setpoint change (``steps='first'``: the first), the error stays within
        ``tolerance`` [m, or N in force mode] from ``within_s`` [s] after the change to the
        next one. Segments shorter than ``within_s`` are not checked; a run without a
        setpoint change is checked from ``within_s`` after its start. In force mode the
        error is that of the mean over each PWM period, as the metrics take it.
        """
        from pneumatic_rig.analysis.metrics import constant_segments

        if steps not in ('all', 'first'):
            raise ValueError(f"assert_settles: steps={steps!r}: expected 'all' or 'first'")
        scale, unit = self._units()
        check = f'settles within {within_s:g} s to within {tolerance * scale:g} {unit}'
        self._closed_loop(check)
        error = self._error()
        if not len(error):
            self._fail(check, 'no setpoint or no measured position in the run')
        segments = constant_segments(self.run.setpoint, float(error.t[-1]))
        changes = segments[1:] if len(segments) > 1 else segments
        if steps == 'first':
            changes = changes[:1]
        problems = []
        checked = 0
        for seg in changes:
            deadline = seg.start_s + within_s
            if seg.end_s <= deadline:
                continue
            checked += 1
            inside = (error.t >= seg.start_s) & (error.t < seg.end_s)
            t, e = error.t[inside], error.y[inside]
            late = t >= deadline
            bad = np.abs(e) > tolerance
            if not np.any(bad & late):
                continue
            worst = int(np.argmax(np.where(late, np.abs(e), -1.0)))
            outside = np.flatnonzero(bad)
            settled = (
                f'entered the band for good {t[outside[-1] + 1] - seg.start_s:.3f} s '
                'after the change'
                if outside[-1] + 1 < t.size
                else 'never entered the band for good'
            )
            problems.append(
                f'setpoint {seg.value * scale:.4g} {unit} '
                f'from {seg.start_s - self.t0:.3f} s: '
                f'|error| {abs(e[worst]) * scale:.3f} {unit} '
                f'at {t[worst] - self.t0:.3f} s; {settled}'
            )
        if not checked:
            self._fail(
                check,
                f'NOT CHECKED: no setpoint segment is longer than {within_s:g} s '
                '(a longer duration_s; for a sine or ramp use assert_tracking_error_below)\n  '
                + self._what_it_did(error, tolerance),
            )
        if problems:
            self._fail(check, 'FAILED\n  ' + '\n  '.join(problems))
        return self

    def assert_overshoot_below(self, percent: float) -> RigRun:
        """Overshoot of the first setpoint step below ``percent`` [%]."""
        value = self.metrics.get('overshoot_percent')
        check = f'overshoot below {percent:g} %'
        self._closed_loop(check)
        if value is None:
            self._fail(check, 'the setpoint has no step')
        if value >= percent:
            peak = self.metrics.get('peak_time_s')
            self._fail(
                check, f'FAILED: overshoot {value:.2f} % (peak {peak:.3f} s after the step)'
            )
        return self

    def switch_rates(self, window_s: float = 1.0) -> dict[str, tuple[float, float]]:
        """Valve -> (highest gate-switch rate [1/s], its start [s]).

        The rate is the highest over any ``window_s`` window.
        """
        out = {}
        for valve in ('a', 'b'):
            gate = getattr(self.run, f'gate_{valve}')
            if len(gate) < 2:
                out[valve] = (0.0, 0.0)
                continue
            changes = gate.t[1:][gate.y[1:] != gate.y[:-1]]
            if not changes.size:
                out[valve] = (0.0, 0.0)
                continue
            ends = np.searchsorted(changes, changes + window_s, side='left')
            counts = ends - np.arange(changes.size)
            k = int(np.argmax(counts))
            out[valve] = (float(counts[k]) / window_s, float(changes[k] - self.t0))
        return out

    def assert_no_chatter(self, max_switches_per_s: float, *, window_s: float = 1.0) -> RigRun:
        """No valve gate switches more than ``max_switches_per_s`` times per second.

        Checked in any ``window_s`` window (a PWM at period T with a duty strictly inside
        (0, 1) switches 2/T per second).
        """
        check = (
            f'no valve chatter above {max_switches_per_s:g} switches/s (windows of {window_s:g} s)'
        )
        problems = [
            f'valve {valve}: {rate:.1f} switches/s from {start:.3f} s'
            for valve, (rate, start) in self.switch_rates(window_s).items()
            if rate > max_switches_per_s
        ]
        if problems:
            self._fail(check, 'FAILED: ' + '; '.join(problems))
        return self

    def assert_pressures_within(
        self, min_pa: float | None = None, max_pa: float | None = None
    ) -> RigRun:
        """Both reported chamber pressures within [``min_pa``, ``max_pa``] all run long.

        The bounds are absolute pressures [Pa].
        """
        check = (
            f'chamber pressures within [{"-inf" if min_pa is None else f"{min_pa / 1e5:g}"}, '
            f'{"inf" if max_pa is None else f"{max_pa / 1e5:g}"}] bar'
        )
        problems = []
        for chamber in ('a', 'b'):
            series = getattr(self.run, f'pressure_{chamber}')
            if not len(series):
                problems.append(f'chamber {chamber}: no pressure published')
                continue
            y = series.y.astype(float)
            for bound, k, below in (
                (min_pa, int(np.argmin(y)), True),
                (max_pa, int(np.argmax(y)), False),
            ):
                if bound is not None and (y[k] < bound if below else y[k] > bound):
                    problems.append(
                        f'chamber {chamber} {"min" if below else "max"} {y[k] / 1e5:.3f} bar '
                        f'at {series.t[k] - self.t0:.3f} s'
                    )
        if problems:
            self._fail(check, 'FAILED: ' + '; '.join(problems))
        return self

    def assert_steady_state_error_below(self, limit: float) -> RigRun:
        """``steady_state_error_m`` (``_n`` in force mode) of metrics.json below ``limit``.

        That is the largest mean ``|error|`` over the last 1 s of the setpoint segments of
        2 s or more after the first setpoint change (docs/METRICS.md); the hold before the
        first change is ``initial_hold_error_m`` (``_n``), not checked here.
        """
        scale, unit = self._units()
        key = 'steady_state_error_' + ('n' if self.mode == 'force' else 'm')
        value = self.metrics.get(key)
        check = f'steady-state error below {limit * scale:g} {unit}'
        self._closed_loop(check)
        if value is None:
            error = self._error()
            did = self._what_it_did(error, limit) if len(error) else 'no error samples'
            self._fail(
                check,
                'NOT CHECKED: no setpoint segment of 2 s or more after the first setpoint '
                f'change\n  {did}',
            )
        if value >= limit:
            self._fail(check, f'FAILED: {key} = {value * scale:.4f} {unit}')
        return self

    def assert_tracking_error_below(self, max_abs: float, *, after_s: float = 1.0) -> RigRun:
        """|setpoint - measured| below ``max_abs`` from ``after_s`` [s] after the start on."""
        scale, unit = self._units()
        check = f'tracking error below {max_abs * scale:g} {unit} after {after_s:g} s'
        self._closed_loop(check)
        error = self._error()
        late = error.t >= self.t0 + after_s
        if not np.any(late):
            self._fail(check, 'no error samples after that time')
        e, t = np.abs(error.y[late]), error.t[late]
        k = int(np.argmax(e))
        if e[k] >= max_abs:
            self._fail(
                check, f'FAILED: |error| {e[k] * scale:.3f} {unit} at {t[k] - self.t0:.3f} s'
            )
        return self


# --------------------------------------------------------------------------- building a run


def _describe(controller: Any) -> str:
    if controller is None or controller == 'ours':
        return 'pneumatic_rig controller'
    if isinstance(controller, (list, tuple)):
        return ' '.join(map(str, controller))
    qualname = getattr(controller, '__qualname__', None)
    return f'{controller.__module__}.{qualname}' if qualname else repr(controller)


def _load(scenario: str | os.PathLike[str] | Mapping[str, Any], work: Path) -> Any:
    from pneumatic_rig.configuration.scenario import load_scenario

    if isinstance(scenario, Mapping):
        import yaml

        body = dict(scenario.get('scenario', scenario))
        rig = body.get('rig')
        if isinstance(rig, str) and Path(rig).is_file():
            body['rig'] = str(Path(rig).resolve())
        path = work / f'{body.pop("name", "scenario")}.yaml'
        path.write_text(yaml.safe_dump({'scenario': body}, sort_keys=False), encoding='utf-8')
        return load_scenario(str(path))
    return load_scenario(str(scenario))


def _prefixed(values: Mapping[str, Any], prefix: str) -> dict[str, Any]:
    from pneumatic_rig.configuration.rig_file import flatten

    flat = flatten(dict(values), source='<rig_run>')
    return {(k if k.startswith(prefix) else prefix + k): v for k, v in flat.items()}


def _node_factory(controller: Any) -> Callable[..., Any]:
    from rclpy.node import Node

    if isinstance(controller, type) and not issubclass(controller, Node):
        raise TypeError(f'controller: {controller!r} is not an rclpy Node subclass')
    return controller


def run_rig(
    scenario: str | os.PathLike[str] | Mapping[str, Any] = 'laship_step_10mm',
    *,
    controller: Any = None,
    controller_parameters: Mapping[str, Any] | None = None,
    duration_s: float | None = None,
    reference: Mapping[str, Any] | None = None,
    overrides: Mapping[str, Mapping[str, Any]] | None = None,
    execution: str | None = None,
    namespace: str = '',
    out_dir: Path,
    domain_id: int | None = None,
    startup_timeout_s: float = 30.0,
    expect_commands: bool = True,
) -> RigRun:
    """Run a scenario against a controller and return the :class:`RigRun` (no pytest needed).

    Args:
        scenario: A scenario name (``config/scenarios``), a path, or a scenario mapping
            (the body of a scenario file: ``rig``, ``duration_s``, ``mode``, ``reference``, ...).
        controller: ``None`` (ours, from the rig file), an rclpy ``Node`` subclass or a
            factory (called with ``context``, ``namespace``, ``parameter_overrides``), or an
            executable as an argument list (started with ``--ros-args`` and the parameters).
        controller_parameters: Parameters of ``controller`` (flat or nested), on top of the
            rig file's controller section, which every controller is given (a node ignores
            the parameters it does not declare).
        duration_s: Instead of the scenario's.
        reference: Reference parameters replacing the scenario's (``final_value``,
            ``step_time_s``, ...).
        overrides: ``{node_name: {parameter: value}}`` on top of the rig file (e.g. the
            plant's ``seed``).
        execution: ``'lockstep'`` or ``'processes'`` (default: lockstep, processes for an
            executable).
        namespace: Namespace of the rig (``'/rig1'``).
        out_dir: Directory for the bag (``out_dir/run``) and, on failure, plots.
        domain_id: ROS domain (default ``$ROS_DOMAIN_ID``).
        expect_commands: Fail (:meth:`RigRun.require_commands`) if the controller published
            no duty command in the whole run (a wrong topic name, a controller that never
            runs); ``False`` for a test of a silent controller (the valve driver's fail-safe).
    """
    from pneumatic_rig.analysis.bag import CUSTOM_AIR
    from pneumatic_rig.configuration.params_file import node_parameters
    from pneumatic_rig.configuration.scenario import check_faults, check_setpoints
    from pneumatic_rig.runtime.environment import domain_id_or_default
    from pneumatic_rig.runtime.graph_runner import bag_custom_data

    wall0 = time.perf_counter()
    _import_type_support_quietly()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    sc = _load(scenario, out_dir)
    if duration_s is not None:
        sc.duration_s = float(duration_s)
    nodes = node_parameters(sc)
    for node, values in (overrides or {}).items():
        if node not in nodes:
            raise ValueError(f'overrides: unknown node {node!r} (known: {", ".join(nodes)})')
        nodes[node].update(_prefixed(values, ''))
    if reference:
        nodes['reference'].update(_prefixed(reference, 'reference.'))
    executable = isinstance(controller, (list, tuple))
    execution = execution or ('processes' if executable else 'lockstep')
    if execution not in EXECUTIONS:
        raise ValueError(f'execution must be one of {EXECUTIONS}, got {execution!r}')
    if executable and execution == 'lockstep':
        raise ValueError(
            'an executable controller runs in its own process on the wall clock: '
            "use execution='processes' (or pass its node class to run it in lockstep)"
        )
    ours = controller is None or controller == 'ours'
    # on top of the rig file's controller section (a node ignores what it does not declare)
    if controller_parameters:
        nodes['controller'].update(_prefixed(controller_parameters, ''))
    if reference or overrides or duration_s is not None or controller_parameters:
        # the arguments changed what load_scenario checked: the reference within the stroke
        check_setpoints(
            nodes,
            mode=sc.mode,
            duration_s=sc.duration_s,
            source=f'{sc.path} (with the run_rig arguments)',
        )
    if duration_s is not None:  # a shorter run than the scenario's: its faults still act
        check_faults(sc.faults, sc.duration_s, source=f'{sc.path} (with duration_s={duration_s})')
    domain_id = domain_id_or_default(domain_id)
    bag = out_dir / 'run'  # RigRun.bag
    if bag.exists():
        shutil.rmtree(bag)
    custom = bag_custom_data(sc)
    stats = None
    if execution == 'lockstep':
        from pneumatic_rig.runtime.lockstep import Lockstep

        factories = None if ours else {'controller': _node_factory(controller)}
        with Lockstep(
            [(namespace, nodes)],
            bag_path=bag,
            domain_id=domain_id,
            custom_data=custom,
            node_factories=factories,
        ) as lockstep:
            setup = time.perf_counter() - wall0
            stats = lockstep.run(sc.duration_s)
            air = next(iter(stats.per_rig.values()))['air_consumption_kg']
            for recorder in lockstep.recorders:
                recorder.set_custom_data(CUSTOM_AIR, repr(float(air)))
        run_wall = stats.wall_time_s
    else:
        from pneumatic_rig.runtime.processes import run_processes

        timing = run_processes(
            nodes,
            bag,
            duration_s=sc.duration_s,
            log_dir=out_dir / 'logs',
            domain_id=domain_id,
            namespace=namespace,
            controller=None if ours else controller if executable else _node_factory(controller),
            custom_data=custom,
            strict=True,  # a callback error in one of our nodes fails the run
            label=sc.name,
            startup_timeout_s=startup_timeout_s,
            expect_commands=expect_commands,
        )
        setup, run_wall = timing.setup_s, timing.run_s
    from pneumatic_rig.analysis.bag import read_bag
    from pneumatic_rig.analysis.metrics import compute_metrics

    data = read_bag(bag, namespace=namespace)
    data.scenario = sc.name
    data.mode = sc.mode
    metrics = compute_metrics(
        data, wall_time_s=run_wall, sim_time_s=sc.duration_s if execution == 'lockstep' else None
    )
    result = RigRun(
        controller=_describe(controller),
        execution=execution,
        domain_id=domain_id,
        out_dir=out_dir,
        run=data,
        metrics=metrics,
        wall_time_s=time.perf_counter() - wall0,
        setup_time_s=setup,
        stats=stats,
    )
    return result.require_commands() if expect_commands else result


def _import_type_support_quietly() -> None:
    """rclpy's message type support imports lark, which imports Python's deprecated
    ``sre_parse``: imported here once with that DeprecationWarning ignored, so that a session
    run with ``-W error`` does not fail in the first node it builds."""
    with warnings.catch_warnings():
        warnings.simplefilter('ignore', DeprecationWarning)
        import rosidl_parser.parser  # noqa: F401


def _arrays(data: Any, t0: float) -> dict[str, Any]:
    base = data.encoder_position if len(data.encoder_position) else data.piston_position
    t = base.t
    force_mode = data.mode == 'force'
    position = data.encoder_position.hold(t)
    force = data.piston_effort.hold(t)
    setpoint = data.setpoint.hold(t)
    return {
        'time': t - t0,
        'setpoint': setpoint,
        'position': position,
        'true_position': data.piston_position.hold(t),
        'velocity': data.piston_velocity.hold(t),
        'force': force,
        'error': setpoint - (force if force_mode else position),
        'pressure_a': data.pressure_a.hold(t),
        'pressure_b': data.pressure_b.hold(t),
        'supply_pressure': data.supply_pressure.hold(t),
        'gate_a': data.gate_a.hold(t, before=0.0) > 0.5,
        'gate_b': data.gate_b.hold(t, before=0.0) > 0.5,
        'duty_a': data.duty_a.hold(t),
        'duty_b': data.duty_b.hold(t),
        'control_effort': data.control_effort.hold(t),
    }


# --------------------------------------------------------------------------- pytest plugin


def pytest_addoption(parser: pytest.Parser) -> None:
    group = parser.getgroup('pneumatic_rig', 'pneumatic_rig harness')
    group.addoption(
        '--rig-artifacts',
        metavar='DIR',
        default=None,
        help='copy the bag and plots of every rig run of a failing test into DIR',
    )


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line(
        'markers', 'rig(scenario, **options): the run of the `rig` fixture (rig_run arguments)'
    )
    # rclpy's type-description support imports lark, which imports the deprecated sre_parse: a
    # project with filterwarnings = error would fail in every node it builds
    for module in ('sre_parse', 'sre_constants'):
        config.addinivalue_line(
            'filterwarnings', f"ignore:module '{module}' is deprecated:DeprecationWarning"
        )


@pytest.fixture
def rig_domain_id(request: pytest.FixtureRequest) -> Iterator[int]:
    """This test's ROS domain: the project's ``ros_domain_id`` if defined, else a fresh one
    (held until the test's end)."""
    try:
        yield int(request.getfixturevalue('ros_domain_id'))
    except pytest.FixtureLookupError:
        with leased_domain() as domain:
            yield domain


@pytest.fixture
def rig_run(
    request: pytest.FixtureRequest, tmp_path: Path, rig_domain_id: int
) -> Iterator[Callable[..., RigRun]]:
    """``rig_run(scenario, **options) -> RigRun``; bags under ``tmp_path/rig``.

    The options are those of :func:`run_rig`.
    """
    runs: list[RigRun] = request.node.stash.setdefault(_RUNS_KEY, [])
    crashed: list[tuple[Path, str]] = request.node.stash.setdefault(_CRASHED_KEY, [])
    names: set[str] = set()

    def factory(
        scenario: Any = 'laship_step_10mm', *, name: str | None = None, **options: Any
    ) -> RigRun:
        label = name or (
            Path(str(scenario)).stem if not isinstance(scenario, Mapping) else 'scenario'
        )
        label = re.sub(r'[^A-Za-z0-9_.-]+', '_', label)
        unique, k = label, 1
        while unique in names:
            k += 1
            unique = f'{label}-{k}'
        names.add(unique)
        options.setdefault('domain_id', rig_domain_id)
        out_dir = tmp_path / 'rig' / unique
        try:
            result = run_rig(scenario, out_dir=out_dir, **options)
        except RigAssertionError as failure:  # the run's own check: its bag and plots kept
            if failure.run is not None:
                runs.append(failure.run)
            raise
        except Exception:  # the run itself failed: what it left (bag so far, logs) is kept
            controller = options.get('controller', 'controller')
            crashed.append((out_dir, f'{unique} ({getattr(controller, "__name__", controller)})'))
            raise
        runs.append(result)
        return result

    yield factory


@pytest.fixture
def rig(request: pytest.FixtureRequest, rig_run: Callable[..., RigRun]) -> RigRun:
    """The run that the test's ``@pytest.mark.rig(scenario, **options)`` asks for."""
    marker = request.node.get_closest_marker('rig')
    if marker is None:
        raise pytest.UsageError(
            "the `rig` fixture needs @pytest.mark.rig('scenario', **options) "
            '(or use the rig_run factory)'
        )
    return rig_run(*marker.args, **marker.kwargs)


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item: pytest.Item, call: pytest.CallInfo[None]) -> Iterator[None]:
    outcome = yield
    report = outcome.get_result()
    if report.when != 'call' or not report.failed:
        return
    runs = item.stash.get(_RUNS_KEY, [])
    crashed = item.stash.get(_CRASHED_KEY, [])
    if not runs and not crashed:
        return
    lines = []
    artifacts = item.config.getoption('--rig-artifacts', default=None)

    def kept(out_dir: Path) -> Path:
        """Where the run's files are for the report: copied under --rig-artifacts if given."""
        if not artifacts or not out_dir.exists():
            return out_dir
        target = Path(artifacts) / re.sub(r'[^A-Za-z0-9_.-]+', '_', item.nodeid) / out_dir.name
        try:
            if target.exists():
                shutil.rmtree(target)
            shutil.copytree(out_dir, target)
        except OSError as error:  # a full disk must not turn the failure into pytest's own
            lines.append(f'(copy of {out_dir} to {target} failed: {error})')
            return out_dir
        return target

    for result in runs:
        try:
            result.save_plots()
        except Exception as error:  # noqa: BLE001
            lines.append(f'(plots of {result.out_dir} failed: {error})')
        where = kept(result.out_dir)
        lines.append(
            f'{result.scenario} ({result.controller}): bag {where / "run"}, plots {where}/*.png'
        )
    for out_dir, title in crashed:
        what = _plot_what_was_recorded(out_dir, title)
        where = kept(out_dir)
        lines.append(f'{title}, failed: {what}; in {where} (bag run/, logs/ if any)')
    report.sections.append(('rig runs of this test (bag and plots kept)', '\n'.join(lines)))


def _plot_what_was_recorded(out_dir: Path, title: str) -> str:
    """The papers' panels of a failed run's bag up to where it stopped, into ``out_dir``."""
    from pneumatic_rig.analysis.bag import read_bag
    from pneumatic_rig.analysis.plots import plot_run

    bag = out_dir / 'run'
    if not bag.exists():
        return 'no bag (the run stopped before recording)'
    try:
        plots = list(plot_run(read_bag(bag), out_dir, title=f'{title}, failed'))
    except Exception as error:  # noqa: BLE001 - the report must not hide the test's failure
        return f'its bag, no plots ({type(error).__name__}: {error})'
    return f'its bag up to the failure and {len(plots)} plots'
