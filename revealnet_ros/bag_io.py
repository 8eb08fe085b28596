"""
Reading rosbag2 bags (MCAP or sqlite3) without ROS, tolerant of damaged files.

:func:`open_bag` uses ``rosbags.rosbag2.Reader`` on a bag folder with ``metadata.yaml``. When that
fails (no ``metadata.yaml`` because the recorder was killed, a truncated MCAP without footer, a
bare ``.mcap`` / ``.db3`` file) it falls back to scanning the storage files record by record, so
every message before the damage is still delivered. Damage met while iterating stops the
iteration with :class:`BagReadError`; the caller keeps what it has.
"""

from dataclasses import dataclass
import glob
import os
import shutil
import sqlite3
import struct
import tempfile

MCAP_MAGIC = b'\x89MCAP0\r\n'
MAX_CHUNK_BYTES = 2**31  # a larger uncompressed chunk is damage (recorders write a few MB)


class BagReadError(ValueError):
    """A bag could not be opened or read further; the message names the file."""


@dataclass
class BagTopic:
    name: str
    msgtype: str
    count: int | None  # None when unknown (scanned storage)


class _RosbagsSource:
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
        connections = [c for c in self._reader.connections if c.topic in set(topic_names)]
        messages = self._reader.messages(connections=connections)
        while True:
            try:
                connection, timestamp, raw = next(messages)
            except StopIteration:
                return
            except Exception as err:  # rosbags raises several types for damaged storage
                raise BagReadError(f'{self.path}: {type(err).__name__}: {err}') from err
            if not (isinstance(timestamp, int) and isinstance(raw, bytes)):  # a damaged row
                raise BagReadError(
                    f'{self.path}: damaged message on {connection.topic}: timestamp '
                    f'{type(timestamp).__name__}, data {type(raw).__name__}'
                )
            yield connection.topic, timestamp, raw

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


class _McapScanSource:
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


class _SqliteScanSource:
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


def _storage_files(path: str) -> list[str]:
    if os.path.isfile(path):
        return [path]
    return sorted(glob.glob(os.path.join(path, '*.mcap')) + glob.glob(os.path.join(path, '*.db3')))


def open_bag(path: str):
    """
    Open a bag folder (or a single ``.mcap`` / ``.db3`` file) for reading.

    Returns a source with ``path``, ``method``, ``topics`` (list of :class:`BagTopic`),
    ``messages(topic_names)`` yielding ``(topic, timestamp_ns, raw)`` and ``close()``.
    Raises :class:`BagReadError` naming the path when nothing can be read.
    """
    path = os.fspath(path)
    if not os.path.exists(path):
        raise BagReadError(f'{path}: no such bag')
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
