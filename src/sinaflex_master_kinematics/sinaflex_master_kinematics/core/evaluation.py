"""
One pass of forward kinematics, Jacobians and dexterity indices (never imports rclpy).

This is the entry point the node, the CLI and the analysis tools call. :func:`state_into` is
the whole computation for one configuration, plain Python over floats compiled by numba: the
trig of each joint once, shared by the pose and the Jacobians, then every index and the limit
checks. One configuration (shape (6,)) is one call of it; a batch (N, 6) is a ``prange`` loop
over it, in chunks (a progress callback after each).
"""

import math
from typing import Callable, Optional, Union

from numba import get_num_threads, prange
import numpy as np

from sinaflex_master_kinematics.core.compiled import batch, formula
from sinaflex_master_kinematics.core.dexterity import (DexterityIndices,
                                                       check_characteristic_length, index_values,
                                                       scaled_into)
from sinaflex_master_kinematics.core.jacobian import chain_into
from sinaflex_master_kinematics.core.kinematics import (HandleModel, as_joint_array,
                                                        joints_interference_free,
                                                        joints_within_limits,
                                                        quaternion_from_rotation,
                                                        quaternion_of_rotation)

JACOBIAN_POINTS = ('rcm', 'ee')

# A float or a numpy float64 (a subclass): what numba reads as a float64.
_is_float = float.__instancecheck__


def _six_floats(q) -> bool:
    # A tuple of six floats (the node's pairer gives one) is read by the compiled call as it
    # is; anything else goes through an array.
    return q.__class__ is tuple and len(q) == 6 and all(map(_is_float, q))


# Status of one configuration (the kernels return it; evaluate raises for the bad ones).
OK, NON_FINITE_JOINTS, NON_FINITE_RESULT = 0, 1, 2


class HandleState:
    """
    Everything computed for one handle at a batch of configurations (leading axis N).

    ``q`` (N, 6) [rad]; ``R_base_ee`` (N, 3, 3); ``p_base_rcm_m``, ``p_base_ee_m`` (N, 3)
    [m]; ``pose_base_ee`` (N, 7), the EE position then the quaternion of ``R_base_ee``;
    ``jacobian_rcm_base`` (N, 6, 6), paper eq (8), None if not kept; ``jacobian_ee_base``
    (N, 6, 6), None if not kept; ``indices`` of the Jacobian at ``index_point`` ('rcm', the
    paper's, or 'ee'); ``within_limits``, ``interference_free`` (N,) bool. One
    configuration's results are a :class:`HandleData`, with the same attributes.
    """

    __slots__ = ('handle', 'q', 'R_base_ee', 'p_base_rcm_m', 'p_base_ee_m',
                 'jacobian_rcm_base', 'jacobian_ee_base', 'indices', 'index_point',
                 'within_limits', 'interference_free')

    def __init__(self, handle, q, R_base_ee, p_base_rcm_m, p_base_ee_m, jacobian_rcm_base,
                 jacobian_ee_base, indices, index_point, within_limits, interference_free):
        self.handle, self.q, self.indices, self.index_point = handle, q, indices, index_point
        self.R_base_ee, self.p_base_rcm_m, self.p_base_ee_m = R_base_ee, p_base_rcm_m, \
            p_base_ee_m
        self.jacobian_rcm_base, self.jacobian_ee_base = jacobian_rcm_base, jacobian_ee_base
        self.within_limits, self.interference_free = within_limits, interference_free

    @property
    def pose_base_ee(self) -> np.ndarray:
        """Return the EE poses (N, 7): position [m] in the base frame, quaternion xyzw."""
        return np.concatenate([self.p_base_ee_m, quaternion_from_rotation(self.R_base_ee)],
                              axis=-1)

    def __repr__(self):
        return (f'HandleState(handle={self.handle!r}, q={self.q!r}, '
                f'p_base_ee_m={self.p_base_ee_m!r}, indices={self.indices!r})')


class HandleData:
    """
    The results of one configuration, written in place: Pinocchio's model/data split.

    ``evaluate(model, q)`` of one configuration returns a new one; ``evaluate_into(model,
    data, q)`` overwrites one, so that the node's 1 kHz path allocates nothing (it keeps two
    per handle: the one computed last, and the one being computed). The attributes are a
    HandleState's for one configuration; the arrays are views of one buffer, each made when
    first read, and ``values`` holds the indices in ``dexterity.INDEX_FIELDS`` order (what
    ``indices`` returns as a DexterityIndices). ``values`` is None until a computation
    succeeded, and again after one failed.
    """

    __slots__ = ('handle', 'index_point', 'characteristic_length_m', 'index_ee', 'buffer',
                 'values', 'within_limits', 'interference_free', 'has_ee', '_views')

    def __init__(self, model: HandleModel, index_point: str = 'rcm',
                 characteristic_length_m: float = 1.0):
        if index_point not in JACOBIAN_POINTS:
            raise ValueError(f'index_point must be one of {JACOBIAN_POINTS}, got '
                             f'{index_point!r}')
        self.handle, self.index_point = model.name, index_point
        self.characteristic_length_m = 1.0 if characteristic_length_m == 1.0 else \
            check_characteristic_length(characteristic_length_m)
        self.index_ee = index_point == 'ee'
        self.buffer = np.empty(_END)
        self.values, self.within_limits, self.interference_free = None, False, False
        self.has_ee = False
        self._views = {}

    def _view(self, start, stop, shape=None):
        key = start * _END + stop           # (the EE position and the pose share a start)
        view = self._views.get(key)
        if view is None:
            view = self.buffer[start:stop]
            self._views[key] = view = view if shape is None else view.reshape(shape)
        return view

    @property
    def q(self) -> np.ndarray:
        """Joint angles [rad] (6,): theta1 theta2 theta3 yaw pitch roll."""
        return self._view(_Q, _END)

    @property
    def R_base_ee(self) -> np.ndarray:
        """Rotation of the EE frame in base axes (3, 3)."""
        return self._view(_R, _P_RCM, (3, 3))

    @property
    def p_base_rcm_m(self) -> np.ndarray:
        """RCM position in the base frame [m] (3,)."""
        return self._view(_P_RCM, _P_EE)

    @property
    def p_base_ee_m(self) -> np.ndarray:
        """EE position in the base frame [m] (3,)."""
        return self._view(_P_EE, _QUAT)

    @property
    def pose_base_ee(self) -> np.ndarray:
        """
        Return the EE pose (7,): position [m] in the base frame, then quaternion xyzw.

        The quaternion is of ``R_base_ee`` (w >= 0); PoseStamped's field order, so that the
        node serializes it with one copy.
        """
        return self._view(_P_EE, _J_RCM)

    @property
    def jacobian_rcm_base(self) -> np.ndarray:
        """Return the paper's RCM Jacobian, eq (8), base axes (6, 6)."""
        return self._view(_J_RCM, _J_EE, (6, 6))

    @property
    def jacobian_ee_base(self) -> Optional[np.ndarray]:
        """Return the EE-point Jacobian in base axes (6, 6); None if not computed."""
        return self._view(_J_EE, _J_IDX, (6, 6)) if self.has_ee else None

    @property
    def indices(self) -> DexterityIndices:
        """Return the indices of the Jacobian at ``index_point`` (floats)."""
        return DexterityIndices(*self.values, self.characteristic_length_m)

    def __repr__(self):
        return (f'HandleData(handle={self.handle!r}, q={self.q!r}, '
                f'p_base_ee_m={self.p_base_ee_m!r}, values={self.values!r})')


@formula
def state_into(k, q, index_ee, length, want_ee, R, p_rcm, p_ee, j_rcm, j_ee, j_idx):
    """
    Compute one configuration: write its pose and Jacobians, return its indices and flags.

    ``k``: the model's constants; ``q``: 6 joint angles; ``index_ee``: the indices are of
    the EE-point Jacobian (else the RCM's); ``length``: the characteristic length [m];
    ``want_ee``: compute the EE-point Jacobian. Writes R (3, 3), p_rcm, p_ee (3), j_rcm,
    j_ee (6, 6; j_ee only if wanted or index_ee); ``j_idx`` (6, 6) is scratch. Returns
    (the 7 index values in dexterity.INDEX_FIELDS order, within limits, interference free).
    """
    r, a, b = chain_into(k, q, j_rcm, j_ee, want_ee or index_ee)
    for m in range(9):
        R[m // 3, m % 3] = r[m]
    for m in range(3):
        p_rcm[m], p_ee[m] = a[m], b[m]
    jac = j_ee if index_ee else j_rcm
    if length != 1.0:
        scaled_into(jac, length, j_idx)
        jac = j_idx
    return (index_values(jac, not index_ee), joints_within_limits(k, q),
            joints_interference_free(k, q))


# Layout of the buffer of one configuration (see _evaluate_one): the EE position and the
# quaternion adjacent, as PoseStamped orders them; the joint angles last.
_R, _P_RCM, _P_EE, _QUAT, _J_RCM, _J_EE, _J_IDX, _Q, _END = 0, 9, 12, 15, 19, 55, 91, 127, 133


@formula
def _evaluate_one(k, q, index_ee, length, want_ee, buf):
    """
    One configuration into ``buf`` (layout above; q: a tuple or an array of 6 floats).

    Returns (status: OK or what was not finite, the 7 index values, within limits,
    interference free) as one tuple: Python unpacks it faster than it reads a buffer.
    """
    for m in range(6):
        buf[_Q + m] = q[m]
        if not math.isfinite(q[m]):
            return NON_FINITE_JOINTS, (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0), False, False
    R = buf[_R:_P_RCM].reshape((3, 3))
    j_rcm = buf[_J_RCM:_J_EE].reshape((6, 6))
    j_ee = buf[_J_EE:_J_IDX].reshape((6, 6))
    j_idx = buf[_J_IDX:_Q].reshape((6, 6))
    values, within, free = state_into(k, buf[_Q:_END], index_ee, length, want_ee, R,
                                      buf[_P_RCM:_P_EE], buf[_P_EE:_J_RCM], j_rcm, j_ee, j_idx)
    quat = quaternion_of_rotation((buf[0], buf[1], buf[2], buf[3], buf[4], buf[5], buf[6],
                                   buf[7], buf[8]))
    for m in range(4):
        buf[_QUAT + m] = quat[m]
    # Finite joints give finite poses and Jacobians (trig and products); checked anyway,
    # because the node publishes them without looking again. (The indices are not checked:
    # the EE point's Yoshikawa value is not used and may be NaN.)
    total = 0.0
    stop = _J_IDX if want_ee or index_ee else _J_EE
    for m in range(stop):
        total += buf[m]
    return (OK if math.isfinite(total) else NON_FINITE_RESULT), values, within, free


@batch
def _evaluate_rows(k, q, index_ee, length, want_ee, keep, R, p_rcm, p_ee, j_rcm, j_ee, values,
                   flags, n_blocks):
    """Rows of q through state_into, in n_blocks blocks (one scratch each) in parallel."""
    n = q.shape[0]
    size = (n + n_blocks - 1) // n_blocks
    for block in prange(n_blocks):
        scratch = np.empty((3, 6, 6))
        for i in range(block * size, min(n, (block + 1) * size)):
            jr = j_rcm[i] if keep else scratch[0]
            je = j_ee[i] if keep and want_ee else scratch[1]
            v, within, free = state_into(k, q[i], index_ee, length, want_ee, R[i], p_rcm[i],
                                         p_ee[i], jr, je, scratch[2])
            for f in range(7):
                values[f, i] = v[f]
            flags[0, i], flags[1, i] = within, free


def evaluate(model: HandleModel, q, *, index_point: str = 'rcm',
             characteristic_length_m: float = 1.0, keep_jacobians: bool = True,
             ee_jacobian: bool = True, chunk: Optional[int] = None,
             progress: Optional[Callable[[int], None]] = None
             ) -> Union[HandleData, HandleState]:
    """
    Compute poses, Jacobians and indices of ``model`` at q, shape (6,) or (N, 6) [rad].

    Returns a HandleData for one configuration, a HandleState for a batch.

    Raises ValueError for non-finite joints, and for one configuration also if a pose or a
    Jacobian is not finite (which finite joints cannot cause).

    ``keep_jacobians=False`` drops the (N, 6, 6) arrays (a 5 M-point sweep would need 2.9 GB
    for them); ``ee_jacobian=False`` skips the EE-point Jacobian (``jacobian_ee_base`` is
    then None unless ``index_point='ee'``); ``progress(n)`` is called after each chunk of n
    configurations (``chunk`` of them, 65,536 by default when there is a progress callback,
    else all at once: each chunk is one parallel pass).
    """
    if index_point not in JACOBIAN_POINTS:
        raise ValueError(f'index_point must be one of {JACOBIAN_POINTS}, got {index_point!r}')
    length = 1.0
    if characteristic_length_m != 1.0:
        length = check_characteristic_length(characteristic_length_m)
    if not _six_floats(q):
        if q.__class__ is not np.ndarray or q.dtype != np.float64 or \
                not q.flags.c_contiguous:
            q = np.ascontiguousarray(q, dtype=float)
        if q.shape != (6,):
            return _evaluate_batch(model, q, index_point == 'ee', length, keep_jacobians,
                                   ee_jacobian, chunk, progress, index_point)
    data = HandleData(model, index_point, length)
    _compute_into(model, data, q, ee_jacobian)
    return data


def evaluate_into(model: HandleModel, data: HandleData, q, ee_jacobian: bool = True) -> tuple:
    """
    Compute one configuration q (6,) [rad] into ``data``; return its index values.

    The values are ``data.values``: the 7 indices in ``dexterity.INDEX_FIELDS`` order, of
    the Jacobian at ``data.index_point``. Raises ValueError as :func:`evaluate` does for one
    configuration; ``data.values`` is then None.
    """
    if not _six_floats(q):
        q = as_joint_array(q)
        if q.shape != (6,):
            raise ValueError(f'evaluate_into computes one configuration, got shape {q.shape}')
        q = np.ascontiguousarray(q)
    return _compute_into(model, data, q, ee_jacobian)


def _compute_into(model, data, q, ee_jacobian):
    # One configuration, the node's 1 kHz path: one compiled call into the data's buffer.
    status, v, within, free = _evaluate_one(model.constants, q, data.index_ee,
                                            data.characteristic_length_m, ee_jacobian,
                                            data.buffer)
    if status != OK:
        data.values = None
        if status == NON_FINITE_JOINTS:
            as_joint_array(q)           # raises, naming the value
        raise ValueError('kinematics gave a non-finite pose or Jacobian')
    data.values, data.within_limits, data.interference_free = v, within, free
    data.has_ee = ee_jacobian or data.index_ee
    return v


def _evaluate_batch(model, q, index_ee, length, keep_jacobians, ee_jacobian, chunk, progress,
                    index_point):
    q = as_joint_array(q)
    if q.ndim != 2:
        q = q.reshape(-1, 6)
    n = q.shape[0]
    want_ee = bool(ee_jacobian and keep_jacobians)
    R = np.empty((n, 3, 3))
    p_rcm, p_ee = np.empty((n, 3)), np.empty((n, 3))
    j_rcm = np.empty((n, 6, 6)) if keep_jacobians else np.empty((0, 6, 6))
    j_ee = np.empty((n, 6, 6)) if want_ee else np.empty((0, 6, 6))
    values, flags = np.empty((7, n)), np.empty((2, n), dtype=np.bool_)
    step = max(1, int(chunk or (65536 if progress is not None else n)))
    for start in range(0, n, step):
        sl = slice(start, min(start + step, n))
        _evaluate_rows(sl.stop - sl.start, model.constants, q[sl], index_ee, length, want_ee,
                       keep_jacobians, R[sl], p_rcm[sl], p_ee[sl],
                       j_rcm[sl] if keep_jacobians else j_rcm, j_ee[sl] if want_ee else j_ee,
                       values[:, sl], flags[:, sl], min(sl.stop - sl.start, 4 * get_num_threads()))
        if progress is not None:
            progress(sl.stop - sl.start)
    return HandleState(model.name, q, R, p_rcm, p_ee, j_rcm if keep_jacobians else None,
                       j_ee if want_ee else None, DexterityIndices(*values, length),
                       index_point, flags[0], flags[1])


def compile_core(geometry=None) -> None:
    """
    Compile (or load from numba's cache) every compiled path of the core once.

    scripts/setup calls it after installing, so that the first start of a node or a tool
    loads machine code instead of compiling it.
    """
    from sinaflex_master_kinematics.core.dexterity import dexterity_indices
    from sinaflex_master_kinematics.core.geometry import load_geometry
    from sinaflex_master_kinematics.core.jacobian import (jacobian_ee_base, jacobian_rcm_base,
                                                          shift_reference_point)
    from sinaflex_master_kinematics.core.kinematics import (forward_kinematics,
                                                            interference_free, link_points,
                                                            quaternion_from_rotation)
    geometry = load_geometry() if geometry is None else geometry
    model = HandleModel.from_geometry(geometry, geometry.handles[0])
    from sinaflex_master_kinematics.core.compiled import PARALLEL_MIN
    q = np.full((PARALLEL_MIN, 6), 0.3)
    # One configuration (a tuple, as the node's pairer gives, and an array), a short batch
    # (the serial loops) and a long one (the prange loops).
    for ee in (False, True):
        evaluate(model, tuple(q[0].tolist()), ee_jacobian=ee)
    for one_or_batch in (q[0], q[:2], q):
        evaluate(model, one_or_batch)
        evaluate(model, one_or_batch, keep_jacobians=False, index_point='ee')
        st = forward_kinematics(model, one_or_batch)
        quaternion_from_rotation(st.R_base_ee)
        link_points(model, one_or_batch)
        interference_free(geometry, one_or_batch)
        j = jacobian_rcm_base(model, one_or_batch)
        jacobian_ee_base(model, one_or_batch)
        shift_reference_point(j, np.zeros(3))
        dexterity_indices(j)
