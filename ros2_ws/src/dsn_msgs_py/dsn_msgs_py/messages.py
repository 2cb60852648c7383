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
``consensus``     ``[gen, x_bar_{i,l}(t)]`` (1 + n)
``estimate``      ``[gen, x_hat_i(t)]`` (1 + n): also the report to the robot (its own topic)
``task``          ``[reporting, N_r, recipient_1..recipient_{N_r}, N_m, member_1..member_{N_m},
                  x_hat_1..x_hat_n]``; ``epoch`` = the new task ``eta``; ``N_m = 0``: the
                  task's own network, else its survivors (some members are dead)
``reconfig``      ``[gen, phase, seq, redo, reporting, N_m, member_1.., N_d, dead_1..,
                  N_p, sensor_1, step_1, ..]``: a crash recovery while the robot waits for
                  ``x_hat(t)`` (phase ``halt``/``go``/``stop``); ``epoch`` = the task
``progress``      ``[seq]``: a halted sensor's answer (report topic); ``t`` = the first step
                  it has not completed
``control``       ``[mission_complete, u_1..u_p]``; ``epoch`` = ``eta_next``
``diagnostics``   ``[eta_next, m, f, h_e, h_c, g_e, g_c, hbar_e, hbar_c, dwell, hit,
                  mission_complete, r_1..r_n, gen, N_m, member_1..member_{N_m}]``;
                  ``epoch`` = ``eta`` (the task evaluated); members of the network in force
                  (``N_m = 0``: the task's own)
``ground_truth``  ``x(t)`` (n)
``mission_end``   ``[mission_complete, steps]``; ``t`` = the last step run
``ready``         ``[]``: the sender's endpoints have all matched (start-up barrier); ``t`` = 1
``start``         ``[nodes]``: the robot heard ``ready`` from every node; step 1 may begin
================  ==========================================================================

``gen`` is the *configuration generation*: the number of crash reconfigurations (the robot's
``reconfig`` messages that changed the network in force) the sender had applied; 0 in a run
without faults. Survivors redo a step after a reconfiguration, so a value of the step they
redo is told apart from its predecessor by ``gen`` alone.

Decoding validates the label, the length, finiteness, integrality and range (at most
:data:`MAX_HEADER` in magnitude) of the integer fields and the sender against the set of known
senders, and raises :class:`~dsn_msgs_py.errors.DecodeError` naming the reason and its class
(``code``). Whether a step, round or epoch is the one expected is the nodes' business (they
own the protocol).

Authentication (:class:`Auth`): with a per-run key, every frame carries a second
``layout.dim`` (size 0) labelled ``hmac-sha256:<64 hex>``, the HMAC-SHA256 of
``topic NUL label NUL data``; :meth:`Auth.seal` / :meth:`Auth.open` (and the per-topic
:meth:`Auth.sealer` / :meth:`Auth.opener` that the nodes use) add and check it. The DDS of the
PyPI wheels is built without DDS Security, hence this layer (docs/RELIABILITY.md).
"""

from __future__ import annotations

import array
from collections.abc import Callable, Collection
from dataclasses import dataclass
import functools
import hashlib
import hmac
import math
import os
from pathlib import Path
import stat
import struct
from typing import Any

from builtin_interfaces.msg import Time
import numpy as np
from numpy.typing import NDArray
from rclpy.serialization import deserialize_message
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from dsn_msgs_py.errors import AuthError, DecodeError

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
_PLANT_ONLY = frozenset((PLANT,))
_ROBOT_ONLY = frozenset((ROBOT,))
#: Largest magnitude of a header field (1e308 is an integer-valued double, but no step).
MAX_HEADER = 2**31 - 1

LABEL_PREFIX = 'dsn_nav/'
KINDS = ('measurement', 'consensus', 'estimate', 'task', 'control', 'diagnostics',
         'ground_truth', 'mission_end', 'ready', 'start', 'reconfig', 'progress')

DIAG_FIELDS = ('eta_next', 'm', 'f', 'h_e', 'h_c', 'g_e', 'g_c', 'hbar_e', 'hbar_c', 'dwell',
               'hit', 'mission_complete')
_DIAG_LEN = len(DIAG_FIELDS)
# Bounds may legitimately be +inf (an unbounded tracker) but never NaN.
_DIAG_MAY_BE_INF = frozenset(('f', 'h_e', 'h_c', 'hbar_e', 'hbar_c'))
_DIAG_VALUES = struct.Struct(f'<{_DIAG_LEN}d')


# ------------------------------------------------------------------------------------------
# Low-level framing


#: The CDR encapsulation header every serialized message starts with (little endian).
_CDR_LE = b'\x00\x01\x00\x00'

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
    buf = bytearray(_CDR_LE)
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
    buf = bytearray(_CDR_LE)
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


_HEAD = struct.Struct(f'<{HEADER_LEN}d')


def _frame(kind: str, t: int, rnd: int, sender: int, epoch: int,
           *parts: Array | bytes) -> bytes:
    """Serialize header + parts as a ``kind`` message: fixed CDR prefix + the doubles.

    A part is an array (any float64-convertible) or already packed doubles (bytes).
    """
    body = [_HEAD.pack(t, rnd, sender, epoch)]
    for p in parts:
        body.append(p if type(p) is bytes
                    else np.ascontiguousarray(p, dtype=np.float64).tobytes())
    data = b''.join(body)
    return _prefix(kind, len(data) // 8) + data


def as_message(wire: Wire) -> Float64MultiArray:
    """The ``Float64MultiArray`` of serialized bytes (for tools and tests)."""
    if isinstance(wire, Float64MultiArray):
        return wire
    return deserialize_message(bytes(wire), Float64MultiArray)


# ------------------------------------------------------------------------------------------
# Authentication (HMAC-SHA256 in the contract layer; the DDS in the wheels has no Security)

#: Label prefix of the second ``layout.dim`` that carries the tag of an authenticated frame.
TAG_PREFIX = 'hmac-sha256:'
_TAG_HEX = 64
#: Environment variable naming the per-run key file (the node parameter ``auth_key_file`` wins).
AUTH_KEY_ENV = 'DSN_AUTH_KEY_FILE'
#: Shortest key accepted (bytes).
MIN_KEY_BYTES = 16
_DIMS1 = struct.pack('<I', 1)
#: Leading bytes that identify a frame's kind and size for the per-topic caches (encapsulation,
#: dimension count, the label and, for every kind, part of the sizes after it).
_KEY_BYTES = 40
_DIMS2 = struct.pack('<I', 2)


def _label_of(wire: bytes) -> tuple[str, int] | None:
    """``(kind, label_end)`` of the first ``layout.dim`` label of a frame, None if unknown."""
    if len(wire) < 12:
        return None
    (n,) = struct.unpack_from('<I', wire, 8)
    end = 12 + n
    if n < len(LABEL_PREFIX) + 1 or end > len(wire) or wire[end - 1] != 0:
        return None
    label = wire[12:end - 1]
    if not label.startswith(LABEL_PREFIX.encode()):
        return None
    kind = label[len(LABEL_PREFIX):].decode('utf-8', 'replace')
    return (kind, end) if kind in KINDS else None


@functools.lru_cache(maxsize=64)
def _sealed_layout(kind: str) -> tuple[tuple[tuple[int, int], ...], int, int, int]:
    """Byte layout of an authenticated ``kind`` frame: ``(compared, tag_start, tag_end,
    start)``; ``compared`` are the ``[a, b)`` spans that are fixed per kind and size (all but
    the padding and the tag), ``start`` the offset of the doubles."""
    buf = bytearray(_CDR_LE) + _DIMS2
    label = (LABEL_PREFIX + kind).encode('utf-8') + b'\0'
    buf += struct.pack('<I', len(label)) + label
    p1 = len(buf)
    _align(buf, 4)
    p1e = len(buf)
    buf += bytes(8)                                  # dim 0: size, stride
    tag = (TAG_PREFIX + '0' * _TAG_HEX).encode() + b'\0'
    buf += struct.pack('<I', len(tag))
    ts = len(buf) + len(TAG_PREFIX)
    te = ts + _TAG_HEX
    buf += tag
    q1 = len(buf)
    _align(buf, 4)
    q1e = len(buf)
    buf += bytes(16)                                 # dim 1 size, stride; data_offset; length
    p2 = len(buf)
    _align(buf, 8)
    return ((0, p1), (p1e, ts), (te, q1), (q1e, p2)), ts, te, len(buf)


@functools.lru_cache(maxsize=512)
def _sealed_prefix(kind: str, size: int) -> bytes:
    """The bytes before the doubles of an authenticated frame (tag all zeros), checked once
    against rclpy's deserializer like :func:`_prefix`."""
    _, ts, te, start = _sealed_layout(kind)
    buf = bytearray(_CDR_LE) + _DIMS2
    label = (LABEL_PREFIX + kind).encode('utf-8') + b'\0'
    buf += struct.pack('<I', len(label)) + label
    _align(buf, 4)
    buf += struct.pack('<II', size, size)
    tag = (TAG_PREFIX + '0' * _TAG_HEX).encode() + b'\0'
    buf += struct.pack('<I', len(tag)) + tag
    _align(buf, 4)
    buf += struct.pack('<IIII', 0, 0, 0, size)
    _align(buf, 8)
    head = bytes(buf)
    back = deserialize_message(head + bytes(8 * size), Float64MultiArray)
    dims = back.layout.dim
    if (len(head) != start or len(dims) != 2 or dims[0].label != LABEL_PREFIX + kind
            or dims[0].size != size or dims[1].label != TAG_PREFIX + '0' * _TAG_HEX
            or dims[1].size != 0 or len(back.data) != size or head[ts:te] != b'0' * _TAG_HEX):
        raise AssertionError('unexpected CDR layout of an authenticated Float64MultiArray')
    return head


def _identity(wire: bytes) -> bytes:
    return wire


class Auth:
    """HMAC-SHA256 authentication of frames with a per-run key (``key=None``: off).

    An authenticated frame is still an ordinary ``std_msgs/Float64MultiArray``: a second
    ``layout.dim`` (size 0) whose label is ``hmac-sha256:<64 hex digits>``, the tag over
    ``topic NUL label NUL data`` (``data`` = the doubles as sent, header included; ``topic`` =
    the fully qualified topic name, so a frame cannot be replayed onto another topic). Nodes
    :meth:`seal` what they publish and :meth:`open` what they receive (dsn_msgs_py.runtime
    does both for every ``Float64MultiArray`` endpoint); ``open`` returns the plain frame that
    the ``decode()`` functions take.
    """

    __slots__ = ('_base', 'key')

    def __init__(self, key: bytes | None = None) -> None:
        if key is not None and len(key) < MIN_KEY_BYTES:
            msg = f'authentication key of {len(key)} bytes; at least {MIN_KEY_BYTES} needed'
            raise AuthError(msg)
        self.key = key
        # Keyed once; every tag starts from a copy (saves the key schedule per message).
        self._base = hmac.new(key, digestmod=hashlib.sha256) if key is not None else None

    @property
    def enabled(self) -> bool:
        """Whether frames are sealed and checked."""
        return self.key is not None

    @classmethod
    def from_file(cls, path: str | Path) -> Auth:
        """The key in file ``path`` (raw bytes; must not be readable by group or others)."""
        p = Path(path)
        try:
            mode = p.stat().st_mode
            key = p.read_bytes()
        except OSError as exc:
            msg = f'authentication key file {str(p)!r}: {exc.strerror}'
            raise AuthError(msg) from None
        if mode & (stat.S_IRWXG | stat.S_IRWXO):
            msg = (f'authentication key file {str(p)!r} has mode {stat.S_IMODE(mode):04o}; '
                   'it must be 0600 (no access for group and others)')
            raise AuthError(msg)
        return cls(key.strip())

    @classmethod
    def from_setting(cls, path: str = '') -> Auth:
        """``path`` if not empty, else ``$DSN_AUTH_KEY_FILE`` if set, else off."""
        path = path or os.environ.get(AUTH_KEY_ENV, '')
        return cls.from_file(path) if path else cls(None)

    def _tag(self, topic: str, label: bytes, data: bytes | memoryview) -> bytes:
        assert self._base is not None
        mac = self._base.copy()
        mac.update(topic.encode('utf-8') + b'\0' + label + b'\0')
        mac.update(data)
        return mac.hexdigest().encode('ascii')

    def seal(self, topic: str, wire: bytes) -> bytes:
        """The authenticated frame of plain frame ``wire`` published on ``topic``."""
        if self.key is None:
            return wire
        lab = _label_of(wire)
        if lab is None or wire[4:8] != _DIMS1:
            msg = 'seal() takes a plain dsn_nav frame (the bytes encode() returns)'
            raise ValueError(msg)
        kind, end = lab
        start = _layout(kind)[3]
        data = wire[start:]
        size = len(data) // 8
        pre = _sealed_prefix(kind, size)
        _, ts, te, _ = _sealed_layout(kind)
        tag = self._tag(topic, wire[12:end - 1], data)
        return b''.join((pre[:ts], tag, pre[te:], data))

    def open(self, topic: str, wire: bytes) -> bytes:
        """Verify authenticated frame ``wire`` received on ``topic``; return the plain frame.

        Raises :class:`DecodeError` (``code`` ``unauthenticated``, ``bad_signature`` or
        ``malformed``) when it is not a frame sealed with this key for this topic.
        """
        if self.key is None:
            return wire
        lab = _label_of(wire) if wire[4:8] == _DIMS2 else None
        if lab is not None:
            kind, _ = lab
            spans, ts, te, start = _sealed_layout(kind)
            body = len(wire) - start
            if body >= 0 and body % 8 == 0:
                pre = _sealed_prefix(kind, body // 8)
                if all(wire[a:b] == pre[a:b] for a, b in spans):
                    want = self._tag(topic, (LABEL_PREFIX + kind).encode(),
                                     memoryview(wire)[start:])
                    if not hmac.compare_digest(wire[ts:te], want):
                        raise DecodeError(kind, f'authentication tag does not verify on {topic}',
                                          code='bad_signature')
                    return _prefix(kind, body // 8) + wire[start:]
        return self._open_slow(topic, wire)

    def sealer(self, topic: str) -> Callable[[bytes], bytes]:
        """:meth:`seal` for one topic, with the per-kind constants cached (the publisher
        side of every node; about half the cost of calling :meth:`seal`)."""
        if self._base is None:
            return _identity
        base = self._base
        head = topic.encode('utf-8') + b'\0'
        cache: dict[bytes, tuple[bytes, bytes, bytes, int]] = {}

        def seal(wire: bytes) -> bytes:
            c = cache.get(wire[:_KEY_BYTES])
            if c is None:
                sealed = self.seal(topic, wire)  # validates the frame, fills the caches
                lab = _label_of(wire)
                assert lab is not None
                kind, end = lab
                _, ts, te, _ = _sealed_layout(kind)
                start = _layout(kind)[3]
                pre = _sealed_prefix(kind, (len(wire) - start) // 8)
                cache[wire[:_KEY_BYTES]] = (head + wire[12:end - 1] + b'\0', pre[:ts], pre[te:],
                                            start)
                return sealed
            msg_head, pre_a, pre_b, start = c
            data = memoryview(wire)[start:]
            mac = base.copy()
            mac.update(msg_head)
            mac.update(data)
            return b''.join((pre_a, mac.hexdigest().encode('ascii'), pre_b, data))
        return seal

    def opener(self, topic: str) -> Callable[[bytes], bytes]:
        """:meth:`open` for one topic, with the per-kind constants cached (the subscription
        side of every node)."""
        if self._base is None:
            return _identity
        base = self._base
        head = topic.encode('utf-8') + b'\0'
        cache: dict[bytes, tuple[bytes, bytes, bytes, int, int, int, bytes]] = {}

        def open_(wire: bytes) -> bytes:
            c = cache.get(wire[:_KEY_BYTES])
            if c is None or len(wire) != c[5]:
                plain = self.open(topic, wire)  # validates, raises with the reason
                lab = _label_of(wire)
                assert lab is not None
                kind = lab[0]
                _, ts, te, start = _sealed_layout(kind)
                pre = _sealed_prefix(kind, (len(wire) - start) // 8)
                cache[wire[:_KEY_BYTES]] = (pre[:ts], pre[te:], head + (LABEL_PREFIX + kind)
                                            .encode() + b'\0', ts, te, len(wire),
                                            plain[:_layout(kind)[3]])
                return plain
            pre_a, pre_b, msg_head, ts, te, _, plain_pre = c
            start = te + len(pre_b)
            # Our own frames have zero padding: two comparisons (padding included); anything
            # else takes the general path (which skips the padding, names the reason).
            if wire[:ts] != pre_a or wire[te:start] != pre_b:
                return self.open(topic, wire)
            mac = base.copy()
            mac.update(msg_head)
            mac.update(memoryview(wire)[start:])
            if not hmac.compare_digest(wire[ts:te], mac.hexdigest().encode('ascii')):
                return self.open(topic, wire)  # raises bad_signature
            return plain_pre + wire[start:]
        return open_

    def _open_slow(self, topic: str, wire: bytes) -> bytes:
        """Anything but a well-formed sealed frame: deserialize to name the reason."""
        kind = lab[0] if (lab := _label_of(wire)) is not None else '?'
        try:
            msg = deserialize_message(bytes(wire), Float64MultiArray)
        except Exception:  # noqa: BLE001 - any failure of the CDR decoder
            raise DecodeError(kind, f'not a serialized std_msgs/Float64MultiArray '
                                    f'({len(wire)} bytes)', code='malformed') from None
        dims = msg.layout.dim
        if not dims or not dims[-1].label.startswith(TAG_PREFIX):
            raise DecodeError(kind, 'no authentication tag', code='unauthenticated')
        if len(dims) != 2 or not dims[0].label.startswith(LABEL_PREFIX):
            raise DecodeError(kind, f'layout labels {[d.label for d in dims]}',
                              code='malformed')
        kind = dims[0].label[len(LABEL_PREFIX):]
        data = array.array('d', msg.data).tobytes()
        want = self._tag(topic, dims[0].label.encode(), data)
        if not hmac.compare_digest(dims[1].label[len(TAG_PREFIX):].encode(), want):
            raise DecodeError(kind, f'authentication tag does not verify on {topic}',
                              code='bad_signature')
        if kind not in KINDS:
            raise DecodeError(kind, 'unknown message kind', code='malformed')
        # Signed by a key holder, serialized differently (e.g. padding): re-frame it plainly.
        return _prefix(kind, len(msg.data)) + data


#: (kind, frame length in bytes) -> (prefix before the label padding, its end, the prefix
#: between the two paddings, start of the doubles, a Struct of all the doubles).
_FAST: dict[tuple[str, int], tuple[bytes, int, bytes, int, int, struct.Struct]] = {}


def _fast_layout(kind: str, size: int) -> tuple[bytes, int, bytes, int, int, struct.Struct] | None:
    p1, p1e, p2, start = _layout(kind)
    body = size - start
    if body < 8 * HEADER_LEN or body % 8:
        return None
    pre = _prefix(kind, body // 8)
    return pre[:p1], p1e, pre[p1e:p2], p2, start, struct.Struct(f'<{body // 8}d')


def _unframe_bytes(kind: str, wire: bytes) -> tuple[tuple[float, ...], Array,
                                                      tuple[float, ...]] | None:
    """Fast path: ``(header, payload, payload values)`` of a well-formed ``kind`` frame, None
    if it is not one.

    Every byte before the doubles but the padding must equal the expected prefix. The payload
    is a read-only view of the (immutable) bytes: no copy; the values are the same doubles as
    Python floats (for the finiteness check, cheaper than numpy on a few values).
    """
    key = (kind, len(wire))
    lay = _FAST.get(key)
    if lay is None:
        lay = _fast_layout(kind, len(wire))
        if lay is None:
            return None
        if len(_FAST) < 4096:  # lengths are few in a run; never grow without bound
            _FAST[key] = lay
    pre1, p1e, pre2, p2, start, all_doubles = lay
    if not wire.startswith(pre1) or wire[p1e:p2] != pre2:
        return None
    vals = all_doubles.unpack_from(wire, start)
    return (vals[:HEADER_LEN],
            np.frombuffer(wire, dtype=np.float64, offset=start + 8 * HEADER_LEN),
            vals[HEADER_LEN:])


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
    vals = None
    if isinstance(msg, (bytes, bytearray, memoryview)):
        wire = msg if isinstance(msg, bytes) else bytes(msg)
        fast = _unframe_bytes(kind, wire)
        if fast is None:
            try:
                msg = deserialize_message(wire, Float64MultiArray)
            except Exception:  # noqa: BLE001 - any failure of the CDR decoder
                raise DecodeError(kind, f'not a serialized std_msgs/Float64MultiArray '
                                        f'({len(wire)} bytes)', code='malformed') from None
    if fast is None:
        assert isinstance(msg, Float64MultiArray)
        dims = msg.layout.dim
        if len(dims) != 1 or dims[0].label != LABEL_PREFIX + kind:
            got = [d.label for d in dims]
            raise DecodeError(kind, f'layout label must be [{LABEL_PREFIX + kind!r}], '
                                    f'got {got}', code='malformed')
        raw = msg.data
        if dims[0].size != len(raw):
            raise DecodeError(kind, f'layout size {dims[0].size} != data length {len(raw)}',
                              code='malformed')
        if len(raw) < HEADER_LEN:
            raise DecodeError(kind, f'data length {len(raw)} is shorter than the header '
                                    f'{HEADER}', code='length')
        head = tuple(float(v) for v in raw[:HEADER_LEN])
        # A copy: the decoded object must not alias the message's buffer.
        payload = np.array(raw[HEADER_LEN:], dtype=np.float64)
    else:
        head, payload, vals = fast
    plen = payload.shape[0]
    if length is not None and plen != length:
        raise DecodeError(kind, f'payload length {plen}, expected {length}', code='length')
    if min_length is not None and plen < min_length:
        raise DecodeError(kind, f'payload length {plen}, expected at least {min_length}',
                          code='length')
    h0, h1, h2, h3 = head
    try:
        t, rnd, sender, epoch = int(h0), int(h1), int(h2), int(h3)
    except (OverflowError, ValueError):
        raise DecodeError(kind, f'header {list(head)} must be finite integers',
                          code='header') from None
    if t != h0 or rnd != h1 or sender != h2 or epoch != h3:
        raise DecodeError(kind, f'header {list(head)} must be integers', code='header')
    if max(abs(t), abs(rnd), abs(sender), abs(epoch)) > MAX_HEADER:
        raise DecodeError(kind, f'header {list(head)} has a field beyond +-{MAX_HEADER}',
                          code='header')
    if t < 1:
        raise DecodeError(kind, f'step t = {t} must be >= 1', code='header')
    if rnd < 0 or epoch < 0:
        raise DecodeError(kind, f'round l = {rnd} and epoch = {epoch} must be >= 0',
                          code='header')
    if senders is not None and sender not in senders:
        raise DecodeError(kind, f'unknown sender {sender}', code='sender')
    if finite and not (all(map(math.isfinite, vals)) if vals is not None
                       else np.isfinite(payload).all()):
        raise DecodeError(kind, 'payload contains a non-finite value', code='non_finite')
    return t, rnd, sender, epoch, payload


def _as_int(kind: str, name: str, value: float) -> int:
    if not math.isfinite(value) or value != round(value):
        raise DecodeError(kind, f'{name} = {float(value)!r} must be an integer')
    return int(value)


def _as_gen(kind: str, value: float) -> int:
    gen = _as_int(kind, 'gen', value)
    if not 0 <= gen <= MAX_HEADER:
        raise DecodeError(kind, f'gen = {gen} must be in 0..{MAX_HEADER}')
    return gen


@functools.lru_cache(maxsize=256)
def _packed(value: int) -> bytes:
    """An integer field (``gen``, a sensor id) as one packed double, a part of :func:`_frame`."""
    return struct.pack('<d', value)


@functools.lru_cache(maxsize=1024)
def _fast_reader(kind: str, length: int, senders: frozenset[int], skip: int = 1,
                 view: bool = True,
                 ) -> Callable[[Wire], tuple[int, int, int, int, tuple[float, ...], Any] | None]:
    """The hot path of :func:`_unframe` for ``kind`` frames with a ``length``-double payload
    from ``senders``: a function giving ``(t, l, sender, epoch, the payload as Python floats,
    a view of the payload after its first skip doubles)`` of a well-formed frame that passes
    every check :func:`_unframe` makes, else None (the caller then takes :func:`_unframe`,
    which names what is wrong). ``view=False``: None instead of the view (a caller that uses
    the floats). Made once per topic kind."""
    start = _layout(kind)[3]
    size = start + 8 * (HEADER_LEN + length)
    lay = _fast_layout(kind, size)
    assert lay is not None
    pre1, p1e, pre2, p2, _, doubles = lay
    offset = start + 8 * (HEADER_LEN + skip)
    count = length - skip
    isfinite = math.isfinite
    f64 = np.float64

    def read(msg: Wire) -> tuple[int, int, int, int, tuple[float, ...], Array] | None:
        if (type(msg) is not bytes or len(msg) != size or not msg.startswith(pre1)
                or msg[p1e:p2] != pre2):
            return None
        v = doubles.unpack_from(msg, start)
        if not all(map(isfinite, v)):
            return None
        t, rnd, epoch = int(v[0]), int(v[1]), int(v[3])
        if (t != v[0] or rnd != v[1] or epoch != v[3] or t < 1 or rnd < 0 or epoch < 0
                or max(t, rnd, epoch) > MAX_HEADER or v[2] not in senders):
            return None   # (a sender in ``senders`` is an integer id)
        return (t, rnd, int(v[2]), epoch, v[HEADER_LEN:],
                np.frombuffer(msg, f64, count, offset) if view else None)
    return read


@functools.lru_cache(maxsize=64)
def _gen_framer(kind: str, n: int) -> Callable[[int, int, int, int, Any, int], bytes]:
    """``frame(t, l, sender, epoch, x, gen)``: :func:`_frame` of a ``kind`` frame whose payload
    is ``[gen, x]`` with ``x`` of ``n`` doubles (``consensus``, ``estimate``); the same bytes.
    ``x`` is a 1-D float64 array or a sequence of Python floats."""
    prefix = _prefix(kind, HEADER_LEN + 1 + n)
    pack = struct.Struct(f'<{HEADER_LEN + 1 + n}d').pack
    ndarray, f64 = np.ndarray, np.dtype(np.float64)

    def frame(t: int, rnd: int, sender: int, epoch: int, x: Any, gen: int) -> bytes:
        if type(x) is ndarray:
            if x.dtype != f64 or x.ndim != 1:
                raise ValueError(f'a {kind} value must be a 1-D float64 array, got {x.dtype} '
                                 f'of shape {x.shape}')
            x = x.tolist()
        if len(x) != n:
            raise ValueError(f'a {kind} of {len(x)} doubles, expected {n}')
        return prefix + pack(t, rnd, sender, epoch, gen, *x)
    return frame


def _senders(senders: Collection[int]) -> frozenset[int]:
    return senders if type(senders) is frozenset else frozenset(senders)


def _fast_gen(value: float) -> int | None:
    """``gen`` from a finite payload float, None unless it is valid (see :func:`_as_gen`)."""
    g = int(value)
    return g if g == value and 0 <= g <= MAX_HEADER else None


def _ids_part(ids: Collection[int]) -> list[float]:
    """``[N, id_1..id_N]`` (a counted id list inside a payload)."""
    return [float(len(ids)), *(float(i) for i in ids)]


def _ids(kind: str, name: str, pl: Array, k: int) -> tuple[tuple[int, ...], int]:
    """The counted id list at ``pl[k]`` and the index after it."""
    if k >= pl.shape[0]:
        raise DecodeError(kind, f'payload ends before the {name} count', code='length')
    count = _as_int(kind, f'{name} count', pl[k])
    if count < 0 or k + 1 + count > pl.shape[0]:
        raise DecodeError(kind, f'{name} count {count} does not fit the payload',
                          code='length')
    ids = tuple(_as_int(kind, name, v) for v in pl[k + 1:k + 1 + count])
    if len(set(ids)) != len(ids) or list(ids) != sorted(ids):
        raise DecodeError(kind, f'{name}s {list(ids)} must be ascending and distinct')
    return ids, k + 1 + count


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
                      _packed(self.sensor), self.y)

    @staticmethod
    def decode(msg: Wire, *, sensor: int, rows: int) -> Measurement:
        """Decode; ``sensor`` is the expected recipient, ``rows`` = ``M_i``."""
        f = _fast_reader('measurement', 1 + rows, _PLANT_ONLY)(msg)
        if f is not None and f[4][0] == sensor and f[3] >= 1:
            return Measurement(f[0], f[3], sensor, f[5])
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
    gen: int = 0

    def encode(self) -> bytes:
        """Serialized (CDR ``Float64MultiArray``)."""
        return _frame('consensus', self.t, self.rnd, self.sender, self.epoch,
                      _packed(self.gen), self.value)

    @staticmethod
    def framer(n: int) -> Callable[[int, int, int, int, Any, int], bytes]:
        """``frame(t, rnd, sender, epoch, value, gen)``: :meth:`encode` of these fields for an
        ``n``-dimensional value (array or floats) without making the object, made once: the
        sensors' hot path (the same bytes, without the per-call layout lookups)."""
        return _gen_framer('consensus', n)

    @staticmethod
    def decode(msg: Wire, *, n: int, senders: Collection[int]) -> Consensus:
        """Decode; ``n`` = state dimension, ``senders`` = the sensors expected on the topic."""
        return Consensus.decoder(n, _senders(senders))(msg)

    @staticmethod
    @functools.lru_cache(maxsize=256)
    def reader(n: int, senders: frozenset[int],
               ) -> Callable[[Wire], tuple[int, int, int, int, tuple[float, ...], int] | None]:
        """The fields ``(t, rnd, sender, epoch, value, gen)`` of a well-formed frame that
        :meth:`decode` accepts, the value as a tuple of Python floats (what
        :func:`~dsn_core.estimator.consensus_round` computes with), without making the
        object; None for any other frame (then :meth:`decode` names what is wrong). Made once
        per topic: the hot path of every sensor (one call per value received)."""
        read = _fast_reader('consensus', 1 + n, senders, view=False)

        def fields(msg: Wire) -> tuple[int, int, int, int, tuple[float, ...], int] | None:
            f = read(msg)
            if f is not None and (gen := _fast_gen((v := f[4])[0])) is not None:
                return f[0], f[1], f[2], f[3], v[1:], gen
            return None
        return fields

    @staticmethod
    @functools.lru_cache(maxsize=256)
    def decoder(n: int, senders: frozenset[int]) -> Callable[[Wire], Consensus]:
        """:meth:`decode` for one topic (``n``, ``senders`` fixed), made once."""
        read = _fast_reader('consensus', 1 + n, senders)

        def decode(msg: Wire) -> Consensus:
            f = read(msg)
            if f is not None and (gen := _fast_gen(f[4][0])) is not None:
                return Consensus(f[0], f[1], f[2], f[3], f[5], gen)
            t, rnd, sender, epoch, pl = _unframe('consensus', msg, length=1 + n,
                                                 senders=senders)
            return Consensus(t=t, rnd=rnd, sender=sender, epoch=epoch, value=pl[1:],
                             gen=_as_gen('consensus', pl[0]))
        return decode


@dataclass(frozen=True, slots=True)
class Estimate:
    """``x_hat_sender(t)`` at the start of step ``t`` (estimate topic and robot report)."""

    t: int
    sender: int
    epoch: int
    xhat: Array
    gen: int = 0

    def encode(self) -> bytes:
        """Serialized (CDR ``Float64MultiArray``)."""
        return _frame('estimate', self.t, 0, self.sender, self.epoch, _packed(self.gen),
                      self.xhat)

    @staticmethod
    def framer(n: int) -> Callable[[int, int, int, Array, int], bytes]:
        """``frame(t, sender, epoch, xhat, gen)``: :meth:`encode` of these fields for an
        ``n``-dimensional ``xhat`` without making the object (a sensor's per-step path)."""
        frame = _gen_framer('estimate', n)
        return lambda t, sender, epoch, xhat, gen: frame(t, 0, sender, epoch, xhat, gen)

    @staticmethod
    def decode(msg: Wire, *, n: int, senders: Collection[int]) -> Estimate:
        """Decode; ``n`` = state dimension, ``senders`` = the sensors expected on the topic."""
        return Estimate.decoder(n, _senders(senders))(msg)

    @staticmethod
    @functools.lru_cache(maxsize=256)
    def decoder(n: int, senders: frozenset[int]) -> Callable[[Wire], Estimate]:
        """:meth:`decode` for one topic (``n``, ``senders`` fixed), made once (the robot's
        and the recorder's per-step path)."""
        read = _fast_reader('estimate', 1 + n, senders)

        def decode(msg: Wire) -> Estimate:
            f = read(msg)
            if f is not None and (gen := _fast_gen(f[4][0])) is not None:
                return Estimate(f[0], f[2], f[3], f[5], gen)
            t, _, sender, epoch, pl = _unframe('estimate', msg, length=1 + n, senders=senders)
            return Estimate(t=t, sender=sender, epoch=epoch, xhat=pl[1:],
                            gen=_as_gen('estimate', pl[0]))
        return decode


@dataclass(frozen=True, slots=True)
class TaskMessage:
    """The robot's ``M_eta = {eta, x_hat_s(t), s_eta}`` sent at step ``t`` to ``recipients``.

    ``members`` is the new network's member set when some of its sensors are dead (the
    survivors), ``()`` when it is the task's own network."""

    t: int
    eta: int
    reporting: int
    recipients: tuple[int, ...]
    xhat: Array
    members: tuple[int, ...] = ()

    def encode(self) -> bytes:
        """Serialized (CDR ``Float64MultiArray``; sender :data:`ROBOT`)."""
        head = np.array([float(self.reporting), *_ids_part(self.recipients),
                         *_ids_part(self.members)])
        return _frame('task', self.t, 0, ROBOT, self.eta, head, self.xhat)

    @staticmethod
    def decode(msg: Wire, *, n: int, sensors: Collection[int]) -> TaskMessage:
        """Decode; ``sensors`` = every known sensor id (recipients and reporting must be)."""
        t, _, _, eta, pl = _unframe('task', msg, min_length=3 + n, senders=(ROBOT,))
        reporting = _as_int('task', 'reporting', pl[0])
        rec, k = _ids('task', 'recipient', pl, 1)
        members, k = _ids('task', 'member', pl, k)
        if not rec or pl.shape[0] != k + n:
            raise DecodeError('task', f'payload length {pl.shape[0]} does not match '
                                      f'{len(rec)} recipients, {len(members)} members and '
                                      f'n = {n}')
        unknown = sorted({reporting, *rec, *members} - set(sensors))
        if unknown:
            raise DecodeError('task', f'unknown sensor id(s) {unknown}')
        if eta < 2:
            raise DecodeError('task', f'eta {eta}: a task message starts a task >= 2')
        return TaskMessage(t=t, eta=eta, reporting=reporting, recipients=rec,
                           xhat=pl[k:], members=members)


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
                      _packed(1 if self.mission_complete else 0), self.u)

    @staticmethod
    def decode(msg: Wire, *, p: int) -> Control:
        """Decode; ``p`` = input dimension."""
        f = _fast_reader('control', 1 + p, _ROBOT_ONLY)(msg)
        if f is not None and (flag := f[4][0]) in (0.0, 1.0):
            return Control(f[0], f[3], f[5], flag == 1.0)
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
    gen: int = 0
    members: tuple[int, ...] = ()

    def encode(self) -> bytes:
        """Serialized (CDR ``Float64MultiArray``; sender :data:`ROBOT`)."""
        vals = _DIAG_VALUES.pack(self.eta_next, self.m, self.f, self.h_e, self.h_c, self.g_e,
                                 self.g_c, self.hbar_e, self.hbar_c, self.dwell,
                                 1.0 if self.hit else 0.0,
                                 1.0 if self.mission_complete else 0.0)
        tail = [float(self.gen), *_ids_part(self.members)]
        return _frame('diagnostics', self.t, 0, ROBOT, self.eta, vals, self.r,
                      struct.pack(f'<{len(tail)}d', *tail))

    @staticmethod
    def decode(msg: Wire, *, n: int) -> Diagnostics:
        """Decode; ``n`` = state dimension."""
        k = 'diagnostics'
        # The usual frame (every value finite, the task's own network) in one check.
        f = _fast_reader(k, _DIAG_LEN + n + 2, _ROBOT_ONLY, _DIAG_LEN)(msg)
        if f is not None:
            v = f[4]
            eta_next, m, dwell = int(v[0]), int(v[1]), int(v[9])
            if (eta_next == v[0] and m == v[1] and dwell == v[9] and v[10] in (0.0, 1.0)
                    and v[11] in (0.0, 1.0) and v[_DIAG_LEN + n + 1] == 0.0
                    and (gen := _fast_gen(v[_DIAG_LEN + n])) is not None):
                return Diagnostics(f[0], f[3], eta_next, m, v[2], v[3], v[4], v[5], v[6], v[7],
                                   v[8], dwell, v[10] == 1.0, v[11] == 1.0, f[5][:n], gen, ())
        t, _, _, eta, pl = _unframe(k, msg, min_length=_DIAG_LEN + n + 2, senders=(ROBOT,),
                                    finite=False)
        for name, v in zip(DIAG_FIELDS, pl[:_DIAG_LEN], strict=True):
            if math.isnan(v) or (math.isinf(v) and name not in _DIAG_MAY_BE_INF):
                raise DecodeError(k, f'{name} = {float(v)!r} is not allowed', code='non_finite')
        r = pl[_DIAG_LEN:_DIAG_LEN + n]
        if not np.all(np.isfinite(r)):
            raise DecodeError(k, 'reference r contains a non-finite value', code='non_finite')
        gen = _as_gen(k, pl[_DIAG_LEN + n])
        members, end = _ids(k, 'member', pl, _DIAG_LEN + n + 1)
        if end != pl.shape[0]:
            raise DecodeError(k, f'payload length {pl.shape[0]}, expected {end}',
                              code='length')
        return Diagnostics(gen=gen, members=members, t=t, eta=eta,
                           eta_next=_as_int(k, 'eta_next', pl[0]),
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
        f = _fast_reader('ground_truth', n, _PLANT_ONLY, 0)(msg)
        if f is not None:
            return GroundTruth(f[0], f[5])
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


#: Phases of a crash reconfiguration (the robot's ``reconfig`` messages), by wire code.
RECONFIG_PHASES = ('halt', 'go', 'stop')


@dataclass(frozen=True, slots=True)
class ReconfigMessage:
    """The robot's crash-fault announcements while it waits for ``x_hat_s(t)``.

    A recovery (``seq``, counted from 1 over the run) has two messages:

    ``halt``  ``members`` (the live members of the network in force) stop where they are and
              each answers with its :class:`Progress`; a second death before ``go`` starts a
              new recovery (``seq + 1``); ``gen`` = the generation in force.
    ``go``    with every answer in: ``progress`` = ``((sensor, first step not completed),
              ...)`` of every member. When ``gen`` is new (the network in force lost a
              member) the survivors ``members`` go back to the start of step ``redo`` and
              redo it with the network re-designed for them (:mod:`dsn_core.faults`), and
              ``reporting`` reports; an unchanged ``gen`` is news (a dead sensor of a later
              network): a member stuck before ``redo`` (the task's first step) skips to it, the
              others go on.
    ``stop``  the survivors cannot go on: the mission is over (``members`` empty;
              ``progress`` as for ``go`` when the members were asked, else empty).

    ``dead`` = every sensor known to be dead so far (empty for a probe: the robot's round
    timeout, no death known).
    """

    t: int
    eta: int
    gen: int
    phase: str
    seq: int
    reporting: int
    members: tuple[int, ...]
    dead: tuple[int, ...]
    redo: int = 0
    progress: tuple[tuple[int, int], ...] = ()

    @property
    def stop(self) -> bool:
        """Whether the mission is stopped."""
        return self.phase == 'stop'

    def encode(self) -> bytes:
        """Serialized (CDR ``Float64MultiArray``; sender :data:`ROBOT`)."""
        pl = np.array([float(self.gen), float(RECONFIG_PHASES.index(self.phase)),
                       float(self.seq), float(self.redo), float(self.reporting),
                       *_ids_part(self.members), *_ids_part(self.dead),
                       float(len(self.progress)),
                       *(float(v) for pair in self.progress for v in pair)])
        return _frame('reconfig', self.t, 0, ROBOT, self.eta, pl)

    @staticmethod
    def decode(msg: Wire, *, sensors: Collection[int]) -> ReconfigMessage:
        """Decode; ``sensors`` = every known sensor id."""
        k = 'reconfig'
        t, _, _, eta, pl = _unframe(k, msg, min_length=8, senders=(ROBOT,))
        gen = _as_gen(k, pl[0])
        code = _as_int(k, 'phase', pl[1])
        if not 0 <= code < len(RECONFIG_PHASES):
            raise DecodeError(k, f'phase {code} is not one of 0..{len(RECONFIG_PHASES) - 1}')
        phase = RECONFIG_PHASES[code]
        seq = _as_int(k, 'seq', pl[2])
        redo = _as_int(k, 'redo', pl[3])
        reporting = _as_int(k, 'reporting', pl[4])
        members, j = _ids(k, 'member', pl, 5)
        dead, j = _ids(k, 'dead sensor', pl, j)
        if j >= pl.shape[0]:
            raise DecodeError(k, 'payload ends before the progress count', code='length')
        count = _as_int(k, 'progress count', pl[j])
        if count < 0 or j + 1 + 2 * count != pl.shape[0]:
            raise DecodeError(k, f'payload length {pl.shape[0]} does not fit {count} progress '
                                 'pairs', code='length')
        progress = tuple((_as_int(k, 'progress sensor', pl[j + 1 + 2 * q]),
                          _as_int(k, 'progress step', pl[j + 2 + 2 * q])) for q in range(count))
        asked = [i for i, _ in progress]
        unknown = sorted({*members, *dead, *asked} - set(sensors))
        if unknown:
            raise DecodeError(k, f'unknown sensor id(s) {unknown}')
        if eta < 1 or (phase == 'stop' and not dead) or set(members) & set(dead) or seq < 1:
            raise DecodeError(k, f'eta {eta}, seq {seq}, members {list(members)}, dead '
                                 f'{list(dead)}: not an announcement')
        if asked != sorted(set(asked)) or any(not 1 <= s <= t for _, s in progress):
            raise DecodeError(k, f'progress {list(progress)} must be ascending by sensor, '
                                 f'with steps in 1..{t}')
        if phase == 'halt':
            ok = bool(members) and reporting == 0 and redo == 0 and not progress
        elif phase == 'go':
            ok = (bool(members) and reporting in members and 1 <= redo <= t
                  and tuple(asked) == members)
        else:
            ok = not members and reporting == 0 and redo == 0
        if not ok:
            raise DecodeError(k, f'{phase}: reporting {reporting}, redo {redo}, members '
                                 f'{list(members)}, progress {list(progress)} do not agree')
        return ReconfigMessage(t=t, eta=eta, gen=gen, phase=phase, seq=seq,
                               reporting=reporting, members=members, dead=dead, redo=redo,
                               progress=progress)


@dataclass(frozen=True, slots=True)
class Progress:
    """Sensor ``sender``'s answer to the robot's ``halt`` of recovery ``seq`` (on the report
    topic): ``t`` = the first step it has not completed, ``epoch`` = its task."""

    t: int
    sender: int
    epoch: int
    seq: int

    def encode(self) -> bytes:
        """Serialized (CDR ``Float64MultiArray``)."""
        return _frame('progress', self.t, 0, self.sender, self.epoch,
                      np.array([float(self.seq)]))

    @staticmethod
    def decode(msg: Wire, *, senders: Collection[int]) -> Progress:
        """Decode; ``senders`` = the sensors expected on the topic."""
        t, _, sender, epoch, pl = _unframe('progress', msg, length=1, senders=senders)
        seq = _as_int('progress', 'seq', pl[0])
        if seq < 1:
            raise DecodeError('progress', f'seq {seq} must be >= 1')
        return Progress(t=t, sender=sender, epoch=epoch, seq=seq)


def kind_of(msg: Wire) -> str | None:
    """The kind of a frame (its label), None when it is not a dsn_nav frame (for a topic that
    carries two kinds: the report topic has ``estimate`` and ``progress``)."""
    if isinstance(msg, Float64MultiArray):
        dims = msg.layout.dim
        label = dims[0].label if dims else ''
        kind = label[len(LABEL_PREFIX):] if label.startswith(LABEL_PREFIX) else ''
        return kind if kind in KINDS else None
    found = _label_of(bytes(msg))
    return None if found is None else found[0]


def encode_clock(t: int, dt: float) -> Clock:
    """``rosgraph_msgs/Clock`` at simulated time ``t * dt`` seconds."""
    ns = round(t * dt * 1e9)
    return Clock(clock=Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000))


_CLOCK = struct.Struct('<4siI')   # CDR encapsulation, builtin_interfaces/Time sec, nanosec


def clock_frame(t: int, dt: float) -> bytes:
    """:func:`encode_clock` serialized (CDR), what the plant publishes: no message object."""
    ns = round(t * dt * 1e9)
    return _CLOCK.pack(_CDR_LE, ns // 1_000_000_000, ns % 1_000_000_000)


def decode_clock(msg: Clock, dt: float) -> int:
    """The step ``t`` of a clock message published by :func:`encode_clock`."""
    ns = msg.clock.sec * 1_000_000_000 + msg.clock.nanosec
    t = round(ns / (dt * 1e9))
    if t < 0 or abs(t * dt * 1e9 - ns) > 1.0:
        raise DecodeError('clock', f'{ns} ns is not a multiple of the step {dt} s')
    return int(t)
