"""Typed messages of the dsn_nav protocol and their encoding to standard ROS 2 messages.

Every protocol message except the clock travels as a ``std_msgs/Float64MultiArray`` whose
``data`` is ``HEADER + payload`` (float64, so estimates and controls travel bit-exactly) and
whose single ``layout.dim[0]`` has ``label`` = the message kind (``dsn_nav/<kind>``) and
``size = stride = len(data)``. ``std_msgs/Float64MultiArray`` is deprecated in Jazzy's own
``.msg`` comment; this module is the one place that defines the layout, labels and validation
(no message compilation is available to the PyPI wheels).

On the wire: ``encode()`` returns the CDR serialization of that ``Float64MultiArray`` (built
from a fixed per-kind prefix plus the doubles: the same bytes rclpy's serializer writes, up to
padding), nodes publish those bytes and subscribe with ``raw=True``, and ``decode()`` takes
either the bytes or a message object. Skipping the Python message objects halves the per-hop
cost in one process (measured 21 -> 9 us one way; docs/PERFORMANCE.md). Any other tool sees an
ordinary ``std_msgs/msg/Float64MultiArray``.

Header (every kind): ``[t, l, sender, epoch]``

``t``       the step the content belongs to (1-based)
``l``       the consensus round (``consensus``); 0 where not relevant
``sender``  a sensor id (>= 0), :data:`ROBOT` (-1) or :data:`PLANT` (-2)
``epoch``   the task ``eta`` the sender had in force for this content

Payloads (``n`` = state dimension, ``p`` = input dimension, ``M_i`` = rows of ``C_i``):

================  ==========================================================================
``measurement``   ``[sensor, y_1..y_{M_i}]``; ``epoch`` = the task decided for ``t``
``consensus``     ``x_bar_{i,l}(t)`` (n)
``estimate``      ``x_hat_i(t)`` (n): also the report to the robot (its own topic)
``task``          ``[reporting, N_r, recipient_1..recipient_{N_r}, x_hat_1..x_hat_n]``;
                  ``epoch`` = the new task ``eta``
``control``       ``[mission_complete, u_1..u_p]``; ``epoch`` = ``eta_next``
``diagnostics``   ``[eta_next, m, f, h_e, h_c, g_e, g_c, hbar_e, hbar_c, dwell, hit,
                  mission_complete, r_1..r_n]``; ``epoch`` = ``eta`` (the task evaluated)
``ground_truth``  ``x(t)`` (n)
``mission_end``   ``[mission_complete, steps]``; ``t`` = the last step run
``ready``         ``[]``: the sender's endpoints have all matched (start-up barrier); ``t`` = 1
``start``         ``[nodes]``: the robot heard ``ready`` from every node; step 1 may begin
================  ==========================================================================

Decoding validates the label, the length, finiteness, integrality of the integer fields and the
sender against the set of known senders, and raises :class:`~dsn_msgs_py.errors.DecodeError`
naming the reason.
"""

from __future__ import annotations

import array
from collections.abc import Collection
from dataclasses import dataclass
import functools
import math
import struct

from builtin_interfaces.msg import Time
import numpy as np
from numpy.typing import NDArray
from rclpy.serialization import deserialize_message
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from dsn_msgs_py.errors import DecodeError

Array = NDArray[np.float64]

#: Field names of the header every message starts with.
HEADER = ('t', 'l', 'sender', 'epoch')
HEADER_LEN = len(HEADER)
#: Sender id of the robot.
ROBOT = -1
#: Sender id of the plant simulator.
PLANT = -2
#: Sender id of the recorder.
RECORDER = -3

LABEL_PREFIX = 'dsn_nav/'
KINDS = ('measurement', 'consensus', 'estimate', 'task', 'control', 'diagnostics',
         'ground_truth', 'mission_end', 'ready', 'start')

DIAG_FIELDS = ('eta_next', 'm', 'f', 'h_e', 'h_c', 'g_e', 'g_c', 'hbar_e', 'hbar_c', 'dwell',
               'hit', 'mission_complete')
_DIAG_LEN = len(DIAG_FIELDS)
# Bounds may legitimately be +inf (an unbounded tracker) but never NaN.
_DIAG_MAY_BE_INF = frozenset(('f', 'h_e', 'h_c', 'hbar_e', 'hbar_c'))


# ------------------------------------------------------------------------------------------
# Low-level framing


#: What travels: the CDR serialization of a ``std_msgs/Float64MultiArray`` (what nodes publish
#: and what raw subscriptions deliver), or the message object itself (tools and tests).
Wire = bytes | Float64MultiArray


def _template(kind: str, size: int) -> Float64MultiArray:
    msg = Float64MultiArray()
    msg.layout.dim = [MultiArrayDimension(label=LABEL_PREFIX + kind, size=size, stride=size)]
    msg.data = array.array('d', bytes(8 * size))
    return msg


def _align(buf: bytearray, n: int) -> None:
    # CDR aligns relative to the end of the 4-byte encapsulation header.
    while (len(buf) - 4) % n:
        buf.append(0)


@functools.lru_cache(maxsize=64)
def _layout(kind: str) -> tuple[int, int, int, int]:
    """Byte offsets ``(pad1_start, pad1_end, pad2_start, start)`` of a ``kind`` frame.

    ``[pad1_start, pad1_end)`` pads the label to 4 bytes, ``[pad2_start, start)`` the sequence
    length to 8 before the doubles. Serializers need not zero padding (rclpy's does not), so
    frames are compared without it.
    """
    buf = bytearray(b'\x00\x01\x00\x00')            # CDR little endian
    buf += struct.pack('<I', 1)                      # layout.dim: one dimension
    label = (LABEL_PREFIX + kind).encode('utf-8') + b'\0'
    buf += struct.pack('<I', len(label)) + label
    p1 = len(buf)
    _align(buf, 4)
    p1e = len(buf)
    buf += bytes(16)                                 # size, stride, data_offset, data length
    p2 = len(buf)
    _align(buf, 8)
    return p1, p1e, p2, len(buf)


@functools.lru_cache(maxsize=512)
def _prefix(kind: str, size: int) -> bytes:
    """The CDR bytes of a ``kind`` message of ``size`` doubles that precede the doubles
    (padding zeroed).

    The label is fixed per kind, so the doubles always start at the same, 8-aligned offset and
    every field before them (encapsulation, label, ``size``, ``stride``, ``data_offset`` = 0,
    the sequence length) is the same for every message of that kind and size. Checked once
    against rclpy's own deserializer.
    """
    p1, p1e, p2, start = _layout(kind)
    buf = bytearray(b'\x00\x01\x00\x00')
    buf += struct.pack('<I', 1)
    label = (LABEL_PREFIX + kind).encode('utf-8') + b'\0'
    buf += struct.pack('<I', len(label)) + label
    _align(buf, 4)
    buf += struct.pack('<IIII', size, size, 0, size)
    _align(buf, 8)
    head = bytes(buf)
    back = deserialize_message(head + bytes(8 * size), Float64MultiArray)
    want = _template(kind, size)
    if (len(head) != start or back.layout.dim[0].label != want.layout.dim[0].label
            or back.layout.dim[0].size != size or back.layout.dim[0].stride != size
            or back.layout.data_offset != 0 or len(back.data) != size):
        raise AssertionError('unexpected CDR layout of std_msgs/Float64MultiArray')
    return head


def _prefix_len(kind: str) -> int:
    return _layout(kind)[3]


def _frame(kind: str, t: int, rnd: int, sender: int, epoch: int, *parts: Array) -> bytes:
    """Serialize header + parts as a ``kind`` message: fixed CDR prefix + the doubles."""
    data = array.array('d', (float(t), float(rnd), float(sender), float(epoch)))
    for p in parts:
        data.frombytes(np.ascontiguousarray(p, dtype=np.float64).tobytes())
    return _prefix(kind, len(data)) + data.tobytes()


def as_message(wire: Wire) -> Float64MultiArray:
    """The ``Float64MultiArray`` of serialized bytes (for tools and tests)."""
    if isinstance(wire, Float64MultiArray):
        return wire
    return deserialize_message(bytes(wire), Float64MultiArray)


_HEADER_STRUCT = struct.Struct(f'<{HEADER_LEN}d')
_PREFIXES: dict[tuple[str, int], bytes] = {}


def _unframe_bytes(kind: str, wire: bytes) -> tuple[tuple[float, ...], Array] | None:
    """Fast path: ``(header, payload)`` of a well-formed ``kind`` frame, None if it is not one.

    Every byte before the doubles but the padding must equal the expected prefix. The payload
    is a read-only view of the (immutable) bytes: no copy.
    """
    p1, p1e, p2, start = _layout(kind)
    body = len(wire) - start
    if body < 8 * HEADER_LEN or body % 8:
        return None
    key = (kind, body // 8)
    pre = _PREFIXES.get(key)
    if pre is None:
        pre = _PREFIXES[key] = _prefix(kind, body // 8)
    if wire[:p1] != pre[:p1] or wire[p1e:p2] != pre[p1e:p2]:
        return None
    head = _HEADER_STRUCT.unpack_from(wire, start)
    return head, np.frombuffer(wire, dtype=np.float64, offset=start + 8 * HEADER_LEN)


def _unframe(kind: str, msg: Wire, *, length: int | None = None,
             min_length: int | None = None, senders: Collection[int] | None = None,
             finite: bool = True) -> tuple[int, int, int, int, Array]:
    """Check the label and the header; return ``(t, l, sender, epoch, payload)``.

    ``msg`` is serialized CDR (raw subscriptions) or a ``Float64MultiArray``. Well-formed
    frames take a fast path (one bytes comparison with the expected prefix); anything else is
    deserialized and checked field by field, so a rejection names what is wrong.
    (Scalar Python on purpose: this runs for every received message.)
    """
    fast = None
    if isinstance(msg, (bytes, bytearray, memoryview)):
        wire = msg if isinstance(msg, bytes) else bytes(msg)
        fast = _unframe_bytes(kind, wire)
        if fast is None:
            try:
                msg = deserialize_message(wire, Float64MultiArray)
            except Exception:  # noqa: BLE001 - any failure of the CDR decoder
                raise DecodeError(kind, f'not a serialized std_msgs/Float64MultiArray '
                                        f'({len(wire)} bytes)') from None
    if fast is None:
        assert isinstance(msg, Float64MultiArray)
        dims = msg.layout.dim
        if len(dims) != 1 or dims[0].label != LABEL_PREFIX + kind:
            got = [d.label for d in dims]
            raise DecodeError(kind, f'layout label must be [{LABEL_PREFIX + kind!r}], '
                                    f'got {got}')
        raw = msg.data
        if dims[0].size != len(raw):
            raise DecodeError(kind, f'layout size {dims[0].size} != data length {len(raw)}')
        if len(raw) < HEADER_LEN:
            raise DecodeError(kind, f'data length {len(raw)} is shorter than the header '
                                    f'{HEADER}')
        head = tuple(float(v) for v in raw[:HEADER_LEN])
        # A copy: the decoded object must not alias the message's buffer.
        payload = np.array(raw[HEADER_LEN:], dtype=np.float64)
    else:
        head, payload = fast
    plen = payload.shape[0]
    if length is not None and plen != length:
        raise DecodeError(kind, f'payload length {plen}, expected {length}')
    if min_length is not None and plen < min_length:
        raise DecodeError(kind, f'payload length {plen}, expected at least {min_length}')
    h0, h1, h2, h3 = head
    try:
        t, rnd, sender, epoch = int(h0), int(h1), int(h2), int(h3)
    except (OverflowError, ValueError):
        raise DecodeError(kind, f'header {list(head)} must be finite integers') from None
    if t != h0 or rnd != h1 or sender != h2 or epoch != h3:
        raise DecodeError(kind, f'header {list(head)} must be integers')
    if t < 1:
        raise DecodeError(kind, f'step t = {t} must be >= 1')
    if rnd < 0 or epoch < 0:
        raise DecodeError(kind, f'round l = {rnd} and epoch = {epoch} must be >= 0')
    if senders is not None and sender not in senders:
        raise DecodeError(kind, f'unknown sender {sender}')
    if finite and not np.isfinite(payload).all():
        raise DecodeError(kind, 'payload contains a non-finite value')
    return t, rnd, sender, epoch, payload


def _as_int(kind: str, name: str, value: float) -> int:
    if not math.isfinite(value) or value != round(value):
        raise DecodeError(kind, f'{name} = {float(value)!r} must be an integer')
    return int(value)


def _as_flag(kind: str, name: str, value: float) -> bool:
    if value not in (0.0, 1.0):
        raise DecodeError(kind, f'{name} = {float(value)!r} must be 0 or 1')
    return value == 1.0


# ------------------------------------------------------------------------------------------
# Messages


@dataclass(frozen=True, slots=True)
class Measurement:
    """``y_i(t) = C_i x(t) + v_i(t)`` for sensor ``sensor``; ``epoch`` = task decided for ``t``."""

    t: int
    epoch: int
    sensor: int
    y: Array

    def encode(self) -> bytes:
        """Serialized (CDR ``Float64MultiArray``; sender :data:`PLANT`)."""
        return _frame('measurement', self.t, 0, PLANT, self.epoch,
                      np.array([float(self.sensor)]), self.y)

    @staticmethod
    def decode(msg: Wire, *, sensor: int, rows: int) -> Measurement:
        """Decode; ``sensor`` is the expected recipient, ``rows`` = ``M_i``."""
        t, _, _, epoch, pl = _unframe('measurement', msg, length=1 + rows, senders=(PLANT,))
        sid = _as_int('measurement', 'sensor', pl[0])
        if sid != sensor:
            raise DecodeError('measurement', f'addressed to sensor {sid}, expected {sensor}')
        if epoch < 1:
            raise DecodeError('measurement', f'epoch {epoch} must be a task (>= 1)')
        return Measurement(t=t, epoch=epoch, sensor=sid, y=pl[1:])


@dataclass(frozen=True, slots=True)
class Consensus:
    """``x_bar_{sender,l}(t)``, the value sensor ``sender`` exchanges in round ``l + 1``
    (``rnd`` = ``l``)."""

    t: int
    rnd: int
    sender: int
    epoch: int
    value: Array

    def encode(self) -> bytes:
        """Serialized (CDR ``Float64MultiArray``)."""
        return _frame('consensus', self.t, self.rnd, self.sender, self.epoch, self.value)

    @staticmethod
    def decode(msg: Wire, *, n: int, senders: Collection[int]) -> Consensus:
        """Decode; ``n`` = state dimension, ``senders`` = the sensors expected on the topic."""
        t, rnd, sender, epoch, pl = _unframe('consensus', msg, length=n, senders=senders)
        return Consensus(t=t, rnd=rnd, sender=sender, epoch=epoch, value=pl)


@dataclass(frozen=True, slots=True)
class Estimate:
    """``x_hat_sender(t)`` at the start of step ``t`` (estimate topic and robot report)."""

    t: int
    sender: int
    epoch: int
    xhat: Array

    def encode(self) -> bytes:
        """Serialized (CDR ``Float64MultiArray``)."""
        return _frame('estimate', self.t, 0, self.sender, self.epoch, self.xhat)

    @staticmethod
    def decode(msg: Wire, *, n: int, senders: Collection[int]) -> Estimate:
        """Decode; ``n`` = state dimension, ``senders`` = the sensors expected on the topic."""
        t, _, sender, epoch, pl = _unframe('estimate', msg, length=n, senders=senders)
        return Estimate(t=t, sender=sender, epoch=epoch, xhat=pl)


@dataclass(frozen=True, slots=True)
class TaskMessage:
    """The robot's ``M_eta = {eta, x_hat_s(t), s_eta}`` sent at step ``t`` to ``recipients``."""

    t: int
    eta: int
    reporting: int
    recipients: tuple[int, ...]
    xhat: Array

    def encode(self) -> bytes:
        """Serialized (CDR ``Float64MultiArray``; sender :data:`ROBOT`)."""
        head = np.array([float(self.reporting), float(len(self.recipients))]
                        + [float(i) for i in self.recipients])
        return _frame('task', self.t, 0, ROBOT, self.eta, head, self.xhat)

    @staticmethod
    def decode(msg: Wire, *, n: int, sensors: Collection[int]) -> TaskMessage:
        """Decode; ``sensors`` = every known sensor id (recipients and reporting must be)."""
        t, _, _, eta, pl = _unframe('task', msg, min_length=2 + n, senders=(ROBOT,))
        reporting = _as_int('task', 'reporting', pl[0])
        count = _as_int('task', 'recipient count', pl[1])
        if count < 1 or pl.shape[0] != 2 + count + n:
            raise DecodeError('task', f'payload length {pl.shape[0]} does not match '
                                      f'{count} recipients and n = {n}')
        rec = tuple(_as_int('task', 'recipient', v) for v in pl[2:2 + count])
        unknown = sorted({reporting, *rec} - set(sensors))
        if unknown:
            raise DecodeError('task', f'unknown sensor id(s) {unknown}')
        if eta < 2:
            raise DecodeError('task', f'eta {eta}: a task message starts a task >= 2')
        return TaskMessage(t=t, eta=eta, reporting=reporting, recipients=rec,
                           xhat=pl[2 + count:])


@dataclass(frozen=True, slots=True)
class Control:
    """``u(t)`` with the task ``eta_next`` in force for the rest of step ``t``."""

    t: int
    eta_next: int
    u: Array
    mission_complete: bool

    def encode(self) -> bytes:
        """Serialized (CDR ``Float64MultiArray``; sender :data:`ROBOT`)."""
        return _frame('control', self.t, 0, ROBOT, self.eta_next,
                      np.array([1.0 if self.mission_complete else 0.0]), self.u)

    @staticmethod
    def decode(msg: Wire, *, p: int) -> Control:
        """Decode; ``p`` = input dimension."""
        t, _, _, eta, pl = _unframe('control', msg, length=1 + p, senders=(ROBOT,))
        return Control(t=t, eta_next=eta, u=pl[1:],
                       mission_complete=_as_flag('control', 'mission_complete', pl[0]))


@dataclass(frozen=True, slots=True)
class Diagnostics:
    """What the robot decided at ``t`` (trigger terms, bounds, dwell, reference)."""

    t: int
    eta: int
    eta_next: int
    m: int
    f: float
    h_e: float
    h_c: float
    g_e: float
    g_c: float
    hbar_e: float
    hbar_c: float
    dwell: int
    hit: bool
    mission_complete: bool
    r: Array

    def encode(self) -> bytes:
        """Serialized (CDR ``Float64MultiArray``; sender :data:`ROBOT`)."""
        vals = np.array([self.eta_next, self.m, self.f, self.h_e, self.h_c, self.g_e, self.g_c,
                         self.hbar_e, self.hbar_c, self.dwell, 1.0 if self.hit else 0.0,
                         1.0 if self.mission_complete else 0.0], dtype=np.float64)
        return _frame('diagnostics', self.t, 0, ROBOT, self.eta, vals, self.r)

    @staticmethod
    def decode(msg: Wire, *, n: int) -> Diagnostics:
        """Decode; ``n`` = state dimension."""
        k = 'diagnostics'
        t, _, _, eta, pl = _unframe(k, msg, length=_DIAG_LEN + n, senders=(ROBOT,),
                                    finite=False)
        for name, v in zip(DIAG_FIELDS, pl[:_DIAG_LEN], strict=True):
            if math.isnan(v) or (math.isinf(v) and name not in _DIAG_MAY_BE_INF):
                raise DecodeError(k, f'{name} = {float(v)!r} is not allowed')
        r = pl[_DIAG_LEN:]
        if not np.all(np.isfinite(r)):
            raise DecodeError(k, 'reference r contains a non-finite value')
        return Diagnostics(t=t, eta=eta, eta_next=_as_int(k, 'eta_next', pl[0]),
                           m=_as_int(k, 'm', pl[1]), f=float(pl[2]), h_e=float(pl[3]),
                           h_c=float(pl[4]), g_e=float(pl[5]), g_c=float(pl[6]),
                           hbar_e=float(pl[7]), hbar_c=float(pl[8]),
                           dwell=_as_int(k, 'dwell', pl[9]), hit=_as_flag(k, 'hit', pl[10]),
                           mission_complete=_as_flag(k, 'mission_complete', pl[11]), r=r)


@dataclass(frozen=True, slots=True)
class GroundTruth:
    """The true state ``x(t)`` (simulation only)."""

    t: int
    x: Array

    def encode(self) -> bytes:
        """Serialized (CDR ``Float64MultiArray``; sender :data:`PLANT`)."""
        return _frame('ground_truth', self.t, 0, PLANT, 0, self.x)

    @staticmethod
    def decode(msg: Wire, *, n: int) -> GroundTruth:
        """Decode; ``n`` = state dimension."""
        t, _, _, _, pl = _unframe('ground_truth', msg, length=n, senders=(PLANT,))
        return GroundTruth(t=t, x=pl)


@dataclass(frozen=True, slots=True)
class MissionEnd:
    """The run ended after step ``t`` (``steps`` rows were recorded)."""

    t: int
    mission_complete: bool
    steps: int

    def encode(self) -> bytes:
        """Serialized (CDR ``Float64MultiArray``; sender :data:`PLANT`)."""
        return _frame('mission_end', self.t, 0, PLANT, 0,
                      np.array([1.0 if self.mission_complete else 0.0, float(self.steps)]))

    @staticmethod
    def decode(msg: Wire) -> MissionEnd:
        """Decode."""
        k = 'mission_end'
        t, _, _, _, pl = _unframe(k, msg, length=2, senders=(PLANT,))
        return MissionEnd(t=t, mission_complete=_as_flag(k, 'mission_complete', pl[0]),
                          steps=_as_int(k, 'steps', pl[1]))


@dataclass(frozen=True, slots=True)
class Ready:
    """Node ``sender`` has matched every endpoint it needs (start-up barrier)."""

    sender: int

    def encode(self) -> bytes:
        """Serialized (CDR ``Float64MultiArray``)."""
        return _frame('ready', 1, 0, self.sender, 0)

    @staticmethod
    def decode(msg: Wire, *, senders: Collection[int]) -> Ready:
        """Decode; ``senders`` = every node expected at the barrier."""
        _, _, sender, _, _ = _unframe('ready', msg, length=0, senders=senders)
        return Ready(sender=sender)


@dataclass(frozen=True, slots=True)
class Start:
    """The robot releases step 1: all ``nodes`` reported ready."""

    nodes: int

    def encode(self) -> bytes:
        """Serialized (CDR ``Float64MultiArray``; sender :data:`ROBOT`)."""
        return _frame('start', 1, 0, ROBOT, 0, np.array([float(self.nodes)]))

    @staticmethod
    def decode(msg: Wire) -> Start:
        """Decode."""
        _, _, _, _, pl = _unframe('start', msg, length=1, senders=(ROBOT,))
        return Start(nodes=_as_int('start', 'nodes', pl[0]))


def encode_clock(t: int, dt: float) -> Clock:
    """``rosgraph_msgs/Clock`` at simulated time ``t * dt`` seconds."""
    ns = round(t * dt * 1e9)
    return Clock(clock=Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000))


def decode_clock(msg: Clock, dt: float) -> int:
    """The step ``t`` of a clock message published by :func:`encode_clock`."""
    ns = msg.clock.sec * 1_000_000_000 + msg.clock.nanosec
    t = round(ns / (dt * 1e9))
    if t < 0 or abs(t * dt * 1e9 - ns) > 1.0:
        raise DecodeError('clock', f'{ns} ns is not a multiple of the step {dt} s')
    return int(t)
