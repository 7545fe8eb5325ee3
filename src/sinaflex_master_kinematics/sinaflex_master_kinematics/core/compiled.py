"""
The core's one compiler setting: numba's njit, cached on disk, with numpy's float rules.

``formula`` compiles a scalar function (plain Python over floats and small arrays);
``batch`` compiles a loop over such functions with ``prange`` (threads). Both keep their
machine code in ``__pycache__`` beside the source (``cache=True``): the first start after
an install compiles, later starts load it. ``error_model='numpy'`` gives IEEE results
(inf, NaN) instead of a ZeroDivisionError check on every division; the formulas guard the
divisions that can meet a zero, so the same code interpreted (``NUMBA_DISABLE_JIT=1``)
gives the same values.

numba keys each cached function on its own module's file only, while a compiled function
contains the formulas it calls from the other modules. So the cache of the core is kept
per version of all of them together: when any of the compiled modules changes, the core's
cached machine code is dropped once, before anything loads it.
"""

import glob
import hashlib
import os
import types

import numba
from numba import njit

# The replay forks a process per handle and the CSV writers fork again; GNU OpenMP, numba's
# usual threading layer, kills a child forked after a parallel loop ran in its parent
# ('fork() called from a process already using GNU OpenMP'). The workqueue layer survives a
# fork. Chosen before the first parallel loop runs; NUMBA_THREADING_LAYER still overrides.
if 'NUMBA_THREADING_LAYER' not in os.environ:
    numba.config.THREADING_LAYER = 'workqueue'

COMPILED_MODULES = ('compiled.py', 'kinematics.py', 'jacobian.py', 'dexterity.py',
                    'evaluation.py')
_STAMP = 'sinaflex-compiled-sources.sha256'


def _drop_stale_cache(folder=os.path.dirname(os.path.abspath(__file__))):
    """Delete the core's numba cache files if the compiled modules changed since they were made."""
    digest = hashlib.sha256()
    for name in COMPILED_MODULES:
        with open(os.path.join(folder, name), 'rb') as f:
            digest.update(f.read())
    cache = os.path.join(folder, '__pycache__')
    stamp = os.path.join(cache, _STAMP)
    try:
        with open(stamp) as f:
            if f.read().strip() == digest.hexdigest():
                return
    except OSError:
        pass
    try:
        os.makedirs(cache, exist_ok=True)
        for name in COMPILED_MODULES:
            for path in glob.glob(os.path.join(cache, name[:-3] + '.*.nb[ic]')):
                os.remove(path)
        with open(stamp, 'w') as f:
            f.write(digest.hexdigest() + '\n')
    except OSError:
        pass            # a read-only install: numba then caches elsewhere, per file


_drop_stale_cache()


def formula(function):
    """Compile one scalar formula with numba's njit (cached)."""
    return njit(cache=True, error_model='numpy')(function)


class Batch:
    """
    A loop over formulas, compiled twice from the same Python function.

    ``prange`` runs in parallel threads for large batches; below ``PARALLEL_MIN`` items the
    same loop compiled without threads runs (waking threads costs more than they save:
    milliseconds on a busy machine, for one configuration). Call it as ``kernel(n, *args)``.
    """

    def __init__(self, function):
        self.parallel = njit(cache=True, error_model='numpy', parallel=True)(function)
        # The same code under its own name: numba's cache is per function name.
        serial = types.FunctionType(function.__code__, function.__globals__,
                                    function.__name__ + '_serial', function.__defaults__,
                                    function.__closure__)
        serial.__qualname__ = function.__qualname__ + '_serial'
        self.serial = njit(cache=True, error_model='numpy')(serial)
        self.__doc__ = function.__doc__

    def __call__(self, n, *args):
        """Run the loop over n items with the given arguments."""
        return (self.parallel if n >= PARALLEL_MIN else self.serial)(*args)


# Below this many items a batch runs in the calling thread.
PARALLEL_MIN = 2048


def batch(function):
    """Compile a loop over formulas: ``prange`` in parallel threads, serial for few items."""
    return Batch(function)
