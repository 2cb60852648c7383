"""Topic names, QoS profiles and message types of the dsn_nav protocol (docs/PROTOCOL.md).

Every name except ``/clock`` and ``/diagnostics`` is *relative*, so a node namespace
(``--ros-args -r __ns:=/run1``) moves the whole system; ``/clock`` is absolute because
``use_sim_time`` listens there, ``/diagnostics`` because the ROS diagnostics tools do.

One topic per message kind (two endpoints of different types on one topic in one Context fail
in rmw_fastrtps with "invalid allocator"), and one consensus topic per sensor, subscribed only by
that sensor's graph neighbours (and optionally the recorder, for message counts).
"""

from __future__ import annotations

from diagnostic_msgs.msg import DiagnosticArray
from dsn_interfaces import msg as wire
from nav_msgs.msg import Odometry, Path
from rclpy.duration import Duration
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    LivelinessPolicy,
    QoSProfile,
    ReliabilityPolicy,
)
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Empty
from visualization_msgs.msg import MarkerArray

#: The robot's task message ``M`` (hand-over), to ``V_eta | V_eta+1``.
TASK = 'task'
#: The reporting sensor's estimate ``x_hat_s(t)`` to the robot.
REPORT = 'report'
#: The robot's control ``u(t)`` (with the task epoch decided for ``t``) to the plant.
CONTROL = 'control'
#: The robot's per-step event trigger (``dsn_interfaces/TriggerStatus``: ``f, h_e, h_c, g_e,
#: g_c, eta, dwell``, ...).
TRIGGER_STATUS = 'trigger_status'
#: Every node's health (``diagnostic_msgs/DiagnosticArray``, one status per node at about 1 Hz,
#: as robot_localization publishes it): absolute, where the ROS diagnostics tools listen.
DIAGNOSTICS = '/diagnostics'
#: The plant's true state ``x(t)`` (simulation only).
GROUND_TRUTH = 'ground_truth'
#: The plant's end-of-mission message (last step, complete or not).
MISSION_END = 'mission_end'
#: The plant's timing of each step of a real-time run (``dsn_interfaces/StepTiming``).
TIMING = 'timing'
#: Simulated time ``t * T`` (rosgraph_msgs/Clock).
CLOCK = '/clock'
#: Start-up barrier: every node but the robot says its endpoints have matched ...
READY = 'ready'
#: ... and the robot, having heard from every node, releases step 1.
START = 'start'
#: Every node's rejected-message counts by reason (diagnostic_msgs/DiagnosticArray), published
#: only when they change (besides the 1 Hz status on ``/diagnostics``: every rejection is
#: reported at once, and the bag's count check needs an event-driven topic).
REJECTIONS = 'rejections'
#: The robot's crash-fault announcements (``reconfig``): to every sensor and the recorder.
RECONFIG = 'reconfiguration'

# Standard views (dsn_msgs_py.views: frames, the bound convention, throttling). Not protocol:
# no node subscribes to them; they are standard types without an auth_tag, not authenticated.
#: The robot's estimate ``x_hat_s(t)`` (nav_msgs/Odometry, frame ``map``; the certified bound
#: ``h_e`` as ``pose.covariance`` = ``h_e^2`` on the position diagonal), every step.
ODOM_ESTIMATE = 'estimate/odometry'
#: The plant's true state ``x(t)`` (nav_msgs/Odometry, frame ``map``), every step.
ODOM_TRUTH = 'ground_truth/odometry'
#: Target discs, the certified error disc, the network in force (visualization_msgs/
#: MarkerArray), throttled to 0.1 s of simulated time.
MARKERS = 'markers'
#: The estimate's travelled path (nav_msgs/Path), throttled like the markers.
PATH = 'path'
#: The standard view topics (their kinds are their full relative names).
VIEWS = (ODOM_ESTIMATE, ODOM_TRUTH, MARKERS, PATH)


def alive_topic(role: str) -> str:
    """The liveliness topic of node ``role`` (``sensor_<id>``, ``robot``, ``plant``): nothing
    is ever published on it; its writer's DDS liveliness (:data:`ALIVE_QOS`) tells the
    watchers that the process is still there (docs/RELIABILITY.md, crash faults)."""
    return f'alive/{role}'


def measurement_topic(sensor_id: int) -> str:
    """The plant's measurement ``y_i(t)`` for sensor ``sensor_id``."""
    return f'sensor_{sensor_id}/measurement'


def consensus_topic(sensor_id: int) -> str:
    """Sensor ``sensor_id``'s consensus values ``x_bar_{i,l}(t)``, ``l = 0..L-1``."""
    return f'sensor_{sensor_id}/consensus'


def estimate_topic(sensor_id: int) -> str:
    """Sensor ``sensor_id``'s estimate ``x_hat_i(t)`` (for the recorder)."""
    return f'sensor_{sensor_id}/estimate'


#: Depth hint of the reliable histories. Lock-step bounds how far a writer can run ahead of a
#: lock-step reader: a sensor is at most one consensus round ahead of a neighbour, the plant
#: and the robot one step ahead of anyone. The recorder is a pure sink that may lag, and it
#: records *every* topic into the run's bag (dsn_bag): so every topic is KEEP_ALL, and a slow
#: recorder throttles the writers instead of losing samples. (Measured: with keep-last 64 on
#: the lock-step topics and keep-last 1 on /clock, a recorder slowed down by a loaded machine
#: lost ~100 consensus messages per sensor and 33 clock samples of a seed run.)
DEPTH = 64

#: Lock-step traffic (measurement, consensus, report, task): reliable, volatile, keep all.
STEP_QOS = QoSProfile(history=HistoryPolicy.KEEP_ALL, depth=DEPTH,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)

#: Traffic the recorder must not lose (ground truth, estimates, diagnostics, mission end):
#: reliable, volatile, keep all.
SINK_QOS = QoSProfile(history=HistoryPolicy.KEEP_ALL, depth=DEPTH,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)

#: ``/clock``: reliable, keep all (time itself needs only the last sample, but the bag records
#: every one; a keep-last-1 writer dropped samples a lagging recorder had not acknowledged).
CLOCK_QOS = QoSProfile(history=HistoryPolicy.KEEP_ALL, depth=1,
                       reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.VOLATILE)

#: The start-up barrier (``ready``, ``start``): reliable and TRANSIENT_LOCAL, so that a node
#: whose discovery completes late still gets the one sample each writer sends; KEEP_ALL because
#: the robot's reader receives one ``ready`` from every node (keep-last 1 kept only the last).
BARRIER_QOS = QoSProfile(history=HistoryPolicy.KEEP_ALL, depth=DEPTH,
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)

#: Lease of the liveliness topics (s): a process that is killed or hung (stopped) is reported
#: lost by the middleware within about this long (docs/RELIABILITY.md). The middleware asserts
#: a live writer every 2/3 of it, so one lost announcement on a lossy link is a loss; the
#: verdict (dsn_runtime.runtime.LIVELINESS_CONFIRM) waits for several more in a row.
LIVELINESS_LEASE = 0.25

#: The liveliness topics: AUTOMATIC liveliness (asserted by the DDS participant's own threads,
#: not by Python), so a busy but live node is never declared dead; a dead or stopped one is.
ALIVE_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                       reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.VOLATILE,
                       liveliness=LivelinessPolicy.AUTOMATIC,
                       liveliness_lease_duration=Duration(seconds=LIVELINESS_LEASE))

#: QoS per topic kind (``measurement``, ``consensus`` and ``estimate`` stand for every
#: sensor's topic of that kind).
QOS = {
    TASK: STEP_QOS,
    RECONFIG: STEP_QOS,
    'alive': ALIVE_QOS,
    REPORT: STEP_QOS,
    CONTROL: SINK_QOS,
    TRIGGER_STATUS: SINK_QOS,
    DIAGNOSTICS: QoSProfile(history=HistoryPolicy.KEEP_ALL, depth=DEPTH,
                            reliability=ReliabilityPolicy.RELIABLE,
                            durability=DurabilityPolicy.VOLATILE),
    GROUND_TRUTH: SINK_QOS,
    MISSION_END: SINK_QOS,
    TIMING: SINK_QOS,
    CLOCK: CLOCK_QOS,
    READY: BARRIER_QOS,
    START: BARRIER_QOS,
    REJECTIONS: QoSProfile(history=HistoryPolicy.KEEP_ALL, depth=DEPTH,
                           reliability=ReliabilityPolicy.RELIABLE,
                           durability=DurabilityPolicy.VOLATILE),
    'measurement': STEP_QOS,
    'consensus': STEP_QOS,
    'estimate': SINK_QOS,
    ODOM_ESTIMATE: SINK_QOS,
    ODOM_TRUTH: SINK_QOS,
    MARKERS: SINK_QOS,
    PATH: SINK_QOS,
}

#: The message type of each topic kind (as in :data:`QOS`); one type per topic.
TYPES: dict[str, type] = {
    TASK: wire.TaskSwitch,
    RECONFIG: wire.Reconfiguration,
    'alive': Empty,
    REPORT: wire.Report,
    CONTROL: wire.Control,
    TRIGGER_STATUS: wire.TriggerStatus,
    DIAGNOSTICS: DiagnosticArray,
    GROUND_TRUTH: wire.GroundTruth,
    MISSION_END: wire.MissionEnd,
    TIMING: wire.StepTiming,
    CLOCK: Clock,
    READY: wire.Ready,
    START: wire.Start,
    REJECTIONS: DiagnosticArray,
    'measurement': wire.Measurement,
    'consensus': wire.Consensus,
    'estimate': wire.Estimate,
    ODOM_ESTIMATE: Odometry,
    ODOM_TRUTH: Odometry,
    MARKERS: MarkerArray,
    PATH: Path,
}


def kind_of_topic(topic: str) -> str:
    """The kind (a key of :data:`QOS` and :data:`TYPES`) of a relative topic name or of an
    absolute one in any namespace: ``sensor_3/consensus`` -> ``consensus``,
    ``/run1/report`` -> ``report``, ``alive/robot`` -> ``alive``, ``/clock`` -> ``/clock``,
    ``/run1/ground_truth/odometry`` -> ``ground_truth/odometry``."""
    if topic in (CLOCK, DIAGNOSTICS):
        return topic
    parts = topic.strip('/').split('/')
    if '/'.join(parts[-2:]) in VIEWS:
        return '/'.join(parts[-2:])
    return 'alive' if len(parts) >= 2 and parts[-2] == 'alive' else parts[-1]
