"""The generated codec (dsn_msgs_py.codec) against rclpy's own typesupport.

Properties, for every dsn_interfaces type (and a few standard ones):
* the framer writes bytes rclpy deserializes to the values framed;
* the fast reader reads rclpy's own serialization (whose padding is not zeroed) to the same
  values;
* for any byte string (random, or a valid frame mutated), the fast reader either declines or
  returns exactly what rclpy's deserializer returns.
"""

from __future__ import annotations

import math
import struct
from typing import Any

from hypothesis import given, HealthCheck, settings
from hypothesis import strategies as st
from nav_msgs.msg import Odometry
import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from rosgraph_msgs.msg import Clock

from dsn_msgs_py import codec
from dsn_msgs_py.messages import TYPES

CLASSES = [*TYPES.values(), Clock, Odometry]
IDS = [c.__name__ for c in CLASSES]

_INTS = {'uint8': (0, 2**8 - 1), 'octet': (0, 255), 'char': (0, 255), 'int8': (-2**7, 2**7 - 1),
         'uint16': (0, 2**16 - 1), 'int16': (-2**15, 2**15 - 1), 'uint32': (0, 2**32 - 1),
         'int32': (-2**31, 2**31 - 1), 'uint64': (0, 2**64 - 1),
         'int64': (-2**63, 2**63 - 1)}


def _elem(elem: str) -> st.SearchStrategy[Any]:
    if elem == 'boolean':
        return st.booleans()
    if elem == 'double':
        return st.floats(allow_nan=True, allow_infinity=True)
    if elem == 'float':
        return st.floats(width=32, allow_nan=False)
    lo, hi = _INTS[elem]
    return st.integers(lo, hi)


def _field(f: codec.Field) -> st.SearchStrategy[Any]:
    if f.kind == 'msg':
        assert f.sub is not None
        return values(f.sub)
    if f.kind == 'prim':
        return _elem(f.elem)
    if f.kind == 'string':
        return st.text(alphabet=st.characters(min_codepoint=32, max_codepoint=126), max_size=8)
    size = st.just(f.count) if f.kind == 'array' else st.integers(0, 6)
    if f.elem in codec.BYTE_TYPES:
        return size.flatmap(lambda n: st.binary(min_size=n, max_size=n))
    return size.flatmap(lambda n: st.lists(_elem(f.elem), min_size=n, max_size=n).map(tuple))


def values(desc: codec.Description) -> st.SearchStrategy[tuple[Any, ...]]:
    """Random valid values of a type."""
    return st.tuples(*(_field(f) for f in desc.fields))


def same(a: Any, b: Any) -> bool:
    """Equal, floats compared bit for bit (NaN payloads and -0.0 included)."""
    if isinstance(a, float) and isinstance(b, float):
        return struct.pack('<d', a) == struct.pack('<d', b)
    if isinstance(a, tuple) and isinstance(b, tuple):
        return len(a) == len(b) and all(same(x, y) for x, y in zip(a, b, strict=True))
    return type(a) is type(b) and a == b


def _rclpy_values(cls: type, raw: bytes) -> tuple[Any, ...]:
    return codec.values_of(deserialize_message(raw, cls))


@pytest.mark.parametrize('cls', CLASSES, ids=IDS)
@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data())
def test_framer_and_fast_reader_agree_with_rclpy(cls, data):
    desc = codec.describe(cls)
    vals = data.draw(values(desc))
    c = codec.codec(cls, codec.shape_of(desc, vals))
    frame = c.pack(*vals)
    assert len(frame) == c.size
    assert same(_rclpy_values(cls, frame), vals)
    # rclpy's own bytes (its padding is whatever was in memory, and where its size estimate
    # counts the alignment of an empty sequence it leaves as many bytes at the end) read back
    # the same: by the fast reader when they have the canonical length, else by the checked
    # path.
    theirs = serialize_message(codec.message_of(cls, vals))
    assert len(theirs) >= c.size
    if len(theirs) == c.size:
        assert same(c.read(theirs), vals)
    else:
        assert c.read(theirs) is None
    assert same(codec.read(cls, theirs, c.shape), vals)
    assert same(c.read(frame), vals)
    # The shallow step reader (a bag's log time) reads the step of both.
    names = [f.name for f in desc.fields]
    if 'step' in names:
        step = codec.field_reader(cls, 'step')
        assert step(frame) == step(theirs) == vals[names.index('step')]


@pytest.mark.parametrize('cls', CLASSES, ids=IDS)
@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data())
def test_fast_reader_declines_or_agrees_on_any_bytes(cls, data):
    desc = codec.describe(cls)
    vals = data.draw(values(desc))
    shape = codec.shape_of(desc, vals)
    c = codec.codec(cls, shape)
    frame = bytearray(c.pack(*vals))
    how = data.draw(st.sampled_from(['flip', 'truncate', 'extend', 'random']))
    if how == 'flip':
        for _ in range(data.draw(st.integers(1, 4))):
            k = data.draw(st.integers(0, len(frame) - 1))
            frame[k] = data.draw(st.integers(0, 255))
    elif how == 'truncate':
        del frame[data.draw(st.integers(0, len(frame) - 1)):]
    elif how == 'extend':
        frame += data.draw(st.binary(min_size=1, max_size=16))
    else:
        frame = bytearray(data.draw(st.binary(max_size=2 * len(frame))))
    raw = bytes(frame)
    fast = c.read(raw)
    if fast is None:
        return
    try:
        full = _rclpy_values(cls, raw)
    except Exception as exc:  # noqa: BLE001
        pytest.fail(f'the fast reader accepted bytes rclpy rejects ({exc}): {raw.hex()}')
    assert same(fast, full)


def test_framer_refuses_wrong_lengths_and_rounding():
    cls = TYPES['consensus']
    c = codec.codec(cls, (4,))
    with pytest.raises(ValueError, match='4'):
        c.pack(1, 0, 1, 1, 0, [1.0, 2.0], bytes(32))
    with pytest.raises(ValueError, match='float64'):
        c.pack(1, 0, 1, 1, 0, np.zeros(4, dtype=np.float32), bytes(32))
    with pytest.raises(ValueError, match='Consensus'):
        c.pack(-1, 0, 1, 1, 0, [0.0] * 4, bytes(32))  # uint32 step


def test_offsets_point_at_the_doubles():
    cls = TYPES['estimate']
    c = codec.codec(cls, (0, 4, 2))
    x = np.array([1.0, -2.5, math.pi, 1e300])
    frame = c.pack(((3, 4), ''), 7, 2, 1, 0, x, (5, 6), 1, bytes(32))
    assert np.array_equal(np.frombuffer(frame, np.float64, 4, c.offsets['x_hat']), x)


def test_unsupported_types_are_named():
    from std_msgs.msg import Float64MultiArray
    with pytest.raises(codec.CodecError, match='MultiArrayLayout|dim'):
        codec.describe(Float64MultiArray)
