"""
Open a ``distributed.Client``, run keyed tasks on it, and report progress from the futures.

By default a LocalCluster of worker processes with one thread each (the work is numpy); an
address (``--scheduler tcp://HOST:PORT`` or ``DASK_SCHEDULER_ADDRESS``) connects to a cluster
started with ``dask scheduler`` / ``dask worker`` instead. Tasks are named; results come back
by name, so callers write them in their own fixed order whatever worker finished first.
"""

import contextlib
from dataclasses import dataclass
import logging
import os
import sys
import uuid

SCHEDULER_ENV = 'DASK_SCHEDULER_ADDRESS'


class ClusterError(RuntimeError):
    """The cluster cannot be reached or a task cannot be computed on it."""


@dataclass(frozen=True)
class TaskResult:
    """What one task returned, and the address of the worker that computed it."""

    value: object
    worker: str


def scheduler_address(option=None):
    """Return the scheduler to connect to: the option, else $DASK_SCHEDULER_ADDRESS, else None."""
    return option or os.environ.get(SCHEDULER_ENV) or None


def default_worker_count():
    """One worker process per core this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:        # not Linux
        return max(1, os.cpu_count() or 1)


@contextlib.contextmanager
def open_client(scheduler=None, workers=None):
    """
    Yield a connected ``distributed.Client``; close it (and a local cluster) on exit.

    ``scheduler``: an address, or None for a LocalCluster of ``workers`` processes
    (default: one per core) with one thread each.
    """
    from distributed import Client, LocalCluster
    address = scheduler_address(scheduler)
    cluster = None
    try:
        if address:
            try:
                import dask
                client = Client(address,
                                timeout=dask.config.get('distributed.comm.timeouts.connect'))
            except (OSError, TimeoutError, ValueError) as exc:
                raise ClusterError(f'cannot reach the Dask scheduler at {address}: '
                                   f'{exc}') from None
        else:
            cluster = LocalCluster(n_workers=workers or default_worker_count(),
                                   threads_per_worker=1, processes=True,
                                   dashboard_address='127.0.0.1:0', silence_logs=logging.ERROR)
            client = Client(cluster)
    except BaseException:
        if cluster is not None:
            cluster.close()
        raise
    try:
        yield client
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def client_description(client):
    """Return the scheduler's address and the number of workers connected now."""
    info = client.scheduler_info()
    return {'scheduler': info.get('address') or client.scheduler.address,
            'workers_connected': len(info.get('workers', {}))}


_MALLOC_TUNED = []


def tune_malloc():
    """
    Undo the nanny's MALLOC_TRIM_THRESHOLD_ in this worker process (once; glibc only).

    Dask's nanny sets it to 64 KiB so that workers hand memory back; that also fixes glibc's
    mmap threshold at 128 KiB, so every temporary array of a sweep is a fresh mmap whose
    pages fault in again: a default-grid sweep took 2x as long. A 32 MiB mmap threshold and
    a 64 MiB trim threshold (glibc's own dynamic ceiling) let the heap reuse them.
    """
    if _MALLOC_TUNED:
        return
    _MALLOC_TUNED.append(True)
    try:
        import ctypes
        libc = ctypes.CDLL('libc.so.6')
        m_trim_threshold, m_mmap_threshold = -1, -3       # malloc.h
        libc.mallopt(m_mmap_threshold, 32 << 20)
        libc.mallopt(m_trim_threshold, 64 << 20)
    except (OSError, AttributeError):
        pass


def one_thread_for_numba():
    """
    Run numba's parallel loops on one thread in this worker process.

    A worker is one process with one thread: the cluster parallelises across tasks, and
    numba's own threads (one per core in every worker) would oversubscribe the cores. (The
    threading layer is the core's choice, core/compiled.py: workqueue, which survives a fork.)
    """
    try:
        import numba
        if numba.get_num_threads() != 1:
            numba.set_num_threads(1)
    except (ImportError, ValueError, RuntimeError):
        pass


def _call(fn, args):
    # Runs on a worker: the result and who computed it (the last attempt, if Dask reran it
    # after a worker died).
    from distributed import get_worker
    tune_malloc()
    one_thread_for_numba()
    return TaskResult(fn(*args), get_worker().address)


def progress_bar(total, desc, unit, client):
    """Return a tqdm bar on stderr counting finished tasks, with the worker count beside it."""
    from tqdm import tqdm
    bar = tqdm(total=total, desc=desc, unit=unit, disable=None, file=sys.stderr, leave=False)
    bar.set_postfix(workers=client_description(client)['workers_connected'], refresh=False)
    return bar


def run_tasks(client, fn, named_args, bar=None, on_result=None):
    """
    Run ``fn(*args)`` for every ``(name, args)`` on the cluster; return {name: TaskResult}.

    Names must be unique. Each task gets a key unique to this call, so two runs sharing a
    scheduler never share results. A worker that dies mid-task has its tasks rerun by the
    scheduler; each name is gathered once. ``bar`` (tqdm-like) advances per finished task;
    ``on_result(name, result)`` is called as they finish (in completion order).
    A task's exception is re-raised here.
    """
    from distributed import as_completed
    from distributed.client import FutureCancelledError
    from distributed.scheduler import KilledWorker
    names = [n for n, _ in named_args]
    if len(set(names)) != len(names):
        raise ValueError('task names must be unique')
    token = uuid.uuid4().hex[:12]
    futures = {}
    for name, args in named_args:
        fut = client.submit(_call, fn, tuple(args), key=f'{name}-{token}', pure=False)
        futures[fut.key] = (name, fut)
    results = {}
    try:
        for fut in as_completed([f for _, f in futures.values()]):
            name = futures[fut.key][0]
            try:
                result = fut.result()
            except KilledWorker as exc:
                raise ClusterError(f'task {name}: its workers died repeatedly ({exc})') \
                    from None
            except FutureCancelledError:
                raise ClusterError(f'task {name} was cancelled (the cluster went away)') \
                    from None
            results[name] = result
            if bar is not None:
                bar.update(1)
                bar.set_postfix(workers=client_description(client)['workers_connected'],
                                refresh=False)
            if on_result is not None:
                on_result(name, result)
    finally:
        pending = [f for _, f in futures.values() if not f.done()]
        if pending:
            client.cancel(pending)
        for _, f in futures.values():
            f.release()
    return results


def workers_that_computed(results):
    """Sorted addresses of the workers in ``results`` ({name: TaskResult})."""
    return sorted({r.worker for r in results.values()})
