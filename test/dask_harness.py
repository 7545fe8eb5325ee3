"""
A real Dask cluster for tests: a ``dask scheduler`` and ``dask worker`` processes.

Localhost only, random free ports (the scheduler picks one and writes it to a scheduler file),
no dashboards; every process in its own process group, killed on exit even when a test fails.
Workers are started as users start them, `dask worker ADDRESS` with its nanny (so a worker is
a daemonic process); killing one kills its process group, nanny and worker together, so it
really goes (a nanny alone would restart it).
"""

import contextlib
import json
import os
import signal
import subprocess
import sys
import time

DASK = os.path.join(os.path.dirname(sys.executable), 'dask')


class DaskCluster:
    """The scheduler's address and the worker processes, which a test may kill."""

    def __init__(self, folder):
        self.folder = folder
        self.scheduler = None
        self.address = None
        self.workers = []
        self._logs = []

    def _start(self, args, name):
        log = open(os.path.join(self.folder, f'{name}.log'), 'w')
        self._logs.append(log)
        env = dict(os.environ, PYTHONUNBUFFERED='1')
        env.pop('DASK_SCHEDULER_ADDRESS', None)
        return subprocess.Popen([DASK, *args], stdout=log, stderr=subprocess.STDOUT, env=env,
                                start_new_session=True)

    def start_scheduler(self, timeout=60.0):
        path = os.path.join(self.folder, 'scheduler.json')
        self.scheduler = self._start(['scheduler', '--host', '127.0.0.1', '--port', '0',
                                      '--no-dashboard', '--scheduler-file', path], 'scheduler')
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self.scheduler.poll() is not None:
                raise RuntimeError('dask scheduler exited: ' + self.log('scheduler'))
            try:
                with open(path) as f:
                    self.address = json.load(f)['address']
                return self.address
            except (OSError, ValueError, KeyError):
                time.sleep(0.1)
        raise RuntimeError('dask scheduler did not start')

    def start_worker(self):
        k = len(self.workers)
        proc = self._start(['worker', self.address, '--nthreads', '1',
                            '--no-dashboard', '--host', '127.0.0.1', '--name', f'w{k}'],
                           f'worker{k}')
        self.workers.append(proc)
        return proc

    def wait_for_workers(self, n, timeout=60.0):
        """Block until ``n`` workers are connected; return their addresses."""
        from distributed import Client
        with Client(self.address, timeout=timeout) as c:
            c.wait_for_workers(n, timeout=timeout)
            return sorted(c.scheduler_info()['workers'])

    def worker_addresses(self):
        from distributed import Client
        with Client(self.address, timeout=30) as c:
            return {w['name']: a for a, w in c.scheduler_info()['workers'].items()}

    def log(self, name):
        with open(os.path.join(self.folder, f'{name}.log')) as f:
            return f.read()[-3000:]

    def stop(self):
        for proc in self.workers + ([self.scheduler] if self.scheduler else []):
            if proc.poll() is None:
                try:
                    os.killpg(proc.pid, signal.SIGTERM)
                    proc.wait(10)
                except (ProcessLookupError, subprocess.TimeoutExpired):
                    with contextlib.suppress(ProcessLookupError):
                        os.killpg(proc.pid, signal.SIGKILL)
                    proc.wait()
        for log in self._logs:
            log.close()


@contextlib.contextmanager
def dask_cluster(folder, n_workers=2):
    """Start a scheduler and ``n_workers`` one-thread workers, all stopped on exit."""
    cluster = DaskCluster(str(folder))
    try:
        cluster.start_scheduler()
        for _ in range(n_workers):
            cluster.start_worker()
        cluster.wait_for_workers(n_workers)
        yield cluster
    finally:
        cluster.stop()
