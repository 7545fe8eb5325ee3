"""
sensor_msgs/JointState in its CDR encoding (pure: struct and numpy; no rclpy).

One decoder for the two readers of raw JointStates: the node's raw subscriptions (a driver
sends the same names and layout every time, so after the first message only the stamp and
the positions are read) and the bag replay (bag_io, which also reads whole blocks at once).
One writer, for the console simulator: fixed names, so each message is one struct.pack.
CdrFields lays out the fixed middle of such a payload (also for conversions'
DexterityEncoder), so that the alignment rules are written once.
"""

import operator
import struct

import numpy as np

# The encapsulation header of little-endian plain CDR (what rclpy and Fast DDS write).
CDR_LE_HEADER = b'\x00\x01\x00\x00'
# The buffer offset after the header and a builtin_interfaces/Time stamp.
AFTER_STAMP = 12


def _align(o, n):
    # CDR aligns relative to the payload after the 4-byte encapsulation header.
    return 4 + ((o - 4 + n - 1) // n) * n


class TooManyNames(ValueError):
    """A JointState that declares more joint names than the reader accepts."""


def _cdr_string(buf, start, length, what):
    """Return the CDR string of ``length`` bytes (its NUL included) at ``start``."""
    # A CDR string is its characters, then the NUL its length counts, and no NUL before.
    # rclpy reads a damaged one leniently (the byte that replaced the NUL kept as a
    # character, the characters after an early NUL dropped): refused here, not guessed at.
    raw = bytes(buf[start:start + length])
    if raw[-1] != 0 or 0 in raw[:-1]:
        raise ValueError(f'{what} is not a NUL-terminated string')
    return raw[:-1].decode('utf-8')


def decode_joint_state(buf, max_names=None):
    """
    Decode one JointState CDR payload into a dict; ValueError if it is malformed.

    Fields: sec, nanosec, frame_id, name (list), position, velocity, effort (float arrays),
    and for the bulk decoder: ``offsets`` of the float arrays and ``content``, the byte ranges
    that carry structure (lengths, counts, strings). Padding and any bytes after the last
    field are not content: Fast DDS leaves them uninitialised (rclpy's serialize_message
    output often ends with slack bytes), so they may differ between equal messages.
    """
    try:
        if len(buf) < 8 or buf[0] != 0 or buf[1] not in (0, 1):
            raise ValueError('not a CDR payload (bad encapsulation header)')
        little = buf[1] == 1
        e = '<' if little else '>'
        content = [(0, 4)]
        sec, nsec = struct.unpack_from(e + 'iI', buf, 4)
        n = struct.unpack_from(e + 'I', buf, 12)[0]
        if 16 + n > len(buf):
            raise ValueError('frame_id runs past the end')
        frame_id = _cdr_string(buf, 16, n, 'frame_id') if n else ''
        content.append((12, 16 + n))
        o = _align(16 + n, 4)
        count = struct.unpack_from(e + 'I', buf, o)[0]
        content.append((o, o + 4))
        o += 4
        if count > len(buf):
            raise ValueError('name count larger than the message')
        if max_names is not None and count > max_names:
            raise TooManyNames(f'{count} joint names (more than {max_names})')
        names = []
        for _ in range(count):
            o = _align(o, 4)
            k = struct.unpack_from(e + 'I', buf, o)[0]
            if o + 4 + k > len(buf) or k == 0:
                raise ValueError('joint name runs past the end')
            names.append(_cdr_string(buf, o + 4, k, 'joint name'))
            content.append((o, o + 4 + k))
            o += 4 + k
        arrays, offsets = [], []
        for _ in range(3):
            o = _align(o, 4)
            k = struct.unpack_from(e + 'I', buf, o)[0]
            content.append((o, o + 4))
            o += 4
            if k:
                o = _align(o, 8)
            if o + 8 * k > len(buf):
                raise ValueError('float array runs past the end')
            offsets.append((o, k))
            arrays.append(np.frombuffer(buf, dtype=e + 'f8', count=k, offset=o).copy())
            o += 8 * k
    except (struct.error, UnicodeDecodeError) as exc:
        raise ValueError(f'malformed JointState: {exc}') from None
    return {'sec': sec, 'nanosec': nsec, 'frame_id': frame_id, 'name': names,
            'position': arrays[0], 'velocity': arrays[1], 'effort': arrays[2],
            'offsets': offsets, 'content': content, 'little_endian': little}


class JointStateReader:
    """
    Read one stream's raw JointState payloads into plain values.

    The first payload, and any whose structure differs from the last one's, is decoded in
    full (:func:`decode_joint_state`); a payload of the same length whose structural bytes
    (lengths, counts, frame id, names; not padding) equal the template's shares its names,
    and only its stamp and float arrays are read: ~1 us instead of rclpy's ~20 us to build a
    JointState object. A payload declaring more than ``max_names`` names raises
    TooManyNames before they are read; a malformed one raises ValueError.
    """

    def __init__(self, max_names: int = 1000):
        self._template = None
        self.max_names = max_names

    def read(self, buf):
        """Return (sec, nanosec, names (tuple), positions, velocities, efforts) of a payload."""
        t = self._template
        if t is not None and len(buf) == t.size:
            # One unpack of the whole payload: the structural chunks, the stamp, the arrays.
            v = t.unpack(buf)
            if t.structure(v) == t.reference:
                (p, q), (r, s), (u, w) = t.arrays
                return v[t.stamp], v[t.stamp + 1], t.names, v[p:q], v[r:s], v[u:w]
        d = decode_joint_state(buf, self.max_names)
        names = tuple(d['name'])
        self._template = _Template(buf, d, names) if d['little_endian'] else None
        return (d['sec'], d['nanosec'], names, tuple(d['position'].tolist()),
                tuple(d['velocity'].tolist()), tuple(d['effort'].tolist()))


class _Template:
    """
    The layout of one little-endian JointState payload, for reading the next ones alike.

    One struct spans the whole payload: each structural byte range (``content`` of
    :func:`decode_joint_state`) as a bytes chunk, the stamp, the float arrays; padding and
    slack skipped. A later payload of the same size is read by one unpack, and has this one's
    structure when its chunks equal ``reference``.
    """

    def __init__(self, buf, decoded, names):
        pieces = [(a, b, 'chunk') for a, b in _merged(decoded['content'])]
        pieces.append((4, AFTER_STAMP, 'stamp'))
        pieces += [(o, o + 8 * k, k) for o, k in decoded['offsets']]
        fmt, pos, chunks, self.arrays, self.stamp = ['<'], 0, [], [], 0
        index = 0                                 # of the next value in the unpacked tuple
        for a, b, kind in sorted(pieces, key=lambda piece: piece[0]):
            if a > pos:
                fmt.append(f'{a - pos}x')
            if kind == 'chunk':
                fmt.append(f'{b - a}s')
                chunks.append(index)
                index += 1
            elif kind == 'stamp':
                fmt.append('iI')
                self.stamp = index
                index += 2
            else:                                 # a float array of `kind` values
                fmt.append(f'{kind}d' if kind else '')
                self.arrays.append((index, index + kind))
                index += kind
            pos = max(pos, b)
        if len(buf) > pos:
            fmt.append(f'{len(buf) - pos}x')
        self.size = len(buf)
        self.unpack = struct.Struct(''.join(fmt)).unpack
        # itemgetter of two or more indices returns a tuple (there are always two chunks:
        # the encapsulation header and the frame id's length).
        self.structure = operator.itemgetter(*chunks)
        self.reference = self.structure(self.unpack(bytes(buf)))
        self.names = names


class CdrFields:
    """
    The fixed middle of a little-endian CDR payload, built field by field.

    ``offset`` is where the fields start in the whole buffer, encapsulation header included
    (``_align`` measures alignment from the end of that header, as the decoder does); each
    field may be followed by the padding that aligns the next one. Used by the hand
    serializers of fixed-layout messages.
    """

    def __init__(self, offset: int):
        self.data = b''
        self.offset = offset

    def _put(self, chunk: bytes, align_next: int):
        self.data += chunk
        self.offset += len(chunk)
        pad = _align(self.offset, align_next) - self.offset
        self.data += b'\0' * pad
        self.offset += pad

    def string(self, text: str, align_next: int = 4):
        """Append a string: uint32 length (with the NUL), the UTF-8 bytes, the NUL."""
        raw = text.encode('utf-8') + b'\0'
        self._put(struct.pack('<I', len(raw)) + raw, align_next)

    def count(self, n: int, align_next: int = 4):
        """Append a sequence length (uint32)."""
        self._put(struct.pack('<I', n), align_next)


class JointStateWriter:
    """
    Serializes JointStates of fixed joint names and frame id: (stamp, positions) -> CDR.

    Little-endian CDR as rosidl lays it out: the stamp, the frame id, the names (prepared
    once), the positions (aligned to 8 bytes in the payload), then empty velocity and effort.
    One struct.pack (~1 us) where building a JointState and letting rclpy convert and
    serialize it costs ~10 us; the simulator sends 4,000 a second at 1 kHz per stream.
    Tests check the result against rclpy's serialize_message and deserialize_message.
    """

    def __init__(self, names, frame_id: str = ''):
        self.names = tuple(names)
        n = len(self.names)
        fields = CdrFields(AFTER_STAMP)
        fields.string(frame_id)
        fields.count(n)
        for name in self.names:
            fields.string(name)
        fields.count(n, 8 if n else 1)
        self._struct = struct.Struct(f'<4siI{len(fields.data)}s{n}dII')
        self._head = fields.data

    def write(self, stamp_ns: int, positions) -> bytes:
        """Return the payload of one message (stamp [ns]; positions in the order of ``names``)."""
        if len(positions) != len(self.names):
            raise ValueError(f'{len(positions)} positions for {len(self.names)} names')
        sec, nanosec = divmod(stamp_ns, 1_000_000_000)
        return self._struct.pack(CDR_LE_HEADER, sec, nanosec, self._head, *positions, 0, 0)


def _merged(ranges):
    """Adjacent byte ranges joined (fewer comparisons per message)."""
    out = []
    for a, b in sorted(ranges):
        if out and a <= out[-1][1]:
            out[-1] = (out[-1][0], max(out[-1][1], b))
        else:
            out.append((a, b))
    return out
