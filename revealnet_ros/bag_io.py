"""
Reading bags without ROS, tolerant of damaged files: rosbag2 (MCAP or sqlite3) and ROS 1 ``.bag``.

:func:`open_bag` uses ``rosbags.rosbag2.Reader`` on a bag folder with ``metadata.yaml``. When that
fails (no ``metadata.yaml`` because the recorder was killed, a truncated MCAP without footer, a
bare ``.mcap`` / ``.db3`` file) it falls back to scanning the storage files record by record, so
every message before the damage is still delivered. Damage met while iterating stops the
iteration with :class:`BagReadError`; the caller keeps what it has.

A ROS 1 bag (a ``#ROSBAG V2.0`` file) is read with ``rosbags.rosbag1.Reader``; one it cannot
open (no index: the recorder was killed; a truncated file) is scanned record by record the same
way (uncompressed, bz2 and lz4 chunks; a truncated uncompressed chunk still yields its complete
messages). Its message types come from the ROS 1 Noetic typestore when the connection's MD5 sum
matches, else from the connection's own definition (``message_definition``); a type with neither
is listed in ``type_errors``.

Every source has ``deserialize(raw, msgtype)``: CDR (ROS 2 Jazzy types) for rosbag2 sources, the
ROS 1 serialisation for ROS 1 bags; ROS 1 messages keep their field names (``header.seq``,
CameraInfo ``K`` / ``D``; stamps are read as ``sec`` / ``nanosec`` like ROS 2's).
"""

import bz2
from dataclasses import dataclass
import functools
import glob
import os
import shutil
import sqlite3
import struct
import tempfile

MCAP_MAGIC = b'\x89MCAP0\r\n'
ROS1_MAGIC = b'#ROSBAG V2.0\n'
MAX_CHUNK_BYTES = 2**31  # a larger uncompressed chunk is damage (recorders write a few MB)


class BagReadError(ValueError):
    """A bag could not be opened or read further; the message names the file."""


@dataclass
class BagTopic:
    name: str
    msgtype: str
    count: int | None  # None when unknown (scanned storage)


@functools.lru_cache(maxsize=1)
def _jazzy_typestore():
    from rosbags.typesys import get_typestore, Stores

    return get_typestore(Stores.ROS2_JAZZY)


class _CdrSource:
    """rosbag2 sources: CDR messages of the ROS 2 Jazzy types."""

    type_errors: dict = {}  # topic -> why its messages cannot be deserialised (none known here)

    @staticmethod
    def deserialize(raw, msgtype: str):
        """The message of CDR bytes ``raw`` (a rosbags dataclass)."""
        return _jazzy_typestore().deserialize_cdr(raw, msgtype)


def _reader_messages(reader, path: str, topic_names):
    """
    ``(topic, timestamp_ns, raw bytes)`` of ``topic_names`` from a rosbags ``Reader`` (rosbag2
    or rosbag1), in time order; its errors, and damaged rows, as :class:`BagReadError`.
    """
    wanted = set(topic_names)
    connections = [c for c in reader.connections if c.topic in wanted]
    if not connections:  # rosbags reads every connection for an empty list
        return
    messages = reader.messages(connections=connections)
    while True:
        try:
            connection, timestamp, raw = next(messages)
        except StopIteration:
            return
        except Exception as err:  # noqa: BLE001 - rosbags raises several types for damage
            raise BagReadError(f'{path}: {type(err).__name__}: {err}') from err
        if not (isinstance(timestamp, int) and isinstance(raw, bytes)):  # a damaged row
            raise BagReadError(
                f'{path}: damaged message on {connection.topic}: timestamp '
                f'{type(timestamp).__name__}, data {type(raw).__name__}'
            )
        yield connection.topic, timestamp, raw


class _RosbagsSource(_CdrSource):
    """A bag folder read with ``rosbags.rosbag2.Reader``."""

    def __init__(self, path: str):
        from rosbags.rosbag2 import Reader

        self.path = path
        self.method = 'rosbags'
        self._reader = Reader(path)
        self._reader.open()
        self.topics = [BagTopic(c.topic, c.msgtype, c.msgcount) for c in self._reader.connections]

    def messages(self, topic_names):
        """``(topic, timestamp_ns, raw CDR bytes)`` in bag time order."""
        return _reader_messages(self._reader, self.path, topic_names)

    def close(self) -> None:
        self._reader.close()


def _read_exact(f, size: int, path: str, what: str) -> bytes:
    data = f.read(size)
    if len(data) != size:
        raise BagReadError(
            f'{path}: truncated inside {what} (wanted {size} bytes, got {len(data)})'
        )
    return data


def _string(buf: memoryview, pos: int) -> tuple[str, int]:
    (n,) = struct.unpack_from('<I', buf, pos)
    if pos + 4 + n > len(buf):
        raise struct.error(f'a string of {n} bytes at {pos} runs past its record')
    return bytes(buf[pos + 4 : pos + 4 + n]).decode(), pos + 4 + n


def _schema(body: memoryview) -> tuple[int, str]:
    """``(schema id, message type)`` of a schema record."""
    (sid,) = struct.unpack_from('<H', body, 0)
    return sid, _string(body, 2)[0]


def _channel(body: memoryview) -> tuple[int, int, str]:
    """``(channel id, schema id, topic)`` of a channel record."""
    cid, sid = struct.unpack_from('<HH', body, 0)
    return cid, sid, _string(body, 4)[0]


def _parsed(parse, body: memoryview, path: str, opcode: int):
    """``parse(body)``; a record too short for its fields or with bad UTF-8 is damage."""
    try:
        return parse(body)
    except (struct.error, UnicodeDecodeError) as err:
        raise BagReadError(f'{path}: damaged record 0x{opcode:02x} ({err})') from err


def _chunk_records(data: memoryview, path: str, truncated: bool):
    """Records inside a chunk's (uncompressed) records section; stops at a partial record."""
    pos = 0
    while pos < len(data):
        if pos + 9 > len(data):
            break
        opcode, length = data[pos], struct.unpack_from('<Q', data, pos + 1)[0]
        if pos + 9 + length > len(data):
            break
        yield opcode, data[pos + 9 : pos + 9 + length]
        pos += 9 + length
    if pos < len(data) or truncated:
        raise BagReadError(f'{path}: truncated inside a chunk (its complete records were read)')


def _mcap_records(path: str):
    """
    Yield ``(opcode, body)`` of every top-level and chunked record, stopping at the footer.

    A truncated uncompressed chunk still yields the complete records it holds before the
    :class:`BagReadError`.
    """
    with open(path, 'rb') as f:
        if f.read(8) != MCAP_MAGIC:
            raise BagReadError(f'{path}: not an MCAP file (bad magic)')
        file_size = os.fstat(f.fileno()).st_size
        while True:
            at = f.tell()
            head = f.read(9)
            if not head:
                return
            if len(head) < 9:
                raise BagReadError(f'{path}: truncated record header at byte {at}')
            opcode, length = head[0], struct.unpack('<Q', head[1:])[0]
            if opcode == 0x02:  # footer: the summary section is only an index
                return
            # A length past the end of the file is damage, not an allocation request.
            body = f.read(min(length, file_size - f.tell()))
            truncated = len(body) < length
            if opcode != 0x06:
                if truncated:
                    raise BagReadError(
                        f'{path}: truncated inside record 0x{opcode:02x} at '
                        f'byte {at} (wanted {length} bytes, got {len(body)})'
                    )
                yield opcode, memoryview(body)
                continue
            # chunk: start u64, end u64, size u64, crc u32, compression str, records (u64 len)
            buf = memoryview(body)
            try:
                size, crc = struct.unpack_from('<QI', buf, 16)
                compression, pos = _string(buf, 28)
                (n,) = struct.unpack_from('<Q', buf, pos)
            except (struct.error, UnicodeDecodeError):
                raise BagReadError(f'{path}: damaged chunk header at byte {at}') from None
            data = buf[pos + 8 : pos + 8 + n]
            if compression:
                if truncated:
                    raise BagReadError(f'{path}: truncated {compression} chunk at byte {at}')
                if size > MAX_CHUNK_BYTES:
                    raise BagReadError(
                        f'{path}: chunk at byte {at} claims {size} uncompressed bytes, above '
                        f'{MAX_CHUNK_BYTES}'
                    )
                from rosbags.rosbag2.storage_mcap import decompress

                try:
                    data = memoryview(decompress(bytes(data), compression, size, crc))
                except Exception as err:
                    raise BagReadError(f'{path}: bad chunk at byte {at}: {err}') from err
            yield from _chunk_records(data, path, truncated)


class _McapScanSource(_CdrSource):
    """MCAP files read record by record (no index, no footer needed)."""

    def __init__(self, files: list[str], path: str):
        self.path = path
        self.files = files
        self.method = 'mcap scan'
        self._channels = {}  # (file, channel id) -> (topic, msgtype)
        schemas = {}
        topics = {}
        for name in files:  # channels usually come first: stop at the first message record
            try:
                for opcode, body in _mcap_records(name):
                    if opcode == 0x03:
                        sid, msgtype = _parsed(_schema, body, name, opcode)
                        schemas[(name, sid)] = msgtype
                    elif opcode == 0x04:
                        cid, sid, topic = _parsed(_channel, body, name, opcode)
                        msgtype = schemas.get((name, sid), '')
                        self._channels[(name, cid)] = (topic, msgtype)
                        topics.setdefault(topic, BagTopic(topic, msgtype, None))
            except BagReadError:
                pass  # reported when the messages are read
        self.topics = list(topics.values())

    def messages(self, topic_names):
        wanted = set(topic_names)
        for name in self.files:
            schemas = {}
            for opcode, body in _mcap_records(name):
                if opcode == 0x03:
                    sid, msgtype = _parsed(_schema, body, name, opcode)
                    schemas[sid] = msgtype
                elif opcode == 0x04:
                    cid, sid, topic = _parsed(_channel, body, name, opcode)
                    self._channels[(name, cid)] = (topic, schemas.get(sid, ''))
                elif opcode == 0x05:
                    cid, _, log_time = _parsed(
                        lambda b: struct.unpack_from('<HIQ', b, 0), body, name, opcode
                    )
                    topic = self._channels.get((name, cid), (None,))[0]
                    if topic in wanted:
                        yield topic, log_time, bytes(body[22:])

    def close(self) -> None:
        pass


def _readable_sqlite_copy(path: str, folder: str) -> str:
    """
    Copy of a truncated sqlite3 file that sqlite opens: whole pages only and the header's page
    count set to them, so rows on the pages that survived can be read.
    """
    with open(path, 'rb') as f:
        data = bytearray(f.read())
    if len(data) < 100 or not data.startswith(b'SQLite format 3'):
        raise BagReadError(f'{path}: not an sqlite3 file')
    page_size = int.from_bytes(data[16:18], 'big')
    page_size = 65536 if page_size == 1 else page_size
    if page_size < 512 or page_size & (page_size - 1):  # a power of two, 512 to 65536
        raise BagReadError(f'{path}: bad sqlite3 page size {page_size}')
    pages = len(data) // page_size
    if pages < 1:
        raise BagReadError(f'{path}: truncated inside the first page')
    data = data[: pages * page_size]
    data[28:32] = struct.pack('>I', pages)
    copy = os.path.join(folder, os.path.basename(path))
    with open(copy, 'wb') as f:
        f.write(data)
    return copy


# sqlite3 reports damage as DatabaseError, or as UnicodeDecodeError where its message (naming a
# damaged schema entry) is not UTF-8.
_SQLITE_DAMAGE = (sqlite3.DatabaseError, UnicodeDecodeError)


class _SqliteScanSource(_CdrSource):
    """rosbag2 sqlite3 files read row by row (no metadata.yaml needed, truncation tolerated)."""

    def __init__(self, files: list[str], path: str):
        self.path = path
        self.method = 'sqlite3 scan'
        self._tmp = None
        self.files = []
        self.repaired = []
        topics = {}
        self._ids = {}
        for name in files:
            try:
                rows = self._topics(name)
            except _SQLITE_DAMAGE as err:
                if self._tmp is None:
                    self._tmp = tempfile.mkdtemp(prefix='revealnet_bag_')
                try:
                    copy = _readable_sqlite_copy(name, self._tmp)
                    rows = self._topics(copy)
                except (*_SQLITE_DAMAGE, BagReadError) as err2:
                    self.close()
                    raise BagReadError(
                        f'{name}: not a readable rosbag2 sqlite3 file: {err} ({err2})'
                    ) from err
                self.repaired.append(name)
                name = copy
            self.files.append(name)
            for tid, topic, msgtype in rows:
                if not (isinstance(topic, str) and isinstance(msgtype, str)):
                    continue  # a damaged row of the topics table
                self._ids[(name, tid)] = topic
                topics.setdefault(topic, BagTopic(topic, msgtype, None))
        self.topics = list(topics.values())

    @staticmethod
    def _connect(name: str) -> sqlite3.Connection:
        conn = sqlite3.connect(f'file:{name}?mode=ro', uri=True)
        # damaged text is not UTF-8: decoding it must not raise outside the damage handling
        conn.text_factory = lambda raw: raw.decode('utf-8', 'replace')
        return conn

    @staticmethod
    def _topics(name: str) -> list:
        conn = _SqliteScanSource._connect(name)
        try:
            return conn.execute('SELECT id, name, type FROM topics').fetchall()
        finally:
            conn.close()

    def messages(self, topic_names):
        wanted = set(topic_names)
        for name in self.files:
            conn = self._connect(name)
            try:
                rows = conn.execute('SELECT topic_id, timestamp, data FROM messages')
                for tid, timestamp, data in rows:
                    topic = self._ids.get((name, tid))
                    if topic not in wanted:
                        continue
                    if not (isinstance(timestamp, int) and isinstance(data, bytes)):
                        # a damaged row; bytes(an int) would allocate that many bytes
                        raise sqlite3.DatabaseError(
                            f'damaged messages row: timestamp {type(timestamp).__name__}, '
                            f'data {type(data).__name__}'
                        )
                    yield topic, timestamp, data
            except _SQLITE_DAMAGE as err:
                original = self.repaired[0] if self.repaired else name
                raise BagReadError(f'{original}: {err}') from err
            finally:
                conn.close()

    def close(self) -> None:
        if self._tmp is not None:
            shutil.rmtree(self._tmp, ignore_errors=True)
            self._tmp = None


# --- ROS 1 bags ---------------------------------------------------------------------------------

ROS1_MSGDATA, ROS1_CHUNK, ROS1_CONNECTION = 0x02, 0x05, 0x07


class _Ros1Types:
    """
    Deserialisers of a ROS 1 bag's message types: the ROS 1 Noetic typestore where a
    connection's MD5 sum matches its type there, else a typestore built from the connection's
    ``message_definition``. Types with neither are kept in ``errors`` (msgtype -> reason).
    """

    def __init__(self):
        from rosbags.typesys import get_typestore, Stores

        self._noetic = get_typestore(Stores.ROS1_NOETIC)
        self._stores = {}  # msgtype -> typestore
        self.errors = {}  # msgtype -> why it cannot be deserialised

    def add(self, msgtype: str, msgdef: str, md5sum: str) -> None:
        """Learn ``msgtype`` from one connection (the first usable definition wins)."""
        from rosbags.typesys import get_types_from_msg, get_typestore, Stores

        if msgtype in self._stores:
            return
        if msgtype in self._noetic.fielddefs:
            try:
                known = self._noetic.generate_msgdef(msgtype)[1]
            except Exception:  # noqa: BLE001 - a store type that cannot be hashed: use the bag's
                known = None
            if known is not None and md5sum in (known, '*', ''):
                self._stores[msgtype] = self._noetic
                self.errors.pop(msgtype, None)
                return
        try:
            if not msgdef.strip():
                raise ValueError('the connection carries no message_definition')
            store = get_typestore(Stores.EMPTY)
            store.register(get_types_from_msg(msgdef, msgtype))
            store.get_msgdef(msgtype)  # generates the deserialiser: fails on unknown sub-types
        except Exception as err:  # noqa: BLE001 - rosbags raises several types for bad text
            reason = f'{type(err).__name__}: {err}'.strip()
            if msgtype in self._noetic.fielddefs:
                reason += f' (and its MD5 sum {md5sum} is not the ROS 1 Noetic one)'
            self.errors.setdefault(msgtype, reason)
            return
        self._stores[msgtype] = store
        self.errors.pop(msgtype, None)

    def deserialize(self, raw, msgtype: str):
        store = self._stores.get(msgtype)
        if store is None:
            raise ValueError(
                f'no usable definition of {msgtype}: {self.errors.get(msgtype, "never seen")}'
            )
        return store.deserialize_ros1(raw, msgtype)


def _ros1_fields(buf, path: str, at: int) -> dict[str, bytes]:
    """The ``name=value`` fields of a ROS 1 record header."""
    fields = {}
    pos, n = 0, len(buf)
    while pos < n:
        if pos + 4 > n:
            raise BagReadError(f'{path}: damaged record header at byte {at}')
        (size,) = struct.unpack_from('<I', buf, pos)
        pos += 4
        if pos + size > n:
            raise BagReadError(f'{path}: damaged record header field at byte {at}')
        name, sep, value = bytes(buf[pos : pos + size]).partition(b'=')
        if not sep:
            raise BagReadError(f'{path}: record header field without "=" at byte {at}')
        fields[name.decode('ascii', 'replace')] = value
        pos += size
    return fields


def _ros1_int(fields: dict, name: str, fmt: str, path: str, at: int) -> int:
    value = fields.get(name)
    if value is None or len(value) != struct.calcsize('<' + fmt):
        raise BagReadError(f'{path}: record at byte {at} lacks a valid {name!r} field')
    return struct.unpack('<' + fmt, value)[0]


def _ros1_chunk_records(data, path: str, truncated: bool, at: int):
    """``(fields, body)`` of the records inside a chunk; stops at a partial record."""
    pos, n = 0, len(data)
    while pos + 4 <= n:
        (hlen,) = struct.unpack_from('<I', data, pos)
        if pos + 4 + hlen + 4 > n:
            break
        fields = _ros1_fields(data[pos + 4 : pos + 4 + hlen], path, at)
        (dlen,) = struct.unpack_from('<I', data, pos + 4 + hlen)
        start = pos + 8 + hlen
        if start + dlen > n:
            break
        yield fields, data[start : start + dlen]
        pos = start + dlen
    if pos < n or truncated:
        raise BagReadError(
            f'{path}: truncated inside the chunk at byte {at} (its complete records were read)'
        )


def _ros1_decompress(data: bytes, compression: str, size: int, path: str, at: int) -> bytes:
    """A chunk's records, decompressed to at most its declared ``size`` (no bombs)."""
    if size > MAX_CHUNK_BYTES:
        raise BagReadError(
            f'{path}: chunk at byte {at} claims {size} uncompressed bytes, above {MAX_CHUNK_BYTES}'
        )
    try:
        if compression == 'bz2':
            out = bz2.BZ2Decompressor().decompress(data, max_length=size + 1)
        elif compression == 'lz4':
            import lz4.frame

            out = lz4.frame.LZ4FrameDecompressor().decompress(data, max_length=size + 1)
        else:
            raise BagReadError(
                f'{path}: chunk at byte {at} has unknown compression {compression!r}'
            )
    except BagReadError:
        raise
    except Exception as err:  # noqa: BLE001 - bz2 / lz4 raise OSError, RuntimeError, ...
        raise BagReadError(f'{path}: bad {compression} chunk at byte {at}: {err}') from err
    if len(out) != size:
        raise BagReadError(
            f'{path}: {compression} chunk at byte {at} holds {len(out)} bytes, its header says '
            f'{size}'
        )
    return out


def _ros1_records(path: str):
    """
    ``(op, fields, body)`` of every connection and message record of a ROS 1 bag, in file order
    (top level and inside chunks); damage raises :class:`BagReadError` after the records before it.
    """
    with open(path, 'rb') as f:
        if f.read(len(ROS1_MAGIC)) != ROS1_MAGIC:
            raise BagReadError(f'{path}: not a ROS 1 bag (no "#ROSBAG V2.0" line)')
        file_size = os.fstat(f.fileno()).st_size
        while True:
            at = f.tell()
            head = f.read(4)
            if not head:
                return
            if len(head) < 4:
                raise BagReadError(f'{path}: truncated record header at byte {at}')
            (hlen,) = struct.unpack('<I', head)
            if hlen > file_size - f.tell():
                raise BagReadError(f'{path}: truncated inside the record header at byte {at}')
            fields = _ros1_fields(f.read(hlen), path, at)
            raw_len = f.read(4)
            if len(raw_len) < 4:
                raise BagReadError(f'{path}: truncated record at byte {at}')
            (dlen,) = struct.unpack('<I', raw_len)
            op = fields.get('op', b'\xff')[:1]
            op = op[0] if op else 0xFF
            body = f.read(min(dlen, file_size - f.tell()))  # a length past the end is damage
            truncated = len(body) < dlen
            if op == ROS1_CHUNK:
                try:
                    compression = fields['compression'].decode()
                except (KeyError, UnicodeDecodeError):
                    raise BagReadError(f'{path}: damaged chunk header at byte {at}') from None
                if compression != 'none':
                    if truncated:
                        raise BagReadError(f'{path}: truncated {compression} chunk at byte {at}')
                    size = _ros1_int(fields, 'size', 'I', path, at)
                    body = _ros1_decompress(body, compression, size, path, at)
                for inner_fields, inner_body in _ros1_chunk_records(
                    memoryview(body), path, truncated and compression == 'none', at
                ):
                    inner_op = inner_fields.get('op', b'\xff')[:1]
                    if inner_op and inner_op[0] in (ROS1_MSGDATA, ROS1_CONNECTION):
                        yield inner_op[0], inner_fields, inner_body
                continue
            if truncated:
                raise BagReadError(
                    f'{path}: truncated inside record 0x{op:02x} at byte {at} (wanted {dlen} '
                    f'bytes, got {len(body)})'
                )
            if op in (ROS1_MSGDATA, ROS1_CONNECTION):
                yield op, fields, memoryview(body)


def _ros1_connection(fields: dict, body, path: str) -> tuple[int, str, str, str, str]:
    """``(conn id, topic, msgtype, msgdef, md5sum)`` of a connection record."""
    from rosbags.rosbag1.reader import normalize
    from rosbags.typesys.msg import normalize_msgtype

    conn = _ros1_int(fields, 'conn', 'I', path, -1)
    info = _ros1_fields(body, path, -1)
    try:
        topic = normalize(fields['topic'].decode())
        msgtype = normalize_msgtype(info['type'].decode())
        msgdef = info.get('message_definition', b'').decode()
        md5sum = info.get('md5sum', b'').decode()
    except Exception as err:  # noqa: BLE001 - missing fields, bad UTF-8, odd type names
        raise BagReadError(f'{path}: damaged connection record {conn}: {err!r}') from None
    return conn, topic, msgtype, msgdef, md5sum


class _Ros1Messages:
    """What both ROS 1 sources share: ``topics`` and ``_types`` (a :class:`_Ros1Types`)."""

    @property
    def type_errors(self) -> dict:
        return _topic_errors(self.topics, self._types)

    def deserialize(self, raw, msgtype: str):
        return self._types.deserialize(raw, msgtype)


class _Ros1Source(_Ros1Messages):
    """A ROS 1 bag read with ``rosbags.rosbag1.Reader`` (it needs the bag's index)."""

    def __init__(self, path: str):
        from rosbags.rosbag1 import Reader

        self.path = path
        self.method = 'rosbag1'
        self._reader = Reader(path)
        self._reader.open()
        self._types = _Ros1Types()
        counts, types = {}, {}
        for c in self._reader.connections:
            counts[c.topic] = counts.get(c.topic, 0) + c.msgcount
            types.setdefault(c.topic, c.msgtype)
            self._types.add(c.msgtype, c.msgdef.data, c.digest)
        self.topics = [BagTopic(t, types[t], counts[t]) for t in types]

    def messages(self, topic_names):
        """``(topic, timestamp_ns, raw ROS 1 bytes)`` in time order."""
        return _reader_messages(self._reader, self.path, topic_names)

    def close(self) -> None:
        self._reader.close()


def _topic_errors(topics, types: _Ros1Types) -> dict:
    return {t.name: types.errors[t.msgtype] for t in topics if t.msgtype in types.errors}


class _Ros1ScanSource(_Ros1Messages):
    """A ROS 1 bag read record by record (no index needed: a killed recorder, a truncation)."""

    def __init__(self, path: str):
        self.path = path
        self.method = 'rosbag1 scan'
        self._types = _Ros1Types()
        self._connections = {}  # conn id -> topic
        topics = {}
        try:
            for op, fields, body in _ros1_records(path):
                if op == ROS1_CONNECTION:
                    self._connection(fields, body, topics)
        except BagReadError:
            pass  # reported when the messages are read
        self.topics = list(topics.values())

    def _connection(self, fields, body, topics) -> None:
        conn, topic, msgtype, msgdef, md5sum = _ros1_connection(fields, body, self.path)
        if conn not in self._connections:
            self._connections[conn] = topic
            self._types.add(msgtype, msgdef, md5sum)
            topics.setdefault(topic, BagTopic(topic, msgtype, None))

    def messages(self, topic_names):
        """``(topic, timestamp_ns, raw ROS 1 bytes)`` in file order."""
        wanted = set(topic_names)
        for op, fields, body in _ros1_records(self.path):
            if op == ROS1_CONNECTION:
                self._connection(fields, body, {})
                continue
            topic = self._connections.get(_ros1_int(fields, 'conn', 'I', self.path, -1))
            if topic in wanted:
                sec, nsec = struct.unpack('<II', fields.get('time', b'')[:8].ljust(8, b'\0'))
                yield topic, sec * 1_000_000_000 + nsec, bytes(body)

    def close(self) -> None:
        pass


def _open_ros1(path: str):
    try:
        return _Ros1Source(path)
    except Exception as err:  # noqa: BLE001 - unindexed, truncated, damaged index: scan it
        reason = f'{type(err).__name__}: {err}'
    source = _Ros1ScanSource(path)
    source.fallback_reason = reason
    return source


def _storage_files(path: str) -> list[str]:
    if os.path.isfile(path):
        return [path]
    return sorted(glob.glob(os.path.join(path, '*.mcap')) + glob.glob(os.path.join(path, '*.db3')))


def open_bag(path: str):
    """
    Open a bag folder (or a single ``.mcap`` / ``.db3`` file, or a ROS 1 ``.bag``) for reading.

    Returns a source with ``path``, ``method``, ``topics`` (list of :class:`BagTopic`),
    ``messages(topic_names)`` yielding ``(topic, timestamp_ns, raw)``, ``deserialize(raw,
    msgtype)``, ``type_errors`` (topic -> why its type cannot be deserialised) and ``close()``;
    ``fallback_reason`` says why a scan replaced the regular reader.
    Raises :class:`BagReadError` naming the path when nothing can be read.
    """
    path = os.fspath(path)
    if not os.path.exists(path):
        raise BagReadError(f'{path}: no such bag')
    if os.path.isfile(path):
        try:
            with open(path, 'rb') as f:
                magic = f.read(len(ROS1_MAGIC))
        except OSError as err:
            raise BagReadError(f'{path}: {err}') from err
        if magic == ROS1_MAGIC:
            return _open_ros1(path)
        if magic.startswith(b'#ROSBAG'):
            raise BagReadError(
                f'{path}: a ROS 1 bag of another version ({magic.strip()!r}); '
                'only version 2.0 is supported'
            )
    reason = None
    if os.path.isdir(path) and os.path.exists(os.path.join(path, 'metadata.yaml')):
        try:
            return _RosbagsSource(path)
        except Exception as err:  # rosbags raises several types for damaged bags
            reason = f'{type(err).__name__}: {err}'
    files = _storage_files(path)
    if not files:
        raise BagReadError(
            f'{path}: no metadata.yaml and no .mcap / .db3 storage files'
            + (f' ({reason})' if reason else '')
        )
    kinds = {os.path.splitext(f)[1] for f in files}
    if len(kinds) > 1:
        raise BagReadError(f'{path}: mixed storage files {files}')
    try:
        with open(files[0], 'rb') as f:
            magic = f.read(16)
    except OSError as err:
        raise BagReadError(f'{files[0]}: {err}') from err
    if magic.startswith(MCAP_MAGIC):
        source = _McapScanSource(files, path)
    elif magic.startswith(b'SQLite format 3'):
        source = _SqliteScanSource(files, path)
    else:
        raise BagReadError(
            f'{files[0]}: neither an MCAP nor an sqlite3 file' + (f' ({reason})' if reason else '')
        )
    source.fallback_reason = reason
    return source
