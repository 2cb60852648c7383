"""CDR codecs of ROS 2 message types, generated from one description: the type's own fields.

The description is what rosidl generated for the type (``Msg.get_fields_and_field_types()``,
in field order; nested types resolved through their Python modules), the same description the
typesupport that rclpy serializes with was generated from. From it this module builds, per type
and *shape* (the lengths of its sequences and strings):

* a **framer** ``pack(field_1, ..., field_k) -> bytes``: the XCDR1 little-endian serialization
  (encapsulation ``00 01 00 00``, every field aligned to its size relative to the end of the
  encapsulation, padding zeroed), one :class:`struct.Struct` call;
* a **fast reader** ``read(wire) -> values | None``: the field values of a frame of exactly that
  shape, or None when the frame is anything else (another length, another sequence length, a
  non-ASCII string, a boolean byte other than 0 or 1, another encapsulation); one
  ``struct.unpack_from`` call and a few comparisons.

and, for any shape, :func:`read` (fast reader if the shape is known, else rclpy's own
deserializer) and :func:`values_of` (a deserialized message object as the same values).

*Values* of a message are a tuple with one entry per field, in field order: numbers as Python
``int``/``float``/``bool``, a string as ``str``, a ``uint8``/``octet``/``char`` array or
sequence as ``bytes``, any other array or sequence as a tuple of numbers, a nested message as
its values tuple. The property that makes the fast path safe is tested (tests/test_codec.py):
for any byte string, ``read_fast`` either declines or returns what
``values_of(deserialize_message(...))`` returns; and ``pack`` writes bytes that rclpy
deserializes back to the same values.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
import functools
import importlib
import re
import struct
from typing import Any

import numpy as np

#: The CDR encapsulation header (little endian, no options) every frame starts with.
CDR_LE = b'\x00\x01\x00\x00'

#: rosidl primitive type name -> (struct code, size in bytes).
PRIMITIVES: dict[str, tuple[str, int]] = {
    'boolean': ('B', 1), 'octet': ('B', 1), 'char': ('B', 1), 'uint8': ('B', 1),
    'int8': ('b', 1), 'uint16': ('H', 2), 'int16': ('h', 2), 'uint32': ('I', 4),
    'int32': ('i', 4), 'uint64': ('Q', 8), 'int64': ('q', 8), 'float': ('f', 4),
    'double': ('d', 8),
}
#: Element types whose arrays and sequences are values of type ``bytes``.
BYTE_TYPES = frozenset(('octet', 'char', 'uint8'))

_ARRAY = re.compile(r'^(?P<elem>[\w/]+)\[(?P<count>\d+)\]$')
_SEQUENCE = re.compile(r'^sequence<(?P<elem>[\w/]+)>$')


class CodecError(TypeError):
    """A message type uses a feature this codec does not generate code for."""


@dataclass(frozen=True)
class Field:
    """One field of a message type.

    ``kind``: ``prim`` (a number or boolean), ``array`` (fixed ``count`` of ``elem``),
    ``seq`` (an unbounded sequence of ``elem``), ``string``, ``msg`` (nested ``sub``).
    """

    name: str
    kind: str
    elem: str = ''
    count: int = 0
    sub: Description | None = None


@dataclass(frozen=True)
class Description:
    """A message type's fields, in order (see :func:`describe`)."""

    name: str
    cls: type
    fields: tuple[Field, ...]

    @property
    def variable(self) -> int:
        """How many lengths a shape of this type has (its sequences and strings, nested
        ones included, in walk order)."""
        return sum(f.sub.variable if f.sub is not None else f.kind in ('seq', 'string')
                   for f in self.fields)


def type_name(cls: type) -> str:
    """``pkg/msg/Name`` of a generated message class (any type, supported or not)."""
    return f'{cls.__module__.split(".")[0]}/msg/{cls.__name__}'


def _message_class(name: str) -> type:
    pkg, _, typ = name.rpartition('/')
    pkg = pkg.replace('/msg', '')
    return getattr(importlib.import_module(f'{pkg}.msg'), typ)


@functools.cache
def describe(cls: type) -> Description:
    """The description of generated message class ``cls`` (``dsn_interfaces.msg.Consensus``,
    ``std_msgs.msg.Header``, ...) from rosidl's ``get_fields_and_field_types()``."""
    fields: list[Field] = []
    for name, typ in cls.get_fields_and_field_types().items():  # type: ignore[attr-defined]
        if typ in PRIMITIVES:
            fields.append(Field(name, 'prim', elem=typ))
        elif typ == 'string':
            fields.append(Field(name, 'string'))
        elif (m := _ARRAY.match(typ)) and m['elem'] in PRIMITIVES:
            fields.append(Field(name, 'array', elem=m['elem'], count=int(m['count'])))
        elif (m := _SEQUENCE.match(typ)) and m['elem'] in PRIMITIVES:
            fields.append(Field(name, 'seq', elem=m['elem']))
        elif '/' in typ and '<' not in typ and '[' not in typ:
            fields.append(Field(name, 'msg', sub=describe(_message_class(typ))))
        else:
            msg = f'{cls.__name__}.{name}: type {typ!r} is not supported by dsn_msgs_py.codec'
            raise CodecError(msg)
    return Description(type_name(cls), cls, tuple(fields))


# ------------------------------------------------------------------------------------------
# Layout of one shape


class _Layout:
    """Walks a description for one shape and collects the struct format, the checks and the
    source of the generated pack/read functions."""

    def __init__(self, desc: Description, shape: Sequence[int]) -> None:
        self.fmt: list[str] = []
        self.offset = 0            # bytes after the encapsulation
        self.item = 0              # next struct item index
        self.shape = list(shape)
        self.checks: list[str] = []        # conditions on the unpacked tuple ``v``
        self.pack_args: list[str] = []     # expressions of the packed items (pack side)
        self.pre: list[str] = []           # statements before packing
        self.tmp = 0
        #: Byte offset in the frame of each top-level array/sequence's first element.
        self.offsets: dict[str, int] = {}
        self.root = self._message(desc, 'a')
        if self.shape:
            msg = f'{desc.name}: {len(self.shape)} lengths left over in the shape'
            raise ValueError(msg)
        self.size = 4 + self.offset

    def _align(self, n: int) -> None:
        pad = -self.offset % n
        if pad:
            self.fmt.append(f'{pad}x')
            self.offset += pad

    def _put(self, code: str, size: int, count: int = 1) -> int:
        self._align(size if code[-1] != 's' else 1)
        first = self.item
        self.start = 4 + self.offset
        self.fmt.append(f'{count}{code}' if count != 1 else code)
        self.offset += size * count
        self.item += 1 if code.endswith('s') else count
        return first

    def _length(self) -> int:
        if not self.shape:
            msg = 'the shape has too few lengths'
            raise ValueError(msg)
        n = self.shape.pop(0)
        if n < 0:
            msg = f'negative length {n} in the shape'
            raise ValueError(msg)
        return n

    def _name(self) -> str:
        self.tmp += 1
        return f't{self.tmp}'

    def _message(self, desc: Description, expr: str) -> str:
        """Layout of ``desc`` whose values are the expression ``expr`` (pack side: a tuple of
        the field values); returns the read-side expression of its values tuple."""
        parts = []
        for k, f in enumerate(desc.fields):
            parts.append(self._field(f, f'{expr}[{k}]'))
        return '(' + ''.join(p + ', ' for p in parts) + ')'

    def _field(self, f: Field, expr: str) -> str:
        if f.kind == 'msg':
            assert f.sub is not None
            var = self._name()
            self.pre.append(f'{var} = {expr}')
            return self._message(f.sub, var)
        if f.kind == 'prim':
            code, size = PRIMITIVES[f.elem]
            i = self._put(code, size)
            self.pack_args.append(expr)
            if f.elem == 'boolean':
                self.checks.append(f'v[{i}] < 2')
                return f'v[{i}] == 1'
            return f'v[{i}]'
        if f.kind == 'string':
            n = self._length()
            li = self._put('I', 4)
            self.checks.append(f'v[{li}] == {n + 1}')
            var = self._name()
            self.pre.append(f'{var} = {expr}.encode()')
            self.pre.append(f'if len({var}) != {n}: raise ValueError('
                            f'"string field {f.name}: %d bytes, this framer takes {n}" '
                            f'% len({var}))')
            self.pack_args.append(str(n + 1))
            si = self._put('s', 1, n + 1)
            self.pack_args.append(f'{var} + b"\\0"')
            # NUL-terminated with no NUL inside (rclpy reads a C string: it stops at the first).
            self.checks.append(f'v[{si}].find(0) == {n} and v[{si}].isascii()')
            return f'v[{si}][:-1].decode()'
        code, size = PRIMITIVES[f.elem]
        if f.kind == 'seq':
            n = self._length()
            li = self._put('I', 4)
            self.checks.append(f'v[{li}] == {n}')
            self.pack_args.append(str(n))
        else:
            n = f.count
        var = self._name()
        top = expr.startswith('a[')
        if top:  # an empty field "starts" where the next item would
            self.offsets[f.name] = 4 + self.offset + (-self.offset % size)
        if f.elem in BYTE_TYPES:
            self.pre.append(f'{var} = bytes({expr})')
            self.pre.append(f'if len({var}) != {n}: raise ValueError('
                            f'"field {f.name}: %d bytes, this framer takes {n}" % len({var}))')
            if n == 0:
                return 'b""'
            i = self._put('s', 1, n)
            if top:
                self.offsets[f.name] = self.start
            self.pack_args.append(var)
            return f'v[{i}]'
        self.pre.append(f'{var} = _seq({expr}, {n}, {f.elem!r}, {f.name!r})')
        if n == 0:
            return '()'
        i = self._put(code, size, n)
        if top:
            self.offsets[f.name] = self.start
        self.pack_args.append(f'*{var}')
        if f.elem == 'boolean':
            self.checks.append(f'max(v[{i}:{i + n}]) < 2')
            return f'tuple(b == 1 for b in v[{i}:{i + n}])'
        return f'v[{i}:{i + n}]'


_F64 = np.dtype(np.float64)


def _seq(value: Any, n: int, elem: str, name: str) -> Any:
    """A sequence field's items for packing (a 1-D numpy array becomes a list of Python
    numbers; a float64 field takes float64 arrays only, so a value is never rounded)."""
    if type(value) is np.ndarray:
        if value.ndim != 1 or (elem == 'double' and value.dtype != _F64):
            msg = (f'field {name}: a 1-D {"float64 " if elem == "double" else ""}array is '
                   f'needed, got {value.dtype} of shape {value.shape}')
            raise ValueError(msg)
        value = value.tolist()
    if len(value) != n:
        msg = f'field {name}: {len(value)} values, this framer takes {n}'
        raise ValueError(msg)
    return value


@dataclass(frozen=True)
class Codec:
    """The generated framer and fast reader of one message type and shape.

    ``pack(*fields)`` takes one argument per top-level field (a nested message as its values
    tuple) and returns the frame; ``read(wire)`` returns the values of a frame of this very
    shape, or None. ``size`` is the frame's length in bytes, ``offsets`` the byte offset of
    each top-level array or sequence field's first element (``np.frombuffer`` views).
    """

    desc: Description
    shape: tuple[int, ...]
    size: int
    pack: Callable[..., bytes]
    read: Callable[[Any], tuple[Any, ...] | None]
    offsets: dict[str, int]
    source: str


@functools.lru_cache(maxsize=1024)
def codec(cls: type, shape: tuple[int, ...]) -> Codec:
    """The :class:`Codec` of message class ``cls`` for ``shape`` (the lengths of its
    sequences and strings in field order, nested fields included; see
    :func:`shape_of`)."""
    desc = describe(cls)
    lay = _Layout(desc, shape)
    st = struct.Struct('<' + ''.join(lay.fmt))
    assert st.size + 4 == lay.size
    names = [f'f_{f.name}' for f in desc.fields]
    # Pack: the arguments are the top-level fields; ``a`` is their tuple for the walk.
    lines = [f'def pack({", ".join(names)}):',
             f'    a = ({"".join(n + ", " for n in names)})']
    lines += [f'    {s}' for s in lay.pre]
    lines += ['    try:',
              f'        return ENC + _pack({", ".join(lay.pack_args)})',
              '    except _error as exc:',
              f'        raise ValueError("{desc.name}: " + str(exc)) from None',
              '',
              'def read(w):',
              f'    if type(w) is not bytes or len(w) != {lay.size} or w[:4] != ENC:',
              '        return None',
              '    v = _unpack(w, 4)']
    if lay.checks:
        lines += [f'    if not ({" and ".join(lay.checks)}):', '        return None']
    lines.append(f'    return {lay.root}')
    source = '\n'.join(lines) + '\n'
    scope: dict[str, Any] = {'ENC': CDR_LE, '_pack': st.pack, '_unpack': st.unpack_from,
                             '_error': struct.error, '_seq': _seq}
    exec(compile(source, f'<codec {desc.name} {shape}>', 'exec'), scope)  # noqa: S102
    return Codec(desc, tuple(shape), lay.size, scope['pack'], scope['read'], lay.offsets,
                 source)


@functools.cache
def field_reader(cls: type, name: str) -> Callable[[bytes], int | float | None]:
    """A reader of top-level number field ``name`` of any frame of ``cls``, without decoding
    the rest: the fields before it may be numbers, strings and nested messages of those (their
    lengths are read from the frame), not arrays or sequences. The value, or None when the
    frame is too short or has another encapsulation. Shallow on purpose (what a bag needs for a
    log time), not a validation: decoders check frames."""
    steps: list[tuple[str, int]] = []   # ('n', size): a number; ('s', 0): a string

    def walk(desc: Description) -> bool:
        for f in desc.fields:
            if f.sub is not None:
                if walk(f.sub):
                    return True
            elif f.kind == 'prim' and desc is top and f.name == name:
                return True
            elif f.kind == 'prim':
                steps.append(('n', PRIMITIVES[f.elem][1]))
            elif f.kind == 'string':
                steps.append(('s', 0))
            else:
                msg = f'{desc.name}: {f.name} ({f.kind}) comes before {name}'
                raise CodecError(msg)
        return False

    top = describe(cls)
    target = next((f for f in top.fields if f.name == name and f.kind == 'prim'), None)
    if target is None or not walk(top):
        msg = f'{top.name} has no number field {name!r}'
        raise CodecError(msg)
    code, size = PRIMITIVES[target.elem]
    fmt = struct.Struct('<' + code)
    u32 = struct.Struct('<I')

    def read(frame: bytes) -> int | float | None:
        if frame[:4] != CDR_LE:
            return None
        off = 0
        try:
            for kind, n in steps:
                if kind == 'n':
                    off += -off % n + n
                else:
                    off += -off % 4
                    off += 4 + u32.unpack_from(frame, 4 + off)[0]
            off += -off % size
            return fmt.unpack_from(frame, 4 + off)[0]
        except struct.error:
            return None
    return read


# ------------------------------------------------------------------------------------------
# Values of message objects (the checked path) and shapes


def _value(f: Field, v: Any) -> Any:
    if f.kind == 'msg':
        assert f.sub is not None
        return values_of(v, f.sub)
    if f.kind == 'prim':
        if f.elem == 'boolean':
            return bool(v)
        return float(v) if f.elem in ('float', 'double') else int(v)
    if f.kind == 'string':
        return str(v)
    if f.elem in BYTE_TYPES:
        return bytes(v) if not isinstance(v, (list, tuple)) else bytes(
            b if isinstance(b, int) else ord(b) for b in v)
    if f.elem == 'boolean':
        return tuple(bool(b) for b in v)
    conv = float if f.elem in ('float', 'double') else int
    return tuple(conv(b) for b in v)


def values_of(msg: Any, desc: Description | None = None) -> tuple[Any, ...]:
    """The values of message object ``msg`` (see the module docstring)."""
    desc = desc or describe(msg.__class__)
    return tuple(_value(f, getattr(msg, f.name)) for f in desc.fields)


def shape_of(desc: Description, values: Sequence[Any]) -> tuple[int, ...]:
    """The shape of ``values`` of type ``desc``: the lengths of its sequences and strings
    (strings in UTF-8 bytes), nested fields included, in walk order."""
    out: list[int] = []
    for f, v in zip(desc.fields, values, strict=True):
        if f.kind == 'msg':
            assert f.sub is not None
            out.extend(shape_of(f.sub, v))
        elif f.kind == 'string':
            out.append(len(v.encode()))
        elif f.kind == 'seq':
            out.append(len(v))
    return tuple(out)


def frame(cls: type, values: Sequence[Any]) -> bytes:
    """The canonical frame of ``values`` of type ``cls`` (any shape)."""
    return codec(cls, shape_of(describe(cls), values)).pack(*values)


def message_of(cls: type, values: Sequence[Any]) -> Any:
    """The message object of ``values`` (for tools and tests)."""
    return _object(describe(cls), values)


def _object(desc: Description, values: Sequence[Any]) -> Any:
    kw: dict[str, Any] = {}
    for f, v in zip(desc.fields, values, strict=True):
        if f.kind == 'msg':
            assert f.sub is not None
            kw[f.name] = _object(f.sub, v)
        elif f.kind in ('array', 'seq') and f.elem in BYTE_TYPES:
            kw[f.name] = list(v) if f.elem != 'char' else [chr(b) for b in v]
        elif f.kind in ('array', 'seq'):
            kw[f.name] = list(v)
        else:
            kw[f.name] = v
    return desc.cls(**kw)


def deserialize(cls: type, wire: bytes) -> tuple[Any, ...] | None:
    """The values of any frame of type ``cls`` through rclpy's deserializer (the checked path);
    None when it is not one."""
    from rclpy.serialization import deserialize_message
    try:
        return values_of(deserialize_message(wire, cls), describe(cls))
    except Exception:  # noqa: BLE001 - any failure of the CDR decoder
        return None


def read(cls: type, wire: bytes, shape: tuple[int, ...] | None = None) -> tuple[Any, ...] | None:
    """The values of frame ``wire`` of type ``cls``: the fast reader of ``shape`` when given
    and it applies, else the checked path; None when ``wire`` is not a frame of ``cls``."""
    if shape is not None:
        got = codec(cls, shape).read(wire)
        if got is not None:
            return got
    return deserialize(cls, bytes(wire))
