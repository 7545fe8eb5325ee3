"""
Reading MCAP files (rosbag2's ``ros2`` profile) record by record, losing only what is damaged.

The walk is the project's own (magic, then opcode / length / body; chunks decompressed with
zstd or lz4 and checked against their CRC) because it must say exactly which bytes are
damaged and read on after them. A damaged record (a bit flip that breaks a chunk's CRC,
garbage, a length that runs past the file, an absurd declared size, a compression bomb) is
recorded as a ``Damage`` byte range, and the walk resynchronises: at the next chunk the
summary's chunk index lists, when the summary is intact, or else at the next offset where a
well-formed chunk record starts. A message on a channel id that was never declared is
damage too (counted per chunk, the chunk's other messages are kept). Memory stays bounded:
the file is memory-mapped and each chunk is decompressed alone, never to more than
``max_chunk_bytes`` (default 1 GiB) nor to more than 1000 times its compressed size.
"""

from dataclasses import dataclass, field
import mmap
import os
import struct
import zlib
from typing import Dict, List, Optional

import numpy as np

from sinaflex_master_analysis.bag.record_walk import (MAX_DEFINITIONS, MESSAGE_HEAD_BYTES,
                                                      WALK_PAST_END, WALK_SHORT_MESSAGE,
                                                      WALK_TOO_MANY_DEFINITIONS,
                                                      WALK_TRUNCATED_HEADER, walk_records)

MAGIC = b'\x89MCAP0\r\n'
OP_HEADER, OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK = 1, 2, 3, 4, 5, 6
OP_CHUNK_INDEX, OP_METADATA, OP_DATA_END = 0x08, 0x0C, 0x0F
MAX_CHUNK_BYTES = 1 << 30
MAX_LOG_TIME_NS = (1 << 63) - 1     # rosbag2's times are int64 nanoseconds
MAX_COMPRESSION_RATIO = 1000
COMPRESSIONS = ('', 'zstd', 'lz4')
_U16, _U32, _U64 = struct.Struct('<H'), struct.Struct('<I'), struct.Struct('<Q')
_MSG_HEAD = struct.Struct('<HIQQ')   # channel id, sequence, log time, publish time
_CHUNK_HEAD = struct.Struct('<QQQI')


class BagError(Exception):
    """A bag that cannot be read at all (missing, not MCAP, empty, unsupported)."""


@dataclass
class Damage:
    """A damaged byte range [start, end) of a file, why, and the messages known lost."""

    start: int
    end: int
    reason: str
    messages_lost: Optional[int] = None    # from the chunk index, when it says

    @property
    def offset(self):
        """Where the damage starts (the first byte that could not be used)."""
        return self.start


@dataclass
class Schema:
    """An MCAP schema record."""

    id: int
    name: str
    encoding: str
    data: bytes


@dataclass
class Channel:
    """An MCAP channel record."""

    id: int
    schema_id: int
    topic: str
    message_encoding: str
    metadata: Dict[str, str] = field(default_factory=dict)


class _Broken(Exception):
    """
    A damaged record: where it starts, why, and where reading may go on (None: resync).

    ``lost``: the messages known lost, when the record says (else the chunk index tells);
    ``recovered``: messages of a damaged chunk that were read before its damage.
    """

    def __init__(self, start, reason, end=None, lost=None, recovered=0):
        super().__init__(reason)
        self.start, self.reason, self.end = start, reason, end
        self.lost, self.recovered = lost, recovered


def _string(buf, o):
    n = _U32.unpack_from(buf, o)[0]
    if o + 4 + n > len(buf):
        raise struct.error('string runs past its record')
    return bytes(buf[o + 4:o + 4 + n]).decode('utf-8'), o + 4 + n


def _map(buf, o):
    n = _U32.unpack_from(buf, o)[0]
    end, o, out = o + 4 + n, o + 4, {}
    if end > len(buf):
        raise struct.error('map runs past its record')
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
    if o + 4 + n > len(body):
        raise struct.error('schema data runs past its record')
    return Schema(sid, name, enc, bytes(body[o + 4:o + 4 + n]))


def _parse_channel(body):
    cid, sid = struct.unpack_from('<HH', body, 0)
    topic, o = _string(body, 4)
    enc, o = _string(body, o)
    meta, o = _map(body, o)
    return Channel(cid, sid, topic, enc, meta)


def decompress_bounded(compression, data, size, cap=MAX_CHUNK_BYTES):
    """
    Decompress one chunk to exactly ``size`` bytes, never allocating more than that.

    Raises ValueError when ``size`` is over ``cap`` or over MAX_COMPRESSION_RATIO times the
    compressed size, when the data would decompress to more (a bomb) or less than ``size``,
    or when it cannot be decompressed.
    """
    if size > cap:
        raise ValueError(f'declared uncompressed size {size:,} B is over the limit of '
                         f'{cap:,} B')
    if compression == '':
        if len(data) != size:
            raise ValueError(f'uncompressed chunk of {len(data):,} B declares {size:,} B')
        return data
    if size > MAX_COMPRESSION_RATIO * max(len(data), 1):
        raise ValueError(f'declared uncompressed size {size:,} B is over '
                         f'{MAX_COMPRESSION_RATIO} times the {len(data):,} compressed bytes')
    if compression == 'zstd':
        import zstandard
        # Streamed in bounded steps: a frame that claims or yields more than `size` stops at
        # size + 1 bytes (a frame header's own content size is not trusted).
        reader = zstandard.ZstdDecompressor().stream_reader(data, read_across_frames=True)
        parts, got = [], 0
        try:
            while got <= size:
                piece = reader.read(min(size + 1 - got, 1 << 24))
                if not piece:
                    break
                parts.append(piece)
                got += len(piece)
        except zstandard.ZstdError as exc:
            raise ValueError(f'zstd: {exc}') from None
        out = b''.join(parts)
    elif compression == 'lz4':
        import lz4.frame
        dec = lz4.frame.LZ4FrameDecompressor()
        try:
            out = dec.decompress(bytes(data), max_length=size + 1)
        except RuntimeError as exc:
            raise ValueError(f'lz4: {exc}') from None
    else:
        raise ValueError(f'unsupported chunk compression {compression!r}')
    if len(out) != size:
        raise ValueError(f'chunk decompresses to {"more" if len(out) > size else len(out)} '
                         f'bytes where it declares {size:,}')
    return out


class McapScan:
    """
    Walk an MCAP file once, handing over the wanted messages; read on past damage.

    ``wanted(channel)`` decides which channels' payloads are handed over (the others are
    counted only): one by one to ``on_message(channel, log_time, payload)``, or, with
    ``on_batch``, per chunk and channel as ``on_batch(channel, chunk_bytes (uint8 array),
    log_times, starts, ends)`` (payload offsets into the chunk: no Python object per
    message). After ``run()``: ``schemas``, ``channels``, ``counts`` per channel id,
    ``metadata`` records, ``damage`` (a list of Damage, empty for a clean file) and
    ``bytes_read``.
    """

    def __init__(self, path, on_message, wanted=lambda ch: True, on_progress=None,
                 on_batch=None, max_chunk_bytes=MAX_CHUNK_BYTES):
        self.path = path
        self.on_message = on_message
        self.on_batch = on_batch
        self.wanted = wanted
        self.on_progress = on_progress
        self.max_chunk_bytes = max_chunk_bytes
        self.schemas: Dict[int, Schema] = {}
        self.channels: Dict[int, Channel] = {}
        self.counts: Dict[int, int] = {}
        self.metadata: Dict[str, Dict[str, str]] = {}
        self.header: Optional[dict] = None
        self.damage: List[Damage] = []
        self.bytes_read = 0
        self.chunk_starts: Optional[List[tuple]] = None   # from the summary, when intact
        self._wanted_ids = {}
        self._redeclared = set()        # channel ids declared again as another channel
        self._summary_channels: Dict[int, Channel] = {}
        self._summary_schemas: Dict[int, Schema] = {}

    # --- the walk -------------------------------------------------------------------------

    def run(self):
        """Walk the file; return self."""
        try:
            size = os.path.getsize(self.path)
        except OSError as exc:
            raise BagError(f'{self.path}: {exc.strerror}') from None
        if size == 0:
            raise BagError(f'{self.path}: empty file')
        with open(self.path, 'rb') as f:
            buf = mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ)
            try:
                if buf[:8] != MAGIC:
                    raise BagError(f'{self.path}: not an MCAP file (no MCAP magic at the '
                                   f'start)')
                self._read_summary(buf, size)
                self._walk(buf, size)
            finally:
                buf.close()
        return self

    def _walk(self, buf, size):
        o, reported, good = 8, 0, 8
        ended = False
        while o < size:
            try:
                if o + 9 > size:
                    raise _Broken(o, 'truncated record header')
                op = buf[o]
                length = _U64.unpack_from(buf, o + 1)[0]
                b0, b1 = o + 9, o + 9 + length
                if b1 > size:
                    raise _Broken(o, f'record (opcode 0x{op:02x}) of {length:,} bytes runs '
                                     f'past the end of the file')
                if op == OP_CHUNK:
                    end = self._chunk(buf, b0, b1, o)
                    if end != b1:
                        # Its contents were read whole (and CRC-checked): the length field is
                        # the damage, and the next record starts after the contents, not at
                        # b1 (a chunk or more further on, never read).
                        self.damage.append(Damage(o, o, f'chunk record declares {length:,} '
                                                        f'bytes but its contents end after '
                                                        f'{end - b0:,}', 0))
                        b1 = end
                elif op == OP_FOOTER:
                    good = b1
                    ended = True
                    break
                elif op != OP_DATA_END:
                    try:
                        self._handle(op, buf[b0:b1])
                    except (struct.error, UnicodeDecodeError, IndexError) as exc:
                        raise _Broken(o, f'malformed record (opcode 0x{op:02x}): {exc}',
                                      b1, 1 if op == OP_MESSAGE else None) from None
                o = good = b1
            except _Broken as broken:
                resume = broken.end if broken.end is not None else self._resync(buf, size,
                                                                                broken.start)
                lost = broken.lost
                if lost is None:
                    # The chunk index counts the whole chunk; what was read before the
                    # damage is not lost.
                    lost = self._lost_in(broken.start, resume)
                    lost = None if lost is None else max(0, lost - broken.recovered)
                self.damage.append(Damage(broken.start, resume, broken.reason, lost))
                o = good = resume
            if self.on_progress is not None and o - reported > (1 << 20):
                self.on_progress(o - reported)
                reported = o
        if not ended and not (self.damage and self.damage[-1].end >= size):
            self.damage.append(Damage(good, size, 'file ends without a footer (truncated)'))
        self.damage = _merged(self.damage)
        self.bytes_read = good
        if self.on_progress is not None:
            self.on_progress(max(0, size - reported))

    def _resync(self, buf, size, start):
        """Return the next offset after ``start`` where a record can be trusted to begin."""
        if self.chunk_starts:
            later = [c for c, _ in self.chunk_starts if c > start]
            if later:
                return min(later)
            return self._summary_start if self._summary_start > start else size
        p = start + 1
        while True:
            p = buf.find(b'\x06', p)
            if p < 0 or p + 9 > size:
                break
            if self._plausible_chunk(buf, size, p):
                return p
            p += 1
        # No chunk after the damage: the data end record, if it can be found.
        p = buf.find(b'\x0f\x04\x00\x00\x00\x00\x00\x00\x00', start + 1)
        return p if p > 0 else size

    def _plausible_chunk(self, buf, size, p):
        """Whether a well-formed chunk record (its framing, not its contents) starts at p."""
        length = _U64.unpack_from(buf, p + 1)[0]
        b0 = p + 9
        if length < 40 or b0 + length > size:
            return False
        try:
            _, _, usize, _ = _CHUNK_HEAD.unpack_from(buf, b0)
            n = _U32.unpack_from(buf, b0 + 28)[0]
            if n > 8:
                return False
            compression = bytes(buf[b0 + 32:b0 + 32 + n]).decode('ascii')
            records = _U64.unpack_from(buf, b0 + 32 + n)[0]
        except (struct.error, UnicodeDecodeError):
            return False
        return compression in COMPRESSIONS and 32 + n + 8 + records == length \
            and usize <= self.max_chunk_bytes

    def _lost_in(self, start, end):
        """Messages of the chunks inside [start, end), as the chunk index counts them."""
        if not self.chunk_starts:
            return None
        counts = [n for c, n in self.chunk_starts if start <= c < end]
        # One chunk without a count makes the total unknown (a partial sum would under-count).
        return sum(counts) if counts and None not in counts else None

    def _read_summary(self, buf, size):
        """Chunk offsets, schemas and channels from an intact summary section (else none)."""
        self._summary_start = size
        try:
            if size < 8 + 29 + 8 or buf[size - 8:size] != MAGIC:
                return
            o = size - 8 - 29
            if buf[o] != OP_FOOTER or _U64.unpack_from(buf, o + 1)[0] != 20:
                return
            start, _, _ = struct.unpack_from('<QQI', buf, o + 9)
            if not 8 <= start <= o:
                return
            chunks, p = [], start
            while p < o:
                op, length = buf[p], _U64.unpack_from(buf, p + 1)[0]
                if p + 9 + length > o:
                    return
                body = buf[p + 9:p + 9 + length]
                if op == OP_CHUNK_INDEX:
                    chunks.append(self._indexed_chunk(buf, body))
                elif op == OP_SCHEMA:
                    s = _parse_schema(body)
                    self._summary_schemas[s.id] = s
                elif op == OP_CHANNEL:
                    c = _parse_channel(body)
                    self._summary_channels[c.id] = c
                p += 9 + length
        except (struct.error, UnicodeDecodeError, IndexError):
            self._summary_channels, self._summary_schemas = {}, {}
            return
        self._summary_start = start
        self.chunk_starts = sorted(chunks)

    @staticmethod
    def _indexed_chunk(buf, body):
        """(chunk start, its message count from the message indexes, or None)."""
        chunk_start = _U64.unpack_from(body, 16)[0]
        n = _U32.unpack_from(body, 32)[0]
        if n == 0:
            # An empty map means no message index was written (the spec's "not available"),
            # not "no messages".
            return chunk_start, None
        count = 0
        try:
            for k in range(n // 10):
                _, offset = struct.unpack_from('<HQ', body, 36 + 10 * k)
                if buf[offset] != 0x07:
                    return chunk_start, None
                count += _U32.unpack_from(buf, offset + 9 + 2)[0] // 16
        except (struct.error, IndexError):
            return chunk_start, None
        return chunk_start, count

    # --- records --------------------------------------------------------------------------

    def _declare_channel(self, c):
        old = self.channels.get(c.id)
        if old is None:
            self.channels[c.id] = c
            self.counts.setdefault(c.id, 0)
            if self.wanted(c):
                self._wanted_ids[c.id] = c
        elif (old.topic, old.schema_id, old.message_encoding) != \
                (c.topic, c.schema_id, c.message_encoding):
            # An id names one channel in a file. Which of the two a later message is on
            # cannot be told: those messages are damage, not samples of the first topic.
            self._redeclared.add(c.id)
            raise struct.error(f'channel id {c.id} declared again as {c.topic[:80]!r} (it was '
                               f'{old.topic[:80]!r})')

    def _known_channel(self, cid):
        """Whether a channel id was declared (in the data so far, or in the summary)."""
        if cid in self.channels:
            return True
        c = self._summary_channels.get(cid)
        if c is None:
            return False
        if c.schema_id not in self.schemas and c.schema_id in self._summary_schemas:
            self.schemas[c.schema_id] = self._summary_schemas[c.schema_id]
        self._declare_channel(c)
        return True

    def _handle(self, op, body):
        if op == OP_MESSAGE:
            cid, _, log_time, _ = _MSG_HEAD.unpack_from(body, 0)
            if cid in self._redeclared:
                raise struct.error(f'message on channel id {cid}, declared as two channels')
            if not self._known_channel(cid):
                raise struct.error(f'message on undeclared channel {cid}')
            if log_time > MAX_LOG_TIME_NS:
                raise struct.error(f'log time {log_time} ns is past 2**63 - 1 (rosbag2 times '
                                   f'are int64)')
            self.counts[cid] = self.counts.get(cid, 0) + 1
            ch = self._wanted_ids.get(cid)
            if ch is not None:
                self.on_message(ch, log_time, bytes(body[22:]))
        elif op == OP_SCHEMA:
            s = _parse_schema(body)
            old = self.schemas.setdefault(s.id, s)
            if (old.name, old.encoding, old.data) != (s.name, s.encoding, s.data):
                raise struct.error(f'schema id {s.id} declared again as {s.name[:80]!r} (the '
                                   f'first declaration is kept)')
        elif op == OP_CHANNEL:
            self._declare_channel(_parse_channel(body))
        elif op == OP_HEADER:
            profile, o = _string(body, 0)
            library, _ = _string(body, o)
            self.header = {'profile': profile, 'library': library}
        elif op == OP_METADATA:
            name, o = _string(body, 0)
            self.metadata[name], _ = _map(body, o)

    def _chunk(self, buf, b0, b1, rec_start):
        """
        Read one chunk record; return where its contents end (b1 when its length is right).

        A chunk that cannot be used raises _Broken resuming at b1 or, when earlier, at the
        next chunk the summary lists or the scan finds: its length may be the damage, and
        b1 then lies in or beyond later chunks that are intact.
        """
        try:
            return self._chunk_contents(buf, b0, b1, rec_start)
        except _Broken as broken:
            broken.end = min(b1, self._resync(buf, len(buf), rec_start))
            raise

    def _chunk_contents(self, buf, b0, b1, rec_start):
        try:
            _, _, usize, crc = _CHUNK_HEAD.unpack_from(buf, b0)
            compression, o = _string(buf, b0 + 28)
            n = _U64.unpack_from(buf, o)[0]
            if o + 8 + n > b1:
                raise ValueError('its records run past the chunk')
            # A copy (slicing an mmap gives bytes), never a view: a view still referenced
            # when the walk ends (a traceback's frame, with the collector paused) makes
            # closing the mmap fail with BufferError.
            data = decompress_bounded(compression, buf[o + 8:o + 8 + n], usize,
                                      self.max_chunk_bytes)
        except (ValueError, struct.error, UnicodeDecodeError) as exc:
            raise _Broken(rec_start, f'chunk cannot be read: {exc}', b1) from None
        if crc and zlib.crc32(data) != crc:
            raise _Broken(rec_start, 'chunk CRC mismatch (corrupted data)', b1)
        before = sum(self.counts.values())
        try:
            self._chunk_records(bytes(data), rec_start)
        except _Broken as broken:
            raise _Broken(rec_start, broken.reason, b1,
                          recovered=sum(self.counts.values()) - before) from None
        except (struct.error, UnicodeDecodeError, IndexError) as exc:
            raise _Broken(rec_start, f'malformed record in chunk: {exc}', b1,
                          recovered=sum(self.counts.values()) - before) from None
        return o + 8 + n

    def _chunk_records(self, data, rec_start):
        """
        Read the records of one decompressed chunk (the reader's hot spot).

        The compiled walk (bag/record_walk.py) finds every record; the Schema and Channel
        records are then taken in file order, and the Message records between two of them
        in bulk, with the channels declared so far. The wanted messages are handed over when
        the chunk ends, or at the damage (what precedes it is not lost). Counted as one
        damage of the chunk, the chunk's other records kept: messages on undeclared
        channels, messages whose log time is past int64 (a time rosbag2 cannot have; read
        as int64 it would wrap to a wrong, negative one), and Schema, Channel or Metadata
        records that cannot be parsed (the walk found their framing intact, so the records
        after them are still where their lengths say). Records of other opcodes are skipped
        by the walk, as readers skip unknown records.
        """
        chunk = np.frombuffer(data, dtype=np.uint8)
        ops, starts, ends, cids, log_times, status, bad_op, _, n_short = walk_records(
            chunk, OP_MESSAGE)
        found = []          # (channel ids, log times, payload starts, payload ends) arrays
        skipped = {'undeclared': {}, 'redeclared': {}, 'late': 0, 'malformed': n_short,
                   'first': 'shorter than its fields' if n_short else None}
        others = np.flatnonzero(ops != OP_MESSAGE).tolist()
        first = 0
        try:
            for k in others + [len(ops)]:
                if k > first:
                    self._messages(cids[first:k], log_times[first:k], starts[first:k],
                                   ends[first:k], found, skipped)
                if k < len(ops) and ops[k] != OP_DATA_END:
                    try:
                        self._handle(int(ops[k]), data[starts[k]:ends[k]])
                    except (struct.error, UnicodeDecodeError, IndexError) as exc:
                        skipped['malformed'] += 1
                        skipped['first'] = skipped['first'] or \
                            f'opcode 0x{int(ops[k]):02x}: {exc}'
                first = k + 1
            if status == WALK_TRUNCATED_HEADER:
                raise _Broken(rec_start, 'truncated record header in chunk')
            if status == WALK_PAST_END:
                raise _Broken(rec_start, f'record (opcode 0x{bad_op:02x}) runs past the end '
                                         f'of the chunk')
            if status == WALK_SHORT_MESSAGE:
                raise _Broken(rec_start, 'message record shorter than its header')
            if status == WALK_TOO_MANY_DEFINITIONS:
                raise _Broken(rec_start, f'over {MAX_DEFINITIONS:,} Schema, Channel and '
                                         f'Metadata records in one chunk')
        finally:
            if found:
                self._deliver(data, chunk, found)
        reasons, lost = [], 0
        if skipped['undeclared']:
            ids = ', '.join(f'{c} ({n})' for c, n in sorted(skipped['undeclared'].items()))
            reasons.append(f'messages on undeclared channel ids (count): {ids}')
            lost += sum(skipped['undeclared'].values())
        if skipped['redeclared']:
            ids = ', '.join(f'{c} ({n})' for c, n in sorted(skipped['redeclared'].items()))
            reasons.append(f'messages on channel ids declared as two channels (count): {ids}')
            lost += sum(skipped['redeclared'].values())
        if skipped['late']:
            reasons.append(f"{skipped['late']} message(s) with a log time past 2**63 - 1 ns "
                           f"(rosbag2 times are int64)")
            lost += skipped['late']
        if skipped['malformed']:
            reasons.append(f"{skipped['malformed']:,} malformed Schema, Channel or Metadata "
                           f"record(s) skipped (first: {skipped['first']})")
        if reasons:
            self.damage.append(Damage(rec_start, rec_start, '; '.join(reasons), lost))

    def _messages(self, cids, log_times, starts, ends, found, skipped):
        """Count a run of Message records per channel; keep the wanted ones' offsets."""
        late = log_times > np.uint64(MAX_LOG_TIME_NS)
        if late.any():
            skipped['late'] += int(late.sum())
            cids, log_times, starts, ends = (a[~late] for a in (cids, log_times, starts, ends))
        counts, wanted = self.counts, self._wanted_ids
        ids, n_per_id = np.unique(cids, return_counts=True)
        keep = []
        for cid, n in zip(ids.tolist(), n_per_id.tolist()):
            if cid in self._redeclared:
                skipped['redeclared'][cid] = skipped['redeclared'].get(cid, 0) + n
                continue
            # A channel declared only in the summary is declared (and maybe wanted) by
            # _known_channel when its first message comes: ask whether it is wanted after.
            if cid in counts or self._known_channel(cid):
                counts[cid] += n
                if cid in wanted:
                    keep.append(cid)
            else:
                undeclared = skipped['undeclared']
                undeclared[cid] = undeclared.get(cid, 0) + n
        if keep:
            mine = np.isin(cids, keep) if len(keep) < len(ids) else slice(None)
            found.append((cids[mine], log_times[mine].astype(np.int64),
                          starts[mine] + MESSAGE_HEAD_BYTES, ends[mine]))

    def _deliver(self, data, chunk, found):
        wanted = self._wanted_ids
        cids, log_times, starts, ends = (np.concatenate(column) for column in zip(*found))
        if self.on_batch is None:
            view = memoryview(data)
            for cid, log_time, a, b in zip(cids.tolist(), log_times.tolist(), starts.tolist(),
                                           ends.tolist()):
                self.on_message(wanted[cid], log_time, view[a:b])
            return
        for cid in np.unique(cids).tolist():
            mine = cids == cid
            self.on_batch(wanted[cid], chunk, log_times[mine], starts[mine], ends[mine])


def _merged(damage):
    """Overlapping or touching damaged ranges as one (a corrupted length makes two)."""
    out = []
    for d in damage:
        last = out[-1] if out else None
        if last is not None and d.end > d.start and last.end > last.start \
                and d.start <= last.end:
            lost = None if last.messages_lost is None and d.messages_lost is None else \
                (last.messages_lost or 0) + (d.messages_lost or 0)
            out[-1] = Damage(last.start, max(last.end, d.end), last.reason, lost)
        else:
            out.append(d)
    return out
