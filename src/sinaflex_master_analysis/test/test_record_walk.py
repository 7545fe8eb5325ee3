"""The compiled chunk walk against a plain struct walk, on valid and broken chunks."""

import struct

import numpy as np
import pytest

from sinaflex_master_analysis.bag.record_walk import (WALK_OK, WALK_PAST_END, WALK_SHORT_MESSAGE,
                                                      WALK_TRUNCATED_HEADER, walk_records)

OP_MESSAGE = 5


def record(op, body):
    return struct.pack('<BQ', op, len(body)) + body


def message(cid, seq, log_time, payload):
    return record(OP_MESSAGE, struct.pack('<HIQQ', cid, seq, log_time, log_time + 1) + payload)


def reference_walk(data):
    """Read the MCAP record layout with struct, one record at a time."""
    out, o = [], 0
    while o < len(data):
        if o + 9 > len(data):
            return out, WALK_TRUNCATED_HEADER
        op, length = struct.unpack_from('<BQ', data, o)
        b0 = o + 9
        if length > len(data) - b0:
            return out, WALK_PAST_END
        if op == OP_MESSAGE and length < 22:
            return out, WALK_SHORT_MESSAGE
        cid, log_time = (0, 0) if op != OP_MESSAGE else \
            (struct.unpack_from('<H', data, b0)[0], struct.unpack_from('<Q', data, b0 + 6)[0])
        out.append((op, b0, b0 + length, cid, log_time))
        o = b0 + length
    return out, WALK_OK


def walked(data):
    ops, b0, b1, cids, times, status, _ = walk_records(np.frombuffer(data, np.uint8), OP_MESSAGE)
    return list(zip(ops.tolist(), b0.tolist(), b1.tolist(), cids.tolist(), times.tolist())), \
        status


rng = np.random.default_rng(3)


def random_message(k):
    log_time = int(rng.integers(0, 2**64 - 2, dtype=np.uint64))
    payload = bytes(rng.integers(0, 256, int(rng.integers(0, 40)), np.uint8))
    return message(int(rng.integers(1, 65535)), k, log_time, payload)


VALID = b''.join([record(3, b'schema body'), record(4, b'channel')]
                 + [random_message(k) for k in range(200)] + [record(0x0F, b'')])


@pytest.mark.parametrize('data', [
    VALID,
    b'',
    VALID[:-5],                                           # the last header cut
    VALID + struct.pack('<BQ', 4, 10**6),                 # a length past the end
    VALID + struct.pack('<BQ', 4, 2**64 - 1),             # a length that wraps
    VALID + record(OP_MESSAGE, b'\0' * 21),               # a message shorter than its header
    VALID[:1000],                                         # cut anywhere
], ids=['valid', 'empty', 'truncated-header', 'past-end', 'huge-length', 'short-message',
        'cut'])
def test_the_compiled_walk_reads_what_struct_reads(data):
    assert walked(data) == reference_walk(data)
    assert len(reference_walk(VALID)[0]) == 203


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
