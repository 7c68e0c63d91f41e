"""The topic table of the product contract (docs/ARCHITECTURE.md, "Topics") as data.

Topic names are relative, so a namespace (``__ns:=/rig1``) moves a whole rig;
only ``/clock`` is absolute. This module never imports rclpy: the ROS-less
tools (``simulate``, ``metrics``, ``plot``) use it as well as the nodes.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = [
    'BOOL',
    'CLOCK',
    'CLOCK_TOPIC',
    'FAULT_EVENTS',
    'FLOAT64',
    'FLUID_PRESSURE',
    'JOINT_NAME',
    'JOINT_STATE',
    'HEADER',
    'RIG_TOPICS',
    'RUN_TOPICS',
    'START',
    'STRING',
    'TOPICS',
    'TOPIC_TYPES',
    'Topic',
    'normalize_namespace',
    'resolve',
    'topics_markdown',
]

FLOAT64 = 'std_msgs/msg/Float64'
BOOL = 'std_msgs/msg/Bool'
JOINT_STATE = 'sensor_msgs/msg/JointState'
FLUID_PRESSURE = 'sensor_msgs/msg/FluidPressure'
CLOCK = 'rosgraph_msgs/msg/Clock'
HEADER = 'std_msgs/msg/Header'
STRING = 'std_msgs/msg/String'

#: The joint name in ``encoder/position`` and ``piston/state``.
JOINT_NAME = 'piston'

CLOCK_TOPIC = '/clock'


@dataclass(frozen=True)
class Topic:
    """One row of the topic table.

    Attributes:
        name: Topic name, relative (``'setpoint'``) or absolute (``'/clock'``).
        msgtype: ROS 2 message type name, e.g. ``'std_msgs/msg/Float64'``.
        stamped: Whether the message carries a ``header.stamp`` (the time at
            which the value holds); otherwise the bag log time is its time.
        meaning: Short description with units.
    """

    name: str
    msgtype: str
    stamped: bool
    meaning: str


#: The rig topics (relative names), in the causal order of one control step,
#: followed by ``/clock``.
TOPICS: tuple[Topic, ...] = (
    Topic('setpoint', FLOAT64, False, 'target piston position [m], or force [N] in force mode'),
    Topic('encoder/position', JOINT_STATE, True, 'reported piston position [m], joint piston'),
    Topic('chamber_a/pressure', FLUID_PRESSURE, True, 'chamber a absolute pressure [Pa]'),
    Topic('chamber_b/pressure', FLUID_PRESSURE, True, 'chamber b absolute pressure [Pa]'),
    Topic('supply/pressure', FLUID_PRESSURE, True, 'supply absolute pressure [Pa]'),
    Topic(
        'piston/state',
        JOINT_STATE,
        True,
        'ground truth position [m], velocity [m/s], effort = net pneumatic force [N]',
    ),
    Topic('control_effort', FLOAT64, False, 'controller output u in [-1, 1]'),
    Topic('valve_a/duty_cycle', FLOAT64, False, 'PWM duty cycle of valve a in [0, 1]'),
    Topic('valve_b/duty_cycle', FLOAT64, False, 'PWM duty cycle of valve b in [0, 1]'),
    Topic('valve_a/gate', BOOL, False, 'solenoid of valve a energised'),
    Topic('valve_b/gate', BOOL, False, 'solenoid of valve b energised'),
    Topic(CLOCK_TOPIC, CLOCK, False, 'simulated time for use_sim_time'),
)

#: The run's own topics, beside the loop: reliable and transient local (latched: a node or a
#: recorder that joins later still gets them), not written as bag topics. ``start``: the
#: experiment starts (t = 0) at ``header.stamp`` (a zero stamp: when received); a plant and a
#: reference with ``wait_for_start`` hold until then (``pneumatic-rig run`` sends it once the
#: graph is matched). ``fault_events``: what the plant applied, one JSON object a message; a
#: recorder keeps them in the bag's metadata (``pneumatic_rig.fault_events``).
START = Topic(
    'start',
    HEADER,
    True,
    'run start: t = 0 at header.stamp (zero stamp: on receipt); latched',
)
FAULT_EVENTS = Topic(
    'fault_events',
    STRING,
    False,
    'each fault start and end the plant applied, JSON {t_s, event, kind, target, value}; latched',
)
RUN_TOPICS: tuple[Topic, ...] = (START, FAULT_EVENTS)

#: Relative names of the rig topics (everything but ``/clock``).
RIG_TOPICS: tuple[str, ...] = tuple(t.name for t in TOPICS if t.name != CLOCK_TOPIC)

#: Topic name → ROS type name.
TOPIC_TYPES: dict[str, str] = {t.name: t.msgtype for t in TOPICS}


def normalize_namespace(namespace: str | None) -> str:
    """Return ``namespace`` as ``''`` (root) or ``'/a/b'`` (leading, no trailing slash).

    ``None``, ``''`` and ``'/'`` are the root namespace; ``'rig1'``, ``'/rig1'``
    and ``'/rig1/'`` all become ``'/rig1'``.
    """
    if not namespace:
        return ''
    parts = [p for p in namespace.split('/') if p]
    return '/' + '/'.join(parts) if parts else ''


def resolve(name: str, namespace: str | None = '') -> str:
    """Return the absolute topic name of ``name`` under ``namespace``.

    >>> resolve('setpoint', '/rig1')
    '/rig1/setpoint'
    >>> resolve('setpoint')
    '/setpoint'
    >>> resolve('/clock', '/rig1')
    '/clock'
    """
    if name.startswith('/'):
        return name
    return f'{normalize_namespace(namespace)}/{name}'


def topics_markdown() -> str:
    """The topic table as Markdown (docs/ARCHITECTURE.md holds it; a test keeps them equal)."""
    rows = ['| topic | type | stamped | meaning |', '|---|---|---|---|']
    for topic in TOPICS + RUN_TOPICS:
        stamped = 'yes' if topic.stamped else 'no (bag time)'
        rows.append(f'| `{topic.name}` | `{topic.msgtype}` | {stamped} | {topic.meaning} |')
    return '\n'.join(rows) + '\n'
