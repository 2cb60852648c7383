"""Typed messages of the dsn_nav protocol, carried as ``dsn_interfaces`` messages.

Each kind is a frozen dataclass with ``encode()`` (the CDR frame nodes publish with
``publish_raw``) and ``decode()`` (a frame or a message object of the kind's type). The wire
types are the ``dsn_interfaces`` messages (``ros2_ws/src/dsn_interfaces/msg/*.msg``, one per
kind, named fields with units); their framers and fast readers are generated from the types'
own field descriptions by :mod:`dsn_msgs_py.codec`, so there is no hand-written layout here:

=================  ==============================  ======================================
dataclass          wire type (dsn_interfaces/msg)  topic
=================  ==============================  ======================================
Measurement        Measurement                     ``sensor_<i>/measurement``
Consensus          Consensus                       ``sensor_<i>/consensus``
Estimate           Estimate / Report               ``sensor_<i>/estimate`` / ``report``
Progress           Report (``kind`` = progress)    ``report``
TaskSwitch         TaskSwitch                      ``task``
Control            Control                         ``control``
TriggerStatus      TriggerStatus                   ``trigger_status``
GroundTruth        GroundTruth                     ``ground_truth``
MissionEnd         MissionEnd                      ``mission_end``
StepTiming         StepTiming                      ``timing`` (real time only)
Ready, Start       Ready, Start                    ``ready``, ``start``
Reconfiguration    Reconfiguration                 ``reconfiguration``
=================  ==============================  ======================================

Stamped types (``std_msgs/Header``) carry the simulated time ``t * dt`` of their step, so their
``encode`` takes ``dt``. Every type ends with ``uint8[32] auth_tag``: the HMAC-SHA256 of the
frame before it (:class:`Auth`), all zeros without authentication.

Decoding checks what the type cannot (lengths of the state vectors, finiteness, ids ascending,
senders, ranges) in one function per kind that the fast path and the checked path share, and
raises :class:`~dsn_msgs_py.errors.DecodeError` naming the reason and its class (``code``).
Whether a step, round or epoch is the one expected is the nodes' business (the protocol).
"""

from __future__ import annotations

from collections.abc import Callable, Collection
from dataclasses import dataclass
import functools
import hashlib
import hmac
import math
import os
from pathlib import Path
import stat
from typing import Any

from builtin_interfaces.msg import Time
from dsn_interfaces import msg as wire
import numpy as np
from numpy.typing import NDArray
from rosgraph_msgs.msg import Clock

from dsn_msgs_py import codec, topics
from dsn_msgs_py.errors import AuthError, DecodeError

Array = NDArray[np.float64]

#: Sender id of the robot.
ROBOT = -1
#: Sender id of the plant simulator.
PLANT = -2
#: Sender id of the recorder.
RECORDER = -3

#: Length of the authentication tag, the last field of every dsn_interfaces type.
TAG_BYTES = 32
_NO_TAG = bytes(TAG_BYTES)
_F64 = np.float64
_isfinite = math.isfinite

#: Every dsn_interfaces type of the protocol, by topic kind (:data:`.topics.TYPES`).
TYPES: dict[str, type] = {k: c for k, c in topics.TYPES.items()
                          if c.__module__.startswith('dsn_interfaces.')}
#: ... and by the message kind a DecodeError names (``reconfig`` is the kind of the
#: ``reconfiguration`` topic).
_TYPE_OF = {**TYPES, 'reconfig': TYPES[topics.RECONFIG]}
for _cls in TYPES.values():
    _last = codec.describe(_cls).fields[-1]
    if (_last.name, _last.kind, _last.elem, _last.count) != ('auth_tag', 'array', 'uint8',
                                                             TAG_BYTES):
        raise codec.CodecError(f'{_cls.__name__}: the last field must be uint8[32] auth_tag')

#: Phases of a crash reconfiguration, by wire code (``Reconfiguration.PHASE_*``).
RECONFIG_PHASES = ('halt', 'go', 'stop')
assert (wire.Reconfiguration.PHASE_HALT, wire.Reconfiguration.PHASE_GO,
        wire.Reconfiguration.PHASE_STOP) == (0, 1, 2)
_REPORT_ESTIMATE = wire.Report.KIND_ESTIMATE
_REPORT_PROGRESS = wire.Report.KIND_PROGRESS


type_name = codec.type_name


# ------------------------------------------------------------------------------------------
# Stamps and shared checks


def stamp(t: int, dt: float) -> tuple[tuple[int, int], str]:
    """The values of the ``std_msgs/Header`` of step ``t``: stamp ``t * dt`` s, no frame."""
    ns = round(t * dt * 1e9)
    return (ns // 1_000_000_000, ns % 1_000_000_000), ''


def _values(kind: str, msg: Any, shape: tuple[int, ...] | None) -> tuple[Any, ...]:
    """The values of frame (or message object) ``msg`` of ``kind``: the fast reader of
    ``shape`` if it applies, else rclpy's deserializer; a DecodeError if neither can."""
    cls = _TYPE_OF[kind]
    if type(msg) is cls:
        return codec.values_of(msg)
    if not isinstance(msg, (bytes, bytearray, memoryview)):
        raise DecodeError(kind, f'a {type(msg).__name__} is not a {type_name(cls)}',
                          code='malformed')
    raw = bytes(msg)
    got = codec.read(cls, raw, shape)
    if got is None:
        raise DecodeError(kind, f'not a serialized {type_name(cls)} ({len(raw)} bytes)',
                          code='malformed')
    return got


def _vector(kind: str, name: str, v: tuple[float, ...], n: int) -> Array:
    if len(v) != n:
        raise DecodeError(kind, f'{name} has {len(v)} values, expected {n}', code='length')
    if not all(map(_isfinite, v)):
        raise DecodeError(kind, f'{name} contains a non-finite value', code='non_finite')
    return np.array(v, dtype=_F64)


def _step(kind: str, t: int) -> None:
    if t < 1:
        raise DecodeError(kind, f'step t = {t} must be >= 1', code='header')


def _sender(kind: str, sender: int, senders: Collection[int]) -> None:
    if sender not in senders:
        raise DecodeError(kind, f'unknown sender {sender}', code='sender')


def _ids(kind: str, name: str, ids: tuple[int, ...]) -> tuple[int, ...]:
    if len(set(ids)) != len(ids) or list(ids) != sorted(ids):
        raise DecodeError(kind, f'{name}s {list(ids)} must be ascending and distinct')
    return ids


def _view(w: Any, c: codec.Codec, field: str, n: int) -> Array:
    """A read-only float64 view of ``n`` doubles of field ``field`` of frame ``w``."""
    return np.frombuffer(w, _F64, n, c.offsets[field])


def _senders(senders: Collection[int]) -> frozenset[int]:
    return senders if type(senders) is frozenset else frozenset(senders)


def _as_array(x: Any) -> Any:
    return x if type(x) is np.ndarray else np.asarray(x, dtype=_F64)


# ------------------------------------------------------------------------------------------
# Authentication (HMAC-SHA256; the DDS in the wheels has no DDS Security)

#: Environment variable naming the per-run key file (the node parameter ``auth_key_file`` wins).
AUTH_KEY_ENV = 'DSN_AUTH_KEY_FILE'
#: Shortest key accepted (bytes).
MIN_KEY_BYTES = 16


def _identity(frame: bytes) -> bytes:
    return frame


class Auth:
    """HMAC-SHA256 authentication of frames with a per-run key (``key=None``: off).

    The tag is the frame's last field, ``auth_tag``: the HMAC-SHA256 of ``topic NUL type NUL``
    followed by the frame's bytes before the tag (``topic`` the fully qualified topic name and
    ``type`` the ``pkg/msg/Name`` of its type, so a frame cannot be replayed onto another
    topic), computed over the canonical serialization (:mod:`~dsn_msgs_py.codec`: padding
    zeroed). Publishers :meth:`sealer` what they send, subscribers :meth:`opener` what they
    receive; an opened frame is the sealed frame itself (what the bag records).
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

    def _mac(self, topic: str, cls: type) -> Any:
        assert self._base is not None
        mac = self._base.copy()
        mac.update(topic.encode('utf-8') + b'\0' + type_name(cls).encode() + b'\0')
        return mac

    def seal(self, topic: str, cls: type, frame: bytes) -> bytes:
        """Frame ``frame`` of type ``cls`` (what ``encode()`` returns) with its tag for
        ``topic``."""
        return self.sealer(topic, cls)(frame)

    def open(self, topic: str, cls: type, frame: bytes) -> bytes:
        """Check frame ``frame`` of type ``cls`` received on ``topic``; return it.

        Raises :class:`DecodeError` (``code`` ``unauthenticated``, ``bad_signature`` or
        ``malformed``) when it is not a frame sealed with this key for this topic.
        """
        return self.opener(topic, cls)(frame)

    def sealer(self, topic: str, cls: type) -> Callable[[bytes], bytes]:
        """:meth:`seal` for one topic and type, with the MAC's prefix keyed once (the publisher
        side of every node)."""
        if self._base is None:
            return _identity
        base = self._mac(topic, cls)

        def seal(frame: bytes) -> bytes:
            body = frame[:-TAG_BYTES]
            mac = base.copy()
            mac.update(body)
            return body + mac.digest()
        return seal

    def opener(self, topic: str, cls: type) -> Callable[[bytes], bytes]:
        """:meth:`open` for one topic and type (the subscription side of every node)."""
        if self._base is None:
            return _identity
        base = self._mac(topic, cls)
        kind = next((k for k, c in TYPES.items() if c is cls), type_name(cls))
        compare = hmac.compare_digest

        def open_(frame: bytes) -> bytes:
            if type(frame) is bytes and len(frame) > TAG_BYTES + 4:
                mac = base.copy()
                mac.update(memoryview(frame)[:-TAG_BYTES])
                if compare(mac.digest(), frame[-TAG_BYTES:]):
                    return frame
            return _open_slow(base, kind, cls, topic, frame)
        return open_


def _open_slow(base: Any, kind: str, cls: type, topic: str, frame: Any) -> bytes:
    """Anything but a canonical sealed frame: deserialize, name the reason, or accept a frame
    a key holder serialized differently (e.g. other padding) as its canonical form.

    The cheap refusals come first (an intruder's flood costs each receiver this path): not a
    little-endian CDR frame at all, or an all-zero tag, need no deserialization."""
    raw = bytes(frame)
    if len(raw) < 4 + TAG_BYTES or raw[:4] != codec.CDR_LE:
        raise DecodeError(kind, f'not a serialized {type_name(cls)} ({len(raw)} bytes)',
                          code='malformed')
    if raw[-TAG_BYTES:] == _NO_TAG:
        raise DecodeError(kind, 'no authentication tag', code='unauthenticated')
    got = codec.deserialize(cls, raw)
    if got is None:
        raise DecodeError(kind, f'not a serialized {type_name(cls)} ({len(frame)} bytes)',
                          code='malformed')
    tag = got[-1]
    if tag == _NO_TAG:
        raise DecodeError(kind, 'no authentication tag', code='unauthenticated')
    canonical = codec.frame(cls, (*got[:-1], _NO_TAG))
    mac = base.copy()
    mac.update(canonical[:-TAG_BYTES])
    if not hmac.compare_digest(mac.digest(), tag):
        raise DecodeError(kind, f'authentication tag does not verify on {topic}',
                          code='bad_signature')
    return canonical[:-TAG_BYTES] + tag


# ------------------------------------------------------------------------------------------
# Messages


@dataclass(frozen=True, slots=True)
class Measurement:
    """``y_i(t) = C_i x(t) + v_i(t)`` for sensor ``sensor``; ``epoch`` = task decided for ``t``."""

    t: int
    epoch: int
    sensor: int
    y: Array

    def encode(self, dt: float) -> bytes:
        """The frame (``dt``: the step's duration, for the stamp)."""
        y = _as_array(self.y)
        return codec.codec(wire.Measurement, (0, len(y))).pack(
            stamp(self.t, dt), self.t, self.epoch, self.sensor, y, _NO_TAG)

    @staticmethod
    def decode(msg: Any, *, sensor: int, rows: int) -> Measurement:
        """Decode; ``sensor`` is the expected recipient, ``rows`` = ``M_i``."""
        k = 'measurement'
        c = codec.codec(wire.Measurement, (0, rows))
        v = c.read(msg) if type(msg) is bytes else None
        if v is not None and v[3] == sensor and v[1] >= 1 and v[2] >= 1 \
                and all(map(_isfinite, v[4])):
            return Measurement(v[1], v[2], sensor, _view(msg, c, 'y', rows))
        _, t, epoch, sid, y, _ = _values(k, msg, (0, rows))
        _step(k, t)
        if sid != sensor:
            raise DecodeError(k, f'addressed to sensor {sid}, expected {sensor}')
        if epoch < 1:
            raise DecodeError(k, f'epoch {epoch} must be a task (>= 1)')
        return Measurement(t=t, epoch=epoch, sensor=sid, y=_vector(k, 'y', y, rows))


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
        """The frame."""
        value = _as_array(self.value)
        return Consensus.framer(len(value))(self.t, self.rnd, self.sender, self.epoch, value,
                                            self.gen)

    @staticmethod
    @functools.lru_cache(maxsize=64)
    def framer(n: int) -> Callable[[int, int, int, int, Any, int], bytes]:
        """``frame(t, rnd, sender, epoch, value, gen)``: :meth:`encode` of these fields for an
        ``n``-dimensional value (float64 array or floats) without making the object, made
        once: the sensors' hot path."""
        pack = codec.codec(wire.Consensus, (n,)).pack

        def frame(t: int, rnd: int, sender: int, epoch: int, value: Any, gen: int) -> bytes:
            return pack(t, rnd, sender, epoch, gen, value, _NO_TAG)
        return frame

    @staticmethod
    def decode(msg: Any, *, n: int, senders: Collection[int]) -> Consensus:
        """Decode; ``n`` = state dimension, ``senders`` = the sensors expected on the topic."""
        return Consensus.decoder(n, _senders(senders))(msg)

    @staticmethod
    @functools.lru_cache(maxsize=256)
    def reader(n: int, senders: frozenset[int],
               ) -> Callable[[Any], tuple[int, int, int, int, tuple[float, ...], int] | None]:
        """The fields ``(t, rnd, sender, epoch, value, gen)`` of a frame that :meth:`decode`
        accepts, the value as a tuple of Python floats (what
        :func:`~dsn_core.estimator.consensus_round` computes with), without making the
        object; None for any other frame (then :meth:`decode` names what is wrong). Made once
        per topic: the hot path of every sensor (one call per value received)."""
        read = codec.codec(wire.Consensus, (n,)).read

        def fields(msg: Any) -> tuple[int, int, int, int, tuple[float, ...], int] | None:
            v = read(msg)
            if v is not None and v[0] >= 1 and v[2] in senders and all(map(_isfinite, v[5])):
                return v[0], v[1], v[2], v[3], v[5], v[4]
            return None
        return fields

    @staticmethod
    @functools.lru_cache(maxsize=256)
    def decoder(n: int, senders: frozenset[int]) -> Callable[[Any], Consensus]:
        """:meth:`decode` for one topic (``n``, ``senders`` fixed), made once."""
        fast = Consensus.reader(n, senders)

        def decode(msg: Any) -> Consensus:
            f = fast(msg)
            if f is not None:
                return Consensus(f[0], f[1], f[2], f[3], np.array(f[4], dtype=_F64), f[5])
            k = 'consensus'
            t, rnd, sender, epoch, gen, x, _ = _values(k, msg, (n,))
            _step(k, t)
            _sender(k, sender, senders)
            return Consensus(t=t, rnd=rnd, sender=sender, epoch=epoch,
                             value=_vector(k, 'x', x, n), gen=gen)
        return decode


@dataclass(frozen=True, slots=True)
class Estimate:
    """``x_hat_sender(t)`` at the start of step ``t`` (estimate topic and robot report).

    On the estimate topic of a run with receipts (real time, emulated loss) it also carries
    ``receipts``, the masks of the ``L`` consensus rounds of step ``t - 1`` that produced it
    (:mod:`dsn_core.loss`: bit ``k`` = the ``k``-th neighbour's value arrived in time), and
    ``late``, the values that arrived after their round had closed since the previous estimate.
    """

    t: int
    sender: int
    epoch: int
    xhat: Array
    gen: int = 0
    receipts: tuple[int, ...] = ()
    late: int = 0

    def encode(self, dt: float) -> bytes:
        """The frame of the sensor's estimate topic (type ``Estimate``)."""
        x = _as_array(self.xhat)
        return Estimate.framer(len(x), dt, len(self.receipts))(
            self.t, self.sender, self.epoch, x, self.gen, self.receipts, self.late)

    def encode_report(self, dt: float) -> bytes:
        """The frame of the report topic (type ``Report``, kind estimate; no receipts)."""
        x = _as_array(self.xhat)
        return Estimate.report_framer(len(x), dt)(self.t, self.sender, self.epoch, x, self.gen)

    @staticmethod
    @functools.lru_cache(maxsize=64)
    def framer(n: int, dt: float, rounds: int = 0) -> Callable[..., bytes]:
        """``frame(t, sender, epoch, xhat, gen, receipts=(), late=0)``: :meth:`encode` of these
        fields for an ``n``-dimensional ``xhat`` and ``rounds`` receipt masks, without making
        the object (a sensor's per-step path)."""
        pack = codec.codec(wire.Estimate, (0, n, rounds)).pack

        def frame(t: int, sender: int, epoch: int, xhat: Any, gen: int, receipts: Any = (),
                  late: int = 0) -> bytes:
            return pack(stamp(t, dt), t, sender, epoch, gen, xhat, receipts, late, _NO_TAG)
        return frame

    @staticmethod
    @functools.lru_cache(maxsize=64)
    def report_framer(n: int, dt: float) -> Callable[[int, int, int, Any, int], bytes]:
        """:meth:`framer` for the report topic (:meth:`encode_report`)."""
        pack = codec.codec(wire.Report, (0, n)).pack

        def frame(t: int, sender: int, epoch: int, xhat: Any, gen: int) -> bytes:
            return pack(stamp(t, dt), _REPORT_ESTIMATE, t, sender, epoch, gen, 0, xhat,
                        _NO_TAG)
        return frame

    @staticmethod
    def decode(msg: Any, *, n: int, senders: Collection[int], rounds: int = 0) -> Estimate:
        """Decode an estimate-topic frame; ``n`` = state dimension, ``senders`` = the sensors
        expected on the topic, ``rounds`` = the receipt masks the fast path expects (any number
        decodes)."""
        return Estimate.decoder(n, _senders(senders), rounds)(msg)

    @staticmethod
    @functools.lru_cache(maxsize=256)
    def decoder(n: int, senders: frozenset[int], rounds: int = 0) -> Callable[[Any], Estimate]:
        """:meth:`decode` for one topic (``n``, ``senders`` fixed), made once (the
        recorder's per-step path; fast for frames without receipts or with ``rounds``)."""
        codecs = [codec.codec(wire.Estimate, (0, n, k)) for k in dict.fromkeys((0, rounds))]

        def decode(msg: Any) -> Estimate:
            for c in codecs:
                v = c.read(msg)
                if v is not None:
                    break
            if (v is not None and v[1] >= 1 and v[2] in senders
                    and all(map(_isfinite, v[5]))):
                return Estimate(v[1], v[2], v[3], np.frombuffer(msg, _F64, n,
                                                                c.offsets['x_hat']),
                                v[4], v[6], v[7])
            k = 'estimate'
            _, t, sender, epoch, gen, x, receipts, late, _ = _values(k, msg, None)
            e = _estimate(k, t, sender, epoch, gen, x, n, senders)
            return Estimate(e.t, e.sender, e.epoch, e.xhat, e.gen, tuple(receipts), late)
        return decode

    @staticmethod
    @functools.lru_cache(maxsize=256)
    def report_decoder(n: int, senders: frozenset[int]) -> Callable[[Any], Estimate]:
        """The decoder of estimates on the report topic (the robot's per-step path)."""
        c = codec.codec(wire.Report, (0, n))
        read = c.read
        off = c.offsets['x_hat']

        def decode(msg: Any) -> Estimate:
            v = read(msg)
            if (v is not None and v[1] == _REPORT_ESTIMATE and v[2] >= 1 and v[3] in senders
                    and v[6] == 0 and all(map(_isfinite, v[7]))):
                return Estimate(v[2], v[3], v[4], np.frombuffer(msg, _F64, n, off), v[5])
            k = 'report'
            _, kind, t, sender, epoch, gen, seq, x, _ = _values(k, msg, (0, n))
            if kind != _REPORT_ESTIMATE or seq != 0:
                raise DecodeError(k, f'kind {kind}, seq {seq}: not an estimate')
            return _estimate(k, t, sender, epoch, gen, x, n, senders)
        return decode


def _estimate(k: str, t: int, sender: int, epoch: int, gen: int, x: tuple[float, ...], n: int,
              senders: Collection[int]) -> Estimate:
    _step(k, t)
    _sender(k, sender, senders)
    return Estimate(t=t, sender=sender, epoch=epoch, xhat=_vector(k, 'x_hat', x, n), gen=gen)


@dataclass(frozen=True, slots=True)
class Progress:
    """Sensor ``sender``'s answer to the robot's ``halt`` of recovery ``seq`` (on the report
    topic): ``t`` = the first step it has not completed, ``epoch`` = its task."""

    t: int
    sender: int
    epoch: int
    seq: int

    def encode(self, dt: float) -> bytes:
        """The frame (type ``Report``, kind progress)."""
        return codec.codec(wire.Report, (0, 0)).pack(
            stamp(self.t, dt), _REPORT_PROGRESS, self.t, self.sender, self.epoch, 0, self.seq,
            (), _NO_TAG)

    @staticmethod
    def decode(msg: Any, *, senders: Collection[int]) -> Progress:
        """Decode; ``senders`` = the sensors expected on the topic."""
        k = 'progress'
        _, kind, t, sender, epoch, gen, seq, x, _ = _values('report', msg, (0, 0))
        if kind != _REPORT_PROGRESS or x or gen:
            raise DecodeError(k, f'kind {kind} with {len(x)} values, gen {gen}: not a '
                                 'progress answer')
        _step(k, t)
        _sender(k, sender, senders)
        if seq < 1:
            raise DecodeError(k, f'seq {seq} must be >= 1')
        return Progress(t=t, sender=sender, epoch=epoch, seq=seq)


def kind_of(msg: Any) -> str | None:
    """``estimate`` or ``progress`` for a report frame (the report topic carries both), None
    when it is not a ``Report``."""
    if type(msg) is wire.Report:
        kind = msg.kind
    else:
        raw = bytes(msg)
        v = codec.read(wire.Report, raw)
        if v is None:
            return None
        kind = v[1]
    return {_REPORT_ESTIMATE: 'estimate', _REPORT_PROGRESS: 'progress'}.get(kind)


@dataclass(frozen=True, slots=True)
class TaskSwitch:
    """The robot's hand-over ``M_eta = {eta, x_hat_s(t), s_eta}`` sent at step ``t`` to
    ``recipients``.

    ``members`` is the new network's member set when some of its sensors are dead (the
    survivors), ``()`` when it is the task's own network."""

    t: int
    eta: int
    reporting: int
    recipients: tuple[int, ...]
    xhat: Array
    members: tuple[int, ...] = ()

    def encode(self) -> bytes:
        """The frame."""
        return codec.frame(wire.TaskSwitch, (
            self.t, self.eta, self.reporting, tuple(self.recipients), tuple(self.members),
            _as_array(self.xhat), _NO_TAG))

    @staticmethod
    def decode(msg: Any, *, n: int, sensors: Collection[int]) -> TaskSwitch:
        """Decode; ``sensors`` = every known sensor id (recipients and reporting must be)."""
        k = 'task'
        t, eta, reporting, rec, members, x, _ = _values(k, msg, None)
        _step(k, t)
        _ids(k, 'recipient', rec)
        _ids(k, 'member', members)
        if not rec:
            raise DecodeError(k, 'no recipients', code='length')
        xhat = _vector(k, 'x_hat', x, n)
        unknown = sorted({reporting, *rec, *members} - set(sensors))
        if unknown:
            raise DecodeError(k, f'unknown sensor id(s) {unknown}')
        if eta < 2:
            raise DecodeError(k, f'eta {eta}: a task message starts a task >= 2')
        return TaskSwitch(t=t, eta=eta, reporting=reporting, recipients=rec, xhat=xhat,
                          members=members)


@dataclass(frozen=True, slots=True)
class Control:
    """``u(t)`` with the task ``eta_next`` in force for the rest of step ``t``."""

    t: int
    eta_next: int
    u: Array
    mission_complete: bool

    def encode(self, dt: float) -> bytes:
        """The frame (``dt``: the step's duration, for the stamp)."""
        u = _as_array(self.u)
        return codec.codec(wire.Control, (0, len(u))).pack(
            stamp(self.t, dt), self.t, self.eta_next, self.mission_complete, u, _NO_TAG)

    @staticmethod
    def decode(msg: Any, *, p: int) -> Control:
        """Decode; ``p`` = input dimension."""
        c = codec.codec(wire.Control, (0, p))
        v = c.read(msg) if type(msg) is bytes else None
        if v is not None and v[1] >= 1 and all(map(_isfinite, v[4])):
            return Control(v[1], v[2], _view(msg, c, 'u', p), v[3])
        k = 'control'
        _, t, eta, done, u, _ = _values(k, msg, (0, p))
        _step(k, t)
        return Control(t=t, eta_next=eta, u=_vector(k, 'u', u, p), mission_complete=done)


#: Fields of :class:`TriggerStatus` that may be +inf (no certificate yet), never NaN.
_MAY_BE_INF = ('f', 'h_e', 'h_c', 'hbar_e', 'hbar_c')


@dataclass(frozen=True, slots=True)
class TriggerStatus:
    """What the robot's event trigger decided at ``t`` (trigger terms, bounds, dwell,
    reference)."""

    t: int
    eta: int
    eta_next: int
    m: int
    f: float
    radius: float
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
    masks_through: int = 0

    def encode(self, dt: float) -> bytes:
        """The frame (``dt``: the step's duration, for the stamp)."""
        r = _as_array(self.r)
        return codec.codec(wire.TriggerStatus, (0, len(r), len(self.members))).pack(
            stamp(self.t, dt), self.t, self.eta, self.eta_next, self.m, self.f, self.radius,
            self.h_e, self.h_c, self.g_e, self.g_c, self.hbar_e, self.hbar_c, self.dwell, self.hit,
            self.mission_complete, r, self.gen, tuple(self.members), self.masks_through,
            _NO_TAG)

    @staticmethod
    def decode(msg: Any, *, n: int) -> TriggerStatus:
        """Decode; ``n`` = state dimension."""
        k = 'trigger_status'
        c = codec.codec(wire.TriggerStatus, (0, n, 0))
        v = c.read(msg) if type(msg) is bytes else None
        if v is None:
            v = _values(k, msg, (0, n, 0))
        (_, t, eta, eta_next, m, f, radius, h_e, h_c, g_e, g_c, hbar_e, hbar_c, dwell, hit, done,
         r, gen, members, masks_through, _) = v
        _step(k, t)
        named = dict(zip(('f', 'radius', 'h_e', 'h_c', 'g_e', 'g_c', 'hbar_e', 'hbar_c'),
                         (f, radius, h_e, h_c, g_e, g_c, hbar_e, hbar_c), strict=True))
        for name, x in named.items():
            if math.isnan(x) or (math.isinf(x) and name not in _MAY_BE_INF):
                raise DecodeError(k, f'{name} = {x!r} is not allowed', code='non_finite')
        _ids(k, 'member', members)
        r_arr = (_view(msg, c, 'r', n) if type(msg) is bytes and len(msg) == c.size
                 and all(map(_isfinite, r)) else _vector(k, 'r', r, n))
        return TriggerStatus(t, eta, eta_next, m, f, radius, h_e, h_c, g_e, g_c, hbar_e, hbar_c,
                             dwell, hit, done, r_arr, gen, members, masks_through)


@dataclass(frozen=True, slots=True)
class GroundTruth:
    """The true state ``x(t)`` (simulation only)."""

    t: int
    x: Array

    def encode(self, dt: float) -> bytes:
        """The frame (``dt``: the step's duration, for the stamp)."""
        x = _as_array(self.x)
        return codec.codec(wire.GroundTruth, (0, len(x))).pack(stamp(self.t, dt), self.t, x,
                                                               _NO_TAG)

    @staticmethod
    def decode(msg: Any, *, n: int) -> GroundTruth:
        """Decode; ``n`` = state dimension."""
        c = codec.codec(wire.GroundTruth, (0, n))
        v = c.read(msg) if type(msg) is bytes else None
        if v is not None and v[1] >= 1 and all(map(_isfinite, v[2])):
            return GroundTruth(v[1], _view(msg, c, 'x', n))
        k = 'ground_truth'
        _, t, x, _ = _values(k, msg, (0, n))
        _step(k, t)
        return GroundTruth(t=t, x=_vector(k, 'x', x, n))


@dataclass(frozen=True, slots=True)
class MissionEnd:
    """The run ended after step ``t`` (``steps`` rows were recorded)."""

    t: int
    mission_complete: bool
    steps: int

    def encode(self) -> bytes:
        """The frame."""
        return codec.codec(wire.MissionEnd, ()).pack(self.t, self.mission_complete,
                                                     self.steps, _NO_TAG)

    @staticmethod
    def decode(msg: Any) -> MissionEnd:
        """Decode."""
        k = 'mission_end'
        t, done, steps, _ = _values(k, msg, ())
        _step(k, t)
        return MissionEnd(t=t, mission_complete=done, steps=steps)


@dataclass(frozen=True, slots=True)
class StepTiming:
    """The plant's timing of step ``t`` of a real-time run (s after the release of step 1):
    its tick, when ``control(t)`` arrived, when ``y(t)`` went out, and whether the control was
    late (the plant held ``x(t)`` until it came)."""

    t: int
    scheduled: float
    control_in: float
    release: float
    control_late: bool

    def encode(self) -> bytes:
        """The frame."""
        return codec.codec(wire.StepTiming, ()).pack(self.t, self.scheduled, self.control_in,
                                                     self.release, self.control_late, _NO_TAG)

    @staticmethod
    def decode(msg: Any) -> StepTiming:
        """Decode (times must be finite)."""
        k = 'timing'
        t, scheduled, control_in, release, late, _ = _values(k, msg, ())
        _step(k, t)
        if not all(map(_isfinite, (scheduled, control_in, release))):
            raise DecodeError(k, 'a non-finite time', code='non_finite')
        return StepTiming(t=t, scheduled=scheduled, control_in=control_in, release=release,
                          control_late=late)


@dataclass(frozen=True, slots=True)
class Ready:
    """Node ``sender`` has matched every endpoint it needs (start-up barrier)."""

    sender: int

    def encode(self) -> bytes:
        """The frame."""
        return codec.codec(wire.Ready, ()).pack(self.sender, _NO_TAG)

    @staticmethod
    def decode(msg: Any, *, senders: Collection[int]) -> Ready:
        """Decode; ``senders`` = every node expected at the barrier."""
        sender, _ = _values('ready', msg, ())
        _sender('ready', sender, senders)
        return Ready(sender=sender)


@dataclass(frozen=True, slots=True)
class Start:
    """The robot releases step 1: all ``nodes`` reported ready."""

    nodes: int

    def encode(self) -> bytes:
        """The frame."""
        return codec.codec(wire.Start, ()).pack(self.nodes, _NO_TAG)

    @staticmethod
    def decode(msg: Any) -> Start:
        """Decode."""
        nodes, _ = _values('start', msg, ())
        return Start(nodes=nodes)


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
        """The frame."""
        return codec.frame(wire.Reconfiguration, (
            self.t, self.eta, self.gen, RECONFIG_PHASES.index(self.phase), self.seq, self.redo,
            self.reporting, tuple(self.members), tuple(self.dead),
            tuple(s for s, _ in self.progress), tuple(t for _, t in self.progress), _NO_TAG))

    @staticmethod
    def decode(msg: Any, *, sensors: Collection[int]) -> ReconfigMessage:
        """Decode; ``sensors`` = every known sensor id."""
        k = 'reconfig'
        (t, eta, gen, code, seq, redo, reporting, members, dead, asked, steps,
         _) = _values(k, msg, None)
        _step(k, t)
        if code >= len(RECONFIG_PHASES):
            raise DecodeError(k, f'phase {code} is not one of 0..{len(RECONFIG_PHASES) - 1}')
        phase = RECONFIG_PHASES[code]
        _ids(k, 'member', members)
        _ids(k, 'dead sensor', dead)
        if len(asked) != len(steps):
            raise DecodeError(k, f'{len(asked)} progress sensors but {len(steps)} steps',
                              code='length')
        progress = tuple(zip(asked, steps, strict=True))
        unknown = sorted({*members, *dead, *asked} - set(sensors))
        if unknown:
            raise DecodeError(k, f'unknown sensor id(s) {unknown}')
        if eta < 1 or (phase == 'stop' and not dead) or set(members) & set(dead) or seq < 1:
            raise DecodeError(k, f'eta {eta}, seq {seq}, members {list(members)}, dead '
                                 f'{list(dead)}: not an announcement')
        if list(asked) != sorted(set(asked)) or any(not 1 <= s <= t for s in steps):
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


def step_of(kind: str, frame: bytes) -> int | None:
    """The step ``t`` a frame of ``kind`` belongs to (its ``step`` field; what a bag logs it
    at), read without decoding the rest of the frame; None when the kind has no step
    (``ready``, ``start``) or the frame is too short to hold one."""
    read = _step_reader(kind)
    t = read(frame) if read is not None else None
    return None if t is None else int(t)


@functools.cache
def _step_reader(kind: str) -> Callable[[bytes], int | float | None] | None:
    cls = TYPES[kind]
    if 'step' not in cls.get_fields_and_field_types():  # type: ignore[attr-defined]
        return None
    return codec.field_reader(cls, 'step')


# ------------------------------------------------------------------------------------------
# The clock (rosgraph_msgs/Clock: what use_sim_time listens to; never authenticated)


def encode_clock(t: int, dt: float) -> Clock:
    """``rosgraph_msgs/Clock`` at simulated time ``t * dt`` seconds."""
    (sec, nanosec), _ = stamp(t, dt)
    return Clock(clock=Time(sec=sec, nanosec=nanosec))


@functools.lru_cache(maxsize=1)
def _clock_pack() -> Callable[..., bytes]:
    return codec.codec(Clock, ()).pack


def clock_frame(t: int, dt: float) -> bytes:
    """:func:`encode_clock` serialized (CDR), what the plant publishes: no message object."""
    return _clock_pack()(stamp(t, dt)[0])


def clock_ns(frame: bytes) -> int | None:
    """The stamp (ns) of a serialized ``rosgraph_msgs/Clock``, None when it is not one."""
    v = codec.read(Clock, frame, ())
    return None if v is None else v[0][0] * 1_000_000_000 + v[0][1]


def decode_clock(msg: Clock, dt: float) -> int:
    """The step ``t`` of a clock message published by :func:`encode_clock`."""
    ns = msg.clock.sec * 1_000_000_000 + msg.clock.nanosec
    t = round(ns / (dt * 1e9))
    if t < 0 or abs(t * dt * 1e9 - ns) > 1.0:
        raise DecodeError('clock', f'{ns} ns is not a multiple of the step {dt} s')
    return int(t)
