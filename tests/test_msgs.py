"""The message contract: one round trip per message type, and every rejection has a reason."""

from __future__ import annotations

import array
import dataclasses
import math

import numpy as np
import pytest
from rclpy.serialization import deserialize_message
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Float64MultiArray

from dsn_msgs_py import topics
from dsn_msgs_py.errors import DecodeError
from dsn_msgs_py.messages import (
    as_message,
    clock_frame,
    Consensus,
    Control,
    decode_clock,
    Diagnostics,
    encode_clock,
    Estimate,
    GroundTruth,
    kind_of,
    Measurement,
    MissionEnd,
    Progress,
    Ready,
    ReconfigMessage,
    Start,
    TaskMessage,
)

X = np.array([1.0 / 3.0, -2.5e-17, 1e300, -0.0])  # exact float64 bit patterns must survive


def same_bits(a: np.ndarray, b: np.ndarray) -> bool:
    return a.dtype == b.dtype and a.tobytes() == b.tobytes()


def test_measurement_round_trip():
    m = Measurement(t=7, epoch=2, sensor=3, y=X[:2])
    got = Measurement.decode(m.encode(), sensor=3, rows=2)
    assert (got.t, got.epoch, got.sensor) == (7, 2, 3) and same_bits(got.y, X[:2])


def test_consensus_round_trip():
    m = Consensus(t=9, rnd=4, sender=5, epoch=1, value=X, gen=2)
    got = Consensus.decode(m.encode(), n=4, senders=(5, 6))
    assert (got.t, got.rnd, got.sender, got.epoch, got.gen) == (9, 4, 5, 1, 2)
    assert same_bits(got.value, X)


def test_estimate_round_trip():
    got = Estimate.decode(Estimate(t=1, sender=12, epoch=3, xhat=X).encode(), n=4,
                          senders=(12,))
    assert (got.t, got.sender, got.epoch, got.gen) == (1, 12, 3, 0) and same_bits(got.xhat, X)


def test_task_message_round_trip():
    m = TaskMessage(t=407, eta=2, reporting=5, recipients=(1, 2, 3, 4, 5, 6, 7, 8), xhat=X)
    got = TaskMessage.decode(m.encode(), n=4, sensors=range(1, 13))
    assert (got.t, got.eta, got.reporting, got.recipients) == (407, 2, 5, m.recipients)
    assert got.members == () and same_bits(got.xhat, X)
    m = TaskMessage(t=9, eta=2, reporting=5, recipients=(1, 2, 5, 7, 8), xhat=X,
                    members=(5, 7, 8))
    got = TaskMessage.decode(m.encode(), n=4, sensors=range(1, 13))
    assert got.members == (5, 7, 8) and got.recipients == m.recipients


def test_reconfig_round_trip_and_checks():
    ids = range(1, 13)
    halt = ReconfigMessage(t=150, eta=1, gen=0, phase='halt', seq=1, reporting=0,
                           members=(1, 3, 4), dead=(2,))
    go = ReconfigMessage(t=150, eta=1, gen=1, phase='go', seq=1, reporting=1,
                         members=(1, 3, 4), dead=(2,), redo=148,
                         progress=((1, 148), (3, 149), (4, 150)))
    stop = ReconfigMessage(t=99, eta=1, gen=1, phase='stop', seq=2, reporting=0, members=(),
                           dead=(1, 3), progress=((2, 98), (4, 98)))
    for m in (halt, go, stop):
        assert ReconfigMessage.decode(m.encode(), sensors=ids) == m
    assert stop.stop and not go.stop
    cases = [
        (dataclasses.replace(go, reporting=2), 'do not agree'),       # not a member
        (dataclasses.replace(go, progress=((1, 148), (3, 149))), 'do not agree'),  # missing
        (dataclasses.replace(go, redo=151), 'do not agree'),          # after t
        (dataclasses.replace(go, progress=((3, 149), (1, 148), (4, 150))), 'ascending'),
        (dataclasses.replace(go, progress=((1, 151), (3, 149), (4, 150))), 'ascending'),
        (dataclasses.replace(halt, redo=3), 'do not agree'),
        (dataclasses.replace(halt, seq=0), 'not an announcement'),
        (dataclasses.replace(go, dead=(20,)), r'unknown sensor id\(s\) \[20\]'),
    ]
    for m, match in cases:
        with pytest.raises(DecodeError, match=match):
            ReconfigMessage.decode(m.encode(), sensors=ids)
    msg = as_message(go.encode())
    msg.data[5] = 7.0                                             # phase code 7
    with pytest.raises(DecodeError, match='phase 7'):
        ReconfigMessage.decode(msg, sensors=ids)


def test_progress_round_trip_and_kind():
    p = Progress(t=148, sender=3, epoch=1, seq=2)
    assert Progress.decode(p.encode(), senders=(3,)) == p
    assert kind_of(p.encode()) == 'progress' and kind_of(as_message(p.encode())) == 'progress'
    assert kind_of(Estimate(t=1, sender=3, epoch=1, xhat=X).encode()) == 'estimate'
    assert kind_of(b'garbage') is None
    with pytest.raises(DecodeError, match='seq 0'):
        Progress.decode(Progress(t=1, sender=3, epoch=1, seq=0).encode(), senders=(3,))


def test_control_round_trip():
    for done in (False, True):
        got = Control.decode(Control(t=3, eta_next=2, u=X[:2], mission_complete=done).encode(),
                             p=2)
        assert (got.t, got.eta_next, got.mission_complete) == (3, 2, done)
        assert same_bits(got.u, X[:2])


def test_diagnostics_round_trip_allows_infinite_bounds():
    d = Diagnostics(t=5, eta=1, eta_next=2, m=4, f=math.inf, h_e=math.inf, h_c=0.25,
                    g_e=1.0 / 7.0, g_c=3.0, hbar_e=math.inf, hbar_c=1e10, dwell=2, hit=True,
                    mission_complete=False, r=X)
    got = Diagnostics.decode(d.encode(), n=4)
    assert (got.gen, got.members) == (0, ())
    d = dataclasses.replace(d, gen=3, members=(1, 3, 4))
    got = Diagnostics.decode(d.encode(), n=4)
    for f in ('t', 'eta', 'eta_next', 'm', 'f', 'h_e', 'h_c', 'g_e', 'g_c', 'hbar_e', 'hbar_c',
              'dwell', 'hit', 'mission_complete', 'gen', 'members'):
        assert getattr(got, f) == getattr(d, f), f
    assert same_bits(got.r, X)


def test_ground_truth_round_trip():
    got = GroundTruth.decode(GroundTruth(t=11, x=X).encode(), n=4)
    assert got.t == 11 and same_bits(got.x, X)


def test_mission_end_round_trip():
    got = MissionEnd.decode(MissionEnd(t=1033, mission_complete=True, steps=1033).encode())
    assert (got.t, got.mission_complete, got.steps) == (1033, True, 1033)


def test_ready_and_start_round_trip():
    assert Ready.decode(Ready(sender=-3).encode(), senders=(-3, -2, 1)).sender == -3
    assert Start.decode(Start(nodes=15).encode()).nodes == 15
    with pytest.raises(DecodeError, match='unknown sender 4'):
        Ready.decode(Ready(sender=4).encode(), senders=(1, 2))


def test_clock_round_trip():
    for t in (1, 407, 1033, 10_000_000):
        msg = encode_clock(t, 0.01)
        assert decode_clock(msg, 0.01) == t
    assert encode_clock(150, 0.01).clock.sec == 1
    assert encode_clock(150, 0.01).clock.nanosec == 500_000_000


def test_clock_frame_is_the_serialized_clock():
    for t in (1, 150, 1033, 10_000_000):
        assert deserialize_message(clock_frame(t, 0.01), Clock) == encode_clock(t, 0.01)


def _fields(obj: object) -> list[object]:
    return [v.tobytes() if isinstance(v, np.ndarray) else v
            for v in (getattr(obj, f.name) for f in dataclasses.fields(obj))]


@pytest.mark.parametrize('msg, decode', [
    (Consensus(t=9, rnd=4, sender=5, epoch=1, value=X, gen=2),
     lambda w: Consensus.decode(w, n=4, senders=(5,))),
    (Estimate(t=9, sender=5, epoch=3, xhat=X, gen=1),
     lambda w: Estimate.decode(w, n=4, senders=(5,))),
    (Measurement(t=7, epoch=2, sensor=3, y=X[:2]),
     lambda w: Measurement.decode(w, sensor=3, rows=2)),
    (Control(t=3, eta_next=2, u=X[:2], mission_complete=True),
     lambda w: Control.decode(w, p=2)),
    (Diagnostics(t=5, eta=1, eta_next=1, m=4, f=0.5, h_e=0.25, h_c=0.125, g_e=1.0 / 7.0,
                 g_c=3.0, hbar_e=2.0, hbar_c=1e10, dwell=2, hit=True, mission_complete=False,
                 r=X, gen=2), lambda w: Diagnostics.decode(w, n=4)),
    (GroundTruth(t=11, x=X), lambda w: GroundTruth.decode(w, n=4)),
])
def test_the_fast_path_decodes_like_the_full_checks(msg, decode):
    """Bytes take the one-check fast path, the message object the full validation (the fast
    reader takes bytes only): both give the same fields, bit for bit."""
    wire = msg.encode()
    fast, full = decode(wire), decode(as_message(wire))
    assert _fields(fast) == _fields(full) == _fields(msg)


def test_framers_write_what_encode_writes():
    c = Consensus(t=9, rnd=4, sender=5, epoch=1, value=X, gen=2)
    assert Consensus.framer(4)(9, 4, 5, 1, X, 2) == c.encode()
    e = Estimate(t=9, sender=5, epoch=3, xhat=X, gen=1)
    assert Estimate.framer(4)(9, 5, 3, X, 1) == e.encode()
    with pytest.raises(ValueError, match='3 doubles, expected 4'):
        Consensus.framer(4)(9, 4, 5, 1, X[:3], 2)
    with pytest.raises(ValueError, match='1-D float64 array'):
        Consensus.framer(4)(9, 4, 5, 1, np.ones(4, dtype=np.float32), 2)
    read = Consensus.reader(4, frozenset({5}))
    t, rnd, sender, epoch, value, gen = read(c.encode())
    assert (t, rnd, sender, epoch, gen) == (9, 4, 5, 1, 2) and type(value) is tuple
    assert same_bits(np.array(value), X)
    # A value given as Python floats frames to the same bytes as the array.
    assert Consensus.framer(4)(9, 4, 5, 1, value, 2) == c.encode()
    # Anything the fast reader does not accept is left to decode(), which names the reason.
    assert read(Consensus(t=9, rnd=4, sender=6, epoch=1, value=X).encode()) is None
    assert read(c.encode()[:-8]) is None and read(as_message(c.encode())) is None


def _raw(kind: str, data: list[float]) -> Float64MultiArray:
    msg = as_message(Consensus(t=1, rnd=0, sender=1, epoch=1, value=np.zeros(4)).encode())
    msg.layout.dim[0].label = 'dsn_nav/' + kind
    msg.layout.dim[0].size = len(data)
    msg.data = array.array('d', data)
    return msg


@pytest.mark.parametrize(('msg', 'decode', 'reason'), [
    (_raw('consensus', [1, 0, 1, 1, 0, 0, 0]), lambda m: Consensus.decode(m, n=4, senders=(1,)),
     'payload length 3, expected 5'),
    (_raw('consensus', [1, 0, 9, 1, 0, 0, 0, 0, 0]),
     lambda m: Consensus.decode(m, n=4, senders=(1,)), 'unknown sender 9'),
    (_raw('consensus', [1, 0, 1, 1, 0, math.nan, 0, 0, 0]),
     lambda m: Consensus.decode(m, n=4, senders=(1,)), 'non-finite'),
    (_raw('consensus', [1.5, 0, 1, 1, 0, 0, 0, 0, 0]),
     lambda m: Consensus.decode(m, n=4, senders=(1,)), 'must be integers'),
    (_raw('consensus', [math.inf, 0, 1, 1, 0, 0, 0, 0, 0]),
     lambda m: Consensus.decode(m, n=4, senders=(1,)), 'finite integers'),
    (_raw('consensus', [1, 0, 1, 1, 0, 0, 0, 0]),
     lambda m: Consensus.decode(m, n=4, senders=(1,)), 'payload length 4, expected 5'),
    (_raw('consensus', [1, 0, 1, 1, -1, 0, 0, 0, 0]),
     lambda m: Consensus.decode(m, n=4, senders=(1,)), 'gen = -1'),
    (_raw('consensus', [1e308, 0, 1, 1, 0, 0, 0, 0, 0]),
     lambda m: Consensus.decode(m, n=4, senders=(1,)), 'beyond'),
    (_raw('consensus', [0, 0, 1, 1, 0, 0, 0, 0, 0]),
     lambda m: Consensus.decode(m, n=4, senders=(1,)), 'must be >= 1'),
    (_raw('estimate', [1, 0, 1, 1, 0, 0, 0, 0]),
     lambda m: Consensus.decode(m, n=4, senders=(1,)), 'layout label'),
    (_raw('measurement', [1, 0, -2, 1, 4, 0.5]),
     lambda m: Measurement.decode(m, sensor=3, rows=1), 'addressed to sensor 4'),
    (_raw('task', [5, 0, -1, 2, 5, 2, 1, 99, 0, 0, 0, 0, 0]),
     lambda m: TaskMessage.decode(m, n=4, sensors=range(1, 13)), 'unknown sensor id(s) [99]'),
    (_raw('task', [5, 0, -1, 2, 5, 3, 1, 2, 3, 0, 0, 0, 0]),
     lambda m: TaskMessage.decode(m, n=4, sensors=range(1, 13)), 'does not match'),
    (_raw('task', [5, 0, -1, 2, 5, 2, 2, 1, 0, 0, 0, 0, 0]),
     lambda m: TaskMessage.decode(m, n=4, sensors=range(1, 13)), 'ascending and distinct'),
    (_raw('control', [5, 0, -1, 2, 0.5, 0, 0]), lambda m: Control.decode(m, p=2),
     'must be 0 or 1'),
    (_raw('diagnostics', [5, 0, -1, 1, 2, 0, math.nan] + [0] * 15),
     lambda m: Diagnostics.decode(m, n=4), 'f = nan'),
    (_raw('ground_truth', [5, 0, 3, 0, 0, 0, 0, 0]), lambda m: GroundTruth.decode(m, n=4),
     'unknown sender 3'),
])
def test_decode_rejects_with_a_reason(msg, decode, reason):
    with pytest.raises(DecodeError, match='.*') as info:
        decode(msg)
    assert reason in str(info.value), str(info.value)


def test_topics_are_relative_except_clock_and_reliable():
    names = [topics.TASK, topics.REPORT, topics.CONTROL, topics.DIAGNOSTICS,
             topics.GROUND_TRUTH, topics.MISSION_END, topics.measurement_topic(3),
             topics.consensus_topic(3), topics.estimate_topic(3)]
    assert all(not n.startswith('/') for n in names) and topics.CLOCK == '/clock'
    assert len(set(names)) == len(names)
    from rclpy.qos import ReliabilityPolicy
    assert all(q.reliability == ReliabilityPolicy.RELIABLE for q in topics.QOS.values())


def test_wire_is_the_cdr_of_the_documented_message():
    from rclpy.serialization import serialize_message
    c = Consensus(t=7, rnd=2, sender=3, epoch=1, value=np.array([1.5, -2.0, 3.25, 1e-300]))
    wire = c.encode()
    assert isinstance(wire, bytes)
    msg = as_message(wire)
    assert msg.layout.dim[0].label == 'dsn_nav/consensus'
    assert list(msg.data) == [7, 2, 3, 1, 0, 1.5, -2.0, 3.25, 1e-300]
    # the fast framing is rclpy's own CDR, up to the padding (which serializers need not zero)
    other = serialize_message(msg)
    assert len(other) == len(wire)
    assert Consensus.decode(other, n=4, senders=(3,)).t == 7
    assert sum(a != b for a, b in zip(other, wire, strict=True)) <= 6
    fast = Consensus.decode(wire, n=4, senders=(3,))
    slow = Consensus.decode(msg, n=4, senders=(3,))
    assert fast.t == slow.t == 7 and fast.rnd == slow.rnd == 2
    assert np.array_equal(fast.value, slow.value) and np.array_equal(fast.value, c.value)


@pytest.mark.parametrize(('wire', 'reason'), [
    (b'', 'not a serialized'),
    (b'\x00\x01\x00\x00garbage!', 'not a serialized'),
    (Estimate(t=1, sender=1, epoch=1, xhat=np.zeros(4)).encode(), 'layout label'),
    (Consensus(t=1, rnd=0, sender=1, epoch=1, value=np.zeros(3)).encode(),
     'payload length 4, expected 5'),
    (Consensus(t=1, rnd=0, sender=1, epoch=1, value=np.array([0, math.inf, 0, 0])).encode(),
     'non-finite'),
])
def test_raw_bytes_are_validated_like_messages(wire, reason):
    with pytest.raises(DecodeError) as info:
        Consensus.decode(wire, n=4, senders=(1,))
    assert reason in str(info.value)


@pytest.mark.ros
@pytest.mark.timeout(30)
def test_rescue_dispatches_messages_no_executor_delivered(ros_context):
    """The guard in ``spin_until``: a message waiting in a subscription whose event never ran
    (here: the node is in no executor at all) is taken and handed to the callback once."""
    import time

    import rclpy

    from dsn_msgs_py.runtime import rescue
    node = rclpy.create_node('rescue_test', context=ros_context)
    try:
        got = []
        qos = topics.QOS['consensus']
        sub = node.create_subscription(Float64MultiArray, 'rescue_topic', got.append, qos,
                                       raw=True)
        pub = node.create_publisher(Float64MultiArray, 'rescue_topic', qos)
        deadline = time.monotonic() + 10
        while pub.get_subscription_count() < 1 or sub.get_publisher_count() < 1:
            assert time.monotonic() < deadline
            time.sleep(0.01)
        wire = Consensus(t=3, rnd=1, sender=2, epoch=1, value=np.arange(4.0)).encode()
        pub.publish(wire)
        n = 0
        while n == 0:
            assert time.monotonic() < deadline, 'the message never arrived'
            time.sleep(0.01)
            n = rescue([node])
        assert n == 1 and got == [wire]
        assert rescue([node]) == 0                  # nothing twice
    finally:
        node.destroy_node()
