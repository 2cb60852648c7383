"""``play``: republish a recorded run on a live ROS graph, with ``/clock`` at the recorded sim
times scaled by ``rate``.

Messages go out as the recorded CDR bytes (``publish(bytes)``), topic by topic in the order the
recorder received them (the MCAP file order), paced by their log time: a message logged at
``s`` ns is published ``(s - s_0) / rate`` wall seconds after the first. ``/clock`` is
generated from the log times (one ``rosgraph_msgs/Clock`` each time the log time advances,
before the messages of that time), so a node with ``use_sim_time`` follows the replay; the
recorded ``/clock`` topic is therefore not republished. Publishers offer the recorded QoS
(reliability, durability) with KEEP_ALL history, so a subscriber that is slower than the
replay gets every message; before the first message the player waits (up to ``wait`` s) until
every played topic has a subscriber, and at the end until every subscriber has acknowledged.
"""

from __future__ import annotations

from collections.abc import Callable, Collection, Mapping
from pathlib import Path
import time

import rclpy
from rclpy.context import Context
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosbags.interfaces import QosDurability, QosReliability
from rosgraph_msgs.msg import Clock

from dsn_bag import layout
from dsn_bag.errors import BagError
from dsn_bag.reader import RunBag
from dsn_msgs_py import topics as topic_names


def _qos(recorded: list[object]) -> QoSProfile:
    rel, dur = ReliabilityPolicy.RELIABLE, DurabilityPolicy.VOLATILE
    if recorded:
        q = recorded[0]
        if getattr(q, 'reliability', None) == QosReliability.BEST_EFFORT:
            rel = ReliabilityPolicy.BEST_EFFORT
        if getattr(q, 'durability', None) == QosDurability.TRANSIENT_LOCAL:
            dur = DurabilityPolicy.TRANSIENT_LOCAL
    return QoSProfile(history=HistoryPolicy.KEEP_ALL, depth=1000, reliability=rel,
                      durability=dur)


def _clock(ns: int) -> Clock:
    msg = Clock()
    msg.clock.sec = ns // 1_000_000_000
    msg.clock.nanosec = ns % 1_000_000_000
    return msg


def play(path: Path | str, *, rate: float = 1.0, topics: Collection[str] | None = None,
         loop: bool = False, wait: float = 5.0, context: Context | None = None,
         node_name: str = 'dsn_bag_player',
         log: Callable[[str], None] | None = None) -> dict[str, int]:
    """Republish bag ``path``; return the messages published per topic (``/clock`` included).

    ``topics``: absolute or relative names to play (default: all). ``loop``: start over at the
    end until interrupted. ``context``: an initialised rclpy context (default: init one).
    """
    if not rate > 0:
        raise BagError(f'--rate must be > 0, got {rate}')
    rb = RunBag(path)
    with rb:
        avail = {t.name: t for t in rb.topics()}
    wanted = set(avail) - {topic_names.CLOCK}
    if topics:
        sel = {layout.resolve(t, rb.namespace) for t in topics}
        unknown = sorted(sel - set(avail))
        if unknown:
            raise BagError(f'{rb.path}: no topic(s) {unknown} in the bag '
                           f'(has {sorted(avail)})')
        wanted &= sel
    own = context is None
    ctx = context
    if own:
        ctx = Context()
        rclpy.init(context=ctx)
    node = Node(node_name, context=ctx)
    say = log or (lambda _m: None)
    sent: dict[str, int] = {topic_names.CLOCK: 0, **{t: 0 for t in sorted(wanted)}}
    try:
        pubs = {t: node.create_publisher(
            layout_type(avail[t].msgtype), t, _qos(avail[t].qos)) for t in sorted(wanted)}
        clock_pub = node.create_publisher(Clock, topic_names.CLOCK, topic_names.QOS[
            topic_names.CLOCK])
        deadline = time.monotonic() + wait
        while time.monotonic() < deadline and rclpy.ok(context=ctx):
            if all(p.get_subscription_count() > 0 for p in pubs.values()):
                break
            time.sleep(0.02)
        missing = sorted(t for t, p in pubs.items() if p.get_subscription_count() == 0)
        if missing:
            say(f'no subscriber after {wait} s on {len(missing)} topic(s), e.g. {missing[0]}')
        while rclpy.ok(context=ctx):
            _play_once(rb, pubs, clock_pub, rate, sent, ctx)
            if not loop:
                break
        for p in [*pubs.values(), clock_pub]:
            p.wait_for_all_acked(Duration(seconds=5.0))
    finally:
        node.destroy_node()
        if own:
            rclpy.try_shutdown(context=ctx)
    return sent


def layout_type(msgtype: str) -> type:
    """The rclpy message class of a recorded type."""
    try:
        return layout.message_class(msgtype)
    except (ImportError, AttributeError, ValueError):
        raise BagError(f'cannot play type {msgtype}: no such message class') from None


def _play_once(rb: RunBag, pubs: Mapping[str, object], clock_pub: object, rate: float,
               sent: dict[str, int], ctx: Context | None) -> None:
    start_wall = time.monotonic()
    first: int | None = None
    last_clock = -1
    for topic, _, stamp, raw in rb.messages_in_file_order():
        pub = pubs.get(topic)
        if pub is None:
            continue
        if not rclpy.ok(context=ctx):
            return
        if first is None:
            first = stamp
        if stamp > last_clock:
            due = start_wall + (stamp - first) * 1e-9 / rate
            delay = due - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            clock_pub.publish(_clock(stamp))  # type: ignore[attr-defined]
            sent[topic_names.CLOCK] += 1
            last_clock = stamp
        pub.publish(bytes(raw))  # type: ignore[attr-defined]
        sent[topic] += 1
