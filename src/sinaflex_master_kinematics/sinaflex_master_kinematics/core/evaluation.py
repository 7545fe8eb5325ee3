"""One pass of forward kinematics, Jacobians and dexterity indices (pure numpy).

This is the entry point the node, the CLI and the analysis tools call. It evaluates the trig of
each joint once and shares it between the pose and the Jacobian. One configuration (shape (6,))
runs on Python floats (fast enough for a 1 kHz callback); a batch (N, 6) runs vectorised, in
cache-sized chunks, with no Python loop over configurations.
"""

from dataclasses import dataclass
import math
from typing import Callable, Optional

import numpy as np

from sinaflex_master_kinematics.core.dexterity import (DexterityIndices,
                                                       check_characteristic_length, indices_of_one,
                                                       lapack_indices_of_batch,
                                                       positional_constructor,
                                                       rcm_indices_of_batch, scale_linear_rows)
from sinaflex_master_kinematics.core.jacobian import rcm_jacobian_entries
from sinaflex_master_kinematics.core.kinematics import (HandleModel, as_joint_array, assemble,
                                                        interference_free,
                                                        interference_free_values, joint_trig,
                                                        one_configuration, within_limits,
                                                        within_limits_values)
from sinaflex_master_kinematics.core.straight_line import batch_program, scalar_program

JACOBIAN_POINTS = ('rcm', 'ee')


@dataclass(frozen=True)
class HandleState:
    """Everything computed for one handle at one configuration or a batch (leading axis N)."""

    handle: str
    q: np.ndarray                   # (..., 6) [rad]
    R_base_ee: np.ndarray           # (..., 3, 3)
    p_base_rcm_m: np.ndarray        # (..., 3) [m]
    p_base_ee_m: np.ndarray         # (..., 3) [m]
    jacobian_rcm_base: Optional[np.ndarray]   # (..., 6, 6), paper eq (8); None if not kept
    jacobian_ee_base: Optional[np.ndarray]    # (..., 6, 6); None if not kept
    indices: DexterityIndices       # of the Jacobian at `index_point`
    index_point: str                # 'rcm' (the paper's) or 'ee'
    within_limits: np.ndarray       # (...,) bool
    interference_free: np.ndarray   # (...,) bool


_make_state = positional_constructor(HandleState)


def _evaluate_one(model, values, index_point, characteristic_length_m, ee_jacobian):
    """One configuration (6 floats) through the model's generated straight-line program (the
    same formulas as the batch, traced once: straight_line.py)."""
    program = scalar_program(model, index_point, characteristic_length_m, ee_jacobian)
    out = program.program(*values)
    # Finite joints give finite poses and Jacobians (trig and products); checked anyway,
    # because the node publishes them without looking again. A sum of the floats is the
    # cheapest check (a NaN or an inf anywhere makes it non-finite): 1 us where two numpy
    # reductions cost 7 us with the cold caches of a live process. (Only the arrays: the
    # closed forms after them include values the index point does not use.)
    if not math.isfinite(sum(out[:program.n_arrays])):
        raise ValueError('kinematics gave a non-finite pose or Jacobian')
    # One array for every matrix and vector, sliced into views: one numpy call instead of
    # five (the closed forms, at the end, stay floats).
    flat = np.fromiter(out, float, program.n_arrays)
    sl = program.slices
    R, p_rcm, p_ee = flat[sl['R_base_ee']].reshape(3, 3), flat[sl['p_base_rcm_m']], \
        flat[sl['p_base_ee_m']]
    j_rcm = flat[sl['jacobian_rcm_base']].reshape(6, 6)
    j_ee = flat[sl['jacobian_ee_base']].reshape(6, 6) if program.ee_jacobian else None
    idx = indices_of_one(program.closed_forms(out),
                         flat[program.index_jacobian].reshape(6, 6), characteristic_length_m)
    return R, p_rcm, p_ee, j_rcm, j_ee, idx


def _scatter(values, dest):
    """Write entries (arrays (k,)) into the columns of dest (k, len(values))."""
    if len(values) <= 4:
        for i, v in enumerate(values):
            dest[:, i] = v
    else:
        # Strided writes of many columns cost more than gathering rows and one transpose.
        rows = np.empty((len(values), dest.shape[0]))
        for i, v in enumerate(values):
            rows[i] = v
        dest[...] = rows.T


def _evaluate_block(model, q, index_point, characteristic_length_m, ee_jacobian,
                    keep_jacobians, dest):
    """A chunk of configurations through the model's generated numpy program; writes the
    poses (and Jacobians) into ``dest`` (R, p_rcm, p_ee, j_rcm, j_ee: the chunk's rows,
    flattened to (k, 9), (k, 3), (k, 3), (k, 36), (k, 36); None where not kept), returns the
    indices."""
    program = batch_program(model, index_point, characteristic_length_m, ee_jacobian,
                            keep_jacobians)
    c, s = joint_trig(q)
    out = program(c, s)
    group = program.group
    for name, d in zip(('R_base_ee', 'p_base_rcm_m', 'p_base_ee_m', 'jacobian_rcm_base',
                        'jacobian_ee_base'), dest):
        if d is not None:
            _scatter(group(out, name), d)
    closed = program.closed_forms(out)
    if index_point == 'ee':
        return lapack_indices_of_batch(closed, assemble(group(out, 'index_jacobian'), (6, 6)),
                                       characteristic_length_m)

    def jacobian_rows(rows):
        # The few rows the arrowhead solver cannot certify, recomputed (no (N, 6, 6)).
        jac = assemble(rcm_jacobian_entries(model, tuple(x[rows] for x in c),
                                            tuple(x[rows] for x in s)), (6, 6))
        return scale_linear_rows(jac, characteristic_length_m)
    return rcm_indices_of_batch(closed, group(out, 'arrowhead'), jacobian_rows,
                                characteristic_length_m)


def evaluate(model: HandleModel, q, *, index_point: str = 'rcm',
             characteristic_length_m: float = 1.0, keep_jacobians: bool = True,
             ee_jacobian: bool = True, chunk: int = 16384,
             progress: Optional[Callable[[int], None]] = None) -> HandleState:
    """Poses, Jacobians and indices of ``model`` at q, shape (6,) or (N, 6) [rad].

    Raises ValueError for non-finite joints, and for one configuration also if a pose or a
    Jacobian is not finite (which finite joints cannot cause).

    ``keep_jacobians=False`` drops the (N, 6, 6) arrays (a 5 M-point sweep would need 2.9 GB
    for them); ``ee_jacobian=False`` skips the EE-point Jacobian (``jacobian_ee_base`` is
    then None); ``progress(n)`` is called after each chunk of n configurations.
    """
    if index_point not in JACOBIAN_POINTS:
        raise ValueError(f'index_point must be one of {JACOBIAN_POINTS}, got {index_point!r}')
    if characteristic_length_m != 1.0:
        check_characteristic_length(characteristic_length_m)
    geometry = model.geometry
    one = one_configuration(q)
    if one is not None:
        # The 1 kHz path: one conversion to floats, then no numpy until the results.
        q, values = one
        R, p_rcm, p_ee, j_rcm, j_ee, idx = _evaluate_one(model, values, index_point,
                                                         characteristic_length_m, ee_jacobian)
        return _make_state(model.name, q, R, p_rcm, p_ee, j_rcm, j_ee, idx, index_point,
                           within_limits_values(geometry, values),
                           interference_free_values(geometry, values))
    q = as_joint_array(q)
    n = q.shape[0]
    R = np.empty((n, 3, 3))
    p_rcm, p_ee = np.empty((n, 3)), np.empty((n, 3))
    j_rcm = np.empty((n, 6, 6)) if keep_jacobians else None
    j_ee = np.empty((n, 6, 6)) if keep_jacobians and ee_jacobian else None
    fields = {k: np.empty(n) for k in DexterityIndices.__dataclass_fields__
              if k != 'characteristic_length_m'}
    within, free = np.empty(n, bool), np.empty(n, bool)
    flat = [None if a is None else a.reshape(n, -1) for a in (R, p_rcm, p_ee, j_rcm, j_ee)]
    for i in range(0, n, chunk):
        sl = slice(i, min(i + chunk, n))
        idx = _evaluate_block(model, q[sl], index_point, characteristic_length_m,
                              ee_jacobian and keep_jacobians, keep_jacobians,
                              [None if a is None else a[sl] for a in flat])
        for k, arr in fields.items():
            arr[sl] = getattr(idx, k)
        # The limits per chunk too, while its joints are in the cache.
        within[sl], free[sl] = within_limits(geometry, q[sl]), interference_free(geometry, q[sl])
        if progress is not None:
            progress(sl.stop - sl.start)
    idx = DexterityIndices(**fields, characteristic_length_m=float(characteristic_length_m))
    return HandleState(model.name, q, R, p_rcm, p_ee, j_rcm, j_ee, idx, index_point,
                       within, free)
