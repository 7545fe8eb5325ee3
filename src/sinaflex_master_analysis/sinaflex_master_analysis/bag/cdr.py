"""
Message definitions and CDR encoding of fixed-layout messages, from the installed .msg files.

No ROS client library: the definitions are read from the message packages' ``share/<pkg>/msg``
folders (the .msg text for the schema rosbag2 embeds, the .json for the RIHS01 type
description hash Jazzy records). ``FixedLayout`` computes the little-endian CDR layout of a
message whose strings and sequence lengths are the same in every message of a topic (the
node's outputs: fixed frame id, handle name and array sizes), so that a whole block of
messages is encoded as one numpy structured array: one column assignment per field instead
of one serializer call per message. The tests compare its bytes with rosbags' and rclpy's
serializers.
"""

from functools import lru_cache
import json
import os
import re

import numpy as np

PRIMITIVES = {'bool': '?', 'byte': 'u1', 'char': 'u1', 'int8': 'i1', 'uint8': 'u1',
              'int16': '<i2', 'uint16': '<u2', 'int32': '<i4', 'uint32': '<u4',
              'int64': '<i8', 'uint64': '<u8', 'float32': '<f4', 'float64': '<f8'}
STRINGS = ('string', 'wstring')
CDR_LE_HEADER = b'\x00\x01\x00\x00'
_FIELD = re.compile(r'^([A-Za-z0-9_/]+)(<=\d+)?(\[(<=)?(\d*)\])?\s+([A-Za-z0-9_]+)')


class DefinitionError(LookupError):
    """A message type whose definition is not installed or cannot be parsed."""


def _share_dirs():
    dirs = []
    for prefix in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep):
        if prefix:
            dirs.append(os.path.join(prefix, 'share'))
    return dirs


def _split_type(type_name):
    """('pkg', 'Name') of 'pkg/msg/Name' or 'pkg/Name'."""
    parts = type_name.split('/')
    if len(parts) == 3 and parts[1] == 'msg':
        return parts[0], parts[2]
    if len(parts) == 2:
        return parts[0], parts[1]
    raise DefinitionError(f'{type_name!r}: not a message type name (pkg/msg/Name)')


@lru_cache(maxsize=None)
def _find(type_name, ext):
    pkg, name = _split_type(type_name)
    for share in _share_dirs():
        path = os.path.join(share, pkg, 'msg', f'{name}.{ext}')
        if os.path.isfile(path):
            return path
    raise DefinitionError(f'{pkg}/msg/{name}.{ext} is not installed (AMENT_PREFIX_PATH)')


@lru_cache(maxsize=None)
def msg_text(type_name):
    """Return the .msg text of a message type."""
    with open(_find(type_name, 'msg'), encoding='utf-8') as f:
        return f.read()


@lru_cache(maxsize=None)
def type_hash(type_name):
    """Return the RIHS01 type description hash of a message type (as rosbag2 records it)."""
    pkg, name = _split_type(type_name)
    with open(_find(type_name, 'json'), encoding='utf-8') as f:
        hashes = json.load(f).get('type_hashes', [])
    for h in hashes:
        if h.get('type_name') == f'{pkg}/msg/{name}':
            return h['hash_string']
    raise DefinitionError(f'{pkg}/msg/{name}.json holds no type hash for the type')


@lru_cache(maxsize=None)
def fields_of(type_name):
    """
    Return the fields of a message type: (name, base type, array kind, array length) in order.

    ``base type`` is a primitive, 'string', or a full 'pkg/msg/Name'; ``array kind`` is
    None, 'fixed' or 'sequence' (bounded or not). Constants and comments are skipped.
    """
    pkg, _ = _split_type(type_name)
    out = []
    for line in msg_text(type_name).splitlines():
        line = line.split('#', 1)[0].strip()
        if not line:
            continue
        m = _FIELD.match(line)
        if m is None:
            raise DefinitionError(f'{type_name}: cannot parse {line!r}')
        base, _, array, bounded, size, name = m.groups()
        if '=' in line[m.end():].split()[:1] or line[m.end():].lstrip().startswith('='):
            continue                                        # a constant
        if base == 'Header':
            base = 'std_msgs/msg/Header'
        elif base not in PRIMITIVES and base not in STRINGS:
            p, _, n = base.rpartition('/')
            base = f'{p or pkg}/msg/{n}'
        kind = None
        if array is not None:
            kind = 'fixed' if size and not bounded else 'sequence'
        out.append((name, base, kind, int(size) if kind == 'fixed' else None))
    return tuple(out)


def message_definition(type_name):
    """Return the schema text rosbag2 embeds: the .msg, then each dependency (``MSG: pkg/N``)."""
    # Breadth first, in order of appearance, as rosbag2's local definition source lists them.
    seen, order, queue = {type_name}, [], [type_name]
    while queue:
        for _, base, _, _ in fields_of(queue.pop(0)):
            if base in PRIMITIVES or base in STRINGS or base in seen:
                continue
            seen.add(base)
            order.append(base)
            queue.append(base)
    sep = '=' * 80
    parts = [msg_text(type_name).rstrip('\n')]
    for dep in order:
        pkg, name = _split_type(dep)
        parts.append(f'{sep}\nMSG: {pkg}/{name}\n{msg_text(dep).rstrip()}')
    return '\n'.join(parts) + '\n'


def _align(offset, n):
    # CDR aligns relative to the payload after the 4-byte encapsulation header.
    return 4 + ((offset - 4 + n - 1) // n) * n


class FixedLayout:
    """
    The CDR layout of one message type whose strings and sequence lengths are fixed.

    ``constants`` maps a dotted field path to the value every message carries: a string for
    a string field (``header.frame_id``), a list of strings for a string sequence, and an
    int for the length of a numeric sequence (``position``: 1). Every other field is a column:
    ``columns`` lists (path, dtype, count); ``encode(n, values)`` takes one array per column
    ((n,) or (n, count)) and returns the (n, size) uint8 payloads.
    """

    def __init__(self, type_name, constants=None):
        self.type_name = type_name
        self._constants = dict(constants or {})
        self._used = set()
        self._template = bytearray(CDR_LE_HEADER)
        self._fields = []            # (path, dtype, count, offset)
        self._walk(type_name, '')
        unused = set(self._constants) - self._used
        if unused:
            raise DefinitionError(f'{type_name}: no field {sorted(unused)} to hold a constant')
        self.size = len(self._template)
        names = [p for p, _, _, _ in self._fields]
        formats = [(dt, (c,)) if c != 1 else dt for _, dt, c, _ in self._fields]
        self.dtype = np.dtype({'names': names, 'formats': formats,
                               'offsets': [o for _, _, _, o in self._fields],
                               'itemsize': self.size})
        self.columns = [(p, dt, c) for p, dt, c, _ in self._fields]
        self.template = bytes(self._template)

    def _pad(self, n):
        end = _align(len(self._template), n)
        self._template.extend(b'\0' * (end - len(self._template)))

    def _constant(self, path):
        if path not in self._constants:
            raise DefinitionError(f'{self.type_name}: {path} varies in length; give its '
                                  f'value (or length) as a constant')
        self._used.add(path)
        return self._constants[path]

    def _string(self, text):
        raw = str(text).encode('utf-8') + b'\0'
        self._pad(4)
        self._template.extend(len(raw).to_bytes(4, 'little') + raw)

    def _column(self, path, base, count):
        dt = np.dtype(PRIMITIVES[base])
        self._pad(dt.itemsize)
        self._fields.append((path, dt.str if dt.itemsize > 1 else dt.char, count,
                             len(self._template)))
        self._template.extend(b'\0' * (dt.itemsize * count))

    def _walk(self, type_name, prefix):
        for name, base, kind, size in fields_of(type_name):
            path = prefix + name
            if kind == 'sequence':
                value = self._constant(path)
                items = value if isinstance(value, (list, tuple)) else None
                n = len(items) if items is not None else int(value)
                self._pad(4)
                self._template.extend(n.to_bytes(4, 'little'))
                if base in STRINGS:
                    if items is None:
                        raise DefinitionError(f'{path}: give the strings of the sequence')
                    for item in items:
                        self._string(item)
                elif base in PRIMITIVES:
                    if n:
                        self._column(path, base, n)
                else:
                    for k in range(n):
                        self._walk(base, f'{path}.{k}.')
            elif base in STRINGS:
                count = size if kind == 'fixed' else None
                value = self._constant(path)
                for item in (value if count else [value]):
                    self._string(item)
            elif base in PRIMITIVES:
                self._column(path, base, size if kind == 'fixed' else 1)
            elif kind == 'fixed':
                for k in range(size):
                    self._walk(base, f'{path}.{k}.')
            else:
                self._walk(base, path + '.')

    def encode(self, n, values):
        """(n, size) uint8: n messages, every column from ``values`` (path -> array)."""
        missing = [p for p, _, _ in self.columns if p not in values]
        if missing:
            raise KeyError(f'{self.type_name}: no values for {missing}')
        rows = np.empty(n, dtype=self.dtype)
        flat = rows.view(np.uint8).reshape(n, self.size)
        flat[:] = np.frombuffer(self.template, dtype=np.uint8)
        for path, _, _ in self.columns:
            rows[path] = values[path]
        return flat
