"""Run a scenario through the ROS 2 node graph and record it (``pneumatic-rig run``).

Three ways, all over real rclpy/Fast DDS on this host:

* ``in_process=True, realtime=False``: lockstep sim time in one process
  (:mod:`pneumatic_rig.runtime.lockstep`): deterministic, faster than real time.
* ``in_process=True, realtime=True``: the four nodes and the recorder on one executor in
  one process, on the wall clock.
* ``in_process=False`` (default of the CLI): the four console scripts as separate
  processes, as ``ros2 run`` starts them (``--ros-args --params-file <this run's params
  file> -r __ns:=<namespace>``), the recorder in this process; wall clock (a sim-time
  clock across processes cannot be lockstep, so ``realtime`` is implied).

The scenario's faults reach the plant_simulator as its ``faults.*`` parameters; the bag's
metadata (``custom_data``) lists them (``pneumatic_rig.faults``, JSON) and the starts and
ends the plant actually applied (``pneumatic_rig.fault_events``, JSON, plant time [s]).

The bag is ``out_dir/run`` (rosbag2, MCAP); metrics and plots are the caller's.

``python -m pneumatic_rig.runtime.graph_runner NODE@NAMESPACE ... --ros-args --params-file F``
runs several rig nodes in one process on one executor (:func:`compose_main`; a params file
keyed by the fully qualified node names, as :func:`write_params_file` writes).
"""

from __future__ import annotations

import argparse
import copy
import json
import math
import os
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import yaml

from pneumatic_rig.analysis import topics as tp
from pneumatic_rig.configuration.scenario import Scenario
from pneumatic_rig.runtime.progress import progress_bar

__all__ = [
    'NodeProcesses',
    'add_run_arguments',
    'compose_main',
    'graph_options',
    'node_parameters',
    'read_stats',
    'run_scenario_graph',
    'write_node_params_file',
    'write_params_file',
]

NODE_NAMES = ('plant_simulator', 'valve_driver', 'controller', 'reference')
CUSTOM_SCENARIO = 'pneumatic_rig.scenario'
CUSTOM_MODE = 'pneumatic_rig.mode'
CUSTOM_AIR = 'pneumatic_rig.air_consumption_kg'
CUSTOM_FAULTS = 'pneumatic_rig.faults'
CUSTOM_FAULT_EVENTS = 'pneumatic_rig.fault_events'


def loopback_environment(env: dict[str, str] | None = None) -> dict[str, str]:
    """``env`` (default: os.environ) with DDS discovery on this host unless the caller set it."""
    out = dict(os.environ if env is None else env)
    out.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    if out.get('ROS_DISTRO') == 'humble':  # Jazzy deprecates it and warns at every node start
        out.setdefault('ROS_LOCALHOST_ONLY', '1')
    return out


def node_parameters(scenario: Scenario) -> dict[str, dict[str, Any]]:
    """The four nodes' flat parameters of ``scenario`` (open loop: the controller's mode)."""
    nodes = {name: dict(copy.deepcopy(scenario.nodes.get(name, {}))) for name in NODE_NAMES}
    if scenario.mode == 'open_loop':
        nodes['controller']['mode'] = 'open_loop'
    return nodes


class _NoAliasDumper(yaml.SafeDumper):
    """rcl's YAML parser refuses anchors and aliases (a list shared by two nodes would get one)."""

    def ignore_aliases(self, data: Any) -> bool:
        return True


def _dump(document: Any) -> str:
    return yaml.dump(document, Dumper=_NoAliasDumper, sort_keys=False)


def _unflatten(flat: Mapping[str, Any]) -> dict[str, Any]:
    tree: dict[str, Any] = {}
    for key, value in flat.items():
        parts = key.split('.')
        node = tree
        for part in parts[:-1]:
            node = node.setdefault(part, {})
        node[parts[-1]] = list(value) if isinstance(value, tuple) else value
    return tree


def write_params_file(
    path: Path,
    nodes: Mapping[str, Mapping[str, Any]],
    *,
    namespace: str = '',
    use_sim_time: bool = False,
) -> Path:
    """A ROS 2 parameter file for the nodes under ``namespace``.

    Its keys are the fully qualified node names.
    """
    ns = tp.normalize_namespace(namespace)
    document = {}
    for name, flat in nodes.items():
        values = {k: v for k, v in flat.items() if k != 'use_sim_time'}
        values['use_sim_time'] = use_sim_time
        document[f'{ns}/{name}'] = {'ros__parameters': _unflatten(values)}
    path.write_text(_dump(document), encoding='utf-8')
    return path


def _finite(value: float) -> float | None:
    return float(value) if math.isfinite(value) else None


def write_node_params_file(
    path: Path, nodes: Mapping[str, Mapping[str, Any]], *, use_sim_time: bool = False
) -> Path:
    """A ROS 2 parameter file for nodes in several namespaces.

    ``nodes``: ``{fully qualified name: flat parameters}``.
    """
    document = {}
    for name, flat in nodes.items():
        values = {k: v for k, v in flat.items() if k != 'use_sim_time'}
        values['use_sim_time'] = use_sim_time
        document['/' + name.strip('/')] = {'ros__parameters': _unflatten(values)}
    path.write_text(_dump(document), encoding='utf-8')
    return path


def _custom_data(scenario: Scenario) -> dict[str, str]:
    data = {
        CUSTOM_SCENARIO: scenario.name,
        CUSTOM_MODE: 'force' if scenario.mode == 'force' else 'position',
    }
    faults = getattr(scenario, 'faults', None) or []
    if faults:
        data[CUSTOM_FAULTS] = json.dumps(
            [
                {
                    'kind': f.kind,
                    'target': f.target,
                    'start_s': f.start_s,
                    'end_s': _finite(f.end_s),
                    'value': f.value,
                }
                for f in faults
            ]
        )
    return data


def fault_events_json(events: list[dict[str, Any]]) -> str:
    """The plant's applied fault starts and ends, as a JSON text.

    It is the bag's ``pneumatic_rig.fault_events`` value.
    """
    return json.dumps(events)


def _progress(
    enabled: bool, total_s: float, label: str
) -> tuple[Callable[[float], None] | None, Callable[[], None]]:
    """``(update(t_s), close())`` of a run's progress output (:func:`.progress.progress_bar`).

    A tqdm bar on a terminal, a few plain lines elsewhere; ``update`` is None when disabled.
    """
    bar = progress_bar(total_s, label, enabled=enabled)
    return (bar.update if bar.enabled else None), bar.close


def add_run_arguments(parser: argparse.ArgumentParser) -> None:
    """The extra options of ``pneumatic-rig run`` (besides ``--realtime``/``--in-process``)."""
    parser.add_argument(
        '--namespace', default='', metavar='NS', help='namespace of the rig (e.g. /rig1)'
    )
    parser.add_argument(
        '--executor',
        choices=('auto', 'events', 'single', 'lockstep'),
        default='auto',
        help='executor of the in-process runs (auto: the fastest for the mode)',
    )
    parser.add_argument(
        '--domain-id',
        type=int,
        default=None,
        metavar='N',
        help='ROS domain (default: $ROS_DOMAIN_ID)',
    )


def graph_options(args: argparse.Namespace) -> dict[str, Any]:
    """keyword arguments of :func:`run_scenario_graph` from :func:`add_run_arguments`' options."""
    return {
        'namespace': getattr(args, 'namespace', ''),
        'executor': getattr(args, 'executor', 'auto'),
        'domain_id': getattr(args, 'domain_id', None),
    }


def run_scenario_graph(
    scenario: Scenario,
    out_dir: Path,
    *,
    realtime: bool,
    in_process: bool,
    progress: bool = True,
    namespace: str = '',
    executor: str = 'auto',
    domain_id: int | None = None,
    startup_timeout_s: float = 30.0,
) -> Path:
    """Run ``scenario`` through the node graph and record every DESIGN topic.

    Returns the bag, ``out_dir/run``, which must not exist. See the module docstring for
    the three modes. ``executor``: ``'auto'``, ``'events'``, ``'single'`` or ``'lockstep'``
    (in-process runs).
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    bag = out_dir / 'run'
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    nodes = node_parameters(scenario)
    if in_process and not realtime:
        from pneumatic_rig.runtime.lockstep import Lockstep

        update, close = _progress(progress, scenario.duration_s, scenario.name)
        kind = 'lockstep' if executor == 'auto' else executor
        try:
            with Lockstep(
                [(namespace, nodes)],
                bag_path=bag,
                domain_id=domain_id,
                executor=kind,
                custom_data=_custom_data(scenario),
            ) as lockstep:
                stats = lockstep.run(scenario.duration_s, progress=update)
                air = next(iter(stats.per_rig.values()))['air_consumption_kg']
                for recorder, rig in zip(lockstep.recorders, lockstep.rigs, strict=True):
                    recorder.set_custom_data(CUSTOM_AIR, repr(float(air)))
                    if rig.plant_simulator is not None and rig.plant_simulator.fault_events:
                        recorder.set_custom_data(
                            CUSTOM_FAULT_EVENTS,
                            fault_events_json(rig.plant_simulator.fault_events),
                        )
        finally:
            close()
        return bag
    if in_process:
        _run_in_process_realtime(
            scenario,
            nodes,
            bag,
            namespace=namespace,
            domain_id=domain_id,
            executor='events' if executor in ('auto', 'lockstep') else executor,
            progress=progress,
        )
        return bag
    _run_processes(
        scenario,
        nodes,
        bag,
        out_dir,
        namespace=namespace,
        domain_id=domain_id,
        progress=progress,
        startup_timeout_s=startup_timeout_s,
    )
    return bag


# ---------------------------------------------------------------------- real time, one process


def _run_in_process_realtime(
    scenario: Scenario,
    nodes: dict[str, dict[str, Any]],
    bag: Path,
    *,
    namespace: str,
    domain_id: int | None,
    executor: str,
    progress: bool,
) -> None:
    import rclpy
    from rclpy.context import Context
    from rclpy.node import Node
    from rclpy.signals import SignalHandlerOptions

    from pneumatic_rig.nodes.common import make_executor, reduce_timer_slack
    from pneumatic_rig.runtime.lockstep import NODE_CLASSES, parameter_overrides
    from pneumatic_rig.runtime.recorder import Recorder

    reduce_timer_slack()
    context = Context()
    rclpy.init(
        context=context,
        domain_id=_domain(domain_id),
        signal_handler_options=SignalHandlerOptions.NO,
    )
    made: list[Any] = []
    recorder = None
    try:
        listener = Node('pneumatic_rig_recorder', context=context)
        made.append(listener)
        recorder = Recorder(listener, bag, namespace=namespace, custom_data=_custom_data(scenario))
        ns = tp.normalize_namespace(namespace) or '/'
        rig = {
            name: cls(
                context=context,
                namespace=ns,
                parameter_overrides=parameter_overrides(nodes[name], use_sim_time=False),
            )
            for name, cls in NODE_CLASSES.items()
        }
        made += list(rig.values())
        ex = make_executor(executor, context=context)
        for node in made:
            ex.add_node(node)
        update, close = _progress(progress, scenario.duration_s, scenario.name)
        start = time.monotonic()
        try:
            while (elapsed := time.monotonic() - start) < scenario.duration_s:
                ex.spin_once(timeout_sec=0.05)
                if update is not None:
                    update(elapsed)
        finally:
            close()
        recorder.set_custom_data(CUSTOM_AIR, repr(rig['plant_simulator'].supply_air_mass_kg))
        if rig['plant_simulator'].fault_events:
            recorder.set_custom_data(
                CUSTOM_FAULT_EVENTS, fault_events_json(rig['plant_simulator'].fault_events)
            )
        ex.shutdown()
    finally:
        if recorder is not None:
            recorder.close()
        for node in made:
            node.destroy_node()
        rclpy.try_shutdown(context=context)


def _domain(domain_id: int | None) -> int:
    if domain_id is not None:
        return domain_id
    return int(os.environ.get('ROS_DOMAIN_ID', '0') or 0)


# ---------------------------------------------------------------------- separate processes


def node_command(name: str) -> list[str]:
    """How to start node ``name`` as ``ros2 run`` would: its console script, else ``python -m``."""
    script = Path(sys.executable).parent / name
    if script.is_file() and os.access(script, os.X_OK):
        return [str(script)]
    return [sys.executable, '-m', f'pneumatic_rig.nodes.{name}']


class NodeProcesses:
    """Rig nodes as child processes; stopped by PID (SIGINT, then SIGTERM, then SIGKILL).

    One process per node of ``names`` (its console script, as ``ros2 run`` starts it, with
    ``-r __ns:=<namespace>``), or, with ``groups`` (``{label: ['controller@/rig1', ...]}``),
    one process per group running those nodes on one executor (:func:`compose_main`; the
    params file keyed by fully qualified node names). ``procs``, ``logs`` and
    ``commands`` are keyed by node name or group label; :meth:`kill` and :meth:`start`
    end and restart one of them (restart tests).
    """

    def __init__(
        self,
        params_file: Path,
        *,
        namespace: str,
        env: dict[str, str],
        log_dir: Path,
        names: tuple[str, ...] = NODE_NAMES,
        extra_args: list[str] | None = None,
        groups: Mapping[str, list[str]] | None = None,
    ) -> None:
        self.procs: dict[str, subprocess.Popen[bytes]] = {}
        self.logs: dict[str, Path] = {}
        self.commands: dict[str, list[str]] = {}
        self.env = env
        log_dir.mkdir(parents=True, exist_ok=True)
        ns = tp.normalize_namespace(namespace)
        ros_args = ['--ros-args', '--params-file', str(params_file)]
        if groups is not None:
            for label, members in groups.items():
                self.commands[label] = (
                    [sys.executable, '-m', 'pneumatic_rig.runtime.graph_runner', *members]
                    + ros_args
                    + list(extra_args or [])
                )
        else:
            for name in names:
                self.commands[name] = (
                    node_command(name)
                    + ros_args
                    + (['-r', f'__ns:={ns}'] if ns else [])
                    + list(extra_args or [])
                )
        for label in self.commands:
            self.logs[label] = log_dir / f'{label}.log'
        try:
            for label in self.commands:
                self.start(label)
        except BaseException:
            self.stop()
            raise

    def start(self, label: str) -> subprocess.Popen[bytes]:
        """(Re)start the process ``label`` (its log is appended to)."""
        old = self.procs.get(label)
        if old is not None and old.poll() is None:
            raise RuntimeError(f'{label} is still running (pid {old.pid})')
        with self.logs[label].open('ab') as handle:
            proc = subprocess.Popen(
                self.commands[label],
                stdout=handle,
                stderr=subprocess.STDOUT,
                env=self.env,
                stdin=subprocess.DEVNULL,
            )
        self.procs[label] = proc
        return proc

    def kill(self, label: str, sig: int = signal.SIGKILL, timeout_s: float = 5.0) -> int | None:
        """Send ``sig`` to the process ``label`` (by its PID) and wait for it; its exit code."""
        proc = self.procs[label]
        if proc.poll() is None:
            try:
                os.kill(proc.pid, sig)
            except ProcessLookupError:
                pass
            try:
                proc.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                pass
        return proc.poll()

    def check_alive(self, *, skip: tuple[str, ...] = ()) -> None:
        """Raise with the log's tail if a child (other than those in ``skip``) has exited."""
        for name, proc in self.procs.items():
            if name in skip:
                continue
            code = proc.poll()
            if code is not None:
                tail = self.logs[name].read_text(errors='replace')[-2000:]
                raise RuntimeError(f'{name} exited with code {code}:\n{tail}')

    def stop(self, timeout_s: float = 30.0) -> dict[str, int | None]:
        """SIGINT every child, wait; SIGTERM the stragglers, wait; SIGKILL what is left."""
        for sig, wait_s in (
            (signal.SIGINT, timeout_s),
            (signal.SIGTERM, 2.0),
            (signal.SIGKILL, 2.0),
        ):
            alive = [p for p in self.procs.values() if p.poll() is None]
            if not alive:
                break
            for proc in alive:
                try:
                    os.kill(proc.pid, sig)
                except ProcessLookupError:
                    pass
            deadline = time.monotonic() + wait_s
            for proc in alive:
                try:
                    proc.wait(timeout=max(0.0, deadline - time.monotonic()))
                except subprocess.TimeoutExpired:
                    pass
        return {name: proc.poll() for name, proc in self.procs.items()}


def _run_processes(
    scenario: Scenario,
    nodes: dict[str, dict[str, Any]],
    bag: Path,
    out_dir: Path,
    *,
    namespace: str,
    domain_id: int | None,
    progress: bool,
    startup_timeout_s: float,
) -> None:
    import rclpy
    from rclpy.context import Context
    from rclpy.node import Node
    from rclpy.signals import SignalHandlerOptions

    from pneumatic_rig.nodes.common import make_executor, reduce_timer_slack
    from pneumatic_rig.runtime.recorder import Recorder

    reduce_timer_slack()
    env = loopback_environment()
    domain = _domain(domain_id)
    env['ROS_DOMAIN_ID'] = str(domain)
    log_dir = out_dir / 'logs'
    context = Context()
    rclpy.init(context=context, domain_id=domain, signal_handler_options=SignalHandlerOptions.NO)
    listener = None
    recorder = None
    children = None
    with tempfile.TemporaryDirectory(prefix='pneumatic_rig_') as tmp:
        params = write_params_file(Path(tmp) / 'params.yaml', nodes, namespace=namespace)
        stats_dir = Path(tmp) / 'stats'
        env['PNEUMATIC_RIG_STATS_DIR'] = str(stats_dir)
        try:
            listener = Node('pneumatic_rig_recorder', context=context)
            recorder = Recorder(
                listener, bag, namespace=namespace, custom_data=_custom_data(scenario)
            )
            ex = make_executor('events', context=context)
            ex.add_node(listener)
            children = NodeProcesses(params, namespace=namespace, env=env, log_dir=log_dir)
            ns = tp.normalize_namespace(namespace)
            wanted = [
                tp.resolve(t, ns)
                for t in ('encoder/position', 'valve_a/duty_cycle', 'valve_a/gate', 'setpoint')
            ]
            deadline = time.monotonic() + startup_timeout_s
            while not all(listener.count_publishers(topic) >= 1 for topic in wanted):
                children.check_alive()
                if time.monotonic() > deadline:
                    raise RuntimeError(
                        f'the nodes did not come up within {startup_timeout_s} s '
                        f'(logs in {log_dir})'
                    )
                ex.spin_once(timeout_sec=0.05)
            update, close = _progress(progress, scenario.duration_s, scenario.name)
            start = time.monotonic()
            try:
                while (elapsed := time.monotonic() - start) < scenario.duration_s:
                    ex.spin_once(timeout_sec=0.05)
                    if update is not None:
                        update(elapsed)
                    if int(elapsed * 4) != int((elapsed - 0.05) * 4):
                        children.check_alive()
            finally:
                close()
            ex.shutdown()
        finally:
            if children is not None:
                children.stop()
            if recorder is not None:
                events = [
                    e
                    for stats in read_stats(stats_dir)
                    if 'fault_events' in stats
                    for e in stats['fault_events']
                ]
                if events:
                    recorder.set_custom_data(CUSTOM_FAULT_EVENTS, fault_events_json(events))
                recorder.close()
            if listener is not None:
                listener.destroy_node()
            rclpy.try_shutdown(context=context)


def read_stats(directory: Path) -> list[dict[str, Any]]:
    """The statistics the nodes wrote at exit into ``directory`` (``$PNEUMATIC_RIG_STATS_DIR``)."""
    out = []
    for path in sorted(Path(directory).glob('*.json')) if Path(directory).is_dir() else []:
        try:
            out.append(json.loads(path.read_text(encoding='utf-8')))
        except (OSError, ValueError):
            continue
    return out


# ---------------------------------------------------------------------- several nodes, one process


def compose_main(argv: list[str] | None = None) -> int:
    """``NODE@NAMESPACE ... --ros-args ...``: several rig nodes in one process on one executor.

    As ``ros2 run`` starts one node, but several (the many-rig benchmarks put every
    controller in one process): each ``NODE`` (plant_simulator, valve_driver, controller,
    reference) under its ``NAMESPACE``; the ``--ros-args`` (a ``--params-file`` keyed by
    fully qualified node names) apply to all. Exit status 2 with one FATAL line for an
    unusable parameter file or parameter; statistics of every node at exit as the single
    nodes write them (``$PNEUMATIC_RIG_STATS_DIR``).
    """
    import rclpy
    from pneumatic_rig_model.errors import ConfigError
    from rclpy.signals import SignalHandlerOptions

    from pneumatic_rig.nodes.common import (
        install_reset_handler,
        linger_if_counted,
        params_file_error,
        reduce_timer_slack,
        spin_nodes,
        write_stats,
    )

    # before the slow imports: a benchmark's SIGUSR1 must not end the process
    install_reset_handler()
    from pneumatic_rig.nodes.controller import Controller
    from pneumatic_rig.nodes.plant_simulator import PlantSimulator
    from pneumatic_rig.nodes.reference import Reference
    from pneumatic_rig.nodes.valve_driver import ValveDriver

    classes = {
        'plant_simulator': PlantSimulator,
        'valve_driver': ValveDriver,
        'controller': Controller,
        'reference': Reference,
    }

    argv = list(sys.argv[1:] if argv is None else argv)
    split = argv.index('--ros-args') if '--ros-args' in argv else len(argv)
    members, ros_args = argv[:split], argv[split:]
    logger = rclpy.logging.get_logger('graph_runner')
    specs = []
    for member in members:
        name, _, namespace = member.partition('@')
        if name not in classes:
            logger.fatal(f'cannot start: {member}: unknown node (known: {", ".join(classes)})')
            return 2
        specs.append((name, tp.normalize_namespace(namespace) or '/'))
    if not specs:
        logger.fatal('cannot start: no NODE@NAMESPACE given')
        return 2
    reduce_timer_slack()
    problem = params_file_error(['prog', *ros_args])
    if problem is not None:
        logger.fatal(f'cannot start: {problem}')
        return 2
    try:
        rclpy.init(
            args=['graph_runner', *ros_args], signal_handler_options=SignalHandlerOptions.NO
        )
    except Exception as error:  # noqa: BLE001 - rclpy's RCLError
        logger.fatal(f'cannot start: {str(error).splitlines()[0]}')
        return 2
    made: list[Any] = []
    try:
        for name, namespace in specs:
            made.append(classes[name](namespace=namespace))
        spin_nodes(made)
    except ConfigError as error:
        logger.fatal(f'cannot start: {error}')
        return 2
    except KeyboardInterrupt:
        pass
    finally:
        for node in made:  # before the linger: the statistics windows end with the spinning
            write_stats(node)
        linger_if_counted(made)
        for node in made:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    raise SystemExit(compose_main())
