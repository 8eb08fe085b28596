"""
Damaged bags: reading yields messages or stops with a BagReadError naming the bag, nothing else.

A tiny valid bag (MCAP, MCAP with zstd / lz4 chunks, sqlite3) is written once; each example
truncates it, flips bits, overwrites length fields with random or huge values or damages its
``metadata.yaml``, then reads it the way the replay does (:func:`revealnet_ros.bag_io.open_bag`,
every topic's messages). Property: the read either ends normally or raises ``BagReadError``
(a ValueError) whose message names the bag; never another exception type, never MemoryError or
an allocation far beyond the file's size, never a hang (``pytest.mark.timeout``).

Mutated CDR bytes of every message type the replay reads (``msg_adapters.cdr`` only writes CDR)
are decoded as the replay does: ``typestore.deserialize_cdr`` (the replay counts any Exception
as an undecodable message, so it must raise an ordinary Exception, not MemoryError, and finish
quickly), then the message adapters, which must raise only ValueError.
"""

import glob
import os
import shutil
import struct
import tempfile

from fuzz_helpers import bounded_memory, examples, SCALE
from hypothesis import event, example, given, settings
from hypothesis import strategies as st
import numpy as np
import pytest

from msg_adapters.camera_info import camera_from_info, camera_info_from_intrinsics
from msg_adapters.image import depth_m_from_image, image_from_array, rgb_from_image
from msg_adapters.pose import (
    pose_from_matrix,
    POSE_READERS,
    pose_stamped_from_matrix,
    transform_stamped_from_matrix,
)
from msg_adapters.types import header_stamp_ns, rosbags_types
from revealnet_ros.bag_io import BagReadError, MCAP_MAGIC, open_bag

pytestmark = pytest.mark.timeout(60 * SCALE)  # a hang fails, it does not stall CI

K = np.array([[5.0, 0.0, 2.0], [0.0, 5.0, 1.5], [0.0, 0.0, 1.0]])
FRAMES = 3
HUGE = [0, 1, 2**31 - 1, 2**31, 2**32 - 1, 2**48, 2**62, 2**63 - 1, 2**64 - 1]


def _messages():
    """``[(topic, msgtype, msg)]`` of one small frame of every type the replay reads."""
    types = rosbags_types()
    T = np.eye(4)
    T[:3, 3] = (0.5, -0.25, 1.0)
    out = []
    for i in range(FRAMES):
        t = 1_000 + i
        out += [
            (
                '/info',
                'sensor_msgs/msg/CameraInfo',
                camera_info_from_intrinsics(
                    K, 4, 3, np.zeros(5), frame_id='cam', stamp_ns=t, types=types
                ),
            ),
            (
                '/color',
                'sensor_msgs/msg/Image',
                image_from_array(np.full((3, 4, 3), i, np.uint8), 'rgb8', 'cam', t, types=types),
            ),
            (
                '/depth',
                'sensor_msgs/msg/Image',
                image_from_array(
                    np.full((3, 4), 900 + i, np.uint16), '16UC1', 'cam', t, types=types
                ),
            ),
            (
                '/pose',
                'geometry_msgs/msg/PoseStamped',
                pose_stamped_from_matrix(T, 'map', t, types=types),
            ),
        ]
    return out


def _write_bag(path: str, storage: str) -> None:
    from rosbags.rosbag2 import StoragePlugin, Writer

    store = rosbags_types().typestore
    plugin = StoragePlugin.SQLITE3 if storage == 'sqlite3' else StoragePlugin.MCAP
    writer = Writer(path, version=9, storage_plugin=plugin)
    writer.open()
    connections = {}
    for topic, msgtype, msg in _messages():
        if topic not in connections:
            connections[topic] = writer.add_connection(topic, msgtype, typestore=store)
        writer.write(connections[topic], header_stamp_ns(msg), store.serialize_cdr(msg, msgtype))
    writer.close()


def _records(data: bytes, start: int, end: int):
    """``(position, opcode, body start, body end)`` of the MCAP records in ``data[start:end]``."""
    pos = start
    while pos + 9 <= end:
        opcode, length = data[pos], struct.unpack_from('<Q', data, pos + 1)[0]
        if pos + 9 + length > end:
            return
        yield pos, opcode, pos + 9, pos + 9 + length
        pos += 9 + length


def _mcap_fields(data: bytes) -> list[tuple[int, int]]:
    """``(offset, width)`` of every length, id and size field of an MCAP file's records."""
    fields = []

    def record_fields(pos, opcode, body, end):
        fields.append((pos + 1, 8))  # record length
        if opcode in (0x03, 0x04):  # schema / channel: u16 ids, then u32-prefixed strings
            fields.append((body, 2))
            at = body + (2 if opcode == 0x03 else 4)
            if opcode == 0x04:
                fields.append((body + 2, 2))
            for _ in range(3):
                if at + 4 > end:
                    break
                fields.append((at, 4))
                at += 4 + struct.unpack_from('<I', data, at)[0]
        elif opcode == 0x05:  # message: channel id, sequence
            fields.extend([(body, 2), (body + 2, 4)])
        elif opcode == 0x06:  # chunk: uncompressed size, crc, compression, records length
            fields.extend([(body + 16, 8), (body + 24, 4), (body + 28, 4)])
            n = struct.unpack_from('<I', data, body + 28)[0]
            records = body + 32 + n
            fields.append((records, 8))
            if n == 0:
                for inner in _records(data, records + 8, end):
                    record_fields(*inner)

    for record in _records(data, len(MCAP_MAGIC), len(data)):
        record_fields(*record)
    return fields


def _compressed_copy(src: str, dst: str, compression: str) -> None:
    """``src`` (uncompressed chunks) with its chunks compressed, as a bare ``.mcap`` file."""
    data = open(src, 'rb').read()
    out = bytearray(data[: len(MCAP_MAGIC)])
    for pos, opcode, body, end in _records(data, len(MCAP_MAGIC), len(data)):
        if opcode == 0x02:  # footer: the summary before it stays, only an index
            break
        if opcode != 0x06:
            out += data[pos:end]
            continue
        start, stop, size, crc = struct.unpack_from('<QQQI', data, body)
        records = data[body + 40 : end]
        if compression == 'zstd':
            from backports import zstd

            packed = zstd.compress(records)
        else:
            import lz4.frame

            packed = lz4.frame.compress(records)
        name = compression.encode()
        chunk = struct.pack('<QQQI', start, stop, size, crc) + struct.pack('<I', len(name))
        chunk += name + struct.pack('<Q', len(packed)) + packed
        out += bytes([0x06]) + struct.pack('<Q', len(chunk)) + chunk
    with open(dst, 'wb') as f:
        f.write(out)


def _payload_fields(data: bytes, payloads) -> list[tuple[int, int]]:
    """``(offset, 1)`` of the bytes just before each payload: the rows' headers in sqlite."""
    fields = []
    for payload in payloads:
        at = data.find(payload)
        while at >= 0:
            fields += [(i, 1) for i in range(max(at - 24, 0), at)]
            at = data.find(payload, at + 1)
    return fields


class Pristine:
    """One valid bag of a storage kind, its storage bytes and the fields worth damaging."""

    def __init__(self, root: str, kind: str):
        self.kind = kind
        self.folder = os.path.join(root, kind)
        if kind in ('zstd', 'lz4'):
            os.makedirs(self.folder)
            source = glob.glob(os.path.join(root, 'mcap', '*.mcap'))[0]
            _compressed_copy(source, os.path.join(self.folder, 'bag_0.mcap'), kind)
        else:
            _write_bag(self.folder, kind)
        self.storage_name = [n for n in os.listdir(self.folder) if n.endswith(('.mcap', '.db3'))][
            0
        ]
        with open(os.path.join(self.folder, self.storage_name), 'rb') as f:
            self.data = f.read()
        metadata = os.path.join(self.folder, 'metadata.yaml')
        self.metadata_size = os.path.getsize(metadata) if os.path.exists(metadata) else 0
        store = rosbags_types().typestore
        payloads = [store.serialize_cdr(m, t) for _, t, m in _messages()]
        if kind == 'sqlite3':
            self.fields = [(16, 2), (28, 4), (56, 4)] + [(100 + i, 1) for i in range(12)]
            topics = [t.encode() for t in ('/info', '/color', '/depth', '/pose')]
            self.fields += _payload_fields(self.data, payloads[:4] + topics)
            self.endian = '>'
        else:
            self.fields = _mcap_fields(self.data)
            self.endian = '<'
        self.count = len(payloads)


@pytest.fixture(scope='module')
def pristine(tmp_path_factory):
    root = str(tmp_path_factory.mktemp('pristine'))
    bags = {}
    for kind in ('mcap', 'sqlite3', 'zstd', 'lz4'):
        bags[kind] = Pristine(root, kind)
    return bags


def _mutations(data_size: int, fields: list):
    """Damage to a file of ``data_size`` bytes: a list of (what, where, value) steps."""
    flip = st.tuples(
        st.just('flip'), st.integers(0, data_size - 1), st.integers(0, 7).map(lambda b: 1 << b)
    )
    overwrite = st.tuples(
        st.just('field'),
        st.sampled_from(fields),
        st.one_of(st.sampled_from(HUGE), st.integers(0, 2**64 - 1), st.integers(0, 300)),
    )
    garbage = st.tuples(
        st.just('bytes'), st.integers(0, data_size - 1), st.binary(min_size=1, max_size=16)
    )
    truncate = st.tuples(st.just('truncate'), st.integers(0, data_size - 1), st.none())
    step = st.one_of(overwrite, overwrite, flip, garbage, truncate)
    return st.lists(step, min_size=1, max_size=4)


def _apply(data: bytes, steps, endian: str) -> bytes:
    out = bytearray(data)
    for what, where, value in steps:
        if what == 'flip' and where < len(out):
            out[where] ^= value
        elif what == 'field':
            offset, width = where
            if offset + width <= len(out):
                raw = (value % 2 ** (8 * width)).to_bytes(
                    width, 'little' if endian == '<' else 'big'
                )
                out[offset : offset + width] = raw
        elif what == 'bytes':
            out[where : where + len(value)] = value
        elif what == 'truncate':
            del out[where:]
    return bytes(out)


def _read_all(path: str, folder: str, note=event) -> int:
    """Read every message of ``path`` as the replay does; the number read."""
    read = 0
    try:
        with bounded_memory():
            source = open_bag(path)
            try:
                assert source.method in ('rosbags', 'mcap scan', 'sqlite3 scan')
                for topic in source.topics:
                    assert isinstance(topic.name, str) and isinstance(topic.msgtype, str)
                    assert topic.count is None or isinstance(topic.count, int)
                names = [t.name for t in source.topics]
                for topic, stamp, raw in source.messages(names):
                    assert topic in names
                    assert isinstance(stamp, int) and isinstance(raw, bytes)
                    read += 1
            finally:
                source.close()
    except BagReadError as err:
        assert folder in str(err), f'{err} does not name the bag'
        note(f'BagReadError after {min(read, 1)}+ messages')
        return read
    note(f'read to the end ({source.method})')
    return read


def _fuzz_bag(pristine: Pristine, steps, target: str, bare: bool) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        folder = os.path.join(tmp, f'{pristine.kind}_bag')
        shutil.copytree(pristine.folder, folder)
        storage = os.path.join(folder, pristine.storage_name)
        metadata = os.path.join(folder, 'metadata.yaml')
        if target == 'storage':
            with open(storage, 'wb') as f:
                f.write(_apply(pristine.data, steps, pristine.endian))
        elif target == 'metadata' and os.path.exists(metadata):
            with open(metadata, 'rb') as f:
                text = f.read()
            with open(metadata, 'wb') as f:
                f.write(_apply(text, steps, '<'))
        elif os.path.exists(metadata):  # a recorder killed before writing it
            os.remove(metadata)
        read = _read_all(storage if bare else folder, folder)
        assert read <= len(pristine.data) // 9  # at most one message per (9-byte) record


def _damage_of(bag: Pristine, target: str):
    if target == 'metadata':  # YAML text: no binary fields, bytes anywhere
        return _mutations(max(bag.metadata_size, 1), [(0, 1)])
    return _mutations(len(bag.data), bag.fields)


@st.composite
def damage(draw, kinds):
    kind = draw(st.sampled_from(kinds))
    target = draw(st.sampled_from(['storage', 'storage', 'storage', 'metadata', 'no metadata']))
    return kind, target, draw(st.booleans()), draw(st.data())


@settings(max_examples=examples(400))
@given(case=damage(['mcap', 'zstd', 'lz4']))
def test_fuzz_mcap_bags(pristine, case):
    kind, target, bare, data = case
    bag = pristine[kind]
    _fuzz_bag(bag, data.draw(_damage_of(bag, target)), target, bare)


@settings(max_examples=examples(250))
@given(case=damage(['sqlite3']))
def test_fuzz_sqlite_bags(pristine, case):
    kind, target, bare, data = case
    bag = pristine[kind]
    _fuzz_bag(bag, data.draw(_damage_of(bag, target)), target, bare)


READERS = {
    'sensor_msgs/msg/CameraInfo': [camera_from_info],
    'sensor_msgs/msg/Image': [rgb_from_image, depth_m_from_image],
    **{t: [reader] for t, reader in POSE_READERS.items()},
}


def _cdr_samples():
    types = rosbags_types()
    T = np.eye(4)
    samples = [(t, m) for _, t, m in _messages()[:4]]
    samples += [
        (
            'geometry_msgs/msg/TransformStamped',
            transform_stamped_from_matrix(T, 'map', 'c', 5, types),
        ),
        (
            'nav_msgs/msg/Odometry',
            types.new(
                'nav_msgs/msg/Odometry',
                pose=types.new(
                    'geometry_msgs/msg/PoseWithCovariance', pose=pose_from_matrix(T, types)
                ),
            ),
        ),
        (
            'sensor_msgs/msg/Image',
            image_from_array(np.zeros((2, 3), np.float32), '32FC1', types=types),
        ),
    ]
    store = types.typestore
    return [(t, store.serialize_cdr(m, t)) for t, m in samples]


CDR_SAMPLES = _cdr_samples()


@st.composite
def cdr_bytes(draw):
    """Serialised messages with damage, or plain random bytes."""
    msgtype, raw = draw(st.sampled_from(CDR_SAMPLES))
    if draw(st.integers(0, 5)) == 0:
        return msgtype, draw(st.binary(max_size=400))
    # every 4-byte aligned word may be a sequence or string length
    fields = [(4 + i, 4) for i in range(0, len(raw) - 8, 4)]
    steps = draw(_mutations(len(raw), fields))
    return msgtype, _apply(raw, steps, '<')


@settings(max_examples=examples(600))
@given(cdr_bytes())
@example(('sensor_msgs/msg/Image', b'\x00\x01\x00\x00' + b'\xff' * 40))
def test_fuzz_cdr_then_adapters(case):
    msgtype, raw = case
    store = rosbags_types().typestore
    with bounded_memory():
        try:
            msg = store.deserialize_cdr(raw, msgtype)
        except MemoryError:
            raise
        except Exception as err:  # the replay counts it as an undecodable message
            event(f'deserialize: {type(err).__name__}')
            return
        event('deserialized')
        header_stamp_ns(msg)
        for reader in READERS[msgtype]:
            try:
                reader(msg)
            except ValueError as err:
                assert str(err)
                event(f'{reader.__name__}: ValueError')
            else:
                event(f'{reader.__name__}: read')


def test_pristine_bags_read_completely(pristine):
    for kind, bag in pristine.items():
        assert _read_all(bag.folder, bag.folder, print) == bag.count, kind
        storage = os.path.join(bag.folder, bag.storage_name)
        assert _read_all(storage, bag.folder, print) == bag.count, kind


# Bugs the fuzz tests found: each escaped open_bag / messages as another exception type, or
# allocated what a damaged field said.


def _mcap_file(path, *records) -> str:
    data = MCAP_MAGIC + b''.join(
        bytes([opcode]) + struct.pack('<Q', len(body)) + body for opcode, body in records
    )
    with open(path, 'wb') as f:
        f.write(data)
    return str(path)


def _read_everything(path):
    source = open_bag(path)
    try:
        return list(source.messages([t.name for t in source.topics]))
    finally:
        source.close()


@pytest.mark.parametrize(
    'records, match',
    [
        ([(0x04, b'\x01')], 'damaged record 0x04'),  # struct.error: a channel too short
        ([(0x03, b'\x01\x00')], 'damaged record 0x03'),  # a schema without its name
        ([(0x05, b'\x01\x00\x00')], 'damaged record 0x05'),  # a message without its times
        # UnicodeDecodeError: a topic name that is not UTF-8
        ([(0x04, struct.pack('<HHI', 1, 1, 2) + b'\xff\xfe')], 'damaged record 0x04'),
        # a string length past the end of the record (was read short, silently)
        ([(0x04, struct.pack('<HHI', 1, 1, 99) + b'/x')], 'runs past its record'),
    ],
)
def test_regression_mcap_scan_damaged_records(tmp_path, records, match):
    path = _mcap_file(tmp_path / 'bag.mcap', *records)
    with pytest.raises(BagReadError, match=f'bag.mcap: .*{match}'):
        _read_everything(path)


def test_regression_rosbags_damage_while_iterating(pristine, tmp_path):
    """rosbags' ReaderError (chunk CRC mismatch) escaped the rosbags source's iteration."""
    bag = pristine['mcap']
    folder = str(tmp_path / 'bag')
    shutil.copytree(bag.folder, folder)
    chunk = next(r for r in _records(bag.data, len(MCAP_MAGIC), len(bag.data)) if r[1] == 0x06)
    damaged = bytearray(bag.data)
    damaged[chunk[2] + 24 : chunk[2] + 28] = struct.pack('<I', 1)  # the chunk's CRC
    with open(os.path.join(folder, bag.storage_name), 'wb') as f:
        f.write(damaged)
    assert open_bag(folder).method == 'rosbags'
    with pytest.raises(BagReadError, match=f'{folder}: ReaderError: Chunk checksum mismatch'):
        _read_everything(folder)


def _sqlite_copy(pristine, tmp_path, sql=None, header=None) -> tuple[str, str]:
    import sqlite3

    bag = pristine['sqlite3']
    folder = str(tmp_path / 'bag')
    shutil.copytree(bag.folder, folder)
    storage = os.path.join(folder, bag.storage_name)
    if sql:
        conn = sqlite3.connect(storage)
        conn.execute(sql)
        conn.commit()
        conn.close()
    if header:
        offset, raw = header
        with open(storage, 'r+b') as f:
            f.seek(offset)
            f.write(raw)
    return folder, storage


def test_regression_sqlite_page_size_zero(pristine, tmp_path):
    """ZeroDivisionError in the repair of a file whose header says page size 0."""
    _, storage = _sqlite_copy(pristine, tmp_path, header=(16, b'\x00\x00'))
    with pytest.raises(BagReadError, match='sqlite3.db3: .*bad sqlite3 page size 0'):
        _read_everything(storage)


def test_regression_sqlite_text_that_is_not_utf8(pristine, tmp_path):
    """UnicodeDecodeError from sqlite3 reading a damaged topic name."""
    sql = "UPDATE topics SET name = CAST(X'2fff' AS TEXT) WHERE id = 1"
    folder, storage = _sqlite_copy(pristine, tmp_path, sql=sql)
    source = open_bag(storage)
    assert '/\ufffd' in [t.name for t in source.topics]
    assert len(_read_everything(storage)) == pristine['sqlite3'].count
    # the same damage as a byte in the file: sqlite3 raised UnicodeDecodeError then
    data = pristine['sqlite3'].data
    at = data.find(b'/infosensor_msgs/msg/CameraInfo') + 8  # the topics row
    with open(storage, 'wb') as f:
        f.write(data[:at] + b'\x80' + data[at + 1 :])
    assert 'sen\ufffdor_msgs/msg/CameraInfo' in [t.msgtype for t in open_bag(storage).topics]


def test_regression_sqlite_topic_row_of_another_type(pristine, tmp_path):
    """A topic row whose name is a blob became a BagTopic with a bytes name."""
    sql = "UPDATE topics SET name = X'2f78' WHERE id = 1"
    _, storage = _sqlite_copy(pristine, tmp_path, sql=sql)
    assert all(isinstance(t.name, str) for t in open_bag(storage).topics)
    assert len(_read_everything(storage)) == pristine['sqlite3'].count - FRAMES


@pytest.mark.parametrize('bare', [True, False])
def test_regression_sqlite_integer_data_is_not_allocated(pristine, tmp_path, bare):
    """``bytes(data)`` of a row whose data is the integer 2**33 allocated 8 GiB."""
    sql = f'UPDATE messages SET data = {2**33} WHERE id = 2'
    folder, storage = _sqlite_copy(pristine, tmp_path, sql=sql)
    with bounded_memory(), pytest.raises(BagReadError, match='damaged message'):
        _read_everything(storage if bare else folder)


def test_regression_sqlite_error_message_that_is_not_utf8(pristine, tmp_path):
    """sqlite3 raised UnicodeDecodeError for a damaged schema entry it names in its message."""
    _, storage = _sqlite_copy(pristine, tmp_path)
    data = pristine['sqlite3'].data
    at = data.find(b'tabletopicstopics') + 1  # the sqlite_master row of the topics table
    with open(storage, 'wb') as f:
        f.write(data[:at] + b'\x00\x00\x00\x00\x80' + data[at + 5 :])
    with pytest.raises(BagReadError, match='sqlite3.db3: not a readable rosbag2 sqlite3 file'):
        _read_everything(storage)
