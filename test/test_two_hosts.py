"""A rig spread over two hosts: the plant on one, the controllers on the other (issue 18).

Two network namespaces joined by a veth pair stand for two hosts
(:class:`~pneumatic_rig.runtime.netns.HostPair`, addresses from TEST-NET-2, 198.51.100.0/24,
never routed anywhere). Host A runs one plant_simulator node with three cylinders
(``cylinders: 3``, ``rig1`` .. ``rig3``); host B runs the three valve drivers, controllers and
references in one process (``python -m pneumatic_rig.runtime.processes NODE@NS ...``), and the
recorder (this file run as a script: :func:`session_main`, the project's
:class:`~pneumatic_rig.runtime.recorder.Recorder`) which also publishes the run's start once
the graph is matched. Fast DDS runs on UDPv4 only (``FASTDDS_BUILTIN_TRANSPORTS=UDPv4``: the
namespaces share ``/dev/shm``, so shared memory would carry the messages past the veth),
discovery ``SUBNET`` on the link with the other host as ``ROS_STATIC_PEERS``.

What it shows: every loop closes across the link (each cylinder within 1 mm of its own
target after its step, in the bag), no message is lost (the DDS sequence numbers of what
the recorder got, without a gap from its first message to the publisher's last, against
the nodes' own counts; docs/DISTRIBUTED.md says why not the soak's count), the messages
crossed the veth (its packet counters
on both ends moved, by at least the number of plant messages delivered to host B), no
process of the rig maps anything of ``/dev/shm``, the machine's own interfaces sent nothing
during the test (their transmit counters), and the namespaces are gone afterwards, also
when it fails. It needs root: where the namespaces cannot be made it fails, saying so.
docs/DISTRIBUTED.md has the recipe for two real hosts.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest

CYLINDERS = 3
#: Each cylinder steps from 0.070 m to its own target (laship_step_10mm's rig and gains).
TARGETS = (0.080, 0.077, 0.074)
STEP_TIME_S = 0.5
#: Recorded after the start [s]: a step is within 1 mm 0.7 s later (simulate), the margin is
#: for a loaded machine (the plant then samples at a fraction of its 1 kHz).
RUN_S = 4.5
#: Final position error allowed [m].
ERROR_LIMIT_M = 1e-3
#: Every wait (start-up, matching, exit) is bounded by this [s]; none of them is a figure.
TIMEOUT_S = 60.0
#: t = 0 is this far ahead of the start's publication [s]: it reaches both hosts first.
START_LEAD_S = 0.3
#: After the graph is matched as the recorder sees it, this long for the other participants to
#: match it as well before the start [s].
SETTLE_S = 1.0
#: The plant's topics, published on host A and recorded on host B.
PLANT_TOPICS = (
    'encoder/position',
    'chamber_a/pressure',
    'chamber_b/pressure',
    'supply/pressure',
    'piston/state',
)


# --------------------------------------------------------------------- host B's recorder
def session_main(argv: list[str]) -> int:
    """``session BAG RESULT_JSON CYLINDERS``: record on host B and start the run.

    Records every rig topic of ``/rig1`` .. ``/rigN`` (the project's Recorder, ``take_all``
    loop), waits until the graph of every loop is matched (each topic's publisher and
    subscriptions, the plant's across the link) and the plant's messages arrive, then
    publishes the latched ``start`` (``/start`` for the plant, ``/rigK/start`` for the
    references), t = 0 :data:`START_LEAD_S` ahead, and prints ``started T0_NS``. Records until
    SIGINT, then takes what is still on its way (until nothing came for 0.5 s), closes the bag
    and writes the counts to ``RESULT_JSON``.
    """
    import rclpy
    from pneumatic_rig.analysis import topics as tp
    from pneumatic_rig.nodes.common import fast_now_ns, stamp
    from pneumatic_rig.nodes.qos import latched_qos
    from pneumatic_rig.runtime.processes import loop_endpoints
    from pneumatic_rig.runtime.recorder import Recorder
    from rclpy.context import Context
    from rclpy.node import Node
    from rclpy.signals import SignalHandlerOptions
    from std_msgs.msg import Header

    bag, result_path, count = Path(argv[0]), Path(argv[1]), int(argv[2])
    stop: list[int] = []
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda signum, frame: stop.append(signum))
    namespaces = [f'/rig{k + 1}' for k in range(count)]
    context = Context()
    rclpy.init(context=context, signal_handler_options=SignalHandlerOptions.NO)
    node = Node('two_hosts_recorder', context=context, start_parameter_services=False)
    topics = [
        (tp.resolve(t.name, ns), t.msgtype)
        for ns in namespaces
        for t in tp.TOPICS
        if t.name != tp.CLOCK_TOPIC
    ]
    recorder = Recorder(node, bag, topics=topics, qos_depth=1000)
    print('recording', flush=True)
    # the Recorder's own take loop (take_all), with the DDS sequence number of every message
    # noted per topic: [first, last, count, log time of the first]
    by_handle = {t.subscription.handle: name for name, t in recorder.topics.items()}
    sequence: dict[str, list[int]] = {}
    now_ns = fast_now_ns(node.get_clock())

    def note_sequence(subscription: Any, got: Any) -> None:
        name = by_handle.get(subscription.handle)
        if name is not None:
            number = int(got[1]['publication_sequence_number'])
            seen = sequence.get(name)
            if seen is None:
                sequence[name] = [number, number, 1, now_ns()]
            else:
                seen[1] = max(seen[1], number)
                seen[2] += 1

    def take_all() -> int:
        return recorder.take_all(note_sequence)

    try:
        starts = {
            name: node.create_publisher(Header, name, latched_qos())
            for name in ['/start', *(f'{ns}/start' for ns in namespaces)]
        }
        endpoints = [
            (tp.resolve(topic, ns), publishers, subscriptions)
            for ns in namespaces
            for topic, publishers, subscriptions in loop_endpoints()
            if topic != tp.START.name
        ] + [(name, 0, 1) for name in starts]

        def unmatched() -> list[str]:
            return [
                f'{topic} ({node.count_publishers(topic)} of {pubs} publishers, '
                f'{node.count_subscribers(topic)} of {subs} subscriptions)'
                for topic, pubs, subs in endpoints
                if node.count_publishers(topic) < pubs or node.count_subscribers(topic) < subs
            ]

        plant = [tp.resolve(t, ns) for ns in namespaces for t in PLANT_TOPICS]
        deadline = time.monotonic() + TIMEOUT_S
        while unmatched() or any(recorder.counts[t] == 0 for t in plant):
            if stop or time.monotonic() > deadline:
                silent = [t for t in plant if recorder.counts[t] == 0]
                print(f'not matched: {unmatched()}; nothing received on {silent}', flush=True)
                return 1
            if not take_all():
                time.sleep(0.001)
        settle = time.monotonic() + SETTLE_S  # the other participants' matches, as ours
        while time.monotonic() < settle:
            if not take_all():
                time.sleep(0.001)
        t0_ns = now_ns() + round(START_LEAD_S * 1e9)
        message = Header()
        stamp(message.stamp, t0_ns)
        for publisher in starts.values():
            publisher.publish(message)
        print(f'started {t0_ns}', flush=True)
        while not stop:
            if not take_all():
                time.sleep(0.0005)
        last = time.monotonic()
        drain_deadline = last + TIMEOUT_S
        while (now := time.monotonic()) - last < 0.5 and now < drain_deadline:
            if take_all():
                last = now
            else:
                time.sleep(0.001)
        counts = dict(recorder.counts)
    finally:
        recorder.close()
        node.destroy_node()
        rclpy.try_shutdown(context=context)
    result_path.write_text(
        json.dumps({'t0_ns': t0_ns, 'counts': counts, 'sequence': sequence}), encoding='utf-8'
    )
    return 0


# --------------------------------------------------------------------- the test
def _wait(condition: Any, timeout_s: float, what: str, alive: Any) -> None:
    deadline = time.monotonic() + timeout_s
    while not condition():
        alive()
        if time.monotonic() > deadline:
            raise AssertionError(f'{what} within {timeout_s:g} s')
        time.sleep(0.1)


#: What Fast DDS names its files in ``/dev/shm``: the shared-memory transport's segments and
#: ports (``fastrtps_*``), data sharing's pools (``fast_datasharing_*``).
FAST_DDS_SHM = ('/dev/shm/fastrtps_', '/dev/shm/fast_datasharing', '/dev/shm/sem.fastrtps_')


def _shm_mappings(pid: int) -> list[str]:
    """What process ``pid`` maps of Fast DDS's shared memory (:data:`FAST_DDS_SHM`)."""
    try:
        lines = Path(f'/proc/{pid}/maps').read_text().splitlines()
    except OSError:
        return []
    names = {line.split()[-1] for line in lines if '/dev/shm/' in line}
    return sorted(name for name in names if name.startswith(FAST_DDS_SHM))


def _final_error(bag: Path, namespace: str, target: float) -> dict[str, float]:
    from pneumatic_rig.analysis.bag import read_bag

    run = read_bag(bag, namespace=namespace)
    position, setpoint = run.encoder_position, run.setpoint
    return {
        'target': target,
        'setpoint_final': float(setpoint.y[-1]),
        'position_final': float(position.y[-1]),
        'error': abs(float(position.y[-1]) - target),
        'samples': len(position.y),
    }


def _messages(stats: list[dict[str, Any]], recording: dict[str, Any]) -> dict[str, Any]:
    """Per topic: published (the node's count), recorded, and what the sequence numbers say.

    ``first``, ``last``: the DDS sequence numbers of the first and the last message recorded
    (a publisher numbers its messages 1, 2, ...); ``published_from_first``: from ``first`` to
    the publisher's last (its count); ``lost``: that minus recorded.
    ``first_before_start_s``: how long before the start the first one came;
    ``matched_at``: how many the publisher had published when it matched its last
    subscription (the soak's count starts there: a late match of the recorder).
    """
    published: dict[str, int] = {}
    matched: dict[str, int] = {}
    for node in stats:
        for topic, count in node.get('published', {}).items():
            published[topic] = count
            previous = 0
            for subscriptions, at in node.get('matched_at', {}).get(topic, []):
                if subscriptions > previous:
                    matched[topic] = at
                previous = subscriptions
    out = {}
    for topic, count in sorted(published.items()):
        first, last, got, first_ns = recording['sequence'].get(topic, (0, 0, 0, 0))
        from_first = count - first + 1 if got else 0
        out[topic] = {
            'published': count,
            'recorded': recording['counts'].get(topic, 0),
            'first': first,
            'last': last,
            'published_from_first': from_first,
            'lost': from_first - got,
            'first_before_start_s': round((recording['t0_ns'] - first_ns) * 1e-9, 3),
            'matched_at': matched.get(topic, 0),
        }
    return out


def test_without_root_no_namespace_is_made_and_the_error_says_why(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    from pneumatic_rig.runtime import netns

    monkeypatch.setattr(netns.os, 'geteuid', lambda: 1000)
    with pytest.raises(netns.NamespaceError, match='need root'):
        netns.HostPair(f'prig{os.getpid()}-user')
    assert not netns.namespace_exists(f'prig{os.getpid()}-user-a')


@pytest.mark.realtime
@pytest.mark.slow
def test_the_plant_on_one_host_and_the_controllers_on_another(
    tmp_path: Path, ros_domain_id: int
) -> None:
    from pneumatic_rig.configuration.params_file import node_parameters, write_node_params_file
    from pneumatic_rig.configuration.scenario import load_scenario
    from pneumatic_rig.runtime.many_cylinders import cylinder_graph
    from pneumatic_rig.runtime.netns import (
        HostPair,
        NamespaceError,
        dds_environment,
        host_transmit_counters,
        namespace_exists,
        network_namespace,
        udp_addresses,
    )
    from pneumatic_rig.runtime.processes import read_stats

    specs = cylinder_graph(
        node_parameters(load_scenario('laship_step_10mm')),
        CYLINDERS,
        way='vectorised',
        references=[{'step_time_s': STEP_TIME_S, 'final_value': g} for g in TARGETS],
        overrides={
            'plant_simulator': {'wait_for_start': True},
            'reference': {'wait_for_start': True},
        },
    )
    params = write_node_params_file(
        tmp_path / 'params.yaml', {s.fully_qualified_name: s.parameters for s in specs}
    )
    on_a = [f'{s.name}@{s.namespace}' for s in specs if s.name == 'plant_simulator']
    on_b = [f'{s.name}@{s.namespace}' for s in specs if s.name != 'plant_simulator']
    logs, stats_dir, bag = tmp_path / 'logs', tmp_path / 'stats', tmp_path / 'bag'
    logs.mkdir()
    result_path = tmp_path / 'recorder.json'
    compose = [sys.executable, '-m', 'pneumatic_rig.runtime.processes']
    ros_args = ['--ros-args', '--params-file', str(params)]

    prefix = f'prig{os.getpid()}'
    host_before = host_transmit_counters()
    try:
        pair = HostPair(prefix)
    except NamespaceError as error:
        pytest.fail(
            f'this test needs two network namespaces joined by a veth pair (root and '
            f'iproute2\'s "ip netns"), and they cannot be made here: {error}',
            pytrace=False,
        )
    procs: dict[str, subprocess.Popen[bytes]] = {}
    report: dict[str, Any] = {}
    try:
        assert pair.interfaces(pair.a) == ['lo', 'veth-a'], pair.interfaces(pair.a)
        assert pair.interfaces(pair.b) == ['lo', 'veth-b'], pair.interfaces(pair.b)
        veth_before = {h.namespace: pair.counters(h) for h in pair.hosts}
        udp_before = {h.namespace: pair.udp_statistics(h) for h in pair.hosts}
        env_a = dds_environment(os.environ, peer=pair.b.address, domain_id=ros_domain_id)
        env_b = dds_environment(os.environ, peer=pair.a.address, domain_id=ros_domain_id)
        for env in (env_a, env_b):
            env['PNEUMATIC_RIG_STATS_DIR'] = str(stats_dir)
        recorder_log = 'recorder (host B)'
        commands = {
            recorder_log: (
                pair.b,
                [sys.executable, __file__, 'session', str(bag), str(result_path), str(CYLINDERS)],
                env_b,
            ),
            'plant (host A)': (pair.a, compose + on_a + ros_args, env_a),
            'rig nodes (host B)': (pair.b, compose + on_b + ros_args, env_b),
        }

        def log(label: str) -> str:
            return (logs / f'{label.split()[0]}.log').read_text(errors='replace')

        def alive() -> None:
            for label, proc in procs.items():
                if proc.poll() is not None:
                    raise AssertionError(
                        f'{label} exited with {proc.returncode}:\n{log(label)[-3000:]}'
                    )

        for label, (host, argv, env) in commands.items():
            with (logs / f'{label.split()[0]}.log').open('wb') as handle:
                procs[label] = subprocess.Popen(
                    pair.command(host, argv),
                    stdout=handle,
                    stderr=subprocess.STDOUT,
                    env=env,
                    stdin=subprocess.DEVNULL,
                )
            if label == recorder_log:  # its subscriptions are there when the nodes come up
                _wait(lambda: 'recording' in log(recorder_log), TIMEOUT_S, 'no recorder', alive)
        _wait(
            lambda: 'started ' in log(recorder_log), TIMEOUT_S, 'the graph was not matched', alive
        )
        t0_ns = int(log(recorder_log).split('started ')[1].split()[0])
        shm = {label: _shm_mappings(p.pid) for label, p in procs.items()}
        where = {label: network_namespace(p.pid) for label, p in procs.items()}
        bound = {label: sorted(udp_addresses(p.pid)) for label, p in procs.items()}
        hosts = {label: commands[label][0] for label in procs}
        _wait(lambda: time.time_ns() > t0_ns + RUN_S * 1e9, RUN_S + 5.0, 'no end', alive)
        alive()
        # the nodes stop first, one process at a time (why: NodeProcesses.stop); they linger
        # until the recorder acknowledged what they sent
        for label in procs:
            if label != recorder_log:
                procs[label].send_signal(signal.SIGINT)
                procs[label].wait(timeout=TIMEOUT_S)
        procs[recorder_log].send_signal(signal.SIGINT)
        procs[recorder_log].wait(timeout=TIMEOUT_S)
        codes = {label: p.returncode for label, p in procs.items()}
        veth_after = {h.namespace: pair.counters(h) for h in pair.hosts}
        udp_after = {h.namespace: pair.udp_statistics(h) for h in pair.hosts}
    finally:
        for proc in procs.values():
            if proc.poll() is None:
                proc.kill()
                proc.wait()
        pair.close()
    host_after = host_transmit_counters()
    assert not namespace_exists(pair.a.namespace) and not namespace_exists(pair.b.namespace)

    assert codes == dict.fromkeys(procs, 0), (
        codes,
        {label: log(label)[-2000:] for label in procs},
    )
    recording = json.loads(result_path.read_text(encoding='utf-8'))
    stats = read_stats(stats_dir)
    assert sorted(s['node'] for s in stats) == sorted(s.fully_qualified_name for s in specs)
    report['messages'] = messages = _messages(stats, recording)
    report['host_tx'] = {
        name: {k: host_after[name][k] - v for k, v in counters.items()}
        for name, counters in host_before.items()
    }
    report['veth'] = {
        ns: {k: veth_after[ns][k] - v for k, v in counters.items()}
        for ns, counters in veth_before.items()
    }
    report['udp'] = {
        ns: {k: udp_after[ns][k] - v for k, v in counters.items() if udp_after[ns][k] - v}
        for ns, counters in udp_before.items()
    }
    report['udp_bound'] = bound
    report['loops'] = {
        f'/rig{k + 1}': _final_error(bag, f'/rig{k + 1}', target)
        for k, target in enumerate(TARGETS)
    }
    (tmp_path / 'report.json').write_text(json.dumps(report, indent=1), encoding='utf-8')
    print(json.dumps(report, indent=1))

    # the machine's own interfaces sent nothing while the rig ran
    assert host_after.keys() == host_before.keys()
    sent = {name: d for name, d in report['host_tx'].items() if d['tx_packets'] or d['tx_bytes']}
    assert not sent, f"this machine's own interfaces sent packets during the test: {sent}"
    # every rig process in a namespace of its host, its UDP sockets on that host's addresses
    assert network_namespace() not in where.values(), where
    assert where['plant (host A)'] != where['rig nodes (host B)'] == where[recorder_log], where
    for label, addresses in bound.items():
        allowed = {'0.0.0.0', '127.0.0.1', hosts[label].address, '239.255.0.1'}
        assert set(addresses) <= allowed, (label, addresses)
    # no shared memory: every message between the hosts crossed the veth
    assert shm == dict.fromkeys(procs, []), shm
    plant_messages = sum(
        m['recorded'] for t, m in messages.items() if t.split('/', 2)[-1] in PLANT_TOPICS
    )
    veth_a, veth_b = report['veth'][pair.a.namespace], report['veth'][pair.b.namespace]
    assert veth_a['tx_packets'] >= plant_messages, (veth_a, plant_messages)
    assert veth_b['rx_packets'] >= plant_messages, (veth_b, plant_messages)
    assert veth_b['tx_packets'] > 0 and veth_a['rx_packets'] > 0, report['veth']
    # no message lost: from its first on, the recorder got every message of every topic (their
    # DDS sequence numbers without a gap, up to the publisher's last), and it heard the run:
    # the plant's topics from before the start, the others from their first message (or the
    # first after the publisher matched the recorder, if discovery on host B took that long)
    assert messages.keys() == {t for t in recording['counts'] if t.startswith('/rig')}
    for topic, m in messages.items():
        assert m['lost'] == 0 and m['recorded'] == m['published_from_first'] > 0, (topic, m)
        if topic.split('/', 2)[-1] in PLANT_TOPICS:
            assert m['first_before_start_s'] > 0, (topic, m)
        else:
            assert m['first'] <= m['matched_at'] + 1, (topic, m)
    # every loop closed across the link
    for ns, loop in report['loops'].items():
        assert loop['setpoint_final'] == pytest.approx(loop['target']), (ns, loop)
        assert loop['error'] < ERROR_LIMIT_M, (ns, loop)


if __name__ == '__main__':
    if sys.argv[1:2] == ['session']:
        raise SystemExit(session_main(sys.argv[2:]))
    raise SystemExit(f'usage: {sys.argv[0]} session BAG RESULT_JSON CYLINDERS')
