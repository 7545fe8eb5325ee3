"""
Writing rosbag2 bags (MCAP storage, profile ``ros2``, ``cdr`` messages) as rosbag2 does.

A bag is a folder ``DIR/metadata.yaml`` + ``DIR/DIR_0.mcap`` (what ``ros2 bag record -s mcap``
makes), or a single ``.mcap``. Topics are fully qualified; every channel carries its offered
QoS profiles and its RIHS01 type hash, every schema the ``ros2msg`` definition with its
dependencies, and the file the ``rosbag2`` metadata record, an indexed summary (chunk and
message indexes, statistics) and a footer. Messages are written in blocks: ``write_samples``
takes per-topic (k, L) payload arrays and lays out the records of a whole block with numpy,
so that a replay's million outputs cost arrays, not a million Python calls. The bag is
written under a temporary name and renamed into place by ``close()``; an interrupted or
failed write (``abort()``, or an exception inside ``with``) leaves nothing under the final
name.
"""

import os
import shutil
import struct
import tempfile
import zlib

import numpy as np
import yaml

from sinaflex_master_analysis.bag.cdr import message_definition, type_hash

MAGIC = b'\x89MCAP0\r\n'
PROFILE = 'ros2'
LIBRARY = 'sinaflex_master_analysis'
_REC = struct.Struct('<BQ')
_MSG_DTYPE_HEAD = [('op', 'u1'), ('length', '<u8'), ('channel', '<u2'), ('sequence', '<u4'),
                   ('log_time', '<u8'), ('publish_time', '<u8')]
_MSG_HEAD_SIZE = 31         # opcode, record length, then the message record's 22 bytes
_INFINITE = {'sec': 9223372036, 'nsec': 854775807}


def qos_profile(reliability='reliable', depth=10, durability='volatile'):
    """One offered QoS profile in rosbag2's version-9 form (enum names, infinite times)."""
    return {'history': 'keep_last', 'depth': int(depth), 'reliability': reliability,
            'durability': durability, 'deadline': dict(_INFINITE),
            'lifespan': dict(_INFINITE), 'liveliness': 'automatic',
            'liveliness_lease_duration': dict(_INFINITE),
            'avoid_ros_namespace_conventions': False}


def _string(text):
    raw = text.encode('utf-8')
    return struct.pack('<I', len(raw)) + raw


def _map(pairs):
    body = b''.join(_string(k) + _string(v) for k, v in pairs.items())
    return struct.pack('<I', len(body)) + body


def _record(op, body):
    return _REC.pack(op, len(body)) + body


class _Topic:
    def __init__(self, cid, topic, type_name, schema_id, qos):
        self.id, self.topic, self.type_name, self.schema_id = cid, topic, type_name, schema_id
        self.qos = qos
        self.count = 0
        self.hash = type_hash(type_name)


class BagWriter:
    """
    A rosbag2 bag being written: ``add_topic``, then ``write_samples`` or ``write``, ``close``.

    ``path`` is the bag folder (layout 'folder', rosbag2's default) or the .mcap file
    (layout 'file'). ``progress(n)`` is called with the number of messages written.
    """

    def __init__(self, path, layout='folder', chunk_size=1 << 20, compression='zstd',
                 level=1, progress=None):
        if layout not in ('folder', 'file'):
            raise ValueError(f'layout {layout!r}: folder or file')
        self.path = os.path.abspath(path)
        self.layout = layout
        self.name = os.path.basename(os.path.normpath(self.path))
        parent = os.path.dirname(self.path)
        if os.path.lexists(self.path):
            raise FileExistsError(f'{path}: already exists')
        if layout == 'folder':
            self._tmp = tempfile.mkdtemp(prefix=f'.{self.name}.', suffix='.partial', dir=parent)
            self.file_name = f'{self.name}_0.mcap'
            self._file_path = os.path.join(self._tmp, self.file_name)
        else:
            fd, self._tmp = tempfile.mkstemp(prefix=f'.{self.name}.', suffix='.partial',
                                             dir=parent)
            os.close(fd)
            self.file_name = self.name
            self._file_path = self._tmp
        self._f = open(self._file_path, 'wb')
        self.chunk_size = int(chunk_size)
        if compression == 'zstd':
            import zstandard
            self._compress = zstandard.ZstdCompressor(level=level).compress
        elif compression == 'lz4':
            import lz4.frame
            self._compress = lz4.frame.compress
        elif compression in ('', 'none'):
            compression, self._compress = '', None
        else:
            raise ValueError(f'compression {compression!r}: zstd, lz4 or none')
        self.compression = compression
        self.progress = progress
        self._schemas = {}               # type name -> (id, record)
        self._topics = {}                # topic -> _Topic
        self._by_id = {}
        self._chunk_indexes = []
        self._pending = []               # pieces of the current chunk's records
        self._pending_size = 0
        self._pending_index = {}         # channel id -> [(log_times, offsets)]
        self._pending_span = None
        self._t0 = self._t1 = None
        self._closed = False
        self._write(MAGIC + _record(0x01, _string(PROFILE) + _string(LIBRARY)))

    # --- topics ---------------------------------------------------------------------------

    def add_topic(self, topic, type_name, qos=None):
        """Declare a topic (fully qualified name) of a message type; returns its channel id."""
        if not topic.startswith('/'):
            raise ValueError(f'topic {topic!r}: rosbag2 records fully qualified names')
        if topic in self._topics:
            t = self._topics[topic]
            if t.type_name != type_name:
                raise ValueError(f'topic {topic} already carries {t.type_name}')
            return t.id
        self._flush_chunk()
        if type_name not in self._schemas:
            sid = len(self._schemas) + 1
            body = (struct.pack('<H', sid) + _string(type_name) + _string('ros2msg')
                    + _string_bytes(message_definition(type_name).encode('utf-8')))
            self._schemas[type_name] = (sid, _record(0x03, body))
            self._write(self._schemas[type_name][1])
        cid = len(self._topics) + 1
        t = _Topic(cid, topic, type_name, self._schemas[type_name][0],
                   list(qos) if qos else [qos_profile()])
        self._topics[topic] = self._by_id[cid] = t
        self._write(self._channel_record(t))
        return cid

    def _channel_record(self, t):
        meta = {'offered_qos_profiles': yaml.safe_dump(t.qos, sort_keys=False).strip(),
                'topic_type_hash': t.hash}
        body = (struct.pack('<HH', t.id, t.schema_id) + _string(t.topic) + _string('cdr')
                + _map(meta))
        return _record(0x04, body)

    @property
    def topic_counts(self):
        """Messages written per topic so far."""
        return {t.topic: t.count for t in self._topics.values()}

    # --- messages -------------------------------------------------------------------------

    def write(self, cid, log_time_ns, payload):
        """One message (its CDR bytes) on channel ``cid``."""
        row = np.frombuffer(bytes(payload), dtype=np.uint8).reshape(1, -1)
        self.write_samples(np.array([log_time_ns], np.int64), [(cid, row)])

    def write_samples(self, log_times_ns, channels):
        """
        Write k samples, each one message per channel.

        Sample i is one message per (cid, payloads) in ``channels`` (in that order), all at
        log_times_ns[i]; payloads is a (k, L) uint8 array.

        The samples' records go into the file in the order given, whole samples per chunk.
        Readers that want log-time order across topics get it from the chunk and message
        indexes (as for any MCAP): a caller interleaving several streams passes them in short
        time windows, so that neighbouring chunks overlap in time only a little.
        """
        log_times = np.asarray(log_times_ns, np.int64)
        k = len(log_times)
        if k == 0:
            return
        rows, where, cids = self._records(log_times, channels)
        size = rows.shape[1]
        i = 0
        while i < k:
            room = max(self.chunk_size - self._pending_size, size)
            j = min(k, i + max(1, room // size))
            begin = self._pending_size + size * np.arange(j - i, dtype=np.int64)
            self._pending.append(rows[i:j].tobytes())
            self._pending_size += size * (j - i)
            for cid, w in zip(cids, where):
                self._pending_index.setdefault(cid, []).append((log_times[i:j], begin + w))
            lo, hi = int(log_times[i:j].min()), int(log_times[i:j].max())
            span = self._pending_span
            self._pending_span = (lo, hi) if span is None else (min(span[0], lo),
                                                                max(span[1], hi))
            self._t0 = lo if self._t0 is None else min(self._t0, lo)
            self._t1 = hi if self._t1 is None else max(self._t1, hi)
            if self.progress is not None:
                self.progress((j - i) * len(cids))
            if self._pending_size >= self.chunk_size:
                self._flush_chunk()
            i = j

    def _records(self, log_times, channels):
        """
        Lay out the (k, R) record bytes of k samples (one message record per channel each).

        Returns them, where each channel's record starts inside a row, and the channel ids.
        """
        k = len(log_times)
        widths, where, o = [], [], 0
        for cid, payloads in channels:
            if cid not in self._by_id:
                raise KeyError(f'channel {cid} was not added')
            if payloads.ndim != 2 or payloads.shape[0] != k or payloads.dtype != np.uint8:
                raise ValueError(f'channel {cid}: payloads must be ({k}, L) uint8')
            where.append(o)
            widths.append(payloads.shape[1])
            o += _MSG_HEAD_SIZE + payloads.shape[1]
        rows = np.empty((k, o), np.uint8)
        head = np.empty(k, np.dtype(_MSG_DTYPE_HEAD))
        for (cid, payloads), w, width in zip(channels, where, widths):
            t = self._by_id[cid]
            head['op'] = 0x05
            head['length'] = 22 + width
            head['channel'] = cid
            head['sequence'] = (t.count + np.arange(k)) & 0xFFFFFFFF
            head['log_time'] = log_times
            head['publish_time'] = log_times
            rows[:, w:w + _MSG_HEAD_SIZE] = head.view(np.uint8).reshape(k, _MSG_HEAD_SIZE)
            rows[:, w + _MSG_HEAD_SIZE:w + _MSG_HEAD_SIZE + width] = payloads
            t.count += k
        return rows, where, [cid for cid, _ in channels]

    def _flush_chunk(self):
        if not self._pending:
            return
        data = b''.join(self._pending)
        crc = zlib.crc32(data)
        packed = self._compress(data) if self._compress else data
        t0, t1 = self._pending_span
        chunk_start = self._f.tell()
        head = struct.pack('<QQQI', t0, t1, len(data), crc) + _string(self.compression)
        self._f.write(_REC.pack(0x06, len(head) + 8 + len(packed)) + head
                      + struct.pack('<Q', len(packed)))
        self._f.write(packed)
        chunk_end = self._f.tell()
        index_offsets = {}
        for cid in sorted(self._pending_index):
            times = np.concatenate([t for t, _ in self._pending_index[cid]])
            offs = np.concatenate([o for _, o in self._pending_index[cid]])
            order = np.lexsort((offs, times))
            pairs = np.empty((len(times), 2), '<u8')
            pairs[:, 0], pairs[:, 1] = times[order], offs[order]
            index_offsets[cid] = self._f.tell()
            body = struct.pack('<HI', cid, pairs.nbytes) + pairs.tobytes()
            self._f.write(_record(0x07, body))
        index_end = self._f.tell()
        idx_map = b''.join(struct.pack('<HQ', c, o) for c, o in index_offsets.items())
        self._chunk_indexes.append(
            struct.pack('<QQQQ', t0, t1, chunk_start, chunk_end - chunk_start)
            + struct.pack('<I', len(idx_map)) + idx_map
            + struct.pack('<Q', index_end - chunk_end) + _string(self.compression)
            + struct.pack('<QQ', len(packed), len(data)))
        self._pending, self._pending_size, self._pending_index = [], 0, {}
        self._pending_span = None

    def _write(self, data):
        self._f.write(data)

    # --- closing --------------------------------------------------------------------------

    def bag_metadata(self):
        """Return rosbag2's bag information (metadata.yaml's rosbag2_bagfile_information)."""
        t0, t1 = self._t0 or 0, self._t1 or 0
        count = sum(t.count for t in self._topics.values())
        return {
            'version': 9, 'storage_identifier': 'mcap',
            'duration': {'nanoseconds': int(t1 - t0)},
            'starting_time': {'nanoseconds_since_epoch': int(t0)},
            'message_count': int(count),
            'topics_with_message_count': [
                {'topic_metadata': {'name': t.topic, 'type': t.type_name,
                                    'serialization_format': 'cdr',
                                    'offered_qos_profiles': t.qos,
                                    'type_description_hash': t.hash},
                 'message_count': int(t.count)} for t in self._topics.values()],
            'compression_format': '', 'compression_mode': '',
            'relative_file_paths': [self.file_name],
            'files': [{'path': self.file_name,
                       'starting_time': {'nanoseconds_since_epoch': int(t0)},
                       'duration': {'nanoseconds': int(t1 - t0)},
                       'message_count': int(count)}],
            'custom_data': {}, 'ros_distro': 'jazzy'}

    def close(self):
        """
        Finish the file (metadata record, summary, footer) and move the bag into place.

        returns its path.
        """
        if self._closed:
            return self.path
        try:
            self._finish()
        except BaseException:
            self.abort()
            raise
        self._closed = True
        return self.path

    def _finish(self):
        self._flush_chunk()
        info = self.bag_metadata()
        f = self._f
        meta_start = f.tell()
        f.write(_record(0x0C, _string('rosbag2') + _map(
            {'serialized_metadata': yaml.safe_dump(info, sort_keys=False)})))
        meta_end = f.tell()
        f.write(_record(0x0F, struct.pack('<I', 0)))
        summary_start = f.tell()
        groups = []
        start = f.tell()
        for _, rec in self._schemas.values():
            f.write(rec)
        groups.append((0x03, start, f.tell()))
        start = f.tell()
        for t in self._topics.values():
            f.write(self._channel_record(t))
        groups.append((0x04, start, f.tell()))
        start = f.tell()
        stats = {t.id: t.count for t in self._topics.values()}
        smap = b''.join(struct.pack('<HQ', c, n) for c, n in sorted(stats.items()))
        f.write(_record(0x0B, struct.pack('<QHIIII', sum(stats.values()), len(self._schemas),
                                          len(self._topics), 0, 1, len(self._chunk_indexes))
                        + struct.pack('<QQ', self._t0 or 0, self._t1 or 0)
                        + struct.pack('<I', len(smap)) + smap))
        groups.append((0x0B, start, f.tell()))
        start = f.tell()
        for rec in self._chunk_indexes:
            f.write(_record(0x08, rec))
        groups.append((0x08, start, f.tell()))
        start = f.tell()
        f.write(_record(0x0D, struct.pack('<QQ', meta_start, meta_end - meta_start)
                        + _string('rosbag2')))
        groups.append((0x0D, start, f.tell()))
        offsets_start = f.tell()
        for op, a, b in groups:
            if b > a:
                f.write(_record(0x0E, struct.pack('<BQQ', op, a, b - a)))
        f.write(_record(0x02, struct.pack('<QQI', summary_start, offsets_start, 0)))
        f.write(MAGIC)
        f.close()
        if self.layout == 'folder':
            with open(os.path.join(self._tmp, 'metadata.yaml'), 'w', encoding='utf-8') as m:
                yaml.safe_dump({'rosbag2_bagfile_information': info}, m, sort_keys=False)
        os.rename(self._tmp, self.path)

    def abort(self):
        """Drop everything written (nothing is left under the final name or the temporary)."""
        self._closed = True
        try:
            self._f.close()
        except OSError:
            pass
        if self.layout == 'folder':
            shutil.rmtree(self._tmp, ignore_errors=True)
        elif os.path.exists(self._tmp):
            os.remove(self._tmp)

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        if exc_type is None:
            self.close()
        else:
            self.abort()
        return False


def _string_bytes(raw):
    return struct.pack('<I', len(raw)) + raw
