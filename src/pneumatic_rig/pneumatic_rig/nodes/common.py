"""Small helpers shared by the rig nodes: the executor of ``main()``, stamps, timer slack.

The statistics for benchmarks are :mod:`~pneumatic_rig.nodes.node_statistics`'s; its
:func:`install_reset_handler`, :func:`write_stats` and :func:`linger_if_counted` are
importable from here too.
"""

from __future__ import annotations

import contextlib
import ctypes
import faulthandler
import math
import os
import signal
import sys
import threading
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any

import rclpy
from builtin_interfaces.msg import Time

from .node_statistics import (
    install_reset_handler,
    linger_if_counted,
    reset_if_requested,
    write_and_linger,
    write_stats,
)

__all__ = [
    'SHUTDOWN_GRACE_S',
    'STOPPED_FD_ENV',
    'ParameterRule',
    'StartupInterrupted',
    'announce_stopped',
    'command_line_overrides',
    'fast_now_ns',
    'install_reset_handler',
    'interruptible_start_up',
    'linger_if_counted',
    'make_executor',
    'on_clock_reset',
    'override_not_applied',
    'parameter_rules',
    'params_file_error',
    'reduce_timer_slack',
    'reset_service',
    'run_node',
    'shutdown_deadline',
    'spin_node',
    'spin_nodes',
    'stamp',
    'stamp_ns',
    'write_stats',
]

_PR_SET_TIMERSLACK = 29


def reduce_timer_slack() -> None:
    """Ask Linux for 1 ns timer slack on this thread (default 50 us).

    rclpy executors sleep in short waits; with the default slack every empty wait costs
    about 50 us more (measured: EventsExecutor ``spin_once(0)`` on an empty queue 62 us ->
    13 us). Harmless where unsupported.
    """
    try:
        ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_TIMERSLACK, 1, 0, 0, 0)
    except (OSError, AttributeError):  # pragma: no cover - not Linux
        pass


def make_executor(kind: str | None = None, *, context: Any = None) -> Any:
    """A new executor of ``kind``: ``'events'`` (the default) or ``'single'``.

    ``'events'``: rclpy.experimental.EventsExecutor; ``'single'``: SingleThreadedExecutor.
    The default comes from ``$PNEUMATIC_RIG_EXECUTOR``.
    """
    kind = kind or os.environ.get('PNEUMATIC_RIG_EXECUTOR', 'events')
    if kind == 'single':
        from rclpy.executors import SingleThreadedExecutor

        return SingleThreadedExecutor(context=context)
    if kind == 'events':
        from rclpy.experimental import EventsExecutor

        return EventsExecutor(context=context)
    raise ValueError(f"executor must be 'events' or 'single', got {kind!r}")


def fast_now_ns(clock: Any) -> Any:
    """A function returning ``clock``'s now [ns] as an int, without building a ``Time``.

    ``Clock.now()`` costs about 5 us (a ``Time`` object per call); the nodes and the
    recorder read the clock once or more per message, so they read the clock handle
    directly (falls back to ``now()`` if rclpy's internals differ).
    """
    handle = getattr(clock, 'handle', None)
    get_now = getattr(handle, 'get_now', None)
    if get_now is None:  # pragma: no cover - other rclpy
        return lambda: clock.now().nanoseconds
    try:
        _ = get_now().nanoseconds
    except Exception:  # noqa: BLE001  pragma: no cover
        return lambda: clock.now().nanoseconds
    return lambda: get_now().nanoseconds


def stamp(target: Time, t_ns: int) -> None:
    """Write ``t_ns`` [ns] into a ``builtin_interfaces/Time`` in place."""
    sec, nanosec = divmod(t_ns, 1_000_000_000)
    target.sec = sec
    target.nanosec = nanosec


def stamp_ns(t: Time) -> int:
    return t.sec * 1_000_000_000 + t.nanosec


def spin_node(node: Any) -> None:
    """Spin ``node`` until shutdown (SIGINT/SIGTERM); see :func:`spin_nodes`."""
    spin_nodes([node])


def spin_nodes(nodes: list[Any]) -> None:
    """Spin ``nodes`` (one context) until shutdown (SIGINT/SIGTERM) on one executor.

    The timer slack is reduced first. ``spin_once`` with a timeout in a Python loop:
    ``rclpy.spin`` calls ``spin_once()`` without one, which busy-waits on the
    EventsExecutor, and ``EventsExecutor.spin()`` never returns to Python, so
    SIGINT/SIGTERM would not stop it. SIGINT and SIGTERM set a flag that ends the loop between
    callbacks (``main()`` calls ``rclpy.init`` without rclpy's signal handlers, which would
    shut the context down in the middle of a callback). SIGUSR1 (benchmarks) opens a new
    window in every node's statistics between callbacks
    (:func:`~pneumatic_rig.nodes.node_statistics.reset_if_requested`: the start-up left out of
    a measurement window).
    """
    reduce_timer_slack()
    install_reset_handler()  # done already by main(); once per process
    stop: list[int] = []

    def on_signal(signum: int, frame: Any) -> None:
        stop.append(signum)

    previous = {sig: signal.signal(sig, on_signal) for sig in (signal.SIGINT, signal.SIGTERM)}
    context = nodes[0].context
    executor = make_executor(context=context)
    for node in nodes:
        executor.add_node(node)
    try:
        while not stop and context.ok():
            executor.spin_once(timeout_sec=0.1)
            reset_if_requested(nodes)
    finally:
        for node in nodes:
            executor.remove_node(node)
        for sig, handler in previous.items():
            signal.signal(sig, handler)


# --------------------------------------------------------------------------- sim time reset


def on_clock_reset(node: Any, callback: Any) -> Any:
    """Call ``callback(new_now_ns)`` when ``node``'s ROS clock jumps backwards (sim time reset).

    rcl re-arms every timer after a backward jump (``rcl_timer`` time-jump handler: the next
    call is one period after the new time); the nodes reset their own state likewise, as if
    they had been created at the new time. The callback runs inside the ``/clock`` delivery
    (guard it: :func:`~pneumatic_rig.nodes.callback_guard.guarded`). Returns the jump handle
    (keep it alive).
    """
    from rclpy.clock import JumpThreshold
    from rclpy.duration import Duration

    clock = node.get_clock()

    def post(jump: Any) -> None:
        if jump.delta.nanoseconds < 0:
            callback(clock.now().nanoseconds)

    threshold = JumpThreshold(
        min_forward=None, min_backward=Duration(nanoseconds=-1), on_clock_change=False
    )
    return clock.create_jump_callback(threshold, post_callback=post)


def reset_service(node: Any, reset: Callable[[], str]) -> Any:
    """The service ``~/reset`` (``std_srvs/srv/Trigger``) of ``node``, answered by ``reset``.

    A call counts in ``node.callback_count``, then ``reset()`` restarts the node and returns
    the answer's message (success), which is logged as ``reset: <message>``. Returns the
    service.
    """
    from std_srvs.srv import Trigger

    def on_reset(request: Trigger.Request, response: Trigger.Response) -> Any:
        node.callback_count += 1
        response.message = reset()
        response.success = True
        node.get_logger().info(f'reset: {response.message}')
        return response

    return node.create_service(Trigger, '~/reset', on_reset)


# --------------------------------------------------------------------------- main()


def _ros_args(args: list[str]) -> list[str]:
    out: list[str] = []
    inside = False
    for arg in args:
        if arg == '--ros-args':
            inside = True
            continue
        if arg == '--':
            inside = False
            continue
        if inside:
            out.append(arg)
    return out


def params_file_error(args: list[str] | None) -> str | None:
    """One line naming the file and the problem if a ``--params-file`` of ``args`` is unusable.

    rcl reports a malformed file as an ``RCLError`` from ``rclpy.init`` after an ``[ERROR]``
    line of its own (a binary one as a traceback of this check's YAML reader), and takes
    minutes over a huge one without letting SIGINT through; checking first gives one clear
    line instead. Refused, with the ROS-less reader's words and limits
    (:mod:`pneumatic_rig.configuration.rig_file`): a file that cannot be read, is not UTF-8
    text, is larger than ``MAX_FILE_BYTES`` (1 MiB: only that much is read), is not YAML,
    holds more than ``MAX_PARAMETERS`` (10,000) parameters, or has something other than a
    mapping where the node names, ``ros__parameters`` or a rig node's parameter group
    (``pid``, ``load``, ...) go; the message says what was found (``got a list``).
    """
    ros_args = _ros_args(list(sys.argv if args is None else args))
    files = [ros_args[k + 1] for k, arg in enumerate(ros_args[:-1]) if arg == '--params-file']
    files += [arg.split('=', 1)[1] for arg in ros_args if arg.startswith('--params-file=')]
    for path in files:
        problem = _params_file_problem(path)
        if problem is not None:
            return f'{path}: {problem}'
    return None


def _params_file_problem(path: str) -> str | None:
    import yaml
    from pneumatic_rig_model.errors import ConfigError

    from pneumatic_rig.configuration import rig_file

    try:
        document = rig_file.load_yaml(rig_file.read_text_file(path))
    except ConfigError as error:
        return error.reason
    except yaml.YAMLError as error:
        line, problem = rig_file.yaml_problem(error)
        return f'not valid YAML{f" at line {line}" if line is not None else ""} ({problem})'
    if not isinstance(document, dict):
        return rig_file.expected_mapping(
            'a mapping of node names to {ros__parameters: ...}', document
        )
    count = rig_file.count_parameters(document)
    if count > rig_file.MAX_PARAMETERS:
        return rig_file.too_many_parameters(count)
    for key, section in document.items():
        if not isinstance(section, dict):
            return f'{key}: ' + rig_file.expected_mapping(
                'a mapping with ros__parameters', section
            )
        if 'ros__parameters' not in section:
            return f'{key}: expected a mapping with ros__parameters (a mapping of parameters)'
        parameters = section['ros__parameters']
        if not isinstance(parameters, dict):
            return f'{key}.ros__parameters: ' + rig_file.expected_mapping(
                'a mapping of parameters', parameters
            )
        try:
            rig_file.check_groups(
                _leaves(parameters), rig_file.section_node(str(key)), source=str(key), where=''
            )
        except ConfigError as error:
            return str(error)
    return None


def _leaves(tree: dict[Any, Any], prefix: str = '') -> dict[str, Any]:
    """A parameter tree's values by dotted name, as rcl reads them (a key is its text)."""
    flat: dict[str, Any] = {}
    for key, value in tree.items():
        if isinstance(value, dict):
            flat.update(_leaves(value, f'{prefix}{key}.'))
        else:
            flat[f'{prefix}{key}'] = value
    return flat


# --------------------------------------------------------------------------- -p overrides


@dataclass(frozen=True)
class ParameterRule:
    """One ``-p [node:]name:=value`` of the command line (its value as rcl reads it)."""

    node: str | None  # the node name before ``:``; None for a plain ``-p name:=value``
    name: str
    text: str  # the value as typed
    value: Any

    def typed(self) -> str:
        prefix = f'{self.node}:' if self.node is not None else ''
        return f'-p {prefix}{self.name}:={self.text}'


def _rules(ros_args: list[str], flags: tuple[str, ...]) -> list[str]:
    return [ros_args[k + 1] for k, arg in enumerate(ros_args[:-1]) if arg in flags]


def _split_rule(rule: str) -> tuple[str | None, str, str] | None:
    if ':=' not in rule:
        return None
    left, text = rule.split(':=', 1)
    node, _, name = left.rpartition(':')
    return (node or None), name, text


def parameter_rules(args: list[str] | None) -> list[ParameterRule]:
    """The ``-p``/``--param`` rules of ``args`` (``sys.argv`` if None) in their order.

    Each value is read as rcl reads it (:func:`pneumatic_rig.configuration.rig_file.load_yaml`:
    ``500.0`` a double, ``500`` an integer, ``[1.0, 2.0]`` a double array, ``abc`` text).
    """
    from pneumatic_rig.configuration.rig_file import load_yaml

    out = []
    for rule in _rules(_ros_args(list(sys.argv if args is None else args)), ('-p', '--param')):
        split = _split_rule(rule)
        if split is None:
            continue  # rcl refuses it in rclpy.init
        node, name, text = split
        try:
            value = load_yaml(text)
        except Exception:  # noqa: BLE001 - not YAML: rcl refuses it in rclpy.init
            continue
        out.append(ParameterRule(node, name, text, value))
    return out


def _expected_name(args: list[str] | None, node_name: str) -> tuple[str, str]:
    """The node's name and namespace after the ``-r __node:=``/``__ns:=`` remaps of ``args``."""
    name, namespace = node_name, '/'
    ros_args = _ros_args(list(sys.argv if args is None else args))
    for rule in _rules(ros_args, ('-r', '--remap')):
        split = _split_rule(rule)
        if split is None or split[0] not in (None, node_name):
            continue
        _, key, text = split
        if key in ('__node', '__name'):
            name = text
        elif key == '__ns':
            namespace = text if text.startswith('/') else '/' + text
    return name, namespace


def command_line_overrides(
    rules: list[ParameterRule], node_name: str, namespace: str
) -> dict[str, ParameterRule]:
    """The rule that sets each parameter of the node ``namespace``/``node_name``: the last of
    the plain ``-p name:=value`` and the ``-p node_name:name:=value`` (which rcl applies to the
    node ``/node_name`` only) that name it."""
    applies = namespace.rstrip('/') == ''
    chosen: dict[str, ParameterRule] = {}
    for rule in rules:
        if rule.node is None or (applies and rule.node == node_name):
            chosen[rule.name] = rule
    return chosen


def _same(actual: Any, expected: Any) -> bool:
    if isinstance(expected, list):
        try:
            actual = list(actual)
        except TypeError:
            return False
        return len(actual) == len(expected) and all(
            _same(a, e) for a, e in zip(actual, expected, strict=True)
        )
    if isinstance(expected, float) and isinstance(actual, float):
        return actual == expected or (math.isnan(actual) and math.isnan(expected))
    return type(actual) is type(expected) and actual == expected


def override_not_applied(node: Any, chosen: dict[str, ParameterRule]) -> str | None:
    """One line if a parameter the node declares has another value than its ``-p`` gave."""
    for name, rule in chosen.items():
        if not node.has_parameter(name):
            continue  # not one of this node's (rclpy ignores it too)
        actual = node.get_parameter(name).value
        if not _same(actual, rule.value):
            return (
                f'{rule.typed()} does not take effect on {node.get_fully_qualified_name()}: '
                f'{name} is {actual!r} (from a --params-file section or another rule); write '
                f'it as a plain -p {name}:={rule.text} (which wins over every --params-file)'
            )
    return None


def named_rule_not_reaching(node: Any, rules: list[ParameterRule]) -> str | None:
    """One line if a ``-p NAME:param:=value`` names the node by its name while it lives in a
    namespace: rcl applies such a rule to the node ``/NAME`` only, so it would be ignored."""
    if node.get_namespace().rstrip('/') == '':
        return None
    for rule in rules:
        if rule.node == node.get_name() and node.has_parameter(rule.name):
            return (
                f'{rule.typed()} does not reach {node.get_fully_qualified_name()}: rcl applies '
                f'it to the node /{rule.node} only; write it as a plain -p {rule.name}:='
                f'{rule.text} (which wins over every --params-file)'
            )
    return None


def _build_node(node_class: Any, node_name: str, args: list[str] | None) -> tuple[Any, str | None]:
    """The node, built with the command line's ``-p`` values winning; and the refusal, if a
    ``-p`` still did not take effect (the node is destroyed then).

    rcl puts a plain ``-p name:=value`` in the ``/**`` section, which a node-named section
    of a ``--params-file`` overrides (ROS 2's rule: ``-p pid.p:=500.0`` beside
    ``--params-file config/laship.yaml`` would leave the file's ``pid.p``); the node is built
    with the ``-p`` values as its ``parameter_overrides`` instead, which win over every file.
    """
    rules = parameter_rules(args)
    if not rules:
        return node_class(), None
    from rclpy.parameter import Parameter

    chosen = command_line_overrides(rules, *_expected_name(args, node_name))
    overrides = [Parameter(rule.name, value=rule.value) for rule in chosen.values()]
    node = node_class(parameter_overrides=overrides) if overrides else node_class()
    # the rules for the name the node really has (a remap this did not foresee)
    problem = override_not_applied(
        node, command_line_overrides(rules, node.get_name(), node.get_namespace())
    ) or named_rule_not_reaching(node, rules)
    if problem is not None:
        node.destroy_node()
    return node, problem


class StartupInterrupted(BaseException):
    """SIGINT arrived while a node was starting (:func:`interruptible_start_up`).

    A ``BaseException``, as ``KeyboardInterrupt``: no ``except Exception`` on the way (rclpy's,
    a node constructor's, :func:`run_node`'s around ``rclpy.init``) takes it for a failure.
    """

    def __init__(self, signum: int) -> None:
        self.signum = signum
        self.name = signal.Signals(signum).name
        super().__init__(f'interrupted by {self.name}')


def _run_pending_signal_handlers() -> None:
    """Run the Python handlers of signals that arrived during a C call now (they may raise).

    A SIGINT that interrupted a read inside rcl makes that call fail; its handler runs at
    the next bytecode, which may be in the middle of reporting the failure: this runs it first.
    """
    ctypes.pythonapi.PyErr_CheckSignals()


@contextlib.contextmanager
def interruptible_start_up() -> Iterator[None]:
    """During the block (the params-file pre-check, ``rclpy.init``, building the node), SIGINT
    raises :class:`StartupInterrupted`, so :func:`run_node` ends with one line.

    The nodes install their SIGINT/SIGTERM handler only when they spin (:func:`spin_nodes`);
    before, Python's default handler raised ``KeyboardInterrupt`` (a traceback) wherever it
    landed, or none at all if the process was started with SIGINT ignored. rcl's parameter
    parser holds the GIL: a SIGINT while it runs takes effect when it returns, which the
    limits of :func:`params_file_error` keep short (10,000 parameters: 0.12 s here). The
    previous handler is back after the block. Outside the main thread: no change.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def on_sigint(signum: int, frame: Any) -> None:
        raise StartupInterrupted(signum)

    previous = signal.signal(signal.SIGINT, on_sigint)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


#: How long a node's process gives the middleware to finish its shutdown (the node's and the
#: context's destruction) once it stopped spinning [s]: rcl's node destruction was seen to hang
#: after a peer had been killed, on a 2-core machine with both cores busy (2 of 60 restarts),
#: and when the four nodes stopped together (Fast DDS 2.14.5's deadlock, explained at
#: :meth:`pneumatic_rig.runtime.processes.NodeProcesses.stop`, which now stops them in turn).
SHUTDOWN_GRACE_S = 10.0


#: The environment variable naming a file descriptor that a node process closes once its
#: middleware is shut down (its participant destroyed), before the interpreter's own slower
#: exit (0.4-0.8 s here): :class:`~pneumatic_rig.runtime.processes.NodeProcesses` stops the
#: next node then, not at the process's exit. Unset (``ros2 run``): nothing to do.
STOPPED_FD_ENV = 'PNEUMATIC_RIG_STOPPED_FD'


def announce_stopped() -> None:
    """Close the descriptor :data:`STOPPED_FD_ENV` names, if any: the middleware is down."""
    fd = os.environ.pop(STOPPED_FD_ENV, None)
    if fd is not None:
        with contextlib.suppress(OSError, ValueError):
            os.close(int(fd))


@contextlib.contextmanager
def shutdown_deadline(grace_s: float | None = None) -> Iterator[None]:
    """A block that has not returned after ``grace_s`` [s] (default :data:`SHUTDOWN_GRACE_S`,
    read at the call) ends the process: the stacks of its threads to stderr, then exit
    status 1.

    :func:`faulthandler.dump_traceback_later` watches from a thread of its own in C, so it
    fires even while a call into the middleware holds the interpreter's lock.
    """
    faulthandler.dump_traceback_later(SHUTDOWN_GRACE_S if grace_s is None else grace_s, exit=True)
    try:
        yield
    finally:
        faulthandler.cancel_dump_traceback_later()


def run_node(node_class: Any, node_name: str, args: list[str] | None = None) -> int:
    """The ``main()`` of every rig node: init, build, spin until SIGINT/SIGTERM, clean up.

    Exit status 2 with one FATAL line for an unusable parameter file or parameter
    (:class:`~pneumatic_rig_model.errors.ConfigError`); 130 with one line for a SIGINT before
    the node spins (:func:`interruptible_start_up`); 1 when a strict node's callback
    raised (:mod:`~pneumatic_rig.nodes.callback_guard`: the traceback is logged, then the
    node stops), or when the middleware's shutdown hangs for :data:`SHUTDOWN_GRACE_S` after
    the spinning stopped (:func:`shutdown_deadline`: the stacks are logged); 0 otherwise (a
    production node logs its callback errors and lives on).

    A ``-p name:=value`` (or ``-p <node>:name:=value``) of ``args`` wins over every
    ``--params-file``, wherever it stands; of several for one parameter the last wins
    (:func:`command_line_overrides`). A ``-p`` that still does not take effect (a remap this
    did not foresee) is exit status 2 with one FATAL line naming it and the plain form.
    """
    from pneumatic_rig_model.errors import ConfigError
    from rclpy.executors import ExternalShutdownException
    from rclpy.signals import SignalHandlerOptions

    from .callback_guard import CallbackError

    reduce_timer_slack()  # before rclpy.init: the middleware's threads inherit it
    install_reset_handler()
    logger = rclpy.logging.get_logger(node_name)
    node = None
    try:
        with interruptible_start_up():
            problem = params_file_error(args)
            if problem is not None:
                logger.fatal(f'cannot start: {problem}')
                return 2
            try:
                rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
            except Exception as error:  # noqa: BLE001 - rclpy's RCLError for arguments rcl refuses
                _run_pending_signal_handlers()  # a SIGINT that made rcl fail: that line instead
                logger.fatal(f'cannot start: {str(error).splitlines()[0]}')
                return 2
            try:
                node, problem = _build_node(node_class, node_name, args)
            except ConfigError as error:
                logger.fatal(f'cannot start: {error}')
                rclpy.try_shutdown()
                return 2
            if problem is not None:  # under the name the node has (its namespace's)
                node.get_logger().fatal(f'cannot start: {problem}')
                node = None
                rclpy.try_shutdown()
                return 2
    except StartupInterrupted as interrupted:
        logger.warning(f'{interrupted} while starting: not started')
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
        return 128 + interrupted.signum
    status = 0
    try:
        spin_node(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except CallbackError as error:  # a strict node (tests): the run that started it fails
        logger.fatal(f'stopped: {error}')
        status = 1
    finally:
        summary = node.callback_errors.summary()
        if summary is not None:
            logger.error(summary)
        write_and_linger([node])
        with shutdown_deadline():
            node.destroy_node()
            rclpy.try_shutdown()
        announce_stopped()
    return status
