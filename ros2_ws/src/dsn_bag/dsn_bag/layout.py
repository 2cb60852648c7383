"""What a dsn_nav bag holds: the topics of a scenario, their types and QoS, the log time.

A run's bag is a rosbag2 directory (``metadata.yaml`` + one ``.mcap``, ROS 2 CDR, ``ros2msg``
schemas embedded) with one connection per topic of the system (docs/PROTOCOL.md):

============================  ====================================  =============================
topic (relative)              type                                  log time
============================  ====================================  =============================
``sensor_<i>/measurement``    ``dsn_interfaces/msg/Measurement``    ``t * dt``, ``t`` = the
``sensor_<i>/consensus``      ``dsn_interfaces/msg/Consensus``      message's ``step`` field
``sensor_<i>/estimate``       ``dsn_interfaces/msg/Estimate``
``report``                    ``dsn_interfaces/msg/Report``
``task``                      ``dsn_interfaces/msg/TaskSwitch``
``control``                   ``dsn_interfaces/msg/Control``
``trigger_status``            ``dsn_interfaces/msg/TriggerStatus``
``ground_truth``              ``dsn_interfaces/msg/GroundTruth``
``mission_end``               ``dsn_interfaces/msg/MissionEnd``
``reconfiguration``           ``dsn_interfaces/msg/Reconfiguration``
``ready``, ``start``          ``dsn_interfaces/msg/Ready``, ``Start`` step 1
``/clock``                    ``rosgraph_msgs/msg/Clock``           its own stamp (``t * dt``)
``/diagnostics``,             ``diagnostic_msgs/msg/DiagnosticArray`` the latest log time
``rejections``                                                      written before them
``estimate/odometry``,        ``nav_msgs/msg/Odometry``             their header stamp (``t * dt``)
``ground_truth/odometry``
``markers``                   ``visualization_msgs/msg/MarkerArray``
``path``                      ``nav_msgs/msg/Path``
============================  ====================================  =============================

The last four are the standard views of :mod:`dsn_msgs_py.views` (not authenticated).

Every frame is recorded as it was on the wire: sealed (its ``auth_tag`` field holds the
HMAC-SHA256 of the run's key; ``dsn-nav replay verify --key FILE`` checks every tag).

The run is described by ``metadata.yaml``'s ``custom_data`` (also in the MCAP's ``rosbag2``
metadata record): :data:`META_SCENARIO_YAML` (the scenario file's text), :data:`META_SEED`,
:data:`META_BOUNDS`, ... so a bag is self-describing.

Until the bag is finalized its directory also holds :data:`RUN_FILE` (the run description,
written when the bag is opened) and the ``.mcap`` file has no summary section; a bag whose
recorder was killed is rebuilt from the two by ``dsn-nav replay repair`` (:mod:`dsn_bag.repair`).

The bag embeds every type's ``ros2msg`` schema (the ``.msg`` text of ``dsn_interfaces`` and of
the standard types they use), so a reader needs no type registration of its own.
"""

from __future__ import annotations

from dataclasses import dataclass
import importlib
import os
from pathlib import Path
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
import yaml

from dsn_bag.errors import BagError
from dsn_core.scenario import Scenario
from dsn_msgs_py import topics
from dsn_msgs_py.messages import clock_ns, type_name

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
#: Real time: the run's rate (a multiple of the scenario's own; absent: lock-step).
META_RATE = 'dsn_nav.realtime_rate'
#: A run with receipts (real time, emulated loss): the window K of the robot's realised-pattern
#: bound (SPEC 5.6; absent: dsn_core.bounds.DEFAULT_WINDOW, as bags before it was recorded).
META_WINDOW = 'dsn_nav.window'
#: The recorder's BLAS thread count (:mod:`dsn_core.blas`; every node of ``scripts/launch.sh``
#: has the same environment): large networks' products round by it, and ``replay verify``
#: recomputes with it (absent: not recorded, verify uses its own).
META_BLAS_THREADS = 'dsn_nav.blas_threads'
#: A run stopped because a state stopped being finite (SPEC 8; ``simulate``'s rule): the step
#: whose states were not (absent: the run did not diverge). Messages of that step on were
#: sent while the nodes were being stopped; ``replay verify`` checks the stop, not them.
META_DIVERGED_AT = 'dsn_nav.diverged_at'
#: Set by ``dsn-nav replay repair`` on a bag it rebuilt: ``'true'``, and how many complete
#: messages it recovered from the damaged file.
META_REPAIRED = 'dsn_nav.repaired'
META_RECOVERED = 'dsn_nav.recovered_messages'
#: The run description (``custom_data``) as the recorder knew it when it opened the bag, in a
#: file of its own in the bag directory (``{'custom_data': {...}}``, YAML), so it survives a
#: recorder that is killed before it writes ``metadata.yaml``. Readers ignore it (rosbags reads
#: the files ``metadata.yaml`` lists, MCAP readers the one ``.mcap`` file); the writer removes
#: it once ``metadata.yaml`` is written.
RUN_FILE = 'dsn_nav_run.yaml'
#: Version of this layout (bump when a bag written by older code cannot be read).
FORMAT = '2'


@dataclass(frozen=True)
class TopicSpec:
    """One topic of the system: relative ``name``, message ``kind``, type, offered QoS."""

    name: str
    kind: str
    msgtype: str
    qos: QoSProfile


def has_consensus(sc: Scenario, i: int) -> bool:
    """Whether sensor ``i`` publishes consensus values (it has a neighbour in some network)."""
    return any(t.network.neighbours(i) for t in sc.tasks if i in t.network.members)


def _spec(name: str, kind: str) -> TopicSpec:
    return TopicSpec(name, kind, type_name(topics.TYPES[kind]), topics.QOS[kind])


def topic_specs(sc: Scenario) -> list[TopicSpec]:
    """Every topic of a run of ``sc`` (the order the bag's connections are made in)."""
    fixed = [topics.READY, topics.START, topics.TASK, topics.REPORT, topics.CONTROL,
             topics.TRIGGER_STATUS, topics.GROUND_TRUTH, topics.MISSION_END, topics.TIMING,
             topics.RECONFIG,
             topics.REJECTIONS, topics.DIAGNOSTICS, *topics.VIEWS]
    out = [_spec(topics.CLOCK, topics.CLOCK)]
    out += [_spec(name, name) for name in fixed]
    for i in sc.sensor_ids:
        out.append(_spec(topics.measurement_topic(i), 'measurement'))
        if has_consensus(sc, i):
            out.append(_spec(topics.consensus_topic(i), 'consensus'))
        out.append(_spec(topics.estimate_topic(i), 'estimate'))
    return out


def resolve(name: str, namespace: str) -> str:
    """The absolute name of relative topic ``name`` in node namespace ``namespace``."""
    if name.startswith('/'):
        return name
    ns = namespace.rstrip('/')
    return f'{ns}/{name}' if ns else f'/{name}'


def relative(name: str, namespace: str) -> str:
    """Inverse of :func:`resolve` (``/clock`` and ``/diagnostics`` stay absolute)."""
    if name in (topics.CLOCK, topics.DIAGNOSTICS):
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


#: Where the standard views' ``builtin_interfaces/Time`` stamp starts in the CDR frame: right
#: after the encapsulation (Odometry, Path: a Header first) or after the sequence length
#: (MarkerArray: the first marker's header; the robot's arrays are never empty).
STAMP_OFFSET = {topics.ODOM_ESTIMATE: 4, topics.ODOM_TRUTH: 4, topics.PATH: 4,
                topics.MARKERS: 8}
_STAMP = struct.Struct('<iI')


def cdr_stamp_ns(kind: str, raw: bytes | memoryview) -> int | None:
    """The header stamp (ns) of a serialized standard view of ``kind``
    (:data:`STAMP_OFFSET`), None when the frame is too short to hold one."""
    at = STAMP_OFFSET[kind]
    if len(raw) < at + _STAMP.size:
        return None
    if at == 8 and struct.unpack_from('<I', raw, 4)[0] == 0:  # an empty MarkerArray
        return None
    sec, nanosec = _STAMP.unpack_from(raw, at)
    return sec * 1_000_000_000 + nanosec


def cdr_clock_ns(raw: bytes | memoryview) -> int:
    """The stamp (ns) of a CDR-serialized ``rosgraph_msgs/Clock``."""
    ns = clock_ns(bytes(raw))
    if ns is None:
        raise BagError(f'not a CDR Clock ({len(raw)} bytes)')
    return ns


def save_run_file(bag: Path, custom: dict[str, str]) -> Path:
    """Write the run description ``custom`` as ``bag/``:data:`RUN_FILE`, atomically (a
    temporary file, flushed to disk, then renamed over): a reader sees the whole file or none."""
    dst = bag / RUN_FILE
    tmp = bag / f'.{RUN_FILE}.tmp'
    text = yaml.safe_dump({'custom_data': dict(custom)}, sort_keys=False, allow_unicode=True)
    with open(tmp, 'w', encoding='utf-8') as fh:
        fh.write(text)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, dst)
    return dst


def load_run_file(bag: Path) -> dict[str, str]:
    """The run description in ``bag/``:data:`RUN_FILE`; :class:`BagError` (one line) when it
    is missing or is not a dsn_nav run description."""
    src = bag / RUN_FILE
    try:
        doc = yaml.safe_load(src.read_text(encoding='utf-8'))
    except FileNotFoundError:
        raise BagError(f'{bag}: no {RUN_FILE} (the run description a dsn_nav recorder writes '
                       'when it opens a bag): not a dsn_nav bag, or recorded before dsn_bag '
                       'wrote one') from None
    except (OSError, yaml.YAMLError) as exc:
        raise BagError(f'{src}: unreadable run description: {exc}') from None
    custom = doc.get('custom_data') if isinstance(doc, dict) else None
    if not isinstance(custom, dict) or not all(
            isinstance(k, str) and isinstance(v, str) for k, v in custom.items()):
        raise BagError(f'{src}: not a run description (no custom_data mapping of strings)')
    if META_SCENARIO_YAML not in custom:
        raise BagError(f'{src}: not a dsn_nav run description (no {META_SCENARIO_YAML})')
    return dict(custom)
