"""Reading and writing rosbag2 MCAP files (profile ``ros2``, ``cdr`` messages), streaming.

Reading walks the MCAP records itself (magic, then opcode / length / body; chunks decompressed
with zstd or lz4 and checked against their CRC), which gives the exact byte offset of any
damage: everything before it is kept. JointState payloads are decoded in bulk with numpy when
the schema is exactly sensor_msgs/msg/JointState (messages of one topic share their layout
byte for byte, except the stamp and the numbers); anything else goes through a library
decoder. Writing uses the mcap library with the schemas, channel metadata and the ``rosbag2``
metadata record that rosbag2 itself writes, so ``ros2 bag info`` and Foxglove open the file.
"""

from dataclasses import dataclass, field
import mmap
import os
import re
import struct
import zlib
from typing import Dict, List, Optional

import numpy as np
from sinaflex_master_kinematics.wire.joint_state_cdr import decode_joint_state

MAGIC = b'\x89MCAP0\r\n'
OP_HEADER, OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK = 1, 2, 3, 4, 5, 6
OP_DATA_END = 0x0F
JOINT_STATE = 'sensor_msgs/msg/JointState'
JOINT_STATE_FIELDS = [('std_msgs/Header', 'header'), ('string[]', 'name'),
                      ('float64[]', 'position'), ('float64[]', 'velocity'),
                      ('float64[]', 'effort')]
_U16, _U32, _U64 = struct.Struct('<H'), struct.Struct('<I'), struct.Struct('<Q')
_MSG_HEAD = struct.Struct('<HIQQ')   # channel id, sequence, log time, publish time


class BagError(Exception):
    """A bag that cannot be read at all (missing, not MCAP, empty, unsupported)."""


@dataclass
class Damage:
    """Where a damaged (truncated or corrupted) file stopped being readable."""

    offset: int
    reason: str


@dataclass
class Schema:
    id: int
    name: str
    encoding: str
    data: bytes


@dataclass
class Channel:
    id: int
    schema_id: int
    topic: str
    message_encoding: str
    metadata: Dict[str, str] = field(default_factory=dict)


# --- the MCAP record walk -----------------------------------------------------------------

def _string(buf, o):
    n = _U32.unpack_from(buf, o)[0]
    return bytes(buf[o + 4:o + 4 + n]).decode('utf-8'), o + 4 + n


def _map(buf, o):
    n = _U32.unpack_from(buf, o)[0]
    end, o, out = o + 4 + n, o + 4, {}
    while o < end:
        k, o = _string(buf, o)
        v, o = _string(buf, o)
        out[k] = v
    return out, o


def _parse_schema(body):
    sid = _U16.unpack_from(body, 0)[0]
    name, o = _string(body, 2)
    enc, o = _string(body, o)
    n = _U32.unpack_from(body, o)[0]
    return Schema(sid, name, enc, bytes(body[o + 4:o + 4 + n]))


def _parse_channel(body):
    cid, sid = struct.unpack_from('<HH', body, 0)
    topic, o = _string(body, 4)
    enc, o = _string(body, o)
    meta, o = _map(body, o)
    return Channel(cid, sid, topic, enc, meta)


def _decompress(compression, data, size):
    if compression == '':
        return data
    if compression == 'zstd':
        import zstandard
        return zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
    if compression == 'lz4':
        import lz4.frame
        return lz4.frame.decompress(data)
    raise ValueError(f'unsupported chunk compression {compression!r}')


class McapScan:
    """Walks an MCAP file once; calls ``on_message(channel, log_time, payload)`` (or
    ``on_batch``, see __init__).

    ``wanted(channel)`` decides which channels' payloads are handed over (the others are
    counted only). After ``run()``: ``schemas``, ``channels``, ``counts`` per channel id,
    ``metadata`` records, ``damage`` (None for a clean file) and ``bytes_read``.
    """

    def __init__(self, path, on_message, wanted=lambda ch: True, on_progress=None,
                 on_batch=None):
        self.path = path
        self.on_message = on_message
        # on_batch(channel, chunk_bytes (uint8 array), log_times, starts, ends): the wanted
        # messages of one chunk per channel at once, as payload offsets into the chunk
        # (instead of one on_message call and one bytes object per message).
        self.on_batch = on_batch
        self.wanted = wanted
        self.on_progress = on_progress
        self.schemas: Dict[int, Schema] = {}
        self.channels: Dict[int, Channel] = {}
        self.counts: Dict[int, int] = {}
        self.metadata: Dict[str, Dict[str, str]] = {}
        self.header: Optional[dict] = None
        self.damage: Optional[Damage] = None
        self.bytes_read = 0
        self._wanted_ids = {}

    def _records(self, buf, start, end, top_level):
        o = start
        while o < end:
            rec_start = o
            if o + 9 > end:
                raise _Broken(rec_start, 'truncated record header')
            op = buf[o]
            length = _U64.unpack_from(buf, o + 1)[0]
            body_start, body_end = o + 9, o + 9 + length
            if body_end > end:
                raise _Broken(rec_start, f'record (opcode 0x{op:02x}) of {length} bytes runs '
                                         f'past the end of the '
                                         f'{"file" if top_level else "chunk"}')
            yield op, rec_start, body_start, body_end
            o = body_end

    def _handle(self, op, buf, b0, b1, rec_start):
        body = buf[b0:b1]
        if op == OP_MESSAGE:
            cid = _U16.unpack_from(body, 0)[0]
            self.counts[cid] = self.counts.get(cid, 0) + 1
            ch = self._wanted_ids.get(cid)
            if ch is None:
                if cid not in self.channels:
                    raise _Broken(rec_start, f'message on unknown channel {cid}')
                return
            _, _, log_time, _ = _MSG_HEAD.unpack_from(body, 0)
            self.on_message(ch, log_time, body[22:])
        elif op == OP_SCHEMA:
            s = _parse_schema(body)
            self.schemas[s.id] = s
        elif op == OP_CHANNEL:
            c = _parse_channel(body)
            if c.id not in self.channels:
                self.channels[c.id] = c
                if self.wanted(c):
                    self._wanted_ids[c.id] = c
        elif op == OP_HEADER:
            profile, o = _string(body, 0)
            library, _ = _string(body, o)
            self.header = {'profile': profile, 'library': library}
        elif op == 0x0C:   # metadata
            name, o = _string(body, 0)
            self.metadata[name], _ = _map(body, o)

    def run(self):
        """Walk the file; returns self."""
        size = os.path.getsize(self.path)
        if size == 0:
            raise BagError(f'{self.path}: empty file')
        with open(self.path, 'rb') as f:
            buf = mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ)
            try:
                if buf[:8] != MAGIC:
                    raise BagError(f'{self.path}: not an MCAP file (no MCAP magic at the '
                                   f'start)')
                self._walk(buf, size)
            finally:
                buf.close()
        return self

    def _walk(self, buf, size):
        last_progress = 0
        good = 8
        try:
            for op, rec_start, b0, b1 in self._records(buf, 8, size, True):
                if op == OP_CHUNK:
                    self._chunk(buf, b0, b1, rec_start)
                elif op == OP_FOOTER:
                    good = b1
                    break
                elif op == OP_DATA_END:
                    good = b1
                    continue
                else:
                    try:
                        self._handle(op, buf, b0, b1, rec_start)
                    except (struct.error, UnicodeDecodeError, IndexError) as exc:
                        raise _Broken(rec_start, f'malformed record (opcode 0x{op:02x}): '
                                                 f'{exc}') from None
                good = b1
                if self.on_progress is not None and b1 - last_progress > (1 << 20):
                    self.on_progress(b1 - last_progress)
                    last_progress = b1
            else:
                if good < size:
                    raise _Broken(good, 'file ends without a footer (truncated)')
                raise _Broken(size, 'file ends without a footer (truncated)')
        except _Broken as broken:
            self.damage = Damage(broken.offset, broken.reason)
            good = broken.offset
        self.bytes_read = good
        if self.on_progress is not None:
            self.on_progress(max(0, good - last_progress))

    def _chunk(self, buf, b0, b1, rec_start):
        try:
            _, _, usize, crc = struct.unpack_from('<QQQI', buf, b0)
            compression, o = _string(buf, b0 + 28)
            n = _U64.unpack_from(buf, o)[0]
            if o + 8 + n > b1:
                raise _Broken(rec_start, 'chunk records run past the chunk')
            data = _decompress(compression, buf[o + 8:o + 8 + n], usize)
        except _Broken:
            raise
        except Exception as exc:  # noqa: BLE001 - any decompression failure is damage
            raise _Broken(rec_start, f'chunk cannot be decompressed: {exc}') from None
        if crc and zlib.crc32(data) != crc:
            raise _Broken(rec_start, 'chunk CRC mismatch (corrupted data)')
        try:
            self._chunk_records(data, rec_start)
        except _Broken as broken:
            raise _Broken(rec_start, broken.reason) from None
        except (struct.error, UnicodeDecodeError, IndexError) as exc:
            raise _Broken(rec_start, f'malformed record in chunk: {exc}') from None

    def _chunk_records(self, data, rec_start):
        """The records of one decompressed chunk (the reader's hot spot: a chunk holds
        thousands of messages). The wanted messages are collected as offsets and handed over
        when the chunk ends, or at the damage (what precedes it is not lost)."""
        end, o = len(data), 0
        unpack_u64, unpack_head = _U64.unpack_from, _MSG_HEAD.unpack_from
        counts, wanted = self.counts, self._wanted_ids
        found = []          # (channel id, log time, payload start, payload end), file order
        keep = found.append
        try:
            while o < end:
                if o + 9 > end:
                    raise _Broken(rec_start, 'truncated record header in chunk')
                op = data[o]
                b0 = o + 9
                b1 = b0 + unpack_u64(data, o + 1)[0]
                if b1 > end:
                    raise _Broken(rec_start, f'record (opcode 0x{op:02x}) runs past the end '
                                             f'of the chunk')
                if op == OP_MESSAGE:
                    cid, _, log_time, _ = unpack_head(data, b0)
                    counts[cid] = counts.get(cid, 0) + 1
                    if cid in wanted:
                        keep((cid, log_time, b0 + 22, b1))
                    elif cid not in self.channels:
                        raise _Broken(rec_start, f'message on unknown channel {cid}')
                else:
                    self._handle(op, data, b0, b1, rec_start)
                o = b1
        finally:
            if found:
                self._deliver(data, found)

    def _deliver(self, data, found):
        wanted = self._wanted_ids
        if self.on_batch is None:
            view = memoryview(data)
            for cid, log_time, a, b in found:
                self.on_message(wanted[cid], log_time, view[a:b])
            return
        batches = {}
        for cid, log_time, a, b in found:
            batch = batches.get(cid)
            if batch is None:
                batch = batches[cid] = ([], [], [])
            batch[0].append(log_time)
            batch[1].append(a)
            batch[2].append(b)
        chunk = np.frombuffer(data, dtype=np.uint8)
        for cid, (log_times, starts, ends) in batches.items():
            self.on_batch(wanted[cid], chunk, log_times, starts, ends)


class _Broken(Exception):
    def __init__(self, offset, reason):
        super().__init__(reason)
        self.offset, self.reason = offset, reason


# --- schemas ------------------------------------------------------------------------------

def top_level_fields(schema_text: str):
    """(type, name) of the main message's fields, ignoring comments and constants."""
    main = re.split(r'^={10,}\s*$', schema_text, flags=re.M)[0]
    out = []
    for line in main.splitlines():
        line = line.split('#', 1)[0].strip()
        if not line or '=' in line:      # blank, comment or constant
            continue
        parts = line.split()
        if len(parts) >= 2:
            t = parts[0]
            if t == 'Header':
                t = 'std_msgs/Header'
            out.append((t.replace('/msg/', '/'), parts[1]))
    return out


def is_exact_joint_state(schema: Schema) -> bool:
    """True when the schema is sensor_msgs/msg/JointState with the standard field layout
    (so the fixed CDR layout applies), whatever the writer's comments or dependency order."""
    if schema.name != JOINT_STATE or schema.encoding != 'ros2msg':
        return False
    try:
        return top_level_fields(schema.data.decode('utf-8')) == JOINT_STATE_FIELDS
    except UnicodeDecodeError:
        return False


@dataclass
class JointStateBatch:
    """Decoded JointStates of one topic (row i = i-th message in file order)."""

    log_time_ns: np.ndarray
    stamp_ns: np.ndarray
    names: List[tuple]             # per message
    positions: List[np.ndarray]    # per message (lengths may differ)
    malformed: List[str]           # per message: '' or the reason


def decode_joint_state_rows(rows):
    """Decode equal-length JointState payloads given as the rows of a (k, L) uint8 array.

    The first row is decoded in full (the template); every row whose structural bytes
    (lengths, counts, names; not padding or slack) equal the template's shares its names and
    layout, and its stamp and positions are read for all rows at once. Returns (match (k,),
    stamp_ns (k,), names or None, positions (k, n)); rows with match False need
    decode_joint_state one by one.
    """
    k, length = rows.shape
    none = (np.zeros(k, dtype=bool), np.zeros(k, dtype=np.int64), None, np.zeros((k, 0)))
    try:
        tmpl = decode_joint_state(rows[0].tobytes())
    except ValueError:
        return none
    if not tmpl['little_endian']:
        return none
    fixed = np.zeros(length, dtype=bool)
    for a, b in tmpl['content']:
        fixed[a:b] = True
    match = (rows[:, fixed] == rows[0, fixed]).all(axis=1)
    st = np.ascontiguousarray(rows[:, 4:12]).view('<i4')
    stamps = st[:, 0].astype(np.int64) * 1_000_000_000 + st[:, 1].view('<u4').astype(np.int64)
    off, n = tmpl['offsets'][0]
    positions = np.ascontiguousarray(rows[:, off:off + 8 * n]).view('<f8').astype(float)
    return match, stamps, tuple(tmpl['name']), positions


def decode_joint_states_bulk(payloads, log_times):
    """Decode many JointState payloads: numpy over rows that share the first one's template.

    Rows of the same length whose bytes outside the stamp and the float arrays equal the
    template's are read as 2-D array views; the others one by one (decode_joint_state).
    """
    n = len(payloads)
    stamps = np.zeros(n, dtype=np.int64)
    names: List[tuple] = [()] * n
    positions: List[np.ndarray] = [np.zeros(0)] * n
    malformed = [''] * n
    lengths = np.fromiter((len(p) for p in payloads), dtype=np.int64, count=n)
    done = np.zeros(n, dtype=bool)
    for length in np.unique(lengths):
        rows = np.flatnonzero(lengths == length)
        if len(rows) < 8:
            continue
        arr = np.frombuffer(b''.join(payloads[i] for i in rows), dtype=np.uint8).reshape(
            len(rows), int(length))
        match, st, name, pos = decode_joint_state_rows(arr)
        good = rows[match]
        stamps[good] = st[match]
        for j, i in zip(np.flatnonzero(match), good):
            names[i] = name
            positions[i] = pos[j]
        done[good] = True
    for i in np.flatnonzero(~done):
        try:
            d = decode_joint_state(payloads[i])
        except ValueError as exc:
            malformed[i] = str(exc)
            continue
        stamps[i] = d['sec'] * 1_000_000_000 + d['nanosec']
        names[i] = tuple(d['name'])
        positions[i] = d['position']
    return JointStateBatch(np.asarray(log_times, dtype=np.int64), stamps, names, positions,
                           malformed)


# --- writing ------------------------------------------------------------------------------

def message_definition(type_name: str) -> str:
    """The full ros2msg schema text rosbag2 embeds: the .msg file, then its dependencies."""
    from ament_index_python.packages import get_package_share_directory
    seen, order = set(), []

    def msg_path(t):
        pkg, _, name = t.partition('/msg/') if '/msg/' in t else t.partition('/')
        return os.path.join(get_package_share_directory(pkg), 'msg', name + '.msg'), \
            f'{pkg}/msg/{name}'

    def visit(t, pkg_of_parent):
        if '/' not in t:
            t = f'{pkg_of_parent}/{t}'
        path, full = msg_path(t)
        if full in seen:
            return None
        seen.add(full)
        text = open(path, encoding='utf-8').read()
        for line in text.splitlines():
            line = line.split('#', 1)[0].strip()
            if not line or '=' in line:
                continue
            ftype = re.sub(r'\[.*\]$', '', line.split()[0])
            ftype = re.sub(r'<=\d+$', '', ftype)
            if ftype in _PRIMITIVES:
                continue
            if ftype == 'Header':
                ftype = 'std_msgs/Header'
            dep = visit(ftype, full.split('/')[0])
            if dep is not None:
                order.append(dep)
        return (full, text)
    main = visit(type_name, type_name.split('/')[0])
    sep = '=' * 80
    parts = [main[1].rstrip('\n')]
    for full, text in order:
        # rosbag2 labels dependencies ROS 1 style: "MSG: std_msgs/Header".
        parts.append(f"{sep}\nMSG: {full.replace('/msg/', '/')}\n{text.rstrip()}")
    return '\n'.join(parts) + '\n'


_PRIMITIVES = {'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16',
               'uint16', 'int32', 'uint32', 'int64', 'uint64', 'string', 'wstring'}

_QOS_RELIABLE = ('- history: 3\n  depth: 0\n  reliability: 1\n  durability: 2\n'
                 '  deadline:\n    sec: 9223372036\n    nsec: 854775807\n'
                 '  lifespan:\n    sec: 9223372036\n    nsec: 854775807\n'
                 '  liveliness: 1\n  liveliness_lease_duration:\n    sec: 9223372036\n'
                 '    nsec: 854775807\n  avoid_ros_namespace_conventions: false\n')


class Rosbag2McapWriter:
    """A rosbag2-layout MCAP writer: ``add(topic, type, message_or_cdr, log_time_ns)``."""

    def __init__(self, path, chunk_size=1 << 20, compression='zstd'):
        from mcap.writer import CompressionType, Writer
        self.path = path
        self._f = open(path, 'wb')
        comp = {'zstd': CompressionType.ZSTD, 'lz4': CompressionType.LZ4,
                'none': CompressionType.NONE}[compression]
        self._w = Writer(self._f, chunk_size=chunk_size, compression=comp)
        self._w.start(profile='ros2', library='sinaflex_master_analysis')
        self._schemas, self._channels = {}, {}
        self._counts, self._types = {}, {}
        self._t0, self._t1 = None, None

    def add(self, topic, type_name, message, log_time_ns, publish_time_ns=None):
        """Write one message (a ROS message object, or its CDR bytes)."""
        if type_name not in self._schemas:
            self._schemas[type_name] = self._w.register_schema(
                name=type_name, encoding='ros2msg',
                data=message_definition(type_name).encode('utf-8'))
        if topic not in self._channels:
            self._channels[topic] = self._w.register_channel(
                topic=topic, message_encoding='cdr', schema_id=self._schemas[type_name],
                metadata={'offered_qos_profiles': _QOS_RELIABLE})
            self._counts[topic], self._types[topic] = 0, type_name
        if not isinstance(message, (bytes, bytearray, memoryview)):
            from rclpy.serialization import serialize_message
            message = serialize_message(message)
        self._w.add_message(channel_id=self._channels[topic], log_time=int(log_time_ns),
                            data=bytes(message),
                            publish_time=int(publish_time_ns or log_time_ns),
                            sequence=self._counts[topic])
        self._counts[topic] += 1
        self._t0 = log_time_ns if self._t0 is None else min(self._t0, log_time_ns)
        self._t1 = log_time_ns if self._t1 is None else max(self._t1, log_time_ns)

    def close(self):
        """Write the rosbag2 metadata record, the summary and close the file."""
        import yaml
        t0 = self._t0 or 0
        meta = {'rosbag2_bagfile_information': {
            'version': 9, 'storage_identifier': 'mcap',
            'duration': {'nanoseconds': int((self._t1 or 0) - t0)},
            'starting_time': {'nanoseconds_since_epoch': int(t0)},
            'message_count': int(sum(self._counts.values())),
            'topics_with_message_count': [
                {'topic_metadata': {'name': t, 'type': self._types[t],
                                    'serialization_format': 'cdr',
                                    'offered_qos_profiles': _QOS_RELIABLE,
                                    'type_description_hash': ''},
                 'message_count': c} for t, c in self._counts.items()],
            'compression_format': '', 'compression_mode': '',
            'relative_file_paths': [os.path.basename(self.path)],
            'files': [{'path': os.path.basename(self.path),
                       'starting_time': {'nanoseconds_since_epoch': int(t0)},
                       'duration': {'nanoseconds': int((self._t1 or 0) - t0)},
                       'message_count': int(sum(self._counts.values()))}],
            'custom_data': {}, 'ros_distro': 'jazzy'}}
        self._w.add_metadata('rosbag2', {'serialized_metadata': yaml.safe_dump(meta)})
        self._w.finish()
        self._f.close()
