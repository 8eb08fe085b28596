"""
Messages serialised to CDR bytes straight from numpy, for the node's large markers.

rclpy needs one Python object per ``geometry_msgs/Point`` and ``std_msgs/ColorRGBA`` of a marker
and converts them holding the GIL: a 20k-triangle mesh marker costs about a second, during which
the node's subscriptions starve. The ``cdr`` family builds the same messages as plain
:class:`CdrMessage` holders whose point and colour lists stay numpy arrays, and
:func:`serialize` writes the bytes rclpy would (CDR little endian with the XCDR1 alignment rules
of Fast DDS, checked byte for byte against ``rclpy.serialization.serialize_message`` in the
tests). ``Publisher.publish`` sends such bytes as they are. Message layouts come from the
``rosbags`` typestore (ROS 2 Jazzy plus the interfaces shipped in ``revealnet_ros/interfaces``:
:func:`msg_adapters.types.jazzy_typestore`), so no ROS install is needed to build them.
"""

from dataclasses import dataclass, field
import functools
import struct

import numpy as np

from msg_adapters.types import RosbagsTypes

_BASE, _NAME, _ARRAY, _SEQUENCE = 1, 2, 3, 4  # rosbags node types of a field
_PRIMITIVES = {  # CDR size and numpy dtype
    'bool': np.dtype(np.bool_),
    'byte': np.dtype(np.uint8),
    'char': np.dtype(np.uint8),
    'int8': np.dtype(np.int8),
    'uint8': np.dtype(np.uint8),
    'int16': np.dtype('<i2'),
    'uint16': np.dtype('<u2'),
    'int32': np.dtype('<i4'),
    'uint32': np.dtype('<u4'),
    'int64': np.dtype('<i8'),
    'uint64': np.dtype('<u8'),
    'float32': np.dtype('<f4'),
    'float64': np.dtype('<f8'),
}
_ENCAPSULATION = b'\x00\x01\x00\x00'  # CDR, little endian
# Non-zero defaults of .msg definitions (the typestore does not keep them).
_DEFAULTS = {('geometry_msgs/msg/Quaternion', 'w'): 1.0}


@dataclass
class CdrMessage:
    """A message of type ``msgtype`` (``'pkg/msg/Name'``); fields not set take ROS defaults."""

    msgtype: str
    fields: dict = field(default_factory=dict)

    def __getattr__(self, name):
        try:
            return self.__dict__['fields'][name]
        except KeyError:
            raise AttributeError(name) from None


class CdrTypes(RosbagsTypes):
    """Message family for ``msg_adapters`` builders whose result goes to :func:`serialize`."""

    family = 'cdr'

    def fielddefs(self, msgtype: str) -> list:
        """``[(name, field description)]`` of ``msgtype`` from the typestore."""
        self.cls(msgtype)  # ValueError naming an unknown type
        return self.typestore.fielddefs[msgtype][1]

    def new(self, msgtype: str, **fields) -> CdrMessage:
        declared = {name for name, _ in self.fielddefs(msgtype)}
        for name in fields:
            if name not in declared:
                raise ValueError(f'{msgtype} has no field {name!r}')
        return CdrMessage(msgtype, fields)

    @staticmethod
    def points(xyz: np.ndarray) -> np.ndarray:
        """``geometry_msgs/Point`` sequence as ``(N, 3)`` float64."""
        return np.ascontiguousarray(np.asarray(xyz, np.float64).reshape(-1, 3))

    @staticmethod
    def colors(rgba: np.ndarray) -> np.ndarray:
        """``std_msgs/ColorRGBA`` sequence as ``(N, 4)`` float32."""
        return np.ascontiguousarray(np.asarray(rgba, np.float32).reshape(-1, 4))


@functools.cache
def cdr_types() -> CdrTypes:
    """The shared CDR family (message layouts of :func:`msg_adapters.types.jazzy_typestore`)."""
    return CdrTypes()


class _Writer:
    """Appends CDR data; ``offset`` counts from the start of the payload (after encapsulation)."""

    def __init__(self):
        self.parts = [_ENCAPSULATION]
        self.offset = 0

    def align(self, size: int) -> None:
        pad = -self.offset % size
        if pad:
            self.parts.append(b'\x00' * pad)
            self.offset += pad

    def raw(self, data: bytes) -> None:
        self.parts.append(data)
        self.offset += len(data)

    def primitive(self, name: str, value) -> None:
        dtype = _PRIMITIVES[name]
        self.align(dtype.itemsize)
        self.raw(np.asarray(value if value is not None else 0, dtype).tobytes())

    def string(self, value) -> None:
        data = (value or '').encode('utf-8')
        self.align(4)
        self.raw(struct.pack('<I', len(data) + 1) + data + b'\x00')

    def getvalue(self) -> bytes:
        return b''.join(self.parts)


def serialize(message: CdrMessage, types: CdrTypes | None = None) -> bytes:
    """The CDR bytes of ``message`` (what ``rclpy.serialization.serialize_message`` gives)."""
    types = cdr_types() if types is None else types
    writer = _Writer()
    _write_message(writer, types, message.msgtype, message)
    return writer.getvalue()


def _write_message(writer: _Writer, types: CdrTypes, msgtype: str, message) -> None:
    values = {} if message is None else message.fields
    for name, desc in types.fielddefs(msgtype):
        value = values.get(name, _DEFAULTS.get((msgtype, name)))
        _write_field(writer, types, desc, value, f'{msgtype}.{name}')


def _write_field(writer: _Writer, types: CdrTypes, desc, value, where: str) -> None:
    kind, rest = int(desc[0]), desc[1]
    if kind == _BASE:
        if rest[0] == 'string':
            writer.string(value)
        else:
            writer.primitive(rest[0], value)
    elif kind == _NAME:
        _write_message(writer, types, rest, value)
    elif kind in (_ARRAY, _SEQUENCE):
        sub, length = rest
        if kind == _SEQUENCE:
            count = 0 if value is None else len(value)
            writer.align(4)
            writer.raw(struct.pack('<I', count))
        else:
            count = length
            if value is None:  # an unset fixed-size array is its default: all elements zero
                sub_kind, sub_rest = int(sub[0]), sub[1]
                if sub_kind == _BASE and sub_rest[0] != 'string':
                    value = np.zeros(length, _PRIMITIVES[sub_rest[0]])
                else:
                    value = [''] * length if sub_kind == _BASE else [None] * length
            elif len(value) != length:
                raise ValueError(f'{where} needs {length} elements, got {len(value)}')
        if count:
            _write_elements(writer, types, sub, value, count, where)
    else:
        raise ValueError(f'{where}: unsupported field kind {kind}')


def _flat_primitive(types: CdrTypes, msgtype: str) -> tuple[str, int] | None:
    """``(primitive, n)`` if ``msgtype`` is n fields of one non-string primitive, else None."""
    fields = types.fielddefs(msgtype)
    names = {desc[1][0] for _, desc in fields if int(desc[0]) == _BASE}
    if len(names) != 1 or len(fields) == 0 or any(int(d[0]) != _BASE for _, d in fields):
        return None
    name = names.pop()
    return (name, len(fields)) if name != 'string' else None


def _write_elements(writer: _Writer, types: CdrTypes, sub, value, count: int, where: str) -> None:
    kind, rest = int(sub[0]), sub[1]
    if kind == _BASE and rest[0] != 'string':
        dtype = _PRIMITIVES[rest[0]]
        if isinstance(value, (bytes, bytearray, memoryview)):
            data = np.frombuffer(value, np.uint8)
            if dtype.itemsize != 1:
                data = data.view(dtype)
        else:
            data = np.asarray(value, dtype)
        writer.align(dtype.itemsize)
        writer.raw(np.ascontiguousarray(data, dtype).tobytes())
        return
    if kind == _NAME and isinstance(value, np.ndarray):
        flat = _flat_primitive(types, rest)
        if flat is None or value.ndim != 2 or value.shape[1] != flat[1]:
            raise ValueError(
                f'{where}: a numpy array needs shape (N, fields) of a message of '
                f'one primitive type, got {value.shape} for {rest}'
            )
        dtype = _PRIMITIVES[flat[0]]
        writer.align(dtype.itemsize)
        writer.raw(np.ascontiguousarray(value, dtype).tobytes())
        return
    for element in value:
        _write_field(writer, types, sub, element, where)
