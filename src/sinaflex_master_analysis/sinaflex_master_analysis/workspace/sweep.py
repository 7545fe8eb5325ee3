"""
Synthetic workspace sweep over the joint grid (paper section IV), vectorised and chunked.

The grid spans (theta1, theta2, theta3, yaw, pitch) inside the joint limits (linspace with both
ends), roll left out by symmetry (or included with ``roll_count``), minus the configurations the
interference rule forbids. Two facts of the kinematics make it cheap (both are tested):
- every dexterity index is invariant under theta1 (a rigid turn about the base z axis) and
  under roll (the last joint: no Jacobian column depends on it), so indices are computed once
  per distinct (theta2, theta3, yaw, pitch) and gathered for every grid point;
- positions need no Jacobian and are separable (the RCM and the EE offset tabulated).
Memory stays bounded: the (N, 6, 6) Jacobians are never formed for the grid.
"""

from dataclasses import dataclass, field
import time
from typing import Callable, Dict, Optional, Tuple

from numba import njit, prange
import numpy as np

from sinaflex_master_kinematics.core.evaluation import evaluate
from sinaflex_master_kinematics.core.kinematics import (HandleModel, ee_offset_m,
                                                        forward_kinematics, interference_free)

SWEPT_JOINTS = ('theta1', 'theta2', 'theta3', 'yaw', 'pitch')
DEFAULT_COUNTS = (11, 11, 11, 20, 21)
MAX_POINTS_WITHOUT_FORCE = 20_000_000

# Index readings the sweep computes at every point: name -> (Jacobian point, index field).
READINGS = {
    'manipulability': ('rcm', 'manipulability'),
    'translational': ('rcm', 'translational_inverse_condition'),
    'rotational': ('rcm', 'rotational_inverse_condition'),
    'yoshikawa': ('rcm', 'yoshikawa'),
    'manipulability_ee': ('ee', 'manipulability'),
}
INDEX_CHOICES = ('manipulability', 'translational', 'rotational', 'yoshikawa',
                 'manipulability_ee')


class GridError(ValueError):
    """An invalid sweep grid."""


@dataclass(frozen=True)
class SweepGrid:
    """Axes of the joint grid [rad]; ``roll`` is empty when roll is left out."""

    theta1: np.ndarray
    theta2: np.ndarray
    theta3: np.ndarray
    yaw: np.ndarray
    pitch: np.ndarray
    roll: np.ndarray = field(default_factory=lambda: np.zeros(0))

    @property
    def counts(self) -> Tuple[int, ...]:
        """Return the number of values per axis (theta1 ... pitch, then roll if included)."""
        c = tuple(len(getattr(self, j)) for j in SWEPT_JOINTS)
        return c + ((len(self.roll),) if len(self.roll) else ())

    @property
    def full_size(self) -> int:
        """Grid points before the interference rule."""
        return int(np.prod(self.counts))

    def describe(self) -> dict:
        """JSON-ready description: counts and ranges per axis."""
        axes = list(SWEPT_JOINTS) + (['roll'] if len(self.roll) else [])
        return {j: {'count': len(getattr(self, j)),
                    'min_rad': float(getattr(self, j)[0]),
                    'max_rad': float(getattr(self, j)[-1])} for j in axes}


def make_grid(geometry, counts=DEFAULT_COUNTS, roll_count=0, force=False) -> SweepGrid:
    """Grid over the joint limits with ``counts`` values per swept joint (both ends included)."""
    counts = tuple(counts)
    if len(counts) != 5:
        raise GridError(f'--grid needs 5 counts (theta1 theta2 theta3 yaw pitch), got '
                        f'{len(counts)}')
    for name, n in zip(SWEPT_JOINTS, counts):
        if int(n) != n or n < 1:
            raise GridError(f'grid count for {name} must be a positive integer, got {n}')
    if int(roll_count) != roll_count or roll_count < 0:
        raise GridError(f'roll count must be >= 0, got {roll_count}')
    total = int(np.prod(counts)) * max(1, roll_count)
    if total > MAX_POINTS_WITHOUT_FORCE and not force:
        raise GridError(f'grid of {total:,} points exceeds {MAX_POINTS_WITHOUT_FORCE:,}; '
                        f'pass --force to run it anyway')

    def axis(joint, n):
        lo, hi = geometry.joint_limits_rad[joint]
        return np.linspace(lo, hi, int(n)) if n > 1 else np.array([0.5 * (lo + hi)])
    axes = [axis(j, n) for j, n in zip(SWEPT_JOINTS, counts)]
    roll = axis('roll', roll_count) if roll_count else np.zeros(0)
    return SweepGrid(*axes, roll=roll)


@dataclass
class SweepResult:
    """Every valid grid point: joints, positions and all index readings."""

    handle: str
    grid: SweepGrid
    q: np.ndarray                    # (N, 5) or (N, 6) joint values [rad]
    p_ee_m: np.ndarray               # (N, 3)
    p_rcm_m: np.ndarray              # (N, 3)
    readings: Dict[str, np.ndarray]  # name -> (N,)
    removed_by_interference: int
    characteristic_length_m: float
    elapsed_s: float


def valid_pairs(geometry, grid):
    """
    Return the (n_theta2, n_theta3) mask of the pairs the interference rule allows.

    The core's rule, applied to the grid's theta2 x theta3 plane.
    """
    q = np.zeros((len(grid.theta2), len(grid.theta3), 6))
    q[..., 1], q[..., 2] = grid.theta2[:, None], grid.theta3[None, :]
    return interference_free(geometry, q)


def index_tables(model, grid, characteristic_length_m, points=('rcm', 'ee')):
    """
    Every reading per (theta2, theta3, yaw, pitch), computed at theta1 = roll = 0.

    One evaluation per distinct configuration and Jacobian point.
    """
    t2, t3, y, p = np.meshgrid(grid.theta2, grid.theta3, grid.yaw, grid.pitch, indexing='ij')
    q = np.stack([np.zeros(t2.size), t2.ravel(), t3.ravel(), y.ravel(), p.ravel(),
                  np.zeros(t2.size)], axis=1)
    tables = {}
    for point in points:
        st = evaluate(model, q, index_point=point, keep_jacobians=False,
                      characteristic_length_m=characteristic_length_m)
        for name, (pt, fld) in READINGS.items():
            if pt == point:
                tables[name] = getattr(st.indices, fld).reshape(t2.shape)
    return tables


def _position_tables(model, grid):
    """
    Tabulate the RCM per (theta1..3) and the EE offset per (theta1, theta3, yaw, pitch).

    Positions are separable (eq 5; the orientation does not depend on theta2), so the grid's
    508,200 positions need ~50,000 evaluations of the chain.
    """
    a1, a2, a3 = np.meshgrid(grid.theta1, grid.theta2, grid.theta3, indexing='ij')
    zeros = np.zeros(a1.size)
    q_arm = np.stack([a1.ravel(), a2.ravel(), a3.ravel(), zeros, zeros, zeros], axis=1)
    rcm_table = forward_kinematics(model, q_arm).p_base_rcm_m.reshape(a1.shape + (3,))
    b1, b3, by, bp = np.meshgrid(grid.theta1, grid.theta3, grid.yaw, grid.pitch,
                                 indexing='ij')
    zeros = np.zeros(b1.size)
    q_or = np.stack([b1.ravel(), zeros, b3.ravel(), by.ravel(), bp.ravel(), zeros], axis=1)
    R = forward_kinematics(model, q_or).R_base_ee
    return rcm_table, ee_offset_m(model, R).reshape(b1.shape + (3,))


def _grid_points(grid, pairs):
    """Flat C-order indices of the valid points and the 6-D shape they index."""
    n1, n2, n3, ny, npch = (len(getattr(grid, j)) for j in SWEPT_JOINTS)
    shape = (n1, n2, n3, ny, npch, max(1, len(grid.roll)))
    valid = np.broadcast_to(pairs[None, :, :, None, None, None], shape)
    return np.flatnonzero(valid), shape


@njit(cache=True, parallel=True)
def _fill_points(flat, shape, axes, rcm_table, off_table, tables, q, p_rcm, p_ee, readings):
    """
    Write joints, positions and readings of the grid points ``flat`` (C-order indices).

    ``shape``: the 6-D grid (theta1, theta2, theta3, yaw, pitch, roll); ``axes`` (6, m): each
    joint's values, padded; ``tables`` (R, n2, n3, ny, np): the readings per distinct
    configuration; ``q`` (n, 5 or 6). The EE position is the core's sum, p_rcm + offset.
    """
    n_q = q.shape[1]
    for k in prange(flat.size):
        i = flat[k]
        sub = np.empty(6, np.int64)
        for axis in range(5, -1, -1):
            sub[axis] = i % shape[axis]
            i //= shape[axis]
        for axis in range(n_q):
            q[k, axis] = axes[axis, sub[axis]]
        for c in range(3):
            a = rcm_table[sub[0], sub[1], sub[2], c]
            p_rcm[k, c] = a
            p_ee[k, c] = a + off_table[sub[0], sub[2], sub[3], sub[4], c]
        for r in range(tables.shape[0]):
            readings[r, k] = tables[r, sub[1], sub[2], sub[3], sub[4]]


def _fill_all(model, grid, tables, chunk, progress=None):
    """Return (q, p_ee, p_rcm, readings (R, N)) of every valid grid point, chunk by chunk."""
    flat, shape = _grid_points(grid, valid_pairs(model.geometry, grid))
    rcm_table, off_table = _position_tables(model, grid)
    columns = [grid.theta1, grid.theta2, grid.theta3, grid.yaw, grid.pitch,
               grid.roll if len(grid.roll) else np.zeros(1)]
    axes = np.zeros((6, max(len(c) for c in columns)))
    for k, c in enumerate(columns):
        axes[k, :len(c)] = c
    n = flat.size
    q = np.empty((n, 6 if len(grid.roll) else 5))
    p_ee, p_rcm = np.empty((n, 3)), np.empty((n, 3))
    readings = np.empty((len(tables), n))
    stacked = np.stack(tables) if tables else np.zeros((0, 1, 1, 1, 1))
    shape = np.array(shape, np.int64)
    for start in range(0, n, chunk):
        sl = slice(start, min(start + chunk, n))
        _fill_points(flat[sl], shape, axes, rcm_table, off_table, stacked, q[sl], p_rcm[sl],
                     p_ee[sl], readings[:, sl])
        if progress is not None:
            progress(sl.stop - sl.start)
    return q, p_ee, p_rcm, readings


def grid_positions(model: HandleModel, grid: SweepGrid, chunk: int = 65536):
    """EE and RCM positions [m] of every valid grid point (no Jacobians): (N, 3) each."""
    _, p_ee, p_rcm, _ = _fill_all(model, grid, [], chunk)
    return p_ee, p_rcm


def run_sweep(model: HandleModel, grid: SweepGrid, *, characteristic_length_m: float = 1.0,
              chunk: int = 65536, points=('rcm',),
              progress: Optional[Callable[[int], None]] = None) -> SweepResult:
    """
    Sweep ``grid`` for one handle; ``progress(n)`` is called as points are done.

    ``points``: the Jacobian points whose readings are computed: 'rcm' (the paper's, and the
    translational / rotational / Yoshikawa readings) and optionally 'ee' (the EE-point
    Jacobian's manipulability, one more pass over the distinct configurations).
    """
    t0 = time.perf_counter()
    tables = index_tables(model, grid, characteristic_length_m, points)
    q, p_ee, p_rcm, values = _fill_all(model, grid, list(tables.values()), chunk, progress)
    readings = dict(zip(tables, values))
    return SweepResult(model.name, grid, q, p_ee, p_rcm, readings,
                       removed_by_interference=int(grid.full_size - q.shape[0]),
                       characteristic_length_m=float(characteristic_length_m),
                       elapsed_s=time.perf_counter() - t0)


def index_statistics(values: np.ndarray, threshold: float = 0.44) -> dict:
    """GCI (the mean, paper eq 7), extremes, quantiles and the fraction above ``threshold``."""
    v = np.asarray(values, dtype=float)
    qs = (0.01, 0.05, 0.25, 0.5, 0.75, 0.95, 0.99)
    return {
        'gci': float(v.mean()),
        'min': float(v.min()),
        'max': float(v.max()),
        'quantiles': {f'p{int(round(100 * k)):02d}': float(x)
                      for k, x in zip(qs, np.quantile(v, qs))},
        'fraction_above_0_44': float((v > threshold).mean()),
        'fraction_between_0_1_and_0_9': float(((v >= 0.1) & (v <= 0.9)).mean()),
    }


def envelope(points_m: np.ndarray) -> dict:
    """Axis-aligned bounding box of points [m] and its extent [mm]."""
    lo, hi = points_m.min(axis=0), points_m.max(axis=0)
    return {'extent_mm': [float(v) for v in (hi - lo) * 1000.0],
            'bounding_box_m': {'min': [float(v) for v in lo], 'max': [float(v) for v in hi]}}


def compile_sweep() -> None:
    """Compile (or load from numba's cache) the sweep's point fill; scripts/setup calls it."""
    from sinaflex_master_kinematics.core.geometry import load_geometry
    geometry = load_geometry()
    model = HandleModel.from_geometry(geometry, geometry.handles[0])
    for roll in (0, 2):
        run_sweep(model, make_grid(geometry, (3, 3, 3, 3, 3), roll_count=roll))
