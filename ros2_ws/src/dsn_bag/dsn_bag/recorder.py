"""The bag recorder: raw subscriptions to every topic of the run, written into the bag.

It lives inside the collector node (``dsn_bag.recorder_node``, parameter ``bag_dir``)
rather than in a process of its own: the collector is already the sink of the start-up barrier
(its ``ready`` means its subscriptions, these included, have matched every writer), already
knows the scenario, seed and bound mode, and already has the shutdown path that runs on the
mission end, on SIGINT and on SIGTERM (``close()`` in :func:`dsn_runtime.runtime.run`), where
the bag is finalized. The subscriptions are raw: the CDR bytes go into the bag as they came off
the wire, sealed (with authentication on, only frames whose tag verifies: the node's
``subscribe``); KEEP_ALL on the reader side so a slow disk throttles writers instead of
dropping samples (the offered QoS of the publishers is what the bag records).

Every :data:`FLUSH_PERIOD` seconds a timer of the node flushes the writer
(:meth:`~dsn_bag.writer.RunBagWriter.flush`), so a recorder killed without a chance to close the
bag loses at most the messages it received in the last period (docs/RELIABILITY.md); the bag is
then rebuilt with ``dsn-nav replay repair``.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from pathlib import Path
import time
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.qos import HistoryPolicy, QoSProfile
from rclpy.serialization import deserialize_message

from dsn_bag import layout
from dsn_bag.errors import BagError
from dsn_bag.writer import run_metadata, RunBagWriter
from dsn_core.scenario import Scenario
from dsn_msgs_py import status as publishing
from dsn_msgs_py import topics
from dsn_runtime.runtime import LockStepNode

#: After a run that was stopped, wait until no message has arrived for this long (s) ...
DRAIN_QUIET = 0.3
#: ... but at most this long (s), before the bag is finalized.
DRAIN_MAX = 5.0
#: After a mission end, wait at most this long (s) for every node's sent messages
#: (:mod:`dsn_msgs_py.status`): a recorder that fell behind gets the samples it missed again
#: only at the writers' heartbeats (3 s apart by default), a socket buffer at a time.
DRAIN_SENT_MAX = 60.0
#: A node whose status has not come for this long (s) while the recorder waits is taken for
#: gone (dead, hung) and not waited for; its losses, if any, show in ``bag_lost``.
STATUS_STALE = 3.5
#: While waiting for sent messages, log what is still missing this often (s).
DRAIN_LOG_EVERY = 5.0
#: How often (s, wall clock) the messages received so far are put into the bag's file: the
#: most a SIGKILLed recorder loses is what it received in this long.
FLUSH_PERIOD = 0.2
#: The topics (by kind) of the step protocol itself, whose every message belongs to some step:
#: none is sent while the run is stalled (the recovery's questions and the health topics are
#: not among them).
STEP_KINDS = frozenset({'consensus', 'measurement', 'estimate'})


def reader_qos(offered: QoSProfile) -> QoSProfile:
    """The recorder's reader QoS for a topic: the offered one, with KEEP_ALL history."""
    return QoSProfile(history=HistoryPolicy.KEEP_ALL, depth=offered.depth,
                      reliability=offered.reliability, durability=offered.durability)


class BagRecorder:
    """Record every topic of a run of ``scenario`` into a new bag at ``path``, via ``node``.

    Call before the node's :meth:`~dsn_runtime.runtime.LockStepNode.start_gate`: the
    subscriptions join the node's start-up gate (each must see its publishers).
    """

    def __init__(self, node: LockStepNode, path: Path | str, scenario: Scenario, *, seed: int,
                 bounds: str, realtime: bool = False, rate: float | None = None,
                 window: int | None = None) -> None:
        self.node = node
        self.scenario = scenario
        ns = node.get_namespace()
        specs = layout.topic_specs(scenario)
        self.writer = RunBagWriter(path, specs, dt=scenario.dt, namespace=ns,
                                   metadata=run_metadata(scenario, seed=seed, bounds=bounds,
                                                         namespace=ns, rate=rate,
                                                         window=window))
        self.errors = 0
        #: Messages of the step protocol received (consensus values, measurements and
        #: estimates of some step): the recorder's stall watchdog counts them as progress.
        self.step_messages = 0
        self.last_receive = time.monotonic()
        #: While draining a run stopped because it diverged at some step (its nodes send on
        #: until they are stopped): that step's log time, and when a message of an earlier
        #: step last arrived.
        self._quiet_before_ns: int | None = None
        self.last_receive_before = self.last_receive
        self._drain_timer: Any = None
        self._drain_start = 0.0
        self._drain_logged = 0.0
        #: Every other node's last report of what it published (:mod:`dsn_msgs_py.status`),
        #: by node name: (monotonic time received, idle seconds, messages per topic).
        self.published: dict[str, tuple[float, float, dict[str, int]]] = {}
        self._own_name = node.get_fully_qualified_name()
        self._ns = ns
        self._recorded_topics = {layout.resolve(spec.name, ns) for spec in specs}
        self.flush_timer = node.create_timer(FLUSH_PERIOD, self._flush)
        ids = scenario.sensor_ids
        reporters = {t.network.reporting for t in scenario.tasks}
        # How many publishers each topic must have matched before the run may start.
        # Every node (sensors, plant, robot, this one) has a /diagnostics status publisher.
        # Only the real-time plant publishes its step timing.
        need = {topics.READY: len(ids) + 2, topics.REPORT: len(reporters),
                topics.DIAGNOSTICS: len(ids) + 3, topics.REJECTIONS: 0,
                topics.TIMING: int(realtime)}
        self.subs = []
        for spec in specs:
            msg_type = topics.TYPES[spec.kind]
            sub = node.subscribe(msg_type, spec.name,
                                 self._writer_of(layout.resolve(spec.name, ns),
                                                 spec.kind in STEP_KINDS,
                                                 spec.name == topics.DIAGNOSTICS),
                                 reader_qos(spec.qos))
            self.subs.append(sub)
            node.require(sub.get_publisher_count, need.get(spec.name, 1),
                         f'{sub.topic_name} publisher (bag)')

    @property
    def path(self) -> Path:
        """The bag directory."""
        return self.writer.path

    @property
    def counts(self) -> dict[str, int]:
        """Messages written per (absolute) topic."""
        return dict(self.writer.counts)

    def _writer_of(self, topic: str, step: bool, status: bool) -> Callable[[bytes], None]:
        write = self.writer.write

        def cb(raw: bytes) -> None:
            self.last_receive = time.monotonic()
            self.step_messages += step
            if self.writer.closed:
                return
            if status:
                self._note_status(raw)
            try:
                stamp = write(topic, raw)
                if self._quiet_before_ns is not None and stamp < self._quiet_before_ns:
                    self.last_receive_before = self.last_receive
            except BagError as exc:
                self.errors += 1
                self.node.get_logger().warning(f'not recorded ({topic}): {exc}')
        return cb

    def _flush(self) -> None:
        self.writer.flush()

    def _note_status(self, raw: bytes) -> None:
        try:
            msg = deserialize_message(raw, DiagnosticArray)
        except Exception:  # noqa: BLE001 - a malformed status is recorded, not read
            return
        now = time.monotonic()
        for st in msg.status:
            said = publishing.read_publishing(st.values)
            if said is not None and st.name != self._own_name:
                self.published[st.name] = (now, said[0], said[1])

    def unrecorded(self, now: float | None = None, accepted: Mapping[str, int] | None = None
                   ) -> tuple[dict[str, int], list[str]]:
        """What the bag still lacks by the nodes' own reports (:mod:`dsn_msgs_py.status`).

        Returns the messages missing per recorded topic (what every node's last report and
        this node's own count say was sent, less what the bag holds, where positive) and what
        else keeps the reports from being final: nodes whose last report is not idle for
        :data:`dsn_msgs_py.status.IDLE_REPORT` s (they may send more), and topics of
        ``accepted`` (distinct messages the collector took, per relative topic) on which the
        reports count fewer than were taken (a report from before the sender's last messages:
        the last a sensor sends is its estimate, the robot its decision and views, the plant
        its mission end, so a report that counts those counts everything). Nodes not heard
        from for :data:`STATUS_STALE` s are left out.
        """
        now = time.monotonic() if now is None else now
        sent = dict(self.node.sent)
        waiting = []
        for name, (received, idle, counts) in sorted(self.published.items()):
            if now - received > STATUS_STALE:
                continue
            if idle < publishing.IDLE_REPORT:
                waiting.append(f'{name} still sending')
            for topic, n in counts.items():
                sent[topic] = sent.get(topic, 0) + n
        for name, n in sorted((accepted or {}).items()):
            topic = layout.resolve(name, self._ns)
            if sent.get(topic, 0) < n:
                waiting.append(f'reports behind on {topic}')
        got = self.writer.counts
        short = {topic: n - got.get(topic, 0) for topic, n in sorted(sent.items())
                 if topic in self._recorded_topics and topic != topics.DIAGNOSTICS
                 and n > got.get(topic, 0)}
        return short, waiting

    def drain(self, then: Callable[[], None], *, before: int | None = None,
              sent: Callable[[], Mapping[str, int]] | None = None) -> None:
        """Call ``then`` once the bag has what it still waits for.

        ``sent`` (a run that reached its mission end; it gives the collector's ``accepted``
        counts): every message the nodes report to have sent (:meth:`unrecorded`), or after
        :data:`DRAIN_SENT_MAX` s, logging what is missing.
        Otherwise (a run stopped early, whose nodes may send on until they are stopped): once
        no message has arrived for :data:`DRAIN_QUIET` s (or after :data:`DRAIN_MAX` s);
        ``before``: only messages of steps before it count (a run stopped there)."""
        self._drain_start = self._drain_logged = time.monotonic()
        if before is not None:
            self._quiet_before_ns = layout.step_time_ns(before, self.scenario.dt)
            self.last_receive_before = self._drain_start

        def check() -> None:
            now = time.monotonic()
            waited = now - self._drain_start
            if sent is not None:
                short, waiting = self.unrecorded(now, sent())
                if (short or waiting) and waited < DRAIN_SENT_MAX:
                    if now - self._drain_logged >= DRAIN_LOG_EVERY:
                        self._drain_logged = now
                        self.node.get_logger().info(
                            f'bag: waiting {waited:.0f} s for {sum(short.values())} messages '
                            f'the nodes sent ({_some(short)}){_also(waiting)}')
                    return
                if short or waiting:
                    self.node.get_logger().warning(
                        f'bag: finalized after {waited:.0f} s without {sum(short.values())} '
                        f'messages the nodes sent ({_some(short)}){_also(waiting)}')
            else:
                last = self.last_receive if before is None else self.last_receive_before
                if now - last < DRAIN_QUIET and waited < DRAIN_MAX:
                    return
            self._drain_timer.cancel()
            then()
        self._drain_timer = self.node.create_timer(0.05, check)

    def close(self, *, finished: bool, diverged_at: int | None = None) -> None:
        """Finalize the bag (idempotent); ``finished``: the run reached its mission end (or
        its stop); ``diverged_at``: the step whose states were not finite, if it stopped so."""
        if self.writer.closed:
            return
        # The flush timer may fire after this: a closed writer's flush does nothing (and the
        # timer is not cancelled here, where the context may already be shut down).
        self.writer.set_metadata(layout.META_FINISHED, str(finished).lower())
        if diverged_at is not None:
            self.writer.set_metadata(layout.META_DIVERGED_AT, str(diverged_at))
        self.writer.close()
        w = self.writer
        self.node.get_logger().info(
            f'bag {self.path}: {sum(w.counts.values())} messages on {len(w.counts)} topics; '
            f'{w.flushes} flushes every {FLUSH_PERIOD} s ({w.flush_seconds * 1e3:.1f} ms in '
            f'all), the most held only in memory {w.max_unflushed_messages} messages '
            f'({w.max_unflushed_bytes} bytes)')


def _some(short: dict[str, int], most: int = 4) -> str:
    """``short`` (messages per topic) for a log line: the topics missing most first."""
    top = sorted(short.items(), key=lambda kv: -kv[1])
    text = ', '.join(f'{topic}: {n}' for topic, n in top[:most])
    return text + (f', and {len(top) - most} more topics' if len(top) > most else '')


def _also(waiting: list[str]) -> str:
    return f'; {", ".join(waiting[:4])}' + (', ...' if len(waiting) > 4 else '') \
        if waiting else ''
