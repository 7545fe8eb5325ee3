"""
Worker processes of one replay: one forked process per handle, and nothing left behind.

Each worker's outcome comes back through an anonymous memory file (``os.memfd_create``,
created before the fork and inherited): pickle protocol 5 with the arrays out of band, mapped
by the parent without a copy. The file has no name, so nothing is ever left in /dev/shm,
whatever kills the replay; and every worker asks the kernel to kill it when its parent dies
(``PR_SET_PDEATHSIG``), so SIGKILL of the main process leaves no running worker either.
"""

import ctypes
import mmap
import multiprocessing
import os
import pickle
import signal
import struct

_PR_SET_PDEATHSIG = 1


def die_with_parent(parent_pid):
    """
    Make the calling (forked) process die with its parent.

    Linux only (prctl); elsewhere a no-op. Exits at once when the parent is already gone
    (it may die between the fork and this call).
    """
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
    except (OSError, AttributeError):
        return
    if os.getppid() != parent_pid:
        os._exit(1)


def _child(job, k, fd, parent_pid):
    die_with_parent(parent_pid)
    try:
        outcome = ('ok', job(k))
    except BaseException as exc:  # noqa: BLE001 - re-raised in the parent
        outcome = ('error', exc)
    buffers = []
    try:
        meta = pickle.dumps(outcome, protocol=5, buffer_callback=buffers.append)
    except Exception as exc:  # noqa: BLE001 - an outcome that does not pickle
        buffers = []
        meta = pickle.dumps(('error', RuntimeError(f'worker {k}: {outcome[1]!r} ({exc})')),
                            protocol=5)
    raws = [b.raw() for b in buffers]
    with os.fdopen(fd, 'wb', closefd=False) as f:
        f.write(struct.pack('<QQ', len(meta), len(raws)))
        f.write(struct.pack(f'<{len(raws)}Q', *[r.nbytes for r in raws]))
        f.write(meta)
        for r in raws:
            f.write(r)


def _load_outcome(fd):
    """
    (status, value) written by _child.

    its arrays are views of a private (copy-on-write) mapping of the memory file.
    """
    if os.fstat(fd).st_size < 16:
        return None
    mapped = mmap.mmap(fd, 0, access=mmap.ACCESS_COPY)
    n_meta, n_buf = struct.unpack_from('<QQ', mapped, 0)
    sizes = struct.unpack_from(f'<{n_buf}Q', mapped, 16)
    o = 16 + 8 * n_buf
    view = memoryview(mapped)
    meta = view[o:o + n_meta]
    o += n_meta
    buffers = []
    for size in sizes:
        buffers.append(view[o:o + size])
        o += size
    return pickle.loads(meta, buffers=buffers)


def run_per_handle(job, n, workers=None):
    """
    Return ``[job(0), ..., job(n - 1)]``, computed in forked processes when there is room.

    In forked processes when n > 1 and there are cores to spare (the handles are
    independent); a worker's exception is re-raised here. Sequential where fork or memfd is
    missing.
    """
    workers = min(n, os.cpu_count() or 1) if workers is None else min(workers, n)
    if workers <= 1 or 'fork' not in multiprocessing.get_all_start_methods() \
            or not hasattr(os, 'memfd_create'):
        return [job(k) for k in range(n)]
    ctx = multiprocessing.get_context('fork')
    results = []
    for first in range(0, n, workers):
        wave = range(first, min(first + workers, n))
        fds = [os.memfd_create(f'sinaflex-replay-{k}', os.MFD_CLOEXEC) for k in wave]
        procs = []
        try:
            for k, fd in zip(wave, fds):
                procs.append(ctx.Process(target=_child, args=(job, k, fd, os.getpid()),
                                         daemon=True))
                procs[-1].start()
            for k, proc, fd in zip(wave, procs, fds):
                proc.join()
                outcome = _load_outcome(fd)
                if outcome is None:
                    raise RuntimeError(f'worker {k} died (exit code {proc.exitcode})')
                status, value = outcome
                if status == 'error':
                    raise value
                results.append(value)
        finally:
            for proc in procs:
                if proc.is_alive():
                    proc.kill()
                    proc.join()
            for fd in fds:
                os.close(fd)
    return results
