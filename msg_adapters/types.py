"""
Message class families used by the builders: rclpy messages or rosbags dataclasses.

Every builder in ``msg_adapters`` takes a ``types`` argument (default: :func:`rclpy_types`) and
creates messages only through it, so one numpy core serves a live node (rclpy classes) and the
replay's output bag (rosbags classes from a typestore, no ROS install needed).

Readers need no such argument: they duck-type on field names, which both families share.
"""

import array
import functools
import importlib

import numpy as np

_NUMPY_DTYPES = {
    'bool': np.bool_,
    'boolean': np.bool_,
    'byte': np.uint8,
    'octet': np.uint8,
    'char': np.uint8,
    'int8': np.int8,
    'uint8': np.uint8,
    'int16': np.int16,
    'uint16': np.uint16,
    'int32': np.int32,
    'uint32': np.uint32,
    'int64': np.int64,
    'uint64': np.uint64,
    'float32': np.float32,
    'float': np.float32,
    'float64': np.float64,
    'double': np.float64,
}
_ARRAY_TYPECODES = {
    'boolean': None,
    'octet': 'B',
    'uint8': 'B',
    'int8': 'b',
    'int16': 'h',
    'uint16': 'H',
    'int32': 'i',
    'uint32': 'I',
    'int64': 'q',
    'uint64': 'Q',
    'float': 'f',
    'double': 'd',
}


def stamp_from_ns(stamp_ns: int) -> tuple[int, int]:
    """``(sec, nanosec)`` of a non-negative time in nanoseconds."""
    stamp_ns = int(stamp_ns)
    if stamp_ns < 0:
        raise ValueError(f'stamp_ns must be non-negative, got {stamp_ns}')
    return stamp_ns // 1_000_000_000, stamp_ns % 1_000_000_000


def ns_from_stamp(stamp) -> int:
    """
    Nanoseconds of a ``builtin_interfaces/Time`` (rclpy or rosbags, ``sec`` / ``nanosec``) or of
    a ROS 1 time (rospy / genpy, ``secs`` / ``nsecs``; rosbags reads ROS 1 times as the former).
    """
    if not hasattr(stamp, 'sec') and hasattr(stamp, 'secs'):
        return int(stamp.secs) * 1_000_000_000 + int(stamp.nsecs)
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def header_stamp_ns(msg) -> int:
    """Nanoseconds of ``msg.header.stamp``."""
    return ns_from_stamp(msg.header.stamp)


class RclpyTypes:
    """Builds rclpy message objects; ``new('sensor_msgs/msg/Image', ...)``."""

    family = 'rclpy'

    def __init__(self):
        self._classes = {}

    def cls(self, msgtype: str):
        """The rclpy class of ``'pkg/msg/Name'``."""
        if msgtype not in self._classes:
            pkg, kind, name = _split_msgtype(msgtype)
            module = importlib.import_module(f'{pkg}.{kind}')
            self._classes[msgtype] = getattr(module, name)
        return self._classes[msgtype]

    def new(self, msgtype: str, **fields):
        """A message with the given fields (numpy arrays are converted per field type)."""
        cls = self.cls(msgtype)
        declared = cls.get_fields_and_field_types()
        for name, value in fields.items():
            if name not in declared:
                raise ValueError(f'{msgtype} has no field {name!r}')
            if isinstance(value, (np.ndarray, bytes, bytearray, memoryview)):
                fields[name] = _rclpy_array_value(declared[name], value)
        return cls(**fields)

    def points(self, xyz: np.ndarray) -> list:
        """``geometry_msgs/Point`` list from ``(N, 3)`` coordinates."""
        point = self.cls('geometry_msgs/msg/Point')
        return [point(x=x, y=y, z=z) for x, y, z in np.asarray(xyz, np.float64).tolist()]

    def colors(self, rgba: np.ndarray) -> list:
        """``std_msgs/ColorRGBA`` list from ``(N, 4)`` values in [0, 1]."""
        color = self.cls('std_msgs/msg/ColorRGBA')
        return [color(r=r, g=g, b=b, a=a) for r, g, b, a in np.asarray(rgba, np.float32).tolist()]


def jazzy_typestore():
    """
    A new rosbags ROS 2 Jazzy typestore with the project's shipped interfaces registered.

    The Jazzy store lacks ``vision_msgs``, ``object_recognition_msgs`` and ``moveit_msgs``; their
    released .msg texts ship in ``revealnet_ros/interfaces`` and are registered here by
    :func:`revealnet_ros.interfaces.register_bag_types` (imported lazily: a light module that
    reads the .msg files and imports nothing of ROS or of this package).
    """
    from rosbags.typesys import get_typestore, Stores

    from revealnet_ros.interfaces import register_bag_types

    return register_bag_types(get_typestore(Stores.ROS2_JAZZY))


class RosbagsTypes:
    """
    Builds rosbags message dataclasses from a typestore.

    Default: :func:`jazzy_typestore` (ROS 2 Jazzy plus the shipped ``vision_msgs``,
    ``object_recognition_msgs``, ``moveit_msgs`` and ``tf2_msgs`` interfaces).
    """

    family = 'rosbags'

    def __init__(self, typestore=None):
        self.typestore = jazzy_typestore() if typestore is None else typestore

    def cls(self, msgtype: str):
        try:
            return self.typestore.types[msgtype]
        except KeyError:
            raise ValueError(f'message type {msgtype!r} is not in the typestore') from None

    def new(self, msgtype: str, **fields):
        """A message with the given fields; missing fields get ROS defaults (0, '', empty)."""
        _, fielddefs = self.typestore.fielddefs[msgtype]
        declared = dict(fielddefs)
        for name in fields:
            if name not in declared:
                raise ValueError(f'{msgtype} has no field {name!r}')
        values = {}
        for name, desc in fielddefs:
            if name in fields:
                values[name] = self._coerce(desc, fields[name])
            else:
                values[name] = self._default(desc)
        return self.cls(msgtype)(**values)

    def points(self, xyz: np.ndarray) -> list:
        point = self.cls('geometry_msgs/msg/Point')
        return [point(x, y, z) for x, y, z in np.asarray(xyz, np.float64).tolist()]

    def colors(self, rgba: np.ndarray) -> list:
        color = self.cls('std_msgs/msg/ColorRGBA')
        return [color(r, g, b, a) for r, g, b, a in np.asarray(rgba, np.float32).tolist()]

    def _default(self, desc):
        kind, rest = desc
        kind = int(kind)
        if kind == 1:  # base type
            base = rest[0]
            if base == 'string':
                return ''
            if base == 'bool':
                return False
            return 0.0 if base.startswith('float') else 0
        if kind == 2:  # nested message
            return self.new(rest)
        sub, length = rest
        if int(sub[0]) == 1 and sub[1][0] != 'string':
            return np.zeros(length if kind == 3 else 0, _NUMPY_DTYPES[sub[1][0]])
        return [self._default(sub) for _ in range(length if kind == 3 else 0)]

    @staticmethod
    def _coerce(desc, value):
        kind, rest = desc
        if int(kind) in (3, 4) and int(rest[0][0]) == 1 and rest[0][1][0] != 'string':
            dtype = _NUMPY_DTYPES[rest[0][1][0]]
            if isinstance(value, (bytes, bytearray, memoryview)):
                return np.frombuffer(value, dtype)
            return np.asarray(value, dtype)
        return value


def _split_msgtype(msgtype: str) -> tuple[str, str, str]:
    parts = msgtype.split('/')
    if len(parts) == 2:
        parts = [parts[0], 'msg', parts[1]]
    if len(parts) != 3 or not all(parts):
        raise ValueError(f"message type must look like 'pkg/msg/Name', got {msgtype!r}")
    return parts[0], parts[1], parts[2]


def _rclpy_array_value(field_type: str, value):
    """Convert a numpy/bytes value to what an rclpy field setter takes without a Python loop."""
    if field_type.startswith('sequence<'):
        base = field_type[len('sequence<') :].split(',')[0].rstrip('>')
        if base in ('uint8', 'octet'):
            return (
                bytes(np.asarray(value, np.uint8).tobytes())
                if isinstance(value, np.ndarray)
                else bytes(value)
            )
        code = _ARRAY_TYPECODES.get(base)
        if code is not None:
            out = array.array(code)
            out.frombytes(np.ascontiguousarray(value, np.dtype(code)).tobytes())
            return out
        return value
    if '[' in field_type:  # fixed-size array: rclpy stores numpy arrays
        base = field_type.split('[')[0]
        return np.asarray(value, _NUMPY_DTYPES.get(base, None))
    return value


@functools.lru_cache(maxsize=1)
def rclpy_types() -> RclpyTypes:
    """The rclpy message family (imports message modules lazily; no ``rclpy.init`` needed)."""
    return RclpyTypes()


@functools.lru_cache(maxsize=1)
def rosbags_types() -> RosbagsTypes:
    """The rosbags family of :func:`jazzy_typestore` (pure Python, no ROS install)."""
    return RosbagsTypes()


def make_header(types, frame_id: str, stamp_ns: int):
    """A ``std_msgs/Header`` of the given family."""
    sec, nanosec = stamp_from_ns(stamp_ns)
    stamp = types.new('builtin_interfaces/msg/Time', sec=sec, nanosec=nanosec)
    return types.new('std_msgs/msg/Header', stamp=stamp, frame_id=str(frame_id))
