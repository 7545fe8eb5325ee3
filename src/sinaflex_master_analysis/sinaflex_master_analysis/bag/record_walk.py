"""
Walk the records of one decompressed MCAP chunk (numba-compiled, cached on disk).

A chunk of a 1 kHz recording holds ~5,000 records; walking them one ``struct.unpack`` at a
time was the reader's largest cost (~1.5 us a record). Each record's length gives the next
one's offset, so the walk is a sequential loop: compiled, it costs nanoseconds a record. The
MCAP layout of a record: opcode (u8), body length (u64 LE), body; a Message body starts with
channel id (u16), sequence (u32), log time (u64), publish time (u64), then the payload.
``NUMBA_DISABLE_JIT=1`` runs the same loop interpreted.
"""

from numba import njit
import numpy as np

WALK_OK = 0
WALK_TRUNCATED_HEADER = 1       # fewer than 9 bytes left for an opcode and a length
WALK_PAST_END = 2               # a record's length runs past the end of the chunk
WALK_SHORT_MESSAGE = 3          # a Message body shorter than its 22-byte header
WALK_TOO_MANY_DEFINITIONS = 4   # over max_definitions Schema/Channel/Metadata records
MESSAGE_HEAD_BYTES = 22
OP_SCHEMA, OP_CHANNEL, OP_METADATA = 0x03, 0x04, 0x0C
MAX_DEFINITIONS = 1 << 17       # 2 x 65,536 ids: more in one chunk is garbage, not a bag


@njit(cache=True)
def _u64(data, o):
    value = np.uint64(0)
    for k in range(8):
        value |= np.uint64(data[o + k]) << np.uint64(8 * k)
    return value


@njit(cache=True)
def walk_records(data, op_message, max_definitions=MAX_DEFINITIONS):
    """
    Return the records of a chunk up to its end or its first malformed record.

    ``data``: the decompressed chunk (uint8 array). Returns (opcodes, body starts, body ends,
    channel ids, log times [ns], status, opcode at the failure, records skipped, records
    too short): one entry per Message, Schema, Channel or Metadata record in file order
    (channel id and log time are those of Message records, 0 for others); ``status`` is
    WALK_OK or the reason the walk stopped (the failing record's opcode beside it),
    everything before it returned. Records of other opcodes (not allowed in a chunk, or
    unknown: readers skip them) are only counted, as are Schema, Channel and Metadata
    records too short to be well formed: a hostile chunk of 9-byte records then costs no
    memory and no Python call per record, and at most ``max_definitions`` records other
    than messages are returned (beyond: WALK_TOO_MANY_DEFINITIONS).
    """
    end = data.size
    # Every returned record is at least 17 bytes (a Metadata's header and shortest body), and
    # all but max_definitions of them are Messages (>= 31 bytes).
    cap = min(end // 17, end // (9 + MESSAGE_HEAD_BYTES) + max_definitions) + 1
    ops = np.empty(cap, np.uint8)
    starts = np.empty(cap, np.int64)
    ends = np.empty(cap, np.int64)
    cids = np.zeros(cap, np.int64)
    log_times = np.zeros(cap, np.uint64)
    n = 0
    n_definitions = 0
    n_skipped = 0
    n_short = 0
    o = 0
    status = WALK_OK
    bad_op = 0
    while o < end:
        if o + 9 > end:
            status = WALK_TRUNCATED_HEADER
            break
        op = data[o]
        length = _u64(data, o + 1)
        b0 = o + 9
        if length > np.uint64(end - b0):
            status, bad_op = WALK_PAST_END, op
            break
        b1 = b0 + np.int64(length)
        o = b1
        if op == op_message:
            if b1 - b0 < MESSAGE_HEAD_BYTES:
                status, bad_op = WALK_SHORT_MESSAGE, op
                break
            cids[n] = np.int64(data[b0]) | (np.int64(data[b0 + 1]) << 8)
            log_times[n] = _u64(data, b0 + 6)
        elif op == OP_SCHEMA or op == OP_CHANNEL or op == OP_METADATA:
            # The shortest well-formed bodies: a Schema's id (u16) and three empty strings
            # (u32 lengths), a Channel's two ids, two strings and an empty map, a Metadata's
            # string and map.
            shortest = 14 if op == OP_SCHEMA else (16 if op == OP_CHANNEL else 8)
            if b1 - b0 < shortest:
                n_short += 1
                continue
            if n_definitions >= max_definitions:
                status, bad_op = WALK_TOO_MANY_DEFINITIONS, op
                break
            n_definitions += 1
        else:
            n_skipped += 1
            continue
        ops[n] = op
        starts[n] = b0
        ends[n] = b1
        n += 1
    return (ops[:n], starts[:n], ends[:n], cids[:n], log_times[:n], status, bad_op,
            n_skipped, n_short)


@njit(cache=True)
def gather_rows(data, starts, length):
    """Return the ``length`` bytes at each of ``starts`` as the rows of a (k, length) array."""
    out = np.empty((starts.size, length), np.uint8)
    for i in range(starts.size):
        out[i, :] = data[starts[i]:starts[i] + length]
    return out


def compile_walk() -> None:
    """Compile (or load from numba's cache) the walk and the gather; scripts/setup calls it."""
    # The reader hands over read-only arrays (np.frombuffer of a chunk's bytes), a type of
    # its own for numba: compiled here too, so that no replay compiles (seconds, and a first
    # replay on a fresh install must not differ from the others).
    for data in (np.zeros(9, np.uint8), np.frombuffer(bytes(9), np.uint8)):
        walk_records(data, 5)
        gather_rows(data, np.zeros(1, np.int64), 9)
