"""Rig nodes as separate processes, as ``ros2 run`` starts them, and one run of them.

:class:`NodeProcesses` starts and stops node processes by PID; :func:`run_processes` runs a
scenario with them on the wall clock and records it (``pneumatic-rig run`` without
``--in-process``, and the harness's ``execution='processes'``). ``python -m
pneumatic_rig.runtime.processes NODE@NAMESPACE ... --ros-args --params-file F`` runs several
rig nodes in one process on one executor (:func:`compose_main`; a params file keyed by the
fully qualified node names, as
:func:`~pneumatic_rig.configuration.params_file.write_node_params_file` writes).
"""

from __future__ import annotations

import json
import os
import select
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pneumatic_rig.analysis import topics as tp
from pneumatic_rig.configuration.rig_file import NODE_NAMES
from pneumatic_rig.runtime.environment import loopback_environment
from pneumatic_rig.runtime.run_errors import RigRunError, foreign_rig_error

__all__ = [
    'NodeProcesses',
    'ProcessRun',
    'RigRunError',
    'compose_main',
    'loop_endpoints',
    'node_command',
    'read_stats',
    'refused_publishers',
    'run_processes',
]


def node_command(name: str) -> list[str]:
    """How to start node ``name`` as ``ros2 run`` would: its console script, else ``python -m``."""
    script = Path(sys.executable).parent / name
    if script.is_file() and os.access(script, os.X_OK):
        return [str(script)]
    return [sys.executable, '-m', f'pneumatic_rig.nodes.{name}']


class NodeProcesses:
    """Rig nodes as child processes; stopped by PID, one at a time (:meth:`stop`).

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
        # per process, the read end of the pipe whose write end it closes once its middleware
        # is shut down (nodes.common.announce_stopped; at its exit anyway)
        self._stopped: dict[str, int] = {}
        self.logs: dict[str, Path] = {}
        self.commands: dict[str, list[str]] = {}
        self.env = env
        log_dir.mkdir(parents=True, exist_ok=True)
        ns = tp.normalize_namespace(namespace)
        ros_args = ['--ros-args', '--params-file', str(params_file)]
        if groups is not None:
            for label, members in groups.items():
                self.commands[label] = (
                    [sys.executable, '-m', 'pneumatic_rig.runtime.processes', *members]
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
        from pneumatic_rig.nodes.common import STOPPED_FD_ENV

        old = self.procs.get(label)
        if old is not None and old.poll() is None:
            raise RuntimeError(f'{label} is still running (pid {old.pid})')
        self._close_stopped(label)
        read_fd, write_fd = os.pipe()
        try:
            with self.logs[label].open('ab') as handle:
                proc = subprocess.Popen(
                    self.commands[label],
                    stdout=handle,
                    stderr=subprocess.STDOUT,
                    env={**self.env, STOPPED_FD_ENV: str(write_fd)},
                    stdin=subprocess.DEVNULL,
                    pass_fds=(write_fd,),
                )
        except BaseException:
            os.close(read_fd)
            raise
        finally:
            os.close(write_fd)
        self._stopped[label] = read_fd
        self.procs[label] = proc
        return proc

    def _close_stopped(self, label: str) -> None:
        fd = self._stopped.pop(label, None)
        if fd is not None:
            os.close(fd)

    def kill(self, label: str, sig: int = signal.SIGKILL, timeout_s: float = 5.0) -> int | None:
        """Send ``sig`` to the process ``label`` (by its PID) and wait for it; its exit code."""
        proc = self.procs[label]
        if proc.poll() is None:
            _send(proc, sig)
            _wait_for_exit([proc], timeout_s, None)
        return proc.poll()

    def check_alive(self, *, skip: tuple[str, ...] = ()) -> None:
        """Raise with the log's tail if a child (other than those in ``skip``) has exited."""
        for name, proc in self.procs.items():
            if name in skip:
                continue
            code = proc.poll()
            if code is not None:
                tail = self.logs[name].read_text(errors='replace')[-2000:]
                log = self.logs[name]
                raise RigRunError(f'{name} exited with code {code} (log: {log})\n{tail}')

    def stop(
        self, timeout_s: float = 30.0, *, while_waiting: Callable[[], object] | None = None
    ) -> dict[str, int | None]:
        """SIGINT the children one at a time, each once the one before has shut its
        middleware down (it says so, :func:`~pneumatic_rig.nodes.common.announce_stopped`) or
        exited, at most ``timeout_s`` [s] each; wait ``timeout_s`` for their exits; then
        SIGTERM the stragglers, wait 2 s; SIGKILL what is left. Their exit codes (None: still
        running). ``while_waiting``: called in the waits (the soak's recorder takes its
        messages), else the waits sleep.

        One at a time, because Fast DDS 2.14.5 (the one Jazzy's PyPI wheels carry) deadlocks
        a participant's destruction when a discovery callback about a peer is running then:
        rmw_fastrtps' ``destroy_participant`` calls ``DomainParticipant::set_listener(nullptr)``
        with no time limit, the wheel's build turns that limit into an overflowed deadline,
        ``pthread_cond_timedwait`` refuses it (EINVAL) without releasing the participant's
        listener mutex, and the callback waits for that mutex forever (gdb's stacks: the main
        thread spinning in ``set_listener`` under ``rcl_node_fini``, a receive thread in
        ``onReaderDiscovery`` on the mutex). Such callbacks come from peers that change: four
        nodes stopped together tell each other their endpoints' removal while they destroy
        their participants. Measured: 2 stops in 338 of four small rclpy processes at once
        left one hung (0 in 93 stopped in turn: too few to show a rate). A node of ours that
        hangs so ends after :data:`~pneumatic_rig.nodes.common.SHUTDOWN_GRACE_S` with exit
        status 1.
        """
        for label, proc in self.procs.items():
            if proc.poll() is None:
                _send(proc, signal.SIGINT)
                self._wait_until_stopped(label, timeout_s, while_waiting)
        _wait_for_exit(list(self.procs.values()), timeout_s, while_waiting)
        for sig in (signal.SIGTERM, signal.SIGKILL):
            alive = [p for p in self.procs.values() if p.poll() is None]
            if not alive:
                break
            for proc in alive:
                _send(proc, sig)
            _wait_for_exit(alive, 2.0, while_waiting)
        for label in list(self._stopped):
            if self.procs[label].poll() is not None:
                self._close_stopped(label)
        return {name: proc.poll() for name, proc in self.procs.items()}

    def _wait_until_stopped(
        self, label: str, timeout_s: float, while_waiting: Callable[[], object] | None
    ) -> None:
        """Until ``label``'s pipe reaches its end (the node closed it, or exited) or
        ``timeout_s`` [s] passed."""
        fd, proc = self._stopped[label], self.procs[label]
        deadline = time.monotonic() + timeout_s
        while proc.poll() is None and (left := deadline - time.monotonic()) > 0:
            wait_s = 0.0 if while_waiting is not None else min(left, 0.05)
            if select.select([fd], [], [], wait_s)[0] and not os.read(fd, 64):
                return
            if while_waiting is not None and not while_waiting():
                time.sleep(0.0005)


def _send(proc: subprocess.Popen[bytes], sig: int) -> None:
    """``sig`` to ``proc`` by its PID (gone already: nothing)."""
    try:
        os.kill(proc.pid, sig)
    except ProcessLookupError:
        pass


def _wait_for_exit(
    procs: list[subprocess.Popen[bytes]],
    timeout_s: float,
    while_waiting: Callable[[], object] | None,
) -> None:
    """Until every one of ``procs`` has exited or ``timeout_s`` [s] passed; ``while_waiting``
    called meanwhile (a falsy result: a short sleep), else a blocking wait."""
    deadline = time.monotonic() + timeout_s
    for proc in procs:
        while proc.poll() is None and (left := deadline - time.monotonic()) > 0:
            if while_waiting is None:
                try:
                    proc.wait(timeout=left)
                except subprocess.TimeoutExpired:
                    pass
            elif not while_waiting():
                time.sleep(0.0005)


#: The node name in the graph of an endpoint whose participant's node names are not known yet
NODE_NAME_UNKNOWN = '_NODE_NAME_UNKNOWN_'
#: The nodes :func:`run_processes` starts with ``wait_for_start`` (they hold until the start).
START_WAITERS = ('plant_simulator', 'reference')


def loop_endpoints(mode: str = 'position') -> tuple[tuple[str, int, int], ...]:
    """The loop's topics (relative) with the publishers and subscriptions a run waits for
    before it starts: each consumer of the loop and the recorder. The controller reads what
    :func:`~pneumatic_rig.configuration.node_parameters.controller_input_topics` says for its
    ``mode`` (an external controller is expected to read the same); ``start``: the plant and
    the reference, the run's own publisher of it not counted."""
    from pneumatic_rig.configuration.node_parameters import (
        CHANNEL_TOPICS,
        controller_input_topics,
    )

    read = controller_input_topics(mode)
    return (
        ('setpoint', 1, 2),
        *((topic, 1, 2 if topic in read else 1) for topic in CHANNEL_TOPICS.values()),
        ('valve_a/duty_cycle', 1, 2),
        ('valve_b/duty_cycle', 1, 2),
        ('valve_a/gate', 1, 2),
        ('valve_b/gate', 1, 2),
        (tp.START.name, 0, len(START_WAITERS)),
    )


#: t = 0 is this far ahead of the start's publication [s]: the start reaches every node first
#: (its writer matched by every reader: 1 ms measured, once 126 ms, probably a resend).
START_LEAD_S = 0.5
#: A run fails when no setpoint or duty command was recorded this long after its start [s].
FIRST_COMMAND_S = 2.0
#: The start waits for the inputs of nodes whose status comes at least this often [s] (a node
#: with a longer ``diagnostics_period_s``, or 0, is not waited for: it would hold the start).
STATUS_WAIT_MAX_PERIOD_S = 5.0


@dataclass
class ProcessRun:
    """What :func:`run_processes` measured: wall times [s] and the plant's applied faults."""

    setup_s: float
    run_s: float
    fault_events: list[dict[str, Any]] = field(default_factory=list)


def refused_publishers(graph: Any, topic: str, node_name: str) -> list[str]:
    """Why ``node_name``'s subscriptions to ``topic`` refuse every publisher of it in the graph
    of ``graph`` (an rclpy node), one reason per publisher (``rclpy.qos.qos_check_compatible``,
    e.g. ``'/my_controller: ERROR: Best effort publisher and reliable subscription'``).

    Empty (nothing to tell yet) if the graph lists no such subscription or no publisher, a
    publisher that one of them accepts (still to be matched), or one whose node it does not
    name yet (``_NODE_NAME_UNKNOWN_``: Fast DDS can list an endpoint before its participant's
    node names). ``node_name`` as a status names it: ``'<namespace>/<name>'`` without the
    leading slash.
    """
    from rclpy.qos import QoSCompatibility, qos_check_compatible

    def full_name(info: Any) -> str:
        return f'{info.node_namespace.rstrip("/")}/{info.node_name}'

    subscriptions = [
        info.qos_profile
        for info in graph.get_subscriptions_info_by_topic(topic)
        if full_name(info).lstrip('/') == node_name
    ]
    publishers = graph.get_publishers_info_by_topic(topic)
    if not subscriptions or any(p.node_name == NODE_NAME_UNKNOWN for p in publishers):
        return []
    reasons = []
    for publisher in publishers:
        checks = [qos_check_compatible(publisher.qos_profile, qos) for qos in subscriptions]
        if any(compatibility != QoSCompatibility.ERROR for compatibility, _ in checks):
            return []  # accepted by one of them: it will match
        reasons.append(f'{full_name(publisher)}: {checks[0][1].rstrip(";")}')
    return reasons


def run_processes(
    nodes: Mapping[str, Mapping[str, Any]],
    bag: Path,
    *,
    duration_s: float,
    log_dir: Path,
    domain_id: int,
    namespace: str = '',
    controller: Any = None,
    custom_data: Mapping[str, str] | None = None,
    strict: bool = False,
    progress: bool = False,
    label: str = 'run',
    startup_timeout_s: float = 60.0,
    expect_commands: bool = True,
) -> ProcessRun:
    """Run the rig's nodes as processes for ``duration_s`` [s] of wall clock, recorded in ``bag``.

    ``nodes``: the flat parameters of the four nodes. ``controller``: None (ours, as a
    process), an executable as an argument list (started as ``ros2 run`` would start it,
    with a params file of its own keyed ``/**`` and the rig's namespace), or an rclpy node
    factory (called with ``context``, ``namespace``, ``parameter_overrides``; it runs in this
    process beside the recorder). ``expect_commands``: the run fails if no duty command arrived
    :data:`FIRST_COMMAND_S` after the start (``False``: a silent controller's test waits
    for the setpoint only). ``strict``: a callback error in one of our nodes ends its process,
    so the run fails with its traceback (:mod:`pneumatic_rig.nodes.callback_guard`).

    The run starts as an operator starts an experiment on a powered rig: every node is
    started with ``wait_for_start`` (the plant holds its initial state, the reference
    publishes nothing, so the controller commands nothing); once the recorder sees every
    topic of the loop with its publisher and all its subscriptions (:func:`loop_endpoints`)
    and every node of ours reports on ``/diagnostics`` a publisher matched to each of its
    inputs (:func:`~pneumatic_rig.nodes.diagnostics.inputs_without_publisher`: two nodes
    that Fast DDS connects seconds after the others show in no graph; a node whose
    ``diagnostics_period_s`` is 0 or above :data:`STATUS_WAIT_MAX_PERIOD_S` is not waited for;
    one whose publishers all offer a QoS it refuses fails the start at once,
    :func:`refused_publishers`),
    the run's ``start`` (latched) is published with t = 0 :data:`START_LEAD_S` ahead, and the
    bag holds exactly ``[t0, t0 + duration_s]`` of log time. Node logs go to
    ``log_dir/<node>.log``. The plant's applied faults reach the bag's metadata through its
    ``fault_events`` topic (:class:`~pneumatic_rig.runtime.recorder.Recorder`).
    """
    import tempfile

    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.context import Context
    from rclpy.node import Node
    from rclpy.signals import SignalHandlerOptions
    from std_msgs.msg import Header

    from pneumatic_rig.configuration.node_parameters import CONTROLLER_MODE, DIAGNOSTICS_PERIOD
    from pneumatic_rig.configuration.params_file import write_node_params_file, write_params_file
    from pneumatic_rig.nodes.callback_guard import STRICT_ENV
    from pneumatic_rig.nodes.common import fast_now_ns, make_executor, reduce_timer_slack, stamp
    from pneumatic_rig.nodes.diagnostics import DIAGNOSTICS_TOPIC, INPUTS_WITHOUT_PUBLISHER
    from pneumatic_rig.nodes.qos import latched_qos, rig_qos
    from pneumatic_rig.runtime.lockstep import parameter_overrides
    from pneumatic_rig.runtime.progress import progress_bar
    from pneumatic_rig.runtime.recorder import Recorder

    start = time.perf_counter()
    reduce_timer_slack()
    env = loopback_environment()
    env['ROS_DOMAIN_ID'] = str(domain_id)
    if strict:
        env[STRICT_ENV] = '1'
    ns = tp.normalize_namespace(namespace)
    executable = isinstance(controller, (list, tuple))
    ours = controller is None
    names = (
        ('plant_simulator', 'valve_driver') + (('controller',) if ours else ()) + ('reference',)
    )
    waiting = {'wait_for_start': True}
    context = Context()
    rclpy.init(
        context=context, domain_id=domain_id, signal_handler_options=SignalHandlerOptions.NO
    )
    made: list[Any] = []
    recorder = children = external = None
    result = ProcessRun(setup_s=0.0, run_s=0.0)
    try:
        with tempfile.TemporaryDirectory(prefix='pneumatic_rig_') as tmp:
            params = write_params_file(
                Path(tmp) / 'params.yaml',
                {n: {**nodes[n], **(waiting if n in START_WAITERS else {})} for n in names},
                namespace=ns,
            )
            listener = Node('pneumatic_rig_recorder', context=context)
            made.append(listener)
            recorder = Recorder(
                listener, bag, namespace=ns, custom_data=dict(custom_data or {}), qos_depth=1000
            )
            recorder.window[1] = -1  # nothing is written before the start
            start_publisher = listener.create_publisher(
                Header, tp.resolve(tp.START.name, ns), latched_qos()
            )
            # each node's own view of its inputs: '<ns>/<node>' -> the topics it has no
            # publisher of ('none'), from its latest status
            reporting = {
                f'{ns}/{n}'.lstrip('/')
                for n in names
                if 0.0
                < nodes[n].get(DIAGNOSTICS_PERIOD.name, DIAGNOSTICS_PERIOD.default)
                <= STATUS_WAIT_MAX_PERIOD_S
            }
            without_publisher: dict[str, str] = {}

            def on_diagnostics(array: DiagnosticArray) -> None:
                for status in array.status:
                    node_name = status.name.partition(': ')[0]
                    if node_name in reporting:
                        without_publisher[node_name] = next(
                            (v.value for v in status.values if v.key == INPUTS_WITHOUT_PUBLISHER),
                            'none',
                        )

            listener.create_subscription(
                DiagnosticArray, DIAGNOSTICS_TOPIC, on_diagnostics, rig_qos(100)
            )
            if not ours and not executable:
                made.append(
                    controller(
                        context=context,
                        namespace=ns or '/',
                        parameter_overrides=parameter_overrides(
                            nodes['controller'], use_sim_time=False
                        ),
                    )
                )
            executor = make_executor('events', context=context)
            for node in made:
                executor.add_node(node)
            children = NodeProcesses(params, namespace=ns, env=env, log_dir=log_dir, names=names)
            if executable:
                # its own file, keyed /** : whatever its node is named, it gets the controller's
                # parameters (a node ignores those it does not declare)
                own = write_node_params_file(
                    Path(tmp) / 'controller_params.yaml', {'/**': nodes['controller']}
                )
                args = [str(a) for a in controller] + ['--ros-args', '--params-file', str(own)]
                if ns:
                    args += ['-r', f'__ns:={ns}']
                with (log_dir / 'controller.log').open('wb') as handle:
                    external = subprocess.Popen(
                        args,
                        stdout=handle,
                        stderr=subprocess.STDOUT,
                        env=env,
                        stdin=subprocess.DEVNULL,
                    )

            def check_alive() -> None:
                children.check_alive()
                if external is not None and external.poll() is not None:
                    raise RigRunError(
                        f'the controller exited with code {external.returncode} '
                        f'(log: {log_dir / "controller.log"})'
                    )

            def spin_until(
                done: Callable[[], bool],
                deadline: float,
                missing: Callable[[], str],
                check: Callable[[], None] = lambda: None,
            ) -> None:
                while not done():
                    check_alive()
                    check()
                    if time.monotonic() > deadline:
                        raise RigRunError(f'{missing()} (logs in {log_dir})')
                    executor.spin_once(timeout_sec=0.05)

            endpoints = [
                (tp.resolve(topic, ns), publishers, subscriptions)
                for topic, publishers, subscriptions in loop_endpoints(
                    nodes['controller'].get(CONTROLLER_MODE.name, CONTROLLER_MODE.default)
                )
            ]

            def unmatched() -> list[str]:
                missing = [
                    f'{topic} ({listener.count_publishers(topic)} of {pubs} publishers, '
                    f'{listener.count_subscribers(topic)} of {subs} subscriptions)'
                    for topic, pubs, subs in endpoints
                    if listener.count_publishers(topic) < pubs
                    or listener.count_subscribers(topic) < subs
                ]
                # the graph lists an endpoint before the readers and writers have matched, and
                # a start published then reaches that node only when they match (0.34 and
                # 0.42 s after its publication once: after the lead, the plant began late): the
                # recorder's own readers and the start's writer count what has matched
                missing += [
                    f'{topic} (the recorder matched {writers} of {pubs} publishers)'
                    for topic, pubs, _ in endpoints
                    if topic in recorder.topics
                    and (writers := recorder.topics[topic].subscription.get_publisher_count())
                    < pubs
                ]
                matched = start_publisher.get_subscription_count()
                if matched < len(START_WAITERS):
                    missing.append(
                        f'{start_publisher.topic_name} (matched by {matched} of '
                        f'{len(START_WAITERS)} readers)'
                    )
                # what no graph shows: two nodes that have not connected (Fast DDS found a
                # pair seconds after the rest in about 1 run in 10), or a publisher whose QoS
                # a node refuses
                missing += [
                    f'{node_name} (no status on {DIAGNOSTICS_TOPIC} yet)'
                    for node_name in sorted(reporting - without_publisher.keys())
                ]
                for node_name, inputs in sorted(without_publisher.items()):
                    if inputs != 'none':
                        listed = [
                            f'{topic} (its publisher is in the graph: an incompatible QoS? '
                            f'ros2 topic info -v {topic} shows both sides)'
                            if listener.count_publishers(topic)
                            else topic
                            for topic in inputs.split(', ')
                        ]
                        missing.append(f'{node_name} has no publisher of {", ".join(listed)}')
                return missing

            def check_no_refused_publisher() -> None:
                """A node of ours that hears no publisher of an input whose every publisher in
                the graph offers a QoS its subscription refuses (a best-effort controller for
                the reliable valve driver): it never will, so the start fails now."""
                refused = []
                for node_name, inputs in sorted(without_publisher.items()):
                    for topic in inputs.split(', ') if inputs != 'none' else ():
                        reasons = refused_publishers(listener, topic, node_name)
                        if reasons:
                            refused.append(f'{node_name} on {topic}: {"; ".join(reasons)}')
                if refused:
                    raise RigRunError(
                        'a node refuses the QoS of its publishers (no message will reach it; '
                        f'the rig topics: docs/RECORDING.md): {", ".join(refused)} '
                        f'(logs in {log_dir})'
                    )

            def check_no_foreign_rig() -> None:
                """More publishers on a loop topic than this rig has: another rig (a run
                beside this one, nodes a killed run left) would mix its messages into ours."""
                extra = {
                    topic: (n, pubs)
                    for topic, pubs, _ in endpoints
                    if pubs and (n := listener.count_publishers(topic)) > pubs
                }
                if extra:
                    raise foreign_rig_error(
                        listener.context.get_domain_id(), extra, f'logs in {log_dir}'
                    )

            spin_until(
                lambda: not unmatched(),
                time.monotonic() + startup_timeout_s,
                lambda: (
                    f'the rig did not come up within {startup_timeout_s} s: not matched: '
                    + ', '.join(unmatched())
                ),
                check_no_refused_publisher,
            )
            check_no_foreign_rig()
            now_ns = fast_now_ns(listener.get_clock())
            t0_ns = now_ns() + round(START_LEAD_S * 1e9)
            end_ns = t0_ns + round(duration_s * 1e9)
            recorder.window[:] = [t0_ns, end_ns]
            message = Header()
            stamp(message.stamp, t0_ns)
            start_publisher.publish(message)
            result.setup_s = time.perf_counter() - start
            spin_until(lambda: now_ns() >= t0_ns, time.monotonic() + 10.0, lambda: 'no start')
            # the first messages a run waits for (a silent controller's test: the setpoint only)
            first = [
                tp.resolve(t, ns)
                for t in ('setpoint', 'valve_a/duty_cycle')[: 2 if expect_commands else 1]
            ]
            t_run = time.monotonic()
            with progress_bar(duration_s, label, enabled=progress) as bar:
                while (t_ns := now_ns()) < end_ns:
                    executor.spin_once(timeout_sec=0.05)
                    elapsed = (t_ns - t0_ns) * 1e-9
                    bar.update(elapsed)
                    if int(elapsed * 4) != int((elapsed - 0.05) * 4):
                        check_alive()
                        check_no_foreign_rig()
                        silent = [t for t in first if not recorder.counts.get(t, 0)]
                        if elapsed > FIRST_COMMAND_S and silent:
                            raise RigRunError(
                                f'no message on {", ".join(silent)} {FIRST_COMMAND_S} s after '
                                f'the start (logs in {log_dir}; on a loaded machine the nodes '
                                'may find each other late: a lockstep run, run --in-process or '
                                "the harness's execution='lockstep', runs in sim time)"
                            )
                # what was sent before the end and is still on its way (stamped samples are
                # kept by their stamp: the recorder's window)
                drain_until = time.monotonic() + 0.5
                while time.monotonic() < drain_until:
                    executor.spin_once(timeout_sec=0.05)
            result.run_s = time.monotonic() - t_run
            executor.shutdown()
            if external is not None and external.poll() is None:
                # stopped alone, before ours (why: NodeProcesses.stop)
                _send(external, signal.SIGINT)
                _wait_for_exit([external], 30.0, None)
            children.stop()
            result.fault_events = list(recorder.fault_events)
    finally:
        if external is not None and external.poll() is None:
            external.terminate()
            try:
                external.wait(timeout=5.0)
            except subprocess.TimeoutExpired:
                external.kill()
                external.wait()
        if children is not None:
            children.stop()
        if recorder is not None:
            recorder.close()
        for node in made:
            node.destroy_node()
        rclpy.try_shutdown(context=context)
    return result


def read_stats(directory: Path) -> list[dict[str, Any]]:
    """The statistics the nodes wrote at exit into ``directory`` (``$PNEUMATIC_RIG_STATS_DIR``)."""
    out = []
    for path in sorted(Path(directory).glob('*.json')) if Path(directory).is_dir() else []:
        try:
            out.append(json.loads(path.read_text(encoding='utf-8')))
        except (OSError, ValueError):
            continue
    return out


def compose_main(argv: list[str] | None = None) -> int:
    """``NODE@NAMESPACE ... --ros-args ...``: several rig nodes in one process on one executor.

    As ``ros2 run`` starts one node, but several (the many-rig benchmarks put every
    controller in one process): each ``NODE`` (plant_simulator, valve_driver, controller,
    reference) under its ``NAMESPACE``; the ``--ros-args`` (a ``--params-file`` keyed by
    fully qualified node names) apply to all. Exit status 2 with one FATAL line for an
    unusable parameter file or parameter; statistics of every node at exit as the single
    nodes write them (``$PNEUMATIC_RIG_STATS_DIR``); exit status 1 when the middleware's
    shutdown hangs (as :func:`~pneumatic_rig.nodes.common.run_node`).
    """
    from pneumatic_rig.nodes.node_statistics import install_reset_handler, write_and_linger

    install_reset_handler()  # before the slow imports: a benchmark's SIGUSR1 must not end it
    import rclpy
    from pneumatic_rig_model.errors import ConfigError
    from rclpy.signals import SignalHandlerOptions

    from pneumatic_rig.nodes.common import (
        announce_stopped,
        params_file_error,
        reduce_timer_slack,
        shutdown_deadline,
        spin_nodes,
    )
    from pneumatic_rig.nodes.registry import NODE_CLASSES as classes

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
        write_and_linger(made)  # the statistics windows end with the spinning
        with shutdown_deadline():  # a middleware shutdown that hangs: stacks, exit status 1
            for node in made:
                node.destroy_node()
            rclpy.try_shutdown()
        announce_stopped()
    return 0


if __name__ == '__main__':
    raise SystemExit(compose_main())
