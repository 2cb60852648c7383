"""What every dsn_nav node process shares: executor choice, the spin loop, endpoint matching
and the scenario parameter.

Machine notes (rclpy 7.1 from the PyPI wheels, verified): ``rclpy.experimental.EventsExecutor``
is about ten times faster than ``SingleThreadedExecutor`` but an unbounded ``spin()`` busy-loops
and never runs a callback, so every spin here is ``spin_once(timeout_sec=...)`` in a loop;
``MultiThreadedExecutor`` is not offered (broken in this rclpy).
"""

from __future__ import annotations

from collections.abc import Callable, Collection, Iterable, Sequence
from dataclasses import dataclass
import functools
import hashlib
import json
import os
from pathlib import Path
import pickle
import sys
import time
from typing import Any, TypeVar

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    SetParametersResult,
)
import rclpy
from rclpy._rclpy_pybind11 import RCLError
from rclpy.event_handler import QoSLivelinessChangedInfo, SubscriptionEventCallbacks
from rclpy.exceptions import InvalidHandle
from rclpy.executors import Executor, ExternalShutdownException, SingleThreadedExecutor
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.publisher import Publisher
from rclpy.qos import QoSProfile
from rclpy.task import Future
from rclpy.timer import Timer

from dsn_core import faults
from dsn_core.scenario import load_scenario, Scenario
from dsn_msgs_py import messages, topics
from dsn_msgs_py import status as publishing
from dsn_msgs_py.errors import AuthError, DecodeError, REASONS
from dsn_msgs_py.messages import Auth, AUTH_KEY_ENV, Ready, Start
from dsn_runtime import realtime

#: Environment variable naming a directory: at shutdown every node process writes the number
#: of messages it published per topic to ``<dir>/<node name>.json`` (scripts/launch.sh sets it;
#: the run's summary then shows sent vs received).
COUNTS_ENV = 'DSN_COUNTS_DIR'
#: Message types whose frames carry an ``auth_tag`` (sealed and checked).
_SEALED = frozenset(messages.TYPES.values())
#: Environment variable choosing the executor of a node process: ``events`` or ``single``.
EXECUTOR_ENV = 'DSN_EXECUTOR'
EXECUTORS = ('events', 'single')
#: Timeout of one ``spin_once`` (s): bounds how long a shutdown request waits; never a step.
SPIN_TIMEOUT = 0.25
#: Period (s) of the start-up check that every endpoint of a node has matched its peers.
MATCH_PERIOD = 0.01
#: Shortest interval (s) between two rejection reports of a node (reports go out only when a
#: count changed, so a clean run sends none).
REJECTIONS_PERIOD = 0.5
#: Period (s) of every node's health status on ``/diagnostics``.
STATUS_PERIOD = 1.0
#: How often (s) a node looks whether its status is due (the period, or an idle spell:
#: :mod:`dsn_msgs_py.status`).
IDLE_TICK = 0.1
#: A lost liveliness is a suspicion, not a verdict (:meth:`LockStepNode.watch_alive`): the
#: role is taken for dead only if it has not come back alive within this long (s) after the
#: loss, and nothing arrived from it meanwhile (:meth:`LockStepNode.heard`), seen on two
#: consecutive checks :data:`CONFIRM_TICK` apart (so a watcher that was itself starved first
#: handles what is queued, a regained liveliness included). A live node whose DDS threads a
#: loaded machine delays past the 0.25 s lease comes back; a killed or stopped one does not.
#: Lease + CONFIRM = 1 s of silence: six announcement periods (every 2/3 lease), so a link
#: must lose five or six announcements in a row to fake a death (with the 0.5 s lease and
#: 0.5 s here it was two or three, and 5 % loss on a link did it about once a minute).
#: Worst case from the death: lease + CONFIRM + 2 ticks = 1.2 s.
LIVELINESS_CONFIRM = 0.75
CONFIRM_TICK = 0.1

#: A parameter's value type (:meth:`LockStepNode.param` returns the type of its default).
_Value = TypeVar('_Value', bool, int, float, str)

#: The seed scenario, found next to the workspace in a source checkout.
_REPO_SCENARIOS = Path(__file__).resolve().parents[4] / 'scenarios'


def make_executor(kind: str | None = None, *, context: rclpy.context.Context | None = None,
                  ) -> Executor:
    """The executor ``kind`` (default: ``$DSN_EXECUTOR`` or ``events``)."""
    kind = kind or os.environ.get(EXECUTOR_ENV, 'events')
    if kind == 'events':
        return EventsExecutor(context=context)
    if kind == 'single':
        return SingleThreadedExecutor(context=context)
    msg = f'{EXECUTOR_ENV} must be one of {list(EXECUTORS)}, got {kind!r}'
    raise ValueError(msg)


def spin_until(executor: Executor, future: Future, *,
               context: rclpy.context.Context | None = None,
               deadline: float | None = None) -> bool:
    """Spin ``executor`` until ``future`` is done, the context shuts down or the monotonic
    ``deadline`` passes; return whether the future is done. Never busy-waits: the C++ loop of
    ``spin_until_future_complete`` runs the callbacks, and its timeout only bounds how late a
    shutdown or the deadline is noticed."""
    while not future.done() and rclpy.ok(context=context):
        if deadline is not None and time.monotonic() >= deadline:
            break
        executor.spin_until_future_complete(future, timeout_sec=SPIN_TIMEOUT)
        if not future.done() and rclpy.ok(context=context):
            rescue(executor.get_nodes())
    return future.done()


def rescue(nodes: Iterable[Node]) -> int:
    """Take and dispatch every message already waiting in the nodes' subscriptions.

    Guard against a lost "new message" event: under load a multi-process run stalled a few
    times (out of many) with a sensor's measurement delivered (the bag has it) but its callback
    never run, and in a lock-step protocol nothing else would arrive to wake that subscription.
    Called between two bounded spins (every ``SPIN_TIMEOUT``, same thread, so never concurrently
    with a callback); normally there is nothing to take. The lock-step nodes buffer by
    ``(t, l, sender)``, so when a message is handled cannot change a result. A message whose
    event is still queued when the spin times out is also taken here (the executor's event then
    finds nothing to take), so a non-zero count does not by itself mean an event was lost.
    Returns the number of messages dispatched (and logs once per node when it is not zero).
    """
    total = 0
    for node in nodes:
        got = 0
        for sub in list(node.subscriptions):
            try:
                with sub.handle:
                    while True:
                        info = sub.handle.take_message(sub.msg_type, sub.raw)
                        if info is None:
                            break
                        sub.callback(info[0])
                        got += 1
            except InvalidHandle:
                continue
        if got and not getattr(node, '_rescue_logged', False):
            node.get_logger().info(f'took {got} waiting message(s) between two spins (the '
                                   'lost-event guard; most are messages whose event was still '
                                   'queued); reported once')
            node._rescue_logged = True  # type: ignore[attr-defined]
        total += got
    return total


#: A node :func:`run` serves (it calls its ``close()`` first on the way out, if it has one).
AnyNode = TypeVar('AnyNode', bound=Node)


def run(node_factory: Callable[[], AnyNode], args: list[str] | None = None, *,
        serve: Callable[[Any, AnyNode], object] | None = None) -> None:
    """The Jazzy ``main()`` body: init, spin the node until shutdown (or until it has
    finished its job), clean up (``node.close()`` first; a :class:`LockStepNode` also writes
    its sent counts). ``serve(executor, node)`` spins it (default: until
    ``node.finished_future``, a :class:`LockStepNode`'s)."""
    run_nodes([node_factory], args,
              serve=None if serve is None else lambda executor, nodes: serve(executor, nodes[0]))


def all_finished(nodes: Iterable[LockStepNode]) -> Future:
    """A future done once every one of ``nodes`` has finished its job."""
    done = Future()
    futures = [n.finished_future for n in nodes]

    def check(_f: Future | None = None) -> None:
        if all(f.done() for f in futures) and not done.done():
            done.set_result(True)
    for f in futures:
        f.add_done_callback(check)
    check()
    return done


def run_nodes(factories: Sequence[Callable[[], AnyNode]], args: list[str] | None = None, *,
              serve: Callable[[Any, list[AnyNode]], object] | None = None) -> None:
    """:func:`run` for several nodes in one process (one Context, one executor): init, create
    the nodes in order, spin until every one has finished its job (or shutdown), then clean up
    each as :func:`run` does, in reverse order. ``serve(executor, nodes)`` spins them instead."""
    rclpy.init(args=args)  # installs rclpy's SIGINT/SIGTERM handlers (shutdown the context)
    nodes: list[AnyNode] = []
    executor = None
    try:
        for factory in factories:
            nodes.append(factory())
        executor = make_executor()
        for node in nodes:
            executor.add_node(node)
        if serve is not None:
            serve(executor, nodes)
        else:
            spin_until(executor, all_finished(nodes))  # type: ignore[arg-type]
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except RCLError:
        if rclpy.ok():
            raise
        # SIGINT/SIGTERM shut the context down while a node was being built (creating the
        # next endpoint fails) or in the middle of a callback (its next publish fails: a run
        # stopped mid-step): an interruption, not a crash.
        if len(nodes) < len(factories):
            print('interrupted while the node was starting up', file=sys.stderr)
    finally:
        for node in reversed(nodes):
            close = getattr(node, 'close', None)
            if close is not None:
                close()
            if isinstance(node, LockStepNode):
                write_sent_counts(node)
        if executor is not None:
            executor.shutdown(timeout_sec=1.0)
        for node in reversed(nodes):
            node.destroy_node()
        rclpy.try_shutdown()


def write_sent_counts(node: LockStepNode, directory: str | Path | None = None) -> Path | None:
    """Write ``node.sent`` (messages published per topic) to ``<directory>/<node>.json``
    (default directory: ``$DSN_COUNTS_DIR``; nothing is written when neither is set)."""
    directory = directory or os.environ.get(COUNTS_ENV)
    if not directory:
        return None
    out = Path(directory) / f'{node.get_name()}.json'
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_suffix('.tmp')
    tmp.write_text(json.dumps({'node': node.get_fully_qualified_name(),
                               'sent': dict(sorted(node.sent.items())),
                               'rejected': node.rejections.as_dict()}, indent=2) + '\n',
                   encoding='utf-8')
    tmp.replace(out)
    return out


def scenario_path(value: str) -> Path:
    """Resolve the ``scenario`` parameter: a path, or a bare name in the repo's scenarios/
    (``''`` = the seed scenario ``paper.yaml``)."""
    if not value:
        return _REPO_SCENARIOS / 'paper.yaml'
    p = Path(value)
    if p.exists() or p.is_absolute() or len(p.parts) > 1:
        return p
    cand = _REPO_SCENARIOS / (value if value.endswith('.yaml') else value + '.yaml')
    return cand if cand.exists() else p


#: Environment variable naming a directory of pre-designed scenarios (pickles written by
#: :func:`write_scenario_cache`; scripts/launch.sh does it once per run). A node process then
#: unpickles the designed Scenario instead of designing it again, and never imports
#: scipy.signal / scipy.interpolate (about 0.9 s of start-up per process).
SCENARIO_CACHE_ENV = 'DSN_SCENARIO_CACHE'


def _cache_file(directory: str | Path, path: str) -> Path:
    key = hashlib.sha256(path.encode('utf-8') + b'\0' + Path(path).read_bytes()).hexdigest()
    return Path(directory) / f'{key}.pickle'


def write_scenario_cache(directory: str | Path, path: str) -> Path:
    """Design scenario ``path`` once and pickle it into ``directory`` (keyed by the path and
    the file's content); return the pickle's path."""
    sc = load_scenario(path)
    out = _cache_file(directory, path)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_suffix('.tmp')
    # With every single-sensor failure designed (dsn_core.faults.predesign): a node reacts to
    # a crash fault without importing scipy's pole placement first.
    tmp.write_bytes(pickle.dumps((sc, faults.predesign(sc)), protocol=pickle.HIGHEST_PROTOCOL))
    tmp.replace(out)
    return out


@functools.lru_cache(maxsize=8)
def cached_scenario(path: str) -> Scenario:
    """``load_scenario(path)``, once per process (nodes sharing a process share it; a Scenario
    is immutable), from ``$DSN_SCENARIO_CACHE`` when a pickle of this very file is there."""
    directory = os.environ.get(SCENARIO_CACHE_ENV)
    if directory:
        f = _cache_file(directory, path)
        if f.is_file():
            obj = pickle.loads(f.read_bytes())
            if isinstance(obj, tuple) and len(obj) == 2 and isinstance(obj[0], Scenario) \
                    and obj[0].source == path:
                faults.install(obj[0], obj[1])
                return obj[0]
    return load_scenario(path)


class Rejections:
    """Rejected messages of one node, counted by reason class (:data:`~.errors.REASONS`).

    The first rejection of each reason is logged (with the message's details); later ones are
    only counted, so a flood of bad input cannot flood the log. ``changed`` tells the node that
    a report is due (:meth:`LockStepNode.report_rejections`).
    """

    def __init__(self, logger: Any) -> None:
        self.counts: dict[str, int] = {}
        self.changed = False
        self._logger = logger

    def count(self, exc: DecodeError) -> None:
        """Count (and, the first time for its reason, log) the rejection ``exc``."""
        n = self.counts.get(exc.code, 0)
        self.counts[exc.code] = n + 1
        self.changed = True
        if n == 0:
            self._logger.warning(f'rejected a message ({exc.code}): {exc}; further rejections '
                                 f'for this reason are counted, not logged')

    @property
    def total(self) -> int:
        """Messages rejected so far."""
        return sum(self.counts.values())

    def as_dict(self) -> dict[str, int]:
        """The counts, in the order of :data:`REASONS` (unknown codes last)."""
        order = {r: k for k, r in enumerate(REASONS)}
        return dict(sorted(self.counts.items(), key=lambda kv: (order.get(kv[0], 99), kv[0])))


def rejections_message(node: Node, counts: dict[str, int]) -> DiagnosticArray:
    """The ``diagnostic_msgs/DiagnosticArray`` reporting ``node``'s rejection counts."""
    total = sum(counts.values())
    return status_message(node, DiagnosticStatus.WARN if total else DiagnosticStatus.OK,
                          f'{total} messages rejected', {k: str(v) for k, v in counts.items()})


def status_message(node: Node, level: bytes, text: str,
                   values: dict[str, str]) -> DiagnosticArray:
    """A ``diagnostic_msgs/DiagnosticArray`` with one status of ``node`` (``level`` a
    ``DiagnosticStatus`` level)."""
    status = DiagnosticStatus(level=level, name=node.get_fully_qualified_name(),
                              hardware_id='dsn_nav', message=text,
                              values=[KeyValue(key=k, value=v) for k, v in values.items()])
    msg = DiagnosticArray(status=[status])
    msg.header.stamp = node.get_clock().now().to_msg()
    return msg


def matched(pub_counts: Iterable[tuple[int, int]]) -> bool:
    """Whether every ``(matched, required)`` pair has ``matched >= required``."""
    return all(have >= need for have, need in pub_counts)


class Outlet:
    """A publisher of one topic that seals dsn_interfaces frames (authentication on) and counts
    what it sends (:attr:`LockStepNode.sent`).

    Frames (``bytes``, what ``encode()`` returns) go straight to the rcl publisher: the same
    call ``Publisher.publish`` makes for bytes, without its type dispatch (~2 us a message)
    and without taking the handle (~0.4 us): a node's publishers are destroyed only with the
    node, by the thread that also runs its callbacks, and a destroyed one raises. Message
    objects go through ``Publisher.publish``.
    """

    __slots__ = ('_publish_raw', '_seal', '_sent', 'pub', 'topic_name')

    def __init__(self, pub: Publisher, seal: Callable[[bytes], bytes] | None,
                 sent: dict[str, int]) -> None:
        self.pub = pub
        self.topic_name = pub.topic_name
        self._seal = seal
        self._sent = sent
        self._publish_raw = pub.handle.publish_raw

    def publish(self, msg: Any) -> None:
        """Send frame or message ``msg`` (sealed first when authentication is on)."""
        if type(msg) is bytes:
            self._publish_raw(self._seal(msg) if self._seal is not None else msg)
        else:
            self.pub.publish(msg)
        self._sent[self.topic_name] += 1

    def get_subscription_count(self) -> int:
        """Matched readers (``Publisher.get_subscription_count``)."""
        return self.pub.get_subscription_count()


class LockStepNode(Node):
    """A node of the lock-step protocol: declared read-only parameters validated in an on-set
    callback, and a start-up gate that opens once every endpoint has matched its peers.

    Reliable volatile samples published before the reader has matched are lost, so a node
    publishes nothing (and processes nothing) before :attr:`ready`; a short timer polls the
    matched counts during start-up only and is cancelled when the gate opens. Steps are then
    advanced by messages alone.
    """

    def __init__(self, name: str, **kwargs: object) -> None:
        #: Messages published per (absolute) topic, by every publisher of this node.
        self.sent: dict[str, int] = {}
        super().__init__(name, **kwargs)  # type: ignore[arg-type]
        self._validators: dict[str, Callable[[object], str | None]] = {}
        self.add_on_set_parameters_callback(self._on_set_parameters)
        #: Rejected messages by reason (reported on ``rejections``, written at shutdown).
        self.rejections = Rejections(self.get_logger())
        self._rejections_timer: Timer | None = None
        self._pub_rejections = None
        key_file = str(self.param(
            'auth_key_file', '', 'file holding the per-run HMAC-SHA256 key (mode 0600); '
            f'empty = ${AUTH_KEY_ENV} if set, else no authentication',
            validate=_key_file_problem))
        #: Frames published are sealed and frames received checked with this (off: no key).
        self.auth = Auth.from_setting(key_file)
        recorded = bool(self.param(
            'recorded', False, 'the collector records every topic into a bag (launch.sh '
            'without --no-record): one more reader on each topic this node publishes, which '
            'the start-up gate waits for too'))
        #: Readers the bag adds on each topic (see :meth:`require_readers`).
        self.bag_readers = 1 if recorded else 0
        self.get_logger().info('authentication: HMAC-SHA256 on every dsn_nav frame'
                               if self.auth.enabled else 'authentication: off')
        self._pub_rejections = self.publisher(DiagnosticArray, topics.REJECTIONS,
                                              topics.QOS[topics.REJECTIONS])
        #: The node's 1 Hz health status on ``/diagnostics`` (from the start of the run on).
        self._pub_status = self.publisher(DiagnosticArray, topics.DIAGNOSTICS,
                                          topics.QOS[topics.DIAGNOSTICS])
        self._status_timer: Any = None
        self._status_sent_at = 0.0
        #: What the node had published (all but its status) when :meth:`_idle_since` last
        #: looked, since when, and whether that idle spell has been reported.
        self._published = -1
        self._published_at = time.monotonic()
        self._idle_reported = False
        self._endpoints: list[tuple[Callable[[], int], int, str]] = []
        self._gate: Timer | None = None
        self._matched = False
        self._expect: frozenset[int] | None = None
        self._heard: set[int] = set()
        self._created = time.monotonic()
        #: Roles taken for dead (:meth:`watch_alive`), with the wall time of the verdict.
        self.lost: dict[str, float] = {}
        #: Liveliness losses that cleared (the role came back): role, wall time, seconds.
        self.suspicions: list[dict[str, Any]] = []
        self._suspects: dict[str, _Suspicion] = {}
        #: role -> when (monotonic) a message from it last arrived (:meth:`heard`).
        self._last_heard: dict[str, float] = {}
        self._confirm_timer: Timer | None = None
        self.ready = False
        #: Done when the node has finished its job (the recorder: the run is recorded).
        self.finished_future = Future()

    @property
    def finished(self) -> bool:
        """Whether the node has finished its job."""
        return self.finished_future.done()

    def finish(self) -> None:
        """Mark the node's job as finished (ends :func:`run`'s spin loop)."""
        if not self.finished_future.done():
            self.finished_future.set_result(True)

    def close(self) -> None:
        """Called by :func:`run` before the node is destroyed (override)."""

    @property
    def rejected(self) -> int:
        """Messages this node rejected (all reasons)."""
        return self.rejections.total

    def reject(self, exc: DecodeError) -> None:
        """Drop a message: count it by reason, log the first of each reason, report."""
        self.rejections.count(exc)
        if self._rejections_timer is None:
            # Created on the first rejection only: a clean run never wakes up for reports.
            self.report_rejections()
            self._rejections_timer = self.create_timer(REJECTIONS_PERIOD,
                                                       self.report_rejections)

    def report_rejections(self) -> None:
        """Publish the counts on ``rejections`` if they changed since the last report."""
        if self.rejections.changed and self._pub_rejections is not None:
            self.rejections.changed = False
            self._pub_rejections.publish(rejections_message(self, self.rejections.as_dict()))

    def publisher(self, msg_type: type, topic: str, qos: QoSProfile) -> Outlet:
        """A publisher of ``msg_type`` on ``topic`` wrapped in an :class:`Outlet`: what it
        sends is counted in :attr:`sent` and, for dsn_interfaces frames with authentication
        on, sealed."""
        pub = self.create_publisher(msg_type, topic, qos)
        name = pub.topic_name
        self.sent.setdefault(name, 0)
        seal = (self.auth.sealer(name, msg_type) if msg_type in _SEALED else None)
        return Outlet(pub, seal, self.sent)

    def subscribe(self, msg_type: type, topic: str, callback: Callable[[Any], None],
                  qos: QoSProfile, **kwargs: Any) -> Any:
        """A raw subscription to ``topic`` (``callback`` gets the CDR frame). For
        dsn_interfaces types with authentication on, ``callback`` gets only frames whose tag
        verifies (the sealed frames themselves); the others are counted as rejected."""
        if not (self.auth.enabled and msg_type in _SEALED):
            return self.create_subscription(msg_type, topic, callback, qos, raw=True, **kwargs)
        holder: list[Callable[[bytes], bytes]] = []

        def checked(msg: bytes) -> None:
            try:
                frame = holder[0](msg)
            except DecodeError as exc:
                self.reject(exc)
                return
            callback(frame)
        sub = self.create_subscription(msg_type, topic, checked, qos, raw=True, **kwargs)
        holder.append(self.auth.opener(sub.topic_name, msg_type))
        return sub

    # -- parameters ---------------------------------------------------------------------
    def param(self, name: str, default: _Value, description: str, *,
              int_range: tuple[int, int] | None = None,
              float_range: tuple[float, float] | None = None,
              validate: Callable[[object], str | None] | None = None) -> _Value:
        """Declare read-only parameter ``name`` with a descriptor and return its value (of the
        default's type: ROS refuses a value of another type)."""
        desc = ParameterDescriptor(description=description, read_only=True)
        if int_range is not None:
            desc.integer_range = [IntegerRange(from_value=int_range[0], to_value=int_range[1],
                                               step=1)]
        if float_range is not None:
            desc.floating_point_range = [FloatingPointRange(from_value=float_range[0],
                                                            to_value=float_range[1], step=0.0)]
        if validate is not None:
            self._validators[name] = validate
        return self.declare_parameter(name, default, desc).value

    def clock_params(self, realtime_help: str) -> tuple[bool, float]:
        """Declare the real-time pair every node of a run shares: ``realtime`` (what it means
        for this node: ``realtime_help``) and ``rate`` (the run's speed as a multiple of the
        scenario's own rate; wall step period ``dt / rate``)."""
        on = bool(self.param('realtime', False, realtime_help))
        rate = float(self.param('rate', realtime.DEFAULT_RATE,
                                "real time: the run's speed as a multiple of the scenario's own "
                                'rate (wall step period = dt / rate)',
                                float_range=realtime.RATE_RANGE))
        return on, rate

    def _on_set_parameters(self, params: list[Parameter]) -> SetParametersResult:
        for p in params:
            check = self._validators.get(p.name)
            problem = check(p.value) if check is not None else None
            if problem:
                return SetParametersResult(successful=False, reason=f'{p.name}: {problem}')
        return SetParametersResult(successful=True)

    # -- liveliness (crash faults) -----------------------------------------------------
    def announce_alive(self, role: str) -> None:
        """Create the liveliness writer of this node's ``role`` (nothing is published on it;
        the DDS participant asserts its liveliness, see :data:`~.topics.ALIVE_QOS`)."""
        # A plain publisher: nothing is ever sent, so nothing to count or seal.
        self._pub_alive = self.create_publisher(topics.TYPES['alive'], topics.alive_topic(role),
                                                topics.QOS['alive'])

    def watch_alive(self, role: str, on_lost: Callable[[str], None]) -> None:
        """Call ``on_lost(role)`` once, when node ``role`` stops being alive after the run
        has started (killed, hung, or gone) and does not come back within
        :data:`LIVELINESS_CONFIRM` (a suspicion that clears is logged and kept in
        :attr:`suspicions`). The start-up gate waits for its writer."""
        def changed(info: QoSLivelinessChangedInfo) -> None:
            if role in self.lost or not self.ready or self.finished \
                    or not self.context.ok():  # (peers going away at the end of the run)
                return
            if info.alive_count > 0:
                self._cleared(role)
            elif role not in self._suspects:
                self._suspect(role, on_lost)
        if self._confirm_timer is None:
            # One timer of the watching node, made here while the context is surely valid and
            # never touched again (a timer created in an event callback while the context shut
            # down crashed the events executor; cancel/reset is the executors' weak spot). Its
            # tick does nothing while nobody is suspected.
            self._confirm_timer = self.create_timer(CONFIRM_TICK, self._confirm)
        sub = self.create_subscription(
            topics.TYPES['alive'], topics.alive_topic(role), _ignore, topics.QOS['alive'],
            raw=True, event_callbacks=SubscriptionEventCallbacks(liveliness=changed))
        self.require(sub.get_publisher_count, 1, f'liveliness writer of {role}')

    def heard(self, role: str) -> None:
        """A message from ``role`` arrived (an authenticated, well-formed one): a sign of life
        besides its liveliness. A suspect that is still heard from is not taken for dead
        (a lossy link can lose several liveliness announcements in a row, never the repaired
        traffic of a live node), so :meth:`_confirm` counts the quiet time from the later of
        the loss and the last message."""
        self._last_heard[role] = time.monotonic()

    def _suspect(self, role: str, on_lost: Callable[[str], None]) -> None:
        self._suspects[role] = _Suspicion(time.monotonic(), time.time(), on_lost)
        self.get_logger().warning(f'{role}: liveliness lost (wall {time.time():.3f}); taken '
                                  f'for dead unless it is back within {LIVELINESS_CONFIRM} s')

    def _cleared(self, role: str) -> None:
        s = self._suspects.pop(role, None)
        if s is None:
            return
        back = time.monotonic() - s.since
        self.suspicions.append({'role': role, 'wall': s.wall, 'back_after_s': round(back, 4)})
        self.get_logger().warning(f'{role}: alive again after {back:.3f} s: not dead (a '
                                  'suspicion that cleared)')

    def _confirm(self) -> None:
        """The suspicions' check: a role quiet (no liveliness, no message: :meth:`heard`) for
        :data:`LIVELINESS_CONFIRM` on two consecutive ticks is lost."""
        if not self._suspects:
            return
        now = time.monotonic()
        for role, s in list(self._suspects.items()):
            quiet = now - max(s.since, self._last_heard.get(role, s.since))
            if quiet < LIVELINESS_CONFIRM:
                s.overdue = False
                continue
            if not s.overdue:
                s.overdue = True  # decide on the next tick, after what is queued meanwhile
                continue
            del self._suspects[role]
            self.lost[role] = time.time()
            self.get_logger().warning(f'{role} is not alive any more (liveliness lost at wall '
                                      f'{s.wall:.3f}, not back after {now - s.since:.3f} s, '
                                      f'no message from it for {quiet:.3f} s)')
            s.on_lost(role)

    # -- start-up gate and barrier ---------------------------------------------------
    def require(self, count: Callable[[], int], need: int, what: str) -> None:
        """Open the gate only once ``count() >= need`` (a matched-endpoint count)."""
        if need > 0:
            self._endpoints.append((count, need, what))

    def require_readers(self, pub: Outlet | Publisher, need: int, what: str) -> None:
        """Open the gate only once ``pub`` has matched its ``need`` protocol readers *and* the
        bag's reader when the run is recorded. A count, so it must be exact: with the bag's
        reader not counted, ``need`` readers could be reached while one protocol reader was
        still unmatched on the writer's side, and the first sample to it was lost (seen as a
        step-1 stall in recorded multi-process runs)."""
        extra = self.bag_readers
        self.require(pub.get_subscription_count, need + extra,
                     what + (' + bag' if extra else ''))

    def start_gate(self, sender_id: int, *, coordinate: Collection[int] | None = None) -> None:
        """Start polling the matched counts, then take part in the start-up barrier.

        Matching is not symmetric in time: a writer may already see a reader whose own side
        has not yet discovered the writer (samples sent then are dropped by the reader), and
        a node whose discovery completes late would miss the first messages addressed to it.
        So no node acts on its own gate alone: every node publishes ``ready`` once all its
        endpoints (publishers *and* subscriptions) have matched; the coordinator (the robot,
        ``coordinate`` = the sender ids it waits for) publishes ``start`` once it has heard
        from all of them and its own gate is open; :meth:`on_ready` runs on ``start``.
        """
        self._sender_id = sender_id
        self._expect = frozenset(coordinate) if coordinate is not None else None
        self.require_readers(self._pub_status, 0, '/diagnostics status readers')
        self._heard = set()
        if self._expect is not None:
            self._pub_start = self.publisher(topics.TYPES[topics.START], topics.START,
                                             topics.QOS[topics.START])
            self._sub_ready = self.subscribe(topics.TYPES[topics.READY], topics.READY,
                                             self._on_ready_msg, topics.QOS[topics.READY])
        else:
            self._pub_ready = self.publisher(topics.TYPES[topics.READY], topics.READY,
                                             topics.QOS[topics.READY])
            self._sub_start = self.subscribe(topics.TYPES[topics.START], topics.START,
                                             self._on_start_msg, topics.QOS[topics.START])
        self._matched = False
        self._gate = self.create_timer(MATCH_PERIOD, self._check_gate)

    def unmatched(self) -> list[str]:
        """Endpoints still short of their peers (``'what: have/need'``), then the barrier."""
        out = [f'{what}: {count()}/{need}' for count, need, what in self._endpoints
               if count() < need]
        if self._expect is not None and not out:
            missing = sorted(self._expect - self._heard)
            if missing:
                out.append(f'ready from {missing}')
        return out

    def _check_gate(self) -> None:
        if self._matched or any(count() < need for count, need, _ in self._endpoints):
            return
        self._matched = True
        if self._gate is not None:
            # cancel(), not destroy_timer(): this runs inside the timer's own callback.
            self._gate.cancel()
        self.get_logger().info(f'every endpoint matched {time.monotonic() - self._created:.2f} s'
                               f' after the node was created (wall {time.time():.3f})')
        if self._expect is None:
            self._pub_ready.publish(Ready(sender=self._sender_id).encode())
        else:
            self._maybe_start()

    def _on_ready_msg(self, msg: bytes) -> None:
        try:
            r = Ready.decode(msg, senders=self._expect or ())
        except DecodeError as exc:
            self.reject(exc)
            return
        self._heard.add(r.sender)
        self._maybe_start()

    def _maybe_start(self) -> None:
        if self.ready or not self._matched or self._expect is None or \
                not self._expect <= self._heard:
            return
        self._pub_start.publish(Start(nodes=len(self._expect) + 1).encode())
        self._go()

    def _on_start_msg(self, msg: bytes) -> None:
        try:
            Start.decode(msg)
        except DecodeError as exc:
            self.reject(exc)
            return
        if self._matched:
            self._go()
        else:  # cannot happen (the robot waits for our ready), but never start unmatched
            self.get_logger().warning('start received before every endpoint matched')

    def _go(self) -> None:
        if self.ready:
            return
        self.ready = True
        self.get_logger().info(f'start of the run {time.monotonic() - self._created:.2f} s '
                               f'after the node was created (wall {time.time():.3f})')
        # Only now: a status sent before the bag's reader had matched would be lost.
        self._status_sent_at = time.monotonic()   # the first one a period after the start
        self._status_timer = self.create_timer(IDLE_TICK, self._status_tick)
        self.on_ready()

    def status(self) -> tuple[bytes, str, dict[str, str]]:
        """The node's health for ``/diagnostics``: ``(level, message, values)`` with ``level``
        a ``DiagnosticStatus`` level (``OK``, ``WARN``, ...; override to add the node's own
        values)."""
        return DiagnosticStatus.OK, 'running', {}

    def _idle_since(self) -> float:
        """Since when (monotonic) the node has published nothing but its status: the first
        look that saw the count it has now (so never earlier than its last publish)."""
        total = sum(n for topic, n in self.sent.items() if topic != topics.DIAGNOSTICS)
        if total != self._published:
            self._published, self._published_at = total, time.monotonic()
            self._idle_reported = False
        return self._published_at

    def _status_tick(self) -> None:
        """Send the status every :data:`STATUS_PERIOD`, and once an idle spell reaches
        :data:`dsn_msgs_py.status.IDLE_REPORT` (the end of a run, for the recorder, without
        waiting for the period). One timer for both: an EventsExecutor warns beyond 8 timers
        a clock, and the recorder has that many."""
        since = self._idle_since()
        now = time.monotonic()
        if (now - self._status_sent_at >= STATUS_PERIOD
                or (not self._idle_reported and now - since >= publishing.IDLE_REPORT)):
            self.report_status()

    def report_status(self) -> None:
        """Publish :meth:`status` (with the rejection counts, and what the node has published:
        :mod:`dsn_msgs_py.status`) on ``/diagnostics``."""
        self._status_sent_at = time.monotonic()
        idle = self._status_sent_at - self._idle_since()
        self._idle_reported = idle >= publishing.IDLE_REPORT
        level, text, values = self.status()
        if self.suspicions:
            values = {**values, 'liveliness_suspicions': str(len(self.suspicions))}
        counts = self.rejections.as_dict()
        if counts:
            level = max(level, DiagnosticStatus.WARN)
            text = f'{text}; {self.rejections.total} messages rejected'
        values = {**values, **{f'rejected.{k}': str(v) for k, v in counts.items()},
                  **publishing.publishing_values(self.sent, idle)}
        self._pub_status.publish(status_message(self, level, text, values))

    def on_ready(self) -> None:
        """Called once, when the run starts (every node has matched all its endpoints)."""


@dataclass
class _Suspicion:
    """A lost liveliness not confirmed yet: since when (monotonic, wall), what to call."""

    since: float
    wall: float
    on_lost: Callable[[str], None]
    overdue: bool = False


def _ignore(_msg: object) -> None:
    """Callback of the liveliness subscriptions (nothing is published there)."""


def _key_file_problem(value: object) -> str | None:
    if not value:
        return None
    try:
        Auth.from_file(str(value))
    except AuthError as exc:
        return str(exc)
    return None


def choice(options: Iterable[str]) -> Callable[[object], str | None]:
    """A validator accepting one of ``options``."""
    opts = tuple(options)
    return lambda v: None if v in opts else f'must be one of {list(opts)}, got {v!r}'


def existing_scenario(value: object) -> str | None:
    """A validator: the ``scenario`` parameter must name a readable file."""
    p = scenario_path(str(value))
    return None if p.is_file() else f'scenario file {str(p)!r} does not exist'
