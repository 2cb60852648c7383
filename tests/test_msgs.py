"""The message contract: one round trip per message type, every rejection has a reason, the
fast decoders agree with the checked ones, and authentication binds a frame to its topic."""

from __future__ import annotations

import dataclasses
import math

from hypothesis import given, HealthCheck, settings
from hypothesis import strategies as st
import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from rosgraph_msgs.msg import Clock

from dsn_msgs_py import codec, topics
from dsn_msgs_py.errors import DecodeError
from dsn_msgs_py.messages import (
    Auth,
    clock_frame,
    Consensus,
    Control,
    decode_clock,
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
    step_of,
    StepTiming,
    TaskSwitch,
    TriggerStatus,
    TYPES,
)

DT = 0.01


def obj(kind: str, wire: bytes):
    """The message object of a frame (what a non-raw subscription would deliver)."""
    return deserialize_message(wire, TYPES[kind])


X = np.array([1.0 / 3.0, -2.5e-17, 1e300, -0.0])  # exact float64 bit patterns must survive


def same_bits(a: np.ndarray, b: np.ndarray) -> bool:
    return a.dtype == b.dtype and a.tobytes() == b.tobytes()


def test_measurement_round_trip():
    m = Measurement(t=7, epoch=2, sensor=3, y=X[:2])
    got = Measurement.decode(m.encode(DT), sensor=3, rows=2)
    assert (got.t, got.epoch, got.sensor) == (7, 2, 3) and same_bits(got.y, X[:2])


def test_consensus_round_trip():
    m = Consensus(t=9, rnd=4, sender=5, epoch=1, value=X, gen=2)
    got = Consensus.decode(m.encode(), n=4, senders=(5, 6))
    assert (got.t, got.rnd, got.sender, got.epoch, got.gen) == (9, 4, 5, 1, 2)
    assert same_bits(got.value, X)


def test_estimate_round_trip():
    e = Estimate(t=1, sender=12, epoch=3, xhat=X)
    got = Estimate.decode(e.encode(DT), n=4, senders=(12,))
    assert (got.t, got.sender, got.epoch, got.gen) == (1, 12, 3, 0) and same_bits(got.xhat, X)
    got = Estimate.report_decoder(4, frozenset({12}))(e.encode_report(DT))
    assert got == dataclasses.replace(got, t=1, sender=12, epoch=3, gen=0)
    assert same_bits(got.xhat, X)
    with pytest.raises(DecodeError, match='not a serialized dsn_interfaces/msg/Report'):
        Estimate.report_decoder(4, frozenset({12}))(e.encode(DT))  # the estimate topic's type


def test_estimate_carries_receipts_and_late_values():
    """Real time: an estimate carries its step's receipt masks (any L decodes; the fast path
    is the one of the L it was made for) and its late-value count."""
    masks = (0b11, 0b01, 2 ** 64 - 1, 0, 0b10)
    e = Estimate(t=8, sender=5, epoch=2, xhat=X, gen=0, receipts=masks, late=3)
    for rounds in (0, 5, 7):
        got = Estimate.decode(e.encode(DT), n=4, senders=(5,), rounds=rounds)
        assert (got.t, got.receipts, got.late) == (8, masks, 3) and same_bits(got.xhat, X)
    assert Estimate.framer(4, DT, 5)(8, 5, 2, X, 0, masks, 3) == e.encode(DT)
    plain = Estimate.decode(Estimate(t=8, sender=5, epoch=2, xhat=X).encode(DT), n=4,
                            senders=(5,), rounds=5)
    assert (plain.receipts, plain.late) == ((), 0)


def test_step_timing_round_trip_and_checks():
    s = StepTiming(t=12, scheduled=0.11, control_in=0.1125, release=0.1125, control_late=True)
    assert StepTiming.decode(s.encode()) == s
    bad = StepTiming(t=12, scheduled=math.nan, control_in=0.0, release=0.0, control_late=False)
    with pytest.raises(DecodeError, match='non-finite'):
        StepTiming.decode(bad.encode())


def test_task_message_round_trip():
    m = TaskSwitch(t=407, eta=2, reporting=5, recipients=(1, 2, 3, 4, 5, 6, 7, 8), xhat=X)
    got = TaskSwitch.decode(m.encode(), n=4, sensors=range(1, 13))
    assert (got.t, got.eta, got.reporting, got.recipients) == (407, 2, 5, m.recipients)
    assert got.members == () and same_bits(got.xhat, X)
    m = TaskSwitch(t=9, eta=2, reporting=5, recipients=(1, 2, 5, 7, 8), xhat=X,
                    members=(5, 7, 8))
    got = TaskSwitch.decode(m.encode(), n=4, sensors=range(1, 13))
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
    msg = obj('reconfiguration', go.encode())
    msg.phase = 7
    with pytest.raises(DecodeError, match='phase 7'):
        ReconfigMessage.decode(msg, sensors=ids)


def test_progress_round_trip_and_kind():
    p = Progress(t=148, sender=3, epoch=1, seq=2)
    assert Progress.decode(p.encode(DT), senders=(3,)) == p
    assert kind_of(p.encode(DT)) == 'progress'
    assert kind_of(obj('report', p.encode(DT))) == 'progress'
    assert kind_of(Estimate(t=1, sender=3, epoch=1, xhat=X).encode_report(DT)) == 'estimate'
    assert kind_of(b'garbage') is None
    with pytest.raises(DecodeError, match='seq 0'):
        Progress.decode(Progress(t=1, sender=3, epoch=1, seq=0).encode(DT), senders=(3,))
    with pytest.raises(DecodeError, match='not a progress answer'):
        Progress.decode(Estimate(t=1, sender=3, epoch=1, xhat=X).encode_report(DT),
                        senders=(3,))


def test_control_round_trip():
    for done in (False, True):
        got = Control.decode(Control(t=3, eta_next=2, u=X[:2], mission_complete=done)
                             .encode(DT), p=2)
        assert (got.t, got.eta_next, got.mission_complete) == (3, 2, done)
        assert same_bits(got.u, X[:2])


def test_trigger_status_round_trip_allows_infinite_bounds():
    d = TriggerStatus(t=5, eta=1, eta_next=2, m=4, f=math.inf, radius=5.0, h_e=math.inf,
                      h_c=0.25,
                    g_e=1.0 / 7.0, g_c=3.0, hbar_e=math.inf, hbar_c=1e10, dwell=2, hit=True,
                    mission_complete=False, r=X)
    got = TriggerStatus.decode(d.encode(DT), n=4)
    assert (got.gen, got.members) == (0, ())
    d = dataclasses.replace(d, gen=3, members=(1, 3, 4))
    got = TriggerStatus.decode(d.encode(DT), n=4)
    for f in ('t', 'eta', 'eta_next', 'm', 'f', 'h_e', 'h_c', 'g_e', 'g_c', 'hbar_e', 'hbar_c',
              'dwell', 'hit', 'mission_complete', 'gen', 'members'):
        assert getattr(got, f) == getattr(d, f), f
    assert same_bits(got.r, X)


def test_ground_truth_round_trip():
    got = GroundTruth.decode(GroundTruth(t=11, x=X).encode(DT), n=4)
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


def _fields(o: object) -> list[object]:
    return [v.tobytes() if isinstance(v, np.ndarray) else v
            for v in (getattr(o, f.name) for f in dataclasses.fields(o))]


def test_stamped_frames_carry_the_simulated_time():
    for kind, wire in [
            ('measurement', Measurement(t=150, epoch=1, sensor=3, y=X[:1]).encode(DT)),
            ('estimate', Estimate(t=150, sender=3, epoch=1, xhat=X).encode(DT)),
            ('report', Estimate(t=150, sender=3, epoch=1, xhat=X).encode_report(DT)),
            ('control', Control(t=150, eta_next=1, u=X[:2], mission_complete=False)
             .encode(DT)),
            ('ground_truth', GroundTruth(t=150, x=X).encode(DT))]:
        stamp = obj(kind, wire).header.stamp
        assert (stamp.sec, stamp.nanosec) == (1, 500_000_000), kind
        assert step_of(kind, wire) == 150
    assert step_of('ready', Ready(sender=1).encode()) is None


#: One valid message of every kind, with its decoder (fixed parameters: n = 4, p = 2, ...).
CASES = {
    'consensus': (Consensus(t=9, rnd=4, sender=5, epoch=1, value=X, gen=2).encode(),
                  lambda w: Consensus.decode(w, n=4, senders=(5,))),
    'estimate': (Estimate(t=9, sender=5, epoch=3, xhat=X, gen=1, receipts=(3, 1, 2),
                          late=2).encode(DT),
                 lambda w: Estimate.decode(w, n=4, senders=(5,), rounds=3)),
    'timing': (StepTiming(t=4, scheduled=0.03, control_in=0.031, release=0.031,
                          control_late=True).encode(), StepTiming.decode),
    'report': (Estimate(t=9, sender=5, epoch=3, xhat=X, gen=1).encode_report(DT),
               lambda w: Estimate.report_decoder(4, frozenset({5}))(w)),
    'measurement': (Measurement(t=7, epoch=2, sensor=3, y=X[:2]).encode(DT),
                    lambda w: Measurement.decode(w, sensor=3, rows=2)),
    'control': (Control(t=3, eta_next=2, u=X[:2], mission_complete=True).encode(DT),
                lambda w: Control.decode(w, p=2)),
    'trigger_status': (TriggerStatus(t=5, eta=1, eta_next=1, m=4, f=0.5, radius=5.0, h_e=0.25,
                                     h_c=0.125,
                                     g_e=1.0 / 7.0, g_c=3.0, hbar_e=2.0, hbar_c=1e10, dwell=2,
                                     hit=True, mission_complete=False, r=X, gen=2).encode(DT),
                       lambda w: TriggerStatus.decode(w, n=4)),
    'ground_truth': (GroundTruth(t=11, x=X).encode(DT), lambda w: GroundTruth.decode(w, n=4)),
    'task': (TaskSwitch(t=9, eta=2, reporting=5, recipients=(1, 2, 5, 7, 8), xhat=X,
                        members=(5, 7, 8)).encode(),
             lambda w: TaskSwitch.decode(w, n=4, sensors=range(1, 13))),
    'mission_end': (MissionEnd(t=9, mission_complete=True, steps=9).encode(),
                    MissionEnd.decode),
    'ready': (Ready(sender=-3).encode(), lambda w: Ready.decode(w, senders=(-3, 1))),
    'start': (Start(nodes=5).encode(), Start.decode),
    'reconfiguration': (ReconfigMessage(t=150, eta=1, gen=1, phase='go', seq=1, reporting=1,
                                 members=(1, 3, 4), dead=(2,), redo=148,
                                 progress=((1, 148), (3, 149), (4, 150))).encode(),
                 lambda w: ReconfigMessage.decode(w, sensors=range(1, 13))),
}


@pytest.mark.parametrize('kind', sorted(CASES))
def test_the_fast_path_decodes_like_the_full_checks(kind):
    """Bytes take the fast path, the message object the checked path (rclpy's deserializer
    and every check): both give the same fields, bit for bit."""
    wire, decode = CASES[kind]
    assert _fields(decode(wire)) == _fields(decode(obj(kind, wire)))


def _outcome(decode, msg):
    try:
        return _fields(decode(msg))
    except DecodeError as exc:
        return ('rejected', exc.code)


@pytest.mark.parametrize('kind', sorted(CASES))
@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data())
def test_any_bytes_decode_like_the_checked_path(kind, data):
    """For random byte strings and mutated valid frames, decoding the bytes (fast path, else
    the checked path) and decoding rclpy's deserialization of them (checked path only) give
    the same message or a rejection of the same class."""
    wire, decode = CASES[kind]
    frame = bytearray(wire)
    how = data.draw(st.sampled_from(['flip', 'flip', 'truncate', 'random']))
    if how == 'flip':
        for _ in range(data.draw(st.integers(1, 3))):
            frame[data.draw(st.integers(0, len(frame) - 1))] = data.draw(st.integers(0, 255))
    elif how == 'truncate':
        del frame[data.draw(st.integers(0, len(frame) - 1)):]
    else:
        frame = bytearray(data.draw(st.binary(max_size=len(frame) + 8)))
    raw = bytes(frame)
    try:
        message = deserialize_message(raw, TYPES[kind])
    except Exception:  # noqa: BLE001 - not a frame of this type at all
        with pytest.raises(DecodeError) as info:
            decode(raw)
        assert info.value.code == 'malformed'
        return
    assert _outcome(decode, raw) == _outcome(decode, message)


def test_framers_write_what_encode_writes():
    c = Consensus(t=9, rnd=4, sender=5, epoch=1, value=X, gen=2)
    assert Consensus.framer(4)(9, 4, 5, 1, X, 2) == c.encode()
    e = Estimate(t=9, sender=5, epoch=3, xhat=X, gen=1)
    assert Estimate.framer(4, DT)(9, 5, 3, X, 1) == e.encode(DT)
    assert Estimate.report_framer(4, DT)(9, 5, 3, X, 1) == e.encode_report(DT)
    with pytest.raises(ValueError, match='3 values, this framer takes 4'):
        Consensus.framer(4)(9, 4, 5, 1, X[:3], 2)
    with pytest.raises(ValueError, match='float64'):
        Consensus.framer(4)(9, 4, 5, 1, np.ones(4, dtype=np.float32), 2)
    read = Consensus.reader(4, frozenset({5}))
    t, rnd, sender, epoch, value, gen = read(c.encode())
    assert (t, rnd, sender, epoch, gen) == (9, 4, 5, 1, 2) and type(value) is tuple
    assert same_bits(np.array(value), X)
    # A value given as Python floats frames to the same bytes as the array.
    assert Consensus.framer(4)(9, 4, 5, 1, value, 2) == c.encode()
    # Anything the fast reader does not accept is left to decode(), which names the reason.
    assert read(Consensus(t=9, rnd=4, sender=6, epoch=1, value=X).encode()) is None
    assert read(c.encode()[:-8]) is None and read(obj('consensus', c.encode())) is None


def _bad(kind: str, wire: bytes, **fields):
    msg = obj(kind, wire)
    for k, v in fields.items():
        setattr(msg, k, v)
    return msg


_C = Consensus(t=1, rnd=0, sender=1, epoch=1, value=np.zeros(4)).encode()
_T = CASES['task'][0]


@pytest.mark.parametrize(('msg', 'decode', 'reason'), [
    (_bad('consensus', _C, x=[0.0] * 3), lambda m: Consensus.decode(m, n=4, senders=(1,)),
     'x has 3 values, expected 4'),
    (_bad('consensus', _C, sender=9), lambda m: Consensus.decode(m, n=4, senders=(1,)),
     'unknown sender 9'),
    (_bad('consensus', _C, x=[0.0, math.nan, 0.0, 0.0]),
     lambda m: Consensus.decode(m, n=4, senders=(1,)), 'non-finite'),
    (_bad('consensus', _C, step=0), lambda m: Consensus.decode(m, n=4, senders=(1,)),
     'must be >= 1'),
    (obj('estimate', CASES['estimate'][0]), lambda m: Consensus.decode(m, n=4, senders=(1,)),
     'is not a dsn_interfaces/msg/Consensus'),
    (_bad('measurement', CASES['measurement'][0], sensor=4),
     lambda m: Measurement.decode(m, sensor=3, rows=2), 'addressed to sensor 4'),
    (_bad('task', _T, recipients=[1, 99]),
     lambda m: TaskSwitch.decode(m, n=4, sensors=range(1, 13)), 'unknown sensor id(s) [99]'),
    (_bad('task', _T, x_hat=[0.0] * 5),
     lambda m: TaskSwitch.decode(m, n=4, sensors=range(1, 13)), 'x_hat has 5 values'),
    (_bad('task', _T, recipients=[2, 1]),
     lambda m: TaskSwitch.decode(m, n=4, sensors=range(1, 13)), 'ascending and distinct'),
    (_bad('task', _T, eta=1),
     lambda m: TaskSwitch.decode(m, n=4, sensors=range(1, 13)), 'starts a task >= 2'),
    (_bad('trigger_status', CASES['trigger_status'][0], f=math.nan),
     lambda m: TriggerStatus.decode(m, n=4), 'f = nan'),
    (_bad('trigger_status', CASES['trigger_status'][0], g_e=math.inf),
     lambda m: TriggerStatus.decode(m, n=4), 'g_e = inf'),
    (_bad('ground_truth', CASES['ground_truth'][0], x=[1.0] * 3),
     lambda m: GroundTruth.decode(m, n=4), 'x has 3 values'),
])
def test_decode_rejects_with_a_reason(msg, decode, reason):
    with pytest.raises(DecodeError, match='.*') as info:
        decode(msg)
    assert reason in str(info.value), str(info.value)


@pytest.mark.parametrize(('wire', 'reason'), [
    (b'', 'not a serialized'),
    (b'\x00\x01\x00\x00garbage!', 'not a serialized'),
    (_C[:-1], 'not a serialized dsn_interfaces/msg/Consensus (91 bytes)'),
    (Consensus(t=1, rnd=0, sender=1, epoch=1, value=np.zeros(3)).encode(),
     'x has 3 values, expected 4'),
    (Consensus(t=1, rnd=0, sender=1, epoch=1, value=np.array([0, math.inf, 0, 0])).encode(),
     'non-finite'),
])
def test_raw_bytes_are_validated_like_messages(wire, reason):
    with pytest.raises(DecodeError) as info:
        Consensus.decode(wire, n=4, senders=(1,))
    assert reason in str(info.value)


def test_authentication_binds_a_frame_to_its_key_and_topic():
    auth = Auth(b'k' * 32)
    cls = TYPES['consensus']
    topic = '/sensor_1/consensus'
    plain = CASES['consensus'][0]
    sealed = auth.seal(topic, cls, plain)
    assert len(sealed) == len(plain) and sealed[:-32] == plain[:-32] and sealed != plain
    assert auth.open(topic, cls, sealed) == sealed
    assert obj('consensus', sealed).auth_tag.tobytes() == sealed[-32:]
    for other, code in [(plain, 'unauthenticated'),
                        (sealed[:20] + bytes([sealed[20] ^ 1]) + sealed[21:], 'bad_signature'),
                        (Auth(b'j' * 32).seal(topic, cls, plain), 'bad_signature'),
                        (b'\x00\x01junk', 'malformed')]:
        with pytest.raises(DecodeError) as info:
            auth.open(topic, cls, other)
        assert info.value.code == code
    with pytest.raises(DecodeError, match='/sensor_2/consensus') as info:
        auth.open('/sensor_2/consensus', cls, sealed)         # replayed onto another topic
    assert info.value.code == 'bad_signature'
    # A key holder's frame serialized by rclpy (other padding, trailing bytes) is accepted as
    # its canonical form.
    theirs = serialize_message(obj('trigger_status', auth.seal(
        '/trigger_status', TYPES['trigger_status'], CASES['trigger_status'][0])))
    canon = auth.open('/trigger_status', TYPES['trigger_status'], theirs)
    assert canon == auth.seal('/trigger_status', TYPES['trigger_status'],
                              CASES['trigger_status'][0])
    assert Auth(None).open(topic, cls, plain) == plain and not Auth(None).enabled


def test_every_type_ends_with_the_tag_and_is_described_once():
    for kind, cls in TYPES.items():
        last = codec.describe(cls).fields[-1]
        assert (last.name, last.kind, last.count) == ('auth_tag', 'array', 32), kind
        assert topics.TYPES[kind] is cls
    assert len(TYPES) == 13 and set(TYPES.values()) == {
        c for c in topics.TYPES.values() if c.__module__.startswith('dsn_interfaces')}


def test_topics_are_relative_except_clock_and_diagnostics_and_reliable():
    names = [topics.TASK, topics.REPORT, topics.CONTROL, topics.TRIGGER_STATUS,
             topics.GROUND_TRUTH, topics.MISSION_END, topics.measurement_topic(3),
             topics.consensus_topic(3), topics.estimate_topic(3)]
    assert all(not n.startswith('/') for n in names) and topics.CLOCK == '/clock'
    assert topics.DIAGNOSTICS == '/diagnostics'
    assert {topics.kind_of_topic(n) for n in names[-3:]} == {'measurement', 'consensus',
                                                             'estimate'}
    assert topics.kind_of_topic('/run1/alive/sensor_3') == 'alive'
    assert set(topics.TYPES) == set(topics.QOS)
    assert len(set(names)) == len(names)
    from rclpy.qos import ReliabilityPolicy
    assert all(q.reliability == ReliabilityPolicy.RELIABLE for q in topics.QOS.values())


def test_wire_is_the_cdr_of_the_documented_message():
    c = Consensus(t=7, rnd=2, sender=3, epoch=1, value=np.array([1.5, -2.0, 3.25, 1e-300]))
    wire = c.encode()
    msg = obj('consensus', wire)
    assert (msg.step, msg.round, msg.sender, msg.epoch, msg.gen) == (7, 2, 3, 1, 0)
    assert list(msg.x) == [1.5, -2.0, 3.25, 1e-300] and not msg.auth_tag.any()
    # rclpy's own CDR of the same message: equal up to the padding (serializers need not
    # zero it), and it decodes the same.
    other = serialize_message(msg)
    assert len(other) == len(wire)
    assert _fields(Consensus.decode(other, n=4, senders=(3,))) == _fields(c)


@pytest.mark.ros
@pytest.mark.timeout(30)
def test_rescue_dispatches_messages_no_executor_delivered(ros_context):
    """The guard in ``spin_until``: a message waiting in a subscription whose event never ran
    (here: the node is in no executor at all) is taken and handed to the callback once."""
    import time

    import rclpy

    from dsn_runtime.runtime import rescue
    node = rclpy.create_node('rescue_test', context=ros_context)
    try:
        got = []
        qos = topics.QOS['consensus']
        sub = node.create_subscription(TYPES['consensus'], 'rescue_topic', got.append, qos,
                                       raw=True)
        pub = node.create_publisher(TYPES['consensus'], 'rescue_topic', qos)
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
