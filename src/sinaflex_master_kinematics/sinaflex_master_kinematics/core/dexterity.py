"""Dexterity indices of a Jacobian (pure numpy; never imports rclpy).

Definitions (paper eq 6 and common practice):
- condition number ``I1 = sigma_max / sigma_min`` (+inf at a singularity),
- manipulability ``I2 = 1 / I1 = sigma_min / sigma_max`` in [0, 1] (the paper's index),
- Yoshikawa's ``w = sqrt(det(J J^T))`` = the product of the singular values,
- translational / rotational inverse conditions: I2 of the linear rows / of the angular rows
  alone. These are free of the length unit; the full-J index is not (see
  ``characteristic_length_m``: the linear rows are divided by it before the SVD, so 1.0 means
  metres and 0.001 would mean millimetres).

All functions accept one matrix (..., r, c) or a batch with any leading shape.
"""

from dataclasses import dataclass
from functools import lru_cache
import math
from operator import itemgetter

import numpy as np

from sinaflex_master_kinematics.core.tracing import Trace, TraceMath, compile_trace


class _FloatMath:
    """The few numpy functions the closed forms use, for Python floats (one matrix)."""

    sqrt = staticmethod(math.sqrt)
    copysign = staticmethod(math.copysign)
    arccos = staticmethod(math.acos)
    cos = staticmethod(math.cos)
    maximum = staticmethod(max)
    minimum = staticmethod(min)

    @staticmethod
    def clip(x, lo, hi):
        return min(max(x, lo), hi)

    @staticmethod
    def ratio(num, den, fallback):
        """num / den, or ``fallback`` where den <= 0."""
        return num / den if den > 0.0 else fallback


class _ArrayMath:
    """numpy counterparts of :class:`_FloatMath`."""

    sqrt = staticmethod(np.sqrt)
    copysign = staticmethod(np.copysign)
    arccos = staticmethod(np.arccos)
    cos = staticmethod(np.cos)
    clip = staticmethod(np.clip)
    maximum = staticmethod(np.maximum)
    minimum = staticmethod(np.minimum)

    @staticmethod
    def ratio(num, den, fallback):
        """num / den, or ``fallback`` where den <= 0."""
        ok = den > 0.0
        return np.where(ok, num / np.where(ok, den, 1.0), fallback)


FLOAT_MATH = _FloatMath()
ARRAY_MATH = _ArrayMath()

# The LAPACK gufunc behind np.linalg.eigvalsh, without the wrapper's checks (~3 us of the
# 1 kHz path's budget); the public function where a numpy build lacks it.
_EIGVALSH = getattr(getattr(np.linalg, '_umath_linalg', None), 'eigvalsh_lo', None)


def _eigvalsh_one(symmetric):
    if _EIGVALSH is not None:
        return _EIGVALSH(symmetric, signature='d->d')
    return np.linalg.eigvalsh(symmetric)


def positional_constructor(cls):
    """A constructor of the frozen dataclass ``cls`` from all its fields, in order.

    The same instance as ``cls(*values)`` (no __post_init__ here), built the way pickle and
    copy restore one: a bare object whose __dict__ is filled. The generated __init__ of a
    frozen dataclass pays an ``object.__setattr__`` per field, ~1 us for 8 fields, which the
    1 kHz path pays twice per sample.
    """
    names = tuple(cls.__dataclass_fields__)
    new = object.__new__

    def make(*values):
        if len(values) != len(names):
            raise TypeError(f'{cls.__name__} needs {len(names)} values, got {len(values)}')
        obj = new(cls)
        obj.__dict__.update(zip(names, values))
        return obj
    return make


@dataclass(frozen=True)
class DexterityIndices:
    """Indices of one Jacobian or a batch (every field has the batch's leading shape)."""

    sigma_min: np.ndarray
    sigma_max: np.ndarray
    condition_number: np.ndarray
    manipulability: np.ndarray
    yoshikawa: np.ndarray
    translational_inverse_condition: np.ndarray
    rotational_inverse_condition: np.ndarray
    characteristic_length_m: float = 1.0


_make_indices = positional_constructor(DexterityIndices)


def singular_values(matrix) -> np.ndarray:
    """Singular values, descending, of one matrix or of a batch (..., r, c), by LAPACK SVD."""
    return np.linalg.svd(np.asarray(matrix, dtype=float), compute_uv=False)


def gram_singular_values(matrix) -> np.ndarray:
    """Singular values, descending, as ``sqrt(eig(A A^T))`` (..., r, c) with r <= c.

    About twice as fast as the SVD on batches of small matrices. The price: the smallest
    value's relative error grows like eps * cond^2 (1e-8 at cond = 1e4), so an exact
    singularity reads ~1e-8 instead of 0. The indices use it; tests bound the difference.
    """
    return np.sqrt(np.maximum(gram_eigenvalues(matrix), 0.0))


def gram_eigenvalues(matrix) -> np.ndarray:
    """Eigenvalues, descending, of ``A A^T`` for a matrix or a batch (..., r, c) (LAPACK)."""
    a = np.asarray(matrix, dtype=float)
    return np.linalg.eigvalsh(a @ np.swapaxes(a, -1, -2))[..., ::-1]


def sym3_eigenvalues(a11, a22, a33, a12, a13, a23, xp=ARRAY_MATH):
    """Eigenvalues (largest, middle, smallest) of a symmetric 3x3 matrix, in closed form.

    Smith's trigonometric solution, written with operators and ``xp`` functions
    (``ARRAY_MATH`` for arrays, ``FLOAT_MATH`` for floats) so that one formula serves the
    batches and the 1 kHz path.
    Absolute error ~ eps * largest eigenvalue, growing to ~sqrt(eps) * largest where two
    eigenvalues nearly coincide (arccos near +-1): 1e-8 relative at worst in an index.
    """
    q = (a11 + a22 + a33) / 3.0
    off = a12 * a12 + a13 * a13 + a23 * a23
    b11, b22, b33 = a11 - q, a22 - q, a33 - q
    p2 = (b11 * b11 + b22 * b22 + b33 * b33 + 2.0 * off) / 6.0
    p = xp.sqrt(p2)
    safe = p2 > 0.0
    inv = 1.0 / (p + (1.0 - safe))  # p = 0 means a multiple of the identity: all equal q
    det = (b11 * (b22 * b33 - a23 * a23) - a12 * (a12 * b33 - a23 * a13)
           + a13 * (a12 * a23 - b22 * a13)) * inv * inv * inv
    phi = xp.arccos(xp.clip(0.5 * det, -1.0, 1.0)) / 3.0
    big = q + 2.0 * p * xp.cos(phi)
    small = q + 2.0 * p * xp.cos(phi + 2.0 * 3.141592653589793 / 3.0)
    return big, 3.0 * q - big - small, small


_SQRT_HALF = 0.7071067811865476
_EPS = float(np.finfo(float).eps)


def rcm_gram_arrowhead(entries):
    """``J^T J`` of an RCM Jacobian (36 row-major entries) as a 6x6 arrowhead matrix.

    The Jacobian at the RCM has a structure that makes most of its column Gram vanish: the
    gimbal columns have no linear part; theta2 has no angular part; theta1 moves the RCM
    normal to the arm plane (where theta3 moves it) about an axis normal to theta3's; the
    gimbal axes are unit vectors with yaw _|_ pitch _|_ roll. So G12 = G13 = G24 = G25 =
    G26 = G45 = G56 = 0 and G44 = G55 = G66 = 1, and in the basis
    (theta1, theta3 | theta2, (yaw + roll)/sqrt2, (yaw - roll)/sqrt2, pitch)
    ``G = [[diag(h1, h3), B^T], [B, diag(d)]]`` with d = (G22, 1 + s, 1 - s, 1), s = G46.
    Row scaling by a characteristic length keeps the structure. Returns (h1, h3, d, b1, b3):
    b1 and b3 are the border columns (4 entries each; b1[0] is exactly 0 and given as None).
    """
    cols = [entries[k::6] for k in range(6)]            # whole columns [v; w]
    lin = [c[:3] for c in cols]
    ang = [c[3:] for c in cols]
    h1, h3 = _dot6(cols[0], cols[0]), _dot6(cols[2], cols[2])
    g14, g15, g16 = _dot3(ang[0], ang[3]), _dot3(ang[0], ang[4]), _dot3(ang[0], ang[5])
    g34, g35, g36 = _dot3(ang[2], ang[3]), _dot3(ang[2], ang[4]), _dot3(ang[2], ang[5])
    s = _dot3(ang[3], ang[5])
    d = (_dot3(lin[1], lin[1]), 1.0 + s, 1.0 - s, 1.0 + 0.0 * s)
    b1 = (None, (g14 + g16) * _SQRT_HALF, (g14 - g16) * _SQRT_HALF, g15)
    b3 = (_dot3(lin[1], lin[2]), (g34 + g36) * _SQRT_HALF, (g34 - g36) * _SQRT_HALF, g35)
    return h1, h3, d, b1, b3


class _Arrowhead:
    """The arrowhead ``[[diag(h1, h3), B^T], [B, diag(d)]]`` through its 2x2 Schur complement
    ``S(x) = diag(h1, h3) - x - B^T (d - x)^-1 B``: ``det(G - x) = det S(x) prod(d - x)``."""

    def __init__(self, h1, h3, d, p11, p33, p13):
        # p11, p33, p13: products b1 b1, b3 b3, b1 b3 of the border (None = structural 0).
        self.h1, self.h3, self.d, self.p11, self.p33, self.p13 = h1, h3, d, p11, p33, p13

    @classmethod
    def from_border(cls, h1, h3, d, b1, b3):
        """From the border columns b1, b3 (as returned by :func:`rcm_gram_arrowhead`)."""
        return cls(h1, h3, list(d), [None if b is None else b * b for b in b1],
                   [b * b for b in b3], [None if a is None else a * b for a, b in zip(b1, b3)])

    def _map(self, f):
        def g(a):
            return None if a is None else f(a)
        return _Arrowhead(g(self.h1), g(self.h3), [g(x) for x in self.d],
                          [g(x) for x in self.p11], [g(x) for x in self.p33],
                          [g(x) for x in self.p13])

    def astype(self, dtype):
        """The same matrices in another float type."""
        return self._map(lambda a: a.astype(dtype))

    def take(self, rows):
        """The matrices of the given rows (a boolean mask or indices)."""
        return self._map(lambda a: a[rows])

    def _sums(self, ws):
        s11 = s13 = None
        for wi, p11, p13 in zip(ws, self.p11, self.p13):
            if p11 is not None:
                s11 = wi * p11 if s11 is None else s11 + wi * p11
                s13 = wi * p13 if s13 is None else s13 + wi * p13
        s33 = ws[0] * self.p33[0]
        for wi, p33 in zip(ws[1:], self.p33[1:]):
            s33 = s33 + wi * p33
        return s11, s33, s13

    def schur(self, x):
        """(trace, determinant) of S(x)."""
        s11, s33, s13 = self._sums([1.0 / (di - x) for di in self.d])
        a, c = self.h1 - x - s11, self.h3 - x - s33
        return a + c, a * c - s13 * s13

    def arrays(self):
        """The matrices' arrays in a fixed order (the structural zeros left out)."""
        return [self.h1, self.h3, *self.d, *[p for p in self.p11 if p is not None],
                *self.p33, *[p for p in self.p13 if p is not None]]

    def fast_schur(self, x):
        """:meth:`schur`, through its generated straight-line code (same bits)."""
        return _generated(self)[1](*self.arrays(), x)

    def fast_laguerre_step(self, x):
        """:meth:`laguerre_step`, through its generated straight-line code (same bits)."""
        return _generated(self)[0](*self.arrays(), x)[0]

    def laguerre_step(self, x, xp=ARRAY_MATH):
        """One step of Laguerre's method on det(G - x) (cubic convergence; from outside the
        spectrum it moves monotonically towards the nearest extreme eigenvalue)."""
        w = [1.0 / (di - x) for di in self.d]
        w2 = [wi * wi for wi in w]
        a11, a33, a13 = self._sums(w)
        b11, b33, b13 = self._sums(w2)
        c11, c33, c13 = self._sums([wi * wj for wi, wj in zip(w, w2)])
        s11, s33, s13 = self.h1 - x - a11, self.h3 - x - a33, -a13      # S
        t11, t33, t13 = -1.0 - b11, -1.0 - b33, -b13                   # S'
        inv = 1.0 / (s11 * s33 - s13 * s13)
        q11, q12 = (s33 * t11 - s13 * t13) * inv, (s33 * t13 - s13 * t33) * inv  # S^-1 S'
        q21, q22 = (s11 * t13 - s13 * t11) * inv, (s11 * t33 - s13 * t13) * inv
        tr_u = -2.0 * (s33 * c11 + s11 * c33 - 2.0 * s13 * c13) * inv    # tr(S^-1 S'')
        sw, sw2 = w[0] + w[1] + w[2] + w[3], w2[0] + w2[1] + w2[2] + w2[3]
        g = q11 + q22 - sw                                    # (log det)'
        h = q11 * q11 + 2.0 * q12 * q21 + q22 * q22 + sw2 - tr_u  # -(log det)''
        disc = xp.sqrt(xp.maximum(5.0 * (6.0 * h - g * g), 0.0))
        return x - 6.0 / (g + xp.copysign(disc, g))

    def laguerre(self, x, steps, settled=1e-6):
        """``steps`` Laguerre steps from x; after the second, only the rows still moving by
        more than ``settled`` (relative) are stepped on (the rest have converged)."""
        x = x.copy()
        rows, arrow, xr = None, self, x
        for k in range(steps):
            xn = arrow.fast_laguerre_step(xr)
            # An exact root makes det S = 0 and the step NaN: keep the root.
            xn = np.where(np.isnan(xn), xr, xn)
            if rows is None:
                x[:] = xn
            else:
                x[rows] = xn
            if k + 1 == steps:
                break
            if k >= 1:
                moving = ~(np.abs(xn - xr) <= settled * np.abs(xn))   # NaN keeps moving
                if 2 * np.count_nonzero(moving) < moving.size:   # else copying costs more
                    rows = np.flatnonzero(moving) if rows is None else rows[moving]
                    if rows.size == 0:
                        break
                    arrow, xn = arrow.take(moving), xn[moving]
            xr = xn
        return x


_GENERATED = {}


def _generated(arrow):
    """(laguerre_step, schur) of arrowheads with ``arrow``'s structural zeros, as numpy
    straight-line code traced from the methods (tracing.py), generated once.

    Same operations, but each temporary is freed, or updated in place, as soon as it is
    dead: the interpreted step keeps ~40 arrays of a chunk alive, a working set that spills
    out of L2 and made it 1.5-2.5x slower than the generated one on the benchmark machine.
    """
    key = (tuple(p is None for p in arrow.p11), tuple(p is None for p in arrow.p13))
    if key not in _GENERATED:
        programs = []
        for method in ('laguerre_step', 'schur'):
            trace = Trace()
            sym = _symbolic(arrow, trace)
            x = trace.symbol('x')
            out = (sym.laguerre_step(x, TraceMath(trace, arrays=True)),) \
                if method == 'laguerre_step' else sym.schur(x)
            programs.append(compile_trace(trace, f'arrowhead {method}',
                                          [a.name for a in sym.arrays()] + ['x'],
                                          [(method, out)], True)[0])
        _GENERATED[key] = tuple(programs)
    return _GENERATED[key]


def _symbolic(arrow, trace):
    """An arrowhead of symbols with ``arrow``'s structural zeros, named in arrays() order."""
    names = (f'a{i}' for i in range(64))

    def new():
        return trace.symbol(next(names))
    h1, h3 = new(), new()
    d = [new() for _ in arrow.d]
    p11 = [None if p is None else new() for p in arrow.p11]
    p33 = [new() for _ in arrow.p33]
    p13 = [None if p is None else new() for p in arrow.p13]
    return _Arrowhead(h1, h3, d, p11, p33, p13)


def arrowhead_extreme_eigenvalues(h1, h3, d, b1, b3, upper=None, rtol=1e-12,
                                  steps=(3, 5)):
    """(smallest, largest, certified) eigenvalues of a batch of arrowheads (see
    :func:`rcm_gram_arrowhead`), vectorised, about 3x faster than LAPACK on the 6x6.

    Laguerre's method from outside the spectrum: from ``upper`` (an upper bound of the
    largest eigenvalue; Weyl's ``max(h, d) + |B|`` if None) down, from 0- up, ``steps`` =
    (largest, smallest) steps in float32, then one in float64; then a certificate by
    Sylvester's inertia (Haynsworth: inertia(G - x) = inertia(diag(d) - x) + inertia(S(x)))
    that no eigenvalue lies beyond the value found and one lies within ``rtol`` of it. Rows
    that fail it (near-double extremes, overflow) have ``certified`` False; the caller
    computes those another way.
    """
    with np.errstate(all='ignore'):
        f64 = _Arrowhead.from_border(h1, h3, d, b1, b3)
        d_max = np.maximum(np.maximum(d[0], d[1]), np.maximum(d[2], d[3]))
        d_min = np.minimum(np.minimum(d[0], d[1]), np.minimum(d[2], d[3]))
        if upper is None:
            border = sum(p for p in f64.p11 if p is not None) + sum(f64.p33)
            upper = np.maximum(np.maximum(h1, h3), d_max) + np.sqrt(border)
        f32 = f64.astype(np.float32)
        top = f32.laguerre((upper * (1.0 + 1e-6)).astype(np.float32), steps[0])
        bottom = f32.laguerre((-1e-9 * (h1 + h3)).astype(np.float32), steps[1])
        lmax, lmin = f64.laguerre(top.astype(float), 1), f64.laguerre(bottom.astype(float), 1)
        slack = rtol * lmax
        tr, det = f64.fast_schur(lmax + slack)
        ok = (lmax + slack > d_max) & (det > 0.0) & (tr < 0.0)
        tr, det = f64.fast_schur(lmax - slack)
        ok &= (lmax - slack <= d_max) | (det < 0.0) | (tr > 0.0)
        # lambda_min is known to ~eps lambda_max at best (so is LAPACK's).
        slack = rtol * np.abs(lmin) + 8.0 * _EPS * lmax
        tr, det = f64.fast_schur(lmin - slack)
        ok &= (lmin - slack < d_min) & (det > 0.0) & (tr > 0.0)
        tr, det = f64.fast_schur(lmin + slack)
        ok &= (lmin + slack >= d_min) | (det < 0.0) | (tr < 0.0)
    return lmin, lmax, ok


def det3_entries(e):
    """Determinant of a 3x3 matrix given as 9 row-major entries (floats or arrays)."""
    return (e[0] * (e[4] * e[8] - e[5] * e[7]) - e[1] * (e[3] * e[8] - e[5] * e[6])
            + e[2] * (e[3] * e[7] - e[4] * e[6]))


def inverse_condition(sv) -> np.ndarray:
    """``sigma_min / sigma_max`` from descending singular values (0 for an all-zero matrix)."""
    sv = np.asarray(sv, dtype=float)
    return ARRAY_MATH.ratio(sv[..., -1], sv[..., 0], 0.0)


def condition_number(sv) -> np.ndarray:
    """``sigma_max / sigma_min`` from descending singular values (+inf when singular)."""
    sv = np.asarray(sv, dtype=float)
    return ARRAY_MATH.ratio(sv[..., 0], sv[..., -1], np.inf)


def check_characteristic_length(characteristic_length_m) -> float:
    """Return the length as a float, or raise ValueError if it is not positive and finite."""
    try:
        length = float(characteristic_length_m)
    except (TypeError, ValueError):
        length = float('nan')
    if not (length > 0.0 and math.isfinite(length)):
        raise ValueError(f'characteristic_length_m must be a positive finite length [m], '
                         f'got {characteristic_length_m!r}')
    return length


def scale_linear_rows(jacobian, characteristic_length_m: float) -> np.ndarray:
    """Divide the three linear-velocity rows by a characteristic length [m]."""
    characteristic_length_m = check_characteristic_length(characteristic_length_m)
    jac = np.array(jacobian, dtype=float, copy=True)
    if characteristic_length_m != 1.0:
        jac[..., :3, :] /= characteristic_length_m
    return jac


def _dot3(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _dot5(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + a[3] * b[3] + a[4] * b[4]


def _dot6(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + a[3] * b[3] + a[4] * b[4] + a[5] * b[5]


_DOTS = {3: _dot3, 5: _dot5, 6: _dot6}


@lru_cache(maxsize=None)
def _row_getters(first_row, columns):
    return tuple(itemgetter(*[6 * (first_row + r) + c for c in columns]) for r in range(3))


def _block_eigenvalues(entries, first_row, xp, columns=(0, 1, 2, 3, 4, 5)):
    """(largest, smallest) eigenvalue of B B^T for three rows B of a 6x6 Jacobian given as
    36 row-major entries (floats or arrays); ``columns``: those that may be non-zero."""
    u, v, w = [get(entries) for get in _row_getters(first_row, tuple(columns))]
    dot = _DOTS[len(u)]
    big, _, small = sym3_eigenvalues(dot(u, u), dot(v, v), dot(w, w), dot(u, v), dot(u, w),
                                     dot(v, w), xp)
    return big, small


def _rcm_linear_eigenvalues(entries, xp):
    """(largest, smallest) eigenvalue of J_v J_v^T for an RCM Jacobian, in closed form.

    Its columns d1, d2, d3 (theta1..3; the gimbal's are zero) have d1 _|_ d2, d3 (theta1
    swings the RCM normal to the arm plane, where theta2 and theta3 move it), so the
    eigenvalues are |d1|^2 and those of the 2x2 Gram of d2, d3; the smaller of those as
    |d2 x d3|^2 / larger, free of the cancellation of the trigonometric 3x3 form (exact to
    eps where Smith's loses sqrt(eps) at a double eigenvalue).
    """
    d1, d2, d3 = (entries[0], entries[6], entries[12]), (entries[1], entries[7], entries[13]), \
        (entries[2], entries[8], entries[14])
    n1, a, c, b = _dot3(d1, d1), _dot3(d2, d2), _dot3(d3, d3), _dot3(d2, d3)
    cross = ((d2[1] * d3[2] - d2[2] * d3[1]) ** 2 + (d2[2] * d3[0] - d2[0] * d3[2]) ** 2
             + (d2[0] * d3[1] - d2[1] * d3[0]) ** 2)
    half = 0.5 * (a - c)
    big2 = 0.5 * (a + c) + xp.sqrt(half * half + b * b)
    return xp.maximum(n1, big2), xp.minimum(n1, xp.ratio(cross, big2, 0.0))


# Columns that can be non-zero in the rows [w] of an RCM Jacobian (jacobian.py).
RCM_ANGULAR_COLUMNS = (0, 2, 3, 4, 5)


def _block_inverse_condition(big, small, xp):
    # A singular block's smallest eigenvalue may come out at -eps: clamp it to zero.
    return xp.sqrt(xp.ratio(small * (small > 0.0), big, 0.0))


def closed_form_indices(entries, xp, rcm_structure):
    """The indices that need no 6x6 eigenvalues, from 36 entries (floats or arrays; ``xp`` is
    FLOAT_MATH or ARRAY_MATH, or a tracer's, see straight_line.py): the (largest, smallest)
    eigenvalues of the translational and rotational 3-row blocks, Yoshikawa's index (RCM
    structure only; None otherwise) and the two block inverse conditions.
    """
    if rcm_structure:
        trans = _rcm_linear_eigenvalues(entries, xp)
        rot = _block_eigenvalues(entries, 3, xp, RCM_ANGULAR_COLUMNS)
        # Block lower-triangular J: det J = det(J_v[:, :3]) det(J_w[:, 3:]), exact to eps
        # where the product of the eigenvalues of J J^T loses the small ones.
        j_v = [entries[i] for i in (0, 1, 2, 6, 7, 8, 12, 13, 14)]
        j_w = [entries[i] for i in (21, 22, 23, 27, 28, 29, 33, 34, 35)]
        yoshikawa = abs(det3_entries(j_v) * det3_entries(j_w))
    else:
        trans, rot = _block_eigenvalues(entries, 0, xp), _block_eigenvalues(entries, 3, xp)
        yoshikawa = None
    return (trans, rot, yoshikawa, _block_inverse_condition(*trans, xp),
            _block_inverse_condition(*rot, xp))


def indices_from_entries(entries, jacobian, characteristic_length_m=1.0,
                         chunk: int = 8192, rcm_structure: bool = False) -> DexterityIndices:
    """Indices from a Jacobian given both as 36 entries and as an array (6, 6) or (N, 6, 6).

    The entries (floats for one matrix, (N,) arrays for a batch) feed the closed forms; the
    array feeds LAPACK for the full 6x6 singular values (in cache-sized chunks).
    ``rcm_structure``: the Jacobian is at the RCM (jacobian.py), so its known zeros are
    skipped, Yoshikawa's index is a product of two 3x3 determinants, and a batch takes the
    arrowhead solver for the 6x6 extremes (LAPACK only for the rows it cannot certify;
    ``jacobian`` may then be None).
    """
    if characteristic_length_m != 1.0:
        if jacobian is not None:
            jacobian = scale_linear_rows(jacobian, characteristic_length_m)
        entries = tuple(e / characteristic_length_m for e in entries[:18]) + tuple(entries[18:])
    if isinstance(entries[0], float):
        return indices_of_one(closed_form_indices(entries, FLOAT_MATH, rcm_structure), jacobian,
                              characteristic_length_m)
    closed = closed_form_indices(entries, ARRAY_MATH, rcm_structure)
    if not rcm_structure:
        return lapack_indices_of_batch(closed, jacobian, characteristic_length_m, chunk)
    h1, h3, d, b1, b3 = rcm_gram_arrowhead(entries)

    def rows_of(rows):
        sub = np.stack([np.broadcast_to(e, h1.shape)[rows] for e in entries], -1)
        return sub.reshape(-1, 6, 6)
    return rcm_indices_of_batch(closed, (h1, h3, *d, *b1[1:], *b3), rows_of,
                                characteristic_length_m)


def rcm_indices_of_batch(closed, arrowhead, jacobian_rows,
                         characteristic_length_m=1.0) -> DexterityIndices:
    """Indices of a batch of RCM Jacobians from their :func:`closed_form_indices` (arrays),
    their Gram arrowheads (h1, h3, d0..d3, b1[1:], b3: 13 arrays, see
    :func:`rcm_gram_arrowhead`) and ``jacobian_rows(rows)``, which returns the (k, 6, 6)
    Jacobians of the given rows (linear rows divided by the characteristic length) for the
    few that the certified arrowhead solver leaves to LAPACK.
    """
    trans, rot, yoshikawa, trans_ic, rot_ic = closed
    h1, h3, d0, d1, d2, d3, b11, b12, b13, b30, b31, b32, b33 = arrowhead
    # Weyl: lambda_max(J^T J) <= lambda_max(J_v J_v^T) + lambda_max(J_w J_w^T), ~2 % above.
    lmin, lmax, ok = arrowhead_extreme_eigenvalues(h1, h3, (d0, d1, d2, d3),
                                                   (None, b11, b12, b13), (b30, b31, b32, b33),
                                                   upper=trans[0] + rot[0])
    bad = np.flatnonzero(~ok)
    if bad.size:
        eig = gram_eigenvalues(jacobian_rows(bad))
        lmax[bad], lmin[bad] = eig[:, 0], eig[:, -1]
    smax, smin = np.sqrt(np.maximum(lmax, 0.0)), np.sqrt(np.maximum(lmin, 0.0))
    return _batch_indices(smin, smax, yoshikawa, trans_ic, rot_ic, characteristic_length_m)


def lapack_indices_of_batch(closed, jacobian, characteristic_length_m=1.0,
                            chunk: int = 8192) -> DexterityIndices:
    """Indices of a batch of Jacobians (N, 6, 6) with no known structure (linear rows
    already divided by the characteristic length) from their :func:`closed_form_indices`:
    the 6x6 singular values by LAPACK, in cache-sized chunks."""
    trans, rot, _, trans_ic, rot_ic = closed
    sv = np.empty((jacobian.shape[0], 6))
    for i in range(0, jacobian.shape[0], chunk):
        sv[i:i + chunk] = gram_singular_values(jacobian[i:i + chunk])
    return _batch_indices(sv[:, -1], sv[:, 0], np.prod(sv, axis=-1), trans_ic, rot_ic,
                          characteristic_length_m)


def _batch_indices(smin, smax, yoshikawa, trans_ic, rot_ic, characteristic_length_m):
    return DexterityIndices(
        sigma_min=smin,
        sigma_max=smax,
        condition_number=ARRAY_MATH.ratio(smax, smin, np.inf),
        manipulability=ARRAY_MATH.ratio(smin, smax, 0.0),
        yoshikawa=yoshikawa,
        translational_inverse_condition=trans_ic,
        rotational_inverse_condition=rot_ic,
        characteristic_length_m=float(characteristic_length_m),
    )


def indices_of_one(closed, jacobian, characteristic_length_m=1.0) -> DexterityIndices:
    """Indices of one Jacobian from its :func:`closed_form_indices` (floats) and the (6, 6)
    array they were computed from (linear rows already divided by the characteristic length).

    One LAPACK call for the 6x6 extremes: on one matrix it beats the arrowhead solver's Python
    float steps. (gram_singular_values without its array wrappers: they cost ~2 us at 1 kHz.)
    """
    _, _, yoshikawa, trans_ic, rot_ic = closed
    eig = _eigvalsh_one(np.dot(jacobian, jacobian.T)).tolist()
    smax, smin = math.sqrt(max(eig[-1], 0.0)), math.sqrt(max(eig[0], 0.0))
    if yoshikawa is None:
        yoshikawa = math.sqrt(math.prod(max(e, 0.0) for e in eig))
    # In field order: sigma_min, sigma_max, condition_number, manipulability, yoshikawa, the
    # two block conditions, the length.
    return _make_indices(smin, smax, FLOAT_MATH.ratio(smax, smin, math.inf),
                         FLOAT_MATH.ratio(smin, smax, 0.0), yoshikawa, trans_ic, rot_ic,
                         float(characteristic_length_m))


def dexterity_indices(jacobian, characteristic_length_m: float = 1.0) -> DexterityIndices:
    """All indices of a 6x6 Jacobian in the [v; w] row layout, one (6, 6) or a batch (N, 6, 6).

    The full-J singular values come from LAPACK (``gram_singular_values``); the two 3-row
    blocks use the closed-form symmetric 3x3 eigenvalues.
    """
    jac = np.asarray(jacobian, dtype=float)
    if jac.shape[-2:] != (6, 6) or jac.ndim not in (2, 3):
        raise ValueError(f'expected a 6x6 Jacobian [v; w] or a batch (N, 6, 6), '
                         f'got shape {jac.shape}')
    check_characteristic_length(characteristic_length_m)
    if jac.ndim == 2:
        entries = tuple(jac.ravel().tolist())
    else:
        entries = tuple(jac[:, i, j] for i in range(6) for j in range(6))
    return indices_from_entries(entries, jac, characteristic_length_m)
