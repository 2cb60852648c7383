"""What a dsn_nav bag holds: the topics of a scenario, their types and QoS, the log time.

A run's bag is a rosbag2 directory (``metadata.yaml`` + one ``.mcap``, ROS 2 CDR, ``ros2msg``
schemas embedded) with one connection per topic of the system (docs/PROTOCOL.md):

============================  ============================  =====================================
topic (relative)              type                          log time
============================  ============================  =====================================
``sensor_<i>/measurement``    ``std_msgs/Float64MultiArray`` ``t * dt`` of the message header
``sensor_<i>/consensus``      ``std_msgs/Float64MultiArray`` (the same for every protocol
``sensor_<i>/estimate``       ``std_msgs/Float64MultiArray`` message: ``[t, l, sender, epoch]``
``report``, ``task``,         ``std_msgs/Float64MultiArray`` starts ``data``)
``control``, ``diagnostics``,
``ground_truth``,
``mission_end``, ``ready``,
``start``
``/clock``                    ``rosgraph_msgs/Clock``        its own stamp (``t * dt``)
============================  ============================  =====================================

The run is described by ``metadata.yaml``'s ``custom_data`` (also in the MCAP's ``rosbag2``
metadata record): :data:`META_SCENARIO_YAML` (the scenario file's text), :data:`META_SEED`,
:data:`META_BOUNDS`, ... so a bag is self-describing.

Messages of other types (``rejections``: ``diagnostic_msgs/DiagnosticArray``) carry no step
header; they are logged at the latest log time written before them.

This module needs only ``rclpy.qos`` (the QoS profiles of :mod:`dsn_msgs_py.topics`).
"""

from __future__ import annotations

from dataclasses import dataclass
import importlib
import struct

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosbags.interfaces import (
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)

from dsn_bag.errors import BagError
from dsn_core.scenario import Scenario
from dsn_msgs_py import topics

FLOAT64_MULTI_ARRAY = 'std_msgs/msg/Float64MultiArray'
CLOCK_TYPE = 'rosgraph_msgs/msg/Clock'
DIAGNOSTIC_ARRAY = 'diagnostic_msgs/msg/DiagnosticArray'

#: ``custom_data`` keys of ``metadata.yaml``.
META_FORMAT = 'dsn_nav.format'
META_SCENARIO_YAML = 'dsn_nav.scenario_yaml'
META_SCENARIO_FILE = 'dsn_nav.scenario_file'
META_SCENARIO_NAME = 'dsn_nav.scenario'
META_SEED = 'dsn_nav.seed'
META_BOUNDS = 'dsn_nav.bounds'
META_DT = 'dsn_nav.dt'
META_NAMESPACE = 'dsn_nav.namespace'
META_FINISHED = 'dsn_nav.run_finished'
#: Version of this layout (bump when a bag written by older code cannot be read).
FORMAT = '1'


@dataclass(frozen=True)
class TopicSpec:
    """One topic of the system: relative ``name``, message ``kind``, type, offered QoS."""

    name: str
    kind: str
    msgtype: str
    qos: QoSProfile


def sensor_ids(sc: Scenario) -> list[int]:
    """Sensors used by some task (those that run as nodes), ascending."""
    return sorted({i for t in sc.tasks for i in t.network.members})


def has_consensus(sc: Scenario, i: int) -> bool:
    """Whether sensor ``i`` publishes consensus values (it has a neighbour in some network)."""
    return any(t.network.neighbours(i) for t in sc.tasks if i in t.network.members)


def topic_specs(sc: Scenario) -> list[TopicSpec]:
    """Every topic of a run of ``sc`` (the order the bag's connections are made in)."""
    fixed = [topics.READY, topics.START, topics.TASK, topics.REPORT, topics.CONTROL,
             topics.DIAGNOSTICS, topics.GROUND_TRUTH, topics.MISSION_END, topics.RECONFIG]
    out = [TopicSpec(topics.CLOCK, 'clock', CLOCK_TYPE, topics.QOS[topics.CLOCK])]
    out += [TopicSpec(name, name, FLOAT64_MULTI_ARRAY, topics.QOS[name]) for name in fixed]
    rejections = getattr(topics, 'REJECTIONS', None)
    if rejections is not None:
        # Every node's rejected-message counts (published only when they change).
        out.append(TopicSpec(rejections, rejections, DIAGNOSTIC_ARRAY, topics.QOS[rejections]))
    for i in sensor_ids(sc):
        out.append(TopicSpec(topics.measurement_topic(i), 'measurement', FLOAT64_MULTI_ARRAY,
                             topics.QOS['measurement']))
        if has_consensus(sc, i):
            out.append(TopicSpec(topics.consensus_topic(i), 'consensus', FLOAT64_MULTI_ARRAY,
                                 topics.QOS['consensus']))
        out.append(TopicSpec(topics.estimate_topic(i), 'estimate', FLOAT64_MULTI_ARRAY,
                             topics.QOS['estimate']))
    return out


def resolve(name: str, namespace: str) -> str:
    """The absolute name of relative topic ``name`` in node namespace ``namespace``."""
    if name.startswith('/'):
        return name
    ns = namespace.rstrip('/')
    return f'{ns}/{name}' if ns else f'/{name}'


def relative(name: str, namespace: str) -> str:
    """Inverse of :func:`resolve` (``/clock`` stays absolute)."""
    if name == topics.CLOCK:
        return name
    ns = namespace.rstrip('/') + '/'
    if name.startswith(ns):
        return name[len(ns):]
    return name.lstrip('/')


_HISTORY = {HistoryPolicy.KEEP_LAST: QosHistory.KEEP_LAST,
            HistoryPolicy.KEEP_ALL: QosHistory.KEEP_ALL}
_RELIABILITY = {ReliabilityPolicy.RELIABLE: QosReliability.RELIABLE,
                ReliabilityPolicy.BEST_EFFORT: QosReliability.BEST_EFFORT}
_DURABILITY = {DurabilityPolicy.VOLATILE: QosDurability.VOLATILE,
               DurabilityPolicy.TRANSIENT_LOCAL: QosDurability.TRANSIENT_LOCAL}


def to_bag_qos(q: QoSProfile) -> Qos:
    """The offered QoS profile of a publisher, as rosbags writes it into the metadata."""
    zero = QosTime(0, 0)
    return Qos(history=_HISTORY[q.history], depth=int(q.depth),
               reliability=_RELIABILITY[q.reliability], durability=_DURABILITY[q.durability],
               deadline=zero, lifespan=zero, liveliness=QosLiveliness.AUTOMATIC,
               liveliness_lease_duration=zero, avoid_ros_namespace_conventions=False)


def message_class(msgtype: str) -> type:
    """The rclpy message class of ``pkg/msg/Name`` (imported on demand)."""
    pkg, _, name = msgtype.split('/')
    return getattr(importlib.import_module(f'{pkg}.msg'), name)


def step_time_ns(t: int, dt: float) -> int:
    """Log time of step ``t``: ``t * dt`` seconds in ns (as :func:`encode_clock` stamps it)."""
    return round(t * dt * 1e9)


def cdr_header_t(raw: bytes | memoryview) -> int:
    """The step ``t`` (``data[0]``) of a CDR-serialized ``Float64MultiArray``, without
    deserializing it. Raises :class:`BagError` if ``raw`` is not one."""
    try:
        fmt = '<' if raw[1] & 1 else '>'
        pos = 4
        (ndims,) = struct.unpack_from(fmt + 'I', raw, pos)
        pos += 4
        for _ in range(ndims):
            (slen,) = struct.unpack_from(fmt + 'I', raw, pos)
            pos += 4 + slen
            pos += -(pos - 4) % 4
            pos += 8  # size, stride
        pos += 4  # data_offset
        (count,) = struct.unpack_from(fmt + 'I', raw, pos)
        pos += 4
        pos += -(pos - 4) % 8
        if count < 1:
            raise BagError('empty Float64MultiArray: no header')
        (t,) = struct.unpack_from(fmt + 'd', raw, pos)
    except (struct.error, IndexError) as exc:
        raise BagError(f'not a CDR Float64MultiArray: {exc}') from None
    if not t == t or t < 0 or t != int(t):
        raise BagError(f'header t = {t!r} is not a step')
    return int(t)


def cdr_clock_ns(raw: bytes | memoryview) -> int:
    """The stamp (ns) of a CDR-serialized ``rosgraph_msgs/Clock``."""
    try:
        fmt = '<' if raw[1] & 1 else '>'
        sec, nsec = struct.unpack_from(fmt + 'iI', raw, 4)
    except (struct.error, IndexError) as exc:
        raise BagError(f'not a CDR Clock: {exc}') from None
    return sec * 1_000_000_000 + nsec
