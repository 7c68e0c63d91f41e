"""Two test hosts on one machine: network namespaces joined by a veth pair (ROS-free).

:class:`HostPair` creates two network namespaces, each with its loopback and one end of a
veth pair, addressed from ``198.51.100.0/24`` (TEST-NET-2, RFC 5737: never routed
anywhere). The pair is created inside the first namespace with its peer end in the second,
so no end of it ever exists in the machine's own namespace; nothing of the machine's own
interfaces is read but their counters. A namespace has no route beyond its /24 (and the
multicast block on its veth, for DDS's discovery): a process in it can reach the other
namespace and nothing else. IPv6 is off in both, so the veth carries only IPv4 (ARP and
what the processes send).

:meth:`HostPair.command` prefixes a command with ``ip netns exec NS`` (which execs it: the
child's PID is the command's, so signals go to it); :func:`dds_environment` is the
environment of a Fast DDS participant on one of the hosts (UDPv4 only: no shared memory,
which namespaces on one machine would share through ``/dev/shm``; discovery on the link:
``ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET`` with the other host as ``ROS_STATIC_PEERS``).
:meth:`HostPair.close` ends what still runs in the namespaces (by PID: ``ip netns pids``)
and deletes them, which deletes the veth pair.

Needs root (``CAP_NET_ADMIN``) and iproute2's ``ip``; :class:`NamespaceError` says why
when the namespaces cannot be made. ``docs/DISTRIBUTED.md`` has the recipe.
"""

from __future__ import annotations

import ipaddress
import json
import os
import shutil
import signal
import subprocess
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

__all__ = [
    'HostPair',
    'NamespaceError',
    'dds_environment',
    'host_transmit_counters',
    'namespace_exists',
    'network_namespace',
    'socket_buffer_limit',
    'udp_addresses',
]

#: TEST-NET-2 (RFC 5737): documentation addresses, never routed anywhere.
NETWORK = ipaddress.ip_network('198.51.100.0/24')
PREFIX_LENGTH = NETWORK.prefixlen
#: The environment variables of other DDS configurations that :func:`dds_environment` drops.
_FOREIGN_DDS_VARIABLES = (
    'FASTRTPS_DEFAULT_PROFILES_FILE',
    'FASTDDS_DEFAULT_PROFILES_FILE',
    'RMW_FASTRTPS_USE_QOS_FROM_XML',
    'ROS_DISCOVERY_SERVER',
    'ROS_SUPER_CLIENT',
    'ROS_LOCALHOST_ONLY',
    'CYCLONEDDS_URI',
)


class NamespaceError(RuntimeError):
    """The namespaces or the veth pair could not be made (not root, no ``ip netns``, ...)."""


def _ip(*args: str, check: bool = True) -> subprocess.CompletedProcess[str]:
    """``ip ARGS`` (iproute2); raises :class:`NamespaceError` with its message on failure."""
    ip = shutil.which('ip') or '/usr/sbin/ip'
    try:
        result = subprocess.run(
            [ip, *args], capture_output=True, text=True, timeout=30, stdin=subprocess.DEVNULL
        )
    except (OSError, subprocess.TimeoutExpired) as error:
        raise NamespaceError(f'ip {" ".join(args)}: {error}') from error
    if check and result.returncode != 0:
        raise NamespaceError(
            f'ip {" ".join(args)} failed ({result.returncode}): '
            f'{(result.stderr or result.stdout).strip()}'
        )
    return result


@dataclass(frozen=True)
class Host:
    """One end: its namespace, its veth end and its address."""

    namespace: str
    interface: str
    address: str


@dataclass
class HostPair:
    """Two namespaces ``<prefix>-a`` and ``<prefix>-b`` joined by a veth pair (module docstring).

    ``prefix`` should be unique on the machine (the tests put their PID in it); an existing
    namespace of that name is an error, never reused. A context manager: :meth:`close` at the
    end, also on an exception.
    """

    prefix: str
    addresses: tuple[str, str] = (str(NETWORK[1]), str(NETWORK[2]))  # 198.51.100.1 and .2
    hosts: tuple[Host, Host] = field(init=False)

    def __post_init__(self) -> None:
        a, b = f'{self.prefix}-a', f'{self.prefix}-b'
        self.hosts = (Host(a, 'veth-a', self.addresses[0]), Host(b, 'veth-b', self.addresses[1]))
        self._made: list[str] = []
        try:
            self._create()
        except BaseException:
            self.close()
            raise

    @property
    def a(self) -> Host:
        return self.hosts[0]

    @property
    def b(self) -> Host:
        return self.hosts[1]

    def _create(self) -> None:
        if os.geteuid() != 0:
            raise NamespaceError(
                f'network namespaces need root (CAP_NET_ADMIN); this runs as uid {os.geteuid()}'
            )
        existing = _ip('netns', 'list').stdout.split()
        for host in self.hosts:
            if host.namespace in existing:
                raise NamespaceError(f'network namespace {host.namespace} exists already')
        for host in self.hosts:
            _ip('netns', 'add', host.namespace)
            self._made.append(host.namespace)
        a, b = self.hosts
        # made inside a, its peer end inside b: never an interface of the machine's namespace
        _ip(
            '-n', a.namespace, 'link', 'add', a.interface, 'type', 'veth',
            'peer', 'name', b.interface, 'netns', b.namespace,
        )  # fmt: skip
        for host in self.hosts:
            ns = host.namespace
            for key in ('all', 'default'):
                self.run(host, 'sysctl', '-q', '-w', f'net.ipv6.conf.{key}.disable_ipv6=1')
            _ip('-n', ns, 'link', 'set', 'lo', 'up')
            _ip('-n', ns, 'addr', 'add', f'{host.address}/{PREFIX_LENGTH}', 'dev', host.interface)
            _ip('-n', ns, 'link', 'set', host.interface, 'up')
            # DDS's discovery multicast (239.255.0.1) leaves by the veth: there is no other way
            _ip('-n', ns, 'route', 'add', '224.0.0.0/4', 'dev', host.interface)

    def command(self, host: Host, argv: Sequence[str]) -> list[str]:
        """``argv`` run in ``host``'s namespace (``ip netns exec``, which execs ``argv``)."""
        return [shutil.which('ip') or '/usr/sbin/ip', 'netns', 'exec', host.namespace, *argv]

    def run(self, host: Host, *argv: str) -> subprocess.CompletedProcess[str]:
        """Run ``argv`` in ``host``'s namespace to its end; raises with its output on failure."""
        result = subprocess.run(
            self.command(host, argv),
            capture_output=True,
            text=True,
            timeout=30,
            stdin=subprocess.DEVNULL,
        )
        if result.returncode != 0:
            raise NamespaceError(
                f'{" ".join(argv)} in {host.namespace} failed ({result.returncode}): '
                f'{(result.stderr or result.stdout).strip()}'
            )
        return result

    def interfaces(self, host: Host) -> list[str]:
        """The interfaces in ``host``'s namespace (``lo`` and its veth end, nothing else)."""
        links = json.loads(_ip('-n', host.namespace, '-j', 'link', 'show').stdout or '[]')
        return [link['ifname'] for link in links]

    def counters(self, host: Host) -> dict[str, int]:
        """``host``'s veth end: packets and bytes sent and received (``ip -s link``)."""
        links = json.loads(
            _ip('-n', host.namespace, '-j', '-s', 'link', 'show', 'dev', host.interface).stdout
        )
        stats = links[0]['stats64']
        return {
            'tx_packets': int(stats['tx']['packets']),
            'tx_bytes': int(stats['tx']['bytes']),
            'rx_packets': int(stats['rx']['packets']),
            'rx_bytes': int(stats['rx']['bytes']),
        }

    def udp_statistics(self, host: Host) -> dict[str, int]:
        """``host``'s UDP counters (``/proc/net/snmp`` in its namespace: datagrams in and out,
        ``RcvbufErrors``: dropped for a full socket buffer, which DDS's reliability resends)."""
        lines = [
            line.split()
            for line in self.run(host, 'cat', '/proc/net/snmp').stdout.splitlines()
            if line.startswith('Udp:')
        ]
        return {key: int(value) for key, value in zip(lines[0][1:], lines[1][1:], strict=True)}

    def pids(self, host: Host) -> list[int]:
        """The PIDs of the processes in ``host``'s namespace (``ip netns pids``)."""
        result = _ip('netns', 'pids', host.namespace, check=False)
        return [int(p) for p in result.stdout.split() if p.isdigit()]

    def close(self, timeout_s: float = 5.0) -> None:
        """End what still runs in the namespaces (SIGTERM, then SIGKILL), then delete them."""
        for sig in (signal.SIGTERM, signal.SIGKILL):
            left = [p for ns in self._made for p in self.pids(self._host(ns))]
            if not left:
                break
            for pid in left:
                try:
                    os.kill(pid, sig)
                except ProcessLookupError:
                    pass
            deadline = time.monotonic() + timeout_s
            while time.monotonic() < deadline and any(
                self.pids(self._host(ns)) for ns in self._made
            ):
                time.sleep(0.05)
        errors = []
        for ns in reversed(self._made):
            result = _ip('netns', 'delete', ns, check=False)
            if result.returncode != 0 and ns in _ip('netns', 'list').stdout.split():
                errors.append(f'{ns}: {result.stderr.strip()}')
        self._made.clear()
        if errors:
            raise NamespaceError('could not delete ' + '; '.join(errors))

    def _host(self, namespace: str) -> Host:
        return next(h for h in self.hosts if h.namespace == namespace)

    def __enter__(self) -> HostPair:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def network_namespace(pid: int | str = 'self') -> str:
    """The network namespace of process ``pid`` (``/proc/PID/ns/net``: ``net:[4026531840]``)."""
    return os.readlink(f'/proc/{pid}/ns/net')


def udp_addresses(pid: int) -> set[str]:
    """The local IPv4 addresses of the UDP sockets in process ``pid``'s network namespace.

    From ``/proc/PID/net/udp`` (the namespace's view): the addresses sockets are bound to
    (``0.0.0.0`` for any address of that namespace).
    """
    out = set()
    for line in Path(f'/proc/{pid}/net/udp').read_text().splitlines()[1:]:
        local = line.split()[1].split(':')[0]
        out.add('.'.join(str(b) for b in reversed(bytes.fromhex(local))))
    return out


def namespace_exists(name: str) -> bool:
    """Whether the network namespace ``name`` exists (``ip netns list``)."""
    return name in _ip('netns', 'list', check=False).stdout.split()


def host_transmit_counters() -> dict[str, dict[str, int]]:
    """Packets and bytes sent by each interface of this machine's own namespace.

    Every interface but ``lo`` and veth ends (another session's test hosts), from
    ``/sys/class/net/<if>/statistics``.
    """
    links = json.loads(_ip('-j', '-d', 'link', 'show').stdout or '[]')
    out: dict[str, dict[str, int]] = {}
    for link in links:
        name = link['ifname']
        if name == 'lo' or link.get('linkinfo', {}).get('info_kind') == 'veth':
            continue
        statistics = Path('/sys/class/net') / name / 'statistics'
        out[name] = {
            key: int((statistics / key).read_text().strip()) for key in ('tx_packets', 'tx_bytes')
        }
    return out


def socket_buffer_limit() -> int:
    """The largest socket buffer an unprivileged ``setsockopt`` gets [bytes].

    The smaller of ``net.core.rmem_max`` and ``wmem_max`` (read, never changed).
    """
    sizes = []
    for name in ('rmem_max', 'wmem_max'):
        try:
            sizes.append(int(Path(f'/proc/sys/net/core/{name}').read_text().strip()))
        except (OSError, ValueError):
            sizes.append(212992)  # Linux's default
    return min(sizes)


def dds_environment(
    base: Mapping[str, str],
    *,
    peer: str,
    domain_id: int,
    range_: str = 'SUBNET',
    sockets_size: int | None = None,
) -> dict[str, str]:
    """The environment of a Fast DDS participant on one host of a :class:`HostPair`.

    ``base`` without other DDS configurations (profiles files, discovery servers), with
    Fast DDS's built-in transports UDPv4 only (no shared memory, so every message between the
    hosts crosses the veth), discovery ``range_`` (default ``SUBNET``: multicast on the link)
    and ``peer``, the other host's address, as ``ROS_STATIC_PEERS`` (unicast discovery, as
    across a network without multicast). ``sockets_size``: the UDP sockets' send and receive
    buffers [bytes] (default: 4 MiB, or :func:`socket_buffer_limit` if smaller): Linux's
    default (208 KiB) holds a few tens of milliseconds of a 1 kHz rig; a receiver that is not
    scheduled for longer drops datagrams, which the reliable topics must then resend.
    """
    if sockets_size is None:
        sockets_size = min(4 * 2**20, socket_buffer_limit())
    env = {k: v for k, v in base.items() if k not in _FOREIGN_DDS_VARIABLES}
    env.update(
        {
            'RMW_IMPLEMENTATION': 'rmw_fastrtps_cpp',
            'FASTDDS_BUILTIN_TRANSPORTS': f'UDPv4?sockets_size={int(sockets_size)}',
            'ROS_AUTOMATIC_DISCOVERY_RANGE': range_,
            'ROS_STATIC_PEERS': peer,
            'ROS_DOMAIN_ID': str(domain_id),
        }
    )
    return env
