"""The compiled chunk walk against a plain struct walk, on valid and broken chunks."""

import struct

import numpy as np
import pytest

from sinaflex_master_analysis.bag.record_walk import (WALK_OK, WALK_PAST_END, WALK_SHORT_MESSAGE,
                                                      WALK_TOO_MANY_DEFINITIONS,
                                                      WALK_TRUNCATED_HEADER, walk_records)

OP_MESSAGE = 5


def record(op, body):
    return struct.pack('<BQ', op, len(body)) + body


def message(cid, seq, log_time, payload):
    return record(OP_MESSAGE, struct.pack('<HIQQ', cid, seq, log_time, log_time + 1) + payload)


SHORTEST_BODY = {3: 14, 4: 16, 0x0C: 8}      # Schema, Channel, Metadata


def reference_walk(data, max_definitions=1 << 17):
    """
    Read the MCAP record layout with struct, one record at a time.

    Returns (Message, Schema, Channel and Metadata records, status, records of other
    opcodes, records too short for their fields).
    """
    out, o, skipped, short, definitions = [], 0, 0, 0, 0
    while o < len(data):
        if o + 9 > len(data):
            return out, WALK_TRUNCATED_HEADER, skipped, short
        op, length = struct.unpack_from('<BQ', data, o)
        b0 = o + 9
        if length > len(data) - b0:
            return out, WALK_PAST_END, skipped, short
        o = b0 + length
        if op == OP_MESSAGE and length < 22:
            return out, WALK_SHORT_MESSAGE, skipped, short
        if op in SHORTEST_BODY:
            if length < SHORTEST_BODY[op]:
                short += 1
                continue
            if definitions == max_definitions:
                return out, WALK_TOO_MANY_DEFINITIONS, skipped, short
            definitions += 1
        elif op != OP_MESSAGE:
            skipped += 1
            continue
        cid, log_time = (0, 0) if op != OP_MESSAGE else \
            (struct.unpack_from('<H', data, b0)[0], struct.unpack_from('<Q', data, b0 + 6)[0])
        out.append((op, b0, b0 + length, cid, log_time))
    return out, WALK_OK, skipped, short


def walked(data, *limit):
    ops, b0, b1, cids, times, status, _, skipped, short = walk_records(
        np.frombuffer(data, np.uint8), OP_MESSAGE, *limit)
    return list(zip(ops.tolist(), b0.tolist(), b1.tolist(), cids.tolist(), times.tolist())), \
        status, skipped, short


rng = np.random.default_rng(3)


def random_message(k):
    log_time = int(rng.integers(0, 2**64 - 2, dtype=np.uint64))
    payload = bytes(rng.integers(0, 256, int(rng.integers(0, 40)), np.uint8))
    return message(int(rng.integers(1, 65535)), k, log_time, payload)


VALID = b''.join([record(3, b'a schema body.'), record(4, b'a channel body..')]
                 + [random_message(k) for k in range(200)] + [record(0x0F, b'')])
# Records a reader skips or cannot use: unknown opcodes (zero-length too), Schema, Channel
# and Metadata bodies shorter than their fields, between valid ones.
ODD = b''.join([record(0x80, b''), record(0x00, b''), record(3, b''), record(4, b'x' * 15),
                record(0x0C, b'x' * 7), record(0x0C, b'x' * 8), random_message(0),
                record(0x0F, b'')])


@pytest.mark.parametrize('data', [
    VALID,
    b'',
    VALID[:-5],                                           # the last header cut
    VALID + struct.pack('<BQ', 4, 10**6),                 # a length past the end
    VALID + struct.pack('<BQ', 4, 2**64 - 1),             # a length that wraps
    VALID + record(OP_MESSAGE, b'\0' * 21),               # a message shorter than its header
    VALID[:1000],                                         # cut anywhere
    ODD + VALID + ODD,
], ids=['valid', 'empty', 'truncated-header', 'past-end', 'huge-length', 'short-message',
        'cut', 'skipped-and-short'])
def test_the_compiled_walk_reads_what_struct_reads(data):
    assert walked(data) == reference_walk(data)
    assert len(reference_walk(VALID)[0]) == 202
    assert reference_walk(ODD)[2:] == (3, 3)


def test_the_walk_stops_at_too_many_definitions():
    data = record(3, b's' * 14) * 5 + VALID
    assert walked(data, 4) == reference_walk(data, 4)
    assert walked(data, 4)[1] == WALK_TOO_MANY_DEFINITIONS and len(walked(data, 4)[0]) == 4
    assert walked(data, 7)[1] == WALK_OK


def test_gather_rows_equals_slicing():
    from sinaflex_master_analysis.bag.record_walk import gather_rows
    data = rng.integers(0, 256, 5000).astype(np.uint8)
    starts = rng.integers(0, 4900, 300)
    rows = gather_rows(data, starts, 77)
    assert rows.shape == (300, 77) and rows.dtype == np.uint8
    assert all(rows[i].tobytes() == data[s:s + 77].tobytes() for i, s in enumerate(starts))
    assert gather_rows(data, starts[:0], 77).shape == (0, 77)


def test_compile_walk_compiles_the_signature_the_reader_calls():
    # The reader walks np.frombuffer(bytes): a read-only array, a numba type of its own. If
    # compile_walk (scripts/setup) left it out, every fresh install compiled it in its first
    # replay.
    from sinaflex_master_analysis.bag.record_walk import compile_walk, gather_rows
    compile_walk()
    before = (len(walk_records.signatures), len(gather_rows.signatures))
    chunk = np.frombuffer(VALID, np.uint8)
    assert not chunk.flags.writeable
    walk_records(chunk, OP_MESSAGE)
    gather_rows(chunk, np.zeros(3, np.int64), 9)
    assert (len(walk_records.signatures), len(gather_rows.signatures)) == before
