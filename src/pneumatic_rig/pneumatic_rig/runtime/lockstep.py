"""In-process lockstep: the rig nodes, a clock owner and the recorder on one executor, in sim time.

Every rig node runs with ``use_sim_time: true``; the harness owns ``/clock``. Each step:

1. the next instant is the earliest time any timer of any node is due (the plant's
   sensor timer, the reference's timer, the valve driver's re-armed edge timers, the
   fail-safe watchdogs): ``/clock`` jumps there, so PWM edges are published at their
   exact (ns-rounded-up) instants and no time is spent on instants where nothing happens;
2. the executor runs until idle: every ``/clock`` delivery has been handled, no timer is
   due any more, and a callback-free ``spin_once`` follows the last callback.

Messages cross Fast DDS (intra-process delivery is synchronous in Fast DDS, so a
published message is queued for its subscribers when ``publish`` returns); nothing is
bypassed. The nodes are built so that the order in which callbacks of one instant run
does not change any value (plant: integrate to now before a gate change; valve driver:
advance the PWM to now before writing the duty; controller: sample on the reading's
stamp, setpoint strictly older than the sample): two runs record identical messages.

``shared_clock=True`` (default) lets one ``/clock`` subscription, the recorder node's
TimeSource, drive every node clock of the process (rclpy's ``TimeSource.attach_clock``)
instead of one subscription per node: same times, four fewer deliveries per step.

Each :class:`Lockstep` has its own rclpy ``Context`` and domain id, so runs can go on side
by side in one process or in parallel tests, each in a domain of its own: a run that finds
another rig publishing on its topics in its domain (a second run's ``/clock``) stops with a
``RigRunError`` (checked at its start and every second of sim time).

Any node can stand in for one of ours (``node_factories``): a user's own controller node
class, built with this run's context, the rig's namespace and ``use_sim_time``; its
timers, subscriptions and publishers join the lockstep like ours. The recorder records the
rig topics plus every other topic the rig's nodes publish in the rig's namespace.

Nodes that are not one rig's four (``build_nodes``: any graph of nodes, e.g. the many
cylinders of :mod:`pneumatic_rig.runtime.many_cylinders`) join the lockstep the same way;
they are not recorded.
"""

from __future__ import annotations

import os
import time
import traceback
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Self

import rclpy
from rclpy.context import Context
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.signals import SignalHandlerOptions
from rosgraph_msgs.msg import Clock

from pneumatic_rig.analysis import topics as tp
from pneumatic_rig.nodes.common import make_executor, reduce_timer_slack
from pneumatic_rig.nodes.qos import clock_qos
from pneumatic_rig.nodes.registry import NODE_CLASSES
from pneumatic_rig.runtime.environment import domain_id_or_default
from pneumatic_rig.runtime.recorder import Recorder
from pneumatic_rig.runtime.run_errors import RigRunError, foreign_publishers, foreign_rig_error

__all__ = [
    'Lockstep',
    'LockstepRunError',
    'LockstepExecutor',
    'LockstepStats',
    'RigNodes',
    'build_node',
    'parameter_overrides',
]

EXECUTORS = ('lockstep', 'events', 'single')
#: A run looks for another rig's publishers on its topics (``run_errors.foreign_publishers``)
#: at its start and every this long of sim time [ns] (a few graph queries, ~80 us each time)
FOREIGN_CHECK_NS = 1_000_000_000


def parameter_overrides(flat: Mapping[str, Any], *, use_sim_time: bool) -> list[Parameter]:
    """rclpy parameter overrides from a flat rig-file section (as ``--params-file`` gives them)."""
    out = []
    for name, value in flat.items():
        if name == 'use_sim_time':
            continue
        if isinstance(value, tuple):
            value = list(value)
        out.append(Parameter(name, value=value))
    out.append(Parameter('use_sim_time', value=use_sim_time))
    return out


class _SubscriptionSlot:
    __slots__ = ('subscription', 'handle', 'msg_type', 'raw', 'callback', 'pending')

    def __init__(self, subscription: Any) -> None:
        self.subscription = subscription
        self.handle = subscription.handle
        self.msg_type = subscription.msg_type
        self.raw = subscription.raw
        self.callback = subscription.callback
        self.pending = 0  # messages published to it and not yet taken


class _RecordSlot:
    """A recorder's raw subscription: taken in bulk once per step into its recorder's batch."""

    __slots__ = ('handle', 'msg_type', 'key', 'batch', 'pending', 'limit')

    def __init__(self, subscription: Any, key: Any, batch: list[tuple[Any, bytes]]) -> None:
        self.handle = subscription.handle
        self.msg_type = subscription.msg_type
        self.key = key
        self.batch = batch
        self.pending = 0
        # drained at once when this many are waiting: the reader keeps the last `depth` only
        self.limit = max(1, int(getattr(subscription.qos_profile, 'depth', 10) or 10) - 1)


class LockstepExecutor:
    """A deterministic single-threaded executor for in-process lockstep runs.

    The rclpy executors find work through a wait set (SingleThreadedExecutor, about
    250 us per ``spin_once`` here) or an event queue filled by the middleware's listeners
    (EventsExecutor, 20-30 us per event). In lockstep the harness already knows when work
    appears: a message can only arrive after a publisher of this process published it, and
    Fast DDS delivers intra-process synchronously (the sample is in the reader when
    ``publish`` returns). So this executor wraps every publisher of its nodes to mark the
    subscriptions of that topic, then takes exactly those (``rcl_take`` through
    ``Subscription.handle.take_message``, 2-3 us) and runs their callbacks in the order of
    publication: the messages still go through Fast DDS, and the callback order is fixed.
    Timers are called when ready (``rcl_timer_call``). Every ``sweep_every`` steps every
    subscription and service of every node is polled too, so messages from other processes
    and parameter service requests are served as well (with that latency).

    ``record``: the recorders' :meth:`Recorder.batch_sink
    <pneumatic_rig.runtime.recorder.Recorder.batch_sink>` pairs. Their raw subscriptions
    get no callback per message: at the end of each step (:meth:`settle`), when every
    callback of the instant has run, the messages published to them are taken in one go
    (raw ``rcl_take``: the bytes that crossed Fast DDS) and each recorder writes its batch
    at the step's time, as its callbacks would have logged them. Per topic the order and
    the log times are those of a callback per message; only the interleaving of topics
    within one instant in the file can differ.
    """

    def __init__(
        self,
        nodes: Sequence[Node],
        *,
        sweep_every: int = 50,
        record: Sequence[tuple[Mapping[Any, Any], Callable[[list[tuple[Any, bytes]]], None]]] = (),
    ) -> None:
        self.nodes = list(nodes)
        self.sweep_every = sweep_every
        self._queue: list[_SubscriptionSlot] = []
        self._record_queue: list[_RecordSlot] = []
        self._slots: list[_SubscriptionSlot] = []
        self._batches: list[tuple[list[tuple[Any, bytes]], Callable[..., None]]] = []
        keys: dict[Any, tuple[Any, list[tuple[Any, bytes]]]] = {}
        for subscription_keys, sink in record:
            batch: list[tuple[Any, bytes]] = []
            self._batches.append((batch, sink))
            for subscription, key in subscription_keys.items():
                keys[subscription] = (key, batch)
        by_topic: dict[str, list[_SubscriptionSlot]] = {}
        record_by_topic: dict[str, list[_RecordSlot]] = {}
        for node in self.nodes:
            for subscription in node.subscriptions:
                slot = _SubscriptionSlot(subscription)
                self._slots.append(slot)  # the sweep takes strays of every subscription
                if subscription in keys:
                    record_by_topic.setdefault(subscription.topic_name, []).append(
                        _RecordSlot(subscription, *keys[subscription])
                    )
                else:
                    by_topic.setdefault(subscription.topic_name, []).append(slot)
        self.timers = [timer for node in self.nodes for timer in node.timers]
        self.services = [service for node in self.nodes for service in node.services]
        self.empty_takes = 0
        self._steps = 0
        for node in self.nodes:
            for publisher in node.publishers:
                slots = by_topic.get(publisher.topic_name, [])
                recorded = record_by_topic.get(publisher.topic_name, [])
                if slots or recorded:
                    publisher.publish = self._wrap(publisher.publish, slots, recorded)

    def _wrap(
        self,
        publish: Callable[[Any], None],
        slots: list[_SubscriptionSlot],
        recorded: list[_RecordSlot],
    ) -> Callable[[Any], None]:
        append = self._queue.append
        record_append = self._record_queue.append
        drain = self._drain

        def publish_and_mark(msg: Any) -> None:
            publish(msg)
            for slot in slots:
                if not slot.pending:
                    append(slot)
                slot.pending += 1

        if not recorded:
            return publish_and_mark

        def publish_mark_and_note(msg: Any) -> None:
            publish_and_mark(msg)
            for record_slot in recorded:
                if not record_slot.pending:
                    record_append(record_slot)
                record_slot.pending += 1
                if record_slot.pending >= record_slot.limit:
                    drain(record_slot)

        return publish_mark_and_note

    def _drain(self, slot: _RecordSlot) -> None:
        """Take the messages published to a recorder's ``slot`` into its recorder's batch."""
        pending, slot.pending = slot.pending, 0
        handle, msg_type, key, append = slot.handle, slot.msg_type, slot.key, slot.batch.append
        with handle:
            take = handle.take_message
            for _ in range(pending):
                msg_info = take(msg_type, True)
                if msg_info is None:  # not delivered synchronously, or dropped
                    self.empty_takes += 1
                    return
                append((key, msg_info[0]))

    def _record(self) -> None:
        """The step's messages to the recorders: taken, then written in one batch each."""
        queue = self._record_queue
        drain = self._drain
        for slot in queue:
            if slot.pending:
                drain(slot)
        queue.clear()
        for batch, sink in self._batches:
            if batch:
                sink(batch)
                batch.clear()

    def _take_all(self, slot: _SubscriptionSlot) -> int:
        """Take and handle every message of ``slot`` (until none is left)."""
        handle, msg_type, raw, callback = slot.handle, slot.msg_type, slot.raw, slot.callback
        taken = 0
        while True:
            with handle:
                msg_info = handle.take_message(msg_type, raw)
            if msg_info is None:
                return taken
            taken += 1
            callback(msg_info[0])

    def _take_pending(self, slot: _SubscriptionSlot) -> None:
        """Take the messages published to ``slot`` since it was queued (no empty take)."""
        handle, msg_type, raw, callback = slot.handle, slot.msg_type, slot.raw, slot.callback
        while slot.pending:
            slot.pending -= 1
            with handle:
                msg_info = handle.take_message(msg_type, raw)
            if msg_info is None:  # not delivered synchronously, or dropped (keep-last depth)
                self.empty_takes += 1
                slot.pending = 0
                return
            callback(msg_info[0])

    @staticmethod
    def _call_if_ready(timer: Any) -> bool:
        """Call ``timer``'s callback if it is ready (``rcl_timer_call`` first); whether it was."""
        handle = timer.handle
        with handle:
            if not handle.is_timer_ready():
                return False
            handle.call_timer()
        timer.callback()
        return True

    def _run_timers(self) -> int:
        fired = 0
        call_if_ready = self._call_if_ready
        for timer in self.timers:
            if call_if_ready(timer):
                fired += 1
        return fired

    def _sweep(self) -> None:
        for slot in self._slots:
            self._take_all(slot)
        for service in self.services:
            with service.handle:
                request, header = service.handle.service_take_request(service.srv_type.Request)
            if header is not None:
                response = service.callback(request, service.srv_type.Response())
                service.send_response(response, header)

    def settle(self, due_timers: Sequence[Any] | None = None) -> int:
        """Run everything due now: marked subscriptions and ready timers, until none is left.

        ``due_timers``: the timers the caller knows to be due at this instant (the others
        are not checked); None checks every timer until none is ready.
        """
        queue = self._queue
        take_pending = self._take_pending
        rounds = 0
        while queue:
            take_pending(queue.pop(0))
        if due_timers is not None:
            rounds = 1
            call_if_ready = self._call_if_ready
            for timer in due_timers:
                if call_if_ready(timer):
                    while queue:
                        take_pending(queue.pop(0))
        else:
            while True:
                rounds += 1
                fired = self._run_timers()
                while queue:
                    take_pending(queue.pop(0))
                if not fired:
                    break
        if self._record_queue:
            self._record()
        self._steps += 1
        if self._steps % self.sweep_every == 0:
            self._sweep()
            if queue:
                return rounds + self.settle()
        return rounds

    def shutdown(self) -> None:
        """Nothing to stop (the interface of the rclpy executors)."""


class _TimerDue:
    """The instant [ns] each timer of ``nodes`` is next due, asked of rcl only when it changed.

    Under the lockstep executor a timer's next call time (absolute, in sim time) changes only
    when it is called, reset or cancelled (sim time only goes forward): the due instants of
    the timers not touched in a step are kept (rcl's ``time_until_next_call`` for every timer
    every step otherwise). ``reset`` and ``cancel`` of each timer are wrapped to note the
    change; a node that gained or lost timers is looked at again, and every
    ``REFRESH_EVERY`` steps all of them are (a change this does not see, such as a new
    ``timer_period_ns``, then applies from there).
    """

    REFRESH_EVERY = 50

    def __init__(self, nodes: Sequence[Node]) -> None:
        self.nodes = list(nodes)
        self._sizes: list[int] = []
        self._due: dict[Any, int | None] = {}  # timer -> next due [ns] (None: cancelled)
        self._stale: set[Any] = set()
        self._wrapped: set[int] = set()
        self._steps = 0

    def _wrap(self, timer: Any) -> None:
        if id(timer) in self._wrapped:
            return
        self._wrapped.add(id(timer))
        stale = self._stale
        for name in ('reset', 'cancel'):
            method = getattr(timer, name, None)
            if method is None:
                continue

            def noted(method: Callable[[], Any] = method, timer: Any = timer) -> Any:
                stale.add(timer)
                return method()

            try:
                setattr(timer, name, noted)
            except AttributeError:  # a timer class that refuses: never cached
                self._wrapped.discard(id(timer))

    def _look(self) -> None:
        sizes = [len(getattr(node, '_timers', ())) for node in self.nodes]  # rclpy's list
        self._steps += 1
        if sizes != self._sizes or self._steps % self.REFRESH_EVERY == 0:
            self._sizes = sizes
            timers = [timer for node in self.nodes for timer in node.timers]
            for timer in timers:
                self._wrap(timer)
            self._due = dict.fromkeys(timers)
            self._stale.update(timers)  # in place: the wrappers hold this set

    def called(self, timers: Sequence[Any] | None) -> None:
        """``timers`` were called (or looked at) this step (None: any may have been)."""
        if timers is None:
            self._stale.update(self._due)
        else:
            self._stale.update(timers)

    def earliest(self, now_ns: int) -> tuple[int | None, list[Any]]:
        """The earliest due instant [ns] and the timers due then (as :meth:`Lockstep._due`)."""
        self._look()
        due = self._due
        stale = self._stale
        if stale:
            for timer in stale:
                if timer not in due:
                    continue
                left = timer.time_until_next_call()
                due[timer] = None if left is None else now_ns + (left if left > 0 else 0)
            stale.clear()
            for timer in list(due):
                if id(timer) not in self._wrapped:
                    stale.add(timer)  # not cached: asked every step
        best = None
        timers: list[Any] = []
        for timer, at in due.items():
            if at is None:
                continue
            if best is None or at < best:
                best = at
                timers = [timer]
            elif at == best:
                timers.append(timer)
        return best, timers


def destroy_nodes(nodes: list[Node], context: Any) -> None:
    """Destroy ``nodes``, then shut ``context`` down.

    Best effort: the teardown goes on past a failing node.
    """
    for node in nodes:
        try:
            node.destroy_node()
        except Exception:  # noqa: BLE001 - best effort at teardown
            pass
    rclpy.try_shutdown(context=context)


#: Builds a node: called with the keyword arguments ``context``, ``namespace`` and
#: ``parameter_overrides`` (any ``rclpy.node.Node`` subclass whose ``__init__`` passes
#: ``**kwargs`` on to ``Node.__init__`` is one).
NodeFactory = Callable[..., Node]


def build_node(
    factory: NodeFactory, context: Context, namespace: str, flat: Mapping[str, Any]
) -> Node:
    """``factory``'s node in ``context`` and ``namespace``, in sim time, parameters ``flat``."""
    return factory(
        context=context,
        namespace=namespace,
        parameter_overrides=parameter_overrides(flat, use_sim_time=True),
    )


@dataclass
class RigNodes:
    """The nodes of one rig (a node replaced by ``None`` in ``node_factories`` is absent)."""

    namespace: str
    plant_simulator: Any
    valve_driver: Any
    controller: Any
    reference: Any

    def nodes(self) -> list[Node]:
        return [
            n
            for n in (self.reference, self.plant_simulator, self.controller, self.valve_driver)
            if n is not None
        ]


@dataclass
class LockstepStats:
    """What a run did: sim time [s], wall time [s], steps, callbacks, recorded messages."""

    sim_time_s: float = 0.0
    wall_time_s: float = 0.0
    steps: int = 0
    spins: int = 0
    callbacks: int = 0
    messages_recorded: int = 0
    executor: str = ''
    per_rig: dict[str, dict[str, float]] = field(default_factory=dict)

    @property
    def real_time_factor(self) -> float:
        return self.sim_time_s / self.wall_time_s if self.wall_time_s > 0 else float('inf')


class LockstepRunError(RuntimeError):
    """A callback raised during :meth:`Lockstep.run` (a rig node's strict guard, or a user's node).

    The message carries the sim time and the original traceback (``__cause__``: the error).
    """

    def __init__(self, sim_time_s: float, error: BaseException) -> None:
        trace = ''.join(traceback.format_exception(error)).rstrip()
        super().__init__(f'the lockstep run failed at sim time {sim_time_s:.6f} s:\n{trace}')
        self.sim_time_s = sim_time_s


class Lockstep:
    """A lockstep run of one or more rigs (one namespace each) and any other nodes in one process.

    Args:
        rigs: ``[(namespace, {node_name: flat parameters})]``; the flat parameters are a
            rig file's sections (``Scenario.nodes``).
        bag_path: Record every rig topic of every rig there (None: no recording).
        domain_id: ROS domain of this run's private context (None: ``$ROS_DOMAIN_ID``).
        executor: ``'lockstep'`` (:class:`LockstepExecutor`, default), ``'events'`` (rclpy
            EventsExecutor) or ``'single'`` (SingleThreadedExecutor).
        shared_clock: see the module docstring (the recorder node's TimeSource: that node is
            there when ``shared_clock`` or ``bag_path`` asks for it).
        custom_data: bag metadata.
        node_factories: ``{node_name: factory or None}``: build that node of every rig with
            the factory (see :data:`NodeFactory`) instead of our class, or leave it out
            (None). Its parameters are still ``rigs``' section of that name.
        build_nodes: called with this run's context once the rigs are built; the nodes it
            returns (in sim time, e.g. through :func:`build_node`) join the lockstep after
            the rigs' (their timers make steps too); they are not recorded.
    """

    def __init__(
        self,
        rigs: Sequence[tuple[str, Mapping[str, Mapping[str, Any]]]] = (),
        *,
        bag_path: Path | None = None,
        domain_id: int | None = None,
        executor: str = 'lockstep',
        shared_clock: bool = True,
        custom_data: Mapping[str, str] | None = None,
        qos_depth: int = 10,
        node_factories: Mapping[str, NodeFactory | None] | None = None,
        build_nodes: Callable[[Context], Sequence[Node]] | None = None,
    ) -> None:
        if executor not in EXECUTORS:
            raise ValueError(f'executor must be one of {EXECUTORS}, got {executor!r}')
        factories: dict[str, NodeFactory | None] = dict(NODE_CLASSES)
        for name, factory in (node_factories or {}).items():
            if name not in NODE_CLASSES:
                raise ValueError(
                    f'node_factories: unknown node {name!r} (known: {", ".join(NODE_CLASSES)})'
                )
            factories[name] = factory
        reduce_timer_slack()
        os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
        self.context = Context()
        domain_id = domain_id_or_default(domain_id)
        rclpy.init(
            context=self.context,
            domain_id=domain_id,
            signal_handler_options=SignalHandlerOptions.NO,
        )
        self.executor_kind = executor
        self.shared_clock = shared_clock
        self._closed = False
        self.rigs: list[RigNodes] = []
        self.recorder: Recorder | None = None
        self.recorders: list[Recorder] = []
        self.listener: Node | None = None
        self._all_nodes: list[Node] = []
        self._stepped: list[Node] = []  # the nodes whose timers make the steps
        try:
            self.clock_node = Node('lockstep_clock', context=self.context)
            self._all_nodes.append(self.clock_node)
            self._clock_pub = self.clock_node.create_publisher(Clock, tp.CLOCK_TOPIC, clock_qos())
            if shared_clock or bag_path is not None:
                self.listener = Node(
                    'lockstep_recorder',
                    context=self.context,
                    parameter_overrides=[Parameter('use_sim_time', value=True)],
                )
                self._all_nodes.append(self.listener)
            for namespace, sections in rigs:
                rig = self._build_rig(namespace, sections, factories)
                self.rigs.append(rig)
                self._stepped += rig.nodes()
            if build_nodes is not None:
                self._stepped += build_nodes(self.context)
            for node in self._stepped:
                errors = getattr(node, 'callback_errors', None)
                if errors is not None:
                    errors.strict = True  # a bug fails the run (nodes/callback_guard.py)
            self._all_nodes += self._stepped
            if bag_path is not None:
                self._make_recorders(Path(bag_path), qos_depth, custom_data)
            if shared_clock:
                self._share_clock()
            # the /clock deliveries no callback of ours counts (TimeSource): see settle
            self._time_sources = sum(
                1
                for node in self._all_nodes
                for subscription in node.subscriptions
                if subscription.topic_name == tp.CLOCK_TOPIC
            ) - len(self.recorders)
            self.executor = make_executor('events', context=self.context)  # discovery and matching
            for node in self._all_nodes:
                self.executor.add_node(node)
            self._wait_for_matching()
            self.lockstep_executor = None
            if executor == 'lockstep':
                for node in self._all_nodes:
                    self.executor.remove_node(node)
                self.executor.shutdown()
                self.lockstep_executor = LockstepExecutor(
                    self._all_nodes, record=[r.batch_sink() for r in self.recorders]
                )
            elif executor == 'single':
                for node in self._all_nodes:
                    self.executor.remove_node(node)
                self.executor.shutdown()
                self.executor = make_executor('single', context=self.context)
                for node in self._all_nodes:
                    self.executor.add_node(node)
        except BaseException:
            self.close()
            raise
        self._now_ns = 0
        self._clock_msg = Clock()
        # the lockstep executor calls timers only when told: their due instants can be kept
        self._timer_due = _TimerDue(self._stepped) if self.lockstep_executor is not None else None

    @property
    def now_ns(self) -> int:
        """The sim time [ns] last published on ``/clock``."""
        return self._now_ns

    # -- setup -----------------------------------------------------------------------
    def _build_rig(
        self,
        namespace: str,
        sections: Mapping[str, Mapping[str, Any]],
        factories: Mapping[str, NodeFactory | None],
    ) -> RigNodes:
        namespace = tp.normalize_namespace(namespace)
        made: dict[str, Any] = {}
        for name, factory in factories.items():
            made[name] = (
                None
                if factory is None
                else build_node(factory, self.context, namespace or '/', sections.get(name, {}))
            )
        return RigNodes(namespace=namespace, **made)

    def _make_recorders(
        self, bag_path: Path, qos_depth: int, custom_data: Mapping[str, str] | None
    ) -> None:
        """One recorder a rig: ``bag_path`` (one rig) or ``bag_path/<namespace>``."""
        assert self.listener is not None
        for k, rig in enumerate(self.rigs):
            path = (
                bag_path
                if len(self.rigs) == 1
                else bag_path / (rig.namespace.strip('/') or f'rig{k}')
            )
            if len(self.rigs) > 1:
                path.parent.mkdir(parents=True, exist_ok=True)
            self.recorders.append(
                Recorder(
                    self.listener,
                    path,
                    namespace=rig.namespace,
                    qos_depth=qos_depth,
                    custom_data=custom_data,
                    topics=self._record_topics(rig),
                )
            )
        self.recorder = self.recorders[0] if self.recorders else None

    @staticmethod
    def _record_topics(rig: RigNodes) -> list[tuple[str, str]]:
        """The rig topics of ``rig``, then every other topic its nodes publish.

        Only the topics in the rig's namespace are added.
        """
        from pneumatic_rig.runtime.recorder import msgtype_of

        wanted = [(t.name, t.msgtype) for t in tp.TOPICS]
        known = {tp.resolve(name, rig.namespace) for name, _ in wanted}
        prefix = (rig.namespace or '') + '/'
        for node in rig.nodes():
            for publisher in node.publishers:
                name = publisher.topic_name
                if (
                    name in known
                    or not name.startswith(prefix)
                    or name in ('/rosout', '/parameter_events')
                ):
                    continue
                known.add(name)
                wanted.append((name, msgtype_of(publisher.msg_type)))
        return wanted

    def _share_clock(self) -> None:
        shared = getattr(self.listener, '_time_source', None)
        for node in self._stepped:
            own = getattr(node, '_time_source', None)
            subscription = getattr(own, '_clock_sub', None)
            if shared is None or subscription is None:
                continue  # rclpy internals changed: keep the per-node subscription
            node.destroy_subscription(subscription)
            own._clock_sub = None
            shared.attach_clock(node.get_clock())

    def _unmatched(self) -> list[str]:
        """Publishers of this process with too few matched subscriptions.

        Too few: fewer than this process has on their topic.
        """
        subscribers: dict[str, int] = {}
        for node in self._all_nodes:
            for subscription in node.subscriptions:
                subscribers[subscription.topic_name] = (
                    subscribers.get(subscription.topic_name, 0) + 1
                )
        out = []
        for node in self._all_nodes:
            for publisher in node.publishers:
                want = subscribers.get(publisher.topic_name, 0)
                if want and publisher.get_subscription_count() < want:
                    out.append(
                        f'{publisher.topic_name} (from {node.get_name()}: '
                        f'{publisher.get_subscription_count()} of {want} subscriptions matched)'
                    )
        return out

    def _check_no_foreign_rig(self) -> None:
        """Fail the run if another rig publishes on its topics in its domain (a second lockstep
        run's ``/clock``, a ``ros2 topic pub`` of a setpoint): :func:`foreign_publishers`."""
        extra = foreign_publishers(self._all_nodes, self.clock_node)
        if extra:
            raise foreign_rig_error(
                self.context.get_domain_id(), extra, f'at sim time {self._now_ns * 1e-9:.3f} s'
            )

    def _wait_for_matching(self, timeout_s: float = 60.0) -> None:
        """Discovery inside the process.

        Waits until every publisher (``/clock``'s too) is matched with the subscriptions of its
        topic.
        """
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if not self._unmatched():
                return
            self.executor.spin_once(timeout_sec=0.01)
        unmatched = self._unmatched()
        detail = (
            (
                '; not matched: '
                + ', '.join(unmatched)
                + ' (a QoS mismatch? the rig topics are reliable, volatile, keep-last)'
            )
            if unmatched
            else ''
        )
        raise RuntimeError(
            'lockstep: the nodes did not discover each other within '
            f'{timeout_s} s (is ROS_AUTOMATIC_DISCOVERY_RANGE/ROS_LOCALHOST_ONLY '
            'blocking loopback?)' + detail
        )

    # -- stepping --------------------------------------------------------------------
    def _activity(self) -> int:
        total = 0
        for node in self._stepped:
            total += getattr(node, 'callback_count', 0)
        for recorder in self.recorders:
            total += recorder.message_count
        return total

    def _timers(self) -> list[Any]:
        timers = []
        for node in self._stepped:
            timers.extend(node.timers)
        return timers

    def _any_due(self) -> bool:
        for timer in self._timers():
            left = timer.time_until_next_call()
            if left is not None and left <= 0:
                return True
        return False

    def publish_clock(self, t_ns: int) -> None:
        msg = self._clock_msg
        msg.clock.sec, msg.clock.nanosec = divmod(t_ns, 1_000_000_000)
        self._now_ns = t_ns
        self._clock_pub.publish(msg)

    def _due(self) -> tuple[int | None, list[Any]]:
        """The earliest due instant [ns] of the stepped nodes' timers and the timers due then."""
        if self._timer_due is not None:
            return self._timer_due.earliest(self._now_ns)
        best = None
        timers: list[Any] = []
        now = self._now_ns
        for timer in self._timers():
            left = timer.time_until_next_call()
            if left is None:
                continue
            due = now + (left if left > 0 else 0)
            if best is None or due < best:
                best = due
                timers = [timer]
            elif due == best:
                timers.append(timer)
        return best, timers

    def settle(self, due_timers: Sequence[Any] | None = None) -> int:
        """Spin until idle (see the module docstring); return the number of spins."""
        if self.lockstep_executor is not None:
            spins = self.lockstep_executor.settle(due_timers)
            if self._timer_due is not None:
                self._timer_due.called(due_timers)
            return spins
        spin_once = self.executor.spin_once
        activity = self._activity
        # the /clock deliveries just queued: handled by callbacks we do not count (TimeSource)
        uncounted = self._time_sources
        spins = 0
        before = activity()
        while True:
            spin_once(timeout_sec=0.0)
            spins += 1
            after = activity()
            if after != before:
                before = after
                continue
            if uncounted > 0:
                uncounted -= 1
                continue
            if self._any_due():
                spin_once(timeout_sec=0.001)  # a due timer not yet queued: wait for it
                spins += 1
                before = activity()
                continue
            return spins

    def run(
        self,
        duration_s: float,
        *,
        progress: Callable[[float], None] | None = None,
        progress_interval_s: float = 0.5,
    ) -> LockstepStats:
        """Advance sim time from now to ``duration_s`` [s]; return the statistics.

        Raises :class:`LockstepRunError` when a callback raises, and ``RigRunError`` when
        another rig publishes on the run's topics in its domain (:meth:`_check_no_foreign_rig`).
        """
        end_ns = round(duration_s * 1e9)
        stats = LockstepStats(executor=self.executor_kind)
        wall0 = time.perf_counter()
        next_progress = 0.0
        self._check_no_foreign_rig()
        next_check_ns = self._now_ns + FOREIGN_CHECK_NS
        try:
            self.publish_clock(self._now_ns)
            stats.spins += self.settle()
            stalled = 0
            while True:
                due, timers = self._due()
                if due is None or due > end_ns:
                    break
                if due >= next_check_ns:
                    self._check_no_foreign_rig()
                    next_check_ns = due + FOREIGN_CHECK_NS
                # a timer still due now (created or re-armed in a callback)
                if due <= self._now_ns:
                    stalled += 1
                    if stalled > 100:  # it does not run: move on by 1 ns
                        self.publish_clock(self._now_ns + 1)
                        stalled = 0
                else:
                    stalled = 0
                    self.publish_clock(due)
                    stats.steps += 1
                stats.spins += self.settle(timers)
                if progress is not None:
                    wall = time.perf_counter() - wall0
                    if wall >= next_progress:
                        progress(due * 1e-9)
                        next_progress = wall + progress_interval_s
        except RigRunError:
            raise  # another rig in the domain: its own one-line error
        except Exception as error:
            raise LockstepRunError(self._now_ns * 1e-9, error) from error
        if self._now_ns < end_ns:
            self.publish_clock(end_ns)
            stats.spins += self.settle()
        stats.wall_time_s = time.perf_counter() - wall0
        stats.sim_time_s = self._now_ns * 1e-9
        stats.callbacks = self._activity()
        stats.messages_recorded = sum(r.message_count for r in self.recorders)
        for rig in self.rigs:
            stats.per_rig[rig.namespace or '/'] = {
                'air_consumption_kg': getattr(rig.plant_simulator, 'supply_air_mass_kg', None),
                'controller_samples': getattr(rig.controller, 'sample_count', None),
                'missed_deadlines': getattr(rig.controller, 'missed_deadlines', None),
                'failsafe_count': getattr(rig.valve_driver, 'failsafe_count', None),
            }
        if progress is not None:
            progress(stats.sim_time_s)
        return stats

    def close(self) -> None:
        """Finish the bags, destroy the nodes and shut the context down (idempotent)."""
        if self._closed:
            return
        self._closed = True
        for recorder in self.recorders:
            try:
                recorder.close()
            except Exception:  # noqa: BLE001 - best effort at teardown
                pass
        executor = getattr(self, 'executor', None)
        if executor is not None:
            try:
                executor.shutdown()
            except Exception:  # noqa: BLE001
                pass
        destroy_nodes(getattr(self, '_all_nodes', []), self.context)

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
